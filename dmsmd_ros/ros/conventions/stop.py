"""Stopping on SIGINT and SIGTERM: a flag that the executables' spin loops poll, never an exception.

rclpy's own signal handlers shut the context down from inside the signal (a spin that is just
building its wait set then fails with ``RCLError: ... context is not valid``), and Python's
SIGINT raises KeyboardInterrupt wherever the main thread happens to be (inside a subscription
callback the executor logs it as FATAL).  The executables therefore init rclpy without its
signal handlers (:data:`NO_SIGNAL_HANDLERS`) and install :func:`install` instead, as early as
possible (the console entry points call it before importing numpy or rclpy): a signal only
records itself; the loop sees it within one spin timeout, leaves, and the executable shuts down
in order (the recording finished, the nodes destroyed, one last log line) and exits
:data:`EXIT_STOPPED`.  Further signals during that shutdown are counted and ignored; SIGKILL
remains for a stop that must not wait.

This module imports nothing heavy: it runs before the rest of the package is loaded.
"""

from __future__ import annotations

import signal
from collections.abc import Callable
from typing import Any

#: the exit code of every executable that was stopped by SIGINT or SIGTERM after a clean shutdown
#: (as rclcpp nodes and ``ros2 bag record`` do; ``ros2 launch`` reports it as "finished cleanly")
EXIT_STOPPED = 0

SIGNALS = (signal.SIGINT, signal.SIGTERM)


class StopRequest:
    """The first stop signal received (``signal``), and how many came in all."""

    def __init__(self) -> None:
        self.signal: int | None = None
        self.count = 0
        self.installed = False

    @property
    def requested(self) -> bool:
        return self.signal is not None

    def handle(self, signum: int, frame: Any = None) -> None:
        self.count += 1
        if self.signal is None:
            self.signal = signum

    @property
    def name(self) -> str:
        """``SIGINT`` / ``SIGTERM`` (empty when no signal came)."""
        return signal.Signals(self.signal).name if self.signal is not None else ""


STOP = StopRequest()


def install() -> StopRequest:
    """Handle SIGINT and SIGTERM by setting :data:`STOP` (idempotent; main thread only).

    A SIGINT that is ignored at start stays ignored: a job started in the background by a
    non-interactive shell (``cmd &``) is not stopped by the terminal's Ctrl-C; SIGTERM stops it."""
    if not STOP.installed:
        for sig in SIGNALS:
            if sig == signal.SIGINT and signal.getsignal(sig) is signal.SIG_IGN:
                continue
            signal.signal(sig, STOP.handle)
        STOP.installed = True
    return STOP


def ignore_further() -> None:
    """The executable is about to exit: a stop signal from here on changes nothing.  (Python's
    finalization would otherwise put back the default action, and a signal in that last moment
    would kill the process: exit -2 or -15 instead of 0.)"""
    if STOP.installed:
        for sig in SIGNALS:
            signal.signal(sig, signal.SIG_IGN)


def run(main: Callable[[list[str] | None], int], args: list[str] | None = None) -> int:
    """An executable's ``main(args)`` with the signal handling of this module around it."""
    install()
    try:
        return main(args)
    finally:
        ignore_further()


def rclpy_init_options() -> dict[str, Any]:
    """Keyword arguments of ``rclpy.init`` that keep rclpy's signal handlers out (see the module doc)."""
    from rclpy.signals import SignalHandlerOptions

    return {"signal_handler_options": SignalHandlerOptions.NO}
