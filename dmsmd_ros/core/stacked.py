"""One agent's marginals, merges and likelihoods in a few stacked array operations.

The per-agent step functions of :mod:`.algorithms.marginal` do small-matrix work per neighbour
(a Schur complement per ``S_ij``, a scatter per merge, one per measurement).  On matrices of
14 x 14 that is Python and numpy call overhead, not arithmetic.  This module computes exactly
the same quantities (docs/design.md §2, the paper's Algorithm 2) for all neighbours of one agent at
once, with index arrays built once per :class:`~.algorithms.base.AgentContext`
(:func:`marginal_plan`):

* *message generation* — every marginal ``Lambda_S = L_SS - L_SR L_RR^-1 L_RS`` (and
  ``eta_S = e_S - L_SR L_RR^-1 e_R``) of the agent from **one** batched Cholesky call on the
  stacked bordered matrices ``[[L_RR, L_RS, e_R], [L_SR, L_SS, e_S], [e_R^T, e_S^T, c]]``, one per
  neighbour, padded to one size (a pad is an independent unit Gaussian, which changes no real
  entry).  The factor ``[[C, 0, 0], [Y^T, C22, 0], [y^T, w^T, g]]`` has ``Y = C^-1 L_RS`` and
  ``y = C^-1 e_R``, so the Schur terms are products of the factor's R columns; this is the
  arithmetic of the vectorized engine (:meth:`dmsmd_ros.core.vectorized.MarginalEngine._marginals`)
  on one agent's edges.
* *edge merging + geometric pooling* (eq. (m_mixed)) — ``Lambda_i + sum_j A_ij E_j (M_ji - M_ij) E_j^T``
  as one weighted ``bincount`` over the concatenated blocks of every received marginal.
* *likelihood update* (Lemma "Likelihood update") — ``alpha sum_j H^T W_j H`` and
  ``alpha sum_j H^T W_j z_j`` of every relative measurement as one ``bincount`` each.

Inputs are the validated inputs of the step functions (they check senders, steps, variables and
measurements before calling here); nothing here mutates its inputs.
"""

from __future__ import annotations

from collections.abc import Sequence
from dataclasses import dataclass
from typing import Any

import numpy as np

from .gaussian import InfoGaussian, NotPositiveDefiniteError

_BORDER = 1e300  # the bordered matrix's corner (as in the vectorized engine); only the last pivot sees it
_BORDER_CELL = np.array([_BORDER])
#: beliefs up to this many scalars use the stacked likelihood update (a ``bincount`` of ``D^2`` bins)
STACKED_LIKELIHOOD_MAX_DIM = 64


@dataclass(frozen=True)
class MarginalPlan:
    """Index arrays of one agent's marginal step (built by :func:`marginal_plan`).

    The *flat layout* of a set of marginals (one per neighbour, in ``neighbors`` order) is
    ``[Lambda_1.ravel(), eta_1, Lambda_2.ravel(), eta_2, ...]``; ``offsets[k]`` is where neighbour
    k's part starts."""

    var_ids: tuple[int, ...]  # the belief's layout (ctx.variables)
    d: int
    dim: int  # D = len(var_ids) * d
    neighbors: tuple[int, ...]
    shared: tuple[tuple[int, ...], ...]  # S_ij per neighbour, in neighbour order
    sizes: tuple[int, ...]  # scalar size of each S_ij
    offsets: tuple[int, ...]  # start of each neighbour's part in the flat layout (and the total at the end)
    gather: np.ndarray  # (m, D + 1, D + 1): the bordered matrices, indices into [info (D*D), eta (D), BIG]
    r_mask: np.ndarray  # (m, 1, D + 1): 1 in the columns of R_ij (the factor's columns the Schur terms use)
    out: np.ndarray  # flat layout <- the m bordered matrices: each S x S block, then its border-row part
    out_t: np.ndarray  # the same with every block transposed (for the symmetrization)
    targets: tuple[np.ndarray, ...]  # per neighbour: where its part of the flat layout lands in [info (D*D), eta]
    all_targets: np.ndarray  # every neighbour's, concatenated
    weights: np.ndarray  # the flat layout's pooling weights A_ij with every neighbour present
    counts: np.ndarray  # numbers per neighbour in the flat layout
    parts: tuple[tuple[int, tuple[int, ...], int, slice, slice], ...]  # (j, S_ij, size, its Lambda, its eta)


class Marginals(dict):
    """The marginals of one belief keyed by neighbour (:func:`all_marginals`), with ``flat``: the same
    numbers in the plan's flat layout (the values are views into it; read-only)."""

    flat: np.ndarray


def marginal_plan(ctx: Any) -> MarginalPlan:
    """The plan of ``ctx`` (an :class:`~.algorithms.base.AgentContext`), built once and kept on it."""
    plan = ctx.__dict__.get("_marginal_plan")
    if plan is None:
        plan = _build_plan(ctx)
        ctx.__dict__["_marginal_plan"] = plan  # frozen dataclass: a cache beside its fields, not a field
    return plan


def _build_plan(ctx: Any) -> MarginalPlan:
    d = ctx.d
    var_ids = tuple(ctx.variables)
    dim = len(var_ids) * d
    pos = {v: k for k, v in enumerate(var_ids)}

    def scal(vs: Sequence[int]) -> np.ndarray:
        return (np.array([pos[v] for v in vs], dtype=np.intp)[:, None] * d + np.arange(d)).ravel()

    nb = tuple(ctx.neighbors)
    m = len(nb)
    shared = tuple(tuple(ctx.shared[j]) for j in nb)
    size = dim + 1
    big = dim * dim + dim
    gather = np.empty((m, size, size), dtype=np.int32)  # int32: half the memory a step reads
    r_mask = np.zeros((m, 1, size))  # broadcast over the rows
    out, out_t, targets, weights, offsets = [], [], [], [], [0]
    for k, (j, sv) in enumerate(zip(nb, shared, strict=True)):
        s = scal(sv)
        r = scal(tuple(v for v in var_ids if v not in set(sv)))
        order = np.concatenate([r, s])  # bordered order [R_ij, S_ij, border]: no padding, R first
        gather[k, :-1, :-1] = order[:, None] * dim + order[None, :]
        gather[k, -1, :-1] = dim * dim + order
        gather[k, :-1, -1] = dim * dim + order
        gather[k, -1, -1] = big
        r_mask[k, 0, : len(r)] = 1.0
        rows = np.arange(len(r), dim)
        base = k * size * size
        border = base + dim * size + rows
        out += [(base + rows[:, None] * size + rows[None, :]).ravel(), border]
        out_t += [(base + rows[None, :] * size + rows[:, None]).ravel(), border]
        targets.append(np.concatenate([(s[:, None] * dim + s[None, :]).ravel(), dim * dim + s]))
        weights.append(np.full(len(s) * len(s) + len(s), float(ctx.weights[j])))
        offsets.append(offsets[-1] + len(targets[-1]))
    def cat(xs: list[np.ndarray], dt: Any) -> np.ndarray:
        return np.concatenate(xs) if xs else np.zeros(0, dt)

    plan = MarginalPlan(var_ids, d, dim, nb, shared, tuple(len(s) * d for s in shared), tuple(offsets), gather,
                        r_mask, cat(out, np.int32), cat(out_t, np.int32), tuple(targets), cat(targets, np.intp),
                        cat(weights, float), np.diff(offsets),
                        tuple((j, sv, len(sv) * d, slice(o, o + (len(sv) * d) ** 2), slice(o + (len(sv) * d) ** 2, e))
                              for j, sv, o, e in zip(nb, shared, offsets, offsets[1:])))
    for a in (gather, r_mask, plan.out, plan.out_t, *targets, plan.all_targets, plan.weights, plan.counts):
        a.setflags(write=False)
    return plan


def _cholesky_stack(a: np.ndarray) -> np.ndarray:
    """Lower Cholesky factors of a stack of matrices; :class:`NotPositiveDefiniteError` if one fails."""
    if _CHOLESKY_LO is None:  # pragma: no cover - numpy without the gufunc
        try:
            return np.linalg.cholesky(a)
        except np.linalg.LinAlgError:
            raise NotPositiveDefiniteError("information matrix is not positive definite") from None
    try:  # numpy.linalg.cholesky's own kernel without its wrapper (whose errstate costs more than the kernel)
        f = _CHOLESKY_LO(a, signature="d->d")
    except RuntimeWarning:  # a failure, with warnings turned into errors
        raise NotPositiveDefiniteError("information matrix is not positive definite") from None
    if _any(np.isnan(f[:, 0, 0])):  # a failed factorization is all NaN (numpy warns "invalid value")
        raise NotPositiveDefiniteError("information matrix is not positive definite")
    return f


_any = np.logical_or.reduce  # the ufunc itself: ndarray.any goes through a Python wrapper

try:
    from numpy.linalg import _umath_linalg

    _CHOLESKY_LO = _umath_linalg.cholesky_lo
except (ImportError, AttributeError):  # pragma: no cover
    _CHOLESKY_LO = None


def all_marginals(plan: MarginalPlan, belief: InfoGaussian) -> Marginals:
    """The marginal of ``belief`` (laid out as ``plan.var_ids``) on every ``S_ij``, keyed by neighbour:
    one gather, one batched Cholesky and one batched product for all neighbours (module docstring).

    Neighbour k's bordered matrix is ordered ``[R_ij, S_ij, border]``; with ``F`` its factor restricted
    to the columns of ``R_ij``, ``P = F F^T`` holds ``L_SR L_RR^-1 L_RS`` in its ``S x S`` block and
    ``L_SR L_RR^-1 e_R`` in the border row, so ``Lambda_S = L_SS - P_SS`` (symmetrized) and
    ``eta_S = e_S - P_bS``."""
    out = Marginals()
    if not plan.neighbors:
        out.flat = np.zeros(0)
        return out
    a = np.concatenate((belief.info.ravel(), belief.eta, _BORDER_CELL))[plan.gather]
    fr = _cholesky_stack(a) * plan.r_mask
    q = (a - fr @ fr.transpose(0, 2, 1)).ravel()
    flat = 0.5 * (q[plan.out] + q[plan.out_t])  # eta entries: 0.5 (x + x) = x exactly
    flat.setflags(write=False)
    d = plan.d
    trusted = InfoGaussian.trusted
    for j, s, n, info, eta in plan.parts:
        out[j] = trusted(s, flat[info].reshape(n, n), flat[eta], d)
    out.flat = flat
    return out


def merge_and_pool(plan: MarginalPlan, own: InfoGaussian, received: Sequence[int], incoming: Sequence[InfoGaussian],
                   own_marginals: Sequence[InfoGaussian] | Marginals,
                   weights: Sequence[float] | None) -> InfoGaussian:
    """``v_i = Lambda_i + sum_j w_j E_j (Lambda_ji - Lambda_ij) E_j^T`` (same for eta; eq. (m_mixed), the
    fused edge merging and geometric pooling of :func:`dmsmd_ros.core.gaussian.merge_and_pool`), every
    neighbour in one weighted ``bincount``.  ``incoming[k]`` and ``own_marginals[k]`` are over
    ``S_{i, received[k]}`` (checked by the caller), ``weights[k]`` their pooling weights (None: every
    neighbour received, the weights ``A_ij`` of the plan); ``own_marginals`` may be the :class:`Marginals`
    of every neighbour (its flat layout is then used as it is)."""
    dim = plan.dim
    if not received:
        return InfoGaussian.trusted(own.var_ids, 0.5 * (own.info + own.info.T), own.eta.copy(), own.d)
    inc = np.concatenate([x for g in incoming for x in (g.info.ravel(), g.eta)])
    if len(received) == len(plan.neighbors):
        tgt = plan.all_targets
        if isinstance(own_marginals, Marginals):
            mine = own_marginals.flat
        else:
            mine = np.concatenate([x for g in own_marginals for x in (g.info.ravel(), g.eta)])
        w = plan.weights if weights is None else np.repeat(np.asarray(weights, dtype=float), plan.counts)
    else:
        k_of = {j: k for k, j in enumerate(plan.neighbors)}
        ks = [k_of[j] for j in received]
        tgt = np.concatenate([plan.targets[k] for k in ks])
        own_list = [own_marginals[j] for j in received] if isinstance(own_marginals, Marginals) else own_marginals
        mine = np.concatenate([x for g in own_list for x in (g.info.ravel(), g.eta)])
        w = np.repeat(np.asarray(weights, dtype=float), [len(plan.targets[k]) for k in ks])
    delta = np.bincount(tgt, w * (inc - mine), minlength=dim * dim + dim)
    info = own.info + delta[: dim * dim].reshape(dim, dim)
    return InfoGaussian.trusted(own.var_ids, 0.5 * (info + info.T), own.eta + delta[dim * dim :], own.d)


def pair_indices(var_ids: tuple[int, ...], d: int, pairs: tuple[tuple[int, int], ...]) -> tuple[np.ndarray, np.ndarray]:
    """Flat indices of the ``(x_i, x_j)`` blocks of ``pairs`` in the ``D x D`` information and in eta
    of the layout ``var_ids`` (concatenated in the order of ``pairs``), memoized."""
    key = (var_ids, d, pairs)
    hit = _PAIR_INDICES.get(key)
    if hit is None:
        pos = {v: k for k, v in enumerate(var_ids)}
        dim = len(var_ids) * d
        info, eta = [], []
        for a, b in pairs:
            idx = (np.array([pos[a], pos[b]], dtype=np.intp)[:, None] * d + np.arange(d)).ravel()
            info.append((idx[:, None] * dim + idx[None, :]).ravel())
            eta.append(idx)
        hit = (np.concatenate(info), np.concatenate(eta))
        if len(_PAIR_INDICES) > 65536:
            _PAIR_INDICES.clear()
        _PAIR_INDICES[key] = hit
    return hit


_PAIR_INDICES: dict[tuple, tuple[np.ndarray, np.ndarray]] = {}


def linear_update(g: InfoGaussian, pairs: tuple[tuple[int, int], ...], j_pairs: np.ndarray, hw: np.ndarray,
                  z: np.ndarray, alpha: float) -> InfoGaussian:
    """``Lambda += alpha sum_k E_k J_k E_k^T``, ``eta += alpha sum_k E_k (H^T W_k) z_k`` over the pairs
    ``(observer, target)``: ``j_pairs`` ``(M, 2d, 2d)`` (``H^T W H``), ``hw`` ``(M, 2d, d)``, ``z`` ``(M, d)``
    (Lemma "Likelihood update", every measurement in one ``bincount``)."""
    dim = g.dim
    ti, te = pair_indices(g.var_ids, g.d, pairs)
    hz = np.matmul(hw, z[:, :, None])[:, :, 0]
    info = g.info.ravel() + np.bincount(ti, alpha * j_pairs.ravel(), minlength=dim * dim)
    eta = g.eta + np.bincount(te, alpha * hz.ravel(), minlength=dim)
    return InfoGaussian.trusted(g.var_ids, info.reshape(dim, dim), eta, g.d)
