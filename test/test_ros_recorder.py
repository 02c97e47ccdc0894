"""The MCAP recorder: ros2 profile as rosbag2 Jazzy writes it, independent readers, faults.

Recorded runs are decoded by two readers that share no code with dmsmd_ros (mcap_ros2 and
rosbags, see recutil.py) and compared field by field with every message that was published;
a file with a deliberately wrong schema must fail the same checks.
"""

from __future__ import annotations

import json
import os
import signal
import subprocess
import sys
import time
from collections.abc import Iterator
from contextlib import contextmanager
from pathlib import Path

import numpy as np
import pytest
import yaml
from recutil import REPO, compare, decoded_by_rosbags, mismatches, record_run, rewrite_with_schema
from rosutil import unique_namespace

from dmsmd_ros.core.scenario import dump_scenario, make_scenario, save_scenario
from dmsmd_ros.ros.interfaces import topics
from dmsmd_ros.ros.recording import bag_metadata, markers, schemas

MCAP_MAGIC = b"\x89MCAP0\r\n"


# ---------------------------------------------------------------------------
# schema texts (no ROS run)


def test_full_definition_reproduces_rosbag2s_example_and_order():
    files = {
        # rosbag2_cpp's test: "rosbag2_test_msgdefs/ComplexMsg" -> BasicMsg appended after a delimiter
        "rosbag2_test_msgdefs/ComplexMsg": "rosbag2_test_msgdefs/BasicMsg b\n",
        "rosbag2_test_msgdefs/BasicMsg": "float32 c\n",
    }
    text = schemas.full_definition("rosbag2_test_msgdefs/ComplexMsg", files.__getitem__)
    assert text == ("rosbag2_test_msgdefs/BasicMsg b\n\n" + "=" * 80 + "\n"
                    "MSG: rosbag2_test_msgdefs/BasicMsg\nfloat32 c\n")
    # package-relative names, sorted dependencies, depth first, each type once, comments ignored
    files = {
        "p/msg/Root": "# Zed in a comment is not a field\nZed z\nq/Alpha[] a\nint32 K=3\nZed[4] again\n",
        "p/Zed": "q/Alpha x\n",
        "q/Alpha": "float64 v\n",
    }
    text = schemas.full_definition("p/msg/Root", files.__getitem__)
    parts = schemas.parse_definition(text)
    assert list(parts) == ["", "p/Zed", "q/Alpha"]
    assert schemas.dependencies(files["p/msg/Root"], "p") == ["p/Zed", "q/Alpha"]


def test_embedded_schema_texts_equal_the_installed_definitions():
    if schemas.interface_file("std_msgs/msg/Float64MultiArray") is None:
        pytest.skip("no installed interface files to compare with")
    assert schemas.check_embedded(REPO / "msg_schemas") == []
    for t in schemas.RECORDED_TYPES:
        text, source = schemas.schema_text(t)
        assert source == "installed"
        assert text == (REPO / "msg_schemas" / schemas.embedded_file_name(t)).read_text()
        # every dependency of every part is in the text exactly once
        parts = schemas.parse_definition(text)
        names = list(parts)[1:]
        assert len(names) == len(set(names))
        for name, body in parts.items():
            pkg = schemas.split_type(name or t)[0]
            assert set(schemas.dependencies(body, pkg)) <= set(names)


def test_type_hashes_come_from_the_installed_descriptions():
    lines = (REPO / "msg_schemas" / "type_hashes.yaml").read_text()
    table = yaml.safe_load(lines)
    for t in schemas.RECORDED_TYPES:
        h = schemas.type_hash(t)
        assert h.startswith("RIHS01_") and len(h) == 7 + 64
        assert table[t] == h


@pytest.mark.ros
def test_qos_profiles_in_rosbag2_v9_form():
    from rclpy.duration import Duration
    from rclpy.qos import DurabilityPolicy, HistoryPolicy, LivelinessPolicy, QoSProfile, ReliabilityPolicy

    q = QoSProfile(history=HistoryPolicy.KEEP_LAST, depth=7, reliability=ReliabilityPolicy.BEST_EFFORT,
                   durability=DurabilityPolicy.TRANSIENT_LOCAL, liveliness=LivelinessPolicy.AUTOMATIC,
                   deadline=Duration(seconds=1, nanoseconds=5))
    d = bag_metadata.qos_dict(q)
    assert d["history"] == "keep_last" and d["depth"] == 7
    assert d["reliability"] == "best_effort" and d["durability"] == "transient_local"
    assert d["deadline"] == {"sec": 1, "nsec": 5}
    assert bag_metadata.qos_dict(type("Q", (), {**{k: getattr(q, k) for k in d}, "lifespan": Duration(
        nanoseconds=2**63 - 1)})())["lifespan"] == bag_metadata.INFINITE
    assert yaml.safe_load(bag_metadata.qos_yaml([d])) == [d]
    assert bag_metadata.qos_yaml([]) == ""


def test_ellipse_is_the_sigma_contour():
    cov = np.array([[2.0, 0.6], [0.6, 0.5]])
    mu = np.array([3.0, -1.0])
    e = markers.ellipse(mu, cov, sigma=2.0, points=40)
    assert np.allclose(e[0], e[-1])
    d = e - mu
    q = np.einsum("ka,ab,kb->k", d, np.linalg.inv(cov), d)
    np.testing.assert_allclose(q, 4.0, rtol=1e-9)


@pytest.mark.ros
def test_marker_bytes_equal_rclpy_serialization():
    from rclpy.serialization import deserialize_message, serialize_message
    from visualization_msgs.msg import MarkerArray

    rng = np.random.default_rng(7)
    est = {i: (rng.normal(size=2) * 5, np.array([[0.3, 0.1], [0.1, 0.2]]) * (i + 1)) for i in range(6)}
    truth = rng.random((6, 2)) * 20
    specs = markers.build(truth, est, sigma=2.0)
    assert {m.ns for m in specs} == set(markers.NAMESPACES)
    raw = markers.encode(specs, 1_797_131_258_123_456_789)
    ref_raw = serialize_message(markers.to_message(specs, 1_797_131_258_123_456_789))
    ref = deserialize_message(ref_raw, MarkerArray)  # colours through float32, like ours
    # the same layout (CDR leaves padding bytes unspecified, so they are not compared) and fields
    assert len(raw) == len(ref_raw)
    back = deserialize_message(raw, MarkerArray)
    assert compare(ref, back) == []
    assert compare(ref, deserialize_message(markers.encode(specs[:-1], 1_797_131_258_123_456_789), MarkerArray))
    ell = next(m for m in back.markers if m.ns == "covariance" and m.id == 2)
    assert len(ell.points) == markers.ELLIPSE_POINTS + 1 and back.markers[0].header.frame_id == "map"
    assert deserialize_message(markers.encode(markers.build(None, {}), 0), MarkerArray) == MarkerArray()


@pytest.mark.ros
def test_cdr_readers_match_rclpy():
    from builtin_interfaces.msg import Time
    from rclpy.serialization import serialize_message

    from dmsmd_ros.ros.interfaces import cdr_read, wire

    stamp = Time(sec=12, nanosec=345)
    cov = np.array([[0.5, 0.1], [0.1, 0.25]])
    raw = wire.encode_estimate(np.array([1.5, -2.0]), cov, stamp)
    e = cdr_read.pose_with_covariance_stamped(raw)
    assert e.header.stamp_ns == 12 * 10**9 + 345 and e.header.frame_id == "map"
    assert wire.encode_estimate(np.array([1.5, -2.0]), cov, 12 * 10**9 + 345) == raw  # a stamp in ns
    assert list(e.position) == [1.5, -2.0, 0.0] and np.array_equal(e.covariance[:2, :2], cov)
    truth = np.array([[0.0, 1.0], [2.0, 3.0], [4.0, 5.5]])
    h, pos = cdr_read.pose_array(serialize_message(wire.encode_truth(truth, stamp)))
    assert np.array_equal(pos[:, :2], truth) and h.stamp_ns == cdr_read.stamp_ns(raw)
    h, st = cdr_read.diagnostic_array(serialize_message(wire.encode_status("dmsmd/agent_3", stamp,
                                                                          {"step": 7, "finished": True}, 1, "x")))
    assert st[0].values == {"step": "7", "finished": "True"} and st[0].level == 1 and st[0].hardware_id == "agent_3"
    with pytest.raises(cdr_read.CdrReadError):
        cdr_read.diagnostic_array(serialize_message(wire.encode_status("a", stamp, {"k": 1}))[:-3])


@pytest.mark.ros
@pytest.mark.parametrize("frame_id", ["", "m", "map", "odom", "base_link", "ümlaut_frame"])
def test_estimate_bytes_deserialize_in_rclpy(frame_id):
    """Our struct-packed estimate is a valid PoseWithCovarianceStamped for any frame-id length
    (the padding before the doubles depends on it)."""
    from geometry_msgs.msg import PoseWithCovarianceStamped
    from rclpy.serialization import deserialize_message

    from dmsmd_ros.ros.interfaces import wire

    cov = np.array([[0.5, 0.1], [0.1, 0.25]])
    m = deserialize_message(wire.encode_estimate(np.array([1.5, -2.0]), cov, 7 * 10**9 + 11, frame_id),
                            PoseWithCovarianceStamped)
    assert (m.header.stamp.sec, m.header.stamp.nanosec, m.header.frame_id) == (7, 11, frame_id)
    p, q = m.pose.pose.position, m.pose.pose.orientation
    assert (p.x, p.y, p.z, q.x, q.y, q.z, q.w) == (1.5, -2.0, 0.0, 0.0, 0.0, 0.0, 1.0)
    expected = np.zeros((6, 6))
    expected[:2, :2] = cov
    assert np.array_equal(np.asarray(m.pose.covariance).reshape(6, 6), expected)


# ---------------------------------------------------------------------------
# one recorded run, read back independently

@pytest.fixture(scope="module")
def recorded(tmp_path_factory):
    sc = make_scenario("ring", 8, noise=2.0)
    path = tmp_path_factory.mktemp("rec") / "ring8.mcap"
    ns = unique_namespace("rec")
    res, published, factory = record_run(path, sc, ns, steps=30, seed=3)
    return sc, path, ns, res, published, factory


@pytest.mark.ros
def test_every_published_message_is_recorded_and_decodes_field_by_field(recorded):
    sc, path, ns, res, published, factory = recorded
    assert factory.error is None
    assert res.startup_seconds < 4.0  # wait_until_matched ends once the latched truth is in (not at 5 s)
    n = sc.n
    marginal_topics = [t for t in published if "/to_" in t]
    assert len(marginal_topics) == 2 * len(sc.edges)
    for t in marginal_topics:  # step 0 and one per step: the first and the last message are in the file
        assert len(published[t]) == res.steps + 1
    assert sum(1 for t in published if t.endswith("/estimate")) == n
    assert f"{ns}/world/ground_truth" in published and f"{ns}/viz/markers" in published
    for reader in ("mcap_ros2", "rosbags"):
        assert mismatches(path, published, reader) == [], reader


@pytest.mark.ros
def test_raw_messages_are_stored_byte_for_byte(recorded):
    from mcap.reader import make_reader

    _, path, _, _, published, _ = recorded
    stored: dict[str, list[bytes]] = {}
    with open(path, "rb") as f:
        for _, ch, m in make_reader(f).iter_messages(log_time_order=False):
            stored.setdefault(ch.topic, []).append(m.data)
    for topic, items in published.items():
        if "/to_" in topic or topic.endswith(("/measurements", "/estimate")):
            assert stored[topic] == [raw for raw, _ in items], topic


@pytest.mark.ros
@pytest.mark.parametrize("reader", ["mcap_ros2", "rosbags"])
def test_a_wrong_schema_fails_the_same_checks(recorded, tmp_path, reader):
    """Negative control: the comparison must catch a schema that does not describe the bytes."""
    _, path, _, _, published, _ = recorded
    text, _ = schemas.schema_text("std_msgs/msg/Float64MultiArray")
    parts = schemas.parse_definition(text)
    wrong = text.replace(parts["std_msgs/MultiArrayDimension"],
                         "string label\nuint32 stride\nuint32 size\n")  # two fields swapped
    assert wrong != text
    bad = tmp_path / "wrong.mcap"
    rewrite_with_schema(path, bad, "std_msgs/msg/Float64MultiArray", wrong)
    assert mismatches(bad, published, reader) != []
    # and rebuilding the good one the same way passes (the rewrite itself is faithful)
    good = tmp_path / "same.mcap"
    rewrite_with_schema(path, good, "std_msgs/msg/Float64MultiArray", text)
    assert mismatches(good, published, reader) == []


@pytest.mark.ros
def test_embedded_schemas_hash_to_the_channel_type_hashes(recorded, tmp_path):
    """rosbags computes RIHS01 from each embedded schema text; it must equal topic_type_hash."""
    from mcap.reader import make_reader

    _, path, _, _, _, _ = recorded
    with open(path, "rb") as f:
        summary = make_reader(f).get_summary()
    _, hashes, _ = decoded_by_rosbags(path, messages=False)
    for ch in summary.channels.values():
        assert ch.metadata["topic_type_hash"] == hashes[ch.topic], ch.topic
    # negative control: a changed schema changes the hash
    text, _ = schemas.schema_text("geometry_msgs/msg/PoseArray")
    bad = tmp_path / "wrong_hash.mcap"
    rewrite_with_schema(path, bad, "geometry_msgs/msg/PoseArray", text.replace("Pose[] poses", "Pose[2] poses"))
    _, bad_hashes, types = decoded_by_rosbags(bad, messages=False)
    truth = next(t for t, ty in types.items() if ty == "geometry_msgs/msg/PoseArray")
    assert bad_hashes[truth] != hashes[truth]


@pytest.mark.ros
def test_file_follows_the_ros2_profile(recorded):
    from mcap.reader import make_reader

    sc, path, ns, _, _, _ = recorded
    with open(path, "rb") as f:
        r = make_reader(f)
        header = r.get_header()
        summary = r.get_summary()
        attachments = {a.name: a for a in r.iter_attachments()}
        meta = {m.name: m.metadata for m in r.iter_metadata()}
        times = [(ch.topic, m.log_time, m.publish_time) for _, ch, m in r.iter_messages()]
    assert header.profile == "ros2"
    assert summary.statistics is not None and summary.statistics.message_count == len(times)
    assert summary.chunk_indexes and {c.compression for c in summary.chunk_indexes} == {"zstd"}
    for s in summary.schemas.values():
        assert s.encoding == "ros2msg"
        assert s.data.decode() == schemas.schema_text(s.name)[0]
    installed = {t: schemas.type_hash(t) for t in schemas.RECORDED_TYPES}
    for ch in summary.channels.values():
        assert ch.message_encoding == "cdr"
        assert set(ch.metadata) == {"offered_qos_profiles", "topic_type_hash"}
        assert ch.metadata["topic_type_hash"] == installed[summary.schemas[ch.schema_id].name]
        offers = yaml.safe_load(ch.metadata["offered_qos_profiles"])
        assert isinstance(offers, list) and offers and {"reliability", "durability", "history"} <= set(offers[0])
    latched = next(c for c in summary.channels.values() if c.topic.endswith("/ground_truth"))
    assert yaml.safe_load(latched.metadata["offered_qos_profiles"])[0]["durability"] == "transient_local"
    assert attachments["scenario.yaml"].data.decode() == dump_scenario(sc)
    assert meta["dmsmd"]["namespace"] == ns and meta["dmsmd"]["source"] == "simulate"
    info = yaml.safe_load(meta["rosbag2"]["serialized_metadata"])
    assert info["version"] == 9 and info["storage_identifier"] == "mcap"
    assert info["message_count"] == len(times)
    assert {t["topic_metadata"]["name"] for t in info["topics_with_message_count"]} == {
        c.topic for c in summary.channels.values()}
    # log time = DDS reception time, publish time = DDS source time: ns of the system clock, the
    # publish time first (the latched ground truth was published before the recorder existed)
    start = int(meta["dmsmd"]["started_ns"])
    assert meta["dmsmd_end"]["lost"] == "0" and meta["dmsmd_end"]["dropped"] == "0"
    for topic, log_t, pub_t in times:
        assert start - 10**9 < log_t < time.time_ns()
        assert (0 if topic.endswith("/ground_truth") else start - 10**9) < pub_t <= log_t, topic
    assert [t for _, t, _ in times] == sorted(t for _, t, _ in times)  # iter_messages: log-time order


@pytest.mark.ros
def test_recording_does_not_change_the_estimates(recorded):
    from dmsmd_ros.ros.localization.driver import run_simulation

    sc, _, _, res, _, _ = recorded
    plain = run_simulation(sc, "marginal", res.steps, 3, namespace=unique_namespace("plain"))
    assert plain.steps == res.steps
    for a, b in zip(res.final, plain.final):
        assert a.var_ids == b.var_ids
        assert np.array_equal(a.info, b.info) and np.array_equal(a.eta, b.eta)
    # and the recording is not a no-op: the run above recorded every estimate
    assert res.steps == 30


@pytest.mark.ros
@pytest.mark.parametrize("compression, writer_process, use_tap", [
    ("lz4", True, True), ("none", True, True), ("zstd", False, True),
    ("zstd", True, False),  # the driver recording over DDS subscriptions, as the recorder executable does
])
def test_recording_options(tmp_path, compression, writer_process, use_tap):
    from mcap.reader import make_reader

    sc = make_scenario("line", 3)
    path = tmp_path / f"c_{compression}.mcap"
    _res, published, factory = record_run(path, sc, unique_namespace("cmp"), steps=5, seed=1, compression=compression,
                                          writer_process=writer_process, use_tap=use_tap)
    assert (factory.recorder.tap is not None) == use_tap
    assert factory.error is None
    with open(path, "rb") as f:
        summary = make_reader(f).get_summary()
    assert {c.compression for c in summary.chunk_indexes} == {"" if compression == "none" else compression}
    assert mismatches(path, published, "mcap_ros2") == []


@pytest.mark.ros
def test_bag_directory_with_metadata_v9(tmp_path):
    sc = make_scenario("ring", 4)
    bag = tmp_path / "ring_bag"
    _res, published, factory = record_run(bag, sc, unique_namespace("bag"), steps=6, seed=2)
    assert factory.error is None
    assert sorted(p.name for p in bag.iterdir()) == ["metadata.yaml", "ring_bag_0.mcap"]
    meta = yaml.safe_load((bag / "metadata.yaml").read_text())["rosbag2_bagfile_information"]
    assert meta["version"] == 9 and meta["storage_identifier"] == "mcap"
    assert meta["relative_file_paths"] == ["ring_bag_0.mcap"]
    assert meta["files"][0]["message_count"] == meta["message_count"]
    for t in meta["topics_with_message_count"]:
        tm = t["topic_metadata"]
        assert tm["type_description_hash"] == schemas.type_hash(tm["type"])
        assert isinstance(tm["offered_qos_profiles"], list)
    # rosbags reads the directory (checks each schema against type_description_hash) field by field
    assert mismatches(bag, published, "rosbags") == []


# ---------------------------------------------------------------------------
# faults


def _default_sigint() -> None:
    """In the child before exec: SIGINT as a terminal's Ctrl-C finds it.  A test run started in
    the background (``cmd &``, nohup) ignores SIGINT, its children inherit that, and Python then
    leaves SIGINT ignored, as it should for a background job."""
    signal.signal(signal.SIGINT, signal.SIG_DFL)


def _simulate(args: list[str], **kw) -> subprocess.Popen:
    env = {**os.environ, "PYTHONPATH": str(REPO), "PYTHONUNBUFFERED": "1"}
    env.setdefault("ROS_AUTOMATIC_DISCOVERY_RANGE", "LOCALHOST")
    return subprocess.Popen([sys.executable, "-m", "dmsmd_ros.ros.simulate", "--no-progress", *args], cwd=REPO,
                            env=env, stdout=subprocess.PIPE, stderr=subprocess.PIPE, text=True,
                            preexec_fn=_default_sigint, **kw)


@pytest.mark.ros
@pytest.mark.parametrize("case", ["parent_is_a_file", "proc", "bag_dir_not_empty", "is_a_directory"])
def test_unwritable_path_is_a_clear_error_before_the_run(tmp_path, case):
    (tmp_path / "plain_file").write_text("x")
    (tmp_path / "full_bag").mkdir()
    (tmp_path / "full_bag" / "other").write_text("x")
    (tmp_path / "adir.mcap").mkdir()
    path = {"parent_is_a_file": tmp_path / "plain_file" / "run.mcap", "proc": Path("/proc/dmsmd/run.mcap"),
            "bag_dir_not_empty": tmp_path / "full_bag", "is_a_directory": tmp_path / "adir.mcap"}[case]
    p = _simulate(["--steps", "3", "--namespace", unique_namespace("bad"), "--record", str(path)])
    out, err = p.communicate(timeout=60)
    assert p.returncode == 2, (out, err)
    assert err.startswith("error: ") and "Traceback" not in err and str(path.parent) in err, err
    assert "steps, seed" not in out  # nothing ran


@pytest.mark.ros
@pytest.mark.slow
@pytest.mark.parametrize("args, message", [
    (["-p", "output:=/proc/dmsmd/x.mcap"], "cannot create directory"),
    (["-p", "compression:=brotli"], "parameter compression"),
    (["-p", "namespace:=/elsewhere"], "-r __ns:="),
    (["-r", "__ns:=/a b"], "ROS arguments"),
    (["-p", "scenario:=/nonexistent.yaml"], "does not exist"),
])
def test_recorder_executable_stops_on_bad_parameters(tmp_path, args, message):
    from rosutil import executable, sourced_env

    env = sourced_env()
    out = subprocess.run([executable("recorder", env), "--ros-args", "-p", f"output:={tmp_path / 'r.mcap'}", *args],
                         env=env, capture_output=True, text=True, cwd=tmp_path, timeout=120)
    assert out.returncode == 2, out.stderr
    assert message in out.stderr and "Traceback" not in out.stderr, out.stderr
    assert not (tmp_path / "r.mcap").exists() or "output" in args[1]


def test_one_writer_per_file(tmp_path):
    from dmsmd_ros.ros.recording.mcap_file import McapFile, RecordingError
    from dmsmd_ros.ros.recording.output import RecorderError, resolve_output

    path = tmp_path / "one.mcap"
    first = McapFile(path)
    with pytest.raises(RecordingError, match="another recording"):
        McapFile(path)
    with pytest.raises(RecorderError, match="another recording"):
        resolve_output(path)
    stats = first.close()
    assert stats.complete and path.read_bytes().endswith(MCAP_MAGIC)
    resolve_output(path)  # free again


@contextmanager
def _tmpfs(where: Path, options: str) -> Iterator[Path]:
    """A small tmpfs mounted at ``where`` (skips the test where mounting is not allowed)."""
    where.mkdir()
    if subprocess.run(["mount", "-t", "tmpfs", "-o", options, "tmpfs", str(where)], capture_output=True).returncode:
        pytest.skip("cannot mount a tmpfs here (needs root and CAP_SYS_ADMIN)")
    try:
        yield where
    finally:
        subprocess.run(["umount", "-l", str(where)], check=False)


@pytest.mark.ros
def test_read_only_file_system_is_a_clear_error(tmp_path):
    from dmsmd_ros.ros.recording.driver_recording import recorder_factory_for
    from dmsmd_ros.ros.recording.output import RecorderError

    with _tmpfs(tmp_path / "ro", "size=64k,ro") as mnt, pytest.raises(RecorderError, match=r"[Rr]ead-only file system"):
        recorder_factory_for(mnt / "run.mcap", "/x")


def _wait_for_file(path: Path, size: int, proc: subprocess.Popen, timeout: float = 60.0) -> None:
    end = time.monotonic() + timeout
    while time.monotonic() < end:
        if proc.poll() is not None:
            raise AssertionError(f"simulate ended early: {proc.communicate()}")
        if path.exists() and path.stat().st_size >= size:
            return
        time.sleep(0.05)
    raise AssertionError(f"{path} did not reach {size} bytes")


@pytest.mark.ros
@pytest.mark.slow
@pytest.mark.parametrize("sig", [signal.SIGINT, signal.SIGTERM])
def test_a_signal_mid_run_finishes_the_file(tmp_path, sig):
    from mcap.reader import make_reader

    path = tmp_path / "sig.mcap"
    p = _simulate(["--steps", "100000", "--namespace", unique_namespace("sig"), "--record", str(path)])
    try:
        _wait_for_file(path, 40_000, p)  # a few chunks are in
        p.send_signal(sig)
        out, err = p.communicate(timeout=60)
    finally:
        if p.poll() is None:
            p.kill()
    assert p.returncode == 0, (out, err)  # a stop by signal is a clean stop (docs/ros.md, "Stopping")
    assert "Traceback" not in err and "FATAL" not in err and f"stopped by {sig.name}" in err, err
    data = path.read_bytes()
    assert data.endswith(MCAP_MAGIC)
    with open(path, "rb") as f:
        r = make_reader(f)
        summary = r.get_summary()
        n = sum(1 for _ in r.iter_messages())
        meta = {m.name for m in r.iter_metadata()}
    assert summary.statistics.message_count == n > 100
    assert "rosbag2" in meta


@pytest.mark.ros
@pytest.mark.slow
@pytest.mark.parametrize("sig", [signal.SIGINT, signal.SIGTERM])
def test_recorder_executable_finishes_its_file_on_a_signal(tmp_path, sig):
    from mcap.reader import make_reader
    from rosutil import executable, sourced_env

    env = sourced_env()
    out = tmp_path / "idle.mcap"
    scenario_file = tmp_path / "line.yaml"
    save_scenario(make_scenario("line", 3), scenario_file)
    rec = subprocess.Popen([executable("recorder", env), "--ros-args", "-p", f"output:={out}",
                            "-r", f"__ns:={unique_namespace('idle')}", "-p", f"scenario:={scenario_file}"],
                           env=env, stdout=subprocess.PIPE, stderr=subprocess.PIPE, text=True)
    try:
        _wait_for_file(out, 100, rec)
        time.sleep(1.0)
        rec.send_signal(sig)
        _, err = rec.communicate(timeout=60)
    finally:
        if rec.poll() is None:
            rec.kill()
    assert rec.returncode == 0 and "Traceback" not in err and "complete" in err, err
    with open(out, "rb") as f:
        r = make_reader(f)
        assert r.get_summary().statistics is not None
        assert {a.name for a in r.iter_attachments()} == {"scenario.yaml"}
        assert {m.name for m in r.iter_metadata()} == {"dmsmd", "dmsmd_end", "rosbag2"}


def _linear_scan(path: Path) -> tuple[list, bool, str]:
    """Messages readable by a linear scan (mcap's StreamReader, chunk CRCs checked)."""
    from mcap.records import Channel, Footer, Message
    from mcap.stream_reader import StreamReader

    channels, msgs, complete, problem = {}, [], False, ""
    with open(path, "rb") as f:
        try:
            for r in StreamReader(f, validate_crcs=True).records:
                if isinstance(r, Channel):
                    channels[r.id] = r.topic
                elif isinstance(r, Message):
                    msgs.append((channels[r.channel_id], r.log_time, r.data))
                elif isinstance(r, Footer):
                    complete = True
        except Exception as exc:  # the end of a truncated file
            problem = type(exc).__name__
    return msgs, complete, problem


def _steps_contiguous(msgs: list) -> dict[str, list[int]]:
    from dmsmd_ros.ros.interfaces import cdr

    steps: dict[str, list[int]] = {}
    for topic, _, data in msgs:
        if "/to_" in topic:
            steps.setdefault(topic, []).append(int(cdr.decode(data).data[4]))
    for topic, s in steps.items():
        assert s == list(range(s[0], s[0] + len(s))) and s[0] == 0, topic
    return steps


@pytest.mark.ros
@pytest.mark.slow
def test_sigkill_keeps_every_complete_chunk(tmp_path):
    path = tmp_path / "kill.mcap"
    p = _simulate(["--steps", "100000", "--namespace", unique_namespace("kill"), "--record", str(path)])
    try:
        _wait_for_file(path, 60_000, p)
        time.sleep(1.5)  # more chunks, and one in progress
        killed_at = time.time_ns()
        p.send_signal(signal.SIGKILL)
        _, err = p.communicate(timeout=30)
    finally:
        if p.poll() is None:
            p.kill()
    msgs, complete, problem = _linear_scan(path)
    # no footer: the file just stops after a complete chunk.  Or, rarely, complete: the kernel closes
    # the dead parent's pipe before it sends the writer its death signal (PR_SET_PDEATHSIG), and a
    # writer that sees the end of the pipe in that moment finishes the file (mcap_process.py)
    assert (not complete and problem == "EndOfFile") or (complete and not problem), (p.returncode, err[-3000:])
    assert len(msgs) > 1000
    steps = _steps_contiguous(msgs)  # no holes: a complete prefix of every edge's stream
    assert min(len(s) for s in steps.values()) > 10
    # what is lost is at most the chunk in progress: flush_interval (1 s) plus scheduling slack
    assert killed_at - max(t for _, t, _ in msgs) < 3 * 10**9
    # the report reads it too, says whether it is incomplete (exit 1), and exits 0 on a finished file
    from recutil import run

    r = run(["-m", "dmsmd_ros.report", str(path), "--out", str(tmp_path / "rep")])
    assert "Traceback" not in r.stderr, r.stderr
    assert r.returncode == (0 if complete else 1) and (complete or "incomplete" in r.stderr), r.stderr
    assert json.loads((tmp_path / "rep" / "summary.json").read_text())["complete"] is complete


@pytest.mark.ros
@pytest.mark.slow
def test_full_disk_stops_the_recording_cleanly(tmp_path):
    with _tmpfs(tmp_path / "small", "size=600k") as mnt:
        path = mnt / "full.mcap"
        p = _simulate(["--steps", "100000", "--namespace", unique_namespace("full"), "--record", str(path)])
        try:
            end = time.monotonic() + 90
            while time.monotonic() < end and p.poll() is None:
                if path.exists() and os.statvfs(mnt).f_bavail * os.statvfs(mnt).f_frsize < 300_000:
                    break
                time.sleep(0.1)
            time.sleep(3.0)  # the next chunk cannot fit: the recorder hits ENOSPC and stops
            p.send_signal(signal.SIGINT)
            out, err = p.communicate(timeout=60)
        finally:
            if p.poll() is None:
                p.kill()
        assert "Traceback" not in err, err
        assert err.count("no space left on the device") <= 2, err  # once from the node, once in the summary
        assert "no space left on the device" in err, err
        assert p.returncode == 1, (out, err)  # the recording failed
        msgs, complete, problem = _linear_scan(path)
        assert not complete and problem == "EndOfFile"
        assert len(msgs) > 100
        _steps_contiguous(msgs)


# ---------------------------------------------------------------------------
# the writer process (dmsmd_ros.ros.recording.mcap_process)


def _messages_in(path: Path) -> int:
    msgs, complete, _ = _linear_scan(path)
    return len(msgs) if complete else -len(msgs)


def test_writer_process_finishes_the_file_of_a_program_that_never_closes_it(tmp_path):
    path = tmp_path / "noclose.mcap"
    code = (
        "import sys\n"
        "from dmsmd_ros.ros.recording.mcap_process import McapFileProcess\n"
        f"f = McapFileProcess({str(path)!r})\n"
        "k = f.add_channel('/t', 'std_msgs/msg/Float64MultiArray', 'float64[] data', [], '', '')\n"
        "f.put_many([(k, i, i, b'x' * 40) for i in range(1, 501)])\n"
        "sys.exit(0)\n"
    )
    r = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True, timeout=60,
                       env={**os.environ, "PYTHONPATH": str(REPO)})
    assert r.returncode == 0 and "Traceback" not in r.stderr, r.stderr
    assert _messages_in(path) == 500  # complete (footer written) and every message in it


def test_a_dead_writer_process_is_one_clear_error_and_keeps_the_complete_chunks(tmp_path):
    from dmsmd_ros.ros.recording.mcap_process import McapFileProcess

    path = tmp_path / "dead.mcap"
    f = McapFileProcess(path, chunk_size=4096, flush_interval=0.01)
    k = f.add_channel("/t", "std_msgs/msg/Float64MultiArray", "float64[] data", [], "", "")
    f.put_many([(k, i, i, b"y" * 100) for i in range(1, 201)])
    f._send("stats")  # a round trip: everything above is written (and flushed) by now
    assert f._receive(30)[0] == "stats"
    f._proc.kill()
    f._proc.wait()
    for _ in range(3):
        f.put_many([(k, 1000, 1000, b"z")])  # refused, counted, no exception
    assert f.error is not None and "writer process died" in f.error
    stats = f.close()
    assert not stats.complete and stats.dropped >= 2 and "writer process died" in stats.error
    n = _messages_in(path)
    assert n < 0 and -n >= 150  # incomplete, but the complete chunks are readable


# ---------------------------------------------------------------------------
# the standalone recorder of a multi-process run


@pytest.mark.ros
@pytest.mark.slow
def test_recorder_executable_records_a_multi_process_run(tmp_path):
    from rosutil import executable, sourced_env
    from test_ros_multiprocess import start_network, stop

    from dmsmd_ros.ros.localization.driver import run_simulation

    sc = make_scenario("ring", 8, noise=2.0)
    scenario_file = tmp_path / "ring8.yaml"
    save_scenario(sc, scenario_file)
    ns = unique_namespace("mprec")
    steps, seed = 30, 5
    env = sourced_env()
    out = tmp_path / "mp.mcap"
    rec = subprocess.Popen(
        [executable("recorder", env), "--ros-args", "-p", f"output:={out}", "-r", f"__ns:={ns}",
         "-p", f"scenario:={scenario_file}", "-p", "exit_when_done:=true", "-p", "discovery_period:=0.1"],
        env=env, stdout=subprocess.PIPE, stderr=subprocess.PIPE, text=True)
    # start the network once the recorder is up (its writer process started, discovery running)
    seen = []
    end = time.monotonic() + 60
    while time.monotonic() < end and rec.poll() is None:
        line = rec.stderr.readline()
        seen.append(line)
        if f"recording {ns} to" in line:
            break
    assert any(f"recording {ns} to" in line for line in seen), seen
    from ros_probe import Probe

    def recorder_sees_every_agent() -> None:  # its subscriptions to every agent's status are up
        with Probe("recorder_probe") as probe:
            probe.wait_for(lambda: all(
                any(s.node_name == "recorder_reader" for s in probe.node.get_subscriptions_info_by_topic(
                    topics.status(ns, i))) for i in range(8)), 120)

    # the world stays up after the run (a 30-step run ends within a second of its start): the recorder is
    # sure to see its latched heartbeat, whose seed the report regenerates the missed first measurements from
    world, agents = start_network(scenario_file, 8, ns, steps, seed, env, before_world=recorder_sees_every_agent,
                                  world_args=["-p", "exit_when_done:=false"])
    try:
        _, rec_err = rec.communicate(timeout=150)
        rec_err = "".join(seen) + rec_err
        assert rec.returncode == 0, rec_err
        assert "complete" in rec_err
    finally:
        stop([world, *agents, rec])
    report = subprocess.run([executable("report", env), str(out), "--out", str(tmp_path / "rep")], env=env,
                            capture_output=True, text=True)
    assert report.returncode == 0, report.stderr
    values = json.loads((tmp_path / "rep" / "summary.json").read_text())
    # "interpolated" if a message went missing in between (DDS on a loaded machine), see analysis.py
    assert values["last_step"] == steps and values["step_mapping"] in ("exact", "interpolated") and values["complete"]
    # the report's final error is that of the last estimates, as an independent reader decodes them
    from recutil import decoded_by_mcap_ros2

    decoded = decoded_by_mcap_ros2(out)
    last = np.array([[decoded[f"{ns}/agent_{i}/estimate"][-1].pose.pose.position.x,
                      decoded[f"{ns}/agent_{i}/estimate"][-1].pose.pose.position.y] for i in range(8)])
    assert values["final_error"] == pytest.approx(float(np.linalg.norm(last - sc.positions, axis=1).mean()),
                                                  rel=1e-12)
    # a run without start-up timeouts is the single-process run (test_ros_multiprocess); on a loaded
    # machine the multi-process network can time out at start, recorded or not
    final = [{kv.key: kv.value for kv in decoded[f"{ns}/agent_{i}/status"][-1].status[0].values} for i in range(8)]
    if all(v.get("timeouts", "0") == "0" for v in final):
        single = run_simulation(sc, "marginal", steps, seed, namespace=unique_namespace("mpsingle"))
        np.testing.assert_allclose(last, single.own_means, rtol=0, atol=1e-9)
    # joining a starting network, the recorder may miss the first messages (the world's first burst of
    # measurements, the first marginals: see RecorderNode._has_other_subscriber) but has the rest, and the
    # centralized reference is still there (missing measurements regenerated from the recorded seed)
    assert values["messages_by_role"]["estimate"] >= 8 * (steps // 2)
    assert values["central_final_error"] is not None and not any("stops at" in n for n in values["notes"]), \
        values["notes"]
    for i, j in sc.edges:
        for topic in (f"{ns}/agent_{i}/to_{j}", f"{ns}/agent_{j}/to_{i}"):
            got = [int(m.data[4]) for m in decoded[topic]]
            assert got == list(range(got[0], steps + 1)) and got[0] < steps // 2, topic
