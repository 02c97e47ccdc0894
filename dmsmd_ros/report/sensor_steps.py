"""The readings of a recorded sensor run in the steps that applied them (docs/sensors.md, "The windows").

An agent with ``input: sensors`` stamps each estimate with the end of the windows it has applied
(:mod:`dmsmd_ros.core.reading_windows`), so its recorded estimates ``s_0, s_1, ...`` (one per step,
``estimate_every: 1``) say that step t applied the readings stamped in ``[s_t, s_{t+1})``.  Every
recorded reading of the agent goes through the agent's own code — its fields
(:mod:`dmsmd_ros.ros.interfaces.sensor_wire`), its frame (:class:`~dmsmd_ros.core.readings.PeerFrames`
with the ``peer_frame`` of the agent's status) and its checks (:class:`~dmsmd_ros.core.readings.Readings`
with the status's ``range_sigma`` and ``bearing_sigma``) — and into the step of its stamp, in the
order the agent applies a step's readings.  What the agent rejected by its clock (a reading that came
after its window was applied, a stale one) the file cannot tell: such a reading is counted here as
applied; the agent's status counts it under ``rejected.stamp_*``.
"""

from __future__ import annotations

from collections import Counter
from collections.abc import Mapping, Sequence
from dataclasses import dataclass

from ..core.measurements import Measurement
from ..core.reading_windows import applied_between
from ..core.readings import PeerFrames, ReadingRejected, Readings, Row
from ..core.scenario import Scenario
from ..ros.interfaces import sensor_wire
from .recording import Recording

SIGMAS = ("range_sigma", "bearing_sigma")


@dataclass(frozen=True)
class SensorConfig:
    """How an agent reads its readings (from its status)."""

    peer_frame: str
    sigmas: dict[str, float]

    @classmethod
    def of(cls, values: Mapping[str, str]) -> SensorConfig | None:
        """From a status's values; None when the agent does not take sensor inputs (or says too little)."""
        if values.get("input") != "sensors" or "peer_frame" not in values:
            return None
        try:
            return cls(values["peer_frame"], {k: float(values.get(k, "0") or 0) for k in SIGMAS})
        except ValueError:
            return None


def agent_steps(scenario: Scenario, agent: int, config: SensorConfig, messages: Sequence[tuple[str, bytes]],
                bounds: Sequence[int]) -> tuple[list[list[Measurement]], Counter[str]]:
    """Agent ``agent``'s measurement rows of each step t (``len(bounds) - 1`` steps) from its recorded
    readings ``messages`` (``(input, CDR bytes)``) and the stamps ``bounds`` of its estimates of
    steps 0, 1, ...; and the readings left out, by the reason the agent rejects them."""
    frames = PeerFrames(config.peer_frame, scenario.neighbors[agent])
    readings = Readings(scenario, agent, config.sigmas)
    left_out: Counter[str] = Counter()
    seen: dict[tuple[int, tuple[str, int]], Row] = {}
    for name, raw in messages:
        try:
            f = sensor_wire.fields(name, raw)
            peer = frames.peer_of(f.frame_id)
            row = readings.row(name, peer, f.values, f.noise)
        except ReadingRejected as exc:
            left_out[exc.reason] += 1
            continue
        key = (f.stamp_ns, (name, peer))
        if key in seen:
            left_out["duplicate"] += 1
            continue
        seen[key] = row
    entries = sorted(seen.items(), key=lambda kv: kv[0])  # (stamp, (input, peer)): the agent's order in a step
    steps = applied_between([stamp for (stamp, _), _ in entries], bounds)
    rows = [row for _, row in entries]
    out = [[Measurement(agent, rows[k].peer, t, rows[k].z, rows[k].noise_cov, rows[k].model) for k in idx]
           for t, idx in enumerate(steps)]
    return out, left_out


def recorded_steps(rec: Recording) -> tuple[list[list[list[Measurement]]], Counter[str], str]:
    """``windows[t][i]``: agent i's rows of step t for every step that each agent's recorded estimates
    bound (as :func:`agent_steps`), the readings left out by reason, and what stopped it ("" when
    nothing did).  It needs every estimate of every agent from step 0 on (``estimate_every: 1``, the
    recording started before the network)."""
    sc = rec.scenario
    if not isinstance(sc, Scenario):
        return [], Counter(), "no scenario in the recording"
    per_agent = []
    left_out: Counter[str] = Counter()
    for i in range(sc.n):
        config = next((c for _, _, v in reversed(rec.status.get(i, [])) if (c := SensorConfig.of(v))), None)
        if config is None:
            return [], left_out, f"no status of agent {i} says how it reads its sensor inputs"
        bounds = [e.stamp_ns for e in sorted(rec.estimates.get(i, []), key=lambda e: e.log_ns)]
        rows, lost = agent_steps(sc, i, config, rec.readings.get(i, []), bounds)
        left_out.update(lost)
        per_agent.append(rows)
    steps = min(len(r) for r in per_agent)
    return [[per_agent[i][t] for i in range(sc.n)] for t in range(steps)], left_out, ""
