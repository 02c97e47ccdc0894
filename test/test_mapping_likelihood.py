"""The Bernoulli–sigmoid GVI expectations against numerical quadrature, and the GVI step they feed.

Tolerances: the probit forms are exact identities for ``E[Phi(xi a)]`` and ``E[xi N(xi a)]``
(checked to 1e-9 by adaptive quadrature and by tensor Gauss–Hermite in three dimensions); as
approximations of the sigmoid expectations ``E[s(a)]``, ``E[s'(a)]`` they are within 0.02
(measured here: at most 0.0174 and 0.0116 for xi = sqrt(pi/8) on m in [-6, 6], s2 up to 25).
"""

from __future__ import annotations

import math

import numpy as np
import pytest
from scipy import integrate
from scipy.special import ndtr

from dmsmd_ros.core.gvi import natural_gradient_step
from dmsmd_ros.core.likelihoods import bernoulli_sigmoid as bs

CASES = [(m, s2) for m in (-5.0, -1.3, 0.0, 0.4, 2.7, 6.0) for s2 in (0.05, 0.7, 3.0, 20.0)]


def _gauss(a: float, m: float, s2: float) -> float:
    return math.exp(-((a - m) ** 2) / (2 * s2)) / math.sqrt(2 * math.pi * s2)


def _quad(f, m: float, s2: float) -> float:
    s = math.sqrt(s2)
    return integrate.quad(lambda a: f(a) * _gauss(a, m, s2), m - 14 * s, m + 14 * s, epsabs=1e-13, epsrel=1e-12,
                          limit=200)[0]


@pytest.mark.parametrize("xi", [bs.XI_PROBIT, bs.XI_AUTHORS])
def test_probit_expectations_equal_quadrature(xi):
    for m, s2 in CASES:
        for y in (0.0, 1.0):
            r, gamma = bs.point_terms(np.array(y), np.array(m), np.array(s2), xi)
            assert r == pytest.approx(_quad(lambda a, y=y: y - ndtr(xi * a), m, s2), abs=1e-9)
            pdf = _quad(lambda a: xi * math.exp(-0.5 * (xi * a) ** 2) / math.sqrt(2 * math.pi), m, s2)
            assert gamma == pytest.approx(pdf, abs=1e-9)


def test_probit_approximates_the_sigmoid_expectations():
    worst_mean = worst_slope = 0.0
    for m, s2 in CASES:
        r, gamma = bs.point_terms(np.array(1.0), np.array(m), np.array(s2), bs.XI_PROBIT)
        worst_mean = max(worst_mean, abs((1 - r) - _quad(lambda a: float(bs.sigmoid(a)), m, s2)))
        slope = _quad(lambda a: float(bs.sigmoid(a) * (1 - bs.sigmoid(a))), m, s2)
        worst_slope = max(worst_slope, abs(gamma - slope))
    assert worst_mean < 0.02 and worst_slope < 0.02
    assert worst_mean > 1e-3  # an approximation, not the same function


def test_vector_expectations_equal_gauss_hermite_in_three_dimensions():
    """``g = E[(y - Phi(xi a)) phi]`` and ``p = E[xi N(xi a)] phi**2`` over theta ~ N(mu, diag(var)) in R^3."""
    mean, var = np.array([0.8, -1.1, 0.3]), np.array([0.5, 0.2, 1.3])
    cols = np.array([[0, 1, 2], [2, 0, 0]])  # two points; the second has one real entry (and padding)
    vals = np.array([[0.7, 0.4, 1.0], [1.0, 0.0, 0.0]])
    y = np.array([1.0, 0.0])
    xi = bs.XI_PROBIT
    g, p = bs.expectations(cols, vals, y, mean, var, xi)
    x, w = np.polynomial.hermite_e.hermegauss(60)  # probabilists' Hermite: weight exp(-x^2 / 2)
    w = w / w.sum()
    t = np.stack(np.meshgrid(x, x, x, indexing="ij"), axis=-1).reshape(-1, 3) * np.sqrt(var) + mean
    wt = np.einsum("i,j,k->ijk", w, w, w).ravel()
    g_ref, p_ref = np.zeros(3), np.zeros(3)
    for b in range(2):
        phi = np.zeros(3)
        np.add.at(phi, cols[b], vals[b])
        a = t @ phi
        g_ref += phi * np.sum(wt * (y[b] - ndtr(xi * a)))
        p_ref += phi**2 * np.sum(wt * xi * np.exp(-0.5 * (xi * a) ** 2) / math.sqrt(2 * math.pi))
    np.testing.assert_allclose(g, g_ref, atol=1e-10)
    np.testing.assert_allclose(p, p_ref, atol=1e-10)


def test_dense_form_agrees_with_the_sparse_one_on_a_diagonal_covariance():
    rng = np.random.default_rng(1)
    mean, var = rng.normal(size=5), rng.uniform(0.1, 2, 5)
    phi = rng.uniform(0, 1, (4, 5))
    y = np.array([1.0, 0.0, 1.0, 1.0])
    cols = np.tile(np.arange(5), (4, 1))
    g, p = bs.expectations(cols, phi, y, mean, var, 0.61)
    s2 = (phi**2) @ var
    gd, pd = bs.expectations_dense(phi, y, mean, s2, 0.61)
    np.testing.assert_allclose(gd, g, rtol=1e-13)
    np.testing.assert_allclose(np.diag(pd), p, rtol=1e-13)
    np.testing.assert_allclose(pd, pd.T, rtol=0, atol=1e-15)


def test_one_gvi_step_moves_toward_the_label():
    mean, info = np.zeros(2), np.ones(2)
    cols, vals = np.array([[0, 1]]), np.array([[0.9, 1.0]])
    for y, sign in ((1.0, 1), (0.0, -1)):
        g, p = bs.expectations(cols, vals, np.array([y]), mean, 1 / info, bs.XI_PROBIT)
        new_info, eta = natural_gradient_step(info, mean, g, p, 1.0)
        assert np.all(new_info > info)
        assert np.all(np.sign(eta / new_info) == sign)
        np.testing.assert_allclose(new_info - info, p)  # diagonal -E[Hess] added


def test_predictive_and_log_predictive():
    m, s2 = np.array([-3.0, 0.0, 2.0]), np.array([0.5, 1.0, 40.0])
    p = bs.predictive(m, s2, bs.XI_PROBIT)
    assert p[1] == 0.5 and p[0] < 0.5 < p[2]
    np.testing.assert_allclose(bs.log_predictive(np.ones(3), m, s2, bs.XI_PROBIT), np.log(p), rtol=1e-12)
    np.testing.assert_allclose(bs.log_predictive(np.zeros(3), m, s2, bs.XI_PROBIT), np.log1p(-p), rtol=1e-12)
    assert np.isfinite(bs.log_predictive(np.zeros(1), np.array([80.0]), np.zeros(1), 1.0)).all()


def test_xi_choices():
    assert bs.resolve_xi("sqrt_pi_8") == pytest.approx(math.sqrt(math.pi / 8))
    assert bs.resolve_xi("authors") == 0.61 and bs.resolve_xi(0.7) == 0.7
    for bad in ("probit", 0, -1.0, 3.0, True):
        with pytest.raises(ValueError, match="xi"):
            bs.resolve_xi(bad)
