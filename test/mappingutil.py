"""A tiny mapping scenario for the tests (built in code; a few thousand points, seconds at most)."""

from __future__ import annotations

from functools import lru_cache

from dmsmd_ros.mapping import data as mdata
from dmsmd_ros.mapping.data import MappingData
from dmsmd_ros.mapping.scenario import MappingScenario, mapping_scenario_from_dict

TINY = {
    "dmsmd_mapping": 1,
    "name": "tiny",
    "floor": {"kind": "office", "width": 16, "height": 15, "seed": 2, "office_depth": 3.0, "corridor_width": 1.6,
              "door_width": 0.9, "room_width": [3.0, 4.5], "core_room_width": [3.5, 6.0]},
    "robots": {"count": 3, "seed": 0, "overlap": 1.5, "room_margin": 0.6},
    "lidar": {"beams": 36, "fov_deg": 360, "range_min": 0.1, "range_max": 6.0, "range_noise": 0.02,
              "free_per_beam": 1, "free_margin": 0.3},
    "features": {"grid": [16, 12], "gamma1": 1.0, "gamma2": 1.5, "threshold": 1.2, "cutoff": 1.0e-6},
    "data": {"seed": 0, "scan_spacing": 1.0, "verification_fraction": 0.1, "max_training_points": 5000,
             "gap_radius": 1.5},
    "estimation": {"steps": 40, "batch_size": 5, "prior": {"information": 0.1}, "eval_every": 20},
}


def tiny_dict() -> dict:
    import copy

    return copy.deepcopy(TINY)


@lru_cache(maxsize=4)
def tiny_scenario() -> MappingScenario:
    return mapping_scenario_from_dict(tiny_dict())


@lru_cache(maxsize=4)
def tiny_data(seed: int = 0) -> MappingData:
    return mdata.generate(tiny_scenario(), seed)
