"""An agent's phase before step 0 when its prior is the measurement-derived start
(:mod:`dmsmd_ros.core.start_exchange`, docs/held_out_localization.md "The start in a ROS run").

The agent holds the world's measurements of steps ``0 .. K-1`` (its status names ``start_steps`` = K and
``start_missing``, the first step it lacks, so that the world serves them ahead of step 0), averages its
own rows into its table, floods the tables with its neighbours (topic ``agent_<i>/start_to_<j>``), and
once it holds every agent's table runs the start's rule (:func:`dmsmd_ros.core.initialization.resolve_start`)
on them: the same rule on the same numbers as the batch.  Until then it takes no step; the neighbours'
step-0 marginals that arrive meanwhile are kept (at most :data:`EARLY`) and read once it has resolved.
"""

from __future__ import annotations

import hashlib
import time

import numpy as np

from ...core.initialization import Initialization, resolve_start
from ...core.measurements import Measurement
from ...core.scenario import Scenario
from ...core.start_exchange import Flood, observed_edges, start_steps, table_shape
from ..conventions.params import ConfigurationError

#: the starts computed in this process: the in-process driver's agents hold the same tables, so the first
#: computes the start and the others read it (the rule is a function of the scenario and the tables alone)
_COMPUTED: list[tuple[Scenario, bytes, tuple[Scenario, Initialization | None]]] = []
_KEEP = 4

#: neighbours' marginals kept while the start is computed, per neighbour and pooling round
EARLY = 8
#: the header and table ids of a start message, in bytes (msg_schemas/start.md), beside the tables
_OVERHEAD = 512


class StartPhase:
    def __init__(self, scenario: Scenario, agent: int, run_steps: int, max_future: int) -> None:
        self.scenario, self.agent = scenario, agent
        available = start_steps(run_steps)
        if max_future <= available:
            raise ConfigurationError(f"parameter max_future {max_future}: the start reads the first {available} steps' "
                                     "measurements before step 0, which needs max_future above that")
        self.flood = Flood(scenario, agent, available)
        #: the agent's scenario until the start is resolved (its context and belief are replaced then)
        self.placeholder = resolve_start(scenario, np.zeros((0, len(scenario.directed_edges), scenario.z_width)))[0]
        self.targets = scenario.directed_edges[observed_edges(scenario, agent), 1]
        self.holds_own = False
        self.resolved = False
        self.init: Initialization | None = None
        self.sent_at = 0.0
        self.began = time.monotonic()
        self.seconds = 0.0
        self.early: list[tuple[int, bytes]] = []
        self._replied: dict[int, float] = {}
        size = sum(int(np.prod(table_shape(scenario, k, available))) + 1 for k in range(scenario.n))
        self.max_bytes = 8 * size + _OVERHEAD

    def missing(self, held: dict[int, list[Measurement]]) -> int:
        """The first of the steps ``0 .. K-1`` whose measurements are not here (K when all are)."""
        return next((t for t in range(self.flood.available) if t not in held), self.flood.available)

    def own_rows(self, held: dict[int, list[Measurement]]) -> np.ndarray | None:
        """My rows of steps ``0 .. K-1`` ``(K, k_i, M)`` in the order of my observed edges, or None while one
        step is missing."""
        if self.missing(held) < self.flood.available:
            return None
        m = self.scenario.z_width
        slot = {int(j): r for r, j in enumerate(self.targets)}
        out = np.zeros((self.flood.available, len(self.targets), m))
        for t in range(self.flood.available):
            for row in held[t]:
                out[t, slot[row.target], : len(row.z)] = row.z
        return out

    def hold(self, rows: np.ndarray) -> None:
        self.flood.hold_own(rows)
        self.holds_own = True

    def may_reply(self, sender: int, now: float, every: float = 0.5) -> bool:
        """A neighbour that holds fewer tables than the network has: send it mine, at most every ``every`` s."""
        if now - self._replied.get(sender, -np.inf) < every:
            return False
        self._replied[sender] = now
        return True

    def keep_early(self, sender: int, msg: bytes, rounds: int) -> bool:
        if sum(1 for s, _ in self.early if s == sender) >= EARLY * max(rounds, 1):
            return False
        self.early.append((sender, msg))
        return True

    def resolve(self) -> tuple[Scenario, Initialization | None]:
        """The start's rule on every agent's table (:func:`resolve_start`): the resolved scenario."""
        digest = hashlib.sha256()
        for k in sorted(self.flood.tables):
            digest.update(np.ascontiguousarray(self.flood.tables[k]).tobytes())
        key = digest.digest()
        for sc, k, out in _COMPUTED:
            if sc is self.scenario and k == key:
                return out
        out = resolve_start(self.scenario, self.flood.means())
        _COMPUTED.append((self.scenario, key, out))
        del _COMPUTED[:-_KEEP]
        return out

    def done(self, init: Initialization | None, now: float) -> None:
        self.resolved = True
        self.init = init
        self.seconds = now - self.began

    def status_values(self, held: dict[int, list[Measurement]] | None = None) -> dict[str, object]:
        v: dict[str, object] = {"start_steps": self.flood.available, "start_tables": len(self.flood.tables),
                                "start_resolved": self.resolved}
        if held is not None and not self.resolved:
            v["start_missing"] = self.missing(held)
        if self.resolved:
            v["start_seconds"] = round(self.seconds, 3)
            v["start_rival_m"] = round(float(self.init.rival[self.agent]), 3) if self.init is not None else 0.0
        return v
