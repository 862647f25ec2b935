"""Study: is a ramp fall a limit of the motors and the ground, or of the gait itself?

Runs one Fig. 4 ramp (a COM force or a slope growing each step, from the orbit) of a shipped
design in three worlds and prints where it falls in each:

* physical: unilateral contact, mu = 0.7, |u| <= 100 N m (the constrained controller's own
  limits: the design's);
* loose: the same controller and contact with ten times the torque (|u| <= 1000 N m, QP bound
  1000 N m) and a ground of friction 5 (QP cone 4);
* ideal: the stance foot glued and the IO law (no limits at all).

If the three fall at the same value, neither the torque bound nor friction is the cause: the
fall belongs to the gait and the outputs (README, table C). Every walk is one process-pool task.

Run: ``python apps/ramp_limits.py [--design physical] [--case 2] [--kind force] [--rate -0.5]
[--regulator K] [--steps 40] [--workers 2]`` (paper robot; about a minute).
"""

from __future__ import annotations

import argparse
from concurrent.futures import ProcessPoolExecutor

import numpy as np

from biped_oc.context import Context
from biped_oc.design import ControlLimits
from biped_oc.simulation import World
from biped_oc.studies import RampJob, WalkOptions, ramp


def worlds(ctx: Context, design: str, case: int, regulator: float | None) -> dict:
    """name -> (controller, world) of the three worlds of the module docstring."""
    extra = {} if regulator is None else {"regulator": regulator}
    return {
        "physical (100 N m, mu 0.7)": (ctx.controller(case, design, **extra), World.physical()),
        "loose (1000 N m, mu 5)": (ctx.controller(case, design, limits=ControlLimits(torque=1000.0, mu=4.0), **extra),
                                   World.physical(1000.0, 5.0)),
        "ideal (glued foot, IO law)": (ctx.controller(case, design, controller="io", limits=None, **extra), World.ideal()),
    }


def main(argv=None) -> int:
    p = argparse.ArgumentParser(description=__doc__.split("\n")[0])
    p.add_argument("--design", default="physical", help="shipped design of the paper robot (default physical)")
    p.add_argument("--case", type=int, choices=[1, 2], default=2)
    p.add_argument("--kind", choices=["force", "slope"], default="force")
    p.add_argument("--rate", type=float, default=-0.5, help="growth per step: N (force) or deg (slope); default -0.5")
    p.add_argument("--regulator", type=float, default=None, help="override the design's speed-regulator gain [s]")
    p.add_argument("--steps", type=int, default=40)
    p.add_argument("--workers", type=int, default=2)
    args = p.parse_args(argv)
    ctx = Context.load("paper")
    rate = np.deg2rad(args.rate) if args.kind == "slope" else args.rate
    runs = worlds(ctx, args.design, args.case, args.regulator)
    jobs = [RampJob(c, args.kind, rate, args.steps, WalkOptions(world=w, rtol=1e-7, atol=1e-8, start_tolerance=0.03))
            for c, w in runs.values()]
    unit = "deg" if args.kind == "slope" else "N"
    print(f"Case {args.case} {args.design!r}, {args.kind} ramp {args.rate:+g} {unit} per step, {args.steps} steps")
    with ProcessPoolExecutor(args.workers) as pool:
        for name, out in zip(runs, pool.map(ramp, jobs)):
            if not out.fell:
                print(f"  {name:28s} no fall")
                continue
            value = np.rad2deg(out.value_at_fall) if args.kind == "slope" else out.value_at_fall
            print(f"  {name:28s} falls at {value:+.3g} {unit}: {out.fall_reason}")
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
