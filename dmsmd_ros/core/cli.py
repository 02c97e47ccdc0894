"""Command-line pieces shared by ``python -m dmsmd_ros.batch`` and the ROS ``simulate`` driver."""

from __future__ import annotations

import argparse
import math
from dataclasses import replace
from typing import Any

from .algorithms import ALL_NAMES
from .cubature import RULES
from .gvi import HESSIANS, GviOptions
from .scenario import Prior, Scenario, ScenarioError, load_scenario, make_scenario
from .step_size import StepSize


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
    g.add_argument("--model", default="relative", choices=("relative", "range", "bearing", "range_bearing"),
                   help="measurement model of every edge (default relative; the others need --sigma)")
    g.add_argument("--sigma", default=None, metavar="S",
                   help="noise standard deviation of range / bearing measurements; 'SR,SB' for range_bearing")
    g.add_argument("--anchors", default=None, metavar="I,J,...", help="anchor agents (default 0; range needs 3)")
    g.add_argument("--prior-mean", default=None, metavar="MEAN",
                   help="prior mean of the non-anchor positions: auto (from the measurement models, the "
                        "default), zero, centroid (of the anchors), multilateration or X,Y")
    g.add_argument("--mean-degree", type=float, default=6.0, help="target mean degree for --graph geometric")
    g.add_argument("--graph-seed", type=int, default=None, help="seed of the random graph (default: --seed)")
    g.add_argument("--prior-information", type=float, default=None, help="lambda0 of the weak prior")
    g.add_argument(
        "--step-size", default=None, metavar="SPEC",
        help="'constant:A', 'robbins_monro:A,T0,KAPPA' (alpha_t = A/(t+T0)^KAPPA) or 'ramp:A,T0' "
        "(alpha_t = A min(1, (t+1)/T0)); default constant:1",
    )


def add_algorithm_arguments(
    p: argparse.ArgumentParser, *, allow_centralized: bool = True, default: str = "marginal"
) -> None:
    names = ALL_NAMES if allow_centralized else tuple(n for n in ALL_NAMES if n != "centralized")
    p.add_argument("--algorithm", default=default, choices=names, help="estimator (default %(default)s)")
    g = p.add_argument_group("nonlinear measurements (GVI; override the scenario's gvi block)")
    g.add_argument("--gvi-rule", default=None, choices=RULES, help="cubature rule (default spherical_radial)")
    g.add_argument("--gvi-hessian", default=None, choices=HESSIANS, help="gauss_newton (default) or exact_psd")
    g.add_argument("--gvi-iterations", type=int, default=None, help="GVI iterations per step (default 1)")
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
        if kind == "ramp" and len(vals) == 2:
            return StepSize("ramp", vals[0], vals[1])
    except ValueError as exc:
        raise ScenarioError(f"--step-size {spec!r}: {exc}") from None
    raise ScenarioError(f"--step-size {spec!r}: use 'constant:A', 'robbins_monro:A,T0,KAPPA' or 'ramp:A,T0'")


def _gvi_from_args(args: argparse.Namespace, base: GviOptions) -> GviOptions:
    changes = {k: v for k, v in (("rule", getattr(args, "gvi_rule", None)),
                                 ("hessian", getattr(args, "gvi_hessian", None)),
                                 ("iterations", getattr(args, "gvi_iterations", None))) if v is not None}
    try:
        return replace(base, **changes)
    except ValueError as exc:
        raise ScenarioError(f"--gvi-{next(iter(changes))}: {exc}") from None


def _prior_mean(spec: str) -> str | tuple[float, ...]:
    if spec in ("auto", "zero", "centroid", "multilateration"):
        return spec
    try:
        return tuple(float(x) for x in spec.split(","))
    except ValueError:
        raise ScenarioError(f"--prior-mean {spec!r}: use auto, zero, centroid, multilateration or X,Y") from None


def _measurement(args: argparse.Namespace) -> dict[str, Any] | None:
    if args.model == "relative":
        if args.sigma is not None:
            raise ScenarioError("--sigma is for range and bearing measurements; relative positions take --noise")
        return None
    if args.sigma is None:
        raise ScenarioError(f"--model {args.model} needs --sigma")
    try:
        sig = [float(x) for x in str(args.sigma).split(",")]
    except ValueError:
        raise ScenarioError(f"--sigma {args.sigma!r}: numbers expected") from None
    if args.model == "range_bearing":
        if len(sig) != 2:
            raise ScenarioError("--sigma of range_bearing is 'SIGMA_RANGE,SIGMA_BEARING'")
        return {"model": args.model, "sigma_range": sig[0], "sigma_bearing": sig[1]}
    if len(sig) != 1:
        raise ScenarioError(f"--sigma of {args.model} is one number")
    return {"model": args.model, "sigma": sig[0]}


def scenario_from_args(args: argparse.Namespace) -> Scenario:
    if args.scenario:
        sc = load_scenario(args.scenario)
        changes: dict[str, Any] = {}
        if args.step_size:
            changes["step_size"] = parse_step_size(args.step_size)
        if getattr(args, "prior_mean", None):
            changes["prior"] = replace(sc.prior, mean=_prior_mean(args.prior_mean))
        gvi = _gvi_from_args(args, sc.gvi)
        if gvi != sc.gvi:
            changes["gvi"] = gvi
        return sc.with_options(**changes) if changes else sc
    prior = Prior() if args.prior_information is None else Prior(information=args.prior_information)
    if getattr(args, "prior_mean", None):
        prior = replace(prior, mean=_prior_mean(args.prior_mean))
    if not (math.isfinite(args.noise) and args.noise > 0):
        raise ScenarioError(f"--noise must be positive, got {args.noise}")
    graph_seed = args.graph_seed if args.graph_seed is not None else getattr(args, "seed", 0)
    anchors = None
    if getattr(args, "anchors", None):
        try:
            anchors = [int(x) for x in args.anchors.split(",")]
        except ValueError:
            raise ScenarioError(f"--anchors {args.anchors!r}: agent ids expected, e.g. 0,5,9") from None
    return make_scenario(
        args.graph, args.agents, noise=args.noise, seed=graph_seed, mean_degree=args.mean_degree, prior=prior,
        step_size=parse_step_size(args.step_size) if args.step_size else None, anchors=anchors,
        measurement=_measurement(args), gvi=_gvi_from_args(args, GviOptions()),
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
