"""The sampled-data loop (biped_oc.sampled): the plant between ticks against scipy, the zero-order
hold and the delay against the controller's own law, the touchdown's tick, the continuous limit,
falls, the loop's options and result files.

Measured on this machine (paper robot, shipped designs):

* the plant over one tick (RK4, 1 ms, torque held) against ``solve_ivp`` (DOP853, rtol 1e-12):
  5e-9 at most over a walk's ticks (bound 5e-8); a walk's post-impact states at the default
  1 ms plant step against 1/8 ms: 3e-8 (Case 2), bound 1e-6, and the error falls ~16x per
  halving (RK4's order 4: the ratio is bounded below by 8);
* the landing located inside a tick: swing-foot height 1e-16 m at the recorded pre-impact state;
* the continuous limit, Case 2 from the orbit, post-impact distance to the continuous walk's
  after 3 steps: 2.2e-2 at 1 kHz, 2.3e-3 at 10 kHz (both without delay): ~dt.
"""

from __future__ import annotations

import numpy as np
import pytest
from scipy.integrate import solve_ivp

from biped_oc import R, StateError, simulate
from biped_oc.controller import Controller
from biped_oc.model import B
from biped_oc.sampled import _relabel_torque
from biped_oc.sensing import Sensors
from biped_oc.simulation import Loop, load_result
from biped_oc.studies import BASIN_START_TOLERANCE, E_Q, E_V


@pytest.fixture(scope="module")
def c2(robot, gait):
    return Controller.from_design(robot, gait, 2)


@pytest.fixture(scope="module")
def x0(gait):
    q, v, _ = gait.evaluate(0.0)
    return q, v


@pytest.fixture(scope="module")
def walk(c2, x0):
    """Three steps of the shipped Case 2 design at 1 kHz with one tick of delay, from half the Fig. 2 errors."""
    q, v = x0
    return simulate(c2, q + 0.5 * E_Q, v + 0.5 * E_V, steps=3, world="physical", loop=Loop.sampled(1000, 1))


def test_the_plant_between_ticks_is_scipys_solution_under_the_held_torque(walk, robot):
    """Tick by tick, from the recorded state with the recorded (held) torque, DOP853 at rtol 1e-12
    reaches the next recorded state (ticks without a landing)."""
    t, X, U = walk.t, np.hstack([walk.q, walk.v]), walk.u
    landings = np.array([s.t_impact for s in walk.steps])
    worst = 0.0
    for n in range(0, t.size - 1, 7):  # every 7th tick: 250 integrations
        if np.any((landings > t[n]) & (landings <= t[n + 1])):
            continue
        u = U[n]
        sol = solve_ivp(lambda _, x: np.r_[x[5:], robot.forward_dynamics(x[:5], x[5:], u)], (t[n], t[n + 1]), X[n],
                        method="DOP853", rtol=1e-12, atol=1e-12)
        worst = max(worst, float(np.max(np.abs(sol.y[:, -1] - X[n + 1]))))
    assert worst < 5e-8


def test_the_plant_step_converges_at_rk4s_order(c2, x0):
    q, v = x0
    post = {}
    for h in (1e-3, 5e-4, 1.25e-4):
        r = simulate(c2, q + 0.5 * E_Q, v + 0.5 * E_V, steps=2, world="ideal", loop=Loop(1000, 1, None, h))
        post[h] = r.post_impact_states()
    e1, e2 = (np.max(np.abs(post[h] - post[1.25e-4])) for h in (1e-3, 5e-4))
    assert e1 < 1e-6 and e1 / e2 > 8.0


def test_landings_are_located_inside_the_tick_and_learnt_at_the_next(walk, robot):
    dt = 1e-3
    for s in walk.steps:
        assert abs(robot.swing_foot_height(s.q_minus)) < 1e-10
        after = walk.t[walk.t > s.t_impact]
        if after.size:  # the controller's phase restarts at the first tick after the landing
            first = np.flatnonzero(walk.t == after[0])[0]
            assert 0.0 < walk.t[first] - s.t_impact <= dt + 1e-12
            assert walk.rho[first] == 0.0 and walk.rho[first - 1] > 0.0


@pytest.mark.parametrize("delay", [0, 2])
def test_the_motors_get_the_law_of_delay_ticks_before(robot, gait, x0, delay):
    """Without a correction the law is a function of (rho, q, v): each tick's applied torque is the
    controller's torque at the tick ``delay`` earlier (relabelled across a touchdown), and the
    queue starts full with the first tick's torque."""
    c = Controller.from_design(robot, gait, 2, "physical").design.with_(correction=0.0, Kp=100.0)
    c = Controller.from_design(robot, gait, c)
    q, v = x0
    r = simulate(c, q, v, steps=2, world="ideal", loop=Loop.sampled(1000, delay))
    law = np.array([c.solve(rho, qq, vv).u for rho, qq, vv in zip(r.rho, r.q_hat, r.v_hat)])
    touch = np.r_[False, np.diff(r.step) != 0]  # ticks of a new plant step
    for n in range(r.t.size):
        k = max(n - delay, 0)
        want = law[k]
        if np.any(touch[k + 1: n + 1]):  # a touchdown between the command and its application
            want = _relabel_torque(want)
        np.testing.assert_allclose(r.u[n], want, rtol=1e-12, atol=1e-9)


def test_a_motor_keeps_its_torque_across_the_relabelling(rng):
    """``u+ = -u[::-1]`` is the generalized force R^T B u of the relabelled coordinates."""
    u = rng.normal(size=4)
    np.testing.assert_allclose(B @ _relabel_torque(u), R.T @ (B @ u), atol=1e-15)


def test_the_sampled_loop_tends_to_the_continuous_one(c2, x0):
    q, v = x0
    ref = simulate(c2, q, v, steps=3, world="ideal").post_impact_states()
    err = {rate: np.max(np.abs(simulate(c2, q, v, steps=3, world="ideal", loop=Loop.sampled(rate, 0)).post_impact_states()
                               - ref)) for rate in (1000, 10000)}
    assert err[10000] < err[1000] / 5 and err[1000] < 0.1


def test_the_papers_gain_cannot_be_sampled_at_1khz(robot, gait, x0):
    """K_p = 40000 with dt = 1 ms: K_p dt = 40, the discrete output dynamics diverge: a fall, with its reason."""
    c = Controller.from_design(robot, gait, 2, "paper")
    q, v = x0
    r = simulate(c, q, v, steps=3, world="ideal", loop="sampled")
    assert r.fell and r.fall_reason and len(r.steps) < 3


def test_same_seed_same_walk_other_seed_other_noise(c2, x0):
    q, v = x0
    a, b, c = (simulate(c2, q, v, steps=1, world="physical", loop=Loop(1000, 1, Sensors(seed=s))) for s in (4, 4, 5))
    np.testing.assert_array_equal(a.q_hat, b.q_hat)
    assert not np.array_equal(a.q_hat, c.q_hat)


def test_sensing_errors_are_what_the_sensors_say(c2, x0):
    q, v = x0
    s = Sensors(encoder_bits=12, imu_noise=0.0, gyro_noise=0.0, imu_bias=0.01, seed=3)
    r = simulate(c2, q, v, steps=2, world="physical", loop=Loop(1000, 1, s))
    joint_err = np.abs(r.q_hat[:, 1:] - r.q[:, 1:])
    assert joint_err.max() <= s.resolution / 2 + 1e-12 and joint_err.max() > s.resolution / 4
    est = r.settings["loop"]["sensors"]
    assert est["resolution"] == pytest.approx(2 * np.pi / 4096)
    # q0 = torso pitch - q1 - q2: the IMU's bias plus the two encoders' rounding
    bias = (r.q_hat[:, 0] + r.q_hat[:, 1] + r.q_hat[:, 2]) - (r.q[:, 0] + r.q[:, 1] + r.q[:, 2])
    assert np.ptp(bias) < 1e-12 and 0 < abs(bias[0]) <= 0.01


def test_the_observer_and_the_touchdown_reset_beat_a_plain_difference(c2, x0):
    """Velocity error away from the landings (rms: the observer beats a backward difference) and
    within 10 ms after them (max: the impact-map reset beats the same observer without it, which
    keeps the pre-impact velocity), 16-bit encoders, no IMU noise. Measured with the shipped Case 2:
    rms 0.027 against 0.048 rad/s; 0.76 against 7.8 rad/s after the landings."""
    q, v = x0
    out = {}
    for vel, td in (("difference", "none"), ("observer", "none"), ("observer", "impact")):
        s = Sensors(imu_noise=0, imu_bias=0, gyro_noise=0, gyro_bias=0, velocity=vel, touchdown=td)
        r = simulate(c2, q, v, steps=2, world="ideal", loop=Loop(1000, 1, s))
        land = np.array([st.t_impact for st in r.steps])
        near = np.any((r.t[:, None] > land) & (r.t[:, None] < land + 0.01), axis=1)
        e = np.abs(r.v_hat - r.v)
        out[vel, td] = (np.sqrt(np.mean(e[~near] ** 2)), e[near].max())
    assert out["observer", "impact"][0] < 0.6 * out["difference", "none"][0]
    assert out["observer", "impact"][1] < 0.2 * out["observer", "none"][1]


def test_loop_options_are_checked():
    with pytest.raises(StateError, match="sampled loop"):
        Loop(None, delay=1)
    with pytest.raises(StateError, match="control rate"):
        Loop(-5.0)
    with pytest.raises(StateError, match="delay"):
        Loop(1000, delay=-1)
    with pytest.raises(StateError, match="loop must be"):
        Loop.of("fast")
    with pytest.raises(StateError, match="velocity estimate"):
        Sensors(velocity="kalman")
    assert Loop.of(Loop.robot().to_dict()) == Loop.robot()
    assert "1 kHz, 1 tick of delay" in Loop.sampled().label()


def test_result_files_keep_the_estimate_and_the_loop(walk, tmp_path, c2, x0):
    q, v = x0
    r = simulate(c2, q, v, steps=1, world="physical", loop="robot")
    r.save(tmp_path / "w.npz")
    back = load_result(tmp_path / "w.npz")
    np.testing.assert_array_equal(back.q_hat, r.q_hat)
    np.testing.assert_array_equal(back.v_hat, r.v_hat)
    assert back.settings["loop"]["name"] == "robot" and back.settings["loop"]["sensors"]["seed"] == 0
    assert back.select(back.step == 0).q_hat.shape == back.q_hat.shape


def test_a_fall_in_the_sampled_loop_has_its_reason_and_time(c2, x0):
    """A backward push of 200 N: the robot cannot walk; the fall is reported, not raised."""
    q, v = x0
    r = simulate(c2, q, v, steps=3, world="physical", loop="sampled", force=-200.0)
    assert r.fell and r.fall_reason and r.fall_time is not None and r.fall_time <= r.t[-1] + 1e-3


def test_a_sampled_walk_from_the_fig2_errors_walks(c2, x0):
    q, v = x0
    r = simulate(c2, q + E_Q, v + E_V, steps=4, world="physical", loop="robot")
    assert not r.fell and len(r.steps) == 4


@pytest.mark.parametrize("world", ["ideal", "physical"])
def test_a_walk_with_scipy_as_the_plant_agrees(c2, x0, world):
    """The same sampled walk with every plant step by scipy's DOP853 (rtol 1e-11): landing times
    within 1e-8 s and post-impact states within 1e-6 (the measured 3e-8 is RK4's at 1 ms)."""
    q, v = x0
    kw = dict(steps=2, world=world)
    a = simulate(c2, q + 0.5 * E_Q, v + 0.5 * E_V, loop=Loop.sampled(1000, 1), **kw)
    b = simulate(c2, q + 0.5 * E_Q, v + 0.5 * E_V, loop=Loop(1000, 1, plant_method="DOP853"), **kw)
    assert len(a.steps) == len(b.steps) == 2
    np.testing.assert_allclose(a.post_impact_states(), b.post_impact_states(), atol=1e-6)
    np.testing.assert_allclose([s.t_impact for s in a.steps], [s.t_impact for s in b.steps], atol=1e-8)


def test_the_touchdown_transient_is_the_impacts_not_a_slip():
    """RABBIT's physical design walks from the Fig. 2 errors in the continuous loop; in the sampled
    loop its motors hold the swing leg's braking torques for a tick or two after each landing.
    Those ticks are the touchdown's (no contact check there): the walk goes on at 1 kHz and its
    step records still show the transient's friction ratio (above the ground's 0.7)."""
    from biped_oc import Context

    ctx = Context.load("rabbit")
    q, v, _ = ctx.gait.evaluate(0.0)
    c = ctx.controller(2, "physical")
    r = simulate(c, q + E_Q, v + E_V, steps=3, world="physical", loop=Loop.sampled(1000, 1))
    assert not r.fell and len(r.steps) == 3
    assert max(s.max_friction_ratio for s in r.steps) > 0.7


def test_the_robot_loop_app_measures_and_tabulates(tmp_path, capsys):
    """apps/robot_loop.py on 2 drawn robots, one loop, a coarse s*: its JSON has every measure and
    its table a row per design and case; an unknown loop is refused by name."""
    import json

    from test_controller import load_app

    app = load_app("robot_loop")
    out = tmp_path / "loop.json"
    assert app.main(["--robots", "2", "--variants", "1 kHz", "--tol", "3", "--json", str(out)]) == 0
    got = json.loads(out.read_text())
    assert set(got["cases"]) == {"default_case1", "default_case2"} and got["versions"]
    for m in got["cases"].values():
        assert m["1 kHz"]["n"] == 2 and 0 <= m["1 kHz"]["share"] <= 1 and m["s*"]["s_star"] >= 0
        assert m["s*"]["trials"] and m["design"]["name"]
    text = capsys.readouterr().out
    assert "| Case 1 `default` |" in text and "| Case 2 `default` |" in text
    with pytest.raises(SystemExit):
        app.main(["--robots", "1", "--variants", "2 kHz"])
    assert "unknown loop variants ['2 kHz']" in capsys.readouterr().err


@pytest.mark.parametrize("case", [1, 2])
def test_the_walk_on_the_linear_law_is_the_walk_on_the_general_law(ctx, case):
    """The sampled loop's ticks run the linear law's fast path (``controller._LinearLaw``); the same
    3-step walk of the default design (physical world, 1 kHz, one tick of delay, from the Fig. 2
    errors) on the output protocol's general path lands at the same times in the same states, to
    rounding (measured 4e-12), and applies the same torques at every tick."""
    import copy

    c = ctx.controller(case, "default")
    general = copy.copy(c)
    general._linear_law = lambda: None
    q0, v0, _ = c.gait.evaluate(0.0)
    runs = [simulate(x, q0 + E_Q, v0 + E_V, 3, world="physical", loop=Loop.sampled(1000.0, 1),
                     start_tolerance=BASIN_START_TOLERANCE)
            for x in (c, general)]
    assert not any(r.fell for r in runs) and all(len(r.steps) == 3 for r in runs)
    for a, b in zip(*(r.steps for r in runs)):
        assert abs(a.t_impact - b.t_impact) < 1e-10
        np.testing.assert_allclose(np.r_[a.q_plus, a.v_plus], np.r_[b.q_plus, b.v_plus], rtol=0, atol=1e-9)
    assert runs[0].u.shape == runs[1].u.shape
    np.testing.assert_allclose(runs[0].u, runs[1].u, rtol=0, atol=1e-8 * np.abs(runs[1].u).max())
