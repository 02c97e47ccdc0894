"""The batch MAP reference: the best any estimator can do with the same data.

``x* = argmax p(x) prod_t prod_(i->j) q(z_ijt | x_i, x_j)^alpha_t`` over every position, with
every measurement of steps ``0..T-1`` and a prior that does not depend on any algorithm's start
(DESIGN.md §10): the scenario's prior (weak ``lambda0 I`` at the prior mean, strong
``anchor_information I`` at each anchor), except that a measurement-derived prior mean
(``multilateration``, the start of the runs) is replaced by the weak prior at the anchors'
centroid — the runs' prior is centred on their own start with up to ``1/s^2`` of information, and a
reference centred there would be pulled towards a folded start.  A nonlinear least-squares
problem in whitened residuals, solved by ``scipy.optimize.least_squares`` (trust region, sparse
Jacobian from each model's analytic ``dh/dx``).  For relative positions it is the posterior mean,
one linear solve (:func:`dmsmd_ros.core.algorithms.centralized.posterior`).

Range-only and bearing-only problems can have several local optima (folded or mirrored
networks); :func:`batch_map` starts from the truth by default and from any further ``starts``
(the runs' start and end points, say) and keeps the best cost, which makes it the reference
"best achievable" line.  ``rival_cost`` is the best cost of a distinct optimum it met (positions
more than :data:`DISTINCT` apart somewhere): a rival within a few units of the best is a layout the
data cannot decide (a near-flip), whatever the estimator.

With a robust loss (``scenario.gvi.loss``, :mod:`dmsmd_ros.core.robust`) the objective is
``sum_t alpha_t sum_a rho(e_ta)`` over every measurement of every step (the loss is not quadratic, so
the measurements of an edge cannot be averaged first), solved on the residuals
``sqrt(alpha_t) sign(e) sqrt(2 rho(e))`` (:meth:`~dmsmd_ros.core.robust.Loss.root`).
"""

from __future__ import annotations

from collections.abc import Sequence
from dataclasses import dataclass, replace

import numpy as np
import scipy.sparse as sp
from scipy.optimize import least_squares

from .algorithms import centralized
from .scenario import Scenario

#: two optima are distinct when some agent differs by more than this (metres)
DISTINCT = 0.5


@dataclass(frozen=True)
class MapEstimate:
    positions: np.ndarray  # (n, d)
    cost: float  # 1/2 sum of squared whitened residuals at the optimum
    success: bool
    message: str
    rival_cost: float | None = None  # the best cost of a distinct optimum found from another start
    starts: int = 1


def reference_scenario(scenario: Scenario) -> Scenario:
    """The scenario with the prior of the reference: a measurement-derived prior mean replaced by the
    weak prior at the anchors' centroid (any other prior kept)."""
    prior = scenario.prior
    if prior.kind(scenario.models) != "multilateration" and prior.points is None:
        return scenario
    return scenario.with_options(prior=replace(prior, mean="centroid", points=None, point_information=None))


def _whitening(scenario: Scenario) -> np.ndarray:
    """``S_k`` with ``S_k^T S_k = W_k`` per directed edge (padded like the noise), ``(E, M, M)``."""
    from .robust import whitening

    return whitening(scenario.noise_information)


def sufficient_measurements(scenario: Scenario, z: np.ndarray) -> tuple[np.ndarray, float]:
    """``(z_bar (E, M), A)``: the step-size-weighted mean measurement of every edge and ``A = sum_t alpha_t``.

    ``sum_t alpha_t ||z_t - h||^2_W = A ||z_bar - h||^2_W + const``, so the MAP needs only these.
    Angle components are averaged as offsets from each edge's circular mean, which is exact as
    long as no measurement lies more than ``pi - |z_bar - h|`` from that mean (with a bearing
    noise of 0.5 rad, a six-sigma event).
    """
    steps = len(z)
    alphas = np.array([scenario.alpha(t) for t in range(steps)])
    total = float(alphas.sum())
    z_bar = np.einsum("t,tem->em", alphas, z) / total
    for model, ks in scenario.model_groups:
        for c, angular in enumerate(model.angular):
            if angular:
                a = z[:, ks, c]
                centre = np.arctan2(np.sin(a).mean(axis=0), np.cos(a).mean(axis=0))
                offsets = _wrap(a - centre)
                z_bar[ks, c] = _wrap(centre + np.einsum("t,tk->k", alphas, offsets) / total)
    return z_bar, total


def _wrap(a: np.ndarray) -> np.ndarray:
    from .likelihoods import wrap_angle

    return wrap_angle(a)


def batch_map(scenario: Scenario, z: np.ndarray, *, x0: np.ndarray | None = None,
              starts: Sequence[np.ndarray] = (), max_nfev: int = 500, tol: float = 1e-14) -> MapEstimate:
    """The MAP positions given the measurements ``z`` (``(T, E, M)``), started from ``x0`` (default: the
    true positions) and from each of ``starts``; the best cost wins (module docstring)."""
    scenario = reference_scenario(scenario)
    solve = _problem(scenario, z, max_nfev, tol)
    found = [solve(scenario.positions if x0 is None else np.asarray(x0, dtype=float))]
    found += [solve(np.asarray(x, dtype=float)) for x in starts]
    best = min(found, key=lambda m: m.cost)
    rivals = [m.cost for m in found if np.abs(m.positions - best.positions).max() > DISTINCT]
    return replace(best, rival_cost=min(rivals) if rivals else None, starts=len(found))


def _problem(scenario: Scenario, z: np.ndarray, max_nfev: int, tol: float):
    """The least-squares problem of :func:`batch_map`: a function from a start to its optimum."""
    n, d = scenario.n, scenario.d
    e = scenario.directed_edges
    prior = centralized.prior(scenario)
    lam = np.diag(prior.info).copy()  # diagonal prior: weak everywhere, strong on the anchors
    prior_mean = prior.eta / lam
    sqrt_lam = np.sqrt(lam)
    loss = scenario.gvi.loss
    groups = []  # per model: edges of each row, m, columns, whitening, z, weight outside the loss
    if loss.robust:  # every measurement of every step (module docstring)
        white = _whitening(scenario)
        alphas = np.array([scenario.alpha(t) for t in range(len(z))])
        for model, ks in scenario.model_groups:
            m = model.z_dim(d)
            rows_k = np.tile(ks, len(z))
            cols = np.concatenate([e[rows_k, :1] * d + np.arange(d), e[rows_k, 1:] * d + np.arange(d)], axis=1)
            groups.append((model, rows_k, m, cols, white[rows_k, :m, :m], z[:, ks, :m].reshape(-1, m),
                           np.repeat(np.sqrt(alphas), len(ks))))
    else:
        z_bar, total = sufficient_measurements(scenario, z) if len(z) else (np.zeros_like(z[0:1].sum(0)), 0.0)
        white = np.sqrt(total) * _whitening(scenario)
        for model, ks in scenario.model_groups:
            m = model.z_dim(d)
            cols = np.concatenate([e[ks, :1] * d + np.arange(d), e[ks, 1:] * d + np.arange(d)], axis=1)  # (K, 2d)
            groups.append((model, ks, m, cols, white[ks, :m, :m], z_bar[ks, :m], np.ones(len(ks))))
    rows_total = n * d + sum(len(ks) * m for _, ks, m, *_ in groups)
    dense = n * d <= 400

    def residuals(x: np.ndarray) -> np.ndarray:
        pos = x.reshape(n, d)
        out = [sqrt_lam * (x - prior_mean)]
        for model, ks, _m, _cols, s, zk, wt in groups:
            r = model.residual(zk, model.predict(pos[e[ks, 0]], pos[e[ks, 1]]))  # (K, m)
            ew = np.einsum("kab,kb->ka", s, r)
            out.append((wt[:, None] * (loss.root(ew)[0] if loss.robust else ew)).ravel())
        return np.concatenate(out)

    def jacobian(x: np.ndarray) -> sp.csr_matrix | np.ndarray:
        pos = x.reshape(n, d)
        rows = [np.arange(n * d)]
        cols_l = [np.arange(n * d)]
        vals = [sqrt_lam]
        offset = n * d
        for model, ks, m, cols, s, zk, wt in groups:
            jac = -np.einsum("kab,kbc->kac", s, model.jacobian(pos[e[ks, 0]], pos[e[ks, 1]]))  # (K, m, 2d)
            if loss.robust:
                r = model.residual(zk, model.predict(pos[e[ks, 0]], pos[e[ks, 1]]))
                jac = loss.root(np.einsum("kab,kb->ka", s, r))[1][..., None] * jac
            jac = wt[:, None, None] * jac
            r_idx = offset + np.arange(len(ks) * m).reshape(len(ks), m)
            rows.append(np.broadcast_to(r_idx[..., None], jac.shape).ravel())
            cols_l.append(np.broadcast_to(cols[:, None, :], jac.shape).ravel())
            vals.append(jac.ravel())
            offset += len(ks) * m
        out = sp.csr_matrix((np.concatenate(vals), (np.concatenate(rows), np.concatenate(cols_l))),
                            shape=(rows_total, n * d))
        return out.toarray() if dense else out

    def solve(start: np.ndarray) -> MapEstimate:
        res = least_squares(residuals, start.ravel(), jac=jacobian, method="trf",
                            tr_solver="exact" if dense else "lsmr", x_scale="jac", ftol=tol, xtol=tol, gtol=tol,
                            max_nfev=max_nfev)
        return MapEstimate(res.x.reshape(n, d), float(res.cost), bool(res.success), str(res.message))

    return solve
