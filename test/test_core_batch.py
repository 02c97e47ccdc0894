"""The batch command and its results file: self-describing, enough to recompute the posterior."""

from __future__ import annotations

import json

import numpy as np
import pytest

from dmsmd_ros import batch
from dmsmd_ros.core import metrics
from dmsmd_ros.core.results import ResultsFileError, load_results
from dmsmd_ros.core.scenario import Prior, make_scenario, save_scenario
from dmsmd_ros.core.step_size import StepSize


def _posterior_from_file(data, step_sizes) -> np.ndarray:
    """The posterior means ``(n, d)`` from the file's arrays alone: prior + sum_t alpha_t sum_e H^T R^-1 H."""
    n, d = data["positions"].shape
    info = np.kron(np.diag(data["prior_information"]), np.eye(d))
    eta = info @ data["prior_mean"].ravel()
    for t, alpha in enumerate(step_sizes):
        for e, (i, j) in enumerate(data["directed_edges"]):
            w = np.linalg.inv(data["noise_cov"][e])
            for (p, sp), (q, sq) in [((i, -1), (i, -1)), ((i, -1), (j, 1)), ((j, 1), (i, -1)), ((j, 1), (j, 1))]:
                info[p * d : p * d + d, q * d : q * d + d] += alpha * sp * sq * w
            eta[i * d : i * d + d] -= alpha * w @ data["measurements"][t, e]
            eta[j * d : j * d + d] += alpha * w @ data["measurements"][t, e]
    return np.linalg.solve(info, eta).reshape(n, d)


def _own_means(data) -> np.ndarray:
    n = data["positions"].shape[0]
    return np.stack([data[f"estimator_{i}_means"][-1][list(data[f"estimator_{i}_var_ids"]).index(i)]
                     for i in range(n)])


def test_command_writes_a_results_file_that_recomputes_the_posterior(tmp_path, capsys):
    out = tmp_path / "run.npz"
    rc = batch.main(["--agents", "12", "--graph", "geometric", "--noise", "2", "--steps", "40",
                     "--algorithm", "marginal", "--seed", "7", "--out", str(out)])
    assert rc == 0
    text = capsys.readouterr().out
    assert "error[T]" in text and "gap to central" in text and "gap to exact" in text
    data = load_results(out)
    manifest = json.loads(str(data["manifest"]))
    for key in ("measurements", "noise_cov", "weights", "positions", "step_sizes", "estimator_K_info", "prior_mean",
                "prior_information"):
        assert key in manifest
    assert "agent K" in manifest["estimator_K_var_ids"]
    n, d = data["positions"].shape
    lam0, lam_a = data["prior"]
    anchors = list(data["anchors"])
    np.testing.assert_array_equal(data["prior_information"], [lam_a if i in anchors else lam0 for i in range(n)])
    np.testing.assert_allclose(data["prior_mean"][anchors], data["positions"][anchors])
    exact = _posterior_from_file(data, data["step_sizes"])
    own = _own_means(data)
    summary = json.loads(str(data["summary_json"]))
    assert summary["final_gap"] == pytest.approx(np.linalg.norm(own - exact, axis=1).mean(), rel=1e-6)
    assert summary["final_gap_exact"] == pytest.approx(summary["final_gap"], rel=1e-6)  # alpha_t = 1
    assert data["estimator_3_info"].shape[0] == 41
    # the summary's NEES leaves the anchor out (its covariance is its prior's)
    nees = []
    for i in range(n):
        if i in anchors:
            continue
        k = list(data[f"estimator_{i}_var_ids"]).index(i) * d
        cov = np.linalg.inv(data[f"estimator_{i}_info"][-1])[k : k + d, k : k + d]
        e = own[i] - data["positions"][i]
        nees.append(e @ np.linalg.solve(cov, e))
    assert summary["mean_nees"] == pytest.approx(np.mean(nees), rel=1e-6)


def test_results_file_with_a_prior_mean_and_a_step_size_schedule(tmp_path, capsys):
    """A centroid prior mean is in the file (the posterior recomputed from it); with alpha_t != 1 the
    centralized run is the SMD iterate, and the summary gives the gap to the exact posterior too."""
    sc = make_scenario("ring", 8, noise=2.0, anchors=(0, 3), prior=Prior(mean="centroid"),
                       step_size=StepSize("robbins_monro", a=1.0, t0=1.0, kappa=0.75))
    path = tmp_path / "ring.yaml"
    save_scenario(sc, path)
    out = tmp_path / "run.npz"
    assert batch.main(["--scenario", str(path), "--steps", "30", "--algorithm", "marginal", "--likelihood-scale",
                       "n", "--split-prior", "--seed", "3", "--out", str(out)]) == 0
    capsys.readouterr()
    data = load_results(out)
    free = [i for i in range(8) if i not in (0, 3)]
    np.testing.assert_allclose(data["prior_mean"][free], np.broadcast_to(sc.positions[[0, 3]].mean(axis=0), (6, 2)))
    assert not np.allclose(data["step_sizes"], 1.0)
    own = _own_means(data)
    smd = _posterior_from_file(data, data["step_sizes"])
    exact = _posterior_from_file(data, np.ones(30))
    summary = json.loads(str(data["summary_json"]))
    assert summary["final_gap"] == pytest.approx(np.linalg.norm(own - smd, axis=1).mean(), rel=1e-6)
    assert summary["final_gap_exact"] == pytest.approx(np.linalg.norm(own - exact, axis=1).mean(), rel=1e-6)
    assert summary["final_gap_exact"] > 2 * summary["final_gap"]


def test_command_with_scenario_file_and_errors(tmp_path, capsys):
    path = tmp_path / "ring.yaml"
    save_scenario(make_scenario("ring", 8), path)
    args = ["--scenario", str(path), "--steps", "5", "--algorithm", "gabp", "--out", str(tmp_path / "r.npz")]
    assert batch.main(args) == 0
    assert batch.main(["--scenario", str(tmp_path / "nope.yaml"), "--steps", "5"]) == 2
    assert "does not exist" in capsys.readouterr().err
    assert batch.main(["--agents", "8", "--graph", "torus", "--steps", "5"]) == 2
    assert "unknown graph 'torus'" in capsys.readouterr().err


def test_results_reader_rejects_foreign_files(tmp_path):
    p = tmp_path / "x.npz"
    np.savez(p, a=np.zeros(3))
    with pytest.raises(ResultsFileError, match="not a dmsmd_results"):
        load_results(p)
    (tmp_path / "y.npz").write_bytes(b"garbage")
    with pytest.raises(ResultsFileError, match="not a readable"):
        load_results(tmp_path / "y.npz")


def test_metrics_on_known_values():
    truth = np.array([[0.0, 0.0], [3.0, 4.0]])
    mu = np.array([[[0.0, 0.0], [0.0, 0.0]], [[0.0, 1.0], [3.0, 4.0]]])
    np.testing.assert_allclose(metrics.error(mu, truth), [2.5, 0.5])
    np.testing.assert_allclose(metrics.gap(mu, mu[::-1]), [3.0, 3.0])  # (1 + 5) / 2
    cov = np.broadcast_to(np.eye(2) * 4.0, (2, 2, 2, 2))
    np.testing.assert_allclose(metrics.nees(mu, cov, truth), [[0.0, 25 / 4], [1 / 4, 0.0]])


@pytest.mark.parametrize("graph, n, name", [("ring", 8, "ring8"), ("geometric", 12, "geometric12"),
                                            ("circulant:1,2", 10, "circulant_1_2_n10"),
                                            ("circulant_1_2_3", 8, "circulant_1_2_3_n8"),
                                            ("ring_diameters", 8, "ring_diameters8")])
def test_generated_scenario_names_are_safe_file_names(graph, n, name):
    assert make_scenario(graph, n).name == name


def test_the_default_results_file_has_no_colon_or_comma(tmp_path, monkeypatch, capsys):
    from dmsmd_ros.core.names import safe_stem

    monkeypatch.chdir(tmp_path)
    assert batch.main(["--agents", "10", "--graph", "circulant:1,2", "--steps", "5", "--seed", "0"]) == 0
    assert [p.name for p in (tmp_path / "results").iterdir()] == ["circulant_1_2_n10_marginal_seed0.npz"]
    # a scenario file's own name is made safe the same way
    save_scenario(make_scenario("line", 3, name="lab 3: a/b,c"), tmp_path / "odd.yaml")
    assert batch.main(["--scenario", str(tmp_path / "odd.yaml"), "--steps", "5"]) == 0
    assert (tmp_path / "results" / "lab_3_a_b_c_marginal_seed0.npz").exists()
    assert safe_stem("..::") == "run" and safe_stem("a.b-c_d") == "a.b-c_d"
