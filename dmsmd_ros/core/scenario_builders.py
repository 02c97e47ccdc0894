"""Generated scenarios: a whole scenario from a graph name, and the measurement part from a compact spec.

:func:`make_scenario` lays a named graph out (:func:`dmsmd_ros.core.graphs.build`) with positions,
anchors, noise and options; :func:`measurement_plan` turns a ``measurement:`` spec (a scenario file's
block, or ``make_scenario(measurement=...)``) into the model and noise covariance of every directed edge.
"""

from __future__ import annotations

import math
from collections.abc import Mapping, Sequence
from typing import Any

import numpy as np

from . import graphs, likelihoods, limits
from .graphs import GraphError
from .gvi import GviOptions
from .names import scenario_name
from .pooling import PoolingOptions
from .scenario_checks import ScenarioError, check_agent_count, check_covariance, check_keys, edge_key
from .scenario_model import Prior, Scenario, weight_matrix
from .step_size import StepSize

_PARAMETER_KEYS = {k for m in likelihoods.MODELS.values() for k in m.parameter_keys}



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
    check_covariance(noise * np.eye(2), f"noise {noise:g}")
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
        name=name or scenario_name(graph, n),
    )


def measurement_plan(spec: Any, d: int, nb_pairs: Sequence[tuple[int, int]],
                     where: str) -> tuple[tuple[str, ...], np.ndarray]:
    """The ``measurement:`` block: a default model with its noise parameters, and per directed
    edge ``"i->j": {model: ..., <parameters>}`` overrides.  Returns the model of every directed
    edge and the noise covariances padded to ``(E, M, M)`` (identity outside each edge's block)."""

    def one(entry: Any, key: str, base: tuple[str, dict[str, Any]] | None) -> tuple[str, np.ndarray]:
        check_keys(entry, {"model", *_PARAMETER_KEYS} | ({"edges"} if base is None else set()), key)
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
        check_covariance(r, key)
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
        entries[edge_key(key, index, f"{where}.edges")] = one(entry, f"{where}.edges.{key}", base)
    width = max((len(r) for _, r in entries), default=d)
    cov = np.broadcast_to(np.eye(width), (len(entries), width, width)).copy()
    for k, (_, r) in enumerate(entries):
        cov[k, : len(r), : len(r)] = r
    return tuple(name for name, _ in entries), cov
