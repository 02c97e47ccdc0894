"""Is a nonlinear localization problem well posed?  Generic rigidity of the graph with its anchors.

Checked on one random (generic) realization ``p`` of the positions, so the answer is the
generic one of the graph, not of the particular true positions:

* *identifiable* (every model): the measurement Jacobian at ``p`` with respect to the free
  (non-anchor) positions has full column rank ``d (n - n_anchors)`` — the anchors pin the gauge
  and no infinitesimal motion keeps every measurement.  For relative positions and bearings,
  whose constraints are linear in the positions once the directions are fixed, this is also
  the global answer.
* *globally rigid* (range-only, 2-D): the graph plus a clique on the anchors (anchors are
  fixed, so their distances are known) is generically globally rigid — infinitesimally
  rigid (rank ``2n - 3`` of the rigidity matrix) and with an equilibrium stress of rank
  ``n - 3`` (Gortler, Healy and Thurston's criterion; Connelly's for sufficiency).  Where it is
  not, even the batch MAP is ambiguous: a flexible or flippable part has several
  configurations with the same ranges (three adjacent anchors on a ring leave a flexible chain).
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from .scenario import Scenario

#: above this many agents the check is skipped (dense rank computations of 2n columns)
MAX_AGENTS = 1000


@dataclass(frozen=True)
class WellPosed:
    identifiable: bool
    globally_rigid: bool | None  # None: not decided for these models (only range-only is)
    checked: bool  # False: too large to check
    #: blocks of agents that can be mirrored at equal cost (:func:`flippable_blocks`), each sorted
    flips: tuple[tuple[int, ...], ...] = ()

    @property
    def ok(self) -> bool:
        return not self.checked or (self.identifiable and self.globally_rigid is not False and not self.flips)

    def warnings(self, scenario: Scenario) -> list[str]:
        if not self.checked:
            return [f"rigidity not checked: more than {MAX_AGENTS} agents"]
        out = []
        if not self.identifiable:
            out.append("the graph and anchors do not determine the positions (not even locally): some agents can move "
                       "without changing any measurement")
        if self.globally_rigid is False:
            out.append("the graph with its anchors is not generically globally rigid: several configurations fit the "
                       "same ranges, so even the batch MAP can end folded or mirrored (add edges or spread anchors)")
        if self.flips:
            shown = "; ".join(", ".join(map(str, b)) for b in self.flips[:3]) + ("; ..." if len(self.flips) > 3 else "")
            out.append(f"{len(self.flips)} block(s) of agents measured by ranges only and tied to the rest through two "
                       f"agents can be mirrored across the line through those two at equal cost (agents {shown}): "
                       "even the batch MAP can end mirrored there (add a third neighbour or a bearing)")
        return out


def _realization(n: int, d: int, seed: int) -> np.ndarray:
    return np.random.default_rng(seed).uniform(-1.0, 1.0, (n, d))


def _rank(a: np.ndarray) -> int:
    if not a.size:
        return 0
    s = np.linalg.svd(a, compute_uv=False)
    return int(np.sum(s > s[0] * max(a.shape) * 1e-10))


def identifiable(scenario: Scenario, seed: int = 0) -> bool:
    """Full column rank of the measurement Jacobian w.r.t. the free positions at a generic realization."""
    n, d = scenario.n, scenario.d
    p = _realization(n, d, seed)
    e = scenario.directed_edges
    rows = []
    for model, ks in scenario.model_groups:
        jac = model.jacobian(p[e[ks, 0]], p[e[ks, 1]])  # (K, m, 2d)
        m = jac.shape[1]
        block = np.zeros((len(ks), m, n * d))
        for c in range(d):
            np.add.at(block, (np.arange(len(ks)), slice(None), e[ks, 0] * d + c), jac[:, :, c])
            np.add.at(block, (np.arange(len(ks)), slice(None), e[ks, 1] * d + c), jac[:, :, d + c])
        rows.append(block.reshape(-1, n * d))
    j = np.concatenate(rows)
    free = np.ones(n * d, dtype=bool)
    for a in scenario.anchors:
        free[a * d : a * d + d] = False
    return _rank(j[:, free]) == int(free.sum())


def globally_rigid_with_anchors(scenario: Scenario, seed: int = 0) -> bool:
    """Generic global rigidity in 2-D of the graph plus a clique on the anchors (range-only)."""
    n, d = scenario.n, scenario.d
    if d != 2:
        raise ValueError("the global rigidity test is implemented for 2-D")
    edges = set(scenario.edges)
    anchors = list(scenario.anchors)
    edges |= {(min(a, b), max(a, b)) for a in anchors for b in anchors if a != b}
    edges_l = sorted(edges)
    if n <= 3:
        return len(edges_l) == n * (n - 1) // 2
    p = _realization(n, d, seed)
    r = np.zeros((len(edges_l), n * d))
    for k, (i, j) in enumerate(edges_l):
        diff = p[i] - p[j]
        r[k, i * d : i * d + d] = diff
        r[k, j * d : j * d + d] = -diff
    if _rank(r) != n * d - 3:
        return False
    # equilibrium stresses: the left null space of the rigidity matrix
    u, s, _ = np.linalg.svd(r, full_matrices=True)
    tol = s[0] * max(r.shape) * 1e-10
    null = u[:, int(np.sum(s > tol)):]
    if null.shape[1] == 0:
        return False  # no stress: generically globally rigid needs redundancy (n >= 4)
    omega = null @ np.random.default_rng(seed + 1).standard_normal(null.shape[1])
    stress = np.zeros((n, n))
    for w, (i, j) in zip(omega, edges_l, strict=True):
        stress[i, j] -= w
        stress[j, i] -= w
        stress[i, i] += w
        stress[j, j] += w
    return _rank(stress) == n - 3


def flippable_blocks(scenario: Scenario) -> list[tuple[int, ...]]:
    """Blocks ``S`` of free agents that a reflection maps to a configuration with the same measurements.

    A reflection keeps every range and changes (generically) every bearing and relative position it
    touches.  So ``S`` can be mirrored at equal cost when every edge at an agent of ``S`` measures
    ranges only, both ways, and the agents outside ``S`` that ``S`` is tied to are at most two (the
    line through them is the mirror; the anchors count as one rigid body): an agent with two range
    edges, or a cluster hanging from two agents.  These are the components of the graph without a
    pair ``{u, v}`` that contain no anchor and only such agents.  In a range-only network the
    stress test (:func:`globally_rigid_with_anchors`) covers them; this test is for mixed ones."""
    import networkx as nx

    n = scenario.n
    e = scenario.directed_edges
    anchors = set(scenario.anchors)
    range_only = np.ones(n, dtype=bool)
    for k, name in enumerate(scenario.models):
        if name != "range":
            range_only[e[k]] = False
    range_only[list(anchors)] = False
    if not range_only.any():
        return []
    g = nx.Graph()
    g.add_nodes_from(range(n))
    g.add_edges_from(scenario.edges)
    g.add_edges_from((a, b) for a in anchors for b in anchors if a < b)
    near = set(np.flatnonzero(range_only).tolist())
    near |= {j for i in list(near) for j in scenario.neighbors[i]}
    found: set[tuple[int, ...]] = set()
    for u in sorted(near):
        h = g.copy()
        h.remove_node(u)
        for v in [None, *nx.articulation_points(h)]:
            hv = h if v is None else h.subgraph([k for k in h if k != v])
            for comp in nx.connected_components(hv):
                if comp & anchors or not all(range_only[k] for k in comp):
                    continue
                found.add(tuple(sorted(comp)))
    # the minimal blocks: a block that contains another is the same ambiguity, larger
    blocks = sorted(found, key=len)
    return [b for k, b in enumerate(blocks) if not any(set(a) < set(b) for a in blocks[:k])]


def check(scenario: Scenario, seed: int = 0) -> WellPosed:
    """Identifiability for every scenario; global rigidity for range-only ones (2-D); for mixed ones the
    blocks that can be mirrored at equal cost (:func:`flippable_blocks`, 2-D)."""
    if scenario.n > MAX_AGENTS:
        return WellPosed(True, None, checked=False)
    ident = identifiable(scenario, seed)
    rigid = None
    flips: list[tuple[int, ...]] = []
    if set(scenario.models) == {"range"} and scenario.d == 2:
        rigid = globally_rigid_with_anchors(scenario, seed)
    elif scenario.d == 2 and "range" in scenario.models:
        flips = flippable_blocks(scenario)
    return WellPosed(ident, rigid, checked=True, flips=tuple(flips))
