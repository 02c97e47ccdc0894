"""A recorded LiDAR log as the robots of a mapping scenario: stretches, held-out scans, labelled points.

One robot drove the log; a scenario with a ``source`` makes ``k`` robots of it
(``docs/real_data.md``):

* robot ``i``'s **core** is the ``i``-th of ``k`` contiguous runs of the log's ``S`` scans,
  ``[round(i S / k), round((i + 1) S / k))``; its **stretch** extends the core by ``overlap``
  scans on both sides (within the log), so consecutive robots share those scans;
* every ``holdout_every``-th scan of the log (scans ``holdout_every - 1``, ``2 holdout_every - 1``,
  ...) takes no part in training: it is **held out**, in the verification set of the robot whose
  core it lies in;
* robot ``i`` streams the other scans of its stretch in time (log) order;
* a scan is what a ``sensor_msgs/LaserScan`` and a ``geometry_msgs/PoseStamped`` carry: the
  ranges and the LaserScan fields rounded to float32, the no-return reading as ``range_max``
  (:attr:`~dmsmd_ros.datasets.carmen.CarmenLog.no_return`; without one, the float32 just above
  the largest reading), the yaw as read back from a quaternion
  (:func:`.poses.sent_yaw`); it becomes labelled points by :func:`.lidar.scan_to_points` with
  evenly spaced free points — the function the simulator's scans and the ROS mappers use.

A log is anything with the fields of :class:`~dmsmd_ros.datasets.carmen.CarmenLog` that this
module reads (``ranges``, ``poses``, ``times``, ``line_numbers``, ``angle_min``,
``angle_increment``, ``no_return``, ``path``).
"""

from __future__ import annotations

from dataclasses import dataclass
from typing import Any

import numpy as np

from ..core import limits
from ..core.scenario import ScenarioError
from .lidar import LabelledPoints, LidarConfig, ScanError, ScanFields, f32
from .poses import sent_yaw


@dataclass(frozen=True, eq=False)
class Recording:
    """A log split among robots (module docstring); scan indices count the log's scans from 0."""

    path: str
    fields: ScanFields
    ranges: np.ndarray  # (S, n) float32
    poses: np.ndarray  # (S, 3) x, y and the yaw as a mapper reads it back
    log_yaw: np.ndarray  # (S,) the yaw as the log has it (what a PoseStamped carries, as a quaternion)
    times: np.ndarray  # (S,) s
    line_numbers: np.ndarray  # (S,) line of each scan in the file
    cores: tuple[tuple[int, int], ...]
    stretches: tuple[tuple[int, int], ...]
    held_out: np.ndarray  # (S,) bool
    points: tuple[LabelledPoints, ...]  # (S,) every scan's labelled points

    @property
    def n_robots(self) -> int:
        return len(self.cores)

    @property
    def n_scans(self) -> int:
        return len(self.ranges)

    def owner(self, scan: int) -> int:
        """The robot whose core holds ``scan``."""
        return next(i for i, (a, b) in enumerate(self.cores) if a <= scan < b)

    def training_scans(self, robot: int) -> np.ndarray:
        """The scans robot ``robot`` streams, in time order: its stretch without the held-out ones."""
        a, b = self.stretches[robot]
        s = np.arange(a, b)
        return s[~self.held_out[s]]

    def verification_scans(self, robot: int) -> np.ndarray:
        """The held-out scans of robot ``robot``'s core."""
        a, b = self.cores[robot]
        s = np.arange(a, b)
        return s[self.held_out[s]]

    def scan_points(self, scans: np.ndarray) -> LabelledPoints:
        """The labelled points of the scans, in their order."""
        return LabelledPoints.concatenate([self.points[int(k)] for k in scans])


def log_fields(log: Any, lidar: LidarConfig) -> ScanFields:
    """The LaserScan fields of the log's sensor (module docstring) and the scenario's conversion options."""
    beams = int(log.ranges.shape[1])
    if log.no_return is not None:
        range_max = f32(log.no_return)
    else:
        range_max = float(np.nextafter(np.float32(np.max(log.ranges)), np.float32(np.inf)))
    if not lidar.range_min < range_max:
        raise ScenarioError(f"lidar.range_min {lidar.range_min:g} must lie below the log's largest range "
                            f"{range_max:g}")
    return ScanFields(f32(log.angle_min), f32(log.angle_increment),
                      f32(log.angle_min + log.angle_increment * (beams - 1)), f32(lidar.range_min), range_max,
                      lidar.free_per_beam, lidar.free_margin, lidar.no_return, lidar.no_return_range)


def stretches(n_scans: int, robots: int, overlap: int) -> tuple[tuple[tuple[int, int], ...],
                                                               tuple[tuple[int, int], ...]]:
    """``(cores, stretches)`` of ``robots`` robots over ``n_scans`` scans (module docstring)."""
    cuts = [round(i * n_scans / robots) for i in range(robots + 1)]
    cores = tuple((cuts[i], cuts[i + 1]) for i in range(robots))
    return cores, tuple((max(0, a - overlap), min(n_scans, b + overlap)) for a, b in cores)


def make_recording(log: Any, lidar: LidarConfig, robots: int, overlap: int, holdout_every: int) -> Recording:
    """Split ``log`` among ``robots`` robots and convert every scan (module docstring); raises
    :class:`~dmsmd_ros.core.scenario.ScenarioError` naming the key when a robot would get no scan."""
    n, beams = log.ranges.shape
    if robots > n:
        raise ScenarioError(f"robots.count: {robots} robots but the log has {n} scans")
    most = n * beams * (1 + lidar.free_per_beam)
    if most > limits.MAX_MAP_POINTS:
        raise ScenarioError(f"lidar.free_per_beam: the log's {n:,} scans of {beams} beams would give up to {most:,} "
                            f"labelled points; at most {limits.MAX_MAP_POINTS:,} are accepted")
    fields = log_fields(log, lidar)
    ranges = np.asarray(log.ranges, dtype=np.float32)
    poses = np.array(log.poses, dtype=float)
    log_yaw = poses[:, 2].copy()
    poses[:, 2] = [sent_yaw(a) for a in log_yaw]
    held = (np.arange(n) % holdout_every) == holdout_every - 1
    cores, spans = stretches(n, robots, overlap)
    try:
        pts = tuple(fields.points(ranges[k], float(p[0]), float(p[1]), float(p[2])) for k, p in enumerate(poses))
    except ScanError as exc:  # pragma: no cover - the reader's checks and the fields above rule it out
        raise ScenarioError(f"source: {exc}") from None
    for a in (ranges, poses, log_yaw, held):
        a.setflags(write=False)
    rec = Recording(str(log.path), fields, ranges, poses, log_yaw, np.asarray(log.times),
                    np.asarray(log.line_numbers), cores, spans, held, pts)
    for i in range(robots):
        if not len(rec.scan_points(rec.training_scans(i))):
            raise ScenarioError(f"robots.count: robot {i}'s stretch (scans {spans[i][0]}..{spans[i][1] - 1}) gives "
                                "no training point (use fewer robots)")
        if not len(rec.scan_points(rec.verification_scans(i))):
            raise ScenarioError(f"data.holdout_every: robot {i}'s core (scans {cores[i][0]}..{cores[i][1] - 1}) "
                                f"holds no held-out scan (hold out more often or use fewer robots)")
    return rec


__all__ = ["Recording", "log_fields", "make_recording", "stretches"]
