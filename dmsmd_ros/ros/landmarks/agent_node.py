"""The ``landmark_agent`` executable: one robot of an MR.CLAM team, estimating the landmarks it holds.

The node ``<namespace>/landmark_agent_<robot_id>`` builds the landmark problem of its dataset directory
with the options every robot and the player share (:func:`dmsmd_ros.datasets.mrclam_problem.landmark_problem`:
the windows, the holders of each landmark and its own prior; docs/mrclam.md) and runs, per step ``t``,
exactly what the batch simulator runs for it (:mod:`dmsmd_ros.core.landmarks.run`): the marginal
algorithm's ``combine`` for each of the ``rounds`` pooling rounds, with its neighbours' marginals of
``(t, round)``, then ``adapt`` with its sightings of window ``t`` (:mod:`dmsmd_ros.core.algorithms.marginal`).

Synchronous rounds keyed by ``(step, round)``, as the localization agents' sync mode: a neighbour whose
marginal has not come ``timeout`` seconds after the robot became ready is left out of that round
(weights renormalized; counted ``timeouts``), silent after ``silence_after`` misses
(:mod:`..network.neighbour_waits`).  A step's sightings are the player's frame of that window
(``robot_<i>/landmark_sightings``, msg_schemas/landmark_sightings.md; every window has one, empty or not):
the robot waits for it (status ``waiting_for: points``), and the player in sync mode serves the frames
from the ``scans`` (frames taken in) and ``scans_used`` (the step) of its status.  The holding rules whose
sets never change (``observed``, ``all``) are served; ``first_sight`` rebuilds every robot's context at
each entry, which only the batch simulator does.

Everything received is checked (:mod:`..interfaces.wire` for marginals, :mod:`..interfaces.landmark_wire`
for sightings: layout, NaN, the robot and step, the landmark ids it holds, the range and bearing, the
sensor pose, the time within the window); a rejection is counted per reason (``rejected.<reason>`` in
the status) and logged once per reason and sender, and the belief is left untouched.

At each reading (``estimate: pooled``, the landmark problem's default: after the step's last pooling
round) it publishes its landmarks' means and covariances (``landmark_agent_<i>/landmarks``,
msg_schemas/landmark_estimate.md) and, while anyone listens, the same as markers with 2-sigma ellipses
(``landmark_agent_<i>/landmark_markers``, :mod:`.markers`).
"""

from __future__ import annotations

import sys
import time
from collections import Counter, defaultdict
from collections.abc import Callable
from functools import partial
from typing import Any

import numpy as np
import rclpy
from geometry_msgs.msg import PoseStamped
from rclpy.node import Node
from visualization_msgs.msg import MarkerArray

from ...core import limits
from ...core.algorithms import marginal
from ...core.algorithms.base import Message
from ...core.gaussian import InfoGaussian, NotPositiveDefiniteError, is_healthy
from ...core.landmarks.problem import GRAPHS
from ...core.measurements import Measurement
from ...datasets.mrclam_problem import LOSS_KINDS, LandmarkSetup, landmark_problem
from ..conventions.node_names import check_name, name_from_command_line, name_from_overrides
from ..conventions.params import BOOL, DBL, INT, STR, ConfigurationError, ParameterTable, declare_all
from ..conventions.params import describe as _desc
from ..conventions.rejections import Rejections, rejection_text, rejection_values
from ..interfaces import landmark_wire, qos, topics, wire
from ..network.driver_loop import node_options
from ..network.first_messages import FirstMessages
from ..network.modes import watchdog_period
from ..network.neighbour_waits import NeighbourWaits
from ..network.outbox import Outbox
from ..network.status import NodeStatus
from ..network.ticker import Ticker, periodic
from ..recording.tap import PublisherTap, listened, tapped
from .markers import landmark_markers

#: the holding rules a node serves (module docstring)
NODE_HOLDINGS = ("observed", "all")

LANDMARK_AGENT_PARAMETERS: ParameterTable = {
    "robot_id": (-1, _desc("this robot's id, 0..n-1 (robot subjects 1..5 of the dataset are 0..4); the node is "
                           "named landmark_agent_<robot_id>", INT, required=True)),
    "dataset": ("", _desc("the MR.CLAM dataset directory (Barcodes.dat, Landmark_Groundtruth.dat, RobotN_*.dat; "
                          "gzipped or plain); the player plays the same one", STR, required=True)),
    "window": (1.0, _desc("seconds per step (the player's window)", DBL, float_range=(0.001, 3600.0))),
    "graph": ("complete", _desc("communication graph of the robots: complete | ring", STR)),
    "holding": ("observed", _desc("which landmarks a robot holds: observed (those it sights during the run) | all",
                                  STR)),
    "loss": ("gaussian", _desc("the likelihood's loss: gaussian | huber | student_t (core/robust.py defaults)", STR)),
    "steps": (0, _desc("stop after this many steps (0: every window of the dataset)", INT, int_range=(0, 2**31 - 1))),
    "rate": (20.0, _desc("watchdog rate (timeouts, status heartbeat; or every timeout / 40 if sooner)", DBL,
                         float_range=(0.01, 10000.0))),
    "timeout": (2.0, _desc("seconds to wait for a neighbour's marginal before pooling without it", DBL,
                           float_range=(0.0, 3600.0))),
    "silence_after": (3, _desc("consecutive timeouts after which a neighbour is not waited for", INT,
                               int_range=(1, 1000000))),
    "start_timeout": (10.0, _desc("seconds to wait for neighbours' subscriptions before the first marginals", DBL,
                                  float_range=(0.0, 3600.0))),
    "qos_depth": (200, _desc("history depth of the marginal and sightings subscriptions", INT,
                             int_range=(1, 100000))),
    "status_every": (5, _desc("publish the status every this many steps (and while waiting)", INT,
                              int_range=(1, 1000000))),
    "exit_when_done": (True, _desc("leave the executable after the last step", BOOL)),
}

#: how far ahead of its current step a robot keeps neighbours' marginals (beyond: rejected ``future``)
MAX_AHEAD = 1000


class LandmarkAgentNode(NodeStatus, FirstMessages, Outbox, Rejections, Node):
    """One robot (module docstring).  ``setup`` may be passed by the in-process driver (else it is
    read from parameter ``dataset``); ``on_step(node)`` is called at every reading."""

    neighbour_kind = "landmark_agent"

    def __init__(
        self,
        *,
        node_name: str | None = None,
        namespace: str = topics.DEFAULT_NAMESPACE,
        setup: LandmarkSetup | None = None,
        parameter_overrides: list[rclpy.parameter.Parameter] | None = None,
        context: rclpy.context.Context | None = None,
        on_step: Callable[[LandmarkAgentNode], None] | None = None,
        lightweight: bool = False,
        ticker: Ticker | None = None,
        tap: PublisherTap | None = None,
    ) -> None:
        if node_name is None:
            node_name = name_from_overrides(parameter_overrides, "robot_id", "landmark_agent", "landmark_agent")
        super().__init__(node_name, namespace=namespace, context=context,
                         **node_options(parameter_overrides, lightweight))
        self.params = p = declare_all(self, LANDMARK_AGENT_PARAMETERS)
        _validate(p)
        self.robot_id = i = int(p["robot_id"])
        check_name(self, "landmark_agent", "robot_id", i, "a robot's")
        if setup is None:
            setup = landmark_problem(p["dataset"], window=float(p["window"]), graph=p["graph"], holding=p["holding"],
                                     loss=p["loss"])
        self.setup = setup
        self.problem = problem = setup.problem
        if i >= problem.n:
            raise ConfigurationError(f"parameter robot_id {i} is out of range: the dataset has robots "
                                     f"0..{problem.n - 1}")
        if len(problem.holding_changes) > 1:
            raise ConfigurationError(f"holding {problem.holding}: the robots' variable sets change during the run, "
                                     f"which the nodes do not serve (holding {' or '.join(NODE_HOLDINGS)})")
        ctx = problem.contexts()[i]
        if ctx is None:
            raise ConfigurationError(f"robot {i} sights no landmark in {setup.log.directory}: it has nothing to hold")
        self.ctx = ctx
        self.steps = problem.steps if not p["steps"] else min(int(p["steps"]), problem.steps)
        self.rounds = ctx.pooling.rounds
        self.pooled = ctx.pooling.estimate == "pooled"
        self.counters: Counter[str] = Counter()
        self.rejected: Counter[str] = Counter()
        self._logged: set[tuple[str, Any]] = set()
        self.on_step = on_step
        self.on_finish: Callable[[], None] | None = None
        self.finished = False
        self.first_step_at: float | None = None
        self.messages_received = 0  # neighbour marginals accepted (sent: network/outbox.py)
        self._expect = {j: wire.Expect("marginal", j, i, ctx.d, problem.n_landmarks, ctx.shared[j],
                                       rounds=self.rounds) for j in ctx.neighbors}
        self._sight_expect = landmark_wire.SightingsExpect(i, problem.steps, problem.windows.width,
                                                           problem.n_landmarks, frozenset(ctx.variables),
                                                           problem.model)
        self._max_sight_bytes = self._sight_expect.max_bytes

        rel = topics.RELATIVE
        data_qos = qos.data_profile(int(p["qos_depth"]))
        self._pub_to = {j: tapped(self.create_publisher(wire.Float64MultiArray, topics.landmark_marginal(rel, i, j),
                                                        data_qos), tap) for j in ctx.neighbors}
        self._pub_estimate = tapped(self.create_publisher(wire.Float64MultiArray, topics.landmark_estimate(rel, i),
                                                          qos.report_profile()), tap)
        self._pub_markers = tapped(self.create_publisher(MarkerArray, topics.landmark_markers(rel, i),
                                                         qos.report_profile()), tap)
        self._pub_status = tapped(self.create_publisher(wire.DiagnosticArray, topics.robot_status(rel, i),
                                                        qos.report_profile()), tap)
        for j in ctx.neighbors:
            self.create_subscription(wire.Float64MultiArray, topics.landmark_marginal(rel, j, i),
                                     partial(self._on_marginal_raw, j), data_qos, raw=True)
        self.create_subscription(wire.Float64MultiArray, topics.robot_landmark_sightings(rel, i), self._on_sightings,
                                 data_qos, raw=True)
        self.create_subscription(PoseStamped, topics.robot_pose(rel, i), self._on_pose, data_qos)

        self.state, self._initial_outbox = marginal.init(ctx)
        #: the state at the latest reading (None before the first pooled reading)
        self.reading = None if self.pooled else self.state
        self.estimate_step = -1 if self.pooled else 0
        self._inbox: dict[tuple[int, int], dict[int, Message]] = defaultdict(dict)
        self._frames: dict[int, np.ndarray] = {}  # step -> its sightings, until used
        self._received: set[int] = set()  # every step whose frame has come
        self._contiguous = 0  # frames 0.. this - 1 have all come (the status' scans)
        self.waits = NeighbourWaits(ctx.neighbors, self.params, self.counters, self.get_logger())
        self._listening: set[int] = set()
        self.started = False
        self._created: float | None = None
        self._last_status = 0.0
        self.status_name = f"dmsmd/landmark_agent_{i}"
        periodic(self, ticker, watchdog_period(float(p["rate"]), float(p["timeout"])), self._watchdog)
        hello = (f"landmark robot {i}/{problem.n}: neighbours {list(ctx.neighbors)}, holds landmarks "
                 f"{list(ctx.variables)}, {self.steps} steps of {problem.windows.width:g} s")
        (self.get_logger().debug if lightweight else self.get_logger().info)(hello)

    # ---- receiving -----------------------------------------------------------
    def _key(self) -> tuple[int, int]:
        return self.state.step, self.state.round

    def _on_marginal_raw(self, sender: int, msg: bytes) -> None:
        try:
            if len(msg) > self._expect[sender].max_bytes:
                self.reject("oversized", sender, f"{len(msg):,} bytes")
                return
            try:
                m = wire.decode_message(msg, self._expect[sender])
            except wire.WireError as exc:
                self.reject(exc.reason, sender, exc.detail)
                return
            key = (m.step, m.round)
            if key < self._key():
                if not self.waits.past(sender, key):
                    self.reject("stale", sender, f"marginal of step {m.step} round {m.round}, robot at {self._key()}")
                return
            if m.step > self.steps or m.step >= self.state.step + MAX_AHEAD:
                self.reject("future", sender, f"marginal of step {m.step}, robot at step {self.state.step} of "
                            f"{self.steps}")
                return
            if sender in self._inbox.get(key, ()):
                self.reject("duplicate", sender, f"second marginal of step {m.step} round {m.round}")
                return
            self.waits.accepted(sender, key)
            self.messages_received += 1
            self._inbox[key][sender] = m
            self._advance()
        except Exception as exc:  # nothing may escape a callback
            self.reject("internal", sender, f"{type(exc).__name__}: {exc}")

    def _on_sightings(self, msg: bytes) -> None:
        try:
            if len(msg) > self._max_sight_bytes:
                self.reject("oversized", "player", f"{len(msg):,} bytes")
                return
            try:
                step, rows = landmark_wire.decode_sightings(msg, self._sight_expect)
            except wire.WireError as exc:
                self.reject(exc.reason, "player", exc.detail)
                return
            if step in self._received:  # sent again (the player resends when a robot waits too long)
                self.counters["frames_again"] += 1
                return
            self._received.add(step)
            while self._contiguous in self._received:
                self._contiguous += 1
            if step >= self.state.step:
                self._frames[step] = rows
            self.counters["frames"] += 1
            self._advance()
        except Exception as exc:  # nothing may escape a callback
            self.reject("internal", "player", f"{type(exc).__name__}: {exc}")

    def _on_pose(self, msg: PoseStamped) -> None:
        self.counters["poses"] += 1  # the robot's path (for viewers and the report); the sightings carry their poses

    # ---- the steps -----------------------------------------------------------
    def _after_start(self) -> None:
        if self.reading is not None:
            self._publish_estimate()
        self._publish_status(force=True)

    def _watchdog(self) -> None:
        try:
            if not self._start_if_ready() or self.finished:
                return
            self._advance(timed_out=self.waits.overdue(self._missing(), self._created))
            self._publish_status()
        except Exception as exc:
            self.reject("internal", "watchdog", f"{type(exc).__name__}: {exc}")

    def _adapting(self) -> bool:
        return self.state.round == self.rounds

    def _missing(self) -> list[int]:
        return [] if self._adapting() else self.waits.waiting_for(self._inbox.get(self._key(), {}))

    def _advance(self, *, timed_out: bool = False) -> None:
        """Take every phase whose inputs are complete (or whose wait for neighbours has timed out)."""
        timed_out_key = self._key() if timed_out else None
        while self.started and not self.finished:
            t = self.state.step
            if self._adapting():
                if t not in self._frames:
                    return
                self._adapt(self._frames.pop(t))
                continue
            missing = self._missing()
            if missing:
                if not self.waits.over(missing, self._created, self._key() == timed_out_key):
                    return
                self.waits.time_out(missing)
            key = self._key()
            inbox = self._inbox.pop(key, {})
            self.waits.took(key, inbox)
            self.waits.ready_since = None
            self._combine(inbox)

    def _combine(self, inbox: dict[int, Message]) -> None:
        self._phase(lambda: marginal.combine(self.ctx, self.state, inbox),
                    lambda: marginal.combine(self.ctx, self.state, {}))

    def _measurements(self, t: int, rows: np.ndarray) -> list[Measurement]:
        """The sightings of step ``t`` as the batch simulator gives them (:meth:`LandmarkProblem.measurements`)."""
        p = self.problem
        return [Measurement(self.robot_id, int(r[0]), t, r[1:3], p.noise_cov, p.model, r[3:6]) for r in rows]

    def _adapt(self, rows: np.ndarray) -> None:
        meas = self._measurements(self.state.step, rows)
        self.counters["sightings"] += len(meas)
        self._phase(lambda: marginal.adapt(self.ctx, self.state, meas),
                    lambda: marginal.adapt(self.ctx, self.state, []))

    def _phase(self, run: Callable[[], Any], without_inputs: Callable[[], Any]) -> None:
        try:
            state, outbox = run()
            if not is_healthy(state.belief):
                raise NotPositiveDefiniteError("the new belief is not finite and positive definite")
        except (ValueError, NotPositiveDefiniteError, np.linalg.LinAlgError, FloatingPointError) as exc:
            self.reject("step_failed", "step", f"{type(exc).__name__}: {exc}")  # keep the belief, go on without
            state, outbox = without_inputs()
        new_step = state.step != self.state.step
        self.state = state
        self.waits.step_started = time.monotonic()
        if new_step and self.first_step_at is None:
            self.first_step_at = time.monotonic()
        at_reading = (state.round == self.rounds) if self.pooled else (state.round == 0)
        last = state.step >= self.steps
        if last and not (self.pooled and not at_reading):
            outbox = []  # the run ends here: no step of a neighbour uses these
        self._publish_outbox(outbox)
        if at_reading:
            self.reading = state
            self.estimate_step = state.step
            self._publish_estimate()
            if self.on_step is not None:
                self.on_step(self)
        if last and at_reading:
            self._finish()
        elif new_step:
            self._status_every(state.step)

    # ---- publishing ----------------------------------------------------------
    def _encode_message(self, m: Message) -> bytes:
        return wire.encode_message(m, "marginal", self.rounds)

    def estimate(self) -> InfoGaussian:
        """The belief at the latest reading (before the first, the prior)."""
        return (self.reading if self.reading is not None else self.state).belief

    def landmark_moments(self) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
        """``(ids (k,), means (k, 2), covs (k, 2, 2))`` of every landmark held, from the latest reading."""
        g = self.estimate()
        cov = np.linalg.inv(g.info)
        mean = cov @ g.eta
        k = len(g.var_ids)
        blocks = cov.reshape(k, 2, k, 2)[np.arange(k), :, np.arange(k), :]
        return np.asarray(g.var_ids, dtype=np.int64), mean.reshape(k, 2), 0.5 * (blocks + blocks.transpose(0, 2, 1))

    def _publish_estimate(self) -> None:
        if not (listened(self._pub_estimate) or listened(self._pub_markers)):
            return  # computed only when someone listens (recorder, viewer, topic echo)
        ids, means, covs = self.landmark_moments()
        stamp = time.time_ns()
        self._pub_estimate.publish(landmark_wire.encode_landmark_estimate(self.robot_id, self.estimate_step, ids,
                                                                          means, covs))
        if listened(self._pub_markers):
            self._pub_markers.publish(landmark_markers(self.robot_id, ids, means, covs, stamp))

    def status_values(self) -> dict[str, object]:
        waiting = "" if self.finished else ("points" if self._adapting() else "neighbours")
        v: dict[str, object] = {
            "step": self.state.step, "estimate_step": self.estimate_step, "steps": self.steps,
            "scans": self._contiguous, "scans_used": self.state.step, "waiting_for": waiting,
            "finished": self.finished, "messages_sent": self.messages_sent, "bytes_sent": self.bytes_sent,
            "messages_received": self.messages_received, "rejected_total": sum(self.rejected.values()),
            "silent_neighbors": ",".join(str(j) for j in sorted(self.waits.silent)),
        }
        v.update(sorted(self.counters.items()))
        v.update(rejection_values(self.rejected))
        return v

    def end_summary(self) -> str:
        return (f"landmark robot {self.robot_id}: step {self.state.step} of {self.steps}, "
                f"{self.counters['sightings']} sightings, {self.messages_sent} marginals sent "
                f"({self.bytes_sent:,} bytes), {self.messages_received} received, {rejection_text(self.rejected)}, "
                f"{self.counters['timeouts']} timeouts")


def _validate(p: dict[str, Any]) -> None:
    if p["robot_id"] < 0 or p["robot_id"] >= limits.MAX_AGENTS:
        raise ConfigurationError("parameter robot_id is required (0..n-1)")
    if not p["dataset"]:
        raise ConfigurationError("parameter dataset is required: the MR.CLAM dataset directory")
    for name, choices in (("graph", GRAPHS), ("holding", NODE_HOLDINGS), ("loss", LOSS_KINDS)):
        if p[name] not in choices:
            raise ConfigurationError(f"parameter {name} {p[name]!r} is unknown; choose {' or '.join(choices)}")


USAGE = ["ros2 run dmsmd_ros landmark_agent --ros-args -p robot_id:=N -p dataset:=DIR [-p NAME:=VALUE ...]"]
ABOUT = """One robot of an MR.CLAM team: it estimates the landmarks it holds by marginal DMSMD, from the player's
sightings (robot_<i>/landmark_sightings) and its neighbours' marginals (landmark_agent_<j>/to_<i>), and publishes
their means and covariances (landmark_agent_<i>/landmarks, msg_schemas/landmark_estimate.md) and markers with
2-sigma ellipses (landmark_agent_<i>/landmark_markers). Every robot and the player read the same dataset with the
same window: they build the same landmark problem (docs/mrclam.md, "With ROS")."""
NOTES = """Exit status: 0 when done (every window, with exit_when_done) or stopped by SIGINT or SIGTERM, 2 on bad
parameters or a bad dataset file (one line naming the file and the line)."""
EXAMPLES = ["ros2 run dmsmd_ros landmark_agent --ros-args -p robot_id:=0 -p dataset:=DIR/mrclam6 -p loss:=huber"]


def help_text() -> str:
    from ..conventions.params import help_text as render

    return render(usage=USAGE, about=ABOUT, table=LANDMARK_AGENT_PARAMETERS, notes=NOTES, examples=EXAMPLES)


def main(args: list[str] | None = None) -> int:
    from ..conventions.runner import run_executable

    def node(argv: list[str]) -> LandmarkAgentNode:
        return LandmarkAgentNode(node_name=name_from_command_line(argv, "robot_id", "landmark_agent",
                                                                  "landmark_agent"))

    return run_executable(args, help_text, node, exit_attr="finished")


if __name__ == "__main__":
    from dmsmd_ros.ros.conventions import stop as _stop

    sys.exit(_stop.run(main))
