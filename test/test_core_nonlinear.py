"""Nonlinear measurements (ranges, bearings, both): models, cubature, the GVI update, MAP, rigidity, scenarios.

Every numerical claim is checked against an exact answer: finite differences for the
derivatives, exact polynomial moments and a large Monte Carlo for the cubature rules, the
closed-form Bayes update for GVI with the linear model, the one-linear-solve posterior for the
MAP of relative positions.
"""

from __future__ import annotations

import re
from pathlib import Path

import numpy as np
import pytest

from dmsmd_ros.core import cubature, likelihoods, rigidity
from dmsmd_ros.core import measurements as meas
from dmsmd_ros.core.algorithms import centralized
from dmsmd_ros.core.gaussian import InfoGaussian, linear_gaussian_update, mean
from dmsmd_ros.core.gvi import GviOptions, expected_terms, pair_update, psd_projection
from dmsmd_ros.core.likelihoods.base import wrap_angle
from dmsmd_ros.core.map_estimate import batch_map
from dmsmd_ros.core.scenario import Prior, ScenarioError, dump_scenario, make_scenario, scenario_from_dict
from dmsmd_ros.core.simulation import simulate
from dmsmd_ros.core.step_size import StepSize

RANGE = {"model": "range", "sigma": 0.1}
BEARING = {"model": "bearing", "sigma": 0.05}
RANGE_BEARING = {"model": "range_bearing", "sigma_range": 0.1, "sigma_bearing": 0.05}
NONLINEAR = ("range", "bearing", "range_bearing")


def _random_pairs(rng: np.random.Generator, k: int) -> tuple[np.ndarray, np.ndarray]:
    xi = rng.uniform(-5, 5, (k, 2))
    xj = xi + rng.uniform(1, 4, (k, 1)) * np.stack([np.cos(a := rng.uniform(-np.pi, np.pi, k)), np.sin(a)], -1)
    return xi, xj


@pytest.mark.parametrize("name", NONLINEAR)
def test_derivatives_match_finite_differences(name):
    model = likelihoods.get(name)
    rng = np.random.default_rng(1)
    xi, xj = _random_pairs(rng, 20)
    m = model.z_dim(2)
    z = model.predict(xi, xj) + rng.normal(0, 0.2, (20, m))
    z = model.residual(z, np.zeros_like(z))
    w = np.broadcast_to(np.diag(rng.uniform(1, 10, m)), (20, m, m))
    x = np.concatenate([xi, xj], axis=1)
    h = 1e-6

    def ll(xx):
        return model.log_likelihood(z, w, xx[:, :2], xx[:, 2:])

    def grad(xx):
        return model.gradient(z, w, xx[:, :2], xx[:, 2:])

    num_grad = np.stack([(ll(x + h * e) - ll(x - h * e)) / (2 * h) for e in np.eye(4)], -1)
    np.testing.assert_allclose(model.gradient(z, w, xi, xj), num_grad, rtol=1e-6, atol=1e-6)
    num_hess = np.stack([(grad(x + h * e) - grad(x - h * e)) / (2 * h) for e in np.eye(4)], -1)
    np.testing.assert_allclose(model.hessian(z, w, xi, xj), num_hess, rtol=1e-5, atol=1e-5)
    # Gauss-Newton is positive semidefinite
    assert np.all(np.linalg.eigvalsh(model.gauss_newton(w, xi, xj)) > -1e-9)


def test_bearings_are_wrapped_to_minus_pi_pi():
    a = np.array([np.pi, -np.pi, 3 * np.pi, -3.5 * np.pi, 0.1])
    np.testing.assert_allclose(wrap_angle(a), [np.pi, np.pi, np.pi, 0.5 * np.pi, 0.1], atol=1e-15)
    model = likelihoods.get("bearing")
    # a residual across the cut: measured just above -pi, predicted just below pi
    r = model.residual(np.array([[-np.pi + 0.01]]), np.array([[np.pi - 0.01]]))
    np.testing.assert_allclose(r, [[0.02]], atol=1e-12)
    sc = make_scenario("complete", 6, anchors=[0, 1], measurement={"model": "bearing", "sigma": 0.5})
    z = meas.generate(sc, 3, 200)[..., 0]
    assert np.all(z > -np.pi) and np.all(z <= np.pi)


@pytest.mark.parametrize("rule, degree", [("spherical_radial", 3), ("unscented", 3), ("gauss_hermite3", 5),
                                          ("gauss_hermite5", 9), ("linearized", 1)])
def test_cubature_rules_are_exact_for_their_polynomial_degree(rule, degree):
    rng = np.random.default_rng(4)
    n = 4
    a = rng.standard_normal((n, n))
    cov = a @ a.T + np.eye(n)
    mu = rng.standard_normal(n)
    r = cubature.rule(rule, n)
    assert np.isclose(r.weights.sum(), 1.0)
    pts = cubature.sigma_points(mu, cov, r)
    np.testing.assert_allclose(r.weights @ pts, mu, atol=1e-12)
    if degree >= 2:
        centred = pts - mu
        np.testing.assert_allclose(np.einsum("k,ka,kb->ab", r.weights, centred, centred), cov, atol=1e-10)
    if degree >= 5:  # E[x_0^4] = 3 Sigma_00^2 (per-coordinate degree of the tensor rules)
        c = (pts - mu)[:, 0]
        assert np.isclose(r.weights @ c**4, 3 * cov[0, 0] ** 2, rtol=1e-10)



@pytest.mark.parametrize("rule", cubature.RULES)
def test_sigma_points_are_the_einsum_of_the_factor_bit_for_bit(rule):
    """Axis rules take their points as scaled columns of the factor: the same numbers (and signs of
    zero) as the general product ``L xi_k``, on stacked covariances."""
    rng = np.random.default_rng(7)
    a = rng.standard_normal((50, 4, 4))
    cov = a @ np.swapaxes(a, -1, -2) + np.eye(4)
    mu = rng.standard_normal((50, 4))
    mu[0] = 0.0
    r = cubature.rule(rule, 4)
    want = mu[..., None, :] + np.einsum("...ab,kb->...ka", cubature.factor(cov), r.points)
    got = cubature.sigma_points(mu, cov, r)
    assert np.array_equal(got, want) and np.array_equal(np.signbit(got), np.signbit(want))


def test_range_gauss_newton_terms_are_the_einsums_bit_for_bit():
    """The one-residual Gauss-Newton terms as broadcast products: the einsums' products in their order."""
    rng = np.random.default_rng(8)
    model = likelihoods.get("range")
    xi, xj = rng.standard_normal((30, 8, 2)) * 5, rng.standard_normal((30, 8, 2)) * 5
    z, w = rng.random((30, 1, 1)) * 10, np.full((30, 1, 1, 1), 1 / 0.15**2)
    grad, neg_hess = model.terms(z, w, xi, xj, exact=False)
    jac = model.jacobian(xi, xj)
    wr = np.einsum("...ab,...b->...a", w, model.residual(z, model.predict(xi, xj)))
    assert np.array_equal(grad, np.einsum("...ak,...a->...k", jac, wr))
    assert np.array_equal(neg_hess, np.einsum("...ak,...ab,...bl->...kl", jac, w, jac))

#: cubature against a Monte Carlo of 400,000 samples, for pairs whose position uncertainty is 10% of
#: their distance per coordinate: the largest error of E[grad log q] and of E[J^T W J], relative to
#: their largest entry, allowed per rule (on top of four Monte Carlo standard errors)
MC_TOLERANCE = {"spherical_radial": (0.08, 0.01), "unscented": (0.06, 0.01), "gauss_hermite3": (0.01, 0.002),
                "gauss_hermite5": (0.01, 0.002)}


@pytest.mark.parametrize("name", NONLINEAR)
@pytest.mark.parametrize("rule", list(MC_TOLERANCE))
def test_cubature_expectations_match_a_large_monte_carlo(name, rule):
    model = likelihoods.get(name)
    rng = np.random.default_rng(7)
    k = 4
    xi, xj = _random_pairs(rng, k)
    mu = np.concatenate([xi, xj], axis=1)
    dist = np.linalg.norm(xj - xi, axis=1)
    q, _ = np.linalg.qr(rng.standard_normal((k, 4, 4)))
    cov = np.einsum("kab,kb,kcb->kac", q, np.broadcast_to((0.1 * dist[:, None]) ** 2, (k, 4)), q)
    m = model.z_dim(2)
    z = model.residual(model.predict(xi, xj) + 0.05, np.zeros((k, m)))
    w = np.broadcast_to(np.eye(m) * 4.0, (k, m, m))
    g, p = expected_terms(model, z, w, mu, cov, GviOptions(rule=rule))
    chol = np.linalg.cholesky(cov)
    grads, gns = [], []
    for _ in range(2):  # 2 x 200,000 samples
        s = mu[:, None, :] + np.einsum("kab,ksb->ksa", chol, rng.standard_normal((k, 200_000, 4)))
        grad, gn = model.terms(z[:, None], w[:, None], s[..., :2], s[..., 2:], exact=False)
        grads.append(grad)
        gns.append(gn)
    grad, gn = np.concatenate(grads, axis=1), np.concatenate(gns, axis=1)
    n_mc = grad.shape[1]
    g_mc, p_mc = grad.mean(axis=1), gn.mean(axis=1)
    se_g, se_p = grad.std(axis=1).max() / np.sqrt(n_mc), gn.std(axis=1).max() / np.sqrt(n_mc)
    tol_g, tol_p = MC_TOLERANCE[rule]
    assert np.max(np.abs(g - g_mc)) <= tol_g * np.max(np.abs(g_mc)) + 4 * se_g
    assert np.max(np.abs(p - p_mc)) <= tol_p * np.max(np.abs(p_mc)) + 4 * se_p


@pytest.mark.parametrize("rule", cubature.RULES)
@pytest.mark.parametrize("iterations", [1, 3])
def test_gvi_with_the_linear_model_is_the_closed_form_bayes_update(rule, iterations):
    rng = np.random.default_rng(2)
    a = rng.standard_normal((6, 6))
    info = a @ a.T + 0.5 * np.eye(6)
    g = InfoGaussian((3, 5, 8), info, rng.standard_normal(6), 2)
    ms = [meas.Measurement(3, 5, 0, rng.standard_normal(2), np.array([[2.0, 0.3], [0.3, 1.0]])),
          meas.Measurement(3, 8, 0, rng.standard_normal(2), np.eye(2) * 0.5)]
    closed = g
    for m in ms:
        closed = linear_gaussian_update(closed, (m.observer, m.target), likelihoods.get("relative").jacobian(
            np.zeros(2), np.zeros(2)), np.linalg.inv(m.noise_cov), m.z, 0.7)
    groups = meas.measurement_groups(g, ms, lambda c: np.linalg.inv(c))
    info_gvi, eta_gvi = pair_update(g.info, g.eta, groups, 0.7, GviOptions(rule=rule, iterations=iterations))
    np.testing.assert_allclose(info_gvi, closed.info, rtol=0, atol=1e-10 * np.abs(closed.info).max())
    np.testing.assert_allclose(eta_gvi, closed.eta, rtol=0, atol=1e-10 * np.abs(closed.eta).max())


def test_psd_projection_keeps_only_the_non_negative_part():
    p = np.array([[[2.0, 0.0], [0.0, -1.0]]])
    np.testing.assert_allclose(psd_projection(p), [[[2.0, 0.0], [0.0, 0.0]]], atol=1e-15)


def _well_posed(spec=RANGE, **kw) -> object:
    return make_scenario("circulant_1_2", 8, anchors=[0, 3, 5], measurement=spec, prior=Prior(mean="centroid"), **kw)


@pytest.mark.parametrize("spec", [RANGE, BEARING, RANGE_BEARING], ids=lambda s: s["model"])
@pytest.mark.parametrize("algorithm", ["marginal", "full"])
@pytest.mark.parametrize("gvi", [GviOptions(), GviOptions(rule="gauss_hermite5"),
                                 GviOptions(rule="spherical_radial", hessian="exact_psd", iterations=3)],
                         ids=["default", "gh5", "exact_psd_iterated"])
def test_vectorized_equals_per_agent(spec, algorithm, gvi):
    if spec["model"] == "bearing" and gvi != GviOptions():
        # the wrapped bearing residual jumps by 2 pi where a cubature point crosses the cut at +-pi: two
        # implementations that differ in the last bit can put a point on either side, so agreement to
        # 1e-12 is checked with the default rule only (whose points stay clear of the cut here)
        pytest.skip("bearing: default rule only (see the comment)")
    sc = _well_posed(spec, gvi=gvi, step_size=StepSize("ramp", 1.0, 10))
    a = simulate(sc, algorithm, 40, seed=3, path="agents", record="none")
    b = simulate(sc, algorithm, 40, seed=3, path="vectorized", record="none")
    # 1e-12; the PSD projection's eigendecompositions, iterated, amplify last-bit differences to ~1e-11
    tol = 1e-12 if gvi.hessian == "gauss_newton" else 1e-10
    for ga, gb in zip(a.final, b.final, strict=True):
        np.testing.assert_allclose(gb.info, ga.info, rtol=0, atol=tol * np.abs(ga.info).max())
        np.testing.assert_allclose(gb.eta, ga.eta, rtol=0, atol=tol * np.abs(ga.eta).max())


def _expected_gradient_gain(separation: float) -> float:
    """How much a change of the pair mean moves the bearing's expected gradient ``g`` (its largest
    entry per metre of the change), the two points ``separation`` apart."""
    mean_pair = np.array([[15.0, 6.0, 15.0 + separation, 6.0]])
    cov = np.kron(np.array([[1.0, 1.0], [1.0, 1.0001]]), 0.01 * np.eye(2))[None]  # x_j - x_i known to 1 mm
    z, w = np.array([[0.3]]), np.array([[[1 / 0.05**2]]])
    step = np.array([[0.0, 0.0, 1e-13, -1e-13]])
    g0, _ = expected_terms(likelihoods.get("bearing"), z, w, mean_pair, cov, GviOptions())
    g1, _ = expected_terms(likelihoods.get("bearing"), z, w, mean_pair + step, cov, GviOptions())
    return float(np.abs(g1 - g0).max() / 1e-13)


def test_a_bearing_between_two_coinciding_estimates_amplifies_last_bit_differences():
    """The bearing's expected gradient moves like W / rho^2 with the pair mean: 5 m apart a change
    of the mean comes out ~10x, 5 mm apart (two agents' estimates collapsed onto each other in the
    observer's belief, as in a folded run) ~1e7x — the operation that turns the last-bit
    differences of the two paths into the drift measured below."""
    far, near = _expected_gradient_gain(5.0), _expected_gradient_gain(0.005)
    assert far < 1e2
    assert 1e5 < near / far < 1e7  # (5 m / 5 mm)^2 = 1e6


def test_in_a_folded_run_the_paths_agree_as_the_vectorized_path_agrees_with_itself():
    """mixed40 (held-out seed 100) from the anchors' centroid: a bearing pair collapses and the paths
    drift apart beyond 1e-12 — by as much as the vectorized engine drifts from itself when its
    information vectors change by 1e-15 (relative) after the first step.  The drift is the run's
    own sensitivity to the last bit, not an error of the batching (docs/algorithms.md)."""
    from dataclasses import replace

    from dmsmd_ros.bench import held_out, nonlinear
    from dmsmd_ros.core.initialization import resolve
    from dmsmd_ros.core.vectorized import MarginalEngine

    steps, seed = 20, 100
    options = {"pooling": nonlinear.DEFAULT_POOLING, "step_size": nonlinear.DEFAULT_STEP, "gvi": nonlinear.DEFAULT_GVI}
    sc = held_out.scenario(held_out.FAMILIES[0], seed, options)
    sc = sc.with_options(prior=replace(sc.prior, mean="centroid"))
    a = simulate(sc, "marginal", steps, seed, path="agents", record="none")
    b = simulate(sc, "marginal", steps, seed, path="vectorized", record="none")
    gap = max(float(np.abs(mean(ga) - mean(gb)).max()) for ga, gb in zip(a.final, b.final, strict=True))
    z = meas.generate(sc, seed, steps)
    resolved = resolve(sc, z)
    plain, nudged = MarginalEngine(resolved), MarginalEngine(resolved)
    for t in range(steps):
        plain.step(z[t], resolved.alpha(t))
        nudged.step(z[t], resolved.alpha(t))
        if t == 0:
            nudged.etas()[0] *= 1 + 1e-15 * np.random.default_rng(0).standard_normal(nudged.n_eta)
    own = float(np.abs(plain.own_moments(False)[0] - nudged.own_moments(False)[0]).max())
    assert own > 1e-10  # the run amplifies a 1e-15 change 1e5-fold: no implementation can promise 1e-12 here
    assert gap < 100 * own


@pytest.mark.parametrize("spec", [RANGE, BEARING], ids=lambda s: s["model"])
def test_marginal_equals_full_state_on_the_complete_graph(spec):
    sc = make_scenario("complete", 6, anchors=[0, 2, 4], measurement=spec, prior=Prior(mean="centroid"))
    a = simulate(sc, "marginal", 30, seed=1, path="agents", record="none")
    b = simulate(sc, "full", 30, seed=1, path="agents", record="none")
    for ga, gb in zip(a.final, b.final, strict=True):
        np.testing.assert_allclose(ga.info, gb.info, rtol=0, atol=1e-12 * np.abs(gb.info).max())
        np.testing.assert_allclose(ga.eta, gb.eta, rtol=0, atol=1e-12 * np.abs(gb.eta).max())


def test_the_map_of_relative_positions_is_the_exact_posterior_mean():
    sc = make_scenario("geometric", 15, noise=2.0, seed=3)
    z = meas.generate(sc, 1, 60)
    post = mean(centralized.posterior(sc, z))
    np.testing.assert_allclose(batch_map(sc, z).positions, post, rtol=0, atol=1e-9)


def test_the_map_of_a_well_posed_range_network_is_accurate_and_centralized_gvi_reaches_it():
    sc = _well_posed(gvi=GviOptions(iterations=3), step_size=StepSize("ramp", 1.0, 20))
    res = simulate(sc, "centralized", 300, seed=1, record="none")
    m = batch_map(sc, res.measurements)
    assert m.success
    map_err = np.linalg.norm(m.positions - sc.positions, axis=1).mean()
    assert map_err < 0.01
    gvi_mean = mean(res.final[0])
    assert np.linalg.norm(gvi_mean - m.positions, axis=1).mean() < 0.1 * map_err


def test_rigidity_check():
    assert not rigidity.check(make_scenario("ring", 8, anchors=[0, 1, 2], measurement=RANGE)).ok  # a flexible chain
    assert rigidity.check(make_scenario("circulant_1_2", 8, anchors=[0, 3, 5], measurement=RANGE)).ok
    assert rigidity.check(make_scenario("complete", 6, anchors=[0, 2, 4], measurement=RANGE)).ok
    assert not rigidity.check(make_scenario("ring", 8, anchors=[0, 4], measurement=BEARING)).identifiable
    assert rigidity.check(make_scenario("ring", 8)).ok
    w = rigidity.check(make_scenario("ring", 8, anchors=[0, 1, 2], measurement=RANGE))
    assert "not generically globally rigid" in " ".join(w.warnings(None))


BASE = {"agents": 4, "edges": [[0, 1], [1, 2], [2, 3], [0, 2], [1, 3]],
        "positions": [[0, 0], [10, 0], [10, 10], [0, 10]], "anchors": [0, 1, 2]}


def test_measurement_block_default_and_per_edge():
    sc = scenario_from_dict({**BASE, "measurement": {"model": "range", "sigma": 0.1,
                                                      "edges": {"0->1": {"model": "bearing", "sigma": 0.02},
                                                                "2->3": {"sigma": 0.5}}}})
    k01, k23, k10 = sc.edge_index[(0, 1)], sc.edge_index[(2, 3)], sc.edge_index[(1, 0)]
    assert sc.models[k01] == "bearing" and sc.models[k23] == "range" and sc.models[k10] == "range"
    np.testing.assert_allclose(sc.edge_noise(k01), [[0.02**2]])
    np.testing.assert_allclose(sc.edge_noise(k23), [[0.25]])
    back = scenario_from_dict(__import__("yaml").safe_load(dump_scenario(sc)))
    assert back.models == sc.models and np.array_equal(back.noise_cov, sc.noise_cov)
    z = meas.generate_step(sc, 0, 0)
    assert z.shape == (len(sc.directed_edges), 1)


@pytest.mark.parametrize("change, message", [
    ({"measurement": {"model": "sonar"}}, "unknown measurement model 'sonar'"),
    ({"measurement": {"model": "range", "sigma": 0}}, r"measurement\.sigma must be a positive number"),
    ({"measurement": {"model": "range", "sigma": -1}}, r"measurement\.sigma"),
    ({"measurement": {"model": "range", "sigma": 1.0e-6}}, r"measurement.*eigenvalues"),
    ({"measurement": {"model": "range", "noise": 1.0}}, "not a parameter of the range model"),
    ({"measurement": {"model": "range", "sigma": 0.1}, "anchors": [0, 1]}, "3 non-collinear anchors"),
    ({"measurement": {"model": "range", "sigma": 0.1}, "anchors": [0, 1, 2],
      "positions": [[0, 0], [10, 0], [20, 0], [0, 10]]}, "collinear"),
    ({"measurement": {"model": "bearing", "sigma": 0.1}, "anchors": [0]}, "2 anchors"),
    ({"measurement": {"model": "range", "sigma": 0.1, "edges": {"0->3": {"sigma": 1}}}}, "not neighbours"),
    ({"measurement": {"model": "range", "sigma": 0.1}, "noise": 1.0}, "give the noise inside measurement"),
    ({"gvi": {"rule": "simpson"}}, "gvi rule 'simpson'"),
    ({"gvi": {"iterations": 0}}, "gvi iterations"),
    ({"prior": {"mean": "somewhere"}}, "prior.mean"),
])
def test_bad_measurement_blocks_are_clear_errors(change, message):
    with pytest.raises(ScenarioError, match=message):
        scenario_from_dict({**BASE, **change})


def test_the_bp_algorithms_refuse_a_nonlinear_scenario():
    sc = _well_posed()
    for alg in ("gabp", "gabp_online", "cbp"):
        with pytest.raises(ValueError, match="supports only the relative-position model"):
            simulate(sc, alg, 2)


def test_prior_mean_at_the_anchors_centroid():
    sc = _well_posed()
    res = simulate(sc, "marginal", 0, record="full")
    mu = res.trace.means[1][0]  # agent 1 holds non-anchor variables at the centroid
    centroid = sc.positions[[0, 3, 5]].mean(axis=0)
    held = res.trace.var_ids[1]
    for k, v in enumerate(held):
        if v not in sc.anchors:
            np.testing.assert_allclose(mu[k], centroid, atol=1e-9)


@pytest.mark.slow
def test_hundred_thousand_range_steps_stay_positive_definite():
    from dmsmd_ros.core.vectorized import MarginalEngine

    sc = _well_posed()
    eng = MarginalEngine(sc, threads=1)
    for t in range(100_000):
        eng.step(meas.generate_step(sc, 5, t), 1.0)
        if (t + 1) % 20_000 == 0:
            for i in range(sc.n):
                g = eng.belief(i)
                assert np.all(np.isfinite(g.info)) and np.all(np.isfinite(g.eta))
                assert np.max(np.abs(g.info - g.info.T)) <= 1e-12 * np.max(np.abs(g.info))
                np.linalg.cholesky(g.info)  # positive definite, or this raises
    own = np.array([mean(eng.belief(i))[eng.belief(i).var_ids.index(i)] for i in range(sc.n)])
    assert np.linalg.norm(own - sc.positions, axis=1).mean() < 0.05


# ---- the initialization: distributed multilateration (core/initialization.py) --------------------

def _geo8(prior_mean: str = "auto", sigma: float = 0.1):
    """The benchmark's geo8-range-corners3: 8 agents on a random geometric graph, the agents nearest
    three corners as anchors; from one common prior mean every distributed run folds there."""
    return make_scenario("geometric", 8, seed=1, mean_degree=5.0, anchors=[4, 3, 0],
                         measurement={"model": "range", "sigma": sigma}, prior=Prior(mean=prior_mean),
                         gvi=GviOptions(iterations=3), step_size=StepSize("ramp", 1.0, 50))


def test_the_default_prior_mean_is_chosen_from_the_measurements():
    from dmsmd_ros.core.scenario import default_prior_mean

    assert default_prior_mean(["relative"]) == "zero"
    assert default_prior_mean(["bearing"]) == "multilateration"  # by triangulation
    assert default_prior_mean(["range"]) == "multilateration"
    assert default_prior_mean(["bearing", "range_bearing"]) == "multilateration"
    sc = _geo8()
    assert sc.prior.mean == "auto" and sc.prior.kind(sc.models) == "multilateration"
    assert "mean" not in sc.prior.to_dict()
    again = scenario_from_dict({**sc.to_dict(), "prior": {"mean": "multilateration"}})
    assert again.prior.mean == "multilateration"
    with pytest.raises(ScenarioError, match=r"prior\.mean must be one of"):
        scenario_from_dict({**sc.to_dict(), "prior": {"mean": "trilateration"}})
    linear = make_scenario("geometric", 8, seed=1)
    assert linear.prior.kind(linear.models) == "zero"


def test_multilateration_uses_only_local_information_and_lands_near_the_truth():
    from dmsmd_ros.core import initialization

    sc = _geo8()
    z = meas.generate(sc, 0, 5)
    init = initialization.multilateration(sc, z)
    free = [i for i in range(sc.n) if i not in sc.anchors]
    assert np.linalg.norm(init.positions[free] - sc.positions[free], axis=1).max() < 0.5
    np.testing.assert_array_equal(init.positions[list(sc.anchors)], sc.anchor_positions)
    assert init.dv_rounds <= sc.n and np.all(init.spread[free] > 0)
    # DV-distance: every agent reaches every anchor; an anchor is at distance 0, 0 hops from itself
    dist, hops, _ = initialization.dv_distance(sc, initialization.edge_ranges(sc, z[0]))
    assert np.all(np.isfinite(dist)) and np.all(hops[list(sc.anchors), np.arange(3)] == 0)


def test_the_multilateration_start_prevents_the_fold_of_a_common_start():
    """geo8: from the anchors' centroid marginal DMSMD folds (error > 1 m, the MAP's is < 0.01 m);
    from the distributed multilateration it does not."""
    z = meas.generate(_geo8("centroid"), 0, 60)
    folded = simulate(_geo8("centroid"), "marginal", 60, record="none", measurements=z)
    fixed = simulate(_geo8("multilateration"), "marginal", 60, record="none", measurements=z)
    free = [i for i in range(8) if i not in (4, 3, 0)]
    truth = _geo8().positions

    def err(res):
        own = np.array([mean(res.final[i])[res.final[i].var_ids.index(i)] for i in range(8)])
        return np.linalg.norm(own[free] - truth[free], axis=1).mean()

    best = batch_map(_geo8("multilateration"), z)
    map_err = np.linalg.norm(best.positions[free] - truth[free], axis=1).mean()
    assert map_err < 0.02
    assert err(folded) > 1.0
    assert err(fixed) < 2.0 * map_err


def test_vectorized_equals_per_agent_with_the_multilateration_prior():
    sc = _geo8()
    for algorithm in ("marginal", "full"):
        a = simulate(sc, algorithm, 15, seed=2, path="agents", record="none")
        b = simulate(sc, algorithm, 15, seed=2, path="vectorized", record="none")
        for ga, gb in zip(a.final, b.final, strict=True):
            np.testing.assert_allclose(gb.info, ga.info, rtol=0, atol=1e-12 * np.abs(ga.info).max())
            np.testing.assert_allclose(gb.eta, ga.eta, rtol=0, atol=1e-12 * np.abs(ga.eta).max())


def test_a_bearing_only_network_starts_from_the_triangulation():
    """Without ranges the start is the linear triangulation (n_ij^T (x_j - x_i) = 0, damped Jacobi
    rounds from the anchors' centroid), then joint Gauss-Newton steps on the bearings: on geo20 with
    bearings of sigma 0.01 every free agent starts within 1 m (the centroid is metres away), with a
    spread covering its error."""
    from dmsmd_ros.core import initialization

    base = make_scenario("geometric", 20, seed=1, mean_degree=5.0)
    from dmsmd_ros.bench.nonlinear import anchor_ids

    sc = make_scenario("geometric", 20, seed=1, mean_degree=5.0, anchors=anchor_ids("corners4", base.positions),
                       measurement={"model": "bearing", "sigma": 0.01}, prior=Prior(mean="multilateration"))
    init = initialization.multilateration(sc, meas.generate(sc, 0, 5))
    free = [i for i in range(sc.n) if i not in sc.anchors]
    err = np.linalg.norm(init.positions[free] - sc.positions[free], axis=1)
    centroid = np.linalg.norm(sc.anchor_positions.mean(axis=0) - sc.positions[free], axis=1)
    assert err.max() < 1.0 and centroid.mean() > 5.0
    assert np.all(init.spread[free] > err) and init.rivals == 0
    np.testing.assert_array_equal(init.positions[list(sc.anchors)], sc.anchor_positions)


def test_an_unresolved_prior_is_a_clear_error():
    from dmsmd_ros.core import initialization
    from dmsmd_ros.core.algorithms.base import AgentContext, prior_over

    sc = _geo8()
    with pytest.raises(ScenarioError, match="computed from the first measurements"):
        prior_over(AgentContext.from_scenario(sc, 1), sc.variables[1])
    resolved = initialization.resolve(sc, meas.generate(sc, 0, 5))
    g = prior_over(AgentContext.from_scenario(resolved, 1), resolved.variables[1])
    assert np.all(np.isfinite(g.info)) and np.all(np.diag(g.info) > 0)
    # with no measurement yet (a run of 0 steps): the anchors' centroid, weak
    assert simulate(sc, "marginal", 0, record="none").final


def _triangle_site(edges: list[list[int]]):
    """Three anchors (0, 1, 2) on a 10 m site and free agents 3 and 4, ranges with sigma 0.1."""
    return scenario_from_dict({
        "dmsmd_scenario": 1, "name": "reflections", "agents": 5, "dimension": 2, "edges": edges,
        "positions": [[0.0, 0.0], [10.0, 0.0], [5.0, 9.0], [5.0, 3.0], [7.0, 5.0]], "anchors": [0, 1, 2],
        "measurement": {"model": "range", "sigma": 0.1}})


def _exact(sc) -> np.ndarray:
    """Noise-free averaged measurements of ``sc`` (its true ranges)."""
    e = sc.directed_edges
    z = np.zeros((len(e), sc.z_width))
    z[:, 0] = np.linalg.norm(sc.positions[e[:, 1]] - sc.positions[e[:, 0]], axis=1)
    return z


def test_an_agent_mirrored_across_two_neighbours_is_reflected_back():
    """Agent 3 sits mirrored across the line through anchors 0 and 1 (its ranges to 0 and 1 fit
    exactly); its range to agent 4 decides, and the reflection search moves it back in one round.
    With all six ranges exact, nothing is left as a rival."""
    from dmsmd_ros.core import initialization

    sc = _triangle_site([[0, 3], [1, 3], [3, 4], [0, 4], [1, 4], [2, 4]])
    z_bar = _exact(sc)
    x = sc.positions.copy()
    x[3] = initialization.reflect(x[3], x[0], x[1])  # (5, -3)
    back, rival = initialization.reflection_search(sc, z_bar, x, steps=5)
    np.testing.assert_allclose(back, sc.positions, atol=1e-6)
    np.testing.assert_array_equal(rival, 0.0)


def test_a_reflection_the_data_cannot_decide_is_a_rival_that_the_spread_covers():
    """Agent 3 measures only anchors 0 and 1: its mirror image across their line fits as well.  The
    search reports the rival (the distance between the two, 6 m); the prior's spread is at least that;
    and the initialization used every step it may (doubling from STEPS up to MAX_STEPS) trying to
    decide."""
    from dmsmd_ros.core import initialization

    sc = _triangle_site([[0, 3], [1, 3], [0, 4], [1, 4], [2, 4]])
    x, rival = initialization.reflection_search(sc, _exact(sc), sc.positions.copy(), steps=5)
    np.testing.assert_allclose(x, sc.positions, atol=1e-9)
    assert rival[3] == pytest.approx(6.0, abs=1e-9) and rival[4] == 0.0
    z = meas.generate(sc, 0, 100)
    init = initialization.multilateration(sc, z)
    assert init.rivals == 1 and init.steps == min(initialization.MAX_STEPS, len(z))
    assert init.spread[3] >= 6.0 - 0.5 and init.spread[4] < 2.0
    assert init.rival[3] > 5.0 and np.count_nonzero(init.rival) == 1
    assert "1 agent(s) (3) between two positions" in init.warning()
    assert initialization.multilateration(sc, z[:12]).steps == 12  # never more steps than there are
    decided = _triangle_site([[0, 3], [1, 3], [3, 4], [0, 4], [1, 4], [2, 4]])
    init = initialization.multilateration(decided, meas.generate(decided, 0, 100))
    assert init.rivals == 0 and init.steps == initialization.STEPS and init.warning() is None


def test_a_run_keeps_the_start_it_began_from_and_the_batch_names_its_undecided_agents(tmp_path, capsys):
    """simulate returns the measurement-derived start it resolved (None for a given prior mean); the batch
    prints one warning line naming the agents the start left between two positions."""
    from dataclasses import replace

    from dmsmd_ros import batch

    sc = _triangle_site([[0, 3], [1, 3], [0, 4], [1, 4], [2, 4]])
    res = simulate(sc, "centralized", 20, 0)
    assert res.start is not None and res.start.rivals == 1
    np.testing.assert_array_equal(res.scenario.prior.points, res.start.positions)
    given = sc.with_options(prior=replace(sc.prior, mean="centroid"))
    assert simulate(given, "centralized", 5, 0).start is None
    path = tmp_path / "site.yaml"
    path.write_text(dump_scenario(sc))
    out = tmp_path / "r.npz"
    assert batch.main(["--scenario", str(path), "--steps", "20", "--algorithm", "marginal", "--out", str(out)]) == 0
    err = capsys.readouterr().err
    assert "warning: the start left 1 agent(s) (3) between two positions" in err


def test_the_uwb_network_starts_unfolded(monkeypatch):
    """scenarios/uwb20.yaml, sigma 0.1, seed 0: without the trilateration chain and the reflection search
    the refinement ends with agents 4 and 11 mirrored together, about 4.5 m from the truth (the batch
    MAP started there stays folded: a pair of agents that gradient steps cannot bring back); with
    either every free agent starts within 1 m."""
    from dmsmd_ros.core import initialization
    from dmsmd_ros.core.yamlio import load_file

    data = load_file(Path(__file__).resolve().parents[1] / "scenarios" / "uwb20.yaml")
    sc = scenario_from_dict({**data, "prior": {**data["prior"], "mean": "multilateration"}})
    z = meas.generate(sc, 0, 5)
    free = [i for i in range(sc.n) if i not in sc.anchors]
    init = initialization.multilateration(sc, z)
    assert np.linalg.norm(init.positions[free] - sc.positions[free], axis=1).max() < 1.0
    monkeypatch.setattr(initialization, "reflection_search", lambda sc, z_bar, x, steps, *rest:
                        (x, np.zeros(sc.n)))
    folded = initialization.multilateration(sc, z, chain=False)
    err = np.linalg.norm(folded.positions - sc.positions, axis=1)
    assert err[4] > 3.0 and err[11] > 3.0
    chained = initialization.multilateration(sc, z)  # the chain alone places them on the right side
    assert np.linalg.norm(chained.positions[free] - sc.positions[free], axis=1).max() < 1.0


# ---- a measurement stream given to simulate() is checked like the wire checks a message ----------

def _mixed20(bearing_model: dict | None = None):
    from dmsmd_ros.core.yamlio import load_file

    data = load_file(Path(__file__).resolve().parents[1] / "scenarios" / "mixed20.yaml")
    if bearing_model is not None:
        m = data["measurement"]
        data = {**data, "measurement": {**m, "edges": {k: bearing_model for k in m["edges"]}}}
    return scenario_from_dict(data)


@pytest.mark.parametrize("change, message", [
    (lambda z, kr, kb: z.__setitem__((2, kr, 0), -0.5), r"step 2, edge \d+->\d+: a range must be non-negative"),
    (lambda z, kr, kb: z.__setitem__((1, kb, 0), 4.0), r"step 1, edge \d+->\d+: a bearing must lie in"),
    (lambda z, kr, kb: z.__setitem__((0, kb, 0), np.nan), r"step 0, edge \d+->\d+: NaN, infinity"),
    (lambda z, kr, kb: z.__setitem__((2, kr, 0), 3e6), r"step 2, edge \d+->\d+: NaN, infinity or a magnitude"),
])
def test_simulate_rejects_a_given_stream_that_no_world_could_send(change, message):
    sc = _mixed20()
    z = meas.generate(sc, 0, 3)
    assert meas.stream_problem(sc, z) is None
    kr, kb = sc.models.index("range"), sc.models.index("bearing")
    change(z, kr, kb)
    with pytest.raises(ValueError, match=message):
        simulate(sc, "marginal", 3, measurements=z)
    assert re.search(message, meas.stream_problem(sc, z))


def test_a_narrower_model_leaves_zeros_in_the_wider_rows():
    sc = _mixed20({"model": "range_bearing", "sigma_range": 0.1, "sigma_bearing": 0.02})
    assert sc.z_width == 2
    z = meas.generate(sc, 0, 2)
    assert meas.stream_problem(sc, z) is None
    k = sc.models.index("range")
    z[1, k, 1] = 0.3
    assert re.search(r"step 1, edge .*: components beyond the model's 1 must be 0", meas.stream_problem(sc, z))
    z[1, k, 1] = 0.0
    kb = sc.models.index("range_bearing")
    z[0, kb, 1] = -3.5
    assert "a bearing must lie in" in meas.stream_problem(sc, z)
    assert meas.stream_problem(sc, z[:, :-1]).startswith("shape")


@pytest.mark.parametrize("name", ["relative", "range", "bearing", "range_bearing"])
def test_the_vectorized_z_check_agrees_with_the_per_row_check(name):
    model = likelihoods.get(name)
    m = model.z_dim(2)
    rows = np.random.default_rng(4).uniform(-5, 5, (400, m))
    rows[:4, -1] = [np.pi, -np.pi, 0.0, np.nextafter(np.pi, 4)]
    rows[4:8, 0] = [0.0, -0.0, -1e-300, np.pi]
    assert model.z_valid(rows).tolist() == [model.z_problem(r) is None for r in rows]


def test_the_joint_refinement_reaches_the_least_squares_optimum_where_the_refinement_stops_short():
    """geo20-range-random4 at sigma = 1, seed 8: the refinement (each agent against its neighbours held
    still) stops with a cluster of agents 1-5 m off, 1.6 m from the least-squares optimum of the
    averaged ranges; the joint Gauss-Newton steps, solved by block-Jacobi rounds, reach that optimum
    (scipy's Levenberg-Marquardt on every free position at once) to 1e-6."""
    from scipy.optimize import least_squares

    from dmsmd_ros.bench.nonlinear import CASES, build
    from dmsmd_ros.core import initialization as init

    sc = build(next(c for c in CASES if c.name == "geo20-range-random4"), 1.0)
    z_bar = init.mean_measurements(sc, meas.generate(sc, 8, 40))
    e = sc.directed_edges
    free = np.array([i not in sc.anchors for i in range(sc.n)])
    dist, hops, _ = init.dv_distance(sc, init.edge_ranges(sc, z_bar))
    x = sc.positions.copy()
    for i in np.flatnonzero(free):
        x[i] = init.multilaterate(sc.anchor_positions, dist[i], 1.0 / np.maximum(hops[i], 1.0) ** 2)
    x, _ = init.refine(sc, z_bar, x, init.ROUNDS)

    def residuals(v: np.ndarray) -> np.ndarray:
        y = x.copy()
        y[free] = v.reshape(-1, 2)
        model = likelihoods.get("range")
        res = model.residual(z_bar, model.predict(y[e[:, 0]], y[e[:, 1]]))[:, 0]
        return np.sqrt(sc.noise_information[:, 0, 0]) * res

    sol = least_squares(residuals, x[free].ravel(), method="lm", xtol=1e-15, ftol=1e-15, gtol=1e-15)
    optimum = x.copy()
    optimum[free] = sol.x.reshape(-1, 2)
    assert np.abs(x - optimum).max() > 1.0
    np.testing.assert_allclose(init.joint_refine(sc, z_bar, x, steps=40), optimum, rtol=0, atol=1e-6)


def test_the_bearing_start_reaches_the_least_squares_optimum_of_the_bearings():
    """geo20-bearing-corners4 at sigma = 0.1, seed 0: the triangulation weighs every bearing's linear
    equation alike and ends 1.8 m from the least-squares optimum of the averaged bearings (scipy's
    Levenberg-Marquardt); the joint Gauss-Newton steps on the bearings reach it (1e-6 in 160 steps).
    On uwb20 at sigma = 0.1, seed 7 (the seed that folded from the triangulation), the default start
    (20 joint steps) is as good as that optimum on average, where the triangulation is 2 m off."""
    from scipy.optimize import least_squares

    from dmsmd_ros.bench.nonlinear import CASES, build
    from dmsmd_ros.core import initialization as init

    model = likelihoods.get("bearing")
    for name, seed in (("geo20-bearing-corners4", 0), ("uwb20-bearing", 7)):
        sc = build(next(c for c in CASES if c.name == name), 0.1)
        z = meas.generate(sc, seed, init.STEPS)
        z_bar = init.mean_measurements(sc, z)
        e = sc.directed_edges
        free = np.array([i not in sc.anchors for i in range(sc.n)])
        tri = init.triangulate(sc, z_bar, init.ROUNDS)

        def residuals(v: np.ndarray, sc=sc, z_bar=z_bar, e=e, free=free, tri=tri) -> np.ndarray:
            y = tri.copy()
            y[free] = v.reshape(-1, 2)
            res = model.residual(z_bar, model.predict(y[e[:, 0]], y[e[:, 1]]))[:, 0]
            return np.sqrt(sc.noise_information[:, 0, 0]) * res

        sol = least_squares(residuals, tri[free].ravel(), method="lm", xtol=1e-15, ftol=1e-15, gtol=1e-15)
        optimum = tri.copy()
        optimum[free] = sol.x.reshape(-1, 2)

        def error(x: np.ndarray, sc=sc, free=free) -> float:
            return float(np.linalg.norm(x[free] - sc.positions[free], axis=1).mean())

        if seed == 0:
            assert np.abs(tri - optimum).max() > 1.0
            np.testing.assert_allclose(init.joint_refine(sc, z_bar, tri, steps=160), optimum, rtol=0, atol=1e-6)
        else:
            start = init.multilateration(sc, z).positions
            assert error(tri) > 5 * error(optimum) and error(start) < 1.1 * error(optimum)
            assert np.abs(init.multilateration(sc, z, joint=False).positions - tri).max() == 0


@pytest.mark.parametrize("name", ["range", "range_bearing"])
def test_generated_ranges_are_never_negative(name):
    """Two agents 0.05 m apart with sigma 0.5: about half the raw draws are below 0. The world sends
    what the agents accept (a range >= 0), so a draw below 0 is reported as 0."""
    model = likelihoods.get(name)
    m = model.z_dim(2)
    xi, xj = np.zeros((4000, 2)), np.tile([0.05, 0.0], (4000, 1))
    w = np.random.default_rng(2).standard_normal((4000, m))
    z = model.sample(xi, xj, np.broadcast_to(0.5 * np.eye(m), (4000, m, m)), w)
    assert (z[:, 0] == 0).mean() > 0.4 and model.z_valid(z).all()
    keep = z[:, 0] > 0
    np.testing.assert_allclose(z[keep, 0], 0.05 + 0.5 * w[keep, 0], rtol=0, atol=1e-15)


def test_every_generated_stream_passes_the_stream_check():
    sc = _mixed20({"model": "range_bearing", "sigma_range": 2.0, "sigma_bearing": 0.5})
    assert meas.stream_problem(sc, meas.generate(sc, 3, 50)) is None
