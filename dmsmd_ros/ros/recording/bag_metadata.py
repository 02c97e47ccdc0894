"""rosbag2 (Jazzy) bag metadata: offered QoS profiles and ``metadata.yaml`` version 9.

rosbag2 stores, per topic, the QoS profiles the publishers offered: in the MCAP channel
metadata ``offered_qos_profiles`` as a YAML string, in ``metadata.yaml`` as a YAML list.
Since metadata version 9 the policies are written as lower-case names (``keep_last``,
``reliable``, ``transient_local``, ``automatic``, ``unknown``) and durations as
``{sec, nsec}`` (infinite: ``{sec: 9223372036, nsec: 854775807}``).  The same bag metadata,
without the ``rosbag2_bagfile_information`` wrapper, goes into an MCAP metadata record named
``rosbag2`` (key ``serialized_metadata``) at the end of a file, as rosbag2's MCAP storage does.

Pure Python (QoS profiles are read by attribute, so rclpy is not imported here).
"""

from __future__ import annotations

from collections.abc import Iterable, Mapping, Sequence
from dataclasses import dataclass
from typing import Any

import yaml

VERSION = 9
ROS_DISTRO = "jazzy"
_INFINITE_NS = 0x7FFFFFFFFFFFFFFF
INFINITE = {"sec": 9223372036, "nsec": 854775807}  # RMW_DURATION_INFINITE


def _policy(value: Any) -> str:
    """rclpy policy enum (or its int/str) -> rmw's name: RELIABLE -> 'reliable'."""
    name = getattr(value, "name", None)
    if name is None:
        return str(value).lower()
    return str(name).lower()


def _duration(value: Any) -> dict[str, int]:
    ns = getattr(value, "nanoseconds", value)
    ns = int(ns)
    if ns >= _INFINITE_NS or ns < 0:
        return dict(INFINITE)
    return {"sec": ns // 1_000_000_000, "nsec": ns % 1_000_000_000}


def qos_dict(profile: Any) -> dict[str, Any]:
    """One QoS profile (an rclpy ``QoSProfile``) in rosbag2's v9 form."""
    return {
        "history": _policy(profile.history),
        "depth": int(profile.depth),
        "reliability": _policy(profile.reliability),
        "durability": _policy(profile.durability),
        "deadline": _duration(profile.deadline),
        "lifespan": _duration(profile.lifespan),
        "liveliness": _policy(profile.liveliness),
        "liveliness_lease_duration": _duration(profile.liveliness_lease_duration),
        "avoid_ros_namespace_conventions": bool(profile.avoid_ros_namespace_conventions),
    }


def qos_yaml(profiles: Iterable[Mapping[str, Any]]) -> str:
    """The ``offered_qos_profiles`` channel-metadata string (a YAML list; empty string for none)."""
    items = [dict(p) for p in profiles]
    if not items:
        return ""
    return yaml.safe_dump(items, sort_keys=False, default_flow_style=False)


@dataclass(frozen=True)
class TopicInfo:
    name: str
    type: str
    qos: Sequence[Mapping[str, Any]]
    type_hash: str
    message_count: int
    serialization_format: str = "cdr"


def bag_info(file_name: str, topics: Sequence[TopicInfo], start_ns: int, end_ns: int,
             custom_data: Mapping[str, str] | None = None) -> dict[str, Any]:
    """The ``rosbag2_bagfile_information`` map of one MCAP file."""
    count = sum(t.message_count for t in topics)
    duration = max(0, end_ns - start_ns) if count else 0
    start = start_ns if count else 0
    return {
        "version": VERSION,
        "storage_identifier": "mcap",
        "duration": {"nanoseconds": duration},
        "starting_time": {"nanoseconds_since_epoch": start},
        "message_count": count,
        "topics_with_message_count": [
            {
                "topic_metadata": {
                    "name": t.name,
                    "type": t.type,
                    "serialization_format": t.serialization_format,
                    "offered_qos_profiles": [dict(q) for q in t.qos],
                    "type_description_hash": t.type_hash,
                },
                "message_count": t.message_count,
            }
            for t in topics
        ],
        "compression_format": "",
        "compression_mode": "",
        "relative_file_paths": [file_name],
        "files": [{
            "path": file_name,
            "starting_time": {"nanoseconds_since_epoch": start},
            "duration": {"nanoseconds": duration},
            "message_count": count,
        }],
        "custom_data": dict(custom_data) if custom_data else None,
        "ros_distro": ROS_DISTRO,
    }


def serialized_metadata(info: Mapping[str, Any]) -> str:
    """The value of ``serialized_metadata`` in the ``rosbag2`` MCAP metadata record."""
    return yaml.safe_dump(dict(info), sort_keys=False, default_flow_style=False)


def metadata_yaml(info: Mapping[str, Any]) -> str:
    """The text of a bag directory's ``metadata.yaml``."""
    return yaml.safe_dump({"rosbag2_bagfile_information": dict(info)}, sort_keys=False, default_flow_style=False)
