"""Trilateration chains outward from the anchors: a start that places an agent only where its data decide.

Rounds of messages to neighbours only.  At the start the anchors are *placed*.  In a round every
agent not yet placed that has placed neighbours minimizes its **own cost** over its position,

    c_i(x) = sum_{j placed} ||z_ij ⊖ h(x, x_j)||^2_W + ||z_ji ⊖ h(x_j, x)||^2_W   (+ the path bounds),

the averaged measurements of both directions of its edges to placed neighbours (every model), with
the neighbours held at their placed positions.  ``x`` has ``d = 2`` coordinates, so the agent finds
every local minimum, not one: a grid over the region its ranges allow, each grid minimum polished by
Gauss-Newton steps (:func:`own_minima`).  Its **margin** is ``steps x (c(second) - c(best))``, in chi^2
units of the averaged measurements: two placed range neighbours leave two equal minima (margin 0,
a reflection the data cannot decide), three spread ones one (a large margin).  An agent is placed at
its best minimum when its margin exceeds ``DECISIVE``; else it waits for more placed neighbours.
When no agent anywhere can be placed so (the whole front is ambiguous: nearly collinear placed
neighbours in a corridor, two anchors at an end), only the agents with the most placed neighbours
anywhere on the front compete (the largest count, flooded over the network): an agent with fewer sits on
a ring of equal minima (one placed range neighbour) where the path-length guess alone would decide, while
one with two has two mirror images, which :func:`block_search` checks again.  The guess is first fitted
again to the placed part: joint Gauss-Newton steps of the unplaced agents from their path-length guesses,
the placed ones held where they are.  Of those, the agents whose
margin is the largest among their unplaced neighbours are placed at their best minimum (each learns that
from one more message).

The **path bounds** are the DV-distances of :func:`~.initialization.dv_distance`: a measured path is
no shorter than the distance it spans, so ``||x - p_a|| <= D_ia`` up to noise; a minimum beyond a
bound (more than two standard deviations of the path's noise) pays the excess in the same chi^2
units.  They rule out, for instance, the mirror image of an agent across the line through the two
anchors at one end of a corridor, far outside the site.

Messages: the measurements of both directions of every edge are known to both agents after one
exchange (each sends each neighbour its averaged measurement of it); then every round one of
``d + 2`` floats (placed or not, position, margin).
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np
from scipy.stats import chi2

from .fold_test import LEVEL
from .network_cost import (
    DECISIVE,
    JOINT_MESSAGES,
    JOINT_ROUNDS,
    RIVAL,
    edge_groups,
    edge_ranges,
    joint_refine,
    reflect,
    total_cost,
)
from .scenario import Scenario
from .start_exchange import StartMeans, as_means

#: grid points per axis of the search over one agent's position
GRID = 41
#: Gauss-Newton steps that polish each grid minimum
POLISH = 40
#: joint Gauss-Newton steps of the placed agents after every round
SETTLE = 2
#: an agent placed with a margin below this is checked again by :func:`block_search`
RECHECK = 100.0
#: the joint steps (and their block-Jacobi rounds) that fit a trial reflection to its surroundings, at
#: most, in chunks until the region's cost stops falling (by 1 and 0.1 % per chunk)
TRIAL_STEPS = 40
TRIAL_CHUNK = 5
TRIAL_ROUNDS = 100
#: rounds of :func:`block_search` at most
BLOCK_ROUNDS = 12
#: at most this many grid minima are polished (the lowest)
CANDIDATES = 12


@dataclass(frozen=True)
class Chain:
    positions: np.ndarray  # (n, d)
    placed_round: np.ndarray  # (n,) the round each agent was placed in (anchors 0; -1: never)
    margin: np.ndarray  # (n,) the margin it was placed with (anchors inf)
    forced: np.ndarray  # (n,) placed by the stuck rule, not by its margin
    rounds: int
    steps: int  # the steps whose measurements it used at the end
    parents: tuple[tuple[int, ...], ...]  # the placed neighbours each agent was placed from
    alternative: np.ndarray  # (n, d): its second minimum when it was placed (NaN: none)
    messages: int  # rounds of messages to neighbours: the measurements' exchange, the rounds, the settling


def _incident(scenario: Scenario) -> list[np.ndarray]:
    """Per agent, the directed edges it is an endpoint of."""
    e = scenario.directed_edges
    out: list[list[int]] = [[] for _ in range(scenario.n)]
    for k, (a, b) in enumerate(e.tolist()):
        out[a].append(k)
        out[b].append(k)
    return [np.array(v, dtype=np.int64) for v in out]


def own_terms(scenario: Scenario, z_bar: np.ndarray, i: int, ks: np.ndarray, x_other: np.ndarray,
              pts: np.ndarray, group_of: np.ndarray) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """``(c, g, H)`` of agent ``i``'s cost over the directed edges ``ks`` (each between ``i`` and a
    neighbour at ``x_other[k]``) at the candidate positions ``pts`` ``(P, d)``: the cost ``(P,)``, its
    half-gradient ``J^T W r`` ``(P, d)`` and the Gauss-Newton matrix ``J^T W J`` ``(P, d, d)``."""
    d = scenario.d
    e = scenario.directed_edges
    w = scenario.noise_information
    cost = np.zeros(len(pts))
    grad = np.zeros((len(pts), d))
    hess = np.zeros((len(pts), d, d))
    groups = group_of[ks]
    for index, (model, _g) in enumerate(scenario.model_groups):
        sel = np.flatnonzero(groups == index)
        if not len(sel):
            continue
        k = ks[sel]
        m = model.z_dim(d)
        observer = e[k, 0] == i  # i measures the neighbour; else the neighbour measures i
        other = np.broadcast_to(x_other[sel][None], (len(pts), len(k), d))
        mine = np.broadcast_to(pts[:, None], other.shape)
        xi = np.where(observer[None, :, None], mine, other)
        xj = np.where(observer[None, :, None], other, mine)
        res = model.residual(z_bar[k, :m], model.predict(xi, xj))  # (P, K, m)
        jac = model.jacobian(xi, xj)  # (P, K, m, 2d)
        jac = np.where(observer[None, :, None, None], jac[..., :d], jac[..., d:])  # d h / d x_i
        wk = w[k, :m, :m]
        wr = np.einsum("kab,pkb->pka", wk, res)
        cost += np.einsum("pka,pka->p", res, wr)
        grad += np.einsum("pkad,pka->pd", jac, wr)
        hess += np.einsum("pkad,kab,pkbe->pde", jac, wk, jac)
    return cost, grad, hess


def _bound_terms(pts: np.ndarray, anchors: np.ndarray, dist: np.ndarray,
                 var: np.ndarray) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """The path bounds' cost ``sum_a (||x - p_a|| - D_a)_+^2 / var_a`` and its terms, like :func:`own_terms`."""
    delta = pts[:, None] - anchors[None]  # (P, A, d)
    rho = np.maximum(np.linalg.norm(delta, axis=-1), 1e-9)
    excess = np.maximum(rho - dist[None], 0.0)
    u = delta / rho[..., None]
    cost = (excess**2 / var).sum(axis=1)
    grad = -np.einsum("pa,pad->pd", excess / var, u)  # J^T W r with r = -(excess), J = u
    on = (excess > 0) / var
    hess = np.einsum("pa,pad,pae->pde", on, u, u)
    return cost, grad, hess


def own_minima(cost_terms, lo: np.ndarray, hi: np.ndarray, separation: float,
               seeds: np.ndarray | None = None) -> tuple[np.ndarray, np.ndarray]:
    """Every local minimum of a cost over the box ``[lo, hi]`` (2-D): the grid's local minima, the lowest
    ``CANDIDATES`` and the ``seeds`` (points known to lie near minima, such as the intersections of two
    range circles, which a grid misses where the circles cross at a small angle) polished by
    Levenberg-Marquardt steps, merged when closer than ``separation``.
    ``cost_terms(pts (P, d)) -> (c, g, H)``.  Returns the minima ``(M, d)``, their costs ``(M,)`` and
    Gauss-Newton matrices ``(M, d, d)``, lowest first."""
    axes = [np.linspace(lo[k], hi[k], GRID) for k in range(2)]
    gx, gy = np.meshgrid(*axes, indexing="ij")
    pts = np.stack([gx.ravel(), gy.ravel()], axis=1)
    c = cost_terms(pts)[0].reshape(GRID, GRID)
    pad = np.pad(c, 1, constant_values=np.inf)
    neigh = np.stack([pad[1 + a : 1 + a + GRID, 1 + b : 1 + b + GRID] for a in (-1, 0, 1) for b in (-1, 0, 1)
                      if a or b])
    local = np.flatnonzero((c <= neigh.min(axis=0)).ravel())
    local = local[np.argsort(c.ravel()[local])][:CANDIDATES]
    x = pts[local] if seeds is None or not len(seeds) else np.concatenate([pts[local], seeds])
    cur = cost_terms(x)
    lam = np.full(len(x), 1e-3)  # Levenberg-Marquardt damping per candidate, relative to the trace
    for _ in range(POLISH):
        cost, grad, hess = cur
        lm = hess + ((1e-12 + lam * np.trace(hess, axis1=1, axis2=2))[:, None, None]) * np.eye(2)
        trial = x + np.linalg.solve(lm, grad[..., None])[..., 0]
        new = cost_terms(trial)
        better = new[0] < cost
        lam = np.where(better, lam / 3.0, lam * 10.0)
        x = np.where(better[:, None], trial, x)
        cur = tuple(np.where(better.reshape((-1,) + (1,) * (a.ndim - 1)), b, a) for a, b in zip(cur, new, strict=True))
        if np.all(lam > 1e6):
            break
    order = np.argsort(cur[0])
    xs, cs, hs = [], [], []
    for k in order:
        if all(np.linalg.norm(x[k] - y) > separation for y in xs):
            xs.append(x[k])
            cs.append(cur[0][k])
            hs.append(cur[2][k])
    return np.array(xs), np.array(cs), np.array(hs)


class _Front:
    """What an agent of the chain's front computes in a round: its own minima among its placed neighbours."""

    def __init__(self, scenario: Scenario, dist: np.ndarray, var: np.ndarray, sigma: float, reach: float,
                 guess: np.ndarray, width: float, ranges: np.ndarray) -> None:
        self.scenario, self.dist, self.var, self.sigma, self.reach = scenario, dist, var, sigma, reach
        self.guess, self.width, self.ranges = guess, width, ranges
        self.incident = _incident(scenario)
        self.group_of = edge_groups(scenario)
        self.separation = max(0.25 * sigma, 1e-3 * reach)  # two minima closer than this are one

    def parents(self, i: int, placed: np.ndarray) -> tuple[int, ...]:
        """The placed neighbours of agent ``i``."""
        return tuple(j for j in self.scenario.neighbors[i] if placed[j])

    def place(self, i: int, placed: np.ndarray, x: np.ndarray, z_bar: np.ndarray, steps: int, slack: np.ndarray,
              prior: bool) -> tuple[float, np.ndarray, np.ndarray, tuple[int, ...]]:
        """``(margin, best minimum, second minimum or NaN, placed neighbours)`` of agent ``i`` on its
        measurements alone; ``prior``: with the tie-breaks of the stuck rule (the path bounds, and the guess
        weighted ``1 / width^2``)."""
        sc, d = self.scenario, self.scenario.d
        e = sc.directed_edges
        ks = self.incident[i]
        other = np.where(e[ks, 0] == i, e[ks, 1], e[ks, 0])
        keep = placed[other]
        ks, other = ks[keep], other[keep]
        xo = x[other]
        ok = np.isfinite(self.dist[i])
        pa = sc.anchor_positions
        w2 = self.width**2

        def terms(pts: np.ndarray) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
            c, g, h = own_terms(sc, z_bar, i, ks, xo, pts, self.group_of)
            if prior and ok.any():
                bc, bg, bh = _bound_terms(pts, pa[ok], self.dist[i, ok] + slack[i, ok], self.var[i, ok])
                c, g, h = c + bc, g + bg, h + bh
            if prior:
                off = self.guess[i] - pts
                c, g, h = c + (off**2).sum(axis=1) / w2, g + off / w2, h + np.eye(d) / w2
            return c, g, h

        r = self.ranges[ks]
        sep = self.separation
        if np.isfinite(r).any():  # inside every placed range neighbour's ring
            lo = np.max(np.where(np.isfinite(r)[:, None], xo - r[:, None], -np.inf), axis=0) - 3 * self.sigma
            hi = np.min(np.where(np.isfinite(r)[:, None], xo + r[:, None], np.inf), axis=0) + 3 * self.sigma
        else:
            lo, hi = xo.min(axis=0) - self.reach, xo.max(axis=0) + self.reach
        hi = np.maximum(hi, lo + sep)
        mins, costs, hess = own_minima(terms, lo, hi, sep, circle_crossings(xo, r))
        gap = steps * (costs[1] - costs[0]) if len(costs) > 1 else np.inf
        # a minimum that its data leave wide open in some direction (two ranges along one line, whose
        # circles touch) decides nothing: its margin is 0
        if not prior and steps * np.linalg.eigvalsh(hess[0])[0] * self.sigma**2 < 1.0:
            gap = 0.0
        return (float(gap), mins[0], mins[1] if len(mins) > 1 else np.full(d, np.nan),
                tuple(sorted(set(other.tolist()))))


def chain(scenario: Scenario, z: np.ndarray | StartMeans, steps: int, max_steps: int, dist: np.ndarray,
          hops: np.ndarray, sigma: float, reach: float, guess: np.ndarray, width: float, max_rounds: int | None = None,
          settle: int = SETTLE, most_placed: bool = True) -> Chain:
    """Place every agent by the rounds of the module docstring, on the measurements of the first ``steps``
    steps of ``z``; a round in which no agent is decisive doubles them first (up to ``max_steps``: a real
    difference between two minima grows with the steps, an exact ambiguity does not), and only then are
    the local maxima of the margin placed.  ``dist``/``hops``: DV-distances and hop counts to each anchor
    (``(n, A)``); ``sigma``: the typical range noise (the path bounds' unit); ``reach``: the longest
    measured range (the search box about the placed neighbours); ``guess`` ``(n, d)``: every agent's
    multilateration from its path lengths, and ``width`` its weight's scale (the stuck rule's tie-break);
    ``most_placed=False``: the stuck rule over the whole front (the previous start, an ablation)."""

    z = as_means(scenario, z)
    max_steps = max(steps, min(max_steps, len(z)))
    z_bar = z.mean(steps)
    n, d = scenario.n, scenario.d
    anchors = list(scenario.anchors)
    pa = scenario.anchor_positions
    placed = np.zeros(n, dtype=bool)
    placed[anchors] = True
    x = scenario.positions.copy()
    centre = pa.mean(axis=0)
    x[~placed] = centre
    placed_round = np.full(n, -1)
    placed_round[anchors] = 0
    margin = np.full(n, np.inf)
    forced = np.zeros(n, dtype=bool)
    alternative = np.full((n, d), np.nan)
    parents: list[tuple[int, ...]] = [()] * n
    ranges = _edge_range(scenario, z_bar)
    var = np.maximum(hops, 1.0) * sigma**2
    slack = 2.0 * np.sqrt(var / steps)
    front = _Front(scenario, dist, var, sigma, reach, guess, width, ranges)
    rounds = 0
    messages = 1  # every agent sends each neighbour its averaged measurement of it
    for rounds in range(1, (max_rounds or 4 * n) + 1):
        messages += 2  # placed flags and positions; then the margins (the stuck rule)
        todo = [i for i in range(n) if not placed[i] and any(placed[j] for j in scenario.neighbors[i])]
        if not todo:
            break
        best = {i: front.place(i, placed, x, z_bar, steps, slack, False) for i in todo}
        decisive = [i for i in todo if best[i][0] >= DECISIVE]
        if not decisive and steps < max_steps:  # the whole front is undecided: more of the data first
            steps = min(2 * steps, max_steps)
            z_bar = z.mean(steps)
            slack = 2.0 * np.sqrt(var / steps)
            messages += 1  # the averaged measurements again
            continue
        chosen = decisive
        if not chosen:  # the whole front is undecided: the path-length guess breaks the ties, where it
            # is clearest: among the agents with the most placed neighbours anywhere on the front (one with
            # fewer sits on a ring, or a line, of equal minima, where the guess decides alone), those with the
            # largest margin among their neighbours
            most = max(len(front.parents(i, placed)) for i in todo) if most_placed else 0
            todo = [i for i in todo if len(front.parents(i, placed)) >= most]
            if most_placed:  # the guess fitted again to the placed part (held still): joint steps of the rest
                front.guess = joint_refine(scenario, z_bar, np.where(placed[:, None], x, guess), moving=~placed)
                messages += JOINT_MESSAGES
            best = {i: front.place(i, placed, x, z_bar, steps, slack, True) for i in todo}
            rank = {i: (len(best[i][3]), best[i][0]) for i in todo}
            chosen = [i for i in todo if all(rank[i] > rank[j] or (rank[i] == rank[j] and i < j)
                                             for j in scenario.neighbors[i] if j in best)]
            messages += n if most_placed else 0  # the front's largest count of placed neighbours, flooded
        for i in chosen:
            x[i] = best[i][1]
            placed[i] = True
            placed_round[i] = rounds
            margin[i] = best[i][0]
            forced[i] = i not in decisive
            alternative[i] = best[i][2]
            parents[i] = best[i][3]
        if settle:  # the placed part adjusts to the newly placed agents (Gauss-Newton on its own measurements)
            x = joint_refine(scenario, z_bar, x, steps=settle, active=placed)
            messages += settle * (JOINT_ROUNDS + 2)
    return Chain(x, placed_round, margin, forced, rounds, steps, tuple(parents), alternative, messages)


def circle_crossings(centres: np.ndarray, radii: np.ndarray) -> np.ndarray:
    """The two crossing points of every pair of circles (centres ``(K, 2)``, radii ``(K,)``, NaN: no
    circle); for a pair that does not cross, the point between them on the line of centres."""
    ok = np.flatnonzero(np.isfinite(radii))
    out = []
    for a in range(len(ok)):
        for b in range(a + 1, len(ok)):
            p, q = centres[ok[a]], centres[ok[b]]
            ra, rb = radii[ok[a]], radii[ok[b]]
            dist = float(np.linalg.norm(q - p))
            if dist < 1e-9:
                continue
            u = (q - p) / dist
            along = (dist**2 + ra**2 - rb**2) / (2.0 * dist)
            across = np.sqrt(max(ra**2 - along**2, 0.0))
            normal = np.array([-u[1], u[0]])
            out += [p + along * u + across * normal, p + along * u - across * normal]
    return np.array(out).reshape(-1, 2)


def _edge_range(scenario: Scenario, z_bar: np.ndarray) -> np.ndarray:

    return edge_ranges(scenario, z_bar)




def downstream(chain_: Chain, root: int) -> list[int]:
    """``root`` and every agent placed, directly or through others, from it (the chain's children)."""
    children: dict[int, list[int]] = {}
    for i, ps in enumerate(chain_.parents):
        for p in ps:
            children.setdefault(p, []).append(i)
    out, todo = {root}, [root]
    while todo:
        for c in children.get(todo.pop(), []):
            if c not in out:
                out.add(c)
                todo.append(c)
    return sorted(out)


def dependents(chain_: Chain, root: int) -> list[int]:
    """``root`` and the agents placed from it and its own parents alone (directly or through each other):
    the block that a reflection across the line through ``root``'s parents moves rigidly."""
    block = {root}
    allowed = block | set(chain_.parents[root])
    for g in sorted(range(len(chain_.parents)), key=lambda k: chain_.placed_round[k]):
        ps = set(chain_.parents[g])
        if g not in block and ps and ps <= allowed and ps & block:
            block.add(g)
            allowed.add(g)
    return sorted(block)


def fitted_line(p: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """Two points of the total-least-squares line through the points ``p`` ``(k >= 2, 2)``."""
    c = p.mean(axis=0)
    u = np.linalg.svd(p - c)[2][0]
    return c, c + u


@dataclass(frozen=True)
class Blocks:
    positions: np.ndarray
    steps: int  # the steps whose measurements decided
    taken: tuple[tuple[int, int, float], ...]  # (agent or -1: the network; block size, chi^2 change) of each taken
    rival: np.ndarray  # (n,): the largest displacement of a reflection the data could not rule out (0: none)
    trials: int  # reflections tried
    messages: int  # rounds of messages to neighbours (the trials of one round run side by side)


def block_search(scenario: Scenario, z: np.ndarray | StartMeans, steps: int, max_steps: int, x: np.ndarray,
                 chain_: Chain, radius: np.ndarray | None = None, recheck: float = RECHECK,
                 min_shift: float = 0.0) -> Blocks:
    """Reflections of whole blocks that the chain may have placed on the wrong side.

    An agent placed with a margin below ``recheck`` (or by the stuck rule) chose between two minima
    that its placed neighbours' errors could have swapped: a placed structure bends where it is held
    from one side only (a corridor held at one end).  Its candidates: the agent alone, the agent with
    its dependents (:func:`dependents`: placed from it and its parents alone) and the agent with every
    agent placed from it (:func:`downstream`), mirrored across the line fitted through the neighbours
    it was placed from.  And the whole network's: every free agent mirrored across the line fitted
    through the anchors, and across the line through each pair of anchors (anchors nearly on one line,
    as along a corridor, leave the network's mirror image nearly as good).  Each is scored after joint
    Gauss-Newton steps of the block and its neighbours, the rest held still (a block mirrored back fits
    its surroundings only once they adjust: up to ``TRIAL_STEPS``, until the cost stops falling), on the
    measurements of that region, in chi^2 units.  Every one that lowers the cost by more than
    ``DECISIVE`` is taken unless a better one touches its region (then the whole network's joint steps,
    and again); if none does, but one lowers it less or raises it by less than ``RIVAL``, the data have
    not decided yet: the steps double (up to ``max_steps``).  What remains undecided is a rival (one
    that moves no agent more than ``min_shift`` does not count).  The whole network's trials need its
    cost summed over a spanning tree (at most ``n`` rounds)."""

    n = scenario.n
    e = scenario.directed_edges
    z = as_means(scenario, z)
    max_steps = max(steps, min(max_steps, len(z)))
    z_bar = z.mean(steps)
    cands = [f for f in range(n) if chain_.placed_round[f] > 0 and len(chain_.parents[f]) >= 2
             and (chain_.forced[f] or chain_.margin[f] < recheck)]
    # every trial: (the agent it is about, -1 for the whole network; the block; the agents whose line mirrors it)
    trial_list: list[tuple[int, list[int], tuple[int, ...]]] = []
    for f in cands:  # the agent alone, with its dependents, with everything placed from it (the distinct ones)
        seen: list[list[int]] = []
        for b in ([f], dependents(chain_, f), downstream(chain_, f)):
            if b not in seen:
                seen.append(b)
                trial_list.append((f, b, chain_.parents[f]))
    anchors = tuple(scenario.anchors)
    free = [k for k in range(n) if k not in anchors]
    if scenario.d == 2 and len(anchors) >= 2 and free:  # the whole network mirrored across the anchors' lines
        lines = [anchors] if len(anchors) > 2 else []
        lines += [(a, b) for k, a in enumerate(anchors) for b in anchors[k + 1:]]
        trial_list += [(-1, free, line) for line in lines]
    taken: list[tuple[int, int, float]] = []
    rival = np.zeros(n)
    trials = 0
    # a round: the trials side by side (their joint steps, then the region's cost summed along the
    # chain's tree from the block's agent, at most n deep), then the decisive ones compare over their regions
    per_round = TRIAL_STEPS * (TRIAL_ROUNDS + 2) + n + 1  # at most
    messages = 0
    for _ in range(BLOCK_ROUNDS):
        if not trial_list:
            break
        messages += per_round
        good: list[tuple[float, int, list[int], np.ndarray, np.ndarray]] = []
        shifts: dict[int, float] = {}
        for f, block, line in trial_list:
            a, b = fitted_line(x[list(line)])
            y = x.copy()
            y[block] = reflect(x[block], a, b)
            region = np.zeros(n, dtype=bool)
            region[block] = True
            region[[j for s in block for j in scenario.neighbors[s]]] = True
            ks = np.flatnonzero(region[e[:, 0]] | region[e[:, 1]])

            def cost(q: np.ndarray, ks: np.ndarray = ks, steps: int = steps, z_bar: np.ndarray = z_bar) -> float:
                return steps * total_cost(scenario, z_bar, q, ks)

            before, now = cost(x), cost(y)
            for _chunk in range(TRIAL_STEPS // TRIAL_CHUNK):  # until the block has settled
                y = joint_refine(scenario, z_bar, y, steps=TRIAL_CHUNK, rounds=TRIAL_ROUNDS, moving=region)
                last, now = now, cost(y)
                if last - now < 1.0 + 1e-3 * now:
                    break
            change = now - before
            trials += 1
            if change < -DECISIVE:
                good.append((change, f, block, region, y))
            elif change < RIVAL:
                for s in block:
                    shift = float(np.linalg.norm(y[s] - x[s]))
                    if shift > min_shift:  # a nearer rival lies inside the spread's floor anyway
                        shifts[s] = max(shifts.get(s, 0.0), shift)
        if good:  # the decisive ones, best first, each unless a better one touches its region
            x = x.copy()
            used = np.zeros(n, dtype=bool)
            for change, f, block, region, y in sorted(good, key=lambda g: g[0]):
                if (used & region).any():
                    continue
                used |= region
                x[region] = y[region]
                taken.append((f, len(block), change))
            x = joint_refine(scenario, z_bar, x, radius=radius)
            messages += JOINT_MESSAGES
            continue
        if shifts and steps < max_steps:  # undecided: more of the data
            steps = min(2 * steps, max_steps)
            z_bar = z.mean(steps)
            x = joint_refine(scenario, z_bar, x, radius=radius)
            messages += JOINT_MESSAGES + 1
            continue
        for s, shift in shifts.items():
            rival[s] = max(rival[s], shift)
        break
    return Blocks(x, steps, tuple(taken), rival, trials, messages)




#: rounds of :func:`own_moves` at most
MOVE_ROUNDS = 6


def _dof(scenario: Scenario, ks: np.ndarray) -> int:
    """The measurement components of the directed edges ``ks``."""
    dims = np.zeros(len(scenario.directed_edges), dtype=np.int64)
    for model, group in scenario.model_groups:
        dims[group] = model.z_dim(scenario.d)
    return int(dims[ks].sum())


@dataclass(frozen=True)
class Moves:
    positions: np.ndarray
    moved: tuple[tuple[int, float], ...]  # (agent, chi^2 decrease) of each move taken
    messages: int


def own_moves(scenario: Scenario, z: np.ndarray | StartMeans, steps: int, x: np.ndarray,
              radius: np.ndarray | None = None) -> Moves:
    """Agents left in a local minimum of their own cost: every free agent whose own measurements do not fit
    it (``steps x c_i`` above the chi^2 quantile of the fold test's level, :mod:`.fold_test`) finds every
    minimum of its own cost ``c_i`` (the chain's, :func:`own_minima`, over all its edges, its neighbours held at their
    positions, over the box of its neighbours widened by the longest measured range) and moves to the
    lowest when that lowers ``steps x c_i`` by more than ``DECISIVE``.  Every term with ``x_i`` is in
    ``c_i``, so the network's cost falls by as much; the agents moving in one round are no neighbours of
    each other (the largest decrease first), then the joint steps; at most ``MOVE_ROUNDS`` rounds.  A
    block that the refinement could not bring back as a whole is thereby freed one agent at a time: an
    agent whose bearings and range all point elsewhere once its neighbours have settled."""
    z = as_means(scenario, z)
    z_bar = z.mean(steps)
    n, e = scenario.n, scenario.directed_edges
    free = np.ones(n, dtype=bool)
    free[list(scenario.anchors)] = False
    if scenario.d != 2 or not free.any():
        return Moves(x, (), 0)
    incident = _incident(scenario)
    group_of = edge_groups(scenario)
    ranges = edge_ranges(scenario, z_bar)
    reach = float(np.nanmax(ranges)) if np.isfinite(ranges).any() else float(np.ptp(x, axis=0).max())
    sigma = float(np.sqrt(np.median(np.asarray(scenario.noise_cov)[:, 0, 0])))
    separation = max(0.25 * sigma, 1e-3 * reach)
    moved: list[tuple[int, float]] = []
    messages = 0
    todo = set(np.flatnonzero(free).tolist())
    for _ in range(MOVE_ROUNDS):
        messages += 1
        best: list[tuple[float, int, np.ndarray]] = []
        for i in sorted(todo):
            ks = incident[i]
            other = np.where(e[ks, 0] == i, e[ks, 1], e[ks, 0])
            xo = x[other]

            def terms(pts: np.ndarray, ks: np.ndarray = ks, xo: np.ndarray = xo, i: int = i):
                return own_terms(scenario, z_bar, i, ks, xo, pts, group_of)

            lo, hi = xo.min(axis=0) - reach, xo.max(axis=0) + reach
            seeds = np.concatenate([x[i][None], circle_crossings(xo, ranges[ks])])
            now = float(terms(x[i][None])[0][0])
            if steps * now <= chi2.isf(LEVEL, _dof(scenario, ks)):  # its own data fit it: nothing to search
                continue
            mins, costs, _ = own_minima(terms, lo, hi, separation, seeds)
            gain = steps * (now - costs[0])
            if gain > DECISIVE and np.linalg.norm(mins[0] - x[i]) > separation:
                best.append((gain, i, mins[0]))
        if not best:
            break
        x = x.copy()
        taken: set[int] = set()
        for gain, i, pos in sorted(best, key=lambda b: -b[0]):
            if i in taken or taken & set(scenario.neighbors[i]):
                continue
            taken.add(i)
            x[i] = pos
            moved.append((i, gain))
        x = joint_refine(scenario, z_bar, x, radius=radius)
        messages += JOINT_MESSAGES
        todo = {k for j in taken for k in (j, *scenario.neighbors[j]) if free[k]}
    return Moves(x, tuple(moved), messages)


__all__ = ["DECISIVE", "Blocks", "Chain", "Moves", "block_search", "chain", "downstream", "own_minima", "own_moves",
           "own_terms"]
