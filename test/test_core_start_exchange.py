"""The start's exchange before step 0 (core/start_exchange.py): the agents' tables, flooded over one-hop
messages, give the batch's averages bit for bit, and the start's rule on them the batch's start."""

from __future__ import annotations

import numpy as np
import pytest

from dmsmd_ros.core import initialization, layouts
from dmsmd_ros.core import measurements as meas
from dmsmd_ros.core.scenario import make_scenario
from dmsmd_ros.core.start_exchange import Flood, StartMeans, flood_rounds, observed_edges, prefixes, start_steps


def test_the_prefixes_are_the_steps_the_start_may_double_to():
    assert prefixes(200) == (5, 10, 20, 40, 80, 160)
    assert prefixes(12) == (5, 10, 12)
    assert prefixes(3) == (3,)
    assert start_steps(0) == 160 and start_steps(30) == 30 and start_steps(1000) == 160


def _flood(sc, z):
    """Every agent's Flood, by synchronous rounds: each forwards to its neighbours what it learned the round
    before.  Returns the floods and the rounds until every agent held every table."""
    k = start_steps(len(z))
    floods = [Flood(sc, i, k) for i in range(sc.n)]
    for i, f in enumerate(floods):
        f.hold_own(z[:k, observed_edges(sc, i)])
    news = [{i: f.tables[i]} for i, f in enumerate(floods)]
    rounds = 0
    while not all(f.complete for f in floods):
        rounds += 1
        inbox: list[dict[int, np.ndarray]] = [{} for _ in range(sc.n)]
        for i, new in enumerate(news):
            for j in sc.neighbors[i]:
                assert all(floods[j].problem(a, t) is None for a, t in new.items())
                inbox[j].update(new)
        news = [{a: inbox[j][a] for a in floods[j].merge(inbox[j])} for j in range(sc.n)]
    return floods, rounds


def test_the_flooded_tables_give_the_batch_averages_and_its_start():
    sc = layouts.make(layouts.CORRIDOR20, 3)
    z = meas.generate(sc, 3, 60)
    floods, rounds = _flood(sc, z)
    assert rounds == flood_rounds(sc) > 2  # the graph's diameter: a corridor is long
    batch = StartMeans.from_measurements(sc, z)
    for f in floods[:: 7]:
        for s in prefixes(60):
            assert np.array_equal(f.means().mean(s), batch.mean(s))
    # the batch's averages are those of the whole arrays (the tables change nothing)
    np.testing.assert_allclose(batch.mean(40), z[:40].mean(axis=0), rtol=0, atol=1e-12)
    a = initialization.multilateration(sc, floods[5].means())
    b = initialization.multilateration(sc, z)
    assert np.array_equal(a.positions, b.positions) and np.array_equal(a.spread, b.spread)


def test_mixed_measurements_average_their_angles_the_same_way():
    sc = layouts.make(layouts.MIXED40, 2)
    z = meas.generate(sc, 2, 12)
    floods, _ = _flood(sc, z)
    batch = StartMeans.from_measurements(sc, z)
    assert all(np.array_equal(floods[0].means().mean(s), batch.mean(s)) for s in prefixes(12))


def test_a_table_of_the_wrong_shape_or_values_is_refused():
    sc = make_scenario("geometric", 10, seed=4, measurement={"model": "range", "sigma": 0.1}, anchors=[0, 1, 2])
    f = Flood(sc, 0, 20)
    k = sc.neighbors[0][0]
    good = np.ones((len(prefixes(20)), len(observed_edges(sc, k)), sc.z_width))
    assert f.problem(k, good) is None
    assert "shape" in f.problem(k, good[:, :1])
    bad = good.copy()
    bad[0, 0, 0] = np.nan
    assert "finite" in f.problem(k, bad)
    assert "not in the scenario" in f.problem(sc.n, good)
    assert not f.complete
    try:
        f.means()
    except ValueError as exc:
        assert "tables" in str(exc)
    else:
        raise AssertionError("an incomplete flood has no averages")


def test_an_agents_own_fold_test_is_the_batch_test_under_its_own_belief():
    """core/fold_test.agent_test on a belief whose pairs are the agents' own estimates side by side gives
    the batch's per-agent statistic (own_estimate_test)."""
    from dmsmd_ros.core import fold_test

    sc = make_scenario("geometric", 10, seed=4, measurement={"model": "range", "sigma": 0.1}, anchors=[0, 1, 2])
    z = meas.generate(sc, 1, 30)
    rng = np.random.default_rng(0)
    means = sc.positions + 0.05 * rng.standard_normal(sc.positions.shape)
    covs = np.array([np.diag(rng.uniform(1e-4, 1e-2, 2)) for _ in range(sc.n)])
    batch = fold_test.own_estimate_test(sc, z, means, covs)
    for i in (3, 7):
        ids = (i, *sc.neighbors[i])
        mu = np.concatenate([means[k] for k in ids])
        cov = np.zeros((2 * len(ids), 2 * len(ids)))
        for s, k in enumerate(ids):
            cov[2 * s : 2 * s + 2, 2 * s : 2 * s + 2] = covs[k]
        own = fold_test.agent_test(sc, i, z[:, observed_edges(sc, i)], ids, mu, cov)
        assert own.statistic[0] == pytest.approx(batch.statistic[i], rel=1e-12) and own.dof[0] == batch.dof[i]
