"""The mapping scenario: its sections, the layout built from them, and the validation of every option.

A :class:`MappingScenario` is immutable and validated on construction; every error is a
:class:`~dmsmd_ros.core.scenario.ScenarioError` whose message names the key, and nothing is built from
a scenario that fails.  Its sections are :mod:`.scenario_sections`, its layout :mod:`.layout`, its YAML
schema :mod:`.scenario_yaml` (docs/mapping.md).
"""

from __future__ import annotations

import copy
import math
from dataclasses import asdict, dataclass, field, replace
from typing import Any

import numpy as np

from ..core import limits
from ..core.likelihoods.bernoulli_sigmoid import resolve_xi
from ..core.scenario_checks import ScenarioError
from ..core.step_size import StepSize
from .layout import Layout, build_layout, recorded_layout
from .lidar import LidarConfig, ScanFields
from .recorded import Recording, make_recording
from .scenario_checks import _check_generated, _count, _num, _off_map
from .scenario_sections import (
    _GENERATED_ONLY_DATA,
    _RECORDED_ONLY_DATA,
    FLOOR_KINDS,
    FORMAT_VERSION,
    HOLDS,
    LIKELIHOOD_SCALES,
    ORDERS,
    SOURCE_FORMATS,
    WEIGHT_METHODS,
    DataSpec,
    EstimationSpec,
    FeatureSpec,
    FloorSpec,
    RobotSpec,
    SourceSpec,
)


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

