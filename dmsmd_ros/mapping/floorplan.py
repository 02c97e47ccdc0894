"""A seeded synthetic office floor: rooms, a corridor loop and doors, as wall segments.

The layout is the common "double-loaded ring" office plan: offices along the four
outer walls, a corridor loop inside them, and a core of meeting rooms (one of them a
kitchen with a wide opening) in the middle, reached from the corridor.  The seed
draws the room widths and the door positions::

    +-----+------+-----+------+-----+
    | off | off  | off | off  | off |    offices (depth office_depth)
    +--d--+--d---+--d--+---d--+--d--+
    |   corridor loop (corridor_width) |
    | +--d---+---d---+---d--+----d-+ |
    |o| core | core  | core | core | |o
    | +------+-------+------+------+ |
    ...

Walls are zero-thickness segments ``(x1, y1, x2, y2)``; a LiDAR beam hits them exactly
(:mod:`.lidar`).  Every room knows its door, the door's inward normal and the point of
the corridor loop in front of it, which is all :mod:`.trajectories` needs to plan
collision-free paths without a planner.  :func:`corridor_floor` lays offices along both sides of
an open corridor of axis-aligned legs instead (a straight corridor, an L, a U), with an open hall at
each corner.  A floor can also be given as explicit walls (:func:`walls_floor`), e.g. a hand-made
test room.
"""

from __future__ import annotations

from dataclasses import dataclass, field
from itertools import pairwise

import numpy as np


class FloorPlanError(ValueError):
    """Floor-plan parameters that cannot make a floor; the message names the key."""


@dataclass(frozen=True)
class Room:
    """An axis-aligned room ``box = (x0, y0, x1, y1)`` with one door in the wall facing the corridor.

    ``door`` is the door's centre, ``inward`` the unit normal pointing into the room,
    ``corridor_point`` the point of the corridor loop straight in front of the door.
    """

    name: str
    kind: str  # "office", "core" or "kitchen"
    box: tuple[float, float, float, float]
    door: tuple[float, float]
    inward: tuple[float, float]
    door_width: float
    corridor_point: tuple[float, float]

    @property
    def center(self) -> np.ndarray:
        x0, y0, x1, y1 = self.box
        return np.array([(x0 + x1) / 2, (y0 + y1) / 2])


@dataclass(frozen=True, eq=False)
class FloorPlan:
    """A floor ``[x0, x0 + width] x [y0, y0 + height]`` (``origin = (x0, y0)``, ``(0, 0)`` for the generated
    floors) with its walls ``(S, 4)``, rooms and corridor loop."""

    width: float
    height: float
    walls: np.ndarray
    rooms: tuple[Room, ...] = ()
    corridor_loop: np.ndarray = field(default_factory=lambda: np.zeros((0, 2)))  # (K, 2) corners, closed
    seed: int | None = None
    origin: tuple[float, float] = (0.0, 0.0)
    corridor_path: np.ndarray = field(default_factory=lambda: np.zeros((0, 2)))  # (K, 2) corners, open

    def __post_init__(self) -> None:
        walls = np.array(self.walls, dtype=float).reshape(-1, 4)
        walls.setflags(write=False)
        object.__setattr__(self, "walls", walls)
        for name in ("corridor_loop", "corridor_path"):
            pts = np.array(getattr(self, name), dtype=float).reshape(-1, 2)
            pts.setflags(write=False)
            object.__setattr__(self, name, pts)

    def contains(self, xy: np.ndarray, margin: float = 0.0) -> np.ndarray:
        """Which points lie on the floor (within ``margin`` of its boundary rectangle)."""
        xy = np.asarray(xy, dtype=float).reshape(-1, 2) - np.asarray(self.origin)
        return ((xy[:, 0] >= -margin) & (xy[:, 0] <= self.width + margin)
                & (xy[:, 1] >= -margin) & (xy[:, 1] <= self.height + margin))

    @property
    def extent(self) -> tuple[float, float, float, float]:
        """``(x_min, x_max, y_min, y_max)`` (a plot's extent)."""
        x0, y0 = self.origin
        return x0, x0 + self.width, y0, y0 + self.height


def walls_floor(width: float, height: float, walls: np.ndarray) -> FloorPlan:
    """A floor from explicit wall segments (no rooms; trajectories must then be given as waypoints)."""
    return FloorPlan(float(width), float(height), np.asarray(walls, dtype=float).reshape(-1, 4))


def _partition(rng: np.random.Generator, start: float, end: float, lo: float, hi: float) -> np.ndarray:
    """Cuts ``start = c_0 < c_1 < ... < c_k = end`` with pieces of about ``lo .. hi``."""
    length = end - start
    k = max(1, round(length / (0.5 * (lo + hi))))
    w = rng.uniform(lo, hi, k)
    cuts = start + np.concatenate([[0.0], np.cumsum(w * (length / w.sum()))])
    cuts[-1] = end
    return cuts


def _line_with_gaps(axis: int, coord: float, a: float, b: float, gaps: list[tuple[float, float]]) -> list[list[float]]:
    """Wall segments along ``x = coord`` (axis 0) or ``y = coord`` (axis 1) from ``a`` to ``b`` minus ``gaps``."""
    out: list[list[float]] = []
    pos = a
    for g0, g1 in sorted(gaps):
        if g0 > pos:
            out.append([pos, g0])
        pos = max(pos, g1)
    if pos < b:
        out.append([pos, b])
    if axis == 0:
        return [[coord, s, coord, e] for s, e in out]
    return [[s, coord, e, coord] for s, e in out]


def office_floor(
    width: float = 40.0,
    height: float = 25.0,
    seed: int = 0,
    *,
    office_depth: float = 5.0,
    corridor_width: float = 2.0,
    door_width: float = 1.0,
    room_width: tuple[float, float] = (3.5, 5.5),
    core_room_width: tuple[float, float] = (4.0, 8.0),
) -> FloorPlan:
    """A seeded office floor (module docstring).  Raises :class:`FloorPlanError` naming the key."""
    d, c, dw = float(office_depth), float(corridor_width), float(door_width)
    lo, hi = (float(v) for v in room_width)
    clo, chi = (float(v) for v in core_room_width)
    if not 0 < lo <= hi:
        raise FloorPlanError(f"floor.room_width must be [min, max] with 0 < min <= max, got {room_width}")
    if not 0 < clo <= chi:
        raise FloorPlanError(f"floor.core_room_width must be [min, max] with 0 < min <= max, got {core_room_width}")
    if not 0 < dw <= min(lo, clo) - 0.6:
        raise FloorPlanError(f"floor.door_width must lie in (0, narrowest room - 0.6], got {door_width}")
    if c < 1.0:
        raise FloorPlanError(f"floor.corridor_width must be at least 1 m, got {corridor_width}")
    if d < 2.0:
        raise FloorPlanError(f"floor.office_depth must be at least 2 m, got {office_depth}")
    core_w, core_h = width - 2 * (d + c), height - 2 * (d + c)
    if core_w < clo:
        raise FloorPlanError(f"floor.width {width:g} leaves a core {core_w:g} m wide; at least "
                             f"2 (office_depth + corridor_width) + {clo:g} is needed")
    if core_h < 5.0:
        raise FloorPlanError(f"floor.height {height:g} leaves a core {core_h:g} m high; at least "
                             f"2 (office_depth + corridor_width) + 5 is needed")
    if height - 2 * d < lo:
        raise FloorPlanError(f"floor.height {height:g} leaves no room for the side offices")
    rng = np.random.default_rng(seed)
    walls: list[list[float]] = [[0, 0, width, 0], [width, 0, width, height], [width, height, 0, height],
                                [0, height, 0, 0]]
    rooms: list[Room] = []
    leg_lo_x, leg_hi_x = d + c / 2, width - d - c / 2  # corridor loop legs (centre line)
    leg_lo_y, leg_hi_y = d + c / 2, height - d - c / 2
    margin = 0.3

    def door_at(a: float, b: float, span_lo: float, span_hi: float, w: float) -> float:
        lo_d, hi_d = max(a + margin, span_lo) + w / 2, min(b - margin, span_hi) - w / 2
        return float(rng.uniform(lo_d, hi_d)) if hi_d > lo_d else 0.5 * (max(a, span_lo) + min(b, span_hi))

    # offices along the bottom and top walls (the corner rooms reach the corridor's corners)
    for side, y_wall, y_room, inward, y_loop in (("south", d, (0.0, d), (0.0, -1.0), leg_lo_y),
                                                 ("north", height - d, (height - d, height), (0.0, 1.0), leg_hi_y)):
        corner_l = d + c + rng.uniform(1.0, 2.5)
        corner_r = d + c + rng.uniform(1.0, 2.5)
        cuts = np.concatenate([[0.0], _partition(rng, corner_l, width - corner_r, lo, hi), [width]])
        gaps = []
        for k in range(len(cuts) - 1):
            a, b = float(cuts[k]), float(cuts[k + 1])
            xd = door_at(a, b, leg_lo_x, leg_hi_x, dw)
            gaps.append((xd - dw / 2, xd + dw / 2))
            rooms.append(Room(f"{side}-{k}", "office", (a, y_room[0], b, y_room[1]), (xd, y_wall), inward, dw,
                              (xd, y_loop)))
            if 0 < k:
                walls.append([a, y_room[0], a, y_room[1]])
        walls += _line_with_gaps(1, y_wall, 0.0, width, gaps)
    # offices along the west and east walls
    for side, x_wall, x_room, inward, x_loop in (("west", d, (0.0, d), (-1.0, 0.0), leg_lo_x),
                                                 ("east", width - d, (width - d, width), (1.0, 0.0), leg_hi_x)):
        cuts = _partition(rng, d, height - d, lo, hi)
        gaps = []
        for k in range(len(cuts) - 1):
            a, b = float(cuts[k]), float(cuts[k + 1])
            yd = door_at(a, b, leg_lo_y, leg_hi_y, dw)
            gaps.append((yd - dw / 2, yd + dw / 2))
            rooms.append(Room(f"{side}-{k}", "office", (x_room[0], a, x_room[1], b), (x_wall, yd), inward, dw,
                              (x_loop, yd)))
            if 0 < k:
                walls.append([x_room[0], a, x_room[1], a])
        walls += _line_with_gaps(0, x_wall, d, height - d, gaps)
    # the core: two rows of meeting rooms, one of them a kitchen with a wide opening
    x0, x1, y0, y1 = d + c, width - d - c, d + c, height - d - c
    ym = 0.5 * (y0 + y1)
    core_rows = [("core-s", (y0, ym), y0, (0.0, 1.0), leg_lo_y), ("core-n", (ym, y1), y1, (0.0, -1.0), leg_hi_y)]
    cut_rows = [_partition(rng, x0, x1, clo, chi) for _ in core_rows]
    n_core = sum(len(cr) - 1 for cr in cut_rows)
    kitchen = int(rng.integers(n_core))
    idx = 0
    for (side, (ra, rb), y_wall, inward, y_loop), cuts in zip(core_rows, cut_rows, strict=True):
        gaps = []
        for k in range(len(cuts) - 1):
            a, b = float(cuts[k]), float(cuts[k + 1])
            is_kitchen = idx == kitchen
            w = min(2 * dw, b - a - 2 * margin) if is_kitchen else dw
            xd = door_at(a, b, leg_lo_x, leg_hi_x, w)
            gaps.append((xd - w / 2, xd + w / 2))
            rooms.append(Room(f"{side}-{k}", "kitchen" if is_kitchen else "core", (a, ra, b, rb), (xd, y_wall),
                              inward, w, (xd, y_loop)))
            if 0 < k:
                walls.append([a, ra, a, rb])
            idx += 1
        walls += _line_with_gaps(1, y_wall, x0, x1, gaps)
    walls += [[x0, y0, x0, y1], [x1, y0, x1, y1], [x0, ym, x1, ym]]
    loop = np.array([[leg_lo_x, leg_lo_y], [leg_hi_x, leg_lo_y], [leg_hi_x, leg_hi_y], [leg_lo_x, leg_hi_y]])
    return FloorPlan(float(width), float(height), np.array(walls, dtype=float), tuple(rooms), loop, seed)


def _box_walls(box: tuple[float, float, float, float], door_side: int, door: tuple[float, float]) -> list[list[float]]:
    """The four walls of ``box = (x0, y0, x1, y1)``, the side ``door_side`` (0: y = y0, 1: x = x1,
    2: y = y1, 3: x = x0) with the opening ``door = (lo, hi)`` along it."""
    x0, y0, x1, y1 = box
    out: list[list[float]] = []
    sides = [(1, y0, x0, x1), (0, x1, y0, y1), (1, y1, x0, x1), (0, x0, y0, y1)]
    for k, (axis, coord, a, b) in enumerate(sides):
        out += _line_with_gaps(axis, coord, a, b, [door] if k == door_side else [])
    return out


def corridor_floor(
    width: float,
    height: float,
    corridor: np.ndarray,
    seed: int = 0,
    *,
    office_depth: float = 4.0,
    corridor_width: float = 2.0,
    door_width: float = 1.0,
    room_width: tuple[float, float] = (3.0, 4.5),
) -> FloorPlan:
    """Offices on both sides of an open corridor (module docstring).

    ``corridor`` ``(K, 2)`` are the corners of the corridor's centre line, each leg parallel to an
    axis.  Along a leg, offices ``office_depth`` deep (seeded widths in ``room_width``, a door of
    ``door_width`` at a seeded place) line both sides; at an inner corner the legs' offices stop
    ``corridor_width / 2 + office_depth`` short of it, leaving a square hall closed by walls on its
    two outer sides; a wall closes each end of the corridor.  Raises :class:`FloorPlanError`.
    """
    pts = np.asarray(corridor, dtype=float).reshape(-1, 2)
    d, c, dw = float(office_depth), float(corridor_width), float(door_width)
    lo, hi = (float(v) for v in room_width)
    if len(pts) < 2:
        raise FloorPlanError("floor.corridor needs at least two corners")
    legs = np.diff(pts, axis=0)
    if np.any(np.all(np.abs(legs) > 1e-9, axis=1)) or np.any(np.all(np.abs(legs) <= 1e-9, axis=1)):
        raise FloorPlanError("floor.corridor: every leg must be parallel to an axis and of positive length")
    if not 0 < lo <= hi:
        raise FloorPlanError(f"floor.room_width must be [min, max] with 0 < min <= max, got {room_width}")
    if not 0 < dw <= lo - 0.6:
        raise FloorPlanError(f"floor.door_width must lie in (0, narrowest room - 0.6], got {door_width}")
    if c < 1.0 or d < 2.0:
        raise FloorPlanError("floor.corridor_width must be at least 1 m and floor.office_depth at least 2 m")
    h = c / 2 + d
    rng = np.random.default_rng(seed)
    walls: list[list[float]] = []
    rooms: list[Room] = []
    for k, (a, b) in enumerate(pairwise(pts)):
        axis = 0 if abs(b[0] - a[0]) > 1e-9 else 1  # the leg runs along x (0) or y (1)
        sign = 1.0 if b[axis] > a[axis] else -1.0
        start = a[axis] + (sign * h if k > 0 else 0.0)
        end = b[axis] - (sign * h if k < len(legs) - 1 else 0.0)
        s0, s1 = min(start, end), max(start, end)
        if s1 - s0 < lo:
            raise FloorPlanError(f"floor.corridor: leg {k} leaves {s1 - s0:.2f} m for offices; at least "
                                 f"{lo:g} m (room_width[0]) is needed")
        across = a[1 - axis]
        for side in (-1.0, 1.0):  # offices on both sides of the leg
            cuts = _partition(rng, s0, s1, lo, hi)
            near, far = across + side * c / 2, across + side * (c / 2 + d)
            for m in range(len(cuts) - 1):
                u0, u1 = float(cuts[m]), float(cuts[m + 1])
                margin = 0.3
                pos = float(rng.uniform(u0 + margin + dw / 2, u1 - margin - dw / 2))
                lo_a, hi_a = min(near, far), max(near, far)
                if axis == 0:
                    box = (u0, lo_a, u1, hi_a)
                    door = (pos, near)
                    inward = (0.0, side)
                    corridor_point = (pos, across)
                    door_side = 0 if side > 0 else 2
                else:
                    box = (lo_a, u0, hi_a, u1)
                    door = (near, pos)
                    inward = (side, 0.0)
                    corridor_point = (across, pos)
                    door_side = 3 if side > 0 else 1
                walls += _box_walls(box, door_side, (pos - dw / 2, pos + dw / 2))
                rooms.append(Room(f"leg{k}-{'left' if side > 0 else 'right'}-{m}", "office", box, door, inward, dw,
                                  corridor_point))
    # the corridor's two ends, and the outer sides of every corner hall
    for (p, q) in ((pts[0], pts[1]), (pts[-1], pts[-2])):
        axis = 0 if abs(q[0] - p[0]) > 1e-9 else 1
        if axis == 0:
            walls.append([p[0], p[1] - c / 2, p[0], p[1] + c / 2])
        else:
            walls.append([p[0] - c / 2, p[1], p[0] + c / 2, p[1]])
    for k in range(1, len(pts) - 1):
        corner, before, after = pts[k], pts[k - 1], pts[k + 1]
        x0, y0, x1, y1 = corner[0] - h, corner[1] - h, corner[0] + h, corner[1] + h
        open_sides = set()
        for other in (before, after):
            dx, dy = other - corner
            open_sides.add(1 if dx > 1e-9 else 3 if dx < -1e-9 else 2 if dy > 1e-9 else 0)
        for side in {0, 1, 2, 3} - open_sides:
            walls += _box_walls((x0, y0, x1, y1), -1, (0.0, 0.0))[side:side + 1]
    plan = FloorPlan(float(width), float(height), np.array(walls, dtype=float), tuple(rooms), seed=seed,
                     corridor_path=pts)
    ends = plan.walls.reshape(-1, 2)
    if not np.all(plan.contains(ends)):
        raise FloorPlanError(f"floor.corridor: offices reach beyond the floor [0, {width:g}] x [0, {height:g}]")
    return plan
