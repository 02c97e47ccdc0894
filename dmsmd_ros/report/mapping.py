"""The report of a mapping recording (``simulate --mapping ... --record``, or the ``recorder`` of mappers):
every robot's map over time and at the end beside the true floor plan (a recorded log, which has none: beside
the held-out points of every robot), each final map with the true walls (where there is a floor plan) and the robot's
recorded path on it, and L1 curves — from the file alone.  The maps are coloured by P(occupied) (white free, black
occupied, light blue unknown; a colour key under them), and placed on the robot's step (:func:`step_of`).

A recording is a mapping one when its ``dmsmd`` metadata says ``kind: mapping`` (or it holds
``<ns>/robot_<i>/map`` topics).  Read without ROS: the OccupancyGrids with
:func:`occupancy_grid` (a CDR reader of ``nav_msgs/OccupancyGrid``), the verification points with
:func:`dmsmd_ros.ros.interfaces.map_wire.decode_verification`.

**L1 of a map** at time t: the mean ``|y - p|`` over the robot's verification points (recorded by the
world), with ``p`` the value of the cell under each point divided by 100, and 0.5 in unknown cells
(-1) and off the grid — what a user of the published map sees, quantized to the grid; the model's own
L1 (``simulate``'s table) uses the prediction at the points themselves.
"""

from __future__ import annotations

import json
import re
from collections import defaultdict
from dataclasses import dataclass, field
from pathlib import Path

import numpy as np

from ..core.scenario import ScenarioError
from ..mapping.lidar import LabelledPoints
from ..mapping.scenario import MappingScenario, mapping_scenario_from_yaml
from ..ros.interfaces import cdr_read, map_wire, topics
from ..ros.interfaces.cdr_read import CdrReadError, Reader
from ..ros.interfaces.wire import WireError
from .losses import sequence_gaps
from .recording import _AGENT_TOPIC, ReportError, _describe_stop, bag_file, says_kind

_ROBOT_TOPIC = re.compile(r"^(/.+)/robot_\d+/(?:map|scan|pose|status|verification|to_\d+)$")


@dataclass(frozen=True)
class Grid:
    log_ns: int
    resolution: float
    origin: tuple[float, float]
    values: np.ndarray  # (height, width) int8


def occupancy_grid(buf: bytes) -> Grid:
    """``nav_msgs/OccupancyGrid`` from CDR bytes (header, info, data)."""
    r = Reader(buf)
    r.stamp()
    r.string()
    r.stamp()  # map_load_time
    r.align(4)
    r._need(12)
    resolution, width, height = np.frombuffer(buf, dtype="<f4", count=1, offset=r.pos)[0], *np.frombuffer(
        buf, dtype="<u4", count=2, offset=r.pos + 4)
    r.pos += 12
    pose = r.f64(7)
    n = r.count(1)
    if n != int(width) * int(height):
        raise CdrReadError(f"grid of {width} x {height} cells with {n} values")
    r._need(n)
    values = np.frombuffer(buf, dtype=np.int8, count=n, offset=r.pos).reshape(int(height), int(width)).copy()
    return Grid(0, float(resolution), (float(pose[0]), float(pose[1])), values)


@dataclass
class MapRecording:
    path: Path
    complete: bool = False
    problem: str = ""
    namespace: str = ""
    info: dict[str, str] = field(default_factory=dict)
    scenario: MappingScenario | None = None
    scenario_problem: str = ""
    messages: int = 0
    counts: dict[str, int] = field(default_factory=lambda: defaultdict(int))
    maps: dict[int, list[Grid]] = field(default_factory=lambda: defaultdict(list))
    verification: dict[int, LabelledPoints] = field(default_factory=dict)
    floor: Grid | None = None
    status: dict[int, dict[str, str]] = field(default_factory=dict)
    steps_seen: dict[int, list[tuple[int, int]]] = field(default_factory=lambda: defaultdict(list))  # (log ns, step)
    finished: dict[int, tuple[int, int, int]] = field(default_factory=dict)  # first finished status: ns, step, maps
    marginal_bytes: dict[int, int] = field(default_factory=lambda: defaultdict(int))  # sender -> bytes
    marginal_steps: dict[int, set[int]] = field(default_factory=lambda: defaultdict(set))  # sender -> steps sent
    received: dict[tuple[int, int], set[int]] = field(default_factory=lambda: defaultdict(set))  # topic -> steps
    paths: dict[int, list[tuple[float, float]]] = field(default_factory=lambda: defaultdict(list))  # recorded poses
    undecodable: int = 0


def is_mapping(path: Path) -> bool:
    """Whether the recording's ``dmsmd`` metadata say mapping (``kind``), or, where they do not say
    (a recorder started without a scenario), its first dmsmd topics are the robots'; False on any doubt."""
    return says_kind(path, "mapping", _ROBOT_TOPIC, _AGENT_TOPIC)


def read_mapping(path: Path) -> MapRecording:
    from mcap.records import Attachment, Channel, Footer, Message, Metadata
    from mcap.stream_reader import StreamReader

    f = bag_file(path)
    rec = MapRecording(f)
    channels: dict[int, tuple[str, topics.TopicRole | None]] = {}
    attachments: dict[str, bytes] = {}
    try:
        stream = open(f, "rb")
    except OSError as exc:
        raise ReportError(f"cannot read {f}: {exc.strerror}") from None
    with stream:
        try:
            for r in StreamReader(stream, validate_crcs=True).records:
                if isinstance(r, Message):
                    ch = channels.get(r.channel_id)
                    if ch is not None and ch[1] is not None:
                        _message(rec, ch[1], r.log_time, r.data)
                elif isinstance(r, Channel):
                    if not rec.namespace:
                        m = _ROBOT_TOPIC.match(r.topic)
                        rec.namespace = m.group(1) if m else rec.namespace
                    channels[r.id] = (r.topic, topics.parse(rec.namespace, r.topic) if rec.namespace else None)
                elif isinstance(r, Attachment):
                    attachments[r.name] = r.data
                elif isinstance(r, Metadata) and r.name == "dmsmd":
                    rec.info = dict(r.metadata)
                    rec.namespace = rec.info.get("namespace", rec.namespace)
                elif isinstance(r, Footer):
                    rec.complete = True
        except Exception as exc:  # untrusted bytes: any failure ends the scan, with a reason
            rec.problem = _describe_stop(exc)
    if "scenario.yaml" in attachments:
        try:
            rec.scenario = mapping_scenario_from_yaml(attachments["scenario.yaml"], "the stored scenario.yaml")
        except (ScenarioError, TypeError, AttributeError) as exc:
            rec.scenario_problem = f"the stored scenario is invalid: {exc}"
    else:
        rec.scenario_problem = "no scenario stored in the recording"
    if not rec.maps:
        raise ReportError(f"{f}: no robot maps (<ns>/robot_<i>/map) readable"
                          + (f" ({rec.problem})" if rec.problem else ""))
    return rec


def _message(rec: MapRecording, role: topics.TopicRole, log_ns: int, data: bytes) -> None:
    rec.messages += 1
    rec.counts[role.role] += 1
    try:
        if role.role == "map":
            g = occupancy_grid(data)
            rec.maps[role.agent].append(Grid(log_ns, g.resolution, g.origin, g.values))  # type: ignore[index]
        elif role.role == "floor_plan":
            rec.floor = occupancy_grid(data)
        elif role.role == "verification":
            robot, pts = map_wire.decode_verification(data)
            rec.verification[robot] = pts
        elif role.role == "robot_status":
            _, st = cdr_read.diagnostic_array(data)
            if st:
                values = dict(st[0].values)
                rec.status[role.agent] = values  # type: ignore[index]
                step = values.get("step", "")
                if step.lstrip("-").isdigit():
                    rec.steps_seen[role.agent].append((log_ns, int(step)))  # type: ignore[index]
                    maps = values.get("maps_published", "")
                    if values.get("finished") == "True" and maps.isdigit() and role.agent not in rec.finished:
                        rec.finished[role.agent] = (log_ns, int(step), int(maps))  # type: ignore[index]
        elif role.role == "pose":
            _, position, _ = cdr_read.pose_stamped(data)
            if np.all(np.isfinite(position[:2])):
                rec.paths[role.agent].append((float(position[0]), float(position[1])))  # type: ignore[index]
        elif role.role == "map_marginal":
            rec.marginal_bytes[role.agent] += len(data)  # type: ignore[index]
            step = map_wire.marginal_step(data)
            rec.marginal_steps[role.agent].add(step)  # type: ignore[index]
            rec.received[(role.agent, role.receiver)].add(step)  # type: ignore[index]
    except (CdrReadError, WireError, ValueError):
        rec.undecodable += 1


def map_l1(grid: Grid, points: LabelledPoints) -> float:
    """L1 of a map at the verification points (module docstring)."""
    v = grid.values
    ix = np.floor((points.xy[:, 0] - grid.origin[0]) / grid.resolution).astype(np.int64)
    iy = np.floor((points.xy[:, 1] - grid.origin[1]) / grid.resolution).astype(np.int64)
    inside = (ix >= 0) & (iy >= 0) & (ix < v.shape[1]) & (iy < v.shape[0])
    p = np.full(len(points), 0.5)
    cell = v[iy[inside], ix[inside]].astype(float)
    p[inside] = np.where(cell < 0, 0.5, cell / 100.0)
    return float(np.mean(np.abs(points.label - p))) if len(points) else float("nan")


def step_of(rec: MapRecording, robot: int, log_ns: int) -> float:
    """The robot's step when a map was recorded: interpolated in time between its statuses (published
    every ``status_every`` steps), 0 before the first, the last status's step after it; NaN for a robot
    with no status recorded.  The final map, which a mapper publishes after its last step and just before
    the status that says finished, is at that status's step (when the recording holds every map the
    status counts, so that the last one before it is that final map)."""
    seen = sorted(rec.steps_seen.get(robot, []))
    if not seen:
        return float("nan")
    done = rec.finished.get(robot)
    if done is not None and log_ns <= done[0]:
        before = [g.log_ns for g in rec.maps.get(robot, ()) if g.log_ns <= done[0]]
        if before and len(before) == done[2] and before[-1] == log_ns:
            return float(done[1])
    ts = np.array([t for t, _ in seen], dtype=float)
    ks = np.array([k for _, k in seen], dtype=float)
    if log_ns < ts[0]:
        return 0.0
    return float(np.interp(float(log_ns), ts, ks))


def _plt():
    import matplotlib

    matplotlib.use("Agg", force=True)
    import matplotlib.pyplot as plt

    return plt


UNKNOWN = "#cfe3f7"  # the benchmark's maps use the same light blue for unknown cells
WALLS = "tab:red"  # the true walls over a robot's map
PATH = "tab:green"  # the robot's recorded path over its map
KEY_INCHES = 0.95  # the colour key's strip under the maps


def _path(ax, rec: MapRecording, robot: int) -> None:
    """The robot's recorded poses over its map (in the map frame, as the grid is drawn)."""
    xy = np.asarray(rec.paths.get(robot, ()), dtype=float).reshape(-1, 2)
    if len(xy):
        ax.plot(xy[:, 0], xy[:, 1], ls="", marker=".", ms=1.5, color=PATH, alpha=0.8)  # laps: no line back


def _show_points(ax, points: LabelledPoints, title: str) -> None:
    """Labelled points (a recorded log's held-out scans: what the data show, with no floor plan to compare)."""
    free, hit = points.label == 0, points.label == 1
    ax.set_facecolor(UNKNOWN)  # no point there: nothing known, as an unknown cell
    ax.scatter(points.xy[free, 0], points.xy[free, 1], s=0.5, color="white", linewidths=0)
    ax.scatter(points.xy[hit, 0], points.xy[hit, 1], s=0.5, color="black", linewidths=0)
    ax.set_aspect("equal")
    ax.set_title(title, fontsize=8)
    ax.set_xticks([])
    ax.set_yticks([])


def _show(ax, grid: Grid, title: str) -> None:
    v = grid.values.astype(float)
    img = np.ma.masked_where(v < 0, v / 100.0)  # P(occupied): free white, occupied black; unknown: UNKNOWN
    ax.imshow(img, origin="lower", cmap=_cmap(), vmin=0, vmax=1, interpolation="nearest", extent=_extent(grid))
    ax.set_title(title, fontsize=8)
    ax.set_xticks([])
    ax.set_yticks([])


def _extent(grid: Grid) -> tuple[float, float, float, float]:
    h, w = grid.values.shape
    x0, y0 = grid.origin
    return x0, x0 + w * grid.resolution, y0, y0 + h * grid.resolution


def _cmap():
    plt = _plt()
    return plt.cm.gray_r.with_extremes(bad=UNKNOWN)


def _key(fig, plt, unknown_mass: float | None) -> None:
    """The colour key under the maps: P(occupied) from white (free) to black (occupied), and unknown."""
    from matplotlib.patches import Patch

    h = fig.get_figheight()  # the key takes the bottom KEY_INCHES of the figure
    cax = fig.add_axes((0.30, 0.42 / h, 0.25, 0.11 / h))
    bar = fig.colorbar(plt.cm.ScalarMappable(cmap=_cmap(), norm=plt.Normalize(0, 1)), cax=cax,
                       orientation="horizontal", ticks=[0, 0.5, 1])
    bar.ax.set_xticklabels(["0 free", "0.5", "1 occupied"], fontsize=7)
    bar.ax.set_title("P(occupied)", fontsize=7)
    why = f" (held kernel mass < {unknown_mass:g})" if unknown_mass is not None else ""
    fig.legend(handles=[Patch(facecolor=UNKNOWN, edgecolor="0.5", label=f"unknown{why}")],
               loc="lower left", bbox_to_anchor=(0.60, 0.36 / h), fontsize=7, frameon=False)


def _walls_over(ax, floor: Grid | None) -> None:
    """The true walls, thin and red, over a robot's map (to compare it with the floor plan); none for a
    recorded log, which has no floor plan."""
    if floor is None:
        return
    from matplotlib.colors import ListedColormap

    ax.imshow(np.ma.masked_where(floor.values < 50, np.ones(floor.values.shape)), origin="lower",
              cmap=ListedColormap([WALLS]), alpha=0.45, interpolation="nearest", extent=_extent(floor))


def _step_label(rec: MapRecording, robot: int, g: Grid) -> str:
    k = step_of(rec, robot, g.log_ns)
    return f"step {k:.0f}" if np.isfinite(k) else "step ?"


def figures(rec: MapRecording, out: Path, title: str) -> list[Path]:
    plt = _plt()
    robots = sorted(rec.maps)
    unknown_mass = rec.scenario.estimation.unknown_mass if rec.scenario is not None else None
    written = []
    # at the end, beside the truth (a recorded log has none: beside the held-out points of every robot)
    held_out = (LabelledPoints.concatenate([rec.verification[r] for r in sorted(rec.verification)])
                if rec.floor is None and rec.verification else None)
    cols = len(robots) + (rec.floor is not None or held_out is not None)
    per_row = cols if cols <= 5 else 4
    rows = -(-cols // per_row)
    fig, axes = plt.subplots(rows, per_row, figsize=(3.2 * per_row, 2.9 * rows + KEY_INCHES), squeeze=False)
    panels = axes.ravel()
    k = 0
    if rec.floor is not None:
        _show(panels[0], rec.floor, "true floor plan")
        k = 1
    elif held_out is not None:
        _show_points(panels[0], held_out, "held-out scans (every robot)")
        k = 1
    for r in robots:
        g = rec.maps[r][-1]
        _show(panels[k], g, f"robot {r}, {_step_label(rec, r, g)}")
        _walls_over(panels[k], rec.floor)
        _path(panels[k], rec, r)
        k += 1
    if k > len(robots):  # every panel over the same area of the map frame
        x0, x1, y0, y1 = _extent(rec.maps[robots[0]][-1])
        for ax in panels[:k]:
            ax.set_xlim(x0, x1)
            ax.set_ylim(y0, y1)
    for ax in panels[k:]:
        ax.axis("off")
    drawn = (["red: the true walls"] if rec.floor is not None else []) + (
        ["green: the robot's path"] if any(rec.paths.get(r) for r in robots) else [])
    fig.suptitle(f"{title}: final maps" + (f" ({'; '.join(drawn)})" if drawn else ""), fontsize=10)
    fig.tight_layout(rect=(0, KEY_INCHES / fig.get_figheight(), 1, 1), h_pad=1.5)
    _key(fig, plt, unknown_mass)
    written.append(_save(plt, fig, out / "maps_final.png"))
    # over time: up to 5 snapshots per robot
    snaps = 5
    fig, axes = plt.subplots(len(robots), snaps, figsize=(2.6 * snaps, 2.5 * len(robots) + KEY_INCHES),
                             squeeze=False)
    for row, r in enumerate(robots):
        seq = rec.maps[r]
        pick = np.unique(np.linspace(0, len(seq) - 1, snaps).round().astype(int))
        for c in range(snaps):
            ax = axes[row, c]
            if c < len(pick):
                g = seq[pick[c]]
                _show(ax, g, f"robot {r}, {_step_label(rec, r, g)}")
            else:
                ax.axis("off")
    fig.suptitle(f"{title}: maps over time", fontsize=10)
    fig.tight_layout(rect=(0, KEY_INCHES / fig.get_figheight(), 1, 1))
    _key(fig, plt, unknown_mass)
    written.append(_save(plt, fig, out / "maps_over_time.png"))
    # L1 curves
    if rec.verification:
        fig, ax = plt.subplots(figsize=(6, 3.5))
        for r in robots:
            if r in rec.verification:
                seq = rec.maps[r]
                ax.plot([step_of(rec, r, g.log_ns) for g in seq], [map_l1(g, rec.verification[r]) for g in seq],
                        label=f"robot {r}")
        ax.set_xlabel("step (the robot's, from its status)")
        ax.set_ylabel("L1 of the map at the verification points")
        ax.set_title(title, fontsize=10)
        ax.grid(True, alpha=0.3)
        ax.legend(fontsize=7)
        fig.tight_layout()
        written.append(_save(plt, fig, out / "map_l1.png"))
    return written


def _save(plt, fig, path: Path) -> Path:
    fig.savefig(path, dpi=110)
    plt.close(fig)
    return path


def summary_values(rec: MapRecording) -> dict[str, object]:
    robots = sorted(rec.maps)
    final_l1 = {r: map_l1(rec.maps[r][-1], rec.verification[r]) for r in robots if r in rec.verification}
    steps = {r: int(rec.status[r].get("step", -1)) for r in rec.status}
    last = max(steps.values(), default=0)
    sc = rec.scenario
    lost = sequence_gaps(rec.received, dict(enumerate(sc.layout.neighbors)) if sc is not None else None)
    return {
        "file": str(rec.path), "complete": rec.complete, "problem": rec.problem, "kind": "mapping",
        "scenario": rec.scenario.name if rec.scenario is not None else None, "scenario_problem": rec.scenario_problem,
        "robots": len(robots), "namespace": rec.namespace, "messages": rec.messages,
        "messages_by_role": dict(sorted(rec.counts.items())), "maps_per_robot": {r: len(rec.maps[r]) for r in robots},
        "final_map_l1": final_l1, "mean_final_map_l1": float(np.mean(list(final_l1.values()))) if final_l1 else None,
        "last_step": last,
        # the bytes of one step's marginals (dmsmd_ros/core/wire_size.py), over the steps recorded
        "bytes_per_robot_step": {r: rec.marginal_bytes[r] / max(len(rec.marginal_steps[r]), 1) for r in robots},
        "undecodable_messages": rec.undecodable,
        "missing_marginals": lost.summary(), "missing_marginals_line": lost.line("marginals"),
    }


def write(rec: MapRecording, out: Path) -> list[Path]:
    title = rec.scenario.name if rec.scenario is not None else rec.namespace
    figs = figures(rec, out, title)
    v = summary_values(rec)
    state = "complete" if rec.complete else "incomplete: " + (rec.problem or "no footer")
    lines = [f"# dmsmd mapping report: {rec.path.name}", "", "| | |", "|---|---|",
             f"| file | `{rec.path}` ({state}) |",
             f"| scenario | {v['scenario'] or '—'} ({v['robots']} robots) |",
             f"| steps (last status) | {v['last_step']} |",
             f"| messages | {rec.messages} |",
             f"| mean L1 of the final maps | {v['mean_final_map_l1']} |",
             f"| marginals missed by the recorder | {v['missing_marginals_line']} |", "",
             "| robot | maps | final map L1 | bytes/step |", "|---|---|---|---|"]
    for r in sorted(rec.maps):
        l1 = v["final_map_l1"].get(r)  # type: ignore[union-attr]
        lines.append(f"| {r} | {len(rec.maps[r])} | {'—' if l1 is None else f'{l1:.4f}'} | "
                     f"{v['bytes_per_robot_step'][r]:.0f} |")  # type: ignore[index]
    lines += ["", "Figures:", ""] + [f"- ![{f.stem}]({f.name})" for f in figs]
    md = out / "summary.md"
    md.write_text("\n".join(lines) + "\n")
    js = out / "summary.json"
    js.write_text(json.dumps(v, indent=2, sort_keys=True, default=str) + "\n")
    return [*figs, md, js]
