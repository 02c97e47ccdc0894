"""The executables leave even if the DDS teardown hangs (dmsmd_ros.ros.runner._TeardownGuard)."""

from __future__ import annotations

import subprocess
import sys
import textwrap
import time

import pytest

pytestmark = pytest.mark.ros

PROGRAM = textwrap.dedent("""
    import sys, time
    from dmsmd_ros.ros import runner
    runner.TEARDOWN_GRACE = 0.5
    guard = runner._TeardownGuard(int(sys.argv[1]))
    if sys.argv[2] == "cancel":
        guard.cancel()
        time.sleep(1.5)
        sys.exit(3)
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


def test_a_finished_teardown_cancels_the_guard():
    p = subprocess.run([sys.executable, "-c", PROGRAM, "0", "cancel"], capture_output=True, text=True, timeout=20)
    assert p.returncode == 3 and "teardown" not in p.stderr
