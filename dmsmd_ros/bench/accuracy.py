"""The accuracy grid — the paper's Fig. 2, extended.

8 agents on the six benchmark graphs, noise covariance ``R_ij = b I2`` for each b,
T steps, several seeds, anchor agent 0 at the origin.  For each (graph, b, seed)
one measurement stream is generated and *every* algorithm runs on it: the
centralized posterior, DSMD (``full``), DMSMD (``marginal``) — both as the paper
prints them (:data:`dmsmd_ros.core.pooling.PAPER`) —, GaBP in both forms
and circular BP with alpha = 0.8 (the paper's) and with the alpha that a small
sweep on separate tuning seeds found best for that (graph, b).  On the same streams the
options of the pooling algorithms run as :data:`VARIANTS` (readings, likelihood scale,
rounds, weights), and the causal reference (:mod:`.causal`) gives the floor of any algorithm
with k exchanges per step.  A long run on one graph measures how the gap shrinks with T.

Per run: error at T and averaged over steps 1..T (docs/design.md §4 ``error``), gap to
the centralized mean at T, NEES of every non-anchor agent at T, and the error
curve (for settling times).  :func:`aggregate` turns the runs into per-cell
statistics (the cells and the grid's configuration: :mod:`.accuracy_grid`); :mod:`.accuracy_report`
writes the tables, :mod:`.claims` checks the paper's statements.
"""

from __future__ import annotations

import argparse
import time
from collections.abc import Callable, Iterable, Sequence
from concurrent.futures import ProcessPoolExecutor
from dataclasses import asdict
from functools import lru_cache
from pathlib import Path
from typing import Any

import numpy as np

from ..core import measurements as meas
from ..core import metrics
from ..core.graphs import BENCHMARK_GRAPHS
from ..core.pooling import PAPER
from ..core.scenario import Scenario, make_scenario
from ..core.simulation import simulate
from ..core.weights import fastest_mixing
from . import stats
from .accuracy_grid import (
    ALGORITHMS,
    ASYMPTOTIC,
    CAUSAL_ROUNDS,
    TUNE_SEED_OFFSET,
    VARIANT_LABELS,
    VARIANTS,
    Cell,
    Cells,
    Config,
    Variant,
)
from .causal import causal_means


def add_arguments(p: argparse.ArgumentParser) -> None:
    c = Config()
    p.add_argument("--graphs", nargs="+", default=list(c.graphs), choices=list(BENCHMARK_GRAPHS))
    p.add_argument("--noises", nargs="+", type=float, default=list(c.noises), help="noise levels b (R = b I2)")
    p.add_argument("--seeds", type=int, default=c.seeds, help="evaluation seeds 0..S-1 (default %(default)s)")
    p.add_argument("--steps", type=int, default=c.steps, help="T (default %(default)s)")
    p.add_argument("--alphas", nargs="+", type=float, default=list(c.alphas), help="circular BP alpha sweep")
    p.add_argument("--tune-seeds", type=int, default=c.tune_seeds,
                   help=f"seeds {TUNE_SEED_OFFSET}.. used only to pick the best alpha (default %(default)s)")
    p.add_argument("--workers", type=int, default=c.workers, help="processes (default %(default)s)")
    p.add_argument("--variants", nargs="*", default=list(c.variants), choices=list(VARIANT_LABELS),
                   help="options of the pooling algorithms to run on the grid (default: all)")
    p.add_argument("--asymptotic-graph", default=c.asymptotic_graph, choices=list(BENCHMARK_GRAPHS))
    p.add_argument("--asymptotic-steps", type=int, default=c.asymptotic_steps,
                   help="length of the long run that measures the gap against T (default %(default)s)")
    p.add_argument("--asymptotic-seeds", type=int, default=c.asymptotic_seeds)
    p.add_argument("--redraw", type=Path, metavar="JSON",
                   help="run nothing: redraw accuracy_pareto.png from a committed accuracy.json (its cells' means "
                        "and its provenance; the footer names both revisions)")


def config_from(ns: argparse.Namespace) -> Config:
    return Config(graphs=tuple(ns.graphs), noises=tuple(ns.noises), seeds=ns.seeds, steps=ns.steps,
                  alphas=tuple(ns.alphas), tune_seeds=ns.tune_seeds, workers=ns.workers,
                  variants=tuple(ns.variants), asymptotic_graph=ns.asymptotic_graph,
                  asymptotic_steps=ns.asymptotic_steps, asymptotic_seeds=ns.asymptotic_seeds)


# ---------------------------------------------------------------------------
# one (graph, b, seed): every algorithm on the same measurements


def _one_run(sc: Any, algorithm: str, options: dict[str, Any], z: np.ndarray, steps: int, seed: int,
             central_means: np.ndarray | None) -> dict[str, Any]:
    r = simulate(sc, algorithm, steps, seed, options=options, record="own", measurements=z)
    mu, cov = metrics.own_estimates(r)
    truth = sc.positions
    err = metrics.error(mu, truth)
    free = [i for i in range(sc.n) if i not in sc.anchors]
    ne = metrics.nees(mu[-1:], cov[-1:], truth)[0][free]
    gap = float(metrics.gap(mu[-1:], central_means[-1:])[0]) if central_means is not None else 0.0
    rounds = sc.pooling.rounds if algorithm in ("full", "marginal") else 1
    return {
        "final_error": float(err[-1]),
        "mean_error": float(err[1:].mean()) if steps else float(err[0]),
        "gap": gap,
        "nees": float(ne.mean()),
        "curve": err,
        "means": mu,
        "bytes": float(metrics.payload_bytes(r.floats_sent).mean()) if steps else 0.0,
        "messages": 0.0 if algorithm == "centralized" else rounds * 2.0 * len(sc.edges) / sc.n,
    }


def _causal_run(sc: Scenario, z: np.ndarray, rounds: int, central_means: np.ndarray) -> dict[str, Any]:
    mu = causal_means(sc, z, rounds)
    err = metrics.error(mu, sc.positions)
    return {"final_error": float(err[-1]), "mean_error": float(err[1:].mean()) if len(err) > 1 else float(err[0]),
            "gap": float(metrics.gap(mu[-1:], central_means[-1:])[0]), "nees": float("nan"), "curve": err,
            "means": mu, "bytes": float("nan"), "messages": rounds * 2.0 * len(sc.edges) / sc.n}


@lru_cache(maxsize=16)
def _fastest(graph: str, agents: int) -> Any:
    sc = make_scenario(graph, agents)
    return fastest_mixing(sc.n, sc.edges)


def variant_scenario(sc: Scenario, graph: str, v: Variant) -> Scenario:
    """The grid cell's scenario with a variant's options (weights from the graph alone)."""
    out = sc.with_options(pooling=v.pooling)
    if v.weights == "fastest":
        out = out.with_weights("fastest", _fastest(graph, sc.n))
    elif v.weights != "metropolis":
        out = out.with_weights(v.weights)
    return out


def run_cell(graph: str, noise: float, seed: int, steps: int, agents: int,
             runs: Sequence[tuple[str, str, dict[str, Any]]], variants: Sequence[Variant] = (),
             causal: Sequence[int] = ()) -> dict[str, dict[str, Any]]:
    """``runs``: (label, algorithm, options) with the paper's options; ``variants``: the pooling
    options; ``causal``: the causal reference for these k; returns label -> figures (centralized first)."""
    sc = make_scenario(graph, agents, noise=noise, seed=seed, pooling=PAPER)
    z = meas.generate(sc, seed, steps)
    out = {"centralized": _one_run(sc, "centralized", {}, z, steps, seed, None)}
    cmu = out["centralized"]["means"]
    for lab, alg, opts in runs:
        out[lab] = _one_run(sc, alg, opts, z, steps, seed, cmu)
    for v in variants:
        out[v.label] = _one_run(variant_scenario(sc, graph, v), v.algorithm, {}, z, steps, seed, cmu)
    for k in causal:
        out[f"causal k={k}"] = _causal_run(sc, z, k, cmu)
    for v in out.values():
        del v["means"]
    return out


def _sweep_task(args: tuple[str, float, int, int, int, tuple[float, ...]]) -> tuple[str, float, int, dict]:
    graph, noise, seed, steps, agents, alphas = args
    runs = [(f"cbp@{a}", "cbp", {"cbp_alpha": a}) for a in alphas]
    res = run_cell(graph, noise, seed, steps, agents, runs)
    return graph, noise, seed, {a: res[f"cbp@{a}"]["final_error"] for a in alphas}


def _grid_task(args: tuple) -> tuple[str, float, int, dict]:
    graph, noise, seed, steps, agents, cbp_alpha, best_alpha, labels = args
    runs = [("full", "full", {}), ("marginal", "marginal", {}), ("gabp", "gabp", {}),
            ("gabp_online", "gabp_online", {}), ("cbp", "cbp", {"cbp_alpha": cbp_alpha}),
            ("cbp_best", "cbp", {"cbp_alpha": best_alpha})]
    variants = [v for v in VARIANTS if v.label in labels]
    return graph, noise, seed, run_cell(graph, noise, seed, steps, agents, runs, variants, CAUSAL_ROUNDS)


def _map(fn: Callable, tasks: list, workers: int, progress: Callable[[str], None]) -> list:
    out = []
    if workers <= 1:
        for k, t in enumerate(tasks):
            out.append(fn(t))
            progress(f"{k + 1}/{len(tasks)}")
        return out
    with ProcessPoolExecutor(workers) as ex:
        for k, r in enumerate(ex.map(fn, tasks)):
            out.append(r)
            progress(f"{k + 1}/{len(tasks)}")
    return out


# ---------------------------------------------------------------------------
# the grid


def sweep(cfg: Config, progress: Callable[[str], None]) -> dict[tuple[str, float], dict[str, Any]]:
    """Circular BP alpha sweep on the tuning seeds: mean error at T per alpha, and the best alpha."""
    tasks = [(g, b, TUNE_SEED_OFFSET + s, cfg.steps, cfg.agents, cfg.alphas)
             for g in cfg.graphs for b in cfg.noises for s in range(cfg.tune_seeds)]
    acc: dict[tuple[str, float], dict[float, list[float]]] = {}
    for g, b, _, errs in _map(_sweep_task, tasks, cfg.workers, lambda m: progress(f"sweep {m}")):
        cell = acc.setdefault((g, b), {a: [] for a in cfg.alphas})
        for a, e in errs.items():
            cell[a].append(e)
    out = {}
    for key, cell in acc.items():
        means = {a: float(np.mean(v)) for a, v in cell.items()}
        out[key] = {"mean_final_error": means, "best_alpha": min(means, key=means.get)}
    return out


def run_grid(cfg: Config, best: dict[tuple[str, float], dict[str, Any]],
             progress: Callable[[str], None]) -> list[tuple[str, float, int, dict]]:
    tasks = [(g, b, s, cfg.steps, cfg.agents, cfg.cbp_alpha, best[(g, b)]["best_alpha"], cfg.variants)
             for g in cfg.graphs for b in cfg.noises for s in range(cfg.seeds)]
    return _map(_grid_task, tasks, cfg.workers, lambda m: progress(f"grid {m}"))


def aggregate(results: Iterable[tuple[str, float, int, dict]], best: dict[tuple[str, float], dict[str, Any]],
              cbp_alpha: float, d: int = 2) -> Cells:
    acc: dict[tuple[str, float, str], list[dict[str, Any]]] = {}
    for g, b, _seed, res in sorted(results, key=lambda r: (r[0], r[1], r[2])):
        for alg, v in res.items():
            acc.setdefault((g, b, alg), []).append(v)
    cells: Cells = {}
    for (g, b, alg), runs in acc.items():
        alpha = cbp_alpha if alg == "cbp" else best[(g, b)]["best_alpha"] if alg == "cbp_best" else None
        cells[(g, b, alg)] = Cell(
            graph=g, noise=b, algorithm=alg,
            final=np.array([r["final_error"] for r in runs]),
            average=np.array([r["mean_error"] for r in runs]),
            gap=np.array([r["gap"] for r in runs]),
            nees=np.array([r["nees"] for r in runs]),
            curve=np.mean([r["curve"] for r in runs], axis=0),
            nees_interval=stats.nees_interval(d, len(runs)),
            alpha=alpha,
            bytes=float(np.mean([r["bytes"] for r in runs])),
            messages=float(np.mean([r["messages"] for r in runs])),
        )
    return cells


def raw_rows(results: Iterable[tuple[str, float, int, dict]], cells: Cells) -> list[dict[str, Any]]:
    rows = []
    for g, b, seed, res in results:
        for alg, v in res.items():
            rows.append({"graph": g, "noise": b, "seed": seed, "algorithm": alg, "alpha": cells[(g, b, alg)].alpha,
                         "final_error": v["final_error"], "mean_error": v["mean_error"], "gap": v["gap"],
                         "nees": v["nees"], "bytes": v["bytes"], "messages": v["messages"]})
    return rows


RAW_COLUMNS = ("graph", "noise", "seed", "algorithm", "alpha", "final_error", "mean_error", "gap", "nees", "bytes",
               "messages")


def _asymptotic_task(args: tuple) -> dict[str, np.ndarray]:
    graph, seed, steps, agents = args
    sc = make_scenario(graph, agents, noise=1.0, seed=seed, pooling=PAPER)
    z = meas.generate(sc, seed, steps)
    central = simulate(sc, "centralized", steps, seed, record="own", measurements=z).trace.own_means
    out = {"central_error": metrics.error(central, sc.positions)}
    by_label = {v.label: v for v in VARIANTS}
    for lab in ASYMPTOTIC:
        v = by_label.get(lab)
        sv = sc if v is None else variant_scenario(sc, graph, v)
        mu = simulate(sv, v.algorithm if v else lab, steps, seed, record="own", measurements=z).trace.own_means
        out[lab] = metrics.gap(mu, central)
    return out


def asymptotic(cfg: Config, progress: Callable[[str], None]) -> dict[str, Any]:
    """Gap to the centralized mean, relative to the centralized error, against T on one graph (b = 1),
    and the slope of its log against log T (-1/2: asymptotically efficient)."""
    tasks = [(cfg.asymptotic_graph, s, cfg.asymptotic_steps, cfg.agents) for s in range(cfg.asymptotic_seeds)]
    runs = _map(_asymptotic_task, tasks, cfg.workers, lambda m: progress(f"long run {m}"))
    ts = [t for t in (125, 250, 500, 1000, 2000, 4000, 8000, 16000) if t <= cfg.asymptotic_steps]
    cerr = np.mean([r["central_error"] for r in runs], axis=0)
    rows = {}
    for lab in ASYMPTOTIC:
        gap = np.mean([r[lab] for r in runs], axis=0)
        rel = [float(gap[t] / cerr[t]) for t in ts]
        slope = float(np.polyfit(np.log(ts), np.log(rel), 1)[0]) if len(ts) > 1 else float("nan")
        rows[lab] = {"relative_gap": rel, "slope": slope}
    return {"graph": cfg.asymptotic_graph, "noise": 1.0, "seeds": cfg.asymptotic_seeds, "t": ts, "rows": rows}


def curve_samples(cells: Cells, steps: int) -> dict[str, Any]:
    """Seed-mean error curves on a log-spaced set of steps (the JSON keeps them small)."""
    ts = sorted({0, *np.unique(np.geomspace(1, max(steps, 1), 40).astype(int)).tolist(), steps})
    ts = [t for t in ts if t <= steps]
    return {"t": ts, "curves": {f"{g}|{b:g}|{a}": c.curve[ts] for (g, b, a), c in cells.items()}}


def cells_from_json(data: dict[str, Any]) -> tuple[Cells, Config]:
    """The cells of a written ``accuracy.json``: each statistic as a one-element array of its seed mean (what
    the Pareto figure uses), and the grid's configuration."""
    cfg = Config(**{k: tuple(v) if isinstance(v, list) else v for k, v in data["config"].items()})
    cells: Cells = {}

    def num(v: Any) -> float:
        return float("nan") if v is None else float(v)

    for row in [*data["cells"], *data["variant_cells"]]:
        one = {k: np.array([row[f"{k}_mean" if k == "gap" else f"{k}_error_mean"]]) for k in ("final", "gap")}
        cells[(row["graph"], float(row["noise"]), row["algorithm"])] = Cell(
            graph=row["graph"], noise=float(row["noise"]), algorithm=row["algorithm"], final=one["final"],
            average=np.array([row["mean_error_mean"]]), gap=one["gap"], nees=np.array([num(row["nees_mean"])]),
            curve=np.zeros(1), nees_interval=tuple(row["nees_interval"]), alpha=row["alpha"],
            bytes=num(row["bytes_per_agent_step"]), messages=num(row["messages_per_agent_step"]))
    return cells, cfg


def redraw(source: Path, out: Path, prov: dict[str, Any]) -> list[Path]:
    """:func:`plots.pareto_figure` from a committed results file, without running the grid (56 min here):
    the footer keeps the data's provenance and names the revision that drew it."""
    import json

    from . import plots

    try:
        data = json.loads(source.read_text())
        cells, cfg = cells_from_json(data)
        data_prov = dict(data["provenance"])
    except (OSError, ValueError, KeyError, TypeError) as exc:
        raise SystemExit(f"error: {source}: not an accuracy.json written by this benchmark ({exc})") from None
    rev = prov["git_revision"][:10] + ("+dirty" if prov["uncommitted_changes"] else "")
    data_prov["command"] = f"{data_prov['command']}; figure redrawn by `{prov['command']}` at git {rev}"
    return [plots.pareto_figure(out / "accuracy_pareto.png", cells, cfg, data_prov)]


def run(ns: argparse.Namespace, out: Path, prov: dict[str, Any], log: Callable[[str], None]) -> list[Path]:
    from . import accuracy_report, claims, output, plots
    from .provenance import finish

    if ns.redraw is not None:
        return redraw(ns.redraw, out, prov)
    cfg = config_from(ns)
    started = time.perf_counter()
    best = sweep(cfg, log)
    results = run_grid(cfg, best, log)
    cells = aggregate(results, best, cfg.cbp_alpha)
    verdicts = claims.check(cells, cfg)
    long_run = asymptotic(cfg, log)
    goals = accuracy_report.goals(cells, cfg)
    prov = finish(prov, time.perf_counter() - started)
    data = {
        "config": asdict(cfg),
        "sweep": [{"graph": g, "noise": b, **v} for (g, b), v in best.items()],
        "cells": [c.summary() for (g, b, a), c in cells.items() if a in ALGORITHMS],
        "variants": [{"label": v.label, "algorithm": v.algorithm, "options": v.pooling.to_dict(), "weights": v.weights,
                      "method": v.method} for v in VARIANTS if v.label in cfg.variants],
        "variant_cells": [c.summary() for (g, b, a), c in cells.items() if a not in ALGORITHMS],
        "claims": verdicts,
        "goals": goals,
        "asymptotic": long_run,
        "error_curves": curve_samples(cells, cfg.steps),
    }
    files = [
        output.write_json(out / "accuracy.json", prov, data),
        output.write_csv(out / "accuracy.csv", prov, raw_rows(results, cells), RAW_COLUMNS),
        plots.accuracy_figure(out / "accuracy.png", cells, cfg, prov),
        plots.pareto_figure(out / "accuracy_pareto.png", cells, cfg, prov),
    ]
    files.append(output.write_markdown(out / "accuracy.md", "Accuracy grid (the paper's Fig. 2, extended)", prov,
                                       accuracy_report.body(cells, cfg, best, verdicts, goals, long_run)))
    return files
