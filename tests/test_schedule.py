"""The output schedule over the gait library's slope axis (biped_oc.optimization.schedule)."""

from __future__ import annotations

import json
import math

import numpy as np
import pytest

from biped_oc.context import Context
from biped_oc.exceptions import FileFormatError, StateError
from biped_oc.library import shipped_library
from biped_oc.optimization.schedule import design_schedule, on_gait
from biped_oc.schedule import (CAP, OutputSchedule, design_parameters, parameter_outputs, save_schedules, shipped_schedule,
                               with_outputs)
from biped_oc.simulation import simulate
from biped_oc.stability import monodromy

DEG = math.pi / 180


@pytest.fixture(scope="module")
def ctx():
    return Context.load("paper")


@pytest.fixture(scope="module", params=[1, 2])
def case_ctrl(ctx, request):
    return ctx.controller(request.param, "default")


def _node(lib, deg):
    slopes, gaits = lib._axes[1]
    i = int(np.argmin(abs(slopes - deg * DEG)))
    return float(slopes[i]), gaits[i]


def test_the_design_alone_is_unstable_on_the_steep_uphill_gait(ctx, case_ctrl):
    """The reason for the schedule: the +8 deg library gait's orbit under the design's own outputs."""
    s, g = _node(case_ctrl.adaptive(schedule=None).library, 8)
    assert monodromy(on_gait(case_ctrl, g)).lambda_s > 3.0


def test_shipped_schedule_is_stable_at_every_node_and_the_design_at_zero(ctx, case_ctrl):
    ad = case_ctrl.adaptive()
    sched = ad.schedule
    assert isinstance(sched, OutputSchedule) and sched.design.case == case_ctrl.design.case
    slopes, gaits = ad.library._axes[1]
    assert np.allclose(sched.slopes, slopes)
    x0 = design_parameters(case_ctrl.design)
    i0 = int(np.flatnonzero(slopes == 0.0)[0])
    assert np.allclose(sched.params[i0], x0 / np.linalg.norm(x0) if case_ctrl.design.case == 1 else x0, atol=1e-15)
    assert 8 * DEG in [round(s / DEG) * DEG for s in sched.tuned()]
    for s, g in zip(slopes, gaits):  # the schedule's own outputs on each gait (recomputed, not read from the file)
        lam = monodromy(with_outputs(on_gait(case_ctrl, g), sched.outputs(s))).lambda_s
        assert lam <= CAP + 1e-6, (s / DEG, lam)


def test_interpolation_is_exact_at_nodes_linear_between_and_clamped(ctx, case_ctrl):
    sched = case_ctrl.adaptive().schedule
    for i, s in enumerate(sched.slopes):
        assert np.array_equal(sched.parameters(s), sched.params[i])
    a, b = sched.slopes[-2], sched.slopes[-1]
    assert np.allclose(sched.parameters(0.25 * a + 0.75 * b), 0.25 * sched.params[-2] + 0.75 * sched.params[-1])
    assert np.array_equal(sched.parameters(1.0), sched.params[-1])
    assert np.array_equal(sched.parameters(-1.0), sched.params[0])
    if case_ctrl.design.case == 1:  # one sign: the blend of two unit directions never passes near 0
        assert np.all(np.linalg.norm(sched.params[:-1] + sched.params[1:], axis=1) > 1.0)


def test_the_schedules_parameters_give_the_designs_closed_loop(ctx, case_ctrl):
    """The schedule interpolates effective parameters: the design's own, rebuilt into outputs by
    the schedule's map, give its torque at a state off the orbit (the gauge the interpolation relies
    on); at slope 0 the step controller has the design's outputs themselves."""
    ad = case_ctrl.adaptive()
    at_zero = ad.for_environment(0.0, 0.0).outputs
    assert np.array_equal(at_zero.H_Tp, case_ctrl.outputs.H_Tp)
    assert (at_zero.H_Tv is None) == (case_ctrl.outputs.H_Tv is None)
    assert at_zero.H_Tv is None or np.array_equal(at_zero.H_Tv, case_ctrl.outputs.H_Tv)
    rebuilt = with_outputs(case_ctrl, parameter_outputs(case_ctrl.design, design_parameters(case_ctrl.design)))
    assert not np.allclose(rebuilt.outputs.H_Tp, case_ctrl.outputs.H_Tp) or case_ctrl.design.case == 2
    q, v, _ = case_ctrl.gait.evaluate(0.2)
    q, v = q + 0.01, v - 0.05
    assert np.allclose(rebuilt.torque(0.2, q, v), case_ctrl.torque(0.2, q, v), rtol=0, atol=1e-9)


def test_walks_the_steep_uphill_orbit_that_the_design_falls_from(ctx):
    """Case 1 on the +8 deg library gait, from its own orbit, on its own slope: the design's outputs
    fall within 14 steps (errors x4.5 per step); the schedule's walk 20 and stay on the orbit."""
    c = ctx.controller(1, "default")
    ad = c.adaptive()
    s, g = _node(ad.library, 8)
    q0, v0, _ = g.evaluate(0.0)
    plain = simulate(c.with_gait(g), q0, v0, steps=20, world="physical", slope=s)
    assert plain.fell
    sched = with_outputs(c.with_gait(g), ad.schedule.outputs(s))
    r = simulate(sched, q0, v0, steps=20, world="physical", slope=s)
    assert not r.fell
    assert np.linalg.norm(np.r_[r.steps[-1].q_plus - q0, r.steps[-1].v_plus - v0]) < 1e-5


def test_trend_prediction_extrapolates_the_slope(ctx):
    """On a 1 deg per step ramp the trend prediction gives the next step's slope, the last one's lags by one."""
    c = ctx.controller(2, "default")
    q0, v0, _ = c.gait.evaluate(0.0)
    ramp = lambda k: -(k + 1) * DEG  # noqa: E731
    last = simulate(c.adaptive(), q0, v0, steps=5, world="physical", slope=ramp)
    trend = simulate(c.adaptive(predict="trend"), q0, v0, steps=5, world="physical", slope=ramp)
    est_last = [s.estimate[1] / DEG for s in last.steps[1:]]
    est_trend = [s.estimate[1] / DEG for s in trend.steps[1:]]
    assert np.allclose(est_last, [-k for k in range(1, 5)], atol=1e-6)
    # steps 1 and 2 read 1 and 2 deg (one change only: no trend yet), then 4 and 5: the ramp's own
    assert np.allclose(est_trend, [-1, -2, -4, -5], atol=1e-6)
    assert trend.settings["library"]["predict"] == "trend" and last.settings["library"]["predict"] == "last"
    assert last.settings["library"]["schedule"]["case"] == 2


def test_schedule_none_is_the_plain_library(ctx):
    c = ctx.controller(1, "default")
    assert c.adaptive(schedule=None).schedule is None
    step = c.adaptive(schedule=None).for_environment(0.0, 6 * DEG)
    assert step.outputs is c.outputs


def test_bad_input(ctx, tmp_path, monkeypatch):
    c = ctx.controller(1, "default")
    with pytest.raises(StateError, match="predict must be one of"):
        c.adaptive(predict="oracle")
    with pytest.raises(StateError, match="schedule must be"):
        c.adaptive(schedule="mine")
    with pytest.raises(StateError, match="needs a gait library"):
        c.for_environment(0.0, 0.0)
    sched = c.adaptive().schedule
    with pytest.raises(StateError, match="parameters at each of its nodes"):
        OutputSchedule(c.design, sched.slopes, sched.params[:, :3])
    with pytest.raises(StateError, match="must increase"):
        OutputSchedule(c.design, sched.slopes[::-1], sched.params)
    with pytest.raises(StateError, match="finite"):
        OutputSchedule(c.design, sched.slopes, sched.params * np.nan)
    with pytest.raises(StateError, match="nonzero"):
        OutputSchedule(c.design, sched.slopes, np.vstack([np.zeros((1, 5)), sched.params[1:]]))
    at_zero = np.array(sched.params)
    at_zero[int(np.flatnonzero(sched.slopes == 0.0)[0])] = sched.params[-1]
    with pytest.raises(StateError, match="at slope 0 must be the design's own"):
        OutputSchedule(c.design, sched.slopes, at_zero)
    with pytest.raises(StateError, match="slope must be finite"):
        sched.outputs(float("nan"))
    with pytest.raises(StateError, match="tuned for the design"):  # the Case 2 design's schedule
        c.adaptive(schedule=ctx.controller(2, "default").adaptive().schedule)
    other = ctx.controller(1, "default", Kd=2.0 * c.Kd)  # another closed loop: the shipped schedule is not its
    assert other.adaptive().schedule is None
    with pytest.raises(StateError, match="tuned for the design"):
        other.adaptive(schedule=sched)
    with pytest.raises(FileFormatError, match="another"):  # a Case 1 schedule read for the Case 2 design
        OutputSchedule.from_dict(sched.to_dict(), ctx.controller(2, "default").design)
    with pytest.raises(StateError, match="relative degree"):
        with_outputs(c, ctx.controller(2, "default").outputs)
    # a file for another library is not used; a file of another format is an error
    lib = shipped_library(c.gait)
    path = tmp_path / "paper_schedules.json"
    save_schedules(path, ctx.robot, lib, [sched])
    rec = json.loads(path.read_text())
    monkeypatch.setattr("biped_oc.schedule.schedules_path", lambda robot: path)
    assert shipped_schedule(c, lib) is not None
    rec["library"] = "0" * 16
    path.write_text(json.dumps(rec))
    assert shipped_schedule(c, lib) is None
    rec["format"] = "something else"
    path.write_text(json.dumps(rec))
    with pytest.raises(FileFormatError, match="not a biped_oc output schedule"):
        shipped_schedule(c, lib)


def test_design_schedule_tunes_only_what_exceeds_the_cap(ctx, monkeypatch):
    """A schedule tuned afresh on a two-node library (0 and +4 deg, Case 1; 150 evaluations, a
    quarter of the shipped tuning's budget): the +4 deg node is re-tuned below the cap, near the
    design's parameters."""
    from biped_oc.library import GaitLibrary

    monkeypatch.setattr("biped_oc.optimization.schedule._MAX_EVALUATIONS", {1: 150, 2: 2000})

    c = ctx.controller(1, "default")
    full = c.adaptive().library
    s4, g4 = _node(full, 4)
    lib = GaitLibrary(full.base, {}, {s4: g4})
    sched = design_schedule(c, lib)
    before, after = sched.info["lambda_before"], sched.info["lambda_after"]
    assert before[1] > 1.0 and after[1] <= CAP and before[0] == after[0] < CAP
    x0 = design_parameters(c.design)
    assert 0 < np.linalg.norm(sched.params[1] - x0) < 0.3
    assert np.allclose(parameter_outputs(c.design, sched.params[0]).Yp @ x0, 0, atol=1e-12)  # the design's null direction
    assert np.allclose(sched.params[0], x0, atol=1e-15)


def test_trend_prediction_extrapolates_only_a_steady_change():
    from biped_oc.simulation import TREND_TOLERANCE, trend_prediction

    assert trend_prediction([0.02]) == 0.02 and trend_prediction([0.0, 0.02]) == 0.02
    assert trend_prediction([0.0, 0.01, 0.02]) == pytest.approx(0.03)  # a ramp
    assert trend_prediction([0.0, 0.0, -0.05]) == -0.05  # a single step read as a slope: not continued
    assert trend_prediction([0.0, -0.05, 0.0]) == 0.0  # and back
    d = TREND_TOLERANCE
    assert trend_prediction([0.0, 0.01, 0.02 + 0.9 * d]) == pytest.approx(0.03 + 1.8 * d)
    assert trend_prediction([0.0, 0.01, 0.02 + 1.1 * d]) == 0.02 + 1.1 * d


@pytest.mark.parametrize("case", [1, 2])
def test_rabbits_schedule_stabilizes_its_downhill_gaits(case):
    """RABBIT's default is unstable on the library's downhill gaits; its shipped schedule is not."""
    c = Context.load("rabbit").controller(case, "default")
    ad = c.adaptive()
    s, g = _node(ad.library, -10)
    assert monodromy(on_gait(c, g)).lambda_s > 2.0
    assert monodromy(with_outputs(on_gait(c, g), ad.schedule.outputs(s))).lambda_s <= CAP + 1e-6
    assert -10 * DEG in [round(x / DEG) * DEG for x in ad.schedule.tuned()]


def test_a_ramps_estimate_error_is_measured_against_what_each_prediction_aims_at(ctx):
    """The ramp study's estimate error: the slope of the step before ("last") or the step's own
    ("trend", from its fourth step): within 1e-6 deg both, on a physical-world ramp of -1 deg per step."""
    from biped_oc.studies import RampJob, WalkOptions, ramp

    c = ctx.controller(1, "default")
    opts = WalkOptions(rtol=1e-7, atol=1e-8, start_tolerance=0.03, world="physical")
    for predict in ("last", "trend"):
        out = ramp(RampJob(c.adaptive(predict=predict), "slope", -DEG, 6, opts))
        assert out.steps == 6 and out.estimate_error < 1e-6 * DEG, (predict, out.estimate_error)
