"""The service's modules import each other at module top only, with no cycle, and each
imports on its own in a fresh interpreter.

The graph is read from the source with ``ast`` (every ``import`` and ``from ... import``,
nested ones included), so a cycle hidden behind an import inside a function is found
too. The checker is first run on small packages that break each rule, so that these
tests can fail.
"""

from __future__ import annotations

import ast
import subprocess
import sys
from pathlib import Path

import pytest

REPO = Path(__file__).resolve().parents[2]

#: Modules allowed imports inside functions, with the reason. service/cli.py is loaded by
#: every ``shapedb`` command (the ``shapedb.commands`` entry point) and imports what one
#: command needs when that command runs: uvicorn (0.13 s), httpx (0.23 s) and the
#: pydantic settings (0.33 s), measured with ``python -X importtime`` on the 2-core machine.
LAZY_IMPORTS_ALLOWED = {"service.cli"}


def modules(root: Path, package: str) -> dict[str, Path]:
    """``{dotted name: file}`` of every module of ``package`` (a directory under ``root``)."""
    out = {}
    for path in sorted((root / package).rglob("*.py")):
        parts = list(path.relative_to(root).with_suffix("").parts)
        if parts[-1] == "__init__":
            parts.pop()
        out[".".join(parts)] = path
    return out


def _imported(node: ast.AST, name: str, is_package: bool, known: dict[str, Path]) -> list[str]:
    """The modules of ``known`` that the import statement ``node`` of module ``name`` loads."""
    if isinstance(node, ast.Import):
        targets = [alias.name for alias in node.names]
    else:
        if node.level:  # relative: from the package of ``name``
            base = name.split(".")
            base = base[: len(base) - node.level + (1 if is_package else 0)]
            source = ".".join(base + ([node.module] if node.module else []))
        else:
            source = node.module or ""
        targets = [f"{source}.{alias.name}" if f"{source}.{alias.name}" in known else source
                   for alias in node.names]
    return [t for t in targets if t in known]


def import_graph(root: Path, package: str) -> tuple[dict[str, set[str]], list[tuple[str, int, str]]]:
    """``(edges, nested)``: the modules each module of ``package`` imports (itself excluded),
    and ``(module, line, statement)`` of every import that is not a module-level statement."""
    known = modules(root, package)
    edges: dict[str, set[str]] = {}
    nested = []
    for name, path in known.items():
        tree = ast.parse(path.read_text(), filename=str(path))
        top = {id(stmt) for stmt in tree.body}
        edges[name] = set()
        for node in ast.walk(tree):
            if not isinstance(node, (ast.Import, ast.ImportFrom)):
                continue
            edges[name].update(t for t in _imported(node, name, path.name == "__init__.py", known) if t != name)
            if id(node) not in top:
                nested.append((name, node.lineno, ast.unparse(node)))
    return edges, nested


def find_cycle(edges: dict[str, set[str]]) -> list[str] | None:
    """One import cycle ``[a, b, ..., a]`` of ``edges``, or None."""
    state: dict[str, int] = {}  # 1: on the current path, 2: done
    path: list[str] = []

    def visit(node: str) -> list[str] | None:
        state[node] = 1
        path.append(node)
        for nxt in sorted(edges.get(node, ())):
            if state.get(nxt) == 1:
                return path[path.index(nxt):] + [nxt]
            if nxt not in state:
                found = visit(nxt)
                if found:
                    return found
        path.pop()
        state[node] = 2
        return None

    for node in sorted(edges):
        if node not in state:
            found = visit(node)
            if found:
                return found
    return None


def _package(tmp_path: Path, files: dict[str, str]) -> Path:
    for rel, text in files.items():
        f = tmp_path / rel
        f.parent.mkdir(parents=True, exist_ok=True)
        f.write_text(text)
    return tmp_path


def test_checker_finds_a_cycle_behind_a_function_level_import(tmp_path):
    root = _package(tmp_path, {
        "pkg/__init__.py": "",
        "pkg/errors.py": "def install():\n    from pkg.codecs import encode\n",
        "pkg/codecs.py": "from pkg.errors import install\n",
    })
    edges, nested = import_graph(root, "pkg")
    assert nested == [("pkg.errors", 2, "from pkg.codecs import encode")]
    assert find_cycle(edges) in (["pkg.codecs", "pkg.errors", "pkg.codecs"],
                                 ["pkg.errors", "pkg.codecs", "pkg.errors"])


def test_checker_resolves_submodules_and_relative_imports(tmp_path):
    root = _package(tmp_path, {
        "pkg/__init__.py": "",
        "pkg/a.py": "from pkg import sub\n",
        "pkg/sub/__init__.py": "from . import leaf\n",
        "pkg/sub/leaf.py": "from ..a import x\n",
    })
    edges, nested = import_graph(root, "pkg")
    assert nested == []
    assert edges["pkg.a"] == {"pkg.sub"} and edges["pkg.sub"] == {"pkg.sub.leaf"}
    assert edges["pkg.sub.leaf"] == {"pkg.a"}
    assert find_cycle(edges) == ["pkg.a", "pkg.sub", "pkg.sub.leaf", "pkg.a"]
    assert find_cycle({"a": {"b"}, "b": set()}) is None


def test_service_imports_at_module_top():
    _, nested = import_graph(REPO, "service")
    assert [n for n in nested if n[0] not in LAZY_IMPORTS_ALLOWED] == []


def test_service_has_no_import_cycle():
    edges, _ = import_graph(REPO, "service")
    assert "service.errors" in edges and "service.handlers" in edges
    assert find_cycle(edges) is None


@pytest.mark.parametrize("name", sorted(modules(REPO, "service")))
def test_each_service_module_imports_alone(name):
    """Imported first, in a fresh interpreter: it needs no other module to be loaded before it."""
    run = subprocess.run([sys.executable, "-c", f"import {name}"], cwd=REPO, capture_output=True, text=True,
                         timeout=120)
    assert run.returncode == 0, run.stderr[-2000:]
