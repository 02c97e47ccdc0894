"""A test-side listener: the latest estimate and status of every agent, over DDS."""

from __future__ import annotations

import time
from functools import partial

import numpy as np
import rclpy

from dmsmd_ros.ros.conventions.runner import make_executor
from dmsmd_ros.ros.interfaces import qos, topics, wire


class Listener:
    def __init__(self, n: int, ns: str, name: str = "test_listener") -> None:
        self.context = rclpy.Context()
        rclpy.init(context=self.context)
        self.node = rclpy.create_node(name, context=self.context)
        self.estimates: dict[int, tuple[np.ndarray, np.ndarray]] = {}
        self.status: dict[int, dict[str, str]] = {}
        for i in range(n):
            self.node.create_subscription(wire.PoseWithCovarianceStamped, topics.estimate(ns, i),
                                          partial(self._on_estimate, i), qos.report_profile())
            self.node.create_subscription(wire.DiagnosticArray, topics.status(ns, i),
                                          partial(self._on_status, i), qos.report_profile())
        # the SingleThreadedExecutor, as the one-node executables: rclpy 7.1's EventsExecutor was seen
        # spinning on QoS events once the agents it listens to exit (runner.py)
        self.executor = make_executor(self.context, default="single")
        self.executor.add_node(self.node)

    def _on_estimate(self, i: int, msg) -> None:
        self.estimates[i] = wire.decode_estimate(msg)

    def _on_status(self, i: int, msg) -> None:
        self.status[i] = wire.decode_status(msg)

    def all_matched(self) -> bool:
        """Every subscription has matched a publisher (every agent is up and seen)."""
        return all(sub.get_publisher_count() > 0 for sub in self.node.subscriptions)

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
