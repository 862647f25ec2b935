"""The search: CMA-ES with seeded restarts over the effective parameters, resumable.

Candidates are evaluated through a ``concurrent.futures.Executor`` (a local process pool by
default, a dask cluster's executor to scale out), each worker given the context (robot and
gait). Runs are reproducible (seeded) and resumable: every evaluated candidate is written
to a JSON checkpoint; a resumed run replays the same seeded CMA-ES iterations and takes the
values from the checkpoint instead of recomputing them.
"""

from __future__ import annotations

import functools
import threading
import time
from concurrent.futures import Executor
from dataclasses import asdict, dataclass, field
from pathlib import Path

import numpy as np

from .. import _validation as val
from ..context import Context
from ..design import Design
from ..exceptions import OptimizationError, StateError
from ..model import NQ
from ..outputs import Outputs
from .objectives import (CLF_C_RANGE, CORRECTION_RANGE, LOG_KP_RANGE, LOG_WEIGHT_RANGE, OBJECTIVES, Candidate,
                         Objective, Parameterization, RobotTrial, evaluate)
from .parameterization import case2_start

_IN_PROCESS = threading.Lock()
"""Held by a search computing in this process: searches run side by side in threads share the robot's scratch buffers."""
FINAL_INTERVALS = 160
"""Radau steps of the final re-evaluation of the best candidates (the search uses fewer)."""
RESTART_SPREAD = 0.5
"""Case 2 restarts start at the Case 2 start times (1 + this x a standard normal), entrywise."""
CASE1_START = (0.3931394725234767, -0.49291114130766517, -0.3112679142998585, 0.6999898323962074, -0.12492590599264383)
"""The fixed Case 1 start: the null direction of H H_Tp of the shipped "hand_picked" design
(a short search on the paper's robot). It is only a start: the seeded restarts cover other
robots; ``Settings.x0`` overrides it."""
GAIN_STD = (0.5, 0.1)
"""CMA-ES's initial steps of log10 K_p and of the correction (fraction of T)."""
CLF_STD = (0.2, 1.0)
"""CMA-ES's initial steps of the CLF-QP's decay c and of log10 of its relaxation weight."""
DISTINCT = 1e-2
"""Two candidates are distinct when their unit parameter vectors differ by more than this."""


PHYSICAL_OPTIONS = {"world": "physical", "controller": "qp", "extension": "hold", "correction": 0.3, "Kp": 400.0,
                    "search_gains": True}
"""The physical objective's fixed options (:meth:`Settings.of`): the constrained controller, the
smooth-stop reference beyond T, K_p and the post-impact correction searched from 400 [1/s or
1/s^2] and 0.3 T, s* measured in the physical world."""


@dataclass
class Settings:
    """Everything that defines an optimization run (stored in the result file).

    Attributes:
        case: 1 (search H_Tp) or 2 (search H_Tv, H_Tp fixed).
        objective: "paper" or "robust".
        budget: number of objective evaluations; each restart stops after the CMA-ES
            generation in which its share is reached (so a run may exceed it by a population).
        seed: CMA-ES seed (a positive integer: cma treats 0 as 'seed from the clock').
        sigma0: initial CMA-ES step (Case 2: relative to the RMS of the start parameters).
        popsize: CMA-ES population (None: the default 4 + 3 ln n).
        restarts: independent CMA-ES runs sharing the budget (the objective is multimodal):
            the first starts at ``x0``, the others at seeded random points.
        intervals: Radau steps of the monodromy during the search (the result is re-evaluated at 160).
        H_Tp: fixed H_Tp for Case 2 (5, 5).
        search_outputs: search the output function (the paper's two-step procedure); False keeps
            ``H_Tp`` (and Case 2's ``H_Tv``) fixed, for a controller family searched on another
            family's outputs (then ``search_gains`` or ``search_clf`` give the parameters).
        H_Tv: Case 2's fixed H_Tv (5, 5) when ``search_outputs`` is False.
        x0: start parameters (None: Case 1 the shipped "hand_picked" design, Case 2 ``Y_v = Y_p / 20``).
        Kp: proportional gain.
        lambda_floor, w_gain, w_cond: robust-objective constants.
        top_k: robust: number of best distinct candidates whose basin s* is measured.
        basin_steps, basin_max, basin_tol: s* settings (walk length, largest s tried, bisection tolerance).
        world: where s* is measured: "ideal" (the paper's) or "physical" (contact checks, ``|u| <= 100`` N m).
        controller, correction, extension, phase, regulator: the design's fixed options (see
            :class:`~biped_oc.design.Design`); with ``search_gains`` K_p and the correction are
            searched too (``Kp`` and ``correction`` are then the start).
        clf_c, clf_weight, clf_nominal: the CLF-QP's parameters (``controller="clf"``,
            :class:`~biped_oc.design.CLFParameters`); with ``search_clf`` ``c`` and ``log10`` of
            the weight are searched too (from these).
        robot_n, robot_steps, robot_seed, robot_spread, robot_rates, robot_sensors, w_robot, robot_scales,
            robot_terrains, robot_terrain_steps: the ``robot`` objective's walks
            (:class:`~biped_oc.optimization.objectives.RobotTrial`; the terrains as strings, ``"random:3"``);
            its s* is measured in the sampled loop at ``robot_rates[0]`` with one tick of delay.
        w_flip: the weight of a negative step-map eigenvalue (robust, physical and robot objectives;
            :data:`~biped_oc.optimization.objectives.FLIP_FLOOR`).
    """

    case: int = 1
    objective: str = "paper"
    budget: int = 400
    seed: int = 1
    sigma0: float = 0.3
    popsize: int | None = None
    intervals: int = 80
    H_Tp: list | None = None
    search_outputs: bool = True
    H_Tv: list | None = None
    x0: list | None = None
    Kp: float = 40000.0
    lambda_floor: float = 0.3
    w_gain: float = 0.1
    w_cond: float = 0.2
    restarts: int = 4
    top_k: int = 2
    basin_steps: int = 15
    basin_max: float = 6.0
    basin_tol: float = 0.1
    world: str = "ideal"
    controller: str = "io"
    correction: float = 0.0
    extension: str = "polynomial"
    phase: str = "time"
    regulator: float = 0.0
    search_gains: bool = False
    clf_c: float = 1.0
    clf_weight: float = 1000.0
    clf_nominal: str = "io"
    search_clf: bool = False
    robot_n: int = 8
    robot_steps: int = 10
    robot_seed: int = 1000
    robot_spread: float = 0.2
    robot_rates: list = field(default_factory=lambda: [1000.0, 500.0])
    robot_sensors: bool = True
    w_robot: float = 1.0
    robot_scales: list = field(default_factory=list)
    robot_terrains: list = field(default_factory=list)
    robot_terrain_steps: int = 15
    w_flip: float = 0.0

    def validate(self) -> None:
        if self.case not in (1, 2):
            raise StateError(f"case must be 1 or 2, got {self.case}")
        if self.objective not in OBJECTIVES:
            raise StateError(f"objective must be one of {OBJECTIVES}, got {self.objective!r}")
        if self.case == 2 and self.H_Tp is None:
            raise StateError("Case 2 needs the fixed H_Tp (the Case 1 result): the paper's two-step procedure")
        if not self.search_outputs:
            if self.H_Tp is None or (self.case == 2) != (self.H_Tv is not None):
                raise StateError("search_outputs=False keeps the outputs fixed: it needs H_Tp, and H_Tv in Case 2 only")
            if not (self.search_gains or self.search_clf):
                raise StateError("search_outputs=False leaves nothing to search: set search_gains or search_clf")
            if self.case == 2:
                val.matrix(self.H_Tv, (NQ, NQ), "H_Tv (the fixed Case 2 matrix)")
        elif self.H_Tv is not None:
            raise StateError("H_Tv is fixed only with search_outputs=False (else Case 2 searches it)")
        val.integer(self.budget, "budget (objective evaluations)", 1)
        val.integer(self.seed, "seed (cma treats 0 as 'seed from the clock')", 1)
        val.integer(self.restarts, "restarts", 1)
        val.integer(self.intervals, "intervals (Radau steps of the search's monodromy)", 1, 20000)
        val.integer(self.top_k, "top_k", 1)
        val.integer(self.basin_steps, "basin_steps", 1)
        if self.popsize is not None:
            val.integer(self.popsize, "popsize", 2)
        val.scalar(self.sigma0, "sigma0", 0.0)
        val.scalar(self.Kp, "Kp", 0.0)
        val.scalar(self.basin_max, "basin_max", 0.0)
        val.scalar(self.basin_tol, "basin_tol", 0.0)
        for name in ("lambda_floor", "w_gain", "w_cond"):
            val.scalar(getattr(self, name), name, -1e-300)
        if self.H_Tp is not None:
            val.matrix(self.H_Tp, (NQ, NQ), "H_Tp (the fixed Case 1 matrix)")
        if self.world not in ("ideal", "physical"):
            raise StateError(f"world must be 'ideal' or 'physical', got {self.world!r}")
        self.parameterization().design(self.start(0))  # the fixed options are valid (a named error if not)

    def parameterization(self) -> Parameterization:
        template = {"Kp": self.Kp, "correction": self.correction, "controller": self.controller,
                    "extension": self.extension, "phase": self.phase, "regulator": self.regulator}
        if self.controller == "clf":
            from ..design import CLFParameters

            template["clf"] = CLFParameters(self.clf_c, self.clf_weight, self.clf_nominal)
        elif self.search_clf:
            raise StateError("search_clf searches the CLF-QP's parameters: it needs controller='clf'")
        return Parameterization(self.case, self.H_Tp, self.search_gains, tuple(template.items()), self.search_clf,
                                self.H_Tv, not self.search_outputs)

    def objective_spec(self) -> Objective:
        trial = None
        if self.objective == "robot":
            trial = RobotTrial(self.robot_n, self.robot_steps, self.robot_seed, self.robot_spread,
                               tuple(float(r) for r in self.robot_rates), 1, self.robot_sensors, self.w_robot,
                               tuple(float(x) for x in self.robot_scales), tuple(self.robot_terrains),
                               int(self.robot_terrain_steps))
        return Objective(self.objective, self.intervals, self.lambda_floor, self.w_gain, self.w_cond, trial, self.w_flip)

    def walk_world(self):
        from ..simulation import World

        return World.physical() if self.world == "physical" else World.ideal()

    def walk_options(self):
        """Where the search's s* is measured: its world; the ``robot`` objective's in the sampled
        loop at its first rate with one tick of delay, on the exact state."""
        from ..simulation import Loop
        from ..studies import WalkOptions

        loop = Loop.sampled(float(self.robot_rates[0]), 1) if self.objective == "robot" else Loop.continuous()
        return WalkOptions(world=self.walk_world(), loop=loop)

    def outputs(self, x) -> Outputs:
        return self.parameterization().outputs(x)

    @classmethod
    def of(cls, objective: str, **fields) -> "Settings":
        """Settings of an objective with its usual options (:data:`PHYSICAL_OPTIONS` for
        ``"physical"``; none for ``"paper"`` and ``"robust"``), ``fields`` overriding them."""
        return cls(objective=objective, **{**(PHYSICAL_OPTIONS if objective in ("physical", "robot") else {}), **fields})

    def start(self, restart: int = 0) -> np.ndarray:
        if self.x0 is not None and restart == 0:
            return np.asarray(self.x0, dtype=float)
        gains = np.array([np.log10(self.Kp), self.correction]) if self.search_gains else np.zeros(0)
        if self.search_clf:
            gains = np.r_[gains, self.clf_c, np.log10(self.clf_weight)]
        if restart > 0:
            rng = np.random.default_rng([self.seed, restart])
            if not self.search_outputs:
                x = np.zeros(0)
            elif self.case == 1:
                x = rng.normal(size=NQ)
            else:
                base = case2_start(self.H_Tp)
                x = base * (1.0 + RESTART_SPREAD * rng.normal(size=base.size))
            if self.search_gains:
                gains[:2] = [rng.uniform(*LOG_KP_RANGE), rng.uniform(*CORRECTION_RANGE)]
            if self.search_clf:
                gains[-2:] = [rng.uniform(*CLF_C_RANGE), rng.uniform(*LOG_WEIGHT_RANGE)]
            return np.r_[x, gains]
        if not self.search_outputs:
            return gains
        if self.case == 1:  # a fixed start, independent of what the package ships as default
            return np.r_[CASE1_START, gains]
        return np.r_[case2_start(self.H_Tp), gains]

    def stds(self, x_start: np.ndarray) -> np.ndarray:
        """CMA-ES's per-coordinate step multipliers: outputs as ``sigma0`` says; log10 K_p and the
        correction on their own scales."""
        n = self.parameterization().n_outputs
        out = np.ones(x_start.size)
        if self.case == 2 and n:  # H H_Tv entries ~ 1/k: relative to their size
            out[:n] = float(np.sqrt(np.mean(x_start[:n] ** 2)))
        if self.search_gains:
            out[n:n + 2] = [GAIN_STD[0] / self.sigma0, GAIN_STD[1] / self.sigma0]
        if self.search_clf:
            out[-2:] = [CLF_STD[0] / self.sigma0, CLF_STD[1] / self.sigma0]
        return out


@dataclass
class OptimizationResult:
    settings: dict
    best: dict
    outputs: Outputs
    history: list
    evaluations: int
    elapsed_s: float
    robot: dict
    gait_digest: str
    basin: dict | None = None
    candidates: list = field(default_factory=list)

    def design(self, name: str | None = None) -> Design:
        """The result as a :class:`~biped_oc.design.Design` tied to its robot and gait."""
        rec = {k: v for k, v in self.best.items() if k not in ("x", "basin")}
        rec["settings"] = self.settings
        rec["world"] = self.settings.get("world", "ideal")
        d = Settings(**self.settings).parameterization().design(self.best["x"], name or self.settings["objective"])
        return d.with_(robot_digest=self.robot.get("digest"), gait_digest=self.gait_digest, record=rec)

    @classmethod
    def from_dict(cls, d: dict) -> "OptimizationResult":
        """From :meth:`to_dict` (the history may be left out)."""
        return cls(d["settings"], d["best"], Settings(**d["settings"]).outputs(d["best"]["x"]), d.get("history", []),
                   d["evaluations"], d["elapsed_s"], d["robot"], d["gait_digest"], d.get("basin"), d.get("candidates", []))

    def to_dict(self) -> dict:
        from ..io import versions

        return {
            "format": "biped_oc.optimization/1",
            "settings": self.settings,
            "robot": self.robot,
            "gait_digest": self.gait_digest,
            "H_Tp": self.outputs.H_Tp.tolist(),
            "H_Tv": self.outputs.H_Tv.tolist() if self.outputs.case == 2 else None,
            "case": self.outputs.case,
            "best": self.best,
            "basin": self.basin,
            "candidates": self.candidates,
            "evaluations": self.evaluations,
            "elapsed_s": self.elapsed_s,
            "history": self.history,
            "versions": versions(),
        }


CHECKPOINT_EVERY = 10.0
"""Least time between two checkpoint writes [s] (an interrupted run loses at most this much)."""


def _key(x) -> str:
    return ",".join(repr(float(v)) for v in np.asarray(x).ravel())


def _load_checkpoint(path: Path | None, settings: Settings, context: Context) -> dict:
    from ..io import read_json

    if path is None or not path.exists():
        return {}
    d = read_json(path, "optimization checkpoint")
    if d.get("settings") != asdict(settings):
        raise StateError(f"checkpoint {path} was written with other settings; use another file or the same settings")
    if d.get("gait_digest", context.gait.digest()) != context.gait.digest():
        raise StateError(f"checkpoint {path} was written for another gait; use another file")
    return {k: Candidate.from_dict(v) for k, v in d.get("evaluations", {}).items()}


def optimize(settings: Settings, context: Context, executor: Executor | None = None, *, checkpoint=None,
             progress: bool = False, position: int | None = None, workers: int = 2) -> OptimizationResult:
    """Run CMA-ES on the chosen objective (see the module docstring).

    Args:
        settings: :class:`Settings`.
        context: the robot and the gait (every worker gets it).
        executor: where candidates are evaluated (default: a local process pool of
            ``workers``; pass a dask ``Client.get_executor()`` to scale out).
        checkpoint: JSON file updated after every generation; an existing file with the
            same settings resumes the run.
        progress: show a progress bar (at line ``position`` when several searches run side by side).

    Raises:
        OptimizationError: no stable candidate was found.
    """
    import cma

    from ..io import write_json_atomic
    from ..studies import WalkOptions, executor_or_pool, run_concurrently, s_star

    settings.validate()
    t0 = time.perf_counter()
    ckpt = Path(checkpoint) if checkpoint else None
    cache = _load_checkpoint(ckpt, settings, context)
    sdict = asdict(settings)
    param, objective = settings.parameterization(), settings.objective_spec()
    bar = None
    if progress:
        from tqdm import tqdm

        bar = tqdm(total=settings.budget, desc=f"optimize case {settings.case} ({settings.objective})", unit="eval",
                   position=position)
    history, n_eval = [], 0

    def run(ex, xs):
        # in chunks (fewer messages; a chunk pickles the context once), two per worker
        return list(ex.map(evaluate, [context] * len(xs), [param] * len(xs), [objective] * len(xs), xs,
                           chunksize=max(1, len(xs) // (2 * workers))))

    unsaved, last_save = 0, time.monotonic()

    def save(force: bool = False):
        """Write the checkpoint when it has new evaluations, at most every CHECKPOINT_EVERY
        seconds (rewriting a file of thousands of candidates every generation would cost more
        than the evaluations), and always at the end."""
        nonlocal unsaved, last_save
        if ckpt is None or not unsaved or not (force or time.monotonic() - last_save >= CHECKPOINT_EVERY):
            return
        write_json_atomic(ckpt, {"settings": sdict, "gait_digest": context.gait.digest(),
                                 "evaluations": {k: c.to_dict() for k, c in cache.items()}})
        unsaved, last_save = 0, time.monotonic()

    try:
        with executor_or_pool(executor, workers) as ex:
            x_first = settings.start(0)  # the start is a candidate too: the result is never worse
            if _key(x_first) not in cache:
                cache[_key(x_first)] = run(ex, [x_first])[0]
                unsaved += 1
            n_eval += 1
            for restart in range(settings.restarts):
                per_run = (settings.budget - n_eval) // (settings.restarts - restart)
                seed = settings.seed + 1000 * restart
                # its own generator (the stream cma draws from numpy's global one after seeding it):
                # searches run side by side in threads must not share one
                opts = {"seed": seed, "randn": np.random.RandomState(seed).randn, "verbose": -9, "maxfevals": per_run,
                        "tolfun": 1e-12, "tolx": 1e-12}
                if settings.popsize:
                    opts["popsize"] = settings.popsize
                x_start = settings.start(restart)
                opts["CMA_stds"] = settings.stds(x_start)
                es = cma.CMAEvolutionStrategy(x_start, settings.sigma0, opts)
                while not es.stop():
                    X = es.ask()
                    todo = [x for x in X if _key(x) not in cache]
                    for x, r in zip(todo, run(ex, todo) if todo else []):
                        cache[_key(x)] = r
                    unsaved += len(todo)
                    F = [cache[_key(x)].f for x in X]
                    es.tell(X, F)
                    n_eval += len(X)
                    history.append({"restart": restart, "evaluations": n_eval,
                                    "best_f": float(min(c.f for c in cache.values())), "gen_min": float(min(F))})
                    save()
                    if bar is not None:
                        bar.update(len(X))
                        bar.set_postfix(best=f"{history[-1]['best_f']:.4g}", restart=restart)
            save(force=True)
            ranked = sorted(cache.values(), key=lambda c: c.f)
            if ranked[0].error is not None or not ranked[0].stable:
                raise OptimizationError(
                    f"no stable candidate in {len(ranked)} evaluations (best: {ranked[0].error or ranked[0].f}); "
                    "increase the budget or change the start")
            # the final re-evaluations at FINAL_INTERVALS (a few, never from the checkpoint) run in
            # this process, one at a time: several searches may share it (run_concurrently)
            def final(x) -> dict:
                with _IN_PROCESS:
                    return evaluate(context, param, objective, x, FINAL_INTERVALS).to_dict()

            def measured(c) -> dict:
                with _IN_PROCESS:  # building it may compute with the shared robot (a gait variant, a state phase)
                    ctrl = _controller(context, settings, c.x)
                b = s_star(ctrl, ex, s_max=settings.basin_max, tol=settings.basin_tol, steps=settings.basin_steps,
                           options=settings.walk_options(), workers=workers)
                return {**final(c.x), "s_star": b.s_star, "basin": b.to_dict()}

            best = final(ranked[0].x)
            result_basin, candidates = None, []
            if settings.objective in ("robust", "physical", "robot"):
                candidates = run_concurrently([functools.partial(measured, c) for c in _distinct(ranked, settings.top_k)], ex)
                # the robot objective's value has its walks: ranked by it, s* breaking ties
                candidates.sort(key=(lambda c: (round(c["f"], 6), -c["s_star"])) if settings.objective == "robot"
                                else (lambda c: (-c["s_star"], c["f"])))
                best = candidates[0]
                result_basin = best["basin"]
    finally:
        save(force=True)  # an interrupted run keeps every evaluation it made
        if bar is not None:
            bar.close()
    out = settings.outputs(best["x"])
    out.name = f"{settings.objective}-objective case {settings.case}"
    return OptimizationResult(sdict, {**best, "gait_digest": context.gait.digest()}, out, history, n_eval,
                              time.perf_counter() - t0, context.robot.identity(), context.gait.digest(),
                              result_basin, candidates)


def _controller(context: Context, settings: Settings, x):
    from ..controller import Controller

    return Controller.from_design(context.robot, context.gait, settings.parameterization().design(x))


def _distinct(ranked: list, k: int, min_dist: float = DISTINCT) -> list:
    """The ``k`` best stable candidates that differ in parameters by at least ``min_dist``."""
    out = []
    for r in ranked:
        if r.error is not None or not r.stable:
            continue
        x = np.asarray(r.x) / (np.linalg.norm(r.x) or 1)
        if all(np.linalg.norm(x - np.asarray(o.x) / np.linalg.norm(o.x)) > min_dist for o in out):
            out.append(r)
        if len(out) == k:
            break
    return out
