"""Read a dmsmd MCAP recording into compact per-role series — from the file alone, without ROS.

The file is scanned linearly (:class:`mcap.stream_reader.StreamReader`, chunk CRCs checked),
so a file without summary or footer — a SIGKILL'd or disk-full recording — is read up to its
last complete record; ``Recording.complete`` tells whether the footer was reached.  Messages
are decoded while they stream (:mod:`dmsmd_ros.ros.interfaces.cdr` and :mod:`dmsmd_ros.ros.interfaces.cdr_read`) and
only the numbers the report needs are kept, so a long run of a large network fits in memory.

A file that is not MCAP, not of the ``ros2`` profile, or holds no dmsmd topics raises
:class:`ReportError` with a message that says which.
"""

from __future__ import annotations

import re
from collections import defaultdict
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

import numpy as np

from ..core.measurements import Measurement
from ..core.scenario import Scenario, ScenarioError, scenario_from_yaml
from ..ros.interfaces import cdr, cdr_read, topics
from ..ros.recording.schemas import ROLE_TYPES

MCAP_MAGIC = b"\x89MCAP0\r\n"
#: marginal header (msg_schemas/marginal.md): version, algorithm, sender, receiver, step, d, k (version 2:
#: version, algorithm, sender, receiver, step, round, d, k)
ALGORITHM_NAMES = {1: "marginal", 2: "full", 3: "gabp", 4: "gabp_online", 5: "cbp"}
_AGENT_TOPIC = re.compile(r"^(/.+)/agent_\d+/(?:estimate|measurements|status|to_\d+)$")
SENSOR_ROLE = topics.sensor_role("")  # the prefix of the sensor inputs' roles


class ReportError(Exception):
    """The file cannot be reported on; the message says why (no traceback is shown)."""


@dataclass
class Estimate:
    stamp_ns: int
    log_ns: int
    mean: np.ndarray  # (2,)
    cov: np.ndarray  # (2, 2)


@dataclass
class Recording:
    path: Path
    complete: bool = False
    problem: str = ""  # why the scan stopped early ("" when complete)
    profile: str = ""
    library: str = ""
    namespace: str = ""
    info: dict[str, str] = field(default_factory=dict)  # the 'dmsmd' metadata record
    end_info: dict[str, str] = field(default_factory=dict)  # the 'dmsmd_end' record
    scenario: Scenario | None = None
    scenario_problem: str = ""
    messages: int = 0
    counts: dict[str, int] = field(default_factory=lambda: defaultdict(int))  # role -> messages
    topics: dict[str, str] = field(default_factory=dict)  # topic -> role
    estimates: dict[int, list[Estimate]] = field(default_factory=lambda: defaultdict(list))
    status: dict[int, list[tuple[int, int, dict[str, str]]]] = field(default_factory=lambda: defaultdict(list))
    truth: np.ndarray | None = None
    algorithm_code: int | None = None
    marginal_bytes: dict[int, int] = field(default_factory=lambda: defaultdict(int))  # step -> bytes
    marginal_count: dict[int, int] = field(default_factory=lambda: defaultdict(int))  # step -> messages
    sent_bytes: dict[int, int] = field(default_factory=lambda: defaultdict(int))  # sender -> marginal bytes
    sent_steps: dict[int, set[int]] = field(default_factory=lambda: defaultdict(set))  # sender -> steps sent
    #: (sender, receiver) -> the (step, round) of each marginal recorded on that topic (losses: report/losses.py)
    received: dict[tuple[int, int], set[tuple[int, int]]] = field(default_factory=lambda: defaultdict(set))
    consensus: dict[int, float] = field(default_factory=dict)  # step -> max mean gap over edges
    #: step -> observer -> the rows of its measurement message, as the agents decode them (checked)
    measurements: dict[int, dict[int, tuple[Measurement, ...]]] = field(default_factory=lambda: defaultdict(dict))
    #: recorded measurement messages that fail the agents' own checks, by reason (left out)
    rejected_measurements: dict[str, int] = field(default_factory=lambda: defaultdict(int))
    #: agent -> its recorded sensor readings (input: sensors) as (input, CDR bytes), in the file's order
    readings: dict[int, list[tuple[str, bytes]]] = field(default_factory=lambda: defaultdict(list))
    world_status: dict[str, str] = field(default_factory=dict)  # the world's latest heartbeat
    markers: int = 0
    bad_messages: int = 0
    first_ns: int | None = None
    last_ns: int | None = None
    _pending: dict[tuple[int, int, int], tuple[tuple[int, ...], np.ndarray, np.ndarray]] = field(
        default_factory=dict, repr=False)
    _measurement_data: list[tuple[int, bytes]] = field(default_factory=list, repr=False)  # checked after the scan

    @property
    def agents(self) -> list[int]:
        ids = set(self.estimates) | set(self.status)
        if self.scenario is not None:
            ids |= set(range(self.scenario.n))
        return sorted(ids)

    @property
    def algorithm(self) -> str:
        if self.algorithm_code in ALGORITHM_NAMES:
            return ALGORITHM_NAMES[self.algorithm_code]  # type: ignore[index]
        for rows in self.status.values():
            for _, _, v in rows:
                if "algorithm" in v:
                    return v["algorithm"]
        return "unknown"


# ---------------------------------------------------------------------------


def bag_file(path: Path) -> Path:
    """The .mcap file of ``path``: the first one of a bag directory, else ``path`` itself (whose reading
    then says what is wrong with it)."""
    if path.is_dir():
        found = sorted(path.glob("*.mcap"))
        return found[0] if found else path
    return path


def says_kind(path: Path, kind: str, ours: re.Pattern[str], others: re.Pattern[str]) -> bool:
    """Whether the recording's ``dmsmd`` metadata say ``kind``, or, where they do not say (a recorder
    started without a scenario), its first dmsmd channel matches ``ours`` before one matches ``others``;
    False on any doubt."""
    from mcap.records import Channel, Metadata
    from mcap.stream_reader import StreamReader

    try:
        with open(bag_file(path), "rb") as stream:
            if stream.read(8) != MCAP_MAGIC:
                return False
            stream.seek(0)
            for r in StreamReader(stream, validate_crcs=False).records:
                if isinstance(r, Metadata) and r.name == "dmsmd" and r.metadata.get("kind"):
                    return r.metadata["kind"] == kind
                if isinstance(r, Channel) and ours.match(r.topic):
                    return True
                if isinstance(r, Channel) and others.match(r.topic):
                    return False
    except Exception:
        return False
    return False


def _mcap_file(path: Path) -> Path:
    if path.is_dir():
        files = sorted(path.glob("*.mcap"))
        if not files:
            raise ReportError(f"{path} is a directory without an .mcap file (not a rosbag2 MCAP bag)")
        return files[0]
    if not path.exists():
        raise ReportError(f"{path} does not exist")
    return path


def read_recording(path: str | Path) -> Recording:
    """Scan one recording (an .mcap file or a rosbag2 bag directory with one)."""
    try:
        from mcap.records import Attachment, Channel, Footer, Header, Message, Metadata, Schema
        from mcap.stream_reader import StreamReader
    except ImportError:
        raise ReportError("reading recordings needs the Python package 'mcap' (pip install mcap)") from None
    f = _mcap_file(Path(path))
    rec = Recording(path=f)
    try:
        stream = open(f, "rb")
    except OSError as exc:
        raise ReportError(f"cannot read {f}: {exc.strerror}") from None
    with stream:
        if stream.read(8) != MCAP_MAGIC:
            raise ReportError(f"{f} is not an MCAP file (no MCAP magic at its start)")
        stream.seek(0)
        schemas: dict[int, Any] = {}
        channels: dict[int, tuple[str, str | None]] = {}  # id -> (topic, role)
        attachments: dict[str, bytes] = {}
        try:
            for r in StreamReader(stream, validate_crcs=True).records:
                if isinstance(r, Message):
                    ch = channels.get(r.channel_id)
                    if ch is not None and ch[1] is not None:
                        _message(rec, ch[0], ch[1], r.log_time, r.data)
                elif isinstance(r, Channel):
                    if r.id not in channels:
                        channels[r.id] = (r.topic, _channel_role(rec, r, schemas))
                elif isinstance(r, Schema):
                    schemas[r.id] = r
                elif isinstance(r, Header):
                    rec.profile, rec.library = r.profile, r.library
                    if r.profile != "ros2":
                        raise ReportError(f"{f} is an MCAP file of profile {r.profile!r}, not a ros2 recording")
                elif isinstance(r, Attachment):
                    attachments[r.name] = r.data
                elif isinstance(r, Metadata):
                    if r.name == "dmsmd":
                        rec.info = dict(r.metadata)
                        rec.namespace = rec.info.get("namespace", rec.namespace)
                    elif r.name == "dmsmd_end":
                        rec.end_info = dict(r.metadata)
                elif isinstance(r, Footer):
                    rec.complete = True
        except ReportError:
            raise
        except Exception as exc:  # untrusted bytes: any failure of the scan ends it, with a reason
            rec.problem = _describe_stop(exc)
    if "scenario.yaml" in attachments:
        try:
            rec.scenario = scenario_from_yaml(attachments["scenario.yaml"], "the stored scenario.yaml")
        except (ScenarioError, TypeError, AttributeError) as exc:
            rec.scenario_problem = f"the stored scenario is invalid: {exc}"
    else:
        rec.scenario_problem = "no scenario stored in the recording"
    _check_measurements(rec)
    if not rec.topics:
        what = f"{len(channels)} channels" if channels else "no channels"
        if rec.problem and not channels:
            raise ReportError(f"{f}: nothing readable ({rec.problem})")
        raise ReportError(f"{f} holds no dmsmd recording ({what}; no <ns>/agent_<i>/... topics)")
    if rec.messages == 0:
        raise ReportError(f"{f}: no dmsmd messages readable" + (f" ({rec.problem})" if rec.problem else ""))
    return rec


def _describe_stop(exc: Exception) -> str:
    name = type(exc).__name__
    if name == "EndOfFile":
        return ("the file ends without a footer or summary (the recording was killed, or the disk filled up); "
                "everything up to its last complete record was read")
    if name == "CRCValidationError":
        return f"a chunk fails its CRC check ({exc})"
    if name == "ZstdError" or "lz4" in type(exc).__module__:
        return f"a chunk does not decompress ({exc})"
    return f"unreadable data ({name}: {exc})"


def _channel_role(rec: Recording, ch: Any, schemas: dict[int, Any]) -> str | None:
    ns = rec.namespace
    if not ns:
        m = _AGENT_TOPIC.match(ch.topic)
        if m is None:
            return None
        ns = rec.namespace = m.group(1)
    role = topics.parse(ns, ch.topic)
    if role is None:
        return None
    schema = schemas.get(ch.schema_id)
    type_name = schema.name if schema is not None else ""
    if ch.message_encoding != "cdr" or type_name != ROLE_TYPES[role.role]:
        return None  # same name, different content: not ours
    rec.topics[ch.topic] = role.role
    return role.role


def _message(rec: Recording, topic: str, role_name: str, log_ns: int, data: bytes) -> None:
    role = topics.parse(rec.namespace, topic)
    assert role is not None
    rec.messages += 1
    rec.counts[role_name] += 1
    rec.first_ns = log_ns if rec.first_ns is None else min(rec.first_ns, log_ns)
    rec.last_ns = log_ns if rec.last_ns is None else max(rec.last_ns, log_ns)
    try:
        if role_name == "marginal":
            _marginal(rec, role.agent, role.receiver, data)  # type: ignore[arg-type]
        elif role_name == "estimate":
            e = cdr_read.pose_with_covariance_stamped(data)
            rec.estimates[role.agent].append(  # type: ignore[index]
                Estimate(e.header.stamp_ns, log_ns, e.position[:2].copy(), e.covariance[:2, :2].copy()))
        elif role_name == "status":
            h, st = cdr_read.diagnostic_array(data)
            if st and "step" in st[0].values:
                rec.status[role.agent].append((h.stamp_ns, int(st[0].values["step"]), st[0].values))  # type: ignore
        elif role_name == "measurements":
            rec._measurement_data.append((role.agent, bytes(data)))  # type: ignore[arg-type]
        elif role_name.startswith(SENSOR_ROLE):
            rec.readings[role.agent].append((role_name[len(SENSOR_ROLE):], bytes(data)))  # type: ignore[index]
        elif role_name == "world_status":
            _, st = cdr_read.diagnostic_array(data)
            if st:
                rec.world_status = dict(st[0].values)
        elif role_name == "ground_truth":
            rec.truth = cdr_read.pose_array(data)[1][:, :2]
        elif role_name == "markers":
            rec.markers += 1
    except (cdr_read.CdrReadError, cdr.CdrError, ValueError, IndexError):
        rec.bad_messages += 1


def _sections(data: bytes, n: int) -> list[np.ndarray]:
    f = cdr.decode(data)
    if len(f.dims) != n:
        raise ValueError("unexpected layout")
    out, k = [], 0
    for _, size, _ in f.dims:
        out.append(f.data[k : k + size])
        k += size
    return out


def _marginal(rec: Recording, sender: int, receiver: int, data: bytes) -> None:
    header, ids, eta, info = _sections(data, 4)
    if len(header) == 8:  # version 2 (pooling rounds): the round after the step (msg_schemas/marginal.md)
        code, step, rnd, d, k = int(header[1]), int(header[4]), int(header[5]), int(header[6]), int(header[7])
    else:
        code, step, rnd, d, k = int(header[1]), int(header[4]), 0, int(header[5]), int(header[6])
    rec.algorithm_code = code
    rec.marginal_bytes[step] += len(data)
    rec.marginal_count[step] += 1
    rec.sent_bytes[sender] += len(data)
    rec.sent_steps[sender].add(step)
    rec.received[(sender, receiver)].add((step, rnd))
    if code not in (1, 2):  # BP messages are not beliefs: no consensus gap
        return
    kd = k * d
    var_ids = tuple(int(v) for v in ids)
    lam = info.reshape(kd, kd)
    key = (min(sender, receiver), max(sender, receiver), step)
    other = rec._pending.pop(key, None)
    if other is None:
        rec._pending[key] = (var_ids, eta.copy(), lam.copy(), d)  # type: ignore[assignment]
        return
    gap = _mean_gap(other, (var_ids, eta, lam, d))
    if gap is not None:
        rec.consensus[step] = max(rec.consensus.get(step, 0.0), gap)


def _moments_on(var_ids: tuple[int, ...], eta: np.ndarray, lam: np.ndarray, d: int,
                keep: tuple[int, ...]) -> np.ndarray:
    mu = np.linalg.solve(lam, eta)
    idx = np.concatenate([np.arange(var_ids.index(v) * d, var_ids.index(v) * d + d) for v in keep])
    return mu[idx]


def _mean_gap(a: tuple, b: tuple) -> float | None:
    shared = tuple(sorted(set(a[0]) & set(b[0])))
    if not shared:
        return None
    try:
        ma = _moments_on(a[0], a[1], a[2], a[3], shared)
        mb = _moments_on(b[0], b[1], b[2], b[3], shared)
    except np.linalg.LinAlgError:
        return None
    return float(np.max(np.abs(ma - mb)))


def _check_measurements(rec: Recording) -> None:
    """Every recorded measurement message through the agents' own check
    (:func:`dmsmd_ros.ros.interfaces.wire.decode_measurements` against the stored scenario): what an agent
    rejects (NaN, a negative range, a bearing outside (-pi, pi], a target that is not a neighbour,
    another model than the scenario's, ...) is counted by reason and left out, so the report treats
    it as missing.  Without a scenario of the estimation kind nothing can be checked: none is used."""
    data, rec._measurement_data = rec._measurement_data, []
    sc = rec.scenario
    if not isinstance(sc, Scenario):
        return
    from ..ros.interfaces import wire

    expects: dict[int, wire.MeasurementExpect] = {}
    for observer, raw in data:
        if not 0 <= observer < sc.n:
            rec.rejected_measurements["not_in_scenario"] += 1
            continue
        expect = expects.get(observer)
        if expect is None:
            expect = expects[observer] = wire.MeasurementExpect.of(sc, observer)
        try:
            batch = wire.decode_measurements(raw, expect)
        except ValueError as exc:  # WireError, with its reason
            rec.rejected_measurements[getattr(exc, "reason", "malformed")] += 1
            continue
        rec.measurements[batch.step][observer] = batch.rows
