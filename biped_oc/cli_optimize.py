"""``biped-oc optimize`` and ``biped-oc reproduce`` (thin CLI: parsing, executors, files)."""

from __future__ import annotations

import contextlib
import json
import sys
from pathlib import Path


def _add_executor_args(p, what: str) -> None:
    p.add_argument("--workers", type=int, default=2, help="local process pool size (default 2)")
    p.add_argument("--dask", metavar="ADDRESS", help=f"{what} on a dask.distributed cluster (scheduler address)")


@contextlib.contextmanager
def _executor(args):
    """The executor of ``--dask ADDRESS`` (closed afterwards), or None for the local process pool."""
    if not args.dask:
        yield None
        return
    try:
        from distributed import Client
    except ImportError as exc:  # pragma: no cover - depends on the extra
        raise SystemExit("--dask needs the optional extra: pip install 'biped-oc[dask]'") from exc
    with Client(args.dask) as client:
        print(f"using the dask cluster at {args.dask} ({len(client.scheduler_info()['workers'])} workers)", file=sys.stderr)
        yield client.get_executor()


def _optimize(args) -> int:
    from .io import write_json_atomic
    from .optimization import Settings, optimize
    from .outputs import Outputs

    out = Path(args.output)
    ckpt_dir = out.parent / (out.stem + ".checkpoints")
    results = {}
    with _executor(args) as ex:
        H_Tp = None
        if 2 in args.case and 1 not in args.case:
            H_Tp = (Outputs.load(args.h_tp_from, 1, args.objective) if args.h_tp_from else Outputs.default(1, args.objective)).H_Tp.tolist()
        for case in sorted(args.case):
            st = Settings(case=case, objective=args.objective, budget=args.budget[case - 1] if len(args.budget) > 1 else args.budget[0],
                          seed=args.seed, H_Tp=H_Tp if case == 2 else None)
            ckpt = None if args.no_checkpoint else ckpt_dir / f"case{case}_{args.objective}.json"
            if ckpt and not args.resume and ckpt.exists():
                ckpt.unlink()
            r = optimize(st, ex, checkpoint=ckpt, progress=True, workers=args.workers)
            results[f"case{case}"] = r.to_dict()
            b = r.best
            print(f"Case {case} ({args.objective}): lambda_s = {b['lambda_s']:.5g}, transient gain {b['gain']:.4g}, "
                  f"decoupling cond {b['cond']:.4g}" + (f", s* = {b['s_star']:.3g}" if "s_star" in b else "")
                  + f"  [{r.evaluations} evaluations, {r.elapsed_s:.0f} s]")
            if case == 1:
                H_Tp = r.outputs.H_Tp.tolist()
            doc = json.loads(out.read_text()) if out.exists() else {"format": "biped_oc.outputs/1"}
            doc.setdefault(args.objective, {})
            doc[args.objective].update({
                k: {"name": v["settings"]["objective"] + f" objective case {v['case']}", "H_Tp": v["H_Tp"], "H_Tv": v["H_Tv"],
                    "lambda_s": v["best"]["lambda_s"], "s_star": v["best"].get("s_star"), "run": v}
                for k, v in results.items()})
            write_json_atomic(out, doc)  # other objectives and cases already in the file are kept
    print(f"wrote {out} (load with Outputs.load(path, case, {args.objective!r}))")
    return 0


def add_optimize_parser(sub) -> None:
    p = sub.add_parser("optimize", help="the paper's two-step output optimization (Case 1 H_Tp, then Case 2 H_Tv)")
    p.add_argument("--objective", choices=["paper", "robust"], default="paper")
    p.add_argument("--case", type=int, nargs="+", choices=[1, 2], default=[1, 2])
    p.add_argument("--budget", type=int, nargs="+", default=[2000, 3000], help="evaluations (Case 1 [Case 2])")
    p.add_argument("--seed", type=int, default=1)
    _add_executor_args(p, "evaluate")
    p.add_argument("--h-tp-from", help="outputs file with the Case 1 H_Tp when only --case 2 is run")
    p.add_argument("--output", default="results/optimize/outputs.json")
    p.add_argument("--resume", action="store_true", help="continue from the checkpoints of an interrupted run")
    p.add_argument("--no-checkpoint", action="store_true")
    p.set_defaults(func=_optimize)


# --------------------------------------------------------------------------- reproduce
def _reproduce(args) -> int:
    from .reproduce import Plan, Reproduction

    with _executor(args) as ex:
        plan = Plan.quick() if args.quick else Plan()
        Reproduction(args.out, plan, ex, workers=args.workers, fresh=args.fresh,
                     log=lambda m: print(m, file=sys.stderr, flush=True)).run()
    print(f"open {Path(args.out) / 'index.html'}")
    return 0


def add_reproduce_parser(sub) -> None:
    p = sub.add_parser("reproduce", help="the whole chain from scratch: gait, both optimizations, walks, basins, ramps, report")
    p.add_argument("--out", default="results/reproduce", help="report folder (default results/reproduce)")
    p.add_argument("--quick", action="store_true", help="a reduced run (CI)")
    p.add_argument("--fresh", action="store_true", help="recompute every stage (default: resume finished stages)")
    _add_executor_args(p, "run walks and evaluations")
    p.set_defaults(func=_reproduce)
