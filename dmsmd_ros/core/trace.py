"""What a batch run records: every estimator's belief after each step, and the run's result.

:class:`Trace` holds the beliefs (all of them, or each agent's own position only), :class:`SimulationResult`
a whole run, and :class:`TraceRecorder` fills a trace while a simulator steps — the per-agent path
(:mod:`.simulation`) and the vectorized one (:mod:`.vectorized`) record through it alike.
"""

from __future__ import annotations

from dataclasses import dataclass, field
from typing import Any

import numpy as np

from .gaussian import InfoGaussian, marginal_moments, mean
from .scenario import Scenario

RECORD_MODES = ("full", "own", "none")


@dataclass
class Trace:
    """What the estimators believed after each step ``t = 0..T`` (``t = 0``: the prior).

    For estimator ``k`` (agent k; the single centralized estimator is ``k = 0``)
    over ``var_ids[k]``: ``means[k]`` is ``(T+1, len(var_ids[k]), d)`` and — with
    ``record="full"`` — ``infos[k]`` is ``(T+1, D, D)``.  With ``record="own"``,
    ``own_means`` ``(T+1, n, d)`` and ``own_covs`` ``(T+1, n, d, d)`` hold each
    agent's estimate of its own position only.
    """

    var_ids: list[tuple[int, ...]]
    means: list[np.ndarray] | None = None
    infos: list[np.ndarray] | None = None
    own_means: np.ndarray | None = None
    own_covs: np.ndarray | None = None


@dataclass
class SimulationResult:
    scenario: Scenario
    algorithm: str
    steps: int
    seed: int
    options: dict[str, Any]
    measurements: np.ndarray  # (T, E, d), aligned with scenario.directed_edges
    trace: Trace
    floats_sent: np.ndarray  # (T, n) floats each agent sent at each step
    stored_floats: np.ndarray  # (n,) at the end
    wall_time: float
    path: str
    final: list[InfoGaussian] = field(default_factory=list)  # last belief of every estimator
    #: (T, n) bytes each agent sent at each step (:mod:`.wire_size`); zeros for the centralized oracle
    bytes_sent: np.ndarray | None = None
    #: the measurement-derived start the run began from (:class:`.initialization.Initialization`), or None
    start: Any = None

    @property
    def n_estimators(self) -> int:
        return len(self.trace.var_ids)


class TraceRecorder:
    """Fills a :class:`Trace` (``mode``: one of :data:`RECORD_MODES`) with the beliefs of each step."""

    def __init__(self, mode: str, var_ids: list[tuple[int, ...]], steps: int, d: int, owner: list[int]) -> None:
        if mode not in RECORD_MODES:
            raise ValueError(f"record must be one of {RECORD_MODES}, got {mode!r}")
        self.mode, self.var_ids, self.d, self.owner = mode, var_ids, d, owner
        self.trace = Trace(var_ids=var_ids)
        if mode == "full":
            self.trace.means = [np.zeros((steps + 1, len(v), d)) for v in var_ids]
            self.trace.infos = [np.zeros((steps + 1, len(v) * d, len(v) * d)) for v in var_ids]
        elif mode == "own":
            n = len(owner)
            self.trace.own_means = np.zeros((steps + 1, n, d))
            self.trace.own_covs = np.zeros((steps + 1, n, d, d))

    def put(self, t: int, beliefs: list[InfoGaussian]) -> None:
        if self.mode == "full":
            for k, g in enumerate(beliefs):
                self.trace.means[k][t] = mean(g)
                self.trace.infos[k][t] = g.info
        elif self.mode == "own":
            for i, k in enumerate(self.owner):
                mu, cov = marginal_moments(beliefs[k], i)
                self.trace.own_means[t, i] = mu
                self.trace.own_covs[t, i] = cov
