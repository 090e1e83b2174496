"""Imports go one way: core ← io ← cli, core ← blender; nothing but the entry point imports cli."""

import ast

import pytest

from tests.subprocesses import REPOSITORY

PACKAGE = REPOSITORY / "laplace_addon"
# What each part may not import (as laplace_addon.<part>).
FORBIDDEN = {
    "core": {"io", "cli", "blender"},
    "io": {"cli", "blender"},
    "blender": {"cli"},
    "bench": {"cli"},
    "samples": {"cli"},
}


def imported_parts(path):
    """The laplace_addon subpackages that `path` imports, absolute or relative."""
    tree = ast.parse(path.read_text(), filename=str(path))
    inside = path.is_relative_to(PACKAGE)
    depth = len(path.relative_to(PACKAGE).parts) - 1 if inside else 0
    parts = set()
    for node in ast.walk(tree):
        if isinstance(node, ast.Import):
            names = [alias.name for alias in node.names]
        elif isinstance(node, ast.ImportFrom):
            if node.level and inside:
                # `from ..io import x` in laplace_addon/cli/main.py names laplace_addon.io.
                base = list(path.relative_to(PACKAGE).parts[: depth - node.level + 1])
                module = [*base, *(node.module.split(".") if node.module else [])]
                names = [".".join(["laplace_addon", *module])]
                if not node.module:
                    names = [".".join(["laplace_addon", *base, alias.name]) for alias in node.names]
            else:
                names = [node.module or ""]
        else:
            continue
        for name in names:
            pieces = name.split(".")
            if pieces[0] == "laplace_addon" and len(pieces) > 1:
                parts.add(pieces[1])
    return parts


def sources(part):
    root = PACKAGE / part if (PACKAGE / part).is_dir() else REPOSITORY / part
    return sorted(root.rglob("*.py"))


@pytest.mark.parametrize("part", sorted(FORBIDDEN))
def test_imports_go_one_way(part):
    files = sources(part)
    assert files
    wrong = {
        str(path.relative_to(REPOSITORY)): sorted(imported_parts(path) & FORBIDDEN[part])
        for path in files
    }
    assert {name: parts for name, parts in wrong.items() if parts} == {}


def test_the_import_checker_sees_relative_and_absolute_imports():
    assert imported_parts(PACKAGE / "cli" / "main.py") >= {"core", "io"}
    assert "core" in imported_parts(PACKAGE / "io" / "transforms.py")
