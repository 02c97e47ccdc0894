"""A node's first messages wait until every neighbour listens (DDS discovery takes a moment).

The node starts once every neighbour's own node (``<kind>_<j>`` of its namespace, :mod:`.graph`) has
matched the publisher to it, or ``start_timeout`` seconds after the node first ran (then with one
warning); starting sends the outbox of its initial state.  The wait's clock starts when the node
first runs, not at construction: a driver may create nodes for a while.
"""

from __future__ import annotations

import time
from collections.abc import Mapping
from typing import Any

from .graph import subscriber_matched


class FirstMessages:
    """Mixin of a node with a publisher per neighbour (``_pub_to``): ``neighbour_kind`` names the
    neighbours' nodes; ``_may_start`` (default True) can hold the start back after the wait (a start of
    its own to resolve), ``_after_start`` publishes what follows the first messages."""

    neighbour_kind: str
    started: bool
    params: Mapping[str, Any]
    _pub_to: dict[int, Any]
    _listening: set[int]  # neighbours whose own subscription to my messages has matched
    _created: float | None  # when the node first ran
    _initial_outbox: list[Any]
    get_logger: Any  # the node's
    _publish_outbox: Any  # :class:`.outbox.Outbox`

    def _may_start(self) -> bool:
        return True

    def _after_start(self) -> None:
        raise NotImplementedError

    def _neighbours_listening(self) -> bool:
        """Every neighbour's own node has matched my publisher to it (a stray subscriber on the topic
        does not count: see :mod:`.graph`)."""
        for j, pub in self._pub_to.items():
            if j not in self._listening and subscriber_matched(self, pub, f"{self.neighbour_kind}_{j}"):
                self._listening.add(j)
        return len(self._listening) == len(self._pub_to)

    def _start_if_ready(self) -> bool:
        """Send the first messages once the neighbours listen, or the wait is over (module docstring)."""
        if self.started:
            return True
        if self._created is None:
            self._created = time.monotonic()  # not at construction: a driver may create nodes for a while
        matched = self._neighbours_listening()
        if not matched and time.monotonic() - self._created < float(self.params["start_timeout"]):
            return False
        if not self._may_start():
            return False
        if not matched:
            self.get_logger().warning("not every neighbour is listening yet; starting anyway")
        self.started = True
        self._publish_outbox(self._initial_outbox)
        self._initial_outbox = []
        self._after_start()
        return True
