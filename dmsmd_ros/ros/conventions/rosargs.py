"""What the ROS arguments of a command line will give a node, read before the node exists.

An agent's node is named ``agent_<agent_id>``, and ``agent_id`` is a parameter: the name must be
known before rcl hands the node its parameters.  :func:`agent_node_name` reads the ``--ros-args``
sections (``-p``, ``--params-file``, ``-r __ns:=``) and applies rcl's rules to them:

* each ``-p NAME:=VALUE`` is an entry of the node key ``/**`` (``-p NODE:NAME:=VALUE`` of ``/NODE``);
  each parameters file adds its node keys (``/ns/node``, ``ns: node:`` nested, the wildcards ``*``
  for one name and ``**`` for any number of them);
* node keys keep the order in which they first appear, a later value of a key replaces an earlier
  one, and a node gets the entries of every key that matches its fully qualified name, in that
  order (measured with rclpy 7.1: a later matching key wins).

The name is ``agent_<k>`` for the one k whose node ``<ns>/agent_<k>`` would get ``agent_id`` k: a
file that ``ros2 param dump /dmsmd/agent_3`` wrote, a ``/**`` file with ``agent_id``, or
``-p agent_id:=k`` (which decides between several agents of one file).  rcl itself parses every
argument and file when rclpy is initialised, before this runs; this module only reads what rcl
accepted, and the node checks that it got the ``agent_id`` its name says.
"""

from __future__ import annotations

import re
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

ROS_ARGS, END_ROS_ARGS = "--ros-args", "--"
_WITH_VALUE = {"-r", "--remap", "-p", "--param", "--params-file", "-e", "--enclave", "--log-level",
               "--log-config-file", "--log-file-name"}
_PARAMETERS_KEY = "ros__parameters"
_AGENT_NAME = re.compile(r"^agent_(\d+)$")


def split_user_args(argv: list[str]) -> tuple[list[str], list[str]]:
    """(the arguments outside ``--ros-args`` sections, the ROS arguments inside them); ``argv[0]``
    (the program) is not an argument."""
    user: list[str] = []
    ros: list[str] = []
    inside = False
    for a in argv[1:]:
        if a == ROS_ARGS:
            inside = True
        elif inside and a == END_ROS_ARGS:
            inside = False
        elif inside:
            ros.append(a)
        else:
            user.append(a)
    return user, ros


def wants_help(argv: list[str]) -> bool:
    """``-h`` or ``--help`` among the arguments outside ``--ros-args``."""
    user, _ = split_user_args(argv)
    return any(a in ("-h", "--help") for a in user)


@dataclass
class RosArgs:
    """The parameter entries by node key (in rcl's order) and the ``__ns`` remap of the node."""

    entries: dict[str, dict[str, Any]] = field(default_factory=dict)
    namespace: str | None = None  # -r __ns:=NS
    node_namespaces: dict[str, str] = field(default_factory=dict)  # -r NODE:__ns:=NS
    command_line: dict[str, Any] = field(default_factory=dict)  # the global -p NAME:=VALUE

    def add(self, key: str, name: str, value: Any) -> None:
        self.entries.setdefault(_normalize(key), {})[name] = value

    def value_for(self, fqn: str, name: str) -> Any:
        """The value of parameter ``name`` that the node ``fqn`` gets (None if none)."""
        value = None
        for key, params in self.entries.items():
            if name in params and key_matches(key, fqn):
                value = params[name]
        return value


def _normalize(key: str) -> str:
    return "/" + key.strip("/")


def key_matches(key: str, fqn: str) -> bool:
    """Does the parameters-file node key ``key`` apply to the node ``fqn`` (rcl's wildcards)?"""
    rx = ""
    for token in key.strip("/").split("/"):
        if token == "**":
            rx += "(?:/[^/]+)*"
        elif token == "*":
            rx += "/[^/]+"
        else:
            rx += "/" + re.escape(token)
    return re.fullmatch(rx or "/?", fqn) is not None


def _yaml_value(text: str) -> Any:
    from ...core.yamlio import YamlError, loads

    try:
        return loads(text, "a -p value")
    except YamlError:
        return text


def _file_entries(path: str, out: RosArgs) -> None:
    """The node keys of a parameters file, in their order; nothing if it cannot be read here (rcl has
    read it already, so the node will report what it got)."""
    from ...core.yamlio import YamlError, load_file

    try:
        data = load_file(Path(path))
    except (YamlError, OSError, ValueError):
        return

    def walk(node: Any, prefix: str) -> None:
        if not isinstance(node, dict):
            return
        for k, v in node.items():
            if not isinstance(v, dict):
                continue
            key = f"{prefix}/{str(k).strip('/')}"
            if _PARAMETERS_KEY in v:
                params = v[_PARAMETERS_KEY]
                out.entries.setdefault(_normalize(key), {})
                if isinstance(params, dict):
                    for name, value in params.items():
                        out.add(key, str(name), value)
            else:
                walk(v, key)

    walk(data, "")


def parse(argv: list[str]) -> RosArgs:
    """The ROS arguments of ``argv`` as rcl will apply them to a node."""
    _, ros = split_user_args(argv)
    out = RosArgs()
    k = 0
    while k < len(ros):
        flag = ros[k]
        value = ros[k + 1] if k + 1 < len(ros) else ""
        if flag in ("-p", "--param") and ":=" in value:
            lhs, rhs = value.split(":=", 1)
            node, _, name = lhs.rpartition(":")
            parsed = _yaml_value(rhs)
            out.add(node or "/**", name, parsed)
            if not node:
                out.command_line[name] = parsed
        elif flag == "--params-file":
            _file_entries(value, out)
        elif flag in ("-r", "--remap") and ":=" in value:
            lhs, rhs = value.split(":=", 1)
            node, _, what = lhs.rpartition(":")
            ns = rhs if rhs.startswith("/") else "/" + rhs
            if what == "__ns" and not node and out.namespace is None:  # rcl: the first matching rule wins
                out.namespace = ns
            elif what == "__ns" and node:
                out.node_namespaces.setdefault(node, ns)
        k += 2 if flag in _WITH_VALUE else 1
    return out


def command_line_int(argv: list[str], name: str) -> int | None:
    """The integer ``NAME:=N`` of a ``-p``/``--param`` in ``argv`` (a node's id, to name the node before
    its parameters are read); None when it is not given or not an integer (the node then reports it)."""
    for k, a in enumerate(argv):
        if a in ("-p", "--param") and k + 1 < len(argv) and argv[k + 1].startswith(f"{name}:="):
            try:
                return int(argv[k + 1].split(":=", 1)[1])
            except ValueError:
                return None
    return None


class AmbiguousAgent(ValueError):
    """The ROS arguments set up more than one agent, or contradict themselves."""


def agent_node_name(argv: list[str], default_namespace: str, fallback: str = "agent") -> str:
    """``agent_<k>`` for the agent that the ROS arguments of ``argv`` describe (module doc);
    ``fallback`` when they name no agent (the node then reports the missing ``agent_id``)."""
    args = parse(argv)

    def ns_of(k: int) -> str:
        return args.node_namespaces.get(f"agent_{k}", args.namespace or default_namespace).rstrip("/")

    ns = ns_of(-1)
    candidates: set[int] = set()
    for key, params in args.entries.items():
        m = _AGENT_NAME.match(key.rsplit("/", 1)[-1])
        if m:
            candidates.add(int(m.group(1)))
        value = params.get("agent_id")
        if isinstance(value, int) and not isinstance(value, bool) and value >= 0:
            candidates.add(value)
    consistent = sorted(k for k in candidates if args.value_for(f"{ns_of(k)}/agent_{k}", "agent_id") == k)
    chosen = args.command_line.get("agent_id")
    if chosen in consistent:
        return f"agent_{chosen}"
    if len(consistent) == 1:
        return f"agent_{consistent[0]}"
    if len(consistent) > 1:
        raise AmbiguousAgent(f"the parameters set up agents {', '.join(map(str, consistent))} (one process runs "
                             "one agent): choose one with -p agent_id:=N")
    if isinstance(chosen, int) and not isinstance(chosen, bool) and chosen >= 0:
        return f"agent_{chosen}"  # the node reports what contradicts it
    keys = [k for k in args.entries if _AGENT_NAME.match(k.rsplit("/", 1)[-1])]
    if keys:
        raise AmbiguousAgent(f"parameter agent_id is required: the parameters files have entries for "
                             f"{', '.join(keys)}, none of which gives it to a node in namespace {ns or '/'}")
    return fallback
