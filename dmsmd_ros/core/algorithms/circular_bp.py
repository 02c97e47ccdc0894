"""Circular belief propagation, Gaussian form (the paper's Lemma in Section VII).

With ``beta = gamma = kappa = 1`` and a symmetric per-edge ``alpha_ij`` in (0, 1],
agent i's message to j uses the measurement ``z_ij`` with information
``Omega_ij = alpha_t W_ij``:

    Omega^g = Omega_i,t + (1 - alpha_ij) Omega^(m)_ji,t + sum_{k != j} Omega^(m)_ki,t
    Omega^g mu^g = Omega_i,t mu_i,t + (1 - alpha_ij) Omega^(m)_ji mu^(m)_ji + sum_{k != j} ...
    Omega^(m)_ij,t+1 = Omega_ij - Omega_ij (Omega^g + Omega_ij)^-1 Omega_ij
    mu^(m)_ij,t+1 = z_ij + (Omega^(m))^-1 Omega_ij (Omega^g + Omega_ij)^-1 Omega^g mu^g

and the belief accumulates the messages as in :mod:`.gabp_online`, to which
``alpha_ij = 1`` reduces exactly.  ``options["cbp_alpha"]`` is a number (all
edges) or a mapping neighbour -> alpha; default 0.8 as in the paper's Fig. 2.
"""

from __future__ import annotations

from collections.abc import Mapping, Sequence

import numpy as np

from ..gaussian import InfoGaussian, cho_solve, cholesky, mean, symmetrize
from ..measurements import Measurement
from .base import AgentContext, Message, noise_information
from .gabp_online import OnlineBPState, accumulate, online_step
from .gabp_online import estimate as _online_estimate
from .gabp_online import init as _online_init
from .gabp_online import restart_at as _online_restart_at
from .gabp_online import stored_floats as _online_stored_floats

DEFAULT_ALPHA = 0.8


def edge_alpha(ctx: AgentContext, j: int) -> float:
    spec = ctx.options.get("cbp_alpha", DEFAULT_ALPHA)
    a = float(spec[j]) if isinstance(spec, Mapping) else float(spec)
    if not 0.0 < a <= 1.0:
        raise ValueError(f"circular BP alpha for edge ({ctx.agent_id}, {j}) must lie in (0, 1], got {a}")
    return a


def circular_message(
    omega_ij: np.ndarray, z_ij: np.ndarray, pooled: InfoGaussian
) -> tuple[np.ndarray, np.ndarray]:
    """The Lemma: message information and mean from ``Omega_ij``, ``z_ij`` and ``p^g_ij``."""
    og = pooled.info
    mu_g = mean(pooled).ravel()
    s = cholesky(og + omega_ij)
    omega_m = symmetrize(omega_ij - omega_ij @ cho_solve(s, omega_ij))
    rhs = omega_ij @ cho_solve(s, og @ mu_g)
    mu_m = z_ij + cho_solve(cholesky(omega_m), rhs)
    return omega_m, mu_m


init = _online_init
restart_at = _online_restart_at
estimate = _online_estimate
stored_floats = _online_stored_floats


def cbp_message(
    ctx: AgentContext, state: OnlineBPState, msgs: dict[int, InfoGaussian], j: int, z: Measurement, alpha_t: float
) -> InfoGaussian:
    """The Lemma's message to j: pool ``p_i``, ``(1 - alpha_ij)`` of j's message and the others'."""
    pooled = accumulate(state.belief, msgs, skip=j)
    if j in msgs:
        a = edge_alpha(ctx, j)
        back = msgs[j]
        pooled = InfoGaussian(pooled.var_ids, pooled.info + (1 - a) * back.info,
                              pooled.eta + (1 - a) * back.eta, ctx.d)
    omega_m, mu_m = circular_message(alpha_t * noise_information(z.noise_cov), z.z, pooled)
    return InfoGaussian((j,), omega_m, omega_m @ mu_m, ctx.d)


def step(
    ctx: AgentContext,
    state: OnlineBPState,
    inbox: Mapping[int, Message],
    measurements: Sequence[Measurement],
) -> tuple[OnlineBPState, list[Message]]:
    return online_step(ctx, state, inbox, measurements, cbp_message)


#: Gaussian BP messages are closed form only for the linear model
linear_only = True
name = "cbp"
