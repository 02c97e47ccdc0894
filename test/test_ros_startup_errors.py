"""Bad parameters and scenario files stop the executables at start: one clear message, exit code 2."""

from __future__ import annotations

import subprocess
from pathlib import Path

import pytest
from rosutil import executable, sourced_env

from dmsmd_ros.core.scenario import make_scenario, save_scenario

pytestmark = pytest.mark.ros


@pytest.fixture(scope="module")
def files(tmp_path_factory):
    d = tmp_path_factory.mktemp("scenarios")
    good = d / "ring8.yaml"
    save_scenario(make_scenario("ring", 8), good)
    shape = d / "shape.yaml"
    shape.write_text("- 1\n- 2\n")
    broken = d / "broken.yaml"
    broken.write_text("agents: 4\nedges: [[0, 1]\n")
    disconnected = d / "disc.yaml"
    disconnected.write_text("agents: 4\nedges: [[0, 1], [2, 3]]\npositions: [[0, 0], [1, 0], [2, 0], [3, 0]]\n")
    junk = d / "junk.yaml"
    junk.write_bytes(bytes(range(256)) * 16)
    billion = d / "billion.yaml"
    billion.write_text("agents: 1000000000\nedges: [[0, 1], [1, 2], [2, 3], [3, 4]]\npositions: []\n")
    bomb = d / "bomb.yaml"
    bomb.write_text("agents: 4\nname: *b\na: &a [x, x, x, x]\nb: &b [*a, *a, *a, *a]\n")
    tiny = d / "tiny_noise.yaml"
    save_scenario(make_scenario("ring", 8), tiny)
    tiny.write_text(tiny.read_text().replace("noise: {default: 1.0}", "noise: {default: 1.0e-300}"))
    uwb = Path(__file__).resolve().parents[1] / "scenarios" / "uwb20.yaml"
    text = uwb.read_text()
    nonlinear = {}
    for key, old, new in [("lidar", "model: range", "model: lidar"), ("sigma0", "sigma: 0.1}", "sigma: 0}"),
                          ("one_anchor", "anchors: [0, 1, 2, 3]", "anchors: [0]"),
                          ("auto_start", "mean: centroid}", "mean: auto}")]:
        nonlinear[key] = d / f"{key}.yaml"
        assert old in text
        nonlinear[key].write_text(text.replace(old, new))
    return {"good": good, "shape": shape, "broken": broken, "disconnected": disconnected, "junk": junk,
            "billion": billion, "bomb": bomb, "tiny": tiny, "uwb": uwb, **nonlinear}


CASES = [
    ("agent", ["-p", "agent_id:=8", "-p", "scenario:={good}"], "agent_id 8 is out of range"),
    ("agent", ["-p", "agent_id:=-4", "-p", "scenario:={good}"], "agent_id is required"),
    ("agent", ["-p", "agent_id:=1", "-p", "scenario:={good}", "-p", "algorithm:=kalman"], "algorithm 'kalman'"),
    ("agent", ["-p", "agent_id:=1", "-p", "scenario:={good}", "-p", "rate:=-5.0"], "rate"),
    ("agent", ["-p", "agent_id:=1", "-p", "scenario:={good}", "-p", "mode:=later"], "mode 'later'"),
    ("agent", ["-p", "agent_id:=1", "-p", "scenario:={good}", "-p", "rate:=fast"], "rate"),
    ("agent", ["-p", "agent_id:=1", "-p", "scenario:=/no/such/file.yaml"], "does not exist"),
    ("agent", ["-p", "agent_id:=1", "-p", "scenario:={shape}"], "must be a mapping"),
    ("agent", ["-p", "agent_id:=1", "-p", "scenario:={broken}"], "not valid YAML"),
    ("agent", ["-p", "agent_id:=1", "-p", "scenario:={disconnected}"], "disconnected"),
    ("agent", ["-p", "agent_id:=1", "-p", "scenario:={good}", "-p", "namespace:=/elsewhere"], "-r __ns:=/name"),
    ("world", ["-p", "scenario:={good}", "-p", "namespace:=/elsewhere"], "-r __ns:=/name"),
    ("world", ["-p", "scenario:={good}", "-p", "mode:=sometimes"], "mode 'sometimes'"),
    ("world", ["-p", "scenario:={broken}"], "not valid YAML"),
    ("world", ["-p", "scenario:={good}", "-p", "seed:=-1"], "seed"),
    ("agent", ["-p", "agent_id:=1", "-p", "scenario:={junk}"], "not UTF-8"),
    ("agent", ["-p", "agent_id:=1", "-p", "scenario:={billion}"], "agents must lie in 2..10,000"),
    ("world", ["-p", "scenario:={bomb}"], "aliases"),
    ("agent", ["-p", "agent_id:=1", "-p", "scenario:={tiny}"], "noise.default"),
    ("agent", ["-p", "agent_id:=1", "-p", "scenario:={good}", "-p", "likelihood_scale:=-2"], "likelihood_scale"),
    ("agent", ["-p", "agent_id:=1", "-p", "scenario:={good}", "-p", "likelihood_scale:=m"], "likelihood_scale"),
    ("agent", ["-p", "agent_id:=1", "-p", "scenario:={good}", "-p", "likelihood_scale:=n"], "quote it"),
    ("agent", ["-p", "agent_id:=1", "-p", "scenario:={good}", "-p", "estimate:=later"], "estimate must be one of"),
    ("agent", ["-p", "agent_id:=1", "-p", "scenario:={good}", "-p", "split_prior:=3"], "split_prior"),
    ("agent", ["-p", "agent_id:=1", "-p", "scenario:={good}", "-p", "rounds:=2", "-p", "mode:=async"],
     "rounds = 2 needs mode sync"),
    ("agent", ["-p", "agent_id:=5", "-p", "scenario:={uwb}", "-p", "algorithm:=gabp"],
     "supports only the relative-position model"),
    ("agent", ["-p", "agent_id:=5", "-p", "scenario:={lidar}"], "unknown measurement model 'lidar'"),
    ("world", ["-p", "scenario:={sigma0}"], "measurement.sigma must be a positive number"),
    ("agent", ["-p", "agent_id:=5", "-p", "scenario:={one_anchor}"], "3 non-collinear anchors are needed"),
    ("agent", ["-p", "agent_id:=5", "-p", "scenario:={auto_start}", "-p", "mode:=async"],
     "which the ROS agents run in sync mode"),
    ("agent", ["-p", "agent_id:=5", "-p", "scenario:={auto_start}", "-p", "steps:=200", "-p", "max_future:=100"],
     "max_future"),
]

SIMULATE_CASES = [("junk", "not UTF-8"), ("billion", "agents must lie in 2..10,000"), ("bomb", "aliases"),
                  ("tiny", "noise.default"), ("lidar", "unknown measurement model"),
                  ("one_anchor", "3 non-collinear anchors")]


def test_simulate_runs_the_measurement_derived_start_in_sync_mode_and_refuses_it_in_async():
    """Bearings with the default prior mean (auto: the triangulation start): in sync mode the agents compute
    it before step 0 (the start's exchange); in async mode one line, exit 2, before any node starts, and
    with --prior-mean centroid the same network runs."""
    env = sourced_env()
    base = [executable("simulate", env), "--agents", "8", "--graph", "circulant:1,2", "--model", "bearing",
            "--sigma", "0.05", "--anchors", "0,3,5", "--steps", "3", "--no-progress"]
    ok = subprocess.run(base, env=env, capture_output=True, text=True, timeout=300, cwd="/")
    assert ok.returncode == 0, ok.stderr[-2000:]
    out = subprocess.run([*base, "--mode", "async"], env=env, capture_output=True, text=True, timeout=120, cwd="/")
    assert out.returncode == 2, (out.returncode, out.stderr)
    err = [line for line in out.stderr.splitlines() if line.strip()]
    assert len(err) == 1 and "'auto' resolves to it" in err[0] and "--prior-mean centroid" in err[0], out.stderr
    assert "world: 8 agents" not in out.stdout + out.stderr  # no node started
    ok = subprocess.run([*base, "--mode", "async", "--prior-mean", "centroid"], env=env, capture_output=True,
                        text=True, timeout=300, cwd="/")
    assert ok.returncode == 0, ok.stderr[-2000:]


def test_simulate_refuses_a_bp_algorithm_on_nonlinear_measurements(files):
    env = sourced_env()
    out = subprocess.run([executable("simulate", env), "--scenario", str(files["uwb"]), "--algorithm", "gabp",
                          "--no-progress"], env=env, capture_output=True, text=True, timeout=120, cwd="/")
    assert out.returncode == 2, (out.returncode, out.stderr)
    err = [line for line in out.stderr.splitlines() if line.strip()]
    assert len(err) == 1 and "supports only the relative-position model" in err[0], out.stderr


@pytest.mark.parametrize("key, message", SIMULATE_CASES)
def test_simulate_refuses_a_hostile_scenario_file(files, key, message):
    env = sourced_env()
    out = subprocess.run([executable("simulate", env), "--scenario", str(files[key]), "--no-progress"], env=env,
                         capture_output=True, text=True, timeout=120, cwd="/")
    assert out.returncode == 2, (out.returncode, out.stderr)
    err = [line for line in out.stderr.splitlines() if line.strip()]
    assert len(err) == 1 and err[0].startswith("error: ") and message in err[0], out.stderr


@pytest.mark.parametrize("name, args, message", CASES)
def test_bad_start_is_one_clear_message(files, name, args, message):
    env = sourced_env()
    cmd = [executable(name, env), "--ros-args", *[a.format(**files) for a in args]]
    out = subprocess.run(cmd, env=env, capture_output=True, text=True, timeout=120, cwd="/")
    assert out.returncode == 2, (out.returncode, out.stderr)
    err = [line for line in out.stderr.splitlines() if line.strip()]
    assert len(err) == 1 and err[0].startswith("error: "), out.stderr
    assert message in err[0]
