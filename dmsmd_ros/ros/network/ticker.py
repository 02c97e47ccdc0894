"""Many periodic callbacks from one ROS timer.

rclpy's experimental EventsExecutor (Jazzy, rclpy 7.1) was seen deadlocking with
one timer thread per ROS timer when a process holds dozens of timers (all
timer threads blocked on one mutex while the executor polls).  The single-process
driver therefore gives its nodes a :class:`Ticker` instead of their own timers and
drives it from a single ROS timer.  A due callback runs once per tick at most
(no catch-up bursts when the process is slow).
"""

from __future__ import annotations

import time
from collections.abc import Callable
from dataclasses import dataclass


@dataclass
class _Job:
    period: float
    fn: Callable[[], None]
    due: float


class Ticker:
    def __init__(self) -> None:
        self._jobs: list[_Job] = []

    def add(self, period: float, fn: Callable[[], None]) -> None:
        if period <= 0:
            raise ValueError("period must be positive")
        self._jobs.append(_Job(period, fn, time.monotonic() + period))

    @property
    def min_period(self) -> float:
        return min((j.period for j in self._jobs), default=0.1)

    def tick(self) -> None:
        now = time.monotonic()
        for job in self._jobs:
            if now >= job.due:
                job.due = now + job.period
                job.fn()


def periodic(node, ticker: Ticker | None, period: float, fn: Callable[[], None]) -> None:
    """``node.create_timer(period, fn)``, or the same job on ``ticker`` when one is given."""
    if ticker is None:
        node.create_timer(period, fn)
    else:
        ticker.add(period, fn)
