"""Running one node as an executable: init, clear start-up errors, spin, clean shutdown."""

from __future__ import annotations

import os
import sys
import time
from collections.abc import Callable

import rclpy
from rclpy.exceptions import (
    InvalidParameterTypeException,
    InvalidParameterValueException,
    ParameterException,
)
from rclpy.executors import ExternalShutdownException, SingleThreadedExecutor
from rclpy.node import Node

START_ERRORS = (InvalidParameterTypeException, InvalidParameterValueException, ParameterException, ValueError)


def make_executor(context: rclpy.context.Context | None = None, default: str = "events"):
    """EventsExecutor where it exists (several times faster), else SingleThreadedExecutor.

    ``DMSMD_EXECUTOR=single`` / ``events`` overrides ``default``.
    """
    if os.environ.get("DMSMD_EXECUTOR", default) != "single":
        try:
            from rclpy.experimental import EventsExecutor

            return EventsExecutor(context=context)
        except ImportError:
            pass
    return SingleThreadedExecutor(context=context)


def run_node(factory: Callable[[], Node], args: list[str] | None = None, *, exit_attr: str | None = None,
             linger: float = 1.0) -> int:
    """Spin the node until Ctrl-C / SIGTERM, or until ``node.<exit_attr>`` (with ``exit_when_done``).

    A bad parameter or scenario stops the executable with one message and exit code 2.
    """
    rclpy.init(args=args)
    try:
        node = factory()
    except START_ERRORS as exc:
        print(f"error: {exc}", file=sys.stderr)
        rclpy.try_shutdown()
        return 2
    # one node per process: the SingleThreadedExecutor is fast enough, and rclpy's experimental
    # EventsExecutor was seen spinning on QoS events after its peers exited (kept for the driver)
    executor = make_executor(default="single")
    executor.add_node(node)
    done_at: float | None = None
    try:
        while rclpy.ok():
            executor.spin_once(timeout_sec=0.1)
            if exit_attr and getattr(node, exit_attr, False) and node.get_parameter("exit_when_done").value:
                done_at = done_at or time.monotonic()
                if time.monotonic() - done_at >= linger:
                    break
    except (KeyboardInterrupt, ExternalShutdownException):
        pass
    finally:
        executor.shutdown(timeout_sec=1.0)
        node.destroy_node()
        rclpy.try_shutdown()
    return 0
