"""The YAML mapping scenario: schema, validation, and the layout every robot shares.

The public names of the mapping scenario's modules, importable from here: the sections
(:mod:`.scenario_sections`), the scenario and its validation (:mod:`.scenario_model`,
:mod:`.scenario_checks`), the layout every robot shares — floor plan, trajectories, features,
holdings, sharing graph, pooling weights (:mod:`.layout`) — and the YAML schema
(:mod:`.scenario_yaml`, docs/mapping.md).  The data (LiDAR streams, verification sets, gap discs)
are built by :mod:`.data`.
"""

from __future__ import annotations

from .layout import Layout, build_layout, finish_layout, observed_points, recorded_layout
from .scenario_model import MappingScenario
from .scenario_sections import (
    DATA_DIR_ENV,
    FLOOR_KINDS,
    FORMAT_VERSION,
    HOLDS,
    LIKELIHOOD_SCALES,
    ORDERS,
    SOURCE_FORMATS,
    WEIGHT_METHODS,
    DataSpec,
    EstimationSpec,
    FeatureSpec,
    FloorSpec,
    RobotSpec,
    SourceSpec,
)
from .scenario_yaml import (
    dump_mapping_scenario,
    load_mapping_scenario,
    mapping_scenario_from_dict,
    mapping_scenario_from_yaml,
)

__all__ = ["DATA_DIR_ENV", "FLOOR_KINDS", "FORMAT_VERSION", "HOLDS", "LIKELIHOOD_SCALES", "ORDERS", "SOURCE_FORMATS",
           "WEIGHT_METHODS", "DataSpec", "EstimationSpec", "FeatureSpec", "FloorSpec", "Layout", "MappingScenario",
           "RobotSpec", "SourceSpec", "build_layout", "dump_mapping_scenario", "finish_layout", "load_mapping_scenario",
           "mapping_scenario_from_dict", "mapping_scenario_from_yaml", "observed_points", "recorded_layout"]
