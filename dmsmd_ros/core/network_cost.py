"""The network's measurement cost and the Gauss-Newton steps that the start's agents take on it
(:mod:`.initialization`, :mod:`.trilateration`): each edge's averaged measurement, its measured range,
the whitened residual cost of a set of edges, per-agent (:func:`refine`) and joint (:func:`joint_refine`)
Levenberg-Marquardt steps by message passing, and the mirror image of a set of positions across a line.
"""

from __future__ import annotations

import numpy as np

from .scenario import Scenario

#: the longest refinement step, in median measured ranges
MAX_STEP = 0.25
#: a reflection is taken when it lowers ``steps x cost`` (chi^2 units: twice the log-likelihood of the
#: averaged measurements) by more than DECISIVE; one not taken that raises it by less than RIVAL is a
#: rival (:func:`.initialization.reflection_search`).  Between the two the data has not decided: the steps double.
DECISIVE = 25.0
RIVAL = 9.0
#: joint Gauss-Newton steps after the refinement (:func:`joint_refine`) ...
JOINT_STEPS = 20
#: ... each solved by this many damped block-Jacobi rounds
JOINT_ROUNDS = 50
#: the messages of one :func:`joint_refine`: per step, positions, couplings, then the rounds
JOINT_MESSAGES = JOINT_STEPS * (JOINT_ROUNDS + 2)


def mean_measurements(scenario: Scenario, z: np.ndarray) -> np.ndarray:
    """Each edge's measurement averaged over the steps of ``z`` ``(T, E, M)`` (angles as offsets
    from the first step, wrapped)."""
    return mean_rows(scenario, np.arange(len(scenario.directed_edges)), z)


def mean_rows(scenario: Scenario, ks: np.ndarray, z: np.ndarray) -> np.ndarray:
    """:func:`mean_measurements` of the directed edges ``ks`` alone, ``z`` ``(T, len(ks), M)`` their rows
    (an agent's own measurements: the start's exchange, :mod:`.start_exchange`)."""
    z = np.ascontiguousarray(z, dtype=float)
    out = z.mean(axis=0)
    where = np.full(len(scenario.directed_edges), -1)
    where[ks] = np.arange(len(ks))
    for model, group in scenario.model_groups:
        sel = where[group]
        sel = sel[sel >= 0]
        if not len(sel):
            continue
        m = model.z_dim(scenario.d)
        zz = z[:, sel, :m]
        out[sel, :m] = zz[0] + model.residual(zz, zz[0][None]).mean(axis=0)
    return out


def edge_ranges(scenario: Scenario, z_bar: np.ndarray) -> np.ndarray:
    """The distance each directed edge measured (NaN for a bearing-only edge)."""
    r = np.full(len(scenario.directed_edges), np.nan)
    for model, ks in scenario.model_groups:
        if model.name in ("range", "range_bearing"):
            r[ks] = np.abs(z_bar[ks, 0])
        elif model.name == "relative":
            r[ks] = np.linalg.norm(z_bar[ks, : scenario.d], axis=1)
    return r


def into_disc(x: np.ndarray, centre: np.ndarray, radius: float | np.ndarray) -> np.ndarray:
    """``x`` (``(d,)`` or ``(n, d)``) projected onto the disc(s) of ``radius`` about ``centre``."""
    off = x - centre
    norm = np.linalg.norm(off, axis=-1, keepdims=True)
    scale = np.minimum(1.0, np.asarray(radius)[..., None] / np.maximum(norm, 1e-300))
    return centre + off * scale


def refine(scenario: Scenario, z_bar: np.ndarray, x: np.ndarray, rounds: int, radius: np.ndarray | None = None,
           damping: float = 0.5) -> tuple[np.ndarray, np.ndarray]:
    """``rounds`` synchronous Jacobi steps: every free agent i takes a damped Levenberg-Marquardt
    Gauss-Newton step on ``sum_j ||S_ij (z_ij - h(x_i, x_j))||^2`` over its own measurements, its
    neighbours' positions held at their last messages; a step is at most ``MAX_STEP`` x the median
    measured range, and agent i stays inside its disc ``radius[i]`` about the anchors' centroid
    (:func:`.initialization.bound`).  Returns the positions and each agent's whitened residual RMS."""
    n, d = scenario.n, scenario.d
    e = scenario.directed_edges
    free = np.ones(n, dtype=bool)
    free[list(scenario.anchors)] = False
    w = scenario.noise_information
    centre = scenario.anchor_positions.mean(axis=0)
    ranges = edge_ranges(scenario, z_bar)
    max_step = MAX_STEP * float(np.nanmedian(ranges)) if np.isfinite(ranges).any() else np.inf
    rms = np.zeros(n)
    for it in range(rounds + 1):
        grad = np.zeros((n, d))
        hess = np.zeros((n, d, d))
        sq = np.zeros(n)
        cnt = np.zeros(n)
        for model, ks in scenario.model_groups:
            m = model.z_dim(d)
            xi, xj = x[e[ks, 0]], x[e[ks, 1]]
            res = model.residual(z_bar[ks, :m], model.predict(xi, xj))  # (K, m)
            jac = model.jacobian(xi, xj)[..., :d]  # d h / d x_i, (K, m, d)
            wk = w[ks, :m, :m]
            wr = np.einsum("kab,kb->ka", wk, res)
            np.add.at(grad, e[ks, 0], np.einsum("kad,ka->kd", jac, wr))
            np.add.at(hess, e[ks, 0], np.einsum("kad,kab,kbe->kde", jac, wk, jac))
            np.add.at(sq, e[ks, 0], np.einsum("ka,ka->k", res, wr))
            np.add.at(cnt, e[ks, 0], m)
        rms = np.sqrt(sq / np.maximum(cnt, 1))
        if it == rounds:
            break
        lm = hess + (1e-9 + 1e-2 * np.trace(hess, axis1=1, axis2=2))[:, None, None] * np.eye(d)
        step = damping * np.linalg.solve(lm[free], grad[free][..., None])[..., 0]
        norm = np.linalg.norm(step, axis=1, keepdims=True)
        step *= np.minimum(1.0, max_step / np.maximum(norm, 1e-300))
        x = x.copy()
        x[free] += step  # Gauss-Newton on r = z - h: delta = (J^T W J)^-1 J^T W r
        if radius is not None:
            x[free] = into_disc(x[free], centre, radius[free])
    return x, rms


def joint_refine(scenario: Scenario, z_bar: np.ndarray, x: np.ndarray, steps: int = JOINT_STEPS,
                 rounds: int = JOINT_ROUNDS, radius: np.ndarray | None = None,
                 damping: float = 0.5, max_step: float | None = None,
                 active: np.ndarray | None = None, moving: np.ndarray | None = None) -> np.ndarray:
    """``steps`` Gauss-Newton steps on the whole network's cost ``sum_k ||z_k ⊖ h(x_i, x_j)||^2_{W_k}``
    at once.  :func:`refine` moves each agent against its neighbours held still, so it stops where no
    single agent can improve; a cluster of agents that must move together to come back stays
    deformed (at sigma = 1 on a 20-agent network, 8 agents 2-6 m off).  Here every directed edge k =
    (a, b) adds ``J_a^T W J_a``, ``J_b^T W J_b`` to the diagonal blocks of a and b, ``J_a^T W J_b`` to
    the coupling of the pair, and ``J^T W r`` to the gradients (``J = dh/dx``, ``r = z ⊖ h``); the
    system ``(H + lambda diag) delta = g`` (the Levenberg-Marquardt damping of :func:`refine`) is
    solved by ``rounds`` damped block-Jacobi rounds, in which agent i sets ``delta_i = D_i^-1 (g_i -
    sum_j H_ij delta_j)`` from its neighbours' last ``delta_j``.  Each step: one exchange of
    positions, one of the couplings of the neighbours' own measurements, then the rounds (``d``
    floats each).  A step is at most ``MAX_STEP`` x the median measured range per agent (or
    ``max_step``: a bearing-only network measures no range) and stays inside the disc ``radius``
    (:func:`.initialization.bound`), as in :func:`refine`.  ``active`` (a mask of agents): only the measurements between
    two active agents count and only active agents move (the placed part of a growing chain);
    ``moving``: only these agents move (the region of a trial reflection), the others held still."""
    n, d = scenario.n, scenario.d
    e = scenario.directed_edges
    free = np.ones(n, dtype=bool)
    free[list(scenario.anchors)] = False
    if active is not None:
        free &= active
    if moving is not None:
        free &= moving
    if not free.any() or steps <= 0:
        return x
    w = scenario.noise_information
    centre = scenario.anchor_positions.mean(axis=0)
    if max_step is None:
        ranges = edge_ranges(scenario, z_bar)
        max_step = MAX_STEP * float(np.nanmedian(ranges)) if np.isfinite(ranges).any() else np.inf
    for _ in range(steps):
        diag = np.zeros((n, d, d))
        grad = np.zeros((n, d))
        rows, cols, blocks = [], [], []
        for model, ks in scenario.model_groups:
            if active is not None:
                ks = ks[active[e[ks, 0]] & active[e[ks, 1]]]
            if moving is not None:
                ks = ks[moving[e[ks, 0]] | moving[e[ks, 1]]]
            m = model.z_dim(d)
            a, b = e[ks, 0], e[ks, 1]
            res = model.residual(z_bar[ks, :m], model.predict(x[a], x[b]))  # (K, m)
            jac = model.jacobian(x[a], x[b])  # (K, m, 2d)
            ja, jb = jac[..., :d], jac[..., d:]
            wk = w[ks, :m, :m]
            wa, wb = np.einsum("kab,kbd->kad", wk, ja), np.einsum("kab,kbd->kad", wk, jb)
            wr = np.einsum("kab,kb->ka", wk, res)
            np.add.at(diag, a, np.einsum("kad,kae->kde", ja, wa))
            np.add.at(diag, b, np.einsum("kad,kae->kde", jb, wb))
            np.add.at(grad, a, np.einsum("kad,ka->kd", ja, wr))
            np.add.at(grad, b, np.einsum("kad,ka->kd", jb, wr))
            coupling = np.einsum("kad,kae->kde", ja, wb)  # H_ab; H_ba is its transpose
            rows += [a, b]
            cols += [b, a]
            blocks += [coupling, coupling.transpose(0, 2, 1)]
        row, col, blk = np.concatenate(rows), np.concatenate(cols), np.concatenate(blocks)
        keep = free[row] & free[col]  # an anchor's delta is 0: its coupling drops out
        row, col, blk = row[keep], col[keep], blk[keep]
        lm = diag[free] + (1e-9 + 1e-2 * np.trace(diag[free], axis1=1, axis2=2))[:, None, None] * np.eye(d)
        inverse = np.linalg.inv(lm)
        delta = np.zeros((n, d))
        for _round in range(rounds):
            rhs = grad.copy()
            np.add.at(rhs, row, -np.einsum("kde,ke->kd", blk, delta[col]))
            new = np.zeros((n, d))
            new[free] = np.einsum("kde,ke->kd", inverse, rhs[free])
            delta = (1.0 - damping) * delta + damping * new
        norm = np.linalg.norm(delta, axis=1, keepdims=True)
        delta *= np.minimum(1.0, max_step / np.maximum(norm, 1e-300))
        x = x.copy()
        x[free] += delta[free]
        if radius is not None:
            x[free] = into_disc(x[free], centre, radius[free])
    return x


def edge_costs(scenario: Scenario, z_bar: np.ndarray, xi: np.ndarray, xj: np.ndarray,
               ks: np.ndarray, group_of: np.ndarray | None = None) -> np.ndarray:
    """``||z_k ⊖ h(x_i, x_j)||^2_{W_k}`` for the directed edges ``ks`` with their endpoints at ``xi``,
    ``xj`` (``(..., K, d)`` each): the whitened squared residuals of one step's noise.  ``group_of``:
    each directed edge's index in ``scenario.model_groups`` (:func:`edge_groups`), if already at hand."""
    out = np.zeros(np.broadcast_shapes(xi.shape, xj.shape)[:-1])
    w = scenario.noise_information
    g = (edge_groups(scenario) if group_of is None else group_of)[ks]
    for index, (model, _group) in enumerate(scenario.model_groups):
        sel = np.flatnonzero(g == index)
        if not len(sel):
            continue
        m = model.z_dim(scenario.d)
        k = ks[sel]
        res = model.residual(z_bar[k, :m], model.predict(xi[..., sel, :], xj[..., sel, :]))
        out[..., sel] = np.einsum("...ka,kab,...kb->...k", res, w[k, :m, :m], res)
    return out


def total_cost(scenario: Scenario, z_bar: np.ndarray, x: np.ndarray, ks: np.ndarray | None = None) -> float:
    """The network's cost of positions ``x`` ``(n, d)``: :func:`edge_costs` summed over the directed edges
    ``ks`` (every directed edge by default), one step's worth (multiply by the steps averaged in ``z_bar``
    for chi^2 units)."""
    e = scenario.directed_edges
    ks = np.arange(len(e)) if ks is None else ks
    return float(edge_costs(scenario, z_bar, x[e[ks, 0]], x[e[ks, 1]], ks).sum())


def edge_groups(scenario: Scenario) -> np.ndarray:
    out = np.zeros(len(scenario.directed_edges), dtype=int)
    for index, (_model, group) in enumerate(scenario.model_groups):
        out[group] = index
    return out


def reflect(p: np.ndarray, a: np.ndarray, b: np.ndarray) -> np.ndarray:
    """``p`` (``(..., d)``) mirrored across the line through ``a`` and ``b`` (2-D)."""
    u = (b - a) / np.linalg.norm(b - a, axis=-1, keepdims=True)
    q = p - a
    return a + 2.0 * np.sum(q * u, axis=-1, keepdims=True) * u - q
