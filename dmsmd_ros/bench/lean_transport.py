"""The lean-transport baseline: the ROS traffic of a synchronous run and nothing else.

The floor the package's messaging is measured against (``python -m dmsmd_ros.bench ros``): the same
graph, the same message type and sizes, the same executor and QoS as the single-process driver
(:mod:`..ros.localization.driver`), with nodes that only receive and republish.

* one rclpy node per agent in one context, created as the driver creates its agents (no
  parameter services, no ``/rosout``), spun by :func:`..ros.conventions.runner.make_executor` from the
  main thread, with the garbage collector's generations frozen once the nodes exist (as the driver does);
* node i publishes, on ``agent_<i>/to_<j>`` (:mod:`..ros.interfaces.topics`, QoS
  :func:`..ros.interfaces.qos.data_profile` with the agents' default depth), a ``std_msgs/Float64MultiArray``
  with exactly the layout and byte size of the package's marginal from i to j
  (:func:`..ros.interfaces.wire.encode_message` of a message over ``S_ij``), as serialized bytes (``raw``
  subscriptions, as the agents receive);
* round r+1 goes out to every neighbour once the node holds every neighbour's message of round r
  (messages of a publisher arrive in order, so counting them is enough).

Optionally (``measurements=True``) a world node sends every agent one measurement message of the
package's size per round, and the round also waits for it — the world's share of the traffic.
No decoding, validation or estimation: the rate is what rclpy and DDS cost for this traffic.

With ``compute=True`` (the *minimal node*; implies ``measurements``) every node also does what any
correct agent must do with that traffic, and nothing more: it decodes and validates every message
as the agents do (:func:`..ros.interfaces.wire.decode_message`, :func:`..ros.interfaces.wire.decode_measurements`),
runs the step functions (``combine``, then ``adapt``, of :mod:`dmsmd_ros.core.algorithms.marginal`), checks
the new belief (:func:`dmsmd_ros.core.gaussian.is_healthy`, after every phase) and encodes what it sends
(:func:`..ros.interfaces.wire.encode_message`); the world sends the real measurements (the world node's encoding).
No lateness, timeouts, catch-up, status or estimates: the rate is the floor of a validating node
in this process, caches and all; its final beliefs are the batch simulator's.
"""

from __future__ import annotations

import gc
import os
import time
from collections import defaultdict
from dataclasses import dataclass
from functools import partial
from typing import Any

os.environ.setdefault("ROS_AUTOMATIC_DISCOVERY_RANGE", "LOCALHOST")

import numpy as np
import rclpy
from rclpy.node import Node

from ..core.algorithms import AgentContext, Message, marginal
from ..core.gaussian import InfoGaussian, NotPositiveDefiniteError, is_healthy, marginal_moments
from ..core.measurements import Measurement
from ..core.scenario import Scenario
from ..ros.conventions.runner import make_executor
from ..ros.interfaces import qos, topics, wire
from ..ros.localization.configuration import AGENT_PARAMETERS
from ..ros.localization.expectations import marginal_expectations
from ..ros.localization.world_node import StepMeasurements
from ..ros.network.driver_loop import LIGHTWEIGHT_OVERRIDE

#: the agents' default history depth (parameter qos_depth)
DEPTH = int(AGENT_PARAMETERS["qos_depth"][0])


@dataclass
class LeanResult:
    rounds: int
    rounds_per_second: float  # rounds (the minimal node: steps) after the first, per second, as the driver's steps/s
    startup_seconds: float
    messages: int  # messages published in all
    bytes_per_agent_round: float
    final_means: np.ndarray | None = None  # the minimal node: each agent's own position after the last step
    rejected: int = 0  # messages the minimal node rejected (none in a run of the package's own traffic)


def marginal_bytes(scenario: Scenario, i: int, j: int, algorithm: str = "marginal") -> bytes:
    """The package's message from i to j with zero contents: the same layout and size on the wire."""
    ids = scenario.shared(i, j) if algorithm == "marginal" else tuple(range(scenario.n))
    k = len(ids) * scenario.d
    g = InfoGaussian(tuple(ids), np.eye(k), np.zeros(k), scenario.d)
    return wire.encode_message(Message(i, j, 0, g), algorithm)


class _LeanAgent(Node):
    def __init__(self, scenario: Scenario, i: int, namespace: str, context: rclpy.context.Context, rounds: int,
                 measurements: bool, run: _Run) -> None:
        super().__init__(f"agent_{i}", namespace=namespace, context=context, start_parameter_services=False,
                         enable_rosout=False, parameter_overrides=[LIGHTWEIGHT_OVERRIDE])
        self.i, self.rounds, self.run = i, rounds, run
        self.neighbors = tuple(scenario.neighbors[i])
        profile = qos.data_profile(DEPTH)
        rel = topics.RELATIVE
        self.pubs = [(self.create_publisher(wire.Float64MultiArray, topics.marginal(rel, i, j), profile),
                      marginal_bytes(scenario, i, j, run.algorithm)) for j in self.neighbors]
        self.count = dict.fromkeys(self.neighbors, 0)
        self.inputs = len(self.neighbors) + (1 if measurements else 0)
        for j in self.neighbors:
            self.create_subscription(wire.Float64MultiArray, topics.marginal(rel, j, i), partial(self._on, j),
                                     profile, raw=True)
        if measurements:
            self.count[-1] = 0
            self.create_subscription(wire.Float64MultiArray, topics.measurements(rel, i), partial(self._on, -1),
                                     profile, raw=True)
        self.round = 0  # messages of rounds 0..round-1 published
        self.done = False

    def outgoing(self) -> list[tuple[Any, bytes]]:
        """This round's messages: (publisher, bytes) per neighbour."""
        return self.pubs

    def publish_round(self) -> None:
        for pub, raw in self.outgoing():
            pub.publish(raw)
            self.run.messages += 1
            self.run.bytes += len(raw)
        self.round += 1
        if self.round == 2 and self.run.first_step_at is None:  # the first step done (the driver's start)
            self.run.first_step_at = time.monotonic()
        if self.run.world is not None:
            self.run.world.serve(self.i, self.round - 1 + LOOKAHEAD)

    def _on(self, j: int, msg: bytes) -> None:
        self.count[j] += 1
        # round r needs every input's message of round r - 1
        while not self.done and min(self.count.values()) >= self.round:
            if self.round >= self.rounds:
                self.done = True
                self.run.finished += 1
                return
            self.publish_round()


class _MinimalAgent(_LeanAgent):
    """The lean agent that decodes, validates, steps and encodes (module docstring, ``compute``)."""

    def __init__(self, scenario: Scenario, i: int, namespace: str, context: rclpy.context.Context, rounds: int,
                 run: _Run) -> None:
        super().__init__(scenario, i, namespace, context, rounds, True, run)
        self.ctx = AgentContext.from_scenario(scenario, i)
        self.expect = marginal_expectations(scenario, self.ctx, "marginal", 1)
        self.meas_expect = wire.MeasurementExpect.of(scenario, i)
        self.max_bytes = {k: e.max_bytes for k, e in self.expect.items()} | {-1: self.meas_expect.max_bytes}
        self.pub_to = {j: pub for j, (pub, _) in zip(self.neighbors, self.pubs, strict=True)}
        self.state, self.outbox = marginal.init(self.ctx)
        self.inbox: defaultdict[int, dict[int, Message]] = defaultdict(dict)  # step -> sender -> message
        self.meas: dict[int, list[Measurement]] = {}
        self.rejected = 0
        self.final: InfoGaussian | None = None  # the estimate after the last step

    def outgoing(self) -> list[tuple[Any, bytes]]:
        return [(self.pub_to[m.receiver], wire.encode_message(m, "marginal")) for m in self.outbox]

    def _on(self, j: int, msg: bytes) -> None:
        if len(msg) > self.max_bytes[j]:  # as the agents: an oversized message is rejected unread
            self.rejected += 1
            return
        try:
            if j < 0:
                batch = wire.decode_measurements(msg, self.meas_expect)
                self.meas[batch.step] = list(batch.rows)
            else:
                m = wire.decode_message(msg, self.expect[j])
                self.inbox[m.step][j] = m
        except wire.WireError:
            self.rejected += 1
            return
        # step t = round - 1 needs every neighbour's message of step t and the step's measurements
        while not self.done and len(self.inbox.get(self.round - 1, ())) == len(self.neighbors) \
                and self.round - 1 in self.meas:
            t = self.round - 1
            if self.round >= self.rounds:  # the estimate, as the agents read it (pooled: after one more pooling)
                last = self.state
                if self.ctx.pooling.estimate == "pooled":
                    last = self._checked(marginal.combine(self.ctx, last, self.inbox.pop(t))[0], t)
                self.final = marginal.estimate(self.ctx, last)
                self.done = True
                self.run.finished += 1
                return
            state = self._checked(marginal.combine(self.ctx, self.state, self.inbox.pop(t))[0], t)
            state, self.outbox = marginal.adapt(self.ctx, state, self.meas.pop(t))
            self.state = self._checked(state, t)
            self.publish_round()

    def _checked(self, state: Any, t: int) -> Any:
        """The belief check the agents make after every phase (``AgentNode._guarded``)."""
        if not is_healthy(marginal.estimate(self.ctx, state)):
            raise NotPositiveDefiniteError(f"lean agent {self.i}: belief not healthy at step {t}")
        return state


class _Run:
    def __init__(self, algorithm: str) -> None:
        self.algorithm = algorithm
        self.messages = 0
        self.bytes = 0
        self.finished = 0
        self.first_step_at: float | None = None
        self.world: _LeanWorld | None = None


#: rounds the lean world serves ahead of each agent (the world node's default lookahead)
LOOKAHEAD = 50


class _LeanWorld(Node):
    """One measurement message of the package's size per agent and round, ``LOOKAHEAD`` rounds ahead:
    zeros, or with ``seed`` the scenario's measurements of that step as the world node sends them."""

    def __init__(self, scenario: Scenario, namespace: str, context: rclpy.context.Context, rounds: int,
                 seed: int | None = None) -> None:
        super().__init__("world", namespace=namespace, context=context, start_parameter_services=False,
                         enable_rosout=False, parameter_overrides=[LIGHTWEIGHT_OVERRIDE])
        self.rounds, self.real = rounds, seed is not None
        self.messages = StepMeasurements(scenario, seed or 0, 2 * LOOKAHEAD)
        self.pubs = []
        for i in range(scenario.n):
            k = int(self.messages.rows[i][1] - self.messages.rows[i][0])
            raw = wire.encode_measurement_arrays(i, 0, np.zeros(k), np.zeros(k), np.zeros((k, scenario.z_width)),
                                                 np.zeros((k, scenario.z_width, scenario.z_width)), scenario.d)
            self.pubs.append((self.create_publisher(wire.Float64MultiArray, topics.measurements("", i),
                                                    qos.data_profile(DEPTH)), raw))

    def serve(self, i: int, r: int) -> None:
        if r >= self.rounds:
            return
        pub, raw = self.pubs[i]
        pub.publish(self.messages.message(i, r) if self.real else raw)


def run_lean(scenario: Scenario, rounds: int, *, namespace: str = "/lean", measurements: bool = False,
             algorithm: str = "marginal", compute: bool = False, seed: int = 0, match_timeout: float = 60.0,
             run_timeout: float = 600.0) -> LeanResult:
    """``rounds`` rounds of the lean transport on ``scenario``'s graph in this process (module docstring);
    ``compute``: the minimal node (algorithm ``marginal``, one pooling round, the measurements of ``seed``)."""
    if compute and (algorithm != "marginal" or scenario.pooling.rounds != 1):
        raise ValueError("the minimal node runs the marginal algorithm with one pooling round")
    measurements = measurements or compute
    context = rclpy.Context()
    rclpy.init(context=context)
    run = _Run(algorithm)
    nodes: list[Node] = []
    executor = None
    frozen = False
    try:
        created = time.monotonic()
        agents = [_MinimalAgent(scenario, i, namespace, context, rounds, run) if compute
                  else _LeanAgent(scenario, i, namespace, context, rounds, measurements, run)
                  for i in range(scenario.n)]
        nodes.extend(agents)
        world = _LeanWorld(scenario, namespace, context, rounds, seed if compute else None) if measurements else None
        if world is not None:
            nodes.append(world)
        executor = make_executor(context)
        for nd in nodes:
            executor.add_node(nd)
        startup = time.monotonic() - created
        gc.collect()  # as the driver (simulate.DriverLoop): the long-lived objects out of the collector's way
        gc.freeze()
        frozen = True
        # every publisher matched before the first message (as the agents wait for their neighbours)
        deadline = time.monotonic() + match_timeout
        pubs = [p for a in agents for p, _ in a.pubs] + ([p for p, _ in world.pubs] if world is not None else [])
        while any(p.get_subscription_count() < 1 for p in pubs):
            if time.monotonic() > deadline:
                raise RuntimeError("lean transport: subscriptions did not match")
            executor.spin_once(timeout_sec=0.01)
        if world is not None:
            run.world = world
            for i in range(scenario.n):
                for r in range(min(rounds, LOOKAHEAD)):
                    world.serve(i, r)
        for a in agents:
            a.publish_round()
        end = time.monotonic() + run_timeout
        while run.finished < len(agents):
            executor.spin_once(timeout_sec=0.05)
            if time.monotonic() > end:
                raise RuntimeError(f"lean transport: not done after {run_timeout:g} s")
        ended = time.monotonic()
        span = ended - run.first_step_at if run.first_step_at is not None else float("nan")
        # after the first step: rounds - 1 rounds; the minimal node steps rounds - 1 times in all
        # (then pools once more), the driver's steps/s: (steps - 1) / span
        done = rounds - 2 if compute else rounds - 1
        rate = done / span if span > 0 and done > 0 else float("nan")
        final = None
        if compute:
            final = np.array([marginal_moments(a.final, a.i)[0] for a in agents])
        return LeanResult(rounds, rate, startup, run.messages, run.bytes / (scenario.n * rounds), final,
                          sum(a.rejected for a in agents) if compute else 0)
    finally:
        if executor is not None:
            executor.shutdown(timeout_sec=1.0)
        for nd in nodes:
            nd.destroy_node()
        rclpy.try_shutdown(context=context)
        if frozen:
            gc.unfreeze()
