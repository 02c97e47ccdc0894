"""``simulate --mapping FILE``: the mapping world (or a recorded log's player) and every mapper node in one process.

The driver of ``simulate --mapping`` (:mod:`..simulate`) for the mapping robots: one rclpy context, the
:class:`~.mapping_world_node.MappingWorldNode` (for a scenario with a ``source``, a recorded log: the
:class:`~dmsmd_ros.ros.player.player_node.PlayerNode`, in sync mode or, with ``--mode async``, timed at
``--play-rate``) and one :class:`~.mapper_node.MapperNode` per robot, spun by one executor from the main
thread, a progress bar, and a summary table — L1 of every robot's map on its verification points, bytes
per robot per step, steps/s — beside the same numbers of the batch simulator on the same stream
(:func:`dmsmd_ros.mapping.stream.streamed_data`).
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

from rclpy.parameter import Parameter

from ...core import cli
from ...core.diagonal import DiagGaussian
from ...mapping import algorithms as map_algorithms
from ...mapping import engine
from ...mapping.data import MappingData
from ...mapping.playback import RecordedMappingSource
from ...mapping.scenario import MappingScenario
from ...mapping.stream import streamed_data
from ..conventions import stop
from ..network import driver_loop
from ..network.driver_loop import DRIVER_WATCHDOG_RATE, DriverLoop, Stalled, as_parameters, driver_timeout
from ..network.ticker import Ticker
from ..player.player_node import PlayerNode
from ..recording.tap import PublisherTap
from .mapper_node import ALGORITHM, MapperNode
from .mapping_world_node import MappingWorldNode


@dataclass
class MapDriverResult:
    scenario: MappingScenario
    steps: int
    seed: int
    mode: str
    final: list[DiagGaussian]
    steps_per_second: float
    startup_seconds: float
    bytes_per_robot_step: list[float]
    rejected: int
    timeouts: int
    history: list[list[DiagGaussian]] | None = None  # history[i][t]: robot i's belief after step t
    status: list[dict[str, Any]] = field(default_factory=list)
    maps: list[np.ndarray] = field(default_factory=list)  # every robot's final OccupancyGrid values
    interrupted: bool = False


def run_mapping(
    scenario: MappingScenario,
    steps: int,
    seed: int | None = None,
    *,
    mode: str = "sync",
    namespace: str = "/dmsmd",
    mapper_parameters: dict[str, Any] | None = None,
    world_parameters: dict[str, Any] | None = None,
    collect_history: bool = False,
    progress: bool = False,
    stall_timeout: float = 30.0,
    recorder_factory: Any = None,
    args: list[str] | None = None,
    extra_nodes: list[Any] | None = None,
) -> MapDriverResult:
    """Run the mapping scenario with ROS nodes in this process; return the final beliefs (and, with
    ``collect_history``, every belief of every step).  ``recorder_factory`` and ``extra_nodes`` as in
    :func:`..localization.driver.run_simulation`."""
    seed = scenario.data.seed if seed is None else int(seed)
    n = scenario.n_robots
    context = driver_loop.new_context(args)
    history: list[list[DiagGaussian]] | None = [[] for _ in range(n)] if collect_history else None
    nodes: list[Any] = []
    loop = DriverLoop()
    interrupted = False
    mappers: list[MapperNode] = []
    try:
        created = time.monotonic()
        ticker = Ticker()
        tap = PublisherTap() if getattr(recorder_factory, "use_tap", False) else None
        extra = as_parameters(world_parameters or {})
        if scenario.recording is not None:  # a recorded log: the player serves its robots' scans
            world: Any = PlayerNode(source=RecordedMappingSource(scenario), namespace=namespace, context=context,
                                    ticker=ticker, tap=tap, parameter_overrides=[
                                        Parameter("mode", value="sync" if mode == "sync" else "timed"),
                                        Parameter("exit_when_done", value=False), *extra])
        else:
            world = MappingWorldNode(scenario=scenario, namespace=namespace, context=context, ticker=ticker, tap=tap,
                                     parameter_overrides=[Parameter("seed", value=seed), Parameter("mode", value=mode),
                                                          *extra])
        nodes.append(world)
        params = {"steps": steps, "mode": mode, "exit_when_done": False,
                  "timeout": driver_timeout(n), "map_rate": 0.0, **(mapper_parameters or {})}
        if mode == "sync" and "rate" not in params:  # the watchdog's rate: every node is local, the timeout
            params["rate"] = DRIVER_WATCHDOG_RATE  # long (network.modes.watchdog_period)
        ctxs = map_algorithms.contexts(scenario, ALGORITHM)

        def on_step(node: MapperNode) -> None:
            history[node.robot_id].append(node.estimate())  # type: ignore[index]

        for i in range(n):
            stop.poll()  # a signal while the nodes are made stops the start-up
            overrides = as_parameters({"robot_id": i, **params})
            m = MapperNode(node_name=f"mapper_{i}", namespace=namespace, scenario=scenario, context=context,
                           parameter_overrides=overrides,
                           on_step=on_step if collect_history else None, lightweight=True, ticker=ticker, tap=tap,
                           contexts=ctxs)
            if history is not None:
                history[i].append(m.estimate())
            mappers.append(m)
        nodes.extend(mappers)
        loop.run(context, scenario, nodes, mappers, namespace=namespace, driver_name="dmsmd_map_driver", steps=steps,
                 stall_timeout=stall_timeout, progress=progress, ticker=ticker, tap=tap,
                 recorder_factory=recorder_factory, extra_nodes=extra_nodes, created=created)
        ended = time.monotonic()
    except KeyboardInterrupt:
        interrupted = True
        ended = time.monotonic()
    finally:
        if progress:
            sys.stderr.write("\n")
        loop.close(context, nodes)
    startup = loop.startup
    done = min((m.state.step for m in mappers), default=0)
    rate = driver_loop.steps_per_second(mappers, done, ended)
    return MapDriverResult(
        scenario=scenario, steps=done, seed=seed, mode=mode, final=[m.estimate() for m in mappers],
        steps_per_second=rate, startup_seconds=startup,
        bytes_per_robot_step=[m.bytes_sent / max(m.steps_sent, 1) for m in mappers],
        rejected=sum(sum(m.rejected.values()) for m in mappers),
        timeouts=sum(m.counters["timeouts"] for m in mappers), history=history,
        status=[m.status_values() for m in mappers], interrupted=interrupted)


COLUMNS = [
    ("robot", "robot", "d"),
    ("l1", "L1", ".4f"),
    ("batch_l1", "batch L1", ".4f"),
    ("gap", "max |ROS - batch|", ".1e"),
    ("bytes", "bytes/step", ".0f"),
    ("rejected", "rejected", "d"),
    ("timeouts", "timeouts", "d"),
]


def summary_rows(res: MapDriverResult, data: MappingData | None = None) -> tuple[list[dict[str, Any]], float]:
    """One row per robot: L1 on its verification points (the ROS run's and the batch simulator's on the same
    stream and steps), the largest difference of the weights' means, bytes per step; and the batch's
    per-robot step functions' time per step (s)."""
    sc = res.scenario
    data = data if data is not None else streamed_data(sc, res.seed)
    ctxs = map_algorithms.contexts(sc, ALGORITHM)
    ev = engine.Evaluator(data, ctxs, ctxs[0].xi)
    ros = ev.final(res.final)["verification"]
    batch = engine.simulate(data, ALGORITHM, res.steps, path="robots", eval_every=max(res.steps, 1))
    ref = batch.final_scores["verification"]
    rows = []
    for i in range(sc.n_robots):
        st = res.status[i] if res.status else {}
        rows.append({"robot": i, "l1": ros[i]["l1"], "batch_l1": ref[i]["l1"],
                     "gap": float(np.max(np.abs(res.final[i].mean - batch.final[i].mean))),
                     "bytes": res.bytes_per_robot_step[i], "rejected": int(st.get("rejected_total", 0)),
                     "timeouts": int(st.get("timeouts", 0))})
    return rows, batch.step_seconds / max(res.steps, 1)


def main_mapping(ns: Any, ros_args: list[str]) -> int:
    """``simulate --mapping FILE`` (called by :func:`..simulate.main` with its parsed arguments)."""
    from ...core.scenario import ScenarioError
    from ...mapping.scenario import load_mapping_scenario

    try:
        sc = load_mapping_scenario(ns.mapping, ns.data_dir)
    except ScenarioError as exc:
        print(f"error: {exc}", file=sys.stderr)
        return 2
    steps = ns.steps if ns.steps_given else sc.default_steps()
    from ..recording.driver_recording import recording_for

    recorder_factory, error = recording_for(ns.record, ns.namespace)
    if error is not None:
        print(f"error: {error}", file=sys.stderr)
        return 2
    mapper_params: dict[str, Any] = {}
    world_params: dict[str, Any] = {}
    if ns.rate is not None:
        mapper_params["rate"] = ns.rate
    if ns.timeout is not None:
        mapper_params["timeout"] = ns.timeout
        if sc.recording is None:
            world_params["rate"] = ns.rate
    if sc.recording is not None and ns.play_rate is not None:
        world_params["rate"] = ns.play_rate
    if recorder_factory is not None:
        mapper_params["map_rate"] = ns.map_rate
    seed = sc.data.seed if ns.seed_given is False else ns.seed
    data = f"the log {sc.source.resolved}" if sc.source is not None else f"data seed {seed}"
    print(f"{sc.name}: {sc.n_robots} robots, {len(sc.layout.edges)} sharing edges, {ALGORITHM} DGVI, {ns.mode}, "
          f"{steps} steps of B = {sc.estimation.batch_size} points, {data}", flush=True)
    try:
        res = run_mapping(sc, steps, seed, mode=ns.mode, namespace=ns.namespace, mapper_parameters=mapper_params,
                          world_parameters=world_params, progress=not ns.no_progress, stall_timeout=ns.stall_timeout,
                          recorder_factory=recorder_factory, args=["dmsmd_simulate", *ros_args])
    except ValueError as exc:
        print(f"error: {exc}", file=sys.stderr)
        return 2
    except Stalled as exc:
        print(f"error: the run stalled: {exc}", file=sys.stderr)
        return 1
    rows, batch_step = summary_rows(res)
    if ns.mode != "sync":
        for r in rows:  # an async run is not the batch's computation
            r["gap"] = None
    print(cli.format_table(rows, COLUMNS))
    print(f"mean L1 {np.mean([r['l1'] for r in rows]):.4f} (batch {np.mean([r['batch_l1'] for r in rows]):.4f}); "
          f"{res.steps_per_second:.1f} steps/s (the batch's per-robot step functions: "
          f"{1.0 / batch_step if batch_step > 0 else float('nan'):.1f} steps/s); start-up {res.startup_seconds:.2f} s")
    if recorder_factory is not None:
        print(f"recording: {recorder_factory.summary()}")
        if recorder_factory.error:
            print(f"error: {recorder_factory.error}", file=sys.stderr)
    if res.interrupted:
        print(f"stopped after {res.steps} of {steps} steps", file=sys.stderr)
        return stop.EXIT_STOPPED
    if recorder_factory is not None and recorder_factory.error:
        return 1
    if not all(np.all(np.isfinite(g.mean)) for g in res.final):
        print("error: non-finite estimates", file=sys.stderr)
        return 1
    return 0
