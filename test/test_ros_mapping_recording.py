"""A recorded mapping run: every published message is in the file and decodes field by field in two
independent readers; the mapping scenario is attached; the report recognizes it and scores the maps."""

from __future__ import annotations

from collections import defaultdict

import numpy as np
import pytest
from recutil import mismatches, publish_spy
from rosutil import unique_namespace
from test_ros_mapping import office_small

from dmsmd_ros.mapping.metrics import floor_plan_values, grid_centers
from dmsmd_ros.ros.mapping.driver import run_mapping
from dmsmd_ros.ros.recording.driver_recording import recorder_factory_for

pytestmark = pytest.mark.ros


@pytest.fixture(scope="module")
def recorded(tmp_path_factory):
    sc = office_small()
    path = tmp_path_factory.mktemp("maprec") / "office_small.mcap"
    ns = unique_namespace("maprec")
    factory = recorder_factory_for(path, ns)
    with publish_spy() as seen:
        res = run_mapping(sc, 60, namespace=ns, recorder_factory=factory, mapper_parameters={"map_rate": 10.0})
    published = defaultdict(list)
    for topic, raw, typ in seen:
        if topic.startswith(ns + "/"):
            published[topic].append((raw, typ))
    return sc, path, ns, res, dict(published), factory


def test_every_mapping_message_is_recorded_and_decodes_in_two_readers(recorded):
    sc, path, _ns, res, published, factory = recorded
    assert factory.error is None and res.steps == 60
    n = sc.n_robots
    kinds = {t.rsplit("/", 1)[1] for t in published}
    assert {"scan", "scan_points", "pose", "map", "status", "verification", "floor_plan"} <= kinds
    marginals = [t for t in published if "/to_" in t]
    assert len(marginals) == 2 * len(sc.layout.edges)
    assert all(len(published[t]) == res.steps + 1 for t in marginals)
    assert sum(1 for t in published if t.endswith("/map")) == n
    for reader in ("mcap_ros2", "rosbags"):
        assert mismatches(path, published, reader) == [], reader


def test_the_scan_points_are_each_scans_returns_in_the_map_frame(recorded):
    """Computed here from the LaserScan and PoseStamped fields alone: p = (x, y) + r (cos, sin)(yaw + angle)."""
    from geometry_msgs.msg import PoseStamped
    from rclpy.serialization import deserialize_message
    from sensor_msgs.msg import LaserScan, PointCloud2

    from dmsmd_ros.ros.interfaces import map_wire

    sc, _path, ns, _res, published, _ = recorded
    checked = 0
    def by_stamp(topic, typ):
        msgs = [deserialize_message(r, typ) for r, _ in published[topic]]
        return {(m.header.stamp.sec, m.header.stamp.nanosec): m for m in msgs}

    for i in range(sc.n_robots):
        scans = by_stamp(f"{ns}/robot_{i}/scan", LaserScan)
        poses = by_stamp(f"{ns}/robot_{i}/pose", PoseStamped)
        clouds = list(by_stamp(f"{ns}/robot_{i}/scan_points", PointCloud2).values())
        assert len(clouds) == len(scans) > 0
        for cloud in clouds:
            assert cloud.header.frame_id == "map"
            key = (cloud.header.stamp.sec, cloud.header.stamp.nanosec)
            scan, pose = scans[key], poses[key]
            q = pose.pose.orientation
            yaw = np.arctan2(2 * (q.w * q.z + q.x * q.y), 1 - 2 * (q.y ** 2 + q.z ** 2))
            r = np.asarray(scan.ranges, dtype=float)
            angles = scan.angle_min + scan.angle_increment * np.arange(len(r))
            hit = np.isfinite(r) & (r >= scan.range_min) & (r <= scan.range_max)
            want = np.column_stack([pose.pose.position.x + r[hit] * np.cos(yaw + angles[hit]),
                                    pose.pose.position.y + r[hit] * np.sin(yaw + angles[hit])])
            got = map_wire.decode_scan_points(cloud)
            np.testing.assert_allclose(got, want, rtol=0, atol=1e-4)  # float32 in the cloud
            checked += 1
    assert checked >= sc.n_robots


def test_the_mapping_scenario_is_attached(recorded):
    from mcap.reader import make_reader

    from dmsmd_ros.mapping.scenario import dump_mapping_scenario, mapping_scenario_from_yaml

    sc, path, *_ = recorded
    with open(path, "rb") as f:
        reader = make_reader(f)
        atts = {a.name: a.data for a in reader.iter_attachments()}
        meta = {m.name: m.metadata for m in reader.iter_metadata()}
    assert meta["dmsmd"]["kind"] == "mapping" and meta["dmsmd"]["agents"] == str(sc.n_robots)
    back = mapping_scenario_from_yaml(atts["scenario.yaml"])
    assert dump_mapping_scenario(back) == dump_mapping_scenario(sc)


def test_report_of_a_mapping_recording(recorded, tmp_path):
    import json

    from dmsmd_ros.report.__main__ import main
    from dmsmd_ros.report.mapping import map_l1, read_mapping

    sc, path, ns, res, published, _ = recorded
    out = tmp_path / "report"
    assert main([str(path), "--out", str(out), "--quiet"]) == 0
    for name in ("maps_final.png", "maps_over_time.png", "map_l1.png", "summary.md", "summary.json"):
        assert (out / name).stat().st_size > 0, name
    values = json.loads((out / "summary.json").read_text())
    assert values["kind"] == "mapping" and values["robots"] == sc.n_robots and values["last_step"] == 60
    # the bytes of one step's marginals, as the driver counted them (core/wire_size.py); nothing missed
    assert [values["bytes_per_robot_step"][str(i)] for i in range(sc.n_robots)] == res.bytes_per_robot_step
    n_marginals = sum(len(v) for t, v in published.items() if "/to_" in t)
    assert values["missing_marginals"] == {"expected": n_marginals, "missing": 0, "by_topic": {}}
    assert "no marginals missing" in (out / "summary.md").read_text()
    rec = read_mapping(path)
    # the floor plan read back is the rasterized truth; the last map of each robot is the one it published last
    xs, ys = grid_centers(sc.layout.floor, 0.2)
    np.testing.assert_array_equal(rec.floor.values, floor_plan_values(sc.layout.floor, xs, ys, 0.2))
    for i in range(sc.n_robots):
        assert len(rec.maps[i]) == len(published[f"{ns}/robot_{i}/map"])
        assert len(rec.verification[i]) > 100
        l1 = map_l1(rec.maps[i][-1], rec.verification[i])
        assert values["final_map_l1"][str(i)] == pytest.approx(l1)
        assert 0.0 < l1 < 0.5  # better than the uninformed map (0.5 everywhere)


def test_the_mapping_report_needs_no_ros(recorded, tmp_path):
    from recutil import report_without_ros

    from dmsmd_ros.report.__main__ import main

    path = recorded[1]
    assert main([str(path), "--out", str(tmp_path / "with"), "--quiet"]) == 0
    p = report_without_ros([str(path), "--out", str(tmp_path / "without"), "--quiet"])
    assert p.returncode == 0, p.stderr
    assert (tmp_path / "without" / "summary.json").read_text() == (tmp_path / "with" / "summary.json").read_text()


def test_map_l1_against_an_exact_answer():
    from dmsmd_ros.mapping.lidar import LabelledPoints
    from dmsmd_ros.report.mapping import Grid, map_l1

    values = np.array([[0, 100], [-1, 40]], dtype=np.int8)  # rows: y = 0..1, 1..2; columns: x = 0..1, 1..2
    g = Grid(0, 1.0, (0.0, 0.0), values)
    pts = LabelledPoints(np.array([[0.5, 0.5], [1.5, 0.5], [0.5, 1.5], [1.5, 1.5], [5.0, 5.0]]),
                         np.array([1.0, 1.0, 0.0, 0.0, 1.0]))
    # |1 - 0| + |1 - 1| + |0 - 0.5| + |0 - 0.4| + |1 - 0.5| (off the grid)
    assert map_l1(g, pts) == pytest.approx((1 + 0 + 0.5 + 0.4 + 0.5) / 5)
