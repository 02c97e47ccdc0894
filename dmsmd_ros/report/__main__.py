"""The ``report`` executable: ``report RUN.mcap [--out DIR]`` (also ``ros2 run dmsmd_ros report``).

Exit codes: 0 report written; 1 report written from an incomplete recording (killed run or
full disk: everything up to the last complete chunk); 2 nothing written (not an MCAP file,
not a dmsmd recording, unreadable, bad arguments).
"""

from __future__ import annotations

import argparse
import sys
from collections.abc import Callable
from pathlib import Path
from typing import Any

from .recording import ReportError, read_recording


def build_parser() -> argparse.ArgumentParser:
    p = argparse.ArgumentParser(
        prog="report", description="Plots and a summary from a dmsmd MCAP recording.",
        formatter_class=argparse.RawDescriptionHelpFormatter,
        epilog="exit status: 0 report written; 1 written from an incomplete recording; 2 nothing written\n\n"
        "example:\n  ros2 run dmsmd_ros report runs/ring.mcap --out runs/ring_report")
    p.add_argument("recording", type=Path, help="the .mcap file (or a rosbag2 bag directory holding one)")
    p.add_argument("--out", type=Path, default=None, help="output directory (default: <RUN>_report next to it)")
    p.add_argument("--quiet", action="store_true", help="print only problems")
    return p


def default_out(path: Path) -> Path:
    base = path.parent / path.name if path.is_dir() else path.with_suffix("")
    return base.parent / f"{base.name}_report"


def main(args: list[str] | None = None) -> int:
    from ..core.cli import run_interruptible

    return run_interruptible(_main, args)


def _main(args: list[str] | None) -> int:
    ns = build_parser().parse_args(args)
    from .landmarks import is_landmarks
    from .mapping import is_mapping

    if is_landmarks(ns.recording):
        return _landmark_report(ns)
    if is_mapping(ns.recording):
        return _mapping_report(ns)
    try:
        rec = read_recording(ns.recording)
    except ReportError as exc:
        print(f"error: {exc}", file=sys.stderr)
        return 2
    from . import analysis, plots, summary

    out = ns.out if ns.out is not None else default_out(ns.recording)
    try:
        out.mkdir(parents=True, exist_ok=True)
    except OSError as exc:
        print(f"error: cannot create {out}: {exc.strerror}", file=sys.stderr)
        return 2
    ser = analysis.analyse(rec)
    values = analysis.summary_values(rec, ser)
    title = rec.scenario.name if rec.scenario is not None else rec.namespace
    try:
        figures = plots.all_figures(ser, out, f"{title} ({rec.algorithm})")
        written = summary.write(out, values, figures)
    except OSError as exc:
        print(f"error: cannot write the report to {out}: {exc.strerror}", file=sys.stderr)
        return 2
    for key in ("fold_warning", "network_fit_warning"):
        if values.get(key):
            print(f"warning: {values[key]}", file=sys.stderr)
    if not rec.complete:
        print(f"warning: {rec.path} is incomplete: {rec.problem or 'it has no footer'}; the report covers the "
              f"{rec.messages} messages before that point", file=sys.stderr)
    if not ns.quiet:
        print(f"report of {rec.path} ({rec.messages} messages, step {ser.last_step}) in {out}/:")
        for f in [*figures, *written]:
            print(f"  {f.name}")
    return 0 if rec.complete else 1


def _mapping_report(ns: argparse.Namespace) -> int:
    """The report of a mapping recording (:mod:`.mapping`)."""
    from . import mapping

    return _kind_report(ns, "mapping", mapping.read_mapping, mapping.write)


def _landmark_report(ns: argparse.Namespace) -> int:
    """The report of a landmark robots' recording (:mod:`.landmarks`)."""
    from . import landmarks

    return _kind_report(ns, "landmark", landmarks.read_landmarks, landmarks.write)


def _kind_report(ns: argparse.Namespace, kind: str, read: Callable[[Path], Any],
                 write: Callable[[Any, Path], list[Path]]) -> int:
    """Read a recording of one kind, write its report; exit 0 (complete), 1 (incomplete) or 2 (error)."""
    try:
        rec = read(ns.recording)
    except ReportError as exc:
        print(f"error: {exc}", file=sys.stderr)
        return 2
    out = ns.out if ns.out is not None else default_out(ns.recording)
    try:
        out.mkdir(parents=True, exist_ok=True)
        written = write(rec, out)
    except OSError as exc:
        print(f"error: cannot write the report to {out}: {exc.strerror}", file=sys.stderr)
        return 2
    if not rec.complete:
        print(f"warning: {rec.path} is incomplete: {rec.problem or 'it has no footer'}", file=sys.stderr)
    if not ns.quiet:
        print(f"{kind} report of {rec.path} ({rec.messages} messages) in {out}/:")
        for f in written:
            print(f"  {f.name}")
    return 0 if rec.complete else 1


if __name__ == "__main__":
    sys.exit(main())
