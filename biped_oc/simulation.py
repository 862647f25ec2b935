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
from .exceptions import BipedOCError, StateError, _Fall
from .library import estimate_environment
from .model import NQ, Biped

Schedule = float | Callable[[int], float]
_DENSE = ("t", "rho", "step", "q", "v", "u", "y", "stance_foot", "slope", "F")
_MEASURED = ("q_hat", "v_hat")
"""Dense samples of the sampled loop only: the state the controller computed with."""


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


LOOP_RATE = 1000.0
"""The sampled loop's default control rate [Hz]: a robot's 1 kHz."""
PLANT_METHODS = ("RK4", "DOP853")
ENGINES = ("biped_oc", "mujoco")
"""What integrates a walk: this library (Pinocchio's dynamics, rigid impacts) or MuJoCo."""


@dataclass(frozen=True)
class Loop:
    """How the controller is connected to the plant: the paper's continuous loop, or a sampled
    one as a robot runs it (:mod:`biped_oc.sampled`).

    Attributes:
        rate: the control rate [Hz]; None: continuous (the controller acts at every instant
            on the exact state, no delay).
        delay: whole ticks between a measurement and the torque computed from it reaching the
            motors (0: at once; 1: the next tick, a robot whose computation takes one tick).
        sensors: what the controller sees (:class:`~biped_oc.sensing.Sensors`); None: the exact
            state at every tick.
        plant_step: the largest step [s] of the plant's RK4 integration between ticks (the
            torque is held over a tick, so the plant is a smooth, non-stiff ODE there; the
            default 1 ms puts a walk's post-impact states within 2e-6 of a 1/8 ms integration
            on the paper's robot, 1e-10 on RABBIT: ``tests/test_sampled.py``).
        plant_method: ``"RK4"`` (default) or ``"DOP853"``: scipy's ``solve_ivp`` over each plant
            step (rtol 1e-11, atol 1e-12), the reference the tests and ``biped-oc bench`` compare
            with (about 30x slower).
    """

    rate: float | None = None
    delay: int = 0
    sensors: "Sensors | None" = None
    plant_step: float = 1e-3
    plant_method: str = "RK4"

    def __post_init__(self):
        if self.rate is None:
            if self.delay or self.sensors is not None:
                raise StateError("a delay and sensors belong to a sampled loop: give Loop(rate=...) a control rate [Hz]")
        else:
            object.__setattr__(self, "rate", val.scalar(self.rate, "control rate [Hz]", 0.0, 1e6))
        object.__setattr__(self, "delay", val.integer(self.delay, "delay [ticks]", 0, 1000))
        object.__setattr__(self, "plant_step", val.scalar(self.plant_step, "plant step [s]", 0.0, 0.1))
        if self.plant_method not in PLANT_METHODS:
            raise StateError(f"plant_method must be one of {PLANT_METHODS}, got {self.plant_method!r}")
        from .sensing import Sensors

        if self.sensors is not None and not isinstance(self.sensors, Sensors):
            raise StateError(f"sensors must be biped_oc.sensing.Sensors, got {type(self.sensors).__name__}")

    @classmethod
    def continuous(cls) -> "Loop":
        """The paper's loop: the controller acts continuously on the exact state."""
        return cls()

    @classmethod
    def sampled(cls, rate: float = LOOP_RATE, delay: int = 1, sensors=None) -> "Loop":
        """A sampled loop at ``rate`` [Hz] with ``delay`` ticks, on the exact state (``sensors`` None
        or False), the robot's :class:`~biped_oc.sensing.Sensors` (True) or the ones given."""
        if sensors is True:
            from .sensing import Sensors

            sensors = Sensors()
        return cls(rate, delay, sensors or None)

    @classmethod
    def robot(cls, rate: float = LOOP_RATE, delay: int = 1, seed: int = 0) -> "Loop":
        """A robot's loop: ``rate``, ``delay``, 16-bit encoders, an IMU and a filtered velocity
        estimate (:class:`~biped_oc.sensing.Sensors`' defaults), noise seeded by ``seed``."""
        from .sensing import Sensors

        return cls(rate, delay, Sensors(seed=seed))

    @classmethod
    def of(cls, spec) -> "Loop":
        """A loop from a :class:`Loop`, ``"continuous"``, ``"sampled"`` (1 kHz, one tick of delay,
        exact state), ``"robot"`` (the same with sensors) or a :meth:`to_dict` record."""
        if isinstance(spec, Loop):
            return spec
        if spec == "continuous":
            return cls.continuous()
        if spec == "sampled":
            return cls.sampled()
        if spec == "robot":
            return cls.robot()
        if isinstance(spec, dict):
            from .sensing import Sensors

            sensors = spec.get("sensors")
            return cls(spec.get("rate"), spec.get("delay", 0), None if sensors is None else Sensors.from_dict(sensors),
                       spec.get("plant_step", 1e-3), spec.get("plant_method", "RK4"))
        raise StateError(f"loop must be 'continuous', 'sampled', 'robot' or a Loop, got {spec!r}")

    @property
    def is_sampled(self) -> bool:
        return self.rate is not None

    @property
    def dt(self) -> float:
        """The tick [s] (0 for the continuous loop)."""
        return 0.0 if self.rate is None else 1.0 / self.rate

    @property
    def name(self) -> str:
        if self.rate is None:
            return "continuous"
        return "robot" if self.sensors is not None else "sampled"

    def label(self) -> str:
        """A one-line statement of the loop, for every result that reports a number."""
        if self.rate is None:
            return "continuous loop (exact state, no delay)"
        rate = f"{self.rate / 1000:g} kHz" if self.rate >= 1000 else f"{self.rate:g} Hz"
        delay = f"{self.delay} tick{'s' if self.delay != 1 else ''} of delay" if self.delay else "no delay"
        sensing = "exact state" if self.sensors is None else self.sensors.label()
        return f"sampled loop at {rate}, {delay}, {sensing}"

    def with_seed(self, seed: int) -> "Loop":
        """The same loop with its sensors' noise seeded by ``seed`` (no sensors: itself)."""
        return self if self.sensors is None else Loop(self.rate, self.delay, self.sensors.with_seed(seed), self.plant_step,
                                                      self.plant_method)

    def to_dict(self) -> dict:
        return {"name": self.name, "rate": self.rate, "delay": self.delay,
                "sensors": None if self.sensors is None else self.sensors.to_dict(), "plant_step": self.plant_step,
                "plant_method": self.plant_method, "label": self.label()}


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
        peak_torque: max ``|u|`` during the step [N m].
        slope, force: environment of the step [rad], [N].
        stance_foot: world (x, z) of the stance foot during this step [m].
        min_normal_force: least normal ground force on the stance foot during the step [N].
        max_friction_ratio: largest ``|F_t / F_n|`` during the step.
        constrained: fraction of the step's samples where the constrained controller's QP
            was active (0 for the IO law).
        relaxed: samples where it had to relax a contact margin (see ConstrainedController).
        estimate: with a gait library (:meth:`Controller.adaptive`), the environment
            ``(F [N], slope [rad])`` whose reference the step walked on, estimated from the
            step before (:func:`biped_oc.library.estimate_environment`; with the ``"trend"``
            prediction, the slope predicted from the steps before: :func:`trend_prediction`);
            None without one.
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
    ``F`` (N, 2) the plant's ground reaction on the stance foot (tangential, normal) [N]. The
    sampled loop's rows are its ticks, and it adds ``q_hat``, ``v_hat`` (N, 5): the state the
    controller computed with (its sensors' estimate; empty for the continuous loop).
    ``settings`` records the world, the loop and the plant of the walk.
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
    q_hat: np.ndarray = field(default_factory=lambda: np.zeros((0, NQ)))
    v_hat: np.ndarray = field(default_factory=lambda: np.zeros((0, NQ)))

    @property
    def peak_torque(self) -> float:
        return float(np.max(np.abs(self.u))) if self.u.size else 0.0

    def speeds(self) -> np.ndarray:
        return np.array([s.speed for s in self.steps])

    def select(self, mask) -> "SimulationResult":
        """The same result with only the dense samples where ``mask`` ``(N,)`` is true (all step records kept)."""
        dense = {k: getattr(self, k)[mask] for k in _DENSE}
        measured = {k: getattr(self, k)[mask] for k in _MEASURED if getattr(self, k).shape[0] == self.t.shape[0]}
        return SimulationResult(self.fell, self.fall_reason, self.fall_time, self.steps, settings=self.settings, **dense,
                                **measured)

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
            **{k: getattr(self, k) for k in _MEASURED if getattr(self, k).size},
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
                                d.get("F", np.full((d["t"].size, 2), np.nan)),
                                **{k: d[k] for k in _MEASURED if k in d})
    except KeyError as exc:
        raise FileFormatError(f"{path} is not a biped_oc simulation result (no {exc})") from exc


def _schedule(s: Schedule, name: str, lo: float, hi: float) -> Callable[[int], float]:
    """A schedule from a number (checked against the open interval (lo, hi) now) or a function
    of the step index (a value out of range at some step is then a reported fall)."""
    if callable(s):
        return s
    v = val.scalar(s, name, lo, hi)
    return lambda k: v


TERRAIN_EVENT_SAMPLES = 3
"""Interior points of each integrator step at which a terrain's clearances are looked at: a
foot that clips a step's corner dips below the ground for less than a step of several
milliseconds (the project's Radau5; scipy's methods see the step ends only, use max_step)."""
METHODS = ("Radau5", "Radau", "BDF", "LSODA", "DOP853", "RK45", "RK23")


class _StepIntegrator:
    """Integrates one single-support phase of the closed loop on a given plant."""

    def __init__(self, controller: Controller, plant: Biped, world: World, opts: dict, c, friction=None, events=None):
        self.ctrl, self.plant, self.world, self.o, self.c = controller, plant, world, opts, c
        self.friction = friction
        self.on_terrain = events is not None
        self.events = plant.event_coordinates if events is None else events
        # the plant's dynamics are the controller's model's (the slope moves only the ground)
        self.same_force = (plant.force == controller.robot.force and friction is None
                           and plant.digest() == controller.robot.digest())
        self.limit = world.torque_limit
        self.last_rho = 0.0
        self._last_event_x = self._last_event = None

    def plant_acceleration(self, q, v, a, u):
        """The plant's acceleration under the controller's torque ``u`` (whose model gave ``a``)."""
        if self.limit is not None and max(u.max(), -u.min()) > self.limit:
            u = np.clip(u, -self.limit, self.limit)
        elif self.same_force:
            return a
        if self.friction is not None:
            u = u + self.friction.torque(v)
        return self.plant.aba(q, v, u)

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
        three event functions are evaluated at the same states); on a terrain, its clearances."""
        if self._last_event_x is None or not np.array_equal(x, self._last_event_x):
            self._last_event_x, self._last_event = np.array(x), self.events(x[:NQ])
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


def simulate(controller: Controller, q0, v0, steps: int = 15, *, world: World | str | None = None,
             loop: Loop | str | None = None, plant=None, engine: str = "biped_oc", force: Schedule = 0.0, slope: Schedule = 0.0,
             method: str = "Radau5", rtol: float = 2e-7, atol: float = 2e-8, max_step: float = np.inf,
             hip_min: float | None = None, start_tolerance: float = 0.03,
             callback: Callable[[StepRecord], None] | None = None, t0: float = 0.0,
             stance_foot=(0.0, 0.0), terrain=None) -> SimulationResult:
    """Simulate the hybrid closed loop for ``steps`` steps from the post-impact state (q0, v0).

    Args:
        controller: the :class:`~biped_oc.controller.Controller` (its robot is the nominal model).
        q0, v0: initial state at phase 0, shape ``(5,)`` [rad], [rad/s].
        steps: number of steps to complete.
        world: the plant's :class:`World`: ``"ideal"`` (the default of this library's engine,
            the paper's: stance foot glued, unlimited torque), ``"physical"`` (unilateral contact
            with mu 0.7, ``|u| <= 100`` N m; MuJoCo's default and only kind) or a ``World(...)``.
        loop: how the controller drives the plant (:class:`Loop`): ``"continuous"`` (the default
            of this library's engine, the paper's: at every instant, on the exact state),
            ``"sampled"`` (1 kHz, one tick of delay, exact state; MuJoCo's default), ``"robot"``
            (the same with encoders, an IMU and a velocity estimate) or a ``Loop(rate=, delay=,
            sensors=)`` (:mod:`biped_oc.sampled`).
        engine: ``"biped_oc"`` (default: this library's, Pinocchio's dynamics with rigid impacts)
            or ``"mujoco"`` (:mod:`biped_oc.mujoco`: MuJoCo's soft contact at its own time step,
            the controller in a sampled loop; the extra ``[mujoco]``).
        plant: the robot the simulation integrates when it is not the controller's model: a
            :class:`~biped_oc.model.Biped` or a :class:`~biped_oc.plants.Plant` (a drawn robot,
            joint friction); None: the controller's robot (the exact model).
        force: COM push [N]: a number or a function of the step index.
        slope: ground slope [rad]: a number or a function of the step index (a line through
            each step's stance foot, the paper's Fig. 4 ramps).
        terrain: the ground as a profile of the world position instead (a
            :class:`~biped_oc.terrain.Terrain` or its string form, ``"step:2.0:-4"``): landings
            found on it, each stance foot's contact on its local ground, a swing foot meeting a
            riser trips (:mod:`biped_oc.terrain`). ``slope`` must then be 0; this library's
            engine only.
        method: continuous loop: ``"Radau5"`` (default: the project's Radau IIA,
            :mod:`biped_oc.integrator`, with events located by full steps) or a ``solve_ivp``
            method ("Radau", "BDF", "LSODA", "DOP853", "RK45"); ``biped-oc bench`` compares them.
            The sampled loop integrates the plant by RK4 between ticks (``Loop.plant_step``).
        rtol, atol: integrator tolerances of the continuous loop (the default 2e-7 / 2e-8 gives
            the IO law's landing states within 5e-9 relative and its landing times within 2e-9 s
            of a run at 1e-12 over a 15-step walk; the QP's switching limits the constrained
            controller's to ~1e-6 at any tolerance; measured by ``biped-oc bench``).
        max_step: largest integrator step of the continuous loop [s].
        hip_min: fall when the hip's height over the ground drops below this [m]
            (default 0.55 leg length).
        start_tolerance: how far below the ground the trailing (lifting) foot may start [m].
            Initial errors off the post-impact set move it: the Fig. 2 errors put it
            1.2 cm under the ground in this package's coordinates.
        t0: absolute start time [s]; stance_foot: world (x, z) of the initial stance foot [m]
            (on the terrain, if one is given).
        callback: called with each completed :class:`StepRecord` (progress display).

    With a gait library on the controller (:meth:`Controller.adaptive`) each step tracks the
    library's reference for the environment estimated from the step before (the first step:
    no force, flat ground), :mod:`biped_oc.library`.

    Returns:
        :class:`SimulationResult` (``fell`` and ``fall_reason`` say whether and why it fell).
    """
    from .plants import Plant

    base = controller.robot
    if engine not in ENGINES:
        raise StateError(f"engine must be one of {ENGINES}, got {engine!r}")
    mujoco = engine == "mujoco"
    world = World.of(("physical" if mujoco else "ideal") if world is None else world)
    loop = Loop.of(("sampled" if mujoco else "continuous") if loop is None else loop)
    if mujoco and not world.contact:
        raise StateError("MuJoCo's stance foot is a contact (unilateral, with friction): the ideal world's glued foot "
                         "has no MuJoCo counterpart; use world='physical' or World(contact=True, ...)")
    if mujoco and not loop.is_sampled:
        raise StateError("MuJoCo steps at its own time step: its controller runs in a sampled loop "
                         "(loop='sampled', 'robot' or Loop(rate=...)), not the continuous one")
    plant = Plant.of(base if plant is None else plant)
    if plant.robot.urdf != base.urdf and plant.robot.leg_length != base.leg_length:
        raise StateError(f"the plant {plant.robot.name!r} has another geometry than the controller's robot "
                         f"{base.name!r} (legs {plant.robot.leg_length:.4g} m against {base.leg_length:.4g} m)")
    q = val.vector(q0, NQ, "q0")
    v = val.vector(v0, NQ, "v0")
    steps = val.integer(steps, "steps", 1)
    from .model import MAX_FORCE, MAX_SLOPE

    force_of = _schedule(force, "force [N]", -MAX_FORCE, MAX_FORCE)
    slope_of = _schedule(slope, "slope [rad]", -MAX_SLOPE, MAX_SLOPE)
    if terrain is not None:
        from .terrain import Terrain

        terrain = Terrain.of(terrain)
        if callable(slope) or slope != 0:
            raise StateError("give the ground either as a slope or as a terrain, not both: a terrain's slopes are "
                             "its segments' (Terrain.slope(angle) is the plane of a constant slope)")
        if mujoco:
            raise StateError("the MuJoCo engine walks on its ground plane: a terrain is walked by this library's "
                             "engine only (engine='biped_oc')")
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
    settings = dict(opts, world=world.to_dict(), loop=loop.to_dict(), engine=engine, steps=steps, hip_min=hip_min, q0=q.tolist(),
                    v0=v.tolist(), force=None if callable(force) else force, slope=None if callable(slope) else slope,
                    terrain=None if terrain is None else terrain.to_dict(),
                    outputs=getattr(controller.outputs, "to_dict", lambda: repr(controller.outputs))(),
                    Kp=controller.Kp.tolist(), Kd=controller.Kd.tolist(), gait=controller.gait.digest(),
                    robot=base.identity(), plant=None if plant.is_model_of(base) else plant.to_dict(),
                    library=None if controller.library is None else dict(
                        controller.library.summary(), predict=controller.predict,
                        schedule=None if controller.schedule is None else controller.schedule.summary()))
    run = _Run(controller, world, plant, force_of, slope_of, hip_min, callback, float(t0),
               val.vector(stance_foot, 2, "stance_foot (x, z) [m]"), settings, terrain)
    if terrain is not None:  # before the first step's ground is read from it
        terrain.check_state(base, q, run.foot_w, foot_tolerance=start_tolerance, what="initial state")
    if mujoco:
        from .mujoco import run_mujoco

        run_mujoco(run, loop, q, v, steps, start_tolerance)
    elif loop.is_sampled:
        from .sampled import run_sampled

        run_sampled(run, loop, q, v, steps, start_tolerance)
    else:
        _run_continuous(run, opts, q, v, steps, start_tolerance)
    return run.result()


TREND_TOLERANCE = np.radians(0.25)
"""The ``"trend"`` prediction extrapolates only a steady change: the last two changes of the slope
read agree within this [rad]."""


def trend_prediction(read: list) -> float:
    """The next step's slope [rad] from the slopes read so far (the last one last): the last one
    plus its change since the one before when that change is steady (the two last changes agree
    within :data:`TREND_TOLERANCE`: a ramp, exact on a constant one); the last one otherwise (a
    single step, rough ground: a change that does not continue)."""
    if len(read) < 3:
        return read[-1]
    d1, d0 = read[-1] - read[-2], read[-2] - read[-3]
    return read[-1] + d1 if abs(d1 - d0) <= TREND_TOLERANCE else read[-1]


class _Run:
    """What both loops share while they walk: the environments' plants, the step records, the
    dense samples and the fall (the sampled loop, :mod:`biped_oc.sampled`, uses it too)."""

    def __init__(self, controller, world, plant, force_of, slope_of, hip_min, callback, t0, foot_w, settings,
                 terrain=None):
        self.controller, self.world, self.plant = controller, world, plant
        self.force_of, self.slope_of, self.hip_min, self.callback = force_of, slope_of, hip_min, callback
        self.t, self.foot_w, self.settings, self.terrain = t0, foot_w, settings, terrain
        self.slopes_read: list = []  # the slope read from each step so far (the "trend" prediction's)
        self.records: list[StepRecord] = []
        self.dense = {k: [] for k in _DENSE + _MEASURED}
        self.fall: _Fall | None = None
        self._plants: dict = {}

    def environment(self, k: int):
        """``(slope, force)`` of step ``k`` (on a terrain, the slope under its stance foot) and the
        plant robot in it (a fall if out of range)."""
        slope = self.slope_of(k) if self.terrain is None else self.terrain.slope_under(self.foot_w)
        env = (slope, self.force_of(k))
        return env, self._robot_in(env, k)

    def _robot_in(self, env, k: int):
        if env not in self._plants:
            try:
                self._plants[env] = self.plant.robot.with_environment(slope=env[0], force=env[1])
            except BipedOCError as exc:
                raise _Fall(f"invalid environment at step {k}: {exc}", self.t) from exc
        return self._plants[env]

    def events(self, plant):
        """The event coordinates of the step on ``plant`` (None: its ground line's own)."""
        return None if self.terrain is None else self.terrain.events(plant, self.foot_w)

    def check_start(self, plant, q, tolerance: float) -> None:
        """The initial state above the ground line (a StateError)."""
        if self.terrain is None:  # (a terrain checked it in simulate)
            plant.check_state(q, foot_tolerance=tolerance, what="initial state")

    def reference(self, k: int, estimate):
        """The controller of step ``k``: the design's, or on the library's reference for the estimate."""
        lib = self.controller.library
        if lib is None:
            return self.controller
        try:
            return self.controller.for_environment(*estimate)
        except BipedOCError as exc:
            raise _Fall(f"no reference for the estimated environment at step {k}: {exc}", self.t) from exc

    def land(self, k, plant, env, t_start, t_imp, qm, vm, samples, estimate):
        """The landing of step ``k`` at ``t_imp`` from (qm, vm): A2 checked (a fall), its record,
        the next stance foot. Returns the impact."""
        imp = plant.impact(qm, vm)
        if self.terrain is not None:
            imp = self._terrain_impact(k, plant, env, imp, t_imp)
        bad = imp.a2_violations(self.world.mu)
        if bad:
            raise _Fall("A2 violated at landing: " + "; ".join(bad), t_imp)
        self.record(k, plant, env, t_start, t_imp, qm, vm, imp.q, imp.v, imp.impulse, samples, estimate)
        return imp

    def _terrain_impact(self, k, plant, env, imp, t_imp):
        """The landing on the terrain: a trip on a riser or too steep a ground (a fall), else the
        impact with its impulse in the landing ground's axes (the trailing foot's lift-off stays
        in the stance ground's)."""
        from dataclasses import replace

        slope, why = self.terrain.landing(self.foot_w + plant.points(imp.q_minus)["swing_foot"])
        if why:
            raise _Fall(why, t_imp)
        if slope == env[0]:
            return imp
        landing = self._robot_in((slope, env[1]), k)
        return replace(imp, impulse=landing.impact(imp.q_minus, imp.v_minus).impulse)

    def record(self, k, plant, env, t_start, t_imp, qm, vm, q_plus, v_plus, impulse, samples, estimate,
               step_length=None) -> StepRecord:
        """Step ``k``'s record (landing at ``t_imp`` from (qm, vm), the post-landing state (q_plus,
        v_plus), the landing's impulse [N s]), the callback, the next stance foot; ``step_length``
        [m] (default: the swing foot along the ground at qm)."""
        foot_g = plant.swing_foot_ground(qm, vm)
        length = float(foot_g[0]) if step_length is None else float(step_length)
        duration = t_imp - t_start
        self.records.append(StepRecord(
            index=k, t_start=t_start, t_impact=t_imp, duration=duration, q_minus=qm, v_minus=vm, q_plus=q_plus,
            v_plus=v_plus, step_length=length, speed=length / duration, impulse=np.asarray(impulse, dtype=float),
            peak_torque=float(np.max(np.abs(samples["u"]))) if len(samples["u"]) else 0.0, slope=env[0], force=env[1],
            stance_foot=self.foot_w.copy(), **_contact_summary(samples),
            estimate=None if self.controller.library is None else estimate,
        ))
        if self.callback is not None:
            self.callback(self.records[-1])
        self.foot_w = self.foot_w + plant.points(qm)["swing_foot"]
        return self.records[-1]

    def estimate(self, k, rho, q, v, qm, t):
        """The environment read from step ``k``'s samples (a fall at ``t`` if it cannot be)."""
        try:
            force, slope = estimate_environment(self.controller.robot, rho, q, v, qm)
        except BipedOCError as exc:  # the step was walked; the next one has no reference
            raise _Fall(f"the environment could not be estimated from step {k}: {exc}", t) from exc
        self.slopes_read.append(slope)
        if self.controller.predict == "trend":
            slope = trend_prediction(self.slopes_read)
        return force, slope

    def append(self, s, t, k, foot_w, slope):
        """Dense samples ``s`` (phases from ``t``) of step ``k``."""
        n = s["rho"].size
        d = self.dense
        d["t"].append(t + s["rho"] if "t" not in s else s["t"])
        d["rho"].append(s["rho"])
        d["step"].append(np.full(n, k) if "step" not in s else s["step"])
        for key in ("q", "v", "u", "y", "F"):
            d[key].append(s[key])
        d["stance_foot"].append(np.tile(foot_w, (n, 1)) if "stance_foot" not in s else s["stance_foot"])
        d["slope"].append(np.full(n, slope) if "slope" not in s else s["slope"])
        for key in _MEASURED:
            if key in s:
                d[key].append(s[key])

    def result(self) -> SimulationResult:
        arrays, dense = {}, self.dense
        for key, width in (("q", NQ), ("v", NQ), ("u", 4), ("y", 4), ("stance_foot", 2), ("F", 2), ("q_hat", NQ),
                           ("v_hat", NQ)):
            arrays[key] = np.vstack(dense[key]) if dense[key] else np.zeros((0, width))
        for key in ("t", "rho", "step", "slope"):
            arrays[key] = np.concatenate(dense[key]) if dense[key] else np.zeros(0)
        arrays["step"] = arrays["step"].astype(int)
        fall = self.fall
        return SimulationResult(fell=fall is not None, fall_reason=None if fall is None else fall.reason,
                                fall_time=None if fall is None else float(fall.t), steps=self.records,
                                settings=self.settings, **arrays)


def _run_continuous(run: _Run, opts: dict, q, v, steps: int, start_tolerance: float) -> None:
    """The paper's loop: each step's single support integrated with the controller acting at
    every instant on the exact state (:class:`_StepIntegrator`), then its landing."""
    estimate = (0.0, 0.0)
    for k in range(steps):
        samples = None
        try:
            env, plant = run.environment(k)
            if k == 0:
                run.check_start(plant, q, start_tolerance)
            ctrl = run.reference(k, estimate)
            integ = _StepIntegrator(ctrl, plant, run.world, opts, ctrl.correction_coefficients(q, v), run.plant.friction,
                                    run.events(plant))
            try:
                x_minus, rho_imp, samples = _one_step(integ, np.r_[q, v], run.hip_min)
            except _Fall as f:
                f.t += run.t  # a phase of the step
                if getattr(f, "samples", None) is not None:
                    run.append(f.samples, run.t, k, run.foot_w, env[0])
                raise
            run.append(samples, run.t, k, run.foot_w, env[0])
            qm, vm = x_minus[:NQ], x_minus[NQ:]
            imp = run.land(k, plant, env, run.t, run.t + rho_imp, qm, vm, samples, estimate)
            if ctrl.library is not None:
                estimate = run.estimate(k, samples["rho"], samples["q"], samples["v"], qm, run.t + rho_imp)
        except _Fall as f:
            run.fall = f
            return
        run.t += rho_imp
        q, v = imp.q, imp.v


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
    if integ.on_terrain:  # look inside each step for a corner clipped
        scuff.samples = hip.samples = TERRAIN_EVENT_SAMPLES

    chunks = []
    try:
        # phase A: swing foot behind the stance foot (the trailing foot starts on the ground)
        solA = integ.run(x0, 0.0, T_lim, [scuff, passed, hip])
        chunks.append(solA)
        _contact_stop(integ, solA, chunks)
        if solA.t_events[0].size:
            from .terrain import scuff_reason

            raise _Fall(scuff_reason(integ.events, solA.y_events[0][0][:NQ]), float(solA.t_events[0][0]))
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
            "relaxed": int(sum(":" in x or x == "clipped" for x in st))}  # "qp: ...", "clf: ..."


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

