"""The ``ros2 run`` contract without ros2cli: ament index -> <prefix>/lib/dmsmd_ros/<exe>, and it runs."""

from __future__ import annotations

import os
import subprocess
import sys
from pathlib import Path

import pytest
from rosutil import EXECUTABLES, INSTALL, REPO, executable, sourced_env

pytestmark = pytest.mark.ros


def test_package_prefix_is_found_only_with_the_install_sourced():
    env = sourced_env()
    code = "from ament_index_python import get_package_prefix as g; print(g('dmsmd_ros'))"
    out = subprocess.run([sys.executable, "-c", code], env=env, capture_output=True, text=True, cwd="/")
    assert out.returncode == 0, out.stderr
    assert Path(out.stdout.strip()) == INSTALL / "dmsmd_ros"
    bare = {k: v for k, v in os.environ.items() if k not in ("AMENT_PREFIX_PATH",)}
    out = subprocess.run([sys.executable, "-c", code], env=bare, capture_output=True, text=True, cwd="/")
    assert out.returncode != 0
    assert "PackageNotFoundError" in out.stderr or "AMENT_PREFIX_PATH" in out.stderr


def _setup_executables() -> list[str]:
    """The executables setup.py declares (its EXECUTABLES table: ``"name": "module:function",``)."""
    return [line.split(":")[0].strip().strip('"') for line in (REPO / "setup.py").read_text().splitlines()
            if line.startswith('    "') and '": "dmsmd_ros.' in line]


def test_every_console_script_is_one_executable_under_lib():
    env = sourced_env()
    scripts = _setup_executables()
    assert set(scripts) <= set(EXECUTABLES) and {"agent", "world", "simulate"} <= set(scripts)
    lib = Path(executable("agent", env)).parent
    for name in scripts:
        matches = [p for p in lib.iterdir() if p.name == name]
        assert len(matches) == 1, name
        assert os.access(matches[0], os.X_OK), name


@pytest.mark.parametrize("name", ["simulate", "batch"])
def test_help_runs(name):
    env = sourced_env()
    out = subprocess.run([executable(name, env), "--help"], env=env, capture_output=True, text=True, cwd="/",
                         timeout=120)
    assert out.returncode == 0, out.stderr
    assert "--agents" in out.stdout


@pytest.mark.parametrize(
    "name, args, message",
    [
        ("agent", [], "parameter scenario is required"),
        ("agent", ["-p", "agent_id:=3", "-p", "scenario:=/nonexistent.yaml"], "does not exist"),
        ("world", [], "parameter scenario is required"),
        ("landmark_agent", [], "parameter robot_id is required"),
        ("landmark_agent", ["-p", "robot_id:=0"], "parameter dataset is required"),
        ("landmark_agent", ["-p", "robot_id:=0", "-p", "dataset:=/nonexistent", "-p", "holding:=first_sight"],
         "parameter holding 'first_sight' is unknown"),
    ],
)
def test_node_executables_stop_on_bad_parameters(name, args, message):
    env = sourced_env()
    cmd = [executable(name, env)] + (["--ros-args", *args] if args else [])
    out = subprocess.run(cmd, env=env, capture_output=True, text=True, cwd="/", timeout=120)
    assert out.returncode == 2
    assert message in out.stderr
    assert "Traceback" not in out.stderr


def test_an_executable_in_a_shell_without_the_install_says_what_to_source():
    """A new shell (no venv activated, install/setup.bash not sourced): one line, exit 2, no traceback."""
    scripts = _setup_executables()
    assert len(scripts) == len(EXECUTABLES)
    lib = Path(executable("agent", sourced_env())).parent
    bare = {"PATH": "/usr/bin:/bin", "HOME": os.environ.get("HOME", "/"), "LANG": "C.UTF-8"}
    for name in scripts:
        out = subprocess.run([str(lib / name), "--help"], env=bare, capture_output=True, text=True, cwd="/",
                             timeout=120)
        assert out.returncode == 2, (name, out.stdout, out.stderr)
        lines = out.stderr.splitlines()
        assert len(lines) == 1 and "source install/setup.bash" in lines[0], (name, out.stderr)
        assert out.stdout == "", name


def test_make_demo_adds_demo_args_to_its_recording_and_report(tmp_path):
    """``make demo DEMO_ARGS=...``: the arguments add to the demo's (the run is still recorded and reported),
    and the report of an earlier demo does not survive the new one."""
    import json

    stale = tmp_path / "demo_report" / "stale.png"
    stale.parent.mkdir()
    stale.write_text("from an earlier run")
    built = INSTALL / "dmsmd_ros" / "share" / "dmsmd_ros" / "package.xml"
    out = subprocess.run(["make", "-C", str(REPO), "-o", ".venv/.installed", "-o", str(built.relative_to(REPO)),
                          "demo", f"DEMO_OUT={tmp_path}", "DEMO_ARGS=--agents 5 --graph line --steps 20 --no-progress "
                          f"--namespace /t{os.getpid()}_demo"],
                         env=sourced_env(), capture_output=True, text=True, timeout=600)
    assert out.returncode == 0, (out.stdout[-3000:], out.stderr[-3000:])
    values = json.loads((tmp_path / "demo_report" / "summary.json").read_text())
    assert values["agents"] == 5 and values["last_step"] == 20 and values["complete"], values
    assert not stale.exists()
