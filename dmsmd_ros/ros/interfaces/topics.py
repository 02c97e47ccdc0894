"""Topic names — one scheme for every dmsmd topic (docs/ros.md, "Topics").

The nodes create their topics as *relative* names, so a topic lives under the node's
namespace (``/dmsmd`` unless remapped with ``--ros-args -r __ns:=/x``, or set by a launch file)::

    agent_<i>/to_<j>        std_msgs/Float64MultiArray          i's message to neighbour j
    agent_<i>/measurements  std_msgs/Float64MultiArray          world -> i, z_ij and R_ij of one step
    agent_<i>/start_to_<j>  std_msgs/Float64MultiArray          before step 0: the start's tables i holds, to j
    agent_<i>/range         sensor_msgs/Range                   a driver (or the world) -> i, one reading
    agent_<i>/bearing       geometry_msgs/Vector3Stamped        ... a direction to a neighbour
    agent_<i>/relative      geometry_msgs/PointStamped          ... where a neighbour is seen from i
    agent_<i>/relative_covariance  geometry_msgs/PoseWithCovarianceStamped   ... with its covariance
    agent_<i>/estimate      geometry_msgs/PoseWithCovarianceStamped   i's own position (frame map)
    agent_<i>/status        diagnostic_msgs/DiagnosticArray     step, counters
    world/ground_truth      geometry_msgs/PoseArray             true positions (latched)
    world/status            diagnostic_msgs/DiagnosticArray     world heartbeat
    viz/markers             visualization_msgs/MarkerArray      ellipses and truth (recorder)

The mapping robots (``mapper``, ``mapping_world``; docs/mapping.md, "With ROS")::

    robot_<i>/scan          sensor_msgs/LaserScan               world (or the robot) -> mapper i
    robot_<i>/scan_points   sensor_msgs/PointCloud2             world: the scan's returns (frame map), for viewers
    robot_<i>/pose          geometry_msgs/PoseStamped           world (or the robot) -> mapper i, frame map
    robot_<i>/to_<j>        std_msgs/Float64MultiArray          i's diagonal marginal to neighbour j
    robot_<i>/map           nav_msgs/OccupancyGrid              i's map (frame map)
    robot_<i>/status        diagnostic_msgs/DiagnosticArray     step, scans, counters
    robot_<i>/verification  std_msgs/Float64MultiArray          world: i's verification points (latched)
    world/floor_plan        nav_msgs/OccupancyGrid              world: the true floor plan (latched)

The landmark robots (``landmark_agent``, the ``player`` of an MR.CLAM dataset; docs/mrclam.md, "With ROS")::

    robot_<i>/pose                   geometry_msgs/PoseStamped        player -> i: the robot's pose at each window's end
    robot_<i>/landmark_sightings     std_msgs/Float64MultiArray       player -> i: one window's sightings
    robot_<i>/status                 diagnostic_msgs/DiagnosticArray  i's step, frames taken in, counters
    landmark_agent_<i>/to_<j>        std_msgs/Float64MultiArray       i's marginal to neighbour j (landmark ids)
    landmark_agent_<i>/landmarks     std_msgs/Float64MultiArray       i's landmark means and covariances
    landmark_agent_<i>/landmark_markers  visualization_msgs/MarkerArray   the same as points and 2-sigma ellipses
    world/landmark_truth             geometry_msgs/PoseArray          player: the true landmarks (latched)

Every function takes the namespace first: ``""`` gives the relative name (what the nodes
use), a namespace gives the absolute name (``marginal("/dmsmd", 3, 4) == "/dmsmd/agent_3/to_4"``,
what ``ros2 topic echo`` and the test listeners use).
"""

from __future__ import annotations

import re
from dataclasses import dataclass

from ...core.readings import INPUTS

DEFAULT_NAMESPACE = "/dmsmd"
RELATIVE = ""  # the namespace argument that gives relative names

_NS_RE = re.compile(r"^(/[A-Za-z][A-Za-z0-9_]*)+$")


def check_namespace(ns: str) -> str:
    if ns != "/" and not _NS_RE.match(ns):
        raise ValueError(f"namespace {ns!r} must look like /name or /a/b (letters, digits, underscores)")
    return ns


def _join(ns: str, rel: str) -> str:
    if not ns:
        return rel
    return f"{ns.rstrip('/')}/{rel}"


def marginal(ns: str, sender: int, receiver: int) -> str:
    return _join(ns, f"agent_{sender}/to_{receiver}")


def start(ns: str, sender: int, receiver: int) -> str:
    """The start's exchange before step 0 (msg_schemas/start.md)."""
    return _join(ns, f"agent_{sender}/start_to_{receiver}")


def measurements(ns: str, agent: int) -> str:
    return _join(ns, f"agent_{agent}/measurements")


def sensor(ns: str, agent: int, input_name: str) -> str:
    """Agent i's readings of one input (``input: sensors``, :data:`dmsmd_ros.core.readings.INPUTS`):
    ``agent_<i>/range``, ``agent_<i>/bearing``, ``agent_<i>/relative``, ``agent_<i>/relative_covariance``."""
    if input_name not in INPUTS:
        raise ValueError(f"unknown sensor input {input_name!r}")
    return _join(ns, f"agent_{agent}/{input_name}")


def estimate(ns: str, agent: int) -> str:
    return _join(ns, f"agent_{agent}/estimate")


def status(ns: str, agent: int) -> str:
    return _join(ns, f"agent_{agent}/status")


def ground_truth(ns: str) -> str:
    return _join(ns, "world/ground_truth")


def world_status(ns: str) -> str:
    return _join(ns, "world/status")


def markers(ns: str) -> str:
    return _join(ns, "viz/markers")


def robot_scan(ns: str, robot: int) -> str:
    return _join(ns, f"robot_{robot}/scan")


def robot_scan_points(ns: str, robot: int) -> str:
    return _join(ns, f"robot_{robot}/scan_points")


def robot_pose(ns: str, robot: int) -> str:
    return _join(ns, f"robot_{robot}/pose")


def map_marginal(ns: str, sender: int, receiver: int) -> str:
    return _join(ns, f"robot_{sender}/to_{receiver}")


def robot_map(ns: str, robot: int) -> str:
    return _join(ns, f"robot_{robot}/map")


def robot_status(ns: str, robot: int) -> str:
    return _join(ns, f"robot_{robot}/status")


def robot_verification(ns: str, robot: int) -> str:
    return _join(ns, f"robot_{robot}/verification")


def robot_landmark_sightings(ns: str, robot: int) -> str:
    """The player's landmark sightings of one robot, a message per time window (msg_schemas/landmark_sightings.md)."""
    return _join(ns, f"robot_{robot}/landmark_sightings")


def landmark_truth(ns: str) -> str:
    """The true landmark positions (latched ``geometry_msgs/PoseArray``)."""
    return _join(ns, "world/landmark_truth")


def landmark_marginal(ns: str, sender: int, receiver: int) -> str:
    """A landmark robot's marginal to a neighbour (msg_schemas/marginal.md, over landmark ids)."""
    return _join(ns, f"landmark_agent_{sender}/to_{receiver}")


def landmark_estimate(ns: str, robot: int) -> str:
    """A landmark robot's marginals of every landmark it holds (msg_schemas/landmark_estimate.md)."""
    return _join(ns, f"landmark_agent_{robot}/landmarks")


def landmark_markers(ns: str, robot: int) -> str:
    """The same as a ``visualization_msgs/MarkerArray``: points and 2-sigma ellipses (RViz, Foxglove)."""
    return _join(ns, f"landmark_agent_{robot}/landmark_markers")


def floor_plan(ns: str) -> str:
    return _join(ns, "world/floor_plan")


@dataclass(frozen=True)
class TopicRole:
    role: str  # marginal | measurements | estimate | status | ground_truth | world_status | markers
    #            sensor inputs: sensor_range | sensor_bearing | sensor_relative | sensor_relative_covariance
    #            mapping: map_marginal | scan | scan_points | pose | map | robot_status | verification
    #            | floor_plan
    #            landmark robots: landmark_sightings | landmark_truth | landmark_marginal | landmark_estimate
    #            | landmark_markers (and pose, robot_status)
    agent: int | None = None
    receiver: int | None = None


_AGENT_RE = re.compile(r"^/agent_(\d+)/(to_(\d+)|measurements|estimate|status|"
                       + "|".join(sorted(INPUTS, key=len, reverse=True)) + ")$")
_ROBOT_RE = re.compile(r"^/robot_(\d+)/(to_(\d+)|scan|scan_points|pose|map|status|verification|landmark_sightings)$")
_LANDMARK_RE = re.compile(r"^/landmark_agent_(\d+)/(to_(\d+)|landmarks|landmark_markers)$")
_ROBOT_ROLES = {"scan": "scan", "scan_points": "scan_points", "pose": "pose", "map": "map", "status": "robot_status",
                "verification": "verification", "landmark_sightings": "landmark_sightings"}
_LANDMARK_ROLES = {"landmarks": "landmark_estimate", "landmark_markers": "landmark_markers"}


def parse(ns: str, topic: str) -> TopicRole | None:
    """The role of a dmsmd topic under the absolute namespace ``ns`` (None if it is not one)."""
    prefix = ns.rstrip("/")
    if not topic.startswith(prefix + "/"):
        return None
    rest = topic[len(prefix):]
    if rest == "/world/ground_truth":
        return TopicRole("ground_truth")
    if rest == "/world/status":
        return TopicRole("world_status")
    if rest == "/viz/markers":
        return TopicRole("markers")
    if rest == "/world/floor_plan":
        return TopicRole("floor_plan")
    if rest == "/world/landmark_truth":
        return TopicRole("landmark_truth")
    lm = _LANDMARK_RE.match(rest)
    if lm:
        if lm.group(3) is not None:
            return TopicRole("landmark_marginal", int(lm.group(1)), int(lm.group(3)))
        return TopicRole(_LANDMARK_ROLES[lm.group(2)], int(lm.group(1)))
    r = _ROBOT_RE.match(rest)
    if r:
        if r.group(3) is not None:
            return TopicRole("map_marginal", int(r.group(1)), int(r.group(3)))
        return TopicRole(_ROBOT_ROLES[r.group(2)], int(r.group(1)))
    m = _AGENT_RE.match(rest)
    if not m:
        return None
    agent = int(m.group(1))
    if m.group(3) is not None:
        return TopicRole("marginal", agent, int(m.group(3)))
    if m.group(2) in INPUTS:
        return TopicRole(sensor_role(m.group(2)), agent)
    return TopicRole(m.group(2), agent)


def sensor_role(input_name: str) -> str:
    """The role of an input's topic: ``sensor_<input>``."""
    return f"sensor_{input_name}"
