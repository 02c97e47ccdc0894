"""Bytes per step: the one definition of what an agent or a robot sends (the batch simulators, the ROS
nodes and the reports all count with it).

**Bytes per step** of an agent (a robot) is the sum, over the messages it sends for one step — one to
each neighbour, and one per pooling round with ``rounds`` > 1 — of each message's serialized size: the
CDR bytes (XCDR1, little-endian, with its 4-byte encapsulation header) of the ``std_msgs/Float64MultiArray``
that carries it, which is what DDS carries for it before its own RTPS headers.  A figure over a run is
the mean over the steps whose messages were sent.  The layouts are those of ``msg_schemas/marginal.md``
(localization) and ``msg_schemas/map_marginal.md`` (mapping); the sizes are computed here without ROS, and
a ROS test checks them against the encoded messages.
"""

from __future__ import annotations

from collections.abc import Sequence
from functools import lru_cache

#: marginal header numbers: version, algorithm, sender, receiver, step, d, k (version 2: + round)
MARGINAL_HEADER = 7
MARGINAL_HEADER_ROUNDS = 8
#: map marginal header numbers: version, sender, receiver, step, k
MAP_MARGINAL_HEADER = 5


def _pad(pos: int, align: int) -> int:
    """``pos`` (bytes after the encapsulation header) moved up to a multiple of ``align``."""
    return pos + (-pos) % align


@lru_cache(maxsize=4096)
def float64_multiarray_bytes(sections: Sequence[tuple[str, int]]) -> int:
    """CDR size of a ``std_msgs/Float64MultiArray`` whose ``layout.dim`` has these ``(label, size)`` sections
    (stride = size), ``data_offset`` 0, and whose data are the sections' numbers."""
    pos = 4  # dims count
    for label, _size in sections:
        pos = _pad(pos, 4) + 4 + len(label.encode("utf-8")) + 1  # label length, label, NUL
        pos = _pad(pos, 4) + 8  # size, stride
    pos = _pad(pos, 4) + 8  # data_offset, data length
    pos = _pad(pos, 8) + 8 * sum(size for _, size in sections)
    return 4 + pos  # + the encapsulation header


def marginal_bytes(k: int, d: int, rounds: int = 1) -> int:
    """A localization message over ``k`` variables of dimension ``d`` (msg_schemas/marginal.md; version 2,
    with the round in its header, when ``rounds`` > 1)."""
    kd = k * d
    h = MARGINAL_HEADER_ROUNDS if rounds > 1 else MARGINAL_HEADER
    return float64_multiarray_bytes((("header", h), ("var_ids", k), ("eta", kd), ("information", kd * kd)))


def map_marginal_bytes(k: int) -> int:
    """A mapping robot's diagonal marginal over ``k`` weights (msg_schemas/map_marginal.md)."""
    return float64_multiarray_bytes((("header", MAP_MARGINAL_HEADER), ("ids", k), ("mean", k), ("information", k)))


def dense_map_marginal_bytes(k: int) -> int:
    """A dense (``full_covariance``) mapping marginal over ``k`` weights, which no ROS node sends, counted in
    the same layout with the packed upper triangle of its information matrix as ``information``."""
    return float64_multiarray_bytes((("header", MAP_MARGINAL_HEADER), ("ids", k), ("mean", k),
                                     ("information", k * (k + 1) // 2)))
