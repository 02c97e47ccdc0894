"""The executables' malloc settings (ros/conventions/allocator.py): a large block freed and taken again
costs no fresh pages; a user's own settings are respected. Counts page faults, not time."""

from __future__ import annotations

import json
import os
import subprocess
import sys
from pathlib import Path

import pytest

from dmsmd_ros.ros.conventions import allocator

REPO = Path(__file__).resolve().parents[1]

#: a child: (maybe) the package's settings, then the same 80 MB copy made, dropped and made again (as
#: rclpy's take of a big sample does); the minor page faults of the second copy and the decision
CHILD = """
import json, resource, sys
from dmsmd_ros.ros.conventions import allocator
applied = allocator.use_default() if sys.argv[1] == "use" else False
src = b"\\1" * (80 * 1024 * 1024)
copy = bytes(bytearray(src)); del copy
before = resource.getrusage(resource.RUSAGE_SELF).ru_minflt
copy = bytes(bytearray(src))
print(json.dumps({"applied": applied, "faults": resource.getrusage(resource.RUSAGE_SELF).ru_minflt - before}))
"""
PAGES = 2 * 80 * 1024 * 1024 // 4096  # the bytearray and the bytes


def _child(mode: str, **extra: str) -> dict:
    env = {k: v for k, v in os.environ.items() if k not in allocator.USER_VARIABLES and k != "GLIBC_TUNABLES"}
    env.update(extra, PYTHONPATH=str(REPO))
    out = subprocess.run([sys.executable, "-c", CHILD, mode], env=env, capture_output=True, text=True, timeout=120,
                         check=True)
    return json.loads(out.stdout)


def test_users_own_settings_are_recognised():
    assert not allocator.users_own({})
    assert not allocator.users_own({"GLIBC_TUNABLES": "glibc.rtld.optional_static_tls=4096"})
    for var in allocator.USER_VARIABLES:
        assert allocator.users_own({var: "1"})
        assert not allocator.users_own({var: ""})
    assert allocator.users_own({"GLIBC_TUNABLES": "glibc.malloc.hugetlb=1"})


@pytest.mark.skipif(not sys.platform.startswith("linux"), reason="glibc's mallopt")
def test_a_big_block_taken_again_costs_no_fresh_pages():
    """glibc's defaults map (and fault) every page of each 80 MB copy afresh; with the package's settings
    the second copy reuses the first one's memory."""
    plain = _child("plain")
    assert plain["faults"] > PAGES // 2
    used = _child("use")
    assert used["applied"] is True
    assert used["faults"] < PAGES // 20


@pytest.mark.skipif(not sys.platform.startswith("linux"), reason="glibc's mallopt")
def test_a_users_own_malloc_setting_wins():
    mine = _child("use", MALLOC_MMAP_MAX_="65536")
    assert mine["applied"] is False
    assert mine["faults"] > PAGES // 2
    assert _child("use", GLIBC_TUNABLES="glibc.malloc.mmap_max=65536")["applied"] is False


def test_the_floor_benchmark_measures_the_executables_settings():
    """The bare process of the floor cannot import the package: its variant sets the same values
    through glibc's environment variables."""
    from dmsmd_ros.bench.robustness import FLOOR_VARIANTS

    env = next(e for label, (_, e) in FLOOR_VARIANTS.items() if label.startswith("the executables'"))
    names = {allocator.M_MMAP_MAX: "MALLOC_MMAP_MAX_", allocator.M_TRIM_THRESHOLD: "MALLOC_TRIM_THRESHOLD_",
             allocator.M_TOP_PAD: "MALLOC_TOP_PAD_"}
    assert env == {names[k]: str(v) for k, v in allocator.SETTINGS.items()}
