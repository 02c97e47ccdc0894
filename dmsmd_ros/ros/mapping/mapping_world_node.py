"""The ``mapping_world`` executable: drives every robot along its trajectory and publishes its scans and poses.

Scan ``s`` of robot ``i`` is its training scan ``s mod K`` (lap after lap of the trajectory;
:mod:`dmsmd_ros.mapping.stream`), published as ``sensor_msgs/LaserScan`` (frame
``robot_<i>/laser``) with the ``geometry_msgs/PoseStamped`` of the same stamp (frame ``map``),
the pose first, and (while anyone subscribes) the scan's returns in the map frame as
``sensor_msgs/PointCloud2`` on ``robot_<i>/scan_points``, which viewers draw without TF.  Stamps
are the world's start time plus ``s * scan_period``.  The scans are a
pure function of (scenario, seed, robot, s): a restarted world serves the same stream.

* ``sync``: from each mapper's status (``scans`` it has turned into points, ``scans_used`` of
  which it has begun to step with), the world publishes that robot's scans up to
  ``scans_used + lookahead``, and sends them again from ``scans`` when the mapper reports that it
  waits for points for ``resend_after`` seconds (lost messages, a restarted world or mapper);
* ``async``: a timer at ``rate`` Hz publishes the next scan of every robot.

Latched: the true floor plan as ``nav_msgs/OccupancyGrid`` on ``<ns>/world/floor_plan`` and each
robot's verification points on ``<ns>/robot_<i>/verification`` (msg_schemas/map_verification.md),
so that a listener (the recorder, the report) can score every map.
"""

from __future__ import annotations

import sys
import time
from functools import partial

import rclpy
from geometry_msgs.msg import PoseStamped
from nav_msgs.msg import OccupancyGrid
from rclpy.node import Node
from sensor_msgs.msg import LaserScan, PointCloud2

from ...mapping.metrics import floor_plan_values, grid_centers
from ...mapping.scenario import MappingScenario
from ...mapping.stream import RobotScans, robot_scans, stream_points, verification_points, yaw_to_quaternion
from ..conventions import stop
from ..conventions.params import BOOL, DBL, INT, STR, ConfigurationError, ParameterTable, declare_all
from ..conventions.params import describe as _desc
from ..conventions.scenario_files import load_mapping
from ..interfaces import map_wire, qos, topics, wire
from ..network.modes import MODES
from ..network.serving import ServeAhead, consumer_matched, read_status
from ..network.ticker import Ticker, periodic
from ..recording.tap import PublisherTap, listened, tapped

MAPPING_WORLD_PARAMETERS: ParameterTable = {
    "scenario": ("", _desc("mapping scenario YAML file", STR, required=True)),
    "seed": (-1, _desc("data seed: range noise of the scans (-1: the scenario's data.seed)", INT,
                       int_range=(-1, 2**31 - 1))),
    "mode": ("sync", _desc("sync (serve each mapper's scans ahead of it) | async (timer at rate)", STR)),
    "rate": (10.0, _desc("async: scans per second and robot", DBL, float_range=(0.01, 10000.0))),
    "scan_period": (0.1, _desc("seconds between the stamps of a robot's consecutive scans", DBL,
                               float_range=(1e-6, 3600.0))),
    "lookahead": (20, _desc("sync: serve this many scans ahead of what each mapper has used", INT,
                            int_range=(1, 100000))),
    "resend_after": (1.0, _desc("sync: resend a mapper's scans when it waits for points this many seconds", DBL,
                                float_range=(0.01, 3600.0))),
    "laps": (0, _desc("drive each trajectory this many times (0: no limit)", INT, int_range=(0, 2**31 - 1))),
    "map_resolution": (0.2, _desc("cell size of the floor-plan OccupancyGrid in metres", DBL,
                                  float_range=(0.01, 100.0))),
    "qos_depth": (200, _desc("history depth of the scan and pose publishers", INT, int_range=(1, 100000))),
    "publish_truth": (True, _desc("publish the floor plan and the verification points (latched)", BOOL)),
    "publish_scan_points": (True, _desc("publish each scan's returns as a PointCloud2 in the map frame (for viewers; "
                                        "only while someone subscribes)", BOOL)),
}


def _polled(make, *args):
    """``make(*args)`` (one robot's scans or verification points: up to a second each), after a look at the
    stop flag: a signal while the world generates its data stops the start-up within one robot's share."""
    stop.poll()
    return make(*args)


class MappingWorldNode(Node):
    def __init__(
        self,
        *,
        node_name: str = "mapping_world",
        namespace: str = topics.DEFAULT_NAMESPACE,
        scenario: MappingScenario | None = None,
        parameter_overrides: list[rclpy.parameter.Parameter] | None = None,
        context: rclpy.context.Context | None = None,
        ticker: Ticker | None = None,
        tap: PublisherTap | None = None,
        scans: list[RobotScans] | None = None,
    ) -> None:
        super().__init__(node_name, namespace=namespace, context=context, parameter_overrides=parameter_overrides)
        self.params = p = declare_all(self, MAPPING_WORLD_PARAMETERS)
        if p["mode"] not in MODES:
            raise ConfigurationError(f"parameter mode {p['mode']!r} is unknown; choose sync or async")
        self.scenario = sc = scenario if scenario is not None else load_mapping(p["scenario"])
        if sc.recording is not None:
            raise ConfigurationError(f"scenario {sc.name!r} is a recorded log, not a floor to drive on: play it with "
                                     "the player executable (docs/real_data.md)")
        self.ns = self.get_namespace()  # the topics are relative names under it
        rel = topics.RELATIVE
        self.seed = sc.data.seed if int(p["seed"]) < 0 else int(p["seed"])
        n = sc.n_robots
        self.scans = scans if scans is not None else [_polled(robot_scans, sc, self.seed, i) for i in range(n)]
        self.fields = sc.scan_fields
        self.period_ns = round(float(p["scan_period"]) * 1e9)
        self.base_ns = time.time_ns()
        self.laps = int(p["laps"])
        self.lookahead = int(p["lookahead"])
        data_qos = qos.data_profile(int(p["qos_depth"]))
        self._pub_scan = [tapped(self.create_publisher(LaserScan, topics.robot_scan(rel, i), data_qos), tap)
                          for i in range(n)]
        self._pub_pose = [tapped(self.create_publisher(PoseStamped, topics.robot_pose(rel, i), data_qos), tap)
                          for i in range(n)]
        self._pub_points = [tapped(self.create_publisher(PointCloud2, topics.robot_scan_points(rel, i), data_qos),
                                   tap) for i in range(n)] if p["publish_scan_points"] else []
        self._pub_status = tapped(self.create_publisher(wire.DiagnosticArray, topics.world_status(rel),
                                                        qos.heartbeat_profile()), tap)
        self.server = ServeAhead(n, self.lookahead, float(p["resend_after"]))
        self._matched: set[int] = set()
        self.published = 0
        self.published_to = [0] * n  # scans published to each robot
        if p["publish_truth"]:
            self._publish_truth(tap, float(p["map_resolution"]))
        if p["mode"] == "sync":
            for i in range(n):
                self.create_subscription(wire.DiagnosticArray, topics.robot_status(rel, i),
                                         partial(self._on_status, i), qos.report_profile())
        else:
            self._next = 0
            periodic(self, ticker, 1.0 / float(p["rate"]), self._tick)
        periodic(self, ticker, 1.0, self._heartbeat)
        self._heartbeat()  # at once (latched): a run shorter than a second still tells its seed
        self.get_logger().info(f"mapping world: {n} robots, scans per lap {[len(s) for s in self.scans]}, "
                               f"seed {self.seed}, {p['mode']}")

    def _publish_truth(self, tap: PublisherTap | None, resolution: float) -> None:
        sc = self.scenario
        rel = topics.RELATIVE
        stamp = self.get_clock().now().to_msg()
        xs, ys = grid_centers(sc.layout.floor, resolution)
        self._pub_floor = tapped(self.create_publisher(OccupancyGrid, topics.floor_plan(rel),
                                                       qos.latched_profile()), tap)
        self._pub_floor.publish(map_wire.encode_grid(floor_plan_values(sc.layout.floor, xs, ys, resolution),
                                                     resolution, stamp, sc.layout.floor.origin))
        self._pub_verification = []
        for i, scans in enumerate(self.scans):
            pub = tapped(self.create_publisher(wire.Float64MultiArray, topics.robot_verification(rel, i),
                                               qos.latched_profile()), tap)
            size = len(stream_points(sc, scans))
            pub.publish(map_wire.encode_verification(i, _polled(verification_points, sc, self.seed, i, size)))
            self._pub_verification.append(pub)

    def stamp_of(self, s: int):
        from builtin_interfaces.msg import Time

        ns = self.base_ns + s * self.period_ns
        return Time(sec=ns // 1_000_000_000, nanosec=ns % 1_000_000_000)

    def publish_scan(self, robot: int, s: int) -> bool:
        """Publish scan ``s`` of ``robot`` (its pose first); False past the last lap."""
        scans = self.scans[robot]
        if self.laps and s >= self.laps * len(scans):
            return False
        k = s % len(scans)
        x, y, yaw = (float(v) for v in scans.poses[k])
        stamp = self.stamp_of(s)
        self._pub_pose[robot].publish(map_wire.encode_pose(x, y, yaw_to_quaternion(yaw), stamp))
        self._pub_scan[robot].publish(map_wire.encode_scan(self.fields, scans.ranges[k], stamp,
                                                           f"robot_{robot}/laser"))
        if self._pub_points and listened(self._pub_points[robot]):
            points = self.fields.points(scans.ranges[k].astype(float), x, y, yaw)
            self._pub_points[robot].publish(map_wire.encode_scan_points(points, stamp))
        self.published += 1
        self.published_to[robot] += 1
        return True

    def _ready(self, robot: int) -> bool:
        if robot in self._matched:
            return True
        if consumer_matched(self, [self._pub_scan[robot], self._pub_pose[robot]], f"mapper_{robot}"):
            self._matched.add(robot)
            return True
        return False

    def _on_status(self, robot: int, msg: wire.DiagnosticArray) -> None:
        try:
            self._serve(robot, msg)
        except Exception as exc:  # nothing may escape a callback
            self.get_logger().error(f"status of robot {robot} not handled: {type(exc).__name__}: {exc}", once=True)

    def _serve(self, robot: int, msg: wire.DiagnosticArray) -> None:
        st = read_status(msg)
        if st is None:
            self.get_logger().warning(f"unreadable status from robot {robot}", once=True)
            return
        if st.step < 0 or st.scans < 0 or not self._ready(robot):
            return
        top = self.server.target(robot, st, time.monotonic())
        sent = self.server.sent
        while sent[robot] < top and self.publish_scan(robot, sent[robot]):
            sent[robot] += 1

    def _tick(self) -> None:
        s = self._next
        for i in range(self.scenario.n_robots):
            self.publish_scan(i, s)
        self._next += 1

    def end_summary(self) -> str:
        """The executable's last log line: what the world published."""
        return (f"mapping world: {self.published} scans published to {self.scenario.n_robots} robots "
                f"({', '.join(map(str, self.published_to))}), seed {self.seed}")

    def _heartbeat(self) -> None:
        self._pub_status.publish(wire.encode_status(
            "dmsmd/mapping_world", self.get_clock().now().to_msg(),
            {"published": self.published, "robots": self.scenario.n_robots, "seed": self.seed,
             "mode": self.params["mode"], "scans_sent": ",".join(str(s) for s in self.server.sent)}))


USAGE = [
    "ros2 run dmsmd_ros mapping_world --ros-args -p scenario:=FILE [-p NAME:=VALUE ...]",
    "ros2 run dmsmd_ros mapping_world --ros-args --params-file FILE [-r __ns:=/NAMESPACE]",
]
ABOUT = """The synthetic floor of the distributed mapping example: it drives every robot of the mapping scenario
along its trajectory and publishes each scan (robot_<i>/scan, sensor_msgs/LaserScan) with its pose
(robot_<i>/pose), the true floor plan (world/floor_plan, latched) and each robot's verification points
(robot_<i>/verification, latched). The node is <namespace>/mapping_world, namespace /dmsmd unless remapped
(-r __ns:=/x); the scans are a pure function of (scenario, seed, robot), so a restarted world serves the same
stream."""
NOTES = """It runs until stopped (SIGINT or SIGTERM), or, with laps, serves each trajectory that many times. It
ends with one log line: scans published per robot, then stopped by SIG.... Exit status: 0 when stopped by
SIGINT or SIGTERM, 2 on bad parameters."""
EXAMPLES = [
    "ros2 run dmsmd_ros mapping_world --ros-args -p scenario:=scenarios/office_small.yaml",
]


def help_text() -> str:
    from ..conventions.params import help_text as render

    return render(usage=USAGE, about=ABOUT, table=MAPPING_WORLD_PARAMETERS, notes=NOTES, examples=EXAMPLES)


def main(args: list[str] | None = None) -> int:
    from ..conventions.runner import run_executable

    return run_executable(args, help_text, lambda argv: MappingWorldNode())


if __name__ == "__main__":
    sys.exit(main())
