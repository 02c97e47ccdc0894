"""Robust losses of a whitened residual: Gaussian, Huber, Student-t (DESIGN.md §10).

A likelihood model measures ``z = h(x) + v``; with ``W = R^-1 = S^T S`` (``S = L^T``, ``L`` the
Cholesky factor of ``W``) its whitened residual is ``e = S (z ⊖ h(x))``, ``m`` components.  A loss
``rho`` replaces the Gaussian's ``e^2 / 2`` per component:

    log q(z | x) = - sum_a rho(e_a)     (up to a constant)

    gaussian    rho = e^2 / 2
    huber       rho = e^2 / 2 for |e| <= k,   k |e| - k^2 / 2 beyond      (k in units of sigma)
    student_t   rho = (nu + 1) / 2 log(1 + e^2 / nu)                        (nu degrees of freedom)

with ``psi = rho'`` (the influence), the *weight* ``w(e) = psi(e) / e`` and the curvature
``rho''``:

    gaussian    psi = e,                w = 1,                       rho'' = 1
    huber       psi = clip(e, -k, k),   w = min(1, k / |e|),         rho'' = 1 for |e| <= k, else 0
    student_t   psi = (nu+1) e/(nu+e^2), w = (nu + 1) / (nu + e^2),  rho'' = (nu+1)(nu - e^2)/(nu + e^2)^2

Gradient and Hessian of ``log q`` with respect to ``x`` (``J = dh/dx``):

    grad  = J^T S^T psi(e)
    -Hess = J^T S^T diag(rho''(e)) S J - sum_a (S^T psi(e))_a Hess h_a

The Student-t ``rho''`` is negative for ``|e| > sqrt(nu)``, so ``-E[Hess]`` can be indefinite (the
GVI's ``exact_psd`` projects it).  The Gauss–Newton form (the GVI default) takes the
iteratively-reweighted least-squares information instead, positive semidefinite by construction:

    P_GN = J^T S^T diag(w(e)) S J        (= J^T W J w(r) for a scalar residual: E[w(r) J^T J] / sigma^2)

For ``m > 1`` components with a diagonal ``R`` (range and bearing) each component has its own loss;
a correlated ``R`` is whitened by its Cholesky factor first.  The defaults: Huber ``k = 1.345``
(95% efficiency under Gaussian noise, Huber 1981), Student-t ``nu = 4`` (Lange, Little and Taylor
1989).  ``w <= 1`` for Huber; for Student-t ``w <= (nu + 1) / nu`` (:attr:`Loss.max_weight`).
"""

from __future__ import annotations

import math
from collections.abc import Mapping
from dataclasses import dataclass
from typing import Any

import numpy as np

LOSSES = ("gaussian", "huber", "student_t")
#: the parameter of each robust loss, its name in a scenario file, default and accepted range
PARAMETERS = {"huber": ("k", 1.345, (0.1, 100.0)), "student_t": ("nu", 4.0, (0.5, 1000.0))}


class LossError(ValueError):
    """An unknown loss or a parameter outside its range."""


@dataclass(frozen=True)
class Loss:
    """``kind`` (:data:`LOSSES`) and its parameter (Huber ``k``, Student-t ``nu``; None: the default)."""

    kind: str = "gaussian"
    parameter: float | None = None

    def __post_init__(self) -> None:
        if self.kind not in LOSSES:
            raise LossError(f"loss must be one of {', '.join(LOSSES)}, got {self.kind!r}")
        if self.kind == "gaussian":
            if self.parameter is not None:
                raise LossError("the gaussian loss takes no parameter")
            return
        key, default, (lo, hi) = PARAMETERS[self.kind]
        v = default if self.parameter is None else self.parameter
        if isinstance(v, bool) or not isinstance(v, (int, float)) or not (math.isfinite(v) and lo <= v <= hi):
            raise LossError(f"loss {self.kind}: {key} must be a number in [{lo:g}, {hi:g}], got {v!r}")
        object.__setattr__(self, "parameter", float(v))

    @property
    def robust(self) -> bool:
        return self.kind != "gaussian"

    @property
    def max_weight(self) -> float:
        """The largest weight ``w(e)`` and curvature ``rho''(e)``: 1, or ``(nu + 1) / nu`` for Student-t."""
        return (self.parameter + 1.0) / self.parameter if self.kind == "student_t" else 1.0

    def rho(self, e: np.ndarray) -> np.ndarray:
        if self.kind == "gaussian":
            return 0.5 * e * e
        if self.kind == "huber":
            k = self.parameter
            a = np.abs(e)
            return np.where(a <= k, 0.5 * e * e, k * a - 0.5 * k * k)
        nu = self.parameter
        return 0.5 * (nu + 1.0) * np.log1p(e * e / nu)

    def psi(self, e: np.ndarray) -> np.ndarray:
        """``rho'(e)``."""
        return self.weight(e) * e

    def weight(self, e: np.ndarray) -> np.ndarray:
        """``w(e) = rho'(e) / e`` (the IRLS weight; 1 near 0 for every loss but Student-t's ``(nu+1)/nu``)."""
        if self.kind == "gaussian":
            return np.ones_like(e)
        if self.kind == "huber":
            k = self.parameter
            return k / np.maximum(np.abs(e), k)
        nu = self.parameter
        return (nu + 1.0) / (nu + e * e)

    def curvature(self, e: np.ndarray) -> np.ndarray:
        """``rho''(e)`` (negative for Student-t beyond ``sqrt(nu)``)."""
        if self.kind == "gaussian":
            return np.ones_like(e)
        if self.kind == "huber":
            return (np.abs(e) <= self.parameter).astype(float)
        nu = self.parameter
        return (nu + 1.0) * (nu - e * e) / (nu + e * e) ** 2

    def root(self, e: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
        """``f = sign(e) sqrt(2 rho(e))`` (so that ``f^2 / 2 = rho(e)``) and ``df/de = |psi(e)| / |f|``
        (``sqrt(rho''(0))`` at 0): the residuals whose least squares is this loss's objective, for a
        least-squares solver (the batch MAPs)."""
        f = np.sign(e) * np.sqrt(2.0 * self.rho(e))
        small = np.abs(f) < 1e-12
        dfde = np.where(small, np.sqrt(self.curvature(np.zeros_like(e))),
                        np.abs(self.psi(e)) / np.where(small, 1.0, np.abs(f)))
        return f, dfde

    def to_dict(self) -> dict[str, Any]:
        if self.kind == "gaussian":
            return {"kind": "gaussian"}
        return {"kind": self.kind, PARAMETERS[self.kind][0]: self.parameter}

    def label(self) -> str:
        return self.kind if self.kind == "gaussian" else f"{self.kind} {PARAMETERS[self.kind][0]}={self.parameter:g}"


GAUSSIAN = Loss()


def loss_from_yaml(value: Any, where: str = "gvi.loss") -> Loss:
    """A loss from a scenario file or a flag: ``huber``, or ``{kind: huber, k: 2}``,
    ``{kind: student_t, nu: 5}`` (``LossError`` naming ``where``)."""
    if isinstance(value, Loss):
        return value
    if isinstance(value, str):
        kind, params = value, {}
    elif isinstance(value, Mapping):
        params = {str(k): v for k, v in value.items()}
        kind = params.pop("kind", None)
        if not isinstance(kind, str):
            raise LossError(f"{where}.kind must be one of {', '.join(LOSSES)}")
    else:
        raise LossError(f"{where} must be one of {', '.join(LOSSES)} or {{kind: ..., <parameter>: ...}}, "
                        f"got {value!r}")
    allowed = {PARAMETERS[kind][0]} if kind in PARAMETERS else set()
    unknown = sorted(set(params) - allowed)
    if unknown:
        raise LossError(f"unknown key {where}.{unknown[0]} (the {kind} loss takes "
                        f"{', '.join(sorted(allowed)) or 'no parameter'})")
    try:
        return Loss(kind, params[next(iter(allowed))] if params else None)
    except LossError as exc:
        raise LossError(f"{where}: {exc}") from None


def whitening(w: np.ndarray) -> np.ndarray:
    """``S`` with ``S^T S = W`` (the transposed lower Cholesky factor) for stacked ``W`` ``(..., m, m)``."""
    return np.swapaxes(np.linalg.cholesky(w), -1, -2)


__all__ = ["GAUSSIAN", "LOSSES", "Loss", "LossError", "loss_from_yaml", "whitening"]
