"""Hostile scenario files: one clear error that names the key, in bounded time and memory.

Each case is a file an attacker (or a typo) can hand to ``simulate``, ``agent`` or ``world``.
The limits are those of :mod:`dmsmd_ros.core.limits` (docs/failures.md).
"""

from __future__ import annotations

import re
import resource
import time
from pathlib import Path

import pytest

from dmsmd_ros.core import limits, yamlio
from dmsmd_ros.core.scenario import ScenarioError, load_scenario, make_scenario, scenario_from_dict

REPO = Path(__file__).resolve().parents[1]
DOCUMENTS = [REPO / "README.md", *sorted((REPO / "docs").glob("*.md"))]

BASE = """dmsmd_scenario: 1
name: small
agents: 4
edges: [[0, 1], [1, 2], [2, 3]]
positions: [[0, 0], [10, 0], [20, 0], [30, 0]]
anchors: [0]
"""


def _write(tmp_path: Path, text: str | bytes, name: str = "s.yaml") -> Path:
    p = tmp_path / name
    p.write_bytes(text if isinstance(text, bytes) else text.encode())
    return p


def _rss_mb() -> float:
    return resource.getrusage(resource.RUSAGE_SELF).ru_maxrss / 1024


def _rejects(path: Path, pattern: str, seconds: float = 5.0) -> None:
    before = _rss_mb()
    started = time.monotonic()
    with pytest.raises(ScenarioError, match=pattern):
        load_scenario(path)
    assert time.monotonic() - started < seconds
    assert _rss_mb() - before < 500  # peak memory grew by less than 500 MB (a billion agents would be GBs)


def test_a_billion_agents_is_refused_before_anything_is_allocated(tmp_path):
    _rejects(_write(tmp_path, BASE.replace("agents: 4", "agents: 1000000000")), r"agents must lie in 2\.\.10,000")


@pytest.mark.parametrize("graph", ["ring", "geometric", "complete"])
def test_a_hundred_thousand_agent_graph_is_refused(tmp_path, graph):
    text = f"agents: 100000\ngraph: {{kind: {graph}}}\n"
    _rejects(_write(tmp_path, text), r"agents must lie in 2\.\.10,000")


def test_a_large_complete_graph_is_refused_by_its_edge_count(tmp_path):
    _rejects(_write(tmp_path, "agents: 5000\ngraph: {kind: complete}\n"), r"graph: .*12,497,500 edges; at most 100,000")


def test_a_large_network_keeps_its_weights_sparse():
    sc = make_scenario("ring", 10_000)
    assert sc.weights.nnz == 3 * 10_000
    assert abs(sc.weights[5, 6] - 1 / 3) < 1e-15


def test_negative_agents_get_a_sensible_message(tmp_path):
    _rejects(_write(tmp_path, BASE.replace("agents: 4", "agents: -4")), r"agents must lie in 2\.\.10,000, got -4")


def test_an_alias_bomb_is_refused(tmp_path):
    bomb = "a: &a [x, x, x, x, x, x, x, x, x]\n" + "".join(
        f"{c}: &{c} [*{p}, *{p}, *{p}, *{p}, *{p}, *{p}, *{p}, *{p}, *{p}]\n"
        for p, c in zip("abcdefgh", "bcdefghi", strict=True))
    text = BASE.replace("name: small", "name: *i") + bomb
    _rejects(_write(tmp_path, text), "anchors|aliases")


def test_deep_nesting_is_refused(tmp_path):
    deep = "[" * 100_000 + "]" * 100_000
    _rejects(_write(tmp_path, BASE.replace("name: small", f"name: {deep}")), "nest|depth")
    mid = "[" * 40 + "]" * 40  # deeper than the limit, shallower than libyaml's own
    _rejects(_write(tmp_path, BASE.replace("name: small", f"name: {mid}")),
             f"nested deeper than {limits.MAX_YAML_DEPTH}")


def test_random_bytes_are_refused(tmp_path):
    import numpy as np

    junk = np.random.default_rng(3).integers(0, 256, 4096, dtype=np.uint8).tobytes()
    _rejects(_write(tmp_path, junk), "not UTF-8|NUL|not valid YAML")


def test_a_huge_file_is_refused_by_its_size(tmp_path):
    rows = ", ".join(["[1.0, 2.0]"] * 6_000_000)  # ~70 MB
    _rejects(_write(tmp_path, BASE.replace("positions: [[0, 0], [10, 0], [20, 0], [30, 0]]", f"positions: [{rows}]")),
             r"bytes; at most 8,388,608", seconds=3.0)


@pytest.mark.parametrize("noise", ["1.0e-300", "5.0e-324", "1.0e300", "-1", ".nan", ".inf"])
def test_noise_outside_the_limits_names_the_key(tmp_path, noise):
    _rejects(_write(tmp_path, BASE + f"noise: {{default: {noise}}}\n"), r"noise\.default")
    _rejects(_write(tmp_path, BASE + f'noise: {{edges: {{"0->1": {noise}}}}}\n'), r"noise\.edges\.0->1")


def test_an_ill_conditioned_noise_matrix_names_the_key(tmp_path):
    _rejects(_write(tmp_path, BASE + "noise: {default: [[1.0, 0.0], [0.0, 1.0e-7]]}\n"), r"noise\.default.*eigenvalues")
    _rejects(_write(tmp_path, BASE + "noise: {default: [[1.0e3, 0.0], [0.0, 1.0e-4]]}\n"), r"noise\.default.*condition")


@pytest.mark.parametrize("value", ["1.0e300", "2.0e6"])
def test_positions_outside_the_limits_are_refused(tmp_path, value):
    text = BASE.replace("[30, 0]]", f"[{value}, 0]]")
    _rejects(_write(tmp_path, text), r"positions\[3\]: coordinates must lie within")


@pytest.mark.parametrize("key, value", [("information", "1.0e-300"), ("anchor_information", "1.0e300"),
                                         ("information", "0")])
def test_prior_outside_the_limits_names_the_key(tmp_path, key, value):
    _rejects(_write(tmp_path, BASE + f"prior: {{{key}: {value}}}\n"), rf"prior\.{key}")


def test_a_huge_step_size_is_refused(tmp_path):
    _rejects(_write(tmp_path, BASE + "step_size: {kind: constant, a: 1.0e300}\n"), r"step_size\.a")


def test_numbers_are_read_as_a_user_writes_them(tmp_path):
    sc = load_scenario(_write(tmp_path, BASE + "prior: {information: 1e-2, anchor_information: 1.0e6}\n"))
    assert sc.prior.information == 0.01 and sc.prior.anchor_information == 1e6


def test_wrong_shapes_are_clear_errors():
    with pytest.raises(ScenarioError, match="positions must be a list of 4 coordinate rows"):
        scenario_from_dict({"agents": 4, "edges": [[0, 1], [1, 2], [2, 3]], "positions": [[0, 0]]})
    with pytest.raises(ScenarioError, match="edges: 100,001 edges"):
        scenario_from_dict({"agents": 4, "edges": [[0, 1]] * 100_001, "positions": [[0, 0]] * 4})


def _readme_yaml_blocks() -> list[str]:
    return [b for doc in DOCUMENTS for b in re.findall(r"```yaml\n(.*?)```", doc.read_text(), flags=re.S)]


def test_every_yaml_block_of_the_readme_loads():
    """Every ```yaml block of the README and of ``docs/*.md`` loads, and a scenario example is valid."""
    blocks = _readme_yaml_blocks()
    assert len(blocks) >= 2  # the scenario file's and the nonlinear measurement block (docs/formats.md, nonlinear.md)
    for text in blocks:
        data = yamlio.loads(text, "README block")
        if isinstance(data, dict) and "dmsmd_scenario" in data:
            scenario_from_dict(data)  # a scenario example must be a valid scenario
