"""package.xml, setup.py and the environment agree: one version, and every dependency present."""

from __future__ import annotations

import ast
import importlib
import os
import time
import xml.etree.ElementTree as ET
from pathlib import Path
from typing import TYPE_CHECKING

import pytest

if TYPE_CHECKING:
    from rclpy.context import Context

PACKAGE = "reldist_ros"
REPO_ROOT = Path(__file__).resolve().parents[1]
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
    "python3-numpy": "numpy",
    "python3-yaml": "yaml",
    "pinocchio": "pinocchio",
    "python3-pybullet-pip": "pybullet",
    "python3-pybullet": "pybullet",
    "python3-rosbags-pip": "rosbags",
    "python3-matplotlib": "matplotlib",
    "python3-pytest": "pytest",
    "python3-hypothesis": "hypothesis",
    "python3-mcap-ros2-support-pip": "mcap_ros2",
    "python3-mcap-pip": "mcap",
    "example-robot-data": None,
}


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
    if module is None:
        from ament_index_python.packages import get_package_share_directory

        share = Path(get_package_share_directory(key))
        assert share.is_dir(), f"{key}: share directory {share} missing"
        return
    importlib.import_module(module)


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
