"""Wire format: encode, decode and validate every dmsmd message (layouts in ``msg_schemas/``).

Only common_interfaces types are used.  Decoders never trust their input: a
message that fails any check raises :class:`WireError` with a short machine
``reason`` (the key of the rejection counters in the status topic) and a human
``detail``; nothing is applied before a message has passed every check.

Float64MultiArray layouts carry their sections in ``layout.dim`` (label, size,
``stride == size``) and ``data_offset = 0``; integers travel as exact doubles.
The hot-path messages (marginals, measurements) are encoded straight to CDR
bytes (:mod:`.cdr`); decoders accept bytes or a message object.  A decoder reads the fields
once (:func:`_fields`, the one call into :mod:`.cdr`, which knows the byte layout: a message
exactly as expected is taken by a byte comparison, any other is parsed), then runs every check
here on those fields: first the few of the expected case, then, if anything differs, all of them
in order to name the first that fails.
"""

from __future__ import annotations

from collections.abc import Mapping, Sequence
from dataclasses import dataclass
from functools import lru_cache
from typing import Any

import numpy as np
from scipy.linalg.lapack import dsyevd

from ...core import likelihoods, limits
from ...core.algorithms import Message
from ...core.gaussian import InfoGaussian
from ...core.likelihoods.base import PairModel
from ...core.measurements import Measurement
from ...core.wire_size import marginal_bytes
from . import cdr
from .msg_types import (
    DiagnosticArray,
    DiagnosticStatus,
    Float64MultiArray,
    KeyValue,
    Pose,
    PoseArray,
    PoseWithCovarianceStamped,
)

VERSION = 1
#: the marginal layout with a pooling round (``rounds`` > 1, msg_schemas/marginal.md): the header gains ``round``
#: after ``step``; version 1 (round 0 only) is unchanged, so a network with one round sends the same bytes
ROUNDS_VERSION = 2
ALGORITHM_CODES = {"marginal": 1, "full": 2, "gabp": 3, "gabp_online": 4, "cbp": 5}
MARGINAL_SECTIONS = ("header", "var_ids", "eta", "information")
MARGINAL_HEADER = ("version", "algorithm", "sender", "receiver", "step", "d", "n_vars")
MARGINAL_HEADER_ROUNDS = ("version", "algorithm", "sender", "receiver", "step", "round", "d", "n_vars")
MEASUREMENT_SECTIONS = ("header", "rows", "fields")
MEASUREMENT_HEADER = ("version", "observer", "step", "d", "n_rows", "z_width")
#: the measurement layout's version: 2 added the model column (1: relative positions only)
MEASUREMENT_VERSION = 2
#: largest magnitude accepted in any field (information of 1e15 is far beyond any real run)
MAX_MAGNITUDE = limits.MAX_MAGNITUDE
#: largest |z| component of a measurement
MAX_RELATIVE = limits.MAX_MEASUREMENT
MAX_STEP = 2**53


class WireError(ValueError):
    def __init__(self, reason: str, detail: str) -> None:
        super().__init__(f"{reason}: {detail}")
        self.reason = reason
        self.detail = detail


Raw = bytes | Float64MultiArray | cdr.MultiArray


def _fields(msg: Raw, expected: cdr.Layout | None = None) -> cdr.MultiArray:
    """The fields of ``msg``: bytes through :func:`.cdr.read` (without a parse when they are exactly
    those of the ``expected`` layout), a message object field by field."""
    if type(msg) is not bytes:  # the subscriptions' raw messages are bytes: tested first
        if isinstance(msg, cdr.MultiArray):
            return msg
        if not isinstance(msg, (bytes, bytearray, memoryview)):
            return cdr.from_message(msg)
        msg = bytes(msg)
    try:
        return cdr.read(msg, expected)
    except cdr.CdrError as exc:
        raise WireError("malformed", str(exc)) from None


def _sections(msg: Raw, labels: Sequence[str]) -> tuple[np.ndarray, list[np.ndarray], cdr.MultiArray]:
    f = _fields(msg)
    if len(f.dims) != len(labels) or any(d[0] != lab for d, lab in zip(f.dims, labels, strict=True)):
        raise WireError("malformed", f"layout sections must be {list(labels)}, got {[d[0] for d in f.dims]}")
    if f.data_offset != 0:
        raise WireError("malformed", "layout.data_offset must be 0")
    data = f.data
    total = 0
    out = []
    for label, size, stride in f.dims:
        if stride != size and label != "fields":
            raise WireError("malformed", f"section {label}: stride {stride} must equal its size {size}")
        out.append(data[total : total + size])
        total += size
    if total != len(data):
        raise WireError("malformed", f"sections add up to {total} numbers, data has {len(data)}")
    return data, out, f


def _check_values(data: np.ndarray) -> None:
    m = float(np.max(np.abs(data))) if data.size else 0.0
    if not m <= MAX_MAGNITUDE:  # NaN compares false
        if not np.all(np.isfinite(data)):
            raise WireError("non_finite", "NaN or infinity in the message")
        raise WireError("magnitude", f"a value exceeds {MAX_MAGNITUDE:g} in magnitude")


def to_message(raw: bytes) -> Float64MultiArray:
    """A Float64MultiArray object from our bytes (tests, tools)."""
    from rclpy.serialization import deserialize_message

    return deserialize_message(raw, Float64MultiArray)


# ---------------------------------------------------------------------------
# marginals (and every other estimator-to-estimator message)


def encode_message(m: Message, algorithm: str, rounds: int = 1) -> bytes:
    """CDR bytes of the marginal layout (msg_schemas/marginal.md): version 1, or with ``rounds`` > 1
    version 2, whose header carries the message's pooling round."""
    g = m.gaussian
    k = len(g.var_ids)
    kd = k * g.d
    if rounds > 1:
        header: tuple[int, ...] = (ROUNDS_VERSION, ALGORITHM_CODES[algorithm], m.sender, m.receiver, m.step, m.round,
                                   g.d, k)
    else:
        header = (VERSION, ALGORITHM_CODES[algorithm], m.sender, m.receiver, m.step, g.d, k)
    h = len(header)
    data = np.empty(h + k + kd + kd * kd, dtype="<f8")
    data[:h] = header
    data[h : h + k] = g.var_ids
    data[h + k : h + k + kd] = g.eta
    data[h + k + kd :] = g.info.ravel()
    return _marginal_prefix(h, k, kd) + data.tobytes()  # what cdr.encode writes, without hashing the layout


@lru_cache(maxsize=4096)
def _marginal_prefix(h: int, k: int, kd: int) -> bytes:
    return cdr.data_prefix(marginal_dims(h, k, kd), h + k + kd + kd * kd)


@lru_cache(maxsize=4096)
def marginal_dims(h: int, k: int, kd: int) -> tuple[tuple[str, int, int], ...]:
    """``layout.dim`` of a marginal with a header of ``h`` numbers, ``k`` variables and ``kd`` scalars
    (msg_schemas/marginal.md)."""
    return (("header", h, h), ("var_ids", k, k), ("eta", kd, kd), ("information", kd * kd, kd * kd))


def marginal_size(n_vars: int, d: int, rounds: int = 1) -> int:
    """Bytes of the marginal layout with ``n_vars`` variables of dimension ``d`` (the CDR length; the one
    definition: :func:`dmsmd_ros.core.wire_size.marginal_bytes`)."""
    return marginal_bytes(n_vars, d, rounds)


@dataclass(frozen=True)
class InformationGrowth:
    """Twice the most information the network's measurements can have produced by a step:
    ``bound(t) = 2 (prior + per_step (t + 1))`` on the largest eigenvalue of any belief's or
    marginal's information matrix (``prior``: the largest prior information; ``per_step``:
    the largest step size times the sum over every measurement of the network of the
    largest eigenvalue of its information ``H^T W H``).  A received information matrix
    above it cannot be genuine (rejected as ``implausible``); the factor 2 is a margin
    (genuine traffic stays below half of the bound: ``benchmarks/robustness.md``, "Plausibility bound on
    genuine traffic")."""

    prior: float
    per_step: float

    def bound(self, step: int) -> float:
        return 2.0 * (self.prior + self.per_step * (step + 1))


@dataclass(frozen=True)
class Expect:
    """What a receiving agent accepts on one subscription."""

    algorithm: str
    sender: int
    receiver: int
    d: int
    n_agents: int
    var_ids: tuple[int, ...] | None  # exact variables expected (None: any valid ids)
    semidefinite: bool = False  # BP messages may carry zero information
    growth: InformationGrowth | None = None  # plausibility bound of the information (None: not checked)
    rounds: int = 1  # pooling rounds per step: > 1 expects layout version 2 with rounds 0..rounds-1

    @property
    def version(self) -> int:
        return ROUNDS_VERSION if self.rounds > 1 else VERSION

    @property
    def max_bytes(self) -> int:
        """The largest valid message on this subscription (anything longer is rejected unread)."""
        return marginal_size(len(self.var_ids) if self.var_ids is not None else self.n_agents, self.d, self.rounds)


def _int_or_fail(x: float, what: str, lo: int, hi: int) -> int:
    if not (lo <= x < hi) or x != int(x):
        raise WireError("malformed", f"{what} must be an integer in [{lo}, {hi}), got {x!r}")
    return int(x)


#: the ufunc itself (``ndarray.max`` goes through Python wrappers that cost as much as
#: the work on a marginal's few numbers)
_max = np.maximum.reduce


def _check_information(lam: np.ndarray, expect: Expect, step: int) -> np.ndarray:
    """Symmetric, positive definite (semidefinite for BP messages), within the documented
    limits (``limits.INFORMATION_EIGENVALUE``, ``INFORMATION_CONDITION``) and below the
    plausibility bound of ``expect.growth`` at ``step``; one symmetric eigenvalue solve.  ``lam``
    must be finite (the callers check every value first).  A matrix exactly symmetric (what every
    sender of this package sends: its marginals are symmetrized) is returned as it is when it is
    read-only (a view of received bytes), else copied; one within the tolerance is returned
    symmetrized."""
    scale = 0.0  # max(1, max |lam_ij|), computed only where a check needs it
    if lam.tobytes() != lam.T.tobytes():  # the same bytes: exactly symmetric
        scale = max(1.0, float(_max(np.abs(lam), axis=None)))
        if float(_max(np.abs(lam - lam.T), axis=None)) > 1e-9 * scale:
            raise WireError("asymmetric", "information matrix is not symmetric")
        lam = 0.5 * (lam + lam.T)
    elif lam.flags.writeable:  # a view of a message object the caller still holds: not shared with it
        lam = lam.copy()
    eig, _, err = dsyevd(lam, compute_v=0, lower=1)
    if err != 0:  # pragma: no cover - LAPACK failure on a finite symmetric matrix
        raise WireError("indefinite", "information matrix: eigenvalues did not converge")
    lo, hi = float(eig[0]), float(eig[-1])
    if expect.semidefinite:
        scale = scale or max(1.0, float(_max(np.abs(lam), axis=None)))
        if lo < -1e-9 * scale:
            raise WireError("indefinite", "information matrix has a negative eigenvalue")
    elif lo <= 0:
        raise WireError("indefinite", "information matrix is not positive definite")
    else:
        lo_lim, hi_lim = limits.INFORMATION_EIGENVALUE
        if lo < lo_lim or hi > hi_lim or hi > limits.INFORMATION_CONDITION * lo:
            raise WireError("information_limits", limits.information_problem(lam) or "information out of limits")
    if expect.growth is not None and hi > expect.growth.bound(step):
        raise WireError("implausible", f"information {hi:.3g} at step {step} exceeds {expect.growth.bound(step):.3g}, "
                        "the most the network's measurements can have produced")
    return lam


@dataclass(frozen=True)
class _Layout:
    """What a message on one subscription looks like when every field is as expected (the fast path)."""

    dims: tuple[tuple[str, int, int], ...]
    total: int
    expected: cdr.Layout  # its bytes (dims and total)
    head: int  # header + var_ids numbers
    kd: int
    template: list[float]  # header and var_ids, with 0 in the step (and round) slots
    slots: tuple[int, ...]  # step (and round) positions


def _layout(expect: Expect) -> _Layout | None:
    """The expected layout of ``expect`` (None: any variable ids accepted, no fast path); kept on it."""
    lay = expect.__dict__.get("_layout", False)
    if lay is False:
        lay = None
        if expect.var_ids is not None:
            k = len(expect.var_ids)
            kd = k * expect.d
            h = len(MARGINAL_HEADER_ROUNDS if expect.rounds > 1 else MARGINAL_HEADER)
            dims = marginal_dims(h, k, kd)
            top = [expect.version, ALGORITHM_CODES[expect.algorithm], expect.sender, expect.receiver, 0]
            top += [0, expect.d, k] if expect.rounds > 1 else [expect.d, k]
            total = h + k + kd + kd * kd
            lay = _Layout(dims, total, cdr.layout(dims, total), h + k, kd, [float(x) for x in (*top, *expect.var_ids)],
                          (4, 5) if expect.rounds > 1 else (4,))
        expect.__dict__["_layout"] = lay  # frozen dataclass: a cache beside its fields
    return lay


def _expected_head(f: cdr.MultiArray, dims: tuple[tuple[str, int, int], ...], total: int, template: list[float],
                   slots: tuple[int, ...]) -> tuple[np.ndarray, list[float]] | None:
    """The first checks of every fast path on the fields ``f``: the layout exactly ``dims`` (``total``
    numbers), every value finite and within the magnitude limit, the first ``len(template)`` numbers
    equal to ``template`` but in ``slots`` (the step first, then the round), whose values are returned
    with the data, and the step a valid one.  None when anything differs."""
    data = f.data
    if (f.dims is not dims and f.dims != dims) or f.data_offset != 0 or len(data) != total:
        return None
    if not float(_max(np.abs(data), axis=None)) <= MAX_MAGNITUDE:  # NaN compares false
        return None
    head = data[: len(template)].tolist()
    values = [head[k] for k in slots]
    for k in slots:
        head[k] = 0.0
    if head != template or not (0 <= values[0] < MAX_STEP and values[0] == int(values[0])):
        return None
    return data, values


def _decode_expected(f: cdr.MultiArray, expect: Expect, lay: _Layout | None) -> Message | None:
    """The common case in a few vectorized checks: layout, sizes, header and variable ids exactly as
    ``expect`` says, every value finite and within the magnitude limit, step (and round) valid — what
    every check of the full path accepts; the information matrix then gets the same checks
    (:func:`_check_information`).  None when anything differs (the full path then names the failure)."""
    if lay is None:
        return None
    got = _expected_head(f, lay.dims, lay.total, lay.template, lay.slots)
    if got is None:
        return None
    data, slots = got
    step = slots[0]
    rnd = slots[1] if len(slots) == 2 else 0.0
    if not (0 <= rnd < expect.rounds and rnd == int(rnd)):
        return None
    kd = lay.kd
    step = int(step)
    lam = _check_information(data[lay.head + kd :].reshape(kd, kd), expect, step)
    eta = data[lay.head : lay.head + kd].copy()
    return Message(expect.sender, expect.receiver, step, InfoGaussian.trusted(expect.var_ids, lam, eta, expect.d),
                   int(rnd))


def decode_message(msg: Raw, expect: Expect) -> Message:
    """Validate and decode; raises :class:`WireError` naming the first failed check."""
    lay = _layout(expect)
    f = _fields(msg, None if lay is None else lay.expected)  # read once: the paths below share it
    fast = _decode_expected(f, expect, lay)
    if fast is not None:
        return fast
    data, (header, ids, eta, info), _ = _sections(f, MARGINAL_SECTIONS)
    size = len(MARGINAL_HEADER_ROUNDS if expect.rounds > 1 else MARGINAL_HEADER)
    if len(header) != size:
        other = {len(MARGINAL_HEADER): VERSION, len(MARGINAL_HEADER_ROUNDS): ROUNDS_VERSION}.get(len(header))
        if other is not None and header[0] == other:  # the other layout: a sender with another number of rounds
            raise WireError("version", f"wire version {other}, this agent speaks {expect.version} "
                            f"(rounds = {expect.rounds})")
        raise WireError("malformed", f"header must have {size} numbers, got {len(header)}")
    _check_values(data)
    h = header.tolist()
    rnd = 0
    if expect.rounds > 1:
        rnd_field = h.pop(5)
        if h[0] == ROUNDS_VERSION:
            rnd = _int_or_fail(rnd_field, "round", 0, MAX_STEP)
            if rnd >= expect.rounds:
                raise WireError("round", f"round {rnd}; this network pools rounds 0..{expect.rounds - 1}")
    fields = _expected_fields(h, ids, eta, info, expect)
    if fields is None:  # not what this subscription expects: find the first failed check
        fields = _check_fields(h, ids, eta, info, expect)
    step, var_ids = fields
    kd = len(var_ids) * expect.d
    lam = _check_information(info.reshape(kd, kd), expect, step)
    return Message(expect.sender, expect.receiver, step, InfoGaussian(var_ids, lam, eta.copy(), expect.d), rnd)


def _expected_fields(h: list[float], ids: np.ndarray, eta: np.ndarray, info: np.ndarray,
                     expect: Expect) -> tuple[int, tuple[int, ...]] | None:
    """The common case in one comparison: every header field and variable id exactly as
    ``expect`` says (the checks of :func:`_check_fields` then all pass); None otherwise."""
    want = expect.var_ids
    if want is None or h[:4] != [expect.version, ALGORITHM_CODES[expect.algorithm], expect.sender, expect.receiver]:
        return None
    step = h[4]
    if h[5] != expect.d or h[6] != len(want) or not (0 <= step < MAX_STEP) or step != int(step):
        return None
    kd = len(want) * expect.d
    if len(ids) != len(want) or len(eta) != kd or len(info) != kd * kd or ids.tolist() != list(want):
        return None
    return int(step), want


def _check_fields(h: list[float], ids: np.ndarray, eta: np.ndarray, info: np.ndarray,
                  expect: Expect) -> tuple[int, tuple[int, ...]]:
    """Every header and variable check in order; raises the first that fails."""
    version, code, sender, receiver, step, d, k = h
    version = _int_or_fail(version, "version", 0, MAX_STEP)
    if version != expect.version:
        raise WireError("version", f"wire version {version}, this agent speaks {expect.version}")
    code = _int_or_fail(code, "algorithm", 0, MAX_STEP)
    if code != ALGORITHM_CODES[expect.algorithm]:
        want = ALGORITHM_CODES[expect.algorithm]
        raise WireError("algorithm", f"algorithm code {code}, expected {want} ({expect.algorithm})")
    sender = _int_or_fail(sender, "sender", 0, MAX_STEP)
    receiver = _int_or_fail(receiver, "receiver", 0, MAX_STEP)
    if sender != expect.sender:
        raise WireError("sender_mismatch", f"sender field {sender} on the topic of agent {expect.sender}")
    if receiver != expect.receiver:
        raise WireError("receiver_mismatch", f"receiver field {receiver}, this is agent {expect.receiver}")
    step = _int_or_fail(step, "step", 0, MAX_STEP)
    d = _int_or_fail(d, "d", 1, 16)
    if d != expect.d:
        raise WireError("dimension", f"variable dimension {d}, expected {expect.d}")
    k = _int_or_fail(k, "n_vars", 1, expect.n_agents + 1)
    kd = k * d
    if len(ids) != k or len(eta) != kd or len(info) != kd * kd:
        raise WireError("malformed", f"sections do not fit {k} variables of dimension {d}")
    id_list = ids.tolist()
    if any(v != int(v) or not 0 <= v < expect.n_agents for v in id_list):
        raise WireError("variables", f"variable ids must be integers in [0, {expect.n_agents})")
    var_ids = tuple(int(v) for v in id_list)
    if len(set(var_ids)) != k:
        raise WireError("variables", f"repeated variable ids {var_ids}")
    if expect.var_ids is not None and var_ids != expect.var_ids:
        raise WireError("variables", f"variables {var_ids}, expected {expect.var_ids}")
    return step, var_ids


# ---------------------------------------------------------------------------
# measurements (world -> agent)


def measurement_width(z_width: int) -> int:
    """Numbers per measurement row: ``target, model, z (M), R (M x M)``."""
    return 2 + z_width + z_width * z_width


def encode_measurements(observer: int, step: int, rows: Sequence[Measurement], d: int, z_width: int | None = None
                        ) -> bytes:
    """CDR bytes of the measurement layout (msg_schemas/measurements.md) from :class:`Measurement` rows;
    ``z_width`` (``M``) defaults to the largest measurement dimension of the rows."""
    width = z_width or max((len(m.z) for m in rows), default=d)
    k = len(rows)
    z = np.zeros((k, width))
    cov = np.broadcast_to(np.eye(width), (k, width, width)).copy()
    for r, m in enumerate(rows):
        q = len(m.z)
        z[r, :q] = m.z
        cov[r, :q, :q] = m.noise_cov
    codes = np.array([likelihoods.get(m.model).code for m in rows], dtype=float)
    return encode_measurement_arrays(observer, step, np.array([m.target for m in rows], dtype=float), codes, z, cov,
                                     d)


def encode_measurement_arrays(observer: int, step: int, targets: np.ndarray, codes: np.ndarray, z: np.ndarray,
                              noise_cov: np.ndarray, d: int) -> bytes:
    """The same bytes from arrays: ``targets (k,)``, model ``codes (k,)``, ``z (k, M)`` and ``noise_cov (k, M, M)``
    padded as the scenario pads them (zeros after a model's ``m`` components, identity outside its ``m x m``
    block) — the world's path."""
    k, width = z.shape
    row = measurement_width(width)
    data = np.empty(len(MEASUREMENT_HEADER) + k * row)
    data[:6] = (MEASUREMENT_VERSION, observer, step, d, k, width)
    body = data[6:].reshape(k, row)
    body[:, 0] = targets
    body[:, 1] = codes
    body[:, 2 : 2 + width] = z
    body[:, 2 + width :] = noise_cov.reshape(k, width * width)
    return cdr.encode(measurement_dims(k, row), data)


def measurement_dims(k: int, row: int) -> tuple[tuple[str, int, int], ...]:
    """``layout.dim`` of a measurement message of ``k`` rows of ``row`` numbers (msg_schemas/measurements.md)."""
    return (("header", 6, 6), ("rows", k * row, k * row), ("fields", 0, row))


@dataclass(frozen=True)
class MeasurementExpect:
    """What an agent accepts on its measurement topic: its own measurements, of its neighbours,
    each with the model the scenario gives that edge."""

    observer: int
    models: Mapping[int, str]  # neighbour -> model name
    d: int
    z_width: int

    @classmethod
    def of(cls, scenario: Any, observer: int) -> MeasurementExpect:
        """Agent ``observer``'s expectation in ``scenario`` (a :class:`~dmsmd_ros.core.scenario.Scenario`)."""
        edge = scenario.edge_index
        return cls(observer, {j: scenario.models[edge[(observer, j)]] for j in scenario.neighbors[observer]},
                   scenario.d, scenario.z_width)

    @property
    def max_bytes(self) -> int:
        """The largest valid message: one row per neighbour."""
        k = len(self.models)
        return len(encode_measurement_arrays(0, 0, np.zeros(k), np.zeros(k), np.zeros((k, self.z_width)),
                                             np.zeros((k, self.z_width, self.z_width)), self.d))


@dataclass(frozen=True)
class MeasurementBatch:
    observer: int
    step: int
    rows: tuple[Measurement, ...]


def decode_measurements(msg: Raw, expect: MeasurementExpect) -> MeasurementBatch:
    """Validate and decode one step's measurements; raises :class:`WireError` naming the first failed check."""
    lay = _measurement_layout(expect)
    f = _fields(msg, lay[4])  # read once: the paths below share it
    fast = _decode_expected_measurements(f, expect, lay)
    if fast is not None:
        return fast
    d, width, observer = expect.d, expect.z_width, expect.observer
    row = measurement_width(width)
    data, (header, body, _), f = _sections(f, MEASUREMENT_SECTIONS)
    if len(header) != len(MEASUREMENT_HEADER) or f.dims[2][1] != 0 or f.dims[2][2] != row:
        raise WireError("malformed", f"header of {len(MEASUREMENT_HEADER)} and rows of {row} numbers expected")
    if len(body) % row:
        raise WireError("malformed", "data length does not match the layout")
    _check_values(data)
    version, obs, step, d_msg, n_rows, z_width = header.tolist()
    if _int_or_fail(version, "version", 0, MAX_STEP) != MEASUREMENT_VERSION:
        raise WireError("version", f"wire version {version}, expected {MEASUREMENT_VERSION}")
    obs = _int_or_fail(obs, "observer", 0, MAX_STEP)
    if obs != observer:
        raise WireError("sender_mismatch", f"measurements of agent {obs} on the topic of agent {observer}")
    step = _int_or_fail(step, "step", 0, MAX_STEP)
    if _int_or_fail(d_msg, "d", 1, 16) != d:
        raise WireError("dimension", f"measurement dimension {d_msg}, expected {d}")
    if _int_or_fail(z_width, "z_width", 1, 16) != width:
        raise WireError("dimension", f"measurement width {z_width}, expected {width}")
    n_rows = _int_or_fail(n_rows, "n_rows", 0, 1 << 20)
    if n_rows * row != len(body):
        raise WireError("malformed", f"{n_rows} rows announced, {len(body) // row} present")
    table = body.reshape(n_rows, row)
    fast = _known_rows(table, width, expect, observer, step)
    if fast is not None:
        return MeasurementBatch(observer, step, fast)
    rows = _checked_rows(table, width, expect, observer, step)
    _remember_rows(table, width, expect, rows)
    return MeasurementBatch(observer, step, tuple(rows))


def _measurement_layout(expect: MeasurementExpect) -> tuple[tuple[tuple[str, int, int], ...], int, list[float],
                                                              tuple[int, int], cdr.Layout]:
    """The dims, total length, header template (0 in the step slot), row shape and bytes of the messages
    that ``expect`` accepts with one row per neighbour; kept on it."""
    lay = expect.__dict__.get("_layout")
    if lay is None:
        k, width = len(expect.models), expect.z_width
        row = measurement_width(width)
        template = [float(MEASUREMENT_VERSION), float(expect.observer), 0.0, float(expect.d), float(k), float(width)]
        dims = measurement_dims(k, row)
        lay = (dims, 6 + k * row, template, (k, row), cdr.layout(dims, 6 + k * row))
        expect.__dict__["_layout"] = lay  # frozen dataclass: a cache beside its fields
    return lay


def _decode_expected_measurements(f: cdr.MultiArray, expect: MeasurementExpect,
                                  lay: tuple[tuple[tuple[str, int, int], ...], int, list[float], tuple[int, int],
                                             cdr.Layout]) -> MeasurementBatch | None:
    """The common case in a few vectorized checks: one row per neighbour, the layout and the header
    exactly as ``expect`` says (the step a valid one), the rows' targets, models and covariances
    those of a message accepted before (:func:`_known_rows`), every value finite and within its
    limit — what every check of the full path accepts.  None when anything differs (the full path
    then names the failure)."""
    dims, total, template, shape, _ = lay
    got = _expected_head(f, dims, total, template, (2,))
    if got is None:
        return None
    data, (step,) = got
    step = int(step)
    rows = _known_rows(data[6:].reshape(shape), expect.z_width, expect, expect.observer, step)
    return None if rows is None else MeasurementBatch(expect.observer, step, rows)


@dataclass(frozen=True)
class _KnownRows:
    """Rows whose targets, model codes and noise covariances passed every check before."""

    targets: tuple[int, ...]
    names: tuple[str, ...]
    dims: tuple[int, ...]  # components of each row's model
    covs: tuple[np.ndarray, ...]  # read-only, validated
    padding: np.ndarray  # (rows, width) True where z must be zero
    padded: bool  # padding has a True
    z_checks: tuple[tuple[int, Any], ...]  # (row, model) of the models with their own z check


def _rows_key(table: np.ndarray, width: int) -> bytes:
    return table[:, :2].tobytes() + table[:, 2 + width :].tobytes()


def _known_rows(table: np.ndarray, width: int, expect: MeasurementExpect, observer: int,
                step: int) -> tuple[Measurement, ...] | None:
    """The common case: the same targets, models and covariances as a message accepted before (the world
    sends them every step), so only the measurements themselves are checked, in a few vectorized
    operations; None otherwise (the full checks run)."""
    cache = expect.__dict__.get("_known")
    if not cache:
        return None
    known = cache.get(_rows_key(table, width))
    if known is None:
        return None
    z = table[:, 2 : 2 + width]
    if known.padded and z[known.padding].any():
        return None
    if len(z) and not float(_max(np.abs(z), axis=None)) <= MAX_RELATIVE:  # NaN compares false
        return None
    if known.z_checks and any(model.z_problem(z[r, : known.dims[r]]) is not None for r, model in known.z_checks):
        return None
    z = z.copy()
    z.setflags(write=False)
    return tuple(Measurement(observer, t, step, z[r, :m], cov, name) for r, (t, m, cov, name) in
                 enumerate(zip(known.targets, known.dims, known.covs, known.names, strict=True)))


def _remember_rows(table: np.ndarray, width: int, expect: MeasurementExpect, rows: list[Measurement]) -> None:
    cache = expect.__dict__.setdefault("_known", {})  # frozen dataclass: a cache beside its fields
    if len(cache) >= 64:
        cache.clear()
    dims = tuple(len(m.z) for m in rows)
    padding = np.zeros((len(rows), width), dtype=bool)
    for r, m in enumerate(dims):
        padding[r, m:] = True
    models = [likelihoods.get(m.model) for m in rows]
    z_checks = tuple((r, mdl) for r, mdl in enumerate(models) if type(mdl).z_problem is not PairModel.z_problem)
    cache[_rows_key(table, width)] = _KnownRows(tuple(m.target for m in rows), tuple(m.model for m in rows), dims,
                                                tuple(m.noise_cov for m in rows), padding, bool(padding.any()),
                                                z_checks)


def _checked_rows(table: np.ndarray, width: int, expect: MeasurementExpect, observer: int,
                  step: int) -> list[Measurement]:
    """Every row check in order; raises the first that fails."""
    d = expect.d
    rows = []
    seen = set()
    for r, target, code in zip(table, table[:, 0].tolist(), table[:, 1].tolist(), strict=True):
        if target != int(target) or int(target) not in expect.models:
            raise WireError("not_neighbor", f"measurement of {target}, which is not a neighbour of {observer}")
        target = int(target)
        if target in seen:
            raise WireError("duplicate", f"two measurements of {target} in one step")
        seen.add(target)
        model = likelihoods.BY_CODE.get(int(code)) if code == int(code) else None
        if model is None:
            raise WireError("model", f"measurement of {target}: unknown model code {code!r}")
        if model.name != expect.models[target]:
            raise WireError("model", f"measurement of {target} is {model.name}; the scenario says "
                            f"{expect.models[target]}")
        m = model.z_dim(d)
        z, cov_flat = r[2 : 2 + width], r[2 + width :]
        cov = _noise_covariance(cov_flat, width, m, target)
        if np.any(z[m:] != 0.0):
            raise WireError("malformed", f"measurement of {target}: {model.name} has {m} components, the padding "
                            "must be zero")
        z = z[:m]
        if float(np.abs(z).max()) > MAX_RELATIVE:
            raise WireError("measurement_limits", f"measurement of {target} exceeds {MAX_RELATIVE:g} in magnitude")
        problem = model.z_problem(z)
        if problem is not None:
            raise WireError("measurement_limits", f"measurement of {target}: {problem}")
        rows.append(Measurement(observer, target, step, z.copy(), cov, model.name))
    return rows


#: noise covariances already validated, by their bytes and size: the same R_ij comes with every
#: measurement of an edge, so it is checked once (the arrays handed out are read-only)
_VALID_COVARIANCES: dict[tuple[bytes, int], np.ndarray] = {}


def _noise_covariance(flat: np.ndarray, width: int, m: int, target: int) -> np.ndarray:
    """The ``m x m`` noise covariance of a row (padded to ``width x width`` with the identity)."""
    key = (flat.tobytes(), m)
    cov = _VALID_COVARIANCES.get(key)
    if cov is not None:
        return cov
    full = flat.reshape(width, width)
    pad = np.eye(width)
    pad[:m, :m] = full[:m, :m]
    if not np.array_equal(full, pad):
        raise WireError("malformed", f"noise covariance of {target}: outside its {m}x{m} block it must be the identity")
    cov = full[:m, :m].copy()
    if float(np.abs(cov - cov.T).max()) > 1e-12 * max(1.0, float(np.abs(cov).max())):
        raise WireError("asymmetric", f"noise covariance of {target} is not symmetric")
    problem = limits.covariance_problem(cov)
    if problem is not None:
        reason = "indefinite" if "positive definite" in problem else "noise_limits"
        raise WireError(reason, f"noise covariance of {target}: {problem}")
    cov.setflags(write=False)
    if len(_VALID_COVARIANCES) >= 4096:
        _VALID_COVARIANCES.clear()
    _VALID_COVARIANCES[key] = cov
    return cov


# ---------------------------------------------------------------------------
# estimate, truth, status

_POSE_TEMPLATE = np.zeros(43)  # PoseWithCovariance: position (3), orientation (4), covariance (36)
_POSE_TEMPLATE[6] = 1.0  # identity quaternion, w
_COVARIANCE_INDEX = [np.array([7 + 6 * r + c for r in range(k) for c in range(k)], dtype=np.intp) for k in range(4)]


def encode_estimate(mean: np.ndarray, cov: np.ndarray, stamp, frame_id: str = "map") -> bytes:
    """Own-position estimate as CDR ``PoseWithCovarianceStamped``: x, y (z = 0), identity
    orientation, and the covariance in the 6x6 (x, y, z, rx, ry, rz) block (others 0).
    ``stamp``: a ``builtin_interfaces/Time`` or nanoseconds."""
    if isinstance(stamp, int):
        sec, nanosec = divmod(stamp, 10**9)
    else:
        sec, nanosec = int(stamp.sec), int(stamp.nanosec)
    k = min(3, len(mean))
    values = _POSE_TEMPLATE.copy()
    values[:k] = np.asarray(mean)[:k]
    values[_COVARIANCE_INDEX[k]] = np.asarray(cov)[:k, :k].ravel()
    return cdr.encode_pose_with_covariance_stamped(sec, nanosec, frame_id, values)


def decode_estimate(msg: PoseWithCovarianceStamped | bytes) -> tuple[np.ndarray, np.ndarray]:
    if isinstance(msg, (bytes, bytearray)):
        from rclpy.serialization import deserialize_message

        msg = deserialize_message(bytes(msg), PoseWithCovarianceStamped)
    mu = np.array([msg.pose.pose.position.x, msg.pose.pose.position.y])
    c = np.asarray(msg.pose.covariance, dtype=float).reshape(6, 6)[:2, :2].copy()
    if not (np.all(np.isfinite(mu)) and np.all(np.isfinite(c))):
        raise WireError("non_finite", "NaN or infinity in the estimate")
    return mu, c


def encode_truth(positions: np.ndarray, stamp, frame_id: str = "map") -> PoseArray:
    msg = PoseArray()
    msg.header.stamp = stamp
    msg.header.frame_id = frame_id
    poses = []
    for p in positions:
        pose = Pose()
        pose.position.x = float(p[0])
        pose.position.y = float(p[1]) if len(p) > 1 else 0.0
        pose.orientation.w = 1.0
        poses.append(pose)
    msg.poses = poses
    return msg


def decode_truth(msg: PoseArray) -> np.ndarray:
    return np.array([[p.position.x, p.position.y] for p in msg.poses])


#: seconds between two status messages of an agent or a mapping robot while it waits: no step or
#: pooling round taken for that long (msg_schemas/status.md)
HEARTBEAT_PERIOD = 0.25
#: ... and while it steps, beside the status of every ``status_every`` steps (the world serves from
#: the reported step: with a ``status_every`` above its ``lookahead``, this keeps the steps coming)
STEPPING_HEARTBEAT_PERIOD = 1.0


def heartbeat_period(idle: float) -> float:
    """Seconds between two unforced status messages of a node whose last step or round was ``idle``
    seconds ago."""
    return HEARTBEAT_PERIOD if idle >= HEARTBEAT_PERIOD else STEPPING_HEARTBEAT_PERIOD


def encode_status(name: str, stamp, values: dict[str, object], level: int = 0, message: str = "") -> DiagnosticArray:
    msg = DiagnosticArray()
    msg.header.stamp = stamp
    st = DiagnosticStatus()
    st.level = bytes([level])
    st.name = name
    st.hardware_id = name.rsplit("/", 1)[-1]
    st.message = message
    st.values = [KeyValue(key=str(k), value=str(v)) for k, v in values.items()]
    msg.status = [st]
    return msg


def decode_status(msg: DiagnosticArray) -> dict[str, str]:
    if len(msg.status) != 1:
        raise WireError("malformed", f"status must hold one DiagnosticStatus, got {len(msg.status)}")
    return {kv.key: kv.value for kv in msg.status[0].values}
