"""Benchmarks: the monodromy matrix against finite differences of the simulation, and
the simulation's integrators (``biped-oc bench``).

Two measurements, each on one core:

1. **Stability analysis.** One evaluation of :func:`biped_oc.stability.monodromy` for
   the shipped outputs (after a warm-up that builds the gait's cached orbit grid; the
   cold first call is reported separately) against the central finite-difference
   Jacobian of the step map, :func:`biped_oc.stability.step_map_jacobian_fd` (20
   one-step simulations), with ``eps`` and ``rtol`` chosen so that both give the step
   eigenvalues to about the same accuracy. The accuracy of both is measured against a
   reference monodromy at 640 intervals (eigenvalues of modulus > 1e-3).
2. **Integrators of the simulation.** One walking step from a small initial error
   (:data:`DQ0`, :data:`DV0`; ground-force checks off) with each ``solve_ivp`` method at
   the simulation's default tolerances, and BDF/LSODA also at rtol 1e-12 (about Radau's
   accuracy at the default): wall time, right-hand-side and Jacobian evaluations,
   integrator steps, and the error of the landing state and time against a Radau run
   at rtol 1e-12. An explicit method that diverges (DOP853 in Case 2: K_p = 40000 makes
   the closed loop stiff) is run again with a bounded step. This is what justifies Radau
   with the analytic Jacobian as :func:`biped_oc.simulation.simulate`'s default: at the
   default tolerance it is ~1000x more accurate than BDF and LSODA, and at equal accuracy
   BDF costs about the same, LSODA and the explicit method several times more (Case 2).

Timings are medians over ``repeats`` (:func:`time.perf_counter`); the finite-difference
Jacobian (tens of seconds) runs once. The process is pinned to one CPU
(``os.sched_setaffinity``) and BLAS/OpenMP are limited to one thread: ``main`` re-runs
itself in a child process with ``OMP_NUM_THREADS=1`` (and the OpenBLAS/MKL variables)
unless they are already set, because they are read when numpy is imported.

The command line is :mod:`biped_oc.cli.bench`; this module does the measurements.
"""

from __future__ import annotations

import os
import sys
import time

import numpy as np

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
SIM_RTOL, SIM_ATOL = 1e-8, 1e-9  # the simulation's defaults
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
    """A copy of the :class:`~biped_oc.controller.Controller` ``base`` that counts
    right-hand-side solves (``n_rhs``) and Jacobian evaluations (``n_jac``).

    ``n_rhs`` counts :meth:`solve` calls without the condition-number check: the
    integrator's right-hand side, including scipy's finite-difference Jacobians (the
    simulation's per-step samples use ``check=True`` and are not counted).
    """
    from .controller import Controller

    class CountingController(Controller):
        def solve(self, rho, q, v, *, check: bool = True):
            if not check:
                self.n_rhs += 1
            return super().solve(rho, q, v, check=check)

        def acceleration_jacobian(self, rho, q, v, a=None):
            self.n_jac += 1
            return super().acceleration_jacobian(rho, q, v, a)

    c = CountingController(base.robot, base.gait, base.outputs, Kp=base.Kp, Kd=base.Kd)
    c.n_rhs = c.n_jac = 0
    return c


def integrator_methods() -> list[tuple[str, object, dict]]:
    """(label, ``method`` argument of :func:`~biped_oc.simulation.simulate`, other options).

    ``simulate`` passes its analytic Jacobian for the method names "Radau", "BDF" and
    "LSODA"; the ``Radau`` solver class (which ``solve_ivp`` also accepts) gets none, so
    scipy approximates the Jacobian by finite differences of the right-hand side.
    """
    from scipy.integrate import Radau

    tight = {"rtol": 1e-12, "atol": 1e-13}  # about Radau's accuracy at the default tolerances
    return [("Radau + analytic jac", "Radau", {}), ("Radau, no jac", Radau, {}), ("BDF + analytic jac", "BDF", {}),
            ("LSODA + analytic jac", "LSODA", {}), ("DOP853 (explicit)", "DOP853", {}),
            ("BDF + jac, rtol 1e-12", "BDF", tight), ("LSODA + jac, rtol 1e-12", "LSODA", tight)]


#: Largest step of the explicit method's second try when it diverges [s] (stability: |h lambda| < ~6).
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


def _pin_one_core() -> str:
    if not hasattr(os, "sched_setaffinity"):
        return "not pinned (no sched_setaffinity on this platform)"
    cpu = min(os.sched_getaffinity(0))
    os.sched_setaffinity(0, {cpu})
    return f"pinned to CPU {cpu}"


def run(controller, repeats: int = 5, quick: bool = False, log=None) -> dict:
    """All measurements on ``controller``, as one dict (see the module docstring).

    ``log`` (e.g. ``print`` to stderr) receives a line before each part (progress).
    """
    from scipy import __version__ as scipy_version

    log = log or (lambda m: None)
    pinned = _pin_one_core()
    case = getattr(controller.outputs, "case", 0)
    t0 = time.perf_counter()
    out = {"case": case, "design": controller.design.label if controller.design else repr(controller.outputs),
           "robot": controller.robot.name, "repeats": repeats, "quick": quick, "cpu": pinned,
           "threads": {k: os.environ.get(k) for k in THREAD_VARIABLES},
           "numpy": np.__version__, "scipy": scipy_version}
    log(f"[1/2] monodromy ({repeats} repeats) and the finite-difference step map (20 one-step simulations) ...")
    out.update(bench_stability(controller, repeats, FD_SETTINGS[case, quick], 160))
    log(f"[2/2] integrators: one step with each of {len(integrator_methods())} methods ...")
    out["integrators"] = bench_integrators(controller, 1 if quick else max(1, min(repeats, 3)))
    out["total_s"] = time.perf_counter() - t0
    return out


def _complex_str(z: complex) -> str:
    return f"{z.real:.6f}" if z.imag == 0 else f"{z.real:.6f}{z.imag:+.6f}j"


def format_table(r: dict) -> str:
    lines = [f"biped-oc bench: Case {r['case']}, design {r['design']}, robot {r['robot']}, {r['cpu']}, "
             f"BLAS threads {r['threads'].get('OPENBLAS_NUM_THREADS')}, medians of {r['repeats']} repeats",
             "", "stability analysis (step eigenvalues |lambda| > 1e-3 vs a monodromy at "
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
    lines += ["", f"one simulated step from a small error (rtol {SIM_RTOL:g}, atol {SIM_ATOL:g} unless said; "
              f"errors vs Radau at rtol {REF_RTOL:g}; RHS and jac: evaluations, steps: integrator steps)",
              f"  {'method':<26s} {'time':>11s} {'RHS':>7s} {'jac':>5s} {'steps':>6s}"
              f" {'landing state':>14s} {'landing time':>13s}"]
    for row in r["integrators"]:
        head = f"  {row['method']:<26s} {row['ms']:8.0f} ms {row['n_rhs']:7d} {row['n_jac']:5d} {row['n_points']:6d} "
        if row["failed"]:
            lines.append(head + f" failed: {row['failed'][:70]}")
        else:
            lines.append(head + f"{row['state_error']:14.1e} {row['time_error']:11.1e} s")
    lines.append(f"\ntotal {r['total_s']:.0f} s")
    return "\n".join(lines)


def single_threaded_env() -> dict | None:
    """The environment with BLAS/OpenMP limited to one thread, or None if it already is."""
    if all(os.environ.get(k) == "1" for k in THREAD_VARIABLES):
        return None
    return {**os.environ, **{k: "1" for k in THREAD_VARIABLES}}


def format_json(result: dict) -> str:
    import json

    from .io import to_jsonable

    return json.dumps(to_jsonable(result))
