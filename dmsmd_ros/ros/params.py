"""ROS parameters: descriptors (type, range, read-only) and declaring a whole table up front."""

from __future__ import annotations

from typing import Any

from rcl_interfaces.msg import FloatingPointRange, IntegerRange, ParameterDescriptor, ParameterType
from rclpy.node import Node

ParameterTable = dict[str, tuple[Any, ParameterDescriptor]]  # name -> (default, descriptor)

INT, DBL, STR, BOOL = (ParameterType.PARAMETER_INTEGER, ParameterType.PARAMETER_DOUBLE,
                       ParameterType.PARAMETER_STRING, ParameterType.PARAMETER_BOOL)


def describe(text: str, kind: int, *, read_only: bool = True, dynamic: bool = False,
             **ranges: Any) -> ParameterDescriptor:
    """A descriptor; ``int_range=(lo, hi)`` / ``float_range=(lo, hi)`` make rclpy reject values outside;
    ``dynamic``: any type (``kind`` is the default's; the node validates the value, e.g. ``n`` or ``8``)."""
    d = ParameterDescriptor(description=text, type=ParameterType.PARAMETER_NOT_SET if dynamic else kind,
                            read_only=read_only, dynamic_typing=dynamic)
    if "int_range" in ranges:
        lo, hi = ranges["int_range"]
        d.integer_range = [IntegerRange(from_value=lo, to_value=hi, step=1)]
    if "float_range" in ranges:
        lo, hi = ranges["float_range"]
        d.floating_point_range = [FloatingPointRange(from_value=lo, to_value=hi, step=0.0)]
    return d


def declare_all(node: Node, table: ParameterTable) -> dict[str, Any]:
    """Declare every parameter of ``table`` (name -> (default, descriptor)); return their values."""
    for name, (default, desc) in table.items():
        node.declare_parameter(name, default, desc)
    return {name: node.get_parameter(name).value for name in table}
