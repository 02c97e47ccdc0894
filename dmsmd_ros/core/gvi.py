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

import numpy as np


def natural_gradient_step(
    info_v: np.ndarray,
    mu_v: np.ndarray,
    expected_gradient: np.ndarray,
    expected_neg_hessian: np.ndarray,
    alpha: float = 1.0,
) -> tuple[np.ndarray, np.ndarray]:
    """``(Omega+, eta+)`` of one GVI step from the pooled ``v = N(mu_v, Omega_v^-1)``.

    ``Omega+ = Omega_v + alpha P`` and ``eta+ = Omega+ mu_v + alpha g``, i.e.
    ``mu+ = mu_v + (Omega+)^-1 alpha g`` without a solve.  ``info_v`` and ``P`` are
    matrices (dense Gaussians) or vectors (diagonal Gaussians: the diagonal of the
    information and of ``-E[Hess]``); ``g`` and ``mu_v`` are vectors.
    """
    info = info_v + alpha * expected_neg_hessian
    if info.ndim == 1:
        eta = info * mu_v + alpha * expected_gradient
    else:
        eta = info @ mu_v + alpha * expected_gradient
    return info, eta
