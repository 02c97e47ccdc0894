"""The ``recorder`` executable and the driver's recording node: every dmsmd topic to one MCAP file.

In the single-process driver the recorder takes what the driver's own nodes publish from a
tap on their publishers (:mod:`.tap`: no DDS reader, log time = publish time = the system clock
at publishing).  Otherwise (the ``recorder`` executable, and any topic of the namespace that
is not tapped) it finds the topics by name (:func:`dmsmd_ros.ros.interfaces.topics.parse`),
polling the ROS graph, and subscribes to each with a raw subscription: marginals,
measurements and estimates are CDR bytes already, so they go to the file without ever being
decoded.  Like ``ros2 bag record`` it asks for the QoS the publishers offer (reliable when all
are, transient local when all are — the latched ground truth) and stores what they offered.
The subscriptions sit on a second node that no executor spins; a timer takes their messages in
batches every ``take_period`` (a callback per message through the driver's executor would cost
more than the recording itself) and hands them to the file's writer: a child process by default
(:mod:`.mcap_process`, so the MCAP work runs on another core), or a thread of this process
(``writer_process:=false``; :mod:`.mcap_file`).  The recorder also writes a
``visualization_msgs/MarkerArray`` (true positions, estimates, covariance ellipses:
msg_schemas/markers.md) at ``marker_rate`` Hz to the file and to ``<ns>/viz/markers``, and
stores the scenario in the file, so a recording is self-contained.

The file follows the ros2 MCAP profile as rosbag2 Jazzy writes it (docs/recording.md; "Recording and
reports"): profile ``ros2``; schemas ``ros2msg`` with the full definition text
(:mod:`.schemas`); message encoding ``cdr``; channel metadata ``offered_qos_profiles`` and
``topic_type_hash``; log time = DDS reception time and publish time = DDS source time, in ns
of the system clock; chunk compression zstd (or lz4, none); on close the ``rosbag2`` metadata
record, summary, statistics and indexes.  Extra records: the attachment ``scenario.yaml`` and
the metadata ``dmsmd`` (namespace, source, versions) at the start, ``dmsmd_end`` (counts) at
the end.

An output path ending in ``.mcap`` is one file; any other path is a rosbag2 bag directory
(``<dir>/<dir>_0.mcap`` and ``metadata.yaml`` version 9, written on close).  Faults: see
:mod:`.mcap_file` (SIGKILL, full disk) — the executable exits 0 after a clean stop, 1 when the
file could not be completed, 2 on bad parameters or an unwritable path.

The recorder records the namespace it is in (``/dmsmd`` unless remapped with ``-r __ns:=/x``):
the node is ``<namespace>/recorder``.  On SIGINT or SIGTERM it finishes the file and exits 0.

Example (start it before the network; ``ros2 run dmsmd_ros recorder`` on a ROS install)::

    recorder --ros-args -p output:=runs/ring.mcap -p scenario:=ring8 -p exit_when_done:=true
"""

from __future__ import annotations

import importlib
import os
import socket
import sys
import threading
import time
from dataclasses import dataclass
from pathlib import Path
from typing import Any

os.environ.setdefault("ROS_AUTOMATIC_DISCOVERY_RANGE", "LOCALHOST")

import numpy as np
import rclpy
from rclpy.node import Node
from rclpy.qos import DurabilityPolicy, HistoryPolicy, QoSProfile, ReliabilityPolicy

from ... import __version__
from ...core.scenario import Scenario, ScenarioError, dump_scenario, load_scenario
from ...mapping.scenario import MappingScenario, dump_mapping_scenario, load_mapping_scenario
from ..conventions.params import BOOL, DBL, INT, STR, ParameterTable, ReplacedParameterError, declare_all
from ..conventions.params import describe as _desc
from ..conventions.scenario_files import ScenarioNotFound, resolve
from ..interfaces import cdr_read, topics
from . import bag_metadata, markers, schemas
from .mcap_file import COMPRESSIONS, FileStats, McapFile, RecordingError, describe_os_error
from .mcap_process import McapFileProcess
from .output import Output, RecorderError, default_output, resolve_output
from .tap import PublisherTap

RECORDING_FORMAT = "1"

RECORDER_PARAMETERS: ParameterTable = {
    "output": ("", _desc("MCAP file (name ends in .mcap) or rosbag2 bag directory (any other name); "
                         "default dmsmd_<UTC time>.mcap in the current directory", STR)),
    "scenario": ("", _desc("scenario of the run (an installed one's name or a YAML file; of the estimation network "
                           "or of the mapping robots), stored in the recording (the report needs it for the "
                           "centralized reference)", STR)),
    "data_dir": ("", _desc("a recorded mapping scenario: the directory its relative source.path is resolved against "
                           "(default: $DMSMD_DATA_DIR, else the scenario file's directory)", STR)),
    "compression": ("zstd", _desc("chunk compression: zstd | lz4 | none", STR)),
    "chunk_size": (1 << 20, _desc("uncompressed bytes per chunk", INT, int_range=(4096, 2**31 - 1))),
    "flush_interval": (1.0, _desc("close the chunk in progress at least this often (s): what a SIGKILL can lose",
                                  DBL, float_range=(0.01, 3600.0))),
    "marker_rate": (10.0, _desc("MarkerArray messages per second (0: only one at the end)", DBL,
                                float_range=(0.0, 1000.0))),
    "ellipse_sigma": (2.0, _desc("covariance ellipses at this many standard deviations", DBL,
                                 float_range=(0.1, 10.0))),
    "discovery_period": (0.5, _desc("look for new dmsmd topics this often (s); 10 times less often once every topic "
                                    "of the scenario is recorded", DBL, float_range=(0.01, 60.0))),
    "qos_depth": (1000, _desc("history depth of the recording subscriptions", INT, int_range=(1, 1000000))),
    "take_period": (0.02, _desc("take the arrived messages this often (s); qos_depth must hold what arrives "
                                "in between", DBL, float_range=(0.001, 10.0))),
    "writer_process": (True, _desc("write the file from a child process (on another core) instead of a thread of "
                                   "this one; the fault behaviour is the same", BOOL)),
    "exit_when_done": (False, _desc("stop once every agent of the scenario has reported finished (or exited), or "
                                    "once the world (or player) has left after the run; without a scenario only the "
                                    "latter (the landmark robots: the player leaves once every robot has finished)",
                                    BOOL)),
}


# ---------------------------------------------------------------------------
# the node


def _message_class(type_name: str):
    pkg, ns, name = schemas.split_type(type_name)
    return getattr(importlib.import_module(f"{pkg}.{ns}"), name)


def _type_hash_text(info: Any, type_name: str) -> str:
    h = getattr(info, "topic_type_hash", None)
    value = getattr(h, "value", b"")
    if getattr(h, "version", -1) == 1 and value and any(value):
        return f"RIHS01_{value.hex()}"
    return schemas.type_hash(type_name)


def _request_qos(offers: list[Any], depth: int) -> QoSProfile:
    """What ``ros2 bag record`` asks for: reliable / transient local only when every publisher offers it."""
    reliable = bool(offers) and all(q.reliability == ReliabilityPolicy.RELIABLE for q in offers)
    latched = bool(offers) and all(q.durability == DurabilityPolicy.TRANSIENT_LOCAL for q in offers)
    return QoSProfile(history=HistoryPolicy.KEEP_LAST, depth=depth,
                      reliability=ReliabilityPolicy.RELIABLE if reliable else ReliabilityPolicy.BEST_EFFORT,
                      durability=DurabilityPolicy.TRANSIENT_LOCAL if latched else DurabilityPolicy.VOLATILE)


@dataclass
class _Recorded:
    """One recorded topic: its subscription (on the reader node), channel key and role."""

    sub: Any
    key: int
    role: topics.TopicRole
    publishers: int  # publishers seen when it was made (wait_until_matched)
    last_seq: int | None = None
    taken: int = 0

    @property
    def kind(self) -> int:
        return _KINDS.get(self.role.role, 0)


_ESTIMATE, _STATUS, _TRUTH = 1, 2, 3
_KINDS = {"estimate": _ESTIMATE, "status": _STATUS, "robot_status": _STATUS, "ground_truth": _TRUTH}
#: topics recorded only once their receiver subscribes (RecorderNode._has_other_subscriber)
_TO_RECEIVER = ("marginal", "measurements", "map_marginal", "scan", "pose", "landmark_marginal", "landmark_sightings")


def _count(sc: Scenario | MappingScenario) -> int:
    """Agents (robots) of a scenario."""
    return sc.n_robots if isinstance(sc, MappingScenario) else sc.n


def load_any_scenario(path: str, data_dir: str = "") -> Scenario | MappingScenario:
    """A localization scenario, or a mapping scenario (a file with the key ``dmsmd_mapping``; a recorded log's
    relative ``source.path`` against ``data_dir`` when given)."""
    from ...core import yamlio

    try:
        data = yamlio.load_file(Path(path), f"scenario file {path!r}")
    except yamlio.YamlError as exc:
        raise ScenarioError(str(exc)) from None
    if isinstance(data, dict) and "dmsmd_mapping" in data:
        if data_dir and not Path(data_dir).expanduser().is_dir():
            raise ScenarioError(f"parameter data_dir: {data_dir!r} is not a directory")
        return load_mapping_scenario(path, data_dir or None)
    return load_scenario(path)


def _never_called(_: bytes) -> None:  # the reader node is not spun: messages are taken by _drain
    pass


def _log_time(item: tuple[int, int, int, bytes]) -> int:
    return item[1]


def _finished(raw: bytes) -> bool:
    try:
        _, st = cdr_read.diagnostic_array(raw)
    except cdr_read.CdrReadError:
        return False
    return bool(st) and st[0].values.get("finished") == "True"


MARKER_QOS = QoSProfile(history=HistoryPolicy.KEEP_LAST, depth=10, reliability=ReliabilityPolicy.RELIABLE,
                        durability=DurabilityPolicy.VOLATILE)


class RecorderNode(Node):
    """Records the namespace it is in.  The driver passes ``scenario`` and a resolved ``output`` directly."""

    def __init__(
        self,
        *,
        node_name: str = "recorder",
        namespace: str = topics.DEFAULT_NAMESPACE,
        scenario: Scenario | None = None,
        output: Output | None = None,
        source: str = "recorder",
        parameter_overrides: list[rclpy.parameter.Parameter] | None = None,
        context: rclpy.context.Context | None = None,
        lightweight: bool = False,
        tap: PublisherTap | None = None,
        kind: str = "",
    ) -> None:
        super().__init__(node_name, namespace=namespace, context=context, parameter_overrides=parameter_overrides,
                         start_parameter_services=not lightweight, enable_rosout=not lightweight)
        #: the run's kind in the metadata when no scenario tells it (``landmarks``: the landmark robots' driver)
        self.kind = kind
        try:
            self.params = p = declare_all(self, RECORDER_PARAMETERS)
        except ReplacedParameterError as exc:
            raise RecorderError(str(exc)) from None
        self.ns = self.get_namespace()  # what it records: the dmsmd topics of its own namespace
        if p["compression"] not in COMPRESSIONS:
            raise RecorderError(f"parameter compression {p['compression']!r}: use one of {', '.join(COMPRESSIONS)}")
        if scenario is None and p["scenario"]:
            try:
                scenario = load_any_scenario(str(resolve(p["scenario"], mapping=True)), p["data_dir"])
            except (ScenarioError, ScenarioNotFound) as exc:
                raise RecorderError(f"parameter scenario: {exc}") from None
        self.scenario = scenario
        self.output = output if output is not None else resolve_output(p["output"] or default_output())
        self._take_lock = threading.Lock()  # the writer thread takes; close() and wait_until_matched too
        self._drained_last = False
        self._recording_subs: list[_Recorded] = []
        try:
            writer = McapFileProcess if p["writer_process"] else McapFile
            self.file = writer(self.output.mcap, compression=p["compression"], chunk_size=int(p["chunk_size"]),
                               flush_interval=float(p["flush_interval"]), library=f"dmsmd_ros {__version__}",
                               final_metadata=self._final_records)
        except RecordingError as exc:
            raise RecorderError(str(exc)) from None
        self.source = source
        self.started_ns = time.time_ns()
        self.closed = False
        self.stats: FileStats | None = None
        self._error_logged = False
        self._subs: dict[str, int] = {}
        self.lost = 0  # messages a subscription's history dropped before they were taken
        # the recording subscriptions live on a node that no executor spins: a timer takes their
        # messages in batches, which costs far less than one executor callback per message
        self._reader = Node(f"{node_name}_reader", namespace=self.ns, context=context,
                            start_parameter_services=False, enable_rosout=False)
        self._ignored: set[str] = set()
        self._latest_estimate: dict[int, bytes] = {}
        self._estimates_changed = False
        self._truth_raw: bytes | None = None
        self._truth: np.ndarray | None = None
        self._finished: set[int] = set()
        self._started: set[int] = set()  # agents whose status or estimate has arrived
        self.defer_marginals = source != "simulate"
        self._done_at: float | None = None
        self._world_seen = False
        self.done = False
        self._ticks = 0
        self.tap = tap
        self._tapped: list[tuple[int, int, int | None]] = []  # tap topic index -> (channel key, kind, agent)
        self._tapped_names: dict[str, int] = {}  # topic -> how many of the driver's publishers it has
        self._tap_keys: dict[str, int] = {}  # tapped topic -> channel key
        self.foreign_topics: set[str] = set()  # tapped topics that have a publisher outside the driver

        try:
            self._write_header_records()
            if tap is not None:
                self._bind_tapped_topics()
            self._pub_markers = self.create_publisher(_message_class(schemas.ROLE_TYPES["markers"]),
                                                      topics.markers(topics.RELATIVE), MARKER_QOS)
            self._marker_key = self._channel(topics.markers(self.ns), schemas.ROLE_TYPES["markers"],
                                             [bag_metadata.qos_dict(MARKER_QOS)], "")
            self.discover()
        except BaseException:
            self.closed = self._drained_last = True
            if tap is not None:
                tap.close()
            self.file.close()
            raise
        self.create_timer(float(p["discovery_period"]), self._tick)
        self.create_timer(float(p["take_period"]), self._take_tick)
        # until every topic of the scenario is subscribed, look 50 times a second: the world sends an
        # agent its first measurements as soon as the agent reports, which can be very soon after
        # its subscription appears
        self._fast_discovery = self.create_timer(0.02, self._discover_fast) if self._expected() else None
        if float(p["marker_rate"]) > 0:
            self.create_timer(1.0 / float(p["marker_rate"]), self._marker_tick)
        if scenario is None and not kind:
            self.get_logger().warning("no scenario given (parameter scenario): the recording will not hold it, and "
                                      "the report cannot compute the centralized reference")
        self.get_logger().info(f"recording {self.ns} to {self.output} ({p['compression']})")

    # ---- records -------------------------------------------------------------
    def _write_header_records(self) -> None:
        sc = self.scenario
        mapping = isinstance(sc, MappingScenario)
        info = {
            "format": RECORDING_FORMAT,
            # without a scenario the recorder cannot know yet: the report tells by the topics
            "kind": ("mapping" if mapping else "localization") if sc is not None else self.kind,
            "namespace": self.ns,
            "source": self.source,
            "dmsmd_ros_version": __version__,
            "started_ns": str(self.started_ns),
            "host": socket.gethostname(),
            "scenario_name": sc.name if sc is not None else "",
            "agents": str(_count(sc)) if sc is not None else "",
        }
        if sc is not None:
            text = dump_mapping_scenario(sc) if mapping else dump_scenario(sc)
            self.file.add_attachment("scenario.yaml", "application/yaml", text.encode("utf-8"))
        self.file.add_metadata("dmsmd", info)

    def _channel(self, topic: str, type_name: str, qos: list[dict[str, Any]], type_hash: str) -> int:
        try:
            text, _ = schemas.schema_text(type_name)
        except schemas.SchemaNotFoundError as exc:
            raise RecorderError(str(exc)) from None
        return self.file.add_channel(topic, type_name, text, qos, bag_metadata.qos_yaml(qos),
                                     type_hash or schemas.type_hash(type_name))

    def _final_records(self, stats: FileStats) -> list[tuple[str, dict[str, str]]]:
        info = bag_metadata.bag_info(self.output.mcap.name, self._topic_infos(stats), stats.first_ns, stats.last_ns)
        return [
            ("dmsmd_end", {"messages": str(stats.messages), "dropped": str(stats.dropped), "lost": str(self.lost),
                           "foreign_topics": ",".join(sorted(self.foreign_topics)), "ended_ns": str(time.time_ns())}),
            ("rosbag2", {"serialized_metadata": bag_metadata.serialized_metadata(info)}),
        ]

    @staticmethod
    def _topic_infos(stats: FileStats) -> list[bag_metadata.TopicInfo]:
        return [bag_metadata.TopicInfo(c.topic, c.type_name, c.qos, c.type_hash, c.count) for c in stats.channels]

    # ---- discovery -----------------------------------------------------------
    def discover(self) -> int:
        """Subscribe to every new dmsmd topic of the namespace that has a publisher; returns how many."""
        added = 0
        for name, types in self.get_topic_names_and_types():
            if name in self._tapped_names:
                self._check_foreign_publishers(name)
                continue
            if name in self._subs or name in self._ignored:
                continue
            role = topics.parse(self.ns, name)
            if role is None or role.role == "markers":
                continue
            expected = schemas.ROLE_TYPES[role.role]
            if expected not in types:
                self._ignored.add(name)
                self.get_logger().warning(f"not recording {name}: type {types}, expected {expected}")
                continue
            infos = self.get_publishers_info_by_topic(name)
            if not infos:
                continue  # only subscribers so far: wait for a publisher's QoS offer
            if role.role in _TO_RECEIVER and not self._has_other_subscriber(name):
                continue  # see _has_other_subscriber
            if role.role in ("marginal", "map_marginal") and self.defer_marginals and role.agent not in self._started:
                continue  # see _has_other_subscriber
            self._subscribe(name, role, expected, infos)
            added += 1
        return added

    def _bind_tapped_topics(self) -> None:
        """A channel per topic of the publishers tapped since the last call (what its publishers
        offer, as DDS reports it): at start, and whenever a publisher was tapped later."""
        keys = self._tap_keys
        for t in self.tap.topics[len(self._tapped):]:  # type: ignore[union-attr]
            role = topics.parse(self.ns, t.name)  # None: not a dmsmd topic of this namespace
            if t.name not in keys:
                infos = self.get_publishers_info_by_topic(t.name)
                offers = [i.qos_profile for i in infos] or [t.qos]
                keys[t.name] = self._channel(t.name, t.type_name, [bag_metadata.qos_dict(q) for q in offers],
                                             _type_hash_text(infos[0], t.type_name) if infos else "")
            self._tapped.append((keys[t.name], _KINDS.get(role.role, 0) if role else 0, role.agent if role else None))
            self._tapped_names[t.name] = self._tapped_names.get(t.name, 0) + 1

    def _check_foreign_publishers(self, name: str) -> None:
        if name not in self.foreign_topics and self.count_publishers(name) > self._tapped_names[name]:
            self.foreign_topics.add(name)
            self.get_logger().warning(f"{name} has a publisher outside this process: its messages are not recorded "
                                      "(the driver records what its own nodes publish; the recorder executable "
                                      "records from outside)")

    def _has_other_subscriber(self, name: str) -> bool:
        """Agents start sending to a neighbour, and the world to an agent, once *a* subscription
        has matched; the recorder must never be that subscription, or a message could go out before
        its real receiver listens (and the run would differ from an unrecorded one).  So
        measurements are recorded once another node subscribes to them, and — when the recorder
        joins a running network (``defer_marginals``, the standalone recorder) — agent i's
        marginals once agent i has started (its first status or estimate is in): the first
        marginals of a multi-process run may then be missing from the file.  In the driver every
        subscription exists and has matched before anything is sent, so nothing is missed."""
        mine = {(nd.get_name(), nd.get_namespace()) for nd in (self, self._reader)}
        return any((s.node_name, s.node_namespace) not in mine for s in self.get_subscriptions_info_by_topic(name))

    def _subscribe(self, name: str, role: topics.TopicRole, type_name: str, infos: list[Any]) -> None:
        offers = [i.qos_profile for i in infos]
        key = self._channel(name, type_name, [bag_metadata.qos_dict(q) for q in offers],
                            _type_hash_text(infos[0], type_name))
        self._subs[name] = key
        # made on the reader node, which no executor spins: _drain takes the messages in batches
        sub = self._reader.create_subscription(_message_class(type_name), name, _never_called,
                                               _request_qos(offers, int(self.params["qos_depth"])), raw=True)
        self._recording_subs.append(_Recorded(sub, key, role, len(infos)))

    # ---- taking messages -------------------------------------------------------
    def _take(self, rs: _Recorded, batch: list[tuple[int, int, int, bytes]]) -> int:
        """Move every message waiting in ``rs``'s subscription to ``batch`` as (key, log, publish, data):
        log time = DDS reception time, publish time = DDS source time (what rosbag2 stores)."""
        sub = rs.sub
        take, msg_type, key, append = sub.handle.take_message, sub.msg_type, rs.key, batch.append
        last, lost, taken, kind = rs.last_seq, 0, 0, rs.kind
        with sub.handle:
            while True:
                got = take(msg_type, True)
                if got is None:
                    break
                raw, info = got
                t = info["received_timestamp"] or time.time_ns()
                append((key, t, info["source_timestamp"] or t, raw))
                seq = info["publication_sequence_number"]
                if seq is not None:
                    if last is not None and seq > last + 1:
                        lost += seq - last - 1  # the subscription's history overflowed
                    last = seq
                taken += 1
                if kind:
                    self._noticed(kind, rs.role.agent, raw)
        rs.last_seq = last
        rs.taken += taken
        self.lost += lost
        return taken

    def _noticed(self, kind: int, agent: int | None, raw: bytes) -> None:
        """What the recorder itself uses: estimates (markers), who started and finished, the truth."""
        if kind == _ESTIMATE:
            self._latest_estimate[agent] = raw  # type: ignore[index]
            self._estimates_changed = True
            self._started.add(agent)  # type: ignore[arg-type]
        elif kind == _STATUS:
            self._started.add(agent)  # type: ignore[arg-type]
            if self.params["exit_when_done"] and _finished(raw):
                self._finished.add(agent)  # type: ignore[arg-type]
        elif kind == _TRUTH:
            self._truth_raw, self._truth = raw, None

    def _take_tapped(self, batch: list[tuple[int, int, int, bytes]]) -> None:
        """Move what the tapped publishers published since the last take to ``batch``."""
        if len(self._tapped) < len(self.tap.topics):  # type: ignore[union-attr]
            self._bind_tapped_topics()
        tapped, append = self._tapped, batch.append
        for index, t, raw in self.tap.take():  # type: ignore[union-attr]
            key, kind, agent = tapped[index]
            append((key, t, t, raw))
            if kind:
                self._noticed(kind, agent, raw)

    def _collect(self) -> list[tuple[int, int, int, bytes]]:
        """Every message that has arrived, in arrival order (as a callback per message would have
        written them)."""
        batch: list[tuple[int, int, int, bytes]] = []
        if self.tap is not None:
            self._take_tapped(batch)
        for rs in list(self._recording_subs):  # discovery may add one meanwhile (main thread)
            self._take(rs, batch)
        if self._recording_subs:
            batch.sort(key=_log_time)
        return batch

    def collect(self) -> list[tuple[int, int, int, bytes]]:
        """What has arrived, as (key, log time, publish time, data): taken every ``take_period`` by
        a timer, and once more by close() (the driver stops its executor right after the last step).
        Taking them in the executor's thread is cheaper than in the writer thread: there the bursts
        would keep the executor waiting for the GIL."""
        with self._take_lock:
            if self._drained_last:
                return []
            try:
                return self._collect()
            except Exception:  # the context is already shut down (Ctrl-C): nothing more to take
                return []

    def drain(self) -> int:
        """Record what has arrived now; returns how many."""
        batch = self.collect()
        if batch:
            self.file.put_many(batch)
        return len(batch)

    def _take_tick(self) -> None:
        if not self.closed:
            self.drain()

    def wait_until_matched(self, timeout: float = 5.0) -> bool:
        """Block until every subscription has matched the publishers it was made for (DDS matches
        asynchronously, even in one process), and the latched ground truth is in.  The driver calls
        this before it starts spinning, so the first messages of a run are recorded too."""
        end = time.monotonic() + timeout
        while True:
            pending = [rs for rs in self._recording_subs if rs.sub.get_publisher_count() < rs.publishers]
            if not pending:
                break
            if time.monotonic() > end:
                self.get_logger().warning(f"{len(pending)} recording subscriptions have not matched their "
                                          f"publishers after {timeout:g} s; their first messages may be missing")
                return False
            time.sleep(0.002)
        latched = [rs for rs in self._recording_subs
                   if rs.sub.qos_profile.durability == DurabilityPolicy.TRANSIENT_LOCAL]
        batch: list[tuple[int, int, int, bytes]] = []
        while latched and time.monotonic() < end:  # sent to a late joiner after matching
            with self._take_lock:  # (the writer thread may be the one that takes it)
                latched = [rs for rs in latched if not (self._take(rs, batch) or rs.taken)]
            time.sleep(0.002)
        for item in batch:
            self.file.put(*item)
        return True

    def _expected(self) -> int:
        """How many topics of the scenario are not subscribed yet (0 without a scenario)."""
        sc = self.scenario
        if sc is None:
            return 0
        if isinstance(sc, MappingScenario):
            names = [topics.floor_plan(self.ns)] if sc.recording is None else []  # a log has no true floor plan
            for i in range(sc.n_robots):
                names += [topics.robot_scan(self.ns, i), topics.robot_pose(self.ns, i), topics.robot_status(self.ns, i),
                          topics.robot_verification(self.ns, i)]
                names += [topics.map_marginal(self.ns, i, j) for j in sc.layout.neighbors[i]]
            return sum(1 for n in names if n not in self._subs and n not in self._tapped_names)
        # the world's latched heartbeat carries the seed the report regenerates missed measurements from
        names = [topics.ground_truth(self.ns), topics.world_status(self.ns)]
        for i in range(sc.n):
            names += [topics.measurements(self.ns, i), topics.estimate(self.ns, i), topics.status(self.ns, i)]
            names += [topics.marginal(self.ns, i, j) for j in sc.neighbors[i]]
        return sum(1 for n in names if n not in self._subs and n not in self._tapped_names)

    def _discover_fast(self) -> None:
        if self.closed or self._fast_discovery is None:
            return
        self.discover()
        if not self._expected():
            self._fast_discovery.cancel()
            self._fast_discovery = None

    def _tick(self) -> None:
        if self.closed:
            return
        if self.file.error is not None:
            if not self._error_logged:
                self._error_logged = True
                self.get_logger().error(self.file.error)
            self.done = True
            return
        self._ticks += 1
        # once every topic of the scenario is recorded, look for others (extra nodes) less often
        if self._ticks % 10 == 0 or self.scenario is None or self._expected():
            try:
                self.discover()
            except RecorderError as exc:
                self.get_logger().error(str(exc), once=True)
        if self.params["exit_when_done"]:
            self._check_done()

    def _check_done(self) -> None:
        """exit_when_done: every agent of the scenario has finished (its last status, or it exited after
        it was seen), or the world has left after the run (it does once every agent has finished) and
        every agent seen has finished: an agent that was never seen ran before the recorder saw it.
        Without a scenario (the number of agents unknown) only the second rule applies."""
        sc = self.scenario
        for i in self._started - self._finished:  # an agent that exited without a last status
            if sc is None:
                alive = [topics.robot_status(self.ns, i), topics.estimate(self.ns, i)]
            elif isinstance(sc, MappingScenario):
                alive = [topics.robot_status(self.ns, i)]
            else:
                alive = [topics.estimate(self.ns, i)]
            if all(self.count_publishers(a) == 0 for a in alive):
                self._finished.add(i)
        world_up = self.count_publishers(topics.world_status(self.ns)) > 0
        self._world_seen = self._world_seen or world_up
        everyone = sc is not None and len(self._finished) >= _count(sc)
        world_left = self._world_seen and not world_up and self._started and self._started <= self._finished
        if not (everyone or world_left):
            self._done_at = None
            return
        self._done_at = self._done_at or time.monotonic()
        if time.monotonic() - self._done_at >= 1.0:  # let the last messages arrive
            self.done = True
            missed = sorted(set(range(_count(sc))) - self._started) if sc is not None else []
            if missed:
                self.get_logger().warning(f"agents {missed} are not in the recording: they ran before the recorder "
                                          "saw them (start the recorder before the network)")

    # ---- markers -------------------------------------------------------------
    def truth(self) -> np.ndarray | None:
        if self._truth is None and self._truth_raw is not None:
            try:
                self._truth = cdr_read.pose_array(self._truth_raw)[1][:, :2]
            except cdr_read.CdrReadError:
                self._truth_raw = None
        if self._truth is None and isinstance(self.scenario, Scenario):
            return self.scenario.positions
        return self._truth

    def _marker_tick(self) -> None:
        if self._estimates_changed and not self.closed:
            self._estimates_changed = False
            self.write_markers()

    def write_markers(self) -> None:
        """One MarkerArray from the latest estimates, to the file and to ``<ns>/viz/markers``."""
        est = {}
        for i, raw in list(self._latest_estimate.items()):
            try:
                e = cdr_read.pose_with_covariance_stamped(raw)
            except cdr_read.CdrReadError:
                continue
            est[i] = (e.position[:2], e.covariance[:2, :2])
        if not est:
            return
        t = time.time_ns()
        raw = markers.encode(markers.build(self.truth(), est, float(self.params["ellipse_sigma"])),
                             self.get_clock().now().nanoseconds)
        self.file.put(self._marker_key, t, t, raw)
        self._pub_markers.publish(raw)

    # ---- the end -------------------------------------------------------------
    @property
    def error(self) -> str | None:
        return self.file.error

    def close(self) -> FileStats:
        """Finish the file (idempotent): last markers, summary, and the bag's metadata.yaml."""
        if self.closed:
            return self.stats  # type: ignore[return-value]
        try:
            if self.file.accepting:
                self.drain()
            with self._take_lock:
                self._drained_last = True  # nothing is taken after this (subscriptions go away next)
            if self.file.accepting:
                self.write_markers()
        except Exception as exc:  # the file matters more than the last picture
            self.get_logger().warning(f"last markers not written: {exc}")
        try:
            for name in self._tapped_names:  # a late foreign publisher is named in dmsmd_end too
                self._check_foreign_publishers(name)
        except Exception:  # the context is shut down already (Ctrl-C): no graph to ask
            pass
        self.closed = True
        if self.tap is not None:
            self.tap.close()  # the driver's publishers stop queueing for the recording
        stats = self.file.close()
        self.stats = stats
        if stats.complete and self.output.bag_dir is not None:
            info = bag_metadata.bag_info(self.output.mcap.name, self._topic_infos(stats), stats.first_ns,
                                         stats.last_ns)
            try:
                (self.output.bag_dir / "metadata.yaml").write_text(bag_metadata.metadata_yaml(info))
            except OSError as exc:
                stats.error = stats.error or f"metadata.yaml not written: {describe_os_error(exc)}"
        if stats.error and not self._error_logged:
            self._error_logged = True
            self.get_logger().error(stats.error)
        return stats

    def destroy_node(self) -> None:
        self.close()
        self._reader.destroy_node()
        super().destroy_node()


def summary_line(output: Output, stats: FileStats) -> str:
    state = "complete" if stats.complete else "INCOMPLETE (no summary; readable up to the last complete chunk)"
    dropped = f", {stats.dropped} dropped" if stats.dropped else ""
    return (f"recorded {stats.durable} messages on {len(stats.channels)} topics to {output}: {state}{dropped}")


# ---------------------------------------------------------------------------
# the executable


USAGE = [
    "ros2 run dmsmd_ros recorder --ros-args -p output:=FILE.mcap|BAG_DIR -p scenario:=NAME|FILE [-p NAME:=VALUE ...]",
    "ros2 run dmsmd_ros recorder --ros-args --params-file FILE [-r __ns:=/NAMESPACE]",
]
ABOUT = """Records every dmsmd topic of its namespace (/dmsmd unless remapped with -r __ns:=/x; the node is
<namespace>/recorder) to one MCAP file (ros2 profile, as rosbag2 writes it) or a rosbag2 bag directory, with
Foxglove markers (viz/markers) and the scenario. Start it before the network."""
NOTES = """On SIGINT or SIGTERM (and with exit_when_done once every agent has finished) the file is finished:
summary, statistics and indexes. It ends with one log line: messages and topics recorded, complete or not.

Exit status: 0 when the file is complete (after exit_when_done or a signal), 1 when it could not be completed
(a full disk), 2 on bad parameters or an unwritable path. Needs the Python package mcap (pip install mcap
zstandard)."""
EXAMPLES = [
    "ros2 run dmsmd_ros recorder --ros-args -p output:=runs/ring.mcap -p scenario:=ring8 -p exit_when_done:=true",
    "ros2 run dmsmd_ros recorder --ros-args -p output:=runs/ring_bag -r __ns:=/lab   # a bag directory, namespace /lab",
]


def help_text() -> str:
    from ..conventions.params import help_text as render

    return render(usage=USAGE, about=ABOUT, table=RECORDER_PARAMETERS, notes=NOTES, examples=EXAMPLES)


def main(args: list[str] | None = None) -> int:
    from rclpy.executors import ExternalShutdownException, SingleThreadedExecutor

    from ..conventions import stop
    from ..conventions.rosargs import wants_help
    from ..conventions.runner import START_ERRORS, init, stop_reason

    if wants_help(sys.argv if args is None else args):
        print(help_text(), end="")
        return 0
    stopper = stop.install()
    error = init(args)
    if error is not None:
        print(f"error: {error}", file=sys.stderr)
        return 2
    try:
        node = RecorderNode()
    except (RecorderError, *START_ERRORS) as exc:
        print(f"error: {exc}", file=sys.stderr)
        rclpy.try_shutdown()
        return 2
    executor = SingleThreadedExecutor()
    executor.add_node(node)
    try:
        while not stopper.requested and rclpy.ok() and not node.done:
            executor.spin_once(timeout_sec=0.1)
    except (KeyboardInterrupt, ExternalShutdownException):  # only when used as a library without stop.install
        pass
    finally:
        stats = node.close()
        try:
            line = f"{summary_line(node.output, stats)}; {stop_reason(node.done)}"
            (node.get_logger().info if stats.complete else node.get_logger().error)(line)
        except Exception:  # the line is a courtesy; the shutdown must go on
            pass
        executor.shutdown(timeout_sec=1.0)
        node.destroy_node()
        rclpy.try_shutdown()
    return (stop.EXIT_STOPPED if stopper.requested else 0) if stats.complete else 1


if __name__ == "__main__":
    from dmsmd_ros.ros.conventions import stop as _stop

    sys.exit(_stop.run(main))
