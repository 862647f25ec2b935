"""``biped-oc ensemble``: a design walked on robots drawn around the nominal one, in a chosen loop."""

from __future__ import annotations

import sys
import time
from pathlib import Path

from .common import (add_cases, add_context, add_engine, add_executor, add_loop, add_spread, add_terrain, context,
                     controller, executor, loop, positive_float, positive_int, spread, terrain)


def run(args) -> int:
    from tqdm import tqdm

    from ..io import versions, write_json_atomic
    from ..plants import draw_plants
    from ..plotting import figure_ensemble_speeds, save_figures
    from ..simulation import World
    from ..studies import SerialExecutor, WalkOptions, ensemble, executor_or_pool, s_star

    out = Path(args.out)
    ctx = context(args)
    world = World.physical(args.torque_limit, args.mu) if args.world == "physical" else World.ideal(args.mu)
    the_loop, the_spread = loop(args), spread(args)
    ground = terrain(args)
    options = WalkOptions(world=world, loop=the_loop, engine=args.engine, terrain=ground)
    plants = draw_plants(ctx.robot, args.robots, args.draw_seed, the_spread, ctx.gait)
    record = {"settings": {k: v for k, v in vars(args).items() if k != "func"}, "robot": ctx.robot.identity(),
              "gait_digest": ctx.gait.digest(), "world": world.to_dict(), "loop": the_loop.to_dict(),
              "engine": args.engine, "spread": the_spread.to_dict(), "versions": versions(),
              "terrain": None if ground is None else ground.to_dict(), "cases": {}}
    speeds = {}
    print(f"{args.robots} robots drawn around {ctx.robot.name!r} ({the_spread.label()}, seed {args.draw_seed}); "
          f"{options.label()}", file=sys.stderr)
    with executor(args) as dask, executor_or_pool(dask if dask else (SerialExecutor() if args.workers == 1 else None),
                                                   args.workers) as ex:
        for case in args.case:
            c = controller(args, ctx, case)
            t0 = time.perf_counter()
            with tqdm(total=1, desc=f"Case {case} ({c.design.label})", file=sys.stderr, disable=args.quiet) as bar:
                e = ensemble(c, plants, ex, options=options, scale=args.scale, steps=args.steps, workers=args.workers)
                bar.update(1)
            entry = {"design": c.design.to_dict(), "ensemble": e.to_dict(), "elapsed_s": time.perf_counter() - t0}
            line = (f"Case {case} ({c.design.label}): {sum(o.ok for o in e.outcomes)} of {len(plants)} robots walked "
                    f"{args.steps} steps from {args.scale:g} x the Fig. 2 errors and settled ({100 * e.share:.0f} %)")
            sp = e.speeds()
            if sp.size:
                line += f", at {sp.min():.3f}-{sp.max():.3f} m/s (mean {sp.mean():.3f})"
            if e.reasons():
                line += "; the others: " + ", ".join(f"{k} ({n})" for k, n in e.reasons().items())
            if args.s_star:
                b = s_star(c, ex, s_max=args.s_max, tol=args.tol, steps=args.steps, options=options, workers=args.workers)
                entry["s_star"] = b.to_dict()
                line += f"; s* on the model in this loop {b.s_star:.3g}"
            print(line + f" [{entry['elapsed_s']:.0f} s]")
            record["cases"][f"case{case}"] = entry
            speeds[f"Case {case}"] = sp
    write_json_atomic(out / "ensemble.json", record)
    save_figures({"ensemble_speeds": figure_ensemble_speeds(
        speeds, ctx.gait.speed(), f"Settled speeds of drawn robots ({the_loop.label()[:60]})")}, out)
    print(f"wrote {out / 'ensemble.json'} and {out / 'ensemble_speeds.png'}")
    return 0


def add_parser(sub) -> None:
    p = sub.add_parser("ensemble", help="a design walked on robots drawn around the nominal one (model error), in any loop",
                       description="Draw robots around the nominal one (masses, centres of mass, inertias, armature), "
                                   "walk each from the Fig. 2 errors with the design's controller (which keeps the "
                                   "nominal model) in the chosen world and loop, and print the share that walked and "
                                   "settled on a periodic gait, their speeds and why the others fell.")
    add_context(p)
    add_cases(p)
    p.add_argument("--robots", type=positive_int, default=100, help="robots to draw (default 100)")
    p.add_argument("--kp", type=positive_float, default=None,
                   help="override the design's K_p [1/s (Case 2), 1/s^2 (Case 1)] (Kd then 2 sqrt(Kp))")
    add_spread(p)
    p.add_argument("--steps", type=positive_int, default=15, help="steps of each walk (default 15)")
    p.add_argument("--scale", type=positive_float, default=1.0, help="multiple of the Fig. 2 errors (default 1)")
    p.add_argument("--world", choices=("ideal", "physical"), default="physical", help="the plant's world (default physical)")
    p.add_argument("--torque-limit", type=positive_float, default=100.0, help="physical world: the motors' bound [N m]")
    p.add_argument("--mu", type=positive_float, default=0.7, help="the ground's friction coefficient (default 0.7)")
    add_loop(p)
    add_engine(p)
    add_terrain(p)
    p.add_argument("--s-star", action="store_true", help="also measure s* on the model in this world and loop")
    p.add_argument("--s-max", type=positive_float, default=6.0, help="s*: the largest multiple tried (default 6)")
    p.add_argument("--tol", type=positive_float, default=0.1, help="s*: the bracket's width (default 0.1)")
    p.add_argument("--quiet", action="store_true", help="no progress bar")
    p.add_argument("--out", default="results/ensemble", help="output folder (default results/ensemble)")
    add_executor(p, "walk the robots")
    p.set_defaults(func=run)
