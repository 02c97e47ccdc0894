"""Full-state DGVI: every robot holds all weights (the paper's DSMD with diagonal Gaussians).

One step t -> t+1: send the whole ``p_i`` to every neighbour; pool
``Omega^v = sum_j A_ij Omega_j``, ``Omega^v mu^v = sum_j A_ij Omega_j mu_j``
(:func:`dmsmd_ros.core.diagonal.geometric_pool`); one GVI step with the robot's points.
Its context holds every weight (:func:`.contexts` with ``algorithm="full"``); when the
marginal algorithm's robots hold every weight too, the two coincide (a test checks it).
"""

from __future__ import annotations

from collections.abc import Mapping

from ...core.diagonal import geometric_pool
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
)

name = "full"


def outbox(ctx: RobotContext, state: MapState) -> list[MapMessage]:
    return [MapMessage(ctx.agent_id, j, state.step, state.belief) for j in ctx.neighbors]


def init(ctx: RobotContext) -> tuple[MapState, list[MapMessage]]:
    state = MapState(0, ctx.prior())
    return state, outbox(ctx, state)


def step(ctx: RobotContext, state: MapState, inbox: Mapping[int, MapMessage],
         points: LabelledPoints) -> tuple[MapState, list[MapMessage]]:
    check_messages(ctx, state.step, inbox, full=True)
    check_points(ctx, points)
    received = [j for j in ctx.neighbors if j in inbox]
    w = ctx.pooling_weights(received)
    v = geometric_pool([state.belief, *[inbox[j].marginal for j in received]],
                       [w[ctx.agent_id], *[w[j] for j in received]])
    new = MapState(state.step + 1, likelihood_update(ctx, v, points, state.step))
    return new, outbox(ctx, new)


estimate = belief_estimate
stored_floats = diagonal_floats
