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
collision-free paths without a planner.  A floor can also be given as explicit walls
(:func:`walls_floor`), e.g. a hand-made test room.
"""

from __future__ import annotations

from dataclasses import dataclass, field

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

    def __post_init__(self) -> None:
        walls = np.array(self.walls, dtype=float).reshape(-1, 4)
        walls.setflags(write=False)
        object.__setattr__(self, "walls", walls)
        loop = np.array(self.corridor_loop, dtype=float).reshape(-1, 2)
        loop.setflags(write=False)
        object.__setattr__(self, "corridor_loop", loop)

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
