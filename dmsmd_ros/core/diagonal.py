"""Diagonal Gaussians indexed by global variable id — the paper's Lemma ``dgvis`` (docs/design.md §9).

A :class:`DiagGaussian` is ``N(mean, diag(info)^-1)`` over ``ids``, a strictly increasing
array of global ids (the mapping example's feature ids).  Under a diagonal Gaussian the
variables are independent, so

* the marginal on a subset is the selection of its entries (:func:`marginal`);
* *edge merging* ``p~_ji = p_i(X_i \\ S_ij | S_ij) p_ji(S_ij)`` takes j's mean and
  information on the shared ids ``S_ij`` and keeps i's own elsewhere — the Lemma's
  ``Omega~_ji = R_ij Omega_j + S_ij Omega_i``, ``mu~_ji = R_ij mu_j + S_ij mu_i``
  (:func:`edge_merge`; :func:`index_map` computes ``R_ij`` as the positions of the
  common ids in both id lists);
* *geometric pooling* ``v_i = prod_j p~_ji^{A_ij}`` sums information and
  information-times-mean: ``Omega^v = sum_j A_ij Omega~_ji``,
  ``Omega^v mu^v = sum_j A_ij Omega~_ji mu~_ji`` (:func:`geometric_pool`);
* :func:`merge_and_pool` fuses the two, as :func:`~.gaussian.merge_and_pool` does for
  dense Gaussians: ``v_i = p_i + sum_j A_ij (p_ji - p_i|S_ij)`` in (information,
  information-vector) coordinates.

Entries are matched by id, never by position: two Gaussians over different id lists are
aligned through :func:`index_map`, which raises when an id is not held.
"""

from __future__ import annotations

from collections.abc import Sequence
from dataclasses import dataclass

import numpy as np

from . import limits


class DiagonalError(ValueError):
    """Ids or values that do not make a diagonal Gaussian (or do not fit the receiver)."""


def _frozen(a: np.ndarray) -> np.ndarray:
    a.setflags(write=False)
    return a


@dataclass(frozen=True, eq=False)
class DiagGaussian:
    """``N(mean, diag(info)^-1)`` over the strictly increasing global ``ids``."""

    ids: np.ndarray
    mean: np.ndarray
    info: np.ndarray

    def __post_init__(self) -> None:
        ids = np.array(self.ids)  # copies: the caller's arrays stay writable and cannot change this one
        mean = np.array(self.mean, dtype=float)
        info = np.array(self.info, dtype=float)
        if ids.ndim != 1 or mean.shape != ids.shape or info.shape != ids.shape:
            raise DiagonalError(f"ids, mean and info must be vectors of one length, got {ids.shape}, "
                                f"{mean.shape}, {info.shape}")
        if ids.dtype.kind not in "iu":
            raise DiagonalError(f"ids must be integers, got dtype {ids.dtype}")
        if len(ids) > 1 and np.any(np.diff(ids) <= 0):
            raise DiagonalError("ids must be strictly increasing (sorted, no repeats)")
        object.__setattr__(self, "ids", _frozen(ids.astype(np.int64)))
        object.__setattr__(self, "mean", _frozen(mean))
        object.__setattr__(self, "info", _frozen(info))

    @classmethod
    def trusted(cls, ids: np.ndarray, mean: np.ndarray, info: np.ndarray, *, acceptable: bool = False
                ) -> DiagGaussian:
        """Without the checks and copies of the constructor, for arrays that already are what it makes:
        ``ids`` int64, strictly increasing, read-only; ``mean`` and ``info`` float64 vectors of its
        length that no one else holds (they are frozen here).  ``acceptable``: the caller has checked
        everything :func:`problem` checks (a wire decoder), which then does not check it again."""
        g = object.__new__(cls)
        object.__setattr__(g, "ids", ids)
        object.__setattr__(g, "mean", _frozen(mean))
        object.__setattr__(g, "info", _frozen(info))
        if acceptable:
            object.__setattr__(g, "_acceptable", True)
        return g

    def __len__(self) -> int:
        return len(self.ids)

    @property
    def eta(self) -> np.ndarray:
        """Information vector ``Omega mu``."""
        return self.info * self.mean

    @property
    def variance(self) -> np.ndarray:
        return 1.0 / self.info

    @classmethod
    def from_eta(cls, ids: np.ndarray, eta: np.ndarray, info: np.ndarray) -> DiagGaussian:
        return cls(ids, eta / info, info)

    def floats(self) -> int:
        """Numbers that define it (mean and diagonal information; the ids are integers)."""
        return 2 * len(self.ids)


def problem(g: DiagGaussian) -> str | None:
    """Why ``g`` is not an acceptable (received) diagonal Gaussian, or None: finite, ids
    non-negative, information in :data:`~.limits.INFORMATION_EIGENVALUE`, magnitudes at most
    :data:`~.limits.MAX_MAGNITUDE`.  Immediate for a Gaussian a decoder made with
    ``DiagGaussian.trusted(..., acceptable=True)``, having checked the same."""
    if g.__dict__.get("_acceptable"):
        return None
    if len(g.ids) and g.ids[0] < 0:
        return "ids must be non-negative"
    if not (np.all(np.isfinite(g.mean)) and np.all(np.isfinite(g.info))):
        return "mean and information must be finite"
    lo, hi = limits.INFORMATION_EIGENVALUE
    if len(g.info) and not (np.min(g.info) >= lo and np.max(g.info) <= hi):
        return f"information must lie in [{lo:g}, {hi:g}], got {np.min(g.info):.3g} .. {np.max(g.info):.3g}"
    if len(g.mean) and np.max(np.abs(g.mean)) > limits.MAX_MAGNITUDE:
        return f"mean magnitudes must be at most {limits.MAX_MAGNITUDE:g}"
    return None


def index_map(own_ids: np.ndarray, other_ids: np.ndarray) -> np.ndarray:
    """Positions in ``own_ids`` of every id of ``other_ids`` (``R_ij`` as an index array).

    Raises :class:`DiagonalError` when an id of ``other_ids`` is not in ``own_ids``.
    """
    own_ids = np.asarray(own_ids)
    other_ids = np.asarray(other_ids)
    pos = np.searchsorted(own_ids, other_ids)
    ok = pos < len(own_ids)
    ok[ok] = own_ids[pos[ok]] == other_ids[ok]
    if not np.all(ok):
        missing = other_ids[~ok][:5].tolist()
        raise DiagonalError(f"ids {missing} are not held (the receiver holds {len(own_ids)} ids)")
    return pos


def common_ids(a: np.ndarray, b: np.ndarray) -> np.ndarray:
    """Sorted ids held by both (``S_ij = X_i ∩ X_j``)."""
    return np.intersect1d(a, b, assume_unique=True)


def marginal(g: DiagGaussian, ids: np.ndarray) -> DiagGaussian:
    """Marginal on ``ids`` (a sorted subset): the selection of those entries."""
    pos = index_map(g.ids, ids)
    return DiagGaussian(np.asarray(ids), g.mean[pos], g.info[pos])


def edge_merge(own: DiagGaussian, incoming: DiagGaussian) -> DiagGaussian:
    """``p~_ji``: the neighbour's mean and information on its ids, mine elsewhere (Lemma ``dgvis``)."""
    pos = index_map(own.ids, incoming.ids)
    mean, info = own.mean.copy(), own.info.copy()
    mean[pos] = incoming.mean
    info[pos] = incoming.info
    return DiagGaussian(own.ids, mean, info)


def geometric_pool(gaussians: Sequence[DiagGaussian], weights: Sequence[float]) -> DiagGaussian:
    """``prod_j p_j^{w_j}`` over one id list, ``sum_j w_j = 1``: information and information vectors add."""
    if not gaussians or len(gaussians) != len(weights):
        raise DiagonalError("need one weight per Gaussian and at least one Gaussian")
    w = np.asarray(weights, dtype=float)
    if np.any(w < 0) or abs(w.sum() - 1.0) > 1e-12:
        raise DiagonalError(f"pooling weights must be non-negative and sum to 1, got {w}")
    ids = gaussians[0].ids
    for g in gaussians[1:]:
        if not np.array_equal(g.ids, ids):
            raise DiagonalError("geometric pooling needs the same ids in every Gaussian")
    info = w[0] * gaussians[0].info
    eta = w[0] * gaussians[0].eta
    for wj, g in zip(w[1:], gaussians[1:], strict=True):
        info = info + wj * g.info
        eta = eta + wj * g.eta
    return DiagGaussian.from_eta(ids, eta, info)


def merge_and_pool(own: DiagGaussian, incoming: Sequence[DiagGaussian], self_weight: float,
                   weights: Sequence[float]) -> DiagGaussian:
    """Edge merging of every received marginal, then geometric pooling, fused.

    ``Omega^v = Omega_i + sum_j A_ij (Omega_ji - Omega_i)|S_ij`` and the same for
    ``Omega mu`` — equal to :func:`geometric_pool` of the :func:`edge_merge` results
    (weights summing to one; a test checks 1e-12), one copy instead of one per neighbour.
    """
    total = self_weight + float(np.sum(weights))
    if self_weight < 0 or any(w < 0 for w in weights) or abs(total - 1.0) > 1e-12:
        raise DiagonalError(f"pooling weights must be non-negative and sum to 1, got {total}")
    info = own.info.copy()
    eta = own.eta.copy()
    for g, w in zip(incoming, weights, strict=True):
        pos = index_map(own.ids, g.ids)
        info[pos] += w * (g.info - own.info[pos])
        eta[pos] += w * (g.eta - own.eta[pos])
    return DiagGaussian.from_eta(own.ids, eta, info)
