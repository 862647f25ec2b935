"""The IO-linearizing controller of eq. (7)-(15) and the closed-loop vector field of eq. (17).

Checked at seeded random states near the gait, for Case 1 and Case 2 (the shipped
matrices and random ones):

* the solution satisfies the equations of motion (1), ``M a + h = B u`` (RNEA), and
  the imposed output dynamics computed from ``Outputs.derivatives`` with the
  closed-loop ``a``: ``dy/dt + K_p y = 0`` (Case 2, eq. 15) or
  ``d2y/dt2 + K_d dy/dt + K_p y = 0`` (Case 1);
* on the gait (zero error) it gives the gait's feed-forward torque and acceleration;
* :meth:`Controller.control_eq12`, eq. (12) literally in the transformed coordinates
  x_T of eq. (7), gives the same torque as the block solve;
* the analytic Jacobian of the vector field against central differences;
* the decoupling matrix ``Y M^-1 B`` singular at a state raises, naming the state;
* gauge invariance: with scalar gains, the four output rows ``Y`` replaced by ``S Y``
  (S invertible 4x4) give the same closed loop, and row 0 of H_Tp / H_Tv is irrelevant.
  A negative control with distinct diagonal gains shows the test would see a change.

Tolerances (measured on this machine, pin 4.1.0, over more seeds than the tests use):

* eq. (1) residual relative to ``|M| |a| + |h| + |B u|``: <= 7e-16, bound 1e-12;
* output dynamics relative to the sum of the moduli of its terms: <= 3e-15, bound 1e-11;
* torque / acceleration on the gait relative to their largest entry: <= 3e-11 (the
  gait's q0 acceleration comes from an interpolant accurate to ~1e-11), bound 1e-9;
* eq. (12) vs the block solve: <= 7e-14, bound 1e-10;
* vector-field and torque Jacobians vs central differences (step eps^(1/3)), error of
  each column relative to the column's largest entry: <= 4.8e-9 at K_p = 40000 and
  K_p = 25, bound 1e-6. The columns differ in scale by 1e3, so a global relative
  error would not see a 1e-4 error in the velocity columns; the low gain keeps the
  model's terms (RNEA derivatives) from being swamped by the gain terms;
* gauge: a and u differ by <= 3e-14 relative, bound 1e-11; row 0 of H_T changes a by
  exactly 0; the negative control (distinct gains) changes a by >= 0.1 relative.
"""

from __future__ import annotations

import importlib.util
import re
import sys
from pathlib import Path

import numpy as np
import pytest

from biped_oc import B, GaitError, SingularMatrixError, StateError
from biped_oc.controller import DEFAULT_KP, ClosedLoop, Controller
from biped_oc.numdiff import jacobian
from biped_oc.design import shipped_outputs
from biped_oc.outputs import OutputFunction, OutputJacobian, Outputs

APPS = Path(__file__).resolve().parent.parent / "apps"
CASES = [1, 2]


# --------------------------------------------------------------------------- helpers
def well_conditioned(rng: np.random.Generator, n: int = 5) -> np.ndarray:
    return rng.normal(size=(n, n)) + 4.0 * np.eye(n)


@pytest.fixture(scope="module")
def controllers(robot, gait):
    """Case 1 and Case 2 controllers with the shipped output matrices and K_p = 40000."""
    return {case: Controller(robot, gait, shipped_outputs(case)) for case in CASES}


def near_gait(gait, rng, rho=None, dq: float = 0.05, dv: float = 0.3):
    """(rho, q, v): a phase in [0, T] and a state within (dq, dv) of the gait there."""
    rho = float(rng.uniform(0.0, gait.T)) if rho is None else float(rho)
    qd, vd, _ = gait.evaluate(rho)
    return rho, qd + rng.uniform(-dq, dq, 5), vd + rng.uniform(-dv, dv, 5)


def off_node_phases(gait, rng, n: int) -> np.ndarray:
    """``n`` phases in [0, T] inside node intervals of the gait's q0 interpolant."""
    knots = gait._knots[gait._knots <= gait.T]
    i = rng.integers(0, knots.size - 1, n)
    return knots[i] + rng.uniform(0.1, 0.9, n) * (knots[i + 1] - knots[i])


def rel(a, b) -> float:
    a, b = np.asarray(a, dtype=float), np.asarray(b, dtype=float)
    return float(np.max(np.abs(a - b)) / max(np.max(np.abs(b)), 1e-300))


def regauged(out: Outputs, S: np.ndarray, row0_p=None, row0_v=None) -> Outputs:
    """Outputs with the four output rows Y replaced by S Y (and optionally another row 0)."""
    Hp = np.vstack([out.H_Tp[:1] if row0_p is None else row0_p, S @ out.H_Tp[1:]])
    if out.case == 1:
        return Outputs(Hp)
    Hv = np.vstack([out.H_Tv[:1] if row0_v is None else row0_v, S @ out.H_Tv[1:]])
    return Outputs(Hp, Hv)


def load_app(name: str):
    """Import ``apps/<name>.py`` as a module (apps/ is not a package)."""
    spec = importlib.util.spec_from_file_location(f"_app_{name}", APPS / f"{name}.py")
    mod = importlib.util.module_from_spec(spec)
    sys.modules[spec.name] = mod
    spec.loader.exec_module(mod)
    return mod


# --------------------------------------------------------------------------- the control law
@pytest.mark.parametrize("case", CASES)
@pytest.mark.parametrize("seed", range(4))
def test_closed_loop_satisfies_eq_1(case, controllers, robot, gait, rng):
    c = controllers[case]
    for _ in range(3):
        rho, q, v = near_gait(gait, rng)
        cl = c.solve(rho, q, v)
        assert isinstance(cl, ClosedLoop)
        assert cl.a.shape == (5,) and cl.u.shape == (4,) and cl.y.shape == cl.dy.shape == (4,)
        M, h = robot.mass_matrix(q), robot.bias(q, v)
        res = robot.inverse_dynamics(q, v, cl.a) - B @ cl.u
        scale = np.abs(M) @ np.abs(cl.a) + np.abs(h) + np.abs(B @ cl.u)
        assert np.max(np.abs(res) / scale) < 1e-12
        # the unactuated row gets no torque: M[0] a + h[0] = 0
        assert abs(M[0] @ cl.a + h[0]) <= 1e-12 * (np.abs(M[0]) @ np.abs(cl.a) + abs(h[0]))


@pytest.mark.parametrize("case", CASES)
@pytest.mark.parametrize("seed", range(4))
def test_imposed_output_dynamics(case, controllers, gait, rng):
    """Case 2: dy/dt + K_p y = 0 (eq. 15); Case 1: d2y/dt2 + K_d dy/dt + K_p y = 0."""
    c = controllers[case]
    for _ in range(3):
        rho, q, v = near_gait(gait, rng)
        cl = c.solve(rho, q, v)
        ders = c.outputs.derivatives(c.reference(rho), q, v, cl.a)
        np.testing.assert_array_equal(cl.y, ders[0])
        np.testing.assert_array_equal(cl.dy, ders[1])
        assert np.max(np.abs(cl.y)) > 1e-3  # off the gait: the check is not trivially 0 = 0
        if case == 2:
            terms = [ders[1], c.Kp * ders[0]]
        else:
            terms = [ders[2], c.Kd * ders[1], c.Kp * ders[0]]
        res = sum(terms)
        scale = sum(np.abs(t) for t in terms)
        assert np.max(np.abs(res) / scale) < 1e-11
        np.testing.assert_allclose(c.output_residual(c.reference(rho), q, v, cl.a), res, rtol=0, atol=1e-12 * scale.max())


@pytest.mark.parametrize("case", CASES)
def test_on_the_gait_the_controller_gives_the_feedforward(case, controllers, gait):
    c = controllers[case]
    for rho in np.linspace(0.0, gait.T, 7):
        qd, vd, ad = gait.evaluate(rho)
        cl = c.solve(rho, qd, vd)
        u_d = gait.torque(rho)
        assert rel(cl.u, u_d) < 1e-9
        assert rel(cl.a, ad) < 1e-9
        assert np.max(np.abs(cl.y)) < 1e-12 and np.max(np.abs(cl.dy)) < 1e-9


@pytest.mark.parametrize("seed", range(3))
def test_eq_12_in_transformed_coordinates_equals_the_block_solve(robot, gait, controllers, rng):
    variants = [controllers[2], Controller(robot, gait, Outputs(well_conditioned(rng), well_conditioned(rng)), Kp=rng.uniform(1e3, 5e4, 4))]
    for c in variants:
        for _ in range(3):
            rho, q, v = near_gait(gait, rng)
            u12 = c.control_eq12(rho, q, v)
            assert u12.shape == (4,)
            assert rel(u12, c.solve(rho, q, v).u) < 1e-10


def test_eq_12_is_the_case_2_law(controllers, gait):
    q, v, _ = gait.evaluate(0.1)
    with pytest.raises(ValueError, match=r"eq. \(12\) is the Case 2 law"):
        controllers[1].control_eq12(0.1, q, v)


def test_solve_validates_the_state(controllers, gait):
    c = controllers[2]
    q, v, _ = gait.evaluate(0.1)
    with pytest.raises(StateError, match=r"q must have shape \(5,\)"):
        c.solve(0.1, q[:4], v)
    with pytest.raises(StateError, match="v has non-finite entries"):
        c.solve(0.1, q, np.r_[v[:4], np.nan])
    with pytest.raises(StateError, match=r"x_e must have shape \(11,\)"):
        c.vector_field(np.r_[q, v])
    with pytest.raises(GaitError, match="outside the gait's domain"):
        c.solve(2.0 * gait.rho_max, q, v)


def test_check_false_skips_the_condition_number(controllers, gait, rng):
    c = controllers[1]
    rho, q, v = near_gait(gait, rng)
    fast, checked = c.solve(rho, q, v, check=False), c.solve(rho, q, v)
    assert np.isnan(fast.decoupling_cond) and 1.0 <= checked.decoupling_cond < 1e8
    np.testing.assert_array_equal(fast.a, checked.a)
    np.testing.assert_array_equal(c.torque(rho, q, v), checked.u)


# --------------------------------------------------------------------------- the augmented vector field, eq. (17)
@pytest.mark.parametrize("case", CASES)
def test_vector_field_is_1_v_a(case, controllers, gait, rng):
    c = controllers[case]
    rho, q, v = near_gait(gait, rng)
    A = c.vector_field(np.r_[rho, q, v])
    assert A.shape == (11,)
    assert A[0] == 1.0
    np.testing.assert_array_equal(A[1:6], v)
    np.testing.assert_array_equal(A[6:], c.solve(rho, q, v).a)


def column_error(J: np.ndarray, Jfd: np.ndarray) -> float:
    """Largest error of each column relative to that column's largest entry (the q, v and rho
    columns differ in scale by up to 1e3 at K_p = 40000)."""
    return float(np.max(np.max(np.abs(J - Jfd), axis=0) / np.maximum(np.max(np.abs(Jfd), axis=0), 1e-300)))


@pytest.mark.parametrize("case", CASES)
@pytest.mark.parametrize("Kp", [DEFAULT_KP, 25.0])  # a low gain too: at 40000 the gain terms swamp the model's
@pytest.mark.parametrize("seed", range(3))
def test_vector_field_jacobian_matches_finite_differences(case, Kp, robot, gait, rng):
    c = Controller(robot, gait, shipped_outputs(case), Kp=Kp)
    phases = np.r_[off_node_phases(gait, rng, 2), 0.2 * gait._h, gait.T - 0.5 * gait._h]  # incl. both ends of the step
    for rho in phases:
        _, q, v = near_gait(gait, rng, rho)
        xe = np.r_[rho, q, v]
        J = c.vector_field_jacobian(xe)
        assert J.shape == (11, 11)
        Jfd = jacobian(c.vector_field, xe)
        np.testing.assert_array_equal(J[0], np.zeros(11))
        np.testing.assert_array_equal(J[1:6], np.hstack([np.zeros((5, 6)), np.eye(5)]))
        assert column_error(J[6:], Jfd[6:]) < 1e-6, rho


@pytest.mark.parametrize("case", CASES)
def test_torque_jacobian_matches_finite_differences(case, controllers, gait, rng):
    c = controllers[case]
    for rho in off_node_phases(gait, rng, 2):
        _, q, v = near_gait(gait, rng, rho)
        xe = np.r_[rho, q, v]
        da, du = c.acceleration_jacobian(rho, q, v)
        assert da.shape == (5, 11) and du.shape == (4, 11)
        fd = jacobian(lambda x: c.solve(x[0], x[1:6], x[6:]).u, xe)
        assert column_error(du, fd) < 1e-6
        # an explicitly passed acceleration gives the same result
        da2, du2 = c.acceleration_jacobian(rho, q, v, a=c.solve(rho, q, v).a)
        np.testing.assert_array_equal(da2, da)


# --------------------------------------------------------------------------- singular decoupling matrix
def _null_aligned_H(robot, q: np.ndarray, rng) -> np.ndarray:
    """An orthogonal H_T whose last four rows Y make Y M(q)^-1 B singular.

    Y's null vector n satisfies M(q)[0] n = 0, so M n = B w with w = (M n)[1:] and
    Y M^-1 B w = Y n = 0.
    """
    m0 = robot.mass_matrix(q)[0]
    basis = np.linalg.svd(m0[None, :])[2][1:]  # (4, 5) orthonormal basis of m0's null space
    n = basis.T @ rng.normal(size=4)
    n /= np.linalg.norm(n)
    Q = np.linalg.svd(n[None, :])[2]  # orthogonal, row 0 = +-n
    return np.vstack([n, Q[1:]])


@pytest.mark.parametrize("case", CASES)
def test_singular_decoupling_matrix_raises_naming_the_state(case, robot, gait, rng):
    rho, q, v = near_gait(gait, rng)
    HT = _null_aligned_H(robot, q, rng)
    out = Outputs(HT) if case == 1 else Outputs(well_conditioned(rng), HT)
    c = Controller(robot, gait, out)
    with pytest.raises(SingularMatrixError) as info:
        c.solve(rho, q, v)
    msg = str(info.value)
    assert "decoupling matrix Y M^-1 B is singular" in msg
    assert f"rho = {rho:.6g} s" in msg
    assert "q = " + np.array2string(q, precision=4) in msg
    assert "v = " in msg
    assert info.value.cond > 1e8
    assert info.value.where == f"rho={rho}"
    # the singularity is a property of the state: elsewhere the same controller works
    rho2, q2, v2 = near_gait(gait, rng, dq=0.3)
    assert c.solve(rho2, q2, v2).decoupling_cond < 1e8
    # and the vector field used by the integrators raises the same error
    with pytest.raises(SingularMatrixError):
        c.vector_field(np.r_[rho, q, v])


class RankDeficientOutputs(OutputFunction):
    """A relative-degree-2 output whose acceleration matrix has two equal rows (rank 3)."""

    relative_degree = 2
    Y = np.array([[0.0, 1, 0, 0, 0], [0, 0, 1, 0, 0], [0, 0, 1, 0, 0], [0, 0, 0, 0, 1]])

    def derivatives(self, ref, q, v, a):
        return [self.Y @ (q - ref.q), self.Y @ (v - ref.v), self.Y @ (a - ref.a)]

    def jacobians(self, ref, q, v, a):
        Y, Z = self.Y, np.zeros((4, 5))
        return [OutputJacobian(-Y @ ref.v, Y, Z, Z), OutputJacobian(-Y @ ref.a, Z, Y, Z), OutputJacobian(-Y @ ref.j, Z, Z, Y)]


def test_rank_deficient_custom_output_raises(robot, gait, rng):
    c = Controller(robot, gait, RankDeficientOutputs())
    rho, q, v = near_gait(gait, rng)
    with pytest.raises(SingularMatrixError, match=rf"singular \(cond .*\) at rho = {re.escape(f'{rho:.6g}')} s, q = \["):
        c.solve(rho, q, v)


def test_bad_relative_degree_is_rejected(robot, gait):
    class Third(RankDeficientOutputs):
        relative_degree = 3

    with pytest.raises(ValueError, match="relative degree must be 1 or 2, got 3"):
        Controller(robot, gait, Third())


# --------------------------------------------------------------------------- gains
@pytest.mark.parametrize(
    "kw, err, match",
    [
        ({"Kp": -1.0}, ValueError, "Kp must be positive definite"),
        ({"Kp": 0.0}, ValueError, "Kp must be positive definite"),
        ({"Kp": [1.0, 2.0, -3.0, 4.0]}, ValueError, "Kp must be positive definite"),
        ({"Kp": [1.0, 2.0, 3.0]}, StateError, r"Kp must have shape \(4,\), got shape \(3,\)"),
        ({"Kp": np.ones((3, 3))}, ValueError, r"Kp must be a scalar, a \(4,\) vector or a diagonal \(4, 4\) matrix"),
        ({"Kp": np.ones((4, 4))}, ValueError, "diagonal"),
        ({"Kp": np.ones((2, 2, 2))}, StateError, r"Kp must have shape \(4,\)"),
        ({"Kp": np.nan}, StateError, "Kp has non-finite entries"),
        ({"Kd": -5.0}, ValueError, "Kd must be positive definite"),
        ({"Kd": np.ones(5)}, StateError, r"Kd must have shape \(4,\), got shape \(5,\)"),
    ],
)
def test_gain_validation(robot, gait, kw, err, match):
    with pytest.raises(err, match=match):
        Controller(robot, gait, shipped_outputs(1), **kw)


def test_default_gains(robot, gait):
    c = Controller(robot, gait, shipped_outputs(1))
    np.testing.assert_array_equal(c.Kp, np.full(4, DEFAULT_KP))
    assert DEFAULT_KP == 40000.0  # Section IV
    np.testing.assert_allclose(c.Kd, np.full(4, 400.0), rtol=1e-15)
    Kp = np.array([100.0, 400.0, 900.0, 1600.0])
    for form in (Kp, np.diag(Kp), Kp.tolist()):
        c = Controller(robot, gait, shipped_outputs(1), Kp=form)
        np.testing.assert_array_equal(c.Kp, Kp)
        np.testing.assert_allclose(c.Kd, 2.0 * np.sqrt(Kp), rtol=1e-15)  # critically damped
    c = Controller(robot, gait, shipped_outputs(1), Kp=Kp, Kd=7.0)
    np.testing.assert_array_equal(c.Kd, np.full(4, 7.0))


def test_gains_are_copied(robot, gait):
    Kp, Kd = np.full(4, 900.0), np.full(4, 60.0)
    c = Controller(robot, gait, shipped_outputs(1), Kp=Kp, Kd=Kd)
    Kp[:] = 1.0
    Kd[:] = 1.0
    np.testing.assert_array_equal(c.Kp, np.full(4, 900.0))
    np.testing.assert_array_equal(c.Kd, np.full(4, 60.0))


# --------------------------------------------------------------------------- gauge invariance
@pytest.mark.parametrize("case", CASES)
@pytest.mark.parametrize("seed", range(3))
def test_gauge_invariance_of_the_output_rows(case, robot, gait, rng):
    """Scalar gains: Y -> S Y (S invertible 4x4) leaves the closed loop unchanged."""
    base = shipped_outputs(case)
    Kp = float(rng.uniform(1e3, 4e4))
    c = Controller(robot, gait, base, Kp=Kp)
    S = well_conditioned(rng, 4)
    c_S = Controller(robot, gait, regauged(base, S), Kp=Kp)
    for _ in range(3):
        rho, q, v = near_gait(gait, rng)
        cl, cl_S = c.solve(rho, q, v), c_S.solve(rho, q, v)
        assert rel(cl_S.a, cl.a) < 1e-11
        assert rel(cl_S.u, cl.u) < 1e-11
        np.testing.assert_allclose(cl_S.y, S @ cl.y, rtol=1e-12, atol=1e-12 * np.max(np.abs(cl.y)))
    # the linearization (monodromy integrand) is gauge invariant too
    rho, q, v = near_gait(gait, rng)
    xe = np.r_[rho, q, v]
    assert rel(c_S.vector_field_jacobian(xe), c.vector_field_jacobian(xe)) < 1e-11


@pytest.mark.parametrize("case", CASES)
def test_gauge_needs_scalar_gains(case, robot, gait, rng):
    """Negative control: with distinct diagonal gains S Y is a different controller."""
    base = shipped_outputs(case)
    Kp = np.array([1e3, 5e3, 2e4, 4e4])
    S = well_conditioned(rng, 4)
    c, c_S = Controller(robot, gait, base, Kp=Kp), Controller(robot, gait, regauged(base, S), Kp=Kp)
    rho, q, v = near_gait(gait, rng)
    assert rel(c_S.solve(rho, q, v).a, c.solve(rho, q, v).a) > 1e-3


@pytest.mark.parametrize("case", CASES)
@pytest.mark.parametrize("seed", range(2))
def test_row_0_of_H_T_does_not_matter(case, robot, gait, rng):
    """y = H H_T (...) never reads row 0 of H_Tp (nor of H_Tv)."""
    base = shipped_outputs(case)
    other = regauged(base, np.eye(4), row0_p=rng.normal(size=(1, 5)), row0_v=rng.normal(size=(1, 5)))
    assert not np.array_equal(other.H_Tp[0], base.H_Tp[0])
    c, c2 = Controller(robot, gait, base), Controller(robot, gait, other)
    for _ in range(3):
        rho, q, v = near_gait(gait, rng)
        assert rel(c2.solve(rho, q, v).a, c.solve(rho, q, v).a) < 1e-12


# --------------------------------------------------------------------------- the example app's custom output
@pytest.fixture(scope="module")
def custom_output_app():
    return load_app("custom_output")


def test_app_custom_output_is_an_output_function(custom_output_app):
    out = custom_output_app.AbsoluteAngleOutputs()
    assert isinstance(out, OutputFunction)
    assert out.relative_degree == 2
    # absolute angles of stance thigh, torso, swing thigh, swing shin: partial sums of q
    q = np.array([0.1, 0.2, 0.3, 0.4, 0.5])
    np.testing.assert_allclose(out.L @ q, np.cumsum(q)[1:], rtol=1e-15)


@pytest.mark.parametrize("seed", range(3))
def test_app_custom_output_matches_the_equivalent_linear_outputs(custom_output_app, robot, gait, rng):
    """The generic protocol path gives the same closed loop as Outputs(H_Tp), H_Tp = tril(ones)."""
    custom = custom_output_app.AbsoluteAngleOutputs()
    linear = Outputs(np.tril(np.ones((5, 5))))
    np.testing.assert_array_equal(linear.Yp, custom.L)
    c_custom, c_lin = Controller(robot, gait, custom), Controller(robot, gait, linear)
    for _ in range(3):
        rho, q, v = near_gait(gait, rng)
        a_c, a_l = c_custom.solve(rho, q, v).a, c_lin.solve(rho, q, v).a
        assert rel(a_c, a_l) < 1e-13
        xe = np.r_[rho, q, v]
        assert rel(c_custom.vector_field_jacobian(xe), c_lin.vector_field_jacobian(xe)) < 1e-13


def test_app_jacobian_self_check(custom_output_app, gait):
    assert custom_output_app.check_jacobians(custom_output_app.AbsoluteAngleOutputs(), gait) < 1e-7


# --------------------------------------------------------------------------- the linear law's fast path
@pytest.mark.parametrize("robot_name, name", [("paper", "default"), ("paper", "physical_lean"), ("paper", "clf"),
                                              ("rabbit", "default")])
@pytest.mark.parametrize("case", CASES)
def test_the_linear_law_is_the_general_law(robot_name, name, case, rng):
    """The time phase's law for linear outputs (``controller._LinearLaw``: the reference table times
    the outputs, the blend folded in, the mass matrix written into the law's matrix) gives the same
    acceleration, torque and terms as the output protocol's general path (``_residual`` and
    ``_imposed``) at random states over the whole domain, with and without the step's correction
    (a regulator's lean too: ``physical_lean``), to rounding (measured <= 2e-13 relative); the
    batched law and ``closed_loop_batch`` alike."""
    import copy

    from biped_oc.context import Context

    c = Context.load(robot_name).controller(case, name)
    general = copy.copy(c)
    general._linear_law = lambda: None
    assert c._linear_law() is not None
    for _ in range(25):
        rho = float(rng.uniform(0.0, c.gait.rho_max))
        ref = c._reference(rho)
        q, v = ref.q + rng.uniform(-0.05, 0.05, 5), ref.v + rng.uniform(-0.5, 0.5, 5)
        for cc in (c.correction_coefficients(q + 0.02, v - 0.2), None):
            a1, u1, _, _, _, t1 = c._law_with_terms(rho, q, v, cc, True)
            a2, u2, _, _, _, t2 = general._law_with_terms(rho, q, v, cc, True)
            assert rel(u1, u2) < 1e-11 and rel(a1, a2) < 1e-11, (rho, u1, u2)
            for k in (0, 1, 2, 3, 5):  # M, h, Y, Phi(a = 0), y
                assert rel(t1[k], t2[k]) < 1e-11, (k, t1[k], t2[k])
    # the batched law (the integrator's stages and the step's samples) and closed_loop_batch
    rho = rng.uniform(0.0, c.gait.rho_max, 6)
    R = c.gait.reference_tables(rho)
    q, v = R[:, 0] + rng.uniform(-0.05, 0.05, (6, 5)), R[:, 1] + rng.uniform(-0.5, 0.5, (6, 5))
    for cc in (c.correction_coefficients(q[0], v[0]), None):
        fast, slow = c._io_batch(rho, q, v, cc), general._io_batch(rho, q, v, cc)
        for k in (0, 1, 3, 4, 5):  # a, u, M, Y, y
            assert rel(fast[k], slow[k]) < 1e-11, k
        if c.batched:
            fast, slow = c.closed_loop_batch(rho, q, v, cc), general.closed_loop_batch(rho, q, v, cc)
            assert rel(fast[1], slow[1]) < 1e-11 and fast[3] == slow[3] and fast[4] == slow[4]


def test_the_linear_law_follows_its_outputs(controllers, rng):
    """A copy of a controller with other outputs (the output schedule's ``with_outputs``) builds its
    own linear law: its torque is the general path's for the new outputs, not the original's."""
    import copy

    from biped_oc.schedule import with_outputs

    c = controllers[2]
    c._linear_law()
    other = with_outputs(c, Outputs(c.outputs.H_Tp, c.outputs.H_Tv + 0.2 * np.eye(5)))
    general = copy.copy(other)
    general._linear_law = lambda: None
    rho, q, v = near_gait(c.gait, rng)
    u_other, u_general, u_c = (x._law_with_terms(rho, q, v, None, True)[1] for x in (other, general, c))
    assert rel(u_other, u_general) < 1e-11
    assert rel(u_other, u_c) > 1e-3


def test_the_screened_decoupling_check_is_the_exact_one(rng):
    """``decoupling_bad_batch`` (a Frobenius bound clears most matrices, the SVD decides the rest)
    flags exactly the matrices whose condition number is not below ``COND_MAX``: among random ones
    a singular (all go to the SVD then), a near-singular (cond ~1e10) and a poor one (cond ~6e7);
    one constant Y for all gives the same as Y per matrix; and without a singular one, a matrix of
    cond 1e9 is flagged while one of cond 6.7e7 that the bound does not clear is passed by the SVD."""
    from biped_oc._validation import COND_MAX

    n = 200
    A = rng.normal(size=(n, 5, 5))
    M = A @ A.transpose(0, 2, 1) + 5.0 * np.eye(5)
    Y = np.broadcast_to(rng.normal(size=(4, 5)), (n, 4, 5)).copy()
    Y[7, 3] = Y[7, 0]
    Y[9, 3] = Y[9, 0] + 1e-9 * Y[9, 3]
    Y[11, 3] = Y[11, 0] + 1e-7 * Y[11, 3]
    exact = np.flatnonzero(~(Controller.decoupling_condition_batch(Y, M) < COND_MAX))
    assert list(exact) == [7, 9]
    assert 1e6 < Controller.decoupling_condition_batch(Y[11:12], M[11:12])[0] < COND_MAX
    assert list(Controller.decoupling_bad_batch(Y, M)) == [7, 9]
    assert list(Controller.decoupling_bad_batch(Y[0], M)) == []
    assert list(Controller.decoupling_bad_batch(Y[0], M[:1])) == []
    # no exactly singular matrix (the screen itself decides): with M = I, D = Y B = Y[:, 1:] has
    # the singular values chosen; one is too poor (cond 1e9), one only fails the bound (cond
    # 6.7e7, bound 1.3e8: the SVD passes it), the rest are well conditioned
    U, _ = np.linalg.qr(rng.normal(size=(4, 4)))
    V, _ = np.linalg.qr(rng.normal(size=(4, 4)))
    Ys = np.concatenate([np.zeros((5, 4, 1)), np.broadcast_to(U @ np.diag([1, 1, 1, 0.5]) @ V.T, (5, 4, 4))], axis=2)
    Ys[1, :, 1:] = U @ np.diag([1.0, 1.0, 1.0, 1e-9]) @ V.T
    Ys[3, :, 1:] = U @ np.diag([1.0, 1.0, 1.0, 1.5e-8]) @ V.T
    I5 = np.broadcast_to(np.eye(5), (5, 5, 5))
    cond = Controller.decoupling_condition_batch(Ys, I5)
    D3 = Ys[3, :, 1:]
    bound3 = np.linalg.norm(D3) * np.linalg.norm(np.linalg.inv(D3))  # (Frobenius norms)
    assert cond[1] > COND_MAX and cond[3] < COND_MAX
    assert COND_MAX < bound3 < 2 * COND_MAX  # the bound does not clear it, though not by far
    assert list(Controller.decoupling_bad_batch(Ys, I5)) == [1]


def test_a_used_controller_pickles_without_its_caches(controllers, rng):
    """A process pool ships a controller with every task: after its linear law and folded blend
    have been built (about 1.3 MB) it still pickles small, and the copy, which rebuilds them,
    gives the same torque."""
    import pickle

    c = Controller(controllers[2].robot, controllers[2].gait, shipped_outputs(2), Kp=100.0, correction=0.5)
    before = len(pickle.dumps(c))
    rho, q, v = near_gait(c.gait, rng, rho=0.05)
    cc = c.correction_coefficients(q, v)
    u = c._law_with_terms(rho, q, v, cc, True)[1]
    assert c._linear is not None and c._blend_product is not None
    blob = pickle.dumps(c)
    assert len(blob) < before + 10_000, (before, len(blob))
    copy_ = pickle.loads(blob)
    assert copy_._linear is None
    np.testing.assert_array_equal(copy_._law_with_terms(rho, q, v, cc, True)[1], u)
