"""Communication graphs: builders for the topologies the package and the paper use.

A graph is ``(n, edges)`` with ``edges`` a sorted tuple of pairs ``(i, j)``, ``i < j``.
Random geometric graphs also return the node positions that made them.
"""

from __future__ import annotations

import math
from collections.abc import Iterable, Sequence

import networkx as nx
import numpy as np

Edges = tuple[tuple[int, int], ...]


class GraphError(ValueError):
    """A graph cannot be built as asked, or is not usable (e.g. disconnected)."""


def normalize_edges(n: int, edges: Iterable[Sequence[int]]) -> Edges:
    """Sorted, deduplicated undirected edges; rejects self-loops and unknown ids."""
    out: set[tuple[int, int]] = set()
    for e in edges:
        if len(e) != 2:
            raise GraphError(f"edge {list(e)} must have exactly two agent ids")
        i, j = (int(e[0]), int(e[1]))
        if not (0 <= i < n and 0 <= j < n):
            raise GraphError(f"edge ({i}, {j}) names an agent outside 0..{n - 1}")
        if i == j:
            raise GraphError(f"edge ({i}, {j}) is a self-loop")
        out.add((min(i, j), max(i, j)))
    return tuple(sorted(out))


def neighbors(n: int, edges: Edges) -> list[list[int]]:
    """Neighbour lists (excluding the agent itself), sorted."""
    nb: list[list[int]] = [[] for _ in range(n)]
    for i, j in edges:
        nb[i].append(j)
        nb[j].append(i)
    return [sorted(x) for x in nb]


def is_connected(n: int, edges: Edges) -> bool:
    g = nx.Graph()
    g.add_nodes_from(range(n))
    g.add_edges_from(edges)
    return n > 0 and nx.is_connected(g)


def line(n: int) -> Edges:
    return tuple((i, i + 1) for i in range(n - 1))


def ring(n: int) -> Edges:
    if n < 3:
        raise GraphError("a ring needs at least 3 agents")
    return normalize_edges(n, [(i, (i + 1) % n) for i in range(n)])


def circulant(n: int, offsets: Sequence[int]) -> Edges:
    """Agent i is linked to ``i +- k (mod n)`` for each offset k."""
    if not offsets or any(not 0 < k < n for k in offsets):
        raise GraphError(f"circulant offsets must lie in 1..{n - 1}, got {list(offsets)}")
    return normalize_edges(n, [(i, (i + k) % n) for i in range(n) for k in offsets])


def complete(n: int) -> Edges:
    return tuple((i, j) for i in range(n) for j in range(i + 1, n))


def grid(rows: int, cols: int) -> Edges:
    """4-connected grid; agent ``r * cols + c`` sits at row r, column c."""
    if rows < 1 or cols < 1:
        raise GraphError("a grid needs at least one row and one column")
    edges = []
    for r in range(rows):
        for c in range(cols):
            k = r * cols + c
            if c + 1 < cols:
                edges.append((k, k + 1))
            if r + 1 < rows:
                edges.append((k, k + cols))
    return normalize_edges(rows * cols, edges)


def tree(n: int) -> Edges:
    """The balanced binary tree: agent i's parent is ``(i - 1) // 2`` (agent 0 the root)."""
    if n < 2:
        raise GraphError("a tree needs at least 2 agents")
    return tuple(((i - 1) // 2, i) for i in range(1, n))


def random_geometric(n: int, mean_degree: float = 6.0, seed: int = 0) -> tuple[Edges, np.ndarray]:
    """Connected random geometric graph in the unit square with a target mean degree.

    Points are uniform in the unit square (``numpy.random.default_rng(seed)``);
    the radius is the smallest (by bisection) whose realized mean degree reaches
    ``mean_degree``.  Below the connectivity threshold (mean degree ~ ln n) such a
    graph is usually disconnected, so each component other than the largest is
    then joined to the rest by one edge between its closest pair of points — a
    handful of extra edges that keep the mean degree at about the target.
    Returns the edges and the ``(n, 2)`` unit-square points.
    """
    if n < 2:
        raise GraphError("a random geometric graph needs at least 2 agents")
    if not 0 < mean_degree <= n - 1:
        raise GraphError(f"mean degree must lie in (0, {n - 1}], got {mean_degree}")
    pts = np.random.default_rng(seed).random((n, 2))
    if n > _DENSE_GEOMETRIC:
        return _random_geometric_sparse(n, mean_degree, pts)
    dist = np.sqrt(((pts[:, None, :] - pts[None, :, :]) ** 2).sum(-1))
    lo, hi = 0.0, math.sqrt(2.0)
    for _ in range(50):
        r = 0.5 * (lo + hi)
        if (np.count_nonzero(dist <= r) - n) / n < mean_degree:
            lo = r
        else:
            hi = r
    iu, ju = np.nonzero(np.triu(dist <= hi, k=1))
    edges = set(zip(iu.tolist(), ju.tolist(), strict=True))
    g = nx.Graph()
    g.add_nodes_from(range(n))
    g.add_edges_from(edges)
    comps = sorted(nx.connected_components(g), key=len, reverse=True)
    main = set(comps[0])
    for comp in comps[1:]:
        inside = np.fromiter(comp, dtype=int)
        outside = np.fromiter(main, dtype=int)
        sub = dist[np.ix_(inside, outside)]
        a, b = np.unravel_index(np.argmin(sub), sub.shape)
        edges.add((min(inside[a], outside[b]), max(inside[a], outside[b])))
        main |= comp
    return normalize_edges(n, edges), pts


#: above this many agents the geometric graph is built with a k-d tree, not an n x n distance matrix
_DENSE_GEOMETRIC = 2000


def _random_geometric_sparse(n: int, mean_degree: float, pts: np.ndarray) -> tuple[Edges, np.ndarray]:
    """:func:`random_geometric` in ``O(n log n)`` memory: the same bisection on pair counts
    from a k-d tree, components joined by their closest pair (scipy's cKDTree)."""
    from scipy.spatial import cKDTree

    tree = cKDTree(pts)
    lo, hi = 0.0, math.sqrt(2.0)
    for _ in range(50):
        r = 0.5 * (lo + hi)
        if (tree.count_neighbors(tree, r) - n) / n < mean_degree:
            lo = r
        else:
            hi = r
    pairs = tree.query_pairs(hi, output_type="ndarray")
    edges = {(int(a), int(b)) for a, b in pairs}
    g = nx.Graph()
    g.add_nodes_from(range(n))
    g.add_edges_from(edges)
    comps = sorted(nx.connected_components(g), key=len, reverse=True)
    main = np.fromiter(comps[0], dtype=int)
    for comp in comps[1:]:
        inside = np.fromiter(comp, dtype=int)
        dist, idx = cKDTree(pts[main]).query(pts[inside])
        k = int(np.argmin(dist))
        a, b = int(inside[k]), int(main[idx[k]])
        edges.add((min(a, b), max(a, b)))
        main = np.concatenate([main, inside])
    return normalize_edges(n, edges), pts


def edge_count_bound(kind: str, n: int, mean_degree: float = 6.0) -> int:
    """An upper bound on the edges :func:`build` makes (checked before building)."""
    if kind == "complete":
        return n * (n - 1) // 2
    if kind == "geometric":
        return int(n * mean_degree / 2 + n)
    if kind.startswith("circulant:"):
        return n * max(1, kind.count(",") + 1)
    if kind in BENCHMARK_GRAPHS:
        return len(BENCHMARK_GRAPHS[kind])
    return 2 * n  # line, ring, grid


#: The six 8-agent graphs of the paper's Fig. 2, from sparse to dense.
BENCHMARK_GRAPHS: dict[str, Edges] = {
    "line": line(8),  # 7 edges
    "ring": ring(8),  # 8 edges
    "ring_diameters": circulant(8, [1, 4]),  # 12 edges
    "circulant_1_2": circulant(8, [1, 2]),  # 16 edges
    "circulant_1_2_3": circulant(8, [1, 2, 3]),  # 24 edges
    "complete": complete(8),  # 28 edges
}


def build(kind: str, n: int, *, seed: int = 0, mean_degree: float = 6.0) -> tuple[Edges, np.ndarray | None]:
    """Graph by name (the command-line ``--graph`` choices)."""
    if kind == "line":
        return line(n), None
    if kind == "ring":
        return ring(n), None
    if kind == "complete":
        return complete(n), None
    if kind == "tree":
        return tree(n), None
    if kind == "grid":
        cols = math.ceil(math.sqrt(n))
        if n % cols:
            raise GraphError(f"grid needs n = rows * cols; {n} is not a multiple of {cols}")
        return grid(n // cols, cols), None
    if kind == "geometric":
        return random_geometric(n, mean_degree=mean_degree, seed=seed)
    if kind in BENCHMARK_GRAPHS:
        if n != 8:
            raise GraphError(f"benchmark graph {kind!r} has 8 agents, not {n}")
        return BENCHMARK_GRAPHS[kind], None
    if kind.startswith("circulant"):
        # circulant:1,2,3
        _, _, spec = kind.partition(":")
        try:
            offsets = [int(x) for x in spec.split(",") if x]
        except ValueError:
            raise GraphError(f"bad circulant spec {kind!r}; use circulant:1,2") from None
        return circulant(n, offsets), None
    raise GraphError(
        f"unknown graph {kind!r}; choose line, ring, tree, complete, grid, geometric, "
        f"circulant:K1,K2,... or one of {sorted(BENCHMARK_GRAPHS)}"
    )
