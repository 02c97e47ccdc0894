"""The localization network in one process: the world node and one agent node per agent.

Launch is not available, so this driver builds the world node and one
:class:`~.agent_node.AgentNode` per agent in one rclpy context and spins them with one executor
from the main thread (:class:`~..network.driver_loop.DriverLoop`: EventsExecutor, falling back to
SingleThreadedExecutor).  :func:`run_simulation` returns the final beliefs, :func:`summary_row` the
row of the summary table (against the batch simulator's centralized posterior), and
:func:`main_localization` is the ``simulate`` executable without ``--mapping`` (:mod:`..simulate`).
"""

from __future__ import annotations

import os
import sys
import time
from dataclasses import dataclass, field
from typing import Any

import numpy as np

# keep DDS discovery on this host unless the user chose otherwise (docs/ros.md, "Several hosts")
os.environ.setdefault("ROS_AUTOMATIC_DISCOVERY_RANGE", "LOCALHOST")

from rclpy.exceptions import InvalidParameterValueException

from ...core import cli
from ...core import metrics as core_metrics
from ...core.algorithms import ALGORITHMS
from ...core.algorithms.base import check_supported
from ...core.gaussian import InfoGaussian, mean
from ...core.scenario import Scenario, ScenarioError
from ...core.simulation import simulate as batch_simulate
from ..conventions import stop
from ..conventions.params import ConfigurationError
from ..conventions.scenario_files import ScenarioNotFound, resolve
from ..interfaces import topics
from ..network import driver_loop
from ..network.driver_loop import DRIVER_WATCHDOG_RATE, DriverLoop, Stalled, as_parameters, driver_timeout
from ..network.ticker import Ticker
from ..recording.tap import PublisherTap
from .agent_node import AgentNode
from .configuration import check_prior_resolvable
from .world_node import WorldNode

#: the agents' windows with ``sensors`` (docs/sensors.md): every node shares one executor here, so a reading
#: can wait behind every agent's step before it is delivered; a latency of 1.5 s keeps it out of ``stamp_late``,
#: and windows of 0.3 s hold several of the world's ticks (20 Hz) even when a loaded machine slows the timer
DRIVER_SENSOR_WINDOWS = {"window": 0.3, "latency": 1.5}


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
    sensors: bool = False  # the agents took stamped sensor messages (their own windows), not the world's steps
    status: list[dict[str, Any]] = field(default_factory=list)
    interrupted: bool = False
    sent: list[InfoGaussian] = field(default_factory=list)  # the beliefs whose marginals each agent sent last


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
    sensors: bool = False,
    world_parameters: dict[str, Any] | None = None,
) -> DriverResult:
    """Run the scenario with ROS nodes in this process and return the final beliefs.

    The nodes live in ``namespace`` (a ``-r __ns:=`` among ``args`` moves them all).  The run ends
    when every agent has made ``steps`` steps, on a stall, or when :data:`..conventions.stop.STOP` is set (the
    executable's SIGINT / SIGTERM; ``interrupted`` in the result).

    ``recorder_factory(context, scenario)`` may return a node that records the run
    (it is spun by the same executor and closed at the end); when the factory's ``use_tap``
    is true it is called as ``recorder_factory(context, scenario, tap)`` with the
    :class:`~..recording.tap.PublisherTap` of every publisher of the world and the agents; each of ``extra_nodes``
    is called as ``f(context, scenario, ticker)`` and its node spun alongside (tests use
    it for fault injection).  ``sensors``: the world publishes its measurements as the standard
    messages of the agents' sensor inputs, on its clock at its ``rate``, and the agents take them
    (``output: sensors``, ``input: sensors``: docs/sensors.md); ``world_parameters`` go to the world node.
    """
    options = dict(options or {})
    try:  # before any node: one clear error (the agents would each raise it)
        check_supported(ALGORITHMS[algorithm], scenario)
    except ValueError as exc:
        raise ConfigurationError(f"parameter algorithm: {exc}") from None
    context = driver_loop.new_context(args)
    history: list[list[InfoGaussian]] | None = [[] for _ in range(scenario.n)] if collect_history else None
    nodes: list[Any] = []
    loop = DriverLoop()
    interrupted = False
    try:
        created = time.monotonic()
        ticker = Ticker()  # one ROS timer for every node's periodic work (see network/ticker.py)
        # the recording takes what the nodes publish from their publishers (recording/tap.py), not over DDS
        tap = PublisherTap() if getattr(recorder_factory, "use_tap", False) else None
        world_params = {
            # with sensors the world's readings go on until the agents have made their steps (several a step)
            "seed": seed, "steps": 0 if sensors else steps, "mode": mode, "output": "sensors" if sensors else "world",
            # every node exists before spinning starts: no need to hold step 0 back
            "start_timeout": 0.0, "exit_when_done": False, **(world_parameters or {})}
        world = WorldNode(scenario=scenario, namespace=namespace, context=context, ticker=ticker, tap=tap,
                          parameter_overrides=as_parameters(world_params))
        nodes.append(world)
        params = {"steps": steps, "mode": mode, "algorithm": algorithm, "input": "sensors" if sensors else "world",
                  "exit_when_done": False, "timeout": driver_timeout(scenario.n),
                  **(DRIVER_SENSOR_WINDOWS if sensors else {}), **(agent_parameters or {})}
        if mode == "sync" and "rate" not in params:  # the watchdog's rate: every node is local, and the
            params["rate"] = DRIVER_WATCHDOG_RATE  # timeout long (network.modes.watchdog_period)
        if "damping" in options:
            params["damping"] = float(options["damping"])
        if "cbp_alpha" in options:
            params["cbp_alpha"] = float(options["cbp_alpha"])

        def on_step(node: AgentNode) -> None:  # every new estimate (the reading of the configured options)
            history[node.agent_id].append(node.estimate())  # type: ignore[index]

        agents: list[AgentNode] = []
        for i in range(scenario.n):
            stop.poll()  # creating hundreds of nodes takes seconds: a signal meanwhile stops the start-up
            overrides = as_parameters({"agent_id": i, **params})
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
        ended = time.monotonic()
    except KeyboardInterrupt:
        interrupted = True
        ended = time.monotonic()
        agents = locals().get("agents", [])
    finally:
        if progress and sys.stderr.isatty():
            sys.stderr.write("\n")
        loop.close(context, nodes)
    startup = loop.startup
    done_steps = min((a.state.step for a in agents), default=0)
    rate = driver_loop.steps_per_second([] if interrupted else agents, done_steps, ended)  # interrupted: no rate
    final = [a.estimate() for a in agents]
    sent = [a.alg.estimate(a.ctx, a.sent_state) for a in agents]
    own = [a.own_estimate() for a in agents]
    return DriverResult(
        scenario=scenario, algorithm=algorithm, steps=done_steps, seed=seed, mode=mode, final=final, sent=sent,
        own_means=np.array([o[0] for o in own]) if own else np.zeros((0, 2)),
        own_covs=np.array([o[1] for o in own]) if own else np.zeros((0, 2, 2)),
        steps_per_second=rate, startup_seconds=startup,
        bytes_per_agent_step=float(np.mean([a.bytes_sent / max(a.steps_sent, 1) for a in agents])) if agents else 0.0,
        rejected=sum(sum(a.rejected.values()) for a in agents),
        timeouts=sum(a.counters["timeouts"] for a in agents),
        history=history, status=[a.status_values() for a in agents], interrupted=interrupted, sensors=sensors,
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
    """The summary's row.  With sensors the agents' readings are the world's ticks in their own windows, not
    the batch simulator's steps of the seed: the gap to central and the MAP error are left out ("-"; a
    recording's report, or ``report.sensor_steps.recorded_steps``, gives the batch run of the same readings)."""
    sc = res.scenario
    c_mu = None if res.sensors else mean(batch_simulate(sc, "centralized", res.steps, res.seed, record="none").final[0])
    # the consensus gap of the marginals last exchanged (what a recording of the wire shows; with the
    # pooled reading the estimates are the pooled Gaussians, one phase later)
    cg = core_metrics.consensus_gap_of(res.sent or res.final, sc.edges)[0]
    map_error = None
    # the best achievable with these measurements (for relative positions: the central column)
    if not sc.linear and not res.sensors:
        from ...core.map_estimate import batch_map
        from ...core.measurements import generate

        est = batch_map(sc, generate(sc, res.seed, res.steps))
        map_error = float(np.linalg.norm(est.positions - sc.positions, axis=1).mean())
    return {
        "algorithm": res.algorithm,
        "steps": res.steps,
        "final_error": float(np.linalg.norm(res.own_means - sc.positions, axis=1).mean()),
        "gap": None if c_mu is None else float(np.linalg.norm(res.own_means - c_mu, axis=1).mean()),
        "map_error": map_error,
        "consensus_gap": cg,
        "bytes": res.bytes_per_agent_step,
        "rate": res.steps_per_second,
        "rejected": res.rejected,
        "timeouts": res.timeouts,
    }


def sensor_summary(res: DriverResult) -> str:
    """What the agents did with their readings (``simulate --sensors``)."""
    total = {k: sum(int(s.get(k, 0)) for s in res.status) for k in ("readings", "readings_applied",
                                                                      "readings_withheld")}
    return (f"readings: {total['readings']} taken, {total['readings_applied']} applied, "
            f"{total['readings_withheld']} withheld (every agent together)")


def main_localization(ns: Any, ros_args: list[str]) -> int:
    """``simulate`` without ``--mapping`` (called by :func:`..simulate.main` with its parsed arguments)."""
    stopper = stop.STOP
    try:
        topics.check_namespace(ns.namespace)
        if ns.scenario:
            ns.scenario = str(resolve(ns.scenario))
        scenario = cli.scenario_from_args(ns)
        check_prior_resolvable(scenario, ns.mode)
    except (ScenarioError, ScenarioNotFound, ValueError) as exc:
        print(f"error: {exc}", file=sys.stderr)
        return 2
    from ..recording.driver_recording import recording_for

    recorder_factory, error = recording_for(ns.record, ns.namespace)
    if error is not None:
        print(f"error: {error}", file=sys.stderr)
        return 2
    agent_params: dict[str, Any] = {}
    if ns.rate is not None:
        agent_params["rate"] = ns.rate
    if ns.timeout is not None:
        agent_params["timeout"] = ns.timeout
    for name in ("window", "latency"):
        if getattr(ns, name, None) is not None:
            agent_params[name] = getattr(ns, name)
    options = f", {scenario.pooling.label()}" if ns.algorithm in ("full", "marginal") else ""
    print(f"{scenario.name}: {scenario.n} agents, {len(scenario.edges)} edges, {ns.algorithm}{options}, {ns.mode}, "
          f"{ns.steps} steps, seed {ns.seed}"
          + (", on sensor messages" if ns.sensors else ""), flush=True)
    try:
        res = run_simulation(
            scenario, ns.algorithm, ns.steps, ns.seed, mode=ns.mode, namespace=ns.namespace,
            options=cli.algorithm_options(ns), agent_parameters=agent_params, progress=not ns.no_progress,
            stall_timeout=ns.stall_timeout, recorder_factory=recorder_factory, args=["dmsmd_simulate", *ros_args],
            sensors=ns.sensors,
        )
    except (ConfigurationError, ValueError, InvalidParameterValueException) as exc:  # (--window, --latency)
        print(f"error: {exc}", file=sys.stderr)
        return 2
    except Stalled as exc:
        print(f"error: the run stalled: {exc}", file=sys.stderr)
        return 1
    if len(res.final) == scenario.n:  # a stop while the nodes were being made leaves no network to summarize
        row = summary_row(res)
        print(cli.format_table([row], COLUMNS))
        print(f"start-up {res.startup_seconds:.2f} s")
        if res.sensors:
            print(sensor_summary(res))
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
