"""The ROS agents compute the batch's measurement-derived start before step 0 (the exchange of
core/start_exchange.py over agent_<i>/start_to_<j>), so that a sync run from it equals the batch's."""

from __future__ import annotations

import numpy as np
import pytest
from rosutil import unique_namespace
from test_ros_sync import _assert_same_run

from dmsmd_ros.core import measurements as meas
from dmsmd_ros.core.scenario import ScenarioError, make_scenario
from dmsmd_ros.core.simulation import simulate
from dmsmd_ros.core.start_exchange import Flood, observed_edges, start_steps
from dmsmd_ros.ros.interfaces.start_wire import decode_start, encode_start
from dmsmd_ros.ros.interfaces.wire import WireError
from dmsmd_ros.ros.localization.configuration import check_prior_resolvable
from dmsmd_ros.ros.localization.driver import run_simulation

pytestmark = pytest.mark.ros


def _ranges():
    return make_scenario("geometric", 10, seed=4, measurement={"model": "range", "sigma": 0.1}, anchors=[0, 1, 2])


def test_sync_ros_run_from_the_measurement_derived_start_equals_batch():
    sc = _ranges()
    assert sc.prior.kind(sc.models) == "multilateration"
    steps = 20
    # the world serves 5 steps ahead: the start's 20 go out only because the agents' status asks for them
    ros = run_simulation(sc, "marginal", steps, seed=3, collect_history=True, namespace=unique_namespace("start"),
                         world_parameters={"lookahead": 5})
    batch = simulate(sc, "marginal", steps, seed=3, path="agents")
    _assert_same_run(ros, batch, steps)
    for v in ros.status:
        assert v["start_resolved"] in (True, "True") and int(v["start_tables"]) == sc.n
        assert int(v["start_steps"]) == steps and int(v["start_messages_sent"]) >= 1


def test_the_start_message_round_trips_and_bad_ones_are_refused():
    sc = _ranges()
    z = meas.generate(sc, 3, 20)
    k = start_steps(20)
    mine, theirs = Flood(sc, 0, k), Flood(sc, sc.neighbors[0][0], k)
    theirs.hold_own(z[:, observed_edges(sc, theirs.i)])
    raw = encode_start(theirs.i, k, theirs.tables, 1)
    tables, held = decode_start(raw, mine, theirs.i)
    assert held == 1 and np.array_equal(tables[theirs.i], theirs.tables[theirs.i])
    with pytest.raises(WireError, match="wrong_sender"):
        decode_start(raw, mine, sc.neighbors[0][1])
    with pytest.raises(WireError, match="start_mismatch"):
        decode_start(encode_start(theirs.i, k - 1, {}, 1), mine, theirs.i)
    bad = {theirs.i: theirs.tables[theirs.i].copy()}
    bad[theirs.i][0, 0, 0] = np.inf
    with pytest.raises(WireError, match=r"non_finite|invalid_table"):
        decode_start(encode_start(theirs.i, k, bad, 1), mine, theirs.i)
    with pytest.raises(WireError, match="malformed"):
        decode_start(encode_start(theirs.i, k, {theirs.i: theirs.tables[theirs.i][:, :1]}, 1), mine, theirs.i)
    assert not mine.tables  # nothing refused was kept


def test_the_start_needs_sync_mode_and_the_worlds_measurements():
    sc = _ranges()
    check_prior_resolvable(sc, "sync", "world")
    with pytest.raises(ScenarioError, match="sync mode"):
        check_prior_resolvable(sc, "async", "world")
    with pytest.raises(ScenarioError, match="input sensors"):
        check_prior_resolvable(sc, "sync", "sensors")
