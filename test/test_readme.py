"""The command blocks of the README and of ``docs/*.md``, run verbatim from their text, so that the
documentation cannot drift from the code.

Every ```bash block of the README is listed in :data:`BLOCKS` by its first line: run (alone, or
after the block it depends on), or skipped with the reason.  A block that is not listed fails the
test: a new block is classified when it is written.  ros2cli is not on PyPI, so the blocks run with
a stand-in ``ros2`` on the PATH that does what the README's two verbs do with the ament index:
``ros2 run PKG EXE ARGS`` runs ``<prefix>/lib/PKG/EXE`` as its child, as ros2cli does (a SIGTERM ends
the wrapper alone; it is not forwarded), ``ros2 pkg prefix [--share] PKG`` prints the prefix (or
share directory).  (The README's own stand-in for a shell without ros2cli, ``scripts/ros2cli/ros2``,
execs the executable instead; the "Your shell" block checks it.)  Each block runs in ``bash -e`` in an
empty directory (after
the block's ``before`` lines: what it expects to find there, such as the source tree's ``scenarios/``).
"""

from __future__ import annotations

import os
import re
import shlex
import signal
import subprocess
import sys
import textwrap
import time
from dataclasses import dataclass
from pathlib import Path

import numpy as np
import pytest
from rosutil import REPO, ros2_stand_in, sourced_env

pytestmark = [pytest.mark.ros, pytest.mark.slow]

README = REPO / "README.md"
DOCS = sorted((REPO / "docs").glob("*.md"))



@dataclass(frozen=True)
class Run:
    before: str = ""  # bash lines run before the block (what it expects in its directory)
    after: str = ""  # the first line of a block to run after this one, in the same shell
    check: str = ""  # bash lines appended to the block (checks of what it did)
    timeout: float = 300.0
    #: the first lines of blocks run at the same time as this one, each in a subshell in the background
    #: started before it (the other terminals of a multi-terminal example); this block waits for them
    alongside: tuple[str, ...] = ()


@dataclass(frozen=True)
class Skip:
    reason: str


@dataclass(frozen=True)
class Within:
    """Run verbatim as the ``after`` of another block (not a second time on its own)."""

    block: str


RECORDER = "ros2 run dmsmd_ros recorder --ros-args -p output:=runs/ring.mcap -p scenario:=ring8 \\"
NETWORK = "for i in $(seq 0 7); do"
WRAPPED_AGENT = "ros2 run dmsmd_ros agent --ros-args -p agent_id:=0 -p scenario:=ring8 > agent0.log 2>&1 &"
NONLINEAR = "python -m dmsmd_ros.batch --scenario scenarios/uwb20.yaml --steps 500 --seed 1"
INTEL_RECORDER = ("ros2 run dmsmd_ros recorder --ros-args -p output:=runs/intel_mp.mcap "
                  "-p scenario:=test/data/intel_excerpt.yaml -p exit_when_done:=true &")
MRCLAM_RECORDER = "ros2 run dmsmd_ros recorder --ros-args -p output:=runs/mrclam_mp.mcap -p exit_when_done:=true &"
SOURCE_SCENARIOS = f"cp -r {shlex.quote(str(REPO / 'scenarios'))} scenarios"  # paths as from the source tree
MAPPING_EXAMPLE = ("ros2 run dmsmd_ros simulate --mapping scenarios/office_small.yaml --steps 5000 "
                   "--record runs/office_small.mcap")
# the clone as the README's "Your shell" expects it: its venv, its build, its scripts
CLONE = "\n".join(f"ln -s {shlex.quote(str(REPO / d))} {d}" for d in (".venv", "install", "scripts"))
SOURCE_TEST_DATA = f"mkdir -p test && cp -r {shlex.quote(str(REPO / 'test' / 'data'))} test/data"
#: the README's UWB team (docs/sensors.md explains it): the beacons' agents, and the robots' agents in their own
#: terminals, fed by a stand-in for the robots' UWB drivers (started outside the block's job table: the block's
#: `wait` does not wait for it)
UWB_BEACONS = "for i in 0 1 2; do   # the beacons (anchors): they take no readings, they pool with the robots"
UWB_ROBOTS = tuple(f"ros2 run dmsmd_ros agent --ros-args -p agent_id:={i} -p scenario:=uwb_team -p input:=sensors "
                   "-p steps:=30 \\" for i in (3, 4, 5))
SIMULATE_SENSORS = ("ros2 run dmsmd_ros simulate --scenario uwb_team --sensors --steps 30   "
                    "# the UWB team in one process")
UWB_DRIVERS = (f"( {shlex.quote(sys.executable)} {shlex.quote(str(REPO / 'test' / 'uwb_standin.py'))} "
               f"{shlex.quote(str(REPO / 'scenarios' / 'uwb_team.yaml'))} --robots 3 4 5 --rate 2 & )")

BLOCKS: dict[str, Run | Skip | Within] = {
    "make demo    # venv + ROS 2 Jazzy wheels + colcon build, then the default simulation (8-agent ring)": Skip(
        "builds its own .venv from PyPI (network) and `make test` runs this suite: the CI (.ci/run) runs both"),
    NETWORK: Within(RECORDER),  # the network that the recorder block records
    "source .venv/bin/activate                                   # Python 3.11 with the ROS 2 Jazzy wheels": Run(
        before=CLONE,
        check="test -d \"$(ros2 pkg prefix --share dmsmd_ros)/scenarios\"\n"
              "test -d \"$(scripts/ros2cli/ros2 pkg prefix --share dmsmd_ros)/scenarios\"\n"
              "scripts/ros2cli/ros2 run dmsmd_ros simulate --help | grep -q usage\n"
              "ros2 run dmsmd_ros simulate --help | grep -q usage\n"
              "python -c \"from ament_index_python import get_package_prefix as g; print(g('geometry_msgs'))\""),
    "ros2 run dmsmd_ros simulate                                   # the paper's 8-agent ring, 500 steps": Run(),
    "python -m dmsmd_ros.batch --agents 12 --graph geometric --noise 2 --steps 200 --algorithm marginal --seed 7":
        Run(),
    RECORDER: Run(after=NETWORK, check="wait\nros2 run dmsmd_ros report runs/ring.mcap --out runs/ring_report"),
    "export FASTRTPS_DEFAULT_PROFILES_FILE=$(ros2 pkg prefix --share dmsmd_ros)/fastdds/bounded_memory.xml": Run(
        check='test -f "$FASTRTPS_DEFAULT_PROFILES_FILE" && test "$RMW_FASTRTPS_USE_QOS_FROM_XML" = 1'),
    NONLINEAR: Run(before=SOURCE_SCENARIOS, check="test -f results/uwb20_marginal_seed1.npz\n"
                   "test -f results/circulant_1_2_n10_marginal_seed0.npz"),
    "ros2 run dmsmd_ros simulate --scenario uwb20 --steps 200 --record runs/uwb20.mcap": Run(
        check="test -s runs/uwb20_report/error.png && grep -q 'batch MAP' runs/uwb20_report/summary.md"),
    "python -m dmsmd_ros.batch --mapping scenarios/office7.yaml                          "
    "# marginal DGVI, 100k steps: 1-4 min":
        Skip("long: runs of 100k and 20k steps on the 7-robot office and the benchmark of every mapping method; "
             "test_mapping_bench.py runs the batch and the benchmark on a tiny scenario"),
    "ros2 run dmsmd_ros simulate --mapping scenarios/office_small.yaml --steps 500         # 4 robots, one process":
        Run(before=SOURCE_SCENARIOS, check="test -s runs/office_small_report/maps_final.png\n"
            "test -f results/office_small_stream_marginal_seed0.npz"),
    MAPPING_EXAMPLE: Run(before=SOURCE_SCENARIOS, timeout=900, check="test -s runs/office_small_report/maps_final.png"),
    "ros2 run dmsmd_ros mapping_world --ros-args -p scenario:=scenarios/office_small.yaml &": Run(
        before=SOURCE_SCENARIOS),
    "python -m dmsmd_ros.bench held_out --steps 200 --seeds 10 --families mixed40 corridor20 --no-centroid --jobs 2":
        Skip("long: 20 layouts of 20 and 40 agents over 200 steps, tens of minutes on two cores; "
             "test_bench_held_out.py runs the subcommand on one small layout"),
    "python -m dmsmd_ros.batch --mapping scenarios/intel7.yaml --data-dir DIR                 # 7 robots, one pass":
        Skip("needs the Intel Research Lab log, which is not part of the package; the next block runs the same "
             "command on the committed excerpt, test_mapping_recorded.py runs it on hostile copies"),
    "python -m dmsmd_ros.batch --mapping test/data/intel_excerpt.yaml --out results/intel_excerpt.npz": Run(
        before=SOURCE_TEST_DATA, check="test -s results/intel_excerpt.npz"),
    UWB_BEACONS: Run(before=UWB_DRIVERS, alongside=UWB_ROBOTS, timeout=240),
    **{robot: Within(UWB_BEACONS) for robot in UWB_ROBOTS},
    SIMULATE_SENSORS: Run(timeout=240),
    "ros2 run dmsmd_ros simulate --mapping test/data/intel_excerpt.yaml --record runs/intel_excerpt.mcap   # 894 steps":
        Run(before=SOURCE_TEST_DATA, timeout=900.0,
            check="test -s runs/intel_excerpt_report/maps_final.png\ntest -s runs/intel_excerpt_report/map_l1.png"),
    INTEL_RECORDER: Run(before=SOURCE_TEST_DATA, timeout=900.0,
                        check="test -s runs/intel_mp_report/maps_final.png"),
    "ros2 run dmsmd_ros simulate --mapping scenarios/intel7.yaml --data-dir DIR --timeout 60 --map-rate 0.1 "
    "--record runs/intel7.mcap": Skip(
        "needs the Intel Research Lab log, which is not part of the package, and takes 25 minutes; the blocks "
        "before run the same executables on the committed excerpt"),
    "python -m dmsmd_ros.datasets.mrclam test/data/mrclam6_excerpt": Run(before=SOURCE_TEST_DATA),
    "python -m dmsmd_ros.bench landmarks --data-dir DIR     # DIR/mrclam6; 11-26 min on 2 shared cores": Skip(
        "needs MR.CLAM Dataset 6, which is not part of the package, and takes minutes; test_bench.py runs the "
        "benchmark on the committed excerpt"),
    "python -m dmsmd_ros.ros.landmarks test/data/mrclam6_excerpt --loss huber --record runs/mrclam_excerpt.mcap": Run(
        before=SOURCE_TEST_DATA, timeout=600.0,
        check="test -s runs/mrclam_excerpt_report/landmarks.png\n"
              "grep -q 'final RMSE' runs/mrclam_excerpt_report/summary.md"),
    "python -m dmsmd_ros.ros.landmarks DIR/mrclam6 --loss huber --timeout 60 --record runs/mrclam6.mcap   # 1-2 min":
        Skip("needs MR.CLAM Dataset 6, which is not part of the package; the block before runs the same command on "
             "the committed excerpt, test_ros_landmarks.py runs it on hostile copies"),
    MRCLAM_RECORDER: Run(before=SOURCE_TEST_DATA, timeout=600.0, check="test -s runs/mrclam_mp_report/landmarks.png"),
    WRAPPED_AGENT: Run(check="for _ in $(seq 1200); do grep -q 'stopped by SIGTERM' agent0.log && break; sleep 0.1; "
                       "done\ntail -n 1 agent0.log | grep 'stopped by SIGTERM'"),
    "export ROS_DOMAIN_ID=17": Skip(
        "moves to another DDS domain with subnet-wide discovery, and its agent waits for a network spread over "
        "several hosts: test_ros_hosts.py runs that case (two network namespaces)"),
}


def readme_blocks() -> dict[str, str]:
    """Every ```bash block of the README and of ``docs/*.md`` by its first line (indented blocks of list
    items too)."""
    blocks: dict[str, str] = {}
    for doc in (README, *DOCS):
        for m in re.finditer(r"^( *)```bash\n(.*?)^\1```", doc.read_text(), flags=re.S | re.M):
            text = textwrap.dedent(m.group(2))
            first = text.splitlines()[0].strip()
            assert first not in blocks, f"two blocks start with {first!r} ({doc.name}): make them differ"
            blocks[first] = text
    return blocks


def test_every_readme_block_is_run_or_skipped_with_a_reason():
    blocks = readme_blocks()
    unknown = sorted(set(blocks) - set(BLOCKS))
    assert not unknown, f"README blocks that this test neither runs nor skips (add them to BLOCKS): {unknown}"
    gone = sorted(set(BLOCKS) - set(blocks))
    assert not gone, f"BLOCKS lists blocks that are no longer in the README: {gone}"
    for first, how in BLOCKS.items():
        if isinstance(how, Within):
            host = BLOCKS[how.block]
            assert isinstance(host, Run) and (host.after == first or first in host.alongside), first


@pytest.fixture(scope="module")
def shell_env(tmp_path_factory) -> dict[str, str]:
    bindir = tmp_path_factory.mktemp("bin")
    ros2_stand_in(bindir)
    env = sourced_env()
    env["PATH"] = f"{bindir}:{Path(sys.executable).parent}:{env.get('PATH', '')}"
    env.setdefault("VIRTUAL_ENV", sys.prefix)
    return env


RUNNABLE = [first for first, how in BLOCKS.items() if isinstance(how, Run)]


def _end_group(pgid: int) -> None:
    """SIGTERM, then SIGKILL, to what is left of the block's process group."""
    for sig in (signal.SIGTERM, signal.SIGKILL):
        try:
            os.killpg(pgid, sig)
        except ProcessLookupError:
            return
        end = time.monotonic() + 20
        while time.monotonic() < end:
            try:
                os.killpg(pgid, 0)
            except ProcessLookupError:
                return
            time.sleep(0.1)


@pytest.mark.parametrize("first", RUNNABLE)
def test_readme_block_runs(first, shell_env, tmp_path):
    blocks = readme_blocks()
    how = BLOCKS[first]
    assert isinstance(how, Run)
    script = (how.before + "\n" if how.before else "")
    script += "".join(f"(\n{blocks[other]}\n) &\n" for other in how.alongside) + blocks[first]
    if how.after:
        script += "\n" + blocks[how.after]
    script += "\n" + how.check + "\n"
    log = tmp_path / "out.log"
    with open(log, "w") as out:  # its own process group: what the block starts in the background ends with it
        proc = subprocess.Popen(["bash", "-e", "-c", script], env=shell_env, cwd=tmp_path, stdout=out,
                                stderr=subprocess.STDOUT, text=True, start_new_session=True)
        try:
            code = proc.wait(timeout=how.timeout)
        except subprocess.TimeoutExpired:
            code = None
        finally:
            _end_group(proc.pid)
    text = log.read_text()
    assert code == 0, f"README block {first!r} failed ({code}):\n{text[-4000:]}"
    assert "Traceback" not in text and "FATAL" not in text and "error:" not in text, text[-4000:]
    if how.after == NETWORK:  # the one-process-per-agent network ends by itself, each node with its last line
        assert len(re.findall(r"agent \d: step 200 of 200, .*; done", text)) == 8, text[-4000:]
        assert re.search(r"world: .*, 8 of 8 agents finished.*; done", text), text[-4000:]
    if first == RECORDER:
        assert re.search(r"recorded \d+ messages on \d+ topics to runs/ring.mcap: complete; done", text), text[-4000:]
        assert (tmp_path / "runs" / "ring_report" / "summary.md").exists()
    if first == NONLINEAR:  # both runs, each with its ratio to the batch MAP
        assert len(re.findall(r"^ *marginal +\d", text, flags=re.M)) == 2 and text.count("error/MAP error") == 2, text
    if first == UWB_BEACONS:
        check_uwb_team(text)
    if first == SIMULATE_SENSORS:  # 30 steps on the world's sensor messages, every reading accepted
        assert "30 steps, seed 0, on sensor messages" in text, text[-4000:]
        assert re.search(r"^ *marginal +30 +[\d.]+ +- +- +.* 0 +0$", text, flags=re.M), text[-4000:]
        assert int(re.search(r"readings: \d+ taken, (\d+) applied", text).group(1)) > 0, text[-4000:]
    if first == INTEL_RECORDER:  # every mapper finished, the player and the recorder with them
        assert "player intel_excerpt: " in text and "7 of 7 consumers finished" in text, text[-4000:]
        assert re.search(r"recorded \d+ messages on \d+ topics to runs/intel_mp.mcap: complete", text), text[-4000:]
    if first.startswith("source .venv/bin/activate"):  # the wheels' packages are found
        assert text.strip().splitlines()[-1] == shell_env["VIRTUAL_ENV"], text


def check_uwb_team(text: str) -> None:
    """The README's UWB team: every agent made its 30 steps; each robot took readings of its driver and ends
    within 0.25 m of where the stand-in driver put it (the scenario's positions)."""
    from dmsmd_ros.core.scenario import load_scenario

    truth = load_scenario(REPO / "scenarios" / "uwb_team.yaml").positions
    done = {int(m.group(1)): m for m in re.finditer(
        r"agent (\d): step 30 of 30, .*?, (\d+) readings \((\d+) applied(?:, \d+ withheld)?\), "
        r"position \(([-\d.]+), ([-\d.]+)\) ± ([\d.]+); done", text)}
    assert sorted(done) == list(range(6)), text[-4000:]
    for i in (3, 4, 5):
        m = done[i]
        assert int(m.group(3)) > 0, m.group(0)
        error = float(np.hypot(float(m.group(4)) - truth[i][0], float(m.group(5)) - truth[i][1]))
        assert error < 0.25, (error, m.group(0))
