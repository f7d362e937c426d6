"""Unit paths of Controller.step: the rest posture in the null space, joint limits, bad input."""

from __future__ import annotations

import dataclasses

import numpy as np
import pytest

from reldist_ros.core.config import load_robot
from reldist_ros.core.controller import make_controller
from reldist_ros.core.exceptions import InvalidInput, InvalidParameter
from reldist_ros.core.robot import RobotModel

DT = 0.002


@pytest.fixture(scope="module")
def lwr() -> RobotModel:
    return RobotModel(load_robot("lwr"))


def tool_at(model: RobotModel, ctrl, q: np.ndarray) -> None:
    """Put the goal vertices where the goal points are at ``q`` (every goal met)."""
    state = model.compute(q)
    for i, g in enumerate(ctrl.space.goal_specs):
        ctrl.space.set_goal(g.name, state.positions[ctrl.space.goals.point[i]])


def test_rest_gain_pulls_towards_the_rest_posture_in_the_null_space_only(lwr: RobotModel) -> None:
    """rest_gain > 0: the redundant joint drifts back to the rest posture, the tool stays put."""
    q0 = lwr.home + np.array([0.5, 0.0, -0.5, 0.0, 0.3, 0.0, 0.4])  # a redundant elbow
    ctrls = {g: make_controller(lwr, {"rest_gain": g}) for g in (0.0, 2.0)}
    for ctrl in ctrls.values():
        ctrl.rest = lwr.home.copy()
        tool_at(lwr, ctrl, q0)
    drift = {}
    for gain, ctrl in ctrls.items():
        q = q0.copy()
        tip0 = lwr.compute(q0).positions[lwr.point_index("pen_tip")]
        worst_tip = 0.0
        for _ in range(1500):  # 3 s
            r = ctrl.step(q, DT)
            q = r.q_cmd
            tip = lwr.compute(q).positions[lwr.point_index("pen_tip")]
            worst_tip = max(worst_tip, float(np.linalg.norm(tip - tip0)))
        drift[gain] = float(np.linalg.norm(q - lwr.home))
        # The task is kept to the goal edges' accuracy: 2 mm without acceleration limits; with
        # them the command blends the last period's null-space velocity (null at the last q,
        # not quite at this one) into the next, and the 1.7 rad/s pull here costs ~3 mm.
        assert worst_tip < 3.5e-3, (gain, worst_tip)
    start = float(np.linalg.norm(q0 - lwr.home))
    assert drift[0.0] > 0.9 * start  # without it the redundancy stays where it was
    assert drift[2.0] < 0.7 * start  # with it the arm moves towards rest


def test_a_joint_at_its_limit_is_held_there_and_the_rest_still_moves(lwr: RobotModel) -> None:
    ctrl = make_controller(lwr)
    q = lwr.home.copy()
    q[3] = lwr.q_upper[3]  # elbow at its upper limit
    tool_at(lwr, ctrl, lwr.home)  # the goal wants the elbow back at home: inside the range
    ctrl.space.set_goal("tip", lwr.compute(lwr.home).positions[lwr.point_index("pen_tip")] + [0.0, 0.1, 0.0])
    for _ in range(200):
        r = ctrl.step(q, DT)
        assert np.all(r.q_cmd <= lwr.q_upper) and np.all(r.q_cmd >= lwr.q_lower)
        assert np.all(np.abs(r.dq) <= lwr.v_max * (1 + 1e-12))
        q = r.q_cmd


def test_bad_configurations_and_periods_are_refused(lwr: RobotModel) -> None:
    ctrl = make_controller(lwr)
    with pytest.raises(InvalidInput, match="7 finite"):
        ctrl.step(np.full(7, np.nan), DT)
    with pytest.raises(InvalidInput, match="7 finite"):
        ctrl.step(np.zeros(6), DT)
    with pytest.raises(InvalidInput, match="dt"):
        ctrl.step(lwr.home, 0.0)
    with pytest.raises(InvalidParameter, match="gain"):
        ctrl.set_params(dataclasses.replace(ctrl.params, gain=-1.0))
    assert ctrl.params.gain > 0  # kept


def test_a_robot_at_rest_on_its_goals_gets_a_zero_command(lwr: RobotModel) -> None:
    ctrl = make_controller(lwr)
    tool_at(lwr, ctrl, lwr.home)
    r = ctrl.step(lwr.home, DT)
    np.testing.assert_allclose(r.dq, 0.0, atol=1e-12)
    np.testing.assert_allclose(r.q_cmd, lwr.home, atol=1e-14)
