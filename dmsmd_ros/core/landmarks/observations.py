"""Known-pose observations: a time-ordered stream of sightings of landmarks by agents, and its windows.

Each sighting ``k`` is agent ``agents[k]`` measuring landmark ``variables[k]`` at ``times[k]`` from
the sensor pose ``poses[k]`` (``x, y, heading``), the measurement ``z[k]`` (range and bearing for
:mod:`~dmsmd_ros.core.likelihoods.pose_range_bearing`).  A dataset reader
(:mod:`dmsmd_ros.datasets.mrclam`) or the simulator (:mod:`.synthetic`) makes one; the landmark
problem (:mod:`.problem`) cuts it into steps:

**Windows.**  Step ``t`` holds the sightings with ``start + t width <= time < start + (t+1) width``,
``start`` the first sighting's time (or a given one); there are ``floor((last - start) / width) + 1``
steps.  A step without sightings is a pooling-only step.
"""

from __future__ import annotations

from collections.abc import Sequence
from dataclasses import dataclass
from functools import cached_property

import numpy as np

from .. import limits


class ObservationError(ValueError):
    """Observations that do not fit together (shapes, ids, order, non-finite numbers)."""


@dataclass(frozen=True, eq=False)
class KnownPoseObservations:
    n_agents: int
    n_variables: int
    times: np.ndarray  # (N,) non-decreasing
    agents: np.ndarray  # (N,) in 0..n_agents-1
    variables: np.ndarray  # (N,) in 0..n_variables-1
    poses: np.ndarray  # (N, 3)
    z: np.ndarray  # (N, m)

    def __post_init__(self) -> None:
        set_ = object.__setattr__
        n = len(np.asarray(self.times))
        if n > limits.MAX_KNOWN_POSE_MEASUREMENTS:
            raise ObservationError(f"{n:,} measurements; at most {limits.MAX_KNOWN_POSE_MEASUREMENTS:,} are accepted")
        if not 1 <= self.n_agents <= limits.MAX_AGENTS or not 1 <= self.n_variables <= limits.MAX_LANDMARKS:
            raise ObservationError(f"{self.n_agents} agents and {self.n_variables} landmarks: outside the limits")
        times = np.asarray(self.times, dtype=float).reshape(-1)
        agents = np.asarray(self.agents, dtype=np.int64).reshape(-1)
        variables = np.asarray(self.variables, dtype=np.int64).reshape(-1)
        poses = np.asarray(self.poses, dtype=float).reshape(n, 3)
        z = np.asarray(self.z, dtype=float)
        z = z.reshape(n, -1) if n else z.reshape(0, max(1, z.shape[-1] if z.ndim > 1 else 1))
        if not (len(agents) == len(variables) == n):
            raise ObservationError("times, agents, variables, poses and z must have one row per measurement")
        if not (np.all(np.isfinite(times)) and np.all(np.isfinite(poses)) and np.all(np.isfinite(z))):
            raise ObservationError("times, poses and measurements must be finite")
        if n and (np.any(np.diff(times) < 0)):
            raise ObservationError("times must not decrease")
        if n and not (agents.min() >= 0 and agents.max() < self.n_agents):
            raise ObservationError(f"agent ids must lie in 0..{self.n_agents - 1}")
        if n and not (variables.min() >= 0 and variables.max() < self.n_variables):
            raise ObservationError(f"landmark ids must lie in 0..{self.n_variables - 1}")
        if n and np.max(np.abs(poses[:, :2])) > limits.MAX_COORDINATE:
            raise ObservationError(f"sensor positions must lie within ±{limits.MAX_COORDINATE:g}")
        for name, a in (("times", times), ("agents", agents), ("variables", variables), ("poses", poses), ("z", z)):
            a.setflags(write=False)
            set_(self, name, a)

    @classmethod
    def from_parts(cls, parts: Sequence[tuple[np.ndarray, np.ndarray, np.ndarray, np.ndarray, np.ndarray]],
                   n_agents: int, n_variables: int) -> KnownPoseObservations:
        """Concatenated ``(times, agents, variables, poses, z)`` parts, ordered by time (ties: the
        parts' order, then the order within a part)."""
        if not parts:
            raise ObservationError("no observations")
        cat = [np.concatenate([p[k] for p in parts]) for k in range(5)]
        order = np.argsort(cat[0], kind="stable")
        return cls(n_agents, n_variables, *(a[order] for a in cat))

    def __len__(self) -> int:
        return len(self.times)

    def select(self, keep: np.ndarray) -> KnownPoseObservations:
        """The observations where ``keep`` (a boolean mask or indices) holds."""
        return KnownPoseObservations(self.n_agents, self.n_variables, self.times[keep], self.agents[keep],
                                     self.variables[keep], self.poses[keep], self.z[keep])

    @cached_property
    def first_sightings(self) -> np.ndarray:
        """``(n_agents, n_variables)``: the index of each agent's first sighting of each landmark, -1 if none."""
        return self.sightings(1, per_agent=True)[..., 0]

    def sightings(self, count: int, per_agent: bool) -> np.ndarray:
        """The indices of the first ``count`` sightings of each landmark (by anyone: ``(L, count)``;
        by each agent: ``(n_agents, L, count)``), -1 where there are fewer."""
        key = self.agents * self.n_variables + self.variables if per_agent else self.variables.copy()
        groups = self.n_agents * self.n_variables if per_agent else self.n_variables
        order = np.argsort(key, kind="stable")  # time order within each group
        sorted_key = key[order]
        start = np.searchsorted(sorted_key, sorted_key, side="left")
        rank = np.arange(len(order)) - start
        keep = rank < count
        out = np.full((groups, count), -1, dtype=np.int64)
        out[sorted_key[keep], rank[keep]] = order[keep]
        return out.reshape(self.n_agents, self.n_variables, count) if per_agent else out


@dataclass(frozen=True, eq=False)
class Windows:
    """The steps of a run: ``start``, ``width`` and ``offsets`` (step t holds sightings
    ``offsets[t] .. offsets[t+1] - 1`` of the time-ordered stream)."""

    start: float
    width: float
    offsets: np.ndarray  # (steps + 1,)

    @property
    def steps(self) -> int:
        return len(self.offsets) - 1

    def of(self, t: int) -> slice:
        return slice(int(self.offsets[t]), int(self.offsets[t + 1]))

    @property
    def step_of_measurement(self) -> np.ndarray:
        """The step of every sighting, ``(N,)``."""
        return np.repeat(np.arange(self.steps), np.diff(self.offsets))


def windows(obs: KnownPoseObservations, width: float, start: float | None = None) -> Windows:
    """Cut the stream into steps of ``width`` seconds (module docstring)."""
    if isinstance(width, bool) or not isinstance(width, (int, float)) or not (
            np.isfinite(width) and width >= limits.MIN_WINDOW):
        raise ObservationError(f"the window must be a number of seconds >= {limits.MIN_WINDOW:g}, got {width!r}")
    if not len(obs):
        raise ObservationError("no observations to cut into windows")
    t0 = float(obs.times[0]) if start is None else float(start)
    if not t0 <= obs.times[0]:
        raise ObservationError(f"the windows start at {t0!r}, after the first sighting ({obs.times[0]!r})")
    steps = int(np.floor((obs.times[-1] - t0) / width)) + 1
    if steps > limits.MAX_WINDOWS:
        raise ObservationError(f"{steps:,} windows of {width:g} s; at most {limits.MAX_WINDOWS:,} are accepted")
    step = np.minimum(np.floor((obs.times - t0) / width).astype(np.int64), steps - 1)
    offsets = np.searchsorted(step, np.arange(steps + 1), side="left")
    return Windows(t0, float(width), offsets)
