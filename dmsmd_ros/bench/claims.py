"""The paper's qualitative claims about Fig. 1/2 (Section VII), checked against the accuracy grid.

Each check returns ``{"claim", "verdict", "evidence"}`` with the numbers behind the
verdict; verdicts are ``holds``, ``partly`` (some cells or some parts hold),
``fails`` or ``not tested`` (the grid lacks the cells).  Comparisons are paired:
every algorithm ran on the same measurements, so "A beats B" is judged per cell
by the mean over seeds, and the paired t-test p-value is reported with it.

"BP" in the paper is its online form (``gabp_online``); the standard form
(``gabp``) and the swept circular BP (``cbp_best``) are reported beside it.
"""

from __future__ import annotations

from typing import Any

import numpy as np

from .accuracy_grid import Cell, Cells, Config
from .output import num
from .stats import paired

SPARSE = ("line", "ring", "ring_diameters")
DENSE = ("circulant_1_2", "circulant_1_2_3", "complete")
DISTRIBUTED = ("full", "marginal", "gabp", "gabp_online", "cbp", "cbp_best")
PAPER_SET = ("full", "marginal", "gabp_online", "cbp")  # the four lines of the paper's Fig. 2


def _verdict(ok: int, total: int) -> str:
    if total == 0:
        return "not tested"
    return "holds" if ok == total else "fails" if ok == 0 else "partly"


def _mean(c: Cell) -> float:
    return float(c.final.mean())


def _cmp(cells: Cells, g: str, b: float, a: str, other: str) -> str:
    p = paired(cells[(g, b, a)].final, cells[(g, b, other)].final)
    return f"{num(100 * p['rel'], 2)}% (p={num(p['p'], 2)})"


def full_best(cells: Cells, cfg: Config) -> dict[str, Any]:
    keys = [(g, b) for g in cfg.graphs for b in cfg.noises]
    best_cells, ratios, gaps = [], [], []
    for g, b in keys:
        errs = {a: _mean(cells[(g, b, a)]) for a in DISTRIBUTED}
        if errs["full"] <= min(errs.values()) * (1 + 1e-9):
            best_cells.append((g, b))
        c = _mean(cells[(g, b, "centralized")])
        ratios.append(errs["full"] / c)
        gaps.append(float(cells[(g, b, "full")].gap.mean()) / c)
    negligible = bool(keys) and max(ratios) <= 1.05 and max(gaps) <= 0.05
    ok = len(best_cells) == len(keys) and negligible
    verdict = "not tested" if not keys else "holds" if ok else "partly" if best_cells or negligible else "fails"
    winners: dict[str, int] = {}
    for g, b in keys:
        w = min(DISTRIBUTED, key=lambda a, g=g, b=b: _mean(cells[(g, b, a)]))
        winners[w] = winners.get(w, 0) + 1
    worst = max(zip(ratios, keys, strict=True))
    return {
        "claim": "Full-state DSMD is the best distributed algorithm across the board, with negligible error.",
        "verdict": verdict,
        "evidence": (
            f"DSMD has the lowest mean error at T among the distributed algorithms in {len(best_cells)}/{len(keys)} "
            "cells (ties count); the lowest is " + ", ".join(f"{a} in {k}" for a, k in sorted(
                winners.items(), key=lambda kv: -kv[1])) + f". DSMD's error is {num(min(ratios), 4)}–"
            f"{num(max(ratios), 4)} × the centralized posterior's (worst: {worst[1][0]}, b={worst[1][1]:g}) and its "
            f"gap to the centralized mean is up to {num(100 * max(gaps), 2)}% of the centralized error. "
            "\"Negligible\" is read as: equal to the exact posterior's error (no estimator beats it on average)."
        ),
    }


def marginal_close_and_better_sparse(cells: Cells, cfg: Config) -> dict[str, Any]:
    keys = [(g, b) for g in cfg.graphs for b in cfg.noises]
    sparse = [(g, b) for g, b in keys if g in SPARSE]
    ratio = [(_mean(cells[(g, b, "marginal")]) / _mean(cells[(g, b, "full")]), g, b) for g, b in keys]
    wins = {o: [k for k in sparse if _mean(cells[(*k, "marginal")]) < _mean(cells[(*k, o)])]
            for o in ("gabp_online", "cbp", "gabp", "cbp_best")}
    paper_ok = sum(1 for k in sparse if k in wins["gabp_online"] and k in wins["cbp"])
    worst = max(ratio) if ratio else (float("nan"), "", 0.0)
    sparse_ratio = [r for r, g, _ in ratio if g in SPARSE]
    ev = (
        f"DMSMD / DSMD error at T: median {num(float(np.median([r for r, _, _ in ratio])), 4)}, "
        f"on the sparse graphs at most {num(max(sparse_ratio), 4) if sparse_ratio else '—'}, overall at most "
        f"{num(worst[0], 4)} ({worst[1]}, b={worst[2]:g}). On the {len(sparse)} sparse cells DMSMD beats "
        f"BP (online form) in {len(wins['gabp_online'])}, circular BP (0.8) in {len(wins['cbp'])}, both in "
        f"{paper_ok}; it beats standard GaBP in {len(wins['gabp'])} and circular BP with the swept alpha in "
        f"{len(wins['cbp_best'])}."
    )
    if sparse:
        rel = [paired(cells[(*k, "marginal")].final, cells[(*k, "gabp")].final) for k in sparse]
        lo_rel, hi_rel = 100 * min(r["rel"] for r in rel), 100 * max(r["rel"] for r in rel)
        ev += (f" Against standard GaBP on the sparse cells DMSMD's error differs by {lo_rel:+.1f}% to {hi_rel:+.1f}% "
               f"(paired mean difference / GaBP's error; + = DMSMD worse; p < 0.05 in "
               f"{sum(r['p'] < 0.05 for r in rel)}/{len(rel)} cells).")
    losses = [f"{g}/b={b:g}: DMSMD vs BP-online {_cmp(cells, g, b, 'marginal', 'gabp_online')}, vs cBP "
              f"{_cmp(cells, g, b, 'marginal', 'cbp')}" for g, b in sparse
              if not ((g, b) in wins["gabp_online"] and (g, b) in wins["cbp"])]
    if losses:
        ev += " Cells where it does not beat both: " + "; ".join(losses[:6]) + "."
    return {
        "claim": "DMSMD follows DSMD closely and has lower error than BP and circular BP on the 3 sparser "
                 "graphs at every noise level.",
        "verdict": _verdict(paper_ok, len(sparse)),
        "evidence": ev,
    }


def marginal_degrades_dense(cells: Cells, cfg: Config) -> dict[str, Any]:
    hi = max(cfg.noises)
    lo = min(cfg.noises)
    dense = [g for g in cfg.graphs if g in DENSE]
    if not dense or hi == lo:
        return {"claim": "DMSMD's error grows on dense graphs at high noise, where BP is slightly better.",
                "verdict": "not tested", "evidence": "the grid lacks dense graphs or several noise levels"}

    def excess(g: str, b: float) -> float:
        return _mean(cells[(g, b, "marginal")]) / _mean(cells[(g, b, "centralized")]) - 1

    grows = [g for g in dense if excess(g, hi) > excess(g, lo)]
    bp_better = [g for g in dense if _mean(cells[(g, hi, "gabp_online")]) < _mean(cells[(g, hi, "marginal")])]
    std_better = [g for g in dense if _mean(cells[(g, hi, "gabp")]) < _mean(cells[(g, hi, "marginal")])]
    both = [g for g in dense if g in grows and (g in bp_better or g in std_better)]
    parts = ", ".join(
        f"{g}: excess over centralized {num(100 * excess(g, lo), 2)}% at b={lo:g} → {num(100 * excess(g, hi), 2)}% "
        f"at b={hi:g}; BP-online vs DMSMD {_cmp(cells, g, hi, 'gabp_online', 'marginal')}, "
        f"standard GaBP vs DMSMD {_cmp(cells, g, hi, 'gabp', 'marginal')}" for g in dense)
    return {
        "claim": f"DMSMD's error increases on the dense graphs as noise increases (b={hi:g}), where BP surpasses "
                 "it by a small margin.",
        "verdict": _verdict(len(both), len(dense)),
        "evidence": (
            f"\"Excess\" = DMSMD's error at T over the centralized posterior's, minus 1. It grows from b={lo:g} "
            f"to b={hi:g} on {len(grows)}/{len(dense)} dense graphs; at b={hi:g} BP (online) beats DMSMD on "
            f"{len(bp_better)}/{len(dense)}, standard GaBP on {len(std_better)}/{len(dense)}; both parts hold on "
            f"{len(both)}/{len(dense)} ({', '.join(both) or 'none'}). {parts}. "
            "(Relative differences: negative = the first is better.)"
        ),
    }


def cbp_worst_sparse(cells: Cells, cfg: Config) -> dict[str, Any]:
    hi = max(cfg.noises)
    sparse = [g for g in cfg.graphs if g in SPARSE]
    dense = [g for g in cfg.graphs if g in DENSE]
    if not sparse:
        return {"claim": "Circular BP is the least accurate on sparse graphs at high noise.",
                "verdict": "not tested", "evidence": "no sparse graph in the grid"}
    worst = [g for g in sparse
             if max(PAPER_SET, key=lambda a, g=g: _mean(cells[(g, hi, a)])) == "cbp"]
    ranks = []
    for g in sparse:
        ordered = sorted(PAPER_SET, key=lambda a, g=g: _mean(cells[(g, hi, a)]))
        ranks.append(f"{g}: " + " < ".join(f"{a} {num(_mean(cells[(g, hi, a)]))}" for a in ordered))
    every_b = [g for g in sparse if all(max(PAPER_SET, key=lambda a, g=g, b=b: _mean(cells[(g, b, a)])) == "cbp"
                                        for b in cfg.noises)]

    def spread(algs: tuple[str, ...]) -> list[float]:
        return [max(_mean(cells[(g, b, a)]) for a in algs) / min(_mean(cells[(g, b, a)]) for a in algs)
                for g in dense for b in cfg.noises]

    four, smd_bp = spread(PAPER_SET), spread(("full", "marginal", "gabp"))
    close = bool(four) and max(four) <= 1.1
    ev = (f"(a) At b={hi:g}, circular BP (α 0.8) has the largest error of the paper's four algorithms on "
          f"{len(worst)}/{len(sparse)} sparse graphs ({'; '.join(ranks)}); it is the largest at every b on "
          f"{len(every_b)}/{len(sparse)} (so not only \"as the noise increases\").")
    if four:
        ev += (f" (b) On the dense graphs the four algorithms' errors differ by a factor {num(min(four), 4)}–"
               f"{num(max(four), 4)} (max/min per cell; \"close\" taken as ≤ 1.1); DSMD, DMSMD and standard GaBP "
               f"alone differ by {num(min(smd_bp), 4)}–{num(max(smd_bp), 4)}×.")
    parts_ok = int(len(worst) == len(sparse)) + (int(close) if four else 0)
    return {"claim": "Circular BP is the least accurate on sparse graphs as the noise increases; on dense graphs "
                     "the errors are too close to compare.",
            "verdict": _verdict(parts_ok, 2 if four else 1), "evidence": ev}


def bp_slower(cells: Cells, cfg: Config, fractions: tuple[float, ...] = (0.1, 0.02)) -> dict[str, Any]:
    """Judged on the last (strictest) fraction; the others are reported."""
    keys = [(g, b) for g in cfg.graphs for b in cfg.noises]

    def t(g: str, b: float, a: str, f: float) -> float:
        s = cells[(g, b, a)].settle(f)
        return float("inf") if s is None else float(s)

    def steps(v: float) -> str:
        return f"> {cfg.steps}" if v == float("inf") else num(v)

    ev, slower = [], []
    for f in fractions:
        slower = [k for k in keys
                  if min(t(*k, "gabp_online", f), t(*k, "cbp", f)) > max(t(*k, "marginal", f), t(*k, "full", f))]
        std_slower = [k for k in keys if t(*k, "gabp", f) > max(t(*k, "marginal", f), t(*k, "full", f))]
        med = {a: float(np.median([t(*k, a, f) for k in keys])) if keys else float("nan")
               for a in ("full", "marginal", "gabp", "gabp_online", "cbp")}
        ev.append(f"to {f:g} × the initial error, BP (online) and circular BP are both later than both DSMD and DMSMD "
                  f"in {len(slower)}/{len(keys)} cells, standard GaBP in {len(std_slower)}/{len(keys)} (median steps: "
                  + ", ".join(f"{a} {steps(v)}" for a, v in med.items()) + ")")
    return {
        "claim": "The BP algorithms converge slower than DSMD and DMSMD.",
        "verdict": _verdict(len(slower), len(keys)),
        "evidence": ("Steps until the seed-mean error stays below a fraction of its initial value: " + "; ".join(ev)
                     + f". The verdict uses {fractions[-1]:g} and the paper's BP forms (see also fig1.md)."),
    }


def check(cells: Cells, cfg: Config) -> list[dict[str, Any]]:
    return [full_best(cells, cfg), marginal_close_and_better_sparse(cells, cfg), marginal_degrades_dense(cells, cfg),
            cbp_worst_sparse(cells, cfg), bp_slower(cells, cfg)]
