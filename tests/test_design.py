"""Designs, design files and the identity of robot, gait and design (the context).

A design is meaningless on another gait or robot: every mix is refused with an
:class:`~biped_oc.exceptions.IdentityError` that names both sides, unless
``allow_mismatch=True`` (then a warning).
"""

from __future__ import annotations

import json
import pickle
import shutil

import numpy as np
import pytest

from biped_oc import Biped, Context, Controller, Design, DesignFile, IdentityError, Outputs, StateError
from biped_oc.design import designs_dir, load_outputs, resolve, shipped_designs, shipped_outputs
from biped_oc.exceptions import FileFormatError, GaitError, ModelError
from biped_oc.gait import Gait, GaitParameters
from biped_oc.model import default_urdf
from biped_oc.robots import load_robot

SHIPPED = ("default", "default_state", "robot", "robot_io", "clf", "physical", "physical_state", "robust",
           "robust_state", "paper", "paper_state", "paper_qp", "hand_picked")
IDEAL = ("robust", "robust_state", "paper", "paper_state", "paper_qp", "hand_picked")
"""Designs of the IO law (or the paper's gains under the QP) at the paper's K_p = 40000."""


@pytest.fixture(scope="module")
def heavier_urdf(tmp_path_factory):
    """A copy of the paper's URDF with a heavier torso: another robot (another digest)."""
    text = default_urdf().read_text()
    assert text.count('<mass value="10.0"/>') == 1
    path = tmp_path_factory.mktemp("robot") / "heavy.urdf"
    path.write_text(text.replace('<mass value="10.0"/>', '<mass value="12.0"/>'))
    return path


# --------------------------------------------------------------------------- robot identity
def test_robot_digest_identifies_the_description(tmp_path, robot, heavier_urdf):
    copy = tmp_path / "copy.urdf"
    shutil.copy(default_urdf(), copy)
    assert Biped.from_urdf(copy).digest() == robot.digest()  # the same bytes: the same robot
    assert Biped.from_urdf(heavier_urdf).digest() != robot.digest()
    assert Biped.default(armature=0.1).digest() != robot.digest()  # the armature is part of it
    assert robot.with_environment(slope=0.1, force=2.0).digest() == robot.digest()  # the environment is not
    assert robot.identity() == {"name": "paper", "urdf": "five_link_biped.urdf", "digest": robot.digest()}


def test_load_robot_by_name_or_path(heavier_urdf):
    assert load_robot("paper").name == "paper"
    assert load_robot(str(heavier_urdf)).name == "heavy"
    with pytest.raises(ModelError, match=r"unknown robot 'nope': give a shipped robot \(paper"):
        load_robot("nope")


# --------------------------------------------------------------------------- shipped designs
@pytest.mark.parametrize("which", SHIPPED)
@pytest.mark.parametrize("case", [1, 2])
def test_shipped_designs_are_tied_to_the_shipped_gait(which, case, robot, gait):
    d = shipped_designs(robot).get(which, case)
    assert d.case == case and d.gait_digest == gait.digest() and d.robot_digest == robot.digest()
    if which in IDEAL:
        assert np.all(d.Kp == 40000.0) and d.correction == 0.0
    else:  # the physical designs: a searched K_p and correction, the smooth-stop reference, the QP
        # (the CLF-QP's for clf; robot_io is the robot family's outputs and gains under the IO law)
        assert d.controller == {"clf": "clf", "robot_io": "io"}.get(which, "qp")
        assert d.extension == "hold" and 10.0 <= d.Kp[0] < 40000.0
        assert (d.limits is None) if which == "robot_io" else (d.limits.torque == 100.0 and d.limits.mu < robot.mu)
    assert d.phase == ("state" if "state" in which else "time")
    d.check(robot, gait)  # no error
    c = Controller.from_design(robot, gait, case, which)
    assert c.design is d or c.design == d
    np.testing.assert_array_equal(c.outputs.H_Tp, shipped_outputs(case, which).H_Tp)


@pytest.mark.parametrize("robot_name", ["paper", "rabbit"])
def test_default_is_the_robot_set_and_outputs_default_the_robust_one(robot_name):
    """The shipped default is the robot family (made for a sampled loop on drawn robots), made by
    the reproduction's robot stage from the physical designs on this gait; shipped_outputs is the
    robust set (the IO law's, at the paper's K_p)."""
    from biped_oc.reproduce import ROBOT_ROUNDS

    robot = load_robot(robot_name)
    f = shipped_designs(robot)
    assert f.aliases == {"default": "robot", "default_state": "physical_state"}
    for case in (1, 2):
        d = f.get("default", case)
        assert d is f.get("robot", case) and d.controller == "qp" and d.phase == "time"
        assert d.gait_digest == Gait.default(robot).digest() and d.record["settings"]["objective"] == "robot"
        assert [r["settings"]["robot_seed"] for r in d.record["rounds"]] == [r.get("robot_seed") for r in ROBOT_ROUNDS]
        if robot_name == "paper":
            np.testing.assert_array_equal(shipped_outputs(case).H_Tp, f.get("robust", case).H_Tp)


@pytest.mark.parametrize("robot_name", ["paper", "rabbit"])
def test_the_clf_and_io_families_are_the_robot_familys_outputs(robot_name):
    """The shipped CLF-QP family (the reproduction's clf stage) and the IO law's are the robot
    family's output function bit for bit; the CLF-QP's numbers were searched by the robot
    objective (nominal zero, inside their ranges), the IO law's gains are the robot family's."""
    from biped_oc.optimization.objectives import CLF_C_RANGE, LOG_WEIGHT_RANGE
    from biped_oc.reproduce import CLF_ROUNDS, CLF_START

    f = shipped_designs(load_robot(robot_name))
    for case in (1, 2):
        base, clf, io = (f.get(n, case) for n in ("robot", "clf", "robot_io"))
        for d in (clf, io):
            np.testing.assert_array_equal(d.H_Tp, base.H_Tp)
            assert (d.H_Tv is None) if case == 1 else np.array_equal(d.H_Tv, base.H_Tv)
        assert clf.controller == "clf" and clf.clf.nominal == CLF_START["nominal"] and clf.limits == base.limits
        assert CLF_C_RANGE[0] <= clf.clf.c <= CLF_C_RANGE[1]
        assert LOG_WEIGHT_RANGE[0] <= np.log10(clf.clf.weight) <= LOG_WEIGHT_RANGE[1]
        st = clf.record["settings"]
        assert st["objective"] == "robot" and st["search_outputs"] is False and st["robot_seed"] == CLF_ROUNDS[0]["robot_seed"]
        assert io.controller == "io" and io.limits is None and np.array_equal(io.Kp, base.Kp)
        assert io.correction == base.correction


def test_unknown_design_names_what_exists(robot):
    with pytest.raises(StateError, match=r"has no design 'fastest' for case 2; it has: clf \(1/2\), default \(1/2\), default_state \(1/2\), hand_picked"):
        shipped_designs(robot).get("fastest", 2)


def test_no_designs_shipped_for_another_robot(heavier_urdf):
    with pytest.raises(StateError, match=r"no designs are shipped for robot 'heavy'"):
        shipped_designs(Biped.from_urdf(heavier_urdf))


# --------------------------------------------------------------------------- identity is checked
def test_a_design_for_another_gait_is_refused(robot, gait):
    d = shipped_designs(robot).get("default", 2).with_(gait_digest="f" * 64)
    with pytest.raises(IdentityError, match=r"design 'robot case 2' was made for another gait \(digest ffffffffffff\)"):
        Controller.from_design(robot, gait, d)
    with pytest.warns(UserWarning, match="made for another gait"):
        Controller.from_design(robot, gait, d, allow_mismatch=True)


def test_a_gait_for_another_robot_is_refused(tmp_path, gait, heavier_urdf):
    path = gait.save(tmp_path / "gait.json")
    heavy = Biped.from_urdf(heavier_urdf)
    with pytest.raises(IdentityError, match=r"was designed for robot 'paper' .* not for 'heavy' \(heavy.urdf"):
        Gait.load(path, heavy)
    with pytest.raises(IdentityError):
        Context.load(heavy, path)


def test_gait_default_for_a_robot_without_a_shipped_gait(heavier_urdf):
    with pytest.raises(GaitError, match=r"no gait is shipped for robot 'heavy' .*biped-oc gait --robot"):
        Gait.default(Biped.from_urdf(heavier_urdf))


def test_a_gait_file_names_its_robot_and_is_reloaded_with_it(tmp_path, gait, heavier_urdf):
    d = gait.to_dict()
    assert d["robot"]["name"] == "paper" and d["robot"]["digest"] == gait.robot.digest()
    # a gait recorded for a robot that is not shipped is rebuilt from its recorded URDF path
    heavy = Biped.from_urdf(heavier_urdf)
    p = GaitParameters(gait.params.alpha, gait.T, gait.params.q0, gait.params.dq0)
    g = Gait(heavy, p)  # not periodic for this robot, but a valid record
    path = tmp_path / "heavy_gait.json"
    g.save(path)
    with pytest.warns(UserWarning, match="not a periodic orbit"):
        back = Gait.load(path, allow_nonperiodic=True)
    assert back.robot.digest() == heavy.digest()


def test_design_file_from_another_gait_is_refused_by_the_context(tmp_path, robot, gait):
    f = shipped_designs(robot)
    f.gait_digest = "e" * 64
    path = f.save(tmp_path / "designs.json")
    with pytest.raises(IdentityError, match=r"was made for another gait .*pass the gait it was optimized on"):
        Context.load(robot, gait, path)


# --------------------------------------------------------------------------- files and objects
def test_design_file_round_trip(tmp_path, robot, gait):
    f = shipped_designs(robot)
    path = f.save(tmp_path / "d.json")
    g = DesignFile.load(path)
    assert g.names() == f.names() and g.gait_digest == gait.digest()
    for which in SHIPPED:
        for case in (1, 2):
            a, b = f.get(which, case), g.get(which, case)
            np.testing.assert_array_equal(a.H_Tp, b.H_Tp)
            assert (a.H_Tv is None) == (b.H_Tv is None) and a.record == b.record
    assert resolve(f"{path}:paper", 1).name == "paper"
    assert resolve(str(path), 2).name == "robot"  # the file's default


def test_legacy_outputs_file_loads(tmp_path):
    """Output files of version 0.1 (format biped_oc.outputs/1) still load, without digests."""
    out = shipped_outputs(2)
    legacy = {"format": "biped_oc.outputs/1", "gait_digest": None,
              "mine": {"case2": {"name": "x", "H_Tp": out.H_Tp.tolist(), "H_Tv": out.H_Tv.tolist()}}}
    (tmp_path / "o.json").write_text(json.dumps(legacy))
    assert load_outputs(tmp_path / "o.json", 2, "mine").case == 2


@pytest.mark.parametrize("text, message", [
    ('{"format": "other"}', "is not a biped_oc design file"),
    ('[1]', "holds a JSON list"),
    ('{"format": "biped_oc.designs/1", "designs": {"x": {"case1": {"H_Tp": [[1]]}}}}', "design 'x' case1 is malformed"),
])
def test_bad_design_files(tmp_path, text, message):
    (tmp_path / "d.json").write_text(text)
    with pytest.raises(FileFormatError, match=message):
        DesignFile.load(tmp_path / "d.json")


def test_design_validates_its_fields():
    H = np.eye(5)
    with pytest.raises(StateError, match="case 2 needs H_Tv"):
        Design("x", 2, H)
    with pytest.raises(StateError, match="Kd is a Case 1 gain"):
        Design("x", 2, H, H, Kd=10.0)
    with pytest.raises(StateError, match="Kp must be positive definite"):
        Design("x", 1, H, Kp=-1.0)
    d = Design("x", 1, H, Kp=[1.0, 2.0, 3.0, 4.0])
    assert pickle.loads(pickle.dumps(d)).Kp.tolist() == [1.0, 2.0, 3.0, 4.0]


def test_context_pickles_cheaply_and_keeps_its_gait(ctx):
    """Workers get the context with every task: the gait comes from a per-process cache."""
    back = pickle.loads(pickle.dumps(ctx))
    assert back.gait.digest() == ctx.gait.digest() and back.robot.digest() == ctx.robot.digest()
    again = pickle.loads(pickle.dumps(ctx))
    assert again.gait is back.gait  # rebuilt once, then cached
    q, v, _ = ctx.gait.evaluate(0.3)
    np.testing.assert_array_equal(back.gait.evaluate(0.3)[0], q)


def test_context_controller_overrides(ctx):
    c = ctx.controller(1, "paper", Kp=400.0)
    assert np.all(c.Kp == 400.0) and np.allclose(c.Kd, 40.0)
    assert c.design.name == "paper"


@pytest.mark.parametrize("robot_name", ["paper", "rabbit"])
def test_a_derived_designs_record_says_its_own_world_and_what_it_was_made_from(robot_name):
    """paper_qp, paper_state and robust_state reuse another design's outputs and gains: their
    records say so and which world they are walked in, the base's measurements kept apart."""
    from biped_oc.reproduce import DERIVED, WORLD, lean_gain

    robot = load_robot(robot_name)
    f = shipped_designs(robot)
    for name, (base, over) in DERIVED.items():
        if over.get("regulator") == "LEAN_GAINS":  # the gain the rule picks, or no design
            k, _ = lean_gain(robot, Gait.default(robot), f.get(base, 1), f.get(base, 2))
            assert (name in f.sets) == (k is not None)
            if k is None:
                continue
            over = {**over, "regulator": k}
        for case in (1, 2):
            d, b = f.get(name, case), f.get(base, case)
            assert d.record["derived_from"] == base and d.record["overrides"] == over
            assert d.record["world"] == WORLD[name] and d.record["base_record"] == b.record
            assert all(getattr(d, k) == v for k, v in over.items())
    assert f.get("paper_qp", 1).record["world"] == "physical" and f.get("paper", 1).record["world"] == "ideal"
