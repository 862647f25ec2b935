"""Reproduce Section IV in one report: gait, both optimizations, convergence, basins, robustness.

Stages (each writes its result into the report folder and is skipped on a rerun, so an
interrupted run resumes; ``fresh=True`` recomputes):

1. ``gait``: design the gait from scratch (:func:`biped_oc.gait_design.design_gait`).
2. ``designs``: the two-step optimization (Case 1 H_Tp, then Case 2 H_Tv with H_Tp
   fixed) with the paper's objective and with the robust one; monodromy eigenvalues
   and the basin measure s* of each of the four designs.
3. ``convergence``: 15 steps from the Fig. 2 errors (and from s* when s* < 1), the
   distance to the orbit per step against ``lambda_s^k``, the last two steps (Fig. 3).
4. ``basins``: walk success on a grid of initial errors ``a E_fig2 + b e_q0``.
5. ``ramps``: a COM force growing 0.5 N per step, a slope growing +-1 deg per step,
   until a fall or 40 steps (Fig. 4).
6. the report: PNG figures, ``results.json``, ``index.html`` (with the walk animations).

Walks and basin points run through a ``concurrent.futures.Executor`` (local processes
or a dask cluster). All walks use the paper's idealization (no unilateral-contact or
friction limits during single support: ``ground_checks=False``) unless stated.
"""

from __future__ import annotations

import json
import time
from concurrent.futures import Executor, ProcessPoolExecutor
from dataclasses import asdict, dataclass
from pathlib import Path

import numpy as np

from .io import versions, write_json_atomic
from .optimization import BASIN_START_TOLERANCE, Settings, _context, basin, optimize, walk_from
from .outputs import Outputs
from .studies import E_Q, E_V

PAPER = {
    "case1": {"eigenvalues": [1.00, 0.95, 0.72, 0, 0, 0, 0, 0, 0, 0], "lambda_s": 0.95},
    "case2": {"eigenvalues": [1.00, 0.57, 0.5, 0.5, 0.48, 0.48, 0.0012, 0, 0, 0], "lambda_s": 0.57},
}
DEG = np.pi / 180


@dataclass
class Plan:
    """Sizes of the reproduction (``quick()`` for CI)."""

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


# --------------------------------------------------------------------------- worker functions (top level: picklable)
def full_walk(spec: dict, scale: float, steps: int, gait_path: str, out_npz: str) -> dict:
    """15-step walk from ``scale`` x Fig. 2 errors; saves the trajectory, returns per-step data."""
    from .controller import Controller
    from .stability import monodromy
    from .studies import fig2_walk

    robot, gait = _context(gait_path)
    c = Controller(robot, gait, Outputs.from_dict(spec), Kp=40000.0)
    res, summ = fig2_walk(c, scale, steps, ground_checks=False, start_tolerance=BASIN_START_TOLERANCE)
    res.save(out_npz)
    return {**summ.to_dict(), "speeds": res.speeds().tolist(), "lambda_s": monodromy(c).lambda_s, "npz": out_npz,
            "max_abs_y_last_step": float(np.max(np.abs(res.y[res.step == res.step.max()]))) if res.y.size else None}


def ramp_walk(spec: dict, kind: str, rate: float, steps: int, gait_path: str) -> dict:
    """Walk from the orbit with a force [N] or slope [rad] growing by ``rate`` per step."""
    from .controller import Controller
    from .simulation import simulate

    robot, gait = _context(gait_path)
    c = Controller(robot, gait, Outputs.from_dict(spec), Kp=40000.0)
    q0, v0, _ = gait.evaluate(0.0)
    sched = (lambda k: rate * (k + 1))
    kw = {"force": sched} if kind == "force" else {"slope": sched}
    res = simulate(c, q0, v0, steps=steps, ground_checks=False, **kw)
    n = len(res.steps)
    at_fall = rate * (n + 1) if res.fell else None
    return {"kind": kind, "rate": rate, "steps": n, "fell": res.fell, "fall_reason": res.fall_reason,
            "value_at_fall": at_fall, "speeds": res.speeds().tolist(), "values": [rate * (k + 1) for k in range(n)]}


# --------------------------------------------------------------------------- stages
class Reproduction:
    """The staged run; see the module docstring."""

    def __init__(self, outdir, plan: Plan | None = None, executor: Executor | None = None, *, workers: int = 2,
                 fresh: bool = False, log=print):
        self.out = Path(outdir)
        self.out.mkdir(parents=True, exist_ok=True)
        self.plan = plan or Plan()
        self.ex = executor
        self.workers = workers
        self.fresh = fresh
        self.log = log
        self.timing = {}
        self._dirty = fresh  # once a stage is recomputed, every later stage is too
        if fresh:
            import shutil

            shutil.rmtree(self.out / "checkpoints", ignore_errors=True)

    def _stage(self, name: str, fn):
        path = self.out / f"stage_{name}.json"
        plan = asdict(self.plan)
        if path.exists() and not self._dirty:
            stored = json.loads(path.read_text())
            if stored.get("plan") == plan:
                self.log(f"[{name}] done before: {path.name} (resume)")
                self.timing[name] = stored["elapsed_s"]
                return stored["data"]
            self.log(f"[{name}] was made with another plan: recomputing it and the later stages")
        self._dirty = True
        self.log(f"[{name}] running ...")
        t0 = time.perf_counter()
        res = fn()
        self.timing[name] = time.perf_counter() - t0
        write_json_atomic(path, {"elapsed_s": self.timing[name], "plan": plan, "data": res})
        self.log(f"[{name}] done in {self.timing[name]:.0f} s")
        return json.loads(path.read_text())["data"]

    @property
    def gait_path(self) -> str:
        return str(self.out / "gait.json")

    def run(self) -> dict:
        own = self.ex is None
        if own:
            self.ex = ProcessPoolExecutor(self.workers)
        try:
            gait = self._stage("gait", self.gait)
            designs = self._stage("designs", self.designs)
            conv = self._stage("convergence", lambda: self.convergence(designs))
            basins = self._stage("basins", lambda: self.basins(designs))
            ramps = self._stage("ramps", lambda: self.ramps(designs))
        finally:
            if own:
                self.ex.shutdown()
        results = {"plan": asdict(self.plan), "gait": gait, "designs": designs, "convergence": conv, "basins": basins,
                   "ramps": ramps, "paper": PAPER, "timing_s": self.timing, "versions": versions()}
        write_json_atomic(self.out / "results.json", results)
        from .report import write_report

        write_report(self.out, results, log=self.log)
        return results

    # -- 1
    def gait(self) -> dict:
        from .gait_design import GaitSpec, design_gait

        spec = GaitSpec(nodes=self.plan.gait_nodes, path_every=4 if self.plan.gait_nodes >= 100 else 3)
        res = design_gait(spec=spec, progress=True)
        res.gait.save(self.gait_path)
        return {"report": res.report, "digest": res.gait.digest(), "path": self.gait_path}

    # -- 2
    def designs(self) -> dict:
        p = self.plan
        out = {}
        for objective in ("paper", "robust"):
            H_Tp = None
            for case in (1, 2):
                st = Settings(case=case, objective=objective, budget=p.budget1 if case == 1 else p.budget2, seed=p.seed,
                              restarts=p.restarts, H_Tp=H_Tp, basin_max=p.basin_max, basin_tol=p.basin_tol,
                              basin_steps=p.walk_steps)
                gait_tag = json.loads((self.out / "stage_gait.json").read_text())["data"]["digest"][:12]
                r = optimize(st, self.ex, checkpoint=self.out / "checkpoints" / f"{objective}_case{case}_{gait_tag}.json",
                             progress=True, gait_path=self.gait_path, workers=self.workers)
                if case == 1:
                    H_Tp = r.outputs.H_Tp.tolist()
                d = r.to_dict()
                if "s_star" not in r.best:  # paper designs: measure s* too
                    b = basin(r.outputs, self.ex, s_max=p.basin_max, tol=p.basin_tol, steps=p.walk_steps,
                              gait_path=self.gait_path, workers=self.workers)
                    d["best"]["s_star"] = b["s_star"]
                    d["basin"] = b
                d.pop("history")
                out[f"{objective}_case{case}"] = d
                self.log(f"  {objective} case {case}: lambda_s = {d['best']['lambda_s']:.4g}, s* = {d['best']['s_star']:.3g}")
        return out

    def _spec(self, d: dict) -> dict:
        return {"H_Tp": d["H_Tp"], "H_Tv": d["H_Tv"], "name": d["settings"]["objective"]}

    # -- 3
    def convergence(self, designs: dict) -> dict:
        p = self.plan
        jobs = []
        for name, d in designs.items():
            scales = [1.0] + ([d["best"]["s_star"]] if 0 < d["best"]["s_star"] < 1 else [])
            for s in scales:
                jobs.append((name, s, str(self.out / f"walk_{name}_s{s:.2f}.npz")))
        res = list(self.ex.map(full_walk, [self._spec(designs[j[0]]) for j in jobs], [j[1] for j in jobs],
                               [p.walk_steps] * len(jobs), [self.gait_path] * len(jobs), [j[2] for j in jobs]))
        return {"walks": [{"design": j[0], "scale": j[1], **r} for j, r in zip(jobs, res)]}

    # -- 4
    def basins(self, designs: dict) -> dict:
        p = self.plan
        a = np.linspace(0.0, p.grid_a, p.grid)
        b = np.linspace(-p.grid_b, p.grid_b, p.grid)
        e0 = np.eye(5)[0]
        out = {"a": a.tolist(), "b": b.tolist(), "direction_a": "Fig. 2 errors (q and v)",
               "direction_b": "unactuated angle q0 [rad]", "maps": {}}
        for name in ("robust_case1", "robust_case2"):
            spec = self._spec(designs[name])
            pts = [(ai, bi) for bi in b for ai in a]
            res = list(self.ex.map(walk_from, [spec] * len(pts), [ai * E_Q + bi * e0 for ai, bi in pts],
                                   [ai * E_V for ai, _ in pts], [p.grid_steps] * len(pts), [self.gait_path] * len(pts)))
            out["maps"][name] = np.array([r["ok"] for r in res]).reshape(p.grid, p.grid).astype(int).tolist()
            out["maps"][name + "_reasons"] = [r["reason"] for r in res]
        return out

    # -- 5
    def ramps(self, designs: dict) -> dict:
        p = self.plan
        jobs = [(name, kind, rate) for name in designs for kind, rate in
                (("force", 0.5), ("force", -0.5), ("slope", DEG), ("slope", -DEG))]
        res = list(self.ex.map(ramp_walk, [self._spec(designs[j[0]]) for j in jobs], [j[1] for j in jobs],
                               [j[2] for j in jobs], [p.ramp_steps] * len(jobs), [self.gait_path] * len(jobs)))
        return {"runs": [{"design": j[0], **r} for j, r in zip(jobs, res)]}
