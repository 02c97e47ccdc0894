"""Step-size schedules alpha_t of the SMD updates (paper eq. (cSMD), Assumption "summable").

``constant``: ``alpha_t = a`` (``a = 1`` is plain Bayes, the default).
``robbins_monro``: ``alpha_t = a / (t + t0)^kappa`` with ``kappa`` in (0.5, 1].
``ramp``: ``alpha_t = a min(1, (t + 1) / t0)`` — a tempered start for the nonlinear models:
the first likelihoods count a fraction, rising to ``a`` after ``t0`` steps.
"""

from __future__ import annotations

from dataclasses import dataclass

from .limits import MAX_STEP_SIZE

KINDS = ("constant", "robbins_monro", "ramp")


@dataclass(frozen=True)
class StepSize:
    kind: str = "constant"
    a: float = 1.0
    t0: float = 1.0
    kappa: float = 1.0

    def __post_init__(self) -> None:
        if self.kind not in KINDS:
            raise ValueError(f"step_size.kind must be one of {', '.join(KINDS)}, got {self.kind!r}")
        if not 0 < self.a <= MAX_STEP_SIZE:
            raise ValueError(f"step_size.a must lie in (0, {MAX_STEP_SIZE:g}], got {self.a}")
        if self.kind == "robbins_monro":
            if not 0.5 < self.kappa <= 1.0:
                raise ValueError(f"step_size.kappa must lie in (0.5, 1], got {self.kappa}")
        if self.kind in ("robbins_monro", "ramp") and not 0 < self.t0 < 1e12:
            raise ValueError(f"step_size.t0 must lie in (0, 1e12), got {self.t0}")
        if self.kind == "ramp" and self.t0 < 1:
            raise ValueError(f"step_size.t0 of a ramp is its length in steps (at least 1), got {self.t0}")

    def alpha(self, t: int) -> float:
        """Step size used by the update from step ``t`` to ``t + 1``."""
        if self.kind == "constant":
            return self.a
        if self.kind == "ramp":
            return self.a * min(1.0, (t + 1) / self.t0)
        return self.a / (t + self.t0) ** self.kappa

    @property
    def max_alpha(self) -> float:
        """The largest step size of the schedule (its first, for Robbins-Monro)."""
        return self.a / self.t0**self.kappa if self.kind == "robbins_monro" else self.a

    def to_dict(self) -> dict[str, object]:
        if self.kind == "constant":
            return {"kind": "constant", "a": self.a}
        if self.kind == "ramp":
            return {"kind": "ramp", "a": self.a, "t0": self.t0}
        return {"kind": self.kind, "a": self.a, "t0": self.t0, "kappa": self.kappa}
