"""The driver's recording tap (dmsmd_ros/ros/recording/tap.py): what is published is queued byte for byte,
in order; a closed tap queues nothing; estimates count the tap as a listener."""

from __future__ import annotations

import pytest

pytestmark = pytest.mark.ros


class FakePublisher:
    """What the tap needs of an rclpy Publisher; remembers what was published."""

    def __init__(self, topic: str, msg_type: type, subscribers: int = 0) -> None:
        from rclpy.qos import QoSProfile

        self.topic_name, self.msg_type, self.qos_profile = topic, msg_type, QoSProfile(depth=7)
        self.subscribers = subscribers
        self.sent: list[object] = []

    def publish(self, msg: object) -> None:
        self.sent.append(msg)

    def get_subscription_count(self) -> int:
        return self.subscribers


def test_tapped_messages_are_queued_in_order_as_cdr_bytes():
    from diagnostic_msgs.msg import DiagnosticArray
    from rclpy.serialization import deserialize_message
    from std_msgs.msg import Float64MultiArray

    from dmsmd_ros.ros.recording.tap import PublisherTap

    tap = PublisherTap()
    a = FakePublisher("/n/agent_0/to_1", Float64MultiArray)
    b = FakePublisher("/n/agent_0/status", DiagnosticArray)
    ta, tb = tap.wrap(a), tap.wrap(b)
    assert [(t.name, t.type_name, t.qos.depth) for t in tap.topics] == [
        ("/n/agent_0/to_1", "std_msgs/msg/Float64MultiArray", 7),
        ("/n/agent_0/status", "diagnostic_msgs/msg/DiagnosticArray", 7)]
    status = DiagnosticArray()
    status.header.frame_id = "x"
    ta.publish(b"\x00\x01raw")
    tb.publish(status)
    ta.publish(b"second")
    assert a.sent == [b"\x00\x01raw", b"second"]  # still published; a message as its bytes:
    assert len(b.sent) == 1 and deserialize_message(b.sent[0], DiagnosticArray) == status
    got = tap.take()
    assert [i for i, _, _ in got] == [0, 1, 0]
    assert got[0][2] == b"\x00\x01raw" and got[2][2] == b"second"  # raw bytes as they were
    assert got[1][2] == b.sent[0]  # the bytes that went to DDS
    times = [t for _, t, _ in got]
    assert times == sorted(times) and times[0] > 0
    assert tap.take() == []  # taken once


def test_a_closed_tap_queues_nothing_and_stops_counting_as_a_listener():
    from geometry_msgs.msg import PoseWithCovarianceStamped

    from dmsmd_ros.ros.recording.tap import PublisherTap, listened, tapped

    tap = PublisherTap()
    pub = FakePublisher("/n/agent_0/estimate", PoseWithCovarianceStamped)
    assert tapped(pub, None) is pub
    tp = tapped(pub, tap)
    assert not listened(pub) and listened(tp)  # the recording listens, DDS does not
    tp.publish(b"one")
    tap.close()
    tp.publish(b"two")
    assert tap.take() == [] and pub.sent == [b"one", b"two"]
    assert not listened(tp)
    pub.subscribers = 1
    assert listened(tp) and listened(pub)


def test_a_foreign_publisher_on_a_tapped_topic_is_reported(tmp_path):
    """The driver records what its own nodes publish; another publisher on one of those topics
    is named in a warning (and in ``foreign_topics``) instead of silently missing from the file."""
    from diagnostic_msgs.msg import DiagnosticArray
    from mcap.reader import make_reader
    from rclpy.node import Node
    from rosutil import unique_namespace

    from dmsmd_ros.core.scenario import make_scenario
    from dmsmd_ros.ros.interfaces import qos, topics
    from dmsmd_ros.ros.localization.driver import run_simulation
    from dmsmd_ros.ros.recording.driver_recording import recorder_factory_for

    ns = unique_namespace("foreign")
    factory = recorder_factory_for(tmp_path / "f.mcap", ns, discovery_period=0.01)

    def intruder(context, scenario, ticker):
        node = Node("intruder", context=context, start_parameter_services=False, enable_rosout=False)
        node.create_publisher(DiagnosticArray, topics.status(ns, 1), qos.report_profile())
        return node

    res = run_simulation(make_scenario("line", 3), "marginal", 40, 1, namespace=ns, recorder_factory=factory,
                         extra_nodes=[intruder])
    assert res.steps == 40 and factory.error is None
    assert factory.recorder.foreign_topics == {topics.status(ns, 1)}
    with open(tmp_path / "f.mcap", "rb") as f:
        end = {m.name: m.metadata for m in make_reader(f).iter_metadata()}["dmsmd_end"]
    assert end["foreign_topics"] == topics.status(ns, 1)


@pytest.mark.parametrize("sim_time", [False, True])
def test_estimates_are_stamped_with_the_nodes_clock(sim_time):
    """The estimate's stamp takes a shortcut past ``get_clock().now()`` unless simulated time is
    on; with ``use_sim_time`` and no /clock yet, ROS time is 0."""
    import time

    import rclpy
    from rclpy.parameter import Parameter

    from dmsmd_ros.core.scenario import make_scenario
    from dmsmd_ros.ros.localization.agent_node import AgentNode

    context = rclpy.Context()
    rclpy.init(context=context)
    try:
        overrides = [Parameter("agent_id", value=0), Parameter("use_sim_time", value=sim_time)]
        node = AgentNode(scenario=make_scenario("line", 2), context=context, lightweight=True,
                         parameter_overrides=overrides)
        before = time.time_ns()
        stamp = node._now_ns()
        if sim_time:
            assert stamp == node.get_clock().now().nanoseconds == 0
        else:
            assert before <= stamp <= time.time_ns()
        node.destroy_node()
    finally:
        rclpy.try_shutdown(context=context)


def test_a_publisher_tapped_after_the_recorder_started_is_recorded(tmp_path):
    """The recorder makes a channel for every tapped publisher, also one tapped after it bound the tap."""
    import rclpy
    from mcap.reader import make_reader
    from rclpy.node import Node
    from rclpy.parameter import Parameter
    from rosutil import unique_namespace
    from std_msgs.msg import Float64MultiArray

    from dmsmd_ros.ros.interfaces import qos, topics
    from dmsmd_ros.ros.recording.output import resolve_output
    from dmsmd_ros.ros.recording.recorder import RecorderNode
    from dmsmd_ros.ros.recording.tap import PublisherTap

    ns = unique_namespace("late")
    context = rclpy.Context()
    rclpy.init(context=context)
    try:
        tap = PublisherTap()
        node = Node("publisher", context=context, start_parameter_services=False, enable_rosout=False)
        first = tap.wrap(node.create_publisher(Float64MultiArray, topics.marginal(ns, 0, 1), qos.data_profile(10)))
        rec = RecorderNode(output=resolve_output(tmp_path / "late.mcap"), namespace=ns, context=context,
                           lightweight=True, tap=tap, parameter_overrides=[Parameter("marker_rate", value=0.0)])
        first.publish(Float64MultiArray(data=[1.0]))
        late = tap.wrap(node.create_publisher(Float64MultiArray, topics.marginal(ns, 1, 0), qos.data_profile(10)))
        late.publish(Float64MultiArray(data=[2.0]))
        assert rec.drain() == 2
        stats = rec.close()
        rec.destroy_node()
        node.destroy_node()
    finally:
        rclpy.try_shutdown(context=context)
    assert stats.complete and stats.error is None
    with open(tmp_path / "late.mcap", "rb") as f:
        got = sorted(ch.topic for _, ch, _ in make_reader(f).iter_messages())
    assert got == sorted([topics.marginal(ns, 0, 1), topics.marginal(ns, 1, 0)])


def test_an_agent_beats_its_status_every_quarter_second_while_it_waits_else_every_second():
    """Beside the status of every status_every steps, an agent's unforced status goes out every
    0.25 s once it has taken no step or round for 0.25 s, and at least once a second while it steps
    (msg_schemas/status.md)."""
    import time

    import rclpy
    from rclpy.parameter import Parameter

    from dmsmd_ros.core.scenario import make_scenario
    from dmsmd_ros.ros.interfaces import wire
    from dmsmd_ros.ros.localization.agent_node import AgentNode

    context = rclpy.Context()
    rclpy.init(context=context)
    try:
        node = AgentNode(scenario=make_scenario("line", 2), context=context, lightweight=True,
                         parameter_overrides=[Parameter("agent_id", value=0)])
        sent: list[object] = []
        node._pub_status.publish = sent.append  # type: ignore[method-assign]
        now = time.monotonic()
        between = 0.5 * (wire.HEARTBEAT_PERIOD + wire.STEPPING_HEARTBEAT_PERIOD)
        node._last_status = now - between  # longer ago than the waiting beat, not the stepping one
        node.waits.step_started = now  # a step just now: stepping
        node._publish_status()
        assert sent == []
        node._publish_status(force=True)  # every status_every steps, at the start and the end
        assert len(sent) == 1
        node._last_status = now - between
        node.waits.step_started = now - 2 * wire.HEARTBEAT_PERIOD  # waiting
        node._publish_status()
        assert len(sent) == 2
        node._publish_status()  # the next beat only after the period
        assert len(sent) == 2
        node._last_status = now - 2 * wire.STEPPING_HEARTBEAT_PERIOD
        node.waits.step_started = time.monotonic()  # stepping, the last status over a second ago
        node._publish_status()
        assert len(sent) == 3
        node.destroy_node()
    finally:
        rclpy.try_shutdown(context=context)
