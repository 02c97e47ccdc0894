"""The landmark robots with ROS on the committed MR.CLAM excerpt: a sync run of the player and every robot's
node equals the batch simulator to 1e-9 at every step, its recording gives the report's picture, bad
sightings are rejected and counted without touching the estimate, and a bad dataset file stops the
executables with one line naming the file and the line (exit code 2)."""

from __future__ import annotations

import json
import os
import shutil
import subprocess
import sys
from pathlib import Path

import numpy as np
import pytest
from rosutil import sourced_env, unique_namespace

from dmsmd_ros.core.landmarks.run import run as run_batch
from dmsmd_ros.datasets.mrclam_playback import MrclamSource, sighting_rows
from dmsmd_ros.datasets.mrclam_problem import landmark_problem

pytestmark = pytest.mark.ros

EXCERPT = Path(__file__).parent / "data" / "mrclam6_excerpt"
TOL = 1e-9


@pytest.fixture(scope="module", autouse=True)
def _domain():
    os.environ.setdefault("ROS_AUTOMATIC_DISCOVERY_RANGE", "LOCALHOST")


def _assert_equals_batch(res, problem, steps: int) -> None:
    b = run_batch(problem, "marginal", record=True)
    rows = steps + 1
    assert res.steps == steps and not res.interrupted and not res.stalled
    held = ~np.isnan(b.means[:, :rows])
    assert np.array_equal(held, ~np.isnan(res.history_means)), "the robots hold other landmarks than the batch's"
    assert np.nanmax(np.abs(res.history_means - b.means[:, :rows])) < TOL
    assert np.nanmax(np.abs(res.history_covs - b.covs[:, :rows])) < TOL
    assert res.timeouts == 0


def test_sync_run_equals_batch_and_its_recording_gives_the_picture(tmp_path):
    from dmsmd_ros.report.__main__ import main as report_main
    from dmsmd_ros.ros.landmarks.driver import rmse, run_landmarks
    from dmsmd_ros.ros.recording.driver_recording import recorder_factory_for

    setup = landmark_problem(EXCERPT, loss="huber")
    ns = unique_namespace("lm")
    factory = recorder_factory_for(tmp_path / "run.mcap", namespace=ns, kind="landmarks", marker_rate=0.0)
    res = run_landmarks(setup, namespace=ns, collect_history=True, recorder_factory=factory)
    _assert_equals_batch(res, setup.problem, setup.problem.steps)
    assert res.rejected == 0 and factory.error is None
    assert [st["sightings"] for st in res.status] == np.bincount(setup.problem.observations.agents).tolist()

    assert report_main([str(tmp_path / "run.mcap"), "--out", str(tmp_path / "rep"), "--quiet"]) == 0
    assert (tmp_path / "rep" / "landmarks.png").stat().st_size > 10_000
    values = json.loads((tmp_path / "rep" / "summary.json").read_text())
    assert values["kind"] == "landmarks" and values["complete"] and values["truth"]
    final = rmse(res.means, setup.truth)
    for i in range(setup.problem.n):
        row = values["robots"][str(i)]
        assert row["last_step"] == setup.problem.steps
        assert row["final_rmse"] == pytest.approx(final[i], abs=1e-12)


def test_ring_and_a_shorter_run_equal_batch_and_bad_sightings_change_nothing():
    """A ring (each robot pools with two neighbours, on the landmarks it shares with each) and 40 steps; a
    hostile publisher sends robot 0 malformed sightings of every kind: each is rejected and counted, and the
    run still equals the batch."""
    from rclpy.node import Node

    from dmsmd_ros.ros.interfaces import landmark_wire, topics, wire
    from dmsmd_ros.ros.landmarks.driver import run_landmarks

    setup = landmark_problem(EXCERPT, graph="ring")
    problem = setup.problem
    ns = unique_namespace("lmring")
    t = next(t for t in range(40) if len(sighting_rows(setup, 0, t)))  # a window in which robot 0 sights
    good = sighting_rows(setup, 0, t)
    held = set(problem.contexts()[0].variables)
    unheld = next(v for v in range(problem.n_landmarks) if v not in held)
    bad = {
        "not_finite": landmark_wire.encode_sightings(0, t, np.where(np.arange(good.size).reshape(good.shape) == 1,
                                                                    np.nan, good)),
        "wrong_robot": landmark_wire.encode_sightings(1, t, good),
        "step": landmark_wire.encode_sightings(0, problem.steps + 3, good),
        "unknown_landmark": landmark_wire.encode_sightings(0, t, np.vstack([good[:1], [[unheld, *good[0, 1:]]]])),
        "measurement": landmark_wire.encode_sightings(0, t, np.vstack([[good[0, 0], -1.0, *good[0, 2:]]])),
        "pose": landmark_wire.encode_sightings(0, t, np.vstack([[*good[0, :3], 5e6, *good[0, 4:]]])),
        "window": landmark_wire.encode_sightings(0, t, np.vstack([[*good[0, :6], good[0, 6] + 3.0]])),
        "malformed": landmark_wire.encode_sightings(0, t, good)[:-8],
    }

    def hostile(context, _scenario, ticker):
        node = Node("hostile", namespace=ns, context=context)
        pub = node.create_publisher(wire.Float64MultiArray, topics.robot_landmark_sightings("", 0), 10)
        queue = list(bad.values())

        def send() -> None:
            if queue and pub.get_subscription_count() > 0:
                pub.publish(queue.pop(0))

        ticker.add(0.02, send)
        return node

    res = run_landmarks(setup, namespace=ns, steps=40, collect_history=True, extra_nodes=[hostile])
    _assert_equals_batch(res, problem, 40)
    st = res.status[0]
    # a message sent before robot 0 took its first steps is rejected by the same checks: every kind counted once
    for reason in bad:
        assert st.get(f"rejected.{reason}") == 1, (reason, st)


def test_sightings_round_trip_and_each_check():
    from dmsmd_ros.ros.interfaces import landmark_wire
    from dmsmd_ros.ros.interfaces.wire import WireError

    setup = landmark_problem(EXCERPT)
    src = MrclamSource(setup)
    p = setup.problem
    # every window is a frame (empty or not), played at the window's end, strictly increasing
    assert src.frames(0) == p.steps and np.all(np.diff(src.times(0)) > 0)
    total = sum(len(src.frame(i, t)[1].rows) for i in range(p.n) for t in range(p.steps))
    assert total == len(p.observations)
    expect = landmark_wire.SightingsExpect(2, p.steps, p.windows.width, p.n_landmarks,
                                           frozenset(p.contexts()[2].variables))
    for t in range(p.steps):
        rows = sighting_rows(setup, 2, t)
        step, back = landmark_wire.decode_sightings(landmark_wire.encode_sightings(2, t, rows), expect)
        assert step == t and np.array_equal(back, rows)
        ms = p.measurements(t, 2)
        assert [(m.target, *m.z, *m.pose) for m in ms] == [tuple(r[:6]) for r in back]
    with pytest.raises(WireError) as e:
        landmark_wire.decode_sightings(landmark_wire.encode_sightings(2, 0, [[0, 1.0, 4.0, 0, 0, 0, 0.5]]), expect)
    assert e.value.reason == "measurement"  # a bearing beyond pi
    with pytest.raises(WireError) as e:
        landmark_wire.decode_sightings(b"\x00\x01\x00\x00" + b"\x07" * 9, expect)
    assert e.value.reason == "malformed"


def _bad_copy(tmp_path: Path) -> tuple[Path, int]:
    """The excerpt with a NaN range on one line of Robot2_Measurement.dat; that line's number."""
    bad = tmp_path / "bad"
    shutil.copytree(EXCERPT, bad)
    f = bad / "Robot2_Measurement.dat"
    lines = f.read_text().splitlines(keepends=True)
    k = next(i for i, line in enumerate(lines) if line.strip() and not line.startswith("#")) + 3
    parts = lines[k].split()
    parts[2] = "nan"
    lines[k] = "\t".join(parts) + "\n"
    f.write_text("".join(lines))
    return bad, k + 1


@pytest.mark.parametrize("command", ["player", "landmark_agent", "driver"])
def test_a_bad_dataset_file_stops_with_one_line(tmp_path, command):
    bad, line = _bad_copy(tmp_path)
    env = sourced_env()
    if command == "driver":
        cmd = [sys.executable, "-m", "dmsmd_ros.ros.landmarks", str(bad)]
    else:
        module = {"player": "dmsmd_ros.ros.player.player_node", "landmark_agent": "dmsmd_ros.ros.landmarks.agent_node"}
        param = {"player": f"scenario:={bad}", "landmark_agent": f"dataset:={bad}"}[command]
        cmd = [sys.executable, "-m", module[command], "--ros-args", "-p", param, "-p", "robot_id:=0"]
        if command == "player":
            cmd = cmd[:-2]
    out = subprocess.run(cmd, env=env, capture_output=True, text=True, cwd="/", timeout=180)
    assert out.returncode == 2, (out.stdout, out.stderr)
    errors = [x for x in out.stderr.splitlines() if x.startswith("error:")]
    assert len(errors) == 1 and f"Robot2_Measurement.dat, line {line}:" in errors[0], out.stderr
    assert "Traceback" not in out.stderr
