"""Likelihood models, one module per model (docs/design.md §7-§9).

Each module owns its measurement function, its log-likelihood with gradient and
Hessian, its seeded generator and its wire rows; the algorithms and the nodes ask a
model, never ``if model == ...``.  Localization models measure agent i's view of a
neighbour j (:class:`~.base.PairModel`): ``relative`` (linear, closed form),
``range``, ``bearing`` and ``range_bearing`` (Gaussian variational updates,
:mod:`dmsmd_ros.core.gvi`).  The mapping example's Bernoulli–sigmoid likelihood is
:mod:`.bernoulli_sigmoid`.
"""

from __future__ import annotations

from .base import ModelError, PairModel, wrap_angle
from .bearings import MODEL as BEARING
from .range_bearing import MODEL as RANGE_BEARING
from .ranges import MODEL as RANGE
from .relative import MODEL as RELATIVE

#: name -> model
MODELS: dict[str, PairModel] = {m.name: m for m in (RELATIVE, RANGE, BEARING, RANGE_BEARING)}
#: wire code -> model
BY_CODE: dict[int, PairModel] = {m.code: m for m in MODELS.values()}


def get(name: str) -> PairModel:
    try:
        return MODELS[name]
    except KeyError:
        raise ModelError(f"unknown measurement model {name!r}; choose one of {', '.join(MODELS)}") from None


__all__ = ["BY_CODE", "MODELS", "ModelError", "PairModel", "get", "wrap_angle"]
