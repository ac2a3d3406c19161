"""The tests stay out of the code path: nothing in src/ or bench/ imports from tests/ (what both need is in
``colman.testing``), and colman reads no test switch from the environment (the tests patch what they fault)."""

from __future__ import annotations

import ast
from pathlib import Path

import pytest

ROOT = Path(__file__).resolve().parents[2]
SOURCES = sorted([*(ROOT / "src").rglob("*.py"), *(ROOT / "bench").glob("*.py")])
TEST_MODULES = {p.stem for p in (ROOT / "tests").rglob("*.py")}


def _imports_from_tests(path: Path) -> list[str]:
    out = []
    for node in ast.walk(ast.parse(path.read_text(), str(path))):
        names = []
        if isinstance(node, ast.Import):
            names = [a.name for a in node.names]
        elif isinstance(node, ast.ImportFrom) and node.module and node.level == 0:
            names = [node.module]
        for name in names:
            top = name.split(".")[0]
            if top == "tests" or top in TEST_MODULES:
                out.append(f"{path.relative_to(ROOT)}:{node.lineno}: import {name}")
        if (  # sys.path.insert(0, ... "tests" ...) / sys.path.append(...)
            isinstance(node, ast.Call)
            and isinstance(node.func, ast.Attribute)
            and node.func.attr in ("insert", "append")
            and ast.unparse(node.func.value) == "sys.path"
            and any(isinstance(c, ast.Constant) and c.value == "tests" for a in node.args for c in ast.walk(a))
        ):
            out.append(f"{path.relative_to(ROOT)}:{node.lineno}: tests/ on sys.path")
    return out


@pytest.mark.parametrize("path", SOURCES, ids=lambda p: str(p.relative_to(ROOT)))
def test_no_source_imports_from_tests(path: Path) -> None:
    assert _imports_from_tests(path) == []


def test_colman_has_no_test_switches() -> None:
    hits = [str(p.relative_to(ROOT)) for p in (ROOT / "src").rglob("*.py") if "COLMAN_TEST_" in p.read_text()]
    assert hits == []
