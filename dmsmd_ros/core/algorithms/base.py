"""What every per-agent algorithm shares: the agent's local view, messages, the step contract.

An algorithm is a module-level object with

* ``init(ctx) -> (state, outbox)`` — the state at step 0 and the messages of step 0,
* ``step(ctx, state, inbox, measurements) -> (state, outbox)`` — one step t -> t+1
  from the messages received for step t and the agent's measurements of step t;
  the outbox holds the messages of step t+1,
* ``estimate(ctx, state) -> InfoGaussian`` — the Gaussian the state holds,
* ``restart_at(ctx, state, step) -> (state, outbox)`` — continue from another step
  number (a restarted agent catching up with its neighbours).

States are never mutated: a step returns a new state, so an input that makes a
step raise leaves the old state untouched.  The same functions run in the batch
simulator, the ROS agent node and the benchmarks.

Rounds and readings (the pooling algorithms ``full`` and ``marginal``, options
:class:`~dmsmd_ros.core.pooling.PoolingOptions` in ``ctx.pooling``)
-------------------------------------------------------------------------------
A measurement step of a pooling algorithm is ``k = ctx.pooling.rounds`` pooling rounds and one
likelihood update.  Every message carries ``(step, round)``; the state has ``step`` (likelihoods
of steps ``0..step-1`` applied) and ``round`` (pooling rounds done in this step).  Two more
functions expose the phases:

* ``combine(ctx, state, inbox) -> (state, outbox)`` — one pooling round with the messages keyed
  ``(state.step, state.round)``; the new state has ``round + 1``; the outbox holds the messages
  of ``(step, round + 1)`` while rounds remain, and nothing after the last round;
* ``adapt(ctx, state, measurements) -> (state, outbox)`` — after the k-th round: the likelihood
  update with the measurements of ``state.step``; the new state is ``(step + 1, round 0)`` and
  the outbox holds the messages of ``(step + 1, 0)``.

``step`` is ``combine`` then ``adapt`` and needs ``k = 1``: with the paper's options it is the
step it always was (same states, same messages, ``estimate`` as before).  ``restart_at(ctx,
state, step, round=0)`` continues from ``(step, round)``.  :func:`at_reading` says whether a
state is where the configured estimate is read: ``updated`` after ``adapt`` (and ``init``),
round 0, the paper's ``p_i(step)``; ``pooled`` after the k-th ``combine``, the pooled
``v_i(step)``, which uses the same measurements (steps ``0..step-1``) and needs the messages of
``step``.  A node therefore runs, per step t (sync mode):

    for r in 0..k-1:   wait for the messages keyed (t, r) of every neighbour; combine; publish its outbox
    if pooled:         publish estimate(ctx, state)              (data of steps 0..t-1)
    wait for the measurements of t; adapt; publish its outbox    (keyed (t + 1, 0))
    if updated:        publish estimate(ctx, state)              (data of steps 0..t)

and, to report the pooled estimate of the last step T, the k rounds of step T without ``adapt``.

Two more options change a round and a reading, not the protocol: ``momentum`` (heavy-ball pooling,
:mod:`dmsmd_ros.core.momentum`; the state keeps the agent's last pooling increment, ``velocity``,
applied by :func:`heavy_ball_round`) and ``covariance: causal`` (:func:`reading`: the estimate's
covariance never below the causal reference's, :mod:`dmsmd_ros.core.causal`).  Both are computed from
the scenario every agent runs (its pooling weights; the graph, noise covariances and prior) and
resolved into :class:`AgentContext` (``heavy_ball``, ``reference``).
"""

from __future__ import annotations

import weakref
from collections.abc import Mapping, Sequence
from dataclasses import dataclass, field
from typing import Any, Protocol

import numpy as np

from ..gaussian import InfoGaussian, information_from_covariance, symmetrize
from ..gvi import GviOptions
from ..likelihoods import model as model_named
from ..measurements import Measurement
from ..momentum import PLAIN, HeavyBall
from ..pooling import PoolingOptions
from ..priors import prior_of, weak_prior
from ..scenario import Prior, Scenario
from ..step_size import StepSize
from ..wire_size import marginal_bytes


class StepInputError(ValueError):
    """A step was given inputs that do not fit the agent (wrong step, sender, variables...)."""


@dataclass(frozen=True, init=False)
class Message:
    """One Gaussian from ``sender`` to ``receiver`` for step ``step``, pooling round ``round``."""

    sender: int
    receiver: int
    step: int
    gaussian: InfoGaussian
    round: int = 0

    def __init__(self, sender: int, receiver: int, step: int, gaussian: InfoGaussian, round: int = 0) -> None:
        # frozen; the fields written straight into __dict__ (the generated __init__ calls
        # object.__setattr__ once per field: twice the cost, for an object made per message)
        d = self.__dict__
        d["sender"] = sender
        d["receiver"] = receiver
        d["step"] = step
        d["gaussian"] = gaussian
        d["round"] = round

    @property
    def floats(self) -> int:
        """Numbers carried on the wire: the full information matrix and vector."""
        k = self.gaussian.dim
        return k * k + k

    def wire_bytes(self, rounds: int = 1) -> int:
        """Its serialized size on the wire (:func:`dmsmd_ros.core.wire_size.marginal_bytes`)."""
        g = self.gaussian
        return marginal_bytes(len(g.var_ids), g.d, rounds)


@dataclass(frozen=True)
class AgentContext:
    """Everything agent ``agent_id`` knows: its row of the scenario, nothing more.

    ``shared[j]`` is ``S_ij`` (an edge property both ends agree on);
    ``anchors`` maps anchor ids to their known positions; ``holders[v]`` is the number of agents
    that hold variable v (for ``split_prior``: a count each holder knows from the scenario file,
    ``deg_v + 1`` with the default variable sets).  Two options need the whole scenario, which every
    agent reads: ``heavy_ball`` (the over-relaxation and momentum of ``momentum``, from the pooling
    weights) and ``reference`` (``covariance: causal``: the agent's causal reference, from the graph,
    noise covariances, prior and step sizes).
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
    pooling: PoolingOptions = field(default_factory=PoolingOptions)  # reading, scale, rounds (full, marginal)
    holders: Mapping[int, int] = field(default_factory=dict)
    prior_kind: str = ""  # the prior mean with 'auto' resolved from the scenario's models ('' : as prior.mean)
    heavy_ball: HeavyBall = PLAIN  # momentum: over-relaxation and momentum of the pooling rounds
    reference: Any = field(default=None, compare=False, repr=False)  # covariance: causal (core.causal.OwnReference)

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
            pooling=scenario.pooling,
            holders={v: scenario.holders[v] for v in scenario.variables[agent]},
            prior_kind=scenario.prior.kind(scenario.models),
            heavy_ball=scenario_heavy_ball(scenario),
            reference=own_reference(scenario, agent),
        )

    def alpha(self, t: int) -> float:
        return self.step_size.alpha(t)

    def likelihood_step(self, t: int) -> float:
        """``c alpha_t``: the step size of the likelihood of step t, times the likelihood scale."""
        return self.pooling.scale(self.n_agents) * self.step_size.alpha(t)

    def pooling_weights(self, received: Sequence[int]) -> dict[int, float]:
        """``A_ij`` over ``{i} ∪ received``, renormalized to sum to one.

        With every neighbour present this is the agent's row of A unchanged; a
        missing neighbour's weight is spread proportionally (a timeout in the
        ROS layer, or a dropped message).
        """
        return pooling_weights(self.agent_id, self.weights, received)


_RESOLVED: weakref.WeakKeyDictionary = weakref.WeakKeyDictionary()  # scenario -> what its options resolve to


def _resolved(scenario: Scenario) -> dict[str, Any]:
    return _RESOLVED.setdefault(scenario, {})


def scenario_heavy_ball(scenario: Scenario) -> HeavyBall:
    """The ``momentum`` option of a scenario resolved for its pooling weights (once per scenario)."""
    if scenario.pooling.momentum == 0.0:
        return PLAIN
    cache = _resolved(scenario)
    if "heavy_ball" not in cache:
        from .. import momentum

        cache["heavy_ball"] = momentum.resolve(scenario.pooling.momentum, scenario.weights)
    return cache["heavy_ball"]


def scenario_reference(scenario: Scenario) -> Any:
    """``covariance: causal``: the scenario's causal reference for its rounds and reading (once per
    scenario; :class:`dmsmd_ros.core.causal.CausalReference`), None for ``covariance: belief``."""
    if scenario.pooling.covariance != "causal":
        return None
    cache = _resolved(scenario)
    if "reference" not in cache:
        from ..causal import CausalReference

        cache["reference"] = CausalReference(scenario, scenario.pooling.rounds, scenario.pooling.estimate)
    return cache["reference"]


def own_reference(scenario: Scenario, agent: int) -> Any:
    """Agent ``agent``'s view of :func:`scenario_reference`, built on first use (None without
    ``covariance: causal``)."""
    if scenario.pooling.covariance != "causal":
        return None
    from ..causal import OwnReference

    return OwnReference(lambda: scenario_reference(scenario), agent)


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


def _weak_prior(ctx: AgentContext, var_ids: Sequence[int]) -> tuple[np.ndarray, np.ndarray]:
    """The agent's weak prior of ``var_ids`` (:func:`dmsmd_ros.core.priors.weak_prior`)."""
    return weak_prior(ctx.prior, ctx.prior_kind or ctx.prior.kind(("relative",)), ctx.anchors, ctx.d, var_ids)


def prior_over(ctx: AgentContext, var_ids: Sequence[int], *, owner_only: bool = True) -> InfoGaussian:
    """The agent's prior over ``var_ids`` (:mod:`dmsmd_ros.core.priors`, docs/design.md §3, "Prior"): an
    anchor variable's strong prior held by the anchor agent itself (``owner_only``), or by everyone
    (the centralized oracle)."""
    return prior_of(ctx.prior, ctx.prior_kind or ctx.prior.kind(("relative",)), ctx.anchors, ctx.d, var_ids,
                    ctx.agent_id if owner_only else None)


def check_supported(module: Any, scenario: Scenario) -> None:
    """An algorithm marked ``linear_only`` (the BP variants) runs only on relative positions."""
    if getattr(module, "linear_only", False) and not scenario.linear:
        others = sorted(set(scenario.models) - {"relative"})
        raise ValueError(f"algorithm {module.name} supports only the relative-position model; the scenario has "
                         f"{', '.join(others)} measurements (use centralized, full or marginal)")


def check_inbox(ctx: AgentContext, step: int, inbox: Mapping[int, Message], round: int = 0) -> None:
    """Messages must be for this agent, for this step and pooling round, from a neighbour keyed by its id
    (a message type without rounds counts as round 0)."""
    for j, m in inbox.items():
        if j not in ctx.shared:
            raise StepInputError(f"agent {ctx.agent_id}: message from {j}, which is not a neighbour")
        if m.sender != j or m.receiver != ctx.agent_id:
            raise StepInputError(f"agent {ctx.agent_id}: message keyed {j} is {m.sender}->{m.receiver}")
        if m.step != step:
            raise StepInputError(f"agent {ctx.agent_id}: message from {j} is for step {m.step}, not {step}")
        if getattr(m, "round", 0) != round:
            raise StepInputError(f"agent {ctx.agent_id}: message from {j} is for round {m.round} of step {step}, "
                                 f"not round {round}")


def check_measurements(ctx: AgentContext, measurements: Sequence[Measurement]) -> None:
    """An agent's own measurements: of a neighbour, any number per step (the readings of a sensor,
    :mod:`dmsmd_ros.core.readings`: each is its own factor of the step's likelihood); or (a known-pose
    model) of a variable it holds, any number per step."""
    for z in measurements:
        if model_named(z.model).known_pose:
            if z.observer != ctx.agent_id or z.target not in ctx.variables or z.pose is None:
                raise StepInputError(f"agent {ctx.agent_id}: measurement {z.observer}->{z.target} is not its own "
                                     "of a variable it holds")
            continue
        if z.observer != ctx.agent_id or z.target not in ctx.shared:
            raise StepInputError(
                f"agent {ctx.agent_id}: measurement {z.observer}->{z.target} is not one of its own"
            )


def belief_estimate(ctx: AgentContext, state: Any) -> InfoGaussian:
    """``estimate`` of every algorithm whose state has a ``belief``."""
    return state.belief


def reading(ctx: AgentContext, state: Any) -> InfoGaussian:
    """``estimate`` of the pooling algorithms: the belief, or with ``covariance: causal`` the belief
    with its covariance scaled up just enough that the own position's is not below the causal
    reference's at the state's data count (:func:`dmsmd_ros.core.causal.honest`; the mean unchanged)."""
    if ctx.reference is None:
        return state.belief
    from ..causal import honest

    return honest(state.belief, ctx.agent_id, ctx.reference.own_covariance(state.step))


def heavy_ball_round(ctx: AgentContext, belief: InfoGaussian, pooled: InfoGaussian,
                     velocity: tuple[np.ndarray, np.ndarray] | None
                     ) -> tuple[InfoGaussian, tuple[np.ndarray, np.ndarray] | None]:
    """One heavy-ball round (:mod:`dmsmd_ros.core.momentum`) from the plain round's result ``pooled``:
    ``V <- beta V + gamma (pooled - belief)``, belief ``+ V``.  Returns the new belief and velocity; a
    result that is not positive definite falls back to the plain round and no velocity."""
    hb = ctx.heavy_ball
    d_info, d_eta = pooled.info - belief.info, pooled.eta - belief.eta
    if velocity is None:
        v_info, v_eta = hb.relaxation * d_info, hb.relaxation * d_eta
    else:
        v_info = hb.momentum * velocity[0] + hb.relaxation * d_info
        v_eta = hb.momentum * velocity[1] + hb.relaxation * d_eta
    info = symmetrize(belief.info + v_info)
    try:
        np.linalg.cholesky(info)
    except np.linalg.LinAlgError:
        return pooled, None
    return InfoGaussian.trusted(belief.var_ids, info, belief.eta + v_eta, belief.d), (v_info, v_eta)


def at_reading(ctx: AgentContext, state: Any) -> bool:
    """Is ``state`` where the configured estimate is read (module docstring, "Rounds and readings")?
    ``updated``: round 0 (after ``init`` or ``adapt``); ``pooled``: after the last pooling round.
    Algorithms without rounds (the BP family) are read after every step."""
    r = getattr(state, "round", 0)
    if ctx.pooling.estimate == "pooled" and hasattr(state, "round"):
        return r == ctx.pooling.rounds
    return r == 0


def split_prior(ctx: AgentContext, prior: InfoGaussian, holders: Mapping[int, int]) -> InfoGaussian:
    """``split_prior``: the network holds the centralized prior exactly c times.

    Every holder of a variable v keeps ``c / holders[v]`` times its weak prior on v (``holders``: how
    many agents hold each variable — ``ctx.holders`` in marginal form, n in full-state form); an anchor
    agent keeps, on its own variable, c times the strong anchor prior minus what the other holders
    keep of their weak one — so that, summed over the holders, the prior of every variable is c
    times the centralized one (:func:`dmsmd_ros.core.algorithms.centralized.prior`).  With heavy-ball
    pooling (``ctx.heavy_ball`` active) every holder of an anchor's variable keeps ``c / holders`` times
    the strong prior instead (every agent knows the anchors' positions from the scenario): the same sum,
    and no disagreement about it for the momentum to overshoot (:mod:`dmsmd_ros.core.momentum`).
    """
    c = ctx.pooling.scale(ctx.n_agents)
    d = prior.d
    info, eta = prior.info.copy(), prior.eta.copy()
    shared_anchors = ctx.heavy_ball.active
    for k, v in enumerate(prior.var_ids):
        sl = slice(k * d, k * d + d)
        h = holders[v]
        if shared_anchors and v in ctx.anchors:
            info[sl, sl] = (c / h) * ctx.prior.anchor_information * np.eye(d)
            eta[sl] = (c / h) * ctx.prior.anchor_information * ctx.anchors[v]
        elif v in ctx.anchors and v == ctx.agent_id:
            rest = (h - 1) / h
            weak_info, weak_eta = _weak_prior(ctx, (v,))
            info[sl, sl] = c * (prior.info[sl, sl] - rest * np.diag(weak_info))
            eta[sl] = c * (prior.eta[sl] - rest * weak_eta)
        else:
            info[sl, sl] *= c / h
            eta[sl] *= c / h
    return InfoGaussian(prior.var_ids, info, eta, d)


def pooling_prior(ctx: AgentContext, var_ids: Sequence[int], holders: Mapping[int, int] | None = None) -> InfoGaussian:
    """The prior a pooling algorithm starts from: :func:`prior_over`, split when ``split_prior``
    (``holders`` default ``ctx.holders``)."""
    p = prior_over(ctx, var_ids)
    return split_prior(ctx, p, ctx.holders if holders is None else holders) if ctx.pooling.split_prior else p


def check_phase(ctx: AgentContext, state: Any, phase: str) -> None:
    """``combine`` needs a round left, ``adapt`` (and ``step``'s likelihood) all rounds done."""
    k = ctx.pooling.rounds
    if phase == "combine" and state.round >= k:
        raise StepInputError(f"agent {ctx.agent_id}: all {k} pooling round(s) of step {state.step} are done; "
                             "adapt with the measurements next")
    if phase == "adapt" and state.round != k:
        raise StepInputError(f"agent {ctx.agent_id}: {state.round} of {k} pooling round(s) of step {state.step} "
                             "done; combine before adapting")
    if phase == "step" and k != 1:
        raise StepInputError(f"agent {ctx.agent_id}: step() runs one pooling round; with rounds = {k} call "
                             "combine k times, then adapt")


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


class PoolingAlgorithm(Algorithm, Protocol):
    """``full`` and ``marginal``: the phases of a step (module docstring, "Rounds and readings")."""

    def combine(self, ctx: AgentContext, state: Any, inbox: Mapping[int, Message]) -> tuple[Any, list[Message]]: ...

    def adapt(self, ctx: AgentContext, state: Any,
              measurements: Sequence[Measurement]) -> tuple[Any, list[Message]]: ...

    def restart_at(self, ctx: AgentContext, state: Any, step: int, round: int = 0) -> tuple[Any, list[Message]]: ...
