"""Every shipped robot file: it loads, it is consistent, and its sphere model is conservative.

The controller sees a robot as collision spheres (points with radius > 0). PyBullet, which
plays the hardware, sees the URDF collision geometry (primitives and convex hulls). These
tests check the one against the other, independently of the controller:

* kinematics: every virtual point computed by Pinocchio (RobotModel) is where PyBullet puts
  the same frame + offset, at random configurations (< 1e-6 m); the joint limits agree;
* conservativeness: for probe spheres placed at random around the robot, the controller's
  surface distance ``min_j |p_j - c| - r_j - r_probe`` is never more than COVER_TOL above
  PyBullet's ``getClosestPoints`` distance (or above 0 when PyBullet reports a penetration),
  i.e. the spheres enclose the real geometry, so a positive controller clearance means a
  real clearance > -COVER_TOL.
"""

from __future__ import annotations

import numpy as np
import pybullet as pb
import pytest

from reldist_ros.core.config import available_robots, load_robot
from reldist_ros.core.robot import RobotModel
from reldist_ros.sim.world import World

ROBOTS = ["lwr", "baxter", "iiwa", "panda", "ur5"]
N_CONFIGS = 12  # random configurations per robot (plus home)
N_PROBES = 40  # probe spheres per configuration
PROBE_RADII = (0.02, 0.10)  # [m]
PROBE_REACH = 0.5  # [m] probes lie within this of a random link origin
COVER_TOL = 0.0005  # [m] allowed excess of the controller distance over PyBullet's
KINEMATICS_TOL = 1e-6  # [m]
# The geometry each robot's spheres must enclose: every link, or only the links that a
# controlled joint moves (Baxter's fixed torso, head and pedestal are not modelled: the
# controller cannot move them; see config/baxter.yaml). make_robot fits every link that has
# collision geometry, the fixed base included (Panda, UR5: "all").
COVERED = {"lwr": "all", "iiwa": "all", "baxter": "moving", "panda": "all", "ur5": "all"}


@pytest.fixture(scope="module", params=ROBOTS)
def robot(request: pytest.FixtureRequest):
    spec = load_robot(request.param)
    model = RobotModel(spec)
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


def test_home_meets_the_goals(robot) -> None:
    """Home is a rest pose of the task: every goal vertex is within 1 mm of its point."""
    spec, model, _ = robot
    state = model.compute(model.home)
    for goal in spec.goals:
        p = state.positions[spec.point_index(goal.point)]
        if goal.attach is not None:
            g = state.positions[spec.point_index(goal.attach)]
        else:
            t = spec.target(goal.target)
            x, y, z, w = t.orientation
            rot = np.array(pb.getMatrixFromQuaternion((x, y, z, w))).reshape(3, 3)
            g = np.asarray(t.position) + rot @ np.asarray(goal.offset)
        assert np.linalg.norm(p - g) < 1e-3 + goal.desired, f"{spec.name} goal {goal.name}"


def test_joint_limits_agree_with_pybullet(robot) -> None:
    _, model, world = robot
    assert world.joint_names == model.joint_names
    np.testing.assert_allclose(world.q_lower, model.q_lower, atol=1e-9)
    np.testing.assert_allclose(world.q_upper, model.q_upper, atol=1e-9)
    np.testing.assert_allclose(world.v_max, model.v_max, atol=1e-9)


def test_points_agree_with_pybullet_kinematics(robot) -> None:
    """Pinocchio and PyBullet load the same kinematics: every point, 10 random configurations."""
    spec, model, world = robot
    rng = np.random.default_rng(7)
    worst = 0.0
    for _ in range(10):
        q = model.random_configuration(rng)
        world.reset(q)
        state = model.compute(q)
        for point, p_pin in zip(spec.points, state.positions, strict=True):
            pos, quat = world.link_pose(point.frame)
            rot = np.array(pb.getMatrixFromQuaternion(quat)).reshape(3, 3)
            p_bullet = pos + rot @ np.asarray(point.offset)
            worst = max(worst, float(np.linalg.norm(p_pin - p_bullet)))
    assert worst < KINEMATICS_TOL, f"{spec.name}: points differ by up to {worst:.2e} m"


def test_spheres_enclose_the_collision_geometry(robot, record_property) -> None:
    """Controller distance <= PyBullet distance + COVER_TOL for random probes and configurations."""
    spec, model, world = robot
    links = None if COVERED[spec.name] == "all" else world.moving_links
    rng = np.random.default_rng(11)
    collision = model.radii > 0
    radii = model.radii[collision]
    anchors = list(links if links is not None else (world.base_link, *world.link_names))
    gaps, excess = [], []
    configs = [model.home] + [model.random_configuration(rng) for _ in range(N_CONFIGS)]
    world.clear_obstacles()
    try:
        for q in configs:
            world.reset(q)
            centres = model.compute(q).positions[collision]  # (Mc, 3)
            for k in range(N_PROBES):
                anchor = world.link_pose(anchors[rng.integers(len(anchors))])[0]
                direction = rng.normal(size=3)
                c = anchor + direction / np.linalg.norm(direction) * rng.uniform(0.0, PROBE_REACH)
                r = rng.uniform(*PROBE_RADII)
                world.upsert_obstacle(("probe", k), c, r)
                d_bullet = world.clearance(max_distance=2.0, links=links)
                world.remove_obstacle(("probe", k))
                d_ctrl = float(np.min(np.linalg.norm(centres - c, axis=1) - radii)) - r
                # Inside the geometry the two penetration depths are not comparable (the
                # spheres' one is not the signed distance of their union); what must hold
                # is that the controller then sees a contact too.
                excess.append(d_ctrl - max(d_bullet, 0.0))
                if 0.0 <= d_bullet < 0.3:  # the gap that matters: near the robot, outside it
                    gaps.append(d_bullet - d_ctrl)
    finally:
        world.clear_obstacles()
    excess_max = float(np.max(excess))
    mean_gap = float(np.mean(gaps))
    record_property("max_excess_m", excess_max)
    record_property("mean_gap_m", mean_gap)
    print(
        f"\n{spec.name}: {len(excess)} probes, controller - PyBullet distance: "
        f"max {excess_max * 1e3:+.2f} mm; "
        f"conservativeness gap within 0.3 m: mean {mean_gap * 1e3:.1f} mm, "
        f"median {np.median(gaps) * 1e3:.1f} mm, max {np.max(gaps) * 1e3:.1f} mm ({len(gaps)} probes)"
    )
    assert excess_max <= COVER_TOL, (
        f"{spec.name}: the spheres do not enclose the geometry: controller distance exceeds "
        f"PyBullet's by {excess_max * 1e3:.2f} mm"
    )
