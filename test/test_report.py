"""``report RUN.mcap``: plots and a summary from the recording alone; clear errors on bad files."""

from __future__ import annotations

import json
from pathlib import Path

import numpy as np
import pytest
from recutil import record_run, run
from rosutil import unique_namespace

from dmsmd_ros.core import measurements
from dmsmd_ros.core.algorithms import centralized
from dmsmd_ros.core.gaussian import mean
from dmsmd_ros.core.scenario import make_scenario
from dmsmd_ros.report import analysis
from dmsmd_ros.report.__main__ import main as report_main
from dmsmd_ros.report.recording import ReportError, read_recording

PNG = b"\x89PNG\r\n\x1a\n"
FIGURES = ("trajectories", "error", "consensus_gap", "bytes_per_step", "final_ellipses")
STEPS, SEED = 40, 4


@pytest.fixture(scope="module")
def recorded(tmp_path_factory):
    sc = make_scenario("ring", 8, noise=2.0)
    path = tmp_path_factory.mktemp("rep") / "ring8.mcap"
    # small chunks, so that a cut file still holds complete ones
    res, _, factory = record_run(path, sc, unique_namespace("rep"), steps=STEPS, seed=SEED, chunk_size=8192)
    assert factory.error is None
    return sc, path, res


@pytest.mark.ros
def test_report_matches_the_run_and_writes_every_figure(recorded, tmp_path):
    from dmsmd_ros.ros.localization.driver import summary_row

    sc, path, res = recorded
    out = tmp_path / "out"
    assert report_main([str(path), "--out", str(out), "--quiet"]) == 0
    for name in FIGURES:
        data = (out / f"{name}.png").read_bytes()
        assert data.startswith(PNG) and len(data) > 5000, name
    v = json.loads((out / "summary.json").read_text())
    row = summary_row(res)
    assert v["complete"] is True and v["last_step"] == res.steps == STEPS and v["step_mapping"] == "exact"
    assert v["algorithm"] == "marginal" and v["agents"] == sc.n and v["edges"] == len(sc.edges)
    assert v["final_error"] == pytest.approx(row["final_error"], rel=1e-12)
    assert v["gap_to_central"] == pytest.approx(row["gap"], rel=1e-9)
    assert v["consensus_gap"] == pytest.approx(row["consensus_gap"], rel=1e-9)
    assert v["bytes_per_agent_step"] == pytest.approx(row["bytes"], rel=1e-12)
    md = (out / "summary.md").read_text()
    assert "ring8" in md and "complete" in md and all(f"({n}.png)" in md for n in FIGURES)


@pytest.mark.ros
def test_the_report_needs_no_ros(recorded, tmp_path):
    """Where no ROS package can be imported the report writes the same summary (the agents' checks of
    the recorded measurements run on the bytes, without message classes)."""
    from recutil import report_without_ros

    _, path, _ = recorded
    assert report_main([str(path), "--out", str(tmp_path / "with"), "--quiet"]) == 0
    p = report_without_ros([str(path), "--out", str(tmp_path / "without"), "--quiet"])
    assert p.returncode == 0, p.stderr
    assert (tmp_path / "without" / "summary.json").read_text() == (tmp_path / "with" / "summary.json").read_text()


@pytest.mark.ros
def test_centralized_reference_is_the_exact_posterior_of_the_recorded_measurements(recorded):
    sc, path, _ = recorded
    rec = read_recording(path)
    ts, means, note = analysis.centralized_reference(rec, STEPS)
    assert note == "" and list(ts) == list(range(STEPS + 1))
    z = measurements.generate(sc, SEED, STEPS)
    for t in (0, 1, 17, STEPS):
        exact = mean(centralized.posterior(sc, z[:t])).reshape(sc.n, sc.d)
        np.testing.assert_allclose(means[t], exact, rtol=0, atol=1e-9)


@pytest.mark.ros
def test_a_range_run_is_reported_with_centralized_gvi_and_the_batch_map(tmp_path):
    """Nonlinear measurements in a recording: the centralized reference is centralized GVI of the
    recorded measurements (= the batch simulator's, 1e-9) and the summary has the batch MAP's error."""
    from test_ros_sync import nonlinear_scenario

    from dmsmd_ros.core.map_estimate import batch_map
    from dmsmd_ros.core.simulation import simulate

    sc = nonlinear_scenario("range")
    steps, seed = 25, 2
    path = tmp_path / "range8.mcap"
    res, _, factory = record_run(path, sc, unique_namespace("repnl"), steps=steps, seed=seed)
    assert factory.error is None and res.rejected == 0
    rec = read_recording(path)
    ser = analysis.analyse(rec)
    batch = simulate(sc, "centralized", steps, seed, path="agents")
    for t in (1, 10, steps):
        np.testing.assert_allclose(ser.central_means[t], batch.trace.means[0][t].reshape(sc.n, sc.d), rtol=0,
                                   atol=1e-9)
    z = measurements.generate(sc, seed, steps)
    expected = np.linalg.norm(batch_map(sc, z).positions - sc.positions, axis=1).mean()
    assert ser.map_step == steps and ser.map_error == pytest.approx(expected, rel=1e-9)
    out = tmp_path / "out"
    assert report_main([str(path), "--out", str(out), "--quiet"]) == 0
    v = json.loads((out / "summary.json").read_text())
    assert v["map_final_error"] == pytest.approx(expected, rel=1e-9)
    assert "batch MAP" in (out / "summary.md").read_text()


@pytest.mark.ros
def test_recorded_measurements_that_an_agent_would_reject_are_left_out(tmp_path):
    """A forged recording: a negative range, a NaN and a measurement of a non-neighbour, each in one
    recorded measurement message. The report passes every recorded message through the agents' own
    check, counts the three by reason, treats them as missing (regenerated from the world's seed) and
    gives the centralized reference of the genuine measurements."""
    from dataclasses import replace

    from recutil import rewrite_messages
    from test_ros_sync import nonlinear_scenario

    from dmsmd_ros.ros.interfaces import topics, wire

    sc = nonlinear_scenario("range")
    steps, seed = 12, 2
    path, forged = tmp_path / "range8.mcap", tmp_path / "forged.mcap"
    ns = unique_namespace("repforge")
    _, _, factory = record_run(path, sc, ns, steps=steps, seed=seed)
    assert factory.error is None
    stranger = next(j for j in range(sc.n) if j != 0 and j not in sc.neighbors[0])

    def forge(topic: str, data: bytes, index: int) -> bytes:
        if topic != topics.measurements(ns, 0) or index not in (3, 5, 7):
            return data
        expect = wire.MeasurementExpect(0, {j: "range" for j in sc.neighbors[0]}, sc.d, sc.z_width)
        batch = wire.decode_measurements(data, expect)
        first = batch.rows[0]
        bad = {3: replace(first, z=np.array([-1.5])), 5: replace(first, z=np.array([np.nan])),
               7: replace(first, target=stranger)}[index]
        return wire.encode_measurements(0, batch.step, (bad, *batch.rows[1:]), sc.d, sc.z_width)

    rewrite_messages(path, forged, forge)
    genuine, rec = read_recording(path), read_recording(forged)
    ts, means, note = analysis.centralized_reference(rec, steps)
    ts0, means0, note0 = analysis.centralized_reference(genuine, steps)
    assert len(ts) == len(ts0) == steps + 1 and note0 == ""
    np.testing.assert_allclose(means, means0, rtol=0, atol=1e-12)
    assert dict(genuine.rejected_measurements) == {}
    assert dict(rec.rejected_measurements) == {"measurement_limits": 1, "non_finite": 1, "not_neighbor": 1}
    assert "3 recorded measurement messages fail the agents' checks" in note and "not_neighbor: 1" in note
    out = tmp_path / "out"
    assert report_main([str(forged), "--out", str(out), "--quiet"]) == 0
    v = json.loads((out / "summary.json").read_text())
    assert v["rejected_measurements"] == {"measurement_limits": 1, "non_finite": 1, "not_neighbor": 1}


@pytest.mark.ros
def test_estimate_trajectories_are_the_agents_estimates(recorded):
    sc, path, res = recorded
    ser = analysis.analyse(read_recording(path))
    for i in range(sc.n):
        assert list(ser.steps[i]) == list(range(STEPS + 1))
        np.testing.assert_array_equal(ser.means[i][-1], res.own_means[i])
        np.testing.assert_array_equal(ser.covs[i][-1], res.own_covs[i])


def test_estimate_steps_from_status_stamps():
    stamps = np.arange(0, 110, 10)  # estimates of steps 0..10
    status = [(15, 1), (55, 5), (101, 10)]
    s, how = analysis.estimate_steps(stamps, status)
    assert how == "exact" and list(s) == list(range(11))
    s, how = analysis.estimate_steps(np.arange(0, 60, 10), [(25, 4), (51, 10)])  # every 2nd step
    assert how == "exact" and list(s) == [0, 2, 4, 6, 8, 10]
    lost = np.delete(stamps, 3)  # estimate of step 3 lost: the check fails, steps are interpolated
    s, how = analysis.estimate_steps(lost, [(0, 0), (55, 5), (101, 10)])
    assert how == "interpolated" and s[-1] == 10 and 3 not in s
    s, how = analysis.estimate_steps(stamps[2:], status)  # recording started after step 1's estimate
    assert how == "exact" and list(s) == list(range(2, 11))
    s, how = analysis.estimate_steps(stamps, [])
    assert how == "index"


@pytest.mark.ros
def test_a_truncated_recording_is_reported_up_to_its_last_complete_chunk(recorded, tmp_path):
    from mcap.reader import make_reader

    _, path, _ = recorded
    with open(path, "rb") as f:
        chunks = make_reader(f).get_summary().chunk_indexes
    data = path.read_bytes()
    cut = tmp_path / "cut.mcap"  # in the middle of the data: inside the middle chunk
    middle = chunks[len(chunks) // 2]
    cut.write_bytes(data[: middle.chunk_start_offset + middle.chunk_length // 2])
    r = run(["-m", "dmsmd_ros.report", str(cut), "--out", str(tmp_path / "cut_rep")])
    assert r.returncode == 1, r.stderr
    assert "incomplete" in r.stderr and "Traceback" not in r.stderr
    v = json.loads((tmp_path / "cut_rep" / "summary.json").read_text())
    full = read_recording(path)
    assert v["complete"] is False and 0 < v["messages"] < full.messages
    assert 0 < v["last_step"] < STEPS
    # a cut inside the first records leaves nothing to report
    tiny = tmp_path / "tiny.mcap"
    tiny.write_bytes(data[:40])
    r = run(["-m", "dmsmd_ros.report", str(tiny), "--out", str(tmp_path / "tiny_rep")])
    assert r.returncode == 2 and r.stderr.startswith("error: ") and "Traceback" not in r.stderr, r.stderr


@pytest.mark.ros
def test_a_corrupted_chunk_stops_the_scan_with_a_clear_message(recorded, tmp_path):
    from mcap.reader import make_reader

    _, path, _ = recorded
    with open(path, "rb") as f:
        chunks = make_reader(f).get_summary().chunk_indexes
    middle = chunks[len(chunks) // 2]  # zero 16 bytes inside its compressed data
    data = bytearray(path.read_bytes())
    k = middle.chunk_start_offset + middle.chunk_length // 2
    data[k : k + 16] = bytes(16)
    bad = tmp_path / "bad.mcap"
    bad.write_bytes(bytes(data))
    r = run(["-m", "dmsmd_ros.report", str(bad), "--out", str(tmp_path / "bad_rep")])
    assert r.returncode == 1 and "Traceback" not in r.stderr, r.stderr
    assert "incomplete" in r.stderr and ("decompress" in r.stderr or "CRC" in r.stderr), r.stderr


def _write_mcap(path: Path, profile: str, topic: str) -> None:
    from mcap.writer import Writer

    with open(path, "wb") as f:
        w = Writer(f)
        w.start(profile=profile, library="test")
        sid = w.register_schema("std_msgs/msg/String", "ros2msg", b"string data\n")
        cid = w.register_channel(topic, "cdr", sid)
        w.add_message(cid, 1, b"\x00\x01\x00\x00\x03\x00\x00\x00hi\x00", 1)
        w.finish()


@pytest.mark.parametrize("case", ["text", "other_topics", "json_profile", "missing", "empty_dir"])
def test_foreign_files_are_a_clear_error(tmp_path, case):
    p = tmp_path / "x.mcap"
    if case == "text":
        p.write_text("this is not a recording\n")
    elif case == "other_topics":
        _write_mcap(p, "ros2", "/chatter")
    elif case == "json_profile":
        _write_mcap(p, "", "/dmsmd/agent_0/estimate")
    elif case == "empty_dir":
        p = tmp_path / "bag"
        p.mkdir()
    with pytest.raises(ReportError):
        read_recording(p)
    r = run(["-m", "dmsmd_ros.report", str(p), "--out", str(tmp_path / "out")])
    assert r.returncode == 2 and r.stderr.startswith("error: ") and "Traceback" not in r.stderr, r.stderr
    assert not (tmp_path / "out").exists()


@pytest.mark.ros
def test_report_of_a_bp_run_and_of_a_bag_directory(tmp_path):
    sc = make_scenario("line", 4)
    bag = tmp_path / "gabp_bag"
    _, _, factory = record_run(bag, sc, unique_namespace("gabp"), steps=12, seed=1, algorithm="gabp")
    assert factory.error is None
    assert report_main([str(bag), "--out", str(tmp_path / "out"), "--quiet"]) == 0
    v = json.loads((tmp_path / "out" / "summary.json").read_text())
    assert v["algorithm"] == "gabp" and v["consensus_gap"] is None and v["last_step"] == 12
    assert (tmp_path / "out" / "consensus_gap.png").read_bytes().startswith(PNG)


@pytest.mark.ros
def test_marginals_the_recorder_missed_are_counted_per_topic(recorded, tmp_path):
    """A recording with marginals left out: two on one topic, and every message of one step of another
    sender (all its topics, as when the recorder falls behind). The report counts each, per topic; the
    genuine recording has none missing and its sequences are all the marginals it holds."""
    from recutil import rewrite_messages

    from dmsmd_ros.ros.interfaces import cdr, topics

    sc, path, _ = recorded
    ns = read_recording(path).namespace
    to_1 = topics.marginal(ns, 0, 1)

    def drop(topic: str, data: bytes, index: int) -> bytes | None:
        if topic == to_1 and index in (3, 4):
            return None
        role = topics.parse(ns, topic)
        if role is not None and role.role == "marginal" and role.agent == 2 and int(cdr.decode(data).data[4]) == 9:
            return None
        return data

    thinned = tmp_path / "thinned.mcap"
    rewrite_messages(path, thinned, drop)
    genuine, rec = read_recording(path), read_recording(thinned)
    whole = analysis.marginal_losses(genuine)
    assert whole.missing == 0 and whole.expected == genuine.counts["marginal"] == 2 * sc.n * (STEPS + 1)
    lost = analysis.marginal_losses(rec)
    assert lost.by_topic == {(0, 1): 2, **{(2, j): 1 for j in sc.neighbors[2]}}
    assert lost.expected == whole.expected and lost.missing == 2 + len(sc.neighbors[2])
    out = tmp_path / "out"
    assert report_main([str(thinned), "--out", str(out), "--quiet"]) == 0
    v = json.loads((out / "summary.json").read_text())
    assert v["missing_marginals"]["missing"] == 4 and v["missing_marginals"]["by_topic"]["0->1"] == 2
    assert f"4 of {whole.expected} marginals sent are missing from the recording" in (out / "summary.md").read_text()


@pytest.mark.ros
def test_a_recording_with_pooling_rounds_is_read_with_its_round_and_its_bytes_per_step(tmp_path):
    """Version 2 of the marginal layout (rounds > 1) carries the round after the step: the report reads d
    and k after it, counts each round's messages in the sequences, and gives the bytes per step the batch
    simulator counts (core/wire_size.py)."""
    from dmsmd_ros.core.metrics import summarize
    from dmsmd_ros.core.pooling import CONSENSUS_ON_MEASUREMENTS, PoolingOptions
    from dmsmd_ros.core.simulation import simulate

    sc = make_scenario("ring", 6, noise=1.0, seed=3,
                       pooling=PoolingOptions(**{**CONSENSUS_ON_MEASUREMENTS.__dict__, "rounds": 2}))
    steps = 10
    path = tmp_path / "rounds.mcap"
    res, _, factory = record_run(path, sc, unique_namespace("reprounds"), steps=steps, seed=1)
    assert factory.error is None and res.steps == steps
    rec = read_recording(path)
    assert {r for keys in rec.received.values() for _, r in keys} == {0, 1}
    lost = analysis.marginal_losses(rec)
    assert lost.missing == 0 and lost.expected == rec.counts["marginal"]
    v = analysis.summary_values(rec, analysis.analyse(rec))
    batch = simulate(sc, "marginal", steps, seed=1, path="agents")
    assert v["bytes_per_agent_step"] == res.bytes_per_agent_step == summarize(batch).bytes_sent_per_agent_step
    assert v["consensus_gap"] is not None
