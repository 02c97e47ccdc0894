"""The per-agent algorithms, by the names users pass (``--algorithm``, ROS ``algorithm``)."""

from __future__ import annotations

from types import ModuleType

from . import centralized, circular_bp, full_state, gabp, gabp_online, marginal
from .base import AgentContext, Message, StepInputError

#: distributed algorithms: name -> module with init / step / estimate / stored_floats
ALGORITHMS: dict[str, ModuleType] = {
    "marginal": marginal,
    "full": full_state,
    "gabp": gabp,
    "gabp_online": gabp_online,
    "cbp": circular_bp,
}

ALL_NAMES = ("centralized", *ALGORITHMS)


def get(name: str) -> ModuleType:
    try:
        return ALGORITHMS[name]
    except KeyError:
        raise ValueError(f"unknown algorithm {name!r}; choose one of {', '.join(ALL_NAMES)}") from None


__all__ = ["ALGORITHMS", "ALL_NAMES", "AgentContext", "Message", "StepInputError", "centralized", "get"]
