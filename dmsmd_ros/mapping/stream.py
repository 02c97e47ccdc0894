"""The streamed data of a mapping run: each robot's LaserScans along its trajectory, in order, as ROS carries them.

A robot that maps while it drives cannot shuffle, subsample or cut gaps out of a stream it
has not seen yet, so the ROS mappers (``dmsmd_ros.ros.mapper_node``) learn from the *stream*:

* scan ``s`` of robot ``i`` is its training scan ``k = s mod K`` (``K`` scans per lap of its
  trajectory: the world drives the trajectory again and again); its ranges are the data
  generator's (:func:`.data.robot_scans`: the generator ``default_rng([seed, i, 0, k])``
  draws the range noise), rounded to float32 as ``sensor_msgs/LaserScan`` carries them,
  and so are ``angle_min``, ``angle_increment``, ``range_min`` and ``range_max``;
* the pose goes out as a ``geometry_msgs/PoseStamped`` with the yaw as a quaternion, and
  the mapper reads the yaw back from it (:func:`yaw_to_quaternion`, :func:`quaternion_yaw`);
* each scan becomes labelled points by :func:`.lidar.scan_to_points` — the function the data
  generator calls — with evenly spaced free points (``rng=None``: a scan gives the same points
  wherever and whenever it is converted, so a restarted mapper or a replayed bag agrees);
* robot ``i``'s stream is the concatenation of its scans' points, and step ``t`` uses the
  points ``(t B + k) mod N_i``, ``k < B`` — the batch simulator's rule
  (:meth:`.data.MappingData.batch_indices`) on this stream, which a mapper meets by taking the
  next ``B`` points of its queue while the world drives lap after lap.

:func:`streamed_data` is that stream as a :class:`~.data.MappingData`, so the batch simulator
(:func:`.engine.simulate`) computes exactly what a synchronous ROS run computes (a test checks
1e-9); the verification sets are the data generator's verification scans (kind 1), subsampled
as it does; there are no gap discs and no edge sets.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from .data import MappingData, RobotData, _subsample, recorded_data
from .lidar import LabelledPoints, ScanFields, f32, noisy_ranges, true_ranges
from .poses import quaternion_yaw, sent_yaw, yaw_to_quaternion
from .scenario import MappingScenario


@dataclass(frozen=True, eq=False)
class RobotScans:
    """One lap of robot ``robot``'s training scans: ``poses`` ``(K, 3)`` (the yaw as read back from the
    quaternion) and ``ranges`` ``(K, beams)`` float32 (``inf`` without a return)."""

    robot: int
    poses: np.ndarray
    ranges: np.ndarray

    def __len__(self) -> int:
        return len(self.poses)


def robot_scans(scenario: MappingScenario, seed: int, robot: int) -> RobotScans:
    """The training scans of :func:`.data.robot_scans` (same poses, same noise draws), as ROS carries them."""
    lidar = scenario.lidar
    poses = scenario.layout.trajectories[robot].poses(scenario.data.scan_spacing, offset=0.0)
    true = true_ranges(lidar, scenario.layout.floor.walls, poses)
    ranges = np.empty(true.shape, dtype=np.float32)
    for k in range(len(poses)):
        ranges[k] = noisy_ranges(lidar, true[k], np.random.default_rng([seed, robot, 0, k]))
    sent = poses.copy()
    sent[:, 2] = [sent_yaw(a) for a in poses[:, 2]]
    for a in (sent, ranges):
        a.setflags(write=False)
    return RobotScans(robot, sent, ranges)


def stream_points(scenario: MappingScenario, scans: RobotScans) -> LabelledPoints:
    """One lap of a robot's stream: the points of its scans, in scan order."""
    fields = ScanFields.of(scenario.lidar)
    return LabelledPoints.concatenate([fields.points(scans.ranges[k], float(p[0]), float(p[1]), float(p[2]))
                                       for k, p in enumerate(scans.poses)])


def verification_points(scenario: MappingScenario, seed: int, robot: int, training_size: int) -> LabelledPoints:
    """Robot ``robot``'s verification set: its verification scans (kind 1) subsampled to
    ``data.verification_fraction`` of ``training_size`` (as :func:`.data.generate` does)."""
    from .data import robot_scans as generator_scans

    _, pts = generator_scans(scenario, seed, robot, 1)
    size = max(1, round(scenario.data.verification_fraction * training_size))
    return _subsample(pts, size, np.random.default_rng([seed, robot, 3]))


def streamed_data(scenario: MappingScenario, seed: int | None = None) -> MappingData:
    """Every robot's stream (one lap) and verification set, as a :class:`~.data.MappingData` (module docstring)."""
    if scenario.recording is not None:  # a recorded log: its scans in time order are the stream already
        return recorded_data(scenario, seed, order="trajectory")
    seed = scenario.data.seed if seed is None else int(seed)
    robots = []
    empty = LabelledPoints(np.zeros((0, 2)), np.zeros(0))
    for i in range(scenario.n_robots):
        scans = robot_scans(scenario, seed, i)
        stream = stream_points(scenario, scans)
        if not len(stream):
            raise ValueError(f"robot {i}'s scans give no labelled points")
        verif = verification_points(scenario, seed, i, len(stream))
        robots.append(RobotData(i, stream, verif, None, np.zeros(len(verif), dtype=bool), 0, empty, scans.poses))
    return MappingData(scenario, seed, tuple(robots))


__all__ = ["RobotScans", "ScanFields", "f32", "quaternion_yaw", "robot_scans", "sent_yaw", "stream_points",
           "streamed_data", "verification_points", "yaw_to_quaternion"]
