"""package.xml, setup.py and the environment agree: one version, and every dependency present.

Dependencies are checked in both directions against the imports (read with ast, functions'
bodies included): every package that reldist_ros/ or launch/ imports is an <exec_depend> /
<depend> (what test/ imports may be a <test_depend>), and every declared key is imported by
the code it serves or listed, with its reason, in NOT_IMPORTED.
"""

from __future__ import annotations

import ast
import importlib
import os
import sys
import time
import xml.etree.ElementTree as ET
from pathlib import Path
from typing import TYPE_CHECKING

import pytest

if TYPE_CHECKING:
    from rclpy.context import Context

PACKAGE = "reldist_ros"
REPO_ROOT = Path(__file__).resolve().parents[2]
PACKAGE_XML = ET.parse(REPO_ROOT / "package.xml").getroot()

# rosdep key -> the Python module it provides (a ROS message package: its .msg module).
# Data-only packages map to None and are found through the ament index instead.
MODULE_OF_KEY: dict[str, str | None] = {
    "rclpy": "rclpy",
    "ament_index_python": "ament_index_python",
    "builtin_interfaces": "builtin_interfaces.msg",
    "std_msgs": "std_msgs.msg",
    "sensor_msgs": "sensor_msgs.msg",
    "geometry_msgs": "geometry_msgs.msg",
    "visualization_msgs": "visualization_msgs.msg",
    "diagnostic_msgs": "diagnostic_msgs.msg",
    "trajectory_msgs": "trajectory_msgs.msg",
    "rosgraph_msgs": "rosgraph_msgs.msg",
    "rcl_interfaces": "rcl_interfaces.msg",
    "launch": "launch",
    "launch_ros": "launch_ros",
    "ros2launch": "ros2launch",
    "tf2_ros": "tf2_ros",
    "nav_msgs": "nav_msgs.msg",
    "std_srvs": "std_srvs.srv",
    "python3-numpy": "numpy",
    "python3-yaml": "yaml",
    "pinocchio": "pinocchio",
    "python3-pybullet-pip": "pybullet",
    "python3-pybullet": "pybullet",
    "python3-daqp-pip": "daqp",
    "python3-numba": "numba",
    "python3-ompl-pip": "ompl",
    "python3-rosbags-pip": "rosbags",
    "python3-matplotlib": "matplotlib",
    "python3-scipy": "scipy",
    "coal": "coal",
    "python3-pytest": "pytest",
    "python3-hypothesis": "hypothesis",
    "python3-pytest-xdist": "xdist",
    "python3-mcap-ros2-support-pip": "mcap_ros2",
    "python3-mcap-pip": "mcap",
    "example-robot-data": None,
}


# Importable modules that another key provides (key -> its further top-level modules).
ALSO_PROVIDES = {"python3-pybullet-pip": ["pybullet_data"]}
# Declared keys that no module imports, and why they are needed anyway.
NOT_IMPORTED = {
    "example-robot-data": "data only: Baxter's URDF and meshes (package://example-robot-data/...)",
    "ros2launch": "the `ros2 launch` command that runs launch/*.launch.py",
    "python3-pytest-xdist": "a pytest plugin: scripts/test.sh runs pytest -n WORKERS",
}
# Not on the package registries of this machine: launch/ cannot be run by the tests here.
NOT_INSTALLABLE_HERE = {"launch", "launch_ros", "ros2launch", "tf2_ros"}


def dependencies(*tags: str) -> list[str]:
    return sorted({e.text or "" for tag in tags for e in PACKAGE_XML.iter(tag)})


def setup_py_keyword(name: str) -> object:
    """The literal value of keyword ``name`` in setup.py's ``setup(...)`` call."""
    tree = ast.parse((REPO_ROOT / "setup.py").read_text())
    for node in ast.walk(tree):
        if isinstance(node, ast.Call) and getattr(node.func, "id", None) == "setup":
            for keyword in node.keywords:
                if keyword.arg == name:
                    return ast.literal_eval(keyword.value)
    raise AssertionError(f"setup.py's setup() has no literal {name}=...")


def test_versions_agree() -> None:
    xml_version = PACKAGE_XML.findtext("version")
    assert xml_version == setup_py_keyword("version"), "package.xml and setup.py versions differ"
    init = (REPO_ROOT / PACKAGE / "__init__.py").read_text()
    assert f'__version__ = "{xml_version}"' in init, f"{PACKAGE}/__init__.py __version__ != {xml_version}"


def test_names_agree() -> None:
    assert PACKAGE_XML.findtext("name") == PACKAGE
    assert (REPO_ROOT / "resource" / PACKAGE).is_file()


def test_licenses_agree() -> None:
    assert PACKAGE_XML.findtext("license") == setup_py_keyword("license")


def test_every_dependency_is_known() -> None:
    unknown = [
        key for key in dependencies("depend", "exec_depend", "test_depend") if key not in MODULE_OF_KEY
    ]
    assert not unknown, f"add these package.xml keys to MODULE_OF_KEY in {Path(__file__).name}: {unknown}"


@pytest.mark.parametrize("key", dependencies("depend", "exec_depend", "test_depend"))
def test_dependency_is_present(key: str) -> None:
    module = MODULE_OF_KEY.get(key)
    if key not in MODULE_OF_KEY:
        pytest.fail(f"unknown dependency key {key!r}")
    if key in NOT_INSTALLABLE_HERE:
        pytest.skip(
            f"{key} is not on this machine's registries (test/system/test_launch_files.py checks launch/)"
        )
    if module is None:
        from ament_index_python.packages import get_package_share_directory

        share = Path(get_package_share_directory(key))
        assert share.is_dir(), f"{key}: share directory {share} missing"
        return
    importlib.import_module(module)


def imported_top_level(*folders: str) -> dict[str, list[str]]:
    """Top-level modules imported by the .py files under ``folders`` -> the files importing them.

    Standard library, reldist_ros itself and the folders' own modules (test/procs.py) left out.
    """
    files = [f for folder in folders for f in sorted((REPO_ROOT / folder).rglob("*.py"))]
    local = {f.stem for f in (REPO_ROOT / "test").rglob("*.py")} | {PACKAGE}  # test/procs.py ...
    found: dict[str, list[str]] = {}
    for path in files:
        for node in ast.walk(ast.parse(path.read_text(), filename=str(path))):
            if isinstance(node, ast.Import):
                names = [alias.name for alias in node.names]
            elif isinstance(node, ast.ImportFrom) and node.level == 0 and node.module:
                names = [node.module]
            else:
                continue
            for name in names:
                top = name.split(".")[0]
                if top not in sys.stdlib_module_names and top not in local:
                    found.setdefault(top, []).append(str(path.relative_to(REPO_ROOT)))
    return found


def key_of_module() -> dict[str, str]:
    """Top-level module -> the dependency key that provides it."""
    keys = {(module or "").split(".")[0]: key for key, module in MODULE_OF_KEY.items() if module}
    keys["pybullet"] = "python3-pybullet-pip"  # the key package.xml uses (MODULE_OF_KEY has both)
    for key, modules in ALSO_PROVIDES.items():
        keys.update(dict.fromkeys(modules, key))
    return keys


@pytest.mark.parametrize(
    ("folders", "tags"),
    [
        (("reldist_ros", "launch"), ("depend", "exec_depend")),
        (("test",), ("depend", "exec_depend", "test_depend")),
    ],
)
def test_every_imported_package_is_declared(folders: tuple[str, ...], tags: tuple[str, ...]) -> None:
    declared = set(dependencies(*tags))
    keys = key_of_module()
    imported = imported_top_level(*folders)
    unknown = {m: files[0] for m, files in imported.items() if m not in keys}
    assert not unknown, f"imports with no dependency key (add to MODULE_OF_KEY): {unknown}"
    missing = {keys[m]: files[0] for m, files in imported.items() if keys[m] not in declared}
    assert not missing, f"package.xml lacks <{'/'.join(tags)}> for (key: first importer) {missing}"


@pytest.mark.parametrize(
    ("tags", "folders"),
    [(("depend", "exec_depend"), ("reldist_ros", "launch")), (("test_depend",), ("test",))],
)
def test_every_declared_package_is_imported_or_justified(
    tags: tuple[str, ...], folders: tuple[str, ...]
) -> None:
    keys = key_of_module()
    used = {keys[m] for m in imported_top_level(*folders) if m in keys}
    unused = [key for key in dependencies(*tags) if key not in used and key not in NOT_IMPORTED]
    assert not unused, (
        f"<{'/'.join(tags)}> that {folders} never import(s) (or justify in NOT_IMPORTED): {unused}"
    )
    stale = [key for key in NOT_IMPORTED if key in used]
    assert not stale, f"NOT_IMPORTED lists keys that are imported after all: {stale}"


@pytest.mark.parametrize(
    "key",
    [key for key in dependencies("depend", "exec_depend") if (MODULE_OF_KEY.get(key) or "").endswith(".msg")],
)
def test_message_package_has_type_support(key: str) -> None:
    # Importing the Python module is lazy; this loads the C type support that publishing needs.
    from rclpy.type_support import check_for_type_support

    module = importlib.import_module(f"{key}.msg")
    message_types = [getattr(module, name) for name in dir(module) if not name.startswith("_")]
    message_types = [t for t in message_types if isinstance(t, type) and hasattr(t, "_TYPE_SUPPORT")]
    assert message_types, f"{key}.msg exports no message types"
    check_for_type_support(message_types[0])


def test_example_robot_data_has_robots() -> None:
    from ament_index_python.packages import get_package_share_directory

    robots = Path(get_package_share_directory("example-robot-data")) / "robots"
    assert robots.is_dir(), f"{robots} missing"
    assert any(robots.glob("*/urdf/*.urdf")), f"no URDFs under {robots}"


def test_middleware_delivers_a_message(ros_context: Context) -> None:
    # The RMW implementation loads, and DDS discovery works on this run's domain.
    import rclpy
    from rclpy.executors import SingleThreadedExecutor
    from std_msgs.msg import String

    assert rclpy.get_rmw_implementation_identifier() == os.environ["RMW_IMPLEMENTATION"]
    talker = rclpy.create_node("metadata_talker", context=ros_context)
    listener = rclpy.create_node("metadata_listener", context=ros_context)
    executor = SingleThreadedExecutor(context=ros_context)
    try:
        received: list[str] = []

        def on_message(message: String) -> None:
            received.append(message.data)

        publisher = talker.create_publisher(String, "metadata_chatter", 10)
        listener.create_subscription(String, "metadata_chatter", on_message, 10)
        executor.add_node(listener)
        deadline = time.monotonic() + 10.0  # [s]
        while not received and time.monotonic() < deadline:
            publisher.publish(String(data="ping"))
            executor.spin_once(timeout_sec=0.05)
        assert received and received[0] == "ping", "no message within 10 s"
    finally:
        executor.shutdown()
        talker.destroy_node()
        listener.destroy_node()
