"""Where a benchmark result comes from: command, git revision, machine, versions, date.

:func:`collect` is called once per subcommand; its dict goes into every JSON file,
as comment lines into every CSV, as a header into every markdown file and as a
footer (plus PNG metadata) into every figure.
"""

from __future__ import annotations

import hashlib
import os
import platform
import subprocess
import sys
from datetime import UTC, datetime
from importlib import metadata
from pathlib import Path
from typing import Any

REPO = Path(__file__).resolve().parents[2]
_DISTRIBUTIONS = ("numpy", "scipy", "networkx", "matplotlib", "ros-jazzy-rclpy", "rclpy")


def _git(*args: str) -> str:
    try:
        out = subprocess.run(["git", *args], cwd=REPO, capture_output=True, text=True, timeout=20, check=True)
    except (OSError, subprocess.SubprocessError):
        return ""
    return out.stdout.rstrip()  # keep leading blanks: they are part of `status --porcelain`


def _cpu_model() -> str:
    try:
        for line in Path("/proc/cpuinfo").read_text().splitlines():
            if line.startswith("model name"):
                return line.split(":", 1)[1].strip()
    except OSError:
        pass
    return platform.processor() or "unknown"


def _mem_total_gb() -> float:
    try:
        for line in Path("/proc/meminfo").read_text().splitlines():
            if line.startswith("MemTotal:"):
                return round(int(line.split()[1]) / 2**20, 1)
    except OSError:
        pass
    return float("nan")


def _version(dist: str) -> str | None:
    try:
        return metadata.version(dist)
    except metadata.PackageNotFoundError:
        return None


def source_digest() -> str:
    """sha256 (first 16 hex digits) of every ``dmsmd_ros/**/*.py`` as it is on disk now."""
    h = hashlib.sha256()
    for p in sorted((REPO / "dmsmd_ros").rglob("*.py")):
        h.update(str(p.relative_to(REPO)).encode())
        h.update(p.read_bytes())
    return h.hexdigest()[:16]


def load_average() -> list[float]:
    try:
        return [round(x, 2) for x in os.getloadavg()]
    except OSError:
        return []


def collect(argv: list[str] | None = None) -> dict[str, Any]:
    """Provenance of the run that is starting now."""
    args = sys.argv[1:] if argv is None else argv
    dirty = [ln for ln in _git("status", "--porcelain").splitlines() if ln.strip()]
    versions = {"python": platform.python_version()}
    versions.update({d: v for d in _DISTRIBUTIONS if (v := _version(d)) is not None})
    return {
        "command": "python -m dmsmd_ros.bench " + " ".join(args),
        "git_revision": _git("rev-parse", "HEAD").strip() or "unknown",
        "uncommitted_changes": dirty,
        "source_digest": source_digest(),
        "machine": {
            "cores": os.cpu_count(),
            "cpu": _cpu_model(),
            "memory_gb": _mem_total_gb(),
            "platform": platform.platform(),
            "load_average_at_start": load_average(),
        },
        "blas_threads_env": {k: os.environ[k] for k in ("OMP_NUM_THREADS", "OPENBLAS_NUM_THREADS", "MKL_NUM_THREADS")
                             if k in os.environ},
        "versions": versions,
        "date": datetime.now(UTC).strftime("%Y-%m-%dT%H:%M:%SZ"),
    }


def finish(prov: dict[str, Any], wall_seconds: float) -> dict[str, Any]:
    """Add what is known only at the end: load average and the run's wall time."""
    out = dict(prov)
    out["machine"] = dict(prov["machine"], load_average_at_end=load_average())
    out["wall_seconds"] = round(wall_seconds, 1)
    return out


def markdown_header(title: str, prov: dict[str, Any]) -> str:
    m, v = prov["machine"], prov["versions"]
    dirty = prov["uncommitted_changes"]
    changes = "none" if not dirty else f"{len(dirty)} path(s): " + ", ".join(f"`{d[3:]}`" for d in dirty[:12])
    if len(dirty) > 12:
        changes += ", …"
    lines = [
        f"# {title}",
        "",
        f"- command: `{prov['command']}`",
        f"- git revision: `{prov['git_revision']}`; uncommitted changes: {changes}; "
        f"source digest `{prov['source_digest']}`",
        f"- machine: {m['cores']} cores, {m['cpu']}, {m['memory_gb']} GB; load average at start "
        f"{m.get('load_average_at_start')}, at end {m.get('load_average_at_end')}",
        "- versions: " + ", ".join(f"{k} {val}" for k, val in v.items()),
        f"- date: {prov['date']}; wall time {prov.get('wall_seconds', '?')} s",
        "",
    ]
    return "\n".join(lines)


def one_line(prov: dict[str, Any]) -> str:
    """A figure footer."""
    rev = prov["git_revision"][:10] + ("+dirty" if prov["uncommitted_changes"] else "")
    return (f"{prov['command']}  |  git {rev}  |  {prov['machine']['cores']} cores {prov['machine']['cpu']}  |  "
            f"numpy {prov['versions'].get('numpy')}  |  {prov['date']}")
