"""The causal reference: the best estimate any algorithm can have with k exchanges per step.

With k message exchanges per measurement step, information travels at most k hops per step.
Agent i's estimate of data count t (measurements of steps ``0..t-1``, read after the step's
exchanges as the pooled reading is) can depend on agent m's measurement of step s only when
``ceil(dist(i, m) / k) <= t - s`` (agent i's own: ``s <= t - 1``), and on the anchor's known
position only when ``dist(i, anchor) <= k (t + 1)``.  The centralized posterior given exactly
that information — one linear solve per agent and step — is what an algorithm with unlimited
message sizes and perfect fusion would report.  Its mean minimizes the expected squared distance
to the centralized posterior mean among all estimates built from that information (the tower
property: ``E[mu_c | F_i] = E[x | F_i]``), so its gap and its error are the floor of every
algorithm with that communication: no pooling option, weight or message format goes below it.

Relative-position measurements only (the closed-form posterior).
"""

from __future__ import annotations

import networkx as nx
import numpy as np

from ..core.algorithms import centralized
from ..core.measurements import stacked_pair_information
from ..core.scenario import Scenario


def causal_means(scenario: Scenario, z: np.ndarray, rounds: int = 1) -> np.ndarray:
    """``(T+1, n, d)``: each agent's causal-reference mean of its own position at data count t."""
    if not scenario.linear:
        raise ValueError("the causal reference needs relative positions (a closed-form posterior)")
    n, d, steps = scenario.n, scenario.d, z.shape[0]
    big = n * d
    g = nx.Graph()
    g.add_nodes_from(range(n))
    g.add_edges_from(scenario.edges)
    dist = dict(nx.all_pairs_shortest_path_length(g))
    e = scenario.directed_edges
    idx = np.concatenate([e[:, :1] * d + np.arange(d), e[:, 1:] * d + np.arange(d)], axis=1)
    j_e, _ = stacked_pair_information(scenario.noise_information, np.zeros((len(e), d)))
    per_agent_info = np.zeros((n, big, big))  # one step of agent m's measurements
    for k in range(len(e)):
        per_agent_info[e[k, 0]][np.ix_(idx[k], idx[k])] += j_e[k]
    # cumulative information vectors of agent m's measurements: cum[m, s] = sum of steps < s
    cum = np.zeros((n, steps + 1, big))
    for t in range(steps):
        _, h_e = stacked_pair_information(scenario.noise_information, z[t])
        step_eta = np.zeros((n, big))
        np.add.at(step_eta, (e[:, 0, None], idx), h_e)
        cum[:, t + 1] = cum[:, t] + step_eta
    joint = centralized.prior(scenario)  # the anchors' strong priors, once they have arrived
    weak_info = np.full(big, scenario.prior.information)
    weak_eta = np.tile(scenario.prior.information * scenario.prior.mean_point(scenario.anchor_positions), n)
    out = np.zeros((steps + 1, n, d))
    alphas = np.array([scenario.alpha(t) for t in range(steps)])
    if not np.all(alphas == 1.0):
        raise ValueError("the causal reference assumes alpha_t = 1")
    for i in range(n):
        hops = np.array([int(np.ceil(dist[i][m] / rounds)) for m in range(n)])
        for t in range(steps + 1):
            info = np.diag(weak_info)
            eta = weak_eta.copy()
            for a in scenario.anchors:
                if dist[i][a] <= rounds * (t + 1):
                    sl = slice(a * d, a * d + d)
                    info[sl, sl] = joint.info[sl, sl]
                    eta[sl] = joint.eta[sl]
            counts = np.clip(t - np.maximum(hops, 1) + 1, 0, t)
            counts[i] = t
            info += np.tensordot(counts.astype(float), per_agent_info, axes=1)
            eta += cum[np.arange(n), counts].sum(axis=0)
            out[t, i] = np.linalg.solve(info, eta)[i * d: i * d + d]
    return out


__all__ = ["causal_means"]
