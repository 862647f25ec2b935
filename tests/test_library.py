"""The gait library and the proprioceptive estimate (biped_oc.library): the library's gaits
are orbits of their environments, its references are exact at its gaits and linear between
them, the estimate reads a known force and slope back, and the adaptive controller walks a
push that the design alone does not."""

from __future__ import annotations

import json
import math
import pickle
from dataclasses import replace

import numpy as np
import pytest

from biped_oc.context import Context
from biped_oc.exceptions import FileFormatError, GaitError, StateError
from biped_oc.gait import Gait
from biped_oc.library import FORCES, SLOPES_DEG, GaitLibrary, estimate_environment, library_path, shipped_library
from biped_oc.simulation import World, simulate


@pytest.fixture(scope="module")
def ctx():
    return Context.load("paper")


@pytest.fixture(scope="module")
def lib(ctx):
    return shipped_library(ctx.gait)


def test_shipped_axes(lib):
    assert lib.forces.tolist() == sorted(FORCES + (0.0,))
    assert np.allclose(np.degrees(lib.slopes), sorted(SLOPES_DEG + (0.0,)), atol=1e-12)


def test_library_gaits_are_orbits_of_their_environments(ctx, lib):
    """Each gait: periodic to 1e-9 under its own force or slope, landing on its ground at T,
    the shipped gait's speed and step length, within the request's torque bound; and not an
    orbit of the flat world (a force changes the zero dynamics: the same curves are not
    periodic without it; a slope changes the ground: on flat ground the foot is not down at T)."""
    spec = ctx.gait.info["spec"]
    for k, axis in enumerate(lib._axes):
        for x, g in zip(*axis):
            qT, vT = g.evaluate(g.T)[:2]
            assert np.max(np.abs(g.periodicity_residual())) < 1e-9, x
            assert abs(g.robot.swing_foot_ground(qT, vT)[1]) < 1e-9, x
            assert g.T == ctx.gait.T and abs(g.step_length() - spec["step_length"]) < 1e-6, x
            assert g.info["report"]["peak_torque"] <= spec["torque_limit"] and not g.info["report"]["violations"]
            if x == 0.0:
                continue
            if k == 0:
                assert np.max(np.abs(Gait(ctx.robot, g.params).periodicity_residual())) > 1e-3, x
            else:
                assert abs(ctx.robot.swing_foot_ground(qT, vT)[1]) > 0.01, x


def test_reference_exact_at_gaits_and_linear_between(lib):
    F, gF = lib._axes[0]
    i = int(np.flatnonzero(F == -10.0)[0])
    assert lib.reference(-10.0, 0.0) is gF[i]
    assert lib.reference(0.0, 0.0) is lib.base
    rho = np.linspace(0.0, lib.base.rho_max, 37)
    mid = lib.reference(-7.5, 0.0)
    for k, (a, b, m) in enumerate(zip(gF[i].evaluate(rho, 3), gF[i + 1].evaluate(rho, 3), mid.evaluate(rho, 3))):
        assert np.allclose(m, 0.5 * (a + b), rtol=0, atol=1e-12 * max(1.0, np.abs(a).max())), k
    # both axes: q_d(F, 0) + q_d(0, gamma) - q_d(0, 0), in evaluate and in the controller's tables
    s3 = math.radians(3.0)
    both = lib.reference(-7.5, s3)
    parts = [g.evaluate(rho, 3) for g in (mid, lib.reference(0.0, s3), lib.base)]
    for k, m in enumerate(both.evaluate(rho, 3)):
        assert np.allclose(m, parts[0][k] + parts[1][k] - parts[2][k], rtol=0, atol=1e-11 * max(1.0, np.abs(m).max()))
    tables = both.reference_tables(rho)
    for j, r in enumerate(rho):
        assert np.allclose(both.reference_table(r), tables[j], rtol=0, atol=1e-12 * max(1.0, np.abs(tables[j]).max()))
    assert np.allclose(tables[:, 0], both.evaluate(rho)[0], rtol=0, atol=1e-12)
    # clamped beyond the axes
    assert lib.reference(-35.0, 0.0) is gF[0] and lib.reference(35.0, 0.0) is gF[-1]


def test_combinations_refuse_what_needs_a_designed_gait(lib, ctx):
    g = lib.reference(-7.5, 0.0)
    for call in (g.digest, g.to_dict, lambda: g.evaluate_exact(np.array([0.1])), lambda: pickle.dumps(g)):
        with pytest.raises(GaitError, match="combination"):
            call()
    for call in (lambda: g.with_extension("polynomial" if g.extension == "hold" else "hold"),
                 lambda: g.torque(0.1), g.periodicity_residual, g.step_length):
        with pytest.raises(GaitError, match="combination"):
            call()
    assert g.with_extension(g.extension) is g
    with pytest.raises(GaitError, match="sum to 1"):
        Gait.combination([(lib.base, 0.5), (lib.base, 0.4)], "bad")
    with pytest.raises(GaitError, match="sum to 1"):
        Gait.combination([(lib.base, float("nan")), (lib.base, 1.0)], "not a number")
    rabbit = Context.load("rabbit").gait
    with pytest.raises(GaitError, match="cannot be combined"):
        Gait.combination([(lib.base, 0.5), (rabbit, 0.5)], "two robots")
    # the library itself pickles (process pools), without its combinations
    data = pickle.dumps(lib)
    back = pickle.loads(data)
    assert back.forces.tolist() == lib.forces.tolist() and b"library reference at" not in data  # no combination in it


def _one_step(ctx, lib, force=0.0, slope=0.0):
    """One ideal-world step from the post-impact state of the library's gait for (force, slope),
    in that environment, tracking that gait: the estimate from it."""
    c = ctx.controller(2, "physical", controller="io", limits=None)
    gait = lib.with_extension(c.gait.extension).reference(force, slope)
    q0, v0 = gait.evaluate(0.0)[:2]
    res = simulate(c.with_gait(gait), q0, v0, 1, world="ideal", rtol=1e-9, atol=1e-10, force=force, slope=slope)
    assert not res.fell, res.fall_reason
    m = res.step == 0
    return estimate_environment(ctx.robot, res.rho[m], res.q[m], res.v[m], res.steps[0].q_minus)


@pytest.mark.parametrize("force", [0.0, -10.0, 15.0])
def test_estimate_reads_the_force_back(ctx, lib, force):
    F, slope = _one_step(ctx, lib, force=force)
    assert abs(F - force) < 0.02 and abs(slope) < 1e-6


@pytest.mark.parametrize("deg", [-6.0, 4.0])
def test_estimate_reads_the_slope_back(ctx, lib, deg):
    F, slope = _one_step(ctx, lib, slope=math.radians(deg))
    assert abs(F) < 0.02 and abs(math.degrees(slope) - deg) < 1e-6


def test_estimate_errors(ctx):
    q, v = ctx.gait.evaluate(np.array([0.0, 0.1]))[:2]
    with pytest.raises(StateError, match="N >= 2"):
        estimate_environment(ctx.robot, [0.0], q[:1], v[:1], q[0])
    with pytest.raises(StateError, match="no duration"):
        estimate_environment(ctx.robot, [0.1, 0.1], q, v, q[0])


def test_adaptive_walks_a_push_the_design_alone_does_not(ctx):
    """A backward push growing 1.5 N per step to 12 N, then held, physical world: the physical
    design falls (after 6 steps, at 10.5 N), with the library it walks 12 steps, each on the push
    of the step before as estimated (to 0.05 N)."""
    q0, v0 = ctx.gait.evaluate(0.0)[:2]
    plain = ctx.controller(2, "physical")

    def push(k):
        return max(-1.5 * (k + 1), -12.0)

    kw = dict(world=World.physical(), force=push, rtol=1e-7, atol=1e-8)
    assert simulate(plain, q0, v0, 12, **kw).fell
    res = simulate(plain.adaptive(), q0, v0, 12, **kw)
    assert not res.fell, res.fall_reason
    assert res.steps[0].estimate == (0.0, 0.0)
    assert all(abs(s.estimate[0] - push(s.index - 1)) < 0.05 and abs(s.estimate[1]) < 1e-9 for s in res.steps[1:])
    assert all(s.estimate is None for s in simulate(plain, q0, v0, 1, world="physical").steps)


def test_adaptive_refuses(ctx, lib, tmp_path, monkeypatch):
    with pytest.raises(StateError, match="state phase"):
        ctx.controller(2, "physical_state").adaptive(lib)
    with pytest.raises(StateError, match="speed regulator"):
        ctx.controller(2, "physical_lean").adaptive(lib)
    with pytest.raises(StateError, match="GaitLibrary"):
        ctx.controller(2, "physical").adaptive("library")
    import biped_oc.library as library

    with monkeypatch.context() as m:  # a robot without a shipped library
        m.setattr(library, "library_path", lambda robot: tmp_path / "none.json")
        with pytest.raises(FileFormatError, match="no gait library"):
            ctx.controller(2, "physical").adaptive()
    rabbit = Context.load("rabbit")
    c = ctx.controller(2, "physical")
    with pytest.raises(StateError, match="step time"):
        c.with_gait(Gait(ctx.robot, replace(ctx.gait.params, T=0.6)))
    with pytest.raises(StateError, match="extension"):  # lib's gaits continue polynomially, the design holds
        c.with_gait(lib.reference(-5.0, 0.0))
    # a library file: of another gait, or not a library
    d = json.loads(library_path(ctx.robot).read_text())
    (tmp_path / "other.json").write_text(json.dumps(dict(d, base_digest="0" * 16)))
    with pytest.raises(FileFormatError, match="designed around"):
        GaitLibrary.load(tmp_path / "other.json", ctx.gait)
    (tmp_path / "gait.json").write_text(json.dumps(ctx.gait.to_dict()))
    with pytest.raises(FileFormatError, match="not a biped_oc gait library"):
        GaitLibrary.load(tmp_path / "gait.json", ctx.gait)
    with pytest.raises(GaitError, match="designed for force"):
        GaitLibrary(lib.base, {-10.0: lib.reference(-5.0, 0.0)}, {})


def test_estimates_survive_the_result_file(ctx, tmp_path):
    from biped_oc.simulation import load_result

    q0, v0 = ctx.gait.evaluate(0.0)[:2]
    c = ctx.controller(2, "physical")
    for name, ctrl in (("plain", c), ("library", c.adaptive())):
        res = simulate(ctrl, q0, v0, 2, world="physical", force=-3.0)
        res.save(tmp_path / f"{name}.npz")
        back = load_result(tmp_path / f"{name}.npz")
        assert [s.estimate for s in back.steps] == [s.estimate for s in res.steps]
    assert back.steps[1].estimate[0] == pytest.approx(-3.0, abs=0.05)


def test_an_adaptive_controller_crosses_a_process_boundary_once(ctx):
    """Pickled (a process pool's task), the library is rebuilt once per process: a second
    unpickling takes the same gaits, and the walk is the same as the original's."""
    c = ctx.controller(2, "physical").adaptive()
    one, two = pickle.loads(pickle.dumps(c)), pickle.loads(pickle.dumps(c))
    assert one.library._axes[0][1][1] is two.library._axes[0][1][1]
    assert one.library.forces.tolist() == c.library.forces.tolist() and one.library.base.extension == c.gait.extension
    q0, v0 = ctx.gait.evaluate(0.0)[:2]
    kw = dict(world="physical", force=lambda k: -2.0 * (k + 1), rtol=1e-7, atol=1e-8)
    a, b = simulate(c, q0, v0, 3, **kw), simulate(one, q0, v0, 3, **kw)
    assert [s.estimate for s in a.steps] == [s.estimate for s in b.steps]
    np.testing.assert_array_equal(a.q, b.q)
    assert a.settings["library"]["forces"] == c.library.forces.tolist()


def test_one_axis_library(lib):
    """A library with gaits on one axis only: the other axis is the base gait at every value."""
    F, gF = lib._axes[0]
    small = GaitLibrary(lib.base, {f: g for f, g in zip(F, gF) if f != 0.0}, {})
    assert small.reference(0.0, math.radians(5.0)) is lib.base
    g = small.reference(-7.5, math.radians(5.0))
    assert np.isfinite(g.reference_tables(np.array([0.0, 0.3]))).all()
    np.testing.assert_array_equal(g.reference_tables(np.array([0.3])), lib.reference(-7.5, 0.0).reference_tables(np.array([0.3])))


def test_a_failed_estimate_is_a_fall(ctx, monkeypatch):
    import biped_oc.simulation as sim

    def broken(*args):
        raise StateError("no estimate")

    monkeypatch.setattr(sim, "estimate_environment", broken)
    q0, v0 = ctx.gait.evaluate(0.0)[:2]
    res = simulate(ctx.controller(2, "physical").adaptive(), q0, v0, 3, world="physical")
    assert res.fell and "could not be estimated from step 0: no estimate" in res.fall_reason and len(res.steps) == 1


def test_estimate_refuses_a_centre_of_mass_below_the_foot(ctx):
    q = np.tile([math.pi, 0.0, 0.0, 0.0, 0.0], (3, 1))  # the robot upside down
    with pytest.raises(StateError, match="not above the stance foot"):
        estimate_environment(ctx.robot, [0.0, 0.1, 0.2], q, np.zeros((3, 5)), q[0])
