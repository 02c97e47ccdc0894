"""The player of an MR.CLAM dataset and every robot's ``landmark_agent`` node in one process.

``python -m dmsmd_ros.ros.landmarks DIR`` (docs/mrclam.md, "With ROS"): one rclpy context, the
:class:`~..player.player_node.PlayerNode` (``--play sync``: as fast as the robots take the windows; ``--play
timed``: at the log's own timing times ``--rate``) and one
:class:`~.agent_node.LandmarkAgentNode` per robot, spun by one executor from the main thread
(:class:`~..network.driver_loop.DriverLoop`), optionally recorded to MCAP (``--record``: the recorder of
``simulate``, on the publishers' tap).  It ends with a table: every robot's landmark RMSE against the
Vicon truth, the same robot's in the batch simulator on the same problem
(:func:`dmsmd_ros.core.landmarks.run.run`), the largest difference of their landmark means and
covariances over every step, rejections and timeouts, and the wall time.
"""

from __future__ import annotations

import argparse
import os
import sys
import time
from dataclasses import dataclass, field
from typing import Any

import numpy as np

# keep DDS discovery on this host unless the user chose otherwise (docs/ros.md, "Several hosts")
os.environ.setdefault("ROS_AUTOMATIC_DISCOVERY_RANGE", "LOCALHOST")

from rclpy.parameter import Parameter

from ...datasets.mrclam_playback import MrclamSource
from ...datasets.mrclam_problem import LOSS_KINDS, LandmarkSetup, landmark_problem
from ..conventions import stop
from ..interfaces import topics
from ..network import driver_loop
from ..network.driver_loop import DRIVER_WATCHDOG_RATE, DriverLoop, Stalled, as_parameters, driver_timeout
from ..network.ticker import Ticker
from ..player.player_node import PlayerNode
from ..recording.tap import PublisherTap
from .agent_node import NODE_HOLDINGS, LandmarkAgentNode


@dataclass
class LandmarkDriverResult:
    setup: LandmarkSetup
    steps: int
    #: (n, L, 2), (n, L, 2, 2): every robot's final landmark means and covariances (NaN where not held)
    means: np.ndarray
    covs: np.ndarray
    wall_seconds: float
    startup_seconds: float
    rejected: int
    timeouts: int
    #: with ``collect_history``: (n, T+1, L, 2) and (n, T+1, L, 2, 2), as the batch trace (LandmarkRun.means)
    history_means: np.ndarray | None = None
    history_covs: np.ndarray | None = None
    status: list[dict[str, Any]] = field(default_factory=list)
    interrupted: bool = False
    stalled: str = ""  # why the run stopped early (no progress)


def _moments_into(node: LandmarkAgentNode, means: np.ndarray, covs: np.ndarray, row: int) -> None:
    ids, m, c = node.landmark_moments()
    means[node.robot_id, row, ids] = m
    covs[node.robot_id, row, ids] = c


def run_landmarks(setup: LandmarkSetup, *, play: str = "sync", rate: float = 1.0, steps: int = 0,
                  namespace: str = "/dmsmd", collect_history: bool = False, progress: bool = False,
                  stall_timeout: float = 60.0, recorder_factory: Any = None,
                  agent_parameters: dict[str, Any] | None = None, extra_nodes: list[Any] | None = None,
                  args: list[str] | None = None) -> LandmarkDriverResult:
    """Run the player and every robot's node in this process (module docstring); ``extra_nodes``:
    factories ``(context, None, ticker) -> node`` spun with them (tests: a hostile publisher)."""
    problem = setup.problem
    n, L = problem.n, problem.n_landmarks
    total = problem.steps if not steps else min(steps, problem.steps)
    context = driver_loop.new_context(args)
    rows = total + 1
    h_means = np.full((n, rows, L, 2), np.nan) if collect_history else None
    h_covs = np.full((n, rows, L, 2, 2), np.nan) if collect_history else None
    nodes: list[Any] = []
    robots: list[LandmarkAgentNode] = []
    loop = DriverLoop()
    interrupted = False
    stalled = ""
    started = time.monotonic()
    try:
        ticker = Ticker()
        tap = PublisherTap() if getattr(recorder_factory, "use_tap", False) else None
        player = PlayerNode(source=MrclamSource(setup), namespace=namespace, context=context, ticker=ticker, tap=tap,
                            lightweight=True, parameter_overrides=[
                                Parameter("mode", value="sync" if play == "sync" else "timed"),
                                Parameter("rate", value=float(rate)), Parameter("exit_when_done", value=False),
                                Parameter("publish_scan_points", value=False),
                                Parameter("start_timeout", value=driver_timeout(n))])
        nodes.append(player)
        params = {"steps": total, "exit_when_done": False, "timeout": driver_timeout(n),
                  "start_timeout": driver_timeout(n), "rate": DRIVER_WATCHDOG_RATE, "window": problem.windows.width,
                  **(agent_parameters or {})}

        def on_step(node: LandmarkAgentNode) -> None:
            _moments_into(node, h_means, h_covs, node.estimate_step)  # type: ignore[arg-type]

        for i in range(n):
            stop.poll()  # a signal while the nodes are made stops the start-up
            overrides = as_parameters({"robot_id": i, "dataset": str(setup.log.directory), **params})
            node = LandmarkAgentNode(node_name=f"landmark_agent_{i}", namespace=namespace, setup=setup,
                                     context=context, parameter_overrides=overrides, lightweight=True, ticker=ticker,
                                     tap=tap, on_step=on_step if collect_history else None)
            if collect_history and node.reading is not None:
                _moments_into(node, h_means, h_covs, 0)
            robots.append(node)
        nodes.extend(robots)
        loop.run(context, None, nodes, robots, namespace=namespace, driver_name="dmsmd_landmark_driver",
                 steps=total, stall_timeout=stall_timeout, progress=progress, ticker=ticker, tap=tap,
                 recorder_factory=recorder_factory, extra_nodes=extra_nodes, created=started)
    except KeyboardInterrupt:
        interrupted = True
    except Stalled as exc:
        stalled = str(exc)
    finally:
        ended = time.monotonic()
        if progress:
            sys.stderr.write("\n")
        loop.close(context, nodes)
    means = np.full((n, L, 2), np.nan)
    covs = np.full((n, L, 2, 2), np.nan)
    for r in robots:
        ids, m, c = r.landmark_moments()
        means[r.robot_id, ids], covs[r.robot_id, ids] = m, c
    return LandmarkDriverResult(
        setup=setup, steps=min((r.state.step for r in robots), default=0), means=means, covs=covs,
        wall_seconds=ended - started, startup_seconds=loop.startup,
        rejected=sum(sum(r.rejected.values()) for r in robots),
        timeouts=sum(r.counters["timeouts"] for r in robots), history_means=h_means, history_covs=h_covs,
        status=[r.status_values() for r in robots], interrupted=interrupted,
        stalled=stalled)


def rmse(means: np.ndarray, truth: np.ndarray) -> np.ndarray:
    """Per robot: the RMSE of the landmarks it holds against ``truth``."""
    e2 = np.sum((means - truth) ** 2, -1)
    held = ~np.isnan(e2)
    return np.sqrt(np.where(held, e2, 0).sum(-1) / np.maximum(held.sum(-1), 1))


# ---------------------------------------------------------------------------
# the command

def build_parser() -> argparse.ArgumentParser:
    p = argparse.ArgumentParser(prog="python -m dmsmd_ros.ros.landmarks",
                                description="The player of an MR.CLAM dataset and every robot's landmark_agent node "
                                            "in one process; compared with the batch simulator.")
    p.add_argument("dataset", help="the dataset directory (Barcodes.dat, Landmark_Groundtruth.dat, RobotN_*.dat)")
    p.add_argument("--loss", choices=LOSS_KINDS, default="gaussian", help="the likelihood's loss (default %(default)s)")
    p.add_argument("--window", type=float, default=1.0, help="seconds per step (default %(default)s)")
    p.add_argument("--graph", choices=("complete", "ring"), default="complete")
    p.add_argument("--holding", choices=NODE_HOLDINGS, default="observed")
    p.add_argument("--steps", type=int, default=0, help="stop after this many steps (default: every window)")
    p.add_argument("--play", choices=("sync", "timed"), default="sync",
                   help="sync: as fast as the robots take the windows; timed: the log's timing times --rate")
    p.add_argument("--rate", type=float, default=1.0, help="timed: play at this multiple of the log's timing")
    p.add_argument("--timeout", type=float, default=None, metavar="S",
                   help="seconds a robot waits for a neighbour's marginal before pooling without it (default: "
                        "the driver's, 2 s for 5 robots; a loaded machine pauses the whole process for longer)")
    p.add_argument("--namespace", default="/dmsmd", help="the nodes' namespace (default %(default)s; two runs on one "
                                                          "ROS_DOMAIN_ID need two namespaces)")
    p.add_argument("--record", default=None, metavar="FILE.mcap", help="record the run (then: report FILE.mcap)")
    p.add_argument("--no-batch", action="store_true", help="skip the batch simulator's run of the same problem")
    p.add_argument("--progress", action="store_true", help="a progress bar on stderr")
    return p


def main(argv: list[str] | None = None) -> int:
    from ...core.landmarks.run import run as run_batch
    from ...datasets.errors import DataFileError, report
    from ..recording.driver_recording import recording_for

    stop.install()
    ns = build_parser().parse_args(argv)
    if ns.steps < 0 or not (ns.rate > 0) or not (ns.window > 0) or not (ns.timeout is None or 0 < ns.timeout <= 3600):
        print("error: --steps must be >= 0, --rate and --window > 0, --timeout in (0, 3600]", file=sys.stderr)
        return 2
    if not os.path.isdir(ns.dataset):
        return report(DataFileError(ns.dataset, "no MR.CLAM dataset here: give the directory of Barcodes.dat, "
                                                "Landmark_Groundtruth.dat and RobotN_*.dat"))
    try:
        setup = landmark_problem(ns.dataset, window=ns.window, graph=ns.graph, holding=ns.holding, loss=ns.loss)
    except DataFileError as exc:
        return report(exc)
    try:
        topics.check_namespace(ns.namespace)
    except ValueError as exc:
        print(f"error: --namespace: {exc}", file=sys.stderr)
        return 2
    factory, error = recording_for(ns.record or None, ns.namespace, kind="landmarks", marker_rate=0.0)
    if error is not None:
        print(f"error: {error}", file=sys.stderr)
        return 2
    timeouts = {} if ns.timeout is None else {"timeout": ns.timeout}
    res = run_landmarks(setup, play=ns.play, rate=ns.rate, steps=ns.steps, collect_history=not ns.no_batch,
                        progress=ns.progress, recorder_factory=factory, agent_parameters=timeouts,
                        namespace=ns.namespace, stall_timeout=max(60.0, 2 * (ns.timeout or 0.0)))
    if res.stalled:
        print(f"error: the run stalled ({res.stalled})", file=sys.stderr)
        return 1
    truth = setup.truth
    problem = setup.problem
    print(f"{problem.name}: {problem.n} robots, {problem.n_landmarks} landmarks, {res.steps} of {problem.steps} "
          f"steps of {problem.windows.width:g} s ({ns.loss}, {ns.graph}, holding {ns.holding}), player {ns.play}"
          + (f" at {ns.rate:g}x" if ns.play == "timed" else ""))
    ros = rmse(res.means, truth)
    batch = None
    if not ns.no_batch and not res.interrupted:
        b = run_batch(problem, "marginal", record=True)  # its first rows are those of a shorter run
        rows = res.steps + 1
        bm, bc = b.means[:, :rows], b.covs[:, :rows]
        gap_m = float(np.nanmax(np.abs(res.history_means[:, :rows] - bm)))  # type: ignore[index]
        gap_c = float(np.nanmax(np.abs(res.history_covs[:, :rows] - bc)))  # type: ignore[index]
        batch = (rmse(bm[:, -1], truth), gap_m, gap_c)
    print("robot  landmarks  RMSE (m)" + ("  batch RMSE (m)" if batch else "") + "  rejected  timeouts")
    for i in range(problem.n):
        held = int(np.sum(~np.isnan(res.means[i, :, 0])))
        st = res.status[i] if i < len(res.status) else {}
        print(f"{i + 1:>5}  {held:>9}  {ros[i]:8.4f}" + (f"  {batch[0][i]:14.4f}" if batch else "")
              + f"  {st.get('rejected_total', 0):>8}  {st.get('timeouts', 0):>8}")
    if batch:
        print(f"largest |ROS - batch| over every step: means {batch[1]:.1e} m, covariances {batch[2]:.1e} m^2")
    rate = res.steps / max(res.wall_seconds - res.startup_seconds, 1e-9)
    print(f"wall time {res.wall_seconds:.1f} s (start-up {res.startup_seconds:.1f} s, {rate:.0f} steps/s)")
    if factory is not None:
        print(f"recorded: {factory.summary()}")
        if factory.error:
            print(f"error: the recording failed: {factory.error}", file=sys.stderr)
            return 1
    return stop.EXIT_STOPPED if res.interrupted else 0


__all__ = ["LandmarkDriverResult", "main", "rmse", "run_landmarks"]
