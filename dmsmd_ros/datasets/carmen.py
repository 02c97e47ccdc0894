"""Carmen LiDAR logs: the front laser's scans (``FLASER`` lines) and the poses they were taken from.

The format of the Carmen robot toolkit's logger, in which the Radish repository publishes its
2-D LiDAR logs (the Intel Research Lab log among them): one message a line, whitespace-separated::

    FLASER n r_1 ... r_n x y theta odom_x odom_y odom_theta timestamp [host logger_timestamp]
    PARAM name value [host timestamp]
    ODOM x y theta tv rv accel timestamp host logger_timestamp
    # a comment

What :func:`read_carmen` takes from it, and what it assumes:

* ``FLASER``: the ``n`` ranges (m) and the pose ``x y theta`` (m, rad) — Carmen writes the
  *laser's* pose there, the front-laser offset already applied (in a corrected log: the
  scan-matched pose); the odometry pose after it is not used; ``timestamp`` (s) is kept.  The
  scans are taken in file order; a timestamp that goes back (the corrected Intel log has four,
  of at most 0.86 s) is kept as it is.
* Beam ``k`` points at ``angle_min + k * angle_increment`` from the laser's heading:
  ``angle_min = -fov / 2`` and ``angle_increment`` = the resolution, where the field of view
  ``fov`` is 180° and the resolution ``fov / n`` for an even ``n``, ``fov / (n - 1)`` for an odd
  one — Carmen's own reading of an old ``FLASER`` line (the SICK LMS: 180 beams 1° apart from -90°
  to +89°, 181 beams from -90° to +90°, 360 or 361 beams 0.5° apart) — unless ``PARAM
  laser_front_laser_fov`` / ``PARAM laser_front_laser_resolution`` (degrees) say otherwise, or
  the caller gives them (``fov_deg``, ``resolution_deg``: a scenario's ``source`` section),
  which wins over both.
* "No return": a beam without an echo reads the sensor's largest value.  That value is ``PARAM
  robot_front_laser_max`` when the log has it; else the log's largest reading when at least
  :data:`~dmsmd_ros.core.limits.NO_RETURN_MIN_SHARE` of all readings equal it exactly (81.83 m,
  2.5% of the readings in the Intel log); else no reading is a no-return.  Readings at or above
  it are no-returns (:attr:`CarmenLog.no_return`).
* ``PARAM`` lines other than those three, ``ODOM``, ``NEFF`` and every other message (any line
  whose first word is an upper-case message name) are skipped and counted by name; comments
  (``#``) and blank lines are skipped.

The whole file is read and checked before anything is returned.  The first bad line raises a
:class:`~.errors.DataFileError` naming the file and the line: a truncated or corrupt gzip stream,
a line that is no message, a beam count that is not a positive integer (or changes between
scans), fewer (or more) values than the count announces, a value that is not a number, NaN or
infinite, a negative range or one beyond :data:`~dmsmd_ros.core.limits.MAX_RANGE`, a pose beyond
:data:`~dmsmd_ros.core.limits.MAX_COORDINATE`, a pose more than ``max_pose_jump`` metres
(:data:`~dmsmd_ros.core.limits.MAX_POSE_JUMP` by default) from the previous scan's, more than
:data:`~dmsmd_ros.core.limits.MAX_LOG_SCANS` scans, a ``PARAM`` that the reader uses with a value
out of range, or a log without a ``FLASER`` line.
"""

from __future__ import annotations

import math
import re
from collections import Counter
from dataclasses import dataclass, field
from pathlib import Path

import numpy as np

from ..core import limits
from .errors import DataFileError, show
from .textfile import lines, numbers

#: the PARAM lines the reader uses (degrees, degrees, metres)
PARAM_FOV = "laser_front_laser_fov"
PARAM_RESOLUTION = "laser_front_laser_resolution"
PARAM_MAX_RANGE = "robot_front_laser_max"
#: the field of view of an old FLASER line without a PARAM (Carmen's: the SICK LMS)
DEFAULT_FOV_DEG = 180.0
#: values after the ranges: the laser pose, the odometry pose, the timestamp (then host, logger time)
_AFTER_RANGES = 7
_OPTIONAL_AFTER = 2
_MESSAGE = re.compile(r"[A-Z][A-Z0-9_]*\Z")


@dataclass(frozen=True, eq=False)
class CarmenLog:
    """The front laser's scans of a log, checked (module docstring).

    ``ranges`` ``(S, n)`` (m), ``poses`` ``(S, 3)`` the laser's ``x, y, theta`` (m, rad),
    ``times`` ``(S,)`` (s), ``line_numbers`` ``(S,)`` the line of each scan in the file;
    ``angle_min``, ``angle_increment`` (rad); ``no_return`` the reading at and above which a
    beam has no echo (None: every reading is an echo); ``skipped`` the other lines by message name.
    """

    path: str
    ranges: np.ndarray
    poses: np.ndarray
    times: np.ndarray
    line_numbers: np.ndarray
    angle_min: float
    angle_increment: float
    no_return: float | None
    params: dict[str, str] = field(default_factory=dict)
    skipped: dict[str, int] = field(default_factory=dict)

    def __post_init__(self) -> None:
        for a in (self.ranges, self.poses, self.times, self.line_numbers):
            a.setflags(write=False)

    def __len__(self) -> int:
        return len(self.ranges)

    @property
    def beams(self) -> int:
        return int(self.ranges.shape[1])

    def no_return_share(self) -> float:
        """Share of the readings that are no-returns."""
        if self.no_return is None:
            return 0.0
        return float(np.mean(self.ranges >= self.no_return))


def _param(path: str | Path, number: int, tokens: list[str], params: dict[str, str], used: dict[str, int]) -> None:
    if len(tokens) < 3:
        raise DataFileError(path, "PARAM line without a name and a value", number)
    name, value = tokens[1], tokens[2]
    if name in (PARAM_FOV, PARAM_RESOLUTION, PARAM_MAX_RANGE):
        v = numbers([value], path, number, f"PARAM {name}", first=2)[0]
        hi = 360.0 if name != PARAM_MAX_RANGE else limits.MAX_RANGE
        if not 0 < v <= hi:
            raise DataFileError(path, f"PARAM {name} must lie in (0, {hi:g}], got {show(value)}", number)
        used[name] = number
    params[name] = value


def _angles(path: str | Path, beams: int, params: dict[str, str], used: dict[str, int], fov_deg: float | None,
            resolution_deg: float | None) -> tuple[float, float]:
    fov = fov_deg if fov_deg is not None else float(params.get(PARAM_FOV, DEFAULT_FOV_DEG))
    if resolution_deg is not None:
        res = resolution_deg
    elif PARAM_RESOLUTION in params:
        res = float(params[PARAM_RESOLUTION])
    else:
        res = fov / (beams if beams % 2 == 0 or beams == 1 else beams - 1)
    if res * (beams - 1) > 360.0 + 1e-9:
        where = used.get(PARAM_RESOLUTION, used.get(PARAM_FOV))
        raise DataFileError(path, f"{beams} beams {res:g}° apart span more than a full turn", where)
    return math.radians(-fov / 2.0), math.radians(res)


def _no_return(ranges: np.ndarray, params: dict[str, str]) -> float | None:
    if PARAM_MAX_RANGE in params:
        return float(params[PARAM_MAX_RANGE])
    top = float(np.max(ranges))
    if np.count_nonzero(ranges == top) >= limits.NO_RETURN_MIN_SHARE * ranges.size and top > 0:
        return top
    return None


def read_carmen(path: str | Path, *, max_pose_jump: float = limits.MAX_POSE_JUMP, fov_deg: float | None = None,
                resolution_deg: float | None = None) -> CarmenLog:
    """Read and check a Carmen log, gzip-compressed or plain (module docstring); raises
    :class:`~.errors.DataFileError` naming the file and the line."""
    if not (math.isfinite(max_pose_jump) and 0 < max_pose_jump <= limits.MAX_FLOOR_SIZE):
        raise ValueError(f"max_pose_jump must lie in (0, {limits.MAX_FLOOR_SIZE:g}], got {max_pose_jump!r}")
    for name, v in (("fov_deg", fov_deg), ("resolution_deg", resolution_deg)):
        if v is not None and not (math.isfinite(v) and 0 < v <= 360):
            raise ValueError(f"{name} must lie in (0, 360], got {v!r}")
    ranges: list[np.ndarray] = []
    poses: list[np.ndarray] = []
    times: list[float] = []
    where: list[int] = []
    params: dict[str, str] = {}
    used: dict[str, int] = {}
    skipped: Counter[str] = Counter()
    beams = 0
    for number, text in lines(path):
        tokens = text.split()
        if not tokens or tokens[0].startswith("#"):
            continue
        kind = tokens[0]
        if kind == "PARAM":
            _param(path, number, tokens, params, used)
            skipped[kind] += 1
            continue
        if kind != "FLASER":
            if not _MESSAGE.match(kind):
                raise DataFileError(path, f"{show(kind)} is not a Carmen message name", number)
            skipped[kind] += 1
            continue
        if len(tokens) < 2 or not re.fullmatch(r"[0-9]+", tokens[1]):
            raise DataFileError(path, f"FLASER: the beam count {show(tokens[1]) if len(tokens) > 1 else '(none)'} "
                                      "is not a non-negative integer", number)
        n = int(tokens[1])
        if not 1 <= n <= limits.MAX_BEAMS:
            raise DataFileError(path, f"FLASER: the beam count must lie in 1..{limits.MAX_BEAMS:,}, got {n}", number)
        if beams and n != beams:
            raise DataFileError(path, f"FLASER: {n} beams, but the log's first scan has {beams}", number)
        values = len(tokens) - 2
        if values < n + _AFTER_RANGES:
            raise DataFileError(path, f"FLASER: {values} values after the count {n}; {n} ranges, 6 pose values and "
                                      f"a timestamp are {n + _AFTER_RANGES}", number)
        if values > n + _AFTER_RANGES + _OPTIONAL_AFTER + 1:
            raise DataFileError(path, f"FLASER: {values} values after the count {n}; at most "
                                      f"{n + _AFTER_RANGES + _OPTIONAL_AFTER + 1} belong to a scan", number)
        r = numbers(tokens[2:2 + n], path, number, "FLASER range", first=1)
        neg = np.flatnonzero(r < 0)
        if len(neg):
            raise DataFileError(path, f"FLASER: range {int(neg[0]) + 1} is negative ({show(tokens[2 + neg[0]])})",
                                number)
        far = np.flatnonzero(r > limits.MAX_RANGE)
        if len(far):
            raise DataFileError(path, f"FLASER: range {int(far[0]) + 1} ({show(tokens[2 + far[0]])}) exceeds "
                                      f"{limits.MAX_RANGE:g} m", number)
        tail = numbers(tokens[2 + n:2 + n + _AFTER_RANGES], path, number, "FLASER pose/timestamp", first=1)
        pose = tail[:3]
        if max(abs(pose[0]), abs(pose[1])) > limits.MAX_COORDINATE:
            raise DataFileError(path, f"FLASER: the pose ({pose[0]:g}, {pose[1]:g}) lies beyond "
                                      f"±{limits.MAX_COORDINATE:g}", number)
        if poses:
            jump = float(np.hypot(*(pose[:2] - poses[-1][:2])))
            if jump > max_pose_jump:
                raise DataFileError(path, f"FLASER: the pose jumps {jump:.3g} m from the previous scan's (line "
                                          f"{where[-1]}); at most {max_pose_jump:g} m is accepted", number)
        if len(ranges) >= limits.MAX_LOG_SCANS:
            raise DataFileError(path, f"more than {limits.MAX_LOG_SCANS:,} FLASER scans", number)
        beams = n
        ranges.append(r)
        poses.append(pose)
        times.append(float(tail[6]))
        where.append(number)
    if not ranges:
        others = ", ".join(f"{k} ({v})" for k, v in sorted(skipped.items())) or "nothing"
        raise DataFileError(path, f"no FLASER line (read: {others})")
    arr = np.array(ranges)
    angle_min, inc = _angles(path, beams, params, used, fov_deg, resolution_deg)
    return CarmenLog(str(path), arr, np.array(poses), np.array(times), np.array(where, dtype=np.int64), angle_min,
                     inc, _no_return(arr, params), dict(params), dict(skipped))


__all__ = ["DEFAULT_FOV_DEG", "PARAM_FOV", "PARAM_MAX_RANGE", "PARAM_RESOLUTION", "CarmenLog", "read_carmen"]
