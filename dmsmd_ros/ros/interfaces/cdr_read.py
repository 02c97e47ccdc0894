"""Read-only CDR decoders of the standard types in a recording (no rclpy needed).

The recorder reads the latest estimate for its markers, the report reads whole recordings,
and neither should need ROS type support to do it.  Plain XCDR1 little-endian only (what
Fast DDS and rclpy's serialization produce): alignment is relative to the byte after the
4-byte encapsulation header, strings are a uint32 length (NUL included) and UTF-8 bytes,
sequences a uint32 count.  Every length is checked against the bytes present; a malformed
buffer raises :class:`CdrReadError`.  ``Float64MultiArray`` is in :mod:`dmsmd_ros.ros.interfaces.cdr`.
"""

from __future__ import annotations

import struct
from dataclasses import dataclass

import numpy as np

_U32 = struct.Struct("<I")
_RANGE = struct.Struct("<5f")  # field_of_view, min_range, max_range, range, variance
_STAMP = struct.Struct("<iI")


class CdrReadError(ValueError):
    """Bytes that do not decode as the expected type."""


class Reader:
    """A cursor over one CDR buffer."""

    __slots__ = ("buf", "n", "pos")

    def __init__(self, buf: bytes) -> None:
        if len(buf) < 4 or buf[0] != 0 or buf[1] != 1:
            raise CdrReadError("not little-endian plain CDR (bad encapsulation header)")
        self.buf = buf
        self.n = len(buf)
        self.pos = 4

    def align(self, k: int) -> None:
        self.pos += (-(self.pos - 4)) % k

    def _need(self, k: int) -> None:
        if self.pos + k > self.n:
            raise CdrReadError("truncated message")

    def u8(self) -> int:
        self._need(1)
        v = self.buf[self.pos]
        self.pos += 1
        return v

    def u32(self) -> int:
        self.align(4)
        self._need(4)
        (v,) = _U32.unpack_from(self.buf, self.pos)
        self.pos += 4
        return v

    def stamp(self) -> tuple[int, int]:
        self.align(4)
        self._need(8)
        v = _STAMP.unpack_from(self.buf, self.pos)
        self.pos += 8
        return v

    def string(self) -> str:
        length = self.u32()
        if length == 0:
            return ""
        self._need(length)
        raw = self.buf[self.pos : self.pos + length]
        self.pos += length
        if raw[-1] != 0:
            raise CdrReadError("string is not NUL-terminated")
        try:
            return raw[:-1].decode("utf-8")
        except UnicodeDecodeError:
            raise CdrReadError("string is not UTF-8") from None

    def f64(self, count: int) -> np.ndarray:
        self.align(8)
        self._need(8 * count)
        out = np.frombuffer(self.buf, dtype="<f8", count=count, offset=self.pos)
        self.pos += 8 * count
        return out

    def count(self, item_size: int) -> int:
        """A sequence length, checked against the bytes left (``item_size``: least bytes per item)."""
        k = self.u32()
        if k * item_size > self.n - self.pos:
            raise CdrReadError(f"sequence announces {k} items, the buffer is too short")
        return k


@dataclass(frozen=True)
class Header:
    stamp_ns: int
    frame_id: str


def _header(r: Reader) -> Header:
    sec, nsec = r.stamp()
    return Header(sec * 1_000_000_000 + nsec, r.string())


def stamp_ns(buf: bytes) -> int | None:
    """``header.stamp`` in ns of any type that starts with a ``std_msgs/Header`` (None if too short)."""
    if len(buf) < 12:
        return None
    sec, nsec = _STAMP.unpack_from(buf, 4)
    return sec * 1_000_000_000 + nsec


@dataclass(frozen=True)
class PoseWithCovariance:
    header: Header
    position: np.ndarray  # (3,)
    orientation: np.ndarray  # (4,) x, y, z, w
    covariance: np.ndarray  # (6, 6)


def pose_with_covariance_stamped(buf: bytes) -> PoseWithCovariance:
    r = Reader(buf)
    h = _header(r)
    pose = r.f64(7)
    cov = r.f64(36).reshape(6, 6)
    return PoseWithCovariance(h, pose[:3].copy(), pose[3:].copy(), cov.copy())


@dataclass(frozen=True)
class Range:
    header: Header
    radiation_type: int
    field_of_view: float
    min_range: float
    max_range: float
    range: float
    variance: float  # 0: unknown


def range_message(buf: bytes) -> Range:
    """A ``sensor_msgs/Range`` (Jazzy: with ``variance``)."""
    r = Reader(buf)
    h = _header(r)
    kind = r.u8()
    r.align(4)
    r._need(_RANGE.size)
    values = _RANGE.unpack_from(r.buf, r.pos)
    r.pos += _RANGE.size
    return Range(h, kind, *values)


def stamped_xyz(buf: bytes) -> tuple[Header, tuple[float, float, float]]:
    """``(header, (x, y, z))`` of a ``geometry_msgs/Vector3Stamped`` or ``PointStamped`` (one layout)."""
    r = Reader(buf)
    h = _header(r)
    x, y, z = r.f64(3).tolist()
    return h, (x, y, z)


def pose_stamped(buf: bytes) -> tuple[Header, np.ndarray, np.ndarray]:
    """``(header, position (3,), orientation (4,) x, y, z, w)`` of a ``geometry_msgs/PoseStamped``."""
    r = Reader(buf)
    h = _header(r)
    pose = r.f64(7)
    return h, pose[:3].copy(), pose[3:].copy()


def pose_array(buf: bytes) -> tuple[Header, np.ndarray]:
    """``(header, positions (k, 3))`` of a ``geometry_msgs/PoseArray`` (orientations dropped)."""
    r = Reader(buf)
    h = _header(r)
    k = r.count(56)
    poses = r.f64(7 * k).reshape(k, 7) if k else np.zeros((0, 7))
    return h, poses[:, :3].copy()


@dataclass(frozen=True)
class DiagnosticStatus:
    level: int
    name: str
    message: str
    hardware_id: str
    values: dict[str, str]


def diagnostic_array(buf: bytes) -> tuple[Header, list[DiagnosticStatus]]:
    r = Reader(buf)
    h = _header(r)
    out = []
    for _ in range(r.count(17)):
        level = r.u8()
        name, message, hw = r.string(), r.string(), r.string()
        values = {}
        for _ in range(r.count(8)):
            key = r.string()
            values[key] = r.string()
        out.append(DiagnosticStatus(level, name, message, hw, values))
    return h, out
