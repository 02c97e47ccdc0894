"""Doubly-stochastic pooling weights A (paper Assumption "dsmat", DESIGN.md §1).

``A`` is symmetric, non-negative, rows and columns sum to one, and
``A_ij > 0`` exactly when ``j`` is ``i`` or a neighbour of ``i``.
"""

from __future__ import annotations

import numpy as np

from .graphs import Edges


class WeightsError(ValueError):
    """A weight matrix is not a valid doubly-stochastic matrix for the graph."""


def adjacency(n: int, edges: Edges, *, self_loops: bool = True) -> np.ndarray:
    a = np.zeros((n, n))
    for i, j in edges:
        a[i, j] = a[j, i] = 1.0
    if self_loops:
        np.fill_diagonal(a, 1.0)
    return a


def metropolis_hastings(n: int, edges: Edges) -> np.ndarray:
    """``A_ij = 1 / (1 + max(deg_i, deg_j))`` for edges, ``A_ii = 1 - sum_j A_ij``.

    Exact, symmetric and computable from the two endpoints' degrees only.
    """
    deg = np.zeros(n, dtype=int)
    for i, j in edges:
        deg[i] += 1
        deg[j] += 1
    a = np.zeros((n, n))
    for i, j in edges:
        a[i, j] = a[j, i] = 1.0 / (1.0 + max(deg[i], deg[j]))
    np.fill_diagonal(a, 1.0 - a.sum(axis=1))
    return a


def sinkhorn(matrix: np.ndarray, *, tol: float = 1e-12, max_iter: int = 100_000) -> np.ndarray:
    """Symmetric Sinkhorn–Knopp scaling ``D M D`` of a symmetric non-negative matrix.

    Converges for a matrix with total support (a connected graph with positive
    diagonal has it).  Raises :class:`WeightsError` when the row sums are not
    within ``tol`` of one after ``max_iter`` sweeps.
    """
    m = np.asarray(matrix, dtype=float)
    if m.ndim != 2 or m.shape[0] != m.shape[1]:
        raise WeightsError(f"Sinkhorn needs a square matrix, got shape {m.shape}")
    if np.any(m < 0) or not np.all(np.isfinite(m)):
        raise WeightsError("Sinkhorn needs finite non-negative entries")
    if not np.allclose(m, m.T):
        raise WeightsError("Sinkhorn input must be symmetric (undirected graph)")
    if np.any(np.diag(m) <= 0):
        raise WeightsError("Sinkhorn input needs a positive diagonal (self weights)")
    x = np.ones(m.shape[0])
    for _ in range(max_iter):
        x = np.sqrt(x / (m @ x))
        scaled = x[:, None] * m * x[None, :]
        if np.max(np.abs(scaled.sum(axis=1) - 1.0)) < tol:
            return 0.5 * (scaled + scaled.T)
    raise WeightsError(f"Sinkhorn did not reach tolerance {tol} in {max_iter} iterations")


def check_doubly_stochastic(a: np.ndarray, n: int, edges: Edges, *, tol: float = 1e-9) -> None:
    """Raise :class:`WeightsError` naming the first violated property."""
    a = np.asarray(a, dtype=float)
    if a.shape != (n, n):
        raise WeightsError(f"weights must be {n}x{n}, got shape {a.shape}")
    if not np.all(np.isfinite(a)):
        raise WeightsError("weights have non-finite entries")
    if np.any(a < -tol):
        raise WeightsError("weights have negative entries")
    if not np.allclose(a, a.T, atol=tol, rtol=0):
        raise WeightsError("weights are not symmetric")
    rows = a.sum(axis=1)
    if np.max(np.abs(rows - 1.0)) > tol:
        bad = int(np.argmax(np.abs(rows - 1.0)))
        raise WeightsError(f"weights are not stochastic: row {bad} sums to {rows[bad]:.12g}")
    support = adjacency(n, edges) > 0
    if np.any((a > tol) != support):
        i, j = np.argwhere((a > tol) != support)[0]
        kind = "positive on a non-edge" if a[i, j] > tol else "zero on an edge or diagonal"
        raise WeightsError(f"weight A[{i},{j}] is {kind}")
