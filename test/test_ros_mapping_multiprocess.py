"""mapping_world + one mapper process per robot, from the installed executables: equal to the batch simulator;
a robot killed mid-run is dropped by its neighbours, and rejoins when restarted."""

from __future__ import annotations

import re
import subprocess

import numpy as np
import pytest
from map_listen import MapListener
from rosutil import REPO, executable, sourced_env, unique_namespace
from test_ros_multiprocess import launch, stop

from dmsmd_ros.mapping import algorithms, engine
from dmsmd_ros.mapping.metrics import GridModel, grid_centers
from dmsmd_ros.mapping.scenario import load_mapping_scenario
from dmsmd_ros.mapping.stream import streamed_data
from dmsmd_ros.ros.interfaces import map_wire

pytestmark = [pytest.mark.ros, pytest.mark.slow]

SCENARIO = REPO / "scenarios" / "office_small.yaml"


def start_mapping(ns, steps, env, log_dir, mapper_args=(), world_args=(), listener=None):
    """The mappers, then (once ``listener`` has matched every mapper's topics and had a status from each, so
    that each mapper has matched the listener too: nothing it checks is missed) the world."""
    sc = load_mapping_scenario(SCENARIO)
    mappers = [launch([executable("mapper", env), "--ros-args", "-p", f"robot_id:={i}", "-p", f"scenario:={SCENARIO}",
                       "-p", f"steps:={steps}", "-r", f"__ns:={ns}", *mapper_args], env, log_dir, f"mapper_{i}")
               for i in range(sc.n_robots)]
    if listener is not None and not listener.spin_until(
            lambda: listener.all_matched() and len(listener.status) == sc.n_robots, 60):
        stop(mappers)
        raise AssertionError("the listener did not see every mapper's topics within 60 s")
    world = launch([executable("mapping_world", env), "--ros-args", "-p", f"scenario:={SCENARIO}",
                    "-r", f"__ns:={ns}", *world_args], env, log_dir, "mapping_world")
    return sc, world, mappers


def test_mapper_processes_match_the_batch_run(tmp_path):
    ns = unique_namespace("mapmp")
    steps = 40
    env = sourced_env()
    sc = load_mapping_scenario(SCENARIO)
    listener = MapListener(sc, ns)
    # timeout 10 s: eight processes starting on a loaded machine make chains of waits at step 0, and any
    # timeout (a step without a neighbour) breaks the equality
    sc, world, mappers = start_mapping(ns, steps, env, tmp_path, mapper_args=["-p", "map_rate:=0.0",
                                                                              "-p", "timeout:=10.0"],
                                       listener=listener)
    n = sc.n_robots
    try:
        assert listener.spin_until(lambda: listener.finished(n) and len(listener.maps) == n, 180), \
            ({i: s.get("step") for i, s in listener.status.items()}, sorted(listener.maps))
        listener.spin_for(0.5)
        codes = [m.wait(timeout=30) for m in mappers]
        assert codes == [0] * n, [m.log_path.read_text()[-2000:] for m in mappers]
    finally:
        stop([world, *mappers])
        listener.close()
    assert world.returncode == 0
    assert all(s["rejected_total"] == "0" and s.get("timeouts", "0") == "0" for s in listener.status.values())
    batch = engine.simulate(streamed_data(sc), "marginal", steps, path="robots", eval_every=steps)
    # every executable ends with its summary: the mappers with their steps and the L1 of their map on the
    # verification points the world published (the batch's L1 of the same belief), the world stopped by SIGTERM
    for i, m in enumerate(mappers):
        last = m.log_path.read_text().strip().splitlines()[-1]
        got = re.search(rf"mapper {i}: step {steps} of {steps}, .*, L1 ([0-9.]+) on its (\d+) verification points; "
                        r"done$", last)
        assert got, last
        assert float(got.group(1)) == pytest.approx(batch.final_scores["verification"][i]["l1"], abs=1e-4)
    last = world.log_path.read_text().strip().splitlines()[-1]
    assert re.search(r"mapping world: \d+ scans published to 4 robots .*; stopped by SIGTERM$", last), last
    lay = sc.layout
    # the last marginal robot i sent to j is its belief after the last step, on S_ij
    for i in range(n):
        for j in lay.neighbors[i]:
            m = map_wire.decode_map_marginal(listener.marginals[(i, j)], map_wire.MapExpect(i, j, lay.shared(i, j)))
            assert m.step == steps
            ref = batch.final[i]
            pos = np.searchsorted(ref.ids, lay.shared(i, j))
            np.testing.assert_allclose(m.marginal.mean, ref.mean[pos], rtol=0, atol=1e-9)
            np.testing.assert_allclose(m.marginal.info, ref.info[pos], rtol=1e-9, atol=0)
    # the final OccupancyGrid of every robot is the batch's map of the same belief
    ctxs = algorithms.contexts(sc, "marginal")
    xs, ys = grid_centers(lay.floor, 0.2)
    for i in range(n):
        want = GridModel(ctxs[i].featurizer, xs, ys, ctxs[i].xi).values(batch.final[i], sc.estimation.unknown_mass)
        np.testing.assert_array_equal(listener.maps[i], want)
        assert np.any(want == -1) and np.any(want >= 0)


def test_killed_mapper_is_dropped_then_rejoins_after_restart(tmp_path):
    ns = unique_namespace("mapkill")
    env = sourced_env()
    sc = load_mapping_scenario(SCENARIO)
    listener = MapListener(sc, ns)
    args = ["-p", "timeout:=1.0", "-p", "silence_after:=3", "-p", "status_every:=5", "-p", "map_rate:=0.0"]
    sc, world, mappers = start_mapping(ns, 0, env, tmp_path, mapper_args=args)
    procs = [world, *mappers]
    victim = 2
    nbrs = sc.layout.neighbors[victim]
    others = [i for i in range(sc.n_robots) if i != victim]
    try:
        assert listener.spin_until(lambda: all(listener.step(i) >= 40 for i in range(sc.n_robots)), 120)
        mappers[victim].kill()
        mappers[victim].wait(timeout=10)
        killed_at = max(listener.step(i) for i in others)
        # its neighbours notice the silence, drop it and keep mapping
        assert listener.spin_until(
            lambda: all(str(victim) in listener.status.get(j, {}).get("silent_neighbors", "").split(",") for j in nbrs)
            and min(listener.step(i) for i in others) >= killed_at + 60, 120), listener.status
        # restarted with the same parameters: it catches up on the step number and its neighbours hear it again
        mappers[victim] = launch(mappers[victim].args, env, tmp_path, f"mapper_{victim}_restarted")
        procs.append(mappers[victim])
        assert listener.spin_until(lambda: int(listener.status.get(victim, {}).get("catch_ups", "0")) >= 1, 120)
        assert listener.spin_until(
            lambda: all(str(victim) not in listener.status.get(j, {}).get("silent_neighbors", "").split(",")
                        for j in nbrs)
            and abs(listener.step(victim) - min(listener.step(i) for i in others)) <= 3, 60), listener.status
        at = listener.step(victim)
        assert listener.spin_until(lambda: listener.step(victim) >= at + 30, 60)  # it steps with the others
        assert int(listener.status[victim]["scans"]) > 0
    finally:
        stop(procs)
        listener.close()


def test_the_recorder_records_mapper_processes_with_and_without_the_scenario(tmp_path):
    """The recorder executable takes a mapping scenario (by its installed name) and finishes once every robot
    is done; a second recorder without the scenario records the same run, and the report of either is a
    mapping report of the 4 robots with their maps."""
    import json
    import time

    ns = unique_namespace("maprecmp")
    env = sourced_env()
    steps = 30
    with_sc = launch([executable("recorder", env), "--ros-args", "-p", f"output:={tmp_path / 'with.mcap'}",
                      "-p", "scenario:=office_small", "-p", "exit_when_done:=true", "-r", f"__ns:={ns}"],
                     env, tmp_path, "recorder_with")
    without = launch([executable("recorder", env), "--ros-args", "-p", f"output:={tmp_path / 'without.mcap'}",
                      "-r", f"__ns:={ns}", "-r", "recorder:__node:=recorder_without"],
                     env, tmp_path, "recorder_without")
    procs = [with_sc, without]
    try:
        end = time.monotonic() + 120
        while not all("recording " in p.log_path.read_text() for p in procs):
            assert all(p.poll() is None for p in procs), [p.log_path.read_text()[-2000:] for p in procs]
            assert time.monotonic() < end
            time.sleep(0.1)
        time.sleep(1.0)  # looking, before the network starts
        sc, world, mappers = start_mapping(ns, steps, env, tmp_path, mapper_args=["-p", "map_rate:=5.0"])
        procs += [world, *mappers]
        assert [m.wait(timeout=180) for m in mappers] == [0] * sc.n_robots
        assert with_sc.wait(timeout=60) == 0, with_sc.log_path.read_text()[-3000:]  # exit_when_done
    finally:
        stop(procs[::-1])
    assert without.returncode == 0
    for name, scenario in (("with", "office_small"), ("without", None)):
        out = tmp_path / f"{name}_report"
        got = subprocess.run([executable("report", env), str(tmp_path / f"{name}.mcap"), "--out", str(out)],
                             env=env, capture_output=True, text=True, timeout=300)
        assert got.returncode == 0, (name, got.stdout, got.stderr)
        assert got.stdout.startswith("mapping report of "), got.stdout
        values = json.loads((out / "summary.json").read_text())
        assert values["kind"] == "mapping" and values["robots"] == sc.n_robots, values
        assert values["scenario"] == scenario and values["last_step"] == steps, values
        assert len(values["final_map_l1"]) == sc.n_robots and (out / "maps_final.png").stat().st_size > 0
