"""The vectorized engines compute the per-agent step functions' result (to 1e-12)."""

from __future__ import annotations

import numpy as np
import pytest

from dmsmd_ros.core.gaussian import mean
from dmsmd_ros.core.pooling import CONSENSUS_ON_MEASUREMENTS, PAPER, PoolingOptions
from dmsmd_ros.core.scenario import make_scenario, scenario_from_dict
from dmsmd_ros.core.simulation import simulate
from dmsmd_ros.core.step_size import StepSize
from dmsmd_ros.core.vectorized import MarginalEngine


def _scenarios():
    yield make_scenario("ring", 8, noise=2.0)
    yield make_scenario("line", 8, noise=5.0)
    yield make_scenario("geometric", 30, noise=1.0, seed=3)
    yield make_scenario("grid", 12, noise=2.0, step_size=StepSize("robbins_monro", 2.0, 1.0, 0.8))
    yield make_scenario("circulant_1_2_3", 8, noise=10.0)
    # agent 1 also holds x_3 (a non-default variable set; the assumption still holds)
    yield scenario_from_dict({
        "agents": 5, "edges": [[0, 1], [1, 2], [2, 3], [3, 4], [1, 3]],
        "positions": [[0, 0], [10, 0], [20, 0], [30, 5], [40, 0]], "variables": {0: [0, 1, 3]},
    })


CM = CONSENSUS_ON_MEASUREMENTS
#: every option of the pooling algorithms the engines support
POOLING = {
    "paper": PAPER,
    "pooled": PoolingOptions(estimate="pooled"),
    "consensus on measurements": CM,
    "CM 3 rounds": PoolingOptions(**{**CM.__dict__, "rounds": 3}),
    "updated c=2.5, 2 rounds": PoolingOptions(likelihood_scale=2.5, rounds=2),
}


@pytest.mark.parametrize("sc", list(_scenarios()), ids=lambda s: s.name)
@pytest.mark.parametrize("algorithm", ["marginal", "full"])
@pytest.mark.parametrize("pooling", list(POOLING))
def test_vectorized_equals_per_agent(sc, algorithm, pooling):
    sc = sc.with_options(pooling=POOLING[pooling])
    if pooling == "consensus on measurements" and sc.n == 8:
        sc = sc.with_weights("fastest")
    a = simulate(sc, algorithm, 80, seed=11, path="agents", record="none")
    b = simulate(sc, algorithm, 80, seed=11, path="vectorized", record="none")
    for ga, gb in zip(a.final, b.final, strict=True):
        assert ga.var_ids == gb.var_ids
        scale = np.abs(ga.info).max()
        np.testing.assert_allclose(gb.info, ga.info, rtol=0, atol=1e-12 * scale)
        np.testing.assert_allclose(gb.eta, ga.eta, rtol=0, atol=1e-12 * np.abs(ga.eta).max())
        mu_a, mu_b = mean(ga), mean(gb)
        np.testing.assert_allclose(mu_b, mu_a, rtol=0, atol=1e-12 * max(1.0, np.abs(mu_a).max()))
    np.testing.assert_array_equal(a.floats_sent, b.floats_sent)
    np.testing.assert_array_equal(a.bytes_sent, b.bytes_sent)
    np.testing.assert_array_equal(a.stored_floats, b.stored_floats)


@pytest.mark.parametrize("algorithm", ["marginal", "full"])
@pytest.mark.parametrize("pooling", ["pooled", "CM 3 rounds", "paper"])
def test_vectorized_records_the_same_readings(algorithm, pooling):
    sc = make_scenario("geometric", 12, noise=2.0, seed=3, pooling=POOLING[pooling])
    a = simulate(sc, algorithm, 25, seed=2, path="agents", record="own")
    b = simulate(sc, algorithm, 25, seed=2, path="vectorized", record="own")
    np.testing.assert_allclose(b.trace.own_means, a.trace.own_means, rtol=0, atol=1e-11)
    np.testing.assert_allclose(b.trace.own_covs, a.trace.own_covs, rtol=1e-10, atol=0)


def test_two_threads_give_the_same_bits():
    sc = make_scenario("geometric", 60, seed=1)
    z = np.random.default_rng(0).normal(size=(5, len(sc.directed_edges), 2))
    one, two = MarginalEngine(sc, threads=1), MarginalEngine(sc, threads=2)
    for t in range(5):
        one.step(z[t], 1.0)
        two.step(z[t], 1.0)
    np.testing.assert_array_equal(one.ext, two.ext)


def test_means_of_the_engine_match_cholesky_solves():
    sc = make_scenario("geometric", 25, seed=2, pooling=PAPER)  # read after the likelihood, as eng.step leaves it
    res = simulate(sc, "marginal", 10, seed=1, path="vectorized", record="none")
    eng = MarginalEngine(sc)
    z = res.measurements
    for t in range(10):
        eng.step(z[t], 1.0)
    for i, mu in enumerate(eng.means()):
        np.testing.assert_allclose(mu, mean(res.final[i]), rtol=0, atol=1e-9)
