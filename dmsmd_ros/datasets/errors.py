"""The error of a data file that cannot be read, and how a command reports it.

A :class:`DataFileError` names the file and, where it applies, the line (numbered from 1);
its text is one line.  A command that reads data prints it with :func:`report` — ``error: <file>,
line <n>: <reason>`` on standard error — and exits with :data:`EXIT_BAD_DATA`, as the package's
commands do for every invalid input.
"""

from __future__ import annotations

import sys
from pathlib import Path
from typing import TextIO

#: exit code of a command stopped by invalid input (a data file, a scenario, an argument)
EXIT_BAD_DATA = 2
#: characters of a reason kept in the message (a hostile file must not flood a terminal)
_MAX_REASON = 300


def _one_line(text: str) -> str:
    flat = " ".join(str(text).split())
    return flat if len(flat) <= _MAX_REASON else flat[:_MAX_REASON - 3] + "..."


class DataFileError(ValueError):
    """A data file (or one of its lines) that cannot be used: ``path``, ``line`` (None: the whole file),
    ``reason``; ``str()`` is one line."""

    def __init__(self, path: str | Path, reason: str, line: int | None = None) -> None:
        self.path = str(path)
        self.line = line
        self.reason = _one_line(reason)
        super().__init__(str(self))

    def __str__(self) -> str:
        where = self.path if self.line is None else f"{self.path}, line {self.line}"
        return f"{where}: {self.reason}"


def show(token: str, width: int = 40) -> str:
    """A token of a bad line as the message quotes it (shortened, printable)."""
    text = token if len(token) <= width else token[:width - 3] + "..."
    return repr(text.encode("ascii", "backslashreplace").decode("ascii"))


def report(exc: BaseException, stream: TextIO | None = None) -> int:
    """Print ``error: <exc>`` as one line and return :data:`EXIT_BAD_DATA` (``return report(exc)`` in a main)."""
    print("error: " + " ".join(str(exc).split()), file=stream or sys.stderr)
    return EXIT_BAD_DATA


__all__ = ["EXIT_BAD_DATA", "DataFileError", "report", "show"]
