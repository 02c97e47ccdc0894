"""One synchronous step of any algorithm on any path, for timing (no recording).

:func:`make_stepper` builds the estimator (not timed by the callers) and
returns an object whose ``step(t, z_t)`` advances every agent by one step —
the same calls the batch simulator makes (:mod:`dmsmd_ros.core.simulation`):
the per-agent step functions (``path="agents"``), the batched engines of
:mod:`dmsmd_ros.core.vectorized` (``"vectorized"``) or the centralized oracle.
"""

from __future__ import annotations

from typing import Any, Protocol

import numpy as np

from ..core import measurements as meas
from ..core.algorithms import ALGORITHMS, centralized
from ..core.scenario import Scenario
from ..core.simulation import agent_contexts, route
from ..core.vectorized import FullEngine, MarginalEngine

#: (algorithm, path) pairs the scaling benchmark times
VARIANTS: tuple[tuple[str, str], ...] = (
    ("centralized", "central"),
    ("marginal", "vectorized"),
    ("marginal", "agents"),
    ("full", "vectorized"),
    ("full", "agents"),
    ("gabp", "agents"),
    ("gabp_online", "agents"),
    ("cbp", "agents"),
)


class Stepper(Protocol):
    def step(self, t: int, z_t: np.ndarray) -> None: ...


class _Central:
    def __init__(self, scenario: Scenario) -> None:
        self.scenario = scenario
        self.state = centralized.init(scenario)

    def step(self, t: int, z_t: np.ndarray) -> None:
        self.state = centralized.step(self.scenario, self.state, z_t)


class _Engine:
    def __init__(self, engine: MarginalEngine | FullEngine, scenario: Scenario) -> None:
        self.engine, self.scenario = engine, scenario

    def step(self, t: int, z_t: np.ndarray) -> None:
        self.engine.step(z_t, self.scenario.alpha(t))


class _Agents:
    def __init__(self, scenario: Scenario, algorithm: str, options: dict[str, Any]) -> None:
        self.scenario = scenario
        self.alg = ALGORITHMS[algorithm]
        self.ctxs = agent_contexts(scenario, options)
        inits = [self.alg.init(c) for c in self.ctxs]
        self.states = [s for s, _ in inits]
        self.outboxes = [o for _, o in inits]

    def step(self, t: int, z_t: np.ndarray) -> None:
        sc, n = self.scenario, self.scenario.n
        inboxes = route(self.outboxes, n)
        states, outboxes = [], []
        for i, c in enumerate(self.ctxs):
            s, out = self.alg.step(c, self.states[i], inboxes[i], meas.for_agent(sc, z_t, i, t))
            states.append(s)
            outboxes.append(out)
        self.states, self.outboxes = states, outboxes


def make_stepper(scenario: Scenario, algorithm: str, path: str, *, threads: int | None = None,
                 options: dict[str, Any] | None = None) -> Stepper:
    if algorithm == "centralized":
        return _Central(scenario)
    if path == "vectorized":
        if algorithm == "marginal":
            return _Engine(MarginalEngine(scenario, threads=threads), scenario)
        if algorithm == "full":
            return _Engine(FullEngine(scenario), scenario)
        raise ValueError(f"no vectorized path for {algorithm!r}")
    if path == "agents":
        return _Agents(scenario, algorithm, dict(options or {}))
    raise ValueError(f"unknown path {path!r}")


def full_state_bytes(n: int, d: int = 2) -> int:
    """Bytes of all DSMD beliefs (``n`` information matrices of ``(n d)^2`` doubles)."""
    return 8 * n * (n * d) ** 2


def label(algorithm: str, path: str) -> str:
    """``marginal (vectorized)``, ``full (agents)``, ``gabp``, ``centralized``..."""
    return f"{algorithm} ({path})" if algorithm in ("marginal", "full") else algorithm
