"""The ``simulate`` executable: every agent node and the world node in one process.

Launch is not available, so this driver builds the scenario, creates the world
node and one :class:`~dmsmd_ros.ros.agent_node.AgentNode` per agent in one rclpy
context, and spins them with one executor from the main thread
(EventsExecutor, falling back to SingleThreadedExecutor).  It shows a progress
bar (on a terminal; otherwise a line every few seconds) and ends with a summary table;
the exit code is 0 on success and after a stop by SIGINT or SIGTERM (the summary covers
the steps done, a recording is finished), 1 when the run stalls or fails, 2 on bad
arguments.  The nodes live in ``--namespace`` (``/dmsmd``; ``--ros-args -r __ns:=/x`` too).

Examples::

    simulate                                   # the paper's 8-agent ring, 500 steps
    simulate --agents 50 --graph geometric --noise 2 --steps 500 --algorithm marginal --seed 1
    simulate --scenario ring8 --record runs/ring.mcap
    simulate --mapping scenarios/office_small.yaml --steps 2000   # the mapping robots (map_simulate.py)
"""

from __future__ import annotations

import argparse
import faulthandler
import gc
import os
import sys
import time
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

import numpy as np

# keep DDS discovery on this host unless the user chose otherwise (README, "Several hosts")
os.environ.setdefault("ROS_AUTOMATIC_DISCOVERY_RANGE", "LOCALHOST")

import rclpy
from rclpy.node import Node
from rclpy.parameter import Parameter

from ..core import cli
from ..core import metrics as core_metrics
from ..core.algorithms import ALGORITHMS
from ..core.algorithms.base import check_supported
from ..core.gaussian import InfoGaussian, mean
from ..core.scenario import Scenario, ScenarioError
from ..core.simulation import simulate as batch_simulate
from . import stop, topics
from .agent_node import AgentNode, ConfigurationError, check_prior_resolvable
from .runner import make_executor
from .scenario_files import ScenarioNotFound, resolve
from .tap import PublisherTap
from .ticker import Ticker
from .world_node import WorldNode


@dataclass
class DriverResult:
    scenario: Scenario
    algorithm: str
    steps: int
    seed: int
    mode: str
    final: list[InfoGaussian]
    own_means: np.ndarray  # (n, d)
    own_covs: np.ndarray
    steps_per_second: float
    startup_seconds: float
    bytes_per_agent_step: float
    rejected: int
    timeouts: int
    history: list[list[InfoGaussian]] | None = None  # history[i][t]: agent i's estimate of step t (as the batch's)
    status: list[dict[str, Any]] = field(default_factory=list)
    interrupted: bool = False
    sent: list[InfoGaussian] = field(default_factory=list)  # the beliefs whose marginals each agent sent last


class Stalled(RuntimeError):
    """No agent made progress for the stall timeout."""


#: seconds between two progress lines when stderr is not a terminal (a log file, a pipe)
PROGRESS_LINE_EVERY = 5.0
#: seconds between two looks of the spin loop at the context and the stop request
STOP_CHECK_PERIOD = 0.005


class _Watch:
    """Progress bar, stall detection and the end of the run (a timer and the agents' last step)."""

    def __init__(self, agents: list[AgentNode], steps: int, stall_timeout: float, progress: bool):
        self.agents, self.steps, self.stall_timeout, self.progress = agents, steps, stall_timeout, progress
        self.tty = progress and sys.stderr.isatty()  # a bar redrawn with \r; else a line now and then
        self.last_line = time.monotonic()
        self.over = False  # every participant finished, or the run stalled (then ``stalled`` says why)
        self.first_step_at: float | None = None
        self.last_min = 0
        self.last_progress = time.monotonic()
        self.stalled = ""
        self.armed_at = 0.0

    def check(self) -> None:
        if not self.over and all(a.finished for a in self.agents):
            self.over = True

    def arm(self) -> None:
        """Last resort against a livelock inside the executor (no Python callback runs any more):
        dump every thread's stack and exit(1) when no tick happened for the stall timeout + 30 s
        (re-armed at most every 5 s: each call restarts faulthandler's watchdog thread)."""
        faulthandler.dump_traceback_later(self.stall_timeout + 35.0, exit=True)
        self.armed_at = time.monotonic()

    def tick(self) -> None:
        now = time.monotonic()
        if now - self.armed_at >= 5.0:
            self.arm()
        lo = min(a.state.step for a in self.agents)
        if self.first_step_at is None:
            firsts = [a.first_step_at for a in self.agents if a.first_step_at is not None]
            self.first_step_at = min(firsts) if firsts else None
        if lo != self.last_min:
            self.last_min, self.last_progress = lo, now
        elif now - self.last_progress > self.stall_timeout and not self.over:
            self.stalled = f"no progress for {self.stall_timeout:.0f} s at step {lo}"
            self.over = True
        if self.progress and (self.tty or now - self.last_line >= PROGRESS_LINE_EVERY):
            self.last_line = now
            el = now - (self.first_step_at or now)
            sys.stderr.write(_progress(lo, self.steps, lo / el if el > 0 else 0.0, tty=self.tty))
            sys.stderr.flush()
        self.check()


def _progress(done: int, total: int, rate: float, width: int = 30, tty: bool = True) -> str:
    """A bar frame (``\r``, redrawn in place on a terminal) or a line of its own."""
    if not tty:
        return f"progress: {done}/{total} steps, {rate:.1f} steps/s\n"
    frac = done / total if total else 1.0
    bar = "#" * int(frac * width) + "." * (width - int(frac * width))
    return f"\r[{bar}] {done}/{total} steps  {rate:7.1f} steps/s"


class DriverLoop:
    """What both single-process drivers (this one and :mod:`.map_simulate`) do once their nodes
    exist: the recorder and the extra nodes join them, one executor spins them all from this thread
    (with the garbage collector's generations frozen: the nodes, the scenario and the plans live for
    the whole run, and its full passes would walk them again and again), a driver node carries the
    ticker and the watch, and the loop ends when every participant has finished, on a stall, or on a
    stop request.  :meth:`close` undoes it all, in the order the drivers need."""

    def __init__(self) -> None:
        self.executor: Any = None
        self.recorder: Any = None
        self.frozen = False
        self.startup = 0.0

    def run(self, context: rclpy.Context, scenario: Any, nodes: list[Any], participants: list[Any], *,
            namespace: str, driver_name: str, steps: int, stall_timeout: float, progress: bool, ticker: Ticker,
            tap: PublisherTap | None, recorder_factory: Any, extra_nodes: list[Any] | None,
            created: float) -> None:
        """Spin ``nodes`` (appended to: recorder, extra nodes, the driver) until every participant has
        finished; ``startup`` is the time from ``created`` until spinning began.  Raises
        KeyboardInterrupt when stopped (SIGINT / SIGTERM, or the context shut down) and
        :class:`Stalled` when no participant made progress for ``stall_timeout``."""
        if recorder_factory is not None:
            self.recorder = recorder_factory(*((context, scenario) if tap is None else (context, scenario, tap)))
            nodes.append(self.recorder)
        for factory in extra_nodes or []:
            nodes.append(factory(context, scenario, ticker))
        self.executor = make_executor(context)
        for nd in nodes:
            self.executor.add_node(nd)
        self.startup = time.monotonic() - created
        gc.collect()
        gc.freeze()
        self.frozen = True
        watch = _Watch(participants, steps, stall_timeout, progress)
        driver = Node(driver_name, namespace=namespace, context=context)
        nodes.append(driver)
        ticker.add(0.1, watch.tick)
        driver.create_timer(min(0.01, ticker.min_period), ticker.tick)
        for p in participants:
            p.on_finish = watch.check
        self.executor.add_node(driver)
        # spin_once in a loop: rclpy 7.1's EventsExecutor.spin_until_future_complete was seen
        # never running a callback (a livelock in C++); its spin_once does not have that problem.
        # Context.ok() takes a lock: the context and the stop request are looked at every few ms,
        # not after every callback
        watch.arm()
        spin_once = self.executor.spin_once
        look_at = 0.0
        stopped = False
        try:
            while not watch.over:
                spin_once(timeout_sec=0.05)
                now = time.monotonic()
                if now >= look_at:
                    if not context.ok() or stop.STOP.requested:
                        stopped = True
                        break
                    look_at = now + STOP_CHECK_PERIOD
        finally:
            faulthandler.cancel_dump_traceback_later()
        if stopped and not watch.over:
            raise KeyboardInterrupt  # stopped (SIGINT / SIGTERM), or the context was shut down
        if watch.stalled:
            raise Stalled(watch.stalled)

    def close(self, context: rclpy.Context, nodes: list[Any]) -> None:
        """Close the recorder, shut the executor down, destroy ``nodes`` and the context, unfreeze."""
        if self.recorder is not None:
            self.recorder.close()
        if self.executor is not None:
            self.executor.shutdown(timeout_sec=1.0)
        for nd in nodes:
            nd.destroy_node()
        rclpy.try_shutdown(context=context)
        if self.frozen:
            gc.unfreeze()


def run_simulation(
    scenario: Scenario,
    algorithm: str = "marginal",
    steps: int = 500,
    seed: int = 0,
    *,
    mode: str = "sync",
    namespace: str = "/dmsmd",
    options: dict[str, Any] | None = None,
    agent_parameters: dict[str, Any] | None = None,
    collect_history: bool = False,
    progress: bool = False,
    stall_timeout: float = 30.0,
    recorder_factory: Any = None,
    args: list[str] | None = None,
    lightweight: bool = True,
    extra_nodes: list[Any] | None = None,
) -> DriverResult:
    """Run the scenario with ROS nodes in this process and return the final beliefs.

    The nodes live in ``namespace`` (a ``-r __ns:=`` among ``args`` moves them all).  The run ends
    when every agent has made ``steps`` steps, on a stall, or when :data:`.stop.STOP` is set (the
    executable's SIGINT / SIGTERM; ``interrupted`` in the result).

    ``recorder_factory(context, scenario)`` may return a node that records the run
    (it is spun by the same executor and closed at the end); when the factory's ``use_tap``
    is true it is called as ``recorder_factory(context, scenario, tap)`` with the
    :class:`~.tap.PublisherTap` of every publisher of the world and the agents; each of ``extra_nodes``
    is called as ``f(context, scenario, ticker)`` and its node spun alongside (tests use
    it for fault injection).
    """
    options = dict(options or {})
    try:  # before any node: one clear error (the agents would each raise it)
        check_supported(ALGORITHMS[algorithm], scenario)
    except ValueError as exc:
        raise ConfigurationError(f"parameter algorithm: {exc}") from None
    context = rclpy.Context()
    rclpy.init(context=context, args=args, **stop.rclpy_init_options())
    history: list[list[InfoGaussian]] | None = [[] for _ in range(scenario.n)] if collect_history else None
    nodes: list[Any] = []
    loop = DriverLoop()
    interrupted = False
    try:
        created = time.monotonic()
        ticker = Ticker()  # one ROS timer for every node's periodic work (see ticker.py)
        # the recording takes what the nodes publish from their publishers (tap.py), not over DDS
        tap = PublisherTap() if getattr(recorder_factory, "use_tap", False) else None
        world = WorldNode(scenario=scenario, namespace=namespace, context=context, ticker=ticker, tap=tap,
                          parameter_overrides=[
            Parameter("seed", value=seed), Parameter("steps", value=steps), Parameter("mode", value=mode),
            # every node exists before spinning starts: no need to hold step 0 back
            Parameter("start_timeout", value=0.0), Parameter("exit_when_done", value=False),
        ])
        nodes.append(world)
        params = {"steps": steps, "mode": mode, "algorithm": algorithm,
                  "exit_when_done": False, "timeout": driver_timeout(scenario.n), **(agent_parameters or {})}
        if mode == "sync" and "rate" not in params:  # the watchdog's rate: every node is local, and the
            params["rate"] = DRIVER_WATCHDOG_RATE  # timeout long (agent_node.watchdog_period)
        if "damping" in options:
            params["damping"] = float(options["damping"])
        if "cbp_alpha" in options:
            params["cbp_alpha"] = float(options["cbp_alpha"])

        def on_step(node: AgentNode) -> None:  # every new estimate (the reading of the configured options)
            history[node.agent_id].append(node.estimate())  # type: ignore[index]

        agents: list[AgentNode] = []
        for i in range(scenario.n):
            overrides = [Parameter("agent_id", value=i)] + [Parameter(k, value=v) for k, v in params.items()]
            a = AgentNode(node_name=f"agent_{i}", namespace=namespace, scenario=scenario, context=context,
                          parameter_overrides=overrides,
                          on_step=on_step if collect_history else None, lightweight=lightweight, ticker=ticker,
                          tap=tap)
            if history is not None and a.reading is not None:  # the pooled reading of step 0 needs its messages
                history[i].append(a.estimate())
            agents.append(a)
        nodes.extend(agents)
        loop.run(context, scenario, nodes, agents, namespace=namespace, driver_name="driver", steps=steps,
                 stall_timeout=stall_timeout, progress=progress, ticker=ticker, tap=tap,
                 recorder_factory=recorder_factory, extra_nodes=extra_nodes, created=created)
        firsts = [a.first_step_at for a in agents if a.first_step_at is not None]
        first_step_at = min(firsts) if firsts else None
        ended = time.monotonic()
    except KeyboardInterrupt:
        interrupted = True
        ended = time.monotonic()
        first_step_at = locals().get("first_step_at")
        agents = locals().get("agents", [])
    finally:
        if progress and sys.stderr.isatty():
            sys.stderr.write("\n")
        loop.close(context, nodes)
    startup = loop.startup
    done_steps = min((a.state.step for a in agents), default=0)
    span = (ended - first_step_at) if first_step_at else float("nan")
    rate = (done_steps - 1) / span if first_step_at and span > 0 and done_steps > 1 else float("nan")
    final = [a.estimate() for a in agents]
    sent = [a.alg.estimate(a.ctx, a.sent_state) for a in agents]
    own = [a.own_estimate() for a in agents]
    return DriverResult(
        scenario=scenario, algorithm=algorithm, steps=done_steps, seed=seed, mode=mode, final=final, sent=sent,
        own_means=np.array([o[0] for o in own]) if own else np.zeros((0, 2)),
        own_covs=np.array([o[1] for o in own]) if own else np.zeros((0, 2, 2)),
        steps_per_second=rate, startup_seconds=startup,
        bytes_per_agent_step=float(np.mean([a.bytes_sent for a in agents]) / max(done_steps, 1)) if agents else 0.0,
        rejected=sum(sum(a.rejected.values()) for a in agents),
        timeouts=sum(a.counters["timeouts"] for a in agents),
        history=history, status=[a.status_values() for a in agents], interrupted=interrupted,
    )


COLUMNS = [
    ("algorithm", "algorithm", "s"),
    ("steps", "steps", "d"),
    ("final_error", "error", ".4f"),
    ("gap", "gap to central", ".2e"),
    ("map_error", "MAP error", ".4f"),
    ("consensus_gap", "consensus gap", ".2e"),
    ("bytes", "bytes/agent/step", ".0f"),
    ("rate", "steps/s", ".1f"),
    ("rejected", "rejected", "d"),
    ("timeouts", "timeouts", "d"),
]


def summary_row(res: DriverResult) -> dict[str, Any]:
    sc = res.scenario
    central = batch_simulate(sc, "centralized", res.steps, res.seed, record="none")
    c_mu = mean(central.final[0])
    # the consensus gap of the marginals last exchanged (what a recording of the wire shows; with the
    # pooled reading the estimates are the pooled Gaussians, one phase later)
    cg = core_metrics.consensus_gap_of(res.sent or res.final, sc.edges)[0]
    map_error = None
    if not sc.linear:  # the best achievable with these measurements (for relative positions: the central column)
        from ..core.map_estimate import batch_map
        from ..core.measurements import generate

        est = batch_map(sc, generate(sc, res.seed, res.steps))
        map_error = float(np.linalg.norm(est.positions - sc.positions, axis=1).mean())
    return {
        "algorithm": res.algorithm,
        "steps": res.steps,
        "final_error": float(np.linalg.norm(res.own_means - sc.positions, axis=1).mean()),
        "gap": float(np.linalg.norm(res.own_means - c_mu, axis=1).mean()),
        "map_error": map_error,
        "consensus_gap": cg,
        "bytes": res.bytes_per_agent_step,
        "rate": res.steps_per_second,
        "rejected": res.rejected,
        "timeouts": res.timeouts,
    }


#: sync mode in the driver: watchdog runs per second of each agent (timeouts, status heartbeat); the
#: executables' default is 20 (parameter rate)
DRIVER_WATCHDOG_RATE = 5.0


def driver_timeout(n_agents: int) -> float:
    """The agents' sync ``timeout`` in the driver: every agent shares one core here, so a round
    of a large network takes long and a pause (a recording chunk, the garbage collector) is
    not a dead neighbour; 2 s (the executable's default) up to 40 agents, then 50 ms per agent."""
    return max(2.0, 0.05 * n_agents)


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
    p.add_argument("--map-rate", type=float, default=1.0,
                   help="--mapping with --record: OccupancyGrid publications per second and robot (default 1)")
    p.add_argument("--mode", choices=("sync", "async"), default="sync", help="agent mode (default sync)")
    p.add_argument("--rate", type=float, default=None, help="async: agent and world steps per second")
    p.add_argument("--namespace", default="/dmsmd",
                   help="the nodes' namespace, under which their topics are (default %(default)s)")
    p.add_argument("--record", type=Path, nargs="?", const=DEFAULT_RECORDING, default=None, metavar="FILE.mcap",
                   help="record the run to MCAP (a name without .mcap: a rosbag2 bag directory); "
                   f"--record alone: {DEFAULT_RECORDING}")
    p.add_argument("--no-progress", action="store_true", help="no progress bar")
    p.add_argument("--stall-timeout", type=float, default=30.0, help="fail when no step is made for this long")
    return p


def main(args: list[str] | None = None) -> int:
    stopper = stop.install()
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
    if ns.mapping is not None:
        from .map_simulate import main_mapping

        return main_mapping(ns, ros_args)
    try:
        topics.check_namespace(ns.namespace)
        if ns.scenario:
            ns.scenario = str(resolve(ns.scenario))
        scenario = cli.scenario_from_args(ns)
        check_prior_resolvable(scenario)
    except (ScenarioError, ScenarioNotFound, ValueError) as exc:
        print(f"error: {exc}", file=sys.stderr)
        return 2
    recorder_factory = None
    if ns.record is not None:
        from .recorder import RecorderError, recorder_factory_for

        try:
            recorder_factory = recorder_factory_for(ns.record, ns.namespace)
        except RecorderError as exc:
            print(f"error: {exc}", file=sys.stderr)
            return 2
    agent_params: dict[str, Any] = {}
    if ns.rate is not None:
        agent_params["rate"] = ns.rate
    options = f", {scenario.pooling.label()}" if ns.algorithm in ("full", "marginal") else ""
    print(f"{scenario.name}: {scenario.n} agents, {len(scenario.edges)} edges, {ns.algorithm}{options}, {ns.mode}, "
          f"{ns.steps} steps, seed {ns.seed}", flush=True)
    try:
        res = run_simulation(
            scenario, ns.algorithm, ns.steps, ns.seed, mode=ns.mode, namespace=ns.namespace,
            options=cli.algorithm_options(ns), agent_parameters=agent_params, progress=not ns.no_progress,
            stall_timeout=ns.stall_timeout, recorder_factory=recorder_factory, args=["dmsmd_simulate", *ros_args],
        )
    except (ConfigurationError, ValueError) as exc:
        print(f"error: {exc}", file=sys.stderr)
        return 2
    except Stalled as exc:
        print(f"error: the run stalled: {exc}", file=sys.stderr)
        return 1
    row = summary_row(res)
    print(cli.format_table([row], COLUMNS))
    print(f"start-up {res.startup_seconds:.2f} s")
    if recorder_factory is not None:
        print(f"recording: {recorder_factory.summary()}")
        if recorder_factory.error:
            print(f"error: {recorder_factory.error}", file=sys.stderr)
    if recorder_factory is not None and recorder_factory.error:
        return 1
    if res.interrupted:
        why = f"stopped by {stopper.name}" if stopper.requested else "interrupted"
        print(f"{why} after {res.steps} of {ns.steps} steps", file=sys.stderr)
        return stop.EXIT_STOPPED
    if not np.all(np.isfinite(res.own_means)):
        print("error: non-finite estimates", file=sys.stderr)
        return 1
    return 0


if __name__ == "__main__":
    sys.exit(stop.run(main))
