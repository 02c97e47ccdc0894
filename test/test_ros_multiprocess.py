"""World + one process per agent, from the installed executables, equals the single-process run."""

from __future__ import annotations

import subprocess

import numpy as np
import pytest
from ros_listen import Listener
from rosutil import executable, sourced_env, unique_namespace

from dmsmd_ros.core.scenario import make_scenario, save_scenario
from dmsmd_ros.ros.simulate import run_simulation

pytestmark = [pytest.mark.ros, pytest.mark.slow]


def start_network(scenario_file, n, ns, steps, seed, env, agent_args=(), world_args=()):
    world = subprocess.Popen(
        [executable("world", env), "--ros-args", "-p", f"scenario:={scenario_file}", "-p", f"seed:={seed}",
         "-p", f"steps:={steps}", "-p", f"namespace:={ns}", *world_args],
        env=env, stdout=subprocess.PIPE, stderr=subprocess.STDOUT, text=True,
    )
    agents = [
        subprocess.Popen(
            [executable("agent", env), "--ros-args", "-p", f"agent_id:={i}", "-p", f"scenario:={scenario_file}",
             "-p", f"steps:={steps}", "-p", f"namespace:={ns}", *agent_args],
            env=env, stdout=subprocess.PIPE, stderr=subprocess.STDOUT, text=True,
        )
        for i in range(n)
    ]
    return world, agents


def stop(procs):
    for p in procs:
        if p.poll() is None:
            p.terminate()
    for p in procs:
        try:
            p.wait(timeout=10)
        except subprocess.TimeoutExpired:
            p.kill()


def test_eight_agent_processes_match_the_single_process_run(tmp_path):
    sc = make_scenario("ring", 8, noise=2.0)
    path = tmp_path / "ring8.yaml"
    save_scenario(sc, path)
    ns = unique_namespace("mp")
    steps, seed = 40, 5
    env = sourced_env()
    listener = Listener(8, ns)
    world, agents = start_network(path, 8, ns, steps, seed, env)
    try:
        done = listener.spin_until(
            lambda: len(listener.status) == 8 and all(s.get("finished") == "True" for s in listener.status.values()),
            timeout=120,
        )
        listener.spin_for(0.5)
        assert done, {i: s.get("step") for i, s in listener.status.items()}
        codes = [a.wait(timeout=30) for a in agents]
        assert codes == [0] * 8, [a.stdout.read() for a in agents]
    finally:
        stop([world, *agents])
        listener.close()
    counters = {i: (s["rejected_total"], s.get("timeouts", "0")) for i, s in listener.status.items()}
    assert all(c == ("0", "0") for c in counters.values()), counters
    single = run_simulation(sc, "marginal", steps, seed, namespace=unique_namespace("single"))
    for i in range(8):
        mu, cov = listener.estimates[i]
        np.testing.assert_allclose(mu, single.own_means[i], rtol=0, atol=1e-9)
        np.testing.assert_allclose(cov, single.own_covs[i], rtol=1e-9, atol=0)
