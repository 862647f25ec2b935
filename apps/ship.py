"""Ship a reproduction's gait and designs as the package defaults of its robot.

    python apps/ship.py results/reproduce/paper [--keep hand_picked] [--data DIR]

Reads ``gait.json`` and ``designs.json`` of a ``biped-oc reproduce`` report folder, checks
that they belong together and to the robot the report names (``biped_oc.context.Context``
refuses any mismatch), and writes them to ``biped_oc/data/gaits/<robot>.json`` and
``biped_oc/data/designs/<robot>.json``, where ``Gait.default(robot)`` and
``Controller.from_design(robot, gait, case, which)`` find them. Design sets named with
``--keep`` are carried over from the currently shipped file with their matrices and gains
unchanged, re-recorded for the new gait (their note says so); the report's own sets replace
everything else. Nothing is written unless every check passes. ``--data DIR`` writes to
``DIR/gaits`` and ``DIR/designs`` instead of the package (a dry run, or a test).

    python apps/ship.py REPORT --only clf

ships only the named design sets of the report's ``designs.json`` into the shipped design file,
everything else there unchanged; the report's gait must be the shipped one (a family searched
alone, e.g. by the reproduction's ``clf`` stage on the shipped gait and designs).
"""

from __future__ import annotations

import argparse
import json
import sys
from pathlib import Path

from biped_oc.context import Context
from biped_oc.controller import Controller
from biped_oc.design import DesignFile, designs_dir, shipped_designs
from biped_oc.exceptions import BipedOCError, StateError
from biped_oc.gait import Gait, gaits_dir
from biped_oc.robots import load_robot
from biped_oc.stability import monodromy


def main(argv=None) -> int:
    p = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    p.add_argument("report", help="a biped-oc reproduce report folder (with results.json, gait.json, designs.json)")
    p.add_argument("--keep", nargs="*", default=["hand_picked"], help="design sets of the shipped file to carry over")
    p.add_argument("--only", nargs="+", metavar="NAME", help="ship only these design sets of the report into the "
                   "shipped file (the report's gait must be the shipped one)")
    p.add_argument("--data", metavar="DIR", help="write DIR/gaits/<robot>.json and DIR/designs/<robot>.json "
                   "instead of the package's data folder")
    args = p.parse_args(argv)
    report = Path(args.report)
    if args.only:
        return ship_only(report, args.only, args.data)
    results = json.loads((report / "results.json").read_text())
    robot = load_robot(results["robot"]["name"])
    ctx = Context.load(robot, report / "gait.json", report / "designs.json")  # identity checked here
    files = DesignFile.load(report / "designs.json")
    gait_out = (Path(args.data) / "gaits" if args.data else gaits_dir()) / f"{robot.name}.json"
    design_out = (Path(args.data) / "designs" if args.data else designs_dir()) / f"{robot.name}.json"
    # the sets to carry over: from the file being replaced (a broken one is an error), else the package's
    if design_out.is_file():
        old = DesignFile.load(design_out)
    else:
        try:
            old = shipped_designs(robot)
        except StateError:  # no designs shipped yet for this robot: nothing to carry over
            old = None
    for name in args.keep if old is not None else []:
        if name not in old.sets:
            print(f"warning: --keep {name}: the replaced file has no design set {name!r} "
                  f"(it has {', '.join(sorted(old.sets))}); nothing carried over", file=sys.stderr)
            continue
        for case in (1, 2):
            d = old.get(name, case).with_(gait_digest=ctx.gait.digest())
            lam = monodromy(Controller.from_design(ctx.robot, ctx.gait, d)).lambda_s
            files.put(d, note=f"{old.sets[name].get('note', name)}; carried over unchanged to gait "
                              f"{ctx.gait.digest()[:12]} (lambda_s there: case {case} {lam:.4g})")
            print(f"kept {name} case {case}: lambda_s on the new gait {lam:.4g}")
    gait_out.parent.mkdir(parents=True, exist_ok=True)
    design_out.parent.mkdir(parents=True, exist_ok=True)
    ctx.gait.save(gait_out)
    files.save(design_out)
    Context.load(robot, Gait.load(gait_out, robot), design_out)  # the shipped pair loads back
    print(f"wrote {gait_out} (digest {ctx.gait.digest()[:12]}) and {design_out} ({', '.join(files.names())})")
    return 0


def ship_only(report: Path, names: list, data: str | None) -> int:
    """Put the report's sets ``names`` into the shipped design file of its robot (see the module docstring)."""
    files = DesignFile.load(report / "designs.json")
    robot = load_robot(files.robot["name"])
    ctx = Context.load(robot, report / "gait.json", report / "designs.json")
    shipped_gait = Gait.default(robot)
    if ctx.gait.digest() != shipped_gait.digest():
        raise StateError(f"--only ships design sets made on the shipped gait; {report / 'gait.json'} is another "
                         f"(digest {ctx.gait.digest()[:12]}, shipped {shipped_gait.digest()[:12]})")
    out = (Path(data) / "designs" if data else designs_dir()) / f"{robot.name}.json"
    target = DesignFile.load(out) if out.is_file() else shipped_designs(robot)
    for name in names:
        if name not in files.sets:
            raise StateError(f"the report has no design set {name!r} (it has {', '.join(sorted(files.sets))})")
        for case in (1, 2):
            target.put(files.get(name, case), note=files.sets[name].get("note", name))
    out.parent.mkdir(parents=True, exist_ok=True)
    target.save(out)
    Context.load(robot, shipped_gait, out)  # the shipped pair loads back
    print(f"wrote {out} ({', '.join(names)} from {report})")
    return 0


if __name__ == "__main__":
    try:
        sys.exit(main())
    except BipedOCError as exc:  # a mismatched or broken report: one line, status 2
        print(f"ship: error: {exc}", file=sys.stderr)
        sys.exit(2)
