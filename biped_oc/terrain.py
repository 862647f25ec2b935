"""Ground that is not flat: a terrain profile ``z = h(x)`` in the world's (x, z) plane.

A :class:`Terrain` is a polyline through vertices ``(x_i, z_i)`` [m], ``x`` nondecreasing; two
vertices at the same ``x`` make a vertical riser (a step up or down). Beyond its first and last
vertices the ground continues along the end segments. Given to
:func:`~biped_oc.simulation.simulate` (``terrain=``) it replaces the paper's ground line through
the stance foot:

* the landing is the swing foot's first downward crossing of the terrain (its **clearance**:
  the signed distance to the terrain, positive above; the distance is continuous across a
  riser, so the integrators' event location works on it as on a line);
* a swing foot that meets a riser, or ground steeper than 45 degrees, trips (a fall with the
  riser's position);
* the stance foot's friction cone and the landing's A2 check use the local ground (the
  segment under the foot); the hip's fall check is its clearance over the terrain;
* the controller stays blind: it knows only its own state (the gait library's estimate reads
  the slope from it, :mod:`biped_oc.library`).

Only this library's engine walks on terrain (MuJoCo's walk has its ground plane).
"""

from __future__ import annotations

import hashlib
import json
import math
from bisect import bisect_left, bisect_right

import numpy as np

from . import _validation as val
from .exceptions import StateError
from .model import MAX_SLOPE

_REACH = 1e3
"""How far the end segments are continued [m] (beyond: a clear error, not a silent ground)."""
SCUFF = "swing foot scuffed the ground behind the stance foot"
"""The fall of a swing foot that meets the ground behind the stance foot (on a terrain: unless
it is a riser, a trip)."""
_TIE = 1e-9
"""Distances [m] within which two segments are equally near (a foot on a corner)."""


class Terrain:
    """A ground profile: a polyline through ``points`` ``(n, 2)`` world (x, z) [m].

    Build one with :meth:`flat`, :meth:`slope`, :meth:`step`, :meth:`random` or from its
    vertices (``Terrain([(x0, z0), (x1, z1), ...])``). Immutable.

    Args:
        points: at least two vertices, ``x`` nondecreasing, no two consecutive points equal,
            at most two at the same ``x`` (a riser), the first and last segments not vertical.
        name: a short label (results and the viewer print it).
        spec: what made it (a factory's arguments), kept in :meth:`to_dict`.
    """

    def __init__(self, points, *, name: str = "profile", spec: dict | None = None):
        P = np.asarray(points, dtype=float) if not isinstance(points, np.ndarray) else points.astype(float)
        if P.ndim != 2 or P.shape[1] != 2 or P.shape[0] < 2:
            raise StateError(f"terrain points must be an (n >= 2, 2) array of (x, z) [m], got shape {P.shape}")
        if not np.all(np.isfinite(P)):
            raise StateError("terrain points have non-finite entries")
        dx, dz = np.diff(P[:, 0]), np.diff(P[:, 1])
        if np.any(dx < 0):
            i = int(np.flatnonzero(dx < 0)[0])
            raise StateError(f"terrain x must be nondecreasing: x[{i + 1}] = {P[i + 1, 0]:.6g} < x[{i}] = {P[i, 0]:.6g}")
        if np.any((dx == 0) & (dz == 0)):
            i = int(np.flatnonzero((dx == 0) & (dz == 0))[0])
            raise StateError(f"terrain points {i} and {i + 1} are the same point ({P[i, 0]:.6g}, {P[i, 1]:.6g})")
        riser = dx == 0
        if riser[0] or riser[-1]:
            raise StateError("the first and last terrain segments must not be vertical (the ground continues along them)")
        if np.any(riser[1:] & riser[:-1]):
            raise StateError("two consecutive vertical terrain segments: join them into one riser")
        ends = [P[0] - _REACH * (P[1] - P[0]) / dx[0], P[-1] + _REACH * (P[-1] - P[-2]) / dx[-1]]
        self.points = P.copy()
        self.points.flags.writeable = False
        self._P = np.vstack([ends[0], P, ends[1]])
        self._X = self._P[:, 0]
        self._D = np.diff(self._P, axis=0)
        self._riser = self._D[:, 0] == 0
        # plain floats for the event functions' hot path: vertex x, and (x0, z0, dx, dz, |d|^2) per segment
        self._xs = self._X.tolist()
        self._seg = [(float(a), float(b), float(c), float(d), float(c * c + d * d))
                     for (a, b), (c, d) in zip(self._P[:-1], self._D)]
        self._angle = np.arctan2(self._D[:, 1], self._D[:, 0])
        self.name = str(name)
        self.spec = dict(spec or {"kind": "profile"})

    # ------------------------------------------------------------------ factories
    @classmethod
    def flat(cls, height: float = 0.0) -> "Terrain":
        """Level ground at ``height`` [m]."""
        h = val.scalar(height, "terrain height [m]")
        return cls([(-1.0, h), (1.0, h)], name="flat", spec={"kind": "flat", "height": h})

    @classmethod
    def slope(cls, angle: float) -> "Terrain":
        """A plane of slope ``angle`` [rad] (uphill positive) through the origin: the same ground
        as ``simulate(..., slope=angle)`` for a walk that starts at the origin."""
        a = val.scalar(angle, "terrain slope [rad]", -MAX_SLOPE, MAX_SLOPE)
        return cls([(-1.0, -np.tan(a)), (1.0, np.tan(a))], name=f"slope {np.degrees(a):.3g} deg",
                   spec={"kind": "slope", "angle": a})

    @classmethod
    def step(cls, x: float, height: float) -> "Terrain":
        """Level ground at 0 with one step at world position ``x`` [m]: up by ``height`` [m]
        (> 0) or down (< 0)."""
        x = val.scalar(x, "step position x [m]")
        h = val.scalar(height, "step height [m]", -1.0, 1.0)
        if h == 0:
            return cls.flat()
        return cls([(x - 1.0, 0.0), (x, 0.0), (x, h), (x + 1.0, h)], name=f"step {100 * h:+.3g} cm at {x:g} m",
                   spec={"kind": "step", "x": x, "height": h})

    @classmethod
    def random(cls, seed: int = 0, height: float = 0.015, slope: float = np.radians(3.0), *, start: float = 0.3,
               length: float = 60.0, segment: tuple[float, float] = (0.25, 0.75)) -> "Terrain":
        """Seeded rough ground: level for ``x < start`` [m], then segments of random length in
        ``segment`` [m], each with a slope drawn from U(-slope, slope) [rad] and starting with a
        step drawn from U(-height, height) [m], for ``length`` [m]; level after.

        A seed is a terrain: numpy's PCG64 draws (its :meth:`digest` is in every result's record)."""
        seed = val.integer(seed, "terrain seed", 0)
        height, slope = val.scalar(height, "terrain height spread [m]"), val.scalar(slope, "terrain slope spread [rad]")
        if not (0.0 <= height < 1.0 and 0.0 <= slope < MAX_SLOPE):
            raise StateError(f"terrain spreads must be a height in [0, 1) m and a slope in [0, 45) deg, got {height:.4g} m "
                             f"and {np.degrees(slope):.4g} deg")
        start, length = val.scalar(start, "terrain start [m]"), val.scalar(length, "terrain length [m]", 0.0)
        lo, hi = (val.scalar(s, "terrain segment length [m]", 0.0) for s in segment)
        if hi < lo:
            raise StateError(f"terrain segment lengths must be (shortest, longest), got {segment}")
        rng = np.random.default_rng(seed)
        pts = [(start - 1.0, 0.0), (start, 0.0)]
        x, z = start, 0.0
        while x < start + length:
            z += rng.uniform(-height, height)
            if z != pts[-1][1]:
                pts.append((x, z))
            L = rng.uniform(lo, hi)
            x, z = x + L, z + L * np.tan(rng.uniform(-slope, slope))
            pts.append((x, z))
        pts.append((x + 1.0, z))
        return cls(pts, name=f"random #{seed} (+-{100 * height:.3g} cm, +-{np.degrees(slope):.3g} deg)",
                   spec={"kind": "random", "seed": seed, "height": height, "slope": slope, "start": start,
                         "length": length, "segment": [lo, hi]})

    @classmethod
    def of(cls, spec) -> "Terrain":
        """A terrain from a :class:`Terrain`, a :meth:`to_dict` record, or a CLI string:
        ``flat[:CM]``, ``slope:DEG``, ``step:X:CM`` (a step at X m of CM cm, negative down),
        ``random:SEED[:CM[:DEG]]``."""
        if isinstance(spec, Terrain):
            return spec
        if isinstance(spec, dict):
            return cls.from_dict(spec)
        if isinstance(spec, str):
            return _parse(spec)
        raise StateError(f"terrain must be a Terrain, a dict or a string like 'step:2.0:-4', got {spec!r}")

    # ------------------------------------------------------------------ geometry
    def height(self, x) -> float:
        """Ground height ``h(x)`` [m] (at a riser, the upper level)."""
        x = float(x)
        return max(self._height(x, "left"), self._height(x, "right"))

    def _height(self, x: float, side: str) -> float:
        """The height of the segment just left (``side="left"``: ``x0 < x <= x1``) or right
        (``"right"``: ``x0 <= x < x1``) of ``x``: never a riser."""
        X = self._xs
        i = (bisect_left if side == "left" else bisect_right)(X, x) - 1
        i = min(max(i, 0), len(X) - 2)
        x0, z0, dx, dz = self._seg[i][:4]
        return z0 + dz * (x - x0) / dx

    def _near(self, x: float, z: float):
        """The segments that may hold the point of the terrain nearest to (x, z), and the vertical
        offset of the point over the ground (its sign is the clearance's)."""
        dz = z - max(self._height(x, "left"), self._height(x, "right"))
        r = abs(dz) + 1e-12
        X = self._xs
        idx = range(max(bisect_left(X, x - r) - 1, 0), min(bisect_right(X, x + r), len(X) - 1))
        if not idx or not X[0] < x < X[-1]:
            raise StateError(f"the point ({x:.6g}, {z:.6g}) m is beyond the terrain's reach "
                             f"({X[0]:.6g} to {X[-1]:.6g} m)")
        return idx, dz

    def _distance(self, i: int, x: float, z: float) -> float:
        x0, z0, dx, dz, L2 = self._seg[i]
        s = min(max(((x - x0) * dx + (z - z0) * dz) / L2, 0.0), 1.0)
        return math.hypot(x0 + s * dx - x, z0 + s * dz - z)

    def clearance(self, p) -> float:
        """Signed distance [m] of the world point ``p`` = (x, z) to the terrain: positive above
        it, negative inside the ground (continuous everywhere, risers included)."""
        x, z = float(p[0]), float(p[1])
        idx, dz = self._near(x, z)
        if dz == 0.0:
            return 0.0
        return math.copysign(min(self._distance(i, x, z) for i in idx), dz)

    def surface(self, p) -> tuple[float, bool, float]:
        """The ground nearest the world point ``p``: ``(slope [rad], is_riser, x [m])`` of its
        segment (``x`` the segment's start); a corner's walkable segment is preferred."""
        x, z = float(p[0]), float(p[1])
        idx, _ = self._near(x, z)
        d = {i: self._distance(i, x, z) for i in idx}
        least = min(d.values())
        near = [i for i in idx if d[i] <= least + _TIE]
        walk = [i for i in near if not self._riser[i]]
        i = walk[0] if walk else near[0]
        return float(self._angle[i]), bool(self._riser[i]), float(self._P[i, 0])

    def slope_under(self, p) -> float:
        """Slope [rad] of the walkable ground nearest the world point ``p`` (a foot's ground)."""
        return self.surface(p)[0]

    def segments(self, x0: float, x1: float) -> np.ndarray:
        """The terrain between world positions ``x0 < x1`` [m] as segments ``(S, 2, 2)`` (the viewer)."""
        X = self._X
        inner = self._P[(X > x0) & (X < x1)]
        pts = np.vstack([(x0, self._height(x0, "right")), inner, (x1, self._height(x1, "left"))])
        return np.stack([pts[:-1], pts[1:]], axis=1)

    # ------------------------------------------------------------------ the simulation's view
    def events(self, robot, stance_foot: np.ndarray) -> "TerrainEvents":
        """The event coordinates of a step of ``robot`` whose stance foot is at the world point
        ``stance_foot`` on this terrain (:class:`TerrainEvents`)."""
        return TerrainEvents(self, robot, stance_foot)

    def landing(self, p) -> tuple[float, str | None]:
        """A swing foot touching the terrain at the world point ``p``: the slope [rad] of the
        ground it lands on, and why it cannot (a riser: a trip; ground steeper than 45 deg), or None."""
        slope, riser, x0 = self.surface(p)
        if riser:
            return slope, f"tripped: the swing foot struck the riser of a step at x = {x0:.3f} m (foot at height {p[1]:.4g} m)"
        if abs(slope) >= MAX_SLOPE:
            return slope, f"the swing foot met ground steeper than 45 deg ({np.degrees(slope):.3g} deg) at x = {p[0]:.3f} m"
        return slope, None

    def check_state(self, robot, q, stance_foot, *, foot_tolerance: float, what: str = "state") -> None:
        """:meth:`biped_oc.model.Biped.check_state` on this terrain: the stance foot on the ground,
        knees, hip and torso above it, the trailing foot at most ``foot_tolerance`` [m] inside."""
        foot_w = np.asarray(stance_foot, dtype=float)
        c = self.clearance(foot_w)
        if abs(c) > 1e-9:
            raise StateError(f"{what}: the stance foot at ({foot_w[0]:.4g}, {foot_w[1]:.4g}) m is not on the terrain "
                             f"({c:+.4g} m from it; the ground there is at {self.height(foot_w[0]):.4g} m)")
        slope, riser, _ = self.surface(foot_w)
        if riser or abs(slope) >= MAX_SLOPE:
            raise StateError(f"{what}: the stance foot at ({foot_w[0]:.4g}, {foot_w[1]:.4g}) m stands on "
                             + ("a riser" if riser else f"ground of {np.degrees(slope):.3g} deg") + ", not on walkable ground")
        pts = robot.points(q)
        for name in ("stance_knee", "hip", "torso_top", "swing_knee"):
            h = self.clearance(foot_w + pts[name])
            if h < 0:
                raise StateError(f"{what} is under the ground: {name} {-h:.4g} m inside the terrain")
        h = self.clearance(foot_w + pts["swing_foot"])
        if h < -foot_tolerance:
            raise StateError(f"{what} is under the ground: the trailing foot is {-h:.4g} m inside the terrain "
                             f"(tolerance {foot_tolerance} m)")

    # ------------------------------------------------------------------ records
    def to_dict(self) -> dict:
        return {"name": self.name, "spec": self.spec, "points": self.points.tolist(), "digest": self.digest()}

    @classmethod
    def from_dict(cls, d: dict) -> "Terrain":
        try:
            return cls(d["points"], name=d.get("name", "profile"), spec=d.get("spec"))
        except KeyError as exc:
            raise StateError(f"a terrain record needs its points, got keys {sorted(d)}") from exc

    def digest(self) -> str:
        """SHA-256 (16 hex digits) of the vertices."""
        return hashlib.sha256(json.dumps(self.points.tolist()).encode()).hexdigest()[:16]

    def __eq__(self, other) -> bool:
        return isinstance(other, Terrain) and np.array_equal(self.points, other.points)

    def __hash__(self) -> int:
        return hash(self.digest())

    def __repr__(self) -> str:
        return f"Terrain({self.name!r}, {self.points.shape[0]} vertices)"


class TerrainEvents:
    """One step's event coordinates on a terrain, called as
    :meth:`biped_oc.model.Biped.event_coordinates` is on a ground line: ``events(q)`` is (swing
    foot along the stance foot's ground, the swing foot's clearance, the hip's clearance) [m]."""

    def __init__(self, terrain: Terrain, robot, stance_foot):
        self.terrain, self.robot = terrain, robot
        self.stance_foot = np.array(stance_foot, dtype=float)

    def __call__(self, q: np.ndarray) -> np.ndarray:
        foot, hip = self.robot.event_points(q)
        T, f = self.terrain, self.stance_foot
        return np.array([self.robot.tangent @ foot, T.clearance(f + foot), T.clearance(f + hip)])

    def scuff(self, q: np.ndarray) -> str:
        """What the swing foot met behind the stance foot at ``q`` (a fall's reason)."""
        _, riser, x = self.terrain.surface(self.stance_foot + self.robot.event_points(q)[0])
        if riser:
            return f"tripped: the swing foot struck the riser of a step at x = {x:.3f} m behind the stance foot"
        return SCUFF


def scuff_reason(events, q) -> str:
    """Why a swing foot met the ground behind the stance foot at ``q`` (``events``: a step's event
    coordinates): a scuff, or on a terrain (:meth:`Terrain.events`) the riser it tripped on."""
    return events.scuff(q) if hasattr(events, "scuff") else SCUFF


def _parse(s: str) -> Terrain:
    kind, *args = s.strip().split(":")
    try:
        nums = [float(a) for a in args]
    except ValueError as exc:
        raise StateError(f"terrain {s!r}: the numbers after {kind!r} must be numbers") from exc
    forms = {"flat": (0, 1), "slope": (1, 1), "step": (2, 2), "random": (1, 3)}
    if kind not in forms or not forms[kind][0] <= len(nums) <= forms[kind][1]:
        raise StateError(f"terrain {s!r} is not one of: flat[:CM], slope:DEG, step:X_M:HEIGHT_CM, random:SEED[:CM[:DEG]]")
    if kind == "flat":
        return Terrain.flat(*(n / 100.0 for n in nums))
    if kind == "slope":
        return Terrain.slope(np.radians(nums[0]))
    if kind == "step":
        return Terrain.step(x=nums[0], height=nums[1] / 100.0)
    seed = nums[0]
    if seed != int(seed):
        raise StateError(f"terrain {s!r}: the seed must be an integer")
    kw = {}
    if len(nums) > 1:
        kw["height"] = nums[1] / 100.0
    if len(nums) > 2:
        kw["slope"] = np.radians(nums[2])
    return Terrain.random(seed=int(seed), **kw)
