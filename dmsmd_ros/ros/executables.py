"""The console entry points of the ROS executables (``ros2 run dmsmd_ros <name>``).

Each installs the SIGINT / SIGTERM handling of :mod:`.conventions.stop` first, before numpy, scipy and
rclpy are imported (a second or more on a loaded machine), so that a signal at any moment of
the start-up is a clean stop too, then runs the executable's ``main``: a signal while the modules
load ends the start-up at once, with one line (:func:`.conventions.stop.run_loading`).
"""

from __future__ import annotations

import importlib

from .conventions import stop


def _run(name: str, module: str, args: list[str] | None) -> int:
    return stop.run_loading(name, lambda: importlib.import_module(f"{__package__}.{module}").main, args)


def agent(args: list[str] | None = None) -> int:
    return _run("agent", "localization.agent_node", args)


def world(args: list[str] | None = None) -> int:
    return _run("world", "localization.world_node", args)


def mapper(args: list[str] | None = None) -> int:
    return _run("mapper", "mapping.mapper_node", args)


def mapping_world(args: list[str] | None = None) -> int:
    return _run("mapping_world", "mapping.mapping_world_node", args)


def player(args: list[str] | None = None) -> int:
    return _run("player", "player.player_node", args)


def landmark_agent(args: list[str] | None = None) -> int:
    return _run("landmark_agent", "landmarks.agent_node", args)


def recorder(args: list[str] | None = None) -> int:
    return _run("recorder", "recording.recorder", args)


def simulate(args: list[str] | None = None) -> int:
    return _run("simulate", "simulate", args)
