"""Helpers of the ROS tests: the built install, subprocess environments, unique namespaces."""

from __future__ import annotations

import itertools
import os
import subprocess
import sys
from pathlib import Path

REPO = Path(__file__).resolve().parents[1]
INSTALL = REPO / "install"
EXECUTABLES = ("agent", "world", "simulate", "batch", "recorder", "report", "bench", "mapper", "mapping_world",
               "player")
_counter = itertools.count()


def unique_namespace(tag: str) -> str:
    return f"/t{os.getpid()}_{next(_counter)}_{tag}"


def ensure_install() -> Path:
    """The colcon install of this checkout (``make build``); built here if it is missing or stale."""
    marker = INSTALL / "dmsmd_ros" / "share" / "dmsmd_ros" / "package.xml"
    sources = [p for p in (REPO / "dmsmd_ros").rglob("*.py")] + [REPO / "setup.py", REPO / "package.xml"]
    if not marker.exists() or max(p.stat().st_mtime for p in sources) > marker.stat().st_mtime:
        subprocess.run(
            [sys.executable, "-m", "colcon", "--log-base", str(REPO / "log"), "build", "--base-paths", str(REPO),
             "--build-base", str(REPO / "build"), "--install-base", str(INSTALL)],
            cwd=REPO, check=True, capture_output=True, text=True,
        )
        marker.touch()
    return INSTALL


def sourced_env(extra: dict[str, str] | None = None) -> dict[str, str]:
    """The environment after ``source install/setup.bash`` (run in bash, read back)."""
    ensure_install()
    out = subprocess.run(
        ["bash", "-c", f"source {INSTALL}/setup.bash && env -0"], capture_output=True, check=True,
        env={**os.environ},
    ).stdout
    env = dict(item.split("=", 1) for item in out.decode().split("\0") if "=" in item)
    env.setdefault("ROS_AUTOMATIC_DISCOVERY_RANGE", "LOCALHOST")
    env["PYTHONUNBUFFERED"] = "1"
    env.update(extra or {})
    return env


def executable(name: str, env: dict[str, str]) -> str:
    """``<prefix>/lib/dmsmd_ros/<name>`` with the prefix from ament_index, as ``ros2 run`` finds it."""
    prefix = subprocess.run(
        [sys.executable, "-c", "from ament_index_python import get_package_prefix as g; print(g('dmsmd_ros'))"],
        env=env, capture_output=True, text=True, check=True, cwd="/",
    ).stdout.strip()
    return str(Path(prefix) / "lib" / "dmsmd_ros" / name)
