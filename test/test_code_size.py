"""Sizes that keep the package readable (docs/architecture.md): one concept per module.

No module of ``core/`` over 500 lines, no class over 250 lines and no function over 60 lines
anywhere in the package (lines from a definition's first line, decorators excluded, to its last).
"""

from __future__ import annotations

import ast
from pathlib import Path

PACKAGE = Path(__file__).resolve().parents[1] / "graph_motion_glow_ros"
MAX_CORE_MODULE_LINES = 500
MAX_CLASS_LINES = 250
MAX_FUNCTION_LINES = 60


def _modules() -> list[Path]:
    return sorted(PACKAGE.rglob("*.py"))


def _definitions(path: Path) -> list[tuple[str, str, int]]:
    """(kind, qualified name, lines) of every class and function in ``path``."""
    found: list[tuple[str, str, int]] = []

    def visit(node: ast.AST, prefix: str) -> None:
        for child in ast.iter_child_nodes(node):
            if isinstance(child, (ast.ClassDef, ast.FunctionDef, ast.AsyncFunctionDef)):
                kind = "class" if isinstance(child, ast.ClassDef) else "function"
                name = f"{prefix}{child.name}"
                found.append((kind, name, child.end_lineno - child.lineno + 1))
                visit(child, f"{name}.")
            else:
                visit(child, prefix)

    visit(ast.parse(path.read_text(encoding="utf-8")), "")
    return found


def test_the_package_has_modules_to_check() -> None:
    assert len(_modules()) > 50 and (PACKAGE / "core" / "completion.py") in _modules()


def test_no_core_module_is_over_500_lines() -> None:
    long = {
        str(p.relative_to(PACKAGE)): n
        for p in _modules()
        if p.parent.name == "core"
        and (n := len(p.read_text(encoding="utf-8").splitlines())) > MAX_CORE_MODULE_LINES
    }
    assert not long, f"core modules over {MAX_CORE_MODULE_LINES} lines: {long}"


def test_no_class_over_250_lines_and_no_function_over_60() -> None:
    limits = {"class": MAX_CLASS_LINES, "function": MAX_FUNCTION_LINES}
    long = [
        f"{path.relative_to(PACKAGE)}: {kind} {name} ({lines} lines)"
        for path in _modules()
        for kind, name, lines in _definitions(path)
        if lines > limits[kind]
    ]
    assert not long, "\n".join(long)
