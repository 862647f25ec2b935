"""Study: the shipped designs on ground that is not flat (biped_oc.terrain).

For one robot, the chosen design families (default: ``default`` and ``default_state``), both
cases, without and with the shipped gait library (``Controller.adaptive()``: each step's
reference picked for the slope and push read from the step before), in the physical world
(unilateral contact with mu 0.7, |u| <= 100 N m), the continuous loop (``--rate HZ``: a sampled
one) on the exact model, every walk from the orbit and blind (the controller knows only its
own state):

* the slope ramps of Fig. 4 (+-1 degree per step, up to 40 steps): the last slope walked through
  (a step's ground is a line through its stance foot);
* a single unexpected step up and a single step down of growing height (0.5-4 cm up, 1-8 cm
  down), at four edge positions spread over one step length after three nominal steps, 12 steps:
  the largest height walked through at every position (:func:`biped_oc.studies.step_limit`);
* rough ground: :meth:`Terrain.random(seed, 1.5 cm, 3 deg) <biped_oc.terrain.Terrain.random>`
  for 20 seeds, 100 steps: the share that walks them all (:func:`biped_oc.studies.rough_ground`);

with where and why each fell. It prints a Markdown table and the issue's targets (>= 8 deg both
ways, a step down of >= 4 cm and up of >= 2 cm, >= 90 % of the seeds), and writes the measurements
as JSON (``--json``, atomically after each design, with the versions; ``--resume`` keeps what an
earlier run measured). Every walk is a task of one process pool.

Run: ``python apps/terrain.py [--robot paper] [--design default,default_state] [--case 1 2]
[--library off on] [--set FIELD=VALUE ...] [--seeds 20] [--rough-steps 100] [--workers 2] [--json F [--resume]]
[--figure PNG]``
(paper robot, defaults: about 10 minutes on 2 cores).
"""

from __future__ import annotations

import argparse
import collections
import json
import sys
import time
from concurrent.futures import ProcessPoolExecutor
from pathlib import Path

import numpy as np

from biped_oc.context import Context
from biped_oc.exceptions import StateError
from biped_oc.io import versions, write_json_atomic
from biped_oc.simulation import Loop
from biped_oc.studies import (DEG, STEP_POSITIONS, TERRAIN_STEPS, RampJob, WalkOptions, bounded_map, ramp, rough_ground,
                              step_limit, step_positions, terrain_options)

UP = (0.5, 1.0, 1.5, 2.0, 2.5, 3.0, 4.0)
DOWN = (-1.0, -2.0, -3.0, -4.0, -5.0, -6.0, -8.0)
"""The heights of the single steps tried [cm], in order until the first fall at each position."""
RAMP_RATE = 1 * DEG
RAMP_STEPS = 40
LIBRARY_MODES = {"off": None, "on": {}, "trend": {"predict": "trend"}, "plain": {"schedule": None}}
"""The ``--library`` choices: the keyword arguments of ``Controller.adaptive`` (off: no library)."""
LIBRARY_MODES_VERSION = 2
"""Recorded in the study: ``on`` walks with the output schedule since version 2 (a file of an
earlier version is not resumed)."""
TARGETS = {"uphill": 8.0, "downhill": -8.0, "up": 0.02, "down": -0.04, "rough": 0.9}


def _options(rate: float | None = None, delay: int = 1) -> WalkOptions:
    """The terrain studies' options; the continuous loop, or a sampled one at ``rate`` [Hz] with ``delay`` ticks."""
    return terrain_options(None if rate is None else Loop.sampled(rate, delay))


def measure(c, ex, args) -> dict:
    """Every measure of one controller (its walks as tasks of the pool ``ex``)."""
    opts = _options(args.rate, args.delay)
    ramps = bounded_map(ex, ramp, [RampJob(c, "slope", s * RAMP_RATE, args.ramp_steps, opts) for s in (1, -1)],
                        args.workers)
    xs = step_positions(c.gait, args.positions)
    up = step_limit(c, [h / 100 for h in args.up], ex, positions=xs, steps=args.step_steps, options=opts)
    down = step_limit(c, [h / 100 for h in args.down], ex, positions=xs, steps=args.step_steps, options=opts)
    rough = rough_ground(c, range(args.seeds), ex, steps=args.rough_steps, options=opts)
    return {"ramps": [r.to_dict() for r in ramps], "step_up": up.to_dict(), "step_down": down.to_dict(),
            "rough": rough.to_dict()}


def _walked_slope(r: dict) -> float:
    """The last slope [deg] a ramp walked through (its value at the step before the fall)."""
    n = r["steps"]
    return float(np.degrees(r["values"][n - 1])) if n else 0.0


def _why(reason: str | None) -> str:
    """A fall reason, short (the table)."""
    if not reason:
        return "-"
    for key, short in (("A2", "A2 at landing"), ("tripped", "tripped on a riser"), ("scuffed", "scuff"),
                       ("time limit", "no landing"), ("friction", "slip"), ("normal ground force", "lift-off"),
                       ("hip too low", "collapse")):
        if key in reason:
            return short
    return reason[:30]


def _first_fall(limit: dict) -> str:
    """Why the first walk beyond the limit fell (the smallest height that did not walk)."""
    falls = sorted((w for w in limit["walks"] if not w["walked"]), key=lambda w: abs(w["height"]))
    return f"{_why(falls[0]['fall_reason'])} at {100 * falls[0]['height']:+.1f} cm" if falls else "no fall"


def rows(results: dict) -> list[str]:
    head = ("| design | case | gait library | uphill ramp [deg] | downhill ramp [deg] | step up [cm] | step down [cm] "
            "| rough ground (seeds walking) | falls on rough ground |")
    out = [head, "|---" * 9 + "|"]
    for key, m in results.items():
        name, case, lib = key.split("|")
        up, down = m["ramps"]
        rough = m["rough"]
        n = len(rough["walks"])
        why = collections.Counter(_why(w["fall_reason"]) for w in rough["walks"] if not w["walked"])
        steps = np.median([w["steps"] for w in rough["walks"]]) if n else 0
        out.append(
            f"| `{name}` | {case} | {lib} | {_walked_slope(up):+.0f} ({_why(up['fall_reason']) if up['fell'] else 'no fall'}) "
            f"| {_walked_slope(down):+.0f} ({_why(down['fall_reason']) if down['fell'] else 'no fall'}) "
            f"| {100 * m['step_up']['limit']:+.1f} ({_first_fall(m['step_up'])}) "
            f"| {100 * m['step_down']['limit']:+.1f} ({_first_fall(m['step_down'])}) "
            f"| {round(rough['share'] * n)}/{n} (median {steps:.0f} steps) "
            f"| {', '.join(f'{k} {v}' for k, v in why.most_common())} |")
    return out


def targets(results: dict) -> list[str]:
    lines = []
    for key, m in results.items():
        up, down = (_walked_slope(r) for r in m["ramps"])
        got = {"uphill": up, "downhill": down, "up": m["step_up"]["limit"], "down": m["step_down"]["limit"],
               "rough": m["rough"]["share"]}
        ok = [k for k, t in TARGETS.items() if abs(got[k]) >= abs(t) - 1e-12]
        lines.append(f"{key}: {len(ok)}/{len(TARGETS)} targets met" + (f" ({', '.join(ok)})" if ok else ""))
    return lines


def main(argv=None) -> int:
    p = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    p.add_argument("--robot", default="paper")
    p.add_argument("--design", default="default,default_state",
                   help="designs separated by commas: shipped names or design files (FILE.json[:NAME])")
    p.add_argument("--case", type=int, nargs="+", choices=(1, 2), default=[1, 2])
    p.add_argument("--library", nargs="+", choices=tuple(LIBRARY_MODES), default=["off", "on"],
                   help="walk without and/or with the shipped gait library: on (with the design's shipped output "
                        "schedule), trend (the same, the next slope predicted by the trend of the last two), plain "
                        "(the design's outputs on every reference) (default: off on)")
    p.add_argument("--set", nargs="+", default=[], metavar="FIELD=VALUE",
                   help="override design fields of every design walked (Kp=60, correction=0.3, extension=polynomial, "
                        "regulator=1.0): the measured effect of one knob")
    p.add_argument("--up", type=float, nargs="+", default=list(UP), metavar="CM", help="step-up heights tried [cm]")
    p.add_argument("--down", type=float, nargs="+", default=list(DOWN), metavar="CM", help="step-down heights tried [cm]")
    p.add_argument("--positions", type=int, default=STEP_POSITIONS, help="edge positions over a step length (default 4)")
    p.add_argument("--step-steps", type=int, default=TERRAIN_STEPS, help="steps of a walk over a single step (default 12)")
    p.add_argument("--rate", type=float, default=None, metavar="HZ",
                   help="walk in a sampled loop at this control rate (default: the continuous loop)")
    p.add_argument("--delay", type=int, default=1, help="with --rate: ticks of delay (default 1)")
    p.add_argument("--seeds", type=int, default=20, help="rough ground: seeds 0..N-1 (default 20)")
    p.add_argument("--rough-steps", type=int, default=100, help="rough ground: steps of each walk (default 100)")
    p.add_argument("--ramp-steps", type=int, default=RAMP_STEPS, help=f"most steps of a ramp (default {RAMP_STEPS})")
    p.add_argument("--workers", type=int, default=2)
    p.add_argument("--json", metavar="FILE", help="write the measurements to FILE")
    p.add_argument("--figure", metavar="PNG", help="the first design's last case on a step down of 1 and 3 cm, a step up "
                                                   "of 1.5 cm and rough ground (seed 2): terrain, swing foot, footholds")
    p.add_argument("--resume", action="store_true", help="keep what an earlier run wrote to --json FILE")
    args = p.parse_args(argv)
    ctx = Context.load(args.robot)
    names = [d.strip() for d in args.design.split(",")]
    overrides = {}
    for item in args.set:
        field, sep, value = item.partition("=")
        if not sep:
            p.error(f"--set takes FIELD=VALUE, got {item!r}")
        try:
            overrides[field] = float(value)
        except ValueError:
            overrides[field] = value
    tag = "".join(f" {k}={v}" for k, v in overrides.items())
    missing = [n for n in names if n not in ctx.designs.names() and not n.split(":")[0].endswith(".json")]
    if missing:
        p.error(f"{ctx.robot.name!r} has no designs {missing}; it has: {', '.join(ctx.designs.names())}")
    out = {"robot": ctx.robot.identity(), "options": _options(args.rate, args.delay).label(), "versions": versions(),
           "study": {"rate": args.rate, "delay": args.delay, "up_cm": args.up, "down_cm": args.down, "positions": args.positions, "step_steps": args.step_steps,
                     "ramp_rate_deg": 1.0, "ramp_steps": args.ramp_steps, "seeds": args.seeds,
                     "rough_steps": args.rough_steps, "library_modes": LIBRARY_MODES_VERSION}, "results": {}}
    if args.resume and args.json and Path(args.json).is_file():
        old = json.loads(Path(args.json).read_text())
        if old.get("robot") == out["robot"] and old.get("study") == json.loads(json.dumps(out["study"])):
            out["results"] = old["results"]
    t0 = time.perf_counter()
    with ProcessPoolExecutor(args.workers) as ex:
        for name in names:
            for case in args.case:
                for lib in args.library:
                    key = f"{name}{tag}|{case}|{lib}"
                    if key in out["results"]:
                        continue
                    t1 = time.perf_counter()
                    c = ctx.controller(case, name, **overrides)
                    if lib != "off":
                        try:
                            c = c.adaptive(**LIBRARY_MODES[lib])
                        except StateError as exc:  # the state phase and the speed regulator adapt on their own
                            print(f"{key}: skipped ({exc})", file=sys.stderr)
                            continue
                    out["results"][key] = measure(c, ex, args)
                    print(f"{key}: {time.perf_counter() - t1:.0f} s", file=sys.stderr, flush=True)
                    if args.json:
                        write_json_atomic(args.json, out)
    print(f"{ctx.robot.name}: {out['options']}; every walk from the orbit, blind")
    print("\n".join(rows(out["results"])))
    print()
    print("\n".join(targets(out["results"])))
    print(f"{time.perf_counter() - t0:.0f} s on {args.workers} workers")
    if args.figure:
        figure(ctx, names[0], args.case[-1], overrides, args.figure, _options(args.rate, args.delay))
    return 0


FIGURE_WALKS = {"step down 1 cm": "step:1.2:-1", "step down 3 cm": "step:1.2:-3", "step up 1.5 cm": "step:1.2:1.5",
                "rough ground, seed 2": "random:2"}


def figure(ctx, name: str, case: int, overrides: dict, path: str, options: WalkOptions | None = None) -> None:
    """The walks of :data:`FIGURE_WALKS` (12 steps from the orbit) on one figure, walked with
    ``options`` (default: the study's, :func:`~biped_oc.studies.terrain_options`)."""
    from biped_oc.plotting import figure_terrain_walks, save_figures
    from biped_oc.simulation import simulate
    from biped_oc.terrain import Terrain

    c = ctx.controller(case, name, **overrides)
    q0, v0, _ = c.gait.evaluate(0.0)
    options = _options() if options is None else options
    opts = options.kwargs()
    walks = {k: simulate(c, q0, v0, steps=TERRAIN_STEPS, **{**opts, "terrain": Terrain.of(v)}) for k, v in FIGURE_WALKS.items()}
    fig = figure_terrain_walks(walks, ctx.robot, f"{ctx.robot.name}, {name} Case {case}, from the orbit, blind\n"
                                                 f"{options.label()}")
    out = Path(path)
    save_figures({out.stem: fig}, out.parent)


if __name__ == "__main__":
    sys.exit(main())
