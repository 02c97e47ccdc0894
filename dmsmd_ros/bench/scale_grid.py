"""The cells and options of ``bench scale`` (:mod:`.scale` runs them, :mod:`.scale_report` writes them):
the networks users have, beyond the paper's 8 agents."""

from __future__ import annotations

from dataclasses import dataclass, replace

from ..core.pooling import CONSENSUS_ON_MEASUREMENTS, PAPER, PoolingOptions

#: cell name -> (graph kind, agents)
GRAPHS: dict[str, tuple[str, int]] = {
    "geometric20": ("geometric", 20), "geometric50": ("geometric", 50), "geometric200": ("geometric", 200),
    "grid5x4": ("grid", 20), "grid10x10": ("grid", 100), "tree15": ("tree", 15), "ring30": ("ring", 30),
}
HONEST_FROM = 10  # the honesty test covers steps 10..T


@dataclass(frozen=True)
class Option:
    """One configuration of DMSMD (``marginal``); ``causal`` adds the reading ``covariance: causal`` on
    the same run (the mean unchanged)."""

    label: str
    pooling: PoolingOptions
    weights: str = "metropolis"
    causal: bool = False


_CM = CONSENSUS_ON_MEASUREMENTS
OPTIONS: tuple[Option, ...] = (
    Option("paper", PAPER),
    Option("CM", _CM, causal=True),
    Option("CM k=2", replace(_CM, rounds=2)),
    Option("CM k=3", replace(_CM, rounds=3)),
    Option("CM fastest", _CM, "fastest"),
    Option("CM momentum", replace(_CM, momentum="auto"), causal=True),
    Option("CM momentum fastest", replace(_CM, momentum="auto"), "fastest"),
)
OPTION_LABELS = tuple(o.label for o in OPTIONS)
CAUSAL_SUFFIX = " + covariance causal"
FLOOR_ROUNDS = (1, 2, 3)


@dataclass(frozen=True)
class Config:
    graphs: tuple[str, ...] = tuple(GRAPHS)
    noises: tuple[float, ...] = (1.0, 5.0)
    seeds: int = 10
    steps: int = 2000
    reads: tuple[int, ...] = (500, 2000)
    options: tuple[str, ...] = OPTION_LABELS
    workers: int = 1
    graph_seed: int = 0
    prior_information: float = 1e-6


