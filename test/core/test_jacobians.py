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


@pytest.mark.parametrize("seed", SEEDS[:5])
def test_damper_rows_are_the_derivatives_of_the_distances(model: RobotModel, seed: int) -> None:
    """Each safety-layer row n^T J (obstacle pairs) or n^T (J_a - J_b) (robot-robot pairs)
    is dd/dq of that pair's surface distance, by central differences; the pairs left out
    are exactly those whose distance no joint changes."""
    from reldist_ros.core.safety.rows import SafetyParams, obstacle_rows, self_rows

    rng = np.random.default_rng(300 + seed)
    q = model.random_configuration(rng)
    state = model.compute(q)
    coll = np.nonzero(model.radii > 0)[0].astype(np.intp)
    # Obstacles near random collision points, one moving: every pair within a huge influence.
    centres = state.positions[rng.choice(coll, 3)] + rng.normal(0.0, 0.15, (3, 3))
    radii = np.array([0.05, 0.08, 0.03])
    velocities = np.zeros((3, 3))
    velocities[1] = rng.normal(0.0, 0.5, 3)
    params = SafetyParams(influence=100.0)
    rows = obstacle_rows(state, coll, model.radii[coll], centres, radii, velocities, params)

    def all_obstacle_distances(x: np.ndarray) -> np.ndarray:  # (Mc * 3,) pair j, e at j * 3 + e
        p = model.compute(x).positions[coll]
        d = np.linalg.norm(p[:, None, :] - centres, axis=2) - model.radii[coll][:, None] - radii
        return d.reshape(-1)

    num = numeric_jacobian(all_obstacle_distances, q)
    index = {(j, e): k for k, (j, e) in enumerate((j, e) for j in coll for e in range(3))}
    kept = [index[(j, e)] for j, e in zip(rows.first, rows.second, strict=True)]
    assert len(kept) > 0
    np.testing.assert_allclose(all_obstacle_distances(q)[kept], rows.distance, atol=1e-12)
    assert np.max(np.abs(num[kept] - rows.a)) < TOL
    dropped = np.setdiff1d(np.arange(num.shape[0]), kept)
    assert np.max(np.abs(num[dropped]), initial=0.0) < 1e-6
    # b = n^T v_e - xi (d - d_s - tau s): the bound of d_dot + n^T v_e, s the approach speed.
    n = state.positions[rows.first] - centres[rows.second]
    n /= np.linalg.norm(n, axis=1)[:, None]
    along = np.einsum("mi,mi->m", n, velocities[rows.second])
    margin = params.distance + params.speed_time * np.maximum(along, 0.0)
    np.testing.assert_allclose(rows.b, along - params.damper * (rows.distance - margin), atol=1e-12)

    # Robot-robot pairs: all pairs of collision points of two halves of the point list.
    half = coll.size // 2
    first, second = np.repeat(coll[:half], coll.size - half), np.tile(coll[half:], half)
    pairs = self_rows(state, first, second, model.radii, params)

    def all_pair_distances(x: np.ndarray) -> np.ndarray:
        p = model.compute(x).positions
        return np.linalg.norm(p[first] - p[second], axis=1) - model.radii[first] - model.radii[second]

    num = numeric_jacobian(all_pair_distances, q)
    index = {(a, b): k for k, (a, b) in enumerate(zip(first, second, strict=True))}
    kept = [index[(a, b)] for a, b in zip(pairs.first, pairs.second, strict=True)]
    assert len(kept) > 0
    np.testing.assert_allclose(all_pair_distances(q)[kept], pairs.distance, atol=1e-12)
    assert np.max(np.abs(num[kept] - pairs.a)) < TOL
    dropped = np.setdiff1d(np.arange(num.shape[0]), kept)
    assert np.max(np.abs(num[dropped]), initial=0.0) < 1e-6


@pytest.mark.parametrize("seed", range(3))
def test_goal_curvature_is_the_goal_cost_hessian_across_the_edges(model: RobotModel, seed: int) -> None:
    """Controller._goal_curvature against the Hessian of phi_g^2 / 2 in each goal point's
    position p, by central differences of its gradient phi s u: across the edge (I - u u^T)
    it is c_g (I - u u^T), pulled back by P_g = J_j - J_l; at d = 0 c_g is s^2 (the goal's
    metric is then s^2 I whatever u is)."""
    from reldist_ros.core.controller import make_controller

    rng = np.random.default_rng(seed)
    ctrl = make_controller(model)
    q = model.random_configuration(rng)
    state = model.compute(q)
    space = ctrl.space
    for t in model.spec.targets:  # targets a few cm off their points (world goals), random
        space.set_target_pose(t.name, np.asarray(t.position) + rng.normal(0.0, 0.05, 3), np.eye(3))
    ev = space.evaluate(state)
    curvature, _ = ctrl._goal_curvature(ev)
    gs, goal = space.goals, ev.goal
    expected = np.zeros((model.nv, model.nv))
    h = 1e-7  # [m]
    for g in range(goal.size):
        p = state.positions[gs.point[g]]
        other = state.positions[gs.attach[g]] if gs.attach[g] >= 0 else ev.goal_vertices[g]
        w, k = gs.weight[g], gs.k[g]

        def gradient(x: np.ndarray, other=other, w=w, k=k) -> np.ndarray:
            d = np.linalg.norm(x - other)
            return w * (1 - np.exp(-k * d)) * w * k * np.exp(-k * d) * (x - other) / d

        hessian = np.stack([(gradient(p + h * e) - gradient(p - h * e)) / (2 * h) for e in np.eye(3)], axis=1)
        u = (p - other) / np.linalg.norm(p - other)
        across = np.eye(3) - np.outer(u, u)
        block = across @ hessian @ across
        c = block.trace() / 2.0
        np.testing.assert_allclose(block, c * across, atol=1e-6 * max(1.0, abs(c)))
        pj = goal.point_jacobian[g]
        expected += pj.T @ block @ pj
    scale = max(1.0, np.abs(expected).max())
    np.testing.assert_allclose(curvature, expected, atol=1e-6 * scale)
