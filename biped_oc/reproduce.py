"""Reproduce Section IV in one report, in the paper's ideal world and in the physical one.

Stages (each writes its result into the report folder and is skipped on a rerun, so an
interrupted run resumes; ``fresh=True`` recomputes):

1. ``gait``: design the gait from scratch (:func:`biped_oc.gait_design.design_gait`, the
   shipped request :meth:`~biped_oc.gait_design.GaitSpec.robust`), or take the shipped one.
2. ``designs``: the two-step optimization (Case 1 H_Tp, then Case 2 H_Tv with H_Tp fixed)
   for each design family of :data:`DESIGN_RUNS`: the paper's objective and the robust one
   (ideal world, the paper's controller), the physical objective (physical world, the
   constrained controller, K_p and the post-impact correction searched) with the time phase
   and with the state phase. The derived designs of :data:`DERIVED` reuse their output
   matrices with other options. Written as a design file ``designs.json`` (usable as
   ``--design`` with ``--gait gait.json``).
3. ``basins``: s* of every design in the ideal and the physical world, and basin maps.
4. ``convergence``: the Fig. 2 walk of every design in its world (the distance to the orbit
   per step against ``lambda_s^k``, the last two steps: Fig. 3).
5. ``ramps``: a COM force growing 0.5 N per step, a slope growing +-1 deg per step, both
   signs, until a fall or 40 steps (Fig. 4), for the designs of :data:`RAMP_DESIGNS` in
   their worlds.
6. the report: PNG figures, ``results.json``, ``index.html`` (with the walk animations).

The robot is the run's one input besides the plan (``--robot NAME|FILE.urdf``); every
stage record stores the plan fields it uses and the robot's digest, and a stage made with
other ones is recomputed with all later stages. Walks and evaluations run through a
``concurrent.futures.Executor`` (local processes or a dask cluster), each given the context.
Every number the report shows says its world: *ideal* (stance foot glued, unlimited torque,
as in the paper) or *physical* (unilateral contact with friction 0.7, |u| <= 100 N m).
"""

from __future__ import annotations

import hashlib
import json
import shutil
import time
from concurrent.futures import Executor
from dataclasses import asdict, dataclass
from pathlib import Path

import numpy as np

from .context import Context
from .design import DesignFile
from .io import read_json, versions, write_json_atomic
from .model import Biped
from .optimization import Settings, optimize
from .simulation import World
from .studies import (DEG, RampJob, RecordedWalkJob, WalkOptions, basin_map, executor_or_pool, ramp, recorded_walk,
                      s_star)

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
DERIVED = {
    "paper_qp": ("paper", {"controller": "qp", "extension": "hold"}),
    "paper_state": ("paper", {"phase": "state", "extension": "hold"}),
    "robust_state": ("robust", {"phase": "state", "extension": "hold"}),
}
"""Designs made of another's outputs and gains with other options: the paper's design made
physical by the constrained controller (K_p = 40000 kept), and the state-phase versions."""
WORLD = {"paper": "ideal", "robust": "ideal", "paper_state": "ideal", "robust_state": "ideal",
         "physical": "physical", "physical_state": "physical", "paper_qp": "physical"}
"""The world each design is walked in (for the Fig. 2 walk and the ramps)."""
ALIASES = {"default": "physical", "default_state": "physical_state"}
RAMP_DESIGNS = ("paper", "robust", "robust_state", "physical", "physical_state", "paper_qp")
RAMPS = (("force", 0.5), ("force", -0.5), ("slope", DEG), ("slope", -DEG))
"""The Fig. 4 experiments: (kind, growth per step) in [N] and [rad]."""
OBJECTIVE_LABEL = {"paper": "paper objective", "robust": "robust objective", "physical": "physical objective"}


@dataclass
class Plan:
    """Sizes of the reproduction (``quick()`` for CI).

    ``gait`` is ``"design"`` (design it from scratch with ``gait_nodes`` RK4 nodes) or
    ``"shipped"`` (start from the gait shipped for the robot). Budgets are (Case 1, Case 2)
    objective evaluations per design family.
    """

    gait: str = "design"
    gait_nodes: int = 200
    budget_paper: tuple = (1000, 6000)
    budget_robust: tuple = (1500, 6000)
    budget_physical: tuple = (1000, 3000)
    restarts: int = 3
    top_k: int = 2
    basin_max: float = 6.0
    basin_tol: float = 0.1
    walk_steps: int = 15
    grid: int = 7
    grid_steps: int = 10
    grid_a: float = 3.5
    grid_b: float = 0.06
    ramp_steps: int = 40
    seed: int = 1

    @classmethod
    def quick(cls) -> "Plan":
        return cls(gait="shipped", budget_paper=(40, 40), budget_robust=(40, 40), budget_physical=(16, 16), restarts=1,
                   top_k=1, basin_max=2.0, basin_tol=0.5, walk_steps=12, grid=3, grid_steps=3, ramp_steps=4)


#: The plan fields each stage depends on: a stage whose fields changed is recomputed, and so
#: is every later stage (they depend on it).
STAGE_FIELDS = {
    "gait": ("gait", "gait_nodes"),
    "designs": ("budget_paper", "budget_robust", "budget_physical", "restarts", "top_k", "basin_max", "basin_tol",
                "walk_steps", "seed"),
    "basins": ("basin_max", "basin_tol", "walk_steps", "grid", "grid_steps", "grid_a", "grid_b"),
    "convergence": ("walk_steps",),
    "ramps": ("ramp_steps",),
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
        if self._context is None:
            designs = self.designs_path if self.designs_path.exists() else None
            self._context = Context.load(self.robot, self.gait_path, designs)
        return self._context

    def _stage(self, name: str, fn):
        path = self.out / f"stage_{name}.json"
        plan = asdict(self.plan)
        key = {"plan": {k: _jsonable(plan[k]) for k in STAGE_FIELDS[name]}, "robot": self.robot.identity()}
        if path.exists() and not self._dirty:
            stored = read_json(path, "stage record")
            if {"plan": stored.get("plan"), "robot": stored.get("robot")} == key:
                self.log(f"[{name}] done before: {path.name} (resume)")
                self.timing[name] = stored["elapsed_s"]
                return stored["data"]
            self.log(f"[{name}] was made with another plan or robot: recomputing it and the later stages")
        self._dirty = True
        self._context = None
        self.log(f"[{name}] running ...")
        t0 = time.perf_counter()
        res = fn()
        self.timing[name] = time.perf_counter() - t0
        write_json_atomic(path, {"elapsed_s": self.timing[name], **key, "data": res})
        self.log(f"[{name}] done in {self.timing[name]:.0f} s")
        return json.loads(path.read_text())["data"]

    def run(self) -> dict:
        with executor_or_pool(self.ex, self.workers) as ex:
            self.ex = ex
            gait = self._stage("gait", self.gait)
            designs = self._stage("designs", self.designs)
            basins = self._stage("basins", self.basins)
            conv = self._stage("convergence", self.convergence)
            ramps = self._stage("ramps", self.ramps)
        results = {"plan": asdict(self.plan), "robot": self.robot.identity(), "gait": gait, "designs": designs,
                   "basins": basins, "convergence": conv, "ramps": ramps, "paper": PAPER, "worlds": {
                       "ideal": World.ideal().to_dict(), "physical": World.physical().to_dict()},
                   "timing_s": self.timing, "versions": versions()}
        write_json_atomic(self.out / "results.json", results)
        from .report import write_report

        write_report(self.out, results, self.context, log=self.log, overview=self.overview)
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
        res = design_gait(self.robot, spec, progress=True)
        res.gait.save(self.gait_path)
        return {"report": res.report, "digest": res.gait.digest(), "path": str(self.gait_path), "source": "designed"}

    # -- 2
    def _settings(self, family: str, case: int, H_Tp) -> Settings:
        objective, options = DESIGN_RUNS[family]
        p = self.plan
        budget = {"paper": p.budget_paper, "robust": p.budget_robust, "physical": p.budget_physical}[objective][case - 1]
        return Settings.of(objective, case=case, budget=int(budget), seed=p.seed, restarts=p.restarts, H_Tp=H_Tp,
                           top_k=p.top_k, basin_max=p.basin_max, basin_tol=p.basin_tol, basin_steps=p.walk_steps, **options)

    def designs(self) -> dict:
        ctx = self.context
        out = {}
        files = DesignFile(robot=self.robot.identity(), gait_digest=ctx.gait.digest(), aliases=dict(ALIASES),
                           source=f"design file {self.designs_path}")
        for family in DESIGN_RUNS:
            H_Tp = None
            for case in (1, 2):
                st = self._settings(family, case, H_Tp)
                # named by gait and settings: a changed plan starts a new search, a rerun resumes its own
                key = hashlib.sha256(json.dumps([ctx.gait.digest(), asdict(st)], sort_keys=True, default=list).encode())
                ckpt = self.out / "checkpoints" / f"{family}_case{case}_{key.hexdigest()[:12]}.json"
                r = optimize(st, ctx, self.ex, checkpoint=ckpt, progress=True, workers=self.workers)
                if case == 1:
                    H_Tp = r.outputs.H_Tp.tolist()
                d = r.to_dict()
                d.pop("history")
                out[f"{family}_case{case}"] = d
                files.put(r.design(family), note=f"biped-oc reproduce: {OBJECTIVE_LABEL[st.objective]}, "
                                                 f"{st.world} world, {st.phase} phase, two-step")
                self.log(f"  {family} case {case}: lambda_s = {d['best']['lambda_s']:.4g}"
                         + (f", s* ({st.world}) = {d['best']['s_star']:.3g}" if "s_star" in d["best"] else ""))
        for name, (base, over) in DERIVED.items():
            for case in (1, 2):
                b = files.get(base, case)  # its record measured the base design: kept under its name
                record = {"derived_from": base, "overrides": over, "world": WORLD[name], "base_record": b.record}
                files.put(b.with_(name=name, record=record, **over), note=f"the {base} design with {over}")
        files.save(self.designs_path)
        self._context = None
        return out

    def _controller(self, name: str, case: int):
        return self.context.controller(case, name)

    # -- 3
    def basins(self) -> dict:
        p = self.plan
        out = {"s_star": {}, "maps": {}}
        for name in WORLD:
            worlds = ("ideal", "physical") if name not in ("paper_qp",) else ("physical",)
            for world in worlds:
                for case in (1, 2):
                    b = s_star(self._controller(name, case), self.ex, s_max=p.basin_max, tol=p.basin_tol,
                               steps=p.walk_steps, options=walk_options(world), workers=self.workers)
                    out["s_star"][f"{name}_case{case}_{world}"] = b.to_dict()
            self.log(f"  s* of {name}: " + ", ".join(f"{k.split('_')[-1]} case {k.split('case')[1][0]} {v['s_star']:.3g}"
                                                     for k, v in out["s_star"].items() if k.startswith(name + "_case")))
        a = np.linspace(0.0, p.grid_a, p.grid)
        b = np.linspace(-p.grid_b, p.grid_b, p.grid)
        out.update({"a": a.tolist(), "b": b.tolist(), "direction_a": "Fig. 2 errors (q and v)",
                    "direction_b": "unactuated angle q0 [rad]"})
        for name in ("robust", "physical"):
            for case in (1, 2):
                key = f"{name}_case{case}"
                m = basin_map(self._controller(name, case), a, b, p.grid_steps, self.ex, options=walk_options(WORLD[name]),
                              workers=self.workers)
                out["maps"][key] = {"ok": m["ok"], "reasons": m["reasons"], "world": WORLD[name]}
        return out

    # -- 4
    def convergence(self) -> dict:
        p = self.plan
        jobs = []
        for name, world in WORLD.items():
            for case in (1, 2):
                npz = str(self.out / f"walk_{name}_case{case}.npz")
                opts = WalkOptions(world=walk_options(world).world, rtol=1e-7, atol=1e-8)
                jobs.append((name, case, RecordedWalkJob(self._controller(name, case), 1.0, p.walk_steps, npz, opts)))
        res = list(self.ex.map(recorded_walk, [j for *_, j in jobs]))
        return {"walks": [{"design": name, "case": case, "world": WORLD[name], "scale": 1.0, **r}
                          for (name, case, _), r in zip(jobs, res)]}

    # -- 5
    def ramps(self) -> dict:
        p = self.plan
        jobs = []
        for name in RAMP_DESIGNS:
            for case in (1, 2):
                opts = WalkOptions(world=walk_options(WORLD[name]).world, rtol=1e-7, atol=1e-8, start_tolerance=0.03)
                for kind, rate in RAMPS:
                    jobs.append((name, case, RampJob(self._controller(name, case), kind, rate, p.ramp_steps, opts)))
        res = list(self.ex.map(ramp, [j for *_, j in jobs]))
        return {"runs": [{"design": name, "case": case, "world": WORLD[name], **r.to_dict()}
                         for (name, case, _), r in zip(jobs, res)]}


def _jsonable(x):
    return list(x) if isinstance(x, tuple) else x
