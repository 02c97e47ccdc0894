"""Readings wait for the neighbours: an agent's first likelihood update follows its first pooling with each of them.

In a batch run every agent starts at step 0 with its neighbours' step-0 marginals
(:func:`dmsmd_ros.core.simulation.simulate`), so the first likelihood an agent applies meets a belief
that already holds what its neighbours hold (an anchor's position, for instance).  An agent on its own
clock (``input: sensors``, docs/sensors.md) has readings whenever its drivers run, and a neighbour
may start later (another machine, a loaded one) or be left out of the first steps after a timeout.
Its belief of that neighbour and of what only the neighbour knows is then the weak prior, and a
nonlinear likelihood (ranges, bearings) applied to it folds: the agent settles on a geometry that
fits the ranges among the variables it holds but not the anchors, with a standard deviation of
centimetres, metres from the truth, and the pooling of the later steps does not undo it within a
run.  So an agent applies readings from the first step whose pooling — that step's or an earlier
one's — has included a marginal of every neighbour; the readings of the steps before are withheld
(the agent counts them).  With every message present from step 0, as in a batch run, nothing is
withheld.
"""

from __future__ import annotations

from collections.abc import Iterable, Sequence
from typing import TypeVar

__all__ = ["PooledNeighbours"]

T = TypeVar("T")


class PooledNeighbours:
    """Which neighbours an agent has pooled a marginal of, and whether its readings may be applied."""

    def __init__(self, neighbors: Iterable[int]) -> None:
        #: the neighbours whose marginal no pooling round has included yet
        self.missing: set[int] = {int(j) for j in neighbors}

    def pooled(self, senders: Iterable[int]) -> None:
        """A pooling round included the marginals of ``senders``."""
        self.missing.difference_update(int(j) for j in senders)

    @property
    def ready(self) -> bool:
        """Every neighbour's marginal has been pooled at least once: readings are applied."""
        return not self.missing

    def admit(self, readings: Sequence[T]) -> tuple[list[T], int]:
        """The readings of a step to apply, and how many are withheld (all of them until :attr:`ready`)."""
        return (list(readings), 0) if self.ready else ([], len(readings))
