"""The start's exchange on the wire (msg_schemas/start.md): the tables of averaged first measurements an
agent holds, sent to a neighbour before step 0 (:mod:`dmsmd_ros.core.start_exchange`).

``std_msgs/Float64MultiArray``, ``layout.dim`` ``header`` (5 numbers: version, sender, K — the steps the
tables average —, the number of tables in the message, the number the sender holds) and ``tables``: per
table the agent it is of, then its ``P x k x M`` numbers (row-major; ``P`` prefixes, ``k`` the directed
edges that agent observes, ``M`` the scenario's measurement width).
"""

from __future__ import annotations

import numpy as np

from ...core.start_exchange import Flood, table_shape
from . import cdr
from .wire import WireError, _check_values, _int_or_fail, _sections

START_VERSION = 1
START_HEADER = ("version", "sender", "steps", "n_tables", "held")


def encode_start(sender: int, available: int, tables: dict[int, np.ndarray], held: int) -> bytes:
    body = [np.concatenate([[float(k)], np.asarray(t, dtype=float).ravel()]) for k, t in sorted(tables.items())]
    data = np.concatenate([[START_VERSION, sender, available, len(tables), held], *body])
    n = len(data) - len(START_HEADER)
    return cdr.encode((("header", len(START_HEADER), len(START_HEADER)), ("tables", n, n)), data)


def decode_start(msg: bytes, flood: Flood, sender: int) -> tuple[dict[int, np.ndarray], int]:
    """``(tables, held)`` of a neighbour's message, each table checked against the scenario
    (:meth:`Flood.problem`); a :class:`WireError` on anything else."""
    _data, (head, body), _f = _sections(msg, ("header", "tables"))
    if len(head) != len(START_HEADER):
        raise WireError("malformed", f"header has {len(head)} numbers, expected {len(START_HEADER)}")
    _check_values(head)
    if int(head[0]) != START_VERSION or head[0] != START_VERSION:
        raise WireError("version", f"start version {head[0]:g}, expected {START_VERSION}")
    n = flood.scenario.n
    if _int_or_fail(head[1], "sender", 0, n) != sender:
        raise WireError("wrong_sender", f"header names sender {head[1]:g} on agent {sender}'s topic")
    if _int_or_fail(head[2], "steps", 1, 2**31) != flood.available:
        raise WireError("start_mismatch", f"tables of {head[2]:g} steps, this agent's start reads {flood.available}")
    count = _int_or_fail(head[3], "n_tables", 0, n + 1)
    held = _int_or_fail(head[4], "held", 0, n + 1)
    tables: dict[int, np.ndarray] = {}
    at = 0
    for _ in range(count):
        if at >= len(body):
            raise WireError("malformed", "fewer tables than the header names")
        k = _int_or_fail(body[at], "table agent", 0, n)
        shape = table_shape(flood.scenario, k, flood.available)
        size = int(np.prod(shape))
        if k in tables or at + 1 + size > len(body):
            raise WireError("malformed", f"agent {k}'s table repeated or cut short")
        table = body[at + 1 : at + 1 + size].reshape(shape)
        problem = flood.problem(k, table)
        if problem is not None:
            raise WireError("invalid_table", problem)
        tables[k] = table.copy()
        at += 1 + size
    if at != len(body):
        raise WireError("malformed", f"{len(body) - at} numbers after the last table")
    return tables, held
