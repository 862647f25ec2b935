"""Walking studies of Section IV and their workers: the Fig. 2 walk, the basin measure s*,
basin maps and the robustness ramps of Fig. 4.

The Fig. 2 initial errors are applied in this package's coordinates (see the README
table): ``q(0+) - q_d(0+) = s * E_Q`` and ``dq(0+) - dq_d(0+) = s * E_V``.

Every study takes a :class:`~biped_oc.controller.Controller` (its robot, gait and design:
the context) and runs its walks through a ``concurrent.futures.Executor`` (a local process
pool by default, or a dask cluster's executor). The workers are the top-level functions
:func:`walk` and :func:`ramp`; they take and return typed frozen dataclasses
(:class:`WalkJob` / :class:`WalkOutcome`, :class:`RampJob` / :class:`RampOutcome`).
"""

from __future__ import annotations

import contextlib
from concurrent.futures import Executor, Future, ProcessPoolExecutor
from dataclasses import asdict, dataclass, field

import numpy as np

from . import _validation as val
from .controller import Controller
from .exceptions import BipedOCError, StateError
from .simulation import Loop, SimulationResult, World, simulate, trend_prediction

#: Fig. 2 initial position errors [rad].
E_Q = np.array([-0.08, 0.15, -0.09, -0.1, 0.09])
#: Fig. 2 initial velocity errors [rad/s].
E_V = np.array([0.1, -0.15, -0.2, 0.2, 0.2])

BASIN_START_TOLERANCE = 0.1
"""How far under the ground the trailing (lifting) foot may start in basin studies [m].
The Fig. 2 error direction lowers it by 1.17 cm per unit of s in this package's
coordinates; with simulate()'s default of 3 cm every s* would be capped near 2.6."""
CONVERGED = 1e-3
"""A walk converges when its last post-impact state is this close to the gait's [rad, rad/s] ..."""
CONVERGED_FRACTION = 0.05
"""... or when its last post-impact distance is below this fraction of its first: the basin
measure asks whether a walk returns to the orbit, not how fast (that is lambda_s), so a
design that converges at lambda_s = 0.69 per step is not cut off by the walk's length."""
DEG = np.pi / 180
SETTLE_STEPS = 5
"""A walk in a sampled loop or on a drawn robot *settles* when its last this many steps ..."""
SETTLE_SPREAD = 0.02
"""... have speeds within this fraction of their mean. Such a walk has a periodic gait of its own,
not the designed orbit: a drawn robot's zero dynamics are not the model's, and a sampled loop
learns of each landing up to a tick late (its step speeds then jitter by ~0.5 % at 1 kHz)."""
MUJOCO_SETTLE_SPREAD = 0.06
"""The settle band of MuJoCo's walks: its soft landings make the step speeds of a walk that goes on
jitter by 0.4-4.6 % from step to step (``apps/engines.py``; this library's sampled loop: 0.2 %)."""


@dataclass(frozen=True)
class WalkOptions:
    """How the walks of a study are simulated (the plant's checks, the loop and the integrator).

    Attributes:
        world: the plant's :class:`~biped_oc.simulation.World` (default: the paper's ideal one).
        rtol, atol: integrator tolerances of the continuous loop (studies use 1e-6 / 1e-8: a fall
            or success does not change at tighter ones).
        start_tolerance: how far below the ground the trailing foot may start [m].
        loop: the controller's :class:`~biped_oc.simulation.Loop` (default: the paper's
            continuous one); its sensors' seed is the walk's (an ensemble seeds each walk).
        plant: the robot walked when it is not the controller's model (a
            :class:`~biped_oc.plants.Plant` or a :class:`~biped_oc.model.Biped`); None: the model.
        engine: what integrates the walks: ``"biped_oc"`` (this library) or ``"mujoco"``
            (:mod:`biped_oc.mujoco`: a contact world and a sampled loop).
        terrain: the ground (a :class:`~biped_oc.terrain.Terrain` or its string form); None: flat.
        settle_spread: a walk that is not the paper's settles when its last :data:`SETTLE_STEPS`
            speeds lie within this fraction of their mean (:func:`settled`); None:
            :data:`SETTLE_SPREAD`, or :data:`MUJOCO_SETTLE_SPREAD` in MuJoCo.
    """

    world: World = field(default_factory=World.ideal)
    rtol: float = 1e-6
    atol: float = 1e-8
    start_tolerance: float = BASIN_START_TOLERANCE
    loop: Loop = field(default_factory=Loop.continuous)
    plant: object = None
    engine: str = "biped_oc"
    settle_spread: float | None = None
    terrain: object = None

    def __post_init__(self):
        from .simulation import ENGINES

        object.__setattr__(self, "world", World.of(self.world))
        object.__setattr__(self, "loop", Loop.of(self.loop))
        if self.engine not in ENGINES:
            raise StateError(f"engine must be one of {ENGINES}, got {self.engine!r}")
        if self.engine == "mujoco" and (not self.world.contact or not self.loop.is_sampled):
            raise StateError("MuJoCo walks need a contact world (world='physical') and a sampled loop "
                             f"(loop='sampled'), got the {self.world.name} world and the {self.loop.name} loop")
        if self.terrain is not None:
            from .terrain import Terrain

            if self.engine == "mujoco":
                raise StateError("MuJoCo walks on its ground plane: a terrain is walked by this library's engine only")

            object.__setattr__(self, "terrain", Terrain.of(self.terrain))
        if self.settle_spread is None:
            object.__setattr__(self, "settle_spread", MUJOCO_SETTLE_SPREAD if self.engine == "mujoco" else SETTLE_SPREAD)
        object.__setattr__(self, "settle_spread", val.scalar(self.settle_spread, "settle spread", 0.0, 1.0))

    def kwargs(self) -> dict:
        return {"world": self.world, "rtol": self.rtol, "atol": self.atol, "start_tolerance": self.start_tolerance,
                "loop": self.loop, "plant": self.plant, "engine": self.engine, "terrain": self.terrain}

    @property
    def exact(self) -> bool:
        """Whether the walks are the paper's: the continuous loop on the controller's own model
        (they converge to the designed orbit; otherwise they settle on a gait of their own)."""
        return not self.loop.is_sampled and self.plant is None and self.engine == "biped_oc" and self.terrain is None

    def label(self) -> str:
        plant = "the exact model" if self.plant is None else getattr(self.plant, "label", lambda: "another robot")()
        engine = "" if self.engine == "biped_oc" else "; in MuJoCo"
        ground = "" if self.terrain is None else f"; on terrain {self.terrain.name}"
        return f"{self.world.label()}; {self.loop.label()}; {plant}{engine}{ground}"


def initial_state(gait, scale: float = 1.0, dq=E_Q, dv=E_V) -> tuple[np.ndarray, np.ndarray]:
    """Post-impact initial state: the gait's x_d(0) plus ``scale`` times the errors."""
    q0, v0, _ = gait.evaluate(0.0)
    return q0 + scale * np.asarray(dq), v0 + scale * np.asarray(dv)


def step_distances(gait, result: SimulationResult) -> np.ndarray:
    """Distance of each post-impact state to the post-impact point of the gait, ``(n_steps,)``.

    Post-impact states are on a Poincare section (rho = 0), so the plain distance to
    x_d(0) measures convergence of the step-to-step map; its decay rate per step is
    governed by ``lambda_s``.
    """
    q0, v0, _ = gait.evaluate(0.0)
    x0 = np.r_[q0, v0]
    return np.array([np.linalg.norm(np.r_[s.q_plus, s.v_plus] - x0) for s in result.steps])


def predicted_decay(lambda_s: float, d0: float, n: int) -> np.ndarray:
    """Distance after k steps predicted by the largest step-map eigenvalue: ``d0 lambda_s^k``."""
    return d0 * lambda_s ** np.arange(n)


# --------------------------------------------------------------------------- the Fig. 2 walk
@dataclass
class WalkSummary:
    """Summary of one walk (for tables and JSON)."""

    case: int
    scale: float
    fell: bool
    fall_reason: str | None
    steps: int
    peak_torque: float
    final_speed: float | None
    final_distance: float | None
    distances: list

    def to_dict(self) -> dict:
        return dict(self.__dict__)


def fig2_walk(controller: Controller, scale: float = 1.0, steps: int = 15, **sim_options) -> tuple[SimulationResult, WalkSummary]:
    """Walk ``steps`` steps from ``scale`` times the Fig. 2 initial errors."""
    scale = val.scalar(scale, "scale (multiple of the Fig. 2 errors)")
    q0, v0 = initial_state(controller.gait, scale)
    res = simulate(controller, q0, v0, steps=steps, **sim_options)
    dist = step_distances(controller.gait, res)
    summ = WalkSummary(
        case=getattr(controller.outputs, "case", 0), scale=scale, fell=res.fell, fall_reason=res.fall_reason,
        steps=len(res.steps), peak_torque=res.peak_torque,
        final_speed=float(res.steps[-1].speed) if res.steps else None,
        final_distance=float(dist[-1]) if dist.size else None, distances=dist.tolist(),
    )
    return res, summ


# --------------------------------------------------------------------------- worker: one walk from an error
@dataclass(frozen=True)
class WalkJob:
    """A walk from the gait's post-impact state plus ``(dq, dv)``.

    Attributes:
        controller: the controller (its robot, gait and design).
        dq, dv: initial errors ``(5,)`` [rad], [rad/s].
        steps: steps to walk.
        options: the plant's checks and the integrator.
        tol: convergence threshold on the last post-impact distance.
        fraction: ... or the fraction of the first post-impact distance it must fall below.
        scale: the multiple of the Fig. 2 errors, when that is what (dq, dv) are (a label).
    """

    controller: Controller
    dq: np.ndarray
    dv: np.ndarray
    steps: int
    options: WalkOptions = field(default_factory=WalkOptions)
    tol: float = CONVERGED
    scale: float | None = None
    fraction: float = CONVERGED_FRACTION


@dataclass(frozen=True)
class WalkOutcome:
    """Result of a :class:`WalkJob`: success (no fall and converged), why not, and a few measures."""

    ok: bool
    reason: str
    steps: int
    peak_torque: float | None = None
    final_distance: float | None = None
    scale: float | None = None
    speed: float | None = None
    settled: bool | None = None

    def to_dict(self) -> dict:
        return asdict(self)


def walk(job: WalkJob) -> WalkOutcome:
    """Worker: run a :class:`WalkJob`. A start the simulator refuses (e.g. a knee under the
    ground) is a failure with its reason, not an exception. Success: no fall and, for the
    paper's walks (:attr:`WalkOptions.exact`), convergence to the orbit (:func:`converged`);
    in a sampled loop or on another robot, a settled gait (:func:`settled`)."""
    c = job.controller
    q0, v0, _ = c.gait.evaluate(0.0)
    try:
        res = simulate(c, q0 + np.asarray(job.dq), v0 + np.asarray(job.dv), steps=job.steps, **job.options.kwargs())
    except BipedOCError as exc:
        return WalkOutcome(False, str(exc), 0, scale=job.scale)
    d = step_distances(c.gait, res)
    speeds = res.speeds()
    calm = settled(speeds, spread=job.options.settle_spread)
    if job.options.exact:
        ok, why = converged(d, job.tol, job.fraction), "did not converge"
    else:
        ok, why = calm, "did not settle on a periodic gait"
    ok = ok and not res.fell
    return WalkOutcome(bool(ok), res.fall_reason or ("" if ok else why), len(res.steps), res.peak_torque,
                       float(d[-1]) if d.size else None, job.scale,
                       float(np.mean(speeds[-SETTLE_STEPS:])) if speeds.size else None, calm)


def settled(speeds, steps: int = SETTLE_STEPS, spread: float = SETTLE_SPREAD) -> bool:
    """Whether a walk's last ``steps`` step speeds [m/s] lie within ``spread`` of their mean."""
    s = np.asarray(speeds, dtype=float)[-steps:]
    return bool(s.size == steps and np.all(s > 0) and (s.max() - s.min()) <= spread * s.mean())


def converged(distances: np.ndarray, tol: float = CONVERGED, fraction: float = CONVERGED_FRACTION) -> bool:
    """Whether post-impact distances ``(n_steps,)`` (:func:`step_distances`) end within ``tol``
    of the orbit or (two steps or more) below ``fraction`` of the first one."""
    d = np.asarray(distances, dtype=float)
    return bool(d.size > 0 and (d[-1] < tol or (d.size > 1 and d[-1] < fraction * d[0])))


class SerialExecutor(Executor):
    """A ``concurrent.futures`` executor that runs every task in the calling process, in order,
    and counts them (``calls``): a study on one core without a pool's start-up and pickling
    costs (``biped-oc bench``), or a test that counts evaluations."""

    def __init__(self):
        self.calls = 0

    def submit(self, fn, /, *args, **kwargs):
        self.calls += 1
        f = Future()
        try:
            f.set_result(fn(*args, **kwargs))
        except Exception as exc:  # as a pool would: the error is the future's
            f.set_exception(exc)
        return f


@contextlib.contextmanager
def executor_or_pool(executor: Executor | None, workers: int):
    """``executor``, or a local process pool of ``workers`` for the duration of the block."""
    if executor is not None:
        yield executor
        return
    with ProcessPoolExecutor(workers) as pool:
        yield pool


def run_concurrently(tasks, executor: Executor) -> list:
    """Run zero-argument callables that each submit their work to ``executor`` and wait for
    it (s* searches, optimizations), side by side; their results in order.

    The callables run in threads, so that one search's waiting round leaves the workers to the
    others; with an in-process executor (:class:`SerialExecutor`: the work would run in these
    threads, sharing the robot's scratch buffers) they run one after the other. The callables
    must not compute with a shared robot themselves. The first error is raised once all are done.
    """
    tasks = list(tasks)
    if isinstance(executor, SerialExecutor) or len(tasks) < 2:
        return [t() for t in tasks]
    from concurrent.futures import ThreadPoolExecutor

    with ThreadPoolExecutor(len(tasks)) as threads:
        futures = [threads.submit(t) for t in tasks]
    return [f.result() for f in futures]


def bounded_map(executor: Executor, fn, items, limit: int) -> list:
    """``list(executor.map(fn, items))`` with at most ``limit`` of them submitted and not done at
    any time: a long list of independent jobs (the ramps) then does not queue ahead of the rounds
    of searches that share the executor (s*), whose every round waits for the one before.

    Raises the first job's error (in order), as ``map`` does."""
    from concurrent.futures import FIRST_COMPLETED, wait

    items, limit = list(items), val.integer(limit, "limit", 1)
    futures, pending = [None] * len(items), set()
    for i, item in enumerate(items):
        if len(pending) >= limit:
            _, pending = wait(pending, return_when=FIRST_COMPLETED)
        futures[i] = executor.submit(fn, item)
        pending.add(futures[i])
    return [f.result() for f in futures]


# --------------------------------------------------------------------------- the basin measure s*
@dataclass(frozen=True)
class Basin:
    """The basin measure: ``s_star`` (the largest walking multiple found), the final bracket
    ``[lo, hi]`` (hi None when ``s_max`` itself walked: ``capped``) and every trial."""

    s_star: float
    bracket: tuple
    trials: tuple
    capped: bool

    def to_dict(self) -> dict:
        return {"s_star": self.s_star, "bracket": list(self.bracket), "capped": self.capped,
                "trials": [t.to_dict() for t in self.trials]}


def s_star(controller: Controller, executor: Executor | None = None, *, s_max: float = 3.0, tol: float = 0.05,
           steps: int = 15, options: WalkOptions | None = None, workers: int = 2) -> Basin:
    """The basin measure s*: the largest multiple of the Fig. 2 errors that walks and converges.

    A parallel section search: each round evaluates ``workers`` scales spread inside the
    current bracket [lo, hi] (lo walks, hi does not), through ``executor``.
    Assumes success is monotone in s along the bracket (checked only at the evaluated points).
    """
    options = options or WalkOptions()
    s_max = val.scalar(s_max, "s_max", 0.0)
    tol = val.scalar(tol, "tol (bracket width)", 0.0)
    steps = val.integer(steps, "steps", 1)
    workers = val.integer(workers, "workers", 1)

    def jobs(scales):
        return [WalkJob(controller, s * E_Q, s * E_V, steps, options, scale=float(s)) for s in scales]

    with executor_or_pool(executor, workers) as ex:
        lo, hi = 0.0, s_max
        first = list(ex.map(walk, jobs([s_max])))[0]
        trials = [first]
        if first.ok:
            return Basin(s_max, (s_max, None), tuple(trials), True)
        while hi - lo > tol:
            res = list(ex.map(walk, jobs(np.linspace(lo, hi, workers + 2)[1:-1])))
            trials += res
            lo = max([lo] + [r.scale for r in res if r.ok])
            hi = min([hi] + [r.scale for r in res if not r.ok and r.scale > lo])
        return Basin(lo, (lo, hi), tuple(trials), False)


def basin_map(controller: Controller, a, b, steps: int, executor: Executor | None = None, *,
              options: WalkOptions | None = None, workers: int = 2) -> dict:
    """Walk success on the grid of initial errors ``a_i E_fig2 + b_j e_q0`` (rows b, columns a)."""
    options = options or WalkOptions()
    e0 = np.eye(5)[0]
    pts = [(ai, bi) for bi in b for ai in a]
    with executor_or_pool(executor, workers) as ex:
        res = list(ex.map(walk, [WalkJob(controller, ai * E_Q + bi * e0, ai * E_V, steps, options) for ai, bi in pts]))
    return {"ok": np.array([r.ok for r in res]).reshape(len(b), len(a)).astype(int).tolist(),
            "reasons": [r.reason for r in res]}


# --------------------------------------------------------------------------- drawn robots
@dataclass(frozen=True)
class Ensemble:
    """One design walked on drawn robots (:func:`ensemble`): every robot's outcome and record.

    Attributes:
        outcomes: a :class:`WalkOutcome` per robot (``ok``: walked every step and settled).
        plants: each robot's record (:meth:`biped_oc.plants.Plant.to_dict`).
        options: the walks' world, loop and integrator (its label).
        scale: the multiple of the Fig. 2 errors the walks started from.
    """

    outcomes: tuple
    plants: tuple
    options: str
    scale: float

    @property
    def share(self) -> float:
        """The fraction of the robots that walked every step and settled on a periodic gait."""
        return float(np.mean([o.ok for o in self.outcomes])) if self.outcomes else 0.0

    def speeds(self) -> np.ndarray:
        """The settled speeds [m/s] of the robots that walked (mean of their last steps)."""
        return np.array([o.speed for o in self.outcomes if o.ok])

    def reasons(self) -> dict:
        """How many robots failed, by reason (numbers stripped: "friction cone violated", ...)."""
        out: dict = {}
        for o in self.outcomes:
            if not o.ok:
                key = o.reason.split(":")[0].split(" (")[0]
                out[key] = out.get(key, 0) + 1
        return dict(sorted(out.items(), key=lambda kv: -kv[1]))

    def to_dict(self) -> dict:
        sp = self.speeds()
        return {"share": self.share, "n": len(self.outcomes), "walked": int(sum(o.ok for o in self.outcomes)),
                "speed": None if not sp.size else {"mean": float(sp.mean()), "min": float(sp.min()),
                                                    "max": float(sp.max())},
                "reasons": self.reasons(), "options": self.options, "scale": self.scale,
                "outcomes": [o.to_dict() for o in self.outcomes], "plants": list(self.plants)}


def ensemble(controller: Controller, plants, executor: Executor | None = None, *, options: WalkOptions | None = None,
             scale: float = 1.0, steps: int = 15, workers: int = 2) -> Ensemble:
    """Walk ``steps`` steps from ``scale`` times the Fig. 2 errors on each drawn robot of ``plants``
    (:func:`biped_oc.plants.draw_plants`), in ``options``' world and loop (robot ``i``'s sensors
    seeded by ``i``), through ``executor``."""
    from dataclasses import replace

    options = options or WalkOptions()
    scale = val.scalar(scale, "scale (multiple of the Fig. 2 errors)")
    plants = list(plants)
    jobs = [WalkJob(controller, scale * E_Q, scale * E_V, val.integer(steps, "steps", 1),
                    replace(options, plant=p, loop=options.loop.with_seed(i)), scale=scale) for i, p in enumerate(plants)]
    with executor_or_pool(executor, workers) as ex:
        res = list(ex.map(walk, jobs))
    return Ensemble(tuple(res), tuple(p.to_dict() for p in plants), options.label(), scale)


# --------------------------------------------------------------------------- worker: a ramp (Fig. 4)
@dataclass(frozen=True)
class RampJob:
    """A walk from the orbit with a COM force [N] (``kind="force"``) or a ground slope [rad]
    (``kind="slope"``) growing by ``rate`` per step: ``rate * (k + 1)`` during step k."""

    controller: Controller
    kind: str
    rate: float
    steps: int
    options: WalkOptions = field(default_factory=lambda: WalkOptions(rtol=1e-7, atol=1e-8, start_tolerance=0.03))


@dataclass(frozen=True)
class RampOutcome:
    """Where a ramp ended, the step speeds [m/s] and values, and over its walked steps: the peak
    torque [N m], the least normal force [N], the largest friction ratio, the largest fraction
    of a step's samples where the QP acted, and with a gait library the largest error of the
    estimate against the value of the step it was read from (force [N] or slope [rad])."""

    kind: str
    rate: float
    steps: int
    fell: bool
    fall_reason: str | None
    value_at_fall: float | None
    speeds: list
    values: list
    peak_torque: float | None = None
    min_normal_force: float | None = None
    max_friction_ratio: float | None = None
    constrained: float | None = None
    estimate_error: float | None = None

    def to_dict(self) -> dict:
        return asdict(self)


def _extremes(steps) -> dict:
    """Over walked step records: the peak torque [N m], the least normal force [N], the largest
    friction ratio and the largest fraction of a step's samples where the QP acted ({}: no step)."""
    if not steps:
        return {}
    return {"peak_torque": max(s.peak_torque for s in steps), "min_normal_force": min(s.min_normal_force for s in steps),
            "max_friction_ratio": max(s.max_friction_ratio for s in steps),
            "constrained": max(s.constrained for s in steps)}


def ramp(job: RampJob) -> RampOutcome:
    """Worker: run a :class:`RampJob` until a fall or ``steps`` steps."""
    if job.kind not in ("force", "slope"):
        raise StateError(f"ramp kind must be 'force' or 'slope', got {job.kind!r}")
    c = job.controller
    q0, v0, _ = c.gait.evaluate(0.0)

    def schedule(k):
        return job.rate * (k + 1)

    res = simulate(c, q0, v0, steps=job.steps, **{job.kind: schedule}, **job.options.kwargs())
    st = res.steps
    n = len(st)
    stats = _extremes(st)
    if c.library is not None and n > 1:
        which = 0 if job.kind == "force" else 1
        # against the environment of the step before; with the trend prediction, against what it
        # predicts from the true slopes of the steps before (the estimate's error, not the rule's)
        trend = which == 1 and c.predict == "trend"
        stats["estimate_error"] = max(abs(s.estimate[which] - (trend_prediction([schedule(j) for j in range(s.index)])
                                                               if trend else schedule(s.index - 1))) for s in st[1:])
    return RampOutcome(job.kind, job.rate, n, res.fell, res.fall_reason, schedule(n) if res.fell else None,
                       res.speeds().tolist(), [schedule(k) for k in range(n)], **stats)


# --------------------------------------------------------------------------- worker: a recorded Fig. 2 walk
@dataclass(frozen=True)
class RecordedWalkJob:
    """A :func:`fig2_walk` whose trajectory is saved to ``npz`` (the reproduction's convergence stage)."""

    controller: Controller
    scale: float
    steps: int
    npz: str
    options: WalkOptions = field(default_factory=lambda: WalkOptions(rtol=1e-7, atol=1e-8))


def recorded_walk(job: RecordedWalkJob) -> dict:
    """Worker: walk, save the trajectory, return the summary with speeds and the monodromy's lambda_s."""
    from .stability import monodromy

    res, summ = fig2_walk(job.controller, job.scale, job.steps, **job.options.kwargs())
    res.save(job.npz)
    last = res.y[res.step == res.step.max()] if res.y.size else np.zeros((0, 4))
    F = res.F
    with np.errstate(divide="ignore", invalid="ignore"):
        ratio = np.abs(F[:, 0] / F[:, 1]) if F.size else np.zeros(0)
    return {**summ.to_dict(), "speeds": res.speeds().tolist(), "lambda_s": monodromy(job.controller).lambda_s,
            "npz": job.npz, "max_abs_y_last_step": float(np.max(np.abs(last))) if last.size else None,
            "min_normal_force": float(np.min(F[:, 1])) if F.size else None,
            "max_friction_ratio": float(np.max(ratio[np.isfinite(ratio)])) if np.any(np.isfinite(ratio)) else None,
            "world": job.options.world.name}


# --------------------------------------------------------------------------- worker: a walk on a terrain
TERRAIN_STEPS = 12
"""Steps of a walk over a single step up or down (it is met at about the fourth)."""
STEP_POSITIONS = 4
"""Edge positions of a single step, spread over one step length (where the feet land matters)."""
STEP_AFTER = 3
"""Nominal landings before the edge."""


def terrain_options(loop: Loop | None = None) -> WalkOptions:
    """How the terrain studies walk: the physical world, the exact model, the continuous loop (or
    ``loop``), the ramps' tolerances."""
    return WalkOptions(world=World.physical(), rtol=1e-7, atol=1e-8, start_tolerance=0.03,
                       loop=Loop.continuous() if loop is None else loop)


@dataclass(frozen=True)
class TerrainJob:
    """A walk from the orbit over a terrain (:mod:`biped_oc.terrain`)."""

    controller: Controller
    terrain: object
    steps: int
    options: WalkOptions = field(default_factory=terrain_options)


@dataclass(frozen=True)
class TerrainOutcome:
    """Where a walk over a terrain ended: ``walked`` (all its steps, no fall), the fall's reason
    and world position ``fall_x`` [m] (the stance foot's), the distance walked [m], the step
    speeds [m/s], the peak torque [N m] and the least normal force [N] over its walked steps."""

    terrain: str
    walked: bool
    steps: int
    fall_reason: str | None
    fall_x: float | None
    distance: float
    speeds: list
    peak_torque: float | None = None
    min_normal_force: float | None = None

    def to_dict(self) -> dict:
        return asdict(self)


def terrain_walk(job: TerrainJob) -> TerrainOutcome:
    """Worker: walk a :class:`TerrainJob` from the gait's post-impact state, blind (the
    controller knows only its state)."""
    from .terrain import Terrain

    c, T = job.controller, Terrain.of(job.terrain)
    q0, v0, _ = c.gait.evaluate(0.0)
    opts = {**job.options.kwargs(), "terrain": T}
    res = simulate(c, q0, v0, steps=job.steps, **opts)
    st = res.steps
    last = st[-1].stance_foot + c.robot.points(st[-1].q_minus)["swing_foot"] if st else np.zeros(2)
    ext = _extremes(st)
    return TerrainOutcome(T.name, not res.fell, len(st), res.fall_reason,
                          float(last[0]) if res.fell else None, float(last[0]), res.speeds().tolist(),
                          ext.get("peak_torque"), ext.get("min_normal_force"))


def step_positions(gait, n: int = STEP_POSITIONS, after: int = STEP_AFTER) -> np.ndarray:
    """World positions [m] of a single step's edge: ``n`` spread over the step length after
    ``after`` nominal landings, never at a landing point: ``(after + (j + 1/2) / n) L``."""
    L = float(gait.robot.points(gait.evaluate(gait.T)[0])["swing_foot"][0])
    return (after + (np.arange(n) + 0.5) / n) * L


@dataclass(frozen=True)
class StepLimit:
    """The largest single step up (``height > 0``) or down walked through [m], at every edge
    position (``limit``: the largest height such that it and every smaller one tried walked at
    all positions), with every walk."""

    direction: str
    limit: float
    per_position: dict
    walks: tuple

    def to_dict(self) -> dict:
        return {"direction": self.direction, "limit": self.limit, "per_position": self.per_position,
                "walks": [dict(w[2].to_dict(), height=w[0], x=w[1]) for w in self.walks]}


def step_limit(controller: Controller, heights, executor: Executor | None = None, *, positions=None,
               steps: int = TERRAIN_STEPS, options: WalkOptions | None = None, workers: int = 2) -> StepLimit:
    """A single unexpected step of growing height ``heights`` [m] (all > 0: up; all < 0: down), at
    each edge position (default :func:`step_positions`): per position, the heights in order until
    the first fall."""
    from .terrain import Terrain

    h = np.asarray(heights, dtype=float)
    if h.ndim != 1 or not h.size or not (np.all(h > 0) or np.all(h < 0)):
        raise StateError(f"step heights must be a list of all positive (up) or all negative (down) heights, got {heights}")
    h = h[np.argsort(np.abs(h))]
    xs = step_positions(controller.gait) if positions is None else np.asarray(positions, dtype=float)
    opts = terrain_options() if options is None else options

    with executor_or_pool(executor, workers) as ex:
        per = [f.result() for f in [ex.submit(_step_position, controller, float(x), h.tolist(), steps, opts) for x in xs]]
    limits = {}
    for x, walks in zip(xs, per):  # each position's walks stop at the first fall
        walked = [w[0] for w in walks if w[2].walked]
        limits[f"{x:.4f}"] = walked[-1] if walked else 0.0
    common = min((abs(v) for v in limits.values()), default=0.0)
    return StepLimit("up" if h[0] > 0 else "down", float(np.copysign(common, h[0])), limits,
                     tuple(w for walks in per for w in walks))


def _step_position(controller, x, heights, steps, options):
    """Worker: the heights at one edge position, in order until the first fall."""
    from .terrain import Terrain

    out = []
    for hh in heights:
        o = terrain_walk(TerrainJob(controller, Terrain.step(x=x, height=hh), steps, options))
        out.append((hh, x, o))
        if not o.walked:
            break
    return out


@dataclass(frozen=True)
class RoughGround:
    """Walks on seeded random terrain: the share that walked all their steps, and every walk."""

    share: float
    seeds: tuple
    steps: int
    height: float
    slope: float
    walks: tuple

    def to_dict(self) -> dict:
        return {"share": self.share, "seeds": list(self.seeds), "steps": self.steps, "height": self.height,
                "slope": self.slope, "walks": [w.to_dict() for w in self.walks]}


def rough_ground(controller: Controller, seeds=range(20), executor: Executor | None = None, *, steps: int = 100,
                 height: float = 0.015, slope: float = 3 * DEG, options: WalkOptions | None = None,
                 workers: int = 2) -> RoughGround:
    """Walks of ``steps`` steps from the orbit on :meth:`Terrain.random(seed, height, slope)
    <biped_oc.terrain.Terrain.random>` for each seed."""
    from .terrain import Terrain

    seeds = tuple(int(s) for s in seeds)
    steps = val.integer(steps, "steps", 1)
    opts = terrain_options() if options is None else options
    jobs = [TerrainJob(controller, Terrain.random(seed=s, height=height, slope=slope), steps, opts) for s in seeds]
    with executor_or_pool(executor, workers) as ex:
        walks = tuple(ex.map(terrain_walk, jobs))
    share = float(np.mean([w.walked for w in walks])) if walks else 0.0
    return RoughGround(share, seeds, steps, float(height), float(slope), walks)
