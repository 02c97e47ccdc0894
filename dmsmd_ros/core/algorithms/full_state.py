"""Full-state distributed SMD (DSMD) — the paper's eq. (dSMD) and its Gaussian form.

Every agent keeps a Gaussian over all positions.  One step t -> t+1:

1. *message generation*: send the whole ``p_i`` to every neighbour;
2. *geometric pooling*: ``v_i = prod_{j in N_i} p_j^{A_ij}``
   (``Omega^g = sum_j A_ij Omega_j``, ``eta^g = sum_j A_ij eta_j``);
3. *likelihood update* with the agent's measurements, step ``alpha_t``.
"""

from __future__ import annotations

from collections.abc import Mapping, Sequence
from dataclasses import dataclass, replace

from ..gaussian import InfoGaussian, geometric_mean
from ..measurements import Measurement, likelihood_update
from .base import (
    AgentContext,
    Message,
    StepInputError,
    belief_estimate,
    check_inbox,
    check_measurements,
    gaussian_floats,
    noise_information,
    prior_over,
)


@dataclass(frozen=True)
class FullState:
    step: int
    belief: InfoGaussian  # p_i over all n positions


def _all(ctx: AgentContext) -> tuple[int, ...]:
    return tuple(range(ctx.n_agents))


def _outbox(ctx: AgentContext, state: FullState) -> list[Message]:
    return [Message(ctx.agent_id, j, state.step, state.belief) for j in ctx.neighbors]


def init(ctx: AgentContext) -> tuple[FullState, list[Message]]:
    state = FullState(0, prior_over(ctx, _all(ctx)))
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


def step(
    ctx: AgentContext,
    state: FullState,
    inbox: Mapping[int, Message],
    measurements: Sequence[Measurement],
) -> tuple[FullState, list[Message]]:
    check_inbox(ctx, state.step, inbox)
    check_measurements(ctx, measurements)
    v = pool(ctx, state, inbox)
    belief = likelihood_update(v, measurements, ctx.alpha(state.step), noise_information, ctx.gvi)
    new = FullState(state.step + 1, belief)
    return new, _outbox(ctx, new)


def restart_at(ctx: AgentContext, state: FullState, step: int) -> tuple[FullState, list[Message]]:
    """Keep the belief, continue from ``step`` (a rejoining agent catching up with its neighbours)."""
    new = replace(state, step=step)
    return new, _outbox(ctx, new)


estimate = belief_estimate


def stored_floats(ctx: AgentContext, state) -> int:
    return gaussian_floats(state.belief)


name = "full"
