"""The YAML schema of a mapping scenario: reading (every key and value checked before anything is
built) and writing.  The schema (docs/mapping.md)::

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
"""

from __future__ import annotations

import math
import os
from collections.abc import Mapping
from pathlib import Path
from typing import Any

import yaml

from ..core import limits, yamlio
from ..core.likelihoods.bernoulli_sigmoid import XI_CHOICES
from ..core.scenario_checks import ScenarioError, check_keys, integer
from ..core.step_size import StepSize
from .features import FeatureError
from .floorplan import FloorPlanError
from .lidar import LidarConfig, ScanError
from .scenario_checks import _count, _num, _points
from .scenario_model import MappingScenario
from .scenario_sections import (
    _GENERATED_ONLY,
    _RECORDED_ONLY,
    DATA_DIR_ENV,
    FORMAT_VERSION,
    DataSpec,
    EstimationSpec,
    FeatureSpec,
    FloorSpec,
    RobotSpec,
    SourceSpec,
)
from .trajectories import TrajectoryError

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
