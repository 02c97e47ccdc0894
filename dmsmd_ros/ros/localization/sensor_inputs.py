"""An agent's sensor inputs (parameter ``input: sensors``): readings of standard messages, in windows of its clock.

Instead of the world's step-keyed measurements the agent subscribes to ``agent_<i>/<input>`` for
every input its edges' models take (:data:`dmsmd_ros.core.readings.INPUTS`: ``range`` for range and
range-bearing edges, ``bearing`` for bearing and range-bearing edges, ``relative`` and
``relative_covariance`` for relative positions).  Each message is read from its CDR bytes
(anything longer than the longest valid message is rejected unread as ``oversized``), its
frame names the peer (:class:`~dmsmd_ros.core.readings.PeerFrames`), its numbers become a checked
row (:class:`~dmsmd_ros.core.readings.Readings`) and its stamp puts it into a window of the agent's
clock (:class:`~dmsmd_ros.core.reading_windows.ReadingWindows`).  A step's likelihood is
:meth:`SensorInputs.take`: every row of the windows closed since the last step.  A rejection is
counted by reason on the agent (``rejected.<reason>``) and logged once per reason and input.
docs/sensors.md is the user's reference.
"""

from __future__ import annotations

from collections.abc import Callable
from functools import partial
from typing import Any

from ...core.measurements import Measurement
from ...core.reading_windows import ReadingWindows, seconds_to_ns
from ...core.readings import PeerFrames, ReadingRejected, Readings
from ...core.scenario import Scenario
from ..conventions.params import ConfigurationError
from ..interfaces import sensor_wire, topics

#: the parameters of the sensor inputs (their descriptors are in configuration.AGENT_PARAMETERS)
SIGMA_PARAMETERS = ("range_sigma", "bearing_sigma")


class SensorInputs:
    """The readings of agent ``agent_id`` (module docstring); created by the agent node in ``input: sensors``."""

    def __init__(self, node: Any, scenario: Scenario, agent_id: int, params: dict[str, Any], qos: Any,
                 reject: Callable[[str, int | str, str], None], counters: Any, now_ns: Callable[[], int]) -> None:
        self.agent_id = agent_id
        self._params = {k: params[k] for k in ("window", *SIGMA_PARAMETERS)}
        self.reject, self.counters, self.now_ns = reject, counters, now_ns
        try:
            self.readings = Readings(scenario, agent_id, {k: float(params[k]) for k in SIGMA_PARAMETERS})
            self.frames = PeerFrames(str(params["peer_frame"]), scenario.neighbors[agent_id])
            self.windows = ReadingWindows(seconds_to_ns(params["window"]), seconds_to_ns(params["latency"]),
                                          seconds_to_ns(params["max_reading_age"]),
                                          seconds_to_ns(params["max_clock_skew"]), now_ns())
        except ValueError as exc:
            raise ConfigurationError(f"parameter {exc}") from None
        self._max_bytes = {name: sensor_wire.max_bytes(name, self.frames.longest) for name in self.readings.inputs}
        rel = topics.RELATIVE
        for name in self.readings.inputs:
            node.create_subscription(sensor_wire.message_class(name), topics.sensor(rel, agent_id, name),
                                     partial(self._on_reading, name), qos, raw=True)

    def status_values(self) -> dict[str, object]:
        """What the agent's status adds: how its readings are read (a recording's report reads them so)."""
        return {"input": "sensors", "peer_frame": self.frames.pattern, "window": self._params["window"],
                **{k: self._params[k] for k in SIGMA_PARAMETERS}}

    @property
    def applied_until_ns(self) -> int:
        """The end of the windows applied so far (what the agent stamps its estimates with)."""
        return self.windows.applied_until

    def _on_reading(self, name: str, raw: bytes) -> None:
        try:
            if len(raw) > self._max_bytes[name]:
                self.reject("oversized", name, f"{len(raw):,} bytes; the longest valid message has "
                            f"{self._max_bytes[name]:,}")
                return
            f = sensor_wire.fields(name, raw)
            peer = self.frames.peer_of(f.frame_id)
            row = self.readings.row(name, peer, f.values, f.noise)
            self.windows.add(f.stamp_ns, (name, peer), row, self.now_ns())
            self.counters["readings"] += 1
        except ReadingRejected as exc:
            self.reject(exc.reason, name, exc.detail)
        except Exception as exc:  # nothing may escape a callback
            self.reject("internal", name, f"{type(exc).__name__}: {exc}")

    def take(self, step: int) -> list[Measurement] | None:
        """The rows of step ``step``: every reading of the windows closed since the last take (None
        while no new window has closed)."""
        taken = self.windows.take(self.now_ns())
        if taken is None:
            return None
        i = self.agent_id
        return [Measurement(i, row.peer, step, row.z, row.noise_cov, row.model) for _, row in taken]
