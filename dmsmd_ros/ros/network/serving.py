"""Sync serving: a node that feeds robots their data (the mapping world, the player) as fast as they take it.

Each consumer (a mapper) reports in its status how many of its data messages it has taken in
(``scans``) and how many of those it has begun to use (``scans_used``), its ``step``, what it waits
for (``waiting_for``) and whether it has ``finished``.  :class:`ServeAhead` keeps, per robot, the
sequence number of the next message to publish and answers how far to publish:

* up to ``scans_used + lookahead`` (the consumer's queue never runs dry, and never holds more than
  ``lookahead`` messages it has not begun);
* from ``scans`` again when the consumer went back (it was restarted) or is behind what was sent
  by more than the server knows of (the server was restarted);
* from ``scans`` again when the consumer has waited for data (``waiting_for: points``) at the same
  ``(step, scans)`` for ``resend_after`` seconds: messages were lost (it drops what it has already).

A consumer is served once its own subscriptions on the robot's topics have matched
(:func:`consumer_matched`): messages sent before would be lost.
"""

from __future__ import annotations

from dataclasses import dataclass
from typing import Any

from ..interfaces import wire
from .graph import subscriber_matched


@dataclass(frozen=True)
class ConsumerStatus:
    step: int
    scans: int  # data messages taken in
    scans_used: int  # of which the consumer has begun to use
    waiting_for: str
    finished: bool = False  # it has taken its last step


def read_status(msg: wire.DiagnosticArray) -> ConsumerStatus | None:
    """The serving fields of a consumer's status; None when they cannot be read."""
    try:
        values = wire.decode_status(msg)
        scans = int(values["scans"])
        return ConsumerStatus(int(values["step"]), scans, int(values.get("scans_used", scans)),
                              values.get("waiting_for", ""), values.get("finished") == "True")
    except (wire.WireError, KeyError, ValueError):
        return None


class ServeAhead:
    """Per robot, the next message to publish and how far to publish (module docstring)."""

    def __init__(self, robots: int, lookahead: int, resend_after: float) -> None:
        self.lookahead = lookahead
        self.resend_after = resend_after
        self.sent = [0] * robots  # next sequence number to publish to each robot
        self._reported: list[tuple[int, int, float]] = [(-1, -1, 0.0)] * robots  # (step, scans, since)

    def target(self, robot: int, st: ConsumerStatus, now: float) -> int:
        """After the status ``st`` of ``robot``'s consumer at time ``now`` (s, monotonic): publish its
        messages ``sent[robot] ..`` up to this number (exclusive)."""
        step, used = st.step, st.scans
        last_step, last_used, since = self._reported[robot]
        if (step, used) != (last_step, last_used):
            self._reported[robot] = (step, used, now)
        if used < last_used or used > self.sent[robot]:
            self.sent[robot] = used  # the consumer restarted, or the server did: serve from where it is
            self._reported[robot] = (step, used, now)
        elif st.waiting_for == "points" and (step, used) == (last_step, last_used) and \
                now - since >= self.resend_after:
            self._reported[robot] = (step, used, now)
            self.sent[robot] = used  # lost messages: send them again (the consumer drops what it has)
        return st.scans_used + self.lookahead


def consumer_matched(node: Any, publishers: list[Any], consumer: str) -> bool:
    """Node ``consumer`` (in ``node``'s namespace) has matched every one of ``publishers``."""
    return all(subscriber_matched(node, pub, consumer) for pub in publishers)


__all__ = ["ConsumerStatus", "ServeAhead", "consumer_matched", "read_status"]
