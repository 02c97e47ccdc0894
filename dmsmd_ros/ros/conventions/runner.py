"""Running one node as an executable: init, clear start-up errors, spin, clean shutdown, a last log line."""

from __future__ import annotations

import faulthandler
import os
import sys
import threading
import time
from collections.abc import Callable

import rclpy
from rclpy.exceptions import (
    InvalidParameterTypeException,
    InvalidParameterValueException,
    ParameterException,
)
from rclpy.executors import ExternalShutdownException, SingleThreadedExecutor
from rclpy.logging import get_logger
from rclpy.node import Node

from . import allocator, dds_profile, exit_timer, stop
from .rosargs import wants_help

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


def init(args: list[str] | None, context: rclpy.context.Context | None = None) -> str | None:
    """``rclpy.init`` without rclpy's signal handlers (:mod:`.stop`); the error message when rcl
    refuses the ROS arguments (an unreadable ``--params-file``, a malformed ``-p``), else None.
    The executables' malloc settings (:mod:`.allocator`) and DDS profile are chosen first."""
    allocator.use_default()
    dds_profile.use_default()
    try:
        rclpy.init(args=args, context=context, **stop.rclpy_init_options())
    except Exception as exc:  # RCLError and friends: rcl's own message names the argument
        text = " ".join(str(exc).split())
        return f"the ROS arguments were not accepted: {text}"
    return None


#: seconds the teardown of the node, executor and DDS participant may take before the process
#: leaves anyway with its exit code (one warning line); after ``TEARDOWN_LAST_RESORT`` s, should no
#: Python thread get to run (the GIL held in C++), every thread's stack is dumped and a native
#: thread leaves with the exit code (:mod:`.exit_timer`; exit code 1 where that is not available)
TEARDOWN_GRACE = 10.0
TEARDOWN_LAST_RESORT = 12.0
#: after the stack dump, so that it is complete before the native exit
NATIVE_EXIT_AFTER_DUMP = 0.5


class _TeardownGuard:
    """The process leaves even if tearing down DDS hangs (rclpy 7.1 / Fast DDS: seen in
    ``destroy_node``, more often after a peer was killed): after ``TEARDOWN_GRACE`` s a Python
    thread writes one line and calls ``os._exit`` with the code the process would have returned.
    Should that thread not get to run (the GIL held in C++), faulthandler dumps every thread's stack
    after ``TEARDOWN_LAST_RESORT`` s and a native timer calls ``_exit`` with the same code just
    after.  Cancelled once the teardown is over."""

    def __init__(self, code: int) -> None:
        self._timer = threading.Timer(TEARDOWN_GRACE, self._leave, args=(code,))
        self._timer.daemon = True
        self._timer.start()
        self._native = exit_timer.arm(TEARDOWN_LAST_RESORT + NATIVE_EXIT_AFTER_DUMP, code)
        faulthandler.dump_traceback_later(TEARDOWN_LAST_RESORT, exit=self._native is None)

    @staticmethod
    def _leave(code: int) -> None:
        try:
            sys.stderr.write(f"warning: the DDS teardown did not finish within {TEARDOWN_GRACE:g} s; leaving\n")
            sys.stderr.flush()
            sys.stdout.flush()
        finally:
            os._exit(code)

    def cancel(self) -> None:
        self._timer.cancel()
        faulthandler.cancel_dump_traceback_later()
        if self._native is not None:
            self._native.cancel()


def _program() -> str:
    return os.path.basename(sys.argv[0]) if sys.argv and sys.argv[0] else "dmsmd_ros"


def stop_reason(done: bool) -> str:
    """Why the spin loop ended, for the last log line."""
    if stop.STOP.requested:
        return f"stopped by {stop.STOP.name}"
    return "done" if done else "shut down"


def run_node(factory: Callable[[], Node], args: list[str] | None = None, *, exit_attr: str | None = None,
             linger: float = 1.0) -> int:
    """Spin the node until SIGINT / SIGTERM, or until ``node.<exit_attr>`` (with ``exit_when_done``).

    A bad parameter or scenario stops the executable with one message and exit code 2; otherwise it
    ends with one log line (``node.end_summary()``, and why it ended) and exit code 0
    (:data:`.stop.EXIT_STOPPED` after a signal).
    """
    stopper = stop.install()
    error = init(args)
    if error is not None:
        print(f"error: {error}", file=sys.stderr)
        return 2
    try:
        node = factory()
    except START_ERRORS as exc:
        print(f"error: {exc}", file=sys.stderr)
        rclpy.try_shutdown()
        return 2
    except KeyboardInterrupt:  # stop.poll() while the node was being made (a map's features)
        get_logger(_program()).info(f"{_program()}: the node was not completed (the signal came while it was being "
                                    f"created); {stop_reason(False)}")
        rclpy.try_shutdown()
        return stop.EXIT_STOPPED
    # one node per process: the SingleThreadedExecutor is fast enough, and rclpy's experimental
    # EventsExecutor was seen spinning on QoS events after its peers exited (kept for the driver)
    executor = make_executor(default="single")
    executor.add_node(node)
    done_at: float | None = None
    done = False
    try:
        while not stopper.requested and rclpy.ok():
            executor.spin_once(timeout_sec=0.1)
            if exit_attr and getattr(node, exit_attr, False) and node.get_parameter("exit_when_done").value:
                done_at = done_at or time.monotonic()
                if time.monotonic() - done_at >= linger:
                    done = True
                    break
    except (KeyboardInterrupt, ExternalShutdownException):  # only when used as a library without stop.install
        pass
    finally:
        summary = getattr(node, "end_summary", None)
        if summary is not None:
            try:
                node.get_logger().info(f"{summary()}; {stop_reason(done)}")
            except Exception:  # the line is a courtesy; the shutdown must go on
                pass
        guard = _TeardownGuard(stop.EXIT_STOPPED if stopper.requested else 0)
        try:
            executor.shutdown(timeout_sec=1.0)
            node.destroy_node()
            rclpy.try_shutdown()
        finally:
            guard.cancel()
    return stop.EXIT_STOPPED if stopper.requested else 0


def run_executable(args: list[str] | None, help_text: Callable[[], str], factory: Callable[[list[str]], Node], *,
                   exit_attr: str | None = None) -> int:
    """An executable's ``main``: ``--help`` prints ``help_text()`` (exit code 0); else :func:`run_node` runs
    ``factory(argv)`` (``argv``: ``args``, or the process' own)."""
    argv = sys.argv if args is None else args
    if wants_help(argv):
        print(help_text(), end="")
        return 0
    return run_node(lambda: factory(argv), args, exit_attr=exit_attr)
