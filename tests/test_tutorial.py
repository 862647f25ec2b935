"""The tutorial (``docs/tutorial/own_output.py``) runs from top to bottom in a fresh process and
writes what it says: the browser playback of its tuned output. Its own ``assert`` lines check
the Jacobians, the walk and that the tuning did not make lambda_s worse."""

from __future__ import annotations

import os
import subprocess
import sys
import time
from pathlib import Path

import pytest

SCRIPT = Path(__file__).resolve().parent.parent / "docs" / "tutorial" / "own_output.py"


@pytest.mark.timeout(120)
def test_the_tutorial_runs(tmp_path):
    env = dict(os.environ, BIPED_OC_TUTORIAL_OUT=str(tmp_path / "out"), MPLBACKEND="Agg")
    env["PYTHONPATH"] = os.pathsep.join([str(SCRIPT.parents[2])] + [p for p in [env.get("PYTHONPATH")] if p])
    t = time.perf_counter()
    run = subprocess.run([sys.executable, str(SCRIPT)], capture_output=True, text=True, cwd=tmp_path, env=env)
    seconds = time.perf_counter() - t
    assert run.returncode == 0, run.stderr[-3000:]
    out = run.stdout
    assert "fell: False" in out and "lambda_s = " in out and "monodromies: k = " in out
    page = tmp_path / "out" / "own_output.html"
    assert page.stat().st_size > 100_000 and b"<html" in page.read_bytes()[:2000].lower()
    print(f"the tutorial took {seconds:.1f} s")
