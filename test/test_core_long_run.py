"""Numerical health over long runs: 100,000 steps of DMSMD on the 8-ring with alpha = 1,
and of every option of the pooling algorithms (readings, likelihood scale n with the split
prior, 3 rounds, fastest-mixing weights, full-state consensus on measurements, heavy-ball pooling,
and the reading ``covariance: causal``).

Safeguards in the core: every marginal and every pooled information matrix is
symmetrized (``0.5 (L + L^T)``), and every Cholesky failure raises instead of being
patched; there is no cap on information.  This test shows they suffice: information
grows linearly (about ``c * t * deg / b`` per position), stays finite, symmetric and
positive definite, and the estimate stays accurate.  The engines are the vectorized ones,
equal to the per-agent step functions to 1e-12 (test_core_vectorized.py).
"""

from __future__ import annotations

import numpy as np
import pytest

from dmsmd_ros.core import measurements as meas
from dmsmd_ros.core.algorithms.base import scenario_reference
from dmsmd_ros.core.causal import honest
from dmsmd_ros.core.gaussian import InfoGaussian, mean
from dmsmd_ros.core.pooling import CONSENSUS_ON_MEASUREMENTS, PAPER, PoolingOptions
from dmsmd_ros.core.scenario import make_scenario
from dmsmd_ros.core.vectorized import make_engine

pytestmark = pytest.mark.slow

CM = CONSENSUS_ON_MEASUREMENTS
CASES = {
    "marginal paper": ("marginal", PAPER, "metropolis"),
    "marginal consensus on measurements": ("marginal", CM, "metropolis"),
    "marginal CM, 3 rounds": ("marginal", PoolingOptions(**{**CM.__dict__, "rounds": 3}), "metropolis"),
    "marginal CM, fastest weights": ("marginal", CM, "fastest"),
    "marginal updated, c = n": ("marginal", PoolingOptions(likelihood_scale="n", split_prior=True), "metropolis"),
    "full CM, 2 rounds": ("full", PoolingOptions(**{**CM.__dict__, "rounds": 2}), "metropolis"),
    "marginal CM, momentum auto": ("marginal", PoolingOptions(**{**CM.__dict__, "momentum": "auto"}), "metropolis"),
    "marginal CM, momentum auto, covariance causal": (
        "marginal", PoolingOptions(**{**CM.__dict__, "momentum": "auto", "covariance": "causal"}), "metropolis"),
    "full CM, momentum auto": ("full", PoolingOptions(**{**CM.__dict__, "momentum": "auto"}), "metropolis"),
}


def _healthy(g: InfoGaussian) -> float:
    """Finite, positive definite (Cholesky raises otherwise); returns the relative asymmetry."""
    assert np.all(np.isfinite(g.info)) and np.all(np.isfinite(g.eta))
    np.linalg.cholesky(g.info)
    return float(np.max(np.abs(g.info - g.info.T)) / np.max(np.abs(g.info)))


@pytest.mark.parametrize("case", list(CASES))
def test_hundred_thousand_steps_stay_healthy(case):
    algorithm, pooling, weights = CASES[case]
    sc = make_scenario("ring", 8, noise=1.0, weights=weights, pooling=pooling)
    eng = make_engine(sc, algorithm)
    reference = scenario_reference(sc)  # covariance: causal, read as the simulators read it
    steps, check_every = 100_000, 10_000
    errors = []
    for t in range(steps):
        for _ in range(eng.rounds):
            eng.combine()
        if (t + 1) % check_every == 0:  # the pooled reading: after the rounds, before the likelihood
            assert max(_healthy(eng.belief(i)) for i in range(sc.n)) < 1e-12
            if reference is not None:  # data count t: the reading's information too, and its bound
                for i in range(sc.n):
                    own = reference.own_covariance(i, t)
                    read = honest(eng.belief(i), i, own)
                    assert _healthy(read) < 1e-12
                    k = read.var_ids.index(i) * sc.d
                    cov = np.linalg.inv(read.info)[k: k + sc.d, k: k + sc.d]
                    assert np.linalg.eigvalsh(cov - own).min() > -1e-9 * np.trace(own)
        eng.adapt(meas.generate_step(sc, 5, t), 1.0)
        if (t + 1) % check_every == 0:
            assert max(_healthy(eng.belief(i)) for i in range(sc.n)) < 1e-12
            own = np.array([mean(eng.belief(i))[eng.belief(i).var_ids.index(i)] for i in range(sc.n)])
            errors.append(float(np.linalg.norm(own - sc.positions, axis=1).mean()))
    # information grows linearly (c times faster with the scale) and stays far below anything that could overflow
    lam = eng.belief(3).info
    c = pooling.scale(sc.n)
    assert 1e4 < lam.max() < c * 1e7
    # accurate, and not drifting: the error at the end is below its value after 10k steps
    assert errors[-1] < 0.01
    assert errors[-1] <= errors[0]
    assert eng.momentum.fallbacks == 0  # heavy-ball rounds never needed the safeguard


def test_hundred_thousand_range_steps_with_consensus_on_measurements():
    """The GVI likelihoods with the largest step the options make: c alpha_t = n."""
    from dmsmd_ros.core.scenario import Prior

    sc = make_scenario("circulant_1_2", 8, anchors=[0, 3, 5], measurement={"model": "range", "sigma": 0.1},
                       prior=Prior(mean="centroid"), pooling=CM)
    eng = make_engine(sc, "marginal")
    for t in range(100_000):
        eng.step(meas.generate_step(sc, 5, t), 1.0)
        if (t + 1) % 20_000 == 0:
            assert max(_healthy(eng.belief(i)) for i in range(sc.n)) < 1e-12
    own = np.array([mean(eng.belief(i))[eng.belief(i).var_ids.index(i)] for i in range(sc.n)])
    assert np.linalg.norm(own - sc.positions, axis=1).mean() < 0.05
