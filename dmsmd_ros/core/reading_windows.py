"""Steps on the agent's own clock: the readings of a step are those stamped in the windows it closes.

An agent with ``input: sensors`` (docs/sensors.md) has no step numbers from a world: it cuts time
into *windows* ``[k W, (k + 1) W)`` of its clock's epoch time (integer nanoseconds, ``W`` the
parameter ``window``), and each likelihood update takes every reading stamped in the windows
closed since the previous one.  A window is closed once the clock is ``latency`` past its end (the
readings still in transit have arrived), so a step waits for at least one newly closed window and
takes several at once when it comes late (zero, one or many readings of a peer are all fine:
each is its own factor).  The first window is the one holding the agent's start.

:attr:`ReadingWindows.applied_until` is the end of the last window applied (at the start: the
start of the first window); the agent stamps its estimates with it, so a recording tells which
readings each step used: step t took the readings stamped in ``[s_t, s_{t+1})``, ``s_t`` the stamp
of the estimate of step t (:func:`applied_between`).  Within a step the readings are applied in the
order of (stamp, input, peer), which a reading's identity fixes.

A reading is rejected (:class:`~.readings.ReadingRejected`, the reason counted) when it is stamped
more than ``max_future`` ahead of the clock (``stamp_future``) or more than ``max_age`` behind it
(``stamp_stale``), in a window already applied or before the start (``stamp_late``), when the same
input already holds a reading of that peer with that stamp (``duplicate``), when its window holds
:data:`~.limits.MAX_READINGS_PER_WINDOW` readings (``window_full``) or
:data:`~.limits.MAX_PENDING_READINGS` wait in all (``backlog``).
"""

from __future__ import annotations

import bisect
from collections.abc import Hashable, Sequence
from typing import Any

from . import limits
from .readings import ReadingRejected

__all__ = ["ReadingWindows", "applied_between", "seconds_to_ns"]


def seconds_to_ns(seconds: float) -> int:
    return round(float(seconds) * 1e9)


class ReadingWindows:
    """The pending readings of one agent by window, and the boundary of what its steps applied."""

    def __init__(self, window_ns: int, latency_ns: int, max_age_ns: int, max_future_ns: int, start_ns: int, *,
                 per_window: int = limits.MAX_READINGS_PER_WINDOW,
                 pending: int = limits.MAX_PENDING_READINGS) -> None:
        if window_ns <= 0 or latency_ns < 0 or max_age_ns < 0 or max_future_ns < 0:
            raise ValueError("window must be positive, latency, max_age and max_future non-negative")
        self.window, self.latency, self.max_age, self.max_future = window_ns, latency_ns, max_age_ns, max_future_ns
        self.per_window, self.pending_cap = per_window, pending
        #: the end of the last window applied (before the first step: the start of the first window)
        self.applied_until = (start_ns // window_ns) * window_ns
        self._windows: dict[int, dict[tuple[int, Hashable], Any]] = {}  # window -> (stamp, key) -> item
        self.pending = 0

    def add(self, stamp_ns: int, key: Hashable, item: Any, now_ns: int) -> None:
        """Keep ``item`` for the window of ``stamp_ns`` (``key``: the reading's input and peer); raises
        :class:`~.readings.ReadingRejected` (module docstring) and keeps nothing then."""
        if stamp_ns > now_ns + self.max_future:
            raise ReadingRejected("stamp_future", f"stamped {_s(stamp_ns - now_ns)} s ahead of the clock (at most "
                                  f"{_s(self.max_future)} s)")
        if stamp_ns < now_ns - self.max_age:
            raise ReadingRejected("stamp_stale", f"stamped {_s(now_ns - stamp_ns)} s ago (at most "
                                  f"{_s(self.max_age)} s)")
        if stamp_ns < self.applied_until:
            raise ReadingRejected("stamp_late", f"stamped {_s(self.applied_until - stamp_ns)} s before the end of the "
                                  "windows already applied (or before the start): raise latency")
        k = stamp_ns // self.window
        window = self._windows.get(k)
        if window is not None and (stamp_ns, key) in window:
            raise ReadingRejected("duplicate", "a second reading of the same peer with the same stamp")
        if window is not None and len(window) >= self.per_window:
            raise ReadingRejected("window_full", f"{self.per_window} readings in one window already")
        if self.pending >= self.pending_cap:
            raise ReadingRejected("backlog", f"{self.pending_cap} readings already wait for their step")
        if window is None:
            window = self._windows[k] = {}
        window[(stamp_ns, key)] = item
        self.pending += 1

    def closed_until(self, now_ns: int) -> int:
        """The end of the last closed window: every window ending at or before ``now - latency``."""
        return ((now_ns - self.latency) // self.window) * self.window

    def take(self, now_ns: int) -> list[tuple[int, Any]] | None:
        """``(stamp, item)`` of every reading of the windows closed since the last take, in the order of
        ``(stamp, key)`` (keys of one type, comparable: the agent's are ``(input, peer)``), and those
        windows count as applied; None while no new window has closed."""
        until = self.closed_until(now_ns)
        if until <= self.applied_until:
            return None
        last = until // self.window
        out = []
        for k in sorted(w for w in self._windows if w < last):
            window = self._windows.pop(k)
            self.pending -= len(window)
            out.extend(sorted(window.items(), key=lambda kv: kv[0]))
        self.applied_until = until
        return [(stamp, item) for (stamp, _), item in out]


def applied_between(stamps: Sequence[int], bounds: Sequence[int]) -> list[list[int]]:
    """Which step applied each reading: for the estimate stamps ``bounds`` ``s_0 <= s_1 <= ...`` (module
    docstring), the indices of ``stamps`` in ``[s_t, s_{t+1})``, per step t; readings outside
    ``[s_0, s_last)`` are in none."""
    out: list[list[int]] = [[] for _ in range(max(len(bounds) - 1, 0))]
    for idx, s in enumerate(stamps):
        t = bisect.bisect_right(bounds, s) - 1
        if 0 <= t < len(out):
            out[t].append(idx)
    return out


def _s(ns: int) -> str:
    return f"{ns / 1e9:.3g}"
