"""Per-robot step functions of the mapping example, and the contexts they run with.

=================  =====================================================  ==============================
name               what                                                   weights held by robot i
=================  =====================================================  ==============================
``centralized``    the reference: one estimator, every robot's points     all (one estimator)
``full``           full-state DGVI: pool whole estimates, own likelihood  all
``marginal``       marginal DGVI, the paper (Lemma ``dgvis``)             X_i (kernels near its path + bias)
``isolated``       marginal model, no messages (ablation)                 X_i
``full_covariance`` marginal DGVI with dense Gaussians (small maps)       X_i
``centralized_full_covariance`` the reference with a dense Gaussian       all (one estimator)
=================  =====================================================  ==============================

:func:`contexts` builds the robots' :class:`~.base.RobotContext` from a scenario: the held
ids, neighbours, row of A, shared ids, featurizer, prior, step sizes, ``xi``, batch size and
the likelihood scale ``c`` per weight — ``one`` (1), ``robots`` (n, the authors' choice) or
``holders`` (the number of robots holding the weight, so that the consensus information
grows at the centralized rate); the isolated robots and the centralized estimator always
use 1 (the dense per-robot form tempers each point instead: :mod:`.full_covariance`).
"""

from __future__ import annotations

from types import ModuleType
from typing import Any

import numpy as np

from ...core.likelihoods.bernoulli_sigmoid import resolve_xi
from ..scenario import MappingScenario
from . import centralized, centralized_full_covariance, full_covariance, full_state, isolated, marginal
from .base import MapMessage, MapState, RobotContext

#: distributed algorithms (name -> module with init / step / estimate / stored_floats)
ROBOT_ALGORITHMS: dict[str, ModuleType] = {
    "marginal": marginal,
    "full": full_state,
    "isolated": isolated,
    "full_covariance": full_covariance,
}
#: one estimator with every robot's points (name -> module with init / step(ctx, state, points) / estimate)
CENTRAL_ALGORITHMS: dict[str, ModuleType] = {
    "centralized": centralized,
    "centralized_full_covariance": centralized_full_covariance,
}
ALL_NAMES = (*CENTRAL_ALGORITHMS, *ROBOT_ALGORITHMS)
_OPTIONS = {"batch_size", "xi", "likelihood_scale", "prior_information", "step_size"}


def get(name: str) -> ModuleType:
    if name in CENTRAL_ALGORITHMS:
        return CENTRAL_ALGORITHMS[name]
    try:
        return ROBOT_ALGORITHMS[name]
    except KeyError:
        raise ValueError(f"unknown mapping algorithm {name!r}; choose one of {', '.join(ALL_NAMES)}") from None


def contexts(scenario: MappingScenario, algorithm: str, *, holdings: str = "threshold",
             **overrides: Any) -> list[RobotContext]:
    """The contexts of every robot for ``algorithm`` (one context for ``centralized``).

    ``overrides`` replace estimation options of the scenario (``batch_size``, ``xi``,
    ``likelihood_scale``, ``prior_information``, ``step_size``); ``holdings="all"`` makes
    every robot hold every weight (a test of the marginal algorithm against the full one).
    """
    get(algorithm)
    unknown = set(overrides) - _OPTIONS
    if unknown:
        raise ValueError(f"unknown mapping options {sorted(unknown)}")
    est = scenario.with_estimation(**overrides).estimation if overrides else scenario.estimation
    lay = scenario.layout
    fs = lay.features
    xi = resolve_xi(est.xi)
    n = lay.n_robots
    every = fs.all_ids
    common = dict(prior_information=est.prior_information, step_size=est.step_size, xi=xi,
                  batch_size=est.batch_size)
    if algorithm in CENTRAL_ALGORITHMS:
        return [RobotContext(0, 1, every, (), {0: 1.0}, {}, fs.everything, **common)]
    if algorithm == "full" or holdings == "all":
        held = [every] * n
        holders = np.full(fs.n_weights, n)
    else:
        held = list(lay.holdings)
        holders = lay.holders
    out = []
    for i in range(n):
        ids = held[i]
        nb = () if algorithm == "isolated" else lay.neighbors[i]
        if algorithm == "isolated" or est.likelihood_scale == "one":
            scale = np.ones(len(ids))
        elif est.likelihood_scale == "robots":
            scale = np.full(len(ids), float(n))
        else:
            scale = holders[ids].astype(float)
        weights = {i: 1.0} if algorithm == "isolated" else {
            i: float(lay.weights[i, i]), **{j: float(lay.weights[i, j]) for j in nb}}
        shared = {j: np.intersect1d(ids, held[j], assume_unique=True) for j in nb}
        out.append(RobotContext(i, n, ids, nb, weights, shared, fs.index(ids) if ids is not every else fs.everything,
                                scale=scale, **common))
    return out


__all__ = ["ALL_NAMES", "CENTRAL_ALGORITHMS", "ROBOT_ALGORITHMS", "MapMessage", "MapState", "RobotContext", "contexts",
           "get"]
