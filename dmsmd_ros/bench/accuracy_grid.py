"""The accuracy grid's definitions: the algorithms and option variants it runs, its configuration,
and the statistics of one cell (graph, noise, algorithm) over the seeds.

:mod:`.accuracy` runs the grid; :mod:`.accuracy_report`, :mod:`.claims` and :mod:`.plots` read its
cells.  All of them import these types from here.
"""

from __future__ import annotations

from dataclasses import dataclass
from typing import Any

import numpy as np

from ..core.graphs import BENCHMARK_GRAPHS
from ..core.pooling import CONSENSUS_ON_MEASUREMENTS, PoolingOptions
from . import stats

#: the columns of the tables, in order; ``cbp_best`` is circular BP with the swept alpha
ALGORITHMS = ("centralized", "full", "marginal", "gabp", "gabp_online", "cbp", "cbp_best")
SETTLE_FRACTIONS = (0.1, 0.02)
TUNE_SEED_OFFSET = 1000


@dataclass(frozen=True)
class Variant:
    """One configuration of a pooling algorithm on the grid; ``method`` names its curve in the
    Pareto figure (the same method with more rounds continues the curve)."""

    label: str
    algorithm: str
    pooling: PoolingOptions
    method: str
    weights: str = "metropolis"


_CM = CONSENSUS_ON_MEASUREMENTS
VARIANTS: tuple[Variant, ...] = (
    Variant("marginal pooled", "marginal", PoolingOptions(estimate="pooled"), "marginal pooled"),
    Variant("marginal updated c=n", "marginal", PoolingOptions(likelihood_scale="n", split_prior=True),
            "marginal updated c=n"),
    Variant("marginal CM", "marginal", _CM, "marginal CM"),
    Variant("marginal CM k=2", "marginal", PoolingOptions(**{**_CM.__dict__, "rounds": 2}), "marginal CM"),
    Variant("marginal CM k=3", "marginal", PoolingOptions(**{**_CM.__dict__, "rounds": 3}), "marginal CM"),
    Variant("marginal CM fastest", "marginal", _CM, "marginal CM fastest weights", weights="fastest"),
    Variant("full pooled", "full", PoolingOptions(estimate="pooled"), "full pooled"),
    Variant("full CM", "full", _CM, "full CM"),
    Variant("full CM k=2", "full", PoolingOptions(**{**_CM.__dict__, "rounds": 2}), "full CM"),
)
VARIANT_LABELS = tuple(v.label for v in VARIANTS)
#: the causal reference with k exchanges per step, for these k
CAUSAL_ROUNDS = (1, 2, 3)
CAUSAL_LABELS = tuple(f"causal k={k}" for k in CAUSAL_ROUNDS)
#: the long run: these variants (the paper's, and the efficient method in both forms)
ASYMPTOTIC = ("marginal", "marginal CM", "full CM")


@dataclass(frozen=True)
class Config:
    graphs: tuple[str, ...] = tuple(BENCHMARK_GRAPHS)
    noises: tuple[float, ...] = (1.0, 2.0, 5.0, 10.0)
    seeds: int = 20
    steps: int = 500
    alphas: tuple[float, ...] = (0.2, 0.4, 0.6, 0.8, 0.9, 1.0)
    cbp_alpha: float = 0.8
    tune_seeds: int = 3
    agents: int = 8
    workers: int = 1
    variants: tuple[str, ...] = VARIANT_LABELS
    asymptotic_graph: str = "ring"
    asymptotic_steps: int = 4000
    asymptotic_seeds: int = 10



@dataclass
class Cell:
    """Statistics of one (graph, b, algorithm) over the seeds."""

    graph: str
    noise: float
    algorithm: str
    final: np.ndarray  # (S,) error at T per seed
    average: np.ndarray  # (S,) error averaged over steps 1..T
    gap: np.ndarray  # (S,)
    nees: np.ndarray  # (S,) mean NEES over the non-anchor agents
    curve: np.ndarray  # (T+1,) seed-mean error curve
    nees_interval: tuple[float, float]
    alpha: float | None = None
    bytes: float = float("nan")  # payload bytes sent per agent per step (8 per float)
    messages: float = float("nan")  # messages sent per agent per step

    @property
    def nees_mean(self) -> float:
        return float(np.mean(self.nees))

    @property
    def nees_class(self) -> str:
        return stats.nees_class(self.nees_mean, self.nees_interval)

    def settle(self, fraction: float) -> int | None:
        return stats.settle_time(self.curve, fraction)

    def summary(self) -> dict[str, Any]:
        out = {
            "graph": self.graph, "noise": self.noise, "algorithm": self.algorithm, "alpha": self.alpha,
            "seeds": len(self.final),
            "final_error_mean": float(self.final.mean()), "final_error_std": float(self.final.std(ddof=1))
            if len(self.final) > 1 else 0.0,
            "mean_error_mean": float(self.average.mean()), "mean_error_std": float(self.average.std(ddof=1))
            if len(self.average) > 1 else 0.0,
            "gap_mean": float(self.gap.mean()), "gap_std": float(self.gap.std(ddof=1)) if len(self.gap) > 1 else 0.0,
            "nees_mean": self.nees_mean, "nees_interval": list(self.nees_interval), "nees_class": self.nees_class,
            "bytes_per_agent_step": self.bytes, "messages_per_agent_step": self.messages,
        }
        for f in SETTLE_FRACTIONS:
            out[f"settle_{f:g}"] = self.settle(f)
        return out


Cells = dict[tuple[str, float, str], Cell]
