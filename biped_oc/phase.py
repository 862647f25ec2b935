"""Phase variables: the paper's time phase and a state phase tau(q).

The paper parameterizes the desired gait by time, ``rho = t - T_k`` (eq. 16): the reference
``q_d(rho)`` is a function of the time since the last landing, and the closed loop is the
augmented autonomous system (17). The classical HZD alternative parameterizes the same gait
by a monotonic function of the configuration. Here it is the angle of the hip about the
stance foot,

    theta(q) = q0 + atan2(l2 sin q1, l1 + l2 cos q1)      (shin l1, thigh l2),

normalized to ``tau = (theta - theta+) / (theta- - theta+)``: 0 at the gait's post-impact
state, 1 at its landing. The reference becomes ``q_d(tau(q))``, the same set in state space
(the gait re-expressed: ``q_d(tau(q_gait(rho))) = q_gait(rho)``), and its time derivatives
follow the actual motion of the hip:

    e = q - q_d(tau),   de = v - q_d'(tau) dtau,   dde = P a - c,
    dtau = tau_q v,     ddtau = tau_q a + v' tau_qq v,
    P = I - q_d' tau_q,  c = q_d'' dtau^2 + q_d' v' tau_qq v.

A slow or fast step then moves along the same path, and a landing-time shift does not take
the reference outside its design range. For the outputs of eq. (6) the relative degrees are
unchanged (1 in Case 2, 2 in Case 1) and the decoupling matrix becomes ``Y P M^-1 B`` with
``Y = H H_Tv`` (Case 2) or ``H H_Tp`` (Case 1): the controller checks its conditioning like
the time phase's. The closed loop no longer depends on rho (its Jacobian's rho column is zero);
the monodromy is computed by the same machinery and has one more structural zero.

Beyond the step (tau > 1: a late landing) the reference is the gait's extension re-expressed
by tau (the design's ``extension``); before it (tau < 0: a perturbed post-impact state) the
cubic Taylor polynomial of ``q_d`` at ``tau = 0``.
"""

from __future__ import annotations

import numpy as np

from .exceptions import GaitError
from .gait import Gait, _septic_hermite
from .model import NQ

_EYE = np.eye(NQ)
_EYE.flags.writeable = False
PHASES = ("time", "state")
"""Phase variables: ``"time"`` (the paper's rho) and ``"state"`` (tau(q), the hip angle)."""
LANDING_TOL = 1e-9
"""The nominal landing tau = 1 belongs to the step: a tau within this relative distance of 1
(tau(q) of the orbit's landing state rounds to 1 +- 1e-16) is evaluated on the gait's own last
interval, not on the extension's first, which joins it with another third derivative (C^2
only; the closed loop's Jacobians contain the third tau-derivative, so the monodromy at the landing needs the
step's own)."""
TAU_NODES = 400
"""Hermite nodes of the reference per unit of tau."""
JAC_BATCHES = 4
"""Sets of states whose batched error Jacobians a state phase keeps (:meth:`StatePhase.error_jacobians_batch`)."""


class HipAngle:
    """The angle of the hip about the stance foot from the vertical [rad], positive forward:
    ``theta(q) = q0 + phi(q1)``, ``phi(q1) = atan2(l2 sin q1, l1 + l2 cos q1)`` (shin l1, thigh l2 [m]),
    and its rate ``theta_q(q) v`` [rad/s]."""

    def __init__(self, l1: float, l2: float):
        self.l1, self.l2 = float(l1), float(l2)

    def phi(self, q1: float) -> tuple[float, float, float, float]:
        """phi(q1) and its first three derivatives."""
        l1, l2 = self.l1, self.l2
        s, c = np.sin(q1), np.cos(q1)
        D = l1 * l1 + l2 * l2 + 2 * l1 * l2 * c
        k = l1 * l2 * (l2 * l2 - l1 * l1)
        return (float(np.arctan2(l2 * s, l1 + l2 * c)), (l2 * l2 + l1 * l2 * c) / D, k * s / D**2,
                k * (c * D + 4 * l1 * l2 * s * s) / D**3)

    def theta(self, q) -> float:
        return float(q[0]) + self.phi(float(q[1]))[0]

    def theta_q(self, q) -> np.ndarray:
        """``d theta / dq``, shape ``(5,)``."""
        g = np.zeros(NQ)
        g[0], g[1] = 1.0, self.phi(float(q[1]))[1]
        return g

    def rate(self, q, v) -> float:
        """``d theta / dt = theta_q(q) v`` [rad/s]."""
        return float(self.theta_q(q) @ v)

    def rate_jacobian(self, q, v) -> np.ndarray:
        """``d rate / d(q, v)``, shape ``(10,)``."""
        g = np.zeros(2 * NQ)
        g[1] = self.phi(float(q[1]))[2] * float(v[1])
        g[NQ:] = self.theta_q(q)
        return g


class StatePhase:
    """The gait re-expressed by the hip-angle phase tau(q) (see the module docstring).

    Args:
        gait: the desired gait (its extension beyond T is re-expressed too).

    Raises:
        GaitError: the hip angle is not increasing along the gait (no phase variable).
    """

    def __init__(self, gait: Gait):
        self.gait = gait
        robot = gait.robot
        self.hip = HipAngle(robot.l_shin, robot.l_thigh)
        q0 = gait.evaluate(0.0)[0]
        qT = gait.evaluate(gait.T)[0]
        self.theta_plus, self.theta_minus = self.theta(q0), self.theta(qT)
        self.dtheta = self.theta_minus - self.theta_plus
        rho = np.linspace(0.0, gait.rho_max, 2001)
        q, v = gait.evaluate(rho)[:2]
        rate = np.array([self.hip.rate(qi, vi) for qi, vi in zip(q, v)])
        if not (self.dtheta > 0 and np.all(rate > 0)):
            raise GaitError(f"the hip angle about the stance foot does not increase along the gait (its least rate "
                            f"{rate.min():.3g} rad/s, range {self.dtheta:.3g} rad): it cannot be the phase variable")
        self._rho_of = (np.array([self.tau(qi) for qi in q]), rho)  # tau -> rho, a monotone table
        self.tau_max = float(self._rho_of[0][-1])
        self._build()

    # ------------------------------------------------------------------ theta(q) and its derivatives
    def theta(self, q) -> float:
        """Angle of the hip about the stance foot from the vertical [rad], positive forward."""
        return self.hip.theta(q)

    def tau(self, q) -> float:
        """The phase tau(q) (0 at the gait's post-impact state, 1 at its landing)."""
        return (self.theta(q) - self.theta_plus) / self.dtheta

    def tau_derivatives(self, q) -> tuple[float, np.ndarray, float, float]:
        """``(tau, tau_q (5,), tau_11, tau_111)``: tau depends on q0 linearly and on q1 through phi,
        so its Hessian has the single entry tau_11 = d^2 tau / dq1^2 (and likewise the third)."""
        phi, d1, d2, d3 = self.hip.phi(float(q[1]))
        g = np.zeros(NQ)
        g[0], g[1] = 1.0 / self.dtheta, d1 / self.dtheta
        return (float(q[0]) + phi - self.theta_plus) / self.dtheta, g, d2 / self.dtheta, d3 / self.dtheta

    # ------------------------------------------------------------------ the reference in tau
    def _rho(self, tau: float) -> float:
        """The gait's phase rho at which tau(q_gait(rho)) = tau (Newton from the table's guess)."""
        g = self.gait
        r = float(np.interp(tau, *self._rho_of))
        for _ in range(30):
            q, v = g.evaluate(r)[:2]
            t, tq, _, _ = self.tau_derivatives(q)
            step = (t - tau) / (tq @ v)
            r = min(max(r - step, 0.0), g.rho_max)
            if abs(step) < 1e-15 * max(1.0, r):
                break
        return r

    def gait_tau_derivatives(self, rho: float, side: str | None = None) -> tuple[np.ndarray, np.ndarray]:
        """Along the gait at rho: ``(q, v, a, j)`` ``(4, 5)`` and ``(tau, dtau, ddtau, dddtau)`` ``(4,)``.

        ``side`` (``"left"`` or ``"right"``): the jerk's one-sided limit, where the extension
        joins the step with another jerk (q, v, a are continuous there); None: as evaluated."""
        q, v, a, j = self.gait.evaluate(rho, order=3)
        if side is not None:
            ja = self.gait.actuated(rho, 3, right=side == "right")[3]
            j = np.r_[self.gait.robot.unactuated_jerk(q, v, a, ja), ja]
        t, tq, t11, t111 = self.tau_derivatives(q)
        v1, a1 = v[1], a[1]
        dtau = tq @ v
        ddtau = tq @ a + t11 * v1 * v1
        dddtau = tq @ j + 3 * t11 * v1 * a1 + t111 * v1**3
        return np.array([q, v, a, j]), np.array([t, dtau, ddtau, dddtau])

    def derivatives_at_rho(self, rho: float, side: str | None = None) -> np.ndarray:
        """``(4, 5)``: q_d and its first three tau-derivatives at the gait's phase rho (``side``:
        see :meth:`gait_tau_derivatives`)."""
        X, t = self.gait_tau_derivatives(rho, side)
        q, v, a, j = X
        _, d1, d2, d3 = t
        q1 = v / d1
        q2 = (a - q1 * d2) / d1**2
        q3 = (j - 3 * q2 * d1 * d2 - q1 * d3) / d1**3
        return np.array([q, q1, q2, q3])

    def _build(self):
        n = int(np.floor(self.tau_max * TAU_NODES))  # whole intervals only (the Hermite's are all h wide)
        self._h = 1.0 / TAU_NODES
        taus = np.arange(n + 1) * self._h
        self.tau_end = float(taus[-1])  # the table's end: tau_max less at most one interval
        rhos = [self._rho(t) for t in taus]
        end = TAU_NODES if n >= TAU_NODES else None  # the node tau = 1: the landing, where the extension starts
        self._end = end
        D = np.array([self.derivatives_at_rho(r) for r in rhos])  # (n+1, 4, 5)
        D_right = D.copy()  # the extension joins at T with its own third derivative (C^2 only): the
        if end is not None:  # interval before tau = 1 ends on the step's, the one after starts on the extension's
            D[end] = self.derivatives_at_rho(self.gait.T, "left")
            D_right[end] = self.derivatives_at_rho(self.gait.T, "right")
        self._table = _hermite_table(D, D_right, self._h)
        self._powers = np.arange(8.0)
        self._taylor0 = D[0]  # for tau < 0
        self._n = n
        self._split = self._stop_split(D, D_right)
        self._jac_batch = {}  # the states' bytes -> error_jacobians_batch of them (see there)

    def _stop_split(self, D, D_right):
        """The interval that holds the end of the hold extension's smooth stop (a second jerk
        jump, between nodes), as two Hermite pieces split there: ``(i, tau_s, left, right)``
        (each piece ``(width, start, table (1, 4, 8, 5))``), or None."""
        g = self.gait
        stop = g._stop
        if g.extension != "hold" or g.T + stop >= g.rho_max:
            return None
        rho_s = g.T + stop
        tau_s = self.tau(g.evaluate(rho_s)[0])
        i = int(tau_s / self._h)
        if i >= self._n or abs(tau_s - i * self._h) < 1e-12 or abs(tau_s - (i + 1) * self._h) < 1e-12:
            return None
        a, b = i * self._h, (i + 1) * self._h
        sl, sr = self.derivatives_at_rho(rho_s, "left"), self.derivatives_at_rho(rho_s, "right")
        left = _hermite_table(np.array([D_right[i], sl]), np.array([D_right[i], sl]), tau_s - a)
        right = _hermite_table(np.array([sr, D[i + 1]]), np.array([sr, D[i + 1]]), b - tau_s)
        return i, tau_s, (tau_s - a, a, left), (b - tau_s, tau_s, right)

    def reference(self, tau: float) -> np.ndarray:
        """``(4, 5)``: q_d, q_d', q_d'', q_d''' (derivatives in tau) at ``tau`` (no checks; tau is
        clamped to the table's end beyond it, and continued by the Taylor cubic below 0)."""
        if tau < 0.0:
            d = self._taylor0
            return np.array([d[0] + tau * (d[1] + tau * (d[2] / 2 + tau * d[3] / 6)),
                             d[1] + tau * (d[2] + tau * d[3] / 2), d[2] + tau * d[3], d[3]])
        s = min(tau, self.tau_end) / self._h
        if self._end is not None and abs(s - self._end) <= LANDING_TOL * self._end:
            i = self._end - 1  # the landing belongs to the step (see LANDING_TOL)
        else:
            i = min(int(s), self._n - 1)
        if self._split is not None and i == self._split[0]:
            width, start, table = self._split[2] if tau < self._split[1] else self._split[3]
            return ((min(tau, self.tau_end) - start) / width) ** self._powers @ table[0]
        return (s - i) ** self._powers @ self._table[i]

    def periodicity_residual(self) -> np.ndarray:
        """impact(x_d(tau = 1)) - x_d(tau = 0), ``(10,)``: the gait's orbit in its tau form."""
        robot = self.gait.robot
        out = []
        for tau in (0.0, 1.0):
            rho = self._rho(tau)
            _, t = self.gait_tau_derivatives(rho)
            R = self.reference(tau)
            out.append((R[0], R[1] * t[1]))
        (q0, v0), (q1, v1) = out
        imp = robot.impact(q1, v1)
        return np.r_[imp.q - q0, imp.v - v0]

    # ------------------------------------------------------------------ tracking errors
    def errors(self, q, v):
        """``(e, de, P, c, R, dtau, tq, t11)`` at (q, v): the position and velocity errors, the
        acceleration error ``dde = P a - c``, the reference R (4, 5) and phase terms."""
        tau, tq, t11, _ = self.tau_derivatives(q)
        R = self.reference(tau)
        dtau = tq @ v
        e = q - R[0]
        de = v - R[1] * dtau
        P = _EYE - R[1][:, None] * tq  # I - q_d' tau_q (the outer product)
        c = R[2] * dtau * dtau + R[1] * (t11 * v[1] * v[1])
        return e, de, P, c, R, dtau, tq, t11

    def error_jacobians(self, q, v, a):
        """Partials of (e, de, dde) w.r.t. (q, v, a): three tuples ``(d/dq, d/dv, d/da)``, each (5, 5)."""
        tau, tq, t11, t111 = self.tau_derivatives(q)
        R = self.reference(tau)
        d1, d2, d3 = R[1], R[2], R[3]
        dtau = tq @ v
        ddtau = tq @ a + t11 * v[1] * v[1]
        e1 = np.zeros(NQ)
        e1[1] = 1.0
        dtau_q = t11 * v[1] * e1  # d(tau_q v)/dq
        ddtau_q = t11 * a[1] * e1 + t111 * v[1] ** 2 * e1  # d(tau_q a + tau_11 v1^2)/dq
        P = np.eye(NQ) - np.outer(d1, tq)
        Z = np.zeros((NQ, NQ))
        e_x = (P, Z, Z)
        de_x = (-np.outer(d2 * dtau, tq) - np.outer(d1, dtau_q), P, Z)
        dde_q = (-np.outer(d3 * dtau**2, tq) - 2 * dtau * np.outer(d2, dtau_q) - np.outer(d2 * ddtau, tq)
                 - np.outer(d1, ddtau_q))
        dde_v = -2 * dtau * np.outer(d2, tq) - np.outer(d1, 2 * t11 * v[1] * e1)
        return e_x, de_x, (dde_q, dde_v, P)


    def error_jacobians_batch(self, q, v, a) -> np.ndarray:
        """:meth:`error_jacobians` at ``N`` states ``q, v, a (N, 5)``, stacked ``(3, 3, N, 5, 5)``
        ((e, de, dde) x (d/dq, d/dv, d/da)): each point's are exactly the one-point method's.

        The monodromy asks for them on an orbit grid's states for every candidate output function
        (they depend on the states, not on the outputs), so the batches of the last
        ``JAC_BATCHES`` sets of states are kept (a few grids: intervals, environments)."""
        key = (np.asarray(q, float).tobytes(), np.asarray(v, float).tobytes(), np.asarray(a, float).tobytes())
        kept = self._jac_batch  # read once: another thread may replace it (it is never changed in place)
        if key in kept:
            return kept[key]
        E = np.array([self.error_jacobians(qi, vi, ai) for qi, vi, ai in zip(q, v, a)])  # (N, 3, 3, 5, 5)
        E = np.ascontiguousarray(E.transpose(1, 2, 0, 3, 4))
        E.flags.writeable = False
        self._jac_batch = {**dict(list(kept.items())[-(JAC_BATCHES - 1):]), key: E}
        return E


def _hermite_table(left, right, h: float) -> np.ndarray:
    """``(N - 1, 4, 8, 5)``: per interval, the power coefficients (in the local variable in [0, 1])
    of q_d and its first three tau-derivatives, from node data ``(N, 4, 5)`` seen from the left
    and from the right of each node, nodes ``h`` apart."""
    tables = [_septic_hermite((left[:, :, k], right[:, :, k]), h) for k in range(NQ)]  # 4 x (N - 1, 8 - m)
    out = np.zeros((left.shape[0] - 1, 4, 8, NQ))
    for k in range(NQ):
        for m in range(4):
            out[:, m, : 8 - m, k] = tables[k][m] / h**m
    return out


def state_phase(gait: Gait) -> StatePhase:
    """The (cached) state phase of ``gait``."""
    cache = gait.__dict__.setdefault("_state_phase", {})
    if "phase" not in cache:
        cache["phase"] = StatePhase(gait)
    return cache["phase"]
