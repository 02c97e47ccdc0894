"""Bad input never corrupts an estimate: >= 1000 malformed messages of every role into a running agent."""

from __future__ import annotations

import re
from collections import Counter

import numpy as np
import pytest
from fuzzer import SENSOR_KINDS, Fuzzer
from rosutil import unique_namespace
from test_ros_sensors import assert_equals_the_batch_run_of_the_recorded_windows, recorded_sensor_run, scenario

from dmsmd_ros.core.readings import Readings
from dmsmd_ros.core.scenario import make_scenario
from dmsmd_ros.ros.localization.driver import run_simulation

pytestmark = [pytest.mark.ros, pytest.mark.slow]

TARGET = 3


def test_fuzzed_agent_is_bit_identical_and_every_rejection_is_counted_and_logged_once(capfd):
    sc = make_scenario("ring", 8, noise=2.0)
    steps = 500
    params = {"qos_depth": 20000}  # keep every injected message: each one must be accounted for
    clean = run_simulation(sc, "marginal", steps, seed=2, namespace=unique_namespace("clean"), agent_parameters=params)
    fuzzers: list[Fuzzer] = []

    def make(context, scenario, ticker):
        # paced by the genuine traffic (3 injections per genuine message), not by the wall clock, so the
        # whole budget lands by about step 270 of 500 however fast the machine is
        fz = Fuzzer(context, ns, TARGET, list(scenario.neighbors[TARGET]), scenario.n, seed=11, per_genuine=3)
        fuzzers.append(fz)
        return fz

    ns = unique_namespace("fuzz")
    fuzzed = run_simulation(sc, "marginal", steps, seed=2, namespace=ns, agent_parameters=params,
                            extra_nodes=[make], stall_timeout=120)
    log = capfd.readouterr().err
    fz = fuzzers[0]
    assert fz.total == fz.limit  # all injected while the network was still running
    by_role = Counter(k.split(".")[0] for k in fz.sent.elements())
    assert by_role["marginal"] >= 1000 and by_role["measurements"] >= 1000, by_role
    assert set(k.split(".", 1)[1] for k in fz.sent if k.startswith("marginal.")) == set(
        __import__("fuzzer").MARGINAL_KINDS)
    assert set(k.split(".", 1)[1] for k in fz.sent if k.startswith("measurements.")) == set(
        __import__("fuzzer").MEASUREMENT_KINDS)
    # the estimate of every agent is bit-identical to the run without garbage
    assert clean.timeouts == 0 and fuzzed.timeouts == 0
    for a, b in zip(clean.final, fuzzed.final, strict=True):
        assert np.array_equal(a.info, b.info) and np.array_equal(a.eta, b.eta)
    # every injected message is accounted for: a rejection by reason, or a harmless repeat
    status = fuzzed.status[TARGET]
    rejected = {k.split(".", 1)[1]: int(v) for k, v in status.items() if k.startswith("rejected.")}
    harmless = int(status.get("measurements_stale", 0)) + int(status.get("measurements_repeated", 0))
    assert "internal" not in rejected and "step_failed" not in rejected, rejected
    assert sum(rejected.values()) + harmless == fz.total, (rejected, harmless, fz.total)
    for reason in ("malformed", "non_finite", "asymmetric", "indefinite", "variables", "sender_mismatch",
                   "receiver_mismatch", "stale", "future", "duplicate", "magnitude", "version", "algorithm",
                   "dimension", "not_neighbor", "oversized", "noise_limits", "implausible", "information_limits",
                   "measurement_limits", "model"):
        assert rejected.get(reason, 0) > 0, (reason, rejected)
    # logged once per reason and sender, not once per message
    lines = re.findall(r"\[[\w.]*agent_3\]: rejected a message from (\w+) \((\w+)\)", log)
    assert lines, log[-2000:]
    assert max(Counter(lines).values()) == 1, Counter(lines).most_common(3)
    assert len(lines) < 60
    # the other agents saw nothing of it
    assert all(int(s["rejected_total"]) == 0 for i, s in enumerate(fuzzed.status) if i != TARGET)


@pytest.mark.parametrize("name, algorithm, world, target, fuzzed", [
    ("range_bearing6", "full", {"rate": 35.0}, 3, ("range", "bearing")),  # sensor_msgs/Range, Vector3Stamped
    ("ring8", "marginal", None, 3, ("relative",)),  # PointStamped relative positions
    ("ring8", "gabp", {"relative_covariance": True}, 5, ("relative_covariance",)),  # PoseWithCovarianceStamped
])
def test_fuzzed_sensor_inputs_are_each_rejected_by_reason_and_the_estimates_are_the_genuine_readings(
        tmp_path, capfd, name, algorithm, world, target, fuzzed):
    """A running agent in ``input: sensors``: mutated copies of its genuine readings (fuzzer.SENSOR_KINDS) on
    its sensor topics.  Every copy is counted by its reason (and nothing else is rejected), each reason is
    logged once, the agent keeps stepping, and every agent's estimate of every step is the batch run of the
    recorded genuine readings in the recorded windows, to 1e-9 (the fuzzer's publisher is not recorded)."""
    sc = scenario(name)
    assert set(fuzzed) <= set(Readings(sc, target, {}).inputs)  # the inputs the agent subscribes to
    fuzzers: list[Fuzzer] = []

    def make(context, scenario_, _ticker):
        # paced by the genuine readings: one copy after each, so all land while the network runs
        fz = Fuzzer(context, ns, target, list(scenario_.neighbors[target]), scenario_.n, seed=13, per_genuine=1,
                    limit=3 * sum(len(SENSOR_KINDS[i]) for i in fuzzed), inputs=fuzzed, marginals=False)
        fuzzers.append(fz)
        return fz

    steps = 20
    ns = unique_namespace("fuzz_sensors")
    # qos_depth: every copy reaches the agent (each must be accounted for); max_reading_age: see fuzzer.LATE_NS
    res, rec = recorded_sensor_run(tmp_path, sc, algorithm, steps, world=world, extra_nodes=[make], ns=ns,
                                   agents={"qos_depth": 20000, "max_reading_age": 30.0})
    log = capfd.readouterr().err
    fz = fuzzers[0]
    assert fz.total == fz.limit, fz.total  # all injected while the network was still running
    kinds = {k.split(".", 1)[1] for k in fz.sent}
    assert kinds == {f"{i}.{k}" for i in fuzzed for k in SENSOR_KINDS[i]}, kinds
    # every copy counted by one of its kind's reasons; no genuine reading rejected
    st = res.status[target]
    rejected = Counter({k.split(".", 1)[1]: int(v) for k, v in st.items() if k.startswith("rejected.")})
    expected = fz.expected_reasons()
    certain = Counter()
    for reasons, n in expected.items():
        if len(reasons) == 1:
            certain[reasons[0]] += n
    assert not (certain - rejected), (certain, rejected)
    rest = rejected - certain
    either = {r for reasons in expected if len(reasons) > 1 for r in reasons}
    assert set(rest) <= either and sum(rest.values()) == sum(n for r, n in expected.items() if len(r) > 1), (
        rest, expected)
    assert int(st["rejected_total"]) == fz.total
    assert all(int(s["rejected_total"]) == 0 for i, s in enumerate(res.status) if i != target)
    # logged once per reason and input, not once per message
    lines = re.findall(rf"\[[\w.]*agent_{target}\]: rejected a message from (\w+) \((\w+)\)", log)
    assert lines and max(Counter(lines).values()) == 1, Counter(lines).most_common(3)
    # the agent kept stepping, and its estimates (every agent's) are those of the genuine readings
    assert_equals_the_batch_run_of_the_recorded_windows(sc, algorithm, steps, res, rec)
