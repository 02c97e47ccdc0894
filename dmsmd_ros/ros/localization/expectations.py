"""What an agent accepts from each neighbour: the :class:`~..interfaces.wire.Expect` of every subscription,
with the plausibility bound of received information (:class:`~..interfaces.wire.InformationGrowth`)
computed from the scenario every agent reads.
"""

from __future__ import annotations

import numpy as np

from ...core.algorithms import AgentContext
from ...core.scenario import Scenario
from ..interfaces import wire


def marginal_expectations(scenario: Scenario, ctx: AgentContext, algorithm: str,
                          rounds: int, *, sensors: bool = False) -> dict[int, wire.Expect]:
    """What agent ``ctx.agent_id`` accepts from each neighbour (:class:`..interfaces.wire.Expect`): the variables
    its algorithm sends on that edge, the plausibility bound of the scenario, the pooling rounds.  With
    ``sensors`` (the agents take readings of drivers) a step applies any number of readings, so the
    information received has no useful bound by step: it is not checked (the limits of every
    information matrix still are)."""
    i = ctx.agent_id
    bp = algorithm in ("gabp", "gabp_online", "cbp")
    growth = None if sensors else information_growth(scenario)
    out: dict[int, wire.Expect] = {}
    for j in ctx.neighbors:
        if algorithm == "marginal":
            ids: tuple[int, ...] | None = ctx.shared[j]
        elif algorithm == "full":
            ids = tuple(range(scenario.n))
        elif algorithm == "gabp":
            ids = (j, i)
        else:
            ids = (i,)
        out[j] = wire.Expect(algorithm, j, i, ctx.d, scenario.n, ids, semidefinite=bp, growth=growth, rounds=rounds)
    return out


def information_growth(scenario: Scenario) -> wire.InformationGrowth | None:
    """The plausibility bound of received information (:class:`..interfaces.wire.InformationGrowth`) from the
    scenario every agent reads: the largest prior information, and per step the largest step
    size times the sum over all measurements of the network of the information one measurement
    can add (its model's ``information_bound``: ``2 lambda_max(W)`` for relative positions and
    ranges).  None (not checked) where a model has no useful bound (bearings: ``1/rho^2``).  The
    pooling algorithms apply ``l^(c alpha_t)`` and the split prior gives an anchor c times its prior: both
    bounds are times the likelihood scale c when it exceeds 1."""
    exact = scenario.gvi.hessian != "gauss_newton"
    per_step = 0.0
    w = scenario.noise_information
    for model, idx in scenario.model_groups:
        m = model.z_dim(scenario.d)
        distinct, counts = np.unique(w[idx, :m, :m].reshape(len(idx), m * m), axis=0, return_counts=True)
        for wk, count in zip(distinct, counts.tolist(), strict=True):
            bound = model.information_bound(wk.reshape(m, m), exact)
            if bound is None:
                return None
            per_step += count * bound
    prior = max(scenario.prior.information, scenario.prior.anchor_information)
    if scenario.prior.point_information is not None:  # a resolved measurement-derived start
        prior = max(prior, float(np.max(scenario.prior.point_information)))
    c = max(1.0, scenario.pooling.scale(scenario.n))
    return wire.InformationGrowth(c * prior, c * scenario.step_size.max_alpha * per_step)
