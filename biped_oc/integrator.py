"""Radau IIA (3 stages, order 5) with step-size control and exact event location.

The closed loop of the walking controller is stiff (Case 2: output poles at ``-K_p``, 40000
1/s in the paper) and its landings are the events that matter most. ``scipy``'s ``Radau``
spends most of a walk in its own Python bookkeeping (~180 us per step, measured by
``biped-oc bench``) and locates events on its order-3 dense output, so the landing state
is only as accurate as that interpolant. This integrator:

* solves the collocation equations with a simplified Newton iteration on the full
  ``(3n, 3n)`` matrix ``I - h A (x) J`` (one LAPACK LU per step; ``J`` is the analytic
  closed-loop Jacobian at the step's start), started from the previous step's
  collocation polynomial;
* controls the step with Hairer and Wanner's embedded error estimate
  ``err = (gamma/h I - J)^-1 (f(x0) + sum_i e_i Z_i / h)`` (Solving ODEs II, IV.8), the
  estimate scipy's Radau uses too;
* locates a terminal event by the collocation polynomial first, then refines it by
  re-taking the step with the secant-corrected length until the event function is zero,
  so the state at an event has the method's full order 5 (not the interpolant's 3).

It returns the fields of ``scipy.integrate.solve_ivp``'s result that the simulation reads
(``t``, ``y``, ``t_events``, ``y_events``, ``status``, ``message``, ``nfev``, ``njev``).
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np
from scipy.linalg.lapack import dgetrf, dgetrs

_S6 = np.sqrt(6.0)
C = np.array([(4 - _S6) / 10, (4 + _S6) / 10, 1.0])
A = np.array([
    [(88 - 7 * _S6) / 360, (296 - 169 * _S6) / 1800, (-2 + 3 * _S6) / 225],
    [(296 + 169 * _S6) / 1800, (88 + 7 * _S6) / 360, (-2 - 3 * _S6) / 225],
    [(16 - _S6) / 36, (16 + _S6) / 36, 1.0 / 9],
])
#: the real eigenvalue of A^-1 and the error-estimate weights (Hairer & Wanner IV.8)
GAMMA = 3.0 + 3.0 ** (2.0 / 3.0) - 3.0 ** (1.0 / 3.0)
E = np.array([-13.0 - 7.0 * _S6, -13.0 + 7.0 * _S6, -1.0]) / 3.0
#: the collocation polynomial: x(t0 + s h) = x0 + Z^T P [s, s^2, s^3]
P = np.array([[13 / 3 + 7 * _S6 / 3, -23 / 3 - 22 * _S6 / 3, 10 / 3 + 5 * _S6],
              [13 / 3 - 7 * _S6 / 3, -23 / 3 + 22 * _S6 / 3, 10 / 3 - 5 * _S6],
              [1 / 3, -8 / 3, 10 / 3]])
NEWTON_MAXITER = 7
MIN_FACTOR, MAX_FACTOR, SAFETY = 0.2, 8.0, 0.9
"""Step-size factors: bounds of one change and the safety factor (Hairer's RADAU5 defaults)."""
EVENT_ITER = 12
"""Most secant iterations of an event's location (on the polynomial, then by full steps)."""
JAC_REFRESH = 4
"""A fresh Jacobian after a step whose Newton iteration needed more than this many iterations
(else the last one serves: the closed loop's stiff part barely moves along a step, and the
typical 3 iterations come from its nonlinearity, which a fresh Jacobian does not remove)."""
STALL_STEPS, STALL_FRACTION = 1000, 1e-4
"""A stalled integration fails: when the last ``STALL_STEPS`` accepted steps together advanced
less than ``STALL_FRACTION`` of the span (and less than half of ``STALL_STEPS`` steps of the
caller's ``max_step``: steps it holds short are not a stall). A right-hand side that switches back and forth (a
contact mode or a constraint chattering) can hold the step near 1e-10 s without ever
underflowing, and would otherwise run for hours; a smooth walk step takes a few hundred steps."""


@dataclass
class Solution:
    """The part of ``solve_ivp``'s result that the simulation reads (plus counters)."""

    t: np.ndarray
    y: np.ndarray
    t_events: list
    y_events: list
    status: int
    message: str
    nfev: int = 0
    njev: int = 0
    nsteps: int = 0
    nrejected: int = 0
    f: np.ndarray | None = None  #: the right-hand side at the points of ``t`` (n, N)


class Radau5:
    """One integration of ``x' = f(t, x)`` with the Jacobian ``jac(t, x)`` (see the module docstring).

    Args:
        fun, jac: right-hand side ``f(t, x)`` ``(n,)`` and its Jacobian ``jac(t, x, f(t, x))`` ``(n, n)``.
        fun_batch: optional ``f`` at the three stages at once, ``(t (3,), X (3, n)) -> (3, n)``.
        rtol, atol: tolerances of the error estimate (a weighted RMS norm, as scipy's).
        max_step: largest step.
        first_step: the first step's length (default: 1e-4 of the span, at most 1e-4 s).
    """

    def __init__(self, fun, jac, rtol: float, atol: float, max_step: float = np.inf, first_step: float | None = None,
                 fun_batch=None):
        self.fun, self.jac = fun, jac
        self.fun_batch = fun_batch
        self.rtol, self.atol = float(rtol), float(atol)
        self.max_step = float(max_step)
        self.first_step = first_step
        self.newton_tol = max(10 * np.finfo(float).eps / self.rtol, min(0.03, self.rtol ** 0.5))
        self.nfev = self.njev = 0

    # ------------------------------------------------------------------ one step
    def _eye3n(self, n):
        if getattr(self, "_I3n", None) is None or self._I3n.shape[0] != 3 * n:
            self._I3n = np.eye(3 * n)
        return self._I3n

    def _f(self, t, x):
        self.nfev += 1
        return self.fun(t, x)

    def _newton(self, t, x, h, J, Z0, scale):
        n = x.size
        lu, piv, info = dgetrf(self._eye3n(n) - (h * A[:, None, :, None] * J[None, :, None, :]).reshape(3 * n, 3 * n))
        if info != 0:
            return None, None, 0
        Z = Z0.copy()
        hA = h * A
        tc = t + C * h
        rate, dz_old = None, None
        w = 1.0 / np.tile(scale, 3)
        for k in range(NEWTON_MAXITER):
            if self.fun_batch is not None:
                self.nfev += 3
                F = self.fun_batch(tc, x + Z)
            else:
                F = np.stack([self._f(tc[i], x + Z[i]) for i in range(3)])
            if not math.isfinite(F.sum()):
                return None, None, k + 1
            dZ = dgetrs(lu, piv, (hA @ F - Z).ravel())[0]
            Z += dZ.reshape(3, n)
            dZ *= w
            dz = math.sqrt(float(dZ @ dZ) / dZ.size)
            if dz_old is not None:
                rate = dz / dz_old
                # the second correction may be as large as the first (the closed loop's stiff part
                # is nonlinear: the first Newton step leaves an O(1) error that the next removes),
                # so it is judged only from the third iteration on; before, only real divergence
                diverging = rate >= 2.0 if k == 1 else (rate >= 1.0 or rate ** (NEWTON_MAXITER - k) / (1 - rate) * dz > self.newton_tol)
                if diverging:
                    return None, None, k + 1
            if dz == 0.0 or (rate is not None and rate < 1.0 and rate / (1 - rate) * dz < self.newton_tol):
                return Z, F, k + 1
            dz_old = dz
        return None, None, NEWTON_MAXITER

    def _step(self, t, x, h, fx, J, Z0):
        """One Radau step: (x_new, Z, error norm, Newton iterations, f at x_new) or None if Newton
        fails. The last stage is the step's end (stiffly accurate): its last Newton evaluation
        is f(x_new) to the Newton tolerance, and serves as the next step's f(x0)."""
        scale = self.atol + self.rtol * np.abs(x)
        Z, F, its = self._newton(t, x, h, J, Z0, scale)
        if Z is None:
            return None
        x_new = x + Z[2]
        lu, piv, info = dgetrf(GAMMA / h * np.eye(x.size) - J)
        err = dgetrs(lu, piv, fx + E @ Z / h)[0]
        err /= self.atol + self.rtol * np.maximum(np.abs(x), np.abs(x_new))
        return x_new, Z, math.sqrt(float(err @ err) / err.size), its, F[2]

    # ------------------------------------------------------------------ the integration
    def solve(self, t0: float, x0, t_end: float, events=(), stop=None) -> Solution:
        """Integrate from (t0, x0) to t_end or the first terminal event (``events``: functions
        ``g(t, x)`` with a ``direction`` attribute, as solve_ivp's; an event with a ``samples``
        attribute ``k > 0`` is also looked at on ``k`` interior points of each step's collocation
        polynomial, and a step inside which it dips through zero and back is retried shorter, so
        that the dip is found: a swing foot clipping a terrain's corner). ``stop(t, x, f)``, if given,
        is asked after every accepted step whether to end there (status 2: a condition the caller
        checks on its own, e.g. the robot leaving the ground)."""
        x = np.asarray(x0, dtype=float).copy()
        t = float(t0)
        ts, xs = [t], [x.copy()]
        g_old = [float(ev(t, x)) for ev in events]
        t_events, y_events = [np.zeros(0) for _ in events], [np.zeros((0, x.size)) for _ in events]
        h = min(self.first_step or min(1e-4, 1e-4 * (t_end - t0)), self.max_step, t_end - t0)
        fx = self._f(t, x)
        fs = [fx]
        J = self.jac(t, x, fx)
        self.njev += 1
        Q = None  # the last accepted step's collocation polynomial (for the Newton start)
        nsteps = nrej = 0
        status, message = 0, "the integration reached the end of the span"
        while t < t_end:
            h = min(h, t_end - t, self.max_step)
            Z0 = np.zeros((3, x.size)) if Q is None else (Q @ (np.vander(1.0 + C * h / h_prev, 4, increasing=True)[:, 1:].T)).T - (x - x_prev_step)
            out = self._step(t, x, h, fx, J, Z0)
            if out is None:  # Newton failed: a fresh Jacobian and a smaller step
                nrej += 1
                h *= 0.5
                J = self.jac(t, x, fx)
                self.njev += 1
                Q = None
                if h < 1e-14 * max(1.0, abs(t)):
                    status, message = -1, f"step size underflow at t = {t:.6g} (Newton does not converge)"
                    break
                continue
            x_new, Z, err, its, f_new = out
            safe = SAFETY * (2 * NEWTON_MAXITER + 1) / (2 * NEWTON_MAXITER + its)
            if not np.isfinite(err) or err > 1.0:
                nrej += 1
                h *= max(MIN_FACTOR, safe * (err if np.isfinite(err) else 1e6) ** -0.25)
                if h < 1e-14 * max(1.0, abs(t)):
                    status, message = -1, f"step size underflow at t = {t:.6g} (error estimate {err:.3g})"
                    break
                continue
            t_new = t + h
            # terminal events in this step: the earliest crossing in the right direction
            hit = None
            g_new = [float(ev(t_new, x_new)) for ev in events]
            cut = self._dip(events, t, h, x, Z, g_old, g_new)
            if cut is not None:  # an event dips through zero inside the step: end the step in the dip
                h *= cut
                continue
            for j, ev in enumerate(events):
                d = getattr(ev, "direction", 0.0)
                if (g_old[j] < 0 <= g_new[j] and d >= 0) or (g_old[j] > 0 >= g_new[j] and d <= 0):
                    if g_new[j] == 0 and g_old[j] == 0:
                        continue
                    theta = self._event_guess(ev, t, h, x, Z, g_old[j], g_new[j])
                    if hit is None or theta < hit[1]:
                        hit = (j, theta)
            if hit is not None:
                j, theta = hit
                te, xe, fe = self._refine(events[j], t, x, h, theta, fx, J, Z, g_old[j], g_new[j])
                ts.append(te)
                xs.append(xe)
                fs.append(fe)
                t_events[j] = np.array([te])
                y_events[j] = xe[None, :]
                status, message = 1, "a termination event occurred"
                nsteps += 1
                break
            nsteps += 1
            # accept
            Q = Z.T @ P
            x_prev_step, h_prev = x, h
            t, x = t_new, x_new
            ts.append(t)
            xs.append(x.copy())
            g_old = g_new
            fx = f_new
            fs.append(fx)
            # (steps held short by a small max_step are the caller's choice, not a stall)
            if len(ts) > STALL_STEPS and t - ts[-1 - STALL_STEPS] < min(STALL_FRACTION * (t_end - t0),
                                                                         0.5 * STALL_STEPS * self.max_step):
                status, message = -1, (f"the step size collapsed at t = {t:.6g}: the last {STALL_STEPS} steps advanced "
                                       f"{t - ts[-1 - STALL_STEPS]:.3g} in all (a right-hand side switching back and "
                                       "forth, e.g. a contact mode or a constraint chattering)")
                break
            if stop is not None and stop(t, x, fx):
                status, message = 2, "stopped by the caller's condition"
                break
            if its > JAC_REFRESH:  # slow convergence: a fresh Jacobian (else the last one serves)
                J = self.jac(t, x, fx)
                self.njev += 1
            h *= min(MAX_FACTOR, max(MIN_FACTOR, safe * max(err, 1e-10) ** -0.25))
            if not np.all(np.isfinite(x)):
                status, message = -1, f"non-finite state at t = {t:.6g}"
                break
        return Solution(np.array(ts), np.array(xs).T, t_events, y_events, status, message, self.nfev, self.njev,
                        nsteps, nrej, f=np.array(fs).T)

    @staticmethod
    def _dip(events, t, h, x, Z, g_old, g_new) -> float | None:
        """The first interior fraction of the step at which an event with ``samples`` has crossed
        zero in its direction while both ends are on the same side (None: no such dip)."""
        Q = None
        first = None
        for j, ev in enumerate(events):
            k = getattr(ev, "samples", 0)
            if not k or (g_old[j] > 0) != (g_new[j] > 0) or g_old[j] == 0:
                continue
            d = getattr(ev, "direction", 0.0)
            if (d < 0 and not g_old[j] > 0) or (d > 0 and not g_old[j] < 0):
                continue
            Q = Z.T @ P if Q is None else Q
            for i in range(1, k + 1):
                s = i / (k + 1)
                if first is not None and s >= first:
                    break
                g = float(ev(t + s * h, x + Q @ np.array([s, s * s, s ** 3])))
                if (g_old[j] > 0) != (g > 0):
                    first = s
                    break
        return first

    def _event_guess(self, ev, t, h, x, Z, g0, g1) -> float:
        """The event's fraction of the step on the collocation polynomial (secant iterations)."""
        Q = Z.T @ P

        def g(s):
            return float(ev(t + s * h, x + Q @ np.array([s, s * s, s ** 3])))

        a, b, ga, gb = 0.0, 1.0, g0, g1
        for _ in range(EVENT_ITER):
            s = b - gb * (b - a) / (gb - ga) if gb != ga else 0.5 * (a + b)
            s = min(max(s, a + 1e-3 * (b - a)), b - 1e-3 * (b - a))
            gs = g(s)
            if (gs < 0) == (ga < 0):
                a, ga = s, gs
            else:
                b, gb = s, gs
            if b - a < 1e-10:
                break
        return 0.5 * (a + b)

    def _refine(self, ev, t, x, h, theta, fx, J, Z, g0, g1):
        """The event by full steps: secant iterations on the step length from (t, x), each step
        started from the full step's collocation polynomial; the polynomial's point if a step fails."""
        Q = Z.T @ P
        lo, hi, glo, ghi = 0.0, h, g0, g1
        he = theta * h
        xe0 = x + Q @ np.array([theta, theta**2, theta**3])
        best = (t + he, xe0, self._f(t + he, xe0))
        for _ in range(EVENT_ITER):
            s = C * he / h
            out = self._step(t, x, he, fx, J, (Q @ np.vstack([s, s * s, s ** 3])).T)
            if out is None:
                break
            xe = out[0]
            ge = float(ev(t + he, xe))
            best = (t + he, xe, out[4])
            if abs(ge) <= 1e-13 * max(1.0, abs(g0)) or hi - lo <= 1e-14 * max(1.0, abs(t)):
                break
            if (ge < 0) == (glo < 0):
                lo, glo = he, ge
            else:
                hi, ghi = he, ge
            he_new = he - ge * (hi - lo) / (ghi - glo) if ghi != glo else 0.5 * (lo + hi)
            he = min(max(he_new, lo + 1e-6 * (hi - lo)), hi - 1e-6 * (hi - lo)) if hi > lo else he_new
        return best
