"""The checks a scenario's parts must pass; each failure is a :class:`ScenarioError` naming the key.

Used where a scenario is built (:mod:`.scenario_model`), generated (:mod:`.scenario_builders`) or read
from YAML (:mod:`.scenario_yaml`, and the mapping example's :mod:`dmsmd_ros.mapping.scenario`).
"""

from __future__ import annotations

from collections.abc import Mapping, Sequence
from typing import Any

import networkx as nx
import numpy as np

from . import limits
from .graphs import Edges


class ScenarioError(ValueError):
    """An invalid scenario; the message names the key or property at fault."""


def check_covariance(r: np.ndarray, what: str) -> None:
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


def check_keys(mapping: Mapping[str, Any], allowed: set[str], where: str) -> None:
    if not isinstance(mapping, Mapping):
        raise ScenarioError(f"{where or 'scenario'} must be a mapping, got {type(mapping).__name__}")
    unknown = sorted(set(map(str, mapping)) - allowed)
    if unknown:
        prefix = f"{where}." if where else ""
        raise ScenarioError(f"unknown key {prefix}{unknown[0]} (allowed: {', '.join(sorted(allowed))})")


def integer(value: Any, key: str) -> int:
    if isinstance(value, bool) or not isinstance(value, int):
        raise ScenarioError(f"{key} must be an integer, got {value!r}")
    return int(value)


def edge_key(key: Any, index: Mapping[tuple[int, int], int], where: str) -> int:
    try:
        a_s, b_s = str(key).split("->")
        pair = (int(a_s), int(b_s))
    except ValueError:
        raise ScenarioError(f"{where} key {key!r} must look like 'i->j'") from None
    if pair not in index:
        raise ScenarioError(f"{where}.{key}: {pair[0]} and {pair[1]} are not neighbours")
    return index[pair]
