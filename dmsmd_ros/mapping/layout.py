"""The layout every robot of a mapping scenario shares.

The :class:`Layout` — floor plan, trajectories, feature points, the weights each robot
holds (the kernels within ``features.threshold`` of its trajectory, or of its own LiDAR
points, and the bias), the sharing graph (robots that share a kernel are neighbours), its
pooling weights and the marginal-consensus check — is built at load time, so a threshold
that leaves a robot without features or a disconnected sharing graph is an error of the
file.  The data (LiDAR streams, verification sets, gap discs) are built by :mod:`.data`.
"""

from __future__ import annotations

from dataclasses import dataclass
from functools import cached_property

import networkx as nx
import numpy as np
import scipy.sparse as sp

from ..core import limits
from ..core.scenario_checks import ScenarioError, check_marginal_consensus
from ..core.weights import WeightsError, check_doubly_stochastic, metropolis_hastings, sinkhorn
from .features import FeatureSet, select_by_points, spaced_points
from .floorplan import FloorPlan
from .lidar import LabelledPoints, LidarConfig, scan_points, true_ranges
from .recorded import Recording
from .scenario_checks import _check_generated
from .scenario_sections import DataSpec, FeatureSpec, FloorSpec, RobotSpec
from .trajectories import Trajectory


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

