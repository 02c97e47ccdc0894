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

Options (``ctx.pooling``, :mod:`dmsmd_ros.core.pooling`)
---------------------------------------------------------
Steps 1–3 are one pooling round (:func:`combine`); with ``rounds`` k they are repeated k times,
each round with fresh messages, before the likelihood update (:func:`adapt`) applies
``l_i^(c alpha_t)`` (``likelihood_scale`` c).  ``estimate: pooled`` reads the agent's estimate
after the k-th round (``v_i``), ``updated`` after the likelihood (``p_i``, the paper).  The
protocol of the phases is in :mod:`.base` ("Rounds and readings").

Consensus on measurements: why the pooled reading with ``likelihood_scale: n`` and
``split_prior`` is asymptotically efficient, in marginal form
-------------------------------------------------------------------------------------
Each agent holds only ``X_i`` (the paper's marginal-consensus assumption: the holders of every
variable induce a connected subgraph).  Let ``E_i`` embed ``X_i`` in the vector of all
variables, ``Lambda_i, eta_i`` agent i's information pair, ``M_ij`` its marginal on ``S_ij``.

*Two invariants of pooling.*  One round gives
``Lambda_i' = Lambda_i + sum_j A_ij E_ij (M_ji - M_ij) E_ij^T`` (and the same for eta).  Summed over
agents the terms of ``(i, j)`` and ``(j, i)`` cancel, because ``A_ij = A_ji`` and
``S_ij = S_ji``, so pooling keeps

    S = sum_i E_i Lambda_i E_i^T,        s = sum_i E_i eta_i

(with every message present; a renormalized pool after a loss breaks the symmetry).

*What the likelihoods and priors add.*  Each measurement is applied by one agent, its observer,
as ``c alpha_t (H^T W H, H^T W z)`` on its pair; summed, the network adds c times what the
centralized posterior adds in a step.  With ``split_prior`` the holders of each variable share
its prior so that the sum is c times the centralized prior (:func:`.base.split_prior`).  Hence
after t steps, whatever the graph,

    S(t) = c Lambda_c(t),        s(t) = c eta_c(t),

``(Lambda_c, eta_c)`` the centralized posterior (:func:`.centralized.posterior`).

*The manifold's mean is the centralized mean.*  On the marginal consensus manifold (the
paper's Definition "mcm") the beliefs are the marginals of one joint ``N(mu, Lambda^-1)``:
``Lambda_i = marg_{X_i}(Lambda)`` and ``eta_i = Lambda_i mu_{X_i}``.  Then
``s = sum_i E_i Lambda_i E_i^T mu = S mu``, so

    mu = S^-1 s = Lambda_c(t)^-1 eta_c(t),

the centralized posterior mean, exactly.  Repeated pooling rounds converge to the manifold
(Proposition "m_mix_eqm") and keep S and s, so as the rounds per step grow the pooled reading's
means tend to the centralized means (a test checks it against the linear solve).  Heavy-ball
pooling (``momentum``, :mod:`dmsmd_ros.core.momentum`) keeps both sums too.

*One exchange per step.*  With k = 1 the beliefs are off the manifold by what the last few
steps injected: each step adds ``O(c)`` to one agent's pair and pooling contracts the
disagreement geometrically (rate: the mixing of A), so the disagreement stays ``O(c)`` while S
grows like t.  The means are then ``mu_c + O(1/t)``, and the gap to the centralized posterior,
relative to its error ``O(1/sqrt(t))``, vanishes like ``1/sqrt(t)``: the estimator is
asymptotically efficient (its error covariance tends to the centralized posterior's) with one
message per neighbour and step, the same messages as the paper's.  The same argument holds for
any c and for the paper's unsplit prior, with ``S(t) = c Lambda_c(t) + (the prior's excess)``:
the prior then counts ``holders / c`` times as much as the centralized prior and biases the
means by ``O(1/t)`` — the bias that c = n with the split prior removes.  The updated reading
adds each agent's own newest likelihood on top of ``v_i``: an extra ``O(c/t)`` off the manifold.

*The covariance.*  The manifold's joint information solves
``sum_i E_i marg_{X_i}(Lambda) E_i^T = c Lambda_c(t)``; it is ``Lambda_c`` only where
marginalizing creates no fill-in.  Full-state DSMD (every ``X_i`` the whole vector, marg = the
identity) has ``Lambda = Lambda_c`` for ``c = n``: its covariance is the centralized one.  In
marginal form the Schur complements add terms between variables two hops apart that the
likelihoods cannot match, so the covariance is approximate — and smaller than the exact
posterior's.  Two sources add up (``scripts/covariance_sources`` measures them apart, exactly: the
information does not depend on the data):

* the *mixing lag*, full-state form too: after k rounds agent j's measurement counts
  ``n (A^k)_ij`` times at agent i, more than once near its observer; the excess, about ``n Z_ij``
  with ``Z = sum_k (A^k - 11^T / n)``, is constant in t, so its share decays like ``1/t`` — but is
  large where ``A`` mixes slowly (the 30-ring's worst agent 6x too confident at t = 10, 2.5x at
  t = 100);
* the *marginal form*: on the manifold every holder's marginal is the joint's, and the joint
  above is not ``Lambda_c``; the ratio does not decay (with 20 rounds per step, no lag left, the
  30-ring's agents are 2.2x too confident on average at every t, the 20-agent geometric graph's
  2.6x).

The reading ``covariance: causal`` (:mod:`dmsmd_ros.core.causal`) corrects both at once, from the
scenario alone: it never reports less than the exact posterior of what the agent can have
received.  On the complete graph ``X_i`` is every variable and this module computes the
full-state algorithm (a test checks 1e-12).
"""

from __future__ import annotations

from collections.abc import Mapping, Sequence
from dataclasses import dataclass, replace

import numpy as np

from .. import stacked
from ..gaussian import InfoGaussian, marginalize, merge_and_pool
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


@dataclass(frozen=True, init=False)
class MarginalState:
    step: int
    belief: InfoGaussian  # p_i over X_i (v_i after a pooling round)
    sent: Mapping[int, InfoGaussian]  # my marginals on S_ij at this (step, round) (= the messages sent)
    round: int = 0  # pooling rounds done in this step
    velocity: tuple[np.ndarray, np.ndarray] | None = None  # momentum: the last pooling increment (info, eta)

    def __init__(self, step: int, belief: InfoGaussian, sent: Mapping[int, InfoGaussian], round: int = 0,
                 velocity: tuple[np.ndarray, np.ndarray] | None = None) -> None:
        d = self.__dict__  # frozen; written as Message is (algorithms/base.py)
        d["step"] = step
        d["belief"] = belief
        d["sent"] = sent
        d["round"] = round
        d["velocity"] = velocity


def generate_messages(ctx: AgentContext, step: int, belief: InfoGaussian) -> dict[int, InfoGaussian]:
    """Message generation: the marginal of ``p_i`` on ``S_ij`` for each neighbour j (Schur
    complements, DESIGN.md §2) — all of them from one batched factorization
    (:func:`dmsmd_ros.core.stacked.all_marginals`) when the belief has the agent's layout."""
    plan = stacked.marginal_plan(ctx)
    if belief.var_ids == plan.var_ids:
        return stacked.all_marginals(plan, belief)
    return {j: marginalize(belief, ctx.shared[j]) for j in ctx.neighbors}


def _outbox(ctx: AgentContext, state: MarginalState) -> list[Message]:
    return [Message(ctx.agent_id, j, state.step, g, state.round) for j, g in state.sent.items()]


def init(ctx: AgentContext) -> tuple[MarginalState, list[Message]]:
    belief = pooling_prior(ctx, ctx.variables)
    state = MarginalState(0, belief, generate_messages(ctx, 0, belief))
    return state, _outbox(ctx, state)


def pool(ctx: AgentContext, state: MarginalState, inbox: Mapping[int, Message]) -> InfoGaussian:
    """Edge merging of every received marginal, then geometric pooling: ``v_i``.

    ``v_i = p_i^{A_ii} prod_j (p_i(X_i \\ S_ij | S_ij) p_ji(S_ij))^{A_ij}``, computed by
    :func:`~dmsmd_ros.core.gaussian.merge_and_pool` (the fused form of
    ``geometric_mean`` over ``edge_merge``; my own marginal on ``S_ij`` is the
    message I sent j, ``state.sent[j]``); with the agent's layout every merge is one stacked
    operation (:func:`dmsmd_ros.core.stacked.merge_and_pool`).
    """
    received = [j for j in ctx.neighbors if j in inbox]
    shared = ctx.shared
    for j in received:
        if inbox[j].gaussian.var_ids != shared[j]:
            raise StepInputError(
                f"agent {ctx.agent_id}: marginal from {j} is over {inbox[j].gaussian.var_ids}, "
                f"expected {shared[j]}"
            )
    plan = stacked.marginal_plan(ctx)
    sent = state.sent
    if state.belief.var_ids == plan.var_ids:
        if not isinstance(sent, stacked.Marginals):  # a state built elsewhere: its marginals one by one
            sent = [sent[j] for j in received]
            if any(g.var_ids != shared[j] for g, j in zip(sent, received, strict=True)):
                raise StepInputError(f"agent {ctx.agent_id}: the state's own marginals are not over S_ij")
        if len(received) == len(plan.neighbors):  # the weights: the plan's row of A unchanged
            return stacked.merge_and_pool(plan, state.belief, received, [inbox[j].gaussian for j in received], sent,
                                          None)
        weights = ctx.pooling_weights(received)
        return stacked.merge_and_pool(plan, state.belief, received, [inbox[j].gaussian for j in received], sent,
                                      [weights[j] for j in received])
    weights = ctx.pooling_weights(received)
    merges = [(inbox[j].gaussian, state.sent[j]) for j in received]
    return merge_and_pool(state.belief, merges, weights[ctx.agent_id], [weights[j] for j in received])


def combine(ctx: AgentContext, state: MarginalState,
            inbox: Mapping[int, Message]) -> tuple[MarginalState, list[Message]]:
    """One pooling round (edge merging + geometric pooling) with the messages of ``(step, round)``;
    the outbox holds the next round's marginals, or nothing after the last round."""
    check_phase(ctx, state, "combine")
    check_inbox(ctx, state.step, inbox, state.round)
    v = pool(ctx, state, inbox)
    velocity = None
    if ctx.heavy_ball.active:  # momentum (dmsmd_ros.core.momentum)
        v, velocity = heavy_ball_round(ctx, state.belief, v, state.velocity)
    r = state.round + 1
    sent = generate_messages(ctx, state.step, v) if r < ctx.pooling.rounds else {}
    new = MarginalState(state.step, v, sent, r, velocity)
    return new, _outbox(ctx, new)


def adapt(ctx: AgentContext, state: MarginalState,
          measurements: Sequence[Measurement]) -> tuple[MarginalState, list[Message]]:
    """The likelihood update of step ``state.step`` (``l_i^(c alpha_t)``) after the last pooling
    round; the outbox holds the marginals of ``(step + 1, 0)``."""
    check_phase(ctx, state, "adapt")
    check_measurements(ctx, measurements)
    belief = likelihood_update(state.belief, measurements, ctx.likelihood_step(state.step), noise_information,
                               ctx.gvi)
    new = MarginalState(state.step + 1, belief, generate_messages(ctx, state.step + 1, belief), 0, state.velocity)
    return new, _outbox(ctx, new)


def step(
    ctx: AgentContext,
    state: MarginalState,
    inbox: Mapping[int, Message],
    measurements: Sequence[Measurement],
) -> tuple[MarginalState, list[Message]]:
    """:func:`combine` then :func:`adapt` (one pooling round per step)."""
    check_phase(ctx, state, "step")
    pooled, _ = combine(ctx, state, inbox)
    return adapt(ctx, pooled, measurements)


def restart_at(ctx: AgentContext, state: MarginalState, step: int,
               round: int = 0) -> tuple[MarginalState, list[Message]]:
    """Keep the belief, continue from ``(step, round)`` (a rejoining agent catching up with its neighbours;
    with momentum, from rest: its velocity belongs to rounds the neighbours have moved on from)."""
    if not 0 <= round < ctx.pooling.rounds:
        raise StepInputError(f"agent {ctx.agent_id}: round {round} is outside 0..{ctx.pooling.rounds - 1}")
    sent = state.sent or generate_messages(ctx, step, state.belief)
    new = replace(state, step=step, round=round, sent=sent, velocity=None)
    return new, _outbox(ctx, new)


estimate = reading


def stored_floats(ctx: AgentContext, state) -> int:
    return gaussian_floats(state.belief)


name = "marginal"
