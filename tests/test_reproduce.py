"""The staged reproduction on a tiny plan: stages, resume, recompute on a changed plan, the report.

The plan starts from the shipped gait (no gait design) with searches of a few dozen
evaluations and walks of 1-2 steps.
"""

from __future__ import annotations

import json

import numpy as np
import pytest

from biped_oc import bench
from biped_oc.design import DesignFile
from biped_oc.reproduce import DERIVED, DESIGN_RUNS, LIBRARY_DESIGNS, RAMP_DESIGNS, STAGE_FIELDS, WORLD, Plan, Reproduction
from biped_oc.studies import SerialExecutor

TINY = dict(gait="shipped", budget_paper=(16, 16), budget_robust=(16, 16), budget_physical=(8, 8), restarts=1, top_k=1,
            basin_max=0.5, basin_tol=0.5, walk_steps=2, grid=2, grid_steps=1, ramp_steps=2,
            robot_rounds=({"budget": (2, 2), "robot_n": 1, "robot_steps": 2},),
            clf_rounds=({"budget": (2, 2), "robot_n": 1, "robot_steps": 2},), loop_variants=2, loop_robots=2,
            loop_rates=(250.0,), walked=None, both_worlds=True)
"""Every design walked (``walked=None``, s* in both worlds, as ``--full``): the default plan's brief
set is a subset."""


@pytest.fixture(scope="module")
def first_run(tmp_path_factory):
    out = tmp_path_factory.mktemp("reproduce")
    logs = []
    results = Reproduction(out, Plan(**TINY), SerialExecutor(), log=logs.append).run()
    return out, results, logs


@pytest.mark.slow
def test_report_files(first_run, robot, gait):
    out, results, logs = first_run
    for name in ("index.html", "table.md", "results.json", "gait.json", "designs.json"):
        assert (out / name).is_file(), name
    assert {p.name for p in (out / "figures").glob("*.png")} >= {"fig4_ramps.png", "fig4_ramps_all_designs.png",
                                                                  "basin_maps.png",
                                                                  "fig2_convergence_paper.png", "gait_joint_angles.png",
                                                                  "fig2_controllers.png"}
    assert results["gait"]["digest"] == gait.digest() and results["robot"]["name"] == "paper"
    families = [f for f in DESIGN_RUNS] + [f for f in DERIVED]
    assert set(results["designs"]) == {f"{f}_case{c}" for f in DESIGN_RUNS for c in (1, 2)}
    from biped_oc.controller import Controller
    from biped_oc.reproduce import LEAN_GAINS, LEAN_TOLERANCE
    from biped_oc.stability import monodromy

    files = DesignFile.load(out / "designs.json")
    made = files.sets  # physical_lean only if a lean gain passes its rule
    assert set(made) >= set(DESIGN_RUNS) | (set(DERIVED) - {"physical_lean"})

    def lam(d):
        return monodromy(Controller.from_design(robot, gait, d)).lambda_s

    base = [files.get("physical", c) for c in (1, 2)]
    passes = [k for k in LEAN_GAINS if all(lam(b.with_(regulator=k)) <= lam(b) + LEAN_TOLERANCE for b in base)]
    if "physical_lean" in made:  # the largest gain of the rule, and the design keeps the rule's bound
        assert files.get("physical_lean", 2).regulator == passes[0]
        assert all(lam(files.get("physical_lean", c)) <= lam(b) + LEAN_TOLERANCE for c, b in zip((1, 2), base))
    else:
        assert passes == []
    plain = [r for r in results["ramps"]["runs"] if not r.get("library")]
    assert len(plain) == len([d for d in RAMP_DESIGNS if d in made]) * 2 * 4
    # the shipped gait has a shipped library: the library designs' ramps in both worlds, in the report
    lib = [r for r in results["ramps"]["runs"] if r.get("library")]
    assert sorted({(r["design"], r["case"], r["world"]) for r in lib}) == sorted(
        (d, c, WORLD[d]) for d in LIBRARY_DESIGNS for c in (1, 2))
    assert len(lib) == len(LIBRARY_DESIGNS) * 2 * 4
    assert (out / "table.md").read_text().count("+ gait library") == len(LIBRARY_DESIGNS) * 2
    # every design has s* in its world (the paper's QP-made design only in the physical one)
    assert {f"{f}_case{c}_{WORLD[f]}" for f in families if f in made for c in (1, 2)} <= set(results["basins"]["s_star"])
    assert {w["world"] for w in results["convergence"]["walks"]} == {"ideal", "physical"}
    html = (out / "index.html").read_text()
    assert "Case 2, robust objective" in html and "physical" in html and "state phase" in html
    # the design file of the run: tied to its gait, usable as --design; the default is the robot family
    files = DesignFile.load(out / "designs.json")
    assert files.gait_digest == gait.digest() and files.get("default", 2).name == "robot"
    # the loops: s* and drawn robots per variant, the rate sweep, the sampled ramps; table E and its figures
    loops = results["loops"]
    assert set(loops["variants"]) == {"1 kHz", "500 Hz"} and loops["robots"] == 2
    assert {"robot_case1|1 kHz", "robot_case2|500 Hz", "robot_case2|250 Hz"} <= set(loops["s_star"])
    assert "physical_case1|1 kHz" in loops["ensembles"] and "physical_case1|1 kHz" not in loops["s_star"]
    assert "physical_case1|500 Hz" not in loops["ensembles"]  # the brief designs walk the first variant only
    assert all(e["n"] == 2 and len(e["plants"]) == 2 for e in loops["ensembles"].values())
    assert len(loops["ramps"]) == 2 * 4 and {r["design"] for r in loops["ramps"]} == {"robot"}
    assert "The controller as a robot runs it" in html and "drawn robots 500 Hz" in html
    assert {"loops_s_star_rate.png", "loops_drawn_robot_speeds.png"} <= {p.name for p in (out / "figures").glob("*.png")}
    assert files.get("default_state", 1).phase == "state"
    # the controllers side by side on the robot outputs: the IO law, the QP, the CLF-QP (table F)
    from biped_oc.reproduce import COMPARED

    for case in (1, 2):
        ds = [files.get(n, case) for n in COMPARED]
        assert [d.controller for d in ds] == ["io", "qp", "clf"]
        assert all(np.array_equal(d.H_Tp, ds[1].H_Tp) for d in ds) and ds[2].clf.nominal == "zero"
        assert {f"{n}_case{case}_{w}" for n in COMPARED for w in ("ideal", "physical")} <= set(results["basins"]["s_star"])
        for n in ("robot", "clf"):  # one QP's solve time each, at states where it decides by its QP
            t = results["clf_family"]["solve"][f"case{case}"][n]
            if t is None:  # the QP family's law may be the IO law's throughout its walks (bench.OWN_QP_SCALES)
                assert n == "robot"
                continue
            assert t["problems"] >= 1 and 0 < t["solve_us"] <= t["solve_us_max"] and t["scale"] in bench.OWN_QP_SCALES
    assert "Three controllers on the same outputs" in html and html.count("<td>CLF-QP</td>") == 2
    # a report folder of the user's choosing gets no overview page beside it
    assert not (out.parent / "index.html").exists()


def test_the_overview_links_every_robots_report(tmp_path):
    from biped_oc.report import _write_overview

    for name in ("paper", "rabbit"):
        (tmp_path / name).mkdir()
        (tmp_path / name / "index.html").write_text("<html></html>")
    (tmp_path / "not_a_report").mkdir()
    _write_overview(tmp_path)
    page = (tmp_path / "index.html").read_text()
    assert 'href="paper/index.html"' in page and 'href="rabbit/index.html"' in page and "not_a_report" not in page


@pytest.mark.slow
def test_side_by_side_on_a_pool_finds_what_the_serial_run_finds(first_run, tmp_path):
    """The threaded paths (families, searches, the three studies and the early walk figures side
    by side on a process pool) give the serial run's designs, s* and ramps."""
    from concurrent.futures import ProcessPoolExecutor

    _, serial, _ = first_run
    with ProcessPoolExecutor(2) as pool:
        pooled = Reproduction(tmp_path / "pooled", Plan(**TINY), pool, log=lambda *_: None).run()
    assert pooled["designs"].keys() == serial["designs"].keys()
    assert all(pooled["designs"][k]["best"]["x"] == serial["designs"][k]["best"]["x"] for k in serial["designs"])
    # every s* search's trials (scales, outcomes, steps walked, peak torques) and every ramp
    assert pooled["basins"]["s_star"] == serial["basins"]["s_star"]
    assert [r["value_at_fall"] for r in pooled["ramps"]["runs"]] == [r["value_at_fall"] for r in serial["ramps"]["runs"]]
    trials = [t for v in serial["basins"]["s_star"].values() for t in v["trials"]]
    assert any(t["steps"] > 0 for t in trials) and any(t["peak_torque"] > 0 for t in trials)  # walks, not nothing
    assert (tmp_path / "pooled" / "figures" / "fig2_convergence_physical.png").is_file()


@pytest.mark.slow
def test_a_rerun_resumes_every_stage(first_run):
    out, results, _ = first_run
    logs = []
    again = Reproduction(out, Plan(**TINY), SerialExecutor(), log=logs.append).run()
    assert sum("(resume)" in line for line in logs) == len(STAGE_FIELDS)
    assert again["designs"] == results["designs"]


@pytest.mark.slow
def test_a_changed_plan_recomputes_that_stage(first_run):
    out, _, _ = first_run
    logs = []
    changed = Reproduction(out, Plan(**{**TINY, "loop_seed": 2}), SerialExecutor(), log=logs.append).run()
    resumed = [line.split("]")[0][1:] for line in logs if "(resume)" in line]
    recomputed = [line.split("]")[0][1:] for line in logs if "running" in line]
    assert resumed == ["gait", "designs", "robot", "clf", "basins", "convergence", "ramps"] and recomputed == ["loops"]
    stored = json.loads((out / "stage_loops.json").read_text())
    assert stored["plan"]["loop_seed"] == 2 and changed["plan"]["loop_seed"] == 2 and changed["loops"]["seed"] == 2


def test_a_recomputed_stage_recomputes_the_later_ones(tmp_path):
    """Stages run in order of dependence: once one is recomputed (its plan fields changed), every
    later one is too, even if its own fields did not change (stub stages, the real bookkeeping)."""
    made = []

    def stages(rep):
        return {name: (lambda name=name: made.append(name) or {"made": name}) for name in ("basins", "ramps", "loops")}

    rep = Reproduction(tmp_path, Plan(**TINY), SerialExecutor(), log=lambda *_: None)
    assert rep._stages(stages(rep)) == [{"made": "basins"}, {"made": "ramps"}, {"made": "loops"}]
    rep = Reproduction(tmp_path, Plan(**TINY), SerialExecutor(), log=lambda *_: None)
    made.clear()
    rep._stages(stages(rep))
    assert made == []  # all resumed
    rep = Reproduction(tmp_path, Plan(**{**TINY, "ramp_steps": 3}), SerialExecutor(), log=lambda *_: None)
    rep._stages(stages(rep))
    assert made == ["ramps", "loops"]  # basins kept, ramps changed, loops after it

def _ship():
    """apps/ship.py as a module (apps are scripts, not part of the package)."""
    import importlib.util
    from pathlib import Path

    path = Path(__file__).resolve().parent.parent / "apps" / "ship.py"
    spec = importlib.util.spec_from_file_location("ship", path)
    mod = importlib.util.module_from_spec(spec)
    spec.loader.exec_module(mod)
    return mod


@pytest.mark.slow
def test_ship_makes_a_report_the_robots_defaults_and_refuses_a_mismatch(first_run, tmp_path, robot, capsys):
    from biped_oc.context import Context
    from biped_oc.exceptions import IdentityError
    from biped_oc.gait import Gait

    out, _, _ = first_run
    ship = _ship()
    assert ship.main([str(out), "--data", str(tmp_path)]) == 0
    gait = Gait.load(tmp_path / "gaits" / "paper.json", robot)
    ctx = Context.load(robot, gait, tmp_path / "designs" / "paper.json")  # the pair loads back, checked
    shipped = DesignFile.load(tmp_path / "designs" / "paper.json")
    report = DesignFile.load(out / "designs.json")
    assert set(report.names()) < set(shipped.names()) and "hand_picked" in shipped.names()
    assert "carried over unchanged to gait" in shipped.sets["hand_picked"]["note"]
    for case in (1, 2):  # the report's sets are shipped as they are
        assert ctx.designs.get("default", case).H_Tp.tolist() == report.get("default", case).H_Tp.tolist()
    assert "kept hand_picked case 2: lambda_s on the new gait" in capsys.readouterr().out
    # a report whose designs belong to another gait: refused, nothing written
    bad = tmp_path / "bad"
    bad.mkdir()
    for name in ("results.json", "gait.json"):
        (bad / name).write_text((out / name).read_text())
    d = json.loads((out / "designs.json").read_text())
    d["gait_digest"] = "0" * 64
    (bad / "designs.json").write_text(json.dumps(d))
    with pytest.raises(IdentityError, match="another gait"):
        ship.main([str(bad), "--data", str(tmp_path / "never")])
    assert not (tmp_path / "never").exists()
    # a broken file being replaced is an error (its sets would be lost), not "nothing shipped yet"
    from biped_oc.exceptions import FileFormatError

    broken = tmp_path / "designs" / "paper.json"
    broken.write_text(broken.read_text()[:100])
    with pytest.raises(FileFormatError):
        ship.main([str(out), "--data", str(tmp_path)])
    assert broken.read_text().startswith("{") and len(broken.read_text()) == 100


def _submit_and_wait(ex, x):
    return ex.submit(pow, x, 2).result()


def test_run_concurrently_keeps_order_and_errors_and_runs_in_process_work_in_order():
    """Searches side by side: results in task order, the first error raised once all are done;
    with an in-process executor the tasks run one after the other in the calling thread."""
    import functools
    import threading
    from concurrent.futures import ThreadPoolExecutor

    from biped_oc.studies import run_concurrently

    with ThreadPoolExecutor(2) as ex:
        assert run_concurrently([functools.partial(_submit_and_wait, ex, x) for x in range(6)], ex) == [0, 1, 4, 9, 16, 25]
        with pytest.raises(TypeError):
            run_concurrently([functools.partial(_submit_and_wait, ex, x) for x in (1, "a", 3)], ex)
    serial, seen = SerialExecutor(), []
    run_concurrently([lambda i=i: seen.append((i, threading.get_ident())) for i in range(3)], serial)
    assert seen == [(i, threading.get_ident()) for i in range(3)]


@pytest.mark.slow
def test_the_robot_family_is_searched_in_rounds_from_the_physical_designs(first_run):
    """Plan.robot = "search": each round's two-step search starts where the last ended (the first at
    the run's physical designs), Case 2 on its round's Case 1 H_Tp; the last round is the family."""
    from biped_oc.optimization import OptimizationResult, Settings

    out, _, _ = first_run
    rounds = ({"budget": (2, 2), "robot_n": 1, "robot_steps": 2},
              {"budget": (2, 2), "robot_n": 1, "robot_steps": 2, "robot_seed": 7, "robot_scales": [1.0]})
    rep = Reproduction(out, Plan(**{**TINY, "robot": "search", "robot_rounds": rounds}), SerialExecutor(),
                       log=lambda *_: None)
    got = rep.robot_designs({})
    assert got["source"] == "search" and len(got["rounds"]) == 2 and got["case2"] == got["rounds"][1]["case2"]
    first, second = (OptimizationResult.from_dict(r["case1"]) for r in got["rounds"])

    def start_of(result, design):
        return Settings(**result.settings).parameterization().parameters(design).tolist()

    assert first.settings["x0"] == pytest.approx(start_of(first, rep.context.designs.get("physical", 1)))
    assert second.settings["x0"] == pytest.approx(start_of(second, first.design("robot")))
    for r in got["rounds"]:
        c1, c2 = (OptimizationResult.from_dict(r[f"case{c}"]) for c in (1, 2))
        assert c2.settings["H_Tp"] == c1.outputs.H_Tp.tolist() and c2.settings["objective"] == "robot"
    assert second.settings["robot_seed"] == 7 and second.settings["robot_scales"] == [1.0]
    # then the reference beyond T, chosen by s* at 1 kHz, goes into the family's designs and records
    from biped_oc.gait import EXTENSIONS
    from biped_oc.reproduce import ROBOT_FAMILY, _stage_design

    choice = got["extension"]
    assert choice["chosen"] in EXTENSIONS and choice["searched_with"] == "hold"
    assert set(choice["s_star"]) == set(EXTENSIONS) and all(set(v) == {"case1", "case2"} for v in choice["s_star"].values())
    for case in (1, 2):
        d = _stage_design(got, case, ROBOT_FAMILY)
        assert d.extension == choice["chosen"] and d.record["extension_choice"] == choice
    # (the tiny plan's s* tie keeps the searches' own: a choice of the other one is applied too)
    other = next(e for e in EXTENSIONS if e != choice["searched_with"])
    forced = {**got, "extension": {**choice, "chosen": other}}
    assert all(_stage_design(forced, case, ROBOT_FAMILY).extension == other for case in (1, 2))


@pytest.mark.parametrize("s, chosen", [({"hold": (2.4, 3.1), "polynomial": (4.7, 6.0)}, "polynomial"),
                                       ({"hold": (5.8, 5.1), "polynomial": (5.6, 5.1)}, "hold"),  # a tie: the search's own
                                       ({"hold": (5.8, 5.1), "polynomial": (5.6, 5.5)}, "hold"),  # within the bracket (0.5)
                                       ({"hold": (1.0, 6.0), "polynomial": (2.0, 2.0)}, "polynomial"),  # the lesser case
                                       ({"hold": (3.0, 1.0), "polynomial": (2.0, 2.0)}, "polynomial")])  # not Case 1 alone
def test_the_robot_familys_extension_is_the_one_whose_lesser_s_star_is_larger(tmp_path, monkeypatch, gait, s, chosen):
    """Reproduction.choose_extension: s* of both cases with each extension (here a stub that
    reads the controller's extension and case), the larger lesser one chosen when it is larger by
    more than the s* bracket (TINY's basin_tol 0.5), else the search's own."""
    from types import SimpleNamespace

    from biped_oc import reproduce
    from biped_oc.design import designs_dir
    from biped_oc.reproduce import EXTENSION_LOOP, ROBOT_FAMILY

    gait.save(tmp_path / "gait.json")
    DesignFile.load(designs_dir() / "paper.json").save(tmp_path / "designs.json")

    calls = []

    def fake_s_star(controller, executor, **kw):
        calls.append(kw["options"].loop)
        return SimpleNamespace(s_star=s[controller.gait.extension][controller.outputs.case - 1])

    monkeypatch.setattr(reproduce, "s_star", fake_s_star)
    rep = Reproduction(tmp_path, Plan(**TINY), SerialExecutor(), log=lambda *_: None)
    stage = rep._shipped_family(ROBOT_FAMILY)
    assert stage["case1"]["extension"] == "hold"  # (the paper robot's shipped family)
    got = rep.choose_extension(stage)
    assert got["chosen"] == chosen and got["searched_with"] == "hold" and got["tol"] == TINY["basin_tol"]
    assert got["s_star"] == {e: {"case1": v[0], "case2": v[1]} for e, v in s.items()}
    assert len(calls) == 4 and all(lp == EXTENSION_LOOP for lp in calls)


@pytest.mark.parametrize("tol, carried", [(None, True), (1e-9, False)])
def test_shipped_designs_carry_over_to_the_same_gait_designed_elsewhere(tmp_path, robot, gait, monkeypatch, tol, carried):
    """The shipped request designed on another host (tests/data: this one, 2026-12) lands 1.3e-6
    from the shipped gait, another digest: within GAIT_CARRY_TOL the shipped robot and clf designs
    are carried over unchanged (the record says from which gait and how far); beyond it (a
    tolerance of 1e-9 here) none are (they are searched)."""
    from pathlib import Path

    from biped_oc import reproduce
    from biped_oc.design import designs_dir
    from biped_oc.gait import Gait
    from biped_oc.reproduce import CLF_FAMILY, ROBOT_FAMILY, gait_distance

    if tol is not None:
        monkeypatch.setattr(reproduce, "GAIT_CARRY_TOL", tol)
    other = Gait.load(Path(__file__).parent / "data" / "paper_gait_designed_elsewhere.json", robot)
    assert other.digest() != gait.digest() and 1e-7 < gait_distance(gait, other) < 1e-5
    other.save(tmp_path / "gait.json")
    files = DesignFile.load(designs_dir() / "paper.json")
    files.gait_digest = other.digest()
    for name in files.sets:  # the run's own design file (its other families made on this gait)
        for case in (1, 2):
            files.put(files.get(name, case).with_(gait_digest=other.digest()))
    files.save(tmp_path / "designs.json")
    rep = Reproduction(tmp_path, Plan(**TINY), SerialExecutor(), log=lambda *_: None)
    for family, base in ((ROBOT_FAMILY, None), (CLF_FAMILY, ROBOT_FAMILY)):
        got = rep._shipped_family(family, base)
        if not carried:
            assert got is None
            continue
        assert got["source"] == "shipped" and got["carried_from"] == gait.digest()
        assert got["gait_distance"] == pytest.approx(gait_distance(gait, other))
        shipped = DesignFile.load(designs_dir() / "paper.json")
        for case in (1, 2):
            mine, theirs = got[f"case{case}"], shipped.get(family, case).to_dict()
            assert mine["gait_digest"] == other.digest() and theirs["gait_digest"] == gait.digest()
            assert {k: v for k, v in mine.items() if k != "gait_digest"} == {k: v for k, v in theirs.items() if k != "gait_digest"}


def test_the_clf_family_is_carried_only_on_the_robot_familys_outputs_and_extension(tmp_path, gait):
    """The CLF-QP family is the CLF-QP on the robot family's outputs and reference beyond T: the
    shipped one is carried over while the run's robot designs share both, and searched again
    (None here) once the robot family's extension differs."""
    from biped_oc.design import designs_dir
    from biped_oc.reproduce import CLF_FAMILY, ROBOT_FAMILY

    gait.save(tmp_path / "gait.json")
    files = DesignFile.load(designs_dir() / "paper.json")
    files.save(tmp_path / "designs.json")
    rep = Reproduction(tmp_path, Plan(**TINY), SerialExecutor(), log=lambda *_: None)
    assert rep._shipped_family(CLF_FAMILY, ROBOT_FAMILY) is not None
    for case in (1, 2):
        files.put(files.get(ROBOT_FAMILY, case).with_(extension="polynomial"))
    files.save(tmp_path / "designs.json")
    rep = Reproduction(tmp_path, Plan(**TINY), SerialExecutor(), log=lambda *_: None)
    assert rep._shipped_family(CLF_FAMILY, ROBOT_FAMILY) is None


def test_the_convergence_stage_removes_an_earlier_runs_walks_it_does_not_make(tmp_path, gait):
    """A run in a folder where an earlier one walked other designs: the walks it makes are written,
    the earlier run's walks of designs it does not walk are removed (they would pass for its own),
    and no other file is touched."""
    import shutil

    from biped_oc.design import designs_dir

    gait.save(tmp_path / "gait.json")
    shutil.copy(designs_dir() / "paper.json", tmp_path / "designs.json")
    stale, other = tmp_path / "walk_paper_qp_case1.npz", tmp_path / "walk_notes.txt"
    stale.write_bytes(b"an earlier run's walk")
    other.write_text("the user's")
    logs = []
    rep = Reproduction(tmp_path, Plan(**{**TINY, "walked": ("robot",)}), SerialExecutor(), log=logs.append)
    walks = rep.convergence()["walks"]
    assert [(w["design"], w["case"]) for w in walks] == [("robot", 1), ("robot", 2)]
    assert sorted(p.name for p in tmp_path.glob("walk_*.npz")) == ["walk_robot_case1.npz", "walk_robot_case2.npz"]
    assert not stale.exists() and other.read_text() == "the user's"
    assert any("removed 1 walks" in m and "walk_paper_qp_case1.npz" in m for m in logs)


def test_the_default_plan_walks_the_brief_set_and_full_walks_everything(tmp_path, gait):
    """The default plan (sized for 6 minutes) starts from the shipped gait and walks WALKED_BRIEF
    (library ramps for LIBRARY_BRIEF only); --full designs the gait, searches the robot and clf
    families with the full budgets and walks every design."""
    import shutil

    from biped_oc.design import designs_dir
    from biped_oc.reproduce import FULL_BUDGETS, LIBRARY_BRIEF, WALKED_BRIEF

    gait.save(tmp_path / "gait.json")
    shutil.copy(designs_dir() / "paper.json", tmp_path / "designs.json")
    brief = Reproduction(tmp_path, Plan(), SerialExecutor(), log=lambda *_: None)
    assert [n for n in WORLD if brief._walked(n)] == [n for n in WORLD if n in WALKED_BRIEF]
    assert {"robot", "robot_io", "clf"} <= set(WALKED_BRIEF) and set(LIBRARY_BRIEF) <= set(WALKED_BRIEF)
    assert not brief._walked("paper_qp") and Plan().gait == "shipped" and Plan().budget_paper < FULL_BUDGETS[0]
    full = Plan.full()
    assert full.walked is None and full.gait == "design" and (full.robot, full.clf) == ("search", "search")
    assert (full.budget_paper, full.budget_robust, full.budget_physical) == FULL_BUDGETS
    assert full.both_worlds and not Plan().both_worlds and full.basin_tol < Plan().basin_tol
    assert all(Reproduction(tmp_path, full, SerialExecutor(), log=lambda *_: None)._walked(n) for n in WORLD)
