"""Gaussian belief propagation, standard form — a strong baseline (docs/design.md §3.4).

The pairwise potential between i and j is the product of *both* agents'
accumulated measurement factors, ``psi_ij = f_ij f_ji`` with
``f_ij(x_i, x_j) = prod_{s<t} q(z_ij,s | x_i, x_j)^{alpha_s}``.  Agent i owns
``f_ij``; to let j use it without shipping measurements, i sends j the joint
Gaussian over ``(x_i, x_j)``

    joint_ij = f_ij(x_i, x_j) * prior_i(x_i) * prod_{k in N_i \\ {i, j}} m_ki(x_i),

and j forms the BP message ``m_ij(x_j) = ∫ f_ji(x_j, x_i) joint_ij(x_i, x_j) dx_i`` —
exactly ``∫ psi_ij prior_i prod_k m_ki dx_i`` of pairwise BP.  Beliefs are
``prior_i * prod_j m_ji`` with the latest messages, so on a tree with fixed
factors the beliefs are the exact marginals after ``diameter`` steps, and on a
loopy graph the means are exact at a fixed point.  Optional damping
(``options["damping"]`` = delta in [0, 1)) mixes each new message with the
previous one in information form: ``m <- (1 - delta) m_new + delta m_old``.
"""

from __future__ import annotations

from collections.abc import Mapping, Sequence
from dataclasses import dataclass, replace

import numpy as np

from ..gaussian import InfoGaussian, marginalize, product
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
class GaBPState:
    step: int
    prior: InfoGaussian  # over (i,)
    factors: Mapping[int, InfoGaussian]  # f_ij over (i, j), accumulated measurement factors
    incoming: Mapping[int, InfoGaussian]  # latest m_ji over (i,)
    belief: InfoGaussian  # prior * prod_j m_ji


def zero_gaussian(var_ids: tuple[int, ...], d: int) -> InfoGaussian:
    k = len(var_ids) * d
    return InfoGaussian(var_ids, np.zeros((k, k)), np.zeros(k), d)


def cavity(state: GaBPState, exclude: int, *, keep_fraction: float = 0.0) -> InfoGaussian:
    """``prior_i * prod_{k != exclude} m_ki * m_{exclude,i}^keep_fraction`` over (i,)."""
    info = state.prior.info.copy()
    eta = state.prior.eta.copy()
    for k, m in state.incoming.items():
        w = keep_fraction if k == exclude else 1.0
        if w:
            info += w * m.info
            eta += w * m.eta
    return InfoGaussian(state.prior.var_ids, info, eta, state.prior.d)


def belief_from(prior: InfoGaussian, incoming: Mapping[int, InfoGaussian]) -> InfoGaussian:
    info = prior.info + sum((m.info for m in incoming.values()), np.zeros_like(prior.info))
    eta = prior.eta + sum((m.eta for m in incoming.values()), np.zeros_like(prior.eta))
    return InfoGaussian(prior.var_ids, info, eta, prior.d)


def generate_messages(ctx: AgentContext, state: GaBPState) -> list[Message]:
    """Message generation: ``joint_ij = f_ij * cavity_{i \\ j}`` over ``(x_i, x_j)``."""
    out = []
    for j in ctx.neighbors:
        f = state.factors[j]
        joint = product(f, cavity(state, j))
        out.append(Message(ctx.agent_id, j, state.step, joint.reordered((ctx.agent_id, j))))
    return out


def init(ctx: AgentContext) -> tuple[GaBPState, list[Message]]:
    i, d = ctx.agent_id, ctx.d
    p = prior_over(ctx, (i,))
    state = GaBPState(
        step=0,
        prior=p,
        factors={j: zero_gaussian((i, j), d) for j in ctx.neighbors},
        incoming={j: zero_gaussian((i,), d) for j in ctx.neighbors},
        belief=p,
    )
    return state, generate_messages(ctx, state)


def message_from_joint(state: GaBPState, sender: int, joint: InfoGaussian) -> InfoGaussian:
    """``m_ji(x_i) = ∫ f_ij(x_i, x_j) joint_ji(x_j, x_i) dx_j``."""
    i = state.prior.var_ids[0]
    if set(joint.var_ids) != {i, sender}:
        raise StepInputError(f"agent {i}: BP joint from {sender} is over {joint.var_ids}, expected ({sender}, {i})")
    return marginalize(product(state.factors[sender], joint), (i,))


def step(
    ctx: AgentContext,
    state: GaBPState,
    inbox: Mapping[int, Message],
    measurements: Sequence[Measurement],
) -> tuple[GaBPState, list[Message]]:
    check_inbox(ctx, state.step, inbox)
    check_measurements(ctx, measurements)
    delta = float(ctx.options.get("damping", 0.0))
    if not 0.0 <= delta < 1.0:
        raise ValueError(f"damping must lie in [0, 1), got {delta}")
    incoming = dict(state.incoming)
    for j, msg in inbox.items():
        new = message_from_joint(state, j, msg.gaussian)
        if delta:
            old = state.incoming[j]
            new = InfoGaussian(new.var_ids, (1 - delta) * new.info + delta * old.info,
                               (1 - delta) * new.eta + delta * old.eta, new.d)
        incoming[j] = new
    alpha = ctx.alpha(state.step)
    factors = dict(state.factors)
    for z in measurements:
        factors[z.target] = likelihood_update(factors[z.target], [z], alpha, noise_information)
    new_state = GaBPState(state.step + 1, state.prior, factors, incoming, belief_from(state.prior, incoming))
    return new_state, generate_messages(ctx, new_state)


def restart_at(ctx: AgentContext, state: GaBPState, step: int) -> tuple[GaBPState, list[Message]]:
    """Keep factors and messages, continue from ``step`` (a rejoining agent catching up)."""
    new = replace(state, step=step)
    return new, generate_messages(ctx, new)


estimate = belief_estimate


def stored_floats(ctx: AgentContext, state: GaBPState) -> int:
    """Prior and belief, the latest message from each neighbour, each accumulated factor."""
    return (gaussian_floats(state.prior) + gaussian_floats(state.belief)
            + sum(gaussian_floats(m) for m in state.incoming.values())
            + sum(gaussian_floats(f) for f in state.factors.values()))


#: Gaussian BP messages are closed form only for the linear model
linear_only = True
name = "gabp"
