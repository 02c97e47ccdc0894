"""Agents on sensor readings (input: sensors): the world publishes its measurements as standard stamped messages
(output: sensors), the run is recorded, and the estimates equal the batch simulator run on the same readings in
the same windows, which the test takes from the recording (each estimate's stamp is the end of the windows its
step applied: core/reading_windows.py) — every agent, every step, 1e-9."""

from __future__ import annotations

import re
import subprocess
from collections import Counter

import numpy as np
import pytest
from rclpy.node import Node
from rclpy.serialization import serialize_message
from rosutil import REPO, executable, sourced_env, unique_namespace

from dmsmd_ros.core import limits
from dmsmd_ros.core.gaussian import InfoGaussian, marginal_moments, mean
from dmsmd_ros.core.gvi import GviOptions
from dmsmd_ros.core.reading_windows import ReadingWindows
from dmsmd_ros.core.scenario import Prior, load_scenario, make_scenario
from dmsmd_ros.core.simulation import simulate_windows
from dmsmd_ros.report.recording import read_recording
from dmsmd_ros.report.sensor_steps import SensorConfig, agent_steps, recorded_steps
from dmsmd_ros.ros.interfaces import qos, sensor_wire, topics
from dmsmd_ros.ros.interfaces.msg_types import Range
from dmsmd_ros.ros.localization.driver import run_simulation
from dmsmd_ros.ros.recording.driver_recording import recorder_factory_for

pytestmark = pytest.mark.ros

#: a generous latency: in one process a reading can wait behind every agent's step before it is delivered, and
#: a reading that comes after its window was applied (rejected as stamp_late) would leave the agent's windows
#: different from the recording's; windows of 0.3 s hold several of the world's ticks (20 Hz) even when a loaded
#: machine slows the one process's timer down
SENSOR_PARAMETERS = {"latency": 1.5, "window": 0.3, "timeout": 60.0}


def scenario(name: str):
    if name == "ring8":
        return make_scenario("ring", 8, noise=1.0, seed=4)
    if name == "range8":
        return make_scenario("circulant_1_2", 8, anchors=[0, 3, 5], measurement={"model": "range", "sigma": 0.1},
                             prior=Prior(mean="centroid"), gvi=GviOptions(iterations=3), name="range8")
    if name == "range_bearing6":
        return make_scenario("ring", 6, anchors=[0], measurement={"model": "range_bearing", "sigma_range": 0.2,
                                                                  "sigma_bearing": 0.05},
                             prior=Prior(mean="centroid"), name="rb6")
    return load_scenario(REPO / "scenarios" / f"{name}.yaml")


def recorded_sensor_run(tmp_path, sc, algorithm: str, steps: int, *, world: dict | None = None,
                        agents: dict | None = None, extra_nodes: list | None = None, ns: str | None = None):
    ns = ns or unique_namespace("sensors")
    path = tmp_path / "run.mcap"
    factory = recorder_factory_for(path, ns)
    res = run_simulation(sc, algorithm, steps, seed=5, namespace=ns, sensors=True, collect_history=True,
                         recorder_factory=factory, agent_parameters={**SENSOR_PARAMETERS, **(agents or {})},
                         world_parameters=world, stall_timeout=120,
                         extra_nodes=extra_nodes)
    return res, read_recording(path)


@pytest.mark.parametrize("name, algorithm, world", [
    ("ring8", "marginal", None),
    ("ring8", "gabp", {"relative_covariance": True}),
    ("range8", "marginal", None),
    ("range_bearing6", "full", {"rate": 35.0}),
])
def test_a_recorded_sensor_run_equals_the_batch_run_of_its_windows(tmp_path, name, algorithm, world):
    sc = scenario(name)
    steps = 15
    res, rec = recorded_sensor_run(tmp_path, sc, algorithm, steps, world=world)
    rejected = [{k: v for k, v in s.items() if k.startswith("rejected.")} for s in res.status]
    assert all(int(s["rejected_total"]) == 0 for s in res.status), rejected
    assert_equals_the_batch_run_of_the_recorded_windows(sc, algorithm, steps, res, rec)


def assert_equals_the_batch_run_of_the_recorded_windows(sc, algorithm, steps, res, rec, windows=None):
    """Every agent's estimate of every step (its history and its recorded estimate topic) is the batch
    simulator's on the readings the recording holds, in the windows the estimates' stamps bound (or on
    ``windows[t][i]`` when given)."""
    assert rec.complete and res.steps == steps and res.timeouts == 0
    if windows is None:
        windows, left_out, stopped = recorded_steps(rec)
        assert stopped == "" and not left_out
    assert len(windows) == steps
    counts = [[len(windows[t][i]) for t in range(steps)] for i in range(sc.n)]
    for i, st in enumerate(res.status):  # the rows of the recording are exactly what each agent applied or
        # withheld (ranges and bearings of neighbours not yet placed: the batch run withholds the same)
        assert sum(counts[i]) == int(st["readings_applied"]) + int(st.get("readings_withheld", 0)), (i, counts[i], st)
        assert int(st["readings_applied"]) > steps, (i, st)
    # a step takes what the windows closed since the step before hold: several readings of a peer, or none
    per_peer = [len([m for m in windows[t][i] if m.target == sc.neighbors[i][0]]) for t in range(steps)
                for i in range(sc.n)]
    assert max(per_peer) >= 2
    batch = simulate_windows(sc, algorithm, windows)
    for i in range(sc.n):
        assert len(res.history[i]) == steps + 1 and len(rec.estimates[i]) == steps + 1
        for t in range(steps + 1):
            g = res.history[i][t]
            info = batch.trace.infos[i][t]
            np.testing.assert_allclose(g.info, info, rtol=0, atol=1e-9 * np.abs(info).max())
            np.testing.assert_allclose(mean(g), batch.trace.means[i][t], rtol=0, atol=1e-9)
    assert_recorded_estimates_equal(sc, batch, rec, steps)


def assert_recorded_estimates_equal(sc, batch, rec, steps: int) -> None:
    """What every agent's estimate topic carried (recorded), every step: the batch run's own position and
    covariance, to 1e-9."""
    for i in range(sc.n):
        est = sorted(rec.estimates[i], key=lambda e: e.log_ns)
        assert len(est) == steps + 1, (i, len(est))
        for t in range(steps + 1):
            info = batch.trace.infos[i][t]
            g = InfoGaussian(batch.trace.var_ids[i], info, info @ batch.trace.means[i][t].ravel(), sc.d)
            mu, cov = marginal_moments(g, i)
            np.testing.assert_allclose(est[t].mean, mu, rtol=0, atol=1e-9)
            np.testing.assert_allclose(est[t].cov, cov, rtol=0, atol=1e-9 * max(1.0, np.abs(cov).max()))


class BadReadings(Node):
    """Publishes :data:`BAD_KINDS` range readings into agent ``target`` (``REPEATS`` of each kind a tick
    once the agent listens).  Its publisher is not tapped: the recording holds only the world's
    genuine readings, so the agent's estimates must still equal the batch run of the recording."""

    def __init__(self, context, ns: str, target: int, neighbour: int, non_neighbour: int) -> None:
        super().__init__("bad_readings", namespace=ns, context=context, start_parameter_services=False,
                         enable_rosout=False)
        self.pub = self.create_publisher(Range, topics.sensor(topics.RELATIVE, target, "range"), qos.data_profile(200))
        self.neighbour, self.non_neighbour = neighbour, non_neighbour
        self.sent: Counter[str] = Counter()
        self.queue = [kind for kind in BAD_KINDS for _ in range(REPEATS)]
        self.create_timer(0.01, self._tick)

    def _reading(self, stamp_ns: int, frame: str, r: float, lo: float = 0.0, hi: float = 50.0,
                 variance: float = 0.0) -> Range:
        m = Range()
        m.header.stamp.sec, m.header.stamp.nanosec = divmod(stamp_ns, 1_000_000_000)
        m.header.frame_id = frame
        m.min_range, m.max_range, m.range, m.variance = lo, hi, r, variance
        return m

    def _tick(self) -> None:
        if not self.queue or self.pub.get_subscription_count() == 0:
            return
        for _ in range(REPEATS):
            self._send(self.queue.pop())

    def _send(self, kind: str) -> None:
        now = self.get_clock().now().nanoseconds
        peer = f"agent_{self.neighbour}"
        msg: Range | bytes = {
            "non_finite": lambda: self._reading(now, peer, float("nan")),
            "measurement_limits": lambda: self._reading(now, peer, -1.0),  # a negative range
            "range_fields": lambda: self._reading(now, peer, 1.0, lo=5.0, hi=2.0),
            "out_of_range": lambda: self._reading(now, peer, 60.0),  # beyond its max_range 50
            "not_neighbor": lambda: self._reading(now, f"agent_{self.non_neighbour}", 1.0),
            "unknown_frame": lambda: self._reading(now, "uwb_99", 1.0),
            "noise_limits": lambda: self._reading(now, peer, 1.0, variance=-1.0),
            "stamp_stale": lambda: self._reading(now - 100 * 10**9, peer, 1.0),  # max_reading_age 10 s
            "stamp_future": lambda: self._reading(now + 100 * 10**9, peer, 1.0),  # max_clock_skew 0.5 s
            "oversized": lambda: self._reading(now, "x" * 400, 1.0),
            "malformed": lambda: b"\x00\x01\x00\x00\x07\x00",
        }[kind]()
        self.pub.publish(msg)
        self.sent[kind] += 1


#: what BadReadings sends -> the reason the agent counts
BAD_KINDS = {"non_finite": "non_finite", "measurement_limits": "measurement_limits", "range_fields": "range_fields",
             "out_of_range": "out_of_range", "not_neighbor": "not_neighbor", "unknown_frame": "not_neighbor",
             "noise_limits": "noise_limits", "stamp_stale": "stamp_stale", "stamp_future": "stamp_future",
             "oversized": "oversized", "malformed": "malformed"}
REPEATS = 4


def test_bad_readings_are_rejected_by_reason_and_leave_the_estimates_untouched(tmp_path):
    sc = scenario("range8")
    target = 0
    neighbour = sc.neighbors[target][0]
    non_neighbour = next(j for j in range(sc.n) if j != target and j not in sc.neighbors[target])
    injected: list[BadReadings] = []

    def make(context, _scenario, _ticker):
        injected.append(BadReadings(context, ns, target, neighbour, non_neighbour))
        return injected[0]

    steps = 15
    ns = unique_namespace("bad_readings")
    res, rec = recorded_sensor_run(tmp_path, sc, "marginal", steps, extra_nodes=[make], ns=ns)
    bad = injected[0]
    assert not bad.queue, "the run ended before every bad reading was sent"
    expected = Counter()
    for kind, n in bad.sent.items():
        expected[BAD_KINDS[kind]] += n
    st = res.status[target]
    rejected = {k.split(".", 1)[1]: int(v) for k, v in st.items() if k.startswith("rejected.")}
    assert rejected == dict(expected) and int(st["rejected_total"]) == len(BAD_KINDS) * REPEATS
    assert all(int(s["rejected_total"]) == 0 for i, s in enumerate(res.status) if i != target)
    assert_equals_the_batch_run_of_the_recorded_windows(sc, "marginal", steps, res, rec)


def test_simulate_sensors_runs_the_agents_on_the_worlds_sensor_messages(tmp_path):
    """``simulate --sensors`` (docs/sensors.md): the world publishes stamped readings, every agent takes them in
    windows of its clock, and the recorded estimates are the batch run of the recorded windows, to 1e-9."""
    env = sourced_env()
    steps, out = 12, tmp_path / "run.mcap"
    run = subprocess.run([executable("simulate", env), "--scenario", "uwb_team", "--sensors", "--steps", str(steps),
                          "--record", str(out), "--no-progress", "--namespace", unique_namespace("simulate_sensors")],
                         env=env, capture_output=True, text=True, timeout=300, cwd=tmp_path)
    assert run.returncode == 0, run.stdout[-2000:] + run.stderr[-3000:]
    assert f"{steps} steps, seed 0, on sensor messages" in run.stdout, run.stdout
    lines = run.stdout.splitlines()
    row = lines[next(k for k, line in enumerate(lines) if line.startswith("---")) + 1]
    # algorithm, steps, error, gap, MAP error, consensus gap, bytes, steps/s, rejected, timeouts
    cells = row.split()
    assert cells[1] == str(steps) and cells[3] == "-" and cells[4] == "-" and cells[8:] == ["0", "0"], row
    # taken: accepted, some still waiting for a window when the run ended; the steps' windows hold the others
    taken, applied, withheld = map(int, re.search(r"readings: (\d+) taken, (\d+) applied, (\d+) withheld",
                                                  run.stdout).groups())
    rec = read_recording(out)
    windows, left_out, stopped = recorded_steps(rec)
    assert stopped == "" and not left_out and len(windows) == steps
    assert sum(len(w) for step in windows for w in step) == applied + withheld <= taken and applied > steps
    sc = rec.scenario
    assert all(v.get("input") == "sensors" for i in range(sc.n) for _, _, v in rec.status[i][-1:])
    assert_recorded_estimates_equal(sc, simulate_windows(sc, "marginal", windows), rec, steps)


class Flood(Node):
    """:data:`FLOOD` valid range readings of one neighbour into agent ``target``, every one stamped in one
    window of its clock (distinct stamps 20 us apart), from ``FLOOD_AFTER`` s after the node was made, in
    chunks of :data:`FLOOD_CHUNK`, the next once the node has read the last one back from the topic (so the
    agent, served by the same executor, reads each chunk before the next: DDS keeps at most 5,000 unread
    samples of a reader, whatever its depth).  The window starts ``FLOOD_AHEAD`` s after the first
    chunk, after the last one (``last_ns``): the world has not yet published a reading stamped in it, and the
    flood's first readings fill it (the readings of one writer arrive in order)."""

    def __init__(self, context, ns: str, sc, target: int, neighbour: int, window_ns: int) -> None:
        super().__init__("flood", namespace=ns, context=context, start_parameter_services=False, enable_rosout=False)
        self.pub = self.create_publisher(Range, topics.sensor(topics.RELATIVE, target, "range"),
                                         qos.data_profile(FLOOD + 100))
        pos = np.asarray(sc.positions, dtype=float)
        self.distance = float(np.linalg.norm(pos[neighbour] - pos[target]))
        self.frame, self.window_ns = f"agent_{neighbour}", window_ns
        self.rng = np.random.default_rng(3)
        self.start = self.get_clock().now().nanoseconds + round(FLOOD_AFTER * 1e9)
        #: the index of the flooded window, and its readings (made here, before the network spins)
        self.window = (self.start + round(FLOOD_AHEAD * 1e9)) // window_ns + 1
        self.readings = []
        for k in range(FLOOD):
            m = Range()
            m.header.stamp.sec, m.header.stamp.nanosec = divmod(self.window * window_ns + 20_000 * k, 10**9)
            m.header.frame_id = self.frame
            m.min_range, m.max_range, m.variance = 0.0, 50.0, 0.0
            m.range = self.distance + 0.1 * float(self.rng.standard_normal())
            self.readings.append(bytes(serialize_message(m)))
        self.sent = self.echoed = 0
        self.first_ns = self.last_ns = 0  # when the first and the last chunk were published
        self.create_subscription(Range, topics.sensor(topics.RELATIVE, target, "range"), self._echo,
                                 qos.data_profile(FLOOD + 100), raw=True)
        self._own = set(self.readings)
        self._timer = self.create_timer(0.02, self._tick)

    def _echo(self, raw: bytes) -> None:
        if raw in self._own:
            self.echoed += 1

    def _tick(self) -> None:
        now = self.get_clock().now().nanoseconds
        if now < self.start or self.pub.get_subscription_count() < 2 or self.echoed < self.sent:
            return
        self.first_ns = self.first_ns or now
        for raw in self.readings[self.sent:self.sent + FLOOD_CHUNK]:
            self.pub.publish(raw)
        self.sent = min(self.sent + FLOOD_CHUNK, FLOOD)
        if self.sent == FLOOD:
            self.last_ns = self.get_clock().now().nanoseconds
            self._timer.cancel()


#: readings of the flood, when it comes, and how far ahead of that its window starts (within max_clock_skew)
FLOOD, FLOOD_CHUNK, FLOOD_AFTER, FLOOD_AHEAD = 10_000, 1_000, 2.0, 6.0
#: the flooded agent: a long latency, since its 10,000 readings hold up the one executor (a genuine reading
#: behind them must still make its window); every reading reaches it (qos_depth); the flood's window ahead
FLOOD_PARAMETERS = {"latency": 5.0, "qos_depth": FLOOD + 5000, "max_clock_skew": 2 * FLOOD_AHEAD}


def test_ten_thousand_readings_in_one_window_keep_the_first_thousand_and_the_agent_keeps_up(
        tmp_path, capfd, monkeypatch):
    """10,000 readings stamped in one window of a running agent: the window keeps the first
    limits.MAX_READINGS_PER_WINDOW (the flood's first ones; the world's readings of that window come later
    and are rejected too), every other one is counted as window_full and logged once, the agent never holds
    more than the limit in that window, and it keeps stepping with its neighbours: every agent's estimate of
    every step is the batch run of the recorded readings with that window's readings replaced by the flood's
    first 1,000, to 1e-9."""
    sc = scenario("range8")
    target, neighbour = 1, 0  # agent 0 is an anchor: the flood's ranges of it are applied, not withheld
    assert neighbour in sc.neighbors[target] and neighbour in sc.anchors
    peak = {"window": 0, "pending": 0}
    add = ReadingWindows.add

    def counted_add(self, stamp_ns, key, item, now_ns):  # what the agents' windows hold, after every reading
        try:
            add(self, stamp_ns, key, item, now_ns)
        finally:
            window = self._windows.get(stamp_ns // self.window)
            peak["window"] = max(peak["window"], len(window) if window else 0)
            peak["pending"] = max(peak["pending"], self.pending)

    monkeypatch.setattr(ReadingWindows, "add", counted_add)
    floods: list[Flood] = []
    window_ns = round(SENSOR_PARAMETERS["window"] * 1e9)

    def make(context, scenario_, _ticker):
        floods.append(Flood(context, ns, scenario_, target, neighbour, window_ns))
        return floods[0]

    steps = 40
    ns = unique_namespace("flood")
    res, rec = recorded_sensor_run(tmp_path, sc, "marginal", steps, extra_nodes=[make], ns=ns, agents=FLOOD_PARAMETERS)
    log = capfd.readouterr().err
    flood = floods[0]
    assert flood.sent == FLOOD and flood.last_ns < flood.window * window_ns, (
        f"the flood took {(flood.last_ns - flood.first_ns) / 1e9:.1f} s, more than its window's {FLOOD_AHEAD} s ahead")
    # the world's readings of the target stamped in the flooded window came after the flood: rejected too
    def in_flood(raw: bytes, name: str = "range") -> bool:
        return sensor_wire.fields(name, raw).stamp_ns // window_ns == flood.window

    genuine = rec.readings[target]
    of_window = [(name, raw) for name, raw in genuine if in_flood(raw, name)]
    kept = limits.MAX_READINGS_PER_WINDOW
    print(f"flood: {FLOOD} readings in {(flood.last_ns - flood.first_ns) / 1e9:.2f} s, {len(of_window)} of the world's "
          f"in its window, peak {peak}")
    st = res.status[target]
    rejected = {k.split(".", 1)[1]: int(v) for k, v in st.items() if k.startswith("rejected.")}
    assert rejected == {"window_full": FLOOD - kept + len(of_window)}, rejected
    assert all(int(s["rejected_total"]) == 0 for i, s in enumerate(res.status) if i != target)
    assert len(re.findall(rf"\[[\w.]*agent_{target}\]: rejected a message from range \(window_full\)", log)) == 1
    # bounded: one window never held more than the limit, and no agent more than about the limit in all
    assert peak["window"] == kept and peak["pending"] < 2 * kept, peak
    # the estimates: the recorded readings, the flooded window holding the flood's first 1,000
    windows, left_out, stopped = recorded_steps(rec)
    assert stopped == "" and not left_out
    config = next(c for _, _, v in reversed(rec.status[target]) if (c := SensorConfig.of(v)))
    bounds = [e.stamp_ns for e in sorted(rec.estimates[target], key=lambda e: e.log_ns)]
    messages = [(name, raw) for name, raw in genuine if not in_flood(raw, name)] + [
        ("range", raw) for raw in flood.readings[:kept]]
    rows, lost = agent_steps(sc, target, config, messages, bounds)
    assert not lost and sum(len(r) for r in rows) == int(st["readings_applied"]) + int(st.get("readings_withheld", 0))
    flooded = next(t for t, r in enumerate(rows) if len(r) >= kept)
    assert flooded < steps - 5, (flooded, steps)  # steps after the flood, each with the world's readings
    assert all(len(rows[t]) > 0 for t in range(flooded + 1, steps))
    for t in range(steps):
        windows[t][target] = rows[t]
    assert_equals_the_batch_run_of_the_recorded_windows(sc, "marginal", steps, res, rec, windows)
