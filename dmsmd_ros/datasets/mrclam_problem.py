"""The landmark problem of an MR.CLAM dataset directory, with the options every consumer shares.

The batch benchmark (``bench landmarks``), the player and every robot's node build the same
:class:`~dmsmd_ros.core.landmarks.problem.LandmarkProblem` from the same files and options
(:func:`landmark_problem`): the windows, the holders of each landmark and each robot's prior are then
the same in every process, and a robot's node needs nothing from the others but their marginals and
its own sightings.
"""

from __future__ import annotations

from dataclasses import dataclass, replace
from pathlib import Path

import numpy as np

from ..core.landmarks.problem import LANDMARK_GVI, LandmarkProblem, agent_graph, noise_covariance
from ..core.robust import Loss, LossError
from . import mrclam

#: the noise measured with the Vicon poses on Dataset 6 (the robust sigma of the residuals; docs/mrclam.md)
SIGMA_RANGE, SIGMA_BEARING = 0.13, 0.008
#: the likelihoods by name (``gaussian``, ``huber``, ``student_t``: core/robust.py's defaults)
LOSS_KINDS = ("gaussian", "huber", "student_t")


@dataclass(frozen=True, eq=False)
class LandmarkSetup:
    """A dataset read and its landmark problem: ``truth`` ``(L, 2)`` the Vicon landmark positions."""

    log: mrclam.Log
    extraction: mrclam.Extraction
    problem: LandmarkProblem

    @property
    def truth(self) -> np.ndarray:
        return self.log.landmark_positions


def loss_of(kind: str) -> Loss:
    """The loss named ``kind`` with its default parameter (a ValueError naming the choices otherwise)."""
    if kind not in LOSS_KINDS:
        raise ValueError(f"loss must be one of {', '.join(LOSS_KINDS)}, got {kind!r}")
    try:
        return Loss() if kind == "gaussian" else Loss(kind)
    except LossError as exc:  # pragma: no cover - the defaults are valid
        raise ValueError(str(exc)) from None


def landmark_problem(directory: str | Path, *, window: float = 1.0, graph: str = "complete",
                     holding: str = "observed", loss: str = "gaussian", skip_unknown_barcodes: bool = True,
                     name: str = "mrclam") -> LandmarkSetup:
    """Read ``directory`` (:func:`dmsmd_ros.datasets.mrclam.load`; a bad file raises its
    :class:`~.errors.DataFileError`) and build its landmark problem: the robots on ``graph``
    (complete or ring), windows of ``window`` seconds, the holding rule, the measured noise, two GVI
    iterations with ``loss`` (the benchmark's settings)."""
    log, ext = mrclam.load(directory, unknown_barcodes="skip" if skip_unknown_barcodes else "error")
    obs = ext.observations
    problem = LandmarkProblem(obs, agent_graph(graph, obs.n_agents), noise_covariance(SIGMA_RANGE, SIGMA_BEARING),
                              window=window, holding=holding, gvi=replace(LANDMARK_GVI, loss=loss_of(loss)),
                              name=name)
    return LandmarkSetup(log, ext, problem)


__all__ = ["LOSS_KINDS", "SIGMA_BEARING", "SIGMA_RANGE", "LandmarkSetup", "landmark_problem", "loss_of"]
