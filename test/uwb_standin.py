"""A stand-in for the UWB drivers of docs/sensors.md: what a typical driver publishes, from a scenario's positions.

For each robot ``i`` of ``--robots`` it publishes on ``/robot_<i>/uwb/range`` (``sensor_msgs/Range``)
one reading of every scenario neighbour ``j`` at ``--rate`` Hz: ``header.frame_id`` ``uwb_<j>`` (the
remote radio's frame), stamped with the system clock, the true distance plus Gaussian noise of the
scenario's sigma (seeded), ``min_range`` 0.1, ``max_range`` 30, ``variance`` 0 (unknown, as most
drivers leave it).  It runs until it is stopped (SIGINT / SIGTERM).

    python test/uwb_standin.py scenarios/uwb_team.yaml --robots 3 4 5
"""

from __future__ import annotations

import argparse
import signal

import numpy as np
import rclpy
from rclpy.node import Node
from sensor_msgs.msg import Range

from dmsmd_ros.core.scenario import load_scenario


class UwbStandIn(Node):
    def __init__(self, scenario_path: str, robots: list[int], rate: float, seed: int) -> None:
        super().__init__("uwb_standin")
        sc = load_scenario(scenario_path)
        self.rng = np.random.default_rng(seed)
        self.pos = np.asarray(sc.positions, dtype=float)
        self.sigma = {(int(i), int(j)): float(np.sqrt(sc.noise_cov[k][0, 0]))
                      for k, (i, j) in enumerate(sc.directed_edges.tolist())}
        self.pairs = [(i, j) for i in robots for j in sc.neighbors[i]]
        self.pubs = {i: self.create_publisher(Range, f"/robot_{i}/uwb/range", 100) for i in robots}
        self.create_timer(1.0 / rate, self._tick)

    def _tick(self) -> None:
        stamp = self.get_clock().now().to_msg()
        for i, j in self.pairs:
            m = Range()
            m.header.stamp = stamp
            m.header.frame_id = f"uwb_{j}"
            m.radiation_type = Range.INFRARED
            m.field_of_view = float(2 * np.pi)
            m.min_range, m.max_range, m.variance = 0.1, 30.0, 0.0
            m.range = float(np.linalg.norm(self.pos[j] - self.pos[i]) + self.sigma[(i, j)] * self.rng.standard_normal())
            self.pubs[i].publish(m)


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("scenario")
    ap.add_argument("--robots", type=int, nargs="+", required=True)
    ap.add_argument("--rate", type=float, default=10.0)
    ap.add_argument("--seed", type=int, default=0)
    args = ap.parse_args()
    rclpy.init()
    node = UwbStandIn(args.scenario, args.robots, args.rate, args.seed)
    signal.signal(signal.SIGTERM, lambda *_: rclpy.try_shutdown())
    try:
        rclpy.spin(node)
    except (KeyboardInterrupt, rclpy.executors.ExternalShutdownException):
        pass
    finally:
        rclpy.try_shutdown()


if __name__ == "__main__":
    main()
