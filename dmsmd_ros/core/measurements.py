"""Measurements: the stream of every agent's measurements of its neighbours, and the likelihood update.

Each directed edge ``i -> j`` of a scenario has one measurement model
(:mod:`dmsmd_ros.core.likelihoods`: ``relative`` — the default, ``z_ij = x_j - x_i + v`` —
``range``, ``bearing``, ``range_bearing``) and a noise covariance ``R_ij``; agent i receives
one ``z_ij`` per neighbour at every step.  Steps are arrays ``(E, M)`` aligned with
``scenario.directed_edges``, ``M`` the largest measurement dimension of the scenario's models
(a model with fewer components leaves the rest zero).

Measurements are generated from ``(seed, t)`` alone, so the world node and the batch simulator
produce bit-identical streams step by step.
"""

from __future__ import annotations

from collections.abc import Callable, Sequence
from dataclasses import dataclass

import numpy as np

from .gaussian import InfoGaussian
from .likelihoods import MODELS
from .likelihoods import model as model_named
from .likelihoods.relative import relative_jacobian
from .limits import MAX_MEASUREMENT
from .scenario import Scenario
from .stacked import STACKED_LIKELIHOOD_MAX_DIM, linear_update

__all__ = ["Measurement", "for_agent", "fuse_linear", "generate", "generate_step", "likelihood_update",
           "pair_information", "relative_jacobian", "stacked_pair_information"]


@dataclass(frozen=True, init=False)
class Measurement:
    """Agent ``observer``'s measurement ``z`` of ``target`` at step ``step`` (noise covariance,
    measurement model by name).  A known-pose model's measurement (:class:`~.likelihoods.KnownPoseModel`)
    measures the variable ``target`` from the sensor pose ``pose``, which is given, not estimated."""

    observer: int
    target: int
    step: int
    z: np.ndarray
    noise_cov: np.ndarray
    model: str = "relative"
    pose: np.ndarray | None = None

    def __init__(self, observer: int, target: int, step: int, z: np.ndarray, noise_cov: np.ndarray,
                 model: str = "relative", pose: np.ndarray | None = None) -> None:
        d = self.__dict__  # frozen; written as Message is (algorithms/base.py)
        d["observer"] = observer
        d["target"] = target
        d["step"] = step
        d["z"] = z
        d["noise_cov"] = noise_cov
        d["model"] = model
        d["pose"] = pose


def generate_step(scenario: Scenario, seed: int, t: int) -> np.ndarray:
    """All measurements of step ``t``: ``(E, M)`` aligned with ``scenario.directed_edges``.

    ``z = h(x_i, x_j) + L w`` (angles wrapped) with ``L L^T = R_ij`` and ``w`` standard normal
    drawn from ``numpy.random.default_rng([seed, t])`` as one ``(E, M)`` array.
    """
    if t < 0 or seed < 0:
        raise ValueError("seed and step must be non-negative")
    e = scenario.directed_edges
    width = scenario.z_width
    rng = np.random.default_rng([seed, t])
    w = rng.standard_normal((len(e), width))
    if len(scenario.model_groups) == 1 and scenario.model_groups[0][0].z_dim(scenario.d) == width:
        model, _ = scenario.model_groups[0]  # one model on every edge (the common case): no gathering
        return model.sample(scenario.positions[e[:, 0]], scenario.positions[e[:, 1]], scenario.noise_chol, w)
    out = np.zeros((len(e), width))
    for model, ks in scenario.model_groups:
        m = model.z_dim(scenario.d)
        out[ks, :m] = model.sample(scenario.positions[e[ks, 0]], scenario.positions[e[ks, 1]],
                                   scenario.noise_chol[ks, :m, :m], w[ks, :m])
    return out


def generate(scenario: Scenario, seed: int, steps: int) -> np.ndarray:
    """Measurements of steps ``0..steps-1``: ``(steps, E, M)``."""
    if steps == 0:
        return np.zeros((0, len(scenario.directed_edges), scenario.z_width))
    return np.stack([generate_step(scenario, seed, t) for t in range(steps)])


def _edge(row: np.ndarray) -> str:
    return f"{int(row[0])}->{int(row[1])}"


def stream_problem(scenario: Scenario, z: np.ndarray) -> str | None:
    """Why ``z`` cannot be a measurement stream of ``scenario`` (None when it can): the shape
    ``(T, E, M)``, finite values of at most ``limits.MAX_MEASUREMENT`` (the wire's bound), each
    edge's model's own check (:meth:`PairModel.z_valid`: ranges >= 0, bearings in (-pi, pi]) and
    zeros beyond a narrower model's components."""
    e = scenario.directed_edges
    if z.ndim != 3 or z.shape[1:] != (len(e), scenario.z_width):
        return f"shape (T, {len(e)}, {scenario.z_width}) expected, got {z.shape}"
    if z.size and not float(np.max(np.abs(z))) <= MAX_MEASUREMENT:  # NaN compares false
        t, k = np.argwhere(~(np.abs(z) <= MAX_MEASUREMENT).all(axis=2))[0]
        return f"step {t}, edge {_edge(e[k])}: NaN, infinity or a magnitude above {MAX_MEASUREMENT:g}"
    for model, ks in scenario.model_groups:
        m = model.z_dim(scenario.d)
        if np.any(z[:, ks, m:]):
            t, r = np.argwhere(np.any(z[:, ks, m:], axis=2))[0]
            return f"step {t}, edge {_edge(e[ks[r]])}: components beyond the model's {m} must be 0"
        rows = z[:, ks, :m].reshape(-1, m)
        bad = np.flatnonzero(~model.z_valid(rows))
        if bad.size:
            t, r = divmod(int(bad[0]), len(ks))
            return f"step {t}, edge {_edge(e[ks[r]])}: {model.z_problem(rows[bad[0]])}"
    return None


def for_agent(scenario: Scenario, z_step: np.ndarray, agent: int, t: int) -> list[Measurement]:
    """Agent ``agent``'s measurements out of one step's ``(E, M)`` array."""
    return [Measurement(agent, target, t, z_step[k, :m], cov, name)
            for k, target, m, cov, name in scenario.measured_by[agent]]


def fuse_linear(measurements: Sequence[Measurement]) -> Measurement:
    """Several linear measurements of one pair as one: ``W = sum_k W_k``, ``z = W^-1 sum_k W_k z_k``,
    ``R = W^-1`` — their product of Gaussian factors exactly (``H^T W H`` and ``H^T W z`` are the sums
    of theirs); the step of the first.  For the forms that use one measurement per neighbour and step."""
    first = measurements[0]
    if any(not MODELS[m.model].linear or (m.observer, m.target) != (first.observer, first.target)
           for m in measurements):
        raise ValueError("fuse_linear: linear measurements of one pair expected")
    ws = [np.linalg.inv(m.noise_cov) for m in measurements]
    w = sum(ws)
    cov = np.linalg.inv(w)
    cov = 0.5 * (cov + cov.T)
    z = cov @ sum(wk @ m.z for wk, m in zip(ws, measurements, strict=True))
    return Measurement(first.observer, first.target, first.step, z, cov, first.model)


def likelihood_update(
    g: InfoGaussian,
    measurements: Sequence[Measurement],
    alpha: float,
    noise_information: Callable[[np.ndarray], np.ndarray],
    gvi=None,
) -> InfoGaussian:
    """Bayesian (tempered) update of ``g`` with an agent's measurements (``g`` holds every pair).

    All linear (relative positions): the closed form, each ``z_ij`` adds ``alpha H^T W H`` and
    ``alpha H^T W z`` on ``(x_i, x_j)`` (paper Lemma "Likelihood update").  Otherwise one GVI
    step over all of them (:func:`dmsmd_ros.core.gvi.pair_update`, options ``gvi``), in which a
    linear model contributes exactly the same terms.
    """
    if not measurements:
        return g
    if all(m.model in MODELS and MODELS[m.model].linear for m in measurements):
        if g.dim <= STACKED_LIKELIHOOD_MAX_DIM:  # small beliefs (the marginal form): one bincount for all
            j_pairs, hw = _stacked_pair_terms(measurements, noise_information)
            return linear_update(g, tuple((m.observer, m.target) for m in measurements), j_pairs, hw,
                                 np.array([m.z for m in measurements]), alpha)
        info = g.info.copy()
        eta = g.eta.copy()
        for m in measurements:
            idx = g.indices((m.observer, m.target))
            j_pair, hw = _pair_terms(noise_information(m.noise_cov))
            info[idx[:, None], idx] += alpha * j_pair
            eta[idx] += alpha * (hw @ m.z)
        return InfoGaussian(g.var_ids, info, eta, g.d)
    from .gvi import GviOptions, pair_update

    info, eta = pair_update(g.info, g.eta, measurement_groups(g, measurements, noise_information), alpha,
                            gvi or GviOptions())
    return InfoGaussian(g.var_ids, info, eta, g.d)


def measurement_groups(g: InfoGaussian, measurements: Sequence[Measurement],
                       noise_information: Callable[[np.ndarray], np.ndarray]) -> list[tuple]:
    """Per model: ``(model, pair indices (M, 2d) in g's layout, z (M, m), W (M, m, m))``; a known-pose
    model's group has the measured variable's indices ``(M, d)`` and the sensor poses as a fifth entry
    (:func:`dmsmd_ros.core.gvi.pair_update`)."""
    by_model: dict[str, list[Measurement]] = {}
    for m in measurements:
        by_model.setdefault(m.model, []).append(m)
    groups: list[tuple] = []
    for name, ms in by_model.items():
        model = model_named(name)
        z = np.stack([m.z for m in ms])
        w = np.stack([noise_information(m.noise_cov) for m in ms])
        if model.known_pose:
            groups.append((model, np.stack([g.indices((m.target,)) for m in ms]), z, w, np.stack([m.pose for m in ms])))
        else:
            groups.append((model, np.stack([g.indices((m.observer, m.target)) for m in ms]), z, w))
    return groups


def pair_information(noise_information: np.ndarray, z: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """Information ``(H^T W H, H^T W z)`` of one relative measurement over ``(x_i, x_j)``."""
    d = len(z)
    h = relative_jacobian(d)
    hw = h.T @ noise_information
    return hw @ h, hw @ z


_PAIR_CACHE: dict[bytes, tuple[np.ndarray, np.ndarray]] = {}
_STACKED_CACHE: dict[tuple, tuple[np.ndarray, np.ndarray]] = {}


def _stacked_pair_terms(measurements: Sequence[Measurement],
                        noise_information: Callable[[np.ndarray], np.ndarray]) -> tuple[np.ndarray, np.ndarray]:
    """``(H^T W H, H^T W)`` of the measurements' noise informations ``W = noise_information(R)``, stacked
    ``(M, 2d, 2d)``, ``(M, 2d, d)``; memoized by the covariances (an agent's measurements come with the
    same covariances every step) and the function."""
    key = (noise_information, *(np.ascontiguousarray(m.noise_cov, dtype=float).tobytes() for m in measurements))
    hit = _STACKED_CACHE.get(key)
    if hit is None:
        terms = [_pair_terms(noise_information(m.noise_cov)) for m in measurements]
        hit = (np.stack([t[0] for t in terms]), np.stack([t[1] for t in terms]))
        for a in hit:
            a.setflags(write=False)
        if len(_STACKED_CACHE) > 4096:
            _STACKED_CACHE.clear()
        _STACKED_CACHE[key] = hit
    return hit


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
    """:func:`pair_information` for many relative measurements at once: ``(E, 2d, 2d)``, ``(E, 2d)``."""
    h = relative_jacobian(z.shape[-1])
    hw = np.einsum("ak,eab->ekb", h, noise_information)  # H^T W, (E, 2d, d)
    return np.einsum("ekb,bl->ekl", hw, h), np.einsum("ekb,eb->ek", hw, z)
