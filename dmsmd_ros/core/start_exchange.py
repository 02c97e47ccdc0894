"""What the agents exchange before step 0 to compute the measurement-derived start (:mod:`.initialization`).

The start (``prior.mean: multilateration``) reads the network's measurements averaged over the first
``s`` steps, for the few ``s`` it may use (:func:`prefixes`: 5, 10, 20, ... up to ``MAX_STEPS`` or the
steps of the run).  Its rule is one function of those averages, :func:`.initialization.multilateration`;
the batch and the ROS agents call it on the same averages, which they obtain in the same way:

1. **Own measurements.**  Agent ``i`` holds its measurements of steps ``0 .. K-1`` before step 0
   (:func:`start_steps`: ``K = min(MAX_STEPS, T)``), the rows of the directed edges it observes.  In a
   ROS run the world serves them ahead (the agent's status names ``start_steps``); the run's steps
   ``0 .. K-1`` use the same measurements again.
2. **Own table.**  It averages them into its *table* (:func:`own_table`): ``(P, k_i, M)``, one row per
   prefix length and directed edge it observes (:func:`.network_cost.mean_rows`).
3. **Flood.**  It sends every table it holds to each one-hop neighbour and forwards each table it
   learns (:class:`Flood`), until it holds all ``n`` (every agent knows ``n`` and the graph from the
   scenario).  A table crosses each directed edge at most a few times; the flood is over after
   ``eccentricity(i)`` rounds at agent ``i``, the graph's diameter for the last agent
   (:func:`flood_rounds`).  One message carries ``P x (sum of out-degrees) x M`` numbers at most.
4. **The start.**  Every agent then runs the start's rule on the assembled averages
   (:class:`StartMeans`) and takes its own prior from it; the batch assembles the same tables from the
   run's measurements (:meth:`StartMeans.from_measurements`) and runs the same rule.

What this leaves out: locality of *computation*.  Every agent computes the whole network's start
(seconds on 40 agents), because parts of the rule are decisions about the whole network (whether any
agent of the chain's front is decided, the steps doubled for everyone, the network mirrored across the
anchors' lines, the best of competing reflections).  The messages are local (one hop); the knowledge is
global after the flood.
"""

from __future__ import annotations

from collections import deque

import numpy as np

from . import limits
from .network_cost import mean_rows
from .scenario import Scenario

#: the start reads the first STEPS steps at first, and doubles them while its data do not decide ...
STEPS = 5
#: ... up to this many
MAX_STEPS = 160


def start_steps(run_steps: int) -> int:
    """``K``: the steps whose measurements the start may read, of a run of ``run_steps`` (0: no limit)."""
    return MAX_STEPS if run_steps <= 0 else min(MAX_STEPS, run_steps)


def prefixes(available: int, steps: int = STEPS, max_steps: int = MAX_STEPS) -> tuple[int, ...]:
    """The prefix lengths the start may average over with ``available`` steps at hand: ``steps`` doubled up
    to ``max_steps`` (each capped at what is available)."""
    top = max(1, min(max_steps, available))
    s = max(1, min(steps, available))
    out = [s]
    while s < top:
        s = min(2 * s, top)
        out.append(s)
    return tuple(out)


def observed_edges(scenario: Scenario, i: int) -> np.ndarray:
    """The directed edges agent ``i`` observes (its rows of every step's measurements)."""
    return np.flatnonzero(scenario.directed_edges[:, 0] == i)


def own_table(scenario: Scenario, i: int, z_rows: np.ndarray, available: int) -> np.ndarray:
    """Agent ``i``'s table ``(P, k_i, M)``: its rows ``z_rows`` ``(>= K, k_i, M)`` of steps ``0 ..``,
    averaged over each prefix of :func:`prefixes` (``available`` = ``K``)."""
    ks = observed_edges(scenario, i)
    return np.stack([mean_rows(scenario, ks, z_rows[:s]) for s in prefixes(available)])


def table_shape(scenario: Scenario, k: int, available: int) -> tuple[int, int, int]:
    return len(prefixes(available)), len(observed_edges(scenario, k)), scenario.z_width


class StartMeans:
    """The averaged measurements the start reads: ``mean(s)`` ``(E, M)`` for each ``s`` of
    :func:`prefixes` (``available`` = the steps held)."""

    def __init__(self, scenario: Scenario, tables: dict[int, np.ndarray], available: int,
                 z: np.ndarray | None = None) -> None:
        self.scenario, self.available, self._z = scenario, int(available), z
        self._means: dict[int, np.ndarray] = {}
        e = scenario.directed_edges
        for p, s in enumerate(prefixes(available)):
            out = np.zeros((len(e), scenario.z_width))
            for k, table in tables.items():
                out[observed_edges(scenario, k)] = table[p]
            self._means[s] = out

    @classmethod
    def from_measurements(cls, scenario: Scenario, z: np.ndarray) -> StartMeans:
        """The batch's: every agent's table from the run's measurements ``z`` ``(T, E, M)``, as each agent
        computes its own (:func:`own_table`), assembled."""
        z = np.asarray(z, dtype=float)
        k = start_steps(len(z)) if len(z) else 0
        tables = {i: own_table(scenario, i, z[:k, observed_edges(scenario, i)], k) for i in range(scenario.n)}
        return cls(scenario, tables, k, z)

    def mean(self, s: int) -> np.ndarray:
        """Every edge's measurement averaged over the first ``s`` steps."""
        if s not in self._means:
            if self._z is None:
                raise ValueError(f"the start's exchange holds the averages of {sorted(self._means)} steps, not {s}")
            self._means[s] = mean_rows(self.scenario, np.arange(len(self.scenario.directed_edges)), self._z[:s])
        return self._means[s]

    def __len__(self) -> int:
        return self.available


def as_means(scenario: Scenario, z: np.ndarray | StartMeans) -> StartMeans:
    return z if isinstance(z, StartMeans) else StartMeans.from_measurements(scenario, z)


class Flood:
    """Agent ``i``'s side of step 3: the tables it holds, those it has not yet sent to each neighbour."""

    def __init__(self, scenario: Scenario, i: int, available: int) -> None:
        self.scenario, self.i, self.available = scenario, i, int(available)
        self.tables: dict[int, np.ndarray] = {}
        self.neighbors = tuple(scenario.neighbors[i])

    @property
    def complete(self) -> bool:
        return len(self.tables) == self.scenario.n

    def hold_own(self, z_rows: np.ndarray) -> None:
        self.tables[self.i] = own_table(self.scenario, self.i, z_rows, self.available)

    def problem(self, k: int, table: np.ndarray) -> str | None:
        """Why ``table`` cannot be agent ``k``'s (None when it can): its shape, finite values within the
        wire's bound."""
        if not 0 <= k < self.scenario.n:
            return f"agent {k} is not in the scenario (0..{self.scenario.n - 1})"
        want = table_shape(self.scenario, k, self.available)
        if table.shape != want:
            return f"agent {k}'s table has shape {table.shape}, expected {want}"
        if not np.all(np.isfinite(table)) or (table.size and np.abs(table).max() > limits.MAX_MEASUREMENT):
            return f"agent {k}'s table holds a value that is not finite or exceeds {limits.MAX_MEASUREMENT:g}"
        return None

    def merge(self, tables: dict[int, np.ndarray]) -> list[int]:
        """Keep the tables not held yet (each already checked by :meth:`problem`); the agents they are of."""
        new = [k for k in sorted(tables) if k not in self.tables]
        for k in new:
            self.tables[k] = np.array(tables[k], dtype=float)
        return new

    def means(self) -> StartMeans:
        if not self.complete:
            raise ValueError(f"agent {self.i} holds {len(self.tables)} of {self.scenario.n} tables")
        return StartMeans(self.scenario, self.tables, self.available)


def flood_rounds(scenario: Scenario) -> int:
    """Rounds until every agent holds every table when each forwards what it learned in the round before:
    the graph's diameter (breadth-first from every agent)."""
    nbrs = scenario.neighbors
    worst = 0
    for root in range(scenario.n):
        depth = {root: 0}
        todo = deque([root])
        while todo:
            a = todo.popleft()
            for b in nbrs[a]:
                if b not in depth:
                    depth[b] = depth[a] + 1
                    todo.append(b)
        worst = max(worst, max(depth.values()))
    return worst


__all__ = ["MAX_STEPS", "STEPS", "Flood", "StartMeans", "as_means", "flood_rounds", "own_table", "prefixes",
           "start_steps"]
