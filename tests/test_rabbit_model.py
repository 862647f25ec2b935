"""RABBIT (``urdf/rabbit.urdf``, ``load_robot("rabbit")``) against an independent closed-form model.

RABBIT has offset centres of mass, rotational inertia and (by default) the motors'
reflected inertia (Pinocchio's armature), none of which the paper's point-mass robot
exercises. The reference here is written from scratch, without Pinocchio:

* absolute link angles ``phi_k = q0 + ... + qk`` (rotations about +y; ``e(phi) = (sin, cos)``
  is the link's "up" direction), joint and centre-of-mass positions in (x, z);
* kinetic energy ``T = 1/2 sum_k (m_k |v_ck|^2 + I_k w_k^2) + 1/2 sum_j a_j qdot_j^2``
  (``w_k = qdot_0 + ... + qdot_k``; ``a_j`` the armature of actuated joint j = 1..4,
  which spins with the relative joint rate), potential ``V = -sum_k m_k g . c_k``;
* hence ``M = sum m J^T J + sum I S^T S + diag(0, a, a, a, a)`` and, since ``S`` (``w = S v``)
  and the armature are constant, ``h = sum m J^T (Jdot v - g)``; the reference itself is
  checked against Lagrange's equations by central differences of ``T`` and ``V``;
* the angular momentum about a point ``p``: ``sum m ((c - p) x v_c)_y + I w``. The armature
  does not contribute: it models a rotor inside a link, whose momentum Pinocchio's
  centroidal momentum (hence :meth:`Biped.angular_momentum_about`) does not see;
* the impact: the same chain on a free base (x, z), ``M_f (v+ - v-) = J^T Lambda``,
  ``J v+ = 0``, solved as a KKT system.

What the impact conserves with the armature: the momentum conjugate to a rigid rotation of
the whole robot about the new contact point P. That direction moves no relative joint, so
the armature (a function of the relative rates only) adds nothing to it: it is the links'
angular momentum about P, and the impulse at P does no work along it. It is therefore
conserved through the impact with or without the armature, while the generalized momenta of
the actuated joints (which do include ``a_j qdot_j``) jump by ``J^T Lambda``; both are tested.

Measured on this machine (pin 4.1.0, numpy 2.4; 20 seeds, the 3 robots, pushes 0 and 15 N):
closed form vs Pinocchio <= 1.1e-14 (M), 5.7e-14 (h), 5.7e-14 J (energy), 1.1e-14 (angular
momentum); the reference vs Lagrange's equations by central differences <= 6.2e-13 (M),
6.9e-9 (h); impact vs the closed-form KKT solve <= 4e-14 (v+), 2.3e-14 N s (Lambda), momentum
balance <= 2.7e-14, the links' L_P conserved to 2.8e-14; passive energy drift over 0.2 s
<= 4.1e-14 relative (bound 1e-9). The file runs in ~1.5 s.
"""

from __future__ import annotations

import pickle
from dataclasses import dataclass

import numpy as np
import pytest
from scipy.integrate import solve_ivp

from biped_oc import Biped
from biped_oc import model as bm
from biped_oc.robots import RABBIT_ARMATURE, SHIPPED, load_robot, shipped_robots

from conftest import contact_state, random_state

G = 9.81
RABBIT_URDF = bm.urdf_dir() / "rabbit.urdf"
PAPER_URDF = bm.urdf_dir() / "five_link_biped.urdf"
SEEDS = range(4)
FORCES = (0.0, 15.0)


# --------------------------------------------------------------------------- published parameters
@dataclass(frozen=True)
class Spec:
    """A five-link biped in physical terms (independent of the URDF's frame conventions).

    ``c_torso``: torso COM above the hip; ``c_femur``: femur COM below the hip;
    ``c_tibia``: tibia COM below the knee [m]. Inertias about the link COM [kg m^2].
    """

    m_torso: float
    m_femur: float
    m_tibia: float
    l_torso: float
    l_femur: float
    l_tibia: float
    c_torso: float
    c_femur: float
    c_tibia: float
    I_torso: float
    I_femur: float
    I_tibia: float
    armature: float

    @property
    def m_total(self):
        return self.m_torso + 2 * self.m_femur + 2 * self.m_tibia


#: Westervelt et al. 2007 / Chevallereau et al. 2003.
RABBIT = Spec(12.0, 6.8, 3.2, 0.625, 0.4, 0.4, 0.24, 0.11, 0.24, 1.33, 0.47, 0.20, 3.32e-4 * 50**2)
#: The paper's Table I: point masses at the link centres.
PAPER = Spec(10.0, 6.0, 3.0, 0.4, 0.4, 0.4, 0.2, 0.2, 0.2, 0.0, 0.0, 0.0, 0.0)
SPECS = {
    "paper": PAPER,
    "rabbit": RABBIT,
    "rabbit-no-armature": Spec(**{**RABBIT.__dict__, "armature": 0.0}),
}


# --------------------------------------------------------------------------- closed-form model
def _e(phi):
    return np.array([np.sin(phi), np.cos(phi)])


def _de(phi):
    return np.array([np.cos(phi), -np.sin(phi)])


def cf_bodies(s: Spec):
    """The five links as (mass, inertia, terms) with terms [(c, k)]: the COM is sum c e(phi_k)."""
    hip = [(s.l_tibia, 0), (s.l_femur, 1)]
    return [
        (s.m_tibia, s.I_tibia, [(s.l_tibia - s.c_tibia, 0)]),  # stance tibia: ankle -> COM
        (s.m_femur, s.I_femur, [(s.l_tibia, 0), (s.l_femur - s.c_femur, 1)]),  # stance femur
        (s.m_torso, s.I_torso, hip + [(s.c_torso, 2)]),  # torso
        (s.m_femur, s.I_femur, hip + [(-s.c_femur, 3)]),  # swing femur: hip -> COM, downward
        (s.m_tibia, s.I_tibia, hip + [(-s.l_femur, 3), (-s.c_tibia, 4)]),  # swing tibia
    ]


def cf_foot_terms(s: Spec):
    return [(s.l_tibia, 0), (s.l_femur, 1), (-s.l_femur, 3), (-s.l_tibia, 4)]


def cf_pos(terms, q):
    phi = np.cumsum(q)
    return sum((c * _e(phi[k]) for c, k in terms), np.zeros(2))


def cf_jac(terms, q):
    """(2, 5): d e(phi_k)/d q_j = de(phi_k) for every j <= k."""
    phi = np.cumsum(q)
    J = np.zeros((2, 5))
    for c, k in terms:
        J[:, : k + 1] += c * _de(phi[k])[:, None]
    return J


def cf_jdot_v(terms, q, v):
    phi, w = np.cumsum(q), np.cumsum(v)
    return sum((-c * w[k] ** 2 * _e(phi[k]) for c, k in terms), np.zeros(2))


def cf_spin_row(k):
    """S_k (5,): the absolute angular velocity of link k is S_k v = v_0 + ... + v_k."""
    return (np.arange(5) <= k).astype(float)


def cf_field(s: Spec, force):
    return np.array([force / s.m_total, -G])


def cf_mass_matrix(s: Spec, q):
    M = np.diag([0.0] + [s.armature] * 4)
    for k, (m, inertia, terms) in enumerate(cf_bodies(s)):
        J, S = cf_jac(terms, q), cf_spin_row(k)
        M += m * J.T @ J + inertia * np.outer(S, S)
    return M


def cf_bias(s: Spec, q, v, force=0.0):
    g = cf_field(s, force)
    return sum(m * cf_jac(t, q).T @ (cf_jdot_v(t, q, v) - g) for m, _, t in cf_bodies(s))


def cf_kinetic(s: Spec, q, v):
    """T written from the link velocities (not from M): 1/2 sum (m |v_c|^2 + I w^2) + armature."""
    w = np.cumsum(v)
    T = 0.5 * s.armature * float(v[1:] @ v[1:])
    for k, (m, inertia, terms) in enumerate(cf_bodies(s)):
        vc = cf_jac(terms, q) @ v
        T += 0.5 * (m * vc @ vc + inertia * w[k] ** 2)
    return T


def cf_potential(s: Spec, q, force=0.0):
    g = cf_field(s, force)
    return -sum(m * g @ cf_pos(t, q) for m, _, t in cf_bodies(s))


def cf_com(s: Spec, q):
    return sum(m * cf_pos(t, q) for m, _, t in cf_bodies(s)) / s.m_total


def cf_angular_momentum(s: Spec, q, v, point, base_velocity=np.zeros(2)):
    """y component of sum m (c - p) x v_c + I w (links only: no rotor term), stance foot at the origin
    moving with ``base_velocity``."""
    w = np.cumsum(v)
    L = 0.0
    for k, (m, inertia, terms) in enumerate(cf_bodies(s)):
        r, vc = cf_pos(terms, q) - point, base_velocity + cf_jac(terms, q) @ v
        L += m * (r[1] * vc[0] - r[0] * vc[1]) + inertia * w[k]
    return L


def cf_free_terms(s: Spec, q):
    """Free-base model (coordinates x, z, q0..q4): M_f (7, 7) and the swing-foot Jacobian (2, 7)."""
    Mf = np.diag([0.0, 0.0, 0.0] + [s.armature] * 4)
    for k, (m, inertia, terms) in enumerate(cf_bodies(s)):
        J = np.hstack([np.eye(2), cf_jac(terms, q)])
        S = np.r_[0.0, 0.0, cf_spin_row(k)]
        Mf += m * J.T @ J + inertia * np.outer(S, S)
    return Mf, np.hstack([np.eye(2), cf_jac(cf_foot_terms(s), q)])


def cf_impact(s: Spec, q, v):
    """Plastic impact at the swing foot: [M_f -J^T; J 0] [v+; Lambda] = [M_f v-; 0]."""
    Mf, J = cf_free_terms(s, q)
    K = np.block([[Mf, -J.T], [J, np.zeros((2, 2))]])
    sol = np.linalg.solve(K, np.r_[Mf @ np.r_[0.0, 0.0, v], 0.0, 0.0])
    return sol[:7], sol[7:]


def central_diff(f, x, h=1e-5):
    x = np.asarray(x, dtype=float)
    cols = []
    for i in range(x.size):
        e = np.zeros_like(x)
        e[i] = h
        cols.append((np.asarray(f(x + e)) - np.asarray(f(x - e))) / (2 * h))
    return np.stack(cols, axis=-1)


# --------------------------------------------------------------------------- fixtures
@pytest.fixture(scope="module", params=list(SPECS))
def named(request):
    """(name, Biped from load_robot(name), Spec) for the paper's robot and RABBIT with and without armature."""
    return request.param, load_robot(request.param), SPECS[request.param]


@pytest.fixture(scope="module", params=["rabbit", "rabbit-no-armature"])
def rabbit(request):
    return load_robot(request.param), SPECS[request.param]


def free_velocity_after(robot, res):
    base = res.trailing_velocity[0] * robot.tangent + res.trailing_velocity[1] * robot.normal
    return np.r_[base, bm.R @ res.v]


# --------------------------------------------------------------------------- the description
def test_rabbit_loads_and_reads_back_the_published_parameters():
    for robot in (Biped.from_urdf(RABBIT_URDF), load_robot("rabbit")):
        np.testing.assert_allclose(robot.masses, [3.2, 6.8, 12.0, 6.8, 3.2], rtol=0, atol=1e-15)
        assert robot.total_mass == pytest.approx(32.0, abs=1e-12)
        assert (robot.l_shin, robot.l_thigh, robot.l_torso) == pytest.approx((0.4, 0.4, 0.625), abs=1e-15)
        assert robot.leg_length == pytest.approx(0.8, abs=1e-15)
        I = [robot.model.inertias[i] for i in range(1, 6)]
        # COM lever from each link's frame origin: stance links from the lower joint, swing links from the upper
        np.testing.assert_allclose([x.lever[2] for x in I], [0.4 - 0.24, 0.4 - 0.11, 0.24, -0.11, -0.24], rtol=0, atol=1e-15)
        for x in I:
            assert x.lever[0] == 0.0 and x.lever[1] == 0.0
        # rotational inertia about the link COM, y axis; no product of inertia couples y to the others
        np.testing.assert_allclose([x.inertia[1, 1] for x in I], [0.20, 0.47, 1.33, 0.47, 0.20], rtol=0, atol=1e-15)
        for x in I:
            assert x.inertia[0, 1] == x.inertia[1, 2] == 0.0
        # physical positions at the upright pose
        pts = robot.points(np.zeros(5))
        for name, z in {"stance_knee": 0.4, "hip": 0.8, "torso_top": 1.425, "swing_knee": 0.4, "swing_foot": 0.0}.items():
            np.testing.assert_allclose(pts[name], [0.0, z], rtol=0, atol=1e-15, err_msg=name)
        com_z = (2 * 3.2 * 0.16 + 2 * 6.8 * 0.69 + 12.0 * 1.04) / 32.0
        np.testing.assert_allclose(pts["com"], [0.0, com_z], rtol=0, atol=1e-15)


def test_rabbit_armature_is_on_the_four_actuated_joints_only():
    assert RABBIT_ARMATURE == pytest.approx(0.83, rel=1e-14)
    robot = load_robot("rabbit")
    assert robot.name == "rabbit"
    np.testing.assert_allclose(robot.armature, [0.83] * 4, rtol=1e-14, atol=0)
    np.testing.assert_allclose(robot.model.armature, [0.0] + [0.83] * 4, rtol=1e-14, atol=0)
    # the free model of the impact: base x, z and the unactuated ankle carry none
    np.testing.assert_allclose(robot.free_model.armature, [0.0, 0.0, 0.0] + [0.83] * 4, rtol=1e-14, atol=0)
    q = np.array([0.1, -0.2, 0.3, 0.1, 0.2])
    bare = load_robot("rabbit-no-armature")
    np.testing.assert_allclose(robot.mass_matrix(q) - bare.mass_matrix(q), np.diag([0.0] + [0.83] * 4), rtol=0, atol=1e-14)
    assert Biped.from_urdf(RABBIT_URDF).armature.tolist() == [0.0] * 4  # the URDF alone has none


def test_rabbit_names_and_the_armature_switch():
    assert {"paper", "rabbit", "rabbit-no-armature"} <= set(shipped_robots())
    assert SHIPPED["rabbit"][0] == SHIPPED["rabbit-no-armature"][0] == "rabbit.urdf"
    with_arm, bare = load_robot("rabbit"), load_robot("rabbit-no-armature")
    assert bare.name == "rabbit-no-armature" and not np.any(bare.armature)
    assert with_arm.digest() != bare.digest()  # the armature is part of the robot's identity
    # the keyword gives the same robot, under the name a gait or design file can reload it by
    off = load_robot("rabbit", armature=0.0)
    assert off.name == "rabbit-no-armature" and off.digest() == bare.digest()
    assert load_robot("rabbit-no-armature", armature=RABBIT_ARMATURE).digest() == with_arm.digest()
    other = load_robot("rabbit", armature=0.5)
    assert other.name not in SHIPPED and other.armature.tolist() == [0.5] * 4
    assert load_robot("rabbit", name="mine", armature=0.0).name == "mine"
    assert load_robot("paper").name == "paper"


def test_rabbit_urdf_has_the_paper_topology_and_names():
    yourdfpy = pytest.importorskip("yourdfpy")
    urdf = yourdfpy.URDF.load(str(RABBIT_URDF))
    assert urdf.validate()
    ref = yourdfpy.URDF.load(str(PAPER_URDF))
    assert [j.name for j in urdf.robot.joints] == [j.name for j in ref.robot.joints]
    assert [(j.parent, j.child, j.type, tuple(j.axis)) for j in urdf.robot.joints] == \
        [(j.parent, j.child, j.type, tuple(j.axis)) for j in ref.robot.joints]
    assert sorted(lk.name for lk in urdf.robot.links) == sorted(lk.name for lk in ref.robot.links)
    movable = [j.name for j in urdf.robot.joints if j.type != "fixed"]
    assert movable == ["q0_stance_ankle", "q1_stance_knee", "q2_stance_hip", "q3_swing_hip", "q4_swing_knee"]
    a, b = load_robot("rabbit").model, load_robot("paper").model
    assert list(a.names) == list(b.names)
    assert [f.name for f in a.frames] == [f.name for f in b.frames]
    assert [f.parentJoint for f in a.frames] == [f.parentJoint for f in b.frames]


def test_rabbit_visuals_pair_up_for_the_viewer():
    from biped_oc.viz import _RobotDrawing

    paths = [n.path for n in _RobotDrawing(load_robot("rabbit")).nodes]
    assert len(paths) == 12 and len(set(paths)) == 12


def test_rabbit_pickle_round_trip():
    robot = load_robot("rabbit", slope=0.05, force=-7.0, mu=0.4)
    clone = pickle.loads(pickle.dumps(robot))
    what = lambda r: (r.name, r.slope, r.force, r.mu, r.urdf)  # noqa: E731
    assert what(clone) == what(robot)
    np.testing.assert_array_equal(clone.armature, robot.armature)
    np.testing.assert_array_equal(clone.model.armature, robot.model.armature)
    np.testing.assert_array_equal(clone.free_model.armature, robot.free_model.armature)
    assert clone.digest() == robot.digest() == load_robot("rabbit").digest()
    q, v = random_state(np.random.default_rng(3))
    np.testing.assert_array_equal(clone.mass_matrix(q), robot.mass_matrix(q))
    np.testing.assert_array_equal(clone.bias(q, v), robot.bias(q, v))
    np.testing.assert_array_equal(clone.impact(q, v).v, robot.impact(q, v).v)
    assert clone._ws is not robot._ws
    env = robot.with_environment(slope=0.0)
    assert env.digest() == robot.digest() and env.armature.tolist() == robot.armature.tolist()


# --------------------------------------------------------------------------- dynamics vs the closed form
@pytest.mark.parametrize("force", FORCES)
@pytest.mark.parametrize("seed", SEEDS)
def test_mass_matrix_and_bias_match_closed_form_lagrangian(named, force, draw_state):
    _, base, s = named
    robot = base.with_environment(force=force)
    q, v = draw_state()
    np.testing.assert_allclose(robot.mass_matrix(q), cf_mass_matrix(s, q), rtol=0, atol=1e-12)
    np.testing.assert_allclose(robot.bias(q, v), cf_bias(s, q, v, force), rtol=0, atol=1e-12)
    T, V = robot.energy(q, v)
    assert T == pytest.approx(cf_kinetic(s, q, v), abs=1e-12)
    assert V == pytest.approx(cf_potential(s, q, force), abs=1e-12)
    np.testing.assert_allclose(robot.com(q), cf_com(s, q), rtol=0, atol=1e-14)
    u = np.random.default_rng(7).normal(0.0, 10.0, 4)
    qdd = np.linalg.solve(cf_mass_matrix(s, q), bm.B @ u - cf_bias(s, q, v, force))
    np.testing.assert_allclose(robot.forward_dynamics(q, v, u), qdd, rtol=0, atol=1e-10)


@pytest.mark.parametrize("seed", SEEDS)
def test_closed_form_is_lagrange_equation(named, draw_state):
    """Check the reference itself from T and V alone (central differences): M = d^2 T / dv^2 and
    h = d/dt(dT/dv)|_{qdd=0} - dT/dq + dV/dq = (d^2 T / dv dq) v - dT/dq + dV/dq."""
    _, _, s = named
    q, v = draw_state()
    force = 11.0
    # T is quadratic in v, so differences in v are exact for any step: a large one avoids round-off
    dT_dv = lambda x, y: central_diff(lambda w: cf_kinetic(s, x, w), y, h=0.1)  # noqa: E731
    M_fd = central_diff(lambda y: dT_dv(q, y), v, h=0.1)
    np.testing.assert_allclose(M_fd, cf_mass_matrix(s, q), rtol=0, atol=1e-10)
    h_fd = (central_diff(lambda x: dT_dv(x, v), q) @ v - central_diff(lambda x: cf_kinetic(s, x, v), q)
            + central_diff(lambda x: cf_potential(s, x, force), q))
    np.testing.assert_allclose(h_fd, cf_bias(s, q, v, force), rtol=0, atol=1e-8)


@pytest.mark.parametrize("seed", SEEDS)
def test_angular_momentum_includes_rotational_inertia(named, draw_state, rng):
    name, robot, s = named
    q, v = draw_state()
    for p in (np.zeros(2), rng.uniform(-1.0, 1.0, 2), robot.points(q)["swing_foot"]):
        L = robot.angular_momentum_about(q, v, p)
        assert L == pytest.approx(cf_angular_momentum(s, q, v, p), abs=1e-12)
    if name != "paper":
        # the spin term sum I w is a sizeable part of it (a point-mass model would miss it)
        spin = sum(inertia * w for (_, inertia, _), w in zip(cf_bodies(s), np.cumsum(v)))
        point_masses = cf_angular_momentum(Spec(**{**s.__dict__, "I_torso": 0, "I_femur": 0, "I_tibia": 0}), q, v, np.zeros(2))
        assert robot.angular_momentum_about(q, v, np.zeros(2)) == pytest.approx(point_masses + spin, abs=1e-12)
        assert abs(spin) > 1e-2
    # the armature does not enter it: the same links with and without rotors have the same momentum
    if name == "rabbit":
        bare = load_robot("rabbit-no-armature")
        L_bare = bare.angular_momentum_about(q, v, np.zeros(2))
        assert robot.angular_momentum_about(q, v, np.zeros(2)) == pytest.approx(L_bare, abs=1e-13)


# --------------------------------------------------------------------------- impact
def _impact_states(rng):
    """Random states and a double-support landing (both feet on the ground, swing foot moving down)."""
    states = [random_state(rng) for _ in range(3)]
    states.append((contact_state(0.2, torso=0.15), np.array([1.1, 0.3, -1.2, -0.4, 0.5])))
    return states


@pytest.mark.parametrize("seed", range(2))
def test_impact_matches_closed_form_kkt(rabbit, rng):
    robot, s = rabbit
    for q, v in _impact_states(rng):
        res = robot.impact(q, v)
        vf_ref, lam_ref = cf_impact(s, q, v)
        np.testing.assert_allclose(free_velocity_after(robot, res), vf_ref, rtol=0, atol=1e-12 * max(1.0, np.abs(vf_ref).max()))
        lam = res.impulse[0] * robot.tangent + res.impulse[1] * robot.normal
        np.testing.assert_allclose(lam, lam_ref, rtol=0, atol=1e-12 * max(1.0, np.abs(lam_ref).max()))


@pytest.mark.parametrize("seed", range(2))
def test_impact_momentum_balance_with_armature(rabbit, rng):
    """M_f (v+ - v-) = J^T Lambda in every row (the actuated rows include the rotors' a_j qdot_j),
    J v+ = 0, and the links' angular momentum about the new contact point is conserved."""
    robot, s = rabbit
    for q, v in _impact_states(rng):
        res = robot.impact(q, v)
        vf = free_velocity_after(robot, res)
        lam = res.impulse[0] * robot.tangent + res.impulse[1] * robot.normal
        Mf, J = cf_free_terms(s, q)
        dp = Mf @ (vf - np.r_[0.0, 0.0, v])
        scale = max(1.0, np.abs(Mf @ vf).max())
        np.testing.assert_allclose(dp, J.T @ lam, rtol=0, atol=1e-12 * scale)
        np.testing.assert_allclose(J @ vf, 0.0, rtol=0, atol=1e-12 * max(1.0, np.abs(vf).max()))
        # linear momentum: the whole impulse goes into the COM velocity
        _, vc_minus = robot.com(q, v)
        _, vc_plus = robot.com(res.q, res.v)
        np.testing.assert_allclose(robot.total_mass * (vc_plus - vc_minus), lam, rtol=0, atol=1e-12 * max(1.0, np.abs(lam).max()))
        # angular momentum of the links about the contact point P (see the module docstring)
        P = cf_pos(cf_foot_terms(s), q)
        L_minus = cf_angular_momentum(s, q, v, P)
        tol = 1e-12 * max(1.0, abs(L_minus))
        assert cf_angular_momentum(s, q, vf[2:], P, base_velocity=vf[:2]) == pytest.approx(L_minus, abs=tol)
        assert robot.angular_momentum_about(q, v, P) == pytest.approx(L_minus, abs=tol)
        # ... and the relabelled state seen from the new stance foot (at the origin of the new pinned model)
        assert robot.angular_momentum_about(res.q, res.v, np.zeros(2)) == pytest.approx(L_minus, abs=tol)
        # the direction of that conservation law: a rigid rotation about P moves no actuated joint
        # (a point at d = r - P moves with w (d_z, -d_x); the ankle, at the origin, has d = -P)
        delta = np.r_[-P[1], P[0], 1.0, 0.0, 0.0, 0.0, 0.0]
        np.testing.assert_allclose(J @ delta, 0.0, rtol=0, atol=1e-14)
        assert delta @ Mf @ vf == pytest.approx(L_minus, abs=tol)
        # a plastic impact dissipates (kinetic energy with the rotors)
        assert cf_kinetic(s, res.q, res.v) <= cf_kinetic(s, q, v) + 1e-12


def test_armature_changes_the_impact():
    q, v = contact_state(0.2, torso=0.15), np.array([1.1, 0.3, -1.2, -0.4, 0.5])
    with_arm, bare = load_robot("rabbit").impact(q, v), load_robot("rabbit-no-armature").impact(q, v)
    assert np.abs(with_arm.v - bare.v).max() > 1e-2
    assert with_arm.a2_ok(0.7) and bare.a2_ok(0.7)


# --------------------------------------------------------------------------- energy
@pytest.mark.parametrize("seed", range(2))
def test_passive_dynamics_conserve_energy(rabbit, draw_state):
    robot, s = rabbit
    q0, v0 = draw_state()
    sol = solve_ivp(
        lambda t, x: np.r_[x[5:], robot.forward_dynamics(x[:5], x[5:], np.zeros(4))],
        (0.0, 0.2), np.r_[q0, v0], method="DOP853", rtol=1e-12, atol=1e-12,
    )
    assert sol.status == 0, sol.message
    E = np.array([sum(robot.energy(x[:5], x[5:])) for x in sol.y.T])
    scale = max(abs(E[0]), max(robot.energy(x[:5], x[5:])[0] for x in sol.y.T))
    drift = float(np.abs(E - E[0]).max() / scale)
    assert drift <= 1e-9, f"relative energy drift {drift:.3g} over 0.2 s"
    # the closed-form energy (with the rotors) is conserved along the same trajectory
    E_cf = np.array([cf_kinetic(s, x[:5], x[5:]) + cf_potential(s, x[:5]) for x in sol.y.T])
    assert np.abs(E_cf - E_cf[0]).max() <= 1e-9 * scale
    assert np.ptp(sol.y[5:], axis=1).max() > 0.1  # the motion is not trivial
