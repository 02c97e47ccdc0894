"""The mapping benchmark and batch command on the tiny scenario: outputs, provenance, a results file that
describes itself well enough to recompute its scores with numpy alone (no timing assertions)."""

from __future__ import annotations

import json
import math
from pathlib import Path

import numpy as np
import pytest
import yaml
from mappingutil import tiny_dict
from scipy.special import ndtr
from test_bench import _csv, _json, _outputs

from dmsmd_ros.batch import main as batch_main
from dmsmd_ros.bench.__main__ import main as bench_main
from dmsmd_ros.core.results import ResultsFileError
from dmsmd_ros.mapping.results import FORMAT, load_mapping_results


@pytest.fixture
def tiny_file(tmp_path: Path) -> Path:
    p = tmp_path / "tiny.yaml"
    p.write_text(yaml.safe_dump(tiny_dict()))
    return p


def test_mapping_bench_tiny(tmp_path: Path, tiny_file: Path) -> None:
    out = tmp_path / "out"
    assert bench_main(["mapping", "--out", str(out), "--quiet", "--scenario", str(tiny_file), "--small-scenario",
                       str(tiny_file), "--steps", "24", "--small-steps", "8", "--robot-steps", "3",
                       "--eval-every", "8"]) == 0
    _outputs(out, "mapping", ("md", "json", "csv"))
    for fig in ("inputs", "predictions", "maps", "l1", "gaps", "fullcov"):
        assert (out / f"mapping_{fig}.png").read_bytes()[:8] == b"\x89PNG\r\n\x1a\n"
    data = _json(out / "mapping.json")
    assert {"centralized", "full", "marginal", "isolated", "marginal_c_robots", "marginal_c_one",
            "marginal_b1", "centralized_b1", "marginal_xi_authors", "marginal_sinkhorn",
            "centralized_alpha_n"} <= set(data["runs"])
    assert len(data["goals"]) == 6 and all(isinstance(g["met"], bool) for g in data["goals"])
    m = data["runs"]["marginal"]
    assert len(m["final"]["verification"]) == 3
    assert all(0 <= r["l1"] <= 1 and r["points"] > 0 for r in m["final"]["verification"])
    assert data["layout"]["total_weights"] == sum(data["layout"]["weights"])
    assert set(data["small_map"]["runs"]) == {"centralized", "centralized_full_covariance", "marginal",
                                              "full_covariance", "isolated"}
    rows = _csv(out / "mapping.csv")
    runs = {r["run"] for r in rows}
    assert "marginal" in runs and "small_full_covariance" in runs
    assert len([r for r in rows if r["run"] == "marginal"]) == 4 * 3 * 3  # steps 0, 8, 16, 24 x robots x sets
    md = (out / "mapping.md").read_text()
    assert "## Goals" in md and "the paper" in md and "![maps](mapping_maps.png)" in md


def test_mapping_batch_writes_a_self_describing_file(tmp_path: Path, tiny_file: Path, capsys) -> None:
    out = tmp_path / "r.npz"
    assert batch_main(["--mapping", str(tiny_file), "--steps", "20", "--eval-every", "10", "--out", str(out)]) == 0
    printed = capsys.readouterr().out
    assert "tiny: 3 robots holding" in printed and "results:" in printed
    r = load_mapping_results(out)
    assert str(r["format"]) == FORMAT
    manifest = json.loads(str(r["manifest"]))
    for key in r:
        generic = key
        for k in range(3):
            generic = generic.replace(f"_{k}_", "_K_")
        for kind in ("verification", "gap", "edge"):
            generic = generic.replace(f"curve_{kind}_", "curve_SET_")
        assert generic in manifest, key
    np.testing.assert_array_equal(r["eval_steps"], [0, 10, 20])
    # recompute robot 1's final verification L1 from the arrays alone
    g1, g2, cutoff = r["kernel"]
    pts, ids = r["feature_points"], r["estimator_1_ids"]
    ver = r["robot_1_verification"]
    kern = ids[ids < len(pts)]
    d2 = np.sum((ver[:, None, :2] - pts[kern][None]) ** 2, axis=2)
    phi = np.where(np.exp(-g2 * d2) > cutoff, g1 * np.exp(-g2 * d2), 0.0)
    phi = np.column_stack([phi, np.ones(len(ver))])  # the bias is the last held id
    mean, info = r["estimator_1_means"][-1], r["estimator_1_info"][-1]
    xi = float(r["xi"])
    p = ndtr(xi * (phi @ mean) / np.sqrt(1 + xi**2 * ((phi**2) @ (1 / info))))
    l1 = float(np.mean(np.abs(ver[:, 2] - p)))
    summary = json.loads(str(r["summary_json"]))
    assert l1 == pytest.approx(summary["robots"][1]["l1"], abs=1e-9)
    assert r["curve_verification_l1"][-1, 1] == pytest.approx(l1, abs=1e-9)
    assert not math.isnan(summary["mean_l1"])
    with pytest.raises(ResultsFileError):
        load_mapping_results(tmp_path / "missing.npz")


def test_mapping_batch_errors(tmp_path: Path, tiny_file: Path, capsys) -> None:
    bad = tmp_path / "bad.yaml"
    d = tiny_dict()
    d["features"]["gamma2"] = -1
    bad.write_text(yaml.safe_dump(d))
    assert batch_main(["--mapping", str(bad)]) == 2
    assert "error: features.gamma2 must be positive" in capsys.readouterr().err
    assert batch_main(["--mapping", str(tiny_file), "--xi", "wrong"]) == 2
    assert "estimation.xi" in capsys.readouterr().err
    assert batch_main(["--mapping", str(tiny_file), "--batch-size", "0"]) == 2
    assert "estimation.batch_size" in capsys.readouterr().err
    assert batch_main(["--mapping", str(tmp_path / "none.yaml")]) == 2
    assert "does not exist" in capsys.readouterr().err
