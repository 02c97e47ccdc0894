"""The ``world`` executable: owns the ground truth, publishes each agent's measurements.

Measurements of step t are a function of ``(seed, t)`` only
(:func:`dmsmd_ros.core.measurements.generate_step`), so the world keeps no
estimator state and a restarted world serves the same stream.

* ``sync``: step 0 is held back until every agent has reported (or ``start_timeout``),
  so a network started process by process begins in step.  Then, from each agent's
  status (its step s), the world publishes that
  agent's measurements for steps s .. s + lookahead not sent yet, and sends
  step s again when an agent reports the same step for ``resend_after``
  seconds (lost message, restarted world or agent).
  An agent computing the measurement-derived start (its status names ``start_steps`` K) is served
  steps 0 .. K-1 before step 0 (:mod:`dmsmd_ros.core.start_exchange`).
* ``async``: a timer at ``rate`` Hz publishes step k to every agent, k = 0, 1, ...

With ``output: sensors`` the timer at ``rate`` Hz publishes the measurements of tick k as the
standard messages of the agents' sensor inputs instead, stamped with the clock, in either mode
(:mod:`.simulated_sensors`; agents with ``input: sensors`` step on their own clocks).

The true positions go out once, latched, on ``world/ground_truth`` (relative names: the
topics live under the node's namespace, ``/dmsmd`` unless remapped).

The run ends for the world (``exit_when_done``, on by default) once every agent of the scenario
has reported its last step (``finished`` in its status), or, with ``steps``, once every step is
served (async) or every agent has reached it (sync).
"""

from __future__ import annotations

import sys
import time
from collections import OrderedDict
from functools import partial

import numpy as np
import rclpy
from rclpy.node import Node

from ...core import likelihoods
from ...core import measurements as meas
from ...core.readings import DEFAULT_PEER_FRAME
from ...core.scenario import Scenario
from ..conventions.params import (
    BOOL,
    DBL,
    INT,
    STR,
    ConfigurationError,
    ParameterTable,
    ReplacedParameterError,
    declare_all,
)
from ..conventions.params import describe as _desc
from ..interfaces import qos, topics, wire
from ..network.graph import subscriber_matched
from ..network.modes import MODES
from ..network.ticker import Ticker, periodic
from ..recording.tap import PublisherTap, tapped
from .configuration import INPUT_SOURCES, load_scenario_parameter
from .simulated_sensors import SimulatedSensors

WORLD_PARAMETERS: ParameterTable = {
    "scenario": ("", _desc("scenario: the name of an installed one (ring8) or a YAML file; the agents need the same",
                           STR, required=True)),
    "seed": (0, _desc("measurement seed", INT, int_range=(0, 2**31 - 1))),
    "mode": ("sync", _desc("sync (serve each agent's steps) | async (timer at rate)", STR)),
    "rate": (20.0, _desc("async: steps per second", DBL, float_range=(0.01, 10000.0))),
    "steps": (0, _desc("last step served is steps-1 (0: no limit)", INT, int_range=(0, 2**31 - 1))),
    "lookahead": (50, _desc("sync: serve this many steps ahead of each agent's reported step", INT,
                            int_range=(1, 100000))),
    "resend_after": (1.0, _desc("sync: resend a step to an agent stuck on it for this many seconds", DBL,
                                float_range=(0.01, 3600.0))),
    "start_timeout": (30.0, _desc("sync: wait this long for every agent's first status before serving step 0 "
                                  "to those present", DBL, float_range=(0.0, 3600.0))),
    "qos_depth": (200, _desc("history depth of the measurement publishers", INT, int_range=(1, 100000))),
    "publish_truth": (True, _desc("publish the ground truth (latched)", BOOL)),
    "output": ("world", _desc("world: each agent's step-keyed measurements (agents with input world) | sensors: "
                              "standard messages stamped with the clock, at rate Hz, whatever the mode (agents "
                              "with input sensors; docs/sensors.md)", STR)),
    "peer_frame": (DEFAULT_PEER_FRAME, _desc("output sensors: the header.frame_id naming neighbour {id}", STR)),
    "relative_covariance": (False, _desc("output sensors: relative positions as PoseWithCovarianceStamped on "
                                         "agent_<i>/relative_covariance (their covariance with each) instead of "
                                         "PointStamped on agent_<i>/relative", BOOL)),
    "max_range": (0.0, _desc("output sensors: the max_range of the simulated range readings in m (0: twice the "
                             "scenario's longest edge)", DBL, float_range=(0.0, 1e6))),
    "exit_when_done": (True, _desc("leave the executable once the run is over: every agent reported its last step, "
                                   "or (with steps) every step is served (async) or reached by every agent (sync)",
                                   BOOL)),
}


class WorldNode(Node):
    def __init__(
        self,
        *,
        node_name: str = "world",
        namespace: str = topics.DEFAULT_NAMESPACE,
        scenario: Scenario | None = None,
        parameter_overrides: list[rclpy.parameter.Parameter] | None = None,
        context: rclpy.context.Context | None = None,
        ticker: Ticker | None = None,
        tap: PublisherTap | None = None,
    ) -> None:
        super().__init__(node_name, namespace=namespace, context=context, parameter_overrides=parameter_overrides)
        try:
            self.params = p = declare_all(self, WORLD_PARAMETERS)
        except ReplacedParameterError as exc:
            raise ConfigurationError(str(exc)) from None
        if p["mode"] not in MODES:
            raise ConfigurationError(f"parameter mode {p['mode']!r} is unknown; choose sync or async")
        if p["output"] not in INPUT_SOURCES:
            raise ConfigurationError(f"parameter output {p['output']!r} is unknown; choose world or sensors")
        self.scenario = scenario if scenario is not None else load_scenario_parameter(p["scenario"])
        sc = self.scenario
        self.ns = self.get_namespace()  # the topics are relative names under it
        rel = topics.RELATIVE
        self.seed = int(p["seed"])
        self.steps = int(p["steps"])
        self.lookahead = int(p["lookahead"])
        self._messages = StepMeasurements(sc, self.seed, 4 * self.lookahead + 8)
        data_qos = qos.data_profile(int(p["qos_depth"]))
        # tap: the driver's recording (recording/tap.py) gets what these publish
        #: output sensors: the simulated drivers (their readings on the agents' sensor inputs); else None
        self.sensors: SimulatedSensors | None = None
        if p["output"] == "sensors":
            try:
                self.sensors = SimulatedSensors(self, sc, self.seed, qos=data_qos, tap=tap, peer_frame=p["peer_frame"],
                                                relative_covariance=p["relative_covariance"],
                                                max_range=float(p["max_range"]), now_ns=self._now_ns)
            except ValueError as exc:
                raise ConfigurationError(f"parameter {exc}") from None
        self._pub = [] if self.sensors else [
            tapped(self.create_publisher(wire.Float64MultiArray, topics.measurements(rel, i), data_qos), tap)
            for i in range(sc.n)]
        self._sent_up_to = [-1] * sc.n  # highest step published to each agent
        self._reported: list[tuple[int, float]] = [(-1, 0.0)] * sc.n  # last reported step, since when
        self._start_missing: dict[int, tuple[int, float]] = {}  # the start's first missing step, since when
        self.published = 0
        self.finished: set[int] = set()  # agents that reported their last step
        self.reached: list[int] = [-1] * sc.n  # the last step each agent reported
        self.done = False  # the run is over for the world (exit_when_done)
        self._seen: set[int] = set()
        self._matched: set[int] = set()  # agents whose own measurement subscription has matched
        self._started_at: float | None = None  # the first status heard starts the start_timeout clock
        self._released = False  # sync: step 0 goes out once every agent is up (or start_timeout)
        self._pub_status = tapped(self.create_publisher(wire.DiagnosticArray, topics.world_status(rel),
                                                        qos.heartbeat_profile()), tap)
        if p["publish_truth"]:
            self._pub_truth = tapped(self.create_publisher(wire.PoseArray, topics.ground_truth(rel),
                                                           qos.latched_profile()), tap)
            self._pub_truth.publish(wire.encode_truth(sc.positions, self.get_clock().now().to_msg()))
        # sync: each agent's status is what it is served from; async: only who has finished
        for i in range(sc.n):
            self.create_subscription(wire.DiagnosticArray, topics.status(rel, i), partial(self._on_status, i),
                                     qos.report_profile())
        self._next_step = 0
        if p["mode"] == "async" or self.sensors is not None:
            periodic(self, ticker, 1.0 / float(p["rate"]), self._tick)
        periodic(self, ticker, 1.0, self._heartbeat)
        self._heartbeat()  # at once (latched): a run shorter than a second still tells its seed
        how = f"{p['mode']}" if self.sensors is None else f"sensor readings at {float(p['rate']):g} Hz"
        self.get_logger().info(f"world: {sc.n} agents, {len(sc.edges)} edges, seed {self.seed}, {how}")

    def _now_ns(self) -> int:
        return self.get_clock().now().nanoseconds

    def publish_step(self, agent: int, t: int) -> None:
        self._pub[agent].publish(self._messages.message(agent, t))
        self.published += 1

    def _on_status(self, agent: int, msg: wire.DiagnosticArray) -> None:
        try:
            self._serve(agent, msg)
        except Exception as exc:  # nothing may escape a callback
            self.get_logger().error(f"status of agent {agent} not handled: {type(exc).__name__}: {exc}", once=True)

    def _serve(self, agent: int, msg: wire.DiagnosticArray) -> None:
        try:
            values = wire.decode_status(msg)
            step = int(values["step"])
        except (wire.WireError, KeyError, ValueError):
            self.get_logger().warning(f"unreadable status from agent {agent}", once=True)
            return
        self._note_progress(agent, step, values.get("finished") == "True")
        if self.params["mode"] != "sync" or self.sensors is not None:
            return
        if step < 0 or (self.steps and step > self.steps):
            self.get_logger().warning(f"status of agent {agent} reports step {step}, outside the run", once=True)
            return
        if self._pub[agent].get_subscription_count() == 0:
            return  # (a restarted agent) its subscription has not matched yet
        if agent not in self._matched:
            if not subscriber_matched(self, self._pub[agent], f"agent_{agent}"):
                return  # the agent's own subscription has not matched yet; its next status comes soon
            self._matched.add(agent)
        now = time.monotonic()
        self._seen.add(agent)
        if not self._released:
            if self._started_at is None:
                self._started_at = now
            waited = now - self._started_at
            if len(self._seen) < self.scenario.n and waited < float(self.params["start_timeout"]):
                return  # agents heartbeat their status while they wait; serve them all together
            self._released = True
            if len(self._seen) < self.scenario.n and float(self.params["start_timeout"]) > 0:
                missing = sorted(set(range(self.scenario.n)) - self._seen)
                self.get_logger().warning(f"starting without agents {missing} after {waited:.0f} s")
        last_step, since = self._reported[agent]
        if step != last_step:
            self._reported[agent] = (step, now)
        if step < last_step or step > self._sent_up_to[agent] + 1:
            # the agent restarted, or jumped ahead: serve from where it is
            self._sent_up_to[agent] = step - 1
        elif step == last_step and now - since >= float(self.params["resend_after"]):
            self._reported[agent] = (step, now)
            if not self._done(step):
                self.publish_step(agent, step)
        top = max(step + self.lookahead, self._start_top(agent, values, now))
        if self.steps:
            top = min(top, self.steps - 1)
        for t in range(self._sent_up_to[agent] + 1, top + 1):
            self.publish_step(agent, t)
        self._sent_up_to[agent] = max(self._sent_up_to[agent], top)

    def _start_top(self, agent: int, values: dict[str, str], now: float) -> int:
        """An agent computing the measurement-derived start before step 0 holds the steps ``0 .. K-1`` first
        (its status: ``start_steps`` K, ``start_missing`` the first it lacks): the last step to serve it, and
        the missing one again once it has been missing for ``resend_after``."""
        try:
            k = int(values.get("start_steps", 0))
            missing = int(values.get("start_missing", k))
        except ValueError:
            return -1
        if values.get("start_resolved") == "True" or not 0 < k <= 100000:
            return -1
        last, since = self._start_missing.get(agent, (-1, now))
        if missing != last:
            self._start_missing[agent] = (missing, now)
        elif 0 <= missing < min(k, self._sent_up_to[agent] + 1) and now - since >= float(self.params["resend_after"]):
            self._start_missing[agent] = (missing, now)
            self.publish_step(agent, missing)
        return k - 1

    def _done(self, t: int) -> bool:
        return bool(self.steps) and t >= self.steps

    def _note_progress(self, agent: int, step: int, finished: bool) -> None:
        """What the end of the run is decided on: who finished, how far each agent got."""
        if 0 <= step and (not self.steps or step <= self.steps):
            self.reached[agent] = max(self.reached[agent], step)
        if finished:
            self.finished.add(agent)
        self._check_done()

    def _check_done(self) -> None:
        n = self.scenario.n
        if self.done:
            return
        if len(self.finished) >= n:
            self.done = True
        elif self.steps and self.params["mode"] == "sync" and self.sensors is None:
            self.done = min(self.reached) >= self.steps
        elif self.steps:
            self.done = self._next_step >= self.steps
        if self.done:
            self._heartbeat()  # the final count of published messages
        if self.done and self.params["exit_when_done"]:
            self.get_logger().info("the run is over: leaving")

    def _tick(self) -> None:
        t = self._next_step
        if self._done(t):
            return
        if self.sensors is not None:
            self.sensors.publish_tick(t)
            self.published = self.sensors.published
        else:
            for i in range(self.scenario.n):
                self.publish_step(i, t)
        self._next_step += 1
        if self._done(self._next_step):
            self._check_done()

    def end_summary(self) -> str:
        """The executable's last log line: what the world did."""
        served = [s for s in self.reached if s >= 0]
        what = "measurement messages" if self.sensors is None else "sensor readings"
        return (f"world: {self.published} {what} to {self.scenario.n} agents"
                + (f" (steps 0..{self.steps - 1})" if self.steps else "")
                + f", {len(self.finished)} of {self.scenario.n} agents finished"
                + (f", agents reported steps {min(served)}..{max(served)}" if served else ""))

    def _heartbeat(self) -> None:
        self._pub_status.publish(wire.encode_status(
            "dmsmd/world", self.get_clock().now().to_msg(),
            {"published": self.published, "agents": self.scenario.n, "seed": self.seed,
             "mode": self.params["mode"], "output": self.params["output"]}))


USAGE = [
    "ros2 run dmsmd_ros world --ros-args -p scenario:=NAME|FILE [-p NAME:=VALUE ...]",
    "ros2 run dmsmd_ros world --ros-args --params-file FILE [-r __ns:=/NAMESPACE]",
]
ABOUT = """The world of a dmsmd network: it owns the true positions and publishes each agent's measurements
(agent_<i>/measurements; with output sensors as standard stamped messages on agent_<i>/range, /bearing,
/relative or /relative_covariance, as a robot's drivers would), the ground truth (world/ground_truth,
latched) and a heartbeat (world/status). The node is <namespace>/world, namespace /dmsmd unless
remapped (-r __ns:=/x); the measurements of step t depend only on (seed, t), so a restarted world
serves the same stream."""
NOTES = """With exit_when_done (the default) the world leaves once every agent has reported its last step, or
once its own steps are served (async) or reached by every agent (sync); it ends with one log line:
messages published, agents finished. Integers are accepted for double parameters.

Exit status: 0 when done or stopped by SIGINT or SIGTERM, 2 on bad parameters."""
EXAMPLES = [
    "ros2 run dmsmd_ros world --ros-args -p scenario:=ring8 -p seed:=1",
    "ros2 param dump /dmsmd/world > world.yaml && ros2 run dmsmd_ros world --ros-args --params-file world.yaml",
]


def help_text() -> str:
    from ..conventions.params import help_text as render

    return render(usage=USAGE, about=ABOUT, table=WORLD_PARAMETERS, notes=NOTES, examples=EXAMPLES)


class StepMeasurements:
    """Each agent's measurement message of a step (msg_schemas/measurements.md): its directed edges'
    rows of the step's measurements ``meas.generate_step(scenario, seed, t)``, each step drawn once for
    every agent and the latest ``keep`` steps kept."""

    def __init__(self, scenario: Scenario, seed: int, keep: int) -> None:
        self.scenario, self.seed, self.keep = scenario, seed, keep
        e = scenario.directed_edges
        self.rows = [np.searchsorted(e[:, 0], [i, i + 1]) for i in range(scenario.n)]  # agent -> (lo, hi)
        self.codes = np.array([likelihoods.get(name).code for name in scenario.models], dtype=float)
        self._steps: OrderedDict[int, np.ndarray] = OrderedDict()

    def of_step(self, t: int) -> np.ndarray:
        """Every measurement of step ``t``, ``(E, M)``."""
        z = self._steps.get(t)
        if z is None:
            z = self._steps[t] = meas.generate_step(self.scenario, self.seed, t)
            if len(self._steps) > self.keep:
                self._steps.popitem(last=False)
        return z

    def message(self, agent: int, t: int) -> bytes:
        sc = self.scenario
        lo, hi = self.rows[agent]
        return wire.encode_measurement_arrays(agent, t, sc.directed_edges[lo:hi, 1], self.codes[lo:hi],
                                              self.of_step(t)[lo:hi], sc.noise_cov[lo:hi], sc.d)


def main(args: list[str] | None = None) -> int:
    from ..conventions.runner import run_executable

    return run_executable(args, help_text, lambda argv: WorldNode(), exit_attr="done")


if __name__ == "__main__":
    from dmsmd_ros.ros.conventions import stop as _stop

    sys.exit(_stop.run(main))

