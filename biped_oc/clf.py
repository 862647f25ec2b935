"""The rapidly exponentially stabilizing CLF-QP on this library's outputs.

Ames, Galloway, Sreenath and Grizzle (IEEE TAC 2014) ask of a control Lyapunov function of the
outputs only that it decrease fast enough, and spend the remaining freedom on small torques;
Galloway, Sreenath, Ames and Grizzle (IEEE Access 2015) add the torque bound. Here, on the same
outputs, gait, post-impact correction and limits as :class:`~biped_oc.controller.ConstrainedController`:

* **Output coordinates.** ``e = y - w`` (``w`` the post-impact correction's blend, zero after it
  and without one), ``eta = (e, de/dt)`` in Case 1 (relative degree 2), ``eta = e`` in Case 2.
  The design's gains impose ``e^(r) = -K eta`` (``K = (K_p, K_d)`` or ``K_p``), written
  per output in the rapid form ``eps``: Case 1 ``K_p = 1 / eps^2``, ``K_d = k_d / eps``;
  Case 2 ``K_p = 1 / eps``. With ``A0`` the normalized closed loop (``[[0, 1], [-1, -k_d]]`` or
  ``-1``) and ``A0' P0 + P0 A0 = -I`` (the Lyapunov equation), ``V = eta_e' P0 eta_e`` with
  ``eta_e = (e / eps, de/dt)`` (Case 2 ``eta_e = e``), summed over the four outputs. Under
  the IO law ``dV/dt = -(1/eps) |eta_e|^2 <= -(c_max / eps) V`` with ``c_max = 1 /
  lambda_max(P0)`` (:func:`c_max`).
* **The QP** in ``x = (u, delta)``::

      minimize   |D u + b|^2 + p delta^2         (nominal "io": Phi, the IO law's residual)
                 |D u + b - K eta|^2 + p delta^2  (nominal "zero": e^(r), the outputs' highest derivative)
      subject to dV/dt(u) <= -(c / eps) V + delta,  delta >= 0,
                 |u_i| <= torque,  F_n(u) >= F_min,  |F_t(u)| <= mu F_n(u)

  with ``dV/dt = 2 eta' P (A eta + G Phi)`` affine in ``u`` (``Phi = D u + b``, the residual of
  the imposed dynamics, :class:`~biped_oc.controller.ConstrainedController`), ``eps`` the
  slowest output's; the contact rows relax as the constrained controller's do.
* **Its limits, exact.** Nominal ``"io"`` with ``c <= c_max``: wherever the IO law's torque is
  within the limits, it satisfies the decay with ``delta = 0`` and is the QP's minimizer
  (``Phi = 0``), so the CLF-QP *is* the IO law there (status ``"io"``). With ``c > c_max`` the
  relaxed QP moves ``Phi`` by ``O(|eta|^3)`` near the orbit: its Jacobian there, and so its
  monodromy, is still the IO law's. Nominal ``"zero"`` without active limits: the
  relaxed pointwise min-norm law ``mu = -max(0, a) g / (|g|^2 + 1/p)`` (Freeman and Kokotovic),
  :func:`min_norm` (``a`` the decay's violation at ``mu = 0``, ``g`` its gradient in
  ``mu = e^(r)``): homogeneous of degree 1 in ``eta`` far from the orbit (``|g|^2 >> 1/p``) and
  not differentiable where ``a`` changes sign there; near the orbit ``O(|eta|^3)``, so its
  Jacobian on the orbit is the feedforward's (``e^(r) = 0``). With the post-impact correction
  the model's outputs stay on their blend (``eta = 0``) and the step map is the IO law's; without
  it the monodromy does not describe the law (:attr:`CLFController.monodromy_caveat`) and its
  step map is measured by finite differences of the simulation
  (:func:`biped_oc.stability.step_map_jacobian_fd`).

Time phase only, no speed regulator (the outputs are then ``y`` of the gait at ``rho``).
"""

from __future__ import annotations

import numpy as np
from scipy.linalg import solve_continuous_lyapunov

from .controller import ConstrainedController
from .design import CLFParameters, ControlLimits
from .exceptions import StateError
from .model import B, NQ, NU

_INF = np.inf


def rapid_form(case: int, Kp, Kd=None):
    """The imposed output dynamics in the rapid form, per output (see the module docstring):
    ``eps`` ``(4,)``, ``P0`` ``(4, r, r)`` (``A0' P0 + P0 A0 = -I``), and in ``eta`` itself the
    closed loop ``A`` and ``P = S P0 S`` ``(4, r, r)`` (``S = diag(1/eps, 1)``, Case 2 ``S = 1``)."""
    Kp = np.asarray(Kp, float) * np.ones(NU)
    if case == 1:
        eps = 1.0 / np.sqrt(Kp)
        Kd = np.asarray(Kd, float) * np.ones(NU)
        A0 = np.zeros((NU, 2, 2))
        A0[:, 0, 1], A0[:, 1, 0], A0[:, 1, 1] = 1.0, -1.0, -Kd * eps
        A = np.zeros((NU, 2, 2))
        A[:, 0, 1], A[:, 1, 0], A[:, 1, 1] = 1.0, -Kp, -Kd
        S = np.column_stack([1.0 / eps, np.ones(NU)])
    else:
        eps = 1.0 / Kp
        A0, A, S = -np.ones((NU, 1, 1)), -Kp[:, None, None], np.ones((NU, 1))
    r = A0.shape[1]
    P0 = np.array([solve_continuous_lyapunov(a.T, -np.eye(r)) for a in A0])
    return eps, P0, A, P0 * S[:, :, None] * S[:, None, :]


def c_max(case: int, Kp, Kd=None) -> float:
    """The largest ``c`` the IO law itself satisfies: ``min_i (eps_max / eps_i) / lambda_max(P0_i)``
    (``eps_max`` the slowest output's, which sets the asked rate ``c / eps_max``)."""
    eps, P0, _, _ = rapid_form(case, Kp, Kd)
    return _c_max(eps, P0)


def _c_max(eps: np.ndarray, P0: np.ndarray) -> float:
    return float(np.min(eps.max() / eps / np.linalg.eigvalsh(P0)[:, -1]))


def min_norm(a: float, g: np.ndarray, weight: float) -> np.ndarray:
    """The relaxed pointwise min-norm law: ``argmin |mu|^2 + p delta^2`` s.t. ``a + g' mu <= delta``
    (``delta >= 0``): ``0`` if ``a <= 0``, else ``-a g / (|g|^2 + 1/p)``."""
    if a <= 0.0:
        return np.zeros_like(g)
    return -a * g / (g @ g + 1.0 / weight)


class CLFController(ConstrainedController, family="clf"):
    """The RES-CLF-QP (see the module docstring) with the design's outputs, gains, correction and
    :class:`~biped_oc.design.ControlLimits`.

    Args:
        clf: :class:`~biped_oc.design.CLFParameters` (``c``, ``weight``, ``nominal``).

    The other arguments are those of :class:`~biped_oc.controller.ConstrainedController`
    (``phase="time"`` and no regulator only).
    """

    QP_STATUS = "clf"

    @classmethod
    def _design_options(cls, design) -> dict:
        return {"limits": design.limits, "clf": design.clf}

    def __init__(self, robot, gait, outputs, Kp=None, Kd=None, *, correction: float = 0.0, phase: str = "time",
                 regulator: float = 0.0, limits: ControlLimits | None = None, clf: CLFParameters | None = None):
        if phase != "time" or regulator:
            raise StateError("the CLF-QP is built on the time phase's outputs without a speed regulator; got "
                             f"phase={phase!r}, regulator={regulator!r}")
        kw = {} if Kp is None else {"Kp": Kp}
        super().__init__(robot, gait, outputs, Kd=Kd, correction=correction, phase=phase, regulator=regulator,
                         limits=limits, **kw)
        self.clf = clf or CLFParameters()
        case = 1 if self.relative_degree == 2 else 2
        Kd = self.Kd if case == 1 else None
        self.eps, P0, self._A, self._P = rapid_form(case, self.Kp, Kd)
        self.c_max = _c_max(self.eps, P0)
        self.rate = self.clf.c / self.eps.max()  # the asked decay of V [1/s]

    def __repr__(self) -> str:
        k = self.clf
        return super().__repr__()[:-1] + f", CLF c {k.c:g} (max {self.c_max:.3g}), weight {k.weight:g}, nominal {k.nominal})"

    @property
    def monodromy_caveat(self) -> str | None:
        """Why the monodromy of the IO law does not describe this law, or None. Near the orbit
        (``|g|^2 << 1/weight``, no limit active) the relaxed QP moves its nominal by
        ``O(|eta|^3)``: its Jacobian there is its nominal's. Nominal ``"io"``: the IO law's, whatever
        ``c`` (the monodromy is exact). Nominal ``"zero"``: ``e^(r) = 0``, no output feedback at
        first order; with the post-impact correction the outputs start each step on their blend
        (``eta = 0`` on the model) and the step map is still the IO law's, without it it is not
        (tests/test_clf.py, against the finite-difference step map)."""
        if self.clf.nominal == "zero" and self.correction == 0.0:
            return ("nominal 'zero' without the post-impact correction: near the orbit the law is the "
                    "feedforward's (e^(r) = 0, no output feedback at first order), not the IO law")
        return None

    # ------------------------------------------------------------------ the CLF
    def eta(self, rho: float, q, v, c=None) -> np.ndarray:
        """``eta`` ``(4, r)``: per output ``(e, de/dt)`` (Case 1) or ``(e,)`` (Case 2), ``e = y - w``."""
        ref = self._reference(rho)
        ders = self.outputs.derivatives(ref, q, v, np.zeros_like(v))
        r = self.relative_degree
        eta = np.column_stack(ders[:r])
        if self._n_b and c is not None and rho < self.rho_c:
            rows = self._blend_rows(rho)  # (r + 1, r): derivative order x block
            blocks = np.asarray(c[: self._n_b]).reshape(r, NU)
            eta = eta - (rows[:r] @ blocks).T
        return eta

    def lyapunov(self, eta: np.ndarray) -> tuple[float, float, np.ndarray]:
        """``(V, dV/dt at Phi = 0, dV/dPhi (4,))`` at ``eta`` ``(4, r)``."""
        col = eta[:, :, None]
        Pe = (self._P @ col)[:, :, 0]  # P eta, per output
        V = float((Pe * eta).sum())
        Vdot0 = 2.0 * float((Pe * (self._A @ col)[:, :, 0]).sum())
        return V, Vdot0, 2.0 * Pe[:, -1]

    def _gain_term(self, eta: np.ndarray) -> np.ndarray:
        """``K eta`` ``(4,)``: what ``Phi`` adds to ``e^(r)`` (Phi = e^(r) + K eta)."""
        out = self.Kp * eta[:, 0]
        if self.relative_degree == 2:
            out = out + self.Kd * eta[:, 1]
        return out

    # ------------------------------------------------------------------ the law
    def _limit(self, rho, q, v, c, a, u, status, terms):
        """The QP's minimizer: in closed form where no limit binds (nominal ``"io"``: the IO law
        where it satisfies the decay; ``"zero"``: :meth:`_min_norm_law`), else by the QP."""
        if self.clf.nominal == "io":
            if self._feasible(q, v, a, u):
                V, Vdot0, _ = self.lyapunov(self.eta(rho, q, v, c))
                if Vdot0 <= -self.rate * V:
                    return a, u, status
        else:
            terms = self._io_terms(rho, q, v, c) if terms is None else terms
            a_mn, u_mn = self._min_norm_law(rho, q, v, c, terms)
            if self._feasible(q, v, a_mn, u_mn):
                return a_mn, u_mn, self.QP_STATUS
        return self._qp(rho, q, v, c, u, terms)

    def _min_norm_law(self, rho, q, v, c, terms) -> tuple[np.ndarray, np.ndarray]:
        """Nominal ``"zero"`` without its limits: ``e^(r)`` the relaxed min-norm law
        (:func:`min_norm`), i.e. ``Phi = e^(r) + K eta`` imposed: ``(a, u)``. Where its torque and
        reaction are within the limits it is the QP's minimizer (a convex problem whose other
        rows are inactive there), which the QP solver would find to its tolerance."""
        M, h, Y, phi0 = terms[:4]
        V, Vdot0, g, K = self._decay_in_highest(self.eta(rho, q, v, c))
        mu = min_norm(Vdot0 + self.rate * V, g, self.clf.weight)
        sol = self._imposed(M, h, Y, mu + K - phi0)
        return sol[:NQ], sol[NQ:]

    def _decay_in_highest(self, eta: np.ndarray):
        """``(V, dV/dt at e^(r) = 0, dV/de^(r) (4,), K eta (4,))``: the decay in the outputs' highest
        derivative ``e^(r) = Phi - K eta`` (nominal ``"zero"``'s variable) instead of ``Phi``."""
        V, Vdot0, g = self.lyapunov(eta)
        K = self._gain_term(eta)
        return V, Vdot0 + g @ K, g, K

    def _law_batch(self, rho, q, v, c):
        """Nominal ``"zero"`` decides at every state (its law is not the IO law's anywhere): one
        :meth:`_law` per state, on the terms it solved with (nominal ``"io"``: the batched IO law,
        then :meth:`_limit_batch`)."""
        if self.clf.nominal == "io":
            return super()._law_batch(rho, q, v, c)
        return self._law_each(rho, q, v, c)

    def _limit_batch(self, rho, q, v, c, a, u, status):
        for i in range(rho.size):
            a[i], u[i], status[i] = self._limit(float(rho[i]), q[i], v[i], c, a[i], u[i], status[i], None)
        return a, u, status

    def _problem(self, rho, q, v, c, terms, D, b, A, lo, hi):
        """``x = (u, delta)``: the nominal's cost, the decay row after the contact rows."""
        eta = self.eta(rho, q, v, c)
        if self.clf.nominal == "zero":  # D u + b is now e^(r); dV/dt = Vdot0 + g (e^(r) + K eta)
            V, Vdot0, g, K = self._decay_in_highest(eta)
            b = b - K
        else:
            V, Vdot0, g = self.lyapunov(eta)
        n = NU + 1
        H = np.zeros((n, n))
        H[:NU, :NU] = D.T @ D
        H[NU, NU] = self.clf.weight
        f = np.zeros(n)
        f[:NU] = D.T @ b
        box = self.limits.torque
        x_lo = np.r_[np.full(NU, -box), 0.0]
        x_hi = np.r_[np.full(NU, box), _INF]
        rows = np.zeros((A.shape[0] + 1, n))
        rows[:-1, :NU] = A
        rows[-1, :NU] = g @ D  # dV/dt = Vdot0 + g (D u + b) <= -rate V + delta
        rows[-1, NU] = -1.0
        lo = np.r_[lo, -_INF]
        hi = np.r_[hi, -self.rate * V - Vdot0 - g @ b]
        return H, f, x_lo, x_hi, rows, lo, hi

    def decay(self, rho: float, q, v, u, c=None) -> tuple[float, float]:
        """``(V, dV/dt)`` at a state under the torque ``u`` (on the controller's model)."""
        terms = self._io_terms(rho, q, v, c)
        M, h, Y, phi0 = terms[:4]
        acc = np.linalg.solve(M, B @ np.asarray(u, float) - h)
        V, Vdot0, g = self.lyapunov(self.eta(rho, q, v, c))
        return V, Vdot0 + g @ (Y @ acc + phi0)
