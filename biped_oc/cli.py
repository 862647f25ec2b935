"""``biped-oc``: the command-line entry point (thin: parsing, progress, files).

Each subcommand imports its module lazily so that ``biped-oc --help`` is fast.
"""

from __future__ import annotations

import argparse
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


def _spec_from_args(args):
    from .gait_design import GaitSpec

    return GaitSpec(
        speed=args.speed, step_length=args.step_length, degree=args.degree, mu=args.mu,
        torque_limit=args.torque_limit, clearance=args.clearance, nodes=args.nodes,
    )


def _recorded_spec(gait, args):
    """The request a gait file records (``info['spec']``), else the one on the command line."""
    from dataclasses import fields

    from .gait_design import GaitSpec

    recorded = gait.info.get("spec") if isinstance(gait.info, dict) else None
    if not isinstance(recorded, dict):
        return _spec_from_args(args)
    names = {f.name for f in fields(GaitSpec)}
    return GaitSpec(**{k: v for k, v in recorded.items() if k in names})


def _gait_table(report: dict, spec, source: str, design_time_note: str = "") -> str:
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


def _gait(args) -> int:
    from .exceptions import BipedOCError
    from .gait import Gait
    from .gait_design import check_gait, design_gait
    from .model import Biped

    design = not (args.no_design or args.input)
    try:
        if design:
            spec = _spec_from_args(args)
            result = design_gait(Biped.default(mu=args.mu), spec, progress=True)
            gait, report = result.gait, result.report
            source = f"designed (SLSQP {report['slsqp_iterations']} iterations)"
        else:
            gait = Gait.load(args.input) if args.input else Gait.default()
            spec = _recorded_spec(gait, args)
            report = check_gait(gait, spec)
            report["design_time_s"] = gait.info.get("report", {}).get("design_time_s")
            source = f"loaded from {args.input}" if args.input else "the shipped default gait"
    except BipedOCError as exc:
        print(f"biped-oc gait: error: {exc}", file=sys.stderr)
        return 2
    output = args.output or ("gait.json" if design else None)
    if output:
        print(f"gait written to {gait.save(output)}")
    print(_gait_table(report, spec, source, "" if design else "as recorded in the gait file"))
    if args.figures:
        from .plotting import plot_gait

        for path in plot_gait(gait, args.figures, mu=spec.mu, clearance=spec.clearance):
            print(f"figure written to {path}")
    return 0


def _add_gait_parser(sub) -> None:
    g = sub.add_parser(
        "gait",
        help="design a periodic gait (or check the shipped one), print a summary, write the gait file and figures",
        description="Design a minimum-torque periodic gait (biped_oc.gait_design), save it as JSON, print a "
        "summary and write figures. With --no-design or --input, check and plot an existing gait "
        "(the request recorded in the file is used for the checks). Exit code 2 when the design fails.",
    )
    g.add_argument("--speed", type=float, default=0.6, help="average walking speed [m/s] (default 0.6)")
    g.add_argument("--step-length", type=float, default=0.35, help="step length [m] (default 0.35)")
    g.add_argument("--degree", type=int, default=5, help="Bezier degree of the actuated joints, >= 5 (default 5)")
    g.add_argument("--mu", type=float, default=0.7, help="friction coefficient (default 0.7)")
    g.add_argument("--torque-limit", type=float, default=150.0, help="|u_i| bound [N m] (default 150)")
    g.add_argument("--clearance", type=float, default=0.03, help="swing-foot height at mid-step, minimum [m] (default 0.03)")
    g.add_argument("--nodes", type=int, default=200, help="RK4 nodes of the shooting (default 200)")
    g.add_argument("--output", metavar="FILE", help="gait file to write (default gait.json when designing; "
                   "with --no-design/--input nothing is written unless given)")
    g.add_argument("--figures", metavar="DIR", help="write the PNG figures into DIR")
    g.add_argument("--no-design", action="store_true", help="do not design: use the shipped default gait")
    g.add_argument("--input", metavar="FILE", help="do not design: use this gait file (implies --no-design)")
    g.set_defaults(func=_gait)


def _animate(args) -> int:
    import time
    from pathlib import Path

    from .exceptions import BipedOCError
    from .gait import Gait
    from .viz import Player

    path = Path(args.file) if args.file else None
    try:
        if path is None or path.suffix.lower() == ".json":  # a gait: the default one or a gait file
            result, gait = None, (Gait.default() if path is None else Gait.load(path))
        else:
            from .simulation import load_result

            result, gait = load_result(path), (Gait.default() if args.ghost else None)
            if gait is not None and result.settings.get("gait", gait.digest()) != gait.digest():
                print("warning: the result was simulated with another gait than the default one: no ghost", file=sys.stderr)
                gait = None
        kw = dict(speed=args.speed, fps=args.fps, loop=args.loop, ghost=args.ghost and gait is not None)
        with Player(None if gait is None else gait.robot, camera=args.camera) as player:
            if result is None:
                pb = player.play_gait(gait, 6 if args.steps is None else args.steps, **kw)
            else:
                pb = player.play_result(result, gait=gait, steps=args.steps, **kw)
            print(f"{pb.label}: {pb.duration:.3g} s simulated, {pb.duration / args.speed:.3g} s at speed {args.speed:g}")
            if args.html:
                print(f"wrote {player.export_html(args.html)}")
                return 0
            try:
                print(f"meshcat viewer: {player.url}  (Ctrl-C to stop)", flush=True)
                end = time.monotonic() + (float("inf") if args.duration is None else args.duration)
                while time.monotonic() < end:  # short sleeps: SIGINT may land in a zmq thread
                    time.sleep(min(0.2, max(end - time.monotonic(), 0.0)))
            except KeyboardInterrupt:
                pass
    except (BipedOCError, OSError) as exc:
        print(f"biped-oc animate: error: {exc}", file=sys.stderr)
        return 2
    return 0


def build_parser() -> argparse.ArgumentParser:
    p = argparse.ArgumentParser(prog="biped-oc", description=__doc__)
    sub = p.add_subparsers(dest="command", required=True)
    d = sub.add_parser("demo", help="print the model at one state: mass matrix, bias, points, impact")
    d.set_defaults(func=_demo)
    a = sub.add_parser("animate", help="play the default gait or a saved simulation (.npz) in meshcat (browser)")
    a.add_argument("file", nargs="?",
                   help="simulation result (.npz from SimulationResult.save) or gait (.json); default: the default gait")
    a.add_argument("--steps", type=int, default=None, help="steps to show (gait: default 6; result: default all)")
    a.add_argument("--speed", type=float, default=1.0, help="playback speed, 1 = real time (default 1)")
    a.add_argument("--fps", type=float, default=30.0, help="frames per second (default 30)")
    a.add_argument("--ghost", action="store_true", help="also draw the desired gait, semi-transparent")
    a.add_argument("--camera", choices=("follow", "fixed"), default="follow",
                   help="camera follows the robot (default) or frames the whole walk")
    a.add_argument("--loop", action="store_true", help="repeat the animation")
    a.add_argument("--html", metavar="OUT.html", help="write a self-contained HTML animation and exit")
    a.add_argument("--duration", type=float, default=None, metavar="SECONDS", help="live mode: stop after this many seconds")
    a.set_defaults(func=_animate)
    _add_gait_parser(sub)
    from .cli_walk import add_simulate_parser, add_stability_parser

    add_simulate_parser(sub)
    add_stability_parser(sub)
    from .cli_optimize import add_optimize_parser, add_reproduce_parser

    add_optimize_parser(sub)
    add_reproduce_parser(sub)
    from .bench import add_bench_parser  # numpy only at import

    add_bench_parser(sub)
    return p


def main(argv=None) -> int:
    args = build_parser().parse_args(argv)
    return int(args.func(args) or 0)


if __name__ == "__main__":  # pragma: no cover
    sys.exit(main())
