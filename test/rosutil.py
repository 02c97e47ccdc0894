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
               "player", "landmark_agent")
_counter = itertools.count()


def unique_namespace(tag: str) -> str:
    return f"/t{os.getpid()}_{next(_counter)}_{tag}"


ROS2_STAND_IN = f"""#!{sys.executable}
\"\"\"A stand-in for the ros2cli verbs the docs use (``ros2 run``, ``ros2 pkg prefix``).

``ros2 run`` does what ros2run's ``run_executable`` does: the executable runs as a child; a Ctrl-C
(SIGINT to the terminal's process group) reaches both, and the wrapper waits for the child; a SIGTERM
is not forwarded: it ends the wrapper alone.\"\"\"
import os
import subprocess
import sys

from ament_index_python.packages import get_package_prefix, get_package_share_directory

args = sys.argv[1:]
if args[:1] == ["run"] and len(args) >= 3:
    pkg, exe, rest = args[1], args[2], args[3:]
    process = subprocess.Popen([os.path.join(get_package_prefix(pkg), "lib", pkg, exe), *rest])
    while process.returncode is None:
        try:
            process.communicate()
        except KeyboardInterrupt:
            pass
    sys.exit(process.returncode)
if args[:2] == ["pkg", "prefix"]:
    names = [a for a in args[2:] if a != "--share"]
    print(get_package_share_directory(names[0]) if "--share" in args else get_package_prefix(names[0]))
    sys.exit(0)
sys.exit("ros2 stand-in: only `ros2 run` and `ros2 pkg prefix` are here, not: ros2 " + " ".join(args))
"""


def ros2_stand_in(bindir: Path) -> Path:
    """Write the stand-in ``ros2`` (:data:`ROS2_STAND_IN`) into ``bindir``."""
    ros2 = bindir / "ros2"
    ros2.write_text(ROS2_STAND_IN)
    ros2.chmod(0o755)
    return ros2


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
