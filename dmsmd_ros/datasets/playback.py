"""What the ``player`` executable plays: a data set as every robot's timed frames of messages (ROS-free).

A **source** is a data set as the player publishes it (:class:`Source`, a protocol: any object with
these attributes and methods is one):

* ``name`` — a short name for the log lines; ``robots`` — how many robots (ids ``0 .. robots - 1``);
  robot ``i``'s messages go to the topics of robot ``i`` under the player's namespace;
* ``consumer`` — the name prefix of the nodes that read robot ``i``'s messages (``mapper``: the node
  ``mapper_<i>``).  The player waits for that node's subscriptions before it plays to robot ``i``,
  and in sync mode it serves robot ``i`` from that node's status (below);
* ``frames(robot)`` — how many frames one **lap** of the robot's data holds.  Frame ``k`` is what the
  robot's sensors gave at one instant: ``frame(robot, k)``, a tuple of items (:class:`Pose`,
  :class:`Scan`, ...), published in that order with one stamp;
* ``times(robot)`` — ``(frames,)`` seconds from the robot's first frame, strictly increasing: the
  data set's own timing (a source whose log has times that go back, or repeat, spaces those frames
  :data:`MIN_FRAME_GAP` apart and says so);
* ``lap_seconds(robot)`` — the duration of one lap: lap ``l`` plays frame ``k`` at
  ``l * lap_seconds + times[k]`` (more than ``times[-1]``);
* ``latched(robot)`` — items published once, before the first frame, on latched (transient local)
  topics: what a listener needs to score the run, such as the robot's held-out points
  (:class:`Verification`).

Frame ``s`` of robot ``i`` (``s = 0, 1, ...`` counts frames over all laps) is frame ``s mod K`` of lap
``s // K``; its **play time** is ``(s // K) * lap_seconds + times[s mod K]``.  The player plays it

* **timed**: at ``play time / rate`` after it started (``rate`` 2: twice as fast as the data set);
* **sync**: as fast as the consumer takes the frames — from its status (``robot_<i>/status``:
  ``scans``, the frames it has taken in, and ``scans_used``, those it has begun to use), up to
  ``lookahead`` frames ahead, sent again when it waits for data (``waiting_for: points``) too long;

and stamps it with its start time plus the play time, whatever the pace: stamps are unique and
increasing per robot, lap after lap, and a sync run and a timed run of the same data carry the
same frames.

The item kinds (what the player publishes each as, :mod:`dmsmd_ros.ros.player`):

==================  ====================================================================================
:class:`Pose`       ``geometry_msgs/PoseStamped`` on ``robot_<i>/pose``, frame ``map`` (the log's frame)
:class:`Scan`       ``sensor_msgs/LaserScan`` on ``robot_<i>/scan``, frame ``robot_<i>/laser``
:class:`Verification`  latched: held-out points on ``robot_<i>/verification`` (msg_schemas/map_verification.md)
:class:`Sightings`  ``std_msgs/Float64MultiArray`` on ``robot_<i>/landmark_sightings`` (landmark_sightings.md)
:class:`LandmarkTruth`  latched: ``geometry_msgs/PoseArray`` on ``world/landmark_truth``
==================  ====================================================================================

A new kind of data set is a new source (a class with the attributes above, ROS-free, beside the
problem it feeds: :mod:`dmsmd_ros.mapping.playback` for the mapping robots) and, when its frames
carry a new kind of item, a dataclass here and a row of the player's publisher table.
"""

from __future__ import annotations

from dataclasses import dataclass
from typing import Any, ClassVar, Protocol

import numpy as np

#: seconds between two frames whose times in the log go back or repeat (they keep their order)
MIN_FRAME_GAP = 0.01


@dataclass(frozen=True)
class Pose:
    """A planar pose in the map frame (m, m, rad)."""

    kind: ClassVar[str] = "pose"
    x: float
    y: float
    yaw: float


@dataclass(frozen=True, eq=False)
class Scan:
    """One LiDAR scan: ``ranges`` float32 (the no-return reading as ``fields.range_max``) and the
    sensor's ``fields`` (a :class:`dmsmd_ros.mapping.lidar.ScanFields`: the LaserScan's ``angle_min``,
    ``angle_max``, ``angle_increment``, ``range_min``, ``range_max`` as float32-exact values, and how a
    scan becomes labelled points)."""

    kind: ClassVar[str] = "scan"
    ranges: np.ndarray
    fields: Any


@dataclass(frozen=True, eq=False)
class Verification:
    """Labelled held-out points of one robot: ``xy`` ``(P, 2)``, ``label`` ``(P,)`` in {0, 1}."""

    kind: ClassVar[str] = "verification"
    xy: np.ndarray
    label: np.ndarray


@dataclass(frozen=True, eq=False)
class Sightings:
    """One robot's landmark sightings of one time window (step ``step``): ``rows`` ``(k, 7)`` of
    ``landmark, range, bearing, x, y, heading, time`` (the time in seconds from the first window's
    start; msg_schemas/landmark_sightings.md).  A window without sightings has ``k = 0``."""

    kind: ClassVar[str] = "sightings"
    robot: int
    step: int
    rows: np.ndarray


@dataclass(frozen=True, eq=False)
class LandmarkTruth:
    """The true landmark positions ``xy`` ``(L, 2)`` (a listener's reference, published latched)."""

    kind: ClassVar[str] = "landmark_truth"
    xy: np.ndarray


class Source(Protocol):
    """A data set as the player plays it (module docstring)."""

    name: str
    robots: int
    consumer: str

    def frames(self, robot: int) -> int: ...

    def times(self, robot: int) -> np.ndarray: ...

    def lap_seconds(self, robot: int) -> float: ...

    def frame(self, robot: int, k: int) -> tuple[Any, ...]: ...

    def latched(self, robot: int) -> tuple[Any, ...]: ...


def increasing_times(raw: np.ndarray) -> np.ndarray:
    """Seconds from the first of ``raw`` (a log's timestamps, in the order played), strictly increasing:
    a time that goes back or repeats is played :data:`MIN_FRAME_GAP` after the frame before it."""
    t = np.asarray(raw, dtype=float) - float(raw[0])
    out = np.empty(len(t))
    last = -np.inf
    for k, v in enumerate(t):
        last = v if v > last else last + MIN_FRAME_GAP
        out[k] = last
    return out


def lap_seconds(times: np.ndarray) -> float:
    """One lap of frames at ``times``: the last frame's time plus the median gap between frames (1 s for a
    single frame), so that the next lap starts one typical frame period after the last frame."""
    if len(times) < 2:
        return float(times[-1]) + 1.0 if len(times) else 1.0
    return float(times[-1] + np.median(np.diff(times)))


def play_time(source: Source, robot: int, s: int, times: np.ndarray | None = None) -> float:
    """The play time (s) of frame ``s`` of ``robot`` (module docstring)."""
    t = source.times(robot) if times is None else times
    lap, k = divmod(s, len(t))
    return lap * source.lap_seconds(robot) + float(t[k])


__all__ = ["MIN_FRAME_GAP", "LandmarkTruth", "Pose", "Scan", "Sightings", "Source", "Verification", "increasing_times",
           "lap_seconds", "play_time"]
