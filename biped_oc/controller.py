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

Three extensions beyond the paper, all selected by the design (:mod:`biped_oc.design`):

* **Post-impact correction** (``correction > 0``). At the start of a step the outputs and
  their derivatives are measured, ``c = (y(0+), dy(0+))`` (Case 1) or ``c = y(0+)`` (Case 2),
  and the imposed dynamics act on ``y - w(rho; c)`` where ``w`` blends ``c`` to zero over
  ``rho_c = correction * T`` with quintic Hermite polynomials (value and slope at 0, zero
  value, slope and curvature at rho_c). The outputs then start on their target and no
  ``K_p``-sized torque spike corrects an impact error in microseconds. ``c`` is part of the
  state (constant during a step, reset at the impact): the monodromy includes it.
* **Speed regulation** (``regulator > 0``, :class:`SpeedRegulator`). A time-based reference
  keeps its pace whatever the robot's speed: a backward push or an uphill slope slows the
  hip until it stalls. At the start of each step the post-impact hip rate is compared with
  the gait's and the torso leans forward by ``delta = k (dtheta*+ - dtheta+)`` (clipped to
  ``LEAN_LIMIT``) over the step, with a profile vanishing to second order at both ends (the
  landing posture is the gait's). ``delta`` is one more entry of the correction state ``c``.
* **Constrained control** (:class:`ConstrainedController`). When the IO-linearizing torque
  would exceed the torque bound or push the stance foot out of its friction cone (or lift
  it), a small QP finds the torque whose output dynamics are closest to the imposed ones
  subject to those limits (see the class). Elsewhere it returns the IO law bit for bit.

The closed loop is the augmented autonomous system of eq. (17) with state
``x_e = (rho, q, v)`` in R^11 (we keep ``x`` rather than ``x_T``: the monodromy matrices
are similar, ``diag(1, H_Tv, H_Tv)``, and have the same eigenvalues; Case 1 has no
``x_T`` at all). Its vector field ``A_e = (1, v, a)`` and the analytic Jacobian
``dA_e/dx_e`` come from RNEA derivatives and the output Jacobians.
"""

from __future__ import annotations

import copy
import math
from dataclasses import dataclass

import numpy as np
import numpy.polynomial.polynomial as npoly
from scipy.linalg.lapack import dgesv

from . import _validation as val
from ._validation import COND_MAX
from .design import DEFAULT_KP, ControlLimits, Design, gains
from .exceptions import SingularMatrixError, StateError
from .gait import Gait
from .model import B, NQ, NU, Biped
from .outputs import OutputFunction, Outputs, Reference
from .qp import solve_qp

STATE_STEP_LIMIT = 3.0
"""With the state phase a slow step (a backward push, uphill) simply takes longer: a step that
has not landed after this many nominal step times is a fall (the robot has stalled)."""
_DIAG = (np.arange(NU), np.arange(NU))
PREDICTIONS = ("last", "trend")
"""How an adaptive controller predicts the next step's slope from what it read (:meth:`Controller.adaptive`)."""
_ZERO = np.zeros(NQ)
_ZERO.flags.writeable = False
_KKT = np.zeros((NQ + NU, NQ + NU))
_KKT[:NQ, NQ:] = -B  # the law's matrix [[M, -B], [Y, 0]] without its M and Y blocks (copied per solve)
_KKT.flags.writeable = False

#: Quintic Hermite blend of the post-impact correction on s in [0, 1], as power-series
#: coefficients (lowest first): H0 (value 1, slope 0, curvature 0 at s = 0) and H1 (value 0,
#: slope 1, curvature 0 at 0), both with value, slope and curvature 0 at s = 1.
_H0 = np.array([1.0, 0.0, 0.0, -10.0, 15.0, -6.0])
_H1 = np.array([0.0, 1.0, 0.0, -6.0, 8.0, -3.0])


def _derivative_table(c: np.ndarray, orders: int) -> np.ndarray:
    """``(orders, len(c))``: row k holds the power-series coefficients of the k-th derivative."""
    rows = [np.asarray(c, dtype=float)]
    for _ in range(orders - 1):
        rows.append(np.r_[rows[-1][1:] * np.arange(1, len(c)), 0.0])
    return np.array(rows)


_BLEND = np.stack([_derivative_table(_H0, 5), _derivative_table(_H1, 5)])  # (2, derivative order, power)
_POWERS6 = np.arange(6.0)


def blend(s: float, order: int = 3) -> np.ndarray:
    """``(2, order + 1)``: H0 and H1 (rows) and their s-derivatives (columns) at ``s``; zero for s >= 1."""
    if s >= 1.0:
        return np.zeros((2, order + 1))
    return _BLEND[:, : order + 1] @ (s ** _POWERS6)


def _error_gains(W: list, gain_list: list) -> list[np.ndarray]:
    """``[C_0, C_1, C_2]`` (4, 5) each: ``Phi = sum_m C_m e^(m)`` for outputs ``y^(k) = sum_m W[k][m]
    e^(m)`` (:meth:`~biped_oc.outputs.Outputs.error_weights`) with the gains of ``y, dy`` (lowest first)."""
    return [W[-1][m] + sum(K[:, None] * Wk[m] for K, Wk in zip(gain_list, W[:-1])) for m in range(3)]


class _LinearLaw:
    """The time phase's IO law for outputs linear in the tracking errors (eq. 6), with the fewest
    numpy calls (the sampled loop's and the integrators' hot path).

    ``Phi`` at zero acceleration and the outputs ``y`` are affine in the state with a reference
    part that is a piecewise polynomial in rho: ``(Phi(a=0), y) = [q, v, 0] Wc - [q_d, dq_d,
    ddq_d](rho) Wc`` with ``Wc = [C^T | W_0^T]`` ``(15, 8)``. The reference part is the gait's table
    times ``Wc`` (:meth:`~biped_oc.gait.Gait.combined_table`), stacked under ``Wc``'s state rows per
    interval, so that ``[q, v, t^0..t^n] G_i`` gives both in one product (``t`` the phase within
    interval ``i``); the post-impact blend's polynomial in ``rho / rho_c`` may be stacked under it
    too (:meth:`folded`). ``Y = C_2`` (4, 5) is the acceleration matrix. The same law as
    :meth:`Controller._residual` and :meth:`Controller._imposed` on the gait's reference, to rounding."""

    def __init__(self, gait: Gait, outputs, gain_list: list):
        W = outputs.error_weights()
        C = _error_gains(W, gain_list)
        Wc = np.hstack([np.vstack([Cm.T for Cm in C]), np.vstack([Wm.T for Wm in W[0]])])  # (15, 8)
        self.h, powers, table = gait.combined_table(Wc)
        n = table.shape[0]
        self.n_coef, self.last = powers.size, n - 1
        self.G = np.ascontiguousarray(np.concatenate([np.broadcast_to(Wc[: 2 * NQ], (n, 2 * NQ, 2 * NU)), -table], axis=1))
        self.Y = C[2]
        self.KKT = _KKT.copy()  # the law's matrix with this Y in place
        self.KKT[NQ:, :NQ] = self.Y
        self.gait, self.outputs = gait, outputs

    def _z(self, rho: float, q: np.ndarray, v: np.ndarray, rho_c: float | None = None) -> tuple[list, int]:
        """``[q, v, t^0..t^n]`` (then ``s^0..s^5``, ``s = rho / rho_c``, with ``rho_c``) as a list, and
        the interval ``i`` of phase rho."""
        s = rho / self.h
        i = min(int(s), self.last)
        t, p = s - i, 1.0
        z = q.tolist() + v.tolist()
        for _ in range(self.n_coef):
            z.append(p)
            p *= t
        if rho_c is not None:
            t, p = rho / rho_c, 1.0
            for _ in range(_POWERS6.size):
                z.append(p)
                p *= t
        return z, i

    def __call__(self, rho: float, q: np.ndarray, v: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
        """``(Phi at a = 0, y)`` ``(4,)`` each at phase rho [s] (in the gait's domain) and (q, v)."""
        z, i = self._z(rho, q, v)
        out = np.array(z).dot(self.G[i])
        return out[:NU], out[NU:]

    def folded(self, coef: np.ndarray) -> np.ndarray:
        """``G`` with the blend's polynomial ``coef`` ``(6, 4)`` in ``s = rho / rho_c`` stacked under
        each interval's rows (``W_c c`` subtracted from ``Phi``): the product for ``[q, v, t^k, s^j]``."""
        extra = np.zeros((_POWERS6.size, 2 * NU))
        extra[:, :NU] = -coef
        return np.concatenate([self.G, np.broadcast_to(extra, (self.G.shape[0],) + extra.shape)], axis=1)

    def solve(self, robot: Biped, rho: float, q: np.ndarray, v: np.ndarray, G=None, rho_c=None, corr=None):
        """The IO law at (rho, q, v): ``((a, u) (9,), terms)`` as :meth:`Controller._law_with_terms`
        (``terms = (M, h, Y, Phi(a=0), None, y)``). ``G, rho_c``: the :meth:`folded` product and the
        blend's length [s], or ``corr``: the correction ``W_c c`` ``(4,)`` to subtract."""
        z, i = self._z(rho, q, v, rho_c)
        out = np.array(z).dot((self.G if G is None else G)[i])
        phi0, y = out[:NU], out[NU:]
        if corr is not None:
            phi0 = phi0 - corr
        K = self.KKT.copy()
        rhs = np.concatenate((robot.terms_into(q, v, K), phi0))
        return -dgesv(K, rhs)[2], (K[:NQ, :NQ], rhs[:NQ], self.Y, phi0, None, y)  # K (a, u) = -(h, Phi)


LEAN_LIMIT = 0.3
"""Largest torso lean of the speed regulator [rad]."""
LEAN_DIRECTION = np.array([0.0, 0.0, 1.0, -1.0, 0.0])
"""The regulator's offset of the reference, per radian of lean: the stance hip (torso forward)
and the swing hip back by as much (the swing thigh's absolute angle is kept)."""
#: The lean profile b = (1 - u^4)^3, u = 2 rho / T - 1 in [-1, 1]: a plateau (1 at mid-step, mean
#: 0.66) whose value, slope and curvature are 0 at both ends, as power-series coefficients in u
#: (1 - 3 u^4 + 3 u^8 - u^12: small, so that the ends cancel to rounding) and their derivatives.
_LEAN = _derivative_table(npoly.polypow(npoly.polysub([1.0], npoly.polypow([0.0, 1.0], 4)), 3), 5)
_LEAN_POWERS = np.arange(float(_LEAN.shape[1]))


class SpeedRegulator:
    """Event-based speed regulation: a torso lean chosen at each step's start (see the module
    docstring).

    The lean ``delta = k (rate* - rate+)`` [rad] (``rate`` the hip's angular rate about the stance
    foot, :class:`~biped_oc.phase.HipAngle`; ``*`` the gait's post-impact value) offsets the
    reference by ``delta b(rho / T) LEAN_DIRECTION``; with outputs linear in the tracking errors
    (eq. 6: ``Phi = sum_m C_m e^(m)``) the imposed dynamics gain ``-delta G b^(0..2)(rho)``, with
    ``G[:, m] = C_m LEAN_DIRECTION``.

    Args:
        gain: k [s] (lean per rad/s of missing hip rate).
        gait: the desired gait (its period T and post-impact state).
        C: the imposed dynamics' error weights ``[C_0, C_1, C_2]`` (4, 5) each.
    """

    def __init__(self, gain: float, gait: Gait, C):
        from .phase import HipAngle

        self.gain = val.scalar(gain, "regulator gain [s]", 0.0)
        self.T = gait.T
        self.hip = HipAngle(gait.robot.l_shin, gait.robot.l_thigh)
        q, v = gait.evaluate(0.0)[:2]
        self.rate_nominal = self.hip.rate(q, v)
        self.G = np.column_stack([Cm @ LEAN_DIRECTION for Cm in C])  # (4, 3)

    def _unclipped(self, q, v) -> float:
        return self.gain * (self.rate_nominal - self.hip.rate(q, v))

    def lean(self, q, v) -> float:
        """The step's lean [rad] from its post-impact state."""
        return float(np.clip(self._unclipped(q, v), -LEAN_LIMIT, LEAN_LIMIT))

    def lean_jacobian(self, q, v) -> np.ndarray:
        """``d delta / d(q, v)``, shape ``(10,)`` (zero where the lean is clipped)."""
        if abs(self._unclipped(q, v)) >= LEAN_LIMIT:
            return np.zeros(2 * NQ)
        return -self.gain * self.hip.rate_jacobian(q, v)

    def profile(self, rho, shift: int = 0) -> np.ndarray:
        """``(..., 3)``: the rho-derivatives of orders shift..shift+2 of the profile (0 outside [0, T))."""
        u = 2.0 * np.asarray(rho, dtype=float) / self.T - 1.0
        vals = (u[..., None] ** _LEAN_POWERS) @ _LEAN[shift: shift + 3].T * (2.0 / self.T) ** np.arange(shift, shift + 3.0)
        return np.where(((u >= -1.0) & (u < 1.0))[..., None], vals, 0.0)

    def column(self, rho, shift: int = 0) -> np.ndarray:
        """``(..., 4)``: the lean's column of the correction matrix, ``G b^(shift..shift+2)(rho)``."""
        return self.profile(rho, shift) @ self.G.T


@dataclass(frozen=True)
class ClosedLoop:
    """Closed-loop quantities at one state: acceleration a (5,), torque u (4,), outputs y, dy (4,)
    (``y`` is the output of eq. 6, not the corrected one), the decoupling condition number
    (NaN unless checked) and how the torque was found (``status``: ``"io"`` the IO law, else
    the constrained controller's QP, see :class:`ConstrainedController`)."""

    a: np.ndarray
    u: np.ndarray
    y: np.ndarray
    dy: np.ndarray
    decoupling_cond: float
    status: str = "io"


FAMILIES: dict = {}
"""The controller families by a design's ``controller`` name (``"io"``, ``"qp"``, ``"clf"``): each
class declares its name (``class X(Controller, family="..."):``) and :meth:`Controller.from_design`
builds the one a design names. The package imports every family's module (the CLF-QP's is
:mod:`biped_oc.clf`), so the table is complete whatever a user imports."""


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

    def __init_subclass__(cls, family: str | None = None, **kwargs):
        super().__init_subclass__(**kwargs)
        if family is not None:
            FAMILIES[family] = cls

    @classmethod
    def _design_options(cls, design: Design) -> dict:
        """The constructor's options of this family that a design holds beyond the gains, the
        correction, the phase and the regulator (none for the IO law)."""
        return {}

    def __init__(self, robot: Biped, gait: Gait, outputs: OutputFunction, Kp=DEFAULT_KP, Kd=None, *,
                 correction: float = 0.0, phase: str = "time", regulator: float = 0.0):
        from .phase import PHASES, state_phase

        if phase not in PHASES:
            raise StateError(f"phase must be one of {PHASES}, got {phase!r}")
        if phase == "state" and not hasattr(outputs, "error_weights"):
            raise StateError("the state phase needs outputs linear in the tracking errors (Outputs, eq. 6); "
                             f"{type(outputs).__name__} supports the time phase only")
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
        self.correction = val.scalar(correction, "correction (fraction of T)", -1e-15, 1.0 + 1e-15)
        self.rho_c = self.correction * gait.T
        self._n_b = NU * self.relative_degree if self.correction > 0 else 0  # the blend's part of c
        regulator = val.scalar(regulator, "regulator gain [s]", -1e-15)
        if regulator > 0:
            if phase == "state":  # its lean is a profile in time over [0, T]; a state-phase step may last 3 T
                raise StateError("the speed regulator works with the time phase; the state phase has its own "
                                 "pace (the reference follows the hip): use regulator=0 with phase='state'")
            if not hasattr(outputs, "error_weights"):
                raise StateError("the speed regulator needs outputs linear in the tracking errors (Outputs, eq. 6); "
                                 f"{type(outputs).__name__} has none")
        #: size of the correction state c: the blend's (y(0+)[, dy(0+)]) and the regulator's lean
        self.n_c = self._n_b
        #: c acts on phases below this [s] (the blend's rho_c; the whole step with a regulator)
        self.c_end = self.rho_c
        #: (4, r + 1): the coefficients of w, ..., w^(r) in the imposed dynamics, per output
        self._blend_gains = np.column_stack(self._gain_list() + [np.ones(NU)])
        self._corr_poly = None  # (c's bytes, its polynomial): see _correction_polynomial
        self._blend_product = None  # (c's bytes, the _LinearLaw, its folded product): see _folded_blend
        self.phase = phase
        self._state = state_phase(gait) if phase == "state" else None
        #: whether the law runs on many states in one numpy pass (_law_batch, closed_loop_batch): time phase, batched outputs
        self.batched = bool(outputs.batched) and self._state is None
        if self._state is not None or regulator > 0:
            # Phi = sum_m C_m e^(m) and y^(k) = sum_m W_k[m] e^(m) in the tracking errors
            self._W = outputs.error_weights()
            self._C = _error_gains(self._W, self._gain_list())
        #: the speed regulator (None: the paper's controller)
        self.regulator = SpeedRegulator(regulator, gait, self._C) if regulator > 0 else None
        if self.regulator:
            self.n_c += 1
            self.c_end = max(self.rho_c, gait.T)
        self._linear = None  # the _LinearLaw of (gait, outputs), built at the first use (see _linear_law)
        self.design: Design | None = None
        #: the gait library the simulation picks each step's reference from (None: the gait, every step)
        self.library = None
        self.schedule, self.predict = None, "last"  # (an adaptive controller's: see adaptive)

    def __getstate__(self):
        """Pickled without the caches built from the gait (the linear law's tables, about 1.3 MB):
        a process pool ships a controller with every task, and the worker rebuilds them."""
        state = self.__dict__.copy()
        state["_linear"] = state["_blend_product"] = state["_corr_poly"] = None
        return state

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
        gait = gait.with_extension(design.extension)
        kw = dict(Kp=design.Kp, Kd=design.Kd, correction=design.correction, phase=design.phase,
                  regulator=design.regulator)
        family = FAMILIES.get(design.controller)
        if family is None:
            raise StateError(f"design {design.name!r} names controller {design.controller!r}; the known ones are "
                             f"{', '.join(sorted(FAMILIES))}")
        c = family(robot, gait, design.outputs(), **kw, **family._design_options(design))
        c.design = design
        return c

    def adaptive(self, library=None, schedule="shipped", predict: str = "last") -> "Controller":
        """This controller with a gait library (:mod:`biped_oc.library`; default: the robot's
        shipped one): the simulation then walks each step on the library's reference for the
        environment estimated from the step before. Time phase, no speed regulator.

        Args:
            library: a :class:`~biped_oc.library.GaitLibrary` around this controller's gait.
            schedule: the output function per slope (:mod:`biped_oc.schedule`):
                ``"shipped"`` (the design's shipped schedule if it has one for this library),
                None (the design's outputs on every reference) or an ``OutputSchedule``.
            predict: the slope a step's reference is picked for: ``"last"`` (the slope read from
                the step before) or ``"trend"`` (that slope plus its change since the step before
                that when the change is steady, as on a ramp: exact on a constant one;
                :func:`biped_oc.simulation.trend_prediction`; :data:`PREDICTIONS`).

        Raises:
            StateError: the state phase or a speed regulator (both adapt the reference in their
                own way), a library around another gait, an unknown prediction."""
        from .library import GaitLibrary, shipped_library

        if self._state is not None or self.regulator is not None:
            raise StateError("a gait library works with the time phase and no speed regulator: this controller has "
                             + ("the state phase" if self._state is not None else "a speed regulator"))
        library = shipped_library(self.gait) if library is None else library
        if not isinstance(library, GaitLibrary):
            raise StateError(f"library must be a GaitLibrary, got {type(library).__name__}")
        if library.base.digest() != self.gait.digest():
            raise StateError(f"the library was designed around the gait {library.base.digest()}, the controller "
                             f"tracks {self.gait.digest()}")
        if predict not in PREDICTIONS:
            raise StateError(f"predict must be one of {PREDICTIONS}, got {predict!r}")
        from .schedule import OutputSchedule, design_digest, shipped_schedule

        if isinstance(schedule, str) and schedule == "shipped":
            schedule = shipped_schedule(self, library)
        elif schedule is not None and not isinstance(schedule, OutputSchedule):
            raise StateError(f"schedule must be 'shipped', None or an OutputSchedule, got {type(schedule).__name__}")
        elif schedule is not None and (self.design is None or design_digest(schedule.design) != design_digest(self.design)):
            raise StateError(f"the schedule was tuned for the design {schedule.design.name!r} Case {schedule.design.case} "
                             f"({design_digest(schedule.design)}), not for this controller's "
                             + ("(none)" if self.design is None else f"{self.design.name!r} Case {self.design.case} "
                                                                   f"({design_digest(self.design)})"))
        out = copy.copy(self)
        out.library = library.with_extension(self.gait.extension)
        out.schedule, out.predict = schedule, predict
        return out

    def for_environment(self, force: float, slope: float) -> "Controller":
        """The controller of a step on the library's reference for ``(force [N], slope [rad])``,
        with the schedule's outputs for that slope (an adaptive controller only)."""
        if self.library is None:
            raise StateError("for_environment needs a gait library (Controller.adaptive)")
        out = self.with_gait(self.library.reference(force, slope))
        if self.schedule is not None:
            from .schedule import with_outputs

            out = with_outputs(out, self.schedule.outputs(slope))
        return out

    def with_gait(self, gait: Gait) -> "Controller":
        """The same law tracking another reference of the same step time (a shallow copy: the
        outputs, gains, limits and correction are shared)."""
        if self._state is not None or self.regulator is not None:
            raise StateError("another reference needs the time phase and no speed regulator (both build on the gait)")
        if gait.T != self.gait.T or gait.rho_max != self.gait.rho_max:
            raise StateError(f"the reference's step time {gait.T:.6g} s (domain {gait.rho_max:.6g} s) is not the "
                             f"controller's {self.gait.T:.6g} s ({self.gait.rho_max:.6g} s)")
        if gait.extension != self.gait.extension or gait.robot.digest() != self.gait.robot.digest():
            raise StateError(f"the reference (extension {gait.extension!r}, robot {gait.robot.name!r}) is not of the "
                             f"controller's extension {self.gait.extension!r} and robot {self.gait.robot.name!r}")
        out = copy.copy(self)
        out.gait = gait
        return out

    def __repr__(self) -> str:
        kd = f", Kd={self.Kd[0]:g}" if self.relative_degree == 2 else ""
        cor = f", correction={self.correction:g} T" if self._n_b else ""
        reg = f", regulator={self.regulator.gain:g} s" if self.regulator else ""
        ph = ", state phase" if self._state is not None else ""
        lib = ", gait library" if self.library is not None else ""
        return f"{type(self).__name__}({self.outputs!r}, Kp={self.Kp[0]:g}{kd}{cor}{reg}{ph}{lib})"

    @property
    def step_time_limit(self) -> float:
        """Longest step the reference allows [s]: the gait's domain for the time phase; for the
        state phase (whose reference does not depend on time) ``STATE_STEP_LIMIT * T``."""
        return self.gait.rho_max if self._state is None else STATE_STEP_LIMIT * self.gait.T

    # ------------------------------------------------------------------ post-impact correction
    def correction_coefficients(self, q, v) -> np.ndarray:
        """The correction state ``c`` of a step that starts at (q, v), shape ``(n_c,)``: the
        outputs' values (and rates, Case 1) at phase 0, then the regulator's lean; empty without either."""
        q, v = np.asarray(q, float), np.asarray(v, float)
        parts = []
        if self._n_b:
            ders = self.outputs.derivatives(self._reference_at(0.0, q, v, _ZERO), q, v, _ZERO)
            parts += ders[: self.relative_degree]
        if self.regulator:
            parts.append([self.regulator.lean(q, v)])
        return np.concatenate(parts) if parts else np.zeros(0)

    def correction_jacobian(self, q, v) -> np.ndarray:
        """``dc/d(q, v)`` at (q, v), shape ``(n_c, 10)``, through the output protocol."""
        q, v = np.asarray(q, float), np.asarray(v, float)
        rows = [np.zeros((0, 2 * NQ))]
        if self._n_b and self._state is not None:
            E = self._state.error_jacobians(q, v, _ZERO)
            rows += [np.hstack([sum(W[m] @ E[m][0] for m in range(3)), sum(W[m] @ E[m][1] for m in range(3))])
                     for W in self._W[: self.relative_degree]]
        elif self._n_b:
            jac = self.outputs.jacobians(self.reference(0.0), q, v, _ZERO)
            rows += [np.hstack([J.q, J.v]) for J in jac[: self.relative_degree]]
        if self.regulator:
            rows.append(self.regulator.lean_jacobian(q, v)[None])
        return np.vstack(rows)

    def _blend_rows(self, rho: float, shift: int = 0) -> np.ndarray:
        """``(r + 1, r)``: the rho-derivatives of orders shift..shift+r (rows) of the blend
        polynomials (columns) ``p_0(rho) = H0(rho / rho_c)`` and, in Case 1, ``p_1(rho) = rho_c
        H1(rho / rho_c)`` (so that ``w(0) = y(0+)`` and ``w'(0) = dy(0+)``)."""
        r = self.relative_degree
        P = blend(rho / self.rho_c, r + shift)[:r]  # (r, r + shift + 1): derivatives in s
        P = P * self.rho_c ** -np.arange(r + shift + 1.0) * np.array([1.0, self.rho_c])[:r, None]
        return P[:, shift:].T

    def correction_matrix(self, rho: float, shift: int = 0) -> np.ndarray:
        """``W_c`` ``(4, n_c)``: the correction's part of the imposed dynamics is ``W_c c``
        (``shift = 1``: its rho-derivative). ``W = w^(r) + sum_k K_k w^(k)`` with ``w = sum_j p_j(rho) c_j``
        for the blend; the regulator's lean (last entry of ``c``) has the column :meth:`SpeedRegulator.column`."""
        out = np.zeros((NU, self.n_c))
        if self._n_b and rho < self.rho_c:
            rows = self._blend_rows(rho, shift)  # (r + 1, r): derivative order x block
            blocks = self._blend_gains @ rows  # (4, r): sum_k K_k p_j^(k) + p_j^(r), per output
            for j in range(self.relative_degree):
                out[_DIAG[0], NU * j + _DIAG[1]] = blocks[:, j]
        if self.regulator:
            out[:, -1] = self.regulator.column(rho, shift)
        return out

    def _correction_term(self, rho: float, c: np.ndarray) -> np.ndarray:
        """``W_c(rho) c`` ``(4,)`` (:meth:`correction_matrix`) at one phase, from the step's
        cached polynomial (what :meth:`_correction_batch` evaluates at many)."""
        if self._n_b and rho < self.rho_c:
            out = ((rho / self.rho_c) ** _POWERS6).dot(self._correction_polynomial(c[: self._n_b]))
            return out + self.regulator.column(rho) * c[-1] if self.regulator else out
        return self.regulator.column(rho) * c[-1] if self.regulator else np.zeros(NU)

    def _correction_batch(self, rho: np.ndarray, c: np.ndarray) -> np.ndarray:
        """``(N, 4)``: ``W_c(rho_i) c`` (:meth:`correction_matrix`) at ``N`` phases at once."""
        out = np.zeros((rho.size, NU))
        inside = rho < self.rho_c
        if self._n_b and inside.any():
            out[inside] = (rho[inside, None] / self.rho_c) ** _POWERS6 @ self._correction_polynomial(c[: self._n_b])
        if self.regulator:
            out += self.regulator.column(rho) * c[-1]
        return out

    def _correction_polynomial(self, c: np.ndarray) -> np.ndarray:
        """``(6, 4)``: ``W_c(rho) c`` as a polynomial in ``s = rho / rho_c`` (powers 0..5, rows),
        per output; ``c`` is constant during a step, so the last one is kept."""
        key = c.tobytes()
        cached = self._corr_poly  # read once: another thread may replace it
        if cached is not None and cached[0] == key:
            return cached[1]
        r = self.relative_degree
        scale = self.rho_c ** -np.arange(r + 1.0)  # d/drho = (1 / rho_c) d/ds
        block = np.array([1.0, self.rho_c])[:r]  # p_0 = H0, p_1 = rho_c H1
        coef = np.einsum("kd,jdp,d,j,jk->pk", self._blend_gains, _BLEND[:r, : r + 1], scale, block, c.reshape(r, NU))
        self._corr_poly = (key, coef)
        return coef

    # ------------------------------------------------------------------ pieces
    def reference(self, rho: float) -> Reference:
        """The desired gait at phase rho [s] (checked against the gait's domain)."""
        q, v, a, j = self.gait.evaluate(rho, order=3)
        return Reference(float(rho), q, v, a, j)

    def _reference(self, rho: float) -> Reference:
        """:meth:`reference` without checks (the right-hand side's hot path)."""
        return Reference(rho, *self.gait.reference_table(rho))

    def _reference_at(self, rho: float, q, v, a) -> Reference:
        """The desired trajectory's time derivatives seen from the state (q, v) with acceleration
        a: the gait at rho for the time phase; for the state phase ``q_d(tau)``, ``q_d' dtau``,
        ``q_d'' dtau^2 + q_d' ddtau`` (then y of eq. 6 is the outputs' ``derivatives`` of it)."""
        if self._state is None:
            return self._reference(rho)
        e, de, P, c, R, dtau, tq, t11 = self._state.errors(q, v)
        return Reference(rho, R[0], v - de, a - (P @ a - c), np.zeros(NQ))

    def _io_terms(self, rho: float, q, v, c):
        """``(M, h, Y, phi0, ref, y)``: the imposed output dynamics are ``Y a + phi0 = 0``; ``y`` the
        outputs (time phase; None for the state phase, whose ``ref`` is None too)."""
        M, h = self.robot.terms(q, v)
        lin = self._linear_law()
        if lin is not None:
            (phi0, y), Y, ref = lin(rho, q, v), lin.Y, None
        elif self._state is None:
            ref = self._reference(rho)
            phi0, y = self._residual(ref, q, v, _ZERO, None)
            Y = self.outputs.acceleration_matrix(ref, q, v)
        else:
            e, de, P, cc, R, dtau, tq, t11 = self._state.errors(q, v)
            C0, C1, C2 = self._C
            phi0, Y, ref, y = C0 @ e + C1 @ de - C2 @ cc, C2 @ P, None, None
        if self.n_c and c is not None and rho < self.c_end:
            phi0 = phi0 - self._correction_term(rho, c)
        return M, h, Y, phi0, ref, y

    def _linear_law(self) -> _LinearLaw | None:
        """The :class:`_LinearLaw` of this controller's gait and outputs (time phase, outputs with
        :meth:`~biped_oc.outputs.Outputs.error_weights`), built once per (gait, outputs) pair: a
        copy with another reference or outputs (:meth:`with_gait`) builds its own. None (the state
        phase, other outputs): the general path (:meth:`_residual`, the state phase's errors)."""
        lin = self._linear
        if lin is not None and lin.gait is self.gait and lin.outputs is self.outputs:
            return lin
        if self._state is not None or not hasattr(self.outputs, "error_weights"):
            return None
        self._linear = lin = _LinearLaw(self.gait, self.outputs, self._gain_list())
        return lin

    def _gain_list(self):
        """Coefficients of y, dy (lowest first) in the imposed output dynamics."""
        return [self.Kp] if self.relative_degree == 1 else [self.Kp, self.Kd]

    def output_residual(self, ref, q, v, a, c=None) -> np.ndarray:
        """Phi = y^(r) + sum_k K_k y^(k) - W_c c: zero under the control law, shape ``(4,)``."""
        return self._residual(ref, q, v, a, c)[0]

    def _residual(self, ref, q, v, a, c):
        """:meth:`output_residual` and the outputs ``y`` it was made of, ``(4,)`` each."""
        ders = self.outputs.derivatives(ref, q, v, a)
        if self.relative_degree == 1:
            phi = ders[1] + self.Kp * ders[0]
        else:
            phi = ders[2] + self.Kd * ders[1] + self.Kp * ders[0]
        if self.n_c and c is not None and ref.rho < self.c_end:
            phi = phi - self._correction_term(ref.rho, c)
        return phi, ders[0]

    def output_residual_jacobian(self, ref, q, v, a):
        """Partials of Phi: ``(Phi_rho (4,), Phi_q (4, 5), Phi_v (4, 5), Phi_a (4, 5))``."""
        return self._residual_partials(self.outputs.jacobians(ref, q, v, a))

    def output_residual_jacobian_batch(self, ref: Reference, q, v, a):
        """:meth:`output_residual_jacobian` at ``N`` points (``ref`` a batch, ``q, v, a`` ``(N, 5)``):
        ``Phi_rho (N, 4)``, ``Phi_q, Phi_v, Phi_a (N, 4, 5)``, through the output protocol's
        :meth:`~biped_oc.outputs.OutputFunction.jacobians_batch` (time phase) or the state
        phase's error Jacobians."""
        if self._state is not None:
            E = self._state.error_jacobians_batch(q, v, a)  # (e, de, dde) x (q, v, a), (N, 5, 5) each
            P_q, P_v, P_a = (sum(self._C[m] @ E[m, k] for m in range(3)) for k in range(3))
            return np.zeros((len(ref.rho), NU)), P_q, P_v, P_a
        return self._residual_partials(self.outputs.jacobians_batch(ref, q, v, a))

    def _residual_jacobian_at(self, rho: float, q, v, a):
        """Phi's partials ``(Phi_rho, Phi_q, Phi_v, Phi_a)`` at one state (no correction terms)."""
        if self._state is None:
            return self.output_residual_jacobian(self._reference(rho), q, v, a)
        E = self._state.error_jacobians(q, v, a)  # (e, de, dde) x (q, v, a)
        P_q, P_v, P_a = (sum(self._C[m] @ E[m][k] for m in range(3)) for k in range(3))
        return np.zeros(NU), P_q, P_v, P_a

    def _residual_partials(self, jac):
        """Phi's partials from the outputs' (one point or a batch: the gains broadcast)."""
        top = jac[-1]
        rho, q, v = top.rho, top.q, top.v
        for K, J in zip(self._gain_list(), jac[:-1]):
            rho = rho + K * J.rho
            q = q + K[:, None] * J.q
            v = v + K[:, None] * J.v
        return rho, q, v, np.asarray(top.a, dtype=float)

    # ------------------------------------------------------------------ control law
    def solve(self, rho, q, v, *, c=None, check: bool = True) -> ClosedLoop:
        """Torque and closed-loop acceleration at phase rho [s] and state (q, v).

        Args:
            c: the step's correction state (:meth:`correction_coefficients` at the step's
                start), ``(n_c,)``; None or empty: no correction.
            check: compute the condition number of the decoupling matrix ``Y M^-1 B`` and
                raise :class:`SingularMatrixError` above ``COND_MAX`` (the simulation
                checks it at every accepted integrator step). Without it, only an exactly
                singular or non-finite solve raises.
        """
        q, v = val.vector(q, NQ, "q"), val.vector(v, NQ, "v")
        if c is not None and self.n_c:
            c = val.vector(c, self.n_c, "correction state c")
        return self._solve(self.gait.check_phase(rho), q, v, c, check)

    def _solve(self, rho: float, q: np.ndarray, v: np.ndarray, c, check: bool) -> ClosedLoop:
        """:meth:`solve` without input checks (the simulation's samples)."""
        a, u, status, cond, ref = self._law(rho, q, v, c, check)
        ders = self.outputs.derivatives(self._reference_at(rho, q, v, a) if ref is None else ref, q, v, a)
        return ClosedLoop(a, u, ders[0], ders[1], cond, status)

    def _law_batch(self, rho: np.ndarray, q: np.ndarray, v: np.ndarray, c):
        """:meth:`_law` at ``N`` states at once (``rho (N,)``, ``q, v (N, 5)``), unchecked:
        ``(a (N, 5), u (N, 4), statuses)``. The numpy work is done once for all; outputs that
        are not batched fall back to one :meth:`_law` per state."""
        if not self.batched:
            return self._law_each(rho, q, v, c)
        return self._limit_batch(rho, q, v, c, *self._io_batch(rho, q, v, c)[:3])

    def _law_each(self, rho: np.ndarray, q: np.ndarray, v: np.ndarray, c):
        """:meth:`_law_batch` as one :meth:`_law` per state."""
        out = [self._law(float(r), qi, vi, c, False) for r, qi, vi in zip(rho, q, v)]
        return np.array([o[0] for o in out]), np.array([o[1] for o in out]), [o[2] for o in out]

    def closed_loop_batch(self, rho: np.ndarray, q: np.ndarray, v: np.ndarray, c):
        """The closed loop at ``N`` states at once (batched outputs, time phase): ``(a (N, 5),
        u (N, 4), y (N, 4), statuses, n_ok)``, the same law as :meth:`_law_batch`; ``n_ok``: the
        states before the first whose decoupling matrix fails :meth:`solve`'s check (condition
        number >= ``COND_MAX``), for which :meth:`solve` would raise. The simulation's samples of
        a step (``solve`` one state at a time from ``n_ok`` on gives the error and its phase).

        Raises:
            StateError: the controller has no batched law (the state phase, or outputs that are
                not batched): use :meth:`solve` state by state.
        """
        if not self.batched:
            raise StateError(f"{self!r} has no batched law (state phase or unbatched outputs): use solve()")
        a, u, status, M, Y, y = self._io_batch(rho, q, v, c)
        a, u, status = self._limit_batch(rho, q, v, c, a, u, status)
        bad = self.decoupling_bad_batch(Y, M)
        return a, u, y, status, int(bad[0]) if bad.size else rho.size

    def _limit_batch(self, rho, q, v, c, a, u, status):
        """The IO law's batch as the controller applies it (the IO law: unchanged)."""
        return a, u, status

    def _io_batch(self, rho: np.ndarray, q: np.ndarray, v: np.ndarray, c):
        """The batched IO law and its terms: ``(a, u, statuses, M (N, 5, 5), Y (N, 4, 5), y (N, 4))``
        (``y`` the outputs: they do not depend on the acceleration). Linear outputs: one
        :meth:`_LinearLaw.solve` per state (cheaper than the numpy batch for the integrator's few
        stages and the step's samples alike)."""
        n = rho.size
        lin = self._linear_law()
        if lin is not None:
            rows = [self._linear_solve(lin, r, qi, vi, c) for r, qi, vi in zip(rho.tolist(), q, v)]
            sol = np.array([r[0] for r in rows])
            self._check_finite_batch(sol, rho, q, v, c)
            return (sol[:, :NQ], sol[:, NQ:], ["io"] * n, np.array([r[1][0] for r in rows]),
                    np.broadcast_to(lin.Y, (n, NU, NQ)), np.array([r[1][5] for r in rows]))
        R = self.gait.reference_tables(rho)
        ref = Reference(rho, R[:, 0], R[:, 1], R[:, 2], R[:, 3])
        M, h = self.robot.terms_batch(q, v)
        K = np.tile(_KKT, (n, 1, 1))
        rhs = np.empty((n, NQ + NU))
        K[:, :NQ, :NQ] = M
        rhs[:, :NQ] = -h
        K[:, NQ:, :NQ] = self.outputs.acceleration_matrix(ref, q, v)
        ders = self.outputs.derivatives(ref, q, v, 0.0 * q)
        phi0 = ders[1] + self.Kp * ders[0] if self.relative_degree == 1 else ders[2] + self.Kd * ders[1] + self.Kp * ders[0]
        if self.n_c and c is not None:
            phi0 -= self._correction_batch(rho, c)
        rhs[:, NQ:] = -phi0
        sol = np.array([dgesv(K[i], rhs[i])[2] for i in range(n)])
        self._check_finite_batch(sol, rho, q, v, c)
        return sol[:, :NQ], sol[:, NQ:], ["io"] * n, M, K[:, NQ:, :NQ], ders[0]

    def _check_finite_batch(self, sol, rho, q, v, c) -> None:
        """As :meth:`_law`: a singular solve among the batch's ``(N, 9)`` is an error, not a NaN (raises)."""
        if not math.isfinite(sol.sum()):
            i = int(np.flatnonzero(~np.isfinite(sol).all(axis=1))[0])
            self._law(float(rho[i]), q[i], v[i], c, False)

    @staticmethod
    def decoupling_condition(Y, M) -> float:
        """Condition number of the decoupling matrix ``Y M^-1 B`` (``Y`` the acceleration matrix of
        the imposed output dynamics, ``M`` the mass matrix)."""
        sv = np.linalg.svd(Y @ dgesv(M, B)[2], compute_uv=False)
        return float(sv[0] / sv[-1]) if sv[-1] > 0 else float("inf")

    @staticmethod
    def decoupling_condition_batch(Y, M) -> np.ndarray:
        """:meth:`decoupling_condition` of ``N`` matrices, ``(N,)`` (``Y (N, 4, 5)``, ``M (N, 5, 5)``).
        Through np.linalg, not LAPACK's dgesv: a value within rounding of ``COND_MAX`` may fall on
        the other side of it than the one-state check (it guards against singular matrices)."""
        return Controller._condition_of(Y @ np.linalg.solve(M, B))

    @staticmethod
    def _condition_of(D: np.ndarray) -> np.ndarray:
        """The 2-norm condition numbers of ``N`` matrices ``D`` ``(N, 4, 4)``, ``(N,)`` (inf if singular)."""
        sv = np.linalg.svd(D, compute_uv=False)  # (N, 4), descending
        with np.errstate(divide="ignore", invalid="ignore"):
            return np.where(sv[:, -1] > 0, sv[:, 0] / sv[:, -1], np.inf)

    @staticmethod
    def decoupling_bad_batch(Y, M) -> np.ndarray:
        """The indices of the ``N`` decoupling matrices whose condition number is not below
        ``COND_MAX`` (``Y (4, 5)`` or ``(N, 4, 5)``, ``M (N, 5, 5)``): :meth:`decoupling_condition_batch`
        ``>= COND_MAX``, each matrix first screened by the bound ``cond_2(D) <= |D|_F |D^-1|_F``
        (an inverse instead of an SVD for the matrices it clears: nearly all of them)."""
        D = Y @ np.linalg.solve(M, B)
        try:
            Dinv = np.linalg.inv(D)
        except np.linalg.LinAlgError:  # an exactly singular matrix among them: all by the SVD
            return np.flatnonzero(~(Controller._condition_of(D) < COND_MAX))
        with np.errstate(over="ignore", invalid="ignore"):
            bound = np.sqrt((D * D).sum(axis=(1, 2)) * (Dinv * Dinv).sum(axis=(1, 2)))
        doubt = np.flatnonzero(~(bound < COND_MAX))
        return doubt[~(Controller._condition_of(D[doubt]) < COND_MAX)] if doubt.size else doubt

    def _law(self, rho: float, q: np.ndarray, v: np.ndarray, c, check: bool):
        """The control law at one state, no input checks: ``(a, u, status, cond, ref)``.

        The right-hand side of the simulation calls this (not :meth:`solve`): one CRBA, one
        RNEA, the reference from its precomputed table and one 9 x 9 LAPACK solve.
        """
        a, u, status, cond, ref, terms = self._law_with_terms(rho, q, v, c, check)
        a, u, status = self._limit(rho, q, v, c, a, u, status, terms)
        return a, u, status, cond, ref

    def _limit(self, rho, q, v, c, a, u, status, terms):
        """The IO law's ``(a, u, status)`` as the controller applies it (the IO law: unchanged)."""
        return a, u, status

    def _tick(self, rho: float, q: np.ndarray, v: np.ndarray, c):
        """The law at one state as a sampled loop runs it (:mod:`biped_oc.sampled`), unchecked:
        ``(u, y, status, Y, M)`` (the loop checks the decoupling matrices ``Y M^-1 B`` of a step
        at once, :meth:`decoupling_condition_batch`)."""
        a, u, status, _, ref, terms = self._law_with_terms(rho, q, v, c, False)
        a, u, status = self._limit(rho, q, v, c, a, u, status, terms)
        y = terms[5]
        if y is None:
            y = self.outputs.derivatives(self._reference_at(rho, q, v, a), q, v, a)[0]
        return u, y, status, terms[2], terms[0]

    def _law_with_terms(self, rho: float, q: np.ndarray, v: np.ndarray, c, check: bool):
        """:meth:`_law` and the IO terms it solved with: ``(a, u, status, cond, ref, terms)``."""
        lin = self._linear_law()
        if lin is not None:
            sol, terms = self._linear_solve(lin, rho, q, v, c)
        else:
            terms = self._io_terms(rho, q, v, c)
            sol = self._imposed(terms[0], terms[1], terms[2], -terms[3])
        M, h, Y, phi0, ref = terms[:5]
        cond = self.decoupling_condition(Y, M) if check else float("nan")
        if (check and not cond < COND_MAX) or not math.isfinite(sum(sol.tolist())):
            raise SingularMatrixError(
                f"decoupling matrix Y M^-1 B is singular (cond {cond:.3g}) at rho = {float(rho):.6g} s, "
                f"q = {np.array2string(q, precision=4)}, v = {np.array2string(v, precision=4)}",
                cond=cond, where=f"rho={float(rho)}",
            )
        return sol[:NQ], sol[NQ:], "io", cond, ref, terms

    def _linear_solve(self, lin: _LinearLaw, rho: float, q: np.ndarray, v: np.ndarray, c):
        """:meth:`_LinearLaw.solve` with this step's correction: the blend folded into its product
        (without a regulator), or its term subtracted."""
        if not (self.n_c and c is not None and rho < self.c_end):
            return lin.solve(self.robot, rho, q, v)
        if self.regulator is None:
            return lin.solve(self.robot, rho, q, v, self._folded_blend(lin, c), self.rho_c)
        return lin.solve(self.robot, rho, q, v, corr=self._correction_term(rho, c))

    def _folded_blend(self, lin: _LinearLaw, c: np.ndarray) -> np.ndarray:
        """:meth:`_LinearLaw.folded` for the correction state ``c`` (kept for the step: ``c`` is
        constant during it)."""
        key = c.tobytes()
        cached = self._blend_product  # read once: another thread may replace it
        if cached is not None and cached[0] == key and cached[1] is lin:
            return cached[2]
        G = lin.folded(self._correction_polynomial(c[: self._n_b]))
        self._blend_product = (key, lin, G)
        return G

    @staticmethod
    def _imposed(M, h, Y, target) -> np.ndarray:
        """``(a, u)`` ``(9,)`` with ``M a + h = B u`` (eq. 1) and ``Y a = target`` (the imposed output
        dynamics): one 9 x 9 LAPACK solve (not finite where the decoupling matrix is singular)."""
        K = _KKT.copy()
        K[:NQ, :NQ] = M
        K[NQ:, :NQ] = Y
        return dgesv(K, np.concatenate((-h, target)))[2]

    def torque(self, rho, q, v, c=None) -> np.ndarray:
        """Control input u, shape ``(4,)`` [N m]."""
        return self.solve(rho, q, v, c=c).u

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
    @property
    def nx(self) -> int:
        """Size of the augmented state ``x_e = (rho, q, v[, c])``: 11, plus ``n_c`` with a correction or a regulator."""
        return 2 * NQ + 1 + self.n_c

    def _split(self, xe):
        xe = val.vector(xe, self.nx, "x_e")
        return self.gait.check_phase(xe[0]), xe[1:6], xe[6:11], (xe[11:] if self.n_c else None)

    def vector_field(self, xe) -> np.ndarray:
        """A_e(x_e) = (1, v, a[, 0]) for x_e = (rho, q, v[, c]), shape ``(nx,)``."""
        rho, q, v, c = self._split(xe)
        cl = self._solve(float(rho), q, v, c, True)
        return np.r_[1.0, v, cl.a, np.zeros(self.n_c)]

    def acceleration_jacobian(self, rho, q, v, a=None, c=None):
        """Analytic ``da/d(rho, q, v[, c])``, shape ``(5, nx)``, and ``du/d(...)``, ``(4, nx)``.

        From differentiating ``M a - B u + h = 0`` and ``Phi = 0`` (the IO law)::

            [M -B; Phi_a 0] [da; du] = -[tau_x; Phi_x],   tau = RNEA(q, v, a).
        """
        q, v = np.asarray(q, dtype=float), np.asarray(v, dtype=float)
        if a is None:
            a = self._law(float(rho), q, v, c, False)[0]
        dtau_dq, dtau_dv, M = self.robot.rnea_derivatives(q, v, a)
        tau_x = np.hstack([np.zeros((NQ, 1)), dtau_dq, dtau_dv, np.zeros((NQ, self.n_c))])
        P_rho, P_q, P_v, P_a = self._residual_jacobian_at(float(rho), q, v, a)
        if self.n_c:
            c = np.zeros(self.n_c) if c is None else np.asarray(c, dtype=float)
            P_rho = P_rho - self.correction_matrix(float(rho), shift=1) @ c
            Phi_x = np.hstack([P_rho[:, None], P_q, P_v, -self.correction_matrix(float(rho))])
        else:
            Phi_x = np.hstack([P_rho[:, None], P_q, P_v])
        K = np.zeros((NQ + NU, NQ + NU))
        K[:NQ, :NQ] = M
        K[:NQ, NQ:] = -B
        K[NQ:, :NQ] = P_a
        sol = dgesv(K, -np.vstack([tau_x, Phi_x]))[2]
        return sol[:NQ], sol[NQ:]

    def vector_field_jacobian(self, xe) -> np.ndarray:
        """dA_e/dx_e, shape ``(nx, nx)`` (analytic)."""
        rho, q, v, c = self._split(xe)
        da, _ = self.acceleration_jacobian(rho, q, v, c=c)
        J = np.zeros((self.nx, self.nx))
        J[1:6, 6:11] = np.eye(NQ)
        J[6:11] = da
        return J


FAMILIES["io"] = Controller


class ConstrainedController(Controller, family="qp"):
    """The IO-linearizing controller made physical: torque bound, unilateral contact, friction.

    At each state it first computes the IO-linearizing torque ``u_io`` (the paper's law, with
    the design's correction). If ``|u_io| <= torque`` and the stance-foot reaction it
    implies (on the controller's nominal model: no push, its own slope) satisfies
    ``F_n >= normal_force`` and ``|F_t| <= mu F_n``, that torque is returned unchanged
    (status ``"io"``). Otherwise it solves the QP in ``u`` (4 variables)::

        minimize   |D u + b|^2            (the residual Phi of the imposed output dynamics)
        subject to |u_i| <= torque,  F_n(u) >= normal_force,  |F_t(u)| <= mu F_n(u)

    with ``a = M^-1 (B u - h)``, ``Phi = Y a + phi0 = D u + b`` and the ground reaction
    ``F = m (J_c a + gamma_c - g)``, all affine in ``u``; solved exactly by the active-set
    solver DAQP (status ``"qp"``). When no torque within the bound keeps the contact margins
    it relaxes, in this order, and says so in ``status``: the normal-force margin (``F_n >=
    0``), then the contact rows become soft (violated as little as possible: the plant
    decides whether the foot lifts or slips). The torque bound is never relaxed; a QP
    failure returns the IO torque clipped to the bound (status ``"clipped"``), never an
    exception.

    Args:
        limits: :class:`~biped_oc.design.ControlLimits`.

    The other arguments are those of :class:`Controller`.
    """

    def __init__(self, robot: Biped, gait: Gait, outputs: OutputFunction, Kp=DEFAULT_KP, Kd=None, *,
                 correction: float = 0.0, phase: str = "time", regulator: float = 0.0,
                 limits: ControlLimits | None = None):
        super().__init__(robot, gait, outputs, Kp, Kd, correction=correction, phase=phase, regulator=regulator)
        self.limits = limits or ControlLimits()
        self._ground_axes = np.vstack([robot.tangent, robot.normal])

    @classmethod
    def _design_options(cls, design: Design) -> dict:
        return {"limits": design.limits}

    def __repr__(self) -> str:
        lim = self.limits
        return super().__repr__()[:-1] + f", |u| <= {lim.torque:g} N m, mu {lim.mu:g}, F_n >= {lim.normal_force:g} N)"

    def _contact_rows(self, q, v, MinvB, Minvh):
        """Ground reaction (tangential, normal) affine in u: ``F = F_u u + F_0`` ``(2, 4), (2,)``."""
        robot = self.robot
        Jc, gc = robot.com_terms(q, v)
        m = robot.total_mass
        Fu = m * (Jc @ MinvB)
        F0 = m * (gc - Jc @ Minvh - robot.gravity_field())
        T = self._ground_axes  # rows: tangent, normal
        return T @ Fu, T @ F0

    def _feasible(self, q, v, a, u) -> bool:
        """Whether a law's torque ``u`` and the reaction of its acceleration ``a`` are within the limits."""
        lim = self.limits
        if max(map(abs, u.tolist())) > lim.torque:  # (4 numbers: Python's max beats two numpy reductions)
            return False
        Ft, Fn = self.robot.reaction_values(q, v, a)
        return Fn >= lim.normal_force and abs(Ft) <= lim.mu * Fn

    def _limit(self, rho, q, v, c, a, u, status, terms):
        """Where the IO law's torque or reaction is out of the limits, the QP's."""
        if self._feasible(q, v, a, u):
            return a, u, status
        return self._qp(rho, q, v, c, u, terms)

    def _limit_batch(self, rho, q, v, c, a, u, status):
        """Where the IO law's torque or reaction is out of the limits, the QP's (state by state)."""
        for i in range(rho.size):
            if not self._feasible(q[i], v[i], a[i], u[i]):
                a[i], u[i], status[i] = self._qp(float(rho[i]), q[i], v[i], c, u[i])
        return a, u, status

    #: the status of a state where the QP decided (a relaxation is added to it)
    QP_STATUS = "qp"

    def _qp(self, rho, q, v, c, u_io, terms=None):
        terms = self._io_terms(rho, q, v, c) if terms is None else terms
        M, h, Y, phi0 = terms[:4]
        X = np.linalg.solve(M, np.column_stack([B, h]))
        MinvB, Minvh = X[:, :NU], X[:, NU]
        D = Y @ MinvB
        b = phi0 - Y @ Minvh
        A, lo, hi, lo_relaxed = self._contact_constraints(q, v, MinvB, Minvh)
        H, f, x_lo, x_hi, A, lo, hi = self._problem(rho, q, v, c, terms, D, b, A, lo, hi)
        status = self.QP_STATUS
        for relax in ("", "normal-force margin dropped", "contact soft"):
            if relax == "normal-force margin dropped":
                lo[0] = lo_relaxed
            sol = solve_qp(H, f, x_lo, x_hi, A, lo, hi, soft=relax == "contact soft")
            if sol.ok:
                status = self.QP_STATUS if not relax else f"{self.QP_STATUS}: {relax}"
                break
        else:
            u = np.clip(u_io, -self.limits.torque, self.limits.torque)
            return MinvB @ u - Minvh, u, "clipped"
        u = sol.x[:NU]
        return MinvB @ u - Minvh, u, status

    def _contact_constraints(self, q, v, MinvB, Minvh):
        """The stance foot's rows ``lo <= A u <= hi`` (3, 4): ``F_n >= F_min``, ``F_t - mu F_n <= 0``,
        ``-F_t - mu F_n <= 0``; and the first row's lower bound without the margin (``F_n >= 0``)."""
        lim = self.limits
        Fu, F0 = self._contact_rows(q, v, MinvB, Minvh)
        A = np.empty((3, NU))
        A[0] = Fu[1]
        A[1] = Fu[0] - lim.mu * Fu[1]
        A[2] = -Fu[0] - lim.mu * Fu[1]
        lo = np.array([lim.normal_force - F0[1], -np.inf, -np.inf])
        hi = np.array([np.inf, -(F0[0] - lim.mu * F0[1]), F0[0] + lim.mu * F0[1]])
        return A, lo, hi, -F0[1]

    def _problem(self, rho, q, v, c, terms, D, b, A, lo, hi):
        """The QP ``min 1/2 x'Hx + f'x`` s.t. bounds on ``x`` and ``lo <= A x <= hi``, ``x = u``:
        the residual ``|D u + b|^2`` of the imposed output dynamics within the torque bound and the
        contact rows (a subclass may add variables after ``u`` and rows after the contact's)."""
        box = self.limits.torque
        return D.T @ D, D.T @ b, np.full(NU, -box), np.full(NU, box), A, lo, hi
