"""The staged reproduction on a tiny plan: stages, resume, recompute on a changed plan, the report.

The plan starts from the shipped gait (no gait design) with searches of a few dozen
evaluations and walks of 1-2 steps: ~40 s on 2 cores.
"""

from __future__ import annotations

import json

import pytest

from biped_oc.design import DesignFile
from biped_oc.reproduce import Plan, Reproduction, STAGE_FIELDS

from conftest import SerialExecutor

TINY = dict(gait="shipped", budget1=24, budget2=24, restarts=1, basin_max=0.5, basin_tol=0.5, walk_steps=2, grid=2,
            grid_steps=1, ramp_steps=2)


@pytest.fixture(scope="module")
def first_run(tmp_path_factory):
    out = tmp_path_factory.mktemp("reproduce")
    logs = []
    results = Reproduction(out, Plan(**TINY), SerialExecutor(), log=logs.append).run()
    return out, results, logs


@pytest.mark.slow
def test_report_files(first_run, gait):
    out, results, logs = first_run
    for name in ("index.html", "table.md", "results.json", "gait.json", "designs.json"):
        assert (out / name).is_file(), name
    assert {p.name for p in (out / "figures").glob("*.png")} >= {"fig4_ramps.png", "basin_maps.png",
                                                                  "fig2_convergence_paper.png", "gait_joint_angles.png"}
    assert results["gait"]["digest"] == gait.digest() and results["robot"]["name"] == "paper"
    assert set(results["designs"]) == {"paper_case1", "paper_case2", "robust_case1", "robust_case2"}
    assert len(results["ramps"]["runs"]) == 16
    html = (out / "index.html").read_text()
    assert "Case 2, robust objective" in html and "falls at force +" in html
    # the design file of the run: tied to its gait, usable as --design
    files = DesignFile.load(out / "designs.json")
    assert files.gait_digest == gait.digest() and files.get("default", 2).name == "robust"


@pytest.mark.slow
def test_a_rerun_resumes_every_stage(first_run):
    out, results, _ = first_run
    logs = []
    again = Reproduction(out, Plan(**TINY), SerialExecutor(), log=logs.append).run()
    assert sum("(resume)" in line for line in logs) == len(STAGE_FIELDS)
    assert again["designs"] == results["designs"]


@pytest.mark.slow
def test_a_changed_plan_recomputes_that_stage_and_the_later_ones(first_run):
    out, _, _ = first_run
    logs = []
    changed = Reproduction(out, Plan(**{**TINY, "grid_steps": 2}), SerialExecutor(), log=logs.append).run()
    resumed = [line.split("]")[0][1:] for line in logs if "(resume)" in line]
    recomputed = [line.split("]")[0][1:] for line in logs if "running" in line]
    assert resumed == ["gait", "designs", "convergence"] and recomputed == ["basins", "ramps"]
    stored = json.loads((out / "stage_basins.json").read_text())
    assert stored["plan"]["grid_steps"] == 2 and changed["plan"]["grid_steps"] == 2
