"""The Fast DDS profile of the package, loaded by default (docs/failures.md, "Oversized messages").

Every executable and both in-process drivers call :func:`use_default` right before ``rclpy.init``:
unless the user chose a profile of their own (``FASTRTPS_DEFAULT_PROFILES_FILE``, Fast DDS 3's
``FASTDDS_DEFAULT_PROFILES_FILE``, or a ``DEFAULT_FASTRTPS_PROFILES.xml`` / ``DEFAULT_FASTDDS_PROFILES.xml``
in the working directory, which Fast DDS loads by itself), it points ``FASTRTPS_DEFAULT_PROFILES_FILE``
at ``<share>/dmsmd_ros/fastdds/default.xml``; a user's profile is respected and named in one log line.
Another RMW than rmw_fastrtps is left alone.  Fast DDS reads the variable when the process creates its
first participant, so the first call of a process decides.
"""

from __future__ import annotations

import os
from collections.abc import Callable, MutableMapping
from pathlib import Path

#: the package's profile, under ``share/dmsmd_ros/fastdds/`` (setup.py installs it there)
PROFILE_NAME = "default.xml"
#: the variables Fast DDS 2 and 3 read the profile file from
PROFILE_VARIABLES = ("FASTRTPS_DEFAULT_PROFILES_FILE", "FASTDDS_DEFAULT_PROFILES_FILE")
#: the files Fast DDS 2 and 3 load from the working directory when no variable is set
WORKING_DIRECTORY_FILES = ("DEFAULT_FASTRTPS_PROFILES.xml", "DEFAULT_FASTDDS_PROFILES.xml")

#: set next to the variable when the package set it: a child process that inherits both is not told
#: that the package's own profile is "yours"
MARKER = "DMSMD_DDS_PROFILE"

_announced = False


def package_profile(name: str = PROFILE_NAME) -> Path | None:
    """``<share>/dmsmd_ros/fastdds/<name>`` of the installed package (ament index), else the file in
    this source tree; None when neither exists."""
    candidates = []
    try:
        from ament_index_python.packages import PackageNotFoundError, get_package_share_directory

        try:
            candidates.append(Path(get_package_share_directory("dmsmd_ros")) / "fastdds" / name)
        except PackageNotFoundError:
            pass
    except ImportError:
        pass
    candidates.append(Path(__file__).resolve().parents[1] / "fastdds" / name)
    return next((p for p in candidates if p.is_file()), None)


def choose(env: MutableMapping[str, str], cwd: Path) -> tuple[str, str | None]:
    """What :func:`use_default` does in environment ``env`` and working directory ``cwd``: ``("user", file)``
    (the user's own profile), ``("other_rmw", None)``, ``("package", file)`` or ``("missing", None)``."""
    for var in PROFILE_VARIABLES:
        if env.get(var):
            return ("package" if env[var] == env.get(MARKER) else "user"), env[var]
    for name in WORKING_DIRECTORY_FILES:
        if (cwd / name).is_file():
            return "user", str(cwd / name)
    if env.get("RMW_IMPLEMENTATION", "rmw_fastrtps_cpp") not in ("rmw_fastrtps_cpp", "rmw_fastrtps_dynamic_cpp"):
        return "other_rmw", None
    profile = package_profile()
    return ("package", str(profile)) if profile is not None else ("missing", None)


def use_default(log: Callable[[str], None] | None = None) -> str | None:
    """Point Fast DDS at the package's profile unless the user chose one (module doc); the profile
    file in use, or None.  ``log`` (default: the ``dmsmd_ros`` ROS logger) gets one line, once per
    process, when the user's profile is respected or the package's is missing."""
    global _announced
    kind, path = choose(os.environ, Path.cwd())
    if kind == "package":
        os.environ[PROFILE_VARIABLES[0]] = os.environ[MARKER] = str(path)
        return path
    if not _announced and kind in ("user", "missing"):
        _announced = True
        if log is None:
            from rclpy.logging import get_logger

            log = get_logger("dmsmd_ros").info
        if kind == "user":
            log(f"Fast DDS profile: {path} (yours; the package's own, fastdds/{PROFILE_NAME}, is not loaded: "
                "docs/failures.md says what it sets)")
        else:
            log(f"Fast DDS profile: the package's fastdds/{PROFILE_NAME} was not found (is the package built "
                "and installed?); Fast DDS' defaults are used")
    return path
