"""The report's PNG figures (matplotlib, Agg backend: no display needed).

``trajectories.png`` (the paper's Fig. 1, top: estimated own positions over time, true
positions as blue squares), ``error.png`` (per-agent error over time with the centralized
posterior as a reference line, Fig. 1 bottom; the anchors, whose error is their prior's, are
left out and named), ``consensus_gap.png`` and ``final_ellipses.png`` (every agent's final error
and covariance ellipse, magnified on the map by a stated factor, and at true scale relative to
the truth).  The bytes per step are one number, in the summary.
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
    """Every non-anchor agent's error over time, the centralized reference and the batch MAP.  An anchor's
    error is its prior's (about 1e-6), which would stretch the log axis by six decades: it is named in
    the title instead of drawn."""
    plt = _plt()
    fig, ax = plt.subplots(figsize=(8, 4.5))
    colors = _colors(len(ser.agents))
    anchors = [i for i in ser.agents if i in ser.anchors and i in ser.errors and len(ser.errors[i])]
    for c, i in zip(colors, ser.agents):
        if i in ser.errors and len(ser.errors[i]) and i not in anchors:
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
    note = ""
    if anchors:
        worst = max(float(np.max(ser.errors[i])) for i in anchors)
        names = ("anchors " if len(anchors) > 1 else "anchor ") + ", ".join(str(i) for i in anchors)
        note = f"\nnot drawn: {names} (error at most {worst:.1g}: its prior pins it)"
    _label(ax, "step t", "||mu_i,t - x_i||", f"{title}: estimation error{note}")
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


def _nice_factor(x: float) -> float:
    """The largest of 1, 2, 5 times a power of ten not above ``x`` (at least 1)."""
    if not np.isfinite(x) or x <= 1:
        return 1.0
    p = 10.0 ** np.floor(np.log10(x))
    return float(max(m * p for m in (1, 2, 5) if m * p <= x))


def _limits(points: np.ndarray, pad: float) -> tuple[tuple[float, float], tuple[float, float]]:
    lo, hi = points.min(axis=0), points.max(axis=0)
    span = float(max(hi - lo)) or 1.0
    return (lo[0] - pad * span, hi[0] + pad * span), (lo[1] - pad * span, hi[1] + pad * span)


def final_ellipses(ser: Series, path: Path, title: str) -> Path:
    """Left: the map, each agent's final error ``mu_i - x_i`` as an arrow from its true position,
    magnified by a stated factor (errors of centimetres on a map of tens of metres are invisible at
    scale).  Right: the errors with their covariance ellipses at true scale, relative to the truth.
    The axes are set by the truth and the agents' own estimates, never by the centralized reference
    (which can fold far away: its points outside are clipped); the legends sit outside the axes."""
    plt = _plt()
    fig, (ax, rel) = plt.subplots(1, 2, figsize=(13, 5.5), gridspec_kw={"width_ratios": [1.1, 1]})
    colors = _colors(len(ser.agents))
    fin = ser.final()
    truth = ser.truth[:, :2] if ser.truth is not None else None
    errs: dict[int, tuple[np.ndarray, np.ndarray]] = {}  # agent -> (error vector, ellipse relative to truth)
    for i, (m, cov, _) in fin.items():
        if truth is not None and i < len(truth):
            errs[i] = (m - truth[i], ellipse(m, cov, SIGMA) - truth[i])
    step = max((s for _, _, s in fin.values()), default=0)
    if truth is None or not errs:  # nothing to measure against: the estimates on the map
        for c, i in zip(colors, ser.agents):
            if i in fin:
                m, cov, _ = fin[i]
                e = ellipse(m, cov, SIGMA)
                ax.plot(e[:, 0], e[:, 1], "-", color=c, lw=1.2)
                ax.plot(m[0], m[1], "o", color=c, ms=4)
        rel.axis("off")
        ax.set_title(f"{title}: final estimates, step {step}")
        return _save(plt, fig, path)
    # the magnification: the largest error becomes at most about 15% of the map's extent
    span = float(max(truth.max(axis=0) - truth.min(axis=0))) or 1.0
    largest = max(float(np.linalg.norm(d)) for d, _ in errs.values())
    factor = _nice_factor(0.15 * span / max(largest, 1e-12))
    for c, i in zip(colors, ser.agents):
        if i not in errs:
            continue
        d, e = errs[i]
        x = truth[i]
        ax.annotate("", xy=(x[0] + factor * d[0], x[1] + factor * d[1]), xytext=(x[0], x[1]),
                    arrowprops={"arrowstyle": "-|>", "color": c, "lw": 1.6, "shrinkA": 0, "shrinkB": 0})
        rel.plot(e[:, 0], e[:, 1], "-", color=c, lw=1.2, label=f"agent {i}" if len(ser.agents) <= 10 else None)
        rel.plot(d[0], d[1], "o", color=c, ms=4)
    if ser.central_means is not None and len(ser.central_means):
        cm = ser.central_means[-1]
        k = min(len(cm), len(truth))
        central = cm[:k] - truth[:k]
        ax.plot(truth[:k, 0] + factor * central[:, 0], truth[:k, 1] + factor * central[:, 1], "k+", ms=8,
                label=f"centralized mean's error, ×{factor:g}")
        rel.plot(central[:, 0], central[:, 1], "k+", ms=8, label="centralized mean")
    _truth(ax, ser)
    ax.plot([], [], "-", color="0.3", lw=1.6, label=f"agent's error, ×{factor:g} (arrow from the truth)")
    rel.plot([0], [0], "s", mfc="none", mec="tab:blue", ms=9, label="true position")
    (x0, x1), (y0, y1) = _limits(truth, 0.15)
    ax.set_xlim(x0, x1)
    ax.set_ylim(y0, y1)
    own = np.vstack([e for _, e in errs.values()] + [d[None, :] for d, _ in errs.values()] + [np.zeros((1, 2))])
    (rx0, rx1), (ry0, ry1) = _limits(own, 0.08)
    rel.set_xlim(rx0, rx1)
    rel.set_ylim(ry0, ry1)
    for a in (ax, rel):
        a.set_aspect("equal", adjustable="box")
        a.grid(alpha=0.3)
    ax.set_xlabel("x")
    ax.set_ylabel("y")
    ax.set_title(f"{title}: final errors at step {step}, magnified ×{factor:g}\n"
                 f"(largest {largest:.2g}; true scale on the right)", fontsize=10)
    ax.legend(loc="upper center", bbox_to_anchor=(0.5, -0.1), fontsize=8, ncol=2)
    rel.set_xlabel("x error (true scale)")
    rel.set_ylabel("y error (true scale)")
    rel.set_title(f"errors and {SIGMA:g}-sigma ellipses, relative to the truth", fontsize=10)
    rel.legend(loc="upper left", bbox_to_anchor=(1.02, 1.0), fontsize=7)
    return _save(plt, fig, path)


def all_figures(ser: Series, out: Path, title: str) -> list[Path]:
    return [
        trajectories(ser, out / "trajectories.png", title),
        error(ser, out / "error.png", title),
        consensus(ser, out / "consensus_gap.png", title),
        final_ellipses(ser, out / "final_ellipses.png", title),
    ]
