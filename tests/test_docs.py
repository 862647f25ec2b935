"""The documentation builds with no warning (``sphinx-build -W``), its generated parts are what the
package says, and the results pages' generator writes only its marked blocks."""

from __future__ import annotations

import json
import subprocess
import sys
from pathlib import Path

import pytest

ROOT = Path(__file__).resolve().parent.parent
DOCS = ROOT / "docs"
sys.path.insert(0, str(DOCS))
import conf  # noqa: E402  (the docs' own configuration: its module list and tutorial converter)

sys.path.remove(str(DOCS))


@pytest.mark.timeout(600)
def test_the_docs_build_without_a_warning(tmp_path):
    """The documented build command, warnings as errors (``-W``), into a temporary folder."""
    out = tmp_path / "html"
    run = subprocess.run([sys.executable, "-m", "sphinx", "-W", "-b", "html", "-q", str(DOCS), str(out)],
                         capture_output=True, text=True, cwd=ROOT)
    assert run.returncode == 0, f"sphinx-build -W failed:\n{run.stderr[-4000:]}"
    assert "WARNING" not in run.stderr and "ERROR" not in run.stderr, run.stderr[-4000:]
    api = (out / "api.html").read_text()
    for name in ("biped_oc.controller.Controller", "biped_oc.simulation.simulate", "biped_oc.stability.monodromy"):
        assert f'id="{name}"' in api, f"the API reference lacks {name}"
    tutorial = (out / "tutorial" / "index.html").read_text()
    assert "LeanAndSwing" in tutorial and "percent-script" not in tutorial


def test_the_api_reference_lists_every_public_module():
    names = conf.package_modules()
    files = [p for p in (ROOT / "biped_oc").rglob("*.py") if not any(s.startswith("_") and s != "__init__.py"
                                                                     for s in p.relative_to(ROOT).parts)]
    assert len(names) == len(files) and len(set(names)) == len(names)  # (no _private module, no __main__)
    assert names[:3] == ["biped_oc", "biped_oc.exceptions", "biped_oc.model"]
    assert "biped_oc.description" in names and "biped_oc._validation" not in names


def test_percent_cells_become_markdown_and_code():
    text = "# %% [markdown]\n# # Title\n#\n# Some *text*.\n\n# %%\nx = 1\nprint(x)\n\n# %%\n\n"
    md = conf.percent_to_markdown(text)
    assert md == "# Title\n\nSome *text*.\n\n```{code-block} python\nx = 1\nprint(x)\n```\n"


def _results(tmp_path) -> Path:
    """A results.json of the shape the generator reads, with one design (no report run needed)."""
    from biped_oc import Context, DesignFile

    ctx = Context.load("paper")
    files = DesignFile(robot=ctx.robot.identity(), gait_digest=ctx.gait.digest())
    for case in (1, 2):
        files.put(ctx.design(case, "physical").with_(name="physical"))
    files.save(tmp_path / "designs.json")
    walks = [{"design": "physical", "case": c, "world": "physical", "lambda_s": 0.5 + c / 10, "fell": c == 1,
              "fall_reason": "swing foot scuffed the ground: at 0.1 s", "steps": 15, "peak_torque": 18.0,
              "min_normal_force": 127.0, "max_friction_ratio": 0.35} for c in (1, 2)]
    results = {
        "plan": {"walk_steps": 15, "basin_tol": 0.1, "ramp_steps": 40, "loop_tol": 0.1},
        "robot": ctx.robot.identity(), "versions": {"biped-oc": "0.1.0", "platform": "x"},
        "timing_s": {"gait": 25.2, "designs": 236.0},
        "gait": {"path": str(tmp_path / "gait.json"), "source": "shipped",
                 "report": {"speed": 0.6, "step_length": 0.35, "T": 0.58333, "peak_torque": 12.8,
                            "periodicity_residual": 8.3e-12, "dynamics_residual": 8.7e-12, "min_normal_force": 127.0,
                            "max_friction_ratio": 0.35, "min_window_clearance": 0.0299, "clearance_window": [0.3, 0.7],
                            "band": {"0.9": {"normal_impulse": 3.8, "liftoff_speed": 0.28}}}},
        "designs": {}, "paper": {"case1": {"lambda_s": 0.95}, "case2": {"lambda_s": 0.57}},
        "worlds": {"ideal": {"label": "ideal"}, "physical": {"label": "physical"}},
        "basins": {"s_star": {"physical_case1_physical": {"s_star": 5.19}, "physical_case2_physical": {"s_star": 5.33}},
                   "maps": {}},
        "convergence": {"walks": walks},
        "ramps": {"runs": [{"design": "physical", "case": 2, "library": False, "world": "physical", "kind": "force",
                            "rate": 0.5, "value_at_fall": 10.0, "fall_reason": "A2 violated at landing: x", "steps": 19}]},
    }
    path = tmp_path / "results.json"
    path.write_text(json.dumps(results))
    return path


def test_the_results_page_generator_rewrites_only_its_blocks(tmp_path):
    from biped_oc.cli import main

    page = tmp_path / "page.md"
    page.write_text("# Mine\n\nHand text before.\n\n<!-- generated: table-b (old) -->\nstale numbers\n"
                    "<!-- end generated: table-b -->\n\nHand text after: s* 5.19.\n")
    assert main(["docs-results", str(_results(tmp_path)), "-o", str(page)]) == 0
    text = page.read_text()
    assert text.startswith("# Mine\n\nHand text before.\n\n") and text.endswith("\n\nHand text after: s* 5.19.\n")
    assert "stale numbers" not in text
    rows = [line for line in text.splitlines() if line.startswith("| Case")]
    assert len(rows) == 2
    assert "| physical | QP, 17.4, 0.8, 0 | time | 0.6 | - | 5.19 | fell, swing foot scuffed the ground | 18 |" in rows[0]
    assert "| 5.33 | walked 15 steps | 18 | 127 | 0.35 |" in rows[1]
    # --only: just the named blocks; the others stay as they are (a larger run's tables)
    page.write_text("<!-- generated: table-b (old) -->\nkept\n<!-- end generated: table-b -->\n"
                    "<!-- generated: table-f (old) -->\nstale\n<!-- end generated: table-f -->\n")
    assert main(["docs-results", str(_results(tmp_path)), "-o", str(page), "--only", "table-f"]) == 0
    text = page.read_text()
    assert "\nkept\n" in text and "stale" not in text and "(this run compares no controllers)" in text
    assert main(["docs-results", str(_results(tmp_path)), "-o", str(page), "--only", "table-z"]) == 2


def test_a_new_results_page_has_every_block_and_a_bad_block_is_refused(tmp_path):
    from biped_oc.exceptions import FileFormatError
    from biped_oc.report import write_results_page

    results = _results(tmp_path)
    text = write_results_page(results, tmp_path / "new.md", "Results").read_text()
    for name in ("source", "gait", "table-a", "table-b", "table-c", "table-d", "table-e", "table-f"):
        assert f"<!-- generated: {name} " in text and f"<!-- end generated: {name} -->" in text
    assert "0.6 m/s, step 0.35 m, T = 0.5833 s" in text and "| 10 (A2 violated at landing) |" in text
    bad = tmp_path / "bad.md"
    bad.write_text("<!-- generated: table-z (x) -->\n<!-- end generated: table-z -->\n")
    with pytest.raises(FileFormatError, match="generated block 'table-z'"):
        write_results_page(results, bad)
    with pytest.raises(FileFormatError, match="not the results.json of a reproduction"):
        write_results_page(tmp_path / "designs.json", bad)
