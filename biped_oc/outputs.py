"""Output functions y of eq. (5)-(6) and the protocol for user-defined outputs.

``y = H (H_Tp (q - q_d) + H_Tv (dq - dq_d))`` with ``H = [0 I4]`` (eq. 6).

* Case 1: ``H_Tv = 0``; y depends on positions only, relative degree 2 (eq. 5).
* Case 2: ``H_Tv`` nonsingular; relative degree 1, the nonholonomic virtual
  constraints of the paper.

An output is anything that implements :class:`OutputFunction`: the controller and the
stability analysis only use the derivatives ``y, ..., y^(r)`` (``r`` the relative
degree, ``y^(r)`` affine in the acceleration) and their partial Jacobians with
respect to ``(rho, q, v, a)``. Linear outputs implement them in closed form.

Gauge freedom (not stated in the paper; verified in the tests): with ``K_p`` (and
``K_d``) a multiple of the identity, replacing the four output rows ``Y = H H_T`` by
``S Y`` for any invertible 4x4 ``S`` leaves the closed loop unchanged.
"""

from __future__ import annotations

import json
from abc import ABC, abstractmethod
from dataclasses import dataclass
from importlib import resources
from pathlib import Path

import numpy as np

from . import _validation as val
from .exceptions import SingularMatrixError, StateError
from .model import NQ, NU

#: Selection matrix H of eq. (5): the last four rows of the 5x5 combination.
H = np.hstack([np.zeros((NU, 1)), np.eye(NU)])

_COND_MAX = 1e10


@dataclass(frozen=True)
class Reference:
    """Desired gait at one phase: rho [s], q_d, dq_d, ddq_d, dddq_d (each ``(5,)``)."""

    rho: float
    q: np.ndarray
    v: np.ndarray
    a: np.ndarray
    j: np.ndarray


@dataclass(frozen=True)
class OutputJacobian:
    """Partial derivatives of one output derivative y^(k) (each row-count 4)."""

    rho: np.ndarray  # (4,)
    q: np.ndarray  # (4, 5)
    v: np.ndarray  # (4, 5)
    a: np.ndarray  # (4, 5)


class OutputFunction(ABC):
    """Protocol of an output function usable by :class:`~biped_oc.controller.Controller`.

    Subclasses set :attr:`relative_degree` (1 or 2) and implement :meth:`derivatives`
    and :meth:`jacobians`. ``y^(r)`` must be affine in ``a`` and the lower derivatives
    must not depend on ``a``.
    """

    relative_degree: int = 2

    @abstractmethod
    def derivatives(self, ref: Reference, q: np.ndarray, v: np.ndarray, a: np.ndarray) -> list[np.ndarray]:
        """``[y, dy/dt, ..., y^(r)]`` at the state (q, v) with acceleration a; each ``(4,)``."""

    @abstractmethod
    def jacobians(self, ref: Reference, q: np.ndarray, v: np.ndarray, a: np.ndarray) -> list[OutputJacobian]:
        """Partial Jacobians of each entry of :meth:`derivatives` w.r.t. (rho, q, v, a)."""

    def acceleration_matrix(self, ref: Reference, q: np.ndarray, v: np.ndarray) -> np.ndarray:
        """d y^(r) / d a, shape ``(4, 5)`` (override when it is cheaper than :meth:`jacobians`)."""
        return self.jacobians(ref, q, v, np.zeros(NQ))[-1].a


class Outputs(OutputFunction):
    """Linear output functions of eq. (6).

    Args:
        H_Tp: position combination, ``(5, 5)``, nonsingular.
        H_Tv: velocity combination, ``(5, 5)``: ``None`` or zero for Case 1, nonsingular for Case 2.
        name: label stored in result files.
    """

    def __init__(self, H_Tp, H_Tv=None, name: str = ""):
        self.H_Tp = val.matrix(H_Tp, (NQ, NQ), "H_Tp").copy()  # no alias of the caller's array
        _check_nonsingular(self.H_Tp, "H_Tp")
        self.H_Tv = np.zeros((NQ, NQ)) if H_Tv is None else val.matrix(H_Tv, (NQ, NQ), "H_Tv").copy()
        if not np.any(self.H_Tv):
            self.case = 1
        else:
            _check_nonsingular(self.H_Tv, "H_Tv (Case 2 needs it nonsingular; pass None or zeros for Case 1)")
            self.case = 2
        self.relative_degree = 2 if self.case == 1 else 1
        self.Yp = H @ self.H_Tp
        self.Yv = H @ self.H_Tv
        self.name = name

    def __repr__(self) -> str:
        return f"Outputs(case={self.case}{', ' + self.name if self.name else ''})"

    # ------------------------------------------------------------------ protocol
    def derivatives(self, ref, q, v, a):
        e, de, dde = q - ref.q, v - ref.v, a - ref.a
        if self.case == 1:
            return [self.Yp @ e, self.Yp @ de, self.Yp @ dde]
        return [self.Yp @ e + self.Yv @ de, self.Yp @ de + self.Yv @ dde]

    def jacobians(self, ref, q, v, a):
        Z = np.zeros((NU, NQ))
        Yp, Yv = self.Yp, self.Yv
        if self.case == 1:
            return [
                OutputJacobian(-Yp @ ref.v, Yp, Z, Z),
                OutputJacobian(-Yp @ ref.a, Z, Yp, Z),
                OutputJacobian(-Yp @ ref.j, Z, Z, Yp),
            ]
        return [
            OutputJacobian(-(Yp @ ref.v + Yv @ ref.a), Yp, Yv, Z),
            OutputJacobian(-(Yp @ ref.a + Yv @ ref.j), Z, Yp, Yv),
        ]

    def acceleration_matrix(self, ref, q, v):
        return self.Yp if self.case == 1 else self.Yv

    # ------------------------------------------------------------------ paper's notation
    def transformed_state(self, q, v) -> np.ndarray:
        """x_T = (H_Tv q, H_Tv dq) of eq. (7), shape ``(10,)`` (Case 2 only)."""
        if self.case != 2:
            raise StateError("the transformed state x_T of eq. (7) needs a nonsingular H_Tv (Case 2)")
        return np.r_[self.H_Tv @ q, self.H_Tv @ v]

    def to_dict(self) -> dict:
        return {"name": self.name, "case": self.case, "H_Tp": self.H_Tp.tolist(), "H_Tv": self.H_Tv.tolist()}

    @classmethod
    def from_dict(cls, d: dict) -> "Outputs":
        H_Tv = d.get("H_Tv")
        return cls(np.array(d["H_Tp"]), None if H_Tv is None else np.array(H_Tv), d.get("name", ""))

    @classmethod
    def load(cls, path, case: int, which: str = "default") -> "Outputs":
        """Load the matrices for ``case`` from an output file (see ``biped_oc/data/outputs.json``)."""
        d = json.loads(Path(path).read_text())
        try:
            entry = d[which][f"case{case}"]
        except KeyError as exc:
            raise StateError(f"{path} has no entry {which!r} / case{case}; it has {sorted(d)}") from exc
        return cls.from_dict(entry)

    @classmethod
    def default(cls, case: int = 2, which: str = "default") -> "Outputs":
        """The shipped matrices for Case 1 or Case 2 (``which`` selects a named set)."""
        if case not in (1, 2):
            raise StateError(f"case must be 1 or 2, got {case!r}")
        return cls.load(default_outputs_path(), case, which)


def default_outputs_path() -> Path:
    return Path(str(resources.files("biped_oc") / "data" / "outputs.json"))


def _check_nonsingular(A: np.ndarray, name: str) -> None:
    c = np.linalg.cond(A)
    if not np.isfinite(c) or c > _COND_MAX:
        raise SingularMatrixError(f"{name} is singular or nearly so (condition number {c:.3g})", cond=c, where=name)
