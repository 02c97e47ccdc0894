"""Options of the pooling algorithms (full-state DSMD and marginal DMSMD): how the estimate is
read, how strongly the likelihoods count, how many pooling rounds a measurement step has.

* ``estimate`` — ``updated``: the paper's reading, the belief after the likelihood update
  (combine, then adapt: ``p_i(t+1) = MergePool(p(t))_i * l_i(t)``); ``pooled``: the same run read at
  the pooled Gaussian ``v_i(t) = MergePool(p(t))_i``, before the likelihood of step t — the
  adapt-then-combine order of the diffusion literature (``q(t+1) = MergePool(q(t) * l(t))`` with
  ``q = v``).  The two readings share every number and every message; only the point at which
  the estimate is taken differs (:mod:`dmsmd_ros.core.algorithms.base`, "Rounds and readings").
* ``likelihood_scale`` c — each likelihood is applied as ``l^(c alpha_t)``: ``1`` (the paper),
  ``n`` (the number of agents: consensus on measurements, the factor that lets the network hold
  every measurement once on average, since pooling averages), or a positive number.
* ``rounds`` k — the marginals are exchanged and pooled k times per measurement step (k
  messages per neighbour and step); k = 1 is the paper.
* ``split_prior`` — each agent holds the prior of each of its variables multiplied by
  ``c / holders`` (``holders`` = agents holding that variable; an anchor's strong prior, held by
  the anchor alone, by c): the network then holds every factor of the centralized posterior
  exactly c times, and the marginal consensus manifold's mean is the centralized mean
  (:mod:`dmsmd_ros.core.algorithms.marginal`, "Consensus on measurements").
* ``momentum`` — heavy-ball pooling (:mod:`dmsmd_ros.core.momentum`): ``0`` (the default: none), a
  momentum ``beta`` in ``[0, 1)``, or ``auto`` (over-relaxation and momentum chosen from the
  spectrum of the pooling weights).  Same messages; each agent keeps its last pooling increment.
* ``covariance`` — how the estimate's covariance is read: ``belief`` (the default: the belief's
  own) or ``causal`` (relative positions only): never below the covariance of the causal reference,
  the exact posterior of what ``rounds`` exchanges per step can have brought to the agent
  (:mod:`dmsmd_ros.core.causal`); the mean is unchanged.

Defaults (:data:`DEFAULT`) are the package's; the paper's algorithm is :data:`PAPER`.
"""

from __future__ import annotations

import math
from dataclasses import dataclass, replace
from typing import Any

ESTIMATES = ("pooled", "updated")
COVARIANCES = ("belief", "causal")
#: largest likelihood scale (a value, or n) and largest number of rounds a scenario may ask for
MAX_SCALE = 10_000.0
MAX_ROUNDS = 100
#: largest heavy-ball momentum (1 would never forget a pooling increment)
MAX_MOMENTUM = 0.99
KEYS = ("estimate", "likelihood_scale", "rounds", "split_prior", "momentum", "covariance")


class PoolingOptionsError(ValueError):
    """An invalid pooling option; the message names the key."""


@dataclass(frozen=True)
class PoolingOptions:
    estimate: str = "pooled"
    likelihood_scale: str | float = 1.0
    rounds: int = 1
    split_prior: bool = False
    momentum: str | float = 0.0
    covariance: str = "belief"

    def __post_init__(self) -> None:
        if self.estimate not in ESTIMATES:
            raise PoolingOptionsError(f"estimate must be one of {', '.join(ESTIMATES)}, got {self.estimate!r}")
        c = self.likelihood_scale
        if isinstance(c, str):
            if c != "n":
                try:
                    c = float(c)
                except ValueError:
                    raise PoolingOptionsError(
                        f"likelihood_scale must be 1, n or a positive number, got {c!r}") from None
        if not isinstance(c, str):
            if isinstance(c, bool) or not isinstance(c, (int, float)):
                raise PoolingOptionsError(f"likelihood_scale must be 1, n or a positive number, got {c!r}")
            if not (math.isfinite(c) and 0 < c <= MAX_SCALE):
                raise PoolingOptionsError(f"likelihood_scale must lie in (0, {MAX_SCALE:g}] or be n, got {c!r}")
            c = float(c)
        object.__setattr__(self, "likelihood_scale", c)
        r = self.rounds
        if isinstance(r, bool) or not isinstance(r, int) or not 1 <= r <= MAX_ROUNDS:
            raise PoolingOptionsError(f"rounds must be an integer in 1..{MAX_ROUNDS}, got {r!r}")
        if not isinstance(self.split_prior, bool):
            raise PoolingOptionsError(f"split_prior must be true or false, got {self.split_prior!r}")
        b = self.momentum
        if b != "auto":
            if isinstance(b, bool) or not isinstance(b, (int, float)) or not (
                    math.isfinite(b) and 0 <= b <= MAX_MOMENTUM):
                raise PoolingOptionsError(f"momentum must be auto or a number in [0, {MAX_MOMENTUM:g}], got {b!r}")
            object.__setattr__(self, "momentum", float(b))
        if self.covariance not in COVARIANCES:
            raise PoolingOptionsError(f"covariance must be one of {', '.join(COVARIANCES)}, got {self.covariance!r}")

    def scale(self, n_agents: int) -> float:
        """The factor c of every likelihood (``n`` resolved to the number of agents)."""
        return float(n_agents) if self.likelihood_scale == "n" else float(self.likelihood_scale)

    def to_dict(self) -> dict[str, Any]:
        """The options as a scenario file's ``estimation`` block."""
        c = self.likelihood_scale
        return {"estimate": self.estimate, "likelihood_scale": c if isinstance(c, str) or c != int(c) else int(c),
                "rounds": self.rounds, "split_prior": self.split_prior, "momentum": self.momentum,
                "covariance": self.covariance}

    def label(self) -> str:
        """A short name: ``pooled c=n k=2 split`` (the paper: ``updated c=1 k=1``)."""
        c = self.likelihood_scale
        text = f"{self.estimate} c={c if isinstance(c, str) else f'{c:g}'} k={self.rounds}"
        text += " split" if self.split_prior else ""
        if self.momentum != 0.0:
            text += f" momentum={self.momentum if isinstance(self.momentum, str) else f'{self.momentum:g}'}"
        return text + (f" covariance={self.covariance}" if self.covariance != "belief" else "")


#: the paper's Algorithms 1-2 as printed
PAPER = PoolingOptions(estimate="updated", likelihood_scale=1.0, rounds=1, split_prior=False)
#: the package's default: the paper's run read at the pooled Gaussian (benchmarks/accuracy.md, "The default
#: estimate": a lower gap in every cell of the accuracy grid, for full and marginal, errors nowhere worse)
DEFAULT = PoolingOptions()
#: consensus on measurements: the efficient method (scale n, network-split prior, pooled reading)
CONSENSUS_ON_MEASUREMENTS = PoolingOptions(estimate="pooled", likelihood_scale="n", rounds=1, split_prior=True)


def from_mapping(data: Any, where: str = "estimation", base: PoolingOptions = DEFAULT) -> PoolingOptions:
    """Options from a scenario file's block (or ROS parameters / flags as a mapping): unknown keys
    and invalid values raise :class:`PoolingOptionsError` naming ``where.key``."""
    if data is None:
        return base
    if not isinstance(data, dict):
        raise PoolingOptionsError(f"{where} must be a mapping like {{estimate: pooled, rounds: 2}}")
    unknown = sorted(set(map(str, data)) - set(KEYS))
    if unknown:
        raise PoolingOptionsError(f"unknown key {where}.{unknown[0]} (allowed: {', '.join(KEYS)})")
    out = base
    for key, value in data.items():
        try:
            out = replace(out, **{key: _coerce(key, value)})
        except PoolingOptionsError as exc:
            raise PoolingOptionsError(f"{where}.{exc}" if where else str(exc)) from None
    return out


def _coerce(key: str, value: Any) -> Any:
    """YAML / parameter values as the dataclass takes them (strings from a command line)."""
    if key == "rounds" and isinstance(value, str):
        try:
            return int(value)
        except ValueError:
            raise PoolingOptionsError(f"rounds must be an integer in 1..{MAX_ROUNDS}, got {value!r}") from None
    if key == "split_prior" and isinstance(value, str):
        if value.lower() in ("true", "false"):
            return value.lower() == "true"
        raise PoolingOptionsError(f"split_prior must be true or false, got {value!r}")
    if key == "likelihood_scale" and isinstance(value, int) and not isinstance(value, bool):
        return float(value)
    if key == "momentum" and isinstance(value, str) and value != "auto":
        try:
            return float(value)
        except ValueError:
            raise PoolingOptionsError(f"momentum must be auto or a number in [0, {MAX_MOMENTUM:g}], "
                                      f"got {value!r}") from None
    return value


__all__ = ["CONSENSUS_ON_MEASUREMENTS", "COVARIANCES", "DEFAULT", "ESTIMATES", "KEYS", "PAPER", "PoolingOptions",
           "PoolingOptionsError", "from_mapping"]
