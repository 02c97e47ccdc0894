"""Several hosts: agents in different network namespaces must discover each other and talk over UDP.

Three namespaces: two "hosts" and a hub holding a bridge, joined by veth pairs
(10.213.<pid % 200>.0/24).  Fast DDS is restricted to UDPv4 (``FASTDDS_BUILTIN_TRANSPORTS``)
so that the shared /dev/shm of this one machine cannot carry the data instead, and
discovery is opened to the subnet (``ROS_AUTOMATIC_DISCOVERY_RANGE=SUBNET``).  The
namespaces are removed even when the test fails.  Everything stays inside this machine.
"""

from __future__ import annotations

import json
import os
import subprocess
import sys
from pathlib import Path

import numpy as np
import pytest
from rosutil import executable, sourced_env, unique_namespace

from dmsmd_ros.core.scenario import make_scenario, save_scenario
from dmsmd_ros.ros.localization.driver import run_simulation

pytestmark = [pytest.mark.ros, pytest.mark.slow]

HERE = Path(__file__).resolve().parent


def sh(*cmd: str) -> None:
    subprocess.run(cmd, check=True, capture_output=True, text=True)


class Hosts:
    def __init__(self, tag: str, count: int = 2) -> None:
        self.names = [f"dmsmd{tag}h{k}" for k in range(count)]
        self.hub = f"dmsmd{tag}hub"
        self.net = f"10.213.{os.getpid() % 200}"
        self.count = count

    def __enter__(self) -> Hosts:
        try:
            sh("ip", "netns", "add", self.hub)
            sh("ip", "netns", "exec", self.hub, "ip", "link", "add", "br0", "type", "bridge")
            sh("ip", "netns", "exec", self.hub, "ip", "link", "set", "br0", "up")
            for k, name in enumerate(self.names):
                sh("ip", "netns", "add", name)
                a, b = f"dv{k}a{os.getpid() % 1000}", f"dv{k}b{os.getpid() % 1000}"
                sh("ip", "link", "add", a, "type", "veth", "peer", "name", b)
                sh("ip", "link", "set", a, "netns", name)
                sh("ip", "link", "set", b, "netns", self.hub)
                sh("ip", "netns", "exec", self.hub, "ip", "link", "set", b, "master", "br0")
                sh("ip", "netns", "exec", self.hub, "ip", "link", "set", b, "up")
                sh("ip", "netns", "exec", name, "ip", "addr", "add", f"{self.net}.{k + 1}/24", "dev", a)
                sh("ip", "netns", "exec", name, "ip", "link", "set", a, "up")
                sh("ip", "netns", "exec", name, "ip", "link", "set", "lo", "up")
                sh("ip", "netns", "exec", name, "ip", "route", "add", "224.0.0.0/4", "dev", a)
        except BaseException:
            self.__exit__(None, None, None)
            raise
        return self

    def __exit__(self, *exc) -> None:
        for name in [*self.names, self.hub]:
            subprocess.run(["ip", "netns", "del", name], capture_output=True)

    def run(self, k: int, cmd: list[str], env: dict[str, str], log: Path) -> subprocess.Popen:
        out = open(log, "w")
        return subprocess.Popen(["ip", "netns", "exec", self.names[k], *cmd], env=env, stdout=out,
                                stderr=subprocess.STDOUT)


def test_agents_on_two_hosts_converge_as_in_one_process(tmp_path):
    if os.geteuid() != 0:
        pytest.fail("this test needs root (ip netns); root is available in this project's CI")
    sc = make_scenario("ring", 8, noise=2.0)
    path = tmp_path / "ring8.yaml"
    save_scenario(sc, path)
    ns, steps, seed = unique_namespace("hosts"), 40, 6
    env = sourced_env({"ROS_AUTOMATIC_DISCOVERY_RANGE": "SUBNET", "FASTDDS_BUILTIN_TRANSPORTS": "UDPv4",
                       "PYTHONPATH": f"{HERE}:{sourced_env().get('PYTHONPATH', '')}"})
    procs = []
    with Hosts(str(os.getpid() % 10000)) as hosts:
        try:
            out = tmp_path / "estimates.json"
            procs.append(hosts.run(1, [sys.executable, str(HERE / "collect_estimates.py"), "8", ns, str(out), "150"],
                                   env, tmp_path / "collector.log"))
            procs.append(hosts.run(0, [executable("world", env), "--ros-args", "-p", f"scenario:={path}",
                                       "-p", f"seed:={seed}", "-p", f"steps:={steps}", "-r", f"__ns:={ns}"],
                                   env, tmp_path / "world.log"))
            for i in range(8):
                procs.append(hosts.run(i % 2, [executable("agent", env), "--ros-args", "-p", f"agent_id:={i}",
                                               "-p", f"scenario:={path}", "-p", f"steps:={steps}",
                                               "-r", f"__ns:={ns}"], env, tmp_path / f"agent_{i}.log"))
            assert procs[0].wait(timeout=180) == 0, (tmp_path / "collector.log").read_text()[-3000:]
        finally:
            for p in procs:
                if p.poll() is None:
                    p.kill()
                p.wait(timeout=10)
    data = json.loads(out.read_text())
    assert all(s["rejected_total"] == "0" and s.get("timeouts", "0") == "0" for s in data["status"].values())
    single = run_simulation(sc, "marginal", steps, seed, namespace=unique_namespace("one"))
    for i in range(8):
        mu, cov = (np.array(x) for x in data["estimates"][str(i)])
        np.testing.assert_allclose(mu, single.own_means[i], rtol=0, atol=1e-9)
        np.testing.assert_allclose(cov, single.own_covs[i], rtol=1e-9, atol=0)
