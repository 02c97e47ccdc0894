"""Real LiDAR: the Intel Research Lab from its recorded scans, split among robots, and held-out floors.

The corrected Intel Research Lab log (Carmen format, the Radish repository) is made into the robots of
``scenarios/intel7.yaml`` (:mod:`dmsmd_ros.mapping.recorded`); centralized GVI, marginal DGVI and
isolated robots each make one pass over every robot's training scans, and every robot's map is
scored on its own held-out scans and on the regions it never scanned that other robots did (their
held-out points where its held kernel mass is at least 0.5 and none of its own points lies within
``data.observed_radius``).  The same goals are checked on synthetic floors nobody tuned for
(``scenarios/lfloor10.yaml``, ``scenarios/corridor5.yaml``, office7 without its gap discs), with
the kernels held where each robot observes (``features.hold: observed``) and, for comparison,
near its path (``hold: path``, how office7 holds them).  Variants on the log: the feature spacing,
the holdings, the overlap of the stretches, other robot counts, the cap on a no-return beam's free
points.  The whole 7-robot run is timed as a separate process (wall time and peak memory).

The log is read through the scenario's ``source.path``, resolved against ``--data-dir`` (or
``$DMSMD_DATA_DIR``); a missing log stops the benchmark with one line (exit code 2).

Writes ``realdata.md``, ``realdata.json``, ``realdata.csv`` (every L1 / NLL curve) and the figures
``realdata_maps.png``, ``realdata_curves.png``, ``realdata_spacing.png``, ``realdata_lfloor10.png``.
"""

from __future__ import annotations

import argparse
import math
import os
import subprocess
import sys
import tempfile
import time
from collections.abc import Callable
from dataclasses import replace
from pathlib import Path
from typing import Any

import numpy as np

from ..core import yamlio
from ..core.scenario import ScenarioError
from ..mapping import data as mdata
from ..mapping import engine
from ..mapping.data import MappingData
from ..mapping.engine import MapRun
from ..mapping.lidar import LabelledPoints
from ..mapping.metrics import logit_moments, scores
from ..mapping.scenario import DATA_DIR_ENV, MappingScenario, load_mapping_scenario, mapping_scenario_from_dict
from .provenance import REPO

MAIN = ("centralized", "marginal", "isolated")
GOALS = {
    "nll_vs_centralized": 1.10,  # own held-out scans: marginal NLL <= 1.10 x centralized, every robot
    "auc_below_centralized": 0.01,  # ... and AUC >= centralized - 0.01
    "unscanned_vs_centralized": 1.5,  # regions never scanned: marginal L1 <= 1.5 x centralized, every robot
    "unscanned_vs_isolated": 0.5,  # ... and <= 0.5 x isolated
    "wall_seconds": 60.0,  # the whole 7-robot run, featurization included, 2 cores
    "peak_gb": 2.0,
}
SYNTHETIC = ("lfloor10.yaml", "corridor5.yaml", "office7.yaml")
#: office7 as a held-out case: its gap discs off, the regions-never-scanned threshold of the goals
OFFICE7_AS_CASE = {"data.gap_radius": 0.0, "data.edge_min_mass": 0.5}
#: the variants on the log: feature spacings (m), path thresholds (m), overlaps (scans), robot counts, caps (m)
SPACINGS = (1.0, 0.7, 0.5, 0.35)
PATH_THRESHOLDS = (1.0, 2.0, 3.0)
OVERLAPS = (0, 10, 20, 40)
ROBOT_COUNTS = (5, 10)
CAPS = (2.0, 4.0, 8.0)


def add_arguments(p: argparse.ArgumentParser) -> None:
    p.add_argument("--scenario", type=Path, default=REPO / "scenarios" / "intel7.yaml")
    p.add_argument("--data-dir", type=Path, default=None, metavar="DIR",
                   help=f"directory the scenario's source.path is resolved against (default ${DATA_DIR_ENV})")
    p.add_argument("--synthetic", type=Path, nargs="*", default=[REPO / "scenarios" / n for n in SYNTHETIC],
                   help="synthetic held-out floors (default: lfloor10, corridor5, office7); none: --synthetic")
    p.add_argument("--synthetic-steps", type=int, default=None, help="steps on them (default: each scenario's)")
    p.add_argument("--variants", action=argparse.BooleanOptionalAction, default=True,
                   help="the spacing, holdings, overlap, robot-count and no-return-cap variants (default on)")
    p.add_argument("--timing", action=argparse.BooleanOptionalAction, default=True,
                   help="time the whole run as a separate process (default on)")
    p.add_argument("--map-resolution", type=float, default=0.1, help="cell size of the maps drawn (m)")


# ---------------------------------------------------------------------------
# scenarios and variants


def _spec(path: Path) -> dict[str, Any]:
    return yamlio.load_file(path, f"mapping scenario file {str(path)!r}")


def variant(path: Path, data_dir: Path | None, changes: dict[str, Any]) -> MappingScenario:
    """The scenario of ``path`` with ``section.key`` values changed (validated as a file is)."""
    spec = _spec(path)
    for dotted, value in changes.items():
        sec, key = dotted.split(".")
        spec.setdefault(sec, {})
        if value is None:
            spec[sec].pop(key, None)
        else:
            spec[sec][key] = value
    return mapping_scenario_from_dict(spec, path.resolve().parent, data_dir)


def _load(path: Path, data_dir: Path | None) -> MappingScenario:
    try:
        return load_mapping_scenario(path, data_dir)
    except ScenarioError as exc:
        print(f"error: {exc}", file=sys.stderr)
        raise SystemExit(2) from None


# ---------------------------------------------------------------------------
# scores


def _score(run: MapRun, robot: int, pts: LabelledPoints) -> dict[str, float]:
    ctx = run.context_of(robot)
    return scores(pts.label, *logit_moments(run.estimate_of(robot), ctx.featurizer.featurize(pts.xy)), ctx.xi)


def case(sc: MappingScenario, data: MappingData, runs: dict[str, MapRun]) -> dict[str, Any]:
    """Per robot: own verification and regions-never-scanned scores of every method, the ratios, the goals."""
    n = len(data.robots)
    fin = {a: r.final_scores for a, r in runs.items()}
    rows = []
    for k in range(n):
        v = {a: fin[a]["verification"][k] for a in runs}
        e = {a: fin[a]["edge"][k] for a in runs}
        row = {"robot": k, "kernels": sc.layout.kernel_counts()[k], "training": len(data.robots[k].training),
               "verification": len(data.robots[k].verification), "unscanned": len(data.robots[k].edge)}
        for a in runs:
            row.update({f"{a}_nll": v[a]["nll"], f"{a}_auc": v[a]["auc"], f"{a}_l1": v[a]["l1"],
                        f"{a}_unscanned_l1": e[a]["l1"]})
        row["nll_ratio"] = v["marginal"]["nll"] / v["centralized"]["nll"]
        row["auc_diff"] = v["marginal"]["auc"] - v["centralized"]["auc"]
        row["unscanned_vs_centralized"] = e["marginal"]["l1"] / e["centralized"]["l1"]
        row["unscanned_vs_isolated"] = e["marginal"]["l1"] / e["isolated"]["l1"] if "isolated" in runs else math.nan
        rows.append(row)
    return {"name": sc.name, "robots": rows, "steps": runs["marginal"].steps, "features": sc.layout.features.n_features,
            "weights_held": int(sum(map(len, sc.layout.holdings))), "edges": len(sc.layout.edges),
            "seconds": {a: round(r.total_seconds, 2) for a, r in runs.items()},
            "bytes_per_step": [int(b) for b in runs["marginal"].bytes_sent], "goals": _goals(rows)}


def _goals(rows: list[dict[str, Any]]) -> dict[str, Any]:
    def worst(key: str, fn=max) -> float:
        vals = [r[key] for r in rows if np.isfinite(r[key])]
        return float(fn(vals)) if vals else math.nan

    nll, auc = worst("nll_ratio"), worst("auc_diff", min)
    uc, ui = worst("unscanned_vs_centralized"), worst("unscanned_vs_isolated")
    mean = lambda k: float(np.nanmean([r[k] for r in rows]))  # noqa: E731
    return {"nll_ratio_max": nll, "nll_ratio_mean": mean("nll_ratio"), "auc_diff_min": auc,
            "unscanned_vs_centralized_max": uc, "unscanned_vs_centralized_mean": mean("unscanned_vs_centralized"),
            "unscanned_vs_isolated_max": ui, "unscanned_vs_isolated_mean": mean("unscanned_vs_isolated"),
            "met": {"nll": nll <= GOALS["nll_vs_centralized"], "auc": auc >= -GOALS["auc_below_centralized"],
                    "unscanned_vs_centralized": uc <= GOALS["unscanned_vs_centralized"],
                    "unscanned_vs_isolated": ui <= GOALS["unscanned_vs_isolated"]}}


def run_case(sc: MappingScenario, log: Callable[[str], None], algorithms: tuple[str, ...] = MAIN,
             steps: int | None = None, eval_every: int | None = None) -> tuple[MappingData, dict[str, MapRun]]:
    data = mdata.generate(sc)
    runs = {}
    for a in algorithms:
        log(f"{sc.name}: {a}")
        runs[a] = engine.simulate(data, a, steps, eval_every=eval_every or 10**9)
    return data, runs


# ---------------------------------------------------------------------------
# variants of the log


def _returns_only(sc: MappingScenario, robot: int) -> LabelledPoints:
    """Robot ``robot``'s held-out scans with the beams that have an echo only (no free points of no-returns)."""
    rec = sc.recording
    fields = replace(rec.fields, no_return="ignore")
    return LabelledPoints.concatenate([fields.points(rec.ranges[k], *map(float, rec.poses[k]))
                                       for k in rec.verification_scans(robot)])


def _variant_row(label: str, sc: MappingScenario, data: MappingData, runs: dict[str, MapRun],
                 returns_only: bool = False) -> dict[str, Any]:
    c = case(sc, data, runs)
    g = c["goals"]
    row = {"variant": label, "features": c["features"], "weights_held": c["weights_held"],
           "central_nll": float(np.mean([r["centralized_nll"] for r in c["robots"]])),
           "nll_ratio_max": g["nll_ratio_max"], "auc_diff_min": g["auc_diff_min"],
           "unscanned_vs_centralized_max": g["unscanned_vs_centralized_max"],
           "unscanned_vs_isolated_max": g["unscanned_vs_isolated_max"],
           "unscanned_points": int(sum(r["unscanned"] for r in c["robots"])),
           "marginal_seconds": c["seconds"]["marginal"]}
    if returns_only:
        s = {a: [_score(r, k, _returns_only(sc, k)) for k in range(sc.n_robots)] for a, r in runs.items()}
        row["returns_central_nll"] = float(np.mean([x["nll"] for x in s["centralized"]]))
        row["returns_nll_ratio_max"] = float(max(m["nll"] / c_["nll"] for m, c_ in zip(s["marginal"], s["centralized"],
                                                                                       strict=True)))
        row["returns_central_auc"] = float(np.mean([x["auc"] for x in s["centralized"]]))
    return row


def intel_variants(ns: argparse.Namespace, log: Callable[[str], None]) -> dict[str, list[dict[str, Any]]]:
    path, dd = ns.scenario, ns.data_dir
    out: dict[str, list[dict[str, Any]]] = {"spacing": [], "holdings": [], "overlap": [], "robots": [], "cap": []}
    for s in SPACINGS:  # the centralized map only: what the grid resolves
        sc = variant(path, dd, {"features.spacing": s, "features.gamma2": round(3.0 * (0.8 / s) ** 2, 2),
                                "features.threshold": 2 * s})
        data, runs = run_case(sc, log, ("centralized",))
        ver = runs["centralized"].final_scores["verification"]
        out["spacing"].append({"spacing": s, "gamma2": sc.features.gamma2, "threshold": sc.features.threshold,
                               "features": sc.layout.features.n_features,
                               **{m: float(np.mean([v[m] for v in ver])) for m in ("nll", "auc", "l1", "accuracy")},
                               "seconds": round(runs["centralized"].total_seconds, 2), "_run": runs["centralized"],
                               "_data": data})
    paths = ((f"path, {t:g} m", {"features.hold": "path", "features.threshold": t}) for t in PATH_THRESHOLDS)
    fe = _spec(path).get("features", {})
    own = f"{fe.get('hold', 'path')}, {fe.get('threshold', 1.75):g} m (the scenario)"
    for label, ch in ((own, {}), *paths):
        sc = variant(path, dd, ch)
        out["holdings"].append(_variant_row(label, sc, *run_case(sc, log)))
    for ov in OVERLAPS:
        sc = variant(path, dd, {"robots.overlap_scans": ov})
        out["overlap"].append(_variant_row(f"{ov} scans", sc, *run_case(sc, log)))
    for n in ROBOT_COUNTS:
        sc = variant(path, dd, {"robots.count": n})
        out["robots"].append(_variant_row(f"{n} robots", sc, *run_case(sc, log)))
    for label, ch in (("ignore (no free point)", {"lidar.no_return": "ignore"}),
                      *((f"{c:g} m", {"lidar.no_return_range": c}) for c in CAPS),
                      ("none (up to the no-return value)", {"lidar.no_return_range": None})):
        sc = variant(path, dd, ch)
        out["cap"].append(_variant_row(label, sc, *run_case(sc, log), returns_only=True))
    return out


# ---------------------------------------------------------------------------
# the timed run


def timed_run(ns: argparse.Namespace) -> dict[str, Any]:
    """``python -m dmsmd_ros.batch --mapping <scenario>`` as a child process: wall time, peak RSS, its own split."""
    with tempfile.TemporaryDirectory() as tmp:
        out = Path(tmp) / "r.npz"
        cmd = [sys.executable, "-m", "dmsmd_ros.batch", "--mapping", str(ns.scenario), "--out", str(out)]
        if ns.data_dir is not None:
            cmd += ["--data-dir", str(ns.data_dir)]
        load_before = os.getloadavg()
        started = time.perf_counter()
        proc = subprocess.Popen(cmd, cwd=REPO, stdout=subprocess.PIPE, stderr=subprocess.STDOUT, text=True)
        text = proc.stdout.read() if proc.stdout else ""
        _, status, usage = os.wait4(proc.pid, 0)
        proc.returncode = os.waitstatus_to_exitcode(status)
        wall = time.perf_counter() - started
    if proc.returncode != 0:
        raise RuntimeError(f"the timed run failed ({proc.returncode}): {text[-2000:]}")
    split = [line for line in text.splitlines() if line.startswith("mean L1")]
    return {"command": "python -m dmsmd_ros.batch --mapping " + os.path.relpath(ns.scenario, REPO)
                       + (" --data-dir DIR" if ns.data_dir is not None else ""),
            "wall_seconds": round(wall, 2), "peak_gb": round(usage.ru_maxrss / 1024**2, 3),
            "user_seconds": round(usage.ru_utime, 2), "system_seconds": round(usage.ru_stime, 2),
            "load_before": [round(x, 2) for x in load_before], "load_after": [round(x, 2) for x in os.getloadavg()],
            "cpus": os.cpu_count(), "split": split[0] if split else ""}


# ---------------------------------------------------------------------------
# the benchmark


def run(ns: argparse.Namespace, out: Path, prov: dict[str, Any], log: Callable[[str], None]) -> list[Path]:
    from . import output, realdata_plots
    from .provenance import finish

    started = time.perf_counter()
    sc = _load(ns.scenario, ns.data_dir)
    rec = sc.recording
    if rec is None:
        print(f"error: {ns.scenario} has no source section (a recorded log)", file=sys.stderr)
        raise SystemExit(2)
    from ..datasets.textfile import sha256

    source = {"file": Path(sc.source.resolved).name, "sha256": sha256(sc.source.resolved), "scans": rec.n_scans,
              "beams": int(rec.ranges.shape[1]), "no_return": rec.fields.range_max,
              "no_return_share": float(np.mean(rec.ranges >= np.float32(rec.fields.range_max))),
              "angle_min_deg": math.degrees(rec.fields.angle_min),
              "angle_increment_deg": math.degrees(rec.fields.angle_increment),
              "path_m": float(np.sum(np.hypot(*np.diff(rec.poses[:, :2], axis=0).T))),
              "duration_s": float(rec.times[-1] - rec.times[0]),
              "cores": [list(c) for c in rec.cores], "stretches": [list(s) for s in rec.stretches]}
    timing = timed_run(ns) if ns.timing else None
    if timing:
        log(f"timed run: {timing['wall_seconds']} s, {timing['peak_gb']} GB")
    t0 = time.perf_counter()
    sc = load_mapping_scenario(ns.scenario, ns.data_dir)
    load_seconds = time.perf_counter() - t0
    data, runs = run_case(sc, log, eval_every=sc.estimation.eval_every)
    intel = case(sc, data, runs)
    intel["load_seconds"] = round(load_seconds, 2)
    synthetic: list[dict[str, Any]] = []
    lfloor: tuple[MappingData, dict[str, MapRun]] | None = None
    for path in ns.synthetic:
        base = OFFICE7_AS_CASE if path.name == "office7.yaml" else {}
        for hold in ("observed", "path"):
            ssc = variant(path, None, {**base, "features.hold": hold})
            sdata, sruns = run_case(ssc, log, steps=ns.synthetic_steps)
            c = case(ssc, sdata, sruns)
            c.update(hold=hold, scenario=path.name)
            synthetic.append(c)
            if path.name == "lfloor10.yaml" and hold == "observed":
                lfloor = (sdata, sruns)
    variants = intel_variants(ns, log) if ns.variants else {}
    prov = finish(prov, time.perf_counter() - started)
    log("figures")
    res = ns.map_resolution
    files = [realdata_plots.maps_figure(out / "realdata_maps.png", data, runs, prov, res),
             realdata_plots.curves_figure(out / "realdata_curves.png", runs, prov)]
    if variants:
        files.append(realdata_plots.spacing_figure(out / "realdata_spacing.png", variants["spacing"], prov, res))
    if lfloor is not None:
        from .mapping_plots import maps_figure

        files.append(maps_figure(out / "realdata_lfloor10.png", *lfloor, prov, res))
    plain_variants = {k: [{a: b for a, b in r.items() if not a.startswith("_")} for r in v]
                      for k, v in variants.items()}
    body = _body(sc, source, intel, synthetic, plain_variants, timing)
    files += [
        output.write_json(out / "realdata.json", prov, {"source": source, "scenario": sc.to_dict(), "intel": intel,
                                                       "synthetic": synthetic, "variants": plain_variants,
                                                       "timing": timing, "goal_values": GOALS}),
        output.write_csv(out / "realdata.csv", prov, _curve_rows(runs), ["run", "step", "robot", "set", "l1", "nll"]),
        output.write_markdown(out / "realdata.md", "Real LiDAR: the Intel Research Lab, split among robots", prov,
                              body),
    ]
    return files


def _curve_rows(runs: dict[str, MapRun]) -> list[dict[str, Any]]:
    rows = []
    for label, r in runs.items():
        for kind in ("verification", "edge"):
            l1, nll = r.curves[kind]["l1"], r.curves[kind]["nll"]
            for e, t in enumerate(r.eval_steps):
                for k in range(l1.shape[1]):
                    rows.append({"run": label, "step": int(t), "robot": k, "set": kind, "l1": float(l1[e, k]),
                                 "nll": float(nll[e, k])})
    return rows


def _yes(ok: bool) -> str:
    return "yes" if ok else "**no**"


def _body(sc: MappingScenario, source: dict[str, Any], intel: dict[str, Any], synthetic: list[dict[str, Any]],
          variants: dict[str, list[dict[str, Any]]], timing: dict[str, Any] | None) -> str:
    from .output import num, table

    rec = sc.recording
    g = intel["goals"]
    lines = [
        f"The corrected Intel Research Lab log (`{source['file']}`, sha256 `{source['sha256'][:16]}…`; Carmen "
        f"format, recorded by Dirk Hähnel, published through the Radish repository): {source['scans']} scans of "
        f"{source['beams']} beams ({source['angle_min_deg']:g}° from the heading, {source['angle_increment_deg']:g}° "
        f"apart), {source['no_return_share']:.1%} of the readings the no-return value {source['no_return']:g} m, "
        f"{source['path_m']:.0f} m of path in {source['duration_s']:.0f} s. Scenario `{sc.name}`: "
        f"{sc.n_robots} robots, stretches of {rec.cores[0][1] - rec.cores[0][0]} scans overlapping by "
        f"{sc.robots.overlap_scans} scans, every {sc.data.holdout_every}th scan held out; "
        f"{intel['features']:,} features ({sc.features.spacing:g} m grid, gamma2 {sc.features.gamma2:g}), each robot "
        f"holding the kernels within {sc.features.threshold:g} m of its own LiDAR points "
        f"({intel['weights_held']:,} weights in all); {intel['steps']:,} steps of B = {sc.estimation.batch_size} "
        "points: one pass over the longest stream. Robots are numbered from 0.",
        "",
        "*Regions never scanned*: other robots' held-out points where the robot's held kernel mass is at least "
        f"{sc.data.edge_min_mass:g} and none of its own training points lies within {sc.data.observed_radius:g} m.",
        "",
        "## Goals",
        "",
    ]
    rows = [["Intel: own held-out scans, marginal NLL <= 1.10 x centralized, every robot",
             f"max {g['nll_ratio_max']:.3f}, mean {g['nll_ratio_mean']:.3f}", _yes(g["met"]["nll"])],
            ["Intel: own held-out scans, AUC >= centralized - 0.01", f"min difference {g['auc_diff_min']:+.4f}",
             _yes(g["met"]["auc"])],
            ["Intel: regions never scanned, marginal L1 <= 1.5 x centralized, every robot",
             f"max {g['unscanned_vs_centralized_max']:.3f}, mean {g['unscanned_vs_centralized_mean']:.3f}",
             _yes(g["met"]["unscanned_vs_centralized"])],
            ["Intel: regions never scanned, marginal L1 <= 0.5 x isolated, every robot",
             f"max {g['unscanned_vs_isolated_max']:.3f}, mean {g['unscanned_vs_isolated_mean']:.3f}",
             _yes(g["met"]["unscanned_vs_isolated"])]]
    for c in synthetic:
        if c["hold"] != "observed":
            continue
        cg = c["goals"]
        rows.append([f"{c['name']} ({len(c['robots'])} robots, hold: observed): NLL, AUC, regions never scanned",
                     f"NLL ratio max {cg['nll_ratio_max']:.3f}; AUC diff min {cg['auc_diff_min']:+.4f}; L1 vs "
                     f"centralized max {cg['unscanned_vs_centralized_max']:.3f}, vs isolated max "
                     f"{cg['unscanned_vs_isolated_max']:.3f}", _yes(all(cg["met"].values()))])
    if timing:
        rows.append(["Intel: the whole 7-robot run (a separate process: reading, featurization, one pass, scoring, "
                     "results file) <= 60 s, peak memory <= 2 GB",
                     f"{timing['wall_seconds']:.1f} s, {timing['peak_gb']:.2f} GB (load average "
                     f"{timing['load_before'][0]:g} before, {timing['load_after'][0]:g} after, {timing['cpus']} CPUs)",
                     _yes(timing["wall_seconds"] <= GOALS["wall_seconds"] and timing["peak_gb"] <= GOALS["peak_gb"])])
    lines += [table(["goal", "measured", "met"], rows), ""]
    if timing:
        lines += [f"Timed command: `{timing['command']}` ({timing['user_seconds']:.1f} s user, "
                  f"{timing['system_seconds']:.1f} s system); its own split: {timing['split']}. In this process: "
                  f"reading the log and building the layout {intel['load_seconds']:.1f} s; marginal run (featurization "
                  f"+ steps) {intel['seconds']['marginal']:.1f} s.", ""]
    lines += ["## The Intel lab, robot by robot", "", _case_table(intel), "",
              f"Bytes each robot sends per step (marginal): {', '.join(f'{b:,}' for b in intel['bytes_per_step'])}; "
              f"the sharing graph has {intel['edges']} edges.", "",
              "![maps](realdata_maps.png)", "", "![curves](realdata_curves.png)", ""]
    lines += ["## Synthetic floors nobody tuned for", "",
              "Each floor with the kernels held where the robot observes (`hold: observed`: within "
              "`features.threshold` of its noise-free LiDAR points) and near its path (`hold: path`, as office7 "
              "holds them); office7 without its gap discs. Worst robot / mean over robots.", "",
              table(["floor", "robots", "hold", "weights held", "NLL m/c max", "NLL m/c mean", "AUC m-c min",
                     "never scanned: L1 m/c max", "mean", "L1 m/i max", "mean"],
                    [[c["name"], len(c["robots"]), c["hold"], f"{c['weights_held']:,}",
                      num(c["goals"]["nll_ratio_max"]), num(c["goals"]["nll_ratio_mean"]),
                      f"{c['goals']['auc_diff_min']:+.4f}", num(c["goals"]["unscanned_vs_centralized_max"]),
                      num(c["goals"]["unscanned_vs_centralized_mean"]), num(c["goals"]["unscanned_vs_isolated_max"]),
                      num(c["goals"]["unscanned_vs_isolated_mean"])] for c in synthetic]), ""]
    for c in synthetic:
        if c["hold"] == "observed" and c["name"] == "lfloor10":
            lines += [f"### {c['name']}, robot by robot", "", _case_table(c), "",
                      "![lfloor10](realdata_lfloor10.png)", ""]
    if variants:
        lines += _variant_sections(variants)
    return "\n".join(lines)


def _case_table(c: dict[str, Any]) -> str:
    from .output import num, table

    return table(["robot", "kernels", "training", "held-out", "NLL c", "NLL m", "m/c", "AUC c", "AUC m",
                  "never scanned", "L1 c", "L1 m", "L1 i", "m/c", "m/i"],
                 [[r["robot"], r["kernels"], f"{r['training']:,}", f"{r['verification']:,}", num(r["centralized_nll"]),
                   num(r["marginal_nll"]), num(r["nll_ratio"]), num(r["centralized_auc"], 4),
                   num(r["marginal_auc"], 4), f"{r['unscanned']:,}", num(r["centralized_unscanned_l1"]),
                   num(r["marginal_unscanned_l1"]), num(r.get("isolated_unscanned_l1", math.nan)),
                   num(r["unscanned_vs_centralized"]), num(r["unscanned_vs_isolated"])] for r in c["robots"]])


def _variant_sections(v: dict[str, list[dict[str, Any]]]) -> list[str]:
    from .output import num, table

    head = ["variant", "features", "weights held", "NLL c (mean)", "NLL m/c max", "AUC m-c min",
            "never scanned: points", "L1 m/c max", "L1 m/i max", "marginal run (s)"]

    def rows(key: str) -> list[list[Any]]:
        return [[r["variant"], f"{r['features']:,}", f"{r['weights_held']:,}", num(r["central_nll"], 4),
                 num(r["nll_ratio_max"]), f"{r['auc_diff_min']:+.4f}", f"{r['unscanned_points']:,}",
                 num(r["unscanned_vs_centralized_max"]), num(r["unscanned_vs_isolated_max"]),
                 num(r["marginal_seconds"])] for r in v[key]]

    out = ["## Variants on the log", "",
           "### Feature spacing (centralized map)", "",
           "gamma2 = 3 (0.8 m / spacing)^2 keeps the kernel's width to the grid of office7; the features lie "
           "within twice the spacing of a training point.", "",
           table(["spacing (m)", "gamma2", "features", "held-out NLL", "AUC", "L1", "accuracy", "run (s)"],
                 [[num(r["spacing"]), num(r["gamma2"]), f"{r['features']:,}", num(r["nll"], 4), num(r["auc"], 4),
                   num(r["l1"], 4), num(r["accuracy"], 4), num(r["seconds"])] for r in v["spacing"]]), "",
           "![spacing](realdata_spacing.png)", "",
           "### Which kernels a robot holds", "", table(head, rows("holdings")), "",
           "### Overlap of consecutive stretches", "", table(head, rows("overlap")), "",
           "### Other robot counts (nobody tuned for them)", "", table(head, rows("robots")), "",
           "### The free points of a no-return beam", "",
           "The verification sets differ with the cap (the free points of held-out no-return beams are part of "
           "them), so the last columns score every variant on the same points: the held-out beams that have an "
           "echo.", "",
           table([*head, "returns only: NLL c", "AUC c", "NLL m/c max"],
                 [[*row, num(r["returns_central_nll"], 4), num(r["returns_central_auc"], 4),
                   num(r["returns_nll_ratio_max"])] for row, r in zip(rows("cap"), v["cap"], strict=True)]), ""]
    return out
