"""A burst of oversized marginals into one agent of a network of processes changes nothing.

The messages are rejected unread (``oversized``) once Fast DDS has reassembled them; while it does,
the flood of fragments through the agent's receive queue costs the agent some of its genuine
neighbours' messages, which the package's Fast DDS profile (``fastdds/default.xml``, loaded by
default) has repaired within a tenth of a second instead of Fast DDS' 3 s.  What this test checks is
behaviour, whatever the machine's load: with a neighbour wait long enough that nobody steps alone
(``timeout`` 60 s), every final estimate is that of the run without the burst and nothing but
``oversized`` is rejected.  Whether the default 2 s wait holds under a burst is a matter of time and
load, measured by ``python -m dmsmd_ros.bench robustness`` (benchmarks/robustness.md: six 20 MB
marginals cost no timeout on a quiet machine; 12 of 80 MB still do; docs/failures.md).
"""

from __future__ import annotations

import os
import subprocess
import sys

import numpy as np
import pytest
from ros_listen import Listener
from rosutil import executable, sourced_env, unique_namespace
from test_ros_multiprocess import launch, stop

from dmsmd_ros.bench.robustness import INJECTOR
from dmsmd_ros.core.scenario import make_scenario, save_scenario
from dmsmd_ros.ros.conventions import dds_profile
from dmsmd_ros.ros.localization.driver import run_simulation

pytestmark = [pytest.mark.ros, pytest.mark.slow]

TARGET = 3  # the attacked agent (the injector publishes on agent 2's topic to agent 3)


def attacker_env(env: dict[str, str]) -> dict[str, str]:
    """Fast DDS' own defaults for the attacker, whatever the test process chose."""
    return {k: v for k, v in env.items() if k not in (*dds_profile.PROFILE_VARIABLES, dds_profile.MARKER)}


def test_a_burst_of_oversized_marginals_changes_no_final(tmp_path):
    sc = make_scenario("ring", 8, noise=1.0)
    path = tmp_path / "ring8.yaml"
    save_scenario(sc, path)
    steps, seed, burst, floats, at = 300, 3, 6, 2_500_000, 40  # six 20 MB marginals at step 40
    ns = unique_namespace("burst")
    env = sourced_env()
    listener = Listener(8, ns)
    common = ["--ros-args", "-p", f"scenario:={path}", "-p", f"steps:={steps}", "-r", f"__ns:={ns}"]
    agents = [launch([executable("agent", env), *common, "-p", f"agent_id:={i}", "-p", "timeout:=60.0"], env,
                     tmp_path, f"agent_{i}")
              for i in range(8)]
    injector = subprocess.Popen([sys.executable, "-c", INJECTOR, ns, str(floats), str(burst)],
                                env=attacker_env(env), stdin=subprocess.PIPE, stdout=subprocess.PIPE, text=True)
    procs = [*agents, injector]
    try:
        assert listener.spin_until(listener.all_matched, 120)
        assert injector.stdout.readline().strip() == "ready"
        world = launch([executable("world", env), *common, "-p", f"seed:={seed}"], env, tmp_path, "world")
        procs.append(world)
        step = lambda i: int(listener.status.get(i, {}).get("step", -1))  # noqa: E731
        assert listener.spin_until(lambda: step(TARGET) >= at, 120)
        assert step(TARGET) < steps - 100, "the network ran ahead of the burst"
        injector.stdin.write("go\n")
        injector.stdin.flush()
        finished = listener.spin_until(
            lambda: len(listener.status) == 8 and all(s.get("finished") == "True" for s in listener.status.values()),
            240)
        listener.spin_for(0.5)
        assert finished, {i: s.get("step") for i, s in listener.status.items()}
        assert injector.stdout.readline().strip() == "sent"
    finally:
        if injector.poll() is None:
            injector.stdin.close()
        stop(procs)
        listener.close()
    # with the long wait no agent stepped without a neighbour (else the finals could not be compared)
    timeouts = {i: int(s.get("timeouts", 0)) for i, s in listener.status.items()}
    assert all(t == 0 for t in timeouts.values()), (timeouts, [a.log_path.read_text()[-1500:] for a in agents])
    # nothing was taken for anything but oversized, and only by agent 3
    rejected = {i: {k: v for k, v in s.items() if k.startswith("rejected.")} for i, s in listener.status.items()}
    assert set(rejected[TARGET]) <= {"rejected.oversized"}, rejected
    assert all(not r for i, r in rejected.items() if i != TARGET), rejected
    # and every final estimate is the one of the run without the burst
    single = run_simulation(sc, "marginal", steps, seed, namespace=unique_namespace("single"))
    for i in range(8):
        mu, cov = listener.estimates[i]
        np.testing.assert_allclose(mu, single.own_means[i], rtol=0, atol=1e-9)
        np.testing.assert_allclose(cov, single.own_covs[i], rtol=1e-9, atol=0)


def test_the_package_profile_is_used_unless_the_user_chose_one(tmp_path, monkeypatch):
    share = dds_profile.package_profile()
    assert share is not None and share.name == dds_profile.PROFILE_NAME
    assert "<heartbeatPeriod>" in share.read_text()
    clean: dict[str, str] = {}
    assert dds_profile.choose(clean, tmp_path) == ("package", str(share))
    assert dds_profile.choose({"FASTRTPS_DEFAULT_PROFILES_FILE": "/x/mine.xml"}, tmp_path) == ("user", "/x/mine.xml")
    assert dds_profile.choose({"FASTDDS_DEFAULT_PROFILES_FILE": "/x/mine.xml"}, tmp_path) == ("user", "/x/mine.xml")
    # a child of a process that set it: still the package's, not "yours"
    inherited = {"FASTRTPS_DEFAULT_PROFILES_FILE": str(share), dds_profile.MARKER: str(share)}
    assert dds_profile.choose(inherited, tmp_path)[0] == "package"
    assert dds_profile.choose({"RMW_IMPLEMENTATION": "rmw_cyclonedds_cpp"}, tmp_path) == ("other_rmw", None)
    (tmp_path / "DEFAULT_FASTRTPS_PROFILES.xml").write_text("<profiles/>")
    assert dds_profile.choose(clean, tmp_path) == ("user", str(tmp_path / "DEFAULT_FASTRTPS_PROFILES.xml"))
    # in a process: the variable is set, or the user's file kept and named in one line
    monkeypatch.chdir(tmp_path.parent)
    for var in (*dds_profile.PROFILE_VARIABLES, dds_profile.MARKER):
        monkeypatch.delenv(var, raising=False)
    monkeypatch.delenv("RMW_IMPLEMENTATION", raising=False)
    assert dds_profile.use_default() == str(share) == os.environ["FASTRTPS_DEFAULT_PROFILES_FILE"]
    monkeypatch.setenv("FASTRTPS_DEFAULT_PROFILES_FILE", "/x/mine.xml")
    monkeypatch.delenv(dds_profile.MARKER)
    monkeypatch.setattr(dds_profile, "_announced", False)
    lines: list[str] = []
    assert dds_profile.use_default(lines.append) == "/x/mine.xml"
    assert dds_profile.use_default(lines.append) == "/x/mine.xml"
    assert len(lines) == 1 and "/x/mine.xml" in lines[0] and "yours" in lines[0]
    assert os.environ["FASTRTPS_DEFAULT_PROFILES_FILE"] == "/x/mine.xml"
