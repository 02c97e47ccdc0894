"""Scores of occupancy predictions and occupancy grids with unknown cells.

* L1 = mean ``|y - P(y=1 | x)|`` over a point set (the paper's verification error), NLL =
  mean ``-log P(y | x)`` (calibration), accuracy at 0.5, AUC (rank statistic);
* the prediction of an estimate at ``x`` is the probit predictive
  ``Phi(xi m / sqrt(1 + xi^2 s2))`` with ``m = phi^T mu`` and ``s2 = phi^T Sigma phi``
  (:func:`dmsmd_ros.core.likelihoods.bernoulli_sigmoid.predictive`), a robot's model
  using its own features only;
* :func:`occupancy_grid` evaluates a robot's occupancy probability and its held kernel
  mass (:meth:`.features.FeatureIndex.held_mass`) on a grid of cells;
  :func:`occupancy_values` turns them into ``nav_msgs/OccupancyGrid`` values: 0..100,
  and -1 (unknown) where the held mass is below ``unknown_mass``;
  :class:`GridModel` keeps a grid featurized for one robot's model (a mapper publishes
  its map every second); :func:`floor_plan_values` rasterizes the true walls.
"""

from __future__ import annotations

import numpy as np
from scipy.stats import rankdata

from ..core.diagonal import DiagGaussian
from ..core.gaussian import InfoGaussian, cho_solve, cholesky
from ..core.likelihoods import bernoulli_sigmoid as bs
from .features import FeatureIndex, Featurized
from .floorplan import FloorPlan

_LOG_FLOOR = np.log(1e-12)


def logit_moments(estimate: DiagGaussian | InfoGaussian, f: Featurized) -> tuple[np.ndarray, np.ndarray]:
    """``m`` and ``s2`` of the points featurized as ``f`` (over the estimate's ids, in order)."""
    if isinstance(estimate, DiagGaussian):
        return bs.logit_moments(f.cols, f.vals, estimate.mean, estimate.variance)
    phi = f.dense(estimate.dim)
    c = cholesky(estimate.info)
    return phi @ cho_solve(c, estimate.eta), np.sum(phi.T * cho_solve(c, np.ascontiguousarray(phi.T)), axis=0)


def auc(y: np.ndarray, p: np.ndarray) -> float:
    """Area under the ROC curve (Mann–Whitney, ties counted half); NaN with one class only."""
    pos = y > 0.5
    n1, n0 = int(np.sum(pos)), int(np.sum(~pos))
    if not n1 or not n0:
        return float("nan")
    r = rankdata(p)
    return float((np.sum(r[pos]) - n1 * (n1 + 1) / 2) / (n1 * n0))


def scores(y: np.ndarray, m: np.ndarray, s2: np.ndarray, xi: float) -> dict[str, float]:
    """L1, NLL, accuracy and AUC of the predictions ``(m, s2)`` of labels ``y`` (NaN for no points)."""
    if not len(y):
        return {"l1": float("nan"), "nll": float("nan"), "accuracy": float("nan"), "auc": float("nan"), "points": 0}
    p = bs.predictive(m, s2, xi)
    logp = np.maximum(bs.log_predictive(y, m, s2, xi), _LOG_FLOOR)
    return {"l1": float(np.mean(np.abs(y - p))), "nll": float(-np.mean(logp)),
            "accuracy": float(np.mean((p > 0.5) == (y > 0.5))), "auc": auc(y, p), "points": len(y)}


def grid_centers(floor: FloorPlan, resolution: float) -> tuple[np.ndarray, np.ndarray]:
    """Cell centres ``xs`` ``(nx,)`` and ``ys`` ``(ny,)`` of a grid of ``resolution`` m over the floor,
    from its origin."""
    nx = max(1, int(np.ceil(floor.width / resolution)))
    ny = max(1, int(np.ceil(floor.height / resolution)))
    x0, y0 = floor.origin
    return x0 + (np.arange(nx) + 0.5) * resolution, y0 + (np.arange(ny) + 0.5) * resolution


def occupancy_grid(estimate: DiagGaussian | InfoGaussian, featurizer: FeatureIndex, xs: np.ndarray, ys: np.ndarray,
                   xi: float) -> tuple[np.ndarray, np.ndarray]:
    """``(prob, mass)``, both ``(len(ys), len(xs))``: occupancy probability and held kernel mass per cell."""
    gx, gy = np.meshgrid(xs, ys)
    xy = np.column_stack([gx.ravel(), gy.ravel()])
    m, s2 = logit_moments(estimate, featurizer.featurize(xy))
    prob = bs.predictive(m, s2, xi).reshape(gx.shape)
    return prob, featurizer.held_mass(xy).reshape(gx.shape)


def occupancy_values(prob: np.ndarray, mass: np.ndarray, unknown_mass: float) -> np.ndarray:
    """``nav_msgs/OccupancyGrid`` data: ``round(100 p)``, -1 where the held mass is below ``unknown_mass``."""
    out = np.rint(100.0 * np.asarray(prob)).astype(np.int8)
    out[~(np.asarray(mass) >= unknown_mass)] = -1  # NaN mass (no kernel reaches the cell) is unknown too
    return out


class GridModel:
    """The cells of a grid featurized once for one model (``featurizer``): its occupancy values
    for any estimate over the model's ids (:func:`occupancy_values` of :func:`occupancy_grid`, without
    featurizing again)."""

    def __init__(self, featurizer: FeatureIndex, xs: np.ndarray, ys: np.ndarray, xi: float) -> None:
        gx, gy = np.meshgrid(xs, ys)
        xy = np.column_stack([gx.ravel(), gy.ravel()])
        self.shape = gx.shape
        self.xi = xi
        self.featurized = featurizer.featurize(xy)
        self.mass = featurizer.held_mass(xy).reshape(gx.shape)

    def probability(self, estimate: DiagGaussian | InfoGaussian) -> np.ndarray:
        return bs.predictive(*logit_moments(estimate, self.featurized), self.xi).reshape(self.shape)

    def values(self, estimate: DiagGaussian | InfoGaussian, unknown_mass: float) -> np.ndarray:
        return occupancy_values(self.probability(estimate), self.mass, unknown_mass)


def floor_plan_values(floor: FloorPlan, xs: np.ndarray, ys: np.ndarray, resolution: float) -> np.ndarray:
    """``(len(ys), len(xs))`` OccupancyGrid values of the true floor: 100 in cells a wall passes within
    half a cell of the centre (in max-norm: the cell the wall crosses), 0 elsewhere."""
    gx, _gy = np.meshgrid(xs, ys)
    occupied = np.zeros(gx.shape, dtype=bool)
    half = resolution / 2.0
    for x1, y1, x2, y2 in floor.walls:
        length = float(np.hypot(x2 - x1, y2 - y1))
        k = max(2, int(np.ceil(length / (0.25 * resolution))) + 1)
        t = np.linspace(0.0, 1.0, k)
        px, py = x1 + t * (x2 - x1), y1 + t * (y2 - y1)
        ix = np.clip(np.floor((px - (xs[0] - half)) / resolution).astype(int), 0, len(xs) - 1)
        iy = np.clip(np.floor((py - (ys[0] - half)) / resolution).astype(int), 0, len(ys) - 1)
        occupied[iy, ix] = True
    return np.where(occupied, 100, 0).astype(np.int8)
