"""A planar pose as a ``geometry_msgs/PoseStamped`` carries it: the yaw as a unit quaternion about z.

A mapper reads the yaw back from the quaternion (:func:`quaternion_yaw`), so the batch runs that
a ROS run must equal use the yaw after that round trip (:func:`sent_yaw`).
"""

from __future__ import annotations

import math


def yaw_to_quaternion(yaw: float) -> tuple[float, float, float, float]:
    """``(x, y, z, w)`` of a rotation by ``yaw`` about z."""
    return 0.0, 0.0, math.sin(yaw / 2.0), math.cos(yaw / 2.0)


def quaternion_yaw(x: float, y: float, z: float, w: float) -> float:
    """The yaw of a unit quaternion (rotation about z first: ``atan2(2 (w z + x y), 1 - 2 (y^2 + z^2))``)."""
    return math.atan2(2.0 * (w * z + x * y), 1.0 - 2.0 * (y * y + z * z))


def sent_yaw(yaw: float) -> float:
    """The yaw a mapper reads back from the quaternion of ``yaw``."""
    return quaternion_yaw(*yaw_to_quaternion(float(yaw)))


__all__ = ["quaternion_yaw", "sent_yaw", "yaw_to_quaternion"]
