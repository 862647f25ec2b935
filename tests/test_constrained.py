"""The physical-world extensions of the controller: the post-impact correction, the constrained
(QP) controller, the plant's World, and the monodromy of a corrected design.

Measured on this machine (pin 4.1, daqp 0.11): the constrained torque equals the IO law bit for
bit where no limit is active; where one is, it is the QP's optimum (checked against SLSQP on
the same problem to 1e-6 relative) and every limit holds to 1e-9. With a correction of 0.3 T
the monodromy's step map equals the finite-difference step map of the full simulation to
2e-7 (Case 2) and 6e-7 (Case 1) of its largest entry.
"""

from __future__ import annotations

import numpy as np
import pytest
from scipy.optimize import minimize

from biped_oc import StateError
from biped_oc.controller import ConstrainedController, Controller, blend
from biped_oc.design import ControlLimits
from biped_oc.numdiff import jacobian
from biped_oc.simulation import World, simulate
from biped_oc.stability import monodromy, step_map_jacobian_fd
from biped_oc.studies import E_Q, E_V

CASES = [1, 2]


@pytest.fixture(scope="module")
def qp(ctx):
    return {case: ctx.controller(case, "paper", controller="qp") for case in CASES}


@pytest.fixture(scope="module")
def corrected(ctx):
    return {case: ctx.controller(case, "robust", correction=0.3) for case in CASES}


@pytest.fixture(scope="module")
def regulated(ctx):
    """The robust designs with a correction of 0.3 T and the regulator (k = 3 s): both parts of c."""
    return {case: ctx.controller(case, "robust", correction=0.3, regulator=3.0) for case in CASES}


# --------------------------------------------------------------------------- the blend
def test_blend_polynomials():
    b0, b1 = blend(0.0), blend(1.0)
    np.testing.assert_allclose(b0[0, :3], [1, 0, 0], atol=1e-15)  # H0: value 1, flat start
    np.testing.assert_allclose(b0[1, :3], [0, 1, 0], atol=1e-15)  # H1: slope 1
    assert np.all(b1 == 0)  # and nothing from s = 1 on
    for s in (1 - 1e-9,):
        assert np.abs(blend(s)[:, :3]).max() < 1e-7  # C^2 at s = 1
    # the derivative columns are the derivatives
    s0 = 0.37
    fd = jacobian(lambda s: blend(s[0])[:, :3].ravel(), np.array([s0]))[:, 0].reshape(2, 3)
    np.testing.assert_allclose(fd, blend(s0)[:, 1:4], rtol=1e-8, atol=1e-9)


# --------------------------------------------------------------------------- the correction
@pytest.mark.parametrize("case", CASES)
def test_correction_starts_the_outputs_on_target(case, corrected, gait):
    """y - w(rho; c) is zero from the first instant: no K_p-sized transient (ideal world)."""
    c = corrected[case]
    q0, v0 = gait.evaluate(0.0)[:2]
    q, v = q0 + 0.3 * E_Q, v0 + 0.3 * E_V
    corr = c.correction_coefficients(q, v)
    assert corr.shape == (4 * c.relative_degree,)
    res = simulate(c, q, v, steps=1, start_tolerance=0.1, rtol=1e-10, atol=1e-11)
    assert not res.fell
    y0 = corr[:4]
    # the outputs follow the blend y0 H0 (+ dy0 rho_c H1): never a jump, zero after rho_c
    W = np.array([blend(r / c.rho_c, 0)[:, 0] for r in res.rho])
    target = W[:, :1] * y0 + (W[:, 1:] * c.rho_c * corr[4:] if case == 1 else 0.0)
    assert np.max(np.abs(res.y - target)) < 1e-5 * np.max(np.abs(y0))
    assert np.max(np.abs(res.y[res.rho > c.rho_c])) < 1e-5 * np.max(np.abs(y0))


@pytest.mark.parametrize("case", CASES)
def test_corrected_vector_field_jacobian_matches_finite_differences(case, corrected, gait, rng):
    c = corrected[case]
    rho = 0.1
    q, v = gait.evaluate(rho)[:2]
    xe = np.r_[rho, q + 0.02 * rng.normal(size=5), v + 0.1 * rng.normal(size=5), rng.normal(size=c.n_c)]
    J = c.vector_field_jacobian(xe)
    fd = jacobian(c.vector_field, xe)
    assert J.shape == (c.nx, c.nx) == (11 + c.n_c, 11 + c.n_c)
    assert np.abs(J - fd).max() < 1e-6 * max(1.0, np.abs(fd).max())


@pytest.mark.slow
@pytest.mark.parametrize("case", CASES)
@pytest.mark.parametrize("which", ["corrected", "regulated"])
def test_monodromy_with_correction_is_the_fd_step_map(case, which, corrected, request):
    """The correction's dependence on the post-impact state is in the monodromy (eq. 21 extended),
    and the speed regulator's lean with it (measured: 4.5e-7 / 1.7e-7 of the largest entry)."""
    c = request.getfixturevalue(which)[case]
    m = monodromy(c, 320)
    rtol, method = {1: (1e-11, "DOP853"), 2: (1e-10, "Radau")}[case]  # Case 1 is not stiff (poles at -200 1/s)
    DP = step_map_jacobian_fd(c, eps=1e-5, rtol=rtol, atol=rtol / 10, method=method)
    assert np.abs(DP - m.step_map).max() < 1e-5 * np.abs(DP).max()
    ev = np.sort(np.abs(np.linalg.eigvals(DP)))[::-1]
    assert np.max(np.abs(ev[:4] - np.abs(m.step_eigenvalues[:4]))) < 1e-4
    # the correction (the lean) changes the closed loop: lambda_s differs from the design's without it
    without = Controller(c.robot, c.gait, c.outputs, c.Kp) if which == "corrected" else corrected[case]
    assert abs(m.lambda_s - monodromy(without).lambda_s) > 1e-2


def test_no_correction_changes_nothing(ctx):
    """The physical design's correction (0.74 T) set to 0 is the plain IO law of its outputs and gains."""
    assert ctx.controller(2, "physical", controller="io", limits=None).n_c == 4
    b = ctx.controller(2, "physical", controller="io", limits=None, correction=0.0)
    d = ctx.design(2, "physical")  # the plain law built from the design file's own matrices and gain
    a = Controller(ctx.robot, ctx.gait.with_extension(d.extension), d.outputs(), d.Kp)
    assert b.n_c == 0 and b.nx == 11
    assert monodromy(a).lambda_s == monodromy(b).lambda_s


# --------------------------------------------------------------------------- the constrained controller
@pytest.mark.parametrize("case", CASES)
def test_equals_the_io_law_where_no_limit_is_active(case, qp, ctx, gait):
    io = ctx.controller(case, "paper")
    for rho in np.linspace(0.0, gait.T, 7):
        q, v = gait.evaluate(rho)[:2]
        a, b = io.solve(rho, q, v), qp[case].solve(rho, q, v)
        assert b.status == "io"
        assert np.array_equal(a.u, b.u) and np.array_equal(a.a, b.a)  # bit for bit


def _limits_hold(c, q, v, cl, tol=1e-9):
    F = c.robot.ground_reaction(q, v, cl.a)
    lim = c.limits
    assert np.max(np.abs(cl.u)) <= lim.torque * (1 + tol)
    assert F[1] >= lim.normal_force - tol * 100
    assert abs(F[0]) <= lim.mu * F[1] + tol * 100


@pytest.mark.parametrize("case", CASES)
@pytest.mark.parametrize("seed", range(3))
def test_active_limits_hold_and_the_torque_is_the_qp_optimum(case, qp, gait, rng):
    c = qp[case]
    rho = rng.uniform(0.05, gait.T - 0.05)
    q, v = gait.evaluate(rho)[:2]
    q, v = q + 0.05 * rng.normal(size=5), v + 0.3 * rng.normal(size=5)
    cl = c.solve(rho, q, v)
    assert cl.status.startswith("qp") and cl.status != "qp: contact soft"
    _limits_hold(c, q, v, cl)
    # the same problem by SLSQP from the IO torque: the same optimum
    ref = c.reference(rho)
    M, h = c.robot.terms(q, v)
    Y = c.outputs.acceleration_matrix(ref, q, v)
    phi0 = c.output_residual(ref, q, v, np.zeros(5))

    def residual(u):
        a = np.linalg.solve(M, np.r_[0.0, u] - h)
        return Y @ a + phi0

    def contact(u):
        a = np.linalg.solve(M, np.r_[0.0, u] - h)
        Ft, Fn = c.robot.ground_reaction(q, v, a)
        return np.array([Fn - c.limits.normal_force, c.limits.mu * Fn - Ft, c.limits.mu * Fn + Ft])

    scale = np.abs(residual(cl.u)).max() + 1.0
    sol = minimize(lambda u: np.sum((residual(u) / scale) ** 2), np.clip(cl.u, -99, 99), method="SLSQP",
                   bounds=[(-c.limits.torque, c.limits.torque)] * 4, constraints=[{"type": "ineq", "fun": contact}],
                   options={"ftol": 1e-14, "maxiter": 500})
    f_qp, f_ref = np.sum((residual(cl.u) / scale) ** 2), sol.fun
    assert f_qp <= f_ref * (1 + 1e-6) + 1e-12


@pytest.mark.parametrize("floor, status", [(400.0, "qp: normal-force margin dropped"), (None, "qp: contact soft")])
def test_impossible_contact_is_relaxed_not_raised(ctx, gait, floor, status):
    """Margins no torque within 5 N m can meet: the QP relaxes them in order and says so."""
    q, v = gait.evaluate(0.1)[:2]
    if floor is None:  # even F_n >= 0 is impossible: a robot spinning about its foot (centripetal lift)
        floor, v = 0.0, v + np.array([-12.0, 0.0, 0.0, 0.0, 0.0])
    c = ConstrainedController(ctx.robot, gait, ctx.design(2, "paper").outputs(), limits=ControlLimits(5.0, 0.6, floor))
    cl = c.solve(0.1, q, v)
    assert cl.status == status
    assert np.max(np.abs(cl.u)) <= 5.0 * (1 + 1e-12)


def test_limits_are_validated():
    with pytest.raises(StateError, match="torque limit"):
        ControlLimits(torque=0.0)
    with pytest.raises(StateError, match="limits belong to the constrained controller"):
        from biped_oc.design import Design

        Design("x", 1, np.eye(5), limits=ControlLimits())


@pytest.mark.slow
def test_the_paper_case2_design_at_kp_40000_walks_the_physical_fig2_experiment(qp):
    """The QP makes the paper's Case 2 gains physical: |u| <= 100 N m, F_n >= 20 N, |F_t/F_n| <= 0.6 <= mu."""
    from biped_oc.studies import fig2_walk

    res, summ = fig2_walk(qp[2], 1.0, 3, world="physical", start_tolerance=0.1, rtol=1e-6, atol=1e-8)
    assert not res.fell, res.fall_reason
    assert res.peak_torque <= 100.0 + 1e-9
    assert min(s.min_normal_force for s in res.steps) >= 20.0 - 1e-6
    assert max(s.max_friction_ratio for s in res.steps) <= 0.6 + 1e-9
    assert res.steps[0].constrained > 0  # the QP was needed


@pytest.mark.slow
def test_the_paper_case1_design_at_kp_40000_slips_in_the_physical_world_within_the_torque_bound(qp):
    """Case 1 at K_p = 40000 (Kd 400) asks for more than 100 N m can give inside the cone: the QP
    relaxes the contact rows (never the torque bound) and the foot slips, a reported fall. The
    physical designs (K_p and correction searched) are the cure (README, reproduce's table B)."""
    from biped_oc.studies import fig2_walk

    res, _ = fig2_walk(qp[1], 1.0, 3, world="physical", start_tolerance=0.1, rtol=1e-6, atol=1e-8)
    assert res.fell and "friction cone violated" in res.fall_reason and 0.1 < res.fall_time < 0.4
    assert np.max(np.abs(res.u)) <= 100.0 + 1e-9


# --------------------------------------------------------------------------- the world
def test_world_names_and_labels():
    assert World.ideal().name == "ideal" and "stance foot glued" in World.ideal().label()
    p = World.physical(80.0, 0.6)
    assert p.name == "physical" and p.label() == "physical world (unilateral contact, mu 0.6, |u| <= 80 N m)"
    assert World.of("physical") == World.physical() and World.of(p.to_dict()) == p
    with pytest.raises(StateError, match="world must be 'ideal', 'physical'"):
        World.of("moon")
    with pytest.raises(StateError, match="torque limit"):
        World(torque_limit=-1.0)


def test_the_ideal_controller_falls_in_the_physical_world(ctx, gait):
    q0, v0 = gait.evaluate(0.0)[:2]
    res = simulate(ctx.controller(2, "paper"), q0 + E_Q, v0 + E_V, steps=1, world="physical", start_tolerance=0.1)
    assert res.fell and ("friction" in res.fall_reason or "normal ground force" in res.fall_reason)
    assert res.settings["world"]["name"] == "physical"


@pytest.mark.parametrize("case", CASES)
@pytest.mark.parametrize("which, rtol", [("corrected", 1e-12), ("regulated", 1e-11)])
def test_the_batched_correction_is_the_correction_matrix(case, which, rtol, request, rng):
    """The right-hand side's per-step polynomial of W_c(rho) c (all stages at once) equals
    correction_matrix(rho) @ c at every phase, and a new step's c replaces the cached one
    (with the regulator: its lean's column over the whole step too)."""
    c = request.getfixturevalue(which)[case]
    T = c.gait.T
    rho = np.r_[0.0, rng.uniform(0.0, c.rho_c, 5), c.rho_c * (1 - 1e-9), c.rho_c, 0.9 * T,
                rng.uniform(0.0, c.c_end, 3), c.c_end, 1.1 * T]
    for _ in range(2):  # two steps: two correction states
        cc = rng.normal(size=c.n_c)
        want = np.array([c.correction_matrix(float(r)) @ cc for r in rho])
        got = c._correction_batch(rho, cc)
        assert np.abs(got - want).max() <= rtol * np.abs(want).max()
        assert np.all(got[rho >= c.c_end] == 0.0)


# --------------------------------------------------------------------------- the speed regulator
def test_the_lean_profile_is_a_c2_plateau(regulated):
    reg = regulated[2].regulator
    T = reg.T
    ends = reg.profile(np.array([0.0, T * 1e-6, T * (1 - 1e-6), T, 1.5 * T, -0.1]))
    assert np.abs(ends).max() < 1e-2  # value, slope and curvature vanish at both ends (b'' ~ 9e3 (1 - s)), and outside
    assert np.all(ends[[0, 3, 4, 5]] == 0.0)
    assert reg.profile(0.5 * T)[0] == pytest.approx(1.0, abs=1e-12)
    assert reg.profile(0.25 * T)[0] > 0.8  # a plateau: 0.82 a quarter of the way
    rho = np.array([0.2 * T])
    for shift in (0, 1):  # each column is the rho-derivative of the one before
        fd = jacobian(lambda r: reg.profile(r, shift)[0, :2], rho)[:, 0]
        np.testing.assert_allclose(fd, reg.profile(rho, shift)[0, 1:], rtol=1e-7)


def test_the_lean_is_zero_on_the_orbit_forward_when_slow_and_clipped(regulated, gait):
    from biped_oc.controller import LEAN_LIMIT

    reg = regulated[2].regulator
    q0, v0 = gait.evaluate(0.0)[:2]
    assert abs(reg.lean(q0, v0)) < 1e-12
    assert reg.lean(q0, 0.95 * v0) > 0 > reg.lean(q0, 1.05 * v0)  # slow: lean forward
    assert reg.lean(q0, 0.2 * v0) == LEAN_LIMIT and reg.lean(q0, 3.0 * v0) == -LEAN_LIMIT
    assert not reg.lean_jacobian(q0, 0.2 * v0).any()  # clipped: no dependence
    x = np.r_[q0 + 0.01, 0.97 * v0]
    fd = jacobian(lambda z: np.array([reg.lean(z[:5], z[5:])]), x)[0]
    np.testing.assert_allclose(reg.lean_jacobian(x[:5], x[5:]), fd, rtol=1e-7, atol=1e-9)


@pytest.mark.parametrize("case", CASES)
def test_the_regulated_correction_state_and_its_jacobians(case, regulated, gait, rng):
    """c = (blend part, lean): its Jacobian and the closed loop's against finite differences."""
    c = regulated[case]
    assert c.n_c == 4 * c.relative_degree + 1 and c.c_end == c.gait.T
    q, v = gait.evaluate(0.0)[:2]
    x = np.r_[q + 0.01 * rng.normal(size=5), v + 0.05 * rng.normal(size=5)]
    fd = jacobian(lambda z: c.correction_coefficients(z[:5], z[5:]), x)
    assert np.abs(c.correction_jacobian(x[:5], x[5:]) - fd).max() < 1e-7 * max(1.0, np.abs(fd).max())
    rho = 0.3
    q, v = gait.evaluate(rho)[:2]
    xe = np.r_[rho, q + 0.02 * rng.normal(size=5), v + 0.1 * rng.normal(size=5), 0.1 * rng.normal(size=c.n_c)]
    fd = jacobian(c.vector_field, xe)
    assert np.abs(c.vector_field_jacobian(xe) - fd).max() < 1e-6 * max(1.0, np.abs(fd).max())


@pytest.mark.parametrize("case", CASES)
def test_the_lean_offsets_the_stance_hip_reference(case, regulated, gait):
    """After the blend (rho > rho_c) the outputs are the lean's offset of the reference exactly:
    y = delta (Y_p d b + Y_v d b') (Case 2), delta Y_p d b (Case 1); ideal world, a slow start."""
    from biped_oc.controller import LEAN_DIRECTION

    c = regulated[case]
    q0, v0 = gait.evaluate(0.0)[:2]
    res = simulate(c, q0, 0.97 * v0, steps=1, start_tolerance=0.1, rtol=1e-10, atol=1e-11)
    assert not res.fell
    delta = c.correction_coefficients(q0, 0.97 * v0)[-1]
    assert delta > 0.01
    late = (res.rho > c.rho_c) & (res.step == 0)
    b = c.regulator.profile(res.rho[late])
    o = c.outputs
    want = delta * (np.outer(b[:, 0], o.Yp @ LEAN_DIRECTION)
                    + (np.outer(b[:, 1], o.Yv @ LEAN_DIRECTION) if case == 2 else 0.0))
    assert np.abs(want).max() > 1e-3
    assert np.abs(res.y[late] - want).max() < 1e-5 * np.abs(want).max()


def test_a_regulated_controller_goes_through_pickle(regulated, gait, rng):
    """Workers get the controller with every task: the regulator (its nominal rate and G) comes along."""
    import pickle

    c = regulated[2]
    back = pickle.loads(pickle.dumps(c))
    q, v = gait.evaluate(0.2)[:2]
    xe = np.r_[0.2, q, 0.98 * v, rng.normal(size=c.n_c)]
    np.testing.assert_array_equal(back.vector_field(xe), c.vector_field(xe))
    q0, v0 = gait.evaluate(0.0)[:2]
    assert back.regulator.lean(q0, 0.95 * v0) == c.regulator.lean(q0, 0.95 * v0) > 0


def test_the_regulator_is_validated(ctx):
    from biped_oc.design import Design

    with pytest.raises(StateError, match="regulator"):
        ctx.controller(2, "robust", regulator=-1.0)
    with pytest.raises(StateError, match="regulator"):
        Design("x", 1, np.eye(5), regulator=float("nan"))
    with pytest.raises(StateError, match="speed regulator works with the time phase"):
        ctx.controller(2, "robust", regulator=1.0, phase="state")
    d = ctx.design(2, "robust")
    assert "regulator" not in d.to_dict()  # the paper's controller: files unchanged
    back = Design.from_dict(d.with_(regulator=2.5).to_dict())
    assert back.regulator == 2.5 and "regulator" not in back.record


@pytest.mark.slow
def test_the_backward_push_limit_is_the_gaits_not_the_motors_or_the_ground(capsys):
    """apps/ramp_limits.py: the physical Case 2 design falls on the backward-push ramp at the
    same force with the design's limits, with ten times the torque and friction 5, and in the
    ideal world (README, table C)."""
    from test_controller import load_app

    assert load_app("ramp_limits").main(["--design", "physical", "--case", "2", "--kind", "force", "--rate", "-0.5"]) == 0
    lines = [ln for ln in capsys.readouterr().out.splitlines() if "falls at" in ln]
    values = {ln.split("falls at")[1].split()[0] for ln in lines}
    assert len(lines) == 3 and len(values) == 1, lines
    assert float(values.pop()) == -7.5  # README, table C (the ramp's resolution: 0.5 N)
