"""An agent on its sensors withholds its readings until it has pooled a marginal of every neighbour.

docs/sensors.md's robot 3 of the UWB team, driven through the node's own step: while its beacons' agents
have not started (no marginal of theirs pooled), a step's readings are withheld and counted, and the
belief stays the prior; from the step that pools every neighbour's marginal they are applied (the ranges
of the other robots once those are placed, core/referenced_readings.py).
(test_core_pooled_neighbours.py shows what applying them early does: metres off, centimetres of
standard deviation.)
"""

from __future__ import annotations

from dataclasses import replace

import numpy as np
import pytest
import rclpy
from rclpy.parameter import Parameter
from rosutil import REPO, unique_namespace

from dmsmd_ros.core.algorithms import ALGORITHMS, AgentContext
from dmsmd_ros.core.gaussian import marginal_moments
from dmsmd_ros.core.measurements import Measurement
from dmsmd_ros.core.scenario import load_scenario
from dmsmd_ros.ros.localization.agent_node import AgentNode

pytestmark = pytest.mark.ros

SC = load_scenario(REPO / "scenarios" / "uwb_team.yaml")
ROBOT = 3


@pytest.fixture
def context():
    ctx = rclpy.Context()
    rclpy.init(context=ctx)
    yield ctx
    rclpy.try_shutdown(context=ctx)


def _readings(node: AgentNode, step: int) -> list[Measurement]:
    pos = np.asarray(SC.positions, dtype=float)
    return [Measurement(ROBOT, int(j), step, np.array([float(np.linalg.norm(pos[j] - pos[ROBOT]))]),
                        np.array([[0.01]]), "range") for j in node.ctx.neighbors for _ in range(2)]


def _marginals(node: AgentNode, step: int, senders) -> dict:
    """Each sender's step-0 marginal to the robot (what a neighbour that just started sends), for ``step``."""
    alg = ALGORITHMS["marginal"]
    out = {}
    for j in senders:
        _, outbox = alg.init(AgentContext.from_scenario(SC, j))
        out[j] = replace(next(m for m in outbox if m.receiver == ROBOT), step=step)
    return out


def test_readings_wait_until_every_neighbour_was_pooled(context):
    overrides = [Parameter("agent_id", value=ROBOT), Parameter("input", value="sensors"),
                 Parameter("peer_frame", value="uwb_{id}"), Parameter("range_sigma", value=0.1)]
    node = AgentNode(node_name=f"agent_{ROBOT}", namespace=unique_namespace("sensor_start"), scenario=SC,
                     context=context, parameter_overrides=overrides, lightweight=True)
    try:
        prior_mean, _ = marginal_moments(node.estimate(), ROBOT)
        robots = [j for j in node.ctx.neighbors if j not in SC.anchors]
        # the robots are up, the beacons not yet: two steps of readings, all withheld
        for step in range(2):
            rows = _readings(node, step)
            node._do_step(_marginals(node, step, robots), rows)
            assert node.counters["readings_withheld"] == (step + 1) * len(rows)
            assert node.counters["readings_applied"] == 0 and node.state.step == step + 1
        mu, _ = marginal_moments(node.alg.estimate(node.ctx, node.state), ROBOT)
        np.testing.assert_allclose(mu, prior_mean, atol=1e-9)
        # the beacons' first marginals: this step's ranges of the beacons are applied; those of the other
        # robots, still at their prior (not placed: core/referenced_readings.py), are withheld
        rows = _readings(node, 2)
        node._do_step(_marginals(node, 2, node.ctx.neighbors), rows)
        of_beacons = len([m for m in rows if m.target in SC.anchors])
        withheld = 2 * len(rows) + len(rows) - of_beacons
        assert 0 < of_beacons < len(rows)
        assert node.counters["readings_applied"] == of_beacons and node.counters["readings_withheld"] == withheld
        mu, _ = marginal_moments(node.alg.estimate(node.ctx, node.state), ROBOT)
        assert np.linalg.norm(mu - prior_mean) > 0.1
        assert f"({of_beacons} applied, {withheld} withheld)" in node.end_summary()
    finally:
        node.destroy_node()
