"""Gait design: a minimum-torque periodic walking gait of the hybrid model (Section II-B).

Decision variables: the Bezier coefficients ``alpha`` of the four actuated joints and
the initial unactuated state ``(q0(0), dq0(0))``; the step time is pinned to
``T = step_length / speed``. The unactuated angle is obtained by shooting the
one-dimensional zero dynamics (fixed-step RK4, smooth in the variables, so SLSQP's
finite-difference gradients are clean). The problem::

    minimize   (1/T) * integral_0^T |u(rho)|^2 d rho
    subject to impact(x(T)) = x(0)                       (periodicity through eq. 1, 10 eqs)
               swing foot on the ground at T, at the requested step length (2 eqs)
               swing-foot height > 0 in (0, T), >= clearance over the clearance window
               dh/dt(T) <= -v_min (transversality A1), trailing foot lifts off (A2)
               impulse and single-support ground force in the friction cone, F_n >= F_min
               |u| <= torque_limit, knees not hyperextended
               impact margins over a band of landing times (the ``band`` of the spec): were the
               ground to meet the swing foot at rho = f T (a slope through it), the landing
               would still be admissible with margins (A1 speed, normal impulse, trailing-foot
               lift-off, friction); beyond T the reference is the ``"hold"`` extension

After SLSQP a Newton polish on the exact (DOP853, rtol 1e-13) shooting drives the
periodicity residual to ~1e-11, and the final gait is checked densely (2000 phases).
"""

from __future__ import annotations

import functools

import time
from dataclasses import asdict, dataclass

import numpy as np
from scipy.integrate import solve_ivp
from scipy.optimize import minimize

from .exceptions import GaitError
from .gait import (DEFAULT_MARGIN, Gait, GaitParameters, bezier, hold_polynomial, hold_stop, zero_dynamics,
                   zero_dynamics_acceleration)
from .model import GRAVITY, NQ, R, Biped
from .numdiff import forward_jacobian
from . import _validation as val

# -- the initial guess: a straight-legged symmetric step, knees flexed mid-step [rad]
GUESS_TORSO = 0.05
"""Forward lean of the torso [rad]: a little lean keeps the hip torque of the first iterates small."""
GUESS_SWING_KNEE_BUMP = 0.9
"""Mid-step flexion of the swing knee [rad]: enough for the straight-legged guess to clear the ground."""
GUESS_SWING_HIP_BUMP = 0.3
"""Mid-step forward swing of the swing thigh [rad]."""
GUESS_STANCE_KNEE_BUMP = 0.1
"""Mid-step flexion of the stance knee [rad]."""

# -- the transcription: constraint scales make every row O(1) for SLSQP at its tolerance
MU_SAFETY = 0.9
"""The gait keeps the friction ratio within 90 % of mu (a margin for the feedback)."""
SCALE_LENGTH = 10.0
"""Rows in metres (clearance, step length) are multiplied by this: 1 mm -> 0.01."""
SCALE_VELOCITY = 0.1
"""Periodicity rows of velocities [rad/s] (10x larger than the angles) are multiplied by this."""
IMPULSE_UNIT = 10.0
"""The friction-cone row of the impact impulse is divided by this typical impulse [N s]."""
FORCE_UNIT = 100.0
"""Rows of single-support ground forces are divided by this typical force [N]."""
CLEARANCE_PROFILE = 0.25
"""Between the ends and mid-step the foot must stay above this fraction of the clearance times sin(pi s)."""
FD_STEP = 1e-7
"""Forward-difference step of SLSQP's gradients and of the Newton polish (the variables are
O(1) rad; the shooting is smooth, so the error is O(step) ~ 1e-7)."""


@dataclass(frozen=True)
class GaitSpec:
    """What the designer asks for (SI units).

    Attributes:
        speed: average walking speed [m/s].
        step_length: step length along the ground [m].
        degree: Bezier degree of the actuated joints (>= 5).
        mu: friction coefficient for the constraints (a 10 % safety factor is applied).
        torque_limit: ``|u_i|`` bound [N m].
        clearance: swing-foot height at mid-step, lower bound [m].
        min_normal_force: lower bound of the normal ground force in single support [N].
        min_foot_speed: lower bound of the swing foot's normal speed at landing and of
            the trailing foot's lift-off speed [m/s] (A1, A2 with a margin).
        clearance_window: fractions of the step over which the clearance is required
            (outside it the foot only has to stay above a sine profile of 25 % of it).
        friction_path: the single-support friction ratio stays below this fraction of mu.
        band: landing times (fractions of T) at which the impact margins below are required,
            as if the ground met the swing foot there (early landings before 1, late ones on
            the ``"hold"`` extension after it). Empty: only the nominal landing.
        impulse_margin: least normal impact impulse in the band [N s].
        liftoff_margin: least lift-off speed of the trailing foot in the band [m/s].
        landing_speed: least normal speed of the swing foot toward the ground in the band [m/s].
        friction_impact: the impact impulse stays below this fraction of mu in the band.
        nodes: RK4 steps of the shooting.
        path_every: path constraints every this many RK4 nodes.
        max_iter: SLSQP iterations.
    """

    speed: float = 0.6
    step_length: float = 0.35
    degree: int = 5
    mu: float = 0.7
    torque_limit: float = 150.0
    clearance: float = 0.03
    min_normal_force: float = 30.0
    min_foot_speed: float = 0.05
    clearance_window: tuple = (0.5, 0.5)
    friction_path: float = 0.9
    band: tuple = ()
    impulse_margin: float = 2.0
    liftoff_margin: float = 0.1
    landing_speed: float = 0.2
    friction_impact: float = 0.7
    nodes: int = 200
    path_every: int = 4
    max_iter: int = 300

    @property
    def T(self) -> float:
        return self.step_length / self.speed

    def validate(self, robot: Biped) -> None:
        """Raise :class:`GaitError` for requests that cannot be a walking gait of this robot."""
        from .exceptions import StateError

        try:
            values = {name: val.scalar(getattr(self, name), name.replace("_", " "))
                      for name in ("speed", "step_length", "mu", "torque_limit", "clearance", "min_normal_force",
                                   "min_foot_speed", "impulse_margin", "liftoff_margin", "landing_speed")}
            for name in ("degree", "nodes", "path_every", "max_iter"):
                val.integer(getattr(self, name), name, 1)
        except StateError as exc:
            raise GaitError(f"gait request: {exc}") from exc
        units = {"speed": "m/s", "step_length": "m", "torque_limit": "N m"}
        for name, v in values.items():
            label = name.replace("_", " ")
            if name in units and v <= 0:
                raise GaitError(f"{label} must be positive, got {v} {units[name]}")
            if v < 0:
                raise GaitError(f"{label} must be >= 0, got {v}")
        if self.degree < 5:
            raise GaitError(f"Bezier degree must be >= 5, got {self.degree}")
        vmax = np.sqrt(GRAVITY * robot.leg_length)
        if self.speed >= vmax:
            raise GaitError(
                f"speed {self.speed} m/s is beyond walking for a {robot.leg_length} m leg: at sqrt(g l) = {vmax:.2f} m/s "
                "(Froude number 1) the stance foot leaves the ground"
            )
        if self.step_length >= 1.5 * robot.leg_length:
            raise GaitError(
                f"step length {self.step_length} m is not reachable with {robot.leg_length} m legs "
                f"(keep it below {1.5 * robot.leg_length:.2f} m)"
            )
        if self.clearance >= 0.5 * robot.leg_length:
            raise GaitError(f"clearance {self.clearance} m is too large for {robot.leg_length} m legs")
        lo, hi = self.clearance_window
        if not 0.0 < lo <= hi < 1.0:
            raise GaitError(f"clearance window must satisfy 0 < start <= end < 1 (fractions of T), got {self.clearance_window}")
        if any(not 0.5 < f < 1.0 + DEFAULT_MARGIN for f in self.band):
            raise GaitError(f"band fractions must lie in (0.5, {1 + DEFAULT_MARGIN}) (the gait's domain), got {self.band}")
        if not 0.0 < self.friction_path <= 1.0 or not 0.0 < self.friction_impact <= 1.0:
            raise GaitError("friction_path and friction_impact are fractions of mu in (0, 1]")

    @classmethod
    def robust(cls, **kwargs) -> "GaitSpec":
        """The request of the shipped gaits: clearance over the middle 40 % of the step, a
        single-support friction ratio within half of mu, and impact margins for landings
        from 10 % early to 10 % late."""
        return cls(**{"clearance_window": (0.3, 0.7), "friction_path": 0.5, "band": (0.9, 0.95, 1.05, 1.1),
                      "torque_limit": 60.0, **kwargs})


def initial_guess(robot: Biped, spec: GaitSpec) -> GaitParameters:
    """A straight-legged symmetric step with a flexed swing knee mid-step."""
    th = np.arcsin(0.5 * spec.step_length / robot.leg_length)
    torso = GUESS_TORSO
    # absolute angles: stance leg -th, torso `torso`, swing thigh +th (trailing leg)
    q_start = np.array([-th, 0.0, th + torso, th - torso, 0.0])
    q_end = R @ q_start
    M = spec.degree
    s = np.linspace(0.0, 1.0, M + 1)
    alpha = q_start[1:, None] * (1 - s) + q_end[1:, None] * s
    bump = np.sin(np.pi * s)
    alpha[3] += GUESS_SWING_KNEE_BUMP * bump  # swing knee flexes
    alpha[2] -= GUESS_SWING_HIP_BUMP * bump  # swing hip swings the thigh forward
    alpha[0] -= GUESS_STANCE_KNEE_BUMP * bump  # stance knee flexes a little
    return GaitParameters(alpha, spec.T, float(q_start[0]), float(2 * th / spec.T))


class _Problem:
    """Shooting transcription of the gait problem; caches the last evaluation."""

    def __init__(self, robot: Biped, spec: GaitSpec):
        self.robot, self.spec = robot, spec
        self.T = spec.T
        N = spec.nodes
        # the shooting runs past T, on the "hold" extension, to the band's latest landing
        self.band_idx = np.array([int(round(f * N)) for f in spec.band], dtype=int)
        self.n_ext = max([N] + list(self.band_idx))
        self.rho = np.arange(self.n_ext + 1) * (self.T / N)
        # path constraints every `path_every` nodes, and always at mid-step (the clearance row)
        self.path_idx = np.union1d(np.arange(0, N + 1, spec.path_every), [N // 2])
        self._cache_z = self._jac_z = None
        self._cache = self._jac = None
        self.executor, self.workers = None, 1  # where the Jacobian's shifted problems run (design_gait)

    def __getstate__(self):  # a worker gets the problem, not this process's caches and executor
        state = dict(self.__dict__)
        state.update(_cache_z=None, _jac_z=None, _cache=None, _jac=None, executor=None)
        return state

    def params(self, z) -> GaitParameters:
        return GaitParameters.from_vector(z, self.spec.degree, self.T)

    def _basis(self, s):
        """Basis matrices at parameters s (= rho / T) for derivative orders 0, 1, 2 (scaled to
        rho): the Bezier basis up to s = 1, the "hold" extension's (linear in alpha) after it."""
        s = np.asarray(s, dtype=float)
        eye = np.eye(self.spec.degree + 1)
        out = [b.T / self.T**k for k, b in enumerate(bezier(eye, np.minimum(s, 1.0), 2))]  # each (M+1, N)
        late = s > 1.0
        if np.any(late):
            end = [b / self.T**k for k, b in enumerate(bezier(eye, 1.0, 2))]  # (M+1,) each: q, v, a at T
            stop = hold_stop(self.T)
            C = hold_polynomial(end[0], end[1], end[2], stop)  # (5, M+1)
            tau = np.minimum((s[late] - 1.0) * self.T, stop)
            for k in range(3):
                D = C
                for _ in range(k):
                    D = D[1:] * np.arange(1, D.shape[0])[:, None]
                val = (tau[:, None] ** np.arange(D.shape[0])) @ D  # (n_late, M+1)
                if k:
                    val[(s[late] - 1.0) * self.T >= stop] = 0.0
                out[k][:, late] = val.T
        return out

    def shoot(self, p: GaitParameters):
        """RK4 of the zero dynamics: arrays q, v, a of shape (N + 1, 5) at the nodes."""
        if not hasattr(self, "_Bn"):
            N = self.spec.nodes
            self._Bn = self._basis(self.rho / self.T)
            self._Bm = self._basis((self.rho[:-1] + 0.5 * self.T / N) / self.T)
        h = self.T / self.spec.nodes
        An = [p.alpha @ b for b in self._Bn]  # (4, N+1) each
        Am = [p.alpha @ b for b in self._Bm]  # (4, N)
        robot = self.robot
        nodes, mids = [np.ascontiguousarray(A.T) for A in An], [np.ascontiguousarray(A.T) for A in Am]  # rows: nodes
        scratch = np.empty(NQ), np.empty(NQ)

        def f(y0, y1, A, i):  # (dq0/dt, d2q0/dt2) with the actuated joints at row i of A
            return y1, zero_dynamics_acceleration(robot, y0, y1, A[0][i], A[1][i], A[2][i], scratch)

        # RK4 in scalars (the same operations as on 2-vectors, in the same order: the same numbers;
        # numpy's per-call overhead on 2-vectors was most of the shooting's time)
        y0, y1 = p.q0, p.dq0
        ys = [(y0, y1)]
        for i in range(self.n_ext):
            a0, a1 = f(y0, y1, nodes, i)
            b0, b1 = f(y0 + h / 2 * a0, y1 + h / 2 * a1, mids, i)
            c0, c1 = f(y0 + h / 2 * b0, y1 + h / 2 * b1, mids, i)
            d0, d1 = f(y0 + h * c0, y1 + h * c1, nodes, i + 1)
            y0, y1 = y0 + h / 6 * (a0 + 2 * b0 + 2 * c0 + d0), y1 + h / 6 * (a1 + 2 * b1 + 2 * c1 + d1)
            ys.append((y0, y1))
        ys = np.array(ys, dtype=float)
        q = np.column_stack([ys[:, 0], An[0].T])
        v = np.column_stack([ys[:, 1], An[1].T])
        a0 = np.array([robot.unactuated_acceleration(q[i], v[i], An[2][:, i]) for i in self.path_idx])
        a = np.full((q.shape[0], NQ), np.nan)
        a[self.path_idx] = np.column_stack([a0, An[2][:, self.path_idx].T])
        return q, v, a

    def evaluate(self, z):
        if self._cache_z is not None and np.array_equal(z, self._cache_z):
            return self._cache
        p = self.params(z)
        out = self._evaluate(p, *self.shoot(p))
        self._cache_z, self._cache = np.array(z, copy=True), out
        return out

    def jacobian(self, z, h: float = FD_STEP):
        """Forward-difference Jacobians of cost, eq and ineq in one sweep (cached)."""
        if self._jac_z is not None and np.array_equal(z, self._jac_z):
            return self._jac
        f0 = self.evaluate(z)
        keys = list(f0)
        sizes = np.cumsum([0] + [np.size(f0[k]) for k in keys])

        def values(points):  # the shifted problems, one part per worker of the executor
            chunks = np.array_split(np.arange(len(points)), self.workers)
            parts = self.executor.map(_stacked_values, [self] * len(chunks), [[points[i] for i in c] for c in chunks],
                                      [keys] * len(chunks))
            return [v for part in parts for v in part]

        J = forward_jacobian(functools.partial(_stacked, self, keys), np.asarray(z, dtype=float), h,
                             f0=np.concatenate([np.atleast_1d(f0[k]) for k in keys]),
                             values=values if self.executor is not None else None)
        rows = {k: J[sizes[i]:sizes[i + 1]] for i, k in enumerate(keys)}
        self._jac_z, self._jac = np.array(z, copy=True), rows
        return rows

    def _evaluate(self, p, q, v, a):
        robot, spec = self.robot, self.spec
        mu = MU_SAFETY * spec.mu
        mu_path = min(MU_SAFETY, spec.friction_path) * spec.mu
        idx = self.path_idx
        N = spec.nodes
        q_band, v_band = q[self.band_idx], v[self.band_idx]
        q, v = q[: N + 1], v[: N + 1]
        u, F, hsw = [], [], []
        for i in idx:  # the robot's unchecked paths: the shooting's arrays are finite floats of shape (5,)
            u.append(robot.rnea(q[i], v[i], a[i])[1:])
            F.append(robot.reaction(q[i], v[i], a[i]))
            hsw.append(float(robot.normal @ robot.swing_foot_unchecked(q[i])[0]))
        u, F, hsw = np.array(u), np.array(F), np.array(hsw)
        cost = np.trapezoid(np.sum(u**2, axis=1), self.rho[idx]) / self.T / spec.torque_limit**2
        # end of step: foot on the ground at the requested step length, periodic through the impact
        foot = robot.swing_foot_ground(q[-1], v[-1])
        imp = robot.impact(q[-1], v[-1])
        eq = np.r_[
            (imp.q - q[0]),
            (imp.v - v[0]) * SCALE_VELOCITY,
            (foot[0] - spec.step_length) * SCALE_LENGTH,
            foot[1] * SCALE_LENGTH,
        ]
        s = self.rho[idx] / self.T
        inner = (s > 0) & (s < 1)
        lo, hi = spec.clearance_window
        window = (s >= lo - 1e-12) & (s <= hi + 1e-12)
        if not np.any(window):  # the window between two path nodes: the nearest one
            window = np.abs(s - 0.5 * (lo + hi)) == np.min(np.abs(s - 0.5 * (lo + hi)))
        profile = CLEARANCE_PROFILE * spec.clearance * np.sin(np.pi * s[inner])
        band = np.array([landing_margins(robot, qb, vb) for qb, vb in zip(q_band, v_band)]).reshape(-1, 4)
        ineq = np.r_[
            (hsw[inner] - profile) * SCALE_LENGTH,
            (hsw[window] - spec.clearance) * SCALE_LENGTH,
            (-band[:, 0] - spec.landing_speed),  # A1 in the band: the foot comes down
            (band[:, 1] - spec.impulse_margin) / IMPULSE_UNIT,  # A2: a positive normal impulse
            (band[:, 3] - spec.liftoff_margin),  # A2: the trailing foot lifts off
            (spec.friction_impact * spec.mu * band[:, 1] - np.abs(band[:, 2])) / IMPULSE_UNIT,
            (-foot[3] - spec.min_foot_speed),  # A1 with margin: swing foot descends at T
            (imp.trailing_velocity[1] - spec.min_foot_speed),  # A2: trailing foot lifts off
            (mu * imp.impulse[1] - abs(imp.impulse[0])) / IMPULSE_UNIT,
            (F[:, 1] - spec.min_normal_force) / FORCE_UNIT,
            (mu_path * F[:, 1] - F[:, 0]) / FORCE_UNIT,
            (mu_path * F[:, 1] + F[:, 0]) / FORCE_UNIT,
            (1.0 - np.abs(u.ravel()) / spec.torque_limit),
            -p.alpha[0],  # stance knee never hyperextends: q1 <= 0 (Bezier convex hull)
            p.alpha[3],  # swing knee never hyperextends: q4 >= 0
        ]
        return {"cost": cost, "eq": eq, "ineq": ineq}


def _stacked(prob: _Problem, keys, z) -> np.ndarray:
    """The problem's values (cost, eq, ineq) at ``z``, stacked in the order ``keys``."""
    p = prob.params(z)
    out = prob._evaluate(p, *prob.shoot(p))
    return np.concatenate([np.atleast_1d(out[k]) for k in keys])


def _stacked_values(prob: _Problem, zs, keys) -> list:
    """Worker: :func:`_stacked` at several points."""
    return [_stacked(prob, keys, z) for z in zs]


def landing_margins(robot: Biped, q, v) -> tuple[float, float, float, float]:
    """The impact at (q, v) were the ground to pass through both feet there (a slope through
    the stance foot and the swing foot): ``(swing-foot normal speed, normal impulse,
    tangential impulse, trailing-foot lift-off speed)`` in that ground's axes [m/s, N s]."""
    p, J = robot.swing_foot(q)
    gamma = np.arctan2(p[1], p[0])
    t, n = np.array([np.cos(gamma), np.sin(gamma)]), np.array([-np.sin(gamma), np.cos(gamma)])
    imp = robot.impact(q, v)  # components in the robot's own (level) ground axes: world x, z
    world = np.array([robot.tangent, robot.normal]).T  # level axes -> world
    lam, trail = world @ imp.impulse, world @ imp.trailing_velocity
    return float(n @ (J @ v)), float(n @ lam), float(t @ lam), float(n @ trail)


def _exact_residual(robot: Biped, spec: GaitSpec, z) -> np.ndarray:
    """Periodicity and landing residuals with DOP853 at rtol 1e-13 (unscaled, SI units)."""
    p = GaitParameters.from_vector(z, spec.degree, spec.T)
    T = spec.T

    def rhs(r, y):
        b = bezier(p.alpha, r / T, 2)
        return zero_dynamics(robot, y, b[0], b[1] / T, b[2] / T**2)

    sol = solve_ivp(rhs, (0.0, T), [p.q0, p.dq0], method="DOP853", rtol=1e-13, atol=1e-13)
    b0 = bezier(p.alpha, 0.0, 1)
    bT = bezier(p.alpha, 1.0, 1)
    q0 = np.r_[p.q0, b0[0]]
    v0 = np.r_[p.dq0, b0[1] / T]
    qT = np.r_[sol.y[0, -1], bT[0]]
    vT = np.r_[sol.y[1, -1], bT[1] / T]
    imp = robot.impact(qT, vT)
    foot = robot.swing_foot_ground(qT, vT)
    return np.r_[imp.q - q0, imp.v - v0, foot[0] - spec.step_length, foot[1]]


def polish(robot: Biped, spec: GaitSpec, z, tol: float = 1e-11, max_iter: int = 6):
    """Minimum-norm Newton steps on the exact periodicity residual. Returns (z, residual norm)."""
    z = np.array(z, dtype=float)
    r = _exact_residual(robot, spec, z)
    for _ in range(max_iter):
        if np.max(np.abs(r)) <= tol:
            break
        J = forward_jacobian(lambda zz: _exact_residual(robot, spec, zz), z, FD_STEP, f0=r)
        z = z - np.linalg.lstsq(J, r, rcond=None)[0]
        r = _exact_residual(robot, spec, z)
    return z, float(np.max(np.abs(r)))


def check_gait(gait: Gait, spec: GaitSpec, n: int = 2000) -> dict:
    """Dense check of the path constraints and of A1/A2 on a finished gait.

    Returns a report dict with the measured extremes and ``violations`` (list of str).
    """
    smp = gait.sample(n)
    rho, q, F, foot = smp.rho, smp.q, smp.F, smp.foot
    imp = gait.impact()
    inner = slice(1, n)
    lo, hi = spec.clearance_window
    win = (rho >= lo * gait.T) & (rho <= hi * gait.T)
    late = gait.with_extension("hold")
    band = {f: landing_margins(gait.robot, *late.evaluate(f * gait.T)[:2]) for f in spec.band}
    rep = {
        "clearance_window": [lo, hi],
        "min_window_clearance": float(np.min(foot[win, 1])) if np.any(win) else float(foot[n // 2, 1]),
        "band": {f"{f:g}": {"foot_normal_speed": m[0], "normal_impulse": m[1], "impulse_friction_ratio": abs(m[2] / m[1]) if m[1] > 0 else float("inf"),
                            "liftoff_speed": m[3]} for f, m in band.items()},
        "speed": gait.speed(),
        "step_length": gait.step_length(),
        "T": gait.T,
        "peak_torque": float(np.max(np.abs(smp.u))),
        "rms_torque": float(np.sqrt(np.mean(np.sum(smp.u ** 2, axis=1)))),
        "periodicity_residual": float(np.max(np.abs(gait.periodicity_residual()))),
        # midpoints of the check grid: never the Hermite nodes of q0, where the residual is zero by construction
        "dynamics_residual": float(np.max(gait.dynamics_residual((0.5 * (rho[:-1] + rho[1:]))[:: max(1, n // 200)]))),
        "min_inner_foot_height": float(np.min(foot[inner, 1])),
        "mid_step_clearance": float(foot[n // 2, 1]),
        "max_foot_height": float(np.max(foot[:, 1])),
        "min_normal_force": float(np.min(F[:, 1])),
        "max_friction_ratio": float(np.max(np.abs(F[:, 0] / F[:, 1]))),
        "landing_normal_speed": float(foot[-1, 3]),
        "liftoff_normal_speed": float(imp.trailing_velocity[1]),
        "impact_impulse": imp.impulse.tolist(),
        "impact_friction_ratio": imp.friction_ratio(),
        "max_stance_knee": float(np.max(q[:, 1])),
        "min_swing_knee": float(np.min(q[:, 4])),
    }
    viol = []
    if rep["periodicity_residual"] > 1e-9:
        viol.append(f"periodicity residual {rep['periodicity_residual']:.2e} > 1e-9")
    if rep["min_inner_foot_height"] <= 0:
        viol.append(f"swing foot touches the ground inside the step (min height {rep['min_inner_foot_height']:.3g} m)")
    if rep["min_window_clearance"] < spec.clearance - 1e-4:
        viol.append(f"clearance {rep['min_window_clearance']:.4f} m < {spec.clearance} m over {lo:g}-{hi:g} of the step")
    if rep["min_normal_force"] <= 0:
        viol.append(f"normal ground force {rep['min_normal_force']:.3g} N <= 0 (the stance foot lifts)")
    if rep["max_friction_ratio"] > spec.friction_path * spec.mu + 1e-3:
        viol.append(f"friction ratio {rep['max_friction_ratio']:.3f} > {spec.friction_path:g} mu = {spec.friction_path * spec.mu:.3g}")
    for f, m in rep["band"].items():
        tol = 1e-3
        if m["foot_normal_speed"] > -spec.landing_speed + tol:
            viol.append(f"landing at {f} T: the swing foot comes down at {-m['foot_normal_speed']:.3g} m/s < {spec.landing_speed} m/s")
        if m["normal_impulse"] < spec.impulse_margin - tol:
            viol.append(f"landing at {f} T: normal impulse {m['normal_impulse']:.3g} N s < {spec.impulse_margin} N s")
        if m["liftoff_speed"] < spec.liftoff_margin - tol:
            viol.append(f"landing at {f} T: trailing foot lifts off at {m['liftoff_speed']:.3g} m/s < {spec.liftoff_margin} m/s")
        if m["impulse_friction_ratio"] > spec.friction_impact * spec.mu + tol:
            viol.append(f"landing at {f} T: impulse friction ratio {m['impulse_friction_ratio']:.3g} > {spec.friction_impact:g} mu")
    if rep["peak_torque"] > spec.torque_limit * (1 + 1e-3):
        viol.append(f"peak torque {rep['peak_torque']:.1f} N m > {spec.torque_limit} N m")
    if rep["landing_normal_speed"] >= 0:
        viol.append("A1 fails: the swing foot does not descend at landing")
    viol += ["A2 fails: " + m for m in imp.a2_violations(spec.mu)]
    if rep["max_stance_knee"] > 1e-3 or rep["min_swing_knee"] < -1e-3:
        viol.append("a knee hyperextends")
    rep["violations"] = viol
    return rep


@dataclass
class DesignResult:
    gait: Gait
    report: dict
    success: bool


def design_gait(robot: Biped | None = None, spec: GaitSpec | None = None, *, progress: bool = False,
                start: GaitParameters | None = None, executor=None, workers: int = 2) -> DesignResult:
    """Design a periodic gait (see module docstring). Raises :class:`GaitError` on failure.

    Args:
        robot: the biped (default: the paper's).
        spec: the request (default :class:`GaitSpec()`).
        progress: show a progress bar of the SLSQP iterations.
        start: initial guess (default :func:`initial_guess`).
        executor: where the finite-difference Jacobian's shifted problems run, in ``workers``
            parts (a process pool: the same numbers, bit for bit, sooner); None: here.
    """
    from .io import versions

    if robot is None:
        from .robots import load_robot

        robot = load_robot()
    spec = spec or GaitSpec()
    spec.validate(robot)
    t0 = time.perf_counter()
    prob = _Problem(robot, spec)
    if executor is not None:
        prob.executor, prob.workers = executor, val.integer(workers, "workers", 1)
    p0 = start or initial_guess(robot, spec)
    if p0.alpha.shape[1] != spec.degree + 1:
        raise GaitError(f"start has degree {p0.alpha.shape[1] - 1}, spec asks for {spec.degree}")
    z0 = p0.vector()

    bar = None
    if progress:
        from tqdm import tqdm

        bar = tqdm(total=spec.max_iter, desc="gait design (SLSQP)", unit="it")

    def cb(zk):
        if bar is not None:
            ev = prob.evaluate(zk)
            viol = max(np.max(np.abs(ev["eq"])), max(0.0, -np.min(ev["ineq"])))
            bar.set_postfix(cost=f"{ev['cost']:.4f}", viol=f"{viol:.1e}")
            bar.update(1)

    cons = [
        {"type": "eq", "fun": lambda z: prob.evaluate(z)["eq"], "jac": lambda z: prob.jacobian(z)["eq"]},
        {"type": "ineq", "fun": lambda z: prob.evaluate(z)["ineq"], "jac": lambda z: prob.jacobian(z)["ineq"]},
    ]
    res = minimize(
        lambda z: prob.evaluate(z)["cost"], z0, jac=lambda z: prob.jacobian(z)["cost"][0],
        method="SLSQP", constraints=cons, options={"maxiter": spec.max_iter, "ftol": 1e-10}, callback=cb,
    )
    if bar is not None:
        bar.close()
    z, resid = polish(robot, spec, res.x)
    params = GaitParameters.from_vector(z, spec.degree, spec.T, DEFAULT_MARGIN)
    try:
        gait = Gait(robot, params)
    except GaitError as exc:
        raise GaitError(f"gait design failed: the designed gait cannot be integrated ({exc})") from exc
    report = check_gait(gait, spec)
    report.update(
        slsqp_status=int(res.status), slsqp_message=str(res.message), slsqp_iterations=int(res.nit),
        exact_residual=resid, design_time_s=time.perf_counter() - t0,
    )
    info = {"spec": asdict(spec), "report": report, "versions": versions(),
            "made_by": "biped_oc.gait_design.design_gait (SLSQP on RK4 shooting + Newton polish on DOP853)"}
    gait.info = info  # the gait is already built: only its record is added
    success = not report["violations"]
    if not success:
        raise GaitError(
            f"gait design for speed {spec.speed} m/s, step {spec.step_length} m did not reach a valid gait "
            f"(SLSQP: {res.message}): " + "; ".join(report["violations"])
        )
    return DesignResult(gait, report, success)
