"""``biped-oc stability``: the monodromy eigenvalues and the criterion (A1)-(A3) of a design."""

from __future__ import annotations

import json

from .common import add_cases, add_context, context, controller, positive_float, positive_int


def complex_text(z: complex, digits: int = 6) -> str:
    """A complex number as text; the imaginary part is shown whenever it is not exactly zero."""
    z = complex(z)
    return f"{z.real:+.{digits}g}{z.imag:+.{digits}g}j" if z.imag != 0 else f"{z.real:+.{digits}g}"


def run(args) -> int:
    from ..io import to_jsonable
    from ..stability import monodromy

    report = {}
    ctx = context(args)
    for case in args.case:
        c = controller(args, ctx, case)
        m = monodromy(c, args.intervals)
        report[f"case{case}"] = {"design": c.design.to_dict(), **m.to_dict()}
        if not args.json:
            print(f"== Case {case} ({c.design.label}), K_p = {c.Kp[0]:g}, {args.intervals} Radau steps, "
                  f"robot {ctx.robot.name}, gait {ctx.gait.digest()[:12]}")
            print(f"{'#':>3} {'|monodromy eig|':>16} {'monodromy eigenvalue':>28} {'|step-map eig|':>15}")
            for i in range(len(m.eigenvalues)):
                se = m.step_eigenvalues[i] if i < len(m.step_eigenvalues) else None
                print(f"{i:3d} {abs(m.eigenvalues[i]):16.6g} {complex_text(m.eigenvalues[i]):>28} "
                      f"{'' if se is None else f'{abs(se):15.6g}'}")
            print(f"lambda_s = {m.lambda_s:.6g} (largest |eig| of the step map = 2nd largest of the monodromy)")
            print(f"A1 transversality: dpsi/dt = {m.a1:.4g} m/s -> {'ok' if m.a1_ok else 'FAILS'}")
            print(f"A2 no rebound/slip: {'ok' if m.a2_ok else 'FAILS: ' + '; '.join(m.a2_violations)}")
            print(f"A3 one unit eigenvalue (|1 - eig| = {m.unit_distance:.2e}), others inside: {'ok' if m.a3_ok else 'FAILS'}")
            print(f"decoupling matrix condition along the orbit: max {m.decoupling_cond:.4g}")
            print(f"orbitally stable: {m.stable}\n")
    if args.json:
        print(json.dumps(to_jsonable(report), indent=1))
    return 0 if all(r["stable"] for r in report.values()) else 1


def add_parser(sub) -> None:
    p = sub.add_parser("stability", help="monodromy eigenvalues and the criterion (A1)-(A3) of a design",
                       description="The monodromy matrix of the variational equations (21) along the gait, its "
                                   "eigenvalues, lambda_s and the criterion (A1)-(A3). Exit status 1 when a case "
                                   "is not orbitally stable.")
    add_context(p)
    add_cases(p)
    p.add_argument("--kp", type=positive_float, default=None, help="override the design's K_p")
    p.add_argument("--intervals", type=positive_int, default=160, help="Radau IIA steps over one step (default 160)")
    p.add_argument("--json", action="store_true", help="print JSON instead of tables")
    p.set_defaults(func=run)
