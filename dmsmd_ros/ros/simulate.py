"""The ``simulate`` executable: every agent node and the world node in one process.

Launch is not available, so this driver builds the scenario, creates the world
node and one :class:`~.localization.agent_node.AgentNode` per agent in one rclpy
context, and spins them with one executor from the main thread
(EventsExecutor, falling back to SingleThreadedExecutor): :mod:`.localization.driver`; with
``--mapping FILE`` the mapping world and one mapper node per robot instead
(:mod:`.mapping.driver`).  It shows a progress
bar (on a terminal; otherwise a line every few seconds) and ends with a summary table;
the exit code is 0 on success and after a stop by SIGINT or SIGTERM (the summary covers
the steps done, a recording is finished), 1 when the run stalls or fails, 2 on bad
arguments.  The nodes live in ``--namespace`` (``/dmsmd``; ``--ros-args -r __ns:=/x`` too).

Examples::

    simulate                                   # the paper's 8-agent ring, 500 steps
    simulate --agents 50 --graph geometric --noise 2 --steps 500 --algorithm marginal --seed 1
    simulate --scenario ring8 --record runs/ring.mcap
    simulate --scenario uwb_team --sensors --steps 30   # the agents on stamped sensor messages (docs/sensors.md)
    simulate --mapping scenarios/office_small.yaml --steps 2000   # the mapping robots
    simulate --mapping scenarios/intel7.yaml --data-dir DIR       # the robots of a recorded log (docs/real_data.md)
"""

from __future__ import annotations

import argparse
import sys
from pathlib import Path

from ..core import cli
from .conventions import stop

#: where ``--record`` without a file name (the demo) records
DEFAULT_RECORDING = Path("runs") / "demo.mcap"


EPILOG = """\
--scenario takes an installed scenario's name (ring8: in $(ros2 pkg prefix --share dmsmd_ros)/scenarios/)
or a YAML file. ROS arguments follow --ros-args (e.g. --ros-args -r __ns:=/lab).

exit status: 0 on success and after a stop by SIGINT or SIGTERM (a recording is finished), 1 when the
run stalls or fails, 2 on bad arguments.

examples:
  ros2 run dmsmd_ros simulate                              # the paper's 8-agent ring, 500 steps
  ros2 run dmsmd_ros simulate --agents 50 --graph geometric --noise 2 --steps 500 --seed 1
  ros2 run dmsmd_ros simulate --scenario ring8 --algorithm gabp --damping 0.2 --record runs/ring.mcap
"""


def build_parser() -> argparse.ArgumentParser:
    p = argparse.ArgumentParser(
        prog="simulate", description="Run every dmsmd agent and the world in one process.",
        formatter_class=argparse.RawDescriptionHelpFormatter, epilog=EPILOG)
    cli.add_scenario_arguments(p)
    cli.add_algorithm_arguments(p, allow_centralized=False)
    cli.add_pooling_arguments(p)
    p.add_argument("--steps", type=int, default=None,
                   help="number of steps (default 500; --mapping: the scenario's estimation.steps)")
    p.add_argument("--seed", type=int, default=None,
                   help="measurement (and graph) seed (default 0; --mapping: the scenario's data.seed)")
    p.add_argument("--mapping", type=Path, default=None, metavar="FILE",
                   help="run the mapping robots of this mapping scenario (mapping_world and one mapper per robot)")
    p.add_argument("--data-dir", type=Path, default=None, metavar="DIR",
                   help="--mapping with a recorded log: the directory its relative source.path is resolved against "
                        "(default: $DMSMD_DATA_DIR, else the scenario file's directory)")
    p.add_argument("--play-rate", type=float, default=None, metavar="R",
                   help="--mapping with a recorded log, --mode async: play the log at R times its own timing "
                        "(default 1)")
    p.add_argument("--map-rate", type=float, default=1.0,
                   help="--mapping with --record: OccupancyGrid publications per second and robot (default 1)")
    p.add_argument("--sensors", action="store_true",
                   help="the world publishes its measurements as stamped sensor messages (output: sensors) and the "
                        "agents take them in windows of their clocks (input: sensors; docs/sensors.md)")
    p.add_argument("--window", type=float, default=None, metavar="S",
                   help="--sensors: seconds per window of the agents' clocks (default 0.3 in one process)")
    p.add_argument("--latency", type=float, default=None, metavar="S",
                   help="--sensors: seconds after its end that a window closes (default 1.5 in one process)")
    p.add_argument("--mode", choices=("sync", "async"), default="sync", help="agent mode (default sync)")
    p.add_argument("--rate", type=float, default=None, help="async: agent and world steps per second")
    p.add_argument("--timeout", type=float, default=None, metavar="S",
                   help="sync: seconds an agent (robot) waits for a neighbour's message before stepping without it "
                        "(default 2, 50 ms per agent above 40); a machine loaded by other work needs more for the "
                        "run to equal the batch run")
    p.add_argument("--namespace", default="/dmsmd",
                   help="the nodes' namespace, under which their topics are (default %(default)s)")
    p.add_argument("--record", type=Path, nargs="?", const=DEFAULT_RECORDING, default=None, metavar="FILE.mcap",
                   help="record the run to MCAP (a name without .mcap: a rosbag2 bag directory); "
                   f"--record alone: {DEFAULT_RECORDING}")
    p.add_argument("--no-progress", action="store_true", help="no progress bar")
    p.add_argument("--stall-timeout", type=float, default=30.0, help="fail when no step is made for this long")
    return p


def main(args: list[str] | None = None) -> int:
    stop.install()
    argv = sys.argv[1:] if args is None else args
    if "--ros-args" in argv:
        k = argv.index("--ros-args")
        argv, ros_args = argv[:k], argv[k:]
    else:
        ros_args = []
    ns = build_parser().parse_args(argv)
    ns.steps_given, ns.seed_given = ns.steps is not None, ns.seed is not None
    ns.steps = 500 if ns.steps is None else ns.steps
    ns.seed = 0 if ns.seed is None else ns.seed
    if ns.steps < 1:
        print("error: --steps must be at least 1", file=sys.stderr)
        return 2
    if ns.timeout is not None and not 0 < ns.timeout <= 3600:
        print("error: --timeout must be more than 0 and at most 3600 s", file=sys.stderr)
        return 2
    if not ns.sensors and (ns.window is not None or ns.latency is not None):
        print("error: --window and --latency need --sensors", file=sys.stderr)
        return 2
    if ns.mapping is not None:
        if ns.sensors:
            print("error: --sensors is for localization, not --mapping", file=sys.stderr)
            return 2
        from .mapping.driver import main_mapping

        return main_mapping(ns, ros_args)
    from .localization.driver import main_localization

    return main_localization(ns, ros_args)


if __name__ == "__main__":
    sys.exit(stop.run(main))
