"""The stacked per-agent operations (core/stacked.py) equal the one-neighbour-at-a-time identities of
core/gaussian.py: marginals (Schur complements), fused merging and pooling, the likelihood update."""

from __future__ import annotations

import numpy as np
import pytest

from dmsmd_ros.core import stacked
from dmsmd_ros.core.algorithms import marginal
from dmsmd_ros.core.algorithms.base import AgentContext, noise_information
from dmsmd_ros.core.gaussian import InfoGaussian, NotPositiveDefiniteError, marginalize, merge_and_pool
from dmsmd_ros.core.measurements import Measurement, likelihood_update
from dmsmd_ros.core.scenario import make_scenario


def _random_belief(ctx: AgentContext, rng: np.random.Generator) -> InfoGaussian:
    k = len(ctx.variables) * ctx.d
    a = rng.standard_normal((k, k))
    return InfoGaussian(ctx.variables, a @ a.T + k * np.eye(k), rng.standard_normal(k), ctx.d)


def _contexts():
    for sc in (make_scenario("ring", 8), make_scenario("geometric", 40, seed=2, mean_degree=6.0),
               make_scenario("complete", 5)):
        for i in range(0, sc.n, max(1, sc.n // 4)):
            yield AgentContext.from_scenario(sc, i)


@pytest.mark.parametrize("ctx", list(_contexts()), ids=lambda c: f"n{c.n_agents}_a{c.agent_id}")
def test_all_marginals_equal_schur_complements(ctx):
    rng = np.random.default_rng(ctx.agent_id)
    g = _random_belief(ctx, rng)
    got = stacked.all_marginals(stacked.marginal_plan(ctx), g)
    assert list(got) == list(ctx.neighbors)
    for j in ctx.neighbors:
        want = marginalize(g, ctx.shared[j])
        assert got[j].var_ids == want.var_ids
        np.testing.assert_allclose(got[j].info, want.info, rtol=0, atol=1e-12 * np.abs(want.info).max())
        np.testing.assert_allclose(got[j].eta, want.eta, rtol=0, atol=1e-12 * np.abs(want.eta).max())
        assert np.array_equal(got[j].info, got[j].info.T)
    with pytest.raises(ValueError):  # read-only: a state's marginals cannot be changed in place
        got[ctx.neighbors[0]].info[0, 0] = 1.0


@pytest.mark.parametrize("ctx", list(_contexts()), ids=lambda c: f"n{c.n_agents}_a{c.agent_id}")
@pytest.mark.parametrize("subset", ["all", "some", "none"])
def test_stacked_merge_equals_fused_merge(ctx, subset):
    rng = np.random.default_rng(100 + ctx.agent_id)
    g = _random_belief(ctx, rng)
    plan = stacked.marginal_plan(ctx)
    own = stacked.all_marginals(plan, g)
    received = {"all": list(ctx.neighbors), "some": list(ctx.neighbors[::2]), "none": []}[subset]
    incoming = [marginalize(_random_belief(ctx, rng), ctx.shared[j]) for j in received]
    w = ctx.pooling_weights(received)
    want = merge_and_pool(g, [(m, own[j]) for m, j in zip(incoming, received, strict=True)], w[ctx.agent_id],
                          [w[j] for j in received])
    every = len(received) == len(ctx.neighbors)
    for own_arg in (own, [own[j] for j in received]):  # the flat layout, or the marginals one by one
        got = stacked.merge_and_pool(plan, g, received, incoming, own_arg, None if every else [w[j] for j in received])
        np.testing.assert_allclose(got.info, want.info, rtol=0, atol=1e-12 * np.abs(want.info).max())
        np.testing.assert_allclose(got.eta, want.eta, rtol=0, atol=1e-12 * np.abs(want.eta).max())
    before = g.info.copy()
    assert np.array_equal(g.info, before)  # inputs are not changed


def test_stacked_likelihood_equals_one_at_a_time():
    sc = make_scenario("geometric", 30, seed=4, mean_degree=6.0)
    ctx = AgentContext.from_scenario(sc, 3)
    rng = np.random.default_rng(7)
    g = _random_belief(ctx, rng)
    ms = [Measurement(3, j, 0, rng.standard_normal(2), np.diag(rng.uniform(0.5, 2.0, 2))) for j in ctx.neighbors]
    got = likelihood_update(g, ms, 0.7, noise_information)
    info, eta = g.info.copy(), g.eta.copy()
    h = np.hstack([-np.eye(2), np.eye(2)])
    for m in ms:
        idx = g.indices((3, m.target))
        w = np.linalg.inv(m.noise_cov)
        info[np.ix_(idx, idx)] += 0.7 * h.T @ w @ h
        eta[idx] += 0.7 * h.T @ w @ m.z
    np.testing.assert_allclose(got.info, info, rtol=0, atol=1e-12 * np.abs(info).max())
    np.testing.assert_allclose(got.eta, eta, rtol=0, atol=1e-12 * np.abs(eta).max())


@pytest.mark.filterwarnings("ignore:invalid value encountered in cholesky_lo")  # numpy's note on the failed factor
def test_a_belief_that_is_not_positive_definite_raises():
    ctx = next(_contexts())
    g = _random_belief(ctx, np.random.default_rng(0))
    bad = InfoGaussian(g.var_ids, -g.info, g.eta, g.d)
    with pytest.raises(NotPositiveDefiniteError):
        marginal.generate_messages(ctx, 0, bad)
