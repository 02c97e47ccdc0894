"""Range and bearing ``z_ij = (||delta||, atan2(dy, dx)) + v``, ``v ~ N(0, diag(s_r^2, s_b^2))``.

A camera with depth, or a lidar detection (docs/design.md §8): the two rows of
:mod:`.ranges` and :mod:`.bearings` stacked; the bearing residual is wrapped to (-pi, pi].
Together they give the relative position, so one anchor fixes the network.
"""

from __future__ import annotations

from collections.abc import Mapping
from typing import Any

import numpy as np

from .base import PairModel, sigma_from_yaml
from .bearings import MODEL as BEARING
from .ranges import MODEL as RANGE


class RangeBearingModel(PairModel):
    name = "range_bearing"
    code = 4
    angular = (False, True)
    min_anchors = 1
    anchor_reason = "range and bearing give relative positions, which fix no origin"
    parameter_keys = ("sigma_range", "sigma_bearing")
    #: with the diagonal noise a scenario gives it, the likelihood is the range's times the bearing's
    parts = ("range", "bearing")

    def z_dim(self, d: int) -> int:
        if d != 2:
            raise ValueError("bearings are defined in 2-D")
        return 2

    def predict(self, xi: np.ndarray, xj: np.ndarray) -> np.ndarray:
        return np.concatenate([RANGE.predict(xi, xj), BEARING.predict(xi, xj)], axis=-1)

    def jacobian(self, xi: np.ndarray, xj: np.ndarray) -> np.ndarray:
        return np.concatenate([RANGE.jacobian(xi, xj), BEARING.jacobian(xi, xj)], axis=-2)

    def second_derivatives(self, xi: np.ndarray, xj: np.ndarray) -> np.ndarray:
        return np.concatenate([RANGE.second_derivatives(xi, xj), BEARING.second_derivatives(xi, xj)], axis=-3)

    def sample(self, xi: np.ndarray, xj: np.ndarray, noise_chol: np.ndarray, w: np.ndarray) -> np.ndarray:
        """The range floored at 0, as :meth:`.ranges.RangeModel.sample`."""
        z = super().sample(xi, xj, noise_chol, w)
        z[..., 0] = np.maximum(z[..., 0], 0.0)
        return z

    def z_problem(self, z: np.ndarray) -> str | None:
        return RANGE.z_problem(z[:1]) or BEARING.z_problem(z[1:])

    def z_valid(self, z: np.ndarray) -> np.ndarray:
        return RANGE.z_valid(z[:, :1]) & BEARING.z_valid(z[:, 1:])

    def noise_from_yaml(self, spec: Mapping[str, Any], d: int, key: str) -> np.ndarray:
        s_r = sigma_from_yaml(spec.get("sigma_range"), f"{key}.sigma_range")
        s_b = sigma_from_yaml(spec.get("sigma_bearing"), f"{key}.sigma_bearing")
        return np.diag([s_r**2, s_b**2])

    def noise_to_yaml(self, cov: np.ndarray) -> dict[str, Any]:
        return {"sigma_range": float(np.sqrt(cov[0, 0])), "sigma_bearing": float(np.sqrt(cov[1, 1]))}


MODEL = RangeBearingModel()
