"""The control laws (avoidance qp / cost / stop / off) and the safety layer of the core.

Closed loops are ideal (q_next = q_cmd at 500 Hz); clearance is measured independently by
PyBullet on the real link geometry (reldist_ros/sim/world.py).
"""

from __future__ import annotations

import numpy as np
import pytest

from reldist_ros.core.config import load_robot
from reldist_ros.core.controller import CORE_DEFAULTS, LAWS, controller_params, make_controller
from reldist_ros.core.exceptions import InvalidParameter
from reldist_ros.core.robot import RobotModel

DT = 0.002  # [s]


@pytest.fixture(scope="module")
def lwr() -> RobotModel:
    return RobotModel(load_robot("lwr"))


def law(model: RobotModel, name: str, **extra: object):
    """A controller of ``model`` with the robot file's values and law ``name``."""
    return make_controller(model, {**model.spec.controller, **LAWS[name], **extra})


def test_laws_are_valid_parameter_sets() -> None:
    assert set(LAWS) == {"paper", "cost", "stop", "qp", "off"}
    for name, overrides in LAWS.items():
        assert set(overrides) <= set(CORE_DEFAULTS), name
        p = controller_params(overrides)
        assert p.avoidance == overrides["avoidance"]
    paper = controller_params(LAWS["paper"])
    assert (paper.obstacle_distance, paper.feedforward, paper.trust_region) == ("centre", False, False)


@pytest.mark.parametrize(
    "bad",
    [
        {"avoidance": "dodge"},
        {"obstacle_distance": "edge"},
        {"feedforward": 1.0},
        {"trust_region": "maybe"},
        {"gain": "fast"},
        {"gain": True},
        {"slow_distance": 0.01, "stop_distance": 0.02},
    ],
)
def test_bad_law_parameters_are_refused(bad: dict[str, object]) -> None:
    with pytest.raises(InvalidParameter):
        controller_params(bad)


def test_bool_parameters_accept_ros_strings() -> None:
    p = controller_params({"feedforward": "false", "trust_region": "True", "gain": 7})
    assert p.feedforward is False and p.trust_region is True and p.gain == 7.0


def test_off_ignores_obstacles_and_cost_reacts(lwr: RobotModel) -> None:
    """'off' steps as if no obstacle existed; 'cost' does not."""
    q = lwr.home + 0.05
    free = law(lwr, "off").step(q, DT).dq
    state = lwr.compute(q)
    near = state.positions[lwr.point_index("elbow")] + [0.0, 0.12, 0.0]
    steps = {}
    for name in ("off", "cost", "paper"):
        ctrl = law(lwr, name)
        ctrl.space.add_obstacle("hand", near, 0.04, velocity=(0.0, -0.3, 0.0))
        steps[name] = ctrl.step(q, DT)
    np.testing.assert_allclose(steps["off"].dq, free, rtol=0, atol=1e-12)
    assert steps["off"].evaluation.count("obstacle") > 0  # still evaluated (reported), not used
    assert np.abs(steps["cost"].dq - free).max() > 1e-3
    assert np.abs(steps["paper"].dq - free).max() > 1e-6


def test_stop_scales_the_command_by_proximity(lwr: RobotModel) -> None:
    q = lwr.home + 0.05
    free = law(lwr, "off").step(q, DT).dq
    elbow = lwr.compute(q).positions[lwr.point_index("elbow")]
    r_elbow = lwr.radii[lwr.point_index("elbow")]
    for gap, expected in [(0.01, 0.0), (0.085, 0.5), (0.2, 1.0)]:
        ctrl = law(lwr, "stop")
        ctrl.space.add_obstacle("hand", elbow + [0.0, r_elbow + 0.04 + gap, 0.0], 0.04)
        r = ctrl.step(q, DT)
        assert r.evaluation.min_obstacle_distance == pytest.approx(gap, abs=1e-9)
        np.testing.assert_allclose(r.dq, expected * free, atol=1e-12)


def test_zero_limit_margin_gives_a_finite_step(lwr: RobotModel) -> None:
    """Every value that passes validation gives a finite command, even at a limit."""
    for margin, weight in [(0.0, 5.0), (0.0, 0.0), (0.15, 0.0)]:
        ctrl = law(lwr, "cost", limit_margin=margin, limit_weight=weight)
        q = lwr.q_lower.copy()
        r = ctrl.step(q, DT)
        assert r.fault is None and np.all(np.isfinite(r.dq))
        assert np.all(r.q_cmd >= lwr.q_lower) and np.all(r.q_cmd <= lwr.q_upper)
