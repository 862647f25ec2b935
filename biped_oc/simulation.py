"""Hybrid closed-loop walking simulation (Section IV).

Each step integrates the single-support closed loop in the phase ``rho = t - T_k``
(eq. 16) from the post-impact state until the swing foot strikes the ground
(eq. 2: height zero while descending, ahead of the stance foot), applies the reset
map (impact + relabelling) and restarts the phase at 0.

* Integrator: the project's Radau IIA (implicit, order 5, L-stable; :mod:`biped_oc.integrator`)
  with the controller's analytic closed-loop Jacobian by default, events located to the
  method's full order; K_p = 40000 makes the closed loop stiff, so explicit methods need
  sub-millisecond steps (``biped-oc bench`` measures them against scipy's).
* Events: swing-foot strike and scuff (solve_ivp root finding, so strike times are
  exact to the root tolerance), hip too low.
* The world (:class:`World`): the paper's *ideal* world (stance foot glued to the ground,
  unlimited torque), or a *physical* one: unilateral contact with friction at the stance
  foot (a fall when the normal force is not positive or the reaction leaves the friction
  cone, checked on every integrator step) and motors that saturate at a torque bound. The
  landing's impact must satisfy A2 (no rebound, no slip) in both worlds.
* Disturbances: a horizontal force at the COM and the ground slope, each a number
  or a function of the step index. The controller uses its own (nominal) model and
  does not know the push or the slope; the plant does.
* A post-impact correction (a design option) is computed from the state at the start of
  each step and held for the step, like the phase.
* A fall ends the simulation with ``fell = True`` and ``fall_reason``; no exception.
"""

from __future__ import annotations

from dataclasses import dataclass, field
from typing import Callable

import numpy as np
from scipy.integrate import solve_ivp

from . import _validation as val
from .controller import Controller
from .exceptions import BipedOCError, StateError
from .library import estimate_environment
from .model import NQ, Biped

Schedule = float | Callable[[int], float]
_DENSE = ("t", "rho", "step", "q", "v", "u", "y", "stance_foot", "slope", "F")


@dataclass(frozen=True)
class World:
    """What the robot's surroundings enforce on the plant.

    Attributes:
        contact: unilateral contact with friction at the stance foot during single support:
            the robot falls when the normal force is not positive or ``|F_t| > mu F_n``.
            False: the stance foot is glued to the ground (the paper's assumption).
        torque_limit: the motors saturate at ``|u_i| <= torque_limit`` [N m]; None: unlimited.
        mu: the ground's friction coefficient (contact checks and the landing's A2 check).
    """

    contact: bool = False
    torque_limit: float | None = None
    mu: float = 0.7

    def __post_init__(self):
        if self.torque_limit is not None:
            object.__setattr__(self, "torque_limit", val.scalar(self.torque_limit, "torque limit [N m]", 0.0))
        object.__setattr__(self, "mu", val.scalar(self.mu, "friction coefficient mu", 0.0))

    @classmethod
    def ideal(cls, mu: float = 0.7) -> "World":
        """The paper's world: stance foot glued, unlimited torque (A2 still checked at landings)."""
        return cls(False, None, mu)

    @classmethod
    def physical(cls, torque_limit: float = 100.0, mu: float = 0.7) -> "World":
        """Unilateral contact with friction ``mu`` and motors bounded by ``torque_limit`` [N m]."""
        return cls(True, torque_limit, mu)

    @classmethod
    def of(cls, spec) -> "World":
        """A world from a :class:`World`, ``"ideal"``, ``"physical"`` or a :meth:`to_dict` record."""
        if isinstance(spec, World):
            return spec
        if spec == "ideal":
            return cls.ideal()
        if spec == "physical":
            return cls.physical()
        if isinstance(spec, dict):
            return cls(bool(spec["contact"]), spec.get("torque_limit"), spec.get("mu", 0.7))
        raise StateError(f"world must be 'ideal', 'physical' or a World, got {spec!r}")

    @property
    def name(self) -> str:
        return "ideal" if not self.contact and self.torque_limit is None else "physical"

    def label(self) -> str:
        """A one-line statement of the world, for every result that reports a number."""
        if self.name == "ideal":
            return "ideal world (stance foot glued, unlimited torque)"
        parts = ["unilateral contact, mu " + f"{self.mu:g}" if self.contact else "stance foot glued"]
        parts.append(f"|u| <= {self.torque_limit:g} N m" if self.torque_limit is not None else "unlimited torque")
        return f"physical world ({', '.join(parts)})"

    def to_dict(self) -> dict:
        return {"name": self.name, "contact": self.contact, "torque_limit": self.torque_limit, "mu": self.mu,
                "label": self.label()}


@dataclass
class StepRecord:
    """One completed step (all times absolute [s], states in the package's coordinates).

    Attributes:
        index: step number (0 for the first).
        t_start, t_impact, duration: start time, landing time, t_impact - t_start [s].
        q_minus, v_minus: state just before the impact ``(5,)``.
        q_plus, v_plus: state just after it, legs relabelled ``(5,)``.
        step_length: stance foot to swing foot along the ground at landing [m].
        speed: step_length / duration [m/s].
        impulse: impact impulse on the new stance foot (tangential, normal) [N s].
        peak_torque: max |u| during the step [N m].
        slope, force: environment of the step [rad], [N].
        stance_foot: world (x, z) of the stance foot during this step [m].
        min_normal_force: least normal ground force on the stance foot during the step [N].
        max_friction_ratio: largest |F_t / F_n| during the step.
        constrained: fraction of the step's samples where the constrained controller's QP
            was active (0 for the IO law).
        relaxed: samples where it had to relax a contact margin (see ConstrainedController).
        estimate: with a gait library (:meth:`Controller.adaptive`), the environment
            ``(F [N], slope [rad])`` whose reference the step walked on, estimated from the
            step before (:func:`biped_oc.library.estimate_environment`); None without one.
    """

    index: int
    t_start: float
    t_impact: float
    duration: float
    q_minus: np.ndarray
    v_minus: np.ndarray
    q_plus: np.ndarray
    v_plus: np.ndarray
    step_length: float
    speed: float
    impulse: np.ndarray
    peak_torque: float
    slope: float
    force: float
    stance_foot: np.ndarray
    min_normal_force: float = float("nan")
    max_friction_ratio: float = float("nan")
    constrained: float = 0.0
    relaxed: int = 0
    estimate: tuple | None = None


@dataclass
class SimulationResult:
    """Outcome of :func:`simulate`: per-step records and dense trajectories.

    Dense arrays (one row per integrator step): ``t`` (N,) [s], ``rho`` (N,) [s],
    ``step`` (N,) step index, ``q``, ``v`` (N, 5), ``u`` (N, 4) [N m], ``y`` (N, 4),
    ``stance_foot`` (N, 2) world position of the stance foot [m], ``slope`` (N,) [rad],
    ``F`` (N, 2) the plant's ground reaction on the stance foot (tangential, normal) [N].
    """

    fell: bool
    fall_reason: str | None
    fall_time: float | None
    steps: list[StepRecord]
    t: np.ndarray
    rho: np.ndarray
    step: np.ndarray
    q: np.ndarray
    v: np.ndarray
    u: np.ndarray
    y: np.ndarray
    stance_foot: np.ndarray
    slope: np.ndarray
    settings: dict = field(default_factory=dict)
    F: np.ndarray = field(default_factory=lambda: np.zeros((0, 2)))

    @property
    def peak_torque(self) -> float:
        return float(np.max(np.abs(self.u))) if self.u.size else 0.0

    def speeds(self) -> np.ndarray:
        return np.array([s.speed for s in self.steps])

    def select(self, mask) -> "SimulationResult":
        """The same result with only the dense samples where ``mask`` ``(N,)`` is true (all step records kept)."""
        dense = {k: getattr(self, k)[mask] for k in _DENSE}
        return SimulationResult(self.fell, self.fall_reason, self.fall_time, self.steps, settings=self.settings, **dense)

    def post_impact_states(self) -> np.ndarray:
        """``(n_steps, 10)`` post-impact states (q+, v+)."""
        return np.array([np.r_[s.q_plus, s.v_plus] for s in self.steps])

    def save(self, path) -> None:
        """Write an NPZ file (no pickle) that :func:`load_result` and the viewer read."""
        from .io import versions, write_npz_atomic
        import json

        rec = {k: np.array([getattr(s, k) for s in self.steps]) for k in StepRecord.__dataclass_fields__ if k != "estimate"}
        rec["estimate"] = np.array([(np.nan, np.nan) if s.estimate is None else s.estimate for s in self.steps]).reshape(-1, 2)
        meta = {"fell": self.fell, "fall_reason": self.fall_reason, "fall_time": self.fall_time,
                "settings": self.settings, "versions": versions()}
        write_npz_atomic(
            path, **{k: getattr(self, k) for k in _DENSE},
            meta=np.array(json.dumps(meta, default=str)),
            **{f"step_{k}": v for k, v in rec.items()},
        )


def load_result(path) -> SimulationResult:
    """Read a file written by :meth:`SimulationResult.save`."""
    import json

    from .io import read_npz

    from .exceptions import FileFormatError

    d = read_npz(path, "simulation result")
    try:
        meta = json.loads(str(d["meta"]))
        if not isinstance(meta, dict):
            raise TypeError(f"its meta record is a JSON {type(meta).__name__}, not an object")
        n = d["step_index"].size
        fields = [k for k in StepRecord.__dataclass_fields__ if f"step_{k}" in d]  # older files lack the newer fields
        steps = [StepRecord(**{k: (d[f"step_{k}"][i] if d[f"step_{k}"].ndim > 1 else d[f"step_{k}"][i].item())
                               for k in fields}) for i in range(n)]
        for s in steps:  # no library: stored as NaN
            if s.estimate is not None:
                s.estimate = None if np.isnan(s.estimate).all() else tuple(float(x) for x in s.estimate)
    except (KeyError, TypeError, ValueError, json.JSONDecodeError) as exc:
        raise FileFormatError(f"{path} is not a biped_oc simulation result ({type(exc).__name__}: {exc})") from exc
    try:
        return SimulationResult(meta["fell"], meta["fall_reason"], meta["fall_time"], steps, d["t"], d["rho"], d["step"],
                                d["q"], d["v"], d["u"], d["y"], d["stance_foot"], d["slope"], meta.get("settings", {}),
                                d.get("F", np.full((d["t"].size, 2), np.nan)))
    except KeyError as exc:
        raise FileFormatError(f"{path} is not a biped_oc simulation result (no {exc})") from exc


def _schedule(s: Schedule, name: str, lo: float, hi: float) -> Callable[[int], float]:
    """A schedule from a number (checked against the open interval (lo, hi) now) or a function
    of the step index (a value out of range at some step is then a reported fall)."""
    if callable(s):
        return s
    v = val.scalar(s, name, lo, hi)
    return lambda k: v


METHODS = ("Radau5", "Radau", "BDF", "LSODA", "DOP853", "RK45", "RK23")


class _Fall(Exception):
    def __init__(self, reason: str, t: float):
        super().__init__(reason)
        self.reason, self.t = reason, t


class _StepIntegrator:
    """Integrates one single-support phase of the closed loop on a given plant."""

    def __init__(self, controller: Controller, plant: Biped, world: World, opts: dict, c):
        self.ctrl, self.plant, self.world, self.o, self.c = controller, plant, world, opts, c
        self.same_force = plant.force == controller.robot.force
        self.limit = world.torque_limit
        self.last_rho = 0.0
        self._last_event_x = self._last_event = None

    def plant_acceleration(self, q, v, a, u):
        """The plant's acceleration under the controller's torque ``u`` (whose model gave ``a``)."""
        if self.limit is not None and max(u.max(), -u.min()) > self.limit:
            return self.plant.aba(q, v, np.clip(u, -self.limit, self.limit))
        return a if self.same_force else self.plant.aba(q, v, u)

    def accel(self, rho, q, v, check: bool = False):
        """The plant's acceleration, the applied torque and the controller's solution (samples)."""
        self.last_rho = rho
        cl = self.ctrl._solve(float(rho), q, v, self.c, check)
        return self.plant_acceleration(q, v, cl.a, cl.u), self.applied(cl.u), cl

    def applied(self, u):
        """The torque the plant's motors apply for the controller's ``u`` (clipped to the world's bound)."""
        return u if self.limit is None else np.clip(u, -self.limit, self.limit)

    def rhs(self, rho, x):
        self.last_rho = rho
        q, v = x[:NQ], x[NQ:]
        a, u = self.ctrl._law(float(rho), q, v, self.c, False)[:2]
        return np.concatenate((v, self.plant_acceleration(q, v, a, u)))

    def contact_lost(self, rho, x, fx) -> bool:
        """Whether the stance foot has left the ground or slips at (x, fx): the step ends there
        (the path check then reports the fall at its first sample)."""
        Ft, Fn = self.plant.reaction(x[:NQ], x[NQ:], fx[NQ:])
        return not (Fn > 0 and abs(Ft) <= self.world.mu * Fn)

    def rhs_batch(self, rho, X):
        """:meth:`rhs` at the integrator's three stages at once, ``(3, 10)``."""
        self.last_rho = float(rho[0])
        q, v = X[:, :NQ], X[:, NQ:]
        a, u, _ = self.ctrl._law_batch(rho, q, v, self.c)
        if self.limit is not None or not self.same_force:
            a = np.array([self.plant_acceleration(q[i], v[i], a[i], u[i]) for i in range(rho.size)])
        return np.concatenate((v, a), axis=1)

    def jac(self, rho, x, fx=None):
        """The closed loop's Jacobian: analytic for the IO law; by forward differences where the
        constrained controller's QP is active (there the IO law's Jacobian is wrong, and a stiff
        direction it claims would stall the Newton iterations)."""
        q, v = x[:NQ], x[NQ:]
        if fx is not None and self.same_force and self.limit is None and not hasattr(self.ctrl, "limits"):
            a, status = fx[NQ:], "io"  # the IO law on its own model: fx holds its acceleration
        else:
            a, u, status = self.ctrl._law(float(rho), q, v, self.c, False)[:3]
            if self.limit is not None and np.max(np.abs(u)) > self.limit:
                status = "saturated"  # the plant clips the torque: the IO law's Jacobian is wrong
        if status != "io":
            from .numdiff import forward_jacobian

            f0 = np.concatenate((v, self.plant_acceleration(q, v, a, u))) if fx is None else fx
            return forward_jacobian(lambda xx: self.rhs(rho, xx), x, 1e-7 * max(1.0, float(np.max(np.abs(x)))), f0=f0)
        da, _ = self.ctrl.acceleration_jacobian(rho, q, v, a=a, c=self.c)
        J = np.zeros((2 * NQ, 2 * NQ))
        J[:NQ, NQ:] = np.eye(NQ)
        J[NQ:] = da[:, 1:11]
        return J

    # events -------------------------------------------------------------
    def event_coordinates(self, x):
        """(foot along the ground, foot height, hip height), remembered for the last state (the
        three event functions are evaluated at the same states)."""
        if self._last_event_x is None or not np.array_equal(x, self._last_event_x):
            self._last_event_x, self._last_event = np.array(x), self.plant.event_coordinates(x[:NQ])
        return self._last_event

    def run(self, x0, rho0, rho1, events):
        if self.o["method"] == "Radau5":  # the project's own (biped_oc.integrator)
            from .integrator import Radau5

            stop = self.contact_lost if self.world.contact else None
            sol = Radau5(self.rhs, self.jac, self.o["rtol"], self.o["atol"], self.o["max_step"],
                         fun_batch=self.rhs_batch).solve(rho0, x0, rho1, events, stop=stop)
            if sol.status == -1:
                raise _Fall(f"integrator failed: {sol.message}", float(sol.t[-1]))
            return sol
        kw = {"jac": lambda r, x: self.jac(r, x)} if self.o["method"] in ("Radau", "BDF", "LSODA") else {}
        sol = solve_ivp(self.rhs, (rho0, rho1), x0, method=self.o["method"], rtol=self.o["rtol"], atol=self.o["atol"],
                        events=events, max_step=self.o["max_step"], **kw)
        if sol.status == -1:
            raise _Fall(f"integrator failed: {sol.message}", float(sol.t[-1]))
        return sol


def simulate(controller: Controller, q0, v0, steps: int = 15, *, world: World | str = "ideal", force: Schedule = 0.0,
             slope: Schedule = 0.0, method: str = "Radau5", rtol: float = 2e-7, atol: float = 2e-8,
             max_step: float = np.inf, hip_min: float | None = None, start_tolerance: float = 0.03,
             callback: Callable[[StepRecord], None] | None = None, t0: float = 0.0,
             stance_foot=(0.0, 0.0)) -> SimulationResult:
    """Simulate the hybrid closed loop for ``steps`` steps from the post-impact state (q0, v0).

    Args:
        controller: the :class:`~biped_oc.controller.Controller` (its robot is the nominal model).
        q0, v0: initial state at phase 0, shape ``(5,)`` [rad], [rad/s].
        steps: number of steps to complete.
        world: the plant's :class:`World`: ``"ideal"`` (default, the paper's: stance foot
            glued, unlimited torque), ``"physical"`` (unilateral contact with mu 0.7, |u| <=
            100 N m) or a ``World(...)``.
        force: COM push [N]: a number or a function of the step index.
        slope: ground slope [rad]: a number or a function of the step index.
        method: ``"Radau5"`` (default: the project's Radau IIA, :mod:`biped_oc.integrator`, with
            events located by full steps) or a ``solve_ivp`` method ("Radau", "BDF", "LSODA",
            "DOP853", "RK45"); ``biped-oc bench`` compares them.
        rtol, atol: integrator tolerances (the default 2e-7 / 2e-8 gives the IO law's landing
            states within 5e-9 relative and its landing times within 2e-9 s of a run at 1e-12
            over a 15-step walk; the QP's switching limits the constrained controller's to
            ~1e-6 at any tolerance; measured by
            ``biped-oc bench``).
        max_step: largest integrator step [s].
        hip_min: fall when the hip's height over the ground drops below this [m]
            (default 0.55 leg length).
        start_tolerance: how far below the ground the trailing (lifting) foot may start [m].
            Initial errors off the post-impact set move it: the Fig. 2 errors put it
            1.2 cm under the ground in this package's coordinates.
        t0: absolute start time [s]; stance_foot: world (x, z) of the initial stance foot [m].
        callback: called with each completed :class:`StepRecord` (progress display).

    With a gait library on the controller (:meth:`Controller.adaptive`) each step tracks the
    library's reference for the environment estimated from the step before (the first step:
    no force, flat ground), :mod:`biped_oc.library`.

    Returns:
        :class:`SimulationResult` (``fell`` and ``fall_reason`` say whether and why it fell).
    """
    base = controller.robot
    world = World.of(world)
    q = val.vector(q0, NQ, "q0")
    v = val.vector(v0, NQ, "v0")
    steps = val.integer(steps, "steps", 1)
    from .model import MAX_FORCE, MAX_SLOPE

    force_of = _schedule(force, "force [N]", -MAX_FORCE, MAX_FORCE)
    slope_of = _schedule(slope, "slope [rad]", -MAX_SLOPE, MAX_SLOPE)
    hip_min = 0.55 * base.leg_length if hip_min is None else val.scalar(hip_min, "hip_min [m]", -base.leg_length,
                                                                          2 * base.leg_length)
    if method not in METHODS and not isinstance(method, type):
        raise StateError(f"method must be one of {METHODS} (or a scipy OdeSolver class), got {method!r}")
    if max_step != np.inf:
        max_step = val.scalar(max_step, "max_step [s]", 0.0)
    if callback is not None and not callable(callback):
        raise StateError(f"callback must be callable (it gets each StepRecord), got {callback!r}")
    opts = {"method": method, "rtol": val.scalar(rtol, "rtol", 0.0), "atol": val.scalar(atol, "atol", 0.0),
            "max_step": max_step}
    settings = dict(opts, world=world.to_dict(), steps=steps, hip_min=hip_min, q0=q.tolist(), v0=v.tolist(),
                    force=None if callable(force) else force, slope=None if callable(slope) else slope,
                    outputs=getattr(controller.outputs, "to_dict", lambda: repr(controller.outputs))(),
                    Kp=controller.Kp.tolist(), Kd=controller.Kd.tolist(), gait=controller.gait.digest(),
                    robot=base.identity(), library=None if controller.library is None else controller.library.summary())
    plants: dict = {}
    rec, dense = [], {k: [] for k in _DENSE}
    t, foot_w = float(t0), np.asarray(stance_foot, dtype=float)
    fall = None
    library = controller.library
    estimate = (0.0, 0.0)
    for k in range(steps):
        env = (slope_of(k), force_of(k))
        if env not in plants:
            try:
                plants[env] = base.with_environment(slope=env[0], force=env[1])
            except BipedOCError as exc:
                fall = _Fall(f"invalid environment at step {k}: {exc}", t)
                break
        plant = plants[env]
        if k == 0:
            plant.check_state(q, foot_tolerance=start_tolerance, what="initial state")
        try:
            ctrl = controller if library is None else controller.with_gait(library.reference(*estimate))
        except BipedOCError as exc:
            fall = _Fall(f"no reference for the estimated environment at step {k}: {exc}", t)
            break
        integ = _StepIntegrator(ctrl, plant, world, opts, ctrl.correction_coefficients(q, v))
        try:
            x_minus, rho_imp, samples = _one_step(integ, np.r_[q, v], hip_min)
        except _Fall as f:
            fall, samples = f, getattr(f, "samples", None)
        if samples is not None:
            _append(dense, samples, t, k, foot_w, env[0])
        if fall is not None:
            fall.t += t
            break
        qm, vm = x_minus[:NQ], x_minus[NQ:]
        imp = plant.impact(qm, vm)
        bad = imp.a2_violations(world.mu)
        foot_g = plant.swing_foot_ground(qm, vm)
        if bad:
            fall = _Fall("A2 violated at landing: " + "; ".join(bad), t + rho_imp)
            break
        p_sw = plant.points(qm)["swing_foot"]
        rec.append(StepRecord(
            index=k, t_start=t, t_impact=t + rho_imp, duration=rho_imp, q_minus=qm, v_minus=vm, q_plus=imp.q,
            v_plus=imp.v, step_length=float(foot_g[0]), speed=float(foot_g[0] / rho_imp), impulse=imp.impulse,
            peak_torque=float(np.max(np.abs(samples["u"]))), slope=env[0], force=env[1], stance_foot=foot_w.copy(),
            **_contact_summary(samples), estimate=None if library is None else estimate,
        ))
        if callback is not None:
            callback(rec[-1])
        if library is not None:
            try:
                estimate = estimate_environment(base, samples["rho"], samples["q"], samples["v"], qm)
            except BipedOCError as exc:  # the step was walked; the next one has no reference
                fall = _Fall(f"the environment could not be estimated from step {k}: {exc}", t + rho_imp)
                break
        t += rho_imp
        foot_w = foot_w + p_sw
        q, v = imp.q, imp.v
    arrays = {}
    for key, width in (("q", NQ), ("v", NQ), ("u", 4), ("y", 4), ("stance_foot", 2), ("F", 2)):
        arrays[key] = np.vstack(dense[key]) if dense[key] else np.zeros((0, width))
    for key in ("t", "rho", "step", "slope"):
        arrays[key] = np.concatenate(dense[key]) if dense[key] else np.zeros(0)
    arrays["step"] = arrays["step"].astype(int)
    return SimulationResult(
        fell=fall is not None, fall_reason=None if fall is None else fall.reason,
        fall_time=None if fall is None else float(fall.t), steps=rec, settings=settings, **arrays,
    )


def _one_step(integ: _StepIntegrator, x0, hip_min):
    """Integrate one SSP. Returns (pre-impact state, impact phase, dense samples)."""
    T_lim = integ.ctrl.step_time_limit

    def scuff(r, x):
        return integ.event_coordinates(x)[1]

    scuff.terminal, scuff.direction = True, -1.0

    def passed(r, x):
        return integ.event_coordinates(x)[0]

    passed.terminal, passed.direction = True, 1.0

    def hip(r, x):
        return integ.event_coordinates(x)[2] - hip_min

    hip.terminal, hip.direction = True, -1.0

    chunks = []
    try:
        # phase A: swing foot behind the stance foot (the trailing foot starts on the ground)
        solA = integ.run(x0, 0.0, T_lim, [scuff, passed, hip])
        chunks.append(solA)
        _contact_stop(integ, solA, chunks)
        if solA.t_events[0].size:
            raise _Fall("swing foot scuffed the ground behind the stance foot", float(solA.t_events[0][0]))
        if solA.t_events[2].size:
            raise _Fall("hip too low (the robot collapses)", float(solA.t_events[2][0]))
        if not solA.t_events[1].size:
            raise _Fall(f"no landing within the time limit ({T_lim:.3f} s): the swing foot never passed the stance foot", T_lim)
        rA = float(solA.t_events[1][0])
        if integ.event_coordinates(solA.y_events[1][0])[1] < 0:
            raise _Fall("swing foot below the ground when it passes the stance foot", rA)
        # phase B: swing foot ahead: the first downward crossing of the ground is the landing
        solB = integ.run(solA.y_events[1][0], rA, T_lim, [scuff, hip])
        chunks.append(solB)
        _contact_stop(integ, solB, chunks)
        if solB.t_events[1].size:
            raise _Fall("hip too low (the robot collapses)", float(solB.t_events[1][0]))
        if not solB.t_events[0].size:
            raise _Fall(f"no landing within the time limit ({T_lim:.3f} s)", T_lim)
        r_imp = float(solB.t_events[0][0])
        x_minus = solB.y_events[0][0]
        if integ.event_coordinates(x_minus)[0] <= 0:
            raise _Fall("swing foot came down behind the stance foot", r_imp)
    except _Fall as f:
        f.samples = _safe_samples(integ, chunks, cut=f.t)
        raise
    except BipedOCError as exc:  # singular decoupling matrix etc., raised inside the integrator
        f = _Fall(f"controller failed: {exc}", float(integ.last_rho))
        f.samples = _safe_samples(integ, chunks, cut=f.t)
        raise f from exc
    samples = _samples(integ, chunks, end=(r_imp, x_minus))
    if integ.world.contact:
        _check_path(integ, samples)
    return x_minus, r_imp, samples


def _contact_stop(integ: _StepIntegrator, sol, chunks) -> None:
    """A step the integrator ended because the stance foot lost the ground: the fall, found by
    the path check on the samples so far (raises _Fall)."""
    if getattr(sol, "status", 0) != 2:
        return
    _check_path(integ, _samples(integ, chunks))
    raise _Fall("the stance foot lost the ground", float(sol.t[-1]))


def _safe_samples(integ: _StepIntegrator, chunks, cut=None):
    """:func:`_samples` of a failed step: the samples up to a controller failure, if any."""
    if not chunks:
        return None
    try:
        return _samples(integ, chunks, cut=cut)
    except _Fall as f:
        return f.samples


def _samples(integ: _StepIntegrator, chunks, end=None, cut=None):
    """Integrator step points of the phase chunks with torques, outputs and ground forces.

    Raises _Fall (with the samples before it) when the decoupling matrix is singular at one.
    """
    rho = np.concatenate([c.t for c in chunks])
    X = np.hstack([c.y for c in chunks]).T
    if end is not None:  # scipy's solutions end before the event; the project's include it (a duplicate)
        rho, X = np.r_[rho, end[0]], np.vstack([X, end[1]])
    if cut is not None:
        keep = rho <= cut
        rho, X = rho[keep], X[keep]
    _, idx = np.unique(rho, return_index=True)
    rho, X = rho[idx], X[idx]
    n_batch = 0  # samples taken from the controller's batch (all at once), then one by one (checked)
    if integ.ctrl.batched and rho.size:
        try:
            ab, ub, yb, sb, n_batch = integ.ctrl.closed_loop_batch(rho, X[:, :NQ], X[:, NQ:], integ.c)
        except BipedOCError:  # one by one: the failing sample says where
            n_batch = 0
    u, y, F, status = [], [], [], []
    for i, (r, x) in enumerate(zip(rho, X)):
        q, v = x[:NQ], x[NQ:]
        if i < n_batch:
            a, uu, yy, st = integ.plant_acceleration(q, v, ab[i], ub[i]), integ.applied(ub[i]), yb[i], sb[i]
        else:
            try:
                a, uu, cl = integ.accel(r, q, v, check=True)
            except BipedOCError as exc:
                f = _Fall(f"controller failed: {exc}", float(r))
                f.samples = None if i == 0 else {"rho": rho[:i], "q": X[:i, :NQ], "v": X[:i, NQ:], "u": np.array(u),
                                                 "y": np.array(y), "F": np.array(F), "status": status}
                raise f from exc
            yy, st = cl.y, cl.status
        u.append(uu)
        y.append(yy)
        F.append(integ.plant.reaction(q, v, a))
        status.append(st)
    return {"rho": rho, "q": X[:, :NQ], "v": X[:, NQ:], "u": np.array(u), "y": np.array(y), "F": np.array(F),
            "status": status}


def _contact_summary(s) -> dict:
    """The step record's contact and constraint measures from the step's samples."""
    Fn, Ft = s["F"][:, 1], s["F"][:, 0]
    with np.errstate(divide="ignore", invalid="ignore"):
        ratio = np.where(Fn > 0, np.abs(Ft) / np.where(Fn > 0, Fn, 1.0), np.inf)
    st = s["status"]
    return {"min_normal_force": float(np.min(Fn)), "max_friction_ratio": float(np.max(ratio)),
            "constrained": float(np.mean([x != "io" for x in st])) if st else 0.0,
            "relaxed": int(sum(x.startswith("qp:") or x == "clipped" for x in st))}


def _check_path(integ: _StepIntegrator, s) -> None:
    """Normal force and friction cone along the step (raises _Fall at the first violation)."""
    Fn, Ft = s["F"][:, 1], s["F"][:, 0]
    mu = integ.world.mu
    bad_n = np.flatnonzero(Fn <= 0)
    bad_f = np.flatnonzero(np.abs(Ft) > mu * np.maximum(Fn, 0))
    first = min([b[0] for b in (bad_n, bad_f) if b.size], default=None)
    if first is None:
        return
    r = float(s["rho"][first])
    reason = (f"normal ground force <= 0 ({Fn[first]:.4g} N): the stance foot lifts off" if bad_n.size and bad_n[0] == first
              else f"friction cone violated: |F_t/F_n| = {abs(Ft[first] / Fn[first]):.3f} > mu = {mu}")
    f = _Fall(reason, r)
    f.samples = {k: v[: first + 1] for k, v in s.items()}
    raise f


def _append(dense, s, t, k, foot_w, slope):
    n = s["rho"].size
    dense["t"].append(t + s["rho"])
    dense["rho"].append(s["rho"])
    dense["step"].append(np.full(n, k))
    dense["q"].append(s["q"])
    dense["v"].append(s["v"])
    dense["u"].append(s["u"])
    dense["y"].append(s["y"])
    dense["stance_foot"].append(np.tile(foot_w, (n, 1)))
    dense["slope"].append(np.full(n, slope))
    dense["F"].append(s["F"])
