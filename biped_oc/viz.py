"""Meshcat playback of gaits and simulations in a browser.

This module is optional: ``biped_oc/__init__.py`` does not import it, so ``import
biped_oc`` neither imports meshcat nor starts a server. A :class:`Player` starts its
own meshcat server when it is created.

Conventions
-----------
* World frame: x forward (the walking direction), z up, the robot in the x-z plane;
  every link rotates about +y. Lengths in [m], times in [s], angles in [rad].
* Camera: a side view from -y, so the robot walks from left to right. With
  ``camera="follow"`` the camera stays put and the scene root (ground, markers, robot)
  is shifted by minus a smoothed hip position at every frame (meshcat 0.3.2's orbit
  controls always look at the world origin, so moving the scene is how to follow);
  ``camera="fixed"`` frames the whole walk once.
* Legs: the coordinates ``q`` are relabelled at every landing (``q+ = R q``), so the
  URDF's "stance" links are a different *physical* leg at every step. Leg **a** is the
  stance leg of step 0 and is drawn with the URDF's stance material (red); leg **b** is
  the swing leg of step 0, drawn with the swing material (blue). At step ``k`` the stance
  links are leg a when ``k`` is even and leg b when ``k`` is odd, so each physical leg
  keeps its colour through every landing.
* Time: frames are uniform in wall-clock time at ``fps`` [1/s]; frame ``i`` shows the
  simulated time ``t0 + i * speed / fps``. ``speed = 1`` is real time, ``speed = 0.25``
  four times slower.

Server binding
--------------
``meshcat.Visualizer()`` in meshcat 0.3.2 binds its ZMQ socket to 127.0.0.1 but its web
server (tornado ``app.listen(port)``) to every interface, and has no option to change
that. :class:`Player` therefore starts the server itself: a subprocess running meshcat's
``ZMQWebSocketBridge`` with ``host="127.0.0.1"`` (ZMQ on ``tcp://127.0.0.1:6000`` or the
next free port) whose tornado ``listen`` gets ``address="127.0.0.1"`` (web on
``http://127.0.0.1:7000/static/`` or the next free port). The client connects with
``meshcat.Visualizer(zmq_url=...)``. The server exits when the Player is closed, when the
Python process exits, or (checked every second) when its parent process is gone.
"""

from __future__ import annotations

import atexit
import contextlib
import io
import os
import selectors
import subprocess
import sys
import tempfile
import time
import warnings
from dataclasses import dataclass
from pathlib import Path

import numpy as np
import pinocchio as pin

with warnings.catch_warnings():  # meshcat 0.3.2 imports the deprecated zmq.eventloop.ioloop
    warnings.simplefilter("ignore", DeprecationWarning)
    import meshcat
    import meshcat.geometry as mg
    import meshcat.transformations as mtf
    from meshcat.animation import Animation

from .exceptions import BipedOCError, ModelError, StateError
from .model import NQ, Biped

__all__ = [
    "ViewerError",
    "Playback",
    "gait_playback",
    "result_playback",
    "Player",
    "export_html",
]

LEG_A, LEG_B = "leg_a", "leg_b"
"""Node names of the two physical legs (a: stance leg of step 0)."""
GROUND_RGBA = (0.62, 0.62, 0.60, 1.0)
MARKER_RGBA = (0.10, 0.62, 0.25, 1.0)
GROUND_THICKNESS = 0.02
"""Thickness of the ground boxes [m] (their top face is the ground surface)."""
GROUND_WIDTH = 0.6
"""Extent of the ground boxes along y [m]."""
MARKER_RADIUS = 0.03
"""Radius of the foot-strike spheres [m]."""
_FOV_Y = np.deg2rad(75.0)  # vertical field of view of meshcat's default camera
_STARTUP_TIMEOUT = 20.0  # [s] to wait for the server's URLs

# The server process: meshcat's bridge with both sockets on the loopback interface.
_SERVER_SCRIPT = r"""
import os, sys
import tornado.ioloop
from meshcat.servers.zmqserver import ZMQWebSocketBridge

class LoopbackBridge(ZMQWebSocketBridge):
    # meshcat 0.3.2 calls app.listen(port) (all interfaces): pass address="127.0.0.1".
    def make_app(self):
        app = super().make_app()
        listen = app.listen
        app.listen = lambda port, **kw: listen(port, address="127.0.0.1", **kw)
        return app

parent = os.getppid()
bridge = LoopbackBridge(host="127.0.0.1")
print("zmq_url=" + bridge.zmq_url, flush=True)
print("web_url=" + bridge.web_url, flush=True)

def watch_parent():
    if os.getppid() != parent:
        bridge.ioloop.stop()

tornado.ioloop.PeriodicCallback(watch_parent, 1000).start()
try:
    bridge.run()
except KeyboardInterrupt:
    pass
"""


class ViewerError(BipedOCError, RuntimeError):
    """The meshcat server cannot start.

    Bad arguments raise :class:`~biped_oc.exceptions.StateError` and URDF visuals the
    viewer cannot draw raise :class:`~biped_oc.exceptions.ModelError` (both ``ValueError``).
    """


# --------------------------------------------------------------------------- what to draw
@dataclass(frozen=True)
class Playback:
    """A trajectory sampled at the frames of an animation (build with :func:`gait_playback`
    or :func:`result_playback`, draw with :meth:`Player.play`).

    Attributes:
        t: simulated time of each frame, ``(N,)`` [s], increasing.
        q: configuration in the coordinates of the current stance leg, ``(N, 5)`` [rad].
        stance_foot: world (x, z) of the current stance foot, ``(N, 2)`` [m].
        step: step index of each frame, ``(N,)`` (its parity says which physical leg stands).
        q_ghost: desired gait q_d(rho) at the same phase, ``(N, 5)`` [rad], or None.
        ground: ground surface segments, ``(S, 2, 2)``: world (x, z) of both ends [m].
        landings: world (x, z) of the foot strikes, ``(K, 2)`` [m].
        landing_t: times of the foot strikes, ``(K,)`` [s].
        speed: simulated seconds per wall-clock second of playback (1 = real time).
        fps: frames per wall-clock second.
        label: what is shown (for messages).
    """

    t: np.ndarray
    q: np.ndarray
    stance_foot: np.ndarray
    step: np.ndarray
    q_ghost: np.ndarray | None
    ground: np.ndarray
    landings: np.ndarray
    landing_t: np.ndarray
    speed: float = 1.0
    fps: float = 30.0
    label: str = ""

    @property
    def duration(self) -> float:
        """Simulated duration [s]."""
        return float(self.t[-1] - self.t[0])

    @property
    def wall_time(self) -> np.ndarray:
        """Playback time of each frame, ``(N,)`` [s] of wall-clock time from the first frame."""
        return (self.t - self.t[0]) / self.speed


def _time_grid(t0: float, t1: float, dt: float) -> np.ndarray:
    """Uniform times t0, t0 + dt, ... and t1 itself as the last entry [s]."""
    n = int(np.floor((t1 - t0) / dt + 1e-9))
    t = t0 + dt * np.arange(n + 1)
    if t1 - t[-1] > 1e-9 * max(1.0, abs(t1)):
        t = np.r_[t, t1]
    return np.minimum(t, t1)


def _check_rate(speed: float, fps: float) -> float:
    """Simulated time between two frames, ``speed / fps`` [s]."""
    if not (np.isfinite(speed) and speed > 0):
        raise StateError(f"speed must be a positive number (1 = real time), got {speed}")
    if not (np.isfinite(fps) and fps > 0):
        raise StateError(f"fps must be a positive number of frames per second, got {fps}")
    return float(speed) / float(fps)


def _ground_segments(feet: np.ndarray, slopes: np.ndarray, end: np.ndarray | None, margin: float) -> np.ndarray:
    """Ground surface segments through each step's stance foot with that step's slope.

    Args:
        feet: stance foot of each step, ``(n, 2)`` [m].
        slopes: slope of each step, ``(n,)`` [rad] (uphill positive).
        end: where the last step's ground ends (its landing point), ``(2,)``, or None.
        margin: extension before the first and after the last foot [m].

    Returns:
        ``(S, 2, 2)``; consecutive steps of equal slope are merged into one segment.
    """
    tangent = lambda g: np.array([np.cos(g), np.sin(g)])  # noqa: E731
    segs = []
    for j, (foot, g) in enumerate(zip(feet, slopes)):
        if j + 1 < len(feet):
            b = feet[j + 1]
        elif end is not None:
            b = np.asarray(end, dtype=float)
        else:
            b = foot + 0.5 * tangent(g)
        if segs and np.isclose(segs[-1][2], g, rtol=0.0, atol=1e-12):
            segs[-1][1] = b
        else:
            segs.append([foot.copy(), b.copy(), g])
    segs[0][0] = segs[0][0] - margin * tangent(segs[0][2])
    segs[-1][1] = segs[-1][1] + margin * tangent(segs[-1][2])
    return np.array([[a, b] for a, b, _ in segs])


def gait_playback(gait, steps: int = 6, *, speed: float = 1.0, fps: float = 30.0, margin: float = 2.5) -> Playback:
    """Frames of ``steps`` repetitions of a periodic gait.

    The stance foot starts at the origin and advances by the gait's swing-foot position
    at the landing, ``p_sw = points(q_d(T))["swing_foot"]``, at each step; q is
    ``q_d(t - k T)`` during step ``k`` (already in the relabelled coordinates).

    Args:
        gait: a :class:`~biped_oc.gait.Gait`.
        steps: number of steps (>= 1).
        speed: simulated seconds per wall-clock second (1 = real time).
        fps: frames per wall-clock second.
        margin: ground drawn before the first and after the last foot [m].
    """
    steps = int(steps)
    if steps < 1:
        raise StateError(f"steps must be at least 1, got {steps}")
    dt = _check_rate(speed, fps)
    T = float(gait.T)
    t = _time_grid(0.0, steps * T, dt)
    k = np.minimum(np.floor(t / T + 1e-9).astype(int), steps - 1)
    rho = np.clip(t - k * T, 0.0, T)
    q = gait.evaluate(rho)[0]
    p_sw = gait.robot.points(gait.evaluate(T)[0])["swing_foot"]
    feet = np.arange(steps + 1)[:, None] * p_sw
    ground = _ground_segments(feet[:-1], np.full(steps, gait.robot.slope), feet[-1], margin)
    return Playback(
        t=t, q=q, stance_foot=feet[k], step=k, q_ghost=q.copy(), ground=ground,
        landings=feet[1:], landing_t=T * np.arange(1, steps + 1), speed=float(speed), fps=float(fps),
        label=f"gait ({steps} steps of T = {T:.4g} s)",
    )


def result_playback(result, robot: Biped | None = None, *, gait=None, steps: int | None = None, speed: float = 1.0,
                    fps: float = 30.0, margin: float = 2.5) -> Playback:
    """Frames of a simulation result (from :func:`~biped_oc.simulation.simulate` or a saved file).

    Uses the result's dense ``q``, ``stance_foot`` (world position of the stance foot of
    each sample), ``step`` and ``slope``; q is interpolated linearly inside each step
    (never across a landing). The ground of step ``k`` passes through its stance foot
    with its slope; a walk on a terrain (``settings["terrain"]``) shows that terrain.

    Args:
        result: a :class:`~biped_oc.simulation.SimulationResult`.
        robot: geometry used for the landing points (default: the paper's robot).
        gait: the desired gait; when given, ``q_ghost`` holds ``q_d(rho)`` at each frame.
        steps: show only the first ``steps`` steps (default: all).
        speed: simulated seconds per wall-clock second (1 = real time).
        fps: frames per wall-clock second.
        margin: ground drawn before the first and after the last foot [m].
    """
    dt = _check_rate(speed, fps)
    robot = Biped.default() if robot is None else robot
    t_all, step_all = np.asarray(result.t, dtype=float), np.asarray(result.step, dtype=int)
    keep = np.ones(t_all.size, bool) if steps is None else step_all < int(steps)
    if not np.any(keep):
        where = "" if steps is None else f" in its first {steps} steps"
        raise StateError(f"the simulation result has no samples to show{where}")
    t, step = t_all[keep], step_all[keep]
    q, foot, slope = np.asarray(result.q)[keep], np.asarray(result.stance_foot)[keep], np.asarray(result.slope)[keep]
    rho = np.asarray(result.rho)[keep]
    ks = np.unique(step)
    first = np.array([np.flatnonzero(step == k)[0] for k in ks])
    grid = _time_grid(t[0], t[-1], dt)
    which = np.clip(np.searchsorted(t[first], grid, side="right") - 1, 0, ks.size - 1)
    qf, rf = np.empty((grid.size, NQ)), np.empty(grid.size)
    for j, k in enumerate(ks):
        sel, frames = step == k, which == j
        if not np.any(frames):
            continue
        for i in range(NQ):
            qf[frames, i] = np.interp(grid[frames], t[sel], q[sel, i])
        rf[frames] = np.interp(grid[frames], t[sel], rho[sel])
    records = [s for s in result.steps if steps is None or s.index < int(steps)]
    landings = np.array([np.asarray(s.stance_foot, float) + robot.points(s.q_minus)["swing_foot"] for s in records])
    landing_t = np.array([float(s.t_impact) for s in records])
    landings = landings.reshape(-1, 2)
    last_landed = records and records[-1].index == ks[-1]
    terrain = (getattr(result, "settings", None) or {}).get("terrain")
    if terrain is not None:  # the walk's own ground, from its first foot to its last, and the margins
        from .terrain import Terrain

        xs = np.r_[foot[:, 0], landings[:, 0]]
        ground = Terrain.from_dict(terrain).segments(float(xs.min()) - margin, float(xs.max()) + margin)
    else:
        ground = _ground_segments(foot[first], slope[first], landings[-1] if last_landed else None, margin)
    q_ghost = None
    if gait is not None:
        q_ghost = gait.evaluate(np.clip(rf, 0.0, gait.rho_max))[0]
    fell = " (fell)" if getattr(result, "fell", False) else ""
    return Playback(
        t=grid, q=qf, stance_foot=foot[first][which], step=ks[which], q_ghost=q_ghost, ground=ground,
        landings=landings, landing_t=landing_t, speed=float(speed), fps=float(fps),
        label=f"simulation ({ks.size} steps, {t[-1] - t[0]:.3g} s){fell}",
    )


# --------------------------------------------------------------------------- the robot's geometry
@dataclass(frozen=True)
class _Node:
    """One drawn visual of the URDF.

    ``even`` / ``odd``: index of the Pinocchio geometry object whose placement the node
    takes at even / odd steps (the stance and swing versions of the same physical link).
    """

    path: str
    even: int
    odd: int
    geometry: object
    rgba: tuple
    offset: np.ndarray


def _rgba_to_material(rgba, opacity: float = 1.0):
    r, g, b, a = (float(c) for c in rgba)
    color = (int(round(255 * r)) << 16) + (int(round(255 * g)) << 8) + int(round(255 * b))
    a = a * opacity
    return mg.MeshLambertMaterial(color=color, opacity=a, transparent=a < 1.0)


def _shape_key(obj) -> tuple:
    g = obj.geometry
    return (
        type(g).__name__,
        round(float(getattr(g, "radius", 0.0)), 9),
        round(float(getattr(g, "halfLength", 0.0)), 9),
        tuple(np.round(np.asarray(getattr(g, "halfSide", np.zeros(3)), dtype=float), 9)),
        obj.meshPath,
        tuple(np.round(np.asarray(obj.meshScale, dtype=float), 9)),
    )


def _meshcat_shape(obj):
    """(meshcat geometry, intrinsic 4x4 transform) of a Pinocchio geometry object."""
    g = obj.geometry
    kind = type(g).__name__
    if kind == "Sphere":
        return mg.Sphere(float(g.radius)), np.eye(4)
    if kind == "Cylinder":
        # three.js cylinders lie along y, URDF/coal ones along z: rotate +90 deg about x
        return mg.Cylinder(2.0 * float(g.halfLength), float(g.radius)), mtf.rotation_matrix(np.pi / 2, [1, 0, 0])
    if kind == "Box":
        return mg.Box(list(2.0 * np.asarray(g.halfSide, dtype=float))), np.eye(4)
    path = obj.meshPath
    loaders = {".stl": mg.StlMeshGeometry, ".obj": mg.ObjMeshGeometry, ".dae": mg.DaeMeshGeometry}
    ext = Path(path).suffix.lower() if path else ""
    if ext in loaders and Path(path).is_file():
        return loaders[ext].from_file(path), np.diag(np.r_[np.asarray(obj.meshScale, dtype=float), 1.0])
    raise ModelError(f"visual {obj.name!r}: cannot draw a {kind} (mesh {path!r}); use spheres, cylinders, boxes "
                      "or .stl/.obj/.dae meshes")


class _RobotDrawing:
    """The URDF's visuals as meshcat nodes, placed per frame from Pinocchio's geometry placements."""

    def __init__(self, robot: Biped):
        self.robot = robot
        self.model = robot.model
        self.data = self.model.createData()
        try:
            self.gmodel = pin.buildGeomFromUrdf(self.model, str(robot.urdf), pin.GeometryType.VISUAL,
                                                package_dirs=[str(robot.urdf.parent)])
        except Exception as exc:  # Pinocchio raises plain RuntimeError/ValueError
            raise ModelError(f"cannot read the visuals of {robot.urdf}: {exc}") from exc
        self.gdata = pin.GeometryData(self.gmodel)
        objs = list(self.gmodel.geometryObjects)
        index = {o.name: i for i, o in enumerate(objs)}
        nodes = []
        for i, o in enumerate(objs):
            for prefix, other, leg in (("stance_", "swing_", LEG_A), ("swing_", "stance_", LEG_B)):
                if o.name.startswith(prefix):
                    rest = o.name[len(prefix):]
                    j = index.get(other + rest)
                    if j is None or _shape_key(objs[j]) != _shape_key(o):
                        raise ModelError(
                            f"visual {o.name!r} has no identical counterpart {other + rest!r}: the viewer swaps the "
                            "stance and swing visuals at every landing, so both legs need the same visuals")
                    path = f"{leg}/{rest}"
                    break
            else:
                j, path = i, f"body/{o.name}"
            geom, offset = _meshcat_shape(o)
            nodes.append(_Node(path, i, j, geom, tuple(np.asarray(o.meshColor, dtype=float)), offset))
        self.nodes = nodes

    def placements(self, q, stance_foot, step: int) -> tuple[dict[str, np.ndarray], np.ndarray]:
        """World 4x4 transform of every node and the hip's world (x, z) [m] at one frame."""
        pin.forwardKinematics(self.model, self.data, np.asarray(q, dtype=float))
        pin.updateGeometryPlacements(self.model, self.data, self.gmodel, self.gdata)
        W = np.eye(4)
        W[0, 3], W[2, 3] = stance_foot[0], stance_foot[1]
        odd = int(step) % 2 == 1
        out = {}
        for n in self.nodes:
            M = self.gdata.oMg[n.odd if odd else n.even].homogeneous
            out[n.path] = W @ M @ n.offset
        hip = self.data.oMi[3].translation
        return out, np.array([stance_foot[0] + hip[0], stance_foot[1] + hip[2]])


def _translation(x: float, z: float, y: float = 0.0) -> np.ndarray:
    M = np.eye(4)
    M[:3, 3] = (x, y, z)
    return M


def _ground_box(a, b):
    """(meshcat Box, 4x4 transform) of a ground segment whose top face joins a and b (x, z)."""
    a, b = np.asarray(a, dtype=float), np.asarray(b, dtype=float)
    d = b - a
    length = float(np.hypot(*d))
    gamma = float(np.arctan2(d[1], d[0]))
    normal = np.array([-np.sin(gamma), np.cos(gamma)])
    c = 0.5 * (a + b) - 0.5 * GROUND_THICKNESS * normal
    # rotation about +y by -gamma takes x to (cos gamma, 0, sin gamma)
    M = mtf.rotation_matrix(-gamma, [0, 1, 0])
    M[0, 3], M[2, 3] = c
    return mg.Box([length, GROUND_WIDTH, GROUND_THICKNESS]), M


def _moving_average(x: np.ndarray, w: int) -> np.ndarray:
    if w <= 1 or x.shape[0] < 3:
        return x.copy()
    w = min(w, x.shape[0])
    pad = np.pad(x, ((w // 2, w - 1 - w // 2), (0, 0)), mode="edge")
    kernel = np.ones(w) / w
    return np.column_stack([np.convolve(pad[:, i], kernel, mode="valid") for i in range(x.shape[1])])


# --------------------------------------------------------------------------- server
class _LoopbackServer:
    """A meshcat server subprocess whose ZMQ and web sockets listen on 127.0.0.1 only."""

    def __init__(self):
        self._err = tempfile.TemporaryFile()
        self.proc = subprocess.Popen([sys.executable, "-u", "-c", _SERVER_SCRIPT], stdout=subprocess.PIPE,
                                     stderr=self._err, stdin=subprocess.DEVNULL)
        atexit.register(self.close)
        urls, buf = {}, b""
        sel = selectors.DefaultSelector()
        sel.register(self.proc.stdout, selectors.EVENT_READ)
        deadline = time.monotonic() + _STARTUP_TIMEOUT
        try:
            while len(urls) < 2:
                left = deadline - time.monotonic()
                if left <= 0 or not sel.select(left):
                    raise self._failure(f"no answer within {_STARTUP_TIMEOUT:.0f} s")
                chunk = os.read(self.proc.stdout.fileno(), 4096)
                if not chunk:
                    raise self._failure("the server process exited")
                buf += chunk
                *lines, buf = buf.split(b"\n")
                for line in lines:
                    key, _, value = line.decode("utf-8", "replace").strip().partition("=")
                    if key in ("zmq_url", "web_url"):
                        urls[key] = value
        finally:
            sel.close()
        self.zmq_url, self.web_url = urls["zmq_url"], urls["web_url"]

    def _failure(self, why: str) -> ViewerError:
        self.close()
        self._err.seek(0)
        err = self._err.read().decode("utf-8", "replace")[-2000:]
        return ViewerError(f"cannot start the meshcat server: {why}. Server output:\n{err}")

    def close(self) -> None:
        if self.proc.poll() is None:
            self.proc.terminate()
            try:
                self.proc.wait(5)
            except subprocess.TimeoutExpired:
                self.proc.kill()
                self.proc.wait()
        if self.proc.stdout and not self.proc.stdout.closed:
            self.proc.stdout.close()


# --------------------------------------------------------------------------- player
class Player:
    """Browser playback of gaits and simulations with meshcat.

    Creating a Player starts a meshcat server on the loopback interface (see the module
    docstring), unless ``zmq_url`` points to a running one. Use it as a context manager
    or call :meth:`close`.

    Args:
        robot: the biped to draw (default: the paper's robot).
        zmq_url: connect to this running meshcat server instead of starting one.
        camera: ``"follow"`` (keep the robot centred) or ``"fixed"`` (frame the whole walk).
        camera_distance: distance of the camera from the sagittal plane [m]
            (default: 1.6 when following, enough to see everything when fixed).
        ghost_opacity: opacity of the desired-gait ghost, in (0, 1].

    Example::

        with Player() as p:
            p.play_gait(Gait.default(), steps=6, speed=0.5)
            print(p.url)          # open in a browser
            p.export_html("walk.html")
    """

    def __init__(self, robot: Biped | None = None, *, zmq_url: str | None = None, camera: str = "follow",
                 camera_distance: float | None = None, ghost_opacity: float = 0.3):
        if camera not in ("follow", "fixed"):
            raise StateError(f"camera must be 'follow' or 'fixed', got {camera!r}")
        if not 0.0 < ghost_opacity <= 1.0:
            raise StateError(f"ghost_opacity must be in (0, 1], got {ghost_opacity}")
        self.robot = Biped.default() if robot is None else robot
        self.camera, self.camera_distance, self.ghost_opacity = camera, camera_distance, float(ghost_opacity)
        self._drawing = _RobotDrawing(self.robot)
        self._server = None if zmq_url is not None else _LoopbackServer()
        try:
            with contextlib.redirect_stdout(io.StringIO()):  # meshcat prints the URL: we expose it as .url
                self.viewer = meshcat.Visualizer(zmq_url=zmq_url or self._server.zmq_url)
        except Exception:
            self.close()
            raise
        self._world = self.viewer["biped_oc"]
        self._setup_scene()

    # ------------------------------------------------------------------ lifecycle
    @property
    def url(self) -> str:
        """URL of the live viewer, e.g. ``http://127.0.0.1:7000/static/``."""
        return self.viewer.url()

    def close(self) -> None:
        """Stop the server this Player started (idempotent)."""
        server, self._server = getattr(self, "_server", None), None
        if server is not None:
            server.close()

    def __enter__(self) -> "Player":
        return self

    def __exit__(self, *exc) -> None:
        self.close()

    # ------------------------------------------------------------------ public API
    def play_gait(self, gait, steps: int = 6, *, speed: float = 1.0, fps: float = 30.0, ghost: bool = False,
                  realtime: bool = False, loop: bool = False) -> Playback:
        """Show ``steps`` repetitions of a periodic gait (see :func:`gait_playback`).

        Args:
            gait: the :class:`~biped_oc.gait.Gait`.
            steps: number of steps.
            speed: simulated seconds per wall-clock second (1 = real time, 0.5 = half speed).
            fps: frames per wall-clock second.
            ghost: also draw the desired gait semi-transparently (for a gait it coincides
                with the robot).
            realtime: stream the frames from Python now (blocking for the duration)
                instead of sending a meshcat animation that the browser plays.
            loop: repeat the animation (ignored when streaming).

        Returns:
            The :class:`Playback` that was drawn.
        """
        pb = gait_playback(gait, steps, speed=speed, fps=fps)
        self.play(pb, ghost=ghost, realtime=realtime, loop=loop)
        return pb

    def play_result(self, result, *, gait=None, steps: int | None = None, speed: float = 1.0, fps: float = 30.0,
                    ghost: bool = False, realtime: bool = False, loop: bool = False) -> Playback:
        """Show a simulation result (see :func:`result_playback`).

        Args:
            result: a :class:`~biped_oc.simulation.SimulationResult` (or one read by ``load_result``).
            gait: the desired gait, needed for ``ghost``.
            steps: show only the first ``steps`` steps.
            speed, fps, realtime, loop: as in :meth:`play_gait`.
            ghost: draw the desired gait q_d(rho) semi-transparently on the same stance foot.
        """
        if ghost and gait is None:
            raise StateError("ghost=True needs the desired gait: pass gait=...")
        pb = result_playback(result, self.robot, gait=gait if ghost else None, steps=steps, speed=speed, fps=fps)
        self.play(pb, ghost=ghost, realtime=realtime, loop=loop)
        return pb

    def play(self, pb: Playback, *, ghost: bool = False, realtime: bool = False, loop: bool = False) -> None:
        """Draw a :class:`Playback` and play it at its ``speed`` and ``fps``.

        Args:
            pb: what to show.
            ghost: also draw ``pb.q_ghost`` semi-transparently.
            realtime: stream the frames from Python now (blocking) instead of sending an animation.
            loop: repeat the animation (ignored when streaming).
        """
        if ghost and pb.q_ghost is None:
            raise StateError("this playback has no ghost trajectory (build it with a gait)")
        self._world.delete()
        self.viewer.set_animation(Animation(), play=False)  # drop a previous animation
        self._draw_static(pb, ghost)
        poses, roots = self._frame_transforms(pb, ghost)
        self._world.set_transform(roots[0])  # first frame, also what a static snapshot shows
        for path, Ms in poses.items():
            self._world[path].set_transform(Ms[0])
        if realtime:
            self._stream(poses, roots, pb)
        else:
            self._animate(poses, roots, pb, loop)

    def export_html(self, path) -> Path:
        """Write the current scene and animation as one self-contained HTML file.

        The file inlines meshcat's JavaScript and the scene (no network access), and
        plays the animation when opened. Returns the path.
        """
        path = Path(path)
        html = self.viewer.static_html()
        path.parent.mkdir(parents=True, exist_ok=True)
        path.write_text(html, encoding="utf-8")
        return path

    # ------------------------------------------------------------------ internals
    def _setup_scene(self) -> None:
        v = self.viewer
        v["/Grid"].set_property("visible", False)  # the grid is in x-y: a line in a side view
        v["/Axes"].set_property("visible", False)
        v["/Background"].set_property("top_color", [0.98, 0.98, 1.0])
        v["/Background"].set_property("bottom_color", [0.80, 0.82, 0.86])

    def _set_camera(self, distance: float) -> None:
        # camera at world (0, -d, 0), looking at the origin: the /Cameras/default/rotated frame
        # has y up, so world (x, y, z) is (x, z, -y) there (NOTES-ecosystem)
        self.viewer["/Cameras/default/rotated/<object>"].set_property("position", [0.0, 0.0, float(distance)])

    def _draw_static(self, pb: Playback, ghost: bool) -> None:
        w = self._world
        for i, (a, b) in enumerate(pb.ground):
            box, M = _ground_box(a, b)
            w[f"ground/{i}"].set_object(box, _rgba_to_material(GROUND_RGBA))
            w[f"ground/{i}"].set_transform(M)
        for i, p in enumerate(pb.landings):
            w[f"strikes/{i}"].set_object(mg.Sphere(MARKER_RADIUS), _rgba_to_material(MARKER_RGBA))
            w[f"strikes/{i}"].set_transform(_translation(p[0], p[1]))
        for n in self._drawing.nodes:
            w[f"robot/{n.path}"].set_object(n.geometry, _rgba_to_material(n.rgba))
            if ghost:
                w[f"ghost/{n.path}"].set_object(n.geometry, _rgba_to_material(n.rgba, self.ghost_opacity))

    def _frame_transforms(self, pb: Playback, ghost: bool) -> tuple[dict[str, list[np.ndarray]], np.ndarray]:
        """Per-node world transforms at every frame and the scene-root transform per frame."""
        out: dict[str, list[np.ndarray]] = {}
        hips = np.empty((pb.t.size, 2))
        for f in range(pb.t.size):
            poses, hips[f] = self._drawing.placements(pb.q[f], pb.stance_foot[f], pb.step[f])
            for p, M in poses.items():
                out.setdefault(f"robot/{p}", []).append(M)
            if ghost:
                poses, _ = self._drawing.placements(pb.q_ghost[f], pb.stance_foot[f], pb.step[f])
                for p, M in poses.items():
                    out.setdefault(f"ghost/{p}", []).append(M)
        if self.camera == "follow":
            steps = np.unique(pb.step).size
            window = int(round(pb.t.size / max(steps, 1)))  # about one step
            target = _moving_average(hips, window)
            target[:, 1] += 0.5 * self.robot.l_torso - 0.5 * self.robot.leg_length  # aim at mid-height of the robot
            self._set_camera(self.camera_distance or 1.6)
        else:  # frame every hip position +-0.6 m, from the lowest foot to above the highest torso
            feet_z = np.r_[pb.stance_foot[:, 1], pb.landings[:, 1]]
            lo = np.array([hips[:, 0].min() - 0.6, feet_z.min() - 0.1])
            hi = np.array([hips[:, 0].max() + 0.6, hips[:, 1].max() + self.robot.l_torso + 0.2])
            centre, half = 0.5 * (lo + hi), 0.5 * (hi - lo)
            tan = np.tan(_FOV_Y / 2)  # visible half-height per metre of distance; width assumes a 4:3 window
            distance = self.camera_distance or max(half[0] / (tan * 4.0 / 3.0), half[1] / tan, 1.6)
            target = np.tile(centre, (pb.t.size, 1))
            self._set_camera(distance)
        roots = np.array([_translation(-x, -z) for x, z in target])
        return out, roots

    def _animate(self, poses: dict, roots: np.ndarray, pb: Playback, loop: bool) -> None:
        anim = Animation(default_framerate=pb.fps)
        keys = pb.wall_time * pb.fps  # frame numbers (the last one may be fractional)
        for f, key in enumerate(keys):
            with anim.at_frame(self._world, float(key)) as fr:
                for path, Ms in poses.items():
                    fr[path].set_transform(Ms[f])
                if self.camera == "follow" or f in (0, keys.size - 1):
                    fr.set_transform(roots[f])
        for i, tl in enumerate(pb.landing_t):
            k_land = float(np.interp(tl, pb.t, keys))
            # every clip spans the whole animation so that looping stays in step
            for key, vis in ((0.0, False), (k_land, True), (float(keys[-1]), True)):
                anim.at_frame(self._world, key)[f"strikes/{i}"].set_property("visible", "boolean", vis)
        self.viewer.set_animation(anim, play=True, repetitions=1_000_000 if loop else 1)

    def _stream(self, poses: dict, roots: np.ndarray, pb: Playback) -> None:
        wall = pb.wall_time
        shown = np.zeros(len(pb.landings), bool)
        for i in range(len(pb.landings)):
            self._world[f"strikes/{i}"].set_property("visible", False)
        start = time.perf_counter()
        for f in range(wall.size):
            delay = start + wall[f] - time.perf_counter()
            if delay > 0:
                time.sleep(delay)
            self._world.set_transform(roots[f])
            for path, Ms in poses.items():
                self._world[path].set_transform(Ms[f])
            for i in np.flatnonzero(~shown & (pb.landing_t <= pb.t[f] + 1e-12)):
                self._world[f"strikes/{i}"].set_property("visible", True)
                shown[i] = True


def export_html(source, path, *, robot: Biped | None = None, gait=None, steps: int | None = None,
                speed: float = 1.0, fps: float = 30.0, ghost: bool = False, camera: str = "follow",
                loop: bool = False) -> Path:
    """Write a self-contained HTML animation of a gait or a simulation result.

    Starts a loopback meshcat server for the export (meshcat builds the file from the
    server's scene) and stops it afterwards.

    Args:
        source: a :class:`~biped_oc.gait.Gait` or a :class:`~biped_oc.simulation.SimulationResult`.
        path: output ``.html`` file.
        robot: the biped to draw (default: the gait's robot, or the paper's robot).
        gait: desired gait for the ghost of a simulation result.
        steps: number of steps (gait: default 6; result: default all).
        speed: simulated seconds per wall-clock second; fps: frames per second.
        ghost: draw the desired gait semi-transparently.
        camera: ``"follow"`` or ``"fixed"``.
        loop: repeat the animation.
    """
    is_gait = hasattr(source, "evaluate") and hasattr(source, "T")
    if robot is None and is_gait:
        robot = source.robot
    with Player(robot, camera=camera) as p:
        if is_gait:
            p.play_gait(source, 6 if steps is None else steps, speed=speed, fps=fps, ghost=ghost, loop=loop)
        else:
            p.play_result(source, gait=gait, steps=steps, speed=speed, fps=fps, ghost=ghost, loop=loop)
        return p.export_html(path)
