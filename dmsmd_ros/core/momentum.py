"""Heavy-ball pooling: pooling rounds with momentum (the pooling option ``momentum``).

A pooling round adds to agent i's information pair the increment
``Delta_i = sum_j A_ij E_ij (M_ji - M_ij) E_ij^T`` (and the same for eta; :mod:`.algorithms.marginal`;
in full-state form ``Delta_i = sum_j A_ij (p_j - p_i)``).  Heavy-ball pooling keeps the increment it
last applied, the *velocity* ``V_i``, and applies

    V_i <- beta V_i + gamma Delta_i,        (Lambda_i, eta_i) <- (Lambda_i, eta_i) + V_i

with over-relaxation ``gamma`` and momentum ``beta`` (``gamma = 1, beta = 0``: the plain round).
The messages are the same marginals as before; the velocity stays with the agent.

*The sums are kept.*  ``sum_i E_i Delta_i E_i^T = 0`` with every message present (the terms of
``(i, j)`` and ``(j, i)`` cancel: ``A`` is symmetric and ``S_ij = S_ji``), so by induction from
``V = 0`` the velocities sum to zero and every round keeps ``S = sum_i E_i Lambda_i E_i^T`` and
``s = sum_i E_i eta_i``.  Consensus on measurements' argument (:mod:`.algorithms.marginal`,
"Consensus on measurements") then holds unchanged: ``S(t) = c Lambda_c(t)``, ``s(t) = c eta_c(t)``,
and the marginal consensus manifold's mean is the centralized posterior mean.

*What momentum buys.*  In full-state form a round is linear; in the eigenvectors of ``A`` (eigenvalue
``lambda``) a disagreement obeys Polyak's heavy-ball recursion

    e_{k+1} = (1 + gamma (lambda - 1) + beta) e_k - beta e_{k-1},    e_1 = (1 + gamma (lambda - 1)) e_0,

whose slowest mode contracts by about ``1 - gamma (1 - lambda_2) / (1 - beta)`` per round instead of
``lambda_2``, the fast modes paying with oscillations.  With one round per step, agent m's
measurement of age k counts ``n p_k(A)_im`` times at agent i (``p_k`` the polynomial above, ``p_0 = 1``),
where the centralized posterior counts it once; the error of those weights over all agents and ages,
``sum_k sum_{i,m} (n p_k(A)_im - 1)^2 = n^2 sum_k ||p_k(A) - 11^T / n||_F^2 = n^2 sum_{lambda != 1} H(lambda)``,
is what keeps the estimates from the centralized one (full-state form; the marginal form behaves
alike): ``H(lambda) = sum_k p_k(lambda)^2`` is the squared H2 norm of the mode (:func:`mode_energy`,
closed form of a second-order filter).  ``momentum: auto``
(:func:`heavy_ball`) minimizes ``sum_{lambda != 1} H(lambda)`` over ``gamma`` in ``[1, 1 / (1 - min_i A_ii)]``
(the over-relaxed weights ``I + gamma (A - I)`` stay non-negative, so the plain round stays a convex
pooling) and ``beta`` in ``[0, 0.9]``; every agent computes it from the scenario's weights.  On the
complete graph with ``A = 11^T / n`` every ``lambda != 1`` is 0 and the minimum is ``gamma = 1,
beta = 0``: no momentum, consensus on measurements stays exact there.  The criterion weighs every
agent's measurement alike; where the estimate of a position depends on a few measurements only
(trees, where it is the path to the anchor) momentum can raise the gap — the benchmark
``bench scale`` measures it per graph.

*Positive definiteness.*  The velocity is indefinite in general; a round whose result is not
positive definite (a Cholesky factorization fails) falls back, for that agent, to the plain round
and a zero velocity (which breaks the invariant by that agent's velocity; counted by the engines).
The anchors' strong priors are split among their holders (:func:`dmsmd_ros.core.algorithms.base.split_prior`):
held by the anchor agent alone, c times, they would make the first rounds overshoot by about
``c beta`` times the anchor information into an indefinite matrix.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np
import scipy.sparse as sp

#: the largest momentum ``auto`` considers, and the resolution of its grid
AUTO_MAX_MOMENTUM = 0.9
_GRID = 46
_RELAXATIONS = 12


@dataclass(frozen=True)
class HeavyBall:
    """Over-relaxation ``gamma`` and momentum ``beta`` of the pooling rounds (``(1, 0)``: plain)."""

    relaxation: float = 1.0
    momentum: float = 0.0

    @property
    def active(self) -> bool:
        return self.relaxation != 1.0 or self.momentum != 0.0


PLAIN = HeavyBall()


def mode_energy(lam: np.ndarray, relaxation: float, momentum: float) -> np.ndarray:
    """``H(lambda) = sum_{k >= 0} p_k(lambda)^2`` of the heavy-ball recursion (module docstring) with
    ``p_0 = 1``: the transfer function ``(1 - beta z^-1) / (1 - a z^-1 + beta z^-2)``, ``a = lambda' + beta``,
    ``lambda' = 1 + gamma (lambda - 1)``, whose squared H2 norm is
    ``((1 + beta^2)(1 + beta) - 2 beta a) / ((1 - beta)((1 + beta)^2 - a^2))`` (inf where unstable)."""
    b = float(momentum)
    a = 1.0 + relaxation * (np.asarray(lam, dtype=float) - 1.0) + b
    den = (1.0 - b) * ((1.0 + b) ** 2 - a**2)
    with np.errstate(divide="ignore", invalid="ignore"):
        out = ((1.0 + b * b) * (1.0 + b) - 2.0 * b * a) / den
    return np.where((den > 0) & (b < 1.0), out, np.inf)


def heavy_ball(weights: sp.spmatrix | np.ndarray) -> HeavyBall:
    """``momentum: auto``: the over-relaxation and momentum minimizing ``sum_{lambda != 1} H(lambda)`` over
    the eigenvalues of the pooling weights (module docstring); ``(1, 0)`` when nothing beats the plain round."""
    a = weights.toarray() if sp.issparse(weights) else np.asarray(weights, dtype=float)
    lam = np.sort(np.linalg.eigvalsh(0.5 * (a + a.T)))[:-1]  # without the consensus eigenvalue 1
    if len(lam) == 0:
        return PLAIN
    top = 1.0 / max(1.0 - float(np.min(np.diag(a))), 1e-12)
    best, choice = float(np.sum(mode_energy(lam, 1.0, 0.0))), PLAIN
    for gamma in np.linspace(1.0, max(top, 1.0), _RELAXATIONS):
        for beta in np.linspace(0.0, AUTO_MAX_MOMENTUM, _GRID):
            value = float(np.sum(mode_energy(lam, float(gamma), float(beta))))
            if value < best * (1 - 1e-12):
                best, choice = value, HeavyBall(float(gamma), float(beta))
    return choice


def resolve(option: str | float, weights: sp.spmatrix | np.ndarray) -> HeavyBall:
    """The ``momentum`` option as over-relaxation and momentum: a number is ``(1, beta)``; ``auto``
    is :func:`heavy_ball` of the weights."""
    if option == "auto":
        return heavy_ball(weights)
    return HeavyBall(1.0, float(option)) if float(option) else PLAIN


__all__ = ["AUTO_MAX_MOMENTUM", "PLAIN", "HeavyBall", "heavy_ball", "mode_energy", "resolve"]
