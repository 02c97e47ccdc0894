"""Where a recording goes: one ``.mcap`` file, or a rosbag2 bag directory holding one, checked before a run.

:func:`resolve_output` creates missing directories, checks that the file can be written (not locked by
another recording, enough free space) and refuses a bag directory that is not empty; every refusal is a
:class:`RecorderError` that says why.
"""

from __future__ import annotations

import fcntl
import os
import shutil
import time
from dataclasses import dataclass
from pathlib import Path

from .mcap_file import describe_os_error

MIN_FREE_BYTES = 64 << 10


class RecorderError(ValueError):
    """The recording cannot start (unwritable path, bad parameter, missing library); the message says why.

    A ValueError, so the driver reports it like any other bad argument (one line, exit code 2)."""


@dataclass(frozen=True)
class Output:
    mcap: Path  # the MCAP file
    bag_dir: Path | None  # the rosbag2 bag directory holding it, if any

    def __str__(self) -> str:
        return f"{self.bag_dir}/ (rosbag2 bag)" if self.bag_dir else str(self.mcap)


def default_output() -> str:
    return time.strftime("dmsmd_%Y%m%d_%H%M%S.mcap", time.gmtime())


def _make_dir(d: Path) -> None:
    try:
        d.mkdir(parents=True, exist_ok=True)
    except FileExistsError:
        raise RecorderError(f"cannot create directory {str(d)!r}: a file of that name is in the way") from None
    except OSError as exc:
        raise RecorderError(f"cannot create directory {str(d)!r}: {describe_os_error(exc)}") from None


def _probe(f: Path) -> None:
    """Open ``f`` for writing without truncating it; remove it again if it did not exist."""
    existed = f.exists()
    if f.is_dir():
        raise RecorderError(f"cannot write {str(f)!r}: it is a directory")
    try:
        with open(f, "ab") as handle:
            try:
                fcntl.flock(handle, fcntl.LOCK_EX | fcntl.LOCK_NB)
            except BlockingIOError:
                raise RecorderError(f"{str(f)!r} is being written by another recording") from None
    except OSError as exc:
        raise RecorderError(f"cannot write {str(f)!r}: {describe_os_error(exc)}") from None
    if not existed:
        try:
            f.unlink()
        except OSError:
            pass
    try:
        free = shutil.disk_usage(f.parent).free
    except OSError:
        return
    if free < MIN_FREE_BYTES:
        raise RecorderError(f"cannot record to {str(f)!r}: only {free} bytes free on its file system")


def resolve_output(path: str | os.PathLike[str]) -> Output:
    """Check that the recording can be written (before a run starts); create missing directories.

    ``*.mcap`` is a single file (an existing one is overwritten); any other path is a rosbag2
    bag directory, which must not exist yet or be empty (rosbag2 does not overwrite bags).
    """
    p = Path(os.fspath(path)).expanduser()
    if not str(p) or str(p) in (".", "/"):
        raise RecorderError(f"not a recording path: {str(path)!r}")
    if p.suffix == ".mcap":
        _make_dir(p.parent)
        _probe(p)
        return Output(p, None)
    if p.exists() and (not p.is_dir() or any(p.iterdir())):
        raise RecorderError(f"bag directory {str(p)!r} already exists and is not empty; choose a new name "
                            "(or a name ending in .mcap for a single file)")
    _make_dir(p)
    f = p / f"{p.name}_0.mcap"
    _probe(f)
    return Output(f, p)
