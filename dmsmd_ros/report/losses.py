"""Messages a recording missed: sequence gaps per topic.

Every estimator sends one message to each neighbour per step (per pooling round with ``rounds`` > 1), so
the messages of a sender ``i`` form one sequence, numbered ``step * rounds + round``.  On the topic from
``i`` to ``j``, the numbers between the first and the last that the recording holds from ``i`` (on any of its
topics) that are not on this topic are missing: the recorder did not receive them (its queue overflowed,
the machine was too loaded, it started late on that topic or stopped early).  A sender that skipped steps
(a catch-up after it was restarted or left behind) shows those steps as missing too; the agents count their
catch-ups in their status.  Messages before a sender's first recorded one or after its last cannot be told
from never sent, and are not counted.
"""

from __future__ import annotations

from collections.abc import Iterable, Mapping
from dataclasses import dataclass, field


@dataclass
class Losses:
    expected: int = 0  # messages the sequences say were sent on the recorded topics
    missing: int = 0  # of those, not in the recording
    by_topic: dict[tuple[int, int], int] = field(default_factory=dict)  # (sender, receiver) -> missing (> 0)

    def summary(self) -> dict[str, object]:
        return {"expected": self.expected, "missing": self.missing,
                "by_topic": {f"{i}->{j}": n for (i, j), n in sorted(self.by_topic.items())}}

    def line(self, what: str) -> str:
        """One line for the report: how many of the sent ``what`` the recording missed, and where most."""
        if not self.missing:
            return f"no {what} missing ({self.expected} in the recorded sequences)"
        worst = sorted(self.by_topic.items(), key=lambda kv: (-kv[1], kv[0]))[:4]
        where = ", ".join(f"{i}→{j}: {n}" for (i, j), n in worst)
        more = ", ..." if len(self.by_topic) > len(worst) else ""
        return (f"{self.missing} of {self.expected} {what} sent are missing from the recording "
                f"({self.missing / self.expected:.2%}; sequence gaps per topic, sender→receiver: {where}{more})")


def sequence_gaps(received: Mapping[tuple[int, int], Iterable[int]],
                  neighbors: Mapping[int, Iterable[int]] | None = None) -> Losses:
    """``received``: (sender, receiver) -> the sequence numbers recorded on that topic.  ``neighbors``: each
    sender's receivers (from the scenario), so a topic with nothing recorded counts too; without it, the
    topics that hold a message."""
    by_sender: dict[int, dict[int, set[int]]] = {}
    for (i, j), seq in received.items():
        by_sender.setdefault(i, {}).setdefault(j, set()).update(seq)
    out = Losses()
    for i, topics in sorted(by_sender.items()):
        seen = set().union(*topics.values())
        if not seen:
            continue
        span = max(seen) - min(seen) + 1
        receivers = set(topics) | set(neighbors.get(i, ()) if neighbors is not None else ())
        for j in sorted(receivers):
            got = len(topics.get(j, set()))
            out.expected += span
            if span > got:
                out.missing += span - got
                out.by_topic[(i, j)] = span - got
    return out


__all__ = ["Losses", "sequence_gaps"]
