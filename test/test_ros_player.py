"""The player of a recorded log (the committed Intel excerpt) with the mapper nodes: the sync run equals the batch
run at every step of every robot, in one process and with one process per robot, and is recorded (the driver's
recording, the recorder executable) with the maps in the log's frame; the timed pace; bad logs and parameters."""

from __future__ import annotations

import subprocess
import time
from functools import lru_cache
from pathlib import Path

import numpy as np
import pytest
import rclpy
from map_listen import MapListener
from rosutil import REPO, executable, sourced_env, unique_namespace
from test_ros_mapping import assert_history_equal, batch_snapshots
from test_ros_multiprocess import launch, stop

from dmsmd_ros.mapping import algorithms
from dmsmd_ros.mapping.metrics import GridModel, grid_centers
from dmsmd_ros.mapping.playback import RecordedMappingSource
from dmsmd_ros.mapping.poses import yaw_to_quaternion
from dmsmd_ros.mapping.scenario import load_mapping_scenario
from dmsmd_ros.mapping.stream import streamed_data
from dmsmd_ros.report import mapping as report_mapping
from dmsmd_ros.ros.conventions.params import ConfigurationError
from dmsmd_ros.ros.interfaces import map_wire, topics
from dmsmd_ros.ros.mapping.driver import run_mapping
from dmsmd_ros.ros.player.player_node import UsageError, parameters_of
from dmsmd_ros.ros.recording.driver_recording import recorder_factory_for

pytestmark = pytest.mark.ros

DATA = REPO / "test" / "data"
EXCERPT = DATA / "intel_excerpt.yaml"


@lru_cache(maxsize=1)
def excerpt_b200():
    """The committed excerpt's scenario with 200 points a step: one pass is 45 steps, and the shorter streams
    wrap around (the mappers take their second lap of scans)."""
    return load_mapping_scenario(EXCERPT).with_estimation(batch_size=200)


def excerpt_b200_file(directory: Path) -> Path:
    """The same scenario as a file whose relative source.path only ``--data-dir test/data`` finds."""
    text = EXCERPT.read_text()
    assert "batch_size: 10\n" in text and "path: intel_excerpt.log," in text
    f = directory / "excerpt_b200.yaml"
    f.write_text(text.replace("batch_size: 10\n", "batch_size: 200\n"))
    return f


def batch_maps(sc, finals) -> list[np.ndarray]:
    ctxs = algorithms.contexts(sc, "marginal")
    xs, ys = grid_centers(sc.layout.floor, 0.2)
    return [GridModel(ctxs[i].featurizer, xs, ys, ctxs[i].xi).values(finals[i], sc.estimation.unknown_mass)
            for i in range(sc.n_robots)]


def check_report(path: Path, sc, out: Path) -> report_mapping.MapRecording:
    """The recording as the report reads it: every robot's maps in the log's frame, its held-out points, its
    path, no floor plan; the figures are drawn."""
    rec = report_mapping.read_mapping(path)
    assert rec.complete and rec.floor is None and rec.scenario is not None and rec.scenario.name == sc.name
    assert sorted(rec.maps) == sorted(rec.verification) == sorted(rec.paths) == list(range(sc.n_robots))
    data = streamed_data(sc)
    xs, ys = grid_centers(sc.layout.floor, 0.2)
    for i in range(sc.n_robots):
        g = rec.maps[i][-1]
        assert g.origin == sc.layout.floor.origin != (0.0, 0.0) and g.values.shape == (len(ys), len(xs))
        np.testing.assert_array_equal(rec.verification[i].xy, data.robots[i].verification.xy)
        path_xy = np.array(rec.paths[i])
        x0, x1, y0, y1 = sc.layout.floor.extent
        assert np.all((path_xy[:, 0] > x0) & (path_xy[:, 0] < x1) & (path_xy[:, 1] > y0) & (path_xy[:, 1] < y1))
    out.mkdir()
    written = report_mapping.write(rec, out)
    assert all(p.stat().st_size > 0 for p in written) and (out / "maps_final.png") in written
    return rec


def test_sync_player_and_mappers_in_one_process_equal_the_batch_run_and_are_recorded(tmp_path):
    sc = excerpt_b200()
    steps = sc.default_steps()
    assert steps == 45
    path = tmp_path / "excerpt.mcap"
    ns = unique_namespace("play")
    factory = recorder_factory_for(path, ns)
    res = run_mapping(sc, steps, collect_history=True, namespace=ns, recorder_factory=factory,
                      mapper_parameters={"map_rate": 10.0})
    assert factory.error is None and res.steps == steps and res.rejected == 0 and res.timeouts == 0
    src = RecordedMappingSource(sc)
    assert any(int(res.status[i]["scans"]) > src.frames(i) for i in range(sc.n_robots))  # a second lap
    assert_history_equal(res.history, batch_snapshots(sc, steps), 1e-9)
    rec = check_report(path, sc, tmp_path / "report")
    for i, want in enumerate(batch_maps(sc, res.final)):  # the last map of each robot: its final belief's
        np.testing.assert_array_equal(rec.maps[i][-1].values, want)


@pytest.mark.slow
def test_sync_player_and_one_mapper_process_per_robot_equal_the_batch_run_and_the_recorder_records_it(tmp_path):
    """Seven mapper processes, the player and the recorder executable, the log found through data_dir; every
    marginal every robot sent at every step is the batch's belief of that step on the shared weights."""
    scenario_file = excerpt_b200_file(tmp_path)
    sc = excerpt_b200()
    n, steps = sc.n_robots, sc.default_steps()
    ns = unique_namespace("playmp")
    env = sourced_env()
    out = tmp_path / "run.mcap"
    common = ["-p", f"scenario:={scenario_file}", "-p", f"data_dir:={DATA}"]
    listener = MapListener(sc, ns, keep_all=True)
    recorder = launch([executable("recorder", env), "--ros-args", *common, "-p", f"output:={out}",
                       "-p", "exit_when_done:=true", "-r", f"__ns:={ns}"], env, tmp_path, "recorder")
    # timeout 30 s: nine processes starting on a loaded machine make chains of waits at step 0, and a
    # timeout (a step without a neighbour) would break the equality
    mappers = [launch([executable("mapper", env), "--ros-args", "-p", f"robot_id:={i}", *common, "-p", "steps:=-1",
                       "-p", "map_rate:=0.0", "-p", "timeout:=30.0", "-r", f"__ns:={ns}"], env, tmp_path,
                      f"mapper_{i}") for i in range(n)]
    procs = [recorder, *mappers]
    try:
        assert listener.spin_until(lambda: listener.all_matched() and len(listener.status) == n, 120)
        player = launch([executable("player", env), str(scenario_file), "--sync", "--data-dir", str(DATA),
                         "--ros-args", "-r", f"__ns:={ns}"], env, tmp_path, "player")
        procs.append(player)
        assert listener.spin_until(lambda: listener.finished(n) and len(listener.maps) == n, 300), \
            {i: s.get("step") for i, s in listener.status.items()}
        listener.spin_for(0.5)
        assert [m.wait(timeout=60) for m in mappers] == [0] * n, [m.log_path.read_text()[-2000:] for m in mappers]
        assert player.wait(timeout=60) == 0, player.log_path.read_text()[-2000:]
        assert recorder.wait(timeout=60) == 0, recorder.log_path.read_text()[-2000:]
    finally:
        stop(procs)
        listener.close()
    assert all(s["rejected_total"] == "0" and s.get("timeouts", "0") == "0" for s in listener.status.values())
    assert "7 of 7 consumers finished; done" in player.log_path.read_text()
    snapshots = batch_snapshots(sc, steps)
    lay = sc.layout
    for i in range(n):
        for j in lay.neighbors[i]:
            expect = map_wire.MapExpect(i, j, lay.shared(i, j))
            got = {m.step: m for m in (map_wire.decode_map_marginal(raw, expect)
                                       for raw in listener.all_marginals[(i, j)])}
            assert set(range(1, steps + 1)) <= set(got), (i, j, sorted(got)[:5])
            for t in range(1, steps + 1):
                ref = snapshots[t][i]
                pos = np.searchsorted(ref.ids, lay.shared(i, j))
                np.testing.assert_allclose(got[t].marginal.mean, ref.mean[pos], rtol=0, atol=1e-9)
                np.testing.assert_allclose(got[t].marginal.info, ref.info[pos], rtol=1e-9, atol=0)
    for i, want in enumerate(batch_maps(sc, snapshots[steps])):
        np.testing.assert_array_equal(listener.maps[i], want)
        assert listener.origins[i] == sc.layout.floor.origin
    check_report(out, sc, tmp_path / "report")


def test_timed_player_plays_every_frame_once_in_order_never_before_its_time(tmp_path):
    """At 20 times the log's pace, one lap, to stand-in consumers named mapper_<i> (the player waits for their
    subscriptions): the frames' contents are the source's, their stamps the start plus the log's time, and no
    frame arrives before its time divided by the rate."""
    from geometry_msgs.msg import PoseStamped
    from sensor_msgs.msg import LaserScan

    from dmsmd_ros.ros.conventions.runner import make_executor
    from dmsmd_ros.ros.interfaces import qos, wire

    sc = load_mapping_scenario(EXCERPT)
    src = RecordedMappingSource(sc)
    n, rate = src.robots, 20.0
    ns = unique_namespace("timed")
    env = sourced_env()
    ctx = rclpy.Context()
    rclpy.init(context=ctx)
    got: dict[tuple[int, str], list[tuple[int, object]]] = {(i, k): [] for i in range(n) for k in ("pose", "scan")}
    beat: list[dict[str, str]] = []
    nodes = []
    for i in range(n):
        node = rclpy.create_node(f"mapper_{i}", namespace=ns, context=ctx)
        for kind, typ, name in (("pose", PoseStamped, topics.robot_pose), ("scan", LaserScan, topics.robot_scan)):
            node.create_subscription(typ, name(ns, i), lambda m, key=(i, kind): got[key].append((time.time_ns(), m)),
                                     qos.data_profile(200))
        nodes.append(node)
    nodes[0].create_subscription(wire.DiagnosticArray, topics.world_status(ns),
                                 lambda m: beat.append(wire.decode_status(m)), qos.heartbeat_profile())
    executor = make_executor(ctx, default="single")
    for node in nodes:
        executor.add_node(node)
    player = launch([executable("player", env), str(EXCERPT), "--rate", str(rate), "--ros-args", "-p", "laps:=1",
                     "-r", f"__ns:={ns}"], env, tmp_path, "player")
    try:
        end = time.monotonic() + 180
        while player.poll() is None and time.monotonic() < end:
            executor.spin_once(timeout_sec=0.05)
        for _ in range(20):
            executor.spin_once(timeout_sec=0.05)
        assert player.wait(timeout=30) == 0, player.log_path.read_text()[-2000:]
    finally:
        stop([player])
        executor.shutdown(timeout_sec=1.0)
        for node in nodes:
            node.destroy_node()
        rclpy.try_shutdown(context=ctx)
    started = max(int(b["started_ns"]) for b in beat)
    base = int(beat[-1]["base_ns"])
    assert started > 0 and "not every consumer" not in player.log_path.read_text()
    for i in range(n):
        t = src.times(i)
        poses, scans = got[(i, "pose")], got[(i, "scan")]
        assert len(poses) == len(scans) == src.frames(i), (i, len(poses), len(scans))
        for k, ((tp, pose), (ts, scan)) in enumerate(zip(poses, scans, strict=True)):
            want_pose, want_scan = src.frame(i, k)
            stamp = map_wire.stamp_ns(scan.header)
            assert stamp == map_wire.stamp_ns(pose.header) == base + round(t[k] * 1e9)
            assert min(tp, ts) >= started + t[k] / rate * 1e9 - 2e6  # never early (2 ms: the clocks' reading)
            np.testing.assert_array_equal(np.asarray(scan.ranges, dtype=np.float32), want_scan.ranges)
            assert scan.header.frame_id == f"robot_{i}/laser" and pose.header.frame_id == "map"
            q = pose.pose.orientation
            assert (pose.pose.position.x, pose.pose.position.y) == (want_pose.x, want_pose.y)
            assert (q.x, q.y, q.z, q.w) == yaw_to_quaternion(want_pose.yaw)
    assert f"{sum(src.frames(i) for i in range(n))} frames published" in player.log_path.read_text()


def test_mapping_world_refuses_a_recorded_log_and_the_player_a_generated_floor():
    from dmsmd_ros.ros.mapping.mapping_world_node import MappingWorldNode
    from dmsmd_ros.ros.player.player_node import open_source

    ctx = rclpy.Context()
    rclpy.init(context=ctx)
    try:
        with pytest.raises(ConfigurationError, match="play it with the player"):
            MappingWorldNode(scenario=load_mapping_scenario(EXCERPT), context=ctx,
                             namespace=unique_namespace("refuse"))
    finally:
        rclpy.try_shutdown(context=ctx)
    with pytest.raises(ConfigurationError, match="no source section"):
        open_source(str(REPO / "scenarios" / "office_small.yaml"))


@pytest.mark.parametrize("argv, message", [
    (["player", "a.yaml", "--rate", "2", "--ros-args", "-p", "rate:=3.0"], "parameter rate is given twice"),
    (["player", "--ros-args", "-p", "scenario:=a.yaml", "--", "b.yaml"], "parameter scenario is given twice"),
    (["player", "a.yaml", "--rate", "fast"], "invalid float value"),
    (["player", "a.yaml", "--rate", "2", "--sync"], "give one"),
    (["player", "a.yaml", "b.yaml"], "unrecognized arguments"),
    (["player", "a.yaml", "--loop"], "unrecognized arguments"),
])
def test_command_line_options_that_do_not_fit_are_refused(argv, message):
    with pytest.raises(UsageError, match=message):
        parameters_of(argv)


def test_command_line_options_stand_for_parameters():
    got = {p.name: p.value for p in parameters_of(["player", "x.yaml", "--sync", "--data-dir", "/d"])}
    assert got == {"scenario": "x.yaml", "mode": "sync", "data_dir": "/d"}
    assert {p.name: p.value for p in parameters_of(["player", "--rate", "2.5"])} == {"rate": 2.5}


@pytest.fixture(scope="module")
def bad_log(tmp_path_factory) -> tuple[Path, int]:
    """A copy of the excerpt whose 40th line (a FLASER line) has a range that is no number, and a scenario."""
    d = tmp_path_factory.mktemp("badlog")
    lines = (DATA / "intel_excerpt.log").read_text().splitlines(keepends=True)
    k = next(n for n, line in enumerate(lines) if n >= 39 and line.startswith("FLASER"))
    words = lines[k].split(" ")
    words[5] = "1.2.3"
    lines[k] = " ".join(words)
    (d / "bad.log").write_text("".join(lines))
    (d / "bad.yaml").write_text(EXCERPT.read_text().replace("path: intel_excerpt.log,", "path: bad.log,"))
    return d / "bad.yaml", k + 1


@pytest.mark.parametrize("args, message", [
    (["{bad}"], "bad.log, line {line}"),
    (["{excerpt}", "--ros-args", "-p", "rate:=-1.0"], "rate"),
    (["{excerpt}", "--ros-args", "-p", "mode:=fast"], "mode 'fast'"),
    (["{excerpt}", "--rate", "2", "--ros-args", "-p", "rate:=3.0"], "given twice"),
    (["{excerpt}", "--data-dir", "/no/such/dir"], "not a directory"),
    (["{office}"], "no source section"),
    ([], "parameter scenario is required"),
])
def test_bad_log_or_parameters_stop_the_player_with_one_line(bad_log, args, message):
    env = sourced_env()
    bad, line = bad_log
    names = {"bad": bad, "line": line, "excerpt": EXCERPT, "office": REPO / "scenarios" / "office_small.yaml"}
    out = subprocess.run([executable("player", env), *[a.format(**names) for a in args]], env=env,
                         capture_output=True, text=True, timeout=120, cwd="/")
    assert out.returncode == 2, (out.returncode, out.stderr)
    err = [x for x in out.stderr.splitlines() if x.strip()]
    assert len(err) == 1 and err[0].startswith("error: ") and message.format(**names) in err[0], out.stderr


def test_player_help_lists_every_parameter():
    from dmsmd_ros.ros.player.player_node import PLAYER_PARAMETERS

    env = sourced_env()
    out = subprocess.run([executable("player", env), "--help"], env=env, capture_output=True, text=True, timeout=120,
                         cwd="/")
    assert out.returncode == 0, out.stderr
    assert out.stdout.startswith("usage: ros2 run dmsmd_ros player")
    assert all(f"  {name} " in out.stdout for name in PLAYER_PARAMETERS)


def test_simulate_maps_the_excerpt_in_one_process_equal_to_the_batch_and_records_it(tmp_path):
    """The one-process executable on the recorded log (found through --data-dir): its table's ROS - batch
    column is at most 1e-9 for every robot, nothing rejected or timed out, the recording complete."""
    scenario_file = excerpt_b200_file(tmp_path)
    sc = excerpt_b200()
    env = sourced_env()
    out = tmp_path / "sim.mcap"
    run = subprocess.run([executable("simulate", env), "--mapping", str(scenario_file), "--data-dir", str(DATA),
                          "--steps", "20", "--timeout", "30", "--no-progress", "--record", str(out),
                          "--namespace", unique_namespace("simplay")],
                         env=env, capture_output=True, text=True, timeout=300, cwd=tmp_path)
    assert run.returncode == 0, run.stderr[-2000:]
    assert "20 steps of B = 200 points, the log " in run.stdout and "recording: recorded" in run.stdout
    rows = [line.split() for line in run.stdout.splitlines() if line.split()[:1] in ([str(i)] for i in range(7))]
    assert len(rows) == sc.n_robots, run.stdout
    for row in rows:
        assert float(row[3]) <= 1e-9 and row[5:] == ["0", "0"], row  # max |ROS - batch|, rejected, timeouts
    assert report_mapping.read_mapping(out).complete


@pytest.mark.parametrize("value", ["0", "-1", "nan", "4000"])
def test_simulate_refuses_a_timeout_out_of_range(value):
    env = sourced_env()
    out = subprocess.run([executable("simulate", env), "--mapping", str(EXCERPT), "--timeout", value], env=env,
                         capture_output=True, text=True, timeout=120, cwd="/")
    assert out.returncode == 2 and out.stderr.strip() == "error: --timeout must be more than 0 and at most 3600 s"


def test_fuzzed_inputs_of_a_mapper_of_the_log_leave_every_belief_bit_identical_and_are_counted():
    """The generated floor's hostile marginals, poses and scans (built on one of the log's scans: its beam
    count and fields) sent to one mapper while the player plays the excerpt: each is rejected with its
    reason and counted, and every robot's belief at every step is the batch run's, bit for bit."""
    from test_ros_mapping import Fuzzer, marginal_cases, pose_cases, scan_cases

    sc = excerpt_b200()
    steps, target = 20, 3
    sender = sc.layout.neighbors[target][0]
    base = RecordedMappingSource(sc).frame(target, 0)[1].ranges.astype(float)
    m_cases = marginal_cases(sender, target, sc.layout.shared(target, sender))
    s_cases, p_cases = scan_cases(sc, base), pose_cases()
    cases = ([("marginal", raw) for _, raw in m_cases] + [("scan", c) for _, c in s_cases]
             + [("pose", c) for _, c in p_cases])
    ns = unique_namespace("playfuzz")
    fuzzer = Fuzzer(ns, target, sender, cases)
    res = run_mapping(sc, steps, collect_history=True, namespace=ns, extra_nodes=[fuzzer],
                      mapper_parameters={"timeout": 30.0})
    assert fuzzer.sent and res.steps == steps and res.timeouts == 0
    expected: dict[str, int] = {}
    for reason, _ in m_cases + s_cases + p_cases:
        expected[reason] = expected.get(reason, 0) + 1
    got = {k.split(".", 1)[1]: int(v) for k, v in res.status[target].items() if k.startswith("rejected.")}
    assert got == expected
    assert all(int(res.status[i]["rejected_total"]) == 0 for i in range(sc.n_robots) if i != target)
    assert_history_equal(res.history, batch_snapshots(sc, steps), 0.0)
