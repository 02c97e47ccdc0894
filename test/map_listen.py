"""A test-side listener of the mapping robots: status, latest map (and its origin) and marginal bytes, over DDS."""

from __future__ import annotations

import time
from collections import defaultdict
from functools import partial

import numpy as np
import rclpy
from nav_msgs.msg import OccupancyGrid

from dmsmd_ros.mapping.scenario import MappingScenario
from dmsmd_ros.ros.conventions.runner import make_executor
from dmsmd_ros.ros.interfaces import map_wire, qos, topics, wire


class MapListener:
    def __init__(self, scenario: MappingScenario, ns: str, name: str = "test_map_listener",
                 keep_all: bool = False) -> None:
        """``keep_all``: keep every marginal (``all_marginals``), not only the latest."""
        self.context = rclpy.Context()
        rclpy.init(context=self.context)
        self.node = rclpy.create_node(name, context=self.context)
        self.status: dict[int, dict[str, str]] = {}
        self.maps: dict[int, np.ndarray] = {}
        self.origins: dict[int, tuple[float, float]] = {}
        self.marginals: dict[tuple[int, int], bytes] = {}
        self.keep_all = keep_all
        self.all_marginals: dict[tuple[int, int], list[bytes]] = defaultdict(list)
        lay = scenario.layout
        for i in range(scenario.n_robots):
            self.node.create_subscription(wire.DiagnosticArray, topics.robot_status(ns, i),
                                          partial(self._on_status, i), qos.report_profile())
            self.node.create_subscription(OccupancyGrid, topics.robot_map(ns, i), partial(self._on_map, i),
                                          qos.latched_profile())
            for j in lay.neighbors[i]:
                self.node.create_subscription(wire.Float64MultiArray, topics.map_marginal(ns, i, j),
                                              partial(self._on_marginal, (i, j)), qos.data_profile(1000), raw=True)
        self.executor = make_executor(self.context, default="single")
        self.executor.add_node(self.node)

    def _on_status(self, i: int, msg) -> None:
        self.status[i] = wire.decode_status(msg)

    def _on_map(self, i: int, msg) -> None:
        self.maps[i] = map_wire.decode_grid(msg)
        self.origins[i] = (msg.info.origin.position.x, msg.info.origin.position.y)

    def _on_marginal(self, key: tuple[int, int], raw: bytes) -> None:
        self.marginals[key] = raw
        if self.keep_all:
            self.all_marginals[key].append(raw)

    def all_matched(self) -> bool:
        """Every subscription has matched a publisher (every robot is up and seen)."""
        return all(sub.get_publisher_count() > 0 for sub in self.node.subscriptions)

    def step(self, i: int) -> int:
        return int(self.status.get(i, {}).get("step", -1))

    def finished(self, n: int) -> bool:
        return len(self.status) == n and all(s.get("finished") == "True" for s in self.status.values())

    def spin_until(self, predicate, timeout: float) -> bool:
        end = time.monotonic() + timeout
        while time.monotonic() < end:
            self.executor.spin_once(timeout_sec=0.05)
            if predicate():
                return True
        return False

    def spin_for(self, seconds: float) -> None:
        self.spin_until(lambda: False, seconds)

    def close(self) -> None:
        self.executor.shutdown(timeout_sec=1.0)
        self.node.destroy_node()
        rclpy.try_shutdown(context=self.context)
