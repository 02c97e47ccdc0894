"""Training streams, verification sets, data-gap discs and edge sets of every robot (seeded).

For robot ``i`` and data seed ``s``:

* **scans**: a LiDAR scan every ``data.scan_spacing`` metres of its trajectory; scan ``k``
  uses the generator ``default_rng([s, i, 0, k])`` for its range noise and its free points
  (:func:`.lidar.simulate_scan`, :func:`.lidar.scan_points`), so every scan is a pure
  function of (scenario, seed, robot, k);
* **training stream**: the labelled points of all its scans (at most
  ``data.max_training_points``, a seeded subsample), minus its gap disc, in shuffled order
  (``data.order: shuffled``, a seeded permutation) or in trajectory order;
* **verification set**: the points of scans taken halfway between the training scans
  (generators ``[s, i, 1, k]``), subsampled to ``data.verification_fraction`` of the training
  points;
* **gap disc** (``data.gap_radius > 0``): a disc centred on a kernel the robot shares with a
  neighbour, in a region the other robots observe too (:func:`gap_centers`; discs of different
  robots are at least two radii apart).  The robot's own training points inside are removed;
  its verification points inside are the **gap set**;
* **edge set** ("behind walls at the support edge"): verification points of *other* robots
  where robot i's held kernel mass is at least ``data.edge_min_mass`` but none of its own scan
  points lies within ``data.observed_radius`` — places inside its feature support it never
  saw, which on an office floor means behind a wall.

At step ``t`` with batch size ``B`` robot ``i`` uses the stream points
``(t B + k) mod N_i``, ``k = 0..B-1`` (:meth:`MappingData.batch_indices`): the points of a
step are a pure function of (scenario, seed, robot, t).
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np
from scipy.spatial import cKDTree

from .lidar import LabelledPoints, noisy_ranges, scan_points, true_ranges
from .scenario import MappingScenario

#: share of a robot's points in its gap disc that other robots must see (see :func:`gap_centers`)
GAP_COVERAGE = 0.95
#: ... inside their own feature support: where their held kernel mass is at least this
GAP_HELD_MASS = 0.5


@dataclass(frozen=True, eq=False)
class RobotData:
    robot: int
    training: LabelledPoints  # the stream, in the order it is used
    verification: LabelledPoints
    gap_center: np.ndarray | None  # (2,) or None
    gap_mask: np.ndarray  # (len(verification),) bool: verification points inside the gap disc
    removed: int  # training points removed by the gap disc
    edge: LabelledPoints  # behind walls at the support edge
    scan_poses: np.ndarray  # (P, 3) poses of the training scans

    @property
    def gap(self) -> LabelledPoints:
        return self.verification.take(np.flatnonzero(self.gap_mask))


@dataclass(frozen=True, eq=False)
class MappingData:
    scenario: MappingScenario
    seed: int
    robots: tuple[RobotData, ...]

    def batch_indices(self, robot: int, t: int, batch: int) -> np.ndarray:
        """Stream positions robot ``robot`` uses at step ``t``: ``(t B + k) mod N``."""
        n = len(self.robots[robot].training)
        return (t * batch + np.arange(batch)) % n

    def points_at(self, robot: int, t: int, batch: int) -> LabelledPoints:
        return self.robots[robot].training.take(self.batch_indices(robot, t, batch))


def robot_scans(scenario: MappingScenario, seed: int, robot: int, kind: int) -> tuple[np.ndarray, LabelledPoints]:
    """Poses and labelled points of robot ``robot``'s training (``kind`` 0) or verification (1) scans.

    Scan ``k`` equals ``scan_points(lidar, simulate_scan(lidar, walls, pose_k, rng), pose_k, rng)``
    with ``rng = default_rng([seed, robot, kind, k])`` (the rays of all scans are cast in one call).
    """
    spacing = scenario.data.scan_spacing
    traj = scenario.layout.trajectories[robot]
    poses = traj.poses(spacing, offset=0.0 if kind == 0 else spacing / 2)
    lidar = scenario.lidar
    true = true_ranges(lidar, scenario.layout.floor.walls, poses)
    parts = []
    for k, pose in enumerate(poses):
        rng = np.random.default_rng([seed, robot, kind, k])
        parts.append(scan_points(lidar, noisy_ranges(lidar, true[k], rng), pose, rng))
    return poses, LabelledPoints.concatenate(parts)


def _subsample(points: LabelledPoints, size: int, rng: np.random.Generator) -> LabelledPoints:
    if len(points) <= size:
        return points
    return points.take(np.sort(rng.choice(len(points), size, replace=False)))


def gap_centers(scenario: MappingScenario, training: list[LabelledPoints]) -> list[np.ndarray | None]:
    """The gap disc of every robot (module docstring); None where no disc qualifies.

    Candidates are the kernels robot i shares with a neighbour.  A disc qualifies when at
    least ``GAP_COVERAGE`` of robot i's points inside it have a point of a neighbour within
    ``data.observed_radius`` where that neighbour's held kernel mass is at least
    ``GAP_HELD_MASS`` (the neighbours see what i loses, and their models can express it);
    among those, the disc with
    the most of i's points wins (lowest id on ties), at least two radii from the discs
    already placed.
    """
    radius = scenario.data.gap_radius
    lay = scenario.layout
    if radius <= 0:
        return [None] * lay.n_robots
    fs = lay.features
    chosen: list[np.ndarray] = []
    out: list[np.ndarray | None] = []
    for i in range(lay.n_robots):
        kernels = lay.holdings[i][lay.holdings[i] < fs.bias_id]
        shared = kernels[lay.holders[kernels] >= 2]
        if not len(shared) or not len(training[i]):
            out.append(None)
            continue
        mine = training[i].xy
        covered = np.zeros(len(mine), dtype=bool)
        for j in lay.neighbors[i]:  # seen by a neighbour, inside the neighbour's own feature support
            if len(training[j]):
                near = np.flatnonzero(cKDTree(training[j].xy).query_ball_point(
                    mine, scenario.data.observed_radius, return_length=True) > 0)
                held = fs.index(lay.holdings[j]).kernel_sum(mine[near])
                covered[near[held >= GAP_HELD_MASS * fs.everything.kernel_sum(mine[near])]] = True
        centers = fs.points[shared]
        own = cKDTree(mine).query_ball_point(centers, radius, return_length=True).astype(float)
        seen = (cKDTree(mine[covered]).query_ball_point(centers, radius, return_length=True)
                if np.any(covered) else np.zeros(len(centers)))
        with np.errstate(invalid="ignore", divide="ignore"):
            score = np.where(seen >= GAP_COVERAGE * own, own, -1.0)
        x0, x1, y0, y1 = lay.floor.extent
        on_floor = ((centers[:, 0] >= x0 + radius) & (centers[:, 0] <= x1 - radius)
                    & (centers[:, 1] >= y0 + radius) & (centers[:, 1] <= y1 - radius))
        score[~on_floor] = -1.0
        for c in chosen:
            score[np.linalg.norm(centers - c, axis=1) < 2 * radius] = -1.0
        best = int(np.argmax(score))  # the first (lowest id) of equal scores
        if score[best] <= 0:
            out.append(None)
            continue
        chosen.append(centers[best])
        out.append(centers[best].copy())
    return out


def edge_set(scenario: MappingScenario, robot: int, seen_by: LabelledPoints, others: LabelledPoints,
             gap_center: np.ndarray | None = None) -> LabelledPoints:
    """The points of ``others`` (other robots' verification points) where robot ``robot``'s held kernel mass
    is at least ``data.edge_min_mass`` and none of ``seen_by`` (its own training points) lies within
    ``data.observed_radius`` (and outside its gap disc): places in its support it never saw."""
    lay = scenario.layout
    d = scenario.data
    mass = lay.features.index(lay.holdings[robot]).held_mass(others.xy)
    seen = cKDTree(seen_by.xy).query_ball_point(others.xy, d.observed_radius, return_length=True) > 0
    edge = (np.nan_to_num(mass) >= max(d.edge_min_mass, 1e-300)) & ~seen
    if gap_center is not None:
        edge &= np.linalg.norm(others.xy - gap_center, axis=1) > d.gap_radius
    return others.take(np.flatnonzero(edge))


def _others(verif: list[LabelledPoints], robot: int) -> LabelledPoints:
    return LabelledPoints.concatenate([v for j, v in enumerate(verif) if j != robot])


def recorded_data(scenario: MappingScenario, seed: int | None = None, *, order: str | None = None) -> MappingData:
    """Every robot's stream, verification and edge set of a scenario with a ``source`` (:mod:`.recorded`):
    the points of its training scans in time order (``data.order: shuffled``: a seeded permutation of
    them), the points of its held-out scans; no gap discs."""
    rec = scenario.recording
    if rec is None:
        raise ValueError(f"scenario {scenario.name!r} has no data source")
    seed = scenario.data.seed if seed is None else int(seed)
    order = scenario.data.order if order is None else order
    train = [rec.scan_points(rec.training_scans(i)) for i in range(rec.n_robots)]
    verif = [rec.scan_points(rec.verification_scans(i)) for i in range(rec.n_robots)]
    robots = []
    for i in range(rec.n_robots):
        stream = train[i]
        if order == "shuffled":
            stream = stream.take(np.random.default_rng([seed, i, 4]).permutation(len(stream)))
        robots.append(RobotData(i, stream, verif[i], None, np.zeros(len(verif[i]), dtype=bool), 0,
                                edge_set(scenario, i, train[i], _others(verif, i)), rec.poses[rec.training_scans(i)]))
    return MappingData(scenario, seed, tuple(robots))


def generate(scenario: MappingScenario, seed: int | None = None) -> MappingData:
    """Every robot's stream, verification set, gap disc and edge set (module docstring; a scenario with a
    ``source``: :func:`recorded_data`)."""
    if scenario.recording is not None:
        return recorded_data(scenario, seed)
    seed = scenario.data.seed if seed is None else int(seed)
    lay = scenario.layout
    n = lay.n_robots
    d = scenario.data
    raw_train, verif, poses = [], [], []
    for i in range(n):
        p, pts = robot_scans(scenario, seed, i, 0)
        poses.append(p)
        raw_train.append(_subsample(pts, d.max_training_points, np.random.default_rng([seed, i, 2])))
        _, vpts = robot_scans(scenario, seed, i, 1)
        size = max(1, round(d.verification_fraction * len(raw_train[i])))
        verif.append(_subsample(vpts, size, np.random.default_rng([seed, i, 3])))
    centers = gap_centers(scenario, raw_train)
    robots = []
    for i in range(n):
        train = raw_train[i]
        c = centers[i]
        if c is not None:
            keep = np.linalg.norm(train.xy - c, axis=1) > d.gap_radius
            gap_mask = np.linalg.norm(verif[i].xy - c, axis=1) <= d.gap_radius
        else:
            keep = np.ones(len(train), dtype=bool)
            gap_mask = np.zeros(len(verif[i]), dtype=bool)
        removed = int(np.sum(~keep))
        stream = train.take(np.flatnonzero(keep))
        if d.order == "shuffled":
            stream = stream.take(np.random.default_rng([seed, i, 4]).permutation(len(stream)))
        # behind walls at the support edge: others' verification points in my support that I never saw
        robots.append(RobotData(i, stream, verif[i], c, gap_mask, removed, edge_set(scenario, i, train,
                                                                                    _others(verif, i), c), poses[i]))
    return MappingData(scenario, seed, tuple(robots))
