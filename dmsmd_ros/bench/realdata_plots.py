"""The figures of the real-LiDAR benchmark: the robots' maps of the Intel lab, score curves, feature spacings.

Maps are drawn as occupancy grids: white free, black occupied, grey unknown (a robot's held kernel
mass below ``estimation.unknown_mass``, or no kernel near the cell); the robots' stretches of the log
are drawn on top in their colours.  Each function draws one PNG through :func:`.plots.save`.
"""

from __future__ import annotations

from collections.abc import Mapping, Sequence
from pathlib import Path
from typing import Any

import matplotlib.pyplot as plt
import numpy as np

from ..mapping import metrics
from ..mapping.data import MappingData
from ..mapping.engine import MapRun
from .plots import save

_COLORS = plt.cm.tab10(np.arange(10))
_METHODS = {"centralized": ("centralized", "black", "--"), "marginal": ("marginal DGVI", "tab:red", "-"),
            "isolated": ("isolated", "tab:green", ":")}
_CMAP = plt.cm.gray_r.with_extremes(bad="0.72")


def _map(ax: plt.Axes, data: MappingData, run: MapRun, robot: int, resolution: float) -> None:
    lay = data.scenario.layout
    xs, ys = metrics.grid_centers(lay.floor, resolution)
    ctx = run.context_of(robot)
    prob, mass = metrics.occupancy_grid(run.estimate_of(robot), ctx.featurizer, xs, ys, ctx.xi)
    img = np.ma.masked_where(~(mass >= data.scenario.estimation.unknown_mass), prob)
    ax.imshow(img, extent=lay.floor.extent, origin="lower", cmap=_CMAP, vmin=0, vmax=1, interpolation="nearest")
    ax.set_aspect("equal")
    ax.tick_params(labelsize=6)


def _stretches(ax: plt.Axes, data: MappingData, mine: int | None) -> None:
    rec = data.scenario.recording
    for k, (a, b) in enumerate(rec.stretches):
        xy = rec.poses[a:b, :2]
        own = mine is None or k == mine
        ax.plot(xy[:, 0], xy[:, 1], color=_COLORS[k % 10], lw=1.4 if own else 0.5, alpha=1.0 if own else 0.45,
                label=f"robot {k}" if mine is None else None)


def maps_figure(path: Path, data: MappingData, runs: Mapping[str, MapRun], prov: Mapping[str, Any],
                resolution: float = 0.1) -> Path:
    """The centralized map of the lab beside every robot's marginal map, the stretches on top."""
    n = len(data.robots)
    cols = 4
    rows = int(np.ceil((n + 1) / cols))
    fig, axes = plt.subplots(rows, cols, figsize=(4.2 * cols, 4.6 * rows), squeeze=False)
    ax = axes[0, 0]
    _map(ax, data, runs["centralized"], 0, resolution)
    _stretches(ax, data, None)
    ax.legend(fontsize=5, loc="upper right", ncol=2)
    ax.set_title("centralized: every robot's scans", fontsize=8)
    unknown = data.scenario.estimation.unknown_mass
    for k in range(n):
        ax = axes.ravel()[k + 1]
        _map(ax, data, runs["marginal"], k, resolution)
        _stretches(ax, data, k)
        ax.set_title(f"robot {k}, marginal DGVI (grey: held mass < {unknown:g})", fontsize=8)
    for ax in axes.ravel()[n + 1:]:
        ax.axis("off")
    fig.suptitle(f"{data.scenario.name}: occupancy (white free, black occupied, grey unknown); lines: the robots' "
                 "stretches of the log (thick: the robot's own)", fontsize=9)
    fig.tight_layout()
    return save(fig, path, prov)


def curves_figure(path: Path, runs: Mapping[str, MapRun], prov: Mapping[str, Any]) -> Path:
    """L1 and NLL over the steps, on the robots' own held-out scans and on the regions they never scanned."""
    fig, axes = plt.subplots(2, 2, figsize=(11, 7), squeeze=False)
    for col, (kind, what) in enumerate((("verification", "own held-out scans"),
                                        ("edge", "regions never scanned (others' held-out points)"))):
        for row, metric in enumerate(("l1", "nll")):
            ax = axes[row, col]
            for name, (label, color, ls) in _METHODS.items():
                if name not in runs:
                    continue
                r = runs[name]
                y = r.curves[kind][metric]
                ax.plot(r.eval_steps, np.nanmean(y, axis=1), color=color, ls=ls, lw=1.4, label=f"{label} (mean)")
                if name == "marginal":
                    for k in range(y.shape[1]):
                        ax.plot(r.eval_steps, y[:, k], color=color, lw=0.4, alpha=0.4)
            ax.set_yscale("log")
            ax.grid(True, alpha=0.3, which="both")
            ax.tick_params(labelsize=6)
            ax.set_xlabel("training step", fontsize=7)
            ax.set_ylabel(metric.upper(), fontsize=7)
            ax.set_title(f"{metric.upper()} on {what}; thin: each robot (marginal)", fontsize=8)
    axes[0, 0].legend(fontsize=7)
    fig.tight_layout()
    return save(fig, path, prov)


def spacing_figure(path: Path, rows: Sequence[Mapping[str, Any]], prov: Mapping[str, Any],
                   resolution: float = 0.1) -> Path:
    """The centralized map at each feature spacing."""
    fig, axes = plt.subplots(1, len(rows), figsize=(4.2 * len(rows), 4.6), squeeze=False)
    for ax, r in zip(axes.ravel(), rows, strict=True):
        _map(ax, r["_data"], r["_run"], 0, resolution)
        ax.set_title(f"spacing {r['spacing']:g} m: {r['features']:,} features, held-out NLL {r['nll']:.3f}",
                     fontsize=8)
    fig.suptitle("the centralized map of the Intel lab at each feature spacing (one pass)", fontsize=9)
    fig.tight_layout()
    return save(fig, path, prov)
