"""One MCAP file being written in the ``ros2`` profile: a writer thread, chunking and fault handling.

Already-serialized CDR messages come in through :meth:`McapFile.put` / :meth:`McapFile.put_many`
(deque appends, so the caller stays cheap); the writer thread owns the ``mcap`` writer and does
everything else: schemas and channels, chunking with
zstd (or lz4, or none), statistics, summary and footer on :meth:`McapFile.close`.
:meth:`McapFile.put_many` waits until its batch is written: the executor thread and the writer
thread then never compete for the GIL (measured: competing threads cost the synchronous
pipeline about twice as much as the writing itself).  One writer per
file (an advisory lock): a second recording to the same path is refused.

Why a thread: Python signal handlers (Ctrl-C, SIGTERM in the driver) run in the main thread
between any two bytecodes.  Nothing in the main thread touches the writer, so an interrupt can
never leave the file half-updated; the thread finishes the file on close even when the main
thread is interrupted again (it is not a daemon thread).

Fault behaviour:

* every completed chunk is written straight to the file descriptor (no user-space buffer), and
  the chunk in progress is closed at least every ``flush_interval`` seconds — after a SIGKILL
  the file holds every message up to the last complete chunk, readable by a linear scan;
* a failed write (disk full, quota, I/O error) is cut back to the last complete record, the
  recording stops there (``error`` says why) and later messages are dropped — the file is then
  like a killed one, never a half-written record;
* no summary is written after a failed write: it would index data that is not in the file.

``mcap`` is imported lazily; a missing package is reported as :class:`RecordingError`.
"""

from __future__ import annotations

import errno
import fcntl
import os
import threading
import time
from collections import deque
from collections.abc import Callable
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

COMPRESSIONS = ("zstd", "lz4", "none")



class RecordingError(RuntimeError):
    """The file cannot be written (path, permissions, missing library, disk)."""


def _mcap():
    try:
        import mcap
        from mcap import writer
    except ImportError:
        raise RecordingError("recording needs the Python package 'mcap' (pip install mcap)") from None
    return mcap, writer


def check_compression(name: str) -> None:
    if name not in COMPRESSIONS:
        raise RecordingError(f"compression must be one of {', '.join(COMPRESSIONS)}, got {name!r}")
    if name == "zstd":
        try:
            import zstandard  # noqa: F401
        except ImportError:
            raise RecordingError("zstd compression needs the Python package 'zstandard' "
                                 "(pip install zstandard), or use compression none") from None
    if name == "lz4":
        try:
            import lz4.frame  # noqa: F401
        except ImportError:
            raise RecordingError("lz4 compression needs the Python package 'lz4' (pip install lz4)") from None


def describe_os_error(exc: OSError) -> str:
    if exc.errno in (errno.ENOSPC, errno.EDQUOT):
        return "no space left on the device"
    if exc.errno == errno.EFBIG:
        return "file too large for the file system"
    return exc.strerror or str(exc)


class _DirectFile:
    """A write-only file without user-space buffering; a failed write is cut back and stops it."""

    def __init__(self, path: Path) -> None:
        self.path = path
        try:
            self.fd = os.open(path, os.O_WRONLY | os.O_CREAT | getattr(os, "O_CLOEXEC", 0), 0o644)
        except OSError as exc:
            raise RecordingError(f"cannot write {str(path)!r}: {describe_os_error(exc)}") from None
        try:  # one writer per file: a second recording to the same path would interleave records
            fcntl.flock(self.fd, fcntl.LOCK_EX | fcntl.LOCK_NB)
            os.ftruncate(self.fd, 0)
        except OSError as exc:
            os.close(self.fd)
            if exc.errno in (errno.EWOULDBLOCK, errno.EAGAIN):
                raise RecordingError(f"{str(path)!r} is being written by another recording") from None
            raise RecordingError(f"cannot write {str(path)!r}: {describe_os_error(exc)}") from None
        self.pos = 0
        self.failure: OSError | None = None
        self.discarded = 0

    def write(self, data: bytes | bytearray | memoryview) -> int:
        n_total = len(data)
        if self.failure is not None:
            self.discarded += n_total
            return n_total
        view = memoryview(data)
        start = self.pos
        try:
            while view:
                n = os.write(self.fd, view)
                view = view[n:]
                self.pos += n
        except OSError as exc:
            self.failure = exc
            self.discarded += n_total
            try:  # drop the partial record: the file ends with the last complete one
                os.ftruncate(self.fd, start)
                os.lseek(self.fd, start, os.SEEK_SET)
            except OSError:
                pass
            self.pos = start
        return n_total

    def tell(self) -> int:
        return self.pos

    def flush(self) -> None:
        pass

    def close(self) -> None:
        if self.fd >= 0:
            try:
                if self.failure is None:
                    os.fsync(self.fd)
            except OSError:
                pass
            os.close(self.fd)
            self.fd = -1


@dataclass
class ChannelStats:
    topic: str
    type_name: str
    qos: list[dict[str, Any]]
    type_hash: str
    count: int = 0


@dataclass
class FileStats:
    """What a finished (or stopped) recording holds."""

    messages: int = 0  # handed to the writer
    durable: int = 0  # of those, in complete chunks in the file
    dropped: int = 0
    first_ns: int = 0
    last_ns: int = 0
    chunks_flushed: int = 0
    channels: list[ChannelStats] = field(default_factory=list)
    complete: bool = False  # summary and footer written
    error: str | None = None


FinalMetadata = Callable[[FileStats], list[tuple[str, dict[str, str]]]]

_CHANNEL = "channel"
_ATTACH = "attachment"
_META = "metadata"
_CLOSE = "close"


class McapFile:
    """Write one MCAP file of the ``ros2`` profile from a background thread.

    ``put(key, log_time_ns, publish_time_ns, data)`` records one CDR message on the channel
    ``key`` returned by :meth:`add_channel`.  All methods are safe to call from any thread.
    """

    def __init__(self, path: str | Path, *, compression: str = "zstd", chunk_size: int = 1 << 20,
                 flush_interval: float = 1.0, library: str = "dmsmd_ros", max_queue: int = 2_000_000,
                 on_error: Callable[[str], None] | None = None, final_metadata: FinalMetadata | None = None) -> None:
        check_compression(compression)
        mcap, writer = _mcap()
        self.path = Path(path)
        self.flush_interval = float(flush_interval)
        self.max_queue = int(max_queue)
        self.on_error = on_error
        self.final_metadata = final_metadata
        self._file = _DirectFile(self.path)
        kind = {"zstd": writer.CompressionType.ZSTD, "lz4": writer.CompressionType.LZ4,
                "none": writer.CompressionType.NONE}[compression]
        self._writer = writer.Writer(self._file, chunk_size=int(chunk_size), compression=kind)
        self._writer.start(profile="ros2", library=f"{library}; mcap-python {getattr(mcap, '__version__', '?')}")
        if self._file.failure is not None:
            self._file.close()
            raise RecordingError(f"cannot write {str(self.path)!r}: {describe_os_error(self._file.failure)}")
        self._schemas: dict[str, int] = {}
        self._channel_ids: list[int] = []
        self.stats = FileStats()
        self._q: deque[tuple] = deque()
        self._accepting = True
        self._unflushed = 0
        self._durable_pos = self._file.pos
        self._closed = threading.Event()
        self._lock = threading.Lock()
        self._cv = threading.Condition()  # put_many -> writer thread: "write what is queued"
        self._asked = self._served = 0
        self._keys = 0
        self.error: str | None = None
        self._thread = threading.Thread(target=self._run, name=f"mcap-writer:{self.path.name}", daemon=False)
        self._thread.start()

    # ---- producer side (any thread) ---------------------------------------
    def add_channel(self, topic: str, type_name: str, schema: str, qos: list[dict[str, Any]], qos_text: str,
                    type_hash: str) -> int:
        """Register a channel (and its schema, once per type); returns the key for :meth:`put`."""
        with self._lock:
            key = self._keys
            self._keys += 1
            self.stats.channels.append(ChannelStats(topic, type_name, qos, type_hash))
        self._q.append((_CHANNEL, key, topic, type_name, schema, qos_text, type_hash))
        return key

    def put(self, key: int, log_time: int, publish_time: int, data: bytes) -> None:
        if not self._accepting:
            if self.error is not None:
                self.stats.dropped += 1
            return
        if len(self._q) > self.max_queue:
            self.stats.dropped += 1
            return
        self._q.append((key, log_time, publish_time, data))

    def put_many(self, items: list[tuple[int, int, int, bytes]]) -> None:
        """Write ``(key, log_time, publish_time, data)`` tuples, in order, and return once the writer
        thread has written them (everything queued before included).

        The caller waits (without the GIL) while the writer thread works: the two never compete for
        the GIL, which in a synchronous pipeline costs more than the writing, and the caller can be
        interrupted (Ctrl-C) while the file's state changes only in the writer thread.
        """
        if not self._accepting:
            if self.error is not None:
                self.stats.dropped += len(items)
            return
        if len(self._q) > self.max_queue:
            self.stats.dropped += len(items)
            return
        self._q.extend(items)
        with self._cv:
            self._asked += 1
            ticket = self._asked
            self._cv.notify()
            while self._served < ticket and self._thread.is_alive() and not self._closed.is_set():
                self._cv.wait(1.0)

    def add_attachment(self, name: str, media_type: str, data: bytes) -> None:
        now = time.time_ns()
        self._q.append((_ATTACH, now, now, name, media_type, data))

    def add_metadata(self, name: str, data: dict[str, str]) -> None:
        self._q.append((_META, name, {str(k): str(v) for k, v in data.items()}))

    @property
    def accepting(self) -> bool:
        return self._accepting

    def close(self, final_metadata: FinalMetadata | None = None, timeout: float | None = None) -> FileStats:
        """Write what is queued, then the ``final_metadata(stats)`` records (default: the one given
        to the constructor), summary and footer.  Idempotent.  Returns the statistics of the file.

        If the program ends without calling this, the writer thread finishes the file itself
        once the main thread has exited.
        """
        self._request_close(final_metadata)
        if threading.current_thread() is not self._thread:
            self._thread.join(timeout)
        return self.stats

    def _request_close(self, final_metadata: FinalMetadata | None = None) -> None:
        with self._lock:
            if self._closed.is_set():
                return
            self._closed.set()
            self._accepting = False
        self._q.append((_CLOSE, final_metadata or self.final_metadata))
        with self._cv:
            self._cv.notify()

    # ---- writer thread -----------------------------------------------------
    def _fail(self, reason: str) -> None:
        if self.error is None:
            self.error = reason
            self.stats.error = reason
            self._accepting = False
            if self.on_error is not None:
                try:
                    self.on_error(reason)
                except Exception:
                    pass

    def _check_file(self) -> bool:
        f = self._file.failure
        if f is not None and self.error is None:
            self._fail(f"writing {self.path} failed: {describe_os_error(f)}; the recording stopped and the file "
                       f"holds every message up to the last complete chunk ({self.stats.durable} messages)")
        return f is None

    def _run(self) -> None:
        q = self._q
        cv = self._cv
        main = threading.main_thread()
        last_flush = time.monotonic()
        try:
            while True:
                with cv:
                    if not q:
                        cv.wait(0.05)
                    ticket = self._asked
                while q:  # everything queued up to now, ticket included
                    if self._handle(q.popleft()):
                        return
                with cv:
                    self._served = ticket
                    cv.notify_all()
                # after the caller goes on: closing a chunk is mostly compression, which runs
                # without the GIL, so it overlaps with the caller's work
                if self._unflushed and time.monotonic() - last_flush >= self.flush_interval:
                    self._flush()
                    last_flush = time.monotonic()
                if not q and not main.is_alive():  # the program ended without close(): finish the file
                    self._request_close()
        except Exception as exc:  # a bug or an unexpected library error: stop cleanly, say it once
            self._fail(f"the recorder's writer failed: {type(exc).__name__}: {exc}; the file holds every message "
                       "up to the last complete chunk")
            self._close_file()
        finally:
            with cv:
                self._served = self._asked
                cv.notify_all()

    def _handle(self, item: tuple) -> bool:
        """One queued item; True once the file is finished."""
        head = item[0]
        w = self._writer
        if type(head) is int:
            if self.error is None:
                self._message(item)
            else:
                self.stats.dropped += 1
        elif head == _CHANNEL:
            self._channel(item)
        elif head == _ATTACH:
            if self.error is None:
                w.add_attachment(item[1], item[2], item[3], item[4], item[5])
                self._check_file()
                self._durable_pos = self._file.pos  # the open chunk is not written by this
        elif head == _META:
            if self.error is None:
                w.add_metadata(item[1], item[2])
                self._check_file()
                self._durable_pos = self._file.pos
        elif head == _CLOSE:
            self._finish(item[1])
            return True
        return False

    def _channel(self, item: tuple) -> None:
        _, key, topic, type_name, schema, qos_text, type_hash = item
        w = self._writer
        sid = self._schemas.get(type_name)
        if sid is None:
            sid = w.register_schema(name=type_name, encoding="ros2msg", data=schema.encode("utf-8"))
            self._schemas[type_name] = sid
        cid = w.register_channel(topic=topic, message_encoding="cdr", schema_id=sid,
                                 metadata={"offered_qos_profiles": qos_text, "topic_type_hash": type_hash})
        while len(self._channel_ids) <= key:
            self._channel_ids.append(0)
        self._channel_ids[key] = cid
        self._check_file()

    def _message(self, item: tuple) -> None:
        key, log_time, publish_time, data = item
        st = self.stats
        ch = st.channels[key]
        self._writer.add_message(self._channel_ids[key], log_time, data, publish_time, ch.count)
        ch.count += 1
        if st.messages == 0 or log_time < st.first_ns:
            st.first_ns = log_time
        if log_time > st.last_ns:
            st.last_ns = log_time
        st.messages += 1
        self._unflushed += 1
        if self._file.pos != self._durable_pos or self._file.failure is not None:
            self._landed()

    def _landed(self) -> None:
        """After the writer may have closed a chunk.  A chunk is one write call: if the file grew,
        it is in the file (even if the message indexes written after it failed)."""
        if self._file.pos != self._durable_pos:
            self._durable_pos = self._file.pos
            self.stats.durable = self.stats.messages
            self._unflushed = 0
        self._check_file()

    def _flush(self) -> None:
        if self.error is not None:
            return
        if hasattr(self._writer, "flush"):
            self._writer.flush()
            self.stats.chunks_flushed += 1
        self._landed()

    def _finish(self, final_metadata: FinalMetadata | None) -> None:
        try:
            if self.error is None:
                # the rest of the queue was drained before _CLOSE arrived (FIFO)
                records = final_metadata(self.stats) if final_metadata is not None else []
                for name, data in records:
                    self._writer.add_metadata(name, {str(k): str(v) for k, v in data.items()})
                if self._check_file():
                    self._writer.finish()
                    self.stats.complete = self._check_file()
                    if self.stats.complete:
                        self.stats.durable = self.stats.messages
        finally:
            self._close_file()

    def _close_file(self) -> None:
        try:
            self._file.close()
        except OSError:
            pass
