"""Held-out layouts of the nonlinear benchmark: families of networks that neither the start nor the update
was tuned on (core/layouts.py), every seed a new layout with its own measurements.

The start (core/initialization.py, core/trilateration.py) was built on seeds 0-9 of ``mixed40`` and
``corridor20``; these cells use seeds from :data:`FIRST_SEED` on, and add members of the same
families with other sizes, aspect ratios and bearing fractions.  Every run uses the benchmark's
default options (GVI, the 100-step ramp, likelihood scale 3).  Per seed: the rigidity check, the
layout's conditioning (the largest Cramér-Rao standard deviation of an agent's position at T over the
range noise), the start's error, time and rounds of messages; centralized GVI and marginal DMSMD from
the measurement-derived start (what the batch and, with the start in the agents, the ROS nodes use),
and for the two cases that folded before also from the anchors' centroid.  The reference is the batch
MAP from the truth, the start and every run's end, the best cost kept (core/map_estimate.py).

A run is *folded* when its error at T exceeds ``FOLD_FACTOR`` x the MAP's and the optimum reached from its
end costs more than :data:`AMBIGUOUS` above the MAP's (the data reject it); an end within
:data:`AMBIGUOUS` of the MAP's cost is a rival the data cannot rule out (*ambiguous*), and a layout whose
MAP search met such a rival is an ambiguous layout (reported, not hidden).  *flagged*: the run's own
residual test (core/fold_test.py) names an agent; *network-flagged*: the network's goodness of fit
(core/fold_test.py) rejects the run's end; *caught*: flagged either way.
"""

from __future__ import annotations

import argparse
import time
from collections.abc import Callable
from dataclasses import dataclass, replace
from pathlib import Path
from typing import Any

import numpy as np
import scipy.linalg

from ..core import fold_test, initialization, layouts, metrics, rigidity
from ..core import measurements as meas
from ..core.map_estimate import batch_map
from ..core.scenario import Prior, Scenario
from ..core.simulation import simulate

#: seeds 0-9 of mixed40 and corridor20 were used while the start was built; these are new
FIRST_SEED = 100
#: half a chi^2 of 25: a distinct optimum this close to the MAP's cost is one the data cannot rule out
AMBIGUOUS = 12.5
FOLD_FACTOR = 10.0


@dataclass(frozen=True)
class Family:
    name: str
    layout: layouts.Layout
    centroid: bool = False  # also run from the anchors' centroid (the start of the ROS agents before)


FAMILIES = (
    Family("mixed40", layouts.MIXED40, centroid=True),
    Family("corridor20", layouts.CORRIDOR20, centroid=True),
    Family("mixed100", replace(layouts.MIXED40, n=100, width=80.0, height=80.0)),
    Family("range100", replace(layouts.UNIFORM100, radius=22.0)),
    Family("mixed60-bearings30", replace(layouts.MIXED40, n=60, width=70.0, height=50.0, bearing_fraction=0.3)),
    Family("corridor30-5m", replace(layouts.CORRIDOR20, n=30, width=60.0, height=5.0)),
    Family("corridor16-8m", replace(layouts.CORRIDOR20, n=16, width=30.0, height=8.0, radius=9.0)),
)
#: the variants run on every seed: label, algorithm, prior mean
RUNS = (("centralized", "centralized", "auto"), ("marginal", "marginal", "auto"))
CENTROID_RUNS = (("centralized from centroid", "centralized", "centroid"),
                 ("marginal from centroid", "marginal", "centroid"))
#: the variants the goals are judged on
GOAL_RUNS = ("marginal", "centralized")


def scenario(family: Family, seed: int, options: dict[str, Any]) -> Scenario:
    return layouts.make(family.layout.with_options(prior=Prior(), **options), seed)


def crlb(sc: Scenario, steps: int) -> np.ndarray:
    """Per free agent, the largest standard deviation of its position that the Cramér-Rao bound of the
    measurements of ``steps`` steps (weighted by ``alpha_t``) allows at the true positions."""
    n, d = sc.n, sc.d
    e = sc.directed_edges
    total = sum(sc.alpha(t) for t in range(steps))
    info = np.zeros((n * d, n * d))
    for model, ks in sc.model_groups:
        m = model.z_dim(d)
        jac = model.jacobian(sc.positions[e[ks, 0]], sc.positions[e[ks, 1]])
        idx = np.concatenate([e[ks, :1] * d + np.arange(d), e[ks, 1:] * d + np.arange(d)], axis=1)
        blocks = np.einsum("kai,kab,kbj->kij", jac, sc.noise_information[ks, :m, :m], jac)
        np.add.at(info, (idx[:, :, None], idx[:, None, :]), total * blocks)
    free = np.ones(n, dtype=bool)
    free[list(sc.anchors)] = False
    cols = (np.flatnonzero(free)[:, None] * d + np.arange(d)).ravel()
    k = np.arange(int(free.sum()))
    try:  # a layout the measurements do not determine (an agent free to move) has no bound: inf
        factor = scipy.linalg.cho_factor(info[np.ix_(cols, cols)])
    except np.linalg.LinAlgError:
        return np.full(len(k), np.inf)
    cov = scipy.linalg.cho_solve(factor, np.eye(len(cols)))
    largest = np.linalg.eigvalsh(cov.reshape(len(k), d, len(k), d)[k, :, k, :])[:, -1]
    bound = np.full(len(k), np.inf)  # numerically singular: a variance that is not positive
    ok = np.isfinite(largest) & (largest > 0)
    bound[ok] = np.sqrt(largest[ok])
    return bound


def run_seed(family: Family, seed: int, steps: int, options: dict[str, Any]) -> dict[str, Any]:
    """Every variant on one layout of ``family`` (its positions, edges and measurements from ``seed``)."""
    sc = scenario(family, seed, options)
    free = np.ones(sc.n, dtype=bool)
    free[list(sc.anchors)] = False
    well = rigidity.check(sc)
    z = meas.generate(sc, seed, steps)
    started = time.perf_counter()
    resolved, init = initialization.resolve_start(sc, z)
    start_seconds = time.perf_counter() - started
    start = resolved.prior.points
    variants = RUNS + (CENTROID_RUNS if family.centroid else ())
    ends: dict[str, tuple[np.ndarray, np.ndarray, float]] = {}
    for label, algorithm, mean in variants:
        s = resolved if mean == "auto" else sc.with_options(prior=replace(sc.prior, mean=mean))
        t0 = time.perf_counter()
        res = simulate(s, algorithm, steps, seed, record="own", measurements=z)
        mu, cov = metrics.own_estimates(res)
        ends[label] = (mu, cov, time.perf_counter() - t0)
    ref = batch_map(sc, z, starts=[start] + [mu[-1] for mu, _, _ in ends.values()])
    map_error = float(np.linalg.norm(ref.positions[free] - sc.positions[free], axis=1).mean())
    sigma = float(np.sqrt(np.median(sc.noise_cov[[k for k, m in enumerate(sc.models) if m != "bearing"], 0, 0])))
    out: dict[str, Any] = {
        "family": family.name, "seed": seed, "agents": sc.n, "edges": len(sc.edges), "well_posed": well.ok,
        "warnings": well.warnings(sc), "crlb_over_sigma": float(crlb(sc, steps).max() / sigma),
        "map_error": map_error, "map_rival": None if ref.rival_cost is None else ref.rival_cost - ref.cost,
        "ambiguous": ref.rival_cost is not None and ref.rival_cost - ref.cost < AMBIGUOUS,
        "start_error": float(np.linalg.norm(start[free] - sc.positions[free], axis=1).mean()),
        "start_seconds": start_seconds, "start_rounds": init.rounds, "start_steps": init.steps,
        "start_rivals": init.rivals, "runs": {},
    }
    for label, (mu, cov, wall) in ends.items():
        err = metrics.error(mu[:, free], sc.positions[free])
        ratio = float(err[-1] / map_error)
        excess = batch_map(sc, z, x0=mu[-1]).cost - ref.cost
        test = fold_test.own_estimate_test(sc, z, mu[-1], cov[-1])
        fit = fold_test.network_fit(sc, z, mu[-1])
        out["runs"][label] = {
            "final_error": float(err[-1]), "ratio_to_map": ratio, "end_excess": float(excess),
            "folded": bool(ratio > FOLD_FACTOR and excess > AMBIGUOUS),
            "ambiguous_end": bool(ratio > FOLD_FACTOR and excess <= AMBIGUOUS),
            "flagged": len(test.flagged), "network_flagged": fit.flagged, "network_fit_p": fit.p_value,
            "seconds": wall,
        }
    return out


def _job(job: tuple[Family, int, int, dict[str, Any]]) -> dict[str, Any]:
    family, seed, steps, options = job
    row = run_seed(family, seed, steps, options)
    ratios = ", ".join(f"{lab} x{r['ratio_to_map']:.2f}{' FOLDED' if r['folded'] else ''}"
                       f"{' flagged ' + str(r['flagged']) if r['flagged'] else ''}"
                       f"{' network-flagged' if r['network_flagged'] else ''}" for lab, r in row["runs"].items())
    print(f"{family.name} seed {seed} ({'well posed' if row['well_posed'] else 'not well posed'}, start error "
          f"{row['start_error']:.2f} m, MAP error {row['map_error']:.3f} m): {ratios}", flush=True)
    return row


def run_layouts(families: list[Family], seeds: int, steps: int, options: dict[str, Any], workers: int,
        log: Callable[[str], None]) -> list[dict[str, Any]]:
    """Every seed of every family (in ``workers`` processes, the largest first); rows in family, seed order."""
    jobs = [(f, FIRST_SEED + k, steps, options) for f in families for k in range(seeds)]
    if workers <= 1:
        return [_job(j) for j in jobs]
    from .workers import process_pool

    order = sorted(range(len(jobs)), key=lambda k: -jobs[k][0].layout.n)
    with process_pool(workers) as pool:
        futures = {k: pool.submit(_job, jobs[k]) for k in order}
        rows = [futures[k].result() for k in range(len(jobs))]
    log(f"{len(jobs)} held-out layouts in {workers} processes")
    return rows


def cells(rows: list[dict[str, Any]]) -> list[dict[str, Any]]:
    """Per family: the seeds, the well-posed ones, and per variant over the well-posed seeds the median
    and largest ratio to the MAP, the folded, ambiguous and flagged runs."""
    out = []
    for name in dict.fromkeys(r["family"] for r in rows):
        rs = [r for r in rows if r["family"] == name]
        well = [r for r in rs if r["well_posed"]]
        cell: dict[str, Any] = {
            "family": name, "agents": rs[0]["agents"], "seeds": len(rs), "well_posed": len(well),
            "ambiguous_layouts": sum(r["ambiguous"] for r in well),
            "start_error_median": float(np.median([r["start_error"] for r in rs])),
            "start_seconds_median": float(np.median([r["start_seconds"] for r in rs])),
            "start_rounds_median": float(np.median([r["start_rounds"] for r in rs])),
            "start_steps_max": int(max(r["start_steps"] for r in rs)),
            "crlb_over_sigma_max": float(max(r["crlb_over_sigma"] for r in well)) if well else None,
            "runs": {},
        }
        for label in rs[0]["runs"]:
            got = [r["runs"][label] for r in well]
            ratios = [g["ratio_to_map"] for g in got]
            clear = [r["runs"][label]["ratio_to_map"] for r in well if not r["ambiguous"]]
            cell["runs"][label] = {
                "ratio_to_map_median": float(np.median(ratios)) if got else float("nan"),
                "ratio_to_map_max": float(max(ratios)) if got else float("nan"),
                "ratio_to_map_max_unambiguous": float(max(clear)) if clear else float("nan"),
                "folded": sum(g["folded"] for g in got), "ambiguous_ends": sum(g["ambiguous_end"] for g in got),
                "flagged": sum(g["flagged"] > 0 for g in got),
                "network_flagged": sum(g["network_flagged"] for g in got),
                "folded_caught": sum(g["folded"] and (g["flagged"] > 0 or g["network_flagged"]) for g in got),
                "seconds_median": float(np.median([g["seconds"] for g in got])) if got else float("nan"),
            }
        out.append(cell)
    return out


def _worst(values: list[float]) -> float:
    finite = [v for v in values if v == v]
    return max(finite) if finite else float("nan")


def goals(cell_list: list[dict[str, Any]]) -> list[dict[str, Any]]:
    """Median <= 1.10x the MAP, every seed <= 1.5x, no fold: on the well-posed seeds of every family, for
    marginal DMSMD and centralized GVI from the measurement-derived start."""
    out = []
    for label in GOAL_RUNS:
        fam = [c for c in cell_list if c["well_posed"]]
        med = [c["runs"][label]["ratio_to_map_median"] for c in fam]
        mx = [c["runs"][label]["ratio_to_map_max"] for c in fam]
        folds = sum(c["runs"][label]["folded"] for c in fam)
        clear = [c["runs"][label]["ratio_to_map_max_unambiguous"] for c in fam]
        worst_med = max(zip(med, [c["family"] for c in fam], strict=True), default=(float("nan"), "-"))
        worst_max = max(zip(mx, [c["family"] for c in fam], strict=True), default=(float("nan"), "-"))
        out += [
            {"goal": f"held-out layouts, {label}: median <= 1.10x the MAP in every family (well-posed seeds)",
             "measured": f"worst {worst_med[0]:.2f}x ({worst_med[1]}); {sum(m <= 1.10 for m in med)} of "
                         f"{len(fam)} families within", "met": all(m <= 1.10 for m in med)},
            {"goal": f"held-out layouts, {label}: every well-posed seed <= 1.5x the MAP",
             "measured": f"worst {worst_max[0]:.2f}x ({worst_max[1]}); "
                         f"{sum(m <= 1.5 for m in mx)} of {len(fam)} families within; without the "
                         f"{sum(c['ambiguous_layouts'] for c in fam)} ambiguous layouts (a rival within "
                         f"{AMBIGUOUS:g} of the MAP's cost): worst {_worst(clear):.2f}x, "
                         f"{sum(m <= 1.5 for m in clear if m == m)} of {sum(m == m for m in clear)} families within",
             "met": all(m <= 1.5 for m in mx)},
            {"goal": f"held-out layouts, {label}: no folded run on a well-posed seed",
             "measured": f"{folds} folded of {sum(c['well_posed'] for c in fam)} runs", "met": folds == 0},
        ]
    return out


RUN_COLUMNS = ("final_error", "ratio_to_map", "end_excess", "folded", "ambiguous_end", "flagged", "network_flagged",
               "network_fit_p", "seconds")


def csv_rows(rows: list[dict[str, Any]]) -> list[dict[str, Any]]:
    out = []
    for r in rows:
        base = {k: r[k] for k in ("family", "seed", "agents", "edges", "well_posed", "ambiguous", "crlb_over_sigma",
                                  "map_error", "start_error", "start_seconds", "start_rounds", "start_steps")}
        for label, g in r["runs"].items():
            out.append({**base, "run": label, **{k: g[k] for k in RUN_COLUMNS}})
    return out


CSV_COLUMNS = ["family", "seed", "agents", "edges", "well_posed", "ambiguous", "crlb_over_sigma", "map_error",
               "start_error", "start_seconds", "start_rounds", "start_steps", "run", "final_error", "ratio_to_map",
               "end_excess", "folded", "ambiguous_end", "flagged", "network_flagged", "network_fit_p", "seconds"]


def add_arguments(p: argparse.ArgumentParser) -> None:
    p.add_argument("--steps", type=int, default=500)
    p.add_argument("--seeds", type=int, default=10, help=f"seeds per family, from {FIRST_SEED} on")
    p.add_argument("--families", nargs="+", default=[f.name for f in FAMILIES], choices=[f.name for f in FAMILIES])
    p.add_argument("--centroid", action=argparse.BooleanOptionalAction, default=True,
                   help="also run the two families that folded before from the anchors' centroid (default on)")
    p.add_argument("--jobs", type=int, default=1, help="layouts run in this many processes (results identical)")


def run(ns: argparse.Namespace, out: Path, prov: dict[str, Any], log: Callable[[str], None]) -> list[Path]:
    from . import nonlinear, output
    from .provenance import finish

    started = time.perf_counter()
    options = {"pooling": nonlinear.DEFAULT_POOLING, "step_size": nonlinear.DEFAULT_STEP,
               "gvi": nonlinear.DEFAULT_GVI}
    fams = [f if ns.centroid else replace(f, centroid=False) for f in FAMILIES if f.name in ns.families]
    rows = run_layouts(fams, ns.seeds, ns.steps, options, ns.jobs, log)
    cell_list = cells(rows)
    prov = finish(prov, time.perf_counter() - started)
    data = {"config": {"steps": ns.steps, "seeds": ns.seeds, "first_seed": FIRST_SEED, "fold_factor": FOLD_FACTOR,
                       "ambiguous": AMBIGUOUS, "families": {f.name: f.layout.label() for f in fams},
                       "pooling": nonlinear.DEFAULT_POOLING.label(), "step": nonlinear.DEFAULT_STEP.to_dict()},
            "cells": cell_list, "goals": goals(cell_list), "rows": rows}
    return [output.write_json(out / "held_out.json", prov, data),
            output.write_csv(out / "held_out.csv", prov, csv_rows(rows), CSV_COLUMNS),
            output.write_markdown(out / "held_out.md", "Nonlinear localization on held-out layouts", prov,
                                  _body(data))]


def _body(data: dict[str, Any]) -> str:
    from .output import num, table

    cfg = data["config"]
    parts = [
        f"T = {cfg['steps']}, {cfg['seeds']} seeds per family (seeds {cfg['first_seed']} on: each a new layout, "
        f"anchors and measurements), pooling {cfg['pooling']}, step {cfg['step']}.  A run is *folded* when its "
        f"error at T exceeds {cfg['fold_factor']:g}x the MAP's and the optimum reached from its end costs more "
        f"than {cfg['ambiguous']:g} above the MAP's; *flagged*: the run's own residual test names an agent; "
        "*network-flagged*: the network's goodness of fit rejects the run's end; *caught*: either.  "
        "Ratios and folds count the well-posed seeds (rigidity check passed) only; the other seeds are listed "
        "in the CSV.  The MAP: scipy least squares from the truth, the start and every run's end, best cost kept, "
        "with no prior from the start.",
        "",
        "Families: " + "; ".join(f"**{k}**: {v}" for k, v in cfg["families"].items()) + ".",
        "",
    ]
    header = ["family", "run", "well-posed seeds", "median x MAP", "max x MAP", "folded", "ambiguous ends",
              "flagged", "network-flagged", "folded and caught", "start error (m, median)", "start s (median)",
              "run s (median)"]
    body = []
    for c in data["cells"]:
        for label, r in c["runs"].items():
            body.append([c["family"], label, f"{c['well_posed']}/{c['seeds']}", r["ratio_to_map_median"],
                         r["ratio_to_map_max"], r["folded"], r["ambiguous_ends"], r["flagged"],
                         r["network_flagged"], r["folded_caught"],
                         c["start_error_median"], c["start_seconds_median"], r["seconds_median"]])
    parts += [table(header, body), "", "## Goals", ""]
    parts.append(table(["goal", "measured", "met"],
                       [[g["goal"], g["measured"], "yes" if g["met"] else "**no**"] for g in data["goals"]]))
    parts += ["", "## Every seed", ""]
    seed_rows = []
    for r in data["rows"]:
        runs = "; ".join(f"{lab} {num(g['ratio_to_map'])}x{' FOLD' if g['folded'] else ''}"
                         f"{' flagged ' + str(g['flagged']) if g['flagged'] else ''}"
                         f"{' network-flagged' if g['network_flagged'] else ''}" for lab, g in r["runs"].items())
        posed = "no" if not r["well_posed"] else (f"yes, ambiguous (rival +{r['map_rival']:.1f})" if r["ambiguous"]
                                                  else "yes")
        seed_rows.append([r["family"], str(r["seed"]), posed, r["map_error"],
                          r["start_error"], runs])
    parts.append(table(["family", "seed", "well-posed", "MAP error (m)", "start error (m)", "runs (error / MAP)"],
                       seed_rows))
    return "\n".join(parts)
