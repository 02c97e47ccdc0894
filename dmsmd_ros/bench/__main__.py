"""``python -m dmsmd_ros.bench <subcommand>`` — regenerate one benchmark table/figure under ``benchmarks/``.

Subcommands (``--help`` on each for its options; defaults are the committed runs):

    accuracy        the paper's Fig. 2 extended (8 agents, six graphs, b in {1,2,5,10}, T=500)
    scale           accuracy and honest covariance on 15..200-agent networks (geometric, grids, tree, ring)
    fig1            the paper's Fig. 1 (8-agent ring, 1600 steps)
    communication   floats stored and CDR bytes sent per agent per step, n = 8 .. 1000
    scaling         core wall time per step vs n, memory, DMSMD at n=1000, DSMD in a minute
    mapping         the paper's distributed-mapping example: 7 robots, 1000 features, 100k steps, gap discs
    realdata        real LiDAR: the Intel Research Lab log split among 7 robots; held-out synthetic floors
    nonlinear       ranges and bearings by GVI against the batch MAP; options one at a time; n = 1000 throughput
    held_out        nonlinear localization on layouts drawn by seed from families nobody tuned on (core/layouts)
    ros             steps/s of the single-process ROS driver (8, 50, 200 agents)
    robustness      hostile input: the plausibility bound on genuine traffic, what oversized messages cost
    landmarks       real camera sightings: MR.CLAM Dataset 6's landmarks by five robots, robust likelihoods; outliers
    all             all of the above, one after the other

Example: ``bench communication`` (``bench accuracy --help`` for one subcommand's options).
"""

from __future__ import annotations

import argparse
import importlib
import sys
import time
from pathlib import Path

from . import provenance

#: subcommand -> module (each has ``add_arguments(parser)`` and ``run(ns, out, prov, log) -> [Path]``)
SUBCOMMANDS = {
    "accuracy": "accuracy",
    "scale": "scale",
    "fig1": "fig1",
    "communication": "communication",
    "scaling": "scaling",
    "mapping": "mapping",
    "realdata": "realdata",
    "nonlinear": "nonlinear",
    "held_out": "held_out",
    "ros": "ros_speed",
    "robustness": "robustness",
    "landmarks": "landmarks",
}
DEFAULT_OUT = provenance.REPO / "benchmarks"


def _module(name: str):
    return importlib.import_module(f"{__package__}.{SUBCOMMANDS[name]}")


def build_parser() -> argparse.ArgumentParser:
    p = argparse.ArgumentParser(prog="bench", description=__doc__.split("\n\n")[0],
                                formatter_class=argparse.RawDescriptionHelpFormatter,
                                epilog="\n\n".join(__doc__.split("\n\n")[1:]))
    sub = p.add_subparsers(dest="command", required=True)
    for name in SUBCOMMANDS:
        mod = _module(name)
        sp = sub.add_parser(name, help=(mod.__doc__ or "").strip().splitlines()[0],
                            description=mod.__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
        sp.add_argument("--out", type=Path, default=DEFAULT_OUT, help="output directory (default benchmarks/)")
        sp.add_argument("--quiet", action="store_true", help="no progress lines")
        mod.add_arguments(sp)
    sp = sub.add_parser("all", help="every subcommand with its defaults, one after the other")
    sp.add_argument("--out", type=Path, default=DEFAULT_OUT)
    sp.add_argument("--quiet", action="store_true")
    return p


def _logger(quiet: bool, name: str):
    started = time.monotonic()

    def log(msg: str) -> None:
        if not quiet:
            print(f"[{name} {time.monotonic() - started:7.1f}s] {msg}", file=sys.stderr, flush=True)

    return log


def run_one(name: str, ns: argparse.Namespace, argv: list[str], parent: list[str] | None = None) -> list[Path]:
    prov = provenance.collect(argv)
    if parent is not None:
        prov["command"] += f"  (run by: python -m dmsmd_ros.bench {' '.join(parent)})"
    files = _module(name).run(ns, ns.out, prov, _logger(ns.quiet, name))
    for f in files:
        print(f)
    return files


def main(argv: list[str] | None = None) -> int:
    from ..core.cli import run_interruptible

    return run_interruptible(_main, argv)


def _main(argv: list[str] | None) -> int:
    args = sys.argv[1:] if argv is None else list(argv)
    ns = build_parser().parse_args(args)
    if ns.command != "all":
        run_one(ns.command, ns, args)
        return 0
    refused = []
    for name in SUBCOMMANDS:
        out = ["--out", str(ns.out)] if ns.out != DEFAULT_OUT else []
        sub_args = [name, *out, *(["--quiet"] if ns.quiet else [])]
        try:
            run_one(name, build_parser().parse_args(sub_args), sub_args, parent=args)
        except SystemExit as exc:  # its inputs are not there (realdata without the Intel log): its error line
            if exc.code != 2:      # is printed; the other benchmarks still run
                raise
            refused.append(name)
            print(f"bench all: {name} not run (its error above); going on with the others", file=sys.stderr)
    if refused:
        print(f"bench all: done, except {', '.join(refused)} (exit 2)", file=sys.stderr)
        return 2
    return 0


if __name__ == "__main__":
    sys.exit(main())
