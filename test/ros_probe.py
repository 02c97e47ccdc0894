"""What a ros2cli user sees, with rclpy only: the graph (``ros2 node list``, ``ros2 topic list``) and the
parameter services (``ros2 param get`` / ``ros2 param dump``), from a test-side node."""

from __future__ import annotations

import time
from typing import Any

import rclpy
import yaml
from rcl_interfaces.srv import GetParameters, ListParameters
from rclpy.parameter import parameter_value_to_python

from dmsmd_ros.ros.conventions.runner import make_executor

SYSTEM_TOPICS = ("/rosout", "/parameter_events")


class Probe:
    def __init__(self, name: str = "test_probe") -> None:
        self.context = rclpy.Context()
        rclpy.init(context=self.context)
        self.node = rclpy.create_node(name, context=self.context)
        self.executor = make_executor(self.context, default="single")
        self.executor.add_node(self.node)

    def close(self) -> None:
        self.executor.shutdown(timeout_sec=1.0)
        self.node.destroy_node()
        rclpy.try_shutdown(context=self.context)

    def __enter__(self) -> Probe:
        return self

    def __exit__(self, *exc: Any) -> None:
        self.close()

    # ---- the graph ---------------------------------------------------------
    def nodes(self) -> set[str]:
        """Fully qualified names of the nodes in the graph (``ros2 node list``)."""
        return {f"{ns.rstrip('/')}/{name}" for name, ns in self.node.get_node_names_and_namespaces()}

    def wait_for(self, predicate, timeout: float = 60.0) -> bool:
        end = time.monotonic() + timeout
        while time.monotonic() < end:
            self.executor.spin_once(timeout_sec=0.05)
            if predicate():
                return True
        return False

    def wait_for_nodes(self, fqns: set[str], timeout: float = 90.0) -> bool:
        return self.wait_for(lambda: fqns <= self.nodes(), timeout)

    def topics_of(self, fqn: str) -> set[str]:
        """The topics node ``fqn`` publishes or subscribes to, without the system topics."""
        ns, _, name = fqn.rpartition("/")
        ns = ns or "/"
        names = {t for t, _ in self.node.get_publisher_names_and_types_by_node(name, ns)}
        names |= {t for t, _ in self.node.get_subscriber_names_and_types_by_node(name, ns)}
        return {t for t in names if t not in SYSTEM_TOPICS}

    # ---- parameters ----------------------------------------------------------
    def _call(self, srv_type: Any, service: str, request: Any, timeout: float) -> Any:
        client = self.node.create_client(srv_type, service)
        try:
            if not self.wait_for(client.service_is_ready, timeout):
                raise TimeoutError(f"service {service} not available")
            future = client.call_async(request)
            if not self.wait_for(future.done, timeout):
                raise TimeoutError(f"no answer from {service}")
            return future.result()
        finally:
            self.node.destroy_client(client)

    def parameters(self, fqn: str, timeout: float = 30.0) -> dict[str, Any]:
        """Every parameter of node ``fqn`` as Python values (``ros2 param list`` + ``get``)."""
        listed = self._call(ListParameters, f"{fqn}/list_parameters", ListParameters.Request(), timeout)
        names = sorted(listed.result.names)
        got = self._call(GetParameters, f"{fqn}/get_parameters", GetParameters.Request(names=names), timeout)
        return {n: parameter_value_to_python(v) for n, v in zip(names, got.values, strict=True)}

    def param_dump(self, fqn: str, timeout: float = 30.0) -> str:
        """What ``ros2 param dump <fqn>`` prints: ``<fqn>: ros__parameters:`` with the parameters
        sorted by name, dotted names nested, as ``yaml.dump(..., default_flow_style=False)``."""
        tree: dict[str, Any] = {}
        for name, value in self.parameters(fqn, timeout).items():
            *groups, leaf = name.split(".")
            level = tree
            for g in groups:
                level = level.setdefault(g, {})
            level[leaf] = value
        return yaml.dump({fqn: {"ros__parameters": tree}}, default_flow_style=False) + "\n"
