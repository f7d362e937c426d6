"""The recovery's planner (core/planner.py): its kinematics, validity, IK and paths, each against
something independent (RobotModel.compute, the space's own obstacle edges, PyBullet).

The trap: the LWR's pen tip at home, a 30 x 30 cm patch of spheres halfway to a target 40 cm
behind it (bench/traps.py's ``patch`` case, seed 0).
"""

from __future__ import annotations

import numpy as np
import pytest

from reldist_ros.bench.traps import make_case
from reldist_ros.core import kernels
from reldist_ros.core.config import load_robot
from reldist_ros.core.planner import (
    IK_TOLERANCE,
    PlannerWorker,
    PlanRequest,
    PositionsFK,
    SphereChecker,
    densify,
    goal_configurations,
    plan,
)
from reldist_ros.core.robot import RobotModel
from reldist_ros.core.space import RelativeDistanceSpace


@pytest.fixture(scope="module", params=["lwr", "baxter"])
def model(request):
    return RobotModel(load_robot(request.param))


@pytest.fixture(scope="module")
def lwr():
    return RobotModel(load_robot("lwr"))


@pytest.fixture(scope="module")
def trap(lwr):
    """(case, stalled start, world goals, space) of the LWR patch trap."""
    case = make_case("lwr", "patch", 0, lwr)
    space = RelativeDistanceSpace(lwr)
    space.set_target_pose("target", case.target, case.rotation)
    # The start: home, in front of the patch (test_minima has the stall itself).
    return case, lwr.home.copy(), space.world_goals.copy(), space


def test_forward_kinematics_match_the_robot_model(model) -> None:
    fk = PositionsFK(model)
    rng = np.random.default_rng(1)
    for _ in range(20):
        q = model.random_configuration(rng)
        np.testing.assert_allclose(fk(q), model.compute(q).positions, atol=1e-12)


def test_sphere_clearance_is_the_smallest_pair_distance(model) -> None:
    rng = np.random.default_rng(2)
    centres = rng.uniform(-0.8, 0.8, (7, 3)) + [0.4, 0.0, 0.3]
    radii = rng.uniform(0.02, 0.1, 7)
    space = RelativeDistanceSpace(model)
    checker = SphereChecker.build(model, centres, radii, 0.03, space.self_pairs)
    for _ in range(10):
        q = model.random_configuration(rng)
        p = model.compute(q).positions
        brute = np.inf
        for j in np.nonzero(model.radii > 0)[0]:  # every pair, one by one
            for c, r in zip(centres, radii, strict=True):
                brute = min(brute, float(np.linalg.norm(p[j] - c)) - model.radii[j] - r)
        for a, b in zip(*space.self_pairs, strict=True):
            brute = min(brute, float(np.linalg.norm(p[a] - p[b])) - model.radii[a] - model.radii[b])
        assert checker.clearance(p) == pytest.approx(brute, abs=1e-12)
        assert checker.valid(q) == (brute >= 0.03)
    outside = model.q_upper + 0.01
    assert not checker.valid(outside)


def test_the_compiled_checks_are_the_numpy_checker(model) -> None:
    """The numba clearance (its own chain kinematics) and segment check against the numpy /
    Pinocchio checker, with the obstacles near the arm (and Baxter's arm-arm pairs)."""
    rng = np.random.default_rng(5)
    space = RelativeDistanceSpace(model)
    home = model.compute(model.home).positions[model.radii > 0]
    near = rng.integers(0, home.shape[0], 40)
    radii = rng.uniform(0.02, 0.08, 40)
    away = rng.normal(size=(40, 3))
    away *= (radii + model.radii[model.radii > 0][near] + 0.1)[:, None] / np.linalg.norm(away, axis=1)[
        :, None
    ]
    centres = home[near] + away
    gaps = (
        np.linalg.norm(home[:, None] - centres[None], axis=2) - model.radii[model.radii > 0][:, None] - radii
    )
    keep = np.nonzero(gaps.min(axis=0) > 0.05)[0][:6]  # near the arm at home, clear of it
    centres, radii = centres[keep], radii[keep]
    assert centres.shape[0] == 6
    checker = SphereChecker.build(model, centres, radii, 0.02, space.self_pairs)
    assert checker.compiled  # the shipped robots are chains of revolute joints
    assert (checker.self_first.shape[0] > 0) == (model.spec.name == "baxter")
    qs = [model.random_configuration(rng) for _ in range(60)]
    for q in qs:
        assert checker.clearance_at(q) == pytest.approx(checker.clearance(checker.fk(q)), abs=1e-12)
    verdicts = set()
    for _ in range(30):  # segments from near home, some clear, some into the obstacles
        a = model.clamp(model.home + rng.normal(0.0, 0.1, model.nv))
        b = model.clamp(a + rng.normal(0.0, 0.3, model.nv))
        with kernels.using("numpy"):
            expected = checker.first_invalid(a, b, 40)
            per_state = [checker.valid(a + (k / 40) * (b - a)) for k in range(1, 41)]
        assert checker.first_invalid(a, b, 40) == expected
        assert expected == (per_state.index(False) + 1 if False in per_state else 0)
        verdicts.add(expected == 0)
    assert verdicts == {True, False}  # both kinds of segments were seen
    free = SphereChecker.build(model, np.zeros((0, 3)), np.zeros(0), 0.02)
    outside = model.q_upper + 0.01
    assert not checker.valid(outside) and not free.valid(outside)
    assert free.first_invalid(model.home, outside, 10) == 10  # the end only is outside the limits


def test_goal_configurations_meet_every_goal_and_are_valid(trap, lwr) -> None:
    case, q0, goals, space = trap
    checker = SphereChecker.build(lwr, case.centres, case.radii, 0.04)
    rng = np.random.default_rng(3)
    found = goal_configurations(
        lwr, goals, [q0] + [lwr.random_configuration(rng, 0.1) for _ in range(6)], checker
    )
    assert found
    for q in found:
        ev = space.evaluate(lwr.compute(q))  # the space's own goal distances
        assert np.all(ev.goal_distances < IK_TOLERANCE)
        assert checker.valid(q)


def test_a_planned_path_is_clear_of_the_trap_where_the_straight_line_is_not(trap, lwr) -> None:
    from reldist_ros.analysis.quiet import quiet_stdout
    from reldist_ros.sim.world import World

    case, q0, goals, space = trap
    result = plan(lwr, PlanRequest(q0, goals, case.centres, case.radii, time_limit=5.0, seed=4))
    assert result.ok, result.reason
    path = result.path
    np.testing.assert_allclose(path[0], q0)
    assert np.abs(np.diff(path, axis=0)).max() <= 0.02 + 1e-12
    assert np.all(space.evaluate(lwr.compute(path[-1])).goal_distances < IK_TOLERANCE)
    for k, g in enumerate(lwr.spec.goals):  # the goal points along the path are its FK
        i = lwr.point_index(g.point)
        np.testing.assert_allclose(result.goal_points[5, k], lwr.compute(path[5]).positions[i], atol=1e-12)
    for key, (c, r) in enumerate(zip(case.centres, case.radii, strict=True)):
        space.add_obstacle(("trap", key), c, float(r))
    with quiet_stdout():
        world = World.from_spec(lwr.spec)
    try:
        world.upsert_obstacles([("trap", k) for k in range(case.radii.shape[0])], case.centres, case.radii)

        def pybullet(q: np.ndarray) -> float:
            world.reset(q)
            return world.clearance(max_distance=1.0)

        # Every configuration of the path: the obstacle edges' distances (the controller's own
        # code) keep the margin once away from the start; PyBullet's geometry is clear.
        d = np.array([space.evaluate(lwr.compute(q)).min_obstacle_distance for q in path])
        assert d.min() > 0.0
        assert d[np.abs(path - q0).max(axis=1) > 0.3].min() >= 0.04 - 1e-9
        assert min(pybullet(q) for q in path[::4]) > 0.0
        # The counterfactual: straight from the start to the same goal configuration collides.
        line = densify(np.array([q0, path[-1]]), 0.02)
        assert min(pybullet(q) for q in line) < 0.0
    finally:
        world.close()


def test_no_goal_configuration_is_a_clear_failure(lwr) -> None:
    space = RelativeDistanceSpace(lwr)
    space.set_goal("tip", [3.0, 0.0, 0.3])  # out of reach
    space.set_goal("pen_axis", [3.0, 0.0, 0.4])
    result = plan(lwr, PlanRequest(lwr.home, space.world_goals.copy(), np.zeros((0, 3)), np.zeros(0)))
    assert not result.ok and "no collision-free configuration" in result.reason
    assert result.path.shape == (0, lwr.nv)


def test_the_worker_process_plans_without_blocking_the_caller(trap, lwr) -> None:
    case, q0, goals, _ = trap
    worker = PlannerWorker(lwr.spec)
    try:
        worker.submit(PlanRequest(q0, goals, case.centres, case.radii, time_limit=5.0, seed=4))
        assert worker.busy
        assert worker.poll() is None  # it returns at once, the plan being far from done
        result = worker.wait(120.0)
        assert result is not None and result.ok, None if result is None else result.reason
        assert worker.busy and worker.poll() is result  # wait() leaves it for the next poll
        assert not worker.busy and worker.poll() is None
        same = plan(lwr, PlanRequest(q0, goals, case.centres, case.radii, time_limit=5.0, seed=4))
        assert same.ok and result.path.shape[1] == lwr.nv
        proc = worker._proc
    finally:
        worker.close()
    assert proc is not None and proc.poll() is not None  # the process ended with close()
