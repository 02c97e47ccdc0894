"""A recorded mapping scenario as a source of the ``player``: each robot's stretch of the log, scan by scan.

The source of a scenario with a ``source`` section (:mod:`.recorded`; the data-set side of the
interface is :mod:`dmsmd_ros.datasets.playback`):

* robot ``i``'s frames are its training scans (:meth:`.recorded.Recording.training_scans`: its
  stretch of the log without the held-out scans), in time order; frame ``k`` is the pose
  (:class:`~dmsmd_ros.datasets.playback.Pose`: the log's x, y and yaw) and the scan
  (:class:`~dmsmd_ros.datasets.playback.Scan`: the float32 ranges with the log's LaserScan
  fields, :attr:`.scenario.MappingScenario.scan_fields`);
* its times are the log's timestamps from the first scan of its stretch (every robot starts at once),
  made strictly increasing (:func:`~dmsmd_ros.datasets.playback.increasing_times`; the corrected Intel
  log goes back four times, by at most 0.86 s);
* its latched item is its verification set: the points of the held-out scans of its core;
* the consumer is ``mapper_<i>``.

A mapper turns frame ``k`` into exactly the points the batch simulator streams for it
(:func:`.stream.streamed_data`): the same ranges and fields, the position as read, and the yaw that
it reads back from the quaternion of the log's yaw (:func:`.poses.sent_yaw`, what
:mod:`.recorded` converts with).  Lap after lap, its queue then gives the batch's
``(t B + k) mod N_i``, so a synchronous ROS run equals the batch run.
"""

from __future__ import annotations

import numpy as np

from ..datasets.playback import Pose, Scan, Verification, increasing_times, lap_seconds
from .scenario import MappingScenario


class RecordedMappingSource:
    """The player's source for the robots of a recorded mapping scenario (module docstring)."""

    consumer = "mapper"

    def __init__(self, scenario: MappingScenario) -> None:
        rec = scenario.recording
        if rec is None:
            raise ValueError(f"scenario {scenario.name!r} has no data source (a recorded log): its robots are "
                             "served by mapping_world")
        self.scenario = scenario
        self.name = scenario.name
        self.robots = rec.n_robots
        self.fields = scenario.scan_fields
        self._rec = rec
        self._scans = [rec.training_scans(i) for i in range(self.robots)]
        self._times = [increasing_times(rec.times[s]) for s in self._scans]
        for t in self._times:
            t.setflags(write=False)
        self._laps = [lap_seconds(t) for t in self._times]

    def frames(self, robot: int) -> int:
        return len(self._scans[robot])

    def times(self, robot: int) -> np.ndarray:
        return self._times[robot]

    def lap_seconds(self, robot: int) -> float:
        return self._laps[robot]

    def scan_index(self, robot: int, k: int) -> int:
        """The log's scan that is frame ``k`` of ``robot`` (``k`` within one lap)."""
        return int(self._scans[robot][k])

    def frame(self, robot: int, k: int) -> tuple[Pose, Scan]:
        s = self.scan_index(robot, k)
        x, y = (float(v) for v in self._rec.poses[s, :2])
        return Pose(x, y, float(self._rec.log_yaw[s])), Scan(self._rec.ranges[s], self.fields)

    def latched(self, robot: int) -> tuple[Verification]:
        pts = self._rec.scan_points(self._rec.verification_scans(robot))
        return (Verification(pts.xy, pts.label),)


__all__ = ["RecordedMappingSource"]
