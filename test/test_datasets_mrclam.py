"""The MR.CLAM reader: the committed excerpt, pose interpolation, and hostile files.

Every hostile file must stop the read with one error naming the file and the line, and the command
must print that one line and exit with status 2; nothing half-read is returned.
"""

from __future__ import annotations

import gzip
import math
import shutil
from pathlib import Path

import numpy as np
import pytest

from dmsmd_ros.core import limits
from dmsmd_ros.datasets import mrclam
from dmsmd_ros.datasets.errors import EXIT_BAD_DATA, DataFileError

EXCERPT = Path(__file__).parent / "data" / "mrclam6_excerpt"


def _rows(path: Path) -> list[list[str]]:
    """An independent reading: every non-comment line's fields."""
    opener = gzip.open if path.suffix == ".gz" else open
    with opener(path, "rt") as fh:
        return [ln.split() for ln in fh if ln.strip() and not ln.lstrip().startswith("#")]


def test_the_excerpt_is_read_whole():
    log = mrclam.read(EXCERPT)
    assert log.robots == (1, 2, 3, 4, 5)
    assert len(log.landmark_subjects) == 15 and log.landmark_subjects[0] == 6
    np.testing.assert_allclose(log.landmark_positions[0], [0.58831396, -4.28264845])
    for traj, rd in zip(log.trajectories, log.readings, strict=True):
        gt = _rows(EXCERPT / f"Robot{traj.robot}_Groundtruth.dat.gz")
        ms = _rows(EXCERPT / f"Robot{traj.robot}_Measurement.dat")
        assert len(traj.times) == len(gt) and len(rd.times) == len(ms)
        np.testing.assert_allclose(traj.poses[:, :2], [[float(r[1]), float(r[2])] for r in gt])
        np.testing.assert_array_equal(rd.barcodes, [int(r[1]) for r in ms])


def test_landmark_observations_keep_landmarks_and_count_the_rest():
    log, ext = mrclam.load(EXCERPT)
    obs = ext.observations
    subjects = {b: s for s, b in (map(int, r) for r in _rows(EXCERPT / "Barcodes.dat"))}
    n_landmark = sum(subjects[int(r[1])] > 5 for i in range(1, 6) for r in _rows(EXCERPT / f"Robot{i}_Measurement.dat"))
    n_robot = sum(subjects[int(r[1])] <= 5 for i in range(1, 6) for r in _rows(EXCERPT / f"Robot{i}_Measurement.dat"))
    assert ext.skipped["robot_sightings"] == n_robot
    assert len(obs) + ext.skipped["vicon_gap"] + ext.skipped["outside_vicon"] == n_landmark
    assert ext.skipped["vicon_gap"] > 0  # the excerpt's Vicon is subsampled: some readings fall in gaps
    assert np.all(np.diff(obs.times) >= 0)
    # the interpolated pose puts each landmark near where the reading says (Vicon truth, camera noise)
    implied = obs.poses[:, :2] + obs.z[:, :1] * np.stack([np.cos(obs.poses[:, 2] + obs.z[:, 1]),
                                                          np.sin(obs.poses[:, 2] + obs.z[:, 1])], -1)
    err = np.linalg.norm(implied - log.landmark_positions[obs.variables], axis=1)
    assert np.median(err) < 0.2


def test_interpolation_is_linear_in_position_and_shortest_arc_in_heading():
    times = np.array([0.0, 1.0, 2.0, 4.0])
    poses = np.array([[0.0, 0.0, 3.0], [1.0, 2.0, -3.0], [3.0, 2.0, 0.5], [3.0, 2.0, 0.5]])
    t = np.array([0.0, 0.5, 1.0, 1.25, 3.0, 4.0, -0.1, 4.1])
    p, status = mrclam.interpolate_poses(times, poses, t, max_gap=1.5)
    np.testing.assert_allclose(p[0], poses[0])
    np.testing.assert_allclose(p[1, :2], [0.5, 1.0])
    # from 3.0 to -3.0 the short way passes pi: the midpoint is pi, not 0
    assert abs(abs(p[1, 2]) - math.pi) < 1e-12
    np.testing.assert_allclose(p[3, :2], [1.5, 2.0])
    assert status.tolist() == [mrclam.POSE_OK] * 3 + [mrclam.POSE_OK, mrclam.POSE_IN_GAP, mrclam.POSE_OK,
                                                       mrclam.POSE_OUTSIDE, mrclam.POSE_OUTSIDE]


def _copy(tmp_path: Path) -> Path:
    d = tmp_path / "ds"
    shutil.copytree(EXCERPT, d)
    return d


def _edit(path: Path, line: int, text: str | None) -> None:
    """Replace (or with None delete) the 1-based ``line`` of a plain or gzipped file."""
    opener = gzip.open if path.suffix == ".gz" else open
    with opener(path, "rt") as fh:
        lines = fh.read().splitlines()
    if text is None:
        del lines[line - 1]
    else:
        lines[line - 1] = text
    with opener(path, "wt") as fh:
        fh.write("\n".join(lines) + "\n")


MEAS = "Robot2_Measurement.dat"
GT = "Robot3_Groundtruth.dat.gz"
# the excerpt's line 6 of a measurement file is its second data line (5 header lines)
HOSTILE = {
    "too few fields": (MEAS, 6, "1248444190.914 72 4.355", "3 fields, expected 4"),
    "not a number": (MEAS, 6, "1248444190.914 72 four 0.1", "reading: field 3 'four' is not a number"),
    "NaN": (MEAS, 6, "1248444190.914 72 nan -0.539", "field 3 is 'nan', not a finite number"),
    "infinite time": (MEAS, 6, "inf 72 4.355 -0.539", "field 1 is 'inf', not a finite number"),
    "time backwards": (MEAS, 6, "1248444100.0 72 4.355 -0.539", "goes backwards"),
    "unknown barcode": (MEAS, 6, "1248444190.914 99 4.355 -0.539", "barcode 99 is not listed"),
    "barcode not an integer": (MEAS, 6, "1248444190.914 7.5 4.355 -0.539", "barcode '7.5' is not an integer"),
    "negative range": (MEAS, 6, "1248444190.914 72 -0.1 -0.539", "range -0.1 is outside"),
    "range too long": (MEAS, 6, f"1248444190.914 72 {2 * limits.MAX_RANGE} -0.5", "is outside"),
    "bearing beyond pi": (MEAS, 6, "1248444190.914 72 4.355 3.3", "bearing 3.3 is outside"),
    "vicon time repeats": (GT, 6, "1248444175.103 2.6 2.5 -1.6", "repeats the previous one"),
    "vicon NaN": (GT, 6, "1248444175.403 nan 2.5 -1.6", "Vicon pose: field 2 is 'nan'"),
    "vicon orientation": (GT, 6, "1248444175.403 2.6 2.5 7.0", "orientation 7.0 is outside"),
    "subject not a number": ("Barcodes.dat", 6, "two 5", "barcode line: field 1 'two' is not a number"),
    "vicon coordinate": (GT, 6, "1248444175.403 1e9 2.5 -1.6", "are beyond"),
    "barcode twice": ("Barcodes.dat", 6, "  2 \t   5", "barcode 5 is listed twice"),
    "landmark twice": ("Landmark_Groundtruth.dat", 6, "  6 \t 0.6 \t -4.3 \t 0.0 \t 0.0", "landmark 6 is listed twice"),
}


@pytest.mark.parametrize("case", list(HOSTILE))
def test_hostile_lines_name_file_and_line_and_exit_2(tmp_path, capsys, case):
    name, line, text, reason = HOSTILE[case]
    d = _copy(tmp_path)
    _edit(d / name, line, text)
    with pytest.raises(DataFileError) as exc:
        mrclam.read(d)
    assert exc.value.path == str(d / name) and exc.value.line == line
    assert reason in str(exc.value)
    assert mrclam.main([str(d)]) == EXIT_BAD_DATA
    err = capsys.readouterr().err.strip().splitlines()
    assert len(err) == 1 and f"{d / name}, line {line}: " in err[0] and reason in err[0]


def test_the_first_bad_line_is_named_whichever_check_it_fails(tmp_path):
    d = _copy(tmp_path)
    _edit(d / MEAS, 9, "1248444190.914 72 nan -0.539")  # not a number, on a later line
    _edit(d / MEAS, 7, "1248444190.914 72 4.355 3.3")  # a bearing out of range, first
    with pytest.raises(DataFileError) as exc:
        mrclam.read(d)
    assert exc.value.line == 7 and "bearing 3.3" in str(exc.value)
    _edit(d / MEAS, 7, "1248444100.0 72 4.355 -0.539")  # now a time going back, still first
    with pytest.raises(DataFileError) as exc:
        mrclam.read(d)
    assert exc.value.line == 7 and "goes backwards" in str(exc.value)


def test_unknown_barcodes_can_be_skipped_and_counted(tmp_path):
    d = _copy(tmp_path)
    _edit(d / MEAS, 6, "1248444190.914 99 4.355 -0.539")
    log = mrclam.read(d, unknown_barcodes="skip")
    assert log.unknown_barcodes == 1
    assert mrclam.landmark_observations(log).skipped["unknown_barcodes"] == 1
    assert len(log.readings[1].times) == len(_rows(EXCERPT / MEAS)) - 1


def test_a_measurement_outside_the_vicon_span_is_skipped_and_counted(tmp_path):
    d = _copy(tmp_path)
    rows = _rows(d / MEAS)
    _edit(d / MEAS, 5, f"1248444100.000 {rows[0][1]} 3.0 0.1")  # before the first Vicon pose
    with open(d / MEAS, "a") as fh:
        fh.write("1248449999.000 63 3.0 0.1\n")  # after the last
    log = mrclam.read(d)
    _, base = mrclam.load(EXCERPT)
    ext = mrclam.landmark_observations(log)
    assert ext.skipped["outside_vicon"] == base.skipped["outside_vicon"] + 2
    # the replaced reading (and the appended one) moved to outside_vicon; the rest is unchanged
    kept = len(ext.observations) + ext.skipped["vicon_gap"]
    assert kept == len(base.observations) + base.skipped["vicon_gap"] - 1


def test_truncated_gzip_and_missing_files_are_refused(tmp_path, capsys):
    d = _copy(tmp_path)
    data = (d / GT).read_bytes()
    (d / GT).write_bytes(data[: len(data) // 2])
    with pytest.raises(DataFileError) as exc:
        mrclam.read(d)
    assert exc.value.path == str(d / GT) and "gzip stream" in str(exc.value)
    (d / GT).unlink()
    with pytest.raises(DataFileError, match="missing"):
        mrclam.read(d)
    assert mrclam.main([str(tmp_path / "nowhere")]) == EXIT_BAD_DATA
    assert "not a directory" in capsys.readouterr().err


def test_non_utf8_is_refused(tmp_path):
    d = _copy(tmp_path)
    with open(d / MEAS, "ab") as fh:
        fh.write(b"1248444300.0 72 4.3 0.1 \xff\n")
    with pytest.raises(DataFileError, match="not UTF-8"):
        mrclam.read(d)


def test_the_command_prints_a_summary(capsys):
    assert mrclam.main([str(EXCERPT)]) == 0
    out = capsys.readouterr().out
    assert "5 robots, 15 landmarks" in out and "vicon_gap" in out
