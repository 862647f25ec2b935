"""The planar five-link biped on Pinocchio: SSP dynamics, DSP impact map, derivatives.

Paper: eq. (1)-(4). The robot description (a URDF whose root link is the stance
foot) is loaded twice:

* the **pinned** model (5 revolute joints, stance foot fixed at the origin) gives the
  single-support dynamics ``M(q) qdd + h(q, v) = B u`` (eq. 1) with CRBA / RNEA /
  ABA and their analytic derivatives;
* the **free** model (the same chain on two prismatic joints x, z, so the stance foot
  can leave the ground: assumption 2) gives the rigid, perfectly plastic impact at
  the swing foot with Pinocchio's contact-Jacobian impulse solve and its derivatives.

Coordinates (see the README table): ``q[0]`` is the absolute angle of the stance
shin from the vertical (the unactuated coordinate), ``q[1:]`` the relative angles of
stance knee, stance hip (torso w.r.t. stance thigh), swing hip (swing thigh w.r.t.
torso) and swing knee. All angles are rotations about the world +y axis, so a
positive angle tilts a link forward (+x, the walking direction). ``q = 0`` is the
upright pose with both legs straight and together.

Ground slope ``gamma`` [rad] (uphill positive) and a horizontal force ``F`` [N] at
the centre of mass are environment parameters. The force at the centre of mass is
the generalized force ``J_com^T F e_x``; it equals a uniform horizontal field of
``F / m_total`` on every mass, so it is folded into Pinocchio's gravity vector and
all RNEA/ABA derivatives include it exactly.
"""

from __future__ import annotations

import contextlib
import functools
import hashlib
import json
import os
import sys
import tempfile
import threading
from dataclasses import dataclass
from importlib import resources
from pathlib import Path

import numpy as np
import pinocchio as pin

from . import _validation as val
from .exceptions import ModelError, StateError

NQ = 5
"""Number of generalized coordinates of the pinned model."""
NU = 4
"""Number of actuators."""
GRAVITY = 9.81
"""Standard gravity [m/s^2]."""

#: Input matrix B (5, 4) of eq. (1): the four actuated joints are q[1:].
B = np.vstack([np.zeros((1, NU)), np.eye(NU)])

#: Relabelling of the legs at an impact, q+ = R q (and v+ = R v): the old swing leg
#: becomes the stance leg. R @ R = I.
R = np.array(
    [
        [1.0, 1.0, 1.0, 1.0, 1.0],
        [0.0, 0.0, 0.0, 0.0, -1.0],
        [0.0, 0.0, 0.0, -1.0, 0.0],
        [0.0, 0.0, -1.0, 0.0, 0.0],
        [0.0, -1.0, 0.0, 0.0, 0.0],
    ]
)

JOINT_NAMES = ("stance ankle (unactuated)", "stance knee", "stance hip", "swing hip", "swing knee")
POINT_NAMES = ("stance_foot", "stance_knee", "hip", "torso_top", "swing_knee", "swing_foot", "com")
MAX_SLOPE = np.pi / 4
"""Largest ground slope [rad]: beyond 45 degrees a point-foot walker is climbing, not walking."""
MAX_FORCE = 1e3
"""Largest COM push [N] accepted: about ten times the weight of the robots shipped; more is
a typo, not a disturbance."""

# Proximal settings for the constraint-model impulse API. With a planar robot the y
# row of a 3-D point contact is zero, so mu = 0 gives NaN; mu = 1e-12 changes the
# answer by ~1e-11 relative (see NOTES-ecosystem). Only the derivatives use it: the
# value comes from the exact two-row matrix API.
_PROX = pin.ProximalSettings(1e-15, 1e-12, 50)
_XZ = [0, 2]


def urdf_dir() -> Path:
    """Folder of the shipped URDF files (inside the installed package, or the source tree)."""
    packaged = resources.files("biped_oc") / "urdf"
    if packaged.is_dir():
        return Path(str(packaged))
    source = Path(__file__).resolve().parent.parent / "urdf"
    if source.is_dir():
        return source
    raise ModelError("cannot find the shipped urdf/ folder: reinstall biped-oc")


def default_urdf() -> Path:
    """Path of the shipped ``five_link_biped.urdf``."""
    return urdf_dir() / "five_link_biped.urdf"


@dataclass(frozen=True)
class ImpactResult:
    """Outcome of the DSP reset map (eq. 1) at one state.

    Attributes:
        q, v: state after the impact with the legs relabelled, shape ``(5,)`` [rad], [rad/s].
        impulse: impulse on the new stance foot (tangential, normal to the ground), ``(2,)`` [N s].
        trailing_velocity: velocity of the old stance foot right after the impact,
            (tangential, normal), ``(2,)`` [m/s]; it must lift off (normal > 0).
        q_minus, v_minus: state just before the impact, ``(5,)``.
    """

    q: np.ndarray
    v: np.ndarray
    impulse: np.ndarray
    trailing_velocity: np.ndarray
    q_minus: np.ndarray
    v_minus: np.ndarray

    def friction_ratio(self) -> float:
        """``|impulse_t / impulse_n|`` (``inf`` if the normal impulse is not positive)."""
        return abs(self.impulse[0] / self.impulse[1]) if self.impulse[1] > 0 else float("inf")

    def a2_violations(self, mu: float) -> list[str]:
        """Reasons why assumption A2 (no rebound, no slip) fails; empty if it holds."""
        out = []
        if not self.impulse[1] > 0:
            out.append(f"normal impulse {self.impulse[1]:.4g} N s is not positive")
        elif self.friction_ratio() > mu:
            out.append(f"impulse outside the friction cone: |I_t/I_n| = {self.friction_ratio():.4g} > mu = {mu}")
        if not self.trailing_velocity[1] > 0:
            out.append(f"trailing foot does not lift off (normal velocity {self.trailing_velocity[1]:.4g} m/s)")
        return out

    def a2_ok(self, mu: float) -> bool:
        """True when assumption A2 holds with friction coefficient ``mu``."""
        return not self.a2_violations(mu)


LINKS = ("shin", "thigh", "torso")
"""The link kinds of the identical-legs biped: both shins alike, both thighs alike, one torso."""
_LINK_JOINTS = {"shin": (1, 5), "thigh": (2, 4), "torso": (3,)}
"""Pinocchio joint indices of each link kind: (stance link, swing link)."""


@dataclass(frozen=True)
class LinkParameters:
    """Inertial parameters of the three link kinds (the legs are identical), each a ``(3,)`` tuple
    in the order of :data:`LINKS` (shin, thigh, torso).

    Attributes:
        mass: link masses [kg].
        com: distance of each link's centre of mass from its lower joint, along the link [m]
            (shin: from the foot; thigh: from the knee; torso: up from the hip).
        inertia: rotational inertia about the centre of mass, about the y axis [kg m^2].
    """

    mass: tuple
    com: tuple
    inertia: tuple

    def __post_init__(self):
        for name in ("mass", "com", "inertia"):
            v = val.vector(getattr(self, name), len(LINKS), f"link {name}")
            object.__setattr__(self, name, tuple(float(x) for x in v))
        if min(self.mass) <= 0:
            raise ModelError(f"link masses must be positive, got {dict(zip(LINKS, self.mass))} kg")
        if min(self.inertia) < 0:
            raise ModelError(f"link inertias must be >= 0, got {dict(zip(LINKS, self.inertia))} kg m^2")

    def to_dict(self) -> dict:
        return {"mass": list(self.mass), "com": list(self.com), "inertia": list(self.inertia)}

    @classmethod
    def from_dict(cls, d: dict) -> "LinkParameters":
        return cls(tuple(d["mass"]), tuple(d["com"]), tuple(d["inertia"]))


# --------------------------------------------------------------------------- generic contact impulse
def contact_jacobian(model: pin.Model, data: pin.Data, q: np.ndarray, frame_ids, rows=(0, 1, 2)) -> np.ndarray:
    """Stacked world-aligned translational Jacobians of point contacts, shape ``(len(rows) * k, nv)``."""
    pin.computeJointJacobians(model, data, q)
    pin.updateFramePlacements(model, data)
    return np.vstack([pin.getFrameJacobian(model, data, f, pin.LOCAL_WORLD_ALIGNED)[list(rows)] for f in frame_ids])


def contact_impulse(model: pin.Model, data: pin.Data, q, v, frame_ids, rows=(0, 1, 2)):
    """Rigid, perfectly plastic impact at point contacts (any Pinocchio model).

    Solves ``M (v+ - v-) = J^T Lambda``, ``J v+ = 0`` with Pinocchio's
    ``impulseDynamics`` on the contact Jacobian rows ``rows`` (use ``(0, 2)`` for a
    robot in the x-z plane: the y row is zero and would make the system singular).

    Returns:
        ``(v_plus, Lambda)``: post-impact velocity ``(nv,)`` and the impulses ``(len(rows) * k,)``
        in world axes [N s].
    """
    J = contact_jacobian(model, data, q, frame_ids, rows)
    v_plus = pin.impulseDynamics(model, data, q, v, J, 0.0, 0.0).copy()
    return v_plus, np.array(data.impulse_c, copy=True)


def contact_impulse_derivatives(model: pin.Model, data: pin.Data, q, v, frame_ids):
    """Analytic derivatives of the impact velocity from ``computeImpulseDynamicsDerivatives``.

    Returns:
        ``(dvplus_dq, dvplus_dv)``, each ``(nv, nv)`` (derivatives in the tangent space).
    """
    cmodels = pin.StdVec_RigidConstraintModel()
    for f in frame_ids:
        fr = model.frames[f]
        cmodels.append(
            pin.RigidConstraintModel(pin.ContactType.CONTACT_3D, model, fr.parentJoint, fr.placement, pin.LOCAL_WORLD_ALIGNED)
        )
    cdatas = pin.StdVec_RigidConstraintData()
    for cm in cmodels:
        cdatas.append(cm.createData())
    pin.initConstraintDynamics(model, data, cmodels, cdatas)
    pin.impulseDynamics(model, data, q, v, cmodels, cdatas, 0.0, _PROX)
    pin.computeImpulseDynamicsDerivatives(model, data, cmodels, cdatas, 0.0, _PROX)
    # Pinocchio stores d v+/dv - I in ddq_dv (NOTES-ecosystem).
    return data.ddq_dq.copy(), data.ddq_dv.copy() + np.eye(model.nv)


# --------------------------------------------------------------------------- topology check
def _check_topology(model: pin.Model) -> None:
    """Raise :class:`ModelError` unless ``model`` is a planar serial 5-link biped of our topology."""
    nj = model.njoints - 1
    if nj != NQ:
        raise ModelError(
            f"expected 5 actuated-or-not joints (stance ankle, stance knee, stance hip, swing hip, swing knee), "
            f"the URDF has {nj} movable joints: {list(model.names)[1:]}"
        )
    for i in range(1, model.njoints):
        name = model.names[i]
        kind = model.joints[i].shortname()
        if kind != "JointModelRY":
            raise ModelError(f"joint {name!r} is {kind}; every joint must be revolute about +y (axis 0 1 0) for a robot in the x-z plane")
        if model.parents[i] != i - 1:
            raise ModelError(f"joint {name!r} hangs from joint {model.names[model.parents[i]]!r}: the chain must be serial")
        M = model.jointPlacements[i]
        if abs(M.translation[1]) > 1e-12 or not np.allclose(M.rotation, np.eye(3), atol=1e-12):
            raise ModelError(f"joint {name!r} origin leaves the x-z plane or is rotated (rpy must be 0, y offset 0)")
        if abs(M.translation[0]) > 1e-12:
            raise ModelError(f"joint {name!r} origin has an x offset; links must be straight along z")
        I = model.inertias[i]
        if not I.mass > 0:
            raise ModelError(f"link after joint {name!r} has no mass")
        if abs(I.lever[0]) > 1e-12 or abs(I.lever[1]) > 1e-12:
            raise ModelError(f"centre of mass of the link after {name!r} is not on the link axis")
    if np.linalg.norm(model.jointPlacements[1].translation) > 1e-12:
        raise ModelError("the first joint (stance ankle) must sit at the root link (the stance foot), offset 0")
    if np.linalg.norm(model.jointPlacements[4].translation) > 1e-12:
        raise ModelError("the swing hip must coincide with the stance hip (joint origin 0 0 0 on the torso)")
    if not model.existFrame("swing_foot"):
        raise ModelError("the URDF has no link named 'swing_foot' (the swing foot tip frame)")
    if not model.existFrame("torso_top"):
        raise ModelError("the URDF has no link named 'torso_top' (the top of the torso, fixed to the torso link)")
    if model.frames[model.getFrameId("torso_top")].parentJoint != 3:
        raise ModelError("the 'torso_top' frame must be attached to the torso (the stance hip joint's child)")
    if model.frames[model.getFrameId("swing_foot")].parentJoint != NQ:
        raise ModelError("the 'swing_foot' frame must be attached to the swing shin (last joint)")
    # leg symmetry: the relabelling swaps the legs, so they must be identical
    shin, thigh = model.jointPlacements[2].translation[2], model.jointPlacements[3].translation[2]
    sw_thigh = model.jointPlacements[5].translation[2]
    sw_shin = model.frames[model.getFrameId("swing_foot")].placement.translation[2]
    if not np.isclose(shin, -sw_shin) or not np.isclose(thigh, -sw_thigh):
        raise ModelError(
            f"legs differ (stance shin {shin}, swing shin {-sw_shin}, stance thigh {thigh}, swing thigh {-sw_thigh} m): "
            "the relabelling at impact needs identical legs, the swing leg pointing along -z"
        )
    m = [model.inertias[i].mass for i in range(1, 6)]
    if not (np.isclose(m[0], m[4]) and np.isclose(m[1], m[3])):
        raise ModelError(f"leg masses differ ({m}): the relabelling at impact needs identical legs")
    # ... and the same mass distribution: a stance link's COM sits `lever` above its lower
    # joint, the matching swing link's COM `length + lever` above it (its lever is negative,
    # measured down from the upper joint); the rotational inertia about y must match too.
    for st, sw, length, what in ((1, 5, shin, "shin"), (2, 4, thigh, "thigh")):
        I_st, I_sw = model.inertias[st], model.inertias[sw]
        c_st, c_sw = I_st.lever[2], length + I_sw.lever[2]
        if not np.isclose(c_st, c_sw) or not np.isclose(I_st.inertia[1, 1], I_sw.inertia[1, 1]):
            raise ModelError(
                f"leg mass distributions differ: stance {what} COM {c_st:.4g} m above its lower joint and Iyy "
                f"{I_st.inertia[1, 1]:.4g} kg m^2, swing {what} COM {c_sw:.4g} m and Iyy {I_sw.inertia[1, 1]:.4g} kg m^2: "
                "the relabelling at impact needs identical legs"
            )


def _free_model(pinned: pin.Model) -> pin.Model:
    """The pinned chain mounted on prismatic x and z joints (old stance foot free to move)."""
    base = pin.Model()
    jx = base.addJoint(0, pin.JointModelPX(), pin.SE3.Identity(), "base_x")
    base.appendBodyToJoint(jx, pin.Inertia.Zero(), pin.SE3.Identity())
    jz = base.addJoint(jx, pin.JointModelPZ(), pin.SE3.Identity(), "base_z")
    base.appendBodyToJoint(jz, pin.Inertia.Zero(), pin.SE3.Identity())
    fz = base.addFrame(pin.Frame("base", jz, 0, pin.SE3.Identity(), pin.FrameType.OP_FRAME))
    # Note: a composite (PX, PZ, RY) root joint would make the ankle redundant, and
    # Pinocchio 4.1's impulse derivatives are wrong in its RY column; two prismatic
    # joints avoid both.
    return pin.appendModel(base, pinned, fz, pin.SE3.Identity())


@contextlib.contextmanager
def _captured_fd2(out: list[str]):
    """Capture what C++ code writes to file descriptor 2 (urdfdom prints its parse errors
    there, outside Python's ``sys.stderr``) into ``out``; restore fd 2 afterwards."""
    sys.stderr.flush()
    saved = os.dup(2)
    with tempfile.TemporaryFile() as tmp:
        os.dup2(tmp.fileno(), 2)
        try:
            yield
        finally:
            os.dup2(saved, 2)
            os.close(saved)
            tmp.seek(0)
            out.append(tmp.read().decode(errors="replace").strip())


def _stamp(path) -> tuple:
    """(mtime_ns, size) of a file: a cache of what was parsed from it must know when it changed."""
    st = os.stat(path)
    return st.st_mtime_ns, st.st_size


@functools.lru_cache(maxsize=8)
def _load(path: str, stamp: tuple) -> pin.Model:
    """The URDF's Pinocchio model (cached by path and ``stamp``, :func:`_stamp`). A URDF that is
    not one of the shipped ones is first checked with ``yourdfpy``
    (:func:`biped_oc.description.check_urdf`: errors that name the link or joint)."""
    if Path(path).resolve().parent != urdf_dir().resolve():
        from .description import check_urdf

        check_urdf(path)
    parser: list[str] = []
    try:
        with _captured_fd2(parser):
            model = pin.buildModelFromUrdf(path)
    except Exception as exc:  # Pinocchio raises plain RuntimeError/ValueError on parse errors
        said = " ".join(" ".join(parser).split())
        raise ModelError(f"Pinocchio cannot load {path}: {exc}" + (f" (URDF parser: {said})" if said else "")) from exc
    if parser and parser[0]:
        print(parser[0], file=sys.stderr)  # warnings of a URDF that did load are the user's to see
    _check_topology(model)
    return model


class _Workspace:
    """Scratch buffers (Pinocchio ``Data``) of one :class:`Biped`. Not thread-safe."""

    def __init__(self, model: pin.Model, free: pin.Model):
        self.data = model.createData()
        self.free_data = free.createData()


_LOWER = np.tril_indices(NQ, -1)
_LOWER_FLAT = np.ravel_multi_index(_LOWER, (NQ, NQ))
_UPPER_T_FLAT = np.ravel_multi_index((_LOWER[1], _LOWER[0]), (NQ, NQ))


def symmetric(M: np.ndarray) -> np.ndarray:
    """The full symmetric ``(5, 5)`` matrix from Pinocchio's upper triangle, a new array (the
    algorithms fill only that in ``data.M`` and ``data.Minv``; Python's ``pin.crba`` returns the
    whole matrix, its binding mirrors the triangle)."""
    S = np.array(M)
    flat = S.ravel()  # a view: S is a new C-ordered array
    flat[_LOWER_FLAT] = flat[_UPPER_T_FLAT]
    return S


class Biped:
    """Planar five-link biped with point feet (Fig. 1, Table I).

    The description (Pinocchio models, lengths, masses, environment) is immutable;
    Pinocchio ``Data`` buffers live in a private workspace. Use
    :meth:`with_environment` to get a copy with another slope or push force.

    Args:
        urdf: path of a URDF of this topology.
        slope: ground slope [rad], uphill positive, in (-pi/4, pi/4).
        force: horizontal force on the centre of mass [N], positive forward.
        mu: friction coefficient for the A2 and friction-cone checks.
        armature: reflected rotor inertia of the four actuated joints [kg m^2] (a number or
            ``(4,)``; ``rotor_inertia * gear_ratio**2``), added to the diagonal of M by
            Pinocchio's ``model.armature``. Default 0 (none).
        name: short name of the robot (default: the URDF file's stem).
        links: :class:`LinkParameters` replacing the URDF's link masses, centres of mass and
            inertias (both legs alike; a robot drawn around a nominal one, :mod:`biped_oc.plants`);
            None: the URDF's own. Part of the digest when it differs from the URDF's.
    """

    def __init__(self, urdf, *, slope: float = 0.0, force: float = 0.0, mu: float = 0.7, armature=0.0,
                 name: str | None = None, links: LinkParameters | None = None):
        self.urdf = Path(urdf).resolve()
        if not self.urdf.is_file():
            raise ModelError(f"URDF file not found: {self.urdf}")
        self.slope = val.scalar(slope, "slope [rad]", -MAX_SLOPE, MAX_SLOPE)
        self.force = val.scalar(force, "force [N]", -MAX_FORCE, MAX_FORCE)
        self.mu = val.scalar(mu, "friction coefficient mu", 0.0)
        arm = np.full(NU, float(armature)) if np.ndim(armature) == 0 else np.asarray(armature, dtype=float)
        self.armature = val.vector(arm, NU, "armature [kg m^2]")
        if np.any(self.armature < 0):
            raise ModelError(f"armature must be >= 0, got {self.armature}")
        self.name = str(name) if name else self.urdf.stem
        model = pin.Model(_load(str(self.urdf), _stamp(self.urdf)))
        self._urdf_links = _link_parameters(model)
        if links is not None and not isinstance(links, LinkParameters):
            raise ModelError(f"links must be LinkParameters, got {type(links).__name__}")
        self.link_overrides = None if links is None or links == self._urdf_links else links
        if self.link_overrides is not None:
            _apply_links(model, self.link_overrides)
        model.armature = np.r_[0.0, self.armature]
        self.total_mass = float(sum(model.inertias[i].mass for i in range(1, model.njoints)))
        model.gravity = pin.Motion(np.array([self.force / self.total_mass, 0.0, -GRAVITY]), np.zeros(3))
        self._field = np.array([self.force / self.total_mass, -GRAVITY])  # gravity_field()'s, read-only
        self._field.flags.writeable = False
        self.model = model
        self.free_model = _free_model(model)
        self.free_model.armature = np.r_[0.0, 0.0, model.armature]  # appendModel drops it
        self.masses = np.array([model.inertias[i].mass for i in range(1, 6)])
        self.l_shin = float(model.jointPlacements[2].translation[2])
        self.l_thigh = float(model.jointPlacements[3].translation[2])
        self.l_torso = float(model.frames[model.getFrameId("torso_top")].placement.translation[2])
        self.leg_length = self.l_shin + self.l_thigh
        self.tangent = np.array([np.cos(self.slope), np.sin(self.slope)])
        self.normal = np.array([-np.sin(self.slope), np.cos(self.slope)])
        # reaction(): F = T (m a_com) - m T g, T = (tangent; normal) on the world (x, z), m a_com from
        # Pinocchio: the hot path's floats (T's four entries, then m T g), immutable
        (tx, tz), (nx, nz), m = self.tangent.tolist(), self.normal.tolist(), self.total_mass
        gx, gz = self._field.tolist()
        self._axes = (tx, tz, nx, nz)
        self._reaction_offset = (m * tx * gx + m * tz * gz, m * nx * gx + m * nz * gz)
        self._foot = model.getFrameId("swing_foot")
        self._free_foot = self.free_model.getFrameId("swing_foot")
        self._torso_top = model.getFrameId("torso_top")
        self._ws = _Workspace(model, self.free_model)
        self._digest = None

    # ------------------------------------------------------------------ constructors
    @classmethod
    def default(cls, **kwargs) -> "Biped":
        """The paper's robot (``"paper"``: the shipped ``urdf/five_link_biped.urdf``)."""
        return cls(default_urdf(), **{"name": "paper", **kwargs})

    @classmethod
    def from_urdf(cls, path, **kwargs) -> "Biped":
        """Load any planar 5-link biped of this topology (raises :class:`ModelError` otherwise)."""
        return cls(path, **kwargs)

    def with_environment(self, *, slope: float | None = None, force: float | None = None) -> "Biped":
        """A copy of this robot with another ground slope [rad] and/or COM force [N]."""
        return Biped(
            self.urdf,
            slope=self.slope if slope is None else slope,
            force=self.force if force is None else force,
            mu=self.mu, armature=self.armature, name=self.name, links=self.link_overrides,
        )

    @property
    def links(self) -> LinkParameters:
        """The robot's :class:`LinkParameters` (the URDF's, or the ones it was built with)."""
        return self._urdf_links if self.link_overrides is None else self.link_overrides

    def with_links(self, links: LinkParameters, *, armature=None, name: str | None = None) -> "Biped":
        """Another robot of the same geometry and environment with other link inertial
        parameters (and armature): a robot drawn around this one (:mod:`biped_oc.plants`).

        Raises:
            ModelError: a centre of mass off its link (outside ``[0, length]``), a mass that is
                not positive or a negative inertia.
        """
        lengths = (self.l_shin, self.l_thigh, self.l_torso)
        for what, c, length in zip(LINKS, links.com, lengths):
            if not 0.0 <= c <= length:
                raise ModelError(f"the {what}'s centre of mass at {c:.4g} m from its lower joint is off the link "
                                 f"(length {length:.4g} m)")
        return Biped(self.urdf, slope=self.slope, force=self.force, mu=self.mu,
                     armature=self.armature if armature is None else armature, name=name or self.name, links=links)

    def __reduce__(self):  # picklable for process pools: rebuilt from the URDF path
        links = None if self.link_overrides is None else tuple(map(tuple, (self.link_overrides.mass,
                                                                          self.link_overrides.com,
                                                                          self.link_overrides.inertia)))
        return (_rebuild, (str(self.urdf), self.slope, self.force, self.mu, tuple(self.armature), self.name, links))

    def __repr__(self) -> str:
        arm = f", armature={self.armature[0]:.4g} kg m^2" if np.any(self.armature) else ""
        drawn = ", drawn links" if self.link_overrides is not None else ""
        return (f"Biped({self.name!r}: {self.urdf.name}, slope={self.slope:.4g} rad, force={self.force:.4g} N, "
                f"mu={self.mu}{arm}{drawn})")

    # ------------------------------------------------------------------ identity
    def digest(self) -> str:
        """SHA-256 of the robot description: the URDF's bytes, the armature and the link
        parameters it was built with (when they differ from the URDF's).

        Identifies the robot in gait and design files (a copy of the URDF elsewhere has the
        same digest; an edited one does not). The environment (slope, push, mu) is not part
        of it: it is not a property of the robot.
        """
        if self._digest is None:
            h = hashlib.sha256(self.urdf.read_bytes())
            h.update(json.dumps({"armature": [round(float(a), 15) for a in self.armature]}).encode())
            if self.link_overrides is not None:
                h.update(json.dumps({"links": self.link_overrides.to_dict()}).encode())
            self._digest = h.hexdigest()
        return self._digest

    def identity(self) -> dict:
        """``{"name", "urdf", "digest"}``: what gait and design files record of their robot."""
        return {"name": self.name, "urdf": self.urdf.name, "digest": self.digest()}

    # ------------------------------------------------------------------ input checks
    @staticmethod
    def _q(q) -> np.ndarray:
        return val.vector(q, NQ, "q")

    @staticmethod
    def _v(v) -> np.ndarray:
        return val.vector(v, NQ, "v")

    # ------------------------------------------------------------------ SSP dynamics, eq. (1)
    def mass_matrix(self, q) -> np.ndarray:
        """Inertia matrix M(q), shape ``(5, 5)`` [kg m^2] (CRBA)."""
        return pin.crba(self.model, self._ws.data, self._q(q))  # (a new array, whole: the binding mirrors the triangle)

    def bias(self, q, v) -> np.ndarray:
        """h(q, v) of eq. (1): Coriolis, centrifugal, gravity and COM push, shape ``(5,)`` [N m]."""
        return pin.nonLinearEffects(self.model, self._ws.data, self._q(q), self._v(v)).copy()

    def inverse_dynamics(self, q, v, a) -> np.ndarray:
        """Generalized forces M a + h, shape ``(5,)`` [N m] (RNEA)."""
        return self.rnea(self._q(q), self._v(v), val.vector(a, NQ, "a"))

    def inverse_dynamics_derivatives(self, q, v, a):
        """Derivatives of RNEA: ``(dtau_dq, dtau_dv, M)``, each ``(5, 5)``."""
        d = self._ws.data
        pin.computeRNEADerivatives(self.model, d, self._q(q), self._v(v), val.vector(a, NQ, "a"))
        return d.dtau_dq.copy(), d.dtau_dv.copy(), symmetric(d.M)

    def bias_derivatives(self, q, v):
        """``(dh_dq, dh_dv)``, each ``(5, 5)`` (RNEA derivatives at zero acceleration)."""
        dq, dv, _ = self.inverse_dynamics_derivatives(q, v, np.zeros(NQ))
        return dq, dv

    def forward_dynamics(self, q, v, u) -> np.ndarray:
        """Accelerations qdd = M^-1 (B u - h), shape ``(5,)`` [rad/s^2] (ABA)."""
        tau = B @ val.vector(u, NU, "u")
        return pin.aba(self.model, self._ws.data, self._q(q), self._v(v), tau).copy()

    def forward_dynamics_derivatives(self, q, v, u):
        """``(dqdd_dq, dqdd_dv, dqdd_du)`` with shapes ``(5, 5), (5, 5), (5, 4)`` (ABA derivatives)."""
        d = self._ws.data
        tau = B @ val.vector(u, NU, "u")
        pin.computeABADerivatives(self.model, d, self._q(q), self._v(v), tau)
        return d.ddq_dq.copy(), d.ddq_dv.copy(), symmetric(d.Minv) @ B

    # ------------------------------------------------------------------ fast path (no input checks)
    # For the hot loops of the other modules (control law, orbit grids, gait integration):
    # q, v, a must already be float arrays of shape (5,); nothing is validated or copied
    # beyond what is returned.
    def terms(self, q: np.ndarray, v: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
        """``(M, h)`` of eq. (1) at (q, v), new arrays ``(5, 5)``, ``(5,)`` (no input checks)."""
        d = self._ws.data
        M = pin.crba(self.model, d, q)  # (a new array, whole: the binding mirrors the triangle)
        return M, pin.nonLinearEffects(self.model, d, q, v).copy()

    def terms_into(self, q: np.ndarray, v: np.ndarray, K: np.ndarray) -> np.ndarray:
        """:meth:`terms` for the control law's matrix: ``M`` (whole) into the top-left block of ``K``
        (a C-ordered ``(n, n)`` array, n >= 5), and ``h``, a view of Pinocchio's buffer (valid until
        the next call on this robot; no input checks)."""
        d = self._ws.data
        K[:NQ, :NQ] = pin.crba(self.model, d, q)  # (whole: Python's crba mirrors the upper triangle)
        return pin.nonLinearEffects(self.model, d, q, v)

    def rnea(self, q: np.ndarray, v: np.ndarray, a: np.ndarray) -> np.ndarray:
        """:meth:`inverse_dynamics` without input checks, a new array ``(5,)`` [N m]."""
        return pin.rnea(self.model, self._ws.data, q, v, a).copy()

    def aba(self, q: np.ndarray, v: np.ndarray, u: np.ndarray) -> np.ndarray:
        """:meth:`forward_dynamics` without input checks, a new array ``(5,)`` [rad/s^2]."""
        return pin.aba(self.model, self._ws.data, q, v, B @ u).copy()

    def terms_batch(self, q: np.ndarray, v: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
        """:meth:`terms` at ``N`` states, ``(N, 5, 5)`` and ``(N, 5)`` (no input checks)."""
        m, d = self.model, self._ws.data
        n = q.shape[0]
        M, h = np.empty((n, NQ, NQ)), np.empty((n, NQ))
        for i in range(n):
            M[i] = pin.crba(m, d, q[i])  # (whole: Python's crba mirrors the upper triangle)
            h[i] = pin.nonLinearEffects(m, d, q[i], v[i])
        return M, h

    def rnea_derivatives(self, q: np.ndarray, v: np.ndarray, a: np.ndarray) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
        """``(dtau_dq, dtau_dv, M)`` of RNEA at (q, v, a), new arrays (no input checks)."""
        d = self._ws.data
        pin.computeRNEADerivatives(self.model, d, q, v, a)
        return d.dtau_dq.copy(), d.dtau_dv.copy(), symmetric(d.M)

    def com_terms(self, q: np.ndarray, v: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
        """``(J_c, gamma_c)``: the centre of mass's acceleration is ``J_c a + gamma_c`` (world x, z),
        ``(2, 5)`` and ``(2,)`` (no input checks). The ground reaction of single support is then
        linear in the acceleration: :meth:`ground_reaction` ``= m (J_c a + gamma_c - g)``."""
        m, d = self.model, self._ws.data
        Jc = pin.jacobianCenterOfMass(m, d, q)[_XZ]
        pin.centerOfMass(m, d, q, v, np.zeros(NQ))
        return Jc, d.acom[0][_XZ]

    def com_acceleration(self, q: np.ndarray, v: np.ndarray, a: np.ndarray) -> np.ndarray:
        """The centre of mass's acceleration ``J_c a + gamma_c`` (world x, z) ``(2,)`` [m/s^2] in
        one Pinocchio pass (no input checks): the hot paths' :meth:`com_terms` with ``a`` known."""
        d = self._ws.data
        pin.centerOfMass(self.model, d, q, v, a)
        return d.acom[0][_XZ]

    def gravity_field(self) -> np.ndarray:
        """The uniform field the masses feel, (x, z) [m/s^2]: gravity and the COM push per unit mass."""
        return self._field.copy()

    def _foot_and_hip(self, q: np.ndarray):
        """The swing foot's and the hip's 3-D translations (Pinocchio's buffers) from one forward
        kinematics pass."""
        m, d = self.model, self._ws.data
        pin.forwardKinematics(m, d, q)
        return pin.updateFramePlacement(m, d, self._foot).translation, d.oMi[3].translation

    def event_coordinates(self, q: np.ndarray) -> np.ndarray:
        """``(foot along the ground, foot height, hip height)`` [m] in ground axes, from one forward
        kinematics pass (no input checks): what the simulation's event functions watch."""
        return np.array(self.event_values(q))

    def event_values(self, q: np.ndarray) -> tuple[float, float, float]:
        """:meth:`event_coordinates` as three floats (the sampled plant's hot path)."""
        foot, hip = self._foot_and_hip(q)
        fx, _, fz = foot.tolist()
        hx, _, hz = hip.tolist()
        tx, tz, nx, nz = self._axes
        return tx * fx + tz * fz, nx * fx + nz * fz, nx * hx + nz * hz

    def event_points(self, q: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
        """World (x, z) [m] of the swing foot and the hip, stance foot at the origin, from one
        forward kinematics pass (no input checks): a terrain's event coordinates
        (:class:`biped_oc.terrain.TerrainEvents`)."""
        foot, hip = self._foot_and_hip(q)
        return np.array((foot[0], foot[2])), np.array((hip[0], hip[2]))

    def unactuated_acceleration(self, q: np.ndarray, v: np.ndarray, qdd_a: np.ndarray) -> float:
        """qdd[0] such that row 0 of eq. (1) holds, ``M[0, :] qdd + h[0] = 0`` (B has a zero
        first row), given the actuated accelerations ``qdd_a`` ``(4,)`` (no input checks).

        This is the right-hand side of the gait's one-dimensional zero dynamics.
        """
        d = self._ws.data
        a = np.zeros(NQ)
        a[1:] = qdd_a
        tau0 = pin.rnea(self.model, d, q, v, a)[0]
        return -tau0 / pin.crba(self.model, d, q)[0, 0]

    def unactuated_jerk(self, q: np.ndarray, v: np.ndarray, a: np.ndarray, qddd_a: np.ndarray) -> float:
        """d/dt of :meth:`unactuated_acceleration` along a solution, from ``d/dt rnea_0(q, v, a) = 0``."""
        dq, dv, M = self.rnea_derivatives(q, v, a)
        return -(dq[0] @ v + dv[0] @ a + M[0, 1:] @ qddd_a) / M[0, 0]

    # ------------------------------------------------------------------ kinematics
    def points(self, q) -> dict[str, np.ndarray]:
        """World (x, z) positions [m] of the named points, stance foot at the origin."""
        q = self._q(q)
        m, d = self.model, self._ws.data
        pin.forwardKinematics(m, d, q)
        pin.updateFramePlacements(m, d)
        xz = lambda p: np.array([p[0], p[2]])  # noqa: E731
        out = {
            "stance_foot": np.zeros(2),
            "stance_knee": xz(d.oMi[2].translation),
            "hip": xz(d.oMi[3].translation),
            "torso_top": xz(d.oMf[self._torso_top].translation),
            "swing_knee": xz(d.oMi[5].translation),
            "swing_foot": xz(d.oMf[self._foot].translation),
            "com": xz(pin.centerOfMass(m, d, q)),
        }
        return out

    def swing_foot(self, q) -> tuple[np.ndarray, np.ndarray]:
        """Swing-foot position (x, z) [m] and its Jacobian ``(2, 5)`` in world axes."""
        return self.swing_foot_unchecked(self._q(q))

    def swing_foot_unchecked(self, q: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
        """:meth:`swing_foot` without input checks (the gait design's hot path)."""
        m, d = self.model, self._ws.data
        pin.computeJointJacobians(m, d, q)
        pin.updateFramePlacements(m, d)
        p = d.oMf[self._foot].translation
        J = pin.getFrameJacobian(m, d, self._foot, pin.LOCAL_WORLD_ALIGNED)
        return np.array([p[0], p[2]]), J[_XZ].copy()

    def swing_foot_height(self, q) -> float:
        """psi(q) of eq. (2)/(4): swing-foot height normal to the (sloped) ground [m]."""
        p, _ = self.swing_foot(q)
        return float(self.normal @ p)

    def swing_foot_height_gradient(self, q) -> np.ndarray:
        """d psi / d q, shape ``(5,)`` [m/rad]."""
        _, J = self.swing_foot(q)
        return self.normal @ J

    def swing_foot_ground(self, q, v) -> np.ndarray:
        """Swing foot in ground axes: (tangential position, height, tangential velocity, normal velocity)."""
        p, J = self.swing_foot(q)
        dp = J @ self._v(v)
        return np.array([self.tangent @ p, self.normal @ p, self.tangent @ dp, self.normal @ dp])

    def com(self, q, v=None, a=None):
        """Centre of mass (x, z) [m]; with ``v`` (and ``a``) also its velocity (and acceleration)."""
        m, d = self.model, self._ws.data
        q = self._q(q)
        if v is None:
            c = pin.centerOfMass(m, d, q)
            return np.array([c[0], c[2]])
        if a is None:
            pin.centerOfMass(m, d, q, self._v(v))
            return np.array([d.com[0][0], d.com[0][2]]), np.array([d.vcom[0][0], d.vcom[0][2]])
        pin.centerOfMass(m, d, q, self._v(v), val.vector(a, NQ, "a"))
        return (
            np.array([d.com[0][0], d.com[0][2]]),
            np.array([d.vcom[0][0], d.vcom[0][2]]),
            np.array([d.acom[0][0], d.acom[0][2]]),
        )

    def ground_reaction(self, q, v, a) -> np.ndarray:
        """Ground force on the stance foot (tangential, normal) [N] during single support.

        From Newton's law for the whole robot: F = m (a_com - g), where ``g`` includes
        the COM push (as a uniform field, see the module docstring).
        """
        return self.reaction(self._q(q), self._v(v), val.vector(a, NQ, "a"))

    def reaction(self, q: np.ndarray, v: np.ndarray, a: np.ndarray) -> np.ndarray:
        """:meth:`ground_reaction` without input checks (the controllers' and the simulation's hot path)."""
        return np.array(self.reaction_values(q, v, a))

    def reaction_values(self, q: np.ndarray, v: np.ndarray, a: np.ndarray) -> tuple[float, float]:
        """:meth:`reaction` as two floats (tangential, normal) [N]: what the contact checks compare."""
        # the rate of the linear momentum, m a_com, in one call (cheaper than centerOfMass and acom)
        px, _, pz = pin.computeCentroidalMomentumTimeVariation(self.model, self._ws.data, q, v, a).linear.tolist()
        tx, tz, nx, nz = self._axes
        ot, on = self._reaction_offset
        return tx * px + tz * pz - ot, nx * px + nz * pz - on

    def energy(self, q, v) -> tuple[float, float]:
        """(kinetic, potential) energy [J]; the potential includes the COM push field."""
        m, d = self.model, self._ws.data
        q, v = self._q(q), self._v(v)
        return float(pin.computeKineticEnergy(m, d, q, v)), float(pin.computePotentialEnergy(m, d, q))

    def angular_momentum_about(self, q, v, point) -> float:
        """Angular momentum about the y axis through the world point (x, z) [kg m^2/s], pinned model.

        ``L_p = L_G + m ((c - p) x v_c)_y``: Pinocchio's centroidal momentum (which includes
        each link's rotational inertia, and the armature's spin is not counted: it is a
        rotor inside the link) shifted from the centre of mass ``c`` to ``p``.
        """
        m, d = self.model, self._ws.data
        q, v = self._q(q), self._v(v)
        p = val.vector(point, 2, "point (x, z) [m]")
        pin.computeCentroidalMomentum(m, d, q, v)
        c, vc = d.com[0], d.vcom[0]
        r = np.array([c[0], c[2]]) - p
        return float(d.hg.angular[1] + self.total_mass * (r[1] * vc[0] - r[0] * vc[2]))

    # ------------------------------------------------------------------ impact, eq. (1)
    def relabel(self, q) -> np.ndarray:
        """Swap the legs: q+ = R q (the same map relabels velocities)."""
        return R @ val.vector(q, NQ, "q")

    def _free_state(self, q, v):
        return np.r_[0.0, 0.0, q], np.r_[0.0, 0.0, v]

    def impact(self, q, v) -> ImpactResult:
        """DSP reset map I_q of eq. (1): rigid plastic impact at the swing foot, then relabelling.

        The stance foot is free during the impact (it gets no impulse: assumption 2).
        The swing foot should be on the ground; this is not required, so the map can be
        differentiated off the switching surface.
        """
        q, v = self._q(q), self._v(v)
        qf, vf = self._free_state(q, v)
        vf_plus, lam = contact_impulse(self.free_model, self._ws.free_data, qf, vf, [self._free_foot], _XZ)
        return ImpactResult(
            q=R @ q,
            v=R @ vf_plus[2:],
            impulse=np.array([self.tangent @ lam, self.normal @ lam]),
            trailing_velocity=np.array([self.tangent @ vf_plus[:2], self.normal @ vf_plus[:2]]),
            q_minus=q,
            v_minus=v,
        )

    def impact_jacobian(self, q, v) -> np.ndarray:
        """Delta_x: d(q+, v+)/d(q, v) of :meth:`impact`, shape ``(10, 10)`` (impulse-dynamics derivatives)."""
        q, v = self._q(q), self._v(v)
        qf, vf = self._free_state(q, v)
        dq, dv = contact_impulse_derivatives(self.free_model, self._ws.free_data, qf, vf, [self._free_foot])
        J = np.zeros((2 * NQ, 2 * NQ))
        J[:NQ, :NQ] = R
        J[NQ:, :NQ] = R @ dq[2:, 2:]
        J[NQ:, NQ:] = R @ dv[2:, 2:]
        return J

    def check_state(self, q, *, foot_tolerance: float = 1e-9, what: str = "state") -> None:
        """Raise :class:`StateError` if a knee, the hip or the torso top is under the ground,
        or the swing foot more than ``foot_tolerance`` [m] under it (``what`` names the state)."""
        pts = self.points(q)
        for name in ("stance_knee", "hip", "torso_top", "swing_knee"):
            h = float(self.normal @ pts[name])
            if h < 0:
                raise StateError(f"{what} is under the ground: {name} at height {h:.4g} m")
        h = float(self.normal @ pts["swing_foot"])
        if h < -foot_tolerance:
            raise StateError(f"{what} is under the ground: the trailing foot is {-h:.4g} m below it "
                             f"(tolerance {foot_tolerance} m)")


def _rebuild(urdf, slope, force, mu, armature=(0.0,) * NU, name=None, links=None):
    """A robot unpickled in this process (see Biped.__reduce__): a worker receives the robot with
    every task, so it is taken from a cache keyed by its arguments, the URDF file's stamp and the
    thread (a robot's scratch buffers are its thread's), and the URDF is parsed once."""
    try:
        stamp = _stamp(urdf)
    except OSError:  # Biped() names the problem
        return Biped(urdf, slope=slope, force=force, mu=mu, armature=np.array(armature), name=name,
                     links=None if links is None else LinkParameters(*links))
    return _cached_robot(urdf, stamp, slope, force, mu, tuple(armature), name, links, threading.get_ident())


@functools.lru_cache(maxsize=16)
def _cached_robot(urdf, stamp, slope, force, mu, armature, name, links, thread) -> "Biped":
    return Biped(urdf, slope=slope, force=force, mu=mu, armature=np.array(armature), name=name,
                 links=None if links is None else LinkParameters(*links))


def _link_parameters(model: pin.Model) -> LinkParameters:
    """The stance links' parameters of a checked model (the swing links are the same: checked)."""
    ins = [model.inertias[_LINK_JOINTS[k][0]] for k in LINKS]
    return LinkParameters(tuple(i.mass for i in ins), tuple(i.lever[2] for i in ins), tuple(i.inertia[1, 1] for i in ins))


def _apply_links(model: pin.Model, links: LinkParameters) -> None:
    """Set both legs' and the torso's inertias of ``model`` to ``links`` (in place). A swing link's
    centre of mass is measured down from its upper joint: ``com - length`` along its z axis."""
    lengths = {"shin": model.jointPlacements[2].translation[2], "thigh": model.jointPlacements[3].translation[2]}
    for k, mass, com, inertia in zip(LINKS, links.mass, links.com, links.inertia):
        for i, joint in enumerate(_LINK_JOINTS[k]):
            old = np.array(model.inertias[joint].inertia)
            # the URDF's tensor scaled to the new I_yy (a point mass becomes a slender rod: ixx = iyy, izz 0)
            I3 = old * (inertia / old[1, 1]) if old[1, 1] > 0 else np.diag([inertia, inertia, 0.0])
            lever = np.array([0.0, 0.0, com if i == 0 else com - lengths[k]])
            model.inertias[joint] = pin.Inertia(mass, lever, I3)
