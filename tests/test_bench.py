"""Smoke tests of the bench's walk and s* measurements (``biped-oc bench``) on tiny settings.

Structure only: keys present, ratios positive, accuracy figures finite. No timing is
asserted (speed is measured by the bench, not by tests).
"""

from __future__ import annotations

import json
import math

import pytest

from biped_oc import bench
from biped_oc.controller import ConstrainedController
from biped_oc.simulation import simulate

WALK_KEYS = {"label", "case", "world", "controller", "steps_requested", "steps", "fell", "fall_reason",
             "simulated_s", "repeats", "reference", "methods"}
METHOD_KEYS = {"role", "method", "rtol", "atol", "label", "s", "times_s", "simulated_s", "rtf", "speedup",
               "steps", "fell", "fall_reason", "state_error", "time_error", "steps_compared", "same_outcome"}
S_STAR_KEYS = {"case", "controller", "world", "s_max", "tol", "steps", "executor", "repeats", "method", "s_star",
               "capped", "walks", "trials", "s", "times_s", "per_walk_s", "baseline", "speedup", "outcomes_agree"}


def positive(x) -> bool:
    return isinstance(x, float) and math.isfinite(x) and x > 0


@pytest.fixture(scope="module")
def walks(ctx):
    return bench.bench_walks(ctx, repeats=1, steps=1, cases=(1, 2))


@pytest.fixture(scope="module")
def star(ctx):
    return bench.bench_s_star(ctx, repeats=1, steps=1, tol=2.0)


def test_walks_structure(walks):
    assert [(r["case"], r["world"]) for r in walks] == [(1, "ideal"), (1, "physical"), (2, "ideal"), (2, "physical")]
    defaults = bench.simulate_defaults()
    for row in walks:
        assert WALK_KEYS <= row.keys()
        assert row["steps_requested"] == 1 and row["steps"] == 1 and not row["fell"]
        assert positive(row["simulated_s"])
        ref = row["reference"]
        assert (ref["method"], ref["rtol"], ref["atol"]) == ("Radau", bench.REF_RTOL, bench.REF_ATOL)
        assert positive(ref["s"]) and positive(ref["rtf"]) and positive(ref["speedup"])
        roles = {m["role"]: m for m in row["methods"]}
        assert roles.keys() == {"default", "baseline"}
        assert roles["default"]["method"] == defaults["method"] and roles["default"]["rtol"] == defaults["rtol"]
        assert (roles["baseline"]["method"], roles["baseline"]["rtol"]) == ("Radau", 1e-8)
        assert roles["baseline"]["speedup"] == 1.0
        for m in row["methods"]:
            assert METHOD_KEYS <= m.keys()
            assert len(m["times_s"]) == 1
            assert positive(m["s"]) and positive(m["rtf"]) and positive(m["speedup"])
            assert m["same_outcome"] and m["steps_compared"] == 1
            assert math.isfinite(m["state_error"]) and m["state_error"] >= 0
            assert math.isfinite(m["time_error"]) and m["time_error"] >= 0


def test_s_star_structure(star):
    assert S_STAR_KEYS <= star.keys()
    assert star["case"] == 2 and star["steps"] == 1 and star["world"]["name"] == "physical"
    assert star["walks"] == len(star["trials"]) >= 1
    assert star["trials"][0]["scale"] == bench.S_STAR_MAX
    assert 0.0 <= star["s_star"] <= bench.S_STAR_MAX
    assert positive(star["s"]) and positive(star["per_walk_s"]) and positive(star["speedup"])
    b = star["baseline"]
    assert b["method"] == "Radau" and positive(b["s"]) and positive(b["per_walk_s"])
    assert len(b["walk_times_s"]) == star["walks"]
    assert isinstance(star["outcomes_agree"], bool)


def test_tables_and_json(walks, star):
    text = "\n".join(bench.format_walks(walks) + bench.format_s_star(star))
    for row in walks:
        assert row["label"] in text
    assert "RT factor" in text and "speed-up" in text and "s* =" in text
    data = json.loads(bench.format_json({"walks": walks, "s_star": star}))
    assert len(data["walks"]) == 4 and data["s_star"]["walks"] == star["walks"]


@pytest.mark.parametrize("which", [bench.WALK_DESIGN, bench.PHYSICAL_DESIGN])
def test_counting_controller_keeps_the_design(ctx, which):
    base = ctx.controller(2, which)
    c = bench.counting_controller(base)
    assert isinstance(c, type(base)) and c.design == base.design and c.correction == base.correction
    assert isinstance(c, ConstrainedController) == isinstance(base, ConstrainedController)
    q0, v0, _ = ctx.gait.evaluate(0.0)
    res = simulate(c, q0, v0, steps=1)
    assert not res.fell and c.n_rhs > 0 and c.n_jac > 0


def test_sampled_structure(ctx, monkeypatch):
    monkeypatch.setattr(bench, "SAMPLED_BASELINE_STEPS", 1)
    rows = bench.bench_sampled(ctx, repeats=1, steps=1, cases=(2,))
    assert len(rows) == 1 and rows[0]["case"] == 2
    loops = {e["loop"]: e for e in rows[0]["loops"]}
    assert loops["continuous loop (baseline)"]["vs_continuous"] == 1.0
    for e in loops.values():
        assert positive(e["s"]) and positive(e["rtf"]) and e["steps"] == 1 and not e["fell"]
    d = rows[0]["dop853"]
    assert d["steps"] == 1 and positive(d["rtf"]) and 0 <= d["state_error"] < 1e-5
    text = "\n".join(bench.format_sampled(rows))
    assert "DOP853 plant" in text and "sampled 1 kHz, 1 tick, sensors" in text
    assert bench.MUJOCO_LOOP in loops and bench.MUJOCO_LOOP in text  # the [test] extra brings MuJoCo


def test_qp_structure(ctx):
    """Part 6: both QPs timed at the same states, where both act; the CLF-QP has the relaxation
    as a fifth variable and the decay as a fourth row; the shipped robot and clf families at their
    own walks' QP states; the solver is put back afterwards."""
    from biped_oc import controller as ctrl_module

    solver = ctrl_module.solve_qp
    rows = bench.bench_qp(ctx, repeats=1, n=3, cases=(2,))
    assert ctrl_module.solve_qp is solver
    (row,) = rows
    assert row["states"] == 3 and (row["qp"]["variables"], row["qp"]["rows"]) == (4, 3)
    assert (row["clf"]["variables"], row["clf"]["rows"]) == (5, 4)
    assert set(row["shipped"]) == set(bench.SHIPPED_QPS) and row["shipped"]["clf"]["variables"] == 5
    for e in (row["qp"], row["clf"], *row["shipped"].values()):
        assert positive(e["law_us"]) and 0 < e["solve_us"] <= e["solve_us_max"] and e["solve_us"] < e["law_us"]
    assert "CLF-QP" in "\n".join(bench.format_qp(rows)) and "shipped 'clf'" in "\n".join(bench.format_qp(rows))


def test_bench_terrain_times_the_clearance_and_the_walks_on_it(ctx):
    """Part 7 on tiny settings: both event evaluations timed, four walks with their ratios per
    simulated second (the flat baseline's is 1), the table; the sample count restored after."""
    from biped_oc import simulation

    before = simulation.TERRAIN_EVENT_SAMPLES
    r = bench.bench_terrain(ctx, repeats=1, steps=1)
    assert simulation.TERRAIN_EVENT_SAMPLES == before
    assert r["line_us"] > 0 and r["terrain_us"] > 0 and r["segments"] > 100
    assert [w["walk"] for w in r["walks"]][0] == "flat ground (baseline)" and len(r["walks"]) == 4
    assert r["walks"][0]["per_simulated_s_vs_flat"] == pytest.approx(1.0)
    assert all(w["steps"] == 1 and not w["fell"] for w in r["walks"])
    text = "\n".join(bench.format_terrain(r))
    assert "event coordinates at one state" in text and "step ends only" in text


def test_fig2_states_carry_their_own_steps_correction(ctx):
    """Each state of the Fig. 2 walk comes with the correction coefficients of its own step: the
    second step's are those of the first landing's post-impact state, not the first step's."""
    import numpy as np

    from biped_oc.studies import BASIN_START_TOLERANCE, initial_state

    ctrl = ctx.controller(2, "robot")
    states = bench.fig2_states(ctrl)
    res = simulate(ctrl, *initial_state(ctrl.gait, 1.0), steps=2, world="physical", start_tolerance=BASIN_START_TOLERANCE)
    first, second = states[0][3], states[-1][3]
    assert first is not None and second is not None and not np.allclose(first, second)
    assert np.array_equal(first, ctrl.correction_coefficients(res.q[0], res.v[0]))
    assert np.array_equal(second, ctrl.correction_coefficients(res.steps[0].q_plus, res.steps[0].v_plus))


def test_a_shipped_family_without_qp_states_is_said_so(ctx):
    """The paper robot's Case 1 default is the IO law throughout its walks from 1-4 times the Fig. 2
    errors: it has no QP timing (None), and part 6 says why instead of a row of numbers."""
    assert bench.own_qp_times(ctx.controller(1, "robot"), 3, 1) is None
    e = {"variables": 5, "rows": 4, "law_us": 2.0, "solve_us": 1.0, "solve_us_max": 1.5}
    rows = [{"case": 1, "qp": e, "clf": e, "states": 3, "shipped": {"robot": None, "clf": {**e, "states": 3, "scale": 1.0}}}]
    text = "\n".join(bench.format_qp(rows))
    assert f"shipped 'robot': no QP in its walks from {bench.OWN_QP_RANGE} x" in text
    assert "(3 states of its walk from 1 x the Fig. 2 errors)" in text
