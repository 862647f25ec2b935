"""Orbital stability: variational equations (21) and the monodromy matrix (Section III-A).

Along the desired orbit ``x_d(rho)`` of the augmented system (17) the variational
equation ``dz/dt = (dA_e/dx_e)(x_d(t)) z`` is integrated over one step and composed
with the jump at the landing. We use the saltation form of the jump::

    z+ = S z-,   S = DG + (A_e+ - DG A_e-) psi_x^T / (psi_x A_e-)

where ``G`` is the reset (rho -> 0, (q, v) -> impact and relabelling), ``DG`` its
Jacobian, ``psi_x`` the gradient of the switching function and ``A_e-``, ``A_e+`` the
vector field before and after the jump. The paper writes the same jump as
``Delta z = M_ke z`` with ``S = I + M_ke``; its printed formula omits the division by
``psi_x A_e`` (the transversality factor of A1), which we include.

What the eigenvalues mean (so that a table is not misread):

* The monodromy matrix ``Phi = S Phi_flow(T)`` (11 x 11) has one eigenvalue 1, the flow
  direction of the autonomous system (A3 asks for exactly one), and one structural 0:
  post-impact states have rho = 0.
* The step-to-step map ``P`` (post-impact state to the next post-impact state, phase
  reset; 10 x 10 Jacobian ``DP``) has no unit eigenvalue; its eigenvalues are the
  others of ``Phi``. Its largest modulus is the paper's ``lambda_s`` ("the second
  largest modulus of the monodromy matrix"). It has a structural 0 too: post-impact
  states lie on a 9-dimensional set (the new trailing foot is on the ground).
* The 4 (Case 2) or 8 (Case 1) eigenvalues of the output dynamics are
  ``exp(-K_p T)`` ~ 0 with K_p = 40000; the rest belong to the zero dynamics.

Numerics: the Jacobian ``dA_e/dx_e`` is analytic (RNEA derivatives composed with the
output Jacobians, :meth:`biped_oc.controller.Controller.acceleration_jacobian`). The
orbit-dependent parts (M, RNEA derivatives, reference derivatives) are computed once per
gait on a grid and cached; for a new output function only batched 4x4 solves remain.
The flow is integrated with fixed-step Radau IIA (order 5, L-stable), whose propagators
are batched: it stays accurate and stable despite eigenvalues of order -K_p, where
explicit schemes and Magnus expansions fail.
"""

from __future__ import annotations

from dataclasses import dataclass, field

import numpy as np

from . import _validation as val
from .controller import Controller
from .exceptions import BipedOCError, StateError
from .integrator import A, C
from .model import B, NQ, NU
from .outputs import Reference

NX = 2 * NQ + 1
DEFAULT_INTERVALS = 160
MAX_INTERVALS = 20000
"""Most Radau steps accepted per step (the grid holds 3 * intervals (11, 11) matrices)."""
UNIT_TOL = 1e-4  # the flow eigenvalue is 1 to ~1e-7 at 160 steps, ~4e-6 at 80
# Radau IIA, 3 stages, order 5, L-stable and stiffly accurate (Hairer & Wanner, IV.5): the
# tableau of the simulation's integrator
RADAU_A, RADAU_C = A, C


@dataclass
class MonodromyResult:
    """Monodromy matrix of eq. (21) and the stability criterion (A1)-(A3).

    Attributes:
        matrix: monodromy matrix ``Phi`` of the augmented system, ``(11, 11)``.
        eigenvalues: eigenvalues of ``Phi`` sorted by decreasing modulus, ``(11,)``.
        step_map: Jacobian ``DP`` of the step-to-step map, ``(10, 10)``.
        step_eigenvalues: its eigenvalues, decreasing modulus, ``(10,)``.
        lambda_s: largest modulus of ``step_eigenvalues`` (the paper's objective).
        unit_distance: distance of the eigenvalue of ``Phi`` closest to 1 from 1.
        a1: transversality, ``dpsi/dt`` at the landing (must be < 0) [m/s].
        a2_violations: reasons A2 fails (empty if it holds).
        decoupling_cond: largest condition number of the decoupling matrix along the orbit.
    """

    matrix: np.ndarray
    eigenvalues: np.ndarray
    step_map: np.ndarray
    step_eigenvalues: np.ndarray
    lambda_s: float
    unit_distance: float
    a1: float
    a2_violations: list
    decoupling_cond: float
    info: dict = field(default_factory=dict)

    @property
    def a1_ok(self) -> bool:
        return self.a1 < 0

    @property
    def a2_ok(self) -> bool:
        return not self.a2_violations

    @property
    def a3_ok(self) -> bool:
        """Exactly one eigenvalue of unit modulus (the flow's) and all others inside the unit circle."""
        others = np.abs(self.step_eigenvalues)
        return self.unit_distance < UNIT_TOL and bool(np.all(others < 1.0))

    @property
    def stable(self) -> bool:
        """(A1), (A2) and (A3) hold: the desired orbit is locally orbitally exponentially stable."""
        return self.a1_ok and self.a2_ok and self.a3_ok

    def to_dict(self) -> dict:
        return {
            "eigenvalues": self.eigenvalues, "eigenvalue_moduli": np.abs(self.eigenvalues),
            "step_eigenvalues": self.step_eigenvalues, "lambda_s": self.lambda_s,
            "unit_distance": self.unit_distance, "A1_dpsi_dt": self.a1, "A1": self.a1_ok,
            "A2": self.a2_ok, "A2_violations": self.a2_violations, "A3": self.a3_ok, "stable": self.stable,
            "decoupling_cond": self.decoupling_cond, **self.info,
        }


class OrbitGrid:
    """Orbit-dependent data at the Radau IIA nodes of ``intervals`` equal intervals of [0, T].

    Independent of the output function: reference derivatives, ``M^-1 [0, dtau/dq, dtau/dv]``
    (``(n, 5, 11)``) and ``M^-1 B`` (``(n, 5, 4)``) at the points, and the jump data.
    """

    def __init__(self, gait, robot, intervals: int):
        T = gait.T
        self.intervals = intervals
        self.h = T / intervals
        self.rho = ((np.arange(intervals)[:, None] + RADAU_C[None, :]) * self.h).ravel()
        self.ref = gait.evaluate_exact(self.rho)
        n = self.rho.size
        self.Minv_taux = np.zeros((n, NQ, NX))
        self.MinvB = np.zeros((n, NQ, NU))
        q, v, a, _ = self.ref
        for i in range(n):
            dtau_dq, dtau_dv, M = robot.rnea_derivatives(q[i], v[i], a[i])
            sol = np.linalg.solve(M, np.hstack([dtau_dq, dtau_dv, B]))
            self.Minv_taux[i, :, 1:] = sol[:, : 2 * NQ]
            self.MinvB[i] = sol[:, 2 * NQ :]
        # jump at the landing (independent of the outputs on the orbit)
        qT, vT, aT, _ = gait.evaluate_exact(np.array([T]))
        q0, v0, a0, _ = gait.evaluate_exact(np.array([0.0]))
        self.A_minus = np.r_[1.0, vT[0], aT[0]]
        self.A_plus = np.r_[1.0, v0[0], a0[0]]
        self.x_plus = np.r_[q0[0], v0[0]]
        self.DG = robot.impact_jacobian(qT[0], vT[0])  # (10, 10): d(q+, v+)/d(q-, v-)
        self.psi_x = np.r_[0.0, robot.swing_foot_height_gradient(qT[0]), np.zeros(NQ)]
        self.a1 = float(self.psi_x @ self.A_minus)
        self.a2_violations = robot.impact(qT[0], vT[0]).a2_violations(robot.mu)
        self.torque = np.array([robot.inverse_dynamics(*x)[1:] for x in zip(q, v, a)])  # u_d on the grid
        self.reaction = np.array([robot.ground_reaction(*x) for x in zip(q, v, a)])  # (t, n) on the grid

    def saltation(self, C_x: np.ndarray | None = None) -> np.ndarray:
        """The jump ``S`` of eq. (21) in saltation form, ``(nx, nx)``.

        Without correction (``C_x`` None or empty) on ``x_e = (rho, q, v)``; with it on
        ``(rho, q, v, c)``, where the correction state is reset to ``c+ = C(x+)`` (``C_x`` its
        Jacobian, ``(n_c, 10)``) and is constant during the step (its vector field is 0).
        """
        n_c = 0 if C_x is None else C_x.shape[0]
        nx = NX + n_c
        DG = np.zeros((nx, nx))
        DG[1:NX, 1:NX] = self.DG
        if n_c:
            DG[NX:, 1:NX] = C_x @ self.DG
        A_minus, A_plus = np.r_[self.A_minus, np.zeros(n_c)], np.r_[self.A_plus, np.zeros(n_c)]
        psi_x = np.r_[self.psi_x, np.zeros(n_c)]
        return DG + np.outer(A_plus - DG @ A_minus, psi_x) / self.a1


def orbit_grid(controller: Controller, intervals: int = DEFAULT_INTERVALS) -> OrbitGrid:
    """Cached :class:`OrbitGrid` of the controller's gait and model."""
    gait, robot = controller.gait, controller.robot
    cache = gait.__dict__.setdefault("_orbit_grids", {})
    # by content, not identity: a worker's unpickled robot finds the grid its gait already has
    key = (intervals, robot.digest(), robot.slope, robot.force, robot.mu)
    if key not in cache:
        cache[key] = OrbitGrid(gait, robot, intervals)
    return cache[key]


def _residual_jacobians(controller: Controller, grid: OrbitGrid):
    """Phi_x ``(n, 4, 11)`` and Phi_a ``(n, 4, 5)`` of the imposed output dynamics on the orbit."""
    q, v, a, j = grid.ref
    P_rho, P_q, P_v, P_a = controller.output_residual_jacobian_batch(Reference(grid.rho, q, v, a, j), q, v, a)
    return np.concatenate([P_rho[:, :, None], P_q, P_v], axis=2), P_a


def vector_field_jacobians(controller: Controller, grid: OrbitGrid):
    """dA_e/dx_e at the grid points, ``(n, nx, nx)``, and the decoupling condition numbers ``(n,)``.

    ``da = -M^-1 tau_x + M^-1 B (Y M^-1 B)^-1 (Y M^-1 tau_x - Phi_x)`` with ``Y = Phi_a``;
    with a post-impact correction, ``Phi`` also depends on the correction state ``c`` (columns
    ``-W_c(rho)``; on the orbit ``c = 0``, so nothing else changes).
    """
    Phi_x, Y = _residual_jacobians(controller, grid)
    n, n_c = Phi_x.shape[0], controller.n_c
    taux = grid.Minv_taux
    if n_c:
        Phi_x = np.concatenate([Phi_x, -np.array([controller.correction_matrix(r) for r in grid.rho])], axis=2)
        taux = np.concatenate([taux, np.zeros((n, NQ, n_c))], axis=2)
    D = Y @ grid.MinvB  # decoupling matrices (n, 4, 4)
    du = np.linalg.solve(D, Y @ taux - Phi_x)
    da = -taux + grid.MinvB @ du
    nx = NX + n_c
    J = np.zeros((n, nx, nx))
    J[:, 1 : 1 + NQ, 1 + NQ : NX] = np.eye(NQ)
    J[:, 1 + NQ : NX, :] = da
    return J, np.linalg.cond(D)


def flow_monodromy(J: np.ndarray, h: float) -> np.ndarray:
    """Radau IIA (order 5, L-stable) state-transition matrix of dz/dt = J(t) z.

    The one-step propagator of each interval is independent of the others for a linear
    equation: all are computed in one batched solve of the stage equations
    ``(I - h (A kron I) diag(J_1, J_2, J_3)) Z = 1 kron I`` (stiffly accurate: the
    propagator is the last stage), then multiplied in a pairwise tree.

    Args:
        J: Jacobians at the three Radau nodes of each interval, ``(3 * intervals, n, n)``.
        h: interval length [s].

    Returns:
        the transition matrix over all intervals, ``(n, n)``.
    """
    m, n = J.shape[0] // 3, J.shape[1]
    Js = J.reshape(m, 3, n, n)
    K = np.tile(np.eye(3 * n), (m, 1, 1))
    for i in range(3):
        for j in range(3):
            K[:, i * n : (i + 1) * n, j * n : (j + 1) * n] -= h * RADAU_A[i, j] * Js[:, j]
    rhs = np.tile(np.eye(n), (3, 1))
    E = np.linalg.solve(K, np.broadcast_to(rhs, (m, 3 * n, n)))[:, 2 * n :]
    while E.shape[0] > 1:  # later intervals multiply from the left
        if E.shape[0] % 2:
            E = np.concatenate([E, np.eye(n)[None]], axis=0)
        E = E[1::2] @ E[0::2]
    return E[0]


def monodromy(controller: Controller, intervals: int = DEFAULT_INTERVALS) -> MonodromyResult:
    """Monodromy matrix of the variational equations (21) along the controller's desired orbit.

    Args:
        controller: a :class:`~biped_oc.controller.Controller` (any output function).
        intervals: Radau IIA steps over one step (the Jacobian is evaluated at 3 points each).
    """
    if not isinstance(controller, Controller):
        raise StateError(f"monodromy needs a Controller, got {type(controller).__name__}")
    intervals = val.integer(intervals, "intervals (Radau IIA steps per step)", 1, MAX_INTERVALS)
    grid = orbit_grid(controller, intervals)
    J, cond = vector_field_jacobians(controller, grid)
    Phi_flow = flow_monodromy(J, grid.h)
    C_x = controller.correction_jacobian(grid.x_plus[:NQ], grid.x_plus[NQ:]) if controller.n_c else None
    Phi = grid.saltation(C_x) @ Phi_flow
    # the step map on the section rho = 0: start at (0, dx, C_x dx), shift back along the flow
    E = np.vstack([np.zeros((1, 2 * NQ)), np.eye(2 * NQ)] + ([C_x] if C_x is not None else []))
    DP = (Phi[1:NX] - np.outer(grid.A_plus[1:], Phi[0])) @ E
    ev = _sorted(np.linalg.eigvals(Phi))
    sev = _sorted(np.linalg.eigvals(DP))
    info = {"intervals": intervals, "correction": controller.correction}
    violations = list(grid.a2_violations)
    limits = getattr(controller, "limits", None)
    if limits is not None:  # the constrained law is the IO law only where no constraint is active
        margins = orbit_constraint_margins(grid, limits)
        info["orbit_constraint_margins"] = margins
        if min(margins.values()) <= 0:
            violations.append("a constraint of the constrained controller is active on the orbit "
                              f"(margins {margins}): the monodromy of the IO law does not describe it")
    caveat = getattr(controller, "monodromy_caveat", None)  # a law whose linearization is not the IO law's
    if caveat:
        violations.append(f"{caveat}: the monodromy of the IO law does not describe it; its step map is "
                          "step_map_jacobian_fd's")
    return MonodromyResult(
        matrix=Phi, eigenvalues=ev, step_map=DP, step_eigenvalues=sev, lambda_s=float(np.abs(sev[0])),
        unit_distance=float(np.min(np.abs(ev - 1.0))), a1=grid.a1, a2_violations=violations,
        decoupling_cond=float(np.max(cond)), info=info,
    )


def orbit_constraint_margins(grid: OrbitGrid, limits) -> dict:
    """How far the orbit stays inside the constrained controller's limits (all > 0: none active):
    torque [N m], normal force above its floor [N], friction ``mu F_n - |F_t|`` [N]."""
    Ft, Fn = grid.reaction[:, 0], grid.reaction[:, 1]
    return {"torque": float(limits.torque - np.max(np.abs(grid.torque))),
            "normal_force": float(np.min(Fn) - limits.normal_force),
            "friction": float(np.min(limits.mu * Fn - np.abs(Ft)))}


def _sorted(ev: np.ndarray) -> np.ndarray:
    return ev[np.argsort(-np.abs(ev), kind="stable")]


def step_map(controller: Controller, x0, **sim_options) -> np.ndarray:
    """The step-to-step map P: post-impact state ``(10,)`` to the next post-impact state,
    by one step of the full nonlinear simulation (:func:`biped_oc.simulation.simulate`)."""
    from .simulation import simulate

    x0 = np.asarray(x0, dtype=float)
    opts = {"rtol": 1e-11, "atol": 1e-12, "world": "ideal", **sim_options}
    res = simulate(controller, x0[:NQ], x0[NQ:], steps=1, **opts)
    if res.fell:
        raise StepMapError(f"the step map is undefined here: the robot fell ({res.fall_reason})")
    s = res.steps[0]
    return np.r_[s.q_plus, s.v_plus]


def step_map_jacobian_fd(controller: Controller, eps: float = 1e-6, **sim_options) -> np.ndarray:
    """Central finite-difference Jacobian ``(10, 10)`` of :func:`step_map` at the gait's
    post-impact state: the independent check of :func:`monodromy`."""
    from .numdiff import jacobian

    q0, v0, _ = controller.gait.evaluate(0.0)
    return jacobian(lambda x: step_map(controller, x, **sim_options), np.r_[q0, v0], eps, relative=False)


class StepMapError(BipedOCError, RuntimeError):
    """The step map is undefined at a state: the step from it falls."""
