"""Metrics (DESIGN.md §4) — the one module tests, nodes, reports and benchmarks use.

All take plain arrays, so they serve a :class:`~dmsmd_ros.core.simulation.SimulationResult`,
a ROS run and a recording alike:

* :func:`error` — ``mean_i || mu_i(x_i) - x_i ||``,
* :func:`gap` — ``mean_i || mu_i(x_i) - mu_central(x_i) ||``,
* :func:`consensus_gap` — max over edges of the disagreement of the two agents'
  marginals on their shared variables (means and information),
* :func:`nees` — ``e^T Sigma^-1 e`` of agent i's estimate of ``x_i`` (d on average
  when the covariance is honest; larger: overconfident; smaller: conservative),
* :func:`payload_bytes` — 8 bytes per float sent; the bytes per step of a run are the messages' CDR
  sizes (:mod:`.wire_size`, ``Summary.bytes_sent_per_agent_step``), as the ROS layer counts them.
"""

from __future__ import annotations

from collections.abc import Sequence
from dataclasses import dataclass

import numpy as np

from .gaussian import InfoGaussian, marginal_moments, marginalize
from .simulation import SimulationResult


def own_estimates(result: SimulationResult) -> tuple[np.ndarray, np.ndarray | None]:
    """Each agent's mean ``(T+1, n, d)`` and covariance ``(T+1, n, d, d)`` of its own position.

    For the centralized result every agent's "own" estimate is the oracle's marginal.
    Covariances need ``record="full"`` or ``"own"``.
    """
    tr = result.trace
    if tr.own_means is not None:
        return tr.own_means, tr.own_covs
    if tr.means is None or tr.infos is None:
        raise ValueError("this result was recorded with record='none'")
    n, d = result.scenario.n, result.scenario.d
    steps = tr.means[0].shape[0]
    mu = np.zeros((steps, n, d))
    cov = np.zeros((steps, n, d, d))
    for i in range(n):
        k = 0 if len(tr.var_ids) == 1 else i
        pos = tr.var_ids[k].index(i)
        mu[:, i] = tr.means[k][:, pos]
        for t in range(steps):
            info = tr.infos[k][t]
            g = InfoGaussian(tr.var_ids[k], info, info @ tr.means[k][t].ravel(), d)
            cov[t, i] = marginal_moments(g, i)[1]
    return mu, cov


def error(own_means: np.ndarray, truth: np.ndarray) -> np.ndarray:
    """``(T+1,)``: mean over agents of the distance of their own-position estimate to the truth."""
    return np.linalg.norm(own_means - truth[None], axis=-1).mean(axis=1)


def per_agent_error(own_means: np.ndarray, truth: np.ndarray) -> np.ndarray:
    """``(T+1, n)``: ``|| mu_i(x_i) - x_i ||``."""
    return np.linalg.norm(own_means - truth[None], axis=-1)


def gap(own_means: np.ndarray, central_means: np.ndarray) -> np.ndarray:
    """``(T+1,)``: mean over agents of the distance to the centralized mean of their position."""
    return np.linalg.norm(own_means - central_means, axis=-1).mean(axis=1)


def nees(own_means: np.ndarray, own_covs: np.ndarray, truth: np.ndarray) -> np.ndarray:
    """``(T+1, n)``: normalized estimation error squared of each agent's own position."""
    e = own_means - truth[None]
    sol = np.linalg.solve(own_covs, e[..., None])[..., 0]
    return np.einsum("tna,tna->tn", e, sol)


@dataclass(frozen=True)
class ConsensusGap:
    mean: np.ndarray  # (T+1,) max over edges of max |mu_i(S) - mu_j(S)|
    info: np.ndarray  # (T+1,) max over edges of ||L_i(S) - L_j(S)||_F / max(||L_i(S)||_F, ||L_j(S)||_F)


def consensus_gap_of(beliefs: Sequence[InfoGaussian], edges: Sequence[tuple[int, int]]) -> tuple[float, float]:
    """``(mean gap, information gap)`` of one snapshot of beliefs (NaN when nothing is shared).

    Mean gap: max over edges of ``max |mu_i(S) - mu_j(S)|``; information gap: max over
    edges of ``||L_i(S) - L_j(S)||_F / max(||L_i(S)||_F, ||L_j(S)||_F)``.
    """
    gm = gi = 0.0
    found = False
    for i, j in edges:
        shared = tuple(sorted(set(beliefs[i].var_ids) & set(beliefs[j].var_ids)))
        if not shared:
            continue
        found = True
        mi, mj = marginalize(beliefs[i], shared), marginalize(beliefs[j], shared)
        mu_i = np.linalg.solve(mi.info, mi.eta)
        mu_j = np.linalg.solve(mj.info, mj.eta)
        gm = max(gm, float(np.max(np.abs(mu_i - mu_j))))
        scale = max(np.linalg.norm(mi.info), np.linalg.norm(mj.info))
        gi = max(gi, float(np.linalg.norm(mi.info - mj.info) / scale))
    return (gm, gi) if found else (float("nan"), float("nan"))


def consensus_gap(result: SimulationResult) -> ConsensusGap:
    """:func:`consensus_gap_of` after every step (needs ``record="full"``).

    For BP (each agent holds only its own position) nothing is shared: NaN.
    """
    tr = result.trace
    sc = result.scenario
    steps = result.steps + 1
    if tr.means is None or tr.infos is None or len(tr.var_ids) == 1:
        return ConsensusGap(np.full(steps, np.nan), np.full(steps, np.nan))
    gm = np.zeros(steps)
    gi = np.zeros(steps)
    for t in range(steps):
        beliefs = [
            InfoGaussian(tr.var_ids[k], tr.infos[k][t], tr.infos[k][t] @ tr.means[k][t].ravel(), sc.d)
            for k in range(len(tr.var_ids))
        ]
        gm[t], gi[t] = consensus_gap_of(beliefs, sc.edges)
    return ConsensusGap(gm, gi)


def payload_bytes(floats: np.ndarray) -> np.ndarray:
    return 8 * np.asarray(floats)


@dataclass(frozen=True)
class Summary:
    algorithm: str
    steps: int
    final_error: float
    mean_error: float
    final_gap: float
    final_gap_exact: float
    consensus_gap_mean: float
    consensus_gap_info: float
    mean_nees: float
    floats_stored_per_agent: float
    floats_sent_per_agent_step: float
    bytes_sent_per_agent_step: float
    agent_steps_per_second: float

    def as_dict(self) -> dict[str, float | int | str]:
        return dict(self.__dict__)


def summarize(result: SimulationResult, central: SimulationResult | None = None,
              exact_means: np.ndarray | None = None) -> Summary:
    """Final figures of a run.

    ``central`` (same scenario and measurements) gives ``final_gap``, the gap to the centralized run
    at T: with a step-size schedule other than ``alpha_t = 1`` that is the centralized SMD iterate, not
    the exact posterior.  ``exact_means`` ``(n, d)``, the exact posterior's means at T (linear models:
    :func:`dmsmd_ros.core.algorithms.centralized.exact_posterior`), gives ``final_gap_exact``.  The NEES
    is averaged over the non-anchor agents (an anchor's covariance is its prior's).
    """
    mu, cov = own_estimates(result)
    sc = result.scenario
    truth = sc.positions
    err = error(mu, truth)
    if central is not None:
        cmu, _ = own_estimates(central)
        g = float(gap(mu, cmu)[-1])
    else:
        g = float("nan")
    g_exact = float(gap(mu[-1:], exact_means[None])[0]) if exact_means is not None else float("nan")
    cg = consensus_gap(result) if result.trace.means is not None else None
    free = [i for i in range(sc.n) if i not in sc.anchors]
    ne = float(np.mean(nees(mu[-1:], cov[-1:], truth)[0, free])) if cov is not None and free else float("nan")
    sent = result.floats_sent.mean() if result.floats_sent.size else 0.0
    sent_bytes = result.bytes_sent.mean() if result.bytes_sent is not None and result.bytes_sent.size else 0.0
    rate = result.scenario.n * result.steps / result.wall_time if result.wall_time > 0 else float("nan")
    return Summary(
        algorithm=result.algorithm,
        steps=result.steps,
        final_error=float(err[-1]),
        mean_error=float(err[1:].mean()) if result.steps else float(err[0]),
        final_gap=g,
        final_gap_exact=g_exact,
        consensus_gap_mean=float(cg.mean[-1]) if cg is not None else float("nan"),
        consensus_gap_info=float(cg.info[-1]) if cg is not None else float("nan"),
        mean_nees=ne,
        floats_stored_per_agent=float(np.mean(result.stored_floats)),
        floats_sent_per_agent_step=float(sent),
        bytes_sent_per_agent_step=float(sent_bytes),
        agent_steps_per_second=rate,
    )
