"""Steps/s of the single-process ROS driver, synchronous mode (issue 3 "Performance", issue 5 "Scaling").

Cases (default): the paper's 8-agent ring for 500 steps, and random geometric graphs
(mean degree ≈ 6) with 50 and 200 agents.  Each case runs
:func:`dmsmd_ros.ros.simulate.run_simulation` (``mode="sync"``; steps/s after start-up
as the driver reports it) without and — when :mod:`dmsmd_ros.ros.recorder` exists —
with MCAP recording, and, as the in-run baseline, the core batch simulator's
per-agent path on the same scenario and seed (the step functions the nodes call,
without ROS).  Variants run in interleaved repeats; reported are the median and
best steps/s and the per-repeat ratios ROS / core and recording / no recording.
Each run uses its own topic namespace, so other ROS processes on the host cannot
mix in.  The final estimates of the ROS run are compared with the core's (sync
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

from ..core import metrics
from ..core.scenario import make_scenario
from ..core.simulation import simulate
from .timing import interleaved, median, paired_ratios

CASES = ("ring:8:500", "geometric:50:200", "geometric:200:100")
TARGETS = {8: 500.0, 200: 15.0}  # issue 3


def add_arguments(p: argparse.ArgumentParser) -> None:
    p.add_argument("--cases", nargs="+", default=list(CASES), help="graph:agents:steps (default %(default)s)")
    p.add_argument("--algorithm", default="marginal", choices=("marginal", "full", "gabp", "gabp_online", "cbp"))
    p.add_argument("--repeats", type=int, default=3)
    p.add_argument("--seed", type=int, default=0)
    p.add_argument("--noise", type=float, default=1.0)
    p.add_argument("--mean-degree", type=float, default=6.0)
    p.add_argument("--executor", choices=("events", "single"), default=None,
                   help="DMSMD_EXECUTOR for the driver (default: the driver's own choice, EventsExecutor)")
    p.add_argument("--no-record", action="store_true", help="skip the recording variant")
    p.add_argument("--mapping-cases", nargs="*", default=None, metavar="FILE:STEPS",
                   help="mapping cases, mapping scenario and steps (default scenarios/office7.yaml:500; "
                        "none: --mapping-cases with no value)")
    p.add_argument("--run-timeout", type=float, default=None,
                   help="seconds after which one run (its own process) is killed and counted as failed "
                        "(default 60 + agents x steps / 100)")


def recorder_status() -> tuple[Any, str]:
    """``(recorder_factory_for, "")`` if the recorder module can be used, else ``(None, reason)``."""
    try:
        from ..ros.recorder import recorder_factory_for
    except ImportError as exc:
        return None, f"dmsmd_ros.ros.recorder is not available ({exc})"
    return recorder_factory_for, ""


def parse_case(spec: str) -> tuple[str, int, int]:
    graph, n, steps = spec.split(":")
    return graph, int(n), int(steps)


def _child(kind: str, spec: str, cfg: dict[str, Any], conn: Any) -> None:
    """One run in a fresh process: ``kind`` is ``core``, ``ros``, ``ros+rec`` (recording from the
    publishers' tap, the driver's default) or ``ros+rec-dds`` (recording over DDS subscriptions, as
    the ``recorder`` executable does); sends a dict back."""
    try:
        os.environ.setdefault("ROS_AUTOMATIC_DISCOVERY_RANGE", "LOCALHOST")
        if cfg.get("executor"):
            os.environ["DMSMD_EXECUTOR"] = cfg["executor"]
        graph, n, steps = parse_case(spec)
        sc = make_scenario(graph, n, noise=cfg["noise"], seed=cfg["seed"], mean_degree=cfg["mean_degree"])
        if kind == "core":
            r = simulate(sc, cfg["algorithm"], steps, cfg["seed"], path="agents", record="own")
            final = metrics.own_estimates(r)[0][-1]
            conn.send({"steps_per_second": steps / r.wall_time, "final": final.tolist()})
            return
        from ..ros.simulate import run_simulation

        factory = None
        path = Path(cfg["tmp"]) / f"run_{os.getpid()}.mcap"
        if kind.startswith("ros+rec"):
            from ..ros.recorder import recorder_factory_for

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
                   "final": res.own_means.tolist()})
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

    variants = {"core per-agent": variant("core"), "ROS": variant("ros")}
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
        "ratio_ros_over_core": median(paired_ratios(res["ROS"], res["core per-agent"])),
        "runs": runs,
        "failed_runs": sum(1 for r in runs if "error" in r),
        "target": TARGETS.get(n),
    }
    if "ROS + recording" in res:
        out["ratio_recording_over_ros"] = median(paired_ratios(res["ROS + recording"], res["ROS"]))
        out["ratio_dds_recording_over_ros"] = median(paired_ratios(res["ROS + recording over DDS"], res["ROS"]))
    return out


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
    prov = finish(prov, time.perf_counter() - started)
    rows = [{"case": c["case"], "n": c["n"], "variant": k, "median": v["median"], "best": v["best"]}
            for c in cases for k, v in c["steps_per_second"].items()]
    data = {"config": {k: getattr(ns, k) for k in ("cases", "algorithm", "repeats", "seed", "noise", "mean_degree",
                                                    "executor", "run_timeout")},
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
                              _body(cases, ns, factory is not None, why)
                              + ("\n\n" + "\n".join(ros_mapping.body(mapping)) if mapping else "")),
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
    """Per agent-step wall time from the medians above: the core's share and the rest (messaging)."""
    from .output import num

    lines = ["Where the time goes (µs per agent-step, from the medians above: 10^6 / (steps/s × n)):", ""]
    for c in cases:
        s, n = c["steps_per_second"], c["n"]
        ros, core = s["ROS"]["median"], s["core per-agent"]["median"]
        if not (ros > 0 and core > 0):
            continue
        t_ros, t_core = 1e6 / (ros * n), 1e6 / (core * n)
        line = (f"- {c['graph']} n={n}: ROS {num(t_ros)} = the core's step functions {num(t_core)} + messaging "
                f"{num(t_ros - t_core)} (encode, decode and validate, publish, executor dispatch, world)")
        rec = s.get("ROS + recording", {}).get("median", float("nan"))
        dds = s.get("ROS + recording over DDS", {}).get("median", float("nan"))
        if rec > 0:
            line += f"; recording adds {num(1e6 / (rec * n) - t_ros)}"
        if dds > 0:
            line += f", recording over DDS subscriptions {num(1e6 / (dds * n) - t_ros)}"
        target = c.get("target")
        if target and core < target:
            line += (f". The target of {target:g} steps/s is more than the step functions alone reach here "
                     f"({num(core)} steps/s), before any messaging")
        lines.append(line + ".")
    lines += ["", "*ROS + recording* is the driver's recording (`simulate --record`): the recorder takes what "
              "the world and the agents publish from a tap on their publishers (`dmsmd_ros/ros/tap.py`). "
              "*ROS + recording over DDS* records the same run through DDS subscriptions, as the `recorder` "
              "executable records a multi-process run. Both make the agents compute and publish their estimates, "
              "which they skip while nobody listens. Issue 4's target (≤ 20% slower) reads *recording / no "
              "recording*.", ""]
    return lines


def _body(cases: list[dict], ns: argparse.Namespace, recorded: bool, why: str) -> str:
    from .output import num, table

    rows = []
    for c in cases:
        s = c["steps_per_second"]
        rec = s.get("ROS + recording")
        dds = s.get("ROS + recording over DDS")
        ros_runs = [r for r in c["runs"] if r["kind"] != "core" and "error" not in r]
        startup = median([r["startup_seconds"] for r in ros_runs])
        diff = max((r.get("max_abs_diff_to_core", float("nan")) for r in ros_runs), default=float("nan"))
        target = c["target"]
        best_ros = s["ROS"]["best"]
        rows.append([
            f"{c['graph']} n={c['n']} ({c['edges']} edges), {c['steps']} steps",
            f"{num(s['ROS']['median'])} / {num(best_ros)}",
            f"{num(rec['median'])} / {num(rec['best'])}" if rec else "skipped",
            f"{num(dds['median'])} / {num(dds['best'])}" if dds else "skipped",
            f"{num(s['core per-agent']['median'])} / {num(s['core per-agent']['best'])}",
            num(c["ratio_ros_over_core"]),
            num(c.get("ratio_recording_over_ros")) if rec else "—",
            num(c.get("ratio_dds_recording_over_ros")) if dds else "—",
            num(startup),
            num(median([r["bytes_per_agent_step"] for r in ros_runs])),
            num(diff),
            str(c["failed_runs"]),
            f"{sum(r.get('timeouts') or 0 for r in ros_runs)} / {sum(r.get('rejected') or 0 for r in ros_runs)}",
            _target(target, s["ROS"]["median"]),
        ])
    lines = [
        f"Algorithm `{ns.algorithm}`, noise b = {ns.noise:g}, seed {ns.seed}, {ns.repeats} interleaved repeats per "
        f"case, executor {ns.executor or os.environ.get('DMSMD_EXECUTOR') or 'the driver default (EventsExecutor)'}."
        " steps/s = the driver's figure after start-up (first agent step to the end); start-up (creating the "
        "nodes) is reported apart. Baseline: the core batch simulator's per-agent path on the same scenario and "
        "seed in the same run (the same step functions without ROS). bytes/agent/step = what the agents counted "
        "on the wire. Sync mode reproduces the core exactly unless an agent hit its per-step timeout (it then "
        "proceeds without the late neighbour and the late message is rejected): see the timeouts column.",
        "",
        table(["case", "ROS steps/s median / best", "ROS + recording median / best",
               "ROS + recording over DDS median / best", "core per-agent steps/s median / best", "ROS / core",
               "recording / no recording", "recording over DDS / no recording",
               "start-up s (median)", "bytes/agent/step", "max abs diff ROS vs core, final means", "failed runs",
               "timeouts / rejected (all runs)", "issue-3 target (median)"],
              rows),
        "",
        *_where_time_goes(cases),
        "Recording: " + ("measured (MCAP via `dmsmd_ros.ros.recorder`)." if recorded else
                         f"**skipped** — {why}. The column fills in once the module exists "
                         "(`python -m dmsmd_ros.bench ros`)."),
        "",
        *_failures(cases),
        "Every run is a fresh process (spawned; killed after `--run-timeout` s — default 60 + agents × steps / 100 "
        "— and counted as failed, so a hung executor cannot stall the benchmark; after one such kill the remaining "
        "repeats of that variant are skipped).",
        "",
        "Raw: `ros.json` (every run: steps/s, start-up, rejected/timeouts counters, recording size), `ros.csv`.",
    ]
    return "\n".join(lines)
