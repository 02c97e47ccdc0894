"""The real-data benchmark on the committed excerpt of the Intel log and a tiny synthetic floor: outputs,
goals, variants, the timed child process; a missing log stops it with one line (no timing assertions)."""

from __future__ import annotations

from pathlib import Path

import pytest
import yaml
from mappingutil import tiny_dict
from test_bench import _csv, _json, _outputs

from dmsmd_ros.bench import realdata
from dmsmd_ros.bench.__main__ import main as bench_main

pytestmark = pytest.mark.slow
DATA = Path(__file__).parent / "data"


@pytest.fixture
def tiny_observed(tmp_path: Path) -> Path:
    spec = tiny_dict()
    spec["name"] = "tiny_observed"
    spec["features"]["hold"] = "observed"
    spec["data"].update(gap_radius=0.0, edge_min_mass=0.5)
    p = tmp_path / "tiny_observed.yaml"
    p.write_text(yaml.safe_dump(spec))
    return p


def test_realdata_bench_on_the_excerpt(tmp_path: Path, tiny_observed: Path, monkeypatch) -> None:
    for name, value in (("SPACINGS", (0.5, 1.0)), ("PATH_THRESHOLDS", (1.0,)), ("OVERLAPS", (0,)),
                        ("ROBOT_COUNTS", (3,)), ("CAPS", (2.0,))):
        monkeypatch.setattr(realdata, name, value)
    out = tmp_path / "out"
    assert bench_main(["realdata", "--out", str(out), "--quiet", "--scenario", str(DATA / "intel_excerpt.yaml"),
                       "--synthetic", str(tiny_observed), "--synthetic-steps", "30", "--map-resolution", "0.5"]) == 0
    _outputs(out, "realdata", ("md", "json", "csv"))
    for fig in ("maps", "curves", "spacing"):
        assert (out / f"realdata_{fig}.png").read_bytes()[:8] == b"\x89PNG\r\n\x1a\n"
    data = _json(out / "realdata.json")
    intel = data["intel"]
    assert len(intel["robots"]) == 7 and intel["steps"] > 0
    for r in intel["robots"]:
        assert r["nll_ratio"] == pytest.approx(r["marginal_nll"] / r["centralized_nll"])
        assert 0 <= r["centralized_auc"] <= 1 and r["verification"] > 0
    assert set(intel["goals"]["met"]) == {"nll", "auc", "unscanned_vs_centralized", "unscanned_vs_isolated"}
    assert intel["goals"]["nll_ratio_max"] == pytest.approx(max(r["nll_ratio"] for r in intel["robots"]))
    assert [c["hold"] for c in data["synthetic"]] == ["observed", "path"]
    assert data["source"]["scans"] == 120 and data["source"]["no_return"] == pytest.approx(81.83, abs=1e-4)
    v = data["variants"]
    assert [r["spacing"] for r in v["spacing"]] == [0.5, 1.0]
    assert [r["variant"] for r in v["holdings"]] == ["observed, 1 m (the scenario)", "path, 1 m"]
    assert len(v["overlap"]) == 1 and v["robots"][0]["variant"] == "3 robots"
    caps = v["cap"]
    assert caps[0]["variant"].startswith("ignore") and "returns_central_nll" in caps[0]
    assert [r["variant"] for r in caps][1:] == ["2 m", "none (up to the no-return value)"]
    timing = data["timing"]
    assert timing["wall_seconds"] > 0 and 0 < timing["peak_gb"] < 4 and "mean L1" in timing["split"]
    rows = _csv(out / "realdata.csv")
    assert {r["run"] for r in rows} == {"centralized", "marginal", "isolated"}
    md = (out / "realdata.md").read_text()
    assert "## Goals" in md and "Radish" in md and "![maps](realdata_maps.png)" in md


def test_a_missing_log_stops_the_benchmark_with_one_line(tmp_path: Path, capsys) -> None:
    spec = yaml.safe_load((DATA / "intel_excerpt.yaml").read_text())
    spec["source"]["path"] = "nowhere/intel.log.gz"
    p = tmp_path / "s.yaml"
    p.write_text(yaml.safe_dump(spec))
    with pytest.raises(SystemExit) as info:
        bench_main(["realdata", "--out", str(tmp_path / "out"), "--quiet", "--scenario", str(p), "--synthetic"])
    assert info.value.code == 2
    err = capsys.readouterr().err
    assert err.count("\n") == 1 and "nowhere/intel.log.gz' does not exist" in err, err
    assert not (tmp_path / "out").exists()
