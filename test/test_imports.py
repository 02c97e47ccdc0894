"""The package's import graph: no cycle between modules, and no import from a lower layer to a higher one.

Every ``import`` and ``from ... import`` of a ``dmsmd_ros`` module is an edge, wherever it stands (inside
functions too: a lazy import is still a dependency); only the imports under ``if TYPE_CHECKING:`` are
left out, since they never run.  ``from P import name`` is an edge to the module ``P.name`` when that is a
module, else to ``P``.  Read with :mod:`ast` only: nothing is imported.

The layers (docs/architecture.md): a module may import modules of its own layer and of the layers below,
never above; the localization and mapping nodes, on one layer, do not import each other; and the ROS-free
rooms import no ROS package.
"""

from __future__ import annotations

import ast
from collections import defaultdict
from pathlib import Path

import pytest

PACKAGE = Path(__file__).resolve().parents[1] / "dmsmd_ros"

#: room -> layer; a module belongs to the room of the longest prefix of its name
LAYERS: dict[str, int] = {
    "dmsmd_ros": 0,  # the package root: its version, nothing else
    "dmsmd_ros.core": 0,  # the numerical core
    "dmsmd_ros.mapping": 1,  # the mapping example (ROS-free)
    "dmsmd_ros.datasets": 1,  # real data sets (ROS-free)
    "dmsmd_ros.ros.interfaces": 2,  # topics, QoS, message layouts and their CDR codecs
    "dmsmd_ros.ros.conventions": 2,  # parameters, ROS arguments, stopping, running one node, scenario files
    "dmsmd_ros.ros.recording": 3,  # the recorder, MCAP, schemas, markers, the publishers' tap
    "dmsmd_ros.ros.network": 4,  # waits, graph checks, run modes, ticker, sync serving, the single-process driver loop
    "dmsmd_ros.ros.player": 4,  # the player of recorded data sets (the inputs of either network)
    "dmsmd_ros.ros.localization": 5,  # agent, world, their driver
    "dmsmd_ros.ros.mapping": 5,  # mapper, mapping world, their driver
    "dmsmd_ros.ros.landmarks": 5,  # the landmark robots of a real dataset, their driver
    "dmsmd_ros.ros": 6,  # the entry points, the simulate command line (either driver)
    "dmsmd_ros.batch": 7,  # python -m dmsmd_ros.batch
    "dmsmd_ros.report": 7,  # the report of a recording
    "dmsmd_ros.bench": 7,  # the benchmarks
}
#: rooms of one layer that must not import each other (a change to one concern touches one folder)
APART = {("dmsmd_ros.ros.localization", "dmsmd_ros.ros.mapping"),
         ("dmsmd_ros.ros.mapping", "dmsmd_ros.ros.localization"),
         ("dmsmd_ros.ros.landmarks", "dmsmd_ros.ros.localization"),
         ("dmsmd_ros.ros.landmarks", "dmsmd_ros.ros.mapping")}
#: rooms that run without ROS, and the packages of ROS they must not import
ROS_FREE = ("dmsmd_ros.core", "dmsmd_ros.mapping", "dmsmd_ros.datasets")
ROS_PACKAGES = {"rclpy", "rcl_interfaces", "builtin_interfaces", "std_msgs", "geometry_msgs", "sensor_msgs",
                "nav_msgs", "diagnostic_msgs", "visualization_msgs", "ament_index_python", "rosidl_runtime_py"}


def modules(package: Path) -> dict[str, Path]:
    """Every module of ``package`` by its dotted name (a package by the name of its ``__init__``)."""
    out = {}
    for path in sorted(package.rglob("*.py")):
        parts = list(path.relative_to(package.parent).with_suffix("").parts)
        if parts[-1] == "__init__":
            parts.pop()
        out[".".join(parts)] = path
    return out


def _type_checking(node: ast.If) -> bool:
    t = node.test
    return (isinstance(t, ast.Name) and t.id == "TYPE_CHECKING") or (
        isinstance(t, ast.Attribute) and t.attr == "TYPE_CHECKING")


def _runtime_imports(tree: ast.AST):
    """Every import statement that can run (not under ``if TYPE_CHECKING:``)."""
    stack = [tree]
    while stack:
        node = stack.pop()
        if isinstance(node, ast.If) and _type_checking(node):
            stack.extend(node.orelse)
            continue
        if isinstance(node, (ast.Import, ast.ImportFrom)):
            yield node
        stack.extend(ast.iter_child_nodes(node))


def imports(mods: dict[str, Path], root: str) -> tuple[dict[str, set[str]], dict[str, set[str]]]:
    """``(edges, outside)``: the modules of ``root`` each module imports, and the top-level names of the
    other packages it imports."""
    edges: dict[str, set[str]] = defaultdict(set)
    outside: dict[str, set[str]] = defaultdict(set)
    for name, path in mods.items():
        pkg = name if path.name == "__init__.py" else name.rpartition(".")[0]
        for node in _runtime_imports(ast.parse(path.read_text(), str(path))):
            if isinstance(node, ast.Import):
                targets = [a.name for a in node.names]
            elif node.level:
                base = pkg.split(".")[: len(pkg.split(".")) - (node.level - 1)]
                source = ".".join(base + ([node.module] if node.module else []))
                targets = [f"{source}.{a.name}" if f"{source}.{a.name}" in mods else source for a in node.names]
            else:
                source = node.module or ""
                targets = [f"{source}.{a.name}" if f"{source}.{a.name}" in mods else source for a in node.names]
            for t in targets:
                if t == root or t.startswith(root + "."):
                    while t not in mods:  # import a.b.c of a module a.b: the module
                        t = t.rpartition(".")[0]
                    if t != name:
                        edges[name].add(t)
                else:
                    outside[name].add(t.partition(".")[0])
    return edges, outside


def cycles(edges: dict[str, set[str]]) -> list[list[str]]:
    """The strongly connected components of more than one module (Tarjan), each sorted."""
    index: dict[str, int] = {}
    low: dict[str, int] = {}
    on_stack: set[str] = set()
    stack: list[str] = []
    out: list[list[str]] = []
    counter = 0
    nodes = set(edges) | {t for ts in edges.values() for t in ts}
    for start in sorted(nodes):
        if start in index:
            continue
        work = [(start, iter(sorted(edges.get(start, ()))))]
        index[start] = low[start] = counter
        counter += 1
        stack.append(start)
        on_stack.add(start)
        while work:
            v, children = work[-1]
            for w in children:
                if w not in index:
                    index[w] = low[w] = counter
                    counter += 1
                    stack.append(w)
                    on_stack.add(w)
                    work.append((w, iter(sorted(edges.get(w, ())))))
                    break
                if w in on_stack:
                    low[v] = min(low[v], index[w])
            else:
                work.pop()
                if work:
                    low[work[-1][0]] = min(low[work[-1][0]], low[v])
                if low[v] == index[v]:
                    comp = []
                    while True:
                        w = stack.pop()
                        on_stack.discard(w)
                        comp.append(w)
                        if w == v:
                            break
                    if len(comp) > 1:
                        out.append(sorted(comp))
    return sorted(out)


def room(module: str, layers: dict[str, int]) -> str | None:
    """The room of ``module``: the longest prefix of it in ``layers`` (None: no room)."""
    best = None
    for r in layers:
        if (module == r or module.startswith(r + ".")) and (best is None or len(r) > len(best)):
            best = r
    return best


def layer_problems(edges: dict[str, set[str]], layers: dict[str, int],
                   apart: set[tuple[str, str]]) -> list[str]:
    """Every import from a lower layer to a higher one, and between rooms kept apart."""
    out = []
    for a, targets in sorted(edges.items()):
        ra = room(a, layers)
        for b in sorted(targets):
            rb = room(b, layers)
            if ra is None or rb is None:
                continue
            if layers[rb] > layers[ra]:
                out.append(f"{a} (layer {layers[ra]}) imports {b} (layer {layers[rb]})")
            elif (ra, rb) in apart:
                out.append(f"{a} imports {b}: {ra} and {rb} are kept apart")
    return out


@pytest.fixture(scope="module")
def graph() -> tuple[dict[str, Path], dict[str, set[str]], dict[str, set[str]]]:
    mods = modules(PACKAGE)
    return (mods, *imports(mods, "dmsmd_ros"))


def test_every_module_has_a_layer(graph):
    mods, _, _ = graph
    assert [m for m in mods if room(m, LAYERS) is None] == []


def test_no_import_cycle(graph):
    _, edges, _ = graph
    assert cycles(edges) == []


def test_no_import_goes_up_a_layer(graph):
    _, edges, _ = graph
    assert layer_problems(edges, LAYERS, APART) == []


def test_the_ros_free_rooms_import_no_ros_package(graph):
    _, _, outside = graph
    found = {m: sorted(names & ROS_PACKAGES) for m, names in outside.items()
             if m.startswith(ROS_FREE) and names & ROS_PACKAGES}
    assert found == {}


def test_the_walk_finds_what_it_forbids(tmp_path):
    """A package made for the purpose: a cycle through an import inside a function, an import up a layer,
    a lazy import under TYPE_CHECKING (not an edge) and one of a submodule by name."""
    pkg = tmp_path / "pkg"
    (pkg / "low").mkdir(parents=True)
    (pkg / "high").mkdir()
    for d in (pkg, pkg / "low", pkg / "high"):
        (d / "__init__.py").write_text("")
    (pkg / "low" / "a.py").write_text("def f():\n    from . import b\n")
    (pkg / "low" / "b.py").write_text("from .a import f\n")
    (pkg / "low" / "c.py").write_text("from typing import TYPE_CHECKING\nif TYPE_CHECKING:\n"
                                      "    from ..high import d\nimport rclpy\n")
    (pkg / "high" / "d.py").write_text("from ..low import c\n")
    (pkg / "low" / "e.py").write_text("from pkg.high.d import x\n")
    mods = modules(pkg)
    edges, outside = imports(mods, "pkg")
    assert cycles(edges) == [["pkg.low.a", "pkg.low.b"]]
    assert edges["pkg.low.c"] == set() and outside["pkg.low.c"] == {"typing", "rclpy"}
    assert edges["pkg.high.d"] == {"pkg.low.c"}
    layers = {"pkg": 0, "pkg.low": 0, "pkg.high": 1}
    assert layer_problems(edges, layers, set()) == ["pkg.low.e (layer 0) imports pkg.high.d (layer 1)"]
    assert layer_problems(edges, {"pkg": 0, "pkg.low": 1, "pkg.high": 1},
                          {("pkg.high", "pkg.low")}) == ["pkg.high.d imports pkg.low.c: pkg.high and pkg.low are "
                                                         "kept apart"]
