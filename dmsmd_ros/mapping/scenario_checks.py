"""The checks a mapping scenario's values must pass; each failure is a
:class:`~dmsmd_ros.core.scenario.ScenarioError` naming the key.

Used where a scenario is validated (:mod:`.scenario_model`), its layout built (:mod:`.layout`) and
its YAML read (:mod:`.scenario_yaml`).
"""

from __future__ import annotations

import math
from typing import TYPE_CHECKING, Any

import numpy as np

from ..core import limits
from ..core.scenario_checks import ScenarioError, integer

if TYPE_CHECKING:
    from .floorplan import FloorPlan
    from .lidar import LidarConfig
    from .scenario_sections import DataSpec
    from .trajectories import Trajectory


def _num(value: Any, key: str, lo: float = -math.inf, hi: float = math.inf, *, open_lo: bool = False) -> float:
    """A finite number in ``[lo, hi]`` (``(lo, hi]`` with ``open_lo``), or a ScenarioError naming ``key``."""
    if isinstance(value, bool) or not isinstance(value, (int, float)):
        raise ScenarioError(f"{key} must be a number, got {value!r}")
    v = float(value)
    if not math.isfinite(v) or v > hi or v < lo or (open_lo and v <= lo):
        lo_s = "(" if open_lo else "["
        raise ScenarioError(f"{key} must be a finite number in {lo_s}{lo:g}, {hi:g}], got {value!r}")
    return v


def _count(value: Any, key: str, lo: int, hi: int) -> int:
    v = integer(value, key)
    if not lo <= v <= hi:
        raise ScenarioError(f"{key} must lie in {lo}..{hi:,}, got {v}")
    return v


def _points(value: Any, key: str, max_rows: int) -> np.ndarray:
    """A list of ``[x, y]`` rows, checked before it is converted."""
    if not isinstance(value, list) or not value:
        raise ScenarioError(f"{key} must be a non-empty list of [x, y] points")
    if len(value) > max_rows:
        raise ScenarioError(f"{key}: {len(value):,} points; at most {max_rows:,} are accepted")
    for k, row in enumerate(value):
        if not (isinstance(row, list) and len(row) == 2
                and all(isinstance(c, (int, float)) and not isinstance(c, bool) for c in row)):
            raise ScenarioError(f"{key}[{k}] must be a point [x, y], got {row!r:.60}")
    pts = np.array(value, dtype=float)
    if not np.all(np.isfinite(pts)):
        raise ScenarioError(f"{key}[{int(np.flatnonzero(~np.all(np.isfinite(pts), axis=1))[0])}] is not finite")
    return pts


def _off_map(pts: np.ndarray, width: float, height: float, key: str) -> None:
    bad = np.flatnonzero((pts[:, 0] < 0) | (pts[:, 0] > width) | (pts[:, 1] < 0) | (pts[:, 1] > height))
    if len(bad):
        k = int(bad[0])
        raise ScenarioError(f"{key}[{k}] = {pts[k].tolist()} lies off the map [0, {width:g}] x [0, {height:g}]")


def _check_generated(plan: FloorPlan, trajectories: tuple[Trajectory, ...], lidar: LidarConfig,
                     data: DataSpec) -> int:
    """The data a generated floor asks for fits the documented limits (before any LiDAR scan is cast);
    returns the training points of all robots together."""
    if len(plan.walls) > limits.MAX_WALLS:
        raise ScenarioError(f"floor.walls: {len(plan.walls):,} walls; at most {limits.MAX_WALLS:,}")
    per_scan = lidar.points_per_scan
    total = 0
    for t in trajectories:
        if len(t.waypoints) > limits.MAX_WAYPOINTS:
            raise ScenarioError(f"robots.waypoints[{t.robot}]: {len(t.waypoints):,} waypoints; at most "
                                f"{limits.MAX_WAYPOINTS:,} are accepted")
        scans = math.ceil(t.length / data.scan_spacing) + 1
        points = scans * per_scan
        if points > 4 * limits.MAX_ROBOT_POINTS:
            raise ScenarioError(f"data.scan_spacing: robot {t.robot}'s {scans:,} scans would give up to "
                                f"{points:,} points; at most {4 * limits.MAX_ROBOT_POINTS:,} are generated "
                                f"(use a larger spacing or fewer beams)")
        total += min(points, data.max_training_points)
    if total > limits.MAX_MAP_POINTS:
        raise ScenarioError(f"data.max_training_points: {total:,} training points in all; at most "
                            f"{limits.MAX_MAP_POINTS:,} are accepted")
    return total


