"""Robot trajectories: each robot covers its own part of the floor, overlapping its neighbours'.

On an office floor (:func:`~.floorplan.office_floor`) the corridor loop is cut into
``n`` equal arcs, starting at a seeded offset.  Robot ``k`` drives its arc, extended by
``overlap`` metres into both neighbouring arcs, and makes a detour into every room whose
door faces its own arc: corridor -> door -> once around the room, ``room_margin`` from
its walls -> door -> corridor.  Every leg is a straight line inside a convex region (the
corridor strip, the door opening, the room), so the paths are collision-free by
construction (a test checks that no leg crosses a wall).

On a corridor floor (:func:`~.floorplan.corridor_floor`) the open corridor is cut into ``n``
equal arcs from its first end (:func:`corridor_trajectories`), each extended by ``overlap`` metres
(within the corridor) and with the same room tours.

A trajectory is a polyline of waypoints; :meth:`Trajectory.poses` samples LiDAR poses
``(x, y, yaw)`` along it at a fixed spacing, heading along the path.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from .floorplan import FloorPlan, Room


class TrajectoryError(ValueError):
    """Trajectory parameters or waypoints that cannot be used; the message names the key."""


@dataclass(frozen=True, eq=False)
class Trajectory:
    """The polyline ``waypoints`` ``(K, 2)`` a robot drives (consecutive duplicates removed)."""

    robot: int
    waypoints: np.ndarray

    def __post_init__(self) -> None:
        w = np.array(self.waypoints, dtype=float).reshape(-1, 2)
        if len(w) > 1:
            keep = np.concatenate([[True], np.any(np.abs(np.diff(w, axis=0)) > 1e-12, axis=1)])
            w = w[keep]
        w.setflags(write=False)
        object.__setattr__(self, "waypoints", w)

    @property
    def length(self) -> float:
        return float(np.sum(np.linalg.norm(np.diff(self.waypoints, axis=0), axis=1)))

    def poses(self, spacing: float, offset: float = 0.0) -> np.ndarray:
        """``(P, 3)`` poses every ``spacing`` metres of path from ``offset``; yaw = heading of the current leg."""
        w = self.waypoints
        if len(w) == 1:
            return np.array([[w[0, 0], w[0, 1], 0.0]])
        seg = np.diff(w, axis=0)
        seg_len = np.linalg.norm(seg, axis=1)
        cum = np.concatenate([[0.0], np.cumsum(seg_len)])
        s = np.arange(offset, cum[-1], spacing)
        k = np.clip(np.searchsorted(cum, s, side="right") - 1, 0, len(seg) - 1)
        frac = ((s - cum[k]) / seg_len[k])[:, None]
        xy = w[k] + frac * seg[k]
        yaw = np.arctan2(seg[k, 1], seg[k, 0])
        return np.column_stack([xy, yaw])

    def distance_to(self, points: np.ndarray) -> np.ndarray:
        """Distance of each point ``(P, 2)`` to the polyline."""
        return polyline_distance(points, self.waypoints)


def polyline_distance(points: np.ndarray, waypoints: np.ndarray, chunk: int = 4096) -> np.ndarray:
    """Distance from each point ``(P, 2)`` to the polyline ``waypoints`` ``(K, 2)`` (vectorized over both)."""
    pts = np.asarray(points, dtype=float).reshape(-1, 2)
    w = np.asarray(waypoints, dtype=float).reshape(-1, 2)
    if len(w) == 1:
        return np.linalg.norm(pts - w[0], axis=1)
    a, e = w[:-1], np.diff(w, axis=0)
    ee = np.maximum(np.sum(e * e, axis=1), 1e-300)
    out = np.empty(len(pts))
    for s in range(0, len(pts), chunk):
        p = pts[s:s + chunk, None, :]
        t = np.clip(np.sum((p - a) * e, axis=2) / ee, 0.0, 1.0)
        d = p - (a + t[..., None] * e)
        out[s:s + chunk] = np.sqrt(np.min(np.sum(d * d, axis=2), axis=1))
    return out


def _loop_geometry(loop: np.ndarray) -> tuple[np.ndarray, np.ndarray, float]:
    """Corners, cumulative arc length at each corner, perimeter of the closed loop."""
    legs = np.roll(loop, -1, axis=0) - loop
    cum = np.concatenate([[0.0], np.cumsum(np.linalg.norm(legs, axis=1))])
    return loop, cum, float(cum[-1])


def _loop_point(loop: np.ndarray, cum: np.ndarray, s: float) -> np.ndarray:
    per = cum[-1]
    s = s % per
    k = min(int(np.searchsorted(cum, s, side="right") - 1), len(loop) - 1)
    a, b = loop[k], loop[(k + 1) % len(loop)]
    return a + (s - cum[k]) / (cum[k + 1] - cum[k]) * (b - a)


def _loop_param(loop: np.ndarray, cum: np.ndarray, p: np.ndarray) -> float:
    """Arc parameter of the point of the loop nearest to ``p``."""
    best, arg = np.inf, 0.0
    for k in range(len(loop)):
        a, b = loop[k], loop[(k + 1) % len(loop)]
        e = b - a
        t = float(np.clip(np.dot(p - a, e) / np.dot(e, e), 0.0, 1.0))
        dist = float(np.linalg.norm(p - (a + t * e)))
        if dist < best:
            best, arg = dist, cum[k] + t * (cum[k + 1] - cum[k])
    return arg


def _loop_path(loop: np.ndarray, cum: np.ndarray, s0: float, s1: float) -> list[np.ndarray]:
    """Points of the loop from ``s0`` to ``s1 >= s0`` (unwrapped arc parameters), corners included."""
    per = cum[-1]
    out = [_loop_point(loop, cum, s0)]
    base = np.floor(s0 / per) * per
    corners = [base + c + m * per for m in range(int((s1 - base) // per) + 2) for c in cum[:-1]]
    out += [_loop_point(loop, cum, c) for c in sorted(corners) if s0 < c < s1]
    out.append(_loop_point(loop, cum, s1))
    return out


def room_tour(room: Room, margin: float) -> list[np.ndarray]:
    """Corridor point -> door -> once around the room ``margin`` inside its walls -> door -> corridor point."""
    x0, y0, x1, y1 = room.box
    if min(x1 - x0, y1 - y0) <= 2 * margin:
        raise TrajectoryError(f"robots.room_margin {margin:g} does not fit room {room.name} "
                              f"({x1 - x0:.2f} x {y1 - y0:.2f} m)")
    inner = np.array([[x0 + margin, y0 + margin], [x1 - margin, y0 + margin],
                      [x1 - margin, y1 - margin], [x0 + margin, y1 - margin]])
    door = np.asarray(room.door, dtype=float)
    inward = np.asarray(room.inward, dtype=float)
    entry = door + margin * inward
    depth = (inner - door) @ inward
    near = np.argsort(depth, kind="stable")[:2]  # the two corners on the edge by the door
    start = near[np.argmin(np.linalg.norm(inner[near] - entry, axis=1))]
    other = near[0] if near[1] == start else near[1]
    tangent = np.array([-inward[1], inward[0]])
    far = [k for k in range(4) if k not in near]
    along = lambda k: float((inner[k] - door) @ tangent)  # noqa: E731
    far_start = min(far, key=lambda k: abs(along(k) - along(start)))
    far_other = far[0] if far[1] == far_start else far[1]
    corridor = np.asarray(room.corridor_point, dtype=float)
    loop = [inner[start], inner[far_start], inner[far_other], inner[other]]
    return [corridor, door, entry, *loop, entry, door, corridor]


def office_trajectories(floor: FloorPlan, n_robots: int, *, seed: int = 0, overlap: float = 2.0,
                        room_margin: float = 0.7) -> tuple[Trajectory, ...]:
    """One trajectory per robot on an office floor (module docstring)."""
    if not len(floor.corridor_loop) or not floor.rooms:
        raise TrajectoryError("robots: this floor has no corridor loop; give robots.waypoints")
    if overlap < 0:
        raise TrajectoryError(f"robots.overlap must be non-negative, got {overlap:g}")
    loop, cum, per = _loop_geometry(floor.corridor_loop)
    if overlap > per / 2:
        raise TrajectoryError(f"robots.overlap {overlap:g} exceeds half the corridor loop ({per / 2:.1f} m)")
    arc = per / n_robots
    s_start = float(np.random.default_rng(seed).uniform(0.0, arc))
    doors = [(_loop_param(loop, cum, np.asarray(r.corridor_point)), r) for r in floor.rooms]
    out = []
    for k in range(n_robots):
        a = s_start + k * arc
        b = a + arc
        mine = sorted(((s if s >= a else s + per), r) for s, r in doors if a <= s < b or a <= s + per < b)
        pts: list[np.ndarray] = []
        pos = a - overlap
        for s, room in mine:
            pts += _loop_path(loop, cum, pos, s)
            pts += room_tour(room, room_margin)
            pos = s
        pts += _loop_path(loop, cum, pos, b + overlap)
        out.append(Trajectory(k, np.array(pts)))
    return tuple(out)


def _path_point(path: np.ndarray, cum: np.ndarray, s: float) -> np.ndarray:
    k = min(int(np.searchsorted(cum, s, side="right") - 1), len(path) - 2)
    return path[k] + (s - cum[k]) / (cum[k + 1] - cum[k]) * (path[k + 1] - path[k])


def _path_param(path: np.ndarray, cum: np.ndarray, p: np.ndarray) -> float:
    """Arc parameter of the point of the open polyline nearest to ``p``."""
    best, arg = np.inf, 0.0
    for k in range(len(path) - 1):
        a, e = path[k], path[k + 1] - path[k]
        t = float(np.clip(np.dot(p - a, e) / np.dot(e, e), 0.0, 1.0))
        dist = float(np.linalg.norm(p - (a + t * e)))
        if dist < best:
            best, arg = dist, cum[k] + t * (cum[k + 1] - cum[k])
    return arg


def corridor_trajectories(floor: FloorPlan, n_robots: int, *, overlap: float = 2.0,
                          room_margin: float = 0.7) -> tuple[Trajectory, ...]:
    """One trajectory per robot along an open corridor (module docstring)."""
    path = floor.corridor_path
    if len(path) < 2 or not floor.rooms:
        raise TrajectoryError("robots: this floor has no corridor; give robots.waypoints")
    if overlap < 0:
        raise TrajectoryError(f"robots.overlap must be non-negative, got {overlap:g}")
    cum = np.concatenate([[0.0], np.cumsum(np.linalg.norm(np.diff(path, axis=0), axis=1))])
    length = float(cum[-1])
    arc = length / n_robots
    doors = sorted(((_path_param(path, cum, np.asarray(r.corridor_point)), r) for r in floor.rooms),
                   key=lambda x: x[0])
    out = []
    for k in range(n_robots):
        a, b = k * arc, (k + 1) * arc
        last = k == n_robots - 1
        mine = [(s, r) for s, r in doors if a <= s < b or (last and s == b)]
        pts: list[np.ndarray] = []
        pos = max(0.0, a - overlap)
        for s, room in mine:
            pts += [_path_point(path, cum, pos)] + [path[j] for j in range(1, len(path) - 1) if pos < cum[j] < s]
            pts += room_tour(room, room_margin)
            pos = s
        end = min(length, b + overlap)
        pts += [_path_point(path, cum, pos)] + [path[j] for j in range(1, len(path) - 1) if pos < cum[j] < end]
        pts.append(_path_point(path, cum, end))
        out.append(Trajectory(k, np.array(pts)))
    return tuple(out)
