"""Timing on a noisy, shared machine: repeats, medians, best-of, and in-run baselines.

Absolute speeds from these machines are not comparable between runs, so every
speed figure is also reported as a ratio against a baseline measured in the same
run.  :func:`reference_seconds` is a fixed numpy workload (batched Cholesky of
small SPD matrices plus a dense product — the kind of work the estimators do),
timed now and again during a run so its drift shows how steady the machine was.
"""

from __future__ import annotations

import statistics
import time
from collections.abc import Callable, Sequence
from dataclasses import dataclass, field
from typing import Any

import numpy as np

from .provenance import load_average

_REF_RNG = np.random.default_rng(2024)
_REF_A = _REF_RNG.standard_normal((2000, 14, 14))
_REF_SPD = _REF_A @ _REF_A.transpose(0, 2, 1) + 14 * np.eye(14)
_REF_M = _REF_RNG.standard_normal((300, 300))


def _reference_once() -> None:
    np.linalg.cholesky(_REF_SPD)
    _REF_M @ _REF_M


def reference_seconds(repeats: int = 7) -> float:
    """Best-of-``repeats`` time of the fixed reference workload (seconds)."""
    best = float("inf")
    for _ in range(repeats):
        t = time.perf_counter()
        _reference_once()
        best = min(best, time.perf_counter() - t)
    return best


@dataclass
class ReferenceLog:
    """Reference-workload times sampled during a run, with the load average at each sample."""

    samples: list[dict[str, Any]] = field(default_factory=list)

    def sample(self, label: str) -> float:
        s = reference_seconds()
        self.samples.append({"label": label, "seconds": s, "load_average": load_average()})
        return s

    def drift(self) -> float:
        """max / min of the samples (1.0 = perfectly steady machine)."""
        v = [s["seconds"] for s in self.samples]
        return max(v) / min(v) if v else float("nan")

    def as_dict(self) -> dict[str, Any]:
        return {"samples": self.samples, "drift_max_over_min": self.drift()}


def median(xs: Sequence[float]) -> float:
    xs = [x for x in xs if x == x]
    return statistics.median(xs) if xs else float("nan")


def interleaved(variants: dict[str, Callable[[], float]], repeats: int) -> dict[str, list[float]]:
    """Run every variant once per repeat, in rotating order, so drift hits all alike.

    Each callable returns one measured figure (e.g. agent-steps/s); the result
    maps variant -> list of ``repeats`` figures.
    """
    names = list(variants)
    out: dict[str, list[float]] = {k: [] for k in names}
    for r in range(repeats):
        order = names[r % len(names):] + names[: r % len(names)]
        for k in order:
            out[k].append(variants[k]())
    return out


def paired_ratios(num: Sequence[float], den: Sequence[float]) -> list[float]:
    """Per-repeat ratios ``num[r] / den[r]`` (both measured in the same repeat)."""
    return [a / b for a, b in zip(num, den, strict=True) if b]
