"""Example: a user-defined output function plugged into the controller and the analysis.

The output tracks the four ABSOLUTE link angles (from the vertical) of the stance
thigh, the torso, the swing thigh and the swing shin::

    y = L (q - q_d),   L = rows 1..4 of the lower-triangular matrix of ones (4, 5),

since ``q[0]`` is the absolute angle of the stance shin and ``q[1:]`` are relative
angles, the absolute angle of link i is ``q[0] + ... + q[i]``. It depends on positions
only, so its relative degree is 2 and the controller imposes
``d2y/dt2 + K_d dy/dt + K_p y = 0``. (It is the Case 1 output ``Outputs(H_Tp)`` with
``H_Tp = tril(ones(5, 5))``; here it is written by hand through the
:class:`~biped_oc.outputs.OutputFunction` protocol, as any nonlinear output would be.)

The program checks the hand-written Jacobians against finite differences, simulates
a few steps from a small initial error, prints the step records, and evaluates the
stability criterion (A1)-(A3) from the monodromy matrix of eq. (21).

Run: ``python apps/custom_output.py [--steps 3] [--error-scale 0.01]``.
"""

from __future__ import annotations

import argparse

import numpy as np

from biped_oc import Biped
from biped_oc.controller import Controller
from biped_oc.gait import Gait
from biped_oc.numdiff import jacobian
from biped_oc.outputs import OutputFunction, OutputJacobian, Reference
from biped_oc.simulation import simulate
from biped_oc.stability import monodromy

#: Initial tracking errors of Fig. 2: q(0+) - q_d(0+) [rad] and dq(0+) - dq_d(0+) [rad/s].
FIG2_E = np.array([-0.08, 0.15, -0.09, -0.1, 0.09])
FIG2_DE = np.array([0.1, -0.15, -0.2, 0.2, 0.2])


class AbsoluteAngleOutputs(OutputFunction):
    """y = absolute angles of stance thigh, torso, swing thigh, swing shin minus the gait's, ``(4,)`` [rad]."""

    relative_degree = 2

    #: ``(4, 5)``: absolute angle of link i = q[0] + ... + q[i], for i = 1..4.
    L = np.tril(np.ones((5, 5)))[1:]

    def derivatives(self, ref: Reference, q, v, a) -> list[np.ndarray]:
        L = self.L
        return [L @ (q - ref.q), L @ (v - ref.v), L @ (a - ref.a)]

    def jacobians(self, ref: Reference, q, v, a) -> list[OutputJacobian]:
        L, Z = self.L, np.zeros((4, 5))
        return [
            OutputJacobian(rho=-L @ ref.v, q=L, v=Z, a=Z),  # y
            OutputJacobian(rho=-L @ ref.a, q=Z, v=L, a=Z),  # dy/dt
            OutputJacobian(rho=-L @ ref.j, q=Z, v=Z, a=L),  # d2y/dt2 (affine in a)
        ]

    def acceleration_matrix(self, ref, q, v) -> np.ndarray:
        return self.L

    def __repr__(self) -> str:
        return "AbsoluteAngleOutputs()"


def check_jacobians(output: OutputFunction, gait: Gait, rho: float = 0.2, seed: int = 0) -> float:
    """Largest relative difference between the hand-written Jacobians and central differences."""
    rng = np.random.default_rng(seed)
    qd, vd, ad, jd = gait.evaluate(rho, order=3)
    ref = Reference(rho, qd, vd, ad, jd)
    q, v, a = qd + 0.05 * rng.normal(size=5), vd + 0.2 * rng.normal(size=5), ad + rng.normal(size=5)

    def ref_at(r):
        return Reference(float(r), *gait.evaluate(float(r), order=3))

    worst = 0.0
    for k, J in enumerate(output.jacobians(ref, q, v, a)):
        fd = {
            "rho": jacobian(lambda r: output.derivatives(ref_at(r[0]), q, v, a)[k], np.array([rho]))[:, 0],
            "q": jacobian(lambda x: output.derivatives(ref, x, v, a)[k], q),
            "v": jacobian(lambda x: output.derivatives(ref, q, x, a)[k], v),
            "a": jacobian(lambda x: output.derivatives(ref, q, v, x)[k], a),
        }
        for name, num in fd.items():
            worst = max(worst, float(np.max(np.abs(getattr(J, name) - num)) / max(np.max(np.abs(num)), 1.0)))
    return worst


def main(argv=None) -> int:
    p = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    p.add_argument("--steps", type=int, default=3, help="steps to simulate")
    p.add_argument("--error-scale", type=float, default=0.01, help="initial error as a multiple of Fig. 2's")
    args = p.parse_args(argv)

    robot = Biped.default()
    gait = Gait.default(robot)
    output = AbsoluteAngleOutputs()
    controller = Controller(robot, gait, output)  # K_p = 40000, K_d = 2 sqrt(K_p)
    print(controller)
    print(f"hand-written Jacobians vs finite differences: max relative difference {check_jacobians(output, gait):.2e}")

    q0, v0, _ = gait.evaluate(0.0)
    res = simulate(controller, q0 + args.error_scale * FIG2_E, v0 + args.error_scale * FIG2_DE, steps=args.steps)
    print(f"\n{args.steps} steps from {args.error_scale} x the Fig. 2 initial errors (gait: T = {gait.T:.4f} s, "
          f"speed {gait.speed():.4f} m/s)")
    print(" step   t_impact [s]  duration [s]  length [m]  speed [m/s]  peak |u| [N m]  |x+ - x_d(0)|")
    x_d0 = np.r_[q0, v0]
    for s in res.steps:
        dev = np.max(np.abs(np.r_[s.q_plus, s.v_plus] - x_d0))
        print(f" {s.index:4d}   {s.t_impact:12.6f}  {s.duration:12.6f}  {s.step_length:10.5f}  {s.speed:11.5f}"
              f"  {s.peak_torque:14.2f}  {dev:13.3e}")
    if res.fell:
        print(f" fell at t = {res.fall_time:.4f} s: {res.fall_reason}")

    mono = monodromy(controller)
    print("\nmonodromy matrix of eq. (21): moduli of the eigenvalues")
    print(" " + ", ".join(f"{abs(e):.4g}" for e in mono.eigenvalues))
    print(f" lambda_s (largest modulus of the step map) = {mono.lambda_s:.4f}")
    print(f" A1 transversality dpsi/dt = {mono.a1:.4f} m/s < 0: {mono.a1_ok}")
    print(f" A2 no rebound / no slip at the landing: {mono.a2_ok}" + ("" if mono.a2_ok else f" ({'; '.join(mono.a2_violations)})"))
    print(f" A3 one unit eigenvalue (distance {mono.unit_distance:.1e}), others inside the unit circle: {mono.a3_ok}")
    print(f" orbitally stable: {mono.stable}")
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
