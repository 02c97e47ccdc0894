"""What every measurement model of agent i about neighbour j shares (DESIGN.md §1, §8).

A model measures ``z = h(x_i, x_j) + v``, ``v ~ N(0, R)`` with ``m = z_dim(d)`` components,
so its log-likelihood and derivatives with respect to the stacked pair ``x = (x_i, x_j)``
(``2d`` numbers) follow from ``h``, its Jacobian ``J`` and second derivatives:

    log q(z | x) = -1/2 r^T W r + const,   r = z ⊖ h(x),   W = R^-1
    grad log q   = J^T W r
    Hess log q   = -J^T W J + sum_k (W r)_k Hess h_k

(``⊖`` wraps angle components to (-pi, pi]).  A subclass gives ``predict``, ``jacobian``,
``second_derivatives``, the noise parameters of a scenario file and the checks of a received
``z``; everything is vectorized over leading axes (measurements, cubature points).
"""

from __future__ import annotations

import math
from collections.abc import Mapping
from typing import Any

import numpy as np


def wrap_angle(a: np.ndarray) -> np.ndarray:
    """Angles wrapped to (-pi, pi] (pi stays pi, -pi becomes pi)."""
    w = np.remainder(a + np.pi, 2.0 * np.pi) - np.pi
    return np.where(w == -np.pi, np.pi, w)


class ModelError(ValueError):
    """A model's parameters in a scenario file, or a received measurement, are not valid."""


class PairModel:
    """A Gaussian-noise measurement ``z = h(x_i, x_j) + v`` of agent i about neighbour j."""

    #: the name users write (``measurement: {model: ...}``) and the wire code
    name: str = ""
    code: int = 0
    #: the Bayes update is closed form (a linear-Gaussian model): no cubature needed
    linear: bool = False
    #: which components of z are angles (wrapped residuals), per component
    angular: tuple[bool, ...] = ()
    #: anchors needed to fix the gauge of a network of this model in 2-D, and why
    min_anchors: int = 1
    anchor_reason: str = ""

    @property
    def parts(self) -> tuple[str, ...]:
        """The single-reading models whose product this model is, in the order of z's components: a
        sensor reading measures one part (:mod:`dmsmd_ros.core.readings`).  A model is its own one part;
        ``range_bearing`` (diagonal noise) is ``range`` times ``bearing``."""
        return (self.name,)

    # ---- the measurement function -------------------------------------------------------
    def z_dim(self, d: int) -> int:
        raise NotImplementedError

    def predict(self, xi: np.ndarray, xj: np.ndarray) -> np.ndarray:
        """``h(x_i, x_j)``: ``(..., d), (..., d) -> (..., m)``."""
        raise NotImplementedError

    def jacobian(self, xi: np.ndarray, xj: np.ndarray) -> np.ndarray:
        """``dh/d(x_i, x_j)``: ``(..., m, 2d)``."""
        raise NotImplementedError

    def second_derivatives(self, xi: np.ndarray, xj: np.ndarray) -> np.ndarray:
        """``d2 h_k / d(x_i, x_j)^2``: ``(..., m, 2d, 2d)``."""
        raise NotImplementedError

    def residual(self, z: np.ndarray, h: np.ndarray) -> np.ndarray:
        """``z ⊖ h``: the difference, angle components wrapped to (-pi, pi]."""
        r = z - h
        if any(self.angular):
            mask = np.array(self.angular[: r.shape[-1]], dtype=bool)
            r = np.where(mask, wrap_angle(r), r)
        return r

    # ---- log-likelihood and its derivatives (DESIGN.md §8) -------------------------------
    def log_likelihood(self, z: np.ndarray, w: np.ndarray, xi: np.ndarray, xj: np.ndarray) -> np.ndarray:
        """``-1/2 r^T W r`` (up to the constant), ``(...)``."""
        r = self.residual(z, self.predict(xi, xj))
        return -0.5 * np.einsum("...a,...ab,...b->...", r, w, r)

    def gradient(self, z: np.ndarray, w: np.ndarray, xi: np.ndarray, xj: np.ndarray) -> np.ndarray:
        """``J^T W r``: ``(..., 2d)``."""
        r = self.residual(z, self.predict(xi, xj))
        return np.einsum("...ak,...ab,...b->...k", self.jacobian(xi, xj), w, r)

    def gauss_newton(self, w: np.ndarray, xi: np.ndarray, xj: np.ndarray) -> np.ndarray:
        """``J^T W J`` (positive semidefinite): ``(..., 2d, 2d)``."""
        jac = self.jacobian(xi, xj)
        return np.einsum("...ak,...ab,...bl->...kl", jac, w, jac)

    def hessian(self, z: np.ndarray, w: np.ndarray, xi: np.ndarray, xj: np.ndarray) -> np.ndarray:
        """``Hess log q = -J^T W J + sum_k (W r)_k Hess h_k``: ``(..., 2d, 2d)`` (may be indefinite)."""
        r = self.residual(z, self.predict(xi, xj))
        wr = np.einsum("...ab,...b->...a", w, r)
        return -self.gauss_newton(w, xi, xj) + np.einsum("...a,...akl->...kl", wr, self.second_derivatives(xi, xj))

    def terms(self, z: np.ndarray, w: np.ndarray, xi: np.ndarray, xj: np.ndarray,
              exact: bool) -> tuple[np.ndarray, np.ndarray]:
        """``(grad log q, -Hess log q)`` at the points, or with ``exact=False`` the
        Gauss–Newton ``J^T W J`` in place of ``-Hess`` — one evaluation of ``h`` and ``J``."""
        h = self.predict(xi, xj)
        r = self.residual(z, h)
        jac = self.jacobian(xi, xj)
        wr = np.einsum("...ab,...b->...a", w, r)
        grad = np.einsum("...ak,...a->...k", jac, wr)
        neg_hess = np.einsum("...ak,...ab,...bl->...kl", jac, w, jac)
        if exact:
            neg_hess = neg_hess - np.einsum("...a,...akl->...kl", wr, self.second_derivatives(xi, xj))
        return grad, neg_hess

    def information_bound(self, w: np.ndarray, exact: bool) -> float | None:
        """An upper bound on the largest eigenvalue of the information one measurement adds to
        ``(x_i, x_j)`` in a step of size 1 (``J^T W J``, or with ``exact`` the PSD-projected
        ``-E[Hess log q]``), for every valid ``z`` and every Gaussian; None where no useful bound
        exists.  Receivers use it to bound the information a neighbour can plausibly hold."""
        return None

    # ---- data -----------------------------------------------------------------------------
    def sample(self, xi: np.ndarray, xj: np.ndarray, noise_chol: np.ndarray, w: np.ndarray) -> np.ndarray:
        """A measurement of the true pair: ``h(x_i, x_j) + L w`` with ``L L^T = R`` and ``w`` standard
        normal (``(..., m)``), angles wrapped to (-pi, pi]."""
        z = self.predict(xi, xj) + np.einsum("...ab,...b->...a", noise_chol, w)
        return self.residual(z, np.zeros_like(z))

    def z_problem(self, z: np.ndarray) -> str | None:
        """Why a received ``z`` cannot be a measurement of this model (None when it can)."""
        return None

    def z_valid(self, z: np.ndarray) -> np.ndarray:
        """``z_problem(row) is None`` for every row of ``z`` (``(N, m)``), vectorized."""
        return np.ones(len(z), dtype=bool)

    # ---- scenario files -------------------------------------------------------------------
    #: the keys of this model's noise parameters in a scenario file
    parameter_keys: tuple[str, ...] = ()

    def noise_from_yaml(self, spec: Mapping[str, Any], d: int, key: str) -> np.ndarray:
        """The noise covariance ``R`` (``m x m``) from the parameters of a scenario file."""
        raise NotImplementedError

    def noise_to_yaml(self, cov: np.ndarray) -> dict[str, Any]:
        raise NotImplementedError


def sigma_from_yaml(value: Any, key: str) -> float:
    """A standard deviation: a positive finite number (the limits are applied to its square)."""
    if isinstance(value, bool) or not isinstance(value, (int, float)):
        raise ModelError(f"{key} must be a number, got {value!r}")
    v = float(value)
    if not (math.isfinite(v) and v > 0):
        raise ModelError(f"{key} must be a positive number, got {value!r}")
    return v
