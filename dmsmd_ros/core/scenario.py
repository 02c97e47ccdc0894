"""Scenarios: graph, weights, variable sets, truth, anchors, noise, prior, step sizes.

The public names of the scenario modules, importable from here: the model and its validation
(:mod:`.scenario_model`, :mod:`.scenario_checks`), generated scenarios (:mod:`.scenario_builders`)
and the YAML schema (:mod:`.scenario_yaml`, docs/formats.md), which the ROS nodes read too.
"""

from __future__ import annotations

from .scenario_builders import make_scenario, measurement_plan
from .scenario_checks import ScenarioError, check_agent_count, check_keys, check_marginal_consensus, integer
from .scenario_model import FORMAT_VERSION, PRIOR_MEANS, Prior, Scenario, default_prior_mean, weight_matrix
from .scenario_yaml import dump_scenario, load_scenario, save_scenario, scenario_from_dict, scenario_from_yaml

__all__ = ["FORMAT_VERSION", "PRIOR_MEANS", "Prior", "Scenario", "ScenarioError", "check_agent_count",
           "check_marginal_consensus", "default_prior_mean", "dump_scenario", "load_scenario", "make_scenario",
           "measurement_plan", "save_scenario", "scenario_from_dict", "scenario_from_yaml", "weight_matrix"]

#: two of the checks, under the names that scenario readers outside core import from here
_check_keys, _int = check_keys, integer
