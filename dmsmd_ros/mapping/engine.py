"""The mapping batch simulator: per-robot step functions, or one vectorized engine across robots.

:func:`simulate` runs one algorithm on the streams of a :class:`~.data.MappingData` for
``steps`` synchronous steps and scores every robot's estimate on its verification, gap
and edge sets every ``eval_every`` steps.

* ``path="robots"`` calls the per-robot step functions of :mod:`.algorithms` — what a ROS
  mapper node calls — with the robot's points of each step
  (:meth:`~.data.MappingData.points_at`) and the messages of the previous step;
* ``path="vectorized"`` (:class:`VectorEngine`; centralized, full, marginal, isolated)
  computes exactly the same four stages with every robot's weights in one flat array of
  *slots* (robot i's held ids at ``offset_i ..``): edge merging + pooling is one
  scatter-add over the (receiver slot, sender slot) pairs of every shared id, and the
  likelihood step one gather of the pre-featurized stream rows of the step and two
  ``bincount``\\ s (:func:`~dmsmd_ros.core.likelihoods.bernoulli_sigmoid.expectations`).
  A test shows both paths equal to 1e-12.

Featurization of the streams happens once, before the steps (its time is reported
separately and counted in the run's total).
"""

from __future__ import annotations

import time
from collections.abc import Callable, Mapping
from dataclasses import dataclass, field
from typing import Any

import numpy as np

from ..core import limits
from ..core.diagonal import DiagGaussian, index_map
from ..core.gaussian import InfoGaussian
from ..core.gvi import natural_gradient_step
from ..core.likelihoods import bernoulli_sigmoid as bs
from ..core.simulation import route
from ..core.wire_size import dense_map_marginal_bytes, map_marginal_bytes
from . import algorithms
from .algorithms.base import RobotContext
from .data import MappingData
from .features import Featurized
from .lidar import LabelledPoints
from .metrics import logit_moments, scores

KINDS = ("verification", "gap", "edge")
VECTORIZED = ("centralized", "full", "marginal", "isolated")
_LOG_FLOOR = np.log(1e-12)


def _pad(parts: list[Featurized], offsets: list[int]) -> tuple[np.ndarray, np.ndarray]:
    """Stack featurized rows of several models into one ``(sum P, K)`` pair, columns shifted to slots."""
    k = max((p.cols.shape[1] for p in parts), default=0)
    rows = sum(len(p) for p in parts)
    if rows * max(k, 1) > limits.MAX_FEATURIZED:
        raise ValueError(f"featurized streams would hold {rows * k:,} entries; at most {limits.MAX_FEATURIZED:,}")
    cols = np.zeros((rows, k), dtype=np.int64)
    vals = np.zeros((rows, k))
    r = 0
    for p, off in zip(parts, offsets, strict=True):
        w = p.cols.shape[1]
        cols[r:r + len(p), :w] = p.cols + off
        cols[r:r + len(p), w:] = off  # padding: slot of the model's first weight, value 0
        vals[r:r + len(p), :w] = p.vals
        r += len(p)
    return cols, vals


class Evaluator:
    """Each robot's verification, gap and edge sets, featurized once for the model that scores them.

    Robot i's sets are scored with its own estimate (its featurizer), or with the single
    centralized estimate when ``central``.
    """

    def __init__(self, data: MappingData, ctxs: list[RobotContext], xi: float) -> None:
        self.n = len(data.robots)
        self.xi = xi
        central = len(ctxs) == 1 and self.n > 1
        self.model = [0 if central else i for i in range(self.n)]
        sizes = [len(c.ids) for c in ctxs]
        self.offsets = np.concatenate([[0], np.cumsum(sizes)]).astype(np.int64)
        self.sets: dict[str, list[tuple[Featurized, np.ndarray]]] = {}
        self.flat: dict[str, tuple[np.ndarray, np.ndarray, np.ndarray, np.ndarray, np.ndarray]] = {}
        for kind in KINDS:
            per = []
            for i, rd in enumerate(data.robots):
                pts: LabelledPoints = getattr(rd, kind)
                per.append((ctxs[self.model[i]].featurizer.featurize(pts.xy), pts.label))
            self.sets[kind] = per
            cols, vals = _pad([f for f, _ in per], [int(self.offsets[self.model[i]]) for i in range(self.n)])
            owner = np.concatenate([np.full(len(y), i) for i, (_, y) in enumerate(per)]).astype(np.int64)
            y = np.concatenate([y for _, y in per]) if per else np.zeros(0)
            counts = np.bincount(owner, minlength=self.n).astype(float)
            self.flat[kind] = (cols, vals, y, owner, counts)

    def flat_scores(self, mean: np.ndarray, var: np.ndarray) -> dict[str, dict[str, np.ndarray]]:
        """L1 and NLL per robot and set, from every robot's estimate in flat slot arrays."""
        out = {}
        for kind, (cols, vals, y, owner, counts) in self.flat.items():
            m, s2 = bs.logit_moments(cols, vals, mean, var)
            p = bs.predictive(m, s2, self.xi)
            logp = np.maximum(bs.log_predictive(y, m, s2, self.xi), _LOG_FLOOR)
            with np.errstate(invalid="ignore", divide="ignore"):
                out[kind] = {"l1": np.bincount(owner, np.abs(y - p), minlength=self.n) / counts,
                             "nll": -np.bincount(owner, logp, minlength=self.n) / counts}
        return out

    def estimate_scores(self, estimates: list[DiagGaussian | InfoGaussian]) -> dict[str, dict[str, np.ndarray]]:
        """The same from a list of estimates (dense ones with their full covariance)."""
        if all(isinstance(e, DiagGaussian) for e in estimates):
            return self.flat_scores(np.concatenate([e.mean for e in estimates]),
                                    np.concatenate([e.variance for e in estimates]))
        out: dict[str, dict[str, np.ndarray]] = {}
        for kind, per in self.sets.items():
            l1, nll = np.full(self.n, np.nan), np.full(self.n, np.nan)
            for i, (f, y) in enumerate(per):
                if len(y):
                    s = scores(y, *logit_moments(estimates[self.model[i]], f), self.xi)
                    l1[i], nll[i] = s["l1"], s["nll"]
            out[kind] = {"l1": l1, "nll": nll}
        return out

    def final(self, estimates: list[DiagGaussian | InfoGaussian]) -> dict[str, list[dict[str, float]]]:
        """L1, NLL, accuracy and AUC of every robot on every set."""
        return {kind: [scores(y, *logit_moments(estimates[self.model[i]], f), self.xi) for i, (f, y) in enumerate(per)]
                for kind, per in self.sets.items()}


@dataclass
class MapRun:
    """One algorithm on one data set: score curves, final estimates, costs."""

    algorithm: str
    options: dict[str, Any]
    steps: int
    seed: int
    path: str
    contexts: list[RobotContext]
    eval_steps: np.ndarray
    curves: dict[str, dict[str, np.ndarray]]  # kind -> "l1" / "nll" -> (E, n)
    final: list[DiagGaussian | InfoGaussian]  # per robot (one for centralized)
    final_scores: dict[str, list[dict[str, float]]]
    floats_stored: np.ndarray  # (n,) per robot (centralized: the one estimator, for every robot)
    floats_sent: np.ndarray  # (n,) per robot per step
    bytes_sent: np.ndarray  # (n,)
    featurize_seconds: float
    step_seconds: float
    eval_seconds: float
    snapshots: list[list[DiagGaussian | InfoGaussian]] = field(default_factory=list)  # per checkpoint (keep_estimates)

    @property
    def central(self) -> bool:
        """One estimator for every robot (the centralized references)."""
        return self.algorithm in algorithms.CENTRAL_ALGORITHMS

    def estimate_of(self, robot: int) -> DiagGaussian | InfoGaussian:
        return self.final[0] if self.central else self.final[robot]

    def context_of(self, robot: int) -> RobotContext:
        return self.contexts[0] if self.central else self.contexts[robot]

    def predict(self, robot: int, xy: np.ndarray) -> np.ndarray:
        """``P(y = 1 | x)`` of robot ``robot``'s final model at the points ``xy``."""
        ctx = self.context_of(robot)
        return bs.predictive(*logit_moments(self.estimate_of(robot), ctx.featurizer.featurize(xy)), ctx.xi)

    @property
    def total_seconds(self) -> float:
        """Featurization plus stepping (the evaluations are not part of a run)."""
        return self.featurize_seconds + self.step_seconds


def _eval_points(steps: int, every: int) -> list[int]:
    pts = list(range(0, steps + 1, every))
    if pts[-1] != steps:
        pts.append(steps)
    return pts


class VectorEngine:
    """Every robot's diagonal Gaussian in flat slot arrays, stepped together (module docstring)."""

    def __init__(self, data: MappingData, algorithm: str, ctxs: list[RobotContext]) -> None:
        if algorithm not in VECTORIZED:
            raise ValueError(f"the vectorized engine runs {', '.join(VECTORIZED)}, not {algorithm!r}")
        self.algorithm = algorithm
        self.ctxs = ctxs
        self.data = data
        sizes = [len(c.ids) for c in ctxs]
        self.offsets = np.concatenate([[0], np.cumsum(sizes)]).astype(np.int64)
        self.size = int(self.offsets[-1])
        self.scale = np.concatenate([c.scale for c in ctxs])
        self.info = np.concatenate([c.prior().info for c in ctxs])
        self.mean = np.zeros(self.size)
        self.xi = ctxs[0].xi
        self.step_size = ctxs[0].step_size
        self.batch = ctxs[0].batch_size
        dst, src, w = [], [], []
        for i, c in enumerate(ctxs):  # receiver slot <- sender slot, per shared id (R_ij by ids)
            for j in c.neighbors:
                dst.append(self.offsets[i] + c.shared_positions[j])
                src.append(self.offsets[j] + index_map(ctxs[j].ids, c.shared[j]))
                w.append(np.full(len(c.shared[j]), c.weights[j]))
        self.dst = np.concatenate(dst).astype(np.int64) if dst else None
        self.src = np.concatenate(src).astype(np.int64) if src else None
        self.w = np.concatenate(w) if w else None
        started = time.perf_counter()
        n = len(data.robots)
        model = [0] * n if algorithm == "centralized" else list(range(n))
        parts = [ctxs[model[r]].featurizer.featurize(rd.training.xy) for r, rd in enumerate(data.robots)]
        self.cols, self.vals = _pad(parts, [int(self.offsets[model[r]]) for r in range(n)])
        self.y = np.concatenate([rd.training.label for rd in data.robots])
        sizes_n = np.array([len(rd.training) for rd in data.robots], dtype=np.int64)
        self.n_points = sizes_n[:, None]
        self.row_offsets = np.concatenate([[0], np.cumsum(sizes_n)[:-1]])[:, None]
        self.featurize_seconds = time.perf_counter() - started
        self._k = np.arange(self.batch)

    def rows(self, t: int) -> np.ndarray:
        """Stream rows of step ``t`` of every robot, in robot order (``(t B + k) mod N_r``)."""
        return (self.row_offsets + (t * self.batch + self._k) % self.n_points).reshape(-1)

    def step(self, t: int) -> None:
        info, mean = self.info, self.mean
        if self.dst is not None:  # edge merging + geometric pooling, all robots at once
            eta = info * mean
            info_v = info + np.bincount(self.dst, self.w * (info[self.src] - info[self.dst]), minlength=self.size)
            eta_v = eta + np.bincount(self.dst, self.w * (eta[self.src] - eta[self.dst]), minlength=self.size)
            mean_v = eta_v / info_v
        else:
            info_v, mean_v = info, mean
        rows = self.rows(t)
        g, p = bs.expectations(self.cols[rows], self.vals[rows], self.y[rows], mean_v, 1.0 / info_v, self.xi)
        info_n, eta_n = natural_gradient_step(info_v, mean_v, self.scale * g, self.scale * p, self.step_size.alpha(t))
        self.info, self.mean = info_n, eta_n / info_n

    def estimates(self) -> list[DiagGaussian]:
        o = self.offsets
        return [DiagGaussian(c.ids, self.mean[o[i]:o[i + 1]], self.info[o[i]:o[i + 1]])
                for i, c in enumerate(self.ctxs)]


def _costs(algorithm: str, ctxs: list[RobotContext], n: int) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """Floats stored, floats and bytes sent per robot per step (bytes: :mod:`dmsmd_ros.core.wire_size`)."""
    if algorithm in algorithms.CENTRAL_ALGORITHMS:
        k = len(ctxs[0].ids)
        stored = 2 * k if algorithm == "centralized" else k * (k + 1) // 2 + k
        return np.full(n, stored), np.zeros(n, dtype=np.int64), np.zeros(n, dtype=np.int64)
    if algorithm == "full_covariance":
        stored = np.array([len(c.ids) * (len(c.ids) + 1) // 2 + len(c.ids) for c in ctxs])
        fl = np.array([sum(len(s) * (len(s) + 1) // 2 + len(s) for s in c.shared.values()) for c in ctxs])
        sent = np.array([sum(dense_map_marginal_bytes(len(s)) for s in c.shared.values()) for c in ctxs])
        return stored, fl, sent
    stored = np.array([2 * len(c.ids) for c in ctxs])
    shared = np.array([sum(len(s) for s in c.shared.values()) for c in ctxs])
    sent = np.array([sum(map_marginal_bytes(len(s)) for s in c.shared.values()) for c in ctxs])
    return stored, 2 * shared, sent


def simulate(data: MappingData, algorithm: str, steps: int | None = None, *,
             options: Mapping[str, Any] | None = None, path: str = "auto", eval_every: int | None = None,
             holdings: str = "threshold", progress: Callable[[int], None] | None = None,
             keep_estimates: bool = False) -> MapRun:
    """Run ``algorithm`` on ``data`` for ``steps`` steps (default :meth:`~.scenario.MappingScenario.default_steps`);
    ``options`` override the scenario's estimation options
    (``batch_size``, ``xi``, ``likelihood_scale``, ``prior_information``, ``step_size``).
    ``keep_estimates`` keeps every robot's estimate at every checkpoint (``MapRun.snapshots``)."""
    sc = data.scenario
    options = dict(options or {})
    ctxs = algorithms.contexts(sc, algorithm, holdings=holdings, **options)
    steps = sc.default_steps(ctxs[0].batch_size) if steps is None else int(steps)
    if not 0 <= steps <= limits.MAX_MAP_STEPS:
        raise ValueError(f"steps must lie in 0..{limits.MAX_MAP_STEPS:,}, got {steps}")
    every = sc.estimation.eval_every if eval_every is None else int(eval_every)
    if every < 1:
        raise ValueError("eval_every must be positive")
    if path == "auto":
        path = "vectorized" if algorithm in VECTORIZED else "robots"
    if path not in ("robots", "vectorized"):
        raise ValueError(f"path must be 'robots', 'vectorized' or 'auto', got {path!r}")
    started = time.perf_counter()
    evaluator = Evaluator(data, ctxs, ctxs[0].xi)
    eval_seconds = time.perf_counter() - started
    checkpoints = _eval_points(steps, every)
    records: list[dict[str, dict[str, np.ndarray]]] = []
    snapshots: list[list[DiagGaussian | InfoGaussian]] = []
    n = len(data.robots)

    def record(estimates: list[DiagGaussian | InfoGaussian]) -> None:
        nonlocal eval_seconds
        t0 = time.perf_counter()
        records.append(evaluator.estimate_scores(estimates))
        if keep_estimates:
            snapshots.append(list(estimates))
        eval_seconds += time.perf_counter() - t0

    step_seconds = 0.0
    if path == "vectorized":
        eng = VectorEngine(data, algorithm, ctxs)
        featurize_seconds = eng.featurize_seconds
        nxt = 0
        for t in range(steps + 1):
            if t == checkpoints[nxt]:
                record(eng.estimates())
                nxt += 1
                if progress:
                    progress(t)
            if t < steps:
                t0 = time.perf_counter()
                eng.step(t)
                step_seconds += time.perf_counter() - t0
        final = eng.estimates()
    else:
        featurize_seconds = 0.0  # the step functions featurize their points themselves
        alg = algorithms.get(algorithm)
        batch = ctxs[0].batch_size
        estimate = alg.estimate
        if algorithm in algorithms.CENTRAL_ALGORITHMS:
            states = [alg.init(ctxs[0])]
            outboxes: list[list[Any]] = [[]]
        else:
            inits = [alg.init(c) for c in ctxs]
            states = [s for s, _ in inits]
            outboxes = [o for _, o in inits]
        nxt = 0
        for t in range(steps + 1):
            if t == checkpoints[nxt]:
                record([estimate(c, s) for c, s in zip(ctxs, states, strict=True)])
                nxt += 1
                if progress:
                    progress(t)
            if t == steps:
                break
            t0 = time.perf_counter()
            if algorithm in algorithms.CENTRAL_ALGORITHMS:
                states = [alg.step(ctxs[0], states[0], [data.points_at(r, t, batch) for r in range(n)])]
            else:
                inboxes = route(outboxes, n)
                new = [alg.step(c, states[i], inboxes[i], data.points_at(i, t, batch)) for i, c in enumerate(ctxs)]
                states = [s for s, _ in new]
                outboxes = [o for _, o in new]
            step_seconds += time.perf_counter() - t0
        final = [estimate(c, s) for c, s in zip(ctxs, states, strict=True)]
    t0 = time.perf_counter()
    final_scores = evaluator.final(final)
    eval_seconds += time.perf_counter() - t0
    curves = {kind: {m: np.stack([r[kind][m] for r in records]) for m in ("l1", "nll")} for kind in KINDS}
    stored, fl, by = _costs(algorithm, ctxs, n)
    return MapRun(algorithm, options, steps, data.seed, path, ctxs, np.array(checkpoints), curves, final,
                  final_scores, stored, fl, by, featurize_seconds, step_seconds, eval_seconds, snapshots)


__all__ = ["KINDS", "VECTORIZED", "Evaluator", "MapRun", "VectorEngine", "simulate"]
