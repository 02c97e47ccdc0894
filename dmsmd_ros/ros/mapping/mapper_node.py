"""The ``mapper`` executable: one mapping robot as an rclpy node, calling the core's marginal DGVI step functions.

Inputs are what a robot publishes: its ``sensor_msgs/LaserScan`` and its pose as
``geometry_msgs/PoseStamped`` in the ``map`` frame (docs/mapping.md, "With ROS").
A scan is paired with the pose of the same stamp (within ``pose_tolerance``); the pair becomes
labelled points by :func:`dmsmd_ros.mapping.lidar.scan_to_points` (free points evenly spaced:
:mod:`dmsmd_ros.mapping.stream`), appended to the robot's point queue in stamp order.

One synchronous step t -> t+1 (:func:`dmsmd_ros.mapping.algorithms.marginal.step`, Lemma
``dgvis``): the next ``B`` points of the queue and every active neighbour's diagonal marginal of
step t -> edge merging and geometric pooling -> the GVI likelihood step -> the marginals of step
t+1 to the neighbours.  A neighbour whose message has not come ``timeout`` seconds after the robot
was ready is left out (weights renormalized; counted) and, after ``silence_after`` misses, not
waited for until it is heard again; a robot that finds every neighbour two or more steps ahead (it
was restarted) continues at their step with its belief.  In ``async`` mode a timer at ``rate`` Hz
steps with the newest marginal of each neighbour younger than ``max_age`` and up to ``B`` points.

Every input is validated (:mod:`..interfaces.map_wire`, msg_schemas/map_marginal.md and map_inputs.md); a
rejection is counted per reason (status, ``rejected.<reason>``) and logged once per reason and
sender; a step that fails keeps the state.  The map goes out as ``nav_msgs/OccupancyGrid`` at
``map_rate`` Hz: ``round(100 P(occupied))``, -1 where the robot's held kernel mass is below the
scenario's ``estimation.unknown_mass`` (:func:`dmsmd_ros.mapping.metrics.occupancy_values`).
"""

from __future__ import annotations

import sys
import time
from collections import Counter, defaultdict, deque
from collections.abc import Callable
from functools import partial
from typing import Any

import numpy as np
import rclpy
from geometry_msgs.msg import PoseStamped
from nav_msgs.msg import OccupancyGrid
from rclpy.node import Node
from sensor_msgs.msg import LaserScan

from ...core import limits
from ...core.algorithms.base import StepInputError
from ...core.diagonal import DiagonalError
from ...mapping import algorithms as map_algorithms
from ...mapping.algorithms import MapMessage, RobotContext
from ...mapping.algorithms import marginal as marginal_alg
from ...mapping.features import Featurized
from ...mapping.lidar import LabelledPoints, ScanError
from ...mapping.metrics import GridModel, grid_centers, logit_moments, scores
from ...mapping.scenario import MappingScenario
from ..conventions.node_names import name_from_command_line
from ..conventions.params import BOOL, DBL, INT, STR, ConfigurationError, ParameterTable, declare_all
from ..conventions.params import describe as _desc
from ..conventions.rejections import Rejections, rejection_text, rejection_values
from ..conventions.scenario_files import load_mapping
from ..interfaces import map_wire, qos, topics, wire
from ..network.catch_up import CatchUp
from ..network.first_messages import FirstMessages
from ..network.modes import MODES, watchdog_period
from ..network.neighbour_waits import NeighbourWaits
from ..network.outbox import Outbox
from ..network.status import NodeStatus
from ..network.ticker import Ticker, periodic
from ..recording.tap import PublisherTap, listened, tapped

#: name -> (default, descriptor); declared up front by every mapper node
MAPPER_PARAMETERS: ParameterTable = {
    "robot_id": (-1, _desc("this robot's id, 0..n-1; the node is named mapper_<robot_id>", INT, required=True)),
    "scenario": ("", _desc("mapping scenario YAML file: features, holdings, sensor, options", STR, required=True)),
    "data_dir": ("", _desc("directory a recorded scenario's relative source.path is resolved against (default: "
                           "$DMSMD_DATA_DIR, else the scenario file's directory)", STR)),
    "mode": ("sync", _desc("sync (rounds keyed by step) | async (timer at rate)", STR)),
    "rate": (20.0, _desc("async: steps per second; sync: watchdog rate (or every timeout / 40, at least 20 ms, "
                         "if that is sooner)", DBL, float_range=(0.01, 10000.0))),
    "steps": (0, _desc("stop after this many steps (0: run until shut down; -1: the scenario's, estimation.steps or "
                       "its passes over a recorded log)", INT, int_range=(-1, 2**31 - 1))),
    "timeout": (2.0, _desc("sync: seconds to wait for a neighbour's marginal before stepping without it", DBL,
                           float_range=(0.0, 3600.0))),
    "silence_after": (3, _desc("sync: consecutive timeouts after which a neighbour is not waited for", INT,
                               int_range=(1, 1000000))),
    "max_age": (2.0, _desc("async: neighbour marginals older than this many seconds are not pooled", DBL,
                           float_range=(0.0, 3600.0))),
    "max_future": (1000, _desc("sync: marginals this many steps ahead or more are not pooled (only the latest "
                               "of each neighbour is kept, as evidence for a catch-up)", INT,
                               int_range=(2, 2**31 - 1))),
    "pose_tolerance": (0.001, _desc("a scan pairs with a pose whose stamp is at most this many seconds away", DBL,
                                    float_range=(0.0, 10.0))),
    "pose_wait": (2.0, _desc("seconds a scan waits for its pose before it is dropped (counted)", DBL,
                             float_range=(0.0, 3600.0))),
    "max_queued_points": (2_000_000, _desc("points held in the queue at most (older scans are dropped)", INT,
                                           int_range=(1, 100_000_000))),
    "map_rate": (1.0, _desc("OccupancyGrid publications per second (0: none)", DBL, float_range=(0.0, 100.0))),
    "map_resolution": (0.2, _desc("OccupancyGrid cell size in metres", DBL, float_range=(0.01, 100.0))),
    "qos_depth": (200, _desc("history depth of the marginal, scan and pose subscriptions", INT,
                             int_range=(1, 100000))),
    "status_every": (10, _desc("publish the status every this many steps (and while waiting)", INT,
                               int_range=(1, 1000000))),
    "start_timeout": (10.0, _desc("seconds to wait for neighbours' subscriptions before the first marginals", DBL,
                                  float_range=(0.0, 3600.0))),
    "exit_when_done": (True, _desc("leave the executable after `steps` steps", BOOL)),
}

#: the algorithm a mapper runs (the paper's marginal DGVI)
ALGORITHM = "marginal"
#: the largest verification message a mapper reads (msg_schemas/map_verification.md: 24 bytes a point)
MAX_VERIFICATION_BYTES = 1024 + 24 * limits.MAX_ROBOT_POINTS


class PointQueue:
    """Labelled points in arrival order; :meth:`take` removes the next ``n`` (the robot's stream)."""

    def __init__(self, limit: int) -> None:
        self._parts: deque[LabelledPoints] = deque()
        self._offset = 0  # points of the first part already taken
        self.size = 0
        self.limit = limit
        self.dropped = 0

    def append(self, pts: LabelledPoints) -> None:
        if not len(pts):
            return
        self._parts.append(pts)
        self.size += len(pts)
        while self.size > self.limit and len(self._parts) > 1:
            old = self._parts.popleft()
            self.size -= len(old) - self._offset
            self.dropped += len(old) - self._offset
            self._offset = 0

    @property
    def untouched(self) -> int:
        """Parts (scans) none of whose points has been taken yet."""
        return len(self._parts) - (1 if self._offset else 0)

    def take(self, n: int) -> LabelledPoints:
        n = min(n, self.size)
        xy, lab = [], []
        need = n
        while need:
            head = self._parts[0]
            k = min(need, len(head) - self._offset)
            xy.append(head.xy[self._offset:self._offset + k])
            lab.append(head.label[self._offset:self._offset + k])
            self._offset += k
            need -= k
            if self._offset == len(head):
                self._parts.popleft()
                self._offset = 0
        self.size -= n
        if not xy:
            return LabelledPoints(np.zeros((0, 2)), np.zeros(0))
        if len(xy) == 1:  # within one scan's points: views of validated, read-only arrays
            return LabelledPoints.trusted(xy[0], lab[0])
        return LabelledPoints.trusted(np.concatenate(xy), np.concatenate(lab))


class MapperNode(NodeStatus, CatchUp, FirstMessages, Outbox, Rejections, Node):
    """One mapping robot.  ``scenario`` may be passed directly by the in-process driver."""

    neighbour_kind = "mapper"

    def __init__(
        self,
        *,
        node_name: str = "dmsmd_mapper",
        namespace: str = topics.DEFAULT_NAMESPACE,
        scenario: MappingScenario | None = None,
        parameter_overrides: list[rclpy.parameter.Parameter] | None = None,
        context: rclpy.context.Context | None = None,
        on_step: Callable[[MapperNode], None] | None = None,
        lightweight: bool = False,
        ticker: Ticker | None = None,
        tap: PublisherTap | None = None,
        contexts: list[RobotContext] | None = None,
    ) -> None:
        super().__init__(node_name, namespace=namespace, context=context, parameter_overrides=parameter_overrides,
                         start_parameter_services=not lightweight, enable_rosout=not lightweight)
        self.lightweight = lightweight
        self.params = p = declare_all(self, MAPPER_PARAMETERS)
        self.scenario = sc = scenario if scenario is not None else load_mapping(p["scenario"], p["data_dir"])
        _validate(p, sc)
        if int(p["steps"]) < 0:
            p["steps"] = sc.default_steps()
        self.robot_id = i = int(p["robot_id"])
        ctxs = contexts if contexts is not None else map_algorithms.contexts(sc, ALGORITHM)
        self.ctx = ctx = ctxs[i]
        self.alg = marginal_alg
        self.mode = p["mode"]
        self.ns = self.get_namespace()  # the topics are relative names under it
        rel = topics.RELATIVE
        self.on_step = on_step
        self.on_finish: Callable[[], None] | None = None
        self.counters: Counter[str] = Counter()
        self.rejected: Counter[str] = Counter()
        self._logged: set[tuple[str, int | str]] = set()
        self.messages_received = 0  # neighbour marginals accepted (sent: network/outbox.py)
        self.finished = False
        self.first_step_at: float | None = None
        self.step_times: list[float] = []
        self.batch = ctx.batch_size
        self.sensor = sc.scan_fields
        self.beams = sc.scan_beams
        growth = map_wire.InformationBound.of(ctx, float(sc.n_robots), sc.features.gamma1)
        self._expect = {j: map_wire.MapExpect(j, i, ctx.shared[j], growth) for j in ctx.neighbors}
        self._max_bytes = {j: e.max_bytes for j, e in self._expect.items()}

        data_qos = qos.data_profile(int(p["qos_depth"]))
        self._pub_to = {j: tapped(self.create_publisher(wire.Float64MultiArray, topics.map_marginal(rel, i, j),
                                                        data_qos), tap) for j in ctx.neighbors}
        self._pub_map = tapped(self.create_publisher(OccupancyGrid, topics.robot_map(rel, i),
                                                     qos.latched_profile()), tap)
        self._pub_status = tapped(self.create_publisher(wire.DiagnosticArray, topics.robot_status(rel, i),
                                                        qos.report_profile()), tap)
        for j in ctx.neighbors:
            self.create_subscription(wire.Float64MultiArray, topics.map_marginal(rel, j, i),
                                     partial(self._on_marginal_raw, j), data_qos, raw=True)
        self.create_subscription(LaserScan, topics.robot_scan(rel, i), self._on_scan, data_qos)
        self.create_subscription(PoseStamped, topics.robot_pose(rel, i), self._on_pose, data_qos)
        # the verification points the world publishes (latched): the L1 of the executable's last line
        self._verification: tuple[Featurized, np.ndarray] | None = None
        if not lightweight:
            self.create_subscription(wire.Float64MultiArray, topics.robot_verification(rel, i),
                                     self._on_verification_raw, qos.latched_profile(), raw=True)

        # state
        self.state, outbox = self.alg.init(ctx)
        self.queue = PointQueue(int(p["max_queued_points"]))
        self.scans = 0  # scans turned into points
        self._last_scan_stamp = -1
        self._converted: set[int] = set()  # stamps of the scans turned into points (the latest 1000)
        self._converted_order: deque[int] = deque()
        self._poses: dict[int, map_wire.Pose2D] = {}
        self._pending: dict[int, tuple[float, map_wire.Scan]] = {}  # stamp -> (received, scan)
        self._inbox: dict[int, dict[int, MapMessage]] = defaultdict(dict)
        self._latest: dict[int, tuple[float, MapMessage]] = {}
        self._listening: set[int] = set()
        # timeouts, silences, late marginals and catch-ups, as the localization agents have them
        self.waits = NeighbourWaits(ctx.neighbors, self.params, self.counters, self.get_logger())
        self.silent = self.waits.silent
        self._ahead: dict[int, MapMessage] = {}
        self._last_status = 0.0
        self.status_name = f"dmsmd/mapper_{i}"
        self.started = False
        self._initial_outbox = outbox
        self._created: float | None = None
        self._grid: GridModel | None = None
        self.maps_published = 0
        period = 1.0 / float(p["rate"])
        if self.mode == "async":
            periodic(self, ticker, period, self._async_tick)
        periodic(self, ticker, watchdog_period(float(p["rate"]), float(p["timeout"])) if self.mode == "sync" else 0.05,
                 self._watchdog)
        if float(p["map_rate"]) > 0:
            periodic(self, ticker, 1.0 / float(p["map_rate"]), self._publish_map_tick)
        hello = (f"mapper {i}/{sc.n_robots}: {self.mode}, neighbours {list(ctx.neighbors)}, holds {len(ctx.ids)} of "
                 f"{sc.layout.features.n_weights} weights")
        (self.get_logger().debug if lightweight else self.get_logger().info)(hello)

    # ---- scans and poses -----------------------------------------------------
    def _on_pose(self, msg: PoseStamped) -> None:
        try:
            try:
                pose = map_wire.decode_pose(msg)
            except wire.WireError as exc:
                self.reject(exc.reason, "pose", exc.detail)
                return
            self._poses[pose.stamp] = pose
            if len(self._poses) > 1000:  # bounded: the oldest poses go
                for k in sorted(self._poses)[:len(self._poses) - 1000]:
                    del self._poses[k]
            self._convert_pending()
        except Exception as exc:  # nothing may escape a callback
            self.reject("internal", "pose", f"{type(exc).__name__}: {exc}")

    def _on_scan(self, msg: LaserScan) -> None:
        try:
            try:
                scan = map_wire.decode_scan(msg, self.sensor, self.beams)
            except wire.WireError as exc:
                self.reject(exc.reason, "scan", exc.detail)
                return
            if scan.stamp in self._pending or scan.stamp in self._converted:
                self.counters["scans_resent"] += 1  # a copy of a scan it has: the world's (or player's) resend
                return
            if scan.stamp <= self._last_scan_stamp:
                self.reject("scan_stale", "scan", f"stamp {scan.stamp} ns is not after the last scan's")
                return
            self._pending[scan.stamp] = (time.monotonic(), scan)
            if len(self._pending) > 1000:
                oldest = min(self._pending)
                del self._pending[oldest]
                self.counters["scans_without_pose"] += 1
            self._convert_pending()
        except Exception as exc:  # nothing may escape a callback
            self.reject("internal", "scan", f"{type(exc).__name__}: {exc}")

    def _pose_for(self, stamp: int) -> map_wire.Pose2D | None:
        pose = self._poses.get(stamp)
        if pose is not None:
            return pose
        tol = float(self.params["pose_tolerance"]) * 1e9
        best = min(self._poses, key=lambda s: abs(s - stamp), default=None)
        return self._poses[best] if best is not None and abs(best - stamp) <= tol else None

    def _convert_pending(self) -> None:
        """Turn the pending scans into points, oldest first, while the oldest has its pose."""
        now = time.monotonic()
        while self._pending:
            stamp = min(self._pending)
            received, scan = self._pending[stamp]
            pose = self._pose_for(stamp)
            if pose is None:
                if now - received < float(self.params["pose_wait"]):
                    return
                del self._pending[stamp]
                self.counters["scans_without_pose"] += 1
                continue
            del self._pending[stamp]
            self._last_scan_stamp = stamp
            self._converted.add(stamp)
            self._converted_order.append(stamp)
            if len(self._converted_order) > 1000:  # bounded: the stamps of the latest 1000 scans
                self._converted.discard(self._converted_order.popleft())
            try:
                pts = scan.points(self.sensor, pose)
            except ScanError as exc:
                self.reject("scan_fields", "scan", str(exc))
                continue
            self.queue.append(pts)
            self.scans += 1
            for k in [s for s in self._poses if s <= stamp]:
                del self._poses[k]
        if self.mode == "sync":
            self._advance()

    def _on_verification_raw(self, msg: bytes) -> None:
        try:
            if len(msg) > MAX_VERIFICATION_BYTES:
                self.reject("oversized", "verification", f"{len(msg):,} bytes; at most {MAX_VERIFICATION_BYTES:,}")
                return
            try:
                robot, pts = map_wire.decode_verification(msg)
            except wire.WireError as exc:
                self.reject(exc.reason, "verification", exc.detail)
                return
            if robot != self.robot_id:
                self.reject("receiver_mismatch", "verification", f"points of robot {robot}")
                return
            self._verification = (self.ctx.featurizer.featurize(pts.xy), pts.label)
        except Exception as exc:  # nothing may escape a callback
            self.reject("internal", "verification", f"{type(exc).__name__}: {exc}")

    def l1(self) -> float | None:
        """L1 of the current estimate on the robot's verification points (None before the world sent them):
        the mean ``|y - P(occupied | x)|``, the model's own prediction at the points (as ``simulate``'s table)."""
        if self._verification is None:
            return None
        f, y = self._verification
        m, s2 = logit_moments(self.estimate(), f)
        return scores(y, m, s2, self.ctx.xi)["l1"]

    # ---- marginals -----------------------------------------------------------
    def _on_marginal_raw(self, sender: int, msg: bytes) -> None:
        try:
            if self.oversized(msg, self._max_bytes[sender], sender, "marginal on this topic"):
                return
            self._on_marginal(sender, msg)
        except Exception as exc:  # nothing may escape a callback
            self.reject("internal", sender, f"{type(exc).__name__}: {exc}")

    def _on_marginal(self, sender: int, msg: bytes) -> None:
        try:
            m = map_wire.decode_map_marginal(msg, self._expect[sender])
        except wire.WireError as exc:
            self.reject(exc.reason, sender, exc.detail)
            return
        if self.mode == "async":
            self.waits.heard_from(sender)
            self._latest[sender] = (time.monotonic(), m)
            return
        t = self.state.step
        last = int(self.params["steps"])
        key = (m.step, 0)
        if m.step < t:
            if self.waits.past(sender, key):  # late, not stale: counted, and waited for again
                return
            self.reject("stale", sender, f"marginal for step {m.step}, robot is at step {t}")
            return
        if last and m.step > last:
            self.reject("future", sender, f"marginal for step {m.step}, robot is at step {t} of {last}")
            return
        if m.step >= t + int(self.params["max_future"]):
            # far ahead (restarted while the team went on): not kept for pooling, only as this
            # neighbour's latest evidence for a catch-up (as the localization agents do)
            self.counters["far_ahead"] += 1
            self.waits.accepted(sender, key)
            self._ahead[sender] = m
            return
        if sender in self._inbox.get(m.step, ()):
            self.reject("duplicate", sender, f"second marginal for step {m.step}")
            return
        self.waits.accepted(sender, key)
        self.messages_received += 1
        if last and m.step == last:
            self.counters["after_last_step"] += 1
            return
        self._inbox[m.step][sender] = m
        if m.step >= t + 2:
            self._ahead[sender] = m
        self._advance()

    # ---- synchronous rounds --------------------------------------------------
    def _waiting_for(self, t: int) -> list[int]:
        return self.waits.waiting_for(self._inbox.get(t, {}))

    def _advance(self, *, timed_out: bool = False) -> None:
        """Take every step whose inputs are complete (or whose wait has timed out)."""
        while self.started and not self.finished:
            t = self.state.step
            if self.queue.size < self.batch:
                self.waits.ready_since = None
                return
            missing = self._waiting_for(t)
            if missing:
                if not self._go_on_without(missing, t, timed_out):
                    return
                timed_out = False
            inbox = self._inbox.pop(t, {})
            self.waits.took((t, 0), inbox)
            self._do_step(inbox, self.queue.take(self.batch))
            self.waits.ready_since = None

    def _after_start(self) -> None:
        self._publish_status(force=True)

    def _watchdog(self) -> None:
        try:
            if self._pending:
                self._convert_pending()  # a scan whose pose never came is dropped after pose_wait
            if not self._start_if_ready() or self.finished:
                self._publish_status()
                return
            if self.mode == "sync":
                t = self.state.step
                self._maybe_catch_up(t)
                missing = self._waiting_for(t)
                if self.waits.overdue(missing, self._created):
                    self._advance(timed_out=True)
                elif self.queue.size >= self.batch and not missing:
                    self._advance()
            self._publish_status()
        except Exception as exc:  # nothing may escape a callback
            self.reject("internal", "watchdog", f"{type(exc).__name__}: {exc}")

    # ---- catching up (network/catch_up.py) ------------------------------------
    def _key(self) -> int:
        return self.state.step

    def _inbox_key(self, m: MapMessage) -> int:
        return m.step

    def _restart_at(self, target: int, key: int) -> list[MapMessage]:
        self.state, outbox = self.alg.restart_at(self.ctx, self.state, target)
        return outbox

    # ---- asynchronous timer --------------------------------------------------
    def _async_tick(self) -> None:
        try:
            if not self._start_if_ready() or self.finished or not self.queue.size:
                return
            now = time.monotonic()
            t = self.state.step
            max_age = float(self.params["max_age"])
            inbox = {j: MapMessage(m.sender, m.receiver, t, m.marginal)
                     for j, (ts, m) in self._latest.items() if now - ts <= max_age}
            self.counters["aged_out"] += sum(1 for ts, _ in self._latest.values() if now - ts > max_age)
            for j in inbox:
                del self._latest[j]
            self._do_step(inbox, self.queue.take(self.batch))
        except Exception as exc:  # nothing may escape a callback
            self.reject("internal", "timer", f"{type(exc).__name__}: {exc}")

    # ---- the step ------------------------------------------------------------
    def _do_step(self, inbox: dict[int, MapMessage], points: LabelledPoints) -> None:
        started = time.perf_counter()
        try:
            state, outbox = self.alg.step(self.ctx, self.state, inbox, points)
            b = state.belief
            if not (np.all(np.isfinite(b.mean)) and np.all(np.isfinite(b.info)) and np.all(b.info > 0)):
                raise FloatingPointError("the new belief is not finite with positive information")
        except (StepInputError, DiagonalError, ValueError, FloatingPointError) as exc:
            # validated inputs should never get here; keep the belief, count the step
            self.reject("step_failed", "step", f"{type(exc).__name__}: {exc}")
            state, outbox = self.alg.restart_at(self.ctx, self.state, self.state.step + 1)
        self.state = state
        self.waits.step_started = time.monotonic()
        self._ahead = {j: m for j, m in self._ahead.items() if m.step >= state.step + 2}
        if self.first_step_at is None:
            self.first_step_at = time.monotonic()
        self.step_times.append(time.perf_counter() - started)
        self._publish_outbox(outbox)
        steps = int(self.params["steps"])
        if steps and state.step >= steps:
            self._finish()
        else:
            self._status_every(state.step)
        if self.on_step is not None:
            self.on_step(self)

    # ---- publishing ----------------------------------------------------------
    def _encode_message(self, m: MapMessage) -> bytes:
        return map_wire.encode_map_marginal(m)

    def estimate(self):
        return self.alg.estimate(self.ctx, self.state)

    def map_values(self) -> np.ndarray:
        """The OccupancyGrid values of the current estimate (cells featurized once, on first use)."""
        if self._grid is None:
            xs, ys = grid_centers(self.scenario.layout.floor, float(self.params["map_resolution"]))
            self._grid = GridModel(self.ctx.featurizer, xs, ys, self.ctx.xi)
        return self._grid.values(self.estimate(), self.scenario.estimation.unknown_mass)

    def publish_map(self, always: bool = False) -> None:
        """Publish the current map if anyone listens; ``always`` for the final map, which the latched
        topic then hands to subscribers that match later (during the exit linger, or while the node
        stays up with ``exit_when_done:=false``)."""
        if not always and not listened(self._pub_map):
            return
        values = self.map_values()
        self._pub_map.publish(map_wire.encode_grid(values, float(self.params["map_resolution"]),
                                                   self.get_clock().now().to_msg(), self.scenario.layout.floor.origin))
        self.maps_published += 1

    def _before_final_status(self) -> None:
        """An executable publishes its final map in any case (latched, for a subscriber that matches
        during the exit linger); in the driver only when someone listens (the recording's tap): the
        map of every robot costs a grid featurization, which the driver's run would wait for.  The map
        goes out before the status that says finished: a recorder that stops once every robot has
        finished has it (a featurization can take longer than the recorder's wait after that status)."""
        self.publish_map(always=not self.lightweight)

    def _publish_map_tick(self) -> None:
        try:
            if self.started and not self.finished:
                self.publish_map()
        except Exception as exc:  # nothing may escape a callback
            self.reject("internal", "map", f"{type(exc).__name__}: {exc}")

    def status_values(self) -> dict[str, object]:
        waiting = ""
        if self.started and not self.finished:
            waiting = "points" if self.queue.size < self.batch else (
                "neighbours" if self._waiting_for(self.state.step) else "")
        v: dict[str, object] = {
            "step": self.state.step,
            "algorithm": ALGORITHM,
            "mode": self.mode,
            "finished": self.finished,
            "scans": self.scans,
            "scans_used": self.scans - self.queue.untouched,
            "points_queued": self.queue.size,
            "waiting_for": waiting,
            "messages_sent": self.messages_sent,
            "bytes_sent": self.bytes_sent,
            "maps_published": self.maps_published,
            "rejected_total": sum(self.rejected.values()),
            "silent_neighbors": ",".join(str(j) for j in sorted(self.silent)),
        }
        if self.queue.dropped:
            v["points_dropped"] = self.queue.dropped
        v.update(sorted(self.counters.items()))
        v.update(rejection_values(self.rejected))
        return v

    def end_summary(self) -> str:
        """The executable's last log line: what this robot did, and its map's L1."""
        steps = int(self.params["steps"])
        c = self.counters
        l1 = self.l1()
        n_points = len(self._verification[1]) if self._verification is not None else 0
        return (f"mapper {self.robot_id}: step {self.state.step}" + (f" of {steps}" if steps else "")
                + f", {self.scans} scans, {self.messages_sent} marginals sent ({self.bytes_sent:,} bytes), "
                f"{self.messages_received} received, {rejection_text(self.rejected)}"
                f", {c['timeouts']} timeouts, {c['catch_ups']} catch-ups"
                + (f", silent neighbours {sorted(self.silent)}" if self.silent else "")
                + (f", L1 {l1:.4f} on its {n_points} verification points" if l1 is not None
                   else ", L1 unknown (no verification points from the world)"))


def _validate(p: dict[str, Any], sc: MappingScenario) -> None:
    i = p["robot_id"]
    if i is None or i < 0:
        raise ConfigurationError("parameter robot_id is required (0..n-1)")
    if i >= sc.n_robots:
        raise ConfigurationError(f"parameter robot_id {i} is out of range: the scenario has robots "
                                 f"0..{sc.n_robots - 1}")
    if p["mode"] not in MODES:
        raise ConfigurationError(f"parameter mode {p['mode']!r} is unknown; choose sync or async")


USAGE = [
    "ros2 run dmsmd_ros mapper --ros-args -p robot_id:=N -p scenario:=FILE [-p NAME:=VALUE ...]",
    "ros2 run dmsmd_ros mapper --ros-args --params-file FILE [-r __ns:=/NAMESPACE]",
]
ABOUT = """One mapping robot (marginal DGVI, the paper's distributed mapping example): it turns its LaserScans and
poses into labelled points, exchanges diagonal marginals over the map weights it shares with its neighbour
robots and publishes its map as a nav_msgs/OccupancyGrid. The node is <namespace>/mapper_<robot_id>, namespace
/dmsmd unless remapped (-r __ns:=/x); its topics are relative names under it: robot_<i>/scan, robot_<i>/pose,
robot_<i>/to_<j>, robot_<i>/map, robot_<i>/status."""
NOTES = """Without ros2cli (ROS 2 from PyPI) the executable is install/dmsmd_ros/lib/dmsmd_ros/mapper. Exit status:
0 when done (steps reached, with exit_when_done) or stopped by SIGINT or SIGTERM, 2 on bad parameters. It
ends with one log line: steps, scans, marginals, rejections, timeouts and the L1 of its map on the
verification points the mapping_world published, then done or stopped by SIG...."""
EXAMPLES = [
    "ros2 run dmsmd_ros mapper --ros-args -p robot_id:=0 -p scenario:=scenarios/office_small.yaml -p steps:=300",
]


def help_text() -> str:
    from ..conventions.params import help_text as render

    return render(usage=USAGE, about=ABOUT, table=MAPPER_PARAMETERS, notes=NOTES, examples=EXAMPLES)


def main(args: list[str] | None = None) -> int:
    from ..conventions.runner import run_executable

    def node(argv: list[str]) -> MapperNode:
        return MapperNode(node_name=name_from_command_line(argv, "robot_id", "mapper", "dmsmd_mapper"))

    return run_executable(args, help_text, node, exit_attr="finished")


if __name__ == "__main__":
    sys.exit(main())
