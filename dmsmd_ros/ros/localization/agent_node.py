"""The ``agent`` executable: one rclpy node per agent, calling the core's step functions.

Data flow of one synchronous step (docs/design.md §7): the world publishes
measurements(t) -> the agent holds every active neighbour's message(t) ->
``algorithm.step`` (edge merging -> geometric pooling -> likelihood update) ->
the agent publishes its messages(t+1), its estimate and (every
``status_every`` steps) its status.

Modes:

* ``sync`` — rounds keyed by step number.  A neighbour whose step-t message
  has not arrived ``timeout`` seconds after the agent became ready is left out
  of that step (weights renormalized; counted); after ``silence_after``
  consecutive misses it is *silent* and not waited for until it is heard again.
  An agent that finds its neighbours two or more steps ahead (it was restarted)
  jumps to their step and continues from its belief.
* ``async`` — a timer at ``rate`` Hz steps with the newest message of each
  neighbour younger than ``max_age`` seconds and the newest unused measurements.

The pooling algorithms (``full``, ``marginal``) run the phases of a step
(:mod:`dmsmd_ros.core.algorithms.base`, "Rounds and readings"): in sync mode each of the
``rounds`` pooling rounds waits for the neighbours' messages keyed ``(step, round)`` (timeouts
and silences per round) and ``combine`` pools them; ``adapt`` then applies the measurements of
the step.  The estimate is published (and handed to ``on_step``) where the configured reading
is: after ``adapt`` (``updated``) or after the last round (``pooled``; the run then ends with
the rounds of the last step, whose messages it uses).  The options come from the scenario's
``estimation`` block, overridden by the parameters ``estimate``, ``likelihood_scale``,
``rounds``, ``split_prior``, ``momentum`` and ``covariance``.

Everything received is decoded by :mod:`dmsmd_ros.ros.interfaces.wire`; a rejection is
counted per reason (status topic, ``rejected.<reason>``) and logged once per
reason and sender.

The node is ``<namespace>/agent_<agent_id>`` (namespace ``/dmsmd`` unless remapped with
``-r __ns:=``); its topics are relative names under it (:mod:`..interfaces.topics`).  The executable takes
the node name from the ``agent_id`` its ROS arguments give it (:mod:`..conventions.rosargs`), so a
parameters file alone starts the right node.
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
from rclpy.node import Node

from ...core import fold_test
from ...core.algorithms import ALGORITHMS, AgentContext, Message
from ...core.algorithms.base import at_reading as at_reading_point
from ...core.gaussian import InfoGaussian, NotPositiveDefiniteError, covariance, is_healthy, marginal_moments, mean
from ...core.initialization import needs_start
from ...core.measurements import Measurement
from ...core.pooled_neighbours import PooledNeighbours
from ...core.referenced_readings import referenced
from ...core.scenario import Scenario, ScenarioError
from ..conventions.node_names import check_name, name_from_overrides
from ..conventions.params import ConfigurationError, ReplacedParameterError, declare_all
from ..conventions.rejections import Rejections, rejection_text, rejection_values
from ..interfaces import qos, topics, wire
from ..interfaces.start_wire import decode_start, encode_start
from ..network.catch_up import CatchUp
from ..network.driver_loop import node_options
from ..network.first_messages import FirstMessages
from ..network.modes import watchdog_period
from ..network.neighbour_waits import NeighbourWaits
from ..network.outbox import Outbox
from ..network.status import NodeStatus
from ..network.ticker import Ticker, periodic
from ..recording.tap import PublisherTap, listened, tapped
from .configuration import (
    AGENT_PARAMETERS,
    check_parameters,
    check_prior_resolvable,
    help_text,
    load_scenario_parameter,
    node_name_from_args,
    with_pooling_parameters,
)
from .expectations import marginal_expectations
from .faults import ReceiveFaults
from .sensor_inputs import SensorInputs
from .start_phase import StartPhase


class AgentNode(NodeStatus, CatchUp, FirstMessages, Outbox, Rejections, Node):
    """One agent of the network, the node ``<namespace>/agent_<agent_id>`` (``node_name`` None: from
    the ``agent_id`` of ``parameter_overrides``).  ``scenario`` may be passed directly by the
    in-process driver."""

    neighbour_kind = "agent"

    def __init__(
        self,
        *,
        node_name: str | None = None,
        namespace: str = topics.DEFAULT_NAMESPACE,
        scenario: Scenario | None = None,
        parameter_overrides: list[rclpy.parameter.Parameter] | None = None,
        context: rclpy.context.Context | None = None,
        on_step: Callable[[AgentNode], None] | None = None,
        lightweight: bool = False,
        ticker: Ticker | None = None,
        tap: PublisherTap | None = None,
    ) -> None:
        if node_name is None:
            node_name = name_from_overrides(parameter_overrides, "agent_id", "agent", "agent")
        # lightweight (the in-process driver): network/driver_loop.py, node_options
        super().__init__(node_name, namespace=namespace, context=context,
                         **node_options(parameter_overrides, lightweight))
        try:
            self.params = p = declare_all(self, AGENT_PARAMETERS)
        except ReplacedParameterError as exc:
            raise ConfigurationError(str(exc)) from None
        self.scenario = scenario if scenario is not None else load_scenario_parameter(p["scenario"])
        check_parameters(p, self.scenario)
        try:
            check_prior_resolvable(self.scenario, p["mode"], p["input"])
        except ScenarioError as exc:
            raise ConfigurationError(f"scenario: {exc}") from None
        self.scenario = with_pooling_parameters(p, self.scenario)
        check_name(self, "agent", "agent_id", p["agent_id"], "an agent's")
        if p["step_size"]:
            from ...core.cli import parse_step_size

            try:
                self.scenario = self.scenario.with_step_size(parse_step_size(p["step_size"]))
            except ScenarioError as exc:
                raise ConfigurationError(f"parameter step_size: {exc}") from None
        self.agent_id = i = int(p["agent_id"])
        #: the start computed from the first measurements, before step 0 (start_phase.py); None: the prior as given
        self.start_phase: StartPhase | None = None
        if needs_start(self.scenario):
            self.start_phase = StartPhase(self.scenario, i, int(p["steps"]), int(p["max_future"]))
            self.scenario = self.start_phase.placeholder  # until the start: nothing steps before it is resolved
        options: dict[str, Any] = {}
        if p["algorithm"] == "gabp" and p["damping"]:
            options["damping"] = float(p["damping"])
        if p["algorithm"] == "cbp":
            options["cbp_alpha"] = float(p["cbp_alpha"])
        self._ctx_options = options
        self.ctx = AgentContext.from_scenario(self.scenario, i, **options)
        self.alg = ALGORITHMS[p["algorithm"]]
        self.algorithm = p["algorithm"]
        self.mode = p["mode"]
        # the pooling algorithms run the phases of a step (module docstring); the others whole steps
        self.phased = hasattr(self.alg, "combine")
        self.rounds = self.ctx.pooling.rounds if self.phased else 1
        self.pooled = self.phased and self.ctx.pooling.estimate == "pooled"
        if self.rounds > 1 and self.mode != "sync":
            raise ConfigurationError(f"rounds = {self.rounds} needs mode sync (async mode pools once per step)")
        self.ns = self.get_namespace()  # the topics are relative names under it
        self.on_step = on_step
        self.counters: Counter[str] = Counter()
        self.rejected: Counter[str] = Counter()
        self._logged: set[tuple[str, int | str]] = set()
        self.messages_received = 0  # neighbour messages accepted (sent: network/outbox.py)
        self.finished = False
        self.first_step_at: float | None = None  # when the first step completed (rates after start-up)
        self.on_finish: Callable[[], None] | None = None
        self.step_times: list[float] = []
        self._step_phase_time = 0.0  # the phases of the current step so far (pooling algorithms)

        sensing = p["input"] == "sensors"  # readings of drivers (docs/sensors.md), not the world's measurements
        self._expect = marginal_expectations(self.scenario, self.ctx, self.algorithm, self.rounds, sensors=sensing)
        self._max_bytes = {j: e.max_bytes for j, e in self._expect.items()}
        self._meas_expect = wire.MeasurementExpect.of(self.scenario, i)
        self._max_measurement_bytes = self._meas_expect.max_bytes

        data_qos = qos.data_profile(int(p["qos_depth"]), p["qos_reliability"])
        meas_qos = qos.data_profile(int(p["qos_depth"]))
        # tap: the driver's recording (recording/tap.py) gets what these publish
        rel = topics.RELATIVE  # relative names: the topics live under the node's namespace
        self._pub_to = {
            j: tapped(self.create_publisher(wire.Float64MultiArray, topics.marginal(rel, i, j), data_qos), tap)
            for j in self.ctx.neighbors
        }
        self._pub_estimate = tapped(self.create_publisher(wire.PoseWithCovarianceStamped, topics.estimate(rel, i),
                                                          qos.report_profile()), tap)
        self._pub_status = tapped(self.create_publisher(wire.DiagnosticArray, topics.status(rel, i),
                                                        qos.report_profile()), tap)
        for j in self.ctx.neighbors:
            self.create_subscription(wire.Float64MultiArray, topics.marginal(rel, j, i),
                                     partial(self._on_marginal_raw, j), data_qos, raw=True)
        #: the sensor inputs (input: sensors), or None: the world's measurement topic
        self.sensors = SensorInputs(self, self.scenario, i, p, qos.data_profile(int(p["qos_depth"]),
                                    p["sensor_reliability"]), self.reject, self.counters,
                                    self._now_ns) if sensing else None
        #: sensors: the readings wait until every neighbour's marginal has been pooled once (core/pooled_neighbours.py)
        self._pooled_neighbours = PooledNeighbours(self.ctx.neighbors) if self.sensors is not None else None
        if self.sensors is None:
            self.create_subscription(wire.Float64MultiArray, topics.measurements(rel, i), self._on_measurements,
                                     meas_qos, raw=True)
        if self.start_phase is not None:  # the start's exchange with the neighbours (msg_schemas/start.md)
            self._pub_start = {j: tapped(self.create_publisher(wire.Float64MultiArray, topics.start(rel, i, j),
                                                               qos.data_profile(10)), tap) for j in self.ctx.neighbors}
            for j in self.ctx.neighbors:
                self.create_subscription(wire.Float64MultiArray, topics.start(rel, j, i),
                                         partial(self._on_start_raw, j), qos.data_profile(10), raw=True)

        # state
        self.state, outbox = self.alg.init(self.ctx)
        #: the state at the latest reading (what the estimate topic publishes); None before the first
        self.reading = None if self.pooled else self.state
        #: the state whose marginals the agent sent last (the consensus gap on the wire is theirs)
        self.sent_state = self.state
        #: the step of the latest estimate on the estimate topic (in the status: the report maps each
        #: estimate message to its step by it); -1 before the first (the pooled reading comes after
        #: the first pooling round)
        self.estimate_step = -1 if self.pooled else 0
        self._inbox: dict[tuple[int, int], dict[int, Message]] = defaultdict(dict)  # (step, round) -> sender -> msg
        self._meas: dict[int, list[Measurement]] = {}
        self._latest: dict[int, tuple[float, Message]] = {}  # async: sender -> (received, message)
        self._latest_meas: tuple[int, list[Measurement]] | None = None
        self._listening: set[int] = set()  # neighbours whose own subscription to my messages has matched
        # timeouts, silences, late messages and catch-ups, as the mapping robots have them (network/neighbour_waits.py)
        self.waits = NeighbourWaits(self.ctx.neighbors, self.params, self.counters, self.get_logger())
        self.silent = self.waits.silent
        self._ahead: dict[int, Message] = {}  # sender -> latest valid message two or more steps ahead
        self._last_status = 0.0
        self.status_name = f"dmsmd/agent_{i}"
        #: the fold test (core/fold_test.py): my own measurement rows of the last steps, in my observed edges' order
        self._own_targets = self.scenario.directed_edges[self.scenario.directed_edges[:, 0] == i, 1]
        self._own_rows: deque[np.ndarray] = deque(maxlen=fold_test.WINDOW)
        self.faults = ReceiveFaults(float(p["drop_probability"]), float(p["max_delay"]), int(p["fault_seed"]))

        # the first messages wait until every neighbour's subscription has matched (or start_timeout)
        self.started = False
        self._initial_outbox = outbox
        self._created: float | None = None  # set when the node first runs (spinning began)
        period = 1.0 / float(p["rate"])
        if self.mode == "async":
            periodic(self, ticker, period, self._async_tick)
        else:
            periodic(self, ticker, watchdog_period(float(p["rate"]), float(p["timeout"])), self._watchdog)
        if self.faults.active:
            periodic(self, ticker, 0.002, self._release_delayed)
        hello = (f"agent {i}/{self.scenario.n}: {self.algorithm}, {self.mode}, neighbours {list(self.ctx.neighbors)}, "
                 f"holds {len(self.ctx.variables)} positions")
        # in the single-process driver (lightweight) hundreds of these lines would bury the progress bar
        (self.get_logger().debug if lightweight else self.get_logger().info)(hello)

    # ---- receiving -----------------------------------------------------------
    def _on_marginal_raw(self, sender: int, msg: bytes) -> None:
        try:
            if self.start_phase is not None and not self.start_phase.resolved:
                # a neighbour that started first: read once I have resolved mine
                if not self.start_phase.keep_early(sender, msg, self.rounds):
                    self.reject("early", sender, "more marginals than a start's wait can hold")
                return
            # before anything else: a huge message costs nothing more
            if self.oversized(msg, self._max_bytes[sender], sender, "message on this topic"):
                return
            if self.faults.active:
                self.faults.receive(sender, msg, self._on_marginal)
            else:
                self._on_marginal(sender, msg)
        except Exception as exc:  # nothing may escape a callback
            self.reject("internal", sender, f"{type(exc).__name__}: {exc}")

    def _release_delayed(self) -> None:
        try:
            self.faults.release(self._on_marginal)
        except Exception as exc:  # nothing may escape a callback
            self.reject("internal", "faults", f"{type(exc).__name__}: {exc}")

    def _on_marginal(self, sender: int, msg: bytes) -> None:
        try:
            m = wire.decode_message(msg, self._expect[sender])
        except wire.WireError as exc:
            self.reject(exc.reason, sender, exc.detail)
            return
        if self.mode == "async":
            self.waits.heard_from(sender)
            self.messages_received += 1
            self._latest[sender] = (time.monotonic(), m)
            return
        t = self.state.step
        key = (m.step, m.round)
        last = int(self.params["steps"])
        if key < self._key():
            if self.waits.past(sender, key):  # late, not stale: counted, and waited for again
                return
            self.reject("stale", sender, f"message for {_step_text(key, self.rounds)}, agent is at "
                        f"{_step_text(self._key(), self.rounds)}")
            return
        if last and m.step > last:
            self.reject("future", sender, f"message for step {m.step}, agent is at step {t} of {last}")
            return
        if m.step >= t + int(self.params["max_future"]):
            # far ahead (I was restarted, or stopped, while my neighbours went on): not kept for pooling,
            # so the inbox stays within max_future steps; only as this neighbour's latest evidence that
            # I am behind (a catch-up needs every active neighbour ahead)
            self.counters["far_ahead"] += 1
            self.waits.accepted(sender, key)
            self.messages_received += 1
            self._ahead[sender] = m
            return
        if sender in self._inbox.get(key, ()):
            self.reject("duplicate", sender, f"second message for {_step_text(key, self.rounds)}")
            return
        # accepted: only now may it end a silence or count as evidence that I am behind
        self.waits.accepted(sender, key)
        self.messages_received += 1
        if last and m.step == last and not self.pooled:
            self.counters["after_last_step"] += 1  # a neighbour's final message: no step of mine uses it
            return
        self._inbox[key][sender] = m
        if m.step >= t + 2:
            self._ahead[sender] = m  # the latest accepted message of each neighbour that is ahead of me
        self._advance()

    def _on_measurements(self, msg: bytes) -> None:
        try:
            self._receive_measurements(msg)
        except Exception as exc:  # nothing may escape a callback
            self.reject("internal", "world", f"{type(exc).__name__}: {exc}")

    def _receive_measurements(self, msg: bytes) -> None:
        if self.oversized(msg, self._max_measurement_bytes, "world", "measurement message"):
            return
        try:
            batch = wire.decode_measurements(msg, self._meas_expect)
        except wire.WireError as exc:
            self.reject(exc.reason, "world", exc.detail)
            return
        if self.mode == "async":
            if self._latest_meas is None or batch.step > self._latest_meas[0]:
                self._latest_meas = (batch.step, list(batch.rows))
            return
        t = self.state.step
        if batch.step < t:
            self.counters["measurements_stale"] += 1
            return
        last = int(self.params["steps"])
        if batch.step >= t + int(self.params["max_future"]):
            self.reject("future", "world", f"measurements for step {batch.step}, agent is at step {t}"
                        + (f" of {last}" if last else ""))
            return
        if last and batch.step >= last:
            # a world that does not know this agent's `steps` serves beyond them: no step of mine uses it
            self.counters["measurements_after_last_step"] += 1
            return
        if batch.step in self._meas:
            self.counters["measurements_repeated"] += 1
            return
        self._meas[batch.step] = list(batch.rows)
        self._advance()

    # ---- the start, before step 0 (start_phase.py) ----------------------------
    def _on_start_raw(self, sender: int, msg: bytes) -> None:
        try:
            sp = self.start_phase
            assert sp is not None
            if self.oversized(msg, sp.max_bytes, sender, "start message"):
                return
            try:
                tables, held = decode_start(msg, sp.flood, sender)
            except wire.WireError as exc:
                self.reject(exc.reason, sender, exc.detail)
                return
            self.counters["start_messages_received"] += 1
            new = sp.flood.merge(tables)
            if new:  # forwarded at once: the flood's rounds are its depth
                self._send_start({j: sp.flood.tables for j in self.ctx.neighbors if j != sender}, only=new)
            if held < self.scenario.n and sp.may_reply(sender, time.monotonic()):
                self._send_start({sender: sp.flood.tables})
            self._run_start_phase()
        except Exception as exc:  # nothing may escape a callback
            self.reject("internal", sender, f"{type(exc).__name__}: {exc}")

    def _send_start(self, to: dict[int, dict[int, np.ndarray]], only: list[int] | None = None) -> None:
        sp = self.start_phase
        assert sp is not None
        for j, tables in to.items():
            chosen = tables if only is None else {k: tables[k] for k in only}
            raw = encode_start(self.agent_id, sp.flood.available, chosen, len(sp.flood.tables))
            self._pub_start[j].publish(raw)
            self.counters["start_messages_sent"] += 1
            self.counters["start_bytes_sent"] += len(raw)  # apart from bytes_sent: that is the steps' messages

    def _run_start_phase(self) -> None:
        """Take my own table once the world's first K steps are here, flood, and resolve the start once
        every table is held: then the context, the belief and the step-0 messages are those of the start."""
        sp = self.start_phase
        if sp is None or sp.resolved:
            return
        now = time.monotonic()
        if not sp.holds_own:
            rows = sp.own_rows(self._meas)
            if rows is None:
                return
            sp.hold(rows)
            self._send_start({j: sp.flood.tables for j in self.ctx.neighbors})
            sp.sent_at = now
        elif not sp.flood.complete and now - sp.sent_at >= float(self.params["resend_start_after"]):
            self._send_start({j: sp.flood.tables for j in self.ctx.neighbors})  # a lost message: again
            sp.sent_at = now
        if not sp.flood.complete:
            return
        resolved, init = sp.resolve()
        sp.done(init, now)
        self.scenario = resolved
        self.ctx = AgentContext.from_scenario(resolved, self.agent_id, **self._ctx_options)
        self._expect = marginal_expectations(resolved, self.ctx, self.algorithm, self.rounds, sensors=False)
        self._max_bytes = {j: e.max_bytes for j, e in self._expect.items()}
        self.state, self._initial_outbox = self.alg.init(self.ctx)
        self.reading = None if self.pooled else self.state
        self.sent_state = self.state
        early, sp.early = sp.early, []
        for sender, msg in early:  # the neighbours' step-0 messages that came while I was computing
            self._on_marginal_raw(sender, msg)
        mu = resolved.prior.points[self.agent_id]
        self.get_logger().info(f"start: at ({', '.join(f'{v:.3f}' for v in mu)}) from the first "
                               f"{sp.flood.available} steps of every agent, {sp.seconds:.1f} s")

    # ---- synchronous rounds --------------------------------------------------
    def _key(self) -> tuple[int, int]:
        """``(step, round)`` of the messages the agent uses next (after the last round: ``(step, rounds)``)."""
        return self.state.step, getattr(self.state, "round", 0)

    def _adapting(self) -> bool:
        """Every pooling round of the step is done: the measurements are next."""
        return self.phased and self.state.round == self.rounds

    def _waiting_for(self) -> list[int]:
        if self._adapting():
            return []
        return self.waits.waiting_for(self._inbox.get(self._key(), {}))

    def _advance(self, *, timed_out: bool = False) -> None:
        """Take every phase (or step) whose inputs are complete (or whose wait has timed out).
        ``timed_out`` is about the wait of the phase due at the call, not of the ones after it."""
        timed_out_key = self._key() if timed_out else None
        while self.started and not self.finished:
            timed_out = timed_out_key is not None and self._key() == timed_out_key
            t = self.state.step
            if self._adapting():
                if not self._has_measurements(t):
                    return
                self._do_adapt(self._meas.pop(t))
                continue
            if not self.phased and not self._has_measurements(t):
                self.waits.ready_since = None
                return
            missing = self._waiting_for()
            if missing:
                if not self._go_on_without(missing, t, timed_out):
                    return
                timed_out_key = None
            key = self._key()
            inbox = self._inbox.pop(key, {})
            self.waits.took(key, inbox)
            if self.phased:
                self._do_combine(inbox)
            else:
                self._do_step(inbox, self._meas.pop(t))
            self.waits.ready_since = None

    def _has_measurements(self, t: int) -> bool:
        """The measurements of step t are here: the world's, or (sensors) the readings of the windows
        closed since the last step, taken once one has closed."""
        if t not in self._meas and self.sensors is not None:
            rows = self.sensors.take(t)
            if rows is not None:
                self._meas[t] = rows
        return t in self._meas

    def _may_start(self) -> bool:
        """The step-0 messages (:mod:`..network.first_messages`) wait for the start, if there is one."""
        if self.start_phase is not None and not self.start_phase.resolved:
            self._run_start_phase()
            if not self.start_phase.resolved:
                self._publish_status()  # the world serves the start's steps from it
                return False
        return True

    def _after_start(self) -> None:
        if self.reading is not None:
            self._publish_estimate()
        self._publish_status(force=True)

    def _watchdog(self) -> None:
        try:
            if not self._start_if_ready() or self.mode != "sync" or self.finished:
                return
            self._maybe_catch_up(self.state.step)
            missing = self._waiting_for()
            if self.waits.overdue(missing, self._created):
                self._advance(timed_out=True)
            elif not missing and (self.phased or self._has_measurements(self.state.step)):
                self._advance()
            self._publish_status()
        except Exception as exc:
            self.reject("internal", "watchdog", f"{type(exc).__name__}: {exc}")

    # ---- catching up (network/catch_up.py) ------------------------------------
    def _inbox_key(self, m: Message) -> tuple[int, int]:
        return m.step, m.round

    def _restart_at(self, target: int, key: tuple[int, int]) -> list[Message]:
        """Continue from ``key`` (the pooling algorithms: its round; the others: step ``target``) with
        my belief; the measurements of the steps skipped go."""
        if self.phased:
            self.state, outbox = self.alg.restart_at(self.ctx, self.state, *key)
        else:
            self.state, outbox = self.alg.restart_at(self.ctx, self.state, target)
        for step in [x for x in self._meas if x < target]:
            del self._meas[step]
        return outbox

    # ---- asynchronous timer --------------------------------------------------
    def _async_tick(self) -> None:
        try:
            if not self._start_if_ready() or self.finished:
                return
            now = time.monotonic()
            max_age = float(self.params["max_age"])
            t = self.state.step
            inbox = {j: Message(m.sender, m.receiver, t, m.gaussian)
                     for j, (ts, m) in self._latest.items() if now - ts <= max_age}
            self.counters["aged_out"] += sum(1 for ts, _ in self._latest.values() if now - ts > max_age)
            meas: list[Measurement] = []
            if self.sensors is not None:
                meas = self.sensors.take(t) or []
            elif self._latest_meas is not None:
                meas = [Measurement(z.observer, z.target, t, z.z, z.noise_cov, z.model) for z in self._latest_meas[1]]
                self._latest_meas = None
            if self.algorithm in ("gabp_online", "cbp") or not self.params["reuse_messages"]:
                for j in inbox:  # each message is pooled once (the online BP forms always)
                    del self._latest[j]
            self._do_step(inbox, meas)
        except Exception as exc:
            self.reject("internal", "timer", f"{type(exc).__name__}: {exc}")

    # ---- the step ------------------------------------------------------------
    def _do_step(self, inbox: dict[int, Message], meas: list[Measurement]) -> None:
        """One whole step (the BP family; async mode); the pooling algorithms: combine, then adapt."""
        if self.phased:
            self._do_combine(inbox)
            if not self.finished:
                self._do_adapt(meas)
            return
        self._note_pooled(inbox)
        meas = self._admitted(meas)
        started = time.perf_counter()
        state, outbox = self._guarded(lambda: self.alg.step(self.ctx, self.state, inbox, meas),
                                      lambda: self.alg.step(self.ctx, self.state, {}, []))
        self._after_phase(state, outbox, started)

    def _do_combine(self, inbox: dict[int, Message]) -> None:
        self._note_pooled(inbox)
        started = time.perf_counter()
        state, outbox = self._guarded(lambda: self.alg.combine(self.ctx, self.state, inbox),
                                      lambda: self.alg.combine(self.ctx, self.state, {}))
        self._after_phase(state, outbox, started)

    def _do_adapt(self, meas: list[Measurement]) -> None:
        meas = self._admitted(meas)
        started = time.perf_counter()
        state, outbox = self._guarded(lambda: self.alg.adapt(self.ctx, self.state, meas),
                                      lambda: self.alg.adapt(self.ctx, self.state, []))
        self._after_phase(state, outbox, started)

    def _note_pooled(self, inbox: dict[int, Message]) -> None:
        if self._pooled_neighbours is not None:
            self._pooled_neighbours.pooled(inbox)

    def _admitted(self, meas: list[Measurement]) -> list[Measurement]:
        """The readings of this step to apply (sensors: none before every neighbour's marginal has been
        pooled once, :mod:`dmsmd_ros.core.pooled_neighbours`; then the ranges and bearings of placed
        neighbours, :mod:`dmsmd_ros.core.referenced_readings`; the others counted as withheld); the world's
        measurements as they are."""
        if self._pooled_neighbours is None:
            self._keep_own_rows(meas)
            return meas
        admitted, withheld = self._pooled_neighbours.admit(meas)
        if withheld:
            self._withheld(withheld, "unpooled", "no marginal of neighbours "
                           f"{sorted(self._pooled_neighbours.missing)} pooled yet (readings are applied once "
                           "every neighbour's has been)")
        admitted, unplaced = referenced(self.alg.estimate(self.ctx, self.state), admitted)
        if unplaced:
            self._withheld(unplaced, "unplaced", "ranges or bearings of neighbours not yet placed in this "
                           "agent's belief (applied once the neighbour's own readings have placed it)")
        self.counters["readings_applied"] += len(admitted)
        return admitted

    def _keep_own_rows(self, meas: list[Measurement]) -> None:
        """The step's rows for the fold test, when they are one per observed edge (the world's)."""
        if len(meas) != len(self._own_targets):
            return
        slot = {int(j): r for r, j in enumerate(self._own_targets)}
        rows = np.zeros((len(self._own_targets), self.scenario.z_width))
        for m in meas:
            if m.target not in slot:
                return
            rows[slot[m.target], : len(m.z)] = m.z
        self._own_rows.append(rows)

    def fold(self) -> fold_test.FoldTest | None:
        """Does my belief fit my own measurements of the last steps (core/fold_test.py)?  None before the first,
        and for a belief that does not hold my neighbours (the BP family)."""
        if not self._own_rows:
            return None
        g = self.estimate()
        if not set(self._own_targets.tolist()) <= set(g.var_ids):  # a BP belief: my own position alone
            return None
        return fold_test.agent_test(self.scenario, self.agent_id, np.stack(self._own_rows), g.var_ids, mean(g).ravel(),
                                    covariance(g))

    def _withheld(self, count: int, reason: str, why: str) -> None:
        """Count withheld readings; log once per reason."""
        self.counters["readings_withheld"] += count
        if ("withheld", reason) not in self._logged:
            self._logged.add(("withheld", reason))
            self.get_logger().warning(f"step {self.state.step}: {count} readings withheld: {why}")

    def _guarded(self, run: Callable[[], tuple[Any, list[Message]]],
                 without_inputs: Callable[[], tuple[Any, list[Message]]]) -> tuple[Any, list[Message]]:
        try:
            state, outbox = run()
            if not is_healthy(self.alg.estimate(self.ctx, state)):
                raise NotPositiveDefiniteError("the new belief is not finite and positive definite")
        except (ValueError, NotPositiveDefiniteError, np.linalg.LinAlgError, FloatingPointError) as exc:
            # validated inputs should never get here; keep the belief and go on without them
            self.reject("step_failed", "step", f"{type(exc).__name__}: {exc}")
            state, outbox = without_inputs()
        return state, outbox

    def _after_phase(self, state: Any, outbox: list[Message], started: float) -> None:
        new_step = state.step != self.state.step
        self.state = state
        self.waits.step_started = time.monotonic()
        self._publish_outbox(outbox)
        if outbox:
            self.sent_state = state
        if new_step:
            self._ahead = {j: m for j, m in self._ahead.items() if m.step >= state.step + 2}
            if self.first_step_at is None:
                self.first_step_at = time.monotonic()
        if self.phased:
            self._step_phase_time += time.perf_counter() - started
            if new_step:
                self.step_times.append(self._step_phase_time)
                self._step_phase_time = 0.0
        else:
            self.step_times.append(time.perf_counter() - started)
        at_reading = at_reading_point(self.ctx, state)
        if at_reading:
            self.reading = state
            if state.step % int(self.params["estimate_every"]) == 0:
                self.estimate_step = state.step
                if listened(self._pub_estimate):
                    self._publish_estimate()  # computed only when someone listens (recorder, viewer, topic echo)
        steps = int(self.params["steps"])
        if steps and state.step >= steps and (at_reading or not self.pooled):
            self._finish()
        elif new_step:
            self._status_every(state.step)
        if at_reading and self.on_step is not None:
            self.on_step(self)

    # ---- publishing ----------------------------------------------------------
    def _encode_message(self, m: Message) -> bytes:
        return wire.encode_message(m, self.algorithm, self.rounds)

    def estimate(self) -> InfoGaussian:
        """The Gaussian at the latest reading (the configured ``estimate``; before the first
        pooled reading, the belief)."""
        return self.alg.estimate(self.ctx, self.reading if self.reading is not None else self.state)

    def own_estimate(self) -> tuple[np.ndarray, np.ndarray]:
        return marginal_moments(self.estimate(), self.agent_id)

    def _publish_estimate(self) -> None:
        mu, cov = self.own_estimate()
        # stamped with the time it holds the readings of (sensors: the end of the windows applied)
        stamp = self._now_ns() if self.sensors is None else self.sensors.applied_until_ns
        self._pub_estimate.publish(wire.encode_estimate(mu, cov, stamp))

    def _now_ns(self) -> int:
        """The node's clock in ns: ``get_clock().now()``, which costs microseconds, only while
        simulated time is active; the system clock (what it would return) otherwise."""
        clock = self.get_clock()
        return clock.now().nanoseconds if clock.ros_time_is_active else time.time_ns()

    def status_values(self) -> dict[str, object]:
        v: dict[str, object] = {
            "step": self.state.step,
            "estimate_step": self.estimate_step,
            "algorithm": self.algorithm,
            "mode": self.mode,
            "finished": self.finished,
            "messages_sent": self.messages_sent,
            "bytes_sent": self.bytes_sent,
            "rejected_total": sum(self.rejected.values()),
            "silent_neighbors": ",".join(str(j) for j in sorted(self.silent)),
        }
        v.update(sorted(self.counters.items()))
        if self.start_phase is not None:
            v.update(self.start_phase.status_values(self._meas))
        test = self.fold()
        if test is not None:
            v.update({"fold_statistic": round(float(test.statistic[0]), 3), "fold_dof": int(test.dof[0]),
                      "fold_p": float(f"{test.p_value[0]:.3g}"), "fold_window": test.window,
                      "fold_flagged": bool(test.flagged)})
        if self.sensors is not None:
            v.update(self.sensors.status_values())
        if self.faults.active:
            v["injected_drops"] = self.faults.dropped
            v["injected_delays"] = self.faults.delayed
        v.update(rejection_values(self.rejected))
        return v

    def end_summary(self) -> str:
        """The executable's last log line: what this agent did."""
        steps = int(self.params["steps"])
        c = self.counters
        return (f"agent {self.agent_id}: step {self.state.step}" + (f" of {steps}" if steps else "")
                + f", {self.messages_sent} messages sent ({self.bytes_sent:,} bytes), {self.messages_received} "
                f"received, {rejection_text(self.rejected)}"
                f", {c['timeouts']} timeouts, {c['late']} late, {c['catch_ups']} catch-ups"
                + (f", silent neighbours {sorted(self.silent)}" if self.silent else "")
                + ("" if self.sensors is None else self._sensor_summary()))

    def _sensor_summary(self) -> str:
        mu, cov = self.own_estimate()
        at = ", ".join(f"{v:.3f}" for v in mu)
        withheld = self.counters["readings_withheld"]
        return (f", {self.counters['readings']} readings ({self.counters['readings_applied']} applied"
                + (f", {withheld} withheld" if withheld else "") + "), "
                f"position ({at}) ± {float(np.sqrt(np.trace(cov) / len(mu))):.3f}")

    def _status_level_text(self, values: dict[str, object]) -> tuple[int, str]:
        """A warning also when my estimate does not fit my own measurements (the fold test)."""
        folded = values.get("fold_flagged") is True
        level = 1 if (self.silent or self.rejected or folded) else 0
        text = f"step {self.state.step}" + (": my estimate does not fit my own measurements (fold test, p "
                                            f"{values['fold_p']:g})" if folded else "")
        return level, text


def _step_text(key: tuple[int, int], rounds: int) -> str:
    return f"step {key[0]}" if rounds == 1 else f"step {key[0]} round {key[1]}"


def main(args: list[str] | None = None) -> int:
    from ..conventions.runner import run_executable

    return run_executable(args, help_text, lambda argv: AgentNode(node_name=node_name_from_args(argv)),
                          exit_attr="finished")


if __name__ == "__main__":
    from dmsmd_ros.ros.conventions import stop as _stop

    sys.exit(_stop.run(main))
