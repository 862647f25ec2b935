"""Sphinx configuration of the biped_oc documentation.

Build: ``sphinx-build -W -b html docs docs/_build/html`` (warnings are errors; the test suite
runs the same build, ``tests/test_docs.py``). Pages are Markdown (MyST); the API reference is
generated from the docstrings by autodoc; the tutorial page is made at build time from the
executable script ``tutorial/own_output.py`` (its ``# %%`` cells), so the page is the script.
"""

from __future__ import annotations

import re
import sys
from pathlib import Path

HERE = Path(__file__).resolve().parent
sys.path.insert(0, str(HERE.parent))  # the source tree's package, whatever is installed

project = "biped_oc"
author = "the biped_oc developers"
extensions = ["myst_parser", "sphinx.ext.autodoc", "sphinx.ext.napoleon"]
source_suffix = {".md": "markdown"}
exclude_patterns = ["_build"]
html_theme = "furo"
html_title = "biped_oc"
myst_heading_anchors = 3
autodoc_member_order = "bysource"
autodoc_inherit_docstrings = False  # a method without a docstring of its own shows none (not the stdlib's)
autodoc_default_options = {"members": True, "undoc-members": False, "show-inheritance": True}
autodoc_typehints = "none"  # the docstrings say shapes and units; annotations name private types
napoleon_google_docstring = True
napoleon_numpy_docstring = False
napoleon_use_ivar = True  # "Attributes:" as fields: autodoc documents the dataclass fields once
suppress_warnings = ["myst.xref_missing"]
nitpicky = False

TUTORIAL_MARK = re.compile(r"^<!-- percent-script: (\S+) -->$", re.M)


def percent_to_markdown(text: str) -> str:
    """A ``# %%`` script as Markdown: ``# %% [markdown]`` cells as text (their ``# `` prefixes
    removed), code cells as Python code blocks (``code-block`` directives)."""
    out = []
    for cell in re.split(r"^# %%", text, flags=re.M)[1:]:
        head, _, body = cell.partition("\n")
        if head.strip() == "[markdown]":
            out.append("\n".join(line[2:] if line.startswith("# ") else line.lstrip("#")
                                  for line in body.splitlines()).strip("\n"))
        elif body.strip():
            out.append("```{code-block} python\n" + body.strip("\n") + "\n```")
    return "\n\n".join(out) + "\n"


def _tutorial(app, docname, source):
    def fill(m):
        return percent_to_markdown((HERE / Path(docname).parent / m.group(1)).read_text())

    source[0] = TUTORIAL_MARK.sub(fill, source[0])


CHAIN = ("biped_oc", "biped_oc.exceptions", "biped_oc.model", "biped_oc.description", "biped_oc.robots",
         "biped_oc.gait", "biped_oc.gait_design", "biped_oc.library", "biped_oc.outputs", "biped_oc.design",
         "biped_oc.controller", "biped_oc.clf", "biped_oc.qp", "biped_oc.phase", "biped_oc.context",
         "biped_oc.simulation", "biped_oc.integrator", "biped_oc.sampled", "biped_oc.sensing", "biped_oc.plants", "biped_oc.mujoco",
         "biped_oc.stability", "biped_oc.optimization", "biped_oc.studies", "biped_oc.reproduce",
         "biped_oc.report", "biped_oc.plotting", "biped_oc.viz")
"""The modules in the order of the chain; every other module of the package follows by name."""


def package_modules() -> list[str]:
    """Every public module of the package (no ``_private`` ones, no ``__main__``), in :data:`CHAIN` order."""
    root = HERE.parent / "biped_oc"
    names = []
    for path in sorted(root.rglob("*.py")):
        parts = list(path.relative_to(root.parent).with_suffix("").parts)
        if parts[-1] == "__init__":
            parts.pop()
        if not any(p.startswith("_") for p in parts):
            names.append(".".join(parts))
    return sorted(names, key=lambda n: (CHAIN.index(n) if n in CHAIN else len(CHAIN), n))


def _api(app, docname, source):
    if "<!-- api-modules -->" in source[0]:
        blocks = [f"## `{name}`\n\n```{{eval-rst}}\n.. automodule:: {name}\n"
                  + ("   :no-members:\n" if name == "biped_oc" else "") + "```\n"  # its names are the modules'
                  for name in package_modules()]
        source[0] = source[0].replace("<!-- api-modules -->", "\n".join(blocks))


def setup(app):
    app.connect("source-read", _tutorial)
    app.connect("source-read", _api)
