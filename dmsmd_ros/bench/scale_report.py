"""``benchmarks/scale.md``: the figures of :mod:`.scale` per cell, the goals, the trade-off."""

from __future__ import annotations

import argparse
import itertools
import json
from collections.abc import Sequence
from pathlib import Path
from typing import Any

import numpy as np

from .output import num, table
from .scale_grid import CAUSAL_SUFFIX, FLOOR_ROUNDS, GRAPHS, HONEST_FROM, OPTIONS, Config
from .stats import nees_class, nees_interval

#: the goals (reported, never asserted)
HONEST_KAPPA = 1.05
FLOOR_RATIO = 1.5
NEES_SHORT = {"honest": "H", "conservative": "C", "overconfident": "O", "n/a": "?"}


EXACT = "exact posterior"


def floor_label(k: int) -> str:
    return f"causal floor k={k}"


def row_labels(cfg: Config) -> list[str]:
    """The options, each followed by its ``covariance: causal`` reading where it has one."""
    out = []
    for o in OPTIONS:
        if o.label in cfg.options:
            out.append(o.label)
            if o.causal:
                out.append(o.label + CAUSAL_SUFFIX)
    return out


def one_exchange(label: str) -> bool:
    o = {x.label: x for x in OPTIONS}.get(label.removesuffix(CAUSAL_SUFFIX))
    return o is not None and o.pooling.rounds == 1


def _avg(curves: np.ndarray, t: int) -> float:
    """Seed mean of the error averaged over steps 1..t."""
    return float(np.mean(curves[:, 1: t + 1].mean(axis=1)))


def _honesty(h: dict[str, np.ndarray], t: int) -> dict[str, float]:
    window = slice(HONEST_FROM, t + 1)
    return {"kappa_worst": float(h["kappa_worst"][window].max()), "kappa_mean": float(h["kappa_mean"][window].max()),
            "trace_worst": float(h["trace_worst"][window].max()), "trace_mean": float(h["trace_mean"][window].max()),
            "kappa_worst_at_t": float(h["kappa_worst"][t]), "kappa_mean_at_t": float(h["kappa_mean"][t]),
            "conservative_mean_at_t": float(h["conservative_mean"][t]),
            "conservative_worst_at_t": float(h["conservative_worst"][t])}


def aggregate(cfg: Config, floors: Sequence[dict], runs: Sequence[dict]) -> list[dict[str, Any]]:
    """Per (graph, b, read step): every option's, reading's and floor's figures."""
    interval = nees_interval(2, cfg.seeds)
    cells = []
    for g in cfg.graphs:
        for b in cfg.noises:
            mine = {r["option"]: r for r in runs if r["graph"] == g and r["noise"] == b}
            central = next(iter(mine.values()))["exact_error"]
            fl = {f["rounds"]: f for f in floors if f["graph"] == g and f["noise"] == b}
            series: dict[str, dict[str, Any]] = {}
            for lab in cfg.options:
                o = mine[lab]
                base = {"error": o["error"], "gap": o["gap"], "bytes": o["bytes"], "fallbacks": o["fallbacks"]}
                series[lab] = {**base, "nees": o["nees"].mean(axis=0), "honesty": o["honesty"]}
                if "nees_causal" in o:
                    series[lab + CAUSAL_SUFFIX] = {**base, "nees": o["nees_causal"].mean(axis=0),
                                                   "honesty": o["honesty_causal"]}
            for k in FLOOR_ROUNDS:
                series[floor_label(k)] = {"error": fl[k]["error"], "gap": fl[k]["gap"], "nees": fl[k]["nees"],
                                          "bytes": float("nan"), "fallbacks": 0, "honesty": None}
            series[EXACT] = {"error": central, "gap": np.zeros_like(central), "nees": fl[1]["exact_nees"],
                             "bytes": float("nan"), "fallbacks": 0, "honesty": None}
            for t in cfg.reads:
                c_final, c_avg = float(central[:, t].mean()), _avg(central, t)
                f_gap, f_avg = float(fl[1]["gap"][:, t].mean()), _avg(fl[1]["error"], t)
                rows = {}
                for lab, s in series.items():
                    nees = s["nees"]
                    window = nees[HONEST_FROM: t + 1]
                    row = {"gap_pct": 100 * float(s["gap"][:, t].mean()) / c_final,
                           "gap_floor": float(s["gap"][:, t].mean()) / f_gap if f_gap > 0 else float("nan"),
                           "error_ratio": float(s["error"][:, t].mean()) / c_final,
                           "average_ratio": _avg(s["error"], t) / c_avg,
                           "average_floor": _avg(s["error"], t) / f_avg,
                           "nees": float(nees[t]), "nees_class": nees_class(float(nees[t]), interval),
                           "nees_above": float(np.mean(window > interval[1])), "nees_max": float(window.max()),
                           "bytes": s["bytes"], "fallbacks": s["fallbacks"]}
                    if s["honesty"] is not None:
                        row.update(_honesty(s["honesty"], t))
                    rows[lab] = row
                cells.append({"graph": g, "noise": b, "steps": t, "agents": GRAPHS[g][1], "nees_interval": interval,
                              "exact_error": c_final, "exact_average_error": c_avg, "rows": rows})
    return cells


def goals(cfg: Config, cells: Sequence[dict]) -> list[dict[str, Any]]:
    """The issue's goals, each ``{"goal", "met", "evidence"}`` (reported, not asserted)."""
    out = []
    readings = [lab for lab in row_labels(cfg) if lab.endswith(CAUSAL_SUFFIX)]
    for lab in readings:
        bad = [c for c in cells if c["rows"][lab]["kappa_worst"] > HONEST_KAPPA
               or c["rows"][lab]["nees_class"] == "overconfident"]
        worst = max(cells, key=lambda c: c["rows"][lab]["kappa_worst"])
        steps_above = max(c["rows"][lab]["nees_above"] for c in cells)
        out.append({"goal": f"{lab}: honest in every cell at every step from {HONEST_FROM}: the worst agent's "
                            f"overconfidence kappa <= {HONEST_KAPPA:g} and the NEES at T inside its interval or below",
                    "met": not bad,
                    "evidence": f"{len(cells) - len(bad)}/{len(cells)} cells; largest kappa "
                                f"{num(worst['rows'][lab]['kappa_worst'])} ({_where(worst)}); the seed-mean NEES "
                                f"of steps {HONEST_FROM}..T is above the interval on up to "
                                f"{num(100 * steps_above)}% of the steps of a cell"})
    one = [lab for lab in cfg.options if one_exchange(lab)]
    best = []
    for c in cells:
        ratios = {lab: max(c["rows"][lab]["gap_floor"], c["rows"][lab]["average_floor"]) for lab in one}
        lab = min(ratios, key=ratios.get)
        best.append((c, lab, c["rows"][lab]["gap_floor"], c["rows"][lab]["average_floor"]))
    met = {lab: sum(c["rows"][lab]["gap_floor"] <= FLOOR_RATIO and c["rows"][lab]["average_floor"] <= FLOOR_RATIO
                    for c in cells) for lab in one}
    worst_best = max(best, key=lambda x: max(x[2], x[3]))
    out.append({"goal": f"one exchange per step: gap <= {FLOOR_RATIO:g} x the causal floor's (k = 1) and time-averaged "
                        f"error <= {FLOOR_RATIO:g} x the floor's, in every cell",
                "met": any(v == len(cells) for v in met.values()),
                "evidence": "cells meeting both: " + ", ".join(f"{lab} {v}/{len(cells)}" for lab, v in met.items())
                            + f"; the best one-exchange option of the worst cell ({_where(worst_best[0])}): "
                              f"{worst_best[1]}, gap {num(worst_best[2])} x and time-averaged error "
                              f"{num(worst_best[3])} x the floor's"})
    return out


def _where(c: dict) -> str:
    return f"{c['graph']}, b={c['noise']:g}, T={c['steps']}"


def seconds(floors: Sequence[dict], runs: Sequence[dict]) -> dict[str, Any]:
    """Compute seconds per graph (floors and runs, summed over tasks) and per option."""
    per_graph: dict[str, float] = {}
    per_option: dict[str, float] = {}
    for f in floors:
        per_graph[f["graph"]] = per_graph.get(f["graph"], 0.0) + f["seconds"]
    for r in runs:
        per_graph[r["graph"]] = per_graph.get(r["graph"], 0.0) + r["seconds"]
        per_option[r["option"]] = per_option.get(r["option"], 0.0) + r["seconds"]
    return {"per_graph": per_graph, "per_option": per_option,
            "floors": float(sum(f["seconds"] for f in floors)), "runs": float(sum(r["seconds"] for r in runs))}


RAW_COLUMNS = ("graph", "noise", "seed", "option", "steps", "error", "average_error", "gap", "exact_error",
               "exact_average_error", "nees")


def raw_rows(cfg: Config, floors: Sequence[dict], runs: Sequence[dict]) -> list[dict[str, Any]]:
    """Per seed, option and read step (the NEES is the seed's mean over the non-anchor agents)."""
    rows = []
    for o in runs:
        lab = o["option"]
        for s in range(o["error"].shape[0]):
            for t in cfg.reads:
                base = {"graph": o["graph"], "noise": o["noise"], "seed": s, "steps": t,
                        "exact_error": float(o["exact_error"][s, t]),
                        "exact_average_error": float(o["exact_error"][s, 1: t + 1].mean()),
                        "error": float(o["error"][s, t]), "average_error": float(o["error"][s, 1: t + 1].mean()),
                        "gap": float(o["gap"][s, t])}
                rows.append({**base, "option": lab, "nees": float(o["nees"][s, t])})
                if "nees_causal" in o:
                    rows.append({**base, "option": lab + CAUSAL_SUFFIX, "nees": float(o["nees_causal"][s, t])})
    for f in floors:
        for s in range(f["error"].shape[0]):
            for t in cfg.reads:
                rows.append({"graph": f["graph"], "noise": f["noise"], "seed": s, "steps": t,
                             "option": floor_label(f["rounds"]), "error": float(f["error"][s, t]),
                             "average_error": float(f["error"][s, 1: t + 1].mean()), "gap": float(f["gap"][s, t]),
                             "nees": float("nan")})
    return rows


# ---------------------------------------------------------------------------------------------
# markdown


def _cell_table(cfg: Config, cells: Sequence[dict], t: int, labels: Sequence[str], text) -> str:
    header = ["graph", "b", *labels]
    rows = []
    for c in cells:
        if c["steps"] == t:
            rows.append([c["graph"], f"{c['noise']:g}", *[text(c["rows"][lab]) if lab in c["rows"] else "—"
                                                          for lab in labels]])
    return table(header, rows)


def tradeoff(cfg: Config, cells: Sequence[dict], t: int) -> str:
    """One row per option and reading: the ranges over the cells at one read step."""
    rows = []
    sel = [c for c in cells if c["steps"] == t]
    for lab in [*row_labels(cfg), *[floor_label(k) for k in FLOOR_ROUNDS]]:
        r = [c["rows"][lab] for c in sel]

        def rng(key: str, rows: list[dict] = r, pct: bool = False) -> str:
            vals = [x[key] for x in rows]
            f = (lambda v: num(v) + "%") if pct else num
            return f"{f(min(vals))} – {f(max(vals))}"

        bytes_ = [x["bytes"] for x in r if np.isfinite(x["bytes"])]
        honest = sum(x["nees_class"] != "overconfident" for x in r)
        kappa = f"{num(max(x['kappa_worst'] for x in r))}" if "kappa_worst" in r[0] else "≤ 1 (by construction)"
        rows.append([lab, f"{num(min(bytes_))} – {num(max(bytes_))}" if bytes_ else "unlimited",
                     rng("gap_pct", pct=True), rng("gap_floor"), rng("average_floor"), rng("nees"),
                     f"{honest}/{len(r)}", kappa])
    return table(["option", "bytes / agent / step", "gap (% of the exact error)", "gap / floor",
                  "time-avg error / floor's", "NEES at T", "NEES not overconfident", "worst kappa, steps 10..T"],
                 rows)


def out_of_reach(cfg: Config, cells: Sequence[dict], t: int) -> str:
    """Per cell the best measured one-exchange ratio to the floor and what more exchanges per step
    buy: the mixing lag that keeps the gap goal out of reach."""
    one = [lab for lab in cfg.options if one_exchange(lab)]
    more = [lab for lab in ("CM k=2", "CM k=3") if lab in cfg.options]
    rows = []
    for c in cells:
        if c["steps"] != t:
            continue
        r = c["rows"]
        best = min(one, key=lambda lab: max(r[lab]["gap_floor"], r[lab]["average_floor"]))
        rows.append([c["graph"], f"{c['noise']:g}", best, num(r[best]["gap_floor"]), num(r[best]["average_floor"]),
                     *[num(r[lab]["gap_floor"]) for lab in more],
                     *[num(r[floor_label(k)]["gap_floor"]) for k in FLOOR_ROUNDS[1:]]])
    return table(["graph", "b", "best one-exchange option", "its gap / floor", "its time-avg error / floor's",
                  *[f"{lab}: gap / floor k=1" for lab in more],
                  *[f"{floor_label(k)}: gap / floor k=1" for k in FLOOR_ROUNDS[1:]]], rows)


WHY = ("Why: the floor is the exact posterior of everything that *can* have arrived after one exchange per "
       "step, with unlimited bytes; a marginal message carries one Gaussian over the neighbourhood, so the "
       "measurements of the last few steps arrive mixed over the hops and only partly counted (the mixing lag). The "
       "columns to the right measure how the gap moves with the exchanges per step: CM with 2 and 3 exchanges per "
       "step (2x, 3x the bytes), and the floors with 2 and 3 exchanges over the k = 1 floor. The time-averaged error "
       "weighs the early steps, when the floor too knows little, so there the one-exchange options stay closer to "
       "the floor.")


def lag_evidence(cfg: Config, cells: Sequence[dict], t: int) -> str:
    """How many cells' CM gap over the floor falls with each added exchange per step (the mixing lag)."""
    labs = [lab for lab in ("CM", "CM k=2", "CM k=3") if lab in cfg.options]
    if len(labs) < 2:
        return ""
    sel = [c for c in cells if c["steps"] == t]
    falls = sum(all(c["rows"][a]["gap_floor"] > c["rows"][b]["gap_floor"] for a, b in itertools.pairwise(labs))
                for c in sel)
    return (f"Measured: the gap over the k = 1 floor falls with each added exchange ({' > '.join(labs)}) in "
            f"{falls}/{len(sel)} cells.")


def body(cfg: Config, cells: Sequence[dict], goal_list: Sequence[dict], secs: dict[str, Any],
         prov: dict[str, Any]) -> str:
    labels = row_labels(cfg)
    floors = [floor_label(k) for k in FLOOR_ROUNDS]
    lo, hi = cells[0]["nees_interval"]
    parts = [
        "## Set-up",
        "",
        "Graphs: " + ", ".join(f"{g} ({GRAPHS[g][1]} agents)" for g in cfg.graphs)
        + f" — geometric: unit-square random geometric graphs of mean degree 6, graph seed {cfg.graph_seed}, "
        "connection radius scaled to 10; grids: 5 × 4 and 10 × 10 with spacing 10; tree: the binary tree "
        "(agent i's parent (i − 1) // 2); ring: neighbour spacing 10 (`make_scenario`). Relative-position "
        f"measurements, R = b·I2 for b ∈ {{{', '.join(f'{b:g}' for b in cfg.noises)}}}; {cfg.seeds} measurement "
        f"seeds per cell (one stream per seed, shared by every option and floor); anchor agent 0; α_t = 1, so "
        "the centralized run *is* the exact posterior and every gap below is to the exact posterior mean; "
        f"T = {cfg.steps}, read at T = {', '.join(map(str, cfg.reads))} (a run's first 500 steps are the run of "
        f"500 steps). Weak prior information {cfg.prior_information:g} (the anchor's 1e6): the package's default "
        "1e-2 at the origin contradicts positions 100 m away and biases the exact posterior itself on the larger "
        "networks (see `docs/accuracy.md`).",
        "",
        "Options (all `marginal`, DMSMD, one belief per agent over its neighbourhood): `paper` is the paper's "
        "Algorithms 1–2 (`estimate: updated`, c = 1); CM is consensus on measurements (`estimate: pooled`, "
        "`likelihood_scale: n`, `split_prior: true`); `k=K`: K pooling rounds per step (K × the bytes); `fastest`: "
        "the fastest-mixing weights (`weights: fastest`); `momentum`: heavy-ball pooling with `momentum: auto` "
        "(`dmsmd_ros/core/momentum.py`). `+ covariance causal` is the same run read with `covariance: causal` "
        "(`dmsmd_ros/core/causal.py`): the mean unchanged, the covariance scaled up to at least the causal "
        "reference's. `causal floor k=K` is not an algorithm: the exact posterior of what K exchanges per step "
        "can have brought to each agent — no algorithm with that communication has a lower gap or error.",
        "",
        "- **gap** = seed mean of the agent mean of ‖μ_i(x_i) − μ_exact(x_i)‖ at T, over the seed mean of the exact "
        "posterior's error at T; **/ floor**: over the causal floor's (k = 1) gap.",
        "- **time-averaged error** = error averaged over steps 1..T, seed mean, over the exact posterior's (or the "
        "floor's) same average.",
        f"- **NEES** at T of the non-anchor agents, mean over agents and seeds; H(onest) inside [{num(lo)}, "
        f"{num(hi)}] (95% interval of a mean of {cfg.seeds} χ²₂ values — seeds counted as the independent "
        "samples), C(onservative) below, O(verconfident) above. **NEES above, steps 10..T**: the share of steps "
        "whose seed-mean NEES is above the interval.",
        f"- **κ** = λ_max(P_exact, P), the smallest 1 + ε with P ⪰ P_exact / (1 + ε), of each non-anchor agent's "
        f"own-position covariance P against the exact posterior's, at every step {HONEST_FROM}..T; *worst*: the "
        "worst agent at its worst step, *mean*: the agent mean at its worst step (κ > 1: overconfident, < 1: "
        "conservative). **tr ratio** = tr(P_exact) / tr(P), the same way. Data-independent (computed on seed 0).",
        "",
        "Run time (one process per task, `--workers` processes): " + "; ".join(
            f"{g} {num(v / 60, 2)} min" for g, v in secs["per_graph"].items())
        + f" — total {num((secs['floors'] + secs['runs']) / 60, 2)} CPU-min, wall "
          f"{num(prov.get('wall_seconds', 0) / 60, 2)} min.",
        "",
        "## Goals (reported, never asserted)",
        "",
    ]
    for gl in goal_list:
        verdict = "met" if gl["met"] else "not met"
        parts += [f"- **{verdict}** — {gl['goal']}. {gl['evidence']}.", ""]
    for t in cfg.reads:
        parts += [f"## The trade-off at T = {t} (ranges over the {sum(c['steps'] == t for c in cells)} cells)", "",
                  tradeoff(cfg, cells, t), ""]
    if any(one_exchange(lab) for lab in cfg.options):
        for t in cfg.reads:
            parts += [f"## The gap goal at T = {t}: the best measured ratio per cell, and why", "",
                      out_of_reach(cfg, cells, t), "", WHY + " " + lag_evidence(cfg, cells, t), ""]
    for t in cfg.reads:
        parts += [
            f"## T = {t}", "",
            "### Gap to the exact posterior mean, % of its error", "",
            _cell_table(cfg, cells, t, [*cfg.options, *floors], lambda r: num(r["gap_pct"], 2)), "",
            "### Gap / the causal floor's (k = 1)", "",
            _cell_table(cfg, cells, t, [*cfg.options, *floors[1:]], lambda r: num(r["gap_floor"])), "",
            "### Error at T / the exact posterior's", "",
            _cell_table(cfg, cells, t, [*cfg.options, *floors], lambda r: num(r["error_ratio"])), "",
            "### Time-averaged error / the exact posterior's", "",
            _cell_table(cfg, cells, t, [*cfg.options, *floors], lambda r: num(r["average_ratio"])), "",
            "### Time-averaged error / the causal floor's (k = 1)", "",
            _cell_table(cfg, cells, t, [*cfg.options, *floors[1:]], lambda r: num(r["average_floor"])), "",
            "### NEES at T (H/C/O) and the share of steps 10..T above the interval", "",
            _cell_table(cfg, cells, t, [*labels, floors[0], EXACT],
                        lambda r: f"{num(r['nees'])} {NEES_SHORT[r['nees_class']]} · {num(100 * r['nees_above'])}%"),
            "",
            f"### Overconfidence κ, steps {HONEST_FROM}..T: worst agent / agent mean", "",
            _cell_table(cfg, cells, t, labels, lambda r: f"{num(r['kappa_worst'])} / {num(r['kappa_mean'])}"), "",
            f"### tr(P_exact) / tr(P), steps {HONEST_FROM}..T: worst agent / agent mean", "",
            _cell_table(cfg, cells, t, labels, lambda r: f"{num(r['trace_worst'])} / {num(r['trace_mean'])}"), "",
            "### How conservative at T: tr(P) / tr(P_exact), agent mean / most conservative agent", "",
            _cell_table(cfg, cells, t, labels,
                        lambda r: f"{num(r['conservative_mean_at_t'])} / {num(r['conservative_worst_at_t'])}"), "",
        ]
    bytes_rows = [[g, *[num(next(c for c in cells if c["graph"] == g)["rows"][lab]["bytes"]) for lab in cfg.options]]
                  for g in cfg.graphs]
    parts += ["## Payload bytes per agent per step (8 per float)", "", table(["graph", *cfg.options], bytes_rows), ""]
    falls = sum(c["rows"][lab]["fallbacks"] for c in cells if c["steps"] == cfg.reads[-1] for lab in cfg.options)
    parts += [f"Momentum rounds that fell back to the plain round (not positive definite), all cells and seeds: "
              f"{falls}.", "", "Raw per-seed figures: `scale.csv`; everything above: `scale.json`."]
    return "\n".join(parts)


# ---------------------------------------------------------------------------------------------
# the markdown again from results files: one run, or several runs of the same set-up merged


TITLE = "Accuracy and honest covariance beyond 8 agents"


def _finite(x: Any) -> Any:
    """JSON's ``null`` back to NaN (the results files hold no NaN)."""
    if isinstance(x, dict):
        return {k: _finite(v) for k, v in x.items()}
    if isinstance(x, list):
        return [_finite(v) for v in x]
    return float("nan") if x is None else x


def load(path: Path) -> tuple[dict[str, Any], Config, list[dict], dict[str, Any]]:
    """A ``scale.json``: its provenance, set-up, cells and compute seconds."""
    data = json.loads(Path(path).read_text())
    cfg = Config(**{k: tuple(v) if isinstance(v, list) else v for k, v in data["config"].items()})
    return data["provenance"], cfg, _finite(data["cells"]), data["seconds"]


def merge(runs: Sequence[tuple[dict[str, Any], Config, list[dict], dict[str, Any]]]) -> tuple[Config, list[dict],
                                                                                               dict[str, Any]]:
    """Several runs of the same seeds, steps, reads and options as one: their graphs and noises, cells
    and seconds together (a cell in two runs is an error)."""
    first = runs[0][1]
    for _, cfg, _, _ in runs[1:]:
        for key in ("seeds", "steps", "reads", "options", "graph_seed", "prior_information"):
            if getattr(cfg, key) != getattr(first, key):
                raise ValueError(f"runs differ in {key}: {getattr(first, key)} and {getattr(cfg, key)}")
    graphs = tuple(dict.fromkeys(g for _, c, _, _ in runs for g in c.graphs))
    noises = tuple(dict.fromkeys(b for _, c, _, _ in runs for b in c.noises))
    cells = [c for _, _, cs, _ in runs for c in cs]
    keys = [(c["graph"], c["noise"], c["steps"]) for c in cells]
    if len(set(keys)) != len(keys):
        raise ValueError("a cell is in more than one run")
    order = {(g, b): k for k, (g, b) in enumerate((g, b) for g in graphs for b in noises)}
    cells.sort(key=lambda c: (order[(c["graph"], c["noise"])], c["steps"]))
    secs: dict[str, Any] = {"per_graph": {}, "per_option": {}, "floors": 0.0, "runs": 0.0}
    for _, _, _, s in runs:
        for part in ("per_graph", "per_option"):
            for k, v in s[part].items():
                secs[part][k] = secs[part].get(k, 0.0) + v
        secs["floors"] += s["floors"]
        secs["runs"] += s["runs"]
    from dataclasses import replace

    return replace(first, graphs=graphs, noises=noises), cells, secs


def regenerate(paths: Sequence[Path], out: Path, command: str) -> Path:
    """``out``: the markdown of the runs in ``paths`` (``scale.json`` files), with each run's provenance."""
    from .provenance import markdown_header

    runs = [load(p) for p in paths]
    cfg, cells, secs = merge(runs)
    provs = [r[0] for r in runs]
    wall = sum(float(p.get("wall_seconds") or 0.0) for p in provs)
    head = [f"Written by `{command}` from {len(paths)} results file(s) (`scale.json` of each run, kept beside "
            "this file); the runs:", ""]
    for p, path in zip(provs, paths, strict=True):
        text = markdown_header(f"Run: `{path}`", p).replace("# Run:", "### Run:", 1).rstrip("\n")
        threads = p.get("blas_threads_env")
        head += [text, f"- BLAS threads in the command's environment: {threads or 'not set'} (the worker processes of "
                 "`--workers` 2 or more always run one)", ""]
    body_text = body(cfg, cells, goals(cfg, cells), secs, {"wall_seconds": wall})
    out.parent.mkdir(parents=True, exist_ok=True)
    out.write_text(f"# {TITLE}\n\n" + "\n".join(head) + "\n" + body_text.rstrip() + "\n")
    return out


def main(argv: Sequence[str] | None = None) -> int:
    p = argparse.ArgumentParser(prog="python -m dmsmd_ros.bench.scale_report",
                                description="Write bench scale's markdown from one or more scale.json files.")
    p.add_argument("results", nargs="+", type=Path, help="scale.json files of runs with the same set-up")
    p.add_argument("--out", type=Path, required=True, help="the markdown file to write")
    ns = p.parse_args(argv)
    import shlex

    cmd = "python -m dmsmd_ros.bench.scale_report " + " ".join(shlex.quote(str(x)) for x in ns.results) + \
        f" --out {shlex.quote(str(ns.out))}"
    print(regenerate(ns.results, ns.out, cmd))
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
