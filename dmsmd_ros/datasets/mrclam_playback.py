"""An MR.CLAM dataset as the player plays it: every robot's time windows, one frame each (ROS-free).

A :class:`~.playback.Source` (:mod:`.playback`) over a :class:`~.mrclam_problem.LandmarkSetup`: robot
``i``'s frame ``t`` is the window of step ``t`` of the landmark problem
(:class:`~dmsmd_ros.core.landmarks.observations.Windows`), played at the window's end (``(t + 1) Δ``
from the first window's start), and holds

* a :class:`~.playback.Pose` — the robot's Vicon pose interpolated at the window's end (as the reader
  interpolates a sighting's pose, :func:`~.mrclam.interpolate_poses`; before the first or after the
  last Vicon sample, the nearest sample): its path, for viewers and the report;
* a :class:`~.playback.Sightings` — the robot's sightings of the window, in the order of the
  problem's stream, each with its sensor pose (possibly none: a pooling-only step).

Every window is a frame, empty or not, so a robot's node knows a step's sightings are complete when
its frame has come.  Robot 0's latched items hold the landmark truth (:class:`~.playback.LandmarkTruth`).
"""

from __future__ import annotations

from typing import Any

import numpy as np

from .mrclam import interpolate_poses
from .mrclam_problem import LandmarkSetup
from .playback import LandmarkTruth, Pose, Sightings

#: the columns of a sightings row (msg_schemas/landmark_sightings.md)
SIGHTING_COLUMNS = ("landmark", "range", "bearing", "x", "y", "heading", "time")


def sighting_rows(setup: LandmarkSetup, robot: int, step: int) -> np.ndarray:
    """``(k, 7)``: robot ``robot``'s sightings of window ``step`` (:data:`SIGHTING_COLUMNS`)."""
    p = setup.problem
    obs = p.observations
    sl = p.windows.of(step)
    ks = np.arange(sl.start, sl.stop)
    ks = ks[obs.agents[ks] == robot]
    return np.column_stack([obs.variables[ks].astype(float), obs.z[ks], obs.poses[ks],
                            obs.times[ks] - p.windows.start]).reshape(len(ks), len(SIGHTING_COLUMNS))


class MrclamSource:
    """The player's source of a landmark setup (module docstring)."""

    consumer = "landmark_agent"

    def __init__(self, setup: LandmarkSetup) -> None:
        self.setup = setup
        p = setup.problem
        self.name = p.name
        self.robots = p.n
        self._steps = p.steps
        self._width = p.windows.width
        self._times = (np.arange(self._steps) + 1.0) * self._width
        ends = p.windows.start + self._times
        self._poses = []
        for traj in setup.log.trajectories:
            pose, _ = interpolate_poses(traj.times, traj.poses, np.clip(ends, traj.times[0], traj.times[-1]))
            self._poses.append(pose)

    def frames(self, robot: int) -> int:
        return self._steps

    def times(self, robot: int) -> np.ndarray:
        return self._times

    def lap_seconds(self, robot: int) -> float:
        return float(self._times[-1] + self._width)

    def frame(self, robot: int, k: int) -> tuple[Any, ...]:
        x, y, yaw = (float(v) for v in self._poses[robot][k])
        return Pose(x, y, yaw), Sightings(robot, k, sighting_rows(self.setup, robot, k))

    def latched(self, robot: int) -> tuple[Any, ...]:
        return (LandmarkTruth(np.asarray(self.setup.truth, dtype=float)),) if robot == 0 else ()


__all__ = ["SIGHTING_COLUMNS", "MrclamSource", "sighting_rows"]
