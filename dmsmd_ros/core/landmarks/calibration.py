"""Calibrating the likelihood's weight from the robots' disagreement — honest covariances without the truth.

A camera's errors on real data are not independent from sighting to sighting: a robot that sights a
landmark a hundred times from one place makes nearly the same error a hundred times (a range bias
that depends on the distance, a heading error of the pose), so a posterior that counts every sighting
as independent is far too confident (on MR.CLAM Dataset 6 its NEES is in the hundreds).  Without the
truth the size of the excess can be read off the team itself: each robot alone (its own sightings,
centralized GVI, :func:`alone`) estimates every landmark it sees, and two robots' errors are nearly
independent of each other, so their difference ``d_ab = mu_a - mu_b`` has covariance about
``P_a + P_b`` if the covariances are honest.  The inflation

    kappa = mean over robot pairs (a, b) and shared landmarks of  d_ab^T (P_a + P_b)^-1 d_ab / d

is the factor by which they are too small (1 for honest ones).  :func:`calibrate` tempers every
sighting by ``1 / kappa`` (the step size ``alpha_t = 1 / kappa``, :class:`~dmsmd_ros.core.step_size.StepSize`):
the likelihood of ``N`` sightings then counts as ``N / kappa`` independent ones, and the covariances
grow by ``kappa``.  What the robots share — an error common to all of them, such as where the Vicon
marker sits on a landmark — does not show in their differences, so ``kappa`` is a lower bound of what
the truth would say; ``benchmarks/landmarks.md`` reports both.
"""

from __future__ import annotations

import itertools
from dataclasses import dataclass

import numpy as np

from ..step_size import StepSize
from .problem import LandmarkProblem
from .run import run


@dataclass(frozen=True)
class Calibration:
    kappa: float  # the inflation (1: honest)
    pairs: int  # robot pairs x shared landmarks it averages
    means: np.ndarray  # (n, L, d) each robot alone (NaN where it sees none)
    covs: np.ndarray  # (n, L, d, d)


def alone(problem: LandmarkProblem) -> tuple[np.ndarray, np.ndarray]:
    """Each robot's own estimate: centralized GVI of its sightings only, ``(n, L, d)`` and ``(n, L, d, d)``
    (NaN for the landmarks it never sights)."""
    obs = problem.observations
    n, n_lm, d = problem.n, problem.n_landmarks, problem.d
    means = np.full((n, n_lm, d), np.nan)
    covs = np.full((n, n_lm, d, d), np.nan)
    for a in range(n):
        mine = obs.agents == a
        seen = np.unique(obs.variables[mine])
        if not len(seen):
            continue
        remap = np.full(n_lm, -1)
        remap[seen] = np.arange(len(seen))
        own = type(obs)(n, len(seen), obs.times[mine], obs.agents[mine], remap[obs.variables[mine]], obs.poses[mine],
                        obs.z[mine])
        r = run(problem.with_options(observations=own, start=problem.windows.start), "centralized", record=False)
        means[a, seen] = r.final_means[0]
        covs[a, seen] = r.final_covs[0]
    return means, covs


def disagreement_inflation(means: np.ndarray, covs: np.ndarray) -> tuple[float, int]:
    """``kappa`` of the module docstring and the number of (pair, landmark) terms it averages."""
    terms = []
    for a, b in itertools.combinations(range(len(means)), 2):
        both = ~(np.isnan(means[a, :, 0]) | np.isnan(means[b, :, 0]))
        diff = means[a, both] - means[b, both]
        s = covs[a, both] + covs[b, both]
        terms.append(np.einsum("lx,lxy,ly->l", diff, np.linalg.inv(s), diff))
    all_terms = np.concatenate(terms) if terms else np.zeros(0)
    if not len(all_terms):
        raise ValueError("no landmark is seen by two robots: nothing to calibrate from")
    return float(all_terms.mean() / means.shape[-1]), len(all_terms)


def calibrate(problem: LandmarkProblem) -> tuple[Calibration, LandmarkProblem]:
    """``kappa`` from the robots alone, and ``problem`` with every sighting tempered by ``1 / kappa``
    (``problem``'s own step size must be the constant 1: the calibration replaces it)."""
    if problem.step_size != StepSize():
        raise ValueError("calibrate a problem whose step size is the constant 1")
    means, covs = alone(problem)
    kappa, pairs = disagreement_inflation(means, covs)
    kappa = max(kappa, 1.0)  # never more confident than independent sightings
    return Calibration(kappa, pairs, means, covs), problem.with_options(step_size=StepSize("constant", 1.0 / kappa))
