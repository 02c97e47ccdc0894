"""A 2-D LiDAR: vectorized ray casting against wall segments, and scans -> labelled points.

:func:`cast_rays` intersects every beam with every wall (the nearest hit wins);
:func:`simulate_scan` adds range noise and reports beams without a return as ``inf``,
as a ``sensor_msgs/LaserScan`` does; :func:`scan_to_points` turns one scan into
labelled points — the hit of each beam is *occupied* (``y = 1``), points sampled
along the beam before it are *free* (``y = 0``).  Its inputs are the LaserScan
fields (``angle_min``, ``angle_increment``, ``range_min``, ``range_max``, ``ranges``)
and the sensor pose ``(x, y, yaw)``, so a ROS node can call it on a received scan;
the data generator (:mod:`.data`) calls exactly this function on simulated scans.
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np

from ..core import limits

#: rays x walls handled per chunk of :func:`cast_rays` (bounds its memory to ~100 MB)
_CHUNK = 1_000_000
_EPS = 1e-12


class ScanError(ValueError):
    """A scan (or a LiDAR configuration) that cannot be turned into points; the message names the field."""


@dataclass(frozen=True, eq=False)
class LabelledPoints:
    """Labelled points ``z = (x, y)``: ``xy`` ``(P, 2)`` in the map frame, ``label`` ``(P,)`` in {0, 1}."""

    xy: np.ndarray
    label: np.ndarray

    def __post_init__(self) -> None:
        try:
            xy = np.array(self.xy, dtype=float)
            lab = np.array(self.label, dtype=float)
        except (TypeError, ValueError):
            raise ScanError("labelled points: xy must be (P, 2) numbers and label (P,) numbers") from None
        if xy.size == 0:
            xy = xy.reshape(0, 2)
        if xy.ndim != 2 or xy.shape[1] != 2 or lab.ndim != 1:
            raise ScanError(f"labelled points: xy must be (P, 2) and label (P,), got {xy.shape} and {lab.shape}")
        if len(lab) != len(xy):
            raise ScanError(f"labelled points: {len(xy)} points but {len(lab)} labels")
        if not np.all(np.isfinite(xy)):
            raise ScanError("labelled points: coordinates must be finite")
        if len(xy) and np.max(np.abs(xy)) > limits.MAX_COORDINATE:
            raise ScanError(f"labelled points: coordinates must lie within ±{limits.MAX_COORDINATE:g}")
        if not np.all((lab == 0) | (lab == 1)):
            raise ScanError("labelled points: labels must be 0 (free) or 1 (occupied)")
        xy.setflags(write=False)
        lab.setflags(write=False)
        object.__setattr__(self, "xy", xy)
        object.__setattr__(self, "label", lab)

    @classmethod
    def trusted(cls, xy: np.ndarray, label: np.ndarray) -> LabelledPoints:
        """Without the checks, for parts of points that passed them (slices and concatenations of
        validated points: float64 ``(P, 2)`` and ``(P,)``); frozen here."""
        pts = object.__new__(cls)
        xy.setflags(write=False)
        label.setflags(write=False)
        object.__setattr__(pts, "xy", xy)
        object.__setattr__(pts, "label", label)
        return pts

    def __len__(self) -> int:
        return len(self.label)

    def take(self, index: np.ndarray) -> LabelledPoints:
        return LabelledPoints(self.xy[index], self.label[index])

    @staticmethod
    def concatenate(parts: list[LabelledPoints]) -> LabelledPoints:
        if not parts:
            return LabelledPoints(np.zeros((0, 2)), np.zeros(0))
        return LabelledPoints(np.concatenate([p.xy for p in parts]), np.concatenate([p.label for p in parts]))


@dataclass(frozen=True)
class LidarConfig:
    """The simulated sensor and how its scans become points.

    ``beams`` over ``fov`` radians (a full circle spaces them ``2 pi / beams`` apart,
    a partial one puts the first and last beam on its edges), ranges in
    ``[range_min, range_max]`` with Gaussian ``range_noise`` (standard deviation, m);
    per beam ``free_per_beam`` free points are drawn uniformly between ``range_min`` and
    ``free_margin`` before the hit; a beam without a return gives free points up to
    ``range_max`` (or ``no_return_range`` when it is given and shorter) when ``no_return == "free"``
    and nothing when ``"ignore"``.
    """

    beams: int = 180
    fov: float = 2 * math.pi
    range_min: float = 0.1
    range_max: float = 8.0
    range_noise: float = 0.02
    free_per_beam: int = 1
    free_margin: float = 0.3
    no_return: str = "free"
    no_return_range: float | None = None

    def __post_init__(self) -> None:
        if isinstance(self.beams, bool) or not isinstance(self.beams, int) or not 1 <= self.beams <= limits.MAX_BEAMS:
            raise ScanError(f"lidar.beams must be an integer in 1..{limits.MAX_BEAMS}, got {self.beams!r}")
        if not 0 < self.fov <= 2 * math.pi:
            raise ScanError(f"lidar.fov_deg must lie in (0, 360], got {math.degrees(self.fov):g}")
        if not 0 <= self.range_min < self.range_max <= limits.MAX_RANGE:
            raise ScanError(f"lidar.range_min/range_max must satisfy 0 <= min < max <= {limits.MAX_RANGE:g}, "
                            f"got {self.range_min:g}, {self.range_max:g}")
        if not 0 <= self.range_noise <= 0.1 * self.range_max:
            raise ScanError(f"lidar.range_noise must lie in [0, range_max / 10], got {self.range_noise:g}")
        if isinstance(self.free_per_beam, bool) or not 0 <= self.free_per_beam <= 100:
            raise ScanError(f"lidar.free_per_beam must be an integer in 0..100, got {self.free_per_beam!r}")
        if not 0 <= self.free_margin < self.range_max:
            raise ScanError(f"lidar.free_margin must lie in [0, range_max), got {self.free_margin:g}")
        if self.no_return not in ("free", "ignore"):
            raise ScanError(f"lidar.no_return must be 'free' or 'ignore', got {self.no_return!r}")
        _check_no_return_range(self.no_return_range, "lidar.no_return_range")

    @property
    def angle_min(self) -> float:
        return -self.fov / 2 if self.fov < 2 * math.pi else -math.pi

    @property
    def angle_increment(self) -> float:
        if self.fov >= 2 * math.pi:
            return 2 * math.pi / self.beams
        return self.fov / max(1, self.beams - 1)

    def beam_angles(self) -> np.ndarray:
        """Beam angles in the sensor frame, LaserScan style: ``angle_min + k * angle_increment``."""
        return self.angle_min + self.angle_increment * np.arange(self.beams)

    @property
    def points_per_scan(self) -> int:
        """At most this many labelled points per scan."""
        return self.beams * (1 + self.free_per_beam)


def _check_no_return_range(value: float | None, key: str) -> None:
    if value is None:
        return
    if isinstance(value, bool) or not isinstance(value, (int, float, np.floating)) or not (
            math.isfinite(value) and 0 < value <= limits.MAX_RANGE):
        raise ScanError(f"{key} must be a number in (0, {limits.MAX_RANGE:g}], got {value!r}")


def _cross(ax: np.ndarray, ay: np.ndarray, bx: np.ndarray, by: np.ndarray) -> np.ndarray:
    return ax * by - ay * bx


def cast_rays(origins: np.ndarray, angles: np.ndarray, walls: np.ndarray, max_range: float = math.inf) -> np.ndarray:
    """Distance from each origin along its angle to the nearest wall, ``inf`` beyond ``max_range``.

    ``origins`` ``(N, 2)`` (or one ``(2,)`` for all), ``angles`` ``(N,)``, ``walls`` ``(S, 4)``.
    Ray ``o + t d`` meets segment ``p + u (q - p)`` at ``t = (p - o) x e / (d x e)``,
    ``u = (p - o) x d / (d x e)`` with ``e = q - p``; a hit needs ``t > 0`` and ``0 <= u <= 1``.
    """
    angles = np.asarray(angles, dtype=float).reshape(-1)
    o = np.broadcast_to(np.asarray(origins, dtype=float), (len(angles), 2))
    walls = np.asarray(walls, dtype=float).reshape(-1, 4)
    out = np.full(len(angles), np.inf)
    if not len(walls) or not len(angles):
        return out
    px, py = walls[:, 0], walls[:, 1]
    ex, ey = walls[:, 2] - px, walls[:, 3] - py
    dx, dy = np.cos(angles), np.sin(angles)
    step = max(1, _CHUNK // len(walls))
    for s in range(0, len(angles), step):
        sl = slice(s, s + step)
        rx = px[None, :] - o[sl, 0:1]
        ry = py[None, :] - o[sl, 1:2]
        denom = _cross(dx[sl, None], dy[sl, None], ex[None, :], ey[None, :])
        ok = np.abs(denom) > _EPS
        safe = np.where(ok, denom, 1.0)
        t = _cross(rx, ry, ex[None, :], ey[None, :]) / safe
        u = _cross(rx, ry, dx[sl, None], dy[sl, None]) / safe
        hit = ok & (t > _EPS) & (u >= 0.0) & (u <= 1.0)
        out[sl] = np.min(np.where(hit, t, np.inf), axis=1)
    out[out > max_range] = np.inf
    return out


def true_ranges(config: LidarConfig, walls: np.ndarray, poses: np.ndarray) -> np.ndarray:
    """``(P, beams)`` noise-free ranges of scans from the poses ``(P, 3)`` (``inf`` without a return);
    one ray-casting call for all of them, each ray computed exactly as alone."""
    poses = np.asarray(poses, dtype=float).reshape(-1, 3)
    ang = (poses[:, 2:3] + config.beam_angles()[None, :]).reshape(-1)
    origins = np.repeat(poses[:, :2], config.beams, axis=0)
    return cast_rays(origins, ang, walls, config.range_max).reshape(len(poses), config.beams)


def noisy_ranges(config: LidarConfig, ranges: np.ndarray, rng: np.random.Generator) -> np.ndarray:
    """One scan's ranges with Gaussian noise ``range_noise`` (drawn for every beam, clipped at 0)."""
    noise = rng.standard_normal(len(ranges)) * config.range_noise
    return np.where(np.isfinite(ranges), np.clip(ranges + noise, 0.0, None), np.inf)


def simulate_scan(config: LidarConfig, walls: np.ndarray, pose: np.ndarray, rng: np.random.Generator) -> np.ndarray:
    """The ``ranges`` of one scan from ``pose = (x, y, yaw)``: true distances plus noise, ``inf`` without a return."""
    return noisy_ranges(config, true_ranges(config, walls, pose)[0], rng)


def scan_to_points(
    angle_min: float,
    angle_increment: float,
    range_min: float,
    range_max: float,
    ranges: np.ndarray,
    x: float,
    y: float,
    yaw: float,
    *,
    free_per_beam: int = 1,
    free_margin: float = 0.3,
    no_return: str = "free",
    no_return_range: float | None = None,
    rng: np.random.Generator | None = None,
) -> LabelledPoints:
    """Labelled points of one scan (LaserScan fields + sensor pose in the map frame).

    A beam ``k`` at angle ``yaw + angle_min + k angle_increment`` with a valid range
    ``range_min <= r < range_max`` gives one occupied point at ``r`` and ``free_per_beam``
    free points at distances in ``[range_min, r - free_margin]``; a beam without a
    return (``r >= range_max`` or ``+inf``) gives free points in ``[range_min, range_max]`` —
    ``[range_min, min(range_max, no_return_range)]`` when ``no_return_range`` is given: a sensor's
    "no echo" says nothing about the space beyond a cap — and no occupied point, when
    ``no_return == "free"``; NaN, ``-inf`` and ``r < range_min`` beams are skipped.
    Free distances are uniform draws from ``rng``, or evenly spaced ``(k + 1/2) / F`` of
    the interval when ``rng`` is None (deterministic).  Occupied points come first
    (beam order), then the free points (beam-major).  Raises :class:`ScanError`.
    """
    r = np.asarray(ranges, dtype=float).reshape(-1)
    for name, v in (("angle_min", angle_min), ("angle_increment", angle_increment), ("range_min", range_min),
                    ("range_max", range_max), ("x", x), ("y", y), ("yaw", yaw)):
        if isinstance(v, bool) or not isinstance(v, (int, float, np.floating, np.integer)) or not math.isfinite(v):
            raise ScanError(f"scan {name} must be a finite number, got {v!r}")
    if not 0 < len(r) <= limits.MAX_BEAMS:
        raise ScanError(f"scan ranges must hold 1..{limits.MAX_BEAMS} beams, got {len(r)}")
    if angle_increment == 0 or abs(angle_increment) * (len(r) - 1) > 2 * math.pi + 1e-6:
        raise ScanError(f"scan angle_increment {angle_increment!r} is zero or spans more than a full turn")
    if not 0 <= range_min < range_max <= limits.MAX_RANGE:
        raise ScanError(f"scan range_min/range_max must satisfy 0 <= min < max <= {limits.MAX_RANGE:g}")
    if max(abs(x), abs(y)) > limits.MAX_COORDINATE:
        raise ScanError(f"scan pose must lie within ±{limits.MAX_COORDINATE:g}")
    if isinstance(free_per_beam, bool) or not 0 <= int(free_per_beam) <= 100:
        raise ScanError(f"free_per_beam must be an integer in 0..100, got {free_per_beam!r}")
    if not 0 <= free_margin < range_max:
        raise ScanError(f"free_margin must lie in [0, range_max), got {free_margin!r}")
    if no_return not in ("free", "ignore"):
        raise ScanError(f"no_return must be 'free' or 'ignore', got {no_return!r}")
    _check_no_return_range(no_return_range, "no_return_range")
    free_end = range_max if no_return_range is None else min(range_max, float(no_return_range))
    ang = yaw + angle_min + angle_increment * np.arange(len(r))
    c, s = np.cos(ang), np.sin(ang)
    with np.errstate(invalid="ignore"):
        hit = (r >= range_min) & (r < range_max)
        missing = (r >= range_max) & (no_return == "free")  # NaN compares False: skipped
    occ_xy = np.stack([x + r[hit] * c[hit], y + r[hit] * s[hit]], axis=1)
    end = np.where(hit, r - free_margin, free_end)
    beams = np.flatnonzero((hit | missing) & (end > range_min))
    f = int(free_per_beam)
    if f and len(beams):
        span = end[beams] - range_min
        if rng is None:
            frac = np.broadcast_to((np.arange(f) + 0.5) / f, (len(beams), f))
        else:
            frac = rng.random((len(beams), f))
        dist = range_min + frac * span[:, None]
        free_xy = np.stack([x + dist * c[beams, None], y + dist * s[beams, None]], axis=2).reshape(-1, 2)
    else:
        free_xy = np.zeros((0, 2))
    xy = np.concatenate([occ_xy, free_xy])
    label = np.concatenate([np.ones(len(occ_xy)), np.zeros(len(free_xy))])
    return LabelledPoints(xy, label)


def scan_points(config: LidarConfig, ranges: np.ndarray, pose: np.ndarray,
                rng: np.random.Generator | None) -> LabelledPoints:
    """:func:`scan_to_points` for a scan of the simulated sensor ``config``."""
    return scan_to_points(config.angle_min, config.angle_increment, config.range_min, config.range_max, ranges,
                          float(pose[0]), float(pose[1]), float(pose[2]), free_per_beam=config.free_per_beam,
                          free_margin=config.free_margin, no_return=config.no_return,
                          no_return_range=config.no_return_range, rng=rng)


def f32(value: float) -> float:
    """``value`` rounded to float32 (a LaserScan float field), as a Python float."""
    return float(np.float32(value))


@dataclass(frozen=True)
class ScanFields:
    """The LaserScan fields of a sensor (float32-rounded, as a LaserScan carries them) and how its
    scans become points (:func:`scan_to_points`)."""

    angle_min: float
    angle_increment: float
    angle_max: float
    range_min: float
    range_max: float
    free_per_beam: int
    free_margin: float
    no_return: str
    no_return_range: float | None = None

    @classmethod
    def of(cls, lidar: LidarConfig) -> ScanFields:
        """The fields of the simulated sensor ``lidar``."""
        return cls(f32(lidar.angle_min), f32(lidar.angle_increment),
                   f32(lidar.angle_min + lidar.angle_increment * (lidar.beams - 1)),
                   f32(lidar.range_min), f32(lidar.range_max), lidar.free_per_beam, lidar.free_margin,
                   lidar.no_return, lidar.no_return_range)

    def points(self, ranges: np.ndarray, x: float, y: float, yaw: float, angle_min: float | None = None,
               angle_increment: float | None = None, range_min: float | None = None,
               range_max: float | None = None) -> LabelledPoints:
        """:func:`scan_to_points` of one scan (the scan's own fields where given, else the sensor's),
        free points evenly spaced."""
        return scan_to_points(
            self.angle_min if angle_min is None else angle_min,
            self.angle_increment if angle_increment is None else angle_increment,
            self.range_min if range_min is None else range_min,
            self.range_max if range_max is None else range_max,
            ranges, x, y, yaw, free_per_beam=self.free_per_beam, free_margin=self.free_margin,
            no_return=self.no_return, no_return_range=self.no_return_range, rng=None)
