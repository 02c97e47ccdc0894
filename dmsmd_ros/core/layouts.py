"""Generators of localization networks a user would build: a site, its agents, its anchors, its radios.

Three families, each drawn from a seed, so that a method can be judged on members nobody tuned it on
(other seeds, sizes, aspect ratios):

* ``mixed``: agents uniform in a ``width x height`` site, an edge wherever two agents are within
  ``radius``, anchors the agents nearest the corners; on every edge ranges (``sigma_range``), and on
  a fraction ``bearing_fraction`` of the edges bearings both ways (``sigma_bearing``), half of those
  with the range as well (``range_bearing``), half without (``bearing``);
* ``corridor``: a long thin site (``width`` along the strip, ``height`` across), anchors the two
  agents nearest each end's corners, ranges on every edge;
* ``uniform``: as ``mixed`` with ranges only.

A draw whose graph is disconnected is drawn again (the next sub-seed), at most :data:`ATTEMPTS` times.
"""

from __future__ import annotations

from dataclasses import dataclass, field, replace
from typing import Any

import numpy as np

from .graphs import is_connected, normalize_edges
from .likelihoods import get as get_model
from .scenario import Prior, Scenario, ScenarioError

FAMILIES = ("mixed", "corridor", "uniform")
#: draws of one seed before a layout is given up as disconnected
ATTEMPTS = 200


@dataclass(frozen=True)
class Layout:
    """One member of a family: the site, its agents and radios (all lengths in metres, angles in rad)."""

    family: str
    n: int
    width: float
    height: float
    radius: float
    sigma_range: float = 0.15
    sigma_bearing: float = 0.03
    bearing_fraction: float = 0.0
    options: dict[str, Any] = field(default_factory=dict)  # Scenario options (prior, step_size, gvi, pooling)

    def __post_init__(self) -> None:
        if self.family not in FAMILIES:
            raise ScenarioError(f"layout family must be one of {', '.join(FAMILIES)}, got {self.family!r}")
        if not (self.width > 0 and self.height > 0 and self.radius > 0):
            raise ScenarioError("layout width, height and radius must be positive")
        if not 0.0 <= self.bearing_fraction <= 1.0:
            raise ScenarioError("layout bearing_fraction must lie in [0, 1]")

    def label(self) -> str:
        extra = f", bearings on {self.bearing_fraction:.0%}" if self.bearing_fraction else ""
        return (f"{self.family} {self.n} agents in {self.width:g} x {self.height:g} m, edges within {self.radius:g} m"
                + extra)

    def with_options(self, **options: Any) -> Layout:
        return replace(self, options={**self.options, **options})


#: the two held-out cases that folded, and a 100-agent network (their families' first members)
MIXED40 = Layout("mixed", 40, 50.0, 50.0, 13.4, sigma_range=0.15, sigma_bearing=0.03, bearing_fraction=0.47)
CORRIDOR20 = Layout("corridor", 20, 40.0, 6.0, 8.0, sigma_range=0.3)
UNIFORM100 = Layout("uniform", 100, 100.0, 100.0, 15.0, sigma_range=0.15)


def draw_positions(layout: Layout, seed: int) -> tuple[np.ndarray, tuple[tuple[int, int], ...]]:
    """Agents uniform in the site and the edges within ``radius``; the first connected draw of
    ``numpy.random.default_rng([seed, attempt])``."""
    size = np.array([layout.width, layout.height])
    for attempt in range(ATTEMPTS):
        pts = np.random.default_rng([seed, attempt]).random((layout.n, 2)) * size
        dist = np.linalg.norm(pts[:, None] - pts[None], axis=-1)
        iu, ju = np.nonzero(np.triu(dist <= layout.radius, k=1))
        edges = normalize_edges(layout.n, zip(iu.tolist(), ju.tolist(), strict=True))
        if is_connected(layout.n, edges):
            return pts, edges
    raise ScenarioError(f"{layout.label()}: no connected draw in {ATTEMPTS} attempts (a larger radius?)")


def corner_agents(positions: np.ndarray, per_corner: int = 1) -> list[int]:
    """The ``per_corner`` agents nearest each corner of the bounding box, without repeats."""
    lo, hi = positions.min(axis=0), positions.max(axis=0)
    corners = np.array([[lo[0], lo[1]], [hi[0], lo[1]], [hi[0], hi[1]], [lo[0], hi[1]]])
    out: list[int] = []
    for c in corners:
        order = np.argsort(np.linalg.norm(positions - c, axis=1))
        out += [int(k) for k in order if k not in out][:per_corner]
    return sorted(out)


def measurement_models(layout: Layout, edges: tuple[tuple[int, int], ...],
                       seed: int) -> tuple[tuple[str, ...], np.ndarray]:
    """The model and noise covariance of every directed edge (sorted, as ``Scenario.directed_edges``).
    An undirected edge gets bearings both ways with probability ``bearing_fraction`` (then with the range
    too or not, evenly), else ranges both ways."""
    rng = np.random.default_rng([seed, 1_000_003])
    kind: dict[tuple[int, int], str] = {}
    for e in edges:
        if layout.family == "mixed" and rng.random() < layout.bearing_fraction:
            kind[e] = "range_bearing" if rng.random() < 0.5 else "bearing"
        else:
            kind[e] = "range"
    directed = sorted({(i, j) for i, j in edges} | {(j, i) for i, j in edges})
    names = tuple(kind[(min(i, j), max(i, j))] for i, j in directed)
    width = max(get_model(m).z_dim(2) for m in set(names))
    cov = np.broadcast_to(np.eye(width), (len(directed), width, width)).copy()
    sr2, sb2 = layout.sigma_range**2, layout.sigma_bearing**2
    for k, name in enumerate(names):
        if name == "range":
            cov[k, 0, 0] = sr2
        elif name == "bearing":
            cov[k, 0, 0] = sb2
        else:
            cov[k, :2, :2] = np.diag([sr2, sb2])
    return names, cov


def make(layout: Layout, seed: int) -> Scenario:
    """The scenario of ``layout`` drawn from ``seed`` (positions, edges, anchors and models from the seed;
    the measurements come later, from the run's own seed)."""
    pts, edges = draw_positions(layout, seed)
    anchors = corner_agents(pts)
    pts = pts - pts[anchors[0]]
    models, cov = measurement_models(layout, edges, seed)
    opts = dict(layout.options)
    opts.setdefault("prior", Prior())
    return Scenario(n=layout.n, edges=edges, positions=pts, anchors=tuple(anchors), noise_cov=cov, models=models,
                    name=f"{layout.family}{layout.n}-seed{seed}", **opts)


__all__ = ["CORRIDOR20", "FAMILIES", "MIXED40", "UNIFORM100", "Layout", "corner_agents", "draw_positions", "make",
           "measurement_models"]
