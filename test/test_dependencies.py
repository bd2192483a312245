"""Dependencies run one way, core <- ros <- tools (docs/architecture.md), read from the imports.

Every ``import`` statement of every module (module level and inside functions) is parsed with
``ast``: ``core`` imports neither rclpy, ROS messages nor the ``ros`` layer or a tool; ``ros``
imports no tool; what the tests take from a tool module is defined by that tool, not re-exported
from ``core``.
"""

from __future__ import annotations

import ast
from pathlib import Path

import pytest

REPO = Path(__file__).resolve().parents[1]
PACKAGE = "graph_motion_glow_ros"
SOURCE = REPO / PACKAGE
TOOLS = sorted(p.stem for p in SOURCE.glob("*.py") if p.stem != "__init__")
ROS_DISTRIBUTION = (
    "rclpy",
    "rosidl_runtime_py",
    "builtin_interfaces",
    "rcl_interfaces",
    "rosgraph_msgs",
)


def module_name(path: Path) -> str:
    parts = (
        (path.relative_to(REPO) if path.is_relative_to(REPO) else Path(path.name))
        .with_suffix("")
        .parts
    )
    return ".".join(parts[:-1] if parts[-1] == "__init__" else parts)


def imported_modules(path: Path) -> list[tuple[str, list[str]]]:
    """(absolute module, imported names) of every import in ``path``; relative imports resolved."""
    tree = ast.parse(path.read_text(encoding="utf-8"), filename=str(path))
    package = module_name(path).rsplit(".", 1)[0] if path.stem != "__init__" else module_name(path)
    found = []
    for node in ast.walk(tree):
        if isinstance(node, ast.Import):
            found += [(alias.name, []) for alias in node.names]
        elif isinstance(node, ast.ImportFrom):
            base = node.module or ""
            if node.level:
                anchor = package.split(".")[: len(package.split(".")) - node.level + 1]
                base = ".".join(anchor + ([base] if base else []))
            names = [alias.name for alias in node.names]
            found.append((base, names))
            found += [(f"{base}.{name}", []) for name in names]  # ``from package import module``
    return found


def is_ros(module: str) -> bool:
    top = module.split(".")[0]
    return top in ROS_DISTRIBUTION or top.endswith("_msgs")


def is_tool(module: str) -> bool:
    parts = module.split(".")
    return len(parts) >= 2 and parts[0] == PACKAGE and parts[1] in TOOLS


def is_ros_layer(module: str) -> bool:
    return module.split(".")[:2] == [PACKAGE, "ros"]


def modules_of(folder: Path) -> list[Path]:
    return sorted(folder.glob("*.py"))


def test_every_installed_tool_is_a_tool_module() -> None:
    setup = ast.parse((REPO / "setup.py").read_text(encoding="utf-8"))
    installed = next(
        ast.literal_eval(node.value)
        for node in setup.body
        if isinstance(node, ast.Assign) and getattr(node.targets[0], "id", "") == "TOOLS"
    )
    assert set(installed) <= set(TOOLS) and "bench" in installed


@pytest.mark.parametrize("path", modules_of(SOURCE / "core"), ids=lambda p: p.name)
def test_core_imports_no_ros_and_no_layer_above_it(path: Path) -> None:
    wrong = [m for m, _ in imported_modules(path) if is_ros(m) or is_ros_layer(m) or is_tool(m)]
    assert not wrong, f"{path.name} imports {wrong}"


@pytest.mark.parametrize("path", modules_of(SOURCE / "ros"), ids=lambda p: p.name)
def test_the_ros_layer_imports_no_tool(path: Path) -> None:
    wrong = [m for m, _ in imported_modules(path) if is_tool(m)]
    assert not wrong, f"{path.name} imports {wrong}"


def defined_names(path: Path) -> set[str]:
    """Names a module defines itself at module level (functions, classes, assignments)."""
    names = set()
    for node in ast.parse(path.read_text(encoding="utf-8")).body:
        if isinstance(node, (ast.FunctionDef, ast.AsyncFunctionDef, ast.ClassDef)):
            names.add(node.name)
        elif isinstance(node, (ast.Assign, ast.AnnAssign)):
            targets = node.targets if isinstance(node, ast.Assign) else [node.target]
            names |= {t.id for t in targets if isinstance(t, ast.Name)}
    return names


@pytest.mark.parametrize("path", modules_of(REPO / "test"), ids=lambda p: p.name)
def test_tests_take_from_a_tool_only_what_the_tool_defines(path: Path) -> None:
    for module, names in imported_modules(path):
        if not is_tool(module) or module.count(".") != 1:
            continue
        assert path.name.startswith("test_"), (
            f"{path.name}: a fixture module imports the tool {module}"
        )
        reexported = sorted(set(names) - defined_names(SOURCE / f"{module.split('.')[1]}.py"))
        assert not reexported, (
            f"{path.name} takes {reexported} from {module}: import them from core"
        )


def test_the_checker_sees_a_wrong_import(tmp_path: Path) -> None:
    module = tmp_path / "example.py"
    module.write_text(
        "import rclpy\n\ndef late():\n    from graph_motion_glow_ros.bench import main\n"
    )
    found = [m for m, _ in imported_modules(module)]
    assert any(is_ros(m) for m in found) and any(is_tool(m) for m in found)
