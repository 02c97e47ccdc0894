"""Centralized estimation — the oracle (paper eq. (cSMD) / (cSMD_update)).

One Gaussian over all positions; every agent's measurements of step t are
applied with step ``alpha_t``.  With ``alpha = 1`` and relative positions this is the
exact posterior ``p(x | z_0..z_{t-1})``, which :func:`posterior` also gives in one linear
solve.  With another step-size schedule it is the centralized SMD iterate (each step's
measurements weighed by ``alpha_t``), not the exact posterior; :func:`exact_posterior` is the
exact one whatever the schedule (the reference every accuracy figure is measured against).
With nonlinear models (ranges, bearings) every step is one GVI update of the joint
Gaussian with all the step's measurements (:func:`dmsmd_ros.core.gvi.pair_update`): the
centralized GVI reference of the distributed algorithms.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from ..gaussian import InfoGaussian
from ..gvi import pair_update
from ..measurements import stacked_pair_information
from ..priors import joint_prior
from ..scenario import Scenario
from ..step_size import StepSize


@dataclass(frozen=True)
class CentralState:
    step: int
    belief: InfoGaussian


def prior(scenario: Scenario) -> InfoGaussian:
    """The joint prior: weak on every position, strong on each anchor at its known position."""
    return joint_prior(scenario)


def init(scenario: Scenario) -> CentralState:
    return CentralState(0, prior(scenario))


def measurement_information(scenario: Scenario, z_step: np.ndarray, alpha: float) -> tuple[np.ndarray, np.ndarray]:
    """``alpha * sum_e H_e^T W_e H_e`` and ``alpha * sum_e H_e^T W_e z_e`` over all positions."""
    d, n = scenario.d, scenario.n
    j_e, h_e = stacked_pair_information(scenario.noise_information, z_step)
    e = scenario.directed_edges
    # scalar index of (x_i, x_j) for each measurement, shape (E, 2d)
    idx = np.concatenate([e[:, :1] * d + np.arange(d), e[:, 1:] * d + np.arange(d)], axis=1)
    info = np.zeros((n * d, n * d))
    np.add.at(info, (idx[:, :, None], idx[:, None, :]), alpha * j_e)
    eta = np.zeros(n * d)
    np.add.at(eta, idx, alpha * h_e)
    return info, eta


def step(scenario: Scenario, state: CentralState, z_step: np.ndarray) -> CentralState:
    """Apply all measurements of step ``state.step``."""
    b = state.belief
    alpha = scenario.alpha(state.step)
    if not scenario.linear:
        info, eta = pair_update(b.info, b.eta, measurement_groups(scenario, z_step), alpha, scenario.gvi)
        return CentralState(state.step + 1, InfoGaussian(b.var_ids, info, eta, b.d))
    info, eta = measurement_information(scenario, z_step, alpha)
    return CentralState(state.step + 1, InfoGaussian(b.var_ids, b.info + info, b.eta + eta, b.d))


def measurement_groups(scenario: Scenario, z_step: np.ndarray) -> list[tuple]:
    """Every measurement of a step by model: ``(model, pair indices (E_k, 2d), z (E_k, m), W (E_k, m, m))``."""
    d = scenario.d
    e = scenario.directed_edges
    out = []
    for model, ks in scenario.model_groups:
        m = model.z_dim(d)
        idx = np.concatenate([e[ks, :1] * d + np.arange(d), e[ks, 1:] * d + np.arange(d)], axis=1)
        out.append((model, idx, z_step[ks, :m], scenario.noise_information[ks, :m, :m]))
    return out


def posterior(scenario: Scenario, z: np.ndarray) -> InfoGaussian:
    """Posterior after the steps in ``z`` (``(T, E, d)``) — the same sums, formed at once
    (relative positions only: the nonlinear models have no closed-form posterior)."""
    if not scenario.linear:
        raise ValueError("the closed-form posterior needs relative positions; use the batch MAP "
                         "(dmsmd_ros.core.map_estimate) for nonlinear measurements")
    p = prior(scenario)
    info, eta = p.info.copy(), p.eta.copy()
    for t, z_t in enumerate(z):
        di, de = measurement_information(scenario, z_t, scenario.alpha(t))
        info += di
        eta += de
    return InfoGaussian(p.var_ids, info, eta, p.d)


def exact_posterior(scenario: Scenario, z: np.ndarray) -> InfoGaussian:
    """The exact posterior ``p(x | z)``: :func:`posterior` with ``alpha_t = 1`` whatever the
    scenario's step sizes (relative positions only)."""
    return posterior(scenario.with_step_size(StepSize()), z)


name = "centralized"
