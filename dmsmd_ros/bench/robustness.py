"""Hostile input: the plausibility bound on genuine traffic, and what oversized messages still cost.

1. *Plausibility* (core, no ROS): every message every algorithm sends on the 8-agent graphs
   (four noise levels, three seeds, T steps) and on one long ring run, against the bound a
   receiving agent applies (:class:`dmsmd_ros.ros.interfaces.wire.InformationGrowth`): the largest
   ratio of a genuine message's largest information eigenvalue to the bound (it must stay
   below 1: the check never fires on genuine traffic), and how far above the genuine
   information a forged message must be to be rejected, by step.
2. *Oversized messages* (ROS, one process per agent): a burst of messages of ``--floats``
   floats into agent 3 of an 8-ring, with rmw_fastrtps' default memory policy and with the
   package's opt-in profile ``fastdds/bounded_memory.xml``: agent 3's resident memory
   before, at its peak and after, its rejections and timeouts.
3. The profile's cost: steps/s of the single-process driver on the 8-ring with and without it.
"""

from __future__ import annotations

import argparse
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
    p.add_argument("--speed-repeats", type=int, default=3)
    p.add_argument("--no-ros", action="store_true", help="only the plausibility part")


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


_INJECTOR = """
import sys, time, numpy as np, rclpy
from dmsmd_ros.ros.interfaces import qos, topics, wire, cdr
ns, floats, burst = sys.argv[1], int(sys.argv[2]), int(sys.argv[3])
rclpy.init(); n = rclpy.create_node('injector')
pub = n.create_publisher(wire.Float64MultiArray, topics.marginal(ns, 2, 3), qos.data_profile(200))
last = {}
n.create_subscription(wire.DiagnosticArray, topics.status(ns, 3), lambda m: last.update(wire.decode_status(m)),
                      qos.report_profile())
raw = cdr.encode([('header', 7, 7)], np.zeros(floats))
t = time.monotonic()
while pub.get_subscription_count() == 0 and time.monotonic() - t < 10:
    rclpy.spin_once(n, timeout_sec=0.05)
for _ in range(burst):
    pub.publish(raw)
    rclpy.spin_once(n, timeout_sec=0.01)
t = time.monotonic()
while time.monotonic() - t < 8:
    rclpy.spin_once(n, timeout_sec=0.1)
keep = ('timeouts', 'step', 'catch_ups')
print({k: v for k, v in last.items() if k.startswith('rejected.') or k in keep}, flush=True)
"""


def oversized(ns: argparse.Namespace, profile: bool, tmp: Path, log: Callable[[str], None]) -> dict[str, Any]:
    from ..ros.interfaces.topics import DEFAULT_NAMESPACE  # noqa: F401 - the ROS layer must import (wheels present)

    env = dict(os.environ)
    env.setdefault("ROS_AUTOMATIC_DISCOVERY_RANGE", "LOCALHOST")
    if profile:
        env["FASTRTPS_DEFAULT_PROFILES_FILE"] = str(PROFILE)
        env["RMW_FASTRTPS_USE_QOS_FROM_XML"] = "1"
    scenario = tmp / "ring8.yaml"
    save_scenario(make_scenario("ring", 8), scenario)
    topic_ns = f"/robust{os.getpid()}_{int(profile)}"
    common = ["--ros-args", "-p", f"scenario:={scenario}", "-r", f"__ns:={topic_ns}", "-p", "steps:=100000"]
    mod = [sys.executable, "-m"]
    procs = [subprocess.Popen([*mod, "dmsmd_ros.ros.localization.world_node", *common], env=env,
                              stdout=subprocess.DEVNULL, stderr=subprocess.DEVNULL)]
    for i in range(8):
        procs.append(subprocess.Popen([*mod, "dmsmd_ros.ros.localization.agent_node", *common, "-p", f"agent_id:={i}"],
                                      env=env, stdout=subprocess.DEVNULL, stderr=subprocess.DEVNULL))
    target = procs[4]
    try:
        time.sleep(6.0)
        before = _rss_mb(target.pid)
        inj = subprocess.Popen([sys.executable, "-c", _INJECTOR, topic_ns, str(ns.floats), str(ns.burst)], env=env,
                               stdout=subprocess.PIPE, stderr=subprocess.DEVNULL, text=True)
        peak = before
        while inj.poll() is None:
            time.sleep(0.2)
            peak = max(peak, _rss_mb(target.pid))
        status = inj.stdout.read().strip() if inj.stdout else ""
        after = _rss_mb(target.pid)
    finally:
        for p in procs:
            p.send_signal(signal.SIGINT)
        for p in procs:
            try:
                p.wait(timeout=20)
            except subprocess.TimeoutExpired:
                p.kill()
    log(f"oversized, profile={profile}: {before} -> {peak} -> {after} MB, {status}")
    return {"profile": profile, "rss_before_mb": before, "rss_peak_mb": peak, "rss_after_mb": after,
            "agent3_status": status}


def driver_speed(repeats: int, log: Callable[[str], None]) -> dict[str, list[float]]:
    out: dict[str, list[float]] = {"default": [], "bounded_memory": []}
    for _ in range(repeats):
        for label in out:
            env = dict(os.environ)
            if label == "bounded_memory":
                env["FASTRTPS_DEFAULT_PROFILES_FILE"] = str(PROFILE)
                env["RMW_FASTRTPS_USE_QOS_FROM_XML"] = "1"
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
    data["plausibility"] = plausibility(ns, log)
    if not ns.no_ros:
        with tempfile.TemporaryDirectory() as tmp:
            data["oversized"] = [oversized(ns, p, Path(tmp), log) for p in (False, True)]
        data["driver_speed"] = driver_speed(ns.speed_repeats, log)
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
    if "oversized" in data:
        lines += ["", "## Oversized messages", "",
                  f"A burst of {cfg['burst']} messages of {cfg['floats']:,} floats ({cfg['floats'] * 8 / 1e6:.0f} MB) "
                  "on `agent_2/to_3`, one process per agent (8-ring): every message the agent receives is rejected "
                  "unread by its size (`rejected.oversized`). What DDS itself costs, agent 3's resident memory:", "",
                  table(["Fast DDS memory policy", "before (MB)", "peak (MB)", "after (MB)", "agent 3 status"],
                        [["bounded_memory.xml (DYNAMIC)" if r["profile"] else "rmw default (PREALLOCATED_WITH_REALLOC)",
                          num(r["rss_before_mb"]), num(r["rss_peak_mb"]), num(r["rss_after_mb"]),
                          f"`{r['agent3_status']}`"] for r in data["oversized"]]),
                  "",
                  "Where the status has no `rejected.oversized`, Fast DDS did not deliver the messages to the agent "
                  "at all (the agent's status shows nothing of them); its memory still peaked while DDS received "
                  "them."]
        sp = data["driver_speed"]
        lines += ["", "The profile's cost, single-process driver, 8-ring, 1500 steps (steps/s, each run):", "",
                  table(["profile", "steps/s", "median"], [[k, ", ".join(f"{x:.0f}" for x in v),
                                                          num(float(np.median(v)))] for k, v in sp.items()])]
    return "\n".join(lines)
