"""Mapping scenarios: the example files, validation errors that name the key, hostile YAML files."""

from __future__ import annotations

import copy
from pathlib import Path

import numpy as np
import pytest
import yaml
from mappingutil import tiny_dict

from dmsmd_ros.core.scenario import ScenarioError
from dmsmd_ros.mapping.scenario import (
    dump_mapping_scenario,
    load_mapping_scenario,
    mapping_scenario_from_dict,
    mapping_scenario_from_yaml,
)

REPO = Path(__file__).resolve().parents[1]
PAPER = (208, 195, 247, 188, 180, 224, 216)


def test_office7_is_the_papers_setting():
    sc = load_mapping_scenario(REPO / "scenarios" / "office7.yaml")
    lay = sc.layout
    counts = [len(h) for h in lay.holdings]  # kernels + the bias
    assert sc.n_robots == 7 and lay.features.n_features == 1000
    assert abs(sum(counts) - sum(PAPER)) <= 0.02 * sum(PAPER)  # 1452 here, 1458 in the paper
    assert all(150 <= c <= 260 for c in counts)
    assert all(len(lay.neighbors[i]) >= 2 for i in range(7))
    again = mapping_scenario_from_yaml(dump_mapping_scenario(sc))
    assert again.to_dict() == sc.to_dict()
    assert [len(h) for h in again.layout.holdings] == counts


def test_office_small_has_about_200_features():  # the full-covariance check
    sc = load_mapping_scenario(REPO / "scenarios" / "office_small.yaml")
    assert 180 <= sc.layout.features.n_features <= 220


def _err(change) -> str:
    d = tiny_dict()
    change(d)
    with pytest.raises(ScenarioError) as exc:
        mapping_scenario_from_dict(d)
    return str(exc.value)


def _set(path: str, value):
    def change(d):
        keys = path.split(".")
        node = d
        for k in keys[:-1]:
            node = node.setdefault(k, {})
        node[keys[-1]] = value

    return change


@pytest.mark.parametrize("path, value, expect", [
    ("colour", "red", "unknown key colour"),
    ("features.sigma", 1.0, "unknown key features.sigma"),
    ("estimation.prior.mean", 0.0, "unknown key estimation.prior.mean"),
    ("features.gamma2", 0.0, "features.gamma2 must be positive"),
    ("features.gamma1", -2.0, "features.gamma1 must be positive"),
    ("features.gamma2", float("nan"), "features.gamma2"),
    ("features.gamma1", "big", "features.gamma1 must be a number"),
    ("features.threshold", 0.0, "features.threshold"),
    ("robots.count", "seven", "robots.count must be an integer"),
    ("robots.count", 1000, "robots.count must lie in"),
    ("lidar.beams", 10**9, "lidar.beams"),
    ("lidar.fov_deg", 400, "lidar.fov_deg"),
    ("lidar.no_return", "maybe", "lidar.no_return"),
    ("data.order", "random", "data.order"),
    ("data.seed", -1, "data.seed"),
    ("estimation.xi", "probit", "estimation.xi"),
    ("estimation.likelihood_scale", "all", "estimation.likelihood_scale"),
    ("estimation.weights", "uniform", "estimation.weights"),
    ("estimation.batch_size", 0, "estimation.batch_size"),
    ("estimation.step_size", {"kind": "robbins_monro", "a": 1, "t0": 1, "kappa": 0.2}, "kappa"),
    ("floor.width", 5, "floor.width"),
    ("floor.kind", "castle", "floor.kind"),
    ("dmsmd_mapping", 2, "dmsmd_mapping: unsupported format version"),
])
def test_errors_name_the_key(path, value, expect):
    assert expect in _err(_set(path, value))


def test_threshold_that_leaves_a_robot_without_features():
    def change(d):
        d["features"] = {"points": [[1.0, 1.0], [2.0, 1.0]], "threshold": 0.5}  # both far from some robot

    msg = _err(change)
    assert msg.startswith("features.threshold: robot") and "holds no feature" in msg


def _walls_scenario(waypoints):
    d = tiny_dict()
    d["floor"] = {"kind": "walls", "width": 20, "height": 10, "walls": [[0, 0, 20, 0], [10, 0, 10, 10]]}
    d["robots"] = {"count": len(waypoints), "waypoints": waypoints}
    d["features"] = {"grid": [20, 10], "gamma2": 2.0, "threshold": 1.0}
    return d


def test_disconnected_sharing_graph():
    d = _walls_scenario([[[1, 5], [4, 5]], [[2, 4.5], [5, 4.5]], [[15, 5], [18, 5]]])
    with pytest.raises(ScenarioError, match=r"features.threshold: the sharing graph is disconnected: robots \[2\]"):
        mapping_scenario_from_dict(d)
    d["features"]["threshold"] = 6.0  # now robot 2 shares kernels with the others
    sc = mapping_scenario_from_dict(d)
    assert (1, 2) in sc.layout.edges or (0, 2) in sc.layout.edges


@pytest.mark.parametrize("change, key", [
    (lambda d: d.update(features={"points": [[1.0, 1.0], [25.0, 3.0]]}), r"features.points\[1\] = \[25.0, 3.0\]"),
    (lambda d: d["robots"]["waypoints"][1].append([3.0, -2.0]), r"robots.waypoints\[1\]\[2\]"),
    (lambda d: d["floor"]["walls"].append([0, 0, 30, 0]), r"floor.walls \(end points\)"),
])
def test_points_off_the_map(change, key):
    d = _walls_scenario([[[1, 5], [4, 5]], [[2, 2], [5, 2]]])
    change(d)
    with pytest.raises(ScenarioError, match=key + ".*lies off the map"):
        mapping_scenario_from_dict(d)


def test_sizes_are_checked_before_anything_is_simulated():
    msg = _err(lambda d: d.update(lidar={"beams": 5000}, data={"scan_spacing": 0.001}))
    assert msg.startswith("data.scan_spacing:") and "points" in msg
    assert "features.grid" in _err(_set("features.grid", [1000, 1000]))


def test_sinkhorn_weights_on_the_shared_counts():
    d = tiny_dict()
    d["estimation"]["weights"] = "sinkhorn"
    sc = mapping_scenario_from_dict(d)
    a = sc.layout.weights.toarray()
    np.testing.assert_allclose(a.sum(axis=1), 1.0, atol=1e-9)
    np.testing.assert_allclose(a, a.T, atol=1e-12)
    metro = mapping_scenario_from_dict(tiny_dict()).layout.weights.toarray()
    assert not np.allclose(a, metro)


HOSTILE = {
    "alias bomb": "a: &a [1, 2]\nb: *a\n",
    "not a mapping": "- 1\n- 2\n",
    "binary": b"\x00\x01\x02 garbage",
    "not utf-8": b"name: \xff\xfe\n",
    "deep": "x: " + "[" * 100 + "]" * 100 + "\n",
    "bad yaml": "floor: {kind: office\n",
    "tag": "name: !!python/object:os.system ls\n",
    "empty": "",
    "nan number": "dmsmd_mapping: 1\nfeatures: {gamma2: .nan}\n",
    "huge count": "dmsmd_mapping: 1\nrobots: {count: 100000000000}\n",
    "wrong shape": "dmsmd_mapping: 1\nfeatures: {points: 12}\n",
    "string rows": "dmsmd_mapping: 1\nfeatures: {points: [[a, b]]}\n",
}


@pytest.mark.parametrize("name", list(HOSTILE))
def test_hostile_files_give_one_clear_error(tmp_path, name):
    p = tmp_path / "hostile.yaml"
    body = HOSTILE[name]
    p.write_bytes(body if isinstance(body, bytes) else body.encode())
    with pytest.raises(ScenarioError) as exc:
        load_mapping_scenario(p)
    msg = str(exc.value)
    assert "\n" not in msg and len(msg) < 300


def test_huge_file_is_refused_before_reading(tmp_path):
    p = tmp_path / "big.yaml"
    with open(p, "wb") as fh:
        fh.seek(9 * 1024 * 1024)
        fh.write(b"\n")
    with pytest.raises(ScenarioError, match="bytes; at most"):
        load_mapping_scenario(p)


def test_a_dumped_file_loads_back(tmp_path):
    d = copy.deepcopy(tiny_dict())
    p = tmp_path / "tiny.yaml"
    p.write_text(yaml.safe_dump(d))
    sc = load_mapping_scenario(p)
    assert sc.name == "tiny" and sc.n_robots == 3
