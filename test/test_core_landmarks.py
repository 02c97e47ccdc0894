"""Landmarks from known poses: the known-pose model, robust losses, the GVI expectations, the
landmark problem, its batch simulator and the batch MAP.

Checked against exact answers: finite differences for every derivative, a dense tensor
Gauss–Hermite quadrature (written here, independent of the package's rules) for the robust GVI
expectations, scipy's own Huber loss for the MAP's transformed residuals, the centralized GVI for
the marginal run where the two must coincide.
"""

from __future__ import annotations

from dataclasses import replace
from pathlib import Path

import numpy as np
import pytest
from scipy.optimize import least_squares

from dmsmd_ros.core import likelihoods, pooling
from dmsmd_ros.core import measurements as meas
from dmsmd_ros.core.algorithms import marginal
from dmsmd_ros.core.algorithms.base import StepInputError
from dmsmd_ros.core.gvi import GviOptions, expected_terms
from dmsmd_ros.core.landmarks import map_estimate, problem, run, synthetic
from dmsmd_ros.core.landmarks.observations import KnownPoseObservations, ObservationError, windows
from dmsmd_ros.core.robust import Loss, LossError, loss_from_yaml
from dmsmd_ros.core.scenario import ScenarioError, dump_scenario, make_scenario, scenario_from_yaml
from dmsmd_ros.core.simulation import simulate
from dmsmd_ros.datasets import mrclam

EXCERPT = Path(__file__).parent / "data" / "mrclam6_excerpt"
MODEL = likelihoods.model("pose_range_bearing")
LOSSES = [Loss(), Loss("huber"), Loss("huber", 0.7), Loss("student_t"), Loss("student_t", 2.5)]
NOISE = problem.noise_covariance(0.13, 0.008)


@pytest.fixture(scope="module")
def excerpt() -> tuple[KnownPoseObservations, np.ndarray]:
    log, ext = mrclam.load(EXCERPT)
    return ext.observations, log.landmark_positions


# ---- robust losses --------------------------------------------------------------------------------

@pytest.mark.parametrize("loss", LOSSES, ids=lambda x: x.label())
def test_loss_derivatives_match_finite_differences(loss):
    e = np.linspace(-6, 6, 241) + 1e-3  # off the Huber kink by less than the step of the grid
    h = 1e-6
    np.testing.assert_allclose(loss.psi(e), (loss.rho(e + h) - loss.rho(e - h)) / (2 * h), rtol=1e-6, atol=1e-6)
    np.testing.assert_allclose(loss.weight(e) * e, loss.psi(e), rtol=1e-12)
    away = np.abs(np.abs(e) - (loss.parameter or 0)) > 1e-4
    num = (loss.psi(e + h) - loss.psi(e - h)) / (2 * h)
    np.testing.assert_allclose(loss.curvature(e)[away], num[away], rtol=1e-5, atol=1e-6)
    assert np.all(loss.weight(e) <= loss.max_weight + 1e-15) and loss.weight(np.zeros(1))[0] == loss.max_weight


def test_losses_are_parsed_and_checked():
    assert loss_from_yaml("huber") == Loss("huber", 1.345)
    assert loss_from_yaml({"kind": "student_t", "nu": 5}) == Loss("student_t", 5.0)
    for bad in ("cauchy", {"kind": "huber", "nu": 3}, {"kind": "huber", "k": -1}, {"kind": "student_t", "nu": "x"}, 3):
        with pytest.raises(LossError):
            loss_from_yaml(bad)


# ---- the known-pose model ---------------------------------------------------------------------------

def _sightings(rng: np.random.Generator, k: int) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    pose = np.concatenate([rng.uniform(-5, 5, (k, 2)), rng.uniform(-np.pi, np.pi, (k, 1))], axis=1)
    a = rng.uniform(-np.pi, np.pi, k)
    point = pose[:, :2] + rng.uniform(1, 5, (k, 1)) * np.stack([np.cos(a), np.sin(a)], -1)
    z = MODEL.predict(pose, point) + rng.normal(0, [0.3, 0.05], (k, 2))
    return pose, point, MODEL.residual(z, np.zeros_like(z))


@pytest.mark.parametrize("loss", LOSSES, ids=lambda x: x.label())
def test_known_pose_derivatives_match_finite_differences(loss):
    rng = np.random.default_rng(3)
    pose, point, z = _sightings(rng, 30)
    w = np.broadcast_to(np.diag([1 / 0.13**2, 1 / 0.008**2]) * 1e-3, (30, 2, 2))
    h = 1e-6

    def ll(x):
        return MODEL.log_likelihood(z, w, pose, x, loss)

    grad, neg_hess = MODEL.terms(z, w, pose, point, exact=True, loss=loss)
    num = np.stack([(ll(point + h * e) - ll(point - h * e)) / (2 * h) for e in np.eye(2)], -1)
    np.testing.assert_allclose(grad, num, rtol=1e-5, atol=1e-6)

    def g(x):
        return MODEL.terms(z, w, pose, x, exact=True, loss=loss)[0]

    num_h = np.stack([(g(point + h * e) - g(point - h * e)) / (2 * h) for e in np.eye(2)], -1)
    np.testing.assert_allclose(-neg_hess, num_h, rtol=1e-4, atol=1e-4 * np.abs(num_h).max())
    # the reweighted Gauss–Newton form: J^T S^T diag(w(e)) S J, PSD
    _, gn = MODEL.terms(z, w, pose, point, exact=False, loss=loss)
    s = np.sqrt(w[0].diagonal())
    e = s * MODEL.residual(z, MODEL.predict(pose, point))
    jac = MODEL.jacobian(pose, point)
    expect = np.einsum("kai,ka,kaj->kij", jac, loss.weight(e) * s**2, jac)
    np.testing.assert_allclose(gn, expect, rtol=1e-12, atol=1e-12 * np.abs(expect).max())
    assert np.all(np.linalg.eigvalsh(gn) >= -1e-9 * np.abs(gn).max())


def test_initial_point_inverts_the_model():
    rng = np.random.default_rng(4)
    pose, point, _ = _sightings(rng, 10)
    np.testing.assert_allclose(MODEL.initial_point(pose, MODEL.predict(pose, point)), point, atol=1e-12)


def _dense_expectation(z, w, pose, mean, cov, loss, exact, order=60):
    """E[grad] and E[-Hess or P_GN] under N(mean, cov) by an order x order tensor Gauss–Hermite rule."""
    x, wt = np.polynomial.hermite_e.hermegauss(order)
    wt = wt / wt.sum()
    pts = np.stack(np.meshgrid(x, x, indexing="ij"), -1).reshape(-1, 2)
    ww = np.outer(wt, wt).ravel()
    chol = np.linalg.cholesky(cov)
    out_g, out_p = [], []
    for k in range(len(z)):
        s = mean[k] + pts @ chol[k].T
        grad, p = MODEL.terms(z[k][None], w[k][None], pose[k][None], s, exact=exact, loss=loss)
        out_g.append(np.einsum("q,qa->a", ww, grad))
        out_p.append(np.einsum("q,qab->ab", ww, p))
    return np.array(out_g), np.array(out_p)


#: (loss, covariance scale, Hessian form) -> rule -> the largest relative error allowed against the
#: dense quadrature (measured errors, about 1.5x below).  A robust weight varies with the residual, so
#: a rule of low degree is accurate only where the belief is narrow next to the noise (scale 2e-4:
#: about 1.5 cm against sigma_range 0.13 m, the regime of a landmark after a few sightings); the
#: Gaussian loss's integrand is smooth at any width.  The exact Hessians are harder: Huber's has a
#: step (rho'' jumps from 1 to 0 at k), Student-t's turns negative in the tails, and only the 25-point
#: rule comes near them (the low-degree rules are off by a third) — why the Gauss–Newton (IRLS) form
#: is the one to use with a robust loss.
QUADRATURE_TOLERANCE = {
    ("gaussian", 2e-2, "gauss_newton"): {"gauss_hermite5": 1e-3, "spherical_radial": 0.14, "unscented": 0.08},
    ("gaussian", 2e-2, "exact_psd"): {"gauss_hermite5": 1e-3, "spherical_radial": 0.14, "unscented": 0.08},
    ("huber", 2e-4, "gauss_newton"): {"gauss_hermite5": 0.02, "spherical_radial": 0.08, "unscented": 0.05},
    ("huber", 2e-4, "exact_psd"): {"gauss_hermite5": 0.11},
    ("student_t", 2e-4, "gauss_newton"): {"gauss_hermite5": 0.002, "spherical_radial": 0.05, "unscented": 0.05},
    ("student_t", 2e-4, "exact_psd"): {"gauss_hermite5": 0.002},
}


@pytest.mark.parametrize("case", list(QUADRATURE_TOLERANCE), ids=lambda c: f"{c[0]}-{c[1]:g}-{c[2]}")
def test_robust_gvi_expectations_match_a_dense_quadrature(case):
    """The cubature's expectations of the robust gradient and information under the Gaussian, against
    a 100 x 100 Gauss–Hermite quadrature of the same pointwise terms."""
    kind, scale, hessian = case
    loss = Loss(kind)
    rng = np.random.default_rng(5)
    k = 6
    pose, point, z = _sightings(rng, k)
    w = np.broadcast_to(np.diag([1 / 0.13**2, 1 / 0.02**2]), (k, 2, 2))
    a = rng.standard_normal((k, 2, 2))
    cov = scale * (np.einsum("kab,kcb->kac", a, a) + 0.2 * np.eye(2))
    g_ref, p_ref = _dense_expectation(z, w, pose, point, cov, loss, exact=hessian != "gauss_newton", order=100)
    if hessian == "exact_psd":
        from dmsmd_ros.core.gvi import psd_projection

        p_ref = psd_projection(p_ref)
    for rule, tol in QUADRATURE_TOLERANCE[case].items():
        g, p = expected_terms(MODEL, z, w, point, cov, GviOptions(rule=rule, hessian=hessian, loss=loss), pose)
        err_g = np.abs(g - g_ref) / np.abs(g_ref).max(axis=1, keepdims=True)
        err_p = np.abs(p - p_ref) / max(np.abs(p_ref).max(), 1e-300)
        assert err_g.max() <= tol and err_p.max() <= tol, (rule, err_g.max(), err_p.max())


# ---- observations and windows --------------------------------------------------------------------

def test_windows_cut_the_stream_by_time(excerpt):
    obs, _ = excerpt
    w = windows(obs, 2.5)
    step = np.floor((obs.times - obs.times[0]) / 2.5).astype(int)
    assert w.steps == step.max() + 1
    np.testing.assert_array_equal(w.step_of_measurement, step)
    assert any(w.offsets[t] == w.offsets[t + 1] for t in range(w.steps))  # pooling-only steps exist
    with pytest.raises(ObservationError):
        windows(obs, 0.0)


def test_sightings_are_the_first_in_time(excerpt):
    obs, _ = excerpt
    first = obs.sightings(3, per_agent=True)
    for a, v in [(0, 10), (2, 4), (4, 13)]:
        ks = np.flatnonzero((obs.agents == a) & (obs.variables == v))[:3]
        np.testing.assert_array_equal(first[a, v, : len(ks)], ks)
    assert np.all(obs.first_sightings == first[..., 0])


def test_observations_are_validated():
    good = dict(times=[0.0, 1.0], agents=[0, 1], variables=[0, 0], poses=np.zeros((2, 3)), z=np.ones((2, 2)))
    KnownPoseObservations(2, 1, **good)
    for key, value in (("times", [1.0, 0.0]), ("agents", [0, 2]), ("variables", [0, 1]),
                       ("z", [[1.0, np.nan], [1.0, 1.0]])):
        with pytest.raises(ObservationError):
            KnownPoseObservations(2, 1, **{**good, key: value})


# ---- the problem --------------------------------------------------------------------------------

def test_holding_rules(excerpt):
    obs, _ = excerpt
    base = problem.LandmarkProblem(obs, problem.agent_graph("complete", 5), NOISE)
    seen = [tuple(np.unique(obs.variables[obs.agents == a]).tolist()) for a in range(5)]
    assert base.variables == tuple(seen) and base.variables_at(0) == tuple(seen)  # complete graph: no relays
    assert not base.relays.any()
    assert base.with_options(holding="all").variables == (tuple(range(15)),) * 5
    fs = base.with_options(holding="first_sight")
    own = obs.sightings(problem.INITIAL_SIGHTINGS, per_agent=True)
    step = fs.windows.step_of_measurement
    for a in range(5):
        for v in seen[a]:
            assert fs.entry_steps[a, v] == step[own[a, v].max()]
    assert fs.variables == tuple(seen)
    assert len(fs.holding_changes) > 2


def test_relays_join_split_holders():
    import networkx as nx

    ring = nx.cycle_graph(6)
    assert problem.connect_holders(ring, {0, 2}) == {0, 1, 2}
    assert problem.connect_holders(ring, {0, 3}) == {0, 1, 2, 3}  # ties: the path through the smaller ids
    three = problem.connect_holders(ring, {1, 3, 5})  # two relays, either way round
    assert len(three) == 5 and {1, 3, 5} <= three and nx.is_connected(ring.subgraph(three))
    assert problem.connect_holders(ring, {4}) == {4} and problem.connect_holders(ring, set()) == set()


def test_first_sight_on_a_ring_gets_relays(excerpt):
    """On a ring, robots that hold a landmark by the rule can be split: relays join them, every step."""
    obs, _ = excerpt
    p = problem.LandmarkProblem(obs, problem.agent_graph("ring", 5), NOISE, holding="first_sight")
    import networkx as nx

    ring = nx.cycle_graph(5)
    grew = 0
    for _, sets in p.holding_changes:
        for v in range(15):
            holders = [i for i in range(5) if v in sets[i]]
            assert not holders or nx.is_connected(ring.subgraph(holders))
            own = {i for i in holders if p.entry_steps[i, v] >= 0}
            grew += len(holders) > len(own)
    assert grew > 0  # the excerpt needs relays at some step
    m = run.run(p, "marginal", record=False)
    assert np.all(np.isfinite(m.final_means[~np.isnan(m.final_means)]))


def test_contexts_drop_neighbours_that_share_nothing(excerpt):
    obs, _ = excerpt
    p = problem.LandmarkProblem(obs, problem.agent_graph("complete", 5), NOISE)
    xs = [(0, 1), (1, 2), (5,), (0, 5), ()]
    ctxs = p.contexts(xs)
    assert ctxs[4] is None
    assert ctxs[0].neighbors == (1, 3) and ctxs[2].neighbors == (3,)
    for c in ctxs[:4]:
        assert abs(sum(c.weights.values()) - 1.0) < 1e-12
        assert all(set(c.shared[j]) == set(c.variables) & set(xs[j]) for j in c.neighbors)


def test_a_problem_refuses_bad_settings(excerpt):
    obs, _ = excerpt
    edges = problem.agent_graph("complete", 5)
    for kw, msg in ((dict(holding="some"), "holding"), (dict(noise_cov=np.eye(3)), "2x2"),
                    (dict(noise_cov=np.diag([-1.0, 1.0])), "positive definite"), (dict(model="range"), "model"),
                    (dict(edges=((0, 1), (2, 3), (3, 4))), "disconnected")):
        with pytest.raises(problem.LandmarkProblemError, match=msg):
            problem.LandmarkProblem(obs, **{"edges": edges, "noise_cov": NOISE, **kw})
    with pytest.raises(problem.LandmarkProblemError, match="never sighted"):
        problem.LandmarkProblem(obs.select(obs.variables != 3), edges, NOISE)


def test_a_known_pose_measurement_must_be_of_a_held_landmark(excerpt):
    obs, _ = excerpt
    p = problem.LandmarkProblem(obs, problem.agent_graph("complete", 5), NOISE)
    ctx = p.contexts([(0, 1)] * 5)[0]
    state, _ = marginal.init(ctx)
    state = replace(state, round=1, sent={})
    z = meas.Measurement(0, 7, 0, np.array([2.0, 0.1]), NOISE, "pose_range_bearing", np.zeros(3))
    with pytest.raises(StepInputError, match="variable it holds"):
        marginal.adapt(ctx, state, [z])
    no_pose = meas.Measurement(0, 1, 0, np.array([2.0, 0.1]), NOISE, "pose_range_bearing")
    with pytest.raises(StepInputError):
        marginal.adapt(ctx, state, [no_pose])


# ---- runs ----------------------------------------------------------------------------------------

@pytest.mark.parametrize("loss", [Loss(), Loss("huber")], ids=lambda x: x.label())
def test_marginal_on_the_complete_graph_is_centralized_gvi(excerpt, loss):
    """Consensus on measurements with one GVI iteration: every robot pools to the same Gaussian, each
    adds n times its own expectations at that Gaussian, and the next pool averages them — the
    centralized update, step for step."""
    obs, _ = excerpt
    p = problem.LandmarkProblem(obs, problem.agent_graph("complete", 5), NOISE, holding="all",
                                gvi=GviOptions(loss=loss), pooling=pooling.CONSENSUS_ON_MEASUREMENTS)
    c = run.run(p, "centralized")
    m = run.run(p, "marginal")
    scale = np.abs(c.means[0]).max()
    for a in range(5):
        np.testing.assert_allclose(m.means[a], c.means[0], rtol=0, atol=1e-9 * scale)
        np.testing.assert_allclose(m.covs[a, 1:], c.covs[0, 1:], rtol=1e-7, atol=1e-12)


def test_first_sight_grows_the_beliefs_and_stays_close_to_centralized(excerpt):
    obs, truth = excerpt
    p = problem.LandmarkProblem(obs, problem.agent_graph("complete", 5), NOISE, holding="first_sight")
    m = run.run(p, "marginal")
    c = run.run(p, "centralized")
    for a in range(5):
        held = list(p.variables[a])
        assert [v for v in range(15) if not np.isnan(m.final_means[a, v, 0])] == held
        first = p.entry_steps[a][held].min()
        assert np.all(np.isnan(m.means[a, : first, held[0]]))  # nothing before the first entry
    err_c = np.sqrt(np.mean(np.sum((c.final_means[0] - truth) ** 2, -1)))
    for a in range(5):
        held = list(p.variables[a])
        err = np.sqrt(np.mean(np.sum((m.final_means[a, held] - truth[held]) ** 2, -1)))
        err_ch = np.sqrt(np.mean(np.sum((c.final_means[0, held] - truth[held]) ** 2, -1)))
        assert err <= 1.25 * err_ch + 0.005, a
    assert err_c < 0.1


def test_ring_marginal_reaches_the_centralized_estimate(excerpt):
    obs, _ = excerpt
    p = problem.LandmarkProblem(obs, problem.agent_graph("ring", 5), NOISE, gvi=GviOptions(loss=Loss("huber")))
    c = run.run(p, "centralized", record=False)
    m = run.run(p, "marginal", record=False)
    for a in range(5):
        held = list(p.variables[a])
        gap = np.linalg.norm(m.final_means[a, held] - c.final_means[0, held], axis=-1)
        assert np.max(gap) < 0.01
    assert m.floats_sent.sum() > 0


# ---- the MAP -------------------------------------------------------------------------------------

def test_map_residual_jacobian_matches_finite_differences(excerpt):
    obs, _ = excerpt
    p = problem.LandmarkProblem(obs.select(np.arange(0, len(obs), 6)), problem.agent_graph("complete", 5), NOISE,
                                holding="all", gvi=GviOptions(loss=Loss("student_t")))
    res, jac, pts = map_estimate.objective(p)
    x = pts.ravel() + 0.01
    h = 1e-6
    num = np.stack([(res(x + h * e) - res(x - h * e)) / (2 * h) for e in np.eye(x.size)], 1)
    np.testing.assert_allclose(jac(x).toarray(), num, rtol=1e-5, atol=1e-6 * np.abs(num).max())
    assert 0.5 * np.sum(res(x) ** 2) > 0


def test_robust_map_matches_scipy_huber(excerpt):
    """The transformed residuals minimize the Huber objective: scipy's own Huber loss on the plain
    whitened residuals finds the same landmarks (the weak prior's residuals stay inside k)."""
    obs, _ = excerpt
    p = problem.LandmarkProblem(obs.select(np.arange(0, len(obs), 3)), problem.agent_graph("complete", 5), NOISE,
                                gvi=GviOptions(loss=Loss("huber")))
    ours = map_estimate.batch_map(p, prior="weak", restarts=1)
    res_gauss, jac_gauss, pts = map_estimate.objective(p, prior="weak", loss=Loss())
    ref = least_squares(res_gauss, pts.ravel(), jac=jac_gauss, loss="huber", f_scale=1.345, method="trf",
                        tr_solver="lsmr", xtol=1e-12, ftol=1e-12)
    np.testing.assert_allclose(ours.positions.ravel(), ref.x, atol=2e-5)
    assert len(ours.costs) == 2 and ours.cost == min(ours.costs)


def test_centralized_gvi_is_as_good_as_the_map(excerpt):
    """One pass of GVI against the optimum of every sighting at once: the Gaussian estimates agree
    within a centimetre; the robust ones differ more (GVI weighs each sighting once, under the belief of
    its step, the MAP re-weighs every sighting at the optimum), but their errors are alike."""
    obs, truth = excerpt
    for loss in (Loss(), Loss("huber")):
        p = problem.LandmarkProblem(obs, problem.agent_graph("complete", 5), NOISE, gvi=GviOptions(loss=loss))
        c = run.run(p, "centralized", record=False)
        mp = map_estimate.batch_map(p, restarts=0)
        if not loss.robust:
            assert np.max(np.linalg.norm(c.final_means[0] - mp.positions, axis=-1)) < 0.01
        rmse_c = np.sqrt(np.mean(np.sum((c.final_means[0] - truth) ** 2, -1)))
        rmse_map = np.sqrt(np.mean(np.sum((mp.positions - truth) ** 2, -1)))
        assert rmse_c <= 1.1 * rmse_map, (loss.label(), rmse_c, rmse_map)


# ---- simulated outliers --------------------------------------------------------------------------

def test_robust_losses_reject_injected_outliers():
    team = synthetic.simulate_team(11, robots=4, landmarks=8, duration=240.0, outliers=0.05, layout="uniform")
    assert 0.03 < team.outlier.mean() < 0.07
    errors = {}
    for loss in (Loss(), Loss("huber"), Loss("student_t")):
        p = problem.LandmarkProblem(team.observations, problem.agent_graph("ring", 4),
                                    problem.noise_covariance(0.1, 0.01), gvi=GviOptions(loss=loss))
        m = run.run(p, "marginal", record=False)
        errors[loss.kind] = np.nanmax(np.sqrt(np.nanmean(np.sum((m.final_means - team.landmarks) ** 2, -1), -1)))
    assert errors["huber"] < 0.6 * errors["gaussian"] and errors["student_t"] < 0.6 * errors["gaussian"]


def test_the_simulator_is_deterministic():
    a = synthetic.simulate_team(3, duration=60.0)
    b = synthetic.simulate_team(3, duration=60.0)
    np.testing.assert_array_equal(a.observations.z, b.observations.z)
    assert not np.array_equal(a.observations.z, synthetic.simulate_team(4, duration=60.0).observations.z)


# ---- the loss of a localization scenario -------------------------------------------------------------

def test_a_scenario_file_carries_the_loss():
    s = make_scenario("ring", 6, measurement={"model": "range", "sigma": 0.1}, anchors=[0, 2, 4],
                      gvi=GviOptions(loss=Loss("student_t", 5.0)))
    back = scenario_from_yaml(dump_scenario(s))
    assert back.gvi.loss == Loss("student_t", 5.0)
    with pytest.raises(ScenarioError, match="closed-form"):
        make_scenario("ring", 6, gvi=GviOptions(loss=Loss("huber")))
    with pytest.raises(ScenarioError, match=r"gvi\.loss"):
        scenario_from_yaml(dump_scenario(s).replace("nu: 5.0", "nu: -5.0"))


def test_a_robust_range_network_runs():
    s = make_scenario("ring", 6, measurement={"model": "range", "sigma": 0.1}, anchors=[0, 2, 4],
                      gvi=GviOptions(loss=Loss("huber")))
    r = simulate(s, "marginal", 20, seed=1, record="own")
    err = np.linalg.norm(r.trace.own_means[-1] - s.positions, axis=-1)
    assert np.all(np.isfinite(err)) and err.max() < 1.0


def test_the_robust_map_of_a_range_network_uses_every_measurement():
    """With a robust loss the batch MAP of a localization scenario minimizes the loss over every
    measurement of every step: scipy's own Huber loss on the plain whitened residuals of every
    measurement (the weak prior's residuals inside k) finds the same positions."""
    from dmsmd_ros.core.algorithms import centralized
    from dmsmd_ros.core.map_estimate import batch_map
    from dmsmd_ros.core.scenario import Prior

    s = make_scenario("geometric", 10, seed=2, measurement={"model": "range", "sigma": 0.1}, anchors=[0, 3, 6],
                      gvi=GviOptions(loss=Loss("huber")), prior=Prior(information=1e-4, mean="centroid"))
    z = meas.generate(s, 3, 15)
    z[::4, ::5, 0] += 3.0  # gross errors
    robust = batch_map(s, z)
    gaussian = batch_map(s.with_options(gvi=GviOptions()), z)
    e = s.directed_edges
    w = np.sqrt(s.noise_information[:, 0, 0])
    prior = centralized.prior(s)
    lam = np.diag(prior.info)
    model = likelihoods.get("range")

    def plain(x):
        pos = x.reshape(-1, 2)
        r = (z[:, :, 0] - model.predict(pos[e[:, 0]], pos[e[:, 1]])[:, 0]) * w
        return np.concatenate([np.sqrt(lam) * (x - prior.eta / lam), r.ravel()])

    def huber_objective(x):
        f = plain(x)
        prior_part, rest = f[: len(lam)], f[len(lam):]
        return 0.5 * np.sum(prior_part**2) + np.sum(Loss("huber").rho(rest))

    assert np.max(np.abs(plain(robust.positions.ravel())[: len(lam)])) < 1.345  # the prior stays inside k
    # scipy's Huber, started from the truth, ends no lower; started from our optimum, it stays there
    ref = least_squares(plain, s.positions.ravel(), loss="huber", f_scale=1.345, xtol=1e-12, ftol=1e-12)
    assert huber_objective(robust.positions.ravel()) <= huber_objective(ref.x) + 1e-9 * huber_objective(ref.x)
    again = least_squares(plain, robust.positions.ravel(), loss="huber", f_scale=1.345, xtol=1e-12, ftol=1e-12)
    np.testing.assert_allclose(again.x, robust.positions.ravel(), atol=1e-6)
    err = {k: np.linalg.norm(v.positions - s.positions, axis=1).mean() for k, v in (("r", robust), ("g", gaussian))}
    assert err["r"] < 0.5 * err["g"]


def test_two_gvi_iterations_recover_from_a_close_first_sighting():
    """A first sighting at 0.6 m, far more informative than the prior: one explicit GVI step lands
    centimetres off with an information that 300 later sightings do not outweigh; the second
    iteration (expectations under the first iterate) reaches the MAP."""
    rng = np.random.default_rng(0)
    truth = np.array([1.0, 0.0])
    poses = [np.array([0.45, 0.05, 0.3])]
    for _ in range(300):
        a, r = rng.uniform(-np.pi, np.pi), rng.uniform(3, 5)
        p = np.array([1 + r * np.cos(a), r * np.sin(a), 0.0])
        p[2] = np.arctan2(-p[1], 1 - p[0]) + rng.normal(0, 0.2)
        poses.append(p)
    poses = np.array(poses)
    z = MODEL.predict(poses, np.broadcast_to(truth, (len(poses), 2))) + rng.normal(0, [0.1, 0.01], (len(poses), 2))
    obs = KnownPoseObservations(2, 1, np.arange(len(poses)) * 0.5, np.arange(len(poses)) % 2,
                                np.zeros(len(poses), int), poses, z)
    off = {}
    for it in (1, 2):
        p = problem.LandmarkProblem(obs, problem.agent_graph("complete", 2), problem.noise_covariance(0.1, 0.01),
                                    gvi=GviOptions(iterations=it))
        mp = map_estimate.batch_map(p, restarts=0)
        off[it] = np.linalg.norm(run.run(p, "centralized", record=False).final_means[0, 0] - mp.positions[0])
    assert off[1] > 0.02 and off[2] < 0.006
    assert problem.LandmarkProblem(obs, problem.agent_graph("complete", 2), NOISE).gvi.iterations == 2


@pytest.mark.parametrize("loss", [Loss("huber"), Loss("student_t")], ids=lambda x: x.kind)
def test_a_robust_loss_is_the_same_in_the_vectorized_engine(loss):
    s = make_scenario("geometric", 12, seed=1, anchors=[0], gvi=GviOptions(loss=loss, iterations=2),
                      measurement={"model": "range_bearing", "sigma_range": 0.1, "sigma_bearing": 0.05})
    a = simulate(s, "marginal", 15, seed=2, path="agents", record="own")
    v = simulate(s, "marginal", 15, seed=2, path="vectorized", record="own")
    np.testing.assert_allclose(v.trace.own_means, a.trace.own_means, rtol=0, atol=1e-10)
