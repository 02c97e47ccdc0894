"""The markdown body of ``benchmarks/accuracy.md``: definitions, claims, tables."""

from __future__ import annotations

from typing import Any

from .accuracy import ALGORITHMS, SETTLE_FRACTIONS, TUNE_SEED_OFFSET, Cells, Config
from .output import num, pm, table

TITLES = {
    "centralized": "centralized", "full": "DSMD (full)", "marginal": "DMSMD (marginal)",
    "gabp": "GaBP standard", "gabp_online": "GaBP online (paper)", "cbp": "cBP α=0.8", "cbp_best": "cBP best α",
}
NEES_SHORT = {"honest": "H", "conservative": "C", "overconfident": "O", "n/a": "?"}


ONLINE_BP_NOTE = (
    "Why the paper's BP forms (GaBP online, circular BP) fare so much worse here than in the paper's Fig. 2: "
    "implemented as the paper writes them (`dmsmd_ros/core/algorithms/gabp_online.py`), the belief multiplies in "
    "every incoming message of every step, p_i,t+1 = p_i,t prod_k m_ki,t, and each message is built from the "
    "sender's belief, which already holds what the receiver sent before. Information is counted again every "
    "step (hence NEES in the hundreds to tens of thousands: overconfident), and the messages of the first steps, "
    "computed from the uninformed prior at the origin, are never forgotten, so the means move towards the truth "
    "only slowly (settle > 500 steps). The standard form (`gabp`: messages recomputed each step from the "
    "accumulated measurement factors, belief = prior x latest messages) has neither problem and stays close "
    "to the exact posterior (its gap and NEES above). The paper does not give its BP implementation; its "
    "figures suggest one closer to the standard form."
)


def _grid_table(cells: Cells, cfg: Config, cell_text: Any) -> str:
    header = ["graph", "b", *[TITLES[a] for a in ALGORITHMS]]
    rows = []
    for g in cfg.graphs:
        for b in cfg.noises:
            rows.append([g, f"{b:g}", *[cell_text(cells[(g, b, a)]) for a in ALGORITHMS]])
    return table(header, rows)


def _settle(v: int | None, steps: int) -> str:
    return f"> {steps}" if v is None else str(v)


def remarks(cells: Cells, cfg: Config, best: dict[tuple[str, float], dict[str, Any]]) -> list[str]:
    """Data-driven bullet points: NEES classes, the α sweep's choice, how far each estimator ends from the oracle."""
    keys = [(g, b) for g in cfg.graphs for b in cfg.noises]
    out = []
    for a in ALGORITHMS:
        cs = [cells[(*k, a)] for k in keys]
        classes = {c: sum(x.nees_class == c for x in cs) for c in ("honest", "conservative", "overconfident")}
        rel_gap = [float(x.gap.mean() / cells[(x.graph, x.noise, "centralized")].final.mean()) for x in cs]
        out.append(
            f"- {TITLES[a]}: NEES {num(min(x.nees_mean for x in cs))}–{num(max(x.nees_mean for x in cs))} ("
            + ", ".join(f"{v} {k}" for k, v in classes.items() if v) + f" of {len(cs)} cells); gap to the "
            f"centralized mean at T = {num(100 * min(rel_gap), 2)}–{num(100 * max(rel_gap), 2)}% of the "
            "centralized error.")
    alphas: dict[float, int] = {}
    for k in keys:
        alphas[best[k]["best_alpha"]] = alphas.get(best[k]["best_alpha"], 0) + 1
    out.append("- The circular-BP sweep chose " + ", ".join(f"α = {a:g} in {n} cell(s)" for a, n in sorted(
        alphas.items())) + " (α = 1 is GaBP online).")
    return out


def body(cells: Cells, cfg: Config, best: dict[tuple[str, float], dict[str, Any]],
         verdicts: list[dict[str, Any]]) -> str:
    s = cfg.seeds
    any_cell = next(iter(cells.values()))
    lo, hi = any_cell.nees_interval
    parts = [
        "## Set-up",
        "",
        f"{cfg.agents} agents; graphs {', '.join(cfg.graphs)} (`dmsmd_ros.core.graphs.BENCHMARK_GRAPHS`); "
        f"noise covariance R_ij = b·I2 for b ∈ {{{', '.join(f'{b:g}' for b in cfg.noises)}}}; T = {cfg.steps} "
        f"steps; seeds 0..{s - 1} (one measurement stream per seed, shared by every algorithm); anchor agent 0 at "
        "the origin, positions on a circle with neighbour spacing 10 (`make_scenario`); step size alpha_t = 1; "
        "default prior (information 1e-2, anchor 1e6).",
        "",
        "The paper's text calls b an *information* value while the caption of its Fig. 2 calls it a noise "
        "*variance*; we follow DESIGN.md (b is the covariance), so larger b means noisier measurements.",
        "",
        "- **error** = mean over agents of ‖agent i's mean of x_i − x_i‖ (DESIGN.md §4), at T and averaged over "
        "steps 1..T (the paper's Fig. 2 caption says \"500-step average\", its text \"error at T = 500\": both are "
        "given).",
        "- **gap** = mean over agents of ‖agent i's mean of x_i − centralized mean of x_i‖ at T.",
        f"- **NEES** of each non-anchor agent's own position at T, averaged over agents and seeds; d = 2 for an "
        f"honest covariance. Class: H(onest) if inside [{num(lo)}, {num(hi)}] (the 95% interval of a mean of {s} "
        "χ²₂ values — seeds, not agents, are counted as independent), C(onservative) below, O(verconfident) above.",
        f"- **settle** = first step after which the seed-mean error stays below {SETTLE_FRACTIONS[0]:g} × "
        "(and 0.02 ×) its initial value.",
        f"- **cBP best α**: circular BP with the α ∈ {{{', '.join(f'{a:g}' for a in cfg.alphas)}}} of lowest mean "
        f"error at T on {cfg.tune_seeds} separate tuning seeds ({TUNE_SEED_OFFSET}..), chosen per (graph, b) and "
        "then evaluated on the evaluation seeds (α = 1 is exactly GaBP online).",
        "",
        "## The paper's claims, checked",
        "",
    ]
    for v in verdicts:
        parts += [f"- **{v['verdict']}** — {v['claim']} {v['evidence']}", ""]
    parts += ["## Other observations (from the same runs)", "", *remarks(cells, cfg, best), "", ONLINE_BP_NOTE, ""]
    parts += [
        "## Figure",
        "",
        "![error vs b, one panel per graph](accuracy.png)",
        "",
        f"## Error at T = {cfg.steps} (mean ± std over {s} seeds)",
        "",
        _grid_table(cells, cfg, lambda c: pm(c.final.mean(), c.final.std(ddof=1) if len(c.final) > 1 else 0.0)),
        "",
        f"## Error averaged over steps 1..{cfg.steps} (mean ± std over seeds)",
        "",
        _grid_table(cells, cfg,
                    lambda c: pm(c.average.mean(), c.average.std(ddof=1) if len(c.average) > 1 else 0.0)),
        "",
        "## Gap to the centralized posterior mean at T (mean over seeds)",
        "",
        _grid_table(cells, cfg, lambda c: num(c.gap.mean())),
        "",
        "## NEES at T (mean over non-anchor agents and seeds; H/C/O)",
        "",
        _grid_table(cells, cfg, lambda c: f"{num(c.nees_mean)} {NEES_SHORT[c.nees_class]}"),
        "",
        f"## Settling: steps until the seed-mean error stays below {SETTLE_FRACTIONS[0]:g} / "
        f"{SETTLE_FRACTIONS[1]:g} × its initial value",
        "",
        _grid_table(cells, cfg, lambda c: " / ".join(_settle(c.settle(f), cfg.steps) for f in SETTLE_FRACTIONS)),
        "",
        f"## Circular BP α sweep (mean error at T over the {cfg.tune_seeds} tuning seeds)",
        "",
        table(["graph", "b", *[f"α={a:g}" for a in cfg.alphas], "best α"],
              [[g, f"{b:g}", *[num(best[(g, b)]["mean_final_error"][a]) for a in cfg.alphas],
                f"{best[(g, b)]['best_alpha']:g}"] for g in cfg.graphs for b in cfg.noises]),
        "",
        "Raw per-seed figures: `accuracy.csv`; everything above plus seed-mean error curves: `accuracy.json`.",
    ]
    return "\n".join(parts)
