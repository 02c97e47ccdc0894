"""The plumbing the network nodes share: their names, rejections and a driver's rate (no node is spun)."""

from __future__ import annotations

import math
from collections import Counter

import pytest
from rclpy.parameter import Parameter

from dmsmd_ros.ros.conventions.node_names import check_name, name_from_command_line, name_from_overrides
from dmsmd_ros.ros.conventions.params import ConfigurationError
from dmsmd_ros.ros.conventions.rejections import Rejections, rejection_text, rejection_values
from dmsmd_ros.ros.network.driver_loop import steps_per_second

pytestmark = pytest.mark.ros


def test_a_node_is_named_by_the_last_valid_id_it_is_given():
    given = [Parameter("robot_id", value=2), Parameter("steps", value=5), Parameter("robot_id", value=4)]
    assert name_from_overrides(given, "robot_id", "landmark_agent", "landmark_agent") == "landmark_agent_4"
    assert name_from_overrides([Parameter("robot_id", value=-1)], "robot_id", "mapper", "fb") == "fb"
    assert name_from_overrides(None, "agent_id", "agent", "agent") == "agent"
    argv = ["x", "--ros-args", "-p", "robot_id:=3", "-p", "steps:=9"]
    assert name_from_command_line(argv, "robot_id", "mapper", "dmsmd_mapper") == "mapper_3"
    for bad in ("robot_id:=three", "robot_id:=-2"):
        assert name_from_command_line(["x", "-p", bad], "robot_id", "mapper", "dmsmd_mapper") == "dmsmd_mapper"


class _Named:
    def __init__(self, name: str) -> None:
        self.name = name

    def get_name(self) -> str:
        return self.name

    def get_fully_qualified_name(self) -> str:
        return f"/dmsmd/{self.name}"


def test_a_node_whose_name_and_id_disagree_is_refused():
    check_name(_Named("agent_3"), "agent", "agent_id", 3, "an agent's")  # agrees: nothing happens
    with pytest.raises(ConfigurationError) as exc:
        check_name(_Named("agent_3"), "agent", "agent_id", 4, "an agent's")
    assert str(exc.value) == ("this node is /dmsmd/agent_3 but has agent_id 4: an agent's node is agent_<agent_id> "
                              "(its neighbours find it by that name)")


class _Logger:
    def __init__(self) -> None:
        self.lines: list[str] = []

    def warning(self, text: str) -> None:
        self.lines.append(text)


class _Receiver(Rejections):
    def __init__(self) -> None:
        self.rejected = Counter()
        self._logged = set()
        self.logger = _Logger()

    def get_logger(self) -> _Logger:
        return self.logger


def test_a_rejection_is_counted_each_time_and_logged_once_per_reason_and_sender():
    r = _Receiver()
    r.reject("stale", 1, "old")
    r.reject("stale", 1, "older")
    r.reject("stale", 2, "old")
    r.reject("duplicate", 1, "again")
    assert r.rejected == Counter({"stale": 3, "duplicate": 1})
    assert r.logger.lines == [
        "rejected a message from 1 (stale): old; further rejections of this kind are only counted",
        "rejected a message from 2 (stale): old; further rejections of this kind are only counted",
        "rejected a message from 1 (duplicate): again; further rejections of this kind are only counted",
    ]
    assert rejection_values(r.rejected) == {"rejected.duplicate": 1, "rejected.stale": 3}
    assert rejection_text(r.rejected) == "4 rejected (duplicate 1, stale 3)"
    assert rejection_text(Counter()) == "0 rejected"


def test_only_a_message_longer_than_the_limit_is_rejected_unread():
    r = _Receiver()
    assert not r.oversized(b"x" * 1000, 1000, 3, "message on this topic")
    assert r.oversized(b"x" * 1001, 1000, 3, "message on this topic")
    assert r.rejected == Counter({"oversized": 1})
    assert r.logger.lines == ["rejected a message from 3 (oversized): 1,001 bytes; the largest valid message on "
                              "this topic has 1,000; further rejections of this kind are only counted"]


class _Participant:
    def __init__(self, first_step_at: float | None) -> None:
        self.first_step_at = first_step_at


def test_the_rate_counts_the_steps_after_the_earliest_first_one():
    nodes = [_Participant(None), _Participant(12.0), _Participant(10.0)]
    assert steps_per_second(nodes, 11, 15.0) == pytest.approx(2.0)  # 10 steps in 5 s
    assert math.isnan(steps_per_second([], 11, 15.0))
    assert math.isnan(steps_per_second([_Participant(None)], 11, 15.0))
    assert math.isnan(steps_per_second(nodes, 1, 15.0))  # no step after the first
