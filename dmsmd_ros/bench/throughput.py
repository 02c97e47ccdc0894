"""The throughput figures: DMSMD agent-steps/s at n = 1000, DSMD's largest n in a minute.

*DMSMD at n = 1000* (random geometric, mean degree ≈ 6): the vectorized engine with
``threads=1`` and ``threads=2`` and the per-agent step functions, measured in
interleaved repeats (rotating order, so machine drift hits all alike): each repeat
times ``--throughput-steps`` steps of each engine (a few steps of the slow per-agent
path).  Reported: best and median agent-steps/s, and the per-repeat ratios
threads=2 / threads=1 and vectorized / per-agent (the in-run baselines).  Target:
≥ 50,000 agent-steps/s on 2 cores.

*DSMD in a minute*: the vectorized DSMD engine on random geometric graphs of
growing n; a size "can be done in a minute" if building the engine and
``--dsmd-steps`` steps finish within ``--dsmd-limit`` seconds (a run is abandoned
as soon as it passes the limit).  The ladder stops at the first failure, then the
boundary is bisected to ``--dsmd-resolution`` agents.
"""

from __future__ import annotations

import argparse
import time
from collections.abc import Callable
from typing import Any

from ..core import measurements as meas
from ..core.scenario import make_scenario
from ..core.vectorized import FullEngine
from .stepper import full_state_bytes, make_stepper
from .timing import ReferenceLog, interleaved, median, paired_ratios

DSMD_LADDER = (50, 100, 150, 200, 250, 300, 350, 400, 500, 600, 800, 1000)


def add_arguments(p: argparse.ArgumentParser) -> None:
    g = p.add_argument_group("throughput figures")
    g.add_argument("--throughput-n", type=int, default=1000)
    g.add_argument("--throughput-steps", type=int, default=100, help="steps per repeat of each engine")
    g.add_argument("--throughput-agent-steps", type=int, default=3, help="steps per repeat of the per-agent path")
    g.add_argument("--throughput-repeats", type=int, default=5)
    g.add_argument("--dsmd-steps", type=int, default=100)
    g.add_argument("--dsmd-limit", type=float, default=60.0, help="seconds")
    g.add_argument("--dsmd-ladder", nargs="+", type=int, default=list(DSMD_LADDER))
    g.add_argument("--dsmd-resolution", type=int, default=10)
    g.add_argument("--skip-throughput", action="store_true")
    g.add_argument("--skip-dsmd", action="store_true")


class _Runner:
    """Steps one estimator ``k`` steps per call and returns agent-steps/s of that call."""

    def __init__(self, stepper: Any, n: int, zs: list, k: int) -> None:
        self.stepper, self.n, self.zs, self.k, self.t = stepper, n, zs, k, 0

    def __call__(self) -> float:
        started = time.perf_counter()
        for _ in range(self.k):
            self.stepper.step(self.t, self.zs[self.t % len(self.zs)])
            self.t += 1
        return self.n * self.k / (time.perf_counter() - started)


def dmsmd_throughput(ns: argparse.Namespace, log: Callable[[str], None]) -> dict[str, Any]:
    n = ns.throughput_n
    sc = make_scenario("geometric", n, seed=ns.seed, mean_degree=ns.mean_degree)
    zs = [meas.generate_step(sc, ns.seed, t) for t in range(max(ns.throughput_steps, ns.throughput_agent_steps))]
    setup: dict[str, float] = {}
    runners: dict[str, _Runner] = {}
    for name, path, threads, k in (("vectorized threads=1", "vectorized", 1, ns.throughput_steps),
                                   ("vectorized threads=2", "vectorized", 2, ns.throughput_steps),
                                   ("per-agent step functions", "agents", None, ns.throughput_agent_steps)):
        t0 = time.perf_counter()
        st = make_stepper(sc, "marginal", path, threads=threads)
        setup[name] = time.perf_counter() - t0
        runners[name] = _Runner(st, n, zs, k)
        runners[name]()  # warm-up call, not counted
    log(f"DMSMD n={n}: {ns.throughput_repeats} interleaved repeats")
    res = interleaved(runners, ns.throughput_repeats)
    t1, t2, ag = (res[k] for k in runners)
    summary = {k: {"best": max(v), "median": median(v), "all": v, "setup_seconds": setup[k]} for k, v in res.items()}
    return {
        "n": n, "edges": len(sc.edges), "mean_degree": 2 * len(sc.edges) / n, "repeats": ns.throughput_repeats,
        "variants": summary,
        "ratio_threads2_over_threads1": median(paired_ratios(t2, t1)),
        "ratio_vectorized1_over_agents": median(paired_ratios(t1, ag)),
        "target": 50000, "target_met_best": max(max(t1), max(t2)) >= 50000,
        "target_met_median": max(median(t1), median(t2)) >= 50000,
    }


def _dsmd_run(n: int, ns: argparse.Namespace) -> dict[str, Any]:
    sc = make_scenario("geometric", n, seed=ns.seed, mean_degree=ns.mean_degree)
    zs = [meas.generate_step(sc, ns.seed, t) for t in range(ns.dsmd_steps)]
    started = time.perf_counter()
    eng = FullEngine(sc)
    built = time.perf_counter() - started
    done = 0
    for t in range(ns.dsmd_steps):
        eng.step(zs[t], sc.alpha(t))
        done += 1
        if time.perf_counter() - started > ns.dsmd_limit:
            break
    total = time.perf_counter() - started
    del eng
    ok = done == ns.dsmd_steps and total <= ns.dsmd_limit
    return {"n": n, "steps_done": done, "seconds": total, "build_seconds": built, "within_limit": ok,
            "agent_steps_per_second": n * done / (total - built) if total > built else float("nan")}


def dsmd_minute(ns: argparse.Namespace, log: Callable[[str], None]) -> dict[str, Any]:
    budget = ns.memory_budget_gb * 2**30
    runs: list[dict[str, Any]] = []
    lo, hi = None, None
    for n in ns.dsmd_ladder:
        if 3 * full_state_bytes(n) > budget:
            runs.append({"n": n, "skipped": f"needs > {ns.memory_budget_gb:g} GB"})
            hi = n
            break
        log(f"DSMD n={n}")
        r = _dsmd_run(n, ns)
        runs.append(r)
        if r["within_limit"]:
            lo = n
        else:
            hi = n
            break
    while lo is not None and hi is not None and hi - lo > ns.dsmd_resolution:
        mid = (lo + hi) // 2
        if 3 * full_state_bytes(mid) > budget:
            hi = mid
            continue
        log(f"DSMD bisect n={mid}")
        r = _dsmd_run(mid, ns)
        runs.append(r)
        lo, hi = (mid, hi) if r["within_limit"] else (lo, mid)
    return {"steps": ns.dsmd_steps, "limit_seconds": ns.dsmd_limit, "runs": runs, "largest_n": lo,
            "first_failing_n": hi,
            "limited_by": next((r.get("skipped") for r in runs if r.get("n") == hi and "skipped" in r), "time")}


def run_all(ns: argparse.Namespace, ref: ReferenceLog, log: Callable[[str], None]) -> dict[str, Any]:
    out: dict[str, Any] = {}
    if not ns.skip_throughput:
        out["dmsmd_throughput"] = dmsmd_throughput(ns, log)
        ref.sample("after DMSMD throughput")
    if not ns.skip_dsmd:
        out["dsmd_minute"] = dsmd_minute(ns, log)
        ref.sample("after DSMD in a minute")
    return out
