"""Benchmarks: the monodromy matrix against finite differences of the simulation, the
simulation's integrators, walks and one s* evaluation (``biped-oc bench``).

Four measurements, each on one core, each against a baseline measured in the same run:

1. **Stability analysis.** One evaluation of :func:`biped_oc.stability.monodromy` for
   the shipped outputs (after a warm-up that builds the gait's cached orbit grid; the
   cold first call is reported separately) against the central finite-difference
   Jacobian of the step map, :func:`biped_oc.stability.step_map_jacobian_fd` (20
   one-step simulations), with ``eps`` and ``rtol`` chosen so that both give the step
   eigenvalues to about the same accuracy. The accuracy of both is measured against a
   reference monodromy at 640 intervals (eigenvalues of modulus > 1e-3).
2. **Integrators of the simulation.** One walking step from a small initial error
   (:data:`DQ0`, :data:`DV0`; ground-force checks off) with simulate's default (the
   project's Radau5 at its default tolerances) and each ``solve_ivp`` method at the former
   default tolerances (:data:`SIM_RTOL`), and BDF/LSODA also at rtol 1e-12: wall time,
   right-hand-side and Jacobian evaluations, integrator steps, and the error of the landing
   state and time against a Radau run at rtol 1e-12. An explicit method that diverges
   (DOP853 in Case 2: K_p = 40000 makes the closed loop stiff) is run again with a bounded
   step.
3. **Walks** (:func:`bench_walks`). The real-time factor (simulated / wall time) of a
   15-step walk, for the paper's IO controller in the ideal world from the gait's own
   post-impact state and for the shipped physical design (QP, its own K_p and post-impact
   correction) in the physical world from the Fig. 2 errors, Cases 1 and 2, with simulate's default
   integrator and with the :data:`BASELINE` (scipy's Radau at rtol 1e-8, the former
   default): the speed-up is the ratio of their times. Accuracy of both against the
   :data:`REFERENCE` (scipy's Radau at rtol 1e-12, the same walk): the largest relative
   error of the post-impact states and the largest landing-time error.
4. **One s* evaluation** (:func:`bench_s_star`): the basin measure of the shipped physical
   design (Case 2; s_max 8, tol 0.25, 15-step walks) through an in-process
   :class:`SerialExecutor`, with the default integrator, against its N walks simulated
   with scipy's Radau at the study's tolerances ("one s* = N walks x the baseline walk").
5. **The sampled loop** (:func:`bench_sampled`): the real-time factor of a 15-step walk of
   the shipped default design (Cases 1 and 2, physical world, from the Fig. 2 errors) at
   1 kHz with one tick of delay, on the exact state and with the robot's sensors, against
   the same walk in the continuous loop and against a plant integrated by scipy's DOP853
   over every tick (``Loop(plant_method="DOP853")``, the naive sampled loop; its walk is
   shorter, :data:`SAMPLED_BASELINE_STEPS`, and compared per simulated second), with the
   post-impact states of the RK4 plant against that reference; and the same walk in MuJoCo
   (:mod:`biped_oc.mujoco`, when the extra is installed).
6. **One QP** (:func:`bench_qp`): the constrained controller's QP and the CLF-QP's
   (:mod:`biped_oc.clf`) on the same outputs and limits, at the states where both act: the whole
   law and DAQP's solve alone; and the shipped ``robot`` and ``clf`` families' QPs, each at the
   states of its own Fig. 2 walk where it decides by its QP.
7. **The terrain** (:func:`bench_terrain`): one evaluation of a rough terrain's event
   coordinates against the ground line's, and walks of the shipped Case 2 on flat ground (the
   baseline), on ``Terrain.flat()`` and on rough ground with and without the interior look of
   the integrator's steps, per simulated second.

Timings are medians over ``repeats`` (:func:`time.perf_counter`; the integrators and the
walks use at most 3, alternating the default and the baseline; s* runs once, as do the
finite-difference Jacobian and each walk's reference). ``--quick`` uses cheaper finite
differences, one run each, 1-step walks and a coarse s* (2-step walks, tol 1). The process
is pinned to one CPU (``os.sched_setaffinity``) and BLAS/OpenMP are limited to one thread:
``main`` re-runs itself in a child process with ``OMP_NUM_THREADS=1`` (and the
OpenBLAS/MKL variables) unless they are already set, because they are read when numpy is
imported.

The command line is :mod:`biped_oc.cli.bench`; this module does the measurements.
"""

from __future__ import annotations

import importlib.util
import os
import sys
import time
from dataclasses import dataclass

import numpy as np

from .exceptions import StateError

THREAD_VARIABLES = ("OMP_NUM_THREADS", "OPENBLAS_NUM_THREADS", "MKL_NUM_THREADS")
REFERENCE_INTERVALS = 640
EIG_FLOOR = 1e-3
#: Finite-difference settings per case and mode: eps, rtol (atol = rtol / 10), method.
#: Case 1 is not stiff (closed-loop poles at -200 1/s): the explicit DOP853 is faster
#: and ~100x more accurate than Radau at equal rtol. Case 2 (poles at -K_p) needs Radau.
#: The default settings give the step eigenvalues to ~5e-6, as a monodromy at 160 intervals.
FD_SETTINGS = {
    (1, False): (3e-6, 1e-11, "DOP853"), (2, False): (3e-6, 1e-11, "Radau"),
    (1, True): (1e-5, 1e-9, "DOP853"), (2, True): (1e-5, 1e-9, "Radau"),
}
#: The initial error of the integrator comparison, added to the gait's post-impact state.
#: The step is simulated without the ground-force checks (the paper's idealization, as
#: :func:`~biped_oc.stability.step_map` does): in Case 2 even this error makes the fast
#: output transient (time constant 1/K_p = 25 us) leave the friction cone.
DQ0 = np.array([2e-3, -2e-3, 2e-3, 2e-3, -2e-3])  # [rad]
DV0 = np.array([-1e-2, 1e-2, 1e-2, -1e-2, 1e-2])  # [rad/s]
SIM_RTOL, SIM_ATOL = 1e-8, 1e-9  # the simulation's former defaults (with scipy's Radau): the baseline
REF_RTOL, REF_ATOL = 1e-12, 1e-13


def _median_time(f, repeats: int, inner: int = 1) -> float:
    """Median over ``repeats`` of the mean wall time of ``inner`` calls of ``f`` [s]."""
    times = []
    for _ in range(repeats):
        t = time.perf_counter()
        for _ in range(inner):
            f()
        times.append((time.perf_counter() - t) / inner)
    return float(np.median(times))


def _significant(ev: np.ndarray) -> np.ndarray:
    ev = np.asarray(ev)
    ev = ev[np.argsort(-np.abs(ev), kind="stable")]
    return ev[np.abs(ev) > EIG_FLOOR]


def eigenvalue_error(ev, ref) -> float:
    """Largest distance between the significant eigenvalues of ``ev`` and ``ref`` (both
    sorted by modulus, the count of ``ref``'s)."""
    r = _significant(ref)
    e = np.asarray(ev)[np.argsort(-np.abs(ev), kind="stable")][: r.size]
    return float(np.max(np.abs(e - r)))


def bench_stability(controller, repeats: int, fd: tuple[float, float, str], intervals: int) -> dict:
    """Monodromy (several interval counts) and the finite-difference Jacobian: times and accuracies."""
    from .stability import monodromy, step_map_jacobian_fd

    t = time.perf_counter()
    monodromy(controller, intervals)  # builds and caches the orbit grid
    cold = time.perf_counter() - t
    ref = monodromy(controller, REFERENCE_INTERVALS)
    rows = []
    for n in sorted({40, 80, intervals, 320}):
        res = monodromy(controller, n)
        rows.append({"intervals": n, "ms": 1e3 * _median_time(lambda: monodromy(controller, n), repeats, 10),
                     "eig_error": eigenvalue_error(res.step_eigenvalues, ref.step_eigenvalues)})
    main = next(r for r in rows if r["intervals"] == intervals)
    eps, rtol, method = fd
    t = time.perf_counter()
    DP = step_map_jacobian_fd(controller, eps=eps, rtol=rtol, atol=rtol / 10, method=method)
    fd_s = time.perf_counter() - t
    fd_err = eigenvalue_error(np.linalg.eigvals(DP), ref.step_eigenvalues)
    # the cheapest monodromy at least as accurate as the finite differences
    equal = min((r for r in rows if r["eig_error"] <= fd_err), key=lambda r: r["ms"], default=main)
    return {
        "intervals": intervals, "monodromy_ms": main["ms"], "monodromy_eig_error": main["eig_error"],
        "monodromy_cold_ms": 1e3 * cold, "monodromy_rows": rows,
        "fd_ms": 1e3 * fd_s, "fd_eig_error": fd_err, "fd_method": method,
        "fd_eps": eps, "fd_rtol": rtol, "fd_atol": rtol / 10,
        "fd_simulations": 2 * DP.shape[1],
        "ratio": 1e3 * fd_s / main["ms"],
        "equal_accuracy_intervals": equal["intervals"], "equal_accuracy_ratio": 1e3 * fd_s / equal["ms"],
        "reference_intervals": REFERENCE_INTERVALS,
        "reference_step_eigenvalues": [complex(z) for z in _significant(ref.step_eigenvalues)],
    }


def counting_controller(base):
    """A copy of the controller ``base`` (its class, design, correction and phase kept) that
    counts right-hand-side evaluations (``n_rhs``) and analytic Jacobians (``n_jac``).

    ``n_rhs`` counts the control law at the integrator's states (:meth:`_law` without the
    condition-number check, and each state of a batched :meth:`_law_batch` call): the
    right-hand side, including finite-difference Jacobians and the law evaluation that
    precedes an analytic Jacobian when the integrator does not pass ``f(x)`` (scipy). The
    simulation's per-step samples use ``check=True`` and are not counted.
    """
    import copy

    cls = type(base)

    class Counting(cls):
        def _law(self, rho, q, v, c, check):
            if not check and not self._in_batch:
                self.n_rhs += 1
            return super()._law(rho, q, v, c, check)

        def _law_batch(self, rho, q, v, c):
            self.n_rhs += len(rho)
            self._in_batch = True  # a fallback to one _law per state is not counted twice
            try:
                return super()._law_batch(rho, q, v, c)
            finally:
                self._in_batch = False

        def acceleration_jacobian(self, rho, q, v, a=None, c=None):
            self.n_jac += 1
            return super().acceleration_jacobian(rho, q, v, a=a, c=c)

    Counting.__name__ = Counting.__qualname__ = "Counting" + cls.__name__
    c = copy.copy(base)
    c.__class__ = Counting
    c.n_rhs = c.n_jac = 0
    c._in_batch = False
    return c


def integrator_methods() -> list[tuple[str, object, dict]]:
    """(label, ``method`` argument of :func:`~biped_oc.simulation.simulate`, other options).

    First simulate's default (the project's Radau5 at its default tolerances), then the
    ``solve_ivp`` methods at :data:`SIM_RTOL` / :data:`SIM_ATOL` unless the options say otherwise.
    ``simulate`` passes its analytic Jacobian for the method names "Radau", "BDF" and
    "LSODA"; the ``Radau`` solver class (which ``solve_ivp`` also accepts) gets none, so
    scipy approximates the Jacobian by finite differences of the right-hand side.
    """
    from scipy.integrate import Radau

    tight = {"rtol": 1e-12, "atol": 1e-13}  # about Radau's accuracy at the default tolerances
    d = simulate_defaults()
    return [(f"{d['method']} (default), rtol {d['rtol']:g}", d["method"], {"rtol": d["rtol"], "atol": d["atol"]}),
            ("Radau + analytic jac", "Radau", {}), ("Radau, no jac", Radau, {}), ("BDF + analytic jac", "BDF", {}),
            ("LSODA + analytic jac", "LSODA", {}), ("DOP853 (explicit)", "DOP853", {}),
            ("BDF + jac, rtol 1e-12", "BDF", tight), ("LSODA + jac, rtol 1e-12", "LSODA", tight)]


#: Largest step of the explicit method's second try when it diverges [s] (stability: ``|h lambda| < ~6``).
EXPLICIT_MAX_STEP = 1e-4


def bench_integrators(controller, repeats: int) -> list[dict]:
    """One step from the post-impact state plus (DQ0, DV0) with each method.

    A method whose step falls (diverges) is reported with the reason; if the explicit
    method diverges it is tried again with ``max_step = EXPLICIT_MAX_STEP``.
    """
    from .simulation import simulate

    q0, v0, _ = controller.gait.evaluate(0.0)
    q0, v0 = q0 + DQ0, v0 + DV0
    c = counting_controller(controller)

    def simulate_step(method, rtol, atol, **kw):
        return simulate(c, q0, v0, steps=1, method=method, rtol=rtol, atol=atol, world="ideal", **kw)

    ref_res = simulate_step("Radau", REF_RTOL, REF_ATOL)
    if ref_res.fell:
        from .exceptions import IntegrationError

        raise IntegrationError(f"the reference step of the integrator comparison fell: {ref_res.fall_reason}")
    ref = ref_res.steps[0]
    x_ref = np.r_[ref.q_minus, ref.v_minus]
    rows, methods = [], integrator_methods()
    while methods:
        label, method, kw = methods.pop(0)
        kw = dict(kw)
        rtol, atol = kw.pop("rtol", SIM_RTOL), kw.pop("atol", SIM_ATOL)
        times = []
        for i in range(repeats):
            c.n_rhs = c.n_jac = 0
            t = time.perf_counter()
            res = simulate_step(method, rtol, atol, **kw)
            times.append(time.perf_counter() - t)
            if i == 0:
                n_rhs, n_jac, first = c.n_rhs, c.n_jac, res
            if res.fell:
                break
        row = {"method": label, "rtol": rtol, "ms": 1e3 * float(np.median(times)), "n_rhs": n_rhs, "n_jac": n_jac,
               "n_points": int(first.t.size), "failed": first.fall_reason}
        if first.fell:
            row.update(state_error=None, time_error=None)
            if method == "DOP853" and not kw:
                methods.insert(0, (f"DOP853, max_step {EXPLICIT_MAX_STEP:g} s", method, {"max_step": EXPLICIT_MAX_STEP}))
        else:
            s = first.steps[0]
            row.update(state_error=float(np.max(np.abs(np.r_[s.q_minus, s.v_minus] - x_ref))),
                       time_error=abs(s.t_impact - ref.t_impact))
        rows.append(row)
    return rows


# --------------------------------------------------------------------------- walks: speed and accuracy
#: Steps of the walks of :func:`bench_walks` and :func:`bench_s_star` (the studies' walks).
WALK_STEPS = 15
#: The baseline integrator: scipy's Radau with the analytic Jacobian at the former default tolerances.
BASELINE = {"method": "Radau", "rtol": SIM_RTOL, "atol": SIM_ATOL}
#: The reference of the accuracy figures (the same walk).
REFERENCE = {"method": "Radau", "rtol": REF_RTOL, "atol": REF_ATOL}
#: The designs of the walks: the paper's IO controller (ideal world) and the shipped physical
#: design (QP, its own K_p and post-impact correction; physical world).
WALK_DESIGN = "paper"
PHYSICAL_DESIGN = "physical"
#: The Fig. 2 multiple of the physical walks' initial error.
QP_SCALE = 1.0
#: s*: largest multiple, bracket tolerance, and the case (the physical design, whose s* is
#: about 5.3: the search then evaluates ~6 walks, most of them walking all 15 steps).
S_STAR_MAX, S_STAR_TOL, S_STAR_CASE = 8.0, 0.25, 2


def simulate_defaults() -> dict:
    """``method``, ``rtol`` and ``atol`` of :func:`~biped_oc.simulation.simulate` (read from its signature)."""
    import inspect

    from .simulation import simulate

    p = inspect.signature(simulate).parameters
    return {k: p[k].default for k in ("method", "rtol", "atol")}


def _integrator_label(m: dict) -> str:
    name = "Radau5" if m["method"] == "Radau5" else f"scipy {m['method']}"
    return f"{name}, rtol {m['rtol']:g}"


@dataclass(frozen=True)
class WalkSetup:
    """One benchmarked walk: the controller, its initial state and the world."""

    label: str
    case: int
    controller: object
    q0: np.ndarray
    v0: np.ndarray
    world: str
    start_tolerance: float

    def simulate(self, steps: int, method: str, rtol: float, atol: float):
        from .simulation import simulate

        return simulate(self.controller, self.q0, self.v0, steps, world=self.world, method=method, rtol=rtol,
                        atol=atol, start_tolerance=self.start_tolerance)


def walk_setups(ctx, cases=(1, 2)) -> list[WalkSetup]:
    """The walks of :func:`bench_walks`, per case: (a) the paper's IO controller in the ideal
    world from the gait's own post-impact state; (b) the shipped physical design (QP, its K_p
    and post-impact correction) in the physical world from the Fig. 2 errors times :data:`QP_SCALE`."""
    from .studies import BASIN_START_TOLERANCE, initial_state

    from .simulation import World

    q0, v0, _ = ctx.gait.evaluate(0.0)
    out = []
    for case in cases:
        out.append(WalkSetup(f"Case {case}, paper IO, {World.ideal().label()}, from the gait", case,
                             ctx.controller(case, WALK_DESIGN), q0, v0, "ideal", 0.03))
        qs, vs = initial_state(ctx.gait, QP_SCALE)
        out.append(WalkSetup(f"Case {case}, {PHYSICAL_DESIGN} design (QP), {World.physical().label()}, "
                             f"Fig. 2 x {QP_SCALE:g}", case, ctx.controller(case, PHYSICAL_DESIGN),
                             qs, vs, "physical", BASIN_START_TOLERANCE))
    return out


def simulated_time(res) -> float:
    """Simulated time of a walk [s]: to its last landing, or to its fall."""
    if res.fell and res.fall_time is not None:
        return float(res.fall_time)
    return float(res.steps[-1].t_impact) if res.steps else 0.0


def walk_errors(res, ref) -> dict:
    """Accuracy of the walk ``res`` against ``ref`` over their common steps: the largest
    relative error of the post-impact states, ``|x - x_ref| / max(1, |x_ref|)`` per
    component, and the largest landing-time error [s] (None when no step is common);
    ``same_outcome``: the same number of steps and the same fall (or none)."""
    n = min(len(res.steps), len(ref.steps))
    same = len(res.steps) == len(ref.steps) and res.fell == ref.fell
    if n == 0:
        return {"state_error": None, "time_error": None, "steps_compared": 0, "same_outcome": same}
    X, Xr = res.post_impact_states()[:n], ref.post_impact_states()[:n]
    t = np.array([s.t_impact for s in res.steps[:n]])
    tr = np.array([s.t_impact for s in ref.steps[:n]])
    return {"state_error": float(np.max(np.abs(X - Xr) / np.maximum(1.0, np.abs(Xr)))),
            "time_error": float(np.max(np.abs(t - tr))), "steps_compared": n, "same_outcome": same}


def bench_walks(ctx, repeats: int, steps: int = WALK_STEPS, cases=(1, 2), log=None) -> list[dict]:
    """Real-time factor and accuracy of :func:`walk_setups`' walks with simulate's default
    integrator against the :data:`BASELINE`, both measured here.

    Per walk: one :data:`REFERENCE` run first (timed once; it also warms the controller's
    caches), then ``repeats`` rounds that run the default and the baseline in turn (so a
    slow spell of the machine hits both), medians. ``speedup`` is the baseline's median
    time over the method's; ``rtf`` is simulated time over wall time.
    """
    log = log or (lambda m: None)
    methods = [("default", simulate_defaults()), ("baseline", dict(BASELINE))]
    rows = []
    setups = walk_setups(ctx, cases)
    for i, w in enumerate(setups):
        pair = " and ".join(_integrator_label(m) for _, m in methods)
        log(f"  walk {i + 1}/{len(setups)}: {w.label}, {steps} steps: reference ({_integrator_label(REFERENCE)}), "
            f"then {repeats} x ({pair})")
        t = time.perf_counter()
        ref = w.simulate(steps, **REFERENCE)
        t_ref = time.perf_counter() - t
        sim_t = simulated_time(ref)
        times = {role: [] for role, _ in methods}
        first = {}
        for _ in range(repeats):
            for role, m in methods:
                t = time.perf_counter()
                res = w.simulate(steps, **m)
                times[role].append(time.perf_counter() - t)
                first.setdefault(role, res)
        base_s = float(np.median(times["baseline"]))
        entries = []
        for role, m in methods:
            res, med = first[role], float(np.median(times[role]))
            entries.append({"role": role, **m, "label": _integrator_label(m), "s": med, "times_s": times[role],
                            "simulated_s": simulated_time(res), "rtf": simulated_time(res) / med,
                            "speedup": base_s / med, "steps": len(res.steps), "fell": res.fell,
                            "fall_reason": res.fall_reason, **walk_errors(res, ref)})
        rows.append({"label": w.label, "case": w.case, "world": w.world, "controller": repr(w.controller),
                     "steps_requested": steps, "steps": len(ref.steps), "fell": ref.fell,
                     "fall_reason": ref.fall_reason, "simulated_s": sim_t, "repeats": repeats,
                     "reference": {**REFERENCE, "label": _integrator_label(REFERENCE), "s": t_ref,
                                   "rtf": sim_t / t_ref, "speedup": base_s / t_ref},
                     "methods": entries})
    return rows


def bench_s_star(ctx, repeats: int = 1, steps: int = WALK_STEPS, s_max: float = S_STAR_MAX, tol: float = S_STAR_TOL,
                 case: int = S_STAR_CASE, log=None) -> dict:
    """Wall time of one s* evaluation (:func:`biped_oc.studies.s_star`) of the physical QP
    controller through a :class:`SerialExecutor` (one core), with the walks' default
    integrator (the one :class:`~biped_oc.studies.WalkOptions` does not choose).

    The baseline is measured here too: the same N walks (the s* trials' scales) simulated
    one by one with scipy's Radau at the study's own tolerances (those of ``WalkOptions``,
    with which s* ran before Radau5 became the default), their times summed: "one s* = N
    walks x the baseline walk time". ``outcomes_agree``: the baseline walks succeed and
    fail as the trials did. Rounds alternate s* and the baseline; medians of ``repeats``.
    """
    from .exceptions import BipedOCError
    from .simulation import World, simulate
    from .studies import E_Q, E_V, SerialExecutor, WalkOptions, converged, s_star, step_distances

    log = log or (lambda m: None)
    c = ctx.controller(case, PHYSICAL_DESIGN)
    options = WalkOptions(world=World.physical())
    base_method = {"method": BASELINE["method"], "rtol": options.rtol, "atol": options.atol}
    q0, v0, _ = c.gait.evaluate(0.0)

    def baseline_walk(scale):
        try:
            res = simulate(c, q0 + scale * E_Q, v0 + scale * E_V, steps, method=base_method["method"],
                           **options.kwargs())
        except BipedOCError:
            return False
        d = step_distances(c.gait, res)
        return not res.fell and converged(d)

    log(f"  s* of Case {case} (QP, physical world; s_max {s_max:g}, tol {tol:g}, {steps}-step walks), "
        f"then its walks with {_integrator_label(base_method)}: {repeats} round(s)")
    t_star, t_base, walk_times = [], [], None
    basin = agree = None
    for _ in range(repeats):
        t = time.perf_counter()
        basin = s_star(c, SerialExecutor(), s_max=s_max, tol=tol, steps=steps, options=options, workers=1)
        t_star.append(time.perf_counter() - t)
        wt, ok = [], []
        for trial in basin.trials:
            t = time.perf_counter()
            ok.append(baseline_walk(trial.scale))
            wt.append(time.perf_counter() - t)
        t_base.append(float(np.sum(wt)))
        walk_times = wt if walk_times is None else walk_times
        agree = ok == [trial.ok for trial in basin.trials]
    n = len(basin.trials)
    star_s, base_s = float(np.median(t_star)), float(np.median(t_base))
    return {"case": case, "controller": repr(c), "world": options.world.to_dict(), "s_max": s_max, "tol": tol,
            "steps": steps, "executor": "serial (in-process, one core)", "repeats": repeats,
            "method": {**simulate_defaults(), "rtol": options.rtol, "atol": options.atol},
            "s_star": basin.s_star, "capped": basin.capped, "walks": n,
            "trials": [{"scale": tr.scale, "ok": tr.ok, "steps": tr.steps, "reason": tr.reason} for tr in basin.trials],
            "s": star_s, "times_s": t_star, "per_walk_s": star_s / n,
            "baseline": {**base_method, "label": _integrator_label(base_method), "s": base_s, "times_s": t_base,
                         "per_walk_s": base_s / n, "walk_times_s": walk_times},
            "speedup": base_s / star_s, "outcomes_agree": agree}


SAMPLED_DESIGN = "default"
SAMPLED_BASELINE_STEPS = 3
"""Steps of the DOP853-per-tick baseline walk (it runs near real time): compared per simulated second."""


MUJOCO_LOOP = "MuJoCo, sampled 1 kHz, 1 tick, exact state"
"""Part 5's MuJoCo walk (biped_oc.mujoco; measured when the extra [mujoco] is installed)."""


def bench_sampled(ctx, repeats: int, steps: int = WALK_STEPS, cases=(1, 2), log=None) -> list[dict]:
    """Real-time factors of sampled walks (see the module docstring, part 5): per case, the
    RK4 plant on the exact state and with sensors, the continuous loop, and scipy's DOP853 plant
    (one run, :data:`SAMPLED_BASELINE_STEPS` steps); medians of ``repeats`` alternating rounds."""
    from .sensing import Sensors
    from .simulation import Loop, World, simulate
    from .studies import BASIN_START_TOLERANCE, initial_state

    log = log or (lambda m: None)
    q0, v0 = initial_state(ctx.gait, 1.0)
    loops = {"sampled 1 kHz, 1 tick, exact state": Loop.sampled(1000.0, 1),
             "sampled 1 kHz, 1 tick, sensors": Loop(1000.0, 1, Sensors()),
             "continuous loop (baseline)": Loop.continuous()}
    if importlib.util.find_spec("mujoco") is not None:
        loops[MUJOCO_LOOP] = Loop.sampled(1000.0, 1)
    rows = []
    for case in cases:
        c = ctx.controller(case, SAMPLED_DESIGN)

        def walk(loop, n=steps, engine="biped_oc"):
            return simulate(c, q0, v0, n, world=World.physical(), loop=loop, start_tolerance=BASIN_START_TOLERANCE,
                            engine=engine)

        log(f"  sampled walks, Case {case} ({c.design.label}): {repeats} x {len(loops)} loops, then the DOP853 plant")
        times = {k: [] for k in loops}
        first = {}
        for _ in range(repeats):
            for k, lp in loops.items():
                t = time.perf_counter()
                res = walk(lp, engine="mujoco" if k == MUJOCO_LOOP else "biped_oc")
                times[k].append(time.perf_counter() - t)
                first.setdefault(k, res)
        base = float(np.median(times["continuous loop (baseline)"]))
        t = time.perf_counter()
        ref = walk(Loop(1000.0, 1, plant_method="DOP853"), SAMPLED_BASELINE_STEPS)
        t_ref = time.perf_counter() - t
        entries = []
        for k in loops:
            res, med = first[k], float(np.median(times[k]))
            entries.append({"loop": k, "s": med, "times_s": times[k], "simulated_s": simulated_time(res),
                            "rtf": simulated_time(res) / med, "vs_continuous": base / med, "steps": len(res.steps),
                            "fell": res.fell, "fall_reason": res.fall_reason})
        rk4 = first["sampled 1 kHz, 1 tick, exact state"]
        acc = walk_errors(rk4, ref)
        rows.append({"case": case, "design": c.design.label, "world": World.physical().label(), "steps": steps,
                     "repeats": repeats, "loops": entries,
                     "dop853": {"s": t_ref, "steps": len(ref.steps), "simulated_s": simulated_time(ref),
                                "rtf": simulated_time(ref) / t_ref, **acc}})
    return rows


def format_sampled(rows: list[dict]) -> list[str]:
    if not rows:
        return []
    lines = [f"sampled walks of {_steps(rows[0]['steps'])}, {rows[0]['world']}, from the Fig. 2 errors (medians of "
             f"{rows[0]['repeats']}; RT factor = simulated / wall time; x continuous = the continuous loop's time / time)",
             f"  {'what':<52s} {'time':>9s} {'RT factor':>10s} {'x continuous':>13s}"]
    for row in rows:
        lines.append(f"  Case {row['case']} ({row['design']})")
        for e in row["loops"]:
            end = "" if not e["fell"] else f"  fell after {_steps(e['steps'])}: {e['fall_reason']}"
            lines.append(f"    {e['loop']:<50s} {e['s']:7.2f} s {e['rtf']:10.2f} {e['vs_continuous']:12.2f}x{end}")
        d = row["dop853"]
        lines.append(f"    {'DOP853 plant over every tick (' + _steps(d['steps']) + ', one run)':<50s} {d['s']:7.2f} s "
                     f"{d['rtf']:10.2f}      RK4 against it: post-impact {_error(d['state_error'])}, landing "
                     f"{_error(d['time_error'], ' s')}")
    return lines


QP_DESIGN = "paper_qp"
"""The design whose QPs are timed: the paper's outputs at K_p = 40000 under the physical limits,
whose QP acts through the first steps of the Fig. 2 walk (the torque bound, then the contact)."""
QP_STATES = 200
SHIPPED_QPS = ("robot", "clf")
"""The shipped families timed too, each at the states of its own Fig. 2 walk where it decides by
its QP: the default's constrained QP and the CLF-QP family's (the report's table F)."""


def fig2_states(ctrl, steps: int = 2, scale: float = 1.0) -> list:
    """The states ``(rho, q, v, c)`` of a controller's walk from ``scale`` times the Fig. 2 errors
    (physical world, ``steps`` steps, or to its fall), ``c`` the post-impact correction's
    coefficients of the state's own step (None without one)."""
    from .simulation import World, simulate
    from .studies import BASIN_START_TOLERANCE, initial_state

    res = simulate(ctrl, *initial_state(ctrl.gait, scale), steps=steps, world=World.physical(),
                   start_tolerance=BASIN_START_TOLERANCE)
    starts = [(res.q[0], res.v[0])] + [(s.q_plus, s.v_plus) for s in res.steps]  # each step's first state
    cs = [ctrl.correction_coefficients(q, v) if ctrl.n_c else None for q, v in starts]
    return [(float(r), q, v, cs[k]) for r, q, v, k in zip(res.rho, res.q, res.v, res.step)]


def qp_times(ctrl, states: list, repeats: int) -> dict:
    """Wall times of a constrained controller's law and of DAQP's solve alone at ``states``
    (see :func:`bench_qp`): medians [us] over the states (problems) of ``repeats`` calls each.
    The problems are the QPs the law poses there, whether or not it solves them: the CLF-QP of
    nominal ``"zero"`` takes its minimizer in closed form where no limit binds."""
    from . import controller as ctrl_module

    problems, solve_qp = [], ctrl_module.solve_qp

    def capture(*args, **kw):
        problems.append((args, kw))
        return solve_qp(*args, **kw)

    ctrl_module.solve_qp = capture  # one pass collects the QPs (each relaxation tried is one)
    try:  # the QP the law poses at each state (the CLF-QP's law may take its closed form instead)
        for rho, q, v, cc in states:
            a, u, _, _, _, terms = ctrl._law_with_terms(rho, q, v, cc, False)
            ctrl._qp(rho, q, v, cc, u, terms)
    finally:
        ctrl_module.solve_qp = solve_qp
    if not problems:
        raise StateError(f"{ctrl.design.label if ctrl.design else ctrl!r} solved no QP at these {len(states)} states")
    law = [_median_time(lambda s=s: ctrl.solve(*s[:3], c=s[3], check=False), repeats) for s in states]
    solve = [_median_time(lambda p=p: solve_qp(*p[0], **p[1]), repeats) for p in problems]
    return {"law_us": 1e6 * float(np.median(law)), "solve_us": 1e6 * float(np.median(solve)),
            "solve_us_max": 1e6 * float(np.max(solve)), "variables": int(problems[0][0][0].shape[0]),
            "rows": int(problems[0][0][4].shape[0]), "states": len(states), "problems": len(problems)}


def qp_states(ctrl, states: list, n: int) -> list:
    """The first ``n`` of ``states`` ``(rho, q, v, c)`` where the controller decides by its QP (not the IO law)."""
    return [s for s in states if ctrl.solve(*s[:3], c=s[3]).status != "io"][:n]


OWN_QP_SCALES = (1.0, 2.0, 3.0, 4.0)
"""The multiples of the Fig. 2 errors whose walks :func:`own_qp_times` tries in turn: a design whose
post-impact correction keeps it within its limits through the Fig. 2 walk itself (the shipped
default's) solves no QP there."""
OWN_QP_RANGE = f"{OWN_QP_SCALES[0]:g}-{OWN_QP_SCALES[-1]:g}"


def own_qp_times(ctrl, n: int, repeats: int) -> dict | None:
    """:func:`qp_times` of a controller at the first ``n`` states where it decides by its QP of its
    walk from the least of :data:`OWN_QP_SCALES` times the Fig. 2 errors that has one (``scale``);
    None if none has (its law is the IO law's throughout them)."""
    for scale in OWN_QP_SCALES:
        states = qp_states(ctrl, fig2_states(ctrl, scale=scale), n)
        if states:
            return {**qp_times(ctrl, states, repeats), "scale": scale}
    return None


def bench_qp(ctx, repeats: int, n: int = QP_STATES, cases=(1, 2), log=None) -> list[dict]:
    """Per case: the wall time of one QP of the constrained controller (``"qp"``) and of the CLF-QP
    (the same design with ``controller="clf"``), at the states of the design's Fig. 2 walk (physical
    world) where both decide by their QP: the whole law (:meth:`~biped_oc.controller.Controller.solve`:
    dynamics, outputs, the QP's matrices and the solve) and DAQP's solve alone on the same
    problems (collected in a pass of their own, so that the timed laws call the solver itself);
    medians over the states (and problems) of the median of ``repeats`` calls each."""
    from .controller import Controller
    from .design import CLFParameters

    log = log or (lambda m: None)
    rows = []
    for case in cases:
        qp = ctx.controller(case, QP_DESIGN)
        clf = Controller.from_design(ctx.robot, ctx.gait, qp.design.with_(controller="clf", clf=CLFParameters()))
        states = fig2_states(qp)
        states = qp_states(clf, qp_states(qp, states, len(states)), n)
        log(f"  QPs of Case {case} ({qp.design.label}): {len(states)} states where both QPs decide, {repeats} calls each")
        entry = {"case": case, "design": qp.design.label, "states": len(states)}
        for name, c in (("qp", qp), ("clf", clf)):
            entry[name] = {k: v for k, v in qp_times(c, states, repeats).items() if k not in ("states", "problems")}
        entry["shipped"] = {}
        for name in SHIPPED_QPS:  # the shipped families, each where its own QP decides in its own Fig. 2 walk
            if name in ctx.designs.names():
                entry["shipped"][name] = own_qp_times(ctx.controller(case, name), n, repeats)
        rows.append(entry)
    return rows


def format_qp(rows: list[dict]) -> list[str]:
    if not rows:
        return []
    lines = [f"one QP of the constrained controller and of the CLF-QP ({QP_DESIGN}'s outputs and limits), at the "
             "states of its Fig. 2 walk where both decide by their QP (medians over the states)",
             f"  {'what':<34s} {'variables':>9s} {'rows':>5s} {'whole law':>11s} {'DAQP solve':>11s} {'(max)':>9s}"]
    def line(case, what, e, tail=""):
        return (f"  Case {case} {what:<27s} {e['variables']:9d} {e['rows']:5d} {e['law_us']:8.1f} us "
                f"{e['solve_us']:8.1f} us {e['solve_us_max']:6.1f} us{tail}")

    for row in rows:
        lines += [line(row["case"], label, row[name]) for name, label in (("qp", "constrained QP"), ("clf", "CLF-QP"))]
        lines.append(f"    ({row['states']} states)")
        for name, e in row.get("shipped", {}).items():
            what = f"shipped {name!r}"
            if e is None:
                lines.append(f"  Case {row['case']} {what}: no QP in its walks from {OWN_QP_RANGE} x the Fig. 2 errors")
            else:
                lines.append(line(row["case"], what, e,
                                  f"  ({e['states']} states of its walk from {e['scale']:g} x the Fig. 2 errors)"))
    return lines


TERRAIN_SEED = 2
"""The rough ground of the terrain part (:meth:`Terrain.random(2) <biped_oc.terrain.Terrain.random>`:
the shipped Case 2 walks its first 12 steps)."""


def bench_terrain(ctx, repeats: int, steps: int = 10, log=None) -> dict:
    """The terrain's cost (part 7): one evaluation of a terrain's event coordinates
    (:class:`~biped_oc.terrain.TerrainEvents`, rough ground) against the ground line's
    (:meth:`~biped_oc.model.Biped.event_coordinates`, the baseline) at a mid-step state; and
    ``steps``-step walks of the shipped Case 2 from the orbit (physical world, continuous loop,
    the exact model) on flat ground (the baseline), on ``Terrain.flat()`` (the same ground through
    the clearance) and on rough ground with and without looking inside the integrator's steps
    (``TERRAIN_EVENT_SAMPLES``); medians of ``repeats``."""
    from . import simulation as sim
    from .simulation import World, simulate
    from .terrain import Terrain

    log = log or (lambda m: None)
    rough = Terrain.random(seed=TERRAIN_SEED)
    q = ctx.gait.evaluate(0.5 * ctx.gait.T)[0]
    foot = np.array([3.0, rough.height(3.0)])
    events = rough.events(ctx.robot, foot)
    line_us = 1e6 * _median_time(lambda: ctx.robot.event_coordinates(q), repeats, 2000)
    terrain_us = 1e6 * _median_time(lambda: events(q), repeats, 2000)
    c = ctx.controller(2)
    q0, v0, _ = ctx.gait.evaluate(0.0)
    walks = {"flat ground (baseline)": (None, sim.TERRAIN_EVENT_SAMPLES), "Terrain.flat()": ("flat", sim.TERRAIN_EVENT_SAMPLES),
             f"rough ground #{TERRAIN_SEED}": (rough, sim.TERRAIN_EVENT_SAMPLES),
             f"rough ground #{TERRAIN_SEED}, step ends only": (rough, 0)}
    log(f"  terrain: event coordinates, then {len(walks)} walks of {steps} steps, {repeats} rounds")
    times = {k: [] for k in walks}
    first = {}
    samples = sim.TERRAIN_EVENT_SAMPLES
    try:
        for _ in range(repeats):
            for k, (T, n) in walks.items():
                sim.TERRAIN_EVENT_SAMPLES = n
                t = time.perf_counter()
                res = simulate(c, q0, v0, steps, world=World.physical(), terrain=T, rtol=1e-7, atol=1e-8)
                times[k].append(time.perf_counter() - t)
                first.setdefault(k, res)
    finally:
        sim.TERRAIN_EVENT_SAMPLES = samples
    base = float(np.median(times["flat ground (baseline)"]))
    rows = []
    for k in walks:
        res, med = first[k], float(np.median(times[k]))
        rows.append({"walk": k, "s": med, "simulated_s": simulated_time(res), "rtf": simulated_time(res) / med,
                     "per_simulated_s_vs_flat": (med / simulated_time(res)) / (base / simulated_time(first[
                         "flat ground (baseline)"])), "steps": len(res.steps), "fell": res.fell,
                     "fall_reason": res.fall_reason})
    return {"design": c.design.label, "world": World.physical().label(), "repeats": repeats, "steps": steps,
            "line_us": line_us, "terrain_us": terrain_us, "segments": int(rough.points.shape[0] - 1), "walks": rows}


def format_terrain(r: dict) -> list[str]:
    if not r:
        return []
    lines = [f"terrain (Case 2 {r['design']}, {r['world']}, continuous loop, the exact model, from the orbit; medians "
             f"of {r['repeats']})",
             f"  event coordinates at one state: ground line {r['line_us']:.1f} us, rough terrain ({r['segments']} "
             f"segments) {r['terrain_us']:.1f} us: x {r['terrain_us'] / r['line_us']:.2f}",
             f"  {'walk of ' + _steps(r['steps']):<44s} {'time':>9s} {'RT factor':>10s} {'per simulated s vs flat':>24s}"]
    for w in r["walks"]:
        end = "" if not w["fell"] else f"  fell after {_steps(w['steps'])}: {w['fall_reason'][:50]}"
        lines.append(f"  {w['walk']:<44s} {w['s']:7.2f} s {w['rtf']:10.2f} {w['per_simulated_s_vs_flat']:23.2f}x{end}")
    return lines


def _pin_one_core() -> str:
    if not hasattr(os, "sched_setaffinity"):
        return "not pinned (no sched_setaffinity on this platform)"
    cpu = min(os.sched_getaffinity(0))
    os.sched_setaffinity(0, {cpu})
    return f"pinned to CPU {cpu}"


#: The cheap settings of ``--quick``: walks of 1 step, one round; s* of 2-step walks to tol 1.
QUICK = {"walk_steps": 1, "s_star_steps": 2, "s_star_tol": 1.0}


def run(controller, repeats: int = 5, quick: bool = False, log=None, ctx=None) -> dict:
    """All measurements, as one dict (see the module docstring).

    The stability analysis and the one-step integrator comparison use ``controller``;
    the walks and s* use the designs of ``ctx`` (a :class:`~biped_oc.context.Context`;
    skipped when None). ``log`` (e.g. ``print`` to stderr) receives progress lines.
    """
    from scipy import __version__ as scipy_version

    log = log or (lambda m: None)
    pinned = _pin_one_core()
    case = getattr(controller.outputs, "case", 0)
    t0 = time.perf_counter()
    few = 1 if quick else max(1, min(repeats, 3))
    parts = 7 if ctx is not None else 2
    out = {"case": case, "design": controller.design.label if controller.design else repr(controller.outputs),
           "robot": controller.robot.name, "repeats": repeats, "quick": quick, "cpu": pinned,
           "threads": {k: os.environ.get(k) for k in THREAD_VARIABLES},
           "numpy": np.__version__, "scipy": scipy_version, "simulate_defaults": simulate_defaults()}
    log(f"[1/{parts}] monodromy ({repeats} repeats) and the finite-difference step map (20 one-step simulations) ...")
    out.update(bench_stability(controller, repeats, FD_SETTINGS[case, quick], 160))
    log(f"[2/{parts}] integrators: one step with each of {len(integrator_methods())} methods ...")
    out["integrators"] = bench_integrators(controller, few)
    if ctx is not None:
        steps = QUICK["walk_steps"] if quick else WALK_STEPS
        log(f"[3/{parts}] walks of {steps} steps, Cases 1 and 2, ideal and physical, default integrator vs "
            f"baseline (medians of {few}) and the reference ...")
        out["walks"] = bench_walks(ctx, few, steps, log=log)
        log(f"[4/{parts}] one s* evaluation, serial executor ...")
        out["s_star"] = bench_s_star(ctx, 1, QUICK["s_star_steps"] if quick else WALK_STEPS,
                                     tol=QUICK["s_star_tol"] if quick else S_STAR_TOL, log=log)
        log(f"[5/{parts}] sampled walks (1 kHz, one tick of delay) against the continuous loop and a DOP853 plant ...")
        out["sampled"] = bench_sampled(ctx, few, steps, log=log)
        log(f"[6/{parts}] one QP: the constrained controller's and the CLF-QP's ...")
        out["qp"] = bench_qp(ctx, 3 if quick else 21, 20 if quick else QP_STATES, log=log)
        log(f"[7/{parts}] the terrain: its event coordinates and walks on it ...")
        out["terrain"] = bench_terrain(ctx, few, 2 if quick else 10, log=log)
    out["total_s"] = time.perf_counter() - t0
    return out


def _complex_str(z: complex) -> str:
    return f"{z.real:.6f}" if z.imag == 0 else f"{z.real:.6f}{z.imag:+.6f}j"


def format_table(r: dict) -> str:
    lines = [f"biped-oc bench: Case {r['case']}, design {r['design']}, robot {r['robot']}, {r['cpu']}, "
             f"BLAS threads {r['threads'].get('OPENBLAS_NUM_THREADS')}, medians of {r['repeats']} repeats",
             "", "stability analysis, ideal world (step eigenvalues |lambda| > 1e-3 vs a monodromy at "
             f"{r['reference_intervals']} intervals: {', '.join(_complex_str(z) for z in r['reference_step_eigenvalues'])})",
             f"  {'method':<44s} {'time':>12s} {'eig. error':>11s}"]
    for row in r["monodromy_rows"]:
        mark = " <- compared" if row["intervals"] == r["intervals"] else ""
        label = f"monodromy, {row['intervals']} intervals"
        lines.append(f"  {label:<44s} {row['ms']:9.2f} ms {row['eig_error']:11.1e}{mark}")
    lines.append(f"  {'monodromy, first call (builds grid)':<44s} {r['monodromy_cold_ms']:9.2f} ms")
    fd_label = f"FD step map, {r['fd_method']}, eps {r['fd_eps']:g}, rtol {r['fd_rtol']:g}"
    lines.append(f"  {fd_label:<44s} {r['fd_ms']:9.0f} ms {r['fd_eig_error']:11.1e}"
                 f"  ({r['fd_simulations']} one-step simulations, one run)")
    lines.append(f"  ratio FD / monodromy({r['intervals']}): {r['ratio']:.0f}; at equal accuracy "
                 f"(monodromy at {r['equal_accuracy_intervals']} intervals): {r['equal_accuracy_ratio']:.0f}")
    lines += ["", f"one simulated step from a small error, ideal world (rtol {SIM_RTOL:g}, atol {SIM_ATOL:g} unless said; "
              f"errors vs Radau at rtol {REF_RTOL:g}; RHS and jac: evaluations, steps: integrator steps)",
              f"  {'method':<26s} {'time':>11s} {'RHS':>7s} {'jac':>5s} {'steps':>6s}"
              f" {'landing state':>14s} {'landing time':>13s}"]
    for row in r["integrators"]:
        head = f"  {row['method']:<26s} {row['ms']:8.0f} ms {row['n_rhs']:7d} {row['n_jac']:5d} {row['n_points']:6d} "
        if row["failed"]:
            lines.append(head + f" failed: {row['failed'][:70]}")
        else:
            lines.append(head + f"{row['state_error']:14.1e} {row['time_error']:11.1e} s")
    if "walks" in r:
        lines += ["", *format_walks(r["walks"])]
    if "s_star" in r:
        lines += ["", *format_s_star(r["s_star"])]
    if "sampled" in r:
        lines += ["", *format_sampled(r["sampled"])]
    if "qp" in r:
        lines += ["", *format_qp(r["qp"])]
    if "terrain" in r:
        lines += ["", *format_terrain(r["terrain"])]
    lines.append(f"\ntotal {r['total_s']:.0f} s")
    return "\n".join(lines)


def _error(x, unit: str = "") -> str:
    return "-" if x is None else f"{x:.1e}{unit}"


def _steps(n: int) -> str:
    return f"{n} step" + ("" if n == 1 else "s")


def format_walks(rows: list[dict]) -> list[str]:
    """The walk table: what, time, real-time factor, speed-up over the baseline, accuracy."""
    if not rows:
        return []
    r0 = rows[0]
    runs = "one run each" if r0["repeats"] == 1 else f"medians of {r0['repeats']} alternating runs"
    lines = [f"walks of {_steps(r0['steps_requested'])} ({runs}; real-time factor = "
             "simulated / wall time; speed-up = baseline time / time; errors vs the reference, the same walk, over its "
             "steps: post-impact state max |x - x_ref| / max(1, |x_ref|), landing time max |t - t_ref|)",
             f"  {'what':<48s} {'time':>9s} {'RT factor':>10s} {'speed-up':>9s} {'post-impact':>12s}"
             f" {'landing t':>11s}"]
    for row in rows:
        end = (f"fell after {_steps(row['steps'])}, at {row['simulated_s']:.3f} s: {row['fall_reason']}" if row["fell"]
               else f"{_steps(row['steps'])}, {row['simulated_s']:.3f} s simulated")
        lines.append(f"  {row['label']} ({end})")
        for m in row["methods"]:
            what = m["label"] + (" (default)" if m["role"] == "default" else " (baseline)")
            note = "" if m["same_outcome"] else f"  other outcome: {_steps(m['steps'])}" + (
                f", fell: {m['fall_reason']}" if m["fell"] else "")
            lines.append(f"    {what:<46s} {m['s']:7.2f} s {m['rtf']:10.2f} {m['speedup']:8.2f}x "
                         f"{_error(m['state_error']):>12s} {_error(m['time_error'], ' s'):>11s}{note}")
        ref = row["reference"]
        what = f"reference: {ref['label']} (one run)"
        lines.append(f"    {what:<46s} {ref['s']:7.2f} s {ref['rtf']:10.2f} {ref['speedup']:8.2f}x")
    return lines


def format_s_star(r: dict) -> list[str]:
    """The s* lines: one evaluation's wall time against the same walks with the baseline integrator."""
    m, b = r["method"], r["baseline"]
    result = f"s* = {r['s_star']:g}" + (" (capped)" if r["capped"] else "")
    agree = "same outcomes" if r["outcomes_agree"] else "OTHER OUTCOMES"
    scales = ", ".join(f"{t['scale']:g}" for t in r["trials"])
    star = f"s*, {_integrator_label(m)} (default)"
    base = f"baseline: the {r['walks']} walks, {b['label']}"
    return [f"one s* evaluation: Case {r['case']}, {r['controller']}, {r['world']['label']}; s_max {r['s_max']:g}, "
            f"tol {r['tol']:g}, {r['steps']}-step walks, {r['executor']}: {result}, {r['walks']} walks "
            f"(scales {scales}); median of {r['repeats']}",
            f"  {'what':<52s} {'time':>9s} {'per walk':>10s} {'speed-up':>9s}  result",
            f"  {star:<52s} {r['s']:7.2f} s {r['per_walk_s']:8.2f} s {r['speedup']:8.2f}x  {result}",
            f"  {base:<52s} {b['s']:7.2f} s {b['per_walk_s']:8.2f} s {1.0:8.2f}x  {agree}"]


def single_threaded_env() -> dict | None:
    """The environment with BLAS/OpenMP limited to one thread, or None if it already is."""
    if all(os.environ.get(k) == "1" for k in THREAD_VARIABLES):
        return None
    return {**os.environ, **{k: "1" for k in THREAD_VARIABLES}}


def format_json(result: dict) -> str:
    import json

    from .io import to_jsonable

    return json.dumps(to_jsonable(result))
