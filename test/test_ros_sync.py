"""Synchronous ROS runs reproduce the core's batch simulation (every agent, every step, 1e-9):
every algorithm with the package's defaults, and every option of the pooling algorithms (the
reading, the likelihood scale, the split prior, several rounds — each round a message keyed
(step, round)), from the scenario's estimation block or as ROS parameters."""

from __future__ import annotations

import numpy as np
import pytest
from rosutil import unique_namespace

from dmsmd_ros.core.gaussian import marginal_moments, mean
from dmsmd_ros.core.metrics import summarize
from dmsmd_ros.core.pooling import CONSENSUS_ON_MEASUREMENTS, PAPER, PoolingOptions
from dmsmd_ros.core.pooling import from_mapping as pooling_options
from dmsmd_ros.core.scenario import make_scenario
from dmsmd_ros.core.simulation import simulate
from dmsmd_ros.ros.localization.driver import run_simulation

pytestmark = pytest.mark.ros


@pytest.mark.parametrize("algorithm", ["marginal", "full", "gabp"])
@pytest.mark.parametrize("graph, n", [("ring", 8), ("geometric", 10)])
def test_sync_ros_run_equals_batch(algorithm, graph, n):
    sc = make_scenario(graph, n, noise=2.0, seed=4)
    steps = 25
    ros = run_simulation(sc, algorithm, steps, seed=3, collect_history=True, namespace=unique_namespace("sync"))
    batch = simulate(sc, algorithm, steps, seed=3, path="agents")
    _assert_same_run(ros, batch, steps)


def _assert_same_run(ros, batch, steps):
    assert ros.steps == steps and ros.timeouts == 0 and ros.rejected == 0
    for i in range(ros.scenario.n):
        assert len(ros.history[i]) == steps + 1
        for t in range(steps + 1):
            g = ros.history[i][t]
            info = batch.trace.infos[i][t]
            np.testing.assert_allclose(g.info, info, rtol=0, atol=1e-9 * np.abs(info).max())
            np.testing.assert_allclose(mean(g), batch.trace.means[i][t], rtol=0, atol=1e-9)
        np.testing.assert_allclose(ros.own_means[i], marginal_moments(batch.final[i], i)[0], rtol=0, atol=1e-9)


CM = CONSENSUS_ON_MEASUREMENTS
OPTIONS = {
    "paper": PAPER,
    "pooled": PoolingOptions(estimate="pooled"),
    "scale n": PoolingOptions(likelihood_scale="n"),
    "consensus on measurements": CM,
    "CM, 3 rounds": PoolingOptions(**{**CM.__dict__, "rounds": 3}),
    "updated, 2 rounds, scale 2.5": PoolingOptions(estimate="updated", likelihood_scale=2.5, rounds=2),
    "CM, momentum auto, covariance causal": PoolingOptions(**{**CM.__dict__, "momentum": "auto",
                                                             "covariance": "causal"}),
}


@pytest.mark.parametrize("algorithm", ["marginal", "full"])
@pytest.mark.parametrize("label", list(OPTIONS))
def test_sync_ros_run_of_each_pooling_option_equals_batch(algorithm, label):
    sc = make_scenario("geometric", 10, noise=2.0, seed=4, pooling=OPTIONS[label])
    steps = 15
    ros = run_simulation(sc, algorithm, steps, seed=3, collect_history=True, namespace=unique_namespace("opts"))
    _assert_same_run(ros, simulate(sc, algorithm, steps, seed=3, path="agents"), steps)


def test_the_options_as_ros_parameters_override_the_scenario():
    sc = make_scenario("ring", 8, noise=2.0, seed=4, pooling=PAPER)
    params = {"estimate": "pooled", "likelihood_scale": "n", "split_prior": True, "rounds": 2}
    steps = 12
    ros = run_simulation(sc, "marginal", steps, seed=3, collect_history=True, agent_parameters=params,
                         namespace=unique_namespace("params"))
    want = sc.with_options(pooling=pooling_options(params))
    batch = simulate(want, "marginal", steps, seed=3, path="agents")
    _assert_same_run(ros, batch, steps)
    # two rounds: two messages to each neighbour per step (version 2 of the layout: 8 more bytes each);
    # bytes per step defined once: the batch simulator counts what the nodes publish
    assert ros.bytes_per_agent_step > 2 * 2 * (29 * 8 + 8)
    assert ros.bytes_per_agent_step == summarize(batch).bytes_sent_per_agent_step


def test_sync_run_with_rounds_survives_message_loss():
    """Dropped marginals of any round time out and are pooled without (renormalized weights)."""
    sc = make_scenario("ring", 8, noise=1.0, seed=2, pooling=PoolingOptions(**{**CM.__dict__, "rounds": 2}))
    steps = 30
    ros = run_simulation(sc, "marginal", steps, seed=1, namespace=unique_namespace("loss"), stall_timeout=60,
                         agent_parameters={"drop_probability": 0.05, "fault_seed": 3, "timeout": 0.2,
                                           "silence_after": 1000})
    drops = sum(int(st["injected_drops"]) for st in ros.status)
    assert ros.steps == steps and ros.rejected == 0 and ros.timeouts >= drops > 0
    errors = np.linalg.norm(ros.own_means - sc.positions, axis=1)
    lossless = simulate(sc, "marginal", steps, seed=1, path="agents")
    assert np.all(np.isfinite(errors)) and errors.mean() < 2 * _own_errors(lossless, sc).mean() + 0.05


def _own_errors(batch, sc):
    return np.array([np.linalg.norm(marginal_moments(g, i)[0] - sc.positions[i]) for i, g in enumerate(batch.final)])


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
    # timeout 60 s: one round of 20 full-state GVI agents in one process takes seconds on a loaded machine,
    # and a timeout (a step without a neighbour) would break the equality
    ros = run_simulation(sc, algorithm, steps, seed=3, collect_history=True, namespace=unique_namespace("nl"),
                         agent_parameters={"timeout": 60.0})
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
