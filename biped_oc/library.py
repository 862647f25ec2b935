"""A gait library over the environment, and the proprioceptive estimate that picks from it.

Beyond the paper. A time-based reference designed for flat ground and no push keeps its
posture and pace whatever the world does: a backward push or an uphill slope takes
energy the gait never budgeted, and the robot stalls (README, table C). The gait itself
can do much better: a periodic gait designed *under* a 20 N backward push, at the same speed
and step length, needs only 16 N m (the nominal gait 13 N m). This module makes the reference
follow the environment the robot is in, without being told what it is:

* **The library** (:class:`GaitLibrary`): the shipped gait and gaits designed with the same
  request (:class:`~biped_oc.gait_design.GaitSpec`: speed, step length, margins) under COM
  forces on flat ground (the force axis) and on slopes without force (the slope axis), each
  an exact periodic orbit of its own environment. The reference for a force ``F`` and a slope
  ``gamma`` is the affine combination ``q_d(F, 0) + q_d(0, gamma) - q_d(0, 0)``, each axis
  interpolated linearly between its two nearest gaits (clamped at the ends): exact at every
  gait of the library, linear in between. All of the library's gaits share ``T`` and the
  reference's extension, so the combination is one more :class:`~biped_oc.gait.Gait`
  (:meth:`~biped_oc.gait.Gait.combination`).
* **The estimate** (:func:`estimate_environment`), from the robot's own state over the step
  it has just walked (joint angles and rates, and the stance shin's absolute angle, as an IMU
  gives it; no force sensor, no terrain map):

  - the force from the balance of the angular momentum about the stance foot, which is
    the single support's pivot: ``L(t-) - L(0+) = int (m g x_c + F z_c) dt`` (the ground
    force acts at the pivot and has no moment), so
    ``F = (L(t-) - L(0+) - m g int x_c dt) / int z_c dt``, the integrals by the trapezoid
    rule over the integrator's accepted points;
  - the slope from the landing: the swing foot touches the ground at ``(x, z)`` from the
    stance foot, and ``gamma = atan2(z, x)``.

  Both are exact in the model's world (a constant force at the COM, a straight ground line)
  up to the trapezoid rule: within 2e-4 N of the push on the paper's 40-step force ramps
  (``python apps/ramp_limits.py --library``). Each step uses the estimate of
  the step before: on the paper's ramps (+-0.5 N, +-1 deg per step) the reference lags the
  world by one increment.

The simulation runs it when the controller carries a library
(:meth:`~biped_oc.controller.Controller.adaptive`): before each step it asks the library for the
reference of the current estimate, after it it estimates again (``StepRecord.estimate``). The
output functions, gains and limits stay the design's; the monodromy and ``lambda_s`` of a
design are those of its nominal gait, where the estimate is 0 and the library gives the
shipped gait (the estimate's own step-to-step loop is measured by the walks, not by the
monodromy). The library's gaits are made by ``python apps/gait_library.py`` and shipped in
``biped_oc/data/gaits/<robot>_library.json``.
"""

from __future__ import annotations

import hashlib
import json
import math
from concurrent.futures import Executor
from dataclasses import asdict
from pathlib import Path

import numpy as np

from . import _validation as val
from .exceptions import FileFormatError, GaitError, StateError
from .gait import Gait, gaits_dir
from .model import GRAVITY, NQ, Biped

FORMAT = "biped_oc.gait_library/1"
LIBRARY_FRICTION = 0.6
"""The library's gaits keep their single-support friction ratio within this fraction of mu, 0.42
(the shipped gait's request has 0.5, 0.35): with 0.5 a 10 deg slope's gait could not be designed
(it needed 0.351). Five gaits of the shipped library sit on the bound (+5 and +10 N, -2, +8 and
+10 deg). Still inside the constrained controller's cone (0.6)."""
COMBINED_KEPT = 8
"""Combined references a library keeps (about 1.3 MB each)."""
FORCES = (-20.0, -15.0, -10.0, -5.0, 5.0, 10.0, 15.0, 20.0)
"""The shipped library's force axis [N] (flat ground), besides the shipped gait's 0."""
SLOPES_DEG = (-10.0, -8.0, -6.0, -4.0, -2.0, 2.0, 4.0, 6.0, 8.0, 10.0)
"""The shipped library's slope axis [deg] (no force), besides the shipped gait's 0."""


class GaitLibrary:
    """Gaits of one request under a force axis and a slope axis (see the module docstring).

    Args:
        base: the shipped gait (force 0 on flat ground), whose robot is the nominal one.
        forces: ``{F [N]: gait}`` designed on flat ground under the COM force F.
        slopes: ``{gamma [rad]: gait}`` designed on the slope gamma without force.
        info: how the library was made (free-form, JSON-able).

    Raises:
        GaitError: a gait of another step time, margin or reference extension than the base's,
            or one whose recorded environment is not its key.
    """

    def __init__(self, base: Gait, forces: dict, slopes: dict, info: dict | None = None):
        self.base = base
        self.info = dict(info or {})
        for name, axis in (("force", forces), ("slope", slopes)):
            for x, g in axis.items():
                if (g.T, g.params.margin, g.extension, g.degree) != (base.T, base.params.margin, base.extension, base.degree):
                    raise GaitError(f"the library's gait at {name} {x:g} has T = {g.T:.6g} s, margin {g.params.margin:g}, "
                                    f"extension {g.extension!r}, degree {g.degree}; the base gait's are {base.T:.6g} s, "
                                    f"{base.params.margin:g}, {base.extension!r}, {base.degree}")
                if abs(getattr(g.robot, name) - x) > 1e-12 or getattr(g.robot, "slope" if name == "force" else "force"):
                    raise GaitError(f"the library's gait at {name} {x:g} was designed for force {g.robot.force:g} N, "
                                    f"slope {g.robot.slope:g} rad")
        self._axes = tuple(self._axis(axis) for axis in (forces, slopes))
        self._combined: dict = {}

    def __reduce__(self):
        # a process pool pickles the library with every task: a worker builds its gaits (seconds)
        # once per record and extension, then takes them from _BUILT
        return (_rebuilt, (self.to_dict(), self.base, self.base.extension))

    def _axis(self, gaits: dict):
        keys = sorted(set(gaits) | {0.0})
        return np.array(keys), [self.base if k == 0.0 else gaits[k] for k in keys]

    @property
    def forces(self) -> np.ndarray:
        """The force axis [N], with 0."""
        return self._axes[0][0]

    @property
    def slopes(self) -> np.ndarray:
        """The slope axis [rad], with 0."""
        return self._axes[1][0]

    @property
    def slope_gaits(self) -> list:
        """The gaits of the slope axis' nodes (:attr:`slopes`), the base gait at 0."""
        return self._axes[1][1]

    def with_extension(self, extension: str) -> "GaitLibrary":
        """The same library with another reference beyond T (every gait's variant)."""
        if extension == self.base.extension:
            return self
        (F, gF), (S, gS) = self._axes
        return GaitLibrary(self.base.with_extension(extension),
                           {f: g.with_extension(extension) for f, g in zip(F, gF) if f != 0.0},
                           {s: g.with_extension(extension) for s, g in zip(S, gS) if s != 0.0}, self.info)

    @staticmethod
    def _weights(axis, x: float) -> dict:
        """``{index: weight}`` of the linear interpolation at x on the axis (clamped at its ends)."""
        keys, gaits = axis
        if keys.size == 1:  # an axis with the base gait only
            return {0: 1.0}
        x = min(max(x, keys[0]), keys[-1])
        i = min(int(np.searchsorted(keys, x, side="right")) - 1, keys.size - 2)
        w = (x - keys[i]) / (keys[i + 1] - keys[i])
        return {i: 1.0 - w, i + 1: w}

    def reference(self, force: float = 0.0, slope: float = 0.0) -> Gait:
        """The gait for a COM force [N] and a slope [rad]: ``q_d(F, 0) + q_d(0, gamma) - q_d(0, 0)``,
        each axis interpolated (clamped at its ends); the base gait itself at (0, 0)."""
        force = val.scalar(force, "force estimate [N]")
        slope = val.scalar(slope, "slope estimate [rad]", -math.pi / 4, math.pi / 4)
        key = tuple(min(max(x, axis[0][0]), axis[0][-1]) for axis, x in zip(self._axes, (force, slope)))
        if key in self._combined:
            return self._combined[key]
        parts = [(axis[1][i], w) for axis, x in zip(self._axes, key) for i, w in self._weights(axis, x).items()]
        merged: dict = {}  # id -> [gait, weight]: the base gait is on both axes
        for g, w in parts + [(self.base, -1.0)]:
            merged.setdefault(id(g), [g, 0.0])[1] += w
        terms = [(g, w) for g, w in merged.values() if w]
        g = terms[0][0] if len(terms) == 1 else Gait.combination(terms, f"library reference at force {force:.6g} N, "
                                                                        f"slope {slope:.6g} rad")
        if len(self._combined) >= COMBINED_KEPT:  # each walked step asks for a new one: keep the last few
            self._combined.pop(next(iter(self._combined)))
        self._combined[key] = g
        return g

    def summary(self) -> dict:
        """What a result file records of the library: its axes and the gait it was built around."""
        return {"base": self.base.digest(), "forces": self.forces.tolist(), "slopes": self.slopes.tolist(),
                "extension": self.base.extension}

    # ------------------------------------------------------------------ files
    def to_dict(self) -> dict:
        (F, gF), (S, gS) = self._axes
        return _record(self.base, self.info, [g.to_dict() for f, g in zip(F, gF) if f != 0.0],
                       [g.to_dict() for s, g in zip(S, gS) if s != 0.0])

    def save(self, path) -> Path:
        """Write the library as JSON (atomically)."""
        from .io import write_json_atomic

        return write_json_atomic(path, self.to_dict())

    @classmethod
    def from_dict(cls, d: dict, base: Gait, *, source: str = "gait library") -> "GaitLibrary":
        """The library of :meth:`to_dict`'s record around ``base`` (checked: its digest and robot)."""
        if not isinstance(d, dict) or d.get("format") != FORMAT:
            raise FileFormatError(f"{source} is not a biped_oc gait library (format "
                                  f"{d.get('format') if isinstance(d, dict) else type(d).__name__!r}, expected {FORMAT!r})")
        if d.get("base_digest") != base.digest():
            raise FileFormatError(f"{source} was designed around the gait {d.get('base_digest')!r}, not around "
                                  f"{base.digest()!r}")
        if d.get("robot") != base.robot.identity():
            raise FileFormatError(f"{source} was designed for the robot {d.get('robot')}, not {base.robot.identity()}")
        robot = base.robot
        try:
            forces = {float(g["robot"]["force"]): Gait.from_dict(g, robot.with_environment(force=float(g["robot"]["force"])),
                                                                 source=source) for g in d["forces"]}
            slopes = {float(g["robot"]["slope"]): Gait.from_dict(g, robot.with_environment(slope=float(g["robot"]["slope"])),
                                                                 source=source) for g in d["slopes"]}
        except (KeyError, TypeError, ValueError) as exc:
            raise FileFormatError(f"{source} is incomplete or malformed ({type(exc).__name__}: {exc})") from exc
        return cls(base, forces, slopes, d.get("info"))

    @classmethod
    def load(cls, path, base: Gait) -> "GaitLibrary":
        """The library of a file :meth:`save` wrote, around ``base`` (built anew: see :func:`shipped_library`)."""
        return cls.from_dict(_read(path), base, source=str(path))


def _record(base: Gait, info: dict, forces: list, slopes: list) -> dict:
    """The library file's record: its gaits' records (:meth:`Gait.to_dict`) around ``base``."""
    return {"format": FORMAT, "base_digest": base.digest(), "robot": base.robot.identity(), "info": info,
            "forces": forces, "slopes": slopes}


_BUILT: dict = {}  # (record digest, base digest) -> a library built in this process (its gaits take seconds)


def _rebuilt(record: dict, base: Gait, extension: str, source: str = "gait library") -> "GaitLibrary":
    """The library of ``record`` around ``base`` with ``extension``, built once per process."""
    key = (hashlib.sha256(json.dumps(record, sort_keys=True).encode()).hexdigest(), base.digest())
    if key not in _BUILT:
        _BUILT[key] = GaitLibrary.from_dict(record, base.with_extension("polynomial"), source=source)
    return _BUILT[key].with_extension(extension)


def _read(path: Path) -> dict:
    try:
        return json.loads(Path(path).read_text())
    except (OSError, json.JSONDecodeError) as exc:
        raise FileFormatError(f"cannot read the gait library {path}: {exc}") from exc


def library_path(robot: Biped) -> Path:
    """Where the shipped library of a shipped robot is (``<name>_library.json``)."""
    return gaits_dir() / f"{robot.name}_library.json"


def shipped_library(base: Gait) -> GaitLibrary:
    """The shipped library around the shipped gait ``base`` (built once per process for each
    file content and gait: every gait object of the same digest shares it), or
    :class:`FileFormatError` if the robot has none."""
    path = library_path(base.robot)
    if not path.is_file():
        raise FileFormatError(f"no gait library is shipped for the robot {base.robot.name!r} ({path}); make one with "
                              f"python apps/gait_library.py")
    return _rebuilt(_read(path), base, base.extension, source=str(path))


# --------------------------------------------------------------------------- design
def _design_chain(args):
    """Design the gaits of one half axis in order, each from the one before (continuation)."""
    from .gait_design import design_gait

    robot, spec, start, kind, values = args
    out = []
    for x in values:
        try:
            g = design_gait(robot.with_environment(**{kind: x}), spec, start=start).gait
        except GaitError as exc:
            where = f"force {x:g} N" if kind == "force" else f"slope {math.degrees(x):g} deg"
            raise GaitError(f"the library's gait at {where}: {exc}") from exc
        out.append(g.to_dict())
        start = g.params
    return out


def design_library(base: Gait, spec, forces=FORCES, slopes_deg=SLOPES_DEG, *, executor: Executor | None = None,
                   progress=None) -> GaitLibrary:
    """Design the library of ``base`` (the shipped gait) with the request ``spec``: the gaits of
    each half axis (negative and positive forces, slopes) in order of distance from 0, each
    started from the one before; the four chains run side by side on ``executor``.

    Raises:
        GaitError: a gait of the library could not be designed (its environment is named).
    """
    robot = base.robot.with_environment(force=0.0, slope=0.0)
    chains = []
    for kind, values in (("force", [float(f) for f in forces]), ("slope", [math.radians(s) for s in slopes_deg])):
        for sign in (-1, 1):
            half = sorted((x for x in values if x * sign > 0), key=abs)
            if half:
                chains.append((robot, spec, base.params, kind, half))
    runner = executor.map if executor is not None else map
    records = {}
    for (_, _, _, kind, half), out in zip(chains, runner(_design_chain, chains)):
        for x, d in zip(half, out):
            records[(kind, x)] = d
            if progress is not None:
                progress(kind, x)
    info = {"spec": asdict(spec), "made_by": "biped_oc.library.design_library (gait_design.design_gait, continuation "
                                             "from the shipped gait along each half axis)"}
    return GaitLibrary.from_dict(_record(base, info, *([records[k] for k in sorted(records) if k[0] == kind]
                                                        for kind in ("force", "slope"))), base)


# --------------------------------------------------------------------------- estimate
def estimate_environment(robot: Biped, rho, q, v, q_minus) -> tuple[float, float]:
    """``(F [N], gamma [rad])`` from one single-support step (see the module docstring).

    Args:
        robot: the biped (its geometry and masses; its own environment is not used).
        rho: ``(N,)`` phases of the step's samples [s], increasing, from its start to its landing.
        q, v: ``(N, 5)`` the states there.
        q_minus: ``(5,)`` the pre-impact configuration (the landing).

    Raises:
        StateError: fewer than 2 samples, a step of no duration, or a centre of mass that
            never rises above the stance foot (no force can be read from it).
    """
    rho = np.asarray(rho, dtype=float)
    q, v = np.asarray(q, dtype=float), np.asarray(v, dtype=float)
    if rho.ndim != 1 or rho.size < 2 or q.shape != (rho.size, NQ) or v.shape != (rho.size, NQ):
        raise StateError(f"the estimate needs N >= 2 phases (N,) and states (N, 5); got {rho.shape}, {q.shape}, {v.shape}")
    if not rho[-1] > rho[0]:
        raise StateError(f"the step to estimate from has no duration (phases {rho[0]:.6g} to {rho[-1]:.6g} s)")
    com = np.array([robot.com(qi) for qi in q])
    lever = np.trapezoid(com[:, 1], rho)
    if not lever > 0:
        raise StateError("the centre of mass is not above the stance foot over the step: no force estimate")
    L0 = robot.angular_momentum_about(q[0], v[0], (0.0, 0.0))
    L1 = robot.angular_momentum_about(q[-1], v[-1], (0.0, 0.0))
    force = (L1 - L0 - robot.total_mass * GRAVITY * np.trapezoid(com[:, 0], rho)) / lever
    p = robot.points(val.vector(q_minus, NQ, "q_minus"))["swing_foot"]
    return float(force), float(math.atan2(p[1], p[0]))
