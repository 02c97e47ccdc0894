"""The package under ROS 2 conventions, checked with what rclpy gives (README, "Three ways to run it"):

* namespaces: relative topic names under the node's namespace, ``-r __ns:=/x`` moves world, agents,
  recorder and the driver (graph API);
* parameters files: what ``ros2 param dump`` writes (reproduced over the parameter services) gives
  the same node and parameters again, and so does a ``/**`` file with ``agent_id``;
* ``--help`` of every executable: usage, parameters from the descriptors, examples, without rclpy;
* runs that end: the world leaves when every agent finished (or after its own steps), each node's
  last log line says what it did;
* integers for double parameters, installed scenarios by name, late messages of a neighbour that
  was waited for, progress lines when stderr is not a terminal.
"""

from __future__ import annotations

import re
import signal
import subprocess
import sys
import time
from pathlib import Path

import pytest
import rclpy
import yaml
from rclpy.parameter import Parameter
from ros_probe import Probe
from rosutil import executable, sourced_env, unique_namespace

from dmsmd_ros.core.scenario import make_scenario, save_scenario
from dmsmd_ros.ros.conventions import rosargs
from dmsmd_ros.ros.conventions.params import TYPE_NAMES, _show
from dmsmd_ros.ros.conventions.scenario_files import ScenarioNotFound, installed_names, resolve
from dmsmd_ros.ros.interfaces import topics
from dmsmd_ros.ros.localization.agent_node import AgentNode
from dmsmd_ros.ros.localization.configuration import AGENT_PARAMETERS
from dmsmd_ros.ros.localization.world_node import WORLD_PARAMETERS
from dmsmd_ros.ros.mapping.mapper_node import MAPPER_PARAMETERS
from dmsmd_ros.ros.mapping.mapping_world_node import MAPPING_WORLD_PARAMETERS
from dmsmd_ros.ros.network.driver_loop import _progress
from dmsmd_ros.ros.recording.recorder import RECORDER_PARAMETERS

pytestmark = pytest.mark.ros

AGENT_LINE = re.compile(r"agent (\d+): step (\d+)(?: of \d+)?, \d+ messages sent \([\d,]+ bytes\), \d+ received, "
                        r"\d+ rejected.*, \d+ timeouts, \d+ late, \d+ catch-ups.*; (done|stopped by SIG\w+)$")
WORLD_LINE = re.compile(r"world: \d+ measurement messages to \d+ agents.*, \d+ of \d+ agents finished.*; "
                        r"(done|stopped by SIG\w+)$")
RECORDER_LINE = re.compile(r"recorded \d+ messages on \d+ topics to .*: complete.*; (done|stopped by SIG\w+)$")


def _launch(cmd: list[str], env: dict[str, str], log: Path, cwd: Path) -> subprocess.Popen:
    out = open(log, "w")
    proc = subprocess.Popen(cmd, env=env, stdout=out, stderr=subprocess.STDOUT, text=True, cwd=cwd)
    proc.log_path = log  # type: ignore[attr-defined]
    return proc


def _stop_all(procs: list[subprocess.Popen]) -> None:
    for p in procs:
        if p.poll() is None:
            p.send_signal(signal.SIGINT)
    for p in procs:
        try:
            p.wait(timeout=20)
        except subprocess.TimeoutExpired:
            p.kill()
            p.wait()


def _last_line(proc: subprocess.Popen) -> str:
    lines = [ln for ln in proc.log_path.read_text().splitlines() if ln.strip()]  # type: ignore[attr-defined]
    return lines[-1] if lines else ""


def _clean(proc: subprocess.Popen) -> str:
    text = proc.log_path.read_text()  # type: ignore[attr-defined]
    assert "Traceback" not in text and "FATAL" not in text and "RCLError" not in text, text[-3000:]
    return text


# ---------------------------------------------------------------------------
# node keys and node names, as rcl applies them


KEY_CASES = [  # (file key, node namespace, node name)
    ("/dmsmd/agent_3", "/dmsmd", "agent_3"),
    ("dmsmd/agent_3", "/dmsmd", "agent_3"),
    ("/agent_3", "/dmsmd", "agent_3"),
    ("/**", "/dmsmd", "agent_3"),
    ("/**/agent_3", "/dmsmd", "agent_3"),
    ("/**/agent_3", "/", "agent_3"),
    ("/dmsmd/*", "/dmsmd", "agent_3"),
    ("/*/agent_3", "/a/b", "agent_3"),
    ("/**/b/agent_3", "/a/b", "agent_3"),
    ("/dmsmd/agent_3", "/other", "agent_3"),
]


def _rcl_value(args: list[str], ns: str, name: str):
    """The value of parameter x that rcl (through rclpy) gives node ``ns/name`` for ``args``."""
    ctx = rclpy.Context()
    rclpy.init(context=ctx, args=["prog", "--ros-args", *args])
    try:
        node = rclpy.create_node(name, namespace=ns, context=ctx, start_parameter_services=False,
                                 enable_rosout=False)
        got = node._parameter_overrides.get("x")
        node.destroy_node()
        return got.value if got is not None else None
    finally:
        rclpy.try_shutdown(context=ctx)


@pytest.mark.parametrize("key, ns, name", KEY_CASES)
def test_node_keys_match_as_rcl_matches_them(tmp_path, key, ns, name):
    f = tmp_path / "p.yaml"
    f.write_text(f"{key}:\n  ros__parameters:\n    x: 1\n")
    fqn = f"{ns.rstrip('/')}/{name}"
    assert rosargs.parse(["prog", "--ros-args", "--params-file", str(f)]).value_for(fqn, "x") == \
        _rcl_value(["--params-file", str(f)], ns, name)


def test_later_node_keys_win_as_in_rcl(tmp_path):
    w, s = tmp_path / "w.yaml", tmp_path / "s.yaml"
    w.write_text("/**:\n  ros__parameters:\n    x: 1\n")
    s.write_text("/dmsmd/agent_3:\n  ros__parameters:\n    x: 2\n")
    for args in (["--params-file", str(w), "--params-file", str(s), "-p", "x:=7"],
                 ["-p", "x:=7", "--params-file", str(s)], ["--params-file", str(s), "-p", "x:=7"],
                 ["--params-file", str(s), "--params-file", str(w)]):
        ours = rosargs.parse(["prog", "--ros-args", *args]).value_for("/dmsmd/agent_3", "x")
        assert ours == _rcl_value(args, "/dmsmd", "agent_3"), args


def _dump_file(path: Path, fqn: str, **params) -> Path:
    path.write_text(yaml.dump({fqn: {"ros__parameters": params}}, default_flow_style=False))
    return path


def test_the_agents_node_name_comes_from_its_parameters(tmp_path):
    def name(*args: str, ns: str = "/dmsmd") -> str:
        return rosargs.agent_node_name(["agent", "--ros-args", *args], ns)

    dumped = _dump_file(tmp_path / "a3.yaml", "/dmsmd/agent_3", agent_id=3, scenario="ring8", rate=20.0)
    wildcard = _dump_file(tmp_path / "all.yaml", "/**", agent_id=5, scenario="ring8")
    network = tmp_path / "net.yaml"
    network.write_text(yaml.dump({f"/dmsmd/agent_{i}": {"ros__parameters": {"agent_id": i}} for i in range(3)}))
    assert name("--params-file", str(dumped)) == "agent_3"
    assert name("--params-file", str(wildcard)) == "agent_5"
    assert name("-p", "agent_id:=2", "-p", "scenario:=ring8") == "agent_2"
    assert name("-p", "agent_id:=1", "--params-file", str(network)) == "agent_1"
    assert name("--params-file", str(network), "-p", "agent_id:=1") == "agent_1"
    assert name("--params-file", str(dumped), "-r", "__ns:=/dmsmd") == "agent_3"
    assert name("--params-file", str(wildcard), "-r", "__ns:=/lab") == "agent_5"
    at_lab = _dump_file(tmp_path / "lab3.yaml", "/lab/agent_3", agent_id=3)
    assert name("--params-file", str(at_lab), "-r", "agent_3:__ns:=/lab") == "agent_3"
    assert name() == "agent"  # the node then reports the missing agent_id
    with pytest.raises(rosargs.AmbiguousAgent, match="choose one with -p agent_id"):
        name("--params-file", str(network))
    with pytest.raises(rosargs.AmbiguousAgent, match="none of which gives it to a node in namespace /lab"):
        name("--params-file", str(dumped), "-r", "__ns:=/lab")


# ---------------------------------------------------------------------------
# small things


@pytest.fixture
def context():
    ctx = rclpy.Context()
    rclpy.init(context=ctx)
    yield ctx
    rclpy.try_shutdown(context=ctx)


def test_an_integer_is_taken_for_a_double_parameter(context):
    node = AgentNode(scenario=make_scenario("ring", 8), context=context, lightweight=True,
                     namespace=unique_namespace("int"),
                     parameter_overrides=[Parameter("agent_id", value=2), Parameter("rate", value=5),
                                          Parameter("timeout", value=1)])
    assert node.get_name() == "agent_2"
    for name, value in (("rate", 5.0), ("timeout", 1.0)):
        p = node.get_parameter(name)
        assert p.type_ == Parameter.Type.DOUBLE and p.value == value and isinstance(p.value, float)
    node.destroy_node()


def test_installed_scenarios_are_found_by_name():
    env = sourced_env()
    share_of = "from ament_index_python import get_package_share_directory as g; print(g('dmsmd_ros'))"
    share = subprocess.run([sys.executable, "-c", share_of], env=env, capture_output=True, text=True, check=True,
                           cwd="/").stdout.strip()
    code = ("from dmsmd_ros.ros.conventions.scenario_files import resolve; "
            "print(resolve('ring8')); print(resolve('ring8.yaml'))")
    out = subprocess.run([sys.executable, "-c", code], env=env, capture_output=True, text=True, check=True, cwd="/")
    assert out.stdout.split() == [f"{share}/scenarios/ring8.yaml"] * 2
    assert "ring8" in installed_names()
    assert resolve(str(Path(__file__).parents[1] / "scenarios" / "ring8.yaml")).name == "ring8.yaml"  # a path
    with pytest.raises(ScenarioNotFound, match=r"does not exist; installed scenarios: .*ring8"):
        resolve("ring9")
    assert "uwb20" in installed_names() and "office7" not in installed_names()  # no mapping scenarios
    for name in ("office7", str(Path(__file__).parents[1] / "scenarios" / "office7.yaml")):
        with pytest.raises(ScenarioNotFound, match=r"is a scenario of the mapping example \(python -m dmsmd_ros.batch"):
            resolve(name)


def test_a_neighbours_message_after_the_wait_for_it_is_late_not_stale(context):
    """Agent 3 takes steps 0 and 1 without neighbour 2 (a timeout, then 2 is silent: silence_after 1);
    2's messages of those steps arrive afterwards (2 was itself waiting for its other neighbour): they
    are late, not rejected, and the first of them ends 2's silence; a copy of one is stale."""
    from test_ros_attacks import _marginal, _measurements

    node = AgentNode(scenario=make_scenario("ring", 8), context=context, lightweight=True,
                     namespace=unique_namespace("late"),
                     parameter_overrides=[Parameter("agent_id", value=3), Parameter("timeout", value=60.0),
                                          Parameter("silence_after", value=1)])
    node.started = True
    for t in (0, 1):
        node._on_measurements(_measurements(node, t, 1.0))
        node._on_marginal_raw(4, _marginal(node, 4, t))
        if t == 0:
            node._advance(timed_out=True)  # the wait for 2 is over (step 1: 2 is silent, not waited for)
    assert node.state.step == 2 and node.counters["timeouts"] == 1 and node.silent == {2}
    node._on_marginal_raw(2, _marginal(node, 2, 0))
    assert node.counters["late"] == 1 and not node.rejected and not node.silent  # waited for again
    node._on_marginal_raw(2, _marginal(node, 2, 0))  # a copy
    assert node.rejected["stale"] == 1
    node._on_marginal_raw(2, _marginal(node, 2, 1))
    assert node.counters["late"] == 2 and node.rejected["stale"] == 1
    node._on_marginal_raw(2, _marginal(node, 2, 2))  # on time again: accepted
    assert 2 in node._inbox[(2, 0)] and node.counters["late"] == 2
    node.destroy_node()


def test_progress_is_a_line_of_its_own_when_not_a_terminal(tmp_path):
    assert _progress(5, 10, 2.0, tty=True).startswith("\r")
    line = _progress(5, 10, 2.0, tty=False)
    assert "\r" not in line and line.endswith("\n") and "5/10 steps" in line
    env = sourced_env()
    err = tmp_path / "err.log"
    with open(err, "w") as fh:  # stderr to a file: no \r frames in it
        code = subprocess.run([executable("simulate", env), "--agents", "4", "--steps", "30",
                               "--namespace", unique_namespace("bar")], env=env, stdout=subprocess.DEVNULL,
                              stderr=fh, cwd=tmp_path, timeout=180).returncode
    assert code == 0 and "\r" not in err.read_text()


# ---------------------------------------------------------------------------
# --help


NODE_TABLES = {"agent": AGENT_PARAMETERS, "world": WORLD_PARAMETERS, "recorder": RECORDER_PARAMETERS,
               "mapper": MAPPER_PARAMETERS, "mapping_world": MAPPING_WORLD_PARAMETERS}
# run the installed script with rclpy unable to start: --help must not need it
NO_ROS = ("import runpy, sys\n"
          "import rclpy.context, rclpy.node\n"
          "def refuse(*a, **k):\n"
          "    raise SystemExit('rclpy was started')\n"
          "rclpy.context.Context.init = refuse\n"
          "rclpy.node.Node.__init__ = refuse\n"
          "sys.argv = sys.argv[1:]\n"
          "runpy.run_path(sys.argv[0], run_name='__main__')\n")


@pytest.mark.parametrize("name, flag", [("agent", "--help"), ("agent", "-h"), ("world", "--help"), ("world", "-h"),
                                        ("recorder", "--help"), ("recorder", "-h"), ("mapper", "--help"),
                                        ("mapper", "-h"), ("mapping_world", "--help"), ("simulate", "--help"),
                                        ("batch", "--help"), ("report", "--help"), ("bench", "-h")])
def test_every_executable_answers_help_without_starting_ros(tmp_path, name, flag):
    env = sourced_env()
    out = subprocess.run([sys.executable, "-c", NO_ROS, executable(name, env), flag], env=env, capture_output=True,
                         text=True, cwd=tmp_path, timeout=120)
    assert out.returncode == 0, (out.stdout[-2000:], out.stderr[-2000:])
    assert out.stdout.startswith("usage: ") and "example" in out.stdout.lower(), out.stdout
    assert "Traceback" not in out.stderr and "error" not in out.stderr.lower(), out.stderr
    assert list(tmp_path.iterdir()) == []  # nothing written (the recorder's default output)
    table = NODE_TABLES.get(name)
    if table is None:
        return
    text = out.stdout
    flat = " ".join(text.split())
    assert f"ros2 run dmsmd_ros {name} --ros-args" in flat and "__ns:=" in flat and "Exit status: 0" in flat
    for pname, (default, desc) in table.items():
        line = next((ln for ln in text.splitlines() if ln.startswith(f"  {pname} ")), None)
        assert line is not None, pname
        assert TYPE_NAMES[desc.type] in line, line
        if desc.additional_constraints == "required":
            assert "required" in line, line
        else:
            assert f"default {_show(default)}" in line, line
        for r in desc.integer_range:
            assert f"range {r.from_value} .. {r.to_value}" in line, line
        for r in desc.floating_point_range:
            assert f"range {r.from_value:g} .. {r.to_value:g}" in line, line
        assert " ".join(desc.description.split()) in flat, pname


# ---------------------------------------------------------------------------
# namespaces, runs that end, last log lines


def test_a_remapped_namespace_moves_the_whole_network(tmp_path):
    """world, agents and recorder under `-r __ns:=NS`: every node and every topic is in NS; the run
    ends by itself (agents after `steps`, the world once they all finished, the recorder with
    exit_when_done), each with its last log line."""
    from mcap.reader import make_reader

    sc = make_scenario("line", 3)
    path = tmp_path / "line3.yaml"
    save_scenario(sc, path)
    ns = unique_namespace("ns")
    env = sourced_env()
    remap = ["-r", f"__ns:={ns}"]
    expected = {f"{ns}/recorder", f"{ns}/world", *(f"{ns}/agent_{i}" for i in range(3))}
    probe = Probe("ns_probe")
    rec = _launch([executable("recorder", env), "--ros-args", *remap, "-p", f"output:={tmp_path / 'ns.mcap'}",
                   "-p", f"scenario:={path}", "-p", "exit_when_done:=true"], env, tmp_path / "recorder.log", tmp_path)
    agents = [_launch([executable("agent", env), "--ros-args", *remap, "-p", f"agent_id:={i}",
                       "-p", f"scenario:={path}", "-p", "steps:=300"], env, tmp_path / f"agent_{i}.log", tmp_path)
              for i in range(3)]
    procs = [rec, *agents]
    try:
        with probe:
            topics_of: dict[str, set[str]] = {}
            of_agent_1 = {topics.marginal(ns, 1, 0), topics.marginal(ns, 0, 1), topics.measurements(ns, 1),
                          topics.status(ns, 1)}

            def seen(fqns: set[str]) -> bool:  # what the graph showed at any time of the run
                for fqn in probe.nodes():
                    topics_of.setdefault(fqn, set()).update(probe.topics_of(fqn))
                return fqns <= set(topics_of) and all(topics_of[f] for f in fqns - {f"{ns}/recorder"})

            def recording() -> bool:  # the recorder subscribes to every agent's status
                return all(any(s.node_name == "recorder_reader" and s.node_namespace == ns
                               for s in probe.node.get_subscriptions_info_by_topic(topics.status(ns, i)))
                           for i in range(3))

            # the agents wait for the world's measurements: the run starts only with the world
            assert probe.wait_for(lambda: seen(expected - {f"{ns}/world"}) and topics_of[f"{ns}/agent_1"] >= of_agent_1
                                  and recording(), 120), topics_of
            world = _launch([executable("world", env), "--ros-args", *remap, "-p", f"scenario:={path}"], env,
                            tmp_path / "world.log", tmp_path)
            procs.insert(1, world)
            assert probe.wait_for(lambda: seen(expected), 120), topics_of
            assert not any(n.startswith("/dmsmd/") for n in topics_of), topics_of
            for fqn in expected:
                assert all(t.startswith(ns + "/") for t in topics_of[fqn]), (fqn, topics_of[fqn])
        codes = [p.wait(timeout=180) for p in procs]  # all of them end by themselves
    finally:
        _stop_all(procs)
    assert codes == [0] * 5, [_last_line(p) for p in procs]
    for p in procs:
        _clean(p)
    for i, a in enumerate(agents):
        m = AGENT_LINE.search(_last_line(a))
        assert m and m.group(1) == str(i) and m.group(2) == "300" and m.group(3) == "done", _last_line(a)
    assert WORLD_LINE.search(_last_line(world)) and "3 of 3 agents finished" in _last_line(world)
    assert RECORDER_LINE.search(_last_line(rec)), _last_line(rec)
    with open(tmp_path / "ns.mcap", "rb") as f:
        recorded = {ch.topic for ch in make_reader(f).get_summary().channels.values()}
    assert topics.estimate(ns, 2) in recorded and topics.markers(ns) in recorded
    assert all(t.startswith(ns + "/") for t in recorded), recorded


def test_the_driver_moves_with_its_namespace(tmp_path):
    ns = unique_namespace("drv")
    env = sourced_env()
    sim = _launch([executable("simulate", env), "--agents", "4", "--steps", "100000", "--no-progress",
                   "--ros-args", "-r", f"__ns:={ns}"], env, tmp_path / "simulate.log", tmp_path)
    try:
        with Probe("drv_probe") as probe:
            expected = {f"{ns}/world", f"{ns}/driver", *(f"{ns}/agent_{i}" for i in range(4))}
            assert probe.wait_for_nodes(expected), probe.nodes()
            assert probe.topics_of(f"{ns}/agent_0") >= {topics.marginal(ns, 0, 1), topics.estimate(ns, 0)}
            assert all(t.startswith(ns + "/") for t in probe.topics_of(f"{ns}/world"))
        sim.send_signal(signal.SIGTERM)
        assert sim.wait(timeout=60) == 0
    finally:
        _stop_all([sim])
    text = _clean(sim)
    assert "stopped by SIGTERM after" in text


def test_the_world_leaves_after_its_own_steps(tmp_path):
    env = sourced_env()
    world = _launch([executable("world", env), "--ros-args", "-r", f"__ns:={unique_namespace('wsteps')}",
                     "-p", "scenario:=ring8", "-p", "mode:=async", "-p", "steps:=20", "-p", "rate:=40"], env,
                    tmp_path / "world.log", tmp_path)
    try:
        assert world.wait(timeout=120) == 0
    finally:
        _stop_all([world])
    _clean(world)
    assert WORLD_LINE.search(_last_line(world)) and "160 measurement messages" in _last_line(world), \
        _last_line(world)


# ---------------------------------------------------------------------------
# parameters files


def _wait_gone(probe: Probe, fqns: set[str], timeout: float = 60.0) -> bool:
    return probe.wait_for(lambda: not (fqns & probe.nodes()), timeout)


def test_dumped_parameters_files_start_the_same_nodes(tmp_path):
    """`ros2 param dump` of an agent (default namespace), a world and a recorder (remapped), written as
    ros2cli writes it, starts the same node with the same parameters again, from the file alone; so
    does a `/**` file with agent_id."""
    env = sourced_env()
    ns = unique_namespace("dump")
    remap = ["-r", f"__ns:={ns}"]
    first = [
        _launch([executable("agent", env), "--ros-args", "-p", "agent_id:=3", "-p", "scenario:=ring8",
                 "-p", "rate:=5", "-p", "timeout:=1", "-p", "start_timeout:=600"], env, tmp_path / "a.log", tmp_path),
        _launch([executable("world", env), "--ros-args", *remap, "-p", "scenario:=ring8", "-p", "seed:=4",
                 "-p", "rate:=5", "-p", "start_timeout:=600"], env, tmp_path / "w.log", tmp_path),
        _launch([executable("recorder", env), "--ros-args", *remap, "-p", f"output:={tmp_path / 'r.mcap'}",
                 "-p", "scenario:=ring8", "-p", "marker_rate:=2"], env, tmp_path / "r.log", tmp_path),
    ]
    fqns = {"agent": "/dmsmd/agent_3", "world": f"{ns}/world", "recorder": f"{ns}/recorder"}
    files: dict[str, Path] = {}
    before: dict[str, dict] = {}
    try:
        with Probe("dump_probe") as probe:
            assert probe.wait_for_nodes(set(fqns.values())), probe.nodes()
            for kind, fqn in fqns.items():
                files[kind] = tmp_path / f"{kind}.yaml"
                files[kind].write_text(probe.param_dump(fqn))
                before[kind] = probe.parameters(fqn)
            _stop_all(first)
            assert _wait_gone(probe, set(fqns.values()))
            dumped = yaml.safe_load(files["agent"].read_text())
            assert list(dumped) == ["/dmsmd/agent_3"]
            assert dumped["/dmsmd/agent_3"]["ros__parameters"]["rate"] == 5.0
            assert before["world"]["rate"] == 5.0 and isinstance(before["world"]["rate"], float)
            wildcard = _dump_file(tmp_path / "all.yaml", "/**", agent_id=5, scenario="ring8", start_timeout=600.0)
            second = [
                _launch([executable("agent", env), "--ros-args", "--params-file", str(files["agent"])], env,
                        tmp_path / "a2.log", tmp_path),
                _launch([executable("world", env), "--ros-args", *remap, "--params-file", str(files["world"])],
                        env, tmp_path / "w2.log", tmp_path),
                _launch([executable("recorder", env), "--ros-args", *remap, "--params-file",
                         str(files["recorder"])], env, tmp_path / "r2.log", tmp_path),
                _launch([executable("agent", env), "--ros-args", *remap, "--params-file", str(wildcard)], env,
                        tmp_path / "a5.log", tmp_path),
            ]
            try:
                assert probe.wait_for_nodes({*fqns.values(), f"{ns}/agent_5"}), probe.nodes()
                for kind, fqn in fqns.items():
                    assert probe.parameters(fqn) == before[kind], kind
                five = probe.parameters(f"{ns}/agent_5")
                assert five["agent_id"] == 5 and five["scenario"] == "ring8"
            finally:
                _stop_all(second)
    finally:
        _stop_all(first)
    for p in first + second:
        assert p.returncode == 0, p.log_path.read_text()[-2000:]
        _clean(p)
    assert AGENT_LINE.search(_last_line(second[0])) and "stopped by SIGINT" in _last_line(second[0])
    assert RECORDER_LINE.search(_last_line(second[2])), _last_line(second[2])


def test_the_recorder_leaves_when_the_world_has_left_after_the_run(context, tmp_path):
    """exit_when_done: agents the recorder never saw (they ran before it was up) do not keep it waiting
    once the world, which leaves after the run, is gone and every agent it saw has finished."""
    from rclpy.node import Node

    from dmsmd_ros.ros.conventions.runner import make_executor
    from dmsmd_ros.ros.interfaces import qos, wire
    from dmsmd_ros.ros.recording.output import resolve_output
    from dmsmd_ros.ros.recording.recorder import RecorderNode

    ns = unique_namespace("recdone")
    rec = RecorderNode(scenario=make_scenario("ring", 8), output=resolve_output(tmp_path / "r.mcap"), namespace=ns,
                       context=context, lightweight=True, parameter_overrides=[Parameter("exit_when_done", value=True),
                                                                               Parameter("marker_rate", value=0.0)])
    world = Node("world", namespace=ns, context=context, start_parameter_services=False, enable_rosout=False)
    world.create_publisher(wire.DiagnosticArray, topics.world_status(topics.RELATIVE), qos.report_profile())
    executor = make_executor(context, default="single")
    executor.add_node(rec)

    def spin_until(predicate, timeout: float = 30.0) -> bool:
        end = time.monotonic() + timeout
        while time.monotonic() < end:
            executor.spin_once(timeout_sec=0.05)
            if predicate():
                return True
        return False

    rec._started = rec._finished = set(range(6))  # agents 6 and 7 were never seen
    assert spin_until(lambda: rec.count_publishers(topics.world_status(ns)) > 0)
    assert not spin_until(lambda: rec.done, 2.0)  # the world is still there
    world.destroy_node()
    assert spin_until(lambda: rec.done)
    stats = rec.close()
    executor.shutdown(timeout_sec=1.0)
    rec.destroy_node()
    assert stats.complete


def test_a_late_subscriber_gets_the_world_heartbeat_with_its_seed(context):
    """The world's heartbeat is latched and goes out when the world starts: a recorder that subscribes
    after it (here: the world never spins, so its once-a-second timer never fires) still gets the seed
    that the report regenerates missing measurements from."""
    from rclpy.node import Node

    from dmsmd_ros.ros.conventions.runner import make_executor
    from dmsmd_ros.ros.interfaces import qos, wire
    from dmsmd_ros.ros.localization.world_node import WorldNode

    ns = unique_namespace("beat")
    world = WorldNode(scenario=make_scenario("ring", 8), namespace=ns, context=context,
                      parameter_overrides=[Parameter("seed", value=41)])
    late = Node("late", namespace=ns, context=context, start_parameter_services=False, enable_rosout=False)
    got: list[dict[str, str]] = []
    late.create_subscription(wire.DiagnosticArray, topics.world_status(topics.RELATIVE),
                             lambda m: got.append(wire.decode_status(m)), qos.heartbeat_profile())
    executor = make_executor(context, default="single")
    executor.add_node(late)
    end = time.monotonic() + 20
    while not got and time.monotonic() < end:
        executor.spin_once(timeout_sec=0.05)
    offered = [i.qos_profile.durability for i in late.get_publishers_info_by_topic(topics.world_status(ns))]
    executor.shutdown(timeout_sec=1.0)
    late.destroy_node()
    world.destroy_node()
    assert got and got[0]["seed"] == "41" and got[0]["published"] == "0", got
    assert offered == [rclpy.qos.DurabilityPolicy.TRANSIENT_LOCAL]
