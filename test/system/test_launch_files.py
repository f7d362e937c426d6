"""launch/*.launch.py: what can be checked without the ``launch`` package (not installable here).

Read with ast, not run: each file defines ``generate_launch_description``; each ``Node(...)``
names package reldist_ros, an executable of setup.py that is installed where ``ros2 launch``
looks, the node's own name (so that the ``<node_name>: ros__parameters:`` sections of a
parameter file reach it) and only parameters that node declares (found by building the node
in-process and listing its parameters, so the check follows whatever table the node
declares them from). The per-robot files include reldist.launch.py with arguments it declares,
for a robot whose config is installed. Every file is installed to share/reldist_ros/launch.
"""

from __future__ import annotations

import ast
from collections.abc import Iterator
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

import pytest
import yaml

PACKAGE = "reldist_ros"
REPO_ROOT = Path(__file__).resolve().parents[2]
LAUNCH_DIR = REPO_ROOT / "launch"
LAUNCH_FILES = sorted(p.name for p in LAUNCH_DIR.glob("*.launch.py"))
CELL_ARGUMENTS = {"robot", "ns", "sim_time", "scenario", "record"}  # what a user of the cell sets


@dataclass
class LaunchedNode:
    """A ``Node(...)`` call of a launch file: its literal keywords and parameter dict keys."""

    file: str
    keywords: dict[str, Any]  # literal values (str); non-literals as None
    parameter_keys: set[str] = field(default_factory=set)


def parse(name: str) -> ast.Module:
    return ast.parse((LAUNCH_DIR / name).read_text(), filename=name)


def calls(tree: ast.AST, func: str) -> Iterator[ast.Call]:
    for node in ast.walk(tree):
        if isinstance(node, ast.Call):
            f = node.func
            if (isinstance(f, ast.Name) and f.id == func) or (
                isinstance(f, ast.Attribute) and f.attr == func
            ):
                yield node


def literal(node: ast.AST) -> Any:
    try:
        return ast.literal_eval(node)
    except ValueError:
        return None


def launched_nodes() -> list[LaunchedNode]:
    found = []
    for name in LAUNCH_FILES:
        for call in calls(parse(name), "Node"):
            keywords = {k.arg: literal(k.value) for k in call.keywords if k.arg}
            node = LaunchedNode(name, keywords)
            for k in call.keywords:
                if k.arg == "parameters":
                    assert isinstance(k.value, ast.List), f"{name}: parameters=[...] should be a list"
                    for item in k.value.elts:
                        if isinstance(item, ast.Dict):
                            for key in item.keys:
                                assert isinstance(key, ast.Constant), f"{name}: parameter names are literals"
                                node.parameter_keys.add(str(key.value))
            found.append(node)
    return found


def declared_arguments(name: str) -> set[str]:
    return {str(literal(c.args[0])) for c in calls(parse(name), "DeclareLaunchArgument")}


def setup_executables() -> dict[str, str]:
    for node in ast.parse((REPO_ROOT / "setup.py").read_text()).body:
        if isinstance(node, ast.Assign) and any(getattr(t, "id", "") == "EXECUTABLES" for t in node.targets):
            return dict(ast.literal_eval(node.value))
    raise AssertionError("setup.py has no literal EXECUTABLES")


# --------------------------------------------------------------------------- the nodes' parameters
def node_class(executable: str) -> Any:
    """The Node subclass that executable runs."""
    from reldist_ros.nodes.camera_node import CameraNode
    from reldist_ros.nodes.controller_node import ControllerNode
    from reldist_ros.nodes.perception_node import PerceptionNode
    from reldist_ros.nodes.record_node import RecordNode
    from reldist_ros.nodes.replay_node import ReplayNode
    from reldist_ros.nodes.scenario_node import ScenarioNode
    from reldist_ros.nodes.sim_node import SimNode

    return {
        "sim": SimNode,
        "controller": ControllerNode,
        "scenario": ScenarioNode,
        "record": RecordNode,
        "replay": ReplayNode,
        "perception": PerceptionNode,
        "camera": CameraNode,
    }[executable]


def built_node(executable: str, context: Any, tmp_path: Path) -> tuple[str, set[str]]:
    """(node name, declared parameter names) of ``executable``'s node built in-process."""
    from rclpy.parameter import Parameter

    overrides = {
        "sim": [Parameter("robot", value="lwr")],
        "controller": [Parameter("robot", value="lwr")],
        "record": [Parameter("output", value=str(tmp_path / "bag"))],
        "replay": [Parameter("bag", value="lwr_s1_static")],
    }.get(executable, [])
    node = node_class(executable)(context=context, parameter_overrides=overrides)
    try:
        return node.get_name(), set(node.list_parameters([], 0).names)
    finally:
        if hasattr(node, "close"):
            node.close()
        node.destroy_node()


@pytest.fixture(scope="module")
def declared(tmp_path_factory: pytest.TempPathFactory) -> dict[str, tuple[str, set[str]]]:
    """executable -> (node name, declared parameters), for every executable the launch files run."""
    import rclpy

    context = rclpy.Context()
    rclpy.init(context=context)
    try:
        exes = sorted({str(n.keywords.get("executable")) for n in launched_nodes()})
        return {exe: built_node(exe, context, tmp_path_factory.mktemp(exe)) for exe in exes}
    finally:
        rclpy.try_shutdown(context=context)


# --------------------------------------------------------------------------- tests
def test_the_cell_and_one_file_per_robot_are_there() -> None:
    assert {"reldist.launch.py", "lwr.launch.py", "baxter.launch.py"} <= set(LAUNCH_FILES), LAUNCH_FILES


@pytest.mark.parametrize("name", LAUNCH_FILES)
def test_launch_file_defines_generate_launch_description(name: str) -> None:
    functions = [n.name for n in parse(name).body if isinstance(n, ast.FunctionDef)]
    assert "generate_launch_description" in functions, name


def test_the_cell_declares_the_arguments_a_user_sets() -> None:
    missing = CELL_ARGUMENTS - declared_arguments("reldist.launch.py")
    assert not missing, f"reldist.launch.py does not declare {sorted(missing)}"


def test_every_node_is_an_installed_executable_of_the_package() -> None:
    from ament_index_python.packages import get_package_prefix

    lib = Path(get_package_prefix(PACKAGE)) / "lib" / PACKAGE
    executables = setup_executables()
    nodes = launched_nodes()
    assert {n.keywords.get("executable") for n in nodes} >= {"sim", "controller", "scenario", "record"}
    for n in nodes:
        exe = n.keywords.get("executable")
        assert n.keywords.get("package") == PACKAGE, n
        assert exe in executables, f"{n.file}: executable {exe!r} is not in setup.py's EXECUTABLES"
        assert (lib / str(exe)).is_file(), f"{n.file}: {lib / str(exe)} is not installed"


def test_every_node_has_its_own_name_and_only_declared_parameters(
    declared: dict[str, tuple[str, set[str]]],
) -> None:
    for n in launched_nodes():
        node_name, parameters = declared[str(n.keywords["executable"])]
        assert n.keywords.get("name") == node_name, (
            f"{n.file}: name={n.keywords.get('name')!r}, node: {node_name!r}"
        )
        unknown = n.parameter_keys - parameters
        assert not unknown, (
            f"{n.file}: {node_name} declares no {sorted(unknown)}; it has {sorted(parameters)}"
        )


@pytest.mark.parametrize("name", [f for f in LAUNCH_FILES if f != "reldist.launch.py"])
def test_robot_file_includes_the_cell_for_an_installed_robot(name: str) -> None:
    from ament_index_python.packages import get_package_share_directory

    includes = list(calls(parse(name), "IncludeLaunchDescription"))
    assert len(includes) == 1, f"{name}: one IncludeLaunchDescription expected"
    paths = [literal(a) for c in calls(parse(name), "PathJoinSubstitution") for a in c.args[0].elts]  # type: ignore[attr-defined]
    assert "reldist.launch.py" in paths, f"{name} does not include reldist.launch.py"
    arguments = next(k.value for k in includes[0].keywords if k.arg == "launch_arguments")
    given = literal(arguments.func.value) if isinstance(arguments, ast.Call) else literal(arguments)
    assert isinstance(given, dict) and given, (
        f"{name}: launch_arguments should be a literal dict(...).items()"
    )
    assert set(given) <= declared_arguments("reldist.launch.py"), given
    robot = given["robot"]
    assert name == f"{robot}.launch.py"
    share = Path(get_package_share_directory(PACKAGE))
    assert (share / "config" / f"{robot}.yaml").is_file(), f"no installed config/{robot}.yaml"


@pytest.mark.parametrize("robot", ["lwr", "baxter"])
def test_the_default_parameter_file_reaches_the_launched_nodes(
    robot: str, declared: dict[str, tuple[str, set[str]]]
) -> None:
    """config/<robot>.yaml, as a ROS parameter file: its sections are launched nodes' parameters."""
    data = yaml.safe_load((REPO_ROOT / "config" / f"{robot}.yaml").read_text())
    sections = {
        key.rsplit("/", 1)[-1]: value["ros__parameters"]
        for key, value in data.items()
        if isinstance(value, dict) and "ros__parameters" in value
    }
    if not sections:
        pytest.skip(f"config/{robot}.yaml is not a ROS parameter file yet (no <node>: ros__parameters:)")
    by_name = dict(declared.values())
    for node_name, values in sections.items():
        assert node_name in by_name, f"config/{robot}.yaml: section {node_name!r} is no launched node"
        unknown = set(values) - by_name[node_name]
        assert not unknown, f"config/{robot}.yaml: {node_name} declares no {sorted(unknown)}"


@pytest.mark.parametrize("name", LAUNCH_FILES)
def test_launch_file_is_installed(name: str) -> None:
    from ament_index_python.packages import get_package_share_directory

    installed = Path(get_package_share_directory(PACKAGE)) / "launch" / name
    assert installed.is_file(), f"{installed} missing: rebuild (bash scripts/setup.sh)"
    assert installed.read_bytes() == (LAUNCH_DIR / name).read_bytes(), f"{installed} is stale: rebuild"
