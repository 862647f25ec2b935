"""The package's modules import each other in one direction: no import cycle, lazy imports included.

Every ``import`` statement of every module (at the top or inside a function) is read with
``ast``; relative imports are resolved; ``from package import name`` counts as importing the
submodule ``name`` when it is one, else the package. The graph of the package's own modules
must be acyclic.
"""

from __future__ import annotations

import ast
from pathlib import Path

import pytest

ROOT = Path(__file__).resolve().parent.parent / "biped_oc"


def module_name(path: Path, root: Path = ROOT) -> str:
    parts = list(path.relative_to(root.parent).with_suffix("").parts)
    if parts[-1] == "__init__":
        parts.pop()
    return ".".join(parts)


def package_modules(root: Path = ROOT) -> dict[str, Path]:
    return {module_name(p, root): p for p in sorted(root.rglob("*.py"))}


def _resolve(base: str, is_package: bool, level: int, target: str | None) -> str:
    """The absolute name of a ``from <level dots><target> import ...`` in module ``base``."""
    parts = base.split(".") if is_package else base.split(".")[:-1]
    if level > 1:
        parts = parts[: len(parts) - (level - 1)]
    return ".".join(parts + ([target] if target else []))


def imports_of(name: str, path: Path, modules: dict[str, Path]) -> set[str]:
    """The package modules that module ``name`` imports anywhere in its body."""
    out = set()
    is_package = path.name == "__init__.py"
    top = name.split(".")[0]
    for node in ast.walk(ast.parse(path.read_text(), str(path))):
        if isinstance(node, ast.Import):
            out.update(a.name for a in node.names if a.name.split(".")[0] == top)
        elif isinstance(node, ast.ImportFrom):
            target = _resolve(name, is_package, node.level, node.module) if node.level else node.module
            if not target or target.split(".")[0] != top:
                continue
            for alias in node.names:
                sub = f"{target}.{alias.name}"
                out.add(sub if sub in modules else target)
    return {m for m in out if m in modules and m != name}


def find_cycle(graph: dict[str, set[str]]) -> list[str] | None:
    """One cycle of ``graph`` as a list of nodes (first == last), or None."""
    state: dict[str, int] = {}
    stack: list[str] = []

    def visit(n):
        state[n] = 1
        stack.append(n)
        for m in sorted(graph.get(n, ())):
            if state.get(m) == 1:
                return stack[stack.index(m):] + [m]
            if m not in state:
                found = visit(m)
                if found:
                    return found
        stack.pop()
        state[n] = 2
        return None

    for n in sorted(graph):
        if n not in state:
            found = visit(n)
            if found:
                return found
    return None


def import_graph(root: Path = ROOT) -> dict[str, set[str]]:
    modules = package_modules(root)
    return {name: imports_of(name, path, modules) for name, path in modules.items()}


def test_the_package_has_no_import_cycle():
    graph = import_graph()
    assert len(graph) > 20 and graph["biped_oc.controller"], "the import walk found nothing to check"
    cycle = find_cycle(graph)
    assert cycle is None, "import cycle: " + " -> ".join(cycle)


def test_outputs_do_not_import_designs():
    assert "biped_oc.design" not in import_graph()["biped_oc.outputs"]
    assert "biped_oc.outputs" in import_graph()["biped_oc.design"]


@pytest.mark.parametrize("lazy", [False, True])
def test_the_walk_finds_a_cycle_when_there_is_one(tmp_path, lazy):
    """The detector on a made-up package whose ``a`` and ``b`` import each other (the second import
    at the top or inside a function, as outputs and design did)."""
    pkg = tmp_path / "pkg"
    (pkg / "sub").mkdir(parents=True)
    (pkg / "__init__.py").write_text("from .a import A\n")
    (pkg / "a.py").write_text("from . import b\nA = 1\n")
    body = "def f():\n    from .a import A\n    return A\n" if lazy else "from .a import A\n"
    (pkg / "b.py").write_text(body)
    (pkg / "sub" / "__init__.py").write_text("")
    (pkg / "sub" / "c.py").write_text("from ..b import f\n")
    graph = import_graph(pkg)
    assert graph["pkg.sub.c"] == {"pkg.b"}
    assert find_cycle(graph) in (["pkg.a", "pkg.b", "pkg.a"], ["pkg.b", "pkg.a", "pkg.b"])
    (pkg / "b.py").write_text("B = 2\n")
    assert find_cycle(import_graph(pkg)) is None
