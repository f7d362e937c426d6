"""Closed-loop properties of the controller in pure Python (no simulator, no ROS).

The loop integrates q <- q_cmd at dt = 2 ms (the default 500 Hz), as a perfect position-
controlled robot would. Properties, not snapshots: goals converge, the cost does not grow,
joint position and velocity limits are never crossed, clearance stays positive, a robot at
rest gets a zero command, the demonstrated link-distance pattern is reproduced.
"""

from __future__ import annotations

import numpy as np
import pytest

from reldist_ros.core.config import load_robot
from reldist_ros.core.controller import Controller, ControllerParams, StepResult, make_controller
from reldist_ros.core.retarget import Demonstration
from reldist_ros.core.robot import RobotModel
from reldist_ros.core.space import RelativeDistanceSpace

DT = 0.002  # [s]
# A step is first order in q, so the cost can rise by a second-order amount between two steps;
# the controller's trust region keeps that below these (measured worst cases over the 20
# seeds: 1.2e-4 and 1.2e-5 m).
COST_RISE_TOL = 2e-4  # ||Phi* - Phi|| may not rise by more than this between two steps
TIP_RISE_TOL = 2e-5  # [m] the tip distance may not rise by more than this between two steps


@pytest.fixture(scope="module")
def lwr() -> RobotModel:
    return RobotModel(load_robot("lwr"))


def make(model: RobotModel) -> tuple[RelativeDistanceSpace, Controller]:
    """Space and controller as the controller node builds them from config/lwr.yaml."""
    ctrl = make_controller(model)
    return ctrl.space, ctrl


def pose_of_tool(model: RobotModel, q: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """Tip position and a rotation whose z axis is the pen axis (back -> tip) at q."""
    state = model.compute(q)
    tip = state.positions[model.point_index("pen_tip")]
    back = state.positions[model.point_index("pen_back")]
    z = (tip - back) / np.linalg.norm(tip - back)
    x = np.cross([0.0, 1.0, 0.0], z)
    if np.linalg.norm(x) < 1e-6:
        x = np.cross([1.0, 0.0, 0.0], z)
    x /= np.linalg.norm(x)
    return tip, np.column_stack([x, np.cross(z, x), z])


def check_limits(model: RobotModel, r: StepResult) -> None:
    assert np.all(np.isfinite(r.q_cmd)) and np.all(np.isfinite(r.dq))
    assert np.all(r.q_cmd >= model.q_lower) and np.all(r.q_cmd <= model.q_upper)
    assert np.all(np.abs(r.dq) <= model.v_max * (1 + 1e-12))


def run(
    model: RobotModel, ctrl: Controller, q: np.ndarray, steps: int
) -> tuple[np.ndarray, list[StepResult]]:
    results = []
    for _ in range(steps):
        r = ctrl.step(q, DT)
        check_limits(model, r)
        results.append(r)
        q = r.q_cmd
    return q, results


@pytest.mark.parametrize("seed", range(20))
def test_reaches_static_targets_from_seeded_starts(lwr: RobotModel, seed: int) -> None:
    rng = np.random.default_rng(seed)
    # A reachable target: the tool pose of a configuration away from the joint-limit margins.
    q_goal = lwr.home + rng.normal(0.0, 0.3, lwr.nv)
    while np.any(q_goal < lwr.q_lower + 0.3) or np.any(q_goal > lwr.q_upper - 0.3):
        q_goal = lwr.home + rng.normal(0.0, 0.3, lwr.nv)
    q_start = lwr.clamp(lwr.home + rng.normal(0.0, 0.4, lwr.nv))
    space, ctrl = make(lwr)
    tip, rot = pose_of_tool(lwr, q_goal)
    space.set_target_pose("target", tip, rot)
    _, results = run(lwr, ctrl, q_start, 3500)
    i_tip = space.goal_index("tip")
    tip_err = np.array([r.evaluation.goal_distances[i_tip] for r in results])
    assert tip_err[-1] < 1e-4, f"tip error {tip_err[-1] * 1e3:.3f} mm after 7 s"
    # An arm with bounded accelerations carries momentum: the cost may rise while it brakes
    # (up to ~8e-3 per step over these seeds). Once it has settled it never grows again.
    costs = np.array([r.cost for r in results])
    settled = int(np.argmax(tip_err < 1e-3))
    assert tip_err[settled] < 1e-3, "the tip never came within 1 mm"
    late_rise = np.diff(costs[settled:]).max(initial=0.0)
    assert late_rise <= COST_RISE_TOL, f"cost rose by {late_rise:.3g} after settling"
    tip_rise = np.diff(tip_err[settled:]).max(initial=0.0)
    assert tip_rise <= TIP_RISE_TOL, f"tip distance rose by {tip_rise * 1e3:.4f} mm in one step"


def test_zero_command_at_rest(lwr: RobotModel) -> None:
    space, ctrl = make(lwr)
    tip, rot = pose_of_tool(lwr, lwr.home)
    space.set_target_pose("target", tip, rot)
    r = ctrl.step(lwr.home, DT)
    np.testing.assert_allclose(r.dq, 0.0, atol=1e-12)
    empty = RelativeDistanceSpace(lwr, goals=())
    r = Controller(lwr, empty).step(lwr.home, DT)
    np.testing.assert_array_equal(r.dq, 0.0)
    assert r.evaluation.phi.size == 0


def test_static_obstacle_on_the_straight_path_is_avoided(lwr: RobotModel) -> None:
    space, ctrl = make(lwr)
    q_goal = lwr.clamp(lwr.home + np.array([0.9, 0.2, 0.0, 0.2, 0.0, -0.2, 0.0]))
    tip_goal, rot = pose_of_tool(lwr, q_goal)
    space.set_target_pose("target", tip_goal, rot)
    # The tip's straight path from home to the goal passes through this sphere.
    tip_start, _ = pose_of_tool(lwr, lwr.home)
    centre = 0.5 * (tip_start + tip_goal)
    space.add_obstacle("ball", centre, 0.06)
    collision = np.nonzero(lwr.radii > 0)[0]
    q = lwr.home.copy()
    min_clearance = np.inf
    for _ in range(4000):
        r = ctrl.step(q, DT)
        check_limits(lwr, r)
        p = r.state.positions[collision]
        surface = np.linalg.norm(p - centre, axis=1) - lwr.radii[collision] - 0.06
        min_clearance = min(min_clearance, surface.min())
        q = r.q_cmd
    final = ctrl.step(q, DT).evaluation.goal_distances[space.goal_index("tip")]
    assert min_clearance > 0.0, f"a collision sphere entered the obstacle ({min_clearance * 1e3:.1f} mm)"
    assert final < 1e-3, f"target not reached around the obstacle: {final * 1e3:.2f} mm"


def test_joint_limits_are_never_crossed_on_an_unreachable_target(lwr: RobotModel) -> None:
    space, ctrl = make(lwr)
    space.set_target_pose("target", [3.0, 0.0, 0.3], np.diag([1.0, -1.0, -1.0]))  # 3 m away
    _, results = run(lwr, ctrl, lwr.home.copy(), 1500)
    tail = np.array([r.q for r in results[-200:]])
    assert np.ptp(tail, axis=0).max() < 1e-3  # it settles instead of oscillating


def test_retargeting_reproduces_the_demonstrated_link_pattern(lwr: RobotModel) -> None:
    names = [n for n, r in zip(lwr.point_names, lwr.radii, strict=True) if r > 0] + ["pen_tip"]
    pairs = tuple((a, b) for i, a in enumerate(names) for b in names[i + 1 :])
    space = RelativeDistanceSpace(lwr, goals=(), link_pairs=pairs)
    ctrl = Controller(lwr, space, ControllerParams(gain=10.0))
    q_demo = lwr.clamp(lwr.home + np.array([0.4, -0.3, 0.5, 0.4, -0.3, 0.3, 0.0]))
    demo = Demonstration.from_configuration(space, q_demo)
    space.set_link_targets(demo.link_targets(0.0))
    # Start off the arm's plane: at a planar pose the distances' gradient along the out-of-
    # plane joints vanishes (+q3 and -q3 give the same pattern), a saddle of the cost.
    q_start = lwr.home + np.array([0.0, 0.0, 0.2, 0.0, -0.1, 0.0, 0.0])
    q, _ = run(lwr, ctrl, q_start, 3000)
    achieved = space.link_values(lwr.compute(q))
    start = space.link_values(lwr.compute(q_start))
    err = np.abs(achieved - demo.link_targets(0.0)).max()
    assert err < 1e-3, (
        f"link distances off by {err * 1e3:.2f} mm (started {np.abs(start - demo.values[0]).max():.3f} m off)"
    )


def test_time_indexed_demonstration_is_followed(lwr: RobotModel) -> None:
    names = [n for n, r in zip(lwr.point_names, lwr.radii, strict=True) if r > 0] + ["pen_tip"]
    pairs = tuple((a, b) for i, a in enumerate(names) for b in names[i + 1 :])
    space = RelativeDistanceSpace(lwr, goals=(), link_pairs=pairs)
    ctrl = Controller(lwr, space, ControllerParams(gain=20.0))
    times = np.linspace(0.0, 2.0, 21)
    qs = [lwr.clamp(lwr.home + np.array([0.0, 0.3 * np.sin(t), 0.2, 0.2 * t, -0.1, 0.0, 0.0])) for t in times]
    demo = Demonstration.from_configurations(space, times, qs)
    q = qs[0].copy()
    errs = []
    for i in range(1500):
        t = i * DT
        space.set_link_targets(demo.link_targets(t))
        r = ctrl.step(q, DT)
        q = r.q_cmd
        errs.append(np.abs(space.link_values(lwr.compute(q)) - demo.link_targets(t + DT)).max())
    # While the demonstration moves, the pattern lags by about (its rate of change) / gain:
    # under 1 cm here; once it stops (t = 2 s) the lag closes to below 1 mm by t = 3 s.
    assert max(errs) < 1e-2 and errs[-1] < 1e-3


@pytest.mark.parametrize("offset", [None, (1, 0, 0), (0, 1, 0), (0, 0, 1), (-1, -1, 0)])
def test_the_feedforward_moves_each_goal_point_with_its_target(lwr: RobotModel, offset: tuple | None) -> None:
    """On its target (d = 0: no edge direction) or a micron off it either way, the step's
    feedforward moves every goal point with the target's velocity there, v + w x arm: the
    point Jacobians against the velocities set, independent of the edge directions.
    (Along the edge direction alone the pen's feedforward was 0 at d = 0 and turned with the
    micron offset: the chatter of issue #17.)"""
    space, ctrl = make(lwr)
    q = lwr.home + 0.1  # (away from the joint-limit margins: no limit cost in the step)
    tip, rot = pose_of_tool(lwr, q)
    shift = np.zeros(3) if offset is None else 1e-6 * np.asarray(offset, float) / np.linalg.norm(offset)
    v, w = np.array([0.02, 0.05, -0.03]), np.array([0.0, 0.0, 0.4])
    space.set_target_pose("target", tip + shift, rot, velocity=v, angular_velocity=w)
    state = lwr.compute(q)
    ev = space.evaluate(state)
    dq, clamped, scaling, _ = ctrl._solve(q, ev, DT)
    assert clamped == 0 and scaling == 1.0
    for g, name in enumerate(space.goal_names):
        point = state.positions[space.goals.point[g]]
        expected = v + np.cross(w, point - tip)
        moved = state.jacobians[space.goals.point[g]] @ dq
        # (the feedback on a micron: gain 20 x 1e-6 m = 2e-5 m/s; the damping: 1.4 % on the
        # lighter pen_axis goal)
        assert np.linalg.norm(moved - expected) < 0.02 * np.linalg.norm(expected) + 3e-5, (
            f"{name}: moves {np.round(moved, 4)}, its target {np.round(expected, 4)}"
        )


@pytest.mark.parametrize("feedforward", [False, True])
def test_follows_a_moving_target(lwr: RobotModel, feedforward: bool) -> None:
    """5 cm/s along a seam: a proportional law lags by about v / gain (2.5 mm at gain 20);
    with the target's velocity fed forward the lag is a fraction of that."""
    space, ctrl = make(lwr)
    tip0, rot = pose_of_tool(lwr, lwr.home)
    v = np.array([0.0, 0.05, 0.0])  # [m/s]
    q = lwr.home.copy()
    errs = []
    for i in range(1500):
        t = i * DT
        space.set_target_pose("target", tip0 + v * t, rot, velocity=v if feedforward else None)
        r = ctrl.step(q, DT)
        check_limits(lwr, r)
        q = r.q_cmd
        errs.append(r.evaluation.goal_distances[space.goal_index("tip")])
    tail = np.array(errs[500:])  # after 1 s
    if feedforward:  # the goal points move with the target: the feedback only corrects
        # (0.026 mm mean, 0.041 max measured; 0.57 mm mean when the feedforward was the
        # target's velocity along the edge direction only)
        assert tail.mean() < 1e-4 and tail.max() < 2e-4, f"lag {tail.mean() * 1e3:.3f} mm with feedforward"
    else:
        assert 1.5e-3 < tail.mean() < 3.5e-3, f"lag {tail.mean() * 1e3:.3f} mm (expected about v / gain)"
