"""Sensor readings as measurement rows: what one standard message of a driver is to the likelihood.

An agent with ``input: sensors`` takes its measurements from drivers, not from the world node
(docs/sensors.md).  One message is one *reading*: one measurement of one neighbour, at the time
of its stamp.  It measures one *part* of the edge's model (:attr:`~.likelihoods.base.PairModel.parts`:
a model is its own one part, ``range_bearing`` is ``range`` times ``bearing``), and becomes one
:class:`~.measurements.Measurement` row of that part's model, applied as its own factor of the
step's likelihood:

=========================  ==================================  ========  =================  =================
input (topic)              message                             part      ``z``              noise ``R``
=========================  ==================================  ========  =================  =================
``range``                  ``sensor_msgs/Range``               range     ``range``          see below
``bearing``                ``geometry_msgs/Vector3Stamped``    bearing   ``atan2(y, x)``    ``bearing_sigma²``
``relative``               ``geometry_msgs/PointStamped``      relative  ``(x, y[, z])``    the edge's ``R_ij``
``relative_covariance``    ``PoseWithCovarianceStamped``       relative  the position       the message's
=========================  ==================================  ========  =================  =================

``bearing_sigma`` is a parameter (0: the edge's own noise of that part, its block of ``R_ij``).
The noise of a range: the parameter ``range_sigma`` when set (> 0), else the message's
``variance`` when it gives one (> 0; 0 means unknown), else the edge's.  A reading of a part the
edge's model does not have is rejected (``model``).  The checks of each input are in
:data:`INPUTS` (msg_schemas/sensors.md lists them); a failed one raises :class:`ReadingRejected`
with the reason the agent counts.  The peer comes from ``header.frame_id`` (:class:`PeerFrames`).
Nothing here imports ROS: the node extracts the fields of a message, this module judges them.
"""

from __future__ import annotations

import math
from collections.abc import Callable, Mapping, Sequence
from dataclasses import dataclass
from typing import Any

import numpy as np

from . import likelihoods, limits
from .likelihoods.base import wrap_angle
from .scenario import Scenario

__all__ = ["DEFAULT_PEER_FRAME", "INPUTS", "Input", "PeerFrames", "ReadingRejected", "Readings", "Row", "part_slices"]

#: the pattern of ``header.frame_id`` that names neighbour ``{id}`` (parameter ``peer_frame``)
DEFAULT_PEER_FRAME = "agent_{id}"
PLACEHOLDER = "{id}"


class ReadingRejected(ValueError):
    """A reading that fails a check: ``reason`` is the key of the agent's rejection counter."""

    def __init__(self, reason: str, detail: str) -> None:
        super().__init__(f"{reason}: {detail}")
        self.reason = reason
        self.detail = detail


@dataclass(frozen=True)
class Row:
    """A checked reading of neighbour ``peer``: ``z`` and ``noise_cov`` of part model ``model``
    (read-only arrays); the step is given when its window is applied."""

    peer: int
    model: str
    z: np.ndarray
    noise_cov: np.ndarray


def _finite(values: Sequence[float], what: str) -> None:
    if not all(math.isfinite(v) for v in values):
        raise ReadingRejected("non_finite", f"NaN or infinity in the {what}")


def _limited(z: Sequence[float], what: str) -> None:
    if max((abs(v) for v in z), default=0.0) > limits.MAX_MEASUREMENT:
        raise ReadingRejected("measurement_limits", f"{what} exceeds {limits.MAX_MEASUREMENT:g} in magnitude")


def range_z(values: Sequence[float], d: int) -> list[float]:
    """``sensor_msgs/Range`` ``(range, min_range, max_range)``: the range, which must lie in
    ``[min_range, max_range]`` (REP 117: ``+inf`` is no detection, outside)."""
    r, lo, hi = (float(v) for v in values)
    _finite((lo, hi), "min_range or max_range")
    if not 0.0 <= lo <= hi:
        raise ReadingRejected("range_fields", f"min_range {lo!r} and max_range {hi!r}: 0 <= min_range <= max_range "
                              "expected")
    if math.isnan(r):
        raise ReadingRejected("non_finite", "the range is NaN")
    if r < 0:
        raise ReadingRejected("measurement_limits", f"a range must be non-negative, got {r!r}")
    if not lo <= r <= hi:
        raise ReadingRejected("out_of_range", f"range {r!r} outside [min_range {lo!r}, max_range {hi!r}]")
    _limited((r,), "the range")
    return [r]


def bearing_z(values: Sequence[float], d: int) -> list[float]:
    """``geometry_msgs/Vector3Stamped``: a direction in the observer's frame, axes parallel to the map's
    (any length; ``z`` is not used): its angle ``atan2(y, x)`` in (-pi, pi]."""
    x, y, _ = (float(v) for v in values)
    _finite(values, "direction")
    if math.hypot(x, y) < 1e-12 * max(1.0, abs(float(values[2]))):
        raise ReadingRejected("measurement_limits", "the direction has no horizontal component")
    return [float(wrap_angle(np.array(math.atan2(y, x))))]


def relative_z(values: Sequence[float], d: int) -> list[float]:
    """``geometry_msgs/PointStamped`` (or the position of a ``PoseWithCovarianceStamped``): where the
    peer is seen from the observer, axes parallel to the map's; the first ``d`` coordinates."""
    _finite(values, "position")
    z = [float(v) for v in values[:d]]
    _limited(z, "the relative position")
    return z


@dataclass(frozen=True)
class Input:
    """One kind of standard message an agent takes readings from."""

    name: str  # the topic's last component, agent_<i>/<name>
    message: str  # the ROS type
    part: str  # the part model it measures
    z: Callable[[Sequence[float], int], list[float]]  # the checked z from the message's numbers
    sigma: str | None  # the parameter that gives its noise standard deviation (0: the edge's), or None
    noise: str = "edge"  # the message's own noise: "variance" (a scalar, 0 unknown), "covariance" (6x6), or none


#: every input, by name (the table of the module docstring)
INPUTS: dict[str, Input] = {i.name: i for i in (
    Input("range", "sensor_msgs/msg/Range", "range", range_z, "range_sigma", noise="variance"),
    Input("bearing", "geometry_msgs/msg/Vector3Stamped", "bearing", bearing_z, "bearing_sigma"),
    Input("relative", "geometry_msgs/msg/PointStamped", "relative", relative_z, None),
    Input("relative_covariance", "geometry_msgs/msg/PoseWithCovarianceStamped", "relative", relative_z, None,
          noise="covariance"),
)}


def part_slices(model: str, d: int) -> list[tuple[str, slice]]:
    """Each part of ``model`` and the components of ``z`` (and the block of ``R``) that are its own."""
    out, at = [], 0
    for part in likelihoods.get(model).parts:
        m = likelihoods.get(part).z_dim(d)
        out.append((part, slice(at, at + m)))
        at += m
    return out


class PeerFrames:
    """Which neighbour a reading names: ``header.frame_id`` equal to ``pattern`` with ``{id}`` replaced
    by the neighbour's agent id (decimal, ``agent_{id}`` -> ``agent_4``); any other frame names no
    neighbour."""

    def __init__(self, pattern: str, neighbors: Sequence[int]) -> None:
        if pattern.count(PLACEHOLDER) != 1:
            raise ValueError(f"peer_frame {pattern!r} must contain {PLACEHOLDER} exactly once "
                             f"(for example {DEFAULT_PEER_FRAME})")
        if len(pattern) > limits.MAX_FRAME_ID - 10:
            raise ValueError(f"peer_frame is longer than {limits.MAX_FRAME_ID - 10} characters")
        self.pattern = pattern
        self.by_frame = {pattern.replace(PLACEHOLDER, str(j)): int(j) for j in neighbors}

    def frame(self, peer: int) -> str:
        return self.pattern.replace(PLACEHOLDER, str(peer))

    def peer_of(self, frame_id: str) -> int:
        peer = self.by_frame.get(frame_id)
        if peer is None:
            raise ReadingRejected("not_neighbor", f"frame {frame_id!r:.60} names no neighbour (expected "
                                  f"{self.pattern!r} with {PLACEHOLDER} a neighbour's id)")
        return peer

    @property
    def longest(self) -> int:
        """Bytes of the longest accepted frame (UTF-8)."""
        return max((len(f.encode()) for f in self.by_frame), default=0)


class Readings:
    """What agent ``observer`` of ``scenario`` accepts as readings: per neighbour, the parts of its
    edge's model and each part's noise (``sigmas``: parameter name -> standard deviation, 0 or absent:
    the edge's own)."""

    def __init__(self, scenario: Scenario, observer: int, sigmas: Mapping[str, float] | None = None) -> None:
        self.observer, self.d = observer, scenario.d
        sigmas = dict(sigmas or {})
        for name, s in sigmas.items():
            problem = limits.covariance_problem(np.array([[float(s) ** 2]])) if s else None
            if problem is not None:
                raise ValueError(f"{name} {s!r}: the variance {problem.removeprefix('covariance ')}")
        #: neighbour -> part -> its noise covariance (read-only), from the edge or a sigma parameter
        self.noise: dict[int, dict[str, np.ndarray]] = {}
        #: part -> the neighbours whose noise of that part a sigma parameter sets (it wins over a message's)
        self.overridden: dict[str, set[int]] = {}
        self._variances: dict[float, np.ndarray] = {}
        for _, j, _, cov, name in scenario.measured_by[observer]:
            parts: dict[str, np.ndarray] = {}
            for part, sl in part_slices(name, self.d):
                block = np.array(cov[sl, sl], dtype=float)
                for inp in INPUTS.values():
                    s = float(sigmas.get(inp.sigma, 0.0)) if inp.sigma else 0.0
                    if inp.part == part and s > 0:
                        block = np.array([[s * s]])
                        self.overridden.setdefault(part, set()).add(j)
                block.setflags(write=False)
                parts[part] = block
            self.noise[j] = parts
        self.inputs = tuple(name for name, inp in INPUTS.items()
                            if any(inp.part in parts for parts in self.noise.values()))

    def row(self, input_name: str, peer: int, values: Sequence[float], noise: Any = None) -> Row:
        """The checked row of one reading of ``peer`` (``values``: the message's numbers in the order
        of its input's ``z`` function; ``noise``: the message's own, as its input's ``noise`` says);
        raises :class:`ReadingRejected`."""
        inp = INPUTS[input_name]
        parts = self.noise.get(peer)
        if parts is None:
            raise ReadingRejected("not_neighbor", f"agent {peer} is not a neighbour of {self.observer}")
        if inp.part not in parts:
            raise ReadingRejected("model", f"a {inp.part} reading of {peer}; the scenario measures "
                                  f"{', '.join(parts)} on the edge {self.observer}->{peer}")
        z = np.array(inp.z(values, self.d), dtype=float)
        z.setflags(write=False)
        if inp.noise == "covariance":
            cov = self._message_covariance(noise, peer)
        elif inp.noise == "variance" and peer not in self.overridden.get(inp.part, ()):
            cov = self._message_variance(noise, parts[inp.part], peer)
        else:
            cov = parts[inp.part]
        return Row(peer, inp.part, z, cov)

    def _message_variance(self, variance: float | None, default: np.ndarray, peer: int) -> np.ndarray:
        """A message's variance when it gives one (> 0; 0: unknown, the edge's ``default``)."""
        v = 0.0 if variance is None else float(variance)
        if math.isnan(v):
            raise ReadingRejected("non_finite", f"the variance of the reading of {peer} is NaN")
        if v == 0.0:
            return default
        lo, hi = limits.NOISE_VARIANCE
        if not lo <= v <= hi:
            raise ReadingRejected("noise_limits", f"the variance of the reading of {peer} must lie in "
                                  f"[{lo:g}, {hi:g}] (or be 0: unknown), got {v!r}")
        cov = self._variances.get(v)
        if cov is None:
            if len(self._variances) >= 1024:
                self._variances.clear()
            cov = self._variances[v] = np.array([[v]])
            cov.setflags(write=False)
        return cov

    def _message_covariance(self, covariance: np.ndarray | None, peer: int) -> np.ndarray:
        if covariance is None or covariance.shape != (6, 6):
            raise ReadingRejected("malformed", "a 6x6 covariance expected")
        d = self.d
        cov = np.array(covariance[:d, :d], dtype=float)
        _finite(cov.ravel().tolist(), "covariance")
        if float(np.abs(cov - cov.T).max()) > 1e-12 * max(1.0, float(np.abs(cov).max())):
            raise ReadingRejected("asymmetric", f"the covariance of the reading of {peer} is not symmetric")
        problem = limits.covariance_problem(cov)
        if problem is not None:
            reason = "indefinite" if "positive definite" in problem else "noise_limits"
            raise ReadingRejected(reason, f"the covariance of the reading of {peer}: {problem}")
        cov.setflags(write=False)
        return cov
