"""``biped-oc``: the command-line entry point (thin: parsing, progress, files).

One module per command group (:mod:`.model`, :mod:`.gait`, :mod:`.walk`, :mod:`.ensemble`, :mod:`.stability`,
:mod:`.optimize`, :mod:`.reproduce`, :mod:`.bench`, :mod:`.animate`); the work is in the
library. One error policy for every subcommand: an error of the package
(:class:`~biped_oc.exceptions.BipedOCError`) or of the file system prints one line,
``biped-oc <command>: error: <message>``, and exits with status 2 (``--debug`` shows the
traceback instead); argparse's own errors exit 2 as well; Ctrl-C exits 130.
"""

from __future__ import annotations

import argparse
import sys

from . import animate, bench, ensemble, gait, model, optimize, reproduce, stability, walk

COMMANDS = (model, gait, walk, ensemble, stability, optimize, reproduce, bench, animate)


def build_parser() -> argparse.ArgumentParser:
    p = argparse.ArgumentParser(prog="biped-oc", description="Output-function optimization with nonholonomic virtual "
                                "constraints for underactuated planar biped walking, on Pinocchio (Gu, Yao, Lee).")
    p.add_argument("--debug", action="store_true", help="show the full traceback of an error (default: one line)")
    sub = p.add_subparsers(dest="command", required=True, metavar="COMMAND")
    for module in COMMANDS:
        module.add_parser(sub)
    return p


def _one_line(exc: BaseException) -> str:
    text = " ".join(str(exc).split())
    return text or type(exc).__name__


def main(argv=None) -> int:
    """Run ``biped-oc`` with ``argv`` (default ``sys.argv[1:]``); return the exit status."""
    from ..exceptions import BipedOCError

    args = build_parser().parse_args(argv)
    try:
        return int(args.func(args) or 0)
    except (BipedOCError, OSError) as exc:
        if args.debug:
            raise
        print(f"biped-oc {args.command}: error: {_one_line(exc)}", file=sys.stderr)
        return 2
    except KeyboardInterrupt:
        print(f"biped-oc {args.command}: interrupted", file=sys.stderr)
        return 130
