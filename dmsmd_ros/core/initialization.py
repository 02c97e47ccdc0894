"""Distributed multilateration: the prior mean a user would expect for range networks.

``prior: {mean: multilateration}`` places every free variable's prior at a position that the
agents compute *before* the first GVI step, by message passing on the communication graph, from
what each agent could know (docs/design.md §3 "Prior", §8):

* its **own** range measurements of its neighbours over the first ``steps`` steps, averaged
  (``range`` and ``range_bearing`` edges; ``relative`` edges give ``||z||``; bearing-only edges
  take part in the refinement only);
* the **anchors' positions**, which every agent already holds (:class:`AgentContext.anchors`);
* **neighbours' messages**: (1) *DV-distance* (Niculescu and Nath 2003): every agent keeps the
  shortest measured path length to each anchor, ``D_ia = min_j D_ja + r_ij`` with ``D_aa = 0``,
  exchanged with its neighbours until nothing changes (at most the diameter, ``|A|`` floats per
  message); each agent multilaterates its position from ``(p_a, D_ia)`` (linear least squares,
  then Gauss-Newton on ``sum_a (||x - p_a|| - D_ia)^2 / h_ia``, ``h`` the hop count);
  (2) *refinement*: ``rounds`` damped, step-limited Jacobi Gauss-Newton steps, agent i moving only its own
  position against its neighbours' current estimates (``d`` floats per message) with all its own
  measurements (every model), anchors fixed; then (2b) *joint steps* (:func:`joint_refine`):
  ``JOINT_STEPS`` Gauss-Newton steps of the whole network's cost, each solved by ``JOINT_ROUNDS``
  damped block-Jacobi rounds (``d`` floats per message), which move together a cluster of agents
  that the refinement leaves deformed (no single agent can improve it alone); (3) *reflections*
  (:func:`reflection_search`): gradient
  steps cannot undo a flip, an agent (or an agent and a neighbour) mirrored across the line through
  two of the agent's neighbours, so every agent tries those reflections on the measurements of the
  agents they move (a two-hop exchange) and takes a decisive one; a reflection the data cannot rule
  out is a *rival*, and while one remains the joint steps and the search run again on twice as many
  steps (``STEPS`` up to ``MAX_STEPS``).  Finally agent i's prior over ``X_i`` uses each
  neighbour's last estimate (one more message).  Full-state agents, whose ``X_i`` holds every
  position, need every agent's estimate: a flood of ``n d`` floats over the diameter.

An anchor variable keeps the weak ``prior.information`` (at its known position) for every agent
but its owner, whose strong anchor prior is unchanged.  The result also carries a **spread** per
agent: ``s_i`` = the refinement's whitened residual RMS of agent i's own measurements, times
``SPREAD_FACTOR`` and the range noise, floored at ``SPREAD_FLOOR`` times the median measured
range, and never less than the distance to a rival reflection.  The resolved prior puts
information ``1 / s_i^2`` (never less than ``prior.information``)
at the estimate: the expectations of the first GVI steps (paper eq. (gvi), docs/design.md §8) are then
taken over the region the initialization leaves open, not over a prior tens of metres wide, where
they are meaningless for ranges of a few metres (benchmarks/nonlinear.md, "Initialization").  The
measurements of the first ``steps`` steps (5 to 40) are thereby used twice, with at most ``1/s^2`` of
information: far below the ``sum_t alpha_t W`` that the run accumulates.
"""

from __future__ import annotations

from collections.abc import Callable
from dataclasses import dataclass, replace

import numpy as np

from . import trilateration
from .network_cost import (
    DECISIVE,
    JOINT_MESSAGES,
    MAX_STEP,
    RIVAL,
    edge_costs,
    edge_groups,
    edge_ranges,
    into_disc,
    joint_refine,
    mean_measurements,
    refine,
    reflect,
    total_cost,
)
from .scenario import Scenario
from .start_exchange import MAX_STEPS, STEPS, StartMeans, as_means

# STEPS, MAX_STEPS (:mod:`.start_exchange`): the steps whose measurements the initialization averages at
# first, and at most, doubling while a reflection stays a rival (:func:`multilateration`)
#: refinement rounds (messages of ``d`` floats each)
ROUNDS = 300
#: the spread: residual RMS times this factor, floored at SPREAD_FLOOR x the median range
SPREAD_FACTOR = 3.0
SPREAD_FLOOR = 0.1
#: refinement rounds after each round of reflections (and after each doubling of the steps)
MOVE_ROUNDS = 100
#: rounds of reflections at most
REFLECTION_ROUNDS = 10


@dataclass(frozen=True)
class Initialization:
    positions: np.ndarray  # (n, d): agent i's estimate of its own position (anchors: known)
    spread: np.ndarray  # (n,): s_i, the standard deviation its prior carries (anchors: 0)
    dv_rounds: int  # DV-distance rounds until nothing changed
    rounds: int  # refinement rounds
    steps: int  # the steps whose measurements it used
    #: (n,): how far each agent's rival lies (0: none), a position the start's data did not rule out
    rival: np.ndarray

    @property
    def rivals(self) -> int:
        """Agents left with a rival reflection (their spread covers it)."""
        return int(np.count_nonzero(self.rival))

    def warning(self) -> str | None:
        """One line naming the agents left between two positions, or None."""
        if not self.rival.any():
            return None
        who = np.flatnonzero(self.rival)
        shown = ", ".join(map(str, who[:12].tolist())) + (", ..." if len(who) > 12 else "")
        return (f"the start left {len(who)} agent(s) ({shown}) between two positions up to "
                f"{float(self.rival.max()):.2g} m apart that the measurements of its {self.steps} steps did not tell "
                "apart: the run may settle in either; the fit tests of its end say whether it fits")


def has_ranges(scenario: Scenario) -> bool:
    """Some edge measures a distance (``range``, ``range_bearing`` or ``relative``)."""
    return any(m != "bearing" for m in scenario.models)


def dv_distance(scenario: Scenario, ranges: np.ndarray) -> tuple[np.ndarray, np.ndarray, int]:
    """``(D (n, A), hops (n, A), rounds)``: every agent's shortest measured path to each anchor,
    by synchronous rounds in which agent i reads only its neighbours' vectors and its own ranges."""
    n, anchors = scenario.n, list(scenario.anchors)
    e = scenario.directed_edges
    ok = np.isfinite(ranges)
    obs, tgt, r = e[ok, 0], e[ok, 1], ranges[ok]
    dist = np.full((n, len(anchors)), np.inf)
    hops = np.zeros((n, len(anchors)))
    dist[anchors, np.arange(len(anchors))] = 0.0
    for rounds in range(1, n + 1):
        cand = dist[tgt] + r[:, None]  # agent obs's candidate via neighbour tgt
        new = dist.copy()
        np.minimum.at(new, obs, cand)
        better = new < dist
        if not better.any():
            return dist, hops, rounds
        # the hop count of the improving neighbour (ties: any of them)
        for k in np.flatnonzero(better.any(axis=1)):
            for a in np.flatnonzero(better[k]):
                via = (obs == k) & np.isclose(cand[:, a], new[k, a], rtol=0, atol=1e-12)
                hops[k, a] = hops[tgt[np.flatnonzero(via)[0]], a] + 1
        dist = new
    return dist, hops, n


def multilaterate(anchor_positions: np.ndarray, dist: np.ndarray, weights: np.ndarray,
                  iterations: int = 10) -> np.ndarray | None:
    """``argmin_x sum_a w_a (||x - p_a|| - D_a)^2`` over the finite ``D_a``: the linearized
    (differenced) equations ``2 (p_a - p_r)^T x = D_r^2 - D_a^2 + ||p_a||^2 - ||p_r||^2`` for a start,
    then Gauss-Newton steps that do not increase the cost, and the result kept inside the disc that
    the triangle inequality allows (:func:`bound`).  ``None`` when fewer than ``d + 1`` anchors span
    the plane."""
    ok = np.isfinite(dist)
    p, dd, w = anchor_positions[ok], dist[ok], weights[ok]
    d = anchor_positions.shape[1]
    if len(p) < d + 1:
        return None
    r = int(np.argmax(w))
    a = 2.0 * (p - p[r])
    b = dd[r] ** 2 - dd**2 + (p**2).sum(axis=1) - (p[r] ** 2).sum()
    sw = np.sqrt(w)[:, None]
    sol, _, rank, _ = np.linalg.lstsq(sw * a, sw[:, 0] * b, rcond=None)
    if rank < d or not np.all(np.isfinite(sol)):
        return None
    centre, radius = bound(anchor_positions, dist)
    x = into_disc(sol, centre, radius)

    def cost(y: np.ndarray) -> float:
        return float(np.sum(w * (np.linalg.norm(y - p, axis=1) - dd) ** 2))

    for _ in range(iterations):
        delta = x - p
        norm = np.maximum(np.linalg.norm(delta, axis=1), 1e-9)
        jac = delta / norm[:, None]
        step, *_ = np.linalg.lstsq(sw * jac, sw[:, 0] * (dd - norm), rcond=None)
        trial = into_disc(x + step, centre, radius)
        if not cost(trial) < cost(x):
            break
        x = trial
    return x


def bound(anchor_positions: np.ndarray, dist: np.ndarray) -> tuple[np.ndarray, float]:
    """``(c, R)``: ``||x - c|| <= min_a (D_a + ||p_a - c||)`` with ``c`` the anchors' centroid — the
    triangle inequality, since a measured path is no shorter than the distance it spans (up to noise)."""
    c = anchor_positions.mean(axis=0)
    ok = np.isfinite(dist)
    if not ok.any():
        return c, np.inf
    return c, float(np.min(dist[ok] + np.linalg.norm(anchor_positions[ok] - c, axis=1)))


def _joint_or_refine(joint: bool) -> Callable[[Scenario, np.ndarray, np.ndarray, np.ndarray | None], np.ndarray]:
    """What follows the first refinement, a move of the reflection search and a doubling of the steps:
    :func:`joint_refine` (``joint``), or ``MOVE_ROUNDS`` rounds of :func:`refine` (the previous start).
    Refinement rounds from a good configuration can raise the network's cost (every agent moves at
    once against neighbours that move too): they are not used after the first."""
    if joint:
        return lambda sc, z_bar, x, radius: joint_refine(sc, z_bar, x, radius=radius)
    return lambda sc, z_bar, x, radius: refine(sc, z_bar, x, MOVE_ROUNDS, radius)[0]


def _reflections(scenario: Scenario, z_bar: np.ndarray, x: np.ndarray, i: int,
                 nbrs: tuple[tuple[int, ...], ...], incident: list[np.ndarray], free: np.ndarray,
                 group_of: np.ndarray):
    """Every candidate of agent ``i``: the set ``S`` (``i`` alone, or ``i`` with one free neighbour)
    mirrored across the line through two other neighbours of ``i``.  Yields ``(S, positions (P, |S|, d),
    cost change (P,))``, the change on the measurements of the agents in ``S`` and of their neighbours
    towards them."""
    e = scenario.directed_edges
    for S in [(i,)] + [(i, j) for j in nbrs[i] if free[j]]:
        others = [k for k in nbrs[i] if k not in S]
        if len(others) < 2:
            continue
        kk, ll = np.array(others)[np.array(np.triu_indices(len(others), 1))]
        apart = np.linalg.norm(x[kk] - x[ll], axis=1) > 1e-9
        kk, ll = kk[apart], ll[apart]
        if not len(kk):
            continue
        moved = reflect(x[list(S)][None], x[kk][:, None], x[ll][:, None])  # (P, |S|, d)
        ks = np.unique(np.concatenate([incident[s] for s in S]))
        ends = e[ks]  # (K, 2)
        y_i = np.repeat(x[ends[:, 0]][None], len(kk), axis=0)  # (P, K, d): the endpoints, S moved below
        y_j = np.repeat(x[ends[:, 1]][None], len(kk), axis=0)
        for slot, s in enumerate(S):
            y_i[:, ends[:, 0] == s] = moved[:, slot][:, None]
            y_j[:, ends[:, 1] == s] = moved[:, slot][:, None]
        before = edge_costs(scenario, z_bar, x[ends[:, 0]], x[ends[:, 1]], ks, group_of).sum()
        yield S, moved, edge_costs(scenario, z_bar, y_i, y_j, ks, group_of).sum(axis=1) - before


def reflection_search(scenario: Scenario, z_bar: np.ndarray, x: np.ndarray, steps: int,
                      radius: np.ndarray | None = None,
                      polish: Callable[..., np.ndarray] | None = None,
                      min_shift: float = 0.0) -> tuple[np.ndarray, np.ndarray]:
    """Flip ambiguities left by :func:`refine`: gradient steps cannot bring back an agent and a
    neighbour that sit mirrored together across the line through two of the agent's neighbours (nor,
    near such a line, one agent alone).  Every free agent tries those reflections
    (:func:`_reflections`, a two-hop exchange) on the averaged measurements of the first ``steps``
    steps.  In a round, each agent's best reflection is taken if it lowers ``steps x cost`` by more
    than ``DECISIVE`` and no larger improvement touches the same agents or their neighbours; then
    ``polish`` (default :func:`joint_refine`); after the first round only agents within two hops of a move try
    again; at most ``REFLECTION_ROUNDS`` rounds.  Returns the positions and, per agent, the *rival*
    distance: the largest displacement of a reflection that the data cannot tell from the result
    (not taken, ``steps x`` cost change below ``RIVAL``; one that moves the agent ``min_shift`` or less
    does not count), 0 where there is none.  The prior's spread covers
    a rival (:func:`multilateration`), so that the run's later measurements decide between the two."""
    n = scenario.n
    free = np.ones(n, dtype=bool)
    free[list(scenario.anchors)] = False
    if scenario.d != 2 or not free.any():
        return x, np.zeros(n)
    nbrs = scenario.neighbors
    index = scenario.edge_index
    incident = [np.sort([index[pair] for j in nbrs[i] for pair in ((i, j), (j, i))]) for i in range(n)]
    group_of = edge_groups(scenario)
    rivals: dict[int, dict[int, float]] = {}  # evaluating agent -> {agent: largest rival shift}
    todo = set(np.flatnonzero(free).tolist())
    for _ in range(REFLECTION_ROUNDS):
        best: list[tuple[float, tuple[int, ...], np.ndarray]] = []
        for i in sorted(todo):
            top: tuple[float, tuple[int, ...], np.ndarray] | None = None
            mine: dict[int, float] = {}
            for S, moved, change in _reflections(scenario, z_bar, x, i, nbrs, incident, free, group_of):
                change = steps * change
                close = change < RIVAL
                if close.any():
                    for slot, s in enumerate(S):
                        shift = float(np.linalg.norm(moved[close, slot] - x[s], axis=1).max())
                        if shift > min_shift:  # a nearer one lies inside the spread's floor anyway
                            mine[s] = max(mine.get(s, 0.0), shift)
                p = int(np.argmin(change))
                if change[p] < -DECISIVE and (top is None or change[p] < top[0]):
                    top = (float(change[p]), S, moved[p])
            rivals[i] = mine
            if top is not None:
                best.append(top)
        if not best:
            break
        x = x.copy()
        taken: set[int] = set()
        for _change, S, moved in sorted(best, key=lambda b: b[0]):
            region = set(S).union(*(nbrs[s] for s in S))
            if region & taken:
                continue
            taken |= region
            x[list(S)] = moved
        x = (polish or _joint_or_refine(True))(scenario, z_bar, x, radius)
        todo = {k for j in taken for k in nbrs[j] if free[k]} | {j for j in taken if free[j]}
    rival = np.zeros(n)
    for mine in rivals.values():
        for s, shift in mine.items():
            rival[s] = max(rival[s], shift)
    return x, rival


def triangulate(scenario: Scenario, z_bar: np.ndarray, rounds: int, damping: float = 0.5) -> np.ndarray:
    """A bearing-only start: the bearing ``b_ij`` of ``x_j - x_i`` is the linear equation
    ``n_ij^T (x_j - x_i) = 0`` with ``n_ij = (-sin b_ij, cos b_ij)``.  ``rounds`` damped Jacobi
    rounds: every free agent i solves its own equations for ``x_i``, its neighbours at their last
    messages (``d`` floats each), from the anchors' centroid; a little Levenberg-Marquardt damping
    towards its last position keeps an agent with one bearing where it is along that bearing."""
    n, d = scenario.n, scenario.d
    e = scenario.directed_edges
    free = np.ones(n, dtype=bool)
    free[list(scenario.anchors)] = False
    x = scenario.positions.copy()
    x[free] = scenario.anchor_positions.mean(axis=0)
    obs, tgt, nn = [], [], []
    for model, ks in scenario.model_groups:
        if model.name != "bearing":
            continue
        b = z_bar[ks, 0]
        obs.append(e[ks, 0])
        tgt.append(e[ks, 1])
        nn.append(np.stack([-np.sin(b), np.cos(b)], axis=1))
    if not obs:
        return x
    obs_a, tgt_a, nrm = np.concatenate(obs), np.concatenate(tgt), np.concatenate(nn)
    outer = nrm[:, :, None] * nrm[:, None, :]  # (K, d, d)
    a = np.zeros((n, d, d))
    np.add.at(a, obs_a, outer)
    scale = 1e-3 * np.maximum(np.trace(a, axis1=1, axis2=2), 1e-12)
    a += scale[:, None, None] * np.eye(d)
    for _ in range(rounds):
        b = np.zeros((n, d))
        np.add.at(b, obs_a, np.einsum("kab,kb->ka", outer, x[tgt_a]))
        b += scale[:, None] * x
        new = np.linalg.solve(a[free], b[free][..., None])[..., 0]
        x = x.copy()
        x[free] = (1.0 - damping) * x[free] + damping * new
    return x


def multilateration(scenario: Scenario, z: np.ndarray | StartMeans, steps: int = STEPS, rounds: int = ROUNDS,
                    max_steps: int = MAX_STEPS, reflections: bool = True, joint: bool = True,
                    chain: bool = True, moves: bool = True, converge: bool = True) -> Initialization:
    """The distributed initialization of the module docstring from the first ``steps`` steps of ``z``;
    while a rival remains (:func:`reflection_search`), the joint refinement and the search again on
    twice as many steps, up to ``max_steps`` (and the steps ``z`` holds).  ``joint=False``: the
    previous start, :func:`refine` rounds wherever :func:`joint_refine` runs now; ``chain=False``: without
    the trilateration chain and its block search (:mod:`.trilateration`); ``moves=False``: without
    :func:`.trilateration.own_moves`; ``converge=False``: without :func:`converge_joint`; ablations."""

    z = as_means(scenario, z)
    if not len(z):
        raise ValueError("multilateration needs the measurements of at least one step")
    steps = max(1, min(steps, len(z)))
    max_steps = max(steps, min(max_steps, len(z)))
    if not has_ranges(scenario):
        return _triangulation(scenario, z, steps, rounds, joint)
    z_bar = z.mean(steps)
    ranges = edge_ranges(scenario, z_bar)
    dist, hops, dv_rounds = dv_distance(scenario, ranges)
    pa = scenario.anchor_positions
    centroid = pa.mean(axis=0)
    x = scenario.positions.copy()  # anchors keep their known positions; free agents are overwritten
    radius = np.full(scenario.n, np.inf)
    for i in range(scenario.n):
        if i in scenario.anchors:
            continue
        est = multilaterate(pa, dist[i], 1.0 / np.maximum(hops[i], 1.0) ** 2)
        x[i] = centroid if est is None else est
        radius[i] = bound(pa, dist[i])[1]
    x, _ = refine(scenario, z_bar, x, rounds, radius)
    polish = _joint_or_refine(joint)
    if joint:
        x = joint_refine(scenario, z_bar, x, radius=radius)
    total = rounds + (JOINT_MESSAGES if joint else 0)
    sig = float(np.sqrt(np.median(np.asarray(scenario.noise_cov)[np.isfinite(ranges), 0, 0])))
    rival = np.zeros(scenario.n)
    floor = SPREAD_FLOOR * float(np.nanmedian(ranges))  # the spread's floor: a nearer rival is covered
    if chain:
        x, steps, rival, messages = _chained(scenario, z, steps, max_steps, dist, hops, sig, ranges, x, radius, floor)
        z_bar = z.mean(steps)
        total += messages
    while reflections:
        x, found = reflection_search(scenario, z_bar, x, steps, radius, polish, floor)
        rival = np.maximum(rival, found)
        if not found.any() or steps >= max_steps:
            break
        steps = min(2 * steps, max_steps)
        z_bar = z.mean(steps)
        x = polish(scenario, z_bar, x, radius)
        total += JOINT_MESSAGES if joint else MOVE_ROUNDS
    if chain and moves:  # an agent whose own data point elsewhere once its neighbours have settled
        placed_moves = trilateration.own_moves(scenario, z, steps, x, radius)
        x = placed_moves.positions
        total += placed_moves.messages
    if chain and converge:  # to the optimum of the averaged measurements in the start's basin
        x, chunks = converge_joint(scenario, z_bar, x, steps, radius)
        total += chunks * JOINT_MESSAGES
    _, rms = refine(scenario, z_bar, x, 0)
    spread = np.maximum(np.maximum(SPREAD_FACTOR * rms * sig, floor), rival)
    spread[list(scenario.anchors)] = 0.0
    rival = rival.copy()
    rival[list(scenario.anchors)] = 0.0
    return Initialization(x, spread, dv_rounds, total, steps, rival)


def _chained(scenario: Scenario, z: StartMeans, steps: int, max_steps: int, dist: np.ndarray, hops: np.ndarray,
             sig: float, ranges: np.ndarray, guess: np.ndarray, radius: np.ndarray,
             floor: float) -> tuple[np.ndarray, int, np.ndarray, int]:
    """The trilateration chain, its joint steps and its block search (:mod:`.trilateration`): positions,
    steps, rival distances and messages.  Where the chain's front got stuck, the stuck rule decides
    between images the data did not separate; then the chain is run again with that rule over the whole
    front (``most_placed=False``), and of the two the start whose network cost is lower on the
    measurements both have averaged is kept (the data decide; the comparison is one more sum over a
    spanning tree, and the second chain's messages are counted)."""
    out = []
    for most_placed in (True, False):
        placed = trilateration.chain(scenario, z, steps, max_steps, dist, hops, sig, float(np.nanmax(ranges)),
                                     guess, float(np.nanmedian(ranges)), most_placed=most_placed)
        x = joint_refine(scenario, z.mean(placed.steps), placed.positions, radius=radius)
        blocks = trilateration.block_search(scenario, z, placed.steps, max_steps, x, placed, radius, min_shift=floor)
        out.append((blocks.positions, blocks.steps, blocks.rival, placed.messages + blocks.messages))
        if not placed.forced.any():  # nothing was left to the stuck rule: both rules give this chain
            return out[0]
    z_bar = z.mean(max(o[1] for o in out))
    best = min(out, key=lambda o: total_cost(scenario, z_bar, o[0]))
    return best[0], best[1], best[2], sum(o[3] for o in out) + 1


#: chunks of ``JOINT_STEPS`` joint steps at most that :func:`converge_joint` takes, until a chunk lowers the
#: cost by less than CONVERGED (chi^2 units): along a soft bend the cost falls by 2 while the error halves
CONVERGE_CHUNKS = 10
CONVERGED = 0.01


def converge_joint(scenario: Scenario, z_bar: np.ndarray, x: np.ndarray, steps: int,
                   radius: np.ndarray | None = None) -> tuple[np.ndarray, int]:
    """The start's last joint steps (:func:`joint_refine`), in chunks, until a chunk lowers ``steps x`` the
    network's cost by less than ``CONVERGED`` (chi^2 units), at most ``CONVERGE_CHUNKS``: the start at the optimum of
    its averaged measurements in its basin.  A long network bends softly (a corridor held at its ends), and
    a start left 0.1 m along such a bend, inside the basin, still leaves the run there after 200 steps
    (``corridor20`` seed 109: 0.14 m off on average, runs 1.9x and 3.2x the MAP at T = 200).  The cost is
    summed over a spanning tree after each chunk (one more message).  Returns the positions and the chunks."""
    def cost(q: np.ndarray) -> float:
        return steps * total_cost(scenario, z_bar, q)

    now = cost(x)
    for chunk in range(1, CONVERGE_CHUNKS + 1):
        y = joint_refine(scenario, z_bar, x, radius=radius)
        new = cost(y)
        if not new < now:
            return x, chunk
        x, last, now = y, now, new
        if last - now < CONVERGED:
            return x, chunk
    return x, CONVERGE_CHUNKS


def _triangulation(scenario: Scenario, z: StartMeans, steps: int, rounds: int, joint: bool = True) -> Initialization:
    """The start of a network without ranges: :func:`triangulate` on the averaged bearings, then
    (``joint``) :func:`joint_refine` on the bearings themselves.  The triangulation weighs every
    bearing's linear equation alike, so a long edge, whose bearing fixes its far end least, counts
    as much as a short one; the joint steps minimize the bearings' own cost (weights ``1 / rho^2``
    through the Jacobian), towards its least-squares optimum (which they reach, run long enough).
    The spread is ``SPREAD_FACTOR`` x the bearing noise x the median edge length of the result (what
    one bearing leaves open across it), floored at ``SPREAD_FLOOR`` x that length."""
    z_bar = z.mean(steps)
    x = triangulate(scenario, z_bar, rounds)
    e = scenario.directed_edges

    def median_length(y: np.ndarray) -> float:
        return float(np.median(np.linalg.norm(y[e[:, 1]] - y[e[:, 0]], axis=1)))

    if joint:
        x = joint_refine(scenario, z_bar, x, max_step=MAX_STEP * median_length(x))
    length = median_length(x)
    sig = float(np.sqrt(np.median(np.asarray(scenario.noise_cov)[:, 0, 0])))
    spread = np.full(scenario.n, max(SPREAD_FACTOR * sig * length, SPREAD_FLOOR * length))
    spread[list(scenario.anchors)] = 0.0
    return Initialization(x, spread, 0, rounds + (JOINT_MESSAGES if joint else 0), steps, np.zeros(scenario.n))


def resolve(scenario: Scenario, z: np.ndarray | StartMeans, spread: bool = True, reflections: bool = True,
            joint: bool = True, chain: bool = True) -> Scenario:
    """The scenario with a measurement-derived prior mean (``multilateration``) replaced by its
    per-variable means and information ``max(prior.information, 1/s_i^2)`` (``spread=False``:
    ``prior.information``; ``reflections=False``: without :func:`reflection_search`; ``joint=False``:
    without :func:`joint_refine`; ``chain=False``: without the trilateration chain; ablations of the
    benchmark); any other scenario unchanged."""
    return resolve_start(scenario, z, spread, reflections, joint, chain)[0]


def needs_start(scenario: Scenario) -> bool:
    """The scenario's prior mean is the measurement-derived start, not resolved yet."""
    return scenario.prior.points is None and scenario.prior.kind(scenario.models) == "multilateration"


def resolve_start(scenario: Scenario, z: np.ndarray | StartMeans, spread: bool = True, reflections: bool = True,
                  joint: bool = True, chain: bool = True) -> tuple[Scenario, Initialization | None]:
    """:func:`resolve`, and the :class:`Initialization` it used (None where it used none).  ``z``: the
    run's measurements ``(T, E, M)``, or the averages the agents exchanged before step 0
    (:class:`.start_exchange.StartMeans`, the same rule on the same numbers)."""
    prior = scenario.prior
    if not needs_start(scenario):
        return scenario, None
    if not len(z):  # no measurement yet: the anchors' centroid, weak
        pts = np.broadcast_to(scenario.anchor_positions.mean(axis=0), scenario.positions.shape).copy()
        pts[list(scenario.anchors)] = scenario.anchor_positions
        return scenario.with_options(prior=replace(prior, points=pts,
                                                   point_information=np.full(scenario.n, prior.information))), None
    init = multilateration(scenario, z, reflections=reflections, joint=joint, chain=chain)
    info = np.full(scenario.n, prior.information)
    if spread:
        info = np.maximum(info, 1.0 / np.maximum(init.spread, 1e-12) ** 2)
    info[list(scenario.anchors)] = prior.information  # weak for the agents that do not own an anchor, as before
    return scenario.with_options(prior=replace(prior, points=init.positions, point_information=info)), init


__all__ = ["Initialization", "mean_measurements", "multilateration", "needs_start", "resolve", "resolve_start"]
