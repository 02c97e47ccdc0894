"""Wire format of the mapping robots: diagonal marginals, scans, poses, maps, verification points.

Layouts and checks are documented in ``msg_schemas/map_marginal.md``, ``map_inputs.md`` and
``map_verification.md``.  As in :mod:`.wire`, decoders never trust their input: a failed check
raises :class:`~.wire.WireError` with a machine ``reason`` (the key of the mapper's rejection
counters) and nothing is applied before every check has passed.

* the marginal of robot i to robot j over ``S_ij`` travels as ``std_msgs/Float64MultiArray``
  (sections ``header``, ``ids``, ``mean``, ``information``; global feature ids), encoded
  straight to CDR bytes (:mod:`.cdr`);
* scans are ``sensor_msgs/LaserScan`` and poses ``geometry_msgs/PoseStamped`` (frame ``map``),
  the inputs a real robot publishes;
* the maps are ``nav_msgs/OccupancyGrid`` (frame ``map``, values 0..100, -1 unknown);
* each scan's returns, in the map frame, are a ``sensor_msgs/PointCloud2`` (for viewers: no TF needed).
"""

from __future__ import annotations

import array
import math
from dataclasses import dataclass

import numpy as np

from ...core import limits
from ...core.diagonal import DiagGaussian
from ...core.wire_size import map_marginal_bytes
from ...mapping.algorithms.base import MapMessage, RobotContext
from ...mapping.lidar import LabelledPoints
from ...mapping.stream import ScanFields, quaternion_yaw
from . import cdr
from .msg_types import Float64MultiArray, LaserScan, OccupancyGrid, PointCloud2, PointField, PoseStamped
from .wire import MAX_STEP, Raw, WireError, _check_values, _expected_head, _fields, _int_or_fail, _sections

MAP_VERSION = 1
MAP_MARGINAL_SECTIONS = ("header", "ids", "mean", "information")
MAP_MARGINAL_HEADER = ("version", "sender", "receiver", "step", "k")
VERIFICATION_SECTIONS = ("header", "xy", "label")
VERIFICATION_HEADER = ("version", "robot", "n")
#: a unit quaternion's norm may differ from 1 by this much (float64 round trips stay far below)
QUATERNION_TOLERANCE = 1e-6
#: a scan's fields may differ from the scenario's sensor by this much (float32 rounding stays far below)
FIELD_TOLERANCE = 1e-5
MAP_FRAME = "map"

__all__ = ["InformationBound", "MapExpect", "MapWireError", "decode_map_marginal", "encode_map_marginal"]

MapWireError = WireError


# ---------------------------------------------------------------------------
# diagonal marginals (robot i -> robot j)


def encode_map_marginal(m: MapMessage) -> bytes:
    """CDR bytes of the marginal layout (msg_schemas/map_marginal.md)."""
    g = m.marginal
    k = len(g.ids)
    data = np.empty(5 + 3 * k)
    data[:5] = (MAP_VERSION, m.sender, m.receiver, m.step, k)
    data[5:5 + k] = g.ids
    data[5 + k:5 + 2 * k] = g.mean
    data[5 + 2 * k:] = g.info
    return cdr.encode((("header", 5, 5), ("ids", k, k), ("mean", k, k), ("information", k, k)), data)


def map_marginal_size(k: int) -> int:
    """Bytes of the marginal layout over ``k`` ids (the one definition: :mod:`dmsmd_ros.core.wire_size`)."""
    return map_marginal_bytes(k)


@dataclass(frozen=True)
class InformationBound:
    """The most information any robot can hold on one weight after step t: ``prior + per_step (t + 1)``.

    Pooling is a convex combination (``A`` doubly stochastic, Lemma ``dgvis``), so it never raises
    the largest information of the network; a likelihood step adds ``alpha_t c_s p_s`` with
    ``p_s = sum_b gamma_b phi_bs^2 <= B gamma_max phi_max^2`` (``gamma <= xi / sqrt(2 pi)``,
    :func:`~dmsmd_ros.core.likelihoods.bernoulli_sigmoid.point_terms`; ``phi <= max(gamma1, 1)``,
    the bias feature being 1).  ``per_step = max alpha * max c * B * gamma_max * phi_max^2``; a
    received information above twice the bound is rejected as ``implausible``."""

    prior: float
    per_step: float

    def bound(self, step: int) -> float:
        return 2.0 * (self.prior + self.per_step * (step + 1))

    @classmethod
    def of(cls, ctx: RobotContext, scales_max: float, gamma1: float) -> InformationBound:
        gamma_max = ctx.xi / math.sqrt(2.0 * math.pi)
        phi_max = max(1.0, gamma1)
        return cls(ctx.prior_information,
                   ctx.step_size.max_alpha * scales_max * ctx.batch_size * gamma_max * phi_max * phi_max)


@dataclass(frozen=True, eq=False)
class MapExpect:
    """What robot ``receiver`` accepts on its subscription to ``sender``: the marginal over exactly ``ids``."""

    sender: int
    receiver: int
    ids: np.ndarray  # S_ij, sorted global ids
    growth: InformationBound | None = None

    def __post_init__(self) -> None:
        ids = np.array(self.ids, dtype=np.int64)  # its own read-only copy: decoded marginals share it
        if ids.ndim != 1 or (len(ids) and ids[0] < 0) or (len(ids) > 1 and np.any(np.diff(ids) <= 0)):
            raise ValueError("MapExpect: ids must be a strictly increasing vector of non-negative ids")
        ids.setflags(write=False)
        object.__setattr__(self, "ids", ids)

    @property
    def max_bytes(self) -> int:
        return map_marginal_size(len(self.ids))


def _map_layout(expect: MapExpect) -> tuple[tuple[tuple[str, int, int], ...], int, list[float], cdr.Layout]:
    """The dims, total length, header-plus-ids template (0 in the step slot) and bytes of the marginals
    that ``expect`` accepts; kept on it."""
    lay = expect.__dict__.get("_layout")
    if lay is None:
        k = len(expect.ids)
        dims = (("header", 5, 5), ("ids", k, k), ("mean", k, k), ("information", k, k))
        template = [float(x) for x in (MAP_VERSION, expect.sender, expect.receiver, 0, k, *expect.ids)]
        lay = (dims, 5 + 3 * k, template, cdr.layout(dims, 5 + 3 * k))
        expect.__dict__["_layout"] = lay  # frozen dataclass: a cache beside its fields
    return lay


def _decode_map_expected(msg: Raw, expect: MapExpect) -> MapMessage | None:
    """The common case in a few vectorized checks: layout, header and ids exactly as ``expect`` says,
    every value finite and within the magnitude limit, a valid step, the information within its
    limits and the plausibility bound — what every check of the full path accepts.  None when
    anything differs (the full path then names the failure)."""
    dims, total, template, expected = _map_layout(expect)
    got = _expected_head(_fields(msg, expected), dims, total, template, (3,))
    if got is None:
        return None
    data, (step,) = got
    k = len(expect.ids)
    info = data[5 + 2 * k:]
    lo, hi = limits.INFORMATION_EIGENVALUE
    if k:
        bottom, top = float(info.min()), float(info.max())
        if not (bottom >= lo and top <= hi) or (expect.growth is not None and top > expect.growth.bound(int(step))):
            return None
    # every check of diagonal.problem passed here: finite, |values| <= MAX_MAGNITUDE, information in
    # limits (and the ids, non-negative, are those of expect)
    return MapMessage(expect.sender, expect.receiver, int(step),
                      DiagGaussian.trusted(expect.ids, data[5 + k: 5 + 2 * k].copy(), info.copy(), acceptable=True))


def marginal_step(msg: Raw) -> int:
    """The step field of a map marginal, read without a receiver's expectations (the report counts steps
    and gaps with it); raises :class:`~.wire.WireError` if the layout is not a map marginal's."""
    _, (header, *_), _ = _sections(msg, MAP_MARGINAL_SECTIONS)
    if len(header) != len(MAP_MARGINAL_HEADER):
        raise WireError("malformed", f"header must have {len(MAP_MARGINAL_HEADER)} numbers, got {len(header)}")
    return _int_or_fail(header[3], "step", 0, MAX_STEP)


def decode_map_marginal(msg: Raw, expect: MapExpect) -> MapMessage:
    """Validate and decode; raises :class:`~.wire.WireError` naming the first failed check."""
    f = _fields(msg, _map_layout(expect)[3])  # read once: the paths below share it
    fast = _decode_map_expected(f, expect)
    if fast is not None:
        return fast
    data, (header, ids, mean, info), _ = _sections(f, MAP_MARGINAL_SECTIONS)
    if len(header) != len(MAP_MARGINAL_HEADER):
        raise WireError("malformed", f"header must have {len(MAP_MARGINAL_HEADER)} numbers, got {len(header)}")
    _check_values(data)
    version, sender, receiver, step, k = header.tolist()
    version = _int_or_fail(version, "version", 0, MAX_STEP)
    if version != MAP_VERSION:
        raise WireError("version", f"map wire version {version}, this robot speaks {MAP_VERSION}")
    sender = _int_or_fail(sender, "sender", 0, MAX_STEP)
    receiver = _int_or_fail(receiver, "receiver", 0, MAX_STEP)
    if sender != expect.sender:
        raise WireError("sender_mismatch", f"sender field {sender} on the topic of robot {expect.sender}")
    if receiver != expect.receiver:
        raise WireError("receiver_mismatch", f"receiver field {receiver}, this is robot {expect.receiver}")
    step = _int_or_fail(step, "step", 0, MAX_STEP)
    k = _int_or_fail(k, "k", 0, MAX_STEP)
    if len(ids) != k or len(mean) != k or len(info) != k:
        raise WireError("malformed", f"sections do not fit {k} ids")
    if k != len(expect.ids) or not np.array_equal(ids, expect.ids):
        raise WireError("variables", f"{k} ids that are not the {len(expect.ids)} ids robots {expect.sender} and "
                        f"{expect.receiver} both hold")
    if not np.all(info > 0):
        raise WireError("indefinite", "an information entry is not positive")
    lo, hi = limits.INFORMATION_EIGENVALUE
    top = float(np.max(info)) if k else 0.0
    if k and (float(np.min(info)) < lo or top > hi):
        raise WireError("information_limits", f"information must lie in [{lo:g}, {hi:g}]")
    if expect.growth is not None and k and top > expect.growth.bound(step):
        raise WireError("implausible", f"information {top:.3g} at step {step} exceeds {expect.growth.bound(step):.3g}, "
                        "the most the network's points can have produced")
    return MapMessage(sender, receiver, step, DiagGaussian(expect.ids, mean.copy(), info.copy()))


# ---------------------------------------------------------------------------
# scans and poses (world or robot -> mapper)


def _finite(v: float) -> bool:
    return isinstance(v, float) and math.isfinite(v)


def stamp_ns(header) -> int:
    return int(header.stamp.sec) * 1_000_000_000 + int(header.stamp.nanosec)


@dataclass(frozen=True)
class Pose2D:
    stamp: int  # ns
    x: float
    y: float
    yaw: float


def decode_pose(msg: PoseStamped) -> Pose2D:
    """A planar pose in the map frame; checks in msg_schemas/map_inputs.md."""
    if msg.header.frame_id != MAP_FRAME:
        raise WireError("pose_frame", f"pose in frame {msg.header.frame_id!r:.40}, expected {MAP_FRAME!r}")
    p, q = msg.pose.position, msg.pose.orientation
    values = (p.x, p.y, p.z, q.x, q.y, q.z, q.w)
    if not all(math.isfinite(v) for v in values):
        raise WireError("pose_non_finite", "NaN or infinity in the pose")
    if max(abs(p.x), abs(p.y)) > limits.MAX_COORDINATE:
        raise WireError("pose_limits", f"position beyond ±{limits.MAX_COORDINATE:g}")
    norm = math.sqrt(q.x * q.x + q.y * q.y + q.z * q.z + q.w * q.w)
    if abs(norm - 1.0) > QUATERNION_TOLERANCE:
        raise WireError("pose_quaternion", f"orientation quaternion of norm {norm:.9g}, not a unit quaternion")
    return Pose2D(stamp_ns(msg.header), float(p.x), float(p.y), quaternion_yaw(q.x, q.y, q.z, q.w))


@dataclass(frozen=True, eq=False)
class Scan:
    stamp: int  # ns
    angle_min: float
    angle_increment: float
    range_min: float
    range_max: float
    ranges: np.ndarray  # float64 copy

    def points(self, fields: ScanFields, pose: Pose2D) -> LabelledPoints:
        """The labelled points of this scan from ``pose`` (:func:`dmsmd_ros.mapping.lidar.scan_to_points`)."""
        return fields.points(self.ranges, pose.x, pose.y, pose.yaw, self.angle_min, self.angle_increment,
                             self.range_min, self.range_max)


def scan_ranges_of(msg: LaserScan) -> np.ndarray:
    r = msg.ranges
    return np.frombuffer(r, dtype=np.float32).astype(float) if isinstance(r, array.array) else np.asarray(r, float)


def decode_scan(msg: LaserScan, sensor: ScanFields, beams: int) -> Scan:
    """A LaserScan of the scenario's sensor (``beams`` beams, the fields of ``sensor``); checks in
    msg_schemas/map_inputs.md.  ``+inf`` ranges are beams without a return (REP 117)."""
    fields = (msg.angle_min, msg.angle_max, msg.angle_increment, msg.range_min, msg.range_max)
    if not all(_finite(float(v)) for v in fields):
        raise WireError("scan_fields", "NaN or infinity in the angle or range fields")
    want = (sensor.angle_min, sensor.angle_max, sensor.angle_increment, sensor.range_min, sensor.range_max)
    if any(abs(float(a) - b) > FIELD_TOLERANCE * max(1.0, abs(b)) for a, b in zip(fields, want, strict=True)):
        raise WireError("scan_fields", "angle or range fields differ from the scenario's sensor")
    n = len(msg.ranges)
    if n != beams:
        raise WireError("scan_size", f"{n} ranges, the sensor has {beams} beams")
    if len(msg.intensities) not in (0, n):
        raise WireError("scan_size", f"{len(msg.intensities)} intensities for {n} ranges")
    r = scan_ranges_of(msg)
    with np.errstate(invalid="ignore"):
        if np.any(np.isnan(r)):
            raise WireError("scan_non_finite", "NaN range")
        if np.any(r < 0):
            raise WireError("scan_negative", "negative range")
    return Scan(stamp_ns(msg.header), float(msg.angle_min), float(msg.angle_increment), float(msg.range_min),
                float(msg.range_max), r)


def encode_scan(fields: ScanFields, ranges: np.ndarray, stamp, frame_id: str) -> LaserScan:
    msg = LaserScan()
    msg.header.stamp = stamp
    msg.header.frame_id = frame_id
    msg.angle_min, msg.angle_max, msg.angle_increment = fields.angle_min, fields.angle_max, fields.angle_increment
    msg.range_min, msg.range_max = fields.range_min, fields.range_max
    msg.ranges = array.array("f", np.asarray(ranges, dtype=np.float32).tobytes())
    return msg


def encode_pose(x: float, y: float, quaternion: tuple[float, float, float, float], stamp) -> PoseStamped:
    msg = PoseStamped()
    msg.header.stamp = stamp
    msg.header.frame_id = MAP_FRAME
    msg.pose.position.x, msg.pose.position.y = float(x), float(y)
    o = msg.pose.orientation
    o.x, o.y, o.z, o.w = (float(v) for v in quaternion)
    return msg


#: the fields of a scan-points cloud: x, y, z float32 (12 bytes a point)
SCAN_POINT_FIELDS = ("x", "y", "z")


def encode_scan_points(points: LabelledPoints, stamp) -> PointCloud2:
    """The occupied points of one scan (its beams' returns, as :meth:`Scan.points` labels them) in the
    map frame, z = 0: what Foxglove and RViz draw over the floor plan without a TF tree."""
    hits = points.xy[points.label == 1]
    cloud = np.zeros((len(hits), 3), dtype="<f4")
    cloud[:, :2] = hits
    msg = PointCloud2()
    msg.header.stamp = stamp
    msg.header.frame_id = MAP_FRAME
    msg.height, msg.width = 1, len(hits)
    msg.fields = [PointField(name=f, offset=4 * k, datatype=PointField.FLOAT32, count=1)
                  for k, f in enumerate(SCAN_POINT_FIELDS)]
    msg.is_bigendian = False
    msg.point_step = 12
    msg.row_step = 12 * len(hits)
    msg.is_dense = True
    msg.data = array.array("B", cloud.tobytes())
    return msg


def decode_scan_points(msg: PointCloud2) -> np.ndarray:
    """``(P, 2)`` float64 map-frame points of a cloud from :func:`encode_scan_points`."""
    names = tuple(f.name for f in msg.fields)
    if names != SCAN_POINT_FIELDS or msg.point_step != 12 or msg.is_bigendian:
        raise WireError("malformed", f"a cloud of fields {names}, point step {msg.point_step}")
    data = np.frombuffer(bytes(msg.data), dtype="<f4")
    if data.size != 3 * msg.width * msg.height:
        raise WireError("malformed", f"{data.size} floats for {msg.width * msg.height} points")
    return data.reshape(-1, 3)[:, :2].astype(float)


# ---------------------------------------------------------------------------
# occupancy grids and verification points


def encode_grid(values: np.ndarray, resolution: float, stamp,
                origin: tuple[float, float] = (0.0, 0.0)) -> OccupancyGrid:
    """``values`` ``(height, width)`` int8 (row 0 at the bottom, x fastest); ``origin``: the map-frame
    position of cell (0, 0)'s lower-left corner (a floor's :attr:`~dmsmd_ros.mapping.floorplan.FloorPlan.origin`:
    (0, 0) for a generated floor, the corner of the area a recorded log covers, in the log's frame)."""
    msg = OccupancyGrid()
    msg.header.stamp = stamp
    msg.header.frame_id = MAP_FRAME
    msg.info.map_load_time = stamp
    msg.info.resolution = float(resolution)
    msg.info.height, msg.info.width = (int(v) for v in values.shape)
    msg.info.origin.position.x, msg.info.origin.position.y = float(origin[0]), float(origin[1])
    msg.info.origin.orientation.w = 1.0
    msg.data = array.array("b", np.ascontiguousarray(values, dtype=np.int8).tobytes())
    return msg


def decode_grid(msg: OccupancyGrid) -> np.ndarray:
    """``(height, width)`` int8 values of a grid."""
    h, w = int(msg.info.height), int(msg.info.width)
    data = np.frombuffer(msg.data, dtype=np.int8) if isinstance(msg.data, array.array) else np.asarray(msg.data)
    if data.size != h * w:
        raise WireError("malformed", f"grid of {h} x {w} cells with {data.size} values")
    return data.astype(np.int8).reshape(h, w)


def encode_verification(robot: int, points: LabelledPoints) -> Float64MultiArray:
    """The verification layout (msg_schemas/map_verification.md)."""
    n = len(points)
    msg = Float64MultiArray()
    data = np.concatenate([[MAP_VERSION, robot, n], points.xy.reshape(-1), points.label])
    from std_msgs.msg import MultiArrayDimension

    msg.layout.dim = [MultiArrayDimension(label="header", size=3, stride=3),
                      MultiArrayDimension(label="xy", size=2 * n, stride=2 * n),
                      MultiArrayDimension(label="label", size=n, stride=n)]
    msg.data = array.array("d", data.tobytes())
    return msg


def decode_verification(msg: Raw) -> tuple[int, LabelledPoints]:
    data, (header, xy, label), _ = _sections(msg, VERIFICATION_SECTIONS)
    if len(header) != 3:
        raise WireError("malformed", "header must have 3 numbers")
    _check_values(data)
    if header[0] != MAP_VERSION:
        raise WireError("version", f"verification layout version {header[0]}")
    robot = _int_or_fail(header[1], "robot", 0, limits.MAX_MAP_ROBOTS)
    n = _int_or_fail(header[2], "n", 0, MAX_STEP)
    if len(xy) != 2 * n or len(label) != n:
        raise WireError("malformed", f"sections do not fit {n} points")
    try:
        return robot, LabelledPoints(xy.reshape(n, 2), label)
    except ValueError as exc:
        raise WireError("malformed", str(exc)) from None
