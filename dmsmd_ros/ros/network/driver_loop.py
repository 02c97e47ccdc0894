"""The loop of a single-process driver: every node of a run spun by one executor from the main thread.

Both drivers (:mod:`..localization.driver`, :mod:`..mapping.driver`) create their nodes in one rclpy
context and hand them to :class:`DriverLoop`: the recorder and the extra nodes join them, a driver node
carries the shared :class:`~.ticker.Ticker` and the watch (progress bar, stall detection, the end of the
run), and the loop ends when every participant has finished, on a stall (:class:`Stalled`) or on a stop
request.  The drivers' nodes are *lightweight* (:data:`LIGHTWEIGHT_OVERRIDE`) and wait longer for their
neighbours (:func:`driver_timeout`), every node sharing one core.
"""

from __future__ import annotations

import faulthandler
import gc
import sys
import time
from typing import Any

import rclpy
from rclpy.node import Node

from ..conventions import dds_profile, stop
from ..conventions.runner import make_executor
from ..recording.tap import PublisherTap
from .ticker import Ticker

#: what a lightweight node (the in-process driver's) leaves out besides parameter services and /rosout
LIGHTWEIGHT_OVERRIDE = rclpy.parameter.Parameter("start_type_description_service", value=False)


def node_options(parameter_overrides: list[Any] | None, lightweight: bool) -> dict[str, Any]:
    """``Node.__init__``'s options of a node that may be lightweight (the in-process driver's): no
    parameter services and no /rosout publisher, which makes creating hundreds of nodes fast and keeps
    DDS discovery small, nor the type description service (a ROS service per node, ~10 ms each to
    create: :data:`LIGHTWEIGHT_OVERRIDE`)."""
    if lightweight:
        parameter_overrides = [*(parameter_overrides or []), LIGHTWEIGHT_OVERRIDE]
    return {"parameter_overrides": parameter_overrides, "start_parameter_services": not lightweight,
            "enable_rosout": not lightweight}


def as_parameters(values: dict[str, Any]) -> list[rclpy.parameter.Parameter]:
    """Parameter overrides of a driver's node, one per entry."""
    return [rclpy.parameter.Parameter(k, value=v) for k, v in values.items()]


def new_context(args: list[str] | None) -> rclpy.Context:
    """The run's own rclpy context: the package's DDS profile, ``args`` (ROS arguments), and no rclpy
    signal handlers (:mod:`..conventions.stop`)."""
    dds_profile.use_default()
    context = rclpy.Context()
    rclpy.init(context=context, args=args, **stop.rclpy_init_options())
    return context


class Stalled(RuntimeError):
    """No agent made progress for the stall timeout."""


#: seconds between two progress lines when stderr is not a terminal (a log file, a pipe)
PROGRESS_LINE_EVERY = 5.0
#: seconds between two looks of the spin loop at the context and the stop request
STOP_CHECK_PERIOD = 0.005


class _Watch:
    """Progress bar, stall detection and the end of the run (a timer and the agents' last step)."""

    def __init__(self, agents: list[Any], steps: int, stall_timeout: float, progress: bool):
        self.agents, self.steps, self.stall_timeout, self.progress = agents, steps, stall_timeout, progress
        self.tty = progress and sys.stderr.isatty()  # a bar redrawn with \r; else a line now and then
        self.last_line = time.monotonic()
        self.over = False  # every participant finished, or the run stalled (then ``stalled`` says why)
        self.first_step_at: float | None = None
        self.last_min = 0
        self.last_progress = time.monotonic()
        self.stalled = ""
        self.armed_at = 0.0

    def check(self) -> None:
        if not self.over and all(a.finished for a in self.agents):
            self.over = True

    def arm(self) -> None:
        """Last resort against a livelock inside the executor (no Python callback runs any more):
        dump every thread's stack and exit(1) when no tick happened for the stall timeout + 30 s
        (re-armed at most every 5 s: each call restarts faulthandler's watchdog thread)."""
        faulthandler.dump_traceback_later(self.stall_timeout + 35.0, exit=True)
        self.armed_at = time.monotonic()

    def tick(self) -> None:
        now = time.monotonic()
        if now - self.armed_at >= 5.0:
            self.arm()
        lo = min(a.state.step for a in self.agents)
        if self.first_step_at is None:
            firsts = [a.first_step_at for a in self.agents if a.first_step_at is not None]
            self.first_step_at = min(firsts) if firsts else None
        if lo != self.last_min:
            self.last_min, self.last_progress = lo, now
        elif now - self.last_progress > self.stall_timeout and not self.over:
            self.stalled = f"no progress for {self.stall_timeout:.0f} s at step {lo}"
            self.over = True
        if self.progress and (self.tty or now - self.last_line >= PROGRESS_LINE_EVERY):
            self.last_line = now
            el = now - (self.first_step_at or now)
            sys.stderr.write(_progress(lo, self.steps, lo / el if el > 0 else 0.0, tty=self.tty))
            sys.stderr.flush()
        self.check()


def _progress(done: int, total: int, rate: float, width: int = 30, tty: bool = True) -> str:
    """A bar frame (``\r``, redrawn in place on a terminal) or a line of its own."""
    if not tty:
        return f"progress: {done}/{total} steps, {rate:.1f} steps/s\n"
    frac = done / total if total else 1.0
    bar = "#" * int(frac * width) + "." * (width - int(frac * width))
    return f"\r[{bar}] {done}/{total} steps  {rate:7.1f} steps/s"


class DriverLoop:
    """What both single-process drivers (:mod:`..localization.driver`, :mod:`..mapping.driver`) do once their nodes
    exist: the recorder and the extra nodes join them, one executor spins them all from this thread
    (with the garbage collector's generations frozen: the nodes, the scenario and the plans live for
    the whole run, and its full passes would walk them again and again), a driver node carries the
    ticker and the watch, and the loop ends when every participant has finished, on a stall, or on a
    stop request.  :meth:`close` undoes it all, in the order the drivers need."""

    def __init__(self) -> None:
        self.executor: Any = None
        self.recorder: Any = None
        self.frozen = False
        self.startup = 0.0

    def run(self, context: rclpy.Context, scenario: Any, nodes: list[Any], participants: list[Any], *,
            namespace: str, driver_name: str, steps: int, stall_timeout: float, progress: bool, ticker: Ticker,
            tap: PublisherTap | None, recorder_factory: Any, extra_nodes: list[Any] | None,
            created: float) -> None:
        """Spin ``nodes`` (appended to: recorder, extra nodes, the driver) until every participant has
        finished; ``startup`` is the time from ``created`` until spinning began.  Raises
        KeyboardInterrupt when stopped (SIGINT / SIGTERM, or the context shut down) and
        :class:`Stalled` when no participant made progress for ``stall_timeout``."""
        if recorder_factory is not None:
            self.recorder = recorder_factory(*((context, scenario) if tap is None else (context, scenario, tap)))
            nodes.append(self.recorder)
        for factory in extra_nodes or []:
            nodes.append(factory(context, scenario, ticker))
        self.executor = make_executor(context)
        for nd in nodes:
            self.executor.add_node(nd)
        self.startup = time.monotonic() - created
        gc.collect()
        gc.freeze()
        self.frozen = True
        watch = _Watch(participants, steps, stall_timeout, progress)
        driver = Node(driver_name, namespace=namespace, context=context)
        nodes.append(driver)
        ticker.add(0.1, watch.tick)
        driver.create_timer(min(0.01, ticker.min_period), ticker.tick)
        for p in participants:
            p.on_finish = watch.check
        self.executor.add_node(driver)
        # spin_once in a loop: rclpy 7.1's EventsExecutor.spin_until_future_complete was seen
        # never running a callback (a livelock in C++); its spin_once does not have that problem.
        # Context.ok() takes a lock: the context and the stop request are looked at every few ms,
        # not after every callback
        watch.arm()
        spin_once = self.executor.spin_once
        look_at = 0.0
        stopped = False
        try:
            while not watch.over:
                spin_once(timeout_sec=0.05)
                now = time.monotonic()
                if now >= look_at:
                    if not context.ok() or stop.STOP.requested:
                        stopped = True
                        break
                    look_at = now + STOP_CHECK_PERIOD
        finally:
            faulthandler.cancel_dump_traceback_later()
        if stopped and not watch.over:
            raise KeyboardInterrupt  # stopped (SIGINT / SIGTERM), or the context was shut down
        if watch.stalled:
            raise Stalled(watch.stalled)

    def close(self, context: rclpy.Context, nodes: list[Any]) -> None:
        """Close the recorder, shut the executor down, destroy ``nodes`` and the context, unfreeze."""
        if self.recorder is not None:
            self.recorder.close()
        if self.executor is not None:
            self.executor.shutdown(timeout_sec=1.0)
        for nd in nodes:
            nd.destroy_node()
        rclpy.try_shutdown(context=context)
        if self.frozen:
            gc.unfreeze()


#: sync mode in the driver: watchdog runs per second of each agent (timeouts, status heartbeat); the
#: executables' default is 20 (parameter rate)
DRIVER_WATCHDOG_RATE = 5.0


def steps_per_second(participants: list[Any], done: int, ended: float) -> float:
    """The run's rate after start-up: the ``done - 1`` steps after the first, per second from the
    participants' earliest first step to ``ended`` (NaN without a first step or a second one)."""
    firsts = [p.first_step_at for p in participants if p.first_step_at is not None]
    first_step_at = min(firsts) if firsts else None
    span = (ended - first_step_at) if first_step_at else float("nan")
    return (done - 1) / span if first_step_at and span > 0 and done > 1 else float("nan")


def driver_timeout(n_agents: int) -> float:
    """The agents' sync ``timeout`` in the driver: every agent shares one core here, so a round
    of a large network takes long and a pause (a recording chunk, the garbage collector) is
    not a dead neighbour; 2 s (the executable's default) up to 40 agents, then 50 ms per agent."""
    return max(2.0, 0.05 * n_agents)
