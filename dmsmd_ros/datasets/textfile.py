"""Text data files, gzip-compressed or plain, read line by line within the documented limits.

:func:`lines` yields ``(number, text)`` for every line of a file (numbered from 1, the line end
removed).  A file that starts with the gzip magic bytes is decompressed as it is read, so a
truncated or corrupt stream stops at the line where it breaks.  Every failure — a missing or
unreadable file, a broken gzip stream, bytes that are not UTF-8, a line longer than
:data:`~dmsmd_ros.core.limits.MAX_DATA_LINE_CHARS`, more than
:data:`~dmsmd_ros.core.limits.MAX_DATA_FILE_BYTES` of text — raises a
:class:`~.errors.DataFileError` naming the file and the line.  :func:`numbers` parses the
whitespace-separated values of a line as finite floats, :func:`sha256` fingerprints a file.
"""

from __future__ import annotations

import gzip
import hashlib
import zlib
from collections.abc import Iterator, Sequence
from pathlib import Path

import numpy as np

from ..core import limits
from .errors import DataFileError, show

GZIP_MAGIC = b"\x1f\x8b"


def is_gzip(path: str | Path) -> bool:
    """Whether the file starts with the gzip magic bytes (whatever its name)."""
    try:
        with open(path, "rb") as fh:
            return fh.read(2) == GZIP_MAGIC
    except OSError as exc:
        raise DataFileError(path, exc.strerror or str(exc)) from None


def lines(path: str | Path) -> Iterator[tuple[int, str]]:
    """``(number, text)`` of every line of a gzip or plain text file (module docstring)."""
    compressed = is_gzip(path)
    number = 0
    total = 0
    try:
        raw = open(path, "rb")
    except OSError as exc:
        raise DataFileError(path, exc.strerror or str(exc)) from None
    with raw:
        fh = gzip.GzipFile(fileobj=raw, mode="rb") if compressed else raw
        while True:
            number += 1
            try:
                data = fh.readline(limits.MAX_DATA_LINE_CHARS + 2)
            except (EOFError, OSError, zlib.error) as exc:  # gzip.BadGzipFile is an OSError
                what = "truncated" if isinstance(exc, EOFError) else "corrupt"
                raise DataFileError(path, f"{what} gzip stream: {exc}", number) from None
            if not data:
                return
            total += len(data)
            if total > limits.MAX_DATA_FILE_BYTES:
                raise DataFileError(path, f"more than {limits.MAX_DATA_FILE_BYTES:,} bytes of text", number)
            text = data.rstrip(b"\r\n")
            if len(text) > limits.MAX_DATA_LINE_CHARS:
                raise DataFileError(path, f"line longer than {limits.MAX_DATA_LINE_CHARS:,} characters", number)
            try:
                yield number, text.decode("utf-8")
            except UnicodeDecodeError:
                raise DataFileError(path, "not UTF-8 text", number) from None


def numbers(tokens: Sequence[str], path: str | Path, line: int, what: str, first: int = 1) -> np.ndarray:
    """The tokens as finite float64 values; the first non-number or non-finite one (counted from
    ``first`` in the message, as a field of ``what``) raises a :class:`DataFileError`."""
    try:
        out = np.array(tokens, dtype=float).reshape(len(tokens))
    except ValueError:
        for k, tok in enumerate(tokens):
            try:
                float(tok)
            except ValueError:
                raise DataFileError(path, f"{what}: field {k + first} {show(tok)} is not a number", line) from None
        raise DataFileError(path, f"{what}: a field is not a number", line) from None  # pragma: no cover
    bad = np.flatnonzero(~np.isfinite(out))
    if len(bad):
        k = int(bad[0])
        raise DataFileError(path, f"{what}: field {k + first} is {show(tokens[k])}, not a finite number", line)
    return out


def sha256(path: str | Path) -> str:
    """Hex SHA-256 of the file's bytes (as stored: of the compressed stream for a gzip file)."""
    h = hashlib.sha256()
    try:
        with open(path, "rb") as fh:
            for chunk in iter(lambda: fh.read(1 << 20), b""):
                h.update(chunk)
    except OSError as exc:
        raise DataFileError(path, exc.strerror or str(exc)) from None
    return h.hexdigest()


__all__ = ["GZIP_MAGIC", "is_gzip", "lines", "numbers", "sha256"]
