"""The executables leave even if the DDS teardown hangs (dmsmd_ros.ros.conventions.runner._TeardownGuard)."""

from __future__ import annotations

import subprocess
import sys
import textwrap
import time

import pytest

pytestmark = pytest.mark.ros

PROGRAM = textwrap.dedent("""
    import sys, time
    from dmsmd_ros.ros.conventions import runner
    runner.TEARDOWN_GRACE = 0.5
    runner.TEARDOWN_LAST_RESORT = 1.0
    guard = runner._TeardownGuard(int(sys.argv[1]))
    if sys.argv[2] == "cancel":
        guard.cancel()
        time.sleep(2.0)
        sys.exit(3)
    if sys.argv[2] == "gil":
        pow(3, 10 ** 9)  # a teardown that hangs in C with the GIL held: no Python thread runs
    time.sleep(30)  # a teardown that hangs
""")


@pytest.mark.parametrize("code", [0, 130])
def test_a_hanging_teardown_ends_with_the_exit_code_after_the_grace(code):
    started = time.monotonic()
    p = subprocess.run([sys.executable, "-c", PROGRAM, str(code), "hang"], capture_output=True, text=True,
                       timeout=20)
    assert p.returncode == code
    assert time.monotonic() - started < 15
    assert "the DDS teardown did not finish within 0.5 s" in p.stderr


@pytest.mark.skipif(not sys.platform.startswith("linux"), reason="the native exit timer is Linux only")
@pytest.mark.parametrize("code", [0, 130])
def test_a_teardown_that_holds_the_gil_still_ends_with_the_exit_code(code):
    started = time.monotonic()
    p = subprocess.run([sys.executable, "-c", PROGRAM, str(code), "gil"], capture_output=True, text=True,
                       timeout=20)
    assert p.returncode == code, p.stderr
    assert time.monotonic() - started < 15
    assert "Timeout (0:00:01)!" in p.stderr  # faulthandler's stacks, then the native exit
    assert "did not finish" not in p.stderr  # the Python thread never got to run


def test_a_native_exit_timer_can_be_disarmed():
    program = ("import sys, time; from dmsmd_ros.ros.conventions import exit_timer\n"
               "t = exit_timer.arm(0.3, 7); assert t is not None; t.cancel(); t.cancel(); time.sleep(1); sys.exit(3)")
    p = subprocess.run([sys.executable, "-c", program], capture_output=True, text=True, timeout=20)
    assert p.returncode == 3, p.stderr


def test_a_finished_teardown_cancels_the_guard():
    p = subprocess.run([sys.executable, "-c", PROGRAM, "0", "cancel"], capture_output=True, text=True, timeout=20)
    assert p.returncode == 3 and "teardown" not in p.stderr


FINALIZATION = textwrap.dedent("""
    import atexit, ctypes, sys
    from dmsmd_ros.ros.conventions import stop

    class CrashesWhenFinalized:  # what a DDS library's static destructors were seen to do
        def __del__(self):
            ctypes.string_at(0)

    def main(args):
        global kept
        kept = CrashesWhenFinalized()
        atexit.register(lambda: print("atexit ran", flush=True))
        print("the run ended", end="")  # left in the buffer: leave() must flush it
        return int(sys.argv[1])

    sys.exit(stop.run_loading("probe", lambda: main))
""")


@pytest.mark.parametrize("code", [0, 2])
def test_an_executable_leaves_without_the_finalization_that_can_crash(code):
    """After its main returned, an executable's process ends with main's code, its atexit functions
    run and its output flushed, without the interpreter's finalization (where a crash would be -11)."""
    p = subprocess.run([sys.executable, "-c", FINALIZATION, str(code)], capture_output=True, text=True, timeout=60)
    assert p.returncode == code, p.stderr
    assert p.stdout.startswith("the run ended") and "atexit ran" in p.stdout, p.stdout
    bare = FINALIZATION.replace('sys.exit(stop.run_loading("probe", lambda: main))', "sys.exit(main(None))")
    q = subprocess.run([sys.executable, "-c", bare, str(code)], capture_output=True, text=True, timeout=60)
    assert q.returncode == -11  # the case the test stands for: the same program, finalized, crashes


def test_a_stop_signal_inside_a_weakref_callback_while_loading_prints_no_traceback():
    """A SIGTERM that lands while the import machinery runs a weakref callback cannot unwind the start-up
    from there (Python reports such an exception as "Exception ignored in ..."): the executable drops it
    quietly and stops at its next check, with its one start-up line and exit code 0."""
    program = textwrap.dedent("""
        import os, signal, sys, weakref
        from dmsmd_ros.ros.conventions import stop

        def load():
            class Thing:
                pass
            thing = Thing()
            kept = weakref.ref(thing, lambda ref: os.kill(os.getpid(), signal.SIGTERM) or sum(range(10)))
            del thing  # the callback runs here and the signal's handler raises inside it
            return kept and (lambda args: 0)

        sys.exit(stop.run_loading("probe", load))
    """)
    p = subprocess.run([sys.executable, "-c", program], capture_output=True, text=True, timeout=60)
    assert p.returncode == 0, p.stderr
    assert "Exception ignored" not in p.stderr and "Traceback" not in p.stderr, p.stderr
    assert "probe: nothing was run" in p.stderr and "stopped by SIGTERM" in p.stderr, p.stderr
