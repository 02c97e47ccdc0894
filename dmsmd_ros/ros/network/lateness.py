"""Late or stale: how a synchronous node classifies a neighbour's message for a step it has passed.

A node that times out on a neighbour takes the step without it.  The neighbour's message of that
step may still come: it was itself waiting (a loaded machine, a neighbour of its own that was
slow).  Such a message is *late*, not *stale*: it is genuine traffic that proves the neighbour
alive and one step behind.  Counting it as a rejection, and so never hearing the neighbour again,
splits the team: each side steps without the other, every message of the one behind arrives for
a passed step, and the one ahead runs away alone (localization agents and mapping robots alike).

A message for a past key is late when it is the sender's next one (its messages come in order)
and that key was taken without it; a copy of one already seen, or one for a key that had the
sender's message, is stale.  Keys are ``(step, round)`` tuples (the mapping robots use round 0).
"""

from __future__ import annotations

from collections.abc import Iterable, Mapping

Key = tuple[int, int]


class LateMessages:
    """Per neighbour: the highest key of its messages accepted or counted late, and the first key
    taken without it since its last accepted message."""

    def __init__(self) -> None:
        self._latest: dict[int, Key] = {}
        self._missed: dict[int, Key] = {}

    def taken_without(self, key: Key, neighbours: Iterable[int], present: Mapping[int, object]) -> None:
        """The step (round) ``key`` is taken without every neighbour missing from ``present``."""
        for j in neighbours:
            if j not in present:
                self._missed.setdefault(j, key)

    def is_late(self, sender: int, key: Key) -> bool:
        """``sender``'s message for the passed ``key`` is its next one, for a key taken without it."""
        since = self._missed.get(sender)
        return since is not None and since <= key and key > self._latest.get(sender, (-1, 0))

    def late(self, sender: int, key: Key) -> None:
        """``sender``'s late message for ``key`` is counted: a copy of it is stale."""
        self._latest[sender] = key

    def accepted(self, sender: int, key: Key) -> None:
        """``sender``'s message for ``key`` (now or ahead) is accepted: nothing of it is missed."""
        self._latest[sender] = max(key, self._latest.get(sender, (-1, 0)))
        self._missed.pop(sender, None)


__all__ = ["Key", "LateMessages"]
