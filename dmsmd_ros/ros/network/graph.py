"""The ROS graph as the start-up guards need it: has a given node's subscription matched?

``Publisher.get_subscription_count()`` counts every matched subscriber, so a stray
``ros2 topic echo`` on a neighbour's topic would look like the neighbour.  A publisher
is ready for a node when the graph shows a subscription of that node (its name *and* its
namespace: the agents of one network share the namespace of their topics) on the topic
and the publisher has matched every QoS-compatible subscription the graph shows (the
graph and the matching come from the same discovery, so the named node's own
subscription is among those matched).
"""

from __future__ import annotations

from rclpy.node import Node
from rclpy.publisher import Publisher
from rclpy.qos import QoSCompatibility, qos_check_compatible


def subscriber_matched(node: Node, publisher: Publisher, subscriber_node: str, namespace: str | None = None) -> bool:
    """True once node ``subscriber_node`` of ``namespace`` (default: ``node``'s) has a subscription on
    the publisher's topic that has matched."""
    matched = publisher.get_subscription_count()
    if matched == 0:
        return False
    ns = node.get_namespace() if namespace is None else namespace
    infos = node.get_subscriptions_info_by_topic(publisher.topic_name)
    if not any(info.node_name == subscriber_node and info.node_namespace == ns for info in infos):
        return False
    compatible = sum(
        1 for info in infos
        if qos_check_compatible(publisher.qos_profile, info.qos_profile)[0] != QoSCompatibility.ERROR
    )
    return matched >= compatible
