"""``biped-oc simulate``: the Fig. 2 walk from initial errors, Case 1 and Case 2, with figures."""

from __future__ import annotations

import sys
from pathlib import Path

from .common import (add_cases, add_context, add_engine, add_loop, add_spread, add_terrain, context, controller,
                     finite_float, loop, positive_float, positive_int, spread, terrain)


def run(args) -> int:
    from tqdm import tqdm

    from ..io import versions, write_json_atomic
    from ..plotting import figure_walk_angles, figure_walk_outputs, figure_walk_steps, save_figures
    from ..stability import monodromy
    from ..studies import fig2_walk

    from ..simulation import World

    out = Path(args.out)
    ctx = context(args)
    if args.engine == "mujoco" and args.world is None:
        args.world = "physical"
    world = World.physical(args.torque_limit, args.mu) if args.world == "physical" else World.ideal(args.mu)
    the_loop = loop(args)
    ground = terrain(args)
    plant = None
    if args.drawn is not None:
        from ..plants import draw_plants

        plant = draw_plants(ctx.robot, args.drawn + 1, args.draw_seed, spread(args), ctx.gait)[args.drawn]
    results, lambdas = {}, {}
    summary = {"settings": {k: v for k, v in vars(args).items() if k != "func"}, "world": world.to_dict(),
               "engine": args.engine,
               "loop": the_loop.to_dict(), "plant": None if plant is None else plant.to_dict(),
               "terrain": None if ground is None else ground.to_dict(),
               "robot": ctx.robot.identity(),
               "gait_digest": ctx.gait.digest(), "versions": versions(), "walks": {}}
    for case in args.case:
        c = controller(args, ctx, case)
        mono = monodromy(c)
        label = f"Case {case}"
        lambdas[label] = mono.lambda_s
        bar = tqdm(total=args.steps, desc=f"{label} walk (x{args.scale:g} Fig. 2 errors)", unit="step", file=sys.stderr)
        try:
            res, walk = fig2_walk(c, args.scale, args.steps, world=world, rtol=args.rtol, loop=the_loop, plant=plant,
                                  engine=args.engine, terrain=ground, callback=lambda rec: bar.update(1))
        finally:
            bar.close()
        res.save(out / f"walk_case{case}.npz")
        results[label] = res
        summary["walks"][label] = {**walk.to_dict(), "lambda_s": mono.lambda_s, "design": c.design.to_dict(),
                                   "speeds": res.speeds().tolist()}
        status = f"FELL after {walk.steps} steps: {walk.fall_reason}" if walk.fell else f"walked {walk.steps} steps"
        where = world.label() + ("" if not the_loop.is_sampled else f", {the_loop.label()}") + (
            "" if plant is None else f", on {plant.label()}") + (", in MuJoCo" if args.engine == "mujoco" else "") + (
            "" if ground is None else f", on terrain {ground.name}")
        print(f"{label} ({c.design.label}, {where}): lambda_s = {mono.lambda_s:.4f} (the model's, continuous loop); "
              f"{status}; peak |u| = {walk.peak_torque:.4g} N m"
              + (f"; final speed {walk.final_speed:.4f} m/s, distance to orbit {walk.final_distance:.3g}" if walk.steps else ""))
    walked = {k: r for k, r in results.items() if r.t.size}
    figs = {f"walk_angles_case{k[-1]}": figure_walk_angles(r, ctx.gait, f"{k}: joint angles vs desired gait")
            for k, r in walked.items()}
    if walked:
        figs["walk_outputs"] = figure_walk_outputs(walked, "Outputs y(t)")
    figs["walk_steps"] = figure_walk_steps(results, ctx.gait, f"Walk from {args.scale:g} x Fig. 2 errors", lambdas)
    paths = save_figures(figs, out)
    write_json_atomic(out / "summary.json", summary)
    print(f"wrote {len(paths)} figures, {len(results)} trajectories (.npz, play with `biped-oc animate FILE`) "
          f"and summary.json to {out}/")
    return 0


def add_parser(sub) -> None:
    p = sub.add_parser("simulate", help="the 15-step walk of Fig. 2 from initial errors, Case 1 and Case 2",
                       description="Walk from a multiple of the Fig. 2 initial errors with the chosen design, print "
                                   "per-case results, write the trajectories (.npz), figures and summary.json.")
    add_context(p)
    add_cases(p)
    p.add_argument("--kp", type=positive_float, default=None,
                   help="override the design's K_p [1/s (Case 2), 1/s^2 (Case 1)] (Kd then 2 sqrt(Kp))")
    p.add_argument("--steps", type=positive_int, default=15, help="steps to walk (default 15)")
    p.add_argument("--scale", type=finite_float, default=1.0, help="multiple s of the Fig. 2 initial errors (default 1)")
    p.add_argument("--world", choices=("ideal", "physical"), default=None,
                   help="the plant: ideal (the paper's: stance foot glued, unlimited torque; default) or physical "
                        "(unilateral contact with friction, torque bound; the default with --engine mujoco)")
    p.add_argument("--torque-limit", type=positive_float, default=100.0,
                   help="physical world: the motors' bound [N m] (default 100)")
    p.add_argument("--mu", type=positive_float, default=0.7, help="the ground's friction coefficient (default 0.7)")
    p.add_argument("--rtol", type=positive_float, default=2e-7, help="integrator relative tolerance (default 2e-7, with atol 2e-8)")
    p.add_argument("--out", default="results/simulate", help="output folder (default results/simulate)")
    add_loop(p)
    add_engine(p)
    add_terrain(p)
    p.add_argument("--drawn", type=int, default=None, metavar="I",
                   help="walk on the I-th robot drawn around the nominal one (see the drawn-robot options) instead "
                        "of the exact model")
    add_spread(p)
    p.set_defaults(func=run)
