"""Receive-side fault injection for tests and experiments: drop and delay incoming marginals.

Injected on the receiving side (the agent's subscription callback), seeded, so a
lossy-link run is reproducible in what is dropped.
"""

from __future__ import annotations

import heapq
import itertools
import time
from collections.abc import Callable
from typing import Any

import numpy as np


class ReceiveFaults:
    def __init__(self, drop_probability: float, max_delay: float, seed: int) -> None:
        if not 0.0 <= drop_probability <= 1.0:
            raise ValueError("drop_probability must lie in [0, 1]")
        if max_delay < 0:
            raise ValueError("max_delay must be non-negative")
        self.drop_probability = drop_probability
        self.max_delay = max_delay
        self._rng = np.random.default_rng(seed)
        self._queue: list[tuple[float, int, int, Any]] = []
        self._seq = itertools.count()
        self.dropped = 0
        self.delayed = 0

    @property
    def active(self) -> bool:
        return self.drop_probability > 0 or self.max_delay > 0

    def receive(self, sender: int, msg: Any, deliver: Callable[[int, Any], None]) -> None:
        if self.drop_probability and self._rng.random() < self.drop_probability:
            self.dropped += 1
            return
        if self.max_delay:
            due = time.monotonic() + self._rng.uniform(0.0, self.max_delay)
            heapq.heappush(self._queue, (due, next(self._seq), sender, msg))
            self.delayed += 1
            return
        deliver(sender, msg)

    def release(self, deliver: Callable[[int, Any], None]) -> None:
        now = time.monotonic()
        while self._queue and self._queue[0][0] <= now:
            _, _, sender, msg = heapq.heappop(self._queue)
            deliver(sender, msg)
