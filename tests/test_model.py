"""Tests of :mod:`biped_oc.model`: dynamics, kinematics, impact map, derivatives, input checks.

References used here, all independent of the code under test:

* a closed-form Lagrangian of the five point masses of Table I (written below without
  Pinocchio): positions, COM Jacobians, ``M = sum m_i J_i^T J_i`` and
  ``h = sum m_i J_i^T (Jdot_i v - g)``;
* central finite differences (:func:`biped_oc.numdiff.jacobian`) for every analytic
  derivative;
* momentum balance and an explicit KKT solve for the impact, plus Pinocchio's
  constraint-model ``impulseDynamics``;
* energy conservation of the passive dynamics integrated with DOP853.

Measured on this machine (pin 4.1.0, numpy 2.4, 8 seeds x 4 environments):
finite-difference relative errors <= 1.2e-8 (bound 1e-6; the largest is dqdd/dv);
closed form vs Pinocchio <= 4e-14 (M, h), 2e-16 m (points); energy drift over 1 s
<= 1e-12 relative (bound 1e-8); impact vs KKT <= 1.5e-13 relative; vs the
constraint-model API with proximal mu = 1e-12 ~ 1e-11 relative (bound 1e-9).
"""

from __future__ import annotations

import os
import pickle
import subprocess
import sys
import xml.etree.ElementTree as ET
import zipfile
from pathlib import Path

import numpy as np
import pinocchio as pin
import pytest
from scipy.integrate import solve_ivp

from biped_oc import B, Biped, ImpactResult, ModelError, R, StateError
from biped_oc import model as bm
from biped_oc.numdiff import jacobian

from conftest import contact_state, random_state

# --------------------------------------------------------------------------- closed-form reference
# Table I of the paper (also written in the URDF comment): point masses at link centres.
M_SHIN, M_THIGH, M_TORSO = 3.0, 6.0, 10.0  # [kg]
L_SHIN = L_THIGH = L_TORSO = 0.4  # [m]
G = 9.81  # [m/s^2]
M_TOTAL = 2 * M_SHIN + 2 * M_THIGH + M_TORSO

# A point is a sum of terms c * e(phi_k), e(phi) = (sin phi, cos phi) the "pointing-up"
# direction of link k, phi_k = q0 + ... + qk its absolute angle. Stance links go up from
# the foot, swing links down from the hip.
_HIP = [(L_SHIN, 0), (L_THIGH, 1)]
POINT_TERMS = {
    "stance_foot": [],
    "stance_knee": [(L_SHIN, 0)],
    "hip": _HIP,
    "torso_top": _HIP + [(L_TORSO, 2)],
    "swing_knee": _HIP + [(-L_THIGH, 3)],
    "swing_foot": _HIP + [(-L_THIGH, 3), (-L_SHIN, 4)],
}
MASS_TERMS = [
    (M_SHIN, [(L_SHIN / 2, 0)]),
    (M_THIGH, [(L_SHIN, 0), (L_THIGH / 2, 1)]),
    (M_TORSO, _HIP + [(L_TORSO / 2, 2)]),
    (M_THIGH, _HIP + [(-L_THIGH / 2, 3)]),
    (M_SHIN, _HIP + [(-L_THIGH, 3), (-L_SHIN / 2, 4)]),
]
#: Physical point -> its name after the legs are relabelled.
SWAP = {
    "stance_foot": "swing_foot",
    "stance_knee": "swing_knee",
    "hip": "hip",
    "torso_top": "torso_top",
    "swing_knee": "stance_knee",
    "swing_foot": "stance_foot",
    "com": "com",
}


def cf_pos(terms, q):
    """Position (x, z) [m] of a point given by its terms."""
    phi = np.cumsum(q)
    return sum((c * np.array([np.sin(phi[k]), np.cos(phi[k])]) for c, k in terms), np.zeros(2))


def cf_jac(terms, q):
    """Jacobian (2, 5) of the point: d e(phi_k)/d q_j = (cos, -sin) phi_k for j <= k."""
    phi = np.cumsum(q)
    J = np.zeros((2, 5))
    for c, k in terms:
        J[:, : k + 1] += c * np.array([[np.cos(phi[k])], [-np.sin(phi[k])]])
    return J


def cf_jdot_v(terms, q, v):
    """Jdot v (2,): the acceleration of the point at zero joint acceleration."""
    phi, w = np.cumsum(q), np.cumsum(v)
    return sum((-c * w[k] ** 2 * np.array([np.sin(phi[k]), np.cos(phi[k])]) for c, k in terms), np.zeros(2))


def cf_points(q):
    pts = {name: cf_pos(t, q) for name, t in POINT_TERMS.items()}
    pts["com"] = sum(m * cf_pos(t, q) for m, t in MASS_TERMS) / M_TOTAL
    return pts


def cf_gravity(force):
    """Uniform field (x, z) [m/s^2]: gravity plus the COM push spread over the masses."""
    return np.array([force / M_TOTAL, -G])


def cf_mass_matrix(q):
    return sum(m * cf_jac(t, q).T @ cf_jac(t, q) for m, t in MASS_TERMS)


def cf_bias(q, v, force=0.0):
    """h(q, v) from Lagrange's equations for point masses: sum m J^T (Jdot v - g)."""
    g = cf_gravity(force)
    return sum(m * cf_jac(t, q).T @ (cf_jdot_v(t, q, v) - g) for m, t in MASS_TERMS)


def cf_energy(q, v, force=0.0):
    g = cf_gravity(force)
    T = 0.5 * v @ cf_mass_matrix(q) @ v
    V = -sum(m * g @ cf_pos(t, q) for m, t in MASS_TERMS)
    return T, V


def cf_angular_momentum(q, v, point):
    """y component of sum m (r - p) x rdot [kg m^2/s]."""
    L = 0.0
    for m, t in MASS_TERMS:
        r, rd = cf_pos(t, q) - point, cf_jac(t, q) @ v
        L += m * (r[1] * rd[0] - r[0] * rd[1])
    return L


# --------------------------------------------------------------------------- helpers
SEEDS = range(4)
ENVS = [(0.0, 0.0), (0.1, 0.0), (0.0, 20.0), (-0.15, -12.5)]
FD_TOL = 1e-6


def rel_err(analytic, numeric) -> float:
    """|A - N| / max(1, |N|) (Frobenius)."""
    return float(np.linalg.norm(np.asarray(analytic) - numeric) / max(1.0, np.linalg.norm(numeric)))


def assert_fd(analytic, numeric, what, tol=FD_TOL):
    err = rel_err(analytic, numeric)
    assert err <= tol, f"{what}: relative error {err:.3g} > {tol:g}"


@pytest.fixture(scope="module", params=ENVS, ids=lambda e: f"slope{e[0]:g}-force{e[1]:g}")
def env_robot(request):
    slope, force = request.param
    return Biped.default(slope=slope, force=force)


def free_kkt(robot, q, v):
    """Independent impact solve on the free model: [M -J^T; J 0] [v+; Lambda] = [M v-; 0]."""
    fm = robot.free_model
    fd = fm.createData()
    qf, vf = np.r_[0.0, 0.0, q], np.r_[0.0, 0.0, v]
    M = pin.crba(fm, fd, qf)
    M = np.triu(M) + np.triu(M, 1).T
    pin.computeJointJacobians(fm, fd, qf)
    pin.updateFramePlacements(fm, fd)
    J = pin.getFrameJacobian(fm, fd, fm.getFrameId("swing_foot"), pin.LOCAL_WORLD_ALIGNED)[[0, 2]]
    K = np.block([[M, -J.T], [J, np.zeros((2, 2))]])
    sol = np.linalg.solve(K, np.r_[M @ vf, 0.0, 0.0])
    return sol[:7], sol[7:], J


def free_velocity_after(robot, res: ImpactResult):
    """Free-model velocity (7,) after the impact, rebuilt from the result (base (x, z), then q-rates)."""
    base = res.trailing_velocity[0] * robot.tangent + res.trailing_velocity[1] * robot.normal
    return np.r_[base, R @ res.v]


# --------------------------------------------------------------------------- parameters and description
def test_robot_matches_table_one(robot):
    np.testing.assert_allclose(robot.masses, [M_SHIN, M_THIGH, M_TORSO, M_THIGH, M_SHIN])
    assert robot.total_mass == pytest.approx(M_TOTAL)
    assert (robot.l_shin, robot.l_thigh, robot.l_torso) == pytest.approx((L_SHIN, L_THIGH, L_TORSO))
    np.testing.assert_array_equal(B, np.vstack([np.zeros((1, 4)), np.eye(4)]))


def test_urdf_validates_with_yourdfpy():
    yourdfpy = pytest.importorskip("yourdfpy")
    urdf = yourdfpy.URDF.load(str(bm.default_urdf()))
    assert urdf.validate()
    movable = [j.name for j in urdf.robot.joints if j.type != "fixed"]
    assert movable == ["q0_stance_ankle", "q1_stance_knee", "q2_stance_hip", "q3_swing_hip", "q4_swing_knee"]


def test_default_urdf_found_from_another_directory(tmp_path):
    """The installed package finds its URDF wherever Python is started (no reliance on the cwd)."""
    code = "from biped_oc import Biped; print(Biped.default().urdf)"
    out = subprocess.run([sys.executable, "-c", code], cwd=tmp_path, capture_output=True, text=True, timeout=60)
    assert out.returncode == 0, out.stderr
    urdf = Path(out.stdout.strip())
    assert urdf.is_file() and urdf.name == "five_link_biped.urdf"


def test_wheel_ships_the_urdf_as_package_data(tmp_path):
    """Build the wheel, import from it alone (cwd elsewhere) and find the URDF inside it."""
    pytest.importorskip("hatchling")
    root = Path(__file__).resolve().parents[1]
    if not (root / "pyproject.toml").is_file():
        pytest.skip("not run from a source tree")
    dist = tmp_path / "dist"
    build = subprocess.run(
        [sys.executable, "-m", "hatchling", "build", "-t", "wheel", "-d", str(dist)],
        cwd=root, capture_output=True, text=True, timeout=120,
    )
    assert build.returncode == 0, build.stderr
    (wheel,) = dist.glob("*.whl")
    site = tmp_path / "site"
    with zipfile.ZipFile(wheel) as z:
        assert "biped_oc/urdf/five_link_biped.urdf" in z.namelist()
        z.extractall(site)
    code = "import biped_oc; from biped_oc import Biped; print(biped_oc.__file__); print(Biped.default().urdf)"
    run = subprocess.run(
        [sys.executable, "-c", code], cwd=tmp_path, capture_output=True, text=True, timeout=60,
        env={**os.environ, "PYTHONPATH": str(site)},
    )
    assert run.returncode == 0, run.stderr
    module, urdf = (Path(line) for line in run.stdout.splitlines()[:2])
    assert site in module.parents, f"imported {module}, not the wheel"
    assert urdf == site / "biped_oc" / "urdf" / "five_link_biped.urdf"


def test_pickle_round_trip():
    robot = Biped.default(slope=0.05, force=-7.0, mu=0.4)
    clone = pickle.loads(pickle.dumps(robot))
    assert (clone.slope, clone.force, clone.mu, clone.urdf) == (robot.slope, robot.force, robot.mu, robot.urdf)
    q, v = random_state(np.random.default_rng(3))
    np.testing.assert_array_equal(clone.mass_matrix(q), robot.mass_matrix(q))
    np.testing.assert_array_equal(clone.bias(q, v), robot.bias(q, v))
    assert clone._ws is not robot._ws


def test_a_worker_parses_a_urdf_once_per_thread_and_again_when_the_file_changes(tmp_path):
    """Workers receive the robot with every task: unpickling takes a cached robot (its scratch
    buffers are its thread's) unless the environment, the thread or the URDF file differ."""
    import os
    import shutil
    import threading

    path = tmp_path / "biped.urdf"
    shutil.copy(Biped.default().urdf, path)
    robot = Biped(path)
    blob = pickle.dumps(robot)
    a, b = pickle.loads(blob), pickle.loads(blob)
    assert a is b and a is not robot and a.digest() == robot.digest()
    assert pickle.loads(pickle.dumps(robot.with_environment(force=3.0))) is not a
    other = []
    t = threading.Thread(target=lambda: other.append(pickle.loads(blob)))
    t.start()
    t.join()
    assert other[0] is not a
    text = path.read_text()
    heavier = text.replace('<mass value="10.0"', '<mass value="11.0"', 1)  # the torso, 10 -> 11 kg
    assert heavier != text
    path.write_text(heavier)
    st = os.stat(path)
    os.utime(path, ns=(st.st_atime_ns, st.st_mtime_ns + 10**9))  # a new stamp even within the clock's tick
    c = pickle.loads(blob)
    assert c is not a and c.total_mass == pytest.approx(a.total_mass + 1.0)  # parsed again, not an old model


def _mass_matrix_in_worker(robot, q):
    return robot.mass_matrix(q), robot.force


def test_biped_goes_through_a_process_pool():
    import multiprocessing as mp
    from concurrent.futures import ProcessPoolExecutor

    robot = Biped.default(force=3.0)
    q = np.array([0.1, -0.2, 0.3, 0.1, 0.2])
    with ProcessPoolExecutor(1, mp_context=mp.get_context("spawn")) as pool:
        M, force = pool.submit(_mass_matrix_in_worker, robot, q).result(timeout=60)
    np.testing.assert_array_equal(M, robot.mass_matrix(q))
    assert force == 3.0


def test_with_environment_keeps_the_description(robot):
    other = robot.with_environment(slope=0.2, force=5.0)
    assert (other.slope, other.force, other.mu) == (0.2, 5.0, robot.mu)
    q = np.array([0.1, -0.2, 0.3, 0.1, 0.2])
    np.testing.assert_allclose(other.mass_matrix(q), robot.mass_matrix(q), rtol=0, atol=1e-15)
    assert robot.slope == 0.0 and robot.force == 0.0


# --------------------------------------------------------------------------- dynamics vs closed form
@pytest.mark.parametrize("seed", SEEDS)
def test_mass_matrix_symmetric_positive_definite(robot, draw_state):
    q, _ = draw_state()
    M = robot.mass_matrix(q)
    np.testing.assert_array_equal(M, M.T)
    assert np.linalg.eigvalsh(M).min() > 1e-6
    np.linalg.cholesky(M)


@pytest.mark.parametrize("seed", SEEDS)
def test_mass_matrix_and_bias_match_closed_form_lagrangian(env_robot, draw_state):
    q, v = draw_state()
    np.testing.assert_allclose(env_robot.mass_matrix(q), cf_mass_matrix(q), rtol=0, atol=1e-12)
    np.testing.assert_allclose(env_robot.bias(q, v), cf_bias(q, v, env_robot.force), rtol=0, atol=1e-11)
    u = np.random.default_rng(7).normal(0.0, 10.0, 4)
    qdd_ref = np.linalg.solve(cf_mass_matrix(q), B @ u - cf_bias(q, v, env_robot.force))
    np.testing.assert_allclose(env_robot.forward_dynamics(q, v, u), qdd_ref, rtol=0, atol=1e-10)
    np.testing.assert_array_equal(env_robot.aba(q, v, u), env_robot.forward_dynamics(q, v, u))  # the unchecked path
    a = np.random.default_rng(8).normal(0.0, 3.0, 5)
    tau_ref = cf_mass_matrix(q) @ a + cf_bias(q, v, env_robot.force)
    np.testing.assert_allclose(env_robot.inverse_dynamics(q, v, a), tau_ref, rtol=0, atol=1e-10)


@pytest.mark.parametrize("seed", SEEDS)
def test_closed_form_bias_is_lagrange_equation(draw_state):
    """Check the reference itself: h = Mdot v - 1/2 d(v^T M v)/dq + dV/dq, by finite differences of M and V."""
    q, v = draw_state()
    force = 11.0
    Mdot_v = jacobian(lambda x: cf_mass_matrix(x) @ v, q) @ v
    dT_dq = jacobian(lambda x: 0.5 * v @ cf_mass_matrix(x) @ v, q)
    dV_dq = jacobian(lambda x: cf_energy(x, v, force)[1], q)
    np.testing.assert_allclose(cf_bias(q, v, force), Mdot_v - dT_dq + dV_dq, rtol=0, atol=1e-8)


@pytest.mark.parametrize("seed", SEEDS)
def test_points_match_closed_form_kinematics(robot, draw_state):
    q, _ = draw_state()
    pts, ref = robot.points(q), cf_points(q)
    assert list(pts) == list(bm.POINT_NAMES)
    for name in bm.POINT_NAMES:
        np.testing.assert_allclose(pts[name], ref[name], rtol=0, atol=1e-14, err_msg=name)
    np.testing.assert_allclose(robot.com(q), ref["com"], rtol=0, atol=1e-14)
    np.testing.assert_allclose(robot.swing_foot(q)[0], ref["swing_foot"], rtol=0, atol=1e-14)


@pytest.mark.parametrize("seed", SEEDS)
def test_com_velocity_acceleration_and_ground_reaction(env_robot, draw_state):
    q, v = draw_state()
    a = np.random.default_rng(9).normal(0.0, 3.0, 5)
    Jc = sum(m * cf_jac(t, q) for m, t in MASS_TERMS) / M_TOTAL
    Jdv = sum(m * cf_jdot_v(t, q, v) for m, t in MASS_TERMS) / M_TOTAL
    c, vc, ac = env_robot.com(q, v, a)
    np.testing.assert_allclose(vc, Jc @ v, rtol=0, atol=1e-13)
    np.testing.assert_allclose(ac, Jc @ a + Jdv, rtol=0, atol=1e-12)
    F = M_TOTAL * (Jc @ a + Jdv - cf_gravity(env_robot.force))
    t, n = env_robot.tangent, env_robot.normal
    np.testing.assert_allclose(env_robot.ground_reaction(q, v, a), [t @ F, n @ F], rtol=0, atol=1e-10)


@pytest.mark.parametrize("seed", SEEDS)
def test_energy_and_angular_momentum_match_closed_form(env_robot, draw_state):
    q, v = draw_state()
    T, V = env_robot.energy(q, v)
    T_ref, V_ref = cf_energy(q, v, env_robot.force)
    assert T == pytest.approx(T_ref, abs=1e-12) and V == pytest.approx(V_ref, abs=1e-12)
    p = np.array([0.3, -0.1])
    assert env_robot.angular_momentum_about(q, v, p) == pytest.approx(cf_angular_momentum(q, v, p), abs=1e-12)


# --------------------------------------------------------------------------- derivatives vs finite differences
@pytest.mark.parametrize("seed", SEEDS)
def test_forward_dynamics_derivatives(env_robot, draw_state, rng):
    q, v = draw_state()
    u = rng.normal(0.0, 10.0, 4)
    dq, dv, du = env_robot.forward_dynamics_derivatives(q, v, u)
    assert (dq.shape, dv.shape, du.shape) == ((5, 5), (5, 5), (5, 4))
    assert_fd(dq, jacobian(lambda x: env_robot.forward_dynamics(x, v, u), q), "dqdd/dq")
    assert_fd(dv, jacobian(lambda x: env_robot.forward_dynamics(q, x, u), v), "dqdd/dv")
    assert_fd(du, jacobian(lambda x: env_robot.forward_dynamics(q, v, x), u), "dqdd/du")


@pytest.mark.parametrize("seed", SEEDS)
def test_inverse_dynamics_derivatives(env_robot, draw_state, rng):
    q, v = draw_state()
    a = rng.normal(0.0, 3.0, 5)
    dq, dv, M = env_robot.inverse_dynamics_derivatives(q, v, a)
    assert_fd(dq, jacobian(lambda x: env_robot.inverse_dynamics(x, v, a), q), "dtau/dq")
    assert_fd(dv, jacobian(lambda x: env_robot.inverse_dynamics(q, x, a), v), "dtau/dv")
    assert_fd(M, jacobian(lambda x: env_robot.inverse_dynamics(q, v, x), a), "dtau/da")
    np.testing.assert_array_equal(M, M.T)


@pytest.mark.parametrize("seed", SEEDS)
def test_bias_derivatives(env_robot, draw_state):
    q, v = draw_state()
    dq, dv = env_robot.bias_derivatives(q, v)
    assert_fd(dq, jacobian(lambda x: env_robot.bias(x, v), q), "dh/dq")
    assert_fd(dv, jacobian(lambda x: env_robot.bias(q, x), v), "dh/dv")
    # and against the closed form (independent of Pinocchio)
    assert_fd(dq, jacobian(lambda x: cf_bias(x, v, env_robot.force), q), "dh/dq vs closed form")


@pytest.mark.parametrize("seed", SEEDS)
def test_swing_foot_jacobian_and_height_gradient(env_robot, draw_state):
    q, v = draw_state()
    p, J = env_robot.swing_foot(q)
    assert J.shape == (2, 5)
    assert_fd(J, jacobian(lambda x: env_robot.swing_foot(x)[0], q), "swing foot Jacobian")
    np.testing.assert_allclose(J, cf_jac(POINT_TERMS["swing_foot"], q), rtol=0, atol=1e-14)
    grad = env_robot.swing_foot_height_gradient(q)
    assert grad.shape == (5,)
    assert_fd(grad, jacobian(env_robot.swing_foot_height, q), "d psi/dq")
    assert env_robot.swing_foot_height(q) == pytest.approx(env_robot.normal @ cf_points(q)["swing_foot"], abs=1e-14)
    ground = env_robot.swing_foot_ground(q, v)
    t, n = env_robot.tangent, env_robot.normal
    np.testing.assert_allclose(ground, [t @ p, n @ p, t @ J @ v, n @ J @ v], rtol=0, atol=1e-14)


@pytest.mark.parametrize("seed", SEEDS)
def test_impact_jacobian(env_robot, draw_state):
    q, v = draw_state()
    D = env_robot.impact_jacobian(q, v)
    assert D.shape == (10, 10)

    def reset(x):
        res = env_robot.impact(x[:5], x[5:])
        return np.r_[res.q, res.v]

    N = jacobian(reset, np.r_[q, v])
    blocks = {"dq+/dq": (0, 0), "dq+/dv": (0, 5), "dv+/dq": (5, 0), "dv+/dv": (5, 5)}
    for what, (i, j) in blocks.items():
        assert_fd(D[i : i + 5, j : j + 5], N[i : i + 5, j : j + 5], what)
    np.testing.assert_array_equal(D[:5, :5], R)
    np.testing.assert_array_equal(D[:5, 5:], 0.0)


# --------------------------------------------------------------------------- energy conservation
def _passive_energy_drift(robot, q0, v0, t_end=1.0, tol=1e-12):
    sol = solve_ivp(
        lambda t, x: np.r_[x[5:], robot.forward_dynamics(x[:5], x[5:], np.zeros(4))],
        (0.0, t_end), np.r_[q0, v0], method="DOP853", rtol=tol, atol=tol,
    )
    assert sol.status == 0, sol.message
    E = np.array([sum(robot.energy(x[:5], x[5:])) for x in sol.y.T])
    scale = max(abs(E[0]), max(robot.energy(x[:5], x[5:])[0] for x in sol.y.T))
    return float(np.abs(E - E[0]).max() / scale), sol


@pytest.mark.parametrize("seed", range(3))
def test_passive_dynamics_conserve_energy(env_robot, draw_state):
    q, v = draw_state()
    drift, sol = _passive_energy_drift(env_robot, q, v)
    assert drift <= 1e-8, f"relative energy drift {drift:.3g} over 1 s"
    # the motion is not trivial: the robot falls and the angles change a lot
    assert np.ptp(sol.y[0]) > 0.1


def test_push_field_does_work():
    """With F != 0 the push must be in the potential: E without it would not be conserved."""
    robot = Biped.default(force=30.0)
    q, v = random_state(np.random.default_rng(5))
    drift, sol = _passive_energy_drift(robot, q, v)
    assert drift <= 1e-8
    x0, x1 = sol.y[:, 0], sol.y[:, -1]
    no_push = [sum(cf_energy(x[:5], x[5:], 0.0)) for x in (x0, x1)]
    assert abs(no_push[1] - no_push[0]) > 1e-3


# --------------------------------------------------------------------------- impact map
@pytest.mark.parametrize("seed", SEEDS)
def test_impact_against_kkt_and_pinocchio_constraint_api(robot, draw_state):
    q, v = draw_state()
    res = robot.impact(q, v)
    vf_ref, lam_ref, _ = free_kkt(robot, q, v)
    scale = max(1.0, np.abs(vf_ref).max())
    np.testing.assert_allclose(free_velocity_after(robot, res), vf_ref, rtol=0, atol=1e-12 * scale)
    lam = res.impulse[0] * robot.tangent + res.impulse[1] * robot.normal
    np.testing.assert_allclose(lam, lam_ref, rtol=0, atol=1e-11 * max(1.0, np.abs(lam_ref).max()))

    # Pinocchio's constraint-model API: a 3-D contact (its y row is zero for this planar
    # robot), so it needs a small proximal mu; the answer moves by O(mu).
    fm = robot.free_model
    fd = fm.createData()
    frame = fm.frames[fm.getFrameId("swing_foot")]
    cm = pin.RigidConstraintModel(pin.ContactType.CONTACT_3D, fm, frame.parentJoint, frame.placement, pin.LOCAL_WORLD_ALIGNED)
    cmodels, cdatas = pin.StdVec_RigidConstraintModel(), pin.StdVec_RigidConstraintData()
    cmodels.append(cm)
    cdatas.append(cm.createData())
    pin.initConstraintDynamics(fm, fd, cmodels, cdatas)
    vf = pin.impulseDynamics(fm, fd, np.r_[0.0, 0.0, q], np.r_[0.0, 0.0, v], cmodels, cdatas, 0.0, pin.ProximalSettings(1e-15, 1e-12, 10))
    np.testing.assert_allclose(vf, vf_ref, rtol=0, atol=1e-9 * scale)
    np.testing.assert_allclose(np.asarray(cdatas[0].contact_force.linear)[[0, 2]], lam_ref, rtol=0, atol=1e-9 * scale)


@pytest.mark.parametrize("seed", SEEDS)
def test_impact_stops_the_new_stance_foot(env_robot, draw_state):
    q, v = draw_state()
    res = env_robot.impact(q, v)
    # in the free model, the old swing foot does not move after the impact
    _, _, J = free_kkt(env_robot, q, v)
    vf = free_velocity_after(env_robot, res)
    np.testing.assert_allclose(J @ vf, 0.0, rtol=0, atol=1e-12 * max(1.0, np.abs(vf).max()))
    # the new pinned model at (q+, v+) describes the same motion as the free model:
    # every physical point has the same world velocity
    base, rates = vf[:2], vf[2:]
    for name, new_name in SWAP.items():
        if name == "com":
            old_vel = base + sum(m * cf_jac(t, q) for m, t in MASS_TERMS) @ rates / M_TOTAL
            new_vel = sum(m * cf_jac(t, res.q) for m, t in MASS_TERMS) @ res.v / M_TOTAL
        else:
            old_vel = base + cf_jac(POINT_TERMS[name], q) @ rates
            new_vel = cf_jac(POINT_TERMS[new_name], res.q) @ res.v
        np.testing.assert_allclose(new_vel, old_vel, rtol=0, atol=1e-12, err_msg=name)
    # the old stance foot leaves with the reported velocity
    np.testing.assert_allclose(env_robot.swing_foot(res.q)[1] @ res.v, base, rtol=0, atol=1e-12)


@pytest.mark.parametrize("seed", SEEDS)
def test_impact_momentum_balance(env_robot, draw_state):
    q, v = draw_state()
    res = env_robot.impact(q, v)
    foot = env_robot.points(q)["swing_foot"]
    L_minus = env_robot.angular_momentum_about(q, v, foot)
    L_plus = env_robot.angular_momentum_about(res.q, res.v, np.zeros(2))
    assert L_plus == pytest.approx(L_minus, abs=1e-12 * max(1.0, abs(L_minus)))
    assert cf_angular_momentum(res.q, res.v, np.zeros(2)) == pytest.approx(L_minus, abs=1e-12 * max(1.0, abs(L_minus)))
    _, vc_minus = env_robot.com(q, v)
    _, vc_plus = env_robot.com(res.q, res.v)
    lam = res.impulse[0] * env_robot.tangent + res.impulse[1] * env_robot.normal
    np.testing.assert_allclose(env_robot.total_mass * (vc_plus - vc_minus), lam, rtol=0, atol=1e-12 * max(1.0, np.abs(lam).max()))
    # a plastic impact dissipates
    assert env_robot.energy(res.q, res.v)[0] <= env_robot.energy(q, v)[0] + 1e-12
    np.testing.assert_array_equal(res.q_minus, q)
    np.testing.assert_array_equal(res.v_minus, v)


@pytest.mark.parametrize("seed", SEEDS)
def test_relabel(robot, draw_state):
    np.testing.assert_array_equal(R @ R, np.eye(5))
    q, _ = draw_state()
    np.testing.assert_allclose(robot.relabel(robot.relabel(q)), q, rtol=0, atol=1e-15)
    # the relabelled q is the same physical pose seen from the other foot
    old, new = robot.points(q), robot.points(robot.relabel(q))
    for name, new_name in SWAP.items():
        np.testing.assert_allclose(new[new_name], old[name] - old["swing_foot"], rtol=0, atol=1e-14, err_msg=name)
    np.testing.assert_array_equal(robot.impact(q, np.zeros(5)).q, robot.relabel(q))


# --------------------------------------------------------------------------- assumption A2
A_STEP = 0.2  # half the inter-leg angle of the contact pose [rad]


def test_contact_pose_is_on_the_ground(env_robot):
    q = contact_state(A_STEP, slope=env_robot.slope)
    tangential, height = env_robot.swing_foot_ground(q, np.zeros(5))[:2]
    assert abs(height) < 1e-15
    assert tangential == pytest.approx(4 * L_SHIN * np.sin(A_STEP), abs=1e-15)


def test_forward_downward_landing_satisfies_a2(env_robot):
    q = contact_state(A_STEP, slope=env_robot.slope)
    v = np.array([1.0, 0.0, -1.0, 0.0, 0.0])  # stance leg rotates forward; torso and swing leg translate
    _, _, vt, vn = env_robot.swing_foot_ground(q, v)
    assert vn < 0 < vt  # landing downward-forward
    res = env_robot.impact(q, v)
    assert res.impulse[1] > 0, res.impulse
    assert res.trailing_velocity[1] > 0, res.trailing_velocity
    assert res.friction_ratio() < env_robot.mu
    assert res.a2_ok(env_robot.mu) and res.a2_violations(env_robot.mu) == []


def test_upward_swing_foot_violates_a2(robot):
    q = contact_state(A_STEP)
    v = np.array([-1.0, 0.0, 1.0, 0.0, 0.0])  # the same motion backwards: the swing foot rises
    assert robot.swing_foot_ground(q, v)[3] > 0
    res = robot.impact(q, v)
    assert not res.a2_ok(robot.mu)
    msgs = res.a2_violations(robot.mu)
    assert len(msgs) == 2
    assert "normal impulse" in msgs[0] and "is not positive" in msgs[0]
    assert "trailing foot does not lift off" in msgs[1]
    assert res.friction_ratio() == float("inf")


def test_small_friction_coefficient_violates_a2(robot):
    res = robot.impact(contact_state(A_STEP), np.array([1.0, 0.0, -1.0, 0.0, 0.0]))
    ratio = res.friction_ratio()
    assert 0 < ratio < robot.mu
    (msg,) = res.a2_violations(0.5 * ratio)
    assert "outside the friction cone" in msg and f"{ratio:.4g}" in msg


@pytest.mark.parametrize(
    "impulse, trailing, expected",
    [
        ((0.1, 2.0), (0.3, 0.1), []),
        ((0.1, 2.0), (0.3, -0.1), ["trailing foot does not lift off (normal velocity -0.1 m/s)"]),
        ((1.5, 2.0), (0.3, 0.1), ["impulse outside the friction cone: |I_t/I_n| = 0.75 > mu = 0.7"]),
        ((0.1, 0.0), (0.3, 0.0), ["normal impulse 0 N s is not positive", "trailing foot does not lift off (normal velocity 0 m/s)"]),
        ((0.1, np.nan), (0.3, np.nan), ["normal impulse nan N s is not positive", "trailing foot does not lift off (normal velocity nan m/s)"]),
    ],
)
def test_a2_violation_messages(impulse, trailing, expected):
    z = np.zeros(5)
    res = ImpactResult(q=z, v=z, impulse=np.array(impulse), trailing_velocity=np.array(trailing), q_minus=z, v_minus=z)
    assert res.a2_violations(0.7) == expected
    assert res.a2_ok(0.7) == (not expected)


# --------------------------------------------------------------------------- bad inputs
GOOD_Q = np.array([0.1, -0.2, 0.3, 0.1, 0.2])
CALLS = {
    "mass_matrix": lambda r, q, v: r.mass_matrix(q),
    "bias": lambda r, q, v: r.bias(q, v),
    "forward_dynamics": lambda r, q, v: r.forward_dynamics(q, v, np.zeros(4)),
    "forward_dynamics_derivatives": lambda r, q, v: r.forward_dynamics_derivatives(q, v, np.zeros(4)),
    "inverse_dynamics": lambda r, q, v: r.inverse_dynamics(q, v, np.zeros(5)),
    "points": lambda r, q, v: r.points(q),
    "swing_foot_height": lambda r, q, v: r.swing_foot_height(q),
    "energy": lambda r, q, v: r.energy(q, v),
    "impact": lambda r, q, v: r.impact(q, v),
    "impact_jacobian": lambda r, q, v: r.impact_jacobian(q, v),
    "relabel": lambda r, q, v: r.relabel(q),
}


BAD_Q = [
    ("q-short", np.zeros(4), r"q must have shape \(5,\), got shape \(4,\)"),
    ("q-column", np.zeros((5, 1)), r"q must have shape \(5,\), got shape \(5, 1\)"),
    ("q-nan", np.r_[0.1, np.nan, 0, 0, 0], r"q has non-finite entries"),
]
BAD_V = [
    ("v-long", np.zeros(6), r"v must have shape \(5,\), got shape \(6,\)"),
    ("v-inf", np.r_[0, 0, np.inf, 0, 0], r"v has non-finite entries"),
]
TAKES_V = [c for c in CALLS if c not in ("mass_matrix", "points", "swing_foot_height", "relabel")]
BAD_STATES = [pytest.param(c, q, np.zeros(5), m, id=f"{c}-{k}") for c in CALLS for k, q, m in BAD_Q] + [
    pytest.param(c, GOOD_Q, v, m, id=f"{c}-{k}") for c in TAKES_V for k, v, m in BAD_V
]


@pytest.mark.parametrize("call, q, v, match", BAD_STATES)
def test_bad_state_raises(robot, call, q, v, match):
    with pytest.raises(StateError, match=match):
        CALLS[call](robot, q, v)


def test_bad_input_vectors_raise(robot):
    with pytest.raises(StateError, match=r"u must have shape \(4,\), got shape \(5,\)"):
        robot.forward_dynamics(GOOD_Q, np.zeros(5), np.zeros(5))
    with pytest.raises(StateError, match=r"u has non-finite entries"):
        robot.forward_dynamics_derivatives(GOOD_Q, np.zeros(5), np.r_[0, 0, np.nan, 0])
    with pytest.raises(StateError, match=r"a must have shape \(5,\)"):
        robot.inverse_dynamics(GOOD_Q, np.zeros(5), np.zeros(3))
    with pytest.raises(ValueError):  # StateError is a ValueError for callers that do not know it
        robot.mass_matrix([1.0, 2.0])


def test_non_numeric_state_raises_state_error(robot):
    with pytest.raises(StateError, match=r"q must be"):
        robot.mass_matrix("not a vector")


@pytest.mark.parametrize(
    "kwargs, match",
    [
        ({"slope": np.pi / 4}, r"slope \[rad\] = 0.785.* outside the allowed open interval"),
        ({"slope": -0.8}, r"slope \[rad\] = -0.8 is outside"),
        ({"slope": np.nan}, r"slope \[rad\] must be finite"),
        ({"slope": "steep"}, r"slope \[rad\] must be a number"),
        ({"force": np.inf}, r"force \[N\] must be finite"),
        ({"mu": -0.1}, r"friction coefficient mu = -0.1 is outside"),
    ],
)
def test_bad_environment_raises(kwargs, match):
    with pytest.raises(StateError, match=match):
        Biped.default(**kwargs)


def test_with_environment_checks_the_slope(robot):
    with pytest.raises(StateError, match="slope"):
        robot.with_environment(slope=1.0)


def _joint(root, name):
    return root.find(f"joint[@name='{name}']")


def _link(root, name):
    return root.find(f"link[@name='{name}']")


def _rename_swing_foot(root):
    _link(root, "swing_foot").set("name", "foot")
    _joint(root, "swing_foot_fixed").find("child").set("link", "foot")


def _add_arm(root):
    ET.SubElement(root, "link", name="arm")
    j = ET.SubElement(root, "joint", name="arm_joint", type="revolute")
    ET.SubElement(j, "parent", link="torso")
    ET.SubElement(j, "child", link="arm")
    ET.SubElement(j, "axis", xyz="0 1 0")
    ET.SubElement(j, "limit", lower="-1", upper="1", effort="1", velocity="1")


def _drop_inertial(root):
    torso = _link(root, "torso")
    torso.remove(torso.find("inertial"))


BAD_URDFS = {
    "four-joints": (lambda r: _joint(r, "q4_swing_knee").set("type", "fixed"), r"expected 5 .* the URDF has 4 movable joints"),
    "six-joints": (_add_arm, r"the URDF has 6 movable joints: .*'arm_joint'"),
    "prismatic": (lambda r: _joint(r, "q1_stance_knee").set("type", "prismatic"), r"joint 'q1_stance_knee' is prismatic.*must be revolute about \+y",
                  r"joint 'q1_stance_knee' is JointModelP.*must be revolute about \+y"),
    "axis-x": (lambda r: _joint(r, "q2_stance_hip").find("axis").set("xyz", "1 0 0"), r"joint 'q2_stance_hip' turns about axis \[1.0, 0.0, 0.0\].*must be revolute about \+y",
               r"joint 'q2_stance_hip' is JointModelRX.*must be revolute about \+y"),
    "axis-minus-y": (lambda r: _joint(r, "q2_stance_hip").find("axis").set("xyz", "0 -1 0"), r"'q2_stance_hip' turns about axis \[0.0, -1.0, 0.0\]",
                     r"'q2_stance_hip' is JointModelRevoluteUnaligned"),
    "branched": (lambda r: _joint(r, "q3_swing_hip").find("parent").set("link", "stance_thigh"), r"link 'stance_thigh' has 2 moving children \(joints \['q2_stance_hip', 'q3_swing_hip'\]\): the chain must be serial",
                 r"joint 'q3_swing_hip' hangs from joint 'q1_stance_knee': the chain must be serial"),
    "no-swing-foot": (_rename_swing_foot, r"no link named 'swing_foot'"),
    "foot-on-thigh": (lambda r: _joint(r, "swing_foot_fixed").find("parent").set("link", "swing_thigh"), r"'swing_foot' frame must be attached to the swing shin"),
    "unequal-shins": (lambda r: _joint(r, "swing_foot_fixed").find("origin").set("xyz", "0 0 -0.45"), r"legs differ \(stance shin 0.4, swing shin 0.45"),
    "unequal-thighs": (lambda r: _joint(r, "q4_swing_knee").find("origin").set("xyz", "0 0 -0.5"), r"legs differ .*swing thigh 0.5"),
    "unequal-masses": (lambda r: _link(r, "swing_shin").find("inertial/mass").set("value", "4.0"), r"leg masses differ"),
    "unequal-com": (lambda r: _link(r, "swing_shin").find("inertial/origin").set("xyz", "0 0 -0.25"), r"leg mass distributions differ: stance shin COM 0.2 m .* swing shin COM 0.15 m"),
    "unequal-inertia": (lambda r: _link(r, "swing_thigh").find("inertial/inertia").set("iyy", "0.01"), r"leg mass distributions differ: stance thigh .* Iyy 0.01"),
    "rotated-joint": (lambda r: _joint(r, "q2_stance_hip").find("origin").set("rpy", "0 0.1 0"), r"'q2_stance_hip' origin leaves the x-z plane or is rotated"),
    "y-offset": (lambda r: _joint(r, "q1_stance_knee").find("origin").set("xyz", "0 0.1 0.4"), r"'q1_stance_knee' origin leaves the x-z plane"),
    "x-offset": (lambda r: _joint(r, "q1_stance_knee").find("origin").set("xyz", "0.1 0 0.4"), r"'q1_stance_knee' origin has an x offset"),
    "com-off-axis": (lambda r: _link(r, "torso").find("inertial/origin").set("xyz", "0.05 0 0.2"), r"centre of mass of the link after 'q2_stance_hip' is not on the link axis"),
    "massless-link": (_drop_inertial, r"link 'torso' \(moved by joint 'q2_stance_hip'\) has no <inertial> element",
                      r"link after joint 'q2_stance_hip' has no mass"),
    "ankle-offset": (lambda r: _joint(r, "q0_stance_ankle").find("origin").set("xyz", "0 0 0.1"), r"stance ankle\) must sit at the root link"),
    "split-hips": (lambda r: _joint(r, "q3_swing_hip").find("origin").set("xyz", "0 0 0.1"), r"swing hip must coincide with the stance hip"),
}


@pytest.mark.parametrize("case", list(BAD_URDFS), ids=list(BAD_URDFS))
def test_bad_urdf_topology_raises(tmp_path, case):
    """Refused with a message naming the joint or link: by the yourdfpy check of a user's URDF
    (:mod:`biped_oc.description`) or by the topology check on Pinocchio's model; where the first
    refuses (a third entry), the second refuses the model too (it guards the shipped files)."""
    edit, match, *pinocchio_match = BAD_URDFS[case]
    tree = ET.parse(bm.default_urdf())
    edit(tree.getroot())
    path = tmp_path / f"{case}.urdf"
    tree.write(path)
    with pytest.raises(ModelError, match=match):
        Biped.from_urdf(path)
    if pinocchio_match:
        with pytest.raises(ModelError, match=pinocchio_match[0]):
            bm._check_topology(pin.buildModelFromUrdf(str(path)))


def test_unedited_copy_of_the_urdf_loads(tmp_path):
    path = tmp_path / "copy.urdf"
    ET.parse(bm.default_urdf()).write(path)
    q = np.array([0.1, -0.2, 0.3, 0.1, 0.2])
    np.testing.assert_allclose(Biped.from_urdf(path).mass_matrix(q), Biped.default().mass_matrix(q), rtol=0, atol=0)


def test_missing_or_malformed_urdf_raises(tmp_path):
    with pytest.raises(ModelError, match="URDF file not found"):
        Biped.from_urdf(tmp_path / "nothing.urdf")
    bad = tmp_path / "bad.urdf"
    bad.write_text('<robot name="x"><link name="a"></robot')
    with pytest.raises(ModelError, match=r"cannot load .*bad.urdf: not well-formed XML"):
        Biped.from_urdf(bad)


def test_terms_into_writes_the_whole_mass_matrix_and_returns_the_bias(robot, rng):
    """``Biped.terms_into`` (the linear law's hot path) puts the whole symmetric ``M`` into the
    top-left block of a 9 x 9 matrix, leaves the other entries alone, and returns ``h``: both equal
    :meth:`Biped.terms` at random states."""
    for _ in range(5):
        q, v = rng.uniform(-1, 1, 5), rng.uniform(-3, 3, 5)
        K = rng.normal(size=(9, 9))
        rest = K.copy()
        h = robot.terms_into(q, v, K).copy()
        M_ref, h_ref = robot.terms(q, v)
        assert np.array_equal(K[:5, :5], M_ref) and np.array_equal(K[:5, :5], K[:5, :5].T)
        assert np.array_equal(h, h_ref)
        rest[:5, :5] = K[:5, :5]
        assert np.array_equal(K, rest)
