"""Scenarios: graph, weights, variable sets, truth, anchors, noise, prior, step sizes.

A :class:`Scenario` is immutable and validated on construction; every error is a
:class:`ScenarioError` whose message names the offending key.  The YAML schema
(documented in the README, "Scenario files") is read by :func:`load_scenario`
and written by :func:`save_scenario`; the ROS nodes read the same files.

Conventions (DESIGN.md §1): agents ``0..n-1``; ``N_i`` includes ``i``;
variables ``X_i = N_i`` unless overridden; shared set ``S_ij = X_i ∩ X_j``;
noise ``R_ij`` is the *covariance* of agent i's measurement of j.
"""

from __future__ import annotations

import math
from collections.abc import Mapping, Sequence
from dataclasses import dataclass, field
from functools import cached_property
from pathlib import Path
from typing import Any

import networkx as nx
import numpy as np
import scipy.sparse as sp
import yaml

from . import graphs, limits, yamlio
from .gaussian import information_from_covariance
from .graphs import Edges, GraphError
from .step_size import StepSize
from .weights import WeightsError, adjacency, check_doubly_stochastic, metropolis_hastings, sinkhorn

FORMAT_VERSION = 1


class ScenarioError(ValueError):
    """An invalid scenario; the message names the key or property at fault."""


@dataclass(frozen=True)
class Prior:
    """Initial beliefs: weak ``information * I`` at mean 0 for every variable, and a
    strong ``anchor_information * I`` at the known position for an anchor's own
    variable, held by the anchor agent (DESIGN.md §3, "Prior")."""

    information: float = 1e-2
    anchor_information: float = 1e6

    def __post_init__(self) -> None:
        for key, bounds in (("information", limits.PRIOR_INFORMATION),
                            ("anchor_information", limits.ANCHOR_INFORMATION)):
            v = getattr(self, key)
            if isinstance(v, bool) or not isinstance(v, (int, float)):
                raise ScenarioError(f"prior.{key} must be a number, got {v!r}")
            try:
                limits.check_range(v, bounds, f"prior.{key}")
            except limits.LimitError as exc:
                raise ScenarioError(str(exc)) from None


@dataclass(frozen=True, eq=False)
class Scenario:
    n: int
    edges: Edges
    positions: np.ndarray
    anchors: tuple[int, ...] = (0,)
    noise_cov: np.ndarray | None = None  # (E_directed, d, d), aligned with directed_edges
    weights: sp.csr_matrix | np.ndarray | None = None  # (n, n), kept sparse; default Metropolis–Hastings
    prior: Prior = field(default_factory=Prior)
    step_size: StepSize = field(default_factory=StepSize)
    variables: tuple[tuple[int, ...], ...] | None = None  # X_i; default N_i
    name: str = "scenario"
    weights_method: str = "metropolis"

    def __post_init__(self) -> None:
        set_ = object.__setattr__
        n = self.n
        check_agent_count(n)
        if len(self.edges) > limits.MAX_EDGES:
            raise ScenarioError(f"edges: {len(self.edges):,} edges; at most {limits.MAX_EDGES:,} are accepted")
        try:
            edges = graphs.normalize_edges(n, self.edges)
        except GraphError as exc:
            raise ScenarioError(f"edges: {exc}") from None
        set_(self, "edges", edges)
        if not graphs.is_connected(n, edges):
            comps = _components(n, edges)
            raise ScenarioError(
                f"edges: the communication graph is disconnected ({len(comps)} components, "
                f"e.g. {sorted(comps[1])[:8]} is cut off from agent {min(comps[0])})"
            )
        pos = np.asarray(self.positions, dtype=float)
        if pos.ndim != 2 or pos.shape[0] != n or pos.shape[1] < 1:
            raise ScenarioError(f"positions must be {n} rows of equal dimension, got shape {pos.shape}")
        if not np.all(np.isfinite(pos)):
            raise ScenarioError("positions must be finite")
        if np.max(np.abs(pos)) > limits.MAX_COORDINATE:
            k = int(np.argmax(np.max(np.abs(pos), axis=1)))
            raise ScenarioError(f"positions[{k}]: coordinates must lie within ±{limits.MAX_COORDINATE:g}, "
                                f"got {pos[k].tolist()}")
        set_(self, "positions", pos)
        d = self.d
        anchors = tuple(int(a) for a in self.anchors)
        if not anchors:
            raise ScenarioError("anchors: at least one anchor is needed (relative measurements fix no origin)")
        for a in anchors:
            if not 0 <= a < n:
                raise ScenarioError(f"anchors: unknown anchor id {a} (agents are 0..{n - 1})")
        if len(set(anchors)) != len(anchors):
            raise ScenarioError(f"anchors: repeated anchor ids {list(anchors)}")
        set_(self, "anchors", anchors)
        # noise
        e_dir = len(self.directed_edges)
        if self.noise_cov is None:
            set_(self, "noise_cov", np.broadcast_to(np.eye(d), (e_dir, d, d)).copy())
        cov = np.asarray(self.noise_cov, dtype=float)
        if cov.shape != (e_dir, d, d):
            raise ScenarioError(f"noise: need one {d}x{d} covariance per directed edge, got shape {cov.shape}")
        for k, (i, j) in enumerate(self.directed_edges):
            _check_covariance(cov[k], f"noise for measurement {i}->{j}")
        set_(self, "noise_cov", cov)
        # weights
        if self.weights is None:
            set_(self, "weights", metropolis_hastings(n, edges))
        try:
            check_doubly_stochastic(self.weights, n, edges)
        except WeightsError as exc:
            raise ScenarioError(f"weights: {exc}") from None
        set_(self, "weights", sp.csr_matrix(self.weights, dtype=float))
        # variable sets and the marginal-consensus assumption
        nb = self.closed_neighborhoods
        if self.variables is None:
            set_(self, "variables", nb)
        else:
            if len(self.variables) != n:
                raise ScenarioError(f"variables: need one list per agent ({n}), got {len(self.variables)}")
            xs = []
            for i, xi in enumerate(self.variables):
                s = tuple(sorted({int(v) for v in xi}))
                if any(not 0 <= v < n for v in s):
                    raise ScenarioError(f"variables: agent {i} lists an unknown variable in {list(xi)}")
                missing = set(nb[i]) - set(s)
                if missing:
                    raise ScenarioError(
                        f"variables: agent {i} must hold its own and its neighbours' positions; "
                        f"missing {sorted(missing)}"
                    )
                xs.append(s)
            set_(self, "variables", tuple(xs))
        state = sum((len(x) * d) ** 2 for x in self.variables)
        if state > limits.MAX_STATE_FLOATS:
            raise ScenarioError(
                f"variables: the agents' information matrices would hold {state:,} floats together; "
                f"at most {limits.MAX_STATE_FLOATS:,} are accepted (fewer agents or a sparser graph)")
        check_marginal_consensus(n, edges, self.variables)
        if not isinstance(self.prior, Prior):
            raise ScenarioError("prior must be a Prior")
        if not isinstance(self.step_size, StepSize):
            raise ScenarioError("step_size must be a StepSize")

    # ---- derived structure -------------------------------------------------
    @property
    def d(self) -> int:
        return int(np.asarray(self.positions).shape[1])

    @cached_property
    def neighbors(self) -> tuple[tuple[int, ...], ...]:
        """Neighbours of each agent, excluding itself."""
        return tuple(tuple(x) for x in graphs.neighbors(self.n, self.edges))

    @cached_property
    def closed_neighborhoods(self) -> tuple[tuple[int, ...], ...]:
        """``N_i`` (including ``i``), sorted."""
        return tuple(tuple(sorted((i, *nb))) for i, nb in enumerate(self.neighbors))

    @cached_property
    def directed_edges(self) -> np.ndarray:
        """``(E, 2)`` array of (observer, target) pairs, sorted; one measurement each per step."""
        pairs = sorted((i, j) for i, nb in enumerate(self.neighbors) for j in nb)
        return np.asarray(pairs, dtype=np.int64).reshape(-1, 2)

    @cached_property
    def edge_index(self) -> dict[tuple[int, int], int]:
        return {(int(i), int(j)): k for k, (i, j) in enumerate(self.directed_edges)}

    @cached_property
    def noise_information(self) -> np.ndarray:
        """``W_ij = R_ij^-1`` per directed edge — the one place covariance becomes information."""
        return np.stack([information_from_covariance(r) for r in self.noise_cov])

    def shared(self, i: int, j: int) -> tuple[int, ...]:
        """``S_ij = X_i ∩ X_j`` (sorted)."""
        return tuple(sorted(set(self.variables[i]) & set(self.variables[j])))

    def alpha(self, t: int) -> float:
        return self.step_size.alpha(t)

    @property
    def anchor_positions(self) -> np.ndarray:
        return self.positions[list(self.anchors)]

    def with_step_size(self, step_size: StepSize) -> Scenario:
        return _replace(self, step_size=step_size)

    # ---- YAML ----------------------------------------------------------------
    def to_dict(self) -> dict[str, Any]:
        d = self.d
        default = self.noise_cov[0] if len(self.noise_cov) else np.eye(d)
        out: dict[str, Any] = {
            "dmsmd_scenario": FORMAT_VERSION,
            "name": self.name,
            "agents": self.n,
            "dimension": d,
            "edges": [list(e) for e in self.edges],
            "positions": self.positions.tolist(),
            "anchors": list(self.anchors),
            "noise": {"default": _cov_to_yaml(default)},
            "prior": {"information": self.prior.information, "anchor_information": self.prior.anchor_information},
            "step_size": self.step_size.to_dict(),
        }
        overrides = {
            f"{i}->{j}": _cov_to_yaml(self.noise_cov[k])
            for k, (i, j) in enumerate(self.directed_edges)
            if not np.array_equal(self.noise_cov[k], default)
        }
        if overrides:
            out["noise"]["edges"] = overrides
        if self.weights_method == "explicit":
            out["weights"] = self.weights.toarray().tolist()
        else:
            out["weights"] = self.weights_method
        if self.variables != self.closed_neighborhoods:
            out["variables"] = {i: list(x) for i, x in enumerate(self.variables)}
        return out


def _replace(s: Scenario, **changes: Any) -> Scenario:
    kw = dict(
        n=s.n, edges=s.edges, positions=s.positions, anchors=s.anchors, noise_cov=s.noise_cov,
        weights=s.weights, prior=s.prior, step_size=s.step_size, variables=s.variables,
        name=s.name, weights_method=s.weights_method,
    )
    kw.update(changes)
    return Scenario(**kw)


def _components(n: int, edges: Edges) -> list[set[int]]:
    g = nx.Graph()
    g.add_nodes_from(range(n))
    g.add_edges_from(edges)
    return sorted((set(c) for c in nx.connected_components(g)), key=min)


def _check_covariance(r: np.ndarray, what: str) -> None:
    problem = limits.covariance_problem(r)
    if problem is not None:
        raise ScenarioError(f"{what}: {problem}")


def check_agent_count(n: Any, key: str = "agents") -> int:
    """``n`` is an integer in ``2 .. MAX_AGENTS`` (checked before anything is allocated)."""
    if isinstance(n, bool) or not isinstance(n, (int, np.integer)):
        raise ScenarioError(f"{key} must be an integer, got {n!r}")
    if not 2 <= n <= limits.MAX_AGENTS:
        raise ScenarioError(f"{key} must lie in 2..{limits.MAX_AGENTS:,}, got {n}")
    return int(n)


def check_marginal_consensus(n: int, edges: Edges, variables: Sequence[Sequence[int]]) -> None:
    """Paper Assumption "Marginal consensus": for every variable, the agents that
    hold it induce a connected subgraph.  Raises :class:`ScenarioError` otherwise."""
    g = nx.Graph()
    g.add_nodes_from(range(n))
    g.add_edges_from(edges)
    holders: dict[int, list[int]] = {}
    for i, xi in enumerate(variables):
        for v in xi:
            holders.setdefault(int(v), []).append(i)
    for v, hs in sorted(holders.items()):
        sub = g.subgraph(hs)
        if not nx.is_connected(sub):
            parts = [sorted(c) for c in nx.connected_components(sub)]
            raise ScenarioError(
                f"variables: marginal-consensus assumption violated for variable {v}: "
                f"its holders {sorted(hs)} split into disconnected groups {parts}"
            )


# ---------------------------------------------------------------------------
# builders


def _circle_layout(n: int, spacing: float) -> np.ndarray:
    radius = spacing / (2 * math.sin(math.pi / n)) if n > 2 else spacing
    th = 2 * math.pi * np.arange(n) / n
    return np.stack([radius * (1 - np.cos(th)), radius * np.sin(th)], axis=1)


def make_scenario(
    graph: str = "ring",
    n: int = 8,
    *,
    noise: float = 1.0,
    seed: int = 0,
    mean_degree: float = 6.0,
    spacing: float = 10.0,
    prior: Prior | None = None,
    step_size: StepSize | None = None,
    anchor: int = 0,
    name: str | None = None,
) -> Scenario:
    """A scenario from a graph name (see :func:`dmsmd_ros.core.graphs.build`).

    Positions: on a circle (neighbour spacing ``spacing``) for line/ring/circulant/
    complete/benchmark graphs, on a lattice for ``grid``, the generating points
    for ``geometric`` (scaled so the connection radius is ``spacing``); then
    translated so that the anchor sits at the origin.  Noise ``R_ij = noise * I``.
    """
    check_agent_count(n)
    bound = graphs.edge_count_bound(graph, n, mean_degree)
    if bound > limits.MAX_EDGES:
        raise ScenarioError(f"graph: a {graph} graph of {n:,} agents has about {bound:,} edges; "
                            f"at most {limits.MAX_EDGES:,} are accepted")
    try:
        edges, pts = graphs.build(graph, n, seed=seed, mean_degree=mean_degree)
    except GraphError as exc:
        raise ScenarioError(f"graph: {exc}") from None
    if pts is not None:
        radius_unit = math.sqrt(mean_degree / (n * math.pi))
        pos = pts * (spacing / radius_unit)
    elif graph == "grid":
        cols = math.ceil(math.sqrt(n))
        pos = np.array([[spacing * (k % cols), spacing * (k // cols)] for k in range(n)], dtype=float)
    else:
        pos = _circle_layout(n, spacing)
    if not 0 <= anchor < n:
        raise ScenarioError(f"anchors: unknown anchor id {anchor} (agents are 0..{n - 1})")
    pos = pos - pos[anchor]
    if not (math.isfinite(noise) and noise > 0):
        raise ScenarioError(f"noise must be a positive number, got {noise}")
    _check_covariance(noise * np.eye(2), f"noise {noise:g}")
    e_dir = 2 * len(edges)
    return Scenario(
        n=n,
        edges=edges,
        positions=pos,
        anchors=(anchor,),
        noise_cov=np.broadcast_to(noise * np.eye(2), (e_dir, 2, 2)).copy(),
        prior=prior or Prior(),
        step_size=step_size or StepSize(),
        name=name or f"{graph}{n}",
    )


# ---------------------------------------------------------------------------
# YAML

_TOP_KEYS = {
    "dmsmd_scenario", "name", "agents", "dimension", "edges", "positions", "anchors",
    "noise", "weights", "prior", "step_size", "variables", "graph",
}
_GRAPH_KEYS = {"kind", "seed", "mean_degree", "spacing"}
_NOISE_KEYS = {"default", "edges"}
_PRIOR_KEYS = {"information", "anchor_information"}
_STEP_KEYS = {"kind", "a", "t0", "kappa"}


def _check_keys(mapping: Mapping[str, Any], allowed: set[str], where: str) -> None:
    if not isinstance(mapping, Mapping):
        raise ScenarioError(f"{where or 'scenario'} must be a mapping, got {type(mapping).__name__}")
    unknown = sorted(set(map(str, mapping)) - allowed)
    if unknown:
        prefix = f"{where}." if where else ""
        raise ScenarioError(f"unknown key {prefix}{unknown[0]} (allowed: {', '.join(sorted(allowed))})")


def _number(value: Any, key: str, *, positive: bool = False) -> float:
    if isinstance(value, bool) or not isinstance(value, (int, float)):
        raise ScenarioError(f"{key} must be a number, got {value!r}")
    v = float(value)
    if not math.isfinite(v) or (positive and v <= 0):
        raise ScenarioError(f"{key} must be a {'positive ' if positive else ''}finite number, got {value!r}")
    return v


def _int(value: Any, key: str) -> int:
    if isinstance(value, bool) or not isinstance(value, int):
        raise ScenarioError(f"{key} must be an integer, got {value!r}")
    return int(value)


def _cov_to_yaml(r: np.ndarray) -> float | list[list[float]]:
    if np.allclose(r, r[0, 0] * np.eye(len(r)), rtol=0, atol=0):
        return float(r[0, 0])
    return r.tolist()


def _cov_from_yaml(value: Any, d: int, key: str) -> np.ndarray:
    if isinstance(value, (int, float)) and not isinstance(value, bool):
        r = _number(value, key, positive=True) * np.eye(d)
        _check_covariance(r, key)
        return r
    if not isinstance(value, list) or len(value) != d:
        raise ScenarioError(f"{key} must be a number or a {d}x{d} matrix, got {value!r:.80}")
    try:
        r = np.asarray(value, dtype=float)
    except (TypeError, ValueError):
        raise ScenarioError(f"{key} must be a number or a {d}x{d} matrix, got {value!r}") from None
    if r.shape != (d, d):
        raise ScenarioError(f"{key} must be a number or a {d}x{d} matrix, got shape {r.shape}")
    _check_covariance(r, key)
    return r


def scenario_from_dict(data: Any) -> Scenario:
    """Build and validate a scenario from the YAML schema (README, "Scenario files")."""
    _check_keys(data, _TOP_KEYS, "")
    version = data.get("dmsmd_scenario", FORMAT_VERSION)
    if version != FORMAT_VERSION:
        raise ScenarioError(f"dmsmd_scenario: unsupported format version {version!r} (this is {FORMAT_VERSION})")
    name = str(data.get("name", "scenario"))
    prior_d = data.get("prior", {}) or {}
    _check_keys(prior_d, _PRIOR_KEYS, "prior")
    prior = Prior(**{k: _number(v, f"prior.{k}", positive=True) for k, v in prior_d.items()})
    step_d = data.get("step_size", {}) or {}
    _check_keys(step_d, _STEP_KEYS, "step_size")
    try:
        step = StepSize(**{k: (v if k == "kind" else _number(v, f"step_size.{k}")) for k, v in step_d.items()})
    except ValueError as exc:
        raise ScenarioError(str(exc)) from None
    noise_d = data.get("noise", {"default": 1.0})
    if isinstance(noise_d, (int, float)) and not isinstance(noise_d, bool):
        noise_d = {"default": noise_d}
    _check_keys(noise_d, _NOISE_KEYS, "noise")

    if "graph" in data:
        g = data["graph"]
        _check_keys(g, _GRAPH_KEYS, "graph")
        for k in ("edges", "positions"):
            if k in data:
                raise ScenarioError(f"{k}: give either graph or explicit edges/positions, not both")
        if "kind" not in g:
            raise ScenarioError("graph.kind is required")
        if "agents" not in data:
            raise ScenarioError("agents is required")
        check_agent_count(data["agents"])
        anchors = data.get("anchors", [0])
        if not isinstance(anchors, list) or len(anchors) != 1:
            raise ScenarioError("anchors: a generated graph takes exactly one anchor, e.g. [0]")
        base = make_scenario(
            str(g["kind"]),
            _int(data["agents"], "agents"),
            seed=_int(g.get("seed", 0), "graph.seed"),
            mean_degree=_number(g.get("mean_degree", 6.0), "graph.mean_degree", positive=True),
            spacing=_number(g.get("spacing", 10.0), "graph.spacing", positive=True),
            anchor=_int(anchors[0], "anchors[0]"),
            name=name,
        )
        n, edges, positions, anchors_t = base.n, base.edges, base.positions, base.anchors
    else:
        for k in ("agents", "edges", "positions"):
            if k not in data:
                raise ScenarioError(f"{k} is required (or give graph: {{kind: ...}})")
        n = check_agent_count(data["agents"])
        edges_raw = data["edges"]
        if not isinstance(edges_raw, list):
            raise ScenarioError("edges must be a list of [i, j] pairs")
        if len(edges_raw) > limits.MAX_EDGES:
            raise ScenarioError(f"edges: {len(edges_raw):,} edges; at most {limits.MAX_EDGES:,} are accepted")
        if not isinstance(data["positions"], list) or len(data["positions"]) != n:
            got = len(data["positions"]) if isinstance(data["positions"], list) else type(data["positions"]).__name__
            raise ScenarioError(f"positions must be a list of {n} coordinate rows (one per agent), got {got}")
        for k, e in enumerate(edges_raw):
            ok = isinstance(e, list) and len(e) == 2
            if not (ok and all(isinstance(x, int) and not isinstance(x, bool) for x in e)):
                raise ScenarioError(f"edges[{k}] must be a pair of agent ids, got {e!r}")
        edges = tuple(tuple(e) for e in edges_raw)
        try:
            positions = np.asarray(data["positions"], dtype=float)
        except (TypeError, ValueError):
            raise ScenarioError("positions must be a list of numeric coordinate lists") from None
        anchors_raw = data.get("anchors", [0])
        if not isinstance(anchors_raw, list):
            raise ScenarioError("anchors must be a list of agent ids")
        anchors_t = tuple(_int(a, "anchors[]") for a in anchors_raw)
    d = int(np.asarray(positions).shape[1]) if np.asarray(positions).ndim == 2 else 2
    if "dimension" in data and _int(data["dimension"], "dimension") != d:
        raise ScenarioError(f"dimension: says {data['dimension']} but positions have dimension {d}")
    try:
        undirected = graphs.normalize_edges(n, edges)
    except GraphError as exc:
        raise ScenarioError(f"edges: {exc}") from None
    nb_pairs = sorted({(i, j) for i, j in undirected} | {(j, i) for i, j in undirected})
    default = _cov_from_yaml(noise_d.get("default", 1.0), d, "noise.default")
    cov = np.broadcast_to(default, (len(nb_pairs), d, d)).copy()
    index = {p: k for k, p in enumerate(nb_pairs)}
    for key, val in (noise_d.get("edges") or {}).items():
        try:
            a_s, b_s = str(key).split("->")
            pair = (int(a_s), int(b_s))
        except ValueError:
            raise ScenarioError(f"noise.edges key {key!r} must look like 'i->j'") from None
        if pair not in index:
            raise ScenarioError(f"noise.edges.{key}: {pair[0]} and {pair[1]} are not neighbours")
        cov[index[pair]] = _cov_from_yaml(val, d, f"noise.edges.{key}")
    weights_spec = data.get("weights", "metropolis")
    weights_method = "explicit"
    try:
        norm_edges = graphs.normalize_edges(n, edges)
    except GraphError as exc:
        raise ScenarioError(f"edges: {exc}") from None
    if isinstance(weights_spec, str):
        if weights_spec == "metropolis":
            weights, weights_method = None, "metropolis"
        elif weights_spec == "sinkhorn":
            try:
                weights = sinkhorn(adjacency(n, norm_edges))
            except WeightsError as exc:
                raise ScenarioError(f"weights: {exc}") from None
            weights_method = "sinkhorn"
        else:
            raise ScenarioError(f"weights must be 'metropolis', 'sinkhorn' or an {n}x{n} matrix, got {weights_spec!r}")
    else:
        if not isinstance(weights_spec, list) or len(weights_spec) != n:
            raise ScenarioError(f"weights must be 'metropolis', 'sinkhorn' or an {n}x{n} matrix")
        try:
            weights = np.asarray(weights_spec, dtype=float)
        except (TypeError, ValueError):
            raise ScenarioError(f"weights must be 'metropolis', 'sinkhorn' or an {n}x{n} matrix") from None
    variables = None
    if "variables" in data:
        vd = data["variables"]
        if not isinstance(vd, Mapping):
            raise ScenarioError("variables must map agent id -> list of variable ids")
        xs = [list(nb) for nb in _closed(n, norm_edges)]
        for key, val in vd.items():
            i = _int(key, "variables key") if not isinstance(key, str) else _parse_int(key, "variables key")
            if not 0 <= i < n:
                raise ScenarioError(f"variables.{key}: unknown agent id")
            if not isinstance(val, list):
                raise ScenarioError(f"variables.{key} must be a list of variable ids")
            xs[i] = [_int(v, f"variables.{key}[]") for v in val]
        variables = tuple(tuple(x) for x in xs)
    return Scenario(
        n=n,
        edges=edges,
        positions=positions,
        anchors=anchors_t,
        noise_cov=cov,
        weights=weights,
        prior=prior,
        step_size=step,
        variables=variables,
        name=name,
        weights_method=weights_method,
    )


def _parse_int(s: str, key: str) -> int:
    try:
        return int(s)
    except ValueError:
        raise ScenarioError(f"{key} {s!r} is not an integer") from None


def _closed(n: int, edges: Edges) -> list[list[int]]:
    return [sorted((i, *nb)) for i, nb in enumerate(graphs.neighbors(n, edges))]


def load_scenario(path: str | Path) -> Scenario:
    """Read and validate a scenario YAML file."""
    p = Path(path)
    try:
        data = yamlio.load_file(p, f"scenario file {str(p)!r}")
    except yamlio.YamlError as exc:
        raise ScenarioError(str(exc)) from None
    if data is None:
        raise ScenarioError(f"scenario file {str(p)!r} is empty")
    return scenario_from_dict(data)


def scenario_from_yaml(text: str | bytes, what: str = "scenario") -> Scenario:
    """A scenario from YAML text (a recording's attachment), through the same guarded loader."""
    try:
        data = yamlio.loads(text, what)
    except yamlio.YamlError as exc:
        raise ScenarioError(str(exc)) from None
    if data is None:
        raise ScenarioError(f"{what} is empty")
    return scenario_from_dict(data)


def dump_scenario(s: Scenario) -> str:
    return yaml.safe_dump(s.to_dict(), sort_keys=False, default_flow_style=None)


def save_scenario(s: Scenario, path: str | Path) -> None:
    Path(path).write_text(dump_scenario(s))
