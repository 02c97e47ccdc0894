"""The localization nodes' configuration: the agent's parameters and their checks, the scenario a
``scenario`` parameter names (agent and world), the pooling options the parameters override, the priors
the nodes can start from, and the ``agent`` executable's ``--help`` and node name.
"""

from __future__ import annotations

from typing import Any

from ...core.algorithms import ALGORITHMS
from ...core.algorithms.base import check_supported
from ...core.limits import READING_WINDOW
from ...core.pooling import MAX_ROUNDS, PoolingOptionsError
from ...core.pooling import from_mapping as pooling_from_mapping
from ...core.readings import DEFAULT_PEER_FRAME
from ...core.scenario import Scenario, ScenarioError, load_scenario
from ..conventions.params import BOOL, DBL, INT, STR, ConfigurationError, ParameterTable
from ..conventions.params import describe as _desc
from ..conventions.scenario_files import ScenarioNotFound, resolve
from ..interfaces import qos, topics
from ..network.modes import MODES

#: the values of the agent's parameter input (and the world's output): where the measurements travel
INPUT_SOURCES = ("world", "sensors")

#: name -> (default, descriptor); declared up front by every agent node
AGENT_PARAMETERS: ParameterTable = {
    "agent_id": (-1, _desc("this agent's id, 0..n-1; the node is named agent_<agent_id>", INT, required=True)),
    "scenario": ("", _desc("scenario: the name of an installed one (ring8) or a YAML file; every agent and the "
                           "world need the same", STR, required=True)),
    "algorithm": ("marginal", _desc("marginal | full | gabp | gabp_online | cbp", STR)),
    "mode": ("sync", _desc("sync (rounds keyed by step) | async (timer at rate)", STR)),
    "rate": (20.0, _desc("async: steps per second; sync: watchdog rate", DBL, float_range=(0.01, 10000.0))),
    "steps": (0, _desc("stop after this many steps (0: run until shut down)", INT, int_range=(0, 2**31 - 1))),
    "step_size": ("", _desc("override the scenario's step size: 'constant:A' or 'robbins_monro:A,T0,KAPPA'", STR)),
    "timeout": (2.0, _desc("sync: seconds to wait for a neighbour's message before proceeding without it",
                           DBL, float_range=(0.0, 3600.0))),
    "silence_after": (3, _desc("sync: consecutive timeouts after which a neighbour is not waited for",
                               INT, int_range=(1, 1000000))),
    "max_age": (2.0, _desc("async: neighbour messages older than this many seconds are not pooled",
                           DBL, float_range=(0.0, 3600.0))),
    "reuse_messages": (False, _desc("async: pool a neighbour's latest message again when no newer one came "
                                    "(else each message is pooled once)", BOOL)),
    "max_future": (1000, _desc("sync: marginals this many steps ahead or more are not pooled (only the latest "
                               "of each neighbour is kept, as evidence for a catch-up); measurements that "
                               "far ahead are rejected", INT,
                               int_range=(2, 2**31 - 1))),
    "qos_depth": (200, _desc("history depth of marginal and measurement subscriptions", INT,
                             int_range=(1, 100000))),
    "qos_reliability": ("reliable", _desc("reliable | best_effort (marginals)", STR)),
    "status_every": (10, _desc("publish the status every this many steps (and when waiting)", INT,
                               int_range=(1, 1000000))),
    "estimate_every": (1, _desc("publish the estimate every this many steps", INT, int_range=(1, 1000000))),
    "damping": (0.0, _desc("gabp: message damping in [0, 1)", DBL, float_range=(0.0, 0.999))),
    "cbp_alpha": (0.8, _desc("cbp: alpha in (0, 1]", DBL, float_range=(0.001, 1.0))),
    "start_timeout": (10.0, _desc("seconds to wait for neighbours' subscriptions before the first messages",
                                  DBL, float_range=(0.0, 3600.0))),
    "resend_start_after": (1.0, _desc("the start's exchange before step 0 (prior.mean multilateration): send the "
                                      "tables held again after this many seconds while some are missing", DBL,
                                      float_range=(0.01, 3600.0))),
    "exit_when_done": (True, _desc("leave the executable after `steps` steps", BOOL)),
    "drop_probability": (0.0, _desc("fault injection: drop this fraction of received marginals", DBL,
                                    float_range=(0.0, 1.0))),
    "max_delay": (0.0, _desc("fault injection: delay received marginals by up to this many seconds", DBL,
                             float_range=(0.0, 60.0))),
    "fault_seed": (0, _desc("seed of the fault injection", INT, int_range=(0, 2**31 - 1))),
    # where the measurements come from (docs/sensors.md)
    "input": ("world", _desc("world (the world node's step-keyed measurements) | sensors (standard messages of "
                             "drivers on agent_<i>/range, /bearing, /relative, /relative_covariance, stepped on the "
                             "agent's clock: docs/sensors.md)", STR)),
    "window": (0.1, _desc("sensors: seconds per window of the agent's clock; a step applies the readings stamped in "
                          "the windows closed since the step before", DBL, float_range=READING_WINDOW)),
    "latency": (0.05, _desc("sensors: a window closes this many seconds after its end (readings in transit)", DBL,
                            float_range=(0.0, 60.0))),
    "max_reading_age": (10.0, _desc("sensors: readings stamped more than this many seconds before the agent's "
                                    "clock are rejected (stamp_stale)", DBL, float_range=(0.0, 86400.0))),
    "max_clock_skew": (0.5, _desc("sensors: readings stamped more than this many seconds after the agent's clock "
                                  "are rejected (stamp_future)", DBL, float_range=(0.0, 3600.0))),
    "range_sigma": (0.0, _desc("sensors: standard deviation of a range reading in m; 0: the message's variance "
                               "when it gives one, else the scenario's sigma", DBL, float_range=(0.0, 1000.0))),
    "bearing_sigma": (0.0, _desc("sensors: standard deviation of a bearing reading in rad; 0: the scenario's", DBL,
                                 float_range=(0.0, 1000.0))),
    "sensor_reliability": ("reliable", _desc("sensors: reliable | best_effort, the QoS of the input subscriptions "
                                             "(best_effort matches the sensor-data QoS of many drivers too)", STR)),
    "peer_frame": (DEFAULT_PEER_FRAME, _desc("sensors: the header.frame_id that names neighbour {id} (its agent "
                                             "id); any other frame is rejected (not_neighbor)", STR)),
    # the options of the pooling algorithms full and marginal (core/pooling.py); empty / 0: the scenario's
    "estimate": ("", _desc("full, marginal: pooled (after pooling) | updated (after the likelihood, the paper); "
                           "empty: the scenario's estimation block", STR)),
    "likelihood_scale": ("", _desc("full, marginal: likelihoods count c times: 1 (the paper), n or a number; "
                                   "empty: the scenario's", STR, dynamic=True)),
    "rounds": (0, _desc("full, marginal: pooling rounds (messages to each neighbour) per step; 0: the scenario's",
                        INT, int_range=(0, MAX_ROUNDS))),
    "split_prior": ("", _desc("full, marginal: true | false, share each prior among its holders (consensus on "
                              "measurements); empty: the scenario's", STR, dynamic=True)),
    "momentum": ("", _desc("full, marginal: heavy-ball pooling, 0 | a momentum in [0, 0.99] | auto; empty: the "
                           "scenario's", STR, dynamic=True)),
    "covariance": ("", _desc("full, marginal: belief | causal (never below the causal reference's); empty: the "
                             "scenario's", STR)),
}


def with_pooling_parameters(p: dict[str, Any], scenario: Scenario) -> Scenario:
    """The scenario with the pooling options the parameters override (empty / 0: the scenario's)."""
    changes = {k: p[k] for k in ("estimate", "likelihood_scale", "split_prior", "momentum", "covariance")
               if p[k] != ""}
    if p["rounds"]:
        changes["rounds"] = int(p["rounds"])
    if isinstance(changes.get("likelihood_scale"), bool):  # YAML 1.1, which ROS parameters use, reads n as false
        raise ConfigurationError("parameter likelihood_scale must be 1, n or a positive number; a bare n reads as "
                                 "the boolean false in ROS parameters: quote it, -p \"likelihood_scale:='n'\"")
    if not changes:
        return scenario
    try:
        pooling = pooling_from_mapping(changes, "", scenario.pooling)
    except PoolingOptionsError as exc:
        raise ConfigurationError(f"parameter {exc}") from None
    return scenario.with_options(pooling=pooling)


def check_prior_resolvable(scenario: Scenario, mode: str = "sync", input_source: str = "world") -> None:
    """The start computed from the first measurements (``prior.mean: multilateration``, what ``auto``
    means for ranges and bearings, :mod:`dmsmd_ros.core.initialization`) is an exchange before step 0
    (:mod:`dmsmd_ros.core.start_exchange`) that the agents run in ``sync`` mode on the world's
    measurements; refuse it otherwise, before the run, with what to write instead."""
    prior = scenario.prior
    if prior.points is None and prior.kind(scenario.models) == "multilateration" and (
            mode != "sync" or input_source != "world"):
        how = "'auto' resolves to it for range and bearing measurements" if prior.mean == "auto" else "as given"
        raise ScenarioError(
            f"prior.mean is 'multilateration' ({how}): the start computed from the first measurements, which the "
            f"ROS agents run in sync mode on the world's measurements only (here: mode {mode}, input {input_source}). "
            "Set the scenario's prior.mean to centroid, zero or [x, y] (simulate: --prior-mean centroid)")


def load_scenario_parameter(value: str) -> Scenario:
    """The scenario of parameter ``scenario``: a file, or the name of an installed one."""
    if not value:
        raise ConfigurationError("parameter scenario is required (an installed scenario's name, such as ring8, "
                                 "or a scenario YAML file)")
    try:
        path = resolve(value)
    except ScenarioNotFound as exc:
        raise ConfigurationError(f"parameter scenario: {exc}") from None
    try:
        return load_scenario(path)
    except ScenarioError as exc:
        raise ConfigurationError(f"scenario {str(path)!r}: {exc}") from None


def check_parameters(p: dict[str, Any], scenario: Scenario) -> None:
    """The agent's parameters against the scenario: a :class:`ConfigurationError` naming the first one at fault."""
    i = p["agent_id"]
    if i is None or i < 0:
        raise ConfigurationError("parameter agent_id is required (0..n-1)")
    if i >= scenario.n:
        raise ConfigurationError(f"parameter agent_id {i} is out of range: the scenario has agents 0..{scenario.n - 1}")
    if p["algorithm"] not in ALGORITHMS:
        raise ConfigurationError(f"parameter algorithm {p['algorithm']!r} is unknown; choose {', '.join(ALGORITHMS)}")
    try:
        check_supported(ALGORITHMS[p["algorithm"]], scenario)
    except ValueError as exc:
        raise ConfigurationError(f"parameter algorithm: {exc}") from None
    if p["mode"] not in MODES:
        raise ConfigurationError(f"parameter mode {p['mode']!r} is unknown; choose sync or async")
    if p["input"] not in INPUT_SOURCES:
        raise ConfigurationError(f"parameter input {p['input']!r} is unknown; choose world or sensors")
    for name in ("qos_reliability", "sensor_reliability"):
        if p[name] not in qos.RELIABILITY:
            raise ConfigurationError(f"parameter {name} {p[name]!r}: use reliable or best_effort")


USAGE = [
    "ros2 run dmsmd_ros agent --ros-args -p agent_id:=N -p scenario:=NAME|FILE [-p NAME:=VALUE ...]",
    "ros2 run dmsmd_ros agent --ros-args --params-file FILE [-r __ns:=/NAMESPACE]",
]
ABOUT = """One agent of a dmsmd network (consensus on marginal densities): it exchanges marginals with its
neighbours' agents and takes its measurements from the world node (input world) or from sensor drivers'
standard messages (input sensors: sensor_msgs/Range, geometry_msgs/Vector3Stamped, PointStamped,
PoseWithCovarianceStamped; docs/sensors.md). The node is
<namespace>/agent_<agent_id>, namespace /dmsmd unless remapped (-r __ns:=/x, or a launch file's
namespace); its topics are relative names under it: agent_<i>/to_<j>, agent_<i>/measurements (or the
sensor inputs agent_<i>/range, /bearing, /relative, /relative_covariance), agent_<i>/estimate, agent_<i>/status."""
NOTES = """A parameters file from `ros2 param dump /dmsmd/agent_3`, or a /** file with agent_id in it, names
the node (agent_3) by itself; -p agent_id:=N picks one agent of a file that holds several. Integers are
accepted for double parameters (-p rate:=5).

Without ros2cli (ROS 2 from PyPI) the executable is install/dmsmd_ros/lib/dmsmd_ros/agent. Exit status:
0 when done (steps reached, with exit_when_done) or stopped by SIGINT or SIGTERM, 2 on bad
parameters. It ends with one log line: steps, messages, rejections, timeouts."""
EXAMPLES = [
    "ros2 run dmsmd_ros agent --ros-args -p agent_id:=3 -p scenario:=ring8 -p steps:=200",
    "ros2 run dmsmd_ros agent --ros-args -p agent_id:=3 -p scenario:=uwb_team -p input:=sensors -p range_sigma:=0.1 "
    "-p peer_frame:='uwb_{id}' -r agent_3/range:=/robot_3/uwb/range     # docs/sensors.md",
    "ros2 param dump /dmsmd/agent_3 > a3.yaml && ros2 run dmsmd_ros agent --ros-args --params-file a3.yaml",
]


def help_text() -> str:
    from ..conventions.params import help_text as render

    return render(usage=USAGE, about=ABOUT, table=AGENT_PARAMETERS, notes=NOTES, examples=EXAMPLES)


def node_name_from_args(argv: list[str]) -> str:
    """The node's name, ``agent_<agent_id>``, from the ROS arguments (:mod:`..conventions.rosargs`)."""
    from ..conventions.rosargs import AmbiguousAgent, agent_node_name

    try:
        return agent_node_name(argv, topics.DEFAULT_NAMESPACE)
    except AmbiguousAgent as exc:
        raise ConfigurationError(str(exc)) from None
