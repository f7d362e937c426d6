"""Finite-difference checks of every analytic Jacobian on every shipped robot (Eq. 8-13).

Central differences with h = 1e-6 rad at 10 seeded random configurations per robot; the
analytic and numeric Jacobians must agree to 1e-6 in the infinity norm (the truncation error
of a central difference at this h is ~1e-12, round-off ~1e-10 for O(1) values).
"""

from __future__ import annotations

import numpy as np
import pytest

from reldist_ros.core.config import GoalSpec, available_robots, load_robot
from reldist_ros.core.robot import RobotModel
from reldist_ros.core.space import RelativeDistanceSpace

H = 1e-6  # [rad]
TOL = 1e-6
SEEDS = range(10)
ROBOTS = available_robots()


@pytest.fixture(scope="module", params=ROBOTS)
def model(request: pytest.FixtureRequest) -> RobotModel:
    return RobotModel(load_robot(request.param))


def numeric_jacobian(f, q: np.ndarray) -> np.ndarray:
    cols = []
    for k in range(q.shape[0]):
        dq = np.zeros_like(q)
        dq[k] = H
        cols.append((f(q + dq) - f(q - dq)) / (2 * H))
    return np.stack(cols, axis=-1)


def test_robots_are_shipped() -> None:
    assert {"lwr", "baxter", "iiwa"} <= set(ROBOTS)


@pytest.mark.parametrize("seed", SEEDS)
def test_point_jacobians(model: RobotModel, seed: int) -> None:
    q = model.random_configuration(np.random.default_rng(seed))
    state = model.compute(q)
    num = numeric_jacobian(lambda x: model.compute(x).positions, q)
    assert np.max(np.abs(num - state.jacobians)) < TOL


def full_space(model: RobotModel, rng: np.random.Generator) -> RelativeDistanceSpace:
    """A space with every edge kind: link, world goal, robot-robot goal, obstacle (moving too)."""
    names = model.point_names
    goals = (
        GoalSpec("world", names[-1], "target", None, (0.0, 0.0, 0.0), 1.0, 7.0, 0.0),
        GoalSpec("robot_robot", names[0], None, names[-1], (0.0, 0.0, 0.0), 0.3, 5.0, 0.0),
    )
    pairs = tuple((names[i], names[j]) for i in range(len(names)) for j in range(i + 1, len(names)))[:12]
    space = RelativeDistanceSpace(
        model,
        goals=goals,
        link_pairs=pairs,
        obstacle_k=15.0,
        obstacle_influence=100.0,
        obstacle_lookahead=0.1,
    )
    space.set_goal("world", rng.uniform(-0.5, 0.5, 3) + [0.5, 0.0, 0.5])
    for i in range(3):
        velocity = rng.normal(0.0, 0.5, 3) if i == 2 else np.zeros(3)
        space.add_obstacle(f"o{i}", rng.uniform(-0.8, 0.8, 3) + [0.0, 0.0, 0.6], 0.05, velocity=velocity)
    return space


@pytest.mark.parametrize("seed", SEEDS)
def test_space_jacobian_all_edge_kinds(model: RobotModel, seed: int) -> None:
    rng = np.random.default_rng(100 + seed)
    space = full_space(model, rng)
    q = model.random_configuration(rng)
    ev = space.evaluate(model.compute(q))
    assert ev.count("link") > 0 and ev.count("goal") == 2
    assert ev.count("obstacle") == 3 * int(np.sum(model.radii > 0))

    def phi(x: np.ndarray) -> np.ndarray:
        return space.evaluate(model.compute(x)).phi

    num = numeric_jacobian(phi, q)
    for block, start in zip(ev.blocks, np.cumsum([0] + [b.size for b in ev.blocks[:-1]]), strict=True):
        rows = slice(start, start + block.size)
        err = np.max(np.abs(num[rows] - block.jacobian), initial=0.0)
        assert err < TOL, f"{block.kind} edges: |J - J_fd|_inf = {err:.3g}"
    assert np.max(np.abs(num - ev.jacobian)) < TOL


@pytest.mark.parametrize("seed", SEEDS)
def test_phi_dot_of_moving_targets_and_obstacles(model: RobotModel, seed: int) -> None:
    """dPhi/dt from vertex velocities equals the finite difference of moving those vertices."""
    rng = np.random.default_rng(200 + seed)
    space = full_space(model, rng)
    q = model.random_configuration(rng)
    state = model.compute(q)
    p, v, w = rng.uniform(-0.5, 0.5, 3) + [0.5, 0.0, 0.5], rng.normal(0.0, 0.3, 3), rng.normal(0.0, 1.0, 3)
    rot = np.linalg.qr(rng.normal(size=(3, 3)))[0]
    space.set_target_pose("target", p, rot, velocity=v, angular_velocity=w)
    ev = space.evaluate(state)
    assert ev.phi_dot is not None

    def phi_at(dt: float) -> np.ndarray:
        # the target moved rigidly for dt: p + v dt, rotation exp([w]x dt) @ rot
        angle = np.linalg.norm(w) * dt
        k = w / np.linalg.norm(w)
        kx = np.array([[0, -k[2], k[1]], [k[2], 0, -k[0]], [-k[1], k[0], 0]])
        r_dt = np.eye(3) + np.sin(angle) * kx + (1 - np.cos(angle)) * kx @ kx
        space.set_target_pose("target", p + v * dt, r_dt @ rot)
        moved = space.obstacles.keys, *(a.copy() for a in space.obstacles.arrays())
        for key, c, r, vel, w_safe in zip(*moved, strict=True):  # through the set: it caches norms
            space.obstacles.upsert(key, c + vel * dt, r, w_safe, vel)
        out = space.evaluate(state).phi
        for key, c, r, vel, w_safe in zip(*moved, strict=True):
            space.obstacles.upsert(key, c, r, w_safe, vel)
        return out

    num = (phi_at(H) - phi_at(-H)) / (2 * H)
    assert np.max(np.abs(num - ev.phi_dot)) < TOL
