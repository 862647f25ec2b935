"""The desired gait: Bezier polynomials, the shipped default gait, gait files, design, the CLI.

The default gait is checked against what it claims (periodic through the impact map,
the unactuated row of eq. (1) satisfied between the interpolation nodes, swing foot
above the ground, forces in the friction cone, A1/A2) and against an independent
reference: the full 5-DOF forward dynamics (ABA) driven by the gait's feed-forward
torque, integrated with DOP853.

The open-loop system is strongly unstable along the gait (frozen-time linearization
with the torque held fixed: a real eigenvalue of 25-41 1/s), so one integration over
the whole step amplifies the integrator's 1e-11 local errors by ~1e7 (measured state
error 7e-3 at T, 5e-7 at T/2). The reference integration is therefore restarted
from the gait's state on each of 8 segments of T/8 (growth e^(41 T/8) ~ 20): measured
error <= 1.4e-9 at rtol 1e-11.

Measured on this machine (pin 4.1.0): periodicity residual 3.2e-12, dynamics residual
off the nodes 1.1e-11 (relative), finite differences in rho <= 2e-8 relative.
"""

from __future__ import annotations

import json
import subprocess
import sys

import numpy as np
import pytest
from scipy.integrate import solve_ivp
from scipy.special import comb

from biped_oc import FileFormatError, GaitError
from biped_oc.gait import Gait, bezier
from biped_oc.gait_design import GaitSpec, design_gait
from biped_oc.io import _FILE_MODE
from biped_oc.numdiff import DEFAULT_STEP, jacobian

#: Central differences at the step h = eps^(1/3) (relative) have truncation and
#: round-off errors both ~h^2 = eps^(2/3) ~ 4e-11 relative to the derivative's scale,
#: times the ratio of the next derivative's scale to this one's (the fast transient
#: of the gait in its margin beyond T gives ~500). Bound: 1e4 h^2 ~ 4e-7.
FD_TOL = 1e4 * DEFAULT_STEP**2


def spec_mu(gait: Gait) -> float:
    """Friction coefficient the gait was designed for."""
    return float(gait.info["spec"]["mu"])


def off_node_phases(gait: Gait, rng, n: int) -> np.ndarray:
    """``n`` phases in [0, T], each inside a node interval of the q0 interpolant, away from its ends."""
    knots = gait._knots[gait._knots <= gait.T]
    i = rng.integers(0, knots.size - 1, n)
    return knots[i] + rng.uniform(0.1, 0.9, n) * (knots[i + 1] - knots[i])


# --------------------------------------------------------------------------- Bezier polynomials
def de_casteljau(alpha: np.ndarray, s: float) -> np.ndarray:
    """Bezier curve at s by de Casteljau's algorithm (independent of the Bernstein sum)."""
    b = np.array(alpha, dtype=float)
    while b.shape[1] > 1:
        b = (1.0 - s) * b[:, :-1] + s * b[:, 1:]
    return b[:, 0]


def bernstein(alpha: np.ndarray, s: float) -> np.ndarray:
    """Direct Bernstein sum  sum_i C(M, i) s^i (1 - s)^(M - i) alpha_i."""
    M = alpha.shape[1] - 1
    return sum(comb(M, i) * s**i * (1.0 - s) ** (M - i) * alpha[:, i] for i in range(M + 1))


@pytest.mark.parametrize("degree", [1, 2, 5, 8])
def test_bezier_matches_bernstein_and_de_casteljau(rng, degree):
    alpha = rng.normal(size=(3, degree + 1))
    s = np.r_[0.0, 1.0, rng.uniform(-0.25, 1.25, 9)]
    b = bezier(alpha, s, 0)[0]
    assert b.shape == (s.size, 3)
    for si, bi in zip(s, b):
        np.testing.assert_allclose(bi, bernstein(alpha, si), rtol=0, atol=1e-13)
        np.testing.assert_allclose(bi, de_casteljau(alpha, si), rtol=0, atol=1e-13)
    np.testing.assert_allclose(b[0], alpha[:, 0], atol=1e-15)  # end-point interpolation
    np.testing.assert_allclose(b[1], alpha[:, -1], atol=1e-15)
    d = bezier(alpha, 0.0, 1)[1]
    np.testing.assert_allclose(d, degree * (alpha[:, 1] - alpha[:, 0]), atol=1e-13)


@pytest.mark.parametrize("degree", [2, 5, 8])
def test_bezier_derivatives_match_finite_differences(rng, degree):
    alpha = rng.normal(size=(4, degree + 1))
    for s in rng.uniform(-0.2, 1.2, 5):
        b = bezier(alpha, s, 4)
        for k in range(4):
            fd = jacobian(lambda x, k=k: bezier(alpha, x[0], k)[k], np.array([s]))[:, 0]
            scale = 1.0 + np.max(np.abs(b[k + 1]))
            assert np.max(np.abs(fd - b[k + 1])) <= FD_TOL * scale, (degree, s, k)


def test_bezier_shapes_and_high_orders(rng):
    alpha = rng.normal(size=(4, 6))
    out = bezier(alpha, 0.3, 7)
    assert len(out) == 8 and all(o.shape == (4,) for o in out)
    np.testing.assert_array_equal(out[6], 0.0)  # a quintic has no sixth derivative
    np.testing.assert_array_equal(out[7], 0.0)
    arr = bezier(alpha, np.array([0.3, 0.6]), 2)
    assert all(o.shape == (2, 4) for o in arr)
    np.testing.assert_allclose(arr[2][0], out[2], rtol=1e-15)


# --------------------------------------------------------------------------- the default gait
def test_default_gait_is_periodic(gait):
    res = gait.periodicity_residual()
    assert res.shape == (10,)
    assert np.max(np.abs(res[:5])) <= 1e-9, res[:5]  # positions [rad]
    assert np.max(np.abs(res[5:])) <= 1e-9, res[5:]  # velocities [rad/s]


def test_unactuated_dynamics_hold_between_nodes(gait, rng):
    rho = off_node_phases(gait, rng, 250)
    dist = np.min(np.abs(rho[:, None] - gait._knots[None, :]), axis=1)
    assert np.all(dist > 0.05 * (gait._knots[1] - gait._knots[0]))
    assert rho.min() < 0.05 * gait.T and rho.max() > 0.95 * gait.T  # spread over the step
    res = gait.dynamics_residual(rho)
    assert res.shape == (250,)
    assert np.max(res) <= 1e-8


def test_gait_is_a_solution_of_the_full_forward_dynamics(gait):
    """ABA driven by u_d(rho) from the gait's state reproduces the gait (segments of T/8)."""
    robot = gait.robot

    def f(t, x):
        return np.r_[x[5:], robot.forward_dynamics(x[:5], x[5:], gait.torque(t))]

    errors = []
    edges = np.linspace(0.0, gait.T, 9)
    for a, b in zip(edges[:-1], edges[1:]):
        t_eval = np.linspace(a, b, 26)
        sol = solve_ivp(f, (a, b), gait.state(a), method="DOP853", rtol=1e-11, atol=1e-12, t_eval=t_eval)
        assert sol.status == 0, sol.message
        X = np.array([gait.state(t) for t in t_eval])
        errors.append(np.max(np.abs(sol.y.T - X)))
    assert max(errors) <= 1e-7, errors


def test_evaluate_derivatives_match_finite_differences(gait, rng):
    h = DEFAULT_STEP * gait.T
    rho = np.r_[rng.uniform(h, gait.T, 150), rng.uniform(gait.T, gait.rho_max - h, 50)]
    plus, minus, c = gait.evaluate(rho + h, 3), gait.evaluate(rho - h, 3), gait.evaluate(rho, 3)
    for k in range(3):  # q -> dq, dq -> ddq, ddq -> dddq
        fd = (plus[k] - minus[k]) / (2 * h)
        scale = 1.0 + np.max(np.abs(c[k + 1]), axis=0)  # per joint
        err = np.max(np.abs(fd - c[k + 1]) / scale)
        assert err <= FD_TOL, (k, err)


def test_scalar_and_array_evaluation_agree(gait, rng):
    rho = np.r_[0.0, rng.uniform(0.0, gait.rho_max, 6), gait.T, gait.rho_max]
    arr = gait.evaluate(rho, 3)
    assert len(arr) == 4 and all(a.shape == (rho.size, 5) for a in arr)
    assert len(gait.evaluate(0.1)) == 3
    for i, r in enumerate(rho):
        sc = gait.evaluate(float(r), 3)
        assert all(s.shape == (5,) for s in sc)
        for k in range(4):
            np.testing.assert_allclose(sc[k], arr[k][i], rtol=0, atol=1e-14 * (1 + np.abs(sc[k]).max()))
    assert all(a.shape == (1, 5) for a in gait.evaluate([0.2]))
    assert gait.torque(0.2).shape == (4,)
    assert gait.torque(rho[:3]).shape == (3, 4)
    np.testing.assert_allclose(gait.torque(rho[:3])[1], gait.torque(rho[1]), rtol=1e-10, atol=1e-10)
    assert gait.state(0.2).shape == (10,)


@pytest.mark.parametrize("order", [-1, 4, 1.5])
def test_evaluate_rejects_bad_order(gait, order):
    with pytest.raises(GaitError, match="order must be 0, 1, 2 or 3"):
        gait.evaluate(0.1, order)


def test_swing_foot_clears_the_ground(gait):
    robot = gait.robot
    rho = np.linspace(0.0, gait.T, 2001)[1:-1]
    height = np.array([robot.swing_foot_height(q) for q in gait.evaluate(rho)[0]])
    assert np.all(height > 0.0), rho[height <= 0]
    clearance = gait.info["spec"]["clearance"]
    assert clearance == pytest.approx(0.03)
    assert robot.swing_foot_height(gait.evaluate(0.5 * gait.T)[0]) >= clearance - 1e-6
    assert abs(robot.swing_foot_height(gait.evaluate(gait.T)[0])) <= 1e-10


def test_ground_reaction_in_friction_cone(gait):
    robot, mu = gait.robot, spec_mu(gait)
    q, v, a = gait.evaluate(np.linspace(0.0, gait.T, 1001))
    F = np.array([robot.ground_reaction(*x) for x in zip(q, v, a)])
    assert np.all(F[:, 1] > 0.0)
    assert np.max(np.abs(F[:, 0] / F[:, 1])) <= mu


def test_landing_assumptions_a1_a2(gait):
    qT, vT, _ = gait.evaluate(gait.T)
    assert gait.robot.swing_foot_ground(qT, vT)[3] < 0.0  # A1: the swing foot comes down
    impact = gait.impact()
    assert impact.a2_ok(spec_mu(gait)), impact.a2_violations(spec_mu(gait))


def test_recorded_request_matches_the_gait(gait):
    spec, report = gait.info["spec"], gait.info["report"]
    assert gait.speed() == pytest.approx(spec["speed"], rel=1e-9)
    assert gait.step_length() == pytest.approx(spec["step_length"], rel=1e-9)
    assert gait.T == pytest.approx(spec["step_length"] / spec["speed"], rel=1e-15)
    assert report["T"] == gait.T
    assert report["violations"] == []


@pytest.mark.parametrize("rho", [-1e-3, "rho_max+", [0.1, -0.5], [0.1, 10.0]])
def test_evaluate_outside_the_domain_raises(gait, rho):
    if rho == "rho_max+":
        rho = gait.rho_max * 1.001
    with pytest.raises(GaitError, match=r"outside the gait's domain \[0, "):
        gait.evaluate(rho)


def test_evaluate_nan_phase_raises(gait):
    with pytest.raises(GaitError, match="finite"):
        gait.evaluate(np.nan)
    with pytest.raises(GaitError, match="finite"):
        gait.evaluate([0.1, np.nan])


def test_domain_edges_are_inside(gait):
    assert gait.rho_max == pytest.approx(1.25 * gait.T)
    for r in (0.0, gait.T, gait.rho_max, -1e-15, gait.rho_max + 1e-15):
        assert np.all(np.isfinite(gait.evaluate(r)[0]))


# --------------------------------------------------------------------------- gait files
def test_save_load_round_trip(gait, tmp_path, rng):
    path = gait.save(tmp_path / "sub" / "g.json")
    assert path.is_file() and not list(path.parent.glob(".*.tmp"))  # atomic write left no temp file
    assert path.stat().st_mode & 0o777 == _FILE_MODE  # as open() would make it, not mkstemp's 0600
    loaded = Gait.load(path, gait.robot)
    assert loaded.digest() == gait.digest() == json.loads(path.read_text())["digest"]
    assert loaded.info == json.loads(json.dumps(gait.info))
    rho = rng.uniform(0.0, gait.rho_max, 50)
    for a, b in zip(loaded.evaluate(rho, 3), gait.evaluate(rho, 3)):
        np.testing.assert_allclose(a, b, rtol=0, atol=1e-14)


def test_load_restores_the_robot_environment(tmp_path):
    d = json.loads(Gait.default().save(tmp_path / "g.json").read_text())
    d["robot"].update(slope=0.05, mu=0.8)  # the slope does not change the dynamics: still periodic
    (tmp_path / "slope.json").write_text(json.dumps(d))
    robot = Gait.load(tmp_path / "slope.json").robot
    assert (robot.slope, robot.force, robot.mu) == (0.05, 0.0, 0.8)


def test_a_gait_that_is_not_periodic_is_refused_unless_allowed(tmp_path):
    """A push folded into gravity changes the zero dynamics: the recorded orbit no longer closes."""
    d = json.loads(Gait.default().save(tmp_path / "g.json").read_text())
    d["robot"].update(force=3.0)
    (tmp_path / "push.json").write_text(json.dumps(d))
    with pytest.raises(GaitError, match=r"is not a periodic orbit of paper: periodicity residual 0\.\d+ > 1e-08"):
        Gait.load(tmp_path / "push.json")
    with pytest.warns(UserWarning, match="is not a periodic orbit"):
        gait = Gait.load(tmp_path / "push.json", allow_nonperiodic=True)
    assert gait.robot.force == 3.0


@pytest.mark.parametrize(
    "text, message",
    [
        ('{"hello": 1}', "is not a biped_oc gait file"),
        ("[1, 2, 3]", "holds a JSON list, not an object"),
        ("this is not JSON", "is not valid JSON"),
        ('{"format": "biped_oc.gait/2", "T": 0.5}', "incomplete or malformed"),
    ],
)
def test_load_rejects_non_gait_files(tmp_path, text, message):
    path = tmp_path / "x.json"
    path.write_text(text)
    with pytest.raises(FileFormatError, match=message):
        Gait.load(path)


def test_load_missing_file(tmp_path):
    with pytest.raises(FileFormatError, match="gait file .*nope.json does not exist"):
        Gait.load(tmp_path / "nope.json")


# --------------------------------------------------------------------------- design
def test_the_design_jacobian_on_a_pool_is_the_serial_one_bit_for_bit(robot):
    """design_gait(executor=pool) splits the finite-difference Jacobian over the workers: the same
    numbers, so the same SLSQP path and gait."""
    from concurrent.futures import ProcessPoolExecutor

    from biped_oc.gait_design import _Problem, initial_guess

    spec = GaitSpec(nodes=40, path_every=4)
    serial, pooled = _Problem(robot, spec), _Problem(robot, spec)
    z = initial_guess(robot, spec).vector()
    want = serial.jacobian(z)
    with ProcessPoolExecutor(2) as pool:
        pooled.executor, pooled.workers = pool, 2
        got = pooled.jacobian(z)
    assert set(got) == set(want) and all(np.array_equal(got[k], want[k]) for k in want)
    assert np.abs(want["eq"]).max() > 0


def test_the_shooting_is_rk4_of_the_zero_dynamics_bit_for_bit(robot):
    """The design's shooting runs RK4 on scalars (numpy's overhead on 2-vectors was most of the
    design's time): the same numbers as RK4 on 2-vectors through gait.zero_dynamics."""
    from biped_oc.gait import zero_dynamics
    from biped_oc.gait_design import _Problem, initial_guess

    prob = _Problem(robot, GaitSpec(nodes=40, path_every=4))
    p = prob.params(initial_guess(robot, prob.spec).vector())
    q, v, a = prob.shoot(p)
    h = prob.T / prob.spec.nodes
    An, Am = [p.alpha @ b for b in prob._Bn], [p.alpha @ b for b in prob._Bm]
    y, ys = np.array([p.q0, p.dq0]), []
    for i in range(prob.n_ext):
        ys.append(y)
        k1 = zero_dynamics(robot, y, *(An[k][:, i] for k in range(3)))
        k2 = zero_dynamics(robot, y + h / 2 * k1, *(Am[k][:, i] for k in range(3)))
        k3 = zero_dynamics(robot, y + h / 2 * k2, *(Am[k][:, i] for k in range(3)))
        k4 = zero_dynamics(robot, y + h * k3, *(An[k][:, i + 1] for k in range(3)))
        y = y + h / 6 * (k1 + 2 * k2 + 2 * k3 + k4)
    ys = np.array(ys + [y])
    assert np.array_equal(q[:, 0], ys[:, 0]) and np.array_equal(v[:, 0], ys[:, 1]) and q.shape[0] == prob.n_ext + 1


@pytest.mark.slow
def test_design_reaches_a_valid_gait(robot):
    """A reduced problem (60 RK4 nodes, path constraints every 3): ~25 s."""
    result = design_gait(robot, GaitSpec(nodes=60, path_every=3))
    rep = result.report
    assert result.success and rep["violations"] == []
    assert rep["periodicity_residual"] <= 1e-9
    assert np.max(np.abs(result.gait.periodicity_residual())) <= 1e-9
    assert rep["dynamics_residual"] <= 1e-8
    assert result.gait.speed() == pytest.approx(0.6, rel=1e-9)
    assert result.gait.info["spec"]["nodes"] == 60


@pytest.mark.parametrize(
    "kwargs, message",
    [
        ({"speed": 5.0}, "beyond walking"),
        ({"step_length": -0.1}, "step length must be positive"),
        ({"degree": 3}, "degree must be >= 5"),
        ({"speed": 0.0}, "speed must be positive"),
        ({"speed": float("nan")}, "speed must be finite"),
        ({"step_length": 2.0}, "not reachable"),
    ],
)
def test_infeasible_requests_fail_before_optimizing(robot, monkeypatch, kwargs, message):
    def no_optimization(*args, **kw):
        raise AssertionError("the optimizer must not run for an infeasible request")

    monkeypatch.setattr("biped_oc.gait_design.minimize", no_optimization)
    with pytest.raises(GaitError, match=message):
        design_gait(robot, GaitSpec(**kwargs))


# --------------------------------------------------------------------------- CLI and figures
FIGURES = ("joint_angles", "joint_rates", "torques", "ground_reaction", "swing_foot", "stick_figure")


def test_cli_gait_no_design_writes_figures(tmp_path, capsys, monkeypatch):
    from matplotlib.image import imread

    from biped_oc.cli import main

    monkeypatch.chdir(tmp_path)
    assert main(["gait", "--no-design", "--figures", str(tmp_path / "fig")]) == 0
    out = capsys.readouterr().out
    for row in ("speed", "periodicity residual", "dynamics residual", "min normal force", "max friction ratio"):
        assert row in out
    for name in FIGURES:
        png = tmp_path / "fig" / f"gait_{name}.png"
        assert png.is_file() and png.stat().st_size > 10_000, png
        img = imread(png)
        assert img.shape[0] > 300 and img.shape[1] > 600
    assert not (tmp_path / "gait.json").exists()  # --no-design writes no gait file unless asked


def test_cli_gait_input_file(gait, tmp_path, capsys):
    from biped_oc.cli import main

    src = gait.save(tmp_path / "in.json")
    assert main(["gait", "--input", str(src), "--output", str(tmp_path / "out.json")]) == 0
    assert Gait.load(tmp_path / "out.json", gait.robot).digest() == gait.digest()
    assert "loaded from" in capsys.readouterr().out


@pytest.mark.parametrize(
    "argv, message",
    [
        (["gait", "--speed", "5"], "beyond walking"),
        (["gait", "--degree", "3"], "degree must be >= 5"),
        (["gait", "--no-design", "--input", "missing.json"], "missing.json does not exist"),
    ],
)
def test_cli_gait_failure_exits_2(tmp_path, capsys, monkeypatch, argv, message):
    from biped_oc.cli import main

    monkeypatch.chdir(tmp_path)
    assert main(argv) == 2
    err = capsys.readouterr().err
    assert message in err and "Traceback" not in err
    assert not (tmp_path / "gait.json").exists()


def test_import_does_not_load_matplotlib():
    code = (
        "import sys, biped_oc, biped_oc.cli, biped_oc.gait, biped_oc.gait_design\n"
        "bad = [m for m in ('matplotlib', 'tqdm', 'biped_oc.plotting') if m in sys.modules]\n"
        "assert not bad, bad\n"
    )
    subprocess.run([sys.executable, "-c", code], check=True)


# --------------------------------------------------------------------------- the reference beyond T
@pytest.fixture(scope="module")
def held(gait):
    return gait.with_extension("hold")


def test_hold_extension_is_c2_at_T_and_at_the_stop(held):
    T, stop = held.T, held._stop
    for rho in (T, T + stop):
        for k, (a, b) in enumerate(zip(held.evaluate(rho - 1e-8, 3), held.evaluate(rho + 1e-8, 3))):
            if k < 3:  # value, rate and acceleration continuous; the jerk jumps
                assert np.max(np.abs(a - b)) < 1e-8 * 10 ** (2 * k) * 50
    # after the stop the actuated joints are at rest
    q, v, a = held.evaluate(T + stop + 0.01)
    assert np.max(np.abs(v[1:])) == 0.0 and np.max(np.abs(a[1:])) == 0.0


def test_hold_extension_shares_the_step_and_satisfies_the_zero_dynamics(gait, held):
    rho = np.linspace(0.0, gait.T, 301)[:-1]  # at T itself the jerk has two values
    for a, b in zip(gait.evaluate(rho, 3), held.evaluate(rho, 3)):
        np.testing.assert_array_equal(a, b)
    beyond = np.linspace(gait.T, held.rho_max, 60)[1:]
    assert np.max(held.dynamics_residual(0.5 * (beyond[1:] + beyond[:-1]))) < 1e-9


def test_hold_extension_stays_in_the_joint_ranges(gait, held):
    """The polynomial continuation reaches 2.6 rad at 1.25 T; the smooth stop moves < 0.3 rad."""
    late = np.linspace(gait.T, held.rho_max, 200)
    q_hold, q_poly = held.evaluate(late)[0], gait.evaluate(late)[0]
    qT = gait.evaluate(gait.T)[0]
    assert np.max(np.abs(q_hold[:, 1:] - qT[1:])) < 0.3
    assert np.max(np.abs(q_poly[:, 1:] - qT[1:])) > 1.0
    assert np.all(q_hold[:, 1] <= 1e-3) and np.all(q_hold[:, 4] >= -1e-3)  # no hyperextended knee


def test_hold_extension_leaves_the_monodromy_unchanged(ctx):
    from biped_oc.stability import monodromy

    a, b = ctx.controller(2, "robust"), ctx.controller(2, "robust", extension="hold")
    assert a.gait.extension == "polynomial"  # the robust design has the paper's reference beyond T
    assert b.gait.extension == "hold" and b.gait.digest() == a.gait.digest()
    assert monodromy(b).lambda_s == pytest.approx(monodromy(a).lambda_s, rel=0, abs=1e-12)


def test_unknown_extension_is_refused(gait):
    with pytest.raises(GaitError, match="extension must be one of"):
        gait.with_extension("teleport")


# --------------------------------------------------------------------------- margins
def test_landing_margins_on_level_ground_are_the_impact(robot, gait):
    from biped_oc.gait_design import landing_margins

    qT, vT, _ = gait.evaluate(gait.T)
    m = landing_margins(robot, qT, vT)
    imp = gait.impact()
    foot = robot.swing_foot_ground(qT, vT)
    assert m == pytest.approx((foot[3], imp.impulse[1], imp.impulse[0], imp.trailing_velocity[1]), abs=1e-9)


def test_check_gait_reports_band_margins_and_flags_a_thin_clearance(gait):
    from biped_oc.gait_design import GaitSpec, check_gait

    rep = check_gait(gait, GaitSpec.robust())
    assert set(rep["band"]) == {"0.9", "0.95", "1.05", "1.1"}
    assert all(m["normal_impulse"] > 2.0 for m in rep["band"].values())
    assert all(m["liftoff_speed"] > 0.1 for m in rep["band"].values())
    # the shipped gait was designed with these margins: it meets them (clearance to SLSQP's 1e-4 m)
    assert rep["min_window_clearance"] > 0.03 - 1e-4 and rep["violations"] == []
    # asked for 5 cm over 0.3-0.7 T, its 3 cm is flagged
    thin = check_gait(gait, GaitSpec.robust(clearance=0.05))
    assert any("clearance" in v and "0.3-0.7" in v for v in thin["violations"])


def test_the_rebuilt_gait_cache_stays_bounded(gait):
    """Gaits rebuilt in a worker (unpickled) are cached per robot environment, at most
    _GAIT_CACHE_SIZE of them, the most recently used kept, whatever the extension asked for."""
    from biped_oc import gait as gait_module

    gait_module._GAIT_CACHE.clear()
    params = gait_module._parameters_dict(gait.params)
    n = gait_module._GAIT_CACHE_SIZE + 2
    for i in range(n):
        robot = gait.robot.with_environment(slope=0.001 * i)
        g = gait_module._cached_gait(robot, params, gait.info, "hold" if i % 2 else "polynomial")
        assert g.extension == ("hold" if i % 2 else "polynomial")
    assert len(gait_module._GAIT_CACHE) == gait_module._GAIT_CACHE_SIZE
    assert next(reversed(gait_module._GAIT_CACHE))[1] == 0.001 * (n - 1)
    gait_module._GAIT_CACHE.clear()


def test_the_combined_table_is_the_reference_times_the_weights(gait, rng):
    """``Gait.combined_table(W)`` (the linear law's reference part) evaluated by its own index rule
    equals ``reference_table(rho)[:3].ravel() @ W`` across the domain (past T too, and on the
    knots), to rounding; another W gives another table (the product is not a constant)."""
    W = rng.normal(size=(15, 3))
    h, powers, table = gait.combined_table(W)
    rho = np.r_[rng.uniform(0.0, gait.rho_max, 60), gait._knots[:5], gait.T, gait.rho_max]
    for r in rho:
        i = min(int(r / h), table.shape[0] - 1)
        got = ((r / h - i) ** powers) @ table[i]
        want = gait.reference_table(r)[:3].ravel() @ W
        assert np.allclose(got, want, rtol=1e-12, atol=1e-12 * np.abs(want).max()), (r, got, want)
    assert not np.allclose(gait.combined_table(2.0 * W)[2], table)
