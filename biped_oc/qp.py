"""Small dense QPs for the constrained controller, solved exactly by DAQP (an active-set solver).

DAQP (Arnstrom, Bemporad, Axehill 2022) solves the few-variable QPs of a torque controller in
microseconds and exactly (active set, no tolerance-limited iterations), which keeps the
closed-loop vector field piecewise smooth for the integrator (measured in
NOTES-ecosystem: 5 us per solve, error 4e-12, against 64 us for proxsuite at 1e-10).
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np

_INF = 1e30  # DAQP's "no bound"
_SOFT = 8  # DAQP's constraint sense: soft (violated as little as possible if infeasible)


@dataclass(frozen=True)
class QPSolution:
    """``x`` the minimizer, ``ok`` whether it is optimal (``exitflag`` 1, or 2 for a soft-optimal
    solution when soft rows were allowed), ``exitflag`` DAQP's status."""

    x: np.ndarray
    ok: bool
    exitflag: int


def solve_box_qp(H: np.ndarray, f: np.ndarray, box: float, A: np.ndarray, lo: np.ndarray, hi: np.ndarray,
                 *, soft: bool = False) -> QPSolution:
    """``min 1/2 x'Hx + f'x`` s.t. ``|x_i| <= box`` and ``lo <= A x <= hi`` (``A`` rows soft if ``soft``)."""
    n = H.shape[0]
    return solve_qp(H, f, np.full(n, -box), np.full(n, box), A, lo, hi, soft=soft)


def solve_qp(H: np.ndarray, f: np.ndarray, x_lo: np.ndarray, x_hi: np.ndarray, A: np.ndarray, lo: np.ndarray,
             hi: np.ndarray, *, soft: bool = False) -> QPSolution:
    """``min 1/2 x'Hx + f'x`` s.t. ``x_lo <= x <= x_hi`` and ``lo <= A x <= hi`` (``A`` rows soft if
    ``soft``; infinite bounds are none)."""
    import daqp

    bu = np.concatenate((x_hi, hi))
    bl = np.concatenate((x_lo, lo))
    np.minimum(bu, _INF, out=bu)
    np.maximum(bl, -_INF, out=bl)
    sense = np.zeros(bu.size, dtype=np.int32)
    if soft:
        sense[H.shape[0]:] = _SOFT
    x, _, flag, _ = daqp.solve(np.ascontiguousarray(H), np.ascontiguousarray(f), np.ascontiguousarray(A), bu, bl, sense)
    # DAQP may overshoot a bound by its tolerance (~1e-7); minimum/maximum is np.clip without its overhead
    x = np.minimum(np.maximum(x, x_lo), x_hi)
    ok = (flag == 1 or (soft and flag == 2)) and math.isfinite(x.sum())  # a NaN or inf makes the sum so
    return QPSolution(x, ok, int(flag))
