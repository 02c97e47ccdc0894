"""Doubly-stochastic pooling weights A (paper Assumption "dsmat", docs/design.md §1).

``A`` is symmetric, non-negative, rows and columns sum to one, and
``A_ij > 0`` exactly when ``j`` is ``i`` or a neighbour of ``i``.

``A`` has one row per agent with ``deg_i + 1`` entries, so it is kept sparse
(``scipy.sparse.csr_matrix``): a network of thousands of agents never builds an
``n x n`` dense matrix.  The functions also accept dense arrays (tests, an
explicit matrix in a scenario file).
"""

from __future__ import annotations

import numpy as np
import scipy.sparse as sp

from .graphs import Edges


class WeightsError(ValueError):
    """A weight matrix is not a valid doubly-stochastic matrix for the graph."""


def _edge_arrays(edges: Edges) -> tuple[np.ndarray, np.ndarray]:
    e = np.asarray(edges, dtype=np.int64).reshape(-1, 2)
    return e[:, 0], e[:, 1]


def adjacency(n: int, edges: Edges, *, self_loops: bool = True) -> sp.csr_matrix:
    """0/1 adjacency (with the diagonal when ``self_loops``), sparse."""
    i, j = _edge_arrays(edges)
    rows = np.concatenate([i, j, np.arange(n)]) if self_loops else np.concatenate([i, j])
    cols = np.concatenate([j, i, np.arange(n)]) if self_loops else np.concatenate([j, i])
    return sp.csr_matrix((np.ones(len(rows)), (rows, cols)), shape=(n, n))


def metropolis_hastings(n: int, edges: Edges) -> sp.csr_matrix:
    """``A_ij = 1 / (1 + max(deg_i, deg_j))`` for edges, ``A_ii = 1 - sum_j A_ij``.

    Exact, symmetric and computable from the two endpoints' degrees only.
    """
    i, j = _edge_arrays(edges)
    deg = np.bincount(np.concatenate([i, j]), minlength=n)
    w = 1.0 / (1.0 + np.maximum(deg[i], deg[j]))
    row_sums = np.bincount(np.concatenate([i, j]), np.concatenate([w, w]), minlength=n)
    rows = np.concatenate([i, j, np.arange(n)])
    cols = np.concatenate([j, i, np.arange(n)])
    vals = np.concatenate([w, w, 1.0 - row_sums])
    return sp.csr_matrix((vals, (rows, cols)), shape=(n, n))


def sinkhorn(matrix: np.ndarray | sp.spmatrix, *, tol: float = 1e-12, max_iter: int = 100_000) -> sp.csr_matrix:
    """Symmetric Sinkhorn–Knopp scaling ``D M D`` of a symmetric non-negative matrix.

    Converges for a matrix with total support (a connected graph with positive
    diagonal has it).  Raises :class:`WeightsError` when the row sums are not
    within ``tol`` of one after ``max_iter`` sweeps.
    """
    m = sp.csr_matrix(matrix, dtype=float)
    if m.ndim != 2 or m.shape[0] != m.shape[1]:
        raise WeightsError(f"Sinkhorn needs a square matrix, got shape {m.shape}")
    if np.any(m.data < 0) or not np.all(np.isfinite(m.data)):
        raise WeightsError("Sinkhorn needs finite non-negative entries")
    if abs(m - m.T).max() > 1e-8 * max(1.0, abs(m).max()):
        raise WeightsError("Sinkhorn input must be symmetric (undirected graph)")
    if np.any(m.diagonal() <= 0):
        raise WeightsError("Sinkhorn input needs a positive diagonal (self weights)")
    x = np.ones(m.shape[0])
    for _ in range(max_iter):
        x = np.sqrt(x / (m @ x))
        scaled = sp.diags(x) @ m @ sp.diags(x)
        if np.max(np.abs(np.asarray(scaled.sum(axis=1)).ravel() - 1.0)) < tol:
            return sp.csr_matrix(0.5 * (scaled + scaled.T))
    raise WeightsError(f"Sinkhorn did not reach tolerance {tol} in {max_iter} iterations")


def check_doubly_stochastic(a: np.ndarray | sp.spmatrix, n: int, edges: Edges, *, tol: float = 1e-9) -> None:
    """Raise :class:`WeightsError` naming the first violated property."""
    if a.shape != (n, n):
        raise WeightsError(f"weights must be {n}x{n}, got shape {a.shape}")
    m = sp.csr_matrix(a, dtype=float)
    m.sum_duplicates()
    if not np.all(np.isfinite(m.data)):
        raise WeightsError("weights have non-finite entries")
    if np.any(m.data < -tol):
        raise WeightsError("weights have negative entries")
    if m.nnz and abs(m - m.T).max() > tol:
        raise WeightsError("weights are not symmetric")
    rows = np.asarray(m.sum(axis=1)).ravel()
    if np.max(np.abs(rows - 1.0)) > tol:
        bad = int(np.argmax(np.abs(rows - 1.0)))
        raise WeightsError(f"weights are not stochastic: row {bad} sums to {rows[bad]:.12g}")
    positive = sp.csr_matrix(m > tol, dtype=float)
    mismatch = (positive - adjacency(n, edges)).tocoo()
    mismatch.eliminate_zeros()
    if mismatch.nnz:
        i, j, v = int(mismatch.row[0]), int(mismatch.col[0]), mismatch.data[0]
        kind = "positive on a non-edge" if v > 0 else "zero on an edge or diagonal"
        raise WeightsError(f"weight A[{i},{j}] is {kind}")


#: largest graph :func:`fastest_mixing` optimizes (a dense eigendecomposition per iteration)
FASTEST_MAX_AGENTS = 200
#: every edge weight and every self-weight of :func:`fastest_mixing` is at least this
FASTEST_FLOOR = 1e-2


def second_largest_modulus(a: np.ndarray | sp.spmatrix) -> float:
    """SLEM ``max(lambda_2, -lambda_n)`` of a symmetric stochastic matrix: the factor by which one
    pooling round shrinks a disagreement, at worst."""
    m = a.toarray() if sp.issparse(a) else np.asarray(a, dtype=float)
    n = len(m)
    return float(np.max(np.abs(np.linalg.eigvalsh(m - np.full((n, n), 1.0 / n)))))


def fastest_mixing(n: int, edges: Edges, *, q: int = 32, floor: float = FASTEST_FLOOR) -> sp.csr_matrix:
    """Symmetric doubly-stochastic weights on the graph with (nearly) the smallest SLEM.

    The fastest-mixing Markov chain problem (Boyd, Diaconis, Xiao 2004): minimize the SLEM of
    ``A = I - B^T diag(w) B`` (B the edge-node incidence matrix, so A is symmetric with unit row
    sums) over edge weights ``w >= floor`` with self-weights ``A_ii >= floor``.  The SLEM is
    convex but not smooth; it is replaced by the smooth convex Schatten norm
    ``tr((A - 11^T/n)^(2q))^(1/(2q))`` (within a factor ``(n-1)^(1/(2q))`` of it, 1.03 for n = 8),
    minimized by scipy's SLSQP from the Metropolis–Hastings weights.  The floor keeps every
    weight of the graph positive (Assumption "dsmat").  Returns whichever of the result and
    Metropolis–Hastings has the smaller SLEM.  A global computation on the whole graph (every
    agent gets the same matrix from the scenario file), for graphs of at most
    :data:`FASTEST_MAX_AGENTS` agents.
    """
    from scipy.optimize import minimize

    if n > FASTEST_MAX_AGENTS:
        raise WeightsError(f"fastest-mixing weights are computed for at most {FASTEST_MAX_AGENTS} agents, got {n}")
    mh = metropolis_hastings(n, edges)
    if not len(edges) or second_largest_modulus(mh) < 1e-12:
        return mh
    i, j = _edge_arrays(edges)
    m = len(i)
    b = np.zeros((m, n))
    b[np.arange(m), i] = 1.0
    b[np.arange(m), j] = -1.0
    avg = np.full((n, n), 1.0 / n)

    def matrix(w: np.ndarray) -> np.ndarray:
        return np.eye(n) - b.T @ (w[:, None] * b)

    def objective(w: np.ndarray) -> tuple[float, np.ndarray]:
        vals, vecs = np.linalg.eigh(matrix(w) - avg)
        top = float(np.max(np.abs(vals)))
        r = np.abs(vals) / top
        total = float(np.sum(r ** (2 * q)))
        value = top * total ** (1.0 / (2 * q))
        coef = total ** (1.0 / (2 * q) - 1.0) * r ** (2 * q - 1) * np.sign(vals)
        grad_a = (vecs * coef) @ vecs.T  # d value / d A
        return value, -np.einsum("ea,ab,eb->e", b, grad_a, b)

    deg_rows = np.abs(b).T  # (n, m): which edges meet each agent
    w0 = np.clip(mh.tocsr()[i, j].A1, floor, None)
    res = minimize(objective, w0, jac=True, method="SLSQP", bounds=[(floor, 1.0)] * m,
                   constraints=[{"type": "ineq", "fun": lambda w: 1.0 - floor - deg_rows @ w,
                                 "jac": lambda w: -deg_rows}],
                   options={"maxiter": 500, "ftol": 1e-12})
    w = np.clip(res.x, floor, None)
    scale = np.max(deg_rows @ w) / (1.0 - floor)
    if scale > 1.0:  # SLSQP may end a rounding error outside the self-weight constraint
        w = w / scale
    best = sp.csr_matrix(matrix(w))
    return best if second_largest_modulus(best) < second_largest_modulus(mh) else mh
