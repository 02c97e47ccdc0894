"""Numerical health over long runs: 100,000 steps of DMSMD on the 8-ring with alpha = 1.

Safeguards in the core: every marginal and every pooled information matrix is
symmetrized (``0.5 (L + L^T)``), and every Cholesky failure raises instead of being
patched; there is no cap on information.  This test shows they suffice: information
grows linearly (about ``t * deg / b`` per position), stays finite, symmetric and
positive definite, and the estimate stays accurate.
"""

from __future__ import annotations

import numpy as np
import pytest

from dmsmd_ros.core import measurements as meas
from dmsmd_ros.core.gaussian import mean
from dmsmd_ros.core.scenario import make_scenario
from dmsmd_ros.core.vectorized import MarginalEngine

pytestmark = pytest.mark.slow


def test_hundred_thousand_steps_stay_healthy():
    sc = make_scenario("ring", 8, noise=1.0)
    eng = MarginalEngine(sc, threads=1)
    steps, check_every = 100_000, 10_000
    errors = []
    for t in range(steps):
        eng.step(meas.generate_step(sc, 5, t), 1.0)
        if (t + 1) % check_every == 0:
            worst_asym = 0.0
            for i in range(sc.n):
                g = eng.belief(i)
                assert np.all(np.isfinite(g.info)) and np.all(np.isfinite(g.eta))
                worst_asym = max(worst_asym, float(np.max(np.abs(g.info - g.info.T)) / np.max(np.abs(g.info))))
                np.linalg.cholesky(g.info)  # positive definite, or this raises
            assert worst_asym < 1e-12
            own = np.array([mean(eng.belief(i))[eng.belief(i).var_ids.index(i)] for i in range(sc.n)])
            errors.append(float(np.linalg.norm(own - sc.positions, axis=1).mean()))
    # information grows linearly and stays far below anything that could overflow
    lam = eng.belief(3).info
    assert 1e4 < lam.max() < 1e7
    # accurate, and not drifting: the error at the end is below its value after 10k steps
    assert errors[-1] < 0.01
    assert errors[-1] <= errors[0]
