"""The ROS message classes that the wire modules build and read, or None where ROS is not installed.

The report reads recordings with the agents' own checks (:mod:`.wire`, :mod:`.map_wire`) and without
ROS: it passes them the recorded CDR bytes, so only the byte-level functions run, and those need no
message class. Everything that builds or reads a message object runs inside a ROS node, where the
imports below succeed.
"""

from __future__ import annotations

try:
    from diagnostic_msgs.msg import DiagnosticArray, DiagnosticStatus, KeyValue
    from geometry_msgs.msg import PointStamped, Pose, PoseArray, PoseStamped, PoseWithCovarianceStamped, Vector3Stamped
    from nav_msgs.msg import OccupancyGrid
    from sensor_msgs.msg import LaserScan, PointCloud2, PointField, Range
    from std_msgs.msg import Float64MultiArray
except ImportError:  # the report without ROS
    DiagnosticArray = DiagnosticStatus = KeyValue = None  # type: ignore[assignment,misc]
    Pose = PoseArray = PoseStamped = PoseWithCovarianceStamped = None  # type: ignore[assignment,misc]
    PointStamped = Vector3Stamped = Range = None  # type: ignore[assignment,misc]
    OccupancyGrid = LaserScan = PointCloud2 = PointField = Float64MultiArray = None  # type: ignore[assignment,misc]

__all__ = ["DiagnosticArray", "DiagnosticStatus", "Float64MultiArray", "KeyValue", "LaserScan", "OccupancyGrid",
           "PointCloud2", "PointField", "PointStamped", "Pose", "PoseArray", "PoseStamped", "PoseWithCovarianceStamped",
           "Range", "Vector3Stamped"]
