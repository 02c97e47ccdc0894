"""What every per-agent algorithm shares: the agent's local view, messages, the step contract.

An algorithm is a module-level object with

* ``init(ctx) -> (state, outbox)`` — the state at step 0 and the messages of step 0,
* ``step(ctx, state, inbox, measurements) -> (state, outbox)`` — one step t -> t+1
  from the messages received for step t and the agent's measurements of step t;
  the outbox holds the messages of step t+1,
* ``estimate(ctx, state) -> InfoGaussian`` — the agent's current belief,
* ``restart_at(ctx, state, step) -> (state, outbox)`` — continue from another step
  number (a restarted agent catching up with its neighbours).

States are never mutated: a step returns a new state, so an input that makes a
step raise leaves the old state untouched.  The same functions run in the batch
simulator, the ROS agent node and the benchmarks.
"""

from __future__ import annotations

from collections.abc import Mapping, Sequence
from dataclasses import dataclass, field
from typing import Any, Protocol

import numpy as np

from ..gaussian import InfoGaussian, information_from_covariance
from ..gvi import GviOptions
from ..measurements import Measurement
from ..scenario import Prior, Scenario
from ..step_size import StepSize


class StepInputError(ValueError):
    """A step was given inputs that do not fit the agent (wrong step, sender, variables...)."""


@dataclass(frozen=True)
class Message:
    """One Gaussian from ``sender`` to ``receiver`` for step ``step``."""

    sender: int
    receiver: int
    step: int
    gaussian: InfoGaussian

    @property
    def floats(self) -> int:
        """Numbers carried on the wire: the full information matrix and vector."""
        k = self.gaussian.dim
        return k * k + k


@dataclass(frozen=True)
class AgentContext:
    """Everything agent ``agent_id`` knows: its row of the scenario, nothing more.

    ``shared[j]`` is ``S_ij`` (an edge property both ends agree on);
    ``anchors`` maps anchor ids to their known positions.
    """

    agent_id: int
    n_agents: int
    d: int
    neighbors: tuple[int, ...]
    weights: Mapping[int, float]
    variables: tuple[int, ...]
    shared: Mapping[int, tuple[int, ...]]
    anchors: Mapping[int, np.ndarray]
    prior: Prior
    step_size: StepSize
    options: Mapping[str, Any] = field(default_factory=dict)
    gvi: GviOptions = field(default_factory=GviOptions)  # how nonlinear likelihoods are applied
    prior_kind: str = ""  # the prior mean with 'auto' resolved from the scenario's models ('' : as prior.mean)

    @classmethod
    def from_scenario(cls, scenario: Scenario, agent: int, **options: Any) -> AgentContext:
        if not 0 <= agent < scenario.n:
            raise ValueError(f"agent id {agent} is outside 0..{scenario.n - 1}")
        nb = scenario.neighbors[agent]
        return cls(
            agent_id=agent,
            n_agents=scenario.n,
            d=scenario.d,
            neighbors=nb,
            weights={j: float(scenario.weights[agent, j]) for j in (agent, *nb)},
            variables=scenario.variables[agent],
            shared={j: scenario.shared(agent, j) for j in nb},
            anchors={a: scenario.positions[a].copy() for a in scenario.anchors},
            prior=scenario.prior,
            step_size=scenario.step_size,
            options=dict(options),
            gvi=scenario.gvi,
            prior_kind=scenario.prior.kind(scenario.models),
        )

    def alpha(self, t: int) -> float:
        return self.step_size.alpha(t)

    def pooling_weights(self, received: Sequence[int]) -> dict[int, float]:
        """``A_ij`` over ``{i} ∪ received``, renormalized to sum to one.

        With every neighbour present this is the agent's row of A unchanged; a
        missing neighbour's weight is spread proportionally (a timeout in the
        ROS layer, or a dropped message).
        """
        return pooling_weights(self.agent_id, self.weights, received)


def pooling_weights(agent_id: int, weights: Mapping[int, float], received: Sequence[int]) -> dict[int, float]:
    """``A_ij`` over ``{i} ∪ received`` from the row ``weights`` of A, renormalized to sum to one
    (unchanged when every neighbour is present); shared by every per-agent algorithm."""
    w = {agent_id: weights[agent_id]}
    for j in received:
        w[j] = weights[j]
    if len(w) == len(weights):
        return w
    total = sum(w.values())
    return {k: v / total for k, v in w.items()}


def prior_over(ctx: AgentContext, var_ids: Sequence[int], *, owner_only: bool = True) -> InfoGaussian:
    """The agent's prior over ``var_ids`` (DESIGN.md §3, "Prior").

    Weak ``information * I`` at the prior mean (``prior.mean``; with a resolved initialization,
    ``point_information[v] * I`` at ``points[v]``, :mod:`..initialization`) for every variable;
    for an anchor variable a strong ``anchor_information * I`` at its known position — held
    by the anchor agent itself (``owner_only``), or by everyone (the centralized oracle).
    """
    d = ctx.d
    k = len(var_ids)
    prior = ctx.prior
    if prior.points is not None:  # a resolved initialization (multilateration): one mean per variable
        diag = np.repeat(np.asarray(prior.point_information, dtype=float)[list(var_ids)], d)
        eta = diag * np.asarray(prior.points, dtype=float)[list(var_ids)].ravel()
    else:
        diag = np.full(k * d, prior.information)
        kind = ctx.prior_kind or prior.kind(("relative",))
        if kind == "zero":
            eta = np.zeros(k * d)
        else:
            anchor_positions = np.array([ctx.anchors[a] for a in sorted(ctx.anchors)])
            eta = np.tile(prior.information * prior.mean_point(anchor_positions, kind), k)
    for pos, v in enumerate(var_ids):
        if v in ctx.anchors and (not owner_only or v == ctx.agent_id):
            sl = slice(pos * d, pos * d + d)
            diag[sl] = ctx.prior.anchor_information
            eta[sl] = ctx.prior.anchor_information * ctx.anchors[v]
    return InfoGaussian(tuple(var_ids), np.diag(diag), eta, d)


def check_supported(module: Any, scenario: Scenario) -> None:
    """An algorithm marked ``linear_only`` (the BP variants) runs only on relative positions."""
    if getattr(module, "linear_only", False) and not scenario.linear:
        others = sorted(set(scenario.models) - {"relative"})
        raise ValueError(f"algorithm {module.name} supports only the relative-position model; the scenario has "
                         f"{', '.join(others)} measurements (use centralized, full or marginal)")


def check_inbox(ctx: AgentContext, step: int, inbox: Mapping[int, Message]) -> None:
    """Messages must be for this agent, for this step, from a neighbour keyed by its id."""
    for j, m in inbox.items():
        if j not in ctx.shared:
            raise StepInputError(f"agent {ctx.agent_id}: message from {j}, which is not a neighbour")
        if m.sender != j or m.receiver != ctx.agent_id:
            raise StepInputError(f"agent {ctx.agent_id}: message keyed {j} is {m.sender}->{m.receiver}")
        if m.step != step:
            raise StepInputError(f"agent {ctx.agent_id}: message from {j} is for step {m.step}, not {step}")


def check_measurements(ctx: AgentContext, measurements: Sequence[Measurement]) -> None:
    seen = set()
    for z in measurements:
        if z.observer != ctx.agent_id or z.target not in ctx.shared:
            raise StepInputError(
                f"agent {ctx.agent_id}: measurement {z.observer}->{z.target} is not one of its own"
            )
        if z.target in seen:
            raise StepInputError(f"agent {ctx.agent_id}: two measurements of {z.target} in one step")
        seen.add(z.target)


def belief_estimate(ctx: AgentContext, state: Any) -> InfoGaussian:
    """``estimate`` of every algorithm whose state has a ``belief``."""
    return state.belief


def gaussian_floats(g: InfoGaussian) -> int:
    """Numbers that define a Gaussian: the upper triangle of the information and the vector."""
    k = g.dim
    return k * (k + 1) // 2 + k


class NoiseInformationCache:
    """``R -> R^-1`` memo: the same covariance arrives with every measurement."""

    def __init__(self) -> None:
        self._cache: dict[bytes, np.ndarray] = {}

    def __call__(self, cov: np.ndarray) -> np.ndarray:
        key = np.ascontiguousarray(cov, dtype=float).tobytes()
        w = self._cache.get(key)
        if w is None:
            if len(self._cache) > 1024:
                self._cache.clear()
            w = information_from_covariance(np.asarray(cov, dtype=float))
            self._cache[key] = w
        return w


noise_information = NoiseInformationCache()


class Algorithm(Protocol):
    name: str

    def init(self, ctx: AgentContext) -> tuple[Any, list[Message]]: ...

    def step(
        self,
        ctx: AgentContext,
        state: Any,
        inbox: Mapping[int, Message],
        measurements: Sequence[Measurement],
    ) -> tuple[Any, list[Message]]: ...

    def estimate(self, ctx: AgentContext, state: Any) -> InfoGaussian: ...

    def restart_at(self, ctx: AgentContext, state: Any, step: int) -> tuple[Any, list[Message]]: ...

    def stored_floats(self, ctx: AgentContext, state: Any) -> int: ...
