"""Design the gait library of a robot's shipped gait (:mod:`biped_oc.library`).

    python apps/gait_library.py [--robot paper] [--workers 2] [--out FILE]
    python apps/gait_library.py --schedule [--robot paper] [--design default] [--out FILE]

Designs, with the shipped gait's own request (``GaitSpec.robust()``: its speed, step length,
clearance and landing margins; the friction ratio within ``LIBRARY_FRICTION`` of mu), a gait under each COM force of ``biped_oc.library.FORCES`` on
flat ground and on each slope of ``SLOPES_DEG`` without force, each started from its
neighbour nearer to 0, and writes them with their design reports to
``biped_oc/data/gaits/<robot>_library.json`` (or ``--out``), atomically. Prints each gait's
peak torque, least normal force, friction ratio and periodicity residual. 175 s on 2 cores for the
paper robot.

With ``--schedule`` it designs no gait: it tunes the output schedule of each named design (both
cases) over the shipped library's slope axis (:mod:`biped_oc.optimization.schedule`: the outputs
re-tuned where their ``lambda_s`` on a library gait exceeds the cap), prints ``lambda_s`` before
and after at every node, and writes ``biped_oc/data/designs/<robot>_schedules.json`` (or
``--out``; the file's schedules of other designs are kept). One case per worker; 155 s for the
paper robot, 115 s for RABBIT on 2 cores.
"""

from __future__ import annotations

import argparse
import sys
import time
from dataclasses import replace
from concurrent.futures import ProcessPoolExecutor
from pathlib import Path

import numpy as np

from biped_oc.context import Context
from biped_oc.exceptions import BipedOCError
from biped_oc.gait_design import GaitSpec
from biped_oc.library import LIBRARY_FRICTION, design_library, library_path, shipped_library
from biped_oc.optimization.schedule import design_schedule
from biped_oc.schedule import save_schedules, schedules_path


def _schedule_task(args):
    robot, name, case = args
    ctx = Context.load(robot)
    ctrl = ctx.controller(case, name)
    lines = []
    sched = design_schedule(ctrl, shipped_library(ctrl.gait), progress=lambda s, b, a: lines.append(
        f"  {name} Case {case} {np.degrees(s):+5.1f} deg: lambda_s {b:.3f} -> {a:.3f}" + ("" if a == b else " (re-tuned)")))
    return sched.to_dict(), lines


def _other_schedules(path, lib, replaced: set, ctx) -> list:
    """The schedules an existing file holds for designs other than ``replaced`` (same library), to keep."""
    from biped_oc.schedule import OutputSchedule, schedule_records

    return [OutputSchedule.from_dict(d, ctx.designs.get(d["design"], d["case"]), source=str(path))
            for d in schedule_records(path, lib) if (d["design"], d["case"]) not in replaced]


def schedules(args) -> int:
    """Tune and write the output schedules of the named designs (``--schedule``)."""
    ctx = Context.load(args.robot)
    tasks = [(args.robot, name, case) for name in args.design.split(",") for case in (1, 2)]
    t0 = time.perf_counter()
    from biped_oc.schedule import OutputSchedule

    out = []
    with ProcessPoolExecutor(args.workers) as pool:
        for (robot, name, case), (rec, lines) in zip(tasks, pool.map(_schedule_task, tasks)):
            print("\n".join(lines), flush=True)
            out.append(OutputSchedule.from_dict(rec, ctx.controller(case, name).design))
    path = Path(args.out) if args.out else schedules_path(ctx.robot)
    lib = shipped_library(ctx.gait)
    kept = _other_schedules(path, lib, {(s.design.name, s.design.case) for s in out}, ctx)
    path = save_schedules(path, ctx.robot, lib, kept + out)
    if kept:
        print(f"kept the file's {len(kept)} other schedules ({', '.join(f'{s.design.name} Case {s.design.case}' for s in kept)})")
    print(f"{args.robot}: {len(out)} schedules in {time.perf_counter() - t0:.0f} s; wrote {path}")
    return 0


def main(argv=None) -> int:
    p = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    p.add_argument("--robot", default="paper", help="a shipped robot (paper, rabbit)")
    p.add_argument("--workers", type=int, default=2)
    p.add_argument("--out", help="where to write the library (default: the package's data folder)")
    p.add_argument("--schedule", action="store_true", help="tune the designs' output schedules over the shipped library")
    p.add_argument("--design", default="default", help="with --schedule: comma-separated design names")
    args = p.parse_args(argv)
    if args.schedule:
        return schedules(args)
    ctx = Context.load(args.robot)
    recorded = ctx.gait.info.get("spec")
    spec = GaitSpec(**{k: tuple(v) if isinstance(v, list) else v for k, v in recorded.items()}) if recorded else GaitSpec.robust()
    spec = replace(spec, friction_path=LIBRARY_FRICTION)
    t0 = time.perf_counter()
    try:
        with ProcessPoolExecutor(args.workers) as pool:
            lib = design_library(ctx.gait, spec, executor=pool,
                                 progress=lambda kind, x: print(f"  designed: {kind} {x if kind == 'force' else np.degrees(x):+.4g}"
                                                           f" {'N' if kind == 'force' else 'deg'}", flush=True))
    except BipedOCError as exc:
        print(f"error: {exc}", file=sys.stderr)
        return 1
    print(f"{args.robot}: {lib.forces.size - 1} forces, {lib.slopes.size - 1} slopes in {time.perf_counter() - t0:.0f} s")
    print(f"{'environment':>16} {'peak |u| [N m]':>15} {'min F_n [N]':>12} {'friction':>9} {'periodicity':>12}")
    for kind, axis in (("force [N]", lib._axes[0]), ("slope [deg]", lib._axes[1])):
        for x, g in zip(*axis):
            r = g.info.get("report", {})
            value = x if kind.startswith("force") else np.degrees(x)
            print(f"{kind:>11} {value:+5.1f} {r.get('peak_torque', float('nan')):15.1f} "
                  f"{r.get('min_normal_force', float('nan')):12.1f} {r.get('max_friction_ratio', float('nan')):9.3f} "
                  f"{r.get('periodicity_residual', float('nan')):12.1e}")
    path = lib.save(args.out or library_path(ctx.robot))
    print(f"wrote {path}")
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
