"""The report's PNG figures (matplotlib, Agg backend: no display needed).

``trajectories.png`` (the paper's Fig. 1, top: estimated own positions over time, true
positions as blue squares), ``error.png`` (per-agent error over time with the centralized
posterior as a reference line, Fig. 1 bottom), ``consensus_gap.png``, ``bytes_per_step.png``
and ``final_ellipses.png`` (final estimates with their covariance ellipses on the map).
"""

from __future__ import annotations

from pathlib import Path

import numpy as np

from ..ros.recording.markers import ellipse
from .analysis import Series

SIGMA = 2.0


def _plt():
    import matplotlib

    matplotlib.use("Agg", force=True)
    import matplotlib.pyplot as plt

    return plt


def _save(plt, fig, path: Path) -> Path:
    fig.tight_layout()
    fig.savefig(path, dpi=110)
    plt.close(fig)
    return path


def _label(ax, xlabel: str, ylabel: str, title: str) -> None:
    ax.set_xlabel(xlabel)
    ax.set_ylabel(ylabel)
    ax.set_title(title)


def _colors(n: int):
    plt = _plt()
    cmap = plt.get_cmap("tab10" if n <= 10 else "viridis")
    return [cmap(k % 10) if n <= 10 else cmap(k / max(n - 1, 1)) for k in range(n)]


def _truth(ax, ser: Series, label: bool = True) -> None:
    if ser.truth is None:
        return
    t = ser.truth
    ax.scatter(t[:, 0], t[:, 1], marker="s", s=60, facecolors="none", edgecolors="tab:blue", linewidths=1.5,
               label="true position", zorder=5)
    if label and len(t) <= 60:
        for i, p in enumerate(t):
            ax.annotate(str(i), (p[0], p[1]), textcoords="offset points", xytext=(6, 6), fontsize=8)


def trajectories(ser: Series, path: Path, title: str) -> Path:
    plt = _plt()
    fig, ax = plt.subplots(figsize=(7, 6))
    colors = _colors(len(ser.agents))
    for c, i in zip(colors, ser.agents):
        m = ser.means.get(i)
        if m is None or not len(m):
            continue
        ax.plot(m[:, 0], m[:, 1], "-", color=c, lw=1.0, alpha=0.8)
        ax.plot(m[-1, 0], m[-1, 1], "o", color=c, ms=4)
    _truth(ax, ser)
    ax.set_aspect("equal", adjustable="datalim")
    _label(ax, "x", "y", f"{title}: estimated own positions mu_i,t")
    ax.legend(loc="best", fontsize=8)
    ax.grid(alpha=0.3)
    return _save(plt, fig, path)


def error(ser: Series, path: Path, title: str) -> Path:
    plt = _plt()
    fig, ax = plt.subplots(figsize=(8, 4.5))
    colors = _colors(len(ser.agents))
    for c, i in zip(colors, ser.agents):
        if i in ser.errors and len(ser.errors[i]):
            ax.plot(ser.steps[i], np.maximum(ser.errors[i], 1e-12), "-", color=c, lw=0.9, alpha=0.8,
                    label=f"agent {i}" if len(ser.agents) <= 10 else None)
    if ser.central_error is not None and ser.central_steps is not None:
        ax.plot(ser.central_steps, np.maximum(ser.central_error, 1e-12), "k--", lw=1.6,
                label="centralized posterior (mean over agents)" if ser.map_error is None
                else "centralized GVI (mean over agents)")
    if ser.map_error is not None and ser.map_step is not None:
        ax.axhline(max(ser.map_error, 1e-12), color="0.4", ls=":", lw=1.4,
                   label=f"batch MAP of steps 0..{ser.map_step - 1} (mean over agents)")
    ax.set_yscale("log")
    _label(ax, "step t", "||mu_i,t - x_i||", f"{title}: estimation error")
    ax.grid(alpha=0.3, which="both")
    ax.legend(loc="best", fontsize=7, ncol=2)
    return _save(plt, fig, path)


def consensus(ser: Series, path: Path, title: str) -> Path:
    plt = _plt()
    fig, ax = plt.subplots(figsize=(8, 4))
    positive = ser.consensus_gap > 0
    if positive.any():  # the gap is exactly 0 where both ends still hold the same prior
        ax.plot(ser.consensus_steps[positive], ser.consensus_gap[positive], "-", color="tab:purple")
        ax.set_yscale("log")
    else:
        ax.text(0.5, 0.5, "not defined for this algorithm\n(its messages are not beliefs)", ha="center",
                va="center", transform=ax.transAxes)
    _label(ax, "step t", "max over edges of max |mu_i(S) - mu_j(S)|", f"{title}: consensus gap")
    ax.grid(alpha=0.3, which="both")
    return _save(plt, fig, path)


def bytes_per_step(ser: Series, path: Path, title: str) -> Path:
    plt = _plt()
    fig, ax = plt.subplots(figsize=(8, 4))
    if len(ser.bytes_steps):
        ax.plot(ser.bytes_steps, ser.bytes_per_agent, "-", color="tab:green", drawstyle="steps-mid")
        ax.set_ylim(bottom=0)
    _label(ax, "step t (of the message)", "marginal bytes sent per agent", f"{title}: bytes per step")
    ax.grid(alpha=0.3)
    return _save(plt, fig, path)


def final_ellipses(ser: Series, path: Path, title: str) -> Path:
    """Left: the map with final means and ellipses.  Right: the same relative to the truth
    (``mu_i - x_i``) at a scale where the ellipses are visible."""
    plt = _plt()
    fig, (ax, rel) = plt.subplots(1, 2, figsize=(12, 5.5), gridspec_kw={"width_ratios": [1.2, 1]})
    colors = _colors(len(ser.agents))
    fin = ser.final()
    for c, i in zip(colors, ser.agents):
        if i not in fin:
            continue
        m, cov, _ = fin[i]
        e = ellipse(m, cov, SIGMA)
        ax.plot(e[:, 0], e[:, 1], "-", color=c, lw=1.2)
        ax.plot(m[0], m[1], "o", color=c, ms=4)
        if ser.truth is not None and i < len(ser.truth):
            x = ser.truth[i][:2]
            rel.plot(e[:, 0] - x[0], e[:, 1] - x[1], "-", color=c, lw=1.2,
                     label=f"agent {i}" if len(ser.agents) <= 10 else None)
            rel.plot(m[0] - x[0], m[1] - x[1], "o", color=c, ms=4)
    if ser.central_means is not None and len(ser.central_means):
        cm = ser.central_means[-1]
        ax.plot(cm[:, 0], cm[:, 1], "k+", ms=8, label="centralized posterior mean")
        if ser.truth is not None:
            k = min(len(cm), len(ser.truth))
            d = cm[:k] - ser.truth[:k, :2]
            rel.plot(d[:, 0], d[:, 1], "k+", ms=8, label="centralized mean")
    _truth(ax, ser)
    rel.plot([0], [0], "s", mfc="none", mec="tab:blue", ms=9, label="true position")
    step = max((s for _, _, s in fin.values()), default=0)
    for a in (ax, rel):
        a.set_aspect("equal", adjustable="datalim")
        a.grid(alpha=0.3)
    ax.set_xlabel("x")
    ax.set_ylabel("y")
    ax.set_title(f"{title}: final estimates, step {step}")
    ax.legend(loc="best", fontsize=8)
    rel.set_xlabel("x error")
    rel.set_ylabel("y error")
    rel.set_title(f"relative to the truth, {SIGMA:g}-sigma ellipses")
    rel.legend(loc="best", fontsize=7, ncol=2)
    return _save(plt, fig, path)


def all_figures(ser: Series, out: Path, title: str) -> list[Path]:
    return [
        trajectories(ser, out / "trajectories.png", title),
        error(ser, out / "error.png", title),
        consensus(ser, out / "consensus_gap.png", title),
        bytes_per_step(ser, out / "bytes_per_step.png", title),
        final_ellipses(ser, out / "final_ellipses.png", title),
    ]
