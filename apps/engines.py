"""Study: the shipped designs in this library's physical world and in MuJoCo, side by side.

For one robot and every shipped design family (or ``--design a,b``), both cases, in both engines,
with the same loop (the controller at 1 kHz with one tick of delay, on the exact state; the
physical world: unilateral contact with mu 0.7, |u| <= 100 N m) and the same checks:

* the walk from the orbit (15 steps): the last ten steps' mean speed and length, MuJoCo's
  against this library's (target: within 2 %), and the spread of its last five step speeds;
* the Fig. 2 walk (15 steps from the Fig. 2 errors): walked or where and why it fell, its peak
  torque [N m] and least normal force [N] (of 5 ms means: :data:`WINDOW`);
* s* (the largest multiple of the Fig. 2 errors that walks 15 steps and settles, its last five
  step speeds within 6 % of their mean: :data:`SETTLE`);
* the four ramps of Fig. 4 from the orbit (a COM push of +-0.5 N per step, a slope of +-1 degree
  per step, up to 40 steps): the value at the fall or "no fall";

and the real-time factor of a 15-step walk in each engine, measured in the same run. It prints a
Markdown table, the targets (MuJoCo's s* and ramps >= 0.8 x this library's), writes the
measurements as JSON (``--json``, atomically, with the versions) and a figure of one walk's step
speeds and lengths in both engines (``--figure``). Every walk is a task of one process pool.

Run: ``python apps/engines.py [--robot paper] [--design default] [--workers 2] [--json F [--resume]] [--figure F.png]``
"""

from __future__ import annotations

import argparse
import functools
import json
import sys
import time
from concurrent.futures import ProcessPoolExecutor
from dataclasses import replace
from pathlib import Path

import numpy as np

from biped_oc.context import Context
from biped_oc.io import versions, write_json_atomic
from biped_oc.reproduce import RAMPS
from biped_oc.simulation import Loop, World, simulate
from biped_oc.studies import E_Q, E_V, RampJob, WalkOptions, bounded_map, ramp, run_concurrently, s_star

ENGINES = ("biped_oc", "mujoco")
LABELS = {"biped_oc": "this library (rigid impacts)", "mujoco": "MuJoCo (soft contact)"}
SKIP = ("robot",)  # the same design as "default"
RAMP_STEPS = 40
WINDOW = 5
"""The least normal force is that of 5-tick (5 ms) means: MuJoCo's stance foot loses contact for
a MuJoCo step now and then (its soft contact rattles at a penetration of hundredths of a mm),
which a raw minimum would report as 0 N."""
MEAN = 10
"""The orbit's speed and step length: the mean of the walk's last 10 steps (MuJoCo's jitter)."""


def walk_summary(controller, scale: float, steps: int, options: WalkOptions) -> dict:
    """Worker: one walk from ``scale`` times the Fig. 2 errors; its step speeds and lengths, where
    and why it fell, peak torque, least normal force, and its wall time [s]."""
    q0, v0, _ = controller.gait.evaluate(0.0)
    t0 = time.perf_counter()
    res = simulate(controller, q0 + scale * E_Q, v0 + scale * E_V, steps=steps, **options.kwargs())
    wall = time.perf_counter() - t0
    Fn = res.F[:, 1]
    smooth = np.convolve(Fn, np.ones(WINDOW) / WINDOW, mode="valid") if Fn.size >= WINDOW else Fn
    return {"scale": scale, "fell": res.fell, "fall_reason": res.fall_reason, "steps": len(res.steps),
            "speeds": res.speeds().tolist(), "lengths": [s.step_length for s in res.steps],
            "peak_torque": res.peak_torque, "min_normal_force": float(smooth.min()) if smooth.size else None,
            "contact_dropouts": float(np.mean(Fn <= 0)) if Fn.size else None,
            "simulated_s": float(res.t[-1] - res.t[0]) if res.t.size else 0.0, "wall_s": wall}


SETTLE = 0.06
"""s* here: a walk succeeds when it walks 15 steps and its last 5 step speeds lie within 6 % of
their mean, in both engines (MuJoCo's soft landings make its step speeds jitter by 2-5 % from
step to step, where this library's sampled loop jitters by 0.5 %: with the 2 % of the other
studies no MuJoCo walk would settle, not even one from the orbit)."""


def _options(engine: str) -> WalkOptions:
    return WalkOptions(world=World.physical(), loop=Loop.sampled(1000.0, 1), engine=engine, start_tolerance=0.1,
                       settle_spread=SETTLE)


def measure(c, ex, args) -> dict:
    """Both engines' measures of one controller (s* searches side by side, walks and ramps as tasks)."""
    out = {}
    for engine in ENGINES:
        opts = _options(engine)
        walks = list(ex.map(functools.partial(walk_summary, c, steps=args.steps, options=opts), (0.0, 1.0)))
        jobs = [RampJob(c, kind, rate, args.ramp_steps, replace(opts, start_tolerance=0.03)) for kind, rate in RAMPS]
        ramps = bounded_map(ex, ramp, jobs, args.workers)
        out[engine] = {"orbit": walks[0], "fig2": walks[1], "ramps": [r.to_dict() for r in ramps]}
    basins = run_concurrently([functools.partial(s_star, c, ex, s_max=args.s_max, tol=args.tol, options=_options(e),
                                                 steps=args.steps, workers=args.workers) for e in ENGINES], ex)
    for e, b in zip(ENGINES, basins):
        out[e]["s_star"] = b.to_dict()
    return out


def aliases(ctx, names) -> dict:
    """``{name: earlier name}`` for the designs of ``names`` that are another's under a second name
    (the same matrices, gains, correction, controller and phase in both cases): measured once."""
    def key(name):
        out = []
        for case in (1, 2):
            d = ctx.design(case, name).to_dict()
            out.append(json.dumps({k: v for k, v in d.items() if k not in ("name", "record")}, sort_keys=True))
        return tuple(out)

    seen, out = {}, {}
    for n in names:
        k = key(n)
        if k in seen:
            out[n] = seen[k]
        else:
            seen[k] = n
    return out


def _tail_mean(walk: dict, key: str) -> float:
    """The mean of a walk's last :data:`MEAN` step speeds or lengths (0 if it made no step)."""
    return float(np.mean(walk[key][-MEAN:])) if walk[key] else 0.0


def _ramp_value(r: dict) -> str:
    if not r["fell"]:
        return "no fall"
    v = r["value_at_fall"]
    return f"{np.degrees(v):+.0f} deg" if r["kind"] == "slope" else f"{v:+.1f} N"


def _ratio(a, b):
    return None if not b else a / b


def rows(results: dict) -> list[str]:
    """The Markdown table of the measurements (one row per design, case and engine)."""
    ramp_names = [f"{k} {'+' if r > 0 else '-'}" for k, r in RAMPS]
    head = ("| design | case | engine | orbit speed [m/s] (vs biped_oc) | orbit step [m] | step speed spread | Fig. 2 "
            "walk | peak |u| [N m] | least F_n [N] | s* | " + " | ".join(ramp_names) + " |")
    out = [head, "|---" * (10 + len(RAMPS)) + "|"]
    for key, m in results.items():
        name, case = key.rsplit("_case", 1)
        base = m["biped_oc"]["orbit"]
        for e in ENGINES:
            o, w = m[e]["orbit"], m[e]["fig2"]
            v, L, vb = _tail_mean(o, "speeds"), _tail_mean(o, "lengths"), _tail_mean(base, "speeds")
            rel = "" if e == "biped_oc" or not vb else f" ({100 * (v / vb - 1):+.1f} %)"
            walk = f"walked {w['steps']}" if not w["fell"] else f"fell after {w['steps']}: {w['fall_reason']}"
            nf = "-" if w["min_normal_force"] is None else f"{w['min_normal_force']:.0f}"
            sp = np.array(o["speeds"][-5:])
            spread = f"{100 * (sp.max() - sp.min()) / sp.mean():.1f} %" if sp.size else "-"
            out.append(f"| `{name}` | {case} | {e} | {v:.3f}{rel} | {L:.3f} | {spread} | {walk} | {w['peak_torque']:.0f} | {nf} | "
                       f"{m[e]['s_star']['s_star']:.2f} | " + " | ".join(_ramp_value(r) for r in m[e]["ramps"]) + " |")
    return out


def targets(results: dict) -> list[str]:
    """The issue's targets, checked on the measurements."""
    lines = []
    for key, m in results.items():
        a, b = m["biped_oc"], m["mujoco"]
        checks = []
        for what in ("speeds", "lengths"):
            x, y = _tail_mean(b["orbit"], what), _tail_mean(a["orbit"], what)
            checks.append(f"orbit {what[:-1]} {100 * (x / y - 1):+.1f} %" if y else f"orbit {what}: -")
        checks.append("Fig. 2 walk " + ("ok" if not b["fig2"]["fell"] else "FELL"))
        sa, sb = a["s_star"]["s_star"], b["s_star"]["s_star"]
        checks.append(f"s* {sb:.2f} / {sa:.2f}" + (" ok" if sb >= 0.8 * sa else " BELOW 0.8x"))
        for ra, rb in zip(a["ramps"], b["ramps"]):
            name = f"{ra['kind']} {'+' if ra['rate'] > 0 else '-'}"
            if rb["steps"] < 0.8 * ra["steps"]:
                checks.append(f"{name} {rb['steps']}/{ra['steps']} steps BELOW 0.8x")
        lines.append(f"{key}: " + "; ".join(checks))
    return lines


def main(argv=None) -> int:
    p = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    p.add_argument("--robot", default="paper")
    p.add_argument("--design", default=None, help="designs separated by commas (default: every shipped family)")
    p.add_argument("--workers", type=int, default=2)
    p.add_argument("--case", type=int, nargs="+", choices=(1, 2), default=[1, 2], help="output cases (default both)")
    p.add_argument("--steps", type=int, default=15, help="steps of the walks and of s* (default 15)")
    p.add_argument("--ramp-steps", type=int, default=RAMP_STEPS, help=f"most steps of a ramp (default {RAMP_STEPS})")
    p.add_argument("--s-max", type=float, default=6.0, help="s*: the largest multiple tried (default 6)")
    p.add_argument("--tol", type=float, default=0.1, help="s*: bracket width (default 0.1)")
    p.add_argument("--json", metavar="FILE", help="write the measurements to FILE")
    p.add_argument("--resume", action="store_true", help="keep the designs already measured in --json FILE")
    p.add_argument("--figure", metavar="PNG", help="the default design's Case 2 orbit walk in both engines")
    args = p.parse_args(argv)
    ctx = Context.load(args.robot)
    have = ctx.designs.names()
    names = ([d.strip() for d in args.design.split(",")] if args.design else [n for n in have if n not in SKIP])
    missing = [n for n in names if n not in have]
    if missing:
        p.error(f"{ctx.robot.name!r} has no designs {missing}; it has: {', '.join(have)}")
    same = aliases(ctx, names)
    out = {"robot": ctx.robot.identity(), "loop": Loop.sampled(1000.0, 1).to_dict(),
           "world": World.physical().to_dict(), "versions": versions(), "aliases": same, "results": {}}
    if args.resume and args.json and Path(args.json).is_file():  # what an earlier run measured is kept
        old = json.loads(Path(args.json).read_text())
        if old.get("robot") == out["robot"]:
            out["results"] = {k: v for k, v in old["results"].items() if k.rsplit("_case", 1)[0] not in same}
    t0 = time.perf_counter()
    with ProcessPoolExecutor(args.workers) as ex:
        for name in (n for n in names if n not in same):
            for case in args.case:
                key = f"{name}_case{case}"
                if key in out["results"]:
                    continue
                t1 = time.perf_counter()
                out["results"][key] = measure(ctx.controller(case, name), ex, args)
                print(f"{key}: {time.perf_counter() - t1:.0f} s", file=sys.stderr, flush=True)
                if args.json:  # what is measured is kept
                    write_json_atomic(args.json, out)
    print(f"{ctx.robot.name}: " + "; ".join(f"{e}: {_options(e).label()}" for e in ENGINES))
    print("\n".join(rows(out["results"])))
    if same:
        print("\n" + "; ".join(f"`{a}` is `{b}`" for a, b in same.items()) + " (measured once)")
    print()
    print("\n".join(targets(out["results"])))
    orbits = {e: [m[e]["orbit"] for m in out["results"].values()] for e in ENGINES}
    rt = {e: sum(w["simulated_s"] for w in ws) / sum(w["wall_s"] for w in ws) for e, ws in orbits.items()}
    out["real_time_factor"] = rt
    print(f"\nreal-time factor of the 15-step walks from the orbit (on a pool worker): "
          + ", ".join(f"{e} {f:.1f}x" for e, f in rt.items()) + f"; MuJoCo / this library {rt['mujoco'] / rt['biped_oc']:.2f}")
    print(f"{time.perf_counter() - t0:.0f} s on {args.workers} workers")
    if args.json:
        write_json_atomic(args.json, out)
    if args.figure:
        from biped_oc.plotting import figure_engine_steps, save_figures

        key = "default_case2" if "default_case2" in out["results"] else next(iter(out["results"]))
        m = out["results"][key]
        fig = figure_engine_steps({LABELS[e]: m[e]["orbit"] for e in ENGINES}, ctx.gait,
                                  f"{ctx.robot.name}, {key}: from the orbit, physical world, 1 kHz with one tick of delay on the exact "
                                  "state, the exact model")
        path = Path(args.figure)
        save_figures({path.stem: fig}, path.parent)
    return 0


if __name__ == "__main__":
    sys.exit(main())
