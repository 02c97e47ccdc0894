"""The two ways the nodes of a network run, and how often a synchronous node looks at its waits.

``sync``: rounds keyed by step number, each waiting for the neighbours' messages
(:mod:`.neighbour_waits`); ``async``: a timer at ``rate`` Hz steps with the newest inputs.  Every node
(agent, world, mapper, mapping world) takes its ``mode`` parameter from :data:`MODES`.
"""

from __future__ import annotations

MODES = ("sync", "async")


def watchdog_period(rate: float, timeout: float) -> float:
    """Sync mode: seconds between two watchdog runs (start, timeouts, catch-up, status heartbeat):
    ``1 / rate`` or a 40th of the timeout, whichever is shorter, but not under 20 ms (a timeout is
    noticed within 2.5% of it, or 20 ms).  The executables' defaults (rate 20, timeout 2 s): 50 ms."""
    return min(1.0 / rate, max(0.02, timeout / 40.0))
