"""The markdown body of ``benchmarks/accuracy.md``: definitions, claims, tables."""

from __future__ import annotations

from typing import Any

from .accuracy_grid import (
    ALGORITHMS,
    CAUSAL_LABELS,
    CAUSAL_ROUNDS,
    SETTLE_FRACTIONS,
    TUNE_SEED_OFFSET,
    VARIANTS,
    Cells,
    Config,
)
from .output import num, pm, table
from .stats import paired

#: the goals of the options of the pooling algorithms (reported, never asserted)
GAP_ONE_EXCHANGE = 0.05
AVERAGE_ONE_EXCHANGE = 1.3
GAP_TWO_EXCHANGES = 0.02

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


# ---------------------------------------------------------------------------------------------
# the options of the pooling algorithms: goals, default, tables


def variant_labels(cfg: Config) -> list[str]:
    return [v.label for v in VARIANTS if v.label in cfg.variants]


def rounds_of(label: str) -> int:
    for v in VARIANTS:
        if v.label == label:
            return v.pooling.rounds
    for k, lab in zip(CAUSAL_ROUNDS, CAUSAL_LABELS, strict=True):
        if lab == label:
            return k
    return 1


def family_of(label: str) -> str:
    """Whose messages a configuration sends: ``marginal`` or ``full`` (the paper's algorithm of the same bytes)."""
    for v in VARIANTS:
        if v.label == label:
            return v.algorithm
    return label


def rel_gap(cells: Cells, g: str, b: float, a: str) -> float:
    """Gap at T over the centralized error at T (means over seeds)."""
    return float(cells[(g, b, a)].gap.mean() / cells[(g, b, "centralized")].final.mean())


def ratio(cells: Cells, g: str, b: float, a: str, attr: str) -> float:
    """Error (``final`` at T, or ``average`` over 1..T) over the centralized posterior's."""
    return float(getattr(cells[(g, b, a)], attr).mean() / getattr(cells[(g, b, "centralized")], attr).mean())


def _keys(cfg: Config) -> list[tuple[str, float]]:
    return [(g, b) for g in cfg.graphs for b in cfg.noises]


def _worst(cells: Cells, cfg: Config, a: str, fn) -> tuple[float, str]:
    vals = {(g, b): fn(cells, g, b, a) for g, b in _keys(cfg)}
    (g, b), v = max(vals.items(), key=lambda kv: kv[1])
    return v, f"{g}, b={b:g}"


def goals(cells: Cells, cfg: Config) -> list[dict[str, Any]]:
    """The goals of the pooling options, each ``{"goal", "met", "evidence"}`` (reported, not asserted)."""
    keys = _keys(cfg)
    labels = ["marginal", "full", *variant_labels(cfg)]
    out = []

    def summary(cands: list[str], test) -> tuple[list[str], list[str]]:
        lines, winners = [], []
        for a in cands:
            ok = [k for k in keys if test(a, *k)]
            if len(ok) == len(keys):
                winners.append(a)
            lines.append(f"{a} {len(ok)}/{len(keys)}")
        return winners, lines

    def floor_text(label: str, limit: float, what: str) -> str:
        bad = [f"{g} b={b:g} ({num(100 * rel_gap(cells, g, b, label), 2)}%)" for g, b in keys
               if rel_gap(cells, g, b, label) > limit]
        return (f"The causal floor with {what} ({label}: the best any algorithm can do, whatever it sends) is above "
                f"{num(100 * limit, 2)}% in {len(bad)}/{len(keys)} cells" + (": " + ", ".join(bad) if bad else "")
                + ".")

    one = [a for a in labels if rounds_of(a) == 1]
    ok1, lines1 = summary(one, lambda a, g, b: rel_gap(cells, g, b, a) <= GAP_ONE_EXCHANGE
                          and ratio(cells, g, b, a, "average") <= AVERAGE_ONE_EXCHANGE)
    gap_only = [a for a in one if all(rel_gap(cells, g, b, a) <= GAP_ONE_EXCHANGE for g, b in keys)]
    avg_floor = [f"{g} b={b:g} ({num(ratio(cells, g, b, CAUSAL_LABELS[0], 'average'))}×)" for g, b in keys
                 if ratio(cells, g, b, CAUSAL_LABELS[0], "average") > AVERAGE_ONE_EXCHANGE]
    out.append({
        "goal": f"One exchange per edge per step (the paper's bytes of the same family): gap ≤ "
                f"{num(100 * GAP_ONE_EXCHANGE)}% of the centralized error at T and time-averaged error ≤ "
                f"{AVERAGE_ONE_EXCHANGE}× the centralized posterior's, in every cell.",
        "met": bool(ok1),
        "evidence": "Cells meeting both: " + ", ".join(lines1) + ". Meeting the gap alone in every cell: "
                    + (", ".join(gap_only) or "none") + ". " + floor_text(CAUSAL_LABELS[0], GAP_ONE_EXCHANGE,
                                                                           "one exchange per step")
                    + f" Its time-averaged error is above {AVERAGE_ONE_EXCHANGE}× in {len(avg_floor)} cells"
                    + (": " + ", ".join(avg_floor) if avg_floor else "") + ".",
    })
    two = [a for a in labels if rounds_of(a) <= 2]
    ok2, lines2 = summary(two, lambda a, g, b: rel_gap(cells, g, b, a) <= GAP_TWO_EXCHANGES)
    out.append({
        "goal": f"At most 2× the bytes: gap ≤ {num(100 * GAP_TWO_EXCHANGES)}% in every cell.",
        "met": bool(ok2),
        "evidence": "Cells meeting it: " + ", ".join(lines2) + ". " + floor_text(CAUSAL_LABELS[1], GAP_TWO_EXCHANGES,
                                                                                 "two exchanges per step"),
    })
    dist = [*labels, "gabp"]
    ok3, lines3 = summary(dist, lambda a, g, b: cells[(g, b, a)].nees_class == "honest")
    out.append({
        "goal": "A variant whose NEES is honest (inside its χ² interval) in every cell.",
        "met": bool(ok3),
        "evidence": "Honest cells: " + ", ".join(lines3) + ".",
    })
    out.append({
        "goal": "Nothing diverges: 100,000 steps of every new variant keep the information finite, symmetric and "
                "positive definite.",
        "met": None,
        "evidence": "Checked by the tests (test/test_core_long_run.py), not by this benchmark.",
    })
    return out


def default_decision(cells: Cells, cfg: Config) -> tuple[bool, list[str]]:
    """Does the pooled reading beat the paper's in every cell?  Confirmed when its gap at T is lower
    in every cell, for both families, and its error (at T, time-averaged) is nowhere significantly
    worse (paired t-test over the seeds, p < 0.05)."""
    keys = _keys(cfg)
    lines, confirmed, tested = [], True, False
    for fam, pooled in (("marginal", "marginal pooled"), ("full", "full pooled")):
        if pooled not in cfg.variants:
            continue
        tested = True
        for attr, what in (("gap", "gap at T"), ("final", "error at T"), ("average", "time-averaged error")):
            tests = {k: paired(getattr(cells[(*k, pooled)], attr), getattr(cells[(*k, fam)], attr)) for k in keys}
            lower = [k for k, t in tests.items() if t["rel"] < 0]
            worse = [k for k, t in tests.items() if t["rel"] > 0 and t["p"] < 0.05]
            rel = [t["rel"] for t in tests.values()]
            if (attr == "gap" and len(lower) < len(keys)) or worse:
                confirmed = False
            lines.append(f"- {pooled} vs {fam} (the paper's reading), {what}: lower in {len(lower)}/{len(keys)} cells, "
                         f"significantly higher in {len(worse)}" + (f" ({', '.join(f'{g} b={b:g}' for g, b in worse)})"
                                                                    if worse else "")
                         + f"; paired relative difference {num(100 * min(rel), 2)}% to {num(100 * max(rel), 2)}%.")
    confirmed = confirmed and tested
    verdict = ("**Confirmed in every cell**: the pooled reading is the package's default estimate (`estimate: pooled`)."
               if confirmed else "**Not confirmed in every cell**: the paper's reading stays the default.")
    return confirmed, [verdict, "", *lines]


def _variant_table(cells: Cells, cfg: Config, labels: list[str], text) -> str:
    return table(["graph", "b", *labels], [[g, f"{b:g}", *[text(g, b, a) for a in labels]]
                                           for g in cfg.graphs for b in cfg.noises])


def variants_section(cells: Cells, cfg: Config, goal_list: list[dict[str, Any]],
                     long_run: dict[str, Any]) -> list[str]:
    labels = ["marginal", "full", *variant_labels(cfg), "gabp"]
    with_causal = [*labels, *CAUSAL_LABELS]
    by = {v.label: v for v in VARIANTS}
    lo, hi = next(iter(cells.values())).nees_interval
    parts = [
        "## Accuracy and communication: the options of the pooling algorithms",
        "",
        "Every configuration below ran on the same measurement streams as the table above. `marginal` and `full` are "
        "the paper's algorithms (estimate read after the likelihood update, c = 1, one round); CM is consensus on "
        "measurements: the pooled reading, likelihood scale c = n and the split prior "
        "(`dmsmd_ros/core/algorithms/marginal.py` derives why it is asymptotically efficient). `causal k=K` is not an "
        "algorithm: it is the centralized posterior of only the information that K exchanges per step can have "
        "brought to each agent (`dmsmd_ros/core/causal.py`) — the floor of every algorithm with that communication.",
        "",
        table(["configuration", "algorithm", "estimate", "likelihood scale", "rounds", "split prior", "weights"],
              [[lab, by[lab].algorithm, by[lab].pooling.estimate, str(by[lab].pooling.likelihood_scale),
                str(by[lab].pooling.rounds), str(by[lab].pooling.split_prior).lower(), by[lab].weights]
               for lab in variant_labels(cfg)]),
        "",
        "### Goals (reported, never asserted)",
        "",
    ]
    for gl in goal_list:
        met = "n/a" if gl["met"] is None else ("met" if gl["met"] else "not met")
        parts += [f"- **{met}** — {gl['goal']} {gl['evidence']}", ""]
    parts += ["### The default estimate", "", *default_decision(cells, cfg)[1], ""]
    rows = long_run["rows"]
    parts += [
        f"### Gap against T ({long_run['graph']}, b = {long_run['noise']:g}, {long_run['seeds']} seeds)",
        "",
        "Gap to the centralized mean over the centralized error, at each T of one long run; slope of log(gap / "
        "error) against log T (an asymptotically efficient estimator has gap / error → 0; -1/2 is gap ~ 1/T "
        "against error ~ 1/√T).",
        "",
        table(["configuration", *[f"T={t}" for t in long_run["t"]], "slope"],
              [[lab, *[f"{num(100 * v, 2)}%" for v in r["relative_gap"]], num(r["slope"], 2)]
               for lab, r in rows.items()]),
        "",
        "### Figure: gap against bytes",
        "",
        "![gap against bytes per agent per step, one panel per graph](accuracy_pareto.png)",
        "",
        "### Bytes and messages per agent per step (payload, 8 bytes per float)",
        "",
        table(["graph", *labels], [[g, *[f"{num(cells[(g, cfg.noises[0], a)].bytes)} B / "
                                         f"{num(cells[(g, cfg.noises[0], a)].messages)}" for a in labels]]
                                   for g in cfg.graphs]),
        "",
        "### Gap to the centralized mean at T, % of the centralized error",
        "",
        _variant_table(cells, cfg, with_causal, lambda g, b, a: f"{num(100 * rel_gap(cells, g, b, a), 2)}"),
        "",
        "### Error at T / the centralized posterior's",
        "",
        _variant_table(cells, cfg, with_causal, lambda g, b, a: num(ratio(cells, g, b, a, "final"))),
        "",
        "### Time-averaged error (steps 1..T) / the centralized posterior's",
        "",
        _variant_table(cells, cfg, with_causal, lambda g, b, a: num(ratio(cells, g, b, a, "average"))),
        "",
        f"### NEES at T (H/C/O: inside / below / above [{num(lo)}, {num(hi)}])",
        "",
        _variant_table(cells, cfg, labels,
                       lambda g, b, a: f"{num(cells[(g, b, a)].nees_mean)} {NEES_SHORT[cells[(g, b, a)].nees_class]}"),
        "",
    ]
    return parts


def body(cells: Cells, cfg: Config, best: dict[tuple[str, float], dict[str, Any]],
         verdicts: list[dict[str, Any]], goal_list: list[dict[str, Any]] | None = None,
         long_run: dict[str, Any] | None = None) -> str:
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
        "",
    ]
    if goal_list is not None and long_run is not None:
        parts += variants_section(cells, cfg, goal_list, long_run)
    parts += ["Raw per-seed figures: `accuracy.csv`; everything above plus seed-mean error curves: `accuracy.json`."]
    return "\n".join(parts)
