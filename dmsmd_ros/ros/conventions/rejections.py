"""Rejected input: counted per reason, logged once per reason and sender, the estimate left untouched.

:class:`Rejections` gives a node ``reject``; its status carries the counts
(:func:`rejection_values`) and its last log line their summary (:func:`rejection_text`).
"""

from __future__ import annotations

from collections import Counter
from typing import Any


class Rejections:
    """Mixin of a node that validates what it receives: ``rejected`` counts the reasons, ``_logged`` holds
    the ``(reason, sender)`` pairs already logged (the node sets both up; ``get_logger`` is the node's)."""

    rejected: Counter[str]
    _logged: set[tuple[str, Any]]
    get_logger: Any  # the node's

    def reject(self, reason: str, sender: int | str, detail: str) -> None:
        self.rejected[reason] += 1
        key = (reason, sender)
        if key not in self._logged:
            self._logged.add(key)
            self.get_logger().warning(f"rejected a message from {sender} ({reason}): {detail}; "
                                      "further rejections of this kind are only counted")

    def oversized(self, msg: bytes, limit: int, sender: int | str, largest: str) -> bool:
        """Reject ``msg`` unread when it has more than ``limit`` bytes (``largest``: what ``limit`` is
        the size of, for the log line); returns whether it did."""
        if len(msg) <= limit:
            return False
        self.reject("oversized", sender, f"{len(msg):,} bytes; the largest valid {largest} has {limit:,}")
        return True


def rejection_values(rejected: Counter[str]) -> dict[str, int]:
    """The status' ``rejected.<reason>`` counts, by reason."""
    return {f"rejected.{k}": c for k, c in sorted(rejected.items())}


def rejection_text(rejected: Counter[str]) -> str:
    """``N rejected`` and, when any, ``(reason count, ...)``: the end summary's part."""
    reasons = ", ".join(f"{k} {c}" for k, c in sorted(rejected.items()))
    return f"{sum(rejected.values())} rejected" + (f" ({reasons})" if reasons else "")
