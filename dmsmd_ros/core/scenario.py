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

import json
import math
from collections import Counter
from collections.abc import Mapping, Sequence
from dataclasses import dataclass, field
from functools import cached_property
from pathlib import Path
from typing import Any

import networkx as nx
import numpy as np
import scipy.sparse as sp
import yaml

from . import graphs, likelihoods, limits, pooling, yamlio
from .gaussian import information_from_covariance
from .graphs import Edges, GraphError
from .gvi import GviOptions
from .pooling import PoolingOptions
from .step_size import StepSize
from .weights import WeightsError, adjacency, check_doubly_stochastic, fastest_mixing, metropolis_hastings, sinkhorn

FORMAT_VERSION = 1


class ScenarioError(ValueError):
    """An invalid scenario; the message names the key or property at fault."""


PRIOR_MEANS = ("auto", "zero", "centroid", "multilateration")


def default_prior_mean(models: Sequence[str]) -> str:
    """The prior mean chosen from the measurements (``prior.mean: auto``, the default): ``zero``
    for relative positions (closed form, indifferent to the start), else ``multilateration``
    (:mod:`.initialization`: from the ranges where edges measure them, by triangulation for
    bearing-only networks)."""
    names = set(models)
    if names <= {"relative"}:
        return "zero"
    return "multilateration"


@dataclass(frozen=True)
class Prior:
    """Initial beliefs: weak ``information * I`` at ``mean`` for every variable, and a
    strong ``anchor_information * I`` at the known position for an anchor's own
    variable, held by the anchor agent (DESIGN.md §3, "Prior").

    ``mean``: ``"auto"`` (the default: chosen from the measurement models by
    :func:`default_prior_mean`), ``"zero"`` (the origin), ``"centroid"`` (the anchors' centroid,
    which every agent knows), ``"multilateration"`` (a distributed initialization from the first
    measurements, :mod:`dmsmd_ros.core.initialization`) or a point.

    ``points`` ``(n, d)`` and ``point_information`` ``(n,)``: a measurement-derived mean resolved
    per variable (:func:`dmsmd_ros.core.initialization.resolve`; never written to YAML)."""

    information: float = 1e-2
    anchor_information: float = 1e6
    mean: str | tuple[float, ...] = "auto"
    points: np.ndarray | None = field(default=None, compare=False, repr=False)
    point_information: np.ndarray | None = field(default=None, compare=False, repr=False)

    def to_dict(self) -> dict[str, Any]:
        out: dict[str, Any] = {"information": self.information, "anchor_information": self.anchor_information}
        if self.mean != "auto":
            out["mean"] = self.mean if isinstance(self.mean, str) else list(self.mean)
        return out

    def kind(self, models: Sequence[str]) -> str:
        """``zero``, ``centroid``, ``multilateration`` or ``point`` (``auto`` resolved from ``models``)."""
        if not isinstance(self.mean, str):
            return "point"
        return default_prior_mean(models) if self.mean == "auto" else self.mean

    def mean_point(self, anchor_positions: np.ndarray, kind: str | None = None) -> np.ndarray:
        """The prior mean of a non-anchor variable (one point for all; not for ``multilateration``)."""
        d = anchor_positions.shape[1]
        kind = kind or (self.mean if isinstance(self.mean, str) else "point")
        if kind in ("zero", "auto"):
            return np.zeros(d)
        if kind == "centroid":
            return anchor_positions.mean(axis=0)
        if kind == "multilateration":
            raise ScenarioError("prior.mean 'multilateration' is computed from the first measurements "
                                "(dmsmd_ros.core.initialization.resolve); this path has not resolved it")
        if len(self.mean) != d:
            raise ScenarioError(f"prior.mean must have {d} coordinates, got {list(self.mean)}")
        return np.asarray(self.mean, dtype=float)

    def __post_init__(self) -> None:
        if isinstance(self.mean, str):
            if self.mean not in PRIOR_MEANS:
                raise ScenarioError(f"prior.mean must be one of {', '.join(PRIOR_MEANS)} or a point, got {self.mean!r}")
        else:
            m = tuple(self.mean)
            if not m or any(isinstance(x, bool) or not isinstance(x, (int, float)) or not math.isfinite(x)
                            or abs(x) > limits.MAX_COORDINATE for x in m):
                raise ScenarioError(f"prior.mean must be one of {', '.join(PRIOR_MEANS)} or a point within the limits, "
                                  f"got {m!r}")
            object.__setattr__(self, "mean", tuple(float(x) for x in m))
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
    noise_cov: np.ndarray | None = None  # (E_directed, M, M), aligned with directed_edges (see models)
    weights: sp.csr_matrix | np.ndarray | None = None  # (n, n), kept sparse; default Metropolis–Hastings
    prior: Prior = field(default_factory=Prior)
    step_size: StepSize = field(default_factory=StepSize)
    variables: tuple[tuple[int, ...], ...] | None = None  # X_i; default N_i
    name: str = "scenario"
    weights_method: str = "metropolis"
    #: the measurement model of each directed edge (names of :mod:`.likelihoods`; None: all relative).
    #: ``noise_cov[k]`` is ``M x M`` with ``M`` the largest measurement dimension of the models
    #: present; edge k's covariance is its top-left ``m_k x m_k`` block (the rest is identity).
    models: tuple[str, ...] | None = None
    gvi: GviOptions = field(default_factory=GviOptions)
    #: options of the pooling algorithms (full, marginal): reading, likelihood scale, rounds
    pooling: PoolingOptions = field(default_factory=PoolingOptions)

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
        # measurement models and noise
        e_dir = len(self.directed_edges)
        if self.models is None:
            set_(self, "models", ("relative",) * e_dir)
        models = tuple(str(m) for m in self.models)
        if len(models) != e_dir:
            raise ScenarioError(f"measurement: need one model per directed edge ({e_dir}), got {len(models)}")
        for name in sorted(set(models)):
            try:
                likelihoods.get(name).z_dim(d)
            except (likelihoods.ModelError, ValueError) as exc:
                raise ScenarioError(f"measurement.model: {exc}") from None
        set_(self, "models", models)
        width = max(likelihoods.get(m).z_dim(d) for m in set(models)) if models else d
        if self.noise_cov is None:
            set_(self, "noise_cov", np.broadcast_to(np.eye(width), (e_dir, width, width)).copy())
        cov = np.asarray(self.noise_cov, dtype=float)
        if cov.shape != (e_dir, width, width):
            raise ScenarioError(f"noise: need one {width}x{width} covariance per directed edge, got shape {cov.shape}")
        dims = self.edge_z_dims
        flat = np.concatenate([cov.reshape(e_dir, -1), dims[:, None]], axis=1) if e_dir else np.zeros((0, 1))
        _, first = np.unique(flat, axis=0, return_index=True)  # each distinct covariance is checked once
        for k in sorted(first.tolist()):
            i, j = self.directed_edges[k]
            _check_covariance(cov[k, : dims[k], : dims[k]], f"noise for measurement {i}->{j} ({models[k]})")
        set_(self, "noise_cov", cov)
        self._check_anchors()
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
        if not isinstance(self.pooling, PoolingOptions):
            raise ScenarioError("estimation must be PoolingOptions")
        if self.pooling.covariance == "causal" and not self.linear:
            raise ScenarioError("estimation.covariance: causal needs relative-position measurements (the causal "
                                "reference is a closed-form posterior)")

    def _check_anchors(self) -> None:
        """Enough anchors for every model present (range-only 2-D needs 3 non-collinear ones)."""
        need = max((likelihoods.get(m) for m in set(self.models)), key=lambda m: m.min_anchors)
        if len(self.anchors) < need.min_anchors:
            raise ScenarioError(f"anchors: {len(self.anchors)} anchor(s) for {need.name} measurements; "
                                f"{need.anchor_reason}")
        if need.min_anchors >= 3 and all(m == need.name for m in self.models):
            spread = self.anchor_positions - self.anchor_positions.mean(axis=0)
            if np.linalg.matrix_rank(spread, tol=1e-6 * max(1.0, float(np.abs(spread).max()))) < self.d:
                raise ScenarioError(f"anchors: the anchors {list(self.anchors)} are collinear; {need.anchor_reason}")

    # ---- derived structure -------------------------------------------------
    @property
    def d(self) -> int:
        return int(np.asarray(self.positions).shape[1])

    @property
    def z_width(self) -> int:
        """``M``: the largest measurement dimension of the scenario's models (the last axis of a step)."""
        return int(np.asarray(self.noise_cov).shape[1])

    @property
    def linear(self) -> bool:
        """Every measurement is linear (relative positions): the closed-form updates apply."""
        return all(likelihoods.get(m).linear for m in set(self.models))

    @property
    def edge_models(self) -> tuple[str, ...]:
        return self.models

    @cached_property
    def edge_z_dims(self) -> np.ndarray:
        """``m_k`` of each directed edge."""
        dims = {m: likelihoods.get(m).z_dim(self.d) for m in set(self.models)}
        return np.array([dims[m] for m in self.models], dtype=np.int64)

    @cached_property
    def model_groups(self) -> list[tuple[likelihoods.PairModel, np.ndarray]]:
        """``(model, directed-edge indices)`` for each model present, in the registry's order."""
        names = np.asarray(self.models)
        return [(model, np.flatnonzero(names == name)) for name, model in likelihoods.MODELS.items()
                if np.any(names == name)]

    @cached_property
    def measured_by(self) -> tuple[tuple[tuple[int, int, int, np.ndarray, str], ...], ...]:
        """Per agent, its directed edges as ``(k, target, m_k, R_k, model)`` in edge order (``R_k`` as
        :meth:`edge_noise` gives it): what one step of its measurements is made of."""
        e = self.directed_edges
        dims = self.edge_z_dims.tolist()
        rows: list[list[tuple[int, int, int, np.ndarray, str]]] = [[] for _ in range(self.n)]
        for k, (i, j) in enumerate(e.tolist()):
            rows[i].append((k, j, dims[k], self.edge_noise(k), self.models[k]))
        return tuple(tuple(r) for r in rows)

    def edge_noise(self, k: int) -> np.ndarray:
        """``R`` of directed edge ``k`` (``m_k x m_k``, a view)."""
        m = self.edge_z_dims[k]
        return self.noise_cov[k, :m, :m]

    @cached_property
    def noise_chol(self) -> np.ndarray:
        """Lower Cholesky factors of every (padded) noise covariance, ``(E, M, M)``."""
        return np.linalg.cholesky(self.noise_cov) if len(self.noise_cov) else self.noise_cov.copy()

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
        """``W_ij = R_ij^-1`` per directed edge (padded like ``noise_cov``) — the one place
        covariance becomes information."""
        if not len(self.noise_cov):
            return self.noise_cov.copy()
        _, first, inverse = np.unique(self.noise_cov.reshape(len(self.noise_cov), -1), axis=0, return_index=True,
                                      return_inverse=True)
        distinct = np.stack([information_from_covariance(self.noise_cov[k]) for k in first])
        return distinct[np.asarray(inverse).ravel()]

    @cached_property
    def holders(self) -> tuple[int, ...]:
        """Number of agents holding each variable (``deg_v + 1`` with the default variable sets)."""
        counts = Counter(v for xi in self.variables for v in xi)
        return tuple(counts[v] for v in range(self.n))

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

    def with_options(self, **changes: Any) -> Scenario:
        """The same scenario with other ``prior``, ``step_size``, ``gvi`` or ``pooling`` (validated again)."""
        unknown = set(changes) - {"prior", "step_size", "gvi", "pooling", "name"}
        if unknown:
            raise ValueError(f"cannot change {sorted(unknown)} of a scenario")
        return _replace(self, **changes)

    def with_weights(self, method: str, matrix: sp.spmatrix | None = None) -> Scenario:
        """The same scenario with the pooling weights of a named method (:func:`weight_matrix`), or
        ``matrix`` already computed by that method for this graph (validated again)."""
        w = matrix if matrix is not None else weight_matrix(method, self.n, self.edges)
        return _replace(self, weights=w if w is not None else metropolis_hastings(self.n, self.edges),
                        weights_method=method)

    # ---- YAML ----------------------------------------------------------------
    def to_dict(self) -> dict[str, Any]:
        d = self.d
        out: dict[str, Any] = {
            "dmsmd_scenario": FORMAT_VERSION,
            "name": self.name,
            "agents": self.n,
            "dimension": d,
            "edges": [list(e) for e in self.edges],
            "positions": self.positions.tolist(),
            "anchors": list(self.anchors),
            **self._measurement_yaml(),
            "prior": self.prior.to_dict(),
            "step_size": self.step_size.to_dict(),
        }
        if self.gvi != GviOptions():
            out["gvi"] = {"rule": self.gvi.rule, "hessian": self.gvi.hessian, "iterations": self.gvi.iterations}
        if self.pooling != PoolingOptions():
            out["estimation"] = {k: v for k, v in self.pooling.to_dict().items()
                                 if v != PoolingOptions().to_dict()[k]}
        if self.weights_method == "explicit":
            out["weights"] = self.weights.toarray().tolist()
        else:
            out["weights"] = self.weights_method
        if self.variables != self.closed_neighborhoods:
            out["variables"] = {i: list(x) for i, x in enumerate(self.variables)}
        return out

    def _measurement_yaml(self) -> dict[str, Any]:
        """``noise:`` (every edge relative, as before models existed) or ``measurement:``."""
        d = self.d
        if not len(self.models):
            return {"noise": {"default": 1.0}}
        specs = [(self.models[k], likelihoods.get(self.models[k]).noise_to_yaml(self.edge_noise(k)))
                 for k in range(len(self.models))]
        keys = [json.dumps(spec, sort_keys=True) for spec in specs]
        default = specs[keys.index(Counter(keys).most_common(1)[0][0])]  # the most common is the default
        overrides = {f"{i}->{j}": spec for (i, j), spec in zip(self.directed_edges.tolist(), specs, strict=True)
                     if spec != default}
        if set(self.models) == {"relative"}:
            noise: dict[str, Any] = {"default": _cov_to_yaml(self.edge_noise(0).reshape(d, d))}
            if overrides:
                noise["edges"] = {k: _cov_to_yaml(np.asarray(v[1]["noise"], dtype=float) * (
                    1 if isinstance(v[1]["noise"], list) else np.eye(d))) for k, v in overrides.items()}
            return {"noise": noise}
        block: dict[str, Any] = {"model": default[0], **default[1]}
        if overrides:
            block["edges"] = {k: {"model": m, **params} for k, (m, params) in overrides.items()}
        return {"measurement": block}


def _replace(s: Scenario, **changes: Any) -> Scenario:
    kw = dict(
        n=s.n, edges=s.edges, positions=s.positions, anchors=s.anchors, noise_cov=s.noise_cov,
        weights=s.weights, prior=s.prior, step_size=s.step_size, variables=s.variables,
        name=s.name, weights_method=s.weights_method, models=s.models, gvi=s.gvi, pooling=s.pooling,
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
    anchors: Sequence[int] | None = None,
    measurement: Mapping[str, Any] | None = None,
    gvi: GviOptions | None = None,
    name: str | None = None,
    weights: str = "metropolis",
    pooling: PoolingOptions | None = None,
) -> Scenario:
    """A scenario from a graph name (see :func:`dmsmd_ros.core.graphs.build`).

    Positions: on a circle (neighbour spacing ``spacing``) for line/ring/circulant/
    complete/benchmark graphs, on a lattice for ``grid``, the generating points
    for ``geometric`` (scaled so the connection radius is ``spacing``); then
    translated so that the (first) anchor sits at the origin.  Noise ``R_ij = noise * I``
    (relative positions), or ``measurement`` as in a scenario file's ``measurement:`` block
    (e.g. ``{"model": "range", "sigma": 0.1}``); ``anchors`` replaces the single ``anchor``;
    ``weights``: ``metropolis``, ``sinkhorn`` or ``fastest`` (:mod:`.weights`); ``pooling``: the
    options of the pooling algorithms (:mod:`.pooling`).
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
    anchors_t = tuple(int(a) for a in (anchors if anchors is not None else (anchor,)))
    if not anchors_t or any(not 0 <= a < n for a in anchors_t):
        raise ScenarioError(f"anchors: unknown anchor id in {list(anchors_t)} (agents are 0..{n - 1})")
    pos = pos - pos[anchors_t[0]]
    if not (math.isfinite(noise) and noise > 0):
        raise ScenarioError(f"noise must be a positive number, got {noise}")
    _check_covariance(noise * np.eye(2), f"noise {noise:g}")
    directed = sorted({(i, j) for i, j in edges} | {(j, i) for i, j in edges})
    if measurement is None:
        models, cov = None, np.broadcast_to(noise * np.eye(2), (len(directed), 2, 2)).copy()
    else:
        models, cov = measurement_plan({**measurement}, 2, directed, "measurement")
    return Scenario(
        n=n,
        edges=edges,
        positions=pos,
        anchors=anchors_t,
        noise_cov=cov,
        models=models,
        weights=weight_matrix(weights, n, edges),
        weights_method=weights,
        prior=prior or Prior(),
        step_size=step_size or StepSize(),
        gvi=gvi or GviOptions(),
        pooling=pooling or PoolingOptions(),
        name=name or f"{graph}{n}",
    )


def weight_matrix(method: str, n: int, edges: Edges) -> sp.csr_matrix | None:
    """The pooling weights of a named method (None: the default, Metropolis-Hastings)."""
    try:
        if method == "metropolis":
            return None
        if method == "sinkhorn":
            return sinkhorn(adjacency(n, edges))
        if method == "fastest":
            return fastest_mixing(n, edges)
    except WeightsError as exc:
        raise ScenarioError(f"weights: {exc}") from None
    raise ScenarioError(f"weights must be {_WEIGHT_CHOICES} or an {n}x{n} matrix, got {method!r}")


# ---------------------------------------------------------------------------
# YAML

_TOP_KEYS = {
    "dmsmd_scenario", "name", "agents", "dimension", "edges", "positions", "anchors",
    "noise", "measurement", "weights", "prior", "step_size", "variables", "graph", "gvi", "estimation",
}
_GRAPH_KEYS = {"kind", "seed", "mean_degree", "spacing"}
_NOISE_KEYS = {"default", "edges"}
_PRIOR_KEYS = {"information", "anchor_information", "mean"}
_STEP_KEYS = {"kind", "a", "t0", "kappa"}
_GVI_KEYS = {"rule", "hessian", "iterations"}
_PARAMETER_KEYS = {k for m in likelihoods.MODELS.values() for k in m.parameter_keys}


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
    prior = Prior(**{k: (_prior_mean(v) if k == "mean" else _number(v, f"prior.{k}", positive=True))
                     for k, v in prior_d.items()})
    gvi_d = data.get("gvi", {}) or {}
    _check_keys(gvi_d, _GVI_KEYS, "gvi")
    try:
        gvi = GviOptions(**{k: (_int(v, "gvi.iterations") if k == "iterations" else str(v)) for k, v in gvi_d.items()})
    except ValueError as exc:
        raise ScenarioError(str(exc)) from None
    try:
        pool_opts = pooling.from_mapping(data.get("estimation"), "estimation")
    except pooling.PoolingOptionsError as exc:
        raise ScenarioError(str(exc)) from None
    step_d = data.get("step_size", {}) or {}
    _check_keys(step_d, _STEP_KEYS, "step_size")
    try:
        step = StepSize(**{k: (v if k == "kind" else _number(v, f"step_size.{k}")) for k, v in step_d.items()})
    except ValueError as exc:
        raise ScenarioError(str(exc)) from None
    if "noise" in data and "measurement" in data:
        raise ScenarioError("noise: give the noise inside measurement (measurement.noise for relative positions)")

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
        if not isinstance(anchors, list) or not anchors:
            raise ScenarioError("anchors must be a non-empty list of agent ids, e.g. [0]")
        base = make_scenario(
            str(g["kind"]),
            _int(data["agents"], "agents"),
            seed=_int(g.get("seed", 0), "graph.seed"),
            mean_degree=_number(g.get("mean_degree", 6.0), "graph.mean_degree", positive=True),
            spacing=_number(g.get("spacing", 10.0), "graph.spacing", positive=True),
            anchors=[_int(a, "anchors[]") for a in anchors],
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
    if "measurement" in data:
        models, cov = measurement_plan(data["measurement"], d, nb_pairs, "measurement")
    else:
        models, cov = None, _relative_noise(data.get("noise", {"default": 1.0}), d, nb_pairs)
    weights_spec = data.get("weights", "metropolis")
    weights_method = "explicit"
    try:
        norm_edges = graphs.normalize_edges(n, edges)
    except GraphError as exc:
        raise ScenarioError(f"edges: {exc}") from None
    if isinstance(weights_spec, str):
        weights, weights_method = weight_matrix(weights_spec, n, norm_edges), weights_spec
    else:
        if not isinstance(weights_spec, list) or len(weights_spec) != n:
            raise ScenarioError(f"weights must be {_WEIGHT_CHOICES} or an {n}x{n} matrix")
        try:
            weights = np.asarray(weights_spec, dtype=float)
        except (TypeError, ValueError):
            raise ScenarioError(f"weights must be {_WEIGHT_CHOICES} or an {n}x{n} matrix") from None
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
        models=models,
        weights=weights,
        prior=prior,
        step_size=step,
        variables=variables,
        name=name,
        weights_method=weights_method,
        gvi=gvi,
        pooling=pool_opts,
    )


_WEIGHT_CHOICES = "'metropolis', 'sinkhorn', 'fastest'"


def _prior_mean(value: Any) -> str | tuple[float, ...]:
    if isinstance(value, str):
        return value
    if isinstance(value, list) and value:
        return tuple(_number(v, "prior.mean[]") for v in value)
    raise ScenarioError(f"prior.mean must be one of {', '.join(PRIOR_MEANS)} or a point [x, y], got {value!r}")


def _edge_key(key: Any, index: Mapping[tuple[int, int], int], where: str) -> int:
    try:
        a_s, b_s = str(key).split("->")
        pair = (int(a_s), int(b_s))
    except ValueError:
        raise ScenarioError(f"{where} key {key!r} must look like 'i->j'") from None
    if pair not in index:
        raise ScenarioError(f"{where}.{key}: {pair[0]} and {pair[1]} are not neighbours")
    return index[pair]


def _relative_noise(noise_d: Any, d: int, nb_pairs: Sequence[tuple[int, int]]) -> np.ndarray:
    """The ``noise:`` block (relative positions on every edge): ``(E, d, d)``."""
    if isinstance(noise_d, (int, float)) and not isinstance(noise_d, bool):
        noise_d = {"default": noise_d}
    _check_keys(noise_d, _NOISE_KEYS, "noise")
    default = _cov_from_yaml(noise_d.get("default", 1.0), d, "noise.default")
    cov = np.broadcast_to(default, (len(nb_pairs), d, d)).copy()
    index = {p: k for k, p in enumerate(nb_pairs)}
    edges_d = noise_d.get("edges") or {}
    if not isinstance(edges_d, Mapping):
        raise ScenarioError("noise.edges must map 'i->j' to a covariance")
    for key, val in edges_d.items():
        cov[_edge_key(key, index, "noise.edges")] = _cov_from_yaml(val, d, f"noise.edges.{key}")
    return cov


def measurement_plan(spec: Any, d: int, nb_pairs: Sequence[tuple[int, int]],
                     where: str) -> tuple[tuple[str, ...], np.ndarray]:
    """The ``measurement:`` block: a default model with its noise parameters, and per directed
    edge ``"i->j": {model: ..., <parameters>}`` overrides.  Returns the model of every directed
    edge and the noise covariances padded to ``(E, M, M)`` (identity outside each edge's block)."""

    def one(entry: Any, key: str, base: tuple[str, dict[str, Any]] | None) -> tuple[str, np.ndarray]:
        _check_keys(entry, {"model", *_PARAMETER_KEYS} | ({"edges"} if base is None else set()), key)
        name = str(entry.get("model", base[0] if base else "relative"))
        try:
            model = likelihoods.get(name)
        except likelihoods.ModelError as exc:
            raise ScenarioError(f"{key}.model: {exc}") from None
        wrong = sorted(set(entry) - {"model", "edges", *model.parameter_keys})
        if wrong:
            raise ScenarioError(f"{key}.{wrong[0]}: not a parameter of the {name} model "
                                f"(it takes {', '.join(model.parameter_keys)})")
        params = {k: entry[k] for k in model.parameter_keys if k in entry}
        if base is not None and name == base[0]:
            params = {**base[1], **params}
        try:
            r = model.noise_from_yaml(params, d, key)
        except likelihoods.ModelError as exc:
            raise ScenarioError(str(exc)) from None
        _check_covariance(r, key)
        return name, r

    if not isinstance(spec, Mapping):
        raise ScenarioError(f"{where} must be a mapping like {{model: range, sigma: 0.1}}")
    default_name, default_cov = one(spec, where, None)
    base = (default_name, {k: spec[k] for k in likelihoods.get(default_name).parameter_keys if k in spec})
    entries: list[tuple[str, np.ndarray]] = [(default_name, default_cov)] * len(nb_pairs)
    index = {p: k for k, p in enumerate(nb_pairs)}
    edges_d = spec.get("edges") or {}
    if not isinstance(edges_d, Mapping):
        raise ScenarioError(f"{where}.edges must map 'i->j' to {{model: ..., <parameters>}}")
    for key, entry in edges_d.items():
        entries[_edge_key(key, index, f"{where}.edges")] = one(entry, f"{where}.edges.{key}", base)
    width = max((len(r) for _, r in entries), default=d)
    cov = np.broadcast_to(np.eye(width), (len(entries), width, width)).copy()
    for k, (_, r) in enumerate(entries):
        cov[k, : len(r), : len(r)] = r
    return tuple(name for name, _ in entries), cov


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
