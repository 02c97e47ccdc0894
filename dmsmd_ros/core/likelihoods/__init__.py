"""Likelihood models, one module per model (DESIGN.md §7-§9).

Each module owns its measurement function, its log-likelihood with gradient and
Hessian, its seeded generator and its wire rows; the algorithms and the nodes ask a
model, never ``if model == ...``.  Localization models measure agent i's view of a
neighbour j (:class:`~.base.PairModel`): ``relative`` (linear, closed form),
``range``, ``bearing`` and ``range_bearing`` (Gaussian variational updates,
:mod:`dmsmd_ros.core.gvi`).  Known-pose models measure one unknown point from a sensor pose that
is given (:class:`~.base.KnownPoseModel`): ``pose_range_bearing``, a camera's sighting of a
landmark (:mod:`dmsmd_ros.core.landmarks`).  Every nonlinear model takes a robust loss
(:mod:`dmsmd_ros.core.robust`).  The mapping example's Bernoulli–sigmoid likelihood is
:mod:`.bernoulli_sigmoid`.
"""

from __future__ import annotations

from .base import KnownPoseModel, ModelError, PairModel, wrap_angle
from .bearings import MODEL as BEARING
from .pose_range_bearing import MODEL as POSE_RANGE_BEARING
from .range_bearing import MODEL as RANGE_BEARING
from .ranges import MODEL as RANGE
from .relative import MODEL as RELATIVE

#: name -> model
MODELS: dict[str, PairModel] = {m.name: m for m in (RELATIVE, RANGE, BEARING, RANGE_BEARING)}
#: wire code -> model
BY_CODE: dict[int, PairModel] = {m.code: m for m in MODELS.values()}
#: name -> known-pose model (not a model of a scenario's edges)
KNOWN_POSE_MODELS: dict[str, KnownPoseModel] = {m.name: m for m in (POSE_RANGE_BEARING,)}


def get(name: str) -> PairModel:
    try:
        return MODELS[name]
    except KeyError:
        raise ModelError(f"unknown measurement model {name!r}; choose one of {', '.join(MODELS)}") from None


def model(name: str) -> PairModel:
    """An agent-to-agent or a known-pose model by name (what a :class:`Measurement` names)."""
    found = MODELS.get(name) or KNOWN_POSE_MODELS.get(name)
    if found is None:
        raise ModelError(f"unknown measurement model {name!r}; choose one of "
                         f"{', '.join([*MODELS, *KNOWN_POSE_MODELS])}")
    return found


__all__ = ["BY_CODE", "KNOWN_POSE_MODELS", "MODELS", "KnownPoseModel", "ModelError", "PairModel", "get", "model",
           "wrap_angle"]
