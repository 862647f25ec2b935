"""RABBIT through the whole chain, with files and flags only (no module knows it by name).

* its shipped gait (``Gait.default(rabbit)``) is an exact orbit with the margins of the
  shipped gait request (:meth:`~biped_oc.gait_design.GaitSpec.robust`);
* its monodromy equals the finite-difference step map of the full simulation (both cases);
* its shipped designs exist for every family of the reproduction and the default ones walk
  the Fig. 2 experiment in the physical world inside the limits;
* a reduced chain runs on it from the command line: a short optimization, the stability
  report of the result and a walk, and the browser animation of its gait.

The model itself is checked against a closed form in ``test_rabbit_model.py``.
"""

from __future__ import annotations

import json
import multiprocessing
from concurrent.futures import ProcessPoolExecutor

import numpy as np
import pytest

from biped_oc.cli import main
from biped_oc.context import Context
from biped_oc.exceptions import IdentityError
from biped_oc.gait_design import GaitSpec, check_gait
from biped_oc.reproduce import DERIVED, DESIGN_RUNS
from biped_oc.robots import load_robot
from biped_oc.simulation import World
from biped_oc.stability import monodromy, step_map_jacobian_fd
from biped_oc.studies import fig2_walk

FD = {1: dict(eps=1e-5, rtol=1e-11, atol=1e-12, method="DOP853"),  # Case 1 is not stiff (poles at -200 1/s)
      2: dict(eps=1e-5, rtol=1e-10, atol=1e-11, method="Radau")}


@pytest.fixture(scope="module")
def rabbit():
    return load_robot("rabbit")


@pytest.fixture(scope="module")
def rctx(rabbit):
    return Context.load(rabbit)


def test_the_shipped_gait_is_exact_and_has_its_margins(rabbit, rctx, tmp_path):
    g = rctx.gait
    assert np.max(np.abs(g.periodicity_residual())) <= 1e-9
    spec = GaitSpec.robust()
    rep = check_gait(g, spec)
    assert rep["violations"] == []
    assert rep["min_window_clearance"] >= spec.clearance - 1e-6
    assert rep["max_friction_ratio"] <= spec.friction_path * spec.mu + 1e-6
    assert set(rep["band"]) == {str(f) for f in spec.band}
    for margins in rep["band"].values():  # landings 10 % early to 10 % late stay admissible (A2)
        assert margins["normal_impulse"] > 0 and margins["liftoff_speed"] > 0
    assert rep["speed"] == pytest.approx(0.6, rel=1e-6) and rep["step_length"] == pytest.approx(0.35, rel=1e-6)
    # the gait belongs to RABBIT: the paper robot refuses it
    g.save(tmp_path / "rabbit_gait.json")
    with pytest.raises(IdentityError, match="designed for robot"):
        Context.load("paper", tmp_path / "rabbit_gait.json")


def _fd_job(case: int):
    """Worker: the FD step map of RABBIT's paper design (rebuilt in the process)."""
    c = Context.load("rabbit").controller(case, "paper")
    return step_map_jacobian_fd(c, **FD[case])


@pytest.fixture(scope="module")
def fd_maps():
    with ProcessPoolExecutor(max_workers=2, mp_context=multiprocessing.get_context("spawn")) as pool:
        return dict(zip((2, 1), pool.map(_fd_job, (2, 1))))


@pytest.mark.slow
@pytest.mark.parametrize("case", [1, 2])
def test_the_monodromy_is_the_fd_step_map(case, rctx, fd_maps):
    """The step-map Jacobians agree to 1e-5 of their largest entry. RABBIT's step maps are far
    from normal (eigenvalue condition numbers 4e2-4e4 for the leading four), so their
    eigenvalues are compared within the first-order bound kappa_i ||DP - DP_fd||_2 of that
    difference (or 1e-4, whichever is larger): the dominant one of Case 1 (kappa 4e2) to 1e-4."""
    import scipy.linalg as sl

    m = monodromy(rctx.controller(case, "paper"), 320)
    DP = fd_maps[case]
    assert np.abs(DP - m.step_map).max() < 1e-5 * np.abs(DP).max()
    w, vl, vr = sl.eig(m.step_map, left=True, right=True)
    kappa = 1.0 / np.abs(np.sum(vl.conj() * vr, axis=0))
    bound = np.maximum(1e-4, 2.0 * kappa * np.linalg.norm(DP - m.step_map, 2))
    w_fd = np.linalg.eigvals(DP)
    for i in np.argsort(-np.abs(w))[:4]:
        assert np.min(np.abs(w_fd - w[i])) < bound[i], (w[i], bound[i])
    if case == 1:
        assert abs(np.max(np.abs(w_fd)) - m.lambda_s) < 1e-4
    assert m.stable and m.lambda_s < 1


def test_every_design_family_is_shipped(rctx):
    """Every family, and every derived design but physical_lean: no lean gain keeps RABBIT's
    lambda_s (reproduce.lean_gain; tests/test_design.py checks the rule on the shipped files)."""
    assert "physical_lean" not in rctx.designs.sets
    for family in list(DESIGN_RUNS) + [d for d in DERIVED if d != "physical_lean"]:
        for case in (1, 2):
            d = rctx.design(case, family)
            assert d.gait_digest == rctx.gait.digest()
    assert rctx.design(2, "default").name == "robot" and rctx.design(1, "default_state").phase == "state"


@pytest.mark.slow
@pytest.mark.parametrize("case", [1, 2])
def test_the_default_design_walks_fig2_physically(case, rctx):
    world = World.physical()
    res, walk = fig2_walk(rctx.controller(case), 1.0, 8, world=world)
    assert not res.fell, res.fall_reason
    assert walk.peak_torque <= world.torque_limit * (1 + 1e-9)
    assert np.all(res.F[:, 1] > 0) and np.all(np.abs(res.F[:, 0]) <= world.mu * res.F[:, 1] * (1 + 1e-9))
    assert walk.distances[-1] < walk.distances[0]


@pytest.mark.parametrize("extension, ok", [("polynomial", (True, True)), ("hold", (False, None))])
def test_the_default_walks_three_times_the_fig2_errors_at_1_khz_with_its_extension(rctx, extension, ok):
    """The sampled-loop target s* >= 3 (1 kHz, one tick of delay, physical world, the exact model):
    the shipped default (its polynomials continued beyond T, reproduce.choose_extension) walks 15
    steps and settles from 3 x the Fig. 2 errors in both cases; with the smooth stop the searches
    ran with, Case 1 does not (its second landing leaves the friction cone: A2; its Case 2, s* 3.11,
    is too near the edge to be asserted)."""
    from biped_oc.controller import Controller
    from biped_oc.simulation import Loop
    from biped_oc.studies import E_Q, E_V, WalkJob, WalkOptions, walk

    opts = WalkOptions(world=World.physical(), loop=Loop.sampled(1000.0, 1))
    for case, want in zip((1, 2), ok):
        d = rctx.design(case, "default")
        assert d.extension == "polynomial"
        if want is None:
            continue
        c = Controller.from_design(rctx.robot, rctx.gait, d.with_(extension=extension))
        out = walk(WalkJob(c, 3.0 * E_Q, 3.0 * E_V, 15, opts, scale=3.0))
        assert out.ok == want, (case, extension, out.reason)
        if not want:
            assert out.reason.startswith("A2 violated at landing")


@pytest.mark.slow
def test_a_reduced_chain_from_the_command_line(capsys, tmp_path):
    d = tmp_path / "designs.json"
    assert main(["optimize", "--robot", "rabbit", "--budget", "24", "32", "--workers", "1", "--no-checkpoint",
                 "--output", str(d)]) == 0
    capsys.readouterr()
    code = main(["stability", "--robot", "rabbit", "--design", f"{d}:paper", "--json"])
    rep = json.loads(capsys.readouterr().out)
    assert code == (0 if rep["case2"]["stable"] else 1) and rep["case1"]["stable"] and rep["case1"]["design"]["robot_digest"] == load_robot("rabbit").digest()
    assert main(["simulate", "--robot", "rabbit", "--design", f"{d}:paper", "--case", "1", "--steps", "2",
                 "--scale", "0", "--out", str(tmp_path / "sim")]) == 0  # from the orbit: a 56-evaluation design is weak
    assert "walked 2 steps" in capsys.readouterr().out
    html = tmp_path / "rabbit.html"
    assert main(["animate", "--robot", "rabbit", "--steps", "1", "--html", str(html)]) == 0
    assert html.stat().st_size > 1000
