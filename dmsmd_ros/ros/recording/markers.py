"""The ``<ns>/viz/markers`` MarkerArray: true positions, estimates and covariance ellipses (msg_schemas/markers.md).

Built by the recorder from the latest estimate of every agent and the ground truth, so a
recording (or a live run) is watchable in Foxglove's 3D panel or RViz (frame ``map``).
Marker namespaces and ids are fixed, so every array replaces the previous one in place:

* ``truth`` id 0 — ``CUBE_LIST`` of the true positions (blue squares, as in the paper's Fig. 1);
* ``label`` id i — ``TEXT_VIEW_FACING`` agent id above its true position;
* ``estimate`` id 0 — ``SPHERE_LIST`` of the agents' estimated own positions (orange);
* ``covariance`` id i — ``LINE_STRIP`` ellipse of agent i's position covariance at ``sigma``
  standard deviations (``ELLIPSE_POINTS`` segments, closed);
* ``error`` id 0 — ``LINE_LIST`` from each estimate to its true position.

:func:`build` describes the markers (pure numpy), :func:`encode` writes the CDR bytes of the
``visualization_msgs/MarkerArray`` directly (several times faster than building rclpy message
objects; a test decodes them with ``rclpy.serialization`` and compares every field with
:func:`to_message`, which builds the rclpy message of the same markers).
"""

from __future__ import annotations

import struct
from collections.abc import Mapping, Sequence
from dataclasses import dataclass

import numpy as np

FRAME = "map"
ELLIPSE_POINTS = 48
# visualization_msgs/Marker constants
LINE_STRIP, LINE_LIST, CUBE_LIST, SPHERE_LIST, TEXT_VIEW_FACING = 4, 5, 6, 7, 9
ADD = 0
TRUTH_RGBA = (0.12, 0.35, 0.85, 1.0)
ESTIMATE_RGBA = (0.95, 0.5, 0.1, 1.0)
ELLIPSE_RGBA = (0.95, 0.5, 0.1, 0.8)
ERROR_RGBA = (0.5, 0.5, 0.5, 0.6)
LABEL_RGBA = (0.1, 0.1, 0.1, 1.0)
NAMESPACES = ("truth", "label", "estimate", "covariance", "error")


@dataclass(frozen=True)
class MarkerSpec:
    """The fields of one Marker that the recorder sets (every other field is zero/empty)."""

    ns: str
    id: int
    type: int
    rgba: tuple[float, float, float, float]
    scale: tuple[float, float, float]
    position: tuple[float, float, float] = (0.0, 0.0, 0.0)
    points: np.ndarray | None = None  # (k, 3)
    text: str = ""


def ellipse(mean: np.ndarray, cov: np.ndarray, sigma: float = 2.0, points: int = ELLIPSE_POINTS) -> np.ndarray:
    """``(points + 1, 2)`` closed outline of ``{x : (x-m)^T C^-1 (x-m) = sigma^2}`` (first point repeated)."""
    c = np.asarray(cov, dtype=float)[:2, :2]
    w, v = np.linalg.eigh(0.5 * (c + c.T))
    w = np.clip(w, 0.0, None)
    a = np.linspace(0.0, 2.0 * np.pi, points + 1)
    a[-1] = 0.0
    circle = np.stack([np.cos(a), np.sin(a)], axis=1)
    return np.asarray(mean, dtype=float)[:2] + sigma * (circle * np.sqrt(w)) @ v.T


def marker_scale(truth: np.ndarray | None, estimates: Mapping[int, tuple[np.ndarray, np.ndarray]]) -> float:
    """A point size that suits the map: 2 % of its extent, at least 0.05."""
    pts = [np.asarray(p, dtype=float)[:2] for p in (truth if truth is not None else [])]
    pts += [np.asarray(m, dtype=float)[:2] for m, _ in estimates.values()]
    if not pts:
        return 0.2
    arr = np.asarray(pts)
    extent = float(np.max(arr.max(axis=0) - arr.min(axis=0)))
    return max(0.05, 0.02 * extent)


def _xyz(p: np.ndarray) -> np.ndarray:
    """Rows of 1-3 coordinates -> (k, 3) with z (and y) 0 where missing."""
    a = np.atleast_2d(np.asarray(p, dtype=float))
    out = np.zeros((len(a), 3))
    k = min(3, a.shape[1])
    out[:, :k] = a[:, :k]
    return out


def build(truth: np.ndarray | None, estimates: Mapping[int, tuple[np.ndarray, np.ndarray]],
          sigma: float = 2.0) -> list[MarkerSpec]:
    """The markers of one instant: ``estimates[i] = (mean (2,), covariance (2, 2))``."""
    size = marker_scale(truth, estimates)
    out: list[MarkerSpec] = []
    has_truth = truth is not None and len(truth) > 0
    if has_truth:
        t = _xyz(truth)  # type: ignore[arg-type]
        out.append(MarkerSpec("truth", 0, CUBE_LIST, TRUTH_RGBA, (1.5 * size,) * 3, points=t))
        for i, p in enumerate(t):
            out.append(MarkerSpec("label", i, TEXT_VIEW_FACING, LABEL_RGBA, (0.0, 0.0, 2.0 * size),
                                  position=(float(p[0]), float(p[1]) + 2.0 * size, 0.0), text=str(i)))
    agents = sorted(estimates)
    if agents:
        means = _xyz(np.array([np.asarray(estimates[i][0], dtype=float)[:2] for i in agents]))
        out.append(MarkerSpec("estimate", 0, SPHERE_LIST, ESTIMATE_RGBA, (size,) * 3, points=means))
        for k, i in enumerate(agents):
            cov = np.asarray(estimates[i][1], dtype=float)
            pts = _xyz(ellipse(means[k, :2], cov, sigma)) if np.all(np.isfinite(cov)) else np.zeros((0, 3))
            out.append(MarkerSpec("covariance", i, LINE_STRIP, ELLIPSE_RGBA, (0.25 * size, 0.0, 0.0), points=pts))
        if has_truth:
            t = _xyz(truth)  # type: ignore[arg-type]
            pairs = [np.stack([means[k], t[i]]) for k, i in enumerate(agents) if i < len(t)]
            pts = np.concatenate(pairs) if pairs else np.zeros((0, 3))
            out.append(MarkerSpec("error", 0, LINE_LIST, ERROR_RGBA, (0.15 * size, 0.0, 0.0), points=pts))
    return out


# ---------------------------------------------------------------------------
# CDR of visualization_msgs/MarkerArray (XCDR1 little-endian, as interfaces/cdr.py)

_ENCAPSULATION = b"\x00\x01\x00\x00"
_IDENTITY = struct.pack("<4d", 0.0, 0.0, 0.0, 1.0)


class _Out:
    __slots__ = ("buf",)

    def __init__(self) -> None:
        self.buf = bytearray(_ENCAPSULATION)

    def align(self, k: int) -> None:
        self.buf += b"\x00" * ((-(len(self.buf) - 4)) % k)

    def pack(self, align: int, fmt: str, *values) -> None:
        self.align(align)
        self.buf += struct.pack(fmt, *values)

    def string(self, s: str) -> None:
        raw = s.encode("utf-8") + b"\x00"
        self.pack(4, "<I", len(raw))
        self.buf += raw

    def empty_sequence(self) -> None:
        self.pack(4, "<I", 0)


def encode(specs: Sequence[MarkerSpec], stamp_ns: int, frame_id: str = FRAME) -> bytes:
    """CDR bytes of the MarkerArray of ``specs``, every marker stamped ``stamp_ns`` in ``frame_id``."""
    sec, nsec = divmod(int(stamp_ns), 1_000_000_000)
    w = _Out()
    w.pack(4, "<I", len(specs))
    for m in specs:
        w.pack(4, "<iI", sec, nsec)  # header
        w.string(frame_id)
        w.string(m.ns)
        w.pack(4, "<iii", m.id, m.type, ADD)
        w.pack(8, "<3d", *m.position)  # pose
        w.buf += _IDENTITY
        w.buf += struct.pack("<3d", *m.scale)
        w.pack(4, "<4f", *m.rgba)
        w.pack(4, "<iI", 0, 0)  # lifetime: forever
        w.buf += b"\x00"  # frame_locked
        pts = m.points if m.points is not None else np.zeros((0, 3))
        w.pack(4, "<I", len(pts))
        if len(pts):
            w.align(8)
            w.buf += np.ascontiguousarray(pts, dtype="<f8").tobytes()
        w.empty_sequence()  # colors
        w.string("")  # texture_resource
        w.pack(4, "<iI", 0, 0)  # texture: header, format, data
        w.string("")
        w.string("")
        w.empty_sequence()
        w.empty_sequence()  # uv_coordinates
        w.string(m.text)
        w.string("")  # mesh_resource
        w.string("")  # mesh_file: filename, data
        w.empty_sequence()
        w.buf += b"\x00"  # mesh_use_embedded_materials
    return bytes(w.buf)


def to_message(specs: Sequence[MarkerSpec], stamp_ns: int, frame_id: str = FRAME):
    """The same markers as an rclpy ``visualization_msgs/MarkerArray``."""
    from builtin_interfaces.msg import Time
    from geometry_msgs.msg import Point
    from std_msgs.msg import ColorRGBA
    from visualization_msgs.msg import Marker, MarkerArray

    sec, nsec = divmod(int(stamp_ns), 1_000_000_000)
    out = []
    for s in specs:
        m = Marker()
        m.header.stamp = Time(sec=sec, nanosec=nsec)
        m.header.frame_id = frame_id
        m.ns, m.id, m.type, m.action = s.ns, s.id, s.type, ADD
        m.pose.position.x, m.pose.position.y, m.pose.position.z = (float(v) for v in s.position)
        m.pose.orientation.w = 1.0
        m.scale.x, m.scale.y, m.scale.z = (float(v) for v in s.scale)
        m.color = ColorRGBA(r=s.rgba[0], g=s.rgba[1], b=s.rgba[2], a=s.rgba[3])
        if s.points is not None:
            m.points = [Point(x=float(p[0]), y=float(p[1]), z=float(p[2])) for p in s.points]
        m.text = s.text
        out.append(m)
    return MarkerArray(markers=out)
