"""Reproduce Section IV in one report: gait, both optimizations, convergence, basins, robustness.

Stages (each writes its result into the report folder and is skipped on a rerun, so an
interrupted run resumes; ``fresh=True`` recomputes):

1. ``gait``: design the gait from scratch (:func:`biped_oc.gait_design.design_gait`).
2. ``designs``: the two-step optimization (Case 1 H_Tp, then Case 2 H_Tv with H_Tp
   fixed) with the paper's objective and with the robust one; monodromy eigenvalues
   and the basin measure s* of each of the four designs, written as a design file
   ``designs.json`` (usable as ``--design`` with ``--gait gait.json``).
3. ``convergence``: 15 steps from the Fig. 2 errors (and from s* when s* < 1), the
   distance to the orbit per step against ``lambda_s^k``, the last two steps (Fig. 3).
4. ``basins``: walk success on a grid of initial errors ``a E_fig2 + b e_q0``.
5. ``ramps``: a COM force growing 0.5 N per step, a slope growing +-1 deg per step,
   until a fall or 40 steps (Fig. 4).
6. the report: PNG figures, ``results.json``, ``index.html`` (with the walk animations).

The robot is the run's one input besides the plan (``--robot NAME|FILE.urdf``); every
stage record stores the plan and the robot's digest, and a stage made with other ones is
recomputed with all later stages. Walks and basin points run through a
``concurrent.futures.Executor`` (local processes or a dask cluster), each given the
context (robot, gait, design). All walks use the paper's idealization (no
unilateral-contact or friction limits during single support: ``ground_checks=False``).
"""

from __future__ import annotations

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
from .studies import (DEG, RampJob, RecordedWalkJob, WalkOptions, basin_map, executor_or_pool, ramp, recorded_walk,
                      s_star)

PAPER = {
    "case1": {"eigenvalues": [1.00, 0.95, 0.72, 0, 0, 0, 0, 0, 0, 0], "lambda_s": 0.95},
    "case2": {"eigenvalues": [1.00, 0.57, 0.5, 0.5, 0.48, 0.48, 0.0012, 0, 0, 0], "lambda_s": 0.57},
}
OBJECTIVES = ("paper", "robust")
#: The plan fields each stage depends on: a stage whose fields changed is recomputed, and so
#: is every later stage (they depend on it).
STAGE_FIELDS = {
    "gait": ("gait", "gait_nodes"),
    "designs": ("budget1", "budget2", "restarts", "basin_max", "basin_tol", "walk_steps", "seed"),
    "convergence": ("walk_steps",),
    "basins": ("grid", "grid_steps", "grid_a", "grid_b"),
    "ramps": ("ramp_steps",),
}
RAMPS = (("force", 0.5), ("force", -0.5), ("slope", DEG), ("slope", -DEG))
"""The Fig. 4 experiments: (kind, growth per step) in [N] and [rad]."""


@dataclass
class Plan:
    """Sizes of the reproduction (``quick()`` for CI).

    ``gait`` is ``"design"`` (design it from scratch with ``gait_nodes`` RK4 nodes) or
    ``"shipped"`` (start from the gait shipped for the robot).
    """

    gait: str = "design"
    gait_nodes: int = 200
    budget1: int = 2000
    budget2: int = 3000
    restarts: int = 4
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
        return cls(gait_nodes=60, budget1=200, budget2=300, restarts=2, basin_max=2.0, basin_tol=0.5, walk_steps=6,
                   grid=3, grid_steps=4, ramp_steps=6)


class Reproduction:
    """The staged run; see the module docstring.

    Args:
        outdir: the report folder.
        robot: the robot (default: the paper's).
        plan: the sizes (:class:`Plan`).
        executor: where walks and evaluations run (default: a local pool of ``workers``).
        fresh: recompute every stage.
        log: where progress lines go.
    """

    def __init__(self, outdir, plan: Plan | None = None, executor: Executor | None = None, *, robot: Biped | None = None,
                 workers: int = 2, fresh: bool = False, log=print):
        from .robots import load_robot

        self.out = Path(outdir)
        self.out.mkdir(parents=True, exist_ok=True)
        self.plan = plan or Plan()
        self.robot = load_robot() if robot is None else robot
        self.ex = executor
        self.workers = workers
        self.log = log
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
        key = {"plan": {k: plan[k] for k in STAGE_FIELDS[name]}, "robot": self.robot.identity()}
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
            conv = self._stage("convergence", self.convergence)
            basins = self._stage("basins", self.basins)
            ramps = self._stage("ramps", self.ramps)
        results = {"plan": asdict(self.plan), "robot": self.robot.identity(), "gait": gait, "designs": designs,
                   "convergence": conv, "basins": basins, "ramps": ramps, "paper": PAPER, "timing_s": self.timing,
                   "versions": versions()}
        write_json_atomic(self.out / "results.json", results)
        from .report import write_report

        write_report(self.out, results, self.context, log=self.log)
        return results

    # -- 1
    def gait(self) -> dict:
        from .gait import Gait
        from .gait_design import GaitSpec, check_gait, design_gait

        self.designs_path.unlink(missing_ok=True)  # designs belong to the gait they were made on
        if self.plan.gait == "shipped":
            gait = Gait.default(self.robot)
            spec = GaitSpec(**{k: v for k, v in gait.info.get("spec", {}).items() if k in GaitSpec.__dataclass_fields__})
            gait.save(self.gait_path)
            return {"report": check_gait(gait, spec), "digest": gait.digest(), "path": str(self.gait_path), "source": "shipped"}
        if self.plan.gait != "design":
            from .exceptions import StateError

            raise StateError(f"plan.gait must be 'design' or 'shipped', got {self.plan.gait!r}")
        spec = GaitSpec(nodes=self.plan.gait_nodes, path_every=4 if self.plan.gait_nodes >= 100 else 3)
        res = design_gait(self.robot, spec, progress=True)
        res.gait.save(self.gait_path)
        return {"report": res.report, "digest": res.gait.digest(), "path": str(self.gait_path), "source": "designed"}

    # -- 2
    def designs(self) -> dict:
        p, ctx = self.plan, self.context
        out = {}
        files = DesignFile(robot=self.robot.identity(), gait_digest=ctx.gait.digest(), aliases={"default": "robust"},
                           source=f"design file {self.designs_path}")
        for objective in OBJECTIVES:
            H_Tp = None
            for case in (1, 2):
                st = Settings(case=case, objective=objective, budget=p.budget1 if case == 1 else p.budget2, seed=p.seed,
                              restarts=p.restarts, H_Tp=H_Tp, basin_max=p.basin_max, basin_tol=p.basin_tol,
                              basin_steps=p.walk_steps)
                ckpt = self.out / "checkpoints" / f"{objective}_case{case}_{ctx.gait.digest()[:12]}.json"
                r = optimize(st, ctx, self.ex, checkpoint=ckpt, progress=True, workers=self.workers)
                if case == 1:
                    H_Tp = r.outputs.H_Tp.tolist()
                d = r.to_dict()
                if "s_star" not in r.best:  # paper designs: measure s* too
                    b = s_star(ctx.controller(case, r.design()), self.ex, s_max=p.basin_max, tol=p.basin_tol,
                               steps=p.walk_steps, options=WalkOptions(), workers=self.workers)
                    d["best"]["s_star"] = b.s_star
                    d["basin"] = b.to_dict()
                d.pop("history")
                out[f"{objective}_case{case}"] = d
                design = r.design(objective)
                files.put(design.with_(record={**design.record, "s_star": d["best"]["s_star"]}),
                          note=f"biped-oc reproduce: {objective} objective, two-step")
                self.log(f"  {objective} case {case}: lambda_s = {d['best']['lambda_s']:.4g}, s* = {d['best']['s_star']:.3g}")
        files.save(self.designs_path)
        self._context = None
        return out

    def _controller(self, key: str):
        objective, case = key.rsplit("_case", 1)
        return self.context.controller(int(case), objective)

    # -- 3
    def convergence(self) -> dict:
        p = self.plan
        jobs = []
        for name, d in self.context_designs().items():
            scales = [1.0] + ([d["best"]["s_star"]] if 0 < d["best"]["s_star"] < 1 else [])
            for s in scales:
                jobs.append((name, RecordedWalkJob(self._controller(name), s, p.walk_steps,
                                                   str(self.out / f"walk_{name}_s{s:.2f}.npz"))))
        res = list(self.ex.map(recorded_walk, [j for _, j in jobs]))
        return {"walks": [{"design": name, "scale": j.scale, **r} for (name, j), r in zip(jobs, res)]}

    def context_designs(self) -> dict:
        return read_json(self.out / "stage_designs.json", "stage record")["data"]

    # -- 4
    def basins(self) -> dict:
        p = self.plan
        a = np.linspace(0.0, p.grid_a, p.grid)
        b = np.linspace(-p.grid_b, p.grid_b, p.grid)
        out = {"a": a.tolist(), "b": b.tolist(), "direction_a": "Fig. 2 errors (q and v)",
               "direction_b": "unactuated angle q0 [rad]", "maps": {}}
        for name in ("robust_case1", "robust_case2"):
            m = basin_map(self._controller(name), a, b, p.grid_steps, self.ex, workers=self.workers)
            out["maps"][name] = m["ok"]
            out["maps"][name + "_reasons"] = m["reasons"]
        return out

    # -- 5
    def ramps(self) -> dict:
        p = self.plan
        jobs = [(name, RampJob(self._controller(name), kind, rate, p.ramp_steps))
                for name in self.context_designs() for kind, rate in RAMPS]
        res = list(self.ex.map(ramp, [j for _, j in jobs]))
        return {"runs": [{"design": name, **r.to_dict()} for (name, _), r in zip(jobs, res)]}
