"""Centralized GVI with a full covariance — the reference of the full-covariance check (small maps).

One dense Gaussian over every weight; at step t the points of all robots make one
mini-batch and one GVI step with the full expected Hessian
(:func:`.full_covariance.likelihood_update`), likelihood scale 1.  Compared with
:mod:`.centralized` it shows what the diagonal approximation itself costs.
"""

from __future__ import annotations

from collections.abc import Sequence

from ..lidar import LabelledPoints
from .base import RobotContext, check_points
from .full_covariance import DenseState, estimate, likelihood_update, prior, stored_floats

name = "centralized_full_covariance"


def init(ctx: RobotContext) -> DenseState:
    return DenseState(0, prior(ctx), {})


def step(ctx: RobotContext, state: DenseState, points: Sequence[LabelledPoints]) -> DenseState:
    """One step with the points of every robot of step t."""
    for p in points:
        check_points(ctx, p)
    batch = LabelledPoints.concatenate(list(points))
    return DenseState(state.step + 1, likelihood_update(ctx, state.belief, batch, state.step), {})


__all__ = ["estimate", "init", "name", "step", "stored_floats"]
