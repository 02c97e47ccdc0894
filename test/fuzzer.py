"""A fault-injection node for the fuzz tests: malformed messages of every role into one agent.

It listens to the genuine traffic into the target agent (its neighbours' marginals and its
measurements) and, from a seeded generator, publishes mutated copies on the same topics:
wrong lengths and layouts, NaN/inf, asymmetric or indefinite information, variables the
agent does not hold, a sender that does not match the topic, stale and far-future steps,
exact duplicates of messages already delivered, absurd magnitudes, empty messages and
random bytes.  It never forges a well-formed message for a step the agent has not seen yet
(that needs authentication, see docs/trust.md).
"""

from __future__ import annotations

from collections import Counter
from functools import partial

import numpy as np
from rclpy.node import Node

from dmsmd_ros.ros.interfaces import cdr, qos, topics, wire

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
#: floats of an oversized message (the attack used 10 million; a few hundred thousand already exceed
#: every valid size, and keep the test fast)
OVERSIZED_FLOATS = 300_000


class Fuzzer(Node):
    def __init__(self, context, ns: str, target: int, neighbors: list[int], n_agents: int, seed: int,
                 per_tick: int = 4, limit: int = 2400, per_genuine: int = 0) -> None:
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
        data_qos = qos.data_profile(200)
        self.pubs = {j: self.create_publisher(wire.Float64MultiArray, topics.marginal(ns, j, target), data_qos)
                     for j in neighbors}
        self.meas_pub = self.create_publisher(wire.Float64MultiArray, topics.measurements(ns, target), data_qos)
        for j in neighbors:
            self.create_subscription(wire.Float64MultiArray, topics.marginal(ns, j, target),
                                     partial(self._on_marginal, j), data_qos, raw=True)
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

    def _paced(self) -> None:
        if self.per_genuine > 0:
            self.inject(self.per_genuine)

    def tick(self) -> None:
        self.inject(self.per_tick)

    def inject(self, count: int) -> None:
        for _ in range(min(count, self.limit - self.total)):
            if self.latest and self.rng.random() < 0.5:
                j = int(self.rng.choice(list(self.latest)))
                kind = str(self.rng.choice(MARGINAL_KINDS))
                raw = self.mutate_marginal(kind, j)
                if raw is not None:
                    self.own.add(raw)
                    self.pubs[j].publish(raw)
                    self.sent[f"marginal.{kind}"] += 1
            elif self.meas_history:
                kind = str(self.rng.choice(MEASUREMENT_KINDS))
                raw = self.mutate_measurements(kind)
                if raw is not None:
                    self.own.add(raw)
                    self.meas_pub.publish(raw)
                    self.sent[f"measurements.{kind}"] += 1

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


def _alg(raw: bytes) -> str:
    code = int(cdr.decode(raw).data[1])
    return {v: k for k, v in wire.ALGORITHM_CODES.items()}[code]
