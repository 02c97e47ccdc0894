"""A process exit with a chosen code after a delay, that needs neither Python nor the GIL.

The DDS teardown of an executable can hang inside rclpy's C++ with the GIL held (seen in
``Node.destroy_node`` with rclpy 7.1 / Fast DDS, more often after a peer was killed). A Python
thread cannot run then, and :func:`faulthandler.dump_traceback_later` can only exit with 1. This
module arms a POSIX timer (``timer_create`` with ``SIGEV_THREAD``) whose notification function is
libc's ``_exit`` and whose value is the exit code: at expiry glibc calls ``_exit(code)`` in a
native thread of its own. The sigval argument is passed in the first integer register, which is
where ``_exit`` reads its ``int``.

Linux/glibc only: elsewhere :func:`arm` returns None and the caller keeps its fallback.
"""

from __future__ import annotations

import ctypes
import sys

SIGEV_THREAD = 2
CLOCK_MONOTONIC = 1


class _Sigval(ctypes.Union):
    _fields_ = [("sival_int", ctypes.c_int), ("sival_ptr", ctypes.c_void_p)]


class _SigevThread(ctypes.Structure):
    _fields_ = [("function", ctypes.c_void_p), ("attribute", ctypes.c_void_p)]


class _SigevUnion(ctypes.Union):
    _fields_ = [("pad", ctypes.c_int * 12), ("thread", _SigevThread)]


class _Sigevent(ctypes.Structure):  # struct sigevent, 64 bytes on Linux
    _fields_ = [("value", _Sigval), ("signo", ctypes.c_int), ("notify", ctypes.c_int), ("un", _SigevUnion)]


class _Timespec(ctypes.Structure):
    _fields_ = [("sec", ctypes.c_long), ("nsec", ctypes.c_long)]


class _Itimerspec(ctypes.Structure):
    _fields_ = [("interval", _Timespec), ("value", _Timespec)]


class ExitTimer:
    """An armed timer; :meth:`cancel` disarms it (idempotent)."""

    def __init__(self, libc: ctypes.CDLL, timer_id: ctypes.c_void_p) -> None:
        self._libc = libc
        self._id: ctypes.c_void_p | None = timer_id

    def cancel(self) -> None:
        if self._id is not None:
            self._libc.timer_delete(self._id)
            self._id = None


def arm(seconds: float, code: int) -> ExitTimer | None:
    """``_exit(code)`` from a native thread after ``seconds``; None where that is not available."""
    if not sys.platform.startswith("linux"):
        return None
    try:
        libc = ctypes.CDLL(None, use_errno=True)
        event = _Sigevent()
        event.notify = SIGEV_THREAD
        event.value.sival_int = int(code)
        event.un.thread.function = ctypes.cast(libc._exit, ctypes.c_void_p)
        timer_id = ctypes.c_void_p()
        if libc.timer_create(CLOCK_MONOTONIC, ctypes.byref(event), ctypes.byref(timer_id)) != 0:
            return None
        whole = int(seconds)
        spec = _Itimerspec(value=_Timespec(whole, int((seconds - whole) * 1e9)))
        if libc.timer_settime(timer_id, 0, ctypes.byref(spec), None) != 0:
            libc.timer_delete(timer_id)
            return None
    except (AttributeError, OSError):  # no timer_create in this libc
        return None
    return ExitTimer(libc, timer_id)
