"""The scenario: graph, weights, variable sets, truth, anchors, noise, prior, step sizes.

A :class:`Scenario` is immutable and validated on construction (:mod:`.scenario_checks`); every error
is a :class:`~.scenario_checks.ScenarioError` whose message names the offending key.  It writes
itself in the YAML schema (:meth:`Scenario.to_dict`, README "Scenario files"), which
:mod:`.scenario_yaml` reads back.

Conventions (DESIGN.md §1): agents ``0..n-1``; ``N_i`` includes ``i``;
variables ``X_i = N_i`` unless overridden; shared set ``S_ij = X_i ∩ X_j``;
noise ``R_ij`` is the *covariance* of agent i's measurement of j.
"""

from __future__ import annotations

import json
import math
from collections import Counter
from collections.abc import Sequence
from dataclasses import dataclass, field
from functools import cached_property
from typing import Any

import networkx as nx
import numpy as np
import scipy.sparse as sp

from . import graphs, likelihoods, limits
from .gaussian import information_from_covariance
from .graphs import Edges, GraphError
from .gvi import GviOptions
from .pooling import PoolingOptions
from .scenario_checks import ScenarioError, check_agent_count, check_covariance, check_marginal_consensus
from .step_size import StepSize
from .weights import WeightsError, adjacency, check_doubly_stochastic, fastest_mixing, metropolis_hastings, sinkhorn

FORMAT_VERSION = 1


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
        if self.gvi.loss.robust and all(likelihoods.get(m).linear for m in set(models)):
            raise ScenarioError(f"gvi.loss: a {self.gvi.loss.kind} loss applies to the nonlinear models (updated by "
                                "GVI); relative positions have the closed-form Gaussian update")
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
            check_covariance(cov[k, : dims[k], : dims[k]], f"noise for measurement {i}->{j} ({models[k]})")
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
            if self.gvi.loss.robust:
                out["gvi"]["loss"] = self.gvi.loss.to_dict()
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


WEIGHT_CHOICES = "'metropolis', 'sinkhorn', 'fastest'"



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
    raise ScenarioError(f"weights must be {WEIGHT_CHOICES} or an {n}x{n} matrix, got {method!r}")


def _cov_to_yaml(r: np.ndarray) -> float | list[list[float]]:
    if np.allclose(r, r[0, 0] * np.eye(len(r)), rtol=0, atol=0):
        return float(r[0, 0])
    return r.tolist()
