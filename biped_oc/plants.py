"""Plants that are not the controller's model: robots drawn around a nominal one, joint friction.

A controller runs on its model (:class:`~biped_oc.model.Biped`); a real robot differs from it
by 10-20 % in its masses, centres of mass, inertias and motor armature, and its joints have
friction the model does not know. A :class:`Plant` is what :func:`~biped_oc.simulation.simulate`
integrates when it is given one (``plant=``): a rigid-body robot and an optional
:class:`JointFriction`, an unmodelled torque at the actuated joints.

:func:`draw_plants` draws robots around a nominal one, seeded, with the spreads of a
:class:`ModelSpread`: each link kind's mass times ``U(1 - mass, 1 + mass)``, its centre of mass
moved along the link by ``U(-com, com)`` [m] (kept on the link), its rotational inertia about
the centre of mass times ``U(1 - inertia, 1 + inertia)`` (a point mass stays one), the armature
of every motor times ``U(1 - armature, 1 + armature)``. Both legs are drawn alike: the legs of
the hybrid model must stay identical for its relabelling at the impact. Each drawn robot is
checked (a positive mass, a centre of mass on its link, a non-negative inertia, the Pinocchio
topology check, a mass matrix that stays positive definite along the gait's configurations)
and records what was drawn (:meth:`Plant.to_dict`).
"""

from __future__ import annotations

from dataclasses import dataclass, field

import numpy as np

from . import _validation as val
from .exceptions import ModelError, StateError
from .model import LINKS, NQ, NU, Biped, LinkParameters


@dataclass(frozen=True)
class JointFriction:
    """Friction at the four actuated joints, a torque the controller's model does not have.

    ``tau_i = -viscous_i v_i - coulomb_i tanh(v_i / smoothing)`` on joint ``q[i + 1]`` (the
    Coulomb part smoothed over ``smoothing`` [rad/s], so that the plant stays an ODE). The
    coefficients are per physical joint kind, knee and hip, the same on both legs.

    Attributes:
        viscous: (knee, hip) [N m s/rad].
        coulomb: (knee, hip) [N m].
        smoothing: the velocity over which the Coulomb torque reaches 76 % of its value [rad/s].
    """

    viscous: tuple = (0.0, 0.0)
    coulomb: tuple = (0.0, 0.0)
    smoothing: float = 0.01

    def __post_init__(self):
        for name in ("viscous", "coulomb"):
            v = val.vector(np.broadcast_to(np.asarray(getattr(self, name), dtype=float), (2,)), 2, f"joint friction {name}")
            if np.any(v < 0):
                raise StateError(f"joint friction {name} must be >= 0, got {v}")
            object.__setattr__(self, name, tuple(float(x) for x in v))
        object.__setattr__(self, "smoothing", val.scalar(self.smoothing, "Coulomb smoothing velocity [rad/s]", 0.0))
        # per actuated joint q1..q4: stance knee, stance hip, swing hip, swing knee
        object.__setattr__(self, "_b", np.array([self.viscous[0], self.viscous[1], self.viscous[1], self.viscous[0]]))
        object.__setattr__(self, "_c", np.array([self.coulomb[0], self.coulomb[1], self.coulomb[1], self.coulomb[0]]))

    def torque(self, v: np.ndarray) -> np.ndarray:
        """The friction torque ``(4,)`` [N m] on the actuated joints at joint velocities ``v`` ``(5,)``."""
        va = v[1:]
        return -self._b * va - self._c * np.tanh(va / self.smoothing)

    def to_dict(self) -> dict:
        return {"viscous": list(self.viscous), "coulomb": list(self.coulomb), "smoothing": self.smoothing}


@dataclass(frozen=True, eq=False)
class Plant:
    """What the simulation integrates: a rigid-body robot and, optionally, joint friction.

    Attributes:
        robot: the plant's :class:`~biped_oc.model.Biped` (its environment is the simulation's).
        friction: :class:`JointFriction` or None.
        record: how it was made (the draw: index, seed, factors), JSON-able.
    """

    robot: Biped
    friction: JointFriction | None = None
    record: dict = field(default_factory=dict)

    def __post_init__(self):
        if not isinstance(self.robot, Biped):
            raise StateError(f"a plant's robot must be a Biped, got {type(self.robot).__name__}")
        if self.friction is not None and not isinstance(self.friction, JointFriction):
            raise StateError(f"a plant's friction must be a JointFriction, got {type(self.friction).__name__}")

    @classmethod
    def of(cls, spec) -> "Plant":
        """A plant from a :class:`Plant` or a :class:`~biped_oc.model.Biped` (no friction)."""
        if isinstance(spec, Plant):
            return spec
        if isinstance(spec, Biped):
            return cls(spec)
        raise StateError(f"plant must be a Biped or a Plant (biped_oc.plants), got {type(spec).__name__}")

    def is_model_of(self, robot: Biped) -> bool:
        """Whether this plant is ``robot`` exactly (same description, no friction)."""
        return self.friction is None and self.robot.digest() == robot.digest()

    def to_dict(self) -> dict:
        return {"robot": self.robot.identity(), "links": self.robot.links.to_dict(),
                "armature": self.robot.armature.tolist(),
                "friction": None if self.friction is None else self.friction.to_dict(), "record": self.record}

    def write_urdf(self, path) -> "Path":
        """The plant's rigid-body robot as a URDF file (the nominal URDF with its links' masses,
        centres of mass and inertias replaced, through ``yourdfpy``): loadable by
        :meth:`~biped_oc.model.Biped.from_urdf` (give it the armature) and by any URDF tool.
        The joint friction is not a URDF property and is not written."""
        return write_links_urdf(self.robot, path)

    def label(self) -> str:
        if self.record.get("draw") is not None:
            return f"drawn robot {self.record['draw']} of {self.record.get('nominal', self.robot.name)!r}"
        return f"robot {self.robot.name!r}" + (" with joint friction" if self.friction is not None else "")


@dataclass(frozen=True)
class ModelSpread:
    """How far drawn robots spread around the nominal one (see the module docstring).

    Attributes:
        mass: relative spread of the link masses (0.2: x U(0.8, 1.2)).
        com: how far a centre of mass moves along its link [m].
        inertia: relative spread of the links' rotational inertias.
        armature: relative spread of the motors' armature.
        friction: joint friction drawn up to these coefficients, U(0, 1) times each
            (:class:`JointFriction`), or None: none.
    """

    mass: float = 0.2
    com: float = 0.02
    inertia: float = 0.2
    armature: float = 0.3
    friction: JointFriction | None = None

    def __post_init__(self):
        for name, hi in (("mass", 1.0), ("com", 0.5), ("inertia", 1.0), ("armature", 1.0)):
            object.__setattr__(self, name, val.scalar(getattr(self, name), f"model spread {name}", -1e-300, hi))

    @classmethod
    def percent(cls, p: float, com: float = 0.02, friction: JointFriction | None = None) -> "ModelSpread":
        """Masses and inertias within ``+-p`` percent, the armature within ``+-max(p, 30)`` percent (a
        motor's reflected inertia is known less well than a link's mass), centres of mass ``+-com``
        [m]: ``percent(20)`` is the default spread."""
        f = val.scalar(p, "spread [%]", -1e-300, 100.0) / 100.0
        return cls(f, com, f, max(f, 0.3), friction)

    def to_dict(self) -> dict:
        return {"mass": self.mass, "com": self.com, "inertia": self.inertia, "armature": self.armature,
                "friction": None if self.friction is None else self.friction.to_dict()}

    def label(self) -> str:
        fr = "" if self.friction is None else ", joint friction"
        return (f"masses x U({1 - self.mass:g}, {1 + self.mass:g}), centres of mass +-{100 * self.com:g} cm, "
                f"inertias x U({1 - self.inertia:g}, {1 + self.inertia:g}), armature x U({1 - self.armature:g}, "
                f"{1 + self.armature:g}){fr}")


def draw_plant(robot: Biped, spread: ModelSpread, rng: np.random.Generator, *, index: int = 0,
               check_configurations=None) -> Plant:
    """One robot drawn around ``robot`` (see the module docstring), checked.

    Args:
        check_configurations: ``(N, 5)`` configurations at which the drawn mass matrix must be
            positive definite (a gait's), or None.
    """
    nominal = robot.links
    lengths = np.array([robot.l_shin, robot.l_thigh, robot.l_torso])
    f_mass = 1.0 + spread.mass * rng.uniform(-1.0, 1.0, len(LINKS))
    d_com = spread.com * rng.uniform(-1.0, 1.0, len(LINKS))
    f_inertia = 1.0 + spread.inertia * rng.uniform(-1.0, 1.0, len(LINKS))
    f_arm = 1.0 + spread.armature * rng.uniform(-1.0, 1.0, NU // 2)  # knee, hip motors (both legs alike)
    com = np.clip(np.array(nominal.com) + d_com, 0.0, lengths)
    links = LinkParameters(tuple(np.array(nominal.mass) * f_mass), tuple(com), tuple(np.array(nominal.inertia) * f_inertia))
    arm = robot.armature * f_arm[[0, 1, 1, 0]]
    drawn = robot.with_links(links, armature=arm, name=f"{robot.name}~{index}")
    friction = None
    if spread.friction is not None:
        u = rng.uniform(0.0, 1.0, 4)
        fr = spread.friction
        friction = JointFriction(tuple(np.array(fr.viscous) * u[:2]), tuple(np.array(fr.coulomb) * u[2:]), fr.smoothing)
    if check_configurations is not None:
        for q in np.atleast_2d(check_configurations):
            if not np.all(np.linalg.eigvalsh(drawn.mass_matrix(q)) > 0):
                raise ModelError(f"drawn robot {index}: its mass matrix is not positive definite at q = {q}")
    record = {"draw": index, "nominal": robot.name, "nominal_digest": robot.digest(), "mass_factor": f_mass.tolist(),
              "com_offset": (com - np.array(nominal.com)).tolist(), "inertia_factor": f_inertia.tolist(),
              "armature_factor": f_arm.tolist(), "spread": spread.to_dict()}
    return Plant(drawn, friction, record)


def draw_plants(robot: Biped, n: int, seed: int = 1, spread: ModelSpread | None = None, gait=None) -> list[Plant]:
    """``n`` robots drawn around ``robot`` with ``spread`` (default: :class:`ModelSpread`'s +-20 %),
    from the seed (draw ``i`` is the same whatever ``n``). ``gait``: check each drawn mass matrix
    along its configurations."""
    n = val.integer(n, "number of drawn robots", 1)
    seed = val.integer(seed, "seed", 0)
    spread = spread or ModelSpread()
    qs = None
    if gait is not None:
        qs = gait.evaluate(np.linspace(0.0, gait.T, 11))[0].reshape(-1, NQ)
    return [draw_plant(robot, spread, np.random.default_rng([seed, i]), index=i, check_configurations=qs)
            for i in range(n)]


def write_links_urdf(robot: Biped, path) -> "Path":
    """``robot``'s URDF with its :attr:`~biped_oc.model.Biped.links` written into the links'
    ``<inertial>`` elements (both legs alike; a swing link's centre of mass is measured down
    from its upper joint), to ``path``."""
    from pathlib import Path

    import yourdfpy

    urdf = yourdfpy.URDF.load(str(robot.urdf), build_scene_graph=False, load_meshes=False)
    lengths = {"shin": robot.l_shin, "thigh": robot.l_thigh, "torso": robot.l_torso}
    L = robot.links
    names = {"shin": ("stance_shin", "swing_shin"), "thigh": ("stance_thigh", "swing_thigh"), "torso": ("torso",)}
    for kind, mass, com, inertia in zip(LINKS, L.mass, L.com, L.inertia):
        for i, name in enumerate(names[kind]):
            if name not in urdf.link_map or urdf.link_map[name].inertial is None:
                raise ModelError(f"{robot.urdf.name} has no link {name!r} with an <inertial> to write")
            inert = urdf.link_map[name].inertial
            inert.mass = float(mass)
            origin = np.eye(4)
            origin[2, 3] = com if i == 0 else com - lengths[kind]
            inert.origin = origin
            inert.inertia = np.diag([inertia, inertia, 0.0])
    path = Path(path)
    urdf.write_xml_file(str(path))
    return path
