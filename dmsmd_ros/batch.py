"""``python -m dmsmd_ros.batch`` — run the ROS-free batch simulator and write a results file.

Examples::

    python -m dmsmd_ros.batch --agents 12 --graph geometric --noise 2 --steps 200 --algorithm marginal --seed 7
    python -m dmsmd_ros.batch --scenario ring.yaml --steps 500 --algorithm gabp --out results/ring_gabp.npz
    python -m dmsmd_ros.batch --scenario scenarios/uwb20.yaml --steps 500 --algorithm marginal --seed 1
    python -m dmsmd_ros.batch --mapping scenarios/office7.yaml     # the mapping example (its own options)

The results file format is described in docs/formats.md and docs/mapping.md ("Results files").
"""

from __future__ import annotations

import argparse
import sys
from pathlib import Path

import numpy as np

from .core import cli, fold_test, rigidity
from .core.metrics import own_estimates, summarize
from .core.names import safe_stem
from .core.results import save_results
from .core.scenario import ScenarioError
from .core.simulation import simulate

COLUMNS = [
    ("algorithm", "algorithm", "s"),
    ("final_error", "error[T]", ".4f"),
    ("final_gap", "gap to central", ".2e"),
    ("final_gap_exact", "gap to exact", ".2e"),
    ("consensus_gap_mean", "consensus gap", ".2e"),
    ("mean_nees", "NEES", ".2f"),
    ("error_ratio_to_map", "error/MAP error", ".2f"),
    ("floats_stored_per_agent", "floats stored/agent", ".0f"),
    ("bytes_sent_per_agent_step", "bytes/agent/step", ".0f"),
    ("agent_steps_per_second", "agent-steps/s", ".0f"),
]


def build_parser() -> argparse.ArgumentParser:
    p = argparse.ArgumentParser(prog="python -m dmsmd_ros.batch", description=__doc__.split("\n\n")[0],
                                formatter_class=argparse.RawDescriptionHelpFormatter,
                                epilog="examples:\n" + __doc__.split("Examples::\n\n")[1].split("\n\n")[0])
    cli.add_scenario_arguments(p, default_agents=12, default_graph="geometric")
    cli.add_algorithm_arguments(p)
    cli.add_pooling_arguments(p)
    p.add_argument("--steps", type=int, default=200, help="number of steps (default %(default)s)")
    p.add_argument("--seed", type=int, default=0, help="measurement (and graph) seed (default %(default)s)")
    p.add_argument("--record", choices=("full", "own"), default="full",
                   help="full: every agent's mean and information per step; own: own-position only")
    p.add_argument("--path", choices=("auto", "agents", "vectorized"), default="auto",
                   help="per-agent step functions or the vectorized engine (default auto)")
    p.add_argument("--out", type=Path, default=None,
                   help="results file (default results/<scenario>_<algorithm>_seed<S>.npz)")
    p.add_argument("--mapping", metavar="FILE",
                   help="run a mapping scenario instead (options: python -m dmsmd_ros.batch --mapping FILE --help)")
    return p


def main(argv: list[str] | None = None) -> int:
    return cli.run_interruptible(_main, argv)


def _main(argv: list[str] | None) -> int:
    argv = sys.argv[1:] if argv is None else list(argv)
    if any(a == "--mapping" or a.startswith("--mapping=") for a in argv):
        from .mapping.batch import main as mapping_main

        return mapping_main(argv)
    args = build_parser().parse_args(argv)
    if args.steps < 0:
        print("error: --steps must be non-negative", file=sys.stderr)
        return 2
    try:
        scenario = cli.scenario_from_args(args)
    except ScenarioError as exc:
        print(f"error: {exc}", file=sys.stderr)
        return 2
    out = args.out or Path("results") / f"{safe_stem(scenario.name)}_{args.algorithm}_seed{args.seed}.npz"
    try:
        out.parent.mkdir(parents=True, exist_ok=True)
        with open(out.with_name(out.name + ".probe"), "wb"):
            pass
        out.with_name(out.name + ".probe").unlink()
    except OSError as exc:
        print(f"error: cannot write {out}: {exc.strerror}", file=sys.stderr)
        return 2
    opts = cli.algorithm_options(args)
    path = "agents" if opts and args.path == "auto" else args.path
    try:
        result = simulate(scenario, args.algorithm, args.steps, args.seed, options=opts, record=args.record, path=path)
        central = result if args.algorithm == "centralized" else simulate(
            scenario, "centralized", args.steps, args.seed, record=args.record, measurements=result.measurements
        )
    except ValueError as exc:
        print(f"error: {exc}", file=sys.stderr)
        return 2
    exact = None
    if scenario.linear:  # the exact posterior (alpha_t = 1): the centralized run is the SMD iterate otherwise
        from .core.algorithms.centralized import exact_posterior
        from .core.gaussian import mean

        exact = mean(exact_posterior(scenario, result.measurements))
    summary = summarize(result, central, exact).as_dict()
    warnings = rigidity.check(scenario).warnings(scenario) if not scenario.linear else []
    undecided = result.start.warning() if result.start is not None else None  # the start's rivals
    if undecided:
        warnings.append(undecided)
        summary["start_rival_agents"] = np.flatnonzero(result.start.rival).tolist()
    if not scenario.linear:
        from .core.map_estimate import batch_map

        best = batch_map(scenario, result.measurements)
        summary["map_error"] = float(np.linalg.norm(best.positions - scenario.positions, axis=1).mean())
        summary["error_ratio_to_map"] = summary["final_error"] / summary["map_error"]
        runs = [("", result, args.algorithm)]
        if central is not result:
            runs.append(("central_", central, "centralized GVI (the reference)"))
        for key, res, who in runs:  # does each estimate fit its own measurements (core/fold_test.py)
            mu, cov = own_estimates(res)
            test = fold_test.own_estimate_test(res.scenario, res.measurements, mu[-1], cov[-1])
            summary[f"{key}flagged_agents"] = list(test.flagged)
            fit = fold_test.network_fit(res.scenario, res.measurements, mu[-1])
            summary[f"{key}network_fit_p"] = fit.p_value
            warnings += [w for w in (test.warning(who), fit.warning(who)) if w]
    save_results(result, out, summary)
    options = f", {scenario.pooling.label()}" if args.algorithm in ("full", "marginal") else ""
    print(f"{scenario.name}: {scenario.n} agents, {len(scenario.edges)} edges, {args.steps} steps, seed {args.seed}"
          f"{options}")
    for w in warnings:
        print(f"warning: {w}", file=sys.stderr)
    print(cli.format_table([summary], COLUMNS))
    print(f"results: {out}")
    return 0


if __name__ == "__main__":
    sys.exit(main())
