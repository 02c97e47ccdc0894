"""glibc malloc settings of the executables: a large received sample costs no fresh pages
(docs/failures.md, "Oversized messages").

rclpy takes each received sample into Python on the executor's thread, holding the GIL: rmw copies it
into a serialized buffer, rclpy copies that into a ``bytes``. By glibc's defaults a block of more than
32 MiB at most is served by ``mmap``, so each such copy maps fresh pages and pays a page fault per
4 KiB page — measured in a bare rclpy process, 58,596 faults and 0.2 s per 80 MB sample, CPU-bound
(``python -m dmsmd_ros.bench robustness --floor``). With ``mmap`` off for malloc (``M_MMAP_MAX`` 0)
and freed memory kept (``M_TRIM_THRESHOLD``, ``M_TOP_PAD``), the blocks come from the heap, are reused
from one sample to the next, and the take costs the copies only.

Every executable calls :func:`use_default` at start (``runner.init``), before any message arrives;
the in-process drivers leave the caller's process alone. A user's own malloc settings win: when any
of :data:`USER_VARIABLES` is set, or ``GLIBC_TUNABLES`` names a ``glibc.malloc`` tunable, nothing is
changed. Other C libraries than glibc (no ``mallopt``) are left alone too.
"""

from __future__ import annotations

import ctypes
import ctypes.util
from collections.abc import Mapping

#: glibc's mallopt parameters (malloc.h)
M_TRIM_THRESHOLD, M_TOP_PAD, M_MMAP_MAX = -1, -2, -4
#: the package's settings: no mmap for malloc; up to 1 GiB of freed memory kept at the heap's top; the
#: heap grown 128 MiB at a time
SETTINGS = {M_MMAP_MAX: 0, M_TRIM_THRESHOLD: 1 << 30, M_TOP_PAD: 1 << 27}
#: the environment variables glibc reads its malloc settings from (a user who set one chose their own)
USER_VARIABLES = ("MALLOC_MMAP_MAX_", "MALLOC_MMAP_THRESHOLD_", "MALLOC_TRIM_THRESHOLD_", "MALLOC_TOP_PAD_",
                  "MALLOC_ARENA_MAX", "MALLOC_ARENA_TEST")

_applied: bool | None = None


def users_own(env: Mapping[str, str]) -> bool:
    """Whether ``env`` holds malloc settings of the user's (then :func:`use_default` changes nothing)."""
    return any(env.get(v) for v in USER_VARIABLES) or "glibc.malloc." in env.get("GLIBC_TUNABLES", "")


def _mallopt():
    try:
        libc = ctypes.CDLL(ctypes.util.find_library("c") or "libc.so.6")
        fn = libc.mallopt
    except (OSError, AttributeError):
        return None
    fn.argtypes, fn.restype = [ctypes.c_int, ctypes.c_int], ctypes.c_int
    return fn


def use_default(env: Mapping[str, str] | None = None) -> bool:
    """Apply :data:`SETTINGS` to this process unless the user chose their own (module doc); whether the
    package's settings are in force. The first call of a process decides."""
    global _applied
    if _applied is None:
        import os

        mallopt = None if users_own(os.environ if env is None else env) else _mallopt()
        _applied = mallopt is not None and all(mallopt(k, v) == 1 for k, v in SETTINGS.items())
    return _applied
