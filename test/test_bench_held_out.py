"""The held-out benchmark: its counting of folds and goals, and one tiny run through the subcommand."""

from __future__ import annotations

import json

import numpy as np

from dmsmd_ros.bench import held_out
from dmsmd_ros.bench.__main__ import main


def _run(ratio: float, excess: float, flagged: int = 0, network: bool = False) -> dict:
    return {"final_error": ratio, "ratio_to_map": ratio, "end_excess": excess,
            "folded": ratio > held_out.FOLD_FACTOR and excess > held_out.AMBIGUOUS,
            "ambiguous_end": ratio > held_out.FOLD_FACTOR and excess <= held_out.AMBIGUOUS,
            "flagged": flagged, "network_flagged": network, "network_fit_p": 1e-6 if network else 0.5,
            "seconds": 1.0}


def _row(seed: int, well: bool, marginal: dict, centralized: dict, ambiguous: bool = False) -> dict:
    return {"family": "f", "seed": seed, "agents": 5, "well_posed": well, "ambiguous": ambiguous,
            "start_error": 0.1, "start_seconds": 1.0, "start_rounds": 10, "start_steps": 5, "crlb_over_sigma": 1.0,
            "runs": {"marginal": marginal, "centralized": centralized}}


def test_cells_count_folds_on_well_posed_seeds_only_and_goals_fail_on_one():
    rows = [_row(0, True, _run(1.0, 0.0), _run(1.0, 0.0)),
            _row(1, True, _run(50.0, 1e4, flagged=3), _run(1.05, 0.0)),
            _row(2, True, _run(20.0, 1.0), _run(1.2, 0.0)),  # far off, but a rival the data cannot rule out
            _row(3, False, _run(90.0, 1e5), _run(90.0, 1e5)),  # not well posed: not counted
            _row(4, True, _run(30.0, 60.0, network=True), _run(1.0, 0.0)),  # caught by the network's fit alone
            _row(5, True, _run(5.0, 1.0), _run(4.0, 1.0), ambiguous=True)]  # a rival within AMBIGUOUS
    (cell,) = held_out.cells(rows)
    assert cell["well_posed"] == 5 and cell["ambiguous_layouts"] == 1
    m, c = cell["runs"]["marginal"], cell["runs"]["centralized"]
    assert (m["folded"], m["ambiguous_ends"], m["flagged"], m["network_flagged"], m["folded_caught"]) == (2, 1, 1, 1, 2)
    assert m["ratio_to_map_max"] == 50.0 and m["ratio_to_map_median"] == 20.0
    assert c["folded"] == 0 and c["ratio_to_map_max"] == 4.0 and c["ratio_to_map_max_unambiguous"] == 1.2
    goals = held_out.goals([cell])
    met = {g["goal"]: g["met"] for g in goals}
    assert [v for k, v in met.items() if "marginal" in k] == [False, False, False]
    assert [v for k, v in met.items() if "centralized" in k] == [True, False, True]  # the ambiguous seed counts
    assert "without the 1 ambiguous layouts" in goals[4]["measured"] and "worst 1.20x" in goals[4]["measured"]


def test_the_subcommand_writes_its_tables(tmp_path):
    assert main(["held_out", "--out", str(tmp_path), "--quiet", "--steps", "20", "--seeds", "1",
                 "--families", "corridor16-8m", "--no-centroid"]) == 0
    data = json.loads((tmp_path / "held_out.json").read_text())
    (row,) = data["rows"]
    assert row["seed"] == held_out.FIRST_SEED and set(row["runs"]) == {"centralized", "marginal"}
    assert all(r["ratio_to_map"] > 0 for r in row["runs"].values())
    assert "corridor16-8m" in (tmp_path / "held_out.md").read_text()
    assert len((tmp_path / "held_out.csv").read_text().splitlines()) >= 3


def test_the_cramer_rao_bound_of_a_layout_the_ranges_do_not_determine_is_infinite():
    """A chain of ranges from three anchors leaves its last two agents free to swing: the bound is
    infinite for them (the benchmark reports it and goes on), finite where every agent is pinned."""
    from dmsmd_ros.bench.held_out import crlb
    from dmsmd_ros.core.scenario import make_scenario

    ranges = {"model": "range", "sigma": 0.1}
    assert np.isinf(crlb(make_scenario("line", 5, measurement=ranges, anchors=(0, 1, 2)), 10)).all()
    pinned = crlb(make_scenario("complete", 5, measurement=ranges, anchors=(0, 1, 2)), 10)
    assert np.isfinite(pinned).all() and (pinned > 0).all()
