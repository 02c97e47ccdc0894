"""Gaussians in information form over an ordered list of variables (docs/design.md §2).

A :class:`InfoGaussian` is ``(Lambda, eta)`` over ``var_ids``, each variable of
dimension ``d``; the scalar layout is variable-major (variable ``var_ids[k]``
occupies rows ``k*d .. k*d+d-1``).  ``mean = Lambda^-1 eta``.

Every function here is one identity of docs/design.md §2 / the paper's Algorithm 2:

* :func:`marginalize` — Schur complement (marginal on a subset),
* :func:`edge_merge` — "replace my marginal on S by yours" (edge merging, eq. (m_mixed)),
* :func:`geometric_mean` — weighted geometric pooling ``prod_j p_j^{w_j}``,
* :func:`linear_gaussian_update` — likelihood update with step alpha (Lemma "Likelihood update"),
* :func:`mean`, :func:`covariance` — via Cholesky, never an explicit inverse of Lambda.

No ROS import here (and nowhere in ``dmsmd_ros.core``).
"""

from __future__ import annotations

import math
from collections.abc import Sequence
from dataclasses import dataclass
from functools import lru_cache

import numpy as np
from scipy.linalg.lapack import dpotrf, dpotrs


class NotPositiveDefiniteError(ValueError):
    """An information matrix is not symmetric positive definite (or not finite)."""


def block_indices(var_ids: Sequence[int], subset: Sequence[int], d: int) -> np.ndarray:
    """Scalar indices of the variables ``subset`` inside the layout ``var_ids`` (read-only)."""
    return _block_indices(tuple(var_ids), tuple(subset), d)


@lru_cache(maxsize=65536)
def _block_indices(var_ids: tuple[int, ...], subset: tuple[int, ...], d: int) -> np.ndarray:
    pos = {v: k for k, v in enumerate(var_ids)}
    try:
        blocks = [pos[v] for v in subset]
    except KeyError as exc:
        raise KeyError(f"variable {exc.args[0]} is not held (holds {list(var_ids)})") from None
    out = (np.asarray(blocks, dtype=np.intp)[:, None] * d + np.arange(d)).ravel()
    out.setflags(write=False)
    return out


@dataclass(frozen=True)
class InfoGaussian:
    """``N(Lambda^-1 eta, Lambda^-1)`` over ``var_ids`` (each of dimension ``d``)."""

    var_ids: tuple[int, ...]
    info: np.ndarray
    eta: np.ndarray
    d: int = 2

    def __post_init__(self) -> None:
        k = len(self.var_ids) * self.d
        if self.info.shape != (k, k) or self.eta.shape != (k,):
            raise ValueError(
                f"shape mismatch: {len(self.var_ids)} variables of dim {self.d} need "
                f"info ({k},{k}) and eta ({k},), got {self.info.shape} and {self.eta.shape}"
            )
        if len(set(self.var_ids)) != len(self.var_ids):
            raise ValueError(f"repeated variable ids {self.var_ids}")

    @classmethod
    def trusted(cls, var_ids: tuple[int, ...], info: np.ndarray, eta: np.ndarray, d: int) -> InfoGaussian:
        """The same object without the shape checks of ``__post_init__``: for the step functions'
        own results, whose shapes follow from validated inputs (:mod:`.stacked`)."""
        g = object.__new__(cls)
        f = g.__dict__  # what the frozen __init__ stores
        f["var_ids"] = var_ids
        f["info"] = info
        f["eta"] = eta
        f["d"] = d
        return g

    @property
    def dim(self) -> int:
        return len(self.var_ids) * self.d

    def indices(self, subset: Sequence[int]) -> np.ndarray:
        return block_indices(self.var_ids, subset, self.d)

    @classmethod
    def from_moments(
        cls, var_ids: Sequence[int], mu: np.ndarray, cov: np.ndarray, d: int = 2
    ) -> InfoGaussian:
        """Covariance form to information form (used by tests and priors only)."""
        info = cho_solve(cholesky(np.asarray(cov, dtype=float)), np.eye(len(mu)))
        info = 0.5 * (info + info.T)
        return cls(tuple(var_ids), info, info @ mu, d)

    def reordered(self, var_ids: Sequence[int]) -> InfoGaussian:
        """The same Gaussian in another variable order (same set of variables)."""
        if set(var_ids) != set(self.var_ids) or len(var_ids) != len(self.var_ids):
            raise ValueError(f"cannot reorder {self.var_ids} as {tuple(var_ids)}")
        idx = self.indices(var_ids)
        return InfoGaussian(tuple(var_ids), self.info[idx[:, None], idx], self.eta[idx], self.d)


def information_from_covariance(cov: np.ndarray) -> np.ndarray:
    """``W = R^-1`` of a noise covariance by Cholesky — the one place the package turns a
    measurement covariance into information (raises if ``R`` is not SPD)."""
    try:
        c = cholesky(np.asarray(cov, dtype=float))
    except NotPositiveDefiniteError:
        raise NotPositiveDefiniteError("noise covariance is not positive definite") from None
    return symmetrize(cho_solve(c, np.eye(len(cov))))


def symmetrize(info: np.ndarray) -> np.ndarray:
    return 0.5 * (info + info.T)


def check_information(info: np.ndarray, *, what: str = "information matrix") -> None:
    """Raise :class:`NotPositiveDefiniteError` unless ``info`` is finite, symmetric and SPD."""
    if not np.all(np.isfinite(info)):
        raise NotPositiveDefiniteError(f"{what} has non-finite entries")
    scale = max(1.0, float(np.max(np.abs(info)))) if info.size else 1.0
    if not np.allclose(info, info.T, rtol=0.0, atol=1e-9 * scale):
        raise NotPositiveDefiniteError(f"{what} is not symmetric")
    try:
        np.linalg.cholesky(info)
    except np.linalg.LinAlgError:
        raise NotPositiveDefiniteError(f"{what} is not positive definite") from None


def is_healthy(g: InfoGaussian) -> bool:
    """A belief the estimator can go on from: finite, and an information matrix that
    Cholesky accepts (symmetry is kept by construction: every update symmetrizes).  Finite is
    read off two sums (a NaN or an infinity makes its sum one; so would an overflow past 1e308,
    which no belief within the package's limits comes near: ``limits.MAX_MAGNITUDE``)."""
    if not (math.isfinite(_sum(g.eta)) and math.isfinite(_sum(g.info, axis=None))):
        return False
    return dpotrf(g.info, lower=1, clean=0)[1] == 0


_sum = np.add.reduce  # the ufunc itself: ndarray.sum goes through a Python wrapper


def cholesky(info: np.ndarray) -> np.ndarray:
    """Lower Cholesky factor (LAPACK ``dpotrf``); raises :class:`NotPositiveDefiniteError`."""
    c, err = dpotrf(info, lower=1, clean=0)
    if err != 0:
        raise NotPositiveDefiniteError("information matrix is not positive definite")
    return c


def cho_solve(c: np.ndarray, b: np.ndarray) -> np.ndarray:
    """Solve ``C C^T x = b`` with a factor from :func:`cholesky` (LAPACK ``dpotrs``)."""
    x, err = dpotrs(c, b, lower=1)
    if err != 0:  # pragma: no cover - only for malformed arguments
        raise ValueError(f"dpotrs failed ({err})")
    return x


def mean(g: InfoGaussian) -> np.ndarray:
    """``mu = Lambda^-1 eta`` by Cholesky; shape ``(len(var_ids), d)``."""
    return cho_solve(cholesky(g.info), g.eta).reshape(-1, g.d)


def covariance(g: InfoGaussian) -> np.ndarray:
    """Joint covariance ``Lambda^-1`` by Cholesky solves (for reporting only)."""
    return symmetrize(cho_solve(cholesky(g.info), np.eye(g.dim)))


def marginal_moments(g: InfoGaussian, var: int) -> tuple[np.ndarray, np.ndarray]:
    """Mean ``(d,)`` and covariance ``(d, d)`` of one variable: one Cholesky solve of
    ``Lambda [mu, Sigma_{:,v}] = [eta, E_v]``."""
    k = g.var_ids.index(var) * g.d
    rhs = _unit_columns(g.dim, k, g.d).copy()
    rhs[:, 0] = g.eta
    sol = cho_solve(cholesky(g.info), rhs)[k : k + g.d]
    return sol[:, 0], symmetrize(sol[:, 1:])


@lru_cache(maxsize=4096)
def _unit_columns(dim: int, start: int, d: int) -> np.ndarray:
    """``[0, E]`` with ``E`` the ``d`` unit columns of rows ``start..start+d-1`` (read-only template)."""
    out = np.zeros((dim, d + 1))
    out[start + np.arange(d), 1 + np.arange(d)] = 1.0
    out.setflags(write=False)
    return out


def marginalize(g: InfoGaussian, keep: Sequence[int]) -> InfoGaussian:
    """Marginal on ``keep`` (in that order): Schur complement (docs/design.md §2).

    ``Lambda_S = L_SS - L_SR L_RR^-1 L_RS``, ``eta_S = e_S - L_SR L_RR^-1 e_R``.
    """
    keep = tuple(keep)
    s_idx = g.indices(keep)
    r_idx = _rest_indices(g.var_ids, keep, g.d)
    l_ss = g.info[s_idx[:, None], s_idx]
    if not len(r_idx):
        return InfoGaussian(keep, l_ss, g.eta[s_idx], g.d)
    l_sr = g.info[s_idx[:, None], r_idx]
    l_rr = g.info[r_idx[:, None], r_idx]
    rhs = np.empty((len(r_idx), len(s_idx) + 1))
    rhs[:, :-1] = l_sr.T
    rhs[:, -1] = g.eta[r_idx]
    sol = cho_solve(cholesky(l_rr), rhs)
    info = symmetrize(l_ss - l_sr @ sol[:, :-1])
    eta = g.eta[s_idx] - l_sr @ sol[:, -1]
    return InfoGaussian(keep, info, eta, g.d)


@lru_cache(maxsize=65536)
def _rest_indices(var_ids: tuple[int, ...], keep: tuple[int, ...], d: int) -> np.ndarray:
    kept = set(keep)
    return block_indices(var_ids, tuple(v for v in var_ids if v not in kept), d)


def edge_merge(own: InfoGaussian, incoming: InfoGaussian, own_marginal: InfoGaussian | None = None) -> InfoGaussian:
    """Edge merging ``p~_ji = p_i(X_i \\ S | S) * p_ji(S)`` (docs/design.md §3.3).

    In information form: replace my own marginal on ``S`` by the neighbour's,
    ``Lambda~ = Lambda_i + E (Lambda_ji - Lambda_i|S) E^T`` (same for eta).
    ``own_marginal`` (my marginal on ``S``, same order as ``incoming``) may be
    passed when already computed — it is exactly the message I send back.
    """
    if own_marginal is None:
        own_marginal = marginalize(own, incoming.var_ids)
    elif own_marginal.var_ids != incoming.var_ids:
        raise ValueError("own marginal and incoming marginal differ in variables")
    idx = own.indices(incoming.var_ids)
    info = own.info.copy()
    eta = own.eta.copy()
    info[idx[:, None], idx] += incoming.info - own_marginal.info
    eta[idx] += incoming.eta - own_marginal.eta
    return InfoGaussian(own.var_ids, info, eta, own.d)


def merge_and_pool(
    own: InfoGaussian,
    merges: Sequence[tuple[InfoGaussian, InfoGaussian]],
    self_weight: float,
    weights: Sequence[float],
) -> InfoGaussian:
    """Edge merging followed by geometric pooling, fused (paper eq. (m_mixed)).

    ``v_i = p_i^{w_i} prod_j p~_ji^{w_j}`` with ``p~_ji`` = :func:`edge_merge` of the
    neighbour's marginal ``(incoming, own_marginal)``.  Since the weights sum to
    one and every ``p~_ji`` is ``p_i`` plus a correction on ``S_ij``, this is
    ``Lambda_i + sum_j w_j E (Lambda_ji - Lambda_i|S) E^T`` (same for eta) —
    one copy instead of one per neighbour.  Equal to ``geometric_mean`` of the
    ``edge_merge`` results up to rounding (a test checks 1e-12).
    """
    total = self_weight + sum(weights)
    if self_weight < 0 or any(w < 0 for w in weights) or abs(total - 1.0) > 1e-12:
        raise ValueError(f"pooling weights must be non-negative and sum to 1, got {total}")
    info = own.info.copy()
    eta = own.eta.copy()
    for (incoming, own_marginal), w in zip(merges, weights, strict=True):
        if own_marginal.var_ids != incoming.var_ids:
            raise ValueError("own marginal and incoming marginal differ in variables")
        idx = own.indices(incoming.var_ids)
        info[idx[:, None], idx] += w * (incoming.info - own_marginal.info)
        eta[idx] += w * (incoming.eta - own_marginal.eta)
    return InfoGaussian(own.var_ids, symmetrize(info), eta, own.d)


def geometric_mean(gaussians: Sequence[InfoGaussian], weights: Sequence[float]) -> InfoGaussian:
    """Weighted geometric pooling ``prod_j p_j^{w_j}`` with ``sum w = 1`` (docs/design.md §2).

    ``Lambda = sum_j w_j Lambda_j``, ``eta = sum_j w_j eta_j``.
    """
    if len(gaussians) != len(weights) or not gaussians:
        raise ValueError("need one weight per Gaussian and at least one Gaussian")
    w = np.asarray(weights, dtype=float)
    if np.any(w < 0) or abs(w.sum() - 1.0) > 1e-12:
        raise ValueError(f"pooling weights must be non-negative and sum to 1, got {w}")
    first = gaussians[0]
    for g in gaussians[1:]:
        if g.var_ids != first.var_ids:
            raise ValueError("geometric mean needs the same variable list in every Gaussian")
    info = w[0] * first.info
    eta = w[0] * first.eta
    for wj, g in zip(w[1:], gaussians[1:], strict=True):
        info += wj * g.info
        eta += wj * g.eta
    return InfoGaussian(first.var_ids, symmetrize(info), eta, first.d)


def product(a: InfoGaussian, b: InfoGaussian) -> InfoGaussian:
    """Product of two Gaussians; ``b``'s variables must be a subset of ``a``'s."""
    idx = a.indices(b.var_ids)
    info = a.info.copy()
    eta = a.eta.copy()
    info[idx[:, None], idx] += b.info
    eta[idx] += b.eta
    return InfoGaussian(a.var_ids, info, eta, a.d)


def linear_gaussian_update(
    g: InfoGaussian,
    var_ids: Sequence[int],
    jacobian: np.ndarray,
    noise_information: np.ndarray,
    z: np.ndarray,
    alpha: float = 1.0,
) -> InfoGaussian:
    """Tempered likelihood update for ``z = H x_S + v``, ``v ~ N(0, W^-1)`` (docs/design.md §2).

    ``Lambda += alpha H^T W H``, ``eta += alpha H^T W z`` on the variables
    ``var_ids`` (a subset of ``g.var_ids``); ``W`` is the noise *information*.
    """
    idx = g.indices(var_ids)
    hw = jacobian.T @ noise_information
    info = g.info.copy()
    eta = g.eta.copy()
    info[idx[:, None], idx] += alpha * symmetrize(hw @ jacobian)
    eta[idx] += alpha * (hw @ z)
    return InfoGaussian(g.var_ids, info, eta, g.d)
