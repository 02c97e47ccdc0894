"""The benchmark figures (matplotlib, Agg backend), each with its provenance as footer and PNG metadata."""

from __future__ import annotations

import json
import textwrap
from collections.abc import Mapping, Sequence
from pathlib import Path
from typing import TYPE_CHECKING, Any

import matplotlib

matplotlib.use("Agg")
import matplotlib.pyplot as plt
import numpy as np

from .provenance import one_line

if TYPE_CHECKING:
    from .accuracy_grid import Cells, Config

STYLE = {
    "centralized": {"color": "black", "ls": "--", "marker": ""},
    "full": {"color": "tab:blue", "ls": "-", "marker": "o"},
    "marginal": {"color": "tab:red", "ls": "-", "marker": "s"},
    "gabp": {"color": "tab:green", "ls": "-", "marker": "^"},
    "gabp_online": {"color": "tab:olive", "ls": "-", "marker": "v"},
    "cbp": {"color": "tab:purple", "ls": "-", "marker": "D"},
    "cbp_best": {"color": "tab:pink", "ls": ":", "marker": "d"},
}
LABELS = {"centralized": "centralized", "full": "DSMD (full)", "marginal": "DMSMD (marginal)",
          "gabp": "GaBP standard", "gabp_online": "GaBP online", "cbp": "circular BP α=0.8",
          "cbp_best": "circular BP best α"}


def _style(name: str) -> dict[str, Any]:
    st = dict(STYLE.get(name.split(" ")[0], {"color": None, "ls": "-", "marker": "o"}))
    if "(agents)" in name:
        st["ls"] = ":"
    return st


def save(fig: plt.Figure, path: Path, prov: Mapping[str, Any]) -> Path:
    path.parent.mkdir(parents=True, exist_ok=True)
    width = int(fig.get_figwidth() * 19)  # characters of 6-pt text per line
    fig.text(0.005, -0.005, textwrap.fill(one_line(dict(prov)), width), fontsize=6, color="0.4", ha="left",
             va="top")  # below the axes; bbox_inches="tight" grows the canvas to include it
    meta = {"Title": path.stem, "Description": json.dumps(dict(prov), default=str), "Software": "dmsmd_ros.bench"}
    fig.savefig(path, dpi=110, metadata=meta, bbox_inches="tight")
    plt.close(fig)
    return path


def accuracy_figure(path: Path, cells: Cells, cfg: Config, prov: Mapping[str, Any]) -> Path:
    """Fig. 2 style: one panel per graph, error vs b; top row at T, bottom row averaged over 1..T."""
    from .accuracy_grid import ALGORITHMS

    ng = len(cfg.graphs)
    fig, axes = plt.subplots(2, ng, figsize=(3.1 * ng, 6.4), squeeze=False, sharey="row")
    b = np.array(cfg.noises)
    for col, g in enumerate(cfg.graphs):
        for row, attr in enumerate(("final", "average")):
            ax = axes[row, col]
            for a in ALGORITHMS:
                vals = np.array([getattr(cells[(g, x, a)], attr).mean() for x in cfg.noises])
                err = np.array([getattr(cells[(g, x, a)], attr).std() for x in cfg.noises])
                st = _style(a)
                ax.errorbar(b, vals, yerr=err, label=LABELS[a], color=st["color"], ls=st["ls"], marker=st["marker"],
                            ms=4, lw=1.2, capsize=2)
            ax.set_xscale("log")
            ax.set_yscale("log")
            ax.set_xticks(b, [f"{x:g}" for x in b])
            ax.minorticks_off()
            ax.grid(True, alpha=0.3)
            if row == 0:
                ax.set_title(f"{g} ({_edges(g)} edges)", fontsize=9)
            if row == 1:
                ax.set_xlabel("noise b (R = b·I2)")
        axes[0, 0].set_ylabel(f"error at T={cfg.steps}")
        axes[1, 0].set_ylabel(f"error averaged over 1..{cfg.steps}")
    axes[0, -1].legend(fontsize=7, loc="best")
    fig.suptitle(f"{cfg.agents} agents, mean ± std over {cfg.seeds} seeds", fontsize=10)
    fig.tight_layout()
    return save(fig, path, prov)


def _edges(graph: str) -> int:
    from ..core.graphs import BENCHMARK_GRAPHS

    return len(BENCHMARK_GRAPHS[graph])


def fig1_figure(path: Path, truth: np.ndarray, means: Mapping[str, np.ndarray], errors: Mapping[str, np.ndarray],
                prov: Mapping[str, Any], title: str) -> Path:
    """The paper's Fig. 1: every agent's mean of its own position over the steps, one panel per algorithm
    (top; true positions as squares), the error over time (bottom)."""
    algs = [a for a in means if a != "centralized"]
    fig = plt.figure(figsize=(3.2 * len(algs), 7.0))
    grid = fig.add_gridspec(2, len(algs), height_ratios=[1.0, 0.9])
    colors = plt.cm.tab10(np.linspace(0, 1, 10))
    pad = 0.15 * (truth.max() - truth.min())
    for k, a in enumerate(algs):
        ax = fig.add_subplot(grid[0, k])
        mu = means[a]
        for i in range(mu.shape[1]):
            ax.plot(mu[:, i, 0], mu[:, i, 1], color=colors[i % 10], lw=0.8, alpha=0.8)
        ax.plot(truth[:, 0], truth[:, 1], "s", color="tab:blue", ms=6, mfc="none", label="truth")
        ax.set_xlim(truth[:, 0].min() - pad, truth[:, 0].max() + pad)
        ax.set_ylim(truth[:, 1].min() - pad, truth[:, 1].max() + pad)
        ax.set_aspect("equal")
        ax.set_title(LABELS.get(a, a), fontsize=9)
        ax.tick_params(labelsize=7)
        ax.set_xlabel("x", fontsize=8)
        ax.set_ylabel("y" if k == 0 else "", fontsize=8)
    ax = fig.add_subplot(grid[1, :])
    for a, e in errors.items():
        st = _style(a)
        ax.plot(np.arange(len(e)), e, label=LABELS.get(a, a), color=st["color"], ls=st["ls"], lw=1.2)
    ax.set_yscale("log")
    ax.set_xlabel("step t")
    ax.set_ylabel("mean error ‖μ_i − x_i‖")
    ax.grid(True, alpha=0.3)
    ax.legend(fontsize=8, ncol=3)
    fig.suptitle(f"{title}\ntop: each agent's estimate of its own position over the steps, from the common "
                 "prior mean (squares: the true positions); bottom: the error, mean over agents", fontsize=10)
    fig.tight_layout()
    return save(fig, path, prov)


def loglog_figure(path: Path, panels: Sequence[tuple[str, str, Mapping[str, tuple[Sequence[float], Sequence[float]]]]],
                  prov: Mapping[str, Any], title: str, xlabel: str = "agents n") -> Path:
    """Side-by-side log-log panels: ``(title, ylabel, {series: (x, y)})``."""
    fig, axes = plt.subplots(1, len(panels), figsize=(5.2 * len(panels), 4.4), squeeze=False)
    for ax, (ptitle, ylabel, series) in zip(axes[0], panels, strict=True):
        for name, (x, y) in series.items():
            st = _style(name)
            ax.plot(x, y, label=name, color=st["color"], ls=st["ls"], marker=st["marker"], ms=4, lw=1.2)
        ax.set_xscale("log")
        ax.set_yscale("log")
        ax.set_xlabel(xlabel)
        ax.set_ylabel(ylabel)
        ax.set_title(ptitle, fontsize=9)
        ax.grid(True, which="both", alpha=0.3)
        ax.legend(fontsize=7)
    fig.suptitle(title, fontsize=10)
    fig.tight_layout()
    return save(fig, path, prov)


#: the pareto figure's smallest gap (% of the centralized error) on its log axis; smaller gaps (0 where a
#: method is exact: the complete graph, the causal floor with enough exchanges) are drawn on it
GAP_FLOOR = 1e-3


def _plain_log_ticks(axis, lo: float, hi: float) -> None:
    """Log-axis ticks labelled as plain numbers, without minor labels (the default labels every minor
    tick of an axis spanning less than a decade or two, and they overlap): at 1, 2 and 5 times the
    powers of ten on an axis of up to two decades, at the powers of ten on a longer one."""
    from matplotlib.ticker import FuncFormatter, LogLocator, NullFormatter

    axis.set_major_locator(LogLocator(base=10, subs=(1.0, 2.0, 5.0) if hi / max(lo, 1e-300) <= 100 else (1.0,)))
    axis.set_major_formatter(FuncFormatter(lambda v, _: f"{v:,.0f}" if v >= 1 else f"{v:.10g}"))
    axis.set_minor_formatter(NullFormatter())


def pareto_figure(path: Path, cells: Cells, cfg: Config, prov: Mapping[str, Any]) -> Path:
    """Gap at T (% of the centralized error, mean over the noise levels) against payload bytes per agent
    per step: one panel per graph, one curve per method (more rounds continue a method's curve); the
    causal floor drawn at the bytes of k marginal exchanges.  Gaps below :data:`GAP_FLOOR` are drawn on
    it with an open marker, and the figure says so."""
    from .accuracy_grid import CAUSAL_LABELS, CAUSAL_ROUNDS, VARIANTS
    from .accuracy_report import rel_gap

    methods: dict[str, list[str]] = {"marginal (paper)": ["marginal"], "full (paper)": ["full"], "GaBP": ["gabp"]}
    for v in VARIANTS:
        if v.label in cfg.variants:
            methods.setdefault(v.method, []).append(v.label)
    ng = len(cfg.graphs)
    cols = min(ng, 3)
    rows = -(-ng // cols)
    fig, axes = plt.subplots(rows, cols, figsize=(4.6 * cols, 3.9 * rows), squeeze=False)
    colors = plt.cm.tab10(np.linspace(0, 1, 10))
    clipped_any = False

    def draw(ax, xs, ys, **style) -> bool:
        ys = np.asarray(ys, dtype=float)
        low = ys < GAP_FLOOR
        ax.plot(xs, np.maximum(ys, GAP_FLOOR), **style)
        if low.any():
            ax.plot(np.asarray(xs)[low], np.full(int(low.sum()), GAP_FLOOR), ls="none", marker="v", ms=7,
                    mfc="white", mec=style.get("color", "k"), zorder=4)
        return bool(low.any())

    for k, g in enumerate(cfg.graphs):
        ax = axes[k // cols, k % cols]
        clipped = False
        for m, (name, labels) in enumerate(methods.items()):
            pts = sorted((cells[(g, cfg.noises[0], a)].bytes,
                          100 * np.mean([rel_gap(cells, g, b, a) for b in cfg.noises])) for a in labels)
            xs, ys = zip(*pts, strict=True)
            clipped |= draw(ax, xs, ys, marker="o", ms=4, lw=1.2, color=colors[m % 10], label=name)
        base = cells[(g, cfg.noises[0], "marginal")].bytes
        ys = [100 * np.mean([rel_gap(cells, g, b, lab) for b in cfg.noises]) for lab in CAUSAL_LABELS]
        clipped |= draw(ax, [r * base for r in CAUSAL_ROUNDS], ys, ls="--", marker="x", ms=5, lw=1.0,
                        color="k", label="causal floor (k exchanges)")
        ax.set_xscale("log")
        ax.set_yscale("log")
        _plain_log_ticks(ax.xaxis, *ax.get_xlim())
        _plain_log_ticks(ax.yaxis, *ax.get_ylim())
        if clipped:
            ax.axhline(GAP_FLOOR, color="0.6", lw=0.6, ls=":")
        clipped_any |= clipped
        ax.grid(True, which="both", alpha=0.3)
        ax.set_title(f"{g} ({_edges(g)} edges)", fontsize=9)
        ax.set_xlabel("bytes per agent per step")
        ax.set_ylabel("gap at T, % of the centralized error")
    for k in range(ng, rows * cols):
        axes[k // cols, k % cols].axis("off")
    handles, names = axes[0, -1].get_legend_handles_labels()
    if clipped_any:
        handles.append(plt.Line2D([], [], ls="none", marker="v", ms=7, mfc="white", mec="k"))
        names.append(f"gap below {GAP_FLOOR:g} % (0: exact), drawn at {GAP_FLOOR:g} %")
    fig.suptitle(f"{cfg.agents} agents, T = {cfg.steps}, mean over b ∈ {{{', '.join(f'{b:g}' for b in cfg.noises)}}} "
                 f"and {cfg.seeds} seeds" + (f"; gaps below {GAP_FLOOR:g} % drawn at {GAP_FLOOR:g} % (open triangles)"
                                              if clipped_any else ""), fontsize=10)
    fig.tight_layout()
    fig.legend(handles, names, fontsize=7, loc="center left", bbox_to_anchor=(1.0, 0.5))  # beside, not on, the data
    return save(fig, path, prov)
