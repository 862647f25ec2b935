"""``biped-oc reproduce``: Section IV from scratch in one resumable report."""

from __future__ import annotations

import dataclasses
import sys
from pathlib import Path

from .common import add_executor, add_robot, executor


def run(args) -> int:
    from ..exceptions import StateError
    from ..reproduce import Plan, Reproduction
    from ..robots import load_robot

    robot = load_robot(args.robot)
    out = Path(args.out) if args.out else Path("results/reproduce") / robot.name
    with executor(args) as ex:
        if args.quick and args.full:
            raise StateError("--quick and --full are two sizes of the run: give one")
        plan = Plan.quick() if args.quick else Plan.full() if args.full else Plan()
        if args.basin_grid is not None:
            if args.basin_grid < 2:
                raise StateError(f"--basin-grid must be at least 2 points a side, got {args.basin_grid}")
            plan = dataclasses.replace(plan, grid=args.basin_grid)
        overview = args.out is None  # the default layout results/reproduce/<robot>/ gets an index of robots
        Reproduction(out, plan, ex, robot=robot, workers=args.workers, fresh=args.fresh, overview=overview,
                     log=lambda m: print(m, file=sys.stderr, flush=True)).run()
    print(f"open {out / 'index.html'}" + (f" (all robots: {out.parent / 'index.html'})" if overview else ""))
    return 0


def add_parser(sub) -> None:
    p = sub.add_parser("reproduce", help="the whole chain from scratch: gait, optimizations, walks, basins, ramps, report",
                       description="Design the gait, run the two-step optimization with the paper's, the robust and "
                                   "the physical objective (time and state phase), the Fig. 2-4 experiments and the "
                                   "basin maps in the ideal and the physical world, the sampled-loop and drawn-robot "
                                   "studies, and write a report folder. A rerun resumes the finished stages.")
    add_robot(p)
    p.add_argument("--out", default=None, help="report folder (default results/reproduce/<robot>)")
    p.add_argument("--quick", action="store_true", help="a reduced run (CI)")
    p.add_argument("--full", action="store_true",
                   help="the larger run: the gait designed from scratch, the robot and CLF-QP families searched "
                        "again, every design walked, 100 drawn robots in every loop variant, s* to 0.1 (hours on 2 cores)")
    p.add_argument("--fresh", action="store_true", help="recompute every stage (default: resume finished stages)")
    p.add_argument("--basin-grid", type=int, default=None, metavar="N",
                   help="a finer basin map: N x N initial errors (default 3, --full 7; the basins stage is recomputed)")
    add_executor(p, "run walks and evaluations")
    p.set_defaults(func=run)
    d = sub.add_parser("docs-results", help="a documentation page of a reproduction's measured tables, from its results.json",
                       description="Write the generated blocks of a Markdown results page (gait, tables A-E, the run's "
                                   "stage times and versions) from a reproduction's results.json; the hand-written "
                                   "text between the blocks is kept. A page that does not exist is made.")
    d.add_argument("results", help="results.json of a reproduction (e.g. results/reproduce/paper/results.json)")
    d.add_argument("-o", "--out", required=True, help="the Markdown page (e.g. docs/results/paper.md)")
    d.add_argument("--title", default=None, help="title of a new page")
    d.add_argument("--only", nargs="+", metavar="BLOCK", default=None,
                   help="rewrite only these blocks (e.g. table-f), keeping the others as they are")
    d.set_defaults(func=run_docs_results)


def run_docs_results(args) -> int:
    from ..report import write_results_page

    print(write_results_page(args.results, args.out, args.title, args.only))
    return 0
