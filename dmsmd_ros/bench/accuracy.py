"""The accuracy grid — the paper's Fig. 2, extended (issue 5, "Accuracy grid").

8 agents on the six benchmark graphs, noise covariance ``R_ij = b I2`` for each b,
T steps, several seeds, anchor agent 0 at the origin.  For each (graph, b, seed)
one measurement stream is generated and *every* algorithm runs on it: the
centralized posterior, DSMD (``full``), DMSMD (``marginal``), GaBP in both forms
and circular BP with alpha = 0.8 (the paper's) and with the alpha that a small
sweep on separate tuning seeds found best for that (graph, b).

Per run: error at T and averaged over steps 1..T (DESIGN.md §4 ``error``), gap to
the centralized mean at T, NEES of every non-anchor agent at T, and the error
curve (for settling times).  :func:`aggregate` turns the runs into per-cell
statistics; :mod:`.accuracy_report` writes the tables, :mod:`.claims` checks the
paper's statements.
"""

from __future__ import annotations

import argparse
import time
from collections.abc import Callable, Iterable, Sequence
from concurrent.futures import ProcessPoolExecutor
from dataclasses import asdict, dataclass
from pathlib import Path
from typing import Any

import numpy as np

from ..core import measurements as meas
from ..core import metrics
from ..core.graphs import BENCHMARK_GRAPHS
from ..core.scenario import make_scenario
from ..core.simulation import simulate
from . import stats

#: the columns of the tables, in order; ``cbp_best`` is circular BP with the swept alpha
ALGORITHMS = ("centralized", "full", "marginal", "gabp", "gabp_online", "cbp", "cbp_best")
SETTLE_FRACTIONS = (0.1, 0.02)
TUNE_SEED_OFFSET = 1000


@dataclass(frozen=True)
class Config:
    graphs: tuple[str, ...] = tuple(BENCHMARK_GRAPHS)
    noises: tuple[float, ...] = (1.0, 2.0, 5.0, 10.0)
    seeds: int = 20
    steps: int = 500
    alphas: tuple[float, ...] = (0.2, 0.4, 0.6, 0.8, 0.9, 1.0)
    cbp_alpha: float = 0.8
    tune_seeds: int = 3
    agents: int = 8
    workers: int = 1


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


def config_from(ns: argparse.Namespace) -> Config:
    return Config(graphs=tuple(ns.graphs), noises=tuple(ns.noises), seeds=ns.seeds, steps=ns.steps,
                  alphas=tuple(ns.alphas), tune_seeds=ns.tune_seeds, workers=ns.workers)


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
    return {
        "final_error": float(err[-1]),
        "mean_error": float(err[1:].mean()) if steps else float(err[0]),
        "gap": gap,
        "nees": float(ne.mean()),
        "curve": err,
        "means": mu,
    }


def run_cell(graph: str, noise: float, seed: int, steps: int, agents: int,
             runs: Sequence[tuple[str, str, dict[str, Any]]]) -> dict[str, dict[str, Any]]:
    """``runs``: (label, algorithm, options); returns label -> figures (centralized always first)."""
    sc = make_scenario(graph, agents, noise=noise, seed=seed)
    z = meas.generate(sc, seed, steps)
    out = {"centralized": _one_run(sc, "centralized", {}, z, steps, seed, None)}
    cmu = out["centralized"]["means"]
    for lab, alg, opts in runs:
        out[lab] = _one_run(sc, alg, opts, z, steps, seed, cmu)
    for v in out.values():
        del v["means"]
    return out


def _sweep_task(args: tuple[str, float, int, int, int, tuple[float, ...]]) -> tuple[str, float, int, dict]:
    graph, noise, seed, steps, agents, alphas = args
    runs = [(f"cbp@{a}", "cbp", {"cbp_alpha": a}) for a in alphas]
    res = run_cell(graph, noise, seed, steps, agents, runs)
    return graph, noise, seed, {a: res[f"cbp@{a}"]["final_error"] for a in alphas}


def _grid_task(args: tuple[str, float, int, int, int, float, float]) -> tuple[str, float, int, dict]:
    graph, noise, seed, steps, agents, cbp_alpha, best_alpha = args
    runs = [("full", "full", {}), ("marginal", "marginal", {}), ("gabp", "gabp", {}),
            ("gabp_online", "gabp_online", {}), ("cbp", "cbp", {"cbp_alpha": cbp_alpha}),
            ("cbp_best", "cbp", {"cbp_alpha": best_alpha})]
    return graph, noise, seed, run_cell(graph, noise, seed, steps, agents, runs)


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
    tasks = [(g, b, s, cfg.steps, cfg.agents, cfg.cbp_alpha, best[(g, b)]["best_alpha"])
             for g in cfg.graphs for b in cfg.noises for s in range(cfg.seeds)]
    return _map(_grid_task, tasks, cfg.workers, lambda m: progress(f"grid {m}"))


@dataclass
class Cell:
    """Statistics of one (graph, b, algorithm) over the seeds."""

    graph: str
    noise: float
    algorithm: str
    final: np.ndarray  # (S,) error at T per seed
    average: np.ndarray  # (S,) error averaged over steps 1..T
    gap: np.ndarray  # (S,)
    nees: np.ndarray  # (S,) mean NEES over the non-anchor agents
    curve: np.ndarray  # (T+1,) seed-mean error curve
    nees_interval: tuple[float, float]
    alpha: float | None = None

    @property
    def nees_mean(self) -> float:
        return float(np.mean(self.nees))

    @property
    def nees_class(self) -> str:
        return stats.nees_class(self.nees_mean, self.nees_interval)

    def settle(self, fraction: float) -> int | None:
        return stats.settle_time(self.curve, fraction)

    def summary(self) -> dict[str, Any]:
        out = {
            "graph": self.graph, "noise": self.noise, "algorithm": self.algorithm, "alpha": self.alpha,
            "seeds": len(self.final),
            "final_error_mean": float(self.final.mean()), "final_error_std": float(self.final.std(ddof=1))
            if len(self.final) > 1 else 0.0,
            "mean_error_mean": float(self.average.mean()), "mean_error_std": float(self.average.std(ddof=1))
            if len(self.average) > 1 else 0.0,
            "gap_mean": float(self.gap.mean()), "gap_std": float(self.gap.std(ddof=1)) if len(self.gap) > 1 else 0.0,
            "nees_mean": self.nees_mean, "nees_interval": list(self.nees_interval), "nees_class": self.nees_class,
        }
        for f in SETTLE_FRACTIONS:
            out[f"settle_{f:g}"] = self.settle(f)
        return out


Cells = dict[tuple[str, float, str], Cell]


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
        )
    return cells


def raw_rows(results: Iterable[tuple[str, float, int, dict]], cells: Cells) -> list[dict[str, Any]]:
    rows = []
    for g, b, seed, res in results:
        for alg, v in res.items():
            rows.append({"graph": g, "noise": b, "seed": seed, "algorithm": alg, "alpha": cells[(g, b, alg)].alpha,
                         "final_error": v["final_error"], "mean_error": v["mean_error"], "gap": v["gap"],
                         "nees": v["nees"]})
    return rows


RAW_COLUMNS = ("graph", "noise", "seed", "algorithm", "alpha", "final_error", "mean_error", "gap", "nees")


def curve_samples(cells: Cells, steps: int) -> dict[str, Any]:
    """Seed-mean error curves on a log-spaced set of steps (the JSON keeps them small)."""
    ts = sorted({0, *np.unique(np.geomspace(1, max(steps, 1), 40).astype(int)).tolist(), steps})
    ts = [t for t in ts if t <= steps]
    return {"t": ts, "curves": {f"{g}|{b:g}|{a}": c.curve[ts] for (g, b, a), c in cells.items()}}


def run(ns: argparse.Namespace, out: Path, prov: dict[str, Any], log: Callable[[str], None]) -> list[Path]:
    from . import accuracy_report, claims, output, plots
    from .provenance import finish

    cfg = config_from(ns)
    started = time.perf_counter()
    best = sweep(cfg, log)
    results = run_grid(cfg, best, log)
    cells = aggregate(results, best, cfg.cbp_alpha)
    verdicts = claims.check(cells, cfg)
    prov = finish(prov, time.perf_counter() - started)
    data = {
        "config": asdict(cfg),
        "sweep": [{"graph": g, "noise": b, **v} for (g, b), v in best.items()],
        "cells": [c.summary() for c in cells.values()],
        "claims": verdicts,
        "error_curves": curve_samples(cells, cfg.steps),
    }
    files = [
        output.write_json(out / "accuracy.json", prov, data),
        output.write_csv(out / "accuracy.csv", prov, raw_rows(results, cells), RAW_COLUMNS),
        plots.accuracy_figure(out / "accuracy.png", cells, cfg, prov),
    ]
    files.append(output.write_markdown(out / "accuracy.md", "Accuracy grid (the paper's Fig. 2, extended)", prov,
                                       accuracy_report.body(cells, cfg, best, verdicts)))
    return files
