"""A fault-injection node for the fuzz tests: malformed messages of every role into one agent.

It listens to the genuine traffic into the target agent (its neighbours' marginals and its
measurements) and, from a seeded generator, publishes mutated copies on the same topics:
wrong lengths and layouts, NaN/inf, asymmetric or indefinite information, variables the
agent does not hold, a sender that does not match the topic, stale and far-future steps,
exact duplicates of messages already delivered, absurd magnitudes, empty messages and
random bytes.  It never forges a well-formed message for a step the agent has not seen yet
(that needs authentication, see docs/trust.md).

With ``inputs`` (an agent in ``input: sensors``, msg_schemas/sensors.md) it listens to the agent's
sensor inputs instead of its measurements and mutates their standard messages
(:data:`SENSOR_KINDS`: NaN/inf, negative ranges and ranges outside ``[min_range, max_range]``,
inverted limits, bad variances and covariances, frames of non-neighbours and of no agent, stale,
late and future stamps, duplicates, oversized, truncated and empty messages, random bytes); each
kind names the reasons the agent counts it under.
"""

from __future__ import annotations

from collections import Counter
from collections.abc import Sequence
from functools import partial

import numpy as np
from rclpy.node import Node
from rclpy.serialization import deserialize_message, serialize_message

from dmsmd_ros.ros.interfaces import cdr, qos, sensor_wire, topics, wire

MARGINAL_KINDS = (
    "truncated", "extended", "bad_labels", "wrong_section_sizes", "nan", "inf", "asymmetric",
    "indefinite", "foreign_variables", "sender_mismatch", "receiver_mismatch", "not_a_neighbour_sender",
    "stale", "far_future", "duplicate", "magnitude", "empty", "random_bytes", "bad_version",
    "bad_algorithm", "fractional_step", "negative_step", "dimension", "oversized", "bad_stride",
    "implausible_future", "ill_conditioned_future",
)
MEASUREMENT_KINDS = (
    "truncated", "nan", "magnitude", "wrong_observer", "non_neighbour_target", "duplicate_row",
    "indefinite_noise", "asymmetric_noise", "empty", "random_bytes", "bad_labels", "stale_replay",
    "tiny_noise_future", "denormal_noise_future", "huge_noise", "huge_z", "oversized", "bad_stride",
    "unknown_model", "wrong_model", "wrong_width",
)
#: the mutations of every sensor input's messages -> the reasons the agent counts each under (more than one:
#: it depends on when the copy arrives, e.g. a duplicate of a reading whose window was applied is late)
_ANY_INPUT = {
    "truncated": ("malformed",), "empty": ("malformed",),
    "random_bytes": ("malformed", "not_neighbor", "oversized"),
    "oversized": ("oversized",), "long_frame": ("oversized",), "non_neighbour_frame": ("not_neighbor",),
    "unknown_frame": ("not_neighbor",), "stale_stamp": ("stamp_stale",), "future_stamp": ("stamp_future",),
    "late_stamp": ("stamp_late",), "duplicate": ("duplicate", "stamp_late"),
}
SENSOR_KINDS: dict[str, dict[str, tuple[str, ...]]] = {
    "range": {**_ANY_INPUT, "nan": ("non_finite",), "negative": ("measurement_limits",), "inf": ("out_of_range",),
              "above_max": ("out_of_range",), "huge": ("measurement_limits",), "inverted_limits": ("range_fields",),
              "nan_limits": ("non_finite",), "negative_variance": ("noise_limits",),
              "nan_variance": ("non_finite",)},
    "bearing": {**_ANY_INPUT, "nan": ("non_finite",), "inf": ("non_finite",), "vertical": ("measurement_limits",)},
    "relative": {**_ANY_INPUT, "nan": ("non_finite",), "inf": ("non_finite",), "huge": ("measurement_limits",)},
    "relative_covariance": {**_ANY_INPUT, "nan": ("non_finite",), "huge": ("measurement_limits",),
                            "nan_covariance": ("non_finite",), "asymmetric": ("asymmetric",),
                            "indefinite": ("indefinite",), "tiny_covariance": ("noise_limits",)},
}
#: stamps of the stale and future copies: far beyond max_reading_age and max_clock_skew; the late ones are
#: older than every window applied (latency + window, and a lagging step) and younger than max_reading_age
#: (the fuzz test gives 30 s)
FAR_NS, LATE_NS = 100 * 10**9, 20 * 10**9
#: floats of an oversized message (the attack used 10 million; a few hundred thousand already exceed
#: every valid size, and keep the test fast)
OVERSIZED_FLOATS = 300_000


class Fuzzer(Node):
    def __init__(self, context, ns: str, target: int, neighbors: list[int], n_agents: int, seed: int,
                 per_tick: int = 4, limit: int = 2400, per_genuine: int = 0, inputs: Sequence[str] = (),
                 marginals: bool = True, peer_frame: str = "agent_{id}") -> None:
        super().__init__("fuzzer", context=context, start_parameter_services=False, enable_rosout=False)
        self.rng = np.random.default_rng(seed)
        self.limit = limit
        self.target, self.neighbors, self.n_agents, self.per_tick = target, neighbors, n_agents, per_tick
        self.per_genuine = per_genuine  # > 0: inject this many after each new genuine message (paced by the network)
        self.own: set[bytes] = set()  # what we published: never mistaken for genuine traffic
        self.sent: Counter[str] = Counter()
        self.latest: dict[int, bytes] = {}
        self.history: dict[int, list[bytes]] = {j: [] for j in neighbors}
        self.meas_history: list[bytes] = []
        self.inputs, self.marginals, self.peer_frame = tuple(inputs), marginals, peer_frame
        self.readings: dict[str, list[bytes]] = {name: [] for name in self.inputs}  # genuine, by input
        self._kinds: dict[str, list[str]] = {}  # what is left of each input's round of kinds
        data_qos = qos.data_profile(200)
        self.pubs = {j: self.create_publisher(wire.Float64MultiArray, topics.marginal(ns, j, target), data_qos)
                     for j in neighbors}
        for j in neighbors if marginals else ():
            self.create_subscription(wire.Float64MultiArray, topics.marginal(ns, j, target),
                                     partial(self._on_marginal, j), data_qos, raw=True)
        if self.inputs:  # an agent on its sensor inputs: their messages, not the world's measurements
            self.sensor_pubs = {}
            for name in self.inputs:
                cls, topic = sensor_wire.message_class(name), topics.sensor(ns, target, name)
                self.sensor_pubs[name] = self.create_publisher(cls, topic, data_qos)
                self.create_subscription(cls, topic, partial(self._on_reading, name), data_qos, raw=True)
        else:
            self.meas_pub = self.create_publisher(wire.Float64MultiArray, topics.measurements(ns, target), data_qos)
            self.create_subscription(wire.Float64MultiArray, topics.measurements(ns, target), self._on_meas,
                                     data_qos, raw=True)

    # genuine traffic (our own publications come back too: keep only what decodes as genuine)
    def _genuine(self, raw: bytes) -> bool:
        if raw in self.own:
            return False
        try:
            f = cdr.decode(raw)
        except cdr.CdrError:
            return False
        return len(f.dims) > 0 and f.dims[0][0] == "header" and np.all(np.isfinite(f.data))

    def _on_marginal(self, j: int, raw: bytes) -> None:
        if self._genuine(raw) and raw not in self.history[j][-3:]:
            try:
                m = wire.decode_message(raw, wire.Expect(_alg(raw), j, self.target, 2, self.n_agents, None,
                                                         semidefinite=True))
            except wire.WireError:
                return
            if m.sender == j:
                self.latest[j] = raw
                self.history[j].append(raw)
                self._paced()

    def _on_meas(self, raw: bytes) -> None:
        if self._genuine(raw) and raw not in self.meas_history[-3:]:
            try:
                expect = wire.MeasurementExpect(self.target, dict.fromkeys(self.neighbors, "relative"), 2, 2)
                wire.decode_measurements(raw, expect)
            except wire.WireError:
                return
            self.meas_history.append(raw)
            self._paced()

    def _on_reading(self, name: str, raw: bytes) -> None:
        if raw not in self.own:  # the world's reading (or another driver's): a base for mutations
            history = self.readings[name]
            history.append(raw)
            del history[:-8]
            self._paced()

    def _paced(self) -> None:
        if self.per_genuine > 0:
            self.inject(self.per_genuine)

    def tick(self) -> None:
        self.inject(self.per_tick)

    def inject(self, count: int) -> None:
        for _ in range(min(count, self.limit - self.total)):
            if self.inputs and not self.latest:
                self._inject_reading()
            elif self.latest and self.rng.random() < 0.5:
                j = int(self.rng.choice(list(self.latest)))
                kind = str(self.rng.choice(MARGINAL_KINDS))
                raw = self.mutate_marginal(kind, j)
                if raw is not None:
                    self.own.add(raw)
                    self.pubs[j].publish(raw)
                    self.sent[f"marginal.{kind}"] += 1
            elif self.inputs:
                self._inject_reading()
            elif self.meas_history:
                kind = str(self.rng.choice(MEASUREMENT_KINDS))
                raw = self.mutate_measurements(kind)
                if raw is not None:
                    self.own.add(raw)
                    self.meas_pub.publish(raw)
                    self.sent[f"measurements.{kind}"] += 1

    def _inject_reading(self) -> None:
        """The next mutation: inputs in turn, each input's kinds in a shuffled round (every kind comes)."""
        names = [name for name in self.inputs if self.readings[name]]
        if not names:
            return
        name = names[sum(self.sent[k] for k in self.sent if k.startswith("sensor.")) % len(names)]
        queue = self._kinds.setdefault(name, [])
        if not queue:
            queue.extend(str(k) for k in self.rng.permutation(list(SENSOR_KINDS[name])))
        kind = queue.pop()
        raw = self.mutate_reading(name, kind)
        self.own.add(raw)
        self.sensor_pubs[name].publish(raw)
        self.sent[f"sensor.{name}.{kind}"] += 1

    def expected_reasons(self) -> Counter[tuple[str, ...]]:
        """How many sensor mutations the agent must count under each set of possible reasons."""
        out: Counter[tuple[str, ...]] = Counter()
        for key, n in self.sent.items():
            role, *rest = key.split(".")
            if role == "sensor":
                out[SENSOR_KINDS[rest[0]][rest[1]]] += n
        return out

    @property
    def total(self) -> int:
        return sum(self.sent.values())

    # ---- mutations -------------------------------------------------------------------
    def mutate_marginal(self, kind: str, j: int) -> bytes | None:
        base = self.latest[j]
        f = cdr.decode(base)
        dims = list(f.dims)
        data = f.data.copy()
        k = int(data[6])
        kd = 2 * k
        info0 = 7 + k + kd
        if kind == "truncated":
            return cdr.encode(dims, data[:-1])
        if kind == "extended":
            return cdr.encode(dims, np.concatenate([data, [1.0]]))
        if kind == "bad_labels":
            dims[2] = ("ETA", dims[2][1], dims[2][2])
            return cdr.encode(dims, data)
        if kind == "wrong_section_sizes":
            dims[1] = (dims[1][0], dims[1][1] + 1, dims[1][2])
            dims[2] = (dims[2][0], dims[2][1] - 1, dims[2][2])
            return cdr.encode(dims, data)
        if kind in ("nan", "inf"):
            data[int(self.rng.integers(0, len(data)))] = np.nan if kind == "nan" else -np.inf
            return cdr.encode(dims, data)
        if kind == "asymmetric":
            data[info0 + 1] += 1.0 + abs(data[info0 + 1])
            return cdr.encode(dims, data)
        if kind == "indefinite":
            data[info0:] *= -1.0
            return cdr.encode(dims, data)
        if kind == "foreign_variables":
            data[7] = float((int(data[7]) + 3) % self.n_agents)
            return cdr.encode(dims, data)
        if kind == "sender_mismatch":
            data[2] = float((j + 1) % self.n_agents)
            return cdr.encode(dims, data)
        if kind == "receiver_mismatch":
            data[3] = float((self.target + 2) % self.n_agents)
            return cdr.encode(dims, data)
        if kind == "not_a_neighbour_sender":
            others = [a for a in range(self.n_agents) if a not in self.neighbors and a != self.target]
            data[2] = float(others[0])
            return cdr.encode(dims, data)
        if kind == "stale":
            hist = self.history[j]
            return hist[max(0, len(hist) - 4)] if len(hist) > 3 else None
        if kind == "far_future":
            data[4] += 1e6
            return cdr.encode(dims, data)
        if kind == "duplicate":
            return base
        if kind == "magnitude":
            data[info0:] *= 1e20
            return cdr.encode(dims, data)
        if kind == "empty":
            return cdr.encode([], np.zeros(0))
        if kind == "random_bytes":
            return cdr.ENCAPSULATION + self.rng.bytes(int(self.rng.integers(0, 200)))
        if kind == "bad_version":
            data[0] = 7.0
            return cdr.encode(dims, data)
        if kind == "bad_algorithm":
            data[1] = 4.0 if data[1] != 4.0 else 1.0
            return cdr.encode(dims, data)
        if kind == "fractional_step":
            data[4] += 0.5
            return cdr.encode(dims, data)
        if kind == "negative_step":
            data[4] = -3.0
            return cdr.encode(dims, data)
        if kind == "dimension":
            data[5] = 3.0
            return cdr.encode(dims, data)
        if kind == "oversized":
            return cdr.encode(dims, np.concatenate([data, np.zeros(OVERSIZED_FLOATS)]))
        if kind == "bad_stride":
            dims[3] = (dims[3][0], dims[3][1], dims[3][2] + 1)
            return cdr.encode(dims, data)
        if kind in ("implausible_future", "ill_conditioned_future"):
            # well formed, for a step the agent has not reached: accepted, it would displace the genuine
            # message of that step; its information is far above (or its conditioning far below) the limits
            data[4] += 3
            info = np.eye(kd) * 1e12 if kind == "implausible_future" else np.diag([1.0] * (kd - 1) + [1e-12])
            data[info0:] = info.ravel()
            return cdr.encode(dims, data)
        raise ValueError(kind)

    def mutate_measurements(self, kind: str) -> bytes | None:
        """Layout version 2 (msg_schemas/measurements.md): header ``version, observer, step, d,
        n_rows, z_width`` (6), then rows ``target, model, z (M), R (M x M)``; relative 2-D: M = 2."""
        base = self.meas_history[-1]
        f = cdr.decode(base)
        dims = list(f.dims)
        data = f.data.copy()
        h = 6  # first row: target at h, model code at h + 1, z at h + 2 .., R after z
        width = dims[2][2]
        m = int(data[5])
        z0, r0 = h + 2, h + 2 + m
        if kind == "truncated":
            return cdr.encode(dims, data[:-2])
        if kind == "nan":
            data[z0] = np.nan
            return cdr.encode(dims, data)
        if kind == "magnitude":
            data[z0] = 1e300
            return cdr.encode(dims, data)
        if kind == "wrong_observer":
            data[1] = float((self.target + 1) % self.n_agents)
            return cdr.encode(dims, data)
        if kind == "non_neighbour_target":
            others = [a for a in range(self.n_agents) if a not in self.neighbors]
            data[h] = float(others[0])
            return cdr.encode(dims, data)
        if kind == "duplicate_row":
            data[h + width] = data[h]
            return cdr.encode(dims, data)
        if kind == "indefinite_noise":
            data[r0 : r0 + 4] = [-1.0, 0.0, 0.0, -1.0]
            return cdr.encode(dims, data)
        if kind == "asymmetric_noise":
            data[r0 + 1] = 0.7
            return cdr.encode(dims, data)
        if kind == "unknown_model":
            data[h + 1] = 99.0
            return cdr.encode(dims, data)
        if kind == "wrong_model":  # a range code on a relative-position edge
            data[h + 1] = 2.0
            return cdr.encode(dims, data)
        if kind == "wrong_width":
            data[5] = 1.0
            return cdr.encode(dims, data)
        if kind == "empty":
            return cdr.encode([], np.zeros(0))
        if kind == "random_bytes":
            return cdr.ENCAPSULATION + self.rng.bytes(int(self.rng.integers(0, 120)))
        if kind == "bad_labels":
            dims[0] = ("head", dims[0][1], dims[0][2])
            return cdr.encode(dims, data)
        if kind == "stale_replay":
            return self.meas_history[max(0, len(self.meas_history) - 5)]
        noise = slice(r0, r0 + m * m)
        if kind in ("tiny_noise_future", "denormal_noise_future"):
            # beyond the world's lookahead: accepted, it would displace the genuine measurements of that step
            data[2] += 60
            data[noise] = (np.eye(m) * (1e-300 if kind == "tiny_noise_future" else 5e-324)).ravel()
            return cdr.encode(dims, data)
        if kind == "huge_noise":
            data[noise] = (np.eye(m) * 1e14).ravel()
            return cdr.encode(dims, data)
        if kind == "huge_z":
            data[z0] = 1e10
            return cdr.encode(dims, data)
        if kind == "oversized":
            return cdr.encode(dims, np.concatenate([data, np.zeros(OVERSIZED_FLOATS)]))
        if kind == "bad_stride":
            dims[0] = (dims[0][0], dims[0][1], dims[0][2] + 2)
            return cdr.encode(dims, data)
        raise ValueError(kind)


    def mutate_reading(self, name: str, kind: str) -> bytes:
        """A mutated copy of the last genuine reading of input ``name`` (:data:`SENSOR_KINDS`)."""
        base = self.readings[name][-1]
        if kind == "truncated":
            return base[:12]  # the encapsulation and the stamp: no frame
        if kind == "empty":
            return cdr.ENCAPSULATION
        if kind == "random_bytes":
            return cdr.ENCAPSULATION + self.rng.bytes(int(self.rng.integers(0, 120)))
        if kind == "oversized":
            return base + bytes(64 * 1024)
        if kind == "duplicate":
            return base
        cls = sensor_wire.message_class(name)
        m = deserialize_message(base, cls)
        stamp = m.header.stamp.sec * 10**9 + m.header.stamp.nanosec
        if kind.endswith("_stamp"):
            stamp += {"stale_stamp": -FAR_NS, "future_stamp": FAR_NS, "late_stamp": -LATE_NS}[kind]
            m.header.stamp.sec, m.header.stamp.nanosec = divmod(stamp, 10**9)
        elif kind.endswith("_frame"):
            others = [a for a in range(self.n_agents) if a not in self.neighbors]
            m.header.frame_id = {"long_frame": "x" * 400, "unknown_frame": "base_link",
                                 "non_neighbour_frame": self.peer_frame.replace("{id}", str(others[0]))}[kind]
        elif name == "range":
            _mutate_range(m, kind)
        elif name == "relative_covariance":
            _mutate_pose(m, kind)
        else:  # a bearing's direction or a relative position: one xyz
            xyz = m.vector if name == "bearing" else m.point
            if kind == "vertical":
                xyz.x, xyz.y, xyz.z = 0.0, 0.0, 1.0
            else:
                xyz.x = {"nan": float("nan"), "inf": float("inf"), "huge": 1e10}[kind]
        return bytes(serialize_message(m))


def _mutate_range(m, kind: str) -> None:
    if kind == "inverted_limits":
        m.min_range, m.max_range = m.max_range + 1.0, m.max_range
    elif kind == "nan_limits":
        m.max_range = float("nan")
    elif kind == "negative_variance":
        m.variance = -1.0
    elif kind == "nan_variance":
        m.variance = float("nan")
    elif kind == "huge":
        m.range, m.max_range = 1e7, 1e8
    else:
        m.range = {"nan": float("nan"), "negative": -1.0, "inf": float("inf"), "above_max": m.max_range + 1.0}[kind]


def _mutate_pose(m, kind: str) -> None:
    cov = np.array(m.pose.covariance, dtype=float).reshape(6, 6)
    if kind == "nan":
        m.pose.pose.position.x = float("nan")
    elif kind == "huge":
        m.pose.pose.position.x = 1e10
    elif kind == "nan_covariance":
        cov[0, 0] = np.nan
    elif kind == "asymmetric":
        cov[0, 1] += 1.0 + abs(cov[0, 0])
    elif kind == "indefinite":
        cov[:2, :2] *= -1.0
    elif kind == "tiny_covariance":
        cov[:2, :2] *= 1e-12
    m.pose.covariance = cov.ravel().tolist()


def _alg(raw: bytes) -> str:
    code = int(cdr.decode(raw).data[1])
    return {v: k for k, v in wire.ALGORITHM_CODES.items()}[code]
