"""The lean-transport baseline: the ROS traffic of a synchronous run and nothing else.

The floor the package's messaging is measured against (``python -m dmsmd_ros.bench ros``): the same
graph, the same message type and sizes, the same executor and QoS as the single-process driver
(:mod:`.simulate`), with nodes that only receive and republish.

* one rclpy node per agent in one context, created as the driver creates its agents (no
  parameter services, no ``/rosout``), spun by :func:`.runner.make_executor` from the main thread;
* node i publishes, on ``agent_<i>/to_<j>`` (:mod:`.topics`, QoS :func:`.qos.data_profile` with the
  agents' default depth), a ``std_msgs/Float64MultiArray`` with exactly the layout and byte size of
  the package's marginal from i to j (:func:`.wire.encode_message` of a message over ``S_ij``), as
  serialized bytes (``raw`` subscriptions, as the agents receive);
* round r+1 goes out to every neighbour once the node holds every neighbour's message of round r
  (messages of a publisher arrive in order, so counting them is enough).

Optionally (``measurements=True``) a world node sends every agent one measurement message of the
package's size per round, and the round also waits for it — the world's share of the traffic.
No decoding, validation or estimation: the rate is what rclpy and DDS cost for this traffic.
"""

from __future__ import annotations

import os
import time
from dataclasses import dataclass
from functools import partial

os.environ.setdefault("ROS_AUTOMATIC_DISCOVERY_RANGE", "LOCALHOST")

import numpy as np
import rclpy
from rclpy.node import Node

from ..core.algorithms import Message
from ..core.gaussian import InfoGaussian
from ..core.scenario import Scenario
from . import qos, topics, wire
from .agent_node import AGENT_PARAMETERS, LIGHTWEIGHT_OVERRIDE
from .runner import make_executor

#: the agents' default history depth (parameter qos_depth)
DEPTH = int(AGENT_PARAMETERS["qos_depth"][0])


@dataclass
class LeanResult:
    rounds: int
    rounds_per_second: float  # rounds after the first, per second of wall time (as the driver's steps/s)
    startup_seconds: float
    messages: int  # messages published in all
    bytes_per_agent_round: float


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

    def publish_round(self) -> None:
        for pub, raw in self.pubs:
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
    """One measurement message of the package's size per agent and round, ``LOOKAHEAD`` rounds ahead."""

    def __init__(self, scenario: Scenario, namespace: str, context: rclpy.context.Context, rounds: int) -> None:
        super().__init__("world", namespace=namespace, context=context, start_parameter_services=False,
                         enable_rosout=False, parameter_overrides=[LIGHTWEIGHT_OVERRIDE])
        self.rounds = rounds
        e = scenario.directed_edges
        self.pubs = []
        for i in range(scenario.n):
            lo, hi = np.searchsorted(e[:, 0], [i, i + 1])
            k = int(hi - lo)
            raw = wire.encode_measurement_arrays(i, 0, np.zeros(k), np.zeros(k), np.zeros((k, scenario.z_width)),
                                                 np.zeros((k, scenario.z_width, scenario.z_width)), scenario.d)
            self.pubs.append((self.create_publisher(wire.Float64MultiArray, topics.measurements("", i),
                                                    qos.data_profile(DEPTH)), raw))

    def serve(self, i: int, r: int) -> None:
        if r < self.rounds:
            pub, raw = self.pubs[i]
            pub.publish(raw)


def run_lean(scenario: Scenario, rounds: int, *, namespace: str = "/lean", measurements: bool = False,
             algorithm: str = "marginal", match_timeout: float = 60.0, run_timeout: float = 600.0) -> LeanResult:
    """``rounds`` rounds of the lean transport on ``scenario``'s graph in this process (module docstring)."""
    context = rclpy.Context()
    rclpy.init(context=context)
    run = _Run(algorithm)
    nodes: list[Node] = []
    executor = None
    try:
        created = time.monotonic()
        agents = [_LeanAgent(scenario, i, namespace, context, rounds, measurements, run) for i in range(scenario.n)]
        nodes.extend(agents)
        world = _LeanWorld(scenario, namespace, context, rounds) if measurements else None
        if world is not None:
            nodes.append(world)
        executor = make_executor(context)
        for nd in nodes:
            executor.add_node(nd)
        startup = time.monotonic() - created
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
        rate = (rounds - 1) / span if span > 0 and rounds > 1 else float("nan")
        return LeanResult(rounds, rate, startup, run.messages, run.bytes / (scenario.n * rounds))
    finally:
        if executor is not None:
            executor.shutdown(timeout_sec=1.0)
        for nd in nodes:
            nd.destroy_node()
        rclpy.try_shutdown(context=context)
