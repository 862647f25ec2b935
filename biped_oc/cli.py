"""``biped-oc``: the command-line entry point (thin: parsing, progress, files).

Each subcommand imports its module lazily so that ``biped-oc --help`` is fast.
"""

from __future__ import annotations

import argparse
import json
import sys

import numpy as np


def _demo(args) -> int:
    from .model import Biped

    robot = Biped.default()
    q = np.array([-0.25, -0.05, 0.35, 0.2, 0.1])
    v = np.array([1.2, 0.0, -0.8, -0.5, -0.3])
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


def build_parser() -> argparse.ArgumentParser:
    p = argparse.ArgumentParser(prog="biped-oc", description=__doc__)
    sub = p.add_subparsers(dest="command", required=True)
    d = sub.add_parser("demo", help="print the model at one state: mass matrix, bias, points, impact")
    d.set_defaults(func=_demo)
    return p


def main(argv=None) -> int:
    args = build_parser().parse_args(argv)
    return int(args.func(args) or 0)


if __name__ == "__main__":  # pragma: no cover
    sys.exit(main())
