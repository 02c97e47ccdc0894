"""A network node's name: ``<kind>_<id>``, from its id parameter (its neighbours find it by that name).

The name must exist before the node reads its parameters, so it comes from what the node is given:
the parameter overrides of an in-process driver, or the ``-p <id>:=N`` of the command line
(:func:`.rosargs.command_line_int`).  Without a valid id the node gets ``fallback`` and reports the
missing parameter itself; once the parameters are read, :func:`check_name` refuses a node whose
name and id disagree.
"""

from __future__ import annotations

from collections.abc import Sequence
from typing import TYPE_CHECKING, Any

from .params import ConfigurationError
from .rosargs import command_line_int

if TYPE_CHECKING:
    from rclpy.node import Node


def _named(kind: str, given: Any, fallback: str) -> str:
    ok = isinstance(given, int) and given >= 0
    return f"{kind}_{given}" if ok else fallback


def name_from_overrides(overrides: Sequence[Any] | None, id_name: str, kind: str, fallback: str) -> str:
    """``<kind>_<id>`` for the last ``id_name`` among the parameter overrides, else ``fallback``."""
    given = [o.value for o in overrides or [] if o.name == id_name]
    return _named(kind, given[-1], fallback) if given else fallback


def name_from_command_line(argv: list[str], id_name: str, kind: str, fallback: str) -> str:
    """``<kind>_<id>`` for the ``-p <id_name>:=N`` of ``argv``, else ``fallback``."""
    return _named(kind, command_line_int(argv, id_name), fallback)


def check_name(node: Node, kind: str, id_name: str, node_id: int, whose: str) -> None:
    """Refuse a node that is not ``<kind>_<node_id>`` (``whose``: "a robot's", "an agent's")."""
    if node.get_name() != f"{kind}_{node_id}":
        raise ConfigurationError(f"this node is {node.get_fully_qualified_name()} but has {id_name} {node_id}: "
                                 f"{whose} node is {kind}_<{id_name}> (its neighbours find it by that name)")
