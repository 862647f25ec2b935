"""The CLF-QP (biped_oc.clf): its Lyapunov function, its exact limits, its QP against an
independent solver, its design entries and its step map."""

from __future__ import annotations

import numpy as np
import pytest

from biped_oc import StateError
from biped_oc.clf import CLFController, c_max, min_norm, rapid_form
from biped_oc.controller import Controller
from biped_oc.design import CLFParameters, Design
from biped_oc.model import B

CASES = (1, 2)


def clf_design(ctx, case, base="physical", **clf):
    return ctx.design(case, base).with_(controller="clf", clf=CLFParameters(**clf))


@pytest.fixture(scope="module")
def near(gait):
    """A state near the orbit's start and its neighbours along the step."""
    q0, v0, _ = gait.evaluate(0.0)
    rng = np.random.default_rng(3)
    return q0 + 0.02 * rng.standard_normal(5), v0 + 0.1 * rng.standard_normal(5)


@pytest.mark.parametrize("case", CASES)
def test_the_rapid_form_solves_its_lyapunov_equation(case):
    """A' P + P A = -(1/eps) S S (per output), so under the IO law dV/dt = -(1/eps) |eta_e|^2;
    c_max is the largest c with dV/dt <= -(c / eps_max) V for every eta."""
    Kp = np.array([30.0, 50.0, 80.0, 120.0])
    Kd = 2.0 * np.sqrt(Kp) * np.array([0.7, 1.0, 1.3, 1.0])
    eps, P0, A, P = rapid_form(case, Kp, Kd)
    for i in range(4):
        S = np.diag([1.0 / eps[i], 1.0]) if case == 1 else np.eye(1)
        assert A[i].T @ P[i] + P[i] @ A[i] == pytest.approx(-S @ S / eps[i], rel=1e-10, abs=1e-10)
        assert np.all(np.linalg.eigvalsh(P[i]) > 0)
    cm = c_max(case, Kp, Kd)
    rng = np.random.default_rng(0)
    worst = np.inf
    for _ in range(2000):
        eta = rng.standard_normal((4, A.shape[1]))
        V = np.einsum("ij,ijk,ik->", eta, P, eta)
        Vdot = np.einsum("ij,ijk,ik->", eta, np.einsum("ikj,ikl->ijl", A, P) + np.einsum("ijk,ikl->ijl", P, A), eta)
        worst = min(worst, -Vdot / V * eps.max())
    assert cm <= worst + 1e-9 and worst < 1.2 * cm  # the bound holds and is nearly reached
    if case == 2:
        assert cm == pytest.approx(2.0)  # P0 = 1/2 for every output: the slowest sets c_max


@pytest.mark.parametrize("case", CASES)
def test_phi_is_the_blends_error_dynamics(ctx, near, case):
    """Phi = e^(r) + K eta with e = y - w: the imposed dynamics are the CLF's linear ones in eta
    (w the correction's blend), at any acceleration; at phase 0 eta = 0 (w(0) = y(0+))."""
    c = Controller.from_design(ctx.robot, ctx.gait, clf_design(ctx, case))
    q, v = near
    cc = c.correction_coefficients(q, v)
    assert np.abs(c.eta(0.0, q, v, cc)).max() < 1e-12
    rng = np.random.default_rng(1)
    for rho in (0.03, 0.2, 0.5 * c.rho_c):
        a = rng.standard_normal(5)
        ref = c._reference(rho)
        ders = c.outputs.derivatives(ref, q, v, a)
        r = c.relative_degree
        w_r = (c._blend_rows(rho)[r] @ cc.reshape(r, 4)).T if rho < c.rho_c else 0.0
        eta = c.eta(rho, q, v, cc)
        phi = c.output_residual(ref, q, v, a, cc)
        assert phi == pytest.approx(ders[r] - w_r + c._gain_term(eta), rel=1e-10, abs=1e-9)


@pytest.mark.parametrize("case", CASES)
def test_within_the_limits_the_clf_qp_is_the_io_law(ctx, gait, case):
    """Nominal "io", c <= c_max: along a walk's states where the constrained controller's torque is
    the IO law's, the CLF-QP returns it unchanged (status "io") and the decay holds."""
    from biped_oc.simulation import simulate
    from biped_oc.studies import E_Q, E_V

    qp = ctx.controller(case, "physical")
    c = Controller.from_design(ctx.robot, gait, clf_design(ctx, case, c=0.9 * c_max(case, qp.Kp, qp.Kd)))
    q0, v0, _ = gait.evaluate(0.0)
    r = simulate(qp, q0 + 0.5 * E_Q, v0 + 0.5 * E_V, steps=1, world="ideal")
    cc = qp.correction_coefficients(r.q[0], r.v[0])
    checked = 0
    for i in range(0, len(r.t) - 1, max(1, len(r.t) // 40)):
        rho, q, v = r.rho[i], r.q[i], r.v[i]
        ref = qp.solve(rho, q, v, c=cc)
        if ref.status != "io":
            continue
        sol = c.solve(rho, q, v, c=cc)
        assert sol.status == "io" and np.array_equal(sol.u, ref.u)
        V, Vdot = c.decay(rho, q, v, sol.u, cc)
        assert Vdot <= -c.rate * V + 1e-9 * max(1.0, V)
        checked += 1
    assert checked >= 10


def _kkt_residual(c, rho, q, v, cc, u, delta):
    """The CLF-QP's problem written from its definition (cost and constraints as functions of
    ``x = (u, delta)``, through the model's dynamics, not the controller's matrices): the largest
    constraint violation and the KKT residual at ``x`` (the stationarity of the Lagrangian with
    non-negative multipliers of the active constraints, found by NNLS; gradients by central
    differences: exact for these affine and quadratic functions). Both ~0 at the optimum of this
    convex problem, and only there."""
    from scipy.optimize import nnls

    M, h = c.robot.terms(q, v)
    lim = c.limits
    V = c.lyapunov(c.eta(rho, q, v, cc))[0]
    ref = c._reference(rho)
    K = c._gain_term(c.eta(rho, q, v, cc)) if c.clf.nominal == "zero" else 0.0

    def acc(u):
        return np.linalg.solve(M, B @ u - h)

    def cost(x):
        res = c.output_residual(ref, q, v, acc(x[:4]), cc) - K
        return res @ res + c.clf.weight * x[4] ** 2

    def F(x):
        return c.robot.reaction(q, v, acc(x[:4]))

    g = [lambda x, i=i: x[i] - lim.torque for i in range(4)] + [lambda x, i=i: -x[i] - lim.torque for i in range(4)]
    g += [lambda x: -x[4], lambda x: c.decay(rho, q, v, x[:4], cc)[1] + c.rate * V - x[4],
          lambda x: lim.normal_force - F(x)[1], lambda x: F(x)[0] - lim.mu * F(x)[1],
          lambda x: -F(x)[0] - lim.mu * F(x)[1]]
    x = np.r_[u, delta]

    def grad(fn):
        return np.array([(fn(x + 1e-4 * e) - fn(x - 1e-4 * e)) / 2e-4 for e in np.eye(5)])

    values = np.array([fn(x) for fn in g])
    scale = np.array([1.0] * 9 + [max(1.0, abs(c.rate * V))] + [lim.normal_force] * 3)
    active = [i for i in range(len(g)) if values[i] > -1e-6 * scale[i]]
    G = np.array([grad(g[i]) for i in active]).reshape(len(active), 5)
    df = grad(cost)
    _, res = nnls(G.T, -df) if active else (None, np.linalg.norm(df))
    return float(np.max(values / scale)), float(res / max(1.0, np.linalg.norm(df)))


@pytest.mark.parametrize("nominal", ["io", "zero"])
def test_the_qp_is_the_independently_solved_problem(ctx, gait, near, nominal):
    """Where the limits act (a torque bound of 15 N m from a perturbed state), the CLF-QP's torque
    meets the optimality (KKT) conditions of the problem written from its definition."""
    from biped_oc.design import ControlLimits

    d = clf_design(ctx, 2, c=1.0, weight=10.0, nominal=nominal).with_(limits=ControlLimits(torque=15.0))
    c = Controller.from_design(ctx.robot, gait, d)
    q, v = near
    cc = c.correction_coefficients(*gait.evaluate(0.0)[:2])  # the orbit's: w = 0, eta = (y, dy)
    acted = 0
    for rho in (0.02, 0.08, 0.15):
        sol = c.solve(rho, q, v, c=cc)
        if sol.status.startswith("clf"):
            acted += 1
            V, Vdot = c.decay(rho, q, v, sol.u, cc)
            delta = max(0.0, Vdot + c.rate * V)  # the least relaxation of the torque found
            violation, kkt = _kkt_residual(c, rho, q, v, cc, sol.u, delta)
            assert violation < 1e-7 and kkt < 1e-6, (rho, violation, kkt)
            # and not at another torque: a step away breaks the optimality conditions
            assert max(_kkt_residual(c, rho, q, v, cc, sol.u + 0.05 * np.array([0, 1, -1, 1]), delta)) > 1e-4
    assert acted >= 2


def test_nominal_zero_without_limits_is_the_relaxed_min_norm_law(ctx, gait, near):
    """Nominal "zero" where no limit acts: the outputs' highest derivative e^(r) is the closed-form
    relaxed min-norm law of the decay (Freeman and Kokotovic), to 1e-8."""
    c = Controller.from_design(ctx.robot, gait, clf_design(ctx, 2, c=1.5, weight=50.0, nominal="zero"))
    q, v = near
    cc = c.correction_coefficients(*gait.evaluate(0.0)[:2])
    checked = 0
    for rho in (0.01, 0.03, 0.06, 0.1):
        sol = c.solve(rho, q, v, c=cc)
        if sol.status != "clf":
            continue
        eta = c.eta(rho, q, v, cc)
        V, Vdot0, g = c.lyapunov(eta)
        K = c._gain_term(eta)
        mu = c.output_residual(c._reference(rho), q, v, sol.a, cc) - K  # e^(r)
        a = Vdot0 + g @ K + c.rate * V
        if np.max(np.abs(sol.u)) < c.limits.torque - 1e-6:
            assert mu == pytest.approx(min_norm(a, g, c.clf.weight), abs=1e-8)
            checked += 1
    assert checked >= 1
    assert np.array_equal(min_norm(-1.0, np.ones(4), 1.0), np.zeros(4))


@pytest.mark.parametrize("case", CASES)
@pytest.mark.parametrize("torque", [100.0, 5.0])
def test_nominal_zeros_closed_form_is_the_qps_minimizer_and_yields_to_it_where_a_limit_binds(ctx, gait, case, torque):
    """Nominal "zero" takes the relaxed min-norm law in closed form where its torque and reaction
    are within the limits: there it meets the optimality (KKT) conditions of the problem written
    from its definition, and DAQP's solution of the same QP is the same torque (to 1e-8); where a
    limit binds (a 5 N m bound) the closed form's torque is out of it and the law is the QP's,
    within the bound."""
    from biped_oc.design import ControlLimits

    d = clf_design(ctx, case, c=1.5, weight=50.0, nominal="zero").with_(limits=ControlLimits(torque=torque))
    c = Controller.from_design(ctx.robot, gait, d)
    rng = np.random.default_rng(5)
    cc = c.correction_coefficients(*gait.evaluate(0.0)[:2])
    closed = bound = 0
    for rho in (0.01, 0.05, 0.1, 0.2, 0.3, 0.4):
        q, v, _ = gait.evaluate(rho)
        q, v = q + 0.005 * rng.standard_normal(5), v + 0.05 * rng.standard_normal(5)
        a_io, u_io, _, _, _, terms = c._law_with_terms(rho, q, v, cc, False)
        a_mn, u_mn = c._min_norm_law(rho, q, v, cc, terms)
        a_qp, u_qp, status = c._qp(rho, q, v, cc, u_io, terms)
        sol = c.solve(rho, q, v, c=cc)
        assert sol.status.startswith("clf") and status.startswith("clf")
        if c._feasible(q, v, a_mn, u_mn):
            np.testing.assert_allclose(u_mn, u_qp, atol=1e-8)
            assert np.array_equal(sol.u, u_mn)
            V, Vdot = c.decay(rho, q, v, sol.u, cc)
            violation, kkt = _kkt_residual(c, rho, q, v, cc, sol.u, max(0.0, Vdot + c.rate * V))
            assert violation < 1e-7 and kkt < 1e-6, (rho, violation, kkt)
            closed += 1
        else:
            assert np.array_equal(sol.u, u_qp) and np.max(np.abs(sol.u)) <= torque + 1e-9
            bound += 1
    assert closed >= 4 if torque == 100.0 else bound >= 2


def test_design_entries_round_trip_and_refuse_what_does_not_belong(ctx):
    d = clf_design(ctx, 1, c=0.4, weight=200.0, nominal="zero")
    back = Design.from_dict(d.to_dict())
    assert back == d and back.clf == CLFParameters(0.4, 200.0, "zero") and back.limits == d.limits
    assert "CLF-QP (c 0.4, weight 200, nominal zero" in d.world_label()
    assert "clf" not in ctx.design(1, "physical").to_dict()  # other designs' entries are unchanged
    with pytest.raises(StateError, match="unknown CLF parameters"):
        Design.from_dict({**d.to_dict(), "clf": {"c": 1.0, "gamma": 2.0}})
    with pytest.raises(StateError, match="belong to the CLF-QP"):
        ctx.design(1, "physical").with_(clf=CLFParameters())
    with pytest.raises(StateError, match="nominal"):
        CLFParameters(nominal="sontag")
    with pytest.raises(StateError, match="CLF decay c = 0.0 is outside"):
        CLFParameters(c=0.0)
    with pytest.raises(StateError, match="time phase"):
        Controller.from_design(ctx.robot, ctx.gait, ctx.design(1, "physical_state").with_(controller="clf"))


@pytest.mark.parametrize("case", CASES)
def test_the_monodromy_is_the_io_laws_and_the_step_maps_agree(ctx, gait, case):
    """Near the orbit the CLF-QP (nominal "io") is the IO law: its monodromy is the constrained
    design's (whose finite-difference step map tests/test_constrained.py checks). With the
    post-impact correction the outputs start each step on their blend, so on the model even the
    min-norm law (nominal "zero", which has no Jacobian on the orbit) keeps eta = 0: its step map,
    by the full simulation from perturbed post-impact states, is the constrained design's (1e-9)."""
    from biped_oc.stability import monodromy, step_map

    qp = ctx.controller(case, "physical")
    io, zero = (Controller.from_design(ctx.robot, gait, clf_design(ctx, case, c=0.5, nominal=n)) for n in ("io", "zero"))
    assert monodromy(io).lambda_s == pytest.approx(monodromy(qp).lambda_s, rel=1e-12)
    q0, v0, _ = gait.evaluate(0.0)
    rng = np.random.default_rng(case)
    x = np.r_[q0, v0] + 1e-3 * rng.standard_normal(10)
    ref = step_map(qp, x, rtol=1e-10, atol=1e-11)
    assert np.abs(step_map(io, x, rtol=1e-10, atol=1e-11) - ref).max() < 1e-12
    assert np.abs(step_map(zero, x, rtol=1e-10, atol=1e-11) - ref).max() < 1e-9


@pytest.mark.parametrize("nominal, correction, caveat", [("zero", 0.0, True), ("io", 0.0, False), ("zero", 0.3, False)])
def test_the_monodromy_describes_the_law_unless_it_says_it_does_not(ctx, gait, nominal, correction, caveat):
    """Against the finite-difference step map along a direction (the full simulation): nominal "io"
    at c = 2 > c_max without correction (its relaxed QP moves Phi by O(|eta|^3) near the orbit) and
    nominal "zero" with the correction (eta = 0 on the model) are the monodromy's step map; nominal
    "zero" without correction is not (its Jacobian on the orbit is the feedforward's), and the
    monodromy says so among its violations."""
    from biped_oc.stability import monodromy, step_map

    d = ctx.design(1, "physical").with_(correction=correction, controller="clf",
                                        clf=CLFParameters(c=2.0, nominal=nominal))
    c = Controller.from_design(ctx.robot, gait, d)
    assert c.clf.c > c.c_max
    m = monodromy(c)
    q0, v0, _ = gait.evaluate(0.0)
    x = np.r_[q0, v0]
    dx = np.random.default_rng(1).standard_normal(10)
    dx /= np.linalg.norm(dx)
    h = 1e-5
    fd = (step_map(c, x + h * dx) - step_map(c, x - h * dx)) / (2 * h)
    err = np.abs(fd - m.step_map @ dx).max() / np.abs(fd).max()
    assert (err > 0.3) if caveat else (err < 1e-3), err
    assert any("does not describe it" in v for v in m.a2_violations) == caveat
