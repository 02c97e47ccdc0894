"""The YAML mapping scenario: schema, validation, and the layout every robot shares.

A :class:`MappingScenario` is immutable and validated on construction; every error is a
:class:`~dmsmd_ros.core.scenario.ScenarioError` whose message names the key, and nothing
is built from a file that fails.  The schema (README, "Distributed mapping")::

    dmsmd_mapping: 1
    name: office7
    floor: {kind: office, width: 32, height: 20, seed: 1, office_depth: 4, corridor_width: 2,
            door_width: 1, room_width: [3, 4.5], core_room_width: [3.5, 6]}
           # or {kind: walls, width: W, height: H, walls: [[x1, y1, x2, y2], ...]}
           # or {kind: corridor, width: W, height: H, corridor: [[x, y], ...], seed, office_depth,
           #     corridor_width, door_width, room_width}   offices along an open corridor
    robots: {count: 7, seed: 5, overlap: 2.0, room_margin: 0.7}
           # or {count: n, waypoints: [[[x, y], ...], ...]}   one polyline per robot
    lidar: {beams: 180, fov_deg: 360, range_min: 0.1, range_max: 8, range_noise: 0.02,
            free_per_beam: 1, free_margin: 0.3, no_return: free}
    features: {grid: [40, 25], gamma1: 1, gamma2: 3, threshold: 1.75, cutoff: 1.0e-6,
               hold: path, hold_min_points: 1}
           # or points: [[x, y], ...], or spacing: S (m), instead of grid;
           # hold: observed holds the kernels near the robot's own LiDAR points
    data: {seed: 0, scan_spacing: 0.22, verification_fraction: 0.036, max_training_points: 100000,
           order: shuffled, gap_radius: 2.5, observed_radius: 0.3, edge_min_mass: 0.05}
    estimation: {steps: 100000, batch_size: 10, xi: sqrt_pi_8, likelihood_scale: holders,
                 weights: metropolis, prior: {information: 0.1}, step_size: {kind: constant, a: 1},
                 unknown_mass: 0.5, eval_every: 2000}

A scenario made of a recorded log (``docs/real_data.md``) has a ``source`` section instead of a
floor; the robots are stretches of the log (:mod:`.recorded`)::

    source: {format: carmen, path: intel_lab/intel-corrected.log.gz, max_pose_jump: 2.0}
            # optional: sha256 (of the file), fov_deg, resolution_deg (the beams' angles)
    robots: {count: 7, overlap_scans: 20}
    lidar: {range_min: 0.1, free_per_beam: 1, free_margin: 0.3, no_return: free, no_return_range: 4}
    features: {spacing: 0.5, gamma1: 1, gamma2: 7.68, threshold: 1.0, cutoff: 1.0e-6, hold: observed}
    data: {holdout_every: 10, observed_radius: 0.3, edge_min_mass: 0.5, order: trajectory, seed: 0}
    estimation: {passes: 1, ...}   # or steps

A relative ``source.path`` is resolved against ``--data-dir`` / :data:`DATA_DIR_ENV`, else the
scenario file's directory.  The keys of one kind of scenario are errors in the other.

The :class:`Layout` — floor plan, trajectories, feature points, the weights each robot
holds (the kernels within ``features.threshold`` of its trajectory, or of its own LiDAR
points, and the bias), the sharing graph (robots that share a kernel are neighbours), its
pooling weights and the marginal-consensus check — is built at load time, so a threshold
that leaves a robot without features or a disconnected sharing graph is an error of the
file.  The data (LiDAR streams, verification sets, gap discs) are built by :mod:`.data`.
"""

from __future__ import annotations

import copy
import math
import os
from collections.abc import Mapping
from dataclasses import asdict, dataclass, field, replace
from functools import cached_property, lru_cache
from pathlib import Path
from typing import Any

import networkx as nx
import numpy as np
import scipy.sparse as sp
import yaml

from ..core import limits, yamlio
from ..core.likelihoods.bernoulli_sigmoid import XI_CHOICES, resolve_xi
from ..core.scenario_checks import ScenarioError, check_keys, check_marginal_consensus, integer
from ..core.step_size import StepSize
from ..core.weights import WeightsError, check_doubly_stochastic, metropolis_hastings, sinkhorn
from .features import (
    FeatureError,
    FeatureSet,
    Kernel,
    grid_points,
    select_by_points,
    select_by_threshold,
    spaced_points,
)
from .floorplan import FloorPlan, FloorPlanError, corridor_floor, office_floor, walls_floor
from .lidar import LabelledPoints, LidarConfig, ScanError, ScanFields, scan_points, true_ranges
from .recorded import Recording, make_recording
from .trajectories import Trajectory, TrajectoryError, corridor_trajectories, office_trajectories

FORMAT_VERSION = 1
LIKELIHOOD_SCALES = ("holders", "robots", "one")
WEIGHT_METHODS = ("metropolis", "sinkhorn")
ORDERS = ("shuffled", "trajectory")
HOLDS = ("path", "observed")
FLOOR_KINDS = ("office", "corridor", "walls")
SOURCE_FORMATS = ("carmen",)
#: the environment variable naming the directory a scenario's relative ``source.path`` is resolved against
DATA_DIR_ENV = "DMSMD_DATA_DIR"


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


# ---------------------------------------------------------------------------
# the sections


@dataclass(frozen=True)
class FloorSpec:
    kind: str = "office"
    width: float = 32.0
    height: float = 20.0
    seed: int = 1
    office_depth: float = 4.0
    corridor_width: float = 2.0
    door_width: float = 1.0
    room_width: tuple[float, float] = (3.0, 4.5)
    core_room_width: tuple[float, float] = (3.5, 6.0)
    walls: tuple[tuple[float, float, float, float], ...] | None = None
    corridor: np.ndarray | None = None

    def build(self) -> FloorPlan:
        if self.kind == "walls":
            return walls_floor(self.width, self.height, np.asarray(self.walls, dtype=float))
        try:
            if self.kind == "corridor":
                return corridor_floor(self.width, self.height, self.corridor, self.seed,
                                      office_depth=self.office_depth, corridor_width=self.corridor_width,
                                      door_width=self.door_width, room_width=self.room_width)
            return office_floor(self.width, self.height, self.seed, office_depth=self.office_depth,
                                corridor_width=self.corridor_width, door_width=self.door_width,
                                room_width=self.room_width, core_room_width=self.core_room_width)
        except FloorPlanError as exc:
            raise ScenarioError(str(exc)) from None


@dataclass(frozen=True)
class RobotSpec:
    count: int = 7
    seed: int = 5
    overlap: float = 2.0
    room_margin: float = 0.7
    waypoints: tuple[np.ndarray, ...] | None = None
    overlap_scans: int = 0

    def build(self, floor: FloorPlan) -> tuple[Trajectory, ...]:
        if self.waypoints is not None:
            return tuple(Trajectory(k, w) for k, w in enumerate(self.waypoints))
        try:
            if len(floor.corridor_path):
                return corridor_trajectories(floor, self.count, overlap=self.overlap, room_margin=self.room_margin)
            return office_trajectories(floor, self.count, seed=self.seed, overlap=self.overlap,
                                       room_margin=self.room_margin)
        except TrajectoryError as exc:
            raise ScenarioError(str(exc)) from None


@dataclass(frozen=True)
class FeatureSpec:
    """Feature points (a ``grid`` of ``[nx, ny]`` cells over the floor, explicit ``points``, or a grid
    ``spacing`` m apart), the kernel, and which kernels a robot holds: those within ``threshold`` of
    its trajectory (``hold: path``) or of at least ``hold_min_points`` of its own labelled LiDAR
    points (``hold: observed``)."""

    grid: tuple[int, int] | None = (40, 25)
    points: np.ndarray | None = None
    spacing: float | None = None
    gamma1: float = 1.0
    gamma2: float = 3.0
    threshold: float = 1.75
    cutoff: float = 1e-6
    hold: str = "path"
    hold_min_points: int = 1

    def build(self, floor: FloorPlan) -> FeatureSet:
        if self.points is not None:
            pts = self.points
        elif self.spacing is not None:
            pts = spaced_points(floor.origin, floor.width, floor.height, self.spacing)
        else:
            pts = grid_points(floor.width, floor.height, *self.grid)
        return self.with_points(pts)

    def with_points(self, pts: np.ndarray) -> FeatureSet:
        try:
            return FeatureSet(pts, Kernel(self.gamma1, self.gamma2, self.cutoff))
        except FeatureError as exc:
            raise ScenarioError(str(exc)) from None

    def held(self, fs: FeatureSet, trajectory: Trajectory, observed: LabelledPoints | None) -> np.ndarray:
        """The kernel ids robot ``trajectory.robot`` holds (class docstring)."""
        if self.hold == "observed":
            return select_by_points(fs.points, observed.xy, self.threshold, self.hold_min_points)
        return select_by_threshold(fs.points, trajectory.waypoints, self.threshold)


@dataclass(frozen=True)
class DataSpec:
    """How the streams are drawn (:mod:`.data`): a scan every ``scan_spacing`` m of path; verification
    scans halfway between them, subsampled to ``verification_fraction`` of the training points;
    ``gap_radius`` the data-gap discs (0: none); ``observed_radius`` and ``edge_min_mass`` define the
    points "behind walls at the support edge"."""

    seed: int = 0
    scan_spacing: float = 0.22
    verification_fraction: float = 0.036
    max_training_points: int = 100_000
    order: str = "shuffled"
    gap_radius: float = 2.5
    observed_radius: float = 0.3
    edge_min_mass: float = 0.05
    holdout_every: int = 10


@dataclass(frozen=True)
class SourceSpec:
    """A recorded log the robots are made of (:mod:`.recorded`): ``format``, ``path`` as the scenario
    gives it and ``resolved`` (absolute), an optional ``sha256`` the file must have, the reader's
    ``max_pose_jump`` (m) and, where the log's PARAM lines and the format's default should not decide
    the beam angles, ``fov_deg`` / ``resolution_deg``."""

    format: str = "carmen"
    path: str = ""
    resolved: str = ""
    sha256: str | None = None
    max_pose_jump: float = limits.MAX_POSE_JUMP
    fov_deg: float | None = None
    resolution_deg: float | None = None

    def read(self) -> Any:
        """The log, read and checked (:mod:`dmsmd_ros.datasets`); raises ScenarioError naming the file."""
        p = Path(self.resolved)
        if not p.is_file():
            raise ScenarioError(f"source.path: the log {str(p)!r} does not exist (a relative source.path is resolved "
                                f"against ${DATA_DIR_ENV} or --data-dir when given, else against the scenario's "
                                "directory)")
        st = p.stat()
        return _read_log(self.format, str(p), st.st_mtime_ns, st.st_size, self.sha256, self.max_pose_jump,
                         self.fov_deg, self.resolution_deg)


@lru_cache(maxsize=4)
def _read_log(fmt: str, path: str, mtime_ns: int, size: int, sha: str | None, max_pose_jump: float,
              fov_deg: float | None, resolution_deg: float | None) -> Any:
    """One read of a log per (file version, reader options): a scenario rebuilt with other estimation
    options does not read it again."""
    from ..datasets import carmen, textfile
    from ..datasets.errors import DataFileError

    try:
        if sha is not None:
            got = textfile.sha256(path)
            if got != sha:
                raise ScenarioError(f"source.sha256: {path!r} has SHA-256 {got}, the scenario expects {sha}")
        return carmen.read_carmen(path, max_pose_jump=max_pose_jump, fov_deg=fov_deg, resolution_deg=resolution_deg)
    except DataFileError as exc:
        raise ScenarioError(f"source: {exc}") from None


@dataclass(frozen=True)
class EstimationSpec:
    """Options of the estimators (README, "Distributed mapping"); ``passes`` (a data source only): run
    that many passes over the longest training stream instead of ``steps``."""

    steps: int = 100_000
    passes: float | None = None
    batch_size: int = 10
    xi: str | float = "sqrt_pi_8"
    likelihood_scale: str = "holders"
    weights: str = "metropolis"
    prior_information: float = 0.1
    step_size: StepSize = field(default_factory=StepSize)
    unknown_mass: float = 0.5
    eval_every: int = 2000

    @property
    def xi_value(self) -> float:
        return resolve_xi(self.xi)


# ---------------------------------------------------------------------------
# the layout


@dataclass(frozen=True, eq=False)
class Layout:
    """What every robot's model is built on: floor, trajectories, features, holdings, sharing graph, weights."""

    floor: FloorPlan
    trajectories: tuple[Trajectory, ...]
    features: FeatureSet
    holdings: tuple[np.ndarray, ...]  # X_i: sorted global weight ids held by robot i (the bias id last)
    edges: tuple[tuple[int, int], ...]
    weights: sp.csr_matrix
    weights_method: str

    @property
    def n_robots(self) -> int:
        return len(self.trajectories)

    @cached_property
    def neighbors(self) -> tuple[tuple[int, ...], ...]:
        nb: list[list[int]] = [[] for _ in range(self.n_robots)]
        for i, j in self.edges:
            nb[i].append(j)
            nb[j].append(i)
        return tuple(tuple(sorted(x)) for x in nb)

    def shared(self, i: int, j: int) -> np.ndarray:
        """``S_ij = X_i ∩ X_j`` (sorted global ids; the bias is shared by every pair)."""
        return np.intersect1d(self.holdings[i], self.holdings[j], assume_unique=True)

    @cached_property
    def holders(self) -> np.ndarray:
        """``(n_weights,)`` number of robots holding each weight (0 for kernels nobody holds)."""
        return np.bincount(np.concatenate(self.holdings), minlength=self.features.n_weights)

    def kernel_counts(self) -> list[int]:
        return [int(np.sum(h < self.features.bias_id)) for h in self.holdings]


def _sharing_graph(holdings: tuple[np.ndarray, ...], bias: int) -> tuple[tuple[int, int], ...]:
    n = len(holdings)
    kernels = [h[h < bias] for h in holdings]
    return tuple((i, j) for i in range(n) for j in range(i + 1, n)
                 if len(np.intersect1d(kernels[i], kernels[j], assume_unique=True)))


def observed_points(lidar: LidarConfig, plan: FloorPlan, trajectories: tuple[Trajectory, ...],
                    spacing: float) -> list[LabelledPoints]:
    """Every robot's labelled points of noise-free scans every ``spacing`` m of its trajectory, free points
    evenly spaced: what ``features.hold: observed`` selects kernels by on a generated floor (a pure
    function of the scenario, whatever the data seed)."""
    out = []
    for t in trajectories:
        poses = t.poses(spacing)
        true = true_ranges(lidar, plan.walls, poses)
        out.append(LabelledPoints.concatenate([scan_points(lidar, true[k], poses[k], None) for k in range(len(poses))]))
    return out


def build_layout(floor: FloorSpec, robots: RobotSpec, features: FeatureSpec, weights: str,
                 lidar: LidarConfig | None = None, data: DataSpec | None = None) -> Layout:
    """Floor, trajectories, features, holdings, graph and weights of a generated floor; raises ScenarioError
    naming the key (``lidar`` and ``data`` are needed by ``features.hold: observed``)."""
    plan = floor.build()
    trajectories = robots.build(plan)
    fs = features.build(plan)
    _check_generated(plan, trajectories, lidar or LidarConfig(), data or DataSpec())
    if features.hold == "observed":
        observed: list[LabelledPoints | None] = list(observed_points(lidar or LidarConfig(), plan, trajectories,
                                                                     (data or DataSpec()).scan_spacing))
    else:
        observed = [None] * len(trajectories)
    return finish_layout(plan, trajectories, fs, [features.held(fs, t, o) for t, o in zip(trajectories, observed,
                                                                                          strict=True)],
                         features, weights)


def recorded_layout(rec: Recording, features: FeatureSpec, weights: str) -> Layout:
    """The layout of a recorded log's robots: the floor is the box the training points cover (widened by
    ``features.threshold``, on the ``features.spacing`` grid), the features the grid points within
    ``threshold`` of a training point, each robot's trajectory its stretch's poses."""
    n = rec.n_robots
    train = [rec.scan_points(rec.training_scans(i)) for i in range(n)]
    xy = np.concatenate([t.xy for t in train] + [rec.poses[:, :2]])
    sp = features.spacing
    if sp is None:
        raise ScenarioError("features.spacing is required with a data source (the grid over the area the scans "
                            "cover)")
    lo = sp * np.floor((xy.min(axis=0) - features.threshold) / sp)
    size = sp * np.ceil((xy.max(axis=0) + features.threshold - lo) / sp)
    if np.max(size) > limits.MAX_FLOOR_SIZE:
        raise ScenarioError(f"source: the scans cover {size[0]:.0f} m x {size[1]:.0f} m; at most "
                            f"{limits.MAX_FLOOR_SIZE:g} m a side are accepted")
    cells = float(np.prod(np.round(size / sp)))
    if cells > 10 * limits.MAX_MAP_FEATURES:
        raise ScenarioError(f"features.spacing: a {sp:g} m grid over {size[0]:.0f} m x {size[1]:.0f} m has "
                            f"{cells:,.0f} cells; at most {10 * limits.MAX_MAP_FEATURES:,} are considered")
    plan = FloorPlan(float(size[0]), float(size[1]), np.zeros((0, 4)), origin=(float(lo[0]), float(lo[1])))
    grid = spaced_points(plan.origin, plan.width, plan.height, sp)
    covered = grid[select_by_points(grid, xy, features.threshold)]
    if len(covered) > limits.MAX_MAP_FEATURES:
        raise ScenarioError(f"features.spacing: {len(covered):,} features cover the scans; at most "
                            f"{limits.MAX_MAP_FEATURES:,} are accepted")
    fs = features.with_points(covered)
    trajectories = tuple(Trajectory(i, rec.poses[a:b, :2]) for i, (a, b) in enumerate(rec.stretches))
    held = [features.held(fs, t, train[i]) for i, t in enumerate(trajectories)]
    return finish_layout(plan, trajectories, fs, held, features, weights)


def finish_layout(plan: FloorPlan, trajectories: tuple[Trajectory, ...], fs: FeatureSet, kernels: list[np.ndarray],
                  features: FeatureSpec, weights: str) -> Layout:
    """Holdings (each robot's kernels and the bias), the sharing graph, its connectivity, the marginal-consensus
    check and the pooling weights."""
    where = "its trajectory" if features.hold == "path" else "its LiDAR points"
    holdings = []
    for k, ids in enumerate(kernels):
        if not len(ids):
            raise ScenarioError(f"features.threshold: robot {k} holds no feature within {features.threshold:g} m "
                                f"of {where} (raise the threshold)")
        holdings.append(np.append(ids, fs.bias_id))
    for h in holdings:
        h.setflags(write=False)
    holdings_t = tuple(holdings)
    n = len(holdings_t)
    edges = _sharing_graph(holdings_t, fs.bias_id)
    g = nx.Graph()
    g.add_nodes_from(range(n))
    g.add_edges_from(edges)
    if not nx.is_connected(g):
        parts = sorted((sorted(c) for c in nx.connected_components(g)), key=min)
        raise ScenarioError(f"features.threshold: the sharing graph is disconnected: robots {parts[1]} share no "
                            f"feature with robots {parts[0]} (raise the threshold or the robots' overlap)")
    check_marginal_consensus(n, edges, [h.tolist() for h in holdings_t])
    if weights == "metropolis":
        a = metropolis_hastings(n, edges)
    else:  # Sinkhorn scaling of the shared counts |S_ij|, |X_i| on the diagonal (the authors' choice)
        counts = np.zeros((n, n))
        for i, j in edges:
            counts[i, j] = counts[j, i] = len(np.intersect1d(holdings_t[i], holdings_t[j], assume_unique=True))
        for i in range(n):
            counts[i, i] = len(holdings_t[i])
        try:
            a = sinkhorn(counts)
        except WeightsError as exc:
            raise ScenarioError(f"estimation.weights: {exc}") from None
    try:
        check_doubly_stochastic(a, n, edges)
    except WeightsError as exc:  # pragma: no cover - both constructions are exact
        raise ScenarioError(f"estimation.weights: {exc}") from None
    return Layout(plan, trajectories, fs, holdings_t, edges, sp.csr_matrix(a), weights)


# ---------------------------------------------------------------------------
# the scenario


@dataclass(frozen=True, eq=False)
class MappingScenario:
    name: str = "office7"
    floor: FloorSpec = field(default_factory=FloorSpec)
    robots: RobotSpec = field(default_factory=RobotSpec)
    lidar: LidarConfig = field(default_factory=LidarConfig)
    features: FeatureSpec = field(default_factory=FeatureSpec)
    data: DataSpec = field(default_factory=DataSpec)
    estimation: EstimationSpec = field(default_factory=EstimationSpec)
    source: SourceSpec | None = None

    def __post_init__(self) -> None:
        _validate(self)
        if self.source is None:
            recording = None
            layout = build_layout(self.floor, self.robots, self.features, self.estimation.weights, self.lidar,
                                  self.data)
        else:
            recording = make_recording(self.source.read(), self.lidar, self.robots.count, self.robots.overlap_scans,
                                       self.data.holdout_every)
            layout = recorded_layout(recording, self.features, self.estimation.weights)
        object.__setattr__(self, "recording", recording)
        object.__setattr__(self, "layout", layout)
        _check_sizes(self)

    layout: Layout = field(init=False, repr=False)
    #: the log split among the robots (a scenario with a ``source``), else None
    recording: Recording | None = field(init=False, repr=False)

    @property
    def n_robots(self) -> int:
        return self.layout.n_robots

    @property
    def scan_fields(self) -> ScanFields:
        """The LaserScan fields of the robots' sensor: the log's, or the simulated LiDAR's."""
        return self.recording.fields if self.recording is not None else ScanFields.of(self.lidar)

    @property
    def scan_beams(self) -> int:
        """Beams of a scan of the robots' sensor: the log's, or the simulated LiDAR's."""
        return int(self.recording.ranges.shape[1]) if self.recording is not None else self.lidar.beams

    def stream_sizes(self) -> list[int]:
        """Training points of each robot's stream (a scenario with a ``source``)."""
        if self.recording is None:
            raise ValueError("stream sizes are known before the data only for a scenario with a source")
        rec = self.recording
        return [sum(len(rec.points[int(k)]) for k in rec.training_scans(i)) for i in range(rec.n_robots)]

    def default_steps(self, batch_size: int | None = None) -> int:
        """``estimation.steps``, or ``estimation.passes`` passes over the longest training stream at
        ``batch_size`` points per step (default: the scenario's)."""
        e = self.estimation
        if e.passes is None:
            return e.steps
        b = e.batch_size if batch_size is None else int(batch_size)
        return max(1, math.ceil(e.passes * max(self.stream_sizes()) / b))

    def with_estimation(self, **changes: Any) -> MappingScenario:
        """The same scenario with other estimation options (validated again; the layout is built again only
        when the pooling weights change)."""
        est = replace(self.estimation, **changes)
        if est.weights != self.estimation.weights:
            return replace(self, estimation=est)
        new = copy.copy(self)
        object.__setattr__(new, "estimation", est)
        _validate(new)
        return new

    def to_dict(self) -> dict[str, Any]:
        """The scenario in the YAML schema (with a source: its resolved path, and only the keys that apply)."""
        out: dict[str, Any] = {"dmsmd_mapping": FORMAT_VERSION, "name": self.name}
        recorded = self.source is not None
        if recorded:
            src = self.source
            out["source"] = {"format": src.format, "path": src.resolved, "max_pose_jump": src.max_pose_jump,
                             **({"sha256": src.sha256} if src.sha256 else {}),
                             **({"fov_deg": src.fov_deg} if src.fov_deg is not None else {}),
                             **({"resolution_deg": src.resolution_deg} if src.resolution_deg is not None else {})}
        else:
            f = self.floor
            floor: dict[str, Any] = {"kind": f.kind, "width": f.width, "height": f.height}
            if f.kind == "walls":
                floor["walls"] = [list(w) for w in f.walls]
            elif f.kind == "corridor":
                floor.update(corridor=f.corridor.tolist(), seed=f.seed, office_depth=f.office_depth,
                             corridor_width=f.corridor_width, door_width=f.door_width, room_width=list(f.room_width))
            else:
                floor.update(seed=f.seed, office_depth=f.office_depth, corridor_width=f.corridor_width,
                             door_width=f.door_width, room_width=list(f.room_width),
                             core_room_width=list(f.core_room_width))
            out["floor"] = floor
        r = self.robots
        robots: dict[str, Any] = {"count": r.count}
        if recorded:
            robots["overlap_scans"] = r.overlap_scans
        elif r.waypoints is not None:
            robots["waypoints"] = [w.tolist() for w in r.waypoints]
        else:
            robots.update(seed=r.seed, overlap=r.overlap, room_margin=r.room_margin)
        li = self.lidar
        lidar: dict[str, Any] = {} if recorded else {
            "beams": li.beams, "fov_deg": math.degrees(li.fov), "range_max": li.range_max,
            "range_noise": li.range_noise}
        lidar.update(range_min=li.range_min, free_per_beam=li.free_per_beam, free_margin=li.free_margin,
                     no_return=li.no_return)
        if li.no_return_range is not None:
            lidar["no_return_range"] = li.no_return_range
        fe = self.features
        feats: dict[str, Any] = {"gamma1": fe.gamma1, "gamma2": fe.gamma2, "threshold": fe.threshold,
                                 "cutoff": fe.cutoff, "hold": fe.hold, "hold_min_points": fe.hold_min_points}
        if fe.points is not None:
            feats["points"] = fe.points.tolist()
        elif fe.spacing is not None:
            feats["spacing"] = fe.spacing
        else:
            feats["grid"] = list(fe.grid)
        d = asdict(self.data)
        for key in (_RECORDED_ONLY_DATA if not recorded else _GENERATED_ONLY_DATA):
            d.pop(key)
        e = self.estimation
        est: dict[str, Any] = {"passes": e.passes} if e.passes is not None else {"steps": e.steps}
        est.update(batch_size=e.batch_size, xi=e.xi, likelihood_scale=e.likelihood_scale, weights=e.weights,
                   prior={"information": e.prior_information}, step_size=e.step_size.to_dict(),
                   unknown_mass=e.unknown_mass, eval_every=e.eval_every)
        out.update(robots=robots, lidar=lidar, features=feats, data=d, estimation=est)
        return out


def _validate(s: MappingScenario) -> None:
    """Types and bounds of every option (the YAML reader checked the shapes already)."""
    f = s.floor
    if f.kind not in FLOOR_KINDS:
        raise ScenarioError(f"floor.kind must be one of {', '.join(FLOOR_KINDS)}, got {f.kind!r}")
    if f.kind == "corridor":
        if f.corridor is None:
            raise ScenarioError("floor.corridor is required for floor.kind 'corridor'")
        _off_map(f.corridor, f.width, f.height, "floor.corridor")
    elif f.corridor is not None:
        raise ScenarioError("floor.corridor applies to floor.kind 'corridor' only")
    _num(f.width, "floor.width", 1.0, limits.MAX_FLOOR_SIZE)
    _num(f.height, "floor.height", 1.0, limits.MAX_FLOOR_SIZE)
    if f.kind == "walls":
        if f.walls is None:
            raise ScenarioError("floor.walls is required for floor.kind 'walls'")
        ends = np.asarray(f.walls, dtype=float).reshape(-1, 2)
        _off_map(ends, f.width, f.height, "floor.walls (end points)")
    r = s.robots
    _count(r.count, "robots.count", 2, limits.MAX_MAP_ROBOTS)
    if r.waypoints is not None:
        if len(r.waypoints) != r.count:
            raise ScenarioError(f"robots.waypoints: need one polyline per robot ({r.count}), got {len(r.waypoints)}")
        for k, w in enumerate(r.waypoints):
            _off_map(w, f.width, f.height, f"robots.waypoints[{k}]")
    elif f.kind == "walls" and s.source is None:
        raise ScenarioError("robots.waypoints is required for floor.kind 'walls' (no corridor to plan on)")
    _count(r.overlap_scans, "robots.overlap_scans", 0, limits.MAX_LOG_SCANS)
    src = s.source
    if src is not None:
        if src.format not in SOURCE_FORMATS:
            raise ScenarioError(f"source.format must be one of {', '.join(SOURCE_FORMATS)}, got {src.format!r}")
        _num(src.max_pose_jump, "source.max_pose_jump", 0.0, limits.MAX_FLOOR_SIZE, open_lo=True)
        for key in ("fov_deg", "resolution_deg"):
            if getattr(src, key) is not None:
                _num(getattr(src, key), f"source.{key}", 0.0, 360.0, open_lo=True)
        if src.sha256 is not None and not (isinstance(src.sha256, str) and len(src.sha256) == 64
                                           and all(c in "0123456789abcdef" for c in src.sha256)):
            raise ScenarioError(f"source.sha256 must be 64 lower-case hex digits, got {src.sha256!r:.80}")
    _num(r.overlap, "robots.overlap", 0.0, limits.MAX_FLOOR_SIZE)
    _num(r.room_margin, "robots.room_margin", 0.0, 10.0, open_lo=True)
    fe = s.features
    if fe.points is not None:
        _off_map(fe.points, f.width, f.height, "features.points")
    elif fe.grid is not None and fe.grid[0] * fe.grid[1] > limits.MAX_MAP_FEATURES:
        raise ScenarioError(f"features.grid: {fe.grid[0] * fe.grid[1]:,} features; at most "
                            f"{limits.MAX_MAP_FEATURES:,} are accepted")
    for key, lo, hi in (("gamma1", *limits.KERNEL_GAMMA), ("gamma2", *limits.KERNEL_GAMMA)):
        v = getattr(fe, key)
        if isinstance(v, (int, float)) and not isinstance(v, bool) and math.isfinite(v) and v <= 0:
            raise ScenarioError(f"features.{key} must be positive, got {v!r}")
        _num(v, f"features.{key}", lo, hi)
    _num(fe.threshold, "features.threshold", 0.0, limits.MAX_FLOOR_SIZE, open_lo=True)
    _num(fe.cutoff, "features.cutoff", 0.0, 0.5)
    if fe.spacing is not None:
        _num(fe.spacing, "features.spacing", 1e-3, limits.MAX_FLOOR_SIZE)
        if src is None and (f.width / fe.spacing) * (f.height / fe.spacing) > limits.MAX_MAP_FEATURES:
            raise ScenarioError(f"features.spacing: a {fe.spacing:g} m grid over the floor has more than "
                                f"{limits.MAX_MAP_FEATURES:,} features")
    if fe.hold not in HOLDS:
        raise ScenarioError(f"features.hold must be one of {', '.join(HOLDS)}, got {fe.hold!r}")
    _count(fe.hold_min_points, "features.hold_min_points", 1, limits.MAX_ROBOT_POINTS)
    d = s.data
    _count(d.seed, "data.seed", 0, 2**63 - 1)
    _num(d.scan_spacing, "data.scan_spacing", 1e-3, limits.MAX_FLOOR_SIZE)
    _num(d.verification_fraction, "data.verification_fraction", 0.0, 1.0, open_lo=True)
    _count(d.max_training_points, "data.max_training_points", 1, limits.MAX_ROBOT_POINTS)
    if d.order not in ORDERS:
        raise ScenarioError(f"data.order must be one of {', '.join(ORDERS)}, got {d.order!r}")
    _num(d.gap_radius, "data.gap_radius", 0.0, limits.MAX_FLOOR_SIZE)
    _num(d.observed_radius, "data.observed_radius", 0.0, limits.MAX_FLOOR_SIZE, open_lo=True)
    _num(d.edge_min_mass, "data.edge_min_mass", 0.0, 1.0)
    _count(d.holdout_every, "data.holdout_every", 2, limits.MAX_LOG_SCANS)
    e = s.estimation
    _count(e.steps, "estimation.steps", 0, limits.MAX_MAP_STEPS)
    if e.passes is not None:
        if src is None:
            raise ScenarioError("estimation.passes needs a data source (give estimation.steps)")
        _num(e.passes, "estimation.passes", 0.0, 1000.0, open_lo=True)
    _count(e.batch_size, "estimation.batch_size", 1, limits.MAX_BATCH)
    try:
        resolve_xi(e.xi)
    except ValueError as exc:
        raise ScenarioError(f"estimation.{exc}") from None
    if e.likelihood_scale not in LIKELIHOOD_SCALES:
        raise ScenarioError(f"estimation.likelihood_scale must be one of {', '.join(LIKELIHOOD_SCALES)}, "
                            f"got {e.likelihood_scale!r}")
    if e.weights not in WEIGHT_METHODS:
        raise ScenarioError(f"estimation.weights must be one of {', '.join(WEIGHT_METHODS)}, got {e.weights!r}")
    _num(e.prior_information, "estimation.prior.information", *limits.WEIGHT_PRIOR_INFORMATION)
    if not isinstance(e.step_size, StepSize):
        raise ScenarioError("estimation.step_size must be a StepSize")
    _num(e.unknown_mass, "estimation.unknown_mass", 0.0, 1.0)
    _count(e.eval_every, "estimation.eval_every", 1, limits.MAX_MAP_STEPS)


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


def _check_sizes(s: MappingScenario) -> None:
    """The featurized data of the scenario fits the documented limits."""
    if s.recording is None:
        total = _check_generated(s.layout.floor, s.layout.trajectories, s.lidar, s.data)
    else:
        sizes = s.stream_sizes()
        big = int(np.argmax(sizes))
        if sizes[big] > limits.MAX_ROBOT_POINTS:
            raise ScenarioError(f"robots.count: robot {big}'s stream holds {sizes[big]:,} points; at most "
                                f"{limits.MAX_ROBOT_POINTS:,} are accepted (use more robots)")
        total = sum(sizes)
    # featurized entries: points x (kernels within the cutoff radius + bias), for a robot's model and the full one
    fs = s.layout.features
    r = fs.kernel.radius
    per_point = fs.n_weights if math.isinf(r) else 1 + max(1, int(np.max(fs.everything._tree.query_ball_point(
        fs.points, r, return_length=True))))
    if 2 * total * per_point > limits.MAX_FEATURIZED:
        raise ScenarioError(f"features.cutoff: featurizing {total:,} points with up to {per_point:,} kernels each "
                            f"exceeds {limits.MAX_FEATURIZED:,} entries (raise the cutoff or use fewer points)")


# ---------------------------------------------------------------------------
# YAML

_TOP = {"dmsmd_mapping", "name", "source", "floor", "robots", "lidar", "features", "data", "estimation"}
_SOURCE = {"format", "path", "sha256", "max_pose_jump", "fov_deg", "resolution_deg"}
_FLOOR = {"kind", "width", "height", "seed", "office_depth", "corridor_width", "door_width", "room_width",
          "core_room_width", "walls", "corridor"}
_ROBOTS = {"count", "seed", "overlap", "room_margin", "waypoints", "overlap_scans"}
_LIDAR = {"beams", "fov_deg", "range_min", "range_max", "range_noise", "free_per_beam", "free_margin", "no_return",
          "no_return_range"}
_FEATURES = {"grid", "points", "spacing", "gamma1", "gamma2", "threshold", "cutoff", "hold", "hold_min_points"}
_DATA = set(DataSpec.__dataclass_fields__)
_EST = {"steps", "passes", "batch_size", "xi", "likelihood_scale", "weights", "prior", "step_size", "unknown_mass",
        "eval_every"}
#: keys that apply only to a generated floor, or only to a recorded log (a key of the other kind is an error)
_GENERATED_ONLY = {"robots": {"seed", "overlap", "room_margin", "waypoints"},
                   "lidar": {"beams", "fov_deg", "range_max", "range_noise"},
                   "features": {"grid", "points"},
                   "data": {"scan_spacing", "verification_fraction", "max_training_points", "gap_radius"}}
_RECORDED_ONLY = {"robots": {"overlap_scans"}, "data": {"holdout_every"}, "estimation": {"passes"}}
_GENERATED_ONLY_DATA = tuple(sorted(_GENERATED_ONLY["data"]))
_RECORDED_ONLY_DATA = tuple(sorted(_RECORDED_ONLY["data"]))
_PRIOR = {"information"}
_STEP = {"kind", "a", "t0", "kappa"}


def _section(data: Mapping[str, Any], key: str, allowed: set[str]) -> dict[str, Any]:
    sec = data.get(key, {})
    if sec is None:
        sec = {}
    check_keys(sec, allowed, key)
    return dict(sec)


def _pair(value: Any, key: str) -> tuple[float, float]:
    if not (isinstance(value, list) and len(value) == 2):
        raise ScenarioError(f"{key} must be [min, max], got {value!r:.60}")
    return (_num(value[0], f"{key}[0]", 0.0, limits.MAX_FLOOR_SIZE),
            _num(value[1], f"{key}[1]", 0.0, limits.MAX_FLOOR_SIZE))


def _plain_numbers(sec: dict[str, Any], where: str, ints: set[str], strings: set[str]) -> dict[str, Any]:
    """Check the scalar options of a section: numbers, integers or strings as declared."""
    out: dict[str, Any] = {}
    for k, v in sec.items():
        key = f"{where}.{k}"
        if k in ints:
            out[k] = integer(v, key)
        elif k in strings:
            if not isinstance(v, str):
                raise ScenarioError(f"{key} must be a string, got {v!r:.60}")
            out[k] = v
        else:
            out[k] = _num(v, key)
    return out


def _kind_keys(data: Mapping[str, Any], recorded: bool) -> None:
    """A key of the other kind of scenario (generated floor / recorded log) is an error naming it."""
    if recorded and data.get("floor") is not None:
        raise ScenarioError("floor: not used with a data source (the floor is the area the log's scans cover)")
    wrong = _GENERATED_ONLY if recorded else _RECORDED_ONLY
    for sec, keys in wrong.items():
        given = data.get(sec)
        if isinstance(given, Mapping):
            bad = sorted(keys & set(map(str, given)))
            if bad:
                why = "is not used with a data source" if recorded else "needs a data source (a source section)"
                raise ScenarioError(f"{sec}.{bad[0]} {why}")


def _source_spec(sec: dict[str, Any], base_dir: Path | None, data_dir: str | Path | None) -> SourceSpec:
    kw = _plain_numbers(sec, "source", set(), {"format", "path", "sha256"})
    path = kw.pop("path", None)
    if not isinstance(path, str) or not path or len(path) > 4096 or "\0" in path:
        raise ScenarioError("source.path must name the log file (a path relative to the scenario file, or absolute)")
    p = Path(path).expanduser()
    if not p.is_absolute():
        root = data_dir if data_dir is not None else os.environ.get(DATA_DIR_ENV) or None
        p = (Path(root) if root is not None else (base_dir or Path.cwd())) / p
    return SourceSpec(path=path, resolved=str(p.resolve()), **kw)


def mapping_scenario_from_dict(data: Any, base_dir: str | Path | None = None,
                               data_dir: str | Path | None = None) -> MappingScenario:
    """Build and validate a mapping scenario from the YAML schema (module docstring).

    A relative ``source.path`` is resolved against ``data_dir``, else the environment variable
    :data:`DATA_DIR_ENV` when it is set, else ``base_dir`` (the scenario file's directory), else the
    working directory."""
    if data is None:
        raise ScenarioError("mapping scenario is empty")
    check_keys(data, _TOP, "")
    source = None
    if data.get("source") is not None:
        source = _source_spec(_section(data, "source", _SOURCE), Path(base_dir) if base_dir is not None else None,
                              data_dir)
    _kind_keys(data, source is not None)
    version = data.get("dmsmd_mapping", FORMAT_VERSION)
    if version != FORMAT_VERSION:
        raise ScenarioError(f"dmsmd_mapping: unsupported format version {version!r} (this is {FORMAT_VERSION})")
    name = data.get("name", "mapping")
    if not isinstance(name, str) or not name or len(name) > 100:
        raise ScenarioError(f"name must be a non-empty string of at most 100 characters, got {name!r:.60}")
    # floor
    fl = _section(data, "floor", _FLOOR)
    walls = fl.pop("walls", None)
    corridor = fl.pop("corridor", None)
    rw = fl.pop("room_width", None)
    cw = fl.pop("core_room_width", None)
    fkw = _plain_numbers(fl, "floor", {"seed"}, {"kind"})
    if rw is not None:
        fkw["room_width"] = _pair(rw, "floor.room_width")
    if cw is not None:
        fkw["core_room_width"] = _pair(cw, "floor.core_room_width")
    if walls is not None:
        if not isinstance(walls, list) or not walls or len(walls) > limits.MAX_WALLS:
            raise ScenarioError(f"floor.walls must be a list of 1..{limits.MAX_WALLS:,} segments [x1, y1, x2, y2]")
        for k, w in enumerate(walls):
            if not (isinstance(w, list) and len(w) == 4 and all(
                    isinstance(c, (int, float)) and not isinstance(c, bool) and math.isfinite(c) for c in w)):
                raise ScenarioError(f"floor.walls[{k}] must be a segment [x1, y1, x2, y2] of finite numbers")
        fkw["walls"] = tuple(tuple(float(c) for c in w) for w in walls)
    if corridor is not None:
        fkw["corridor"] = _points(corridor, "floor.corridor", limits.MAX_WAYPOINTS)
    floor = FloorSpec(**fkw)
    # robots
    ro = _section(data, "robots", _ROBOTS)
    wps = ro.pop("waypoints", None)
    rkw = _plain_numbers(ro, "robots", {"count", "seed", "overlap_scans"}, set())
    if wps is not None:
        if not isinstance(wps, list) or len(wps) > limits.MAX_MAP_ROBOTS:
            raise ScenarioError(f"robots.waypoints must be a list of at most {limits.MAX_MAP_ROBOTS} polylines")
        rkw["waypoints"] = tuple(_points(w, f"robots.waypoints[{k}]", limits.MAX_WAYPOINTS)
                                 for k, w in enumerate(wps))
        rkw.setdefault("count", len(wps))
    robots = RobotSpec(**rkw)
    # lidar
    li = _plain_numbers(_section(data, "lidar", _LIDAR), "lidar", {"beams", "free_per_beam"}, {"no_return"})
    if "no_return_range" in li:
        li["no_return_range"] = _num(li["no_return_range"], "lidar.no_return_range", 0.0, limits.MAX_RANGE,
                                     open_lo=True)
    if "fov_deg" in li:
        li["fov"] = math.radians(_num(li.pop("fov_deg"), "lidar.fov_deg", 0.0, 360.0, open_lo=True))
    try:
        lidar = LidarConfig(**li)
    except ScanError as exc:
        raise ScenarioError(str(exc)) from None
    # features
    fe = _section(data, "features", _FEATURES)
    grid = fe.pop("grid", None)
    pts = fe.pop("points", None)
    fkw2: dict[str, Any] = _plain_numbers(fe, "features", {"hold_min_points"}, {"hold"})
    if sum(v is not None for v in (grid, pts, fkw2.get("spacing"))) > 1:
        raise ScenarioError("features: give one of grid, points and spacing")
    if "spacing" in fkw2:
        fkw2["grid"] = None
    if pts is not None:
        fkw2["points"] = _points(pts, "features.points", limits.MAX_MAP_FEATURES)
        fkw2["grid"] = None
    elif grid is not None:
        if not (isinstance(grid, list) and len(grid) == 2):
            raise ScenarioError(f"features.grid must be [nx, ny], got {grid!r:.60}")
        fkw2["grid"] = (_count(grid[0], "features.grid[0]", 1, limits.MAX_MAP_FEATURES),
                        _count(grid[1], "features.grid[1]", 1, limits.MAX_MAP_FEATURES))
    features = FeatureSpec(**fkw2)
    # data
    dkw = _plain_numbers(_section(data, "data", _DATA), "data", {"seed", "max_training_points", "holdout_every"},
                         {"order"})
    if source is not None:
        dkw.setdefault("order", "trajectory")  # a recorded robot streams its scans in time order
        dkw["gap_radius"] = 0.0
    data_spec = DataSpec(**dkw)
    # estimation
    es = _section(data, "estimation", _EST)
    prior = es.pop("prior", None)
    step = es.pop("step_size", None)
    xi = es.pop("xi", None)
    ekw: dict[str, Any] = _plain_numbers(es, "estimation", {"steps", "batch_size", "eval_every"},
                                         {"likelihood_scale", "weights"})
    if xi is not None:
        if isinstance(xi, str) and xi not in XI_CHOICES:
            raise ScenarioError(f"estimation.xi must be one of {', '.join(XI_CHOICES)} or a number, got {xi!r}")
        ekw["xi"] = xi if isinstance(xi, str) else _num(xi, "estimation.xi", 0.0, 2.0, open_lo=True)
    if prior is not None:
        check_keys(prior, _PRIOR, "estimation.prior")
        if "information" in prior:
            ekw["prior_information"] = _num(prior["information"], "estimation.prior.information",
                                            *limits.WEIGHT_PRIOR_INFORMATION)
    if step is not None:
        check_keys(step, _STEP, "estimation.step_size")
        try:
            ekw["step_size"] = StepSize(**{k: (v if k == "kind" else _num(v, f"estimation.step_size.{k}"))
                                           for k, v in step.items()})
        except (TypeError, ValueError) as exc:
            raise ScenarioError(f"estimation.{exc}" if str(exc).startswith("step_size") else str(exc)) from None
    if source is not None and "steps" in ekw and "passes" in ekw:
        raise ScenarioError("estimation: give steps or passes, not both")
    if source is not None and "steps" not in ekw:
        ekw.setdefault("passes", 1.0)
    estimation = EstimationSpec(**ekw)
    try:
        return MappingScenario(name, floor, robots, lidar, features, data_spec, estimation, source)
    except (FloorPlanError, TrajectoryError, FeatureError, ScanError) as exc:
        raise ScenarioError(str(exc)) from None


def load_mapping_scenario(path: str | Path, data_dir: str | Path | None = None) -> MappingScenario:
    """Read and validate a mapping scenario file (through the package's guarded YAML loader); a relative
    ``source.path`` is resolved as :func:`mapping_scenario_from_dict` says, the file's directory as the base."""
    p = Path(path)
    try:
        data = yamlio.load_file(p, f"mapping scenario file {str(p)!r}")
    except yamlio.YamlError as exc:
        raise ScenarioError(str(exc)) from None
    if data is None:
        raise ScenarioError(f"mapping scenario file {str(p)!r} is empty")
    return mapping_scenario_from_dict(data, p.resolve().parent, data_dir)


def mapping_scenario_from_yaml(text: str | bytes, what: str = "mapping scenario") -> MappingScenario:
    try:
        data = yamlio.loads(text, what)
    except yamlio.YamlError as exc:
        raise ScenarioError(str(exc)) from None
    return mapping_scenario_from_dict(data)


def dump_mapping_scenario(s: MappingScenario) -> str:
    return yaml.safe_dump(s.to_dict(), sort_keys=False, default_flow_style=None)
