"""The state phase tau(q): the gait re-expressed, its error Jacobians, the controller and the
monodromy on it.

Measured on this machine: the tau form of the shipped gait closes to 3.8e-12 (the rho form to
3.1e-12); on the gait the tracking errors are 1e-15 (e), 1e-12 (de) and 3e-8 (dde, the tau
table's second derivative); the state-phase monodromy's step map equals the FD step map of
the full simulation to 4e-6 (Case 1) and 3e-7 (Case 2) of its largest entry.
"""

from __future__ import annotations

import numpy as np
import pytest

from biped_oc import StateError
from biped_oc.controller import Controller
from biped_oc.gait import EXTENSIONS
from biped_oc.numdiff import jacobian
from biped_oc.phase import StatePhase, state_phase
from biped_oc.simulation import simulate
from biped_oc.stability import monodromy, step_map_jacobian_fd

CASES = [1, 2]


@pytest.fixture(scope="module")
def held(gait):
    return gait.with_extension("hold")


@pytest.fixture(scope="module")
def phase(held):
    return state_phase(held)


@pytest.fixture(scope="module")
def state_ctrl(ctx):
    return {case: ctx.controller(case, "robust", phase="state", extension="hold") for case in CASES}


def test_tau_is_0_and_1_at_the_ends_and_increases(phase, held):
    assert phase.tau(held.evaluate(0.0)[0]) == pytest.approx(0.0, abs=1e-14)
    assert phase.tau(held.evaluate(held.T)[0]) == pytest.approx(1.0, abs=1e-14)
    taus = [phase.tau(q) for q in held.evaluate(np.linspace(0.0, held.rho_max, 300))[0]]
    assert np.all(np.diff(taus) > 0) and phase.tau_max > 1.2


def test_theta_is_the_hip_angle(phase, robot, rng):
    for _ in range(5):
        q = rng.uniform(-0.5, 0.5, 5)
        hip = robot.points(q)["hip"]
        assert phase.theta(q) == pytest.approx(np.arctan2(hip[0], hip[1]), abs=1e-14)


def test_tau_derivatives_match_finite_differences(phase, rng):
    q = rng.uniform(-0.4, 0.4, 5)
    tau, tq, t11, t111 = phase.tau_derivatives(q)
    np.testing.assert_allclose(tq, jacobian(phase.tau, q), rtol=1e-8, atol=1e-10)
    d1 = lambda x: phase.tau_derivatives(x)[1][1]  # noqa: E731
    assert t11 == pytest.approx(jacobian(d1, q)[1], rel=1e-6, abs=1e-9)
    d2 = lambda x: phase.tau_derivatives(x)[2]  # noqa: E731
    assert t111 == pytest.approx(jacobian(d2, q)[1], rel=1e-6, abs=1e-9)


def test_the_orbit_is_the_same_set_and_periodic_in_tau_form(phase, held):
    assert np.max(np.abs(phase.periodicity_residual())) < 1e-9
    for rho in np.linspace(0.0, held.T, 13):
        q, v, a = held.evaluate(rho)
        e, de, P, c, *_ = phase.errors(q, v)
        assert np.max(np.abs(e)) < 1e-12 and np.max(np.abs(de)) < 1e-9
        assert np.max(np.abs(P @ a - c)) < 1e-6 * max(1.0, np.max(np.abs(a)))


def test_error_jacobians_match_finite_differences(phase, held, rng):
    q, v, a = held.evaluate(0.31)
    q, v, a = q + 0.02 * rng.normal(size=5), v + 0.2 * rng.normal(size=5), a + rng.normal(size=5)

    def errs(x):
        e, de, P, c, *_ = phase.errors(x[:5], x[5:10])
        return np.r_[e, de, P @ x[10:] - c]

    fd = jacobian(errs, np.r_[q, v, a], 1e-6)
    an = np.block([list(blk) for blk in phase.error_jacobians(q, v, a)])
    assert np.max(np.abs(an - fd)) < 1e-6 * np.max(np.abs(fd))


def test_batched_error_jacobians_are_the_pointwise_ones_and_kept_for_the_same_states(phase, held, rng):
    """The monodromy's grid asks for the same states with every candidate output function: the
    batch is computed once per set of states (and holds each point's, stacked in its layout)."""
    q, v, a = held.evaluate(np.linspace(0.0, held.T, 7))
    a = a + rng.normal(size=a.shape)
    E = phase.error_jacobians_batch(q, v, a)
    assert E.shape == (3, 3, 7, 5, 5) and not E.flags.writeable
    for i in range(7):
        one = phase.error_jacobians(q[i], v[i], a[i])
        assert all(np.array_equal(E[m, k, i], one[m][k]) for m in range(3) for k in range(3))
    assert phase.error_jacobians_batch(q.copy(), v.copy(), a.copy()) is E
    other = phase.error_jacobians_batch(q, v, a + 1.0)
    assert other is not E and not np.array_equal(other[2, 0], E[2, 0])
    assert phase.error_jacobians_batch(q, v, a) is E  # a few sets of states are kept (grids side by side)


def test_the_state_phase_has_no_batched_closed_loop(state_ctrl, held):
    """The simulation's batched samples are the time phase's law: a state-phase controller refuses."""
    q, v = held.evaluate(np.array([0.1, 0.2]))[:2]
    with pytest.raises(StateError, match="no batched law"):
        state_ctrl[2].closed_loop_batch(np.array([0.1, 0.2]), q, v, None)


def test_the_state_phase_residual_jacobian_batch_is_the_pointwise_one(state_ctrl, held):
    """The batched partials of Phi (the monodromy's) equal one state's at a time."""
    from biped_oc.outputs import Reference

    for c in state_ctrl.values():
        rho = np.linspace(0.0, held.T, 5)
        q, v, a, j = held.evaluate(rho, order=3)
        batch = c.output_residual_jacobian_batch(Reference(rho, q, v, a, j), q, v, a)
        for i in range(5):
            one = c._residual_jacobian_at(float(rho[i]), q[i], v[i], a[i])
            assert all(np.array_equal(b[i], o) for b, o in zip(batch, one))


def test_below_zero_and_beyond_the_table_the_reference_is_defined(phase):
    """The Taylor cubic below tau = 0 continues q_d, q_d', q_d'' (C^2); beyond the table: finite."""
    below, above = phase.reference(-1e-9), phase.reference(0.0)
    for k in range(3):  # a step of 1e-9 changes each by about 1e-9 times the next derivative
        assert np.max(np.abs(below[k] - above[k])) < 2e-9 * np.max(np.abs(above[k + 1]))
    assert np.all(np.isfinite(phase.reference(phase.tau_max + 1.0)))


@pytest.mark.parametrize("case", CASES)
def test_relative_degree_and_decoupling_matrix(case, state_ctrl, held):
    """The imposed dynamics are affine in the acceleration with the matrix Y P (Case 2: relative
    degree 1 — the outputs depend on v; Case 1: relative degree 2): checked numerically."""
    c = state_ctrl[case]
    q, v, a = held.evaluate(0.2)
    q, v = q + 0.01, v - 0.05
    M, h, Y, phi0 = c._io_terms(0.2, q, v, None)[:4]
    e, de, P, cc, *_ = c._state.errors(q, v)

    def residual(acc):
        return phi0 + Y @ acc  # Phi(a)

    # Phi from the errors directly
    C0, C1, C2 = c._C
    for acc in (np.zeros(5), np.ones(5), np.arange(5.0)):
        assert np.allclose(residual(acc), C0 @ e + C1 @ de + C2 @ (P @ acc - cc), rtol=1e-12, atol=1e-9)
    W = c.outputs.error_weights()
    y_of = lambda vv: sum(W[0][m] @ x for m, x in enumerate(c._state.errors(q, vv)[:2]))  # noqa: E731
    if case == 2:
        assert np.abs(jacobian(y_of, v)).max() > 1e-3  # y depends on v: relative degree 1
    else:
        assert np.abs(jacobian(y_of, v)).max() < 1e-12  # y does not: relative degree 2
    D = Y @ np.linalg.solve(M, np.vstack([np.zeros((1, 4)), np.eye(4)]))
    assert np.linalg.cond(D) < 1e4 and np.allclose(Y, C2 @ P)


@pytest.mark.parametrize("case", CASES)
def test_on_the_orbit_the_state_phase_is_the_time_phase(case, state_ctrl, ctx, held):
    ct = ctx.controller(case, "robust")
    for rho in (0.0, 0.2, 0.5):
        q, v = held.evaluate(rho)[:2]
        a, b = state_ctrl[case].solve(rho, q, v), ct.solve(rho, q, v)
        assert np.max(np.abs(a.u - b.u)) < 1e-7 * max(1.0, np.max(np.abs(b.u)))
        assert np.max(np.abs(a.y)) < 1e-10


@pytest.mark.parametrize("case", CASES)
def test_vector_field_jacobian_matches_finite_differences(case, state_ctrl, held):
    c = state_ctrl[case]
    q, v = held.evaluate(0.25)[:2]
    xe = np.r_[0.25, q + 0.01, v - 0.05]
    J = c.vector_field_jacobian(xe)
    assert np.all(J[:, 0] == 0)  # the closed loop does not depend on rho
    assert np.max(np.abs(J - jacobian(c.vector_field, xe))) < 1e-7 * np.max(np.abs(J))


@pytest.mark.parametrize("case", CASES)
def test_walks_the_orbit(case, state_ctrl, held):
    q0, v0 = held.evaluate(0.0)[:2]
    res = simulate(state_ctrl[case], q0, v0, steps=2)
    assert not res.fell
    assert all(abs(s.duration - held.T) < 1e-8 for s in res.steps)
    assert np.max(np.abs(res.post_impact_states() - np.r_[q0, v0])) < 1e-6


@pytest.mark.slow
@pytest.mark.parametrize("case", CASES)
def test_state_phase_monodromy_is_the_fd_step_map(case, state_ctrl):
    c = state_ctrl[case]
    m = monodromy(c, 320)
    rtol, method = {1: (1e-11, "DOP853"), 2: (1e-10, "Radau5")}[case]
    DP = step_map_jacobian_fd(c, eps=1e-5, rtol=rtol, atol=rtol / 10, method=method)
    assert np.abs(DP - m.step_map).max() < 1e-4 * np.abs(DP).max()
    ev = np.sort(np.abs(np.linalg.eigvals(DP)))[::-1]
    assert np.max(np.abs(ev[:3] - np.abs(m.step_eigenvalues[:3]))) < 1e-4
    assert m.stable


def test_lambda_s_of_the_state_phase_does_not_depend_on_the_outputs(state_ctrl, ctx, held):
    """With the state phase, zeroing four outputs leaves the gait's own hybrid zero dynamics (the
    curve q = q_d(tau) for any nonsingular outputs): the slowest eigenvalue is the gait's."""
    lams = [monodromy(state_ctrl[case]).lambda_s for case in CASES]
    lams.append(monodromy(ctx.controller(1, "paper", phase="state", extension="hold")).lambda_s)
    assert max(lams) - min(lams) < 1e-6


def test_user_outputs_need_the_time_phase(robot, gait):
    from biped_oc.outputs import OutputFunction

    class Mine(OutputFunction):
        relative_degree = 2

        def derivatives(self, ref, q, v, a):
            return [q[1:] - ref.q[1:]] * 3

        def jacobians(self, ref, q, v, a):
            raise NotImplementedError

    with pytest.raises(StateError, match="the state phase needs outputs linear in the tracking errors"):
        Controller(robot, gait, Mine(), phase="state")


def test_a_gait_whose_hip_does_not_advance_is_refused(gait, monkeypatch):
    from biped_oc.exceptions import GaitError

    from biped_oc.phase import HipAngle

    forward = HipAngle.rate
    monkeypatch.setattr(HipAngle, "rate", lambda self, q, v: -forward(self, q, v))  # as if it moved back
    with pytest.raises(GaitError, match="does not increase along the gait"):
        StatePhase(gait)


@pytest.mark.parametrize("robot_name", ["paper", "rabbit"])
def test_the_extension_never_changes_the_state_phase_monodromy(robot_name):
    """The nominal orbit lands at tau = 1 and never uses the reference beyond it, so "hold" and
    "polynomial" give the same monodromy. RABBIT's hold extension joins its gait with a third
    derivative 7e3 rad/s^3 away (the paper robot's: ~0): evaluated on the extension's side at the
    landing, its monodromy lost the flow's unit eigenvalue (distance 0.21; LANDING_TOL)."""
    from biped_oc.context import Context
    from biped_oc.robots import load_robot

    ctx = Context.load(load_robot(robot_name))
    lams = []
    for ext in EXTENSIONS:
        m = monodromy(ctx.controller(1, "robust", phase="state", extension=ext, Kp=400.0))
        assert m.unit_distance < 1e-6 and m.stable, ext
        lams.append(m.lambda_s)
    assert abs(lams[0] - lams[1]) < 1e-8


@pytest.mark.parametrize("T", [None, 0.5833384333333334, 0.5833335333333334])
def test_the_landing_node_takes_each_sides_own_jerk_whatever_T_rounds_to(T, held):
    """The hold extension joins the step at tau = 1 with another jerk (~100 rad/s^3 here). The
    table's node there must take the step's own limit on the left and the extension's on the
    right for any T, not whichever side T / h happens to round to (two such T: the review's)."""
    import dataclasses

    from biped_oc.gait import Gait

    g = held.with_extension("polynomial")
    p = dataclasses.replace(g.params, T=T or g.T)
    poly = state_phase(Gait(g.robot, p, g.info, "polynomial"))
    hold = state_phase(poly.gait.with_extension("hold"))
    left, right = hold.derivatives_at_rho(p.T, "left"), hold.derivatives_at_rho(p.T, "right")
    assert np.abs(right[3] - left[3]).max() > 10.0  # a real jump
    np.testing.assert_allclose(hold.reference(1.0), poly.reference(1.0), rtol=1e-10, atol=1e-10)
    np.testing.assert_allclose(hold.reference(1.0 + 1e-9)[3], right[3], rtol=0, atol=1e-4)


@pytest.mark.parametrize("robot_name", ["paper", "rabbit"])
def test_the_table_is_exact_beyond_the_landing_up_to_its_end(robot_name):
    """Late steps (tau > 1) use the extension re-expressed by tau: its smooth stop ends between
    two nodes with another jerk (the table splits that interval there), and the table ends on a
    whole interval. Against the gait's own derivatives at the matching rho: q_d'' within 1e-8."""
    from biped_oc.context import Context

    P = state_phase(Context.load(robot_name).gait.with_extension("hold"))
    assert P._split is not None and 1.0 < P._split[1] < P.tau_end <= P.tau_max
    ts = P._split[1]
    for tau, side in [(ts - 1e-4, "left"), (ts - 1e-7, "left"), (ts + 1e-7, "right"), (ts + 1e-4, "right"),
                      (1.05, None), (P.tau_end - 1e-4, None), (P.tau_end, None)]:
        exact = P.derivatives_at_rho(P._rho(tau), side)
        err = np.abs(P.reference(tau) - exact).max(axis=1)
        assert err[0] < 1e-12 and err[1] < 1e-10 and err[2] < 1e-8 and err[3] < 1e-4, (tau, err)
