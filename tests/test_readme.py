"""Every Python block of the README and of the documentation's Markdown pages runs (an example
that falls or raises is a bug)."""

from __future__ import annotations

import re
from pathlib import Path

import pytest

ROOT = Path(__file__).resolve().parent.parent
PAGES = [ROOT / "README.md"] + sorted((ROOT / "docs").rglob("*.md"))
BLOCKS = [(page, i, block) for page in PAGES
          for i, block in enumerate(re.findall(r"```python\n(.*?)```", page.read_text(), flags=re.S))]


def test_the_readme_and_the_guide_have_python_examples():
    names = {page.name for page, _, _ in BLOCKS}
    assert {"README.md", "guide.md"} <= names


@pytest.mark.parametrize("page, index, block", BLOCKS, ids=[f"{p.relative_to(ROOT)}-{i}" for p, i, _ in BLOCKS])
def test_python_block_runs(page, index, block, capsys):
    namespace = {}
    exec(compile(block, f"{page.relative_to(ROOT)} python block {index}", "exec"), namespace)
    res = namespace.get("res")
    if res is not None and hasattr(res, "fell"):
        assert not res.fell, f"the example walk of {page.name} falls: {res.fall_reason}"
