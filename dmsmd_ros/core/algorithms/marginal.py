"""Marginal distributed SMD (DMSMD) — the paper's Algorithms 1 and 2 (eqs. (m_mixed), (dmsmd)).

Agent i keeps ``p_i`` over ``X_i``.  One step t -> t+1:

1. *message generation* (end of the previous step): ``p_ij = marginal of p_i on S_ij``
   for every neighbour j — :func:`generate_messages`;
2. *edge merging*: ``p~_ji = p_i(X_i \\ S_ij | S_ij) p_ji(S_ij)`` — replace my marginal on
   ``S_ij`` by the neighbour's (:func:`dmsmd_ros.core.gaussian.edge_merge`);
3. *geometric pooling*: ``v_i = prod_j p~_ji^{A_ij}`` with ``p~_ii = p_i``;
4. *likelihood update* with the agent's measurements ``z_ij``, step ``alpha_t``.

A neighbour whose message is missing is left out of the pool and the remaining
weights are renormalized (:meth:`AgentContext.pooling_weights`).
"""

from __future__ import annotations

from collections.abc import Mapping, Sequence
from dataclasses import dataclass, replace

from ..gaussian import InfoGaussian, marginalize, merge_and_pool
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
class MarginalState:
    step: int
    belief: InfoGaussian  # p_i over X_i
    sent: Mapping[int, InfoGaussian]  # my marginals on S_ij at this step (= the messages sent)


def generate_messages(ctx: AgentContext, step: int, belief: InfoGaussian) -> dict[int, InfoGaussian]:
    """Message generation: the marginal of ``p_i`` on ``S_ij`` for each neighbour j."""
    return {j: marginalize(belief, ctx.shared[j]) for j in ctx.neighbors}


def _outbox(ctx: AgentContext, state: MarginalState) -> list[Message]:
    return [Message(ctx.agent_id, j, state.step, g) for j, g in state.sent.items()]


def init(ctx: AgentContext) -> tuple[MarginalState, list[Message]]:
    belief = prior_over(ctx, ctx.variables)
    state = MarginalState(0, belief, generate_messages(ctx, 0, belief))
    return state, _outbox(ctx, state)


def pool(ctx: AgentContext, state: MarginalState, inbox: Mapping[int, Message]) -> InfoGaussian:
    """Edge merging of every received marginal, then geometric pooling: ``v_i``.

    ``v_i = p_i^{A_ii} prod_j (p_i(X_i \\ S_ij | S_ij) p_ji(S_ij))^{A_ij}``, computed by
    :func:`~dmsmd_ros.core.gaussian.merge_and_pool` (the fused form of
    ``geometric_mean`` over ``edge_merge``; my own marginal on ``S_ij`` is the
    message I sent j, ``state.sent[j]``).
    """
    received = [j for j in ctx.neighbors if j in inbox]
    weights = ctx.pooling_weights(received)
    for j in received:
        if inbox[j].gaussian.var_ids != ctx.shared[j]:
            raise StepInputError(
                f"agent {ctx.agent_id}: marginal from {j} is over {inbox[j].gaussian.var_ids}, "
                f"expected {ctx.shared[j]}"
            )
    merges = [(inbox[j].gaussian, state.sent[j]) for j in received]
    return merge_and_pool(state.belief, merges, weights[ctx.agent_id], [weights[j] for j in received])


def step(
    ctx: AgentContext,
    state: MarginalState,
    inbox: Mapping[int, Message],
    measurements: Sequence[Measurement],
) -> tuple[MarginalState, list[Message]]:
    check_inbox(ctx, state.step, inbox)
    check_measurements(ctx, measurements)
    v = pool(ctx, state, inbox)
    belief = likelihood_update(v, measurements, ctx.alpha(state.step), noise_information, ctx.gvi)
    new = MarginalState(state.step + 1, belief, generate_messages(ctx, state.step + 1, belief))
    return new, _outbox(ctx, new)


def restart_at(ctx: AgentContext, state: MarginalState, step: int) -> tuple[MarginalState, list[Message]]:
    """Keep the belief, continue from ``step`` (a rejoining agent catching up with its neighbours)."""
    new = replace(state, step=step)
    return new, _outbox(ctx, new)


estimate = belief_estimate


def stored_floats(ctx: AgentContext, state) -> int:
    return gaussian_floats(state.belief)


name = "marginal"
