"""The ``agent`` executable: one rclpy node per agent, calling the core's step functions.

Data flow of one synchronous step (DESIGN.md §7): the world publishes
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
``rounds`` and ``split_prior``.

Everything received is decoded by :mod:`dmsmd_ros.ros.wire`; a rejection is
counted per reason (status topic, ``rejected.<reason>``) and logged once per
reason and sender.

The node is ``<namespace>/agent_<agent_id>`` (namespace ``/dmsmd`` unless remapped with
``-r __ns:=``); its topics are relative names under it (:mod:`.topics`).  The executable takes
the node name from the ``agent_id`` its ROS arguments give it (:mod:`.rosargs`), so a
parameters file alone starts the right node.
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
from rclpy.node import Node

from ..core.algorithms import ALGORITHMS, AgentContext, Message
from ..core.algorithms.base import at_reading as at_reading_point
from ..core.algorithms.base import check_supported
from ..core.gaussian import InfoGaussian, NotPositiveDefiniteError, is_healthy, marginal_moments
from ..core.measurements import Measurement
from ..core.pooling import MAX_ROUNDS, PoolingOptionsError
from ..core.pooling import from_mapping as pooling_from_mapping
from ..core.scenario import Scenario, ScenarioError, load_scenario
from . import qos, topics, wire
from .faults import ReceiveFaults
from .graph import subscriber_matched
from .neighbour_waits import NeighbourWaits
from .params import BOOL, DBL, INT, STR, ParameterTable, ReplacedParameterError, declare_all
from .params import describe as _desc
from .scenario_files import ScenarioNotFound, resolve
from .tap import PublisherTap, listened, tapped
from .ticker import Ticker, periodic

MODES = ("sync", "async")


class ConfigurationError(ValueError):
    """Bad parameters or scenario: the executable stops with this message."""


#: name -> (default, descriptor); declared up front by every agent node
AGENT_PARAMETERS: ParameterTable = {
    "agent_id": (-1, _desc("this agent's id, 0..n-1; the node is named agent_<agent_id>", INT, required=True)),
    "scenario": ("", _desc("scenario: the name of an installed one (ring8) or a YAML file; every agent and the "
                           "world need the same", STR, required=True)),
    "algorithm": ("marginal", _desc("marginal | full | gabp | gabp_online | cbp", STR)),
    "mode": ("sync", _desc("sync (rounds keyed by step) | async (timer at rate)", STR)),
    "rate": (20.0, _desc("async: steps per second; sync: watchdog rate", DBL, float_range=(0.01, 10000.0))),
    "steps": (0, _desc("stop after this many steps (0: run until shut down)", INT, int_range=(0, 2**31 - 1))),
    "step_size": ("", _desc("override the scenario's step size: 'constant:A' or 'robbins_monro:A,T0,KAPPA'", STR)),
    "timeout": (2.0, _desc("sync: seconds to wait for a neighbour's message before proceeding without it",
                           DBL, float_range=(0.0, 3600.0))),
    "silence_after": (3, _desc("sync: consecutive timeouts after which a neighbour is not waited for",
                               INT, int_range=(1, 1000000))),
    "max_age": (2.0, _desc("async: neighbour messages older than this many seconds are not pooled",
                           DBL, float_range=(0.0, 3600.0))),
    "reuse_messages": (False, _desc("async: pool a neighbour's latest message again when no newer one came "
                                    "(else each message is pooled once)", BOOL)),
    "max_future": (1000, _desc("sync: marginals this many steps ahead or more are not pooled (only the latest "
                               "of each neighbour is kept, as evidence for a catch-up); measurements that "
                               "far ahead are rejected", INT,
                               int_range=(2, 2**31 - 1))),
    "qos_depth": (200, _desc("history depth of marginal and measurement subscriptions", INT,
                             int_range=(1, 100000))),
    "qos_reliability": ("reliable", _desc("reliable | best_effort (marginals)", STR)),
    "status_every": (10, _desc("publish the status every this many steps (and when waiting)", INT,
                               int_range=(1, 1000000))),
    "estimate_every": (1, _desc("publish the estimate every this many steps", INT, int_range=(1, 1000000))),
    "damping": (0.0, _desc("gabp: message damping in [0, 1)", DBL, float_range=(0.0, 0.999))),
    "cbp_alpha": (0.8, _desc("cbp: alpha in (0, 1]", DBL, float_range=(0.001, 1.0))),
    "start_timeout": (10.0, _desc("seconds to wait for neighbours' subscriptions before the first messages",
                                  DBL, float_range=(0.0, 3600.0))),
    "exit_when_done": (True, _desc("leave the executable after `steps` steps", BOOL)),
    "drop_probability": (0.0, _desc("fault injection: drop this fraction of received marginals", DBL,
                                    float_range=(0.0, 1.0))),
    "max_delay": (0.0, _desc("fault injection: delay received marginals by up to this many seconds", DBL,
                             float_range=(0.0, 60.0))),
    "fault_seed": (0, _desc("seed of the fault injection", INT, int_range=(0, 2**31 - 1))),
    # the options of the pooling algorithms full and marginal (core/pooling.py); empty / 0: the scenario's
    "estimate": ("", _desc("full, marginal: pooled (after pooling) | updated (after the likelihood, the paper); "
                           "empty: the scenario's estimation block", STR)),
    "likelihood_scale": ("", _desc("full, marginal: likelihoods count c times: 1 (the paper), n or a number; "
                                   "empty: the scenario's", STR, dynamic=True)),
    "rounds": (0, _desc("full, marginal: pooling rounds (messages to each neighbour) per step; 0: the scenario's",
                        INT, int_range=(0, MAX_ROUNDS))),
    "split_prior": ("", _desc("full, marginal: true | false, share each prior among its holders (consensus on "
                              "measurements); empty: the scenario's", STR, dynamic=True)),
    "momentum": ("", _desc("full, marginal: heavy-ball pooling, 0 | a momentum in [0, 0.99] | auto; empty: the "
                           "scenario's", STR, dynamic=True)),
    "covariance": ("", _desc("full, marginal: belief | causal (never below the causal reference's); empty: the "
                             "scenario's", STR)),
}


#: what a lightweight node (the in-process driver's) leaves out besides parameter services and /rosout
LIGHTWEIGHT_OVERRIDE = rclpy.parameter.Parameter("start_type_description_service", value=False)


def watchdog_period(rate: float, timeout: float) -> float:
    """Sync mode: seconds between two watchdog runs (start, timeouts, catch-up, status heartbeat):
    ``1 / rate`` or a 40th of the timeout, whichever is shorter, but not under 20 ms (a timeout is
    noticed within 2.5% of it, or 20 ms).  The executables' defaults (rate 20, timeout 2 s): 50 ms."""
    return min(1.0 / rate, max(0.02, timeout / 40.0))


class AgentNode(Node):
    """One agent of the network, the node ``<namespace>/agent_<agent_id>`` (``node_name`` None: from
    the ``agent_id`` of ``parameter_overrides``).  ``scenario`` may be passed directly by the
    in-process driver."""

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
        # lightweight (the in-process driver): no parameter services and no /rosout publisher,
        # which makes creating hundreds of nodes fast and keeps DDS discovery small
        if node_name is None:
            given = [o.value for o in parameter_overrides or [] if o.name == "agent_id"]
            node_name = f"agent_{given[-1]}" if given and isinstance(given[-1], int) and given[-1] >= 0 else "agent"
        if lightweight:  # nor the type description service (a ROS service per node, ~10 ms each to create)
            parameter_overrides = [*(parameter_overrides or []), LIGHTWEIGHT_OVERRIDE]
        super().__init__(node_name, namespace=namespace, context=context, parameter_overrides=parameter_overrides,
                         start_parameter_services=not lightweight, enable_rosout=not lightweight)
        try:
            self.params = p = declare_all(self, AGENT_PARAMETERS)
        except ReplacedParameterError as exc:
            raise ConfigurationError(str(exc)) from None
        self.scenario = scenario if scenario is not None else _load(p["scenario"])
        _validate(p, self.scenario)
        try:
            check_prior_resolvable(self.scenario)
        except ScenarioError as exc:
            raise ConfigurationError(f"scenario: {exc}") from None
        self.scenario = _with_pooling_parameters(p, self.scenario)
        if self.get_name() != f"agent_{p['agent_id']}":
            raise ConfigurationError(f"this node is {self.get_fully_qualified_name()} but has agent_id "
                                     f"{p['agent_id']}: an agent's node is agent_<agent_id> (its neighbours find it "
                                     "by that name)")
        if p["step_size"]:
            from ..core.cli import parse_step_size

            try:
                self.scenario = self.scenario.with_step_size(parse_step_size(p["step_size"]))
            except ScenarioError as exc:
                raise ConfigurationError(f"parameter step_size: {exc}") from None
        self.agent_id = i = int(p["agent_id"])
        options: dict[str, Any] = {}
        if p["algorithm"] == "gabp" and p["damping"]:
            options["damping"] = float(p["damping"])
        if p["algorithm"] == "cbp":
            options["cbp_alpha"] = float(p["cbp_alpha"])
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
        self.bytes_sent = 0
        self.messages_sent = 0
        self.messages_received = 0  # neighbour messages accepted
        self.finished = False
        self.first_step_at: float | None = None  # when the first step completed (rates after start-up)
        self.on_finish: Callable[[], None] | None = None
        self.step_times: list[float] = []
        self._step_phase_time = 0.0  # the phases of the current step so far (pooling algorithms)

        self._expect = marginal_expectations(self.scenario, self.ctx, self.algorithm, self.rounds)
        self._max_bytes = {j: e.max_bytes for j, e in self._expect.items()}
        self._meas_expect = wire.MeasurementExpect.of(self.scenario, i)
        self._max_measurement_bytes = self._meas_expect.max_bytes

        data_qos = qos.data_profile(int(p["qos_depth"]), p["qos_reliability"])
        meas_qos = qos.data_profile(int(p["qos_depth"]))
        # tap: the driver's recording (tap.py) gets what these publish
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
        self.create_subscription(wire.Float64MultiArray, topics.measurements(rel, i), self._on_measurements,
                                 meas_qos, raw=True)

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
        # timeouts, silences, late messages and catch-ups, as the mapping robots have them (:mod:`.neighbour_waits`)
        self.waits = NeighbourWaits(self.ctx.neighbors, self.params, self.counters, self.get_logger())
        self.silent = self.waits.silent
        self._ahead: dict[int, Message] = {}  # sender -> latest valid message two or more steps ahead
        self._last_status = 0.0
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

    # ---- rejections ----------------------------------------------------------
    def reject(self, reason: str, sender: int | str, detail: str) -> None:
        self.rejected[reason] += 1
        key = (reason, sender)
        if key not in self._logged:
            self._logged.add(key)
            self.get_logger().warning(f"rejected a message from {sender} ({reason}): {detail}; "
                                      "further rejections of this kind are only counted")

    # ---- receiving -----------------------------------------------------------
    def _on_marginal_raw(self, sender: int, msg: bytes) -> None:
        try:
            if len(msg) > self._max_bytes[sender]:  # before anything else: a huge message costs nothing more
                self.reject("oversized", sender, f"{len(msg):,} bytes; the largest valid message on this topic "
                            f"has {self._max_bytes[sender]:,}")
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
        if len(msg) > self._max_measurement_bytes:
            self.reject("oversized", "world", f"{len(msg):,} bytes; the largest valid measurement message has "
                        f"{self._max_measurement_bytes:,}")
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
                if t not in self._meas:
                    return
                self._do_adapt(self._meas.pop(t))
                continue
            if not self.phased and t not in self._meas:
                self.waits.ready_since = None
                return
            missing = self._waiting_for()
            if missing:
                if not self.waits.over(missing, self._created, timed_out):
                    return
                if self._maybe_catch_up(t):  # the neighbours went on without me: join them, not step alone
                    return
                self.waits.time_out(missing)
                timed_out_key = None
            key = self._key()
            inbox = self._inbox.pop(key, {})
            self.waits.took(key, inbox)
            if self.phased:
                self._do_combine(inbox)
            else:
                self._do_step(inbox, self._meas.pop(t))
            self.waits.ready_since = None

    def _start_if_ready(self) -> bool:
        """Publish the step-0 messages once neighbours listen (DDS discovery takes a moment)."""
        if self.started:
            return True
        if self._created is None:
            self._created = time.monotonic()  # not at construction: a driver may create nodes for a while
        matched = self._neighbours_listening()
        if not matched and time.monotonic() - self._created < float(self.params["start_timeout"]):
            return False
        if not matched:
            self.get_logger().warning("not every neighbour is listening yet; starting anyway")
        self.started = True
        self._publish_outbox(self._initial_outbox)
        self._initial_outbox = []
        if self.reading is not None:
            self._publish_estimate()
        self._publish_status(force=True)
        return True

    def _neighbours_listening(self) -> bool:
        """Every neighbour's own node (``agent_<j>`` of my namespace) has matched my publisher to it
        (a stray subscriber on the topic does not count: see :mod:`.graph`)."""
        for j, pub in self._pub_to.items():
            if j not in self._listening and subscriber_matched(self, pub, f"agent_{j}"):
                self._listening.add(j)
        return len(self._listening) == len(self._pub_to)

    def _watchdog(self) -> None:
        try:
            if not self._start_if_ready() or self.mode != "sync" or self.finished:
                return
            self._maybe_catch_up(self.state.step)
            missing = self._waiting_for()
            if self.waits.overdue(missing, self._created):
                self._advance(timed_out=True)
            elif not missing and (self.phased or self.state.step in self._meas):
                self._advance()
            self._publish_status()
        except Exception as exc:
            self.reject("internal", "watchdog", f"{type(exc).__name__}: {exc}")

    def _maybe_catch_up(self, t: int) -> bool:
        """Join my neighbours when they are all two or more steps ahead (I was restarted, or they
        gave up on me): after waiting ``timeout`` at step t with no message for t, if every
        neighbour not silent has sent a valid message for step t + 2 or later, continue from the
        earliest of those steps, keeping my belief.  A forged message on one neighbour's topic
        cannot trigger this while the genuine messages keep coming, nor take me past the earliest
        genuine step.  (The latest messages of neighbours in lockstep can be several steps apart
        when they arrive: a fast team, a loaded machine; the earliest is the safe target.)
        Returns whether I caught up."""
        if self._inbox.get(self._key()):
            return False
        joined = self.waits.catch_up_to(t, self._ahead, int(self.params["steps"]))
        if joined is None:
            return False
        target, active = joined
        # the earliest (step, round) among the neighbours' latest messages
        key = min((self._ahead[j].step, self._ahead[j].round) for j in active)
        if self.phased:
            self.state, outbox = self.alg.restart_at(self.ctx, self.state, *key)
        else:
            self.state, outbox = self.alg.restart_at(self.ctx, self.state, target)
        self.counters["catch_ups"] += 1
        self.get_logger().warning(f"neighbours are at step {target}, I was at {t}: catching up")
        for k in [x for x in self._inbox if x < key]:
            del self._inbox[k]
        for step in [x for x in self._meas if x < target]:
            del self._meas[step]
        for j, m in self._ahead.items():
            if (m.step, m.round) >= key and j not in self._inbox[(m.step, m.round)]:
                self._inbox[(m.step, m.round)][j] = m
        self._ahead.clear()
        self.waits.caught_up()
        self._publish_outbox(outbox)
        self._publish_status(force=True)
        self._advance()
        return True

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
            if self._latest_meas is not None:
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
        started = time.perf_counter()
        state, outbox = self._guarded(lambda: self.alg.step(self.ctx, self.state, inbox, meas),
                                      lambda: self.alg.step(self.ctx, self.state, {}, []))
        self._after_phase(state, outbox, started)

    def _do_combine(self, inbox: dict[int, Message]) -> None:
        started = time.perf_counter()
        state, outbox = self._guarded(lambda: self.alg.combine(self.ctx, self.state, inbox),
                                      lambda: self.alg.combine(self.ctx, self.state, {}))
        self._after_phase(state, outbox, started)

    def _do_adapt(self, meas: list[Measurement]) -> None:
        started = time.perf_counter()
        state, outbox = self._guarded(lambda: self.alg.adapt(self.ctx, self.state, meas),
                                      lambda: self.alg.adapt(self.ctx, self.state, []))
        self._after_phase(state, outbox, started)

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
            self.finished = True
            self._publish_status(force=True)
            if self.on_finish is not None:
                self.on_finish()
        elif new_step and state.step % int(self.params["status_every"]) == 0:
            self._publish_status(force=True)
        if at_reading and self.on_step is not None:
            self.on_step(self)

    # ---- publishing ----------------------------------------------------------
    def _publish_outbox(self, outbox: list[Message]) -> None:
        for m in outbox:
            raw = wire.encode_message(m, self.algorithm, self.rounds)
            self._pub_to[m.receiver].publish(raw)
            self.messages_sent += 1
            self.bytes_sent += len(raw)

    def estimate(self) -> InfoGaussian:
        """The Gaussian at the latest reading (the configured ``estimate``; before the first
        pooled reading, the belief)."""
        return self.alg.estimate(self.ctx, self.reading if self.reading is not None else self.state)

    def own_estimate(self) -> tuple[np.ndarray, np.ndarray]:
        return marginal_moments(self.estimate(), self.agent_id)

    def _publish_estimate(self) -> None:
        mu, cov = self.own_estimate()
        self._pub_estimate.publish(wire.encode_estimate(mu, cov, self._now_ns()))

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
        for k, c in sorted(self.counters.items()):
            v[k] = c
        if self.faults.active:
            v["injected_drops"] = self.faults.dropped
            v["injected_delays"] = self.faults.delayed
        for k, c in sorted(self.rejected.items()):
            v[f"rejected.{k}"] = c
        return v

    def end_summary(self) -> str:
        """The executable's last log line: what this agent did."""
        steps = int(self.params["steps"])
        rejected = sum(self.rejected.values())
        reasons = ", ".join(f"{k} {c}" for k, c in sorted(self.rejected.items()))
        c = self.counters
        return (f"agent {self.agent_id}: step {self.state.step}" + (f" of {steps}" if steps else "")
                + f", {self.messages_sent} messages sent ({self.bytes_sent:,} bytes), {self.messages_received} "
                f"received, {rejected} rejected" + (f" ({reasons})" if reasons else "")
                + f", {c['timeouts']} timeouts, {c['late']} late, {c['catch_ups']} catch-ups"
                + (f", silent neighbours {sorted(self.silent)}" if self.silent else ""))

    def _publish_status(self, force: bool = False) -> None:
        now = time.monotonic()
        if not force and now - self._last_status < wire.heartbeat_period(now - self.waits.step_started):
            return
        self._last_status = now
        level = 1 if (self.silent or self.rejected) else 0
        msg = wire.encode_status(f"dmsmd/agent_{self.agent_id}", self.get_clock().now().to_msg(),
                                 self.status_values(), level, f"step {self.state.step}")
        self._pub_status.publish(msg)


def marginal_expectations(scenario: Scenario, ctx: AgentContext, algorithm: str,
                          rounds: int) -> dict[int, wire.Expect]:
    """What agent ``ctx.agent_id`` accepts from each neighbour (:class:`.wire.Expect`): the variables
    its algorithm sends on that edge, the plausibility bound of the scenario, the pooling rounds."""
    i = ctx.agent_id
    bp = algorithm in ("gabp", "gabp_online", "cbp")
    growth = information_growth(scenario)
    out: dict[int, wire.Expect] = {}
    for j in ctx.neighbors:
        if algorithm == "marginal":
            ids: tuple[int, ...] | None = ctx.shared[j]
        elif algorithm == "full":
            ids = tuple(range(scenario.n))
        elif algorithm == "gabp":
            ids = (j, i)
        else:
            ids = (i,)
        out[j] = wire.Expect(algorithm, j, i, ctx.d, scenario.n, ids, semidefinite=bp, growth=growth, rounds=rounds)
    return out


def information_growth(scenario: Scenario) -> wire.InformationGrowth | None:
    """The plausibility bound of received information (:class:`.wire.InformationGrowth`) from the
    scenario every agent reads: the largest prior information, and per step the largest step
    size times the sum over all measurements of the network of the information one measurement
    can add (its model's ``information_bound``: ``2 lambda_max(W)`` for relative positions and
    ranges).  None (not checked) where a model has no useful bound (bearings: ``1/rho^2``).  The
    pooling algorithms apply ``l^(c alpha_t)`` and the split prior gives an anchor c times its prior: both
    bounds are times the likelihood scale c when it exceeds 1."""
    exact = scenario.gvi.hessian != "gauss_newton"
    per_step = 0.0
    w = scenario.noise_information
    for model, idx in scenario.model_groups:
        m = model.z_dim(scenario.d)
        distinct, counts = np.unique(w[idx, :m, :m].reshape(len(idx), m * m), axis=0, return_counts=True)
        for wk, count in zip(distinct, counts.tolist(), strict=True):
            bound = model.information_bound(wk.reshape(m, m), exact)
            if bound is None:
                return None
            per_step += count * bound
    prior = max(scenario.prior.information, scenario.prior.anchor_information)
    c = max(1.0, scenario.pooling.scale(scenario.n))
    return wire.InformationGrowth(c * prior, c * scenario.step_size.max_alpha * per_step)


def _with_pooling_parameters(p: dict[str, Any], scenario: Scenario) -> Scenario:
    """The scenario with the pooling options the parameters override (empty / 0: the scenario's)."""
    changes = {k: p[k] for k in ("estimate", "likelihood_scale", "split_prior", "momentum", "covariance")
               if p[k] != ""}
    if p["rounds"]:
        changes["rounds"] = int(p["rounds"])
    if isinstance(changes.get("likelihood_scale"), bool):  # YAML 1.1, which ROS parameters use, reads n as false
        raise ConfigurationError("parameter likelihood_scale must be 1, n or a positive number; a bare n reads as "
                                 "the boolean false in ROS parameters: quote it, -p \"likelihood_scale:='n'\"")
    if not changes:
        return scenario
    try:
        pooling = pooling_from_mapping(changes, "", scenario.pooling)
    except PoolingOptionsError as exc:
        raise ConfigurationError(f"parameter {exc}") from None
    return scenario.with_options(pooling=pooling)


def _step_text(key: tuple[int, int], rounds: int) -> str:
    return f"step {key[0]}" if rounds == 1 else f"step {key[0]} round {key[1]}"


def check_prior_resolvable(scenario: Scenario) -> None:
    """The nodes take the prior as the scenario gives it.  The start computed from the first
    measurements (``prior.mean: multilateration``, what ``auto`` means for ranges and bearings,
    :mod:`dmsmd_ros.core.initialization`) is a message phase of its own that the nodes do not run
    yet: refuse it before the run, with what to write instead."""
    prior = scenario.prior
    if prior.points is None and prior.kind(scenario.models) == "multilateration":
        how = "'auto' resolves to it for range and bearing measurements" if prior.mean == "auto" else "as given"
        raise ScenarioError(
            f"prior.mean is 'multilateration' ({how}): the start computed from the first measurements, which the "
            "ROS nodes do not run yet (the batch simulator does). Set the scenario's prior.mean to centroid, zero "
            "or [x, y] (simulate: --prior-mean centroid)")


def _load(value: str) -> Scenario:
    """The scenario of parameter ``scenario``: a file, or the name of an installed one."""
    if not value:
        raise ConfigurationError("parameter scenario is required (an installed scenario's name, such as ring8, "
                                 "or a scenario YAML file)")
    try:
        path = resolve(value)
    except ScenarioNotFound as exc:
        raise ConfigurationError(f"parameter scenario: {exc}") from None
    try:
        return load_scenario(path)
    except ScenarioError as exc:
        raise ConfigurationError(f"scenario {str(path)!r}: {exc}") from None


def _validate(p: dict[str, Any], scenario: Scenario) -> None:
    i = p["agent_id"]
    if i is None or i < 0:
        raise ConfigurationError("parameter agent_id is required (0..n-1)")
    if i >= scenario.n:
        raise ConfigurationError(f"parameter agent_id {i} is out of range: the scenario has agents 0..{scenario.n - 1}")
    if p["algorithm"] not in ALGORITHMS:
        raise ConfigurationError(f"parameter algorithm {p['algorithm']!r} is unknown; choose {', '.join(ALGORITHMS)}")
    try:
        check_supported(ALGORITHMS[p["algorithm"]], scenario)
    except ValueError as exc:
        raise ConfigurationError(f"parameter algorithm: {exc}") from None
    if p["mode"] not in MODES:
        raise ConfigurationError(f"parameter mode {p['mode']!r} is unknown; choose sync or async")
    if p["qos_reliability"] not in qos.RELIABILITY:
        raise ConfigurationError(f"parameter qos_reliability {p['qos_reliability']!r}: use reliable or best_effort")


USAGE = [
    "ros2 run dmsmd_ros agent --ros-args -p agent_id:=N -p scenario:=NAME|FILE [-p NAME:=VALUE ...]",
    "ros2 run dmsmd_ros agent --ros-args --params-file FILE [-r __ns:=/NAMESPACE]",
]
ABOUT = """One agent of a dmsmd network (consensus on marginal densities): it exchanges marginals with its
neighbours' agents and takes its measurements from the world node. The node is
<namespace>/agent_<agent_id>, namespace /dmsmd unless remapped (-r __ns:=/x, or a launch file's
namespace); its topics are relative names under it: agent_<i>/to_<j>, agent_<i>/measurements,
agent_<i>/estimate, agent_<i>/status."""
NOTES = """A parameters file from `ros2 param dump /dmsmd/agent_3`, or a /** file with agent_id in it, names
the node (agent_3) by itself; -p agent_id:=N picks one agent of a file that holds several. Integers are
accepted for double parameters (-p rate:=5).

Without ros2cli (ROS 2 from PyPI) the executable is install/dmsmd_ros/lib/dmsmd_ros/agent. Exit status:
0 when done (steps reached, with exit_when_done) or stopped by SIGINT or SIGTERM, 2 on bad
parameters. It ends with one log line: steps, messages, rejections, timeouts."""
EXAMPLES = [
    "ros2 run dmsmd_ros agent --ros-args -p agent_id:=3 -p scenario:=ring8 -p steps:=200",
    "ros2 param dump /dmsmd/agent_3 > a3.yaml && ros2 run dmsmd_ros agent --ros-args --params-file a3.yaml",
]


def help_text() -> str:
    from .params import help_text as render

    return render(usage=USAGE, about=ABOUT, table=AGENT_PARAMETERS, notes=NOTES, examples=EXAMPLES)


def node_name_from_args(argv: list[str]) -> str:
    """The node's name, ``agent_<agent_id>``, from the ROS arguments (:mod:`.rosargs`)."""
    from .rosargs import AmbiguousAgent, agent_node_name

    try:
        return agent_node_name(argv, topics.DEFAULT_NAMESPACE)
    except AmbiguousAgent as exc:
        raise ConfigurationError(str(exc)) from None


def main(args: list[str] | None = None) -> int:
    from .rosargs import wants_help
    from .runner import run_node

    argv = sys.argv if args is None else args
    if wants_help(argv):
        print(help_text(), end="")
        return 0
    return run_node(lambda: AgentNode(node_name=node_name_from_args(argv)), args, exit_attr="finished")


if __name__ == "__main__":
    from dmsmd_ros.ros import stop as _stop

    sys.exit(_stop.run(main))
