"""The import directions of the packages (docs/database.md, "Code"): read from the source with ``ast``.

The SDK (``shapedb``) is at the bottom, the on-disk format (``store``) above
it, the builder and the service beside each other on top of both; benchmarks
and examples use any of them and nothing imports them. Every import counts,
at module level or inside a function.
"""

import ast
import pathlib

import pytest

ROOT = pathlib.Path(__file__).resolve().parents[1]

PACKAGES = {
    "shapedb": ROOT / "clients" / "python" / "shapedb",
    "store": ROOT / "store",
    "builder": ROOT / "builder",
    "service": ROOT / "service",
}
"""Top-level package name -> its source directory."""

FORBIDDEN = {
    "shapedb": {"store", "builder", "service", "bench", "examples"},
    "store": {"builder", "service", "bench", "examples"},
    "builder": {"service", "bench", "examples"},
    "service": {"builder", "bench", "examples"},
}
"""Top-level package -> the top-level packages its modules must not import."""


def imported_roots(source, filename="<source>"):
    """Top-level names (set of str) of the absolute imports in Python source text."""
    roots = set()
    for node in ast.walk(ast.parse(source, filename=filename)):
        if isinstance(node, ast.Import):
            roots.update(alias.name.split(".")[0] for alias in node.names)
        elif isinstance(node, ast.ImportFrom) and node.level == 0 and node.module:
            roots.add(node.module.split(".")[0])
    return roots


def violations(package, directory):
    """``(path, forbidden root)`` pairs of the .py files under ``directory`` (list of tuples).

    Paths are relative to the directory's parent, e.g. ``builder/runner.py``.
    """
    found = []
    for path in sorted(directory.rglob("*.py")):
        for root in sorted(imported_roots(path.read_text(encoding="utf-8"), str(path)) & FORBIDDEN[package]):
            found.append((path.relative_to(directory.parent).as_posix(), root))
    return found


@pytest.mark.parametrize("package", sorted(PACKAGES))
def test_package_imports_only_what_is_below_it(package):
    directory = PACKAGES[package]
    assert any(directory.rglob("*.py")), f"no Python files under {directory}"
    assert violations(package, directory) == []


def test_imported_roots_sees_every_form_of_import():
    source = (
        "import service.state\n"
        "import numpy as np, builder.tetra\n"
        "from store.reader import DatabaseReader\n"
        "from . import sibling\n"
        "def f():\n"
        "    from bench import queries\n"
    )
    assert imported_roots(source) == {"service", "numpy", "builder", "store", "bench"}


def test_a_forbidden_import_is_reported(tmp_path):
    pkg = tmp_path / "builder"
    (pkg / "sub").mkdir(parents=True)
    (pkg / "ok.py").write_text("from store import layout\nimport shapedb\n", encoding="utf-8")
    (pkg / "sub" / "bad.py").write_text("def f():\n    from service.errors import ServiceError\n", encoding="utf-8")
    assert violations("builder", pkg) == [("builder/sub/bad.py", "service")]
