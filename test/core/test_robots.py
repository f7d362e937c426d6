"""Every shipped robot file passes check_robot's checks (reldist_ros.robot_setup.check).

The controller sees a robot as collision spheres (points with radius > 0). PyBullet, which
plays the hardware, sees the URDF collision geometry (primitives and convex hulls). The
library checks the one against the other, independently of the controller, for any robot
file; here for every shipped one (``available_robots()``), at the tolerances these tests
always had:

* kinematics: every virtual point computed by Pinocchio (RobotModel) is where PyBullet puts
  the same frame + offset, at home and random configurations (< 1e-6 m);
* limits: Pinocchio's and PyBullet's readings of the URDF agree (1e-9), the file's declared
  limits are applied, home is inside;
* home: every goal vertex of the file's targets is within 1 mm of its point at home;
* Jacobians: every point's, every edge kind's and the damper rows, by central differences
  (1e-6);
* enclosure: for 2000 probe spheres placed at random around the robot, the controller's
  surface distance ``min_j |p_j - c| - r_j - r_probe`` is never more than 0.5 mm above
  PyBullet's ``getClosestPoints`` distance (or above 0 when PyBullet reports a penetration),
  i.e. the spheres enclose the real geometry, so a positive controller clearance means a real
  clearance > -0.5 mm;
* reach: the shipped Session, targets 3 cm off the home tip pose: within 1 mm.

That each check can fail is shown in test/core/test_check_robot.py.
"""

from __future__ import annotations

import numpy as np
import pytest

from reldist_ros.analysis.quiet import quiet_stdout
from reldist_ros.core.config import available_robots, load_robot
from reldist_ros.core.robot import RobotModel
from reldist_ros.robot_setup.check import (
    CheckOptions,
    check_enclosure,
    check_home,
    check_jacobians,
    check_kinematics,
    check_limits,
    check_reach,
    covered_links,
)
from reldist_ros.sim.world import World

ROBOTS = ["lwr", "baxter", "iiwa", "panda", "ur5"]  # at least these are shipped
OPTIONS = CheckOptions()  # check_robot's defaults: 2000 probes, 0.5 mm, 1e-6 m, 1e-6, 1 mm
# The geometry the spheres enclose (covered_links' "auto"): every link of the LWR and the
# iiwa; only the links a controlled joint moves on Baxter (its fixed torso, head and pedestal
# are not modelled: the controller cannot move them; see robots/baxter.yaml). make_robot fits
# every link that has collision geometry, the fixed base included (Panda, UR5: "all").
COVERED = {"lwr": "all", "iiwa": "all", "baxter": "moving", "panda": "all", "ur5": "all"}


@pytest.fixture(scope="module", params=available_robots())
def robot(request: pytest.FixtureRequest):
    spec = load_robot(request.param)
    model = RobotModel(spec)
    with quiet_stdout():
        world = World.from_spec(spec)
    try:
        yield spec, model, world
    finally:
        world.close()


def test_shipped_robots_are_available() -> None:
    assert set(ROBOTS) <= set(available_robots())


@pytest.mark.slow
def test_robot_file_is_consistent(robot) -> None:
    spec, model, _ = robot
    names = [p.name for p in spec.points]
    assert len(names) == len(set(names)), "point names must be unique"
    assert np.all(model.home >= model.q_lower) and np.all(model.home <= model.q_upper)
    assert len(spec.home) == len(spec.joints) == model.nv
    assert np.any(model.radii > 0), "a robot needs collision spheres"
    targets = {t.name for t in spec.targets}
    for goal in spec.goals:
        assert goal.point in names
        assert (goal.target in targets) if goal.target else (goal.attach in names)
    goal_names = {g.name for g in spec.goals}
    assert spec.report.tip_goal in goal_names
    assert spec.report.axis_goal is None or spec.report.axis_goal in goal_names


def test_the_covered_links_are_those_the_spheres_were_made_for(robot) -> None:
    """auto covers every link with geometry of the LWR and the iiwa, and Baxter's moving ones."""
    spec, _, world = robot
    if spec.name not in COVERED:
        pytest.skip(f"{spec.name}: covered by check_robot's rule (auto), nothing older to compare")
    empty = _links_without_geometry(world)
    auto = set(covered_links(spec, world, "auto")) - empty
    if COVERED[spec.name] == "moving":
        assert auto == set(world.moving_links) - empty
    else:
        assert auto == set(covered_links(spec, world, "all")) - empty


def _links_without_geometry(world: World) -> set[str]:
    import pybullet as pb

    names = (world.base_link, *world.link_names)
    return {
        n
        for n in names
        if not pb.getCollisionShapeData(world.robot, world.link_index(n), physicsClientId=world.client)
    }


def test_home_meets_the_goals(robot) -> None:
    """Home is a rest pose of the task: every goal vertex is within 1 mm of its point."""
    spec, model, _ = robot
    result = check_home(spec, model, OPTIONS)
    assert result.passed, f"{result.summary}\n" + "\n".join(result.details)


def test_joint_limits_agree_with_pybullet(robot) -> None:
    spec, model, world = robot
    result = check_limits(spec, model, world, OPTIONS)
    assert result.passed, "\n".join(result.details) or result.summary
    np.testing.assert_allclose(world.v_max, model.v_max, atol=1e-9)  # no file lowers them


def test_points_agree_with_pybullet_kinematics(robot) -> None:
    """Pinocchio and PyBullet load the same kinematics: every point, home and 10 random configurations."""
    spec, model, world = robot
    result = check_kinematics(spec, model, world, OPTIONS)
    assert result.passed, result.summary
    assert result.figures["max_error_m"] < 1e-6


def test_jacobians_agree_with_finite_differences(robot) -> None:
    _, model, _ = robot
    result = check_jacobians(model, OPTIONS)
    assert result.passed, result.summary
    assert {"points", "link edges", "goal edges", "obstacle edges"} <= {
        k.removesuffix("_fd_error").replace("_", " ") for k in result.figures
    }


@pytest.mark.parametrize(
    "options",
    [
        pytest.param(CheckOptions(probes=520, probe_configs=13), id="520-probes"),  # the quick run's
        pytest.param(OPTIONS, id="2000-probes", marks=pytest.mark.slow),  # check_robot's
    ],
)
def test_spheres_enclose_the_collision_geometry(robot, options: CheckOptions, record_property) -> None:
    """Controller distance <= PyBullet distance + 0.5 mm for random probes and configurations."""
    spec, model, world = robot
    result = check_enclosure(spec, model, world, options)
    record_property("max_excess_m", result.figures.get("worst_excess_m"))
    record_property("median_gap_m", result.figures.get("gap_median_m"))
    print(f"\n{spec.name}: {result.summary}\n" + "\n".join(result.details))
    assert result.figures["probes"] == options.probes
    assert result.passed, f"{spec.name}: the spheres do not enclose the geometry: {result.summary}"
    assert result.figures["worst_excess_m"] <= options.cover_tol


def test_a_short_reach_settles_within_a_millimetre(robot) -> None:
    spec, model, _ = robot
    result = check_reach(spec, model, OPTIONS)
    assert result.passed, result.summary
    assert result.figures["refused"] == result.figures["accel_violations"] == 0
