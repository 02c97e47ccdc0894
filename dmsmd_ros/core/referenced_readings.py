"""Readings of a placed neighbour: an agent applies a range or a bearing of j once j is a reference in its belief.

A range or a bearing of agent i of neighbour j fixes the relative position ``x_j - x_i`` only to a curve (a
ring, a ray): its measurement has fewer components than a position (``z_dim(d) < d``; every such model
is nonlinear, :class:`~.likelihoods.PairModel`).  Its Gaussian update (paper eq. (gvi), DESIGN.md §8) is
taken over the observer's belief, and it is sound when j is a **reference** there — an anchor, or a
neighbour whose own readings have placed it (its pooled marginal) — as three wall beacons are for a
robot: the update moves the observer onto the ring around the known j that its belief favours.  When j
is not placed, the update has nothing to lean on.  With both ends at a common prior mean (robots that
start in the middle of the room, one of which has readings a step before the others) its direction is
decided by the cubature points alone: the observer places j on an arbitrary line with a confident
spread, and j pools that view of itself before its own readings can undo it (a fold: robots metres off,
swapped, with centimetres of standard deviation).  With the observer placed and j still at its prior,
the update puts j on the point of the ring nearest the prior mean — often the wrong side — and j pools
that too (a bias of a decimetre that the later steps do not remove).

So agent i applies a range or a bearing of neighbour j when

    REFERENCE_SEPARATION x s_j <= ||mu_j - mu_i||,

``mu`` the means of the two ends in i's belief before the step's update (after its pooling) and ``s_j``
the largest standard deviation of j's marginal there (the square root of its covariance's largest
eigenvalue).  The other readings of the step are withheld and counted.  Once j's own readings (of the
beacons, of i) have placed it and its marginal has been pooled, i's readings of j are applied.  The
readings of a neighbour that nothing places — no readings of its own — stay withheld.  Readings that
fix the relative position are applied as they are: ``relative``, ``range_bearing`` in 2-D, a range with a
bearing of the same neighbour in the same step (as a sensor agent receives a ``range_bearing`` edge),
known-pose readings; so are readings whose ends are not both in the belief.
"""

from __future__ import annotations

from collections.abc import Sequence

import numpy as np

from .gaussian import InfoGaussian, marginal_moments
from .likelihoods import model
from .limits import REFERENCE_SEPARATION
from .measurements import Measurement

__all__ = ["referenced"]


def fixes_relative_position(models: set[str], d: int) -> bool:
    """The readings of one neighbour in one step, by their models, fix ``x_j - x_i`` (a linear model, a
    known-pose one, or models whose components add up to a position: a range with a bearing)."""
    pairs = [model(name) for name in models]
    return any(p.linear or p.known_pose for p in pairs) or sum(p.z_dim(d) for p in pairs) >= d


def referenced(belief: InfoGaussian, readings: Sequence[Measurement]) -> tuple[list[Measurement], int]:
    """The readings of a step to apply under ``belief`` (the rule above), and how many are withheld."""
    models: dict[tuple[int, int], set[str]] = {}
    for m in readings:
        models.setdefault((m.observer, m.target), set()).add(m.model)
    moments: dict[int, tuple[np.ndarray, float]] = {}

    def end(var: int) -> tuple[np.ndarray, float]:
        if var not in moments:
            mu, cov = marginal_moments(belief, var)
            moments[var] = (mu, float(np.sqrt(max(float(np.linalg.eigvalsh(cov)[-1]), 0.0))))
        return moments[var]

    kept: list[Measurement] = []
    for m in readings:
        if (not fixes_relative_position(models[(m.observer, m.target)], belief.d)
                and m.observer in belief.var_ids and m.target in belief.var_ids):
            (mu_i, _), (mu_j, s_j) = end(m.observer), end(m.target)
            if REFERENCE_SEPARATION * s_j > float(np.linalg.norm(mu_j - mu_i)):
                continue
        kept.append(m)
    return kept, len(readings) - len(kept)
