"""What a node sends its neighbours: each message of a step's outbox on the topic to its receiver, counted.

``messages_sent`` and ``bytes_sent`` count the messages and their bytes, ``steps_sent`` the steps whose
messages went out (bytes per step: ``dmsmd_ros/core/wire_size.py``).
"""

from __future__ import annotations

from collections.abc import Iterable
from typing import Any


class Outbox:
    """Mixin of a node with a publisher per neighbour (``_pub_to``): ``_encode_message`` turns one
    message into its bytes (the node's wire layout)."""

    _pub_to: dict[int, Any]
    messages_sent: int = 0
    bytes_sent: int = 0
    steps_sent: int = 0
    _last_sent_step: int | None = None

    def _encode_message(self, m: Any) -> bytes:
        raise NotImplementedError

    def _publish_outbox(self, outbox: Iterable[Any]) -> None:
        for m in outbox:
            raw = self._encode_message(m)
            self._pub_to[m.receiver].publish(raw)
            self.messages_sent += 1
            self.bytes_sent += len(raw)
            if m.step != self._last_sent_step:
                self._last_sent_step = m.step
                self.steps_sent += 1
