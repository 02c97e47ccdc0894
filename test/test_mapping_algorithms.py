"""The mapping step functions: vectorized = per-robot (1e-12), marginal = full-state when every robot holds
every weight, full covariance = diagonal where no two weights interact, bad inputs never change a state."""

from __future__ import annotations

import numpy as np
import pytest
from mappingutil import tiny_data, tiny_scenario

from dmsmd_ros.core.algorithms.base import StepInputError
from dmsmd_ros.core.diagonal import DiagGaussian
from dmsmd_ros.mapping import algorithms, engine
from dmsmd_ros.mapping import data as mdata
from dmsmd_ros.mapping.algorithms import full_covariance, marginal
from dmsmd_ros.mapping.algorithms.base import MapMessage, RobotContext, likelihood_update
from dmsmd_ros.mapping.features import FeatureSet, Kernel
from dmsmd_ros.mapping.lidar import LabelledPoints

STEPS = 30


def _close(a: list[DiagGaussian], b: list[DiagGaussian], tol: float = 1e-12) -> float:
    worst = 0.0
    for x, y in zip(a, b, strict=True):
        np.testing.assert_array_equal(x.ids, y.ids)
        worst = max(worst, float(np.max(np.abs(x.mean - y.mean) / np.maximum(1.0, np.abs(y.mean)))),
                    float(np.max(np.abs(x.info - y.info) / y.info)))
    assert worst <= tol
    return worst


@pytest.mark.parametrize("algorithm", engine.VECTORIZED)
def test_vectorized_equals_per_robot(algorithm):
    d = tiny_data()
    a = engine.simulate(d, algorithm, STEPS, path="robots", eval_every=10)
    b = engine.simulate(d, algorithm, STEPS, path="vectorized", eval_every=10)
    _close(a.final, b.final)
    for kind in engine.KINDS:
        np.testing.assert_allclose(a.curves[kind]["l1"], b.curves[kind]["l1"], rtol=1e-10, atol=1e-12)
    assert a.curves["verification"]["l1"][-1].mean() < 0.45  # it learns something
    assert not np.allclose(a.final[0].mean, 0.0)


def test_marginal_equals_full_state_when_every_robot_holds_every_weight():
    d = tiny_data()
    full = engine.simulate(d, "full", STEPS, path="robots")
    marg = engine.simulate(d, "marginal", STEPS, path="robots", holdings="all")
    _close(marg.final, full.final)
    # and with the robots' own holdings they differ (the test can fail)
    own = engine.simulate(d, "marginal", STEPS, path="robots")
    assert len(own.final[0]) < len(full.final[0])


def test_full_covariance_equals_diagonal_where_weights_do_not_interact():
    """Kernels 10 m apart and no bias: every point touches one weight, -E[Hess] is diagonal."""
    pts = np.array([[0.0, 0.0], [10.0, 0.0], [0.0, 10.0], [10.0, 10.0]])
    fs = FeatureSet(pts, Kernel(1.0, 1.0, cutoff=1e-8))
    ids = np.arange(4)
    ctx = RobotContext(0, 1, ids, (), {0: 1.0}, {}, fs.index(ids), 0.5, scale=np.array([1.0, 2.0, 1.0, 3.0]))
    rng = np.random.default_rng(0)
    diag = ctx.prior()
    dense = full_covariance.prior(ctx)
    for t in range(20):
        xy = pts[rng.integers(4, size=6)] + rng.normal(0, 0.5, (6, 2))
        p = LabelledPoints(xy, rng.integers(2, size=6))
        diag = likelihood_update(ctx, diag, p, t)
        dense = full_covariance.likelihood_update(ctx, dense, p, t)
    np.testing.assert_allclose(np.diag(dense.info), diag.info, rtol=1e-12)
    assert np.max(np.abs(dense.info - np.diag(np.diag(dense.info)))) == 0.0
    mean, _ = full_covariance.moments(dense)
    np.testing.assert_allclose(mean, diag.mean, rtol=1e-12, atol=1e-14)


def test_full_covariance_marginal_runs_and_learns():
    d = tiny_data()
    r = engine.simulate(d, "full_covariance", 20, eval_every=10)
    diag = engine.simulate(d, "marginal", 20, eval_every=10)
    assert r.path == "robots"
    assert np.all(r.curves["verification"]["l1"][-1] < r.curves["verification"]["l1"][0])
    assert np.all(np.abs(r.curves["verification"]["l1"][-1] - diag.curves["verification"]["l1"][-1]) < 0.1)
    k = len(r.contexts[0].ids)
    assert r.floats_stored[0] == k * (k + 1) // 2 + k


def _step_inputs():
    sc = tiny_scenario()
    d = tiny_data()
    ctxs = algorithms.contexts(sc, "marginal")
    inits = [marginal.init(c) for c in ctxs]
    inbox = {m.sender: m for _, out in inits for m in out if m.receiver == 0}
    return ctxs[0], inits[0][0], inbox, d.points_at(0, 0, ctxs[0].batch_size)


def _bad(inbox, j, **change):
    m = inbox[j]
    g = m.marginal
    fields = {"ids": g.ids, "mean": g.mean, "info": g.info}
    fields.update({k: v for k, v in change.items() if k in fields})
    new = MapMessage(change.get("sender", m.sender), m.receiver, change.get("step", m.step), DiagGaussian(**fields))
    return {**inbox, j: new}


def test_bad_messages_are_rejected_and_change_nothing():
    ctx, state, inbox, points = _step_inputs()
    reference, _ = marginal.step(ctx, state, inbox, points)
    j = next(iter(inbox))
    n = len(inbox[j].marginal)
    bad_inputs = [
        _bad(inbox, j, mean=np.full(n, np.nan)),
        _bad(inbox, j, info=np.full(n, -1.0)),
        _bad(inbox, j, info=np.full(n, 1e30)),
        _bad(inbox, j, step=5),
        _bad(inbox, j, ids=inbox[j].marginal.ids + 1),
        {**inbox, 99: inbox[j]},
    ]
    before = (state.belief.mean.copy(), state.belief.info.copy())
    for bad in bad_inputs:
        with pytest.raises(StepInputError):
            marginal.step(ctx, state, bad, points)
        np.testing.assert_array_equal(state.belief.mean, before[0])
        np.testing.assert_array_equal(state.belief.info, before[1])
    with pytest.raises(StepInputError):
        marginal.step(ctx, state, inbox, np.zeros((3, 2)))  # not labelled points
    again, _ = marginal.step(ctx, state, inbox, points)
    np.testing.assert_array_equal(again.belief.mean, reference.belief.mean)
    with pytest.raises(ValueError):
        state.belief.mean[0] = 1.0  # states are immutable


def test_missing_neighbour_renormalizes_the_weights():
    ctx, state, inbox, points = _step_inputs()
    j = next(iter(inbox))
    partial = {k: v for k, v in inbox.items() if k != j}
    new, out = marginal.step(ctx, state, partial, points)
    assert new.step == 1 and {m.receiver for m in out} == set(ctx.neighbors)
    assert all(np.array_equal(m.marginal.ids, ctx.shared[m.receiver]) for m in out)


def test_data_are_a_pure_function_of_scenario_seed_robot_and_step():
    sc = tiny_scenario()
    a, b, c = tiny_data(0), mdata.generate(sc, 0), mdata.generate(sc, 1)
    for ra, rb in zip(a.robots, b.robots, strict=True):
        np.testing.assert_array_equal(ra.training.xy, rb.training.xy)
        np.testing.assert_array_equal(ra.verification.label, rb.verification.label)
    assert not np.array_equal(a.robots[0].training.xy, c.robots[0].training.xy)
    n = len(a.robots[1].training)
    np.testing.assert_array_equal(a.batch_indices(1, 7, 5), (35 + np.arange(5)) % n)
    last = a.points_at(1, n // 5, 5)  # wraps around the stream
    assert len(last) == 5
    # the training points are the LiDAR function's points of each scan, with that scan's own generator
    from dmsmd_ros.mapping.lidar import scan_points, simulate_scan

    poses, pts = mdata.robot_scans(sc, 0, 2, 0)

    def scan(k: int) -> LabelledPoints:
        rng = np.random.default_rng([0, 2, 0, k])
        return scan_points(sc.lidar, simulate_scan(sc.lidar, sc.layout.floor.walls, poses[k], rng), poses[k], rng)

    np.testing.assert_array_equal(pts.xy, LabelledPoints.concatenate([scan(k) for k in range(len(poses))]).xy)


def test_gap_discs_remove_only_the_robots_own_points():
    d = tiny_data()
    r = d.scenario.data.gap_radius
    for rd in d.robots:
        if rd.gap_center is None:
            continue
        assert np.all(np.linalg.norm(rd.training.xy - rd.gap_center, axis=1) > r)
        assert rd.removed > 0 and rd.gap_mask.sum() > 0
        others = [o for o in d.robots if o.robot != rd.robot]
        assert any(np.any(np.linalg.norm(o.training.xy - rd.gap_center, axis=1) <= r) for o in others)


def test_contexts_and_scales():
    sc = tiny_scenario()
    lay = sc.layout
    hold = algorithms.contexts(sc, "marginal")
    np.testing.assert_array_equal(hold[0].scale, lay.holders[hold[0].ids])
    robots = algorithms.contexts(sc, "marginal", likelihood_scale="robots")
    assert np.all(robots[1].scale == lay.n_robots)
    assert np.all(algorithms.contexts(sc, "isolated", likelihood_scale="robots")[0].scale == 1.0)
    (central,) = algorithms.contexts(sc, "centralized")
    assert len(central.ids) == lay.features.n_weights and np.all(central.scale == 1.0)
    full = algorithms.contexts(sc, "full")
    assert np.all(full[0].scale == lay.n_robots) and len(full[2].shared[0]) == lay.features.n_weights
    with pytest.raises(ValueError, match="unknown mapping options"):
        algorithms.contexts(sc, "marginal", gamma=3)
    with pytest.raises(ValueError, match="unknown mapping algorithm"):
        algorithms.contexts(sc, "gabp")


def test_occupancy_grid_with_unknown_cells():
    from dmsmd_ros.mapping import metrics

    d = tiny_data()
    run = engine.simulate(d, "marginal", 20, eval_every=20)
    floor = d.scenario.layout.floor
    xs, ys = metrics.grid_centers(floor, 0.5)
    ctx = run.context_of(1)
    prob, mass = metrics.occupancy_grid(run.estimate_of(1), ctx.featurizer, xs, ys, ctx.xi)
    assert prob.shape == mass.shape == (len(ys), len(xs))
    assert np.all((prob > 0) & (prob < 1)) and np.nanmin(mass) >= 0 and np.nanmax(mass) <= 1 + 1e-12
    cells = metrics.occupancy_values(prob, mass, 0.5)
    assert cells.dtype == np.int8
    unknown = cells == -1
    np.testing.assert_array_equal(unknown, ~(mass >= 0.5))
    assert 0 < unknown.mean() < 1  # a robot knows its own part of the floor only
    assert np.all((cells[~unknown] >= 0) & (cells[~unknown] <= 100))
    # the trajectory's cells are known to the robot
    traj = d.scenario.layout.trajectories[1].waypoints
    ix = np.clip((traj[:, 0] / 0.5).astype(int), 0, len(xs) - 1)
    iy = np.clip((traj[:, 1] / 0.5).astype(int), 0, len(ys) - 1)
    assert not np.any(unknown[iy, ix])
