"""Joining the neighbours that went on: a node whose every active neighbour is two or more steps ahead.

After ``timeout`` in its current step with nothing in the inbox for it, a node whose every neighbour
not silent has sent a valid message for step ``t + 2`` or later (:meth:`.neighbour_waits.NeighbourWaits.catch_up_to`)
continues from the earliest of those messages' keys, keeping its belief: the inbox keeps what is
for that key or later, the messages ahead join it, and the node's messages of the new step go out.
"""

from __future__ import annotations

from collections.abc import Mapping
from typing import Any

from .neighbour_waits import NeighbourWaits


class CatchUp:
    """Mixin of a node with an inbox keyed by ``_inbox_key(message)`` (the key of the node's own
    position: ``_key()``) and ``_ahead``, each neighbour's latest accepted message two or more steps
    ahead; ``_restart_at(target, key)`` restarts the node's state there and returns its outbox."""

    waits: NeighbourWaits
    params: Mapping[str, Any]
    counters: Any
    _inbox: Any  # key -> sender -> message (a defaultdict)
    _ahead: dict[int, Any]
    get_logger: Any  # the node's
    _publish_outbox: Any  # :class:`.outbox.Outbox`
    _publish_status: Any
    _advance: Any
    _created: float | None  # when the node first ran (:mod:`.first_messages`)

    def _key(self) -> Any:
        raise NotImplementedError

    def _inbox_key(self, m: Any) -> Any:
        raise NotImplementedError

    def _restart_at(self, target: int, key: Any) -> list[Any]:
        raise NotImplementedError

    def _go_on_without(self, missing: list[int], t: int, timed_out: bool) -> bool:
        """Whether to take the step (round) at step ``t`` without ``missing``: once the wait is over
        (:meth:`.neighbour_waits.NeighbourWaits.over`), unless the neighbours went on without the node (it
        joins them instead of stepping alone); the misses are counted."""
        if not self.waits.over(missing, self._created, timed_out):
            return False
        if self._maybe_catch_up(t):
            return False
        self.waits.time_out(missing)
        return True

    def _maybe_catch_up(self, t: int) -> bool:
        """Join the neighbours when they are all two or more steps ahead (module docstring; the
        node was restarted, or they gave up on it).  A forged message on one neighbour's topic
        cannot trigger this while the genuine messages keep coming, nor take the node past the
        earliest genuine step.  (The latest messages of neighbours in lockstep can be several steps
        apart when they arrive: a fast team, a loaded machine; the earliest is the safe target.)
        Returns whether it caught up."""
        if self._inbox.get(self._key()):
            return False
        joined = self.waits.catch_up_to(t, self._ahead, int(self.params["steps"]))
        if joined is None:
            return False
        target, active = joined
        key = min(self._inbox_key(self._ahead[j]) for j in active)  # the earliest of their latest messages
        outbox = self._restart_at(target, key)
        self.counters["catch_ups"] += 1
        self.get_logger().warning(f"neighbours are at step {target}, I was at {t}: catching up")
        for k in [x for x in self._inbox if x < key]:
            del self._inbox[k]
        for j, m in self._ahead.items():
            mk = self._inbox_key(m)
            if mk >= key and j not in self._inbox[mk]:
                self._inbox[mk][j] = m
        self._ahead.clear()
        self.waits.caught_up()
        self._publish_outbox(outbox)
        self._publish_status(force=True)
        self._advance()
        return True
