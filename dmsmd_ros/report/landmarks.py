"""The report of a landmark robots' recording (``python -m dmsmd_ros.ros.landmarks DIR --record FILE``).

Read from the file alone: the true landmarks (``world/landmark_truth``, latched by the player), every
robot's path (``robot_<i>/pose``, its Vicon pose at each window's end), every robot's landmark
estimates (``landmark_agent_<i>/landmarks``, msg_schemas/landmark_estimate.md: a message per step) and
its last status.  Written: ``landmarks.png`` — the truth, the paths, each robot's final estimate with
2-sigma ellipses, and every robot's landmark RMSE over the steps — and ``summary.md`` /
``summary.json`` (final RMSE and NEES per robot, steps, rejections).
"""

from __future__ import annotations

import json
import re
from collections import defaultdict
from dataclasses import dataclass, field
from pathlib import Path

import numpy as np

from ..ros.interfaces import cdr_read, landmark_wire
from ..ros.interfaces.cdr_read import CdrReadError
from ..ros.interfaces.wire import WireError
from .recording import ReportError, _describe_stop, bag_file, says_kind

_TOPIC = re.compile(r"^(/.+)/(?:robot_(\d+)/(pose|status)|landmark_agent_(\d+)/(landmarks)|world/(landmark_truth))$")
_LANDMARK_TOPIC = re.compile(r"^/.+/landmark_agent_\d+/")
#: topics of the other networks (an agent's, a mapper's): not a landmark recording
_OTHER_TOPIC = re.compile(r"^/.+/(?:agent_\d+/|robot_\d+/(?:map|scan|scan_points|verification|to_\d+)$)")
#: the marginal's ellipse in the figure (standard deviations)
SIGMA = 2.0


@dataclass
class LandmarkRecording:
    path: Path
    namespace: str = ""
    complete: bool = False
    problem: str = ""
    messages: int = 0
    undecodable: int = 0
    truth: np.ndarray | None = None
    paths: dict[int, list[np.ndarray]] = field(default_factory=lambda: defaultdict(list))
    #: robot -> [(step, ids, means, covs)] in the order recorded
    estimates: dict[int, list[tuple[int, np.ndarray, np.ndarray, np.ndarray]]] = field(
        default_factory=lambda: defaultdict(list))
    status: dict[int, dict[str, str]] = field(default_factory=dict)


def is_landmarks(path: Path) -> bool:
    """Whether the recording's ``dmsmd`` metadata say ``landmarks``, or (where they say nothing) its topics
    are a landmark robot's; False on any doubt."""
    return says_kind(path, "landmarks", _LANDMARK_TOPIC, _OTHER_TOPIC)


def read_landmarks(path: Path) -> LandmarkRecording:
    from mcap.records import Channel, Footer, Message
    from mcap.stream_reader import StreamReader

    f = bag_file(path)
    rec = LandmarkRecording(f)
    channels: dict[int, tuple[str, int]] = {}
    try:
        stream = open(f, "rb")
    except OSError as exc:
        raise ReportError(f"cannot read {f}: {exc.strerror}") from None
    with stream:
        try:
            for r in StreamReader(stream, validate_crcs=True).records:
                if isinstance(r, Message):
                    ch = channels.get(r.channel_id)
                    if ch is not None:
                        _message(rec, ch[0], ch[1], r.data)
                elif isinstance(r, Channel):
                    m = _TOPIC.match(r.topic)
                    if m:
                        rec.namespace = rec.namespace or m.group(1)
                        role = m.group(3) or m.group(5) or m.group(6)
                        channels[r.id] = (role, int(m.group(2) or m.group(4) or -1))
                elif isinstance(r, Footer):
                    rec.complete = True
        except Exception as exc:  # untrusted bytes: any failure ends the scan, with a reason
            rec.problem = _describe_stop(exc)
    if not rec.estimates:
        raise ReportError(f"{f}: no landmark estimates (<ns>/landmark_agent_<i>/landmarks) readable"
                          + (f" ({rec.problem})" if rec.problem else ""))
    return rec


def _message(rec: LandmarkRecording, role: str, robot: int, data: bytes) -> None:
    rec.messages += 1
    try:
        if role == "landmarks":
            _, step, ids, means, covs = landmark_wire.decode_landmark_estimate(data)
            rec.estimates[robot].append((step, ids, means, covs))
        elif role == "pose":
            _, xyz, _ = cdr_read.pose_stamped(data)
            rec.paths[robot].append(xyz[:2])
        elif role == "landmark_truth":
            rec.truth = cdr_read.pose_array(data)[1][:, :2]
        elif role == "status":
            _, st = cdr_read.diagnostic_array(data)
            if st:
                rec.status[robot] = st[0].values
    except (WireError, CdrReadError, ValueError, IndexError):
        rec.undecodable += 1


def _errors(rec: LandmarkRecording, robot: int) -> tuple[np.ndarray, np.ndarray, float, float]:
    """``(steps, rmse per step, final RMSE, final mean NEES)`` of one robot against the truth."""
    truth = rec.truth
    assert truth is not None
    steps, rmse = [], []
    for step, ids, means, _ in rec.estimates[robot]:
        steps.append(step)
        rmse.append(float(np.sqrt(np.mean(np.sum((means - truth[ids]) ** 2, -1)))) if len(ids) else np.nan)
    _, ids, means, covs = rec.estimates[robot][-1]
    err = means - truth[ids]
    nees = np.einsum("kx,kxy,ky->k", err, np.linalg.inv(covs), err) if len(ids) else np.zeros(0)
    return np.asarray(steps), np.asarray(rmse), rmse[-1], float(np.mean(nees)) if len(nees) else float("nan")


def ellipse_scale(rec: LandmarkRecording) -> float:
    """How much the figure enlarges the ellipses: the largest of 1, 2, 5, 10, 20, ... that keeps the median
    2-sigma ellipse within 3% of the map's extent (1 when they are that large already; the title says the
    factor)."""
    finals = [e[-1] for e in rec.estimates.values() if e and len(e[-1][1])]
    if not finals:
        return 1.0
    means = np.concatenate([m for _, _, m, _ in finals])
    axes = np.concatenate([np.sqrt(np.linalg.eigvalsh(c)[:, -1]) for _, _, _, c in finals])
    extent = float(np.max(np.ptp(means, axis=0))) if len(means) > 1 else 1.0
    size = SIGMA * float(np.median(axes))
    if not (size > 0 and extent > 0):
        return 1.0
    ratio = 0.03 * extent / size
    steps = [m * 10.0**k for k in range(8) for m in (1.0, 2.0, 5.0)]
    return max([1.0, *(f for f in steps if f <= ratio)])


def figure(rec: LandmarkRecording, out: Path) -> Path:
    from ..ros.recording.markers import ellipse
    from .mapping import _plt

    plt = _plt()
    fig, (ax, bx) = plt.subplots(1, 2, figsize=(13, 5.2), gridspec_kw={"width_ratios": [1.3, 1]})
    colours = plt.get_cmap("tab10")
    scale = ellipse_scale(rec)
    for robot in sorted(set(rec.paths) | set(rec.estimates)):
        c = colours(robot % 10)
        if rec.paths.get(robot):
            p = np.asarray(rec.paths[robot])
            ax.plot(p[:, 0], p[:, 1], "-", color=c, lw=0.6, alpha=0.45)
        if rec.estimates.get(robot):
            _, _, means, covs = rec.estimates[robot][-1]
            ax.plot(means[:, 0], means[:, 1], ".", color=c, ms=4, label=f"robot {robot + 1}")
            for m, cv in zip(means, covs, strict=True):
                e = ellipse(m, cv * scale**2, SIGMA)
                ax.plot(e[:, 0], e[:, 1], "-", color=c, lw=0.8)
    if rec.truth is not None:
        ax.plot(rec.truth[:, 0], rec.truth[:, 1], "kx", ms=7, label="landmark truth (Vicon)")
    ax.set_aspect("equal")
    ax.set_xlabel("x (m)")
    ax.set_ylabel("y (m)")
    ax.set_title(f"final estimates with {SIGMA:g}σ ellipses" + (f" (drawn {scale:g}× enlarged)" if scale > 1 else "")
                 + ", robot paths", fontsize=10)
    ax.legend(fontsize=7, loc="upper left", bbox_to_anchor=(1.01, 1.0))
    if rec.truth is not None:
        for robot in sorted(rec.estimates):
            steps, rmse, _, _ = _errors(rec, robot)
            bx.plot(steps, rmse, "-", color=colours(robot % 10), lw=1, label=f"robot {robot + 1}")
        bx.set_yscale("log")
    bx.set_xlabel("step")
    bx.set_ylabel("landmark RMSE (m)")
    bx.set_title("error over time (the landmarks each robot holds)")
    bx.grid(True, which="both", alpha=0.3)
    bx.legend(fontsize=7)
    fig.tight_layout()
    path = out / "landmarks.png"
    fig.savefig(path, dpi=110)
    plt.close(fig)
    return path


def summary_values(rec: LandmarkRecording) -> dict[str, object]:
    robots = sorted(rec.estimates)
    per: dict[int, dict[str, object]] = {}
    for r in robots:
        row: dict[str, object] = {"estimates": len(rec.estimates[r]), "last_step": rec.estimates[r][-1][0],
                                  "landmarks": len(rec.estimates[r][-1][1])}
        if rec.truth is not None:
            _, _, final, nees = _errors(rec, r)
            row.update(final_rmse=final, final_nees=nees)
        st = rec.status.get(r, {})
        row.update(rejected=int(st.get("rejected_total", 0)), timeouts=int(st.get("timeouts", 0)),
                   sightings=int(st.get("sightings", 0)))
        per[r] = row
    return {"file": str(rec.path), "complete": rec.complete, "problem": rec.problem, "kind": "landmarks",
            "namespace": rec.namespace, "messages": rec.messages, "undecodable_messages": rec.undecodable,
            "truth": rec.truth is not None, "robots": per}


def write(rec: LandmarkRecording, out: Path) -> list[Path]:
    fig = figure(rec, out)
    v = summary_values(rec)
    state = "complete" if rec.complete else "incomplete: " + (rec.problem or "no footer")
    lines = [f"# dmsmd landmark report: {rec.path.name}", "", f"`{rec.path}` ({state}), {rec.messages} messages"
             + ("" if rec.truth is not None else "; no landmark truth recorded"), "",
             "| robot | landmarks | last step | final RMSE (m) | mean NEES | sightings | rejected | timeouts |",
             "|---|---|---|---|---|---|---|---|"]
    for r, row in v["robots"].items():  # type: ignore[union-attr]
        rmse = f"{row['final_rmse']:.4f}" if "final_rmse" in row else "—"
        nees = f"{row['final_nees']:.2f}" if "final_nees" in row else "—"
        lines.append(f"| {r + 1} | {row['landmarks']} | {row['last_step']} | {rmse} | {nees} | {row['sightings']} | "
                     f"{row['rejected']} | {row['timeouts']} |")
    lines += ["", f"![landmarks]({fig.name})"]
    md = out / "summary.md"
    md.write_text("\n".join(lines) + "\n")
    js = out / "summary.json"
    js.write_text(json.dumps(v, indent=2, sort_keys=True, default=str) + "\n")
    return [fig, md, js]


__all__ = ["LandmarkRecording", "is_landmarks", "read_landmarks", "summary_values", "write"]
