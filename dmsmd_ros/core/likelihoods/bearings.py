"""Bearing ``b_ij = atan2(dy, dx) + v``, ``v ~ N(0, sigma^2)`` — cameras (docs/design.md §8).

The world-frame angle of ``delta = x_j - x_i`` (2-D); the residual is wrapped to (-pi, pi].
With ``rho^2 = dx^2 + dy^2``: ``dh/d delta = [-dy, dx] / rho^2`` and
``d2h/d delta^2 = [[2 dx dy, dy^2 - dx^2], [dy^2 - dx^2, -2 dx dy]] / rho^4``; on the pair the
Jacobian is ``[-g^T, g^T]`` and the second derivative ``[[B, -B], [-B, B]]``.  The Gauss–Newton
information is ``W / rho^2`` along the perpendicular: it grows without bound as two agents
approach, so a bearing network has no information bound (the plausibility check of received
information is off for it).  At coincident points the model uses :data:`MIN_DISTANCE`.
"""

from __future__ import annotations

from collections.abc import Mapping
from typing import Any

import numpy as np

from .base import PairModel, sigma_from_yaml
from .ranges import MIN_DISTANCE, _delta


class BearingModel(PairModel):
    name = "bearing"
    code = 3
    angular = (True,)
    min_anchors = 2
    anchor_reason = "bearings fix neither translation nor scale: 2 anchors are needed"
    parameter_keys = ("sigma",)

    def z_dim(self, d: int) -> int:
        if d != 2:
            raise ValueError("bearings are defined in 2-D")
        return 1

    def predict(self, xi: np.ndarray, xj: np.ndarray) -> np.ndarray:
        delta, _ = _delta(xi, xj)
        return np.arctan2(delta[..., 1], delta[..., 0])[..., None]

    def jacobian(self, xi: np.ndarray, xj: np.ndarray) -> np.ndarray:
        delta, rho = _delta(xi, xj)
        g = np.stack([-delta[..., 1], delta[..., 0]], axis=-1) / (rho**2)[..., None]
        return np.concatenate([-g, g], axis=-1)[..., None, :]

    def second_derivatives(self, xi: np.ndarray, xj: np.ndarray) -> np.ndarray:
        delta, rho = _delta(xi, xj)
        dx, dy = delta[..., 0], delta[..., 1]
        r4 = rho**4
        b = np.stack([np.stack([2 * dx * dy, dy**2 - dx**2], -1), np.stack([dy**2 - dx**2, -2 * dx * dy], -1)], -2)
        b = b / r4[..., None, None]
        top = np.concatenate([b, -b], axis=-1)
        return np.concatenate([top, -top], axis=-2)[..., None, :, :]

    def z_problem(self, z: np.ndarray) -> str | None:
        if not -np.pi < z[0] <= np.pi:
            return f"a bearing must lie in (-pi, pi], got {float(z[0])!r}"
        return None

    def z_valid(self, z: np.ndarray) -> np.ndarray:
        return (-np.pi < z[:, 0]) & (z[:, 0] <= np.pi)

    def noise_from_yaml(self, spec: Mapping[str, Any], d: int, key: str) -> np.ndarray:
        return np.array([[sigma_from_yaml(spec.get("sigma"), f"{key}.sigma") ** 2]])

    def noise_to_yaml(self, cov: np.ndarray) -> dict[str, Any]:
        return {"sigma": float(np.sqrt(cov[0, 0]))}


MODEL = BearingModel()

__all__ = ["MIN_DISTANCE", "MODEL", "BearingModel"]
