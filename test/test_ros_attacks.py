"""Attacks on one agent node, each driven through the node's own callbacks or the ROS graph.

* a measurement within every layout check but with a covariance the estimator cannot use;
* marginals far in the future (kept only as evidence for a catch-up);
* a stray subscriber on a neighbour's topic before the network starts (the start-up guard);
* replayed stale messages of a dead neighbour (its silence);
* oversized messages;
* a step that fails or produces a non-finite belief.

A rejected message changes nothing, an exception never escapes a callback, a failed step
keeps the belief and is counted.
"""

from __future__ import annotations

import time
from dataclasses import replace

import numpy as np
import pytest
import rclpy
from rclpy.parameter import Parameter
from rosutil import unique_namespace

from dmsmd_ros.core.algorithms import Message
from dmsmd_ros.core.gaussian import InfoGaussian, marginalize
from dmsmd_ros.core.measurements import Measurement
from dmsmd_ros.core.scenario import make_scenario
from dmsmd_ros.ros.conventions.runner import make_executor
from dmsmd_ros.ros.interfaces import qos, topics, wire
from dmsmd_ros.ros.localization.agent_node import AgentNode

pytestmark = pytest.mark.ros

SC = make_scenario("ring", 8)


@pytest.fixture
def context():
    ctx = rclpy.Context()
    rclpy.init(context=ctx)
    yield ctx
    rclpy.try_shutdown(context=ctx)


def _agent(context, i: int = 3, ns: str | None = None, **params) -> AgentNode:
    overrides = [Parameter("agent_id", value=i)] + [Parameter(k, value=v) for k, v in params.items()]
    return AgentNode(node_name=f"agent_{i}", namespace=ns or unique_namespace("atk"), scenario=SC, context=context,
                     parameter_overrides=overrides, lightweight=True)


def _marginal(node: AgentNode, sender: int, step: int, scale: float = 1.0) -> bytes:
    """A well-formed marginal of the sender for ``step`` (its prior's marginal on S_ij)."""
    ids = node.ctx.shared[sender]
    k = 2 * len(ids)
    g = InfoGaussian(ids, np.eye(k) * scale, np.zeros(k), 2)
    return wire.encode_message(Message(sender, node.agent_id, step, g), node.algorithm)


def _snapshot(node: AgentNode) -> tuple[int, bytes, bytes]:
    b = node.alg.estimate(node.ctx, node.state)
    return node.state.step, b.info.tobytes(), b.eta.tobytes()


def _measurements(node: AgentNode, step: int, variance: float) -> bytes:
    rows = [Measurement(node.agent_id, j, step, np.array([1.0, 2.0]), np.eye(2) * variance) for j in node.ctx.neighbors]
    return wire.encode_measurements(node.agent_id, step, rows, 2)


@pytest.mark.parametrize("variance", [1e-300, 5e-324, 1e300, 1e-7, 1e7])
def test_a_measurement_covariance_outside_the_limits_is_rejected_and_changes_nothing(context, variance):
    node = _agent(context)
    node.started = True
    before = _snapshot(node)
    node._on_measurements(_measurements(node, 60, variance))  # beyond the world's lookahead
    assert 60 not in node._meas and _snapshot(node) == before
    assert sum(node.rejected.values()) == 1 and set(node.rejected) <= {"noise_limits", "indefinite", "magnitude"}
    node.destroy_node()


def test_far_ahead_marginals_are_not_pooled_only_kept_as_catch_up_evidence(context):
    node = _agent(context, max_future=1000)
    node.started = True
    j0, j1 = node.ctx.neighbors
    for step in range(5000, 5100):  # a neighbour far ahead: one message of it is kept, not a hundred
        node._on_marginal_raw(j0, _marginal(node, j0, step))
    assert not node.rejected and node.counters["far_ahead"] == 100 and not node._inbox
    assert node._ahead[j0].step == 5099
    # one neighbour far ahead is no evidence while the other one is not ahead
    node.waits.step_started -= 60.0
    node._maybe_catch_up(node.state.step)
    assert node.state.step == 0 and node.counters["catch_ups"] == 0
    # every neighbour far ahead, in agreement (restarted after the team ran on): the agent joins them
    node._on_marginal_raw(j1, _marginal(node, j1, 5098))
    node._maybe_catch_up(node.state.step)
    assert node.state.step == 5098 and node.counters["catch_ups"] == 1
    assert set(node._inbox[(5098, 0)]) == {j1} and set(node._inbox[(5099, 0)]) == {j0}
    node.destroy_node()


@pytest.mark.parametrize("estimate", ["updated", "pooled"])
def test_a_catch_up_never_goes_past_the_last_step(context, estimate):
    node = _agent(context, steps=100, max_future=1000, estimate=estimate)
    node.started = True
    for j in node.ctx.neighbors:
        node._on_marginal_raw(j, _marginal(node, j, 150))  # within max_future, after the run's end
    assert node.rejected["future"] == 2 and not node._ahead
    for j in node.ctx.neighbors:
        node._on_marginal_raw(j, _marginal(node, j, 100))  # a neighbour's final message
    if estimate == "updated":  # used by no step
        assert node.counters["after_last_step"] == 2 and not node._ahead
    else:  # the pooled estimate of the last step pools it: kept, but no catch-up to the end either
        assert node.counters["after_last_step"] == 0 and len(node._inbox[(100, 0)]) == 2
    node.waits.step_started -= 60.0
    node._maybe_catch_up(node.state.step)
    assert node.state.step == 0 and node.counters["catch_ups"] == 0
    node.destroy_node()


def test_replayed_stale_messages_do_not_end_a_silence(context):
    node = _agent(context)
    node.started = True
    j = node.ctx.neighbors[0]
    node.state, _ = node.alg.restart_at(node.ctx, node.state, 10)
    node.silent.add(j)
    for _ in range(5):
        node._on_marginal_raw(j, _marginal(node, j, 4))  # the dead neighbour's last message, replayed
    assert node.rejected["stale"] == 5 and j in node.silent and j not in node.waits.heard
    node._on_marginal_raw(j, _marginal(node, j, 10))  # a message that is accepted ends it
    assert j not in node.silent
    node.destroy_node()


def test_oversized_messages_are_rejected_unread(context):
    node = _agent(context)
    node.started = True
    before = _snapshot(node)
    one_row = wire.encode_measurement_arrays(3, 5, np.zeros(1), np.ones(1), np.zeros((1, 2)), np.zeros((1, 2, 2)), 2)
    huge = one_row + bytes(80_000_000)
    node._on_measurements(huge)
    node._on_marginal_raw(2, _marginal(node, 2, 0) + bytes(80_000_000))
    assert node.rejected["oversized"] == 2 and _snapshot(node) == before
    assert node._max_bytes[2] == len(_marginal(node, 2, 0))  # the bound is the exact valid size
    node.destroy_node()


def test_implausible_information_is_rejected(context):
    node = _agent(context)
    node.started = True
    node._on_marginal_raw(2, _marginal(node, 2, 3, scale=1e12))  # well formed, a future step, absurd information
    assert node.rejected["implausible"] == 1 and (3, 0) not in node._inbox
    node._on_marginal_raw(2, _marginal(node, 2, 3, scale=5.0))  # the genuine one is still accepted
    assert 2 in node._inbox[(3, 0)]
    node.destroy_node()


class _Broken:
    """An algorithm whose phases (combine with messages, adapt with measurements) produce a
    non-finite belief (or raise)."""

    def __init__(self, alg, mode: str) -> None:
        self.alg, self.mode, self.name = alg, mode, alg.name

    def __getattr__(self, name):
        return getattr(self.alg, name)

    def _broken(self, ctx, new, out):
        if self.mode == "raise":
            raise np.linalg.LinAlgError("boom")
        bad = InfoGaussian(new.belief.var_ids, new.belief.info * np.nan, new.belief.eta, new.belief.d)
        return replace(new, belief=bad, sent={j: marginalize(bad, ctx.shared[j]) for j in ctx.neighbors}), out

    def combine(self, ctx, state, inbox):
        new, out = self.alg.combine(ctx, state, inbox)
        return self._broken(ctx, new, out) if inbox else (new, out)

    def adapt(self, ctx, state, measurements):
        new, out = self.alg.adapt(ctx, state, measurements)
        return self._broken(ctx, new, out) if measurements else (new, out)


@pytest.mark.parametrize("mode", ["raise", "nan"])
def test_a_failed_step_keeps_the_belief_and_is_counted(context, mode):
    node = _agent(context)
    node.started = True
    node.alg = _Broken(node.alg, mode)
    _, info, eta = _snapshot(node)
    node._on_measurements(_measurements(node, 0, 1.0))
    for j in node.ctx.neighbors:
        node._on_marginal_raw(j, _marginal(node, j, 0))
    step, info2, eta2 = _snapshot(node)
    assert step == 1 and (info2, eta2) == (info, eta)  # the step went on without the inputs
    # both phases failed: the pooling round (went on without the messages) and the likelihood update
    assert node.rejected["step_failed"] == 2 and "internal" not in node.rejected
    node.destroy_node()


def test_a_stray_subscriber_does_not_satisfy_the_start_up_guard(context):
    ns = unique_namespace("guard")
    # `ros2 topic echo` on both of agent 0's outgoing topics, before the network exists
    stray = rclpy.create_node("stray", context=context)
    for j in SC.neighbors[0]:
        stray.create_subscription(wire.Float64MultiArray, topics.marginal(ns, 0, j), lambda _m: None,
                                  qos.data_profile(10), raw=True)
    a0 = _agent(context, 0, ns, start_timeout=30.0)
    executor = make_executor(context, default="single")
    for nd in (stray, a0):
        executor.add_node(nd)

    def spin(seconds: float) -> None:
        end = time.monotonic() + seconds
        while time.monotonic() < end and not a0.started:
            executor.spin_once(timeout_sec=0.05)

    spin(3.0)
    assert a0._pub_to[1].get_subscription_count() > 0  # the stray subscriber matched ...
    assert not a0.started  # ... and did not count
    late = [_agent(context, j, ns) for j in SC.neighbors[0]]  # the real neighbours start late
    for nd in late:
        executor.add_node(nd)
    spin(20.0)
    assert a0.started
    executor.shutdown(timeout_sec=1.0)
    for nd in (stray, a0, *late):
        nd.destroy_node()
