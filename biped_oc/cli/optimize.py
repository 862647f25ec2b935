"""``biped-oc optimize``: the paper's two-step output optimization, written as a design file."""

from __future__ import annotations

from pathlib import Path

from .common import add_context, add_executor, context, executor, nonnegative_float, positive_float, positive_int


def run(args) -> int:
    from ..design import DesignFile
    from ..exceptions import StateError
    from ..optimization import Settings, optimize

    out = Path(args.output)
    ckpt_dir = out.parent / (out.stem + ".checkpoints")
    ctx = context(args)
    name = args.name or ("clf" if args.controller == "clf" else args.objective) + (
        "_state" if args.phase == "state" else "") + ("_lean" if args.regulator else "")
    fixed = {"phase": args.phase} if args.phase != "time" else {}
    if args.controller == "clf":
        if args.objective not in ("physical", "robot"):
            raise StateError("--controller clf is searched by the physical or the robot objective (the CLF-QP needs "
                             f"their limits); got --objective {args.objective}")
        fixed.update(controller="clf", search_clf=True, clf_nominal=args.clf_nominal)
    elif args.controller is not None:
        fixed["controller"] = args.controller
    if args.keep_outputs and not args.start:
        raise StateError("--keep-outputs searches the gains (and the CLF-QP's numbers) on the outputs of --start NAME")
    if args.kp is not None:
        fixed["Kp"] = args.kp
    if args.regulator:
        fixed["regulator"] = args.regulator
    if args.extension is not None:
        fixed["extension"] = args.extension
    with executor(args) as ex:
        H_Tp = None
        if 2 in args.case and 1 not in args.case and not args.keep_outputs:
            which = args.design if args.design != "default" else name
            H_Tp = ctx.design(1, which).H_Tp.tolist()
        for case in sorted(args.case):
            budget = args.budget[case - 1] if len(args.budget) > 1 else args.budget[0]
            robot = {}
            if args.objective == "robot":
                robot = dict(robot_n=args.robots, robot_steps=args.robot_steps, sigma0=0.1, restarts=1,
                             robot_terrains=list(args.terrains), robot_terrain_steps=args.terrain_steps)
            start = ctx.design(case, args.start) if args.start else None
            if args.keep_outputs:  # that design's outputs, fixed; its gains the start
                fixed.update(search_outputs=False, H_Tp=start.H_Tp.tolist(),
                             H_Tv=None if case == 1 else start.H_Tv.tolist(), Kp=float(start.Kp[0]),
                             correction=start.correction)
                H_Tp = start.H_Tp.tolist()
            st = Settings.of(args.objective, case=case, budget=budget, seed=args.seed, **{
                "H_Tp": H_Tp if case == 2 else None, **fixed, **robot})
            if start is not None:  # a warm start: that design's parameters
                if args.controller == "clf" and start.controller != "clf":
                    start = start.with_(controller="clf", clf={"nominal": args.clf_nominal})
                st.x0 = st.parameterization().parameters(start).tolist()
            ckpt = None if args.no_checkpoint else ckpt_dir / f"case{case}_{name}.json"
            if ckpt and not args.resume and ckpt.exists():
                ckpt.unlink()
            r = optimize(st, ctx, ex, checkpoint=ckpt, progress=True, workers=args.workers)
            b = r.best
            print(f"Case {case} ({name}, {st.world} world): lambda_s = {b['lambda_s']:.5g}, transient gain {b['gain']:.4g}, "
                  f"decoupling cond {b['cond']:.4g}" + (f", s* = {b['s_star']:.3g}" if "s_star" in b else "")
                  + (f", drawn robots' score {b['robot_score']:.3g}" if b.get("robot_score") is not None else "")
                  + f"  [{r.evaluations} evaluations, {r.elapsed_s:.0f} s]")
            if case == 1:
                H_Tp = r.outputs.H_Tp.tolist()
            files = DesignFile.load(out) if out.exists() else DesignFile(robot=ctx.robot.identity(),
                                                                          gait_digest=ctx.gait.digest())
            if files.gait_digest not in (None, ctx.gait.digest()):
                from ..exceptions import IdentityError

                raise IdentityError(f"{out} holds designs for another gait: choose another --output",
                                    expected=ctx.gait.digest(), found=files.gait_digest)
            files.put(r.design(name), note=f"biped-oc optimize --objective {args.objective} --phase {args.phase}")
            files.save(out)  # other objectives and cases already in the file are kept
    print(f"wrote {out} (use it with --design {out}:{name}; Python: DesignFile.load(path))")
    return 0


def add_parser(sub) -> None:
    p = sub.add_parser("optimize", help="the paper's two-step output optimization (Case 1 H_Tp, then Case 2 H_Tv)",
                       description="CMA-ES over the effective output parameters (Section III-B) with the paper's, "
                                   "the robust (ideal world) or the physical objective (the constrained controller, "
                                   "K_p and the post-impact correction searched, s* in the physical world); writes "
                                   "(or merges into) a design file.")
    add_context(p)
    p.add_argument("--objective", choices=["paper", "robust", "physical", "robot"], default="paper",
                   help="objective (default paper; robot: the physical one plus walks of drawn robots in a robot's "
                        "sampled loop, biped_oc.optimization.objectives)")
    p.add_argument("--start", metavar="NAME", default=None,
                   help="start the search at this design's parameters (robot: e.g. physical)")
    p.add_argument("--controller", choices=["io", "qp", "clf"], default=None,
                   help="the designs' controller (default: the objective's, io or qp); clf: the CLF-QP, its decay c "
                        "and relaxation weight searched too (physical and robot objectives)")
    p.add_argument("--clf-nominal", choices=["zero", "io"], default="zero",
                   help="--controller clf: what its QP stays closest to (default zero: the min-norm law)")
    p.add_argument("--keep-outputs", action="store_true",
                   help="keep the output function of --start NAME and search only K_p, the correction (and the "
                        "CLF-QP's c and weight): another controller on the same outputs")
    p.add_argument("--robots", type=positive_int, default=8, help="robot objective: drawn robots walked (default 8)")
    p.add_argument("--robot-steps", type=positive_int, default=10, help="robot objective: steps of each walk (default 10)")
    p.add_argument("--terrains", nargs="+", default=[], metavar="SPEC",
                   help="robot objective: terrains walked from the orbit too (step:X_M:CM, random:SEED, ...), each "
                        "counted as one robot")
    p.add_argument("--terrain-steps", type=positive_int, default=15, help="robot objective: steps on each terrain (default 15)")
    p.add_argument("--phase", choices=["time", "state"], default="time",
                   help="phase of the reference: the paper's time rho, or the state phase tau(q) (default time)")
    p.add_argument("--kp", type=positive_float, default=None,
                   help="K_p of the designs (physical: the search's start; default 40000, physical 400)")
    p.add_argument("--regulator", type=nonnegative_float, default=0.0,
                   help="gain k [s] of the event-based speed regulator (torso lean per rad/s of missing hip rate; "
                        "default 0: none)")
    p.add_argument("--extension", choices=["hold", "polynomial"], default=None,
                   help="the reference beyond T the designs are searched and shipped with (default: the objective's, "
                        "hold for physical and robot; `biped-oc reproduce` chooses the robot family's by s* at 1 kHz)")
    p.add_argument("--name", default=None,
                   help="design name in the file (default the objective, with _state for the state phase, _lean with a regulator)")
    p.add_argument("--case", type=int, nargs="+", choices=[1, 2], default=[1, 2], help="cases to optimize (default 1 2)")
    p.add_argument("--budget", type=positive_int, nargs="+", default=[2000, 3000],
                   help="objective evaluations: one number, or Case 1 and Case 2 (default 2000 3000)")
    p.add_argument("--seed", type=positive_int, default=1, help="CMA-ES seed, a positive integer (default 1)")
    add_executor(p, "evaluate")
    p.add_argument("--output", default="results/optimize/designs.json", help="design file to write or merge into")
    p.add_argument("--resume", action="store_true", help="continue from the checkpoints of an interrupted run")
    p.add_argument("--no-checkpoint", action="store_true", help="write no checkpoints")
    p.set_defaults(func=run)
