"""``python -m dmsmd_ros.batch --mapping FILE`` — one mapping configuration, one results file.

Examples::

    python -m dmsmd_ros.batch --mapping scenarios/office7.yaml
    python -m dmsmd_ros.batch --mapping scenarios/office7.yaml --algorithm isolated --steps 20000 --seed 3
    python -m dmsmd_ros.batch --mapping scenarios/office_small.yaml --algorithm full_covariance --steps 5000
    python -m dmsmd_ros.batch --mapping scenarios/office_small.yaml --stream --steps 2000   # what ROS computes
    python -m dmsmd_ros.batch --mapping scenarios/intel7.yaml --data-dir DIR   # a recorded log (docs/real_data.md)

Generates the scenario's data (seeded), runs the algorithm, prints per-robot scores and
writes a self-describing results file (:mod:`dmsmd_ros.mapping.results`).
"""

from __future__ import annotations

import argparse
import sys
from pathlib import Path

import numpy as np

from ..core import cli
from ..core.names import safe_stem
from ..core.scenario import ScenarioError
from . import data as mdata
from . import engine
from .algorithms import ALL_NAMES
from .results import save_mapping_results
from .scenario import DATA_DIR_ENV, LIKELIHOOD_SCALES, load_mapping_scenario

COLUMNS = [
    ("robot", "robot", "d"), ("l1", "L1", ".4f"), ("nll", "NLL", ".4f"), ("accuracy", "accuracy", ".4f"),
    ("auc", "AUC", ".4f"), ("gap_l1", "gap L1", ".4f"), ("edge_l1", "edge L1", ".4f"),
    ("floats_stored", "floats stored", "d"), ("bytes_sent", "bytes/step", "d"),
]


def build_parser() -> argparse.ArgumentParser:
    p = argparse.ArgumentParser(prog="python -m dmsmd_ros.batch", description=__doc__.split("\n\n")[0])
    p.add_argument("--mapping", type=Path, required=True, metavar="FILE", help="mapping scenario YAML file")
    p.add_argument("--data-dir", type=Path, default=None, metavar="DIR",
                   help="directory a relative source.path of the scenario is resolved against (default: "
                        f"${DATA_DIR_ENV}, else the scenario's directory)")
    p.add_argument("--algorithm", default="marginal", choices=ALL_NAMES, help="estimator (default %(default)s)")
    p.add_argument("--steps", type=int, default=None, help="training steps (default: the scenario's)")
    p.add_argument("--seed", type=int, default=None, help="data seed (default: the scenario's)")
    p.add_argument("--batch-size", type=int, default=None, help="points per robot and step")
    p.add_argument("--likelihood-scale", choices=LIKELIHOOD_SCALES, default=None,
                   help="c per weight: holders, robots (n) or one")
    p.add_argument("--xi", default=None, help="probit constant: sqrt_pi_8, authors (0.61) or a number")
    p.add_argument("--eval-every", type=int, default=None, help="steps between scores and kept estimates")
    p.add_argument("--path", choices=("auto", "robots", "vectorized"), default="auto",
                   help="per-robot step functions or the vectorized engine (default auto)")
    p.add_argument("--stream", action="store_true",
                   help="the ROS robots' stream: scans in trajectory order, no subsampling or gap discs "
                        "(dmsmd_ros.mapping.stream; a sync ROS run computes exactly this)")
    p.add_argument("--out", type=Path, default=None,
                   help="results file (default results/<scenario>_<algorithm>_seed<S>.npz)")
    return p


def _options(args: argparse.Namespace) -> dict:
    opts: dict = {}
    if args.batch_size is not None:
        opts["batch_size"] = args.batch_size
    if args.likelihood_scale is not None:
        opts["likelihood_scale"] = args.likelihood_scale
    if args.xi is not None:
        try:
            opts["xi"] = float(args.xi)
        except ValueError:
            opts["xi"] = args.xi
    return opts


def main(argv: list[str] | None = None) -> int:
    args = build_parser().parse_args(argv)
    try:
        sc = load_mapping_scenario(args.mapping, args.data_dir)
        opts = _options(args)
        if opts:
            sc.with_estimation(**opts)  # validated like the file
        if args.seed is not None and not 0 <= args.seed < 2**63:
            raise ScenarioError(f"--seed must be a non-negative integer, got {args.seed}")
    except ScenarioError as exc:
        print(f"error: {exc}", file=sys.stderr)
        return 2
    seed = sc.data.seed if args.seed is None else args.seed
    tag = "_stream" if args.stream else ""
    out = args.out or Path("results") / f"{safe_stem(sc.name)}{tag}_{args.algorithm}_seed{seed}.npz"
    try:
        out.parent.mkdir(parents=True, exist_ok=True)
        with open(out.with_name(out.name + ".probe"), "wb"):
            pass
        out.with_name(out.name + ".probe").unlink()
    except OSError as exc:
        print(f"error: cannot write {out}: {exc.strerror}", file=sys.stderr)
        return 2
    if args.stream:
        from .stream import streamed_data

        data = streamed_data(sc, seed)
    else:
        data = mdata.generate(sc, seed)
    try:
        run = engine.simulate(data, args.algorithm, args.steps, options=opts, path=args.path,
                              eval_every=args.eval_every, keep_estimates=True)
    except ValueError as exc:
        print(f"error: {exc}", file=sys.stderr)
        return 2
    fin = run.final_scores
    rows = [{"robot": k, **{m: fin["verification"][k][m] for m in ("l1", "nll", "accuracy", "auc")},
             "gap_l1": fin["gap"][k]["l1"], "edge_l1": fin["edge"][k]["l1"],
             "floats_stored": int(run.floats_stored[k]), "bytes_sent": int(run.bytes_sent[k])}
            for k in range(len(data.robots))]
    summary = {"algorithm": args.algorithm, "steps": run.steps, "seed": seed, "options": opts, "robots": rows,
               "mean_l1": float(np.nanmean([r["l1"] for r in rows])),
               "mean_nll": float(np.nanmean([r["nll"] for r in rows])),
               "featurize_seconds": run.featurize_seconds, "step_seconds": run.step_seconds}
    save_mapping_results(run, data, out, summary)
    held = sum(len(h) for h in sc.layout.holdings)
    print(f"{sc.name}: {len(data.robots)} robots holding {held:,} weights of a "
          f"{sc.layout.features.n_weights:,}-weight map, {run.steps} steps of B = {run.contexts[0].batch_size}, "
          f"{args.algorithm} ({run.path}), data seed {seed}" + (", the ROS stream" if args.stream else ""))
    print(cli.format_table(rows, COLUMNS))
    print(f"mean L1 {summary['mean_l1']:.4f}, NLL {summary['mean_nll']:.4f}; "
          f"featurization {run.featurize_seconds:.1f} s, steps {run.step_seconds:.1f} s")
    print(f"results: {out}")
    return 0


if __name__ == "__main__":
    sys.exit(main())
