"""Command-line pieces shared by ``python -m dmsmd_ros.batch`` and the ROS ``simulate`` driver."""

from __future__ import annotations

import argparse
import math
import signal
import sys
from collections.abc import Callable
from dataclasses import replace
from typing import Any

from .algorithms import ALL_NAMES
from .cubature import RULES
from .gvi import HESSIANS, GviOptions
from .pooling import COVARIANCES, ESTIMATES, PoolingOptions, PoolingOptionsError
from .pooling import from_mapping as pooling_from_mapping
from .scenario import Prior, Scenario, ScenarioError, load_scenario, make_scenario
from .step_size import StepSize

#: the exit code of an offline tool (batch, report, bench) stopped by SIGINT or SIGTERM: the same as
#: every executable of the package stopped so (``dmsmd_ros.ros.stop.EXIT_STOPPED``, as rclcpp nodes and
#: ``ros2 bag record``); the one line it prints says that its output is not written
EXIT_INTERRUPTED = 0


def run_interruptible(main: Callable[[list[str] | None], int], argv: list[str] | None = None) -> int:
    """An offline tool's ``main``: SIGTERM interrupts it as Ctrl-C does, and either ends it with one
    line instead of a traceback, exit code :data:`EXIT_INTERRUPTED`."""
    if signal.getsignal(signal.SIGTERM) is signal.SIG_DFL:
        signal.signal(signal.SIGTERM, _interrupt)
    try:
        return main(argv)
    except KeyboardInterrupt:
        print("interrupted: stopped by a signal; what was not finished is not written", file=sys.stderr)
        return EXIT_INTERRUPTED


def _interrupt(signum: int, frame: Any) -> None:
    raise KeyboardInterrupt


def add_scenario_arguments(p: argparse.ArgumentParser, *, default_agents: int = 8, default_graph: str = "ring") -> None:
    g = p.add_argument_group("scenario (a YAML file, or built from flags)")
    g.add_argument("--scenario", metavar="FILE", help="scenario YAML file (overrides the graph flags)")
    g.add_argument("--agents", type=int, default=default_agents, help="number of agents (default %(default)s)")
    g.add_argument(
        "--graph", default=default_graph,
        help="line, ring, tree, complete, grid, geometric, circulant:K1,K2,..., or an 8-agent benchmark graph "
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
    g.add_argument("--weights", default=None, choices=("metropolis", "sinkhorn", "fastest"),
                   help="pooling weights (default metropolis; fastest: optimized for the graph, see README)")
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


def add_pooling_arguments(p: argparse.ArgumentParser) -> None:
    """The options of the pooling algorithms (:mod:`.pooling`), overriding a scenario's ``estimation`` block."""
    g = p.add_argument_group("pooling algorithms full and marginal (override the scenario's estimation block)")
    g.add_argument("--estimate", default=None, choices=ESTIMATES,
                   help="read the estimate after pooling (pooled) or after the likelihood (updated, the paper)")
    g.add_argument("--likelihood-scale", default=None, metavar="C",
                   help="likelihoods count C times: 1 (the paper), n (the number of agents) or a number")
    g.add_argument("--rounds", type=int, default=None,
                   help="pooling rounds (messages to each neighbour) per measurement step (default 1)")
    g.add_argument("--split-prior", action=argparse.BooleanOptionalAction, default=None,
                   help="share every prior among its holders so the network holds it C times (consensus on "
                   "measurements)")
    g.add_argument("--momentum", default=None, metavar="BETA",
                   help="heavy-ball pooling: 0 (none), a momentum in [0, 0.99], or auto (from the weights' spectrum)")
    g.add_argument("--covariance", default=None, choices=COVARIANCES,
                   help="belief: the belief's covariance; causal: never below the causal reference's (relative "
                   "positions)")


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


def _pooling_from_args(args: argparse.Namespace, base: PoolingOptions) -> PoolingOptions:
    flags = {"estimate": "--estimate", "likelihood_scale": "--likelihood-scale", "rounds": "--rounds",
             "split_prior": "--split-prior", "momentum": "--momentum", "covariance": "--covariance"}
    out = base
    for key, flag in flags.items():
        value = getattr(args, key, None)
        if value is not None:
            try:
                out = pooling_from_mapping({key: value}, "", out)
            except PoolingOptionsError as exc:
                raise ScenarioError(f"{flag}: {exc}") from None
    return out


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
        pool = _pooling_from_args(args, sc.pooling)
        if pool != sc.pooling:
            changes["pooling"] = pool
        sc = sc.with_options(**changes) if changes else sc
        if getattr(args, "weights", None):
            sc = sc.with_weights(args.weights)
        return sc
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
        weights=getattr(args, "weights", None) or "metropolis", pooling=_pooling_from_args(args, PoolingOptions()),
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
            ("-" if (isinstance(r.get(k), float) and math.isnan(r[k])) else format(r[k], f))
            if r.get(k) is not None else "-"
            for k, _, f in columns
        ])
    widths = [max(len(row[c]) for row in cells) for c in range(len(columns))]
    lines = ["  ".join(cell.rjust(w) for cell, w in zip(row, widths, strict=True)) for row in cells]
    lines.insert(1, "  ".join("-" * w for w in widths))
    return "\n".join(lines)
