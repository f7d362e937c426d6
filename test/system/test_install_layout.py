"""The built package is laid out the way ``ros2 run`` and ``get_package_share_directory`` expect.

These tests read what colcon installed (found through the ament index, as on any Jazzy
install), not the source tree: run them after ``bash scripts/setup.sh``.
"""

from __future__ import annotations

import ast
import os
import xml.etree.ElementTree as ET
from pathlib import Path

import pytest

PACKAGE = "reldist_ros"
REPO_ROOT = Path(__file__).resolve().parents[2]

REQUIRED_EXEC_DEPENDS = {
    "rclpy",
    "std_msgs",
    "sensor_msgs",
    "geometry_msgs",
    "visualization_msgs",
    "diagnostic_msgs",
    "trajectory_msgs",
    "rosgraph_msgs",
}


def setup_py_executables() -> dict[str, str]:
    """The ``EXECUTABLES = {...}`` literal of setup.py, read without running setup.py."""
    tree = ast.parse((REPO_ROOT / "setup.py").read_text())
    for node in tree.body:
        if isinstance(node, ast.Assign) and any(
            isinstance(target, ast.Name) and target.id == "EXECUTABLES" for target in node.targets
        ):
            value = ast.literal_eval(node.value)
            assert isinstance(value, dict)
            return value
    raise AssertionError("setup.py has no literal EXECUTABLES = {...} dict")


EXECUTABLES = setup_py_executables()


@pytest.fixture(scope="module")
def prefix() -> Path:
    from ament_index_python.packages import PackageNotFoundError, get_package_prefix

    try:
        return Path(get_package_prefix(PACKAGE))
    except PackageNotFoundError:
        pytest.fail(
            f"{PACKAGE} is not on AMENT_PREFIX_PATH: run `bash scripts/setup.sh` then "
            "`bash scripts/test.sh` (or source install/setup.bash)"
        )


@pytest.fixture(scope="module")
def share(prefix: Path) -> Path:
    from ament_index_python.packages import get_package_share_directory

    path = Path(get_package_share_directory(PACKAGE))
    assert path == prefix / "share" / PACKAGE
    return path


def test_setup_py_declares_executables() -> None:
    assert EXECUTABLES, "setup.py's EXECUTABLES is empty"
    for name, target in EXECUTABLES.items():
        module, _, function = target.partition(":")
        assert module.startswith(f"{PACKAGE}.") and function, f"{name}: bad entry point {target!r}"


@pytest.mark.parametrize("name", sorted(EXECUTABLES))
def test_executable_installed_where_ros2_run_looks(prefix: Path, name: str) -> None:
    # colcon writes the wrapper whether or not the target module exists yet.
    path = prefix / "lib" / PACKAGE / name
    assert path.is_file(), f"{path} missing: ros2 run {PACKAGE} {name} would fail"
    assert os.access(path, os.X_OK), f"{path} is not executable"
    shebang = path.read_text().splitlines()[0]
    assert shebang.startswith("#!"), f"{path} has no shebang"
    interpreter = shebang[2:].split()[0]
    assert os.access(interpreter, os.X_OK), f"{path}: interpreter {interpreter} does not exist"


def test_no_executables_on_bin(prefix: Path) -> None:
    # setup.cfg must send scripts to lib/<pkg>, not bin/, or ros2 run does not find them.
    stray = [name for name in EXECUTABLES if (prefix / "bin" / name).exists()]
    assert not stray, f"installed in bin/ instead of lib/{PACKAGE}/: {stray}"


def test_ament_resource_marker(prefix: Path) -> None:
    marker = prefix / "share" / "ament_index" / "resource_index" / "packages" / PACKAGE
    assert marker.is_file(), f"{marker} missing: the ament index would not list {PACKAGE}"


def test_share_holds_package_xml(share: Path) -> None:
    assert (share / "package.xml").is_file()
    assert (share / "package.xml").read_bytes() == (REPO_ROOT / "package.xml").read_bytes(), (
        "installed package.xml differs from the source: rebuild with `bash scripts/setup.sh`"
    )


def test_share_holds_config_yaml(share: Path) -> None:
    installed = sorted(p.name for p in (share / "config").glob("*.yaml"))
    assert installed, f"no config/*.yaml installed in {share / 'config'}"
    source = sorted(p.name for p in (REPO_ROOT / "config").glob("*.yaml"))
    assert installed == source


def test_share_holds_urdf_dir(share: Path) -> None:
    assert (share / "urdf").is_dir(), f"{share / 'urdf'} missing"


def _files_under(root: Path) -> list[str]:
    if not root.is_dir():
        return []
    return sorted(
        str(p.relative_to(root))
        for p in root.rglob("*")
        if p.is_file() and "__pycache__" not in p.parts and p.name != ".gitkeep"
    )


@pytest.mark.parametrize("folder", ["config", "urdf", "bags"])
def test_every_data_file_is_installed(share: Path, folder: str) -> None:
    # Catches data_files globs that miss nested folders (a rosbag2 bag is a folder).
    source = _files_under(REPO_ROOT / folder)
    installed = set(_files_under(share / folder))
    missing = [name for name in source if name not in installed]
    assert not missing, f"{folder}/ files not installed by setup.py's data_files: {missing}"


def test_package_xml_format_and_build_type(share: Path) -> None:
    root = ET.parse(share / "package.xml").getroot()
    assert root.tag == "package"
    assert root.get("format") == "3"
    assert root.findtext("name") == PACKAGE
    assert root.findtext("export/build_type") == "ament_python"


def test_package_xml_exec_depends(share: Path) -> None:
    root = ET.parse(share / "package.xml").getroot()
    declared = {element.text for element in root.iter("exec_depend")}
    declared |= {element.text for element in root.iter("depend")}
    missing = sorted(REQUIRED_EXEC_DEPENDS - declared)
    assert not missing, f"package.xml lacks <exec_depend> for {missing}"
