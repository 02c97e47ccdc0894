"""Relative position ``z_ij = x_j - x_i + v``, ``v ~ N(0, R_ij)`` — the package's linear model.

"Where neighbour j is, seen from i" (docs/design.md §1, the one convention of the package).
Over the stacked pair ``(x_i, x_j)`` the Jacobian is ``H = [-I, I]``, so the Bayes update is
closed form (:func:`~dmsmd_ros.core.gaussian.linear_gaussian_update`); through GVI it gives
the same result (the expectations of a linear model are exact for every cubature rule).
"""

from __future__ import annotations

from collections.abc import Mapping
from functools import lru_cache
from typing import Any

import numpy as np

from .base import ModelError, PairModel


@lru_cache(maxsize=8)
def relative_jacobian(d: int) -> np.ndarray:
    """``H = [-I, I]`` of ``z_ij`` with respect to ``(x_i, x_j)`` (read-only)."""
    eye = np.eye(d)
    h = np.concatenate([-eye, eye], axis=1)
    h.setflags(write=False)
    return h


class RelativeModel(PairModel):
    name = "relative"
    code = 1
    linear = True
    min_anchors = 1
    anchor_reason = "relative positions fix no origin"
    parameter_keys = ("noise",)

    def z_dim(self, d: int) -> int:
        return d

    def predict(self, xi: np.ndarray, xj: np.ndarray) -> np.ndarray:
        return xj - xi

    def jacobian(self, xi: np.ndarray, xj: np.ndarray) -> np.ndarray:
        d = xi.shape[-1]
        return np.broadcast_to(relative_jacobian(d), (*xi.shape[:-1], d, 2 * d))

    def second_derivatives(self, xi: np.ndarray, xj: np.ndarray) -> np.ndarray:
        d = xi.shape[-1]
        return np.zeros((*xi.shape[:-1], d, 2 * d, 2 * d))

    def information_bound(self, w: np.ndarray, exact: bool) -> float | None:
        """``H^T W H`` with ``H = [-I, I]``: ``2 lambda_max(W)``."""
        return 2.0 * float(np.linalg.eigvalsh(w)[-1])

    def noise_from_yaml(self, spec: Mapping[str, Any], d: int, key: str) -> np.ndarray:
        value = spec.get("noise", 1.0)
        if isinstance(value, (int, float)) and not isinstance(value, bool):
            return float(value) * np.eye(d)
        if not isinstance(value, list) or len(value) != d:
            raise ModelError(f"{key}.noise must be a number or a {d}x{d} matrix, got {value!r:.80}")
        try:
            r = np.asarray(value, dtype=float)
        except (TypeError, ValueError):
            raise ModelError(f"{key}.noise must be a number or a {d}x{d} matrix") from None
        if r.shape != (d, d):
            raise ModelError(f"{key}.noise must be a number or a {d}x{d} matrix, got shape {r.shape}")
        return r

    def noise_to_yaml(self, cov: np.ndarray) -> dict[str, Any]:
        if np.array_equal(cov, cov[0, 0] * np.eye(len(cov))):
            return {"noise": float(cov[0, 0])}
        return {"noise": cov.tolist()}


MODEL = RelativeModel()
