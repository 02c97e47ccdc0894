"""Does an estimate fit its own measurements?  A chi^2 test of each agent's residuals: a fold says so.

A folded network (a block mirrored or bent into another local optimum) does not look wrong from its
error alone, which needs the truth; but its agents' own measurements no longer fit: the ranges of
the edges across the fold are metres off.  For agent i, over the directed edges it measures,

    r_k = mean_t (z_kt ⊖ h(mu_i, mu_j))                    (the last ``window`` steps, angles wrapped)
    S_k = R_k / window + J_k Sigma_k J_k^T                  (the mean's noise and the estimate's spread)
    q_i = sum_k r_k^T S_k^-1 r_k ~ chi^2(sum_k m_k)

with ``J_k = dh/d(x_i, x_j)`` at the estimate and ``Sigma_k`` the covariance of the pair under the
belief used (an agent's own belief over ``(x_i, x_j)``, or, from the own-position estimates that the
batch and the recordings keep, ``Sigma_i`` and ``Sigma_j`` side by side).  Under the model, with the
estimate near the truth, ``q_i`` is at most chi^2 (an estimate fitted to the same measurements
leaves smaller residuals); the agent is *flagged* when the chance of ``q_i`` or more is below
:data:`LEVEL`.  Averaging over the window keeps the noise at ``R / window`` while a fold's residuals
stay: a range 0.1 m off at sigma 0.3 m is 2.4 standard deviations of the window's mean.  Anchors are
never flagged (their positions are known; large residuals there point at their neighbours).

A fold spread thin (a long block bent or mirrored by a little, each agent's edges a little off) can
pass every agent's test while the network as a whole is implausible.  The network's test is the
least-squares goodness of fit of the estimate on the window's means, with the measurement noise alone:

    G = window x sum_k r_k^T R_k^-1 r_k ~ at most chi^2(sum_k m_k)     (every directed edge k)

(an estimate fitted to these measurements leaves at most that; the ``d`` coordinates it fitted per free
agent make the bound conservative).  The network is *flagged* when the chance of ``G`` or more is below
:data:`LEVEL`.  It needs every agent's estimate, so the batch and the report run it, not an agent.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np
from scipy.stats import chi2

from .network_cost import mean_measurements, total_cost
from .scenario import Scenario

#: the chance, per agent, that an estimate which fits is flagged
LEVEL = 1e-3
#: steps whose measurements are averaged at most (the last ones; all of a shorter run)
WINDOW = 1000


@dataclass(frozen=True)
class FoldTest:
    statistic: np.ndarray  # (n,) q_i
    dof: np.ndarray  # (n,) its degrees of freedom (0: an agent that measures nothing)
    p_value: np.ndarray  # (n,) the chance of q_i or more under chi^2(dof) (1 where dof is 0)
    window: int  # the steps averaged
    anchors: tuple[int, ...] = ()  # never flagged: their positions are known (their residuals point at neighbours)

    @property
    def flagged(self) -> tuple[int, ...]:
        return tuple(int(i) for i in np.flatnonzero(self.p_value < LEVEL) if int(i) not in self.anchors)

    def warning(self, who: str = "the run") -> str | None:
        """One line naming the flagged agents, or None."""
        bad = self.flagged
        if not bad:
            return None
        shown = ", ".join(map(str, bad[:12])) + (", ..." if len(bad) > 12 else "")
        return (f"{who} does not fit its own measurements at {len(bad)} agent(s) ({shown}): their residuals of the "
                f"last {self.window} steps are implausible under their estimates (chi^2 test, p < {LEVEL:g}); "
                "the estimate has folded or not converged there")


@dataclass(frozen=True)
class NetworkFit:
    statistic: float  # G
    dof: int  # sum_k m_k
    p_value: float  # the chance of G or more under chi^2(dof) (1 where dof is 0)
    window: int

    @property
    def flagged(self) -> bool:
        return self.p_value < LEVEL

    def warning(self, who: str = "the run") -> str | None:
        """One line when the network as a whole does not fit its measurements, or None."""
        if not self.flagged:
            return None
        return (f"{who} as a whole does not fit its measurements: the residuals of the last {self.window} steps "
                f"give chi^2 {self.statistic:.1f} on {self.dof} components (p = {self.p_value:.2g} < {LEVEL:g}); "
                "a fold spread over many agents, or an estimate that has not converged")


def network_fit(scenario: Scenario, z: np.ndarray, means: np.ndarray, window: int = WINDOW) -> NetworkFit:
    """The network's goodness of fit (module docstring) of the estimates ``means`` ``(n, d)`` on the last
    ``window`` steps of ``z`` ``(T, E, M)``: ``G`` is the window times the network's cost of ``means`` on
    the window's mean measurements (:func:`.network_cost.total_cost`)."""
    z = np.asarray(z, dtype=float)[-window:]
    dof = sum(model.z_dim(scenario.d) * len(group) for model, group in scenario.model_groups)
    if not len(z) or dof == 0:
        return NetworkFit(0.0, dof, 1.0, len(z))
    stat = len(z) * total_cost(scenario, mean_measurements(scenario, z), means)
    return NetworkFit(stat, dof, float(chi2.sf(stat, dof)), len(z))


def edge_statistics(scenario: Scenario, z: np.ndarray, pair_means: np.ndarray,
                    pair_covs: np.ndarray, ks: np.ndarray | None = None) -> tuple[np.ndarray, np.ndarray]:
    """``(q_k, m_k)`` of every directed edge: ``z`` the window's measurements ``(W, E, M)``,
    ``pair_means`` ``(E, 2d)`` the estimate of ``(x_i, x_j)`` each edge is tested at, ``pair_covs``
    ``(E, 2d, 2d)`` its covariance.  ``ks``: of these directed edges only (``z`` ``(W, len(ks), M)``, the
    pairs one per edge of ``ks``: an agent's own edges, :func:`agent_test`)."""
    d = scenario.d
    window = len(z)
    ks_all = np.arange(len(scenario.directed_edges)) if ks is None else np.asarray(ks)
    where = np.full(len(scenario.directed_edges), -1)
    where[ks_all] = np.arange(len(ks_all))
    q = np.zeros(len(ks_all))
    dims = np.zeros(len(q), dtype=np.int64)
    for model, group in scenario.model_groups:
        sel = where[group]
        sel = sel[sel >= 0]
        if not len(sel):
            continue
        m = model.z_dim(d)
        xi, xj = pair_means[sel, :d], pair_means[sel, d:]
        h = model.predict(xi, xj)  # (K, m)
        r = model.residual(z[:, sel, :m], h[None]).mean(axis=0)  # (K, m)
        jac = model.jacobian(xi, xj)  # (K, m, 2d)
        noise = scenario.noise_cov[ks_all[sel], :m, :m]
        s = noise / window + np.einsum("kai,kij,kbj->kab", jac, pair_covs[sel], jac)
        q[sel] = np.einsum("ka,ka->k", r, np.linalg.solve(s, r[..., None])[..., 0])
        dims[sel] = m
    return q, dims


def agent_test(scenario: Scenario, i: int, z_rows: np.ndarray, var_ids: tuple[int, ...], mean: np.ndarray,
               cov: np.ndarray) -> FoldTest:
    """Agent ``i``'s own test under its own belief (what its status reports): ``z_rows`` ``(W, k_i, M)`` its
    measurements of the directed edges it observes (in the scenario's order) over the last ``W`` steps, its
    belief's ``mean`` and ``cov`` over ``var_ids`` (each of ``d`` coordinates), which hold ``i`` and its
    neighbours.  A :class:`FoldTest` of one agent (arrays of length 1)."""
    d = scenario.d
    e = scenario.directed_edges
    ks = np.flatnonzero(e[:, 0] == i)
    slot = {v: k for k, v in enumerate(var_ids)}
    idx = np.array([[slot[int(a)] * d + c for a in pair for c in range(d)] for pair in e[ks]], dtype=np.int64)
    pair_means = mean[idx] if len(ks) else np.zeros((0, 2 * d))
    pair_covs = cov[idx[:, :, None], idx[:, None, :]] if len(ks) else np.zeros((0, 2 * d, 2 * d))
    if len(z_rows) and len(ks):
        q, dims = edge_statistics(scenario, np.asarray(z_rows, dtype=float), pair_means, pair_covs, ks)
    else:
        q, dims = np.zeros(len(ks)), np.zeros(len(ks), dtype=np.int64)
    stat, dof = float(q.sum()), int(dims.sum())
    p = float(chi2.sf(stat, dof)) if dof > 0 else 1.0
    anchors = (0,) if i in scenario.anchors else ()
    return FoldTest(np.array([stat]), np.array([dof]), np.array([p]), len(z_rows), anchors)


def own_estimate_test(scenario: Scenario, z: np.ndarray, means: np.ndarray, covs: np.ndarray,
                      window: int = WINDOW) -> FoldTest:
    """The test of every agent at once from the own-position estimates ``means`` ``(n, d)`` and ``covs``
    ``(n, d, d)`` (agents' estimates of themselves, or one joint estimate's marginals), on the last
    ``window`` steps of ``z`` ``(T, E, M)``."""
    n, d = scenario.n, scenario.d
    z = np.asarray(z, dtype=float)[-window:]
    e = scenario.directed_edges
    pair_means = np.concatenate([means[e[:, 0]], means[e[:, 1]]], axis=1)
    pair_covs = np.zeros((len(e), 2 * d, 2 * d))
    pair_covs[:, :d, :d] = covs[e[:, 0]]
    pair_covs[:, d:, d:] = covs[e[:, 1]]
    q, dims = edge_statistics(scenario, z, pair_means, pair_covs) if len(z) else (np.zeros(len(e)), np.zeros(len(e)))
    stat = np.bincount(e[:, 0], q, minlength=n)
    dof = np.bincount(e[:, 0], dims, minlength=n).astype(np.int64)
    p = np.where(dof > 0, chi2.sf(stat, np.maximum(dof, 1)), 1.0)
    return FoldTest(stat, dof, p, len(z), tuple(scenario.anchors))


__all__ = ["LEVEL", "WINDOW", "FoldTest", "NetworkFit", "agent_test", "edge_statistics", "network_fit",
           "own_estimate_test"]
