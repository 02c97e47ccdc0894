"""Readings wait for the neighbours (dmsmd_ros/core/pooled_neighbours.py).

docs/sensors.md's UWB team (three wall beacons as anchor agents, three robots ranging to every beacon and
to each other) started as on real machines: the beacons' agents come up some steps after the robots'.
The robots' readings arrive from the start.  Applied before any beacon's marginal has been pooled, they
fold the robots' beliefs: each ends metres from the truth with a standard deviation of centimetres.
Withheld until every neighbour's marginal has been pooled once, the robots end where the batch run with
every message from step 0 ends.  Readings: the true distance plus N(0, 0.1²), two per edge and step.
"""

from __future__ import annotations

from pathlib import Path

import numpy as np
import pytest

from dmsmd_ros.core.algorithms import ALGORITHMS
from dmsmd_ros.core.gaussian import marginal_moments
from dmsmd_ros.core.measurements import Measurement
from dmsmd_ros.core.pooled_neighbours import PooledNeighbours
from dmsmd_ros.core.referenced_readings import referenced
from dmsmd_ros.core.scenario import load_scenario
from dmsmd_ros.core.simulation import agent_contexts, route, simulate_windows

SC = load_scenario(Path(__file__).resolve().parents[1] / "scenarios" / "uwb_team.yaml")
ROBOTS = (3, 4, 5)
STEPS = 30


def readings(t: int, rng: np.random.Generator) -> list[list[Measurement]]:
    """Every robot's range readings of step t: two of each neighbour."""
    pos = np.asarray(SC.positions, dtype=float)
    rows: list[list[Measurement]] = [[] for _ in range(SC.n)]
    for i in ROBOTS:
        for j in SC.neighbors[i]:
            for _ in range(2):
                r = float(np.linalg.norm(pos[j] - pos[i]) + 0.1 * rng.standard_normal())
                rows[i].append(Measurement(i, int(j), t, np.array([r]), np.array([[0.01]]), "range"))
    return rows


def run(late_steps: int, wait: bool, seed: int = 0):
    """The marginal algorithm's phases, per agent, with the beacons (anchors) up from step ``late_steps``:
    before it no marginal goes to or comes from them.  ``wait``: each agent's readings pass its
    :class:`PooledNeighbours`, then :func:`referenced` (as the agent node's do); else all are applied.
    Returns the robots' errors (m), their standard deviations and how many readings the gate withheld."""
    rng = np.random.default_rng(seed)
    alg = ALGORITHMS["marginal"]
    ctxs = agent_contexts(SC)
    gates = [PooledNeighbours(c.neighbors) for c in ctxs]
    pairs = [alg.init(c) for c in ctxs]
    states, outboxes = [p[0] for p in pairs], [p[1] for p in pairs]
    anchors = set(SC.anchors)
    withheld = 0
    for t in range(STEPS):
        inboxes = route(outboxes, SC.n)
        if t < late_steps:
            inboxes = [{} if i in anchors else {j: m for j, m in box.items() if j not in anchors}
                       for i, box in enumerate(inboxes)]
        pairs = [alg.combine(c, states[i], inboxes[i]) for i, c in enumerate(ctxs)]
        states = [p[0] for p in pairs]
        for i in range(SC.n):
            gates[i].pooled(inboxes[i])
        rows = readings(t, rng)
        if wait:
            admitted = [gates[i].admit(rows[i]) for i in range(SC.n)]
            rows = [a for a, _ in admitted]
            withheld += sum(n for _, n in admitted)
            rows = [referenced(alg.estimate(c, states[i]), rows[i])[0] for i, c in enumerate(ctxs)]
        pairs = [alg.adapt(c, states[i], rows[i]) for i, c in enumerate(ctxs)]
        states, outboxes = [p[0] for p in pairs], [p[1] for p in pairs]
    if SC.pooling.estimate == "pooled":  # the scenario's reading: after the pooling of the last step's messages
        inboxes = route(outboxes, SC.n)
        states = [alg.combine(c, states[i], inboxes[i])[0] for i, c in enumerate(ctxs)]
    errors, sds = [], []
    for i in ROBOTS:
        mu, cov = marginal_moments(alg.estimate(ctxs[i], states[i]), i)
        errors.append(float(np.linalg.norm(mu - np.asarray(SC.positions[i]))))
        sds.append(float(np.sqrt(np.trace(cov) / 2)))
    return np.array(errors), np.array(sds), withheld


def test_the_gate_admits_nothing_until_every_neighbour_was_pooled_once():
    gate = PooledNeighbours([0, 4, 7])
    assert gate.admit(["a", "b"]) == ([], 2) and not gate.ready
    gate.pooled([0, 7])
    assert gate.admit(["a"]) == ([], 1) and gate.missing == {4}
    gate.pooled([4])
    assert gate.ready and gate.admit(["a", "b"]) == (["a", "b"], 0)
    gate.pooled([])  # a later step without messages: still ready (a neighbour's silence is the timeouts' matter)
    assert gate.admit(["c"]) == (["c"], 0)


def test_with_every_message_from_step_0_nothing_is_withheld_and_the_run_is_the_batch_run():
    errors, _, withheld = run(0, wait=True)
    assert withheld == 0
    rng = np.random.default_rng(0)
    windows = [readings(t, rng) for t in range(STEPS)]
    batch = simulate_windows(SC, "marginal", windows)
    for k, i in enumerate(ROBOTS):
        mu, _ = marginal_moments(batch.final[i], i)
        assert abs(float(np.linalg.norm(mu - np.asarray(SC.positions[i]))) - errors[k]) < 1e-9
    assert errors.max() < 0.05


@pytest.mark.parametrize("late_steps", [3, 8])
def test_readings_wait_for_the_late_beacons(late_steps):
    folded, folded_sd, _ = run(late_steps, wait=False)
    # the failure this guards against: metres off, centimetres of standard deviation
    assert folded.max() > 1.0 and folded_sd.max() < 0.05, (folded, folded_sd)
    errors, sds, withheld = run(late_steps, wait=True)
    assert withheld == late_steps * 2 * sum(len(SC.neighbors[i]) for i in ROBOTS)
    assert errors.max() < 0.1 and (errors < 4 * sds + 0.02).all(), (errors, sds)


def early_windows(early: tuple[int, ...], lead: int, seed: int) -> list[list[list[Measurement]]]:
    """Every robot's readings of each step; in the first ``lead`` steps only the robots ``early`` have any
    (their windows closed with readings in them; the others' drivers or agents were not up yet)."""
    rng = np.random.default_rng(seed)
    windows = []
    for t in range(STEPS):
        rows = readings(t, rng)
        if t < lead:
            rows = [r if i in early else [] for i, r in enumerate(rows)]
        windows.append(rows)
    return windows


def robot_errors(windows) -> tuple[np.ndarray, np.ndarray]:
    batch = simulate_windows(SC, "marginal", windows)
    moments = [marginal_moments(batch.final[i], i) for i in ROBOTS]
    errors = [float(np.linalg.norm(mu - np.asarray(SC.positions[i]))) for i, (mu, _) in zip(ROBOTS, moments)]
    return np.array(errors), np.array([float(np.sqrt(np.trace(cov) / 2)) for _, cov in moments])


# (robots with readings first, steps ahead, seed): robot 5 alone one or three steps ahead, robots 4 and 5
# two steps ahead — each folds robots 3 and 4 without the rule of core/referenced_readings.py
FOLDING = [((5,), 1, 1), ((5,), 3, 0), ((4, 5), 2, 6)]


@pytest.mark.parametrize(("early", "lead", "seed"), [*FOLDING, ((3,), 1, 2), ((4,), 1, 3), ((3, 4), 1, 5)])
def test_one_robot_reading_a_step_before_the_others_does_not_fold_them(early, lead, seed):
    errors, sds = robot_errors(early_windows(early, lead, seed))
    assert errors.max() < 0.1 and (errors < 4 * sds + 0.02).all(), (errors, sds)


@pytest.mark.parametrize(("early", "lead", "seed"), FOLDING)
def test_without_the_reference_rule_the_early_readings_fold_the_robots(early, lead, seed, monkeypatch):
    monkeypatch.setattr("dmsmd_ros.core.simulation.referenced", lambda belief, rows: (list(rows), 0))
    folded, folded_sd = robot_errors(early_windows(early, lead, seed))
    assert folded.max() > 1.0 and folded_sd.max() < 0.05, (folded, folded_sd)
