"""Sensor readings (core/readings.py) and the windows of the agent's clock (core/reading_windows.py), ROS-free:
every check of a reading with its reason, the frame rule, the noise of each input, several readings of one
neighbour as factors of one step (against the exact linear-Gaussian posterior), the window rule, and the batch
simulator on given measurement windows."""

from __future__ import annotations

import math

import numpy as np
import pytest

from dmsmd_ros.core import limits
from dmsmd_ros.core import measurements as meas
from dmsmd_ros.core.algorithms import ALGORITHMS, AgentContext
from dmsmd_ros.core.gaussian import covariance, mean
from dmsmd_ros.core.reading_windows import ReadingWindows, applied_between
from dmsmd_ros.core.readings import INPUTS, PeerFrames, ReadingRejected, Readings, part_slices
from dmsmd_ros.core.scenario import make_scenario
from dmsmd_ros.core.simulation import simulate, simulate_windows

RING = make_scenario("ring", 8, noise=2.0, seed=4)  # agent 1: neighbours 0 and 2, relative positions, R = 2 I
RANGES = make_scenario("circulant_1_2", 8, anchors=[0, 3, 5], measurement={"model": "range", "sigma": 0.1})
MIXED = make_scenario("ring", 6, anchors=[0], measurement={"model": "range_bearing", "sigma_range": 0.2,
                                                           "sigma_bearing": 0.05})


def rejected(reason: str, call, *args):
    with pytest.raises(ReadingRejected) as exc:
        call(*args)
    assert exc.value.reason == reason, exc.value


# ---- the checks of each input ----------------------------------------------------------------


def test_a_range_must_be_a_number_within_its_own_min_and_max():
    r = Readings(RANGES, 0)
    j = RANGES.neighbors[0][0]
    row = r.row("range", j, (3.5, 0.1, 30.0))
    assert row.model == "range" and row.z.tolist() == [3.5] and row.noise_cov.tolist() == [[0.1 ** 2]]
    assert r.row("range", j, (0.1, 0.1, 30.0)).z[0] == 0.1 and r.row("range", j, (30.0, 0.1, 30.0)).z[0] == 30.0
    rejected("non_finite", r.row, "range", j, (math.nan, 0.1, 30.0))
    rejected("measurement_limits", r.row, "range", j, (-0.5, 0.0, 30.0))
    rejected("out_of_range", r.row, "range", j, (0.05, 0.1, 30.0))
    rejected("out_of_range", r.row, "range", j, (31.0, 0.1, 30.0))
    rejected("out_of_range", r.row, "range", j, (math.inf, 0.1, 30.0))  # REP 117: no detection
    rejected("range_fields", r.row, "range", j, (3.0, 5.0, 1.0))
    rejected("range_fields", r.row, "range", j, (3.0, -1.0, 10.0))
    rejected("non_finite", r.row, "range", j, (3.0, 0.0, math.nan))
    rejected("measurement_limits", r.row, "range", j, (3e6, 0.0, 1e7))


def test_the_noise_of_a_range_is_the_parameter_else_the_message_variance_else_the_scenario():
    j = RANGES.neighbors[0][0]
    assert Readings(RANGES, 0).row("range", j, (3.0, 0.0, 9.0), 0.0).noise_cov[0, 0] == pytest.approx(0.01)
    assert Readings(RANGES, 0).row("range", j, (3.0, 0.0, 9.0), 0.04).noise_cov[0, 0] == 0.04
    assert Readings(RANGES, 0, {"range_sigma": 0.3}).row("range", j, (3.0, 0.0, 9.0), 0.04).noise_cov[0, 0] \
        == pytest.approx(0.09)
    rejected("noise_limits", Readings(RANGES, 0).row, "range", j, (3.0, 0.0, 9.0), -0.1)
    rejected("noise_limits", Readings(RANGES, 0).row, "range", j, (3.0, 0.0, 9.0), 1e-9)
    rejected("non_finite", Readings(RANGES, 0).row, "range", j, (3.0, 0.0, 9.0), math.nan)
    with pytest.raises(ValueError, match="range_sigma"):
        Readings(RANGES, 0, {"range_sigma": 1e-5})  # variance 1e-10, below the noise limits


def test_a_bearing_is_the_angle_of_a_direction_with_a_horizontal_component():
    r = Readings(MIXED, 1)
    for angle in (0.3, -2.9, math.pi, 1.0):
        row = r.row("bearing", 2, (3 * math.cos(angle), 3 * math.sin(angle), 0.7))
        assert row.model == "bearing" and abs(row.z[0] - angle) < 1e-12 and -math.pi < row.z[0] <= math.pi
    assert r.row("bearing", 2, (-1.0, -0.0, 0.0)).z[0] == math.pi  # (-pi, pi]
    rejected("measurement_limits", r.row, "bearing", 2, (0.0, 0.0, 1.0))
    rejected("non_finite", r.row, "bearing", 2, (1.0, math.inf, 0.0))
    rejected("model", Readings(RANGES, 0).row, "bearing", RANGES.neighbors[0][0], (1.0, 0.0, 0.0))


def test_a_range_bearing_edge_takes_each_part_with_its_block_of_the_noise():
    r = Readings(MIXED, 1, {"bearing_sigma": 0.02})
    assert part_slices("range_bearing", 2) == [("range", slice(0, 1)), ("bearing", slice(1, 2))]
    assert r.row("range", 0, (4.0, 0.0, 50.0)).noise_cov.tolist() == [[pytest.approx(0.04)]]
    assert r.row("bearing", 0, (0.0, 1.0, 0.0)).noise_cov.tolist() == [[pytest.approx(0.0004)]]
    rejected("model", r.row, "relative", 0, (1.0, 2.0, 0.0))


def test_relative_positions_with_the_edge_noise_or_the_message_covariance():
    r = Readings(RING, 1)
    row = r.row("relative", 2, (9.1, 3.9, 0.5))
    assert row.z.tolist() == [9.1, 3.9] and row.noise_cov.tolist() == [[2.0, 0.0], [0.0, 2.0]]
    cov = np.zeros((6, 6))
    cov[:2, :2] = [[0.5, 0.1], [0.1, 0.3]]
    row = r.row("relative_covariance", 2, (9.1, 3.9, 0.0), cov)
    assert row.noise_cov.tolist() == [[0.5, 0.1], [0.1, 0.3]]
    rejected("non_finite", r.row, "relative", 2, (math.nan, 1.0, 0.0))
    rejected("measurement_limits", r.row, "relative", 2, (1e7, 1.0, 0.0))
    for block, reason in (([[0.5, 0.2], [0.1, 0.3]], "asymmetric"), ([[1.0, 2.0], [2.0, 1.0]], "indefinite"),
                          ([[1e-9, 0.0], [0.0, 1.0]], "noise_limits"), ([[np.nan, 0], [0, 1]], "non_finite")):
        bad = np.zeros((6, 6))
        bad[:2, :2] = block
        rejected(reason, r.row, "relative_covariance", 2, (1.0, 1.0, 0.0), bad)
    rejected("model", r.row, "range", 2, (3.0, 0.0, 10.0))
    rejected("not_neighbor", r.row, "relative", 5, (1.0, 1.0, 0.0))


def test_the_frame_names_a_neighbour_by_the_pattern_and_nothing_else_does():
    frames = PeerFrames("uwb_{id}", (0, 2, 11))
    assert frames.peer_of("uwb_2") == 2 and frames.peer_of("uwb_11") == 11 and frames.frame(0) == "uwb_0"
    for frame in ("uwb_1", "uwb_02", "uwb_2 ", "UWB_2", "agent_2", "", "uwb_", "2", "uwb_{id}", "x" * 10000):
        rejected("not_neighbor", frames.peer_of, frame)
    assert PeerFrames("agent_{id}", (3,)).peer_of("agent_3") == 3
    for pattern in ("agent", "a_{id}_{id}", "{}"):
        with pytest.raises(ValueError, match="exactly once"):
            PeerFrames(pattern, (1,))


def test_every_input_measures_a_part_of_a_model():
    parts = {p for m in ("relative", "range", "bearing", "range_bearing") for p, _ in part_slices(m, 2)}
    assert {inp.part for inp in INPUTS.values()} == parts


# ---- the windows of the agent's clock ------------------------------------------------------------

W = 100_000_000  # 0.1 s


def windows(start: int = 10 * W + 5) -> ReadingWindows:
    return ReadingWindows(W, latency_ns=W // 2, max_age_ns=10 * W, max_future_ns=W, start_ns=start)


def test_a_step_takes_every_window_closed_since_the_last_in_stamp_order():
    w = windows()
    assert w.applied_until == 10 * W  # the start of the window holding the start
    now = 10 * W + 10
    w.add(10 * W + 50, ("range", 2), "b", now)
    w.add(10 * W + 50, ("range", 1), "a", now)
    w.add(11 * W + 1, ("range", 1), "c", now)
    assert w.take(11 * W + W // 2 - 1) is None  # window 10 ends at 11 W; closed only latency later
    assert w.take(11 * W + W // 2) == [(10 * W + 50, "a"), (10 * W + 50, "b")]
    assert w.applied_until == 11 * W and w.take(11 * W + W // 2 + 5) is None
    w.add(12 * W + 3, ("bearing", 1), "d", 12 * W + 10)
    assert w.take(14 * W) == [(11 * W + 1, "c"), (12 * W + 3, "d")]  # a late step takes several windows
    assert w.applied_until == 13 * W and w.pending == 0


def test_stale_future_late_and_duplicate_stamps_are_rejected_and_nothing_is_kept():
    w = windows()
    now = 12 * W
    rejected("stamp_future", w.add, now + W + 1, ("range", 1), "x", now)
    rejected("stamp_stale", w.add, now - 10 * W - 1, ("range", 1), "x", now)
    rejected("stamp_late", w.add, 10 * W - 1, ("range", 1), "x", now)  # before the start
    w.add(now, ("range", 1), "x", now)
    rejected("duplicate", w.add, now, ("range", 1), "y", now)
    w.add(now, ("range", 2), "y", now)
    w.add(now, ("bearing", 1), "z", now)
    w.take(now + 2 * W)
    rejected("stamp_late", w.add, now + W - 1, ("range", 1), "x", now + 2 * W)  # its window was applied
    assert w.pending == 0


def test_ten_thousand_readings_in_one_window_keep_the_cap_and_reject_the_rest():
    w = windows()
    now = 11 * W
    reasons: dict[str, int] = {}
    for k in range(10_000):
        try:
            w.add(now + k, ("range", 1), k, now)
        except ReadingRejected as exc:
            reasons[exc.reason] = reasons.get(exc.reason, 0) + 1
    assert w.pending == limits.MAX_READINGS_PER_WINDOW and reasons == {"window_full": 10_000 - w.pending}
    assert len(w.take(now + 2 * W)) == limits.MAX_READINGS_PER_WINDOW


def test_the_backlog_of_all_windows_is_capped():
    w = ReadingWindows(W, 0, 10**12, 10**12, 0, per_window=5, pending=12)
    got = []
    for k in range(20):
        try:
            w.add(k * W // 4, ("range", 1), k, 0)
            got.append(k)
        except ReadingRejected as exc:
            assert exc.reason == "backlog"
    assert len(got) == 12 and w.pending == 12


def test_the_estimate_stamps_tell_which_step_took_each_reading():
    assert applied_between([5, 10, 19, 20, 35, 40, 3], [10, 20, 20, 40]) == [[1, 2], [], [3, 4]]


# ---- several readings of one neighbour in a step ------------------------------------------------


def test_several_readings_of_a_neighbour_are_factors_of_the_exact_posterior():
    """Marginal DMSMD's likelihood update with k relative readings of each neighbour equals the
    linear-Gaussian posterior (one linear solve in covariance form: prior plus sum_k H^T W_k H)."""
    ctx = AgentContext.from_scenario(RING, 1)
    alg = ALGORITHMS["marginal"]
    state, _ = alg.init(ctx)
    state, _ = alg.combine(ctx, state, {})
    rng = np.random.default_rng(3)
    rows = []
    for j in (0, 2, 2, 2, 0):
        a = rng.standard_normal((2, 2))
        rows.append(meas.Measurement(1, j, 0, rng.standard_normal(2) * 5, a @ a.T + 0.5 * np.eye(2)))
    new, _ = alg.adapt(ctx, state, rows)
    g = alg.estimate(ctx, state)
    info, eta = g.info.copy(), g.eta.copy()
    alpha = ctx.likelihood_step(0)
    for m in rows:
        h = np.zeros((2, 6))
        i_pos, j_pos = g.var_ids.index(1), g.var_ids.index(m.target)
        h[:, 2 * i_pos:2 * i_pos + 2] = -np.eye(2)
        h[:, 2 * j_pos:2 * j_pos + 2] = np.eye(2)
        w = np.linalg.inv(m.noise_cov)
        info += alpha * h.T @ w @ h
        eta += alpha * h.T @ w @ m.z
    got = alg.estimate(ctx, new)
    np.testing.assert_allclose(got.info, info, rtol=0, atol=1e-12)
    np.testing.assert_allclose(mean(got).ravel(), np.linalg.solve(info, eta), rtol=0, atol=1e-10)


def test_the_online_bp_forms_fuse_several_readings_into_their_product():
    rng = np.random.default_rng(5)
    rows = []
    for _ in range(3):
        a = rng.standard_normal((2, 2))
        rows.append(meas.Measurement(1, 2, 0, rng.standard_normal(2), a @ a.T + np.eye(2)))
    fused = meas.fuse_linear(rows)
    from dmsmd_ros.core.algorithms.base import noise_information
    from dmsmd_ros.core.algorithms.gabp import zero_gaussian

    g = zero_gaussian((1, 2), 2)
    both = meas.likelihood_update(g, rows, 0.7, noise_information)
    one = meas.likelihood_update(g, [fused], 0.7, noise_information)
    np.testing.assert_allclose(one.info, both.info, rtol=1e-12, atol=1e-12)
    np.testing.assert_allclose(one.eta, both.eta, rtol=1e-12, atol=1e-12)
    for name in ("gabp_online", "cbp"):  # a step with three readings of one neighbour runs
        ctx = AgentContext.from_scenario(RING, 1)
        state, _ = ALGORITHMS[name].init(ctx)
        new, out = ALGORITHMS[name].step(ctx, state, {}, rows)
        assert new.step == 1 and {m.receiver for m in out} == {0, 2}


# ---- the batch simulator on given windows ----------------------------------------------------------


def test_batch_on_one_row_per_edge_and_step_is_the_batch_run():
    steps = 6
    z = meas.generate(RING, 2, steps)
    windows_ = [[meas.for_agent(RING, z[t], i, t) for i in range(RING.n)] for t in range(steps)]
    for algorithm in ("marginal", "gabp"):
        a = simulate_windows(RING, algorithm, windows_)
        b = simulate(RING, algorithm, steps, seed=2, path="agents")
        for i in range(RING.n):
            np.testing.assert_array_equal(a.trace.infos[i], b.trace.infos[i])
            np.testing.assert_array_equal(a.trace.means[i], b.trace.means[i])


def test_batch_on_windows_of_any_number_of_readings():
    rng = np.random.default_rng(1)
    steps = 8
    windows_ = []
    for t in range(steps):
        step = []
        for i in range(RANGES.n):
            rows = []
            for j in RANGES.neighbors[i]:
                for _ in range(int(rng.integers(0, 4))):
                    r = np.linalg.norm(RANGES.positions[j] - RANGES.positions[i]) + 0.1 * rng.standard_normal()
                    rows.append(meas.Measurement(i, j, t, np.array([max(r, 0.0)]), np.array([[0.01]]), "range"))
            step.append(rows)
        windows_.append(step)
    res = simulate_windows(RANGES.with_options(prior=RANGES.prior.__class__(mean="centroid")), "marginal", windows_)
    assert res.steps == steps and all(np.all(np.isfinite(covariance(g))) for g in res.final)
    with pytest.raises(ValueError, match="rows of agent"):
        simulate_windows(RING, "marginal", [[[meas.Measurement(2, 1, 0, np.zeros(2), np.eye(2))]] + [[]] * 7])
