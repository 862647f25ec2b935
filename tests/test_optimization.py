"""Output optimization on short budgets: parameterizations, objective, checkpoints, executors."""

from __future__ import annotations

import json
from dataclasses import asdict

import numpy as np
import pytest

from biped_oc.controller import Controller
from biped_oc.exceptions import StateError
from biped_oc.optimization import (
    Settings,
    case1_outputs,
    case1_parameters,
    case2_outputs,
    case2_start,
    evaluate,
    optimize,
)
from biped_oc.design import shipped_outputs
from biped_oc.outputs import Outputs
from biped_oc.optimization.search import FINAL_INTERVALS
from biped_oc.stability import monodromy
from biped_oc.studies import SerialExecutor


def test_case1_parameterization_round_trip():
    rng = np.random.default_rng(3)
    for _ in range(5):
        x = rng.normal(size=5)
        out = case1_outputs(x)
        n = case1_parameters(out)
        assert abs(abs(n @ x) / np.linalg.norm(x) - 1.0) < 1e-12  # same direction
        assert np.allclose(out.Yp @ n, 0.0, atol=1e-12)
        assert abs(np.linalg.det(out.H_Tp)) == pytest.approx(1.0)  # orthogonal: nonsingular


def test_case1_depends_only_on_the_null_direction(robot, gait):
    """Scaling the parameter vector or changing the first row of H_Tp leaves the eigenvalues unchanged."""
    x = case1_parameters(shipped_outputs(1))
    a = monodromy(Controller(robot, gait, case1_outputs(x)))
    b = monodromy(Controller(robot, gait, case1_outputs(-3.7 * x)))
    out = shipped_outputs(1)
    H = out.H_Tp.copy()
    H[0] += np.array([0.3, -0.2, 0.1, 0.5, 0.05])
    c = monodromy(Controller(robot, gait, Outputs(H)))
    for m in (b, c):
        np.testing.assert_allclose(np.abs(m.step_eigenvalues[:2]), np.abs(a.step_eigenvalues[:2]), rtol=1e-8)


def test_case2_parameterization_keeps_H_Tp_and_is_nonsingular():
    H_Tp = shipped_outputs(1).H_Tp
    x = case2_start(H_Tp, 20.0)
    out = case2_outputs(H_Tp, x)
    assert out.case == 2
    np.testing.assert_allclose(out.Yv, out.Yp / 20.0, atol=1e-14)
    np.testing.assert_array_equal(out.H_Tp, H_Tp)


def test_settings_are_validated():
    with pytest.raises(ValueError, match="needs the fixed H_Tp"):
        Settings(case=2).validate()
    with pytest.raises(ValueError, match="objective"):
        Settings(objective="fastest").validate()
    with pytest.raises(ValueError, match=r"seed .* outside the allowed range \[1, inf\]"):
        Settings(seed=0).validate()


def _evaluate(ctx, settings, x):
    return evaluate(ctx, settings.parameterization(), settings.objective_spec(), x)


def test_paper_objective_is_lambda_s_and_penalizes_instability(robot, gait, ctx):
    s = Settings(case=1, intervals=160)
    x = case1_parameters(shipped_outputs(1))
    r = _evaluate(ctx, s, x)
    assert r.f == pytest.approx(monodromy(Controller(robot, gait, shipped_outputs(1))).lambda_s, rel=1e-9)
    bad = _evaluate(ctx, s, case1_parameters(Outputs(np.eye(5))))  # plain relative angles: unstable
    assert bad.f > 10 and not bad.stable


def test_short_run_decreases_objective_and_resumes_from_checkpoint(tmp_path, ctx):
    st = Settings(case=1, objective="paper", budget=48, seed=7, popsize=8, restarts=1, sigma0=0.02)
    ck = tmp_path / "ck.json"
    ex = SerialExecutor()
    res = optimize(st, ctx, ex, checkpoint=ck)
    # the start is a candidate: the result is never worse (both at the final resolution)
    start = evaluate(ctx, st.parameterization(), st.objective_spec(), st.start(), FINAL_INTERVALS).f
    assert res.best["lambda_s"] <= start + 1e-12
    assert res.best["lambda_s"] < 0.5 * start  # it decreases (hand_picked 0.373: the search finds ~0.15)
    assert res.history[-1]["best_f"] <= res.history[0]["gen_min"]
    assert ex.calls <= res.evaluations  # every candidate evaluated at most once (cache)
    # the checkpoint holds every evaluation; a rerun replays them without recomputing
    stored = json.loads(ck.read_text())
    assert len(stored["evaluations"]) == res.evaluations
    ex2 = SerialExecutor()
    res2 = optimize(st, ctx, ex2, checkpoint=ck)
    assert ex2.calls == 0
    assert res2.best["x"] == res.best["x"]
    # an "interrupted" run: keep only the first half of the evaluations, then resume
    keep = dict(list(stored["evaluations"].items())[: res.evaluations // 2])
    ck.write_text(json.dumps({"settings": stored["settings"], "evaluations": keep}))
    ex3 = SerialExecutor()
    res3 = optimize(st, ctx, ex3, checkpoint=ck)
    assert ex3.calls == res.evaluations - len(keep)
    assert res3.best["x"] == res.best["x"]  # the same seeded run


def test_an_interrupted_run_keeps_its_evaluations_and_a_replay_does_not_rewrite(tmp_path, ctx):
    class Interrupted(SerialExecutor):
        def submit(self, fn, *args, **kwargs):
            if self.calls == 20:
                raise KeyboardInterrupt  # the user stops the run
            return super().submit(fn, *args, **kwargs)

    st = Settings(case=1, objective="paper", budget=48, seed=7, popsize=8, restarts=1, sigma0=0.02)
    ck = tmp_path / "ck.json"
    with pytest.raises(KeyboardInterrupt):
        optimize(st, ctx, Interrupted(), checkpoint=ck)
    # written on the way out: the start and the two generations that finished (the third was cut)
    assert len(json.loads(ck.read_text())["evaluations"]) == 1 + 2 * 8
    res = optimize(st, ctx, SerialExecutor(), checkpoint=ck)  # resumes: 20 replayed, the rest evaluated
    stamp = ck.stat().st_mtime_ns
    again = SerialExecutor()
    assert optimize(st, ctx, again, checkpoint=ck).best["x"] == res.best["x"]
    assert again.calls == 0 and ck.stat().st_mtime_ns == stamp  # a pure replay writes nothing


def test_checkpoint_with_other_settings_or_gait_is_refused(tmp_path, ctx):
    ck = tmp_path / "ck.json"
    ck.write_text(json.dumps({"settings": asdict(Settings(seed=99)), "evaluations": {}}))
    with pytest.raises(ValueError, match="other settings"):
        optimize(Settings(seed=1, budget=8, restarts=1), ctx, SerialExecutor(), checkpoint=ck)
    ck.write_text(json.dumps({"settings": asdict(Settings(seed=1, budget=8, restarts=1)), "gait_digest": "0" * 64,
                              "evaluations": {}}))
    with pytest.raises(ValueError, match="for another gait"):
        optimize(Settings(seed=1, budget=8, restarts=1), ctx, SerialExecutor(), checkpoint=ck)


def test_result_file_round_trip(tmp_path, ctx):
    from biped_oc.io import write_json_atomic

    st = Settings(case=1, budget=16, popsize=8, restarts=1, seed=2)
    res = optimize(st, ctx, SerialExecutor())
    path = write_json_atomic(tmp_path / "r.json", res.to_dict())
    d = json.loads(path.read_text())
    assert d["settings"] == asdict(st)
    assert d["best"]["gait_digest"] and d["versions"]["pin"]
    out = Outputs(np.array(d["H_Tp"]), None if d["H_Tv"] is None else np.array(d["H_Tv"]))
    np.testing.assert_allclose(out.H_Tp, res.outputs.H_Tp)
    # the result as a design: tied to its robot and gait
    design = res.design()
    assert design.gait_digest == ctx.gait.digest() and design.robot_digest == ctx.robot.digest()
    np.testing.assert_array_equal(design.H_Tp, res.outputs.H_Tp)


def test_dask_executor_path(tmp_path, ctx):
    distributed = pytest.importorskip("distributed", reason="dask.distributed is not installed (pip install 'biped-oc[dask]')")
    with distributed.LocalCluster(n_workers=2, threads_per_worker=1, processes=True, dashboard_address=None) as cluster:
        with distributed.Client(cluster) as client:
            st = Settings(case=1, budget=16, popsize=8, restarts=1, seed=5)
            res = optimize(st, ctx, client.get_executor())
            ref = optimize(st, ctx, SerialExecutor())
    assert res.best["x"] == ref.best["x"]  # the executor does not change the run


def test_case1_start_is_the_hand_picked_direction():
    x = case1_parameters(shipped_outputs(1, "hand_picked"))
    np.testing.assert_allclose(Settings(case=1).start(0), x, rtol=0, atol=1e-15)


def test_searches_side_by_side_find_what_they_find_alone(ctx):
    """Two seeded searches run in threads on one pool give the results they give one after the
    other: each CMA-ES draws from its own generator, not numpy's global one."""
    import functools
    from concurrent.futures import ProcessPoolExecutor

    from biped_oc.studies import run_concurrently

    runs = [Settings(case=1, budget=48, seed=s, intervals=40, restarts=1) for s in (3, 4)]
    alone = [optimize(st, ctx, SerialExecutor()).best["x"] for st in runs]
    with ProcessPoolExecutor(2) as pool:
        together = run_concurrently([functools.partial(optimize, st, ctx, pool) for st in runs], pool)
    assert [r.best["x"] for r in together] == alone
    assert alone[0] != alone[1]


def test_a_designs_parameters_build_it_back(ctx):
    """Parameterization.parameters inverts Parameterization.design (a search's warm start)."""
    for case in (1, 2):
        d = ctx.designs.get("physical", case)
        st = Settings.of("robot", case=case, H_Tp=None if case == 1 else d.H_Tp.tolist())
        param = st.parameterization()
        back = param.design(param.parameters(d))
        a, b = Controller.from_design(ctx.robot, ctx.gait, d), Controller.from_design(ctx.robot, ctx.gait, back)
        q, v, _ = ctx.gait.evaluate(0.2)
        np.testing.assert_allclose(a.solve(0.2, q + 0.01, v).u, b.solve(0.2, q + 0.01, v).u, rtol=1e-9, atol=1e-9)
        assert back.Kp[0] == pytest.approx(d.Kp[0]) and back.correction == pytest.approx(d.correction)


def test_the_robot_objective_adds_its_walks(ctx):
    """The robot objective is the physical value plus w (1 - score); its score is the trial's walks
    (a robot that walks and settles 1, one that falls half its fraction of steps), and its s* is
    measured in the sampled loop."""
    from biped_oc.optimization.objectives import robot_score

    st = Settings.of("robot", case=2, H_Tp=ctx.designs.get("physical", 1).H_Tp.tolist(), robot_n=2, robot_steps=6,
                     robot_scales=[2.0])
    x = st.parameterization().parameters(ctx.designs.get("physical", 2))
    phys = Settings.of("physical", case=2, H_Tp=st.H_Tp)
    a = evaluate(ctx, st.parameterization(), st.objective_spec(), x)
    b = evaluate(ctx, phys.parameterization(), phys.objective_spec(), x)
    assert a.robot_score is not None and b.robot_score is None
    assert a.f == pytest.approx(b.f + (1.0 - a.robot_score))
    score, outcomes = robot_score(Controller.from_design(ctx.robot, ctx.gait, st.parameterization().design(x)),
                                  st.objective_spec().robot)
    assert len(outcomes) == 3 and outcomes[-1].scale == 2.0 and score == pytest.approx(a.robot_score)
    assert score == pytest.approx(np.mean([1.0 if o.ok else 0.5 * o.steps / 6 for o in outcomes]))
    assert st.walk_options().loop.rate == 1000.0 and phys.walk_options().loop.rate is None


def test_the_robot_objective_walks_its_terrains_too(ctx):
    """Each terrain of the trial is one more walk from the orbit (1 if it walked them all, half
    its fraction of steps if it fell): a flat one walks, a riser in front of the first landing trips."""
    from biped_oc.optimization.objectives import RobotTrial, robot_score
    from biped_oc.studies import TerrainOutcome

    c = ctx.controller(2)
    trial = RobotTrial(n=1, steps=2, rates=(1000.0,), sensors=False, terrains=("flat", "step:0.3:6"), terrain_steps=3)
    score, outcomes = robot_score(c, trial)
    assert len(outcomes) == 3 and all(isinstance(o, TerrainOutcome) for o in outcomes[1:])
    flat, trip = outcomes[1:]
    assert flat.walked and flat.steps == 3 and not trip.walked and "tripped" in trip.fall_reason and trip.steps == 0
    drawn = 1.0 if outcomes[0].ok else 0.5 * outcomes[0].steps / 2
    assert score == pytest.approx(np.mean([drawn, 1.0, 0.0]))
    st = Settings.of("robot", case=2, robot_terrains=["random:3"], robot_terrain_steps=7,
                     H_Tp=ctx.design(1).H_Tp.tolist())
    assert st.objective_spec().robot.terrains == ("random:3",) and st.objective_spec().robot.terrain_steps == 7


def test_the_clf_parameters_are_searched_with_the_outputs(ctx):
    """search_clf adds the CLF-QP's c and log10 weight to the parameters (clipped to their ranges),
    keeps the template's nominal, and needs controller='clf'."""
    from biped_oc.design import CLFParameters
    from biped_oc.optimization.objectives import CLF_C_RANGE

    d = ctx.design(2, "physical").with_(controller="clf", clf=CLFParameters(0.7, 30.0, "zero"))
    st = Settings.of("physical", case=2, H_Tp=d.H_Tp.tolist(), controller="clf", search_clf=True, clf_nominal="zero")
    p = st.parameterization()
    x = p.parameters(d)
    assert x.size == p.size == 20 + 4 and x[-2:] == pytest.approx([0.7, np.log10(30.0)])
    back = p.design(x)
    assert back.clf.c == pytest.approx(0.7) and back.clf.weight == pytest.approx(30.0) and back.clf.nominal == "zero"
    assert p.design(np.r_[x[:-2], 99.0, 1.0]).clf.c == CLF_C_RANGE[1]
    assert st.start(3).size == p.size and st.stds(x)[-2:].tolist() == pytest.approx([0.2 / st.sigma0, 1.0 / st.sigma0])
    with pytest.raises(StateError, match="needs controller='clf'"):
        Settings.of("physical", case=1, search_clf=True).validate()


@pytest.mark.parametrize("case", [1, 2])
def test_a_family_searched_on_fixed_outputs_keeps_them(ctx, case):
    """search_outputs=False: the vector is the gains and the CLF-QP's numbers only, every design it
    builds has the given H_Tp (and Case 2's H_Tv) bit for bit, a restart moves only those numbers,
    and the settings refuse what does not fit (no matrices, a stray H_Tv, nothing left to search)."""
    d = ctx.design(case, "robot").with_(controller="clf", clf={"c": 0.8, "weight": 50.0, "nominal": "zero"})
    H_Tv = None if case == 1 else d.H_Tv.tolist()
    st = Settings.of("robot", case=case, H_Tp=d.H_Tp.tolist(), H_Tv=H_Tv, search_outputs=False, controller="clf",
                     search_clf=True, clf_nominal="zero", Kp=float(d.Kp[0]), correction=d.correction)
    p = st.parameterization()
    x = p.parameters(d)
    assert p.n_outputs == 0 and x.size == p.size == 4
    assert x.tolist() == pytest.approx([np.log10(d.Kp[0]), d.correction, 0.8, np.log10(50.0)])
    for y in (x, st.start(0), st.start(2), x + [0.3, 0.1, -0.2, 1.0]):
        b = p.design(y)
        np.testing.assert_array_equal(b.H_Tp, d.H_Tp)
        assert (b.H_Tv is None) if case == 1 else np.array_equal(b.H_Tv, d.H_Tv)
    b = p.design(x + [0.3, 0.1, -0.2, 1.0])
    assert b.Kp[0] == pytest.approx(10 ** (x[0] + 0.3)) and b.clf.c == pytest.approx(0.6) and b.clf.nominal == "zero"
    assert st.stds(x).tolist() == pytest.approx([0.5 / st.sigma0, 0.1 / st.sigma0, 0.2 / st.sigma0, 1.0 / st.sigma0])
    with pytest.raises(StateError, match="needs H_Tp, and H_Tv in Case 2 only"):
        Settings.of("robot", case=case, H_Tp=d.H_Tp.tolist(), H_Tv=None if case == 2 else d.H_Tp.tolist(),
                    search_outputs=False, controller="clf", search_clf=True).validate()
    with pytest.raises(StateError, match="leaves nothing to search"):
        Settings.of("robot", case=case, H_Tp=d.H_Tp.tolist(), H_Tv=H_Tv, search_outputs=False,
                    search_gains=False).validate()
    if case == 2:
        with pytest.raises(StateError, match="H_Tv is fixed only with search_outputs=False"):
            Settings.of("robot", case=2, H_Tp=d.H_Tp.tolist(), H_Tv=H_Tv).validate()


def test_the_flip_term_costs_only_eigenvalues_left_of_its_floor():
    """w_flip adds w (-min Re lambda - FLIP_FLOOR) for a step-map eigenvalue left of -FLIP_FLOOR, nothing
    otherwise, and nothing at w_flip 0 (the default)."""
    from biped_oc.optimization.objectives import FLIP_FLOOR, Objective

    base = Objective("physical").value(0.5, 10.0, 50.0, True)
    flip = Objective("physical", w_flip=2.0)
    assert flip.value(0.5, 10.0, 50.0, True, np.array([0.5, -0.2])) == base
    assert flip.value(0.5, 10.0, 50.0, True, np.array([0.5, -0.6 + 0.1j])) == pytest.approx(base + 2.0 * (0.6 - FLIP_FLOOR))
    assert Objective("physical").value(0.5, 10.0, 50.0, True, np.array([-0.9])) == base
