"""What every measurement model of agent i about neighbour j shares (docs/design.md §1, §8).

A model measures ``z = h(x_i, x_j) + v``, ``v ~ N(0, R)`` with ``m = z_dim(d)`` components,
so its log-likelihood and derivatives with respect to the stacked pair ``x = (x_i, x_j)``
(``2d`` numbers) follow from ``h``, its Jacobian ``J`` and second derivatives:

    log q(z | x) = -1/2 r^T W r + const,   r = z ⊖ h(x),   W = R^-1
    grad log q   = J^T W r
    Hess log q   = -J^T W J + sum_k (W r)_k Hess h_k

(``⊖`` wraps angle components to (-pi, pi]).  A subclass gives ``predict``, ``jacobian``,
``second_derivatives``, the noise parameters of a scenario file and the checks of a received
``z``; everything is vectorized over leading axes (measurements, cubature points).

With a robust loss (:mod:`dmsmd_ros.core.robust`) the log-likelihood, gradient and Hessian are
those of ``-sum_a rho(e_a)`` on the whitened residual ``e = S r``, ``S^T S = W``: every model has
every loss, the derivatives of ``h`` are the model's own.

:class:`KnownPoseModel` is the other family: a measurement of one unknown point from a sensor pose
that is known (a camera on a robot whose pose a motion-capture system gives).  Its ``x_i`` is the
pose, which is not estimated, and its derivatives are with respect to the point ``x_j`` alone.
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


def _robust(loss: Any) -> bool:
    return loss is not None and loss.robust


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
    #: the first argument is a known sensor pose, not a variable (:class:`KnownPoseModel`)
    known_pose: bool = False

    def unknowns(self, d: int) -> int:
        """Scalars the measurement depends on: ``2d`` (the pair ``(x_i, x_j)``)."""
        return 2 * d

    def arguments(self, points: np.ndarray, known: np.ndarray | None) -> tuple[np.ndarray, np.ndarray]:
        """``(x_i, x_j)`` at stacked points ``(M, K, 2d)`` over the pair (``known`` is unused)."""
        d = points.shape[-1] // 2
        return points[..., :d], points[..., d:]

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

    def predict_and_jacobian(self, xi: np.ndarray, xj: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
        """:meth:`predict` and :meth:`jacobian` at the same points (a model may share their work)."""
        return self.predict(xi, xj), self.jacobian(xi, xj)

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

    # ---- log-likelihood and its derivatives (docs/design.md §8) -------------------------------
    def log_likelihood(self, z: np.ndarray, w: np.ndarray, xi: np.ndarray, xj: np.ndarray,
                       loss: Any = None) -> np.ndarray:
        """``-1/2 r^T W r`` (up to the constant), or ``-sum_a rho(e_a)`` with a robust ``loss``: ``(...)``."""
        r = self.residual(z, self.predict(xi, xj))
        if _robust(loss):
            from ..robust import whitening

            return -np.sum(loss.rho(np.einsum("...ab,...b->...a", whitening(w), r)), axis=-1)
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
              exact: bool, loss: Any = None) -> tuple[np.ndarray, np.ndarray]:
        """``(grad log q, -Hess log q)`` at the points, or with ``exact=False`` the
        Gauss–Newton ``J^T W J`` in place of ``-Hess`` — one evaluation of ``h`` and ``J``.
        With a robust ``loss`` (:mod:`dmsmd_ros.core.robust`): ``J^T S^T psi(e)`` and
        ``J^T S^T diag(rho''(e)) S J - sum_a (S^T psi)_a Hess h_a``, or the reweighted Gauss–Newton
        ``J^T S^T diag(w(e)) S J``."""
        h, jac = self.predict_and_jacobian(xi, xj)
        r = self.residual(z, h)
        if _robust(loss):
            return self._robust_terms(z, w, xi, xj, r, jac, exact, loss)
        if jac.shape[-2] == 1:  # one residual (a range): each sum has one term, the einsums' products in order
            j, w1 = jac[..., 0, :], w[..., 0, 0, None]
            wr = w1 * r
            grad = j * wr
            neg_hess = (j[..., :, None] * w1[..., None]) * j[..., None, :]
        else:
            wr = np.einsum("...ab,...b->...a", w, r)
            grad = np.einsum("...ak,...a->...k", jac, wr)
            neg_hess = np.einsum("...ak,...ab,...bl->...kl", jac, w, jac)
        if exact:
            neg_hess = neg_hess - np.einsum("...a,...akl->...kl", wr, self.second_derivatives(xi, xj))
        return grad, neg_hess

    def _robust_terms(self, z: np.ndarray, w: np.ndarray, xi: np.ndarray, xj: np.ndarray, r: np.ndarray,
                      jac: np.ndarray, exact: bool, loss: Any) -> tuple[np.ndarray, np.ndarray]:
        from ..robust import whitening

        s = whitening(w)
        e = np.einsum("...ab,...b->...a", s, r)
        sj = np.einsum("...ab,...bk->...ak", s, jac)  # S J
        spsi = np.einsum("...ab,...a->...b", s, loss.psi(e))  # S^T psi
        grad = np.einsum("...ak,...a->...k", jac, spsi)
        curv = loss.curvature(e) if exact else loss.weight(e)
        neg_hess = np.einsum("...ak,...a,...al->...kl", sj, curv, sj)
        if exact:
            neg_hess = neg_hess - np.einsum("...a,...akl->...kl", spsi, self.second_derivatives(xi, xj))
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


class KnownPoseModel(PairModel):
    """A measurement ``z = h(p, l) + v`` of an unknown point ``l`` (``d`` numbers) from a known sensor
    pose ``p``: the methods take ``(p, l)`` where a pair model takes ``(x_i, x_j)``, and ``jacobian``
    and ``second_derivatives`` are with respect to ``l`` only (``(..., m, d)``, ``(..., m, d, d)``),
    so the log-likelihood, its derivatives and every loss are the base class's."""

    known_pose = True
    #: numbers of the known pose (x, y, heading in 2-D)
    pose_dim: int = 3

    def unknowns(self, d: int) -> int:
        return d

    def arguments(self, points: np.ndarray, known: np.ndarray | None) -> tuple[np.ndarray, np.ndarray]:
        """``(p, l)`` at stacked points ``(M, K, d)`` over the point, ``known`` the poses ``(M, pose_dim)``."""
        if known is None:
            raise ValueError(f"the {self.name} model needs the sensor pose of every measurement")
        return np.asarray(known)[:, None, :], points

    def initial_point(self, pose: np.ndarray, z: np.ndarray) -> np.ndarray:
        """The point one measurement implies (the inverse of ``h`` without noise): ``(..., d)``."""
        raise NotImplementedError

    def pose_problem(self, pose: np.ndarray) -> str | None:
        """Why a sensor pose cannot be one (None when it can)."""
        return None


def sigma_from_yaml(value: Any, key: str) -> float:
    """A standard deviation: a positive finite number (the limits are applied to its square)."""
    if isinstance(value, bool) or not isinstance(value, (int, float)):
        raise ModelError(f"{key} must be a number, got {value!r}")
    v = float(value)
    if not (math.isfinite(v) and v > 0):
        raise ModelError(f"{key} must be a positive number, got {value!r}")
    return v
