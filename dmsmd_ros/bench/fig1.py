"""The paper's Fig. 1: the 8-agent ring, mean trajectories and error over time.

All algorithms run on the same measurement stream (noise R = b I2, default b = 1 as
in the paper's Omega_ij = I2); the centralized posterior is drawn as the reference.
Writes ``fig1.png`` (trajectories of every agent's own-position mean per algorithm,
true positions as squares; error vs step below), ``fig1.csv`` (the error curves),
``fig1.json`` and ``fig1.md`` (final errors and settling times).
"""

from __future__ import annotations

import argparse
import time
from collections.abc import Callable
from pathlib import Path
from typing import Any

import numpy as np

from ..core import measurements as meas
from ..core import metrics
from ..core.pooling import PAPER
from ..core.scenario import make_scenario
from ..core.simulation import simulate
from . import stats

RUNS: tuple[tuple[str, str, dict[str, Any]], ...] = (
    ("centralized", "centralized", {}),
    ("full", "full", {}),
    ("marginal", "marginal", {}),
    ("gabp", "gabp", {}),
    ("gabp_online", "gabp_online", {}),
    ("cbp", "cbp", {"cbp_alpha": 0.8}),
)
FRACTIONS = (0.1, 0.02, 0.01)


def add_arguments(p: argparse.ArgumentParser) -> None:
    p.add_argument("--agents", type=int, default=8)
    p.add_argument("--steps", type=int, default=1600)
    p.add_argument("--noise", type=float, default=1.0, help="b in R = b I2 (default %(default)s)")
    p.add_argument("--seed", type=int, default=0)


def run(ns: argparse.Namespace, out: Path, prov: dict[str, Any], log: Callable[[str], None]) -> list[Path]:
    from . import output, plots
    from .provenance import finish

    started = time.perf_counter()
    sc = make_scenario("ring", ns.agents, noise=ns.noise, seed=ns.seed, pooling=PAPER)  # the paper's Fig. 1
    z = meas.generate(sc, ns.seed, ns.steps)
    means: dict[str, np.ndarray] = {}
    errors: dict[str, np.ndarray] = {}
    gaps: dict[str, float] = {}
    for lab, alg, opts in RUNS:
        log(lab)
        r = simulate(sc, alg, ns.steps, ns.seed, options=opts, record="own", measurements=z)
        mu, _ = metrics.own_estimates(r)
        means[lab] = mu
        errors[lab] = metrics.error(mu, sc.positions)
        gaps[lab] = float(metrics.gap(mu[-1:], means["centralized"][-1:])[0])
    rows = [{"t": t, **{lab: float(e[t]) for lab, e in errors.items()}} for t in range(ns.steps + 1)]
    summary = {lab: {"final_error": float(e[-1]), "gap": gaps[lab],
                     **{f"settle_{f:g}": stats.settle_time(e, f) for f in FRACTIONS}} for lab, e in errors.items()}
    prov = finish(prov, time.perf_counter() - started)
    title = f"{ns.agents}-agent ring, R = {ns.noise:g}·I2, {ns.steps} steps, seed {ns.seed}"
    files = [
        output.write_csv(out / "fig1.csv", prov, rows, ["t", *errors]),
        output.write_json(out / "fig1.json", prov, {"config": vars_of(ns), "summary": summary,
                                                   "truth": sc.positions}),
        plots.fig1_figure(out / "fig1.png", sc.positions, means, errors, prov, title),
    ]
    files.append(output.write_markdown(out / "fig1.md", "Fig. 1: the 8-agent ring", prov,
                                       _body(summary, ns, title)))
    return files


def vars_of(ns: argparse.Namespace) -> dict[str, Any]:
    return {k: v for k, v in vars(ns).items() if k in ("agents", "steps", "noise", "seed")}


def _body(summary: dict[str, dict[str, Any]], ns: argparse.Namespace, title: str) -> str:
    from .output import num, table

    def settle(v: int | None) -> str:
        return f"> {ns.steps}" if v is None else str(v)

    rows = [[lab, num(s["final_error"]), num(s["gap"]), *[settle(s[f"settle_{f:g}"]) for f in FRACTIONS]]
            for lab, s in summary.items()]
    slow = [lab for lab in ("gabp", "gabp_online", "cbp")
            if _t(summary[lab], 0.01) > max(_t(summary["marginal"], 0.01), _t(summary["full"], 0.01))]
    return "\n".join([
        f"{title}; every algorithm on the same measurements; error = mean over agents of ‖μ_i(x_i) − x_i‖.",
        "",
        "![trajectories and error over time](fig1.png)",
        "",
        table(["algorithm", f"error at T={ns.steps}", "gap to centralized at T",
               *[f"steps to < {f:g} × initial error" for f in FRACTIONS]], rows),
        "",
        "The paper: \"The BP algorithms converge slower than the proposed distributed and marginal SMD "
        "algorithms.\" Here, of GaBP (standard), GaBP (online) and circular BP, those that take longer than both "
        f"DSMD and DMSMD to get below 1% of the initial error: {', '.join(slow) if slow else 'none'}.",
        "",
        "Raw error curves: `fig1.csv`.",
    ])


def _t(s: dict[str, Any], f: float) -> float:
    v = s[f"settle_{f:g}"]
    return float("inf") if v is None else float(v)
