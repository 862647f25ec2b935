"""The same robot in an independent physics engine: MuJoCo (the optional extra ``[mujoco]``).

:func:`mjcf` writes an MJCF model of any :class:`~biped_oc.model.Biped` (both shipped robots
and a user's URDF of the same topology) as MuJoCo wants a walking robot, not as the package's
pinned chain: the **torso** is the root body on a planar floating base (``slide`` x, ``slide``
z and a ``hinge`` about y, in that order), each leg hangs from it by a hip and a knee hinge
(physical legs ``a`` and ``b``: MuJoCo's legs keep their names, the package relabels them at
every landing), both feet are small spheres whose centres are the point feet, and the ground
is a plane ``foot_radius`` below the world origin, so that a foot on it is at height 0 as in
the package. Masses, centres of mass, inertias and armature come from the model; a point mass
(zero rotational inertia, the paper's robot) gets :data:`LEAST_INERTIA` about every axis,
1e-9 kg m^2: MuJoCo refuses moving bodies whose inertia is below ``mjMINVAL`` (1e-15), and
1e-9 changes the paper robot's mass matrix by 1e-9 relative (``tests/test_mujoco.py``).
Motors are bounded by the world's torque limit (``ctrlrange``); the ground's friction is the
world's ``mu``.

**Coordinates.** MuJoCo's ``qpos = (x, z, theta, hip_a, knee_a, hip_b, knee_b)`` (hip position
[m] in the ground's frame, torso angle, relative joint angles) maps to the package's
``q`` (:mod:`biped_oc.model`) with the stance leg ``s`` and the swing leg ``w``::

    q0 = theta + hip_s + knee_s - gamma     q1 = -knee_s     q2 = -hip_s
    q3 = hip_w                              q4 = knee_w

(``gamma`` the ground slope: MuJoCo's frame is the ground's, so a slope, and a push, are a
tilted gravity field ``R(gamma) (F/m, -g)``, the package's own way of folding the push into
gravity), and a motor command ``u`` to MuJoCo's actuators (hip_s, knee_s, hip_w, knee_w) as
``(-u2, -u1, u3, u4)`` (the same power). :class:`MujocoBiped` does both directions and the
check of :func:`pinned_terms`: MuJoCo's mass matrix and bias reduced to the pinned stance foot
(``J' M J``, ``J' (M Jdot v + b)`` with ``J`` the map's Jacobian), which equal ``Biped``'s.

**The walk** (``simulate(..., engine="mujoco")``, :func:`run_mujoco`). MuJoCo steps at its time
step (:data:`TIMESTEP`, 0.25 ms; implicit-fast integration, elliptic friction cones) and the
design's controller runs through the sampled loop's controller side (``biped_oc.sampled``: its
rate, zero-order hold, ticks of delay and sensors) on MuJoCo's state mapped to the package's
coordinates with the leg that stands. Touchdown is the swing foot's first contact ahead of the
stance foot (MuJoCo's contact list, after every MuJoCo step); the legs swap roles there and the
controller learns of it at its next tick (the contact signal). A soft landing is not over at that
tick: the controller starts its step (its post-impact correction) on the model's impact map of
its last reading before the landing (:data:`IMPACT_RESET`) and reads the impact map's velocities
for :data:`IMPACT_TICKS` ticks, as the robot's velocity observer does at the contact signal. The
trailing foot may stay on the ground for :data:`LIFTOFF_TIME` (double support); a fall is the
hip below its bound, the torso on the ground, the stance foot sliding :data:`SLIDE_LIMIT` along
it, the swing foot touching down behind the stance foot, no landing within the step's time
limit, or a state that is not finite. A walk's first trailing foot may start under the ground
(the package's start tolerance): it goes through the ground until it has risen above it. The
result is the same :class:`~biped_oc.simulation.SimulationResult`: the dense rows are the ticks
(``F`` MuJoCo's ground force on the stance foot), a step's record has its landing's time,
pre-landing state and step length (the feet's distance at the first contact) and, as its
post-landing state, MuJoCo's state at the first tick at least ``1 + IMPACT_TICKS`` ticks after
the touchdown (5-6 ms after it); the walk's last landing ends it, its transient walked with the
motors held. A slope that changes from one step to the next turns the robot's state about the new stance foot
into the new ground's frame (the package's angles from the vertical are kept).
"""

from __future__ import annotations

import math
import sys

import numpy as np

from .exceptions import BipedOCError, ModelError, StateError, _Fall
from .model import GRAVITY, NQ, NU, Biped

LEAST_INERTIA = 1e-9
"""Rotational inertia [kg m^2] given to a point mass about each axis (MuJoCo needs > 1e-15)."""
FOOT_RADIUS = 0.002
"""Radius of the spheres that are the feet [m]: their centres are the package's point feet."""
TIMESTEP = 2.5e-4
"""MuJoCo's time step [s] (four per 1 kHz control tick)."""
SOLREF = (0.0015, 1.0)
"""MuJoCo's contact ``solref`` (time constant [s], damping ratio): critically damped and stiff,
close to the rigid, perfectly plastic impact at this time step (MuJoCo advises a time constant
of at least twice the step; this is six). Softer contact lets the new stance foot slide forward
while it lands and slows the gait. The shipped default designs from the orbit, 15 steps, the
mean step speed of the last 10 against this library's (paper Case 1 / 2, RABBIT Case 1 / 2):
0.003 s gives -1.2 / +1.0 / -3.1 / -2.4 %, 0.002 s -1.0 / +0.4 / -2.1 / -1.4 %, 0.0015 s
(shipped) -0.9 / +1.2 / -1.5 / -0.8 %; stiffer still, 0.0005 s at a 0.0625 ms step, brings
RABBIT to -0.3 / -0.1 % but the paper robot's Case 1 to -5.4 % (its step speeds jitter by
+-3 % from step to step at every stiffness). Physical world, 1 kHz with a tick of delay on the
exact state, the exact model; the 2 and 1.5 ms figures by ``apps/engines.py``, the others by hand."""
SOLIMP = (0.95, 0.99, 0.001)
"""MuJoCo's contact ``solimp`` (impedance from 0.95 to 0.99 over 1 mm of penetration)."""
NQ_MJ = 7
"""MuJoCo's generalized coordinates: x, z, theta, hip_a, knee_a, hip_b, knee_b."""


def _mujoco():
    try:
        import mujoco
    except ImportError as exc:  # the optional extra
        raise BipedOCError("the MuJoCo engine needs the 'mujoco' package: pip install \"biped-oc[mujoco]\"") from exc
    return mujoco


def _inertial(mass: float, pos_z: float, iyy: float) -> str:
    i = max(iyy, LEAST_INERTIA)
    return (f'<inertial pos="0 0 {pos_z:.17g}" mass="{mass:.17g}" '
            f'diaginertia="{i:.17g} {i:.17g} {LEAST_INERTIA:.17g}"/>')


def mjcf(robot: Biped, *, torque_limit: float | None = 100.0, mu: float = 0.7, timestep: float | None = None,
         foot_radius: float | None = None, solref=None, solimp=None) -> str:
    """The MJCF text of ``robot`` on a planar floating base over a ground plane (module docstring).

    Args:
        robot: the :class:`~biped_oc.model.Biped` (its links, armature; its slope and push are
            applied by :class:`MujocoBiped` as the gravity field, not here).
        torque_limit: the motors' bound [N m] (None: unbounded); mu: the ground's friction.
        timestep: MuJoCo's step [s]; foot_radius [m]; solref, solimp: the contact's parameters
            (None: :data:`TIMESTEP`, :data:`FOOT_RADIUS`, :data:`SOLREF`, :data:`SOLIMP`).
    """
    timestep = TIMESTEP if timestep is None else timestep
    foot_radius = FOOT_RADIUS if foot_radius is None else foot_radius
    solref = SOLREF if solref is None else solref
    solimp = SOLIMP if solimp is None else solimp
    if not isinstance(robot, Biped):
        raise ModelError(f"mjcf needs a Biped, got {type(robot).__name__}")
    links = robot.links
    m_s, m_t, m_T = links.mass
    c_s, c_t, c_T = links.com
    I_s, I_t, I_T = links.inertia
    ls, lt, lT = robot.l_shin, robot.l_thigh, robot.l_torso
    arm = robot.armature  # q1..q4: stance knee, stance hip, swing hip, swing knee
    if not (np.isclose(arm[0], arm[3]) and np.isclose(arm[1], arm[2])):
        raise ModelError(f"the armature {arm.tolist()} differs between the legs' knees or hips: MuJoCo's legs are "
                         "the physical ones, and the relabelling at impact needs them alike")
    knee_arm, hip_arm = arm[0], arm[1]
    ctrl = ("" if torque_limit is None else
            f' ctrllimited="true" ctrlrange="{-torque_limit:.17g} {torque_limit:.17g}"')
    r = foot_radius

    def leg(name: str, rgba: str) -> str:
        return f"""
      <body name="thigh_{name}">
        <joint name="hip_{name}" type="hinge" axis="0 1 0" armature="{hip_arm:.17g}"/>
        {_inertial(m_t, -(lt - c_t), I_t)}
        <geom type="capsule" fromto="0 0 0 0 0 {-lt:.17g}" size="0.015" rgba="{rgba}" contype="0" conaffinity="0"/>
        <body name="shin_{name}" pos="0 0 {-lt:.17g}">
          <joint name="knee_{name}" type="hinge" axis="0 1 0" armature="{knee_arm:.17g}"/>
          {_inertial(m_s, -(ls - c_s), I_s)}
          <geom type="capsule" fromto="0 0 0 0 0 {-(ls - 2 * r):.17g}" size="0.012" rgba="{rgba}" contype="0" conaffinity="0"/>
          <geom name="foot_{name}" type="sphere" pos="0 0 {-ls:.17g}" size="{r:.17g}" rgba="{rgba}"
                contype="1" conaffinity="2" friction="{mu:.17g} 0.005 0.0001" condim="3" solref="{solref[0]:.17g} {solref[1]:.17g}"
                solimp="{solimp[0]:.17g} {solimp[1]:.17g} {solimp[2]:.17g}"/>
        </body>
      </body>"""

    return f"""<mujoco model="{robot.name}">
  <compiler angle="radian" autolimits="true"/>
  <option timestep="{timestep:.17g}" gravity="0 0 -9.81" integrator="implicitfast" cone="elliptic"/>
  <worldbody>
    <geom name="ground" type="plane" pos="0 0 {-r:.17g}" size="0 0 1" rgba="0.8 0.8 0.8 1"
          contype="2" conaffinity="1" friction="{mu:.17g} 0.005 0.0001" solref="{solref[0]:.17g} {solref[1]:.17g}"
          solimp="{solimp[0]:.17g} {solimp[1]:.17g} {solimp[2]:.17g}"/>
    <body name="torso">
      <joint name="x" type="slide" axis="1 0 0"/>
      <joint name="z" type="slide" axis="0 0 1"/>
      <joint name="theta" type="hinge" axis="0 1 0"/>
      {_inertial(m_T, c_T, I_T)}
      <geom name="torso" type="capsule" fromto="0 0 0 0 0 {lT:.17g}" size="0.02" rgba="0.3 0.3 0.3 1"
                contype="1" conaffinity="2"/>{leg("a", "0.85 0.25 0.15 1")}{leg("b", "0.15 0.35 0.85 1")}
    </body>
  </worldbody>
  <actuator>
    <motor name="hip_a" joint="hip_a"{ctrl}/>
    <motor name="knee_a" joint="knee_a"{ctrl}/>
    <motor name="hip_b" joint="hip_b"{ctrl}/>
    <motor name="knee_b" joint="knee_b"{ctrl}/>
  </actuator>
</mujoco>
"""


_LEGS = ("a", "b")
# qpos / qvel indices of (hip, knee) of each physical leg
_LEG_DOFS = {0: (3, 4), 1: (5, 6)}


class MujocoBiped:
    """One robot in MuJoCo: its ``MjModel`` / ``MjData`` and the map between MuJoCo's
    coordinates and the package's (module docstring). The environment (``slope`` [rad], ``force``
    [N]) is MuJoCo's gravity field, set by :meth:`set_environment`.

    Args:
        robot: the :class:`~biped_oc.model.Biped` to build (a plant's robot).
        torque_limit, mu, timestep, foot_radius, solref, solimp: see :func:`mjcf`.
    """

    def __init__(self, robot: Biped, *, torque_limit: float | None = 100.0, mu: float = 0.7,
                 timestep: float | None = None, foot_radius: float | None = None, solref=None, solimp=None):
        mujoco = _mujoco()
        self.robot = robot
        self.xml = mjcf(robot, torque_limit=torque_limit, mu=mu, timestep=timestep, foot_radius=foot_radius,
                        solref=solref, solimp=solimp)
        try:
            self.model = mujoco.MjModel.from_xml_string(self.xml)
        except ValueError as exc:
            raise ModelError(f"MuJoCo refused the model of {robot.name!r}: {exc}") from exc
        if self.model.opt.cone != mujoco.mjtCone.mjCONE_ELLIPTIC:  # (the foot forces read the constraint forces)
            raise ModelError(f"the MuJoCo model of {robot.name!r} must have elliptic friction cones")
        self.data = mujoco.MjData(self.model)
        self.mj = mujoco
        self.ls, self.lt = robot.l_shin, robot.l_thigh
        self.foot_geoms = tuple(self.model.geom(f"foot_{n}").id for n in _LEGS)
        self.ground = self.model.geom("ground").id
        self.slope = 0.0
        self.set_environment(robot.slope, robot.force)

    # ------------------------------------------------------------------ environment
    def set_environment(self, slope: float, force: float) -> None:
        """MuJoCo's frame is the ground's: a slope ``gamma`` [rad] (uphill positive) and a push
        ``F`` [N] on the centre of mass are the gravity field ``R_y(gamma) (F / m, 0, -g)``."""
        gx, gz = force / self.robot.total_mass, -GRAVITY
        c, s = np.cos(slope), np.sin(slope)
        self.model.opt.gravity[:] = (c * gx + s * gz, 0.0, -s * gx + c * gz)
        self.slope = float(slope)

    # ------------------------------------------------------------------ coordinates
    def to_package(self, qpos: np.ndarray, qvel: np.ndarray, stance: int) -> tuple[np.ndarray, np.ndarray]:
        """The package's ``(q, v)`` ``(5,)`` from MuJoCo's ``qpos``, ``qvel`` ``(7,)`` with leg
        ``stance`` (0: a, 1: b) on the ground."""
        x = self.to_package_state(qpos, qvel, stance)
        return x[:NQ], x[NQ:]

    def to_package_state(self, qpos, qvel, stance: int) -> np.ndarray:
        """:meth:`to_package` as one state ``(q, v)`` ``(10,)`` (``qpos``, ``qvel``: arrays, or, on the
        loop's hot path, lists of floats)."""
        (hs, ks), (hw, kw) = _LEG_DOFS[stance], _LEG_DOFS[1 - stance]
        p, w = qpos, qvel
        return np.array((p[2] + p[hs] + p[ks] - self.slope, -p[ks], -p[hs], p[hw], p[kw],
                         w[2] + w[hs] + w[ks], -w[ks], -w[hs], w[hw], w[kw]))

    def _hip(self, q: np.ndarray, v: np.ndarray):
        """The hip's position over the stance foot in the ground's frame, its Jacobian ``(2, 5)``
        and ``Jdot v`` ``(2,)``."""
        a0, a1 = q[0] + self.slope, q[0] + q[1] + self.slope
        w0, w1 = v[0], v[0] + v[1]
        ls, lt = self.ls, self.lt
        p = np.array([ls * np.sin(a0) + lt * np.sin(a1), ls * np.cos(a0) + lt * np.cos(a1)])
        J = np.zeros((2, NQ))
        J[0, :2] = (ls * np.cos(a0) + lt * np.cos(a1), lt * np.cos(a1))
        J[1, :2] = (-ls * np.sin(a0) - lt * np.sin(a1), -lt * np.sin(a1))
        Jdv = np.array([-ls * np.sin(a0) * w0 ** 2 - lt * np.sin(a1) * w1 ** 2,
                        -ls * np.cos(a0) * w0 ** 2 - lt * np.cos(a1) * w1 ** 2])
        return p, J, Jdv

    def jacobian(self, q: np.ndarray, v: np.ndarray, stance: int) -> tuple[np.ndarray, np.ndarray]:
        """``J = d qvel / d v`` ``(7, 5)`` of the map with the stance foot pinned, and ``Jdot v`` ``(7,)``."""
        (hs, ks), (hw, kw) = _LEG_DOFS[stance], _LEG_DOFS[1 - stance]
        _, Jh, Jdv = self._hip(q, v)
        J = np.zeros((NQ_MJ, NQ))
        J[:2] = Jh
        J[2, :3] = 1.0
        J[hs, 2] = J[ks, 1] = -1.0
        J[hw, 3] = J[kw, 4] = 1.0
        return J, np.r_[Jdv, np.zeros(NQ_MJ - 2)]

    def from_package(self, q: np.ndarray, v: np.ndarray, stance: int, foot_x: float = 0.0):
        """MuJoCo's ``(qpos, qvel)`` ``(7,)`` of the package's state ``(q, v)`` with leg ``stance``'s
        foot at ``foot_x`` [m] along the ground."""
        (hs, ks), (hw, kw) = _LEG_DOFS[stance], _LEG_DOFS[1 - stance]
        p, _, _ = self._hip(q, v)
        J, _ = self.jacobian(q, v, stance)
        qpos = np.zeros(NQ_MJ)
        qpos[:2] = p + (foot_x, 0.0)
        qpos[2] = q[0] + q[1] + q[2] + self.slope
        qpos[hs], qpos[ks], qpos[hw], qpos[kw] = -q[2], -q[1], q[3], q[4]
        return qpos, J @ v

    def motor_command(self, u: np.ndarray, stance: int) -> np.ndarray:
        """MuJoCo's actuator controls (hip_a, knee_a, hip_b, knee_b) of the package's torque
        ``u`` ``(4,)`` [N m] with leg ``stance`` on the ground."""
        (hs, ks), (hw, kw) = _LEG_DOFS[stance], _LEG_DOFS[1 - stance]
        return np.array(self._motor_values(u, stance))

    @staticmethod
    def _motor_values(u, stance: int) -> list:
        """:meth:`motor_command` as a list of floats (the loop's hot path)."""
        (hs, ks), (hw, kw) = _LEG_DOFS[stance], _LEG_DOFS[1 - stance]
        u0, u1, u2, u3 = np.asarray(u, dtype=float).tolist()
        ctrl = [0.0] * NU
        ctrl[hs - 3], ctrl[ks - 3], ctrl[hw - 3], ctrl[kw - 3] = -u1, -u0, u2, u3
        return ctrl

    # ------------------------------------------------------------------ dynamics
    def set_state(self, qpos: np.ndarray, qvel: np.ndarray) -> None:
        d = self.data
        d.qpos[:], d.qvel[:] = qpos, qvel
        d.qacc_warmstart[:] = 0.0
        self.mj.mj_forward(self.model, d)

    def pinned_terms(self, q, v, stance: int = 0) -> tuple[np.ndarray, np.ndarray]:
        """MuJoCo's mass matrix and bias reduced to the pinned stance foot: ``(J' M J, J' (M Jdot v
        + b))``, ``(5, 5)`` and ``(5,)``, to compare with ``Biped.mass_matrix`` and ``Biped.bias``
        (the ground plays no part: the state is lifted clear of it)."""
        q, v = np.asarray(q, float), np.asarray(v, float)
        qpos, qvel = self.from_package(q, v, stance)
        qpos[1] += 10.0  # no contact
        self.set_state(qpos, qvel)
        M = np.zeros((NQ_MJ, NQ_MJ))
        self.mj.mj_fullM(self.model, self.data, M)
        J, Jdv = self.jacobian(q, v, stance)
        return J.T @ M @ J, J.T @ (M @ Jdv + self.data.qfrc_bias)

    # ------------------------------------------------------------------ contact
    def foot_forces(self) -> np.ndarray:
        """The ground's force on each foot ``(2, 2)`` (leg a, leg b; tangential, normal) [N] in
        the ground's frame, and whether another geom (the torso) touches the ground: ``(F, other)``."""
        F, other = self._foot_forces()
        return np.array(F), other

    def _foot_forces(self):
        """:meth:`foot_forces` as nested lists of floats (the loop's hot path)."""
        m, d = self.model, self.data
        F = [[0.0, 0.0], [0.0, 0.0]]
        other = None
        if not d.ncon:
            return F, other
        con = d.contact  # (the arrays of all contacts at once: cheaper than a struct per contact)
        efc = d.efc_force
        for (g1, g2), frame, adr, dim in zip(con.geom.tolist(), con.frame.tolist(), con.efc_address.tolist(),
                                             con.dim.tolist()):
            geom = g2 if g1 == self.ground else g1
            # the contact frame's force (normal, tangents): with elliptic cones (mjcf's, checked at
            # construction) MuJoCo's constraint forces themselves, the first min(dim, 3) of the
            # contact's rows (what mj_contactForce copies); none for an excluded contact
            fn, ft, fs = (efc[adr: adr + min(dim, 3)].tolist() + [0.0, 0.0])[:3] if adr >= 0 else (0.0, 0.0, 0.0)
            # its world (x, z), the normal from geom1 to geom2
            n0, n1, n2, t0, t1, t2, s0, s1, s2 = frame
            sign = -1.0 if g1 != self.ground else 1.0
            fx, fz = sign * (fn * n0 + ft * t0 + fs * s0), sign * (fn * n2 + ft * t2 + fs * s2)
            if geom in self.foot_geoms:
                leg = F[self.foot_geoms.index(geom)]
                leg[0] += fx
                leg[1] += fz
            else:
                other = m.geom(geom).name
        return F, other

    def foot_positions(self) -> np.ndarray:
        """The feet's centres ``(2, 2)`` (leg a, leg b; x, z) [m] in the ground's frame."""
        return np.array(self._foot_positions())

    def _foot_positions(self) -> tuple:
        """:meth:`foot_positions` as nested tuples of floats (the loop's hot path)."""
        xp = self.data.geom_xpos
        a, b = self.foot_geoms
        (ax, _, az), (bx, _, bz) = xp[a].tolist(), xp[b].tolist()
        return (ax, az), (bx, bz)


# --------------------------------------------------------------------------- the walk
SLIDE_LIMIT = 0.01
"""How far the stance foot may slide along the ground during its step before it is a fall [m]."""
IMPACT_RESET = True
"""At the contact signal the controller starts its step (its correction) on the model's impact map
of its last reading before the landing: MuJoCo's landing is not over at the next tick."""
IMPACT_TICKS = 4
"""... and for this many ticks it reads the impact map's velocities in place of MuJoCo's, which
are still in the landing's transient: on the paper robot the new stance foot's normal force
reads 4.8 kN at the first tick after the touchdown, then 1.1 kN, 260 N, 100 N and 170 N, and is
near the step's level (about 440 N) at the sixth (:data:`SOLREF`; the default Case 2 design's
first landing of the Fig. 2 walk). With 4 the controller reads MuJoCo's velocities from the
fifth tick. Chosen by ``apps/engines.py`` on the paper robot (3 / 4 / 5 ticks; the default's and
the CLF-QP's and IO law's s* in MuJoCo): with 3, Case 2's velocity outputs read the fourth
tick's mid-landing velocities, the IO law (``robot_io``, no contact limits) asks for the torque
bound 4-7 ms after the touchdown, its reaction reaches the friction cone and its stance foot
slides 1 cm within 3 steps of the Fig. 2 walk (s* 0.44 / 4.22 / 4.22, the CLF-QP's 4.00 / 4.67 /
3.78); with 5, the default Case 1's walks from 3.3 and 4 times the Fig. 2 errors no longer
settle within MuJoCo's 6 % band (s* 5.78 / 5.78 / 3.11)."""
LANDING_WATCH = 0.01
"""Above this height [m] of the swing foot's centre MuJoCo steps a whole tick at once: to reach the
ground within the tick from there (1.25 ms: MuJoCo's positions are those its last step started
from) the foot would have to fall at 8 m/s. Below it, step by step, each step's contacts
checked for the touchdown."""
LIFTOFF_TIME = 0.05
"""How long after a touchdown the trailing foot may stay on the ground (double support) [s]."""


class _MujocoWalk:
    """One walk in MuJoCo, the controller through the sampled loop's ticks (:mod:`biped_oc.sampled`)."""

    def __init__(self, run, loop, steps: int, timestep: float):
        self.run, self.loop, self.steps = run, loop, steps
        self.robot = run.plant.robot
        self.friction = run.plant.friction
        timestep = TIMESTEP if timestep is None else timestep
        self.mb = MujocoBiped(self.robot, torque_limit=run.world.torque_limit, mu=run.world.mu, timestep=timestep)
        self.nsub = max(1, int(round(loop.dt / timestep)))
        if abs(self.nsub * timestep - loop.dt) > 1e-12:
            raise StateError(f"MuJoCo's time step {timestep:g} s must divide the control tick {loop.dt:g} s")
        self.h = timestep
        self.impact_reset = IMPACT_RESET

    def _state(self) -> np.ndarray:
        d = self.mb.data
        return self.mb.to_package_state(d.qpos, d.qvel, self.stance)

    def _new_step(self, k: int, t: float) -> None:
        mb = self.mb
        self.k = k
        self.env, self.plant = self.run.environment(k)
        turn = self.env[0] - mb.slope
        mb.set_environment(*self.env)
        if turn:
            self._turn(turn)
        self.t_step = t
        self.step_u, self.step_F, self.step_status = [], [], []
        self.passed = self.lifted = self.ticks.passed = False
        self.foot_start = mb.foot_positions()[self.stance, 0]

    def _turn(self, turn: float) -> None:
        """A new step's ground has another slope: MuJoCo's frame is the ground's, so the robot's state
        turns by ``turn`` [rad] about its new stance foot (the package's angles from the vertical stay
        as they were: the ground kinks under the new stance foot). A trailing foot that the turn puts
        under the new ground line goes through it until it has risen above it."""
        mb, d = self.mb, self.mb.data
        foot = mb.foot_positions()[self.stance]
        c, s = np.cos(turn), np.sin(turn)
        rot = np.array([[c, s], [-s, c]])  # (x, z): a direction at angle phi from +z goes to phi + turn
        d.qpos[:2] = foot + rot @ (d.qpos[:2] - foot)
        d.qvel[:2] = rot @ d.qvel[:2]
        d.qpos[2] += turn
        mb.mj.mj_forward(mb.model, d)
        if mb.foot_positions()[1 - self.stance, 1] < 0.0:
            self.through = True
            self._set_contact(1 - self.stance, False)

    def walk(self, q, v, start_tolerance: float) -> None:
        from .sampled import _Done, _Ticks

        run = self.run
        self.stance = 0
        mb = self.mb
        env, self.plant = run.environment(0)
        self.plant.check_state(q, foot_tolerance=start_tolerance, what="initial state")
        mb.set_environment(*env)
        mb.set_state(*mb.from_package(q, v, 0))
        # a trailing foot that starts under the ground (the package's start tolerance) goes through it
        self.through = mb.foot_positions()[1, 1] < 0.0
        self._set_contact(1, not self.through)
        x = self._state()
        self.ticks = _Ticks(run, self.loop, x, impact_reset=self.impact_reset, impact_ticks=IMPACT_TICKS)
        self.pending = None
        self._new_step(0, run.t)
        try:
            try:
                self._walk_ticks(run.t)
            finally:
                if not isinstance(sys.exc_info()[1], _Done):
                    self.ticks.check_decoupling()
        except _Done:
            pass
        except _Fall as f:
            run.fall = f
            if self.pending is not None:  # a landing made before the fall
                self._record(self._state(), last=True)
        self.ticks.flush()

    def _set_contact(self, leg: int, on: bool) -> None:
        g = self.mb.foot_geoms[leg]
        self.mb.model.geom_contype[g], self.mb.model.geom_conaffinity[g] = (1, 2) if on else (0, 0)

    def _walk_ticks(self, t0: float) -> None:
        run, mb, ticks = self.run, self.mb, self.ticks
        m, d, mj = mb.model, mb.data, mb.mj
        add = ticks.rows.append
        h, n = self.h, 0
        while True:
            t = t0 + n * self.loop.dt
            qpos, qvel = d.qpos.tolist(), d.qvel.tolist()
            x = mb.to_package_state(qpos, qvel, self.stance)
            F = self._check(t, qpos, qvel)
            if self.pending is not None:  # the touchdown's record, once its transient is over
                if self.pending_left == 0:
                    self._record(x)
                else:
                    self.pending_left -= 1
            u, rho, y, qh, vh = ticks.tick(t, x, self.k)
            d.ctrl[:] = mb._motor_values(u, self.stance)
            Fs = F[self.stance]
            add((t, rho, self.k, x[:NQ], x[NQ:], u, y, Fs, run.foot_w, self.env[0], qh, vh))
            self.step_u.append(u)
            self.step_F.append(Fs)
            self.step_status.append(ticks.status)
            if self.friction is None and (not self.passed or d.geom_xpos[self._swing_geom(), 2] > LANDING_WATCH):
                mj.mj_step(m, d, self.nsub)  # no landing to look for within the tick: the tick at once
                n += 1
                continue
            for j in range(self.nsub):
                if self.friction is not None:
                    v_pkg = mb.to_package(d.qpos, d.qvel, self.stance)[1]
                    d.qfrc_applied[3:] = mb.motor_command(self.friction.torque(v_pkg), self.stance)
                if self.passed:
                    before = (d.qpos.copy(), d.qvel.copy())
                mj.mj_step(m, d)
                if self.passed and self._swing_contact():
                    self._land(t + j * h, before)
            n += 1

    def _swing_geom(self) -> int:
        """The swing foot's geom id."""
        return self.mb.foot_geoms[1 - self.stance]

    def _swing_contact(self) -> bool:
        """Whether the swing foot touches the ground (after a MuJoCo step)."""
        d = self.mb.data
        return d.ncon > 0 and self._swing_geom() in d.contact.geom.ravel().tolist()  # (ncon, 2)

    def _check(self, t: float, qpos: list, qvel: list) -> list:
        """At a tick with MuJoCo's state ``qpos``, ``qvel`` (lists of floats): the falls, the swing
        foot's lift-off and passing; the feet's forces (two (tangential, normal) lists of floats
        [N], legs a and b)."""
        mb, run = self.mb, self.run
        if not math.isfinite(sum(qpos) + sum(qvel)):  # (NaN and inf propagate into the sum)
            raise _Fall("MuJoCo's state is not finite", t)
        F, other = mb._foot_forces()
        if other is not None:
            raise _Fall(f"the {other} touched the ground", t)
        if qpos[1] < run.hip_min:
            raise _Fall("hip too low (the robot collapses)", t)
        feet = mb._foot_positions()
        st, sw = self.stance, 1 - self.stance
        slide = abs(feet[st][0] - self.foot_start)
        if slide > SLIDE_LIMIT:
            raise _Fall(f"the stance foot slid {slide * 100:.2g} cm along the ground", t)
        if self.through and feet[sw][1] > 0.0:
            self.through = False
            self._set_contact(sw, True)
        on_ground = F[sw][1] > 0.0
        if not self.lifted:
            if not on_ground and feet[sw][1] > 0.0:
                self.lifted = True
            elif t - self.t_step > LIFTOFF_TIME:
                raise _Fall(f"the trailing foot did not lift off within {LIFTOFF_TIME * 1000:g} ms", t)
        elif not self.passed:
            if on_ground:
                raise _Fall("swing foot scuffed the ground behind the stance foot", t)
            if feet[sw][0] > feet[st][0]:
                self.passed = self.ticks.passed = True
        return F

    def _land(self, t: float, before) -> None:
        """The swing foot's first contact ahead of the stance foot at ``t``, in the state ``before``
        (MuJoCo's contacts after a step are those of the state it started from): the step's record
        is made once the landing's transient is over. The walk's last landing ends it there."""
        from .sampled import _Done

        mb = self.mb
        self.ticks.check_decoupling()
        qm, vm = mb.to_package(*before, self.stance)
        feet = mb.foot_positions()
        length = feet[1 - self.stance, 0] - feet[self.stance, 0]
        if length <= 0.0:
            raise _Fall("swing foot came down behind the stance foot", t)
        self.pending = (self.k, self.plant, self.env, self.t_step, t, qm, vm, length, self.step_u, self.step_F,
                        self.step_status, self.ticks.estimate_used)
        self.pending_left = 1 + IMPACT_TICKS
        self.stance = 1 - self.stance
        if len(self.run.records) + 1 == self.steps:  # the last landing: its transient with the motors held
            mb.mj.mj_step(mb.model, mb.data, self.pending_left * self.nsub)
            self._record(self._state(), last=True)
            raise _Done
        self.ticks.landed()
        self._new_step(self.k + 1, t)

    def _record(self, x: np.ndarray, last: bool = False) -> None:
        """The last touchdown's step record. Its post-landing state ``x`` is MuJoCo's at the end of
        the landing's transient, ``1 + IMPACT_TICKS`` ticks after the touchdown (there is no
        instantaneous impact; the state is that far into the next step); no impulse (zeros)."""
        from .sampled import _Done

        k, plant, env, t_start, t_imp, qm, vm, length, su, sF, ss, est = self.pending
        self.pending = None
        samples = {"u": np.array(su).reshape(-1, 4), "F": np.array(sF).reshape(-1, 2), "status": ss}
        self.run.record(k, plant, env, t_start, t_imp, qm, vm, x[:NQ], x[NQ:], np.zeros(2), samples, est, length)
        if len(self.run.records) == self.steps and not last:
            raise _Done


def run_mujoco(run, loop, q, v, steps: int, start_tolerance: float, timestep: float | None = None) -> None:
    """Walk ``steps`` steps of ``run`` (:class:`biped_oc.simulation._Run`) in MuJoCo, the controller
    in the sampled ``loop``."""
    _MujocoWalk(run, loop, steps, timestep).walk(q, v, start_tolerance)
