"""The causal reference: what k exchanges per step can have brought to an agent, fused exactly.

With k message exchanges per measurement step, information travels at most k hops per step.
Agent i's estimate at data count t (measurements of steps ``0..t-1``) can depend on agent m's
measurement of step s only when it has had time to arrive, and on an anchor's known position
only when that has:

* read as the ``pooled`` estimate is (after the k exchanges of step t): when ``ceil(dist(i, m) / k)
  <= t - s`` (its own: ``s <= t - 1``); the anchor a when ``dist(i, a) <= k (t + 1)``;
* read as the ``updated`` estimate is (after the likelihood of step t - 1, before the exchanges of
  step t): one exchange step less for the others' data, ``ceil(dist(i, m) / k) <= t - 1 - s``, and
  ``dist(i, a) <= k t``.

An earlier step's data is never behind a later one's, so observer m's first ``count_m(t) =
clip(t - offset_m, 0, t)`` steps can have arrived (:meth:`CausalReference.offsets`), and the
centralized posterior of exactly that information has the information matrix

    Lambda_i(t) = P_i(t) + sum_m tau_m(t) J_m,        tau_m(t) = sum_{s < count_m(t)} alpha_s,

``J_m`` the information of one step of m's measurements and ``P_i(t)`` the prior (an anchor's
strong prior once it has arrived, the weak one before).  Relative positions only: there the
posterior is closed-form.  This *causal reference* serves twice:

* its mean is the floor of every algorithm with k exchanges per step: it minimizes the expected
  squared distance to the centralized posterior mean among all estimates built from that
  information (the tower property, ``E[mu_c | F_i] = E[x | F_i]``), so no pooling option, weight
  or message format goes below its gap and error (:mod:`dmsmd_ros.bench.causal`);
* its covariance ``P_f = [Lambda_i(t)^-1]_ii`` is the least an estimator with that information can
  honestly claim for ``x_i``: ``Lambda_i(t) <= Lambda_c(t)`` in the Loewner order (a subset of the
  exact posterior's factors, each once, and a prior no stronger), so ``P_f >= P_exact``, the exact
  posterior's covariance (Loewner order is kept by inversion and by taking a diagonal block).  The
  reading ``covariance: causal`` (:func:`honest`, :func:`dmsmd_ros.core.algorithms.base.reading`)
  never reports less than ``P_f`` for the agent's own position.

The information is data-independent (a function of the graph, the noise covariances, the prior
and the step sizes), so every agent can compute its own reference from the scenario it runs.
From ``t* =`` :meth:`CausalReference.horizon` on every observer's newest step arrives at every
step and the anchors are known; with a constant step size ``a`` then ``Lambda_i(t) = K + a (t - t*) J``
(``J = sum_m J_m``), and one generalized eigendecomposition ``J V = K V D`` (``V^T K V = I``) gives
``Lambda_i(t)^-1 = V diag(1 / (1 + a (t - t*) D)) V^T`` for every later t
(:meth:`CausalReference.trajectory`).
"""

from __future__ import annotations

from collections.abc import Callable
from dataclasses import replace

import networkx as nx
import numpy as np
import scipy.sparse as sp
import scipy.sparse.linalg as spla

from .gaussian import InfoGaussian, marginal_moments
from .measurements import stacked_pair_information
from .priors import joint_prior
from .scenario import Scenario

READINGS = ("pooled", "updated")


class CausalReference:
    """The causal information of every agent of a scenario with ``rounds`` exchanges per step, read
    as ``reading`` (module docstring); relative positions only."""

    def __init__(self, scenario: Scenario, rounds: int = 1, reading: str = "pooled") -> None:
        if not scenario.linear:
            raise ValueError("the causal reference needs relative positions (a closed-form posterior)")
        if reading not in READINGS:
            raise ValueError(f"reading must be one of {', '.join(READINGS)}, got {reading!r}")
        if isinstance(rounds, bool) or not isinstance(rounds, int) or rounds < 1:
            raise ValueError(f"rounds must be a positive integer, got {rounds!r}")
        self.scenario, self.rounds, self.reading = scenario, rounds, reading
        n, d = scenario.n, scenario.d
        self.n, self.d = n, d
        g = nx.Graph()
        g.add_nodes_from(range(n))
        g.add_edges_from(scenario.edges)
        self.dist = np.zeros((n, n), dtype=np.int64)
        for i, row in nx.all_pairs_shortest_path_length(g):
            for m, k in row.items():
                self.dist[i, m] = k
        e = scenario.directed_edges
        self.observer = e[:, 0]
        #: scalar indices of each measurement's pair (x_i, x_j) in the joint vector, (E, 2d)
        self.pair = np.concatenate([e[:, :1] * d + np.arange(d), e[:, 1:] * d + np.arange(d)], axis=1)
        self.pair_info = stacked_pair_information(scenario.noise_information, np.zeros((len(e), d)))[0]
        width = 2 * d  # the sparse pattern of sum_m tau_m J_m: entry (e, a, b) at (pair[e, a], pair[e, b])
        self._rows = np.broadcast_to(self.pair[:, :, None], (len(e), width, width)).ravel()
        self._cols = np.broadcast_to(self.pair[:, None, :], (len(e), width, width)).ravel()
        strong = joint_prior(scenario)  # weak everywhere, an anchor's own strong prior
        weak = joint_prior(scenario.with_options(prior=replace(scenario.prior,
                                                                     anchor_information=scenario.prior.information)))
        self._strong, self._strong_eta = np.diag(strong.info).copy(), strong.eta.copy()
        self._weak, self._weak_eta = np.diag(weak.info).copy(), weak.eta.copy()
        self._alpha = np.zeros(1)  # cumulative step sizes sum_{s < c} alpha_s, extended on demand

    # ---- who can have heard what ------------------------------------------------------------
    def offsets(self, agent: int) -> np.ndarray:
        """``(n,)``: observer m's data of step s can be known to ``agent`` at data count t when
        ``s < t - offset[m]`` (its own: offset 0)."""
        hops = -(-self.dist[agent] // self.rounds)  # ceil(dist / k)
        out = np.maximum(hops, 1) - 1 if self.reading == "pooled" else hops.copy()
        out[agent] = 0
        return out

    def anchor_known(self, agent: int, t: int) -> list[int]:
        """The anchors whose known position can have reached ``agent`` at data count t."""
        reach = self.rounds * (t + 1 if self.reading == "pooled" else t)
        return [a for a in self.scenario.anchors if self.dist[agent, a] <= reach]

    def horizon(self, agent: int) -> int:
        """``t*``: from this data count on every observer's newest step arrives at every step, and
        every anchor is known."""
        far = int(self.dist[agent, list(self.scenario.anchors)].max())
        first = -(-far // self.rounds) - (1 if self.reading == "pooled" else 0)  # smallest t that knows it
        return int(max(int(self.offsets(agent).max()), first, 0))

    def _cumulative_alpha(self, t: int) -> np.ndarray:
        """``(t+1,)``: ``sum_{s < c} alpha_s`` for c = 0..t."""
        if len(self._alpha) < t + 1:
            steps = np.array([self.scenario.alpha(s) for s in range(t)])
            self._alpha = np.concatenate([[0.0], np.cumsum(steps)])
        return self._alpha[: t + 1]

    def prior(self, agent: int, t: int) -> tuple[np.ndarray, np.ndarray]:
        """The diagonal of the prior information ``P_i(t)`` ``(n d,)`` and its vector."""
        info, eta = self._weak.copy(), self._weak_eta.copy()
        d = self.d
        for a in self.anchor_known(agent, t):
            sl = slice(a * d, a * d + d)
            info[sl], eta[sl] = self._strong[sl], self._strong_eta[sl]
        return info, eta

    def step_weights(self, agent: int, t: int) -> np.ndarray:
        """``(n,)``: ``tau_m(t)``, the summed step sizes of observer m's data known at count t."""
        counts = np.clip(t - self.offsets(agent), 0, t)
        return self._cumulative_alpha(t)[counts]

    def information(self, agent: int, t: int) -> np.ndarray:
        """``(n d, n d)``: the causal information ``Lambda_i(t)`` of ``agent`` at data count t."""
        return self._assemble(self.prior(agent, t)[0], self.step_weights(agent, t))

    def _assemble(self, prior_diag: np.ndarray, tau: np.ndarray) -> np.ndarray:
        big = self.n * self.d
        info = np.zeros((big, big))
        w = tau[self.observer]
        np.add.at(info, (self.pair[:, :, None], self.pair[:, None, :]), w[:, None, None] * self.pair_info)
        info[np.diag_indices(big)] += prior_diag
        return info

    def sparse_information(self, agent: int, t: int) -> sp.csc_matrix:
        """``Lambda_i(t)`` as a sparse matrix (the pattern of the graph's pairs): the same sums as
        :meth:`information`, for the sparse factorizations of :meth:`trajectory`."""
        big = self.n * self.d
        w = self.step_weights(agent, t)[self.observer]
        data = np.concatenate([(w[:, None, None] * self.pair_info).ravel(), self.prior(agent, t)[0]])
        diag = np.arange(big)
        return sp.csc_matrix((data, (np.concatenate([self._rows, diag]), np.concatenate([self._cols, diag]))),
                             shape=(big, big))

    def own_covariance(self, agent: int, t: int) -> np.ndarray:
        """``(d, d)``: the reference's covariance of the agent's own position at data count t."""
        d = self.d
        rhs = np.zeros((self.n * d, d))
        rhs[agent * d + np.arange(d), np.arange(d)] = 1.0
        return _sym(np.linalg.solve(self.information(agent, t), rhs)[agent * d: agent * d + d])

    # ---- one agent, every step ----------------------------------------------------------------
    def trajectory(self, agent: int, steps: int) -> tuple[np.ndarray, np.ndarray]:
        """``agent``'s reference at data counts ``0..steps``: the own-position covariance ``(T+1, d, d)``
        and the gain ``G(t) = Lambda_i(t)^-1 E_i`` ``(T+1, n d, d)`` whose transpose maps the
        information vector the agent can know at t (prior included) to its reference mean."""
        d, big = self.d, self.n * self.d
        unit = np.zeros((big, d))
        unit[agent * d + np.arange(d), np.arange(d)] = 1.0
        alphas = self._cumulative_alpha(steps)
        constant = steps == 0 or np.allclose(np.diff(alphas), alphas[1], rtol=0, atol=0)
        t_star = min(self.horizon(agent), steps) if constant else steps
        gains = np.zeros((steps + 1, big, d))
        for t in range(t_star + 1):  # before the horizon: one sparse factorization per count
            gains[t] = spla.splu(self.sparse_information(agent, t)).solve(unit)
        if t_star < steps:
            # Lambda(t) = K + a (t - t*) J: with K's diagonal scaled to one, K = L L^T,
            # L^-1 J L^-T = U D U^T, V = L^-T U: Lambda(t)^-1 = V diag(1 / (1 + a (t - t*) D)) V^T
            k_mat = self.information(agent, t_star)
            j_mat = self._assemble(np.zeros(big), np.ones(self.n))
            s = 1.0 / np.sqrt(np.diag(k_mat))
            li = np.linalg.inv(np.linalg.cholesky(s[:, None] * k_mat * s[None, :]))
            vals, vecs = np.linalg.eigh(_sym(li @ (s[:, None] * j_mat * s[None, :]) @ li.T))
            v = s[:, None] * (li.T @ vecs)
            ts = np.arange(1, steps - t_star + 1) * float(alphas[1])
            g = 1.0 / (1.0 + ts[:, None] * np.clip(vals, 0.0, None)[None, :])  # (T', nd)
            vi = v[agent * d: agent * d + d]  # (d, nd)
            scaled = g[:, :, None] * vi.T[None]  # (T', nd, d)
            gains[t_star + 1:] = np.einsum("xk,tkd->txd", v, scaled, optimize=True)
        covs = _sym(gains[:, agent * d: agent * d + d, :])
        return covs, gains


class OwnReference:
    """One agent's causal reference covariance of its own position, by data count (memoized); the
    scenario's :class:`CausalReference` comes from ``reference()`` on first use."""

    def __init__(self, reference: Callable[[], CausalReference], agent: int) -> None:
        self._reference, self.agent = reference, agent
        self._covs: dict[int, np.ndarray] = {}

    @property
    def reference(self) -> CausalReference:
        return self._reference()

    def own_covariance(self, t: int) -> np.ndarray:
        cov = self._covs.get(t)
        if cov is None:
            if len(self._covs) > 4096:
                self._covs.clear()
            cov = self._covs[t] = self.reference.own_covariance(self.agent, t)
        return cov


def inflation(own_covariance: np.ndarray, reference_covariance: np.ndarray) -> float:
    """The smallest ``gamma >= 1`` with ``gamma P >= R`` in the Loewner order: the largest generalized
    eigenvalue of ``(R, P)``, or 1 (``P`` the belief's covariance, ``R`` the reference's; both ``(..., d, d)``)."""
    c = np.linalg.cholesky(own_covariance)
    ci = np.linalg.inv(c)
    m = ci @ reference_covariance @ np.swapaxes(ci, -1, -2)
    return np.maximum(1.0, np.linalg.eigvalsh(_sym(m))[..., -1])


def honest(belief: InfoGaussian, var: int, reference_covariance: np.ndarray) -> InfoGaussian:
    """The reading ``covariance: causal``: ``belief`` with its information (and vector) divided by
    :func:`inflation` of its marginal covariance of ``var`` against ``reference_covariance`` — the mean
    unchanged, every covariance scaled by the same ``gamma >= 1``, the one of ``var`` then
    ``>= reference_covariance`` (a Loewner bound survives scaling, so ``>= P_exact`` too)."""
    gamma = float(inflation(marginal_moments(belief, var)[1], reference_covariance))
    if gamma == 1.0:
        return belief
    return InfoGaussian.trusted(belief.var_ids, belief.info / gamma, belief.eta / gamma, belief.d)


def _sym(a: np.ndarray) -> np.ndarray:
    return 0.5 * (a + np.swapaxes(a, -1, -2))


__all__ = ["READINGS", "CausalReference", "OwnReference", "honest", "inflation"]
