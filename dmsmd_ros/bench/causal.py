"""The causal floor: the causal reference's mean and covariance for every agent and step.

:mod:`dmsmd_ros.core.causal` defines what k exchanges per step can have brought to an agent and
why the centralized posterior of exactly that is the floor of every algorithm with that
communication.  This module evaluates it on measurement streams: per agent one set of gains
``G(t) = Lambda_i(t)^-1 E_i`` (:meth:`~dmsmd_ros.core.causal.CausalReference.trajectory`, shared by
all streams), then per stream the information vector the agent can know at every data count and
its product with the gains.  Relative positions only.
"""

from __future__ import annotations

import numpy as np

from ..core.causal import CausalReference
from ..core.scenario import Scenario


def causal_floor(scenario: Scenario, z: np.ndarray, rounds: int = 1,
                 reading: str = "pooled") -> tuple[np.ndarray, np.ndarray]:
    """Each agent's causal-reference mean ``(S, T+1, n, d)`` and covariance ``(T+1, n, d, d)`` of its
    own position at data counts ``0..T``, for ``S`` measurement streams ``z`` ``(S, T, E, d)`` of the
    same scenario."""
    ref = CausalReference(scenario, rounds, reading)
    streams, steps = z.shape[0], z.shape[1]
    n, d = scenario.n, scenario.d
    cum, support = _observer_vectors(scenario, z)
    means = np.zeros((streams, steps + 1, n, d))
    covs = np.zeros((steps + 1, n, d, d))
    known = np.zeros((n * d, streams, steps + 1))  # the information vector the agent can know, per stream and count
    for i in range(n):
        covs[:, i], gains = ref.trajectory(i, steps)
        known[:] = 0.0
        for t in sorted({0, *[_arrival(ref, i, a, steps) for a in scenario.anchors]}):
            if t <= steps:
                known[:, :, t:] = ref.prior(i, t)[1][:, None, None]
        for m, o in enumerate(ref.offsets(i)):
            o = int(o)
            if o <= steps:  # observer m's first t - o steps are known at count t
                known[support[m], :, o:] += cum[m][:, :, : steps + 1 - o]
        # mean(t) = G(t)^T known(t), for every count t at once: (T+1, d, n d) @ (T+1, n d, S)
        means[:, :, i] = (gains.transpose(0, 2, 1) @ known.transpose(2, 0, 1)).transpose(2, 0, 1)
    return means, covs


def causal_means(scenario: Scenario, z: np.ndarray, rounds: int = 1) -> np.ndarray:
    """``(T+1, n, d)``: each agent's causal-reference mean of its own position at data count t, read as
    the pooled estimate is, for one measurement stream ``z`` ``(T, E, d)``."""
    return causal_floor(scenario, z[None], rounds)[0][0]


def _arrival(ref: CausalReference, agent: int, anchor: int, steps: int) -> int:
    for t in range(steps + 1):
        if anchor in ref.anchor_known(agent, t):
            return t
    return steps + 1


def _observer_vectors(scenario: Scenario, z: np.ndarray) -> tuple[list[np.ndarray], list[np.ndarray]]:
    """Per observer m: the scalar coordinates its measurements touch (its own and its targets'
    positions) and the running sum ``(len, S, T+1)`` of the information vectors ``alpha_t H^T W z`` its
    measurements add there (``[:, :, c]`` = the sum over steps ``0..c-1``)."""
    streams, steps = z.shape[0], z.shape[1]
    d = scenario.d
    e = scenario.directed_edges
    alphas = np.array([scenario.alpha(t) for t in range(steps)])
    wz = np.einsum("eab,steb->stea", scenario.noise_information, z) * alphas[None, :, None, None]  # W z
    cum, support = [], []
    for m in range(scenario.n):
        ks = np.flatnonzero(e[:, 0] == m)
        targets = e[ks, 1]
        sup = np.concatenate([m * d + np.arange(d), (targets[:, None] * d + np.arange(d)).ravel()])
        step = np.zeros(((len(ks) + 1) * d, streams, steps))
        step[:d] = -wz[:, :, ks].sum(axis=2).transpose(2, 0, 1)  # H^T W z on (x_m, x_j): (-W z, W z)
        step[d:] = wz[:, :, ks].reshape(streams, steps, -1).transpose(2, 0, 1)
        c = np.zeros((step.shape[0], streams, steps + 1))
        np.cumsum(step, axis=2, out=c[:, :, 1:])
        cum.append(c)
        support.append(sup)
    return cum, support


__all__ = ["causal_floor", "causal_means"]
