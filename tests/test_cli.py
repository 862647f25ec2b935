"""The command line: every subcommand on small settings, its files, its exit status, its errors.

One error policy (biped_oc.cli): a package error prints one line and exits 2, no traceback.
"""

from __future__ import annotations

import argparse
import json
import shutil

import numpy as np
import pytest

from biped_oc.cli import build_parser, main
from biped_oc.model import default_urdf
from biped_oc.stability import monodromy

from test_controller import APPS, load_app


def run(capsys, *argv):
    code = main(list(argv))
    out = capsys.readouterr()
    return code, out.out, out.err


def _subparsers(parser):
    return next(a for a in parser._actions if isinstance(a, argparse._SubParsersAction)).choices


def test_every_subcommand_and_flag_has_help():
    parser = build_parser()
    for name, sub in _subparsers(parser).items():
        assert sub.description or sub.format_usage(), name
        for action in sub._actions:
            if isinstance(action, argparse._HelpAction):
                continue
            assert action.help, f"biped-oc {name} {'/'.join(action.option_strings) or action.dest} has no help text"


@pytest.mark.parametrize("command", sorted(_subparsers(build_parser())))
def test_subcommand_help_exits_0(command, capsys):
    with pytest.raises(SystemExit) as e:
        main([command, "--help"])
    assert e.value.code == 0
    assert "usage: biped-oc" in capsys.readouterr().out


def test_demo(capsys):
    code, out, _ = run(capsys, "demo")
    assert code == 0 and "M(q) [kg m^2]" in out and "impact" in out


def test_stability_json_matches_the_api(capsys, ctx):
    code, out, _ = run(capsys, "stability", "--case", "2", "--json")
    assert code == 0
    d = json.loads(out)
    assert d["case2"]["lambda_s"] == pytest.approx(monodromy(ctx.controller(2)).lambda_s, rel=1e-12)
    assert d["case2"]["design"]["name"] == "robot" and d["case2"]["stable"] is True


def test_stability_of_a_named_design_with_a_gain_override(capsys, ctx):
    code, out, _ = run(capsys, "stability", "--case", "1", "--design", "paper", "--kp", "400")
    assert code == 0 and "paper case 1" in out and "K_p = 400" in out
    lam = monodromy(ctx.controller(1, "paper", Kp=400.0)).lambda_s
    assert f"lambda_s = {lam:.6g}" in out


def test_simulate_writes_trajectories_figures_and_summary(capsys, tmp_path):
    code, out, _ = run(capsys, "simulate", "--case", "2", "--steps", "1", "--scale", "0.1", "--out", str(tmp_path))
    assert code == 0 and "walked 1 steps" in out
    for name in ("walk_case2.npz", "summary.json", "walk_steps.png", "walk_outputs.png", "walk_angles_case2.png"):
        assert (tmp_path / name).is_file(), name
    s = json.loads((tmp_path / "summary.json").read_text())
    assert s["robot"]["name"] == "paper" and s["walks"]["Case 2"]["steps"] == 1


@pytest.mark.parametrize("argv, message", [
    (["simulate", "--steps", "0"], "must be at least 1"),
    (["simulate", "--steps", "2.5"], "expected a whole number"),
    (["stability", "--intervals", "0"], "must be at least 1"),
    (["stability", "--kp", "0"], "must be a positive finite number"),
    (["gait", "--nodes", "0", "--no-figures"], "must be at least 1"),
    (["optimize", "--seed", "0"], "must be at least 1"),
    (["stability", "--case", "3"], "invalid choice"),
])
def test_bad_flags_exit_2(capsys, argv, message):
    with pytest.raises(SystemExit) as e:
        main(argv)
    assert e.value.code == 2
    assert message in capsys.readouterr().err


def test_simulate_in_a_sampled_loop_on_a_drawn_robot(capsys, tmp_path):
    code, out, _ = run(capsys, "simulate", "--case", "2", "--steps", "1", "--world", "physical", "--rate", "500",
                       "--sensors", "--drawn", "2", "--out", str(tmp_path))
    assert code == 0 and "sampled loop at 500 Hz, 1 tick of delay, 16-bit encoders" in out and "drawn robot 2" in out
    s = json.loads((tmp_path / "summary.json").read_text())
    assert s["loop"]["rate"] == 500 and s["loop"]["sensors"]["encoder_bits"] == 16 and s["plant"]["record"]["draw"] == 2
    from biped_oc.simulation import load_result

    r = load_result(tmp_path / "walk_case2.npz")
    assert r.settings["loop"]["delay"] == 1 and r.q_hat.shape == r.q.shape


def test_simulate_on_a_terrain_records_it_and_refuses_a_bad_one(capsys, tmp_path):
    code, out, _ = run(capsys, "simulate", "--case", "2", "--steps", "3", "--world", "physical", "--terrain",
                       "step:0.5:-1", "--out", str(tmp_path))
    assert code == 0 and "on terrain step -1 cm at 0.5 m" in out and "walked 3 steps" in out
    s = json.loads((tmp_path / "summary.json").read_text())
    assert s["terrain"]["spec"] == {"kind": "step", "x": 0.5, "height": -0.01}
    from biped_oc.simulation import load_result

    r = load_result(tmp_path / "walk_case2.npz")
    assert r.settings["terrain"]["points"][2] == [0.5, -0.01] and abs(r.steps[-1].stance_foot[1] + 0.01) < 1e-9
    code, out, _ = run(capsys, "ensemble", "--case", "2", "--robots", "1", "--steps", "4", "--terrain", "step:0.5:-1",
                       "--quiet", "--workers", "1", "--out", str(tmp_path / "e"))
    rec = json.loads((tmp_path / "e" / "ensemble.json").read_text())
    assert code == 0 and rec["terrain"]["spec"]["kind"] == "step" and rec["cases"]["case2"]["ensemble"]["n"] == 1
    code, _, err = run(capsys, "simulate", "--terrain", "hill:3", "--out", str(tmp_path))
    assert code == 2 and "is not one of: flat[:CM], slope:DEG" in err


def test_ensemble_prints_the_share_and_writes_its_record(capsys, tmp_path):
    code, out, _ = run(capsys, "ensemble", "--case", "2", "--robots", "2", "--steps", "6", "--rate", "1000", "--quiet",
                       "--workers", "1", "--out", str(tmp_path))
    assert code == 0 and "of 2 robots walked 6 steps" in out
    rec = json.loads((tmp_path / "ensemble.json").read_text())
    e = rec["cases"]["case2"]["ensemble"]
    assert e["n"] == 2 and len(e["outcomes"]) == 2 and rec["loop"]["rate"] == 1000 and rec["spread"]["mass"] == 0.2
    assert (tmp_path / "ensemble_speeds.png").is_file()


@pytest.mark.parametrize("argv, message", [
    (["simulate", "--delay", "1"], "--delay and --sensors belong to a sampled loop"),
    (["ensemble", "--rate", "-3"], None),
])
def test_loop_flags_are_checked(capsys, tmp_path, monkeypatch, argv, message):
    monkeypatch.chdir(tmp_path)
    if message is None:
        with pytest.raises(SystemExit) as e:
            main(argv)
        assert e.value.code == 2 and "must be a positive finite number" in capsys.readouterr().err
        return
    code, _, err = run(capsys, *argv)
    assert code == 2 and message in err


@pytest.mark.parametrize("argv, message", [
    (["stability", "--design", "fastest"], "has no design 'fastest' for case 1"),
    (["stability", "--gait", "missing.json"], "missing.json does not exist"),
    (["stability", "--robot", "nope"], "unknown robot 'nope'"),
    (["stability", "--design", "missing.json"], "missing.json does not exist"),
    (["animate", "missing.npz", "--html", "x.html"], "missing.npz does not exist"),
])
def test_package_errors_exit_2_with_one_line(capsys, tmp_path, monkeypatch, argv, message):
    monkeypatch.chdir(tmp_path)
    code, _, err = run(capsys, *argv)
    assert code == 2
    assert message in err and "Traceback" not in err and err.count("\n") == 1


def test_debug_shows_the_traceback(tmp_path, monkeypatch):
    monkeypatch.chdir(tmp_path)
    with pytest.raises(Exception, match="missing.json does not exist"):
        main(["--debug", "stability", "--gait", "missing.json"])


def test_a_mismatched_gait_is_refused(capsys, tmp_path, gait):
    """A gait recorded for the paper's robot, given with another robot: exit 2, both named."""
    heavy = tmp_path / "heavy.urdf"
    heavy.write_text(default_urdf().read_text().replace('<mass value="10.0"/>', '<mass value="11.0"/>'))
    path = gait.save(tmp_path / "g.json")
    code, _, err = run(capsys, "stability", "--robot", str(heavy), "--gait", str(path))
    assert code == 2 and "designed for robot 'paper'" in err and "not for 'heavy'" in err
    code, _, err = run(capsys, "stability", "--robot", str(heavy))
    assert code == 2 and "no gait is shipped for robot 'heavy'" in err


@pytest.mark.slow
def test_a_user_robot_goes_through_the_chain(capsys, tmp_path):
    """A user URDF (the paper's robot with a 10.5 kg torso) through gait, optimize, stability and
    simulate, with files and flags only (~40 s: a reduced gait design and short searches)."""
    urdf = tmp_path / "mine.urdf"
    urdf.write_text(default_urdf().read_text().replace('<mass value="10.0"/>', '<mass value="10.5"/>'))
    g = tmp_path / "gait.json"
    code, out, _ = run(capsys, "gait", "--robot", str(urdf), "--nodes", "60", "--no-margins", "--output", str(g),
                       "--no-figures")  # 60 nodes are too coarse for the 3 cm window clearance of the margins
    assert code == 0 and "designed for mine" in out
    d = tmp_path / "designs.json"
    code, out, _ = run(capsys, "optimize", "--robot", str(urdf), "--gait", str(g), "--budget", "40", "60",
                       "--no-checkpoint", "--output", str(d))
    assert code == 0 and d.is_file()
    code, out, _ = run(capsys, "stability", "--robot", str(urdf), "--gait", str(g), "--design", f"{d}:paper", "--json")
    rep = json.loads(out)
    assert code == (0 if rep["case1"]["stable"] and rep["case2"]["stable"] else 1)  # a short search: either
    assert rep["case1"]["design"]["gait_digest"] == json.loads(g.read_text())["digest"]
    code, out, _ = run(capsys, "simulate", "--robot", str(urdf), "--gait", str(g), "--design", f"{d}:paper",
                       "--case", "1", "--steps", "1", "--scale", "0", "--out", str(tmp_path / "sim"))
    assert code == 0 and "walked 1 steps" in out
    # the same design file with the shipped gait: refused, naming the gait
    code, _, err = run(capsys, "stability", "--robot", str(urdf), "--design", str(d))
    assert code == 2 and ("no gait is shipped for robot 'mine'" in err)
    code, _, err = run(capsys, "stability", "--design", f"{d}:paper")
    assert code == 2 and "made for another gait" in err


@pytest.mark.slow
def test_optimize_physical_state_phase_writes_a_design_that_walks_physically(capsys, tmp_path):
    """--objective physical --phase state: the constrained controller, K_p and the correction
    searched, s* in the physical world; the design walks there (~20 s, a tiny budget)."""
    from biped_oc.design import DesignFile

    d = tmp_path / "designs.json"
    code, out, _ = run(capsys, "optimize", "--objective", "physical", "--phase", "state", "--case", "1",
                       "--budget", "8", "--workers", "1", "--no-checkpoint", "--output", str(d))
    assert code == 0 and "Case 1 (physical_state, physical world)" in out and "s* = " in out
    design = DesignFile.load(d).get("physical_state", 1)
    assert (design.phase, design.controller, design.extension) == ("state", "qp", "hold")
    assert 10.0 <= design.Kp[0] <= 1e5 and 0.0 <= design.correction <= 0.8  # searched inside their ranges
    code, out, _ = run(capsys, "simulate", "--design", f"{d}:physical_state", "--case", "1", "--world", "physical",
                       "--steps", "2", "--scale", "0.5", "--out", str(tmp_path / "sim"))
    assert code == 0 and "walked 2 steps" in out and "physical world (unilateral contact" in out


def test_optimize_with_the_speed_regulator_writes_it_into_the_design(capsys, tmp_path):
    """--regulator K: the searched designs carry the regulator (its lean in the monodromy the
    objective measures), and the design file's controller has it."""
    from biped_oc.context import Context
    from biped_oc.design import DesignFile

    d = tmp_path / "designs.json"
    code, out, _ = run(capsys, "optimize", "--regulator", "2.5", "--case", "1", "--budget", "6", "--workers", "1",
                       "--no-checkpoint", "--output", str(d))
    assert code == 0 and "Case 1 (paper_lean, ideal world): lambda_s = " in out
    design = DesignFile.load(d).get("paper_lean", 1)
    assert design.regulator == 2.5
    ctrl = Context.load("paper").controller(1, design)
    assert ctrl.regulator.gain == 2.5 and ctrl.n_c == 1 and "regulator=2.5 s" in repr(ctrl)


@pytest.mark.parametrize("argv, extension", [([], "hold"), (["--extension", "polynomial"], "polynomial")])
def test_optimize_searches_and_writes_the_extension_it_is_given(capsys, tmp_path, argv, extension):
    """--extension: the physical objective's search runs with that reference beyond T (its
    settings record it) and the written design has it; without it, the objective's smooth stop."""
    from biped_oc.design import DesignFile

    d = tmp_path / "designs.json"
    code, out, _ = run(capsys, "optimize", "--objective", "physical", "--case", "1", "--budget", "2", "--workers", "1",
                       "--no-checkpoint", "--output", str(d), *argv)
    assert code == 0, out
    design = DesignFile.load(d).get("physical", 1)
    assert design.extension == extension and design.record["settings"]["extension"] == extension


def test_gait_no_design_writes_figures_by_default(capsys, tmp_path, monkeypatch):
    monkeypatch.chdir(tmp_path)
    code, out, _ = run(capsys, "gait", "--no-design")
    assert code == 0 and "6 figures written to results/gait/" in out
    assert len(list((tmp_path / "results" / "gait").glob("*.png"))) == 6


def test_gait_designs_the_shipped_request_unless_told_otherwise():
    """`biped-oc gait` asks for what the shipped gaits were made with (GaitSpec.robust: impact
    margins over landings 10 % early to 10 % late, 60 N m); --no-margins is the plain request."""
    from biped_oc.cli.gait import _spec_from_args
    from biped_oc.gait_design import GaitSpec

    parser = build_parser()
    shipped = _spec_from_args(parser.parse_args(["gait", "--speed", "0.7"]))
    assert shipped == GaitSpec.robust(speed=0.7)
    assert shipped.band == (0.9, 0.95, 1.05, 1.1) and shipped.torque_limit == 60.0
    plain = _spec_from_args(parser.parse_args(["gait", "--no-margins", "--torque-limit", "120"]))
    assert plain == GaitSpec(torque_limit=120.0) and plain.band == ()


@pytest.mark.slow
def test_optimize_a_clf_family_on_the_default_outputs(capsys, tmp_path):
    """--controller clf --keep-outputs --start default: the CLF-QP on the default design's outputs,
    bit for bit, its gains, decay and weight searched (a tiny budget); it walks the Fig. 2 errors."""
    from biped_oc.context import Context
    from biped_oc.design import DesignFile

    d = tmp_path / "designs.json"
    code, out, _ = run(capsys, "optimize", "--objective", "physical", "--controller", "clf", "--keep-outputs",
                       "--start", "default", "--case", "2", "--budget", "6", "--workers", "1", "--no-checkpoint",
                       "--output", str(d))
    assert code == 0 and "Case 2 (clf, physical world)" in out
    design, base = DesignFile.load(d).get("clf", 2), Context.load("paper").design(2, "default")
    np.testing.assert_array_equal(design.H_Tp, base.H_Tp)
    np.testing.assert_array_equal(design.H_Tv, base.H_Tv)
    assert design.controller == "clf" and design.clf.nominal == "zero" and 0.05 <= design.clf.c <= 4.0
    code, out, _ = run(capsys, "simulate", "--design", f"{d}:clf", "--case", "2", "--world", "physical",
                       "--steps", "2", "--out", str(tmp_path / "sim"))
    assert code == 0 and "walked 2 steps" in out


@pytest.mark.parametrize("argv, message", [
    (["--controller", "clf"], "searched by the physical or the robot objective"),
    (["--objective", "physical", "--keep-outputs"], "--keep-outputs searches the gains"),
])
def test_optimize_refuses_a_clf_search_it_cannot_make(capsys, argv, message):
    code, _, err = run(capsys, "optimize", *argv, "--budget", "2", "--no-checkpoint")
    assert code == 2 and message in err


@pytest.mark.parametrize("app", sorted(p.stem for p in APPS.glob("*.py")))
def test_every_app_help_exits_0(app, capsys):
    """Each of apps/*.py prints its help (a bare '%' in a help text once made argparse raise)."""
    with pytest.raises(SystemExit) as e:
        load_app(app).main(["--help"])
    assert e.value.code == 0
    assert "usage:" in capsys.readouterr().out
