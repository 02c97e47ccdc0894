"""Batched implementations of DMSMD and DSMD for large networks.

They compute exactly the per-agent steps of :mod:`.algorithms.marginal` and
:mod:`.algorithms.full_state` (same order of the four stages; a test checks
equality to 1e-12 on linear scenarios), but with the small matrix work of all agents stacked into
a few numpy calls per step.  The arithmetic differs in the last bits; a nonlinear run in which a
bearing's two estimates collapse onto each other amplifies such differences (docs/algorithms.md,
"Vectorized and per-agent paths in nonlinear runs").

DMSMD, one step for all agents at once:

* *message generation*: every directed edge ``i -> j`` needs ``p_i``'s marginal on
  ``S_ij`` — it is the message to j *and* i's own marginal in the merge with j's
  message.  The Schur complement ``L_SS - L_SR L_RR^-1 L_RS`` (and its eta) is the
  bottom-right block of one Cholesky factorization of the permuted, bordered
  matrix ``[[L_RR, L_RS, e_R], [L_SR, L_SS, e_S], [e_R^T, e_S^T, c]]``: if its
  factor is ``[[C, 0, 0], [Y^T, C22, 0], [y^T, w^T, g]]`` then
  ``Lambda_S = C22 C22^T`` and ``eta_S = C22 w`` (``c`` only enters ``g``; it is
  set huge so the bordered matrix is positive definite).  Operations are
  grouped by padded sizes; a padded variable is an independent unit Gaussian,
  which changes none of the real entries.
* *edge merging + geometric pooling*: ``v_i = p_i + sum_j A_ij E (M_ji - M_ij) E^T``
  (the weights sum to one, so ``A_ii p_i + sum_j A_ij p~_ji`` is this), one
  scatter-add over all edges.
* *likelihood update*: ``alpha_t`` times the (constant) measurement information,
  plus ``alpha_t H^T W z`` scattered per measurement.

The options of the pooling algorithms (``scenario.pooling``) are the per-agent ones: ``rounds``
repeats message generation and pooling (:meth:`MarginalEngine.combine`), ``likelihood_scale``
multiplies the step size of :meth:`~MarginalEngine.adapt`, ``split_prior`` changes the prior
(:func:`~dmsmd_ros.core.algorithms.base.pooling_prior`), ``momentum`` keeps every agent's last
pooling increment (:func:`heavy_ball`, the arithmetic of
:func:`~dmsmd_ros.core.algorithms.base.heavy_ball_round`), and :func:`simulate` reads the estimate
where the per-agent simulator does, with ``covariance: causal`` as
:func:`~dmsmd_ros.core.algorithms.base.reading` does.
"""

from __future__ import annotations

import os
import time
from collections.abc import Mapping
from concurrent.futures import ThreadPoolExecutor
from dataclasses import dataclass
from typing import Any

import numpy as np
import scipy.sparse as sp

from .algorithms import AgentContext
from .algorithms.base import pooling_prior, scenario_heavy_ball, scenario_reference
from .gaussian import InfoGaussian
from .measurements import stacked_pair_information
from .scenario import Scenario
from .wire_size import marginal_bytes

_BUCKETS = (0, 1, 2, 3, 4, 5, 6, 7, 8, 10, 12, 14, 16, 20, 24, 28, 32, 40, 48, 64, 96, 128)
_BORDER = 1e300  # the bordered matrix's corner; only the last pivot sees it


def supports(algorithm: str, options: Mapping[str, Any], scenario: Scenario | None = None) -> bool:
    return algorithm in ("marginal", "full")


def _bucket(v: int) -> int:
    for b in _BUCKETS:
        if b >= v:
            return b
    return v


@dataclass
class _Group:
    ops: np.ndarray  # op (directed edge) indices in this group
    gather: np.ndarray  # (m, B, B) indices into the extended state array
    rp: int  # padded scalar size of R
    sp: int  # padded scalar size of S
    write_info: np.ndarray  # (m, sp, sp) indices into the message info buffer (pads -> dump)
    write_eta: np.ndarray  # (m, sp)


class MarginalEngine:
    """All agents' DMSMD beliefs in two flat arrays, stepped together.

    ``streams`` S > 1 steps the beliefs of S measurement streams of the same scenario at once (relative
    positions): the information matrices do not depend on the data, so they are held once and every
    stream has its own information vectors — a border row per stream in each bordered factorization
    (its Schur terms are the single-stream ones, the rows before the border being the same).  The
    information then sits at ``ext[:n_info]``, stream s's vectors at ``n_info + s n_eta``."""

    def __init__(self, scenario: Scenario, threads: int | None = None, streams: int = 1) -> None:
        self.scenario = scenario
        d = self.d = scenario.d
        n = scenario.n
        if streams < 1 or (streams > 1 and not scenario.linear):
            raise ValueError("streams: a positive count, and more than one only for relative positions")
        self.streams = streams
        self.var_ids = [tuple(x) for x in scenario.variables]
        dims = np.array([len(x) * d for x in self.var_ids])
        self.dims = dims
        self.info_off = np.concatenate([[0], np.cumsum(dims**2)])
        self.eta_off = np.concatenate([[0], np.cumsum(dims)])
        n_info, n_eta = int(self.info_off[-1]), int(self.eta_off[-1])
        self.n_info, self.n_eta = n_info, n_eta
        # extended state = [info, eta (one per stream), 0, 1, BIG]
        top = n_info + streams * n_eta
        self.ZERO, self.ONE, self.BIG = top, top + 1, top + 2
        self.ext = np.zeros(top + 3)
        self.ext[self.ONE] = 1.0
        self.ext[self.BIG] = _BORDER

        pos = [{v: k for k, v in enumerate(x)} for x in self.var_ids]
        ops = [(i, j) for i in range(n) for j in scenario.neighbors[i]]
        self.ops = ops
        op_index = {e: k for k, e in enumerate(ops)}
        shared = [scenario.shared(i, j) for i, j in ops]
        s_sizes = np.array([len(s) * d for s in shared])
        self.msg_off = np.concatenate([[0], np.cumsum(s_sizes**2)])
        self.msg_eoff = np.concatenate([[0], np.cumsum(s_sizes)])
        self.msg_info = np.zeros(int(self.msg_off[-1]) + 1)  # + dump slot
        self.msg_eta = np.zeros((streams, int(self.msg_eoff[-1]) + 1))
        self.rounds = scenario.pooling.rounds
        self.scale = scenario.pooling.scale(n)
        self.momentum = MomentumState(scenario, n_info, streams * n_eta)
        self.floats_per_agent = np.zeros(n, dtype=np.int64)
        self.bytes_per_agent = np.zeros(n, dtype=np.int64)
        for (i, _), s, sh in zip(ops, s_sizes, shared, strict=True):
            self.floats_per_agent[i] += self.rounds * (s * s + s)
            self.bytes_per_agent[i] += self.rounds * marginal_bytes(len(sh), d, self.rounds)

        def scal(i: int, vars_: tuple[int, ...]) -> np.ndarray:
            return (np.array([pos[i][v] for v in vars_], dtype=np.int64)[:, None] * d + np.arange(d)).ravel()

        groups: dict[tuple[int, int], list[int]] = {}
        for k, (i, _) in enumerate(ops):
            s = len(shared[k])
            r = len(self.var_ids[i]) - s
            groups.setdefault((_bucket(r) * d, _bucket(s) * d), []).append(k)
        self.groups: list[_Group] = []
        for (rp, spad), members in sorted(groups.items()):
            size = rp + spad + streams
            gather = np.full((len(members), size, size), self.ZERO, dtype=np.int64)
            w_info = np.full((len(members), spad, spad), len(self.msg_info) - 1, dtype=np.int64)
            w_eta = np.full((len(members), spad), self.msg_eta.shape[1] - 1, dtype=np.int64)
            for m, k in enumerate(members):
                i = ops[k][0]
                s_idx = scal(i, shared[k])
                r_vars = tuple(v for v in self.var_ids[i] if v not in set(shared[k]))
                r_idx = scal(i, r_vars)
                # bordered order: [R, R pads, S, S pads, border]; -1 marks a pad
                order = np.concatenate([r_idx, -np.ones(rp - len(r_idx), np.int64), s_idx,
                                        -np.ones(spad - len(s_idx), np.int64)])
                real = order >= 0
                base = self.info_off[i]
                di = dims[i]
                oa = order[:, None]
                ob = order[None, :]
                blk = np.where(real[:, None] & real[None, :], base + oa * di + ob, self.ZERO)
                np.fill_diagonal(blk, np.where(real, np.diag(blk), self.ONE))
                inner = rp + spad
                gather[m, :inner, :inner] = blk
                for st in range(streams):  # a border row and column per stream; BIG on its diagonal
                    border = np.where(real, n_info + st * n_eta + self.eta_off[i] + order, self.ZERO)
                    gather[m, inner + st, :inner] = border
                    gather[m, :inner, inner + st] = border
                    gather[m, inner + st, inner + st] = self.BIG
                s = len(s_idx)
                w_info[m, :s, :s] = self.msg_off[k] + np.arange(s * s).reshape(s, s)
                w_eta[m, :s] = self.msg_eoff[k] + np.arange(s)
            self.groups.append(_Group(np.array(members), gather, rp, spad, w_info, w_eta))

        # pooling: for op k = (i, j): A_ij * (M_{j->i} - M_{i->j}) into i's block S_ij
        # as a sparse operator on the message buffers (its own message M_ij and the
        # reverse M_ji share the sorted order of S_ij = S_ji)
        rev_info, tgt_info, w_el, rev_eta, tgt_eta, w_eel = [], [], [], [], [], []
        for k, (i, j) in enumerate(ops):
            kr = op_index[(j, i)]
            s = s_sizes[k]
            s_idx = scal(i, shared[k])
            a_ij = scenario.weights[i, j]
            tgt = (self.info_off[i] + s_idx[:, None] * dims[i] + s_idx[None, :]).ravel()
            tgt_info += [tgt, tgt]
            rev_info += [self.msg_off[kr] + np.arange(s * s), self.msg_off[k] + np.arange(s * s)]
            w_el += [np.full(s * s, a_ij), np.full(s * s, -a_ij)]
            tgt_e = self.eta_off[i] + s_idx
            tgt_eta += [tgt_e, tgt_e]
            rev_eta += [self.msg_eoff[kr] + np.arange(s), self.msg_eoff[k] + np.arange(s)]
            w_eel += [np.full(s, a_ij), np.full(s, -a_ij)]
        pool_info = _pooling_operator(tgt_info, rev_info, w_el, self.n_info, len(self.msg_info))
        # the messages are exactly symmetric and the operator's rows (a, b) and (b, a) of a block sum the
        # mirrored entries in the same order, so only the rows with a <= b are multiplied; ``pool_mirror``
        # copies each row's result from its upper-triangle twin (the same sums bit for bit)
        upper, twin = _upper_triangle(self.info_off, dims)
        self.pool_info = pool_info[upper]
        self.pool_mirror = twin
        self.pool_eta = _pooling_operator(tgt_eta, rev_eta, w_eel, self.n_eta, self.msg_eta.shape[1])

        # likelihood: constant information per agent, and where H^T W z lands (relative positions);
        # a nonlinear scenario goes through the batched GVI update instead
        e = scenario.directed_edges
        j_e = (stacked_pair_information(scenario.noise_information, np.zeros((len(e), d)))[0] if scenario.linear
               else np.zeros((len(e), 2 * d, 2 * d)))
        self.j_flat = np.zeros(n_info)
        pair_idx = np.zeros((len(e), 2 * d), dtype=np.int64)
        for k, (i, j) in enumerate(e):
            idx = scal(int(i), (int(i), int(j)))
            pair_idx[k] = self.eta_off[i] + idx
            flat = self.info_off[i] + idx[:, None] * dims[i] + idx[None, :]
            np.add.at(self.j_flat, flat.ravel(), j_e[k].ravel())
        self.pair_eta_idx = pair_idx.ravel()
        self.noise_information = scenario.noise_information
        self.gvi = None if scenario.linear else PairGviBatch(scenario, self.var_ids, self.info_off, self.eta_off)

        # worker threads for the marginals (numpy's linalg releases the GIL)
        if threads is None:
            threads = min(2, os.cpu_count() or 1) if n >= 200 else 1
        self._pool: ThreadPoolExecutor | None = None
        self._halves: list[list[_Group]] = []
        if threads > 1:
            self._pool = ThreadPoolExecutor(threads)
            self._halves = [[] for _ in range(threads)]
            load = [0] * threads
            for g in sorted(self.groups, key=lambda g: -g.gather.size):
                h = load.index(min(load))
                self._halves[h].append(g)
                load[h] += g.gather.size

        # prior
        for i in range(n):
            g = pooling_prior(AgentContext.from_scenario(scenario, i), self.var_ids[i])
            self.set_belief(i, g)

    # ---- state access --------------------------------------------------------
    def info_view(self, i: int) -> np.ndarray:
        di = self.dims[i]
        return self.ext[self.info_off[i] : self.info_off[i + 1]].reshape(di, di)

    def eta_view(self, i: int, stream: int = 0) -> np.ndarray:
        start = self.n_info + stream * self.n_eta
        return self.ext[start + self.eta_off[i] : start + self.eta_off[i + 1]]

    def etas(self) -> np.ndarray:
        """``(S, n_eta)``: every stream's information vectors (a view)."""
        return self.ext[self.n_info : self.n_info + self.streams * self.n_eta].reshape(self.streams, self.n_eta)

    def set_belief(self, i: int, g: InfoGaussian) -> None:
        self.info_view(i)[...] = g.info
        for st in range(self.streams):
            self.eta_view(i, st)[...] = g.eta

    def belief(self, i: int, stream: int = 0) -> InfoGaussian:
        return InfoGaussian(self.var_ids[i], self.info_view(i).copy(), self.eta_view(i, stream).copy(), self.d)

    # ---- the four stages -----------------------------------------------------
    def generate_messages(self) -> None:
        """Every agent's marginal on every ``S_ij`` into the message buffers."""
        if self._pool is None:
            for g in self.groups:
                self._marginals(g)
        else:
            list(self._pool.map(self._marginals_many, self._halves))

    def _marginals_many(self, groups: list[_Group]) -> None:
        for g in groups:
            self._marginals(g)

    def _marginals(self, g: _Group) -> None:
        """Schur complements ``L_SS - L_SR L_RR^-1 L_RS`` (and eta) of one size group.

        The lower Cholesky factor of the bordered matrix has ``L_SR C^-T`` in its
        (S, R) block and ``(C^-1 e_R)^T`` in its border row, so both terms are one
        product of the factor's R columns with themselves.
        """
        a = np.take(self.ext, g.gather)
        rp, sp = g.rp, g.sp
        l_ss = a[:, rp : rp + sp, rp : rp + sp]
        e_s = a[:, rp + sp :, rp : rp + sp]  # (m, S, sp): one border row per stream
        if rp:
            f = np.linalg.cholesky(a)
            fr = f[:, rp:, :rp]  # rows S and the borders, columns R
            p = fr @ fr[:, :sp].transpose(0, 2, 1)
            diff = l_ss - p[:, :sp]
            m_info = diff + diff.transpose(0, 2, 1)
            m_info *= 0.5
            m_eta = e_s - p[:, sp:]
        else:
            m_info, m_eta = l_ss, e_s
        self.msg_info[g.write_info] = m_info
        self.msg_eta[:, g.write_eta] = m_eta.transpose(1, 0, 2)

    def merge_and_pool(self) -> None:
        """Edge merging and geometric pooling: ``v_i = p_i + sum_j A_ij E (M_ji - M_ij) E^T`` (with
        momentum: :meth:`MomentumState.apply`)."""
        d_info = (self.pool_info @ self.msg_info)[self.pool_mirror]
        d_eta = (self.pool_eta @ self.msg_eta.T).T.ravel()  # stream by stream, flat like the state
        info, eta = self.ext[: self.n_info], self.ext[self.n_info : self.n_info + self.streams * self.n_eta]
        if self.momentum.active:
            self.momentum.apply(info, eta, d_info, d_eta, self._blocks(), self.n_eta)
            return
        info += d_info
        eta += d_eta

    def _blocks(self) -> list[tuple[np.ndarray, np.ndarray, np.ndarray, int]]:
        """Per belief size: the agents, the flat indices of their information matrices, the size."""
        if not hasattr(self, "_block_index"):
            by_dim: dict[int, list[int]] = {}
            for i, di in enumerate(self.dims):
                by_dim.setdefault(int(di), []).append(i)
            self._block_index = [(np.array(idx), self.info_off[idx][:, None] + np.arange(di * di)[None, :],
                                  self.eta_off[idx][:, None] + np.arange(di)[None, :], di)
                                 for di, idx in by_dim.items()]  # eta indices within one stream
        return self._block_index

    def likelihood_update(self, z_step: np.ndarray, alpha: float) -> None:
        """Every agent's likelihood of one step with step size ``alpha`` (the scale not included);
        ``z_step`` ``(E, M)``, or ``(S, E, M)`` with S streams."""
        if self.gvi is not None:
            self.gvi.update(self.ext[: self.n_info], self.ext[self.n_info : self.n_info + self.n_eta], z_step, alpha,
                            self.scenario.gvi)
            return
        self.ext[: self.n_info] += alpha * self.j_flat
        etas = self.etas()
        for st, z in enumerate(z_step if self.streams > 1 else [z_step]):
            _, h_e = stacked_pair_information(self.noise_information, z)
            etas[st] += np.bincount(self.pair_eta_idx, alpha * h_e.ravel(), minlength=self.n_eta)

    def combine(self) -> None:
        """One pooling round of every agent: message generation, edge merging, geometric pooling."""
        self.generate_messages()
        self.merge_and_pool()

    def adapt(self, z_step: np.ndarray, alpha: float) -> None:
        """The likelihood of one step, ``l^(c alpha)`` (c the likelihood scale)."""
        self.likelihood_update(z_step, self.scale * alpha)
        info = self.ext[: self.n_info]
        if not np.all(np.isfinite(info)):
            raise FloatingPointError("non-finite information in the vectorized DMSMD step")

    def step(self, z_step: np.ndarray, alpha: float) -> None:
        """``rounds`` pooling rounds, then the likelihood: one measurement step."""
        for _ in range(self.rounds):
            self.combine()
        self.adapt(z_step, alpha)

    def own_moments(self, covariances: bool = True) -> tuple[np.ndarray, np.ndarray | None]:
        """Every agent's mean ``(S, n, d)`` (``(n, d)`` with one stream) and covariance ``(n, d, d)`` of its
        own position, batched by belief size (one solve per size for every stream)."""
        n, d, streams = self.scenario.n, self.d, self.streams
        mu = np.zeros((streams, n, d))
        cov = np.zeros((n, d, d)) if covariances else None
        etas = self.etas()
        for agents, idx, eidx, di in self._blocks():
            lam = self.ext[idx].reshape(-1, di, di)
            own = np.array([self.var_ids[i].index(i) * d for i in agents])
            rhs = np.zeros((len(agents), di, streams + (d if covariances else 0)))
            rhs[:, :, :streams] = etas[:, eidx].transpose(1, 2, 0)
            if covariances:
                rhs[np.arange(len(agents))[:, None], own[:, None] + np.arange(d), streams + np.arange(d)] = 1.0
            sol = np.linalg.solve(lam, rhs)
            rows = own[:, None] + np.arange(d)  # (m, d)
            picked = sol[np.arange(len(agents))[:, None], rows]  # (m, d, S + d)
            mu[:, agents] = picked[:, :, :streams].transpose(2, 0, 1)
            if covariances:
                cov[agents] = 0.5 * (picked[:, :, streams:] + picked[:, :, streams:].transpose(0, 2, 1))
        return (mu[0] if streams == 1 else mu), cov

    def means(self) -> list[np.ndarray]:
        """Every agent's mean ``(len(X_i), d)`` (stream 0), batched by dimension."""
        out: list[np.ndarray | None] = [None] * self.scenario.n
        by_dim: dict[int, list[int]] = {}
        for i, di in enumerate(self.dims):
            by_dim.setdefault(int(di), []).append(i)
        for _di, idx in by_dim.items():
            lam = np.stack([self.info_view(i) for i in idx])
            eta = np.stack([self.eta_view(i) for i in idx])
            c = np.linalg.cholesky(lam)
            mu = _cho_solve_batched(c, eta)
            for k, i in enumerate(idx):
                out[i] = mu[k].reshape(-1, self.d)
        return out  # type: ignore[return-value]


class MomentumState:
    """Heavy-ball pooling of flat stacked beliefs (:mod:`.momentum`): every agent's velocity, and the
    round :func:`~.algorithms.base.heavy_ball_round` computes for one agent — ``V <- beta V + gamma Delta``,
    the belief ``+ V``, and for an agent whose result is not positive definite the plain round and
    ``V = 0`` (counted in ``fallbacks``)."""

    def __init__(self, scenario: Scenario, n_info: int, n_eta: int) -> None:
        self.heavy_ball = scenario_heavy_ball(scenario)
        self.active = self.heavy_ball.active
        self.info = np.zeros(n_info if self.active else 0)
        self.eta = np.zeros(n_eta if self.active else 0)
        self.fallbacks = 0

    def apply(self, info: np.ndarray, eta: np.ndarray, d_info: np.ndarray, d_eta: np.ndarray,
              blocks: list[tuple[np.ndarray, np.ndarray, np.ndarray, int]], stream_size: int = 0) -> None:
        """One round in place: ``info``, ``eta`` (flat) plus the velocity; ``d_*`` the plain increments;
        ``blocks``: per belief size the agents, the flat indices of their matrices and vectors (of one
        stream: ``eta`` holds ``len(eta) / stream_size`` streams one after the other), the size."""
        streams = len(eta) // stream_size if stream_size else 1
        hb = self.heavy_ball
        self.info *= hb.momentum
        self.info += hb.relaxation * d_info
        self.eta *= hb.momentum
        self.eta += hb.relaxation * d_eta
        new_info, new_eta = info + self.info, eta + self.eta
        for _agents, idx, eidx, di in blocks:
            bad = ~_positive_definite(new_info[idx].reshape(-1, di, di))
            if bad.any():
                rows = idx[bad].ravel()
                erows = (eidx[bad].ravel()[None, :] + stream_size * np.arange(streams)[:, None]).ravel()
                new_info[rows] = info[rows] + d_info[rows]
                new_eta[erows] = eta[erows] + d_eta[erows]
                self.info[rows] = 0.0
                self.eta[erows] = 0.0
                self.fallbacks += int(bad.sum())
        info[:] = new_info
        eta[:] = new_eta


def _positive_definite(stack: np.ndarray) -> np.ndarray:
    """``(m,)``: which of the stacked matrices Cholesky accepts."""
    try:
        np.linalg.cholesky(stack)
        return np.ones(len(stack), dtype=bool)
    except np.linalg.LinAlgError:
        out = np.ones(len(stack), dtype=bool)
        for k, m in enumerate(stack):
            try:
                np.linalg.cholesky(m)
            except np.linalg.LinAlgError:
                out[k] = False
        return out


class PairGviBatch:
    """The GVI likelihood update (:func:`dmsmd_ros.core.gvi.pair_update`) of every agent's belief at
    once, the beliefs stored flat (agent i's information at ``info_off[i]``, row-major ``D_i x D_i``,
    its vector at ``eta_off[i]``).

    Per step: the means and covariances of all beliefs by one batched Cholesky per belief size,
    the pair marginal of every measurement gathered from them, the expectations of every model
    for all its measurements in one call (:func:`~dmsmd_ros.core.gvi.expected_terms`), and one
    scatter-add of ``alpha P`` and ``alpha (P mu + g)``.
    """

    def __init__(self, scenario: Scenario, var_ids: list[tuple[int, ...]], info_off: np.ndarray,
                 eta_off: np.ndarray) -> None:
        d = scenario.d
        self.scenario, self.d = scenario, d
        dims = np.array([len(x) * d for x in var_ids])
        e = scenario.directed_edges
        pos = [{v: k for k, v in enumerate(x)} for x in var_ids]
        # the covariance columns each belief needs: its own and its measured neighbours' variables
        needed = [sorted({c for v in (i, *scenario.neighbors[i]) if v in pos[i]
                          for c in range(pos[i][v] * d, pos[i][v] * d + d)}) for i in range(len(var_ids))]
        # agents grouped by belief size: flat indices of their matrices and vectors, and of the
        # needed columns when they are fewer than all (full-state beliefs: a solve, not an inverse)
        self.by_dim: list[tuple[np.ndarray, np.ndarray, np.ndarray | None, np.ndarray | None]] = []
        for dim in sorted(set(dims.tolist())):
            members = np.flatnonzero(dims == dim)
            info_idx = info_off[members, None] + np.arange(dim * dim)[None, :]
            eta_idx = eta_off[members, None] + np.arange(dim)[None, :]
            width = max(len(needed[i]) for i in members)
            cols = cols_idx = None
            if width < dim:  # pad each agent's columns to one width by repeating its first
                cols = np.array([needed[i] + [needed[i][0]] * (width - len(needed[i])) for i in members])
                cols_idx = info_off[members, None, None] + np.arange(dim)[None, :, None] * dim + cols[:, None, :]
            self.by_dim.append((info_idx.reshape(len(members), dim, dim), eta_idx, cols, cols_idx))
        # every measurement: the flat indices of its pair in the observer's belief
        self.groups = []
        for model, ks in scenario.model_groups:
            obs, tgt = e[ks, 0], e[ks, 1]
            blocks = np.array([[pos[i][i], pos[i][j]] for i, j in zip(obs.tolist(), tgt.tolist(), strict=True)])
            local = (blocks[:, :, None] * d + np.arange(d)).reshape(len(ks), 2 * d)  # (K, 2d) in i's layout
            eta_pair = eta_off[obs, None] + local
            info_pair = info_off[obs, None, None] + local[:, :, None] * dims[obs, None, None] + local[:, None, :]
            m = model.z_dim(d)
            self.groups.append((model, ks, m, eta_pair, info_pair, scenario.noise_information[ks, :m, :m]))
        # the scatter-adds of every group in one bincount each (the order of np.add.at: same sums)
        self.info_scatter = np.concatenate([g[4].ravel() for g in self.groups])
        self.eta_scatter = np.concatenate([g[3].ravel() for g in self.groups])

    def moments(self, info: np.ndarray, eta: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
        """Every belief's mean and covariance, laid out like ``eta`` and ``info`` (for a belief that
        needs only some covariance columns, only those are filled)."""
        mu = np.empty_like(eta)
        cov = np.empty_like(info)
        for info_idx, eta_idx, cols, cols_idx in self.by_dim:
            if cols is not None:  # one batched solve for the mean and the needed columns of the inverse
                m, dim = eta_idx.shape
                rhs = np.zeros((m, dim, 1 + cols.shape[1]))
                rhs[:, :, 0] = eta[eta_idx]
                rhs[np.arange(m)[:, None], cols, 1 + np.arange(cols.shape[1])[None, :]] = 1.0
                sol = np.linalg.solve(info[info_idx], rhs)
                mu[eta_idx] = sol[:, :, 0]
                cov[cols_idx] = sol[:, :, 1:]
                continue
            chol = np.linalg.cholesky(info[info_idx])
            inv = np.linalg.inv(chol)
            sigma = np.swapaxes(inv, -1, -2) @ inv  # (L L^T)^-1 = L^-T L^-1, batched BLAS
            mu[eta_idx] = (sigma @ eta[eta_idx][..., None])[..., 0]
            cov[info_idx] = sigma
        return mu, cov

    def update(self, info: np.ndarray, eta: np.ndarray, z_step: np.ndarray, alpha: float, options) -> None:
        """Replace the pooled beliefs ``(info, eta)`` (flat views) by their GVI update in place."""
        from .gvi import expected_terms

        info_v, eta_v = info.copy(), eta.copy()
        mu_v, cov = self.moments(info_v, eta_v)
        mu = mu_v
        for k in range(options.iterations):
            p_all, h_all = [], []
            for model, ks, m, eta_pair, info_pair, w in self.groups:
                g, p = expected_terms(model, z_step[ks, :m], w, mu[eta_pair], cov[info_pair], options)
                if k:
                    g = g + np.einsum("mab,mb->ma", p, mu[eta_pair] - mu_v[eta_pair])
                p_all.append((alpha * p).ravel())
                h_all.append((alpha * (np.einsum("mab,mb->ma", p, mu_v[eta_pair]) + g)).ravel())
            d_info = np.bincount(self.info_scatter, np.concatenate(p_all), minlength=len(info_v))
            d_eta = np.bincount(self.eta_scatter, np.concatenate(h_all), minlength=len(eta_v))
            info[:] = info_v + d_info
            eta[:] = eta_v + d_eta
            if k + 1 < options.iterations:
                mu, cov = self.moments(info, eta)


def _upper_triangle(info_off: np.ndarray, dims: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """The flat indices of the entries ``(a, b)``, ``a <= b``, of every stacked ``D_i x D_i`` block, and
    for every flat index the position of its upper-triangle twin in that list."""
    flat = np.arange(int(info_off[-1]))
    owner = np.repeat(np.arange(len(dims)), dims**2)
    local = flat - info_off[owner]
    a, b = local // dims[owner], local % dims[owner]
    upper = np.flatnonzero(a <= b)
    position = np.empty(len(flat), dtype=np.int64)
    position[upper] = np.arange(len(upper))
    twin = info_off[owner] + np.minimum(a, b) * dims[owner] + np.maximum(a, b)
    return upper, position[twin]


def _pooling_operator(rows: list, cols: list, vals: list, n_rows: int, n_cols: int) -> sp.csr_matrix:
    r, c, v = np.concatenate(rows), np.concatenate(cols), np.concatenate(vals)
    return sp.csr_matrix((v, (r, c)), shape=(n_rows, n_cols))


def _cho_solve_batched(c: np.ndarray, b: np.ndarray) -> np.ndarray:
    """Solve ``C C^T x = b`` for stacked lower-triangular ``C`` (forward, then back)."""
    m, k, _ = c.shape
    y = np.zeros((m, k))
    for r in range(k):
        y[:, r] = (b[:, r] - np.einsum("mj,mj->m", c[:, r, :r], y[:, :r])) / c[:, r, r]
    x = np.zeros((m, k))
    for r in range(k - 1, -1, -1):
        x[:, r] = (y[:, r] - np.einsum("mj,mj->m", c[:, r + 1 :, r], x[:, r + 1 :])) / c[:, r, r]
    return x


class FullEngine:
    """All agents' DSMD beliefs stacked as ``(n, N, N)``, pooled by one sparse product."""

    def __init__(self, scenario: Scenario) -> None:
        self.scenario = scenario
        n, d = scenario.n, scenario.d
        self.d = d
        big_n = n * d
        self.var_ids = [tuple(range(n))] * n
        self.a = sp.csr_matrix(scenario.weights)
        self.info = np.zeros((n, big_n, big_n))
        self.eta = np.zeros((n, big_n))
        self.rounds = scenario.pooling.rounds
        self.scale = scenario.pooling.scale(n)
        self.momentum = MomentumState(scenario, n * big_n * big_n, n * big_n)
        for i in range(n):
            g = pooling_prior(AgentContext.from_scenario(scenario, i), tuple(range(n)), dict.fromkeys(range(n), n))
            self.info[i] = g.info
            self.eta[i] = g.eta
        e = scenario.directed_edges
        j_e = (stacked_pair_information(scenario.noise_information, np.zeros((len(e), d)))[0] if scenario.linear
               else np.zeros((len(e), 2 * d, 2 * d)))
        idx = np.concatenate([e[:, :1] * d + np.arange(d), e[:, 1:] * d + np.arange(d)], axis=1)
        self.obs = e[:, 0]
        self.pair_idx = idx
        flat = (e[:, 0, None, None] * big_n * big_n + idx[:, :, None] * big_n + idx[:, None, :]).ravel()
        self.j_idx, inv = np.unique(flat, return_inverse=True)
        self.j_val = np.bincount(inv, j_e.ravel())
        self.eta_idx = (e[:, 0, None] * big_n + idx).ravel()
        self.noise_information = scenario.noise_information
        self.floats_per_agent = np.array([self.rounds * len(nb) * (big_n * big_n + big_n) for nb in scenario.neighbors])
        self.bytes_per_agent = np.array([self.rounds * len(nb) * marginal_bytes(n, d, self.rounds)
                                         for nb in scenario.neighbors])
        self.gvi = None if scenario.linear else PairGviBatch(
            scenario, self.var_ids, np.arange(n) * big_n * big_n, np.arange(n) * big_n)

    def belief(self, i: int) -> InfoGaussian:
        return InfoGaussian(self.var_ids[i], self.info[i].copy(), self.eta[i].copy(), self.d)

    def combine(self) -> None:
        """One pooling round: ``v_i = sum_j A_ij p_j`` (the message is the whole ``p_j``; with momentum:
        :meth:`MomentumState.apply`)."""
        n = self.scenario.n
        pooled_info = (self.a @ self.info.reshape(n, -1)).reshape(self.info.shape)
        pooled_eta = self.a @ self.eta
        if not self.momentum.active:
            self.info, self.eta = pooled_info, pooled_eta
            return
        big_n = self.info.shape[1]
        info, eta = self.info.reshape(-1), self.eta.reshape(-1)
        blocks = [(np.arange(n), np.arange(n)[:, None] * big_n * big_n + np.arange(big_n * big_n)[None, :],
                   np.arange(n)[:, None] * big_n + np.arange(big_n)[None, :], big_n)]
        self.momentum.apply(info, eta, pooled_info.reshape(-1) - info, pooled_eta.reshape(-1) - eta, blocks)

    def step(self, z_step: np.ndarray, alpha: float) -> None:
        """``rounds`` pooling rounds, then the likelihood: one measurement step."""
        for _ in range(self.rounds):
            self.combine()
        self.adapt(z_step, alpha)

    def adapt(self, z_step: np.ndarray, alpha: float) -> None:
        """The likelihood of one step, ``l^(c alpha)`` (c the likelihood scale)."""
        alpha = self.scale * alpha
        if self.gvi is not None:
            self.gvi.update(self.info.reshape(-1), self.eta.reshape(-1), z_step, alpha, self.scenario.gvi)
            return
        _, h_e = stacked_pair_information(self.noise_information, z_step)
        self.info.reshape(-1)[self.j_idx] += alpha * self.j_val
        self.eta.reshape(-1)[:] += np.bincount(self.eta_idx, alpha * h_e.ravel(), minlength=self.eta.size)

    def means(self) -> list[np.ndarray]:
        c = np.linalg.cholesky(self.info)
        mu = _cho_solve_batched(c, self.eta)
        return [mu[i].reshape(-1, self.d) for i in range(self.scenario.n)]


def make_engine(scenario: Scenario, algorithm: str) -> MarginalEngine | FullEngine:
    if algorithm == "marginal":
        return MarginalEngine(scenario)
    if algorithm == "full":
        return FullEngine(scenario)
    raise ValueError(f"no vectorized path for {algorithm!r}")


def simulate(
    scenario: Scenario, algorithm: str, steps: int, seed: int, z: np.ndarray,
    options: dict[str, Any], record: str,
):
    """The vectorized counterpart of :func:`dmsmd_ros.core.simulation.simulate`."""
    from .trace import SimulationResult, TraceRecorder

    if options:
        raise ValueError(f"the vectorized path takes no options, got {sorted(options)}")
    started = time.perf_counter()
    eng = make_engine(scenario, algorithm)
    n = scenario.n
    pooled = scenario.pooling.estimate == "pooled"
    rec = TraceRecorder(record, eng.var_ids, steps, scenario.d, list(range(n)))
    reference = scenario_reference(scenario)
    if reference is not None:  # covariance: causal, every agent's reference at once
        from .causal import honest

        own = [reference.trajectory(i, steps)[0] for i in range(n)]

    def estimates(t: int) -> list[InfoGaussian]:
        if reference is None:
            return [eng.belief(i) for i in range(n)]
        return [honest(eng.belief(i), i, own[i][t]) for i in range(n)]

    def put(t: int) -> None:
        if record != "none":
            rec.put(t, estimates(t))

    if not pooled:
        put(0)
    for t in range(steps):
        for _ in range(eng.rounds):
            eng.combine()
        if pooled:
            put(t)
        eng.adapt(z[t], scenario.alpha(t))
        if not pooled:
            put(t + 1)
    if pooled:  # the pooled estimate of the last step needs that step's messages
        for _ in range(eng.rounds):
            eng.combine()
        put(steps)
    wall = time.perf_counter() - started
    beliefs = estimates(steps)
    stored = np.array([b.dim * (b.dim + 1) // 2 + b.dim for b in beliefs])
    floats = np.broadcast_to(eng.floats_per_agent, (steps, n)).copy()
    sizes = np.broadcast_to(eng.bytes_per_agent, (steps, n)).copy()
    return SimulationResult(scenario, algorithm, steps, seed, options, z, rec.trace, floats, stored, wall,
                            "vectorized", beliefs, sizes)


__all__ = ["FullEngine", "MarginalEngine", "make_engine", "simulate", "supports"]
