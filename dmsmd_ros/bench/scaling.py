"""Core scaling: wall time per step, agent-steps/s and memory peak vs n.

Random geometric graphs (mean degree ≈ 6, graph seed 0) with n = 8 … 1000; every
algorithm on every path it has (:data:`.stepper.VARIANTS`).  For each n every
variant's estimator is built (set-up time, not in the step time) and takes one
warm-up step; then ``--rounds`` timing rounds run the variants in rotating order,
each round timing steps one by one until ``--min-steps`` steps *and*
``--min-seconds`` have passed (at most ``--max-steps``).  The figure is the median
over rounds of the per-round median step, and the ratio to DMSMD (vectorized) is
the median of the per-round ratios — the in-run baseline, measured seconds apart.
A variant stops at the first n where one step exceeds ``--step-limit`` (10 s);
DSMD is also skipped where its beliefs alone would exceed the memory budget.
Memory peak: a separate, untimed pass (build + 2 steps) under ``tracemalloc``
(numpy reports its buffers to it).

The reference workload of :mod:`.timing` is sampled after each n (its drift shows
how steady the machine was).  One process; the vectorized DMSMD engine uses its
default threads (2 for n >= 200).  :mod:`.throughput` adds the throughput figures
(DMSMD at n = 1000 with 1 and 2 threads; DSMD's largest n in a minute).
"""

from __future__ import annotations

import argparse
import time
import tracemalloc
from collections.abc import Callable
from pathlib import Path
from typing import Any

from ..core import measurements as meas
from ..core.scenario import Scenario, make_scenario
from .stepper import VARIANTS, full_state_bytes, label, make_stepper
from .timing import ReferenceLog, median

SIZES = (8, 16, 32, 64, 128, 256, 500, 1000)
BASELINE = ("marginal", "vectorized")
COLUMNS = ("n", "edges", "variant", "algorithm", "path", "status", "setup_seconds", "first_step_seconds",
           "rounds", "steps_timed", "step_seconds_median", "step_seconds_min", "agent_steps_per_second",
           "ratio_to_baseline", "memory_peak_mb")


def _mem_available_gb() -> float:
    try:
        for line in Path("/proc/meminfo").read_text().splitlines():
            if line.startswith("MemAvailable:"):
                return int(line.split()[1]) / 2**20
    except OSError:
        pass
    return 8.0


def add_arguments(p: argparse.ArgumentParser) -> None:
    p.add_argument("--sizes", nargs="+", type=int, default=list(SIZES))
    p.add_argument("--variants", nargs="+", default=[f"{a}:{b}" for a, b in VARIANTS],
                   help="algorithm:path pairs (default: all)")
    p.add_argument("--rounds", type=int, default=3, help="timing rounds per n, variants in rotating order")
    p.add_argument("--min-steps", type=int, default=3, help="per round")
    p.add_argument("--min-seconds", type=float, default=1.0, help="per round")
    p.add_argument("--max-steps", type=int, default=100, help="per round")
    p.add_argument("--step-limit", type=float, default=10.0, help="stop a variant when one step takes longer")
    p.add_argument("--memory-budget-gb", type=float, default=round(min(6.0, 0.3 * _mem_available_gb()), 1))
    p.add_argument("--no-memory", action="store_true", help="skip the tracemalloc pass")
    p.add_argument("--mean-degree", type=float, default=6.0)
    p.add_argument("--seed", type=int, default=0, help="graph and measurement seed")
    from . import throughput

    throughput.add_arguments(p)


def estimated_bytes(algorithm: str, n: int) -> int:
    """What the beliefs of a variant need at least (x3 for the step's temporaries)."""
    if algorithm == "full":
        return 3 * full_state_bytes(n)
    if algorithm == "centralized":
        return 3 * 8 * (2 * n) ** 2
    return 0


class _Timed:
    """One variant at one n: its stepper, set-up time, and the step times of every round."""

    def __init__(self, sc: Scenario, algorithm: str, path: str, seed: int) -> None:
        self.sc, self.seed, self.t = sc, seed, 0
        t0 = time.perf_counter()
        self.stepper = make_stepper(sc, algorithm, path)
        self.setup = time.perf_counter() - t0
        self.rounds: list[list[float]] = []
        self.first = self._step()  # warm-up, not counted

    def _step(self) -> float:
        z = meas.generate_step(self.sc, self.seed, self.t)
        a = time.perf_counter()
        self.stepper.step(self.t, z)
        self.t += 1
        return time.perf_counter() - a

    @property
    def longest(self) -> float:
        return max([self.first, *(x for r in self.rounds for x in r)])

    def round(self, ns: argparse.Namespace) -> None:
        """Steps until ``min_steps`` and ``min_seconds`` (at most ``max_steps``), or one step over the limit."""
        times: list[float] = []
        while True:
            dt = self._step()
            times.append(dt)
            if dt > ns.step_limit or len(times) >= ns.max_steps:
                break
            if len(times) >= ns.min_steps and sum(times) >= ns.min_seconds:
                break
        self.rounds.append(times)

    def summary(self, ns: argparse.Namespace) -> dict[str, Any]:
        steps = [x for r in self.rounds for x in r]
        med = median([median(r) for r in self.rounds]) if self.rounds else self.first
        return {
            "status": "over step limit" if self.longest > ns.step_limit else "ok", "setup_seconds": self.setup,
            "first_step_seconds": self.first, "rounds": len(self.rounds), "steps_timed": len(steps),
            "step_seconds_median": med, "step_seconds_min": min(steps) if steps else self.first,
            "agent_steps_per_second": self.sc.n / med, "round_medians": [median(r) for r in self.rounds],
        }


def memory_peak(sc: Scenario, algorithm: str, path: str, seed: int) -> float:
    """Peak traced memory (MB) while building the estimator and taking 2 steps."""
    tracemalloc.start()
    try:
        st = make_stepper(sc, algorithm, path)
        for t in range(2):
            st.step(t, meas.generate_step(sc, seed, t))
        del st
        return tracemalloc.get_traced_memory()[1] / 2**20
    finally:
        tracemalloc.stop()


def run_sizes(ns: argparse.Namespace, ref: ReferenceLog, log: Callable[[str], None]) -> list[dict[str, Any]]:
    """Per n: build every variant, then ``--rounds`` rounds in rotating order; ratios are per round."""
    variants = [tuple(v.split(":", 1)) for v in ns.variants]
    stopped: dict[tuple[str, str], str] = {}
    budget = ns.memory_budget_gb * 2**30
    rows: list[dict[str, Any]] = []
    for n in ns.sizes:
        sc = make_scenario("geometric", n, seed=ns.seed, mean_degree=ns.mean_degree)
        timed: dict[tuple[str, str], _Timed] = {}
        for alg, path in variants:
            base = {"n": n, "edges": len(sc.edges), "variant": label(alg, path), "algorithm": alg, "path": path}
            if (alg, path) in stopped:
                rows.append({**base, "status": stopped[(alg, path)]})
            elif estimated_bytes(alg, n) > budget:
                stopped[(alg, path)] = f"skipped: needs > {ns.memory_budget_gb:g} GB"
                rows.append({**base, "status": stopped[(alg, path)]})
            else:
                log(f"n={n} build {label(alg, path)}")
                timed[(alg, path)] = _Timed(sc, alg, path, ns.seed)
        for r in range(ns.rounds):
            order = list(timed)
            order = order[r % len(order):] + order[: r % len(order)] if order else order
            for key in order:
                if timed[key].longest <= ns.step_limit:
                    timed[key].round(ns)
            log(f"n={n} round {r + 1}/{ns.rounds}")
        for (alg, path), tv in timed.items():
            row = {"n": n, "edges": len(sc.edges), "variant": label(alg, path), "algorithm": alg, "path": path,
                   **tv.summary(ns)}
            if row["status"] != "ok":
                stopped[(alg, path)] = f"stopped: a step took > {ns.step_limit:g} s at a smaller n"
            rows.append(row)
        base_t = timed.get(BASELINE)
        for row in rows:
            key = (row["algorithm"], row["path"])
            if row["n"] == n and key in timed and base_t is not None and base_t.rounds:
                mine = [median(x) for x in timed[key].rounds]
                theirs = [median(x) for x in base_t.rounds][: len(mine)]
                row["ratio_to_baseline"] = median([a / b for a, b in zip(mine, theirs, strict=False)])
        del timed
        if not ns.no_memory:
            for row in rows:
                if row["n"] == n and "step_seconds_median" in row:
                    row["memory_peak_mb"] = memory_peak(sc, row["algorithm"], row["path"], ns.seed)
        ref.sample(f"after n={n}")
    return rows


def run(ns: argparse.Namespace, out: Path, prov: dict[str, Any], log: Callable[[str], None]) -> list[Path]:
    from . import output, plots, scaling_report, throughput
    from .provenance import finish

    started = time.perf_counter()
    ref = ReferenceLog()
    ref.sample("start")
    rows = run_sizes(ns, ref, log)
    extra = throughput.run_all(ns, ref, log)
    ref.sample("end")
    prov = finish(prov, time.perf_counter() - started)
    timed = [r for r in rows if "step_seconds_median" in r]
    names = list(dict.fromkeys(r["variant"] for r in rows))
    per_step = {v: ([r["n"] for r in timed if r["variant"] == v],
                    [r["step_seconds_median"] for r in timed if r["variant"] == v]) for v in names}
    rate = {v: ([r["n"] for r in timed if r["variant"] == v],
                [r["agent_steps_per_second"] for r in timed if r["variant"] == v]) for v in names}
    mem = {v: ([r["n"] for r in timed if r["variant"] == v and r.get("memory_peak_mb")],
               [r["memory_peak_mb"] for r in timed if r["variant"] == v and r.get("memory_peak_mb")])
           for v in names}
    panels = [("wall time per step (median)", "seconds / step", per_step),
              ("agent-steps per second", "agent-steps / s", rate)]
    if not ns.no_memory:
        panels.append(("memory peak (tracemalloc, build + 2 steps)", "MB", mem))
    data = {"config": {k: v for k, v in vars(ns).items() if k not in ("out", "quiet", "command")},
            "rows": rows, "reference": ref.as_dict(), **extra}
    files = [
        output.write_csv(out / "scaling.csv", prov, rows, COLUMNS),
        output.write_json(out / "scaling.json", prov, data),
        plots.loglog_figure(out / "scaling.png", panels, prov,
                            f"core, random geometric graphs (mean degree {ns.mean_degree:g}), one process"),
    ]
    files.append(output.write_markdown(out / "scaling.md", "Core scaling", prov,
                                       scaling_report.body(rows, data, ns)))
    return files


def geometric(n: int, seed: int = 0, mean_degree: float = 6.0) -> Scenario:
    return make_scenario("geometric", n, seed=seed, mean_degree=mean_degree)


__all__ = ["COLUMNS", "SIZES", "add_arguments", "geometric", "memory_peak", "run", "run_sizes"]
