"""The landmark problem: agents that hold the landmarks they observe, and agree on the ones they share.

The paper's problem with variables that are not agents (DESIGN.md §10):

* **variables** — ``L`` static points (landmarks, ``d = 2``), ids ``0..L-1``;
* **agents** — ``n`` robots whose sensor pose at each sighting is known (motion capture);
* **measurements** — unary factors: agent i's sighting of landmark v from a known pose
  (:mod:`~dmsmd_ros.core.likelihoods.pose_range_bearing`), any number per step, grouped into
  time windows of ``window`` seconds (:mod:`.observations`);
* **communication** — an undirected graph of the agents (complete or ring, :func:`agent_graph`),
  pooling weights Metropolis–Hastings on it;
* **held variables** ``X_i`` — a holding rule (:data:`HOLDINGS`, below), then *relays*: where the
  robots that hold a landmark by the rule are split into groups that no path of holders joins, the
  robots on shortest paths of the graph between the groups hold it too (:func:`connect_holders`), so
  that the holders of every landmark induce a connected subgraph (the paper's marginal-consensus
  assumption, :func:`~dmsmd_ros.core.scenario.check_marginal_consensus`, checked for every step's
  sets).  A relay sights nothing of the landmark; it carries its neighbours' information on it.

Each agent runs the marginal algorithm's own step functions (:mod:`..algorithms.marginal`:
``combine``, then ``adapt``) on an :class:`~..algorithms.base.AgentContext` built here
(:meth:`LandmarkProblem.contexts`): only the variable sets and the measurements differ from a
localization scenario.  A neighbour that shares no landmark with agent i leaves i's pool unchanged
(edge merging replaces nothing), so it is left out of the context and its weight ``A_ij`` added to
``A_ii`` — the same pool, without empty messages.

Holding rules
-------------
``observed`` (the default) — agent i holds, from the start, every landmark it observes at some time
of the run: offline knowledge of which landmarks a robot's route will show it (a map of landmark ids,
not of positions).  ``all`` — every agent holds every landmark.  ``first_sight`` — a landmark enters
``X_i`` at the step of agent i's first sighting of it, with the prior below.

What ``first_sight`` does to the consensus: pooling keeps the network's sum of information on a
landmark (:mod:`..algorithms.marginal`, "Two invariants"), and each entry adds one prior to it (a
weak one: nothing of the data is lost or counted twice).  But the consensus value of each holder is
that sum divided among the *current* holders: when a robot enters, the holders' share falls from
``S / h`` to ``S / (h + 1)`` within a few rounds, and the newcomer's weak belief is pulled up to the
same share.  With the likelihood scale ``c`` the share is ``c / h`` times the centralized
information, so it is honest only while ``h = c``: with consensus on measurements (``c = n``) a
landmark seen by 2 of 5 robots is held 2.5 times too confidently until the others have seen it too.
``observed`` keeps ``h`` fixed for the whole run, and on a dataset where every robot sees every
landmark (MR.CLAM Dataset 6) ``h = n = c`` from the first step: the information is honest throughout,
and a robot has its teammates' estimate of a landmark before its own first sighting.  Both rules end
with the same holders when every robot sees every landmark; ``benchmarks/landmarks.md`` measures
the difference.  On a ring either rule can split a landmark's holders (robots 1 and 3 see it, robot 2
does not yet, or never): relays join them, and under ``first_sight`` a relay enters at the step the
split would appear.

The prior
---------
A landmark's weak prior (``prior.information`` ``lambda0``, :class:`~..scenario.Prior`) is centred where
its first sightings put it: the coordinate-wise median of the points that its first
:data:`INITIAL_SIGHTINGS` sightings imply (:meth:`KnownPoseModel.initial_point`) — a median, so that
one or two gross errors among them (a range wrong by metres) do not place it metres away, where a
redescending loss (Student-t) would then take the correct sightings for the outliers.  Under
``observed`` and ``all`` these are the first sightings of the landmark by any robot (offline
knowledge, as the landmark ids are); under ``first_sight`` the entering robot's own, and the landmark
enters at the step of its :data:`INITIAL_SIGHTINGS`-th sighting (its last, if it has fewer): a robot
waits for a few sightings before it adds a landmark, as a SLAM front end does.  The GVI expectations
of the first update are taken over this prior, so it must not be metres wide around a landmark a few
metres away: its information is ``max(lambda0, 1 / s^2)`` with
``s = min(INITIAL_SPREAD * max(sigma_range, r sigma_bearing), MAX_SPREAD_RANGE * r)`` (``r`` the median
range of those sightings): the spread of one sighting inflated three times, and never so wide that
the cubature points come near the sensor, where a bearing's information grows like ``1 / rho^2``.
Those sightings are used once more, with at most a ninth of one sighting's information (as the
multilateration prior does, :mod:`..initialization`).

Two GVI iterations
------------------
A landmark's first sightings are far more informative than its prior (a bearing at 0.6 m pins the
landmark to 6 mm across the ray, the prior is 15 cm wide), and one explicit GVI step takes its
expectations over the prior: where the measurement function bends over the prior's width it lands
far from the posterior, with an information that later sightings take hundreds of steps to outweigh
(on simulated teams with sightings from 0.3 m, 2–7 times the MAP's error).  The default options
(:data:`LANDMARK_GVI`) therefore iterate the update twice (the expectations taken again under the
first iterate: posterior linearization, the iterated EKF's remedy); on MR.CLAM, whose first sightings
are 2.7 m away or more, one iteration is as good (``benchmarks/landmarks.md``).
"""

from __future__ import annotations

from collections.abc import Sequence
from dataclasses import dataclass, field, replace
from functools import cached_property

import networkx as nx
import numpy as np
import scipy.sparse as sp

from .. import graphs, likelihoods, limits
from ..algorithms.base import AgentContext
from ..graphs import Edges, GraphError
from ..gvi import GviOptions
from ..measurements import Measurement
from ..pooling import CONSENSUS_ON_MEASUREMENTS, PoolingOptions
from ..scenario import Prior, ScenarioError, check_marginal_consensus
from ..step_size import StepSize
from ..weights import metropolis_hastings
from .observations import KnownPoseObservations, Windows, windows

HOLDINGS = ("observed", "all", "first_sight")
#: the GVI options of a landmark problem unless given (module docstring, "Two GVI iterations")
LANDMARK_GVI = GviOptions(iterations=2)
GRAPHS = ("complete", "ring")
#: the prior's spread, in single-sighting standard deviations, and the sightings whose median is its
#: centre (module docstring, "The prior")
INITIAL_SPREAD = 3.0
INITIAL_SIGHTINGS = 5
#: ... and at most this fraction of the sightings' median range (module docstring)
MAX_SPREAD_RANGE = 0.25


class LandmarkProblemError(ScenarioError):
    """An invalid landmark problem; the message names the setting at fault."""


def connect_holders(graph: nx.Graph, holders: set[int]) -> set[int]:
    """``holders`` and the relays that make them a connected subgraph of ``graph``: while they form
    several groups, the group of the smallest id is joined to the nearest other group by a shortest
    path (ties: the smaller ids), whose robots are added."""
    held = set(holders)
    if len(held) <= 1:
        return held
    while True:
        groups = sorted((set(c) for c in nx.connected_components(graph.subgraph(held))), key=min)
        if len(groups) == 1:
            return held
        lengths = nx.multi_source_dijkstra_path_length(graph, groups[0])
        target = min((v for g in groups[1:] for v in g), key=lambda v: (lengths[v], v))
        _, path = nx.multi_source_dijkstra(graph, groups[0], target)
        held |= set(path)


def agent_graph(kind: str, n: int) -> Edges:
    """The communication graph of ``n`` agents: ``complete`` (one room) or ``ring``."""
    if kind not in GRAPHS:
        raise LandmarkProblemError(f"graph must be one of {', '.join(GRAPHS)}, got {kind!r}")
    try:
        edges, _ = graphs.build(kind, n)
    except GraphError as exc:
        raise LandmarkProblemError(f"graph: {exc}") from None
    return graphs.normalize_edges(n, edges)


@dataclass(frozen=True, eq=False)
class LandmarkProblem:
    observations: KnownPoseObservations
    edges: Edges
    noise_cov: np.ndarray  # (m, m) of every sighting
    model: str = "pose_range_bearing"
    window: float = 1.0
    holding: str = "observed"
    prior: Prior = field(default_factory=Prior)
    step_size: StepSize = field(default_factory=StepSize)
    gvi: GviOptions = LANDMARK_GVI
    pooling: PoolingOptions = CONSENSUS_ON_MEASUREMENTS
    name: str = "landmarks"
    #: the first window's start (None: the first sighting)
    start: float | None = None

    def __post_init__(self) -> None:
        set_ = object.__setattr__
        obs = self.observations
        if not isinstance(obs, KnownPoseObservations):
            raise LandmarkProblemError("observations must be KnownPoseObservations")
        n = obs.n_agents
        if n < 2:
            raise LandmarkProblemError(f"a landmark problem needs at least 2 agents, got {n}")
        try:
            edges = graphs.normalize_edges(n, self.edges)
        except GraphError as exc:
            raise LandmarkProblemError(f"edges: {exc}") from None
        if not graphs.is_connected(n, edges):
            raise LandmarkProblemError("edges: the communication graph of the agents is disconnected")
        set_(self, "edges", edges)
        if self.holding not in HOLDINGS:
            raise LandmarkProblemError(f"holding must be one of {', '.join(HOLDINGS)}, got {self.holding!r}")
        try:
            model = likelihoods.KNOWN_POSE_MODELS[self.model]
        except KeyError:
            raise LandmarkProblemError(f"model must be one of {', '.join(likelihoods.KNOWN_POSE_MODELS)}, "
                                       f"got {self.model!r}") from None
        m = model.z_dim(2)
        cov = np.asarray(self.noise_cov, dtype=float)
        if cov.shape != (m, m):
            raise LandmarkProblemError(f"noise: the {self.model} model needs a {m}x{m} covariance, got {cov.shape}")
        problem = limits.covariance_problem(cov)
        if problem is not None:
            raise LandmarkProblemError(f"noise: {problem}")
        set_(self, "noise_cov", cov)
        if obs.z.shape[1] != m:
            raise LandmarkProblemError(f"observations: {obs.z.shape[1]} components per sighting, the model has {m}")
        bad = np.flatnonzero(~model.z_valid(obs.z))
        if bad.size:
            raise LandmarkProblemError(f"observations: sighting {int(bad[0])}: {model.z_problem(obs.z[bad[0]])}")
        unseen = sorted(set(range(obs.n_variables)) - set(obs.variables.tolist()))
        if unseen:
            raise LandmarkProblemError(f"landmarks {unseen[:8]} are never sighted: leave them out of the problem")
        for cls, value, what in ((Prior, self.prior, "prior"), (StepSize, self.step_size, "step_size"),
                                 (GviOptions, self.gvi, "gvi"), (PoolingOptions, self.pooling, "estimation")):
            if not isinstance(value, cls):
                raise LandmarkProblemError(f"{what} must be a {cls.__name__}")
        set_(self, "_windows", windows(obs, self.window, self.start))
        for t, sets in self.holding_changes:
            try:
                check_marginal_consensus(n, edges, sets)
            except ScenarioError as exc:
                raise LandmarkProblemError(f"holding {self.holding}, step {t}: {exc}") from None

    # ---- structure --------------------------------------------------------------------------
    @property
    def n(self) -> int:
        return self.observations.n_agents

    @property
    def n_landmarks(self) -> int:
        return self.observations.n_variables

    @property
    def d(self) -> int:
        return 2

    @property
    def steps(self) -> int:
        return self.windows.steps

    @property
    def windows(self) -> Windows:
        return self.__dict__["_windows"]

    @cached_property
    def measurement_model(self) -> likelihoods.KnownPoseModel:
        return likelihoods.KNOWN_POSE_MODELS[self.model]

    @cached_property
    def weights(self) -> sp.csr_matrix:
        return sp.csr_matrix(metropolis_hastings(self.n, self.edges))

    @cached_property
    def neighbors(self) -> tuple[tuple[int, ...], ...]:
        return tuple(tuple(x) for x in graphs.neighbors(self.n, self.edges))

    @cached_property
    def entry_steps(self) -> np.ndarray:
        """``(n, L)``: the step from which agent i holds landmark v (-1: never)."""
        first = self.observations.first_sightings
        if self.holding == "all":
            return np.zeros_like(first)
        seen = first >= 0
        if self.holding == "observed":
            return np.where(seen, 0, -1)
        own = self.observations.sightings(INITIAL_SIGHTINGS, per_agent=True)
        last = own.max(axis=-1)  # the INITIAL_SIGHTINGS-th sighting, or the last one
        return np.where(seen, self.windows.step_of_measurement[np.maximum(last, 0)], -1)

    def variables_at(self, t: int) -> tuple[tuple[int, ...], ...]:
        """``X_i`` during step ``t`` (after the entries of step t), relays included."""
        changes = self.holding_changes
        k = int(np.searchsorted([c for c, _ in changes], t, side="right")) - 1
        return changes[max(k, 0)][1]

    @cached_property
    def holding_changes(self) -> tuple[tuple[int, tuple[tuple[int, ...], ...]], ...]:
        """``(step, sets)`` at the first step and at every step where a variable set grows.  Each step's
        holders of a landmark are the previous step's, those the rule adds, and the relays that join
        them (:func:`connect_holders`): a set never shrinks, so a relay stays a relay."""
        e = self.entry_steps
        graph = nx.Graph(list(self.edges))
        graph.add_nodes_from(range(self.n))
        holders: list[set[int]] = [set() for _ in range(self.n_landmarks)]
        out = []
        for t in sorted({0, *e[e > 0].tolist()}):
            for v in range(self.n_landmarks):
                holders[v] = connect_holders(graph, holders[v] | set(np.flatnonzero((e[:, v] >= 0) & (e[:, v] <= t))))
            sets = tuple(tuple(v for v in range(self.n_landmarks) if i in holders[v]) for i in range(self.n))
            if not out or sets != out[-1][1]:
                out.append((t, sets))
        return tuple(out)

    @cached_property
    def relays(self) -> np.ndarray:
        """``(n, L)``: agent i holds landmark v at the end without ever sighting it by the rule (a relay)."""
        out = np.zeros((self.n, self.n_landmarks), dtype=bool)
        for i, x in enumerate(self.variables):
            out[i, list(x)] = self.entry_steps[i, list(x)] < 0
        return out

    @cached_property
    def variables(self) -> tuple[tuple[int, ...], ...]:
        """``X_i`` at the end of the run."""
        return self.variables_at(self.steps - 1)

    # ---- the prior -----------------------------------------------------------------------------
    def _spread_prior(self, idx: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
        """Points ``(k, d)`` and information ``(k,)`` of the prior from the sightings ``idx`` ``(k, K)``
        (-1: none), module docstring."""
        obs = self.observations
        valid = idx >= 0
        safe = np.maximum(idx, 0)
        implied = self.measurement_model.initial_point(obs.poses[safe], obs.z[safe])  # (k, K, d)
        implied = np.where(valid[..., None], implied, np.nan)
        points = np.nanmedian(implied, axis=1)
        ranges = np.nanmedian(np.where(valid, obs.z[safe, 0], np.nan), axis=1)
        sigma = np.sqrt(np.diag(self.noise_cov))
        spread = np.minimum(INITIAL_SPREAD * np.maximum(sigma[0], ranges * sigma[1]), MAX_SPREAD_RANGE * ranges)
        return points, np.maximum(self.prior.information, 1.0 / spread**2)

    @cached_property
    def initial_points(self) -> tuple[np.ndarray, np.ndarray]:
        """Each landmark's prior point ``(L, d)`` and information ``(L,)`` from its first sightings by anyone."""
        return self._spread_prior(self.observations.sightings(INITIAL_SIGHTINGS, per_agent=False))

    def agent_prior(self, agent: int) -> Prior:
        """Agent ``agent``'s prior (module docstring): its own first sightings under ``first_sight`` (for the
        landmarks it sights; a relay's from anyone's)."""
        points, info = self.initial_points
        if self.holding == "first_sight":
            own_idx = self.observations.sightings(INITIAL_SIGHTINGS, per_agent=True)[agent]
            own = own_idx[:, 0] >= 0
            if np.any(own):
                p, i = self._spread_prior(own_idx[own])
                points, info = points.copy(), info.copy()
                points[own], info[own] = p, i
        return replace(self.prior, points=points, point_information=info)

    # ---- what each agent knows ---------------------------------------------------------------
    def contexts(self, variables: Sequence[Sequence[int]] | None = None,
                 options: dict | None = None) -> list[AgentContext | None]:
        """Every agent's context for the variable sets ``variables`` (default: :attr:`variables`);
        None for an agent that holds nothing yet (module docstring: neighbours sharing nothing are
        left out, their weight kept by the agent)."""
        xs = [tuple(sorted(set(x))) for x in (self.variables if variables is None else variables)]
        holders = np.bincount([v for x in xs for v in x], minlength=self.n_landmarks)
        w = self.weights
        out: list[AgentContext | None] = []
        for i in range(self.n):
            if not xs[i]:
                out.append(None)
                continue
            shared = {j: tuple(sorted(set(xs[i]) & set(xs[j]))) for j in self.neighbors[i]}
            nb = tuple(j for j in self.neighbors[i] if shared[j])
            weights = {j: float(w[i, j]) for j in nb}
            weights[i] = float(w[i, i]) + sum(float(w[i, j]) for j in self.neighbors[i] if not shared[j])
            out.append(AgentContext(
                agent_id=i, n_agents=self.n, d=self.d, neighbors=nb, weights=weights, variables=xs[i],
                shared={j: shared[j] for j in nb}, anchors={}, prior=self.agent_prior(i),
                step_size=self.step_size, options=dict(options or {}), gvi=self.gvi, pooling=self.pooling,
                holders={v: int(holders[v]) for v in xs[i]}, prior_kind="point"))
        return out

    def measurements(self, t: int, agent: int | None = None,
                     held: Sequence[int] | None = None) -> list[Measurement]:
        """The sightings of step ``t`` (of one agent, or of all; of the landmarks ``held``, or of all) as
        :class:`Measurement`\\ s with their poses."""
        obs = self.observations
        sl = self.windows.of(t)
        ks = np.arange(sl.start, sl.stop)
        if agent is not None:
            ks = ks[obs.agents[ks] == agent]
        if held is not None:
            ks = ks[np.isin(obs.variables[ks], np.asarray(held, dtype=np.int64))]
        cov = self.noise_cov
        return [Measurement(int(obs.agents[k]), int(obs.variables[k]), t, obs.z[k], cov, self.model, obs.poses[k])
                for k in ks.tolist()]

    def with_options(self, **changes) -> LandmarkProblem:
        """The same problem with other settings (validated again)."""
        kw = {f: getattr(self, f) for f in ("observations", "edges", "noise_cov", "model", "window", "holding",
                                            "prior", "step_size", "gvi", "pooling", "name", "start")}
        kw.update(changes)
        return LandmarkProblem(**kw)


def noise_covariance(sigma_range: float, sigma_bearing: float) -> np.ndarray:
    """``diag(sigma_range^2, sigma_bearing^2)``."""
    return np.diag([float(sigma_range) ** 2, float(sigma_bearing) ** 2])
