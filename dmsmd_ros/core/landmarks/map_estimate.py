"""The batch MAP of a landmark problem: every sighting at once, by an independent optimizer.

``l* = argmin  sum_k alpha_t(k) sum_a rho(e_ka) + 1/2 sum_v lambda_v ||l_v - m_v||^2`` with
``e_k = S (z_k ⊖ h(p_k, l_v(k)))`` the whitened residual of sighting k (``S^T S = R^-1``), ``rho`` the
problem's loss (:mod:`dmsmd_ros.core.robust`), ``alpha_t`` the step size of its window, and the prior
of the centralized run (``prior="run"``: the points and information of
:attr:`~.problem.LandmarkProblem.initial_points`) or only the weak ``prior.information`` at the same
points (``prior="weak"``: a prior no algorithm's start depends on).

Solved by ``scipy.optimize.least_squares`` (trust region reflective, its LSMR subproblem solver on
the sparse Jacobian: each sighting touches one landmark) on residuals ``f`` with
``f^2 / 2 = rho(e)``: ``f = sign(e) sqrt(2 rho(e))``, ``df/de = |psi(e)| / |f|`` (``sqrt(rho''(0))``
at ``e = 0``) — the robust objective itself, not the iteratively reweighted approximation the GVI
update uses.  From several starts (:func:`batch_map`): the first-sighting points and ``restarts``
random perturbations of them; the best cost is kept and every start's cost reported.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np
import scipy.sparse as sp
from scipy.optimize import least_squares

from ..robust import Loss, whitening
from .problem import LandmarkProblem

PRIORS = ("run", "weak")


@dataclass(frozen=True)
class LandmarkMap:
    positions: np.ndarray  # (L, d)
    cost: float  # the objective at the optimum
    costs: tuple[float, ...]  # at the optimum of every start
    success: bool
    message: str


def objective(problem: LandmarkProblem, prior: str = "run", loss: Loss | None = None):
    """``(residuals(x), jacobian(x), prior point)``: the MAP's residual function over the flattened landmarks."""
    if prior not in PRIORS:
        raise ValueError(f"prior must be one of {', '.join(PRIORS)}, got {prior!r}")
    obs = problem.observations
    model = problem.measurement_model
    loss = problem.gvi.loss if loss is None else loss
    points, info = problem.initial_points
    if prior == "weak":
        info = np.full_like(info, problem.prior.information)
    d, n_lm, m = problem.d, problem.n_landmarks, obs.z.shape[1]
    sqrt_lam = np.repeat(np.sqrt(info), d)
    mean = points.ravel()
    alphas = np.array([problem.step_size.alpha(t) for t in range(problem.steps)])[problem.windows.step_of_measurement]
    s = whitening(np.linalg.inv(problem.noise_cov))
    sqrt_a = np.sqrt(alphas)[:, None]
    rows = len(obs) * m
    cols = (obs.variables[:, None] * d + np.arange(d))  # (N, d)

    def whitened(x: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
        lm = x.reshape(n_lm, d)[obs.variables]
        return np.einsum("ab,kb->ka", s, model.residual(obs.z, model.predict(obs.poses, lm))), lm

    def residuals(x: np.ndarray) -> np.ndarray:
        e, _ = whitened(x)
        f, _ = loss.root(e)
        return np.concatenate([sqrt_lam * (x - mean), (sqrt_a * f).ravel()])

    diag = np.arange(n_lm * d)
    r_idx = np.broadcast_to((n_lm * d + np.arange(rows).reshape(len(obs), m))[:, :, None], (len(obs), m, d))
    c_idx = np.broadcast_to(cols[:, None, :], (len(obs), m, d))
    row_all = np.concatenate([diag, r_idx.ravel()])
    col_all = np.concatenate([diag, c_idx.ravel()])

    def jacobian(x: np.ndarray) -> sp.csr_matrix:
        e, lm = whitened(x)
        _, dfde = loss.root(e)
        de = -np.einsum("ab,kbc->kac", s, model.jacobian(obs.poses, lm))  # (N, m, d)
        blocks = (sqrt_a * dfde)[:, :, None] * de
        return sp.csr_matrix((np.concatenate([sqrt_lam, blocks.ravel()]), (row_all, col_all)),
                             shape=(n_lm * d + rows, n_lm * d))

    return residuals, jacobian, points


def batch_map(problem: LandmarkProblem, *, prior: str = "run", loss: Loss | None = None, restarts: int = 3,
              spread: float = 0.5, seed: int = 0, tol: float = 1e-12) -> LandmarkMap:
    """The MAP landmarks from the first-sighting points and ``restarts`` starts perturbed by
    ``N(0, spread^2)`` per coordinate (seeded); the best of them (module docstring)."""
    residuals, jacobian, points = objective(problem, prior, loss)
    rng = np.random.default_rng(seed)
    starts = [points.ravel()] + [points.ravel() + rng.normal(0.0, spread, points.size) for _ in range(restarts)]
    best, costs = None, []
    for x0 in starts:
        res = least_squares(residuals, x0, jac=jacobian, method="trf", tr_solver="lsmr", x_scale="jac", ftol=tol,
                            xtol=tol, gtol=tol, max_nfev=200)
        costs.append(float(res.cost))
        if best is None or res.cost < best.cost:
            best = res
    return LandmarkMap(best.x.reshape(points.shape), float(best.cost), tuple(costs), bool(best.success),
                       str(best.message))
