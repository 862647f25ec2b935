"""Reproduce Section IV in one report, in the paper's ideal world and in the physical one.

Stages (each writes its result into the report folder and is skipped on a rerun, so an
interrupted run resumes; ``fresh=True`` recomputes):

1. ``gait``: take the shipped gait (the default), or design it from scratch
   (:func:`biped_oc.gait_design.design_gait`, the shipped request
   :meth:`~biped_oc.gait_design.GaitSpec.robust`; ``--full``). The same request designed on
   another host lands ~1e-6 from the shipped gait (SLSQP's last digits): another digest, on
   which the shipped robot and CLF-QP designs are carried over (:data:`GAIT_CARRY_TOL`).
2. ``designs``: the two-step optimization (Case 1 H_Tp, then Case 2 H_Tv with H_Tp fixed)
   for each design family of :data:`DESIGN_RUNS`: the paper's objective and the robust one
   (ideal world, the paper's controller), the physical objective (physical world, the
   constrained controller, K_p and the post-impact correction searched) with the time phase
   and with the state phase; the four families run side by side on the executor. The
   design file ``designs.json`` (usable as ``--design`` with ``--gait gait.json``) is written
   from this stage's record on every run, with the derived designs of :data:`DERIVED`
   (their output matrices with other options: cheap, so a resumed run gets the current set).
   Then ``robot``: the ``robot`` family (:mod:`biped_oc.optimization.objectives`: the physical
   objective plus walks of drawn robots in a robot's sampled loop), warm-started at the
   physical family. Its search takes ~20 min on 2 cores, so a run takes the shipped robot
   designs when they were made on this gait (``Plan.robot = "shipped"``, the default) and
   searches only with ``Plan.robot = "search"`` (``biped-oc reproduce --full``, or a gait of
   its own without shipped designs). Then ``clf``: the CLF-QP family on the robot family's
   outputs (its gains, decay and weight searched by the robot objective, :data:`CLF_ROUNDS`;
   shipped or searched like the robot family), and one QP's solve time of each constrained law.
3. ``basins``: s* of every walked design in its world, and in the ideal one too for the
   ideal-world designs (for the optimized physical families and :data:`COMPARED` as well with
   ``Plan.both_worlds``; those the designs stage measured are taken from its record), and basin maps.
4. ``convergence``: the Fig. 2 walk of every design in its world (the distance to the orbit
   per step against ``lambda_s^k``, the last two steps: Fig. 3).
5. ``ramps``: a COM force growing 0.5 N per step, a slope growing +-1 deg per step, both
   signs, until a fall or 40 steps (Fig. 4), for the designs of :data:`RAMP_DESIGNS` in
   their worlds, and for the designs of :data:`LIBRARY_DESIGNS` with the robot's shipped gait
   library (:mod:`biped_oc.library`), in their worlds too (robots without a shipped library
   skip these).
6. ``loops``: the controller as a robot runs it (:mod:`biped_oc.sampled`): s* in sampled
   loops and the share of drawn robots (:mod:`biped_oc.plants`) that walk from the Fig. 2
   errors and settle, in the loop variants of :data:`LOOP_VARIANTS`, for the designs of
   :data:`LOOP_DESIGNS` (all variants) and :data:`LOOP_BRIEF` (the first); s* against the
   control rate; the Fig. 4 ramps in the sampled loop; all in the physical world.
7. the report: PNG figures, ``results.json``, ``index.html`` (with the walk animations).

Stages 3-6 walk the designs of ``Plan.walked`` (every design with ``--full``) and
compare the IO law, the QP and the CLF-QP on the robot outputs (:data:`COMPARED`: s*, every
ramp, the drawn robots; s* in both worlds with ``Plan.both_worlds``). They depend on the
designs only and run side by side, every s* search and basin map
of them too (:func:`~biped_oc.studies.run_concurrently`): a search waiting for its round
leaves the workers to the others.

The robot is the run's one input besides the plan (``--robot NAME|FILE.urdf``); every
stage record stores the plan fields it uses and the robot's digest, and a stage made with
other ones (or, for stages 3-5, with other design sets) is recomputed with all later stages. Walks and evaluations run through a
``concurrent.futures.Executor`` (local processes or a dask cluster), each given the context.
Every number the report shows says its world: *ideal* (stance foot glued, unlimited torque,
as in the paper) or *physical* (unilateral contact with friction 0.7, ``|u| <= 100`` N m).
"""

from __future__ import annotations

import functools
import hashlib
import json
import shutil
import threading
import time
from concurrent.futures import Executor
from dataclasses import asdict, dataclass
from pathlib import Path

import numpy as np

from .context import Context
from .design import Design, DesignFile
from .io import read_json, versions, write_json_atomic
from .model import Biped
from .optimization import Settings, optimize
from .optimization.search import OptimizationResult
from .simulation import Loop, World
from .studies import (DEG, RampJob, RecordedWalkJob, WalkOptions, basin_map, bounded_map, executor_or_pool, ramp,
                      recorded_walk, run_concurrently, s_star)

LEAN_GAINS = (3.0, 2.0, 1.0, 0.5)
"""Candidate gains k [s] of the speed regulator of the ``physical_lean`` design, largest first."""
LEAN_TOLERANCE = 0.025
"""The ``physical_lean`` gain is the largest of :data:`LEAN_GAINS` that keeps ``lambda_s`` of both
cases within this of the physical design's (the lean must not cost convergence); no such gain,
no ``physical_lean`` design (RABBIT: every k > 0 raises lambda_s). On the paper's robot this
picks k = 3 s."""
PAPER = {
    "case1": {"eigenvalues": [1.00, 0.95, 0.72, 0, 0, 0, 0, 0, 0, 0], "lambda_s": 0.95},
    "case2": {"eigenvalues": [1.00, 0.57, 0.5, 0.5, 0.48, 0.48, 0.0012, 0, 0, 0], "lambda_s": 0.57},
}
DESIGN_RUNS = {
    "paper": ("paper", {}),
    "robust": ("robust", {}),
    "physical": ("physical", {}),
    "physical_state": ("physical", {"phase": "state"}),
}
"""Design families optimized by the reproduction: name -> (objective, Settings fields beyond
the objective's own options, :meth:`~biped_oc.optimization.Settings.of`)."""
ROBOT_FAMILY = "robot"
"""The family of the ``robot`` objective (stage ``robot``), warm-started at :data:`ROBOT_BASE`."""
ROBOT_BASE = "physical"
ROBOT_ROUNDS = (
    {"budget": (96, 144), "robot_n": 8, "robot_steps": 10, "robot_seed": 1000, "robot_scales": [], "w_robot": 1.0,
     "sigma0": 0.1},
    {"budget": (60, 90), "robot_n": 16, "robot_steps": 12, "robot_seed": 2000, "robot_scales": [3.0], "w_robot": 2.0,
     "sigma0": 0.08},
)
"""The robot family's searches (Settings fields of :meth:`~biped_oc.optimization.Settings.of`,
``budget`` per case): a first round on 8 drawn robots, then a second on 16 others and the model
itself from 3x the Fig. 2 errors, the drawn robots' score weighed twice. The shipped result, on
100 robots of another seed (``apps/robot_loop.py``, physical world, 1 kHz with a tick of delay):
79 % / 99 % walk 15 steps and settle for Cases 1 / 2 (97 % / 100 % walk them)."""
EXTENSION_LOOP = Loop.sampled(1000.0, 1)
"""The loop in which :meth:`Reproduction.choose_extension` measures the robot family's s*."""
CLF_FAMILY = "clf"
"""The CLF-QP family (stage ``clf``), on the ``robot`` family's outputs."""
CLF_START = {"c": 1.0, "weight": 1000.0, "nominal": "zero"}
"""Where the ``clf`` search starts (:class:`~biped_oc.design.CLFParameters`): nominal ``"zero"``,
the field's CLF-QP (the relaxed min-norm law where no limit acts: it spends no torque on outputs
that already decay fast enough), which is not searched."""
CLF_START_CORRECTION = 0.3
"""The ``clf`` search's start correction [T] where the robot family has none."""
CLF_ROUNDS = (
    {"budget": (48, 48), "robot_n": 8, "robot_steps": 10, "robot_seed": 1000, "robot_scales": [3.0], "w_robot": 1.0,
     "sigma0": 0.2},
)
"""The ``clf`` family's search (Settings fields, ``budget`` per case): the ``robot`` objective's
first round's drawn robots and the model from 3x the Fig. 2 errors, over ``log10 K_p``, the
correction, ``c`` and ``log10`` of the relaxation weight (the outputs fixed)."""
GAIT_CARRY_TOL = 1e-5
"""How far (:func:`gait_distance`) a run's designed gait may be from the shipped one for the
shipped robot and clf designs to be carried over to it instead of searched again (the shipped
request designed on another host lands ~1e-7 away)."""
DERIVED = {
    "paper_qp": ("paper", {"controller": "qp", "extension": "hold"}),
    "paper_state": ("paper", {"phase": "state", "extension": "hold"}),
    "robust_state": ("robust", {"phase": "state", "extension": "hold"}),
    "physical_lean": ("physical", {"regulator": "LEAN_GAINS"}),
    "robot_io": ("robot", {"controller": "io", "limits": None}),
}
"""Designs made of another's outputs and gains with other options: the paper's design made
physical by the constrained controller (K_p = 40000 kept), the state-phase versions, and the
physical design with the event-based speed regulator (:class:`~biped_oc.controller.SpeedRegulator`,
its gain chosen by :func:`lean_gain`), and the robot family's outputs and gains under the paper's
IO law (``robot_io``: beside the QP and the CLF-QP on the same outputs, :data:`COMPARED`)."""
WORLD = {"paper": "ideal", "robust": "ideal", "paper_state": "ideal", "robust_state": "ideal",
         "physical": "physical", "physical_state": "physical", "paper_qp": "physical", "physical_lean": "physical",
         "robot": "physical", "robot_io": "physical", "clf": "physical"}
"""The world each design is walked in (for the Fig. 2 walk and the ramps)."""
COMPARED = ("robot_io", "robot", "clf")
"""The three controllers side by side on the robot family's outputs, gait and limits (the
paper's IO law, this library's QP, the CLF-QP): s*, every ramp, the drawn robots, one QP's solve
time (``controllers`` in the results); s* in both worlds with ``Plan.both_worlds`` and the ramps
with the gait library for :data:`LIBRARY_BRIEF` unless every design is walked (``--full``)."""
ALIASES = {"default": "robot", "default_state": "physical_state"}
"""The shipped names: ``default`` is the ``robot`` family (the physical one when a run has none)."""
RAMP_DESIGNS = ("paper", "robust", "robust_state", "physical", "physical_state", "paper_qp", "physical_lean", "robot",
                "robot_io", "clf")
LIBRARY_DESIGNS = ("robust", "physical", "robot", "robot_io", "clf")
"""Designs ramped with the gait library too (:meth:`~biped_oc.controller.Controller.adaptive`),
each in its world: the robust design's IO law in the ideal one, the physical and robot designs'
QP in the physical one."""
LOOP_VARIANTS = {
    "1 kHz": (1000.0, 1, False, 20.0),
    "500 Hz": (500.0, 1, False, 20.0),
    "1 kHz, sensors": (1000.0, 1, True, 20.0),
    "1 kHz, no delay": (1000.0, 0, False, 20.0),
    "1 kHz, +-30 %": (1000.0, 1, False, 30.0),
    "500 Hz, sensors": (500.0, 1, True, 20.0),
    "500 Hz, no delay": (500.0, 0, False, 20.0),
    "1 kHz, no delay, sensors": (1000.0, 0, True, 20.0),
}
"""The sampled loops of the ``loops`` stage: name -> (rate [Hz], delay [ticks], sensors, drawn
robots' spread [%], :meth:`biped_oc.plants.ModelSpread.percent` with centres of mass +-2 cm).
A plan walks the first ``Plan.loop_variants`` of them."""
LOOP_DESIGNS = ("robot",)
"""Designs walked in every loop variant of the plan, with s* in each sampled loop on the exact
state and against the control rate."""
LOOP_BRIEF = ("clf", "robot_io", "physical", "physical_state", "physical_lean", "paper_qp", "robust", "paper")
"""Designs walked in the first loop variant only, drawn robots without s* (all of it in ``--full``)."""
RAMPS = (("force", 0.5), ("force", -0.5), ("slope", DEG), ("slope", -DEG))
"""The Fig. 4 experiments: (kind, growth per step) in [N] and [rad]."""
WALKED_BRIEF = ("paper", "robust", "physical", "robot", "robot_io", "clf")
"""The designs the default plan walks (s*, Fig. 2, ramps, loops): the paper's, the robust and
physical families, the default and the three controllers on its outputs; ``--full`` walks every
design (``Plan.walked = None``)."""
LIBRARY_BRIEF = ("robot",)
"""The designs the default plan ramps with the gait library too (``--full``: :data:`LIBRARY_DESIGNS`):
the default only (its force ramps walk all 40 steps, the run's longest walks)."""
OBJECTIVE_LABEL = {"paper": "paper objective", "robust": "robust objective", "physical": "physical objective"}


FULL_BUDGETS = ((1000, 6000), (1500, 6000), (1000, 3000))
"""The design searches' budgets (Case 1, Case 2) of ``--full`` for the paper, robust and physical
objectives (the shipped designs' runs); the default plan takes half of Case 1's and a third
(paper, robust) or a half (physical) of Case 2's for its 6 minutes."""


@dataclass
class Plan:
    """Sizes of the reproduction (``quick()`` for CI).

    ``gait`` is ``"design"`` (design it from scratch with ``gait_nodes`` RK4 nodes) or
    ``"shipped"`` (start from the gait shipped for the robot). Budgets are (Case 1, Case 2)
    objective evaluations per design family. ``robot``: ``"shipped"`` or ``"search"`` (the robot
    family, :data:`ROBOT_ROUNDS`). The loops stage walks the first ``loop_variants`` loops of
    :data:`LOOP_VARIANTS` on ``loop_robots`` robots drawn with ``loop_seed``, s* to ``loop_tol`` and
    at the extra ``loop_rates`` [Hz]; ``loop_all``: every family in every loop, with s*.
    ``clf``: ``"shipped"`` or ``"search"`` (the CLF-QP family, :data:`CLF_ROUNDS`). ``walked``: the
    designs the walking studies walk (:data:`WALKED_BRIEF`; None: every design). ``both_worlds``:
    s* in both worlds for the optimized physical-world families and the compared controllers too
    (:data:`DESIGN_RUNS`, :data:`COMPARED`; else the ideal world's s* is measured for the
    ideal-world designs only). The default plan starts from the shipped gait and walks
    the brief set, s* to 0.25, sized for 6 minutes on 2 cores; :meth:`full` designs the gait,
    searches the robot and CLF-QP families and walks everything, s* to 0.1 in both worlds.
    """

    gait: str = "shipped"
    gait_nodes: int = 200
    budget_paper: tuple = (500, 2000)
    budget_robust: tuple = (750, 2000)
    budget_physical: tuple = (500, 1500)
    restarts: int = 3
    top_k: int = 2
    basin_max: float = 6.0
    basin_tol: float = 0.25
    walk_steps: int = 15
    grid: int = 3
    grid_steps: int = 10
    grid_a: float = 3.5
    grid_b: float = 0.06
    ramp_steps: int = 40
    seed: int = 1
    robot: str = "shipped"
    robot_rounds: tuple = ROBOT_ROUNDS
    clf: str = "shipped"
    clf_rounds: tuple = CLF_ROUNDS
    loop_variants: int = 2
    loop_robots: int = 4
    loop_seed: int = 1
    loop_tol: float = 0.5
    loop_rates: tuple = ()
    loop_all: bool = False
    walked: tuple | None = WALKED_BRIEF
    both_worlds: bool = False

    @classmethod
    def quick(cls) -> "Plan":
        return cls(gait="shipped", budget_paper=(40, 40), budget_robust=(40, 40), budget_physical=(16, 16), restarts=1,
                   top_k=1, basin_max=2.0, basin_tol=0.5, walk_steps=12, grid=3, grid_steps=3, ramp_steps=4,
                   loop_variants=2, loop_robots=2, loop_rates=(),
                   robot_rounds=({"budget": (8, 8), "robot_n": 2, "robot_steps": 6, "sigma0": 0.1},),
                   clf_rounds=({"budget": (8, 8), "robot_n": 2, "robot_steps": 6, "sigma0": 0.1},))

    @classmethod
    def full(cls) -> "Plan":
        """The larger run (``biped-oc reproduce --full``): the robot family searched, every loop
        variant for every design, 100 drawn robots, s* to 0.1 and more control rates."""
        return cls(gait="design", budget_paper=FULL_BUDGETS[0], budget_robust=FULL_BUDGETS[1],
                   budget_physical=FULL_BUDGETS[2], robot="search", clf="search", walked=None, both_worlds=True,
                   basin_tol=0.1, grid=7, loop_variants=len(LOOP_VARIANTS), loop_robots=100, loop_tol=0.1,
                   loop_rates=(250.0, 2000.0, 4000.0), loop_all=True)


#: The plan fields each stage depends on: a stage whose fields changed is recomputed, and so
#: is every later stage (they depend on it).
STAGE_FIELDS = {
    "gait": ("gait", "gait_nodes"),
    "designs": ("budget_paper", "budget_robust", "budget_physical", "restarts", "top_k", "basin_max", "basin_tol",
                "walk_steps", "seed"),
    "basins": ("basin_max", "basin_tol", "walk_steps", "grid", "grid_steps", "grid_a", "grid_b", "walked",
               "both_worlds"),
    "robot": ("robot", "robot_rounds", "seed", "top_k", "walk_steps", "basin_max", "basin_tol"),
    "clf": ("clf", "clf_rounds", "seed", "top_k", "walk_steps"),
    "convergence": ("walk_steps", "walked"),
    "ramps": ("ramp_steps", "walked"),
    "loops": ("loop_variants", "loop_robots", "loop_seed", "loop_tol", "loop_rates", "loop_all", "basin_max",
              "walk_steps", "ramp_steps", "walked"),
}


def walk_options(world: str) -> WalkOptions:
    return WalkOptions(world=World.physical() if world == "physical" else World.ideal())


class Reproduction:
    """The staged run; see the module docstring.

    Args:
        outdir: the report folder.
        plan: the sizes (:class:`Plan`).
        executor: where walks and evaluations run (default: a local pool of ``workers``).
        robot: the robot (default: the paper's).
        fresh: recompute every stage.
        overview: also write ``index.html`` one folder up, linking every robot's report there.
        log: where progress lines go.
    """

    def __init__(self, outdir, plan: Plan | None = None, executor: Executor | None = None, *, robot: Biped | None = None,
                 workers: int = 2, fresh: bool = False, overview: bool = False, log=print):
        from .robots import load_robot

        self.out = Path(outdir)
        self.out.mkdir(parents=True, exist_ok=True)
        self.plan = plan or Plan()
        self.robot = load_robot() if robot is None else robot
        self.ex = executor
        self.workers = workers
        self.log = log
        self.overview = overview
        self.timing = {}
        self._dirty = fresh  # once a stage is recomputed, every later stage is too
        self._context: Context | None = None
        self._lock = threading.RLock()
        if fresh:
            shutil.rmtree(self.out / "checkpoints", ignore_errors=True)

    @property
    def gait_path(self) -> Path:
        return self.out / "gait.json"

    @property
    def designs_path(self) -> Path:
        return self.out / "designs.json"

    @property
    def context(self) -> Context:
        """The run's context (robot, the designed gait, the designs once made)."""
        with self._lock:  # the walking studies ask for it from their threads
            if self._context is None:
                designs = self.designs_path if self.designs_path.exists() else None
                self._context = Context.load(self.robot, self.gait_path, designs)
            return self._context

    def _key(self, name: str) -> dict:
        plan = asdict(self.plan)
        key = {"plan": {k: _jsonable(plan[k]) for k in STAGE_FIELDS[name]}, "robot": self.robot.identity()}
        if name == "designs":  # the families searched
            key["runs"] = json.loads(json.dumps(DESIGN_RUNS))
        if name in ("basins", "convergence", "ramps", "loops"):  # other walked designs, other results
            key["designs"] = {"walked": json.loads(json.dumps({"worlds": WORLD, "ramped": RAMP_DESIGNS})),
                              "digest": self._designs_digest()}
        if name == "ramps":
            key["library"] = {"designs": list(LIBRARY_DESIGNS), "brief": list(LIBRARY_BRIEF),
                              "digest": _library_digest(self.robot), "schedules": _schedules_digest(self.robot)}
        if name == "loops":
            key["loops"] = json.loads(json.dumps({"variants": LOOP_VARIANTS, "designs": LOOP_DESIGNS, "brief": LOOP_BRIEF}))
        return key

    def _designs_digest(self) -> str | None:
        """SHA-256 of the run's design file's designs without their records (what is walked:
        a derived design's resolved options, e.g. the chosen lean gain, included)."""
        if not self.designs_path.exists():
            return None
        files = DesignFile.load(self.designs_path)
        body = {n: {c: {k: v for k, v in d.to_dict().items() if k != "record"} for c, d in sorted(e.items())
                    if c.startswith("case")} for n, e in sorted(files.sets.items())}
        return hashlib.sha256(json.dumps(body, sort_keys=True).encode()).hexdigest()

    def _stored(self, name: str):
        """The stage's stored data if it was made with this plan and robot and no earlier stage
        was recomputed; else None (and every later stage is recomputed too)."""
        path = self.out / f"stage_{name}.json"
        if path.exists() and not self._dirty:
            stored, key = read_json(path, "stage record"), self._key(name)
            if {k: stored.get(k) for k in key} == key:
                self.log(f"[{name}] done before: {path.name} (resume)")
                self.timing[name] = stored["elapsed_s"]
                return stored["data"]
            self.log(f"[{name}] was made with another plan, robot or design set: recomputing it and the later stages")
        self._dirty = True
        self._context = None
        return None

    def _timed(self, name: str, fn):
        t0 = time.perf_counter()
        res = fn()
        self.timing[name] = time.perf_counter() - t0
        path = self.out / f"stage_{name}.json"
        write_json_atomic(path, {"elapsed_s": self.timing[name], **self._key(name), "data": res})
        self.log(f"[{name}] done in {self.timing[name]:.0f} s")
        return json.loads(path.read_text())["data"]

    def _stages(self, stages: dict) -> list:
        """Run the stages ``name -> fn`` (in order of dependence: a recomputed one recomputes the
        later ones); those that run, run side by side on the executor (they must depend on earlier
        stages only), each recording its own wall time."""
        out = {name: self._stored(name) for name in stages}
        todo = [name for name in stages if out[name] is None]
        for name in todo:
            self.log(f"[{name}] running ...")
        out.update(zip(todo, run_concurrently([functools.partial(self._timed, n, stages[n]) for n in todo], self.ex)))
        return [out[name] for name in stages]

    def run(self) -> dict:
        t0 = time.perf_counter()
        with executor_or_pool(self.ex, self.workers) as ex:
            self.ex = ex
            (gait,) = self._stages({"gait": self.gait})
            (designs,) = self._stages({"designs": self.designs})
            self._write_designs(designs)
            (robot,) = self._stages({"robot": functools.partial(self.robot_designs, designs)})
            self._write_designs(designs, robot)
            (clf,) = self._stages({"clf": functools.partial(self.clf_stage, robot)})
            self._write_designs(designs, robot, clf)
            from .report import submit_walk_figures, write_report

            worlds = {"ideal": World.ideal().to_dict(), "physical": World.physical().to_dict()}
            figures = []

            def convergence():  # the walks' figures are drawn while the other studies run
                conv = self.convergence()
                figures.extend(submit_walk_figures(ex, self.out, {"convergence": conv, "worlds": worlds}, self.context.gait))
                return conv

            # the walking studies depend on the designs only: they share the workers
            basins, conv, ramps, loops = self._stages({"basins": functools.partial(self.basins, designs),
                                                       "convergence": convergence, "ramps": self.ramps,
                                                       "loops": self.loops})
            results = {"plan": asdict(self.plan), "robot": self.robot.identity(), "gait": gait, "designs": designs,
                       "robot_family": robot, "clf_family": clf, "basins": basins, "convergence": conv, "ramps": ramps, "loops": loops,
                       "paper": PAPER, "worlds": worlds,
                       "timing_s": {k: self.timing[k] for k in STAGE_FIELDS if k in self.timing}, "versions": versions()}
            write_json_atomic(self.out / "results.json", results)
            write_report(self.out, results, self.context, log=self.log, overview=self.overview, executor=ex,
                         walk_figures=figures or None)
        self.log(f"reproduction done in {time.perf_counter() - t0:.0f} s (stages {', '.join(f'{k} {v:.0f} s' for k, v in results['timing_s'].items())}"
                 "; the walking studies run side by side)")
        return results

    # -- 1
    def gait(self) -> dict:
        from .gait import Gait
        from .gait_design import GaitSpec, check_gait, design_gait

        self.designs_path.unlink(missing_ok=True)  # designs belong to the gait they were made on
        if self.plan.gait == "shipped":
            gait = Gait.default(self.robot)
            recorded = gait.info.get("spec", {})
            spec = GaitSpec(**{k: (tuple(v) if isinstance(v, list) else v) for k, v in recorded.items()
                               if k in GaitSpec.__dataclass_fields__})
            gait.save(self.gait_path)
            return {"report": check_gait(gait, spec), "digest": gait.digest(), "path": str(self.gait_path), "source": "shipped"}
        if self.plan.gait != "design":
            from .exceptions import StateError

            raise StateError(f"plan.gait must be 'design' or 'shipped', got {self.plan.gait!r}")
        spec = GaitSpec.robust(nodes=self.plan.gait_nodes, path_every=4 if self.plan.gait_nodes >= 100 else 3)
        res = design_gait(self.robot, spec, progress=True, executor=self.ex, workers=self.workers)
        res.gait.save(self.gait_path)
        return {"report": res.report, "digest": res.gait.digest(), "path": str(self.gait_path), "source": "designed"}

    # -- 2
    def _settings(self, family: str, case: int, H_Tp) -> Settings:
        objective, options = DESIGN_RUNS[family]
        p = self.plan
        budget = {"paper": p.budget_paper, "robust": p.budget_robust, "physical": p.budget_physical}[objective][case - 1]
        return Settings.of(objective, case=case, budget=int(budget), seed=p.seed, restarts=p.restarts, H_Tp=H_Tp,
                           top_k=p.top_k, basin_max=p.basin_max, basin_tol=p.basin_tol, basin_steps=p.walk_steps, **options)

    def _family(self, family: str, position: int) -> list:
        """The two-step optimization of one design family: [Case 1 record, Case 2 record]."""
        ctx, H_Tp, out = self.context, None, []
        for case in (1, 2):
            st = self._settings(family, case, H_Tp)
            # named by gait and settings: a changed plan starts a new search, a rerun resumes its own
            key = hashlib.sha256(json.dumps([ctx.gait.digest(), asdict(st)], sort_keys=True, default=list).encode())
            ckpt = self.out / "checkpoints" / f"{family}_case{case}_{key.hexdigest()[:12]}.json"
            r = optimize(st, ctx, self.ex, checkpoint=ckpt, progress=True, position=position, workers=self.workers)
            if case == 1:
                H_Tp = r.outputs.H_Tp.tolist()
            d = r.to_dict()
            d.pop("history")
            self.log(f"  {family} case {case}: lambda_s = {d['best']['lambda_s']:.4g}"
                     + (f", s* ({st.world}) = {d['best']['s_star']:.3g}" if "s_star" in d["best"] else ""))
            out.append(d)
        return out

    def designs(self) -> dict:
        """Every family of :data:`DESIGN_RUNS`, side by side on the executor."""
        out = {}
        runs = run_concurrently([functools.partial(self._family, f, i) for i, f in enumerate(DESIGN_RUNS)], self.ex)
        for family, results in zip(DESIGN_RUNS, runs):
            for case, d in enumerate(results, start=1):
                out[f"{family}_case{case}"] = d
        return out

    def _write_designs(self, designs: dict, robot: dict | None = None, clf: dict | None = None) -> None:
        """The run's design file ``designs.json``: the optimized families (from the designs stage's
        record), the ``robot`` and ``clf`` families (from their stages' records, once made;
        ``default`` names the robot family) and the :data:`DERIVED` ones whose base is made
        (cheap, so made on every run: a resumed run with other derived designs gets them)."""
        aliases = dict(ALIASES) if robot else {**ALIASES, "default": ROBOT_BASE}
        files = DesignFile(robot=self.robot.identity(), gait_digest=self.context.gait.digest(), aliases=aliases,
                           source=f"design file {self.designs_path}")
        for family in DESIGN_RUNS:
            for case in (1, 2):
                r = OptimizationResult.from_dict(designs[f"{family}_case{case}"])
                st = r.settings
                files.put(r.design(family), note=f"biped-oc reproduce: {OBJECTIVE_LABEL[st['objective']]}, "
                                                 f"{st['world']} world, {st['phase']} phase, two-step")
        searched = {ROBOT_FAMILY: f"warm-started at the {ROBOT_BASE} design, two-step",
                    CLF_FAMILY: f"the CLF-QP on the {ROBOT_FAMILY} outputs, its gains, c and weight searched"}
        for family, stage in ((ROBOT_FAMILY, robot), (CLF_FAMILY, clf)):
            for case in (1, 2) if stage else ():
                note = stage["note"] if stage["source"] == "shipped" else (
                    f"biped-oc reproduce: robot objective (walks of drawn robots in a sampled loop), physical world, "
                    f"{searched[family]}")
                files.put(_stage_design(stage, case, family), note=note)
        for name, (base, over) in DERIVED.items():
            if base not in files.sets:
                continue
            if over.get("regulator") == "LEAN_GAINS":
                k, measured = lean_gain(self.robot, self.context.gait, files.get(base, 1), files.get(base, 2))
                if robot is None:
                    self.log(f"  {name}: lambda_s with the lean gain k [s]: {measured}; chosen: {k}")
                if k is None:
                    continue
                over = {**over, "regulator": k}
            for case in (1, 2):
                b = files.get(base, case)  # its record measured the base design: kept under its name
                record = {"derived_from": base, "overrides": over, "world": WORLD[name], "base_record": b.record}
                files.put(b.with_(name=name, record=record, **over), note=f"the {base} design with {over}")
        files.save(self.designs_path)
        self._context = None

    # -- 2b
    def _shipped_family(self, family: str, base: str | None = None) -> dict | None:
        """The shipped designs of ``family`` as a stage record when they were made on this run's
        gait, or on a gait within :data:`GAIT_CARRY_TOL` of it (the same request designed on
        another machine: SLSQP's last digits differ between hosts; the designs are then carried
        over unchanged, and the record says from which gait and how far); with ``base``, only
        if they are on the outputs and the extension of the run's ``base`` designs. Else None."""
        from .design import shipped_designs
        from .exceptions import StateError
        from .gait import Gait

        ctx = self.context
        try:
            shipped = shipped_designs(self.robot)
            got = [shipped.get(family, case) for case in (1, 2)]
        except StateError:
            return None
        if base is not None and not all(_same_outputs(d, b := ctx.designs.get(base, d.case)) and d.extension == b.extension
                                        for d in got):
            return None
        record = {"source": "shipped", "note": shipped.sets[family].get("note", "")}
        if not all(d.gait_digest == ctx.gait.digest() for d in got):
            made_on = Gait.default(self.robot)
            gap = gait_distance(made_on, ctx.gait)
            if not all(d.gait_digest == made_on.digest() for d in got) or gap > GAIT_CARRY_TOL:
                return None
            got = [d.with_(gait_digest=ctx.gait.digest()) for d in got]
            record.update(carried_from=made_on.digest(), gait_distance=gap)
            self.log(f"  {family}: the shipped designs, made on the shipped gait ({gap:.2g} from this one), carried over")
        else:
            self.log(f"  {family}: the shipped designs (made on this gait; --full searches them again)")
        return {**record, **{f"case{case}": d.to_dict() for case, d in zip((1, 2), got)}}

    def _warm_rounds(self, family: str, rounds, start: dict, fields) -> dict:
        """Searches of the ``robot`` objective in ``rounds`` (Settings fields, ``budget`` per
        case), each warm-started at the last one's designs (``start``: the first's), Case 2's
        ``H_Tp`` the round's Case 1's; ``fields(case, start design)``: the family's own Settings."""
        ctx = self.context
        out = {"source": "search", "rounds": []}
        for i, rnd in enumerate(rounds):
            H_Tp, results = None, {}
            for case in (1, 2):
                own = {k: v for k, v in rnd.items() if k != "budget"}
                st = Settings.of("robot", case=case, budget=int(rnd["budget"][case - 1]), seed=self.plan.seed, restarts=1,
                                 top_k=self.plan.top_k, basin_max=6.0, basin_steps=self.plan.walk_steps,
                                 **{"basin_tol": 0.25, "H_Tp": H_Tp, **own, **fields(case, start[case])})
                st.x0 = st.parameterization().parameters(start[case]).tolist()
                key = hashlib.sha256(json.dumps([ctx.gait.digest(), asdict(st)], sort_keys=True, default=list).encode())
                ckpt = self.out / "checkpoints" / f"{family}{i + 1}_case{case}_{key.hexdigest()[:12]}.json"
                r = optimize(st, ctx, self.ex, checkpoint=ckpt, progress=True, workers=self.workers)
                if case == 1:
                    H_Tp = r.outputs.H_Tp.tolist()
                d = r.to_dict()
                d.pop("history")
                self.log(f"  {family} round {i + 1} case {case}: lambda_s = {d['best']['lambda_s']:.4g}, score of "
                         f"the drawn robots {d['best'].get('robot_score')}, s* (sampled) = {d['best'].get('s_star')}")
                results[f"case{case}"] = d
                start[case] = r.design(family)
            out["rounds"].append(results)
            out.update(results)  # the last round's are the family's
        return out

    def _plan_choice(self, field: str) -> bool:
        """Whether the plan's ``field`` asks to search its family (``"search"``) or take the shipped one."""
        choice = getattr(self.plan, field)
        if choice not in ("shipped", "search"):
            from .exceptions import StateError

            raise StateError(f"plan.{field} must be 'shipped' or 'search', got {choice!r}")
        return choice == "search"

    def robot_designs(self, designs: dict) -> dict:
        """The ``robot`` family: the shipped one when it was made on this gait (``Plan.robot ==
        "shipped"``), else the two-step searches of the ``robot`` objective of ``Plan.robot_rounds``
        (:data:`ROBOT_ROUNDS`), the first warm-started at the :data:`ROBOT_BASE` designs of this run,
        each next at the last one's (Case 2's ``H_Tp`` always the round's Case 1's)."""
        if not self._plan_choice("robot"):
            if (got := self._shipped_family(ROBOT_FAMILY)) is not None:
                return got
            self.log(f"  {ROBOT_FAMILY}: no shipped designs for this gait: searching them")
        start = {case: self.context.designs.get(ROBOT_BASE, case) for case in (1, 2)}
        out = self._warm_rounds(ROBOT_FAMILY, self.plan.robot_rounds, start, lambda case, d: {})
        out["extension"] = self.choose_extension(out)
        self.log(f"  {ROBOT_FAMILY}: s* at 1 kHz by reference beyond T: {out['extension']['s_star']}; "
                 f"chosen: {out['extension']['chosen']}")
        return out

    def choose_extension(self, stage: dict) -> dict:
        """The reference beyond T of the ``robot`` family (:data:`~biped_oc.gait.EXTENSIONS`), both
        cases alike: the one whose lesser s* of the two cases is the larger, s* on the model in the
        physical world at 1 kHz with one tick of delay (the family's own measure); one that is not
        larger by more than the s* bracket's width (``Plan.basin_tol``: the search's resolution)
        keeps the extension the search ran with. A slow step (from large errors, uphill) outlasts T: on
        RABBIT the polynomials continued land it farther than a smooth stop, and its next step is
        not the fast long one whose landing impulse leaves the friction cone (A2)."""
        from .controller import Controller
        from .gait import EXTENSIONS

        ctx, p = self.context, self.plan
        designs = {case: _stage_design(stage, case, ROBOT_FAMILY) for case in (1, 2)}
        own = designs[1].extension
        opts = WalkOptions(world=World.physical(), loop=EXTENSION_LOOP)
        tasks = {(ext, case): functools.partial(
                     s_star, Controller.from_design(ctx.robot, ctx.gait, designs[case].with_(extension=ext)), self.ex,
                     s_max=p.basin_max, tol=p.basin_tol, steps=p.walk_steps, options=opts, workers=self.workers)
                 for ext in EXTENSIONS for case in (1, 2)}
        res = dict(zip(tasks, run_concurrently(list(tasks.values()), self.ex)))
        s = {ext: {f"case{case}": res[(ext, case)].s_star for case in (1, 2)} for ext in EXTENSIONS}
        best = max(EXTENSIONS, key=lambda e: (min(s[e].values()), e == own))
        chosen = best if min(s[best].values()) > min(s[own].values()) + p.basin_tol else own
        return {"chosen": chosen, "searched_with": own, "s_star": s, "tol": p.basin_tol, "loop": EXTENSION_LOOP.to_dict()}

    def clf_designs(self, robot: dict) -> dict:
        """The ``clf`` family: the CLF-QP (:mod:`biped_oc.clf`, nominal ``"zero"`` of :data:`CLF_START`) on the
        run's ``robot`` outputs and reference beyond T, its ``eps`` (``K_p``), post-impact correction, decay ``c`` and
        relaxation weight searched by the ``robot`` objective in ``Plan.clf_rounds``
        (:data:`CLF_ROUNDS`), from the robot family's gains (a correction of 0 starts at
        :data:`CLF_START_CORRECTION`: without one the min-norm law has no monodromy) and
        :data:`CLF_START`. The shipped designs when they were made on this gait and outputs
        (``Plan.clf == "shipped"``: on the same outputs and extension)."""
        if not self._plan_choice("clf"):
            if (got := self._shipped_family(CLF_FAMILY, base=ROBOT_FAMILY)) is not None:
                return got
            self.log(f"  {CLF_FAMILY}: no shipped designs for this gait and these robot outputs: searching them")
        base = {case: self.context.designs.get(ROBOT_FAMILY, case) for case in (1, 2)}
        start = {case: d.with_(controller="clf", clf=dict(CLF_START),
                               correction=d.correction or CLF_START_CORRECTION) for case, d in base.items()}

        def fields(case, d):
            return {"controller": "clf", "search_outputs": False, "search_gains": True, "search_clf": True,
                    "extension": d.extension,
                    "H_Tp": d.H_Tp.tolist(), "H_Tv": None if case == 1 else d.H_Tv.tolist(), "Kp": float(d.Kp[0]),
                    "correction": d.correction, "clf_c": d.clf.c, "clf_weight": d.clf.weight, "clf_nominal": d.clf.nominal}

        return self._warm_rounds(CLF_FAMILY, self.plan.clf_rounds, start, fields)

    def clf_stage(self, robot: dict, repeats: int = 5, states: int = 50) -> dict:
        """The ``clf`` stage: :meth:`clf_designs` and, beside it, one QP's solve time of the robot
        family's constrained controller and of the CLF-QP, each at the first ``states`` states of
        its own Fig. 2 walk (physical world) where it decides by its QP (:func:`biped_oc.bench.qp_times`:
        medians of ``repeats`` calls; measured while no other stage runs)."""
        from .bench import own_qp_times
        from .controller import Controller

        family = self.clf_designs(robot)
        ctx, solve = self.context, {}
        for case in (1, 2):
            laws = {ROBOT_FAMILY: ctx.designs.get(ROBOT_FAMILY, case), CLF_FAMILY: _stage_design(family, case, CLF_FAMILY)}
            solve[f"case{case}"] = {name: own_qp_times(Controller.from_design(ctx.robot, ctx.gait, d), states, repeats)
                                    for name, d in laws.items()}
        return {**family, "solve": solve}

    def _made(self, name: str) -> bool:
        """Whether the run's design file has the design (a derived one may not be made)."""
        return name in self.context.designs.sets

    def _walked(self, name: str) -> bool:
        """Whether the walking studies walk the design: made, and in ``Plan.walked`` (None: every one)."""
        return self._made(name) and (self.plan.walked is None or name in self.plan.walked)

    def _library(self):
        """The robot's shipped gait library around the run's gait, or None (none shipped, or
        made around another gait: a quick plan's)."""
        from .exceptions import FileFormatError
        from .library import shipped_library

        try:
            return shipped_library(self.context.gait)
        except FileFormatError:
            return None

    def _controller(self, name: str, case: int, **overrides):
        with self._lock:  # built from the studies' threads
            return self.context.controller(case, name, **overrides)

    # -- 3
    def basins(self, designs: dict) -> dict:
        """s* of every design in its worlds (those the designs stage measured are taken from its
        record: same search, same controller) and the basin maps; every search and map runs side
        by side on the executor."""
        p = self.plan
        measured = {f"{key}_{d['settings']['world']}": d["basin"] for key, d in designs.items() if d.get("basin")}
        keys, searches = [], {}  # every (design, case, world) in report order; those still to measure
        for name in filter(self._walked, WORLD):
            both = WORLD[name] == "ideal" or (p.both_worlds and (name in DESIGN_RUNS or name in COMPARED))
            for world in (("ideal", "physical") if both else ("physical",)):
                for case in (1, 2):
                    keys.append(key := f"{name}_case{case}_{world}")
                    if key not in measured:
                        searches[key] = functools.partial(
                            s_star, self._controller(name, case), self.ex, s_max=p.basin_max, tol=p.basin_tol,
                            steps=p.walk_steps, options=walk_options(world), workers=self.workers)
        a = np.linspace(0.0, p.grid_a, p.grid)
        b = np.linspace(-p.grid_b, p.grid_b, p.grid)
        maps = {f"{name}_case{case}": functools.partial(
                    basin_map, self._controller(name, case), a, b, p.grid_steps, self.ex,
                    options=walk_options(WORLD[name]), workers=self.workers)
                for name in ("robust", "physical") for case in (1, 2)}
        res = dict(zip([*searches, *maps], run_concurrently([*searches.values(), *maps.values()], self.ex)))
        s = {key: measured[key] if key in measured else res[key].to_dict() for key in keys}
        for name in filter(self._walked, WORLD):
            self.log(f"  s* of {name}: " + ", ".join(f"{k.split('_')[-1]} case {k.split('case')[1][0]} {v['s_star']:.3g}"
                                                     for k, v in s.items() if k.startswith(name + "_case")))
        return {"s_star": s, "maps": {key: {"ok": res[key]["ok"], "reasons": res[key]["reasons"],
                                             "world": WORLD[key.rsplit("_case", 1)[0]]} for key in maps},
                "a": a.tolist(), "b": b.tolist(), "direction_a": "Fig. 2 errors (q and v)",
                "direction_b": "unactuated angle q0 [rad]"}

    # -- 4
    def convergence(self) -> dict:
        p = self.plan
        jobs = []
        for name, world in ((n, w) for n, w in WORLD.items() if self._walked(n)):
            for case in (1, 2):
                npz = str(self.out / f"walk_{name}_case{case}.npz")
                opts = WalkOptions(world=walk_options(world).world, rtol=1e-7, atol=1e-8)
                jobs.append((name, case, RecordedWalkJob(self._controller(name, case), 1.0, p.walk_steps, npz, opts)))
        # an earlier run's walks of designs this run does not walk would pass for this run's
        stale = sorted(set(self.out.glob("walk_*_case[12].npz")) - {Path(j.npz) for *_, j in jobs})
        for path in stale:
            path.unlink()
        if stale:
            self.log(f"  removed {len(stale)} walks of an earlier run that this one does not make: "
                     + ", ".join(path.name for path in stale))
        res = list(self.ex.map(recorded_walk, [j for *_, j in jobs]))
        return {"walks": [{"design": name, "case": case, "world": WORLD[name], "scale": 1.0, **r}
                          for (name, case, _), r in zip(jobs, res)]}

    # -- 5
    def ramps(self) -> dict:
        p = self.plan
        library = self._library()
        ramped = [(name, None) for name in RAMP_DESIGNS] + [
            (name, library) for name in LIBRARY_DESIGNS if library and (p.walked is None or name in LIBRARY_BRIEF)]
        jobs = []
        for name, lib in ((n, lib) for n, lib in ramped if self._walked(n)):
            for case in (1, 2):
                c = self._controller(name, case)
                c = c if lib is None else c.adaptive(lib)
                opts = WalkOptions(world=walk_options(WORLD[name]).world, rtol=1e-7, atol=1e-8, start_tolerance=0.03)
                jobs += [(name, case, lib is not None, RampJob(c, kind, rate, p.ramp_steps, opts)) for kind, rate in RAMPS]
        res = bounded_map(self.ex, ramp, [j for *_, j in jobs], self.workers)  # the s* rounds go first
        return {"runs": [{"design": name, "case": case, "world": WORLD[name], **({"library": True} if lib else {}),
                          **r.to_dict()} for (name, case, lib, _), r in zip(jobs, res)]}


    # -- 6
    def loops(self) -> dict:
        """The controller as a robot runs it (see the module docstring), physical world: per design,
        case and loop variant the s* search and the drawn robots' walks side by side on the executor."""
        from .plants import ModelSpread, draw_plants
        from .studies import ensemble

        p = self.plan
        variants = list(LOOP_VARIANTS)[: p.loop_variants]
        world = World.physical()
        plants = {}
        for name in variants:
            spread = LOOP_VARIANTS[name][3]
            if spread not in plants:
                plants[spread] = draw_plants(self.robot, p.loop_robots, p.loop_seed, ModelSpread.percent(spread),
                                             self.context.gait)
        everyone = [n for n in LOOP_DESIGNS + LOOP_BRIEF if self._walked(n)]
        plan = {n: (variants if (n in LOOP_DESIGNS or p.loop_all) else variants[:1]) for n in everyone}
        searches, walks = {}, {}
        for name, mine in plan.items():
            for case in (1, 2):
                c = self._controller(name, case)
                for v in mine:
                    rate, delay, sensed, spread = LOOP_VARIANTS[v]
                    opts = WalkOptions(world=world, loop=Loop.sampled(rate, delay, sensed))
                    key = f"{name}_case{case}|{v}"
                    walks[key] = functools.partial(ensemble, c, plants[spread], self.ex, options=opts,
                                                   steps=p.walk_steps, workers=self.workers)
                    # s* walks the model, on the exact state: one per loop, for the designs of every variant
                    if (name in LOOP_DESIGNS or p.loop_all) and spread == LOOP_VARIANTS[variants[0]][3] and (
                            not sensed or p.loop_all):
                        searches[key] = functools.partial(s_star, c, self.ex, s_max=p.basin_max, tol=p.loop_tol,
                                                          steps=p.walk_steps, options=opts, workers=self.workers)
                if name in LOOP_DESIGNS:
                    for rate in p.loop_rates:
                        searches[f"{name}_case{case}|{rate:g} Hz"] = functools.partial(
                            s_star, c, self.ex, s_max=p.basin_max, tol=p.loop_tol, steps=p.walk_steps,
                            options=WalkOptions(world=world, loop=Loop.sampled(rate, 1, False)), workers=self.workers)
        ramp_jobs = []
        for name in (n for n in LOOP_DESIGNS if self._walked(n)):
            for case in (1, 2):
                opts = WalkOptions(world=world, loop=Loop.sampled(*LOOP_VARIANTS[variants[0]][:3]), start_tolerance=0.03)
                ramp_jobs += [(name, case, RampJob(self._controller(name, case), kind, r, p.ramp_steps, opts))
                              for kind, r in RAMPS]
        ramp_task = functools.partial(bounded_map, self.ex, ramp, [j for *_, j in ramp_jobs], self.workers)
        res = run_concurrently([*searches.values(), *walks.values(), ramp_task], self.ex)
        stars, shares = dict(zip(searches, res)), dict(zip(walks, res[len(searches):-1]))
        for name in everyone:
            self.log(f"  loops of {name}: " + "; ".join(
                f"case {k.split('case')[1][0]} {k.split('|')[1]}: share {shares[k].share:.2f}" for k in walks
                if k.startswith(name + "_case")))
        return {"world": world.to_dict(), "variants": {v: Loop.sampled(*LOOP_VARIANTS[v][:3]).to_dict() | {
                    "spread": ModelSpread.percent(LOOP_VARIANTS[v][3]).to_dict()} for v in variants},
                "robots": p.loop_robots, "seed": p.loop_seed,
                "s_star": {k: v.to_dict() for k, v in stars.items()}, "ensembles": {k: v.to_dict() for k, v in shares.items()},
                "rates": {"designs": [n for n in LOOP_DESIGNS if self._walked(n)], "rates": list(p.loop_rates)},
                "ramps": [{"design": n, "case": c, "loop": variants[0], **r.to_dict()}
                          for (n, c, _), r in zip(ramp_jobs, res[-1])]}


def _library_digest(robot: Biped) -> str | None:
    """SHA-256 of the robot's shipped gait library file (None: it has none)."""
    from .library import library_path

    return _file_digest(library_path(robot))


def _schedules_digest(robot: Biped) -> str | None:
    """SHA-256 of the robot's shipped output schedules (:mod:`biped_oc.schedule`; None: it has none)."""
    from .schedule import schedules_path

    return _file_digest(schedules_path(robot))


def _file_digest(path: Path) -> str | None:
    """SHA-256 of a file's bytes (None: no such file)."""
    return hashlib.sha256(path.read_bytes()).hexdigest() if path.is_file() else None


def lean_gain(robot: Biped, gait, case1, case2) -> tuple[float | None, dict]:
    """The ``physical_lean`` gain (:data:`LEAN_TOLERANCE`) for the physical designs ``case1``,
    ``case2``, and the ``lambda_s`` it measured, by gain (0: without the lean)."""
    from .controller import Controller
    from .stability import monodromy

    def lam(k):
        return [round(float(monodromy(Controller.from_design(robot, gait, d.with_(regulator=k))).lambda_s), 4)
                for d in (case1, case2)]

    measured = {0.0: lam(0.0)}
    base = measured[0.0]
    for k in LEAN_GAINS:
        measured[k] = lam(k)
        if all(m <= b + LEAN_TOLERANCE for m, b in zip(measured[k], base)):
            return k, measured
    return None, measured


def _jsonable(x):
    """``x`` as its JSON round trip (tuples become lists, at any depth): what a stage record stores."""
    return json.loads(json.dumps(x))


def _same_outputs(a: Design, b: Design) -> bool:
    """Whether two designs have the same output function (``H_Tp``, ``H_Tv``)."""
    same = np.array_equal(a.H_Tp, b.H_Tp)
    return same and (a.H_Tv is None) == (b.H_Tv is None) and (a.H_Tv is None or np.array_equal(a.H_Tv, b.H_Tv))


def _stage_design(stage: dict, case: int, family: str) -> Design:
    """A family's design from its stage record (a search's result or the shipped design)."""
    entry = stage[f"case{case}"]
    if stage["source"] != "search":
        return Design.from_dict(entry, name=family)
    design = OptimizationResult.from_dict(entry).design(family)
    if "extension" not in stage:
        return design
    choice = stage["extension"]
    return design.with_(extension=choice["chosen"], record={**design.record, "extension_choice": choice})


def gait_distance(a, b, samples: int = 101) -> float:
    """The largest difference of two gaits' positions [rad] and velocities [rad/s] over one step
    (``samples`` phases; infinite when their step times differ)."""
    if a.T != b.T:
        return float("inf")
    gap = 0.0
    for t in np.linspace(0.0, a.T, samples):
        qa, va, _ = a.evaluate(t)
        qb, vb, _ = b.evaluate(t)
        gap = max(gap, float(np.abs(qa - qb).max()), float(np.abs(va - vb).max()))
    return gap
