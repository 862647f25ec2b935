"""``biped-oc demo``: the model at one state (mass matrix, bias, points, an impact)."""

from __future__ import annotations

import numpy as np

from .common import add_robot

#: The demo state: a mid-step pose with the swing leg behind [rad] and rates [rad/s].
DEMO_Q = np.array([-0.25, -0.05, 0.35, 0.2, 0.1])
DEMO_V = np.array([1.2, 0.0, -0.8, -0.5, -0.3])


def run(args) -> int:
    from ..robots import load_robot

    robot = load_robot(args.robot)
    q, v = DEMO_Q, DEMO_V
    np.set_printoptions(precision=4, suppress=True)
    print(robot)
    print("q =", q, "[rad]\nv =", v, "[rad/s]")
    print("M(q) [kg m^2] =\n", robot.mass_matrix(q))
    print("h(q, v) [N m] =", robot.bias(q, v))
    print("points [m]:")
    for k, p in robot.points(q).items():
        print(f"  {k:12s} x = {p[0]: .4f}  z = {p[1]: .4f}")
    res = robot.impact(q, v)
    print("impact: q+ =", res.q, "v+ =", res.v)
    print("        impulse (t, n) [N s] =", res.impulse, " trailing foot velocity (t, n) [m/s] =", res.trailing_velocity)
    print("        A2 holds:", res.a2_ok(robot.mu), res.a2_violations(robot.mu))
    return 0


def add_parser(sub) -> None:
    d = sub.add_parser("demo", help="print the model at one state: mass matrix, bias, points, impact",
                       description="Print the robot's mass matrix, bias, named points and the impact map at a fixed "
                                   "mid-step state (a quick look at the model layer).")
    add_robot(d)
    d.set_defaults(func=run)
