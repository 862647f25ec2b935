"""Output functions of eq. (5)-(6): validation, case detection, the formula, Jacobians, files.

The linear outputs are checked against a direct evaluation of eq. (6) with an
independently built selection matrix H, their Jacobians against central differences
(:func:`biped_oc.numdiff.jacobian`) in the phase rho (through the gait's reference
``gait.evaluate(rho, order=3)``), in q, v and a, and the list of derivatives against
the chain rule (``y^(k+1) = y^(k)_rho + y^(k)_q v + y^(k)_v a``).

Tolerances (measured on this machine, pin 4.1.0 / numpy 2):

* y against eq. (6): both are a handful of flops on the same numbers, ~1e-16
  relative; bound 1e-13.
* FD in q, v, a: the outputs are linear in them, so central differences have no
  truncation error, only round-off ``eps |f| / h`` with ``h = eps^(1/3)`` and ``|f|``
  (which includes ``H_T q_d``) up to ~50 times the Jacobian's scale: measured
  2.6e-10 relative; bound ``FD_LINEAR_TOL = 1e3 eps / h ~ 3.7e-8``.
* FD in rho: the reference is a polynomial (Bezier) / septic Hermite piece; the
  error is ``~h^2 |q_d^(5)| / |q_d^(4)|``, scale ratio up to ~500 in the gait's margin
  (see tests/test_gait.py): measured 5e-9; bound ``FD_RHO_TOL = 1e4 h^2 ~ 3.7e-7``
  relative to the block's largest entry, phases drawn inside node intervals of the q0
  interpolant so that no difference straddles a node.
"""

from __future__ import annotations

import json

import numpy as np
import pytest

from biped_oc import SingularMatrixError, StateError
from biped_oc.numdiff import DEFAULT_STEP, jacobian
from biped_oc.design import designs_dir, load_outputs, shipped_outputs
from biped_oc.outputs import OutputFunction, OutputJacobian, Outputs, Reference

EPS = np.finfo(float).eps
FD_LINEAR_TOL = 1e3 * EPS / DEFAULT_STEP
FD_RHO_TOL = 1e4 * DEFAULT_STEP**2

#: eq. (5): H selects the last four rows of the 5x5 combination (built here, not imported).
H_PAPER = np.eye(5)[1:]

VARIANTS = ["case1-default", "case2-default", "case1-random", "case2-random"]


def well_conditioned(rng: np.random.Generator) -> np.ndarray:
    """A random 5x5 matrix with condition number of order 10."""
    return rng.normal(size=(5, 5)) + 4.0 * np.eye(5)


def make_outputs(variant: str, rng: np.random.Generator) -> Outputs:
    if variant == "case1-default":
        return shipped_outputs(1)
    if variant == "case2-default":
        return shipped_outputs(2)
    if variant == "case1-random":
        return Outputs(well_conditioned(rng), name="random case 1")
    return Outputs(well_conditioned(rng), well_conditioned(rng), name="random case 2")


def off_node_phases(gait, rng, n: int, upto: float | None = None) -> np.ndarray:
    """``n`` phases in [0, upto] inside node intervals of the q0 interpolant, away from the nodes."""
    upto = gait.rho_max if upto is None else upto
    knots = gait._knots[gait._knots <= upto]
    i = rng.integers(0, knots.size - 1, n)
    return knots[i] + rng.uniform(0.1, 0.9, n) * (knots[i + 1] - knots[i])


def reference(gait, rho: float) -> Reference:
    q, v, a, j = gait.evaluate(float(rho), order=3)
    return Reference(float(rho), q, v, a, j)


def near_gait(gait, rng, rho):
    """A state near the gait at phase rho and an acceleration near the gait's."""
    qd, vd, ad = gait.evaluate(float(rho))
    return qd + rng.uniform(-0.1, 0.1, 5), vd + rng.uniform(-0.5, 0.5, 5), ad + rng.uniform(-20, 20, 5)


def rel_err(A, B) -> float:
    A, B = np.asarray(A, dtype=float), np.asarray(B, dtype=float)
    return float(np.max(np.abs(A - B)) / max(np.max(np.abs(B)), 1e-300))


# --------------------------------------------------------------------------- validation
@pytest.mark.parametrize(
    "H_Tp, H_Tv, match",
    [
        (np.eye(4), None, r"H_Tp must have shape \(5, 5\), got shape \(4, 4\)"),
        (np.eye(5).ravel(), None, r"H_Tp must have shape \(5, 5\)"),
        (np.eye(5), np.eye(4), r"H_Tv must have shape \(5, 5\), got shape \(4, 4\)"),
        (np.eye(5), np.ones((5, 4)), r"H_Tv must have shape \(5, 5\)"),
        # a zero H_Tv of the wrong shape is a mistake too, not Case 1
        (np.eye(5), np.zeros((4, 5)), r"H_Tv must have shape \(5, 5\), got shape \(4, 5\)"),
        (np.eye(5), 0.0, r"H_Tv must have shape \(5, 5\), got shape \(\)"),
        (np.eye(5), "identity", r"H_Tv must be a \(5, 5\) array of numbers"),
        (np.where(np.eye(5) > 0, np.nan, 0.0), None, "H_Tp has non-finite entries"),
        (np.eye(5), np.diag([1.0, 1.0, np.inf, 1.0, 1.0]), "H_Tv has non-finite entries"),
        (np.eye(5), np.full((5, 5), np.nan), "H_Tv has non-finite entries"),
    ],
)
def test_bad_shapes_and_non_finite_raise_state_error(H_Tp, H_Tv, match):
    with pytest.raises(StateError, match=match):
        Outputs(H_Tp, H_Tv)


def test_state_error_is_a_value_error():
    with pytest.raises(ValueError):
        Outputs(np.eye(3))


@pytest.mark.parametrize("which", ["zero row", "rank 4", "nearly singular"])
def test_singular_H_Tp_raises(which, rng):
    A = well_conditioned(rng)
    if which == "zero row":
        A[2] = 0.0
    elif which == "rank 4":
        A[4] = 2.0 * A[1] - A[3]
    else:
        A[4] = A[1] + 1e-13 * rng.normal(size=5)
    with pytest.raises(SingularMatrixError, match=r"H_Tp is singular or nearly so \(condition number") as info:
        Outputs(A)
    assert info.value.cond > 1e10
    assert info.value.where == "H_Tp"


def test_singular_nonzero_H_Tv_raises_with_a_hint(rng):
    H_Tv = well_conditioned(rng)
    H_Tv[:, 3] = H_Tv[:, 0]  # nonzero but rank 4: neither Case 1 nor Case 2
    with pytest.raises(SingularMatrixError, match=r"H_Tv .*Case 2 needs it nonsingular; pass None or zeros for Case 1") as info:
        Outputs(well_conditioned(rng), H_Tv)
    assert info.value.cond > 1e10
    # a single nonzero entry is not Case 1 either
    with pytest.raises(SingularMatrixError, match="H_Tv"):
        Outputs(np.eye(5), np.diag([0.0, 0.0, 1.0, 0.0, 0.0]))


def test_inputs_are_copied(rng):
    """The caller mutating its arrays afterwards must not change the output function."""
    A, Bv = well_conditioned(rng), well_conditioned(rng)
    out = Outputs(A, Bv)
    Yp, Yv = out.Yp.copy(), out.Yv.copy()
    A[:] = 0.0
    Bv[:] = 0.0
    assert np.any(out.H_Tp) and np.any(out.H_Tv)
    np.testing.assert_array_equal(out.Yp, Yp)
    np.testing.assert_array_equal(out.Yv, Yv)
    np.testing.assert_array_equal(H_PAPER @ out.H_Tp, out.Yp)


# --------------------------------------------------------------------------- case detection
@pytest.mark.parametrize("H_Tv", [None, np.zeros((5, 5)), np.zeros((5, 5)).tolist(), -np.zeros((5, 5))])
def test_case_1_detection(H_Tv, rng):
    out = Outputs(well_conditioned(rng), H_Tv)
    assert out.case == 1
    assert out.relative_degree == 2
    np.testing.assert_array_equal(out.H_Tv, np.zeros((5, 5)))
    assert out.H_Tv.shape == (5, 5)


def test_case_2_detection(rng):
    out = Outputs(well_conditioned(rng), well_conditioned(rng))
    assert out.case == 2
    assert out.relative_degree == 1


def test_plain_relative_angles_are_case_1():
    out = Outputs(np.eye(5))
    assert out.case == 1 and out.relative_degree == 2
    np.testing.assert_array_equal(out.Yp, H_PAPER)


def test_is_an_output_function():
    assert issubclass(Outputs, OutputFunction)
    with pytest.raises(TypeError):
        OutputFunction()  # abstract


# --------------------------------------------------------------------------- eq. (6)
@pytest.mark.parametrize("variant", VARIANTS)
@pytest.mark.parametrize("seed", range(3))
def test_y_is_eq_6(variant, gait, rng):
    out = make_outputs(variant, rng)
    for rho in rng.uniform(0.0, gait.T, 3):
        ref = reference(gait, rho)
        q, v, a = near_gait(gait, rng, rho)
        y = out.derivatives(ref, q, v, a)[0]
        direct = H_PAPER @ (out.H_Tp @ (q - ref.q) + out.H_Tv @ (v - ref.v))
        assert y.shape == (4,)
        assert rel_err(y, direct) < 1e-13


@pytest.mark.parametrize("variant", VARIANTS)
def test_derivative_list_shapes_and_zero_on_the_gait(variant, gait, rng):
    out = make_outputs(variant, rng)
    rho = 0.3 * gait.T
    ref = reference(gait, rho)
    ders = out.derivatives(ref, ref.q, ref.v, ref.a)
    assert len(ders) == out.relative_degree + 1
    for d in ders:
        assert d.shape == (4,)
        np.testing.assert_array_equal(d, np.zeros(4))


@pytest.mark.parametrize("variant", VARIANTS)
@pytest.mark.parametrize("seed", range(2))
def test_derivatives_follow_the_chain_rule(variant, gait, rng):
    """d/dt y^(k)(rho, q, v) along q' = v, v' = a is y^(k+1) (the list is consistent)."""
    out = make_outputs(variant, rng)
    for rho in rng.uniform(0.0, gait.T, 3):
        ref = reference(gait, rho)
        q, v, a = near_gait(gait, rng, rho)
        ders = out.derivatives(ref, q, v, a)
        jacs = out.jacobians(ref, q, v, a)
        for k in range(out.relative_degree):
            J = jacs[k]
            np.testing.assert_array_equal(J.a, np.zeros((4, 5)))  # lower derivatives do not depend on a
            dt = J.rho + J.q @ v + J.v @ a
            assert rel_err(dt, ders[k + 1]) < 1e-12


# --------------------------------------------------------------------------- Jacobians vs finite differences
@pytest.mark.parametrize("variant", VARIANTS)
@pytest.mark.parametrize("seed", range(3))
def test_jacobians_match_finite_differences(variant, gait, rng):
    out = make_outputs(variant, rng)
    for rho in off_node_phases(gait, rng, 2):
        ref = reference(gait, rho)
        q, v, a = near_gait(gait, rng, min(rho, gait.T))
        jacs = out.jacobians(ref, q, v, a)
        assert len(jacs) == out.relative_degree + 1
        for k, J in enumerate(jacs):
            assert isinstance(J, OutputJacobian)
            assert J.rho.shape == (4,) and J.q.shape == J.v.shape == J.a.shape == (4, 5)
            fd_rho = jacobian(lambda r: out.derivatives(reference(gait, r[0]), q, v, a)[k], np.array([rho]))[:, 0]
            fd_q = jacobian(lambda x: out.derivatives(ref, x, v, a)[k], q)
            fd_v = jacobian(lambda x: out.derivatives(ref, q, x, a)[k], v)
            fd_a = jacobian(lambda x: out.derivatives(ref, q, v, x)[k], a)
            assert rel_err(J.rho, fd_rho) < FD_RHO_TOL, (k, J.rho, fd_rho)
            for name, Jx, fd in (("q", J.q, fd_q), ("v", J.v, fd_v), ("a", J.a, fd_a)):
                scale = max(np.max(np.abs(fd)), 1.0)
                assert np.max(np.abs(Jx - fd)) <= FD_LINEAR_TOL * scale, (k, name)


@pytest.mark.parametrize("variant", VARIANTS)
def test_acceleration_matrix_is_the_top_jacobian(variant, gait, rng):
    out = make_outputs(variant, rng)
    ref = reference(gait, 0.2)
    q, v, a = near_gait(gait, rng, 0.2)
    Y = out.acceleration_matrix(ref, q, v)
    np.testing.assert_array_equal(Y, out.jacobians(ref, q, v, a)[-1].a)
    np.testing.assert_array_equal(Y, H_PAPER @ (out.H_Tp if out.case == 1 else out.H_Tv))
    # the generic default of the protocol gives the same matrix
    np.testing.assert_array_equal(OutputFunction.acceleration_matrix(out, ref, q, v), Y)


# --------------------------------------------------------------------------- shipped matrices and files
@pytest.mark.parametrize("case", [1, 2])
def test_default_outputs_load(case):
    out = shipped_outputs(case)
    assert out.case == case
    assert out.relative_degree == 3 - case
    assert np.linalg.cond(out.H_Tp) < 1e10
    if case == 2:
        assert np.linalg.cond(out.H_Tv) < 1e10
    assert out.name
    same = load_outputs(designs_dir() / "paper.json", case, "robust")  # Outputs.default: the robust set
    np.testing.assert_array_equal(same.H_Tp, out.H_Tp)
    np.testing.assert_array_equal(same.H_Tv, out.H_Tv)


def test_default_outputs_bad_requests():
    with pytest.raises(StateError, match="case must be 1 or 2, got 3"):
        shipped_outputs(3)
    with pytest.raises(StateError, match=r"has no design 'no-such-set' for case 1; it has: clf \(1/2\), default \(1/2\)"):
        shipped_outputs(1, which="no-such-set")


@pytest.mark.parametrize("variant", VARIANTS)
def test_dict_round_trip(variant, rng):
    out = make_outputs(variant, rng)
    d = json.loads(json.dumps(out.to_dict()))  # through JSON: plain lists and numbers only
    assert d["case"] == out.case
    back = Outputs.from_dict(d)
    assert back.case == out.case and back.relative_degree == out.relative_degree and back.name == out.name
    np.testing.assert_array_equal(back.H_Tp, out.H_Tp)
    np.testing.assert_array_equal(back.H_Tv, out.H_Tv)
    # a dict without H_Tv is Case 1
    assert Outputs.from_dict({"H_Tp": out.H_Tp.tolist()}).case == 1


def test_load_file_round_trip(tmp_path, rng):
    c1, c2 = make_outputs("case1-random", rng), make_outputs("case2-random", rng)
    path = tmp_path / "outputs.json"
    path.write_text(json.dumps({"format": "biped_oc.outputs/1", "mine": {"case1": c1.to_dict(), "case2": c2.to_dict()}}))
    for case, ref in ((1, c1), (2, c2)):
        got = load_outputs(path, case, which="mine")
        assert got.case == case
        np.testing.assert_array_equal(got.H_Tp, ref.H_Tp)
        np.testing.assert_array_equal(got.H_Tv, ref.H_Tv)


# --------------------------------------------------------------------------- transformed state, eq. (7)
def test_transformed_state_case_2(rng):
    out = make_outputs("case2-random", rng)
    q, v = rng.normal(size=5), rng.normal(size=5)
    xT = out.transformed_state(q, v)
    assert xT.shape == (10,)
    np.testing.assert_allclose(xT, np.r_[out.H_Tv @ q, out.H_Tv @ v], rtol=1e-15, atol=0)


def test_transformed_state_raises_for_case_1(rng):
    out = make_outputs("case1-random", rng)
    with pytest.raises(StateError, match=r"x_T of eq. \(7\) needs a nonsingular H_Tv \(Case 2\)"):
        out.transformed_state(np.zeros(5), np.zeros(5))
