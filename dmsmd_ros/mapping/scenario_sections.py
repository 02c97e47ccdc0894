"""The sections of a mapping scenario: one frozen dataclass per YAML section (floor, robots, features,
data, source, estimation; the lidar section is :class:`~.lidar.LidarConfig`), each building its part,
and the names of the choices the sections allow.
"""

from __future__ import annotations

from dataclasses import dataclass, field
from functools import lru_cache
from pathlib import Path
from typing import Any

import numpy as np

from ..core import limits
from ..core.likelihoods.bernoulli_sigmoid import resolve_xi
from ..core.scenario_checks import ScenarioError
from ..core.step_size import StepSize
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
from .lidar import LabelledPoints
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
#: keys that apply only to a generated floor, or only to a recorded log (a key of the other kind is an error)
_GENERATED_ONLY = {"robots": {"seed", "overlap", "room_margin", "waypoints"},
                   "lidar": {"beams", "fov_deg", "range_max", "range_noise"},
                   "features": {"grid", "points"},
                   "data": {"scan_spacing", "verification_fraction", "max_training_points", "gap_radius"}}
_RECORDED_ONLY = {"robots": {"overlap_scans"}, "data": {"holdout_every"}, "estimation": {"passes"}}
_GENERATED_ONLY_DATA = tuple(sorted(_GENERATED_ONLY["data"]))
_RECORDED_ONLY_DATA = tuple(sorted(_RECORDED_ONLY["data"]))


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
    """Options of the estimators (docs/mapping.md); ``passes`` (a data source only): run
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
