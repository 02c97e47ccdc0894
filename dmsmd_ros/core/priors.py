"""The prior beliefs (DESIGN.md §3, "Prior"), from the scenario's ``prior`` block alone.

Weak ``information * I`` at the prior mean (``prior.mean``; with a resolved initialization,
``point_information[v] * I`` at ``points[v]``, :mod:`.initialization`) for every variable; for an
anchor variable a strong ``anchor_information * I`` at its known position, held by the anchor agent
itself, or by everyone (the centralized oracle, :func:`joint_prior`).  The per-agent view
(:func:`dmsmd_ros.core.algorithms.base.prior_over`) and the causal reference
(:mod:`.causal`) both build theirs here.
"""

from __future__ import annotations

from collections.abc import Mapping, Sequence

import numpy as np

from .gaussian import InfoGaussian
from .scenario import Prior, Scenario


def weak_prior(prior: Prior, kind: str, anchors: Mapping[int, np.ndarray], d: int,
               var_ids: Sequence[int]) -> tuple[np.ndarray, np.ndarray]:
    """The weak prior of ``var_ids`` before the anchors' strong one: the information diagonal and
    ``eta`` (``(k d,)`` each) — ``information`` at the prior mean of ``kind`` (``zero``, ``centroid``,
    ``point``), or with a resolved initialization ``point_information[v]`` at ``points[v]``."""
    k = len(var_ids)
    if prior.points is not None:  # a resolved initialization (multilateration): one mean per variable
        diag = np.repeat(np.asarray(prior.point_information, dtype=float)[list(var_ids)], d)
        return diag, diag * np.asarray(prior.points, dtype=float)[list(var_ids)].ravel()
    diag = np.full(k * d, prior.information)
    if kind == "zero":
        return diag, np.zeros(k * d)
    anchor_positions = np.array([anchors[a] for a in sorted(anchors)])
    return diag, np.tile(prior.information * prior.mean_point(anchor_positions, kind), k)


def prior_of(prior: Prior, kind: str, anchors: Mapping[int, np.ndarray], d: int, var_ids: Sequence[int],
             holder: int | None) -> InfoGaussian:
    """The prior over ``var_ids`` with every anchor's strong prior held by the anchor agent itself
    (``holder``: the agent whose prior this is) or by everyone (``holder`` None)."""
    diag, eta = weak_prior(prior, kind, anchors, d, var_ids)
    for pos, v in enumerate(var_ids):
        if v in anchors and (holder is None or v == holder):
            sl = slice(pos * d, pos * d + d)
            diag[sl] = prior.anchor_information
            eta[sl] = prior.anchor_information * anchors[v]
    return InfoGaussian(tuple(var_ids), np.diag(diag), eta, d)


def joint_prior(scenario: Scenario) -> InfoGaussian:
    """The joint prior of the centralized oracle: weak on every position, strong on each anchor at
    its known position."""
    anchors = {a: scenario.positions[a].copy() for a in scenario.anchors}
    return prior_of(scenario.prior, scenario.prior.kind(scenario.models), anchors, scenario.d,
                    tuple(range(scenario.n)), None)
