"""The mapping robots as ROS nodes in one process: sync runs equal the batch simulator on the same stream,
and malformed inputs leave every map bit-identical while each rejection is counted by reason."""

from __future__ import annotations

import math
from functools import lru_cache

import numpy as np
import pytest
from mappingutil import tiny_scenario
from rosutil import REPO, unique_namespace

from dmsmd_ros.core.diagonal import DiagGaussian
from dmsmd_ros.mapping import engine
from dmsmd_ros.mapping.algorithms import MapMessage
from dmsmd_ros.mapping.scenario import load_mapping_scenario
from dmsmd_ros.mapping.stream import robot_scans, streamed_data, yaw_to_quaternion
from dmsmd_ros.ros.interfaces import cdr, map_wire, topics
from dmsmd_ros.ros.mapping.driver import run_mapping

pytestmark = pytest.mark.ros


@lru_cache(maxsize=2)
def office_small():
    return load_mapping_scenario(REPO / "scenarios" / "office_small.yaml")


def batch_snapshots(sc, steps: int):
    """Every robot's belief after every step, from the batch simulator's per-robot step functions."""
    run = engine.simulate(streamed_data(sc), "marginal", steps, path="robots", eval_every=1, keep_estimates=True)
    assert len(run.snapshots) == steps + 1
    return run.snapshots


def assert_history_equal(history, snapshots, atol: float) -> None:
    for i, per in enumerate(history):
        assert len(per) == len(snapshots)
        for t, g in enumerate(per):
            ref = snapshots[t][i]
            assert np.array_equal(g.ids, ref.ids)
            if atol == 0:
                np.testing.assert_array_equal(g.mean, ref.mean, err_msg=f"robot {i} step {t}")
                np.testing.assert_array_equal(g.info, ref.info, err_msg=f"robot {i} step {t}")
            else:
                np.testing.assert_allclose(g.mean, ref.mean, rtol=0, atol=atol, err_msg=f"robot {i} step {t}")
                np.testing.assert_allclose(g.info, ref.info, rtol=0, atol=atol * np.abs(ref.info).max())


def test_sync_ros_mapping_equals_batch_on_office_small():
    sc = office_small()
    steps = 60
    res = run_mapping(sc, steps, collect_history=True, namespace=unique_namespace("map"))
    assert res.steps == steps and res.rejected == 0 and res.timeouts == 0
    assert_history_equal(res.history, batch_snapshots(sc, steps), 1e-9)
    # the marginals on the wire: 5 header numbers, then id, mean and information per shared weight; bytes per
    # step are those of one step's marginals, as the batch simulator counts them (one definition)
    lay = sc.layout
    batch = engine.simulate(streamed_data(sc), "marginal", steps, path="robots", eval_every=steps)
    for i in range(sc.n_robots):
        shared = sum(len(lay.shared(i, j)) for j in lay.neighbors[i])
        per_step = sum(map_wire.map_marginal_size(len(lay.shared(i, j))) for j in lay.neighbors[i])
        assert res.bytes_per_robot_step[i] == per_step == batch.bytes_sent[i]
        assert per_step > 24 * shared


def test_sync_ros_mapping_runs_lap_after_lap():
    """A stream longer than one lap of the trajectories: the world drives them again, the mappers' queues
    give the batch's (t B + k) mod N."""
    sc = tiny_scenario().with_estimation(batch_size=60)
    lap = min(len(r.training) for r in streamed_data(sc).robots)
    steps = lap // 60 + 15
    res = run_mapping(sc, steps, collect_history=True, namespace=unique_namespace("lap"))
    assert res.steps == steps and res.rejected == 0
    assert_history_equal(res.history, batch_snapshots(sc, steps), 1e-9)


# ---------------------------------------------------------------------------
# fuzzing the inputs of one mapper


def _marginal_bytes(header, ids, mean, info) -> bytes:
    k_ids, k_mean, k_info = len(ids), len(mean), len(info)
    data = np.concatenate([np.asarray(header, float), ids, mean, info])
    return cdr.encode((("header", len(header), len(header)), ("ids", k_ids, k_ids), ("mean", k_mean, k_mean),
                       ("information", k_info, k_info)), data)


def marginal_cases(sender: int, receiver: int, shared: np.ndarray) -> list[tuple[str, bytes]]:
    k = len(shared)
    ids = shared.astype(float)
    mean, info = np.zeros(k), np.full(k, 0.5)
    good = [1, sender, receiver, 2**40, k]  # a step far ahead: valid in every field but the step
    nan_mean = mean.copy()
    nan_mean[0] = math.nan
    raw = map_wire.encode_map_marginal(MapMessage(sender, receiver, 0, DiagGaussian(shared, mean, info)))
    return [
        ("malformed", raw[:-8]),
        ("oversized", raw + b"\0" * 64),
        ("non_finite", _marginal_bytes(good, ids, nan_mean, info)),
        ("magnitude", _marginal_bytes(good, ids, mean + 1e16, info)),
        ("version", _marginal_bytes([7, *good[1:]], ids, mean, info)),
        ("sender_mismatch", _marginal_bytes([1, sender + 1, *good[2:]], ids, mean, info)),
        ("receiver_mismatch", _marginal_bytes([1, sender, receiver + 1, *good[3:]], ids, mean, info)),
        ("variables", _marginal_bytes(good, ids + 1, mean, info)),
        ("malformed", _marginal_bytes([1, sender, receiver, 2**40, k + 1], ids, mean, info)),
        ("indefinite", _marginal_bytes(good, ids, mean, np.zeros(k))),
        ("information_limits", _marginal_bytes(good, ids, mean, np.full(k, 1e-12))),
        ("implausible", _marginal_bytes([1, sender, receiver, 1, k], ids, mean, np.full(k, 1e6))),
        ("future", _marginal_bytes(good, ids, mean, info)),
    ]


def scan_cases(sc, base: np.ndarray | None = None) -> list[tuple[str, dict]]:
    """``base``: the ranges of a valid scan (default: the generated floor's first scan of robot 0)."""
    base = robot_scans(sc, sc.data.seed, 1).ranges[0].astype(float) if base is None else base
    beams = len(base)

    def with_(k, v):
        r = base.copy()
        r[k] = v
        return r

    return [
        ("scan_non_finite", {"ranges": with_(3, math.nan)}),
        ("scan_negative", {"ranges": with_(5, -0.5)}),
        ("scan_negative", {"ranges": with_(7, -math.inf)}),
        ("scan_size", {"ranges": base[:-1]}),
        ("scan_size", {"ranges": np.concatenate([base, base])}),
        ("scan_fields", {"ranges": base, "angle_increment": math.inf}),
        ("scan_fields", {"ranges": base, "range_max": math.nan}),
        ("scan_fields", {"ranges": base, "range_min": 0.5}),
        ("scan_size", {"ranges": base, "intensities": np.ones(beams - 3)}),
    ]


def pose_cases() -> list[tuple[str, dict]]:
    q = yaw_to_quaternion(0.3)
    return [
        ("pose_non_finite", {"x": math.nan, "q": q}),
        ("pose_non_finite", {"x": 1.0, "q": (0.0, 0.0, math.nan, 1.0)}),
        ("pose_quaternion", {"x": 1.0, "q": (0.0, 0.0, 0.5, 0.5)}),
        ("pose_quaternion", {"x": 1.0, "q": (0.0, 0.0, 0.0, 0.0)}),
        ("pose_frame", {"x": 1.0, "q": q, "frame": "odom"}),
        ("pose_limits", {"x": 1e7, "q": q}),
    ]


class Fuzzer:
    """An extra node of the driver: once robot ``target``'s subscriptions have matched, it publishes every
    case once on the robot's scan, pose and neighbour-marginal topics."""

    def __init__(self, ns: str, target: int, sender: int, cases) -> None:
        self.ns, self.target, self.sender, self.cases = ns, target, sender, cases
        self.sent = False

    def __call__(self, context, scenario, ticker):
        import rclpy
        from geometry_msgs.msg import PoseStamped
        from sensor_msgs.msg import LaserScan

        from dmsmd_ros.ros.interfaces import qos, wire

        node = rclpy.create_node("fuzzer", context=context)
        depth = qos.data_profile(200)
        pubs = {"marginal": node.create_publisher(wire.Float64MultiArray,
                                                  topics.map_marginal(self.ns, self.sender, self.target), depth),
                "scan": node.create_publisher(LaserScan, topics.robot_scan(self.ns, self.target), depth),
                "pose": node.create_publisher(PoseStamped, topics.robot_pose(self.ns, self.target), depth)}
        fields = scenario.scan_fields  # a recorded log's: its own

        def tick() -> None:
            if self.sent or any(p.get_subscription_count() < 1 for p in pubs.values()):
                return
            self.sent = True
            stamp = node.get_clock().now().to_msg()
            for kind, payload in self.cases:
                if kind == "marginal":
                    pubs["marginal"].publish(payload)
                elif kind == "scan":
                    msg = map_wire.encode_scan(fields, np.zeros(1), stamp, "fuzz")
                    msg.ranges = [float(v) for v in payload["ranges"]]
                    for key in ("angle_increment", "range_max", "range_min"):
                        if key in payload:
                            setattr(msg, key, float(payload[key]))
                    if "intensities" in payload:
                        msg.intensities = [float(v) for v in payload["intensities"]]
                    pubs["scan"].publish(msg)
                else:
                    msg = map_wire.encode_pose(payload["x"], 2.0, payload["q"], stamp)
                    msg.header.frame_id = payload.get("frame", "map")
                    pubs["pose"].publish(msg)

        ticker.add(0.005, tick)
        return node


def test_fuzzed_mapper_inputs_leave_every_map_bit_identical_and_are_counted():
    sc = office_small()
    steps = 150
    target = 1
    sender = sc.layout.neighbors[target][0]
    ns = unique_namespace("mapfuzz")
    m_cases = marginal_cases(sender, target, sc.layout.shared(target, sender))
    s_cases, p_cases = scan_cases(sc), pose_cases()
    cases = ([("marginal", raw) for _, raw in m_cases] + [("scan", c) for _, c in s_cases]
             + [("pose", c) for _, c in p_cases])
    fuzzer = Fuzzer(ns, target, sender, cases)
    res = run_mapping(sc, steps, collect_history=True, namespace=ns, extra_nodes=[fuzzer])
    assert fuzzer.sent
    expected: dict[str, int] = {}
    for reason, _ in m_cases + s_cases + p_cases:
        expected[reason] = expected.get(reason, 0) + 1
    got = {k.split(".", 1)[1]: int(v) for k, v in res.status[target].items() if k.startswith("rejected.")}
    assert got == expected
    assert all(res.status[i]["rejected_total"] == 0 for i in range(sc.n_robots) if i != target)
    assert res.timeouts == 0
    assert_history_equal(res.history, batch_snapshots(sc, steps), 0.0)


def test_the_fast_and_full_checks_of_a_map_marginal_agree():
    """decode_map_marginal takes a few vectorized checks when every field is as expected: on every
    fuzzed case the fast path declines (the full checks name the failure), and on valid marginals
    both paths give the same marginal, read-only."""
    from dmsmd_ros.core.diagonal import problem
    from dmsmd_ros.ros.interfaces.wire import WireError

    sc = office_small()
    lay = sc.layout
    i, j = lay.edges[0]
    shared = lay.shared(i, j)
    from dmsmd_ros.mapping import algorithms

    ctx = algorithms.contexts(sc, "marginal")[j]
    growth = map_wire.InformationBound.of(ctx, float(sc.n_robots), sc.features.gamma1)
    expect = map_wire.MapExpect(i, j, shared, growth)
    rng = np.random.default_rng(3)
    for step in (0, 7, 12345):
        g = DiagGaussian(shared, rng.normal(size=len(shared)), rng.uniform(0.5, 2.0, len(shared)))
        raw = map_wire.encode_map_marginal(MapMessage(i, j, step, g))
        fast = map_wire._decode_map_expected(raw, expect)
        assert fast is not None
        full = map_wire.decode_map_marginal(raw, map_wire.MapExpect(i, j, shared, growth))
        assert (fast.sender, fast.receiver, fast.step) == (full.sender, full.receiver, full.step) == (i, j, step)
        for a, b in ((fast.marginal.ids, full.marginal.ids), (fast.marginal.mean, full.marginal.mean),
                     (fast.marginal.info, full.marginal.info)):
            assert a.tobytes() == b.tobytes() and not a.flags.writeable
        # the step's own check (diagonal.problem) is not repeated on it, and would have passed
        assert problem(fast.marginal) is None and problem(full.marginal) is None
    for reason, raw in marginal_cases(i, j, shared):
        if reason in ("oversized", "future"):
            continue  # checked by the node (size before decoding; the step against its own)
        try:
            assert map_wire._decode_map_expected(raw, expect) is None, reason
        except WireError as exc:  # bytes that are no Float64MultiArray at all: the same error either way
            assert exc.reason == reason == "malformed"
        with pytest.raises(WireError) as err:
            map_wire.decode_map_marginal(raw, expect)
        assert err.value.reason == reason


def test_a_neighbours_marginal_after_the_wait_for_it_is_late_not_stale():
    """Robot 1 takes steps 0 and 1 without a neighbour (a timeout, then it is silent: silence_after 1);
    that neighbour's marginals of those steps arrive afterwards (it was itself waiting): they are late,
    not rejected, and the first ends its silence; a copy is stale; on time again, it is pooled.  Counted
    stale, the neighbour was never heard again, and the robot ahead ran on alone."""
    import rclpy
    from rclpy.parameter import Parameter

    from dmsmd_ros.mapping.lidar import LabelledPoints
    from dmsmd_ros.ros.mapping.mapper_node import MapperNode

    sc = office_small()
    me = 1
    others = sc.layout.neighbors[me]
    late, rest = others[0], others[1:]
    context = rclpy.Context()
    rclpy.init(context=context)
    node = MapperNode(scenario=sc, context=context, lightweight=True, namespace=unique_namespace("maplate"),
                      parameter_overrides=[Parameter("robot_id", value=me), Parameter("timeout", value=60.0),
                                           Parameter("silence_after", value=1)])
    try:
        node.started = True
        rng = np.random.default_rng(0)
        node.queue.append(LabelledPoints(rng.uniform(0, 10, (40, 2)), rng.integers(0, 2, 40)))

        def marginal(sender: int, step: int) -> bytes:
            shared = sc.layout.shared(sender, me)
            k = len(shared)
            return map_wire.encode_map_marginal(MapMessage(sender, me, step, DiagGaussian(shared, np.zeros(k),
                                                                                          np.full(k, 0.5))))

        for t in (0, 1):
            for j in rest:
                node._on_marginal_raw(j, marginal(j, t))
            if t == 0:
                node._advance(timed_out=True)  # the wait for `late` is over (step 1: it is silent)
        assert node.state.step == 2 and node.counters["timeouts"] == 1 and node.silent == {late}
        node._on_marginal_raw(late, marginal(late, 0))
        assert node.counters["late"] == 1 and not node.rejected and not node.silent  # waited for again
        node._on_marginal_raw(late, marginal(late, 0))  # a copy
        assert node.rejected["stale"] == 1
        node._on_marginal_raw(late, marginal(late, 1))
        assert node.counters["late"] == 2 and node.rejected["stale"] == 1
        node._on_marginal_raw(late, marginal(late, 2))  # on time again: pooled at step 2
        assert late in node._inbox[2] and node.counters["late"] == 2
    finally:
        node.destroy_node()
        rclpy.try_shutdown(context=context)
