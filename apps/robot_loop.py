"""Study: a design as a robot runs it, against the sampled-loop targets.

For one robot and design (default: the shipped ``default``), both cases, in the physical world
(unilateral contact, mu 0.7, |u| <= 100 N m):

* s* on the exact model in the sampled loop at 1 kHz with one tick of delay (the continuous
  loop's beside it);
* the share of ``--robots`` robots drawn around the nominal one (masses and inertias x
  U(0.8, 1.2), centres of mass +-2 cm, armature x U(0.7, 1.3); and +-30 %) that walk 15 steps
  from the Fig. 2 errors and settle on a periodic gait, at 1 kHz and 500 Hz with one tick of
  delay, and at 1 kHz with the robot's sensors (16-bit encoders, IMU, velocity observer);

and prints them beside the targets (s* >= 3; >= 95 % of the drawn robots at 1 kHz, >= 90 % at
500 Hz and with the sensors; Case 2 >= Case 1). Every walk is a task of one process pool.

With ``--design a,b,...`` several designs are measured and ``--variants`` chooses the loops (separated by semicolons)
(names of :data:`biped_oc.reproduce.LOOP_VARIANTS`); the measures end in a Markdown table.

Run: ``python apps/robot_loop.py [--robot paper] [--design default] [--robots 100] [--workers 2]``
(paper robot, 100 robots, the four default loops: 1103 s on 2 cores that another study shared;
one loop of one case alone, ``biped-oc ensemble --robots 100 --case 2 --rate 1000``: 70 s).
"""

from __future__ import annotations

import argparse
import functools
import json
import sys
import time
from concurrent.futures import ProcessPoolExecutor

from biped_oc.context import Context
from biped_oc.io import versions, write_json_atomic
from biped_oc.plants import ModelSpread, draw_plants
from biped_oc.reproduce import LOOP_VARIANTS
from biped_oc.simulation import Loop, World
from biped_oc.studies import WalkOptions, ensemble, run_concurrently, s_star

VARIANTS = ("1 kHz", "500 Hz", "1 kHz, sensors", "1 kHz, +-30 %")
TARGETS = {"s*": 3.0, "1 kHz": 0.95, "500 Hz": 0.90, "1 kHz, sensors": 0.90, "1 kHz, +-30 %": None}


def main(argv=None) -> int:
    p = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    p.add_argument("--robot", default="paper")
    p.add_argument("--design", default="default", help="a design, or several separated by commas")
    p.add_argument("--variants", default=";".join(VARIANTS),
                   help=f"loops, separated by semicolons (default: {';'.join(VARIANTS).replace('%', '%%')})")
    p.add_argument("--robots", type=int, default=100)
    p.add_argument("--seed", type=int, default=1, help="seed of the drawn robots (default 1)")
    p.add_argument("--tol", type=float, default=0.1, help="s*: bracket width (default 0.1)")
    p.add_argument("--workers", type=int, default=2)
    p.add_argument("--json", metavar="FILE", help="also write the measurements to FILE")
    args = p.parse_args(argv)
    ctx = Context.load(args.robot)
    world = World.physical()
    plants = {s: draw_plants(ctx.robot, args.robots, args.seed, ModelSpread.percent(s), ctx.gait)
              for s in sorted({v[3] for v in LOOP_VARIANTS.values()})}
    variants = [v.strip() for v in args.variants.split(";")]
    unknown = [v for v in variants if v not in LOOP_VARIANTS]
    if unknown:
        p.error(f"unknown loop variants {unknown}; they are: {', '.join(LOOP_VARIANTS)}")
    designs = [d.strip() for d in args.design.split(",")]
    out = {"robot": ctx.robot.identity(), "designs": designs, "variants": variants, "robots": args.robots,
           "seed": args.seed, "world": world.to_dict(), "versions": versions(), "cases": {}}
    t0 = time.perf_counter()
    with ProcessPoolExecutor(args.workers) as ex:
        for name in designs:
            for case in (1, 2):
                c = ctx.controller(case, name)
                out["cases"][f"{name}_case{case}"] = _measure(c, ex, world, plants, variants, args)
    rows = [f"| design | s* continuous | s* 1 kHz, 1 tick | " + " | ".join(variants) + " |",
            "|---" * (3 + len(variants)) + "|"]
    for key, m in out["cases"].items():
        name, case = key.rsplit("_case", 1)
        rows.append(f"| Case {case} `{name}` | {m['s* continuous']['s_star']:.3g} | {m['s*']['s_star']:.3g} | "
                    + " | ".join(f"{m[v]['share']:.0%}" for v in variants) + " |")
    print("\n".join(rows))
    for name in designs:
        a, b = out["cases"][f"{name}_case1"], out["cases"][f"{name}_case2"]
        ahead = all(b[v]["share"] >= a[v]["share"] for v in variants) and b["s*"]["s_star"] >= a["s*"]["s_star"]
        print(f"{name}: Case 2 >= Case 1 on every measure: {'yes' if ahead else 'no'}")
    print(f"{time.perf_counter() - t0:.0f} s on {args.workers} workers")
    if args.json:
        write_json_atomic(args.json, out)
    return 0


def _measure(c, ex, world, plants, variants, args) -> dict:
    """s* (continuous, and at 1 kHz with one tick of delay) and the drawn robots' share per loop
    variant of one controller, printed as they come; a dict of the studies' records."""
    tasks = {"s* continuous": functools.partial(s_star, c, ex, s_max=6.0, tol=args.tol,
                                                options=WalkOptions(world=world), workers=args.workers),
             "s*": functools.partial(s_star, c, ex, s_max=6.0, tol=args.tol, workers=args.workers,
                                     options=WalkOptions(world=world, loop=Loop.sampled(1000.0, 1)))}
    for v in variants:
        rate, delay, sensed, spread = LOOP_VARIANTS[v]
        tasks[v] = functools.partial(ensemble, c, plants[spread], ex, workers=args.workers,
                                     options=WalkOptions(world=world, loop=Loop.sampled(rate, delay, sensed)))
    res = dict(zip(tasks, run_concurrently(list(tasks.values()), ex)))
    print(f"Case {c.outputs.case} ({c.design.label}, {c!r})")
    print(f"  s* on the model: continuous {res['s* continuous'].s_star:.3g}, sampled 1 kHz with one tick of "
          f"delay {res['s*'].s_star:.3g} (target >= {TARGETS['s*']:g})")
    for v in variants:
        e, target = res[v], TARGETS.get(v)
        sp = e.speeds()
        mark = "" if target is None else (" ok" if e.share >= target else f" BELOW the target {target:.0%}")
        print(f"  {v:24s} {sum(o.ok for o in e.outcomes):3d}/{len(e.outcomes)} walked and settled "
              f"({e.share:.0%}{mark})" + (f", {sp.min():.3f}-{sp.max():.3f} m/s" if sp.size else "")
              + (f"; the others: {json.dumps(e.reasons())}" if e.reasons() else ""), flush=True)
    return {"design": c.design.to_dict(), **{k: r.to_dict() for k, r in res.items()}}


if __name__ == "__main__":
    sys.exit(main())
