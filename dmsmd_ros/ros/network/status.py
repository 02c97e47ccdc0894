"""A network node's status: a ``diagnostic_msgs/DiagnosticArray`` on its status topic.

The status (:func:`..interfaces.wire.encode_status`) goes out forced when the node starts, every
``status_every`` steps and when it has finished; between those, unforced calls (the watchdog's) send
it at most once per heartbeat period, which is longer while the node waits in a step than while it
steps (:func:`..interfaces.wire.heartbeat_period`).  Its level is a warning while a neighbour is
silent or anything was rejected.
"""

from __future__ import annotations

import time
from collections import Counter
from collections.abc import Callable, Mapping
from typing import Any

from ..interfaces import wire
from .neighbour_waits import NeighbourWaits


class NodeStatus:
    """Mixin of a network node: ``status_name`` (``dmsmd/<kind>_<id>``), ``status_values()`` the
    key-values, ``_status_level_text(values)`` the level and text (default: a warning while a neighbour
    is silent or anything was rejected; ``step <t>``); ``_before_final_status`` what goes out before the
    status that says finished."""

    status_name: str
    _pub_status: Any
    _last_status: float
    waits: NeighbourWaits
    rejected: Counter[str]
    params: Mapping[str, Any]
    state: Any
    finished: bool
    on_finish: Callable[[], None] | None
    get_clock: Any  # the node's

    def status_values(self) -> dict[str, object]:
        raise NotImplementedError

    def _status_level_text(self, values: dict[str, object]) -> tuple[int, str]:
        return (1 if (self.waits.silent or self.rejected) else 0), f"step {self.state.step}"

    def _publish_status(self, force: bool = False) -> None:
        now = time.monotonic()
        if not force and now - self._last_status < wire.heartbeat_period(now - self.waits.step_started):
            return
        self._last_status = now
        values = self.status_values()
        level, text = self._status_level_text(values)
        self._pub_status.publish(wire.encode_status(self.status_name, self.get_clock().now().to_msg(), values, level,
                                                    text))

    def _status_every(self, step: int) -> None:
        """The forced status of every ``status_every``-th step."""
        if step % int(self.params["status_every"]) == 0:
            self._publish_status(force=True)

    def _before_final_status(self) -> None:
        pass

    def _finish(self) -> None:
        """The last step is done: the status says finished (after ``_before_final_status``, even when
        that fails), then the driver is told (``on_finish``)."""
        self.finished = True
        try:
            self._before_final_status()
        finally:
            self._publish_status(force=True)
        if self.on_finish is not None:
            self.on_finish()
