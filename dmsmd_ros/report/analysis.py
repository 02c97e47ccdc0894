"""From a :class:`~dmsmd_ros.report.recording.Recording` to the series the report plots.

* **Step of each estimate.**  The estimate message carries no step number (msg_schemas/
  estimate.md), the agent's status does.  An agent publishes its estimate at start (step 0) and
  after every ``estimate_every``-th step, each time before any status of that step, both stamped
  by the agent's clock.  So every status ``(stamp, s)`` sees exactly ``s // e + 1`` estimates
  stamped no later than itself (fewer by the ones sent before the recording began); the report
  finds ``e`` and that offset and checks every status (:func:`estimate_steps`).  When no pair
  fits (a lost message in between, a restarted agent) the steps are interpolated from the
  status stamps and the report says so.
* **Centralized reference.**  The exact posterior after steps ``0..t-1``, recomputed from the
  recorded measurements (deduplicated by observer and step; a step is used only when every
  agent's measurements of it are in the file) with the recorded scenario's prior and noise.
* **Consensus gap** (from the recorded marginals of both ends of every edge: max over edges of
  ``max |mu_i(S_ij) - mu_j(S_ij)|``, as :func:`dmsmd_ros.core.metrics.consensus_gap_of`) and
  **bytes per step** (marginal payloads by their step field) come from the recording directly.
"""

from __future__ import annotations

from dataclasses import dataclass, field
from typing import Any

import numpy as np

from ..core.algorithms import centralized
from ..core.scenario import Scenario
from .losses import Losses, sequence_gaps
from .recording import Recording


@dataclass
class Series:
    agents: list[int]
    truth: np.ndarray | None  # (n, 2)
    steps: dict[int, np.ndarray]  # agent -> step of each estimate
    means: dict[int, np.ndarray]  # agent -> (k, 2)
    covs: dict[int, np.ndarray]  # agent -> (k, 2, 2)
    step_mapping: str  # "exact" | "interpolated" | "index"
    errors: dict[int, np.ndarray] = field(default_factory=dict)  # agent -> (k,)
    central_steps: np.ndarray | None = None
    central_means: np.ndarray | None = None  # (T+1, n, 2)
    central_error: np.ndarray | None = None  # (T+1,) mean over agents
    central_note: str = ""
    map_step: int | None = None  # nonlinear models: the batch MAP of the measurements of steps 0..map_step-1
    map_error: float | None = None  # its error, mean over agents
    consensus_steps: np.ndarray = field(default_factory=lambda: np.zeros(0, dtype=int))
    consensus_gap: np.ndarray = field(default_factory=lambda: np.zeros(0))
    bytes_steps: np.ndarray = field(default_factory=lambda: np.zeros(0, dtype=int))
    bytes_per_agent: np.ndarray = field(default_factory=lambda: np.zeros(0))
    notes: list[str] = field(default_factory=list)
    anchors: tuple[int, ...] = ()  # the scenario's anchors (their error is the prior's, near 0)
    fold: Any = None  # the fold test of the last estimates (core/fold_test.py), or None
    network_fit: Any = None  # the network's goodness of fit of the last estimates (core/fold_test.py), or None
    fold_note: str = ""  # why there is none
    flagged_in_status: tuple[int, ...] = ()  # agents whose last recorded status flags a fold (their own test)

    @property
    def last_step(self) -> int:
        return max((int(s[-1]) for s in self.steps.values() if len(s)), default=0)

    def final(self) -> dict[int, tuple[np.ndarray, np.ndarray, int]]:
        """agent -> (mean, covariance, step) of its last recorded estimate."""
        return {i: (self.means[i][-1], self.covs[i][-1], int(self.steps[i][-1])) for i in self.agents
                if len(self.steps.get(i, ()))}


def estimate_steps(stamps: np.ndarray, status: list[tuple[int, int]]) -> tuple[np.ndarray, str]:
    """Steps of an agent's estimates (stamps sorted) from its statuses ``(stamp, s)``, where ``s``
    is the status's ``estimate_step`` (the step of the agent's latest estimate; recordings
    without it: its ``step``, which is the same for the ``updated`` reading).

    Estimate ``k`` of the file is step ``(k + o) * e``: ``e`` is ``estimate_every`` and ``o`` the
    number of estimates sent before the recording started (a recorder started late, or
    subscribing a moment after the agent's first message).  Both are found from the statuses:
    a status with ``s`` sees ``s // e + 1 - o`` estimates stamped no later than itself.
    """
    status = [(t, s) for t, s in status if s >= 0]  # s = -1: no estimate yet (the pooled reading)
    k = len(stamps)
    if k == 0:
        return np.zeros(0, dtype=int), "exact"
    if not status:
        return np.arange(k), "index"
    status = sorted(status)
    steps = np.array([s for _, s in status])
    seen = np.searchsorted(stamps, np.array([t for t, _ in status]), side="right")
    top = int(steps.max())
    for e in range(1, min(max(top, 1), 1000) + 1):
        o = int(steps[0]) // e + 1 - int(seen[0])
        if o >= 0 and np.array_equal(seen, steps // e + 1 - o):
            return (np.arange(k) + o) * e, "exact"
    ts = np.array([t for t, _ in status], dtype=float)
    return np.rint(np.interp(stamps.astype(float), ts, steps.astype(float))).astype(int), "interpolated"


def _estimate_step(step: int, values: dict[str, str]) -> int:
    """The status's ``estimate_step`` (its ``step`` in recordings without it)."""
    v = values.get("estimate_step")
    try:
        return int(v) if v is not None else step
    except ValueError:
        return step


def _measurement_steps(rec: Recording, last_step: int) -> tuple[np.ndarray, list[str]]:
    """``z`` of shape (T, E, d) for the steps 0..T-1 whose measurements are all known.

    A measurement missing from the file (a standalone recorder can join after the world's first
    burst) is regenerated from the world's seed (in its recorded heartbeat) — but only if every
    recorded measurement equals its regenerated value; the notes say how many were filled in.
    """
    sc = rec.scenario
    assert sc is not None
    e_index = sc.edge_index
    m_width = sc.z_width
    notes: list[str] = []
    seed = rec.world_status.get("seed")
    regenerate = None
    if seed is not None and seed.isdigit():
        from ..core.measurements import generate_step

        def regenerate(t: int) -> np.ndarray:
            return generate_step(sc, int(seed), t)

    zs, filled, mismatch, noise_mismatch = [], 0, 0, 0
    for t in range(last_step):
        got = rec.measurements.get(t, {})
        z = np.full((len(sc.directed_edges), m_width), np.nan)
        for observer, rows in got.items():  # checked as the agents check them: neighbours, the edges' models
            for m in rows:
                k = e_index[(observer, m.target)]
                q = len(m.z)
                z[k] = 0.0
                z[k, :q] = m.z
                if not np.allclose(m.noise_cov, sc.noise_cov[k, :q, :q], rtol=1e-12, atol=0):
                    noise_mismatch += 1
        missing = np.isnan(z).any(axis=1)
        if missing.any() or regenerate is not None:
            ref = regenerate(t) if regenerate is not None else None
            if ref is not None:
                mismatch += int(np.sum(~missing & ~np.all(np.abs(ref - np.nan_to_num(z)) <= 1e-12 * (
                    1 + np.abs(ref)), axis=1)))
            if missing.any():
                if ref is None:
                    break
                z[missing] = ref[missing]
                filled += int(missing.sum())
        zs.append(z)
    if mismatch:
        notes.append(f"{mismatch} recorded measurements differ from the world's seed: measurements missing from "
                     "the recording are not filled in")
        zs = zs[: next((t for t in range(len(zs)) if len(rec.measurements.get(t, {})) < sc.n), len(zs))]
    elif filled:
        notes.append(f"{filled} of {len(zs) * len(sc.directed_edges)} measurements of steps 0..{len(zs) - 1} were "
                     f"not in the recording (the recorder joined after the world had sent them) and were regenerated "
                     f"from the world's seed {seed}; every recorded measurement equals its regenerated value")
    if noise_mismatch:
        notes.append(f"{noise_mismatch} recorded noise covariances differ from the scenario's")
    if rec.rejected_measurements:
        by_reason = ", ".join(f"{r}: {n}" for r, n in sorted(rec.rejected_measurements.items()))
        notes.append(f"{sum(rec.rejected_measurements.values())} recorded measurement messages fail the agents' "
                     f"checks ({by_reason}) and are treated as missing")
    return (np.stack(zs) if zs else np.zeros((0, len(sc.directed_edges), m_width))), notes


def centralized_reference(rec: Recording, last_step: int, z_notes: tuple[np.ndarray, list[str]] | None = None
                          ) -> tuple[np.ndarray, np.ndarray, str]:
    """Means of the centralized estimate after steps 0..t-1 for t = 0..T (T <= last_step): the
    exact posterior for relative positions, centralized GVI for the nonlinear models."""
    sc = rec.scenario
    assert sc is not None
    z, notes = z_notes if z_notes is not None else _measurement_steps(rec, last_step)
    notes = list(notes)
    T = min(len(z), last_step)
    if T < last_step:
        notes.insert(0, f"the recording holds every measurement of steps 0..{T - 1} only; the centralized "
                     f"reference stops at step {T}")
    note = "; ".join(notes)
    from ..core.initialization import resolve

    sc = resolve(sc, z[:T])  # a measurement-derived prior mean, as the run had it
    n, d = sc.n, sc.d
    means = np.zeros((T + 1, n, d))
    state = centralized.init(sc)
    for t in range(T + 1):  # the centralized step: closed form for relative positions, GVI otherwise
        means[t] = np.linalg.solve(state.belief.info, state.belief.eta).reshape(n, d)
        if t < T:
            state = centralized.step(sc, state, z[t])
    return np.arange(T + 1), means, note


def map_reference_error(scenario, z: np.ndarray, truth: np.ndarray) -> float:
    """Mean error over agents of the batch MAP (:func:`dmsmd_ros.core.map_estimate.batch_map`, started
    from the truth) of the measurements ``z``: the best achievable with them."""
    from ..core.map_estimate import batch_map

    est = batch_map(scenario, z)
    return float(np.linalg.norm(est.positions - truth[: scenario.n, :2], axis=1).mean())


def analyse(rec: Recording) -> Series:
    agents = rec.agents
    truth = rec.truth if rec.truth is not None else (rec.scenario.positions if rec.scenario is not None else None)
    steps, means, covs = {}, {}, {}
    mappings = set()
    for i in agents:
        est = sorted(rec.estimates.get(i, []), key=lambda e: e.stamp_ns)
        stamps = np.array([e.stamp_ns for e in est], dtype=np.int64)
        s, how = estimate_steps(stamps, [(t, _estimate_step(st, v)) for t, st, v in rec.status.get(i, [])])
        mappings.add(how)
        steps[i] = s
        means[i] = np.array([e.mean for e in est]).reshape(-1, 2)
        covs[i] = np.array([e.cov for e in est]).reshape(-1, 2, 2)
    mapping = "exact" if mappings <= {"exact"} else ("interpolated" if "interpolated" in mappings else "index")
    ser = Series(agents, truth, steps, means, covs, mapping)
    if rec.scenario is not None:
        ser.anchors = tuple(int(a) for a in rec.scenario.anchors)
    if mapping == "interpolated":
        ser.notes.append("the steps of some estimates were interpolated from status stamps (lost messages, "
                         "a restarted agent or async mode)")
    elif mapping == "index":
        ser.notes.append("no status messages: estimate k is taken as step k")
    if truth is not None:
        for i in agents:
            if len(means[i]) and i < len(truth):
                ser.errors[i] = np.linalg.norm(means[i] - truth[i][None, :2], axis=1)
    if rec.scenario is None:
        ser.central_note = f"centralized reference omitted: {rec.scenario_problem}"
    elif rec.scenario.d != 2:
        ser.central_note = "centralized reference omitted: only 2-D positions are plotted"
    else:
        z_notes = _measurement_steps(rec, ser.last_step)
        ts, cm, note = centralized_reference(rec, ser.last_step, z_notes)
        ser.central_steps, ser.central_means, ser.central_note = ts, cm, note
        if truth is not None:
            ser.central_error = np.linalg.norm(cm - truth[None, : rec.scenario.n, :2], axis=2).mean(axis=1)
            if not rec.scenario.linear and len(ts) > 1:
                ser.map_step = int(ts[-1])
                ser.map_error = map_reference_error(rec.scenario, z_notes[0][: ser.map_step], truth)
        _fold_of_last_estimates(rec, ser, z_notes[0])
    ser.flagged_in_status = tuple(sorted(i for i, rows in rec.status.items()
                                         if rows and max(rows)[2].get("fold_flagged") == "True"))
    if rec.consensus:
        ks = np.array(sorted(rec.consensus))
        ser.consensus_steps = ks
        ser.consensus_gap = np.array([rec.consensus[k] for k in ks])
    if rec.marginal_bytes:
        ks = np.array(sorted(rec.marginal_bytes))
        ser.bytes_steps = ks
        ser.bytes_per_agent = np.array([rec.marginal_bytes[k] for k in ks]) / max(len(agents), 1)
    return ser


def _fold_of_last_estimates(rec: Recording, ser: Series, z: np.ndarray) -> None:
    """The batch summary's fold test (:func:`dmsmd_ros.core.fold_test.own_estimate_test`) on the agents' last
    recorded estimates and the measurements of the steps before them."""
    from ..core import fold_test

    sc = rec.scenario
    fin = ser.final()
    if sc is None or len(fin) < sc.n:
        ser.fold_note = "fold test omitted: not every agent's estimate is in the recording"
        return
    steps = min(s for _, _, s in fin.values())
    if steps < 1 or len(z) < steps:
        ser.fold_note = "fold test omitted: the recording holds no complete step of measurements"
        return
    means = np.array([fin[i][0] for i in range(sc.n)])
    covs = np.array([fin[i][1] for i in range(sc.n)])
    ser.fold = fold_test.own_estimate_test(sc, z[:steps], means, covs)
    ser.network_fit = fold_test.network_fit(sc, z[:steps], means)


def summary_values(rec: Recording, ser: Series) -> dict[str, object]:
    """The numbers of the summary (also written as summary.json)."""
    fin = ser.final()
    out: dict[str, object] = {
        "file": str(rec.path),
        "complete": rec.complete,
        "problem": rec.problem,
        "namespace": rec.namespace,
        "source": rec.info.get("source", ""),
        "scenario": rec.scenario.name if rec.scenario is not None else "",
        "algorithm": rec.algorithm,
        "agents": len(ser.agents),
        "edges": len(rec.scenario.edges) if rec.scenario is not None else None,
        "messages": rec.messages,
        "messages_by_role": dict(sorted(rec.counts.items())),
        "undecodable_messages": rec.bad_messages,
        "rejected_measurements": dict(sorted(rec.rejected_measurements.items())),
        "duration_s": ((rec.last_ns - rec.first_ns) / 1e9) if rec.first_ns is not None else 0.0,
        "last_step": ser.last_step,
        "step_mapping": ser.step_mapping,
        "final_error": None,
        "central_final_error": None,
        "gap_to_central": None,
        "map_final_error": ser.map_error,
        "consensus_gap": float(ser.consensus_gap[-1]) if len(ser.consensus_gap) else None,
        "bytes_per_agent_step": None,
        "bytes_per_agent_by_step": ([float(ser.bytes_per_agent.min()), float(ser.bytes_per_agent.max())]
                                    if len(ser.bytes_per_agent) else None),
        "notes": list(ser.notes) + ([ser.central_note] if ser.central_note else [])
                 + ([ser.fold_note] if ser.fold_note else []),
        "flagged_agents": list(ser.fold.flagged) if ser.fold is not None else None,
        "fold_warning": ser.fold.warning() if ser.fold is not None else None,
        "network_fit_p": ser.network_fit.p_value if ser.network_fit is not None else None,
        "network_fit_warning": ser.network_fit.warning() if ser.network_fit is not None else None,
        "flagged_in_status": list(ser.flagged_in_status),
    }
    if fin and ser.truth is not None:
        out["final_error"] = float(np.mean([np.linalg.norm(m - ser.truth[i][:2]) for i, (m, _, _) in fin.items()]))
    if ser.central_means is not None and fin:
        cm = ser.central_means
        gaps = [np.linalg.norm(m - cm[min(s, len(cm) - 1), i]) for i, (m, _, s) in fin.items() if i < cm.shape[1]]
        out["gap_to_central"] = float(np.mean(gaps)) if gaps else None
        if ser.central_error is not None:
            out["central_final_error"] = float(ser.central_error[-1])
    lost = marginal_losses(rec)
    out["missing_marginals"] = lost.summary()
    out["missing_marginals_line"] = lost.line("marginals")
    if rec.sent_bytes:  # each agent's bytes per step (dmsmd_ros/core/wire_size.py), mean over the agents
        out["bytes_per_agent_step"] = float(np.mean([b / len(rec.sent_steps[i]) for i, b in rec.sent_bytes.items()]))
    return out


def marginal_losses(rec: Recording) -> Losses:
    """The marginals the recording missed (:mod:`.losses`): each sender's messages numbered
    ``step * rounds + round`` (the rounds the messages carry: the agents' parameter may differ from the
    scenario's), its receivers from the stored scenario when there is one."""
    sc = rec.scenario
    rounds = max([r for keys in rec.received.values() for _, r in keys] + [0]) + 1
    neighbors = {i: list(nb) for i, nb in enumerate(sc.neighbors)} if isinstance(sc, Scenario) else None
    seqs = {topic: [s * rounds + r for s, r in keys] for topic, keys in rec.received.items()}
    return sequence_gaps(seqs, neighbors)
