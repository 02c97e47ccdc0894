"""The scenario file: the YAML schema (README, "Scenario files") read into a validated :class:`Scenario`.

:func:`load_scenario` reads a file, :func:`scenario_from_yaml` text (a recording's attachment) and
:func:`scenario_from_dict` the parsed mapping; every unknown key or invalid value is a
:class:`~.scenario_checks.ScenarioError` naming the key.  :func:`dump_scenario` and :func:`save_scenario`
write :meth:`Scenario.to_dict`; the ROS nodes read the same files.
"""

from __future__ import annotations

import math
from collections.abc import Mapping, Sequence
from pathlib import Path
from typing import Any

import numpy as np
import yaml

from . import graphs, limits, pooling, yamlio
from .graphs import Edges, GraphError
from .gvi import GviOptions
from .scenario_builders import make_scenario, measurement_plan
from .scenario_checks import ScenarioError, check_agent_count, check_covariance, check_keys, edge_key, integer
from .scenario_model import FORMAT_VERSION, PRIOR_MEANS, WEIGHT_CHOICES, Prior, Scenario, weight_matrix
from .step_size import StepSize

_TOP_KEYS = {
    "dmsmd_scenario", "name", "agents", "dimension", "edges", "positions", "anchors",
    "noise", "measurement", "weights", "prior", "step_size", "variables", "graph", "gvi", "estimation",
}
_GRAPH_KEYS = {"kind", "seed", "mean_degree", "spacing"}
_NOISE_KEYS = {"default", "edges"}
_PRIOR_KEYS = {"information", "anchor_information", "mean"}
_STEP_KEYS = {"kind", "a", "t0", "kappa"}
_GVI_KEYS = {"rule", "hessian", "iterations", "loss"}

def _number(value: Any, key: str, *, positive: bool = False) -> float:
    if isinstance(value, bool) or not isinstance(value, (int, float)):
        raise ScenarioError(f"{key} must be a number, got {value!r}")
    v = float(value)
    if not math.isfinite(v) or (positive and v <= 0):
        raise ScenarioError(f"{key} must be a {'positive ' if positive else ''}finite number, got {value!r}")
    return v


def _cov_from_yaml(value: Any, d: int, key: str) -> np.ndarray:
    if isinstance(value, (int, float)) and not isinstance(value, bool):
        r = _number(value, key, positive=True) * np.eye(d)
        check_covariance(r, key)
        return r
    if not isinstance(value, list) or len(value) != d:
        raise ScenarioError(f"{key} must be a number or a {d}x{d} matrix, got {value!r:.80}")
    try:
        r = np.asarray(value, dtype=float)
    except (TypeError, ValueError):
        raise ScenarioError(f"{key} must be a number or a {d}x{d} matrix, got {value!r}") from None
    if r.shape != (d, d):
        raise ScenarioError(f"{key} must be a number or a {d}x{d} matrix, got shape {r.shape}")
    check_covariance(r, key)
    return r


def scenario_from_dict(data: Any) -> Scenario:
    """Build and validate a scenario from the YAML schema (README, "Scenario files")."""
    check_keys(data, _TOP_KEYS, "")
    version = data.get("dmsmd_scenario", FORMAT_VERSION)
    if version != FORMAT_VERSION:
        raise ScenarioError(f"dmsmd_scenario: unsupported format version {version!r} (this is {FORMAT_VERSION})")
    name = str(data.get("name", "scenario"))
    prior_d = data.get("prior", {}) or {}
    check_keys(prior_d, _PRIOR_KEYS, "prior")
    prior = Prior(**{k: (_prior_mean(v) if k == "mean" else _number(v, f"prior.{k}", positive=True))
                     for k, v in prior_d.items()})
    gvi_d = data.get("gvi", {}) or {}
    check_keys(gvi_d, _GVI_KEYS, "gvi")
    try:
        gvi = GviOptions(**{k: (integer(v, "gvi.iterations") if k == "iterations" else v if k == "loss" else str(v))
                            for k, v in gvi_d.items()})
    except ValueError as exc:
        raise ScenarioError(str(exc)) from None
    try:
        pool_opts = pooling.from_mapping(data.get("estimation"), "estimation")
    except pooling.PoolingOptionsError as exc:
        raise ScenarioError(str(exc)) from None
    step_d = data.get("step_size", {}) or {}
    check_keys(step_d, _STEP_KEYS, "step_size")
    try:
        step = StepSize(**{k: (v if k == "kind" else _number(v, f"step_size.{k}")) for k, v in step_d.items()})
    except ValueError as exc:
        raise ScenarioError(str(exc)) from None
    if "noise" in data and "measurement" in data:
        raise ScenarioError("noise: give the noise inside measurement (measurement.noise for relative positions)")

    if "graph" in data:
        g = data["graph"]
        check_keys(g, _GRAPH_KEYS, "graph")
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
            integer(data["agents"], "agents"),
            seed=integer(g.get("seed", 0), "graph.seed"),
            mean_degree=_number(g.get("mean_degree", 6.0), "graph.mean_degree", positive=True),
            spacing=_number(g.get("spacing", 10.0), "graph.spacing", positive=True),
            anchors=[integer(a, "anchors[]") for a in anchors],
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
        anchors_t = tuple(integer(a, "anchors[]") for a in anchors_raw)
    d = int(np.asarray(positions).shape[1]) if np.asarray(positions).ndim == 2 else 2
    if "dimension" in data and integer(data["dimension"], "dimension") != d:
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
            raise ScenarioError(f"weights must be {WEIGHT_CHOICES} or an {n}x{n} matrix")
        try:
            weights = np.asarray(weights_spec, dtype=float)
        except (TypeError, ValueError):
            raise ScenarioError(f"weights must be {WEIGHT_CHOICES} or an {n}x{n} matrix") from None
    variables = None
    if "variables" in data:
        vd = data["variables"]
        if not isinstance(vd, Mapping):
            raise ScenarioError("variables must map agent id -> list of variable ids")
        xs = [list(nb) for nb in _closed(n, norm_edges)]
        for key, val in vd.items():
            i = integer(key, "variables key") if not isinstance(key, str) else _parse_int(key, "variables key")
            if not 0 <= i < n:
                raise ScenarioError(f"variables.{key}: unknown agent id")
            if not isinstance(val, list):
                raise ScenarioError(f"variables.{key} must be a list of variable ids")
            xs[i] = [integer(v, f"variables.{key}[]") for v in val]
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


def _prior_mean(value: Any) -> str | tuple[float, ...]:
    if isinstance(value, str):
        return value
    if isinstance(value, list) and value:
        return tuple(_number(v, "prior.mean[]") for v in value)
    raise ScenarioError(f"prior.mean must be one of {', '.join(PRIOR_MEANS)} or a point [x, y], got {value!r}")


def _relative_noise(noise_d: Any, d: int, nb_pairs: Sequence[tuple[int, int]]) -> np.ndarray:
    """The ``noise:`` block (relative positions on every edge): ``(E, d, d)``."""
    if isinstance(noise_d, (int, float)) and not isinstance(noise_d, bool):
        noise_d = {"default": noise_d}
    check_keys(noise_d, _NOISE_KEYS, "noise")
    default = _cov_from_yaml(noise_d.get("default", 1.0), d, "noise.default")
    cov = np.broadcast_to(default, (len(nb_pairs), d, d)).copy()
    index = {p: k for k, p in enumerate(nb_pairs)}
    edges_d = noise_d.get("edges") or {}
    if not isinstance(edges_d, Mapping):
        raise ScenarioError("noise.edges must map 'i->j' to a covariance")
    for key, val in edges_d.items():
        cov[edge_key(key, index, "noise.edges")] = _cov_from_yaml(val, d, f"noise.edges.{key}")
    return cov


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
