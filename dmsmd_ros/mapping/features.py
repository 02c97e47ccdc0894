"""RBF features: ``Phi_i(x) = [k_s(x)]_{s in X_i}`` and a bias, ``k_s(x) = gamma1 exp(-gamma2 ||x - x_s||^2)``.

The weights of the map are indexed by **global feature id**: ids ``0 .. M-1`` are the
kernels centred at the feature points ``x_s``, id ``M`` is the bias (the constant 1 of
the paper's ``Phi_i(x) = [1, k_{i_1}(x), ..., k_{i_f}(x)]``, held by every robot).
Robot i holds the kernels whose centres lie within ``threshold`` of its trajectory
(:func:`select_by_threshold`, ``features.hold: path``) or of its own labelled LiDAR points
(:func:`select_by_points`, ``features.hold: observed``), and the bias.

Featurization is sparse: a kernel below ``cutoff * gamma1`` (default 1e-6) is dropped,
i.e. only centres within ``r_c = sqrt(ln(1/cutoff) / gamma2)`` of ``x`` count; ``cutoff = 0``
keeps every kernel (exact).  :meth:`FeatureIndex.featurize` returns the nonzero
entries of every row as ``(cols, vals)`` of shape ``(P, K)`` — column positions into
the holder's id list, in increasing id order, padded with ``(0, 0.0)`` — the same
entries whether called on one scan or on a whole stream.

The **held kernel mass** of a robot at ``x`` is ``sum_{s held} k_s(x) / sum_{all s} k_s(x)``
(bias excluded): the share of the full model's kernel weight the robot's own model can
express there; where it is small the robot's prediction rests on kernels that belong
to other robots, and an occupancy map marks the cell unknown (:mod:`.metrics`).
"""

from __future__ import annotations

import math
from dataclasses import dataclass, field
from functools import cached_property

import numpy as np
from scipy.spatial import cKDTree

from .trajectories import polyline_distance


class FeatureError(ValueError):
    """Feature parameters or points that cannot be used; the message names the key."""


@dataclass(frozen=True)
class Kernel:
    """``k_s(x) = gamma1 exp(-gamma2 ||x - x_s||^2)``, dropped below ``cutoff * gamma1``."""

    gamma1: float = 1.0
    gamma2: float = 2.0
    cutoff: float = 1e-6

    def __post_init__(self) -> None:
        for key in ("gamma1", "gamma2"):
            v = getattr(self, key)
            if not (isinstance(v, (int, float)) and not isinstance(v, bool) and math.isfinite(v) and v > 0):
                raise FeatureError(f"features.{key} must be a positive finite number, got {v!r}")
        if not (isinstance(self.cutoff, (int, float)) and 0 <= self.cutoff < 1):
            raise FeatureError(f"features.cutoff must lie in [0, 1), got {self.cutoff!r}")

    @property
    def radius(self) -> float:
        """Distance beyond which a kernel is dropped (``inf`` for ``cutoff = 0``)."""
        return math.inf if self.cutoff == 0 else math.sqrt(math.log(1.0 / self.cutoff) / self.gamma2)

    def __call__(self, d2: np.ndarray) -> np.ndarray:
        return self.gamma1 * np.exp(-self.gamma2 * d2)


@dataclass(frozen=True, eq=False)
class Featurized:
    """Sparse rows of ``Phi``: ``cols`` (positions into the holder's ids) and ``vals``, both ``(P, K)``."""

    cols: np.ndarray
    vals: np.ndarray

    def __len__(self) -> int:
        return len(self.cols)

    def dense(self, width: int) -> np.ndarray:
        """``Phi`` as a dense ``(P, width)`` matrix (tests and the full-covariance algorithm)."""
        out = np.zeros((len(self.cols), width))
        np.add.at(out, (np.arange(len(self.cols))[:, None], self.cols), self.vals)
        return out


@dataclass(frozen=True, eq=False)
class FeatureSet:
    """The ``M`` feature points of a map (ids ``0..M-1``), the bias (id ``M``) and the kernel."""

    points: np.ndarray
    kernel: Kernel = field(default_factory=Kernel)

    def __post_init__(self) -> None:
        p = np.array(self.points, dtype=float).reshape(-1, 2)
        p.setflags(write=False)
        object.__setattr__(self, "points", p)

    @property
    def n_features(self) -> int:
        return len(self.points)

    @property
    def bias_id(self) -> int:
        return len(self.points)

    @property
    def n_weights(self) -> int:
        return len(self.points) + 1

    @property
    def all_ids(self) -> np.ndarray:
        return np.arange(self.n_weights)

    def index(self, ids: np.ndarray) -> FeatureIndex:
        """The featurizer of a model over the weights ``ids`` (sorted global ids, bias optional)."""
        return FeatureIndex(self, np.asarray(ids, dtype=np.int64))

    def values(self, xy: np.ndarray, ids: np.ndarray) -> np.ndarray:
        """Dense ``Phi`` ``(P, len(ids))`` without the cutoff — the definition, for tests."""
        xy = np.asarray(xy, dtype=float).reshape(-1, 2)
        ids = np.asarray(ids, dtype=np.int64)
        out = np.ones((len(xy), len(ids)))
        k = ids < self.bias_id
        d2 = np.sum((xy[:, None, :] - self.points[ids[k]][None, :, :]) ** 2, axis=2)
        out[:, k] = self.kernel.gamma1 * np.exp(-self.kernel.gamma2 * d2)
        return out

    @cached_property
    def everything(self) -> FeatureIndex:
        """The featurizer of the full model (every kernel and the bias)."""
        return self.index(self.all_ids)


@dataclass(frozen=True, eq=False)
class FeatureIndex:
    """Featurizer of one model: the weights ``ids`` (sorted global ids; the bias id may be among them)."""

    features: FeatureSet
    ids: np.ndarray

    def __post_init__(self) -> None:
        ids = np.array(self.ids, dtype=np.int64).reshape(-1)
        if len(ids) and (np.any(np.diff(ids) <= 0) or ids[0] < 0 or ids[-1] > self.features.bias_id):
            raise FeatureError("feature ids must be sorted, unique and within 0..M")
        ids.setflags(write=False)
        object.__setattr__(self, "ids", ids)

    @cached_property
    def _kernel_ids(self) -> np.ndarray:
        return self.ids[self.ids < self.features.bias_id]

    @property
    def has_bias(self) -> bool:
        return bool(len(self.ids)) and int(self.ids[-1]) == self.features.bias_id

    @cached_property
    def _tree(self) -> cKDTree:
        return cKDTree(self.features.points[self._kernel_ids])

    def _neighbours(self, xy: np.ndarray, ordered: bool = True) -> tuple[np.ndarray, np.ndarray]:
        """``(cols, d2)``: for each point the positions of the kernels within the cutoff radius (in
        increasing order when ``ordered``) and their squared distances; padded with ``(0, inf)``."""
        n_k = len(self._kernel_ids)
        if n_k == 0 or len(xy) == 0:
            return np.zeros((len(xy), 0), dtype=np.int64), np.zeros((len(xy), 0))
        r = self.features.kernel.radius
        if math.isinf(r):
            pts = self.features.points[self._kernel_ids]
            d2 = (xy[:, 0:1] - pts[None, :, 0]) ** 2 + (xy[:, 1:2] - pts[None, :, 1]) ** 2
            return np.broadcast_to(np.arange(n_k), d2.shape).copy(), d2
        k = int(np.max(self._tree.query_ball_point(xy, r, return_length=True)))
        if k == 0:
            return np.zeros((len(xy), 0), dtype=np.int64), np.zeros((len(xy), 0))
        dist, cols = self._tree.query(xy, k=k, distance_upper_bound=r)
        dist = np.asarray(dist, dtype=float).reshape(len(xy), k)
        cols = np.asarray(cols, dtype=np.int64).reshape(len(xy), k)
        if not ordered:
            return np.where(cols < n_k, cols, 0), dist * dist
        order = np.argsort(cols, axis=1, kind="stable")  # canonical: increasing id, misses (== n_k) last
        cols = np.take_along_axis(cols, order, axis=1)
        dist = np.take_along_axis(dist, order, axis=1)
        return np.where(cols < n_k, cols, 0), dist * dist

    def featurize(self, xy: np.ndarray) -> Featurized:
        """Sparse ``Phi`` of the points ``xy`` ``(P, 2)`` over this model's weights (module docstring)."""
        xy = np.asarray(xy, dtype=float).reshape(-1, 2)
        cols, d2 = self._neighbours(xy)
        vals = self.features.kernel(d2)  # exp(-inf) = 0 on the padding
        if self.has_bias:
            cols = np.concatenate([cols, np.full((len(xy), 1), len(self.ids) - 1, dtype=np.int64)], axis=1)
            vals = np.concatenate([vals, np.ones((len(xy), 1))], axis=1)
        return Featurized(np.ascontiguousarray(cols), np.ascontiguousarray(vals))

    def kernel_sum(self, xy: np.ndarray) -> np.ndarray:
        """``sum_{s in ids, s a kernel} k_s(x)`` for each point (same cutoff as :meth:`featurize`)."""
        xy = np.asarray(xy, dtype=float).reshape(-1, 2)
        _, d2 = self._neighbours(xy, ordered=False)
        return np.sum(self.features.kernel(d2), axis=1) if d2.size else np.zeros(len(xy))

    def held_mass(self, xy: np.ndarray) -> np.ndarray:
        """Held kernel mass ``sum_{held} k_s(x) / sum_{all} k_s(x)`` (NaN where no kernel reaches ``x``)."""
        own = self.kernel_sum(xy)
        total = self.features.everything.kernel_sum(xy)
        with np.errstate(invalid="ignore", divide="ignore"):
            return np.where(total > 0, own / np.where(total > 0, total, 1.0), np.nan)


def grid_points(width: float, height: float, nx: int, ny: int) -> np.ndarray:
    """``nx * ny`` feature points at the centres of a regular grid over ``[0, width] x [0, height]``."""
    xs = (np.arange(nx) + 0.5) * (width / nx)
    ys = (np.arange(ny) + 0.5) * (height / ny)
    gx, gy = np.meshgrid(xs, ys)
    return np.column_stack([gx.ravel(), gy.ravel()])


def spaced_points(origin: tuple[float, float], width: float, height: float, spacing: float) -> np.ndarray:
    """Feature points ``spacing`` apart at the centres of the cells of a grid over ``[x0, x0 + width] x
    [y0, y0 + height]`` (as many whole cells as fit, at least one)."""
    nx = max(1, int(width // spacing))
    ny = max(1, int(height // spacing))
    gx, gy = np.meshgrid(origin[0] + (np.arange(nx) + 0.5) * spacing, origin[1] + (np.arange(ny) + 0.5) * spacing)
    return np.column_stack([gx.ravel(), gy.ravel()])


def select_by_threshold(points: np.ndarray, waypoints: np.ndarray, threshold: float) -> np.ndarray:
    """Ids of the feature points within ``threshold`` of a trajectory (the paper's per-robot subsets)."""
    return np.flatnonzero(polyline_distance(points, waypoints) <= threshold).astype(np.int64)


def select_by_points(points: np.ndarray, observed: np.ndarray, threshold: float, min_points: int = 1) -> np.ndarray:
    """Ids of the feature points with at least ``min_points`` of the ``observed`` points ``(P, 2)`` (a
    robot's labelled LiDAR points) within ``threshold``: the kernels where the robot observes."""
    if not len(observed):
        return np.zeros(0, dtype=np.int64)
    near = cKDTree(np.asarray(observed, dtype=float)).query_ball_point(np.asarray(points, dtype=float), threshold,
                                                                      return_length=True)
    return np.flatnonzero(np.asarray(near) >= min_points).astype(np.int64)
