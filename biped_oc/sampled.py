"""The sampled-data loop: the controller as a robot runs it.

:func:`~biped_oc.simulation.simulate` with a sampled :class:`~biped_oc.simulation.Loop`
(``loop="sampled"``, ``"robot"`` or ``Loop(rate=, delay=, sensors=)``) walks here:

* **Ticks.** The controller runs at ``rate`` [Hz], at the times ``t0 + n dt``. At each tick it
  reads its sensors (:mod:`biped_oc.sensing`; without sensors, the exact state), computes a
  torque with its law at its phase ``rho = t_n - T_c`` (``T_c``: the tick at which it learnt
  of the step's touchdown), and that torque reaches the motors ``delay`` ticks later
  (zero-order hold: it is held until the next one arrives). The queue starts full with the
  first tick's torque (a controller that was already running).
* **The plant between ticks** is integrated by the classical RK4 method with steps of at most
  ``Loop.plant_step`` (the torque is constant there, so the plant is a smooth, non-stiff ODE:
  on the paper's robot one 1 ms step errs by 5e-9, two 0.5 ms steps by 3e-10; the tests check
  walks against ``Loop(plant_method="DOP853")``, scipy over every plant step at rtol 1e-11).
  The motors saturate at the world's torque bound; a :class:`~biped_oc.plants.Plant`'s joint
  friction acts there too.
* **Events** are watched at every plant step and located inside it by Brent's method on the
  RK4 step's length (the state at an event is the method's, not an interpolant's): the
  swing foot passing the stance foot, a scuff behind it, the hip too low, and the landing
  (the swing foot's downward crossing of the ground ahead of the stance foot). The landing's
  impact, its A2 check, the step record and the relabelling happen at the located instant;
  the torques held and queued are relabelled with the legs (a motor keeps its command:
  ``u+ = -u[::-1]``, the actuated block of ``R``); the controller learns of the touchdown at
  its next tick (a contact signal), starts its step there (its correction coefficients and
  the gait library's estimate from what it measured) and relabels its estimator.
* **The physical world's contact** is checked at every plant step's ends with the torque
  applied there: a normal force that is not positive or a reaction outside the friction
  cone is a fall. Not during a touchdown's transient: from a landing until the first torque
  the controller computed in the new step reaches the motors (at most ``delay + 1`` ticks),
  the motors hold commands made for the other stance (a swing leg braking for its landing,
  now pushing on the stance foot), and in the continuous loop the same transient lasts no
  time at all, in keeping with the rigid impact's instantaneous double support (assumption
  1); the landing's own A2 check still applies. Without that exemption the RABBIT designs
  would "slip" at every landing for 0.25 ms at 4 kHz as for 2 ms at 1 kHz: a fall that no
  control rate removes is the model's artefact, not the controller's.

The result is the same :class:`~biped_oc.simulation.SimulationResult`: step records from the
plant's landings, dense rows at the ticks (``u`` the applied torque, ``y`` the outputs the
controller computed, ``F`` the plant's ground reaction, ``q_hat``/``v_hat`` its estimate),
falls with their reasons, the loop in ``settings``.
"""

from __future__ import annotations

import math
import sys
from collections import deque

import numpy as np
import pinocchio as pin
from scipy.integrate import solve_ivp
from scipy.optimize import brentq

from .exceptions import BipedOCError, _Fall
from .model import NQ

_EVENT_XTOL = 1e-13
"""Tolerance of an event's location inside a plant step [s]."""


class _PlantODE:
    """The plant between two ticks: ``x' = (v, aba(q, v, tau + B friction(v)))`` with the joint
    torques ``tau = B u`` ``(5,)`` (:func:`_joint_torques`), RK4 steps, and its event coordinates
    and ground reaction, on one robot in one environment."""

    def __init__(self, robot, friction, method: str = "RK4", events=None):
        self.robot, self.friction = robot, friction
        self._events = robot.event_values if events is None else events
        self.f = self._vector_field(robot.model, robot._ws.data, friction)
        if method != "RK4":
            self.rk4 = self._scipy

    @staticmethod
    def _vector_field(model, data, friction):
        """``f(x, tau)`` ``(10,)``: ``(v, aba(q, v, tau + B friction(v)))`` (a closure: the plant's hot
        path, four calls per plant step)."""
        aba, concatenate = pin.aba, np.concatenate

        if friction is None:
            def f(x: np.ndarray, tau: np.ndarray) -> np.ndarray:
                v = x[NQ:]
                return concatenate((v, aba(model, data, x[:NQ], v, tau)))
        else:
            def f(x: np.ndarray, tau: np.ndarray) -> np.ndarray:
                v = x[NQ:]
                t = tau.copy()
                t[1:] += friction.torque(v)
                return concatenate((v, aba(model, data, x[:NQ], v, t)))
        return f

    def rk4(self, x: np.ndarray, tau: np.ndarray, h: float, k1: np.ndarray | None = None) -> np.ndarray:
        f = self.f
        k1 = f(x, tau) if k1 is None else k1
        h2 = 0.5 * h
        k2 = f(x + h2 * k1, tau)
        k3 = f(x + h2 * k2, tau)
        k4 = f(x + h * k3, tau)
        return x + (h / 6.0) * (k1 + 2.0 * (k2 + k3) + k4)

    def _scipy(self, x: np.ndarray, tau: np.ndarray, h: float, k1=None) -> np.ndarray:
        """The plant step by ``solve_ivp`` (DOP853, rtol 1e-11, atol 1e-12): the reference of
        ``Loop(plant_method="DOP853")`` (it stands in for :meth:`rk4`)."""
        if h <= 0.0:
            return x
        sol = solve_ivp(lambda _, y: self.f(y, tau), (0.0, h), x, method="DOP853", rtol=1e-11, atol=1e-12)
        return sol.y[:, -1]

    def events(self, x: np.ndarray) -> np.ndarray:
        """(swing foot along the ground, its height, the hip's height) [m] (on a terrain, the
        clearances)."""
        return self._events(x[:NQ])

    def reaction(self, x: np.ndarray, fx: np.ndarray) -> tuple[float, float]:
        """The ground reaction (tangential, normal) [N] at ``x`` with ``fx = f(x, tau)``."""
        return self.robot.reaction_values(x[:NQ], x[NQ:], fx[NQ:])

    def locate(self, x, tau, h, which: int, g0: float, g1: float):
        """The first zero of event coordinate ``which`` inside the step ``(0, h]`` from ``x``
        (``g0``, ``g1`` its values at both ends, of opposite signs): ``(s, x(s))``."""
        def g(s):
            return self.events(self.rk4(x, tau, s))[which] if s > 0 else g0

        s = h if g1 == 0.0 else brentq(g, 0.0, h, xtol=_EVENT_XTOL, rtol=4 * np.finfo(float).eps)
        return s, self.rk4(x, tau, s)


_UNACTUATED = np.zeros(1)


def _joint_torques(u: np.ndarray) -> np.ndarray:
    """``tau = B u`` ``(5,)``: the motors' torques on the joints (the stance ankle has none)."""
    return np.concatenate((_UNACTUATED, u))


def _relabel_torque(u: np.ndarray) -> np.ndarray:
    """A motor command across a touchdown: the legs swap, every motor keeps its torque
    (``tau+ = R^T tau``: ``u+ = -u[::-1]``)."""
    return -u[::-1]


_ROWS = ("t", "rho", "step", "q", "v", "u", "y", "F", "stance_foot", "slope", "q_hat", "v_hat")


class _Ticks:
    """The controller's side of a sampled loop, whatever integrates the plant (this module's RK4
    plant, or MuJoCo: :mod:`biped_oc.mujoco`): at each tick what it reads (its sensors' estimate
    or the exact state), the contact signal that starts its step (its correction coefficients,
    the gait library's estimate), its law, the queue of ``delay`` ticks, the motors' bound, and
    the decoupling check of its ticks; ``rows`` are the walk's dense rows (the plant adds them)."""

    def __init__(self, run, loop, x0: np.ndarray, impact_reset: bool = False, impact_ticks: int = 0):
        self.run, self.loop = run, loop
        self.impact_reset = impact_reset and loop.sensors is None
        self.impact_ticks, self.hold = impact_ticks, 0
        self.last = None
        self.base = run.controller
        self.est = None if loop.sensors is None else loop.sensors.estimator(loop.dt, x0[:NQ], x0[NQ:], self.base.robot)
        self.limit = run.world.torque_limit
        self.queue: deque = deque()
        self.seen, self.relabel = True, False  # the controller's step starts at this tick; its estimator must relabel
        self.transient, self.held = False, 0  # the touchdown's: torques of the last step still reaching the motors
        self.T_c, self.c, self.ctrl = 0.0, None, None
        self.lib: tuple = ([], [], [])  # what the controller measured over its step (the library's estimate)
        self.estimate = self.estimate_used = (0.0, 0.0)
        self.rows: list[tuple] = []  # one per tick, in the order of _ROWS
        self.ctrl_terms, self.ctrl_first, self.ctrl_c = [], 0, None  # its step's decoupling terms, first row
        self.passed = False  # the plant's: whether the swing foot passed the stance foot in this step
        self.n = 0

    def tick(self, t: float, x: np.ndarray, k: int):
        """The tick at ``t`` on the plant's state ``x`` ``(10,)`` in step ``k``: ``(u, rho, y, q_hat,
        v_hat)``, ``u`` the torque the motors apply until the next tick (saturated)."""
        run, base, est = self.run, self.base, self.est
        q, v = x[:NQ], x[NQ:]
        if est is None:
            qh, vh = q, v
        else:
            if self.relabel:
                est.touchdown()
                self.relabel = False
            qh, vh = est.measure(q, v)
        if self.seen:  # the contact signal: a new step for the controller
            if self.n > 0:
                self.check_decoupling()
                if base.library is not None:
                    rho_s, q_s, v_s = (np.array(a) for a in self.lib)
                    self.estimate = run.estimate(k, rho_s, q_s, v_s, q_s[-1], t)
            self.ctrl = run.reference(k, self.estimate)
            self.rho_limit = self.ctrl.step_time_limit
            self.estimate_used = self.estimate
            # a soft landing is not over at the contact signal: start on the model's impact map
            reset = self.impact_reset and self.n > 0
            v_c = self.base.robot.impact(*self.last).v if reset else vh
            self.T_c, self.c = t, self.ctrl.correction_coefficients(qh, v_c)
            if reset:
                self.v_hold, self.hold = v_c, self.impact_ticks
            self.ctrl_c, self.ctrl_terms, self.ctrl_first = self.c, [], len(self.rows)
            self.lib = ([], [], [])
            self.seen = False
        if self.hold > 0:  # the landing's transient: its velocities read as the model's impact map's
            vh = self.v_hold
            self.hold -= 1
        ctrl, rho = self.ctrl, t - self.T_c
        if rho > self.rho_limit:
            tail = "" if self.passed else ": the swing foot never passed the stance foot"
            raise _Fall(f"no landing within the time limit ({self.rho_limit:.3f} s){tail}", t)
        try:
            u_c, y, status, Y, M = ctrl._tick(rho, qh, vh, self.c)
        except BipedOCError as exc:
            raise _Fall(f"controller failed: {exc}", t) from exc
        self.ctrl_terms.append((Y, M))
        if base.library is not None:
            for a, value in zip(self.lib, (rho, qh, vh)):
                a.append(value)
        if self.n == 0:
            self.queue.extend([u_c] * self.loop.delay)
        self.queue.append(u_c)
        u = self.queue.popleft()
        self.transient = self.held > 0  # a torque computed before the last landing
        if self.transient:
            self.held -= 1
        limit = self.limit
        if limit is not None and max(map(abs, u.tolist())) > limit:  # (4 numbers: Python beats numpy here)
            u = np.clip(u, -limit, limit)
        if est is not None:
            est.applied(u)
        self.status = status
        self.last = (qh, vh)
        self.n += 1
        return u, rho, y, qh, vh

    def landed(self) -> None:
        """A landing of the plant: the queued torques are relabelled with the legs, and the
        controller learns of it at its next tick (the contact signal)."""
        self.queue = deque(_relabel_torque(w) for w in self.queue)
        self.seen = self.relabel = self.transient = True
        self.held = len(self.queue)

    def check_decoupling(self) -> None:
        """The decoupling matrices of the controller's ticks since its step began (the one-state
        check of :meth:`~biped_oc.controller.Controller.solve`, at once): a fall at the first whose
        condition number reaches ``COND_MAX``, the rows after it dropped."""
        if not self.ctrl_terms:
            return
        Ys, Ms = zip(*self.ctrl_terms)
        Y = Ys[0] if all(y is Ys[0] for y in Ys) else np.array(Ys)  # (one matrix for linear outputs)
        bad = self.ctrl.decoupling_bad_batch(Y, np.array(Ms))
        if not bad.size:
            return
        row = self.ctrl_first + int(bad[0])
        t, rho, q, v = (self.rows[row][_ROWS.index(k)] for k in ("t", "rho", "q_hat", "v_hat"))
        del self.rows[row + 1:]
        self.ctrl_terms = []
        try:
            self.ctrl.solve(self.ctrl.gait.check_phase(rho) if self.ctrl._state is None else rho, q, v,
                            c=self.ctrl_c)
        except BipedOCError as exc:  # the one-state check's own message
            raise _Fall(f"controller failed: {exc}", t) from exc
        raise _Fall("controller failed: the decoupling matrix Y M^-1 B is singular", t)

    def flush(self) -> None:
        """The dense rows into the run (one chunk)."""
        if not self.rows:
            return
        s = {k: np.array(col, dtype=int if k == "step" else float) for k, col in zip(_ROWS, zip(*self.rows))}
        self.run.append(s, 0.0, 0, None, 0.0)


class _Sampled:
    """One sampled walk on this module's plant (see the module docstring)."""

    def __init__(self, run, loop, steps: int):
        self.run, self.loop, self.steps = run, loop, steps
        self.dt = loop.dt
        self.nsub = max(1, math.ceil(self.dt / loop.plant_step - 1e-9))
        self.h = self.dt / self.nsub
        self.contact = run.world.contact
        self.mu = run.world.mu
        self.t_step = run.t
        self.ticks: _Ticks | None = None

    # ---------------------------------------------------------------- the plant's steps
    def _new_step(self, k: int):
        """The plant of step ``k`` and the per-step sample lists of its record."""
        self.k = k
        self.env, self.plant = self.run.environment(k)
        self.ode = _PlantODE(self.plant, self.run.plant.friction, self.loop.plant_method, self.run.events(self.plant))
        self.step_u, self.step_F, self.step_status = [], [], []
        self.passed = False
        if self.ticks is not None:
            self.ticks.passed = False

    def _check_contact(self, x, fx, t):
        """The physical world's contact at ``x`` with ``fx = f(x, u)`` (a fall at ``t`` if lost)."""
        check_reaction(self.ode.reaction(x, fx), self.mu, t)

    @property
    def transient(self) -> bool:
        return self.ticks.transient

    def _substep(self, x, tau, t, h, ev, k1=None):
        """One plant step of length ``h`` from (t, x) with joint torques ``tau`` (``k1 = f(x, tau)`` if known),
        events handled. Returns ``(x, ev, left)``: ``left`` the time of the step after a landing
        inside it, to be walked in the new stance (None: no landing)."""
        ode = self.ode
        if k1 is None:
            k1 = ode.f(x, tau)
            if self.contact and not self.transient:
                self._check_contact(x, k1, t)
        x1 = ode.rk4(x, tau, h, k1)
        if not math.isfinite(sum(x1.tolist())):  # (one number: NaN and inf propagate into the sum)
            raise _Fall("integrator failed: the plant's state is not finite", t + h)
        ev1 = ode.events(x1)
        if not self.passed:
            s_pass = s_scuff = None
            if ev1[0] >= 0.0 > ev[0]:
                s_pass, xp = ode.locate(x, tau, h, 0, ev[0], ev1[0])
            if ev1[1] < 0.0 <= ev[1] and (ev1[0] < 0.0 or s_pass is not None):
                s_scuff, x_scuff = ode.locate(x, tau, h, 1, ev[1], ev1[1])
            if s_scuff is not None and (s_pass is None or s_scuff < s_pass):
                from .terrain import scuff_reason

                raise _Fall(scuff_reason(ode._events, x_scuff[:NQ]), t + s_scuff)
            if s_pass is not None:
                evp = ode.events(xp)
                if evp[1] < 0:
                    raise _Fall("swing foot below the ground when it passes the stance foot", t + s_pass)
                self.passed = self.ticks.passed = True
                if ev1[1] <= 0.0:  # passed and came down within the same plant step
                    return self._land(xp, tau, t + s_pass, h - s_pass, evp)
        elif ev1[1] <= 0.0 < ev[1]:
            return self._land(x, tau, t, h, ev)
        if ev1[2] < self.run.hip_min:
            raise _Fall("hip too low (the robot collapses)", t + h)
        return x1, ev1, None

    def _land(self, x, tau, t, h, ev):
        """The landing inside the plant step (t, t + h] from x: located, impact, record; the
        plant of the next step. Returns (post-impact x, its events, time left of the step)."""
        ode = self.ode
        x1 = ode.rk4(x, tau, h)
        ev1 = ode.events(x1)
        if ev1[1] > 0.0:  # (the step split at the pass ends above the ground: no landing in it)
            return x1, ev1, None
        s, xm = ode.locate(x, tau, h, 1, ev[1], ev1[1])
        t_imp = t + s
        if ode.events(xm)[0] <= 0:
            raise _Fall("swing foot came down behind the stance foot", t_imp)
        self.ticks.check_decoupling()  # the controller's ticks of this step, before the landing is recorded
        qm, vm = xm[:NQ], xm[NQ:]
        samples = {"u": np.array(self.step_u).reshape(-1, 4), "F": np.array(self.step_F).reshape(-1, 2),
                   "status": self.step_status}
        imp = self.run.land(self.k, self.plant, self.env, self.t_step, t_imp, qm, vm, samples, self.ticks.estimate_used)
        self.t_step = t_imp
        if len(self.run.records) == self.steps:
            raise _Done
        self._new_step(self.k + 1)
        x_plus = np.r_[imp.q, imp.v]
        return x_plus, self.ode.events(x_plus), h - s

    # ---------------------------------------------------------------- the loop
    def walk(self, q, v, start_tolerance: float) -> None:
        run = self.run
        x = np.r_[q, v]
        self.ticks = _Ticks(run, self.loop, x)
        self._new_step(0)
        run.check_start(self.plant, q, start_tolerance)
        try:
            try:
                self._walk_ticks(x, run.t)
            finally:
                if not isinstance(sys.exc_info()[1], _Done):
                    self.ticks.check_decoupling()  # an earlier singular matrix is the fall
        except _Done:
            pass
        except _Fall as f:
            run.fall = f
        self.ticks.flush()

    def _walk_ticks(self, x, t0):
        run, dt, h, ticks = self.run, self.dt, self.h, self.ticks
        ev = self.ode.events(x)
        add = ticks.rows.append
        n = 0
        while True:
            t = t0 + n * dt
            u, rho, y, qh, vh = ticks.tick(t, x, self.k)
            tau = _joint_torques(u)
            k1 = self.ode.f(x, tau)
            F = self.ode.reaction(x, k1)
            add((t, rho, self.k, x[:NQ], x[NQ:], u, y, F, run.foot_w, self.env[0], qh, vh))
            self.step_u.append(u)
            self.step_F.append(F)
            self.step_status.append(ticks.status)
            if self.contact and not ticks.transient:
                check_reaction(F, self.mu, t)
            # the plant over the tick
            tt = t
            for j in range(self.nsub):
                x, ev, left = self._substep(x, tau, tt, h, ev, k1 if j == 0 else None)
                tt += h
                while left is not None:  # landed: the rest of this plant step in the new stance
                    u = _relabel_torque(u)
                    tau = _joint_torques(u)
                    ticks.landed()
                    x, ev, left = (x, ev, None) if left <= 0 else self._substep(x, tau, tt - left, left, ev)
            if self.contact and not ticks.transient:
                self._check_contact(x, self.ode.f(x, tau), t + dt)
            n += 1


def check_reaction(F, mu: float, t: float) -> None:
    """A fall at ``t`` if the ground reaction ``F`` (tangential, normal) [N] is not a contact's:
    a normal force that is not positive, or a reaction outside the friction cone ``mu``."""
    Ft, Fn = F
    if not Fn > 0:
        raise _Fall(f"normal ground force <= 0 ({Fn:.4g} N): the stance foot lifts off", t)
    if abs(Ft) > mu * Fn:
        raise _Fall(f"friction cone violated: |F_t/F_n| = {abs(Ft / Fn):.3f} > mu = {mu}", t)


class _Done(Exception):
    """The walk's last landing."""


def run_sampled(run, loop, q, v, steps: int, start_tolerance: float) -> None:
    """Walk ``steps`` steps of ``run`` (:class:`biped_oc.simulation._Run`) in the sampled ``loop``."""
    _Sampled(run, loop, steps).walk(q, v, start_tolerance)
