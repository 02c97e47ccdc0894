"""Full-state distributed SMD (DSMD) — the paper's eq. (dSMD) and its Gaussian form.

Every agent keeps a Gaussian over all positions.  One step t -> t+1:

1. *message generation*: send the whole ``p_i`` to every neighbour;
2. *geometric pooling*: ``v_i = prod_{j in N_i} p_j^{A_ij}``
   (``Omega^g = sum_j A_ij Omega_j``, ``eta^g = sum_j A_ij eta_j``);
3. *likelihood update* with the agent's measurements, step ``alpha_t``.

Options (``ctx.pooling``, :mod:`dmsmd_ros.core.pooling`) as in :mod:`.marginal`: ``rounds`` k
pooling rounds (:func:`combine`) before the likelihood ``l_i^(c alpha_t)`` (:func:`adapt`), the
estimate read after the last round (``pooled``) or after the likelihood (``updated``).

Consensus on measurements (``likelihood_scale: n``, ``split_prior``, ``estimate: pooled``).
Stack the agents' information pairs ``q_i = (Lambda_i, eta_i)``; a pooling round is ``q <- A q``,
linear, and the step is ``q(t+1) = A^k (q(t) + n l(t))`` read at ``q(t+1)`` (adapt then
combine; ``l_i(t)`` agent i's likelihood information).  A is doubly stochastic, so the average
``q_bar`` obeys ``q_bar(t+1) = q_bar(t) + sum_i l_i(t)`` from ``q_bar(0)`` = the centralized prior
(split): ``q_bar(t)`` is the centralized posterior, information and vector.  The disagreement
``q_i - q_bar`` is driven by ``n (l_i - l_bar)`` and contracted by the SLEM of ``A^k``: it stays
``O(n / (1 - SLEM^k))`` — for the information a constant, for the vector a stationary noise — while
``q_bar`` grows like t.  So every agent's information is ``Lambda_c(t) + O(1)`` (its covariance
tends to the centralized one) and its mean is ``mu_c + O(1/t)``: asymptotically efficient
(gap / centralized error ``~ 1/sqrt(t)``) with one exchange per step.  The marginal form and its
derivation are in :mod:`.marginal`; on the complete graph the two are one algorithm.
"""

from __future__ import annotations

from collections.abc import Mapping, Sequence
from dataclasses import dataclass, replace

import numpy as np

from ..gaussian import InfoGaussian, geometric_mean
from ..measurements import Measurement, likelihood_update
from .base import (
    AgentContext,
    Message,
    StepInputError,
    check_inbox,
    check_measurements,
    check_phase,
    gaussian_floats,
    heavy_ball_round,
    noise_information,
    pooling_prior,
    reading,
)


@dataclass(frozen=True)
class FullState:
    step: int
    belief: InfoGaussian  # p_i over all n positions (v_i after a pooling round)
    round: int = 0  # pooling rounds done in this step
    velocity: tuple[np.ndarray, np.ndarray] | None = None  # momentum: the last pooling increment (info, eta)


def _all(ctx: AgentContext) -> tuple[int, ...]:
    return tuple(range(ctx.n_agents))


def _outbox(ctx: AgentContext, state: FullState) -> list[Message]:
    return [Message(ctx.agent_id, j, state.step, state.belief, state.round) for j in ctx.neighbors]


def init(ctx: AgentContext) -> tuple[FullState, list[Message]]:
    state = FullState(0, pooling_prior(ctx, _all(ctx), dict.fromkeys(_all(ctx), ctx.n_agents)))
    return state, _outbox(ctx, state)


def pool(ctx: AgentContext, state: FullState, inbox: Mapping[int, Message]) -> InfoGaussian:
    """Geometric pooling of my own and the received full estimates: ``v_i``."""
    received = [j for j in ctx.neighbors if j in inbox]
    weights = ctx.pooling_weights(received)
    gs = [state.belief]
    w = [weights[ctx.agent_id]]
    for j in received:
        g = inbox[j].gaussian
        if g.var_ids != state.belief.var_ids:
            raise StepInputError(f"agent {ctx.agent_id}: full estimate from {j} is over {g.var_ids}")
        gs.append(g)
        w.append(weights[j])
    return geometric_mean(gs, w)


def combine(ctx: AgentContext, state: FullState, inbox: Mapping[int, Message]) -> tuple[FullState, list[Message]]:
    """One pooling round with the estimates of ``(step, round)``; the outbox holds the next
    round's messages, or nothing after the last round."""
    check_phase(ctx, state, "combine")
    check_inbox(ctx, state.step, inbox, state.round)
    v, velocity = pool(ctx, state, inbox), None
    if ctx.heavy_ball.active:  # momentum (dmsmd_ros.core.momentum)
        v, velocity = heavy_ball_round(ctx, state.belief, v, state.velocity)
    new = FullState(state.step, v, state.round + 1, velocity)
    return new, (_outbox(ctx, new) if new.round < ctx.pooling.rounds else [])


def adapt(ctx: AgentContext, state: FullState,
          measurements: Sequence[Measurement]) -> tuple[FullState, list[Message]]:
    """The likelihood update of step ``state.step`` after the last pooling round."""
    check_phase(ctx, state, "adapt")
    check_measurements(ctx, measurements)
    belief = likelihood_update(state.belief, measurements, ctx.likelihood_step(state.step), noise_information,
                               ctx.gvi)
    new = FullState(state.step + 1, belief, 0, state.velocity)
    return new, _outbox(ctx, new)


def step(
    ctx: AgentContext,
    state: FullState,
    inbox: Mapping[int, Message],
    measurements: Sequence[Measurement],
) -> tuple[FullState, list[Message]]:
    """:func:`combine` then :func:`adapt` (one pooling round per step)."""
    check_phase(ctx, state, "step")
    pooled, _ = combine(ctx, state, inbox)
    return adapt(ctx, pooled, measurements)


def restart_at(ctx: AgentContext, state: FullState, step: int, round: int = 0) -> tuple[FullState, list[Message]]:
    """Keep the belief, continue from ``(step, round)`` (a rejoining agent catching up with its neighbours;
    with momentum, from rest)."""
    if not 0 <= round < ctx.pooling.rounds:
        raise StepInputError(f"agent {ctx.agent_id}: round {round} is outside 0..{ctx.pooling.rounds - 1}")
    new = replace(state, step=step, round=round, velocity=None)
    return new, _outbox(ctx, new)


estimate = reading


def stored_floats(ctx: AgentContext, state) -> int:
    return gaussian_floats(state.belief)


name = "full"
