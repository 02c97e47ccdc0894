"""Steps/s of the single-process ROS driver, synchronous mode, against its floors measured in the same run.

Cases (default): the paper's 8-agent ring for 500 steps, and random geometric graphs
(mean degree ≈ 6) with 50 and 200 agents.  Each case runs, in interleaved repeats, each run a
fresh process:

* *package* — :func:`dmsmd_ros.ros.localization.driver.run_simulation` (``mode="sync"``; steps/s after
  start-up as the driver reports it);
* *lean transport* — :mod:`dmsmd_ros.bench.lean_transport`: the same graph, message type and sizes,
  executor and QoS, nodes that only receive and republish (the floor of the messaging);
* *lean transport + world* — the same with one measurement message of the package's size per
  agent and round from a world node (the floor of all the package's data traffic);
* *core step functions* — the batch simulator's per-agent path on the same scenario and seed
  (the step functions the nodes call, without ROS, no estimates recorded);
* *minimal node* — the lean transport whose nodes also decode and validate every message as the
  agents do, run the step functions and encode what they send, with the world's real
  measurements (``run_lean(compute=True)``): the floor of any validating node in this process,
  with the caches a working process has; no lateness, timeouts, catch-up or status;
* optionally the package with MCAP recording (from the publishers' tap, and over DDS).

Reported: median and best steps/s, and the per-repeat ratios package / lean transport,
package / (lean transport + step functions) — the floor rate ``1 / (1/lean + 1/core)`` when the
two costs add — and package / minimal node.  The load average is recorded at every run.
``--profile`` adds a cProfile of one package run per case, top entries by own time, written beside the figures
(``ros_profile_<graph><n>.txt``).  Each run uses its own topic namespace, so other ROS processes
on the host cannot mix in.  The final estimates of the ROS run are compared with the core's (sync
mode must reproduce them).  rclpy is imported only when this subcommand runs.
"""

from __future__ import annotations

import argparse
import multiprocessing as mp
import os
import tempfile
import time
import traceback
from collections.abc import Callable
from pathlib import Path
from typing import Any

import numpy as np

from ..core.gaussian import marginal_moments
from ..core.scenario import make_scenario
from ..core.simulation import simulate
from .provenance import load_average
from .timing import interleaved, median, paired_ratios

CASES = ("ring:8:500", "geometric:50:200", "geometric:200:100")
TARGETS = {8: 500.0, 200: 15.0}  # steps/s of the package: the targets
#: the package's steps/s over the lean transport's that the speed work aims at, on every case
LEAN_RATIO_TARGET = 0.5
STARTUP_TARGET = 2.5  # s, 200 agents
PROFILE_CASES = ("ring:8:500", "geometric:200:100")
PROFILE_TOP = 45


def add_arguments(p: argparse.ArgumentParser) -> None:
    p.add_argument("--cases", nargs="+", default=list(CASES), help="graph:agents:steps (default %(default)s)")
    p.add_argument("--algorithm", default="marginal", choices=("marginal", "full", "gabp", "gabp_online", "cbp"))
    p.add_argument("--repeats", type=int, default=3)
    p.add_argument("--seed", type=int, default=0)
    p.add_argument("--noise", type=float, default=1.0)
    p.add_argument("--mean-degree", type=float, default=6.0)
    p.add_argument("--executor", choices=("events", "single"), default=None,
                   help="DMSMD_EXECUTOR for the driver (default: the driver's own choice, EventsExecutor)")
    p.add_argument("--no-record", action="store_true", help="skip the recording variants")
    p.add_argument("--profile", nargs="*", default=None, metavar="CASE",
                   help="also profile one package run (cProfile, top entries by own time) of each CASE "
                        f"(no CASE: {' '.join(PROFILE_CASES)}); written to ros_profile_<graph><n>.txt")
    p.add_argument("--mapping-cases", nargs="*", default=None, metavar="FILE:STEPS",
                   help="mapping cases, mapping scenario and steps (default scenarios/office7.yaml:500; "
                        "none: --mapping-cases with no value)")
    p.add_argument("--run-timeout", type=float, default=None,
                   help="seconds after which one run (its own process) is killed and counted as failed "
                        "(default 60 + agents x steps / 100)")


def recorder_status() -> tuple[Any, str]:
    """``(recorder_factory_for, "")`` if the recorder module can be used, else ``(None, reason)``."""
    try:
        from ..ros.recording.driver_recording import recorder_factory_for
    except ImportError as exc:
        return None, f"dmsmd_ros.ros.recording is not available ({exc})"
    return recorder_factory_for, ""


def parse_case(spec: str) -> tuple[str, int, int]:
    graph, n, steps = spec.split(":")
    return graph, int(n), int(steps)


def _child(kind: str, spec: str, cfg: dict[str, Any], conn: Any) -> None:
    """One run in a fresh process: ``kind`` is ``core`` (the step functions), ``lean`` / ``lean+world`` (the
    lean transport), ``minimal`` (the minimal node), ``ros``, ``ros+rec`` (recording from the publishers' tap,
    the driver's default), ``ros+rec-dds`` (recording over DDS subscriptions, as the ``recorder`` executable does) or
    ``ros-profile`` (a package run under cProfile); sends a dict back."""
    try:
        os.environ.setdefault("ROS_AUTOMATIC_DISCOVERY_RANGE", "LOCALHOST")
        if cfg.get("executor"):
            os.environ["DMSMD_EXECUTOR"] = cfg["executor"]
        load = load_average()
        graph, n, steps = parse_case(spec)
        sc = make_scenario(graph, n, noise=cfg["noise"], seed=cfg["seed"], mean_degree=cfg["mean_degree"])
        if kind == "core":
            r = simulate(sc, cfg["algorithm"], steps, cfg["seed"], path="agents", record="none")
            final = np.array([marginal_moments(g, i)[0] for i, g in enumerate(r.final)])
            conn.send({"steps_per_second": steps / r.wall_time, "final": final.tolist(), "load_average": load})
            return
        if kind.startswith("lean") or kind == "minimal":
            from .lean_transport import run_lean

            compute = kind == "minimal"  # steps + 1 rounds: the estimates after `steps` steps, as the core's
            lr = run_lean(sc, steps + 1 if compute else steps, namespace=cfg["namespace"],
                          measurements=kind == "lean+world", algorithm=cfg["algorithm"], compute=compute,
                          seed=cfg["seed"])
            out = {"steps_per_second": lr.rounds_per_second, "startup_seconds": lr.startup_seconds,
                   "bytes_per_agent_step": lr.bytes_per_agent_round, "messages": lr.messages, "load_average": load}
            if compute:
                out.update(rejected=lr.rejected, final=lr.final_means.tolist())
            conn.send(out)
            return
        from ..ros.localization.driver import run_simulation

        if kind == "ros-profile":
            import cProfile
            import io
            import pstats

            prof = cProfile.Profile()
            prof.enable()
            res = run_simulation(sc, cfg["algorithm"], steps, cfg["seed"], mode="sync", namespace=cfg["namespace"])
            prof.disable()
            text = io.StringIO()
            stats = pstats.Stats(prof, stream=text)
            stats.sort_stats("tottime").print_stats(PROFILE_TOP)
            conn.send({"steps_per_second": res.steps_per_second, "startup_seconds": res.startup_seconds,
                       "profile": text.getvalue(), "load_average": load, "load_average_end": load_average()})
            return
        factory = None
        path = Path(cfg["tmp"]) / f"run_{os.getpid()}.mcap"
        if kind.startswith("ros+rec"):
            from ..ros.recording.driver_recording import recorder_factory_for

            factory = recorder_factory_for(path, cfg["namespace"], use_tap=kind == "ros+rec")
        res = run_simulation(sc, cfg["algorithm"], steps, cfg["seed"], mode="sync", namespace=cfg["namespace"],
                             recorder_factory=factory)
        size = path.stat().st_size if path.exists() else None
        if path.exists():
            path.unlink()
        rec_error = getattr(factory, "error", None) if factory is not None else None
        if rec_error:  # a recording that stopped early did less work: its speed is not a figure
            conn.send({"error": f"the recording failed: {rec_error}", "steps_per_second": float("nan"),
                       "recording_bytes": size})
            return
        conn.send({"steps_per_second": res.steps_per_second, "steps": res.steps, "startup_seconds": res.startup_seconds,
                   "bytes_per_agent_step": res.bytes_per_agent_step, "rejected": res.rejected,
                   "timeouts": res.timeouts, "recording_bytes": size, "interrupted": res.interrupted,
                   "final": res.own_means.tolist(), "load_average": load})
    except BaseException as exc:  # report it to the parent instead of dying silently
        conn.send({"error": f"{type(exc).__name__}: {exc}", "traceback": traceback.format_exc(limit=-4)})


def run_isolated(kind: str, spec: str, cfg: dict[str, Any], timeout: float) -> dict[str, Any]:
    """:func:`_child` in a spawned process; killed (by its pid) when it exceeds ``timeout``."""
    ctx = mp.get_context("spawn")
    parent, child = ctx.Pipe(duplex=False)
    p = ctx.Process(target=_child, args=(kind, spec, cfg, child), daemon=True)
    p.start()
    child.close()
    out: dict[str, Any] = {"error": f"no result within {timeout:g} s (the run was killed)"}
    if parent.poll(timeout):
        try:
            out = parent.recv()
        except EOFError:
            out = {"error": f"the run's process died (exit code {p.exitcode})"}
    p.join(5.0)
    if p.is_alive():
        p.kill()
        p.join()
    return out


def run_case(spec: str, ns: argparse.Namespace, recorder: bool, tmp: Path, log: Callable[[str], None]) -> dict:
    graph, n, steps = parse_case(spec)
    sc = make_scenario(graph, n, noise=ns.noise, seed=ns.seed, mean_degree=ns.mean_degree)
    cfg = {"algorithm": ns.algorithm, "noise": ns.noise, "seed": ns.seed, "mean_degree": ns.mean_degree,
           "tmp": str(tmp), "executor": ns.executor}
    runs: list[dict[str, Any]] = []
    core_final: list[np.ndarray] = []
    counter = [0]

    timeout = ns.run_timeout if ns.run_timeout is not None else 60.0 + n * steps / 100.0
    hung: set[str] = set()

    def variant(kind: str) -> Callable[[], float]:
        def call() -> float:
            if kind in hung:  # a run of this kind was killed already: do not wait for it again
                return float("nan")
            counter[0] += 1
            c = dict(cfg, namespace=f"/bench{os.getpid()}_{n}_{counter[0]}")
            r = run_isolated(kind, spec, c, timeout)
            if r.get("error", "").startswith("no result within"):
                hung.add(kind)
            r["kind"] = kind
            if "final" in r:
                final = np.array(r.pop("final"))
                if kind == "core":
                    core_final.append(final)
                else:
                    r["final_means"] = final
            runs.append(r)
            if "error" in r:
                log(f"{spec} {kind}: {r['error']}")
            return float(r.get("steps_per_second", float("nan")))
        return call

    variants = {"core step functions": variant("core"), "lean transport": variant("lean"),
                "lean transport + world": variant("lean+world"), "ROS": variant("ros")}
    if ns.algorithm == "marginal" and sc.pooling.rounds == 1:  # what the minimal node runs
        variants["minimal node"] = variant("minimal")
    if recorder:
        variants["ROS + recording"] = variant("ros+rec")
        variants["ROS + recording over DDS"] = variant("ros+rec-dds")
    log(f"{spec}: {ns.repeats} interleaved repeats of {', '.join(variants)}")
    res = interleaved(variants, ns.repeats)
    for r in runs:
        fm = r.pop("final_means", None)
        if fm is not None and core_final:
            r["max_abs_diff_to_core"] = float(np.max(np.abs(fm - core_final[0])))
    out: dict[str, Any] = {
        "case": spec, "graph": graph, "n": n, "edges": len(sc.edges), "steps": steps, "algorithm": ns.algorithm,
        "steps_per_second": {k: {"median": median(v), "best": max((x for x in v if x == x), default=float("nan")),
                                 "all": v} for k, v in res.items()},
        "ratio_ros_over_core": median(paired_ratios(res["ROS"], res["core step functions"])),
        "ratio_ros_over_lean": median(paired_ratios(res["ROS"], res["lean transport"])),
        "ratio_ros_over_lean_world": median(paired_ratios(res["ROS"], res["lean transport + world"])),
        "ratio_ros_over_lean_plus_core": median(paired_ratios(res["ROS"], [
            _added(a, b) for a, b in zip(res["lean transport"], res["core step functions"], strict=True)])),
        "ratio_ros_over_lean_world_plus_core": median(paired_ratios(res["ROS"], [
            _added(a, b) for a, b in zip(res["lean transport + world"], res["core step functions"], strict=True)])),
        "ratio_ros_over_minimal": (median(paired_ratios(res["ROS"], res["minimal node"]))
                                   if "minimal node" in res else float("nan")),
        "ratio_minimal_over_lean": (median(paired_ratios(res["minimal node"], res["lean transport"]))
                                    if "minimal node" in res else float("nan")),
        "load_averages": [r.get("load_average") for r in runs],
        "runs": runs,
        "failed_runs": sum(1 for r in runs if "error" in r),
        "target": TARGETS.get(n),
    }
    if "ROS + recording" in res:
        out["ratio_recording_over_ros"] = median(paired_ratios(res["ROS + recording"], res["ROS"]))
        out["ratio_dds_recording_over_ros"] = median(paired_ratios(res["ROS + recording over DDS"], res["ROS"]))
    return out


def _added(a: float, b: float) -> float:
    """The rate of two costs paid one after the other: ``1 / (1/a + 1/b)``."""
    return 1.0 / (1.0 / a + 1.0 / b) if a > 0 and b > 0 else float("nan")


def profile_case(spec: str, ns: argparse.Namespace, out: Path, log: Callable[[str], None]) -> tuple[Path | None, dict]:
    """One package run of ``spec`` under cProfile in its own process; the top entries by own time go to
    ``out/ros_profile_<graph><n>.txt``."""
    graph, n, steps = parse_case(spec)
    cfg = {"algorithm": ns.algorithm, "noise": ns.noise, "seed": ns.seed, "mean_degree": ns.mean_degree,
           "executor": ns.executor, "namespace": f"/benchprof{os.getpid()}_{n}"}
    log(f"{spec}: profiling one package run")
    r = run_isolated("ros-profile", spec, cfg, 120.0 + 2 * n * steps / 100.0)
    if "error" in r:
        log(f"{spec} profile: {r['error']}")
        return None, r
    path = out / f"ros_profile_{graph}{n}.txt"
    head = (f"cProfile of one package run: run_simulation({graph} n={n}, {ns.algorithm}, {steps} steps, sync), "
            f"seed {ns.seed}, noise {ns.noise:g}\n"
            f"command: python -m dmsmd_ros.bench ros --profile {spec}  (the profiled run alone)\n"
            f"steps/s under the profiler {r['steps_per_second']:.4g} (the profiler slows Python-heavy code more than "
            f"C); start-up {r['startup_seconds']:.3g} s; load average at start {r['load_average']}, at end "
            f"{r['load_average_end']}\n"
            "Own time (tottime) of rclpy's executor.spin_once covers the executor's C++ work: taking messages from "
            "DDS and dispatching callbacks; publish() is the C++ publish including the in-process DDS delivery.\n\n")
    path.write_text(head + r["profile"])
    return path, {k: v for k, v in r.items() if k != "profile"}


def run(ns: argparse.Namespace, out: Path, prov: dict[str, Any], log: Callable[[str], None]) -> list[Path]:
    from . import output
    from .provenance import finish

    os.environ.setdefault("ROS_AUTOMATIC_DISCOVERY_RANGE", "LOCALHOST")
    started = time.perf_counter()
    factory, why = (None, "--no-record given") if ns.no_record else recorder_status()
    if why:
        log(f"recording column skipped: {why}")
    with tempfile.TemporaryDirectory(prefix="dmsmd_bench_") as tmp:
        cases = [run_case(c, ns, factory is not None, Path(tmp), log) for c in ns.cases]
    from . import ros_mapping

    specs = ros_mapping.MAPPING_CASES if ns.mapping_cases is None else ns.mapping_cases
    mapping = [ros_mapping.run_case(spec, ns.repeats, log) for spec in specs]
    profiles: list[Path] = []
    profile_runs: dict[str, Any] = {}
    if ns.profile is not None:
        out.mkdir(parents=True, exist_ok=True)
        for spec in ns.profile or PROFILE_CASES:
            path, info = profile_case(spec, ns, out, log)
            profile_runs[spec] = info
            if path is not None:
                profiles.append(path)
    prov = finish(prov, time.perf_counter() - started)
    rows = [{"case": c["case"], "n": c["n"], "variant": k, "median": v["median"], "best": v["best"]}
            for c in cases for k, v in c["steps_per_second"].items()]
    data = {"config": {k: getattr(ns, k) for k in ("cases", "algorithm", "repeats", "seed", "noise", "mean_degree",
                                                    "executor", "run_timeout", "profile")},
            "profiles": profile_runs,
            "recording": "measured" if factory is not None else f"skipped: {why}",
            "environment": {"ROS_AUTOMATIC_DISCOVERY_RANGE": os.environ.get("ROS_AUTOMATIC_DISCOVERY_RANGE"),
                            "ROS_DOMAIN_ID": os.environ.get("ROS_DOMAIN_ID"),
                            "RMW_IMPLEMENTATION": os.environ.get("RMW_IMPLEMENTATION"),
                            "DMSMD_EXECUTOR": ns.executor or os.environ.get("DMSMD_EXECUTOR")},
            "cases": cases, "mapping_cases": mapping}
    return [
        output.write_json(out / "ros.json", prov, data),
        output.write_csv(out / "ros.csv", prov, rows, ("case", "n", "variant", "median", "best")),
        output.write_markdown(out / "ros.md", "ROS 2 single-process driver, synchronous mode", prov,
                              _body(cases, ns, factory is not None, why, [p.name for p in profiles])
                              + ("\n\n" + "\n".join(ros_mapping.body(mapping)) if mapping else "")),
        *profiles,
    ]


def _failures(cases: list[dict]) -> list[str]:
    fails = [f"- {c['case']}, {r['kind']}: {r['error']}" for c in cases for r in c["runs"] if "error" in r]
    return ["Failed runs (counted as NaN, left out of medians):", "", *fails, ""] if fails else []


def _target(target: float | None, value: float) -> str:
    if target is None:
        return "—"
    if value != value:
        return f"≥ {target:g}: not measured"
    return f"≥ {target:g}: {'met' if value >= target else 'NOT met'}"


def _where_time_goes(cases: list[dict]) -> list[str]:
    """Per agent-step wall time from the medians: the floors and what the package adds to them."""
    from .output import num

    lines = ["Where the time goes (µs per agent-step, from the medians above: 10^6 / (steps/s × n)). The lean "
             "transport is the floor of the messaging (rclpy publish, DDS, executor dispatch of the same messages), "
             "the world's measurement messages add to it (lean + world), the step functions are the core's share "
             "(measured alone, in a process doing nothing else); the rest is what the package's nodes add on top. "
             "The minimal node splits that rest: what any validating node pays (decoding and validating, encoding, "
             "and the same work costing more between messages than alone), and the package's own protocol:", ""]
    for c in cases:
        s, n = c["steps_per_second"], c["n"]
        ros, core = s["ROS"]["median"], s["core step functions"]["median"]
        lean, world = s["lean transport"]["median"], s["lean transport + world"]["median"]
        if not (ros > 0 and core > 0 and lean > 0 and world > 0):
            continue
        t_ros, t_core, t_lean, t_world = (1e6 / (x * n) for x in (ros, core, lean, world))
        line = (f"- {c['graph']} n={n}: package {num(t_ros)} = lean transport {num(t_lean)} + the world's messages "
                f"{num(t_world - t_lean)} + step functions {num(t_core)} + the nodes' own work "
                f"{num(t_ros - t_world - t_core)}")
        minimal = s.get("minimal node", {}).get("median", float("nan"))
        if minimal > ros:
            t_min = 1e6 / (minimal * n)
            line += (f", of which the minimal node's validating and encoding (and its world's real measurements), "
                     f"and everything costing more in a working process than alone, {num(t_min - t_world - t_core)}, "
                     f"and the package's protocol on top of the minimal node (sync bookkeeping, lateness, status, "
                     f"fault handling) {num(t_ros - t_min)}")
        elif minimal > 0:
            line += (f"; the minimal node was not faster than the package in this run ({num(minimal)} steps/s): "
                     "no split of that work")
        rec = s.get("ROS + recording", {}).get("median", float("nan"))
        dds = s.get("ROS + recording over DDS", {}).get("median", float("nan"))
        if rec > 0:
            line += f"; recording adds {num(1e6 / (rec * n) - t_ros)}"
        if dds > 0:
            line += f", recording over DDS subscriptions {num(1e6 / (dds * n) - t_ros)}"
        target = c.get("target")
        if target and _added(world, core) < target:
            line += (f". The target of {target:g} steps/s is above the floors added up in this run "
                     f"(lean + world + step functions: {num(_added(world, core))} steps/s)")
        elif target and minimal > 0 and minimal < target:
            line += (f". The target of {target:g} steps/s is above the minimal node's rate in this run "
                     f"({num(minimal)} steps/s)")
        lines.append(line + ".")
    lines += [""]
    return lines


def _targets(cases: list[dict]) -> list[str]:
    """Each target with its verdict and the floor this run measured for it: the steps/s the floors
    allow (lean transport + world + step functions, paid one after the other), the package / lean
    ratio those floors allow, and the lean transport's own start-up."""
    from .output import num

    lines = ["Targets (reported, never asserted; medians of this run), each with the floor this run measured for it:",
             ""]
    for c in cases:
        s = c["steps_per_second"]
        lean, world = s["lean transport"]["median"], s["lean transport + world"]["median"]
        floor = _added(world, s["core step functions"]["median"])
        minimal = s.get("minimal node", {}).get("median", float("nan"))
        if c.get("target"):
            reach = ("out of reach of the floors" if floor < c["target"] else "within the floors")
            line = (f"- {c['graph']} n={c['n']}: package {num(s['ROS']['median'])} steps/s, "
                    f"{_target(c['target'], s['ROS']['median'])}; the floors allow {num(floor)} steps/s ({reach})")
            if minimal > 0:
                line += (f"; the minimal node runs at {num(minimal)} steps/s "
                         f"({'out of reach' if minimal < c['target'] else 'within reach'} of the minimal node)")
            lines.append(line)
        ratio = c.get("ratio_ros_over_lean", float("nan"))
        verdict = "not measured" if ratio != ratio else ("met" if ratio >= LEAN_RATIO_TARGET else "NOT met")
        best = floor / lean if lean > 0 else float("nan")
        reach = "out of reach of the floors" if best < LEAN_RATIO_TARGET else "within the floors"
        line = (f"- {c['graph']} n={c['n']}: package / lean transport {num(ratio)} (≥ {LEAN_RATIO_TARGET:g}: "
                f"{verdict}); with nothing but the floors it would be {num(best)} ({reach})")
        m_ratio = c.get("ratio_minimal_over_lean", float("nan"))
        if m_ratio == m_ratio:
            line += (f"; the minimal node's is {num(m_ratio)} "
                     f"({'out of reach' if m_ratio < LEAN_RATIO_TARGET else 'within reach'} of the minimal node)")
        lines.append(line)
        if c["n"] == 200:
            ros_runs = [r for r in c["runs"] if r["kind"] == "ros" and "error" not in r]
            lean_runs = [r for r in c["runs"] if r["kind"] == "lean" and "error" not in r]
            st = median([r["startup_seconds"] for r in ros_runs])
            lean_st = median([r["startup_seconds"] for r in lean_runs])
            reach = "out of reach of the floor" if lean_st > STARTUP_TARGET else "within the floor"
            lines.append(f"- {c['graph']} n=200: start-up {num(st)} s (≤ {STARTUP_TARGET:g} s: "
                         f"{'not measured' if st != st else ('met' if st <= STARTUP_TARGET else 'NOT met')}); "
                         f"the lean transport's nodes take {num(lean_st)} s to start ({reach})")
    return [*lines, ""]


def _body(cases: list[dict], ns: argparse.Namespace, recorded: bool, why: str, profiles: list[str]) -> str:
    from .output import num, table

    def mb(v: dict | None) -> str:
        return f"{num(v['median'])} / {num(v['best'])}" if v else "skipped"

    rows, rec_rows = [], []
    for c in cases:
        s = c["steps_per_second"]
        ros_runs = [r for r in c["runs"] if r["kind"] == "ros" and "error" not in r]
        lean_runs = [r for r in c["runs"] if r["kind"] == "lean" and "error" not in r]
        startup = median([r["startup_seconds"] for r in ros_runs])
        lean_startup = median([r["startup_seconds"] for r in lean_runs])
        all_ros = [r for r in c["runs"] if r["kind"].startswith("ros") and "error" not in r]
        diff = max((r.get("max_abs_diff_to_core", float("nan")) for r in all_ros), default=float("nan"))
        minimal_runs = [r for r in c["runs"] if r["kind"] == "minimal" and "error" not in r]
        diff_min = max((r.get("max_abs_diff_to_core", float("nan")) for r in minimal_runs), default=float("nan"))
        rows.append([
            f"{c['graph']} n={c['n']} ({c['edges']} edges), {c['steps']} steps",
            mb(s["ROS"]), mb(s["lean transport"]), mb(s["lean transport + world"]), mb(s["core step functions"]),
            mb(s.get("minimal node")),
            num(c["ratio_ros_over_lean"]), num(c["ratio_ros_over_lean_plus_core"]),
            num(c["ratio_ros_over_lean_world_plus_core"]), num(c.get("ratio_ros_over_minimal", float("nan"))),
            f"{num(startup)} / {num(lean_startup)}",
            num(median([r["bytes_per_agent_step"] for r in ros_runs])),
            f"{num(diff)} / {num(diff_min)}",
            str(c["failed_runs"]),
            f"{sum(r.get('timeouts') or 0 for r in all_ros)} / {sum(r.get('rejected') or 0 for r in all_ros)}",
        ])
        if recorded:
            rec, dds = s.get("ROS + recording"), s.get("ROS + recording over DDS")
            rec_rows.append([f"{c['graph']} n={c['n']}", mb(s["ROS"]), mb(rec), mb(dds),
                             num(c.get("ratio_recording_over_ros")), num(c.get("ratio_dds_recording_over_ros"))])
    loads = [la for c in cases for la in c["load_averages"] if la]
    load_text = (f"{min(la[0] for la in loads):.2f}–{max(la[0] for la in loads):.2f}" if loads else "not recorded")
    lines = [
        f"Algorithm `{ns.algorithm}`, noise b = {ns.noise:g}, seed {ns.seed}, {ns.repeats} interleaved repeats per "
        f"case (every run a fresh process), executor "
        f"{ns.executor or os.environ.get('DMSMD_EXECUTOR') or 'the driver default (EventsExecutor)'}; 1-minute "
        f"load average at the start of the runs {load_text} on {os.cpu_count()} cores (per run in `ros.json`). "
        "Absolute figures vary with the load; the ratios are per repeat, between runs made back to back.",
        "",
        "- *package*: `run_simulation(..., mode='sync')`, the driver's steps/s after start-up (first agent step to "
        "the end); start-up (creating the nodes) apart.",
        "- *lean transport*: the same graph, message type and sizes, executor and QoS, nodes that only receive and "
        "republish (`dmsmd_ros/bench/lean_transport.py`): rounds/s, counted as the driver counts steps.",
        "- *lean + world*: the same plus one measurement message of the package's size per agent and round.",
        "- *core step functions*: the batch simulator's per-agent path (`simulate(path='agents', record='none')`), "
        "the functions the nodes call, without ROS.",
        "- *minimal node*: the lean transport + world whose nodes also decode and validate every message as the "
        "agents do, run the step functions, check the belief and encode what they send; the world sends the real "
        "measurements (`run_lean(compute=True)`). Nothing else: no lateness, timeouts, catch-up, status or "
        "estimates. Its final estimates are compared with the core's like the package's.",
        "- *package / (lean + core)*: the package over the rate of the two floors paid one after the other, "
        "`1 / (1/lean + 1/core)`; 1 would mean the nodes add nothing to transport and arithmetic.",
        "",
        table(["case", "package steps/s median / best", "lean transport", "lean + world", "core step functions",
               "minimal node", "package / lean", "package / (lean + core)", "package / (lean + world + core)",
               "package / minimal node", "start-up s package / lean", "bytes/agent/step",
               "max abs diff vs core, final means: package / minimal node",
               "failed runs", "timeouts / rejected (all runs)"], rows),
        "",
        *_targets(cases),
        *_where_time_goes(cases),
    ]
    if recorded:
        lines += [table(["case", "package", "+ recording (tap)", "+ recording over DDS", "recording / no recording",
                         "over DDS / no recording"], rec_rows), "",
                  "*+ recording (tap)* is the driver's recording (`simulate --record`): the recorder takes what "
                  "the world and the agents publish from a tap on their publishers (`dmsmd_ros/ros/recording/tap.py`). "
                  "*+ recording over DDS* records the same run through DDS subscriptions, as the `recorder` "
                  "executable records a multi-process run. Both make the agents compute and publish their "
                  "estimates, which they skip while nobody listens. The recording's target (≤ 20% slower) reads "
                  "*recording / no recording*.", ""]
    else:
        lines += [f"Recording: **skipped** — {why}.", ""]
    if profiles:
        lines += ["Profiles of one package run (cProfile, top entries by own time): "
                  + ", ".join(f"`{p}`" for p in profiles) + ".", ""]
    lines += [
        *_failures(cases),
        "Every run is a fresh process (spawned; killed after `--run-timeout` s — default 60 + agents × steps / 100 "
        "— and counted as failed, so a hung executor cannot stall the benchmark; after one such kill the remaining "
        "repeats of that variant are skipped). Sync mode reproduces the core exactly unless an agent hit its "
        "per-step timeout: see the timeouts column.",
        "",
        "Raw: `ros.json` (every run: steps/s, start-up, load average, rejected/timeouts counters, recording size), "
        "`ros.csv`.",
    ]
    return "\n".join(lines)
