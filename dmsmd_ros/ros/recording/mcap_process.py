"""The MCAP file written by a child process: :class:`McapFileProcess`, same interface as :class:`.mcap_file.McapFile`.

Writing MCAP records is Python work (about 6 µs a message in the ``mcap`` package) that, in a
synchronous single-process run, the executor would otherwise wait for.  Here a spawned child
process owns the :class:`.mcap_file.McapFile` (its writer thread, chunking, compression and every fault
rule of :mod:`.mcap_file`); the recording node sends it batches of already-serialized messages
over a pipe and goes on while the second core writes them.

* The child runs in its own session (a terminal's Ctrl-C does not reach it) and ignores SIGINT and
  SIGTERM: the parent finishes the recording (``close``) when it is interrupted, as with the
  in-process writer.
* The child dies with its parent (``PR_SET_PDEATHSIG``): after a SIGKILL of the parent the file
  holds every message up to the last complete chunk, exactly as with the in-process writer.
* A write failure in the child (disk full) comes back as :attr:`McapFileProcess.error`.
* The parent computes the closing metadata records from the child's final statistics.
"""

from __future__ import annotations

import atexit
import ctypes
import json
import os
import signal
import socket
import subprocess
import sys
import threading
from multiprocessing.connection import Connection
from pathlib import Path
from typing import Any

from .mcap_file import ChannelStats, FileStats, FinalMetadata, McapFile, RecordingError, check_compression

START_TIMEOUT = 60.0  # a spawned interpreter imports the mcap package first
PR_SET_PDEATHSIG = 1


def _die_with_parent() -> None:
    try:
        ctypes.CDLL("libc.so.6", use_errno=True).prctl(PR_SET_PDEATHSIG, signal.SIGKILL)
    except (OSError, AttributeError):  # not Linux: the child then finishes the file when the pipe closes
        pass


def _serve(conn: Any, path: str, options: dict[str, Any]) -> None:
    """The child: one McapFile, driven by the commands on ``conn``."""
    signal.signal(signal.SIGINT, signal.SIG_IGN)
    signal.signal(signal.SIGTERM, signal.SIG_IGN)
    _die_with_parent()
    lock = threading.Lock()

    def send(*msg: Any) -> None:
        with lock:
            conn.send(msg)

    try:
        f = McapFile(path, on_error=lambda reason: send("error", reason), **options)
    except (RecordingError, OSError) as exc:
        send("failed", str(exc))
        return
    send("ready")
    records: list[tuple[str, dict[str, str]]] = []
    try:
        while True:
            try:
                cmd, *args = conn.recv()
            except EOFError:  # the parent went away without closing: finish what we have
                break
            if cmd == "many":
                f.put_many(args[0])
            elif cmd == "channel":
                f.add_channel(*args)
            elif cmd == "attachment":
                f.add_attachment(*args)
            elif cmd == "metadata":
                f.add_metadata(*args)
            elif cmd == "stats":  # everything before it is written: the closing records depend on it
                f.put_many([])
                send("stats", f.stats)
            elif cmd == "close":
                records = args[0]
                break
    finally:
        stats = f.close(final_metadata=lambda _: records)
        try:
            send("closed", stats)
        except (OSError, ValueError):
            pass


class McapFileProcess:
    """Producer side of :class:`.mcap_file.McapFile`, with the file written by a child process."""

    def __init__(self, path: str | Path, *, final_metadata: FinalMetadata | None = None, **options: Any) -> None:
        check_compression(options.get("compression", "zstd"))
        self.path = Path(path)
        self.final_metadata = final_metadata
        self.stats = FileStats()
        self._error: str | None = None
        self._dropped_here = 0  # refused here after a failure (the child counts its own)
        self._accepting = True
        self._closed = False
        self._keys = 0
        # a plain child interpreter (not multiprocessing's spawn, which re-imports the caller's main
        # module) running this module, talking over one end of a socket pair
        mine, theirs = socket.socketpair()
        package_root = str(Path(__file__).resolve().parents[3])
        env = dict(os.environ)
        env["PYTHONPATH"] = os.pathsep.join(p for p in (package_root, env.get("PYTHONPATH", "")) if p)
        self._proc = subprocess.Popen(
            [sys.executable, "-m", __name__, str(theirs.fileno()), os.fspath(self.path), json.dumps(options)],
            pass_fds=(theirs.fileno(),), env=env, stdin=subprocess.DEVNULL,
            start_new_session=True)  # a terminal's Ctrl-C goes to the recorder, which closes the file
        theirs.close()
        self._conn = Connection(mine.detach())
        reply = self._receive(START_TIMEOUT)
        if reply is None or reply[0] != "ready":
            why = reply[1] if reply is not None and reply[0] == "failed" else "the writer process did not start"
            self._stop_process()
            raise RecordingError(why)
        # a program that ends without close() still gets a finished file (before multiprocessing
        # joins its children at exit, which would otherwise wait for this one forever)
        atexit.register(self.close)

    # ---- talking to the child --------------------------------------------
    def _receive(self, timeout: float | None) -> tuple | None:
        """The next reply (errors are noted on the way); None on timeout or a dead child."""
        while True:
            try:
                if not self._conn.poll(timeout):
                    return None
                msg = self._conn.recv()
            except (EOFError, OSError):
                self._fail("the recording's writer process died; the file holds every message up to the last "
                           "complete chunk")
                return None
            if msg[0] == "error":
                self._fail(msg[1])
                continue
            return msg

    def _poll_errors(self) -> None:
        if not self._closed:
            self._receive(0.0)

    def _send(self, *msg: Any) -> bool:
        try:
            self._conn.send(msg)
            return True
        except (OSError, ValueError):
            self._fail("the recording's writer process died; the file holds every message up to the last "
                       "complete chunk")
            return False

    def _fail(self, reason: str) -> None:
        if self._error is None:
            self._error = reason
            self.stats.error = reason
        self._accepting = False

    @property
    def error(self) -> str | None:
        """Why the recording stopped (a write failure in the child, a dead child), or None."""
        self._poll_errors()
        return self._error

    # ---- the McapFile interface -------------------------------------------
    def add_channel(self, topic: str, type_name: str, schema: str, qos: list[dict[str, Any]], qos_text: str,
                    type_hash: str) -> int:
        key = self._keys
        self._keys += 1
        self.stats.channels.append(ChannelStats(topic, type_name, qos, type_hash))
        self._send("channel", topic, type_name, schema, qos, qos_text, type_hash)
        return key

    def put(self, key: int, log_time: int, publish_time: int, data: bytes) -> None:
        self.put_many([(key, log_time, publish_time, data)])

    def put_many(self, items: list[tuple[int, int, int, bytes]]) -> None:
        """Hand the messages to the child and return (the pipe's buffer is the only wait)."""
        self._poll_errors()
        if not self._accepting:
            if self._error is not None:
                self._dropped_here += len(items)
                self.stats.dropped += len(items)
            return
        self._send("many", items)

    def add_attachment(self, name: str, media_type: str, data: bytes) -> None:
        self._send("attachment", name, media_type, data)

    def add_metadata(self, name: str, data: dict[str, str]) -> None:
        self._send("metadata", name, {str(k): str(v) for k, v in data.items()})

    @property
    def accepting(self) -> bool:
        self._poll_errors()
        return self._accepting

    def close(self, final_metadata: FinalMetadata | None = None, timeout: float | None = None) -> FileStats:
        """Everything sent is written, then ``final_metadata(stats)``, summary and footer (idempotent)."""
        if self._closed:
            return self.stats
        self._closed = True
        self._accepting = False
        atexit.unregister(self.close)
        records: list[tuple[str, dict[str, str]]] = []
        if self._send("stats"):
            reply = self._receive(timeout)
            if reply is not None and reply[0] == "stats":
                self._merge(reply[1])
                make = final_metadata or self.final_metadata
                if make is not None and self._error is None:
                    records = make(self.stats)
        if self._send("close", records):
            reply = self._receive(timeout)
            if reply is not None and reply[0] == "closed":
                self._merge(reply[1])
        self._stop_process(timeout)
        return self.stats

    def _merge(self, child: FileStats) -> None:
        error = self._error or child.error
        self.stats = child
        self.stats.dropped = child.dropped + self._dropped_here
        self.stats.error = error
        self._error = error

    def _stop_process(self, timeout: float | None = 30.0) -> None:
        try:
            self._proc.wait(timeout)
        except subprocess.TimeoutExpired:
            self._proc.kill()
            self._proc.wait()
        self._conn.close()


if __name__ == "__main__":  # the child: python -m dmsmd_ros.ros.recording.mcap_process FD PATH OPTIONS_JSON
    _serve(Connection(int(sys.argv[1])), sys.argv[2], json.loads(sys.argv[3]))
