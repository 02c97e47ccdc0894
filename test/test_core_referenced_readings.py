"""Ranges and bearings of placed neighbours only (dmsmd_ros/core/referenced_readings.py).

The rule on beliefs built by hand, then on layouts of docs/sensors.md's UWB team that nobody tuned for:
the three robots at random places in the room (one of them at the common prior mean), one robot's
readings one or two steps before the others'.  Without the rule some of them keep a bias of 0.2-0.3 m
with a standard deviation of 0.02 m (the example's layout folds: test_core_pooled_neighbours.py); with it
every robot ends within 0.03 m.
"""

from __future__ import annotations

import dataclasses
from pathlib import Path

import numpy as np
import pytest

from dmsmd_ros.core.gaussian import InfoGaussian, marginal_moments
from dmsmd_ros.core.limits import REFERENCE_SEPARATION
from dmsmd_ros.core.measurements import Measurement
from dmsmd_ros.core.referenced_readings import referenced
from dmsmd_ros.core.scenario import load_scenario
from dmsmd_ros.core.simulation import simulate_windows

UWB = load_scenario(Path(__file__).resolve().parents[1] / "scenarios" / "uwb_team.yaml")
ROBOTS = (3, 4, 5)
STEPS = 30


def belief(means, sds) -> InfoGaussian:
    """Independent isotropic Gaussians over variables 0, 1 (observer 0)."""
    info = np.diag(np.repeat([1.0 / s**2 for s in sds], 2))
    return InfoGaussian((0, 1), info, info @ np.asarray(means, dtype=float).ravel())


def reading(model: str, z: list[float]) -> Measurement:
    return Measurement(0, 1, 0, np.array(z), np.eye(len(z)) * 0.01, model)


@pytest.mark.parametrize("model", ["range", "bearing"])
def test_a_range_or_bearing_of_an_unplaced_neighbour_is_withheld(model):
    rows = [reading(model, [1.0]), reading(model, [1.0])]
    # both at a common prior mean, ten metres wide: nothing to lean on
    assert referenced(belief([[4, 4], [4, 4]], [10, 10]), rows) == ([], 2)
    # the observer placed, the neighbour still at its prior: withheld too (the neighbour's own readings place it)
    assert referenced(belief([[7, 4], [4, 4]], [0.02, 10]), rows) == ([], 2)
    # the neighbour placed (an anchor, a robot its readings placed): applied, whatever the observer's spread
    kept, withheld = referenced(belief([[4, 4], [7, 4]], [10, 0.02]), rows)
    assert kept == rows and withheld == 0


def test_the_limit_is_the_neighbour_spread_against_the_distance():
    rows = [reading("range", [3.0])]
    s = 3.0 / REFERENCE_SEPARATION
    assert referenced(belief([[0, 0], [3, 0]], [1, s * 0.99]), rows)[1] == 0
    assert referenced(belief([[0, 0], [3, 0]], [1, s * 1.01]), rows)[1] == 1


def test_readings_that_fix_the_relative_position_or_name_an_absent_variable_are_applied():
    at_prior = belief([[4, 4], [4, 4]], [10, 10])
    rows = [reading("relative", [1.0, 0.0]), reading("range_bearing", [1.0, 0.3])]
    assert referenced(at_prior, rows) == (rows, 0)
    elsewhere = Measurement(0, 7, 0, np.array([1.0]), np.eye(1) * 0.01, "range")
    assert referenced(at_prior, [elsewhere]) == ([elsewhere], 0)


def layout(k: int):
    """The UWB team with its robots at random places of the 10 m room (k = 0: robot 4 at the prior mean)."""
    rng = np.random.default_rng(100 + k)
    pos = [list(p) for p in UWB.positions[:3]] + [list(rng.uniform(1.0, 9.0, 2)) for _ in ROBOTS]
    if k == 0:
        pos[4] = [4.0, 4.0]
    return dataclasses.replace(UWB, positions=tuple(tuple(p) for p in pos))


def windows(sc, early: tuple[int, ...], lead: int, seed: int):
    """Two ranges of each neighbour per robot and step (sigma 0.1 m); before step ``lead`` only robots
    ``early`` have readings."""
    rng = np.random.default_rng(seed)
    pos = np.asarray(sc.positions, dtype=float)
    out = []
    for t in range(STEPS):
        rows: list[list[Measurement]] = [[] for _ in range(sc.n)]
        for i in ROBOTS:
            for j in sc.neighbors[i]:
                for _ in range(2):
                    r = float(np.linalg.norm(pos[j] - pos[i]) + 0.1 * rng.standard_normal())
                    if t >= lead or i in early:
                        rows[i].append(Measurement(i, int(j), t, np.array([r]), np.array([[0.01]]), "range"))
        out.append(rows)
    return out


def errors_and_sds(sc, w) -> tuple[np.ndarray, np.ndarray]:
    final = simulate_windows(sc, "marginal", w, record="none").final
    moments = [marginal_moments(final[i], i) for i in ROBOTS]
    return (np.array([float(np.linalg.norm(mu - np.asarray(sc.positions[i]))) for i, (mu, _) in zip(ROBOTS, moments)]),
            np.array([float(np.sqrt(np.trace(cov) / 2)) for _, cov in moments]))


@pytest.mark.parametrize("k", range(6))
@pytest.mark.parametrize(("early", "lead"), [((), 0), ((5,), 1), ((3,), 1), ((3,), 2), ((4,), 1)])
def test_other_layouts_one_robot_ahead(k, early, lead):
    sc = layout(k)
    errors, sds = errors_and_sds(sc, windows(sc, early, lead, seed=k))
    assert errors.max() < 0.1 and (errors < 4 * sds + 0.03).all(), (errors, sds)


@pytest.mark.parametrize(("k", "early", "lead"), [(3, (3,), 2), (3, (3,), 1), (4, (5,), 1)])
def test_without_the_rule_these_layouts_keep_a_confident_bias(k, early, lead, monkeypatch):
    monkeypatch.setattr("dmsmd_ros.core.simulation.referenced", lambda belief, rows: (list(rows), 0))
    sc = layout(k)
    errors, sds = errors_and_sds(sc, windows(sc, early, lead, seed=k))
    assert errors.max() > 0.2 and (errors > 4 * sds + 0.03).any(), (errors, sds)
