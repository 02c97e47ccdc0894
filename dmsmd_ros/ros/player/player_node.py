"""The ``player`` executable: a recorded data set published as every robot's sensor messages.

(An MR.CLAM dataset directory plays as the landmark robots' input: :mod:`dmsmd_ros.datasets.mrclam_playback`.)

The player plays a **source** (:mod:`dmsmd_ros.datasets.playback`): every robot's frames — for a
recorded mapping scenario (:mod:`dmsmd_ros.mapping.playback`) a robot's training scans, each its
``geometry_msgs/PoseStamped`` then its ``sensor_msgs/LaserScan`` with one stamp — on the topics the
consumers read (``robot_<i>/pose``, ``robot_<i>/scan``: what the ``mapper`` nodes subscribe to), and
once, latched, what a listener needs to score the run (``robot_<i>/verification``: the held-out
points).  Two paces (parameter ``mode``):

* ``timed``: frame ``s`` of robot ``i`` at its play time divided by ``rate`` after the start (every
  robot starts at once, lap after lap; :func:`~dmsmd_ros.datasets.playback.play_time`), the start
  once every consumer's subscriptions have matched (or after ``start_timeout``);
* ``sync``: as fast as the consumers take the frames — from each consumer's status, up to
  ``lookahead`` frames ahead of what it has begun to use, sent again when it waits for data for
  ``resend_after`` seconds (:mod:`..network.serving`, as ``mapping_world`` serves in sync mode).

Stamps are the player's start time plus the play time in both paces, so a frame is the same
message whatever the pace.  The player's heartbeat goes to ``world/status`` (latched; the recorder
and the report read the data's origin from it).  It leaves (``exit_when_done``) once every consumer
has reported finished, or once ``laps`` laps are played (timed) or taken in (sync).  The log is read
and checked when the player starts (one line naming the file and the line, exit code 2).
"""

from __future__ import annotations

import argparse
import sys
import time
from typing import Any

import rclpy
from builtin_interfaces.msg import Time
from rclpy.node import Node
from sensor_msgs.msg import PointCloud2

from ...datasets.playback import Source, play_time
from ..conventions.params import BOOL, DBL, INT, STR, ConfigurationError, ParameterTable, declare_all
from ..conventions.params import describe as _desc
from ..conventions.scenario_files import load_mapping
from ..interfaces import qos, topics, wire
from ..network.serving import ServeAhead, consumer_matched, read_status
from ..network.ticker import Ticker, periodic
from ..recording.tap import PublisherTap, listened, tapped
from .publishers import FRAME_KINDS, LATCHED_KINDS, scan_points

#: the paces of the player (parameter ``mode``)
PLAYER_MODES = ("timed", "sync")
#: seconds between two looks of the timed pace at what is due (frames are late by at most this)
TIMED_TICK = 0.005

PLAYER_PARAMETERS: ParameterTable = {
    "scenario": ("", _desc("data set (required): a mapping scenario YAML with a source section (a recorded log), "
                           "or an MR.CLAM dataset directory (Barcodes.dat, RobotN_*.dat)", STR, required=True)),
    "data_dir": ("", _desc("directory a relative source.path is resolved against (default: $DMSMD_DATA_DIR, "
                           "else the scenario file's directory)", STR)),
    "mode": ("timed", _desc("timed (the log's own timing, scaled by rate) | sync (as fast as the consumers take "
                            "the frames)", STR)),
    "rate": (1.0, _desc("timed: play at this multiple of the log's own timing", DBL, float_range=(0.001, 1e6))),
    "lookahead": (20, _desc("sync: serve this many frames ahead of what each consumer has begun to use", INT,
                            int_range=(1, 100000))),
    "resend_after": (1.0, _desc("sync: resend a consumer's frames when it waits for data this many seconds", DBL,
                                float_range=(0.01, 3600.0))),
    "laps": (0, _desc("play each robot's frames this many times (0: until every consumer has finished)", INT,
                      int_range=(0, 2**31 - 1))),
    "start_timeout": (10.0, _desc("timed: seconds to wait for every consumer's subscriptions before playing", DBL,
                                  float_range=(0.0, 3600.0))),
    "qos_depth": (200, _desc("history depth of the frame publishers", INT, int_range=(1, 100000))),
    "publish_verification": (True, _desc("publish each robot's held-out points (latched), for the recorder and "
                                         "the report", BOOL)),
    "publish_scan_points": (True, _desc("publish each scan's returns as a PointCloud2 in the map frame (for "
                                        "viewers; only while someone subscribes)", BOOL)),
    "window": (1.0, _desc("an MR.CLAM dataset: seconds per time window (one frame of sightings per robot and "
                          "window; the landmark robots' window)", DBL, float_range=(0.001, 3600.0))),
    "exit_when_done": (True, _desc("leave once every consumer has finished, or once laps laps are played", BOOL)),
}


def is_mrclam(path: str) -> bool:
    """Whether ``path`` is an MR.CLAM dataset directory (it holds ``Barcodes.dat``, gzipped or plain)."""
    from pathlib import Path

    d = Path(path)
    return d.is_dir() and any((d / name).is_file() for name in ("Barcodes.dat", "Barcodes.dat.gz"))


def open_source(path: str, data_dir: str = "", window: float = 1.0) -> Source:
    """The source of a data set (a ConfigurationError of one line otherwise): a mapping scenario with a
    ``source`` section plays as :class:`~dmsmd_ros.mapping.playback.RecordedMappingSource`, an MR.CLAM
    dataset directory as :class:`~dmsmd_ros.datasets.mrclam_playback.MrclamSource` (windows of
    ``window`` seconds; a bad file raises its one-line DataFileError)."""
    from ...mapping.playback import RecordedMappingSource

    if is_mrclam(path):
        from ...datasets.mrclam_playback import MrclamSource
        from ...datasets.mrclam_problem import landmark_problem

        return MrclamSource(landmark_problem(path, window=window))
    sc = load_mapping(path, data_dir)
    if sc.recording is None:
        raise ConfigurationError(f"scenario {path!r} has no source section (a recorded log): its robots are served "
                                 "by mapping_world")
    return RecordedMappingSource(sc)


class PlayerNode(Node):
    """Plays ``source`` (the single-process driver passes it; the executable opens parameter ``scenario``)."""

    def __init__(
        self,
        *,
        node_name: str = "player",
        namespace: str = topics.DEFAULT_NAMESPACE,
        source: Source | None = None,
        parameter_overrides: list[rclpy.parameter.Parameter] | None = None,
        context: rclpy.context.Context | None = None,
        ticker: Ticker | None = None,
        tap: PublisherTap | None = None,
        lightweight: bool = False,
    ) -> None:
        super().__init__(node_name, namespace=namespace, context=context, parameter_overrides=parameter_overrides,
                         start_parameter_services=not lightweight, enable_rosout=not lightweight)
        self.params = p = declare_all(self, PLAYER_PARAMETERS)
        if p["mode"] not in PLAYER_MODES:
            raise ConfigurationError(f"parameter mode {p['mode']!r} is unknown; choose timed or sync")
        self.mode = p["mode"]
        self.source = src = source if source is not None else open_source(p["scenario"], p["data_dir"],
                                                                              float(p["window"]))
        n = src.robots
        rel = topics.RELATIVE
        self.laps = int(p["laps"])
        self.rate = float(p["rate"])
        self._times = [src.times(i) for i in range(n)]
        self.base_ns = time.time_ns()
        data_qos = qos.data_profile(int(p["qos_depth"]))
        kinds = [tuple(it.kind for it in src.frame(i, 0)) for i in range(n)]
        for i, ks in enumerate(kinds):
            unknown = sorted(set(ks) - set(FRAME_KINDS))
            if unknown:
                raise ConfigurationError(f"source {src.name!r}: robot {i}'s frames hold items of kind {unknown[0]!r}, "
                                         f"which the player does not publish (it publishes {sorted(FRAME_KINDS)})")
        self._pubs: list[dict[str, Any]] = [
            {k: tapped(self.create_publisher(FRAME_KINDS[k].msg_type, FRAME_KINDS[k].topic(rel, i), data_qos), tap)
             for k in kinds[i]} for i in range(n)]
        self._pub_points = [tapped(self.create_publisher(PointCloud2, topics.robot_scan_points(rel, i), data_qos),
                                   tap) for i in range(n)] if p["publish_scan_points"] else []
        self._pub_status = tapped(self.create_publisher(wire.DiagnosticArray, topics.world_status(rel),
                                                        qos.heartbeat_profile()), tap)
        self._latched: list[Any] = []
        if p["publish_verification"]:
            self._publish_latched(tap)
        self.server = ServeAhead(n, int(p["lookahead"]), float(p["resend_after"]))
        self.sent = self.server.sent  # next frame number to publish to each robot (both paces)
        self._matched: set[int] = set()
        self._taken = [0] * n  # frames each consumer has taken in (its status)
        self.finished: set[int] = set()
        self.published = 0
        self.done = False
        self._created = time.monotonic()
        self.started_at: float | None = None  # timed: when the play began (monotonic)
        self.started_ns = 0  # ... and on the system clock (ns; in the heartbeat)
        for i in range(n):
            self.create_subscription(wire.DiagnosticArray, topics.robot_status(rel, i),
                                     lambda msg, i=i: self._on_status(i, msg), qos.report_profile())
        if self.mode == "timed":
            periodic(self, ticker, TIMED_TICK, self._timed_tick)
        periodic(self, ticker, 1.0, self._heartbeat)
        self._heartbeat()  # at once (latched)
        hello = (f"player {src.name}: {n} robots, frames per lap {[src.frames(i) for i in range(n)]}, {self.mode}"
                 + (f" at {self.rate:g}x" if self.mode == "timed" else ""))
        (self.get_logger().debug if lightweight else self.get_logger().info)(hello)

    # ---- what is published -----------------------------------------------------
    def _publish_latched(self, tap: PublisherTap | None) -> None:
        stamp = self.stamp_of(0, 0)
        for i in range(self.source.robots):
            for item in self.source.latched(i):
                kind = LATCHED_KINDS.get(item.kind)
                if kind is None:
                    raise ConfigurationError(f"source {self.source.name!r}: a latched item of kind {item.kind!r}, "
                                             "which the player does not publish (it publishes "
                                             f"{sorted(LATCHED_KINDS)})")
                pub = tapped(self.create_publisher(kind.msg_type, kind.topic(topics.RELATIVE, i),
                                                   qos.latched_profile()), tap)
                pub.publish(kind.encode(item, i, stamp))
                self._latched.append(pub)

    def stamp_of(self, robot: int, s: int) -> Time:
        """The stamp of frame ``s`` of ``robot``: the player's start time plus the frame's play time."""
        ns = self.base_ns + round(play_time(self.source, robot, s, self._times[robot]) * 1e9)
        return Time(sec=ns // 1_000_000_000, nanosec=ns % 1_000_000_000)

    def limit(self, robot: int) -> int | None:
        """Frames of ``robot`` in ``laps`` laps (None: no limit)."""
        return self.laps * self.source.frames(robot) if self.laps else None

    def publish_frame(self, robot: int, s: int) -> bool:
        """Publish frame ``s`` of ``robot``, its items in order; False past the last lap."""
        top = self.limit(robot)
        if top is not None and s >= top:
            return False
        items = self.source.frame(robot, s % self.source.frames(robot))
        stamp = self.stamp_of(robot, s)
        pubs = self._pubs[robot]
        for item in items:
            pubs[item.kind].publish(FRAME_KINDS[item.kind].encode(item, robot, stamp))
        if self._pub_points and listened(self._pub_points[robot]):
            cloud = scan_points(items, stamp)
            if cloud is not None:
                self._pub_points[robot].publish(cloud)
        self.published += 1
        return True

    # ---- consumers -----------------------------------------------------------
    def _ready(self, robot: int) -> bool:
        if robot in self._matched:
            return True
        if consumer_matched(self, list(self._pubs[robot].values()), f"{self.source.consumer}_{robot}"):
            self._matched.add(robot)
            return True
        return False

    def _on_status(self, robot: int, msg: wire.DiagnosticArray) -> None:
        try:
            st = read_status(msg)
            if st is None:
                self.get_logger().warning(f"unreadable status from robot {robot}", once=True)
                return
            if st.finished:
                self.finished.add(robot)
            self._taken[robot] = st.scans
            if self.mode == "sync" and st.step >= 0 and st.scans >= 0 and self._ready(robot):
                top = self.server.target(robot, st, time.monotonic())
                while self.sent[robot] < top and self.publish_frame(robot, self.sent[robot]):
                    self.sent[robot] += 1
            self._check_done()
        except Exception as exc:  # nothing may escape a callback
            self.get_logger().error(f"status of robot {robot} not handled: {type(exc).__name__}: {exc}", once=True)

    # ---- timed pace ----------------------------------------------------------
    def _timed_tick(self) -> None:
        try:
            now = time.monotonic()
            if self.started_at is None:
                n = self.source.robots
                ready = all(self._ready(i) for i in range(n))
                if not ready and now - self._created < float(self.params["start_timeout"]):
                    return
                if not ready:
                    self.get_logger().warning("not every consumer is listening yet; playing anyway")
                self.started_at = now = time.monotonic()  # both clocks read together
                self.started_ns = time.time_ns()
                self._heartbeat()
            elapsed = (now - self.started_at) * self.rate
            for i in range(self.source.robots):
                times = self._times[i]
                while play_time(self.source, i, self.sent[i], times) <= elapsed and \
                        self.publish_frame(i, self.sent[i]):
                    self.sent[i] += 1
            self._check_done()
        except Exception as exc:  # nothing may escape a callback
            self.get_logger().error(f"timed play failed: {type(exc).__name__}: {exc}", once=True)

    # ---- the end -------------------------------------------------------------
    def _check_done(self) -> None:
        n = self.source.robots
        if len(self.finished) >= n:
            self.done = True
        elif self.laps:
            served = self.sent if self.mode == "timed" else self._taken
            self.done = all(served[i] >= self.limit(i) for i in range(n))  # type: ignore[operator]

    def _heartbeat(self) -> None:
        self._pub_status.publish(wire.encode_status(
            "dmsmd/player", self.get_clock().now().to_msg(),
            {"player": self.source.name, "published": self.published, "robots": self.source.robots,
             "mode": self.mode, "rate": self.rate, "frames_sent": ",".join(str(s) for s in self.sent),
             "consumers_finished": len(self.finished), "base_ns": self.base_ns, "started_ns": self.started_ns}))

    def end_summary(self) -> str:
        return (f"player {self.source.name}: {self.published} frames published to {self.source.robots} robots "
                f"({self.mode}), {len(self.finished)} of {self.source.robots} consumers finished")


# ---------------------------------------------------------------------------
# the executable

USAGE = [
    "ros2 run dmsmd_ros player SCENARIO [--rate R | --sync] [--data-dir DIR] [--ros-args -p NAME:=VALUE ...]",
    "ros2 run dmsmd_ros player --ros-args -p scenario:=FILE [-p mode:=sync] [-p rate:=R] [-r __ns:=/NAMESPACE]",
]
ABOUT = """Publishes a recorded data set as every robot's sensor messages, on the topics the mapper nodes read:
for a recorded mapping scenario (a source section: a Carmen log split among robots) each robot's training
scans as geometry_msgs/PoseStamped and sensor_msgs/LaserScan on <ns>/robot_<i>/pose and <ns>/robot_<i>/scan,
and, latched, its held-out points on <ns>/robot_<i>/verification. Timed: at the log's own timing scaled by
rate, every robot from the start of its stretch at once, lap after lap. Sync: as fast as the mappers take the
scans, from their status. An MR.CLAM dataset directory (Barcodes.dat, RobotN_*.dat) plays as the landmark
robots' input: per robot and window of `window` seconds its pose on <ns>/robot_<i>/pose and its sightings on
<ns>/robot_<i>/landmark_sightings (msg_schemas/landmark_sightings.md), the landmark truth latched on
<ns>/world/landmark_truth; the consumers are the landmark_agent nodes (docs/mrclam.md, "With ROS")."""
NOTES = """SCENARIO, --rate R, --sync and --data-dir DIR stand for -p scenario:=SCENARIO, -p rate:=R,
-p mode:=sync and -p data_dir:=DIR; give each once. Stamps are the player's start time plus each frame's
time in the log (from the robot's first frame), whatever the pace. Integers are accepted for double
parameters.

With exit_when_done (the default) the player leaves once every mapper has reported finished, or once laps
laps are played (timed) or taken in (sync); it ends with one log line: frames published, mappers finished.

Exit status: 0 when done or stopped by SIGINT or SIGTERM, 2 on bad parameters or a bad log (one line naming
the file and the line)."""
EXAMPLES = [
    "ros2 run dmsmd_ros player scenarios/intel7.yaml --data-dir DIR --rate 20",
    "ros2 run dmsmd_ros player DIR/mrclam6 --sync",
    "ros2 run dmsmd_ros player --ros-args -p scenario:=scenarios/intel7.yaml -p data_dir:=DIR -p mode:=sync",
]

#: command-line option -> the parameter it stands for
_OPTIONS = {"scenario": "scenario", "rate": "rate", "sync": "mode", "data_dir": "data_dir"}


def help_text() -> str:
    from ..conventions.params import help_text as render

    return render(usage=USAGE, about=ABOUT, table=PLAYER_PARAMETERS, notes=NOTES, examples=EXAMPLES)


class UsageError(ValueError):
    """A command line the player does not accept."""


class _Parser(argparse.ArgumentParser):
    def error(self, message: str) -> None:  # one line, not argparse's usage and exit
        raise UsageError(message)


def parameters_of(argv: list[str]) -> list[rclpy.parameter.Parameter]:
    """The parameters the command-line options outside ``--ros-args`` of ``argv`` stand for (``NOTES``);
    a UsageError when an option is malformed or its parameter is given as a ROS parameter too."""
    from rclpy.parameter import Parameter

    from ..conventions.rosargs import parse, split_user_args

    user, _ = split_user_args(argv)
    p = _Parser(prog="player", add_help=False)
    p.add_argument("scenario", nargs="?", default=None)
    p.add_argument("--rate", type=float, default=None)
    p.add_argument("--sync", action="store_true", default=None)
    p.add_argument("--data-dir", dest="data_dir", default=None)
    ns = p.parse_args(user)
    given = {name: getattr(ns, opt) for opt, name in _OPTIONS.items() if getattr(ns, opt) is not None}
    if ns.rate is not None and ns.sync:
        raise UsageError("--rate and --sync: the timed pace has a rate, the sync pace none; give one")
    ros = parse(argv)
    for name in given:
        if any(name in entries for entries in ros.entries.values()):
            raise UsageError(f"parameter {name} is given twice: as a command-line option and as a ROS parameter")
    if "mode" in given:
        given["mode"] = "sync"
    return [Parameter(k, value=v) for k, v in given.items()]


def main(args: list[str] | None = None) -> int:
    from ..conventions.rosargs import wants_help
    from ..conventions.runner import run_node

    argv = sys.argv if args is None else args
    if wants_help(argv):
        print(help_text(), end="")
        return 0
    try:
        overrides = parameters_of(argv)
    except UsageError as exc:
        print(f"error: {exc}", file=sys.stderr)
        return 2
    return run_node(lambda: PlayerNode(parameter_overrides=overrides), args, exit_attr="done")


if __name__ == "__main__":
    from dmsmd_ros.ros.conventions import stop as _stop

    sys.exit(_stop.run(main))
