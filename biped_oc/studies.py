"""Walking studies of Section IV: the Fig. 2 walk from initial errors, orbital distance.

The Fig. 2 initial errors are applied in this package's coordinates (see the README
table): ``q(0+) - q_d(0+) = s * E_Q`` and ``dq(0+) - dq_d(0+) = s * E_V``.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from .controller import Controller
from .simulation import SimulationResult, simulate

#: Fig. 2 initial position errors [rad].
E_Q = np.array([-0.08, 0.15, -0.09, -0.1, 0.09])
#: Fig. 2 initial velocity errors [rad/s].
E_V = np.array([0.1, -0.15, -0.2, 0.2, 0.2])


def initial_state(gait, scale: float = 1.0, dq=E_Q, dv=E_V) -> tuple[np.ndarray, np.ndarray]:
    """Post-impact initial state: the gait's x_d(0) plus ``scale`` times the errors."""
    q0, v0, _ = gait.evaluate(0.0)
    return q0 + scale * np.asarray(dq), v0 + scale * np.asarray(dv)


def step_distances(gait, result: SimulationResult) -> np.ndarray:
    """Distance of each post-impact state to the post-impact point of the gait, ``(n_steps,)``.

    Post-impact states are on a Poincare section (rho = 0), so the plain distance to
    x_d(0) measures convergence of the step-to-step map; its decay rate per step is
    governed by ``lambda_s``.
    """
    q0, v0, _ = gait.evaluate(0.0)
    x0 = np.r_[q0, v0]
    return np.array([np.linalg.norm(np.r_[s.q_plus, s.v_plus] - x0) for s in result.steps])


@dataclass
class WalkSummary:
    """Summary of one walk (for tables and JSON)."""

    case: int
    scale: float
    fell: bool
    fall_reason: str | None
    steps: int
    peak_torque: float
    final_speed: float | None
    final_distance: float | None
    distances: list

    def to_dict(self) -> dict:
        return dict(self.__dict__)


def fig2_walk(controller: Controller, scale: float = 1.0, steps: int = 15, **sim_options) -> tuple[SimulationResult, WalkSummary]:
    """Walk ``steps`` steps from ``scale`` times the Fig. 2 initial errors."""
    q0, v0 = initial_state(controller.gait, scale)
    res = simulate(controller, q0, v0, steps=steps, **sim_options)
    dist = step_distances(controller.gait, res)
    summ = WalkSummary(
        case=getattr(controller.outputs, "case", 0), scale=scale, fell=res.fell, fall_reason=res.fall_reason,
        steps=len(res.steps), peak_torque=res.peak_torque,
        final_speed=float(res.steps[-1].speed) if res.steps else None,
        final_distance=float(dist[-1]) if dist.size else None, distances=dist.tolist(),
    )
    return res, summ


def predicted_decay(lambda_s: float, d0: float, n: int) -> np.ndarray:
    """Distance after k steps predicted by the largest step-map eigenvalue: ``d0 lambda_s^k``."""
    return d0 * lambda_s ** np.arange(n)
