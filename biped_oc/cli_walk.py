"""``biped-oc simulate`` and ``biped-oc stability`` (thin: parsing, progress, files)."""

from __future__ import annotations

import argparse
import json
import sys
from pathlib import Path



def _outputs_for(args, case: int):
    from .outputs import Outputs, default_outputs_path

    path = args.outputs or default_outputs_path()
    return Outputs.load(path, case, args.which)


def _robot_and_gait(args):
    """The robot and the gait of the command (loaded once: a gait load integrates its zero dynamics)."""
    from .gait import Gait
    from .model import Biped

    robot = Biped.default()
    return robot, (Gait.load(args.gait, robot) if args.gait else Gait.default(robot))


def _controller(args, case: int, robot, gait):
    from .controller import Controller

    return Controller(robot, gait, _outputs_for(args, case), Kp=args.kp)


def _common(p) -> None:
    p.add_argument("--case", type=int, nargs="+", default=[1, 2], choices=[1, 2], help="output cases (default: 1 2)")
    p.add_argument("--outputs", help="JSON file of output matrices (default: the shipped biped_oc/data/outputs.json)")
    p.add_argument("--which", default="default", help="named set of matrices in the outputs file (default: default)")
    p.add_argument("--gait", help="gait JSON file (default: the shipped gait)")
    p.add_argument("--kp", type=float, default=40000.0, help="K_p (scalar, diag) [default 40000]")


# --------------------------------------------------------------------------- simulate
def _simulate(args) -> int:
    from tqdm import tqdm

    from .io import versions, write_json_atomic
    from .plotting import figure_walk_angles, figure_walk_outputs, figure_walk_steps, save_figures
    from .stability import monodromy
    from .studies import fig2_walk

    out = Path(args.out)
    results, lambdas, summary = {}, {}, {"settings": vars(args).copy(), "versions": versions(), "walks": {}}
    summary["settings"].pop("func", None)
    robot, gait = _robot_and_gait(args)
    for case in args.case:
        c = _controller(args, case, robot, gait)
        mono = monodromy(c)
        label = f"Case {case}"
        lambdas[label] = mono.lambda_s
        bar = tqdm(total=args.steps, desc=f"{label} walk (x{args.scale:g} Fig. 2 errors)", unit="step", file=sys.stderr)
        res, walk = fig2_walk(c, args.scale, args.steps, ground_checks=args.ground_checks, rtol=args.rtol,
                              callback=lambda rec: bar.update(1))
        bar.close()
        res.save(out / f"walk_case{case}.npz")
        results[label] = res
        summary["walks"][label] = {**walk.to_dict(), "lambda_s": mono.lambda_s, "outputs": c.outputs.to_dict(),
                                   "speeds": res.speeds().tolist()}
        status = f"FELL after {walk.steps} steps: {walk.fall_reason}" if walk.fell else f"walked {walk.steps} steps"
        print(f"{label}: lambda_s = {mono.lambda_s:.4f}; {status}; peak |u| = {walk.peak_torque:.4g} N m"
              + (f"; final speed {walk.final_speed:.4f} m/s, distance to orbit {walk.final_distance:.3g}" if walk.steps else ""))
    figs = {f"walk_angles_case{k[-1]}": figure_walk_angles(r, gait, f"{k}: joint angles vs desired gait")
            for k, r in results.items() if r.t.size}
    figs["walk_outputs"] = figure_walk_outputs({k: r for k, r in results.items() if r.t.size}, "Outputs y(t)")
    figs["walk_steps"] = figure_walk_steps(results, gait, f"Walk from {args.scale:g} x Fig. 2 errors", lambdas)
    paths = save_figures(figs, out)
    write_json_atomic(out / "summary.json", summary)
    print(f"wrote {len(paths)} figures, {len(results)} trajectories (.npz, play with `biped-oc animate FILE`) "
          f"and summary.json to {out}/")
    return 0


def add_simulate_parser(sub) -> None:
    p = sub.add_parser("simulate", help="the 15-step walk of Fig. 2 from initial errors, Case 1 and Case 2")
    _common(p)
    p.add_argument("--steps", type=int, default=15)
    p.add_argument("--scale", type=float, default=1.0, help="multiple s of the Fig. 2 initial errors (default 1)")
    p.add_argument("--ground-checks", action=argparse.BooleanOptionalAction, default=False,
                   help="fall on F_n <= 0 or leaving the friction cone (off by default, as in the paper)")
    p.add_argument("--rtol", type=float, default=1e-8)
    p.add_argument("--out", default="results/simulate", help="output folder (default results/simulate)")
    p.set_defaults(func=_simulate)


# --------------------------------------------------------------------------- stability
def _fmt(z: complex) -> str:
    return f"{z.real:+.6g}{z.imag:+.6g}j" if abs(z.imag) > 1e-12 else f"{z.real:+.6g}"


def _stability(args) -> int:
    from .io import _to_jsonable
    from .stability import monodromy

    report = {}
    robot, gait = _robot_and_gait(args)
    for case in args.case:
        c = _controller(args, case, robot, gait)
        m = monodromy(c, args.intervals)
        report[f"case{case}"] = {"outputs": c.outputs.to_dict(), **m.to_dict()}
        if not args.json:
            print(f"== Case {case} ({c.outputs.name or 'outputs'}), K_p = {c.Kp[0]:g}, {args.intervals} Radau steps")
            print(f"{'#':>3} {'|monodromy eig|':>16} {'monodromy eigenvalue':>28} {'|step-map eig|':>15}")
            for i in range(len(m.eigenvalues)):
                se = m.step_eigenvalues[i] if i < len(m.step_eigenvalues) else None
                print(f"{i:3d} {abs(m.eigenvalues[i]):16.6g} {_fmt(m.eigenvalues[i]):>28} "
                      f"{'' if se is None else f'{abs(se):15.6g}'}")
            print(f"lambda_s = {m.lambda_s:.6g} (largest |eig| of the step map = 2nd largest of the monodromy)")
            print(f"A1 transversality: dpsi/dt = {m.a1:.4g} m/s -> {'ok' if m.a1_ok else 'FAILS'}")
            print(f"A2 no rebound/slip: {'ok' if m.a2_ok else 'FAILS: ' + '; '.join(m.a2_violations)}")
            print(f"A3 one unit eigenvalue (|1 - eig| = {m.unit_distance:.2e}), others inside: {'ok' if m.a3_ok else 'FAILS'}")
            print(f"decoupling matrix condition along the orbit: max {m.decoupling_cond:.4g}")
            print(f"orbitally stable: {m.stable}\n")
    if args.json:
        print(json.dumps(_to_jsonable(report), indent=1))
    return 0 if all(r["stable"] for r in report.values()) else 1


def add_stability_parser(sub) -> None:
    p = sub.add_parser("stability", help="monodromy eigenvalues and the criterion (A1)-(A3) for given output matrices")
    _common(p)
    p.add_argument("--intervals", type=int, default=160, help="Radau IIA steps over one step (default 160)")
    p.add_argument("--json", action="store_true", help="print JSON instead of tables")
    p.set_defaults(func=_stability)
