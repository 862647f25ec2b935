"""Plants that are not the controller's model: drawn robots (biped_oc.plants), joint friction,
and the walks and studies on them.

The drawn robots are checked by an independent route: the same link parameters written into
a URDF file (yourdfpy, the text of the ``<inertial>`` elements) and parsed by Pinocchio give the
same mass matrix, bias and impact map as the robot whose Pinocchio inertias were set directly.
"""

from __future__ import annotations

import pickle

import numpy as np
import pytest

from biped_oc import Biped, ModelError, StateError, load_robot, simulate
from biped_oc.controller import Controller
from biped_oc.model import LINKS, LinkParameters
from biped_oc.plants import JointFriction, ModelSpread, Plant, draw_plants
from biped_oc.simulation import Loop, World
from biped_oc.studies import E_Q, E_V, Ensemble, SerialExecutor, WalkOptions, ensemble, settled


@pytest.mark.parametrize("name", ["paper", "rabbit"])
def test_a_drawn_robot_is_its_urdf(name, tmp_path, rng):
    robot = load_robot(name)
    p = draw_plants(robot, 3, seed=7)[2]
    back = Biped.from_urdf(p.write_urdf(tmp_path / "drawn.urdf"), armature=p.robot.armature)
    for _ in range(3):
        q, v = rng.uniform(-0.5, 0.5, 5), rng.uniform(-2, 2, 5)
        np.testing.assert_allclose(back.mass_matrix(q), p.robot.mass_matrix(q), atol=1e-12)
        np.testing.assert_allclose(back.bias(q, v), p.robot.bias(q, v), atol=1e-11)
        np.testing.assert_allclose(back.impact(q, v).v, p.robot.impact(q, v).v, atol=1e-10)
    for k in ("mass", "com", "inertia"):
        np.testing.assert_allclose(getattr(back.links, k), getattr(p.robot.links, k), rtol=1e-13, atol=1e-15)
    assert not np.allclose(robot.mass_matrix(q), p.robot.mass_matrix(q))


def test_draws_are_seeded_within_their_spread_and_recorded(robot, gait):
    a = draw_plants(robot, 6, seed=3, gait=gait)
    b = draw_plants(robot, 4, seed=3)
    assert [p.robot.digest() for p in a[:4]] == [p.robot.digest() for p in b]  # draw i does not depend on n
    assert len({p.robot.digest() for p in a} | {robot.digest()}) == 7
    nominal = robot.links
    for p in a:
        L = p.robot.links
        assert np.all(np.abs(np.array(L.mass) / nominal.mass - 1) <= 0.2)
        assert np.all(np.abs(np.array(L.com) - nominal.com) <= 0.02 + 1e-15)
        assert p.robot.total_mass == pytest.approx(2 * L.mass[0] + 2 * L.mass[1] + L.mass[2])
        assert p.record["draw"] == a.index(p) and p.record["spread"]["mass"] == 0.2
        assert p.to_dict()["links"] == L.to_dict()


def test_rabbits_draws_move_its_inertias_and_armature():
    rabbit = load_robot("rabbit")
    spread = ModelSpread.percent(30)
    for p in draw_plants(rabbit, 5, seed=1, spread=spread):
        f = np.array(p.robot.links.inertia) / rabbit.links.inertia
        assert np.all(np.abs(f - 1) <= 0.3) and np.any(np.abs(f - 1) > 0.01)
        arm = p.robot.armature / rabbit.armature
        assert np.all(np.abs(arm - 1) <= 0.3) and arm[0] == arm[3] and arm[1] == arm[2]  # knees alike, hips alike


def test_drawn_robots_travel_to_workers_and_keep_their_links(robot):
    p = draw_plants(robot, 2, seed=2)[1]
    back = pickle.loads(pickle.dumps(p))
    assert back.robot.digest() == p.robot.digest() and back.robot.links == p.robot.links
    sloped = p.robot.with_environment(slope=0.05)
    assert sloped.links == p.robot.links and sloped.digest() == p.robot.digest()


def test_bad_links_are_refused(robot):
    L = robot.links
    with pytest.raises(ModelError, match="off the link"):
        robot.with_links(LinkParameters(L.mass, (0.5, 0.2, 0.2), L.inertia))
    with pytest.raises(ModelError, match="positive"):
        LinkParameters((0.0, 6.0, 10.0), L.com, L.inertia)
    with pytest.raises(ModelError, match=">= 0"):
        LinkParameters(L.mass, L.com, (-1.0, 0.0, 0.0))
    with pytest.raises(StateError, match="Biped or a Plant"):
        Plant.of("paper")
    assert robot.with_links(robot.links).digest() == robot.digest()  # the URDF's own: the same robot
    assert set(LINKS) == {"shin", "thigh", "torso"}


def test_joint_friction_opposes_the_joints_motion():
    f = JointFriction(viscous=(0.5, 1.0), coulomb=(2.0, 3.0), smoothing=0.01)
    v = np.array([9.0, 1.0, -2.0, 0.5, -0.3])
    tau = f.torque(v)
    assert np.all(np.sign(tau) == -np.sign(v[1:]))
    np.testing.assert_allclose(tau, -np.array([0.5, 1.0, 1.0, 0.5]) * v[1:] - np.array([2, 3, 3, 2]) * np.tanh(v[1:] / 0.01))
    with pytest.raises(StateError, match=">= 0"):
        JointFriction(viscous=(-1.0, 0.0))


@pytest.mark.parametrize("loop", ["continuous", "sampled"])
def test_the_plant_is_what_walks(robot, gait, loop):
    """The same robot passed as a plant walks bit for bit as without one; a drawn robot and a robot
    with joint friction walk otherwise, and the result records the plant."""
    c = Controller.from_design(robot, gait, 2)
    q, v, _ = gait.evaluate(0.0)
    kw = dict(steps=1, world="physical", loop=loop)
    base = simulate(c, q, v, **kw)
    same = simulate(c, q, v, plant=robot, **kw)
    np.testing.assert_array_equal(base.post_impact_states(), same.post_impact_states())
    assert same.settings["plant"] is None
    drawn = draw_plants(robot, 1, seed=5)[0]
    other = simulate(c, q, v, plant=drawn, **kw)
    assert not np.allclose(other.steps[0].t_impact, base.steps[0].t_impact, atol=1e-6)
    assert other.settings["plant"]["record"]["draw"] == 0
    rubbing = simulate(c, q, v, plant=Plant(robot, JointFriction(viscous=(2.0, 2.0))), **kw)
    assert rubbing.steps[0].duration != pytest.approx(base.steps[0].duration, abs=1e-6)


def test_an_ensemble_reports_who_walked_and_why_not(robot, gait):
    c = Controller.from_design(robot, gait, 2)
    plants = draw_plants(robot, 2, seed=1)
    opts = WalkOptions(world=World.physical(), loop=Loop.sampled())
    e = ensemble(c, plants, SerialExecutor(), options=opts, steps=6)
    assert isinstance(e, Ensemble) and len(e.outcomes) == 2
    d = e.to_dict()
    assert d["n"] == 2 and d["walked"] == sum(o.ok for o in e.outcomes) and d["share"] == e.share
    assert "sampled loop at 1 kHz" in d["options"] and len(d["plants"]) == 2
    for o in e.outcomes:
        assert o.ok == (o.steps == 6 and o.settled) and (o.ok or o.reason)
    paper = Controller.from_design(robot, gait, 2, "paper")  # K_p = 40000 sampled at 1 kHz: nobody walks
    bad = ensemble(paper, plants, SerialExecutor(), options=opts, steps=3)
    assert bad.share == 0.0 and sum(bad.reasons().values()) == 2


def test_settling_is_the_last_steps_speeds():
    assert settled([0.5, 0.7, 0.6, 0.6, 0.601, 0.599, 0.6])
    assert not settled([0.6, 0.553, 0.52, 0.553, 0.52, 0.553])  # a limp: period two
    assert not settled([0.6, 0.6, 0.6])  # too few steps to tell
