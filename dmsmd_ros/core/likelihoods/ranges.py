"""Range ``r_ij = ||x_j - x_i|| + v``, ``v ~ N(0, sigma^2)`` — UWB radios (docs/design.md §8).

With ``delta = x_j - x_i``, ``rho = ||delta||`` and ``u = delta / rho``:
``dh/d(x_i, x_j) = [-u^T, u^T]`` and ``d2h/d delta^2 = (I - u u^T) / rho``, which on the pair is
``[[A, -A], [-A, A]]``.  The Gauss–Newton information ``J^T W J`` is positive semidefinite; the
exact ``-Hess log q`` is not where the measured range is shorter than the predicted one.
Near coincident points the direction is undefined and the second derivative (and a
bearing's Jacobian) grows like ``1/rho``: the models evaluate their derivatives at a distance
of at least :data:`MIN_DISTANCE` (1 cm, along the same direction; along the first axis at
exactly coincident points).  Cubature points of two agents that start at the same prior mean
land there, and without the floor a single point could add information of 1e20.
"""

from __future__ import annotations

from collections.abc import Mapping
from typing import Any

import numpy as np

from .base import PairModel, sigma_from_yaml

#: the shortest distance at which the range and bearing derivatives are evaluated (metres; see above)
MIN_DISTANCE = 0.01


def _delta(xi: np.ndarray, xj: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """``delta = x_j - x_i`` and its length, lengthened to :data:`MIN_DISTANCE` where shorter."""
    delta = xj - xi
    rho = np.sqrt(np.einsum("...a,...a->...", delta, delta))
    small = rho < MIN_DISTANCE
    if np.any(small):
        unit = np.eye(delta.shape[-1])[0]
        direction = np.where((rho > 0)[..., None], delta / np.where(rho > 0, rho, 1.0)[..., None], unit)
        delta = np.where(small[..., None], direction * MIN_DISTANCE, delta)
        rho = np.where(small, MIN_DISTANCE, rho)
    return delta, rho


class RangeModel(PairModel):
    name = "range"
    code = 2
    min_anchors = 3
    anchor_reason = "ranges fix neither translation, rotation nor reflection: 3 non-collinear anchors are needed"
    parameter_keys = ("sigma",)

    def z_dim(self, d: int) -> int:
        return 1

    def predict(self, xi: np.ndarray, xj: np.ndarray) -> np.ndarray:
        return _delta(xi, xj)[1][..., None]

    def jacobian(self, xi: np.ndarray, xj: np.ndarray) -> np.ndarray:
        return self.predict_and_jacobian(xi, xj)[1]

    def predict_and_jacobian(self, xi: np.ndarray, xj: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
        delta, rho = _delta(xi, xj)
        u = delta / rho[..., None]
        return rho[..., None], np.concatenate([-u, u], axis=-1)[..., None, :]

    def second_derivatives(self, xi: np.ndarray, xj: np.ndarray) -> np.ndarray:
        delta, rho = _delta(xi, xj)
        d = delta.shape[-1]
        u = delta / rho[..., None]
        a = (np.eye(d) - u[..., :, None] * u[..., None, :]) / rho[..., None, None]
        top = np.concatenate([a, -a], axis=-1)
        return np.concatenate([top, -top], axis=-2)[..., None, :, :]

    def information_bound(self, w: np.ndarray, exact: bool) -> float | None:
        """``2 w``: in ``delta = x_j - x_i`` the Gauss–Newton term is ``w u u^T`` and the exact
        ``-Hess log q = w [u u^T + (rho - z)/rho (I - u u^T)]`` has no eigenvalue above ``w`` for
        ``z >= 0``; the pair ``[-I, I]`` doubles it."""
        return 2.0 * float(w[0, 0])

    def sample(self, xi: np.ndarray, xj: np.ndarray, noise_chol: np.ndarray, w: np.ndarray) -> np.ndarray:
        """A range draw floored at 0: a radio reports no negative distance, and the agents reject one
        (:meth:`z_problem`).  The likelihood stays the model's Gaussian, misspecified only for pairs
        within a few sigma of each other."""
        return np.maximum(super().sample(xi, xj, noise_chol, w), 0.0)

    def z_problem(self, z: np.ndarray) -> str | None:
        if z[0] < 0:
            return f"a range must be non-negative, got {float(z[0])!r}"
        return None

    def z_valid(self, z: np.ndarray) -> np.ndarray:
        return z[:, 0] >= 0

    def noise_from_yaml(self, spec: Mapping[str, Any], d: int, key: str) -> np.ndarray:
        return np.array([[sigma_from_yaml(spec.get("sigma"), f"{key}.sigma") ** 2]])

    def noise_to_yaml(self, cov: np.ndarray) -> dict[str, Any]:
        return {"sigma": float(np.sqrt(cov[0, 0]))}


MODEL = RangeModel()
