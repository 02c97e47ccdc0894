"""ROS parameters: descriptors (type, range, read-only), declaring a whole table up front, and ``--help``."""

from __future__ import annotations

import textwrap
from typing import TYPE_CHECKING, Any

from rcl_interfaces.msg import FloatingPointRange, IntegerRange, ParameterDescriptor, ParameterType

if TYPE_CHECKING:
    from rclpy.node import Node

ParameterTable = dict[str, tuple[Any, ParameterDescriptor]]  # name -> (default, descriptor)

INT, DBL, STR, BOOL = (ParameterType.PARAMETER_INTEGER, ParameterType.PARAMETER_DOUBLE,
                       ParameterType.PARAMETER_STRING, ParameterType.PARAMETER_BOOL)
TYPE_NAMES = {INT: "integer", DBL: "double", STR: "string", BOOL: "bool",
              ParameterType.PARAMETER_NOT_SET: "string or number (dynamic type)"}

#: parameters the executables no longer read, and what to use instead (passing one is an error, not a
#: silent no-op that would leave the node somewhere else than the user meant)
REPLACED = {
    "namespace": "the topics follow the node's namespace (default /dmsmd): set it with --ros-args -r __ns:=/name",
}


def describe(text: str, kind: int, *, read_only: bool = True, dynamic: bool = False, required: bool = False,
             **ranges: Any) -> ParameterDescriptor:
    """A descriptor; ``int_range=(lo, hi)`` / ``float_range=(lo, hi)`` make rclpy reject values outside;
    ``dynamic``: any type (``kind`` is the default's; the node validates the value, e.g. ``n`` or ``8``);
    ``required`` is noted in ``additional_constraints`` (``ros2 param describe`` shows it)."""
    d = ParameterDescriptor(description=text, type=ParameterType.PARAMETER_NOT_SET if dynamic else kind,
                            read_only=read_only, dynamic_typing=dynamic)
    if required:
        d.additional_constraints = "required"
    if "int_range" in ranges:
        lo, hi = ranges["int_range"]
        d.integer_range = [IntegerRange(from_value=lo, to_value=hi, step=1)]
    if "float_range" in ranges:
        lo, hi = ranges["float_range"]
        d.floating_point_range = [FloatingPointRange(from_value=lo, to_value=hi, step=0.0)]
    return d


class ReplacedParameterError(ValueError):
    """A parameter of :data:`REPLACED` was given."""


class ConfigurationError(ValueError):
    """Bad parameters or scenario: the executable stops with this message."""


def declare_all(node: Node, table: ParameterTable) -> dict[str, Any]:
    """Declare every parameter of ``table`` (name -> (default, descriptor)); return their values.

    An integer given for a double parameter (``-p rate:=5``) is taken as that double, as a user
    means it; any other type mismatch is rclpy's error."""
    overrides = getattr(node, "_parameter_overrides", None)  # rclpy's dict of -p / params-file values
    if isinstance(overrides, dict):
        for name, hint in REPLACED.items():
            if name in overrides and name not in table:
                raise ReplacedParameterError(f"parameter {name} is not used: {hint}")
        from rclpy.parameter import Parameter

        for name, (_, desc) in table.items():
            given = overrides.get(name)
            if desc.type == DBL and given is not None and given.type_ == Parameter.Type.INTEGER:
                overrides[name] = Parameter(name, Parameter.Type.DOUBLE, float(given.value))
    for name, (default, desc) in table.items():
        node.declare_parameter(name, default, desc)
    return {name: node.get_parameter(name).value for name in table}


def _constraints(default: Any, desc: ParameterDescriptor) -> str:
    parts = [TYPE_NAMES.get(desc.type, "?")]
    parts.append("required" if desc.additional_constraints == "required" else f"default {_show(default)}")
    if desc.integer_range:
        r = desc.integer_range[0]
        parts.append(f"range {r.from_value} .. {r.to_value}")
    if desc.floating_point_range:
        r = desc.floating_point_range[0]
        parts.append(f"range {r.from_value:g} .. {r.to_value:g}")
    if desc.additional_constraints and desc.additional_constraints != "required":
        parts.append(desc.additional_constraints)
    return ", ".join(parts)


def _show(value: Any) -> str:
    if isinstance(value, bool):
        return "true" if value else "false"
    if isinstance(value, str):
        return repr(value) if value == "" else value
    return repr(value)


def help_text(*, usage: list[str], about: str, table: ParameterTable, examples: list[str],
              notes: str = "", width: int = 100) -> str:
    """``--help`` of a node executable: usage, what it does, every parameter from its descriptor
    (type, default, range, meaning), notes and examples."""
    out = ["usage: " + usage[0], *("       " + u for u in usage[1:]), ""]
    out += [*textwrap.wrap(" ".join(about.split()), width, break_on_hyphens=False), ""]
    ro = all(desc.read_only for _, desc in table.values())
    out.append("parameters" + (" (read-only; -p NAME:=VALUE or --params-file FILE):" if ro else ":"))
    for name, (default, desc) in table.items():
        out.append(f"  {name:<18} {_constraints(default, desc)}")
        out += textwrap.wrap(desc.description, width, initial_indent=" " * 6, subsequent_indent=" " * 6)
    if notes:
        out.append("")
        for para in notes.strip().split("\n\n"):
            out += [*textwrap.wrap(" ".join(para.split()), width, break_on_hyphens=False), ""]
        out.pop()
    out += ["", "examples:", *("  " + e for e in examples)]
    return "\n".join(out) + "\n"
