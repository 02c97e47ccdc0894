"""Full-covariance marginal DGVI — the check of the diagonal approximation (for small maps).

The same four stages as :mod:`.marginal`, with a dense Gaussian over the held weights
(information form, one scalar per weight: :class:`dmsmd_ros.core.gaussian.InfoGaussian`
with ``d = 1``): the message to j is the Schur-complement marginal on ``S_ij``, edge
merging and pooling are :func:`dmsmd_ros.core.gaussian.merge_and_pool`, and the
likelihood step uses the full ``-E[Hess] = Phi^T diag(gamma) Phi`` with the logit
variances ``s2 = phi^T Sigma phi`` of the full covariance
(:func:`dmsmd_ros.core.likelihoods.bernoulli_sigmoid.expectations_dense`).  The likelihood
scale is a tempering of each point's likelihood, ``q(z_b)^{c_b}`` with ``c_b`` the
``phi**2``-weighted mean of the scales ``c`` of the weights the point touches: a consistent
Newton step (scaling ``g`` and ``P`` per weight is not, once ``P`` couples weights; it
diverged in the benchmark), and the diagonal algorithm's per-weight scale wherever a point
touches a single weight.

Each step factorizes every robot's information matrix, so this is for maps of a few
hundred features (the benchmark's small floor).
"""

from __future__ import annotations

from collections.abc import Mapping
from dataclasses import dataclass

import numpy as np

from ...core import limits
from ...core.algorithms.base import Message, StepInputError, check_inbox
from ...core.gaussian import (
    InfoGaussian,
    NotPositiveDefiniteError,
    check_information,
    cho_solve,
    cholesky,
    covariance,
    marginalize,
    merge_and_pool,
    symmetrize,
)
from ...core.gvi import natural_gradient_step
from ...core.likelihoods import bernoulli_sigmoid as bs
from ..lidar import LabelledPoints
from .base import RobotContext, check_points

name = "full_covariance"


@dataclass(frozen=True, eq=False)
class DenseState:
    step: int
    belief: InfoGaussian  # p_i over the held weights, dense
    sent: Mapping[int, InfoGaussian]  # my marginals on S_ij (= the messages of this step)


def _messages(ctx: RobotContext, belief: InfoGaussian) -> dict[int, InfoGaussian]:
    return {j: marginalize(belief, tuple(int(v) for v in ctx.shared[j])) for j in ctx.neighbors}


def outbox(ctx: RobotContext, state: DenseState) -> list[Message]:
    return [Message(ctx.agent_id, j, state.step, g) for j, g in state.sent.items()]


def prior(ctx: RobotContext) -> InfoGaussian:
    k = len(ctx.ids)
    return InfoGaussian(tuple(int(v) for v in ctx.ids), ctx.prior_information * np.eye(k), np.zeros(k), 1)


def init(ctx: RobotContext) -> tuple[DenseState, list[Message]]:
    belief = prior(ctx)
    state = DenseState(0, belief, _messages(ctx, belief))
    return state, outbox(ctx, state)


def _check(ctx: RobotContext, step: int, inbox: Mapping[int, Message]) -> None:
    check_inbox(ctx, step, inbox)  # type: ignore[arg-type]  # a RobotContext addresses like an AgentContext
    for j, m in inbox.items():
        g = m.gaussian
        if not isinstance(g, InfoGaussian) or g.d != 1 or g.var_ids != tuple(int(v) for v in ctx.shared[j]):
            raise StepInputError(f"robot {ctx.agent_id}: marginal from {j} is not over the shared weights")
        try:
            check_information(g.info, what=f"marginal from {j}")
        except NotPositiveDefiniteError as exc:
            raise StepInputError(f"robot {ctx.agent_id}: {exc}") from None
        problem = limits.information_problem(g.info)
        if problem is not None or not np.all(np.isfinite(g.eta)):
            raise StepInputError(f"robot {ctx.agent_id}: marginal from {j}: {problem or 'eta is not finite'}")


def likelihood_update(ctx: RobotContext, v: InfoGaussian, points: LabelledPoints, t: int) -> InfoGaussian:
    """One GVI step with the full expected Hessian (module docstring)."""
    if not len(points):
        return v
    phi = ctx.featurizer.featurize(points.xy).dense(len(ctx.ids))
    c = cholesky(v.info)
    mu = cho_solve(c, v.eta)
    s2 = np.sum(phi.T * cho_solve(c, np.ascontiguousarray(phi.T)), axis=0)
    phi2 = phi * phi
    c_point = (phi2 @ ctx.scale) / np.maximum(np.sum(phi2, axis=1), 1e-300)
    g, p = bs.expectations_dense(phi, points.label, mu, s2, ctx.xi, c_point)
    info, eta = natural_gradient_step(v.info, mu, g, p, ctx.alpha(t))
    return InfoGaussian(v.var_ids, symmetrize(info), eta, 1)


def step(ctx: RobotContext, state: DenseState, inbox: Mapping[int, Message],
         points: LabelledPoints) -> tuple[DenseState, list[Message]]:
    _check(ctx, state.step, inbox)
    check_points(ctx, points)
    received = [j for j in ctx.neighbors if j in inbox]
    w = ctx.pooling_weights(received)
    v = merge_and_pool(state.belief, [(inbox[j].gaussian, state.sent[j]) for j in received], w[ctx.agent_id],
                       [w[j] for j in received])
    belief = likelihood_update(ctx, v, points, state.step)
    new = DenseState(state.step + 1, belief, _messages(ctx, belief))
    return new, outbox(ctx, new)


def estimate(ctx: RobotContext, state: DenseState) -> InfoGaussian:
    return state.belief


def moments(belief: InfoGaussian) -> tuple[np.ndarray, np.ndarray]:
    """Mean and covariance (for predictions with the full covariance)."""
    return cho_solve(cholesky(belief.info), belief.eta), covariance(belief)


def stored_floats(ctx: RobotContext, state: DenseState) -> int:
    k = len(ctx.ids)
    return k * (k + 1) // 2 + k
