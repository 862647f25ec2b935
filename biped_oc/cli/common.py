"""Options shared by the subcommands: the context (``--robot``, ``--gait``, ``--design``), the
output cases and the executor (``--workers``, ``--dask``)."""

from __future__ import annotations

import argparse
import contextlib
import sys


def positive_int(text: str) -> int:
    """argparse type: a whole number >= 1."""
    try:
        v = int(text)
    except ValueError:
        raise argparse.ArgumentTypeError(f"expected a whole number, got {text!r}") from None
    if v < 1:
        raise argparse.ArgumentTypeError(f"must be at least 1, got {v}")
    return v


def _float_at_least(lo: float, strict: bool):
    """argparse type: a finite number above ``lo`` (strictly, if ``strict``)."""
    what = f"{'a positive' if strict and lo == 0 else 'a'} finite number{'' if strict else f' >= {lo:g}'}"

    def parse(text: str) -> float:
        try:
            v = float(text)
        except ValueError:
            raise argparse.ArgumentTypeError(f"expected a number, got {text!r}") from None
        if not (v < float("inf") and (v > lo if strict else v >= lo)):
            raise argparse.ArgumentTypeError(f"must be {what}, got {text}")
        return v

    return parse


positive_float = _float_at_least(0.0, strict=True)
finite_float = _float_at_least(float("-inf"), strict=True)
nonnegative_float = _float_at_least(0.0, strict=False)


def add_robot(p) -> None:
    from ..robots import SHIPPED

    p.add_argument("--robot", default="paper", metavar="NAME|FILE.urdf",
                   help=f"the robot: a shipped one ({', '.join(SHIPPED)}) or a URDF of the same topology (default paper)")


def add_context(p, design: bool = True) -> None:
    """``--robot``, ``--gait`` (and ``--design``) of a command that uses a gait (and designs)."""
    add_robot(p)
    p.add_argument("--gait", metavar="FILE", help="gait file (default: the gait shipped for the robot)")
    p.add_argument("--allow-mismatch", action="store_true",
                   help="accept a gait or design recorded for another robot or gait (a warning instead of an error)")
    if design:
        p.add_argument("--design", default="default", metavar="NAME|FILE[:NAME]",
                       help="the design: a shipped name (default, paper, robust, hand_picked) or a design file "
                            "written by `biped-oc optimize` / `reproduce`, optionally with the name of a set in it "
                            "(default: default)")


def context(args):
    """The :class:`~biped_oc.context.Context` of ``--robot``, ``--gait`` and a ``--design`` file."""
    from ..context import Context

    design = getattr(args, "design", None)
    files = design.rsplit(":", 1)[0] if design and design.split(":")[0].endswith(".json") else None
    return Context.load(args.robot, args.gait, files, allow_mismatch=args.allow_mismatch)


def design_name(args) -> str:
    """The name of the design set within the context's designs (``FILE:NAME`` -> NAME)."""
    design = args.design
    if design.split(":")[0].endswith(".json"):
        return design.rsplit(":", 1)[1] if ":" in design else "default"
    return design


def controller(args, ctx, case: int):
    """The controller of ``--design`` for ``case`` (``--kp`` overrides the design's gain)."""
    from ..controller import Controller

    design = ctx.design(case, design_name(args))
    if getattr(args, "kp", None) is not None:
        design = design.with_(Kp=args.kp, Kd=None)
    return Controller.from_design(ctx.robot, ctx.gait, design, allow_mismatch=args.allow_mismatch)


def add_cases(p) -> None:
    p.add_argument("--case", type=int, nargs="+", default=[1, 2], choices=[1, 2],
                   help="output cases: 1 (H_Tv = 0) and/or 2 (both nonsingular) (default: 1 2)")


def add_executor(p, what: str) -> None:
    p.add_argument("--workers", type=positive_int, default=2, help="local process pool size (default 2)")
    p.add_argument("--dask", metavar="ADDRESS", help=f"{what} on a dask.distributed cluster (scheduler address)")


@contextlib.contextmanager
def executor(args):
    """The executor of ``--dask ADDRESS`` (closed afterwards), or None for the local process pool."""
    if not args.dask:
        yield None
        return
    try:
        from distributed import Client
    except ImportError as exc:  # pragma: no cover - depends on the extra
        from ..exceptions import BipedOCError

        raise BipedOCError("--dask needs the optional extra: pip install 'biped-oc[dask]'") from exc
    with Client(args.dask) as client:
        print(f"using the dask cluster at {args.dask} ({len(client.scheduler_info()['workers'])} workers)", file=sys.stderr)
        yield client.get_executor()


def add_loop(p) -> None:
    """``--rate``, ``--delay``, ``--sensors``: the controller's loop (:class:`~biped_oc.simulation.Loop`)."""
    g = p.add_argument_group("the loop (default: the paper's continuous one)")
    g.add_argument("--rate", type=positive_float, default=None, metavar="HZ",
                   help="run the controller sampled at this rate [Hz] (a robot: 1000), the torque held between ticks")
    g.add_argument("--delay", type=int, default=None, metavar="TICKS",
                   help="ticks between a measurement and its torque reaching the motors (default with --rate: 1)")
    g.add_argument("--sensors", action="store_true",
                   help="the controller sees 16-bit encoders, an IMU (noise and bias) and a velocity observer "
                        "instead of the exact state (needs --rate; biped_oc.sensing)")
    g.add_argument("--sensor-seed", type=int, default=0, metavar="SEED", help="seed of the sensors' noise (default 0)")
    g.add_argument("--velocity", choices=("observer", "filter", "difference"), default="observer",
                   help="with --sensors: the joint velocities from a model-predicting filter (default), a plain "
                        "filtered difference or the backward difference of the encoders")
    g.add_argument("--touchdown", choices=("impact", "none"), default="impact",
                   help="with --sensors: reset the velocity estimate by the model's impact map at the contact signal "
                        "(default) or not")


def add_engine(p) -> None:
    """``--engine``: what integrates the walks (this library or MuJoCo)."""
    p.add_argument("--engine", choices=("biped_oc", "mujoco"), default="biped_oc",
                   help="what integrates the walk: this library (default) or MuJoCo (biped_oc.mujoco, the extra "
                        "[mujoco]; the physical world, and a sampled loop: --rate defaults to 1000 there)")


def add_terrain(p) -> None:
    """``--terrain``: the ground as a profile (biped_oc.terrain)."""
    p.add_argument("--terrain", default=None, metavar="SPEC",
                   help="walk on a terrain instead of flat ground: flat[:CM], slope:DEG, step:X_M:HEIGHT_CM (a step up, "
                        "or down when negative, at world position X), random:SEED[:CM[:DEG]] (rough ground, default "
                        "+-1.5 cm steps and +-3 deg slopes); this library's engine only")


def terrain(args):
    """The :class:`~biped_oc.terrain.Terrain` of ``--terrain`` (None: flat ground)."""
    from ..terrain import Terrain

    return None if args.terrain is None else Terrain.of(args.terrain)


def loop(args):
    """The :class:`~biped_oc.simulation.Loop` of ``--rate``, ``--delay`` and ``--sensors`` (MuJoCo's
    default: 1 kHz with one tick of delay)."""
    from ..exceptions import StateError
    from ..sensing import Sensors
    from ..simulation import LOOP_RATE, Loop

    if args.rate is None and getattr(args, "engine", "biped_oc") == "mujoco":
        args.rate = LOOP_RATE
    if args.rate is None:
        if args.delay or args.sensors:
            raise StateError("--delay and --sensors belong to a sampled loop: give --rate HZ too")
        return Loop.continuous()
    delay = 1 if args.delay is None else args.delay
    sensors = Sensors(velocity=args.velocity, touchdown=args.touchdown, seed=args.sensor_seed) if args.sensors else None
    return Loop(args.rate, delay, sensors)


def add_spread(p) -> None:
    """``--spread``, ``--com``, ``--draw-seed``: robots drawn around the nominal one (:mod:`biped_oc.plants`)."""
    g = p.add_argument_group("drawn robots (biped_oc.plants)")
    g.add_argument("--spread", type=nonnegative_float, default=20.0, metavar="PERCENT",
                   help="link masses, inertias and motor armature drawn within +-PERCENT of the nominal (default 20)")
    g.add_argument("--com", type=nonnegative_float, default=2.0, metavar="CM",
                   help="centres of mass moved along their links by up to CM centimetres (default 2)")
    g.add_argument("--draw-seed", type=int, default=1, metavar="SEED", help="seed of the draws (default 1)")


def spread(args):
    from ..plants import ModelSpread

    return ModelSpread.percent(args.spread, args.com / 100.0)
