"""CDR (XCDR1, little-endian) bytes of ``std_msgs/Float64MultiArray`` — the hot-path codec.

Marginals and measurements are published and received as serialized bytes
(rclpy's ``publish(bytes)`` and ``raw=True`` subscriptions), which skips building
Python message objects and is about three times faster per message.  The bytes
are exactly what ``rclpy.serialization.serialize_message`` produces for the
same ``Float64MultiArray`` (up to the content of padding bytes, which CDR leaves
unspecified); a test checks both directions.  DDS still carries every byte.
"""

from __future__ import annotations

import struct
from dataclasses import dataclass
from functools import lru_cache
from typing import NamedTuple

import numpy as np

ENCAPSULATION = b"\x00\x01\x00\x00"  # CDR_LE
_U32 = struct.Struct("<I")
_TWO_U32 = struct.Struct("<II")


class CdrError(ValueError):
    """Bytes that are not a well-formed CDR Float64MultiArray."""


class MultiArray(NamedTuple):
    """The fields of a Float64MultiArray: ``dims`` as (label, size, stride).  (A named tuple: one is made
    for every message received, and a tuple is the cheapest immutable record to make.)"""

    dims: tuple[tuple[str, int, int], ...]
    data_offset: int
    data: np.ndarray  # float64, read-only view when parsed


def _pad(buf: bytearray, align: int) -> None:
    # alignment is relative to the start of the body (after the 4-byte encapsulation)
    buf.extend(b"\x00" * ((-(len(buf) - 4)) % align))


@lru_cache(maxsize=4096)
def _layout_prefix(dims: tuple[tuple[str, int, int], ...], data_offset: int) -> bytes:
    """Encapsulation, layout and data_offset: identical for every message of one edge."""
    buf = bytearray(ENCAPSULATION)
    buf += _U32.pack(len(dims))
    for label, size, stride in dims:
        raw = label.encode("utf-8") + b"\x00"
        _pad(buf, 4)
        buf += _U32.pack(len(raw))
        buf += raw
        _pad(buf, 4)
        buf += _U32.pack(size)
        buf += _U32.pack(stride)
    _pad(buf, 4)
    buf += _U32.pack(data_offset)
    return bytes(buf)


@lru_cache(maxsize=4096)
def data_prefix(dims: tuple[tuple[str, int, int], ...], count: int) -> bytes:
    """Every byte before the data of the message :func:`encode` writes for layout ``dims``,
    ``data_offset`` 0 and ``count`` numbers (its padding zero): a message that starts with these
    bytes and is ``len(prefix) + 8 count`` long has exactly that layout (:func:`data_if_prefixed`)."""
    prefix = _layout_prefix(dims, 0)
    pos = len(prefix) + 4
    return prefix + _U32.pack(count) + b"\x00" * ((-(pos - 4)) % 8)


@dataclass(frozen=True)
class Layout:
    """What a receiver expects on one subscription, as bytes: the message :func:`encode` writes for
    layout ``dims`` and ``count`` numbers is :func:`data_prefix` (``prefix``) and the numbers, ``size``
    bytes in all.  Made once per subscription (:func:`layout`), compared with every message (:func:`read`)."""

    dims: tuple[tuple[str, int, int], ...]
    count: int
    prefix: bytes
    size: int


@lru_cache(maxsize=4096)
def layout(dims: tuple[tuple[str, int, int], ...], count: int) -> Layout:
    prefix = data_prefix(dims, count)
    return Layout(dims, count, prefix, len(prefix) + 8 * count)


def _expected_data(raw: bytes, lay: Layout) -> np.ndarray | None:
    if len(raw) != lay.size or not raw.startswith(lay.prefix):
        return None
    return np.frombuffer(raw, dtype="<f8", count=lay.count, offset=len(lay.prefix))


def data_if_prefixed(raw: bytes, dims: tuple[tuple[str, int, int], ...], count: int) -> np.ndarray | None:
    """The ``count`` numbers of ``raw`` when its bytes before them are exactly :func:`data_prefix`
    (a byte comparison instead of a parse); None otherwise (the caller parses it)."""
    return _expected_data(raw, layout(dims, count))


def encode(dims: list[tuple[str, int, int]] | tuple[tuple[str, int, int], ...], data: np.ndarray,
           data_offset: int = 0) -> bytes:
    arr = np.ascontiguousarray(data, dtype="<f8")
    if data_offset == 0:
        return data_prefix(tuple(dims), arr.size) + arr.tobytes()
    prefix = _layout_prefix(tuple(dims), data_offset)
    pos = len(prefix) + 4
    pad = (-(pos - 4)) % 8
    return b"".join((prefix, _U32.pack(arr.size), b"\x00" * pad, arr.tobytes()))


def decode(raw: bytes, *, max_dims: int = 16, max_label: int = 64) -> MultiArray:
    """Parse with bounds checks on every length (never trusts the counts it reads)."""
    n = len(raw)
    if n < 16 or raw[:2] != b"\x00\x01":
        raise CdrError("not little-endian CDR (bad encapsulation header)")
    unpack = _U32.unpack_from
    (count,) = unpack(raw, 4)
    pos = 8
    if count > max_dims:
        raise CdrError(f"{count} layout dimensions (at most {max_dims} accepted)")
    dims = []
    try:
        for _ in range(count):
            pos += (-(pos - 4)) % 4
            (length,) = unpack(raw, pos)
            pos += 4
            if length == 0 or length > max_label + 1 or pos + length > n:
                raise CdrError("bad label length")
            if raw[pos + length - 1] != 0:
                raise CdrError("label is not NUL-terminated")
            label = raw[pos : pos + length - 1].decode("utf-8")
            pos += length
            pos += (-(pos - 4)) % 4
            size, stride = _TWO_U32.unpack_from(raw, pos)
            pos += 8
            dims.append((label, size, stride))
        pos += (-(pos - 4)) % 4
        data_offset, length = _TWO_U32.unpack_from(raw, pos)
    except struct.error:
        raise CdrError("truncated message") from None
    except UnicodeDecodeError:
        raise CdrError("label is not UTF-8") from None
    pos += 8
    pos += (-(pos - 4)) % 8
    if pos + 8 * length > n:
        raise CdrError(f"data announces {length} numbers, only {max(0, n - pos) // 8} present")
    data = np.frombuffer(raw, dtype="<f8", count=length, offset=pos)
    return MultiArray(tuple(dims), data_offset, data)


# layout-prefix length -> {prefix bytes: (dims, data_offset)}
_KNOWN: dict[int, dict[bytes, tuple[tuple[tuple[str, int, int], ...], int]]] = {}


def decode_cached(raw: bytes) -> MultiArray:
    """:func:`decode`, remembering layouts already seen: every message of an edge repeats
    the same layout bytes, so a known prefix skips the parse (the data length is still
    checked against the bytes present)."""
    for length, table in _KNOWN.items():
        hit = table.get(raw[:length])
        if hit is not None:
            dims, data_offset = hit
            pos = length + 4
            pos += (-(pos - 4)) % 8
            if len(raw) >= length + 4:
                (count,) = _U32.unpack_from(raw, length)
                if pos + 8 * count <= len(raw):
                    return MultiArray(dims, data_offset, np.frombuffer(raw, dtype="<f8", count=count, offset=pos))
            break
    f = decode(raw)
    prefix = _layout_prefix(f.dims, f.data_offset)
    if raw.startswith(prefix):
        table = _KNOWN.setdefault(len(prefix), {})
        if len(table) > 4096:
            table.clear()
        table[prefix] = (f.dims, f.data_offset)
    return f


#: ``MultiArray`` from a tuple of its fields without the named tuple's Python ``__new__`` (what its
#: ``_make`` does): :func:`read` makes one for every message received
_new_fields = tuple.__new__


def read(raw: bytes, expected: Layout | None = None) -> MultiArray:
    """The fields of ``raw``: without a parse when its bytes are exactly those of the ``expected``
    layout (a byte comparison of the prefix and the length), else parsed by :func:`decode_cached`.
    Raises :class:`CdrError` for bytes that do not parse."""
    if expected is not None and len(raw) == expected.size and raw.startswith(expected.prefix):
        data = np.frombuffer(raw, dtype="<f8", count=expected.count, offset=len(expected.prefix))
        return _new_fields(MultiArray, (expected.dims, 0, data))
    return decode_cached(raw)


def from_message(msg) -> MultiArray:
    """The same fields from a ``std_msgs/Float64MultiArray`` object."""
    dims = tuple((d.label, int(d.size), int(d.stride)) for d in msg.layout.dim)
    data = np.frombuffer(msg.data, dtype=np.float64) if len(msg.data) else np.zeros(0)
    return MultiArray(dims, int(msg.layout.data_offset), data)


@lru_cache(maxsize=64)
def _pose_with_covariance_layout(frame_id: str) -> tuple[struct.Struct, bytes]:
    """The fixed layout of ``PoseWithCovarianceStamped`` for one frame id: stamp, the string,
    padding to 8, then 3 + 4 + 36 doubles."""
    raw = frame_id.encode("utf-8") + b"\x00"
    pad = (-(8 + 4 + len(raw))) % 8  # body offsets: stamp 0..8, length 8..12, string, pad
    return struct.Struct(f"<4siII{len(raw)}s{pad}x43d"), raw


def encode_pose_with_covariance_stamped(sec: int, nanosec: int, frame_id: str, values: np.ndarray) -> bytes:
    """CDR bytes of ``geometry_msgs/PoseWithCovarianceStamped`` (the estimate topic); ``values``
    holds the 43 doubles in message order: position (3), orientation (4), covariance (36)."""
    layout, raw = _pose_with_covariance_layout(frame_id)
    if values.shape != (43,):
        raise ValueError("a PoseWithCovariance holds 43 doubles (3 + 4 + 36)")
    return layout.pack(ENCAPSULATION, sec, nanosec, len(raw), raw, *values.tolist())
