"""The launch files: every declared argument reaches the node (read from the files' syntax tree,
so it runs without ``launch_ros``), they are installed, and where ``launch_ros`` is importable
they run.
"""

from __future__ import annotations

import ast
import os
import signal
import subprocess
import sys
from pathlib import Path

import pytest
from ros_helpers import in_process_ros, installed_env, wait_for

from graph_motion_glow_ros import demo
from graph_motion_glow_ros.core.completer_parameters import CHOICES, parameter_defaults
from graph_motion_glow_ros.ros import recorder, replay_node

REPO = Path(__file__).resolve().parents[1]
PACKAGE = "graph_motion_glow_ros"
LAUNCH_DIR = REPO / "launch"
INSTALL_SHARE = REPO / "install" / PACKAGE / "share" / PACKAGE
LAUNCHED = INSTALL_SHARE / "launch" / "completer.launch.py"
ROS_OWN_PARAMETERS = {"use_sim_time"}
NODE_ACTIONS = ("Node", "LifecycleNode")


def parse(name: str) -> ast.Module:
    return ast.parse((LAUNCH_DIR / name).read_text(), filename=name)


def call_name(node: ast.AST) -> str | None:
    if isinstance(node, ast.Call):
        func = node.func
        return (
            func.id
            if isinstance(func, ast.Name)
            else func.attr
            if isinstance(func, ast.Attribute)
            else None
        )
    return None


def calls(tree: ast.AST, *names: str) -> list[ast.Call]:
    return [node for node in ast.walk(tree) if call_name(node) in names]


def keyword(call: ast.Call, name: str) -> ast.AST | None:
    return next((k.value for k in call.keywords if k.arg == name), None)


def assigned(tree: ast.AST, value: ast.AST) -> ast.AST:
    """``value`` itself, or what a local name was assigned (``parameters = [...]``)."""
    if isinstance(value, ast.Name):
        for node in ast.walk(tree):
            if isinstance(node, ast.Assign) and any(
                getattr(t, "id", None) == value.id for t in node.targets
            ):
                return node.value
    return value


def configurations(node: ast.AST | None, tree: ast.AST | None = None) -> set[str]:
    """Names of every ``LaunchConfiguration("name")`` inside ``node`` (and, with ``tree``, inside
    what the local names it uses were assigned)."""
    if node is None:
        return set()
    found = {c.args[0].value for c in calls(node, "LaunchConfiguration")}
    if tree is not None:
        for name in {n for n in ast.walk(node) if isinstance(n, ast.Name)}:
            value = assigned(tree, name)
            if value is not name:
                found |= configurations(value)
    return found


def declared(tree: ast.AST) -> dict[str, ast.Call]:
    return {c.args[0].value: c for c in calls(tree, "DeclareLaunchArgument")}


def literal_default(argument: ast.Call) -> object:
    return ast.literal_eval(keyword(argument, "default_value"))


def node_actions(tree: ast.AST) -> dict[str, ast.Call]:
    """executable -> the Node / LifecycleNode action."""
    return {ast.literal_eval(keyword(c, "executable")): c for c in calls(tree, *NODE_ACTIONS)}


def parameter_arguments(tree: ast.AST, action: ast.Call) -> tuple[list[str], dict[str, str]]:
    """(launch arguments given as parameter files, {node parameter: launch argument})."""
    files, values = [], {}
    for item in assigned(tree, keyword(action, "parameters")).elts:
        if isinstance(item, ast.Dict):
            for key, value in zip(item.keys, item.values):
                (name,) = configurations(value)
                values[ast.literal_eval(key)] = name
        else:
            files += sorted(configurations(item))
    return files, values


def test_completer_launch_arguments_reach_the_node() -> None:
    tree = parse("completer.launch.py")
    arguments = declared(tree)
    assert {
        "params_file",
        "namespace",
        "model_path",
        "marker_type",
        "use_sim_time",
        "managed",
    } <= set(arguments)
    actions = node_actions(tree)
    assert set(actions) == {"completer", "completer_managed"}
    assert call_name(actions["completer_managed"]) == "LifecycleNode"
    defaults = parameter_defaults()
    reached: set[str] = set()
    for executable, action in actions.items():
        files, values = parameter_arguments(tree, action)
        assert files == ["params_file"], executable
        assert values == {
            "model_path": "model_path",
            "marker_type": "marker_type",
            "use_sim_time": "use_sim_time",
        }
        assert set(values) <= set(defaults) | ROS_OWN_PARAMETERS, (
            "a parameter the node does not declare"
        )
        assert configurations(keyword(action, "namespace")) == {"namespace"}
        assert (
            ast.literal_eval(keyword(action, "name")) == "completer"
        )  # the params file's section
        assert configurations(keyword(action, "condition")) == {"managed"}
        reached |= set(files) | set(values.values()) | {"namespace", "managed"}
    assert set(arguments) - reached == {"autostart"}  # the one argument for the launch file itself
    assert "autostart" in {name for c in calls(tree, "IfCondition") for name in configurations(c)}
    # the launch defaults are the node's defaults, so launching without arguments changes nothing
    assert literal_default(arguments["model_path"]) == defaults["model_path"]
    assert literal_default(arguments["marker_type"]) == defaults["marker_type"]
    assert (
        tuple(ast.literal_eval(keyword(arguments["marker_type"], "choices")))
        == CHOICES["marker_type"]
    )
    assert literal_default(arguments["use_sim_time"]) == "false"
    path = keyword(arguments["params_file"], "default_value")
    assert call_name(path) == "PathJoinSubstitution"
    share, *parts = path.args[0].elts
    assert (
        call_name(share) == "FindPackageShare"
        and ast.literal_eval(assigned(tree, share.args[0])) == PACKAGE
    )
    assert [ast.literal_eval(p) for p in parts] == ["config", "completer.yaml"]


def placeholder_argv(action: ast.Call, values: dict[str, str]) -> list[str]:
    """The action's ``arguments`` with every launch argument replaced by ``values[name]``."""
    argv = []
    for item in keyword(action, "arguments").elts:
        if isinstance(item, ast.Starred):
            argv += ["/a:pkg/msg/Type", "/b"]  # the demo's topic list
        elif isinstance(item, ast.Constant):
            argv.append(item.value)
        elif call_name(item) == "LaunchConfiguration":
            argv.append(values[item.args[0].value])
        else:  # a path joined below a launch argument
            argv.append("out/x/joined")
    return argv


def test_demo_launch_arguments_reach_the_tools() -> None:
    tree = parse("demo.launch.py")
    arguments = declared(tree)
    actions = node_actions(tree)
    assert set(actions) == {"completer", "record", "replay"}
    reached = configurations(keyword(actions["completer"], "parameters"), tree)
    for tool in ("record", "replay"):
        reached |= configurations(keyword(actions[tool], "arguments"), tree)
    assert reached == set(arguments), f"declared but unused: {set(arguments) - reached}"
    _, values = parameter_arguments(tree, actions["completer"])
    assert values == {"model_path": "model_path"}
    defaults = demo.build_parser().parse_args([])  # ./run.sh demo's
    values = {
        "clip": defaults.clip,
        "clip_name": defaults.clip_name,
        "occlusion": defaults.occlusion,
        "rate": str(defaults.rate),
        "model_path": defaults.model,
        "out": defaults.out,
    }
    replay = replay_node.build_parser().parse_args(placeholder_argv(actions["replay"], values))
    assert (replay.clip_name, replay.occlusion, replay.rate) == (
        defaults.clip_name,
        defaults.occlusion,
        defaults.rate,
    )
    assert replay.wait_for_subscribers == 2 and replay.ground_truth is not None
    record = recorder.build_parser().parse_args(placeholder_argv(actions["record"], values))
    assert record.output is not None and [t[0] for t in record.topics] == ["/a", "/b"]
    # the demo's defaults (./run.sh demo): the launch file takes them from demo.build_parser
    assert "build_parser().parse_args([])" in (LAUNCH_DIR / "demo.launch.py").read_text()
    assert {"clip", "clip_name", "occlusion", "rate", "model_path"} <= set(arguments)


def test_launch_files_installed() -> None:
    if not INSTALL_SHARE.is_dir():
        pytest.skip("package not built (./run.sh setup)")
    for source in LAUNCH_DIR.glob("*.launch.py"):
        installed = INSTALL_SHARE / "launch" / source.name
        assert installed.is_file() and installed.read_text() == source.read_text(), (
            f"{installed}: rebuild"
        )
    assert (INSTALL_SHARE / "config" / "completer.yaml").is_file()


def test_completer_launch_runs(ros_env: dict[str, str], monkeypatch) -> None:
    """Where ``launch_ros`` is importable: launch the completer (plain, then managed, autostart)
    from the installed package and see its outputs appear in the chosen namespace."""
    pytest.importorskip("launch_ros")
    for managed in ("false", "true"):
        script = (
            "import sys, launch\n"
            "from launch.actions import IncludeLaunchDescription\n"
            "from launch.launch_description_sources import PythonLaunchDescriptionSource\n"
            f"source = PythonLaunchDescriptionSource({str(LAUNCHED)!r})\n"
            f"arguments = {{'managed': {managed!r}, 'namespace': 'launched'}}.items()\n"
            "service = launch.LaunchService()\n"
            "service.include_launch_description(launch.LaunchDescription(["
            "IncludeLaunchDescription(source, "
            "launch_arguments=arguments)]))\n"
            "sys.exit(service.run())\n"
        )
        process = subprocess.Popen(
            [sys.executable, "-c", script],
            env=installed_env(ros_env),
            start_new_session=True,
            stdout=subprocess.DEVNULL,
            stderr=subprocess.DEVNULL,
        )
        try:
            with in_process_ros(ros_env, monkeypatch) as node:
                wait_for(
                    lambda: node.count_publishers("/launched/completer/completed_pose") > 0,
                    120.0,
                    f"the launched completer (managed={managed})",
                )
        finally:
            os.killpg(process.pid, signal.SIGINT)
            process.wait(30)
