"""The generic parts of the model layer on a 3-D free-flyer robot: Bolt from example-robot-data.

:func:`biped_oc.model.contact_impulse` and :func:`biped_oc.model.contact_impulse_derivatives`
take any Pinocchio model. Here they run on Bolt (a point-foot biped, free-flyer base:
nq = 13, nv = 12) with its feet ``FL_FOOT`` / ``FR_FOOT``, against an explicit KKT solve,
finite differences on the configuration manifold (``pin.integrate``) and momentum
balance. The passive free-flight dynamics (``pin.aba``) are checked for energy
conservation, with the configuration integrated on local tangent charts.

Measured on this machine (pin 4.1.0, 6 seeds, each contact set): impact vs KKT
<= 7e-14 absolute, finite differences <= 5.2e-10 relative (bound 1e-6), momentum
balance ~1e-16, energy drift over 0.5 s <= 5e-14 relative in 18-28 steps (bound:
see :func:`test_passive_free_flight_conserves_energy`).
"""

from __future__ import annotations

from pathlib import Path

import numpy as np
import pinocchio as pin
import pytest
from scipy.integrate import solve_ivp

from biped_oc import ModelError
from biped_oc.model import contact_impulse, contact_impulse_derivatives
from biped_oc.numdiff import jacobian
from biped_oc.robots import available_robots, example_robot_data_dir, example_robot_urdf

try:
    BOLT_URDF, PACKAGE_DIRS = example_robot_urdf("bolt")
except ModelError as exc:  # example-robot-data missing or without Bolt
    pytest.skip(f"Bolt from example-robot-data is not available: {exc}", allow_module_level=True)

FEET = ("FL_FOOT", "FR_FOOT")
CONTACTS = [("FL_FOOT",), ("FR_FOOT",), FEET]
SEEDS = range(3)
FD_TOL = 1e-6


@pytest.fixture(scope="module")
def bolt():
    """Bolt's Pinocchio model on a free-flyer root joint (nq = 13, nv = 12)."""
    model = pin.buildModelFromUrdf(str(BOLT_URDF), pin.JointModelFreeFlyer())
    for f in FEET:
        assert model.existFrame(f), f"Bolt has no frame {f}"
    return model


def random_bolt_state(model, rng):
    """A random configuration (13,) (base 0.4 m up, random unit quaternion, joints +-0.5 rad) and velocity (12,)."""
    q = pin.neutral(model)
    q[:3] = np.array([0.0, 0.0, 0.4]) + rng.uniform(-0.2, 0.2, 3)
    quat = rng.normal(size=4)
    q[3:7] = quat / np.linalg.norm(quat)
    q[7:] = rng.uniform(-0.5, 0.5, model.nq - 7)
    v = rng.uniform(-1.0, 1.0, model.nv)
    return q, v


def foot_jacobian(model, data, q, frame_ids):
    pin.computeJointJacobians(model, data, q)
    pin.updateFramePlacements(model, data)
    return np.vstack([pin.getFrameJacobian(model, data, f, pin.LOCAL_WORLD_ALIGNED)[:3] for f in frame_ids])


def kkt_impulse(model, q, v, frame_ids):
    """Independent solve of M (v+ - v-) = J^T Lambda, J v+ = 0 (world-aligned contact axes)."""
    data = model.createData()
    M = pin.crba(model, data, q)
    M = np.triu(M) + np.triu(M, 1).T
    J = foot_jacobian(model, data, q, frame_ids)
    k = J.shape[0]
    K = np.block([[M, -J.T], [J, np.zeros((k, k))]])
    sol = np.linalg.solve(K, np.r_[M @ v, np.zeros(k)])
    return sol[: model.nv], sol[model.nv :]


def rel_err(analytic, numeric) -> float:
    return float(np.linalg.norm(analytic - numeric) / max(1.0, np.linalg.norm(numeric)))


def ids(model, names):
    return [model.getFrameId(n) for n in names]


# --------------------------------------------------------------------------- locating the data
def test_example_robot_data_layout():
    root = example_robot_data_dir()
    assert root.is_dir() and root.parts[-3:] == ("share", "example-robot-data", "robots")
    assert "bolt" in available_robots()
    assert BOLT_URDF == root / "bolt_description" / "robots" / "bolt.urdf"
    assert root.parent.parent in PACKAGE_DIRS


def test_meshes_resolve_with_the_package_dirs():
    model, _, visual = pin.buildModelsFromUrdf(str(BOLT_URDF), [str(p) for p in PACKAGE_DIRS], pin.JointModelFreeFlyer())
    assert visual.ngeoms > 0
    for g in visual.geometryObjects:
        if g.meshPath:
            assert Path(g.meshPath).is_file(), g.meshPath


def test_unknown_robot_or_file_is_a_model_error():
    with pytest.raises(ModelError, match=r"no robot 'no_such_robot'; available: .*bolt"):
        example_robot_urdf("no_such_robot")
    with pytest.raises(ModelError, match=r"robot 'bolt' has no URDF named 'bolt_v2.urdf'; its URDF files: .*bolt.urdf"):
        example_robot_urdf("bolt", "bolt_v2.urdf")


def test_other_layouts_are_found():
    """Robots keep their URDF in robots/ or urdf/, in <name>_description or <name>_data."""
    assert example_robot_urdf("double_pendulum")[0].parent.name == "urdf"
    assert example_robot_urdf("talos", "talos_reduced.urdf")[0].parent.parent.name == "talos_data"


# --------------------------------------------------------------------------- impact on Bolt
@pytest.mark.parametrize("contact", CONTACTS, ids=["+".join(c) for c in CONTACTS])
@pytest.mark.parametrize("seed", SEEDS)
def test_contact_impulse_on_bolt(bolt, contact, seed):
    rng = np.random.default_rng(seed)
    q, v = random_bolt_state(bolt, rng)
    data = bolt.createData()
    frame_ids = ids(bolt, contact)
    v_plus, lam = contact_impulse(bolt, data, q, v, frame_ids)
    assert v_plus.shape == (bolt.nv,) and lam.shape == (3 * len(contact),)

    # the contact points stop
    J = foot_jacobian(bolt, bolt.createData(), q, frame_ids)
    np.testing.assert_allclose(J @ v_plus, 0.0, rtol=0, atol=1e-13)

    # the same answer as an explicit KKT solve
    v_ref, lam_ref = kkt_impulse(bolt, q, v, frame_ids)
    np.testing.assert_allclose(v_plus, v_ref, rtol=0, atol=1e-12 * max(1.0, np.abs(v_ref).max()))
    np.testing.assert_allclose(lam, lam_ref, rtol=0, atol=1e-12 * max(1.0, np.abs(lam_ref).max()))

    # momentum balance: m dv_com = sum Lambda; angular momentum about the contact point is
    # conserved (one contact: the impulse has no moment about it)
    d = bolt.createData()
    h_minus = pin.computeCentroidalMomentum(bolt, d, q, v)
    lin_minus, ang_minus, com = h_minus.linear.copy(), h_minus.angular.copy(), d.com[0].copy()
    h_plus = pin.computeCentroidalMomentum(bolt, d, q, v_plus)
    lin_plus, ang_plus = h_plus.linear.copy(), h_plus.angular.copy()
    np.testing.assert_allclose(lin_plus - lin_minus, lam.reshape(-1, 3).sum(axis=0), rtol=0, atol=1e-13)
    pin.updateFramePlacements(bolt, d)
    feet = [d.oMf[f].translation.copy() for f in frame_ids]
    moment = sum(np.cross(p - com, f) for p, f in zip(feet, lam.reshape(-1, 3)))
    np.testing.assert_allclose(ang_plus - ang_minus, moment, rtol=0, atol=1e-13)
    if len(contact) == 1:
        p = feet[0]
        L_minus = ang_minus + np.cross(com - p, lin_minus)
        L_plus = ang_plus + np.cross(com - p, lin_plus)
        np.testing.assert_allclose(L_plus, L_minus, rtol=0, atol=1e-13)

    # a plastic impact dissipates
    assert pin.computeKineticEnergy(bolt, d, q, v_plus) <= pin.computeKineticEnergy(bolt, d, q, v) + 1e-14


@pytest.mark.parametrize("contact", CONTACTS, ids=["+".join(c) for c in CONTACTS])
@pytest.mark.parametrize("seed", SEEDS)
def test_contact_impulse_derivatives_on_bolt(bolt, contact, seed):
    """Derivatives in the tangent space: q = integrate(q0, dq), v held fixed (Pinocchio's convention)."""
    rng = np.random.default_rng(seed)
    q, v = random_bolt_state(bolt, rng)
    frame_ids = ids(bolt, contact)
    dq, dv = contact_impulse_derivatives(bolt, bolt.createData(), q, v, frame_ids)
    assert dq.shape == dv.shape == (bolt.nv, bolt.nv)
    scratch = bolt.createData()

    def v_plus_of_dq(dx):
        return contact_impulse(bolt, scratch, pin.integrate(bolt, q, dx), v, frame_ids)[0]

    def v_plus_of_v(x):
        return contact_impulse(bolt, scratch, q, x, frame_ids)[0]

    num_q = jacobian(v_plus_of_dq, np.zeros(bolt.nv))
    num_v = jacobian(v_plus_of_v, v)
    assert rel_err(dq, num_q) <= FD_TOL, f"dv+/dq: {rel_err(dq, num_q):.3g}"
    assert rel_err(dv, num_v) <= FD_TOL, f"dv+/dv: {rel_err(dv, num_v):.3g}"
    # v+ is linear in v-: dv+/dv is the projector I - M^-1 J^T (J M^-1 J^T)^-1 J
    data = bolt.createData()
    M = pin.crba(bolt, data, q)
    M = np.triu(M) + np.triu(M, 1).T
    J = foot_jacobian(bolt, data, q, frame_ids)
    MiJt = np.linalg.solve(M, J.T)
    P = np.eye(bolt.nv) - MiJt @ np.linalg.solve(J @ MiJt, J)
    np.testing.assert_allclose(dv, P, rtol=0, atol=1e-9)
    # the finite-difference reference sees the manifold: a plain q + dq step would not be a configuration
    q_moved = pin.integrate(bolt, q, 1e-3 * np.ones(bolt.nv))
    assert np.linalg.norm(q_moved[3:7]) == pytest.approx(1.0, abs=1e-14)


# --------------------------------------------------------------------------- passive free flight
def _flight(model, q0, v0, t_end, segments, tol):
    """Integrate the passive free flight with DOP853 on local tangent charts.

    On a segment the configuration is ``q = integrate(q_ref, dq)``; the state is
    ``(dq, v)`` with ``d(dq)/dt = dIntegrate_ddq(q_ref, dq)^-1 v`` and ``dv/dt = aba(q, v, 0)``.
    A new chart starts at each segment (keeps the base rotation of the chart small).

    Returns:
        ``(qs, vs, n_steps)``: configurations and velocities at every accepted step.
    """
    data = model.createData()
    nv = model.nv
    q, v = q0.copy(), v0.copy()
    qs, vs, n_steps = [q.copy()], [v.copy()], 0
    for _ in range(segments):
        q_ref = q.copy()

        def rhs(t, y, q_ref=q_ref):
            dq, vel = y[:nv], y[nv:]
            qq = pin.integrate(model, q_ref, dq)
            Jint = pin.dIntegrate(model, q_ref, dq, pin.ARG1)
            return np.r_[np.linalg.solve(Jint, vel), pin.aba(model, data, qq, vel, np.zeros(nv))]

        sol = solve_ivp(rhs, (0.0, t_end / segments), np.r_[np.zeros(nv), v], method="DOP853", rtol=tol, atol=tol)
        assert sol.status == 0, sol.message
        n_steps += sol.t.size - 1
        for y in sol.y.T[1:]:
            qs.append(pin.integrate(model, q_ref, y[:nv]))
            vs.append(y[nv:].copy())
        q, v = qs[-1], vs[-1]
    return qs, vs, n_steps


@pytest.mark.parametrize("seed", SEEDS)
def test_passive_free_flight_conserves_energy(bolt, seed):
    """Energy, the COM parabola and the angular momentum about the COM along a 0.5 s free flight.

    Bound on the relative energy drift: DOP853 keeps the local error of each step below
    ~tol relative to the state; energy is a smooth function of the state, so after
    ``n`` steps the drift is at most about ``n * tol`` relative to the energy scale
    (kinetic + |potential|) if the local errors added up with no cancellation. The test
    uses ``10 * n * tol`` (n ~ 20 steps: ~2e-10); measured drift <= 5e-14.
    """
    tol, t_end = 1e-12, 0.5
    rng = np.random.default_rng(seed)
    q0, v0 = random_bolt_state(bolt, rng)
    v0 *= 2.0
    qs, vs, n_steps = _flight(bolt, q0, v0, t_end, segments=5, tol=tol)
    data = bolt.createData()
    T = np.array([pin.computeKineticEnergy(bolt, data, q, v) for q, v in zip(qs, vs)])
    V = np.array([pin.computePotentialEnergy(bolt, data, q) for q in qs])
    E = T + V
    scale = np.max(T + np.abs(V))
    drift = np.abs(E - E[0]).max() / scale
    assert drift <= 10 * n_steps * tol, f"relative energy drift {drift:.3g} over {n_steps} steps"
    # the flight is not trivial: the joints move and the base turns
    assert np.ptp(np.array(qs)[:, 7:], axis=0).max() > 0.1
    assert np.linalg.norm(pin.difference(bolt, qs[0], qs[-1])[3:6]) > 0.1

    # whole-body checks at the final state: the COM follows the gravity parabola and the
    # angular momentum about the COM is constant
    h0 = pin.computeCentroidalMomentum(bolt, data, qs[0], vs[0])
    c0, vc0, L0 = data.com[0].copy(), h0.linear.copy() / data.mass[0], h0.angular.copy()
    h1 = pin.computeCentroidalMomentum(bolt, data, qs[-1], vs[-1])
    c1, L1 = data.com[0].copy(), h1.angular.copy()
    g = bolt.gravity.linear
    np.testing.assert_allclose(c1, c0 + vc0 * t_end + 0.5 * g * t_end**2, rtol=0, atol=1e-10)
    np.testing.assert_allclose(L1, L0, rtol=0, atol=1e-10 * max(1.0, np.linalg.norm(L0)))
