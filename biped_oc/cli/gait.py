"""``biped-oc gait``: design a periodic gait (or check an existing one), print a summary, write figures."""

from __future__ import annotations

from .common import add_robot, nonnegative_float, positive_float, positive_int

DEFAULT_FIGURES = "results/gait"


def _spec_from_args(args):
    from ..gait_design import GaitSpec

    fields = dict(speed=args.speed, step_length=args.step_length, degree=args.degree, mu=args.mu,
                  clearance=args.clearance, nodes=args.nodes)
    if args.torque_limit is not None:
        fields["torque_limit"] = args.torque_limit
    # the shipped gaits' request (margins over a band of landing times) unless --no-margins
    return GaitSpec(**fields) if args.no_margins else GaitSpec.robust(**fields)


def _recorded_spec(gait, args):
    """The request a gait file records (``info['spec']``), else the one on the command line."""
    from dataclasses import fields

    from ..gait_design import GaitSpec

    recorded = gait.info.get("spec") if isinstance(gait.info, dict) else None
    if not isinstance(recorded, dict):
        return _spec_from_args(args)
    names = {f.name for f in fields(GaitSpec)}
    return GaitSpec(**{k: v for k, v in recorded.items() if k in names})


def gait_table(report: dict, spec, source: str, design_time_note: str = "") -> str:
    """The summary table of a gait report (:func:`biped_oc.gait_design.check_gait`)."""
    t = report.get("design_time_s")
    rows = [  # (quantity, value, unit, note)
        ("speed", f"{report['speed']:.4f}", "m/s", f"requested {spec.speed:g}"),
        ("step length", f"{report['step_length']:.4f}", "m", f"requested {spec.step_length:g}"),
        ("step time T", f"{report['T']:.4f}", "s", ""),
        ("peak torque", f"{report['peak_torque']:.2f}", "N m", f"limit {spec.torque_limit:g}"),
        ("periodicity residual", f"{report['periodicity_residual']:.1e}", "", "max |impact(x(T)) - x(0)|"),
        ("dynamics residual", f"{report['dynamics_residual']:.1e}", "", "unactuated row of eq. (1), relative"),
        ("mid-step clearance", f"{report['mid_step_clearance']:.4f}", "m", f"required {spec.clearance:g}"),
        ("min normal force", f"{report['min_normal_force']:.1f}", "N", "single support"),
        ("max friction ratio", f"{report['max_friction_ratio']:.3f}", "", f"mu = {spec.mu:g}"),
        ("design time", "-" if t is None else f"{t:.1f}", "s", design_time_note),
    ]
    lines = [f"gait: {source}"]
    lines += [f"  {name:<21s} {value:>9s} {unit:<4s} {note}".rstrip() for name, value, unit, note in rows]
    viol = report.get("violations", [])
    lines.append(f"  {'violations':<21s} {'none' if not viol else len(viol):>9}")
    lines += [f"    - {v}" for v in viol]
    return "\n".join(lines)


def run(args) -> int:
    from ..gait import Gait
    from ..gait_design import check_gait, design_gait
    from ..robots import load_robot

    design = not (args.no_design or args.input)
    robot = load_robot(args.robot, mu=args.mu)
    if design:
        spec = _spec_from_args(args)
        import contextlib

        from ..studies import executor_or_pool

        # the finite-difference Jacobian's shifted problems, split over the workers
        with executor_or_pool(None, args.workers) if args.workers > 1 else contextlib.nullcontext() as pool:
            result = design_gait(robot, spec, progress=True, executor=pool, workers=args.workers)
        gait, report = result.gait, result.report
        source = f"designed for {robot.name} (SLSQP {report['slsqp_iterations']} iterations)"
    else:
        gait = Gait.load(args.input, robot, allow_mismatch=args.allow_mismatch) if args.input else Gait.default(robot)
        spec = _recorded_spec(gait, args)
        report = check_gait(gait, spec)
        report["design_time_s"] = gait.info.get("report", {}).get("design_time_s")
        source = f"loaded from {args.input}" if args.input else f"the gait shipped for {robot.name}"
    output = args.output or ("gait.json" if design else None)
    if output:
        print(f"gait written to {gait.save(output)}")
    print(gait_table(report, spec, source, "" if design else "as recorded in the gait file"))
    if not args.no_figures:
        from ..plotting import plot_gait

        paths = plot_gait(gait, args.figures, mu=spec.mu, clearance=spec.clearance)
        print(f"{len(paths)} figures written to {args.figures}/")
    return 0


def add_parser(sub) -> None:
    g = sub.add_parser(
        "gait",
        help="design a periodic gait (or check the shipped one), print a summary, write the gait file and figures",
        description="Design a minimum-torque periodic gait (biped_oc.gait_design), save it as JSON, print a "
        "summary and write figures. With --no-design or --input, check and plot an existing gait "
        "(the request recorded in the file is used for the checks). Exit status 2 when the design fails.",
    )
    add_robot(g)
    g.add_argument("--speed", type=positive_float, default=0.6, help="average walking speed [m/s] (default 0.6)")
    g.add_argument("--step-length", type=positive_float, default=0.35, help="step length [m] (default 0.35)")
    g.add_argument("--degree", type=positive_int, default=5, help="Bezier degree of the actuated joints, >= 5 (default 5)")
    g.add_argument("--mu", type=nonnegative_float, default=0.7, help="friction coefficient (default 0.7)")
    g.add_argument("--torque-limit", type=positive_float, default=None,
                   help="|u_i| bound [N m] (default 60 with the margins, 150 with --no-margins)")
    g.add_argument("--no-margins", action="store_true",
                   help="the plain request (clearance at mid-step only, no impact margins over a band of "
                   "landing times); default: the request of the shipped gaits, GaitSpec.robust")
    g.add_argument("--clearance", type=nonnegative_float, default=0.03,
                   help="swing-foot height at mid-step, minimum [m] (default 0.03)")
    g.add_argument("--nodes", type=positive_int, default=200, help="RK4 nodes of the shooting (default 200)")
    g.add_argument("--workers", type=positive_int, default=2,
                   help="processes for the finite-difference Jacobian (default 2; 1: this process only)")
    g.add_argument("--output", metavar="FILE", help="gait file to write (default gait.json when designing; "
                   "with --no-design/--input nothing is written unless given)")
    g.add_argument("--figures", metavar="DIR", default=DEFAULT_FIGURES,
                   help=f"folder of the PNG figures (default {DEFAULT_FIGURES})")
    g.add_argument("--no-figures", action="store_true", help="write no figures")
    g.add_argument("--no-design", action="store_true", help="do not design: check and plot the gait shipped for the robot")
    g.add_argument("--input", metavar="FILE", help="do not design: check and plot this gait file (implies --no-design)")
    g.add_argument("--allow-mismatch", action="store_true", help="accept a gait file recorded for another robot")
    g.set_defaults(func=run)
