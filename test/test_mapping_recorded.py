"""A recorded log as the robots of a mapping scenario (the committed Intel excerpt): stretches, held-out
scans, labelled points, features and holdings, the schema's source section, and bad input at the command
line (one line naming the file and the line, exit code 2)."""

from __future__ import annotations

import gzip
import math
import shutil
from pathlib import Path

import numpy as np
import pytest
import yaml

from dmsmd_ros.core.scenario import ScenarioError
from dmsmd_ros.datasets.carmen import read_carmen
from dmsmd_ros.mapping import data as mdata
from dmsmd_ros.mapping import engine
from dmsmd_ros.mapping.batch import main as batch_main
from dmsmd_ros.mapping.lidar import scan_to_points
from dmsmd_ros.mapping.poses import sent_yaw
from dmsmd_ros.mapping.recorded import stretches
from dmsmd_ros.mapping.results import load_mapping_results
from dmsmd_ros.mapping.scenario import (
    DATA_DIR_ENV,
    dump_mapping_scenario,
    load_mapping_scenario,
    mapping_scenario_from_dict,
    mapping_scenario_from_yaml,
)
from dmsmd_ros.mapping.stream import streamed_data

DATA = Path(__file__).parent / "data"
YAML = DATA / "intel_excerpt.yaml"
LOG = DATA / "intel_excerpt.log"


@pytest.fixture(scope="module")
def scenario():
    return load_mapping_scenario(YAML)


def _spec() -> dict:
    return yaml.safe_load(YAML.read_text())


def test_stretches_partition_the_log_and_overlap_by_the_set_number_of_scans():
    cores, spans = stretches(120, 7, 5)
    assert cores[0][0] == 0 and cores[-1][1] == 120
    assert all(cores[i][1] == cores[i + 1][0] for i in range(6))
    assert {b - a for a, b in cores} <= {17, 18}
    for i, ((a, b), (c, d)) in enumerate(zip(cores, spans, strict=True)):
        assert c == max(0, a - 5) and d == min(120, b + 5), i
    assert stretches(10, 3, 0)[0] == ((0, 3), (3, 7), (7, 10))


def test_held_out_scans_belong_to_their_cores_robot_and_train_nobody(scenario):
    rec = scenario.recording
    held = np.flatnonzero(rec.held_out)
    np.testing.assert_array_equal(held, np.arange(9, 120, 10))  # every 10th scan
    seen = []
    for i in range(rec.n_robots):
        train = rec.training_scans(i)
        assert not np.any(rec.held_out[train]) and np.all(np.diff(train) > 0)  # time order
        a, b = rec.stretches[i]
        assert set(train) == set(range(a, b)) - set(held)
        seen += list(rec.verification_scans(i))
        assert all(rec.owner(k) == i for k in rec.verification_scans(i))
    assert sorted(seen) == list(held)


def test_each_scan_is_lidar_scan_to_points_of_the_logs_values_as_ros_carries_them(scenario):
    rec = scenario.recording
    log = read_carmen(LOG)
    f32 = lambda v: float(np.float32(v))  # noqa: E731
    for k in (0, 37, 119):
        want = scan_to_points(f32(-math.pi / 2), f32(math.pi / 180), f32(0.1), f32(81.83),
                              log.ranges[k].astype(np.float32), float(log.poses[k, 0]), float(log.poses[k, 1]),
                              sent_yaw(float(log.poses[k, 2])), free_per_beam=1, free_margin=0.3, no_return="free",
                              no_return_range=4.0, rng=None)
        np.testing.assert_array_equal(rec.points[k].xy, want.xy)
        np.testing.assert_array_equal(rec.points[k].label, want.label)


def test_a_no_return_gives_free_points_up_to_the_cap_and_no_occupied_point(scenario):
    rec = scenario.recording
    k = int(np.argmax(np.sum(rec.ranges >= np.float32(81.83), axis=1)))
    misses = int(np.sum(rec.ranges[k] >= np.float32(81.83)))
    hits = int(np.sum((rec.ranges[k] >= np.float32(0.1)) & (rec.ranges[k] < np.float32(81.83))))
    assert misses > 5
    pts = rec.points[k]
    assert int(pts.label.sum()) == hits  # one occupied point per echo, none for a no-return
    free = pts.xy[pts.label == 0]
    dist = np.hypot(*(free - rec.poses[k, :2]).T)
    assert len(free) == 180 - int(np.sum(rec.ranges[k] < np.float32(0.1 + 0.3)))
    # the free points of the no-return beams lie at half the 4 m cap (evenly spaced, one per beam)
    assert np.sum(np.isclose(dist, 0.1 + 0.5 * (4.0 - 0.1))) >= misses
    assert dist.max() <= 81.83


def _nearest(p: np.ndarray, q: np.ndarray) -> np.ndarray:
    """Distance from each point of ``p`` to the nearest of ``q`` (brute force)."""
    return np.sqrt(np.min((p[:, None, 0] - q[None, :, 0]) ** 2 + (p[:, None, 1] - q[None, :, 1]) ** 2, axis=1))


def test_features_cover_the_scans_and_each_robot_holds_the_kernels_near_its_own_points(scenario):
    lay = scenario.layout
    rec = scenario.recording
    fs = lay.features
    thr = scenario.features.threshold
    every = np.concatenate([rec.scan_points(rec.training_scans(i)).xy for i in range(rec.n_robots)])
    x0, y0 = lay.floor.origin
    gx, gy = np.meshgrid(x0 + 0.25 + 0.5 * np.arange(round(lay.floor.width / 0.5)),
                         y0 + 0.25 + 0.5 * np.arange(round(lay.floor.height / 0.5)))
    grid = np.column_stack([gx.ravel(), gy.ravel()])
    # brute force: a grid point is a feature iff a training point lies within the threshold
    near = np.concatenate([_nearest(grid[k:k + 100], every) <= thr for k in range(0, len(grid), 100)])
    np.testing.assert_allclose(fs.points, grid[near])
    for i in (0, 3):
        own = rec.scan_points(rec.training_scans(i)).xy
        mine = np.concatenate([_nearest(fs.points[k:k + 100], own) <= thr for k in range(0, fs.n_features, 100)])
        np.testing.assert_array_equal(lay.holdings[i][:-1], np.flatnonzero(mine))
        assert lay.holdings[i][-1] == fs.bias_id
    assert lay.floor.contains(every).all()


def test_streams_are_the_training_scans_in_time_order_and_the_ros_stream_equals_them(scenario):
    a = mdata.generate(scenario)
    b = streamed_data(scenario)
    rec = scenario.recording
    for i in range(rec.n_robots):
        want = rec.scan_points(rec.training_scans(i))
        for d in (a, b):
            np.testing.assert_array_equal(d.robots[i].training.xy, want.xy)
            np.testing.assert_array_equal(d.robots[i].verification.xy, rec.scan_points(rec.verification_scans(i)).xy)
        # regions never scanned: other robots' held-out points, held kernel mass >= 0.5, no own point within 0.3 m
        e = a.robots[i].edge
        if len(e):
            mass = scenario.layout.features.index(scenario.layout.holdings[i]).held_mass(e.xy)
            assert np.all(mass >= 0.5)
            assert np.min(np.hypot(e.xy[:, None, 0] - want.xy[None, :, 0], e.xy[:, None, 1] - want.xy[None, :, 1]),
                          axis=1).min() > 0.3
    assert scenario.default_steps() == math.ceil(max(len(r.training) for r in a.robots) / 10)


def test_vectorized_and_per_robot_paths_agree_on_the_recorded_streams(scenario):
    data = mdata.generate(scenario)
    v = engine.simulate(data, "marginal", 15, path="vectorized", eval_every=15)
    r = engine.simulate(data, "marginal", 15, path="robots", eval_every=15)
    for a, b in zip(v.final, r.final, strict=True):
        np.testing.assert_allclose(a.mean, b.mean, rtol=0, atol=1e-12)
        np.testing.assert_allclose(a.info, b.info, rtol=0, atol=1e-9)


def test_the_scenario_round_trips_through_its_yaml(scenario):
    again = mapping_scenario_from_yaml(dump_mapping_scenario(scenario))
    assert again.source.resolved == str(LOG.resolve())
    for a, b in zip(again.layout.holdings, scenario.layout.holdings, strict=True):
        np.testing.assert_array_equal(a, b)
    assert again.default_steps() == scenario.default_steps()


def test_source_paths_resolve_against_the_data_dir_the_environment_or_the_yaml(tmp_path, monkeypatch):
    spec = _spec()
    (tmp_path / "d").mkdir()
    shutil.copy(LOG, tmp_path / "d" / "intel_excerpt.log")
    monkeypatch.delenv(DATA_DIR_ENV, raising=False)
    assert mapping_scenario_from_dict(spec, DATA).source.resolved == str(LOG.resolve())
    assert mapping_scenario_from_dict(spec, DATA, tmp_path / "d").source.resolved == str(tmp_path / "d" / LOG.name)
    monkeypatch.setenv(DATA_DIR_ENV, str(tmp_path / "d"))
    assert mapping_scenario_from_dict(spec, DATA).source.resolved == str(tmp_path / "d" / LOG.name)
    monkeypatch.setenv(DATA_DIR_ENV, str(tmp_path / "nowhere"))
    with pytest.raises(ScenarioError, match=r"source\.path: the log .*nowhere/intel_excerpt\.log' does not exist"):
        mapping_scenario_from_dict(spec, DATA)
    spec["source"]["path"] = str(LOG.resolve())  # absolute: as it is
    assert mapping_scenario_from_dict(spec, tmp_path).source.resolved == str(LOG.resolve())


@pytest.mark.parametrize("edit, match", [
    (lambda s: s.update(floor={"kind": "office"}), r"floor: not used with a data source"),
    (lambda s: s["robots"].update(seed=3), r"robots\.seed is not used with a data source"),
    (lambda s: s["lidar"].update(beams=90), r"lidar\.beams is not used with a data source"),
    (lambda s: s["data"].update(scan_spacing=0.2), r"data\.scan_spacing is not used"),
    (lambda s: s["features"].update(grid=[10, 10]), r"features\.grid is not used with a data source"),
    (lambda s: s["features"].pop("spacing"), r"features\.spacing is required with a data source"),
    (lambda s: s["estimation"].update(steps=10), r"estimation: give steps or passes, not both"),
    (lambda s: s["source"].update(format="rosbag"), r"source\.format must be one of carmen"),
    (lambda s: s["source"].update(max_pose_jump=-1), r"source\.max_pose_jump"),
    (lambda s: s["source"].update(sha256="0" * 64), r"source\.sha256: .* has SHA-256 [0-9a-f]{64}, the scenario"),
    (lambda s: s["source"].update(sha256="xyz"), r"source\.sha256 must be 64"),
    (lambda s: s["source"].pop("path"), r"source\.path must name the log file"),
    (lambda s: s["robots"].update(count=65), r"robots\.count must lie in 2\.\.64"),
    (lambda s: s["data"].update(holdout_every=60), r"data\.holdout_every: robot \d's core"),
    (lambda s: s["features"].update(hold="everywhere"), r"features\.hold must be one of path, observed"),
    (lambda s: s["lidar"].update(no_return_range=0), r"lidar\.no_return_range"),
    (lambda s: s["features"].update(spacing=0.001), r"features\.spacing: a 0\.001 m grid"),
])
def test_bad_source_scenarios_are_refused_naming_the_key(edit, match):
    spec = _spec()
    edit(spec)
    with pytest.raises(ScenarioError, match=match):
        mapping_scenario_from_dict(spec, DATA)


def test_recorded_only_keys_need_a_source():
    base = {"dmsmd_mapping": 1, "name": "x", "floor": {"kind": "office", "width": 16, "height": 14, "seed": 2,
                                                        "office_depth": 3.0, "corridor_width": 1.5},
            "robots": {"count": 2}}
    for sec, key, val in (("robots", "overlap_scans", 3), ("data", "holdout_every", 5), ("estimation", "passes", 1)):
        spec = {**base, sec: {**base.get(sec, {}), key: val}}
        with pytest.raises(ScenarioError, match=rf"{sec}\.{key} needs a data source"):
            mapping_scenario_from_dict(spec)


def _hostile(tmp_path: Path, fn) -> Path:
    lines = LOG.read_text().splitlines()
    at = [k for k, line in enumerate(lines) if line.startswith("FLASER")][40]
    tokens = lines[at].split()
    lines[at] = " ".join(fn(tokens))
    (tmp_path / "intel_excerpt.log").write_text("\n".join(lines) + "\n")
    shutil.copy(YAML, tmp_path / "intel_excerpt.yaml")
    return at + 1


@pytest.mark.parametrize("fn, match", [
    (lambda t: t[:100], "values after the count 180"),
    (lambda t: [*t[:9], "nan", *t[10:]], "not a finite number"),
    (lambda t: [*t[:9], "-1.5", *t[10:]], "range 8 is negative"),
    (lambda t: [*t[:9], "0x1p3", *t[10:]], "is not a number"),
    (lambda t: [*t[:182], str(float(t[182]) + 5.0), *t[183:]], "the pose jumps"),
])
def test_the_batch_command_stops_on_a_bad_log_with_one_line_and_exit_code_2(tmp_path, capsys, fn, match):
    line = _hostile(tmp_path, fn)
    out = tmp_path / "r.npz"
    code = batch_main(["--mapping", str(tmp_path / "intel_excerpt.yaml"), "--steps", "5", "--out", str(out)])
    err = capsys.readouterr().err
    assert code == 2 and err.count("\n") == 1, err
    assert f"intel_excerpt.log, line {line}: FLASER" in err and match in err, err
    assert not out.exists()


def test_a_truncated_gzip_log_stops_the_batch_command(tmp_path, capsys):
    data = gzip.compress(LOG.read_bytes())
    (tmp_path / "log.gz").write_bytes(data[:len(data) // 3])
    spec = _spec()
    spec["source"]["path"] = "log.gz"
    (tmp_path / "s.yaml").write_text(yaml.safe_dump(spec))
    assert batch_main(["--mapping", str(tmp_path / "s.yaml"), "--out", str(tmp_path / "r.npz")]) == 2
    err = capsys.readouterr().err
    assert err.count("\n") == 1 and "log.gz, line " in err and "truncated gzip stream" in err, err


def test_the_batch_command_maps_the_excerpt_and_writes_its_results(tmp_path, capsys):
    out = tmp_path / "r.npz"
    assert batch_main(["--mapping", str(YAML), "--out", str(out)]) == 0
    text = capsys.readouterr().out
    res = load_mapping_results(out)
    steps = int(res["steps"])
    assert f"{steps} steps of B = 10" in text and steps == load_mapping_scenario(YAML).default_steps()
    assert "source:" in str(res["scenario_yaml"])
