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

With ``--library`` each world's controller walks on the shipped gait library's reference for
the force and slope estimated from the step before (:mod:`biped_oc.library`), with the design's
shipped output schedule (:mod:`biped_oc.schedule`); ``--predict trend`` picks each step's slope
by the steady trend of the slopes read (``Controller.adaptive(predict="trend")``).

With ``--control-rate HZ`` (and ``--delay TICKS``, default 1) every walk runs in a sampled loop
(:mod:`biped_oc.sampled`) instead of the continuous one.

Run: ``python apps/ramp_limits.py [--design physical] [--case 2] [--kind force] [--rate -0.5]
[--regulator K] [--library [--predict trend]] [--control-rate 1000 --delay 1] [--steps 40] [--workers 2]`` (paper robot;
about a minute).
"""

from __future__ import annotations

import argparse
import sys
from concurrent.futures import ProcessPoolExecutor

import numpy as np

from biped_oc.context import Context
from biped_oc.design import ControlLimits
from biped_oc.exceptions import BipedOCError
from biped_oc.simulation import Loop, World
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
    p.add_argument("--library", action="store_true", help="walk on the shipped gait library (biped_oc.library)")
    p.add_argument("--predict", choices=("last", "trend"), default="last",
                   help="with --library: the slope of the step before, or its steady trend (default last)")
    p.add_argument("--control-rate", type=float, default=None, metavar="HZ",
                   help="run the controller sampled at this rate [Hz] (default: the continuous loop)")
    p.add_argument("--delay", type=int, default=1, help="ticks of delay of the sampled loop (default 1)")
    p.add_argument("--steps", type=int, default=40)
    p.add_argument("--workers", type=int, default=2)
    args = p.parse_args(argv)
    if args.predict != "last" and not args.library:
        p.error("--predict chooses how the gait library picks a step's slope: it needs --library")
    ctx = Context.load("paper")
    if ctx.design(args.case, args.design).controller != "qp":
        print(f"error: design {args.design!r} uses the IO law; this study varies the constrained controller's limits "
              f"(use a physical design: physical, physical_state, physical_lean, paper_qp)", file=sys.stderr)
        return 2
    rate = np.deg2rad(args.rate) if args.kind == "slope" else args.rate
    runs = worlds(ctx, args.design, args.case, args.regulator)
    try:
        loop = Loop.continuous() if args.control_rate is None else Loop.sampled(args.control_rate, args.delay)
        jobs = [RampJob(c.adaptive(predict=args.predict) if args.library else c, args.kind, rate, args.steps,
                        WalkOptions(world=w, rtol=1e-7, atol=1e-8, start_tolerance=0.03, loop=loop))
                for c, w in runs.values()]
    except BipedOCError as exc:
        print(f"error: {exc}", file=sys.stderr)
        return 2
    unit = "deg" if args.kind == "slope" else "N"
    print(f"Case {args.case} {args.design!r}{' with the gait library' if args.library else ''}, {args.kind} ramp "
          f"{args.rate:+g} {unit} per step, {args.steps} steps; {loop.label()}")
    with ProcessPoolExecutor(args.workers) as pool:
        for name, out in zip(runs, pool.map(ramp, jobs)):
            if not out.fell:
                print(f"  {name:28s} no fall ({out.steps} steps)")
            else:
                value = np.rad2deg(out.value_at_fall) if args.kind == "slope" else out.value_at_fall
                print(f"  {name:28s} falls at {value:+.3g} {unit}: {out.fall_reason}")
            if out.steps:
                est = "" if out.estimate_error is None else (
                    f", estimate within {out.estimate_error * (180 / np.pi if args.kind == 'slope' else 1.0):.2g} {unit}")
                print(f"  {'':28s} walked steps: speed {min(out.speeds):.3g}-{max(out.speeds):.3g} m/s, peak |u| "
                      f"{out.peak_torque:.3g} N m, F_n >= {out.min_normal_force:.3g} N, |F_t/F_n| <= "
                      f"{out.max_friction_ratio:.2g}, QP active on <= {out.constrained:.0%} of a step{est}")
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
