"""The driver's recording tap: what the driver's own nodes publish, handed to the recorder in process.

In the single-process driver every dmsmd message is published by a node of the same process,
so the recorder need not listen on DDS for them: each publisher of the world and the agents
is wrapped in a :class:`TappedPublisher`, which publishes as before and also queues the
message's CDR bytes — exactly the bytes that go on the wire — for the recorder.  A second DDS
reader on every topic would cost every publish a delivery and the executor a take; the tap
costs an append (``python -m dmsmd_ros.bench ros`` measures recording with it).

Times: the tap stamps a message with the system clock when it is published, and the recorder
stores that as both log time and publish time (a DDS subscription would give the reception
and source times, microseconds apart in one process).  Messages published before the
recorder binds the tap (the world's latched ground truth) wait in the queue.  Messages that
*other* processes publish on a tapped topic are not recorded: the recorder warns when such a
publisher appears (``recorder`` records from outside, over DDS).
"""

from __future__ import annotations

import time
from dataclasses import dataclass
from typing import Any

from rclpy.publisher import Publisher
from rclpy.serialization import serialize_message


@dataclass(frozen=True)
class TappedTopic:
    """A tapped publisher's topic, type (``pkg/msg/Type``) and the QoS it offers."""

    name: str
    type_name: str
    qos: Any  # rclpy QoSProfile


def type_name_of(msg_type: type) -> str:
    """``std_msgs.msg.Float64MultiArray`` -> ``std_msgs/msg/Float64MultiArray``."""
    return f"{msg_type.__module__.split('.')[0]}/msg/{msg_type.__name__}"


class PublisherTap:
    """Queue of what the tapped publishers published, as ``(topic index, time ns, CDR bytes)``."""

    def __init__(self) -> None:
        self.topics: list[TappedTopic] = []
        self._queue: list[tuple[int, int, bytes]] = []
        self.open = True

    def wrap(self, pub: Publisher) -> TappedPublisher:
        self.topics.append(TappedTopic(pub.topic_name, type_name_of(pub.msg_type), pub.qos_profile))
        return TappedPublisher(pub, self, len(self.topics) - 1)

    def record(self, index: int, raw: bytes) -> None:
        if self.open:
            self._queue.append((index, time.time_ns(), raw))

    def take(self) -> list[tuple[int, int, bytes]]:
        """Everything queued since the last take, in publishing order."""
        out, self._queue = self._queue, []
        return out

    def close(self) -> None:
        """Stop queueing (the recording has ended); what is queued is dropped."""
        self.open = False
        self._queue = []


class TappedPublisher:
    """Publishes through the rclpy ``Publisher`` and hands every message to its tap (what the
    nodes use of a publisher: ``publish``, ``get_subscription_count``, and the ``topic_name`` and
    ``qos_profile`` the start-up guards compare with the ROS graph)."""

    __slots__ = ("_index", "publisher", "tap")

    def __init__(self, publisher: Publisher, tap: PublisherTap, index: int) -> None:
        self.publisher = publisher
        self.tap = tap
        self._index = index

    def publish(self, msg: Any) -> None:
        """Publish ``msg`` (a message or its CDR bytes) and queue its bytes; a message is
        serialized once, here, and published as those bytes."""
        raw = msg if isinstance(msg, bytes) else serialize_message(msg)
        self.publisher.publish(raw)
        self.tap.record(self._index, raw)

    def get_subscription_count(self) -> int:
        return self.publisher.get_subscription_count()

    @property
    def topic_name(self) -> str:
        return self.publisher.topic_name

    @property
    def qos_profile(self) -> Any:
        return self.publisher.qos_profile


def tapped(pub: Publisher, tap: PublisherTap | None) -> Publisher | TappedPublisher:
    """``pub`` wrapped by ``tap``, or ``pub`` itself without one."""
    return pub if tap is None else tap.wrap(pub)


def listened(pub: Publisher | TappedPublisher) -> bool:
    """Whether anyone takes what ``pub`` publishes: a recording tap or a DDS subscription (agents
    compute their estimates only while someone listens)."""
    if type(pub) is TappedPublisher and pub.tap.open:
        return True
    return pub.get_subscription_count() > 0
