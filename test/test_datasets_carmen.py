"""The Carmen log reader: the committed excerpt of the Intel Research Lab log, and one hostile file for
every rejection (each stops with one line naming the file and the line, and nothing is returned)."""

from __future__ import annotations

import gzip
import math
from pathlib import Path

import numpy as np
import pytest

from dmsmd_ros.core import limits
from dmsmd_ros.datasets import errors, textfile
from dmsmd_ros.datasets.carmen import read_carmen
from dmsmd_ros.datasets.errors import DataFileError

DATA = Path(__file__).parent / "data"
EXCERPT = DATA / "intel_excerpt.log"


def _lines() -> list[str]:
    return EXCERPT.read_text().splitlines()


def _flaser_lines() -> list[int]:
    return [k for k, line in enumerate(_lines()) if line.startswith("FLASER")]


def _write(tmp_path: Path, lines: list[str], name: str = "log.txt") -> Path:
    p = tmp_path / name
    p.write_text("\n".join(lines) + "\n")
    return p


def _reject(path: Path, line: int | None, match: str, **kw) -> DataFileError:
    with pytest.raises(DataFileError) as info:
        read_carmen(path, **kw)
    exc = info.value
    assert exc.path == str(path) and exc.line == line, str(exc)
    assert "\n" not in str(exc) and str(exc).startswith(str(path))
    if line is not None:
        assert f"line {line}:" in str(exc)
    assert match in exc.reason, str(exc)
    return exc


def test_the_excerpt_reads_as_the_log_says():
    log = read_carmen(EXCERPT)
    assert len(log) == 120 and log.beams == 180
    # the file's own fields, read independently
    first = _lines()[_flaser_lines()[0]].split()
    np.testing.assert_array_equal(log.ranges[0], [float(v) for v in first[2:182]])
    np.testing.assert_array_equal(log.poses[0], [float(v) for v in first[182:185]])
    assert log.times[0] == float(first[188]) and log.line_numbers[0] == _flaser_lines()[0] + 1
    # Carmen's angles of an old FLASER line with 180 beams: 1 degree apart from -90 degrees
    assert log.angle_min == pytest.approx(-math.pi / 2) and log.angle_increment == pytest.approx(math.pi / 180)
    # the no-return value is the repeated largest reading, 81.83 m
    assert log.no_return == 81.83 and 0.01 < log.no_return_share() < 0.1
    assert log.skipped["ODOM"] > 100 and log.skipped["NEFF"] == 120 and log.skipped["PARAM"] == 2
    with pytest.raises(ValueError):
        log.ranges[0, 0] = 1.0  # read-only


def test_gzip_and_plain_give_the_same_log(tmp_path):
    gz = tmp_path / "intel.log.gz"
    gz.write_bytes(gzip.compress(EXCERPT.read_bytes()))
    named_plain = tmp_path / "looks_plain.log"  # the magic bytes decide, not the name
    named_plain.write_bytes(gz.read_bytes())
    a, b, c = read_carmen(EXCERPT), read_carmen(gz), read_carmen(named_plain)
    for other in (b, c):
        np.testing.assert_array_equal(a.ranges, other.ranges)
        np.testing.assert_array_equal(a.poses, other.poses)
        np.testing.assert_array_equal(a.line_numbers, other.line_numbers)
    assert textfile.sha256(gz) != textfile.sha256(EXCERPT)


def test_param_lines_and_the_callers_angles(tmp_path):
    lines = _lines()
    lines.insert(3, "PARAM laser_front_laser_resolution 0.5 nohost 0")
    lines.insert(3, "PARAM laser_front_laser_fov 90 nohost 0")
    lines.insert(3, "PARAM robot_front_laser_max 50.0 nohost 0")
    p = _write(tmp_path, lines)
    log = read_carmen(p)
    assert log.angle_min == pytest.approx(math.radians(-45)) and log.angle_increment == pytest.approx(math.radians(0.5))
    assert log.no_return == 50.0
    given = read_carmen(p, fov_deg=180, resolution_deg=1.0)
    assert given.angle_min == pytest.approx(-math.pi / 2) and given.angle_increment == pytest.approx(math.pi / 180)


def test_an_odd_beam_count_puts_a_beam_on_each_edge(tmp_path):
    ranges = " ".join(["1.0"] * 181)
    p = _write(tmp_path, [f"FLASER 181 {ranges} 0 0 0 0 0 0 1.0 host 1.0"])
    log = read_carmen(p)
    assert log.angle_min == pytest.approx(-math.pi / 2) and log.angle_increment == pytest.approx(math.pi / 180)
    assert log.no_return is not None  # 181 equal readings: the largest repeats (a log of one wall distance)


def _edit(k: int, fn) -> list[str]:
    """The excerpt with FLASER line ``k`` (0-based among the scans) changed by ``fn(tokens) -> tokens``."""
    lines = _lines()
    at = _flaser_lines()[k]
    lines[at] = " ".join(fn(lines[at].split()))
    return lines


def _line_of(k: int) -> int:
    return _flaser_lines()[k] + 1


@pytest.mark.parametrize("name, edit, match", [
    ("fewer ranges than the count", lambda t: t[:2] + t[2:150] + t[182:], "values after the count 180"),
    ("trailing values", lambda t: [*t, "1", "2", "3", "4"], "at most"),
    ("a non-number", lambda t: [*t[:5], "1.2.3", *t[6:]], "field 4 '1.2.3' is not a number"),
    ("NaN", lambda t: [*t[:5], "nan", *t[6:]], "not a finite number"),
    ("infinity", lambda t: [*t[:5], "inf", *t[6:]], "not a finite number"),
    ("a negative range", lambda t: [*t[:5], "-0.5", *t[6:]], "range 4 is negative"),
    ("a range beyond the limit", lambda t: [*t[:5], "5000", *t[6:]], "exceeds"),
    ("a NaN pose", lambda t: [*t[:183], "nan", *t[184:]], "not a finite number"),
    ("a pose beyond the limit", lambda t: [*t[:182], "1e7", *t[183:]], "lies beyond"),
    ("a jump", lambda t: [*t[:182], str(float(t[182]) + 30.0), *t[183:]], "the pose jumps"),
    ("a beam count that is no integer", lambda t: [t[0], "18x", *t[2:]], "beam count '18x'"),
    ("a zero beam count", lambda t: [t[0], "0", *t[2:]], "must lie in 1.."),
    ("a changed beam count", lambda t: [t[0], "179", *t[2:181], *t[182:]], "179 beams, but"),
])
def test_a_bad_scan_line_is_named_by_file_and_line(tmp_path, name, edit, match):
    p = _write(tmp_path, _edit(60, edit))
    _reject(p, _line_of(60), match)


def test_a_jump_is_measured_against_the_previous_scan_and_the_limit_is_the_callers(tmp_path):
    log = read_carmen(EXCERPT)
    steps = np.hypot(*np.diff(log.poses[:, :2], axis=0).T)
    assert steps.max() < 1.2  # the log's own steps
    step = log.poses[60, :2] - log.poses[59, :2]
    jump = steps.max() + 0.3  # moved on along its own step: a jump above every step of the log, below 2 m
    moved = log.poses[59, :2] + step / np.linalg.norm(step) * jump
    p = _write(tmp_path, _edit(60, lambda t: [*t[:182], repr(float(moved[0])), repr(float(moved[1])), *t[184:]]))
    read_carmen(p)  # below the default 2 m
    exc = _reject(p, _line_of(60), f"the pose jumps {jump:.3g} m", max_pose_jump=jump - 0.01)
    assert f"(line {_line_of(59)})" in exc.reason
    assert limits.MAX_POSE_JUMP == 2.0


def test_other_bad_lines(tmp_path):
    lines = _lines()
    _reject(_write(tmp_path, [*lines[:10], "12 garbage 3", *lines[10:]], "a.log"), 11, "is not a Carmen message name")
    _reject(_write(tmp_path, [*lines[:3], "PARAM robot_front_laser_max -3 nohost 0", *lines[3:]], "b.log"), 4,
            "must lie in (0")
    _reject(_write(tmp_path, [*lines[:3], "PARAM laser_front_laser_fov abc", *lines[3:]], "c.log"), 4,
            "is not a number")
    _reject(_write(tmp_path, [*lines[:3], "PARAM", *lines[3:]], "d.log"), 4, "without a name")
    _reject(_write(tmp_path, [line for line in lines if not line.startswith("FLASER")], "e.log"), None,
            "no FLASER line (read: NEFF (120), ODOM")
    bad = tmp_path / "f.log"
    bad.write_bytes(EXCERPT.read_bytes()[:5000] + b"\xff\xfe\n" + EXCERPT.read_bytes()[5000:])
    with pytest.raises(DataFileError, match="not UTF-8"):
        read_carmen(bad)
    _reject(tmp_path / "missing.log", None, "No such file")


def test_a_bad_last_line_still_rejects_the_whole_file(tmp_path):
    """Nothing half-read is returned: the error comes before any scan is handed out."""
    k = len(_flaser_lines()) - 1
    p = _write(tmp_path, _edit(k, lambda t: [*t[:5], "x", *t[6:]]))
    _reject(p, _line_of(k), "is not a number")


def test_a_truncated_or_corrupt_gzip_is_named_by_the_line_where_it_breaks(tmp_path):
    data = gzip.compress(EXCERPT.read_bytes())
    cut = tmp_path / "cut.log.gz"
    cut.write_bytes(data[:len(data) // 2])
    exc = _reject(cut, _truncated_line(cut), "truncated gzip stream")
    assert exc.line > 10
    broken = bytearray(data)
    broken[-6] ^= 0xFF  # the CRC / size trailer: every line decodes, the check at the end fails
    bad = tmp_path / "crc.log.gz"
    bad.write_bytes(bytes(broken))
    with pytest.raises(DataFileError, match="corrupt gzip stream") as info:
        read_carmen(bad)
    assert info.value.line == len(_lines()) + 1


def _truncated_line(path: Path) -> int:
    """The line at which the stream breaks: one more than the complete lines decompressed before it."""
    complete = 0
    with gzip.open(path, "rb") as fh:
        try:
            for _ in fh:
                complete += 1
        except EOFError:
            pass
    return complete + 1


def test_limits_on_line_length_and_file_size(tmp_path, monkeypatch):
    monkeypatch.setattr(limits, "MAX_DATA_LINE_CHARS", 500)
    _reject(EXCERPT, 1 + next(k for k, line in enumerate(_lines()) if len(line) > 500), "longer than 500")
    monkeypatch.setattr(limits, "MAX_DATA_LINE_CHARS", 1 << 20)
    monkeypatch.setattr(limits, "MAX_DATA_FILE_BYTES", 10_000)
    exc = _reject(EXCERPT, _nth_byte_line(10_000), "more than 10,000 bytes")
    assert exc.line > 1
    monkeypatch.setattr(limits, "MAX_DATA_FILE_BYTES", 1 << 30)
    monkeypatch.setattr(limits, "MAX_LOG_SCANS", 50)
    _reject(EXCERPT, _line_of(50), "more than 50 FLASER scans")


def _nth_byte_line(n: int) -> int:
    total = 0
    for k, line in enumerate(EXCERPT.read_bytes().splitlines(keepends=True)):
        total += len(line)
        if total > n:
            return k + 1
    raise AssertionError


def test_the_reader_refuses_bad_options():
    for kw in ({"max_pose_jump": 0.0}, {"max_pose_jump": math.nan}, {"fov_deg": 0}, {"resolution_deg": 400}):
        with pytest.raises(ValueError):
            read_carmen(EXCERPT, **kw)


def test_the_error_is_one_line_and_report_exits_2(capsys):
    exc = DataFileError("a/b.log", "a reason\nwith a line break and " + "x" * 1000, 7)
    assert str(exc).startswith("a/b.log, line 7: a reason with a line break") and "\n" not in str(exc)
    assert len(exc.reason) <= 300
    assert errors.report(exc) == errors.EXIT_BAD_DATA == 2
    err = capsys.readouterr().err
    assert err.count("\n") == 1 and err.startswith("error: a/b.log, line 7: ")
    assert str(DataFileError("x.log", "whole file")) == "x.log: whole file"
