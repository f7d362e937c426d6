"""The generic scenarios (reldist_ros/scenarios/generic.py) on every installed robot.

For every robot of available_robots() (a new robot file is picked up as it lands), its
``X_reach``, ``X_push`` and ``X_unexpected``, one seed each: they are pure functions of
(robot, seed, t) and their obstacles move slower than a hand; every obstacle threatens, shown
two ways: at its closest it is inside the arm at home by PyBullet's own collision geometry
(the sim's World, independent of the sphere model the generator used), and the shipped
Session told ``avoidance="none"`` lets it into the sphere model in the ideal loop (q <- the
command every 2 ms, test/scenario_loop.py); the shipped Session (default ``qp``) keeps the
sphere model clear of it and the tip within the paper scenarios' figures. A robot/scenario
pair that does not fit is refused by load_scenario, the installed ``demo`` and the installed
``scenario`` node (exit 2, naming the robot, the scenario and the robot's scenarios).
"""

from __future__ import annotations

import subprocess
from functools import cache

import numpy as np
import pytest
from scenario_loop import drive

from reldist_ros.bench.processes import exe_path, ros_command
from reldist_ros.core.config import available_robots, load_robot, quaternion_matrix
from reldist_ros.core.exceptions import ConfigError
from reldist_ros.core.session import Session
from reldist_ros.scenarios import KINDS, Scenario, load_scenario, robot_of, scenarios_for
from reldist_ros.scenarios.generic import Geometry

ROBOTS = available_robots()
SEED = 0  # one seed per robot keeps the suite short
PERSON = ("push", "unexpected")  # the kinds with obstacles
MAX_OBSTACLE_SPEED = 1.0  # [m/s] (test_scenarios.py's)
# The paper scenarios' figures (docs/RESULTS.md, test/system/test_system.py's bounds): the tip
# within 1 mm of its target once the obstacles have gone (the paper: 1.1 +- 0.44 mm on the LWR),
# a mean under 2 mm while the target moves (lwr_s2_moving's bound), 5 mm with the obstacles
# (the paper's arms are redundant; a 6-DOF arm must leave its target to give way).
TIP_AFTER_M = 1e-3
TIP_MOVING_MEAN_M = 2e-3
TIP_PUSHED_MEAN_M = 5e-3
SETTLE_S = 1.0  # [s] the tip error is measured from here on (the approach from home skipped)
DT = 0.002  # [s] scenario_loop's period


@cache
def scenario(robot: str, kind: str, seed: int = SEED) -> Scenario:
    return load_scenario(f"{robot}_{kind}", seed)


@cache
def run(robot: str, kind: str, avoidance: str) -> dict[str, np.ndarray]:
    """The whole scenario; with avoidance ``none`` (the counterfactual) up to the first contact."""
    sc = scenario(robot, kind)
    s = Session(load_robot(robot), {"avoidance": avoidance, "recovery": "off"})
    try:  # obstacles at 50 Hz, as the node sends them
        return drive(s, sc, sc.duration, obstacle_every=10, stop_on_contact=avoidance == "none")
    finally:
        s.close()


@pytest.mark.parametrize("robot", ROBOTS)
def test_every_robot_has_the_generic_scenarios(robot: str) -> None:
    names = scenarios_for(robot)
    for kind in KINDS:
        assert f"{robot}_{kind}" in names and robot_of(f"{robot}_{kind}") == robot
        sc = scenario(robot, kind)
        assert sc.name == f"{robot}_{kind}" and sc.robot == robot and sc.duration > 5.0


@pytest.mark.parametrize("robot", ROBOTS)
@pytest.mark.parametrize("kind", KINDS)
def test_a_generic_scenario_is_a_pure_function_of_the_seed(robot: str, kind: str) -> None:
    sc, again, other = scenario(robot, kind), load_scenario(f"{robot}_{kind}", SEED), scenario(robot, kind, 1)
    times = np.arange(0.0, sc.duration, 0.25)
    assert all(sc.scene(t) == again.scene(t) for t in times)
    assert any(sc.scene(t) != other.scene(t) for t in times)  # another seed, another stream


@pytest.mark.parametrize("robot", ROBOTS)
@pytest.mark.parametrize("kind", KINDS)
def test_generic_obstacles_move_slower_than_a_hand(robot: str, kind: str) -> None:
    sc, dt = scenario(robot, kind), 0.01
    fastest = 0.0
    for t in np.arange(0.0, sc.duration - dt, dt):
        a, b = sc.scene(float(t)).obstacles, sc.scene(float(t + dt)).obstacles
        for key in set(a) & set(b):
            fastest = max(fastest, float(np.linalg.norm(np.subtract(b[key][0], a[key][0]))) / dt)
    assert fastest <= MAX_OBSTACLE_SPEED, f"{sc.name}: an obstacle moves at {fastest:.2f} m/s"


@pytest.mark.parametrize("robot", ROBOTS)
def test_the_reach_points_are_near_the_home_tip_and_reached(robot: str) -> None:
    """X_reach: every point 3-10 cm from the target's pose; starts and ends there."""
    sc, spec = scenario(robot, "reach"), load_robot(robot)
    name, p0 = spec.targets[0].name, np.array(spec.targets[0].position)
    path = np.array([sc.scene(float(t)).targets[name][0] for t in np.arange(0.0, sc.duration, 0.05)])
    offsets = np.linalg.norm(path - p0, axis=1)
    assert offsets[0] == 0.0 and offsets[-1] == 0.0 and 0.03 <= offsets.max() <= 0.1
    assert not any(sc.scene(float(t)).obstacles for t in np.arange(0.0, sc.duration, 0.5))


SLOW_WORLDS = {"baxter"}  # its URDF's meshes take ~5 s to load into PyBullet


@pytest.mark.parametrize(
    "robot", [pytest.param(r, marks=pytest.mark.slow) if r in SLOW_WORLDS else r for r in ROBOTS]
)
def test_at_its_closest_the_person_is_inside_the_arm_at_home(robot: str) -> None:
    """PyBullet's collision geometry (not the sphere model the generator used) is hit."""
    from reldist_ros.sim.world import World

    spec = load_robot(robot)
    geo = Geometry.of(spec)
    with World.from_spec(spec) as world:
        world.reset(geo.model.home)
        for kind in PERSON:
            sc = scenario(robot, kind)
            deepest = np.inf
            for t in np.arange(0.0, sc.duration, 0.25):  # the person stays at its closest 2 s or more
                world.clear_obstacles()
                for key, (c, r) in sc.scene(float(t)).obstacles.items():
                    world.upsert_obstacle(key, c, r)
                deepest = min(deepest, world.clearance(max_distance=2.0))
            print(f"{sc.name}: {sc.description}; PyBullet clearance at home {deepest * 1e3:+.1f} mm")
            assert deepest < 0.0, sc.name


@pytest.mark.slow
@pytest.mark.parametrize("robot", ROBOTS)
@pytest.mark.parametrize("kind", PERSON)
def test_without_avoidance_the_person_hits_the_arm(robot: str, kind: str) -> None:
    """The counterfactual: the arm only tracks its target, and the sphere model is entered."""
    off = run(robot, kind, "none")
    clearance = float(np.nanmin(off["clearance"]))
    print(f"{robot}_{kind}: avoidance none, sphere-model clearance {clearance * 1e3:+.1f} mm")
    assert clearance < 0.0


def goal_point_errors(robot: str, r: dict[str, np.ndarray]) -> np.ndarray:
    """Distance [m] of the first goal bound to X_reach's moving target to its vertex, every 20 ms."""
    spec, sc = load_robot(robot), scenario(robot, "reach")
    target = spec.targets[0]
    goal = next(g for g in spec.goals if g.target == target.name)
    geo = Geometry.of(spec)
    i = geo.model.point_index(goal.point)
    errors = []
    for k in range(round(SETTLE_S / DT), len(r["q"]), 10):
        p, quat = sc.scene(k * DT).targets[target.name]
        vertex = np.array(p) + quaternion_matrix(quat) @ np.array(goal.offset)
        errors.append(float(np.linalg.norm(geo.model.compute(r["q"][k]).positions[i] - vertex)))
    return np.array(errors)


@pytest.mark.slow
@pytest.mark.parametrize("robot", ROBOTS)
@pytest.mark.parametrize("kind", KINDS)
def test_the_shipped_session_keeps_clear_and_on_target(robot: str, kind: str) -> None:
    r = run(robot, kind, "qp")
    settle = round(SETTLE_S / DT)
    tip = r["tip"][settle:]
    present = np.flatnonzero(r["present"])
    gone = present[-1] + 1 if present.size else settle
    after = r["tip"][gone + round(1.0 / DT) :]  # 1 s after the obstacles left
    clearance = float(np.nanmin(r["clearance"])) if present.size else np.inf
    print(
        f"{robot}_{kind}: clearance {clearance * 1e3:.1f} mm, tip mean {tip.mean() * 1e3:.3f} mm, "
        f"max {tip.max() * 1e3:.3f} mm, after {after.max() * 1e3:.3f} mm"
    )
    assert clearance > 0.0
    assert after.max() <= TIP_AFTER_M
    geo = Geometry.of(load_robot(robot))
    if kind == "reach":
        assert tip.mean() <= TIP_MOVING_MEAN_M
        moved = goal_point_errors(robot, r)  # the moved target's own goal (Baxter's cup, not its bottle)
        print(f"{robot}_reach: the moved target's goal point {moved.mean() * 1e3:.3f} mm mean")
        assert moved.mean() <= TIP_MOVING_MEAN_M and moved[-1] <= TIP_AFTER_M
    elif int(geo.moved_by[geo.tip].sum()) > 6:  # a redundant arm gives way without leaving the task;
        assert tip.mean() <= TIP_PUSHED_MEAN_M  # a 6-DOF one must move its tip while pushed


@pytest.mark.parametrize("robot", ROBOTS)
def test_a_paper_scenario_of_another_robot_is_refused(robot: str) -> None:
    other = "baxter_s1_bottle_side" if robot == "lwr" else "lwr_s4_unexpected"
    with pytest.raises(ConfigError) as err:
        load_scenario(other, 0, load_robot(robot))
    for part in (robot, other, f"{robot}_unexpected"):
        assert part in str(err.value)
    stranger = "lwr" if robot != "lwr" else "iiwa"
    with pytest.raises(ConfigError, match=f"{stranger}_push"):
        load_scenario(f"{stranger}_push", 0, load_robot(robot))


def test_the_demo_refuses_a_pair_that_does_not_fit() -> None:
    """The installed demo, as ros2 run starts it: exit 2 and the message, nothing started."""
    demo = subprocess.run(
        [str(exe_path("demo")), "--robot", "iiwa", "--scenario", "lwr_s4_unexpected"],
        capture_output=True,
        text=True,
        timeout=120,
        check=False,
    )
    assert demo.returncode == 2, demo.stdout + demo.stderr
    message = demo.stderr
    for part in ("'iiwa'", "'lwr_s4_unexpected'", "iiwa_reach", "iiwa_push", "iiwa_unexpected"):
        assert part in message, message
    assert "demo: recording" not in demo.stdout


@pytest.mark.parametrize("bag", ["lwr_s2_camera", "no_such_bag"])
def test_the_demo_refuses_a_bag_that_cannot_drive_the_controller(bag: str) -> None:
    """The shipped camera stream (perception_bench's: no target, no obstacles) and a bag that
    is not there: exit 2 with the reason at once, nothing started (it waited 60 s for the
    recorder, then raised)."""
    demo = subprocess.run(
        [str(exe_path("demo")), "--replay", bag], capture_output=True, text=True, timeout=120, check=False
    )
    assert demo.returncode == 2, demo.stdout + demo.stderr
    assert f"--replay {bag}: " in demo.stderr and "Traceback" not in demo.stderr, demo.stderr
    assert ("perception_bench" if bag == "lwr_s2_camera" else "no bag at") in demo.stderr
    assert "demo: recording" not in demo.stdout


def test_the_demo_shows_the_nodes_warnings_once_a_kind() -> None:
    """What the nodes warned of in a run (their output is otherwise shown only on a failure):
    a throttled warning that differs only in its values is one line with its count."""
    from reldist_ros.tools.demo import MAX_WARNINGS, node_warnings

    sim = (
        "[INFO] [1798177553.1] [reldist_sim]: robot lwr: 7 joints\n"
        "[WARN] [1798177553.830000000] [reldist_sim]: joint_commands: lwr_joint_3 acceleration 16.2 "
        "exceeds 15 (strict_limits): refused\n"
        "[WARN] [1798177554.9] [reldist_sim]: joint_commands: lwr_joint_3 acceleration 17.9 "
        "exceeds 15 (strict_limits): refused\n"
    )
    controller = "[ERROR] [1798177555.0] [reldist_controller]: obstacles: marker ('hand', 0): bad; dropped\n"
    lines = node_warnings({"sim": sim, "controller": controller, "record": "recording /clock [x]\n"})
    assert lines == [
        "[WARN] [reldist_sim]: joint_commands: lwr_joint_3 acceleration 16.2 exceeds 15 (strict_limits): "
        "refused (2 times)",
        "[ERROR] [reldist_controller]: obstacles: marker ('hand', 0): bad; dropped",
    ]
    many = "".join(f"[WARN] [1.0] [n]: warning kind {chr(97 + k)}\n" for k in range(MAX_WARNINGS + 3))
    shown = node_warnings({"n": many})
    assert len(shown) == MAX_WARNINGS + 1 and shown[-1] == "... and 3 more kinds of warning"


def test_the_demo_lists_every_robot_s_scenarios() -> None:
    shown = subprocess.run([str(exe_path("demo")), "--help"], capture_output=True, text=True, timeout=120)
    assert shown.returncode == 0
    for robot in ROBOTS:
        for name in scenarios_for(robot):
            assert name in shown.stdout, name


def test_the_scenario_node_refuses_a_pair_that_does_not_fit() -> None:
    node = subprocess.run(
        ros_command("scenario", params={"scenario": "lwr_s5_push", "robot": "iiwa"}),
        capture_output=True,
        text=True,
        timeout=120,
        check=False,
    )
    assert node.returncode == 2, node.stdout + node.stderr
    assert "'lwr_s5_push'" in node.stderr and "iiwa_unexpected" in node.stderr, node.stderr


def test_the_scenario_node_takes_a_generic_scenario() -> None:
    """In-process: the robot from the name, or the ``robot`` parameter (as the launch file sets it)."""
    import rclpy
    from rclpy.parameter import Parameter

    from reldist_ros.nodes.scenario_node import ScenarioNode

    context = rclpy.Context()
    rclpy.init(context=context)
    try:
        for robot in ("", "iiwa"):
            overrides = [Parameter("scenario", value="iiwa_unexpected"), Parameter("robot", value=robot)]
            node = ScenarioNode(context=context, parameter_overrides=overrides)
            try:
                assert node.scenario.name == "iiwa_unexpected" and node.spec.name == "iiwa"
            finally:
                node.destroy_node()
    finally:
        rclpy.try_shutdown(context=context)
