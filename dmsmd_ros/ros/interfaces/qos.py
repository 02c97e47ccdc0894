"""QoS profiles of the dmsmd topics (docs/ros.md, "Topics").

Marginals and measurements are reliable with a bounded history deep enough for
the synchronous pipeline; ``best_effort`` is available for lossy-link tests.
The ground truth is latched (transient local) so a late subscriber gets it.
"""

from __future__ import annotations

from rclpy.qos import DurabilityPolicy, HistoryPolicy, QoSProfile, ReliabilityPolicy

RELIABILITY = {"reliable": ReliabilityPolicy.RELIABLE, "best_effort": ReliabilityPolicy.BEST_EFFORT}


def data_profile(depth: int, reliability: str = "reliable") -> QoSProfile:
    """Marginals and measurements."""
    if reliability not in RELIABILITY:
        raise ValueError(f"reliability must be one of {sorted(RELIABILITY)}, got {reliability!r}")
    if depth < 1:
        raise ValueError(f"QoS depth must be >= 1, got {depth}")
    return QoSProfile(history=HistoryPolicy.KEEP_LAST, depth=depth, reliability=RELIABILITY[reliability],
                      durability=DurabilityPolicy.VOLATILE)


def report_profile() -> QoSProfile:
    """Estimates and status."""
    return QoSProfile(history=HistoryPolicy.KEEP_LAST, depth=50, reliability=ReliabilityPolicy.RELIABLE,
                      durability=DurabilityPolicy.VOLATILE)


def heartbeat_profile() -> QoSProfile:
    """The world's heartbeat: the latest one is kept for late joiners (a recorder that subscribes
    after the world's first heartbeat still learns the seed the measurements came from)."""
    return QoSProfile(history=HistoryPolicy.KEEP_LAST, depth=1, reliability=ReliabilityPolicy.RELIABLE,
                      durability=DurabilityPolicy.TRANSIENT_LOCAL)


def latched_profile() -> QoSProfile:
    """Ground truth: the last message is kept for late joiners."""
    return QoSProfile(history=HistoryPolicy.KEEP_LAST, depth=1, reliability=ReliabilityPolicy.RELIABLE,
                      durability=DurabilityPolicy.TRANSIENT_LOCAL)
