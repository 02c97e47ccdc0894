"""Small statistics used by the accuracy tables: settling time, NEES honesty, paired tests."""

from __future__ import annotations

import math

import numpy as np
from scipy import stats as sps


def settle_time(curve: np.ndarray, fraction: float) -> int | None:
    """First step after which ``curve`` stays at or below ``fraction * curve[0]`` (None: not within T)."""
    c = np.asarray(curve, dtype=float)
    above = np.nonzero(c > fraction * c[0])[0]
    if len(above) == 0:
        return 0
    last = int(above[-1])
    return None if last == len(c) - 1 else last + 1


def nees_interval(d: int, samples: int, level: float = 0.95) -> tuple[float, float]:
    """Two-sided interval of the mean of ``samples`` independent chi^2_d NEES values.

    Agents in one run are correlated, so the benchmarks pass the number of
    *seeds* (not seeds x agents): the wide, safe interval.
    """
    lo, hi = sps.chi2.ppf([(1 - level) / 2, (1 + level) / 2], d * samples)
    return float(lo / samples), float(hi / samples)


def nees_class(value: float, interval: tuple[float, float]) -> str:
    if not math.isfinite(value):
        return "n/a"
    if value < interval[0]:
        return "conservative"
    if value > interval[1]:
        return "overconfident"
    return "honest"


def paired(a: np.ndarray, b: np.ndarray) -> dict[str, float]:
    """Paired comparison of ``a`` and ``b`` over the same seeds (same measurements).

    ``rel`` = mean(a - b) / mean(b); ``p`` = two-sided paired t-test p-value;
    ``wins`` = fraction of seeds with a < b.
    """
    a, b = np.asarray(a, float), np.asarray(b, float)
    diff = a - b
    if len(a) > 1 and np.std(diff) > 0:
        p = float(sps.ttest_rel(a, b).pvalue)
    else:
        p = float("nan") if len(a) <= 1 else (1.0 if np.all(diff == 0) else 0.0)
    mb = float(np.mean(b))
    return {"rel": float(np.mean(diff) / mb) if mb else float("nan"), "p": p, "wins": float(np.mean(diff < 0))}
