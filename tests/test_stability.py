"""Tests of :mod:`biped_oc.stability`: the monodromy matrix of eq. (21) and criterion A1-A3.

References used here, all independent of the code under test:

* linear systems with a known transition matrix for :func:`flow_monodromy`: a constant
  Jacobian (``expm(J T)``, :func:`scipy.linalg.expm`) and a rotating one,
  ``J(t) = P(t) D P(t)^T + W`` with ``P(t) = expm(t W)``, ``W`` skew, whose transition
  matrix is ``P(t) expm(D t)`` (``z = P e^{Dt} c`` gives ``z' = (P' P^-1 + P D P^-1) z``
  and ``P' P^-1 = W``);
* the full nonlinear hybrid simulation: central finite differences of one simulated
  step (:func:`step_map_jacobian_fd`) for the step map, and of the simulated landing
  time for the phase row of ``Phi`` (the saltation's time component);
* structure that holds exactly whatever the orbit: the flow direction is the unit
  eigenvector, a phase offset at the landing is annihilated by the jump, post-impact
  states keep the trailing foot on the ground, ``eig(Phi) = {1} + eig(DP)``;
* invariances: the output rows can be replaced by ``S @ rows`` (any invertible ``S``,
  scalar gains) and, in Case 1, the first row of ``H_Tp`` is unused;
* the generic :class:`~biped_oc.outputs.OutputFunction` path against the batched
  :class:`~biped_oc.outputs.Outputs` path.

Measured on this machine (pin 4.1.0, numpy 2.4, scipy 1.17), 160 intervals unless said:

* constant J (stiff eigenvalue -4e4, cond(V) = 15): relative error 3e-12 (bound 1e-10);
  rotating J: order 5.0 without the stiff eigenvalue, order 3.0 with it;
* Radau IIA loses order on stiff time-varying problems (stage order 3): Case 1 (double
  pole at -200 1/s, ``|h lambda| = 0.7``) converges at order 5, Case 2 (pole at
  -K_p = -40000 1/s, ``|h lambda| = 145``) at order 3: ``|lambda_s(160) - lambda_s(640)|``
  is 9.7e-7 in Case 1 and 3.0e-6 in Case 2 (3.6e-7 at 320 intervals);
* unit eigenvalue at 640 intervals: ``|lambda - 1|`` 1.7e-10 (Case 1), 3.4e-10 (Case 2);
* finite differences of the simulation (eps 3e-6, rtol 1e-11; DOP853 in Case 1, Radau in
  Case 2): step eigenvalues within 7.6e-6 of the monodromy's, Jacobians within 4e-8 of
  the largest entry. The eigenvalues of DP are ill-conditioned (condition numbers
  800-4600, entries up to 370): Radau at eps 1e-5, rtol 1e-9 gives the Jacobian to 3e-7
  but Case 1's eigenvalues only to 1.2e-3;
* gauge change ``S``: eigenvalues |lambda| > 1e-3 equal to 3e-11 (Case 2; matrices
  7e-11 relative, roundoff through the stiff stage solves), 4e-13 (Case 1); generic
  path: 3e-11 and 2e-12.

Run time ~80 s on two idle cores, almost all in the 80 simulated steps of the finite
differences (two worker processes).
"""

from __future__ import annotations

import json
import multiprocessing
from concurrent.futures import ProcessPoolExecutor

import numpy as np
import pytest
from scipy.linalg import expm, null_space
from scipy.optimize import linear_sum_assignment

from biped_oc.controller import Controller
from biped_oc.io import write_json_atomic
from biped_oc.model import NQ
from biped_oc.design import shipped_outputs
from biped_oc.outputs import OutputFunction, Outputs
from biped_oc.stability import (
    NX,
    RADAU_C,
    MonodromyResult,
    flow_monodromy,
    monodromy,
    orbit_grid,
    step_map_jacobian_fd,
)

#: Finite differences of the simulated step map: central step ``eps`` and integrator.
#: The step map's eigenvalues are ill-conditioned (condition numbers ~1e3 with entries
#: up to 370), so the Jacobian must be accurate to ~1e-8 relative: the error is
#: ~eps^2 (truncation, 3e-7 relative at eps = 1e-5) plus the integration error / eps.
#: Case 1 is not stiff (closed-loop poles at -200 1/s): DOP853 is ~100x more accurate
#: than Radau at equal rtol and faster. Case 2 (poles at -K_p = -4e4 1/s) needs Radau.
FD_OPTIONS = {
    1: {"eps": 3e-6, "rtol": 1e-11, "atol": 1e-12, "method": "DOP853"},
    2: {"eps": 3e-6, "rtol": 1e-11, "atol": 1e-12, "method": "Radau"},
}
#: Step eigenvalues of modulus above this are compared with the finite differences.
EIG_FLOOR = 1e-3
#: Intervals of the monodromy where a test needs it closer to the limit than the default.
FINE = 640


# --------------------------------------------------------------------------- helpers
def controller(robot, gait, outputs, **kw) -> Controller:
    return Controller(robot, gait, outputs, **kw)


def match_sets(a: np.ndarray, b: np.ndarray) -> float:
    """Largest distance between the complex numbers of ``a`` and ``b`` paired optimally."""
    cost = np.abs(np.asarray(a)[:, None] - np.asarray(b)[None, :])
    i, j = linear_sum_assignment(cost)
    return float(cost[i, j].max())


def significant(ev: np.ndarray, floor: float = EIG_FLOOR) -> np.ndarray:
    """The eigenvalues of modulus above ``floor`` (``ev`` sorted by decreasing modulus)."""
    return ev[np.abs(ev) > floor]


def perturbed_case1() -> Outputs:
    """A stable Case 1 output near the default: rows 1..4 of H_Tp moved by ~0.005.

    (lambda_s 0.53; the criterion is this sensitive: 0.01 already makes some draws unstable.)
    """
    rng = np.random.default_rng(2)
    H_Tp = shipped_outputs(1).H_Tp.copy()
    H_Tp[1:] += 0.005 * rng.standard_normal((4, NQ))
    return Outputs(H_Tp, name="perturbed case 1")


def case2_k10() -> Outputs:
    """Case 2 with ``H_Tp = 10 H_1``, ``H_Tv = H_1`` (H_1 the default Case 1 matrix)."""
    H1 = shipped_outputs(1).H_Tp
    return Outputs(10 * H1, H1, name="case 2, k = 10")


OUTPUT_SETS = {
    "case1": lambda: shipped_outputs(1),
    "case2": lambda: shipped_outputs(2),
    "case1_perturbed": perturbed_case1,
    "case2_k10": case2_k10,
}


def gauge(outputs: Outputs, S: np.ndarray, first_row) -> Outputs:
    """Same closed loop, other output rows: ``[first_row; S @ H[1:]]`` for H_Tp and H_Tv."""
    H_Tp = np.vstack([first_row, S @ outputs.H_Tp[1:]])
    H_Tv = None if outputs.case == 1 else np.vstack([first_row[::-1], S @ outputs.H_Tv[1:]])
    return Outputs(H_Tp, H_Tv)


class Delegating(OutputFunction):
    """An :class:`OutputFunction` that is not an :class:`Outputs`: the generic path."""

    def __init__(self, inner: Outputs):
        self.inner = inner
        self.relative_degree = inner.relative_degree

    def derivatives(self, ref, q, v, a):
        return self.inner.derivatives(ref, q, v, a)

    def jacobians(self, ref, q, v, a):
        return self.inner.jacobians(ref, q, v, a)


# --------------------------------------------------------------------------- flow_monodromy on linear systems
def _real_block_diagonal(blocks) -> np.ndarray:
    """Real matrix with eigenvalues ``a`` (1-tuples) and ``a +- i b`` (2-tuples)."""
    n = sum(len(b) for b in blocks)
    D, i = np.zeros((n, n)), 0
    for b in blocks:
        if len(b) == 1:
            D[i, i] = b[0]
        else:
            D[i : i + 2, i : i + 2] = [[b[0], b[1]], [-b[1], b[0]]]
        i += len(b)
    return D


STABLE_BLOCKS = [(-0.5, 3.0), (-2.0, 1.0), (-0.2,), (-1.0,), (-3.0,), (-5.0,), (-8.0,), (-12.0,), (-0.7,)]
STIFF = -4e4  # the order of -K_p
T_LIN = 0.6  # [s], about one step


def radau_nodes(T: float, m: int) -> np.ndarray:
    h = T / m
    return ((np.arange(m)[:, None] + RADAU_C[None, :]) * h).ravel()


def test_flow_monodromy_constant_jacobian_is_expm():
    rng = np.random.default_rng(1)
    D = _real_block_diagonal([(STIFF,)] + STABLE_BLOCKS[:-1])
    V = np.eye(NX) + 0.3 * rng.standard_normal((NX, NX))
    J = V @ D @ np.linalg.inv(V)
    exact = expm(J * T_LIN)
    m = 160
    Phi = flow_monodromy(np.tile(J, (3 * m, 1, 1)), T_LIN / m)
    assert np.abs(Phi - exact).max() / np.abs(exact).max() < 1e-10


def _rotating_system(stiff: bool, seed: int = 3):
    """(J(t) callable, exact transition matrix over T_LIN) of the rotating test system."""
    rng = np.random.default_rng(seed)
    W = rng.standard_normal((NX, NX))
    W = 0.5 * (W - W.T)
    D = _real_block_diagonal(([(STIFF,)] + STABLE_BLOCKS[:-1]) if stiff else STABLE_BLOCKS)

    def J(t):
        P = expm(t * W)
        return P @ D @ P.T + W

    return J, expm(T_LIN * W) @ expm(T_LIN * D)


@pytest.mark.parametrize("stiff, order_min, bound", [(False, 4.8, 1e-10), (True, 2.8, 1e-6)], ids=["nonstiff", "stiff"])
def test_flow_monodromy_time_varying_convergence(stiff, order_min, bound):
    """Order 5 on a non-stiff time-varying system; order 3 (the stage order) with an
    eigenvalue of -4e4, as in Case 2 (order reduction of Radau IIA, not a bug).

    Measured at 80 intervals: 3.0e-11 (non-stiff), 1.9e-7 (stiff).
    """
    J, exact = _rotating_system(stiff)
    errors = []
    for m in (10, 20, 40, 80):
        Phi = flow_monodromy(np.array([J(t) for t in radau_nodes(T_LIN, m)]), T_LIN / m)
        errors.append(np.abs(Phi - exact).max() / np.abs(exact).max())
    orders = np.log2(np.array(errors[:-1]) / np.array(errors[1:]))
    assert np.all(orders > order_min), (errors, orders)
    assert errors[-1] < bound


def test_flow_monodromy_odd_interval_count():
    """The pairwise product pads odd levels with the identity: odd counts follow the
    same C h^5 error curve as even ones (fitted at 10 intervals)."""
    J, exact = _rotating_system(False)

    def error(m):
        Phi = flow_monodromy(np.array([J(t) for t in radau_nodes(T_LIN, m)]), T_LIN / m)
        return np.abs(Phi - exact).max() / np.abs(exact).max()

    C = error(10) * 10**5
    for m in (7, 13, 33):
        assert error(m) < 2 * C * float(m) ** -5


# --------------------------------------------------------------------------- structure of Phi, the jump and DP
@pytest.fixture(scope="module", params=[1, 2], ids=["case1", "case2"])
def default_controller(request, robot, gait):
    return controller(robot, gait, shipped_outputs(request.param))


@pytest.fixture(scope="module")
def fine_result(default_controller) -> MonodromyResult:
    return monodromy(default_controller, FINE)


def test_exactly_one_unit_eigenvalue_the_flow_direction(default_controller, fine_result):
    ev = fine_result.eigenvalues
    near_one = np.abs(ev - 1.0)
    assert np.sum(near_one < 1e-8) == 1
    assert fine_result.unit_distance < 1e-8
    assert np.sort(np.abs(ev))[-2] < 0.5  # the others well inside the unit circle
    # its eigenvector is the vector field after the impact: Phi A_e+ = A_e+
    A_plus = orbit_grid(default_controller, FINE).A_plus
    Phi = fine_result.matrix
    assert np.linalg.norm(Phi @ A_plus - A_plus) < 1e-8 * np.linalg.norm(A_plus)


def test_saltation_matrix_structure(default_controller, robot, gait):
    grid = orbit_grid(default_controller, FINE)
    S = grid.saltation()
    # the flow before the jump goes to the flow after it (exactly, for any DG and psi_x)
    assert np.allclose(S @ grid.A_minus, grid.A_plus, rtol=0, atol=1e-12 * np.abs(grid.A_plus).max())
    # a phase offset at the landing changes nothing after it: the structural zero of Phi
    assert np.all(S[:, 0] == 0)
    # on the switching surface (psi_x z = 0) the jump is the reset's Jacobian
    qT, vT, _ = gait.evaluate(gait.T)
    DG = np.zeros((NX, NX))
    DG[1:, 1:] = robot.impact_jacobian(qT, vT)
    psi_x = np.r_[0.0, robot.swing_foot_height_gradient(qT), np.zeros(NQ)]
    tangent = null_space(psi_x[None, :])
    assert np.abs((S - DG) @ tangent).max() < 1e-12 * np.abs(S).max()
    # the new phase is minus the delay of the landing: row 0 is psi_x / (psi_x A_e-)
    assert np.allclose(S[0], psi_x / grid.a1, rtol=0, atol=1e-14)
    assert grid.a1 < 0


def test_phi_eigenvalues_are_one_and_the_step_map_eigenvalues(fine_result):
    assert match_sets(fine_result.eigenvalues, np.r_[1.0, fine_result.step_eigenvalues]) < 1e-8
    assert fine_result.lambda_s == pytest.approx(np.abs(fine_result.eigenvalues[1]), abs=1e-8)


def test_structural_zeros(default_controller, robot, gait, fine_result):
    Phi, DP = fine_result.matrix, fine_result.step_map
    sv = np.linalg.svd(Phi, compute_uv=False)
    assert sv[-1] < 1e-12 * sv[0]  # phase reset: rank 10
    # post-impact states keep the new trailing foot on the ground: n^T DP = 0
    q_plus, _, _ = gait.evaluate(0.0)
    n = np.r_[robot.swing_foot_height_gradient(q_plus), np.zeros(NQ)]
    assert np.linalg.norm(n @ DP) < 1e-10 * np.linalg.norm(n) * np.linalg.norm(DP)
    assert np.abs(fine_result.step_eigenvalues[-1]) < 1e-10


def test_step_map_is_phi_projected_along_the_flow(default_controller, fine_result):
    """DP w = Pi Phi (0, w) with Pi z = z[1:] - A_e+[1:] z[0]: the phase shift becomes a state shift."""
    A_plus = orbit_grid(default_controller, FINE).A_plus
    Phi, DP = fine_result.matrix, fine_result.step_map
    Pi = np.hstack([-A_plus[1:, None], np.eye(2 * NQ)])
    assert np.allclose(Pi @ A_plus, 0.0)
    assert np.allclose(DP, Pi @ Phi[:, 1:], rtol=0, atol=1e-14 * np.abs(DP).max())


# --------------------------------------------------------------------------- against the nonlinear simulation
def _fd_job(name: str):
    """Worker: the finite-difference step map and landing-time derivatives for one output set.

    Rebuilds robot, gait and controller (cheap) rather than shipping them. The landing
    times are recorded by a spy around :func:`biped_oc.simulation.simulate`, which
    :func:`step_map` calls in the order (+e_0, -e_0, +e_1, ...).
    """
    from biped_oc import simulation
    from biped_oc.gait import Gait
    from biped_oc.model import Biped

    robot = Biped.default()
    outputs = OUTPUT_SETS[name]()
    c = Controller(robot, Gait.default(robot), outputs)
    opts = dict(FD_OPTIONS[outputs.case])
    eps = opts.pop("eps")
    durations, original = [], simulation.simulate

    def spy(*args, **kwargs):
        res = original(*args, **kwargs)
        durations.append(res.steps[0].duration)
        return res

    simulation.simulate = spy
    try:
        DP = step_map_jacobian_fd(c, eps=eps, **opts)
    finally:
        simulation.simulate = original
    d = np.array(durations).reshape(2 * NQ, 2)
    return DP, (d[:, 0] - d[:, 1]) / (2 * eps)


@pytest.fixture(scope="module")
def fd_results():
    """{name: (DP_fd (10, 10), d duration / d x0 (10,))}: 80 simulated steps on two processes (~75 s)."""
    names = sorted(OUTPUT_SETS, key=lambda k: not k.startswith("case2"))  # the slower Radau runs first
    with ProcessPoolExecutor(max_workers=2, mp_context=multiprocessing.get_context("spawn")) as pool:
        return dict(zip(names, pool.map(_fd_job, names)))


#: Measured: eigenvalues within 7.6e-6; matrices within 4e-8 of the largest entry (370)
#: and landing-time derivatives within 1.2e-8 of theirs, against a monodromy at 640
#: intervals (at the default 160 its own error, 1.4e-6 in Case 2, dominates).
FD_EIG_TOL = 1e-4
FD_MATRIX_TOL = 2e-7
FD_TIME_TOL = 1e-7


@pytest.mark.slow
@pytest.mark.parametrize("name", list(OUTPUT_SETS))
def test_step_map_matches_simulation(name, fd_results, robot, gait):
    c = controller(robot, gait, OUTPUT_SETS[name]())
    res, fine = monodromy(c), monodromy(c, FINE)
    DP_fd, dT_dx0 = fd_results[name]
    ev_fd = np.linalg.eigvals(DP_fd)
    ev_fd = ev_fd[np.argsort(-np.abs(ev_fd), kind="stable")]
    ours = significant(res.step_eigenvalues)
    assert 2 <= ours.size <= 5
    assert match_sets(ours, ev_fd[: ours.size]) < FD_EIG_TOL
    assert np.abs(ev_fd[ours.size :]).max() < EIG_FLOOR  # the same count of significant ones
    assert np.abs(DP_fd - fine.step_map).max() < FD_MATRIX_TOL * np.abs(fine.step_map).max()
    # the phase row of Phi is minus the sensitivity of the landing time (the saltation's time part)
    assert np.abs(-fine.matrix[0, 1:] - dT_dx0).max() < FD_TIME_TOL * np.abs(dT_dx0).max()
    # the simulated steps also land on the post-impact set
    q_plus, _, _ = gait.evaluate(0.0)
    n = np.r_[robot.swing_foot_height_gradient(q_plus), np.zeros(NQ)]
    assert np.linalg.norm(n @ DP_fd) < 1e-9 * np.linalg.norm(n) * np.abs(DP_fd).max()


# --------------------------------------------------------------------------- invariances
@pytest.mark.parametrize("case", [1, 2])
def test_output_gauge_invariance(case, robot, gait):
    """Rows 1..4 of H_Tp (and H_Tv) replaced by S @ rows, row 0 replaced: the same closed loop."""
    rng = np.random.default_rng(7 + case)
    out = shipped_outputs(case)
    S = np.eye(NQ - 1) + 0.4 * rng.standard_normal((NQ - 1, NQ - 1))
    assert np.linalg.cond(S) < 50
    first = rng.standard_normal(NQ)
    ref = monodromy(controller(robot, gait, out))
    alt = monodromy(controller(robot, gait, gauge(out, S, first)))
    assert match_sets(significant(ref.step_eigenvalues), significant(alt.step_eigenvalues)) < 1e-9
    assert match_sets(ref.step_eigenvalues, alt.step_eigenvalues) < 1e-8  # incl. the ill-conditioned ~1e-5 cluster
    assert np.abs(alt.matrix - ref.matrix).max() < 1e-9 * np.abs(ref.matrix).max()
    assert alt.lambda_s == pytest.approx(ref.lambda_s, abs=1e-9)


def test_case1_first_row_of_H_Tp_is_unused(robot, gait):
    out = shipped_outputs(1)
    H_Tp = out.H_Tp.copy()
    H_Tp[0] = np.random.default_rng(5).standard_normal(NQ)
    a = monodromy(controller(robot, gait, out))
    b = monodromy(controller(robot, gait, Outputs(H_Tp)))
    assert np.array_equal(a.matrix, b.matrix)


def test_gauge_test_is_sensitive(robot, gait):
    """Control: mixing only the velocity rows of Case 2 changes the outputs and the eigenvalues."""
    out = shipped_outputs(2)
    S = np.eye(NQ - 1) + 0.4 * np.random.default_rng(9).standard_normal((NQ - 1, NQ - 1))
    H_Tv = np.vstack([out.H_Tv[0], S @ out.H_Tv[1:]])
    a = monodromy(controller(robot, gait, out))
    b = monodromy(controller(robot, gait, Outputs(out.H_Tp, H_Tv)))
    assert abs(a.lambda_s - b.lambda_s) > 1e-3


def test_orbit_grid_cache_is_per_robot(robot, gait):
    """Regression: the gait's grid cache was keyed on ``id(robot)`` alone, so a new robot
    could get a collected robot's id and silently reuse its grid (another slope)."""
    out = shipped_outputs(2)

    def lam(slope):
        return monodromy(controller(robot.with_environment(slope=slope), gait, out), 40).lambda_s

    expected = {s: lam(s) for s in (0.0, 0.05)}
    assert abs(expected[0.0] - expected[0.05]) > 1e-3
    for s in [0.05, 0.0] * 8:  # temporaries: ids are recycled without the fix
        assert lam(s) == pytest.approx(expected[s], rel=0, abs=1e-12)


# --------------------------------------------------------------------------- convergence, flags, paths
#: |lambda_s(160) - lambda_s(640)|: order 5 in Case 1, order 3 in Case 2 (see the module docstring).
CONVERGENCE_TOL = {1: 5e-6, 2: 5e-6}  # lambda_s error at 160 intervals (robust designs: 1.1e-6 / 1.0e-6 measured)


@pytest.mark.parametrize("case", [1, 2])
def test_convergence_in_intervals(case, robot, gait):
    c = controller(robot, gait, shipped_outputs(case))
    lam = {n: monodromy(c, n).lambda_s for n in (80, 160, 320, 640)}
    assert abs(lam[160] - lam[640]) < CONVERGENCE_TOL[case]
    assert abs(lam[320] - lam[640]) < 1e-6
    # observed order from the differences to the finest value
    order = np.log2(abs(lam[80] - lam[640]) / abs(lam[160] - lam[640]))
    assert order > (4.5 if case == 1 else 2.7)


def test_criterion_flags(robot, gait, tmp_path):
    for case in (1, 2):
        res = monodromy(controller(robot, gait, shipped_outputs(case)))
        assert res.a1_ok and res.a2_ok and res.a3_ok and res.stable
        assert res.a1 < 0 and res.a2_violations == []
        assert 0 < res.lambda_s < 1
        assert 1 < res.decoupling_cond < 1e8
    bad = monodromy(controller(robot, gait, Outputs(np.eye(NQ), name="identity")))
    assert bad.a1_ok and bad.a2_ok  # the gait's properties
    assert not bad.a3_ok and not bad.stable
    assert bad.lambda_s > 1
    assert bad.unit_distance < 1e-6  # the flow's eigenvalue is still there
    d = bad.to_dict()
    path = write_json_atomic(tmp_path / "monodromy.json", d)
    back = json.loads(path.read_text())
    assert back["A3"] is False and back["stable"] is False and back["A1"] is True
    assert back["lambda_s"] == pytest.approx(bad.lambda_s)
    assert back["intervals"] == 160
    ev = np.array(back["eigenvalues"]["real"]) + 1j * np.array(back["eigenvalues"]["imag"])
    assert np.allclose(ev, bad.eigenvalues)


@pytest.mark.parametrize("case", [1, 2])
def test_generic_output_path_matches_batched(case, robot, gait):
    out = shipped_outputs(case)
    wrapped = Delegating(out)
    assert not isinstance(wrapped, Outputs)
    a = monodromy(controller(robot, gait, out))
    b = monodromy(controller(robot, gait, wrapped))
    assert match_sets(significant(a.step_eigenvalues), significant(b.step_eigenvalues)) < 1e-10
    assert match_sets(a.step_eigenvalues, b.step_eigenvalues) < 1e-8
    assert np.abs(a.matrix - b.matrix).max() < 1e-10 * np.abs(a.matrix).max()
    assert b.stable == a.stable and b.decoupling_cond == pytest.approx(a.decoupling_cond, rel=1e-9)
