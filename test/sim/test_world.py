"""The PyBullet World: clearance, obstacles that never push, servo tracking, locked joints."""

from __future__ import annotations

import math

import numpy as np
import pybullet as pb
import pytest

from reldist_ros.core.config import load_robot
from reldist_ros.core.exceptions import InvalidInput
from reldist_ros.core.robot import RobotModel
from reldist_ros.sim.world import World

ZERO = np.zeros(7)  # LWR straight up: link axes on the world z axis, cylinders of radius 0.06 m


@pytest.fixture
def lwr():
    world = World.from_spec(load_robot("lwr"))
    try:
        yield world
    finally:
        world.close()


def test_clearance_is_exact_and_signed(lwr: World) -> None:
    lwr.reset(ZERO)
    assert lwr.clearance() == 1.0  # no obstacle: capped at max_distance
    # Beside the upper arm (axis at x = y = 0, radius 0.06): 0.2 - 0.06 - 0.05 = 0.09 m.
    lwr.upsert_obstacle("a", (0.2, 0.0, 0.5), 0.05)
    assert lwr.clearance() == pytest.approx(0.09, abs=1e-6)
    assert lwr.clearance(max_distance=0.05) == 0.05  # out of range: capped
    # Move it into the arm: 0.07 - 0.06 - 0.05 = -0.04 m (penetration is negative).
    lwr.upsert_obstacle("a", (0.0, 0.07, 0.5), 0.05)
    assert lwr.clearance() == pytest.approx(-0.04, abs=1e-6)
    # A second obstacle, further away, does not change the minimum; per-obstacle distances.
    lwr.upsert_obstacle(("ns", 3), (0.0, -0.5, 0.5), 0.1)
    distances = lwr.obstacle_distances()
    assert distances["a"] == pytest.approx(-0.04, abs=1e-6)
    assert distances[("ns", 3)] == pytest.approx(0.34, abs=1e-6)
    assert lwr.clearance() == pytest.approx(-0.04, abs=1e-6)
    assert lwr.remove_obstacle("a") and not lwr.remove_obstacle("a")
    assert lwr.clearance() == pytest.approx(0.34, abs=1e-6)
    # Resizing replaces the body.
    lwr.upsert_obstacle(("ns", 3), (0.0, -0.5, 0.5), 0.2)
    assert lwr.clearance() == pytest.approx(0.24, abs=1e-6)
    np.testing.assert_allclose(lwr.obstacle(("ns", 3))[0], (0.0, -0.5, 0.5))
    lwr.clear_obstacles()
    assert lwr.obstacle_keys == () and lwr.clearance() == 1.0


def test_clearance_can_leave_out_fixed_links(lwr: World) -> None:
    lwr.reset(ZERO)
    lwr.upsert_obstacle("base", (0.15, 0.0, 0.05), 0.05)  # beside the fixed base only
    assert lwr.clearance() == pytest.approx(0.04, abs=1e-6)
    assert "lwr_link_0" not in lwr.moving_links and "lwr_pen" in lwr.moving_links
    assert lwr.clearance(links=lwr.moving_links) > 0.04


def test_bad_obstacles_are_refused(lwr: World) -> None:
    for centre, radius in [((0, 0, math.nan), 0.1), ((0, 0), 0.1), ((0, 0, 1), 0.0), ((0, 0, 1), math.inf)]:
        with pytest.raises(InvalidInput):
            lwr.upsert_obstacle("bad", centre, radius)
    assert lwr.obstacle_keys == ()


def test_obstacles_do_not_push_the_robot() -> None:
    """Two identical worlds, one with obstacles through the arm: the motion is the same."""
    spec = load_robot("lwr")
    model = RobotModel(spec)
    free, crowded = World.from_spec(spec), World.from_spec(spec)
    try:
        state = model.compute(model.home)
        for j in np.nonzero(model.radii > 0)[0]:
            crowded.upsert_obstacle(j, state.positions[j] + (0.03, 0.0, 0.0), 0.05)
        assert crowded.clearance() < -0.05  # deep in the arm, and still measured
        target = model.home + 0.3
        for world in (free, crowded):
            world.set_command(target, np.zeros(model.nv))
            world.step(400)
        q_free, dq_free = free.joint_state()
        q_crowded, dq_crowded = crowded.joint_state()
        np.testing.assert_allclose(q_crowded, q_free, atol=1e-9)
        np.testing.assert_allclose(dq_crowded, dq_free, atol=1e-9)
        # The obstacles themselves did not move either.
        np.testing.assert_allclose(crowded.obstacle(0)[0], state.positions[0] + (0.03, 0.0, 0.0))
    finally:
        free.close()
        crowded.close()


@pytest.mark.slow
@pytest.mark.parametrize("name", ["lwr", "iiwa", "baxter"])
def test_position_tracking_steady_state(name: str) -> None:
    """After a ramp to a random configuration the servos hold it within 1e-3 rad, gravity on."""
    spec = load_robot(name)
    model = RobotModel(spec)
    world = World.from_spec(spec, gravity_compensation=bool(spec.sim.get("gravity_compensation", False)))
    rng = np.random.default_rng(3)
    worst = 0.0
    try:
        for _ in range(3):
            q0, q1 = model.random_configuration(rng, 0.3), model.random_configuration(rng, 0.3)
            world.reset(q0)
            n = int(np.max(np.abs(q1 - q0) / (0.5 * model.v_max)) * world.physics_rate) + 1
            velocity = (q1 - q0) / (n * world.dt)
            for i in range(1, n + 1):
                world.set_command(q0 + (q1 - q0) * i / n, velocity)
                world.step()
            world.set_command(q1, np.zeros(model.nv))
            world.step(int(0.5 * world.physics_rate))
            q, dq = world.joint_state()
            worst = max(worst, float(np.max(np.abs(q - q1))))
            assert np.max(np.abs(dq)) < 1e-2
        print(f"\n{name}: steady-state tracking error {worst:.2e} rad")
        assert worst < 1e-3
        assert world.time == pytest.approx(world.steps / world.physics_rate)
    finally:
        world.close()


def test_moving_reference_is_followed_one_step_behind(lwr: World) -> None:
    """A sine on every joint with velocity feed-forward: error about |dq| * h, no drift."""
    h = lwr.dt
    amplitude, omega = 0.2, 2.0  # [rad], [rad/s]
    home = np.asarray(load_robot("lwr").home)
    lwr.reset(home, np.full(7, amplitude * omega))
    errors = []
    for k in range(1, 1500):
        t = k * h
        q_ref = home + amplitude * math.sin(omega * t)
        lwr.set_command(q_ref, np.full(7, amplitude * omega * math.cos(omega * t)))
        lwr.step()
        q, _ = lwr.joint_state()
        errors.append(np.max(np.abs(q - q_ref)))
    assert max(errors[500:]) < 2.0 * amplitude * omega * h + 1e-4


def test_commands_are_clipped_to_the_joint_limits(lwr: World) -> None:
    lwr.set_command(lwr.q_upper + 1.0)
    lwr.step(3000)
    q, _ = lwr.joint_state()
    assert np.all(q <= lwr.q_upper + 1e-3)
    with pytest.raises(InvalidInput):
        lwr.set_command(np.full(7, math.nan))


@pytest.mark.slow
def test_locked_joints_are_held() -> None:
    spec = load_robot("baxter")
    world = World.from_spec(spec, gravity_compensation=True)
    try:
        assert set(world.locked_names) == set(spec.locked_joints)
        assert world.joint_names == spec.joints
        world.set_command(np.asarray(spec.home) + 0.2)
        world.step(500)
        for name in world.locked_names:
            assert abs(world.joint_position(name) - spec.locked_joints[name]) < 1e-3, name
    finally:
        world.close()


def test_render_and_link_positions(lwr: World) -> None:
    lwr.reset(ZERO)
    image = lwr.render(64, 48)
    assert image.shape == (48, 64, 3) and image.dtype == np.uint8
    assert image.min() < 200  # the robot is in the picture, not only the background
    positions = lwr.link_world_positions()
    np.testing.assert_allclose(positions["lwr_pen_tip"], (0.0, 0.0, 1.3285), atol=1e-9)
    np.testing.assert_allclose(positions["world"], (0.0, 0.0, 0.0), atol=1e-12)


def test_prefiltered_clearance_equals_brute_force(lwr: World) -> None:
    """Random spheres near and far, moved in bulk: the AABB prefilter never changes the answer."""
    rng = np.random.default_rng(7)
    keys = [("cloud", i) for i in range(300)]
    for rounds in range(4):
        lwr.reset(rng.uniform(lwr.q_lower, lwr.q_upper) * 0.8)
        centres = rng.uniform(-1.0, 1.0, (len(keys), 3)) * [2.0, 2.0, 1.5] + [0.0, 0.0, 0.6]
        radii = rng.uniform(0.01, 0.2, len(keys)) if rounds < 2 else np.full(len(keys), 0.05)
        assert lwr.upsert_obstacles(keys, centres, radii) == []
        for max_distance in (0.02, 0.1, 0.3, 1.0):
            for links in (None, lwr.moving_links):
                expected = lwr.clearance_brute_force(max_distance, links)
                assert lwr.clearance(max_distance, links) == expected
                distances = lwr.obstacle_distances(max_distance, links)
                assert min(distances.values()) == expected
        np.testing.assert_allclose(lwr.obstacle(keys[5])[0], centres[5])
    # Bad entries of a bulk update are reported and skipped, the good ones are kept.
    errors = lwr.upsert_obstacles(["x", "y"], [(0.0, 0.0, math.nan), (0.0, 0.0, 3.0)], [0.1, 0.1])
    assert len(errors) == 1 and "x" in errors[0] and "y" in lwr.obstacle_keys and "x" not in lwr.obstacle_keys
    lwr.remove_obstacle(keys[0])  # the last obstacle moves into the hole
    np.testing.assert_allclose(lwr.obstacle("y")[0], (0.0, 0.0, 3.0))
    assert len(lwr.obstacle_keys) == len(keys) + 1 - 1


def test_clearance_nearest_first_equals_brute_force_while_spheres_move(lwr: World) -> None:
    """Many configurations and moving clouds: the nearest-bound-first early stop never changes the answer."""
    rng = np.random.default_rng(11)
    keys = [("cloud", i) for i in range(200)]
    base = rng.uniform(-1.0, 1.0, (len(keys), 3)) * [1.2, 1.2, 1.0] + [0.0, 0.0, 0.7]
    radii = rng.uniform(0.02, 0.15, len(keys))
    for rounds in range(12):
        lwr.reset(rng.uniform(lwr.q_lower, lwr.q_upper) * 0.9)
        centres = base + rng.normal(size=base.shape) * 0.05  # moved in bulk: bodies go stale
        assert lwr.upsert_obstacles(keys, centres, radii) == []
        for max_distance in (0.05, 0.3, 1.0, 3.0):
            links = None if rounds % 2 else lwr.moving_links
            assert lwr.clearance(max_distance, links) == lwr.clearance_brute_force(max_distance, links)
        for k in rng.choice(len(keys), 3, replace=False).tolist():  # the PyBullet bodies followed
            np.testing.assert_allclose(lwr.obstacle(keys[k])[0], centres[k])


def test_a_bulk_upsert_moves_and_recreates_by_key(lwr: World) -> None:
    """Moves, new spheres and new radii in one call: every key ends where and as big as it was sent."""
    lwr.clear_obstacles()
    keys = [("c", i) for i in range(6)]
    centres = np.arange(18.0).reshape(6, 3) + 3.0
    assert lwr.upsert_obstacles(keys, centres, np.full(6, 0.1)) == []
    # The last slot moves while an earlier key changes its radius (its body is re-created).
    order = [keys[5], keys[1], ("c", 9)]
    new = np.array([[1.0, 2.0, 3.0], [4.0, 5.0, 6.0], [7.0, 8.0, 9.0]]) + 3.0
    assert lwr.upsert_obstacles(order, new, np.array([0.1, 0.2, 0.3])) == []
    want = {k: (centres[i], 0.1) for i, k in enumerate(keys)}
    want.update({k: (c, r) for k, c, r in zip(order, new, (0.1, 0.2, 0.3), strict=True)})
    assert set(lwr.obstacle_keys) == set(want)
    for k, (c, r) in want.items():
        got_c, got_r = lwr.obstacle(k)
        np.testing.assert_allclose(got_c, c)
        assert got_r == r


@pytest.mark.slow
def test_self_clearance_of_baxters_arms() -> None:
    """Arm-to-arm distance: the prefiltered query equals the brute force, never below the
    sphere model (the spheres enclose the links), and negative once the arms cross."""
    spec = load_robot("baxter")
    model = RobotModel(spec)
    world = World.from_spec(spec)
    try:
        left, right = world.self_collision_groups(spec)
        assert "left_lower_elbow" in left and "l_gripper_l_finger_tip" in left
        assert "right_wrist" in right and not set(left) & set(right)
        assert not any(n.startswith(("left", "l_")) for n in right)
        points = np.nonzero(model.radii > 0)[0]
        a = [i for i in points if model.point_names[i].startswith("l_")]
        b = [i for i in points if model.point_names[i].startswith("r_")]

        def spheres(q: np.ndarray) -> float:
            p = model.compute(q).positions
            d = np.linalg.norm(p[a][:, None] - p[b][None], axis=2)
            return float((d - model.radii[a][:, None] - model.radii[b][None]).min())

        rng = np.random.default_rng(3)
        crossed = model.clamp(model.home + np.eye(model.nv)[0] * -0.7 + np.eye(model.nv)[7] * 0.7)
        poses = [model.home, crossed] + [model.random_configuration(rng) for _ in range(4)]
        for q in poses:
            world.reset(q)
            d = world.self_clearance((left, right))
            assert d == pytest.approx(world.self_clearance_brute_force((left, right)), abs=1e-9)
            assert d >= spheres(q) - 1e-6
        world.reset(model.home)
        assert world.self_clearance((left, right)) > 0.15  # the arms work apart at home
        world.reset(crossed)
        assert world.self_clearance((left, right)) < 0.0  # shoulders turned in: the arms meet
        assert world.self_clearance((left, right), max_distance=0.05) < 0.0
        world.reset(model.home)
        assert world.self_clearance((left, right), max_distance=0.05) == 0.05  # capped
    finally:
        world.close()


@pytest.mark.slow
def test_gravity_compensation_is_minus_m_g_at_every_link_a_joint_moves() -> None:
    """The compensated world (run without gravity) follows the same path as a world with gravity
    and -m g applied at the centre of mass of every free link with mass, every step; without
    that force the arm sags away from it."""
    spec = load_robot("baxter")
    worlds = [World.from_spec(spec, gravity_compensation=c) for c in (True, False, False)]
    compensated, by_hand, _ = worlds
    try:
        p, robot = by_hand._p, by_hand.robot
        info = [p.getJointInfo(robot, i) for i in range(p.getNumJoints(robot))]
        parent = {row[0]: row[16] for row in info}
        kind = {row[0]: row[2] for row in info}

        def free(i: int) -> bool:
            return i >= 0 and (kind[i] != pb.JOINT_FIXED or free(parent[i]))

        links = [i for i in kind if free(i) and p.getDynamicsInfo(robot, i)[0] > 0]
        forces = [(-p.getDynamicsInfo(robot, i)[0] * by_hand.gravity).tolist() for i in links]
        assert len(links) > 14  # the arms, the grippers and the locked head
        target = np.asarray(spec.home) + 0.3 * np.sin(np.arange(len(spec.joints)))
        for w in worlds:
            w.set_command(target)
        for _ in range(400):
            states = p.getLinkStates(robot, links, computeForwardKinematics=True)
            for i, force, state in zip(links, forces, states, strict=True):
                p.applyExternalForce(robot, i, force, state[0], pb.WORLD_FRAME)
            for w in worlds:
                w.step()
        q = [w.joint_state()[0] for w in worlds]
        np.testing.assert_allclose(q[0], q[1], atol=1e-6)
        assert np.max(np.abs(q[2] - q[1])) > 1e-3  # it sags without the force: this can fail
        for name in compensated.locked_names:
            assert compensated.joint_position(name) == pytest.approx(by_hand.joint_position(name), abs=1e-6)
    finally:
        for w in worlds:
            w.close()
