"""Finding a scenario: a YAML file, or the name of one the package installs (``scenario:=ring8``).

The installed copies are in ``$(ros2 pkg prefix --share dmsmd_ros)/scenarios/`` (from a source
tree without an install, in ``scenarios/`` of the tree).  A path that exists is always that file.
"""

from __future__ import annotations

from pathlib import Path


class ScenarioNotFound(ValueError):
    """Neither a file nor the name of an installed scenario."""


def installed_dirs() -> list[Path]:
    """Where installed scenarios are: the package's share directory, else the source tree's."""
    dirs: list[Path] = []
    try:
        from ament_index_python.packages import get_package_share_directory

        dirs.append(Path(get_package_share_directory("dmsmd_ros")) / "scenarios")
    except Exception:  # not installed, or AMENT_PREFIX_PATH unset: only the source tree
        pass
    source = Path(__file__).resolve().parents[2] / "scenarios"
    if source.is_dir() and source not in dirs:
        dirs.append(source)
    return [d for d in dirs if d.is_dir()]


def installed_names() -> list[str]:
    return sorted({p.stem for d in installed_dirs() for p in d.glob("*.yaml")})


def resolve(value: str) -> Path:
    """The scenario file ``value`` names: a path that exists, else an installed scenario by name
    (``ring8`` or ``ring8.yaml``)."""
    path = Path(value).expanduser()
    if path.exists():
        return path
    if "/" not in value:
        name = value if value.endswith((".yaml", ".yml")) else value + ".yaml"
        for d in installed_dirs():
            if (d / name).is_file():
                return d / name
    names = installed_names()
    where = f"; installed scenarios: {', '.join(names)} (in {installed_dirs()[0]})" if names else ""
    raise ScenarioNotFound(f"file {value!r} does not exist{where}")
