"""Finding a scenario: a YAML file, or the name of one the package installs (``scenario:=ring8``).

The installed copies are in ``$(ros2 pkg prefix --share dmsmd_ros)/scenarios/`` (from a source
tree without an install, in ``scenarios/`` of the tree).  A path that exists is always that file.
The mapping example's scenarios (``dmsmd_mapping:`` files, for ``python -m dmsmd_ros.batch --mapping``,
``simulate --mapping``, ``mapper`` and ``mapping_world``) are installed beside them but are not scenarios
of the estimation network: they are not listed, and naming one where an estimation scenario is needed
(``agent``, ``world``, ``simulate --scenario``) is an error that says so.  The ``recorder`` takes either
kind (``mapping=True``).  :func:`load_mapping` reads a mapping scenario file for a node (the mappers, the
mapping world, the player), a recorded log's relative path against a data directory.
"""

from __future__ import annotations

import re
from pathlib import Path
from typing import TYPE_CHECKING

from .params import ConfigurationError

if TYPE_CHECKING:
    from ...mapping.scenario import MappingScenario

_MAPPING_TAG = re.compile(rb"^dmsmd_mapping\s*:", re.MULTILINE)
_HEAD_BYTES = 65536  # where the format tag of a scenario file is looked for


class ScenarioNotFound(ValueError):
    """Neither a file nor the name of an installed scenario (or a scenario of the mapping example)."""


def installed_dirs() -> list[Path]:
    """Where installed scenarios are: the package's share directory, else the source tree's."""
    dirs: list[Path] = []
    try:
        from ament_index_python.packages import get_package_share_directory

        dirs.append(Path(get_package_share_directory("dmsmd_ros")) / "scenarios")
    except Exception:  # not installed, or AMENT_PREFIX_PATH unset: only the source tree
        pass
    source = Path(__file__).resolve().parents[3] / "scenarios"
    if source.is_dir() and source not in dirs:
        dirs.append(source)
    return [d for d in dirs if d.is_dir()]


def is_mapping_scenario(path: Path) -> bool:
    """``path`` is a scenario of the mapping example (its ``dmsmd_mapping:`` format tag)."""
    try:
        with open(path, "rb") as f:
            return bool(_MAPPING_TAG.search(f.read(_HEAD_BYTES)))
    except OSError:
        return False


def installed_names() -> list[str]:
    """The installed scenarios of the estimation network, by name."""
    return sorted({p.stem for d in installed_dirs() for p in d.glob("*.yaml") if not is_mapping_scenario(p)})


def _checked(path: Path, value: str, mapping: bool) -> Path:
    if not mapping and is_mapping_scenario(path):
        raise ScenarioNotFound(f"{value!r} is a scenario of the mapping example (python -m dmsmd_ros.batch "
                               f"--mapping {path}), not of the estimation network")
    return path


def resolve(value: str, *, mapping: bool = False) -> Path:
    """The scenario file ``value`` names: a path that exists, else an installed scenario by name
    (``ring8`` or ``ring8.yaml``); ``mapping``: a scenario of the mapping example is accepted too."""
    path = Path(value).expanduser()
    if path.exists():
        return _checked(path, value, mapping)
    if "/" not in value:
        name = value if value.endswith((".yaml", ".yml")) else value + ".yaml"
        for d in installed_dirs():
            if (d / name).is_file():
                return _checked(d / name, value, mapping)
    names = installed_names()
    where = f"; installed scenarios: {', '.join(names)} (in {installed_dirs()[0]})" if names else ""
    raise ScenarioNotFound(f"file {value!r} does not exist{where}")


def load_mapping(path: str, data_dir: str = "") -> MappingScenario:
    """The mapping scenario of parameter ``scenario`` (a recorded log's relative path against ``data_dir``, when
    given: :func:`dmsmd_ros.mapping.scenario.load_mapping_scenario`), or a ConfigurationError of one line."""
    if not path:
        raise ConfigurationError("parameter scenario is required (a mapping scenario YAML file)")
    if not Path(path).exists():
        raise ConfigurationError(f"parameter scenario: file {path!r} does not exist")
    if data_dir and not Path(data_dir).expanduser().is_dir():
        raise ConfigurationError(f"parameter data_dir: {data_dir!r} is not a directory")
    from ...core.scenario import ScenarioError
    from ...mapping.scenario import load_mapping_scenario

    try:
        return load_mapping_scenario(path, data_dir or None)
    except ScenarioError as exc:
        raise ConfigurationError(f"scenario {path!r}: {exc}") from None
