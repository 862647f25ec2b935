"""``biped-oc bench``: timings of the monodromy against finite differences, of the integrators,
of 15-step walks (real-time factor and accuracy) and of one s* evaluation, each against a baseline
measured in the same run.

The measurements run single-threaded on one core: unless BLAS/OpenMP are already limited
to one thread, the command re-runs itself in a child process with ``OMP_NUM_THREADS=1``
(and the OpenBLAS/MKL variables), because they are read when numpy is imported.
"""

from __future__ import annotations

import subprocess
import sys

from .common import add_context, context, controller, positive_int


def run(args) -> int:
    from .. import bench

    env = bench.single_threaded_env()
    if env is not None:
        argv = (["bench", "--case", str(args.case), "--repeats", str(args.repeats), "--robot", args.robot,
                 "--design", args.design] + ["--gait", args.gait] * bool(args.gait) + ["--json"] * args.json
                + ["--quick"] * args.quick + ["--allow-mismatch"] * args.allow_mismatch)
        return subprocess.call([sys.executable, "-m", "biped_oc.cli", *argv], env=env)
    ctx = context(args)
    c = controller(args, ctx, args.case)
    result = bench.run(c, args.repeats, args.quick, log=lambda m: print(m, file=sys.stderr, flush=True), ctx=ctx)
    print(bench.format_json(result) if args.json else bench.format_table(result))
    return 0


def add_parser(sub) -> None:
    b = sub.add_parser("bench", help="time the monodromy against finite differences of the simulation, "
                       "the simulation's integrators, walks and one s* evaluation",
                       description=__doc__.split("\n\n")[0])
    add_context(b)
    b.add_argument("--case", type=int, choices=(1, 2), default=2,
                   help="output case of the stability and one-step integrator parts (default 2; the walks "
                        "cover both cases with the 'paper' (ideal) and 'physical' designs, s* Case 2 with 'physical')")
    b.add_argument("--json", action="store_true", help="print one JSON object instead of the table")
    b.add_argument("--repeats", type=positive_int, default=5,
                   help="timing repeats, median (default 5; the integrators and the walks use at most 3, s* one)")
    b.add_argument("--quick", action="store_true",
                   help="cheaper finite differences (rtol 1e-9, less accurate), one run per integrator and walk, "
                        "1-step walks and a coarse s* (< 1 min; full mode ~4 min)")
    b.set_defaults(func=run)
