"""Real data: the landmarks of MR.CLAM Dataset 6 from five robots' camera sightings, and a simulated team with outliers.

UTIAS Multi-Robot Cooperative Localization and Mapping dataset (Leung, Halpern, Barfoot and Liu, IJRR
2011), Dataset 6: five robots, fifteen landmarks, about 15,000 range-and-bearing sightings of
landmarks over 886 s, Vicon poses (read by :mod:`dmsmd_ros.datasets.mrclam`).  For each likelihood
(Gaussian, Huber, Student-t; :mod:`dmsmd_ros.core.robust`) on the same sightings: the batch MAP
(scipy, several starts), centralized GVI, every robot's marginal DMSMD (complete graph, the
``observed`` holding rule, consensus on measurements, two GVI iterations, windows of 1 s), each robot
alone; options one at a time (a ring, ``first_sight`` and ``all`` holding, the paper's pooling, one
and three GVI iterations, the likelihood calibrated from the robots' disagreement); NEES against the
Vicon truth; the batch simulator's time.  Then simulated teams
(:mod:`dmsmd_ros.core.landmarks.synthetic`) with 5% of the ranges wrong by 2–5 m, on layouts and team
sizes nobody tuned for.

The dataset is read from ``--data-dir DIR`` (or ``$DMSMD_DATA_DIR``, as for the Intel log of
``bench realdata``): ``DIR/mrclam6``, the directory of ``Barcodes.dat``, ``Landmark_Groundtruth.dat``
and ``RobotN_*.dat``, gzipped or plain (``--dataset`` names another directory under ``DIR``, or an
absolute one).  A missing or bad dataset stops the benchmark with one line (exit code 2).

Writes ``landmarks.md``, ``landmarks.json``, ``landmarks.csv`` (the RMSE over time of every estimator)
and ``landmarks.png``.
"""

from __future__ import annotations

import argparse
import os
import time
from collections.abc import Callable
from dataclasses import dataclass, replace
from pathlib import Path
from typing import Any

import numpy as np
from scipy.stats import chi2

from ..core import pooling
from ..core.landmarks import calibration, map_estimate, synthetic
from ..core.landmarks.problem import LANDMARK_GVI, LandmarkProblem, agent_graph, noise_covariance
from ..core.landmarks.run import run as run_problem
from ..core.robust import Loss

# the noise measured with the Vicon poses (the robust sigma of the residuals): one definition for the
# benchmark, the player and the robots' nodes
from ..datasets.mrclam_problem import SIGMA_BEARING, SIGMA_RANGE
from ..mapping.scenario import DATA_DIR_ENV

LOSSES = (Loss(), Loss("huber"), Loss("student_t"))
LOSS_NAMES = tuple(x.kind for x in LOSSES)
#: the reference figures of an independent least-squares fit (mean landmark error, metres)
REFERENCE = {"all_gaussian": 0.038, "all_huber": 0.029, "alone": (0.033, 0.086)}
GOAL_RATIO = 1.10
SPEED_GOAL = 10.0
#: the simulated teams: (layout, robots, outlier fraction)
SYNTHETIC = (("clusters", 5, 0.05), ("uniform", 5, 0.05), ("uniform", 8, 0.05), ("clusters", 5, 0.0))
#: the dataset's directory under the data directory (the name of its download)
DATASET = "mrclam6"


def dataset_directory(data_dir: Path | None, dataset: str | Path = DATASET) -> Path:
    """``dataset`` under ``--data-dir`` (else ``$DMSMD_DATA_DIR``, else the working directory); an
    absolute ``dataset`` as it is."""
    root = data_dir if data_dir is not None else os.environ.get(DATA_DIR_ENV) or "."
    return Path(root) / dataset


def add_arguments(p: argparse.ArgumentParser) -> None:
    p.add_argument("--data-dir", type=Path, default=None, metavar="DIR",
                   help=f"the directory that holds the dataset's directory (default ${DATA_DIR_ENV})")
    p.add_argument("--dataset", type=Path, default=Path(DATASET),
                   help="the dataset's directory (Barcodes.dat, RobotN_*.dat, gzipped or plain) under DIR, "
                        "or absolute (default %(default)s)")
    p.add_argument("--window", type=float, default=1.0, help="step length in seconds (default %(default)s)")
    p.add_argument("--restarts", type=int, default=3, help="random restarts of the batch MAP (default %(default)s)")
    p.add_argument("--synthetic-seeds", type=int, default=3, help="seeds per simulated team (default %(default)s)")
    p.add_argument("--synthetic-duration", type=float, default=600.0, help="seconds per simulated run")
    p.add_argument("--losses", nargs="+", choices=LOSS_NAMES, default=list(LOSS_NAMES),
                   help="the likelihoods to compare (gaussian first; default all)")


@dataclass
class Row:
    label: str
    loss: str
    rmse: np.ndarray  # per estimator
    mean_error: np.ndarray
    nees: np.ndarray
    seconds: float = float("nan")
    cpu_seconds: float = float("nan")
    held: np.ndarray | None = None  # (E, L) the landmarks each estimator holds


def _errors(means: np.ndarray, covs: np.ndarray, truth: np.ndarray) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """Per estimator (first axis): RMSE and mean error over the landmarks it holds, and mean NEES."""
    err = means - truth
    e = np.linalg.norm(err, axis=-1)
    held = ~np.isnan(e)
    safe_cov = np.where(held[..., None, None], covs, np.eye(2))
    nees = np.einsum("elx,elxy,ely->el", np.nan_to_num(err), np.linalg.inv(safe_cov), np.nan_to_num(err))
    count = held.sum(-1)
    rmse = np.sqrt(np.where(held, e**2, 0).sum(-1) / count)
    return rmse, np.where(held, e, 0).sum(-1) / count, np.where(held, nees, 0).sum(-1) / count


def _timed(problem: LandmarkProblem, method: str, record: bool = False):
    cpu, wall = time.process_time(), time.perf_counter()
    r = run_problem(problem, method, record=record)
    return r, time.perf_counter() - wall, time.process_time() - cpu


def _row(label: str, loss: Loss, r, truth: np.ndarray, wall: float = np.nan, cpu: float = np.nan) -> Row:
    rmse, me, nees = _errors(r.final_means, r.final_covs, truth)
    return Row(label, loss.label(), rmse, me, nees, wall, cpu, ~np.isnan(r.final_means[..., 0]))


def worst_ratio(robots: Row, central: Row, central_means: np.ndarray, truth: np.ndarray) -> float:
    """The largest ratio of a robot's RMSE to the centralized RMSE on the same landmarks (those it holds)."""
    e2 = np.sum((central_means - truth) ** 2, -1)
    return float(max(robots.rmse[a] / np.sqrt(e2[robots.held[a]].mean()) for a in range(len(robots.rmse))))


def _rmse_over_time(means: np.ndarray, truth: np.ndarray, sighted: np.ndarray) -> np.ndarray:
    """``(E, T+1)``: RMSE at each step over the landmarks that someone has sighted by then (and the
    estimator holds)."""
    e2 = np.sum((means - truth) ** 2, -1)  # (E, T+1, L)
    ok = sighted[None] & ~np.isnan(e2)
    count = ok.sum(-1)
    return np.where(count > 0, np.sqrt(np.where(ok, e2, 0).sum(-1) / np.maximum(count, 1)), np.nan)


def run(ns: argparse.Namespace, out: Path, prov: dict[str, Any], log: Callable[[str], None]) -> list[Path]:
    from ..datasets import mrclam
    from ..datasets.errors import DataFileError, report
    from . import output
    from .provenance import finish

    started = time.perf_counter()
    data = dataset_directory(ns.data_dir, ns.dataset)
    if not data.is_dir():
        raise SystemExit(report(DataFileError(data, f"no MR.CLAM dataset here: pass --data-dir DIR (or set "
                                                    f"${DATA_DIR_ENV}) with DIR/{ns.dataset} the directory of "
                                                    "Barcodes.dat, Landmark_Groundtruth.dat and RobotN_*.dat")))
    losses = tuple(x for x in LOSSES if x.kind in ns.losses)
    if losses[0].kind != "gaussian":
        raise SystemExit("landmarks: --losses must include gaussian (the reference of the robust ones)")
    t0 = time.perf_counter()
    try:
        log_, ext = mrclam.load(data, unknown_barcodes="skip")
    except DataFileError as exc:
        raise SystemExit(report(exc)) from None
    read_seconds = time.perf_counter() - t0
    obs, truth = ext.observations, log_.landmark_positions
    log(f"{len(obs)} sightings, skipped {ext.skipped}")
    noise = noise_covariance(SIGMA_RANGE, SIGMA_BEARING)
    base = LandmarkProblem(obs, agent_graph("complete", obs.n_agents), noise, window=ns.window, name="mrclam6")
    sighted = np.zeros((base.steps + 1, base.n_landmarks), dtype=bool)
    for v in range(base.n_landmarks):
        first = int(base.windows.step_of_measurement[np.flatnonzero(obs.variables == v)[0]])
        sighted[first + 1:, v] = True

    main_rows: list[Row] = []
    variant_rows: list[Row] = []
    alone_rows: list[Row] = []
    maps: dict[str, dict[str, Any]] = {}
    curves: dict[str, dict[str, np.ndarray]] = {}
    speed: dict[str, dict[str, float]] = {}
    calib: dict[str, dict[str, Any]] = {}
    figure_runs: dict[str, Any] = {}
    ratios: dict[str, float] = {}
    for loss in losses:
        key = loss.label()
        p = base.with_options(gvi=replace(LANDMARK_GVI, loss=loss))
        log(f"{key}: batch MAP")
        t = time.perf_counter()
        mp = map_estimate.batch_map(p, restarts=ns.restarts)
        map_seconds = time.perf_counter() - t
        weak = map_estimate.batch_map(p, prior="weak", restarts=0)
        e_map = np.linalg.norm(mp.positions - truth, axis=-1)
        maps[key] = {"rmse": float(np.sqrt(np.mean(e_map**2))), "mean_error": float(e_map.mean()),
                     "costs": list(mp.costs), "seconds": map_seconds, "success": mp.success,
                     "weak_prior_shift": float(np.max(np.linalg.norm(weak.positions - mp.positions, axis=-1))),
                     "positions": mp.positions}
        log(f"{key}: centralized GVI, marginal DMSMD")
        c, c_wall, c_cpu = _timed(p, "centralized", record=True)
        m, m_wall, _ = _timed(p, "marginal", record=True)
        _, s_wall, s_cpu = _timed(p, "marginal", record=False)
        speed[key] = {"marginal_wall": s_wall, "marginal_cpu": s_cpu, "marginal_recorded_wall": m_wall,
                      "centralized_wall": c_wall, "centralized_cpu": c_cpu}
        main_rows += [_row("centralized GVI", loss, c, truth, c_wall, c_cpu), _row("marginal DMSMD", loss, m, truth,
                                                                                 s_wall, s_cpu)]
        ratios[key] = worst_ratio(main_rows[-1], main_rows[-2], c.final_means[0], truth)
        curves[key] = {"centralized": _rmse_over_time(c.means, truth, sighted)[0],
                       "marginal": _rmse_over_time(m.means, truth, sighted)}
        log(f"{key}: each robot alone, calibration")
        for iterations in (LANDMARK_GVI.iterations, 1):
            q = p.with_options(gvi=replace(p.gvi, iterations=iterations))
            cal, pc = calibration.calibrate(q)
            mc = run_problem(pc, "marginal", record=True)
            cc = run_problem(pc, "centralized", record=False)
            its = f"{iterations} GVI iteration{'s' if iterations > 1 else ''}"
            calib[f"{key}, {its}"] = {"kappa": cal.kappa, "pairs": cal.pairs}
            variant_rows += [_row(f"calibrated ({its}): alpha = 1/{cal.kappa:.0f}, centralized", loss, cc, truth),
                             _row(f"calibrated ({its}): alpha = 1/{cal.kappa:.0f}, marginal", loss, mc, truth)]
            if iterations == LANDMARK_GVI.iterations:
                rmse, me, nees = _errors(cal.means, cal.covs, truth)
                alone_rows.append(Row("each robot alone (centralized GVI of its own sightings)", key, rmse, me, nees))
                figure_runs[key] = mc
        for label, changes in (
                ("ring", {"edges": agent_graph("ring", obs.n_agents)}),
                ("first_sight holding", {"holding": "first_sight"}),
                ("all holding", {"holding": "all"}),
                ("paper pooling (updated, c = 1)", {"pooling": pooling.PAPER}),
                ("1 GVI iteration", {"gvi": replace(LANDMARK_GVI, loss=loss, iterations=1)}),
                ("3 GVI iterations", {"gvi": replace(LANDMARK_GVI, loss=loss, iterations=3)})):
            log(f"{key}: {label}")
            r, w, cpu = _timed(p.with_options(**changes), "marginal")
            variant_rows.append(_row(label, loss, r, truth, w, cpu))
    log("simulated teams")
    syn = _synthetic(ns, losses, log)
    prov = finish(prov, time.perf_counter() - started)
    from ..datasets.textfile import sha256

    digests = {f.name: sha256(f) for f in sorted(data.iterdir())
               if f.is_file() and f.name.startswith(("Barcodes.", "Landmark_Groundtruth.", "Robot"))
               and "_Odometry." not in f.name}
    summary = {"data": {"directory_name": data.name, "sha256": digests, "sightings": len(obs), "skipped": ext.skipped,
                        "read_seconds": read_seconds, "steps": base.steps, "window": ns.window,
                        "sigma_range": SIGMA_RANGE, "sigma_bearing": SIGMA_BEARING},
               "map": {k: {kk: vv for kk, vv in v.items() if kk != "positions"} for k, v in maps.items()},
               "rows": [_plain_row(r) for r in main_rows + variant_rows + alone_rows],
               "speed": speed, "calibration": calib, "synthetic": syn}
    goals = _goals(losses, main_rows, alone_rows, variant_rows, maps, speed, ratios)
    summary["goals"] = goals
    files = [output.write_json(out / "landmarks.json", prov, summary)]
    csv_rows = [{"t": t, **{f"{k} centralized": float(v["centralized"][t]) for k, v in curves.items()},
                 **{f"{k} robot {a + 1}": float(v["marginal"][a, t]) for k, v in curves.items()
                    for a in range(obs.n_agents)}} for t in range(base.steps + 1)]
    files.append(output.write_csv(out / "landmarks.csv", prov, csv_rows, list(csv_rows[0])))
    files.append(_figure(out / "landmarks.png", log_, truth, figure_runs, curves, maps, base, losses, prov))
    files.append(output.write_markdown(out / "landmarks.md", "Real data: the landmarks of MR.CLAM Dataset 6",
                                       prov, _body(summary, losses, main_rows, variant_rows, alone_rows, maps, goals,
                                                   ns)))
    return files


def _plain_row(r: Row) -> dict[str, Any]:
    return {"label": r.label, "loss": r.loss, "rmse": r.rmse, "mean_error": r.mean_error, "nees": r.nees,
            "seconds": r.seconds, "cpu_seconds": r.cpu_seconds}


def _synthetic(ns: argparse.Namespace, losses: tuple[Loss, ...], log: Callable[[str], None]) -> list[dict[str, Any]]:
    out = []
    for layout, robots, outliers in SYNTHETIC:
        for seed in range(ns.synthetic_seeds):
            team = synthetic.simulate_team(100 + seed, robots=robots, layout=layout, outliers=outliers,
                                           duration=ns.synthetic_duration)
            edges = agent_graph("ring", robots)
            for loss in losses:
                p = LandmarkProblem(team.observations, edges, noise_covariance(0.1, 0.01),
                                    gvi=replace(LANDMARK_GVI, loss=loss))
                c = run_problem(p, "centralized", record=False)
                m = run_problem(p, "marginal", record=False)
                mp = map_estimate.batch_map(p, restarts=1)
                rc, _, nc = _errors(c.final_means, c.final_covs, team.landmarks)
                rm, _, nm = _errors(m.final_means, m.final_covs, team.landmarks)
                out.append({"layout": layout, "robots": robots, "outliers": outliers, "seed": 100 + seed,
                            "loss": loss.label(), "sightings": len(team.observations),
                            "map_rmse": float(np.sqrt(np.mean(np.sum((mp.positions - team.landmarks) ** 2, -1)))),
                            "centralized_rmse": float(rc[0]), "centralized_nees": float(nc[0]),
                            "marginal_rmse_max": float(rm.max()), "marginal_nees_mean": float(nm.mean())})
            log(f"  {layout} {robots} robots, outliers {outliers:g}, seed {100 + seed}")
    return out


def _goals(losses: tuple[Loss, ...], main_rows: list[Row], alone_rows: list[Row], variant_rows: list[Row],
           maps: dict[str, Any], speed: dict[str, Any], ratios: dict[str, float]) -> dict[str, Any]:
    by = {(r.label, r.loss): r for r in main_rows}
    gaussian = losses[0].label()
    g: dict[str, Any] = {}
    for loss in (x.label() for x in losses):
        c = by[("centralized GVI", loss)]
        g[f"centralized / MAP ({loss})"] = float(c.rmse[0] / maps[loss]["rmse"])
        g[f"worst robot / centralized on its landmarks ({loss})"] = ratios[loss]
    robust_ok, alone_worse = {}, {}
    for loss in (x.label() for x in losses[1:]):
        robust_ok[loss] = bool(
            maps[loss]["rmse"] <= maps[gaussian]["rmse"]
            and by[("centralized GVI", loss)].rmse[0] <= by[("centralized GVI", gaussian)].rmse[0]
            and np.all(by[("marginal DMSMD", loss)].rmse <= by[("marginal DMSMD", gaussian)].rmse))
        mine = next(r for r in alone_rows if r.loss == loss).rmse
        ref = next(r for r in alone_rows if r.loss == gaussian).rmse
        alone_worse[loss] = {f"robot {a + 1}": (float(mine[a]), float(ref[a])) for a in np.flatnonzero(mine > ref)}
    g["robust <= gaussian RMSE for the MAP, centralized GVI and every robot's marginal"] = robust_ok
    g["robots alone whose robust RMSE is above the gaussian one (robust, gaussian)"] = alone_worse
    g["worst robot's mean error per loss (least squares of all robots: 0.038 gaussian, 0.029 huber)"] = {
        x.label(): float(by[("marginal DMSMD", x.label())].mean_error.max()) for x in losses}
    calibrated = [r for r in variant_rows if r.label.startswith("calibrated") and r.label.endswith("marginal")]
    lo_hi = chi2.ppf([0.025, 0.975], 2 * 15) / 15
    g["NEES 95% interval of a mean of 15 landmarks"] = (float(lo_hi[0]), float(lo_hi[1]))
    g["calibrated marginal NEES (worst robot) per option"] = {f"{r.loss}, {r.label.split(':')[0]}": float(r.nees.max())
                                                             for r in calibrated}
    g["marginal seconds (wall, cpu) per loss"] = {k: (v["marginal_wall"], v["marginal_cpu"]) for k, v in speed.items()}
    return g


def _body(summary: dict[str, Any], losses: tuple[Loss, ...], main_rows: list[Row], variant_rows: list[Row],
          alone_rows: list[Row], maps: dict[str, Any], goals: dict[str, Any], ns: argparse.Namespace) -> str:
    from .output import num, table

    d = summary["data"]

    def rng(a: np.ndarray) -> str:
        return num(float(a[0])) if len(a) == 1 or np.ptp(a) < 5e-5 else f"{num(float(a.min()))}–{num(float(a.max()))}"

    main = [[r.label, r.loss, rng(r.rmse), rng(r.mean_error), rng(r.nees), num(r.seconds, 2), num(r.cpu_seconds, 2)]
            for r in main_rows]
    main += [["batch MAP (scipy, best of starts)", k, num(v["rmse"]), num(v["mean_error"]), "", num(v["seconds"], 1),
              ""] for k, v in maps.items()]
    main += [[r.label, r.loss, rng(r.rmse), rng(r.mean_error), rng(r.nees), "", ""] for r in alone_rows]
    variants = [[r.label, r.loss, rng(r.rmse), rng(r.mean_error), rng(r.nees), num(r.seconds, 2)]
                for r in variant_rows]
    syn = summary["synthetic"]
    syn_rows = []
    for layout, robots, outliers in SYNTHETIC:
        for loss in (x.label() for x in losses):
            cell = [s for s in syn if (s["layout"], s["robots"], s["outliers"], s["loss"]) == (layout, robots, outliers,
                                                                                            loss)]
            if not cell:
                continue

            def mean(k: str, cell=cell) -> float:
                return float(np.mean([s[k] for s in cell]))

            syn_rows.append([f"{layout}, {robots} robots, {outliers:.0%} outliers", loss, num(mean("map_rmse"), 4),
                             num(mean("centralized_rmse"), 4), num(mean("marginal_rmse_max"), 4),
                             num(mean("centralized_nees"), 2), num(mean("marginal_nees_mean"), 2)])
    goal_lines = []
    for k, v in goals.items():
        goal_lines.append(f"- {k}: {v if not isinstance(v, float) else num(v)}")
    return "\n".join([
        f"{d['sightings']:,} landmark sightings of five robots over {d['steps']} windows of {d['window']:g} s "
        f"(skipped: {', '.join(f'{k} {v:,}' for k, v in d['skipped'].items())}; the reader took "
        f"{d['read_seconds']:.1f} s; SHA-256 of every file read: `landmarks.json`, data.sha256). "
        f"Noise sigma_range = {d['sigma_range']} m, "
        f"sigma_bearing = {d['sigma_bearing']} rad "
        "(the robust sigma of the residuals against the Vicon poses). Default options: complete graph, `observed` "
        "holding, consensus on measurements (pooled reading, c = n, split prior), two GVI iterations "
        "(spherical-radial, Gauss–Newton / IRLS information), constant step 1. RMSE and mean error over the landmarks "
        "(metres) against the Vicon truth; NEES averaged over landmarks (2 is honest). A range `a–b` is over the five "
        "robots. Seconds: wall and CPU time of the batch simulator over the whole dataset (machine shared: see the "
        "load average above).",
        "",
        "![map and error over time](landmarks.png)",
        "",
        "## Every method, every loss",
        "",
        table(["method", "loss", "RMSE", "mean error", "NEES", "wall s", "CPU s"], main),
        "",
        f"The batch MAP: {ns.restarts + 1} starts (the first-sighting points, and perturbations of 0.5 m); the costs "
        "of every start: " + "; ".join(f"{k}: {', '.join(f'{c:.1f}' for c in v['costs'])}" for k, v in maps.items())
        + ". With only the weak prior (lambda0 at the same points) the MAP moves by at most "
        + ", ".join(f"{num(v['weak_prior_shift'] * 1000, 2)} mm ({k})" for k, v in maps.items()) + ".",
        "",
        "## Options one at a time (marginal DMSMD unless named)",
        "",
        table(["option", "loss", "RMSE", "mean error", "NEES", "wall s"], variants),
        "",
        "Calibration (`dmsmd_ros.core.landmarks.calibration`): kappa from the five robots' pairwise disagreement "
        "(no truth), computed with the options of the run it calibrates: "
        + ", ".join(f"{k} {v['kappa']:.1f} ({v['pairs']} terms)" for k, v in summary["calibration"].items()) + ".",
        "",
        "## Simulated teams with injected outliers (ring graph, mean over seeds)",
        "",
        f"{ns.synthetic_seeds} seeds per row, {ns.synthetic_duration:g} s at 2 Hz, noise 0.1 m / 0.01 rad, 5% of the "
        "ranges wrong by 2–5 m (up or down) where the row says so.",
        "",
        table(["team", "loss", "MAP RMSE", "centralized RMSE", "worst robot RMSE", "centralized NEES",
               "marginal NEES"], syn_rows),
        "",
        "## Goals",
        "",
        *goal_lines,
        "",
        "Raw curves (RMSE over time of every estimator): `landmarks.csv`; every number: `landmarks.json`.",
    ])


def _figure(path: Path, log_, truth: np.ndarray, runs: dict[str, Any], curves: dict[str, dict[str, np.ndarray]],
            maps: dict[str, Any], base: LandmarkProblem, losses: tuple[Loss, ...], prov: dict[str, Any]) -> Path:
    import matplotlib.pyplot as plt
    from matplotlib.patches import Ellipse

    from .plots import save

    colors = plt.rcParams["axes.prop_cycle"].by_key()["color"]
    key = losses[0].label()
    r = runs[key]
    means, covs = r.final_means, r.final_covs
    clusters = _clusters(truth)
    fig = plt.figure(figsize=(16, 12))
    grid = fig.add_gridspec(3, 11, height_ratios=[1.0, 1.0, 0.9], hspace=0.35, wspace=0.9)
    ax = fig.add_subplot(grid[:2, :5])
    for a, traj in enumerate(log_.trajectories):
        ax.plot(traj.poses[::10, 0], traj.poses[::10, 1], lw=0.4, color=colors[a], alpha=0.5, label=f"robot {a + 1}")
    ax.plot(truth[:, 0], truth[:, 1], "k+", ms=9, mew=1.5, label="landmark (Vicon)")
    for k, members in enumerate(clusters):
        ax.annotate(chr(65 + k), truth[members].mean(0), xytext=(7, 7), textcoords="offset points", fontsize=12,
                    weight="bold")
    ax.set_aspect("equal")
    ax.set_title("MR.CLAM Dataset 6: the robots' Vicon paths and the landmarks")
    ax.legend(fontsize=7, loc="upper right")
    n = len(means)
    for k, members in enumerate(clusters[:6]):
        sub = fig.add_subplot(grid[k // 3, 5 + 2 * (k % 3): 7 + 2 * (k % 3)])
        for a in range(n):
            for v in members:
                if np.isnan(means[a, v, 0]):
                    continue
                vals, vecs = np.linalg.eigh(covs[a, v])
                ang = np.degrees(np.arctan2(vecs[1, 1], vecs[0, 1]))
                sub.add_patch(Ellipse(means[a, v], 4 * np.sqrt(vals[1]), 4 * np.sqrt(vals[0]), angle=ang, fill=False,
                                      color=colors[a], lw=0.6 + 1.6 * (n - 1 - a) / max(n - 1, 1)))
                sub.plot(*means[a, v], "o", color=colors[a], ms=2.5)
        sub.plot(truth[members, 0], truth[members, 1], "k+", ms=10, mew=1.5)
        centre = (truth[members].min(0) + truth[members].max(0)) / 2
        half = np.ptp(truth[members], axis=0).max() / 2 + 0.07
        sub.set_xlim(centre[0] - half, centre[0] + half)
        sub.set_ylim(centre[1] - half, centre[1] + half)
        sub.set_aspect("equal")
        sub.set_title(f"{chr(65 + k)}", fontsize=10, weight="bold", loc="left")
        sub.tick_params(labelsize=6)
    fig.text(0.70, 0.905, f"every robot's final estimate and 2σ ellipse (marginal DMSMD, {key}, calibrated)\n"
             "on the complete graph the five coincide", ha="center", fontsize=8)
    t = np.arange(base.steps + 1) * base.window
    for col, loss in enumerate(losses):
        lab = loss.label()
        sub = fig.add_subplot(grid[2, 4 * col: min(4 * col + 3, 11)])
        for a in range(curves[lab]["marginal"].shape[0]):
            sub.plot(t, curves[lab]["marginal"][a], lw=0.7, color=colors[a], label=f"robot {a + 1} (marginal DMSMD)")
        sub.plot(t, curves[lab]["centralized"], "k--", lw=1.2, label="centralized GVI")
        sub.axhline(maps[lab]["rmse"], color="0.4", ls=":", label="batch MAP of all sightings")
        sub.set_yscale("log")
        sub.set_xlabel("time since the first sighting (s)")
        sub.set_ylabel("landmark RMSE (m)")
        sub.set_title(f"error over time, {lab}", fontsize=9)
        if col == 0:
            sub.legend(fontsize=6)
    return save(fig, path, prov)


def _clusters(points: np.ndarray, radius: float = 0.5) -> list[list[int]]:
    """Landmarks grouped by proximity (for the zoomed panels), largest groups first."""
    groups: list[list[int]] = []
    for v in range(len(points)):
        for g in groups:
            if np.min(np.linalg.norm(points[g] - points[v], axis=1)) < radius:
                g.append(v)
                break
        else:
            groups.append([v])
    return sorted(groups, key=lambda g: (-len(g), g[0]))
