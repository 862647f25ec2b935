"""``biped-oc animate``: meshcat playback of a gait or a saved walk, live in the browser or as HTML."""

from __future__ import annotations

import sys

from .common import add_robot, positive_float, positive_int


def run(args) -> int:
    import time
    from pathlib import Path

    from ..exceptions import IdentityError
    from ..gait import Gait
    from ..robots import load_robot
    from ..viz import Player

    robot = load_robot(args.robot)
    path = Path(args.file) if args.file else None
    if path is None or path.suffix.lower() == ".json":  # a gait: the robot's shipped one or a gait file
        result, gait = None, (Gait.default(robot) if path is None else Gait.load(path, robot))
    else:
        from ..simulation import load_result

        result = load_result(path)
        recorded = result.settings.get("robot", {}).get("digest")
        if recorded is not None and recorded != robot.digest():
            raise IdentityError(f"{path} was simulated with robot {result.settings['robot'].get('name')!r}, "
                                f"not {robot.name!r}: pass --robot", expected=robot.digest(), found=recorded)
        gait = None
        if args.ghost:
            gait = Gait.load(args.gait, robot) if args.gait else Gait.default(robot)
            if result.settings.get("gait", gait.digest()) != gait.digest():
                print("warning: the result was simulated with another gait than this one: no ghost (pass --gait)",
                      file=sys.stderr)
                gait = None
    kw = dict(speed=args.speed, fps=args.fps, loop=args.loop, ghost=args.ghost and gait is not None)
    with Player(robot, camera=args.camera) as player:
        if result is None:
            pb = player.play_gait(gait, 6 if args.steps is None else args.steps, **kw)
        else:
            pb = player.play_result(result, gait=gait, steps=args.steps, **kw)
        print(f"{pb.label}: {pb.duration:.3g} s simulated, {pb.duration / args.speed:.3g} s at speed {args.speed:g}")
        if args.html:
            print(f"wrote {player.export_html(args.html)}")
            return 0
        try:
            print(f"meshcat viewer: {player.url}  (Ctrl-C to stop)", flush=True)
            end = time.monotonic() + (float("inf") if args.duration is None else args.duration)
            while time.monotonic() < end:  # short sleeps: SIGINT may land in a zmq thread
                time.sleep(min(0.2, max(end - time.monotonic(), 0.0)))
        except KeyboardInterrupt:
            pass
    return 0


def add_parser(sub) -> None:
    a = sub.add_parser("animate", help="play a gait or a saved simulation (.npz) in meshcat (browser)",
                       description="Play the robot's shipped gait, a gait file (.json) or a saved walk (.npz from "
                                   "`biped-oc simulate` or SimulationResult.save) in the meshcat viewer, live on "
                                   "127.0.0.1 or as a self-contained HTML file.")
    a.add_argument("file", nargs="?",
                   help="simulation result (.npz) or gait (.json); default: the gait shipped for the robot")
    add_robot(a)
    a.add_argument("--gait", metavar="FILE", help="gait of the ghost for a result (default: the robot's shipped gait)")
    a.add_argument("--steps", type=positive_int, default=None, help="steps to show (gait: default 6; result: default all)")
    a.add_argument("--speed", type=positive_float, default=1.0, help="playback speed, 1 = real time (default 1)")
    a.add_argument("--fps", type=positive_float, default=30.0, help="frames per second (default 30)")
    a.add_argument("--ghost", action="store_true", help="also draw the desired gait, semi-transparent")
    a.add_argument("--camera", choices=("follow", "fixed"), default="follow",
                   help="camera follows the robot (default) or frames the whole walk")
    a.add_argument("--loop", action="store_true", help="repeat the animation")
    a.add_argument("--html", metavar="OUT.html", help="write a self-contained HTML animation and exit")
    a.add_argument("--duration", type=positive_float, default=None, metavar="SECONDS",
                   help="live mode: stop after this many seconds (default: until Ctrl-C)")
    a.set_defaults(func=run)
