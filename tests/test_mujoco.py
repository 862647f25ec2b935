"""The MuJoCo engine (biped_oc.mujoco): the model equals Biped's, the coordinates map both ways,
the motors get the package's torques, and the shipped designs walk there."""

from __future__ import annotations

import numpy as np
import pytest

mujoco = pytest.importorskip("mujoco")

from biped_oc import Controller, Gait, R, load_robot, simulate  # noqa: E402
from biped_oc.exceptions import ModelError, StateError  # noqa: E402
from biped_oc.mujoco import LEAST_INERTIA, MujocoBiped, mjcf  # noqa: E402
from biped_oc.plants import JointFriction, Plant, draw_plants  # noqa: E402
from biped_oc.simulation import load_result  # noqa: E402
from biped_oc.studies import E_Q, E_V, WalkOptions  # noqa: E402

ROBOTS = ("paper", "rabbit")


@pytest.fixture(scope="module")
def chains():
    out = {}
    for name in ROBOTS:
        robot = load_robot(name)
        gait = Gait.default(robot)
        out[name] = (robot, gait, {c: Controller.from_design(robot, gait, c) for c in (1, 2)})
    return out


def _states(seed=0, n=3):
    rng = np.random.default_rng(seed)
    return [(rng.uniform(-0.6, 0.6, 5), rng.uniform(-3, 3, 5)) for _ in range(n)]


@pytest.mark.parametrize("name", ROBOTS)
@pytest.mark.parametrize("slope, force", [(0.0, 0.0), (0.12, -25.0)])
def test_mujoco_mass_matrix_and_bias_reduced_to_the_pinned_foot_equal_bipeds(name, slope, force):
    robot = load_robot(name).with_environment(slope=slope, force=force)
    mb = MujocoBiped(robot)
    # the least inertia is the only difference: the paper robot's point masses get 1e-9 kg m^2
    rtol_M = 1e-8 if name == "paper" else 1e-12
    for stance in (0, 1):
        for q, v in _states(stance):
            M, b = mb.pinned_terms(q, v, stance)
            M0, b0 = robot.mass_matrix(q), robot.bias(q, v)
            assert np.abs(M - M0).max() <= rtol_M * np.abs(M0).max()
            assert np.abs(b - b0).max() <= 1e-11 * np.abs(b0).max()


def test_a_point_mass_gets_the_least_inertia_and_it_shows_in_the_mass_matrix():
    robot = load_robot("paper")
    assert f'diaginertia="{LEAST_INERTIA:.17g}' in mjcf(robot)
    M, _ = MujocoBiped(robot).pinned_terms(*_states()[0])
    err = np.abs(M - robot.mass_matrix(_states()[0][0])).max()
    assert 0 < err < 50 * LEAST_INERTIA  # it is there, and it is that small


@pytest.mark.parametrize("stance", (0, 1))
def test_coordinates_map_both_ways_and_the_jacobian_is_the_maps_derivative(stance):
    mb = MujocoBiped(load_robot("rabbit").with_environment(slope=-0.07))
    for q, v in _states(3):
        qpos, qvel = mb.from_package(q, v, stance, foot_x=0.4)
        q2, v2 = mb.to_package(qpos, qvel, stance)
        np.testing.assert_allclose(q2, q, atol=1e-14)
        np.testing.assert_allclose(v2, v, atol=1e-13)
        # qvel = J v, and J is d qpos / d q (central differences)
        J, _ = mb.jacobian(q, v, stance)
        h = 1e-6
        Jfd = np.column_stack([(mb.from_package(q + h * e, v, stance)[0] - mb.from_package(q - h * e, v, stance)[0])
                               / (2 * h) for e in np.eye(5)])
        np.testing.assert_allclose(J, Jfd, atol=1e-8)
        # the stance foot's sphere sits at the point foot, on the ground line
        mb.set_state(qpos, qvel)
        np.testing.assert_allclose(mb.foot_positions()[stance], [0.4, 0.0], atol=1e-12)


@pytest.mark.parametrize("stance", (0, 1))
def test_the_motors_get_the_packages_torques_with_the_same_power(stance):
    mb = MujocoBiped(load_robot("paper"))
    rng = np.random.default_rng(4)
    for q, v in _states(5):
        u = rng.uniform(-50, 50, 4)
        _, qvel = mb.from_package(q, v, stance)
        ctrl = mb.motor_command(u, stance)
        joint_rates = qvel[3:]  # hip_a, knee_a, hip_b, knee_b: the motors' joints
        assert ctrl @ joint_rates == pytest.approx(u @ v[1:], rel=1e-12, abs=1e-12)


def test_the_robot_stands_on_its_feet_with_its_weight_on_the_ground():
    """Both feet on the ground, no torque, one MuJoCo step: the ground carries the weight."""
    robot = load_robot("paper")
    gait = Gait.default(robot)
    mb = MujocoBiped(robot)
    q0, _, _ = gait.evaluate(0.0)
    mb.set_state(*mb.from_package(q0, np.zeros(5), 0))
    mb.mj.mj_step(mb.model, mb.data)
    F, other = mb.foot_forces()
    assert other is None
    assert F[:, 1].sum() == pytest.approx(robot.total_mass * 9.81, rel=0.3)
    # each foot's force is MuJoCo's own mj_contactForce of its contact, in the world's (x, z)
    d = mb.data
    assert d.ncon == 2 and (F[:, 1] > 0).all()
    for i in range(d.ncon):
        f6 = np.zeros(6)
        mb.mj.mj_contactForce(mb.model, d, i, f6)
        frame = d.contact.frame[i].reshape(3, 3)  # rows: normal (geom1 -> geom2), tangents
        g1, g2 = d.contact.geom[i]
        world = (f6[:3] @ frame) * (1.0 if g1 == mb.ground else -1.0)
        leg = mb.foot_geoms.index(g2 if g1 == mb.ground else g1)
        np.testing.assert_allclose(F[leg], world[[0, 2]], rtol=1e-14, atol=1e-12)


def test_the_foot_forces_read_each_contacts_own_constraint_rows():
    """A contact's force is read at its own efc_address, the first min(dim, 3) rows (condim 1: the
    normal alone), none for an excluded contact (address -1), signed by which geom is the ground
    (a stand-in for MjData with three contacts, whose rows are not at 3 i)."""
    from types import SimpleNamespace

    mb = MujocoBiped(load_robot("paper"))
    a, b, g = mb.foot_geoms[0], mb.foot_geoms[1], mb.ground
    frame = [0, 0, 1, 1, 0, 0, 0, 1, 0]  # rows: normal +z, tangents +x, +y
    efc = np.arange(10.0) + 1.0
    contact = SimpleNamespace(geom=np.array([[g, a], [b, g], [b, g]]), frame=np.array([frame] * 3, dtype=float),
                              efc_address=np.array([6, -1, 2]), dim=np.array([3, 3, 1]))
    mb.data = SimpleNamespace(ncon=3, contact=contact, efc_force=efc)
    F, other = mb._foot_forces()
    assert other is None
    assert F[0] == [efc[7], efc[6]]  # leg a: (tangential, normal) = (rows 7, 6), the ground geom1
    assert F[1] == [-0.0, -efc[2]]  # leg b: the excluded contact's nothing and row 2 alone, geom1 the foot


@pytest.mark.parametrize("name", ROBOTS)
def test_a_short_mujoco_walk_of_the_default_design_keeps_this_librarys_step_speed_and_length(chains, name):
    robot, gait, ctrls = chains[name]
    q0, v0, _ = gait.evaluate(0.0)
    c = ctrls[2]
    res = simulate(c, q0 + E_Q, v0 + E_V, steps=5, engine="mujoco")
    assert not res.fell, res.fall_reason
    assert res.settings["engine"] == "mujoco" and res.settings["loop"]["rate"] == 1000.0
    ref = simulate(c, q0, v0, steps=5, world="physical", loop="sampled")
    for a, b in zip(res.steps[-2:], ref.steps[-2:]):
        assert a.speed == pytest.approx(b.speed, rel=0.05)
        assert a.step_length == pytest.approx(b.step_length, rel=0.05)
    # the dense rows are the ticks of the five steps and no more; the contact is MuJoCo's: the stance
    # foot carries the robot between the landings (the median tick), the motors stay within bounds
    assert np.all(np.diff(res.t) > 0) and res.step.max() == 4 and res.t[-1] <= res.steps[-1].t_impact
    assert 0.5 * robot.total_mass * 9.81 < np.median(res.F[:, 1]) < 2 * robot.total_mass * 9.81
    assert res.peak_torque <= 100.0 + 1e-9


@pytest.mark.parametrize("case", (1, 2))
def test_whole_ticks_above_the_landing_watch_find_the_same_landings_as_step_by_step(chains, case, monkeypatch):
    """MuJoCo steps a whole tick at once while the swing foot is above LANDING_WATCH: the same walk,
    to the bit, as stepping every MuJoCo step after the swing foot passed (LANDING_WATCH infinite);
    a watch below the ground (the ticks at once throughout) never finds the landing (the check can fail)."""
    from biped_oc import mujoco as bm

    robot, gait, ctrls = chains["paper"]
    q0, v0, _ = gait.evaluate(0.0)

    def walk(watch):
        monkeypatch.setattr(bm, "LANDING_WATCH", watch)
        return simulate(ctrls[case], q0 + E_Q, v0 + E_V, steps=3, engine="mujoco")

    a, b, late = walk(bm.LANDING_WATCH), walk(np.inf), walk(-1.0)
    assert not a.fell and len(a.steps) == len(b.steps) == 3
    for s, r in zip(a.steps, b.steps):
        assert s.t_impact == r.t_impact and np.array_equal(s.q_plus, r.q_plus) and np.array_equal(s.v_plus, r.v_plus)
    assert np.array_equal(a.u, b.u)
    assert late.fell and not late.steps


def test_the_impact_maps_velocities_cover_mujocos_landing_transient(monkeypatch):
    """The paper robot's IO law in Case 2 (``robot_io``, no contact limits) walks the Fig. 2
    experiment in MuJoCo because the controller reads the impact map's velocities for
    IMPACT_TICKS = 4 ticks after each touchdown; with 3 it reads MuJoCo's mid-landing velocities,
    asks for the torque bound 4-7 ms after the touchdown and its stance foot slides 1 cm."""
    from biped_oc import mujoco as bm
    from biped_oc.context import Context

    ctx = Context.load("paper")
    c = ctx.controller(2, "robot_io")
    q0, v0, _ = ctx.gait.evaluate(0.0)
    res = simulate(c, q0 + E_Q, v0 + E_V, steps=5, engine="mujoco")
    assert bm.IMPACT_TICKS == 4 and not res.fell, res.fall_reason
    monkeypatch.setattr(bm, "IMPACT_TICKS", 3)
    short = simulate(c, q0 + E_Q, v0 + E_V, steps=5, engine="mujoco")
    assert short.fell and "slid" in short.fall_reason


def test_a_mujoco_walk_saves_and_loads_like_any_other(chains, tmp_path):
    _, gait, ctrls = chains["paper"]
    q0, v0, _ = gait.evaluate(0.0)
    res = simulate(ctrls[2], q0, v0, steps=2, engine="mujoco")
    res.save(tmp_path / "w.npz")
    back = load_result(tmp_path / "w.npz")
    assert back.settings["engine"] == "mujoco" and len(back.steps) == 2
    np.testing.assert_array_equal(back.q, res.q)
    # ... and plays back in the browser viewer like any other walk
    from biped_oc.viz import export_html

    export_html(back, tmp_path / "w.html", robot=load_robot("paper"))
    assert "MeshCat" in (tmp_path / "w.html").read_text()


def test_a_robot_without_control_falls_in_mujoco_with_a_reason(chains):
    robot, gait, _ = chains["paper"]
    ctrl = Controller.from_design(robot, gait, 2)
    q0, v0, _ = gait.evaluate(0.0)  # its motors bounded at 1 N m: next to no control
    res = simulate(ctrl, q0, v0, steps=3, engine="mujoco", world=dict(contact=True, torque_limit=1.0, mu=0.7))
    assert res.fell
    assert any(w in res.fall_reason for w in ("hip too low", "touched the ground", "slid", "no landing", "scuffed"))


def test_drawn_robots_and_joint_friction_walk_in_mujoco(chains):
    robot, gait, ctrls = chains["rabbit"]
    q0, v0, _ = gait.evaluate(0.0)
    plant = draw_plants(robot, 1, 1, gait=gait)[0]
    res = simulate(ctrls[2], q0, v0, steps=3, engine="mujoco", plant=plant)
    assert not res.fell, res.fall_reason
    assert res.settings["plant"] is not None
    rubbed = Plant(robot, JointFriction(viscous=(0.5, 0.5), coulomb=(1.0, 1.0)))
    res_f = simulate(ctrls[2], q0, v0, steps=3, engine="mujoco", plant=rubbed)
    assert not res_f.fell, res_f.fall_reason
    assert not np.allclose(res_f.u[:200], simulate(ctrls[2], q0, v0, steps=1, engine="mujoco").u[:200])


def test_mujoco_refuses_the_ideal_world_and_the_continuous_loop(chains):
    _, gait, ctrls = chains["paper"]
    q0, v0, _ = gait.evaluate(0.0)
    with pytest.raises(StateError, match="glued foot"):
        simulate(ctrls[2], q0, v0, steps=1, engine="mujoco", world="ideal")
    with pytest.raises(StateError, match="sampled loop"):
        simulate(ctrls[2], q0, v0, steps=1, engine="mujoco", loop="continuous")
    with pytest.raises(StateError, match="engine must be"):
        simulate(ctrls[2], q0, v0, steps=1, engine="bullet")
    with pytest.raises(StateError, match="MuJoCo walks need"):
        WalkOptions(engine="mujoco")
    with pytest.raises(StateError, match="under the ground|below"):
        simulate(ctrls[2], q0 + np.array([-1.9, 0, 0, 0, 0]), v0, steps=1, engine="mujoco")


def test_walk_jobs_carry_the_engine_and_the_settle_spread(chains):
    from biped_oc.simulation import Loop, World
    from biped_oc.studies import WalkJob, walk

    _, _, ctrls = chains["paper"]
    opts = WalkOptions(world=World.physical(), loop=Loop.sampled(1000.0, 1), engine="mujoco", settle_spread=0.1)
    ok = walk(WalkJob(ctrls[2], 0 * E_Q, 0 * E_V, 6, opts))
    assert ok.ok and ok.steps == 6 and ok.settled
    strict = walk(WalkJob(ctrls[2], 0 * E_Q, 0 * E_V, 6, WalkOptions(**{**opts.__dict__, "settle_spread": 1e-6})))
    assert not strict.ok and strict.reason == "did not settle on a periodic gait"
    assert "in MuJoCo" in opts.label()


def test_the_engines_app_measures_both_engines_and_tabulates(tmp_path, capsys):
    """apps/engines.py on a short run: every measure in both engines, a row per engine, the
    targets, the figure."""
    import json

    from test_controller import load_app

    app = load_app("engines")
    out, fig = tmp_path / "e.json", tmp_path / "steps.png"
    assert app.main(["--design", "default", "--case", "2", "--steps", "6", "--ramp-steps", "3", "--s-max", "1", "--tol", "2",
                     "--json", str(out), "--figure", str(fig)]) == 0
    got = json.loads(out.read_text())
    assert set(got["results"]) == {"default_case2"} and got["versions"]
    for m in got["results"].values():
        for e in ("biped_oc", "mujoco"):
            assert m[e]["orbit"]["steps"] == 6 and len(m[e]["ramps"]) == 4 and m[e]["s_star"]["trials"]
            assert m[e]["orbit"]["simulated_s"] > 3 and m[e]["orbit"]["wall_s"] > 0
    text = capsys.readouterr().out
    assert "| `default` | 2 | mujoco |" in text and "default_case2: orbit speed" in text and "real-time factor" in text
    assert fig.stat().st_size > 10_000
    # a resumed run keeps what was measured and measures nothing again
    assert app.main(["--design", "default", "--case", "2", "--json", str(out), "--resume"]) == 0
    assert json.loads(out.read_text())["results"] == got["results"]
    with pytest.raises(SystemExit):
        app.main(["--robot", "rabbit", "--design", "physical_lean"])
    assert "no designs ['physical_lean']" in capsys.readouterr().err


def test_a_slope_ramp_in_mujoco_keeps_the_angles_from_the_vertical_across_the_kink(chains):
    """Each step on a steeper ground: MuJoCo's state turns about the new stance foot, so the
    package's state the controller reads is continuous across the landing (as in this library),
    and the ramp's first steps keep this library's speeds."""
    robot, gait, ctrls = chains["paper"]
    q0, v0, _ = gait.evaluate(0.0)
    deg = np.pi / 180
    res = simulate(ctrls[2], q0, v0, steps=3, engine="mujoco", slope=lambda k: deg * (k + 1))
    assert not res.fell, res.fall_reason
    assert [round(np.degrees(s.slope)) for s in res.steps] == [1, 2, 3]
    for k in (1, 2):  # the ticks around the k-th step's start, legs relabelled: the new stance shin's
        i = np.flatnonzero(res.step == k)[0]  # angle moves by its rate over the tick, not by the kink's 1 deg
        assert abs(res.q[i, 0] - (R @ res.q[i - 1])[0]) < 0.006
    ref = simulate(ctrls[2], q0, v0, steps=3, world="physical", loop="sampled", slope=lambda k: deg * (k + 1))
    # (the third step, at 3 degrees, is the last before both fall: speeds there part by 10 %)
    np.testing.assert_allclose(res.speeds()[:2], ref.speeds()[:2], rtol=0.05)


def test_the_last_landing_ends_the_walk_and_a_fall_keeps_the_landings_before_it(chains):
    _, gait, ctrls = chains["paper"]
    q0, v0, _ = gait.evaluate(0.0)
    # a schedule defined for the walk's steps only: the walk never asks for step 2's environment
    res = simulate(ctrls[2], q0, v0, steps=2, engine="mujoco", force=lambda k: [0.0, 0.0][k])
    assert not res.fell and len(res.steps) == 2 and res.step.max() == 1
    # motors bounded at 0.5 N m cannot walk it: a fall, not a finished walk
    weak = simulate(ctrls[2], q0, v0, steps=2, engine="mujoco", world=dict(contact=True, torque_limit=0.5, mu=0.7))
    assert weak.fell


def test_mujoco_refuses_legs_with_different_armature():
    robot = load_robot("rabbit", armature=(0.1, 0.2, 0.3, 0.1))
    with pytest.raises(ModelError, match="armature"):
        mjcf(robot)
