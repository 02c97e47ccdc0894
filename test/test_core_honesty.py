"""Heavy-ball pooling (``momentum``) and the honest reading ``covariance: causal``: the exactness of the
engines and the invariants, the causal reference against the exact posterior, and the covariance
against the exact posterior's on graphs none of it was tuned on (information matrices are
data-independent in the linear problem, so one run decides)."""

from __future__ import annotations

from dataclasses import replace

import numpy as np
import pytest

from dmsmd_ros.core import measurements as meas
from dmsmd_ros.core.algorithms import centralized, marginal
from dmsmd_ros.core.algorithms.base import heavy_ball_round, scenario_heavy_ball
from dmsmd_ros.core.causal import CausalReference, honest, inflation
from dmsmd_ros.core.gaussian import InfoGaussian, covariance, mean
from dmsmd_ros.core.momentum import PLAIN, HeavyBall, heavy_ball, mode_energy, resolve
from dmsmd_ros.core.pooling import CONSENSUS_ON_MEASUREMENTS, PoolingOptionsError, from_mapping
from dmsmd_ros.core.scenario import ScenarioError, dump_scenario, make_scenario, scenario_from_yaml
from dmsmd_ros.core.simulation import agent_contexts, route, simulate
from dmsmd_ros.core.vectorized import MarginalEngine, MomentumState

CM = CONSENSUS_ON_MEASUREMENTS
MOMENTUM = replace(CM, momentum="auto")
CAUSAL = replace(CM, covariance="causal")
#: graphs the rules were not tuned on (the benchmark's cells are other sizes and seeds)
HELD_OUT = [("geometric", 16, 5), ("grid", 12, 0), ("tree", 10, 0), ("ring", 12, 0), ("line", 7, 0)]


def _embedded(beliefs, n: int, d: int) -> tuple[np.ndarray, np.ndarray]:
    s, v = np.zeros((n * d, n * d)), np.zeros(n * d)
    for g in beliefs:
        idx = (np.array(g.var_ids)[:, None] * d + np.arange(d)).ravel()
        s[np.ix_(idx, idx)] += g.info
        v[idx] += g.eta
    return s, v


def test_the_new_options_are_validated_and_round_trip():
    assert from_mapping({"momentum": "auto", "covariance": "causal"}).momentum == "auto"
    assert from_mapping({"momentum": "0.4"}).momentum == 0.4
    for bad, key in [({"momentum": 1.5}, "momentum"), ({"momentum": "fast"}, "momentum"), ({"momentum": True},
                     "momentum"), ({"covariance": "exact"}, "covariance")]:
        with pytest.raises(PoolingOptionsError, match=f"estimation.{key}"):
            from_mapping(bad)
    sc = make_scenario("ring", 8, pooling=replace(MOMENTUM, covariance="causal"))
    back = scenario_from_yaml(dump_scenario(sc))
    assert back.pooling == sc.pooling and "momentum=auto" in sc.pooling.label()
    with pytest.raises(ScenarioError, match="covariance: causal needs relative"):
        make_scenario("circulant_1_2", 8, anchors=[0, 3, 5], measurement={"model": "range", "sigma": 0.1},
                      pooling=CAUSAL)


def test_the_heavy_ball_rule():
    """The closed-form mode energy is the sum of squares of the recursion; ``auto`` beats the plain round
    where mixing is slow and is the plain round on the complete graph (so CM stays exact there)."""
    for lam in (-0.4, 0.3, 0.95):
        for gamma, beta in ((1.0, 0.0), (1.3, 0.4), (1.0, 0.7)):
            lp = 1 + gamma * (lam - 1)
            p = [1.0, lp]
            for _ in range(4000):
                p.append((lp + beta) * p[-1] - beta * p[-2])
            assert mode_energy(np.array([lam]), gamma, beta)[0] == pytest.approx(np.sum(np.square(p)), rel=1e-9)
    assert not np.isfinite(mode_energy(np.array([0.5]), 1.0, 1.0)[0])
    assert heavy_ball(make_scenario("complete", 8).weights) == PLAIN
    ring = make_scenario("ring", 30).weights
    hb = heavy_ball(ring)
    lam = np.sort(np.linalg.eigvalsh(ring.toarray()))[:-1]
    assert hb.momentum > 0 and hb.relaxation >= 1
    assert mode_energy(lam, hb.relaxation, hb.momentum).sum() < 0.8 * mode_energy(lam, 1.0, 0.0).sum()
    assert np.min(np.diag(np.eye(30) + hb.relaxation * (ring.toarray() - np.eye(30)))) >= -1e-12
    assert resolve(0.0, ring) == PLAIN and resolve(0.3, ring) == HeavyBall(1.0, 0.3)


@pytest.mark.parametrize("algorithm", ["marginal", "full"])
@pytest.mark.parametrize("pooling", [MOMENTUM, replace(CM, momentum=0.6, rounds=2),
                                     replace(MOMENTUM, covariance="causal"),
                                     replace(MOMENTUM, estimate="updated", covariance="causal")],
                         ids=lambda p: p.label())
def test_vectorized_equals_the_step_functions_with_the_new_options(algorithm, pooling):
    sc = make_scenario("geometric", 11, noise=2.0, seed=6, pooling=pooling)
    a = simulate(sc, algorithm, 40, seed=3, path="agents")
    b = simulate(sc, algorithm, 40, seed=3, path="vectorized")
    for i in range(sc.n):
        np.testing.assert_allclose(a.trace.means[i], b.trace.means[i], rtol=0, atol=1e-12 * 40)
        np.testing.assert_allclose(a.trace.infos[i], b.trace.infos[i], rtol=1e-12, atol=1e-12)


def test_momentum_keeps_the_sums_and_reaches_the_centralized_mean_once_mixed():
    """Every heavy-ball round keeps sum_i E_i Lambda_i E_i^T and sum_i E_i eta_i (the velocities sum to
    zero); pooled until mixed, the means are the exact posterior's."""
    sc = make_scenario("geometric", 12, noise=1.0, seed=5, pooling=replace(MOMENTUM, rounds=3))
    assert scenario_heavy_ball(sc).active
    ctxs = agent_contexts(sc)
    states, outs = zip(*[marginal.init(c) for c in ctxs], strict=True)
    z = meas.generate(sc, 1, 4)
    for t in range(4):
        for _ in range(3):
            before = _embedded([s.belief for s in states], sc.n, sc.d)
            inbox = route(list(outs), sc.n)
            states, outs = zip(*[marginal.combine(c, s, inbox[i]) for i, (c, s) in enumerate(zip(ctxs, states,
                                                                                               strict=True))],
                               strict=True)
            after = _embedded([s.belief for s in states], sc.n, sc.d)
            np.testing.assert_allclose(after[0], before[0], rtol=0, atol=1e-10 * np.abs(before[0]).max())
            np.testing.assert_allclose(after[1], before[1], rtol=0, atol=1e-10 * np.abs(before[1]).max())
        states, outs = zip(*[marginal.adapt(c, s, meas.for_agent(sc, z[t], i, t))
                             for i, (c, s) in enumerate(zip(ctxs, states, strict=True))], strict=True)
    post = centralized.posterior(sc, z)
    s_sum, v_sum = _embedded([s.belief for s in states], sc.n, sc.d)
    np.testing.assert_allclose(s_sum, sc.n * post.info, rtol=0, atol=1e-9 * np.abs(post.info).max() * sc.n)
    np.testing.assert_allclose(v_sum, sc.n * post.eta, rtol=0, atol=1e-9 * np.abs(post.eta).max() * sc.n)
    eng = MarginalEngine(sc.with_options(pooling=MOMENTUM))
    for t in range(4):
        eng.step(z[t], 1.0)
    for _ in range(600):  # heavy-ball rounds mix in far fewer rounds than the plain ones' 3000
        eng.combine()
    mu_c = mean(post)
    for i in range(sc.n):
        g = eng.belief(i)
        np.testing.assert_allclose(mean(g), mu_c[list(g.var_ids)], rtol=0, atol=1e-9)
    assert eng.momentum.fallbacks == 0


def test_on_the_complete_graph_momentum_is_full_state_and_auto_is_exact():
    for pooling in (MOMENTUM, replace(CM, momentum=0.5)):
        sc = make_scenario("complete", 8, noise=2.0, pooling=pooling)
        a = simulate(sc, "marginal", 30, seed=2, path="agents")
        b = simulate(sc, "full", 30, seed=2, path="agents")
        for i in range(8):
            np.testing.assert_allclose(a.final[i].info, b.final[i].info, rtol=1e-12)
            np.testing.assert_allclose(a.trace.means[i], b.trace.means[i], rtol=0, atol=1e-12 * 30)
    sc = make_scenario("complete", 8, noise=2.0, pooling=MOMENTUM)
    run = simulate(sc, "marginal", 30, seed=2, record="own")
    exact = simulate(sc, "centralized", 30, seed=2, record="own").trace.own_means
    np.testing.assert_allclose(run.trace.own_means, exact, rtol=0, atol=1e-9)


def test_a_round_that_is_not_positive_definite_falls_back_to_the_plain_round():
    sc = make_scenario("ring", 6, pooling=replace(CM, momentum=0.9))
    ctx = agent_contexts(sc)[2]
    belief = marginal.init(ctx)[0].belief
    pooled = InfoGaussian(belief.var_ids, belief.info * 1.1, belief.eta * 1.1, belief.d)
    huge = (-5.0 * belief.info, np.zeros_like(belief.eta))
    out, velocity = heavy_ball_round(ctx, belief, pooled, huge)
    assert out is pooled and velocity is None
    out, velocity = heavy_ball_round(ctx, belief, pooled, None)  # from rest: the plain round's increment
    np.testing.assert_allclose(out.info, pooled.info)
    state = MomentumState(sc, 4, 4)
    info, eta = np.eye(2).ravel(), np.ones(4)
    blocks = [(np.array([0]), np.arange(4)[None], np.arange(2)[None], 2), (np.array([1]), np.arange(0)[None],
                                                                             np.arange(2, 4)[None], 0)]
    state.info[:] = -3.0 * np.eye(2).ravel()
    state.apply(info, eta, 0.1 * np.eye(2).ravel(), np.full(4, 0.5), blocks[:1], 4)
    assert state.fallbacks == 1 and np.all(state.info == 0)
    np.testing.assert_allclose(info, 1.1 * np.eye(2).ravel())


# ---------------------------------------------------------------------------------------------
# the causal reference and the honest reading


def test_the_causal_reference_is_below_the_exact_posterior_and_reaches_it():
    sc = make_scenario("geometric", 14, noise=2.0, seed=8)
    ref = CausalReference(sc, rounds=1)
    far = CausalReference(sc, rounds=20)
    z = np.zeros((25, len(sc.directed_edges), 2))
    for t in (0, 3, 10, 25):
        exact = centralized.posterior(sc, z[:t]).info
        for i in (1, 6, 13):
            gap = exact - ref.information(i, t)
            assert np.linalg.eigvalsh(gap).min() > -1e-9 * np.abs(exact).max()
            np.testing.assert_allclose(far.information(i, t), exact, rtol=0, atol=1e-9 * np.abs(exact).max())
    for i in (1, 13):  # the trajectory's sparse factorizations and eigenbasis against one dense solve per count
        covs, gains = ref.trajectory(i, 25)
        unit = np.zeros((sc.n * sc.d, sc.d))
        unit[i * sc.d + np.arange(sc.d), np.arange(sc.d)] = 1.0
        for t in range(26):
            np.testing.assert_allclose(covs[t], ref.own_covariance(i, t), rtol=1e-10, atol=1e-14)
            dense = np.linalg.solve(ref.information(i, t), unit)
            np.testing.assert_allclose(gains[t], dense, rtol=0, atol=1e-12 * np.abs(dense).max())
            np.testing.assert_allclose(ref.sparse_information(i, t).toarray(), ref.information(i, t), rtol=1e-15,
                                       atol=1e-15 * np.abs(ref.information(i, t)).max())
    # the updated reading knows the others' data one step later, its own as soon
    upd = CausalReference(sc, rounds=1, reading="updated")
    assert (upd.offsets(3) == ref.offsets(3) + (np.arange(14) != 3)).all()


def test_the_reading_scales_the_covariance_just_enough():
    p = np.diag([1.0, 4.0])
    assert inflation(p, np.diag([0.5, 2.0])) == 1.0
    assert inflation(p, np.diag([3.0, 2.0])) == pytest.approx(3.0)
    g = InfoGaussian((0, 1), np.array([[2.0, 0.5, 0, 0], [0.5, 1.0, 0, 0], [0, 0, 3, 1], [0, 0, 1, 2]]),
                     np.array([1.0, -1.0, 0.5, 0.0]), 2)
    ref = 2.0 * covariance(g)[:2, :2] + np.diag([0.3, 0.0])
    h = honest(g, 0, ref)
    np.testing.assert_allclose(mean(h), mean(g), rtol=1e-12)
    own = covariance(h)[:2, :2]
    assert np.linalg.eigvalsh(own - ref).min() > -1e-12 and np.linalg.eigvalsh(own - ref).min() < 1e-9
    assert honest(g, 0, 0.1 * ref) is g


def _kappa(covs: np.ndarray, exact: np.ndarray) -> np.ndarray:
    """``(T, n)`` lambda_max(P_exact, P): the smallest 1 + eps with P >= P_exact / (1 + eps)."""
    c = np.linalg.inv(np.linalg.cholesky(covs))
    m = c @ exact @ np.swapaxes(c, -1, -2)
    return np.linalg.eigvalsh(0.5 * (m + np.swapaxes(m, -1, -2)))[..., -1]


@pytest.mark.parametrize("kind, n, seed", HELD_OUT)
def test_the_causal_reading_is_never_below_the_exact_posterior_and_the_belief_is(kind, n, seed):
    """On held-out graphs, at every step from 10 on: consensus on measurements' own-position covariance
    is smaller than the exact posterior's for some agent by more than 5% (the overconfidence the reading
    exists for), the reading's never is — for CM and CM with momentum; the means are unchanged."""
    steps = 60
    sc = make_scenario(kind, n, noise=1.0, seed=seed)
    z = meas.generate(sc, 2, steps)
    exact = np.zeros((steps + 1, n, 2, 2))
    for t in range(steps + 1):
        post = covariance(centralized.posterior(sc, z[:t]))
        exact[t] = [post[2 * i: 2 * i + 2, 2 * i: 2 * i + 2] for i in range(n)]
    free = [i for i in range(n) if i not in sc.anchors]
    for pooling in (CM, MOMENTUM):
        belief = simulate(sc.with_options(pooling=pooling), "marginal", steps, seed=2, record="own", measurements=z)
        read = simulate(sc.with_options(pooling=replace(pooling, covariance="causal")), "marginal", steps, seed=2,
                        record="own", measurements=z)
        np.testing.assert_allclose(read.trace.own_means, belief.trace.own_means, rtol=0, atol=1e-9)
        assert _kappa(belief.trace.own_covs[10:, free], exact[10:, free]).max() > 1.05
        assert _kappa(read.trace.own_covs[10:, free], exact[10:, free]).max() <= 1.0 + 1e-9


def test_the_batch_command_takes_the_new_flags(tmp_path, capsys):
    from dmsmd_ros import batch

    out = tmp_path / "r.npz"
    assert batch.main(["--agents", "9", "--graph", "grid", "--steps", "12", "--algorithm", "marginal",
                       "--likelihood-scale", "n", "--split-prior", "--momentum", "auto", "--covariance", "causal",
                       "--out", str(out)]) == 0
    assert "momentum=auto covariance=causal" in capsys.readouterr().out
    assert batch.main(["--agents", "9", "--steps", "3", "--momentum", "2"]) == 2
    assert "--momentum" in capsys.readouterr().err


def test_the_engine_steps_many_streams_as_one_each():
    sc = make_scenario("geometric", 13, seed=3, pooling=replace(MOMENTUM, rounds=2))
    zs = np.stack([meas.generate(sc, s, 20) for s in range(3)])
    multi = MarginalEngine(sc, streams=3)
    singles = [MarginalEngine(sc) for _ in range(3)]
    for t in range(20):
        multi.step(zs[:, t], 1.0)
        for s, e in enumerate(singles):
            e.step(zs[s, t], 1.0)
    mu, cov = multi.own_moments()
    for s, e in enumerate(singles):
        one_mu, one_cov = e.own_moments()
        np.testing.assert_allclose(mu[s], one_mu, rtol=0, atol=1e-11)
        np.testing.assert_allclose(cov, one_cov, rtol=1e-10)
    with pytest.raises(ValueError, match="streams"):
        MarginalEngine(make_scenario("ring", 8, measurement={"model": "range", "sigma": 0.1},
                                     anchors=[0, 3, 5]), streams=2)
