"""Isolated robots: the marginal model with no messages (the ablation that shows what consensus buys).

Each robot keeps its diagonal Gaussian over its own weights and applies only its own
points: ``v_i = p_i``, then one GVI step.  Its likelihood scale is 1 (its own data,
plain Bayes; :func:`.contexts`).
"""

from __future__ import annotations

from collections.abc import Mapping

from ...core.algorithms.base import StepInputError
from ..lidar import LabelledPoints
from .base import MapMessage, MapState, RobotContext, belief_estimate, check_points, diagonal_floats, likelihood_update

name = "isolated"


def init(ctx: RobotContext) -> tuple[MapState, list[MapMessage]]:
    return MapState(0, ctx.prior()), []


def step(ctx: RobotContext, state: MapState, inbox: Mapping[int, MapMessage],
         points: LabelledPoints) -> tuple[MapState, list[MapMessage]]:
    if inbox:
        raise StepInputError(f"robot {ctx.agent_id}: an isolated robot receives no messages")
    check_points(ctx, points)
    return MapState(state.step + 1, likelihood_update(ctx, state.belief, points, state.step)), []


estimate = belief_estimate
stored_floats = diagonal_floats
