"""The batch simulator: every agent's step function, in lock-step, without ROS.

:func:`simulate` runs one algorithm on a scenario for ``steps`` synchronous
steps with the measurements of :func:`dmsmd_ros.core.measurements.generate_step`
and records what every agent believes after each step — for the pooling algorithms at the
point of the configured reading (``scenario.pooling.estimate``; index t holds the estimate that
uses the measurements of steps ``0..t-1``).  ``path="agents"`` calls
the per-agent step functions (exactly what the ROS nodes call);
``path="vectorized"`` runs the batched implementation in
:mod:`dmsmd_ros.core.vectorized` (marginal and full only), which a test shows
equal to the per-agent path to 1e-12.
"""

from __future__ import annotations

import time
from collections.abc import Callable, Mapping, Sequence
from typing import Any

import numpy as np

from . import measurements as meas
from .algorithms import ALGORITHMS, AgentContext, Message, centralized, get
from .algorithms.base import check_supported
from .gaussian import InfoGaussian
from .referenced_readings import referenced
from .scenario import Scenario
from .trace import RECORD_MODES, SimulationResult, Trace, TraceRecorder

__all__ = ["RECORD_MODES", "SimulationResult", "Trace", "agent_contexts", "route", "simulate", "simulate_windows"]


def agent_contexts(scenario: Scenario, options: Mapping[str, Any] | None = None) -> list[AgentContext]:
    return [AgentContext.from_scenario(scenario, i, **dict(options or {})) for i in range(scenario.n)]


def route(outboxes: list[list[Message]], n: int) -> list[dict[int, Message]]:
    """Deliver every message to its receiver's inbox (keyed by sender)."""
    inboxes: list[dict[int, Message]] = [{} for _ in range(n)]
    for out in outboxes:
        for m in out:
            inboxes[m.receiver][m.sender] = m
    return inboxes


def simulate(
    scenario: Scenario,
    algorithm: str,
    steps: int,
    seed: int = 0,
    *,
    options: Mapping[str, Any] | None = None,
    record: str = "full",
    path: str = "auto",
    measurements: np.ndarray | None = None,
) -> SimulationResult:
    """Run ``algorithm`` for ``steps`` synchronous steps; deterministic for ``seed``.

    ``measurements`` (``(T, E, d)``) replaces the generated stream (e.g. to run
    several algorithms on the same data, which the seed already guarantees); it is checked as the
    wire checks a world's message (:func:`.measurements.stream_problem`), a ``ValueError`` naming
    the first step and edge that fails.
    ``path``: ``"agents"``, ``"vectorized"`` or ``"auto"`` (vectorized where available).
    """
    if steps < 0:
        raise ValueError("steps must be non-negative")
    options = dict(options or {})
    z = meas.generate(scenario, seed, steps) if measurements is None else np.asarray(measurements, dtype=float)
    if z.shape != (steps, len(scenario.directed_edges), scenario.z_width):
        raise ValueError(f"measurements must have shape {(steps, len(scenario.directed_edges), scenario.z_width)}")
    problem = meas.stream_problem(scenario, z) if measurements is not None else None
    if problem is not None:
        raise ValueError(f"measurements: {problem}")
    from .initialization import resolve_start

    scenario, start = resolve_start(scenario, z)  # a measurement-derived prior mean, else unchanged
    result = _run(scenario, algorithm, steps, seed, z, options, record, path)
    result.start = start
    return result


def _run(scenario: Scenario, algorithm: str, steps: int, seed: int, z: np.ndarray, options: dict[str, Any],
         record: str, path: str) -> SimulationResult:
    if algorithm == "centralized":
        return _simulate_centralized(scenario, steps, seed, z, options, record)
    check_supported(get(algorithm), scenario)
    if path == "auto":
        from . import vectorized

        path = "vectorized" if vectorized.supports(algorithm, options, scenario) else "agents"
    if path == "vectorized":
        from . import vectorized

        return vectorized.simulate(scenario, algorithm, steps, seed, z, options, record)
    if path != "agents":
        raise ValueError(f"path must be 'agents', 'vectorized' or 'auto', got {path!r}")
    return _simulate_agents(scenario, algorithm, steps, seed, z, options, record,
                            lambda t, i: meas.for_agent(scenario, z[t], i, t))


def simulate_windows(
    scenario: Scenario,
    algorithm: str,
    windows: Sequence[Sequence[Sequence[meas.Measurement]]],
    *,
    options: Mapping[str, Any] | None = None,
    record: str = "full",
) -> SimulationResult:
    """The batch run of given measurement windows: ``windows[t][i]`` are agent i's measurement rows of
    step t — any number per neighbour, each its own factor (the readings of a sensor in the windows of
    its step, :mod:`.reading_windows`) — through the per-agent step functions, as :func:`simulate`.
    The prior is the scenario's as given (no measurement-derived start); ``measurements`` of the
    result is empty (``(0, E, M)``: the rows are not one per edge and step).  As an agent with
    ``input: sensors`` does, each agent applies of its rows those that have a reference under its belief
    before the update (:mod:`.referenced_readings`); the others are withheld."""
    steps = len(windows)
    if any(len(w) != scenario.n for w in windows):
        raise ValueError(f"windows[t] must hold the rows of each of the {scenario.n} agents")
    for t, w in enumerate(windows):
        for i, rows in enumerate(w):
            if any(m.observer != i or m.step != t for m in rows):
                raise ValueError(f"windows[{t}][{i}]: rows of agent {i} at step {t} expected")
    if algorithm == "centralized":
        raise ValueError("simulate_windows runs the per-agent algorithms")
    check_supported(get(algorithm), scenario)
    z = np.zeros((0, len(scenario.directed_edges), scenario.z_width))
    return _simulate_agents(scenario, algorithm, steps, 0, z, dict(options or {}), record,
                            lambda t, i: list(windows[t][i]), referenced_rows=True)


def _simulate_agents(
    scenario: Scenario, algorithm: str, steps: int, seed: int, z: np.ndarray,
    options: dict[str, Any], record: str, rows_of: Callable[[int, int], list[meas.Measurement]],
    *, referenced_rows: bool = False,
) -> SimulationResult:
    alg = ALGORITHMS[algorithm]
    n = scenario.n
    ctxs = agent_contexts(scenario, options)
    started = time.perf_counter()
    inits = [alg.init(c) for c in ctxs]
    states = [s for s, _ in inits]
    outboxes = [o for _, o in inits]
    phased = hasattr(alg, "combine")  # the pooling algorithms: rounds and readings (algorithms/base.py)
    rounds = scenario.pooling.rounds if phased else 1
    pooled = phased and scenario.pooling.estimate == "pooled"
    rec = TraceRecorder(record, [alg.estimate(c, s).var_ids for c, s in zip(ctxs, states, strict=True)], steps,
                    scenario.d, list(range(n)))

    def estimates() -> list[InfoGaussian]:
        return [alg.estimate(c, s) for c, s in zip(ctxs, states, strict=True)]

    def rows(t: int, i: int) -> list[meas.Measurement]:
        if not referenced_rows:
            return rows_of(t, i)
        return referenced(alg.estimate(ctxs[i], states[i]), rows_of(t, i))[0]

    def combine_rounds(sent: np.ndarray | None, sent_bytes: np.ndarray | None) -> None:
        nonlocal states, outboxes
        for _ in range(rounds):
            if sent is not None and sent_bytes is not None:
                sent += [sum(m.floats for m in out) for out in outboxes]
                sent_bytes += [sum(m.wire_bytes(rounds) for m in out) for out in outboxes]
            inboxes = route(outboxes, n)
            pairs = [alg.combine(c, states[i], inboxes[i]) for i, c in enumerate(ctxs)]
            states, outboxes = [p[0] for p in pairs], [p[1] for p in pairs]

    if not pooled:
        rec.put(0, estimates())
    floats = np.zeros((steps, n), dtype=np.int64)
    sizes = np.zeros((steps, n), dtype=np.int64)
    for t in range(steps):
        if phased:
            combine_rounds(floats[t], sizes[t])
            if pooled:
                rec.put(t, estimates())
            pairs = [alg.adapt(c, states[i], rows(t, i)) for i, c in enumerate(ctxs)]
        else:
            inboxes = route(outboxes, n)
            floats[t] = [sum(m.floats for m in out) for out in outboxes]
            sizes[t] = [sum(m.wire_bytes() for m in out) for out in outboxes]
            pairs = [alg.step(c, states[i], inboxes[i], rows(t, i)) for i, c in enumerate(ctxs)]
        states, outboxes = [p[0] for p in pairs], [p[1] for p in pairs]
        if not pooled:
            rec.put(t + 1, estimates())
    if pooled:  # the pooled estimate of the last step needs that step's messages
        combine_rounds(None, None)
        rec.put(steps, estimates())
    beliefs = estimates()
    wall = time.perf_counter() - started
    stored = np.array([alg.stored_floats(c, s) for c, s in zip(ctxs, states, strict=True)])
    return SimulationResult(
        scenario, algorithm, steps, seed, options, z, rec.trace, floats, stored, wall, "agents", beliefs, sizes
    )


def _simulate_centralized(
    scenario: Scenario, steps: int, seed: int, z: np.ndarray, options: dict[str, Any], record: str
) -> SimulationResult:
    started = time.perf_counter()
    state = centralized.init(scenario)
    rec = TraceRecorder(record, [state.belief.var_ids], steps, scenario.d, [0] * scenario.n)
    rec.put(0, [state.belief])
    for t in range(steps):
        state = centralized.step(scenario, state, z[t])
        rec.put(t + 1, [state.belief])
    wall = time.perf_counter() - started
    k = state.belief.dim
    return SimulationResult(
        scenario, "centralized", steps, seed, options, z, rec.trace,
        np.zeros((steps, scenario.n), dtype=np.int64), np.full(scenario.n, k * (k + 1) // 2 + k),
        wall, "central", [state.belief], np.zeros((steps, scenario.n), dtype=np.int64),
    )
