"""The paper's distributed-mapping example: 7 robots, 1000 RBF features, marginal vs full-state vs centralized.

Every algorithm runs on the same streams (``scenarios/office7.yaml``, data seed 0, 100k steps
of B = 10 points): centralized diagonal GVI over all weights (the reference), full-state
DGVI, marginal DGVI (the paper) and isolated robots, then the variants of the marginal one
(likelihood scale c = n and c = 1 besides the default c = holders, one point per step, the
authors' xi = 0.61, Sinkhorn weights on the shared counts), and the full-covariance check of
the diagonal approximation on a small map (``scenarios/office_small.yaml``).

Writes ``mapping.md`` (tables: parameters and shared counts next to the paper's, storage and
communication, final L1 / accuracy / AUC, gap discs and edge sets, scalings, goals),
``mapping.json``, ``mapping.csv`` (every L1 / NLL curve) and the figures
``mapping_inputs.png``, ``mapping_predictions.png``, ``mapping_maps.png``, ``mapping_l1.png``,
``mapping_gaps.png``, ``mapping_fullcov.png``.
"""

from __future__ import annotations

import argparse
import time
from collections.abc import Callable
from pathlib import Path
from typing import Any

import numpy as np

from ..core.step_size import StepSize
from ..mapping import data as mdata
from ..mapping import engine
from ..mapping.data import MappingData
from ..mapping.engine import MapRun
from ..mapping.scenario import LIKELIHOOD_SCALES, MappingScenario, load_mapping_scenario
from .provenance import REPO

#: the paper's parameter counts of its seven agents (Sec. VII, "Distributed Mapping: An Example")
PAPER_COUNTS = (208, 195, 247, 188, 180, 224, 216)
PAPER_SHARED_LAST = (62, 66, 88, 41, 11, 42)
MAIN = ("centralized", "full", "marginal", "isolated")
SMALL_MAP = ("centralized", "centralized_full_covariance", "marginal", "full_covariance", "isolated")
SCALE_NAMES = {"holders": "c = holders of the weight", "robots": "c = n (the authors' code)", "one": "c = 1"}
GOALS = {
    "l1_vs_centralized": 1.10,  # marginal final L1 <= 1.10 x centralized, every robot
    "gap_vs_isolated": 0.5,  # gap-disc mean L1 <= 0.5 x isolated
    "gap_vs_centralized": 2.0,  # ... and <= 2 x centralized
    "nll_vs_centralized": 1.5,  # NLL within 1.5 x centralized (default scaling)
    "storage_vs_full": 0.25,  # floats stored <= 25 % of full-state
    "wall_seconds": 30.0,  # 7 robots, 100k steps, featurization included
}


def add_arguments(p: argparse.ArgumentParser) -> None:
    p.add_argument("--scenario", type=Path, default=REPO / "scenarios" / "office7.yaml")
    p.add_argument("--small-scenario", type=Path, default=REPO / "scenarios" / "office_small.yaml",
                   help="the small map of the full-covariance check")
    p.add_argument("--steps", type=int, default=None, help="training steps (default: the scenario's)")
    p.add_argument("--small-steps", type=int, default=None, help="steps on the small map (default: its scenario's)")
    p.add_argument("--seed", type=int, default=None, help="data seed (default: the scenario's)")
    p.add_argument("--eval-every", type=int, default=None, help="steps between scores (default: the scenario's)")
    p.add_argument("--robot-steps", type=int, default=300,
                   help="steps of the per-robot path timed for comparison (default %(default)s)")
    p.add_argument("--variants", action=argparse.BooleanOptionalAction, default=True,
                   help="also run the scaling, batch-size, xi and weights variants (default on)")


def runs_of(sc: MappingScenario, variants: bool) -> list[tuple[str, str, dict[str, Any], str | None]]:
    """(label, algorithm, options, weights) of every run; the scenario's options are the default."""
    est = sc.estimation
    out: list[tuple[str, str, dict[str, Any], str | None]] = [(a, a, {}, None) for a in MAIN]
    if not variants:
        return out
    out += [(f"marginal_c_{s}", "marginal", {"likelihood_scale": s}, None)
            for s in LIKELIHOOD_SCALES if s != est.likelihood_scale]
    other_b = 1 if est.batch_size != 1 else 10
    out += [(f"centralized_b{other_b}", "centralized", {"batch_size": other_b}, None),
            (f"marginal_b{other_b}", "marginal", {"batch_size": other_b}, None)]
    other_xi = "authors" if est.xi != "authors" else "sqrt_pi_8"
    out.append((f"marginal_xi_{other_xi}", "marginal", {"xi": other_xi}, None))
    other_w = "sinkhorn" if est.weights != "sinkhorn" else "metropolis"
    out.append((f"marginal_{other_w}", "marginal", {}, other_w))
    # the control for c = n: the centralized reference with every likelihood tempered by n
    out.append(("centralized_alpha_n", "centralized", {"step_size": StepSize("constant", float(sc.n_robots))}, None))
    return out


def _plain_options(options: dict[str, Any]) -> dict[str, Any]:
    return {k: (v.to_dict() if isinstance(v, StepSize) else v) for k, v in options.items()}


def _mean(x: list[float]) -> float:
    v = np.asarray(x, dtype=float)
    return float(np.nanmean(v)) if np.any(np.isfinite(v)) else float("nan")


def _set_means(run: MapRun) -> dict[str, dict[str, float]]:
    return {kind: {m: _mean([s[m] for s in per]) for m in ("l1", "nll", "accuracy", "auc")}
            for kind, per in run.final_scores.items()}


def _edge_known(run: MapRun, data: MappingData) -> list[dict[str, float]]:
    """On the edge set: the share the held-mass threshold marks unknown, and the L1 on the rest."""
    lay = data.scenario.layout
    thr = data.scenario.estimation.unknown_mass
    out = []
    for k, rd in enumerate(data.robots):
        e = rd.edge
        if not len(e):
            out.append({"unknown_share": float("nan"), "l1_known": float("nan")})
            continue
        mass = np.nan_to_num(lay.features.index(lay.holdings[k]).held_mass(e.xy))
        p = run.predict(k, e.xy)
        known = mass >= thr
        out.append({"unknown_share": float(np.mean(~known)),
                    "l1_known": float(np.mean(np.abs(e.label[known] - p[known]))) if np.any(known) else float("nan")})
    return out


def _layout_tables(sc: MappingScenario) -> dict[str, Any]:
    lay = sc.layout
    n = lay.n_robots
    shared = [[len(lay.shared(i, j)) if j in lay.neighbors[i] else 0 for j in range(n)] for i in range(n)]
    kernels = lay.kernel_counts()
    return {"kernels": kernels, "weights": [len(h) for h in lay.holdings],
            "total_weights": int(sum(map(len, lay.holdings))),
            "full_state_total": n * lay.features.n_weights, "n_weights": lay.features.n_weights,
            "union_kernels": int(np.sum(lay.holders[:-1] > 0)), "shared": shared, "edges": [list(e) for e in lay.edges],
            "weights_matrix": lay.weights.toarray().round(6).tolist(),
            "trajectory_m": [round(t.length, 1) for t in lay.trajectories]}


def _summary(label: str, run: MapRun, data: MappingData) -> dict[str, Any]:
    return {"label": label, "algorithm": run.algorithm, "options": _plain_options(run.options), "steps": run.steps,
            "path": run.path, "final": run.final_scores, "means": _set_means(run),
            "floats_stored": run.floats_stored, "floats_sent_per_step": run.floats_sent,
            "bytes_sent_per_step": run.bytes_sent, "featurize_seconds": round(run.featurize_seconds, 2),
            "step_seconds": round(run.step_seconds, 2), "total_seconds": round(run.total_seconds, 2),
            "eval_seconds": round(run.eval_seconds, 2),
            "edge_known": None if run.central else _edge_known(run, data)}


def _goals(s: dict[str, dict[str, Any]]) -> list[dict[str, Any]]:
    c, m, i, f = s["centralized"], s["marginal"], s["isolated"], s["full"]
    ver = [a["l1"] / b["l1"] for a, b in zip(m["final"]["verification"], c["final"]["verification"], strict=True)]
    gap_m, gap_i, gap_c = m["means"]["gap"]["l1"], i["means"]["gap"]["l1"], c["means"]["gap"]["l1"]
    nll = m["means"]["verification"]["nll"] / c["means"]["verification"]["nll"]
    store = np.asarray(m["floats_stored"], dtype=float) / np.asarray(f["floats_stored"], dtype=float)
    wall = m["total_seconds"]
    rows = [
        ("marginal L1 <= 1.10 x centralized on every robot's verification set (gaps in place)",
         f"ratios {', '.join(f'{v:.3f}' for v in ver)}; max {max(ver):.3f}", max(ver) <= GOALS["l1_vs_centralized"]),
        ("gap discs: mean L1 <= 0.5 x isolated", f"{gap_m:.4f} / {gap_i:.4f} = {gap_m / gap_i:.3f}",
         gap_m <= GOALS["gap_vs_isolated"] * gap_i),
        ("gap discs: mean L1 <= 2 x centralized", f"{gap_m:.4f} / {gap_c:.4f} = {gap_m / gap_c:.3f}",
         gap_m <= GOALS["gap_vs_centralized"] * gap_c),
        ("NLL (verification, default scaling) <= 1.5 x centralized",
         f"{m['means']['verification']['nll']:.4f} / {c['means']['verification']['nll']:.4f} = {nll:.3f}",
         nll <= GOALS["nll_vs_centralized"]),
        ("floats stored <= 25% of full-state", f"{100 * store.min():.1f}% .. {100 * store.max():.1f}% per robot; "
         f"{100 * store.mean():.1f}% on average", store.max() <= GOALS["storage_vs_full"]),
        ("7 robots, all steps, featurization included, <= 30 s",
         f"{wall:.1f} s ({m['featurize_seconds']:.1f} s featurization + {m['step_seconds']:.1f} s steps)",
         wall <= GOALS["wall_seconds"]),
    ]
    return [{"goal": g, "measured": v, "met": bool(ok)} for g, v, ok in rows]


def run(ns: argparse.Namespace, out: Path, prov: dict[str, Any], log: Callable[[str], None]) -> list[Path]:
    from . import mapping_plots, output
    from .provenance import finish

    started = time.perf_counter()
    sc = load_mapping_scenario(ns.scenario)
    steps = sc.estimation.steps if ns.steps is None else ns.steps
    every = ns.eval_every or max(1, min(sc.estimation.eval_every, steps // 10 or 1))
    log(f"data for {sc.name} (seed {sc.data.seed if ns.seed is None else ns.seed})")
    t0 = time.perf_counter()
    data = mdata.generate(sc, ns.seed)
    data_seconds = time.perf_counter() - t0
    runs: dict[str, MapRun] = {}
    summaries: dict[str, dict[str, Any]] = {}
    for label, alg, opts, weights in runs_of(sc, ns.variants):
        log(f"{label}: {alg} {opts or ''}{' weights ' + weights if weights else ''}, {steps} steps")
        d = data if weights is None else MappingData(sc.with_estimation(weights=weights), data.seed, data.robots)
        r = engine.simulate(d, alg, steps, options=opts, eval_every=every)
        runs[label] = r
        summaries[label] = _summary(label, r, d)
        summaries[label]["weights"] = weights or sc.estimation.weights
    log(f"per-robot path, {ns.robot_steps} steps")
    rp = engine.simulate(data, "marginal", ns.robot_steps, path="robots", eval_every=max(1, ns.robot_steps))
    vec = runs["marginal"]
    per_robot = {"steps": ns.robot_steps, "seconds": round(rp.step_seconds, 2),
                 "us_per_robot_step": 1e6 * rp.step_seconds / max(1, ns.robot_steps * len(data.robots)),
                 "vectorized_us_per_step": 1e6 * vec.step_seconds / max(1, steps)}
    small: dict[str, Any] = {}
    small_runs: dict[str, MapRun] = {}
    if ns.small_scenario is not None:
        ssc = load_mapping_scenario(ns.small_scenario)
        sd = mdata.generate(ssc, ns.seed)
        s_steps = ssc.estimation.steps if ns.small_steps is None else ns.small_steps
        s_every = max(1, min(ssc.estimation.eval_every, s_steps // 8 or 1))
        for alg in SMALL_MAP:
            log(f"small map: {alg}, {s_steps} steps")
            small_runs[alg] = engine.simulate(sd, alg, s_steps, eval_every=s_every)
        small = {"scenario": str(ns.small_scenario.name), "steps": s_steps, "layout": _layout_tables(ssc),
                 "runs": {a: _summary(a, r, sd) for a, r in small_runs.items()}}
    goals = _goals(summaries)
    prov = finish(prov, time.perf_counter() - started)
    robots = [{"robot": k, "training": len(rd.training), "verification": len(rd.verification),
               "gap_center": rd.gap_center, "removed": rd.removed, "gap_points": int(rd.gap_mask.sum()),
               "edge_points": len(rd.edge),
               "edge_occupied_share": float(rd.edge.label.mean()) if len(rd.edge) else None}
              for k, rd in enumerate(data.robots)]
    layout = _layout_tables(sc)
    config = {"scenario": str(ns.scenario.name), "steps": steps, "eval_every": every, "seed": data.seed,
              "estimation": sc.to_dict()["estimation"], "data_seconds": round(data_seconds, 2)}
    log("figures")
    files = [
        output.write_json(out / "mapping.json", prov, {"config": config, "layout": layout, "robots": robots,
                                                      "paper_counts": PAPER_COUNTS, "runs": summaries,
                                                      "per_robot_path": per_robot, "small_map": small,
                                                      "goals": goals, "goal_values": GOALS}),
        output.write_csv(out / "mapping.csv", prov, _curve_rows({**runs, **{f"small_{k}": v for k, v in
                                                                            small_runs.items()}}),
                         ["run", "step", "robot", "set", "l1", "nll"]),
        mapping_plots.inputs_figure(out / "mapping_inputs.png", data, prov),
        mapping_plots.predictions_figure(out / "mapping_predictions.png", data, runs, prov),
        mapping_plots.maps_figure(out / "mapping_maps.png", data, runs, prov),
        mapping_plots.l1_figure(out / "mapping_l1.png", runs, prov),
        mapping_plots.gaps_figure(out / "mapping_gaps.png", data, runs, prov),
    ]
    if small_runs:
        files.append(mapping_plots.fullcov_figure(out / "mapping_fullcov.png", small_runs, prov, list(small_runs)))
    files.append(output.write_markdown(out / "mapping.md", "Distributed mapping: the paper's 7-robot example", prov,
                                       _body(sc, config, layout, robots, summaries, per_robot, small, goals)))
    return files


def _curve_rows(runs: dict[str, MapRun]) -> list[dict[str, Any]]:
    rows = []
    for label, r in runs.items():
        for kind in engine.KINDS:
            l1, nll = r.curves[kind]["l1"], r.curves[kind]["nll"]
            for e, t in enumerate(r.eval_steps):
                for k in range(l1.shape[1]):
                    rows.append({"run": label, "step": int(t), "robot": k, "set": kind, "l1": float(l1[e, k]),
                                 "nll": float(nll[e, k])})
    return rows


def _body(sc: MappingScenario, config: dict[str, Any], layout: dict[str, Any], robots: list[dict[str, Any]],
          s: dict[str, dict[str, Any]], per_robot: dict[str, Any], small: dict[str, Any],
          goals: list[dict[str, Any]]) -> str:
    from .output import num, table

    n = len(robots)
    est = sc.estimation
    lines = [
        f"Scenario `{config['scenario']}` (data seed {config['seed']}): {n} robots, "
        f"{layout['n_weights'] - 1} RBF features + bias, {config['steps']:,} steps of B = {est.batch_size} points, "
        f"likelihood scale `{est.likelihood_scale}`, xi `{est.xi}`, `{est.weights}` weights, prior information "
        f"{est.prior_information:g}; every method on the same streams. Data generation took "
        f"{config['data_seconds']:.1f} s (not part of a run's time). Robots are numbered from 0.",
        "",
        "## Goals",
        "",
        table(["goal", "measured", "met"],
              [[g["goal"], g["measured"], "yes" if g["met"] else "**no**"] for g in goals]),
        "",
        "## Parameters per robot, next to the paper's",
        "",
        table(["robot", "kernels", "weights (+ bias)", "paper", "trajectory (m)", "training points", "verification"],
              [[str(k), layout["kernels"][k], layout["weights"][k], PAPER_COUNTS[k] if k < len(PAPER_COUNTS) else "—",
                num(layout["trajectory_m"][k]), robots[k]["training"], robots[k]["verification"]] for k in range(n)]
              + [["all", sum(layout["kernels"]), layout["total_weights"], sum(PAPER_COUNTS), "", "", ""]]),
        "",
        f"{layout['total_weights']:,} weights in all instead of {layout['full_state_total']:,} for full-state "
        f"(the paper: {sum(PAPER_COUNTS):,} instead of 7,000); {layout['union_kernels']} of the "
        f"{layout['n_weights'] - 1} kernels are held by some robot. The paper's training sets: 80k-100k points, "
        "verification sets 3k-3.7k.",
        "",
        "Weights shared with each neighbour, `|S_ij|` (the bias included; 0: not neighbours). The paper's last agent "
        f"shares {', '.join(map(str, PAPER_SHARED_LAST))} of its 216.",
        "",
        table(["robot", *[str(j) for j in range(n)]], [[str(i), *layout["shared"][i]] for i in range(n)]),
        "",
        "## Storage and communication per robot per step",
        "",
        table(["method", *[f"robot {k}" for k in range(n)]],
              [[f"{lab}: floats stored", *s[lab]["floats_stored"]] for lab in MAIN]
              + [[f"{lab}: bytes sent", *s[lab]["bytes_sent_per_step"]] for lab in MAIN if lab != "centralized"]),
        "",
        "Bytes sent: the CDR size of the marginals a robot sends in one step, as the ROS robots send them "
        "(`dmsmd_ros/core/wire_size.py`: a header, the shared ids, their means and diagonal information as float64); "
        "the centralized estimator is one model of every weight, shown for each robot.",
        "",
        "## Final scores on each robot's verification set",
        "",
    ]
    for metric in ("l1", "accuracy", "auc", "nll"):
        lines += [table([f"{metric}", *[f"robot {k}" for k in range(n)], "mean"],
                        [[lab, *[num(x[metric]) for x in s[lab]["final"]["verification"]],
                          num(s[lab]["means"]["verification"][metric])] for lab in MAIN]), ""]
    lines += [
        "## Gap discs and behind walls at the support edge",
        "",
        f"Each robot's own training points within {sc.data.gap_radius:g} m of a shared kernel its neighbours observe "
        "are removed (table below); the gap set is its verification points there. The edge set is other robots' "
        f"verification points in the robot's feature support (held kernel mass >= {sc.data.edge_min_mass:g}) that "
        f"none of its own points comes within {sc.data.observed_radius:g} m of — behind walls.",
        "",
        table(["robot", "gap centre", "training points removed", "gap points", "edge points", "edge: occupied share"],
              [[str(r["robot"]), "—" if r["gap_center"] is None else f"({r['gap_center'][0]:.1f}, "
                f"{r['gap_center'][1]:.1f})", r["removed"], r["gap_points"], r["edge_points"],
                num(r["edge_occupied_share"])] for r in robots]),
        "",
    ]
    for kind in ("gap", "edge"):
        for metric in ("l1", "nll"):
            lines += [table([f"{kind}: {metric}", *[f"robot {k}" for k in range(n)], "mean"],
                            [[lab, *[num(x[metric]) for x in s[lab]["final"][kind]],
                              num(s[lab]["means"][kind][metric])] for lab in MAIN]), ""]
    lines += [
        f"Held-kernel-mass threshold {est.unknown_mass:g} on the edge sets: share of the points a map marks unknown, "
        "and the L1 on the points it still predicts:",
        "",
        table(["method", *[f"robot {k}" for k in range(n)]],
              [[f"{lab}: unknown share", *[num(x["unknown_share"]) for x in s[lab]["edge_known"]]]
               for lab in ("marginal", "isolated")]
              + [[f"{lab}: L1 on known", *[num(x["l1_known"]) for x in s[lab]["edge_known"]]]
                 for lab in ("marginal", "isolated")]),
        "",
        "## Variants of the marginal algorithm",
        "",
        "Mean over robots of the final scores (verification / gap discs / edge sets). The first row is the default.",
        "",
    ]
    variants = ["centralized", "marginal", *[lab for lab in s if lab not in MAIN]]
    rows = []
    for lab in variants:
        m = s[lab]["means"]
        opts = ", ".join(f"{k}={v['a']:g}" if k == "step_size" else f"{k}={v}"
                         for k, v in s[lab]["options"].items()) or "defaults"
        if s[lab].get("weights") != est.weights:
            opts += f", weights={s[lab]['weights']}"
        rows.append([lab, opts, num(m["verification"]["l1"]), num(m["verification"]["nll"]), num(m["gap"]["l1"]),
                     num(m["gap"]["nll"]), num(m["edge"]["l1"]), num(s[lab]["total_seconds"])])
    lines += [table(["run", "options", "L1", "NLL", "gap L1", "gap NLL", "edge L1", "run time (s)"], rows), ""]
    lines += [
        "Likelihood scale: " + "; ".join(f"`{k}`: {v}" for k, v in SCALE_NAMES.items()) + ". "
        "`centralized_alpha_n` is the centralized reference with every likelihood tempered by n "
        "(step size a = n): the control for c = n.",
        "",
        "## Speed",
        "",
        table(["run", "featurization (s)", "steps (s)", "total (s)", "scoring (s, not in total)"],
              [[lab, num(s[lab]["featurize_seconds"]), num(s[lab]["step_seconds"]), num(s[lab]["total_seconds"]),
                num(s[lab]["eval_seconds"])] for lab in s]),
        "",
        f"The per-robot step functions (what a ROS mapper node calls) take {per_robot['us_per_robot_step']:.0f} µs "
        f"per robot and step ({per_robot['steps']} steps timed, featurization of each step's points included); the "
        f"vectorized engine {per_robot['vectorized_us_per_step']:.0f} µs per step for all {n} robots.",
        "",
    ]
    if small:
        r = small["runs"]
        lay = small["layout"]
        lines += [
            "## Full covariance vs diagonal (small map)",
            "",
            f"`{small['scenario']}`: {len(lay['weights'])} robots, {lay['n_weights'] - 1} features + bias, "
            f"{small['steps']:,} steps; weights per robot {lay['weights']}.",
            "",
            table(["method", "L1", "NLL", "gap L1", "gap NLL", "floats stored / robot", "run time (s)"],
                  [[a, num(v["means"]["verification"]["l1"]), num(v["means"]["verification"]["nll"]),
                    num(v["means"]["gap"]["l1"]), num(v["means"]["gap"]["nll"]),
                    num(float(np.mean(v["floats_stored"]))), num(v["total_seconds"])] for a, v in r.items()]),
            "",
            "![small map](mapping_fullcov.png)",
            "",
        ]
    lines += [
        "## Figures",
        "",
        "![inputs](mapping_inputs.png)",
        "",
        "![predictions](mapping_predictions.png)",
        "",
        "![maps](mapping_maps.png)",
        "",
        "![L1 per robot](mapping_l1.png)",
        "",
        "![gap discs and edge sets](mapping_gaps.png)",
        "",
        "Raw curves: `mapping.csv`; every number above: `mapping.json`.",
    ]
    return "\n".join(lines)
