"""The benchmark commands on tiny configurations: outputs exist and hold sane numbers (no timing assertions)."""

from __future__ import annotations

import csv
import json
import math
from pathlib import Path

import numpy as np
import pytest

from dmsmd_ros.bench import scale_report, stats
from dmsmd_ros.bench.__main__ import SUBCOMMANDS, build_parser, main

PNG = b"\x89PNG\r\n\x1a\n"


def _json(path: Path) -> dict:
    data = json.loads(path.read_text())
    prov = data["provenance"]
    for key in ("command", "git_revision", "machine", "versions", "date", "uncommitted_changes"):
        assert key in prov
    assert prov["machine"]["cores"] >= 1 and "numpy" in prov["versions"]
    return data


def _csv(path: Path) -> list[dict[str, str]]:
    lines = path.read_text().splitlines()
    assert lines[0].startswith("# command: python -m dmsmd_ros.bench")
    return list(csv.DictReader(ln for ln in lines if not ln.startswith("#")))


def _outputs(out: Path, stem: str, kinds: tuple[str, ...] = ("md", "json", "csv", "png")) -> None:
    for k in kinds:
        p = out / f"{stem}.{k}"
        assert p.is_file() and p.stat().st_size > 0, p
    if "png" in kinds:
        assert (out / f"{stem}.png").read_bytes()[:8] == PNG
    md = (out / f"{stem}.md").read_text()
    assert "- command: `python -m dmsmd_ros.bench" in md and "git revision" in md and "machine:" in md


def test_parser_knows_every_subcommand() -> None:
    p = build_parser()
    for name in (*SUBCOMMANDS, "all"):
        assert p.parse_args([name]).command == name


def test_scale_tiny(tmp_path: Path) -> None:
    """Two small cells: the floors' identities, the honest reading, the bytes of rounds, the exact posterior."""
    assert main(["scale", "--out", str(tmp_path), "--quiet", "--graphs", "tree15", "ring30", "--noises", "5",
                 "--seeds", "2", "--steps", "40", "--reads", "20", "--options", "paper", "CM", "CM k=2",
                 "CM momentum"]) == 0
    _outputs(tmp_path, "scale", ("md", "json", "csv"))
    data = _json(tmp_path / "scale.json")
    assert {(c["graph"], c["steps"]) for c in data["cells"]} == {(g, t) for g in ("tree15", "ring30") for t in (20, 40)}
    for c in data["cells"]:
        rows = c["rows"]
        assert rows["causal floor k=1"]["gap_floor"] == pytest.approx(1.0)
        assert rows["exact posterior"]["gap_pct"] == 0.0
        # the floors are ordered, and no option with one exchange goes below the first
        assert rows["causal floor k=3"]["gap_pct"] <= rows["causal floor k=2"]["gap_pct"] <= rows[
            "causal floor k=1"]["gap_pct"]
        for lab in ("paper", "CM", "CM momentum"):
            assert rows[lab]["gap_floor"] >= 1.0
        assert rows["CM k=2"]["bytes"] == 2 * rows["CM"]["bytes"] > 0
        for lab in ("CM + covariance causal", "CM momentum + covariance causal"):
            assert rows[lab]["kappa_worst"] <= 1.0 + 1e-9 and rows[lab]["gap_pct"] == rows[lab.split(" +")[0]][
                "gap_pct"]
        assert rows["CM"]["kappa_worst"] > 1.05  # what the reading is for
    assert len(data["goals"]) == 3 and all(isinstance(g["met"], bool) and g["evidence"] for g in data["goals"])
    rows = _csv(tmp_path / "scale.csv")
    assert len(rows) == 2 * 2 * 2 * (4 + 2 + 3)  # graphs x seeds x reads x (options + readings + floors)
    # the gap goal's best ratio per cell and the mixing lag behind it; the markdown again from the results file
    md = (tmp_path / "scale.md").read_text()
    assert md.count("the best measured ratio per cell, and why") == 2 and "with each added exchange" in md
    again = scale_report.regenerate([tmp_path / "scale.json"], tmp_path / "again.md", "x")
    body = md[md.index("## Set-up"):]
    assert again.read_text().endswith(body) and "### Run:" in again.read_text()
    with pytest.raises(ValueError, match="more than one run"):
        scale_report.regenerate([tmp_path / "scale.json"] * 2, tmp_path / "twice.md", "x")


def test_all_runs_the_others_when_one_refuses_its_inputs(tmp_path: Path, monkeypatch, capsys) -> None:
    """`make bench` (bench all) without the Intel log: realdata says why in its error line (exit 2) and the
    benchmarks after it still run; the exit code is 2 and the last line names what was not run."""
    import dmsmd_ros.bench.__main__ as bench_main

    ran: list[str] = []

    def fake_run_one(name, ns, argv, parent=None):
        if name == "realdata":
            print("error: the log does not exist", file=__import__("sys").stderr)
            raise SystemExit(2)
        ran.append(name)
        return []

    monkeypatch.setattr(bench_main, "run_one", fake_run_one)
    assert main(["all", "--out", str(tmp_path), "--quiet"]) == 2
    assert ran == [n for n in SUBCOMMANDS if n != "realdata"]
    err = capsys.readouterr().err
    assert "realdata not run" in err and err.strip().splitlines()[-1] == "bench all: done, except realdata (exit 2)"


def test_accuracy_tiny(tmp_path: Path) -> None:
    assert main(["accuracy", "--out", str(tmp_path), "--quiet", "--graphs", "line", "complete", "--noises", "1", "10",
                 "--seeds", "2", "--steps", "30", "--tune-seeds", "1", "--alphas", "0.5", "1.0",
                 "--variants", "marginal pooled", "marginal CM", "marginal CM k=2", "full CM",
                 "--asymptotic-steps", "250", "--asymptotic-seeds", "2"]) == 0
    _outputs(tmp_path, "accuracy")
    assert (tmp_path / "accuracy_pareto.png").read_bytes()[:8] == PNG
    data = _json(tmp_path / "accuracy.json")
    cells = data["cells"]
    assert len(cells) == 2 * 2 * 7
    for c in cells:
        assert c["seeds"] == 2
        assert math.isfinite(c["final_error_mean"]) and c["final_error_mean"] > 0
        assert c["nees_class"] in ("honest", "conservative", "overconfident")
        if c["algorithm"] == "centralized":
            assert c["gap_mean"] == 0.0
    assert {s["best_alpha"] for s in data["sweep"]} <= {0.5, 1.0}
    assert len(data["claims"]) == 5
    assert all(v["verdict"] in ("holds", "partly", "fails", "not tested") for v in data["claims"])
    variants = {(c["graph"], c["noise"], c["algorithm"]): c for c in data["variant_cells"]}
    assert len(variants) == 2 * 2 * (4 + 3)  # four configurations and the causal floor for k = 1, 2, 3
    for g in ("line", "complete"):
        one, two = variants[(g, 1.0, "marginal CM")], variants[(g, 1.0, "marginal CM k=2")]
        assert two["bytes_per_agent_step"] == 2 * one["bytes_per_agent_step"] > 0
        assert two["messages_per_agent_step"] == 2 * one["messages_per_agent_step"]
    # on the complete graph the efficient method is the centralized posterior (pooling is exact averaging)
    assert variants[("complete", 10.0, "marginal CM")]["gap_mean"] < 1e-9
    assert [g["met"] for g in data["goals"]][-1] is None and len(data["goals"]) == 4
    assert set(data["asymptotic"]["rows"]) == {"marginal", "marginal CM", "full CM"}
    rows = _csv(tmp_path / "accuracy.csv")
    assert len(rows) == 2 * 2 * 2 * (7 + 4 + 3)
    # every algorithm saw the same measurements: the centralized error does not depend on who runs next to it
    central = {(r["graph"], r["noise"], r["seed"]): float(r["final_error"]) for r in rows
               if r["algorithm"] == "centralized"}
    assert len(central) == 8
    md = (tmp_path / "accuracy.md").read_text()
    assert "The paper's claims, checked" in md and "![" in md
    # the Pareto figure redrawn from the results file: the same relative gaps and bytes, both revisions named
    from dmsmd_ros.bench.accuracy import cells_from_json
    from dmsmd_ros.bench.accuracy_report import rel_gap

    redrawn, cfg = cells_from_json(data)
    assert cfg.graphs == ("line", "complete") and cfg.seeds == 2
    for c in data["variant_cells"]:
        if c["gap_mean"] is not None:
            want = c["gap_mean"] / variants_central(data, c["graph"], c["noise"])
            assert rel_gap(redrawn, c["graph"], c["noise"], c["algorithm"]) == pytest.approx(want, rel=1e-12)
    out = tmp_path / "redrawn"
    out.mkdir()
    assert main(["accuracy", "--out", str(out), "--quiet", "--redraw", str(tmp_path / "accuracy.json")]) == 0
    assert [f.name for f in out.iterdir()] == ["accuracy_pareto.png"]
    with pytest.raises(SystemExit, match=r"not an accuracy\.json"):
        main(["accuracy", "--out", str(out), "--quiet", "--redraw", str(tmp_path / "accuracy.md")])


def variants_central(data: dict, graph: str, noise: float) -> float:
    """The centralized error at T of one (graph, b) in a written ``accuracy.json``."""
    return next(c["final_error_mean"] for c in data["cells"]
                if c["graph"] == graph and c["noise"] == noise and c["algorithm"] == "centralized")


def test_fig1_tiny(tmp_path: Path) -> None:
    assert main(["fig1", "--out", str(tmp_path), "--quiet", "--steps", "40"]) == 0
    _outputs(tmp_path, "fig1")
    rows = _csv(tmp_path / "fig1.csv")
    assert len(rows) == 41
    first, last = rows[0], rows[-1]
    for alg in ("centralized", "full", "marginal", "gabp", "gabp_online", "cbp"):
        assert float(last[alg]) < float(first[alg])  # everyone moved towards the truth
    summary = _json(tmp_path / "fig1.json")["summary"]
    assert summary["centralized"]["gap"] == 0.0


def test_log_axes_are_labelled_with_plain_numbers_that_do_not_crowd() -> None:
    """The pareto figure's log axes: an axis of 1.5 decades (the line graph's bytes, 280 to 8,500) is
    labelled at 500, 1,000, 2,000, 5,000 and nothing else (the default labels every minor tick there,
    and they overlap); one of five decades only at the powers of ten."""
    import matplotlib.pyplot as plt

    from dmsmd_ros.bench.plots import _plain_log_ticks

    fig, ax = plt.subplots()
    ax.set_xscale("log")
    ax.set_yscale("log")
    ax.set_xlim(280, 8500)
    ax.set_ylim(1e-3, 50)
    _plain_log_ticks(ax.xaxis, *ax.get_xlim())
    _plain_log_ticks(ax.yaxis, *ax.get_ylim())
    fig.canvas.draw()

    def shown(ticks, lo, hi):
        return [t.get_text() for t in ticks if t.get_text() and lo <= t.get_position()[0 if ticks is x else 1] <= hi]

    x = ax.xaxis.get_ticklabels()
    assert shown(x, 280, 8500) == ["500", "1,000", "2,000", "5,000"]
    assert not [t.get_text() for t in ax.xaxis.get_ticklabels(minor=True) if t.get_text()]
    y = ax.yaxis.get_ticklabels()
    assert shown(y, 1e-3, 50) == ["0.001", "0.01", "0.1", "1", "10"]
    plt.close(fig)


def test_communication_tiny(tmp_path: Path) -> None:
    pytest.importorskip("std_msgs.msg")
    assert main(["communication", "--out", str(tmp_path), "--quiet", "--graphs", "line", "--sizes", "8", "16",
                 "--full-direct-max", "8"]) == 0
    _outputs(tmp_path, "communication")
    data = _json(tmp_path / "communication.json")
    rows = data["rows"]
    assert all(c["identical"] for c in data["full_method_checks"])
    by = {(r["graph"], r["algorithm"]): r for r in rows}
    assert by[("geometric16", "full")]["method"] == "one message x degree"
    for r in rows:
        assert r["bytes_mean"] > 0 and r["stored_floats_mean"] > 0
        assert 1.0 <= r["cdr_bytes_per_payload_byte"] < 8.0  # CDR = the doubles plus header and layout labels
    # DSMD's whole-state messages dwarf DMSMD's marginals once n grows
    assert by[("geometric16", "full")]["bytes_mean"] > by[("geometric16", "marginal")]["bytes_mean"]


def test_scaling_tiny(tmp_path: Path) -> None:
    assert main(["scaling", "--out", str(tmp_path), "--quiet", "--sizes", "8", "16",
                 "--variants", "marginal:vectorized", "gabp:agents", "centralized:central", "full:vectorized",
                 "--min-steps", "2", "--min-seconds", "0", "--max-steps", "2",
                 "--throughput-n", "20", "--throughput-steps", "2", "--throughput-agent-steps", "1",
                 "--throughput-repeats", "1", "--dsmd-steps", "2", "--dsmd-ladder", "10", "20",
                 "--dsmd-limit", "30"]) == 0
    _outputs(tmp_path, "scaling")
    data = _json(tmp_path / "scaling.json")
    timed = [r for r in data["rows"] if "step_seconds_median" in r]
    assert len(timed) == 8
    for r in timed:
        assert r["agent_steps_per_second"] > 0 and r["memory_peak_mb"] > 0
        if r["variant"] == "marginal (vectorized)":
            assert r["ratio_to_baseline"] == 1.0
    tp = data["dmsmd_throughput"]
    assert tp["n"] == 20 and all(v["best"] > 0 for v in tp["variants"].values())
    assert data["dsmd_minute"]["largest_n"] == 20
    assert len(data["reference"]["samples"]) >= 3


def test_settle_time_and_nees_interval() -> None:
    c = np.array([10.0, 5.0, 0.5, 2.0, 0.5, 0.4])
    assert stats.settle_time(c, 0.1) == 4
    assert stats.settle_time(c, 0.01) is None
    lo, hi = stats.nees_interval(2, 20)
    assert lo < 2 < hi
    assert stats.nees_class(0.1, (lo, hi)) == "conservative"
    assert stats.nees_class(50.0, (lo, hi)) == "overconfident"


def test_claims_on_synthetic_cells() -> None:
    from dmsmd_ros.bench import claims
    from dmsmd_ros.bench.accuracy import Cell, Config

    cfg = Config(graphs=("line", "complete"), noises=(1.0, 10.0), seeds=3)
    level = {"centralized": 1.0, "full": 1.0, "marginal": 1.01, "gabp": 1.2, "gabp_online": 1.3, "cbp": 1.5,
             "cbp_best": 1.4}
    fast, slow = np.geomspace(10, 0.01, 50), np.geomspace(10, 0.5, 50)
    cells = {}
    for g in cfg.graphs:
        for b in cfg.noises:
            for a, v in level.items():
                final = v * b * np.array([0.9, 1.0, 1.1])
                gap = np.zeros(3) if a in ("centralized", "full") else 0.1 * final
                curve = slow if a in ("gabp_online", "cbp", "cbp_best") else fast
                cells[(g, b, a)] = Cell(g, b, a, final, final, gap, np.full(3, 2.0), curve, (1.0, 3.0))
    v = {c["claim"][:20]: c["verdict"] for c in claims.check(cells, cfg)}
    assert list(v.values()) == ["holds", "holds", "fails", "partly", "holds"], v


def test_nonlinear_tiny(tmp_path: Path) -> None:
    assert main(["nonlinear", "--out", str(tmp_path), "--quiet", "--cases", "geo8-range-corners3", "--seeds", "1",
                 "--steps", "20", "--no-ablation", "--throughput-agents", "30", "--throughput-steps", "3"]) == 0
    _outputs(tmp_path, "nonlinear")
    data = _json(tmp_path / "nonlinear.json")
    assert [c["sigma"] for c in data["cells"]] == [0.1, 0.5, 1.0]
    for c in data["cells"]:
        assert c["well_posed"] and c["map_error_mean"] > 0 and c["init_error_mean"] > 0
        for a in c["algorithms"].values():
            assert math.isfinite(a["final_error"]) and a["us_per_agent_step"] > 0
    assert data["throughput"]["agents"] == 30 and data["throughput"]["agent_steps_per_second"] > 0
    assert len(_csv(tmp_path / "nonlinear.csv")) == 18


def test_nonlinear_throughput_alone_times_a_network_that_localizes(tmp_path: Path) -> None:
    assert main(["nonlinear", "--out", str(tmp_path), "--quiet", "--only-throughput", "--throughput-agents", "40",
                 "--throughput-steps", "5"]) == 0
    tp = _json(tmp_path / "nonlinear_throughput.json")["throughput"]
    assert tp["agents"] == 40 and tp["steps"] == 4 and tp["agent_steps_per_second"] > 0
    assert tp["start_seconds"] > 0 and 0 < tp["end_to_end_agent_steps_per_second"] < tp["agent_steps_per_second"]
    assert tp["end_error"] < 3 * tp["sigma_range"] and tp["start_error"] < 3 * tp["sigma_range"]  # it localizes
    text = (tmp_path / "nonlinear_throughput.md").read_text()
    assert "agent-steps/s" in text and "The start" in text and "| >= 10,000 agent-steps/s" in text
    assert not (tmp_path / "nonlinear.json").exists()


def _cell(ratio: dict[str, float], folded: dict[str, float], well_posed: bool = True) -> dict:
    algs = {lab: {"ratio_to_map_median": ratio[lab], "folded_fraction": folded[lab], "nees_class": "honest"}
            for lab in ratio}
    algs["centralized"] = {"ratio_to_map_median": 1.0, "folded_fraction": 0.0, "nees_class": "honest"}
    return {"well_posed": well_posed, "algorithms": algs}


def test_nonlinear_goals_are_met_by_the_default_pooling_alone() -> None:
    """A goal that only the consensus-on-measurements variant meets is not met: that row is for
    comparison (met None), and the default's rows decide."""
    from dmsmd_ros.bench.nonlinear import goals

    cells = [_cell({"marginal": 1.05, "marginal_measurements": 1.02}, {"marginal": 0.1, "marginal_measurements": 0.0}),
             _cell({"marginal": 1.14, "marginal_measurements": 1.08}, {"marginal": 0.0, "marginal_measurements": 0.0}),
             _cell({"marginal": 50.0, "marginal_measurements": 50.0}, {"marginal": 1.0, "marginal_measurements": 1.0},
                   well_posed=False)]
    got = goals(cells, {"agent_steps_per_second": 12_000.0})
    assert [g["met"] for g in got] == [False, False, None, None, True, True]
    assert "worst cell 1.14x, 1 of 2 cells within" in got[0]["measured"]
    assert "1 of 2 well-posed cells have folded runs" in got[1]["measured"]
    assert "for comparison" in got[2]["goal"] and "worst cell 1.08x" in got[2]["measured"]
    better = [_cell({"marginal": 1.05, "marginal_measurements": 1.3}, {"marginal": 0.0, "marginal_measurements": 0.2})]
    assert [g["met"] for g in goals(better, {"agent_steps_per_second": 9_000.0})] == [True, True, None, None, True,
                                                                                        False]


def test_nonlinear_bearing_ablation_reuses_its_main_cell(tmp_path: Path) -> None:
    """The bearing-start ablation's default is the main table's cell of the same case and noise (same
    seeds, steps and options): taken from it, not run twice; the variant without the joint steps
    follows it."""
    assert main(["nonlinear", "--out", str(tmp_path), "--quiet", "--cases", "uwb20-bearing", "--seeds", "1",
                 "--steps", "20", "--ablation-seeds", "1", "--throughput-agents", "30", "--throughput-steps", "3"]) == 0
    data = _json(tmp_path / "nonlinear.json")
    bearing = [c for c in data["ablation"] if c["case"] == "uwb20-bearing"]
    assert [c["variant"] for c in bearing] == ["default", "triangulation without the joint steps"]
    cell = next(c for c in data["cells"] if c["case"] == "uwb20-bearing" and c["sigma"] == 0.1)
    assert sorted(bearing[0]["algorithms"]) == ["centralized", "marginal"]
    for lab in ("centralized", "marginal"):
        assert bearing[0]["algorithms"][lab] == cell["algorithms"][lab]
    assert bearing[1]["init_error_mean"] > bearing[0]["init_error_mean"]


def test_nonlinear_cells_are_the_same_in_parallel_workers(tmp_path: Path) -> None:
    """--jobs 2 runs the cells in spawned workers with single-threaded BLAS (bench/workers.py): every
    figure but the timings is the one of the serial run."""
    runs = {}
    for jobs in (1, 2):
        out = tmp_path / f"jobs{jobs}"
        assert main(["nonlinear", "--out", str(out), "--quiet", "--cases", "geo8-range-corners3", "--seeds", "1",
                     "--steps", "15", "--no-ablation", "--throughput-agents", "30", "--throughput-steps", "2",
                     "--jobs", str(jobs)]) == 0
        runs[jobs] = _json(out / "nonlinear.json")["cells"]
    for a, b in zip(runs[1], runs[2], strict=True):
        for lab in a["algorithms"]:
            x = {k: v for k, v in a["algorithms"][lab].items() if k != "us_per_agent_step"}
            y = {k: v for k, v in b["algorithms"][lab].items() if k != "us_per_agent_step"}
            assert x == y, lab


def test_landmarks_tiny(tmp_path: Path) -> None:
    """The MR.CLAM benchmark on the committed excerpt (not the full dataset) and a short simulated team."""
    excerpt = Path(__file__).parent / "data" / "mrclam6_excerpt"
    assert main(["landmarks", "--out", str(tmp_path), "--quiet", "--dataset", str(excerpt.resolve()), "--restarts", "0",
                 "--synthetic-seeds", "1", "--synthetic-duration", "20", "--losses", "gaussian", "huber"]) == 0
    _outputs(tmp_path, "landmarks")
    data = _json(tmp_path / "landmarks.json")
    assert data["data"]["sightings"] > 1000 and data["data"]["skipped"]["vicon_gap"] > 0
    for key, m in data["map"].items():
        assert 0 < m["rmse"] < 0.2 and m["success"], key
    rows = {(r["label"], r["loss"]): r for r in data["rows"]}
    for loss in ("gaussian", "huber k=1.345"):
        central, robots = rows[("centralized GVI", loss)], rows[("marginal DMSMD", loss)]
        assert 0 < central["rmse"][0] < 0.2 and len(robots["rmse"]) == 5
        assert data["goals"][f"worst robot / centralized on its landmarks ({loss})"] < 1.5
    assert {s["loss"] for s in data["synthetic"]} == {"gaussian", "huber k=1.345"}
    curves = _csv(tmp_path / "landmarks.csv")
    assert len(curves) == data["data"]["steps"] + 1 and "huber k=1.345 robot 5" in curves[0]


def test_landmarks_stops_without_the_dataset(tmp_path: Path, capsys) -> None:
    with pytest.raises(SystemExit) as exc:
        main(["landmarks", "--out", str(tmp_path), "--quiet", "--data-dir", str(tmp_path)])
    assert exc.value.code == 2
    err = capsys.readouterr().err.strip().splitlines()
    assert len(err) == 1 and f"{tmp_path / 'mrclam6'}: no MR.CLAM dataset here" in err[0]


def test_landmarks_stops_at_a_bad_file(tmp_path: Path, capsys) -> None:
    import shutil

    d = tmp_path / "mrclam6"
    shutil.copytree(Path(__file__).parent / "data" / "mrclam6_excerpt", d)
    with open(d / "Robot4_Measurement.dat", "a") as fh:
        fh.write("1248444300.0 72 nan 0.1\n")
    with pytest.raises(SystemExit) as exc:
        main(["landmarks", "--out", str(tmp_path), "--quiet", "--data-dir", str(tmp_path)])
    assert exc.value.code == 2
    err = capsys.readouterr().err.strip().splitlines()
    assert len(err) == 1 and "Robot4_Measurement.dat, line " in err[0] and "not a finite number" in err[0]
