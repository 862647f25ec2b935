"""A time-parameterized desired gait that is an exact periodic orbit of the hybrid model.

Section II-B: the desired gait ``q_d(rho)`` with the phase ``rho = t - T_k`` of eq. (16).

* The four actuated coordinates ``q[1:]`` are Bezier polynomials in ``s = rho / T`` of
  degree ``M >= 5`` (coefficients ``alpha``, shape ``(4, M + 1)``).
* The unactuated coordinate ``q[0]`` is not free: it solves the first row of eq. (1),
  ``M[0, :] qdd + h[0] = 0`` (B has a zero first row), a one-dimensional "zero
  dynamics" driven by the actuated trajectories. It is integrated from
  ``(q0(0), dq0(0))`` with DOP853 at ``rtol = atol = 1e-13`` and stored as a piecewise
  septic Hermite interpolant (values, rates, accelerations and jerks at the nodes, the
  last two from the equations of motion), so ``q_d`` satisfies the equations of motion
  to ~1e-11 at every phase, not only at nodes.
* Periodicity: ``impact(q_d(T), dq_d(T)) = (q_d(0), dq_d(0))`` to ~1e-11 after design.

The gait is valid on ``[0, (1 + margin) T]`` (a late landing still has a reference).
"""

from __future__ import annotations

import hashlib
import json
import math
import threading
import warnings
from collections import OrderedDict
from dataclasses import dataclass
from importlib import resources
from pathlib import Path

import numpy as np
from scipy.integrate import solve_ivp
from scipy.special import comb

from .exceptions import FileFormatError, GaitError, IdentityError
from .model import NQ, NU, Biped

DEFAULT_MARGIN = 0.25
"""Validity margin beyond T, as a fraction of T."""
NODES_PER_STEP = 400
"""Hermite nodes of the unactuated angle per step time T: the septic interpolant's error
(h^8 scaling) is then below the integrator's 1e-13."""
PERIODICITY_TOL = 1e-8
"""Largest periodicity residual max|impact(x_d(T)) - x_d(0)| of a gait that is loaded as a
periodic orbit: shipped gaits are at ~1e-12, and above 1e-8 the monodromy's eigenvalues
(which assume an exact orbit) are no longer meaningful to their printed digits."""
Q0_BOUND = 10.0
"""Bound on ``|q0|`` and ``|dq0/dt|`` [rad, rad/s] while integrating the zero dynamics: beyond it the
gait is diverging (the robot falls over), and the integration stops with a GaitError."""
FORMAT = "biped_oc.gait/2"
MAX_STEP_TIME = 10.0
"""Longest step time accepted [s]: a walking step of a legged robot lasts well under a second."""
EXTENSIONS = ("polynomial", "hold")
"""What the desired trajectory is when a step runs past T (a late landing):

* ``"polynomial"``: the Bezier polynomials continued (the paper says nothing; they grow fast:
  the stance shin reaches 0.70 rad at 1.25 T on the shipped paper gait);
* ``"hold"``: the actuated joints come to rest in ``HOLD_STOP * T`` with a smooth stop (a
  quartic matching position, rate and acceleration at T, zero rate and acceleration at the
  end: C^2) and hold that posture; the robot then falls forward over its stance leg until
  the swing foot lands, as the unactuated angle's zero dynamics say (q_d[0] beyond T is
  their solution with the held joints).

A landing before T needs nothing: the next step starts at phase 0 from the post-impact state.
The nominal orbit never uses the extension (it lands at T), so the monodromy is the same."""
HOLD_STOP = 0.1
"""Length of the smooth stop of the ``"hold"`` extension, as a fraction of T."""


def hold_stop(T: float, margin: float = DEFAULT_MARGIN) -> float:
    """The smooth stop's length [s]: ``HOLD_STOP * T`` rounded to the gait's node spacing."""
    h = (1.0 + margin) * T / int(NODES_PER_STEP * (1 + margin))
    return max(1, round(HOLD_STOP * T / h)) * h


def hold_polynomial(q, v, a, stop: float) -> np.ndarray:
    """Power series in ``tau = rho - T`` (rows: tau^0..tau^4) of the smooth stop that starts at
    position ``q``, rate ``v`` and acceleration ``a`` (arrays of any common shape) and ends at
    rest (zero rate and acceleration) at ``tau = stop``: C^2 at both ends."""
    A = np.array([[3 * stop**2, 4 * stop**3], [6 * stop, 12 * stop**2]])
    v, a = np.asarray(v, dtype=float), np.asarray(a, dtype=float)
    c3, c4 = np.tensordot(np.linalg.inv(A), -np.stack([v + a * stop, a]), axes=1)
    return np.stack([np.asarray(q, dtype=float), v, a / 2, c3, c4])


# --------------------------------------------------------------------------- Bezier polynomials
def bezier(alpha: np.ndarray, s, order: int = 3) -> list[np.ndarray]:
    """Bezier polynomial and its derivatives with respect to ``s``.

    Args:
        alpha: coefficients, shape ``(n, M + 1)``.
        s: scalar or array ``(N,)`` of curve parameters (any real value: the
            polynomial extends beyond [0, 1]).
        order: highest derivative returned.

    Returns:
        ``[b, b', ..., b^(order)]``, each of shape ``(N, n)`` (or ``(n,)`` for a scalar s).
    """
    alpha = np.asarray(alpha, dtype=float)
    s_arr = np.atleast_1d(np.asarray(s, dtype=float))
    out = []
    coeffs = alpha
    for k in range(order + 1):
        m = coeffs.shape[1] - 1
        if m < 0:
            val_k = np.zeros((s_arr.size, alpha.shape[0]))
        else:
            i = np.arange(m + 1)
            basis = comb(m, i) * s_arr[:, None] ** i * (1.0 - s_arr[:, None]) ** (m - i)
            val_k = basis @ coeffs.T
        out.append(val_k if np.ndim(s) else val_k[0])
        coeffs = m * np.diff(coeffs, axis=1) if m > 0 else np.zeros((alpha.shape[0], 0))
    return out


# --------------------------------------------------------------------------- zero dynamics
def zero_dynamics(robot: Biped, y, qa, dqa, ddqa) -> np.ndarray:
    """Right-hand side ``(dq0/dt, d2q0/dt2)`` of the gait's one-dimensional zero dynamics.

    Row 0 of eq. (1) with the actuated joints on their trajectory ``(qa, dqa, ddqa)`` (each
    ``(4,)``) and the unactuated state ``y = (q0, dq0/dt)``. The gait's integrator and the gait
    design's exact polish call it; the design's shooting calls :func:`zero_dynamics_acceleration`.
    """
    return np.array([y[1], zero_dynamics_acceleration(robot, y[0], y[1], qa, dqa, ddqa)])


def zero_dynamics_acceleration(robot: Biped, q0: float, dq0: float, qa, dqa, ddqa, scratch=None) -> float:
    """``d2q0/dt2`` of :func:`zero_dynamics` (the only copy of the equation), from scalars ``q0,
    dq0``; ``scratch``: two arrays ``(5,)`` to hold q and v (a hot loop reuses them)."""
    q, v = scratch if scratch is not None else (np.empty(NQ), np.empty(NQ))  # not np.r_: 8 us a call
    q[0], q[1:], v[0], v[1:] = q0, qa, dq0, dqa
    return robot.unactuated_acceleration(q, v, ddqa)


def _septic_hermite(d, h: float) -> list[np.ndarray]:
    """Local coefficients of the septic Hermite interpolant on a uniform grid.

    Args:
        d: ``(N, 4)`` values and first three derivatives at the nodes, or a pair ``(left,
            right)`` of them: the derivatives seen from the interval left and right of each node.
        h: node spacing.

    Returns:
        4 arrays; the k-th, shape ``(N - 1, 8 - k)``, holds the coefficients (lowest power
        first) of ``h^k d^k p / dx^k`` in the local variable ``t = (x - x_i) / h`` in [0, 1].
    """
    # conditions p^(j)(0) = h^j f^(j)(x_i), p^(j)(1) = h^j f^(j)(x_i+1), j = 0..3
    A = np.zeros((8, 8))
    for j in range(4):
        for k in range(j, 8):
            fall = np.prod(np.arange(k - j + 1, k + 1)) if j else 1.0
            A[j, k] = fall if k == j else 0.0
            A[4 + j, k] = fall
    scale = h ** np.arange(4)
    left, right = d if isinstance(d, tuple) else (d, d)
    rhs = np.hstack([right[:-1] * scale, left[1:] * scale])  # (N-1, 8): each interval's own limits
    c = np.linalg.solve(A, rhs.T).T
    out = [c]
    for _ in range(3):
        c = c[:, 1:] * np.arange(1, c.shape[1])
        out.append(c)
    return out


def _monomial_derivatives(alpha: np.ndarray, T: float, order: int) -> list[np.ndarray]:
    """Power-basis coefficients in rho of a Bezier curve in s = rho / T and of its derivatives.

    Returns ``order + 1`` arrays; the k-th has shape ``(M + 1 - k, n)`` (lowest power first).
    """
    M = alpha.shape[1] - 1
    conv = np.zeros((M + 1, M + 1))  # conv[k, i]: coefficient of s^k in the i-th Bernstein polynomial
    for i in range(M + 1):
        for k in range(i, M + 1):
            conv[k, i] = comb(M, i) * comb(M - i, k - i) * (-1) ** (k - i)
    c = (conv @ alpha.T) / T ** np.arange(M + 1)[:, None]
    out = [c]
    for _ in range(order):
        c = c[1:] * np.arange(1, c.shape[0])[:, None]
        out.append(c)
    return out


def _derivative_coefficients(c: np.ndarray, order: int) -> list:
    """The power-series coefficients ``(m - k, n)`` of the derivatives 1..order of ``c`` ``(m, n)``."""
    out = []
    for _ in range(order):
        c = c[1:] * np.arange(1, c.shape[0])[:, None] if c.shape[0] > 1 else np.zeros((0, c.shape[1]))
        out.append(c)
    return out


def _monomial_derivatives_upto(act: list, order: int) -> list:
    return act[: order + 1] + [np.zeros((0, NU))] * max(0, order + 1 - len(act))


@dataclass(frozen=True)
class GaitParameters:
    """The numbers that define a gait (what the gait file stores).

    Attributes:
        alpha: Bezier coefficients of q[1:] in s = rho / T, shape ``(4, M + 1)`` [rad].
        T: nominal step time [s].
        q0: initial unactuated angle q[0](0) [rad].
        dq0: initial unactuated rate dq[0]/dt(0) [rad/s].
        margin: validity beyond T, fraction of T.
    """

    alpha: np.ndarray
    T: float
    q0: float
    dq0: float
    margin: float = DEFAULT_MARGIN

    def validate(self) -> None:
        """Raise :class:`GaitError` for numbers that cannot define a gait (shape, non-finite, T <= 0)."""
        a = np.asarray(self.alpha)
        if a.ndim != 2 or a.shape[0] != NU or a.shape[1] < 6:
            raise GaitError(f"alpha must have shape (4, M+1) with degree M >= 5, got {a.shape}")
        if not np.all(np.isfinite(a)):
            raise GaitError(f"alpha has non-finite entries ({int(np.sum(~np.isfinite(a)))} of {a.size})")
        for name in ("T", "q0", "dq0", "margin"):
            if not np.isfinite(getattr(self, name)):
                raise GaitError(f"gait parameter {name} must be finite, got {getattr(self, name)}")
        if not 0 < self.T <= MAX_STEP_TIME:
            raise GaitError(f"step time T must be in (0, {MAX_STEP_TIME:g}] s (a walking step), got {self.T}")
        if not 0.0 <= self.margin <= 1.0:
            raise GaitError(f"validity margin must be in [0, 1] (a fraction of T), got {self.margin}")

    def vector(self) -> np.ndarray:
        """Design vector ``(alpha.ravel(), q0, dq0)``."""
        return np.r_[self.alpha.ravel(), self.q0, self.dq0]

    @classmethod
    def from_vector(cls, z, degree: int, T: float, margin: float = DEFAULT_MARGIN) -> "GaitParameters":
        n = NU * (degree + 1)
        return cls(np.asarray(z[:n]).reshape(NU, degree + 1).copy(), float(T), float(z[n]), float(z[n + 1]), margin)

    def digest(self) -> str:
        """SHA-256 of the defining numbers (identifies the gait in result files)."""
        payload = json.dumps(
            {"alpha": np.round(self.alpha, 15).tolist(), "T": self.T, "q0": self.q0, "dq0": self.dq0},
            sort_keys=True,
        )
        return hashlib.sha256(payload.encode()).hexdigest()


class Gait:
    """Desired gait q_d(rho): Bezier actuated joints + exact zero-dynamics q[0].

    Args:
        robot: the biped whose equations of motion the gait satisfies.
        params: :class:`GaitParameters`.
        info: free-form metadata (how the gait was made), stored in the gait file.
    """

    def __init__(self, robot: Biped, params: GaitParameters, info: dict | None = None, extension: str = "polynomial",
                 _base: "Gait | None" = None):
        params.validate()
        if extension not in EXTENSIONS:
            raise GaitError(f"extension must be one of {EXTENSIONS}, got {extension!r}")
        self.robot = robot
        self.params = params
        self.info = dict(info or {})
        self.extension = extension
        self.T = params.T
        self.degree = params.alpha.shape[1] - 1
        self.rho_max = (1.0 + params.margin) * params.T
        self._act = _monomial_derivatives(params.alpha, params.T, max(3, self.degree))
        self._stop = hold_stop(self.T, params.margin)  # the smooth stop ends on a node
        self._hold = None
        self._hold = self._hold_coefficients() if extension == "hold" else None
        self._knots, node_derivs = self._integrate_unactuated(_base)
        self._h = self._knots[1] - self._knots[0]
        self._q0c = _septic_hermite(node_derivs, self._h)
        self._table = self._local_table()
        self._powers = np.arange(float(self._table.shape[2]))
        # the same table with (derivative, coordinate) flattened: one matmul evaluates a batch
        self._table_flat = np.ascontiguousarray(self._table.transpose(0, 2, 1, 3).reshape(self._table.shape[0], -1, 4 * NQ))

    # ------------------------------------------------------------------ construction helpers
    def _local_table(self) -> np.ndarray:
        """Scalar fast path: on each Hermite interval i, the power-series coefficients in the local
        variable ``t = (rho - rho_i) / h`` of ``d^k q_d / d rho^k`` (k = 0..3, all five coordinates),
        shape ``(intervals, 4, n_coef, 5)``: one matrix product evaluates the reference."""
        n, h = self._knots.size - 1, self._h
        ncoef = max(8, self.degree + 1)
        table = np.zeros((n, 4, ncoef, NQ))
        for k in range(4):  # q0: the Hermite pieces, already in t (times h^k)
            table[:, k, : 8 - k, 0] = self._q0c[k] / h**k
        # the actuated polynomials re-expanded about each knot: b_j = h^j p^(j)(rho_i) / j!
        # (the extension beyond T is a polynomial of degree <= 4 between knots, T and the stop)
        derivs = self.actuated(self._knots[:-1], self.degree, right=True)  # degree + 1 arrays (n, 4)
        fact = np.cumprod(np.r_[1.0, np.arange(1.0, self.degree + 1)])
        b = np.stack([derivs[j] * h**j / fact[j] for j in range(self.degree + 1)], axis=1)  # (n, M+1, 4)
        for k in range(4):
            for j in range(self.degree + 1 - k):  # d^k/drho^k of sum_j b_j t^j
                table[:, k, j, 1:] = b[:, j + k] * np.prod(np.arange(j + 1, j + k + 1)) / h**k
        return table

    def reference_tables(self, rho: np.ndarray) -> np.ndarray:
        """:meth:`reference_table` at several phases, ``(N, 4, 5)`` (no checks)."""
        rho = np.asarray(rho, dtype=float)
        s = rho / self._h
        i = np.minimum(s.astype(int), self._table.shape[0] - 1)
        pw = (s - i)[:, None, None] ** self._powers  # (N, 1, n_coef)
        return (pw @ self._table_flat[i]).reshape(rho.size, 4, NQ)

    def reference_table(self, rho: float) -> np.ndarray:
        """``(4, 5)``: q_d, dq_d, ddq_d, dddq_d at the phase rho [s], no checks (the hot path;
        rho must be in the gait's domain)."""
        i = min(int(rho / self._h), self._table.shape[0] - 1)
        return ((rho / self._h - i) ** self._powers @ self._table_flat[i]).reshape(4, NQ)

    def combined_table(self, W: np.ndarray) -> tuple[float, np.ndarray, np.ndarray]:
        """The reference's ``(q_d, dq_d, ddq_d)`` ``(15,)`` times ``W`` ``(15, k)`` as the piecewise
        polynomial :meth:`reference_table` evaluates: ``(h, powers (n_coef,), table (intervals,
        n_coef, k))``; at a phase rho with ``i = min(int(rho / h), intervals - 1)``,
        ``((rho / h - i) ** powers) @ table[i]`` is ``reference_table(rho)[:3].ravel() @ W``
        (a linear output's reference part in one product, :class:`biped_oc.controller._LinearLaw`)."""
        W = np.asarray(W, dtype=float)
        return self._h, self._powers, self._table_flat[:, :, : 3 * NQ] @ W

    def actuated(self, rho, order: int = 3, right: bool = False) -> list[np.ndarray]:
        """Actuated joints q[1:] and their rho-derivatives, each ``(4,)`` or ``(N, 4)``: the Bezier
        polynomials on [0, T], then the extension (:data:`EXTENSIONS`). Where a derivative jumps
        (the jerk at T and at the end of the smooth stop) the left limit is returned, or the
        right one with ``right=True``."""
        r = np.asarray(rho, dtype=float)
        r1 = np.atleast_1d(r)
        powers = r1[:, None] ** np.arange(self.degree + 1)
        out = [powers[:, : c.shape[0]] @ c if c.shape[0] else np.zeros((powers.shape[0], NU))
               for c in _monomial_derivatives_upto(self._act, order)]
        if self._hold is not None:
            eps = 1e-9 * self.T  # nodes meant to sit on T and on the stop
            late = (r1 >= self.T - eps) if right else (r1 > self.T + eps)
            if np.any(late):
                tau = np.clip(r1[late] - self.T, 0.0, self._stop)
                at_rest = (r1[late] - self.T >= self._stop - eps) if right else (r1[late] - self.T > self._stop + eps)
                for k in range(order + 1):
                    D = _monomial_derivatives_upto([self._hold] + _derivative_coefficients(self._hold, order), order)[k]
                    val = (tau[:, None] ** np.arange(D.shape[0])) @ D if D.shape[0] else np.zeros((tau.size, NU))
                    if k > 0:
                        val[at_rest] = 0.0  # at rest after the stop
                    out[k][late] = val
        return out if r.ndim else [o[0] for o in out]

    def _hold_coefficients(self) -> np.ndarray:
        """``(5, 4)``: power series in tau = rho - T of the smooth stop of each actuated joint."""
        q, v, a = (x[0] for x in self.actuated(np.array([self.T]), 2))
        return hold_polynomial(q, v, a, self._stop)

    def with_extension(self, extension: str) -> "Gait":
        """The same gait with another reference beyond T (:data:`EXTENSIONS`); the phases up to T
        are shared (not integrated again), the variants are cached."""
        if extension == self.extension:
            return self
        self._refuse_combination("another extension (build the combination from the variants)")
        cache = self.__dict__.setdefault("_variants", {})
        if extension not in cache:
            cache[extension] = Gait(self.robot, self.params, self.info, extension, _base=self)
        return cache[extension]

    _COMBINED = ("_act", "_q0c", "_hold", "_node_states", "_table", "_table_flat")
    """The arrays that define the reference (all linear in the gait's curves)."""

    @classmethod
    def combination(cls, terms, label: str) -> "Gait":
        """The reference ``sum_i w_i q_d_i(rho)`` of gaits of one robot, step time, margin, degree
        and extension (``terms``: pairs ``(gait, w_i)``, weights summing to 1): a reference for the
        controller, not an orbit of any one robot: what needs the equations of motion or a
        designed gait (with the first gait's robot: the exact evaluation, torques, residuals, the
        impact, the step length, another extension, a digest, a record, pickling) refuses it.

        Raises:
            GaitError: weights that do not sum to 1, or gaits that do not share T, margin,
                degree and extension."""
        terms = [(g, float(w)) for g, w in terms]
        if not terms or not all(math.isfinite(w) for _, w in terms) or not abs(sum(w for _, w in terms) - 1.0) <= 1e-12:
            raise GaitError(f"the weights of a combination of gaits must sum to 1, got {[w for _, w in terms]}")
        first = terms[0][0]
        shape = (first.T, first.params.margin, first.degree, first.extension, first.robot.digest())
        for g, _ in terms:
            if (g.T, g.params.margin, g.degree, g.extension, g.robot.digest()) != shape:
                raise GaitError(f"gaits of T, margin, degree, extension {(g.T, g.params.margin, g.degree, g.extension)} "
                                f"and {shape[:4]}, or of two robots ({g.robot.name}, {first.robot.name}), cannot be combined")
        out = cls.__new__(cls)
        out.__dict__.update({k: v for k, v in first.__dict__.items() if k != "_variants"})
        for name in cls._COMBINED:
            parts = [getattr(g, name) for g, _ in terms]
            if parts[0] is None:
                continue
            if isinstance(parts[0], (list, tuple)):
                combined = [sum(w * p[i] for (_, w), p in zip(terms, parts)) for i in range(len(parts[0]))]
            else:
                combined = np.ascontiguousarray(sum(w * p for (_, w), p in zip(terms, parts)))
            out.__dict__[name] = combined
        out.info = {"combination": label}
        out._combination = label
        return out

    def _refuse_combination(self, what: str):
        label = self.__dict__.get("_combination")
        if label is not None:
            raise GaitError(f"{what} needs a designed gait, not a combination of gaits ({label})")

    def _unactuated(self, r: np.ndarray, k: int) -> np.ndarray:
        """k-th derivative of q0 at phases r (1-D array) from the piecewise septic Hermite."""
        i = np.clip((r / self._h).astype(int), 0, self._knots.size - 2)
        t = (r - self._knots[i]) / self._h
        c = self._q0c[k][i]  # (n, 8 - k), lowest power first
        out = c[:, -1]
        for j in range(c.shape[1] - 2, -1, -1):
            out = out * t + c[:, j]
        return out / self._h**k

    def _rhs(self, rho, y):
        return zero_dynamics(self.robot, y, *self.actuated(rho, 2))

    def _integrate_unactuated(self, base: "Gait | None" = None):
        """Integrate the zero dynamics; return the nodes and (q0, dq0, ddq0, dddq0) there, ``(N, 4)``.

        ``base``: a variant of this gait with another extension; its nodes up to T are reused."""
        # node-to-node integration so that the node values are as accurate as the
        # integrator's steps (dense output would put ~1e-10 inconsistencies between
        # q0 and dq0, which the Hermite derivatives amplify by 1/h^k)
        nodes = np.linspace(0.0, self.rho_max, int(NODES_PER_STEP * (1 + self.params.margin)) + 1)
        y = np.empty((2, nodes.size))
        y[:, 0] = (self.params.q0, self.params.dq0)
        start = 0
        if base is not None:
            start = int(np.searchsorted(nodes, self.T - 1e-12 * self.T))  # the node at T
            y[:, : start + 1] = base._node_states[:, : start + 1]
        def escape(r, yy):  # stop at once when the robot falls over (a diverging gait)
            return Q0_BOUND - max(abs(yy[0]), abs(yy[1]))

        escape.terminal = True
        for i in range(start, nodes.size - 1):
            sol = solve_ivp(self._rhs, (nodes[i], nodes[i + 1]), y[:, i], method="DOP853", rtol=1e-13, atol=1e-14,
                            events=escape)
            if sol.status == 1:
                raise GaitError(f"the zero dynamics diverge: |q0| or |dq0/dt| exceeds {Q0_BOUND:g} at rho = "
                                f"{sol.t_events[0][0]:.4g} s (these gait parameters make the robot fall)")
            if sol.status != 0 or not np.all(np.isfinite(sol.y[:, -1])):
                raise GaitError(f"integration of the zero dynamics failed at rho = {nodes[i]:.4g} s: {sol.message}")
            if np.max(np.abs(sol.y[:, -1])) > Q0_BOUND:
                raise GaitError(f"the zero dynamics diverge: |q0| or |dq0/dt| exceeds {Q0_BOUND:g} at rho = "
                                f"{nodes[i + 1]:.4g} s (these gait parameters make the robot fall)")
            y[:, i + 1] = sol.y[:, -1]
        self._node_states = y
        # node derivatives as seen from the interval on the left and on the right (they differ
        # only where the actuated jerk jumps: at T and at the end of a smooth stop)
        sides = []
        for k, right in enumerate((False, True)):
            qa, dqa, ddqa, dddqa = self.actuated(nodes, 3, right=right)
            derivs = np.empty((nodes.size, 4))
            if start:  # before T both variants have the same curves: the base's derivatives, as computed there
                derivs[:start] = base._node_sides[k][:start]
            for i in range(start, nodes.size):
                q = np.r_[y[0, i], qa[i]]
                v = np.r_[y[1, i], dqa[i]]
                a0 = self.robot.unactuated_acceleration(q, v, ddqa[i])
                j0 = self.robot.unactuated_jerk(q, v, np.r_[a0, ddqa[i]], dddqa[i])
                derivs[i] = (y[0, i], y[1, i], a0, j0)
            sides.append(derivs)
        self._node_sides = tuple(sides)
        return nodes, self._node_sides

    # ------------------------------------------------------------------ evaluation
    def check_phase(self, rho) -> float:
        """``rho`` as a float inside the gait's domain, or :class:`GaitError`."""
        if isinstance(rho, (bool, np.bool_)):
            raise GaitError(f"phase rho must be a number [s], got {rho!r}")
        try:
            r = float(rho)
        except (TypeError, ValueError) as exc:
            raise GaitError(f"phase rho must be a number [s], got {rho!r}") from exc
        return float(self._check_phase(r))

    def _check_phase(self, rho) -> np.ndarray:
        try:
            r = np.asarray(rho, dtype=float)
        except (TypeError, ValueError) as exc:
            raise GaitError(f"phase rho must be a number or an array of numbers [s], got {rho!r}") from exc
        if r.ndim == 0 and 0.0 <= r <= self.rho_max:
            return r
        if not np.all(np.isfinite(r)):
            raise GaitError(f"phase rho must be finite, got {rho}")
        tol = 1e-12 * self.T
        if np.any(r < -tol) or np.any(r > self.rho_max + tol):
            raise GaitError(
                f"phase rho = {rho} is outside the gait's domain [0, {self.rho_max:.6g}] s "
                f"(T = {self.T:.6g} s plus a {self.params.margin:.0%} margin)"
            )
        return np.clip(r, 0.0, self.rho_max)

    def evaluate(self, rho, order: int = 2) -> tuple[np.ndarray, ...]:
        """Desired q_d, dq_d, ddq_d (and dddq_d if ``order = 3``) at the phase(s) rho [s].

        Returns:
            ``order + 1`` arrays of shape ``(5,)`` for a scalar rho, ``(N, 5)`` for an array,
            in [rad], [rad/s], [rad/s^2], [rad/s^3].
        """
        if order not in (0, 1, 2, 3):
            raise GaitError(f"order must be 0, 1, 2 or 3 (the q0 interpolant is septic Hermite), got {order!r}")
        r = self._check_phase(rho)
        if r.ndim == 0:
            return self._evaluate_scalar(float(r), order)
        r1 = np.atleast_1d(r)
        act = self.actuated(r1, order)
        out = tuple(np.column_stack([self._unactuated(r1, k), act[k]]) for k in range(order + 1))
        return out if np.ndim(r) else tuple(o[0] for o in out)

    def evaluate_exact(self, rho) -> tuple[np.ndarray, ...]:
        """Like ``evaluate(rho, order=3)`` for an array of phases, with ddq_d[0] and dddq_d[0]
        taken from the equations of motion (RNEA) instead of the interpolant.

        Returns four ``(N, 5)`` arrays. Used on the stability analysis' orbit grid.
        """
        self._refuse_combination("the exact evaluation (the equations of motion)")
        q, v, a, j = (x.copy() for x in self.evaluate(np.atleast_1d(rho), order=3))
        for i in range(q.shape[0]):
            a[i, 0] = self.robot.unactuated_acceleration(q[i], v[i], a[i, 1:])
            j[i, 0] = self.robot.unactuated_jerk(q[i], v[i], a[i], j[i, 1:])
        return q, v, a, j

    def _evaluate_scalar(self, r: float, order: int):
        return tuple(self.reference_table(r)[: order + 1])

    def state(self, rho) -> np.ndarray:
        """Desired state x_d = (q_d, dq_d), shape ``(10,)``."""
        q, v, _ = self.evaluate(rho)
        return np.r_[q, v]

    def torque(self, rho) -> np.ndarray:
        """Feed-forward torque u_d(rho) = (M qdd_d + h)[1:], shape ``(4,)`` or ``(N, 4)`` [N m]."""
        self._refuse_combination("the feed-forward torque (the equations of motion)")
        q, v, a = self.evaluate(rho)
        if q.ndim == 1:
            return self.robot.inverse_dynamics(q, v, a)[1:]
        return np.array([self.robot.inverse_dynamics(qi, vi, ai)[1:] for qi, vi, ai in zip(q, v, a)])

    def sample(self, n: int = 400, rho_end: float | None = None) -> "GaitSamples":
        """The gait and what it implies at ``n + 1`` phases on ``[0, rho_end]`` (default ``[0, T]``)."""
        self._refuse_combination("sampling the torques and forces")
        robot = self.robot
        rho = np.linspace(0.0, self.T if rho_end is None else rho_end, int(n) + 1)
        q, v, a = self.evaluate(rho)
        tau = np.array([robot.inverse_dynamics(*x) for x in zip(q, v, a)])
        F = np.array([robot.ground_reaction(*x) for x in zip(q, v, a)])
        foot = np.array([robot.swing_foot_ground(qi, vi) for qi, vi in zip(q, v)])
        return GaitSamples(rho, q, v, a, tau[:, 1:], F, foot)

    # ------------------------------------------------------------------ self-checks
    def periodicity_residual(self) -> np.ndarray:
        """impact(x_d(T)) - x_d(0), shape ``(10,)``: zero for a periodic gait."""
        self._refuse_combination("the periodicity residual")
        qT, vT, _ = self.evaluate(self.T)
        q0, v0, _ = self.evaluate(0.0)
        res = self.robot.impact(qT, vT)
        return np.r_[res.q - q0, res.v - v0]

    def dynamics_residual(self, rho) -> np.ndarray:
        """Relative residual of the unactuated row of eq. (1) at phases rho, shape ``(N,)``.

        ``|M[0,:] qdd_d + h[0]| / (|M[0,:]| |qdd_d| + |h[0]|)``, computed with RNEA.
        """
        self._refuse_combination("the dynamics residual")
        q, v, a = self.evaluate(np.atleast_1d(rho))
        out = []
        for qi, vi, ai in zip(q, v, a):
            tau0 = self.robot.inverse_dynamics(qi, vi, ai)[0]
            h0 = self.robot.bias(qi, vi)[0]
            M0 = self.robot.mass_matrix(qi)[0]
            out.append(abs(tau0) / (np.abs(M0) @ np.abs(ai) + abs(h0)))
        return np.array(out)

    def impact(self):
        """The impact at the end of the nominal step (an :class:`~biped_oc.model.ImpactResult`)."""
        self._refuse_combination("the impact")
        qT, vT, _ = self.evaluate(self.T)
        return self.robot.impact(qT, vT)

    def step_length(self) -> float:
        """Distance along the ground from stance foot to swing foot at T [m]."""
        self._refuse_combination("the step length")
        qT, vT, _ = self.evaluate(self.T)
        return float(self.robot.swing_foot_ground(qT, vT)[0])

    def speed(self) -> float:
        """Average walking speed along the ground [m/s]."""
        return self.step_length() / self.T

    def digest(self) -> str:
        """Hash of the gait's defining numbers."""
        self._refuse_combination("a digest")
        return self.params.digest()

    # ------------------------------------------------------------------ files
    def to_dict(self) -> dict:
        self._refuse_combination("a gait record")
        p = self.params
        r = self.robot
        return {
            "format": FORMAT,
            "alpha": p.alpha.tolist(),
            "T": p.T,
            "q0": p.q0,
            "dq0": p.dq0,
            "margin": p.margin,
            "digest": p.digest(),
            "robot": {**r.identity(), "path": str(r.urdf), "slope": r.slope, "force": r.force, "mu": r.mu,
                      "armature": r.armature.tolist()},
            "info": self.info,
        }

    def save(self, path) -> Path:
        """Write the gait as JSON (atomically)."""
        self._refuse_combination("saving")
        from .io import write_json_atomic

        return write_json_atomic(path, self.to_dict())

    def __reduce__(self):
        self._refuse_combination("pickling")
        # process pools and dask pickle gaits with every task: a worker rebuilds each gait
        # once (its zero dynamics take ~1 s to integrate) and then takes it from a cache
        return (_cached_gait, (self.robot, _parameters_dict(self.params), self.info, self.extension))

    @classmethod
    def from_dict(cls, d: dict, robot: Biped | None = None, *, source: str = "gait record",
                  allow_mismatch: bool = False, allow_nonperiodic: bool = False) -> "Gait":
        """Build a gait from :meth:`to_dict`'s record (see :meth:`load`)."""
        if not isinstance(d, dict):
            raise FileFormatError(f"{source} must be a JSON object, got a {type(d).__name__}")
        fmt = d.get("format")
        if fmt not in (FORMAT, "biped_oc.gait/1"):
            raise FileFormatError(f"{source} is not a biped_oc gait file (format {fmt!r}, expected {FORMAT!r})")
        try:
            params = GaitParameters(np.array(d["alpha"], dtype=float), float(d["T"]), float(d["q0"]), float(d["dq0"]),
                                    float(d.get("margin", DEFAULT_MARGIN)))
        except (KeyError, TypeError, ValueError) as exc:
            raise FileFormatError(f"{source} is incomplete or malformed ({type(exc).__name__}: {exc})") from exc
        params.validate()
        if "digest" in d and d["digest"] != params.digest():
            raise FileFormatError(f"{source}: the stored digest does not match the gait's numbers (edited by hand?)")
        recorded = d.get("robot") if isinstance(d.get("robot"), dict) else {}
        robot = _robot_of(recorded, robot, source, allow_mismatch)
        gait = cls(robot, params, d.get("info"))
        res = float(np.max(np.abs(gait.periodicity_residual())))
        if res > PERIODICITY_TOL:
            msg = (f"{source} is not a periodic orbit of {robot.name}: periodicity residual {res:.3g} > {PERIODICITY_TOL:g} "
                   "(every stability number computed on it would be meaningless)")
            if not allow_nonperiodic:
                raise GaitError(msg + "; pass allow_nonperiodic=True to load it anyway")
            warnings.warn(msg, stacklevel=3)
        return gait

    @classmethod
    def load(cls, path, robot: Biped | None = None, *, allow_mismatch: bool = False,
             allow_nonperiodic: bool = False) -> "Gait":
        """Load a gait file written by :meth:`save`.

        Args:
            path: the JSON file.
            robot: the robot to use. It must be the one the gait was designed for (same
                :meth:`~biped_oc.model.Biped.digest`); default: the recorded robot, rebuilt
                from its shipped name or its recorded URDF path, in the recorded environment.
            allow_mismatch: load a gait recorded for another robot (a warning instead of
                :class:`~biped_oc.exceptions.IdentityError`).
            allow_nonperiodic: load a gait whose orbit is not periodic (a warning instead of
                :class:`~biped_oc.exceptions.GaitError`).

        Raises:
            FileFormatError: not a readable gait file; GaitError: numbers that are not a
            gait or not periodic; IdentityError: the gait belongs to another robot.
        """
        from .io import read_json

        d = read_json(path, "gait file")
        return cls.from_dict(d, robot, source=f"gait file {path}", allow_mismatch=allow_mismatch,
                             allow_nonperiodic=allow_nonperiodic)

    @classmethod
    def default(cls, robot: Biped | None = None) -> "Gait":
        """The gait shipped for ``robot`` (default: the paper's robot).

        Raises:
            GaitError: no gait is shipped for this robot description (its digest).
        """
        from .robots import load_robot

        robot = load_robot() if robot is None else robot
        path = shipped_gait_path(robot)
        if path is None:
            raise GaitError(f"no gait is shipped for robot {robot.name!r} ({robot.urdf.name}, digest "
                            f"{robot.digest()[:12]}): design one with `biped-oc gait --robot {robot.urdf}`")
        return cls.load(path, robot)


@dataclass(frozen=True)
class GaitSamples:
    """A gait sampled on ``[0, T]`` (:meth:`Gait.sample`): what checks and figures use.

    Attributes:
        rho: phases ``(N,)`` [s].
        q, v, a: desired angles, rates, accelerations ``(N, 5)`` [rad], [rad/s], [rad/s^2].
        u: feed-forward torques ``(N, 4)`` [N m].
        F: ground reaction on the stance foot (tangential, normal) ``(N, 2)`` [N].
        foot: swing foot in ground axes (tangential position, height, tangential velocity,
            normal velocity) ``(N, 4)`` [m], [m/s].
    """

    rho: np.ndarray
    q: np.ndarray
    v: np.ndarray
    a: np.ndarray
    u: np.ndarray
    F: np.ndarray
    foot: np.ndarray


def _parameters_dict(p: GaitParameters) -> dict:
    return {"alpha": p.alpha.tolist(), "T": p.T, "q0": p.q0, "dq0": p.dq0, "margin": p.margin}


#: Gaits rebuilt in this process, by (robot, environment, gait digest): see Gait.__reduce__.
_GAIT_CACHE: OrderedDict = OrderedDict()
_GAIT_CACHE_SIZE = 8


def _cached_gait(robot: Biped, params: dict, info: dict, extension: str = "polynomial") -> "Gait":
    p = GaitParameters(np.array(params["alpha"], dtype=float), params["T"], params["q0"], params["dq0"], params["margin"])
    key = (robot.digest(), robot.slope, robot.force, robot.mu, p.digest(), p.margin, threading.get_ident())
    if key not in _GAIT_CACHE:
        _GAIT_CACHE[key] = Gait(robot, p, info)
        while len(_GAIT_CACHE) > _GAIT_CACHE_SIZE:
            _GAIT_CACHE.popitem(last=False)
    _GAIT_CACHE.move_to_end(key)
    return _GAIT_CACHE[key].with_extension(extension)


def _robot_of(recorded: dict, robot: Biped | None, source: str, allow_mismatch: bool) -> Biped:
    """The robot of a gait record: the given one (checked against the record) or the recorded one."""
    from .robots import SHIPPED, load_robot

    digest = recorded.get("digest")
    env = {k: recorded[k] for k in ("slope", "force", "mu") if k in recorded}
    if robot is None:
        name = recorded.get("name") or ("paper" if recorded.get("urdf") == SHIPPED["paper"][0] else None)
        if name in SHIPPED:
            robot = load_robot(name, **env)
        elif recorded.get("path") and Path(recorded["path"]).is_file():
            robot = Biped.from_urdf(recorded["path"], armature=np.array(recorded.get("armature", 0.0)), **env)
        else:
            raise GaitError(f"{source} was made for robot {recorded.get('name')!r} ({recorded.get('urdf')}), which is "
                            "not shipped and whose URDF is not found: pass the robot (API: robot=Biped.from_urdf(...); "
                            "command line: --robot FILE.urdf)")
    if digest is None:
        warnings.warn(f"{source} records no robot digest (an old format): its robot is not checked", stacklevel=4)
    elif digest != robot.digest():
        msg = (f"{source} was designed for robot {recorded.get('name')!r} ({recorded.get('urdf')}, digest {digest[:12]}), "
               f"not for {robot.name!r} ({robot.urdf.name}, digest {robot.digest()[:12]})")
        if not allow_mismatch:
            raise IdentityError(msg + ": use the gait made for this robot, or pass allow_mismatch=True",
                                expected=robot.digest(), found=digest)
        warnings.warn(msg, stacklevel=4)
    return robot


def gaits_dir() -> Path:
    """Folder of the shipped gait files (one per shipped robot)."""
    return Path(str(resources.files("biped_oc") / "data" / "gaits"))


def shipped_gait_path(robot: Biped) -> Path | None:
    """The shipped gait file recorded for ``robot``'s description (by digest), or None."""
    for path in sorted(gaits_dir().glob("*.json")):
        d = json.loads(path.read_text())
        if d.get("robot", {}).get("digest") == robot.digest():
            return path
    return None


def default_gait_path() -> Path:
    """The shipped gait of the paper's robot."""
    return gaits_dir() / "paper.json"
