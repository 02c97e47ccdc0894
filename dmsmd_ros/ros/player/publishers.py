"""What the player publishes each kind of item as: message type, topic, QoS, encoder (one row per kind).

Frame items (:mod:`dmsmd_ros.datasets.playback`) go on data topics (reliable, ``qos_depth`` deep),
latched items on latched topics (transient local: a listener that joins later gets them):

==============  ==============================  =========================  ================================
kind            message                         topic                      encoder
==============  ==============================  =========================  ================================
pose            geometry_msgs/PoseStamped       ``robot_<i>/pose``         frame ``map``, the yaw as a quaternion
scan            sensor_msgs/LaserScan           ``robot_<i>/scan``         frame ``robot_<i>/laser``
verification    std_msgs/Float64MultiArray      ``robot_<i>/verification``  msg_schemas/map_verification.md
sightings       std_msgs/Float64MultiArray      ``robot_<i>/landmark_sightings``  msg_schemas/landmark_sightings.md
landmark_truth  geometry_msgs/PoseArray         ``world/landmark_truth``   one pose per landmark (frame ``map``)
==============  ==============================  =========================  ================================

A frame that holds a pose and a scan also gives, while anyone subscribes, the scan's returns in the map
frame as ``sensor_msgs/PointCloud2`` on ``robot_<i>/scan_points`` (for viewers; :func:`scan_points`).
"""

from __future__ import annotations

from collections.abc import Callable
from dataclasses import dataclass
from typing import Any

from geometry_msgs.msg import PoseArray, PoseStamped
from sensor_msgs.msg import LaserScan, PointCloud2

from ...datasets.playback import LandmarkTruth, Pose, Scan, Sightings, Verification
from ...mapping.lidar import LabelledPoints
from ...mapping.poses import sent_yaw, yaw_to_quaternion
from ..interfaces import landmark_wire, map_wire, topics, wire


@dataclass(frozen=True)
class Kind:
    """How items of one kind are published: ``encode(item, robot, stamp) -> message``."""

    msg_type: type
    topic: Callable[[str, int], str]
    encode: Callable[[Any, int, Any], Any]


def _pose(item: Pose, robot: int, stamp: Any) -> PoseStamped:
    return map_wire.encode_pose(item.x, item.y, yaw_to_quaternion(item.yaw), stamp)


def _scan(item: Scan, robot: int, stamp: Any) -> LaserScan:
    return map_wire.encode_scan(item.fields, item.ranges, stamp, f"robot_{robot}/laser")


def _verification(item: Verification, robot: int, stamp: Any) -> wire.Float64MultiArray:
    return map_wire.encode_verification(robot, LabelledPoints(item.xy, item.label))


def _sightings(item: Sightings, robot: int, stamp: Any) -> bytes:
    return landmark_wire.encode_sightings(item.robot, item.step, item.rows)


def _landmark_truth(item: LandmarkTruth, robot: int, stamp: Any) -> PoseArray:
    return wire.encode_truth(item.xy, stamp)


#: the kinds of frame items
FRAME_KINDS: dict[str, Kind] = {
    Pose.kind: Kind(PoseStamped, topics.robot_pose, _pose),
    Scan.kind: Kind(LaserScan, topics.robot_scan, _scan),
    Sightings.kind: Kind(wire.Float64MultiArray, topics.robot_landmark_sightings, _sightings),
}
#: the kinds of latched items
LATCHED_KINDS: dict[str, Kind] = {
    Verification.kind: Kind(wire.Float64MultiArray, topics.robot_verification, _verification),
    LandmarkTruth.kind: Kind(PoseArray, lambda ns, robot: topics.landmark_truth(ns), _landmark_truth),
}


def scan_points(items: tuple[Any, ...], stamp: Any) -> PointCloud2 | None:
    """The returns of a frame's scan from its pose, in the map frame (None: the frame has no pose and scan);
    the yaw as a mapper reads it back from the quaternion."""
    pose = next((it for it in items if isinstance(it, Pose)), None)
    scan = next((it for it in items if isinstance(it, Scan)), None)
    if pose is None or scan is None:
        return None
    points = scan.fields.points(scan.ranges.astype(float), pose.x, pose.y, sent_yaw(pose.yaw))
    return map_wire.encode_scan_points(points, stamp)


__all__ = ["FRAME_KINDS", "LATCHED_KINDS", "Kind", "scan_points"]
