"""The world's simulated drivers (parameter ``output: sensors``): its measurements as standard messages.

Each tick k of the world's timer (``rate`` Hz, k = 0, 1, ...) publishes every measurement of
:func:`dmsmd_ros.core.measurements.generate_step` ``(seed, k)``, one reading per directed edge
``i -> j`` and part of its model (:func:`dmsmd_ros.core.readings.part_slices`), on agent i's input of
that part (``agent_<i>/range``, ``/bearing``, ``/relative`` or, with ``relative_covariance``,
``/relative_covariance``), stamped with the world's clock and framed ``peer_frame`` with j's id —
what a real robot's drivers publish, so a simulated run goes through exactly the code of a real
one (docs/sensors.md).  A range reading says ``min_range`` 0, ``max_range`` ``max_range`` (0: twice
the scenario's longest edge, at least 1 m) and its variance ``sigma^2``; a bearing is the unit
direction ``(cos b, sin b, 0)``.
"""

from __future__ import annotations

from collections.abc import Callable
from typing import Any

import numpy as np

from ...core import measurements as meas
from ...core.readings import INPUTS, PeerFrames, part_slices
from ...core.scenario import Scenario
from ..interfaces import sensor_wire, topics
from ..recording.tap import PublisherTap, tapped


def world_input(part: str, with_covariance: bool) -> str:
    """The input the world publishes a part on: the part's one input; for relative positions the one
    with the covariance or the one without."""
    names = [n for n, inp in INPUTS.items() if inp.part == part]
    if len(names) > 1:
        names = [n for n in names if (INPUTS[n].noise == "covariance") == with_covariance]
    return names[0]


class SimulatedSensors:
    """Publishes the world's measurements of each tick as the agents' sensor inputs."""

    def __init__(self, node: Any, scenario: Scenario, seed: int, *, qos: Any, tap: PublisherTap | None,
                 peer_frame: str, relative_covariance: bool, max_range: float, now_ns: Callable[[], int]) -> None:
        self.scenario, self.seed, self.now_ns = scenario, seed, now_ns
        d = scenario.d
        e = scenario.directed_edges
        if max_range <= 0:
            lengths = np.linalg.norm(scenario.positions[e[:, 1]] - scenario.positions[e[:, 0]], axis=1)
            max_range = max(1.0, 2.0 * float(lengths.max(initial=0.0)))
        self.max_range = max_range
        frames = [PeerFrames(peer_frame, scenario.neighbors[i]) for i in range(scenario.n)]
        rel = topics.RELATIVE
        self._pubs: dict[tuple[int, str], Any] = {}
        #: per reading of a tick: (directed edge, components of z, publisher, input, frame, noise block)
        self.plan: list[tuple[int, slice, Any, str, str, np.ndarray]] = []
        for k, (i, j) in enumerate(e.tolist()):
            for part, sl in part_slices(scenario.models[k], d):
                name = world_input(part, relative_covariance)
                pub = self._pubs.get((i, name))
                if pub is None:
                    pub = self._pubs[(i, name)] = tapped(node.create_publisher(
                        sensor_wire.message_class(name), topics.sensor(rel, i, name), qos), tap)
                self.plan.append((k, sl, pub, name, frames[i].frame(j), scenario.noise_cov[k][sl, sl].copy()))
        self.published = 0

    def publish_tick(self, k: int) -> None:
        """The readings of tick ``k``, all stamped now."""
        z = meas.generate_step(self.scenario, self.seed, k)
        stamp = self.now_ns()
        for edge, sl, pub, name, frame, cov in self.plan:
            pub.publish(sensor_wire.encode(name, stamp, frame, z[edge, sl], cov, self.max_range))
            self.published += 1
