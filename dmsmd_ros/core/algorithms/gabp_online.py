"""Gaussian belief propagation in the paper's online form (Section VII, the BP baseline).

With the newest measurement ``z_ij,t`` of each neighbour, agent i sends

    m_ij,t+1(x_j) = ∫ q(z_ij,t | x_i, x_j)^{alpha_t} p_i,t(x_i) prod_{k in N_i \\ {i, j}} m_ki,t(x_i) dx_i

and updates its belief ``p_i,t+1 = p_i,t prod_k m_ki,t`` — beliefs accumulate
the incoming messages of every step.  A missing message contributes nothing
that step.  :mod:`.circular_bp` with ``alpha = 1`` must reproduce this exactly.
"""

from __future__ import annotations

from collections.abc import Callable, Mapping, Sequence
from dataclasses import dataclass, replace

from ..gaussian import InfoGaussian, marginalize, product
from ..measurements import Measurement, fuse_linear, likelihood_update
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
from .gabp import zero_gaussian


@dataclass(frozen=True)
class OnlineBPState:
    step: int
    belief: InfoGaussian  # p_i,t over (i,)


def received_messages(ctx: AgentContext, inbox: Mapping[int, Message]) -> dict[int, InfoGaussian]:
    out = {}
    for j, msg in inbox.items():
        if msg.gaussian.var_ids != (ctx.agent_id,):
            raise StepInputError(f"agent {ctx.agent_id}: BP message from {j} is over {msg.gaussian.var_ids}")
        out[j] = msg.gaussian
    return out


def accumulate(belief: InfoGaussian, messages: Mapping[int, InfoGaussian], skip: int | None = None) -> InfoGaussian:
    """``belief * prod_{k != skip} m_k`` over (i,)."""
    info, eta = belief.info.copy(), belief.eta.copy()
    for k, m in messages.items():
        if k != skip:
            info += m.info
            eta += m.eta
    return InfoGaussian(belief.var_ids, info, eta, belief.d)


def init(ctx: AgentContext) -> tuple[OnlineBPState, list[Message]]:
    state = OnlineBPState(0, prior_over(ctx, (ctx.agent_id,)))
    out = [Message(ctx.agent_id, j, 0, zero_gaussian((j,), ctx.d)) for j in ctx.neighbors]
    return state, out


MessageRule = Callable[[AgentContext, OnlineBPState, dict[int, InfoGaussian], int, Measurement, float], InfoGaussian]


def online_step(
    ctx: AgentContext,
    state: OnlineBPState,
    inbox: Mapping[int, Message],
    measurements: Sequence[Measurement],
    message_rule: MessageRule,
) -> tuple[OnlineBPState, list[Message]]:
    """The step both online forms share: a message to each neighbour from the newest
    measurement of it (``message_rule``; none without a measurement), then
    ``p_i,t+1 = p_i,t prod_k m_ki,t``."""
    check_inbox(ctx, state.step, inbox)
    check_measurements(ctx, measurements)
    i, d = ctx.agent_id, ctx.d
    msgs = received_messages(ctx, inbox)
    alpha = ctx.alpha(state.step)
    by_target = fused_by_target(measurements)
    out = []
    for j in ctx.neighbors:
        if j in by_target:
            m = message_rule(ctx, state, msgs, j, by_target[j], alpha)
        else:
            m = zero_gaussian((j,), d)
        out.append(Message(i, j, state.step + 1, m))
    return OnlineBPState(state.step + 1, accumulate(state.belief, msgs)), out


def fused_by_target(measurements: Sequence[Measurement]) -> dict[int, Measurement]:
    """The step's measurement of each neighbour: several of one neighbour (a sensor's readings) are one
    factor, their product (:func:`~dmsmd_ros.core.measurements.fuse_linear`: exact for the linear
    model, the only one these forms support)."""
    groups: dict[int, list[Measurement]] = {}
    for z in measurements:
        groups.setdefault(z.target, []).append(z)
    return {j: zs[0] if len(zs) == 1 else fuse_linear(zs) for j, zs in groups.items()}


def bp_message(
    ctx: AgentContext, state: OnlineBPState, msgs: dict[int, InfoGaussian], j: int, z: Measurement, alpha: float
) -> InfoGaussian:
    """``m_ij(x_j) = ∫ q(z_ij | x_i, x_j)^alpha p_i(x_i) prod_{k != j} m_ki(x_i) dx_i``."""
    cav = accumulate(state.belief, msgs, skip=j)
    joint = likelihood_update(product(zero_gaussian((ctx.agent_id, j), ctx.d), cav), [z], alpha, noise_information)
    return marginalize(joint, (j,))


def step(
    ctx: AgentContext,
    state: OnlineBPState,
    inbox: Mapping[int, Message],
    measurements: Sequence[Measurement],
) -> tuple[OnlineBPState, list[Message]]:
    return online_step(ctx, state, inbox, measurements, bp_message)


def restart_at(ctx: AgentContext, state: OnlineBPState, step: int) -> tuple[OnlineBPState, list[Message]]:
    """Keep the belief, continue from ``step``; the next messages carry no information yet."""
    new = replace(state, step=step)
    return new, [Message(ctx.agent_id, j, step, zero_gaussian((j,), ctx.d)) for j in ctx.neighbors]


estimate = belief_estimate


def stored_floats(ctx: AgentContext, state: OnlineBPState) -> int:
    return gaussian_floats(state.belief)


#: Gaussian BP messages are closed form only for the linear model
linear_only = True
name = "gabp_online"
