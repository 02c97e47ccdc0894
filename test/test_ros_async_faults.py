"""Asynchronous mode over lossy, delayed links (injected on the receiving side).

The final error of one asynchronous run is a random quantity (it depends on which
measurements each agent happened to use and on the timing: one seed's lossy/lossless ratio
ranges from 0.85 to 1.4 around a mean of about 1.1), so the comparison is over sixteen seeds,
and the final error of a run is its error averaged over the last ``FINAL_WINDOW`` steps
(a quarter of a second at 40 Hz: the error at the very last step alone jitters with the timing
of the last messages by more than the 20% margin).
"""

from __future__ import annotations

import numpy as np
import pytest
from rosutil import unique_namespace

from dmsmd_ros.core.gaussian import marginal_moments
from dmsmd_ros.core.scenario import make_scenario
from dmsmd_ros.ros.localization.driver import run_simulation

pytestmark = [pytest.mark.ros, pytest.mark.slow]

RATE = 40.0
SEEDS = tuple(range(1, 17))
FINAL_WINDOW = 10


def _error(sc, seed, **params):
    res = run_simulation(sc, "marginal", 160, seed=seed, mode="async", namespace=unique_namespace("async"),
                         agent_parameters={"rate": RATE, "max_age": 1.0, **params}, stall_timeout=60,
                         collect_history=True)
    assert np.all(np.isfinite(res.own_means)) and np.all(np.isfinite(res.own_covs))
    errors = [[np.linalg.norm(marginal_moments(g, i)[0] - sc.positions[i]) for g in res.history[i][-FINAL_WINDOW:]]
              for i in range(sc.n)]
    return float(np.mean(errors)), res


@pytest.mark.parametrize("reliability", ["reliable", "best_effort"])
def test_twenty_percent_loss_and_delays_stay_within_twenty_percent(reliability):
    sc = make_scenario("ring", 8, noise=1.0)
    lossless = [_error(sc, s, qos_reliability=reliability)[0] for s in SEEDS]
    lossy_runs = [_error(sc, s, qos_reliability=reliability, drop_probability=0.2, max_delay=3.0 / RATE,
                         fault_seed=s) for s in SEEDS]
    lossy = [e for e, _ in lossy_runs]
    assert np.mean(lossy) <= 1.2 * np.mean(lossless), (lossy, lossless)
    assert max(lossy) < 1.0  # nothing diverges
    # the faults really happened: about a fifth of the marginals were dropped, the rest delayed
    for _, r in lossy_runs:
        drops = sum(int(st["injected_drops"]) for st in r.status)
        delays = sum(int(st["injected_delays"]) for st in r.status)
        assert 0.1 < drops / (drops + delays) < 0.3
