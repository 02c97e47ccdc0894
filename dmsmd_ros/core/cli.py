"""Command-line pieces shared by ``python -m dmsmd_ros.batch`` and the ROS ``simulate`` driver."""

from __future__ import annotations

import argparse
import math
import signal
import sys
from collections.abc import Callable
from typing import Any

from .algorithms import ALL_NAMES
from .scenario import Prior, Scenario, ScenarioError, load_scenario, make_scenario
from .step_size import StepSize

#: the exit code of an offline tool (batch, report, bench) that was interrupted: its output is not
#: (completely) written, so not 0 as for the ROS executables, which a signal stops as they should stop
EXIT_INTERRUPTED = 130


def run_interruptible(main: Callable[[list[str] | None], int], argv: list[str] | None = None) -> int:
    """An offline tool's ``main``: SIGTERM interrupts it as Ctrl-C does, and either ends it with one
    line instead of a traceback, exit code :data:`EXIT_INTERRUPTED`."""
    if signal.getsignal(signal.SIGTERM) is signal.SIG_DFL:
        signal.signal(signal.SIGTERM, _interrupt)
    try:
        return main(argv)
    except KeyboardInterrupt:
        print("interrupted: what was not finished is not written", file=sys.stderr)
        return EXIT_INTERRUPTED


def _interrupt(signum: int, frame: Any) -> None:
    raise KeyboardInterrupt


def add_scenario_arguments(p: argparse.ArgumentParser, *, default_agents: int = 8, default_graph: str = "ring") -> None:
    g = p.add_argument_group("scenario (a YAML file, or built from flags)")
    g.add_argument("--scenario", metavar="FILE", help="scenario YAML file (overrides the graph flags)")
    g.add_argument("--agents", type=int, default=default_agents, help="number of agents (default %(default)s)")
    g.add_argument(
        "--graph", default=default_graph,
        help="line, ring, complete, grid, geometric, circulant:K1,K2,..., or an 8-agent benchmark graph "
        "(line, ring, ring_diameters, circulant_1_2, circulant_1_2_3, complete); default %(default)s",
    )
    g.add_argument("--noise", type=float, default=1.0, help="noise level b: R_ij = b I (default %(default)s)")
    g.add_argument("--mean-degree", type=float, default=6.0, help="target mean degree for --graph geometric")
    g.add_argument("--graph-seed", type=int, default=None, help="seed of the random graph (default: --seed)")
    g.add_argument("--prior-information", type=float, default=None, help="lambda0 of the weak prior")
    g.add_argument(
        "--step-size", default=None, metavar="SPEC",
        help="'constant:A' or 'robbins_monro:A,T0,KAPPA' (alpha_t = A/(t+T0)^KAPPA); default constant:1",
    )


def add_algorithm_arguments(
    p: argparse.ArgumentParser, *, allow_centralized: bool = True, default: str = "marginal"
) -> None:
    names = ALL_NAMES if allow_centralized else tuple(n for n in ALL_NAMES if n != "centralized")
    p.add_argument("--algorithm", default=default, choices=names, help="estimator (default %(default)s)")
    p.add_argument("--damping", type=float, default=None, help="message damping in [0, 1) for gabp")
    p.add_argument("--cbp-alpha", type=float, default=None, help="circular BP alpha in (0, 1] (default 0.8)")


def parse_step_size(spec: str) -> StepSize:
    kind, _, rest = spec.partition(":")
    try:
        vals = [float(x) for x in rest.split(",") if x]
    except ValueError:
        raise ScenarioError(f"--step-size {spec!r}: numbers expected after the colon") from None
    try:
        if kind == "constant" and len(vals) <= 1:
            return StepSize("constant", *(vals or [1.0]))
        if kind == "robbins_monro" and len(vals) == 3:
            return StepSize("robbins_monro", vals[0], vals[1], vals[2])
    except ValueError as exc:
        raise ScenarioError(f"--step-size {spec!r}: {exc}") from None
    raise ScenarioError(f"--step-size {spec!r}: use 'constant:A' or 'robbins_monro:A,T0,KAPPA'")


def scenario_from_args(args: argparse.Namespace) -> Scenario:
    if args.scenario:
        sc = load_scenario(args.scenario)
        if args.step_size:
            sc = sc.with_step_size(parse_step_size(args.step_size))
        return sc
    prior = Prior() if args.prior_information is None else Prior(information=args.prior_information)
    if not (math.isfinite(args.noise) and args.noise > 0):
        raise ScenarioError(f"--noise must be positive, got {args.noise}")
    graph_seed = args.graph_seed if args.graph_seed is not None else getattr(args, "seed", 0)
    return make_scenario(
        args.graph, args.agents, noise=args.noise, seed=graph_seed, mean_degree=args.mean_degree, prior=prior,
        step_size=parse_step_size(args.step_size) if args.step_size else None,
    )


def algorithm_options(args: argparse.Namespace) -> dict[str, Any]:
    opts: dict[str, Any] = {}
    if getattr(args, "damping", None) is not None:
        opts["damping"] = args.damping
    if getattr(args, "cbp_alpha", None) is not None:
        opts["cbp_alpha"] = args.cbp_alpha
    return opts


def format_table(rows: list[dict[str, Any]], columns: list[tuple[str, str, str]]) -> str:
    """A plain-text table; ``columns`` are (key, header, format)."""
    cells = [[h for _, h, _ in columns]]
    for r in rows:
        cells.append([
            ("-" if (isinstance(r.get(k), float) and math.isnan(r[k])) else format(r[k], f)) if k in r else "-"
            for k, _, f in columns
        ])
    widths = [max(len(row[c]) for row in cells) for c in range(len(columns))]
    lines = ["  ".join(cell.rjust(w) for cell, w in zip(row, widths, strict=True)) for row in cells]
    lines.insert(1, "  ".join("-" * w for w in widths))
    return "\n".join(lines)
