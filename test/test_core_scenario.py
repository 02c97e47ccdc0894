"""Graphs, weights, variable sets and the scenario file: builders and clear errors."""

from __future__ import annotations

import numpy as np
import pytest

from dmsmd_ros.core import graphs
from dmsmd_ros.core.scenario import (
    Scenario,
    ScenarioError,
    load_scenario,
    make_scenario,
    save_scenario,
    scenario_from_dict,
)
from dmsmd_ros.core.weights import WeightsError, adjacency, check_doubly_stochastic, metropolis_hastings, sinkhorn


def test_benchmark_graphs_go_from_line_to_complete():
    counts = [len(e) for e in graphs.BENCHMARK_GRAPHS.values()]
    assert counts == [7, 8, 12, 16, 24, 28]
    assert counts == sorted(counts)
    for edges in graphs.BENCHMARK_GRAPHS.values():
        assert graphs.is_connected(8, edges)


@pytest.mark.parametrize(
    "kind, n, edges",
    [("line", 6, 5), ("ring", 6, 6), ("complete", 6, 15), ("grid", 9, 12), ("circulant:1,2", 8, 16)],
)
def test_builders(kind, n, edges):
    e, _ = graphs.build(kind, n)
    assert len(e) == edges
    assert graphs.is_connected(n, e)


def test_random_geometric_is_connected_with_target_degree():
    for n in (50, 1000):
        edges, pts = graphs.random_geometric(n, mean_degree=6.0, seed=1)
        assert graphs.is_connected(n, edges)
        assert pts.shape == (n, 2)
        assert 5.8 <= 2 * len(edges) / n <= 6.4


@pytest.mark.parametrize("graph", list(graphs.BENCHMARK_GRAPHS))
def test_metropolis_weights_are_doubly_stochastic(graph):
    e = graphs.BENCHMARK_GRAPHS[graph]
    a = metropolis_hastings(8, e)
    check_doubly_stochastic(a, 8, e)
    np.testing.assert_allclose(a.sum(0), 1.0, atol=1e-15)


def test_sinkhorn_scales_weighted_adjacency():
    e = graphs.BENCHMARK_GRAPHS["ring_diameters"]
    rng = np.random.default_rng(0)
    m = adjacency(8, e).toarray() * rng.uniform(0.5, 2.0, (8, 8))
    m = 0.5 * (m + m.T)
    a = sinkhorn(m, tol=1e-13)
    check_doubly_stochastic(a, 8, e, tol=1e-12)
    with pytest.raises(WeightsError, match="positive diagonal"):
        sinkhorn(adjacency(8, e, self_loops=False))


def _base(**kw) -> dict:
    d = {
        "agents": 4,
        "edges": [[0, 1], [1, 2], [2, 3]],
        "positions": [[0, 0], [10, 0], [20, 0], [30, 0]],
        "anchors": [0],
    }
    d.update(kw)
    return d


@pytest.mark.parametrize(
    "change, message",
    [
        ({"edges": [[0, 1], [2, 3]]}, "disconnected"),
        ({"anchors": [7]}, "unknown anchor id 7"),
        ({"anchors": []}, "at least one anchor"),
        ({"weights": [[0.5, 0.5, 0, 0], [0.5, 0.5, 0, 0], [0, 0, 0.5, 0.5], [0, 0, 0.5, 0.4]]}, "weights"),
        ({"weights": np.full((4, 4), 0.25).tolist()}, "positive on a non-edge"),
        ({"noise": {"default": [[1.0, 0.0], [0.0, -2.0]]}}, "not positive definite"),
        ({"noise": {"default": [[1.0, 0.5], [0.0, 1.0]]}}, "not symmetric"),
        ({"noise": {"edges": {"0->2": 1.0}}}, "not neighbours"),
        ({"noise": {"default": -1}}, "positive"),
        ({"edges": [[0, 1], [1, 1], [2, 3]]}, "self-loop"),
        ({"edges": [[0, 9]]}, "outside"),
        ({"colour": "blue"}, "unknown key colour"),
        ({"prior": {"information": 0.1, "strength": 2}}, "unknown key prior.strength"),
        ({"prior": {"information": -1}}, "prior.information"),
        ({"step_size": {"kind": "robbins_monro", "a": 1, "t0": 1, "kappa": 0.3}}, "kappa"),
        ({"step_size": {"kind": "sometimes"}}, "step_size.kind"),
        ({"positions": [[0, 0], [1, 0]]}, "positions"),
        ({"agents": "four"}, "agents must be an integer"),
        ({"variables": {0: [0, 1, 3]}}, "marginal-consensus assumption violated for variable 3"),
        ({"variables": {1: [1, 2]}}, "missing \\[0\\]"),
        ({"dmsmd_scenario": 9}, "unsupported format version"),
    ],
)
def test_bad_scenarios_name_the_problem(change, message):
    with pytest.raises(ScenarioError, match=message):
        scenario_from_dict(_base(**change))


def test_assumption_holds_for_a_connected_holder_set():
    # agent 1 additionally holds x_3; holders of x_3 are {1, 2, 3}: connected
    sc = scenario_from_dict(_base(variables={1: [0, 1, 2, 3]}))
    assert sc.variables[1] == (0, 1, 2, 3)
    assert sc.shared(1, 2) == (1, 2, 3)


def test_malformed_yaml_file_errors(tmp_path):
    p = tmp_path / "bad.yaml"
    p.write_text("agents: 4\nedges: [[0, 1]\n")
    with pytest.raises(ScenarioError, match="not valid YAML at line"):
        load_scenario(p)
    p.write_text("- just\n- a list\n")
    with pytest.raises(ScenarioError, match="must be a mapping"):
        load_scenario(p)
    with pytest.raises(ScenarioError, match="does not exist"):
        load_scenario(tmp_path / "missing.yaml")
    p.write_text("")
    with pytest.raises(ScenarioError, match="empty"):
        load_scenario(p)


def test_yaml_roundtrip_is_exact(tmp_path):
    sc = make_scenario("geometric", 20, noise=2.0, seed=4)
    cov = sc.noise_cov.copy()
    cov[3] = [[3.0, 0.5], [0.5, 2.0]]
    sc = Scenario(n=sc.n, edges=sc.edges, positions=sc.positions, noise_cov=cov, name="g20")
    path = tmp_path / "g20.yaml"
    save_scenario(sc, path)
    back = load_scenario(path)
    assert back.edges == sc.edges
    np.testing.assert_array_equal(back.positions, sc.positions)
    np.testing.assert_array_equal(back.noise_cov, sc.noise_cov)
    np.testing.assert_array_equal(back.weights.toarray(), sc.weights.toarray())
    assert back.variables == sc.variables and back.anchors == sc.anchors


def test_generated_graph_in_yaml():
    sc = scenario_from_dict({"agents": 30, "graph": {"kind": "geometric", "seed": 2}, "noise": 2.0})
    same = make_scenario("geometric", 30, noise=2.0, seed=2)
    assert sc.edges == same.edges
    np.testing.assert_array_equal(sc.positions, same.positions)


def test_default_layout_puts_anchor_at_origin():
    sc = make_scenario("ring", 8)
    np.testing.assert_array_equal(sc.positions[0], [0.0, 0.0])
    assert sc.variables[3] == (2, 3, 4)
    assert sc.shared(3, 4) == (3, 4)
