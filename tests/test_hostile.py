"""Hostile inputs for the public API and the command line, table-driven.

Issue "Reliability: every bad input ends in a named error or a reported fall, nothing hangs".
Every case must end within seconds in one of three ways:

* the API raises the named :class:`~biped_oc.exceptions.BipedOCError` subclass (``StateError`` for
  bad arguments, ``FileFormatError`` for bad files, ...) with a message that says what is wrong
  (:func:`test_api_refuses_hostile_input`);
* a simulation or a study worker that starts from a bad (but legal) situation returns a reported
  fall or failure, with a reason, and raises nothing (:func:`test_hostile_situation_is_reported`);
* the command line exits with status 2 and ONE line ``biped-oc <command>: error: <message>`` on
  stderr (argparse's own errors: status 2 and its usage text), never a traceback
  (:func:`test_cli_refuses_hostile_input`).

Where the library does not behave like this yet, the case states the correct expectation and is
marked ``xfail(strict=True, reason="BUG: <what happens now>")``: fixing the bug turns it into an
XPASS, i.e. a failure that asks for the mark to be removed.

The hostile files are written once per module in a temporary folder (:func:`hostile`); the cases
are zero-argument callables that read the shared objects from :data:`S` when they run.
"""

from __future__ import annotations

import copy
import json
import re
import time
import types
import warnings

import numpy as np
import pytest

from biped_oc import (
    BipedOCError,
    Biped,
    Controller,
    Design,
    DesignFile,
    FileFormatError,
    Gait,
    GaitError,
    IdentityError,
    ModelError,
    Outputs,
    SingularMatrixError,
    StateError,
    load_robot,
)
from biped_oc.cli import main
from biped_oc.context import Context
from biped_oc.design import designs_dir, load_outputs, resolve, shipped_outputs
from biped_oc.gait import default_gait_path
from biped_oc.gait_design import GaitSpec
from biped_oc.model import default_urdf
from biped_oc.optimization import Settings, evaluate, optimize
from biped_oc.optimization.objectives import PENALTY_INVALID, Objective, Parameterization
from biped_oc.simulation import World, load_result, simulate
from biped_oc.stability import monodromy
from biped_oc.studies import E_Q, E_V, RampJob, SerialExecutor, WalkJob, fig2_walk, ramp, s_star, walk

CASE_SECONDS = 5.0
"""A case that takes longer than this failed even if it ended the right way (the 20 s timeout of
each test catches a real hang; every case here takes well under a second when it behaves)."""

NOT_NUMPY_ADVICE = r"(?s)^(?!.*(allow_pickle|unsafe))"
"""Regex prefix: the message must not repeat numpy's advice to load a file unsafely."""

#: Shared objects of the cases (filled by the module fixture :func:`hostile`).
S = types.SimpleNamespace()


def F(name: str) -> str:
    """Path of the hostile file ``name`` (see :func:`_write_files`)."""
    return S.paths[name]


# --------------------------------------------------------------------------- hostile files
def _replace(text: str, old: str, new: str) -> str:
    assert old in text, f"the shipped URDF changed: {old!r} not found (update the hostile URDFs)"
    return text.replace(old, new, 1)


def _write_files(d, robot, gait, ctx) -> dict:
    """Every hostile file of the tables, in folder ``d``; returns name -> path (str)."""
    paths = {}

    def put(name, text=None, data=None):
        p = d / name
        if data is not None:
            p.write_bytes(data)
        elif text is not None:
            p.write_text(text)
        paths[name.replace(".", "_")] = str(p)
        return p

    g = json.loads(default_gait_path().read_text())

    def gait_file(name, edit, keep_digest=False):
        x = copy.deepcopy(g)
        edit(x)
        if not keep_digest:
            x.pop("digest", None)
        put(name, json.dumps(x))  # json writes NaN as NaN, which json.loads reads back

    gait_file("nan_gait.json", lambda x: x["alpha"][1].__setitem__(2, float("nan")), keep_digest=True)
    gait_file("nan_q0_gait.json", lambda x: x.__setitem__("q0", float("nan")))
    gait_file("nonperiodic_gait.json", lambda x: x["alpha"][0].__setitem__(3, x["alpha"][0][3] + 1e-3))
    gait_file("edited_gait.json", lambda x: x["alpha"][0].__setitem__(3, x["alpha"][0][3] + 1e-3), keep_digest=True)
    gait_file("negative_T_gait.json", lambda x: x.__setitem__("T", -0.5))
    gait_file("huge_T_gait.json", lambda x: x.__setitem__("T", 1e6))
    gait_file("margin_gait.json", lambda x: x.__setitem__("margin", 5.0))
    gait_file("no_alpha_gait.json", lambda x: x.pop("alpha"))
    gait_file("string_alpha_gait.json", lambda x: x.__setitem__("alpha", "abc"))
    gait_file("other_robot_gait.json", lambda x: x["robot"].__setitem__("digest", "0" * 64), keep_digest=True)
    put("corrupt.json", '{"format": "biped_oc.gait/2", "alpha": [[1, 2')
    put("list.json", "[1, 2, 3]")
    put("empty.json", "")
    put("binary.json", data=b"\xff\xfe\x00 not text")
    put("file.txt", "a text file, not a robot\n")

    # design files: another gait's, a malformed one, Kd for Case 2, one like `biped-oc optimize` writes
    sd = json.loads((designs_dir() / "paper.json").read_text())
    other = copy.deepcopy(sd)
    other["gait_digest"] = "1" * 64
    for entry in other["designs"].values():
        for k, v in entry.items():
            if k.startswith("case"):
                v["gait_digest"] = "1" * 64
    put("other_gait_designs.json", json.dumps(other))
    bad = copy.deepcopy(sd)
    bad["designs"]["robust"]["case2"]["H_Tp"] = [[1.0, 2.0]]
    put("bad_shape_designs.json", json.dumps(bad))
    kd2 = copy.deepcopy(sd)
    kd2["designs"]["robust"]["case2"]["Kd"] = [1.0, 1.0, 1.0, 1.0]
    put("kd_case2_designs.json", json.dumps(kd2))
    opt = DesignFile(robot=robot.identity(), gait_digest=gait.digest())
    for case in (1, 2):
        opt.put(ctx.design(case, "paper").with_(name="paper"), note="biped-oc optimize --objective paper")
    paths["opt_designs_json"] = str(opt.save(d / "opt_designs.json"))

    # NPZ files: truncated, text, without the keys, a single .npy, meta that is a JSON list
    q0, v0, _ = gait.evaluate(0.0)
    res = simulate(S.c2, q0, v0, steps=1)
    good = d / "good.npz"
    res.save(good)
    raw = good.read_bytes()
    put("truncated.npz", data=raw[: len(raw) // 2])
    put("text.npz", "hello, I am not an NPZ archive\n")
    np.savez(d / "no_keys.npz", a=np.zeros(3))
    paths["no_keys_npz"] = str(d / "no_keys.npz")
    np.save(d / "single.npy", np.zeros(3))
    put("single.npz", data=(d / "single.npy").read_bytes())
    arrays = dict(np.load(good))
    arrays["meta"] = np.array("[1, 2]")
    np.savez(d / "list_meta.npz", **arrays)
    paths["list_meta_npz"] = str(d / "list_meta.npz")
    paths["missing_npz"] = str(d / "missing.npz")
    paths["missing_json"] = str(d / "missing.json")
    paths["missing_urdf"] = str(d / "missing.urdf")

    # URDFs of the wrong topology
    U = default_urdf().read_text()
    top = re.search(r'\s*<link name="torso_top"/>\s*<joint name="torso_top_fixed".*?</joint>', U, flags=re.S)
    assert top, "the shipped URDF changed: no torso_top link/joint found"
    put("no_torso_top.urdf", U[: top.start()] + U[top.end():])
    extra = ('<link name="extra"><inertial><origin xyz="0 0 0"/><mass value="1"/><inertia ixx="0" ixy="0" ixz="0" '
             'iyy="0" iyz="0" izz="0"/></inertial></link><joint name="extra_joint" type="revolute"><parent '
             'link="swing_shin"/><child link="extra"/><origin xyz="0 0 -0.4"/><axis xyz="0 1 0"/><limit lower="-3" '
             'upper="3" effort="1" velocity="1"/></joint>\n  <link name="swing_foot">')
    put("extra_joint.urdf", _replace(U, '<link name="swing_foot">', extra))
    put("long_swing_shin.urdf", _replace(U, '<child link="swing_foot"/><origin xyz="0 0 -0.4"/>',
                                         '<child link="swing_foot"/><origin xyz="0 0 -0.45"/>'))
    i = U.index('<link name="swing_shin">')
    put("heavy_swing_shin.urdf", U[:i] + _replace(U[i:], '<mass value="3.0"/>', '<mass value="4.0"/>'))
    put("prismatic_knee.urdf", _replace(U, '<joint name="q4_swing_knee" type="revolute">',
                                        '<joint name="q4_swing_knee" type="prismatic">'))
    put("not_xml.urdf", "this is not xml <<<")
    # a valid robot of the same topology, but not the shipped one: no gait is shipped for it
    put("heavy_torso.urdf", _replace(U, '<mass value="10.0"/>', '<mass value="12.0"/>'))
    return paths


@pytest.fixture(scope="module", autouse=True)
def hostile(robot, gait, ctx, tmp_path_factory):
    """Fill :data:`S`: the shared robot, gait, context, controllers, the gait's start and the files."""
    S.robot, S.gait, S.ctx = robot, gait, ctx
    S.c1, S.c2 = ctx.controller(1, "robust"), ctx.controller(2, "robust")
    S.q0, S.v0, _ = gait.evaluate(0.0)
    S.paths = _write_files(tmp_path_factory.mktemp("hostile"), robot, gait, ctx)
    yield S


def bug(what: str):
    """The mark of a case the library gets wrong today (``what``: what happens now)."""
    return pytest.mark.xfail(strict=True, reason=f"BUG: {what}")


def sim(**kw):
    """One step of Case 2 from the gait's start, with keyword overrides."""
    return simulate(S.c2, S.q0, S.v0, **{"steps": 1, **kw})


def c2(**kw):
    return Controller(S.robot, S.gait, shipped_outputs(2), **kw)


def c1(**kw):
    return Controller(S.robot, S.gait, shipped_outputs(1), **kw)


def spec(**kw):
    return GaitSpec(**kw).validate(S.robot)


def settings(**kw):
    return Settings(**kw).validate()


def _zero_direction_candidate():
    with np.errstate(invalid="ignore", divide="ignore"):  # the zero vector is normalized on purpose
        return evaluate(S.ctx, Parameterization(1), Objective(), np.zeros(5))


def _warns_nonperiodic():
    with pytest.warns(UserWarning, match="not a periodic orbit"):
        return Gait.load(F("nonperiodic_gait_json"), S.robot, allow_nonperiodic=True)


# --------------------------------------------------------------------------- API: named errors
# (id, zero-argument callable, expected exception class, regex fragment of the message[, BUG: what happens now])
API_CASES = [
    # gait files
    ("gait_nan_coefficients", lambda: Gait.load(F("nan_gait_json"), S.robot), GaitError, r"non-finite"),
    ("gait_nan_q0", lambda: Gait.load(F("nan_q0_gait_json"), S.robot), GaitError, r"q0 must be finite"),
    ("gait_not_periodic", lambda: Gait.load(F("nonperiodic_gait_json"), S.robot), GaitError,
     r"not a periodic orbit.*allow_nonperiodic"),
    ("gait_not_periodic_allow_mismatch_does_not_help",
     lambda: Gait.load(F("nonperiodic_gait_json"), S.robot, allow_mismatch=True), GaitError, r"not a periodic orbit"),
    ("gait_numbers_edited_digest_kept", lambda: Gait.load(F("edited_gait_json"), S.robot), FileFormatError,
     r"digest does not match"),
    ("gait_corrupt_json", lambda: Gait.load(F("corrupt_json"), S.robot), FileFormatError, r"not valid JSON"),
    ("gait_json_list", lambda: Gait.load(F("list_json"), S.robot), FileFormatError, r"JSON list, not an object"),
    ("gait_empty_file", lambda: Gait.load(F("empty_json"), S.robot), FileFormatError, r"not valid JSON"),
    ("gait_binary_file", lambda: Gait.load(F("binary_json"), S.robot), FileFormatError, r"cannot read gait file"),
    ("gait_missing_file", lambda: Gait.load(F("missing_json"), S.robot), FileFormatError, r"does not exist"),
    ("gait_is_a_design_file", lambda: Gait.load(F("kd_case2_designs_json"), S.robot), FileFormatError,
     r"not a biped_oc gait file"),
    ("gait_without_alpha", lambda: Gait.load(F("no_alpha_gait_json"), S.robot), FileFormatError,
     r"incomplete or malformed.*alpha"),
    ("gait_alpha_is_a_string", lambda: Gait.load(F("string_alpha_gait_json"), S.robot), FileFormatError,
     r"incomplete or malformed"),
    ("gait_negative_T", lambda: Gait.load(F("negative_T_gait_json"), S.robot), GaitError, r"T must be in \(0, 10\] s"),
    ("gait_margin_5", lambda: Gait.load(F("margin_gait_json"), S.robot), GaitError, r"margin must be in \[0, 1\]"),
    ("gait_of_another_robot", lambda: Gait.load(F("other_robot_gait_json"), S.robot), IdentityError,
     r"designed for robot .* not for"),
    ("gait_T_1e6_hangs", lambda: Gait.load(F("huge_T_gait_json"), S.robot), GaitError, r"T|diverge"),
    ("gait_from_dict_list", lambda: Gait.from_dict([1, 2], S.robot), FileFormatError, r"list|object"),
    ("gait_default_unshipped_robot", lambda: Gait.default(load_robot(F("heavy_torso_urdf"))), GaitError,
     r"no gait is shipped"),
    ("gait_evaluate_outside_domain", lambda: S.gait.evaluate(2.0 * S.gait.T), GaitError, r"outside the gait's domain"),
    ("gait_evaluate_negative_phase", lambda: S.gait.evaluate(-0.1), GaitError, r"outside the gait's domain"),
    ("gait_evaluate_nan", lambda: S.gait.evaluate(np.nan), GaitError, r"finite"),
    ("gait_evaluate_order_7", lambda: S.gait.evaluate(0.1, order=7), GaitError, r"order must be"),
    ("gait_evaluate_string_phase", lambda: S.gait.evaluate("x"), GaitError, r"phase"),
    ("gait_unknown_extension", lambda: S.gait.with_extension("forever"), GaitError, r"extension must be one of"),
    # robots
    ("robot_unknown_name", lambda: load_robot("nope"), ModelError, r"unknown robot 'nope'"),
    ("robot_text_file", lambda: load_robot(F("file_txt")), ModelError, r"cannot load"),
    ("robot_missing_urdf", lambda: load_robot(F("missing_urdf")), ModelError, r"not found"),
    ("robot_urdf_not_xml", lambda: Biped.from_urdf(F("not_xml_urdf")), ModelError, r"cannot load"),
    ("robot_without_torso_top", lambda: Biped.from_urdf(F("no_torso_top_urdf")), ModelError, r"torso_top"),
    ("robot_extra_joint", lambda: Biped.from_urdf(F("extra_joint_urdf")), ModelError, r"6 movable joints"),
    ("robot_legs_of_different_length", lambda: Biped.from_urdf(F("long_swing_shin_urdf")), ModelError,
     r"legs differ"),
    ("robot_legs_of_different_mass", lambda: Biped.from_urdf(F("heavy_swing_shin_urdf")), ModelError,
     r"leg masses differ"),
    ("robot_prismatic_joint", lambda: Biped.from_urdf(F("prismatic_knee_urdf")), ModelError, r"revolute"),
    ("robot_slope_2_rad", lambda: Biped.default(slope=2.0), StateError, r"slope"),
    ("robot_force_1e9", lambda: Biped.default(force=1e9), StateError, r"force"),
    ("robot_mu_negative", lambda: Biped.default(mu=-1.0), StateError, r"mu"),
    ("robot_slope_bool", lambda: Biped.default(slope=True), StateError, r"must be a number"),
    ("robot_armature_negative", lambda: Biped.default(armature=-1.0), ModelError, r"armature"),
    ("robot_environment_nan", lambda: S.robot.with_environment(force=np.nan), StateError, r"finite"),
    # states
    ("state_wrong_shape", lambda: S.robot.mass_matrix(np.zeros(4)), StateError, r"shape \(5,\)"),
    ("state_matrix_shape", lambda: S.robot.mass_matrix(np.eye(5)), StateError, r"shape \(5,\)"),
    ("state_nan", lambda: S.robot.bias(S.q0, [np.nan] * 5), StateError, r"non-finite"),
    ("state_inf", lambda: S.robot.impact(S.q0, [np.inf] * 5), StateError, r"non-finite"),
    ("state_strings", lambda: S.robot.points("abcde"), StateError, r"array of 5 numbers"),
    ("state_complex", lambda: S.robot.mass_matrix([1j] * 5), StateError, r"array of 5 numbers"),
    ("state_scalar_bool", lambda: S.robot.mass_matrix(True), StateError, r"numbers, got booleans"),
    ("state_bools", lambda: S.robot.mass_matrix([True, False, True, False, True]), StateError, r"number"),
    ("torque_wrong_shape", lambda: S.robot.forward_dynamics(S.q0, S.v0, np.zeros(5)), StateError, r"shape \(4,\)"),
    # outputs and designs
    ("outputs_singular_H_Tp", lambda: Outputs(np.zeros((5, 5))), SingularMatrixError, r"H_Tp is singular"),
    ("outputs_nearly_singular_H_Tp", lambda: Outputs(np.diag([1, 1, 1, 1, 1e-12])), SingularMatrixError,
     r"H_Tp is singular"),
    ("outputs_singular_H_Tv", lambda: Outputs(np.eye(5), np.diag([1.0, 1, 1, 1, 0])), SingularMatrixError,
     r"H_Tv is singular"),
    ("outputs_wrong_shape", lambda: Outputs(np.eye(4)), StateError, r"shape \(5, 5\)"),
    ("outputs_nan", lambda: Outputs(np.full((5, 5), np.nan)), StateError, r"non-finite"),
    ("outputs_json_list", lambda: load_outputs(F("list_json"), 2), FileFormatError, r"JSON list"),
    ("outputs_corrupt_json", lambda: load_outputs(F("corrupt_json"), 2), FileFormatError, r"not valid JSON"),
    ("outputs_missing_file", lambda: load_outputs(F("missing_json"), 2), FileFormatError, r"does not exist"),
    ("outputs_case_3", lambda: load_outputs(F("opt_designs_json"), 3, "paper"), StateError, r"case must be 1 or 2"),
    ("design_file_is_a_gait", lambda: DesignFile.load(default_gait_path()), FileFormatError,
     r"not a biped_oc design file"),
    ("design_file_bad_shape", lambda: DesignFile.load(F("bad_shape_designs_json")), FileFormatError,
     r"malformed.*shape"),
    ("design_file_Kd_for_case_2", lambda: DesignFile.load(F("kd_case2_designs_json")), FileFormatError,
     r"Kd is a Case 1 gain"),
    ("design_unknown_name", lambda: resolve("nope", 2, S.robot), StateError, r"no design 'nope'.*it has"),
    ("design_case_3", lambda: Design("x", 3, np.eye(5)), StateError, r"case must be 1 or 2"),
    ("design_Kd_for_case_2", lambda: Design("x", 2, np.eye(5), np.eye(5), Kd=10.0), StateError,
     r"Kd is a Case 1 gain"),
    ("design_Kp_zero", lambda: Design("x", 1, np.eye(5), Kp=0.0), StateError, r"positive"),
    ("design_case_2_without_H_Tv", lambda: Design("x", 2, np.eye(5)), StateError, r"needs H_Tv"),
    ("design_unknown_extension", lambda: Design("x", 1, np.eye(5), extension="forever"), StateError,
     r"extension must be one of"),
    ("design_unknown_phase", lambda: Design("x", 1, np.eye(5), phase="space"), StateError, r"phase must be one of"),
    ("design_unknown_controller", lambda: Design("x", 1, np.eye(5), controller="lqr"), StateError,
     r"controller must be one of"),
    ("design_correction_2", lambda: Design("x", 1, np.eye(5), correction=2.0), StateError, r"correction"),
    ("design_limits_unknown_key", lambda: Design("x", 1, np.eye(5), controller="qp", limits={"tork": 1.0}),
     StateError, r"tork"),
    ("design_of_another_gait", lambda: Controller.from_design(S.robot, S.gait, 2, F("other_gait_designs_json")),
     IdentityError, r"another gait"),
    # controllers
    ("controller_Kp_zero", lambda: c2(Kp=0.0), StateError, r"Kp must be positive"),
    ("controller_Kp_negative", lambda: c2(Kp=-1.0), StateError, r"Kp must be positive"),
    ("controller_Kp_nan", lambda: c2(Kp=np.nan), StateError, r"non-finite"),
    ("controller_Kp_string", lambda: c2(Kp="abc"), StateError, r"Kp"),
    ("controller_Kp_full_matrix", lambda: c2(Kp=np.ones((4, 4))), StateError, r"diagonal"),
    ("controller_Kp_bool", lambda: c2(Kp=True), StateError, r"Kp"),
    ("controller_Kd_for_case_2", lambda: c2(Kd=10.0), StateError, r"Kd applies to relative degree 2"),
    ("controller_Kd_zero", lambda: c1(Kd=0.0), StateError, r"Kd must be positive"),
    ("controller_outputs_not_outputs", lambda: Controller(S.robot, S.gait, "outputs"), StateError,
     r"must be an OutputFunction"),
    ("controller_unknown_phase", lambda: c2(phase="space"), StateError, r"phase must be one of"),
    ("controller_correction_2", lambda: c2(correction=2.0), StateError, r"correction"),
    ("controller_regulator_negative", lambda: c2(regulator=-3.0), StateError, r"regulator gain"),
    ("controller_regulator_nan", lambda: c2(regulator=float("nan")), StateError, r"regulator gain .* finite"),
    ("controller_from_design_case_3", lambda: Controller.from_design(S.robot, S.gait, 3), StateError,
     r"case must be 1 or 2"),
    ("controller_from_design_missing_file",
     lambda: Controller.from_design(S.robot, S.gait, 2, F("missing_json")), FileFormatError, r"does not exist"),
    ("solve_phase_outside_domain", lambda: S.c2.solve(1.0, S.q0, S.v0), GaitError, r"outside the gait's domain"),
    ("solve_nan_state", lambda: S.c2.solve(0.1, [np.nan] * 5, S.v0), StateError, r"non-finite"),
    ("solve_nan_phase", lambda: S.c2.solve(np.nan, S.q0, S.v0), GaitError, r"finite"),
    ("solve_string_phase", lambda: S.c2.solve("abc", S.q0, S.v0), GaitError, r"phase"),
    ("solve_none_phase", lambda: S.c2.solve(None, S.q0, S.v0), GaitError, r"phase"),
    ("vector_field_short_state", lambda: S.c2.vector_field(np.zeros(3)), StateError, r"shape \(11,\)"),
    # context
    ("context_unknown_robot", lambda: Context.load("nope"), ModelError, r"unknown robot"),
    ("context_missing_gait", lambda: Context.load(S.robot, F("missing_json")), FileFormatError, r"does not exist"),
    ("context_designs_json_list", lambda: Context.load(S.robot, S.gait, F("list_json")), FileFormatError,
     r"JSON list"),
    ("context_designs_of_another_gait", lambda: Context.load(S.robot, S.gait, F("other_gait_designs_json")),
     IdentityError, r"another gait"),
    ("context_gait_of_another_robot", lambda: Context.load(F("heavy_torso_urdf"), S.gait), IdentityError,
     r"built on robot 'paper'"),
    ("context_unknown_design", lambda: S.ctx.design(2, "nope"), StateError, r"no design 'nope'"),
    ("context_controller_Kp_zero", lambda: S.ctx.controller(2, Kp=0.0), StateError, r"Kp must be positive"),
    # simulate
    ("simulate_steps_0", lambda: sim(steps=0), StateError, r"steps"),
    ("simulate_steps_negative", lambda: sim(steps=-1), StateError, r"steps"),
    ("simulate_steps_2_5", lambda: sim(steps=2.5), StateError, r"whole number"),
    ("simulate_steps_string", lambda: sim(steps="3"), StateError, r"whole number"),
    ("simulate_steps_bool", lambda: sim(steps=True), StateError, r"whole number"),
    ("simulate_rtol_negative", lambda: sim(rtol=-1.0), StateError, r"rtol"),
    ("simulate_rtol_0", lambda: sim(rtol=0.0), StateError, r"rtol"),
    ("simulate_rtol_nan", lambda: sim(rtol=np.nan), StateError, r"rtol must be finite"),
    ("simulate_atol_negative", lambda: sim(atol=-1.0), StateError, r"atol"),
    ("simulate_force_nan", lambda: sim(force=np.nan), StateError, r"force"),
    ("simulate_force_1e9", lambda: sim(force=1e9), StateError, r"force"),
    ("simulate_slope_2_rad", lambda: sim(slope=2.0), StateError, r"slope"),
    ("simulate_unknown_world", lambda: sim(world="mars"), StateError, r"world must be"),
    ("simulate_unknown_method", lambda: sim(method="Euler"), StateError, r"method"),
    ("simulate_max_step_0", lambda: sim(max_step=0.0), StateError, r"max_step"),
    ("simulate_max_step_negative", lambda: sim(max_step=-1.0), StateError, r"max_step"),
    ("simulate_max_step_nan", lambda: sim(max_step=np.nan), StateError, r"max_step"),
    ("simulate_hip_min_nan", lambda: sim(hip_min=np.nan), StateError, r"hip_min"),
    ("simulate_callback_not_callable", lambda: sim(callback=3), StateError, r"callback"),
    ("simulate_state_wrong_shape", lambda: simulate(S.c2, np.zeros(4), S.v0, steps=1), StateError, r"q0"),
    ("simulate_state_strings", lambda: simulate(S.c2, ["a"] * 5, S.v0, steps=1), StateError, r"q0"),
    ("simulate_velocity_inf", lambda: simulate(S.c2, S.q0, [np.inf] * 5, steps=1), StateError, r"v0"),
    ("simulate_start_knee_under_ground", lambda: simulate(S.c2, S.q0 + np.array([2.0, 0, 0, 0, 0]), S.v0, steps=1),
     StateError, r"under the ground: stance_knee"),
    ("world_mu_negative", lambda: World(mu=-1.0), StateError, r"mu"),
    ("world_torque_limit_0", lambda: World.physical(torque_limit=0.0), StateError, r"torque limit"),
    # results (NPZ)
    ("result_truncated_npz", lambda: load_result(F("truncated_npz")), FileFormatError,
     NOT_NUMPY_ADVICE + r".*not a readable NPZ"),
    ("result_text_file_named_npz", lambda: load_result(F("text_npz")), FileFormatError,
     NOT_NUMPY_ADVICE + r".*not a readable NPZ"),
    ("result_npz_without_keys", lambda: load_result(F("no_keys_npz")), FileFormatError,
     r"not a biped_oc simulation result"),
    ("result_missing_npz", lambda: load_result(F("missing_npz")), FileFormatError, r"does not exist"),
    ("result_gait_json_as_npz", lambda: load_result(default_gait_path()), FileFormatError,
     NOT_NUMPY_ADVICE + r".*not a readable NPZ"),
    ("result_single_npy_named_npz", lambda: load_result(F("single_npz")), FileFormatError,
     r"holds a single array, not an NPZ archive"),
    ("result_meta_is_a_json_list", lambda: load_result(F("list_meta_npz")), FileFormatError,
     r"not a biped_oc simulation result"),
    # monodromy
    ("monodromy_intervals_0", lambda: monodromy(S.c2, 0), StateError, r"intervals"),
    ("monodromy_intervals_negative", lambda: monodromy(S.c2, -4), StateError, r"intervals"),
    ("monodromy_intervals_2_5", lambda: monodromy(S.c2, 2.5), StateError, r"whole number"),
    ("monodromy_intervals_string", lambda: monodromy(S.c2, "160"), StateError, r"whole number"),
    ("monodromy_intervals_1e9", lambda: monodromy(S.c2, 10**9), StateError, r"outside the allowed range"),
    ("monodromy_not_a_controller", lambda: monodromy("controller"), StateError, r"[Cc]ontroller"),
    # optimization settings
    ("settings_budget_0", lambda: settings(budget=0), StateError, r"budget"),
    ("settings_budget_2_5", lambda: settings(budget=2.5), StateError, r"budget"),
    ("settings_budget_bool", lambda: settings(budget=True), StateError, r"budget"),
    ("settings_seed_0", lambda: settings(seed=0), StateError, r"seed"),
    ("settings_case_3", lambda: settings(case=3), StateError, r"case must be 1 or 2"),
    ("settings_unknown_objective", lambda: settings(objective="fast"), StateError, r"objective must be one of"),
    ("settings_case_2_without_H_Tp", lambda: settings(case=2), StateError, r"needs the fixed H_Tp"),
    ("settings_sigma0_negative", lambda: settings(sigma0=-1.0), StateError, r"sigma0"),
    ("settings_Kp_0", lambda: settings(Kp=0.0), StateError, r"Kp"),
    ("settings_restarts_0", lambda: settings(restarts=0), StateError, r"restarts"),
    ("settings_intervals_0", lambda: settings(intervals=0), StateError, r"intervals"),
    ("settings_sigma0_string", lambda: settings(sigma0="x"), StateError, r"sigma0"),
    ("settings_basin_tol_0", lambda: settings(objective="robust", basin_tol=0.0), StateError, r"basin_tol"),
    ("settings_case_2_H_Tp_wrong_shape", lambda: settings(case=2, H_Tp=[[1.0]]), StateError, r"H_Tp"),
    ("optimize_budget_0", lambda: optimize(Settings(budget=0), S.ctx, SerialExecutor()), StateError, r"budget"),
    ("optimize_popsize_negative", lambda: optimize(Settings(budget=4, restarts=1, popsize=-3), S.ctx,
                                                   SerialExecutor()), StateError, r"popsize"),
    # gait design request
    ("gait_spec_speed_0", lambda: spec(speed=0.0), GaitError, r"speed must be positive"),
    ("gait_spec_speed_nan", lambda: spec(speed=np.nan), GaitError, r"speed"),
    ("gait_spec_speed_beyond_walking", lambda: spec(speed=5.0), GaitError, r"beyond walking"),
    ("gait_spec_degree_4", lambda: spec(degree=4), GaitError, r"degree must be >= 5"),
    ("gait_spec_step_length_negative", lambda: spec(step_length=-0.3), GaitError, r"step length must be positive"),
    ("gait_spec_clearance_window_reversed", lambda: spec(clearance_window=(0.7, 0.3)), GaitError,
     r"clearance window"),
    ("gait_spec_band_outside_domain", lambda: spec(band=(2.0,)), GaitError, r"band"),
    ("gait_spec_nodes_0", lambda: spec(nodes=0), GaitError, r"nodes"),
    ("gait_spec_mu_negative", lambda: spec(mu=-1.0), GaitError, r"mu"),
    ("gait_spec_torque_limit_0", lambda: spec(torque_limit=0.0), GaitError, r"torque"),
    ("gait_spec_clearance_negative", lambda: spec(clearance=-1.0), GaitError, r"clearance"),
    ("gait_spec_degree_5_5", lambda: spec(degree=5.5), GaitError, r"degree"),
    ("gait_spec_speed_string", lambda: spec(speed="fast"), GaitError, r"speed"),
    # studies
    ("ramp_unknown_kind", lambda: ramp(RampJob(S.c2, "wind", 1.0, 1)), StateError, r"force' or 'slope"),
    ("ramp_steps_0", lambda: ramp(RampJob(S.c2, "force", 1.0, 0)), StateError, r"steps"),
    ("fig2_walk_scale_nan", lambda: fig2_walk(S.c2, np.nan, 1), StateError, r"scale .* must be finite"),
    ("fig2_walk_scale_string", lambda: fig2_walk(S.c2, "1", 1), StateError, r"scale"),
    ("s_star_s_max_negative", lambda: s_star(S.c2, SerialExecutor(), s_max=-1.0, steps=1), StateError, r"s_max"),
    ("s_star_steps_0", lambda: s_star(S.c2, SerialExecutor(), steps=0), StateError, r"steps"),
]


def _params(cases, n: int):
    """``pytest.param`` of each case: ``(id, *n fields[, BUG text])``; a BUG text marks it xfail."""
    out = []
    for c in cases:
        assert len(c) in (n + 1, n + 2), c[0]
        marks = [bug(c[n + 1])] if len(c) == n + 2 else []
        out.append(pytest.param(*c[1 : n + 1], id=c[0], marks=marks))
    return out


@pytest.mark.timeout(20)
@pytest.mark.parametrize("call, expected, pattern", _params(API_CASES, 3))
def test_api_refuses_hostile_input(call, expected, pattern):
    assert issubclass(expected, BipedOCError)
    t0 = time.perf_counter()
    with warnings.catch_warnings():
        warnings.simplefilter("ignore")  # a warning is not the outcome under test here
        with pytest.raises(expected) as info:
            call()
    elapsed = time.perf_counter() - t0
    assert re.search(pattern, str(info.value)), f"message {str(info.value)!r} does not match {pattern!r}"
    assert elapsed < CASE_SECONDS, f"took {elapsed:.1f} s"


# --------------------------------------------------------------------------- situations reported, not raised
def _fell(res):
    assert res.fell is True
    assert isinstance(res.fall_reason, str) and res.fall_reason
    assert res.fall_time is not None and np.isfinite(res.fall_time)


def _invalid_environment(res):
    _fell(res)
    assert "invalid environment" in res.fall_reason


def _walk_failed(outcome):
    assert outcome.ok is False and isinstance(outcome.reason, str) and outcome.reason


#: (id, zero-argument callable that must not raise, check of its result[, BUG: what happens now])
REPORTED_CASES = [
    ("far_off_state_above_ground_falls",
     lambda: simulate(S.c2, S.q0 + np.array([0.3, -0.3, 0.3, 0.4, 0.3]), S.v0 + 3.0, steps=1), _fell),
    ("far_off_state_case_1_falls",
     lambda: simulate(S.c1, S.q0 + np.array([0.3, -0.3, 0.3, 0.4, 0.3]), S.v0 + 3.0, steps=1), _fell),
    ("push_400_N_falls", lambda: sim(force=400.0, steps=3), _fell),  # lands early at 0.26 s, then scuffs
    ("push_backward_400_N_falls", lambda: sim(force=-400.0, steps=3), _fell),
    ("force_schedule_1e9_is_a_fall", lambda: sim(force=lambda k: 1e9), _invalid_environment),
    ("force_schedule_nan_is_a_fall", lambda: sim(force=lambda k: float("nan")), _invalid_environment),
    ("slope_schedule_2_rad_is_a_fall", lambda: sim(slope=lambda k: 2.0), _invalid_environment),
    ("ramp_beyond_the_largest_force_falls", lambda: ramp(RampJob(S.c2, "force", 2000.0, 2)),
     lambda r: (r.fell is True and "invalid environment" in r.fall_reason) or pytest.fail(repr(r))),
    ("physical_world_1_Nm_motors_fall_quickly", lambda: sim(world=World.physical(torque_limit=1.0)), _fell),
    ("walk_worker_nan_errors", lambda: walk(WalkJob(S.c2, np.full(5, np.nan), np.zeros(5), 1)),
     lambda o: (_walk_failed(o), re.search("non-finite", o.reason) or pytest.fail(o.reason))),
    ("walk_worker_steps_0", lambda: walk(WalkJob(S.c2, np.zeros(5), np.zeros(5), 0)),
     lambda o: (_walk_failed(o), re.search("steps", o.reason) or pytest.fail(o.reason))),
    ("walk_worker_huge_errors", lambda: walk(WalkJob(S.c2, 5.0 * E_Q, 5.0 * E_V, 1)), _walk_failed),
    ("optimizer_candidate_zero_direction", _zero_direction_candidate,
     lambda cand: (cand.f == PENALTY_INVALID and cand.error) or pytest.fail(repr(cand))),
    ("nonperiodic_gait_allowed_warns", _warns_nonperiodic, lambda g: isinstance(g, Gait) or pytest.fail(repr(g))),
]


@pytest.mark.timeout(20)
@pytest.mark.parametrize("call, check", _params(REPORTED_CASES, 2))
def test_hostile_situation_is_reported(call, check):
    t0 = time.perf_counter()
    result = call()
    elapsed = time.perf_counter() - t0
    check(result)
    assert elapsed < CASE_SECONDS, f"took {elapsed:.1f} s"


# --------------------------------------------------------------------------- the command line
#: (id, argv ({name} = a hostile file of the module folder), exit status, regex of stderr[, BUG: what happens now])
CLI_CASES = [
    # argparse: flags out of range (status 2, usage text, no traceback)
    ("simulate_kp_0", ["simulate", "--kp", "0"], 2, r"--kp: must be a positive"),
    ("simulate_kp_inf", ["simulate", "--kp", "inf"], 2, r"--kp: must be a positive finite"),
    ("stability_kp_negative", ["stability", "--kp", "-1"], 2, r"--kp"),
    ("stability_kp_not_a_number", ["stability", "--kp", "abc"], 2, r"--kp: expected a number"),
    ("stability_intervals_0", ["stability", "--intervals", "0"], 2, r"--intervals: must be at least 1"),
    ("stability_intervals_negative", ["stability", "--intervals", "-4"], 2, r"--intervals: must be at least 1"),
    ("stability_intervals_2_5", ["stability", "--intervals", "2.5"], 2, r"--intervals: expected a whole number"),
    ("simulate_steps_0", ["simulate", "--steps", "0"], 2, r"--steps: must be at least 1"),
    ("simulate_steps_2_5", ["simulate", "--steps", "2.5"], 2, r"--steps: expected a whole number"),
    ("simulate_rtol_0", ["simulate", "--rtol", "0"], 2, r"--rtol"),
    ("simulate_rtol_nan", ["simulate", "--rtol", "nan"], 2, r"--rtol"),
    ("simulate_unknown_world", ["simulate", "--world", "mars"], 2, r"--world: invalid choice"),
    ("simulate_case_3", ["simulate", "--case", "3"], 2, r"--case: invalid choice"),
    ("simulate_torque_limit_0", ["simulate", "--torque-limit", "0"], 2, r"--torque-limit"),
    ("simulate_mu_negative", ["simulate", "--mu", "-1"], 2, r"--mu"),
    ("gait_nodes_0", ["gait", "--nodes", "0"], 2, r"--nodes: must be at least 1"),
    ("gait_speed_0", ["gait", "--speed", "0"], 2, r"--speed"),
    ("optimize_budget_0", ["optimize", "--budget", "0"], 2, r"--budget: must be at least 1"),
    ("optimize_seed_0", ["optimize", "--seed", "0"], 2, r"--seed: must be at least 1"),
    ("optimize_unknown_objective", ["optimize", "--objective", "fast"], 2, r"--objective: invalid choice"),
    ("optimize_workers_0", ["optimize", "--workers", "0"], 2, r"--workers"),
    ("optimize_regulator_negative", ["optimize", "--regulator", "-1"], 2, r"--regulator"),
    ("bench_repeats_0", ["bench", "--repeats", "0"], 2, r"--repeats"),
    ("reproduce_workers_0", ["reproduce", "--workers", "0"], 2, r"--workers"),
    ("animate_steps_0", ["animate", "--steps", "0"], 2, r"--steps"),
    ("unknown_command", ["fly"], 2, r"invalid choice: 'fly'"),
    ("no_command", [], 2, r"required: COMMAND"),
    # package errors (status 2, one line)
    ("design_unknown_name", ["stability", "--design", "nope"], 2, r"no design 'nope'"),
    ("design_file_without_name", ["stability", "--design", "{opt_designs_json}"], 2,
     r"no design 'default'.*it has: paper"),
    ("design_file_unknown_name", ["stability", "--design", "{opt_designs_json}:nope"], 2, r"no design 'nope'"),
    ("design_file_of_another_gait", ["stability", "--design", "{other_gait_designs_json}"], 2, r"another gait"),
    ("design_file_json_list", ["stability", "--design", "{list_json}"], 2, r"JSON list"),
    ("design_file_missing", ["stability", "--design", "{missing_json}"], 2, r"does not exist"),
    ("design_file_is_a_gait", ["stability", "--design", "{nonperiodic_gait_json}"], 2, r"not a biped_oc design file"),
    ("design_file_Kd_for_case_2", ["stability", "--design", "{kd_case2_designs_json}:robust"], 2,
     r"Kd is a Case 1 gain"),
    ("gait_missing", ["stability", "--gait", "{missing_json}"], 2, r"does not exist"),
    ("gait_nan_coefficients", ["stability", "--gait", "{nan_gait_json}"], 2, r"non-finite"),
    ("gait_not_periodic", ["stability", "--gait", "{nonperiodic_gait_json}"], 2, r"not a periodic orbit"),
    ("gait_not_periodic_allow_mismatch", ["stability", "--gait", "{nonperiodic_gait_json}", "--allow-mismatch"], 2,
     r"not a periodic orbit"),
    ("gait_edited", ["stability", "--gait", "{edited_gait_json}"], 2, r"digest does not match"),
    ("gait_corrupt_json", ["stability", "--gait", "{corrupt_json}"], 2, r"not valid JSON"),
    ("gait_json_list", ["stability", "--gait", "{list_json}"], 2, r"JSON list"),
    ("gait_of_another_robot", ["stability", "--gait", "{other_robot_gait_json}"], 2, r"designed for robot"),
    ("gait_is_a_design_file", ["simulate", "--gait", "{kd_case2_designs_json}"], 2, r"not a biped_oc gait file"),
    ("gait_check_nan_file", ["gait", "--input", "{nan_gait_json}", "--no-figures"], 2, r"non-finite"),
    ("gait_check_not_periodic", ["gait", "--input", "{nonperiodic_gait_json}", "--no-figures"], 2,
     r"not a periodic orbit"),
    ("gait_design_speed_beyond_walking", ["gait", "--speed", "5", "--no-figures"], 2, r"beyond walking"),
    ("gait_design_degree_4", ["gait", "--degree", "4", "--no-figures"], 2, r"degree must be >= 5"),
    ("robot_unknown_name", ["stability", "--robot", "nope"], 2, r"unknown robot 'nope'"),
    ("robot_missing_urdf", ["stability", "--robot", "{missing_urdf}"], 2, r"not found"),
    ("robot_without_torso_top", ["stability", "--robot", "{no_torso_top_urdf}"], 2, r"torso_top"),
    ("robot_extra_joint", ["demo", "--robot", "{extra_joint_urdf}"], 2, r"6 movable joints"),
    ("robot_mismatched_legs", ["simulate", "--robot", "{long_swing_shin_urdf}"], 2, r"legs differ"),
    ("robot_without_shipped_gait", ["stability", "--robot", "{heavy_torso_urdf}"], 2, r"no gait is shipped"),
    ("robot_text_file", ["stability", "--robot", "{file_txt}"], 2, r"cannot load"),
    ("optimize_case_2_unknown_design", ["optimize", "--case", "2", "--design", "nope", "--budget", "1",
                                        "--no-checkpoint", "--output", "d.json"], 2, r"no design 'nope'"),
    ("animate_missing_file", ["animate", "{missing_npz}", "--html", "a.html"], 2, r"does not exist"),
    ("animate_truncated_npz", ["animate", "{truncated_npz}", "--html", "a.html"], 2,
     NOT_NUMPY_ADVICE + r".*not a readable NPZ"),
    ("animate_text_file_named_npz", ["animate", "{text_npz}", "--html", "a.html"], 2,
     NOT_NUMPY_ADVICE + r".*not a readable NPZ"),
    ("animate_npz_without_keys", ["animate", "{no_keys_npz}", "--html", "a.html"], 2,
     r"not a biped_oc simulation result"),
    ("animate_corrupt_gait", ["animate", "{corrupt_json}", "--html", "a.html"], 2, r"not valid JSON"),
    ("animate_text_file", ["animate", "{file_txt}", "--html", "a.html"], 2, NOT_NUMPY_ADVICE + r".*not a readable NPZ"),
    ("animate_single_npy_named_npz", ["animate", "{single_npz}", "--html", "a.html"], 2,
     r"holds a single array, not an NPZ archive"),
    ("animate_npz_meta_json_list", ["animate", "{list_meta_npz}", "--html", "a.html"], 2,
     r"not a biped_oc simulation result"),
    ("simulate_scale_nan", ["simulate", "--scale", "nan", "--steps", "1", "--case", "2", "--out", "out"], 2,
     r"nan|finite"),
]


@pytest.mark.timeout(20)
@pytest.mark.parametrize("argv, status, pattern", _params(CLI_CASES, 3))
def test_cli_refuses_hostile_input(argv, status, pattern, capfd, monkeypatch, tmp_path):
    monkeypatch.chdir(tmp_path)  # whatever a command writes stays in the test's folder
    argv = [a.format(**S.paths) for a in argv]
    t0 = time.perf_counter()
    argparse_error = False
    try:
        code = main(argv)
    except SystemExit as exc:  # argparse's errors
        code, argparse_error = exc.code, True
    elapsed = time.perf_counter() - t0
    err = capfd.readouterr().err
    assert "Traceback" not in err
    assert code == status, err
    lines = [line for line in err.splitlines() if line.strip()]
    assert lines, "nothing on stderr"
    command = argv[0] if argv else ""
    if argparse_error:
        assert re.match(r"biped-oc( \S+)?: error: ", lines[-1]), err
    else:
        assert len(lines) == 1, f"{len(lines)} lines on stderr:\n{err}"
        assert lines[0].startswith(f"biped-oc {command}: error: "), err
    assert re.search(pattern, err), f"stderr {err!r} does not match {pattern!r}"
    assert elapsed < CASE_SECONDS, f"took {elapsed:.1f} s"
