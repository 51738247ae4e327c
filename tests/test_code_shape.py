"""The code's shape (issue #18): short functions, one atomic writer.

Code lines are a function's lines less its docstring, comments and blank lines.
"""

from __future__ import annotations

import ast
from pathlib import Path

import pytest

ROOT = Path(__file__).resolve().parent.parent
PACKAGES = ("mlo", "pipeline")


def _code_lines(source: list[str], node: ast.AST) -> int:
    body = node.body
    doc: set[int] = set()
    first = body[0] if body else None
    if (
        isinstance(first, ast.Expr)
        and isinstance(first.value, ast.Constant)
        and isinstance(first.value.value, str)
    ):
        doc = set(range(first.lineno, first.end_lineno + 1))
    return sum(
        1
        for i in range(node.lineno, node.end_lineno + 1)
        if i not in doc and source[i - 1].strip() and not source[i - 1].strip().startswith("#")
    )


def _functions():
    for package in PACKAGES:
        for path in sorted((ROOT / package).rglob("*.py")):
            text = path.read_text()
            lines = text.splitlines()
            for node in ast.walk(ast.parse(text)):
                if isinstance(node, (ast.FunctionDef, ast.AsyncFunctionDef)):
                    name = f"{path.relative_to(ROOT)}:{node.lineno} {node.name}"
                    yield name, _code_lines(lines, node)


def test_no_function_is_over_150_code_lines():
    long = {name: n for name, n in _functions() if n > 150}
    assert not long, long


def test_fuse_targets_is_at_most_80_code_lines():
    (n,) = [n for name, n in _functions() if name.endswith(" fuse_targets")]
    assert n <= 80


@pytest.mark.parametrize("package", PACKAGES)
def test_one_module_replaces_files(package):
    callers = [
        str(p.relative_to(ROOT))
        for p in sorted((ROOT / package).rglob("*.py"))
        if "os.replace(" in p.read_text()
    ]
    assert callers == (["mlo/atomic.py"] if package == "mlo" else [])
