"""Topic names — one namespace scheme for every dmsmd topic (README, "Topics").

``<ns>`` defaults to ``/dmsmd``::

    <ns>/agent_<i>/to_<j>        std_msgs/Float64MultiArray          i's message to neighbour j
    <ns>/agent_<i>/measurements  std_msgs/Float64MultiArray          world -> i, z_ij and R_ij of one step
    <ns>/agent_<i>/estimate      geometry_msgs/PoseWithCovarianceStamped   i's own position (frame map)
    <ns>/agent_<i>/status        diagnostic_msgs/DiagnosticArray     step, counters
    <ns>/world/ground_truth      geometry_msgs/PoseArray             true positions (latched)
    <ns>/world/status            diagnostic_msgs/DiagnosticArray     world heartbeat
    <ns>/viz/markers             visualization_msgs/MarkerArray      ellipses and truth (recorder)

``ros2 topic echo /dmsmd/agent_3/to_4`` shows one agent's traffic to one neighbour.
"""

from __future__ import annotations

import re
from dataclasses import dataclass

DEFAULT_NAMESPACE = "/dmsmd"

_NS_RE = re.compile(r"^(/[A-Za-z][A-Za-z0-9_]*)+$")


def check_namespace(ns: str) -> str:
    if not _NS_RE.match(ns):
        raise ValueError(f"namespace {ns!r} must look like /name or /a/b (letters, digits, underscores)")
    return ns


def marginal(ns: str, sender: int, receiver: int) -> str:
    return f"{ns}/agent_{sender}/to_{receiver}"


def measurements(ns: str, agent: int) -> str:
    return f"{ns}/agent_{agent}/measurements"


def estimate(ns: str, agent: int) -> str:
    return f"{ns}/agent_{agent}/estimate"


def status(ns: str, agent: int) -> str:
    return f"{ns}/agent_{agent}/status"


def ground_truth(ns: str) -> str:
    return f"{ns}/world/ground_truth"


def world_status(ns: str) -> str:
    return f"{ns}/world/status"


def markers(ns: str) -> str:
    return f"{ns}/viz/markers"


@dataclass(frozen=True)
class TopicRole:
    role: str  # marginal | measurements | estimate | status | ground_truth | world_status | markers
    agent: int | None = None
    receiver: int | None = None


_AGENT_RE = re.compile(r"^/agent_(\d+)/(to_(\d+)|measurements|estimate|status)$")


def parse(ns: str, topic: str) -> TopicRole | None:
    """The role of a dmsmd topic under ``ns`` (None if it is not one)."""
    if not topic.startswith(ns + "/"):
        return None
    rest = topic[len(ns):]
    if rest == "/world/ground_truth":
        return TopicRole("ground_truth")
    if rest == "/world/status":
        return TopicRole("world_status")
    if rest == "/viz/markers":
        return TopicRole("markers")
    m = _AGENT_RE.match(rest)
    if not m:
        return None
    agent = int(m.group(1))
    if m.group(3) is not None:
        return TopicRole("marginal", agent, int(m.group(3)))
    return TopicRole(m.group(2), agent)
