"""Writing results: JSON, CSV (with ``#`` provenance lines) and markdown, each with its provenance."""

from __future__ import annotations

import csv
import json
import math
from collections.abc import Iterable, Mapping, Sequence
from pathlib import Path
from typing import Any

import numpy as np

from . import provenance


def _plain(x: Any) -> Any:
    if isinstance(x, Mapping):
        return {str(k): _plain(v) for k, v in x.items()}
    if isinstance(x, (list, tuple)):
        return [_plain(v) for v in x]
    if isinstance(x, np.ndarray):
        return _plain(x.tolist())
    if isinstance(x, np.generic):
        return _plain(x.item())
    if isinstance(x, float) and not math.isfinite(x):
        return None  # JSON has no NaN / inf
    return x


def write_json(path: Path, prov: Mapping[str, Any], data: Mapping[str, Any]) -> Path:
    path.parent.mkdir(parents=True, exist_ok=True)
    path.write_text(json.dumps(_plain({"provenance": prov, **data}), indent=1) + "\n")
    return path


def write_csv(path: Path, prov: Mapping[str, Any], rows: Sequence[Mapping[str, Any]], columns: Sequence[str]) -> Path:
    """CSV with the provenance as leading ``# key: value`` lines (``pandas.read_csv(comment='#')``)."""
    path.parent.mkdir(parents=True, exist_ok=True)
    with path.open("w", newline="") as fh:
        for key in ("command", "git_revision", "source_digest", "date"):
            fh.write(f"# {key}: {prov[key]}\n")
        fh.write(f"# uncommitted_changes: {len(prov['uncommitted_changes'])} path(s)\n")
        fh.write(f"# machine: {json.dumps(_plain(prov['machine']))}\n")
        fh.write(f"# versions: {json.dumps(prov['versions'])}\n")
        w = csv.DictWriter(fh, fieldnames=list(columns), extrasaction="ignore")
        w.writeheader()
        for r in rows:
            w.writerow({k: _cell(r.get(k)) for k in columns})
    return path


def _cell(v: Any) -> Any:
    if isinstance(v, float):
        return "" if not math.isfinite(v) else repr(v)
    if isinstance(v, np.generic):
        return _cell(v.item())
    return v


def write_markdown(path: Path, title: str, prov: Mapping[str, Any], body: str) -> Path:
    path.parent.mkdir(parents=True, exist_ok=True)
    path.write_text(provenance.markdown_header(title, dict(prov)) + "\n" + body.rstrip() + "\n")
    return path


def table(header: Sequence[str], rows: Iterable[Sequence[Any]]) -> str:
    """A GitHub markdown table; cells are formatted already (strings) or formatted with :func:`num`."""
    lines = ["| " + " | ".join(header) + " |", "|" + "|".join("---" for _ in header) + "|"]
    for r in rows:
        lines.append("| " + " | ".join(c if isinstance(c, str) else num(c) for c in r) + " |")
    return "\n".join(lines)


def num(x: Any, digits: int = 3) -> str:
    """Compact number: 3 significant digits, scientific when tiny or huge, '—' for missing."""
    if x is None:
        return "—"
    if isinstance(x, (int, np.integer)) and not isinstance(x, bool):
        return f"{int(x):,}"
    x = float(x)
    if not math.isfinite(x):
        return "—"
    if x == 0:
        return "0"
    a = abs(x)
    if a < 1e-3 or a >= 1e6:
        return f"{x:.{digits - 1}e}"
    return f"{x:.{digits}g}" if a < 10 ** digits else f"{x:,.0f}"


def pm(mean: float, std: float, digits: int = 3) -> str:
    return f"{num(mean, digits)} ± {num(std, 2)}"
