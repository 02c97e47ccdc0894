"""The figures of the mapping benchmark (the paper's Figs. 3 and 4 and the data-gap experiment).

Each function draws one PNG through :func:`.plots.save` (provenance footer and metadata).
Robots are numbered from 0; where the paper shows its agents 1 and 3, these figures show robot 0 and the
neighbour it shares the most weights with.
"""

from __future__ import annotations

from collections.abc import Mapping, Sequence
from pathlib import Path
from typing import Any

import matplotlib.pyplot as plt
import numpy as np
from matplotlib.colors import ListedColormap

from ..mapping import metrics
from ..mapping.data import MappingData
from ..mapping.engine import MapRun
from .plots import save

METHODS = {"centralized": ("centralized", "black", "--"), "full": ("full-state DGVI", "tab:blue", "-"),
           "marginal": ("marginal DGVI", "tab:red", "-"), "isolated": ("isolated", "tab:green", ":")}
_ROBOT_COLORS = plt.cm.tab10(np.arange(10))


def _walls(ax: plt.Axes, data: MappingData, color: str = "0.25", lw: float = 0.8) -> None:
    floor = data.scenario.layout.floor
    for w in floor.walls:
        ax.plot([w[0], w[2]], [w[1], w[3]], color=color, lw=lw, solid_capstyle="butt")
    x0, x1, y0, y1 = floor.extent
    ax.set_xlim(x0, x1)
    ax.set_ylim(y0, y1)
    ax.set_aspect("equal")
    ax.tick_params(labelsize=6)


def _subsample(n: int, k: int, seed: int = 0) -> np.ndarray:
    return np.sort(np.random.default_rng(seed).choice(n, min(n, k), replace=False))


def robot_pair(data: MappingData) -> tuple[int, int]:
    """Robot 0 and the neighbour it shares the most weights with (the paper shows its agents 1 and 3)."""
    lay = data.scenario.layout
    return 0, max(lay.neighbors[0], key=lambda j: (len(lay.shared(0, j)), -j))


def inputs_figure(path: Path, data: MappingData, prov: Mapping[str, Any]) -> Path:
    """Trajectories with one robot's free/occupied points; all training data; two robots' distinct/shared features."""
    lay = data.scenario.layout
    robots = robot_pair(data)
    a, b = robots
    fig, axes = plt.subplots(1, 3, figsize=(15, 3.9))
    ax = axes[0]
    tr = data.robots[a].training
    idx = _subsample(len(tr), 6000)
    free = idx[tr.label[idx] < 0.5]
    occ = idx[tr.label[idx] > 0.5]
    ax.scatter(tr.xy[free, 0], tr.xy[free, 1], s=0.4, color="tab:blue", label=f"robot {a}: free")
    ax.scatter(tr.xy[occ, 0], tr.xy[occ, 1], s=0.4, color="gold", label=f"robot {a}: occupied")
    for k, t in enumerate(lay.trajectories):
        ax.plot(t.waypoints[:, 0], t.waypoints[:, 1], lw=0.9, color=_ROBOT_COLORS[k % 10], label=f"robot {k}")
    _walls(ax, data, "0.6", 0.5)
    ax.set_title(f"trajectories; robot {a}'s training points (subsample)", fontsize=8)
    ax.legend(fontsize=5, ncol=3, loc="upper center", bbox_to_anchor=(0.5, -0.06), markerscale=8)
    ax = axes[1]
    for k, rd in enumerate(data.robots):
        p = rd.training
        idx = _subsample(len(p), 2500, k)
        f = idx[p.label[idx] < 0.5]
        o = idx[p.label[idx] > 0.5]
        ax.scatter(p.xy[f, 0], p.xy[f, 1], s=0.3, color="0.75")
        ax.scatter(p.xy[o, 0], p.xy[o, 1], s=0.3, color=_ROBOT_COLORS[k % 10])
        if rd.gap_center is not None:
            ax.add_patch(plt.Circle(rd.gap_center, data.scenario.data.gap_radius, fill=False, lw=0.8,
                                    color=_ROBOT_COLORS[k % 10], ls="--"))
    _walls(ax, data, "0.4", 0.3)
    ax.set_title("all training data: free (gray), occupied (robot colour); dashed: gap discs", fontsize=8)
    ax = axes[2]
    fs = lay.features
    ax.scatter(fs.points[:, 0], fs.points[:, 1], s=1.5, color="0.85")
    ka = lay.holdings[a][lay.holdings[a] < fs.bias_id]
    kb = lay.holdings[b][lay.holdings[b] < fs.bias_id]
    both = np.intersect1d(ka, kb)
    for ids, col, lab in ((np.setdiff1d(ka, both), "tab:red", f"robot {a} only"),
                          (np.setdiff1d(kb, both), "tab:blue", f"robot {b} only"),
                          (both, "tab:purple", f"shared by {a} and {b}")):
        ax.scatter(fs.points[ids, 0], fs.points[ids, 1], s=5, color=col, label=f"{lab} ({len(ids)})")
    for k in robots:
        t = lay.trajectories[k]
        ax.plot(t.waypoints[:, 0], t.waypoints[:, 1], lw=0.5, color="0.3")
    _walls(ax, data, "0.5", 0.4)
    ax.set_title(f"feature points of robots {a} and {b} (threshold {data.scenario.features.threshold:g} m)",
                 fontsize=8)
    ax.legend(fontsize=6, loc="upper center", bbox_to_anchor=(0.5, -0.06), ncol=3, markerscale=2)
    fig.tight_layout()
    return save(fig, path, prov)


def predictions_figure(path: Path, data: MappingData, runs: Mapping[str, MapRun], prov: Mapping[str, Any]) -> Path:
    """Predicted classes on the verification points; occupancy probability of two robots; L1 over steps."""
    marg = runs["marginal"]
    robots = robot_pair(data)
    fig, axes = plt.subplots(1, 3, figsize=(15, 3.9))
    ax = axes[0]
    for k, rd in enumerate(data.robots):
        p = marg.predict(k, data.robots[k].verification.xy)
        xy = rd.verification.xy
        ax.scatter(xy[p <= 0.5, 0], xy[p <= 0.5, 1], s=0.6, color="0.75")
        ax.scatter(xy[p > 0.5, 0], xy[p > 0.5, 1], s=0.6, color=_ROBOT_COLORS[k % 10])
    _walls(ax, data, "0.5", 0.3)
    ax.set_title("marginal DGVI: predicted classes on every robot's verification set", fontsize=8)
    ax = axes[1]
    sc = None
    for k in robots:
        xy = data.robots[k].verification.xy
        sc = ax.scatter(xy[:, 0], xy[:, 1], c=marg.predict(k, data.robots[k].verification.xy), s=1.0, cmap="viridis",
                        vmin=0, vmax=1)
    _walls(ax, data, "0.5", 0.3)
    fig.colorbar(sc, ax=ax, fraction=0.03, pad=0.01).ax.tick_params(labelsize=6)
    ax.set_title(f"occupancy probability, verification sets of robots {robots[0]} and {robots[1]}", fontsize=8)
    ax = axes[2]
    for name, (label, color, ls) in METHODS.items():
        if name in runs:
            r = runs[name]
            ax.plot(r.eval_steps, r.curves["verification"]["l1"].mean(axis=1), color=color, ls=ls, lw=1.3,
                    label=label)
    r = runs["marginal"]
    for k in range(r.curves["verification"]["l1"].shape[1]):
        ax.plot(r.eval_steps, r.curves["verification"]["l1"][:, k], color="tab:red", lw=0.4, alpha=0.4)
    ax.set_xlabel("training step", fontsize=7)
    ax.set_ylabel("L1 on the verification sets (mean over robots)", fontsize=7)
    ax.set_ylim(0, min(0.5, 1.6 * float(np.nanmax(runs["isolated"].curves["verification"]["l1"][-1]))))
    ax.grid(True, alpha=0.3)
    ax.legend(fontsize=7)
    ax.tick_params(labelsize=6)
    ax.set_title("L1 error over training (thin: each robot, marginal)", fontsize=8)
    fig.tight_layout()
    return save(fig, path, prov)


def maps_figure(path: Path, data: MappingData, runs: Mapping[str, MapRun], prov: Mapping[str, Any],
                resolution: float = 0.1) -> Path:
    """The true floor plan, the centralized map, and every robot's marginal map with unknown cells masked."""
    lay = data.scenario.layout
    unknown = data.scenario.estimation.unknown_mass
    xs, ys = metrics.grid_centers(lay.floor, resolution)
    n = lay.n_robots
    cols = 3
    rows = int(np.ceil((n + 4) / cols))
    fig, axes = plt.subplots(rows, cols, figsize=(4.6 * cols, 3.2 * rows), squeeze=False)
    ext = lay.floor.extent
    cmap = plt.cm.gray_r.with_extremes(bad="#cfe3f7")
    panels: list[tuple[str, Any]] = [("true floor plan", None)]
    panels.append(("centralized", ("centralized", 0, False)))
    panels.append(("marginal, robot 0, without the unknown mask", ("marginal", 0, False)))
    panels += [(f"marginal, robot {k} (unknown: held mass < {unknown:g})", ("marginal", k, True)) for k in range(n)]
    panels.append(("isolated, robot 0 (unknown masked): no consensus", ("isolated", 0, True)))
    for ax, (title, spec) in zip(axes.ravel(), panels, strict=False):
        if spec is None:
            ax.imshow(np.zeros((2, 2)), extent=ext, cmap=ListedColormap(["white"]), origin="lower")
            _walls(ax, data, "black", 1.2)
        else:
            name, k, mask = spec
            run = runs[name]
            prob, mass = metrics.occupancy_grid(run.estimate_of(k), run.context_of(k).featurizer, xs, ys,
                                                run.context_of(k).xi)
            img = np.ma.masked_where(~(mass >= unknown), prob) if mask else prob
            ax.imshow(img, extent=ext, origin="lower", cmap=cmap, vmin=0, vmax=1, interpolation="nearest")
            _walls(ax, data, "tab:red", 0.3)
            if name != "centralized":
                t = lay.trajectories[k]
                ax.plot(t.waypoints[:, 0], t.waypoints[:, 1], lw=0.4, color="tab:orange")
                c = data.robots[k].gap_center
                if c is not None:
                    ax.add_patch(plt.Circle(c, data.scenario.data.gap_radius, fill=False, color="tab:cyan", lw=0.8))
        ax.set_title(title, fontsize=8)
    for ax in axes.ravel()[len(panels):]:
        ax.axis("off")
    fig.suptitle("occupancy probability (black = occupied); light blue = unknown; cyan: the robot's gap disc",
                 fontsize=9)
    fig.tight_layout()
    return save(fig, path, prov)


def l1_figure(path: Path, runs: Mapping[str, MapRun], prov: Mapping[str, Any], kind: str = "verification") -> Path:
    """L1 of every robot over the training steps for marginal, full-state, centralized and isolated.  The
    y axes are zoomed to the steps after the first tenth of the run, where the methods differ by a few
    hundredths (from 0.5, the uninformed map, the first checkpoints drop out of view)."""
    n = runs["marginal"].curves[kind]["l1"].shape[1]
    cols = 4
    rows = int(np.ceil((n + 1) / cols))
    fig, axes = plt.subplots(rows, cols, figsize=(3.6 * cols, 2.8 * rows), squeeze=False, sharex=True)
    steps = runs["marginal"].eval_steps
    start = steps[-1] / 10
    for k in range(n + 1):
        ax = axes.ravel()[k]
        shown = []
        for name, (label, color, ls) in METHODS.items():
            if name not in runs:
                continue
            r = runs[name]
            y = r.curves[kind]["l1"][:, k] if k < n else r.curves[kind]["l1"].mean(axis=1)
            ax.plot(r.eval_steps, y, color=color, ls=ls, lw=1.1, label=label)
            shown.append(y[np.asarray(r.eval_steps) >= start])
        lo, hi = float(np.nanmin(np.concatenate(shown))), float(np.nanmax(np.concatenate(shown)))
        pad = 0.08 * max(hi - lo, 1e-3)
        ax.set_ylim(lo - pad, hi + pad)
        ax.set_title(f"robot {k}" if k < n else "mean over robots", fontsize=8)
        ax.grid(True, alpha=0.3)
        ax.tick_params(labelsize=6)
        if k % cols == 0:
            ax.set_ylabel(f"L1 on the {kind} set", fontsize=7)
        if k >= n + 1 - cols:
            ax.set_xlabel("training step", fontsize=7)
            ax.xaxis.set_tick_params(labelbottom=True)
    axes.ravel()[0].legend(fontsize=6)
    for ax in axes.ravel()[n + 1:]:
        ax.axis("off")
    fig.suptitle(f"L1 error on each robot's {kind} set over the training steps (y axes zoomed to steps "
                 f"≥ {start:,.0f}; every curve starts at 0.5)", fontsize=9)
    fig.tight_layout()
    return save(fig, path, prov)


def gaps_figure(path: Path, data: MappingData, runs: Mapping[str, MapRun], prov: Mapping[str, Any],
                robot: int = 0, resolution: float = 0.1) -> Path:
    """Gap-disc and edge-set L1 per robot and method; one robot's held kernel mass with its edge points."""
    n = len(data.robots)
    fig, axes = plt.subplots(1, 3, figsize=(15, 3.8))
    width = 0.8 / len(METHODS)
    for ax, kind, title in ((axes[0], "gap", "gap discs: L1 on the robot's own removed region"),
                            (axes[1], "edge", "behind walls at the support edge: L1")):
        for m, (name, (label, color, _)) in enumerate(METHODS.items()):
            if name in runs:
                v = [s["l1"] for s in runs[name].final_scores[kind]]
                ax.bar(np.arange(n) + (m - 1.5) * width, v, width, color=color, label=label)
        ax.set_xticks(np.arange(n), [f"robot {k}" for k in range(n)], fontsize=6)
        ax.tick_params(labelsize=6)
        ax.set_title(title, fontsize=8)
        ax.grid(True, axis="y", alpha=0.3)
    axes[0].legend(fontsize=6)
    ax = axes[2]
    lay = data.scenario.layout
    xs, ys = metrics.grid_centers(lay.floor, resolution)
    gx, gy = np.meshgrid(xs, ys)
    mass = lay.features.index(lay.holdings[robot]).held_mass(np.column_stack([gx.ravel(), gy.ravel()]))
    im = ax.imshow(mass.reshape(gx.shape), extent=lay.floor.extent, origin="lower",
                   cmap="magma", vmin=0, vmax=1)
    ax.contour(xs, ys, mass.reshape(gx.shape), levels=[data.scenario.estimation.unknown_mass], colors="cyan",
               linewidths=0.8)
    e = data.robots[robot].edge
    ax.scatter(e.xy[:, 0], e.xy[:, 1], s=0.8, color="lime", label="edge set (unobserved, in support)")
    _walls(ax, data, "white", 0.4)
    fig.colorbar(im, ax=ax, fraction=0.03, pad=0.01).ax.tick_params(labelsize=6)
    ax.legend(fontsize=6, loc="upper right")
    ax.set_title(f"robot {robot}: held kernel mass; cyan: unknown threshold", fontsize=8)
    fig.tight_layout()
    return save(fig, path, prov)


def fullcov_figure(path: Path, runs: Mapping[str, MapRun], prov: Mapping[str, Any], labels: Sequence[str]) -> Path:
    """Small map: L1 over steps of the diagonal and the full-covariance marginal DGVI and the references."""
    fig, axes = plt.subplots(1, 2, figsize=(9, 3.2))
    colors = {"centralized": "black", "centralized_full_covariance": "0.5", "marginal": "tab:red",
              "full_covariance": "tab:purple", "isolated": "tab:green"}
    for ax, kind in zip(axes, ("verification", "gap"), strict=True):
        for lab in labels:
            r = runs[lab]
            ax.plot(r.eval_steps, r.curves[kind]["l1"].mean(axis=1), label=lab, color=colors.get(lab), lw=1.2)
        ax.set_title(f"small map: L1 on the {kind} sets (mean over robots)", fontsize=8)
        ax.set_xlabel("training step", fontsize=7)
        ax.grid(True, alpha=0.3)
        ax.tick_params(labelsize=6)
    axes[0].legend(fontsize=7)
    fig.tight_layout()
    return save(fig, path, prov)
