"""Relative-position measurements — the one place that fixes their convention.

``z_ij = x_j - x_i + v``, ``v ~ N(0, R_ij)``: "where neighbour j is, seen from i"
(DESIGN.md §1).  As a linear-Gaussian model over the stacked pair ``(x_i, x_j)``
the Jacobian is ``H = [-I, I]``.  ``R_ij`` is a covariance; its information
``W_ij = R_ij^-1`` is computed once per edge by the scenario.

Measurements are generated from ``(seed, t)`` alone, so the world node and the
batch simulator produce bit-identical streams step by step.
"""

from __future__ import annotations

from collections.abc import Callable, Sequence
from dataclasses import dataclass
from functools import lru_cache

import numpy as np

from .gaussian import InfoGaussian
from .scenario import Scenario


@lru_cache(maxsize=8)
def relative_jacobian(d: int) -> np.ndarray:
    """``H = [-I, I]`` of ``z_ij`` with respect to ``(x_i, x_j)`` (read-only)."""
    eye = np.eye(d)
    h = np.concatenate([-eye, eye], axis=1)
    h.setflags(write=False)
    return h


def pair_information(noise_information: np.ndarray, z: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """Information ``(H^T W H, H^T W z)`` of one measurement over ``(x_i, x_j)``."""
    d = len(z)
    h = relative_jacobian(d)
    hw = h.T @ noise_information
    return hw @ h, hw @ z


@dataclass(frozen=True)
class Measurement:
    """Agent ``observer``'s measurement ``z`` of ``target`` at step ``step`` (noise covariance)."""

    observer: int
    target: int
    step: int
    z: np.ndarray
    noise_cov: np.ndarray


def generate_step(scenario: Scenario, seed: int, t: int) -> np.ndarray:
    """All measurements of step ``t``: ``(E, d)`` aligned with ``scenario.directed_edges``.

    ``z = x_j - x_i + L w`` with ``L L^T = R_ij`` and ``w`` standard normal drawn
    from ``numpy.random.default_rng([seed, t])``.
    """
    if t < 0 or seed < 0:
        raise ValueError("seed and step must be non-negative")
    e = scenario.directed_edges
    d = scenario.d
    rng = np.random.default_rng([seed, t])
    w = rng.standard_normal((len(e), d))
    chol = np.linalg.cholesky(scenario.noise_cov)
    true_rel = scenario.positions[e[:, 1]] - scenario.positions[e[:, 0]]
    return true_rel + np.einsum("eab,eb->ea", chol, w)


def generate(scenario: Scenario, seed: int, steps: int) -> np.ndarray:
    """Measurements of steps ``0..steps-1``: ``(steps, E, d)``."""
    if steps == 0:
        return np.zeros((0, len(scenario.directed_edges), scenario.d))
    return np.stack([generate_step(scenario, seed, t) for t in range(steps)])


def for_agent(scenario: Scenario, z_step: np.ndarray, agent: int, t: int) -> list[Measurement]:
    """Agent ``agent``'s measurements out of one step's ``(E, d)`` array."""
    e = scenario.directed_edges
    lo, hi = np.searchsorted(e[:, 0], [agent, agent + 1])  # edges are sorted by observer
    return [Measurement(agent, int(e[k, 1]), t, z_step[k], scenario.noise_cov[k]) for k in range(lo, hi)]


def likelihood_update(
    g: InfoGaussian,
    measurements: Sequence[Measurement],
    alpha: float,
    noise_information: Callable[[np.ndarray], np.ndarray],
) -> InfoGaussian:
    """Bayesian (tempered) update of ``g`` with an agent's relative measurements.

    Each ``z_ij`` adds ``alpha H^T W H`` and ``alpha H^T W z`` on ``(x_i, x_j)``
    (paper Lemma "Likelihood update"); ``g`` must hold both variables.
    """
    if not measurements:
        return g
    info = g.info.copy()
    eta = g.eta.copy()
    for m in measurements:
        idx = g.indices((m.observer, m.target))
        j_pair, hw = _pair_terms(noise_information(m.noise_cov))
        info[idx[:, None], idx] += alpha * j_pair
        eta[idx] += alpha * (hw @ m.z)
    return InfoGaussian(g.var_ids, info, eta, g.d)


_PAIR_CACHE: dict[bytes, tuple[np.ndarray, np.ndarray]] = {}


def _pair_terms(noise_information: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """``(H^T W H, H^T W)`` for one noise information, memoized (the same W recurs every step)."""
    key = noise_information.tobytes()
    terms = _PAIR_CACHE.get(key)
    if terms is None:
        h = relative_jacobian(len(noise_information))
        hw = h.T @ noise_information
        terms = (hw @ h, hw)
        if len(_PAIR_CACHE) > 4096:
            _PAIR_CACHE.clear()
        _PAIR_CACHE[key] = terms
    return terms


def stacked_pair_information(noise_information: np.ndarray, z: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """:func:`pair_information` for many measurements at once: ``(E, 2d, 2d)``, ``(E, 2d)``."""
    h = relative_jacobian(z.shape[-1])
    hw = np.einsum("ak,eab->ekb", h, noise_information)  # H^T W, (E, 2d, d)
    return np.einsum("ekb,bl->ekl", hw, h), np.einsum("ekb,eb->ek", hw, z)
