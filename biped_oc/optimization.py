"""Output-function optimization (Section III-B): the paper's objective and a robust one.

Effective parameters (a structural fact the paper does not state; verified in the
tests): with ``K_p`` (and ``K_d``) multiples of the identity, replacing the four output
rows ``Y = H H_T`` by ``S Y`` (``S`` invertible 4 x 4) leaves the closed loop unchanged.

* Case 1: the closed loop depends only on the null space of ``Y_p = H H_Tp``, a
  direction ``n`` in R^5 (4 effective parameters; the first row of ``H_Tp`` never
  matters). We search ``n`` and build ``H_Tp = [n; N]`` with ``N`` an orthonormal basis
  of ``n``'s complement (an orthogonal, hence nonsingular, matrix).
* Case 2 (the paper's second step, ``H_Tp`` fixed): ``Y_p`` fixed leaves no gauge, so the
  20 entries of ``Y_v = H H_Tv`` are searched; ``H_Tv``'s first row is the unit null
  vector of ``Y_v`` (nonsingular whenever ``Y_v`` has rank 4). The search starts at
  ``Y_v = Y_p / k`` (``y = Y_p (e + de/dt / k)``, k = 20).

Objectives (minimized with CMA-ES from the ``cma`` package; candidates are evaluated
through a ``concurrent.futures.Executor``):

* ``paper``: ``lambda_s``, the largest step-map eigenvalue modulus, with A1-A3 enforced
  (a penalty ``10 + lambda_s`` when they fail, 100 when the decoupling matrix is singular).
* ``robust``: ``max(lambda_s, floor) + w_gain log10(sigma_max(D P_scaled)) +
  w_cond log10(cond_max / 100)_+``, where ``D P_scaled`` is the step-map Jacobian with
  velocities scaled by the step time (a dimensionless transient gain) and ``cond_max``
  the worst decoupling-matrix conditioning along the orbit; the best candidates are then
  ranked by their basin measure ``s*`` (walks of the full simulation, in parallel).

Runs are reproducible (seeded) and resumable: every evaluated candidate is written to a
JSON checkpoint; a resumed run replays the same seeded CMA-ES iterations and takes the
values from the checkpoint instead of recomputing them.
"""

from __future__ import annotations

import functools
import time
from concurrent.futures import Executor, ProcessPoolExecutor
from dataclasses import asdict, dataclass, field
from pathlib import Path

import numpy as np

from .exceptions import BipedOCError
from .model import NQ, NU
from .outputs import H, Outputs



# --------------------------------------------------------------------------- parameterizations
def case1_outputs(x, name: str = "") -> Outputs:
    """Case 1 outputs from a null direction ``x`` (5,) of ``H H_Tp`` (any nonzero scale)."""
    n = np.asarray(x, dtype=float)
    n = n / np.linalg.norm(n)
    _, _, Vt = np.linalg.svd(n[None, :])
    return Outputs(np.vstack([n, Vt[1:]]), None, name)


def case1_parameters(out: Outputs) -> np.ndarray:
    """The unit null direction of ``H H_Tp`` (inverse of :func:`case1_outputs` up to sign)."""
    _, _, Vt = np.linalg.svd(out.Yp)
    n = Vt[-1]
    return n * np.sign(n[np.argmax(np.abs(n))])


def case2_outputs(H_Tp, x, name: str = "") -> Outputs:
    """Case 2 outputs with fixed ``H_Tp`` and ``H H_Tv = x.reshape(4, 5)``."""
    Yv = np.asarray(x, dtype=float).reshape(NU, NQ)
    _, _, Vt = np.linalg.svd(Yv)
    return Outputs(H_Tp, np.vstack([Vt[-1], Yv]), name)


def case2_start(H_Tp, k: float = 20.0) -> np.ndarray:
    """Start of the Case 2 search: ``Y_v = Y_p / k``."""
    return (H @ np.asarray(H_Tp, dtype=float) / k).ravel()


# --------------------------------------------------------------------------- settings and evaluation
@dataclass
class Settings:
    """Everything that defines an optimization run (stored in the result file).

    Attributes:
        case: 1 (search H_Tp) or 2 (search H_Tv, H_Tp fixed).
        objective: "paper" or "robust".
        budget: number of objective evaluations; each restart stops after the CMA-ES
            generation in which its share is reached (so a run may exceed it by a population).
        seed: CMA-ES seed.
        sigma0: initial CMA-ES step (Case 2: relative to the RMS of the start parameters).
        popsize: CMA-ES population (None: the default 4 + 3 ln n).
        restarts: independent CMA-ES runs sharing the budget (the objective is multimodal):
            the first starts at ``x0``, the others at seeded random points.
        intervals: Radau steps of the monodromy during the search (the result is re-evaluated at 160).
        H_Tp: fixed H_Tp for Case 2 (5, 5).
        x0: start parameters (None: Case 1 the shipped "hand_picked" design, Case 2 ``Y_v = Y_p / 20``).
        Kp: proportional gain.
        lambda_floor, w_gain, w_cond: robust-objective constants.
        top_k: robust: number of best distinct candidates whose basin s* is measured.
        basin_steps, basin_max, basin_tol: s* settings (walk length, largest s tried, bisection tolerance).
    """

    case: int = 1
    objective: str = "paper"
    budget: int = 400
    seed: int = 1
    sigma0: float = 0.3
    popsize: int | None = None
    intervals: int = 80
    H_Tp: list | None = None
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

    def validate(self) -> None:
        if self.case not in (1, 2):
            raise ValueError(f"case must be 1 or 2, got {self.case}")
        if self.objective not in ("paper", "robust"):
            raise ValueError(f"objective must be 'paper' or 'robust', got {self.objective!r}")
        if self.case == 2 and self.H_Tp is None:
            raise ValueError("Case 2 needs the fixed H_Tp (the Case 1 result): the paper's two-step procedure")
        if self.budget < 1:
            raise ValueError("budget must be positive")
        if int(self.seed) != self.seed or self.seed < 1:
            raise ValueError(f"seed must be a positive integer (cma treats 0 as 'seed from the clock'), got {self.seed}")

    def outputs(self, x) -> Outputs:
        if self.case == 1:
            return case1_outputs(x)
        return case2_outputs(np.array(self.H_Tp), x)

    def start(self, restart: int = 0) -> np.ndarray:
        if restart > 0:
            rng = np.random.default_rng([self.seed, restart])
            if self.case == 1:
                return rng.normal(size=NQ)
            base = case2_start(self.H_Tp)
            return base * (1.0 + 0.5 * rng.normal(size=base.size))
        if self.x0 is not None:
            return np.asarray(self.x0, dtype=float)
        if self.case == 1:  # a fixed start, independent of what the package ships as default
            return case1_parameters(Outputs.default(1, "hand_picked"))
        return case2_start(self.H_Tp)


def _context(gait_path: str | None):
    """Per-process robot and gait (cached: workers build them once; a rewritten gait file is reloaded)."""
    import os

    stamp = None if gait_path is None else (os.stat(gait_path).st_mtime_ns, os.stat(gait_path).st_size)
    return _context_cached(gait_path, stamp)


@functools.lru_cache(maxsize=4)
def _context_cached(gait_path: str | None, stamp):
    from .gait import Gait
    from .model import Biped

    robot = Biped.default()
    gait = Gait.load(gait_path, robot) if gait_path else Gait.default(robot)
    return robot, gait


def _scaled_gain(DP: np.ndarray, T: float) -> float:
    S = np.diag(np.r_[np.ones(NQ), np.full(NQ, T)])
    return float(np.linalg.norm(S @ DP @ np.linalg.inv(S), 2))


def evaluate(settings: dict, x, gait_path: str | None = None, intervals: int | None = None) -> dict:
    """Objective of one candidate (a top-level function: it runs in worker processes).

    Returns a JSON-able dict: ``f`` (the objective), ``lambda_s``, ``gain``, ``cond``,
    ``stable``, eigenvalue moduli, and ``error`` when the candidate is invalid.
    """
    from .controller import Controller
    from .stability import monodromy

    s = Settings(**settings)
    robot, gait = _context(gait_path)
    x = np.asarray(x, dtype=float)
    try:
        out = s.outputs(x)
        m = monodromy(Controller(robot, gait, out, Kp=s.Kp), intervals or s.intervals)
    except (BipedOCError, np.linalg.LinAlgError) as exc:
        return {"f": 100.0, "error": str(exc), "x": x.tolist()}
    gain = _scaled_gain(m.step_map, gait.T)
    lam = m.lambda_s
    if not np.isfinite(lam) or not np.isfinite(gain):
        return {"f": 100.0, "error": "non-finite monodromy", "x": x.tolist()}
    if s.objective == "paper":
        f = lam
    else:
        f = max(lam, s.lambda_floor) + s.w_gain * np.log10(max(gain, 1.0)) + s.w_cond * max(0.0, np.log10(m.decoupling_cond / 100.0))
    if not (m.a1_ok and m.a2_ok and m.a3_ok):
        f = 10.0 + min(lam, 1e3)
    return {
        "f": float(f), "lambda_s": lam, "gain": gain, "cond": m.decoupling_cond, "stable": m.stable,
        "monodromy_moduli": np.abs(m.eigenvalues).tolist(), "unit_distance": m.unit_distance,
        "step_moduli": np.abs(m.step_eigenvalues).tolist(), "x": x.tolist(),
    }


# --------------------------------------------------------------------------- the basin measure s*
#: How far under the ground the trailing (lifting) foot may start in basin studies [m].
#: The Fig. 2 error direction lowers it by 1.17 cm per unit of s in this package's
#: coordinates; with simulate()'s default of 3 cm every s* would be capped near 2.6.
BASIN_START_TOLERANCE = 0.1

def walk_from(outputs: dict, dq, dv, steps: int, gait_path: str | None = None, tol: float = 1e-3,
              Kp: float = 40000.0) -> dict:
    """Walk ``steps`` steps from the gait's post-impact state plus (dq, dv) (a top-level worker function).

    Success: no fall and the final post-impact state within ``tol`` of the gait's. A start
    the simulator refuses (e.g. a knee under the ground) is a failure with its reason.
    """
    from .controller import Controller
    from .simulation import simulate
    from .studies import step_distances

    robot, gait = _context(gait_path)
    c = Controller(robot, gait, Outputs.from_dict(outputs), Kp=Kp)
    q0, v0, _ = gait.evaluate(0.0)
    try:
        res = simulate(c, q0 + np.asarray(dq), v0 + np.asarray(dv), steps=steps, ground_checks=False, rtol=1e-6,
                       atol=1e-8, start_tolerance=BASIN_START_TOLERANCE)
    except BipedOCError as exc:
        return {"ok": False, "reason": str(exc), "steps": 0}
    d = step_distances(gait, res)
    ok = (not res.fell) and d.size > 0 and d[-1] < tol
    return {"ok": bool(ok), "reason": res.fall_reason or ("" if ok else "did not converge"), "steps": len(res.steps),
            "peak_torque": res.peak_torque, "final_distance": float(d[-1]) if d.size else None}


def walks(controller_spec: dict, scale: float, steps: int, tol: float = 1e-3, gait_path: str | None = None) -> dict:
    """:func:`walk_from` ``scale`` times the Fig. 2 errors (the points of the s* search)."""
    from .studies import E_Q, E_V

    r = walk_from(controller_spec["outputs"], scale * E_Q, scale * E_V, steps, gait_path, tol,
                  controller_spec.get("Kp", 40000.0))
    return {"scale": scale, **r}


def basin(outputs: Outputs, executor: Executor | None = None, *, s_max: float = 3.0, tol: float = 0.05,
          steps: int = 15, Kp: float = 40000.0, gait_path: str | None = None, workers: int = 2) -> dict:
    """The basin measure s*: the largest multiple of the Fig. 2 errors that walks and converges.

    A parallel section search: each round evaluates ``workers`` scales spread inside the
    current bracket [lo, hi] (lo walks, hi does not), through ``executor``.
    Assumes success is monotone in s along the bracket (checked only at the evaluated points).
    """
    spec = {"outputs": outputs.to_dict(), "Kp": Kp}
    own = executor is None
    ex = executor or ProcessPoolExecutor(workers)
    try:
        lo, hi, trials = 0.0, s_max, []
        first = list(ex.map(walks, [spec], [s_max], [steps], [1e-3], [gait_path]))[0]
        trials.append(first)
        if first["ok"]:
            return {"s_star": s_max, "bracket": [s_max, None], "trials": trials, "capped": True}
        while hi - lo > tol:
            pts = list(np.linspace(lo, hi, workers + 2)[1:-1])
            res = list(ex.map(walks, [spec] * len(pts), pts, [steps] * len(pts), [1e-3] * len(pts), [gait_path] * len(pts)))
            trials += res
            for r in res:  # ascending scales
                if r["ok"]:
                    lo = max(lo, r["scale"])
            above = [r["scale"] for r in res if not r["ok"] and r["scale"] > lo]
            hi = min(above) if above else hi
        return {"s_star": lo, "bracket": [lo, hi], "trials": trials, "capped": False}
    finally:
        if own:
            ex.shutdown()


# --------------------------------------------------------------------------- the search
@dataclass
class OptimizationResult:
    settings: dict
    best: dict
    outputs: Outputs
    history: list
    evaluations: int
    elapsed_s: float
    basin: dict | None = None
    candidates: list = field(default_factory=list)

    def to_dict(self) -> dict:
        from .io import versions

        return {
            "format": "biped_oc.optimization/1",
            "settings": self.settings,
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


def _key(x) -> str:
    return ",".join(repr(float(v)) for v in np.asarray(x).ravel())


def _load_checkpoint(path: Path | None, settings: Settings) -> dict:
    import json

    if path is None or not path.exists():
        return {}
    d = json.loads(path.read_text())
    if d.get("settings") != asdict(settings):
        raise ValueError(f"checkpoint {path} was written with other settings; use another file or the same settings")
    return d.get("evaluations", {})


def optimize(settings: Settings, executor: Executor | None = None, *, checkpoint=None, progress: bool = False,
             gait_path: str | None = None, workers: int = 2) -> OptimizationResult:
    """Run CMA-ES on the chosen objective (see the module docstring).

    Args:
        settings: :class:`Settings`.
        executor: where candidates are evaluated (default: a local process pool of
            ``workers``; pass a dask ``Client.get_executor()`` to scale out).
        checkpoint: JSON file updated after every generation; an existing file with the
            same settings resumes the run.
        progress: show a progress bar.
        gait_path: gait file (default: the shipped gait).
    """
    import cma

    from .io import write_json_atomic
    from .gait import Gait

    settings.validate()
    t0 = time.perf_counter()
    ckpt = Path(checkpoint) if checkpoint else None
    cache = _load_checkpoint(ckpt, settings)
    sdict = asdict(settings)
    own = executor is None
    ex = executor or ProcessPoolExecutor(workers)
    bar = None
    if progress:
        from tqdm import tqdm

        bar = tqdm(total=settings.budget, desc=f"optimize case {settings.case} ({settings.objective})", unit="eval")
    history, n_eval = [], 0
    try:
        x_first = settings.start(0)  # the start is a candidate too: the result is never worse
        if _key(x_first) not in cache:
            cache[_key(x_first)] = list(ex.map(evaluate, [sdict], [x_first], [gait_path]))[0]
        n_eval += 1
        for restart in range(settings.restarts):
            per_run = (settings.budget - n_eval) // (settings.restarts - restart)
            opts = {"seed": settings.seed + 1000 * restart, "verbose": -9, "maxfevals": per_run, "tolfun": 1e-12, "tolx": 1e-12}
            if settings.popsize:
                opts["popsize"] = settings.popsize
            x_start = settings.start(restart)
            # Case 2 parameters are H H_Tv entries ~ 1/k: the step is relative to their size
            sigma = settings.sigma0 * (1.0 if settings.case == 1 else float(np.sqrt(np.mean(x_start**2))))
            es = cma.CMAEvolutionStrategy(x_start, sigma, opts)
            while not es.stop():
                X = es.ask()
                todo = [x for x in X if _key(x) not in cache]
                if todo:
                    for x, r in zip(todo, ex.map(evaluate, [sdict] * len(todo), todo, [gait_path] * len(todo))):
                        cache[_key(x)] = r
                F = [cache[_key(x)]["f"] for x in X]
                es.tell(X, F)
                n_eval += len(X)
                history.append({"restart": restart, "evaluations": n_eval, "best_f": float(min(r["f"] for r in cache.values())),
                                "gen_min": float(min(F))})
                if ckpt is not None:
                    write_json_atomic(ckpt, {"settings": sdict, "evaluations": cache})
                if bar is not None:
                    bar.update(len(X))
                    bar.set_postfix(best=f"{history[-1]['best_f']:.4g}", restart=restart)
        ranked = sorted(cache.values(), key=lambda r: r["f"])
        if "error" in ranked[0] or not ranked[0].get("stable", False):
            raise RuntimeError(
                f"no stable candidate in {len(ranked)} evaluations (best: {ranked[0].get('error') or ranked[0]['f']}); "
                "increase the budget or change the start")
        best = evaluate(sdict, ranked[0]["x"], gait_path, intervals=160)
        result_basin, candidates = None, []
        if settings.objective == "robust":
            picked = _distinct(ranked, settings.top_k)
            for r in picked:
                out = settings.outputs(r["x"])
                b = basin(out, ex, s_max=settings.basin_max, tol=settings.basin_tol, steps=settings.basin_steps,
                          Kp=settings.Kp, gait_path=gait_path, workers=workers)
                candidates.append({**evaluate(sdict, r["x"], gait_path, intervals=160), "s_star": b["s_star"], "basin": b})
            candidates.sort(key=lambda c: (-c["s_star"], c["f"]))
            best = candidates[0]
            result_basin = best["basin"]
    finally:
        if bar is not None:
            bar.close()
        if own:
            ex.shutdown()
    out = settings.outputs(best["x"])
    out.name = f"{settings.objective}-objective case {settings.case}"
    gait = Gait.load(gait_path) if gait_path else Gait.default()
    res = OptimizationResult(sdict, {**best, "gait_digest": gait.digest()}, out, history, n_eval,
                             time.perf_counter() - t0, result_basin, candidates)
    return res


def _distinct(ranked: list, k: int, min_dist: float = 1e-2) -> list:
    """The ``k`` best stable candidates that differ in parameters by at least ``min_dist``."""
    out = []
    for r in ranked:
        if "error" in r or not r.get("stable"):
            continue
        x = np.asarray(r["x"]) / (np.linalg.norm(r["x"]) or 1)
        if all(np.linalg.norm(x - np.asarray(o["x"]) / np.linalg.norm(o["x"])) > min_dist for o in out):
            out.append(r)
        if len(out) == k:
            break
    return out
