"""Floor plan, trajectories and the LiDAR: ray casting against hand-made walls, scans -> labelled points."""

from __future__ import annotations

import math

import numpy as np
import pytest

from dmsmd_ros.mapping.floorplan import FloorPlanError, corridor_floor, office_floor
from dmsmd_ros.mapping.lidar import (
    LabelledPoints,
    LidarConfig,
    ScanError,
    cast_rays,
    scan_to_points,
    simulate_scan,
    true_ranges,
)
from dmsmd_ros.mapping.trajectories import Trajectory, corridor_trajectories, office_trajectories, polyline_distance

WALL = np.array([[2.0, -1.0, 2.0, 1.0]])  # x = 2, y in [-1, 1]
BOX = np.array([[0, 0, 4, 0], [4, 0, 4, 4], [4, 4, 0, 4], [0, 4, 0, 0]], dtype=float)  # a 4 m square room


def _segment_distance(p: np.ndarray, walls: np.ndarray) -> np.ndarray:
    """Distance of points to the nearest wall (an independent formula for the checks)."""
    out = np.full(len(p), np.inf)
    for x1, y1, x2, y2 in walls:
        a, e = np.array([x1, y1]), np.array([x2 - x1, y2 - y1])
        t = np.clip((p - a) @ e / (e @ e), 0, 1)
        out = np.minimum(out, np.linalg.norm(p - (a + t[:, None] * e), axis=1))
    return out


def test_ray_casting_against_a_hand_made_wall():
    d = cast_rays(np.zeros(2), np.array([0.0, math.pi, math.atan2(1, 2), math.atan2(1, 2) + 1e-6, math.pi / 2]), WALL)
    assert d[0] == pytest.approx(2.0, abs=1e-12)  # straight at it
    assert np.isinf(d[1])  # away from it
    assert d[2] == pytest.approx(math.sqrt(5), abs=1e-9)  # its end point (2, 1)
    assert np.isinf(d[3])  # just past its end
    assert np.isinf(d[4])  # parallel to it
    assert np.isinf(cast_rays(np.zeros(2), np.array([0.0]), WALL, max_range=1.9)[0])  # beyond the range
    # the nearest of several walls wins, from any origin
    two = np.vstack([WALL, [[3.0, -1.0, 3.0, 1.0]]])
    assert cast_rays(np.array([[2.5, 0.0]]), np.array([0.0]), two)[0] == pytest.approx(0.5, abs=1e-12)
    assert cast_rays(np.array([[2.5, 0.0]]), np.array([math.pi]), two)[0] == pytest.approx(0.5, abs=1e-12)


def test_ranges_from_the_room_center_hit_the_walls():
    cfg = LidarConfig(beams=72, range_noise=0.0, range_max=10.0)
    r = true_ranges(cfg, BOX, np.array([2.0, 2.0, 0.3]))[0]
    ang = 0.3 + cfg.beam_angles()
    hits = np.column_stack([2 + r * np.cos(ang), 2 + r * np.sin(ang)])
    assert np.max(_segment_distance(hits, BOX)) < 1e-12
    assert np.all((r >= 2.0 - 1e-12) & (r <= 2 * math.sqrt(2) + 1e-12))


def test_batched_scans_equal_single_scans_bitwise():
    cfg = LidarConfig(beams=40)
    poses = np.array([[1.0, 1.0, 0.0], [2.0, 3.0, 1.0], [3.5, 0.5, -2.0]])
    batch = true_ranges(cfg, BOX, poses)
    for k, pose in enumerate(poses):
        np.testing.assert_array_equal(batch[k], true_ranges(cfg, BOX, pose)[0])
    a = simulate_scan(cfg, BOX, poses[1], np.random.default_rng(3))
    b = simulate_scan(cfg, BOX, poses[1], np.random.default_rng(3))
    np.testing.assert_array_equal(a, b)
    assert np.std(a - batch[1]) == pytest.approx(cfg.range_noise, rel=0.5)


def test_scan_to_points_labels():
    cfg = LidarConfig(beams=36, range_noise=0.0, free_per_beam=3, free_margin=0.3)
    pose = np.array([1.5, 2.0, 0.4])
    r = true_ranges(cfg, BOX, pose)[0]
    pts = scan_to_points(cfg.angle_min, cfg.angle_increment, cfg.range_min, cfg.range_max, r, *pose,
                         free_per_beam=3, free_margin=0.3, rng=np.random.default_rng(0))
    occ, free = pts.xy[pts.label == 1], pts.xy[pts.label == 0]
    assert len(occ) == 36 and len(free) == 3 * 36
    assert np.max(_segment_distance(occ, BOX)) < 1e-12  # hits lie on the walls
    assert np.min(_segment_distance(free, BOX)) > 0  # free points lie inside the room ...
    assert np.all((free > 0) & (free < 4))
    # ... at least free_margin before the hit and beyond range_min along their beam
    dist = np.linalg.norm(free - pose[:2], axis=1)
    beam_r = np.repeat(r, 3)
    assert np.all(dist <= beam_r - 0.3 + 1e-12) and np.all(dist >= cfg.range_min - 1e-12)


def test_scan_to_points_invalid_and_missing_returns():
    base = dict(angle_min=0.0, angle_increment=math.pi / 2, range_min=0.2, range_max=5.0, x=0.0, y=0.0, yaw=0.0)
    ranges = np.array([2.0, np.inf, np.nan, 0.1])  # hit, no return, invalid, below range_min
    pts = scan_to_points(ranges=ranges, free_per_beam=2, free_margin=0.5, **base)
    assert int(np.sum(pts.label == 1)) == 1
    np.testing.assert_allclose(pts.xy[pts.label == 1], [[2.0, 0.0]], atol=1e-12)
    free = pts.xy[pts.label == 0]
    assert len(free) == 4  # two on the hit beam, two on the beam without a return (up to range_max)
    # deterministic without a generator: evenly spaced, (k + 1/2) / F of the interval
    np.testing.assert_allclose(free[:2, 0], [0.2 + 0.25 * 1.3, 0.2 + 0.75 * 1.3], atol=1e-12)
    np.testing.assert_allclose(free[2:, 1], [0.2 + 0.25 * 4.8, 0.2 + 0.75 * 4.8], atol=1e-12)
    ignored = scan_to_points(ranges=ranges, free_per_beam=2, free_margin=0.5, no_return="ignore", **base)
    assert len(ignored) == 3
    # a cap on the free points of a beam without a return (the hit's free points are not capped)
    capped = scan_to_points(ranges=ranges, free_per_beam=2, free_margin=0.5, no_return_range=1.0, **base)
    np.testing.assert_array_equal(capped.xy[capped.label == 0][:2], free[:2])
    np.testing.assert_allclose(capped.xy[capped.label == 0][2:, 1], [0.2 + 0.25 * 0.8, 0.2 + 0.75 * 0.8], atol=1e-12)
    long_cap = scan_to_points(ranges=ranges, free_per_beam=2, free_margin=0.5, no_return_range=50.0, **base)
    np.testing.assert_array_equal(long_cap.xy, pts.xy)  # a cap beyond range_max changes nothing
    with pytest.raises(ScanError, match="no_return_range"):
        scan_to_points(ranges=ranges, no_return_range=-1.0, **base)


@pytest.mark.parametrize("field, value", [("angle_increment", 0.0), ("x", math.nan), ("range_max", math.inf),
                                          ("yaw", "north"), ("range_min", -1.0)])
def test_scan_to_points_rejects_bad_fields(field, value):
    kw = dict(angle_min=0.0, angle_increment=0.1, range_min=0.1, range_max=5.0, ranges=np.ones(10), x=0.0, y=0.0,
              yaw=0.0)
    kw[field] = value
    with pytest.raises(ScanError, match=field):
        scan_to_points(**kw)


def test_labelled_points_validation():
    with pytest.raises(ScanError, match="labels must be 0"):
        LabelledPoints(np.zeros((2, 2)), [0, 2])
    with pytest.raises(ScanError, match="finite"):
        LabelledPoints([[0.0, np.nan]], [1])
    with pytest.raises(ScanError, match=r"\(P, 2\)"):
        LabelledPoints(np.zeros((3, 3)), [0, 1, 0])
    p = LabelledPoints([[1.0, 2.0]], [1])
    with pytest.raises(ValueError):
        p.xy[0, 0] = 5.0  # immutable


def test_office_floor_is_seeded_and_sane():
    a, b, c = office_floor(32, 20, seed=1, office_depth=4), office_floor(32, 20, seed=1, office_depth=4), \
        office_floor(32, 20, seed=2, office_depth=4)
    np.testing.assert_array_equal(a.walls, b.walls)
    assert a.walls.shape != c.walls.shape or not np.array_equal(a.walls, c.walls)
    assert np.all((a.walls[:, [0, 2]] >= 0) & (a.walls[:, [0, 2]] <= 32))
    assert np.all((a.walls[:, [1, 3]] >= 0) & (a.walls[:, [1, 3]] <= 20))
    kinds = {r.kind for r in a.rooms}
    assert kinds == {"office", "core", "kitchen"} and len(a.rooms) >= 20
    for room in a.rooms:
        # the door is an opening: no wall within half its width of its centre
        assert _segment_distance(np.array([room.door]), a.walls)[0] >= room.door_width / 2 - 1e-9
        # and it leads from the corridor loop into the room
        inside = np.asarray(room.door) + 0.3 * np.asarray(room.inward)
        x0, y0, x1, y1 = room.box
        assert x0 < inside[0] < x1 and y0 < inside[1] < y1
    with pytest.raises(FloorPlanError, match=r"floor\.width"):
        office_floor(10, 20)


def test_trajectories_cover_the_floor_without_crossing_walls():
    floor = office_floor(32, 20, seed=1, office_depth=4, room_width=(3, 4.5), core_room_width=(3.5, 6))
    trajs = office_trajectories(floor, 7, seed=5)
    assert len(trajs) == 7
    visited = set()
    for t in trajs:
        w = t.waypoints
        assert np.all(floor.contains(w))
        legs = np.diff(w, axis=0)
        length = np.linalg.norm(legs, axis=1)
        hit = cast_rays(w[:-1], np.arctan2(legs[:, 1], legs[:, 0]), floor.walls)
        assert np.all(hit >= length - 1e-9), "a leg crosses a wall"
        for k, room in enumerate(floor.rooms):
            if np.min(polyline_distance(room.center[None, :], w)) < min(room.box[2] - room.box[0],
                                                                      room.box[3] - room.box[1]) / 2:
                visited.add(k)
    assert visited == set(range(len(floor.rooms)))  # every room is toured by some robot
    poses = trajs[0].poses(0.5)
    step = np.linalg.norm(np.diff(poses[:, :2], axis=0), axis=1)
    assert np.all(step <= 0.5 + 1e-9) and len(poses) == math.ceil(trajs[0].length / 0.5)


@pytest.mark.parametrize("corners, robots", [([[1, 6], [40, 6], [40, 35]], 10), ([[1, 6], [45, 6]], 5),
                                             ([[30, 30], [5, 30], [5, 5], [30, 5]], 6)])
def test_a_corridor_floor_and_its_trajectories(corners, robots):
    floor = corridor_floor(46, 36, corners, seed=3)
    again = corridor_floor(46, 36, corners, seed=3)
    np.testing.assert_array_equal(floor.walls, again.walls)
    assert np.all(floor.contains(floor.walls.reshape(-1, 2)))
    for room in floor.rooms:
        assert _segment_distance(np.array([room.door]), floor.walls)[0] >= room.door_width / 2 - 1e-9
        inside = np.asarray(room.door) + 0.3 * np.asarray(room.inward)
        x0, y0, x1, y1 = room.box
        assert x0 < inside[0] < x1 and y0 < inside[1] < y1
        assert x1 - x0 >= 3.0 - 1e-9 or y1 - y0 >= 3.0 - 1e-9
    # the corridor is open along its centre line from end to end, and closed at both ends
    path = np.asarray(corners, dtype=float)
    legs = np.diff(path, axis=0)
    hit = cast_rays(path[:-1], np.arctan2(legs[:, 1], legs[:, 0]), floor.walls)
    assert np.all(hit >= np.linalg.norm(legs, axis=1) - 1e-9)
    back = cast_rays(path[1:2], np.arctan2(-legs[0, 1], -legs[0, 0]), floor.walls)
    assert back[0] == pytest.approx(np.linalg.norm(legs[0]))
    trajs = corridor_trajectories(floor, robots)
    assert len(trajs) == robots
    visited = set()
    for t in trajs:
        w = t.waypoints
        seg = np.diff(w, axis=0)
        hit = cast_rays(w[:-1], np.arctan2(seg[:, 1], seg[:, 0]), floor.walls)
        assert np.all(hit >= np.linalg.norm(seg, axis=1) - 1e-9), "a leg crosses a wall"
        for k, room in enumerate(floor.rooms):
            x0, y0, x1, y1 = room.box
            if np.min(polyline_distance(room.center[None, :], w)) < min(x1 - x0, y1 - y0) / 2:
                visited.add(k)
    assert visited == set(range(len(floor.rooms)))  # every office is toured by some robot
    with pytest.raises(FloorPlanError, match="parallel to an axis"):
        corridor_floor(46, 36, [[1, 1], [10, 10]])
    with pytest.raises(FloorPlanError, match="beyond the floor"):
        corridor_floor(20, 36, corners)


def test_polyline_distance_and_poses_of_a_hand_made_path():
    t = Trajectory(0, [[0, 0], [2, 0], [2, 0], [2, 2]])  # the duplicate is dropped
    assert len(t.waypoints) == 3 and t.length == pytest.approx(4.0)
    d = t.distance_to(np.array([[1.0, 1.0], [3.0, 1.0], [-1.0, 0.0], [2.0, 3.0]]))
    np.testing.assert_allclose(d, [1.0, 1.0, 1.0, 1.0], atol=1e-12)
    p = t.poses(1.0)
    np.testing.assert_allclose(p[:, :2], [[0, 0], [1, 0], [2, 0], [2, 1]], atol=1e-12)
    np.testing.assert_allclose(p[:, 2], [0, 0, math.pi / 2, math.pi / 2], atol=1e-12)
