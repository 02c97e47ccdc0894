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

Start-up is polled too.  While an executable is still *loading* (importing numpy, scipy and
rclpy, reading its arguments and scenario: seconds on a loaded machine, before any ROS object
exists) the first signal raises :class:`StoppedWhileLoading` from the handler, which abandons the
loading at once (:func:`loading`; the console entry points turn it into one line and exit code
:data:`EXIT_STOPPED`).  Loading ends where rclpy is initialised (:func:`rclpy_init_options`, which
every executable calls right before ``rclpy.init``); from there on the flag is polled: by the spin
loops, and by the long parts of creating the nodes (:func:`poll`, which raises KeyboardInterrupt).

This module imports nothing heavy (not even ``typing``): it runs before the rest of the package is loaded.
"""

from __future__ import annotations

import atexit
import faulthandler
import os
import signal
import sys
from collections.abc import Callable

#: the exit code of every executable that was stopped by SIGINT or SIGTERM after a clean shutdown
#: (as rclcpp nodes and ``ros2 bag record`` do; ``ros2 launch`` reports it as "finished cleanly")
EXIT_STOPPED = 0

#: the exit code of an executable that refused its arguments or parameters (one ``error:`` line)
EXIT_USAGE = 2

SIGNALS = (signal.SIGINT, signal.SIGTERM)


class StoppedWhileLoading(BaseException):
    """A stop signal came while the executable was loading (:func:`loading`): nothing of ROS exists
    yet, so there is nothing to shut down.  (A BaseException, so that no ``except Exception`` on the
    way swallows it.)"""


class StopRequest:
    """The first stop signal received (``signal``), and how many came in all."""

    def __init__(self) -> None:
        self.signal: int | None = None
        self.count = 0
        self.installed = False
        self.loading = False  # the first signal raises StoppedWhileLoading (see loading())
        self.while_loading = False  # it did: what an import made of that exception is the same stop

    @property
    def requested(self) -> bool:
        return self.signal is not None

    def handle(self, signum: int, frame: object = None) -> None:
        self.count += 1
        if self.signal is None:
            self.signal = signum
            if self.loading:
                self.loading = False
                self.while_loading = True
                raise StoppedWhileLoading(signum)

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


def started_by_ros2_run(ppid: int | None = None) -> bool:
    """Whether the parent process is a ``ros2 run`` wrapper (its command line: ``ros2 run ...``, possibly
    behind the Python interpreter that runs the ``ros2`` script)."""
    try:
        with open(f"/proc/{os.getppid() if ppid is None else ppid}/cmdline", "rb") as f:
            argv = f.read().split(b"\0")
    except OSError:  # not Linux, or the parent is gone
        return False
    return any(os.path.basename(argv[k]) == b"ros2" and argv[k + 1] == b"run" for k in range(len(argv) - 1))


def stop_with_wrapper() -> bool:
    """Started by ``ros2 run``: ask the kernel for a SIGTERM when that wrapper exits (``PR_SET_PDEATHSIG``).

    ``ros2 run`` starts the executable as its child and does not forward SIGTERM: ``kill <wrapper>``
    (``kill $(jobs -p)`` after ``ros2 run ... &``), or a SIGKILL of the wrapper, would end the wrapper
    alone and leave the node running, reparented to PID 1.  With this, the node stops as after its own
    SIGTERM (a recording finished, exit 0).  Only under ``ros2 run``: an executable started directly
    (``agent ... &``, ``nohup``) outlives its shell as before.  Returns whether it was asked."""
    ppid = os.getppid()
    if not sys.platform.startswith("linux") or not started_by_ros2_run(ppid):
        return False
    import ctypes

    try:
        if ctypes.CDLL(None, use_errno=True).prctl(PR_SET_PDEATHSIG, signal.SIGTERM) != 0:
            return False
    except (OSError, AttributeError):
        return False
    if os.getppid() != ppid:  # the wrapper exited before the request: as if the signal had come
        os.kill(os.getpid(), signal.SIGTERM)
    return True


PR_SET_PDEATHSIG = 1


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


def run_loading(name: str, load: Callable[[], Callable[[list[str] | None], int]],
                args: list[str] | None = None) -> int:
    """The console entry point of executable ``name``: ``load()`` imports its ``main``, which runs
    with :func:`run`; a stop signal before ``main`` reaches ``rclpy.init`` abandons the start-up
    with one line on stderr and exit code :data:`EXIT_STOPPED`.

    Once ``main`` returned, the process leaves at once with its code (:func:`leave`): after
    :data:`EXIT_USAGE` (its one ``error:`` line is printed; nothing ran) what is left of a half-made
    node or of rclpy is not torn down, as that teardown can take seconds and was seen to hang; after
    a run, ``main`` has already destroyed its nodes and shut rclpy down, and only the interpreter's
    finalization is skipped (the C++ static destructors of the DDS library, where a process that
    had finished cleanly was seen to die of SIGSEGV, exit -11).  A crash of the native code prints
    the Python stack of every thread on stderr (:mod:`faulthandler`)."""
    stopper = install()
    stopper.loading = True
    faulthandler.enable()
    sys.unraisablehook = _unraisable
    try:
        stop_with_wrapper()
        try:
            main = load()
            if stopper.requested:  # the signal came, and something on the way caught the exception
                raise StoppedWhileLoading(stopper.signal)
            code = run(main, args)
        finally:
            stopper.loading = False
        leave(code)
        return code  # not reached (unless os._exit is replaced)
    except BaseException as exc:  # StoppedWhileLoading, or what an import made of it (rclpy's C library
        if not (isinstance(exc, StoppedWhileLoading) or stopper.while_loading):  # loader turns it into an
            raise  # ImportError)
        ignore_further()
        print(startup_line(name), file=sys.stderr, flush=True)
        return EXIT_STOPPED


def _unraisable(unraisable: object) -> None:
    """``sys.unraisablehook`` of an executable: a :class:`StoppedWhileLoading` raised where Python cannot
    propagate it (the signal came while a weakref callback of the import machinery ran) is dropped
    without a traceback; the stop is recorded all the same (:attr:`StopRequest.while_loading`) and the
    start-up ends at the next check.  Anything else goes to Python's own hook."""
    if isinstance(getattr(unraisable, "exc_value", None), StoppedWhileLoading):
        return
    sys.__unraisablehook__(unraisable)


def leave(code: int) -> None:
    """End the process with ``code`` now: the ``atexit`` functions run (a recording's writer is
    closed, Python's logging flushed), stdout and stderr are flushed, then ``os._exit``."""
    try:
        atexit._run_exitfuncs()  # what sys.exit would run, without the finalization after it
    finally:
        sys.stdout.flush()
        sys.stderr.flush()
        os._exit(code)


def startup_line(name: str) -> str:
    """The last line of an executable stopped before any node of it existed."""
    return f"{name}: nothing was run (the signal came during start-up, before any node existed); stopped by {STOP.name}"


def poll() -> None:
    """Raise KeyboardInterrupt if a stop was requested: the long parts of creating nodes (a map's
    features, hundreds of agents) call it, and their callers stop as after a signal in a spin loop."""
    if STOP.requested:
        raise KeyboardInterrupt


def rclpy_init_options() -> dict[str, object]:
    """Keyword arguments of ``rclpy.init`` that keep rclpy's signal handlers out (see the module doc).

    Called right before ``rclpy.init``, it also ends the loading of the start-up: a stop signal that
    came while loading raises :class:`StoppedWhileLoading` here, later ones are only recorded."""
    if STOP.loading:
        STOP.loading = False
        if STOP.requested:
            raise StoppedWhileLoading(STOP.signal)
    from rclpy.signals import SignalHandlerOptions

    return {"signal_handler_options": SignalHandlerOptions.NO}
