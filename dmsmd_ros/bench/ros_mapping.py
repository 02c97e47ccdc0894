"""The mapping case of ``python -m dmsmd_ros.bench ros``: the mapping robots in the single-process driver, sync mode.

Case ``FILE:STEPS`` (default ``scenarios/office7.yaml:500``, the paper's 7-robot office): in
interleaved repeats, each run in a fresh process, the ROS run
(:func:`dmsmd_ros.ros.mapping.driver.run_mapping`: mapping_world + one mapper node per robot; steps/s
after start-up as the driver reports it) and, as the in-run baseline, the core's per-robot step
functions on the same stream (:func:`dmsmd_ros.mapping.engine.simulate` with ``path="robots"``:
what the nodes call, without ROS) and the vectorized engine.  Reported: median and best steps/s,
the per-repeat ratio core / ROS (the goal: the ROS run costs at most 2x the core's step
functions), bytes per robot per step, and the largest difference of the final means (sync mode
reproduces the core).
"""

from __future__ import annotations

import multiprocessing as mp
import os
import traceback
from collections.abc import Callable
from pathlib import Path
from typing import Any

import numpy as np

from .timing import median, paired_ratios

MAPPING_CASES = ("scenarios/office7.yaml:500",)
GOAL = 2.0  # the ROS run costs at most this many times the core's step functions


def _scenario_path(spec: str) -> tuple[Path, int]:
    path, steps = spec.rsplit(":", 1)
    p = Path(path)
    if not p.exists():
        from ..ros.mapping.mapper_node import load_mapping  # noqa: F401 (the same error path as the executables)

        here = Path(__file__).resolve().parents[2] / path
        p = here if here.exists() else p
    return p, int(steps)


def _child(kind: str, spec: str, conn: Any) -> None:
    try:
        os.environ.setdefault("ROS_AUTOMATIC_DISCOVERY_RANGE", "LOCALHOST")
        from ..mapping import engine
        from ..mapping.scenario import load_mapping_scenario
        from ..mapping.stream import streamed_data

        path, steps = _scenario_path(spec)
        sc = load_mapping_scenario(path)
        if kind == "ros":
            from ..ros.mapping.driver import run_mapping

            r = run_mapping(sc, steps, namespace=f"/bench_map_{os.getpid()}")
            conn.send({"kind": kind, "steps_per_second": r.steps_per_second, "startup_seconds": r.startup_seconds,
                       "bytes_per_robot_step": float(np.mean(r.bytes_per_robot_step)), "rejected": r.rejected,
                       "timeouts": r.timeouts, "final": [g.mean.tolist() for g in r.final]})
        else:
            path_kind = "robots" if kind == "core" else "vectorized"
            run = engine.simulate(streamed_data(sc), "marginal", steps, path=path_kind, eval_every=steps)
            conn.send({"kind": kind, "steps_per_second": steps / run.step_seconds,
                       "final": [g.mean.tolist() for g in run.final]})
    except BaseException as exc:  # the parent counts it as a failed run
        conn.send({"kind": kind, "error": f"{type(exc).__name__}: {exc}", "trace": traceback.format_exc()[-2000:]})
    finally:
        conn.close()


def _run(kind: str, spec: str, timeout: float) -> dict[str, Any]:
    ctx = mp.get_context("spawn")
    parent, child = ctx.Pipe(duplex=False)
    p = ctx.Process(target=_child, args=(kind, spec, child))
    p.start()
    child.close()
    out: dict[str, Any] = {"kind": kind, "error": f"no result within {timeout:g} s"}
    if parent.poll(timeout):
        try:
            out = parent.recv()
        except EOFError:
            out = {"kind": kind, "error": "the run's process died"}
    p.join(5)
    if p.is_alive():
        p.kill()
        p.join()
    return out


VARIANTS = {"ROS": "ros", "core per-robot step functions": "core", "core vectorized engine": "vectorized"}


def run_case(spec: str, repeats: int, log: Callable[[str], None], timeout: float = 900.0) -> dict[str, Any]:
    runs: list[dict[str, Any]] = []
    for r in range(repeats):
        for kind in VARIANTS.values():  # interleaved: one of each per repeat
            res = _run(kind, spec, timeout)
            res["repeat"] = r
            runs.append(res)
            log(f"mapping {spec} {kind} #{r}: " + (f"{res['steps_per_second']:.1f} steps/s" if "error" not in res
                                                   else res["error"]))
    sps: dict[str, dict[str, float]] = {}
    per: dict[str, list[float]] = {}
    for label, kind in VARIANTS.items():
        vals = [x["steps_per_second"] if "error" not in x else float("nan") for x in runs if x["kind"] == kind]
        per[label] = vals
        ok = [v for v in vals if v == v]
        sps[label] = {"median": median(ok), "best": max(ok, default=float("nan"))}
    ros = [x for x in runs if x["kind"] == "ros" and "error" not in x]
    core = [x for x in runs if x["kind"] == "core" and "error" not in x]
    diff = float("nan")
    if ros and core:
        diff = max(float(np.max(np.abs(np.array(a) - np.array(b)))) for x in ros
                   for a, b in zip(x["final"], core[0]["final"], strict=True))
    for x in runs:
        x.pop("final", None)
    ratio = median(paired_ratios(per["core per-robot step functions"], per["ROS"]))
    return {"case": spec, "steps_per_second": sps, "ratio_core_over_ros": ratio, "goal": GOAL,
            "bytes_per_robot_step": median([x["bytes_per_robot_step"] for x in ros]),
            "startup_seconds": median([x["startup_seconds"] for x in ros]),
            "max_abs_diff_ros_vs_core": diff, "runs": runs,
            "timeouts_rejected": (sum(x["timeouts"] for x in ros), sum(x["rejected"] for x in ros))}


def body(cases: list[dict[str, Any]]) -> list[str]:
    from .output import num, table

    rows = []
    for c in cases:
        s = c["steps_per_second"]
        r = c["ratio_core_over_ros"]
        rows.append([c["case"], *(f"{num(s[k]['median'])} / {num(s[k]['best'])}" for k in VARIANTS), num(r),
                     f"≤ {c['goal']:g}: {'met' if r <= c['goal'] else 'NOT met'}" if r == r else "not measured",
                     num(c["bytes_per_robot_step"]), num(c["startup_seconds"]), num(c["max_abs_diff_ros_vs_core"]),
                     "{} / {}".format(*c["timeouts_rejected"])])
    return ["## Mapping robots (mapping_world + one mapper node per robot)", "",
            "Sync mode, one process; every run is a fresh process. *core per-robot step functions* is "
            "`mapping.engine.simulate(streamed_data(sc), 'marginal', path='robots')`: the functions the mapper "
            "nodes call, on the same stream, without ROS; the vectorized engine is shown for scale. Cost ratio = "
            "core steps/s ÷ ROS steps/s, median of the per-repeat ratios.", "",
            table(["case (scenario:steps)", *(f"{k} steps/s median / best" for k in VARIANTS), "ROS cost / core",
                   "goal", "bytes/robot/step", "start-up s", "max abs diff ROS vs core, final means",
                   "timeouts / rejected"], rows), ""]
