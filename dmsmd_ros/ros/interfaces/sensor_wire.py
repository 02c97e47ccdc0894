"""The standard messages of the sensor inputs: their fields, read from the CDR bytes, and the world's encoding.

An agent with ``input: sensors`` (docs/sensors.md, msg_schemas/sensors.md) subscribes to the
inputs of :data:`dmsmd_ros.core.readings.INPUTS`; this module only takes each message apart —
stamp, ``header.frame_id``, the numbers the input's checks judge and the message's own noise —
and builds the messages the world publishes in ``output: sensors``.  The checks themselves are in
:mod:`dmsmd_ros.core.readings` (ROS-free).  Reading the bytes needs no rclpy (:mod:`.cdr_read`),
so a recording is read the same way.
"""

from __future__ import annotations

import math
from collections.abc import Callable
from dataclasses import dataclass
from typing import Any

import numpy as np

from ...core.readings import INPUTS, ReadingRejected
from . import cdr_read
from .msg_types import PointStamped, PoseWithCovarianceStamped, Range, Vector3Stamped


@dataclass(frozen=True)
class Fields:
    """What a reading's message says: when, of whom (the frame), its numbers and its own noise."""

    stamp_ns: int
    frame_id: str
    values: tuple[float, ...]
    noise: Any = None  # a variance (range), a 6x6 covariance (relative_covariance), or None


def _range(raw: bytes) -> Fields:
    m = cdr_read.range_message(raw)
    return Fields(m.header.stamp_ns, m.header.frame_id, (m.range, m.min_range, m.max_range), m.variance)


def _xyz(raw: bytes) -> Fields:
    h, xyz = cdr_read.stamped_xyz(raw)
    return Fields(h.stamp_ns, h.frame_id, xyz)


def _pose(raw: bytes) -> Fields:
    m = cdr_read.pose_with_covariance_stamped(raw)
    return Fields(m.header.stamp_ns, m.header.frame_id, tuple(m.position.tolist()), m.covariance)


_READERS: dict[str, Callable[[bytes], Fields]] = {
    "range": _range, "bearing": _xyz, "relative": _xyz, "relative_covariance": _pose}
assert set(_READERS) == set(INPUTS)


def fields(input_name: str, raw: bytes) -> Fields:
    """The fields of one message of ``input_name`` (its CDR bytes); raises
    :class:`~dmsmd_ros.core.readings.ReadingRejected` (``malformed``) when they do not decode."""
    try:
        return _READERS[input_name](raw)
    except cdr_read.CdrReadError as exc:
        raise ReadingRejected("malformed", f"not a {INPUTS[input_name].message}: {exc}") from None


def message_class(input_name: str) -> Any:
    return {"range": Range, "bearing": Vector3Stamped, "relative": PointStamped,
            "relative_covariance": PoseWithCovarianceStamped}[input_name]


def max_bytes(input_name: str, frame_bytes: int) -> int:
    """The longest valid message of ``input_name`` with a frame of ``frame_bytes`` bytes (UTF-8): a
    longer one is rejected unread (``oversized``).  The CDR size of the message of that frame."""
    from rclpy.serialization import serialize_message

    msg = message_class(input_name)()
    msg.header.frame_id = "x" * frame_bytes
    return len(serialize_message(msg))


# ---- the world's readings (output: sensors) ----------------------------------------------


def _stamp(msg: Any, stamp_ns: int, frame_id: str) -> Any:
    msg.header.stamp.sec, msg.header.stamp.nanosec = divmod(int(stamp_ns), 1_000_000_000)
    msg.header.frame_id = frame_id
    return msg


def encode(input_name: str, stamp_ns: int, frame_id: str, z: np.ndarray, cov: np.ndarray, max_range: float) -> Any:
    """The message of one simulated reading of ``input_name``: ``z`` and its noise ``cov`` (the part's)."""
    return _ENCODERS[input_name](stamp_ns, frame_id, z, cov, max_range)


def encode_range(stamp_ns: int, frame_id: str, z: np.ndarray, cov: np.ndarray, max_range: float) -> Any:
    """A simulated radio's reading: ``min_range`` 0, ``max_range`` given, the range and its variance."""
    m = _stamp(Range(), stamp_ns, frame_id)
    m.min_range, m.max_range, m.range, m.variance = 0.0, float(max_range), float(z[0]), float(cov[0, 0])
    return m


def encode_bearing(stamp_ns: int, frame_id: str, z: np.ndarray, cov: np.ndarray, max_range: float) -> Any:
    """The unit direction ``(cos b, sin b, 0)`` of bearing ``b = z[0]``."""
    m = _stamp(Vector3Stamped(), stamp_ns, frame_id)
    b = float(z[0])
    m.vector.x, m.vector.y, m.vector.z = math.cos(b), math.sin(b), 0.0
    return m


def encode_relative(stamp_ns: int, frame_id: str, z: np.ndarray, cov: np.ndarray, max_range: float) -> Any:
    m = _stamp(PointStamped(), stamp_ns, frame_id)
    xyz = [*np.asarray(z, dtype=float).tolist(), 0.0, 0.0][:3]
    m.point.x, m.point.y, m.point.z = xyz
    return m


def encode_relative_covariance(stamp_ns: int, frame_id: str, z: np.ndarray, cov: np.ndarray,
                               max_range: float) -> Any:
    """The relative position as a pose (identity orientation) with ``R`` in the covariance's top-left block."""
    m = _stamp(PoseWithCovarianceStamped(), stamp_ns, frame_id)
    xyz = [*np.asarray(z, dtype=float).tolist(), 0.0, 0.0][:3]
    p = m.pose.pose
    p.position.x, p.position.y, p.position.z = xyz
    p.orientation.w = 1.0
    full = np.zeros((6, 6))
    k = len(cov)
    full[:k, :k] = cov
    m.pose.covariance = full.ravel().tolist()
    return m


_ENCODERS: dict[str, Callable[..., Any]] = {"range": encode_range, "bearing": encode_bearing,
                                            "relative": encode_relative,
                                            "relative_covariance": encode_relative_covariance}
assert set(_ENCODERS) == set(INPUTS)
