"""The player's source of a recorded mapping scenario (ROS-free): its frames are exactly the batch's streams."""

from __future__ import annotations

from functools import lru_cache
from pathlib import Path

import numpy as np
import pytest
from mappingutil import tiny_scenario

from dmsmd_ros.datasets.playback import (
    MIN_FRAME_GAP,
    Pose,
    Scan,
    Verification,
    increasing_times,
    lap_seconds,
    play_time,
)
from dmsmd_ros.mapping.playback import RecordedMappingSource
from dmsmd_ros.mapping.poses import sent_yaw
from dmsmd_ros.mapping.scenario import load_mapping_scenario
from dmsmd_ros.mapping.stream import streamed_data

EXCERPT = Path(__file__).resolve().parent / "data" / "intel_excerpt.yaml"


@lru_cache(maxsize=1)
def excerpt():
    return load_mapping_scenario(EXCERPT)


def test_frames_turn_into_exactly_the_batch_stream_of_every_robot():
    """What a mapper makes of each frame (the yaw read back from the quaternion of the log's yaw), in frame
    order, is the stream the batch runs, point for point; the latched items are the verification sets."""
    sc = excerpt()
    src = RecordedMappingSource(sc)
    data = streamed_data(sc)
    assert src.robots == sc.n_robots == 7 and src.consumer == "mapper"
    for i in range(src.robots):
        parts = []
        for k in range(src.frames(i)):
            pose, scan = src.frame(i, k)
            assert isinstance(pose, Pose) and isinstance(scan, Scan) and scan.ranges.dtype == np.float32
            parts.append(scan.fields.points(scan.ranges.astype(float), pose.x, pose.y, sent_yaw(pose.yaw)))
        xy = np.concatenate([p.xy for p in parts])
        label = np.concatenate([p.label for p in parts])
        np.testing.assert_array_equal(xy, data.robots[i].training.xy)
        np.testing.assert_array_equal(label, data.robots[i].training.label)
        (ver,) = src.latched(i)
        assert isinstance(ver, Verification)
        np.testing.assert_array_equal(ver.xy, data.robots[i].verification.xy)
        np.testing.assert_array_equal(ver.label, data.robots[i].verification.label)


def test_a_robots_times_are_the_logs_from_the_start_of_its_stretch():
    sc = excerpt()
    src = RecordedMappingSource(sc)
    rec = sc.recording
    for i in range(src.robots):
        t = src.times(i)
        scans = rec.training_scans(i)
        assert len(t) == src.frames(i) == len(scans) and t[0] == 0.0 and np.all(np.diff(t) > 0)
        raw = rec.times[scans] - rec.times[scans[0]]  # the excerpt's times never go back
        np.testing.assert_allclose(t, raw, rtol=0, atol=1e-9)
        assert src.lap_seconds(i) == pytest.approx(t[-1] + np.median(np.diff(t)))
        n = len(t)
        assert play_time(src, i, n + 3) == pytest.approx(src.lap_seconds(i) + t[3])
        assert [src.scan_index(i, k) for k in range(n)] == scans.tolist()


def test_times_that_go_back_or_repeat_keep_their_order_min_frame_gap_apart():
    t = increasing_times(np.array([10.0, 11.0, 10.5, 10.5, 12.0, 12.0]))
    np.testing.assert_allclose(t, [0.0, 1.0, 1.0 + MIN_FRAME_GAP, 1.0 + 2 * MIN_FRAME_GAP, 2.0, 2.0 + MIN_FRAME_GAP])
    assert lap_seconds(np.array([0.0, 1.0, 3.0])) == 4.5 and lap_seconds(np.array([0.0])) == 1.0


def test_a_generated_floor_is_no_source():
    with pytest.raises(ValueError, match="no data source"):
        RecordedMappingSource(tiny_scenario())
