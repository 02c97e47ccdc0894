"""Cubature rules for Gaussian expectations ``E[f(x)]``, ``x ~ N(mu, Sigma)`` (docs/design.md §8).

A rule is a set of unit points ``xi_k`` and weights ``w_k`` for ``N(0, I_n)``;
``E[f(x)] ~ sum_k w_k f(mu + L xi_k)`` with ``L L^T = Sigma``.  The GVI update needs them for
the 4-D marginal of the pooled Gaussian on a measured pair ``(x_i, x_j)``.

* ``spherical_radial`` — the third-degree spherical-radial rule of the cubature Kalman
  filter: ``2n`` points ``±sqrt(n) e_k``, equal weights; exact for polynomials of degree 3.
* ``gauss_hermite3``, ``gauss_hermite5`` — tensor products of the 3- and 5-point
  Gauss–Hermite rules (``3^n``, ``5^n`` points); exact to degree 5 and 9 per coordinate.
* ``unscented`` — the unscented transform's ``2n + 1`` points with ``alpha = 1``, ``beta = 0`` and
  ``kappa = 1``: every weight positive, so a Gauss–Newton ``P`` stays positive semidefinite (the
  classic ``kappa = 3 - n`` makes the centre weight negative in 4-D, and ``P`` indefinite).
* ``linearized`` — one point at the mean: the expectation replaced by the value at ``mu``
  (the EKF-style update in the same framework, for comparison).
"""

from __future__ import annotations

import itertools
from dataclasses import dataclass
from functools import lru_cache

import numpy as np

RULES = ("spherical_radial", "gauss_hermite3", "gauss_hermite5", "unscented", "linearized")


@dataclass(frozen=True)
class Rule:
    name: str
    points: np.ndarray  # (K, n) unit points for N(0, I)
    weights: np.ndarray  # (K,), summing to one


@lru_cache(maxsize=64)
def rule(name: str, n: int) -> Rule:
    """The rule ``name`` in ``n`` dimensions (read-only arrays)."""
    if name == "spherical_radial":
        eye = np.sqrt(n) * np.eye(n)
        pts = np.concatenate([eye, -eye])
        w = np.full(2 * n, 1.0 / (2 * n))
    elif name in ("gauss_hermite3", "gauss_hermite5"):
        order = int(name[-1])
        x, w1 = np.polynomial.hermite_e.hermegauss(order)  # probabilists' Hermite: weight exp(-x^2/2)
        w1 = w1 / w1.sum()
        pts = np.array(list(itertools.product(x, repeat=n)))
        w = np.prod(np.array(list(itertools.product(w1, repeat=n))), axis=1)
    elif name == "unscented":
        kappa = 1.0
        lam = n + kappa  # alpha = 1
        eye = np.sqrt(lam) * np.eye(n)
        pts = np.concatenate([np.zeros((1, n)), eye, -eye])
        w = np.concatenate([[kappa / lam], np.full(2 * n, 1.0 / (2 * lam))])
    elif name == "linearized":
        pts = np.zeros((1, n))
        w = np.ones(1)
    else:
        raise ValueError(f"unknown cubature rule {name!r}; choose one of {', '.join(RULES)}")
    pts.setflags(write=False)
    w.setflags(write=False)
    return Rule(name, pts, w)


def factor(cov: np.ndarray) -> np.ndarray:
    """``L`` with ``L L^T = Sigma`` for stacked covariances ``(..., n, n)``: Cholesky, or (for a
    numerically semidefinite one) the symmetric square root with negative eigenvalues clipped."""
    try:
        return np.linalg.cholesky(cov)
    except np.linalg.LinAlgError:
        vals, vecs = np.linalg.eigh(0.5 * (cov + np.swapaxes(cov, -1, -2)))
        return vecs * np.sqrt(np.clip(vals, 0.0, None))[..., None, :]


def sigma_points(mean: np.ndarray, cov: np.ndarray, r: Rule) -> np.ndarray:
    """The rule's points for ``N(mean, cov)``: ``(..., K, n)`` from ``(..., n)`` and ``(..., n, n)``."""
    chol = factor(cov)
    axes = _axis_points(r)
    if axes is None:
        return mean[..., None, :] + np.einsum("...ab,kb->...ka", chol, r.points)
    column, scale = axes  # every point on an axis: L xi_k is one scaled column of L
    offsets = np.swapaxes(chol[..., :, column] * scale, -1, -2)
    offsets += 0.0  # the sum's +0 where a column entry is 0 (as the einsum gives)
    return mean[..., None, :] + offsets


def _axis_points(r: Rule) -> tuple[np.ndarray, np.ndarray] | None:
    """For a rule whose points each have at most one non-zero coordinate (spherical-radial,
    unscented, linearized): that coordinate's index and value per point, else None."""
    nonzero = r.points != 0
    if np.any(nonzero.sum(axis=1) > 1):
        return None
    column = np.argmax(nonzero, axis=1)
    return column, r.points[np.arange(len(column)), column]


def weighted_sum(values: np.ndarray, r: Rule, axis: int) -> np.ndarray:
    """``sum_k w_k values[..., k, ...]`` over the point axis ``axis``: the rule's expectation."""
    return np.tensordot(np.moveaxis(values, axis, -1), r.weights, axes=([-1], [0]))
