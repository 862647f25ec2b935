"""Input-output linearizing controller and the closed-loop augmented system.

Section II-C, eq. (7)-(15), and eq. (16)-(18).

The controller imposes linear output dynamics

* Case 2 (relative degree 1): ``dy/dt + K_p y = 0`` (eq. 13-15),
* Case 1 (relative degree 2): ``d2y/dt2 + K_d dy/dt + K_p y = 0``,

with ``y^(r) = Y a + b(rho, q, v)`` affine in the acceleration ``a``. Together with
eq. (1) this gives the linear system solved at every state::

    [ M  -B ] [a]   [       -h        ]
    [ Y   0 ] [u] = [ -(b + K y + ...) ]

whose solution is exactly eq. (12): ``u = (Y M^-1 B)^-1 (...)`` with the decoupling
matrix ``Y M^-1 B = H H_Tv M^-1 B = H g_T`` in Case 2 (``g_T = H_Tv M^-1 B``, eq. 9).
The paper's transformed coordinates ``x_T = H_Tv x`` (eq. 7) are a linear change of
variables: :meth:`Controller.control_eq12` evaluates eq. (12) literally in them and a
test checks that both give the same torque.

The closed loop is the augmented autonomous system of eq. (17) with state
``x_e = (rho, q, v)`` in R^11 (we keep ``x`` rather than ``x_T``: the monodromy matrices
are similar, ``diag(1, H_Tv, H_Tv)``, and have the same eigenvalues; Case 1 has no
``x_T`` at all). Its vector field ``A_e = (1, v, a)`` and the analytic Jacobian
``dA_e/dx_e`` come from RNEA derivatives and the output Jacobians.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from . import _validation as val
from ._validation import COND_MAX
from .design import DEFAULT_KP, Design, gains
from .exceptions import SingularMatrixError, StateError
from .gait import Gait
from .model import B, NQ, NU, Biped
from .outputs import OutputFunction, Outputs, Reference


@dataclass(frozen=True)
class ClosedLoop:
    """Closed-loop quantities at one state: acceleration a (5,), torque u (4,), outputs."""

    a: np.ndarray
    u: np.ndarray
    y: np.ndarray
    dy: np.ndarray
    decoupling_cond: float


class Controller:
    """IO-linearizing controller tracking ``gait`` with output function ``outputs``.

    Args:
        robot: the model the controller uses (nominal: no push; the plant in
            :func:`~biped_oc.simulation.simulate` may differ).
        gait: the desired gait.
        outputs: an :class:`~biped_oc.outputs.OutputFunction` (e.g. :class:`Outputs`).
        Kp: proportional gain, scalar or diagonal ``(4,)`` [1/s] (Case 2) or [1/s^2] (Case 1).
        Kd: derivative gain for relative degree 2 [1/s]; default ``2 sqrt(Kp)``
            (critically damped: a double pole at ``-sqrt(Kp)``, -200 1/s for Kp = 40000).
    """

    def __init__(self, robot: Biped, gait: Gait, outputs: OutputFunction, Kp=DEFAULT_KP, Kd=None):
        if not isinstance(outputs, OutputFunction):
            raise StateError(f"outputs must be an OutputFunction (e.g. Outputs(H_Tp, H_Tv)), got {type(outputs).__name__}")
        if outputs.relative_degree not in (1, 2):
            raise StateError(f"relative degree must be 1 or 2, got {outputs.relative_degree}")
        if Kd is not None and outputs.relative_degree == 1:
            raise StateError("Kd applies to relative degree 2 (Case 1); Case 2 imposes dy/dt = -Kp y (eq. 14)")
        self.robot, self.gait, self.outputs = robot, gait, outputs
        self.Kp = gains(Kp, "Kp")
        self.Kd = gains(2.0 * np.sqrt(self.Kp) if Kd is None else Kd, "Kd")
        self.relative_degree = outputs.relative_degree
        self.design: Design | None = None

    @classmethod
    def from_design(cls, robot: Biped, gait: Gait, case=2, which: str = "default", *,
                    allow_mismatch: bool = False) -> "Controller":
        """The controller of a design: the shipped one for ``robot`` (``which`` in ``"default"``,
        ``"paper"``, ``"robust"``, ``"hand_picked"``), a design file (``which="FILE[:NAME]"``) or a
        :class:`~biped_oc.design.Design` passed as ``case``.

        Raises:
            IdentityError: the design was made for another robot or gait.
        """
        from .design import resolve

        design = case if isinstance(case, Design) else resolve(which, case, robot)
        design.check(robot, gait, allow_mismatch=allow_mismatch)
        c = cls(robot, gait, design.outputs(), Kp=design.Kp, Kd=design.Kd)
        c.design = design
        return c

    def __repr__(self) -> str:
        kd = f", Kd={self.Kd[0]:g}" if self.relative_degree == 2 else ""
        return f"Controller({self.outputs!r}, Kp={self.Kp[0]:g}{kd})"

    # ------------------------------------------------------------------ pieces
    def reference(self, rho: float) -> Reference:
        q, v, a, j = self.gait.evaluate(rho, order=3)
        return Reference(float(rho), q, v, a, j)

    def _gain_list(self):
        """Coefficients of y, dy (lowest first) in the imposed output dynamics."""
        return [self.Kp] if self.relative_degree == 1 else [self.Kp, self.Kd]

    def output_residual(self, ref, q, v, a) -> np.ndarray:
        """Phi = y^(r) + sum_k K_k y^(k): zero under the control law, shape ``(4,)``."""
        ders = self.outputs.derivatives(ref, q, v, a)
        return ders[-1] + sum(K * d for K, d in zip(self._gain_list(), ders[:-1]))

    def output_residual_jacobian(self, ref, q, v, a):
        """Partials of Phi: ``(Phi_rho (4,), Phi_q (4, 5), Phi_v (4, 5), Phi_a (4, 5))``."""
        batch = Reference(np.atleast_1d(ref.rho), *(np.atleast_2d(x) for x in (ref.q, ref.v, ref.a, ref.j)))
        return tuple(P[0] for P in self.output_residual_jacobian_batch(batch, q[None], v[None], a[None]))

    def output_residual_jacobian_batch(self, ref: Reference, q, v, a):
        """:meth:`output_residual_jacobian` at ``N`` points (``ref`` a batch, ``q, v, a`` ``(N, 5)``):
        ``Phi_rho (N, 4)``, ``Phi_q, Phi_v, Phi_a (N, 4, 5)``, through the output protocol's
        :meth:`~biped_oc.outputs.OutputFunction.jacobians_batch`."""
        jac = self.outputs.jacobians_batch(ref, q, v, a)
        top = jac[-1]
        out = [np.array(top.rho, dtype=float), np.array(top.q, dtype=float), np.array(top.v, dtype=float),
               np.array(top.a, dtype=float)]
        for K, J in zip(self._gain_list(), jac[:-1]):
            out[0] += K * J.rho
            out[1] += K[:, None] * J.q
            out[2] += K[:, None] * J.v
        return tuple(out)

    # ------------------------------------------------------------------ control law
    def solve(self, rho, q, v, *, check: bool = True) -> ClosedLoop:
        """Torque and closed-loop acceleration at phase rho [s] and state (q, v).

        Args:
            check: compute the condition number of the decoupling matrix ``Y M^-1 B`` and
                raise :class:`SingularMatrixError` above ``COND_MAX`` (the simulation
                checks it at every accepted integrator step). Without it, only an exactly
                singular or non-finite solve raises.
        """
        q, v = val.vector(q, NQ, "q"), val.vector(v, NQ, "v")
        ref = self.reference(rho)
        M, h = self.robot.terms(q, v)
        Y = self.outputs.acceleration_matrix(ref, q, v)
        phi0 = self.output_residual(ref, q, v, np.zeros(NQ))
        K = np.zeros((NQ + NU, NQ + NU))
        K[:NQ, :NQ], K[:NQ, NQ:], K[NQ:, :NQ] = M, -B, Y
        cond = float("nan")
        if check:
            cond = float(np.linalg.cond(Y @ np.linalg.solve(M, B)))
        try:
            sol = np.linalg.solve(K, np.r_[-h, -phi0])
        except np.linalg.LinAlgError:
            sol = np.full(NQ + NU, np.nan)
        if (check and not cond < COND_MAX) or not np.all(np.isfinite(sol)):
            raise SingularMatrixError(
                f"decoupling matrix Y M^-1 B is singular (cond {cond:.3g}) at rho = {float(rho):.6g} s, "
                f"q = {np.array2string(q, precision=4)}, v = {np.array2string(v, precision=4)}",
                cond=cond, where=f"rho={float(rho)}",
            )
        a, u = sol[:NQ], sol[NQ:]
        ders = self.outputs.derivatives(ref, q, v, a)
        return ClosedLoop(a, u, ders[0], ders[1], cond)

    def torque(self, rho, q, v) -> np.ndarray:
        """Control input u, shape ``(4,)`` [N m]."""
        return self.solve(rho, q, v).u

    def control_eq12(self, rho, q, v) -> np.ndarray:
        """Eq. (12) evaluated literally in the transformed coordinates x_T (Case 2 linear outputs)."""
        out = self.outputs
        if not isinstance(out, Outputs) or out.case != 2:
            raise StateError("eq. (12) is the Case 2 law of linear outputs")
        ref = self.reference(rho)
        H_ = out.Yv @ np.linalg.inv(out.H_Tv)  # = H
        HTv_inv = np.linalg.inv(out.H_Tv)
        xT = out.transformed_state(q, v)
        xT1, xT2 = xT[:NQ], xT[NQ:]
        qTd, dqTd, ddqTd = out.H_Tv @ ref.q, out.H_Tv @ ref.v, out.H_Tv @ ref.a
        qq = HTv_inv @ xT1
        M_T = self.robot.mass_matrix(qq) @ HTv_inv
        h_T = self.robot.bias(qq, HTv_inv @ xT2)
        MTinv = np.linalg.inv(M_T)
        f_T, g_T = -MTinv @ h_T, MTinv @ B
        y = H_ @ (out.H_Tp @ HTv_inv @ (xT1 - qTd) + (xT2 - dqTd))  # eq. (10)
        vv = -self.Kp * y  # eq. (14)
        return np.linalg.solve(H_ @ g_T, vv + H_ @ (ddqTd - f_T) - H_ @ out.H_Tp @ HTv_inv @ (xT2 - dqTd))

    # ------------------------------------------------------------------ augmented system, eq. (17)
    def vector_field(self, xe) -> np.ndarray:
        """A_e(x_e) = (1, v, a) for x_e = (rho, q, v), shape ``(11,)``."""
        xe = val.vector(xe, 2 * NQ + 1, "x_e")
        cl = self.solve(xe[0], xe[1:6], xe[6:])
        return np.r_[1.0, xe[6:], cl.a]

    def acceleration_jacobian(self, rho, q, v, a=None):
        """Analytic ``da/d(rho, q, v)``, shape ``(5, 11)``, and ``du/d(rho, q, v)``, ``(4, 11)``.

        From differentiating ``M a - B u + h = 0`` and ``Phi = 0``::

            [M -B; Phi_a 0] [da; du] = -[tau_x; Phi_x],   tau = RNEA(q, v, a).
        """
        q, v = np.asarray(q, dtype=float), np.asarray(v, dtype=float)
        if a is None:
            a = self.solve(rho, q, v).a
        ref = self.reference(rho)
        dtau_dq, dtau_dv, M = self.robot.rnea_derivatives(q, v, a)
        tau_x = np.hstack([np.zeros((NQ, 1)), dtau_dq, dtau_dv])
        P_rho, P_q, P_v, P_a = self.output_residual_jacobian(ref, q, v, a)
        Phi_x = np.hstack([P_rho[:, None], P_q, P_v])
        K = np.block([[M, -B], [P_a, np.zeros((NU, NU))]])
        sol = np.linalg.solve(K, -np.vstack([tau_x, Phi_x]))
        return sol[:NQ], sol[NQ:]

    def vector_field_jacobian(self, xe) -> np.ndarray:
        """dA_e/dx_e, shape ``(11, 11)`` (analytic)."""
        xe = val.vector(xe, 2 * NQ + 1, "x_e")
        da, _ = self.acceleration_jacobian(xe[0], xe[1:6], xe[6:])
        J = np.zeros((2 * NQ + 1, 2 * NQ + 1))
        J[1:6, 6:] = np.eye(NQ)
        J[6:] = da
        return J
