"""The landmark robots' own layouts on ``std_msgs/Float64MultiArray``: sightings and landmark estimates.

* **sightings** (msg_schemas/landmark_sightings.md) — what the player publishes on
  ``robot_<i>/landmark_sightings``, one message per time window: sections ``header`` =
  ``[version, robot, step, k]`` and ``sightings`` = ``k`` rows of ``landmark, range, bearing, x, y,
  heading, time`` (the sensor pose of each sighting; the time in seconds from the first window's start).
  :func:`decode_sightings` checks everything against what the receiving robot expects
  (:class:`SightingsExpect`) and raises :class:`~.wire.WireError` naming the first failure; its reason is
  the rejection counter (``rejected.<reason>``).
* **landmark estimate** (msg_schemas/landmark_estimate.md) — what a robot publishes on
  ``landmark_agent_<i>/landmarks``: ``header`` = ``[version, robot, step, k]`` and ``landmarks`` = ``k``
  rows of ``landmark, x, y, cov_xx, cov_xy, cov_yy`` (the marginal of each landmark it holds).

Both are read back by the report from a recording (:func:`decode_landmark_estimate`, :func:`decode_sightings`
with :data:`ANY_SIGHTINGS`).
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from ...core import likelihoods, limits
from . import cdr
from .wire import MAX_MAGNITUDE, WireError, _sections

VERSION = 1
SIGHTING_WIDTH = 7
ESTIMATE_WIDTH = 6
SIGHTINGS_SECTIONS = ("header", "sightings")
ESTIMATE_SECTIONS = ("header", "landmarks")


def _dims(labels: tuple[str, str], k: int, width: int) -> tuple[tuple[str, int, int], ...]:
    return ((labels[0], 4, 4), (labels[1], k * width, k * width))


def encode_sightings(robot: int, step: int, rows: np.ndarray) -> bytes:
    """CDR bytes of one window's sightings (``rows`` ``(k, 7)``, module docstring)."""
    rows = np.asarray(rows, dtype=float).reshape(-1, SIGHTING_WIDTH)
    data = np.concatenate([[VERSION, robot, step, len(rows)], rows.ravel()])
    return cdr.encode(_dims(SIGHTINGS_SECTIONS, len(rows), SIGHTING_WIDTH), data)


@dataclass(frozen=True)
class SightingsExpect:
    """What robot ``robot`` accepts on its sightings topic: steps ``0..steps-1`` of windows ``window``
    seconds wide, landmarks among ``held`` (None: any of ``0..n_landmarks-1``), measurements of ``model``."""

    robot: int | None
    steps: int
    window: float
    n_landmarks: int
    held: frozenset[int] | None = None
    model: str = "pose_range_bearing"

    @property
    def max_bytes(self) -> int:
        return len(encode_sightings(0, 0, np.zeros((limits.MAX_READINGS_PER_WINDOW, SIGHTING_WIDTH))))


#: what the report accepts (any robot, step and landmark)
ANY_SIGHTINGS = SightingsExpect(None, 2**31, float("inf"), limits.MAX_LANDMARKS)


def _integer(x: float, what: str, lo: int, hi: int, reason: str = "malformed") -> int:
    if not (lo <= x < hi and x == int(x)):
        raise WireError(reason, f"{what} must be an integer in [{lo}, {hi}), got {x!r}")
    return int(x)


def decode_sightings(msg: bytes, expect: SightingsExpect) -> tuple[int, np.ndarray]:
    """``(step, rows (k, 7))`` of a sightings message, every value checked (module docstring)."""
    data, (header, rows), _ = _sections(msg, SIGHTINGS_SECTIONS)
    if len(header) != 4:
        raise WireError("malformed", f"header must have 4 numbers, got {len(header)}")
    if not np.all(np.isfinite(data)):
        raise WireError("not_finite", "a value is NaN or infinite")
    if float(np.max(np.abs(data), initial=0.0)) > MAX_MAGNITUDE:
        raise WireError("malformed", f"a value beyond {MAX_MAGNITUDE:g}")
    version, robot, step, k = header.tolist()
    if version != VERSION:
        raise WireError("version", f"layout version {version!r}, this robot reads {VERSION}")
    if expect.robot is not None and robot != expect.robot:
        raise WireError("wrong_robot", f"sightings of robot {robot!r} on robot {expect.robot}'s topic")
    step = _integer(step, "step", 0, expect.steps, "step")
    k = _integer(k, "the number of sightings", 0, limits.MAX_READINGS_PER_WINDOW + 1)
    if len(rows) != k * SIGHTING_WIDTH:
        raise WireError("malformed", f"{k} sightings need {k * SIGHTING_WIDTH} numbers, got {len(rows)}")
    rows = rows.reshape(k, SIGHTING_WIDTH).copy()
    for r in rows:
        v = r[0]
        if not (0 <= v < expect.n_landmarks and v == int(v)):
            raise WireError("unknown_landmark", f"landmark {v!r}: the landmarks are 0..{expect.n_landmarks - 1}")
        if expect.held is not None and int(v) not in expect.held:
            raise WireError("unknown_landmark", f"landmark {int(v)} is not one this robot holds")
    model = likelihoods.KNOWN_POSE_MODELS[expect.model]
    bad = np.flatnonzero(~model.z_valid(rows[:, 1:3]))
    if bad.size:
        raise WireError("measurement", f"sighting {int(bad[0])}: {model.z_problem(rows[bad[0], 1:3])}")
    for r in rows:
        problem = model.pose_problem(r[3:6])
        if problem is None and not (np.all(np.abs(r[3:5]) <= limits.MAX_COORDINATE) and abs(r[5]) <= 2 * np.pi):
            problem = f"sensor pose {r[3:6].tolist()} beyond the limits (|x|, |y| <= {limits.MAX_COORDINATE:g} m, " \
                "|heading| <= 2 pi)"
        if problem is not None:
            raise WireError("pose", problem)
    if np.isfinite(expect.window):
        lo, hi = step * expect.window, (step + 1) * expect.window
        # the window's bounds, up to the rounding of its start (a time offset of a Unix time)
        slack = 1e-6 * max(1.0, hi)
        outside = np.flatnonzero((rows[:, 6] < lo - slack) | (rows[:, 6] >= hi + slack))
        if outside.size:
            raise WireError("window", f"sighting {int(outside[0])} at {rows[outside[0], 6]!r} s is outside step "
                            f"{step}'s window [{lo:g}, {hi:g}) s")
    return step, rows


def encode_landmark_estimate(robot: int, step: int, ids: np.ndarray, means: np.ndarray, covs: np.ndarray) -> bytes:
    """CDR bytes of a robot's landmark marginals (module docstring)."""
    ids = np.asarray(ids, dtype=float).reshape(-1)
    means = np.asarray(means, dtype=float).reshape(-1, 2)
    covs = np.asarray(covs, dtype=float).reshape(-1, 2, 2)
    rows = np.column_stack([ids, means, covs[:, 0, 0], covs[:, 0, 1], covs[:, 1, 1]])
    data = np.concatenate([[VERSION, robot, step, len(ids)], rows.ravel()])
    return cdr.encode(_dims(ESTIMATE_SECTIONS, len(ids), ESTIMATE_WIDTH), data)


def decode_landmark_estimate(msg: bytes) -> tuple[int, int, np.ndarray, np.ndarray, np.ndarray]:
    """``(robot, step, ids (k,), means (k, 2), covs (k, 2, 2))``; a :class:`WireError` for a malformed one."""
    data, (header, rows), _ = _sections(msg, ESTIMATE_SECTIONS)
    if len(header) != 4 or header[0] != VERSION or not np.all(np.isfinite(data)):
        raise WireError("malformed", "not a landmark estimate of layout version 1")
    robot = _integer(header[1], "robot", 0, limits.MAX_AGENTS)
    step = _integer(header[2], "step", 0, 2**53)
    k = _integer(header[3], "k", 0, limits.MAX_LANDMARKS + 1)
    if len(rows) != k * ESTIMATE_WIDTH:
        raise WireError("malformed", f"{k} landmarks need {k * ESTIMATE_WIDTH} numbers, got {len(rows)}")
    r = rows.reshape(k, ESTIMATE_WIDTH)
    covs = np.stack([np.stack([r[:, 3], r[:, 4]], -1), np.stack([r[:, 4], r[:, 5]], -1)], -2)
    return robot, step, r[:, 0].astype(np.int64), r[:, 1:3].copy(), covs


__all__ = ["ANY_SIGHTINGS", "SightingsExpect", "decode_landmark_estimate", "decode_sightings",
           "encode_landmark_estimate", "encode_sightings"]
