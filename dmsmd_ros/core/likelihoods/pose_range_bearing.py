"""Range and bearing from a known sensor pose to an unknown point — a camera sighting a landmark.

With the sensor pose ``p = (x, y, theta)`` known and the point ``l`` unknown (DESIGN.md §10):

    h(p, l) = ( ||l - (x, y)||,  atan2(l_y - y, l_x - x) - theta ) + v,   v ~ N(0, diag(s_r^2, s_b^2))

the bearing counter-clockwise from the sensor's heading, its residual wrapped to (-pi, pi].  It is
the agent-to-agent :mod:`.range_bearing` model with ``x_i`` the sensor's position, minus the
heading in the bearing: the derivatives with respect to ``l`` are that model's ``x_j`` blocks
(``dh/dl = [u^T; [-dy, dx] / rho^2]``), and the same distance floor applies.  The measurement
depends on ``l`` alone, so a GVI update takes its expectations over the ``d``-dimensional marginal
of ``l`` (:mod:`dmsmd_ros.core.gvi`).
"""

from __future__ import annotations

from collections.abc import Mapping
from typing import Any

import numpy as np

from .base import KnownPoseModel, wrap_angle
from .range_bearing import MODEL as RANGE_BEARING
from .ranges import _delta


class PoseRangeBearingModel(KnownPoseModel):
    name = "pose_range_bearing"
    code = 5
    angular = (False, True)
    parameter_keys = RANGE_BEARING.parameter_keys

    def z_dim(self, d: int) -> int:
        return RANGE_BEARING.z_dim(d)

    def predict(self, pose: np.ndarray, point: np.ndarray) -> np.ndarray:
        delta, rho = _delta(pose[..., :2], point)
        bearing = np.arctan2(delta[..., 1], delta[..., 0]) - pose[..., 2]
        return np.stack(np.broadcast_arrays(rho, wrap_angle(bearing)), axis=-1)

    def jacobian(self, pose: np.ndarray, point: np.ndarray) -> np.ndarray:
        """``[u^T; [-dy, dx] / rho^2]``, the x_j blocks of :mod:`.range_bearing`'s Jacobian."""
        delta, rho = _delta(pose[..., :2], point)
        u = delta / rho[..., None]
        g = np.stack([-u[..., 1], u[..., 0]], axis=-1) / rho[..., None]
        return np.stack([u, g], axis=-2)

    def second_derivatives(self, pose: np.ndarray, point: np.ndarray) -> np.ndarray:
        return RANGE_BEARING.second_derivatives(pose[..., :2], point)[..., 2:, 2:]

    def initial_point(self, pose: np.ndarray, z: np.ndarray) -> np.ndarray:
        """``(x, y) + r (cos(theta + b), sin(theta + b))``."""
        a = pose[..., 2] + z[..., 1]
        return pose[..., :2] + z[..., :1] * np.stack([np.cos(a), np.sin(a)], axis=-1)

    def sample(self, pose: np.ndarray, point: np.ndarray, noise_chol: np.ndarray, w: np.ndarray) -> np.ndarray:
        """The range floored at 0, as the agent-to-agent model's."""
        z = super().sample(pose, point, noise_chol, w)
        z[..., 0] = np.maximum(z[..., 0], 0.0)
        return z

    def z_problem(self, z: np.ndarray) -> str | None:
        return RANGE_BEARING.z_problem(z)

    def z_valid(self, z: np.ndarray) -> np.ndarray:
        return RANGE_BEARING.z_valid(z)

    def pose_problem(self, pose: np.ndarray) -> str | None:
        if pose.shape != (3,) or not np.all(np.isfinite(pose)):
            return "a sensor pose is three finite numbers (x, y, heading)"
        return None

    def noise_from_yaml(self, spec: Mapping[str, Any], d: int, key: str) -> np.ndarray:
        return RANGE_BEARING.noise_from_yaml(spec, d, key)

    def noise_to_yaml(self, cov: np.ndarray) -> dict[str, Any]:
        return RANGE_BEARING.noise_to_yaml(cov)


MODEL = PoseRangeBearingModel()
