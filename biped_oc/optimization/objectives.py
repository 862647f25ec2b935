"""Objectives of the output optimization, evaluated on one candidate (a worker function).

* ``paper``: ``lambda_s``, the largest step-map eigenvalue modulus, with A1-A3 enforced
  (:data:`PENALTY_UNSTABLE` plus ``lambda_s`` when they fail, :data:`PENALTY_INVALID` when
  the candidate is not a valid controller, e.g. a singular decoupling matrix).
* ``robust``: ``max(lambda_s, floor) + w_gain log10(sigma_max(D P_scaled)) +
  w_cond log10(cond_max / COND_REF)_+``, where ``D P_scaled`` is the step-map Jacobian
  with velocities scaled by the step time (a dimensionless transient gain) and
  ``cond_max`` the worst decoupling-matrix conditioning along the orbit; the search then
  ranks its best candidates by their basin measure ``s*`` (walks of the full simulation).
"""

from __future__ import annotations

from dataclasses import asdict, dataclass, field

import numpy as np

from ..context import Context
from ..controller import Controller
from ..exceptions import BipedOCError, StateError
from ..model import NQ, NU
from .parameterization import case1_outputs, case2_outputs

OBJECTIVES = ("paper", "robust")
PENALTY_INVALID = 100.0
"""Objective of a candidate that is not a controller (singular matrices, non-finite monodromy)."""
PENALTY_UNSTABLE = 10.0
"""Added to ``min(lambda_s, LAMBDA_CAP)`` when A1-A3 fail: above every stable value (< ~2)."""
LAMBDA_CAP = 1e3
"""Cap of lambda_s inside the unstable penalty (keeps CMA-ES's ranking finite)."""
COND_REF = 100.0
"""Decoupling-matrix conditioning below which the robust objective adds no penalty."""


@dataclass(frozen=True)
class Parameterization:
    """How a parameter vector becomes outputs: Case 1 (a null direction, 5 numbers) or
    Case 2 with ``H_Tp`` fixed (the 20 entries of ``H H_Tv``)."""

    case: int
    H_Tp: tuple | None = None

    def __post_init__(self):
        if self.case not in (1, 2):
            raise StateError(f"case must be 1 or 2, got {self.case!r}")
        if self.case == 2 and self.H_Tp is None:
            raise StateError("Case 2 needs the fixed H_Tp (the Case 1 result): the paper's two-step procedure")
        if self.H_Tp is not None:
            object.__setattr__(self, "H_Tp", tuple(map(tuple, np.asarray(self.H_Tp, dtype=float))))

    @property
    def size(self) -> int:
        return NQ if self.case == 1 else NU * NQ

    def outputs(self, x, name: str = ""):
        if self.case == 1:
            return case1_outputs(x, name)
        return case2_outputs(np.array(self.H_Tp), x, name)


@dataclass(frozen=True)
class Objective:
    """Which objective, with its constants (see the module docstring)."""

    kind: str = "paper"
    Kp: float = 40000.0
    intervals: int = 80
    lambda_floor: float = 0.3
    w_gain: float = 0.1
    w_cond: float = 0.2

    def __post_init__(self):
        if self.kind not in OBJECTIVES:
            raise StateError(f"objective must be one of {OBJECTIVES}, got {self.kind!r}")

    def value(self, lam: float, gain: float, cond: float, stable: bool) -> float:
        if not stable:
            return PENALTY_UNSTABLE + min(lam, LAMBDA_CAP)
        if self.kind == "paper":
            return lam
        return (max(lam, self.lambda_floor) + self.w_gain * np.log10(max(gain, 1.0))
                + self.w_cond * max(0.0, np.log10(cond / COND_REF)))


@dataclass(frozen=True)
class Candidate:
    """One evaluated parameter vector (what checkpoints store)."""

    x: list
    f: float
    lambda_s: float | None = None
    gain: float | None = None
    cond: float | None = None
    stable: bool = False
    monodromy_moduli: list = field(default_factory=list)
    step_moduli: list = field(default_factory=list)
    unit_distance: float | None = None
    error: str | None = None

    def to_dict(self) -> dict:
        return asdict(self)

    @classmethod
    def from_dict(cls, d: dict) -> "Candidate":
        return cls(**{k: d[k] for k in cls.__dataclass_fields__ if k in d})


def scaled_gain(DP: np.ndarray, T: float) -> float:
    """Largest singular value of the step-map Jacobian with velocities scaled by T (dimensionless)."""
    S = np.diag(np.r_[np.ones(NQ), np.full(NQ, T)])
    return float(np.linalg.norm(S @ DP @ np.linalg.inv(S), 2))


def evaluate(context: Context, param: Parameterization, objective: Objective, x, intervals: int | None = None) -> Candidate:
    """Objective of one candidate ``x`` on the context's robot and gait (a worker function)."""
    from ..stability import monodromy

    x = np.asarray(x, dtype=float)
    try:
        c = Controller(context.robot, context.gait, param.outputs(x), Kp=objective.Kp)
        m = monodromy(c, intervals or objective.intervals)
    except (BipedOCError, np.linalg.LinAlgError) as exc:
        return Candidate(x.tolist(), PENALTY_INVALID, error=str(exc))
    gain = scaled_gain(m.step_map, context.gait.T)
    lam = m.lambda_s
    if not np.isfinite(lam) or not np.isfinite(gain):
        return Candidate(x.tolist(), PENALTY_INVALID, error="non-finite monodromy")
    stable = m.a1_ok and m.a2_ok and m.a3_ok
    return Candidate(x.tolist(), float(objective.value(lam, gain, m.decoupling_cond, stable)), lam, gain,
                     m.decoupling_cond, bool(m.stable), np.abs(m.eigenvalues).tolist(), np.abs(m.step_eigenvalues).tolist(),
                     m.unit_distance)
