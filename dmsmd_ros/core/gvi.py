"""The Gaussian variational (GVI) likelihood update — paper Sec. VII, DESIGN.md §8.

For a likelihood ``q(z | x)`` without a closed-form Bayes update, one step replaces
the pooled Gaussian ``v = N(mu_v, Omega_v^-1)`` by

    Omega+ = Omega_v - alpha E_v[ Hess_x log q(z | x) ]
    mu+    = mu_v + (Omega+)^-1 alpha E_v[ grad_x log q(z | x) ]

(one natural-gradient step of the variational objective ``KL(p || v q^alpha)``
from ``p = v``).  The paper prints ``(Omega_v)^-1`` in the mean update; ``Omega+``
is used here, because only then is the step exact Bayes for a linear-Gaussian
likelihood ``z = H x + e``, ``e ~ N(0, W^-1)``.  There

    E_v[grad log q] = H^T W (z - H mu_v),      -E_v[Hess log q] = H^T W H,

so ``Omega+ = Omega_v + alpha H^T W H`` and

    mu+ = mu_v + (Omega_v + alpha H^T W H)^-1 alpha H^T W (z - H mu_v),

the Kalman / Bayes posterior mean of the tempered likelihood; in information form
``eta+ = Omega+ mu+ = Omega+ mu_v + alpha g = eta_v + alpha H^T W z`` — the closed
form :func:`~dmsmd_ros.core.gaussian.linear_gaussian_update` (a test checks 1e-10).
The authors' mapping code and the recursive variational Gaussian approximation
(R-VGA, Lambert et al.) use the same form.

This module holds the step itself, shared by every likelihood model: the dense form
for the localization beliefs and the diagonal form for the mapping weights
(Lemma ``dgvis``).  The models supply the expectations ``g = E_v[grad log q]`` and
``P = -E_v[Hess log q]`` (or its Gauss-Newton / PSD-safeguarded form).
"""

from __future__ import annotations

from dataclasses import dataclass
from typing import Any

import numpy as np

from .robust import GAUSSIAN, Loss, loss_from_yaml


def natural_gradient_step(
    info_v: np.ndarray,
    mu_v: np.ndarray,
    expected_gradient: np.ndarray,
    expected_neg_hessian: np.ndarray,
    alpha: float = 1.0,
    eta_v: np.ndarray | None = None,
) -> tuple[np.ndarray, np.ndarray]:
    """``(Omega+, eta+)`` of one GVI step from the pooled ``v = N(mu_v, Omega_v^-1)``.

    ``Omega+ = Omega_v + alpha P`` and ``eta+ = Omega+ mu_v + alpha g``, i.e.
    ``mu+ = mu_v + (Omega+)^-1 alpha g`` without a solve.  ``info_v`` and ``P`` are
    matrices (dense Gaussians) or vectors (diagonal Gaussians: the diagonal of the
    information and of ``-E[Hess]``); ``g`` and ``mu_v`` are vectors.  With ``eta_v``
    (``= Omega_v mu_v``) the vector is formed as ``eta_v + alpha (P mu_v + g)`` — the same
    number without multiplying ``Omega_v`` back (the localization beliefs do this: their
    ``eta_v`` is exact, ``mu_v`` a solve).
    """
    info = info_v + alpha * expected_neg_hessian
    diagonal = info.ndim == 1
    if eta_v is not None:
        p_mu = expected_neg_hessian * mu_v if diagonal else expected_neg_hessian @ mu_v
        return info, eta_v + alpha * (p_mu + expected_gradient)
    eta = info * mu_v if diagonal else info @ mu_v
    return info, eta + alpha * expected_gradient


# ---------------------------------------------------------------------------------------------
# the localization models: expectations over the pooled Gaussian's marginal on each measured pair

HESSIANS = ("gauss_newton", "exact_psd")


@dataclass(frozen=True)
class GviOptions:
    """How the expectations are taken.

    * ``rule`` — the cubature rule (:mod:`~dmsmd_ros.core.cubature`) over the 4-D marginal on
      ``(x_i, x_j)``;
    * ``hessian`` — ``gauss_newton``: ``P = E[J^T W J]``, positive semidefinite by construction;
      ``exact_psd``: ``P = -E[Hess log q]`` with each measurement's ``P`` projected onto the
      positive semidefinite cone (negative eigenvalues set to zero);
    * ``iterations`` — 1 is the paper's explicit step; ``k > 1`` repeats it with the
      expectations under the new Gaussian ``q_k`` (iterated GVI, towards the fixed point of the
      variational objective): ``Omega_{k+1} = Omega_v + alpha P(q_k)``,
      ``eta_{k+1} = Omega_v mu_v + alpha (P(q_k) mu_k + g(q_k))``;
    * ``loss`` — the likelihood's loss on the whitened residual (:mod:`~dmsmd_ros.core.robust`):
      ``gaussian`` (the default), ``huber`` or ``student_t``, for every nonlinear model.  The same
      expectations by the same cubature: ``g = E[J^T S^T psi(e)]``; ``P`` the reweighted
      Gauss–Newton ``E[J^T S^T diag(w(e)) S J]`` (PSD by construction) or, with ``exact_psd``, the
      PSD projection of ``-E[Hess log q]`` (the Student-t Hessian is indefinite in its tails).
    """

    rule: str = "spherical_radial"
    hessian: str = "gauss_newton"
    iterations: int = 1
    loss: Loss = GAUSSIAN

    def __post_init__(self) -> None:
        from .cubature import RULES

        if not isinstance(self.loss, Loss):
            object.__setattr__(self, "loss", loss_from_yaml(self.loss))

        if self.rule not in RULES:
            raise ValueError(f"gvi rule {self.rule!r} is unknown; choose one of {', '.join(RULES)}")
        if self.hessian not in HESSIANS:
            raise ValueError(f"gvi hessian {self.hessian!r} is unknown; choose one of {', '.join(HESSIANS)}")
        if not (isinstance(self.iterations, int) and 1 <= self.iterations <= 100):
            raise ValueError(f"gvi iterations must be an integer in 1..100, got {self.iterations!r}")


def psd_projection(p: np.ndarray) -> np.ndarray:
    """Stacked symmetric matrices with their negative eigenvalues set to zero."""
    vals, vecs = np.linalg.eigh(0.5 * (p + np.swapaxes(p, -1, -2)))
    return np.einsum("...ak,...k,...bk->...ab", vecs, np.clip(vals, 0.0, None), vecs)


def expected_terms(model, z: np.ndarray, w: np.ndarray, mean: np.ndarray, cov: np.ndarray,
                   options: GviOptions, known: np.ndarray | None = None) -> tuple[np.ndarray, np.ndarray]:
    """``g = E[grad log q]`` ``(M, u)`` and ``P`` ``(M, u, u)`` of ``M`` measurements of one
    model under ``N(mean, cov)`` on the variables they measure (``mean (M, u)``, ``cov (M, u, u)``:
    ``u = 2d`` for a pair, ``d`` for a known-pose model, whose sensor poses are ``known``)."""
    from .cubature import rule, sigma_points

    n = mean.shape[-1]
    r = rule(options.rule, n)
    pts = sigma_points(mean, cov, r)  # (M, K, u)
    xi, xj = model.arguments(pts, known)
    grad, neg_hess = model.terms(z[:, None], w[:, None], xi, xj, exact=options.hessian != "gauss_newton",
                                 loss=options.loss)
    g = np.einsum("k,mka->ma", r.weights, grad)
    p = np.einsum("k,mkab->mab", r.weights, neg_hess)
    p = psd_projection(p) if options.hessian == "exact_psd" else 0.5 * (p + np.swapaxes(p, -1, -2))
    return g, p


def pair_update(
    info_v: np.ndarray,
    eta_v: np.ndarray,
    groups: list[tuple[Any, np.ndarray, np.ndarray, np.ndarray]],
    alpha: float,
    options: GviOptions,
) -> tuple[np.ndarray, np.ndarray]:
    """GVI update of a dense Gaussian ``(info_v, eta_v)`` with measurements on pairs of its variables
    (or on one variable from a known pose).

    ``groups``: per model ``(model, idx (M, 2d) scalar indices of (x_i, x_j), z (M, m), W (M, m, m))``;
    a known-pose model's group has ``idx (M, d)`` (the measured point) and a fifth entry, the sensor
    poses ``(M, pose_dim)``.
    One Cholesky of the current information gives its mean and covariance; each measurement
    contributes ``E (alpha P) E^T`` to the information and its part of
    :func:`natural_gradient_step`'s vector.
    """
    from .gaussian import cho_solve, cholesky

    chol = cholesky(info_v)
    dim = len(eta_v)
    sol = cho_solve(chol, np.concatenate([eta_v[:, None], np.eye(dim)], axis=1))
    mu_v = sol[:, 0]
    mu, cov = mu_v, sol[:, 1:]
    info, eta = info_v, eta_v
    for k in range(options.iterations):
        g_full = np.zeros(dim)
        p_full = np.zeros((dim, dim))
        for model, idx, z, w, *known in groups:
            g, p = expected_terms(model, z, w, mu[idx], cov[idx[:, :, None], idx[:, None, :]], options,
                                  known[0] if known else None)
            # the gradient of the expansion at mu_k, evaluated at mu_v (k = 0: g itself)
            g = g + np.einsum("mab,mb->ma", p, mu[idx] - mu_v[idx]) if k else g
            np.add.at(g_full, idx, g)
            np.add.at(p_full, (idx[:, :, None], idx[:, None, :]), p)
        info, eta = natural_gradient_step(info_v, mu_v, g_full, p_full, alpha, eta_v)
        info = 0.5 * (info + info.T)
        if k + 1 < options.iterations:
            chol = cholesky(info)
            sol = cho_solve(chol, np.concatenate([eta[:, None], np.eye(dim)], axis=1))
            mu, cov = sol[:, 0], sol[:, 1:]
    return info, eta
