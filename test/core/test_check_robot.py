"""Each of check_robot's checks fails on a robot file broken for it (a check that cannot fail
tests nothing); the home tip pose it prints can be pasted into the robot file.

test/core/test_robots.py runs the same checks on every shipped robot, where they pass.
"""

from __future__ import annotations

import copy
from dataclasses import replace
from pathlib import Path
from typing import Any

import numpy as np
import numpy.typing as npt
import pytest
import yaml

from reldist_ros.analysis.quiet import quiet_stdout
from reldist_ros.core.config import RobotSpec, load_robot, share_dir
from reldist_ros.core.robot import PointState, RobotModel
from reldist_ros.robot_setup.check import (
    CheckOptions,
    check_enclosure,
    check_home,
    check_jacobians,
    check_kinematics,
    check_limits,
    check_reach,
    check_robot,
    home_target_poses,
)
from reldist_ros.sim.world import World

QUICK = CheckOptions(probes=600, probe_configs=12)


def robot_data(name: str) -> dict[str, Any]:
    with (share_dir() / "robots" / f"{name}.yaml").open() as f:
        return yaml.safe_load(f)


def write(path: Path, data: dict[str, Any]) -> Path:
    path.write_text(yaml.safe_dump(data, sort_keys=False))
    return path


def broken(tmp_path: Path, name: str, change) -> RobotSpec:
    data = copy.deepcopy(robot_data(name))
    change(data["robot"])
    return load_robot(str(write(tmp_path / f"{name}_broken.yaml", data)))


@pytest.fixture(scope="module")
def lwr() -> RobotSpec:
    return load_robot("lwr")


def world_of(spec: RobotSpec) -> World:
    with quiet_stdout():
        return World.from_spec(spec)


def test_kinematics_fails_when_pybullet_loads_other_kinematics(tmp_path: Path, lwr: RobotSpec) -> None:
    """The URDF PyBullet loads has its elbow 1 cm off the one Pinocchio loads."""
    text = lwr.urdf.read_text()
    joint = text.index('<joint name="lwr_joint_4"')
    origin = text.index("<origin", joint)
    end = text.index("/>", origin)
    xyz = text.index('xyz="', origin, end) + len('xyz="')
    x = text[xyz : text.index(" ", xyz)]
    shifted = tmp_path / "lwr_shifted.urdf"
    shifted.write_text(text[:xyz] + f"{float(x) + 0.01:g}" + text[xyz + len(x) :])
    model = RobotModel(lwr)
    world = world_of(replace(lwr, urdf=shifted))
    try:
        result = check_kinematics(lwr, model, world, QUICK)
        same = world_of(lwr)
        try:
            assert check_kinematics(lwr, model, same, QUICK).passed
        finally:
            same.close()
    finally:
        world.close()
    assert not result.passed, result.summary
    assert 0.005 < result.figures["max_error_m"] < 0.05


def test_limits_fail_on_declared_limits_the_controller_would_not_apply(tmp_path: Path) -> None:
    def change(r: dict[str, Any]) -> None:
        r["joint_limits"]["lwr_joint_1"].update(has_velocity_limits=True, max_velocity=100.0)
        r["joint_limits"]["lwr_joint_2"].update(has_position_limits=True, min_position=-1.0, max_position=1.0)

    spec = broken(tmp_path, "lwr", change)
    model = RobotModel(spec)
    world = world_of(spec)
    try:
        result = check_limits(spec, model, world, QUICK)
    finally:
        world.close()
    assert not result.passed
    assert len(result.details) == 3, result.details
    assert "robot.joint_limits.lwr_joint_1.max_velocity: 100 rad/s is above the URDF's" in result.details[0]
    assert "robot.joint_limits.lwr_joint_2.min_position: -1 is not the URDF's" in result.details[1]
    assert "lwr_joint_2.max_position: 1 is not the URDF's" in result.details[2]


def test_home_fails_off_the_home_tip_pose_and_its_printed_pose_fixes_it(tmp_path: Path) -> None:
    data = robot_data("iiwa")
    data["robot"]["targets"][0]["position"][2] += 0.05
    data["robot"]["targets"][0]["orientation"] = [0.0, 0.0, 0.0, 1.0]  # and the pen pointing up
    path = write(tmp_path / "iiwa_off.yaml", data)
    spec = load_robot(str(path))
    model = RobotModel(spec)
    result = check_home(spec, model, QUICK)
    assert not result.passed
    assert "tip 49.99" in result.summary and "pen_axis" in result.summary
    pasted = yaml.safe_load(result.details[1].strip())  # "- {name: target, ...}": one list entry
    data["robot"]["targets"] = pasted
    fixed = load_robot(str(write(tmp_path / "iiwa_fixed.yaml", data)))
    assert check_home(fixed, RobotModel(fixed), QUICK).passed
    (pose,) = home_target_poses(fixed, RobotModel(fixed))
    assert pose.error < 1e-9 and pose.file_error < 1e-6
    np.testing.assert_allclose(pose.position, [0.55, 0.0, 0.35], atol=2e-5)  # iiwa.yaml's own


def test_the_home_tip_pose_of_the_shipped_robots_is_their_target() -> None:
    """The pose printed for the LWR and the iiwa is their file's (the pen down), to 0.02 mm."""
    for name in ("lwr", "iiwa"):
        spec = load_robot(name)
        (pose,) = home_target_poses(spec, RobotModel(spec))
        np.testing.assert_allclose(pose.position, spec.targets[0].position, atol=2e-5)
        np.testing.assert_allclose(pose.orientation, spec.targets[0].orientation, atol=1e-5)
        assert pose.error < 1e-9


class OffJacobian(RobotModel):
    """A model whose Jacobians are 0.1 % off on one joint: what a wrong Jacobian looks like."""

    def compute(self, q: npt.ArrayLike) -> PointState:
        state = super().compute(q)
        jacobians = state.jacobians.copy()
        jacobians[:, :, 2] *= 1.001
        return PointState(q=state.q, positions=state.positions, jacobians=jacobians)


def test_jacobians_fail_when_a_jacobian_is_off(lwr: RobotSpec) -> None:
    """No robot file can make a correct Jacobian wrong: the check is shown failing on a model
    whose Jacobian is wrong (a Jacobian and its kinematics disagreeing, the bug it catches)."""
    assert check_jacobians(RobotModel(lwr), QUICK).passed
    result = check_jacobians(OffJacobian(lwr), QUICK)
    assert not result.passed
    assert result.figures["points_fd_error"] > 1e-4, result.summary


def test_enclosure_fails_when_a_sphere_is_shrunk(tmp_path: Path) -> None:
    data = robot_data("lwr")
    shrunk = next(p for p in data["robot"]["points"] if p["name"] == "link3_1")
    shrunk["radius"] = 0.04  # 7 cm on a 6 cm cylinder: now 2 cm inside it
    spec = load_robot(str(write(tmp_path / "lwr_thin.yaml", data)))
    model = RobotModel(spec)
    world = world_of(spec)
    try:
        result = check_enclosure(spec, model, world, QUICK)
    finally:
        world.close()
    assert not result.passed
    assert result.figures["violations"] > 0 and result.figures["worst_excess_m"] > QUICK.cover_tol
    worst_row = result.details[1]  # the table's first row: the worst link
    assert worst_row.split()[0] == "lwr_link_3", result.details


def test_enclosure_fails_when_there_is_no_geometry_to_enclose() -> None:
    """test/data's planar arm has no collision geometry: nothing checked is a failure, not a pass."""
    spec = load_robot(str(Path(__file__).resolve().parents[1] / "data" / "planar2.yaml"))
    world = world_of(spec)
    try:
        result = check_enclosure(spec, RobotModel(spec), world, CheckOptions(probes=50, probe_configs=2))
    finally:
        world.close()
    assert not result.passed and "no collision geometry" in result.summary


def test_reach_fails_on_an_arm_too_slow_to_settle(tmp_path: Path) -> None:
    """Velocity limits of 1 mrad/s (declared, so the limits check accepts them): 3 cm is not reached."""

    def change(r: dict[str, Any]) -> None:
        for entry in r["joint_limits"].values():
            entry.update(has_velocity_limits=True, max_velocity=0.001)

    spec = broken(tmp_path, "lwr", change)
    model = RobotModel(spec)
    result = check_reach(spec, model, replace(QUICK, reach_time=1.0))
    assert not result.passed
    assert "tip error" in result.summary and "> 1 mm" in result.summary
    assert result.figures["tip_error_m"] > 0.02


def test_a_file_that_does_not_load_is_a_failed_load_naming_the_joint(tmp_path: Path) -> None:
    data = robot_data("lwr")
    data["robot"]["home"][5] = 3.0
    result = check_robot(str(write(tmp_path / "lwr_bad_home.yaml", data)))
    assert not result.passed
    assert [r.name for r in result.results] == ["load"]
    assert "home[5] lwr_joint_6 = 3 rad is outside its limits" in result.results[0].summary
