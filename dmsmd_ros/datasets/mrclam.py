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

**Bad input** stops the read with a :class:`~.errors.DataFileError` naming the file and the line
(files are read line by line by :func:`.textfile.lines`, gzipped or plain, within the limits): a
line with another number of fields, a field that is not a number (or not an integer where one is
due), NaN or infinity, a time that goes backwards (Vicon times must increase strictly, measurement
times must not decrease), a barcode that ``Barcodes.dat`` does not list, a subject or barcode listed
twice, a negative range or one above :data:`~dmsmd_ros.core.limits.MAX_RANGE`, a bearing outside
[-pi, pi], a coordinate beyond the limits, a truncated or corrupt gzip stream, text that is not
UTF-8.  ``python -m dmsmd_ros.datasets.mrclam DIR`` reads a directory and prints what it holds; on
bad input it prints that one line (``error: <file>, line <n>: <reason>``) and exits with status 2.
"""

from __future__ import annotations

import argparse
import math
import sys
from collections.abc import Callable, Sequence
from dataclasses import dataclass, field
from pathlib import Path

import numpy as np

from ..core import limits
from ..core.landmarks.observations import KnownPoseObservations
from .errors import DataFileError, report, show
from .textfile import lines, numbers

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
    raise DataFileError(directory / stem, "missing (neither it nor its .gz is in the directory)")


#: a check of a table's rows: the rows it marks, and the reason of a marked row
_Check = tuple[np.ndarray, Callable[[int], str]]


@dataclass(frozen=True)
class _Table:
    """The data lines of a file: ``lines`` (their numbers), ``fields`` (their tokens), ``values``
    ``(N, columns)`` (NaN where a field is not a finite number) and ``numeric`` (the rows whose
    fields all are)."""

    path: Path
    what: str
    lines: np.ndarray
    fields: list[list[str]]
    values: np.ndarray
    numeric: np.ndarray

    def stop_at_first(self, *checks: _Check) -> None:
        """The first row that is not all finite numbers or that a check marks stops the read (the
        file's first bad line, whichever check it fails); every check of a file is given at once."""
        marked = [(int(np.argmax(mask)), reason) for mask, reason in ((~self.numeric, self._not_numeric), *checks)
                  if np.any(mask)]
        if marked:
            k, reason = min(marked, key=lambda kr: kr[0])
            raise DataFileError(self.path, reason(k), int(self.lines[k]))

    def _not_numeric(self, k: int) -> str:
        try:
            numbers(self.fields[k], self.path, int(self.lines[k]), self.what)
        except DataFileError as exc:
            return exc.reason
        raise AssertionError("a numeric row was marked")  # pragma: no cover


def _table(path: Path, columns: int, what: str) -> _Table:
    """Every data line of ``path`` (:func:`.textfile.lines`; ``#`` starts a comment, blank lines are
    skipped) with exactly ``columns`` whitespace-separated fields, parsed as numbers at once (a row
    that is not all finite numbers is named by :func:`.textfile.numbers`, ``what`` naming the line,
    when :meth:`_Table.stop_at_first` finds it the first bad one)."""
    numbers_of: list[int] = []
    rows: list[list[str]] = []
    for number, text in lines(path):
        fields = text.split("#", 1)[0].split()
        if not fields:
            continue
        if len(fields) != columns:
            raise DataFileError(path, f"{len(fields)} fields, expected {columns}", number)
        numbers_of.append(number)
        rows.append(fields)
    try:
        values = np.array(rows, dtype=float).reshape(len(rows), columns)
    except ValueError:  # some field is not a number: row by row, NaN for the rows that fail
        values = np.full((len(rows), columns), np.nan)
        for k, fields in enumerate(rows):
            try:
                values[k] = np.array(fields, dtype=float)
            except ValueError:
                pass
    numeric = np.isfinite(values).all(axis=1)
    return _Table(path, what, np.array(numbers_of, dtype=np.int64), rows, values, numeric)


def _integers(table: _Table, column: int, what: str) -> tuple[np.ndarray, tuple[_Check, ...]]:
    """A column of subject or barcode numbers (0 where a row is not numeric) and its checks:
    integers written as such, in 0..MAX_SUBJECT_ID."""
    col = np.where(table.numeric, table.values[:, column], 0.0)
    written = np.array([f[column].lstrip("+-").isdigit() for f in table.fields], dtype=bool)
    outside = (col < 0) | (col > limits.MAX_SUBJECT_ID)
    return np.clip(col, -1, limits.MAX_SUBJECT_ID + 1).astype(np.int64), (
        (~written, lambda k: f"{what} {show(table.fields[k][column])} is not an integer"),
        (outside, lambda k: f"{what} {show(table.fields[k][column])} is outside 0..{limits.MAX_SUBJECT_ID}"))


def _time_checks(table: _Table, strict: bool) -> tuple[_Check, ...]:
    """Times (column 0) in [0, MAX_LOG_TIME] that never go back (``strict``: always forward)."""
    t = table.values[:, 0]
    back = np.zeros(len(t), dtype=bool)
    back[1:] = t[1:] < t[:-1]
    again = np.zeros(len(t), dtype=bool)
    if strict:
        again[1:] = t[1:] == t[:-1]
    return (((t < 0) | (t > limits.MAX_LOG_TIME),
             lambda k: f"time {table.fields[k][0]} is outside [0, {limits.MAX_LOG_TIME:g}]"),
            (back, lambda k: f"time {table.fields[k][0]} goes backwards (previous {table.fields[k - 1][0]})"),
            (again, lambda k: f"time {table.fields[k][0]} repeats the previous one"))


def _beyond(xy: np.ndarray) -> _Check:
    return (np.abs(xy).max(axis=1, initial=0.0) > limits.MAX_COORDINATE,
            lambda k: f"coordinates {xy[k].tolist()} are beyond ±{limits.MAX_COORDINATE:g}")


def _repeats(a: np.ndarray) -> np.ndarray:
    """Rows whose value an earlier row already has."""
    _, first = np.unique(a, return_index=True)
    out = np.ones(len(a), dtype=bool)
    out[first] = False
    return out


def read_barcodes(path: Path) -> dict[int, int]:
    """``barcode -> subject``; a subject or a barcode listed twice is refused."""
    table = _table(path, 2, "barcode line")
    subject, subject_checks = _integers(table, 0, "subject")
    barcode, barcode_checks = _integers(table, 1, "barcode")
    table.stop_at_first(*subject_checks, *barcode_checks,
                        (_repeats(subject), lambda k: f"subject {subject[k]} is listed twice"),
                        (_repeats(barcode), lambda k: f"barcode {barcode[k]} is listed twice"))
    if not len(barcode):
        raise DataFileError(path, "no barcodes")
    return dict(zip(barcode.tolist(), subject.tolist(), strict=True))


def read_landmarks(path: Path) -> tuple[tuple[int, ...], np.ndarray, np.ndarray]:
    """Landmark subjects, positions ``(L, 2)`` and the Vicon standard deviations ``(L, 2)``."""
    table = _table(path, 5, "landmark")
    (subjects, subject_checks), v = _integers(table, 0, "subject"), table.values
    table.stop_at_first(*subject_checks, (_repeats(subjects), lambda k: f"landmark {subjects[k]} is listed twice"),
                        _beyond(v[:, 1:3]), ((v[:, 3:5] < 0).any(axis=1), lambda k: "a standard deviation is negative"))
    if not len(subjects):
        raise DataFileError(path, "no landmarks")
    if len(subjects) > limits.MAX_LANDMARKS:
        raise DataFileError(path, f"{len(subjects):,} landmarks; at most {limits.MAX_LANDMARKS:,} are accepted")
    return tuple(subjects.tolist()), v[:, 1:3].copy(), v[:, 3:5].copy()


def read_trajectory(path: Path, robot: int) -> Trajectory:
    """Vicon poses; times must increase strictly, headings lie in [-2 pi, 2 pi] (wrapped on reading)."""
    table = _table(path, 4, "Vicon pose")
    v = table.values
    table.stop_at_first(*_time_checks(table, strict=True), _beyond(v[:, 1:3]),
                        (np.abs(v[:, 3]) > 2 * math.pi,
                         lambda k: f"orientation {table.fields[k][3]} is outside [-2 pi, 2 pi]"))
    if len(v) < 2:
        raise DataFileError(path, f"{len(v)} pose(s); at least 2 are needed to interpolate")
    p = v[:, 1:].copy()
    p[:, 2] = _wrap(p[:, 2])
    return Trajectory(robot, v[:, 0].copy(), p)


UNKNOWN_BARCODES = ("error", "skip")


def read_readings(path: Path, robot: int, barcodes: dict[int, int],
                  unknown_barcodes: str = "error") -> tuple[Readings, int]:
    """Camera readings and the number skipped for an unknown barcode; times must not decrease, every
    barcode must be listed in ``Barcodes.dat`` (or, with ``unknown_barcodes="skip"``, is skipped)."""
    table = _table(path, 4, "reading")
    v = table.values
    b, barcode_checks = _integers(table, 1, "barcode")
    known = np.isin(b, np.fromiter(barcodes, dtype=np.int64, count=len(barcodes)))
    unknown = ~known if unknown_barcodes == "error" else np.zeros(len(b), dtype=bool)
    table.stop_at_first(*_time_checks(table, strict=False), *barcode_checks,
                        (unknown, lambda k: f"barcode {b[k]} is not listed in Barcodes.dat "
                                            "(--skip-unknown-barcodes skips such readings)"),
                        (known & ((v[:, 2] < 0) | (v[:, 2] > limits.MAX_RANGE)),
                         lambda k: f"range {table.fields[k][2]} is outside [0, {limits.MAX_RANGE:g}]"),
                        (known & (np.abs(v[:, 3]) > math.pi + _BEARING_SLACK),
                         lambda k: f"bearing {table.fields[k][3]} is outside [-pi, pi]"))
    k = v[known]
    return Readings(robot, k[:, 0].copy(), b[known], k[:, 2].copy(), _wrap(k[:, 3])), int(np.count_nonzero(~known))


def read(directory: str | Path, robots: Sequence[int] = ROBOT_SUBJECTS, unknown_barcodes: str = "error") -> Log:
    """Read a dataset directory (each file gzipped or plain) — module docstring."""
    if unknown_barcodes not in UNKNOWN_BARCODES:
        raise ValueError(f"unknown_barcodes must be one of {UNKNOWN_BARCODES}, got {unknown_barcodes!r}")
    d = Path(directory)
    if not d.is_dir():
        raise DataFileError(d, "not a directory")
    bar_path = _find(d, "Barcodes.dat")
    barcodes = read_barcodes(bar_path)
    lm_path = _find(d, "Landmark_Groundtruth.dat")
    subjects, positions, std = read_landmarks(lm_path)
    listed = set(barcodes.values())
    for s in subjects:
        if s not in listed:
            raise DataFileError(lm_path, f"landmark {s} has no barcode in {bar_path.name}")
        if s in robots:
            raise DataFileError(lm_path, f"subject {s} is a robot, not a landmark")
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
    """The command (module docstring): a :class:`~.errors.DataFileError` is one line and exit code 2."""
    try:
        return _main(list(sys.argv[1:] if argv is None else argv))
    except DataFileError as exc:
        return report(exc)


if __name__ == "__main__":
    raise SystemExit(main())
