"""Diagonal Gaussians by global id: edge merging and pooling equal the dense operations and Lemma dgvis."""

from __future__ import annotations

import numpy as np
import pytest

from dmsmd_ros.core import gaussian
from dmsmd_ros.core.diagonal import (
    DiagGaussian,
    DiagonalError,
    common_ids,
    edge_merge,
    geometric_pool,
    index_map,
    marginal,
    merge_and_pool,
    problem,
)


def _random(rng: np.random.Generator, ids: np.ndarray) -> DiagGaussian:
    return DiagGaussian(ids, rng.normal(size=len(ids)), rng.uniform(0.2, 5.0, len(ids)))


def _dense(g: DiagGaussian) -> gaussian.InfoGaussian:
    return gaussian.InfoGaussian(tuple(int(i) for i in g.ids), np.diag(g.info), g.eta.copy(), 1)


def _setup(rng: np.random.Generator):
    """Robot i and three neighbours over scattered global ids (the bias 1000 is everyone's)."""
    own_ids = np.array([3, 17, 42, 77, 300, 512, 1000])
    nb_ids = [np.array([17, 42, 99, 1000]), np.array([3, 77, 300, 640, 1000]), np.array([5, 512, 1000])]
    own = _random(rng, own_ids)
    nbs = [_random(rng, ids) for ids in nb_ids]
    msgs = [marginal(nb, common_ids(own_ids, nb.ids)) for nb in nbs]  # p_ji over S_ij
    w = rng.dirichlet(np.ones(4))
    return own, nbs, msgs, w


@pytest.mark.parametrize("seed", range(5))
def test_merge_and_pool_equals_dense_operations(seed):
    rng = np.random.default_rng(seed)
    own, _, msgs, w = _setup(rng)
    v = merge_and_pool(own, msgs, w[0], w[1:])
    # dense: edge merge (Schur marginals of a diagonal matrix are selections), then geometric mean
    d_own = _dense(own)
    merged = [gaussian.edge_merge(d_own, _dense(m)) for m in msgs]
    ref = gaussian.geometric_mean([d_own, *merged], w)
    np.testing.assert_allclose(np.diag(ref.info), v.info, rtol=1e-13)
    np.testing.assert_allclose(ref.info - np.diag(np.diag(ref.info)), 0.0, atol=0)
    np.testing.assert_allclose(gaussian.mean(ref).ravel(), v.mean, rtol=1e-12, atol=1e-13)
    # the fused dense form of the package gives the same
    fused = gaussian.merge_and_pool(d_own, [(_dense(m), gaussian.marginalize(d_own, _dense(m).var_ids))
                                            for m in msgs], w[0], w[1:])
    np.testing.assert_allclose(np.diag(fused.info), v.info, rtol=1e-13)
    # and the unfused diagonal form: pooling of the edge-merged Gaussians
    unfused = geometric_pool([own, *[edge_merge(own, m) for m in msgs]], w)
    np.testing.assert_allclose(unfused.info, v.info, rtol=1e-13)
    np.testing.assert_allclose(unfused.mean, v.mean, rtol=1e-12, atol=1e-13)


def test_lemma_dgvis_with_explicit_index_matrices():
    """``Omega~_ji = R_ij Omega_j + S_ij Omega_i`` (as vectors of the diagonals), the neighbours' full estimates."""
    rng = np.random.default_rng(11)
    own, nbs, msgs, w = _setup(rng)
    d_i = len(own)
    info_v = w[0] * own.info
    eta_v = w[0] * own.info * own.mean
    for wj, nb in zip(w[1:], nbs, strict=True):
        r = np.zeros((d_i, len(nb)))  # R_ij[s_i, s_j] = 1 for a common variable
        for a, s in enumerate(own.ids):
            for b, t in enumerate(nb.ids):
                r[a, b] = float(s == t)
        s_mat = np.diag(1.0 - r.sum(axis=1))  # 1 where the variable is not j's
        info_t = r @ nb.info + s_mat @ own.info
        mu_t = r @ nb.mean + s_mat @ own.mean
        info_v += wj * info_t
        eta_v += wj * info_t * mu_t
    v = merge_and_pool(own, msgs, w[0], w[1:])
    np.testing.assert_allclose(v.info, info_v, rtol=1e-13)
    np.testing.assert_allclose(v.mean, eta_v / info_v, rtol=1e-12, atol=1e-13)


def test_entries_are_matched_by_id_not_position():
    own = DiagGaussian(np.array([2, 5, 9]), np.array([1.0, 2.0, 3.0]), np.array([1.0, 1.0, 1.0]))
    msg = DiagGaussian(np.array([9]), np.array([-3.0]), np.array([3.0]))  # position 0 in the message
    v = merge_and_pool(own, [msg], 0.5, [0.5])
    np.testing.assert_allclose(v.info, [1.0, 1.0, 2.0])
    np.testing.assert_allclose(v.mean, [1.0, 2.0, (0.5 * 3.0 + 0.5 * -9.0) / 2.0])
    np.testing.assert_array_equal(index_map(own.ids, np.array([5, 9])), [1, 2])
    with pytest.raises(DiagonalError, match=r"\[4\]"):
        index_map(own.ids, np.array([4]))
    with pytest.raises(DiagonalError, match="strictly increasing"):
        DiagGaussian(np.array([9, 2]), np.zeros(2), np.ones(2))
    with pytest.raises(DiagonalError, match="sum to 1"):
        merge_and_pool(own, [msg], 0.6, [0.6])


def test_problems_of_received_marginals():
    ok = DiagGaussian(np.array([1, 2]), np.zeros(2), np.ones(2))
    assert problem(ok) is None
    assert "finite" in problem(DiagGaussian(np.array([1, 2]), np.array([0.0, np.nan]), np.ones(2)))
    assert "information" in problem(DiagGaussian(np.array([1, 2]), np.zeros(2), np.array([1.0, -1.0])))
    assert "information" in problem(DiagGaussian(np.array([1, 2]), np.zeros(2), np.array([1.0, 1e20])))
    assert "magnitudes" in problem(DiagGaussian(np.array([1, 2]), np.array([0.0, 1e16]), np.ones(2)))
    assert "non-negative" in problem(DiagGaussian(np.array([-1, 2]), np.zeros(2), np.ones(2)))
    arr = np.zeros(2)
    g = DiagGaussian(np.array([1, 2]), arr, np.ones(2))
    arr[0] = 5.0  # the caller's array is copied
    assert g.mean[0] == 0.0
