"""When a ROS run does not fit its own measurements, its agents' status and the report say so (the fold
test of core/fold_test.py); a run that fits is not flagged."""

from __future__ import annotations

import json

import numpy as np
import pytest
from recutil import record_run
from rosutil import unique_namespace

from dmsmd_ros.core.scenario import Prior, make_scenario
from dmsmd_ros.report.__main__ import main as report_main

pytestmark = pytest.mark.ros
OFF = 4  # the agent held off its position


def _pinned(off: float):
    """Ranges on a 10-agent geometric graph, every prior a confident point at the truth (sigma 1 cm) except
    agent OFF's, ``off`` metres away: a run that stays where its prior holds it."""
    base = make_scenario("geometric", 10, seed=4, measurement={"model": "range", "sigma": 0.1}, anchors=[0, 1, 2])
    points = base.positions.copy()
    points[OFF] += np.array([off, -off]) / np.sqrt(2.0)
    prior = Prior(mean="centroid", points=points, point_information=np.full(base.n, 1e4))
    return base.with_options(prior=prior)


@pytest.mark.parametrize("off", [0.0, 3.0])
def test_the_status_and_the_report_flag_an_agent_off_its_measurements(off, tmp_path):
    sc = _pinned(off)
    path = tmp_path / "run.mcap"
    res, _, factory = record_run(path, sc, unique_namespace("fold"), steps=30, seed=2)
    assert factory.error is None and res.steps == 30
    flagged = [i for i, v in enumerate(res.status) if v.get("fold_flagged") is True]
    assert all("fold_p" in v and int(v["fold_dof"]) > 0 for v in res.status)
    out = tmp_path / "report"
    assert report_main([str(path), "--out", str(out), "--quiet"]) == 0
    v = json.loads((out / "summary.json").read_text())
    md = (out / "summary.md").read_text()
    if off == 0.0:
        assert flagged == [] and v["flagged_agents"] == [] and v["flagged_in_status"] == []
        assert v["fold_warning"] is None and "no agent flagged" in md
    else:
        assert OFF in flagged and OFF in v["flagged_agents"] and OFF in v["flagged_in_status"]
        assert not set(flagged) & set(sc.anchors)  # never an anchor: its position is known
        assert "do not fit their own measurements" in md and str(OFF) in v["fold_warning"]
