"""Marginal DGVI — the paper's distributed mapping (Lemma ``dgvis`` with Algorithm 1's steps).

Robot i holds a diagonal Gaussian ``p_i`` over its weights ``X_i``.  One step t -> t+1:

1. *message generation* (end of the previous step): the marginal of ``p_i`` on ``S_ij``
   for every neighbour j — a selection, since the weights are independent;
2. *edge merging*: ``p~_ji`` takes j's mean and information on ``S_ij``, keeps i's own on
   ``X_i \\ S_ij`` (``R_ij``, ``S_ij`` of the Lemma);
3. *geometric pooling*: ``Omega^v = sum_j A_ij Omega~_ji``, ``Omega^v mu^v = sum_j A_ij Omega~_ji mu~_ji``
   (2 and 3 fused: :func:`dmsmd_ros.core.diagonal.merge_and_pool`);
4. *likelihood update*: one GVI step with the robot's labelled points of step t
   (:func:`.base.likelihood_update`).

A neighbour whose message is missing is left out and the other weights renormalized.
"""

from __future__ import annotations

from collections.abc import Mapping

from ...core.diagonal import DiagGaussian, merge_and_pool
from ..lidar import LabelledPoints
from .base import (
    MapMessage,
    MapState,
    RobotContext,
    belief_estimate,
    check_messages,
    check_points,
    diagonal_floats,
    likelihood_update,
    marginal_for,
)

name = "marginal"


def outbox(ctx: RobotContext, state: MapState) -> list[MapMessage]:
    return [MapMessage(ctx.agent_id, j, state.step, marginal_for(ctx, state.belief, j)) for j in ctx.neighbors]


def init(ctx: RobotContext) -> tuple[MapState, list[MapMessage]]:
    state = MapState(0, ctx.prior())
    return state, outbox(ctx, state)


def pool(ctx: RobotContext, state: MapState, inbox: Mapping[int, MapMessage]) -> DiagGaussian:
    """Edge merging of every received marginal, then geometric pooling: ``v_i``."""
    received = [j for j in ctx.neighbors if j in inbox]
    w = ctx.pooling_weights(received)
    return merge_and_pool(state.belief, [inbox[j].marginal for j in received], w[ctx.agent_id],
                          [w[j] for j in received])


def step(ctx: RobotContext, state: MapState, inbox: Mapping[int, MapMessage],
         points: LabelledPoints) -> tuple[MapState, list[MapMessage]]:
    check_messages(ctx, state.step, inbox)
    check_points(ctx, points)
    v = pool(ctx, state, inbox)
    new = MapState(state.step + 1, likelihood_update(ctx, v, points, state.step))
    return new, outbox(ctx, new)


def restart_at(ctx: RobotContext, state: MapState, step: int) -> tuple[MapState, list[MapMessage]]:
    """Continue at ``step`` with the belief of ``state`` (a restarted robot joining neighbours that are
    ahead): the state and the messages of that step."""
    if step < 0:
        raise ValueError(f"step must be non-negative, got {step}")
    new = MapState(int(step), state.belief)
    return new, outbox(ctx, new)


estimate = belief_estimate
stored_floats = diagonal_floats
