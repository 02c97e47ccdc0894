"""Centralized diagonal GVI — the reference: one estimator over every weight with every robot's points.

At step t the points of all robots (in robot order) make one mini-batch and one GVI step
(paper eq. (cSMD) with the GVI likelihood step), likelihood scale 1.  Its context is a
single "robot" holding every weight (:func:`.contexts` with ``algorithm="centralized"``).
"""

from __future__ import annotations

from collections.abc import Sequence

from ..lidar import LabelledPoints
from .base import MapState, RobotContext, belief_estimate, check_points, diagonal_floats, likelihood_update

name = "centralized"


def init(ctx: RobotContext) -> MapState:
    return MapState(0, ctx.prior())


def step(ctx: RobotContext, state: MapState, points: Sequence[LabelledPoints]) -> MapState:
    """One step with the points of every robot of step t."""
    for p in points:
        check_points(ctx, p)
    batch = LabelledPoints.concatenate(list(points))
    return MapState(state.step + 1, likelihood_update(ctx, state.belief, batch, state.step))


estimate = belief_estimate
stored_floats = diagonal_floats
