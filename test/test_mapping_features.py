"""RBF featurization (sparse, canonical), per-robot feature subsets, held kernel mass."""

from __future__ import annotations

import numpy as np
import pytest

from dmsmd_ros.mapping.features import FeatureError, FeatureSet, Kernel, grid_points, select_by_threshold

RNG = np.random.default_rng(7)
POINTS = grid_points(10.0, 6.0, 10, 6)  # 60 features, 1 m apart
XY = RNG.uniform([-1, -1], [11, 7], (300, 2))


def test_exact_featurization_is_the_definition():
    fs = FeatureSet(POINTS, Kernel(2.0, 1.5, cutoff=0.0))
    ids = np.array([0, 3, 7, 20, 59, fs.bias_id])
    f = fs.index(ids).featurize(XY)
    direct = np.ones((len(XY), len(ids)))
    for c, s in enumerate(ids[:-1]):
        direct[:, c] = 2.0 * np.exp(-1.5 * np.sum((XY - POINTS[s]) ** 2, axis=1))
    np.testing.assert_allclose(f.dense(len(ids)), direct, rtol=1e-13, atol=0)
    np.testing.assert_allclose(fs.values(XY, ids), direct, rtol=1e-13, atol=0)


def test_cutoff_drops_only_small_kernels_and_rows_are_canonical():
    k = Kernel(1.0, 2.0, cutoff=1e-4)
    fs = FeatureSet(POINTS, k)
    fi = fs.everything
    f = fi.featurize(XY)
    dense = fs.values(XY, fs.all_ids)
    err = np.abs(f.dense(fs.n_weights) - dense)
    assert np.max(err) <= 1e-4 * k.gamma1  # what is dropped is below cutoff * gamma1
    kept = f.vals > 0
    assert np.all(f.vals[kept] > 1e-4 * k.gamma1 * 0.999)
    for c, v in zip(f.cols, f.vals, strict=True):  # increasing ids, the bias last, padding (0, 0) between
        real = c[:-1][v[:-1] > 0]
        assert np.all(np.diff(real) > 0) and c[-1] == fs.bias_id and v[-1] == 1.0
    # the same entries whether the points come one by one or all at once (what the engine relies on)
    for i in (0, 17, 123):
        one = fi.featurize(XY[i:i + 1])
        w = one.cols.shape[1] - 1
        np.testing.assert_array_equal(one.cols[0, :w], f.cols[i, :w])
        np.testing.assert_array_equal(one.vals[0, :w], f.vals[i, :w])
        assert np.all(f.vals[i, w:-1] == 0)


def test_held_mass():
    fs = FeatureSet(POINTS, Kernel(1.0, 2.0, cutoff=1e-6))
    left = np.flatnonzero(POINTS[:, 0] < 5)
    assert np.allclose(fs.everything.held_mass(XY[(XY[:, 0] > 0) & (XY[:, 0] < 10)]), 1.0)
    m = fs.index(left).held_mass(np.array([[1.0, 3.0], [5.0, 3.0], [9.5, 3.0], [100.0, 100.0]]))
    assert m[0] > 0.999 and 0.3 < m[1] < 0.7 and m[2] < 1e-6
    assert np.isnan(m[3])  # no kernel reaches it


def test_select_by_threshold_matches_brute_force():
    path = np.array([[1.0, 1.0], [8.0, 1.0], [8.0, 5.0]])
    dense = np.concatenate([np.linspace(path[0], path[1], 7001), np.linspace(path[1], path[2], 4001)])
    brute = np.min(np.linalg.norm(POINTS[:, None, :] - dense[None], axis=2), axis=1)
    for th in (0.5, 1.2, 2.0):
        np.testing.assert_array_equal(select_by_threshold(POINTS, path, th), np.flatnonzero(brute <= th + 1e-6))


@pytest.mark.parametrize("kw, key", [({"gamma1": 0.0}, "gamma1"), ({"gamma2": -1.0}, "gamma2"),
                                     ({"gamma2": float("nan")}, "gamma2"), ({"cutoff": 1.5}, "cutoff")])
def test_kernel_parameters(kw, key):
    with pytest.raises(FeatureError, match=f"features.{key}"):
        Kernel(**kw)


def test_ids_must_be_sorted_and_known():
    fs = FeatureSet(POINTS)
    for bad in ([3, 1], [0, 0], [61], [-1]):
        with pytest.raises(FeatureError):
            fs.index(np.array(bad))
