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

from abc import ABC, abstractmethod
from dataclasses import dataclass
from typing import NamedTuple

import numpy as np

from . import _validation as val
from .exceptions import StateError
from .model import NQ, NU

#: Selection matrix H of eq. (5): the last four rows of the 5x5 combination.
H = np.hstack([np.zeros((NU, 1)), np.eye(NU)])


class Reference(NamedTuple):
    """Desired gait at one phase: rho [s], q_d, dq_d, ddq_d, dddq_d (each ``(5,)``).

    A *batch* of references (the orbit grid of the stability analysis) has ``rho`` of shape
    ``(N,)`` and the others ``(N, 5)``. (A named tuple: it is built at every right-hand side.)
    """

    rho: float
    q: np.ndarray
    v: np.ndarray
    a: np.ndarray
    j: np.ndarray


@dataclass(frozen=True)
class OutputJacobian:
    """Partial derivatives of one output derivative y^(k) (each row-count 4; a batch has a
    leading ``N`` axis: ``rho (N, 4)``, the others ``(N, 4, 5)``)."""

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
    #: True when :meth:`derivatives` also accepts a batch (``ref`` a batch, ``q, v, a`` ``(N, 5)``,
    #: returning ``(N, 4)`` arrays): the integrator then evaluates its three stages in one call.
    batched: bool = False

    @abstractmethod
    def derivatives(self, ref: Reference, q: np.ndarray, v: np.ndarray, a: np.ndarray) -> list[np.ndarray]:
        """``[y, dy/dt, ..., y^(r)]`` at the state (q, v) with acceleration a; each ``(4,)``."""

    @abstractmethod
    def jacobians(self, ref: Reference, q: np.ndarray, v: np.ndarray, a: np.ndarray) -> list[OutputJacobian]:
        """Partial Jacobians of each entry of :meth:`derivatives` w.r.t. (rho, q, v, a)."""

    def acceleration_matrix(self, ref: Reference, q: np.ndarray, v: np.ndarray) -> np.ndarray:
        """d y^(r) / d a, shape ``(4, 5)`` (override when it is cheaper than :meth:`jacobians`)."""
        return self.jacobians(ref, q, v, np.zeros(NQ))[-1].a

    def jacobians_batch(self, ref: Reference, q: np.ndarray, v: np.ndarray, a: np.ndarray) -> list[OutputJacobian]:
        """:meth:`jacobians` at ``N`` points at once (``ref`` a batch, ``q, v, a`` each ``(N, 5)``).

        The default loops over :meth:`jacobians`; override it with a vectorized form when
        the output allows (the stability analysis evaluates it on the whole orbit grid).
        """
        rows = [self.jacobians(Reference(float(ref.rho[i]), ref.q[i], ref.v[i], ref.a[i], ref.j[i]), q[i], v[i], a[i])
                for i in range(q.shape[0])]
        return [OutputJacobian(*(np.array([getattr(r[k], f) for r in rows]) for f in ("rho", "q", "v", "a")))
                for k in range(self.relative_degree + 1)]


class Outputs(OutputFunction):
    """Linear output functions of eq. (6).

    Args:
        H_Tp: position combination, ``(5, 5)``, nonsingular.
        H_Tv: velocity combination, ``(5, 5)``: ``None`` or zero for Case 1, nonsingular for Case 2.
        name: label stored in result files.
    """

    def __init__(self, H_Tp, H_Tv=None, name: str = ""):
        self.H_Tp = val.matrix(H_Tp, (NQ, NQ), "H_Tp").copy()  # no alias of the caller's array
        val.nonsingular(self.H_Tp, "H_Tp")
        self.H_Tv = np.zeros((NQ, NQ)) if H_Tv is None else val.matrix(H_Tv, (NQ, NQ), "H_Tv").copy()
        if not np.any(self.H_Tv):
            self.case = 1
        else:
            val.nonsingular(self.H_Tv, "H_Tv", " (Case 2 needs it nonsingular; pass None or zeros for Case 1)")
            self.case = 2
        self.relative_degree = 2 if self.case == 1 else 1
        self.Yp = H @ self.H_Tp
        self.Yv = H @ self.H_Tv
        self._YpT, self._YvT = np.ascontiguousarray(self.Yp.T), np.ascontiguousarray(self.Yv.T)
        self.name = name

    def __repr__(self) -> str:
        return f"Outputs(case={self.case}{', ' + self.name if self.name else ''})"

    # ------------------------------------------------------------------ protocol
    batched = True

    def derivatives(self, ref, q, v, a):
        # x @ Y.T serves one state (5,) and a batch (N, 5) alike
        e, de, dde = q - ref.q, v - ref.v, a - ref.a
        YpT, YvT = self._YpT, self._YvT
        if self.case == 1:
            return [e @ YpT, de @ YpT, dde @ YpT]
        return [e @ YpT + de @ YvT, de @ YpT + dde @ YvT]

    def error_weights(self) -> list[list[np.ndarray]]:
        """``W[k][m]`` (4, 5): ``y^(k) = sum_m W[k][m] e^(m)`` in the tracking errors ``e, de, dde``
        (eq. 6 and its derivatives; what any phase variable needs of the outputs)."""
        Z = np.zeros((NU, NQ))
        if self.case == 1:
            return [[self.Yp, Z, Z], [Z, self.Yp, Z], [Z, Z, self.Yp]]
        return [[self.Yp, self.Yv, Z], [Z, self.Yp, self.Yv]]

    def jacobians(self, ref, q, v, a):
        return self._jacobians(ref, None)

    def jacobians_batch(self, ref, q, v, a):
        return self._jacobians(ref, ref.q.shape[0])

    def _jacobians(self, ref, n):
        """Closed form (one reference, or a batch of ``n``): the partials in (q, v, a) are the
        constant rows of eq. (6); only the phase partial moves along the gait."""
        Z = np.zeros((NU, NQ))
        Yp, Yv = self.Yp, self.Yv

        def J(rho, Jq, Jv, Ja):
            if n is None:
                return OutputJacobian(rho, Jq, Jv, Ja)
            return OutputJacobian(rho, *(np.broadcast_to(M, (n, NU, NQ)) for M in (Jq, Jv, Ja)))

        if self.case == 1:
            return [J(-ref.v @ Yp.T, Yp, Z, Z), J(-ref.a @ Yp.T, Z, Yp, Z), J(-ref.j @ Yp.T, Z, Z, Yp)]
        return [J(-(ref.v @ Yp.T + ref.a @ Yv.T), Yp, Yv, Z), J(-(ref.a @ Yp.T + ref.j @ Yv.T), Z, Yp, Yv)]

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


# --------------------------------------------------------------------------- effective parameters
def null_direction_outputs(n, name: str = "") -> Outputs:
    """Case 1 outputs whose ``H H_Tp`` has the null direction ``n`` (5,) (any nonzero scale): the
    closed loop depends on nothing else (:mod:`biped_oc.optimization.parameterization`)."""
    n = np.asarray(n, dtype=float)
    n = n / np.linalg.norm(n)
    _, _, Vt = np.linalg.svd(n[None, :])
    return Outputs(np.vstack([n, Vt[1:]]), None, name)


def null_direction(out: Outputs) -> np.ndarray:
    """The unit null direction of ``H H_Tp`` of Case 1 outputs, its largest entry positive."""
    _, _, Vt = np.linalg.svd(out.Yp)
    n = Vt[-1]
    return n * np.sign(n[np.argmax(np.abs(n))])


def velocity_row_outputs(H_Tp, Yv, name: str = "") -> Outputs:
    """Case 2 outputs with ``H_Tp`` and ``H H_Tv = Yv`` (20 entries, rows of 5); ``H_Tv``'s first
    row, which never matters, is ``Y_v``'s unit null vector."""
    Yv = np.asarray(Yv, dtype=float).reshape(NU, NQ)
    _, _, Vt = np.linalg.svd(Yv)
    return Outputs(np.asarray(H_Tp, dtype=float), np.vstack([Vt[-1], Yv]), name)
