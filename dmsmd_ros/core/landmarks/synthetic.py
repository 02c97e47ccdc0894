"""Simulated landmark problems: robots on random routes, a camera's sightings, injected outliers.

A stand-in for a real team whose truth is exact and whose noise is known (DESIGN.md §10):

* **landmarks** — ``layout="clusters"``: groups of 2–3 landmarks (the MR.CLAM arrangement) at
  random places of the arena; ``"uniform"``: uniformly at random;
* **robots** — each drives from random waypoint to random waypoint of the arena at ``speed``, heading
  along its motion; the pose is exact (the known sensor pose);
* **sightings** — every ``1 / rate`` seconds a robot sights each landmark within ``max_range`` and
  ``fov / 2`` of its heading with probability ``detection``: range and bearing with Gaussian noise
  ``sigma``; with probability ``outliers`` a range is wrong by ``U(outlier_size)`` metres, up or down
  (floored at 0) — the gross errors a robust loss is for.

Everything is drawn from ``numpy.random.default_rng(seed)``: the same seed gives the same problem.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from ..likelihoods import KNOWN_POSE_MODELS, wrap_angle
from .observations import KnownPoseObservations

LAYOUTS = ("clusters", "uniform")


@dataclass(frozen=True)
class SyntheticTeam:
    observations: KnownPoseObservations
    landmarks: np.ndarray  # (L, 2) the truth
    paths: np.ndarray  # (n, K, 3) every robot's poses at the sample times
    times: np.ndarray  # (K,)
    outlier: np.ndarray  # (N,) which sightings got a gross error


def _landmarks(rng: np.random.Generator, count: int, arena: tuple[float, float], layout: str) -> np.ndarray:
    w, h = arena
    if layout == "uniform":
        return rng.uniform([0.5, 0.5], [w - 0.5, h - 0.5], (count, 2))
    out: list[np.ndarray] = []
    while len(out) < count:
        centre = rng.uniform([1.0, 1.0], [w - 1.0, h - 1.0])
        for _ in range(min(int(rng.integers(2, 4)), count - len(out))):
            out.append(centre + rng.uniform(-0.25, 0.25, 2))
    return np.array(out)


def _route(rng: np.random.Generator, times: np.ndarray, arena: tuple[float, float], speed: float) -> np.ndarray:
    """Poses at ``times`` along straight legs between random waypoints (heading along the leg)."""
    w, h = arena
    pos = rng.uniform([0.5, 0.5], [w - 0.5, h - 0.5])
    goal = rng.uniform([0.5, 0.5], [w - 0.5, h - 0.5])
    out = np.zeros((len(times), 3))
    dt = np.diff(times, prepend=times[0])
    for k, step in enumerate(dt):
        to_goal = goal - pos
        dist = float(np.linalg.norm(to_goal))
        if dist < 0.2:
            goal = rng.uniform([0.5, 0.5], [w - 0.5, h - 0.5])
            to_goal = goal - pos
            dist = float(np.linalg.norm(to_goal))
        heading = np.arctan2(to_goal[1], to_goal[0])
        pos = pos + min(speed * step, dist) * np.array([np.cos(heading), np.sin(heading)])
        out[k] = (pos[0], pos[1], heading)
    return out


def simulate_team(seed: int = 0, *, robots: int = 5, landmarks: int = 15, arena: tuple[float, float] = (15.0, 8.0),
                  layout: str = "clusters", duration: float = 600.0, rate: float = 2.0, speed: float = 0.25,
                  fov: float = np.radians(60.0), max_range: float = 6.0, detection: float = 0.5,
                  sigma: tuple[float, float] = (0.1, 0.01), outliers: float = 0.0,
                  outlier_size: tuple[float, float] = (2.0, 5.0)) -> SyntheticTeam:
    """A simulated team (module docstring); landmarks that no robot sights are dropped."""
    if layout not in LAYOUTS:
        raise ValueError(f"layout must be one of {', '.join(LAYOUTS)}, got {layout!r}")
    rng = np.random.default_rng(seed)
    truth = _landmarks(rng, landmarks, arena, layout)
    times = np.arange(0.0, duration, 1.0 / rate)
    paths = np.stack([_route(rng, times, arena, speed) for _ in range(robots)])
    model = KNOWN_POSE_MODELS["pose_range_bearing"]
    parts = []
    flags = []
    for a in range(robots):
        pose = np.repeat(paths[a][:, None, :], len(truth), axis=1)  # (K, L, 3)
        z = model.predict(pose, np.broadcast_to(truth, (len(times), len(truth), 2)))
        visible = (z[..., 0] <= max_range) & (z[..., 0] >= 0.3) & (np.abs(z[..., 1]) <= fov / 2)
        visible &= rng.random(visible.shape) < detection
        k, v = np.nonzero(visible)
        zk = z[k, v] + rng.normal(0.0, 1.0, (len(k), 2)) * np.asarray(sigma)
        bad = rng.random(len(k)) < outliers
        size = rng.uniform(*outlier_size, len(k)) * rng.choice([-1.0, 1.0], len(k))
        zk[:, 0] = np.maximum(np.where(bad, zk[:, 0] + size, zk[:, 0]), 0.0)
        zk[:, 1] = wrap_angle(zk[:, 1])
        parts.append((times[k] + 1e-3 * a, np.full(len(k), a), v, pose[k, v], zk))
        flags.append(bad)
    seen = np.unique(np.concatenate([p[2] for p in parts]))
    remap = np.full(len(truth), -1)
    remap[seen] = np.arange(len(seen))
    parts = [(t, a, remap[v], p, z) for t, a, v, p, z in parts]
    cat = np.concatenate([p[0] for p in parts])
    order = np.argsort(cat, kind="stable")
    obs = KnownPoseObservations.from_parts(parts, robots, len(seen))
    return SyntheticTeam(obs, truth[seen], paths, times, np.concatenate(flags)[order])
