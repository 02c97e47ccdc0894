"""The start of nonlinear localization on networks nobody tuned it for, its reference and its fold test.

Layout families (core/layouts.py), the trilateration chain and its block search (core/trilateration.py),
the flip test of mixed networks (core/rigidity.py), the batch MAP that does not depend on the runs'
start (core/map_estimate.py) and the chi^2 test of an estimate's own residuals (core/fold_test.py).
"""

from __future__ import annotations

from collections import Counter
from dataclasses import replace

import numpy as np
import pytest

from dmsmd_ros.core import fold_test, initialization, layouts, network_cost, rigidity, trilateration
from dmsmd_ros.core import measurements as meas
from dmsmd_ros.core.map_estimate import batch_map, reference_scenario
from dmsmd_ros.core.scenario import Prior, Scenario, make_scenario, scenario_from_dict


def _exact(sc: Scenario) -> np.ndarray:
    """One step of noise-free measurements of ``sc``, ``(1, E, M)``."""
    e = sc.directed_edges
    z = np.zeros((1, len(e), sc.z_width))
    for model, ks in sc.model_groups:
        m = model.z_dim(sc.d)
        z[0, ks, :m] = model.predict(sc.positions[e[ks, 0]], sc.positions[e[ks, 1]])
    return z


def test_a_layout_is_drawn_from_its_seed_with_its_anchors_and_models():
    a, b = layouts.make(layouts.MIXED40, 3), layouts.make(layouts.MIXED40, 3)
    np.testing.assert_array_equal(a.positions, b.positions)
    assert a.edges == b.edges and a.models == b.models and len(a.anchors) == 4
    assert not np.array_equal(a.positions, layouts.make(layouts.MIXED40, 4).positions)
    lengths = np.linalg.norm(a.positions[a.directed_edges[:, 1]] - a.positions[a.directed_edges[:, 0]], axis=1)
    assert lengths.max() <= layouts.MIXED40.radius
    counts = Counter(a.models)  # bearings both ways on about 47 % of the edges, half of them with the range
    with_bearing = (counts["bearing"] + counts["range_bearing"]) / len(a.models)
    assert 0.3 < with_bearing < 0.65 and counts["bearing"] and counts["range_bearing"] and counts["range"]
    for k, (i, j) in enumerate(a.directed_edges.tolist()):  # both directions of an edge measure alike
        assert a.models[k] == a.models[a.edge_index[(j, i)]]
    corridor = layouts.make(layouts.CORRIDOR20, 0)
    extent = corridor.positions.max(axis=0) - corridor.positions.min(axis=0)
    assert extent[0] <= 40.0 and extent[1] <= 6.0 and set(corridor.models) == {"range"}
    anchors = corridor.positions[list(corridor.anchors)]  # two at each end of the strip
    ends = anchors[:, 0] < corridor.positions[:, 0].min() + 0.5 * extent[0]
    assert ends.sum() == 2


def test_own_minima_finds_both_mirror_images_and_one_with_a_third_range():
    """Agent 3 ranges to anchors 0 and 1 only: two minima of equal cost, mirrored across their line (a
    margin of 0: the chain does not place it on its own); with a range to anchor 2 one minimum is left
    that the data decide."""
    def site(edges):
        return scenario_from_dict({
            "dmsmd_scenario": 1, "name": "minima", "agents": 4, "dimension": 2, "edges": edges,
            "positions": [[0.0, 0.0], [10.0, 0.0], [5.0, 9.0], [5.0, 3.0]], "anchors": [0, 1, 2],
            "measurement": {"model": "range", "sigma": 0.1}})

    for edges, expected in (([[0, 3], [1, 3], [0, 1], [1, 2]], [[5.0, 3.0], [5.0, -3.0]]),
                            ([[0, 3], [1, 3], [2, 3], [0, 1]], [[5.0, 3.0]])):
        sc = site(edges)
        z_bar = _exact(sc)[0]
        e = sc.directed_edges
        ks = np.flatnonzero((e[:, 0] == 3) | (e[:, 1] == 3))
        other = np.where(e[ks, 0] == 3, e[ks, 1], e[ks, 0])
        group = np.zeros(len(e), dtype=int)

        def terms(pts, sc=sc, z_bar=z_bar, ks=ks, other=other, group=group):
            return trilateration.own_terms(sc, z_bar, 3, ks, sc.positions[other], pts, group)

        mins, costs, _ = trilateration.own_minima(terms, np.array([-5.0, -10.0]), np.array([15.0, 10.0]), 0.5)
        found = sorted(map(tuple, np.round(mins[costs < 1e-12], 6)), reverse=True)
        assert found == [tuple(p) for p in expected]
        if len(expected) == 1:  # any other minimum is far worse
            assert len(costs) == 1 or costs[1] > 1.0 / sc.noise_cov[0, 0, 0]


def test_the_chain_starts_a_corridor_that_the_previous_start_folds():
    """A 20-agent corridor (40 m x 6 m, anchors at the ends, sigma 0.3 m): the previous start (DV-distance,
    refinement, joint steps, single and pair reflections) leaves agents 16 and 17 mirrored across the
    strip, in a basin whose cost is far above the MAP's; the chain and its block search start in the
    MAP's basin (the batch MAP from the start is the MAP)."""
    sc = layouts.make(layouts.CORRIDOR20.with_options(prior=Prior(mean="multilateration")), 6)
    z = meas.generate(sc, 6, 500)
    best = batch_map(sc, z)
    old = initialization.multilateration(sc, z, chain=False).positions
    new = initialization.multilateration(sc, z)
    from_old, from_new = batch_map(sc, z, x0=old), batch_map(sc, z, x0=new.positions)
    assert from_old.cost - best.cost > 50.0  # a fold the data reject
    assert np.abs(from_new.positions - best.positions).max() < 1e-6
    assert np.linalg.norm(new.positions - best.positions, axis=1).max() < 1.0


def test_a_stuck_chain_places_first_the_agents_with_the_most_placed_neighbours():
    """60 agents, bearings on 30 % of the edges (a held-out layout, seed 105): the chain's front gets stuck
    with agents on two placed neighbours (two mirror images) and agents on one (a ring of equal minima).
    Placing the latter by the guess alone (here the anchors' centroid) put them, and every agent placed from
    them, up to 0.64 m off (with the start's path-length guess, 24 m); placing only the former first, the
    chain ends within 0.1 m of the truth everywhere, and every agent it placed by the stuck rule had two
    placed neighbours or more."""
    sc = layouts.make(replace(layouts.MIXED40, n=60, width=70.0, height=50.0, bearing_fraction=0.3), 105)
    z = meas.generate(sc, 105, 160)
    ranges = initialization.edge_ranges(sc, initialization.mean_measurements(sc, z[:5]))
    dist, hops, _ = initialization.dv_distance(sc, ranges)
    guess = np.broadcast_to(sc.anchor_positions.mean(axis=0), sc.positions.shape).copy()
    placed = trilateration.chain(sc, z, 5, 160, dist, hops, 0.15, float(np.nanmax(ranges)), guess,
                                 float(np.nanmedian(ranges)))
    assert placed.forced.any()  # the stuck rule was needed
    assert np.linalg.norm(placed.positions - sc.positions, axis=1).max() < 0.1
    assert all(len(placed.parents[i]) >= 2 for i in np.flatnonzero(placed.forced))


def test_the_start_ends_at_the_optimum_of_its_averaged_measurements():
    """A corridor bends softly (held at its ends): on ``corridor20`` seed 109 the start was left 0.14 m along
    such a bend, where further joint steps still lowered its cost by 2 (chi^2 units) and halved its error,
    and the runs stayed there (1.9x and 3.2x the MAP at T = 200).  The start's last joint steps go on until
    the cost stops falling: 200 more steps lower it by less than 0.1, and it is within 0.1 m of the truth."""
    sc = layouts.make(layouts.CORRIDOR20.with_options(prior=Prior(mean="multilateration")), 109)
    z = meas.generate(sc, 109, 200)
    init = initialization.multilateration(sc, z)
    z_bar = initialization.mean_measurements(sc, z[: init.steps])

    def cost(x: np.ndarray) -> float:
        return init.steps * network_cost.total_cost(sc, z_bar, x)

    further = network_cost.joint_refine(sc, z_bar, init.positions, steps=200)
    assert cost(init.positions) - cost(further) < 0.1
    free = [i for i in range(sc.n) if i not in sc.anchors]
    assert np.linalg.norm(init.positions[free] - sc.positions[free], axis=1).mean() < 0.1


def test_a_block_mirrored_back_is_taken_once_it_fits_its_surroundings():
    """Agent 16 of a corridor and the agent placed from it, on the wrong side of the line through the
    neighbours 16 was placed from (exact data, every placed agent a candidate): after the joint steps of
    the block's region the reflection back lowers the cost by far more than DECISIVE, and the search
    takes it (and no other)."""
    sc = layouts.make(layouts.CORRIDOR20, 6)
    z = np.repeat(_exact(sc), 40, axis=0)
    z_bar = z[0]
    ranges = initialization.edge_ranges(sc, z_bar)
    dist, hops, _ = initialization.dv_distance(sc, ranges)
    placed = trilateration.chain(sc, z, 40, 40, dist, hops, 0.3, float(np.nanmax(ranges)), sc.positions, 8.0)
    np.testing.assert_allclose(placed.positions, sc.positions, atol=1e-6)  # exact data: the truth
    parents = placed.parents[16]
    x = sc.positions.copy()
    a, b = trilateration.fitted_line(x[list(parents)])
    block = trilateration.downstream(placed, 16)
    x[block] = initialization.reflect(x[block], a, b)
    found = trilateration.block_search(sc, z, 40, 40, x, placed, recheck=np.inf)  # every agent a candidate
    assert [t[0] for t in found.taken] == [16] and found.taken[0][2] < -trilateration.DECISIVE
    np.testing.assert_allclose(found.positions, sc.positions, atol=1e-4)


def _with_model(sc: Scenario, pair: tuple[int, int], model: str, noise: list[float]) -> Scenario:
    """``sc`` with both directions of one edge measured by another model."""
    models = list(sc.models)
    cov = sc.noise_cov.copy()
    for i, j in (pair, pair[::-1]):
        k = sc.edge_index[(i, j)]
        models[k] = model
        cov[k] = np.eye(cov.shape[1])
        cov[k, : len(noise), : len(noise)] = np.diag(noise)
    return Scenario(n=sc.n, edges=sc.edges, positions=sc.positions, anchors=sc.anchors, noise_cov=cov,
                    models=tuple(models))


def test_a_mixed_network_with_a_block_on_two_ranges_is_not_well_posed():
    """Agents 12 and 23 of this mixed layout are measured by ranges only, and only from agents 6 and 26:
    the pair mirrored across the line through 6 and 26 fits every measurement.  The check names the
    block; a bearing on one of their edges removes the ambiguity."""
    sc = layouts.make(layouts.MIXED40, 7)
    well = rigidity.check(sc)
    assert well.identifiable and not well.ok and well.flips == ((12, 23),)
    assert any("mirrored" in w and "12, 23" in w for w in well.warnings(sc))
    z = _exact(sc)  # the mirror image fits as well: the same cost, exactly
    mirrored = sc.positions.copy()
    mirrored[[12, 23]] = initialization.reflect(mirrored[[12, 23]], sc.positions[6], sc.positions[26])
    e = sc.directed_edges
    cost = initialization.edge_costs(sc, z[0], mirrored[e[:, 0]], mirrored[e[:, 1]], np.arange(len(e))).sum()
    assert cost == pytest.approx(0.0, abs=1e-18)
    fixed = _with_model(sc, (6, 12), "range_bearing", [0.15**2, 0.03**2])
    assert rigidity.check(fixed).ok and not rigidity.check(fixed).flips


def test_the_map_reference_does_not_depend_on_the_runs_start_and_keeps_the_best_of_its_starts():
    """The measurement-derived prior of the runs is centred on their own start; the reference replaces it
    by the weak prior at the anchors' centroid, so the same measurements give the same MAP whatever the
    start.  Started also from a folded configuration it keeps the best cost and reports the rival."""
    sc = layouts.make(layouts.CORRIDOR20.with_options(prior=Prior(mean="multilateration")), 6)
    z = meas.generate(sc, 6, 200)
    centroid = sc.with_options(prior=Prior(mean="centroid"))
    assert reference_scenario(sc).prior.kind(sc.models) == "centroid"
    assert reference_scenario(centroid) is centroid
    a, b = batch_map(sc, z), batch_map(centroid, z)
    np.testing.assert_allclose(a.positions, b.positions, rtol=0, atol=1e-9)
    folded = initialization.multilateration(sc, z, chain=False).positions
    both = batch_map(sc, z, starts=[folded])
    alone = batch_map(sc, z, x0=folded)
    assert both.cost == pytest.approx(a.cost) and both.starts == 2
    assert alone.cost > a.cost and both.rival_cost == pytest.approx(alone.cost)


def test_a_folded_estimate_fails_the_residual_test_and_the_map_passes():
    """At the MAP of 200 steps every agent's own residuals are plausible; with a block of agents mirrored
    the agents whose edges cross the fold are flagged, and no agent far from it."""
    sc = layouts.make(layouts.MIXED40, 0)
    z = meas.generate(sc, 0, 200)
    best = batch_map(sc, z).positions
    covs = np.broadcast_to(1e-4 * np.eye(2), (sc.n, 2, 2))
    ok = fold_test.own_estimate_test(sc, z, best, covs)
    assert not ok.flagged and ok.window == 200 and ok.warning() is None
    assert ok.dof.sum() == sum(len(sc.neighbors[i]) for i in range(sc.n)) + Counter(sc.models)["range_bearing"]
    folded = best.copy()
    block = [5, 6]
    folded[block] = initialization.reflect(folded[block], best[25], best[25] + np.array([1.0, 0.3]))
    bad = fold_test.own_estimate_test(sc, z, folded, covs)
    assert set(block) <= set(bad.flagged)
    near = set(block).union(*(sc.neighbors[b] for b in block))
    assert set(bad.flagged) <= near
    assert "5, 6" in bad.warning("marginal")


def test_a_fold_spread_over_every_agent_passes_each_agents_test_and_fails_the_networks_fit():
    """Every free agent 1 cm from the MAP (a direction of its own): each agent's own residuals stay plausible
    under a 1 cm spread, but the network's goodness of fit (noise alone, every residual) rejects the whole;
    at the MAP it fits, and its statistic is the least-squares cost ``steps x sum_k r_k^T W_k r_k``."""
    sc = layouts.make(layouts.MIXED40, 0)
    z = meas.generate(sc, 0, 200)
    best = batch_map(sc, z).positions
    covs = np.broadcast_to(1e-4 * np.eye(2), (sc.n, 2, 2))
    fit = fold_test.network_fit(sc, z, best)
    assert not fit.flagged and fit.warning() is None and fit.window == 200
    assert fit.dof == sum(len(sc.neighbors[i]) for i in range(sc.n)) + Counter(sc.models)["range_bearing"]
    means = network_cost.mean_measurements(sc, z)
    assert fit.statistic == pytest.approx(200 * network_cost.total_cost(sc, means, best), rel=1e-9)
    u = np.random.default_rng(0).normal(size=best.shape)
    u /= np.linalg.norm(u, axis=1, keepdims=True)
    u[list(sc.anchors)] = 0.0
    spread = best + 0.01 * u
    assert not fold_test.own_estimate_test(sc, z, spread, covs).flagged
    bad = fold_test.network_fit(sc, z, spread)
    assert bad.flagged and "as a whole does not fit" in bad.warning("marginal")


def test_the_residual_test_holds_its_level_at_the_truth():
    """Estimates at the truth with the covariance of the MAP's noise: over many agents and seeds the
    fraction flagged is at most the level (here none of 4 x 40)."""
    flagged = 0
    for seed in range(4):
        sc = layouts.make(replace(layouts.MIXED40), seed)
        z = meas.generate(sc, seed, 100)
        test = fold_test.own_estimate_test(sc, z, sc.positions, np.zeros((sc.n, 2, 2)))
        flagged += len(test.flagged)
        assert np.all(test.p_value[test.dof > 0] > 0)
    assert flagged == 0


def test_an_agent_left_in_a_local_minimum_of_its_own_cost_moves_to_its_global_one():
    """trilateration.own_moves: with its neighbours in place, an agent put far off (where its own cost has
    another minimum or none) goes back to the lowest minimum of its own cost; from the truth nothing moves."""
    sc = make_scenario("geometric", 12, seed=5, measurement={"model": "range", "sigma": 0.1}, anchors=[0, 1, 2])
    z = meas.generate(sc, 5, 20)
    k = max(range(3, sc.n), key=lambda i: len(sc.neighbors[i]))  # the best-connected free agent
    assert not trilateration.own_moves(sc, z, 20, sc.positions.copy()).moved
    x = sc.positions.copy()
    x[k] += np.array([6.0, -5.0])
    found = trilateration.own_moves(sc, z, 20, x)
    assert [i for i, _ in found.moved][:1] == [k] and found.moved[0][1] > trilateration.DECISIVE
    assert np.linalg.norm(found.positions[k] - sc.positions[k]) < 0.2


def test_where_the_chain_got_stuck_the_start_keeps_the_stuck_rule_whose_start_costs_less():
    """The stuck rule decides between images the data did not separate, and neither rule is right on
    every layout (the most-placed rule fixed a 60-agent mixed layout and broke a 100-agent range layout,
    start 0.02 -> 4.7 m off): the start runs both and keeps the one of lower network cost."""
    sc = layouts.make(layouts.CORRIDOR20.with_options(prior=Prior(mean="multilateration")), 109)
    z = initialization.as_means(sc, meas.generate(sc, 109, 160))
    steps, max_steps = initialization.STEPS, initialization.MAX_STEPS
    z_bar = z.mean(steps)
    ranges = initialization.edge_ranges(sc, z_bar)
    dist, hops, _ = initialization.dv_distance(sc, ranges)
    guess = np.broadcast_to(sc.anchor_positions.mean(axis=0), sc.positions.shape).copy()
    radius = np.full(sc.n, np.inf)
    sig = float(np.sqrt(np.median(np.asarray(sc.noise_cov)[:, 0, 0])))
    floor = initialization.SPREAD_FLOOR * float(np.nanmedian(ranges))
    x, got_steps, _, _ = initialization._chained(sc, z, steps, max_steps, dist, hops, sig, ranges, guess, radius, floor)
    ends = []
    for most_placed in (True, False):
        placed = trilateration.chain(sc, z, steps, max_steps, dist, hops, sig, float(np.nanmax(ranges)), guess,
                                     float(np.nanmedian(ranges)), most_placed=most_placed)
        y = network_cost.joint_refine(sc, z.mean(placed.steps), placed.positions, radius=radius)
        ends.append((placed.forced.any(), trilateration.block_search(sc, z, placed.steps, max_steps, y, placed,
                                                                     radius, min_shift=floor)))
    assert ends[0][0]  # this layout's chain gets stuck: both rules are tried
    zb = z.mean(max(b.steps for _, b in ends))
    best = min((b for _, b in ends), key=lambda b: network_cost.total_cost(sc, zb, b.positions))
    np.testing.assert_array_equal(x, best.positions)
    assert got_steps == best.steps
