"""Reader of the UTIAS Multi-Robot Cooperative Localization and Mapping dataset (MR.CLAM).

Leung, Halpern, Barfoot and Liu, "The UTIAS Multi-Robot Cooperative Localization and Mapping
Dataset", International Journal of Robotics Research 30(8), 2011.  Each of its nine datasets is a
directory of whitespace-separated text files (``#`` comments), gzipped or plain:

* ``Barcodes.dat`` — ``subject barcode``: subjects 1..5 are the robots, the others the landmarks;
* ``Landmark_Groundtruth.dat`` — ``subject x y std_x std_y`` (Vicon, metres);
* ``RobotN_Groundtruth.dat`` — ``time x y heading`` (Vicon, about 100 Hz; Unix seconds, radians);
* ``RobotN_Measurement.dat`` — ``time barcode range bearing``: a camera reading of the subject
  with that barcode, the bearing counter-clockwise from the robot's heading.

:func:`read` reads a directory into a :class:`Log`; :func:`landmark_observations` turns it into the
landmark problem's input (:class:`~dmsmd_ros.core.landmarks.observations.KnownPoseObservations`):
every landmark reading with the sensor pose at its time.

**The sensor pose at a measurement** is the robot's Vicon pose interpolated at the measurement's
time between the two Vicon samples around it: linear in x and y, the heading along the shorter arc
(``theta_k + s wrap(theta_k+1 - theta_k)``, wrapped to (-pi, pi]).  A measurement exactly at a
sample takes that sample.  A measurement before the robot's first or after its last Vicon sample is
skipped (``outside_vicon``); one inside a gap longer than
:data:`~dmsmd_ros.core.limits.MAX_POSE_GAP` (0.5 s: Dataset 6 has gaps of 0.33 s in every robot and
of 0.56 s and 2.0 s in robot 4) is skipped too (``vicon_gap``): across such a gap a robot may have
turned, and a wrong pose is worse than a missing reading.  Readings of robots (their barcodes map to
subjects 1..5) are not landmark readings: skipped (``robot_sightings``).  Every skip is counted.

**Unknown barcodes.**  A barcode that ``Barcodes.dat`` does not list is bad input by default.  The
published Dataset 6 has six such readings (barcodes 43, 34 and 50, once to three times each among
19,377: misreads of the camera); ``unknown_barcodes="skip"`` (``--skip-unknown-barcodes``) skips
them instead and counts them (``unknown_barcodes``), which the benchmark does.

**Bad input** stops the read with a :class:`~.textlog.DatasetError` naming the file and the line:
a line with another number of fields, a field that is not a number (or not an integer where one is
due), NaN or infinity, a time that goes backwards (Vicon times must increase strictly, measurement
times must not decrease), a barcode that ``Barcodes.dat`` does not list, a subject or barcode listed
twice, a negative range or one above the limit, a bearing outside [-pi, pi], a coordinate beyond the
limits.  ``python -m dmsmd_ros.datasets.mrclam DIR`` reads a directory and prints what it holds;
on bad input it prints that one line and exits with status 2.
"""

from __future__ import annotations

import argparse
import math
from collections.abc import Sequence
from dataclasses import dataclass, field
from pathlib import Path

import numpy as np

from ..core import limits
from ..core.landmarks.observations import KnownPoseObservations
from .textlog import DatasetError, numeric_rows, run_cli

#: the robots' subject numbers (the dataset's convention)
ROBOT_SUBJECTS = (1, 2, 3, 4, 5)
#: the bearing may be a rounding step beyond pi (the files print three decimals)
_BEARING_SLACK = 1e-3


@dataclass(frozen=True)
class Trajectory:
    """One robot's ground-truth poses: ``times`` ``(K,)`` strictly increasing, ``poses`` ``(K, 3)``."""

    robot: int
    times: np.ndarray
    poses: np.ndarray


@dataclass(frozen=True)
class Readings:
    """One robot's camera readings in time order: ``times``, ``barcodes``, ``ranges``, ``bearings``."""

    robot: int
    times: np.ndarray
    barcodes: np.ndarray
    ranges: np.ndarray
    bearings: np.ndarray


@dataclass(frozen=True)
class Log:
    """A dataset directory as read: barcodes, landmark truth, each robot's trajectory and readings."""

    directory: Path
    barcodes: dict[int, int]  # barcode -> subject
    landmark_subjects: tuple[int, ...]  # in file order
    landmark_positions: np.ndarray  # (L, 2)
    landmark_std: np.ndarray  # (L, 2)
    trajectories: tuple[Trajectory, ...]  # robots in subject order
    readings: tuple[Readings, ...]
    unknown_barcodes: int = 0  # readings skipped for a barcode Barcodes.dat does not list

    @property
    def robots(self) -> tuple[int, ...]:
        return tuple(t.robot for t in self.trajectories)


@dataclass(frozen=True)
class Extraction:
    """:func:`landmark_observations`' result: the observations and what was skipped, by reason."""

    observations: KnownPoseObservations
    skipped: dict[str, int] = field(default_factory=dict)


def _find(directory: Path, stem: str) -> Path:
    """``stem`` or ``stem.gz`` in ``directory`` (the plain file first)."""
    for name in (stem, f"{stem}.gz"):
        p = directory / name
        if p.is_file():
            return p
    raise DatasetError(directory / stem, 0, "missing (neither it nor its .gz is in the directory)")


def _number(path: Path, line: int, text: str, what: str) -> float:
    try:
        v = float(text)
    except ValueError:
        raise DatasetError(path, line, f"{what} {text!r} is not a number") from None
    if not math.isfinite(v):
        raise DatasetError(path, line, f"{what} is {text} (NaN and infinity are refused)")
    return v


def _integer(path: Path, line: int, text: str, what: str) -> int:
    try:
        v = int(text)
    except ValueError:
        raise DatasetError(path, line, f"{what} {text!r} is not an integer") from None
    if not 0 <= v <= limits.MAX_SUBJECT_ID:
        raise DatasetError(path, line, f"{what} {v} is outside 0..{limits.MAX_SUBJECT_ID}")
    return v


def _time(path: Path, line: int, text: str, previous: float, strict: bool) -> float:
    t = _number(path, line, text, "time")
    if not 0 <= t <= limits.MAX_LOG_TIME:
        raise DatasetError(path, line, f"time {t!r} is outside [0, {limits.MAX_LOG_TIME:g}]")
    if t < previous or (strict and t == previous):
        raise DatasetError(path, line, f"time {text} goes backwards (previous {previous!r})" if t < previous
                           else f"time {text} repeats the previous one")
    return t


def _coordinate(path: Path, line: int, text: str, what: str) -> float:
    v = _number(path, line, text, what)
    if abs(v) > limits.MAX_COORDINATE:
        raise DatasetError(path, line, f"{what} {v!r} is beyond ±{limits.MAX_COORDINATE:g}")
    return v


def read_barcodes(path: Path) -> dict[int, int]:
    """``barcode -> subject``; a subject or a barcode listed twice is refused."""
    out: dict[int, int] = {}
    subjects: set[int] = set()
    for line, (s, b) in numeric_rows(path, 2):
        subject, barcode = _integer(path, line, s, "subject"), _integer(path, line, b, "barcode")
        if subject in subjects:
            raise DatasetError(path, line, f"subject {subject} is listed twice")
        if barcode in out:
            raise DatasetError(path, line, f"barcode {barcode} is listed twice")
        subjects.add(subject)
        out[barcode] = subject
    if not out:
        raise DatasetError(path, 0, "no barcodes")
    return out


def read_landmarks(path: Path) -> tuple[tuple[int, ...], np.ndarray, np.ndarray]:
    """Landmark subjects, positions ``(L, 2)`` and the Vicon standard deviations ``(L, 2)``."""
    subjects: list[int] = []
    rows: list[tuple[float, float, float, float]] = []
    for line, f in numeric_rows(path, 5):
        s = _integer(path, line, f[0], "subject")
        if s in subjects:
            raise DatasetError(path, line, f"landmark {s} is listed twice")
        x, y = _coordinate(path, line, f[1], "x"), _coordinate(path, line, f[2], "y")
        sx, sy = _number(path, line, f[3], "std-dev x"), _number(path, line, f[4], "std-dev y")
        if sx < 0 or sy < 0:
            raise DatasetError(path, line, "a standard deviation is negative")
        subjects.append(s)
        rows.append((x, y, sx, sy))
    if not subjects:
        raise DatasetError(path, 0, "no landmarks")
    if len(subjects) > limits.MAX_LANDMARKS:
        raise DatasetError(path, 0, f"{len(subjects):,} landmarks; at most {limits.MAX_LANDMARKS:,} are accepted")
    a = np.array(rows, dtype=float)
    return tuple(subjects), a[:, :2].copy(), a[:, 2:].copy()


def read_trajectory(path: Path, robot: int) -> Trajectory:
    """Vicon poses; times must increase strictly, headings lie in [-2 pi, 2 pi] (wrapped on reading)."""
    times: list[float] = []
    poses: list[tuple[float, float, float]] = []
    previous = -math.inf
    for line, f in numeric_rows(path, 4):
        t = _time(path, line, f[0], previous, strict=True)
        x, y = _coordinate(path, line, f[1], "x"), _coordinate(path, line, f[2], "y")
        th = _number(path, line, f[3], "orientation")
        if abs(th) > 2 * math.pi:
            raise DatasetError(path, line, f"orientation {th!r} is outside [-2 pi, 2 pi]")
        times.append(t)
        poses.append((x, y, th))
        previous = t
    if len(times) < 2:
        raise DatasetError(path, 0, f"{len(times)} pose(s); at least 2 are needed to interpolate")
    p = np.array(poses, dtype=float)
    p[:, 2] = _wrap(p[:, 2])
    return Trajectory(robot, np.array(times), p)


UNKNOWN_BARCODES = ("error", "skip")


def read_readings(path: Path, robot: int, barcodes: dict[int, int],
                  unknown_barcodes: str = "error") -> tuple[Readings, int]:
    """Camera readings and the number skipped for an unknown barcode; times must not decrease, every
    barcode must be listed in ``Barcodes.dat`` (or, with ``unknown_barcodes="skip"``, is skipped)."""
    cols: list[tuple[float, int, float, float]] = []
    previous = -math.inf
    unknown = 0
    for line, f in numeric_rows(path, 4):
        t = _time(path, line, f[0], previous, strict=False)
        b = _integer(path, line, f[1], "barcode")
        if b not in barcodes:
            if unknown_barcodes == "skip":
                unknown += 1
                previous = t
                continue
            raise DatasetError(path, line, f"barcode {b} is not listed in Barcodes.dat "
                                           "(--skip-unknown-barcodes skips such readings)")
        r = _number(path, line, f[2], "range")
        if not 0 <= r <= limits.MAX_SENSOR_RANGE:
            raise DatasetError(path, line, f"range {r!r} is outside [0, {limits.MAX_SENSOR_RANGE:g}]")
        bearing = _number(path, line, f[3], "bearing")
        if abs(bearing) > math.pi + _BEARING_SLACK:
            raise DatasetError(path, line, f"bearing {bearing!r} is outside [-pi, pi]")
        cols.append((t, b, r, bearing))
        previous = t
    a = np.array(cols, dtype=float).reshape(-1, 4)
    return Readings(robot, a[:, 0].copy(), a[:, 1].astype(np.int64), a[:, 2].copy(), _wrap(a[:, 3])), unknown


def read(directory: str | Path, robots: Sequence[int] = ROBOT_SUBJECTS, unknown_barcodes: str = "error") -> Log:
    """Read a dataset directory (each file gzipped or plain) — module docstring."""
    if unknown_barcodes not in UNKNOWN_BARCODES:
        raise ValueError(f"unknown_barcodes must be one of {UNKNOWN_BARCODES}, got {unknown_barcodes!r}")
    d = Path(directory)
    if not d.is_dir():
        raise DatasetError(d, 0, "not a directory")
    bar_path = _find(d, "Barcodes.dat")
    barcodes = read_barcodes(bar_path)
    lm_path = _find(d, "Landmark_Groundtruth.dat")
    subjects, positions, std = read_landmarks(lm_path)
    listed = set(barcodes.values())
    for s in subjects:
        if s not in listed:
            raise DatasetError(lm_path, 0, f"landmark {s} has no barcode in {bar_path.name}")
        if s in robots:
            raise DatasetError(lm_path, 0, f"subject {s} is a robot, not a landmark")
    trajectories = tuple(read_trajectory(_find(d, f"Robot{r}_Groundtruth.dat"), r) for r in robots)
    read_back = [read_readings(_find(d, f"Robot{r}_Measurement.dat"), r, barcodes, unknown_barcodes) for r in robots]
    return Log(d, barcodes, subjects, positions, std, trajectories, tuple(r for r, _ in read_back),
               sum(u for _, u in read_back))


def _wrap(a: np.ndarray) -> np.ndarray:
    from ..core.likelihoods.base import wrap_angle

    return wrap_angle(np.asarray(a, dtype=float))


#: the status of an interpolated pose (:func:`interpolate_poses`)
POSE_OK, POSE_OUTSIDE, POSE_IN_GAP = 0, 1, 2


def interpolate_poses(times: np.ndarray, poses: np.ndarray, t: np.ndarray,
                      max_gap: float = limits.MAX_POSE_GAP) -> tuple[np.ndarray, np.ndarray]:
    """The poses ``(N, 3)`` at times ``t`` (module docstring: linear in x, y; heading by the shorter
    arc) and a status per time: :data:`POSE_OK`, :data:`POSE_OUTSIDE` (before the first or after the
    last sample) or :data:`POSE_IN_GAP` (between samples more than ``max_gap`` apart)."""
    t = np.asarray(t, dtype=float)
    k = np.clip(np.searchsorted(times, t, side="right") - 1, 0, len(times) - 2)  # times[k] <= t < times[k+1]
    t0, t1 = times[k], times[k + 1]
    s = np.clip((t - t0) / (t1 - t0), 0.0, 1.0)
    p0, p1 = poses[k], poses[k + 1]
    xy = p0[:, :2] + s[:, None] * (p1[:, :2] - p0[:, :2])
    heading = _wrap(p0[:, 2] + s * _wrap(p1[:, 2] - p0[:, 2]))
    status = np.full(len(t), POSE_OK, dtype=np.int64)
    at_sample = (t == t0) | (t == t1)
    status[(t1 - t0 > max_gap) & ~at_sample] = POSE_IN_GAP
    status[(t < times[0]) | (t > times[-1])] = POSE_OUTSIDE
    return np.concatenate([xy, heading[:, None]], axis=1), status


def landmark_observations(log: Log, max_gap: float = limits.MAX_POSE_GAP) -> Extraction:
    """Every landmark reading of every robot with its sensor pose (module docstring); agents are the
    robots in subject order (0..n-1), variables the landmarks in file order (0..L-1)."""
    index = {s: k for k, s in enumerate(log.landmark_subjects)}
    skipped = {"unknown_barcodes": log.unknown_barcodes, "robot_sightings": 0, "outside_vicon": 0, "vicon_gap": 0}
    parts = []
    for agent, (traj, rd) in enumerate(zip(log.trajectories, log.readings, strict=True)):
        subject = np.array([log.barcodes[int(b)] for b in rd.barcodes], dtype=np.int64)
        is_landmark = np.array([s in index for s in subject.tolist()], dtype=bool)
        skipped["robot_sightings"] += int(np.count_nonzero(~is_landmark))
        pose, status = interpolate_poses(traj.times, traj.poses, rd.times, max_gap)
        skipped["outside_vicon"] += int(np.count_nonzero(is_landmark & (status == POSE_OUTSIDE)))
        skipped["vicon_gap"] += int(np.count_nonzero(is_landmark & (status == POSE_IN_GAP)))
        keep = is_landmark & (status == POSE_OK)
        variables = np.array([index[s] for s in subject[keep].tolist()], dtype=np.int64)
        parts.append((rd.times[keep], np.full(len(variables), agent, dtype=np.int64), variables, pose[keep],
                      np.stack([rd.ranges[keep], rd.bearings[keep]], axis=1)))
    obs = KnownPoseObservations.from_parts(parts, n_agents=len(log.trajectories),
                                           n_variables=len(log.landmark_subjects))
    return Extraction(obs, skipped)


def load(directory: str | Path, max_gap: float = limits.MAX_POSE_GAP,
         unknown_barcodes: str = "error") -> tuple[Log, Extraction]:
    """:func:`read` and :func:`landmark_observations` in one call."""
    log = read(directory, unknown_barcodes=unknown_barcodes)
    return log, landmark_observations(log, max_gap)


def _main(argv: Sequence[str]) -> int:
    p = argparse.ArgumentParser(prog="python -m dmsmd_ros.datasets.mrclam",
                                description="Read an MR.CLAM dataset directory and print what it holds.")
    p.add_argument("directory", type=Path)
    p.add_argument("--max-gap", type=float, default=limits.MAX_POSE_GAP,
                   help="longest Vicon gap (s) across which a pose is interpolated (default %(default)s)")
    p.add_argument("--skip-unknown-barcodes", action="store_true",
                   help="skip (and count) readings of barcodes that Barcodes.dat does not list, "
                        "instead of refusing the file")
    ns = p.parse_args(argv)
    log, ext = load(ns.directory, ns.max_gap, "skip" if ns.skip_unknown_barcodes else "error")
    obs = ext.observations
    print(f"{log.directory}: {len(log.robots)} robots, {len(log.landmark_subjects)} landmarks")
    for traj, rd in zip(log.trajectories, log.readings, strict=True):
        print(f"  robot {traj.robot}: {len(traj.times):,} Vicon poses over {traj.times[-1] - traj.times[0]:.1f} s, "
              f"{len(rd.times):,} readings")
    span = f"{obs.times[-1] - obs.times[0]:.1f} s" if len(obs) else "no time"
    print(f"landmark measurements kept: {len(obs):,} over {span}")
    print("skipped: " + ", ".join(f"{k} {v:,}" for k, v in ext.skipped.items()))
    return 0


def main(argv: Sequence[str] | None = None) -> int:
    return run_cli(_main, argv)


if __name__ == "__main__":
    raise SystemExit(main())
