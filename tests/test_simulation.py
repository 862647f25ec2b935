"""Hybrid closed-loop simulation: gait reproduction, eq. (15) within a step, events,
disturbances, falls, input checks, torque saturation and result files.

Every simulation here is 1-3 steps at rtol = 1e-8 (one step costs ~0.5-1 s), except
the unstable design, which walks until it falls (5 steps, ~3 s).

Measured on this machine (pin 4.1.0, scipy 1.17, Radau, rtol 1e-8, atol 1e-9):

* zero initial error: max |y| 2e-11 (Case 1), 9e-10 (Case 2), bound 1e-8; step
  durations within 2.1e-10 of T (the second step inherits the first impact's 1e-9
  state error), bound 1e-9; post-impact states within 1.1e-9 (q) and 1.6e-8 (v, with
  |v| up to 14 rad/s) of the gait's initial state, bound ``1e-8 (1 + |x|)``, the
  integrator's own error control.
* within a step from 0.1 x the Fig. 2 errors, the dense y(t) against the solution of
  the imposed linear output dynamics: max error relative to |y(0)| 2.4e-9 (Case 2,
  ``exp(-K_p t) y(0)``) and 1.1e-9 (Case 1, critically damped), bound 1e-7. The
  integrator keeps the local state error near ``atol + rtol |x| ~ 1e-8``; y combines
  the state with coefficients up to ~20 and |y(0)| is 0.014-0.3, so errors of up to a
  few 1e-8 relative are what the tolerances allow: 1e-7 is the allowance, not a fit.
* landing time and pre-impact state against rtol = 1e-11: 2.4e-12 s and 1.4e-9
  (velocities), bounds 1e-8 s and 1e-7.

Disturbances: the default gait is fragile to pushes under this controller. A constant
push of +-20 N (or +-2 N) makes it fall within the first two steps (swing-foot scuff,
A2 or friction violations, with or without ground checks), so the push test uses
+-0.5 N without ground checks (the paper's idealization): three steps are completed
and the speed changes by ~1 %.
"""

from __future__ import annotations

import re
import time

import numpy as np
import pytest

from biped_oc import R, StateError
from biped_oc.controller import Controller
from biped_oc.design import shipped_outputs
from biped_oc.outputs import Outputs
from biped_oc.simulation import SimulationResult, StepRecord, World, load_result, simulate

CASES = [1, 2]
#: Fig. 2 initial errors q(0+) - q_d(0+) [rad] and dq(0+) - dq_d(0+) [rad/s].
FIG2_E = np.array([-0.08, 0.15, -0.09, -0.1, 0.09])
FIG2_DE = np.array([0.1, -0.15, -0.2, 0.2, 0.2])

FALL_REASONS = r"scuffed|hip too low|normal ground force|friction cone|A2 violated|no landing|controller failed|integrator failed"


# --------------------------------------------------------------------------- fixtures (each simulation runs once)
@pytest.fixture(scope="module")
def controllers(robot, gait):
    return {case: Controller(robot, gait, shipped_outputs(case)) for case in CASES}


@pytest.fixture(scope="module")
def x_d0(gait):
    q0, v0, _ = gait.evaluate(0.0)
    return q0, v0


@pytest.fixture(scope="module")
def zero_error(controllers, x_d0):
    """Two steps from the gait's own initial state, each case."""
    return {case: simulate(controllers[case], *x_d0, steps=2) for case in CASES}


@pytest.fixture(scope="module")
def small_error(controllers, x_d0):
    """One step from 0.1 x the Fig. 2 errors without ground checks, each case."""
    q0, v0 = x_d0
    return {case: simulate(controllers[case], q0 + 0.1 * FIG2_E, v0 + 0.1 * FIG2_DE, steps=1)
            for case in CASES}


# --------------------------------------------------------------------------- zero error: the gait is reproduced
@pytest.mark.parametrize("case", CASES)
def test_zero_error_reproduces_the_gait(case, zero_error, gait, x_d0):
    res = zero_error[case]
    q0, v0 = x_d0
    assert not res.fell and res.fall_reason is None and res.fall_time is None
    assert len(res.steps) == 2
    assert np.max(np.abs(res.y)) < 1e-8
    for s in res.steps:
        assert abs(s.duration - gait.T) < 1e-9
        np.testing.assert_allclose(s.q_plus, q0, rtol=1e-8, atol=1e-8)
        np.testing.assert_allclose(s.v_plus, v0, rtol=1e-8, atol=1e-8)
        assert s.step_length == pytest.approx(gait.step_length(), abs=1e-8)
        assert s.speed == pytest.approx(gait.speed(), abs=1e-8)
    # the dense torque is the gait's feed-forward torque, up to K_p (4e4) times the
    # ~1e-9 state error the integrator leaves (measured 1.2e-5 N m; bound K_p * 1e-8)
    u_d = gait.torque(res.rho)
    assert np.max(np.abs(res.u - u_d)) < 4e4 * 1e-8


@pytest.mark.parametrize("case", CASES)
def test_result_fields_and_shapes(case, zero_error, robot, controllers):
    res = zero_error[case]
    assert isinstance(res, SimulationResult)
    n = res.t.size
    assert n > 100
    for name, shape in (("t", (n,)), ("rho", (n,)), ("step", (n,)), ("q", (n, 5)), ("v", (n, 5)), ("u", (n, 4)),
                        ("y", (n, 4)), ("stance_foot", (n, 2)), ("slope", (n,))):
        assert getattr(res, name).shape == shape, name
    assert res.step.dtype.kind == "i"
    assert set(res.step.tolist()) == {0, 1}
    # time increases; the only repeated time is the landing (pre- and post-impact samples)
    dt = np.diff(res.t)
    assert np.all(dt >= 0)
    np.testing.assert_array_equal(np.flatnonzero(dt == 0), np.flatnonzero(np.diff(res.step)))
    assert res.t[np.flatnonzero(np.diff(res.step))[0]] == res.steps[0].t_impact
    assert np.all(res.rho >= 0)
    np.testing.assert_array_equal(res.slope, 0.0)
    starts = np.array([s.t_start for s in res.steps])
    np.testing.assert_allclose(res.t, starts[res.step] + res.rho, rtol=0, atol=1e-12)
    assert res.speeds().shape == (2,)
    assert res.post_impact_states().shape == (2, 10)
    assert res.peak_torque == pytest.approx(max(s.peak_torque for s in res.steps))
    assert res.settings["steps"] == 2 and res.settings["rtol"] == 2e-7 and res.settings["outputs"]["case"] == case
    assert res.settings["gait"] == controllers[case].gait.digest()
    # step records
    s0, s1 = res.steps
    assert isinstance(s0, StepRecord) and (s0.index, s1.index) == (0, 1)
    assert s0.t_start == 0.0 and s1.t_start == s0.t_impact
    assert s0.duration == pytest.approx(s0.t_impact - s0.t_start, abs=1e-15)
    for s in res.steps:
        for name in ("q_minus", "v_minus", "q_plus", "v_plus"):
            assert getattr(s, name).shape == (5,)
        assert s.impulse.shape == (2,) and s.impulse[1] > 0
        assert s.stance_foot.shape == (2,)
    np.testing.assert_array_equal(s0.stance_foot, [0.0, 0.0])
    np.testing.assert_allclose(s1.stance_foot, robot.points(s0.q_minus)["swing_foot"], atol=1e-15)
    np.testing.assert_array_equal(res.stance_foot[res.step == 1], np.tile(s1.stance_foot, (np.sum(res.step == 1), 1)))
    # dense samples are consistent with the controller
    c = controllers[case]
    for i in np.linspace(0, n - 1, 5).astype(int):
        cl = c.solve(res.rho[i], res.q[i], res.v[i])
        np.testing.assert_allclose(res.u[i], cl.u, rtol=1e-12, atol=1e-9)
        np.testing.assert_allclose(res.y[i], cl.y, rtol=1e-12, atol=1e-15)


@pytest.mark.parametrize("case", CASES)
def test_landing_event_and_reset_residuals(case, zero_error, robot):
    """At each landing the swing foot is on the ground (eq. 2), descending, ahead; then the reset map."""
    for s in zero_error[case].steps:
        x, h, dx, dh = robot.swing_foot_ground(s.q_minus, s.v_minus)
        assert abs(h) < 1e-10
        assert dh < 0 and x > 0
        imp = robot.impact(s.q_minus, s.v_minus)
        np.testing.assert_array_equal(s.q_plus, R @ s.q_minus)
        np.testing.assert_allclose(s.v_plus, imp.v, rtol=1e-14, atol=1e-13)
        np.testing.assert_allclose(s.impulse, imp.impulse, rtol=1e-14, atol=1e-13)


# --------------------------------------------------------------------------- eq. (15) within a step
@pytest.mark.parametrize("case", CASES)
def test_outputs_follow_the_imposed_linear_dynamics(case, small_error, controllers, x_d0):
    res = small_error[case]
    c = controllers[case]
    assert not res.fell and len(res.steps) == 1
    t, y = res.t, res.y
    q0, v0 = x_d0
    cl0 = c.solve(0.0, q0 + 0.1 * FIG2_E, v0 + 0.1 * FIG2_DE)
    y0 = cl0.y
    # (to rounding: the samples' outputs come from the linear law's table product, solve's from
    # the outputs' derivatives of the reference; measured 2e-14 apart)
    np.testing.assert_allclose(y[0], y0, rtol=1e-12, atol=0)
    assert np.max(np.abs(y0)) > 1e-2  # a real initial output error
    if case == 2:  # eq. (15): dy/dt = -K_p y
        expected = np.exp(-c.Kp * t[:, None]) * y0
    else:  # d2y + K_d dy + K_p y = 0 with K_d = 2 sqrt(K_p): double pole at -s
        s = np.sqrt(c.Kp)
        expected = (y0 + (cl0.dy + s * y0) * t[:, None]) * np.exp(-s * t[:, None])
    err = np.max(np.abs(y - expected)) / np.max(np.abs(y0))
    assert err < 1e-7
    # the decay is actually resolved: samples in the transient, not only after it
    assert np.sum(np.max(np.abs(expected), axis=1) > 1e-3 * np.max(np.abs(y0))) >= 10


@pytest.mark.parametrize("case", CASES)
def test_event_times_agree_with_a_finer_integration(case, small_error, controllers, x_d0):
    q0, v0 = x_d0
    fine = simulate(controllers[case], q0 + 0.1 * FIG2_E, v0 + 0.1 * FIG2_DE, steps=1,
                    rtol=1e-11, atol=1e-12)
    a, b = small_error[case].steps[0], fine.steps[0]
    assert abs(a.t_impact - b.t_impact) < 1e-8
    np.testing.assert_allclose(a.q_minus, b.q_minus, rtol=0, atol=1e-8)
    np.testing.assert_allclose(a.v_minus, b.v_minus, rtol=0, atol=1e-7)


# --------------------------------------------------------------------------- disturbances
def test_push_changes_the_walking_speed(controllers, zero_error, x_d0, gait):
    c = controllers[2]
    v_free = np.mean(zero_error[2].speeds())
    assert v_free == pytest.approx(gait.speed(), abs=1e-8)
    fwd = simulate(c, *x_d0, steps=3, force=0.5)
    back = simulate(c, *x_d0, steps=3, force=lambda k: -0.5)
    for res, F in ((fwd, 0.5), (back, -0.5)):
        assert not res.fell, res.fall_reason
        assert len(res.steps) == 3
        assert all(s.force == F for s in res.steps)
    assert np.mean(fwd.speeds()) > v_free + 1e-3
    assert np.mean(back.speeds()) < v_free - 1e-3
    assert fwd.settings["force"] == 0.5 and back.settings["force"] is None  # a schedule is not stored
    assert c.robot.force == 0.0  # the controller's model does not know the push


def test_slope_schedule_is_honoured(controllers, x_d0, robot):
    calls = []

    def slope(k):
        calls.append(k)
        return (0.0, 0.002)[k]

    res = simulate(controllers[2], *x_d0, steps=2, slope=slope)
    assert not res.fell, res.fall_reason
    assert sorted(set(calls)) == [0, 1]
    assert [s.slope for s in res.steps] == [0.0, 0.002]
    np.testing.assert_array_equal(res.slope, np.where(res.step == 1, 0.002, 0.0))
    # the second landing is on the sloped ground, not on level ground
    s = res.steps[1]
    slope_plant = robot.with_environment(slope=0.002)
    assert abs(slope_plant.swing_foot_ground(s.q_minus, s.v_minus)[1]) < 1e-10
    assert abs(robot.swing_foot_height(s.q_minus)) > 1e-4
    assert s.step_length == pytest.approx(slope_plant.swing_foot_ground(s.q_minus, s.v_minus)[0], abs=1e-14)


# --------------------------------------------------------------------------- falls are results, not exceptions
def test_fig2_errors_with_ground_checks_fall_at_once(controllers, x_d0):
    """The paper's controller in a world with unilateral contact: the K_p spike lifts the foot."""
    q0, v0 = x_d0
    res = simulate(controllers[2], q0 + FIG2_E, v0 + FIG2_DE, steps=2, world=World(contact=True))
    assert res.fell
    assert res.fall_reason and ("friction" in res.fall_reason or "normal ground force" in res.fall_reason)
    assert res.fall_time == pytest.approx(0.0, abs=1e-3)
    assert res.steps == []
    assert res.t.size >= 1 and np.all(res.t <= res.fall_time + 1e-12)
    assert res.peak_torque > 1e3  # the initial torque spike of the relative-degree-1 law


def test_huge_backward_push_falls_with_a_reason(controllers, x_d0, robot, gait):
    res = simulate(controllers[2], *x_d0, steps=3, force=-400.0)
    assert res.fell
    assert isinstance(res.fall_reason, str)
    assert re.search(FALL_REASONS, res.fall_reason)
    assert 0.0 < res.fall_time < gait.T
    assert res.steps == []
    if "scuffed" in res.fall_reason:  # the last sample is the scuff event: foot on the ground, behind
        x, h, _, _ = robot.swing_foot_ground(res.q[-1], res.v[-1])
        assert abs(h) < 1e-9 and x < 0
        assert res.t[-1] == pytest.approx(res.fall_time, abs=1e-12)


def test_unstable_design_diverges_and_falls_where_the_stable_one_converges(robot, gait, controllers, x_d0):
    """Outputs(eye(5)) (lambda ~ 3.7) vs the shipped Case 1 matrices (lambda_s ~ 0.29), same start."""
    q0, v0 = x_d0
    x0 = np.r_[q0, v0]
    start = (q0 + 0.01 * FIG2_E, v0 + 0.01 * FIG2_DE)
    t0 = time.perf_counter()
    bad = simulate(Controller(robot, gait, Outputs(np.eye(5))), *start, steps=10)
    elapsed = time.perf_counter() - t0
    if elapsed > 20.0:  # pragma: no cover - only on a very slow machine
        pytest.skip(f"unstable-design run took {elapsed:.0f} s")
    assert bad.fell and bad.fall_reason
    assert 2 <= len(bad.steps) < 10
    dev_bad = np.max(np.abs(bad.post_impact_states() - x0), axis=1)
    assert np.all(dev_bad[1:3] / dev_bad[:2] > 2.0)  # grows ~3.7x per step
    good = simulate(controllers[1], *start, steps=3)
    assert not good.fell, good.fall_reason
    dev_good = np.max(np.abs(good.post_impact_states() - x0), axis=1)
    assert np.all(np.diff(dev_good) < 0) and dev_good[-1] < 0.5 * dev_good[0]


# --------------------------------------------------------------------------- input checks
def test_initial_state_under_the_ground_raises(controllers, x_d0):
    q0, v0 = x_d0
    knee_down = q0.copy()
    knee_down[0] = 2.0  # stance shin rotated past horizontal: the knee is under the ground
    with pytest.raises(StateError, match="initial state is under the ground: stance_knee"):
        simulate(controllers[2], knee_down, v0, steps=1)
    foot_down = q0.copy()
    foot_down[4] -= 0.3  # swing knee bent the other way: the trailing foot goes 1.3 cm under the ground
    with pytest.raises(StateError, match="trailing foot is .* m below it"):
        simulate(controllers[2], foot_down, v0, steps=1, start_tolerance=0.001)


def test_non_finite_or_misshaped_initial_state_raises(controllers, x_d0):
    q0, v0 = x_d0
    with pytest.raises(StateError, match="q0 has non-finite entries"):
        simulate(controllers[2], np.r_[q0[:4], np.nan], v0, steps=1)
    with pytest.raises(StateError, match=r"v0 must have shape \(5,\)"):
        simulate(controllers[2], q0, v0[:4], steps=1)
    with pytest.raises(StateError, match="force"):
        simulate(controllers[2], q0, v0, steps=1, force=np.inf)


def test_torque_limit_saturates(controllers, x_d0, small_error):
    q0, v0 = x_d0
    limit = 50.0
    assert small_error[2].peak_torque > 10 * limit  # unsaturated, the law asks for much more
    res = simulate(controllers[2], q0 + 0.1 * FIG2_E, v0 + 0.1 * FIG2_DE, steps=1, world=World(torque_limit=limit))
    assert res.t.size > 10
    assert np.max(np.abs(res.u)) <= limit
    assert np.max(np.abs(res.u)) == pytest.approx(limit)  # the limit is active
    assert all(s.peak_torque <= limit for s in res.steps)


def test_ground_reaction_is_recorded_and_a_slip_ends_the_step_at_its_first_sample(ctx, x_d0, tmp_path):
    """Physical world, the QP controller: F (N, 2) is the plant's reaction at every sample; a
    40 N push makes the foot slip, and the integrator stops at the first sample outside the
    friction cone (all earlier samples inside it), which is the reported fall."""
    c = ctx.controller(2, "paper", controller="qp", extension="hold")
    mu = World.physical().mu
    calm = simulate(c, *x_d0, steps=2, world="physical")
    assert not calm.fell and calm.F.shape == (calm.t.size, 2)
    assert np.all(calm.F[:, 1] > 0) and np.all(np.abs(calm.F[:, 0]) <= mu * calm.F[:, 1])
    for k, rec in enumerate(calm.steps):
        assert rec.min_normal_force == pytest.approx(calm.F[calm.step == k, 1].min(), rel=1e-9)
    calm.save(tmp_path / "calm.npz")
    np.testing.assert_array_equal(load_result(tmp_path / "calm.npz").F, calm.F)
    pushed = simulate(c, *x_d0, steps=2, world="physical", force=40.0)
    assert pushed.fell and "friction cone violated" in pushed.fall_reason
    ratio = np.abs(pushed.F[:, 0]) / pushed.F[:, 1]
    assert ratio[-1] > mu and np.all(ratio[:-1] <= mu)
    assert pushed.fall_time == pytest.approx(pushed.t[-1], abs=1e-12)


# --------------------------------------------------------------------------- files
def _assert_same_result(a: SimulationResult, b: SimulationResult):
    assert (a.fell, a.fall_reason, a.fall_time) == (b.fell, b.fall_reason, b.fall_time)
    for name in ("t", "rho", "step", "q", "v", "u", "y", "stance_foot", "slope", "F"):
        np.testing.assert_array_equal(getattr(a, name), getattr(b, name), err_msg=name)
    assert len(a.steps) == len(b.steps)
    for sa, sb in zip(a.steps, b.steps):
        for k in StepRecord.__dataclass_fields__:
            np.testing.assert_array_equal(getattr(sa, k), getattr(sb, k), err_msg=k)
    assert a.settings == b.settings


def test_save_and_load_round_trip(zero_error, tmp_path):
    res = zero_error[2]
    path = tmp_path / "walk.npz"
    res.save(path)
    back = load_result(path)
    _assert_same_result(back, res)
    assert type(back.steps[0].index) is int
    with np.load(path, allow_pickle=False) as f:  # no pickled objects in the file
        for k in f.files:
            assert f[k].dtype != object


def test_save_and_load_a_fall(controllers, x_d0, tmp_path):
    q0, v0 = x_d0
    res = simulate(controllers[1], q0 + FIG2_E, v0 + FIG2_DE, steps=1, world="physical")
    assert res.fell and res.steps == []
    res.save(tmp_path / "fall.npz")
    _assert_same_result(load_result(tmp_path / "fall.npz"), res)


def test_controller_failure_mid_step_is_a_fall_with_its_time(robot, gait, monkeypatch):
    """A decoupling matrix that becomes singular inside a step ends the walk as a fall, at that phase."""
    import biped_oc.controller as ctl
    from biped_oc.exceptions import SingularMatrixError

    c = ctl.Controller(robot, gait, shipped_outputs(2))
    solve, batch = c._solve, c.closed_loop_batch  # the simulation's entries to the law at its samples

    def failing(rho, q, v, corr, check):
        if rho > 0.3:
            raise SingularMatrixError("decoupling matrix singular (test)", where=f"rho={rho}")
        return solve(rho, q, v, corr, check)

    def failing_batch(rho, q, v, corr):  # a batch with a failing state fails: the samples go one by one
        if np.any(rho > 0.3):
            raise SingularMatrixError("decoupling matrix singular (test)", where="a batch")
        return batch(rho, q, v, corr)

    monkeypatch.setattr(c, "_solve", failing)
    monkeypatch.setattr(c, "closed_loop_batch", failing_batch)
    q0, v0, _ = gait.evaluate(0.0)
    res = simulate(c, q0, v0, steps=2)
    assert res.fell and "controller failed" in res.fall_reason
    assert 0.29 < res.fall_time < 0.32
    assert res.steps == []

    # the condition check at the accepted steps (check=True) is a fall too, not an exception
    monkeypatch.setattr(c, "_solve", solve)
    monkeypatch.setattr(c, "closed_loop_batch", batch)
    monkeypatch.setattr(ctl, "COND_MAX", 0.5 * max(
        np.linalg.cond(shipped_outputs(2).Yv @ np.linalg.solve(robot.mass_matrix(q), np.vstack([np.zeros((1, 4)), np.eye(4)])))
        for q in gait.evaluate(np.linspace(0, gait.T, 9))[0]))
    res = simulate(c, q0, v0, steps=1)
    assert res.fell and "controller failed" in res.fall_reason and "singular" in res.fall_reason


@pytest.mark.parametrize("which, world", [("paper", "ideal"), ("physical", "physical"), ("paper_qp", "physical")])
def test_the_samples_from_the_batched_law_are_the_one_by_one_samples(ctx, which, world, monkeypatch):
    """A step's samples (torque, outputs, ground force, QP status at every accepted point) come
    from the controller's batch; they are the checked one-state law's to rounding, QP or not."""
    from biped_oc.exceptions import SingularMatrixError
    from biped_oc.studies import E_Q, E_V

    c = ctx.controller(2, which)
    q0, v0, _ = c.gait.evaluate(0.0)
    s = 1.5 if which == "paper_qp" else 1.0  # the paper_qp walk is at the torque bound in its first steps
    batched = simulate(c, q0 + s * E_Q, v0 + s * E_V, steps=2, world=world, start_tolerance=0.1)

    def refuse(*_):
        raise SingularMatrixError("one by one (test)", where="a batch")

    monkeypatch.setattr(c, "closed_loop_batch", refuse)
    single = simulate(c, q0 + s * E_Q, v0 + s * E_V, steps=2, world=world, start_tolerance=0.1)
    assert not batched.fell and np.array_equal(batched.q, single.q)  # the integration is not touched
    for k in ("u", "y", "F"):
        a, b = getattr(batched, k), getattr(single, k)
        assert np.max(np.abs(a - b)) <= 1e-9 * np.max(np.abs(b)), k
    st = [r.constrained for r in batched.steps], [r.constrained for r in single.steps]
    assert st[0] == st[1] and (which != "paper_qp" or max(st[0]) > 0)  # the QP is active in paper_qp's walk


@pytest.mark.parametrize("method", ["Radau5", "Radau"])
def test_a_law_that_turns_singular_inside_the_right_hand_side_is_a_fall_at_its_phase(robot, gait, monkeypatch, method):
    """A control law whose solve turns non-finite after rho = 0.3 s (the reference made NaN there,
    in the scalar and the batched right-hand side alike) is the same named fall at that phase
    with either integrator: not a step-size underflow dated at the step's start."""
    c = Controller(robot, gait, shipped_outputs(2))
    table, tables = gait.reference_table, gait.reference_tables

    def nan_late(r):
        out = table(r)
        return out * np.nan if r > 0.3 else out

    def nan_late_batch(r):
        out = tables(r).copy()
        out[np.asarray(r) > 0.3] = np.nan
        return out

    monkeypatch.setattr(gait, "reference_table", nan_late)
    monkeypatch.setattr(gait, "reference_tables", nan_late_batch)
    # the scalar law's linear path (controller._LinearLaw) holds the table times the outputs: the
    # general path reads the reference at every call
    monkeypatch.setattr(c, "_linear_law", lambda: None)
    q0, v0, _ = gait.evaluate(0.0)
    res = simulate(c, q0, v0, steps=1, method=method)
    assert res.fell and "controller failed" in res.fall_reason and "singular" in res.fall_reason, res.fall_reason
    assert 0.29 < res.fall_time < 0.32
