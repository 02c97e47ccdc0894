"""The five algorithms against exact answers (the problem is linear-Gaussian)."""

from __future__ import annotations

import numpy as np
import pytest

from dmsmd_ros.core import measurements as meas
from dmsmd_ros.core import metrics
from dmsmd_ros.core.algorithms import ALGORITHMS, AgentContext, Message, StepInputError, centralized
from dmsmd_ros.core.gaussian import InfoGaussian, covariance, marginal_moments, mean
from dmsmd_ros.core.pooling import PAPER
from dmsmd_ros.core.scenario import make_scenario
from dmsmd_ros.core.simulation import agent_contexts, route, simulate
from dmsmd_ros.core.step_size import StepSize


def least_squares_posterior(sc, z):
    """Exact posterior by one whitened least-squares solve (no dmsmd_ros algebra)."""
    n, d = sc.n, sc.d
    rows, rhs = [], []
    for k in range(n):
        lam = sc.prior.anchor_information if k in sc.anchors else sc.prior.information
        target = sc.positions[k] if k in sc.anchors else np.zeros(d)
        a = np.zeros((d, n * d))
        a[:, k * d : k * d + d] = np.sqrt(lam) * np.eye(d)
        rows.append(a)
        rhs.append(np.sqrt(lam) * target)
    for t in range(len(z)):
        s = np.sqrt(sc.alpha(t))
        for e, (i, j) in enumerate(sc.directed_edges):
            li = np.linalg.inv(np.linalg.cholesky(sc.noise_cov[e]))
            a = np.zeros((d, n * d))
            a[:, j * d : j * d + d] = s * li
            a[:, i * d : i * d + d] = -s * li
            rows.append(a)
            rhs.append(s * li @ z[t, e])
    a = np.vstack(rows)
    b = np.concatenate(rhs)
    x, *_ = np.linalg.lstsq(a, b, rcond=None)
    return x.reshape(n, d), a.T @ a


@pytest.mark.parametrize(
    "graph, n, step", [("ring", 8, None), ("geometric", 15, StepSize("robbins_monro", 1.0, 2.0, 0.7))]
)
def test_centralized_equals_batch_least_squares(graph, n, step):
    sc = make_scenario(graph, n, noise=2.0, seed=5, step_size=step)
    z = meas.generate(sc, 3, 40)
    res = simulate(sc, "centralized", 40, seed=3)
    x, info = least_squares_posterior(sc, z)
    np.testing.assert_allclose(res.trace.means[0][-1], x, rtol=0, atol=1e-9)
    np.testing.assert_allclose(res.trace.infos[0][-1], info, rtol=1e-9, atol=1e-9)
    np.testing.assert_allclose(mean(centralized.posterior(sc, z)), x, rtol=0, atol=1e-9)


# documented tolerances (docs/algorithms.md): gap to the centralized mean after 1000 steps, noise b = 1
GAP_TOLERANCE = {"ring": 1e-2, "line": 2e-2, "geometric": 1e-2, "grid": 1e-2, "circulant_1_2": 1e-2}


@pytest.mark.parametrize("graph, n", [("ring", 8), ("line", 8), ("geometric", 12), ("grid", 9), ("circulant_1_2", 8)])
@pytest.mark.parametrize("algorithm", ["marginal", "full"])
def test_distributed_means_converge_to_centralized(graph, n, algorithm):
    sc = make_scenario(graph, n, noise=1.0, seed=3, pooling=PAPER)  # the paper's algorithms
    T = 1000
    central = simulate(sc, "centralized", T, seed=1, record="own")
    res = simulate(sc, algorithm, T, seed=1, path="vectorized")
    mu, _ = metrics.own_estimates(res)
    gap = metrics.gap(mu, central.trace.own_means)
    assert gap[T] < GAP_TOLERANCE[graph]
    assert gap[T] < gap[100] / 3  # still shrinking
    cg = metrics.consensus_gap(res)
    assert cg.mean[T] < cg.mean[200] < cg.mean[50]
    assert cg.mean[T] < cg.mean[50] / 4
    assert cg.mean[T] < 5e-2


def test_marginal_on_complete_graph_is_full_state():
    """Every agent holds every variable: edge merging replaces the whole belief."""
    sc = make_scenario("complete", 8, noise=2.0)
    a = simulate(sc, "marginal", 50, seed=2, path="agents")
    b = simulate(sc, "full", 50, seed=2, path="agents")
    for i in range(8):
        np.testing.assert_allclose(a.final[i].info, b.final[i].info, rtol=1e-12)
        np.testing.assert_allclose(a.final[i].eta, b.final[i].eta, rtol=1e-12, atol=1e-9)


def _run_steps(sc, alg, ctxs, states, outboxes, z_steps):
    for zs in z_steps:
        inboxes = route(outboxes, sc.n)
        t = states[0].step
        pairs = [alg.step(c, s, inboxes[i], [] if zs is None else meas.for_agent(sc, zs, i, t))
                 for i, (c, s) in enumerate(zip(ctxs, states, strict=True))]
        states = [p[0] for p in pairs]
        outboxes = [p[1] for p in pairs]
    return states, outboxes


def test_standard_gabp_is_exact_on_a_tree():
    sc = make_scenario("line", 8, noise=2.0)
    T = 30
    z = meas.generate(sc, 4, T)
    alg = ALGORITHMS["gabp"]
    ctxs = agent_contexts(sc)
    init = [alg.init(c) for c in ctxs]
    states, _ = _run_steps(sc, alg, ctxs, [s for s, _ in init], [o for _, o in init], list(z) + [None] * 10)
    post = centralized.posterior(sc, z)
    for i in range(8):
        m_exp, c_exp = marginal_moments(post, i)
        b = alg.estimate(ctxs[i], states[i])
        np.testing.assert_allclose(mean(b)[0], m_exp, rtol=0, atol=1e-9)
        np.testing.assert_allclose(covariance(b), c_exp, rtol=1e-9, atol=1e-12)


def test_standard_gabp_means_are_exact_on_a_loopy_graph():
    sc = make_scenario("circulant_1_2", 8, noise=2.0)
    T = 30
    z = meas.generate(sc, 4, T)
    alg = ALGORITHMS["gabp"]
    ctxs = agent_contexts(sc)
    init = [alg.init(c) for c in ctxs]
    states, _ = _run_steps(sc, alg, ctxs, [s for s, _ in init], [o for _, o in init], list(z) + [None] * 300)
    post = centralized.posterior(sc, z)
    cov_gap = 0.0
    for i in range(8):
        m_exp, c_exp = marginal_moments(post, i)
        b = alg.estimate(ctxs[i], states[i])
        np.testing.assert_allclose(mean(b)[0], m_exp, rtol=0, atol=1e-8)
        cov_gap = max(cov_gap, float(np.max(np.abs(covariance(b) - c_exp))))
    assert cov_gap > 1e-6  # loopy BP variances are not exact (they are overconfident)


@pytest.mark.parametrize("graph, n", [("ring", 8), ("geometric", 15), ("complete", 6)])
def test_circular_bp_with_alpha_one_is_online_gabp(graph, n):
    sc = make_scenario(graph, n, noise=2.0, seed=1)
    a = simulate(sc, "cbp", 200, seed=6, options={"cbp_alpha": 1.0})
    b = simulate(sc, "gabp_online", 200, seed=6)
    for k in range(n):
        np.testing.assert_allclose(a.trace.infos[k], b.trace.infos[k], rtol=1e-12, atol=0)
        np.testing.assert_allclose(a.trace.means[k], b.trace.means[k], rtol=0, atol=1e-12)
    c = simulate(sc, "cbp", 20, seed=6, options={"cbp_alpha": 0.8})
    assert not np.allclose(c.trace.means[0], b.trace.means[0][:21])


def test_simulation_is_deterministic_for_a_seed():
    sc = make_scenario("geometric", 10, seed=2)
    for alg in ALGORITHMS:
        a = simulate(sc, alg, 15, seed=9, path="agents")
        b = simulate(sc, alg, 15, seed=9, path="agents")
        for x, y in zip(a.trace.infos, b.trace.infos, strict=True):
            np.testing.assert_array_equal(x, y)
    c = simulate(sc, "marginal", 15, seed=10)
    assert not np.array_equal(c.measurements, a.measurements)


@pytest.mark.parametrize("name", list(ALGORITHMS))
def test_a_rejected_step_leaves_the_state_untouched(name):
    sc = make_scenario("ring", 6)
    alg = ALGORITHMS[name]
    ctx = AgentContext.from_scenario(sc, 2)
    state, _ = alg.init(ctx)
    before = alg.estimate(ctx, state)
    snapshot = (before.info.copy(), before.eta.copy())
    others = {j: alg.init(AgentContext.from_scenario(sc, j))[1] for j in ctx.neighbors}
    inbox = {j: next(m for m in out if m.receiver == 2) for j, out in others.items()}
    stale = {j: Message(m.sender, m.receiver, m.step + 5, m.gaussian) for j, m in inbox.items()}
    with pytest.raises(StepInputError, match="step"):
        alg.step(ctx, state, stale, [])
    wrong = meas.Measurement(2, 5, 0, np.zeros(2), np.eye(2))
    with pytest.raises(StepInputError, match="not one of its own"):
        alg.step(ctx, state, inbox, [wrong])
    np.testing.assert_array_equal(alg.estimate(ctx, state).info, snapshot[0])
    np.testing.assert_array_equal(alg.estimate(ctx, state).eta, snapshot[1])
    new, _ = alg.step(ctx, state, inbox, meas.for_agent(sc, meas.generate_step(sc, 0, 0), 2, 0))
    np.testing.assert_array_equal(alg.estimate(ctx, state).info, snapshot[0])
    assert new.step == 1


def test_missing_neighbour_renormalizes_pooling_weights():
    sc = make_scenario("ring", 6)
    ctx = AgentContext.from_scenario(sc, 0)
    w = ctx.pooling_weights([1])
    assert set(w) == {0, 1}
    assert sum(w.values()) == pytest.approx(1.0)
    assert w[1] / w[0] == pytest.approx(sc.weights[0, 1] / sc.weights[0, 0])
    assert ctx.pooling_weights(list(ctx.neighbors)) == ctx.weights
    # a step with one marginal missing still gives a valid belief
    alg = ALGORITHMS["marginal"]
    state, _ = alg.init(ctx)
    m1 = next(m for m in alg.init(AgentContext.from_scenario(sc, 1))[1] if m.receiver == 0)
    new, _ = alg.step(ctx, state, {1: m1}, [])
    assert isinstance(alg.estimate(ctx, new), InfoGaussian)


def test_distributed_covariances_are_conservative_and_bp_is_honest():
    """NEES: geometric pooling divides information (conservative, NEES << d); tree GaBP ~ d."""
    sc = make_scenario("line", 8, noise=1.0)
    out = {}
    for alg in ("marginal", "gabp"):
        res = simulate(sc, alg, 300, seed=1, path="agents")
        mu, cov = metrics.own_estimates(res)
        out[alg] = metrics.nees(mu[100:], cov[100:], sc.positions)[:, 1:].mean()
    assert out["marginal"] < 1.0
    assert 1.0 < out["gabp"] < 3.5
