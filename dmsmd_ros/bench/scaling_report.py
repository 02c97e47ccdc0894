"""The markdown body of ``benchmarks/scaling.md``."""

from __future__ import annotations

import argparse
from typing import Any

from .output import num, table


def _size_table(rows: list[dict[str, Any]], cell: Any) -> str:
    sizes = sorted({r["n"] for r in rows})
    names = list(dict.fromkeys(r["variant"] for r in rows))
    out = []
    for v in names:
        line = [v]
        for n in sizes:
            r = next((r for r in rows if r["variant"] == v and r["n"] == n), None)
            line.append("" if r is None else cell(r) if "step_seconds_median" in r else _short(r.get("status", "")))
        out.append(line)
    return table(["variant", *[f"n={n}" for n in sizes]], out)


def _short(status: str) -> str:
    return "skip (mem)" if status.startswith("skipped") else "stopped" if status.startswith("stopped") else status


def _ms(r: dict[str, Any]) -> str:
    ratio = r.get("ratio_to_baseline")
    return f"{num(1e3 * r['step_seconds_median'])} ({num(ratio)}×)" if ratio is not None else num(
        1e3 * r["step_seconds_median"])


def body(rows: list[dict[str, Any]], data: dict[str, Any], ns: argparse.Namespace) -> str:
    ref = data["reference"]
    parts = [
        f"Random geometric graphs, mean degree ≈ {ns.mean_degree:g}, graph and measurement seed {ns.seed}; one "
        f"process. Per n, {ns.rounds} rounds over all variants in rotating order; per round and variant ≥ "
        f"{ns.min_steps} timed steps (≥ {ns.min_seconds:g} s, ≤ {ns.max_steps} steps); the figure is the median of "
        "the per-round median steps, the ratio the median of the per-round ratios to DMSMD (vectorized); one "
        "warm-up step and the set-up are excluded; a variant stops after the first n where "
        f"a step took > {ns.step_limit:g} s; DSMD is skipped where 3 × its beliefs would exceed "
        f"{ns.memory_budget_gb:g} GB. A step = every agent's step (messages, pooling, likelihood update), no "
        "means computed and nothing recorded; the vectorized DMSMD engine uses its default threads (2 for "
        "n ≥ 200).",
        "",
        f"Machine steadiness: the reference workload (`bench.timing`) took "
        f"{num(1e3 * min(s['seconds'] for s in ref['samples']))}–"
        f"{num(1e3 * max(s['seconds'] for s in ref['samples']))} ms over {len(ref['samples'])} samples "
        f"(drift max/min {num(ref['drift_max_over_min'])}); load averages at the samples: "
        + ", ".join(f"{s['label']} {s['load_average'][:1]}" for s in ref["samples"]) + ".",
        "",
        "## Wall time per step, ms (ratio to DMSMD vectorized at the same n, same rounds)",
        "",
        _size_table(rows, _ms),
        "",
        "## Agent-steps per second",
        "",
        _size_table(rows, lambda r: num(r["agent_steps_per_second"])),
        "",
    ]
    if not ns.no_memory:
        parts += ["## Memory peak, MB (tracemalloc: build + 2 steps)", "",
                  _size_table(rows, lambda r: num(r.get("memory_peak_mb"))), ""]
    parts += ["## Set-up time, s (building the estimator)", "",
              _size_table(rows, lambda r: num(r["setup_seconds"])), "",
              "![time per step, agent-steps/s and memory vs n](scaling.png)", ""]
    tp = data.get("dmsmd_throughput")
    if tp:
        v = tp["variants"]
        parts += [
            f"## DMSMD at n = {tp['n']} (random geometric, {tp['edges']} edges, mean degree "
            f"{num(tp['mean_degree'])})",
            "",
            f"{tp['repeats']} interleaved repeats; agent-steps/s per repeat (steps of one call / its wall time).",
            "",
            table(["variant", "best", "median", "all repeats", "set-up s"],
                  [[k, num(x["best"]), num(x["median"]), ", ".join(num(a) for a in x["all"]),
                    num(x["setup_seconds"])] for k, x in v.items()]),
            "",
            f"- threads=2 / threads=1 (median of per-repeat ratios): **{num(tp['ratio_threads2_over_threads1'])}**",
            f"- vectorized (threads=1) / per-agent step functions: **{num(tp['ratio_vectorized1_over_agents'])}**",
            f"- target ≥ {tp['target']:,} agent-steps/s: best-of "
            f"{'met' if tp['target_met_best'] else 'NOT met'}, median {'met' if tp['target_met_median'] else 'NOT met'}"
            " (on this shared machine; see the load averages above).",
            "",
        ]
    dm = data.get("dsmd_minute")
    if dm:
        runs = [r for r in dm["runs"] if "seconds" in r]
        parts += [
            "## DSMD, the largest n it can do in a minute",
            "",
            f"A size passes if building the vectorized DSMD engine and {dm['steps']} steps take ≤ "
            f"{dm['limit_seconds']:g} s (runs are cut at the limit).",
            "",
            table(["n", "steps done", "seconds", "build s", "agent-steps/s", "within limit"],
                  [[str(r["n"]), str(r["steps_done"]), num(r["seconds"]), num(r["build_seconds"]),
                    num(r["agent_steps_per_second"]), "yes" if r["within_limit"] else "no"]
                   for r in sorted(runs, key=lambda r: r["n"])]),
            "",
            f"Largest n: **{dm['largest_n']}** (first failing n: {dm['first_failing_n']}, limited by "
            f"{dm['limited_by']}).",
            "",
        ]
    parts.append("Raw: `scaling.csv`, `scaling.json` (includes every reference sample).")
    return "\n".join(parts)
