"""What every mapping step function shares: the robot's context, its state, its messages, the GVI update.

The contract is the one of :mod:`dmsmd_ros.core.algorithms.base`:

* ``init(ctx) -> (state, outbox)`` — the prior and the messages of step 0,
* ``step(ctx, state, inbox, points) -> (state, outbox)`` — one step t -> t+1 from the
  messages received for step t (keyed by sender) and the robot's labelled points of step
  t (:class:`~dmsmd_ros.mapping.lidar.LabelledPoints`: ``x`` in the plane, ``y`` in {0, 1});
  the outbox holds the messages of step t+1,
* ``estimate(ctx, state)`` — the robot's current Gaussian over its weights,
* ``stored_floats(ctx, state)``.

States are immutable and every input is checked before anything is computed, so a
rejected message or point set leaves the state as it was.  A message carries a diagonal
marginal over the weights shared with the receiver: ids, mean and diagonal information
(:class:`MapMessage`) — what a wire format sends.  The batch simulator, the benchmarks
and a ROS mapper node call these same functions.
"""

from __future__ import annotations

import math
from collections.abc import Mapping
from dataclasses import dataclass, field
from functools import cached_property
from typing import Any

import numpy as np

from ...core import diagonal
from ...core.algorithms.base import StepInputError, check_inbox, pooling_weights
from ...core.diagonal import DiagGaussian
from ...core.gvi import natural_gradient_step
from ...core.likelihoods import bernoulli_sigmoid as bs
from ...core.step_size import StepSize
from ...core.wire_size import map_marginal_bytes
from ..features import FeatureIndex
from ..lidar import LabelledPoints

__all__ = ["MapMessage", "MapState", "RobotContext", "StepInputError", "check_inbox"]


@dataclass(frozen=True, eq=False)
class RobotContext:
    """Everything robot ``agent_id`` knows (its row of the scenario) and its options.

    ``ids`` are the global weight ids it holds (sorted; kernels, then the bias),
    ``shared[j]`` the ids ``S_ij`` it shares with neighbour j, ``weights`` its row of A
    (self included), ``featurizer`` its ``Phi_i``; ``scale`` the likelihood scale ``c`` per
    held weight, ``xi`` the probit constant, ``batch_size`` the points per step.
    """

    agent_id: int
    n_robots: int
    ids: np.ndarray
    neighbors: tuple[int, ...]
    weights: Mapping[int, float]
    shared: Mapping[int, np.ndarray]
    featurizer: FeatureIndex
    prior_information: float
    step_size: StepSize = field(default_factory=StepSize)
    xi: float = bs.XI_PROBIT
    scale: np.ndarray | None = None
    batch_size: int = 10
    options: Mapping[str, Any] = field(default_factory=dict)

    def __post_init__(self) -> None:
        ids = np.array(self.ids, dtype=np.int64)
        if not np.array_equal(ids, self.featurizer.ids):
            raise ValueError(f"robot {self.agent_id}: featurizer ids differ from the held ids")
        ids.setflags(write=False)
        object.__setattr__(self, "ids", ids)
        scale = np.ones(len(ids)) if self.scale is None else np.array(self.scale, dtype=float)
        if scale.shape != ids.shape or not np.all(np.isfinite(scale)) or np.any(scale <= 0):
            raise ValueError(f"robot {self.agent_id}: scale must be positive, one per held weight")
        scale.setflags(write=False)
        object.__setattr__(self, "scale", scale)
        if set(self.neighbors) != set(self.shared) or set(self.weights) != {self.agent_id, *self.neighbors}:
            raise ValueError(f"robot {self.agent_id}: neighbours, shared ids and weights disagree")
        for s in self.shared.values():
            diagonal.index_map(ids, s)  # S_ij must be held
        if not math.isfinite(self.prior_information) or self.prior_information <= 0:
            raise ValueError("prior_information must be positive")

    @cached_property
    def shared_positions(self) -> dict[int, np.ndarray]:
        """``R_ij`` as positions: where each id of ``S_ij`` sits in ``ids``."""
        return {j: diagonal.index_map(self.ids, s) for j, s in self.shared.items()}

    def alpha(self, t: int) -> float:
        return self.step_size.alpha(t)

    def pooling_weights(self, received: list[int]) -> dict[int, float]:
        return pooling_weights(self.agent_id, self.weights, received)

    def prior(self) -> DiagGaussian:
        """``N(0, prior_information^-1 I)`` over the held weights."""
        return DiagGaussian(self.ids, np.zeros(len(self.ids)), np.full(len(self.ids), self.prior_information))


@dataclass(frozen=True, eq=False)
class MapState:
    step: int
    belief: DiagGaussian  # p_i over the held weights


@dataclass(frozen=True, eq=False)
class MapMessage:
    """A diagonal marginal from ``sender`` to ``receiver`` for ``step``."""

    sender: int
    receiver: int
    step: int
    marginal: DiagGaussian

    @property
    def floats(self) -> int:
        return self.marginal.floats()

    @property
    def bytes(self) -> int:
        """Its serialized size on the wire (:func:`dmsmd_ros.core.wire_size.map_marginal_bytes`)."""
        return map_marginal_bytes(len(self.marginal))


def marginal_for(ctx: RobotContext, belief: DiagGaussian, j: int) -> DiagGaussian:
    """Message generation: my marginal on ``S_ij`` (a selection: the weights are independent)."""
    pos = ctx.shared_positions[j]
    return DiagGaussian(ctx.shared[j], belief.mean[pos], belief.info[pos])


def check_messages(ctx: RobotContext, step: int, inbox: Mapping[int, MapMessage], *, full: bool = False) -> None:
    """Addressing (:func:`~dmsmd_ros.core.algorithms.base.check_inbox`, which reads only the context's
    ``agent_id`` and ``shared`` and the messages' ``sender``, ``receiver`` and ``step``), then each
    marginal: over exactly ``S_ij`` (all my ids when ``full``), finite, information within the
    documented limits."""
    check_inbox(ctx, step, inbox)  # type: ignore[arg-type]  # a RobotContext addresses like an AgentContext
    for j, m in inbox.items():
        if not isinstance(m, MapMessage) or not isinstance(m.marginal, DiagGaussian):
            raise StepInputError(f"robot {ctx.agent_id}: message from {j} is not a diagonal marginal")
        expected = ctx.ids if full else ctx.shared[j]
        if not np.array_equal(m.marginal.ids, expected):
            raise StepInputError(f"robot {ctx.agent_id}: marginal from {j} is over {len(m.marginal)} ids, "
                                 f"not the {len(expected)} it shares")
        problem = diagonal.problem(m.marginal)
        if problem is not None:
            raise StepInputError(f"robot {ctx.agent_id}: marginal from {j}: {problem}")


def check_points(ctx: RobotContext, points: LabelledPoints) -> None:
    if not isinstance(points, LabelledPoints):
        raise StepInputError(f"robot {ctx.agent_id}: points must be LabelledPoints, got {type(points).__name__}")


def likelihood_update(ctx: RobotContext, v: DiagGaussian, points: LabelledPoints, t: int) -> DiagGaussian:
    """The GVI step of Lemma ``dgvis`` with the Bernoulli–sigmoid expectations under ``v``:
    ``Omega+ = Omega^v + alpha_t c p``, ``mu+ = mu^v + alpha_t c g / Omega+`` (elementwise;
    :func:`dmsmd_ros.core.gvi.natural_gradient_step`)."""
    if not len(points):
        return v
    f = ctx.featurizer.featurize(points.xy)
    g, p = bs.expectations(f.cols, f.vals, points.label, v.mean, v.variance, ctx.xi)
    info, eta = natural_gradient_step(v.info, v.mean, ctx.scale * g, ctx.scale * p, ctx.alpha(t))
    return DiagGaussian.from_eta(v.ids, eta, info)


def belief_estimate(ctx: RobotContext, state: MapState) -> DiagGaussian:
    return state.belief


def diagonal_floats(ctx: RobotContext, state: MapState) -> int:
    """Mean and diagonal information of every held weight."""
    return 2 * len(ctx.ids)
