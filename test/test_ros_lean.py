"""The benchmark's floors (dmsmd_ros/bench/lean_transport.py): the lean transport sends the package's
traffic, and the minimal node, which validates and steps, ends with the batch simulator's estimates;
the speed report reads every target against the minimal node."""

from __future__ import annotations

import numpy as np
import pytest
from rosutil import unique_namespace

from dmsmd_ros.bench import ros_speed
from dmsmd_ros.bench.lean_transport import run_lean
from dmsmd_ros.core.gaussian import marginal_moments
from dmsmd_ros.core.pooling import PoolingOptions
from dmsmd_ros.core.scenario import make_scenario
from dmsmd_ros.core.simulation import simulate
from dmsmd_ros.ros.interfaces import wire

pytestmark = pytest.mark.ros


def test_lean_transport_sends_the_packages_messages_every_round():
    sc = make_scenario("ring", 8, noise=1.0, seed=0)
    rounds = 12
    r = run_lean(sc, rounds, namespace=unique_namespace("lean"), measurements=True)
    assert r.messages == rounds * 2 * len(sc.edges)  # one per directed edge and round
    per_agent = sum(wire.marginal_size(len(sc.shared(i, j)), sc.d) for i, j in sc.directed_edges) / sc.n
    assert r.bytes_per_agent_round == pytest.approx(per_agent)
    assert r.final_means is None and r.rounds_per_second > 0


@pytest.mark.parametrize("graph, n", [("ring", 8), ("geometric", 12)])
def test_minimal_node_ends_with_the_batch_estimates(graph, n):
    sc = make_scenario(graph, n, noise=2.0, seed=4)
    steps = 15
    r = run_lean(sc, steps + 1, namespace=unique_namespace("minimal"), compute=True, seed=3)
    batch = simulate(sc, "marginal", steps, 3, path="agents", record="none")
    expected = np.array([marginal_moments(g, i)[0] for i, g in enumerate(batch.final)])
    assert r.rejected == 0
    np.testing.assert_allclose(r.final_means, expected, rtol=0, atol=1e-9)
    # not the prior: the run did move the estimates
    assert np.max(np.abs(expected - run_lean(sc, 2, namespace=unique_namespace("minimal"), compute=True,
                                              seed=3).final_means)) > 1e-3


def test_minimal_node_runs_only_what_it_implements():
    sc = make_scenario("ring", 8, noise=1.0, seed=0)
    with pytest.raises(ValueError, match="marginal algorithm with one pooling round"):
        run_lean(sc, 3, compute=True, algorithm="full")
    several = make_scenario("ring", 8, noise=1.0, seed=0, pooling=PoolingOptions(rounds=2))
    with pytest.raises(ValueError, match="one pooling round"):
        run_lean(several, 3, compute=True)


def _case(n: int, ros: float, lean: float, world: float, core: float, minimal: float) -> dict:
    rates = {"ROS": ros, "lean transport": lean, "lean transport + world": world, "core step functions": core,
             "minimal node": minimal}
    return {"graph": "ring", "n": n, "target": ros_speed.TARGETS.get(n), "ratio_ros_over_lean": ros / lean,
            "ratio_minimal_over_lean": minimal / lean, "runs": [],
            "steps_per_second": {k: {"median": v, "best": v} for k, v in rates.items()}}


def test_speed_report_reads_targets_against_the_minimal_node():
    # floors allow 1 / (1/2000 + 1/1000) = 667 steps/s, within the target; the minimal node 300: out of reach
    lines = "\n".join(ros_speed._targets([_case(8, 250.0, 3000.0, 2000.0, 1000.0, 300.0)]))
    assert "package 250 steps/s, ≥ 500: NOT met; the floors allow 667 steps/s (within the floors)" in lines
    assert "the minimal node runs at 300 steps/s (out of reach of the minimal node)" in lines
    assert "the minimal node's is 0.1 (out of reach of the minimal node)" in lines
    fast = "\n".join(ros_speed._targets([_case(8, 250.0, 3000.0, 2000.0, 1000.0, 600.0)]))
    assert "the minimal node runs at 600 steps/s (within reach of the minimal node)" in fast
    split = "\n".join(ros_speed._where_time_goes([_case(8, 250.0, 3000.0, 2000.0, 1000.0, 400.0)]))
    # per agent-step: package 500 µs, minimal node 312.5, lean + world 62.5, step functions 125
    assert "package 500 = lean transport 41.7 + the world's messages 20.8 + step functions 125" in split
    assert "(and its world's real measurements), and everything costing more in a working process than alone, " \
           "125" in split
    assert "the package's protocol on top of the minimal node (sync bookkeeping, lateness, status, fault " \
           "handling) 188" in split
    # a minimal node no faster than the package (run-to-run spread): no split, not a negative share
    slow = "\n".join(ros_speed._where_time_goes([_case(8, 250.0, 3000.0, 2000.0, 1000.0, 240.0)]))
    assert "the minimal node was not faster than the package in this run (240 steps/s): no split" in slow
    assert "protocol on top" not in slow
