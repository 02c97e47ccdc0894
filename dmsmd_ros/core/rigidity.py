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

    @property
    def ok(self) -> bool:
        return not self.checked or (self.identifiable and self.globally_rigid is not False)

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


def check(scenario: Scenario, seed: int = 0) -> WellPosed:
    """Identifiability for every scenario; global rigidity for range-only ones (2-D)."""
    if scenario.n > MAX_AGENTS:
        return WellPosed(True, None, checked=False)
    ident = identifiable(scenario, seed)
    rigid = None
    if set(scenario.models) == {"range"} and scenario.d == 2:
        rigid = globally_rigid_with_anchors(scenario, seed)
    return WellPosed(ident, rigid, checked=True)
