"""The batch simulator of a landmark problem: every robot's step functions in lock-step, without ROS.

:func:`run` with ``method="marginal"`` calls, per step ``t`` and agent i, exactly what a robot's node
calls: the marginal algorithm's ``combine`` (``pooling.rounds`` times, with the messages of its
neighbours) and ``adapt`` with the sightings of its window (:mod:`..algorithms.marginal`), on the
contexts of :meth:`.problem.LandmarkProblem.contexts`.  Under the ``first_sight`` holding rule a
landmark enters an agent's belief between the pooling and the likelihood of its entry step (its
prior block appended; every context rebuilt, so that both ends of an edge agree on the shared set of
the messages that follow); its sightings before that step are used by its prior only.
``method="centralized"`` is one Gaussian over every
landmark updated with every robot's sightings of the step (one GVI update, step ``alpha_t``): the
reference of the distributed estimates.

The trace holds, per estimator (the centralized one, or each robot) and step ``0..T``, the mean and
the marginal covariance of every landmark it holds (NaN where it holds none), read where the pooling
options say (``estimate: pooled`` or ``updated``, :mod:`..pooling`), as :func:`..simulation.simulate`
reads a localization run.
"""

from __future__ import annotations

import time
from dataclasses import dataclass

import numpy as np

from ..algorithms import marginal
from ..algorithms.base import AgentContext, noise_information, pooling_prior, prior_over
from ..algorithms.marginal import MarginalState
from ..gaussian import InfoGaussian, block_indices, cho_solve, cholesky
from ..measurements import likelihood_update
from ..simulation import route
from .problem import LandmarkProblem

METHODS = ("centralized", "marginal")


@dataclass
class LandmarkRun:
    """What the estimators believed after each step (``t = 0``: before the first window)."""

    problem: LandmarkProblem
    method: str
    means: np.ndarray  # (E, T+1, L, d); E = 1 (centralized) or n (one per robot)
    covs: np.ndarray  # (E, T+1, L, d, d)
    final: list[InfoGaussian | None]
    floats_sent: np.ndarray  # (T, n): floats each agent sent in each step
    wall_time: float

    @property
    def final_means(self) -> np.ndarray:
        return self.means[:, -1]

    @property
    def final_covs(self) -> np.ndarray:
        return self.covs[:, -1]


class _Trace:
    def __init__(self, estimators: int, steps: int, landmarks: int, d: int, record: bool) -> None:
        rows = steps + 1 if record else 1
        self.record = record
        self.means = np.full((estimators, rows, landmarks, d), np.nan)
        self.covs = np.full((estimators, rows, landmarks, d, d), np.nan)

    def put(self, t: int, beliefs: list[InfoGaussian | None], last: bool = False) -> None:
        if not (self.record or last):
            return
        row = t if self.record else 0
        for k, g in enumerate(beliefs):
            if g is None:
                continue
            chol = cholesky(g.info)
            dim = g.dim
            sol = cho_solve(chol, np.concatenate([g.eta[:, None], np.eye(dim)], axis=1))
            d = g.d
            ids = list(g.var_ids)
            self.means[k, row, ids] = sol[:, 0].reshape(-1, d)
            cov = sol[:, 1:].reshape(len(ids), d, len(ids), d)
            self.covs[k, row, ids] = cov[np.arange(len(ids)), :, np.arange(len(ids)), :]


def central_context(problem: LandmarkProblem) -> AgentContext:
    """A context holding every landmark with the prior of :attr:`~.problem.LandmarkProblem.initial_points`."""
    ctx = problem.contexts([tuple(range(problem.n_landmarks))] * problem.n)[0]
    points, info = problem.initial_points
    from dataclasses import replace

    return replace(ctx, prior=replace(problem.prior, points=points, point_information=info))


def run(problem: LandmarkProblem, method: str = "marginal", *, record: bool = True) -> LandmarkRun:
    """Run ``method`` over every window of ``problem`` (module docstring); ``record=False`` keeps only
    the last step's estimates."""
    if method not in METHODS:
        raise ValueError(f"method must be one of {', '.join(METHODS)}, got {method!r}")
    return _run_centralized(problem, record) if method == "centralized" else _run_marginal(problem, record)


def _run_centralized(problem: LandmarkProblem, record: bool) -> LandmarkRun:
    steps = problem.steps
    trace = _Trace(1, steps, problem.n_landmarks, problem.d, record)
    started = time.perf_counter()
    belief = prior_over(central_context(problem), tuple(range(problem.n_landmarks)))
    trace.put(0, [belief])
    for t in range(steps):
        belief = likelihood_update(belief, problem.measurements(t), problem.step_size.alpha(t), noise_information,
                                   problem.gvi)
        trace.put(t + 1, [belief], last=t + 1 == steps)
    wall = time.perf_counter() - started
    return LandmarkRun(problem, "centralized", trace.means, trace.covs, [belief],
                       np.zeros((steps, problem.n), dtype=np.int64), wall)


def _extend(ctx: AgentContext, state: MarginalState | None, rounds: int, step: int) -> MarginalState:
    """``state`` with the prior of the variables of ``ctx`` it does not hold yet appended (or a state
    of the prior alone), as after the step's last pooling round."""
    held = () if state is None else state.belief.var_ids
    new = tuple(v for v in ctx.variables if v not in held)
    prior = pooling_prior(ctx, new)
    dim = len(ctx.variables) * ctx.d
    info, eta = np.zeros((dim, dim)), np.zeros(dim)
    for g in ([] if state is None else [state.belief]) + [prior]:
        idx = block_indices(ctx.variables, g.var_ids, ctx.d)
        info[np.ix_(idx, idx)] += g.info
        eta[idx] += g.eta
    return MarginalState(step, InfoGaussian(ctx.variables, info, eta, ctx.d), {}, rounds)


def _run_marginal(problem: LandmarkProblem, record: bool) -> LandmarkRun:
    n, steps = problem.n, problem.steps
    rounds = problem.pooling.rounds
    pooled = problem.pooling.estimate == "pooled"
    changes = dict(problem.holding_changes)
    trace = _Trace(n, steps, problem.n_landmarks, problem.d, record)
    started = time.perf_counter()
    ctxs = problem.contexts(changes[0])
    states: list[MarginalState | None] = [None] * n
    outboxes: list[list] = [[] for _ in range(n)]
    for i, c in enumerate(ctxs):
        if c is not None:
            states[i], outboxes[i] = marginal.init(c)
    floats = np.zeros((steps, n), dtype=np.int64)

    def beliefs() -> list[InfoGaussian | None]:
        return [None if s is None else s.belief for s in states]

    def combine_rounds(sent: np.ndarray | None) -> None:
        nonlocal outboxes
        for _ in range(rounds):
            if sent is not None:
                sent += [sum(m.floats for m in out) for out in outboxes]
            inboxes = route(outboxes, n)
            outboxes = [[] for _ in range(n)]
            for i, c in enumerate(ctxs):
                if c is not None:
                    states[i], outboxes[i] = marginal.combine(c, states[i], inboxes[i])

    if not pooled:
        trace.put(0, beliefs())
    for t in range(steps):
        combine_rounds(floats[t])
        if pooled:
            trace.put(t, beliefs())
        if t in changes and t > 0:  # first sightings: the new landmarks enter, every context is rebuilt
            ctxs = problem.contexts(changes[t])
            for i, c in enumerate(ctxs):
                if c is not None and (states[i] is None or states[i].belief.var_ids != c.variables):
                    states[i] = _extend(c, states[i], rounds, t)
        for i, c in enumerate(ctxs):
            if c is not None:
                states[i], outboxes[i] = marginal.adapt(c, states[i], problem.measurements(t, i, c.variables))
        if not pooled:
            trace.put(t + 1, beliefs(), last=t + 1 == steps)
    if pooled:  # the pooled estimate of the last step needs that step's messages
        combine_rounds(None)
        trace.put(steps, beliefs(), last=True)
    wall = time.perf_counter() - started
    return LandmarkRun(problem, "marginal", trace.means, trace.covs, beliefs(), floats, wall)
