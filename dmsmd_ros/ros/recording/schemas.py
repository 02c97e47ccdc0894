"""Schema texts and type hashes of the recorded message types, exactly as rosbag2 (Jazzy) stores them.

A channel of an MCAP file in the ``ros2`` profile points at a schema of encoding ``ros2msg``:
the ``.msg`` text of the type, then every type it depends on, each preceded by a two-line
delimiter (80 ``=`` and ``MSG: <pkg>/<Type>``).  rosbag2's ``LocalMessageDefinitionSource``
builds it depth first from the installed interface files: the dependencies of each type are
the field types found in its text (package-relative names qualified with the package), taken
in sorted order, each type only once; a newline separates each part from the next delimiter.
:func:`full_definition` reproduces that algorithm (a test checks it on rosbag2's own example).

Texts come from the installed interfaces (``share/<pkg>/msg/<Type>.msg`` under the ament
prefixes, or under the Python prefix for the PyPI wheels, which do not set
``AMENT_PREFIX_PATH``); when they cannot be found, the copies shipped in ``msg_schemas/``
are used.  ``python -m dmsmd_ros.ros.schemas --write msg_schemas`` regenerates those copies
and ``--check`` compares them with the installed interfaces.

Type hashes (``RIHS01_…``, REP 2011) come from the ``.json`` type descriptions installed next
to the ``.msg`` files, with ``msg_schemas/type_hashes.yaml`` as the fallback.

No rclpy import: the report and the tests use this module without ROS.
"""

from __future__ import annotations

import argparse
import json
import os
import re
import sys
from collections.abc import Callable, Iterable
from functools import lru_cache
from pathlib import Path

from ...core.readings import INPUTS
from ..interfaces.topics import sensor_role

#: the message type of every recorded topic role (docs/ros.md, "Topics"; msg_schemas/)
ROLE_TYPES: dict[str, str] = {
    "marginal": "std_msgs/msg/Float64MultiArray",
    "measurements": "std_msgs/msg/Float64MultiArray",
    "estimate": "geometry_msgs/msg/PoseWithCovarianceStamped",
    "status": "diagnostic_msgs/msg/DiagnosticArray",
    "world_status": "diagnostic_msgs/msg/DiagnosticArray",
    "ground_truth": "geometry_msgs/msg/PoseArray",
    "markers": "visualization_msgs/msg/MarkerArray",
    # the readings of agents with input: sensors (core/readings.py): sensor_range, sensor_bearing, ...
    **{sensor_role(name): inp.message for name, inp in INPUTS.items()},
    # the mapping robots (mapper, mapping_world)
    "map_marginal": "std_msgs/msg/Float64MultiArray",
    "scan": "sensor_msgs/msg/LaserScan",
    "scan_points": "sensor_msgs/msg/PointCloud2",
    "pose": "geometry_msgs/msg/PoseStamped",
    "map": "nav_msgs/msg/OccupancyGrid",
    "robot_status": "diagnostic_msgs/msg/DiagnosticArray",
    "verification": "std_msgs/msg/Float64MultiArray",
    "floor_plan": "nav_msgs/msg/OccupancyGrid",
    # the landmark robots (landmark_agent, the player of an MR.CLAM dataset)
    "landmark_sightings": "std_msgs/msg/Float64MultiArray",
    "landmark_truth": "geometry_msgs/msg/PoseArray",
    "landmark_marginal": "std_msgs/msg/Float64MultiArray",
    "landmark_estimate": "std_msgs/msg/Float64MultiArray",
    "landmark_markers": "visualization_msgs/msg/MarkerArray",
}
RECORDED_TYPES: tuple[str, ...] = tuple(sorted(set(ROLE_TYPES.values())))

SCHEMA_ENCODING = "ros2msg"
MESSAGE_ENCODING = "cdr"
DELIMITER = "=" * 80 + "\n"
HASHES_FILE = "type_hashes.yaml"

# rosbag2's MSG_FIELD_TYPE_REGEX and PRIMITIVE_TYPES (local_message_definition_source.cpp)
_FIELD_TYPE = re.compile(r"(?:^|\n)\s*([a-zA-Z0-9_/]+)(?:\[[^\]]*\])?\s+")
_PRIMITIVES = frozenset({"bool", "byte", "char", "float32", "float64", "int8", "uint8", "int16", "uint16",
                         "int32", "uint32", "int64", "uint64", "string"})
_NAME = r"[a-zA-Z][a-zA-Z0-9_]*"
_TYPE_NAME = re.compile(rf"^({_NAME})/(?:({_NAME})/)?({_NAME})$")


class SchemaNotFoundError(LookupError):
    """No definition of a message type in the installed interfaces or in ``msg_schemas/``."""


def split_type(type_name: str) -> tuple[str, str, str]:
    """``pkg/Type`` or ``pkg/msg/Type`` -> ``(pkg, "msg", Type)``."""
    m = _TYPE_NAME.match(type_name)
    if not m:
        raise ValueError(f"not a ROS message type name: {type_name!r}")
    return m.group(1), m.group(2) or "msg", m.group(3)


def dependencies(text: str, package: str) -> list[str]:
    """The field types a ``.msg`` text refers to, as rosbag2 finds them (a sorted set)."""
    deps = set()
    for m in _FIELD_TYPE.finditer(text):
        name = m.group(1)
        if name in _PRIMITIVES:
            continue
        deps.add(name if "/" in name else f"{package}/{name}")
    return sorted(deps)


def full_definition(type_name: str, load: Callable[[str], str], max_depth: int = 50) -> str:
    """The ``ros2msg`` schema text of ``type_name``: its text and all dependencies, rosbag2's order.

    ``load(name)`` returns the ``.msg`` text of ``pkg/Type`` or ``pkg/msg/Type``.
    """
    seen: set[str] = set()

    def append(name: str, depth: int) -> str:
        if depth <= 0:
            raise ValueError(f"message definitions nest too deeply resolving {type_name}")
        text = load(name)
        out = text
        for dep in dependencies(text, split_type(name)[0]):
            if dep not in seen:
                seen.add(dep)
                out += "\n" + DELIMITER + f"MSG: {dep}\n" + append(dep, depth - 1)
        return out

    return append(type_name, max_depth)


def parse_definition(text: str) -> dict[str, str]:
    """Split a ``ros2msg`` schema text back into ``{type name: .msg text}`` (the first is the root)."""
    parts = text.split("\n" + DELIMITER)
    out = {"": parts[0]}
    for part in parts[1:]:
        header, _, body = part.partition("\n")
        if not header.startswith("MSG: "):
            raise ValueError(f"malformed delimiter line {header!r}")
        out[header[5:]] = body
    return out


# ---------------------------------------------------------------------------
# where the interface files are


def _prefixes() -> list[Path]:
    """Install prefixes to search, in order: ament (AMENT_PREFIX_PATH), this Python, the venv, Jazzy."""
    out: list[Path] = []
    for p in os.environ.get("AMENT_PREFIX_PATH", "").split(os.pathsep):
        if p:
            out.append(Path(p))
    out.append(Path(sys.prefix))
    if os.environ.get("VIRTUAL_ENV"):
        out.append(Path(os.environ["VIRTUAL_ENV"]))
    out.append(Path("/opt/ros/jazzy"))
    seen: set[Path] = set()
    unique = []
    for p in out:
        if p not in seen:
            seen.add(p)
            unique.append(p)
    return unique


def interface_file(type_name: str, suffix: str = ".msg") -> Path | None:
    """``<prefix>/share/<pkg>/msg/<Type><suffix>`` of the first prefix that has it."""
    pkg, ns, name = split_type(type_name)
    for prefix in _prefixes():
        f = prefix / "share" / pkg / ns / (name + suffix)
        if f.is_file():
            return f
    return None


def _read_installed(type_name: str) -> str:
    f = interface_file(type_name)
    if f is None:
        raise SchemaNotFoundError(f"no installed .msg definition of {type_name} "
                                  f"(searched share/ under {', '.join(str(p) for p in _prefixes())})")
    return f.read_bytes().decode("utf-8")


def embedded_dir() -> Path | None:
    """``msg_schemas/`` of the source tree, or ``share/dmsmd_ros/msg_schemas`` of the install."""
    here = Path(__file__).resolve()
    candidates = [here.parents[3] / "msg_schemas"]
    try:
        from ament_index_python.packages import get_package_share_directory

        candidates.append(Path(get_package_share_directory("dmsmd_ros")) / "msg_schemas")
    except Exception:  # not installed with ament, or ament_index_python missing
        pass
    candidates += [p / "share" / "dmsmd_ros" / "msg_schemas" for p in _prefixes()]
    for c in candidates:
        if (c / HASHES_FILE).is_file():
            return c
    return None


def embedded_file_name(type_name: str) -> str:
    """``std_msgs/msg/Float64MultiArray`` -> ``std_msgs__msg__Float64MultiArray.ros2msg``."""
    return "__".join(split_type(type_name)) + ".ros2msg"


def installed_schema(type_name: str) -> str:
    """The schema text built from the installed interface files (raises :class:`SchemaNotFoundError`)."""
    return full_definition(type_name, _read_installed)


@lru_cache(maxsize=64)
def schema_text(type_name: str) -> tuple[str, str]:
    """``(schema text, source)`` of a recorded type; source is ``installed`` or ``msg_schemas``."""
    try:
        return installed_schema(type_name), "installed"
    except SchemaNotFoundError as exc:
        d = embedded_dir()
        f = d / embedded_file_name(type_name) if d else None
        if f is None or not f.is_file():
            raise SchemaNotFoundError(f"{exc}; and no copy in msg_schemas/") from None
        return f.read_bytes().decode("utf-8"), "msg_schemas"


def _embedded_hashes() -> dict[str, str]:
    d = embedded_dir()
    if d is None:
        return {}
    out = {}
    for line in (d / HASHES_FILE).read_text().splitlines():
        key, sep, value = line.partition(":")
        if sep and not line.lstrip().startswith("#"):
            out[key.strip()] = value.strip()
    return out


@lru_cache(maxsize=64)
def type_hash(type_name: str) -> str:
    """``RIHS01_<sha256>`` of a type, from its installed ``.json`` description (else ``msg_schemas/``)."""
    f = interface_file(type_name, ".json")
    if f is not None:
        try:
            for entry in json.loads(f.read_text()).get("type_hashes", []):
                if entry.get("type_name") == "/".join(split_type(type_name)):
                    return str(entry["hash_string"])
        except (ValueError, KeyError, TypeError):
            pass
    return _embedded_hashes().get("/".join(split_type(type_name)), "")


# ---------------------------------------------------------------------------
# regenerating and checking msg_schemas/


def write_embedded(directory: Path, types: Iterable[str] = RECORDED_TYPES) -> list[Path]:
    """Write the installed schema texts and type hashes into ``directory`` (``msg_schemas/``)."""
    written = []
    lines = ["# RIHS01 type hashes of the recorded types (REP 2011), from the installed .json descriptions;",
             "# regenerate with: python -m dmsmd_ros.ros.schemas --write msg_schemas"]
    for t in types:
        f = directory / embedded_file_name(t)
        f.write_bytes(installed_schema(t).encode("utf-8"))
        written.append(f)
        h = interface_file(t, ".json")
        if h is None:
            raise SchemaNotFoundError(f"no installed type description (.json) of {t}")
        lines.append(f"{'/'.join(split_type(t))}: {type_hash(t)}")
    hashes = directory / HASHES_FILE
    hashes.write_text("\n".join(lines) + "\n")
    written.append(hashes)
    return written


def check_embedded(directory: Path, types: Iterable[str] = RECORDED_TYPES) -> list[str]:
    """Differences between ``directory`` and the installed interfaces (empty when they agree)."""
    problems = []
    for t in types:
        f = directory / embedded_file_name(t)
        if not f.is_file():
            problems.append(f"{f.name} is missing")
        elif f.read_bytes().decode("utf-8") != installed_schema(t):
            problems.append(f"{f.name} differs from the installed definition")
    return problems


def main(args: list[str] | None = None) -> int:
    p = argparse.ArgumentParser(prog="python -m dmsmd_ros.ros.schemas", description=__doc__.split("\n\n")[0])
    g = p.add_mutually_exclusive_group(required=True)
    g.add_argument("--write", type=Path, metavar="DIR", help="write the schema texts and hashes into DIR")
    g.add_argument("--check", type=Path, metavar="DIR", help="compare DIR with the installed interfaces")
    g.add_argument("--show", metavar="TYPE", help="print the schema text of TYPE")
    ns = p.parse_args(args)
    try:
        if ns.write:
            for f in write_embedded(ns.write):
                print(f)
            return 0
        if ns.check:
            problems = check_embedded(ns.check)
            for line in problems:
                print(line, file=sys.stderr)
            return 1 if problems else 0
        text, source = schema_text(ns.show)
        sys.stdout.write(text)
        print(f"# source: {source}, hash {type_hash(ns.show)}", file=sys.stderr)
        return 0
    except (SchemaNotFoundError, ValueError) as exc:
        print(f"error: {exc}", file=sys.stderr)
        return 2


if __name__ == "__main__":
    sys.exit(main())
