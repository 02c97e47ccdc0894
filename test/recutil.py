"""Helpers of the recorder and report tests: a publish spy, a recorded run, independent readers.

The independent readers are ``mcap_ros2`` (its DecoderFactory parses the schema embedded in
the file) and ``rosbags`` (AnyReader with an empty type store: it must build its types from
the file's schemas).  Neither uses any dmsmd code.
"""

from __future__ import annotations

import array
import math
import subprocess
import sys
from collections import defaultdict
from contextlib import contextmanager
from pathlib import Path
from typing import Any

import numpy as np

REPO = Path(__file__).resolve().parents[1]


@contextmanager
def publish_spy():
    """Every message published through rclpy while active: ``[(topic, bytes, message type)]``."""
    from rclpy.publisher import Publisher
    from rclpy.serialization import serialize_message

    seen: list[tuple[str, bytes, Any]] = []
    original = Publisher.publish

    def spy(self, msg):
        raw = msg if isinstance(msg, (bytes, bytearray)) else serialize_message(msg)
        seen.append((self.topic_name, bytes(raw), self.msg_type))
        return original(self, msg)

    Publisher.publish = spy
    try:
        yield seen
    finally:
        Publisher.publish = original


def record_run(path: Path, scenario, ns: str, steps: int, seed: int, algorithm: str = "marginal", **params):
    """A single-process run recorded to ``path``: (DriverResult, published messages by topic)."""
    from dmsmd_ros.ros.localization.driver import run_simulation
    from dmsmd_ros.ros.recording.driver_recording import recorder_factory_for

    factory = recorder_factory_for(path, ns, **params)
    with publish_spy() as seen:
        res = run_simulation(scenario, algorithm, steps, seed, namespace=ns, recorder_factory=factory)
    published: dict[str, list[tuple[bytes, Any]]] = defaultdict(list)
    for topic, raw, typ in seen:
        if topic.startswith(ns + "/"):
            published[topic].append((raw, typ))
    return res, dict(published), factory


# ---------------------------------------------------------------------------
# field-by-field comparison with the rclpy message as the reference


def _leaf_equal(a: Any, b: Any) -> bool:
    if isinstance(a, (bytes, bytearray)) and len(a) == 1:  # rclpy's `byte` fields
        a = a[0]
    if isinstance(b, (bytes, bytearray)) and len(b) == 1:
        b = b[0]
    if isinstance(a, float) or isinstance(b, float):
        fa, fb = float(a), float(b)
        return (math.isnan(fa) and math.isnan(fb)) or fa == fb
    if isinstance(a, np.generic):
        a = a.item()
    if isinstance(b, np.generic):
        b = b.item()
    return a == b


def compare(ref: Any, other: Any, path: str = "") -> list[str]:
    """Differences between an rclpy message ``ref`` and a message decoded by another reader."""
    if hasattr(ref, "get_fields_and_field_types"):
        out = []
        for name in ref.get_fields_and_field_types():
            if not hasattr(other, name):
                out.append(f"{path}.{name}: missing")
                continue
            out += compare(getattr(ref, name), getattr(other, name), f"{path}.{name}")
        return out
    if isinstance(ref, (list, tuple, array.array, np.ndarray)) or (isinstance(ref, bytes) and len(ref) != 1):
        try:
            a, b = list(ref), list(other)
        except TypeError:
            return [f"{path}: sequence vs {type(other).__name__}"]
        if len(a) != len(b):
            return [f"{path}: {len(a)} items vs {len(b)}"]
        out = []
        for k, (x, y) in enumerate(zip(a, b)):
            out += compare(x, y, f"{path}[{k}]")
            if len(out) > 5:
                break
        return out
    return [] if _leaf_equal(ref, other) else [f"{path}: {ref!r} != {other!r}"]


def decoded_by_mcap_ros2(path: Path) -> dict[str, list[Any]]:
    from mcap.reader import make_reader
    from mcap_ros2.decoder import DecoderFactory

    out: dict[str, list[Any]] = defaultdict(list)
    with open(path, "rb") as f:
        for _, channel, _, decoded in make_reader(f, decoder_factories=[DecoderFactory()]).iter_decoded_messages(
                log_time_order=False):
            out[channel.topic].append(decoded)
    return dict(out)


def decoded_by_rosbags(path: Path, messages: bool = True) -> tuple[dict[str, list], dict[str, str], dict[str, str]]:
    """(messages by topic, RIHS01 hash rosbags computes from each embedded schema, type of each topic)."""
    from rosbags.highlevel import AnyReader
    from rosbags.typesys import Stores, get_typestore

    out: dict[str, list[Any]] = defaultdict(list)
    hashes: dict[str, str] = {}
    types: dict[str, str] = {}
    with AnyReader([path], default_typestore=get_typestore(Stores.EMPTY)) as reader:
        for c in reader.connections:
            hashes[c.topic] = reader.typestore.hash_rihs01(c.msgtype)
            types[c.topic] = c.msgtype
        for c, _, raw in reader.messages() if messages else ():
            out[c.topic].append(reader.deserialize(raw, c.msgtype))
    return dict(out), hashes, types


def mismatches(path: Path, published: dict[str, list[tuple[bytes, Any]]], reader: str) -> list[str]:
    """Every difference between what was published and what ``reader`` decodes from the file."""
    from rclpy.serialization import deserialize_message

    problems: list[str] = []
    try:
        decoded = decoded_by_mcap_ros2(path) if reader == "mcap_ros2" else decoded_by_rosbags(path)[0]
    except Exception as exc:  # a reader that cannot decode the file is a failed check, not an error
        return [f"{reader} failed: {type(exc).__name__}: {exc}"]
    for topic, items in sorted(published.items()):
        got = decoded.get(topic, [])
        if len(got) != len(items):
            problems.append(f"{topic}: published {len(items)}, {reader} decoded {len(got)}")
            continue
        for k, ((raw, typ), other) in enumerate(zip(items, got)):
            diff = compare(deserialize_message(raw, typ), other, f"{topic}#{k}")
            if diff:
                problems += diff[:3]
                break
    for topic in sorted(set(decoded) - set(published)):
        problems.append(f"{topic}: in the file but never published")
    return problems


def _rewrite(src: Path, dst: Path, schema_data, message_data, *, log_time_order: bool, extras: bool) -> None:
    """A copy of ``src`` with each schema's data ``schema_data(schema)`` and each message's data
    ``message_data(topic, data, index)`` (``index``: the message's number on its topic); attachments and
    metadata copied with ``extras``."""
    from collections import Counter

    from mcap.reader import make_reader
    from mcap.writer import Writer

    with open(src, "rb") as f, open(dst, "wb") as out:
        reader = make_reader(f)
        w = Writer(out)
        header = reader.get_header()
        w.start(profile=header.profile, library=header.library)
        summary = reader.get_summary()
        schema_ids = {sid: w.register_schema(s.name, s.encoding, schema_data(s)) for sid, s in summary.schemas.items()}
        channel_ids = {cid: w.register_channel(c.topic, c.message_encoding, schema_ids[c.schema_id], c.metadata)
                       for cid, c in summary.channels.items()}
        seen: Counter[str] = Counter()
        for _, channel, message in reader.iter_messages(log_time_order=log_time_order):
            data = message_data(channel.topic, message.data, seen[channel.topic])
            seen[channel.topic] += 1
            if data is None:  # left out
                continue
            w.add_message(channel_ids[channel.id], message.log_time, data, message.publish_time)
        if extras:
            for a in reader.iter_attachments():
                w.add_attachment(a.create_time, a.log_time, a.name, a.media_type, a.data)
            for m in reader.iter_metadata():
                w.add_metadata(m.name, m.metadata)
        w.finish()


def rewrite_with_schema(src: Path, dst: Path, type_name: str, schema_text: str) -> None:
    """A copy of ``src`` whose schema of ``type_name`` is replaced (a deliberately wrong file)."""
    _rewrite(src, dst, lambda s: schema_text.encode() if s.name == type_name else s.data,
             lambda topic, data, index: data, log_time_order=False, extras=False)


def rewrite_messages(src: Path, dst: Path, change) -> None:
    """A copy of ``src`` (schemas, channels, attachments, metadata) with each message's data replaced by
    ``change(topic, data, index)`` (``index``: the message's number on its topic; None leaves it out), a
    forged file."""
    _rewrite(src, dst, lambda s: s.data, change, log_time_order=True, extras=True)


NO_ROS = """
import sys
ROS = ("rclpy", "rosidl", "rpyutils", "rmw", "rcl", "ament_index_python", "builtin_interfaces", "type_description")

class NoRos:  # ROS as if not installed: the report must not need it
    def find_spec(self, name, path=None, target=None):
        top = name.split(".")[0]
        if top in ROS or top.startswith("rosidl") or top.endswith("_msgs") or top.endswith("_interfaces"):
            raise ImportError(f"no ROS here: {name}")

sys.meta_path.insert(0, NoRos())
from dmsmd_ros.report.__main__ import main
code = main(sys.argv[1:])
assert not [m for m in sys.modules if m.split(".")[0] == "rclpy" or m.endswith("_msgs")]
sys.exit(code)
"""


def report_without_ros(args: list[str]) -> subprocess.CompletedProcess:
    """The report executable in a process where no ROS package can be imported."""
    return subprocess.run([sys.executable, "-c", NO_ROS, *args], capture_output=True, text=True, timeout=300,
                          cwd=Path(__file__).resolve().parents[1])


def run(args: list[str], **kw) -> subprocess.CompletedProcess:
    return subprocess.run([sys.executable, *args], capture_output=True, text=True, cwd=REPO, **kw)
