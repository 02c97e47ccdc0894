"""World + one process per agent, from the installed executables, equals the single-process run."""

from __future__ import annotations

import subprocess
import tempfile
from pathlib import Path

import numpy as np
import pytest
from ros_listen import Listener
from rosutil import executable, sourced_env, unique_namespace

from dmsmd_ros.core.scenario import make_scenario, save_scenario
from dmsmd_ros.ros.localization.driver import run_simulation

pytestmark = [pytest.mark.ros, pytest.mark.slow]


def launch(cmd, env, log_dir: Path | None = None, name: str = "proc"):
    """Start a process whose output goes to a file (a pipe nobody reads would block it)."""
    log_dir = log_dir or Path(tempfile.mkdtemp(prefix="dmsmd_logs_"))
    out = open(log_dir / f"{name}.log", "a")
    proc = subprocess.Popen(cmd, env=env, stdout=out, stderr=subprocess.STDOUT, text=True)
    proc.log_path = log_dir / f"{name}.log"
    return proc


def start_network(scenario_file, n, ns, steps, seed, env, agent_args=(), world_args=(), before_world=None):
    """The agents, then (once ``before_world()`` returned: the test's listeners are matched) the world:
    the agents cannot step before the world serves them, so a short run cannot end unseen."""
    log_dir = Path(scenario_file).parent
    agents = [
        launch(
            [executable("agent", env), "--ros-args", "-p", f"agent_id:={i}", "-p", f"scenario:={scenario_file}",
             "-p", f"steps:={steps}", "-r", f"__ns:={ns}", *agent_args],
            env, log_dir, f"agent_{i}",
        )
        for i in range(n)
    ]
    if before_world is not None:
        before_world()
    world = launch(
        [executable("world", env), "--ros-args", "-p", f"scenario:={scenario_file}", "-p", f"seed:={seed}",
         "-p", f"steps:={steps}", "-r", f"__ns:={ns}", *world_args],
        env, log_dir, "world",
    )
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


def _ros_args(params: dict) -> list[str]:
    out = []
    for k, v in params.items():
        # strings quoted: ROS parameters are YAML 1.1, where a bare n is false
        out += ["-p", f"{k}:={str(v).lower() if isinstance(v, bool) else repr(v) if isinstance(v, str) else v}"]
    return out


#: the package's defaults (the pooled reading), and consensus on measurements with two rounds as ROS parameters
OPTIONS = {"defaults": {}, "CM, 2 rounds": {"likelihood_scale": "n", "split_prior": True, "rounds": 2}}


def _run_to_the_end(listener, world, agents) -> None:
    """Wait until all 8 agents report finished and exit 0; then stop every process and the listener."""
    try:
        done = listener.spin_until(
            lambda: len(listener.status) == 8 and all(s.get("finished") == "True" for s in listener.status.values()),
            timeout=120,
        )
        listener.spin_for(0.5)
        assert done, {i: s.get("step") for i, s in listener.status.items()}
        codes = [a.wait(timeout=30) for a in agents]
        assert codes == [0] * 8, [a.log_path.read_text()[-2000:] for a in agents]
    finally:
        stop([world, *agents])
        listener.close()


@pytest.mark.parametrize("label", list(OPTIONS))
def test_eight_agent_processes_match_the_single_process_run(tmp_path, label):
    sc = make_scenario("ring", 8, noise=2.0)
    path = tmp_path / "ring8.yaml"
    save_scenario(sc, path)
    ns = unique_namespace("mp")
    steps, seed = 40, 5
    env = sourced_env()
    listener = Listener(8, ns)
    # timeout 10 s: nine processes starting on a loaded machine make chains of waits at step 0 (a late
    # agent's neighbours wait start_timeout for it, theirs only timeout), and any timeout breaks the equality
    world, agents = start_network(path, 8, ns, steps, seed, env,
                                  agent_args=[*_ros_args(OPTIONS[label]), "-p", "timeout:=10.0"],
                                  before_world=lambda: listener.spin_until(listener.all_matched, 120))
    _run_to_the_end(listener, world, agents)
    counters = {i: (s["rejected_total"], s.get("timeouts", "0")) for i, s in listener.status.items()}
    assert all(c == ("0", "0") for c in counters.values()), counters
    single = run_simulation(sc, "marginal", steps, seed, namespace=unique_namespace("single"),
                            agent_parameters=OPTIONS[label])
    for i in range(8):
        mu, cov = listener.estimates[i]
        np.testing.assert_allclose(mu, single.own_means[i], rtol=0, atol=1e-9)
        np.testing.assert_allclose(cov, single.own_covs[i], rtol=1e-9, atol=0)


@pytest.mark.parametrize("model", ["range", "bearing"])
def test_nonlinear_agent_processes_match_the_batch_run(tmp_path, model):
    """Ranges and bearings (GVI) over the wire, one process per agent: equal to the batch simulator."""
    from test_ros_sync import nonlinear_scenario

    from dmsmd_ros.core.metrics import own_estimates
    from dmsmd_ros.core.simulation import simulate

    sc = nonlinear_scenario(model)
    path = tmp_path / f"{model}8.yaml"
    save_scenario(sc, path)
    ns = unique_namespace("mpnl")
    steps, seed = 30, 5
    env = sourced_env()
    listener = Listener(8, ns)
    world, agents = start_network(path, 8, ns, steps, seed, env,
                                  before_world=lambda: listener.spin_until(listener.all_matched, 120))
    _run_to_the_end(listener, world, agents)
    assert all(s["rejected_total"] == "0" for s in listener.status.values())
    mu, cov = own_estimates(simulate(sc, "marginal", steps, seed, record="own"))
    for i in range(8):
        got_mu, got_cov = listener.estimates[i]
        np.testing.assert_allclose(got_mu, mu[-1, i], rtol=0, atol=1e-9)
        np.testing.assert_allclose(got_cov, cov[-1, i], rtol=1e-9, atol=0)


def _errors(listener, sc, agents):
    return {i: float(np.linalg.norm(listener.estimates[i][0] - sc.positions[i])) for i in agents
            if i in listener.estimates}


def _step(listener, i) -> int:
    return int(listener.status.get(i, {}).get("step", -1))


@pytest.mark.parametrize("rounds", [1, 2])
def test_killed_agent_is_dropped_then_rejoins_after_restart(tmp_path, rounds):
    sc = make_scenario("ring", 8, noise=1.0)
    path = tmp_path / "ring8.yaml"
    save_scenario(sc, path)
    ns = unique_namespace("kill")
    env = sourced_env()
    # estimates every 5th step: the test's listener shares 2 cores with 9 processes at full speed
    args = ["-p", "timeout:=1.0", "-p", "silence_after:=3", "-p", "status_every:=5", "-p", "estimate_every:=5",
            "-p", f"rounds:={rounds}"]
    listener = Listener(8, ns)
    world, agents = start_network(path, 8, ns, 0, 3, env, agent_args=args)
    procs = [world, *agents]
    others = [i for i in range(8) if i != 3]
    try:
        assert listener.spin_until(lambda: all(_step(listener, i) >= 40 for i in range(8)), 120)
        agents[3].kill()
        agents[3].wait(timeout=10)
        killed_at = max(_step(listener, i) for i in others)
        err_at_kill = np.mean(list(_errors(listener, sc, others).values()))
        # the neighbours notice the silence, drop agent 3 and keep going
        assert listener.spin_until(
            lambda: all("3" in listener.status.get(j, {}).get("silent_neighbors", "").split(",") for j in (2, 4))
            and min(_step(listener, i) for i in others) >= killed_at + 60, 120), (
            killed_at, {i: (_step(listener, i), listener.status.get(i, {}).get("silent_neighbors")) for i in others})
        errs = _errors(listener, sc, others)
        assert all(np.isfinite(e) for e in errs.values())
        # the survivors keep a sound estimate without agent 3 (the error of one 8-agent draw moves by tens of
        # per cent between steps, so the bound is the one the restarted agent meets below, not a decrease)
        assert np.mean(list(errs.values())) < 3 * err_at_kill + 0.05
        # restart agent 3 with the same parameters: it catches up on the step number and re-converges
        agents[3] = launch(agents[3].args, env, tmp_path, "agent_3_restarted")
        procs.append(agents[3])
        assert listener.spin_until(lambda: int(listener.status.get(3, {}).get("catch_ups", "0")) >= 1, 120)
        assert listener.spin_until(
            lambda: abs(_step(listener, 3) - _step(listener, 2)) <= 3
            and _step(listener, 3) >= killed_at + 100
            and "3" not in listener.status.get(2, {}).get("silent_neighbors", "").split(","), 120)
        listener.spin_for(3.0)
        e3 = _errors(listener, sc, [3])[3]
        assert e3 < 3 * max(_errors(listener, sc, others).values()) + 0.05
    finally:
        stop(procs)
        listener.close()


def test_world_restart_agents_wait_then_continue(tmp_path):
    sc = make_scenario("ring", 8, noise=1.0)
    path = tmp_path / "ring8.yaml"
    save_scenario(sc, path)
    ns = unique_namespace("world")
    env = sourced_env()
    steps = 400  # the world is killed mid-run: a run of 150 steps was seen to end in 4 s
    listener = Listener(8, ns)
    # the world starts once the listener hears every agent: it must see the run from its first step
    world, agents = start_network(
        path, 8, ns, steps, 3, env, world_args=["-p", "lookahead:=15"],
        before_world=lambda: listener.spin_until(lambda: listener.all_matched() and len(listener.status) == 8, 120))
    procs = [world, *agents]
    try:
        assert listener.spin_until(lambda: all(_step(listener, i) >= 30 for i in range(8)), 120)
        world.kill()
        world.wait(timeout=10)
        at_kill = {i: _step(listener, i) for i in range(8)}
        listener.spin_for(6.0)
        # without the world nobody gets past the measurements it was already served (lookahead 15
        # beyond its last status, sent every 10 steps): the agents wait
        down = {i: _step(listener, i) for i in range(8)}
        assert all(down[i] <= at_kill[i] + 15 + 10 for i in range(8)), (at_kill, down)
        assert all(listener.status[i].get("finished") == "False" for i in range(8))
        world = launch(world.args, env, tmp_path, "world_restarted")
        procs.append(world)
        done = listener.spin_until(
            lambda: len(listener.status) == 8 and all(s.get("finished") == "True" for s in listener.status.values()),
            120)
        listener.spin_for(0.5)
        assert done, {i: _step(listener, i) for i in range(8)}
        codes = [a.wait(timeout=30) for a in agents]
        assert codes == [0] * 8, {i: a.log_path.read_text()[-2000:] for i, a in enumerate(agents) if codes[i]}
        errs = _errors(listener, sc, range(8))
        assert max(errs.values()) < 0.5, errs
    finally:
        stop(procs)
        listener.close()
