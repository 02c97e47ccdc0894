"""Waiting for neighbours in synchronous rounds: timeouts, silences, late messages and catch-ups.

One rule set for the localization agents (:mod:`..localization.agent_node`) and the mapping robots
(:mod:`..mapping.mapper_node`); the nodes keep what differs (rounds and measurements, point queues):

* a node *ready* for a step (round) waits for every neighbour that is not silent; the wait ends
  ``timeout`` seconds after it became ready, or, for a neighbour never heard from (it may still be
  starting), ``start_timeout`` after the node's own start;
* a neighbour missing when the wait ends is left out of that step (counted ``timeouts``), and after
  ``silence_after`` consecutive misses it is *silent*: not waited for until it is heard again;
* a neighbour's message for a step taken without it is *late*, not stale (:mod:`.lateness`): it is
  counted ``late`` and ends the silence;
* a node whose every active neighbour has sent a message two or more steps ahead, after waiting
  ``timeout`` in its current step, joins them at the earliest of those steps (the node was
  restarted, or its neighbours gave up on it).
"""

from __future__ import annotations

import time
from collections import Counter
from collections.abc import Mapping, Sequence
from typing import Any

from .lateness import Key, LateMessages


class NeighbourWaits:
    """The waiting state of one node: ``params`` is the node's live parameter mapping (``timeout``,
    ``silence_after``, ``start_timeout``), ``counters`` its status counters, ``logger`` its rclpy
    logger (silences and returns are logged at most every 10 s)."""

    def __init__(self, neighbors: Sequence[int], params: Mapping[str, Any], counters: Counter[str],
                 logger: Any) -> None:
        self.neighbors = tuple(neighbors)
        self.params = params
        self.counters = counters
        self.logger = logger
        self.silent: set[int] = set()
        self.misses: Counter[int] = Counter()
        self.heard: dict[int, float] = {}  # neighbour -> when its last accepted message came
        self.late = LateMessages()
        self.ready_since: float | None = None  # when the node became ready for the step it waits in
        self.step_started = time.monotonic()  # when the node took its last step or pooling round

    # ---- what came -------------------------------------------------------------
    def heard_from(self, sender: int) -> None:
        """A valid message of ``sender``: it is alive (its silence, if any, ends)."""
        self.heard[sender] = time.monotonic()
        if sender in self.silent:
            self.end_silence(sender)

    def accepted(self, sender: int, key: Key) -> None:
        """A valid message of ``sender`` for the current key or later (nothing of it is missed)."""
        self.heard_from(sender)
        self.late.accepted(sender, key)

    def end_silence(self, sender: int) -> None:
        self.silent.discard(sender)
        self.misses[sender] = 0
        self.logger.info(f"neighbour {sender} is back", throttle_duration_sec=10.0)

    def past(self, sender: int, key: Key) -> bool:
        """A message for a passed ``key``: True when it is late (counted, and the sender, if silent,
        is waited for again), False when it is stale (the caller rejects it)."""
        if not self.late.is_late(sender, key):
            return False
        # the neighbour's next message, for a step (round) taken without it: genuine traffic that came
        # too late (it was itself waiting).  A silent neighbour is then alive and only behind: wait for
        # it again, or this node runs ahead of it and every message of it arrives late.
        self.late.late(sender, key)
        self.counters["late"] += 1
        if sender in self.silent:
            self.end_silence(sender)
        return True

    # ---- the wait --------------------------------------------------------------
    def waiting_for(self, have: Mapping[int, object]) -> list[int]:
        """The neighbours not silent whose message for the current key is not in ``have``."""
        return [j for j in self.neighbors if j not in have and j not in self.silent]

    def give_up_at(self, missing: Sequence[int], created: float | None) -> float:
        """When to stop waiting for ``missing``: ``timeout`` after the node became ready, and for a
        neighbour never heard from, ``start_timeout`` after the node's own start (``created``)."""
        assert self.ready_since is not None
        deadline = self.ready_since + float(self.params["timeout"])
        if any(j not in self.heard for j in missing):
            deadline = max(deadline, (created or 0.0) + float(self.params["start_timeout"]))
        return deadline

    def over(self, missing: Sequence[int], created: float | None, timed_out: bool) -> bool:
        """The wait for ``missing`` is over (the node is ready from now, if it was not)."""
        if self.ready_since is None:
            self.ready_since = time.monotonic()
        return timed_out or time.monotonic() >= self.give_up_at(missing, created)

    def overdue(self, missing: Sequence[int], created: float | None) -> bool:
        """The watchdog's check: the node is ready, waits for ``missing``, and its wait is over."""
        return self.ready_since is not None and bool(missing) and time.monotonic() >= self.give_up_at(missing,
                                                                                                       created)

    def time_out(self, missing: Sequence[int]) -> None:
        """The step is taken without ``missing``: one miss each, silent after ``silence_after``."""
        for j in missing:
            self.misses[j] += 1
            self.counters["timeouts"] += 1
            if self.misses[j] >= int(self.params["silence_after"]) and j not in self.silent:
                self.silent.add(j)
                self.logger.warning(f"neighbour {j} is silent; continuing without it", throttle_duration_sec=10.0)

    def took(self, key: Key, inbox: Mapping[int, object]) -> None:
        """The step (round) ``key`` is taken with the messages of ``inbox``."""
        for j in inbox:
            self.misses[j] = 0
        if len(inbox) < len(self.neighbors):
            self.late.taken_without(key, self.neighbors, inbox)

    # ---- catching up -----------------------------------------------------------
    def catch_up_to(self, t: int, ahead: Mapping[int, Any], last: int) -> tuple[int, list[int]] | None:
        """``(target, active)``: the earliest step among the active neighbours' messages ahead, and
        those neighbours, when every one has a message (``ahead[j].step``) for step ``t + 2`` or later
        and ``timeout`` has passed since the node entered step ``t`` (and the target is before the
        run's ``last``, when it has one); else None.  A forged message on
        one neighbour's topic cannot trigger this while the genuine messages keep coming."""
        if not ahead or time.monotonic() - self.step_started < float(self.params["timeout"]):
            return None
        active = [j for j in self.neighbors if j not in self.silent]
        if not active or any(j not in ahead for j in active):
            return None
        target = min(ahead[j].step for j in active)
        if target < t + 2 or (last and target >= last):
            return None
        return target, active

    def caught_up(self) -> None:
        self.ready_since = None
        self.step_started = time.monotonic()


__all__ = ["NeighbourWaits"]
