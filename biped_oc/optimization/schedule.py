"""Tuning the output schedule over a gait library's slope axis (:mod:`biped_oc.schedule`).

:func:`design_schedule` re-tunes a design's outputs at each node of the library's slope axis
where its ``lambda_s`` exceeds :data:`~biped_oc.schedule.CAP` (the nearest effective
parameters that reach it, a Nelder-Mead search on ``|x - x_0|^2 / |x_0|^2 + 10 max(0, lambda_s -
CAP + 0.02)``), each node started from its tuned neighbour nearer to 0. Made and written by
``python apps/gait_library.py --schedule``.
"""

from __future__ import annotations

import copy
import math
import warnings

import numpy as np
from scipy.optimize import minimize

from ..exceptions import BipedOCError, StateError
from ..schedule import CAP, OutputSchedule, design_parameters, parameter_outputs, with_outputs
from ..stability import monodromy

_MAX_EVALUATIONS = {1: 600, 2: 2000}
"""Nelder-Mead's budget per node (one monodromy each, about 25 ms)."""


def on_gait(controller, gait):
    """The controller on ``gait`` and its robot (the slope that gait was designed on): the
    monodromy's events then use that slope's ground line."""
    out = copy.copy(controller.with_gait(gait))
    out.robot = gait.robot
    return out


def _lambda(controller) -> float:
    return float(monodromy(controller).lambda_s)


def tune_node(controller, gait, x_start, cap: float = CAP) -> tuple[np.ndarray, float, float]:
    """``(x, lambda_s before, after)``: the parameters nearest the design's with ``lambda_s <= cap``
    on ``gait`` (the design's own when they already are), searched from ``x_start``."""
    design = controller.design
    x0 = design_parameters(design)
    c0 = on_gait(controller, gait)
    before = _lambda(c0)
    if before <= cap:
        return x0, before, before
    scale = float(x0 @ x0)

    def cost(x):
        try:
            lam = _lambda(with_outputs(c0, parameter_outputs(design, x)))
        except BipedOCError:
            lam = 50.0
        return float((x - x0) @ (x - x0)) / scale + 10.0 * max(0.0, lam - (cap - 0.02))

    r = minimize(cost, np.asarray(x_start, dtype=float), method="Nelder-Mead",
                 options=dict(maxfev=_MAX_EVALUATIONS[design.case], xatol=1e-7, fatol=1e-10, adaptive=True))
    after = _lambda(with_outputs(c0, parameter_outputs(design, r.x)))
    if after >= before:  # the search found nothing better: the design's own
        return x0, before, before
    return np.asarray(r.x), before, after


def design_schedule(controller, library, cap: float = CAP, progress=None) -> OutputSchedule:
    """Tune the controller's design over the library's slope axis (module docstring): each half
    axis outward from 0, each node started from its neighbour's result."""
    design = controller.design
    if design is None:
        raise StateError("a schedule tunes a design: this controller has none (Controller.from_design)")
    if controller._state is not None or controller.regulator is not None:
        raise StateError("a schedule is for the gait library, which works with the time phase and no speed regulator")
    slopes, gaits = library.slopes, library.slope_gaits
    x0 = design_parameters(design)
    params = np.tile(x0, (slopes.size, 1))
    info = {"cap": cap, "lambda_before": [None] * slopes.size, "lambda_after": [None] * slopes.size}
    i0 = int(np.flatnonzero(slopes == 0.0)[0])
    for order in (range(i0 - 1, -1, -1), range(i0 + 1, slopes.size)):
        start = x0
        for i in order:
            x, before, after = tune_node(controller, gaits[i], start, cap)
            params[i], start = x, x
            info["lambda_before"][i], info["lambda_after"][i] = before, after
            if after > cap:
                warnings.warn(f"the schedule's node at {math.degrees(slopes[i]):+g} deg keeps lambda_s {after:.3f} > {cap:g} "
                              f"(from {before:.3f}): the search's budget did not reach the cap", RuntimeWarning, stacklevel=2)
            if progress is not None:
                progress(float(slopes[i]), before, after)
    lam0 = _lambda(controller)
    info["lambda_before"][i0] = info["lambda_after"][i0] = lam0
    return OutputSchedule(design, slopes, params, info)


