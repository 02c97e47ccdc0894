"""Hostile input: the plausibility bound on genuine traffic, and what oversized messages still cost.

1. *Plausibility* (core, no ROS): every message every algorithm sends on the 8-agent graphs
   (four noise levels, three seeds, T steps) and on one long ring run, against the bound a
   receiving agent applies (:class:`dmsmd_ros.ros.interfaces.wire.InformationGrowth`): the largest
   ratio of a genuine message's largest information eigenvalue to the bound (it must stay
   below 1: the check never fires on genuine traffic), and how far above the genuine
   information a forged message must be to be rejected, by step.
2. *A burst of oversized messages* (ROS, one process per agent): ``--burst`` messages of ``--floats``
   floats into agent 3 of an 8-ring, under the package's default Fast DDS profile
   (``fastdds/default.xml``), Fast DDS' own defaults and the opt-in ``fastdds/bounded_memory.xml``:
   agent 3's steps, thread CPU and resident memory, every agent's timeouts, the finals against the
   run without the burst (the floor, measured in the same run).
3. The profiles' cost: steps/s of the single-process driver on the 8-ring under each.
4. With ``--floor`` (only this part, ``robustness_floor.{md,json}``): the burst's floor, a bare rclpy
   process (:mod:`.burst_floor_process`) under the same burst — each big sample's take (wall, CPU,
   page faults), the genuine messages' delay — with executor, malloc and reader-history variants;
   then the attacked 8-ring under the executables' malloc settings
   (:mod:`dmsmd_ros.ros.conventions.allocator`) and under glibc's defaults, in the same run.
"""

from __future__ import annotations

import argparse
import itertools
import os
import signal
import subprocess
import sys
import time
from collections.abc import Callable
from pathlib import Path
from typing import Any

import numpy as np

from ..core import measurements as meas
from ..core.algorithms import ALGORITHMS
from ..core.graphs import BENCHMARK_GRAPHS
from ..core.scenario import make_scenario, save_scenario
from ..core.simulation import agent_contexts, route

ALGS = ("marginal", "full", "gabp", "gabp_online", "cbp")
PROFILE = Path(__file__).resolve().parents[1] / "ros" / "fastdds" / "bounded_memory.xml"


def add_arguments(p: argparse.ArgumentParser) -> None:
    p.add_argument("--steps", type=int, default=500, help="steps of each plausibility run")
    p.add_argument("--seeds", type=int, default=3)
    p.add_argument("--noises", type=float, nargs="+", default=[1.0, 2.0, 5.0, 10.0])
    p.add_argument("--long-steps", type=int, default=20_000, help="steps of the long ring run (DMSMD)")
    p.add_argument("--floats", type=int, default=10_000_000, help="floats of each oversized message")
    p.add_argument("--burst", type=int, default=12, help="oversized messages in the burst")
    p.add_argument("--burst-steps", type=int, default=1500, help="steps of each run of the 8-ring of processes")
    p.add_argument("--burst-at", type=int, default=300, help="agent 3's step when the burst is sent")
    p.add_argument("--speed-repeats", type=int, default=3)
    p.add_argument("--no-ros", action="store_true", help="only the plausibility part")
    p.add_argument("--floor", action="store_true",
                   help="only the burst's floor: a bare rclpy process under the burst (take of each sample, genuine "
                        "messages' delay; allocator settings, executors), then the attacked 8-ring (package default) "
                        "for the agent's own stall in the same run; writes robustness_floor.{md,json}")
    p.add_argument("--floor-repeats", type=int, default=2, help="attacked 8-ring runs of each kind in --floor")
    p.add_argument("--floor-hz", type=float, default=100.0, help="rate of the floor's genuine messages")
    p.add_argument("--floor-sizes", type=int, nargs="*", default=[2_500_000],
                   help="other message sizes (floats) for the floor's plain variant")


def growth_of(sc):
    from ..ros.localization.expectations import information_growth

    return information_growth(sc)


def genuine_ratios(sc, algorithm: str, steps: int, seed: int) -> tuple[float, np.ndarray]:
    """Largest genuine ratio lambda_max / bound over the run, and per step the largest lambda_max."""
    alg = ALGORITHMS[algorithm]
    ctxs = agent_contexts(sc, {"cbp_alpha": 0.8} if algorithm == "cbp" else {})
    growth = growth_of(sc)
    inits = [alg.init(c) for c in ctxs]
    states = [s for s, _ in inits]
    outs = [o for _, o in inits]
    worst = 0.0
    top = np.zeros(steps + 1)
    for t in range(steps + 1):
        for out in outs:
            for m in out:
                lam = float(np.linalg.eigvalsh(m.gaussian.info)[-1])
                worst = max(worst, lam / growth.bound(m.step))
                top[m.step] = max(top[m.step], lam)
        if t == steps:
            break
        z = meas.generate_step(sc, seed, t)
        inboxes = route(outs, sc.n)
        new = [alg.step(c, states[i], inboxes[i], meas.for_agent(sc, z, i, t)) for i, c in enumerate(ctxs)]
        states = [s for s, _ in new]
        outs = [o for _, o in new]
    return worst, top


def plausibility(ns: argparse.Namespace, log: Callable[[str], None]) -> dict[str, Any]:
    rows = []
    for graph in BENCHMARK_GRAPHS:
        for b in ns.noises:
            sc = make_scenario(graph, 8, noise=b)
            for alg in ALGS:
                worst = max(genuine_ratios(sc, alg, ns.steps, seed)[0] for seed in range(ns.seeds))
                rows.append({"graph": graph, "noise": b, "algorithm": alg, "max_ratio": worst})
        log(f"plausibility {graph}")
    sc = make_scenario("ring", 8, noise=1.0)
    long_worst, top = genuine_ratios(sc, "marginal", ns.long_steps, 0)
    growth = growth_of(sc)
    factors = {t: growth.bound(t) / top[t] for t in (0, 10, 100, 1000, ns.long_steps) if t <= ns.long_steps}
    return {"rows": rows, "long": {"steps": ns.long_steps, "max_ratio": long_worst},
            "forge_factor": factors, "growth": {"prior": growth.prior, "per_step": growth.per_step}}


# ---- ROS parts (subprocesses of the installed executables) -----------------------------

def _rss_mb(pid: int) -> int:
    try:
        for line in Path(f"/proc/{pid}/status").read_text().splitlines():
            if line.startswith("VmRSS"):
                return int(line.split()[1]) // 1024
    except OSError:
        pass
    return -1


def _thread_cpu(pid: int) -> dict[str, float]:
    """CPU seconds (user + system) of each thread of ``pid``, summed by thread name (Fast DDS names its
    threads: ``dds.shm.<port>`` receives over shared memory, ``dds.udp.<port>`` over UDP, ...)."""
    out: dict[str, float] = {}
    tick = os.sysconf("SC_CLK_TCK")
    for task in Path(f"/proc/{pid}/task").glob("*"):
        try:
            stat = (task / "stat").read_text()
        except OSError:
            continue
        name = stat[stat.index("(") + 1 : stat.rindex(")")]
        fields = stat[stat.rindex(")") + 2 :].split()
        out[name] = out.get(name, 0.0) + (int(fields[11]) + int(fields[12])) / tick
    return out


#: the attacker: a publisher of its own on agent 2's topic to agent 3 (Fast DDS' defaults); it matches,
#: says "ready", sends its burst when told (a line on stdin), says "sent", and stays (repairing what its
#: reader lost) until stdin closes; the burst test runs it too
INJECTOR = """
import sys, numpy as np, rclpy
from dmsmd_ros.ros.interfaces import cdr, qos, topics, wire
ns, floats, burst = sys.argv[1], int(sys.argv[2]), int(sys.argv[3])
rclpy.init(); n = rclpy.create_node('injector')
pub = n.create_publisher(wire.Float64MultiArray, topics.marginal(ns, 2, 3), qos.data_profile(200))
while pub.get_subscription_count() == 0:
    rclpy.spin_once(n, timeout_sec=0.05)
print('ready', flush=True)
sys.stdin.readline()
raw = cdr.encode([('header', 7, 7)], np.zeros(floats))
for _ in range(burst):
    pub.publish(raw)
print('sent', flush=True)
sys.stdin.readline()
"""

#: the Fast DDS profile of each run: the package's default (nothing set), the user's own empty profile
#: (Fast DDS' and rmw_fastrtps' defaults: what the package did before it loaded its own), the opt-in one
PROFILES = ("package default (fastdds/default.xml)", "Fast DDS defaults", "bounded_memory.xml")


_RUNS = itertools.count()


def _profile_env(env: dict[str, str], profile: str, tmp: Path) -> dict[str, str]:
    from ..ros.conventions import dds_profile

    env = {k: v for k, v in env.items() if k not in (*dds_profile.PROFILE_VARIABLES, dds_profile.MARKER,
                                                     "RMW_FASTRTPS_USE_QOS_FROM_XML")}
    if profile == PROFILES[1]:
        empty = tmp / "empty_profile.xml"
        empty.write_text('<?xml version="1.0" encoding="UTF-8" ?>\n'
                         '<profiles xmlns="http://www.eprosima.com/XMLSchemas/fastRTPS_Profiles"/>\n')
        env["FASTRTPS_DEFAULT_PROFILES_FILE"] = str(empty)
    elif profile == PROFILES[2]:
        env["FASTRTPS_DEFAULT_PROFILES_FILE"] = str(PROFILE)
        env["RMW_FASTRTPS_USE_QOS_FROM_XML"] = "1"
    return env


class _Watch:
    """The latest status and estimate of every agent (a listener node in this process)."""

    def __init__(self, ns: str) -> None:
        from functools import partial

        import rclpy

        from ..ros.interfaces import qos, topics, wire

        self.context = rclpy.Context()
        rclpy.init(context=self.context)
        self.node = rclpy.create_node("robustness_watch", context=self.context)
        self.status: dict[int, dict[str, str]] = {}
        self.estimates: dict[int, tuple[np.ndarray, np.ndarray]] = {}
        for i in range(8):
            self.node.create_subscription(wire.DiagnosticArray, topics.status(ns, i),
                                          partial(lambda i, m: self.status.__setitem__(i, wire.decode_status(m)), i),
                                          qos.report_profile())
            self.node.create_subscription(wire.PoseWithCovarianceStamped, topics.estimate(ns, i),
                                          partial(lambda i, m: self.estimates.__setitem__(i, wire.decode_estimate(m)),
                                                  i), qos.report_profile())
        from rclpy.executors import SingleThreadedExecutor

        self.executor = SingleThreadedExecutor(context=self.context)
        self.executor.add_node(self.node)

    def spin(self, seconds: float) -> None:
        end = time.monotonic() + seconds
        while time.monotonic() < end:
            self.executor.spin_once(timeout_sec=0.05)

    def step(self, i: int) -> int:
        return int(self.status.get(i, {}).get("step", -1))

    def matched(self) -> bool:
        return all(s.get_publisher_count() > 0 for s in self.node.subscriptions)

    def finished(self) -> bool:
        return len(self.status) == 8 and all(s.get("finished") == "True" for s in self.status.values())

    def close(self) -> None:
        import rclpy

        self.executor.shutdown(timeout_sec=1.0)
        self.node.destroy_node()
        rclpy.try_shutdown(context=self.context)


def burst_run(ns: argparse.Namespace, profile: str, attacked: bool, tmp: Path,
              log: Callable[[str], None], extra_env: dict[str, str] | None = None, label: str = "") -> dict[str, Any]:
    """One 8-ring of processes (world + 8 agents, sync, ``--burst-steps`` steps) with ``profile``; with
    ``attacked``, the burst into agent 3 once it reached step ``--burst-at``: agent 3's steps and thread
    CPU in the 5 s after, its resident memory, the largest time between two of its steps seen from
    the burst on (agent 3's stall, as the watch sees it: 0.1 s resolution), every agent's timeouts and
    rejections, the finals. ``extra_env`` is added to the environment of the network's processes."""
    env = {**_profile_env(dict(os.environ), profile, tmp), **(extra_env or {})}
    env.setdefault("ROS_AUTOMATIC_DISCOVERY_RANGE", "LOCALHOST")
    scenario = tmp / "ring8.yaml"
    save_scenario(make_scenario("ring", 8, noise=1.0), scenario)
    topic_ns = f"/robust{os.getpid()}_{PROFILES.index(profile)}_{int(attacked)}_{next(_RUNS)}"
    common = ["--ros-args", "-p", f"scenario:={scenario}", "-r", f"__ns:={topic_ns}", "-p",
              f"steps:={ns.burst_steps}"]
    mod = [sys.executable, "-m"]
    watch = _Watch(topic_ns)
    procs = [subprocess.Popen([*mod, "dmsmd_ros.ros.localization.agent_node", *common, "-p", f"agent_id:={i}"],
                              env=env, stdout=subprocess.DEVNULL, stderr=subprocess.DEVNULL) for i in range(8)]
    target = procs[3].pid
    inj = None
    res: dict[str, Any] = {"profile": profile, "attacked": attacked, "label": label}
    try:
        if attacked:
            inj_env = _profile_env(env, PROFILES[1], tmp)
            inj = subprocess.Popen([sys.executable, "-c", INJECTOR, topic_ns, str(ns.floats), str(ns.burst)],
                                   env=inj_env, stdin=subprocess.PIPE, stdout=subprocess.PIPE,
                                   stderr=subprocess.DEVNULL, text=True)
            procs.append(inj)
        end = time.monotonic() + 120
        while not watch.matched() and time.monotonic() < end:
            watch.spin(0.1)
        if inj is not None and inj.stdout is not None:
            inj.stdout.readline()
        procs.append(subprocess.Popen([*mod, "dmsmd_ros.ros.localization.world_node", *common, "-p", "seed:=3"],
                                      env=env, stdout=subprocess.DEVNULL, stderr=subprocess.DEVNULL))
        started = None
        burst_at = cpu0 = None
        peak = 0
        last_step, gap = (-1, 0.0), 0.0
        end = time.monotonic() + 600
        while not watch.finished() and time.monotonic() < end:
            watch.spin(0.1)
            peak = max(peak, _rss_mb(target))
            now = time.monotonic()
            if watch.step(3) != last_step[0]:
                if last_step[0] >= ns.burst_at:
                    gap = max(gap, now - last_step[1])
                last_step = (watch.step(3), now)
            if started is None and watch.step(3) >= 1:
                started = (time.monotonic(), watch.step(3))
                res["rss_before_mb"] = _rss_mb(target)
            if inj is not None and burst_at is None and watch.step(3) >= ns.burst_at:
                burst_at, cpu0 = (time.monotonic(), watch.step(3)), _thread_cpu(target)
                inj.stdin.write("go\n")
                inj.stdin.flush()
            if burst_at is not None and "steps_in_5s" not in res and time.monotonic() - burst_at[0] >= 5.0:
                res["steps_in_5s"] = watch.step(3) - burst_at[1]
                cpu1 = _thread_cpu(target)
                res["thread_cpu_5s"] = {k: round(v - cpu0.get(k, 0.0), 2) for k, v in cpu1.items()
                                        if v - cpu0.get(k, 0.0) >= 0.01}
        done = time.monotonic()
        watch.spin(0.5)
        res["rss_peak_mb"] = peak
        res["largest_step_gap_s"] = round(gap, 2)
        res["rss_after_mb"] = _rss_mb(target)
        res["finished"] = watch.finished()
        if started is not None:
            res["steps_per_second"] = (ns.burst_steps - started[1]) / (done - started[0])
        res["status"] = {i: {k: v for k, v in s.items() if k == "timeouts" or k.startswith("rejected.")}
                         for i, s in sorted(watch.status.items())}
        res["finals"] = {i: (mu.tolist(), cov.tolist()) for i, (mu, cov) in sorted(watch.estimates.items())}
    finally:
        if inj is not None and inj.poll() is None and inj.stdin is not None:
            inj.stdin.close()
        for p in procs:
            if p.poll() is None:
                p.send_signal(signal.SIGINT)
        for p in procs:
            try:
                p.wait(timeout=20)
            except subprocess.TimeoutExpired:
                p.kill()
        watch.close()
    log(f"burst {profile}, attacked={attacked}: {res.get('steps_per_second', 0):.1f} steps/s, "
        f"peak {res['rss_peak_mb']} MB, {res['status']}")
    return res


def bursts(ns: argparse.Namespace, tmp: Path, log: Callable[[str], None]) -> dict[str, Any]:
    """The clean floor (package default, no burst), then the burst under each profile; each final
    compared with the clean run's (bit-identical or not, largest difference of a mean)."""
    clean = burst_run(ns, PROFILES[0], False, tmp, log)
    runs = [burst_run(ns, p, True, tmp, log) for p in PROFILES]
    _compare_finals(clean, runs)
    return {"clean": clean, "attacked": runs}


#: the bare process of the floor (no dmsmd_ros code: run by file path)
FLOOR_PROCESS = Path(__file__).resolve().parent / "burst_floor_process.py"

#: what each floor run varies: label -> (executor, environment added to the package default profile's)
FLOOR_VARIANTS: dict[str, tuple[str, dict[str, str]]] = {
    "SingleThreadedExecutor": ("single", {}),
    "MultiThreadedExecutor, a callback group per subscription": ("multi", {}),
    "the executables' malloc settings (as MALLOC_MMAP_MAX_=0 MALLOC_TRIM_THRESHOLD_=1 GiB MALLOC_TOP_PAD_=128 MiB)":
        ("single", {"MALLOC_MMAP_MAX_": "0", "MALLOC_TRIM_THRESHOLD_": str(1 << 30), "MALLOC_TOP_PAD_": str(1 << 27)}),
    "MALLOC_ARENA_MAX=1": ("single", {"MALLOC_ARENA_MAX": "1"}),
    "GLIBC_TUNABLES=glibc.malloc.hugetlb=1 (transparent huge pages)":
        ("single", {"GLIBC_TUNABLES": "glibc.malloc.hugetlb=1"}),
    "reader history PREALLOCATED (fixed payloads; RMW_FASTRTPS_USE_QOS_FROM_XML=1)":
        ("single", {"FASTRTPS_DEFAULT_PROFILES_FILE": "{tmp}/preallocated_reader.xml",
                    "RMW_FASTRTPS_USE_QOS_FROM_XML": "1"}),
}

#: a Fast DDS reader setting tried as a bound: fixed-size history payloads (Fast DDS' PREALLOCATED pool
#: hands out payloads of the type's size whatever the sample's), the writer as in the package's default
PREALLOCATED_READER_XML = """<?xml version="1.0" encoding="UTF-8" ?>
<profiles xmlns="http://www.eprosima.com/XMLSchemas/fastRTPS_Profiles">
  <data_reader profile_name="fixed_reader" is_default_profile="true">
    <historyMemoryPolicy>PREALLOCATED</historyMemoryPolicy>
  </data_reader>
  <data_writer profile_name="writer" is_default_profile="true">
    <times><heartbeatPeriod><sec>0</sec><nanosec>100000000</nanosec></heartbeatPeriod></times>
    <qos><publishMode><kind>SYNCHRONOUS</kind></publishMode></qos>
  </data_writer>
</profiles>
"""


def floor_run(ns: argparse.Namespace, label: str, tmp: Path, log: Callable[[str], None],
              profile: str = PROFILES[0]) -> dict[str, Any]:
    """The bare process (:mod:`.burst_floor_process`) under the burst of :func:`burst_run`, with the
    agents' QoS and ``profile``: each big sample's take (wall, CPU, page faults) and the genuine
    messages' largest delay; ``/usr/bin/time -v``'s counters of the whole process when it exists."""
    import json
    import shutil

    from ..ros.interfaces import topics

    executor, extra = FLOOR_VARIANTS[label]
    (tmp / "preallocated_reader.xml").write_text(PREALLOCATED_READER_XML)
    env = {**_profile_env(dict(os.environ), profile, tmp), **{k: v.format(tmp=tmp) for k, v in extra.items()}}
    env.setdefault("ROS_AUTOMATIC_DISCOVERY_RANGE", "LOCALHOST")
    topic_ns = f"/floor{os.getpid()}_{list(FLOOR_VARIANTS).index(label)}_{PROFILES.index(profile)}"
    cfg = {"topic": topics.marginal(topic_ns, 2, 3), "genuine_topic": f"{topic_ns}/genuine", "depth": 200,
           "hz": ns.floor_hz, "burst": ns.burst, "executor": executor, "wait": 30.0}
    timev = tmp / "time_v.txt"
    cmd = [sys.executable, str(FLOOR_PROCESS), json.dumps(cfg)]
    if shutil.which("time") or Path("/usr/bin/time").exists():
        cmd = ["/usr/bin/time", "-v", "-o", str(timev), *cmd]
    bare = subprocess.Popen(cmd, env=env, stdout=subprocess.PIPE, stderr=subprocess.DEVNULL, text=True)
    inj = subprocess.Popen([sys.executable, "-c", INJECTOR, topic_ns, str(ns.floats), str(ns.burst)],
                           env=_profile_env(env, PROFILES[1], tmp), stdin=subprocess.PIPE, stdout=subprocess.PIPE,
                           stderr=subprocess.DEVNULL, text=True)
    try:
        assert bare.stdout is not None and inj.stdout is not None and inj.stdin is not None
        _line_starting(bare.stdout, "ready")
        inj.stdout.readline()
        time.sleep(5.0)  # genuine traffic before the burst
        inj.stdin.write("go\n")
        inj.stdin.flush()
        out = _line_starting(bare.stdout, "{")
        try:
            bare.wait(timeout=60)
        except subprocess.TimeoutExpired:  # the result is out; a teardown that hangs is not measured
            bare.kill()
    finally:
        if inj.stdin is not None:
            inj.stdin.close()
        for p in (inj, bare):
            try:
                p.wait(timeout=20)
            except subprocess.TimeoutExpired:
                p.kill()
    res: dict[str, Any] = {"variant": label, "profile": profile,
                           **json.loads(out or '{"sizes": [], "takes": [], "rss_peak_mb": -1}')}
    res.setdefault("genuine_during", {"messages": 0, "lost": 0, "largest_delay_s": None,
                                      "largest_publish_lateness_s": None})
    if timev.exists():
        keys = ("Maximum resident set size (kbytes)", "Minor (reclaiming a frame) page faults",
                "Major (requiring I/O) page faults", "Voluntary context switches", "Involuntary context switches",
                "User time (seconds)", "System time (seconds)")
        res["time_v"] = {k: line.split(": ", 1)[1] for line in timev.read_text().splitlines()
                         for k in keys if line.strip().startswith(k)}
    walls = [t["wall_s"] for t in res["takes"]]
    log(f"floor {label}: {len(res['sizes'])} of {ns.burst} taken, take wall s {[round(w, 3) for w in walls]}, "
        f"genuine largest delay {res['genuine_during']['largest_delay_s']}")
    return res


def _line_starting(stream, prefix: str) -> str:
    """The first line of ``stream`` that starts with ``prefix`` ("" at its end): Fast DDS logs its
    errors on stdout too."""
    for line in stream:
        if line.startswith(prefix):
            return line
    return ""


def floors(ns: argparse.Namespace, tmp: Path, log: Callable[[str], None]) -> list[dict[str, Any]]:
    """The bare process under each of :data:`FLOOR_VARIANTS` (package default profile), then with the
    opt-in ``bounded_memory.xml``; with ``--floor-sizes``, the plain variant for each size too."""
    runs = [floor_run(ns, label, tmp, log) for label in FLOOR_VARIANTS]
    runs.append(floor_run(ns, "SingleThreadedExecutor", tmp, log, PROFILES[2]))
    for floats in ns.floor_sizes:
        sized = argparse.Namespace(**{**vars(ns), "floats": floats})
        r = floor_run(sized, "SingleThreadedExecutor", tmp, log)
        r["floats"] = floats
        runs.append(r)
    return runs


#: glibc's own malloc defaults, set as a user's own (so the executables' allocator settings are not applied)
GLIBC_DEFAULTS = {"MALLOC_MMAP_MAX_": "65536"}


def floor_rings(ns: argparse.Namespace, tmp: Path, log: Callable[[str], None]) -> list[dict[str, Any]]:
    """The agents in the floor's run: the 8-ring without the burst and with it, under the package's
    defaults (profile and the executables' malloc settings) and under glibc's malloc defaults, the
    attacked runs ``--floor-repeats`` times, interleaved; finals against the first run without it."""
    runs = [burst_run(ns, PROFILES[0], False, tmp, log, label="no burst, package defaults"),
            burst_run(ns, PROFILES[0], False, tmp, log, GLIBC_DEFAULTS, label="no burst, glibc's malloc defaults")]
    for _ in range(ns.floor_repeats):
        runs.append(burst_run(ns, PROFILES[0], True, tmp, log, label="burst, package defaults"))
        runs.append(burst_run(ns, PROFILES[0], True, tmp, log, GLIBC_DEFAULTS,
                              label="burst, glibc's malloc defaults"))
    _compare_finals(runs[0], runs[1:])
    return runs


def _compare_finals(clean: dict[str, Any], runs: list[dict[str, Any]]) -> None:
    for r in runs:
        same, diff = 0, 0.0
        for i, (mu, cov) in clean["finals"].items():
            got = r["finals"].get(i)
            if got is None:
                diff = float("inf")
                continue
            same += int(got == (mu, cov))
            diff = max(diff, float(np.max(np.abs(np.array(got[0]) - np.array(mu)))))
        r["identical_finals"], r["max_difference_m"] = same, diff
    for r in (clean, *runs):
        r.pop("finals", None)


def driver_speed(repeats: int, tmp: Path, log: Callable[[str], None]) -> dict[str, list[float]]:
    """Steps/s of the single-process driver (8-ring, 1500 steps) under each profile, interleaved."""
    out: dict[str, list[float]] = {p: [] for p in PROFILES}
    for _ in range(repeats):
        for label in out:
            env = _profile_env(dict(os.environ), label, tmp)
            code = ("from dmsmd_ros.core.scenario import make_scenario\n"
                    "from dmsmd_ros.ros.localization.driver import run_simulation\n"
                    "r = run_simulation(make_scenario('ring', 8), 'marginal', 1500, 0)\n"
                    "print(r.steps_per_second)")
            res = subprocess.run([sys.executable, "-c", code], env=env, capture_output=True, text=True, timeout=600)
            out[label].append(float(res.stdout.strip().splitlines()[-1]))
        log(f"driver speed {out}")
    return out


def run(ns: argparse.Namespace, out: Path, prov: dict[str, Any], log: Callable[[str], None]) -> list[Path]:
    import tempfile

    from . import output
    from .provenance import finish

    started = time.perf_counter()
    data: dict[str, Any] = {"config": {k: v for k, v in vars(ns).items() if k not in ("out", "quiet")}}
    if ns.floor:
        with tempfile.TemporaryDirectory() as tmp:
            data["floor"] = floors(ns, Path(tmp), log)
            data["rings"] = floor_rings(ns, Path(tmp), log)
        prov = finish(prov, time.perf_counter() - started)
        return [output.write_json(out / "robustness_floor.json", prov, data),
                output.write_markdown(out / "robustness_floor.md", "A burst of oversized messages: where the time "
                                      "goes, the floor, the allocator", prov, _floor_body(data))]
    data["plausibility"] = plausibility(ns, log)
    if not ns.no_ros:
        with tempfile.TemporaryDirectory() as tmp:
            data["bursts"] = bursts(ns, Path(tmp), log)
            data["driver_speed"] = driver_speed(ns.speed_repeats, Path(tmp), log)
    prov = finish(prov, time.perf_counter() - started)
    files = [output.write_json(out / "robustness.json", prov, data)]
    files.append(output.write_markdown(out / "robustness.md", "Hostile input: plausibility bound and oversized "
                                       "messages", prov, _body(data)))
    return files


def _body(data: dict[str, Any]) -> str:
    from .output import num, table

    p = data["plausibility"]
    by_alg: dict[str, float] = {}
    for r in p["rows"]:
        by_alg[r["algorithm"]] = max(by_alg.get(r["algorithm"], 0.0), r["max_ratio"])
    cfg = data["config"]
    lines = [
        "## Plausibility bound on genuine traffic",
        "",
        "An agent rejects a received information matrix whose largest eigenvalue exceeds "
        f"`2 (prior + per_step (t + 1))` (8-ring, b = 1: prior {num(p['growth']['prior'])}, per step "
        f"{num(p['growth']['per_step'])}). Largest genuine ratio λmax / bound over every message of the six "
        f"8-agent graphs × noise {cfg['noises']} × {cfg['seeds']} seeds × {cfg['steps']} steps (it must stay below 1):",
        "",
        table(["algorithm", "largest genuine ratio"], [[a, num(v)] for a, v in by_alg.items()]),
        "",
        f"DMSMD on the 8-ring for {p['long']['steps']:,} steps: largest ratio {num(p['long']['max_ratio'])}.",
        "",
        "What it catches: a forged message (well formed, for a step the agent has not reached) is rejected "
        "when its information exceeds the genuine information of that step by this factor "
        "(8-ring, DMSMD, b = 1); below it, the forgery is the admitted gap of the trust model:",
        "",
        table(["step", "factor"], [[f"{int(t):,}", num(f)] for t, f in p["forge_factor"].items()]),
    ]
    if "bursts" in data:
        b = data["bursts"]
        c = b["clean"]
        mb = cfg["floats"] * 8 / 1e6
        lines += ["", "## A burst of oversized messages", "",
                  f"An 8-ring of processes (world + one process per agent, sync, {cfg['burst_steps']:,} steps, "
                  f"`timeout` 2 s): when agent 3 reaches step {cfg['burst_at']}, a publisher of its own on "
                  f"`agent_2/to_3` sends {cfg['burst']} messages of {cfg['floats']:,} floats ({mb:.0f} MB) each. "
                  "Each run with one Fast DDS profile for the network (the attacker keeps Fast DDS' defaults); "
                  "finals compared with the run without the burst (bit for bit; largest difference of a mean).",
                  "",
                  f"The floor, the run without the burst (package default): agent 3 at "
                  f"{c.get('steps_per_second', 0):.1f} steps/s, resident memory {c.get('rss_before_mb', -1)} MB "
                  f"at the start, peak {c['rss_peak_mb']} MB; timeouts "
                  f"{sum(int(s.get('timeouts', 0)) for s in c['status'].values())}.", "",
                  table(["profile", "agent 3 steps/s (whole run)", "agent 3 steps in the 5 s after the burst",
                         "timeouts per agent", "agent 3 rejected", "identical finals", "largest difference (m)",
                         "agent 3 memory before / peak / after (MB)"],
                        [[r["profile"], f"{r.get('steps_per_second', 0):.1f}", str(r.get("steps_in_5s", "—")),
                          ", ".join(str(int(s.get("timeouts", 0))) for s in r["status"].values()),
                          ", ".join(f"{k.split('.', 1)[1]} {v}" for k, v in r["status"].get(3, {}).items()
                                    if k.startswith("rejected.")) or "—",
                          f"{r['identical_finals']} of 8", num(r["max_difference_m"]),
                          f"{r.get('rss_before_mb', -1)} / {r['rss_peak_mb']} / {r['rss_after_mb']}"]
                         for r in b["attacked"]]),
                  "",
                  "Where the time of agent 3 went in the 5 s after the burst (CPU seconds by thread; `python` is the "
                  "main thread, which runs the executor and takes each message into Python, `dds.shm.*` Fast DDS' "
                  "shared-memory receiver, which reassembles the fragments):", "",
                  table(["profile", "CPU s by thread"],
                        [[r["profile"], ", ".join(f"{k} {v}" for k, v in sorted(r.get("thread_cpu_5s", {}).items(),
                                                                              key=lambda kv: -kv[1])[:5])]
                         for r in b["attacked"]])]
        sp = data["driver_speed"]
        lines += ["", "The profiles' cost, single-process driver, 8-ring, 1500 steps (steps/s, each run):", "",
                  table(["profile", "steps/s", "median"], [[k, ", ".join(f"{x:.0f}" for x in v),
                                                          num(float(np.median(v)))] for k, v in sp.items()])]
    return "\n".join(lines)


def _floor_body(data: dict[str, Any]) -> str:
    from .output import num, table

    cfg = data["config"]
    mb = cfg["floats"] * 8 / 1e6

    def med(xs: list[float]) -> str:
        return num(float(np.median(xs))) if xs else "—"

    rows = []
    for r in data["floor"]:
        t = r["takes"]
        size = r.get("floats", cfg["floats"]) * 8 / 1e6
        g = r["genuine_during"]
        rows.append([r["variant"] + ("" if r["profile"] == PROFILES[0] else f" ({r['profile']})"), f"{size:.0f}",
                     f"{len(r['sizes'])} of {cfg['burst']}", med([x["wall_s"] for x in t]),
                     num(max((x["wall_s"] for x in t), default=float("nan"))), med([x["cpu_s"] for x in t]),
                     med([x["minflt"] for x in t]), num(g["largest_delay_s"] or float("nan")),
                     num(g["largest_publish_lateness_s"] or float("nan")), f"{g['lost']} of {g['messages']}",
                     str(r["rss_peak_mb"]), r.get("time_v", {}).get("Minor (reclaiming a frame) page faults", "—")])
    lines = ["## The floor: a bare rclpy process", "",
             f"One process with no dmsmd_ros code (`dmsmd_ros/bench/burst_floor_process.py`): a raw subscription on "
             f"the attacked topic with the agents' QoS, and a genuine publisher -> subscriber pair of small messages "
             f"at {num(cfg['floor_hz'])} Hz (publisher in its own thread), the package's default profile. A publisher "
             f"of its own sends {cfg['burst']} messages of {mb:.0f} MB on the attacked topic. *Take*: the executor's "
             "`_take_subscription` of each big sample (`rcl_take_serialized_message` and the copy into a Python "
             "`bytes`, GIL held), wall and the thread's CPU and minor page faults; *genuine delay*: a genuine "
             "message's arrival minus the time it was due, from 1 s before the first take to 1 s after the last "
             "(*publisher lateness*: how late its thread got to `publish`, i.e. waited for the GIL); *lost*: never "
             "arrived (the writer's history of 200 overwritten).", "",
             table(["variant", "MB", "taken", "take median (s)", "take max (s)", "take CPU median (s)",
                    "page faults per take", "genuine largest delay (s)", "publisher lateness (s)", "genuine lost",
                    "peak RSS (MB)", "page faults (process)"], rows)]
    lines += ["", "## The agents in the same run", "",
              f"An 8-ring of processes ({cfg['burst_steps']:,} steps, `timeout` 2 s), the burst into agent 3 at its "
              f"step {cfg['burst_at']}, as in `robustness.md`. *Largest gap*: the longest time between two of agent "
              "3's steps from the burst on, as a listener sees its status (0.1 s resolution).", "",
              table(["run", "agent 3 steps/s", "agent 3 steps in the 5 s after", "largest gap (s)",
                     "timeouts per agent", "identical finals", "largest difference (m)",
                     "agent 3 memory before / peak / after (MB)",
                     "agent 3 CPU s by thread (5 s after)"],
                    [[r["label"], f"{r.get('steps_per_second', 0):.1f}", str(r.get("steps_in_5s", "—")),
                      num(r["largest_step_gap_s"]),
                      ", ".join(str(int(s.get("timeouts", 0))) for s in r["status"].values()),
                      f"{r['identical_finals']} of 8" if "identical_finals" in r else "—",
                      num(r["max_difference_m"]) if "max_difference_m" in r else "—",
                      f"{r.get('rss_before_mb', -1)} / {r['rss_peak_mb']} / {r['rss_after_mb']}",
                      ", ".join(f"{k} {v}" for k, v in sorted(r.get("thread_cpu_5s", {}).items(),
                                                            key=lambda kv: -kv[1])[:3]) or "—"]
                     for r in data["rings"]])]
    return "\n".join(lines)
