"""What every text-log reader of this package shares: the error that names a file and a line,
opening a file that may be gzipped, and the command-line convention (one error line, exit code 2).

A reader raises :class:`DatasetError` at the first line it cannot accept; nothing half-read is
returned.  :func:`run_cli` prints the error as one line ``<file>:<line>: <reason>`` on stderr and
exits with status 2 (the status of a usage error), so scripts can tell bad input from a crash.
"""

from __future__ import annotations

import gzip
import io
import sys
import zlib
from collections.abc import Callable, Iterator, Sequence
from pathlib import Path
from typing import IO

from ..core import limits

#: the exit status of a rejected input
EXIT_BAD_INPUT = 2
_GZIP_MAGIC = b"\x1f\x8b"


class DatasetError(ValueError):
    """A dataset file that cannot be read: ``path`` and (1-based) ``line`` say where (``line`` is 0
    when the fault is the file as a whole: missing, unreadable, truncated)."""

    def __init__(self, path: str | Path, line: int, reason: str) -> None:
        self.path, self.line, self.reason = str(path), int(line), reason
        super().__init__(f"{self.path}:{self.line}: {reason}" if line else f"{self.path}: {reason}")


def open_text(path: str | Path) -> IO[str]:
    """``path`` as text, gunzipped when it starts with the gzip magic bytes (whatever its name)."""
    p = Path(path)
    try:
        raw = p.open("rb")
    except OSError as exc:
        raise DatasetError(p, 0, f"cannot open: {exc.strerror or exc}") from None
    if raw.read(2) == _GZIP_MAGIC:
        raw.seek(0)
        return io.TextIOWrapper(gzip.GzipFile(fileobj=raw), encoding="ascii", errors="strict")
    raw.seek(0)
    return io.TextIOWrapper(raw, encoding="ascii", errors="strict")


def numeric_rows(path: str | Path, columns: int) -> Iterator[tuple[int, list[str]]]:
    """``(line number, fields)`` of every data line of a whitespace-separated file (``#`` starts a
    comment, blank lines are skipped), with exactly ``columns`` fields; at most
    :data:`~dmsmd_ros.core.limits.MAX_LOG_LINES` lines.  A truncated or corrupt gzip stream, a line
    that is not ASCII or has another number of fields raises :class:`DatasetError`."""
    number = 0
    try:
        with open_text(path) as fh:
            for number, line in enumerate(fh, start=1):
                if number > limits.MAX_LOG_LINES:
                    raise DatasetError(path, number, f"more than {limits.MAX_LOG_LINES:,} lines")
                text = line.split("#", 1)[0].strip()
                if not text:
                    continue
                fields = text.split()
                if len(fields) != columns:
                    raise DatasetError(path, number, f"{len(fields)} fields, expected {columns}")
                yield number, fields
    except (EOFError, OSError, zlib.error) as exc:  # gzip: truncated stream, bad CRC
        raise DatasetError(path, number + 1, f"unreadable ({type(exc).__name__}: {exc})") from None
    except UnicodeDecodeError:
        raise DatasetError(path, number + 1, "not ASCII text") from None


def run_cli(main: Callable[[Sequence[str]], int], argv: Sequence[str] | None = None) -> int:
    """``main(argv)`` with the convention of every dataset command: a :class:`DatasetError` becomes
    one line on stderr and exit status :data:`EXIT_BAD_INPUT`."""
    try:
        return main(list(sys.argv[1:] if argv is None else argv))
    except DatasetError as exc:
        print(f"error: {exc}", file=sys.stderr)
        return EXIT_BAD_INPUT
