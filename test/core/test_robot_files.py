"""Robot files by path, by URI and on RELDIST_ROS_ROBOT_PATH; every error names what is wrong.

A robot is found by name (the robot path, then the package's robots/), by a path (anything
with a ``/`` or ending in ``.yaml``) or a URI (``package://<pkg>/...`` through the ament index,
example-robot-data also without it). Its parameter file is ``<stem>.params.yaml`` beside it
(or ``config/<stem>.yaml`` in a package's layout), or given. Each broken copy of a shipped
robot file below fails with a message that names the field, the joint or the point, the value
and what would have been valid.
"""

from __future__ import annotations

import os
import re
import shutil
from pathlib import Path
from typing import Any

import pytest
import yaml

from reldist_ros.core.config import (
    ROBOT_PATH_ENV,
    available_robots,
    example_robot_data_share,
    find_robot,
    load_robot,
    package_share,
    robot_params_file,
    share_dir,
)
from reldist_ros.core.exceptions import ConfigError, FrameNotFound, UnknownRobot
from reldist_ros.core.robot import RobotModel

DATA = Path(__file__).resolve().parents[1] / "data"
ERD_BAXTER = "robots/baxter_description/urdf/baxter.urdf"


def robot_data(name: str) -> dict[str, Any]:
    """A shipped robot file as data (to write broken copies of)."""
    with (share_dir() / "robots" / f"{name}.yaml").open() as f:
        return yaml.safe_load(f)


def write(path: Path, data: dict[str, Any]) -> Path:
    path.parent.mkdir(parents=True, exist_ok=True)
    path.write_text(yaml.safe_dump(data, sort_keys=False))
    return path


def planar2_copy(folder: Path) -> Path:
    """test/data's planar 2R arm (robot file + URDF) copied into ``folder``."""
    folder.mkdir(parents=True, exist_ok=True)
    shutil.copy(DATA / "planar2.urdf", folder / "planar2.urdf")
    return Path(shutil.copy(DATA / "planar2.yaml", folder / "planar2.yaml"))


PARAMS = "/**/reldist_controller:\n  ros__parameters:\n    robot: {robot}\n    gain: 7.5\n"


# ------------------------------------------------------------------------ by path and by URI
def test_a_robot_file_by_absolute_path(tmp_path: Path) -> None:
    path = write(tmp_path / "my_iiwa.yaml", robot_data("iiwa"))
    spec = load_robot(str(path))
    assert spec.name == "iiwa" and spec.source == path
    assert spec.controller == {} and spec.sim == {}  # no parameter file beside it: the defaults
    assert RobotModel(spec).nv == 7
    assert load_robot(path).source == path  # a Path too


def test_a_robot_file_by_relative_path(tmp_path: Path, monkeypatch: pytest.MonkeyPatch) -> None:
    planar2_copy(tmp_path / "arms")
    monkeypatch.chdir(tmp_path)
    for ref in ("arms/planar2.yaml", "./arms/planar2.yaml"):
        spec = load_robot(ref)
        assert spec.source == tmp_path / "arms" / "planar2.yaml"  # absolute, once resolved
        assert spec.urdf == tmp_path / "arms" / "planar2.urdf"  # relative to the robot file
    monkeypatch.chdir(tmp_path / "arms")
    assert load_robot("planar2.yaml").name == "planar2"  # ends in .yaml: a path, not a name
    with pytest.raises(UnknownRobot):
        load_robot("planar2")  # a bare name is looked up in the robot path, not here


def test_example_robot_data_by_package_uri_with_and_without_the_ament_index(
    tmp_path: Path, monkeypatch: pytest.MonkeyPatch
) -> None:
    """``package://example-robot-data/...``, as a ROS user writes it, in the urdf field."""
    data = robot_data("baxter")
    data["robot"]["urdf"] = f"package://example-robot-data/{ERD_BAXTER}"
    path = write(tmp_path / "baxter_by_uri.yaml", data)
    expected = example_robot_data_share() / ERD_BAXTER
    assert load_robot(str(path)).urdf.resolve() == expected.resolve()
    # pip-installed example-robot-data is not in the ament index unless its cmeel prefix is on
    # AMENT_PREFIX_PATH (scripts/env.sh puts it there): its cmeel share then.
    kept = [p for p in os.environ.get("AMENT_PREFIX_PATH", "").split(os.pathsep) if "cmeel" not in p]
    monkeypatch.setenv("AMENT_PREFIX_PATH", os.pathsep.join(kept))
    assert package_share("example-robot-data") == example_robot_data_share()
    spec = load_robot(str(path))
    assert spec.urdf == expected
    assert RobotModel(spec).nv == 14


def test_any_package_by_uri_through_the_ament_index(tmp_path: Path, monkeypatch: pytest.MonkeyPatch) -> None:
    """A user's own package (here a bare ament prefix): the robot by URI, its parameters in config/."""
    prefix = tmp_path / "install"
    (prefix / "share" / "ament_index" / "resource_index" / "packages").mkdir(parents=True)
    (prefix / "share" / "ament_index" / "resource_index" / "packages" / "my_robots").touch()
    share = prefix / "share" / "my_robots"
    planar2_copy(share / "robots")
    (share / "config").mkdir()
    (share / "config" / "planar2.yaml").write_text(PARAMS.format(robot="planar2"))
    monkeypatch.setenv("AMENT_PREFIX_PATH", f"{prefix}{os.pathsep}{os.environ.get('AMENT_PREFIX_PATH', '')}")
    spec = load_robot("package://my_robots/robots/planar2.yaml")
    assert spec.source == share / "robots" / "planar2.yaml"
    assert spec.controller == {"gain": 7.5}  # robots/ beside config/: the package layout
    # ... and in a robot file's urdf field, relative to nothing
    data = yaml.safe_load((DATA / "planar2.yaml").read_text())
    data["robot"]["urdf"] = "package://my_robots/robots/planar2.urdf"
    assert (
        load_robot(str(write(tmp_path / "elsewhere" / "p.yaml", data))).urdf
        == share / "robots" / "planar2.urdf"
    )


def test_the_shipped_schemes_still_resolve(tmp_path: Path) -> None:
    assert load_robot("package://reldist_ros/robots/lwr.yaml").source == share_dir() / "robots" / "lwr.yaml"
    assert load_robot(f"file://{share_dir() / 'robots' / 'iiwa.yaml'}").name == "iiwa"
    assert load_robot("iiwa").urdf.name == "model.urdf"  # pybullet_data://
    assert load_robot("baxter").urdf.name == "baxter.urdf"  # example-robot-data://
    assert load_robot("lwr").urdf == share_dir() / "urdf" / "lwr.urdf"  # package://reldist_ros/


# ------------------------------------------------------------------------ the robot path
def test_the_robot_path_adds_folders_before_the_shipped_robots(
    tmp_path: Path, monkeypatch: pytest.MonkeyPatch
) -> None:
    mine, other = tmp_path / "mine", tmp_path / "other"
    planar2_copy(mine)
    data = robot_data("lwr")
    data["robot"]["home"][1] = 0.6
    write(other / "lwr.yaml", data)  # shadows the shipped lwr, as an overlay does
    monkeypatch.setenv(ROBOT_PATH_ENV, f"{mine}{os.pathsep}{os.pathsep}{other}")
    assert {"planar2", "lwr", "baxter", "iiwa"} <= set(available_robots())
    assert load_robot("planar2").source == mine / "planar2.yaml"
    assert load_robot("lwr").home[1] == 0.6
    assert load_robot("baxter").source == share_dir() / "robots" / "baxter.yaml"  # still found
    with pytest.raises(UnknownRobot, match=re.escape(str(mine))):  # the message lists the folders
        load_robot("nope")


# ------------------------------------------------------------------------ the parameter file
def test_the_parameter_file_beside_the_robot_file_or_given(tmp_path: Path) -> None:
    path = planar2_copy(tmp_path)
    assert robot_params_file(path) is None
    (tmp_path / "planar2.params.yaml").write_text(PARAMS.format(robot="planar2"))
    assert robot_params_file(path) == tmp_path / "planar2.params.yaml"
    assert load_robot(str(path)).controller == {"gain": 7.5}
    # robot: may name it by name, by the file's path or by a URI of it
    (tmp_path / "planar2.params.yaml").write_text(PARAMS.format(robot=path))
    assert load_robot(str(path)).controller == {"gain": 7.5}
    given = tmp_path / "fast.yaml"
    given.write_text(PARAMS.format(robot="planar2").replace("7.5", "12.0"))
    assert load_robot(str(path), params=given).controller == {"gain": 12.0}
    (tmp_path / "planar2.params.yaml").write_text(PARAMS.format(robot="lwr"))
    with pytest.raises(ConfigError, match=r"robot: 'lwr', but the file is for 'planar2'"):
        load_robot(str(path))
    with pytest.raises(ConfigError, match=r"params: parameter file 'nope.yaml' .* does not exist"):
        load_robot(str(path), params="nope.yaml")
    # a parameter file is not a robot file
    with pytest.raises(ConfigError, match=r"is not a robot file.*ROS parameter file"):
        load_robot(str(tmp_path / "planar2.params.yaml"))
    assert "planar2.params" not in available_robots()


# ------------------------------------------------------------------------ errors name the field
def broken(tmp_path: Path, name: str, change) -> Path:
    data = robot_data(name)
    change(data["robot"])
    return write(tmp_path / f"{name}_broken.yaml", data)


def model_error(path: Path) -> str:
    with pytest.raises(ConfigError) as err:
        RobotModel(load_robot(str(path)))
    return str(err.value)


def test_home_outside_the_limits_names_the_joint_its_value_and_its_limits(tmp_path: Path) -> None:
    path = broken(tmp_path, "lwr", lambda r: r["home"].__setitem__(3, -2.5))
    message = model_error(path)
    lower, upper = RobotModel(load_robot("lwr")).q_lower[3], RobotModel(load_robot("lwr")).q_upper[3]
    assert f"{path} robot.home" in message
    assert f"home[3] lwr_joint_4 = -2.5 rad is outside its limits [{lower:.6g}, {upper:.6g}]" in message
    assert "lwr_joint_1" not in message  # only the joint that is outside


def test_an_unknown_frame_names_the_point_the_frame_and_the_links(tmp_path: Path) -> None:
    path = broken(tmp_path, "lwr", lambda r: r["points"][5].__setitem__("frame", "lwr_link_9"))
    with pytest.raises(FrameNotFound) as err:
        RobotModel(load_robot(str(path)))
    message = str(err.value)
    point = robot_data("lwr")["robot"]["points"][5]["name"]
    assert f"{path} robot.points[5].frame: point {point!r} is on frame 'lwr_link_9'" in message
    assert "its links: [" in message and "'lwr_link_3'" in message and "'lwr_pen_tip'" in message
    assert "lwr_joint_3" not in message  # links, not joints
    # a joint's frame is not a link either
    path = broken(tmp_path, "lwr", lambda r: r["points"][5].__setitem__("frame", "lwr_joint_3"))
    assert "'lwr_joint_3', which is not a link" in model_error(path)


def test_a_missing_urdf_names_the_uri_and_the_path_it_resolved_to(tmp_path: Path) -> None:
    path = broken(tmp_path, "lwr", lambda r: r.__setitem__("urdf", "package://reldist_ros/urdf/nope.urdf"))
    with pytest.raises(ConfigError) as err:
        load_robot(str(path))
    assert str(err.value) == (
        f"{path} robot.urdf: 'package://reldist_ros/urdf/nope.urdf' resolves to "
        f"{share_dir() / 'urdf' / 'nope.urdf'}, which does not exist"
    )
    path = broken(tmp_path, "lwr", lambda r: r.__setitem__("urdf", "nope.urdf"))  # relative to the file
    with pytest.raises(ConfigError, match=re.escape(f"resolves to {tmp_path / 'nope.urdf'}, which does not")):
        load_robot(str(path))
    path = broken(tmp_path, "lwr", lambda r: r.__setitem__("urdf", "package://no_such_pkg/a.urdf"))
    with pytest.raises(ConfigError, match=r"robot.urdf: 'package://no_such_pkg/a.urdf' does not resolve: "):
        load_robot(str(path))


@pytest.mark.parametrize(
    ("change", "expected"),
    [
        (
            lambda r: (
                r["joints"].__setitem__(2, "lwr_joint_x"),
                r["joint_limits"].__setitem__("lwr_joint_x", r["joint_limits"].pop("lwr_joint_3")),
            ),
            r"robot.joints\[2\] .*: joint 'lwr_joint_x' is not",
        ),
        (
            lambda r: r.__setitem__("locked_joints", {"gripper": 0.0}),
            r"robot.locked_joints.gripper .*'gripper'",
        ),
        (lambda r: r.__setitem__("locked_joints", {"lwr_joint_2": 0.0}), "both controlled"),
    ],
    ids=["joint", "locked", "both"],
)
def test_an_unknown_joint_names_the_field(tmp_path: Path, change, expected: str) -> None:
    message = model_error(broken(tmp_path, "lwr", change))
    assert re.search(expected, message), message
    if "not in" in message:
        assert "valid joints: [" in message and "lwr_joint_7" in message


@pytest.mark.parametrize(
    ("change", "expected"),
    [
        (
            lambda r: r.__setitem__("joint_limit", r.pop("joint_limits")),
            r"robot: unknown keys \['joint_limit'\]",
        ),
        (
            lambda r: r["points"][0].__setitem__("raduis", 0.1),
            r"robot.points\[0\]: unknown keys \['raduis'\]",
        ),
        (lambda r: r["goals"][1].__setitem__("wieght", 1.0), r"robot.goals\[1\]: unknown keys \['wieght'\]"),
        (
            lambda r: r["targets"][0].__setitem__("frame", "x"),
            r"robot.targets\[0\]: unknown keys \['frame'\]",
        ),
        (
            lambda r: r["report"].__setitem__("tip_goal", "nib"),
            r"robot.report.tip_goal: goal 'nib' is not one of",
        ),
        (
            lambda r: r["points"][3].__setitem__("radius", -0.1),
            r"robot.points\[3\].radius: must be >= 0, got -0.1",
        ),
        (lambda r: r["home"].__setitem__(6, "x"), r"robot.home\[6\]: expected a number, got 'x'"),
        (
            lambda r: r["targets"].append(dict(r["targets"][0])),
            r"robot.targets: duplicate target names \['target'\]",
        ),
        (
            lambda r: r["joint_limits"]["lwr_joint_2"].pop("max_jerk"),
            r"robot.joint_limits: joint 'lwr_joint_2' ",
        ),
    ],
    ids=["section", "point", "goal", "target", "report", "radius", "home", "targets", "jerk"],
)
def test_a_bad_field_is_named(tmp_path: Path, change, expected: str) -> None:
    path = broken(tmp_path, "lwr", change)
    with pytest.raises(ConfigError) as err:
        RobotModel(load_robot(str(path)))
    assert str(err.value).startswith(str(path)), err.value
    assert re.search(expected, str(err.value)), err.value


def test_a_urdf_the_model_cannot_take_names_the_joints(tmp_path: Path) -> None:
    """A continuous joint (no limits) and a joint with velocity 0: each named."""
    path = planar2_copy(tmp_path)
    urdf = tmp_path / "planar2.urdf"
    text = urdf.read_text()
    urdf.write_text(text.replace('<joint name="j2" type="revolute">', '<joint name="j2" type="continuous">'))
    assert re.search(
        r"robot.joints: only revolute/prismatic joints .*\['j2 \(JointModelRUBZ\)'\]", model_error(path)
    )
    urdf.write_text(text.replace('velocity="3.0"', 'velocity="0"'))
    assert re.search(
        r"robot.joints: every controlled joint needs a velocity limit > 0 .*\['j2 \(0\)'\]", model_error(path)
    )
    urdf.write_text("<robot name='broken'><link name='a'/><joint")
    assert re.search(r"robot.urdf: Pinocchio cannot read .*planar2.urdf", model_error(path))


def test_a_robot_argument_that_leads_nowhere_says_where_it_looked(tmp_path: Path) -> None:
    with pytest.raises(UnknownRobot, match=r"unknown robot 'pnada': available robots are .*lwr.*searched"):
        find_robot("pnada")
    with pytest.raises(
        ConfigError, match=re.escape(f"robot file 'x/p.yaml' ({Path.cwd() / 'x' / 'p.yaml'})")
    ):
        find_robot("x/p.yaml")
    with pytest.raises(ConfigError, match=r"'http://x/r.yaml' has an unknown scheme"):
        find_robot("http://x/r.yaml")
    with pytest.raises(
        ConfigError, match=r"'package://reldist_ros/robots/pnada.yaml' resolves to .*pnada.yaml"
    ):
        find_robot("package://reldist_ros/robots/pnada.yaml")
    (tmp_path / "bad.yaml").write_text("robot: [1, 2\n")
    with pytest.raises(ConfigError, match="is not a robot file"):
        find_robot(str(tmp_path / "bad.yaml"))
