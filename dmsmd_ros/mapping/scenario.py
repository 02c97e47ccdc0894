"""The YAML mapping scenario: schema, validation, and the layout every robot shares.

A :class:`MappingScenario` is immutable and validated on construction; every error is a
:class:`~dmsmd_ros.core.scenario.ScenarioError` whose message names the key, and nothing
is built from a file that fails.  The schema (README, "Distributed mapping")::

    dmsmd_mapping: 1
    name: office7
    floor: {kind: office, width: 32, height: 20, seed: 1, office_depth: 4, corridor_width: 2,
            door_width: 1, room_width: [3, 4.5], core_room_width: [3.5, 6]}
           # or {kind: walls, width: W, height: H, walls: [[x1, y1, x2, y2], ...]}
    robots: {count: 7, seed: 5, overlap: 2.0, room_margin: 0.7}
           # or {count: n, waypoints: [[[x, y], ...], ...]}   one polyline per robot
    lidar: {beams: 180, fov_deg: 360, range_min: 0.1, range_max: 8, range_noise: 0.02,
            free_per_beam: 1, free_margin: 0.3, no_return: free}
    features: {grid: [40, 25], gamma1: 1, gamma2: 3, threshold: 1.75, cutoff: 1.0e-6}
           # or points: [[x, y], ...] instead of grid
    data: {seed: 0, scan_spacing: 0.22, verification_fraction: 0.036, max_training_points: 100000,
           order: shuffled, gap_radius: 2.5, observed_radius: 0.3, edge_min_mass: 0.05}
    estimation: {steps: 100000, batch_size: 10, xi: sqrt_pi_8, likelihood_scale: holders,
                 weights: metropolis, prior: {information: 0.1}, step_size: {kind: constant, a: 1},
                 unknown_mass: 0.5, eval_every: 2000}

The :class:`Layout` — floor plan, trajectories, feature points, the weights each robot
holds (the kernels within ``features.threshold`` of its trajectory, and the bias), the
sharing graph (robots that share a kernel are neighbours), its pooling weights and the
marginal-consensus check — is built at load time, so a threshold that leaves a robot
without features or a disconnected sharing graph is an error of the file.  The data
(LiDAR streams, verification sets, gap discs) are built by :mod:`.data`.
"""

from __future__ import annotations

import math
from collections.abc import Mapping
from dataclasses import asdict, dataclass, field, replace
from functools import cached_property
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
from .features import FeatureError, FeatureSet, Kernel, grid_points, select_by_threshold
from .floorplan import FloorPlan, FloorPlanError, office_floor, walls_floor
from .lidar import LidarConfig, ScanError
from .trajectories import Trajectory, TrajectoryError, office_trajectories

FORMAT_VERSION = 1
LIKELIHOOD_SCALES = ("holders", "robots", "one")
WEIGHT_METHODS = ("metropolis", "sinkhorn")
ORDERS = ("shuffled", "trajectory")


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

    def build(self) -> FloorPlan:
        if self.kind == "walls":
            return walls_floor(self.width, self.height, np.asarray(self.walls, dtype=float))
        try:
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

    def build(self, floor: FloorPlan) -> tuple[Trajectory, ...]:
        if self.waypoints is not None:
            return tuple(Trajectory(k, w) for k, w in enumerate(self.waypoints))
        try:
            return office_trajectories(floor, self.count, seed=self.seed, overlap=self.overlap,
                                       room_margin=self.room_margin)
        except TrajectoryError as exc:
            raise ScenarioError(str(exc)) from None


@dataclass(frozen=True)
class FeatureSpec:
    grid: tuple[int, int] | None = (40, 25)
    points: np.ndarray | None = None
    gamma1: float = 1.0
    gamma2: float = 3.0
    threshold: float = 1.75
    cutoff: float = 1e-6

    def build(self, floor: FloorPlan) -> FeatureSet:
        pts = self.points if self.points is not None else grid_points(floor.width, floor.height, *self.grid)
        try:
            return FeatureSet(pts, Kernel(self.gamma1, self.gamma2, self.cutoff))
        except FeatureError as exc:
            raise ScenarioError(str(exc)) from None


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


@dataclass(frozen=True)
class EstimationSpec:
    """Options of the estimators (README, "Distributed mapping")."""

    steps: int = 100_000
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


def build_layout(floor: FloorSpec, robots: RobotSpec, features: FeatureSpec, weights: str) -> Layout:
    """Floor, trajectories, features, holdings, graph and weights; raises ScenarioError naming the key."""
    plan = floor.build()
    trajectories = robots.build(plan)
    fs = features.build(plan)
    holdings = []
    for k, t in enumerate(trajectories):
        ids = select_by_threshold(fs.points, t.waypoints, features.threshold)
        if not len(ids):
            raise ScenarioError(f"features.threshold: robot {k} holds no feature within {features.threshold:g} m "
                                f"of its trajectory (raise the threshold)")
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
                            f"feature with robots {parts[0]} (raise the threshold or robots.overlap)")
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

    def __post_init__(self) -> None:
        _validate(self)
        object.__setattr__(self, "layout", build_layout(self.floor, self.robots, self.features,
                                                        self.estimation.weights))
        _check_sizes(self)

    layout: Layout = field(init=False, repr=False)

    @property
    def n_robots(self) -> int:
        return self.layout.n_robots

    def with_estimation(self, **changes: Any) -> MappingScenario:
        """The same scenario with other estimation options (validated again)."""
        return replace(self, estimation=replace(self.estimation, **changes))

    def to_dict(self) -> dict[str, Any]:
        f = self.floor
        floor: dict[str, Any] = {"kind": f.kind, "width": f.width, "height": f.height}
        if f.kind == "walls":
            floor["walls"] = [list(w) for w in f.walls]
        else:
            floor.update(seed=f.seed, office_depth=f.office_depth, corridor_width=f.corridor_width,
                         door_width=f.door_width, room_width=list(f.room_width),
                         core_room_width=list(f.core_room_width))
        r = self.robots
        robots: dict[str, Any] = {"count": r.count}
        if r.waypoints is not None:
            robots["waypoints"] = [w.tolist() for w in r.waypoints]
        else:
            robots.update(seed=r.seed, overlap=r.overlap, room_margin=r.room_margin)
        li = self.lidar
        lidar = {"beams": li.beams, "fov_deg": math.degrees(li.fov), "range_min": li.range_min,
                 "range_max": li.range_max, "range_noise": li.range_noise, "free_per_beam": li.free_per_beam,
                 "free_margin": li.free_margin, "no_return": li.no_return}
        fe = self.features
        feats: dict[str, Any] = {"gamma1": fe.gamma1, "gamma2": fe.gamma2, "threshold": fe.threshold,
                                 "cutoff": fe.cutoff}
        if fe.points is not None:
            feats["points"] = fe.points.tolist()
        else:
            feats["grid"] = list(fe.grid)
        e = self.estimation
        est = {"steps": e.steps, "batch_size": e.batch_size, "xi": e.xi, "likelihood_scale": e.likelihood_scale,
               "weights": e.weights, "prior": {"information": e.prior_information},
               "step_size": e.step_size.to_dict(), "unknown_mass": e.unknown_mass, "eval_every": e.eval_every}
        return {"dmsmd_mapping": FORMAT_VERSION, "name": self.name, "floor": floor, "robots": robots,
                "lidar": lidar, "features": feats, "data": asdict(self.data), "estimation": est}


def _validate(s: MappingScenario) -> None:
    """Types and bounds of every option (the YAML reader checked the shapes already)."""
    f = s.floor
    if f.kind not in ("office", "walls"):
        raise ScenarioError(f"floor.kind must be 'office' or 'walls', got {f.kind!r}")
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
    elif f.kind == "walls":
        raise ScenarioError("robots.waypoints is required for floor.kind 'walls' (no corridor to plan on)")
    _num(r.overlap, "robots.overlap", 0.0, limits.MAX_FLOOR_SIZE)
    _num(r.room_margin, "robots.room_margin", 0.0, 10.0, open_lo=True)
    fe = s.features
    if fe.points is not None:
        _off_map(fe.points, f.width, f.height, "features.points")
    elif fe.grid[0] * fe.grid[1] > limits.MAX_MAP_FEATURES:
        raise ScenarioError(f"features.grid: {fe.grid[0] * fe.grid[1]:,} features; at most "
                            f"{limits.MAX_MAP_FEATURES:,} are accepted")
    for key, lo, hi in (("gamma1", *limits.KERNEL_GAMMA), ("gamma2", *limits.KERNEL_GAMMA)):
        v = getattr(fe, key)
        if isinstance(v, (int, float)) and not isinstance(v, bool) and math.isfinite(v) and v <= 0:
            raise ScenarioError(f"features.{key} must be positive, got {v!r}")
        _num(v, f"features.{key}", lo, hi)
    _num(fe.threshold, "features.threshold", 0.0, limits.MAX_FLOOR_SIZE, open_lo=True)
    _num(fe.cutoff, "features.cutoff", 0.0, 0.5)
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
    e = s.estimation
    _count(e.steps, "estimation.steps", 0, limits.MAX_MAP_STEPS)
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


def _check_sizes(s: MappingScenario) -> None:
    """The data the scenario asks for fits the documented limits (before any LiDAR scan is cast)."""
    per_scan = s.lidar.points_per_scan
    total = 0
    for t in s.layout.trajectories:
        if len(t.waypoints) > limits.MAX_WAYPOINTS:
            raise ScenarioError(f"robots.waypoints[{t.robot}]: {len(t.waypoints):,} waypoints; at most "
                                f"{limits.MAX_WAYPOINTS:,} are accepted")
        scans = math.ceil(t.length / s.data.scan_spacing) + 1
        points = scans * per_scan
        if points > 4 * limits.MAX_ROBOT_POINTS:
            raise ScenarioError(f"data.scan_spacing: robot {t.robot}'s {scans:,} scans would give up to "
                                f"{points:,} points; at most {4 * limits.MAX_ROBOT_POINTS:,} are generated "
                                f"(use a larger spacing or fewer beams)")
        total += min(points, s.data.max_training_points)
    if total > limits.MAX_MAP_POINTS:
        raise ScenarioError(f"data.max_training_points: {total:,} training points in all; at most "
                            f"{limits.MAX_MAP_POINTS:,} are accepted")
    if len(s.layout.floor.walls) > limits.MAX_WALLS:
        raise ScenarioError(f"floor.walls: {len(s.layout.floor.walls):,} walls; at most {limits.MAX_WALLS:,}")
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

_TOP = {"dmsmd_mapping", "name", "floor", "robots", "lidar", "features", "data", "estimation"}
_FLOOR = {"kind", "width", "height", "seed", "office_depth", "corridor_width", "door_width", "room_width",
          "core_room_width", "walls"}
_ROBOTS = {"count", "seed", "overlap", "room_margin", "waypoints"}
_LIDAR = {"beams", "fov_deg", "range_min", "range_max", "range_noise", "free_per_beam", "free_margin", "no_return"}
_FEATURES = {"grid", "points", "gamma1", "gamma2", "threshold", "cutoff"}
_DATA = set(DataSpec.__dataclass_fields__)
_EST = {"steps", "batch_size", "xi", "likelihood_scale", "weights", "prior", "step_size", "unknown_mass",
        "eval_every"}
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


def mapping_scenario_from_dict(data: Any) -> MappingScenario:
    """Build and validate a mapping scenario from the YAML schema (module docstring)."""
    if data is None:
        raise ScenarioError("mapping scenario is empty")
    check_keys(data, _TOP, "")
    version = data.get("dmsmd_mapping", FORMAT_VERSION)
    if version != FORMAT_VERSION:
        raise ScenarioError(f"dmsmd_mapping: unsupported format version {version!r} (this is {FORMAT_VERSION})")
    name = data.get("name", "mapping")
    if not isinstance(name, str) or not name or len(name) > 100:
        raise ScenarioError(f"name must be a non-empty string of at most 100 characters, got {name!r:.60}")
    # floor
    fl = _section(data, "floor", _FLOOR)
    walls = fl.pop("walls", None)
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
    floor = FloorSpec(**fkw)
    # robots
    ro = _section(data, "robots", _ROBOTS)
    wps = ro.pop("waypoints", None)
    rkw = _plain_numbers(ro, "robots", {"count", "seed"}, set())
    if wps is not None:
        if not isinstance(wps, list) or len(wps) > limits.MAX_MAP_ROBOTS:
            raise ScenarioError(f"robots.waypoints must be a list of at most {limits.MAX_MAP_ROBOTS} polylines")
        rkw["waypoints"] = tuple(_points(w, f"robots.waypoints[{k}]", limits.MAX_WAYPOINTS)
                                 for k, w in enumerate(wps))
        rkw.setdefault("count", len(wps))
    robots = RobotSpec(**rkw)
    # lidar
    li = _plain_numbers(_section(data, "lidar", _LIDAR), "lidar", {"beams", "free_per_beam"}, {"no_return"})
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
    fkw2: dict[str, Any] = _plain_numbers(fe, "features", set(), set())
    if grid is not None and pts is not None:
        raise ScenarioError("features: give either grid or points, not both")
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
    dkw = _plain_numbers(_section(data, "data", _DATA), "data", {"seed", "max_training_points"}, {"order"})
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
    estimation = EstimationSpec(**ekw)
    try:
        return MappingScenario(name, floor, robots, lidar, features, data_spec, estimation)
    except (FloorPlanError, TrajectoryError, FeatureError, ScanError) as exc:
        raise ScenarioError(str(exc)) from None


def load_mapping_scenario(path: str | Path) -> MappingScenario:
    """Read and validate a mapping scenario file (through the package's guarded YAML loader)."""
    p = Path(path)
    try:
        data = yamlio.load_file(p, f"mapping scenario file {str(p)!r}")
    except yamlio.YamlError as exc:
        raise ScenarioError(str(exc)) from None
    if data is None:
        raise ScenarioError(f"mapping scenario file {str(p)!r} is empty")
    return mapping_scenario_from_dict(data)


def mapping_scenario_from_yaml(text: str | bytes, what: str = "mapping scenario") -> MappingScenario:
    try:
        data = yamlio.loads(text, what)
    except yamlio.YamlError as exc:
        raise ScenarioError(str(exc)) from None
    return mapping_scenario_from_dict(data)


def dump_mapping_scenario(s: MappingScenario) -> str:
    return yaml.safe_dump(s.to_dict(), sort_keys=False, default_flow_style=None)
