"""Synchronous ROS runs reproduce the core's batch simulation (every agent, every step, 1e-9)."""

from __future__ import annotations

import numpy as np
import pytest
from rosutil import unique_namespace

from dmsmd_ros.core.gaussian import mean
from dmsmd_ros.core.scenario import make_scenario
from dmsmd_ros.core.simulation import simulate
from dmsmd_ros.ros.simulate import run_simulation

pytestmark = pytest.mark.ros


@pytest.mark.parametrize("algorithm", ["marginal", "full", "gabp"])
@pytest.mark.parametrize("graph, n", [("ring", 8), ("geometric", 10)])
def test_sync_ros_run_equals_batch(algorithm, graph, n):
    sc = make_scenario(graph, n, noise=2.0, seed=4)
    steps = 25
    ros = run_simulation(sc, algorithm, steps, seed=3, collect_history=True, namespace=unique_namespace("sync"))
    batch = simulate(sc, algorithm, steps, seed=3, path="agents")
    assert ros.steps == steps and ros.timeouts == 0 and ros.rejected == 0
    for i in range(n):
        assert len(ros.history[i]) == steps + 1
        for t in range(steps + 1):
            g = ros.history[i][t]
            info = batch.trace.infos[i][t]
            np.testing.assert_allclose(g.info, info, rtol=0, atol=1e-9 * np.abs(info).max())
            np.testing.assert_allclose(mean(g), batch.trace.means[i][t], rtol=0, atol=1e-9)


NONLINEAR = {
    "range": {"model": "range", "sigma": 0.1},
    "bearing": {"model": "bearing", "sigma": 0.05},
}


def nonlinear_scenario(model: str):
    """8 agents on a circulant (1, 2) graph, anchors 0, 3, 5 (not collinear), the anchors' centroid as
    prior mean, three iterations of the GVI step."""
    from dmsmd_ros.core.gvi import GviOptions
    from dmsmd_ros.core.scenario import Prior

    return make_scenario("circulant_1_2", 8, anchors=[0, 3, 5], measurement=NONLINEAR[model],
                         prior=Prior(mean="centroid"), gvi=GviOptions(iterations=3), name=f"{model}8")


@pytest.mark.parametrize("algorithm", ["marginal", "full"])
@pytest.mark.parametrize("source", ["range", "bearing", "scenarios/mixed20.yaml"])
def test_sync_ros_run_equals_batch_with_nonlinear_measurements(algorithm, source):
    from rosutil import REPO

    from dmsmd_ros.core.scenario import load_scenario

    sc = load_scenario(REPO / source) if source.endswith(".yaml") else nonlinear_scenario(source)
    assert not sc.linear
    steps = 20
    ros = run_simulation(sc, algorithm, steps, seed=3, collect_history=True, namespace=unique_namespace("nl"))
    batch = simulate(sc, algorithm, steps, seed=3, path="agents")
    assert ros.steps == steps and ros.timeouts == 0 and ros.rejected == 0
    for i in range(sc.n):
        for t in (1, steps // 2, steps):
            g = ros.history[i][t]
            info = batch.trace.infos[i][t]
            np.testing.assert_allclose(g.info, info, rtol=0, atol=1e-9 * np.abs(info).max())
            np.testing.assert_allclose(mean(g), batch.trace.means[i][t], rtol=0, atol=1e-9)


def test_sync_run_reports_rate_and_bytes():
    sc = make_scenario("ring", 8)
    res = run_simulation(sc, "marginal", 30, seed=1, namespace=unique_namespace("rate"))
    assert np.isfinite(res.steps_per_second) and res.steps_per_second > 0
    # ring: two marginals over 2 positions each: 7 + 2 + 4 + 16 = 29 doubles plus CDR framing
    assert 2 * (29 * 8) < res.bytes_per_agent_step < 2 * (29 * 8 + 200)
