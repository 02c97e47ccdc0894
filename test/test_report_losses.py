"""Sequence gaps per topic (report/losses.py): the messages a recording missed, without ROS."""

from __future__ import annotations

from dmsmd_ros.report.losses import sequence_gaps


def test_gaps_inside_a_senders_sequence_are_counted_on_each_topic():
    got = {(0, 1): [0, 1, 2, 3, 4], (0, 2): [0, 1, 3, 4], (1, 0): [2, 3, 5]}
    lost = sequence_gaps(got)
    # sender 0 sent 0..4 (seen on 0->1): 2 is missing on 0->2; sender 1's 4 is missing (a step it skipped by
    # a catch-up looks the same); nothing is counted before a sender's first or after its last message
    assert lost.by_topic == {(0, 2): 1, (1, 0): 1} and lost.missing == 2 and lost.expected == 5 + 5 + 4
    assert "2 of 14 marginals sent are missing" in lost.line("marginals") and "0→2: 1" in lost.line("marginals")


def test_a_topic_with_nothing_recorded_counts_when_the_scenario_names_the_receiver():
    got = {(0, 1): [3, 4, 5]}
    assert sequence_gaps(got).missing == 0
    lost = sequence_gaps(got, {0: [1, 2], 1: [0]})
    assert lost.by_topic == {(0, 2): 3} and lost.expected == 6


def test_nothing_missing_says_so():
    lost = sequence_gaps({(0, 1): range(10), (1, 0): range(10)})
    assert lost.missing == 0 and lost.line("marginals") == "no marginals missing (20 in the recorded sequences)"
    assert sequence_gaps({}).summary() == {"expected": 0, "missing": 0, "by_topic": {}}
