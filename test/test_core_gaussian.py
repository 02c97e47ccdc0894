"""Information-form identities against covariance-form brute force (property-based)."""

from __future__ import annotations

import numpy as np
import pytest
from conftest import random_spd
from hypothesis import given, settings
from hypothesis import strategies as st

from dmsmd_ros.core.gaussian import (
    InfoGaussian,
    NotPositiveDefiniteError,
    check_information,
    covariance,
    edge_merge,
    geometric_mean,
    linear_gaussian_update,
    marginal_moments,
    marginalize,
    mean,
)

D = 2


def random_gaussian(
    rng: np.random.Generator, var_ids: tuple[int, ...], cond: float = 1e3
) -> tuple[InfoGaussian, np.ndarray, np.ndarray]:
    k = len(var_ids) * D
    cov = random_spd(rng, k, cond)
    mu = rng.normal(scale=5.0, size=k)
    return InfoGaussian.from_moments(var_ids, mu, cov, D), mu, cov


cases = st.tuples(st.integers(0, 2**32 - 1), st.integers(2, 6), st.floats(1.0, 1e5))


def gaussian_of_case(case):
    """(rng, var_ids, Gaussian, mu, cov) of a hypothesis case (seed, variables, condition number)."""
    seed, k, cond = case
    rng = np.random.default_rng(seed)
    ids = tuple(int(v) for v in rng.permutation(20)[:k])
    return (rng, ids, *random_gaussian(rng, ids, cond))


@settings(max_examples=60, deadline=None)
@given(cases)
def test_marginal_is_covariance_subblock(case):
    rng, ids, g, mu, cov = gaussian_of_case(case)
    keep = tuple(int(v) for v in rng.permutation(ids)[: rng.integers(1, len(ids) + 1)])
    m = marginalize(g, keep)
    idx = g.indices(keep)
    np.testing.assert_allclose(covariance(m), cov[np.ix_(idx, idx)], rtol=1e-8, atol=1e-10 * np.abs(cov).max())
    np.testing.assert_allclose(mean(m).ravel(), mu[idx], rtol=1e-8, atol=1e-8)


@settings(max_examples=60, deadline=None)
@given(cases)
def test_edge_merge_is_conditional_times_incoming_marginal(case):
    """p~(x) = p_i(R | S) p_j(S), built in covariance form by hand."""
    seed, k, cond = case
    rng = np.random.default_rng(seed)
    ids = tuple(range(k))
    own, mu, cov = random_gaussian(rng, ids, cond)
    s_vars = tuple(sorted(int(v) for v in rng.permutation(ids)[: rng.integers(1, k + 1)]))
    r_vars = tuple(v for v in ids if v not in s_vars)
    inc, mu_j, cov_j = random_gaussian(rng, s_vars, cond)
    merged = edge_merge(own, inc)
    s, r = own.indices(s_vars), own.indices(r_vars)
    # covariance-form brute force
    gain = cov[np.ix_(r, s)] @ np.linalg.inv(cov[np.ix_(s, s)])
    cond_cov = cov[np.ix_(r, r)] - gain @ cov[np.ix_(s, r)]
    exp_mu = np.empty(k * D)
    exp_cov = np.empty((k * D, k * D))
    exp_mu[s] = mu_j
    exp_mu[r] = mu[r] + gain @ (mu_j - mu[s])
    exp_cov[np.ix_(s, s)] = cov_j
    exp_cov[np.ix_(r, s)] = gain @ cov_j
    exp_cov[np.ix_(s, r)] = (gain @ cov_j).T
    exp_cov[np.ix_(r, r)] = cond_cov + gain @ cov_j @ gain.T
    scale = np.abs(exp_cov).max()
    np.testing.assert_allclose(covariance(merged), exp_cov, rtol=1e-7, atol=1e-9 * scale)
    np.testing.assert_allclose(mean(merged).ravel(), exp_mu, rtol=1e-7, atol=1e-7 * max(1, np.abs(exp_mu).max()))


@settings(max_examples=40, deadline=None)
@given(cases, st.integers(2, 5))
def test_geometric_mean_matches_weighted_log_densities(case, m):
    """log prod p_j^{w_j} = sum w_j log p_j up to a constant: compare differences at points."""
    seed, k, cond = case
    rng = np.random.default_rng(seed)
    ids = tuple(range(k))
    parts = [random_gaussian(rng, ids, cond) for _ in range(m)]
    w = rng.dirichlet(np.ones(m))
    pooled = geometric_mean([p[0] for p in parts], w)

    def logpdf(mu, cov, x):
        diff = x - mu
        return -0.5 * diff @ np.linalg.solve(cov, diff)

    pm, pc = mean(pooled).ravel(), covariance(pooled)
    for _ in range(5):
        x, y = rng.normal(scale=5.0, size=(2, k * D))
        lhs = logpdf(pm, pc, x) - logpdf(pm, pc, y)
        rhs = sum(wj * (logpdf(p[1], p[2], x) - logpdf(p[1], p[2], y)) for wj, p in zip(w, parts, strict=True))
        assert lhs == pytest.approx(rhs, rel=1e-7, abs=1e-7)


@settings(max_examples=60, deadline=None)
@given(cases, st.floats(0.05, 1.0))
def test_likelihood_update_is_kalman_update(case, alpha):
    """Tempered update = Kalman update with noise R / alpha (covariance form)."""
    seed, k, cond = case
    rng = np.random.default_rng(seed)
    ids = tuple(range(k))
    g, mu, cov = random_gaussian(rng, ids, cond)
    on = tuple(sorted(int(v) for v in rng.permutation(ids)[:2]))
    rows = int(rng.integers(1, 4))
    h = rng.normal(size=(rows, len(on) * D))
    r = random_spd(rng, rows, 10.0)
    z = rng.normal(size=rows)
    w = np.linalg.inv(r)
    post = linear_gaussian_update(g, on, h, w, z, alpha)
    full_h = np.zeros((rows, k * D))
    full_h[:, g.indices(on)] = h
    s = full_h @ cov @ full_h.T + r / alpha
    gain = cov @ full_h.T @ np.linalg.inv(s)
    exp_mu = mu + gain @ (z - full_h @ mu)
    exp_cov = cov - gain @ full_h @ cov
    np.testing.assert_allclose(covariance(post), exp_cov, rtol=1e-6, atol=1e-9 * np.abs(cov).max())
    np.testing.assert_allclose(mean(post).ravel(), exp_mu, rtol=1e-6, atol=1e-6)


def test_marginal_moments_match_joint(rng):
    g, mu, cov = random_gaussian(rng, (3, 1, 7))
    m, c = marginal_moments(g, 1)
    np.testing.assert_allclose(m, mu[2:4], rtol=1e-10)
    np.testing.assert_allclose(c, cov[2:4, 2:4], rtol=1e-9)


@settings(max_examples=40, deadline=None)
@given(cases)
def test_marginal_moments_of_every_variable_match_the_covariance_form(case):
    _, ids, g, mu, cov = gaussian_of_case(case)
    for pos, v in enumerate(ids):
        m, c = marginal_moments(g, v)
        block = slice(pos * D, pos * D + D)
        np.testing.assert_allclose(m, mu[block], rtol=1e-6, atol=1e-9 * np.abs(mu).max())
        np.testing.assert_allclose(c, cov[block, block], rtol=1e-6, atol=1e-9 * np.abs(cov).max())
        assert np.array_equal(c, c.T)


@pytest.mark.parametrize(
    "matrix, reason",
    [
        (np.array([[1.0, 2.0], [0.0, 1.0]]), "not symmetric"),
        (np.array([[1.0, 0.0], [0.0, -1.0]]), "not positive definite"),
        (np.array([[1.0, np.nan], [np.nan, 1.0]]), "non-finite"),
    ],
)
def test_check_information_names_the_problem(matrix, reason):
    with pytest.raises(NotPositiveDefiniteError, match=reason):
        check_information(matrix)


def test_shapes_and_duplicates_are_rejected():
    with pytest.raises(ValueError, match="shape mismatch"):
        InfoGaussian((0, 1), np.eye(3), np.zeros(3))
    with pytest.raises(ValueError, match="repeated"):
        InfoGaussian((0, 0), np.eye(4), np.zeros(4))
    with pytest.raises(ValueError, match="sum to 1"):
        g = InfoGaussian((0,), np.eye(2), np.zeros(2))
        geometric_mean([g, g], [0.5, 0.6])


@settings(max_examples=40, deadline=None)
@given(cases, st.integers(1, 4))
def test_fused_merge_and_pool_equals_geometric_mean_of_edge_merges(case, m):
    from dmsmd_ros.core.gaussian import merge_and_pool

    seed, k, cond = case
    rng = np.random.default_rng(seed)
    ids = tuple(range(k))
    own, _, _ = random_gaussian(rng, ids, cond)
    w = rng.dirichlet(np.ones(m + 1))
    merges = []
    for _ in range(m):
        s_vars = tuple(sorted(int(v) for v in rng.permutation(ids)[: rng.integers(1, k + 1)]))
        inc, _, _ = random_gaussian(rng, s_vars, cond)
        merges.append((inc, marginalize(own, s_vars)))
    fused = merge_and_pool(own, merges, w[0], w[1:])
    plain = geometric_mean([own] + [edge_merge(own, inc, om) for inc, om in merges], w)
    scale = np.abs(plain.info).max()
    np.testing.assert_allclose(fused.info, plain.info, rtol=0, atol=1e-12 * scale)
    np.testing.assert_allclose(fused.eta, plain.eta, rtol=0, atol=1e-12 * max(1.0, np.abs(plain.eta).max()))
