"""SIGINT and SIGTERM at random moments: every executable stops cleanly (docs/ros.md, "Stopping").

A busy network of processes (world, the eight agents of the ring, a recorder) runs without an end;
one of them at a time, chosen at random (seeded), gets SIGINT or SIGTERM at a random moment of its
life, from the moment it handles signals (``SigCgt`` in ``/proc/<pid>/status``, a fraction of a
second after the process starts) up to a few seconds later: during its imports, rclpy's init, the
node's creation, the start-up wait or its steps in the running network; now and then a second
signal follows while it stops.  Each must exit 0 (the code of a stop by signal) with no traceback,
no FATAL line and no RCLError, its last log line the node's summary ending in ``stopped by SIG...``
(or, during its imports, the one line that says nothing was run), and the recorder's file complete;
then it is restarted and the network goes on.  Then runs of ``simulate --record`` get a signal each,
the same way; and every ROS executable gets SIGTERM at fixed delays after its launch.
"""

from __future__ import annotations

import os
import random
import re
import signal
import subprocess
import time
from collections.abc import Callable
from pathlib import Path

import pytest
from mcap.reader import make_reader
from ros_listen import Listener
from rosutil import executable, sourced_env, unique_namespace

pytestmark = [pytest.mark.ros, pytest.mark.slow]

NETWORK_SIGNALS = 20
SIMULATE_SIGNALS = 6
LATEST_MOMENT = 4.0  # seconds after the process handles signals
BAD = ("Traceback", "FATAL", "RCLError", "Exception in", "KeyboardInterrupt")


def _handles_signals(pid: int) -> bool:
    """SIGTERM is among the signals the process catches (its handler is installed)."""
    try:
        status = Path(f"/proc/{pid}/status").read_text()
    except (FileNotFoundError, ProcessLookupError):
        return False
    m = re.search(r"^SigCgt:\s*([0-9a-fA-F]+)", status, re.MULTILINE)
    return bool(m) and bool(int(m.group(1), 16) & (1 << (signal.SIGTERM - 1)))


class Process:
    """One executable, restarted under a new log (and, for the recorder, a new file) each time."""

    def __init__(self, name: str, cmd: list[str], env: dict[str, str], logs: Path, output: Path | None = None,
                 up: str = ""):
        self.name, self.cmd, self.env, self.logs, self.output = name, cmd, env, logs, output
        self.up = up  # the log line that says the node exists (before it: start-up)
        self.runs = 0
        self.proc: subprocess.Popen | None = None
        self.log: Path | None = None
        self.file: Path | None = None

    def start(self) -> None:
        self.runs += 1
        self.log = self.logs / f"{self.name}_{self.runs}.log"
        cmd = list(self.cmd)
        if self.output is not None:
            self.file = self.output / f"{self.name}_{self.runs}.mcap"
            cmd += ["-p", f"output:={self.file}"]
        with open(self.log, "w") as out:
            self.proc = subprocess.Popen(cmd, env=self.env, stdout=out, stderr=subprocess.STDOUT, text=True,
                                         cwd=self.logs, preexec_fn=_default_sigint)

    def wait_until_handling(self, timeout: float = 60.0) -> None:
        assert self.proc is not None
        end = time.monotonic() + timeout
        while not _handles_signals(self.proc.pid):
            assert self.proc.poll() is None, self.text()
            assert time.monotonic() < end, f"{self.name} never installed its signal handlers"
            time.sleep(0.005)

    def text(self) -> str:
        return self.log.read_text() if self.log is not None else ""


def _default_sigint() -> None:
    """SIGINT as a terminal's Ctrl-C finds it (a test run in the background ignores it, and its
    children would inherit that)."""
    signal.signal(signal.SIGINT, signal.SIG_DFL)


PHASES: dict[str, int] = {}  # when the signals came: during start-up (before `up` is logged), or after


def _signal_and_check(p: Process, rng: random.Random, wait: Callable[[float], None]) -> str:
    """Send SIGINT or SIGTERM at a random moment (maybe a second one while it stops); check the stop."""
    assert p.proc is not None
    sig = rng.choice([signal.SIGINT, signal.SIGTERM])
    p.wait_until_handling()
    wait(rng.uniform(0.0, LATEST_MOMENT))
    assert p.proc.poll() is None, f"{p.name} ended before its signal:\n{p.text()[-3000:]}"
    phase = "running" if p.up in p.text() else "starting"
    PHASES[phase] = PHASES.get(phase, 0) + 1
    p.proc.send_signal(sig)
    if rng.random() < 0.3:
        wait(rng.uniform(0.0, 0.3))
        if p.proc.poll() is None:
            p.proc.send_signal(rng.choice([signal.SIGINT, signal.SIGTERM]))
    try:
        code = p.proc.wait(timeout=60)
    except subprocess.TimeoutExpired:
        p.proc.kill()
        raise AssertionError(f"{p.name} did not stop on {sig.name}:\n{p.text()[-3000:]}") from None
    text = p.text()
    assert code == 0, (p.name, sig.name, code, text[-3000:])
    assert not any(b in text for b in BAD), (p.name, sig.name, text[-3000:])
    return text


def _last_line(text: str) -> str:
    lines = [ln for ln in text.splitlines() if ln.strip()]
    return lines[-1] if lines else ""


def _complete(path: Path) -> bool:
    with open(path, "rb") as f:
        summary = make_reader(f).get_summary()
    return summary is not None and summary.statistics is not None


def test_signals_at_random_moments_in_a_busy_network(tmp_path):
    rng = random.Random(14)
    env = sourced_env()
    ns = unique_namespace("sig")
    common = ["-r", f"__ns:={ns}", "-p", "scenario:=ring8"]
    procs = {"world": Process("world", [executable("world", env), "--ros-args", *common], env, tmp_path,
                              up="world: 8 agents"),
             "recorder": Process("recorder", [executable("recorder", env), "--ros-args", *common], env, tmp_path,
                                 output=tmp_path, up="recording ")}
    for i in range(8):
        procs[f"agent_{i}"] = Process(f"agent_{i}", [executable("agent", env), "--ros-args", *common,
                                                     "-p", f"agent_id:={i}", "-p", "timeout:=1.0",
                                                     "-p", "status_every:=5"], env, tmp_path, up=f"agent {i}/8:")
    listener = Listener(8, ns, name="signal_listener")
    for p in procs.values():
        p.start()
    signalled: list[tuple[str, str]] = []
    try:
        assert listener.spin_until(
            lambda: len(listener.status) == 8 and min(int(s["step"]) for s in listener.status.values()) >= 20, 180)
        busy_at = max(int(s["step"]) for s in listener.status.values())
        # recorder and world at least three times each, agents for the rest; often the process just
        # restarted again, so that signals come during start-up too
        names = ["recorder"] * 3 + ["world"] * 3
        names += [rng.choice([f"agent_{i}" for i in range(8)]) for _ in range(NETWORK_SIGNALS - len(names))]
        rng.shuffle(names)
        for k in range(1, len(names)):
            if names[k].startswith("agent_") and rng.random() < 0.4:
                names[k] = names[k - 1]
        for name in names:
            p = procs[name]
            text = _signal_and_check(p, rng, listener.spin_for)
            last = _last_line(text)
            signalled.append((name, last))
            assert re.search(r"; stopped by SIG(INT|TERM)$", last), (name, text[-3000:])
            exe = "recorder" if name == "recorder" else "world" if name == "world" else "agent"
            if last.startswith(f"{exe}: nothing was run"):  # during its imports: no node, no file
                assert p.file is None or not p.file.exists(), last
            elif name == "recorder":
                assert "complete" in last and _complete(p.file), last
            elif name == "world":
                assert last.split("]: ", 1)[-1].startswith("world: "), last
            else:
                assert last.split("]: ", 1)[-1].startswith(f"agent {name[6:]}: step "), last
            p.start()  # and the network goes on
        assert listener.spin_until(
            lambda: max(int(s["step"]) for s in listener.status.values()) >= busy_at + 20, 120)
    finally:
        for p in procs.values():
            if p.proc is not None and p.proc.poll() is None:
                try:  # a process restarted a moment ago: from when it handles signals
                    p.wait_until_handling()
                except AssertionError:
                    pass
                p.proc.send_signal(signal.SIGTERM)
        for p in procs.values():
            if p.proc is not None:
                try:
                    p.proc.wait(timeout=30)
                except subprocess.TimeoutExpired:
                    p.proc.kill()
        listener.close()
    for p in procs.values():  # the final stop is clean too
        assert p.proc is not None and p.proc.returncode == 0 and not any(b in p.text() for b in BAD), p.text()[-2000:]
    assert len(signalled) == NETWORK_SIGNALS
    print(f"signals by phase: {PHASES}")


def test_signals_at_random_moments_stop_simulate_cleanly(tmp_path):
    rng = random.Random(41)
    env = sourced_env()
    for k in range(SIMULATE_SIGNALS):
        out = tmp_path / f"run_{k}.mcap"
        p = Process(f"simulate_{k}", [executable("simulate", env), "--steps", "100000", "--record", str(out),
                                      "--namespace", unique_namespace("simsig")], env, tmp_path, up="recording ")
        p.start()
        text = _signal_and_check(p, rng, time.sleep)
        assert "\r" not in text  # stderr is a file: progress lines, no \r frames
        if _last_line(text).startswith("simulate: nothing was run"):  # during its imports: no node, no file
            assert re.search(r"; stopped by SIG(INT|TERM)$", _last_line(text)), text[-3000:]
            assert not out.exists(), text[-3000:]
            continue
        assert re.search(r"stopped by SIG(INT|TERM) after \d+ of 100000 steps", text), text[-3000:]
        if "(nothing recorded)" in text:  # stopped while the nodes were being made: it says so, and no file
            assert not out.exists() and "after 0 of" in text, text[-3000:]
            continue
        assert out.exists() and _complete(out), text[-3000:]
    print(f"signals by phase: {PHASES}")


@pytest.mark.parametrize("sig", [signal.SIGINT, signal.SIGTERM])
def test_an_offline_tool_is_interrupted_with_one_line(tmp_path, sig):
    env = sourced_env()
    p = Process("batch", [executable("batch", env), "--agents", "300", "--graph", "geometric", "--steps", "5000",
                          "--out", str(tmp_path / "r.npz")], env, tmp_path)
    p.start()
    assert p.proc is not None
    p.wait_until_handling()
    time.sleep(1.0)
    p.proc.send_signal(sig)
    from dmsmd_ros.ros.conventions.stop import EXIT_STOPPED

    assert p.proc.wait(timeout=60) == EXIT_STOPPED == 0  # the code of every executable stopped by a signal
    text = p.text()
    assert "interrupted" in text and "Traceback" not in text, text
    assert not (tmp_path / "r.npz").exists()


#: SIGTERM this long after the launch (never before the process handles it: the interpreter's own start-up,
#: before the first line of the script, cannot handle a signal), and once more a moment after the node's
#: start line (None: however long the start-up took on this machine)
LAUNCH_DELAYS = (0.3, 1.5, None)
AFTER_START_LINE = 0.5


def _launch_cases(env: dict[str, str]) -> dict[str, tuple[list[str], str, str]]:
    """executable -> (command, its node's start line, how its node's last line starts)."""
    office = "scenarios/office_small.yaml"
    return {
        "agent": ([executable("agent", env), "--ros-args", "-p", "scenario:=ring8", "-p", "agent_id:=0"],
                  "agent 0/8:", "agent 0: step"),
        "world": ([executable("world", env), "--ros-args", "-p", "scenario:=ring8"], "world: 8 agents", "world: "),
        "recorder": ([executable("recorder", env), "--ros-args", "-p", "scenario:=ring8"], "recording ", "recorded "),
        "simulate": ([executable("simulate", env), "--steps", "100000", "--no-progress"], "recording ",
                     "stopped by SIG"),
        "mapper": ([executable("mapper", env), "--ros-args", "-p", f"scenario:={office}", "-p", "robot_id:=0"],
                   "mapper 0/4:", "mapper 0: step"),
        "mapping_world": ([executable("mapping_world", env), "--ros-args", "-p", f"scenario:={office}"],
                          "mapping world: 4 robots", "mapping world: "),
    }


def test_sigterm_soon_after_launch_stops_every_executable_cleanly(tmp_path):
    """SIGTERM at fixed delays after the launch (during the imports, rclpy's init, the node's creation or its
    first seconds): exit 0, no traceback, and a last line that says the stop: the node's own summary, or the
    one line of an executable stopped before any node existed."""
    from rosutil import REPO

    env = sourced_env()
    phases: dict[str, list[str]] = {}
    for name, (cmd, start_line, node_line) in _launch_cases(env).items():
        for k, delay in enumerate(LAUNCH_DELAYS):
            ns = unique_namespace("launch")
            extra = ["--namespace", ns] if name == "simulate" else ["-r", f"__ns:={ns}"]
            out = tmp_path / f"{name}_{k}.mcap"
            args = cmd + extra + (["-p", f"output:={out}"] if name == "recorder" else [])
            if name == "simulate":
                args += ["--record", str(out)]
            log = tmp_path / f"{name}_{k}.log"
            with open(log, "w") as f:
                launched = time.monotonic()
                proc = subprocess.Popen(args, env=env, stdout=f, stderr=subprocess.STDOUT, text=True, cwd=REPO,
                                        preexec_fn=_default_sigint)
                while not _handles_signals(proc.pid):
                    assert proc.poll() is None, log.read_text()
                    time.sleep(0.002)
                if delay is None:
                    while start_line not in log.read_text():
                        assert proc.poll() is None, log.read_text()
                        time.sleep(0.01)
                    time.sleep(AFTER_START_LINE)
                else:
                    time.sleep(max(0.0, delay - (time.monotonic() - launched)))
                assert proc.poll() is None, log.read_text()
                proc.send_signal(signal.SIGTERM)
                try:
                    code = proc.wait(timeout=60)
                except subprocess.TimeoutExpired:
                    proc.kill()
                    raise AssertionError(f"{name} did not stop {delay} s after launch:\n{log.read_text()}") from None
            text = log.read_text()
            last = _last_line(text)
            assert code == 0, (name, delay, code, text[-3000:])
            assert not any(b in text for b in BAD), (name, delay, text[-3000:])
            assert re.search(r"stopped by SIGTERM", last), (name, delay, text[-3000:])
            if last.startswith(f"{name}: nothing was run"):
                assert delay is not None, (name, text[-3000:])
                phases.setdefault(name, []).append(f"{delay}: loading")
                assert not out.exists(), (name, out)  # nothing was started, no file was made
                continue
            phases.setdefault(name, []).append(f"{delay or 'after the start line'}: node")
            if name == "simulate":
                assert re.search(r"stopped by SIGTERM after \d+ of 100000 steps", text), text[-3000:]
            else:
                assert last.split("]: ", 1)[-1].startswith((node_line, f"{name}: the node was not completed")), (
                    name, delay, text[-3000:])
            if name in ("recorder", "simulate") and out.exists():
                assert _complete(out), (name, delay, text[-3000:])
    print(f"phase of each signal: {phases}")


def _children(pid: int) -> list[int]:
    try:
        return [int(c) for c in Path(f"/proc/{pid}/task/{pid}/children").read_text().split()]
    except FileNotFoundError:
        return []


def _gone(pid: int) -> bool:
    try:
        return "\nState:\tZ" in Path(f"/proc/{pid}/status").read_text()
    except FileNotFoundError:
        return True


@pytest.mark.parametrize("name, sig", [("agent", signal.SIGTERM), ("recorder", signal.SIGKILL)])
def test_a_signal_to_the_ros2_run_wrapper_stops_the_executable_it_started(tmp_path, name, sig):
    """``ros2 run`` runs the executable as its child and does not forward SIGTERM (the stand-in does what
    ros2run does): ``kill $(jobs -p)`` after ``ros2 run ... &`` ends the wrapper alone, and so does a SIGKILL
    of it. The executable asked the kernel for a SIGTERM when its ``ros2 run`` parent exits: it stops as on
    its own SIGTERM (its last line says so; the recorder's file is complete), not reparented to PID 1 and
    running on."""
    from rosutil import ros2_stand_in

    from dmsmd_ros.ros.conventions.stop import started_by_ros2_run

    env = sourced_env()
    bindir = tmp_path / "bin"
    bindir.mkdir()
    ros2 = ros2_stand_in(bindir)
    ns = unique_namespace("wrapper")
    out = tmp_path / "wrapped.mcap"
    args = {"agent": ["-p", "scenario:=ring8", "-p", "agent_id:=0"],
            "recorder": ["-p", "scenario:=ring8", "-p", f"output:={out}"]}[name]
    start_line = {"agent": "agent 0/8:", "recorder": "recording "}[name]
    log = tmp_path / f"{name}.log"
    child = None
    with open(log, "w") as f:
        wrapper = subprocess.Popen([str(ros2), "run", "dmsmd_ros", name, "--ros-args", "-r", f"__ns:={ns}", *args],
                                   env=env, stdout=f, stderr=subprocess.STDOUT, text=True, cwd=tmp_path)
    try:
        end = time.monotonic() + 120
        while start_line not in log.read_text():
            assert wrapper.poll() is None and time.monotonic() < end, log.read_text()
            time.sleep(0.05)
        (child,) = _children(wrapper.pid)
        assert started_by_ros2_run(wrapper.pid) and not started_by_ros2_run(os.getpid())
        wrapper.send_signal(sig)
        assert wrapper.wait(timeout=30) == -sig
        end = time.monotonic() + 60
        while not _gone(child):
            assert time.monotonic() < end, f"{name} runs on after its ros2 run wrapper ended:\n{log.read_text()}"
            time.sleep(0.05)
        text = log.read_text()
        assert not any(b in text for b in BAD), text[-3000:]
        assert "stopped by SIGTERM" in _last_line(text), text[-3000:]
        if name == "recorder":
            assert _complete(out), text[-3000:]
    finally:
        if child is not None and not _gone(child):
            os.kill(child, signal.SIGKILL)
        if wrapper.poll() is None:
            wrapper.kill()
