"""Moving obstacles between their messages: carried on by their velocity (Session, tracker).

A perception or motion-capture stream comes at 30-50 Hz; the controller runs at 500 Hz. The
session moves each moving keyed obstacle on from its last message by its velocity (at most
EXTRAPOLATE_NS), so that the safety layer's bounds do not jump at every message; what is
left of the jumps (the hand slows down: each message corrects the extrapolation back a
little) the safety layer eases (``safety_ease_time``, rows.eased_rows). lwr_s4's human arm at
50 Hz in the ideal loop (q <- the command, 2 ms): the pen stays on its target (0.01 mm
measured) and the joints' accelerations never reverse in 9 s. The counterfactuals: with the
extrapolation taken out the bounds jump at each message, the pen is pushed 0.53 mm off and
the joints reverse 72 times; with the easing off they reverse 16 times (joint 5, at the
stream's 50 Hz). All keep the sphere model clear of the hand (22.6-22.9 mm); with avoidance
none the hand hits it (-25.2 mm).
"""

from __future__ import annotations

from functools import cache

import numpy as np
import pytest
from scenario_loop import commanded_motion, drive

from reldist_ros.core.config import load_robot
from reldist_ros.core.obstacles import ObstacleTracker
from reldist_ros.core.session import Session
from reldist_ros.scenarios import load_scenario


def test_the_tracker_carries_moving_obstacles_on_from_their_last_message() -> None:
    tr = ObstacleTracker()
    tr.observe(["a", "b"], [[0.0, 0.0, 0.0], [1.0, 0.0, 0.0]], [0.0, 0.0], 1_000_000_000, 0)
    tr.observe(["a", "b"], [[0.1, 0.0, 0.0], [1.0, 0.0, 0.0]], [0.0, 0.0], 1_100_000_000, 0)  # a: 1 m/s
    keys, centres = tr.extrapolated(1_150_000_000, 100_000_000)
    assert keys == ["a"]  # b stands still
    np.testing.assert_allclose(centres, [[0.15, 0.0, 0.0]])
    _, far = tr.extrapolated(2_000_000_000, 100_000_000)  # at most the horizon past its message
    np.testing.assert_allclose(far, [[0.2, 0.0, 0.0]])
    assert tr.extrapolated(1_100_000_000, 100_000_000)[0] == []  # at its message: nothing to do


def test_stamps_on_another_time_line_are_carried_on_from_their_receipt() -> None:
    """A bag recorded on sim time from 0, replayed on the wall clock (or a capture PC whose clock
    is not synchronised): the velocity from the stamps, the extrapolation from the receipt, not
    the horizon ahead of every message."""
    tr = ObstacleTracker()
    wall = 1_798_000_000_000_000_000
    tr.observe(["a"], [[0.0, 0.0, 0.0]], [0.0], 5_000_000_000, wall)
    tr.observe(["a"], [[0.02, 0.0, 0.0]], [0.0], 5_020_000_000, wall + 20_000_000)  # 1 m/s
    keys, centres = tr.extrapolated(wall + 30_000_000, 100_000_000)
    assert keys == ["a"]
    np.testing.assert_allclose(centres, [[0.03, 0.0, 0.0]])  # 10 ms past its receipt (not 0.12)
    assert tr.extrapolated(wall + 20_000_000, 100_000_000)[0] == []  # at its receipt: where it said


@cache
def _run(extrapolate: bool, avoidance: str = "qp", ease: bool = True) -> tuple[float, int, float]:
    """(the pen's largest error while the arm is near [m], acceleration reversals, the sphere
    model's smallest clearance [m]) of lwr_s4."""
    sc = load_scenario("lwr_s4_unexpected")
    params = {"recovery": "off", "avoidance": avoidance}
    if not ease:
        params["safety_ease_time"] = 0.0
    s = Session(load_robot(sc.robot), params)
    if not extrapolate:
        s.obstacles.extrapolated = lambda now, horizon: ([], np.zeros((0, 3)))  # type: ignore[method-assign]
    run = drive(s, sc, 9.0, obstacle_every=10)  # the obstacle stream at 50 Hz
    reversals = commanded_motion(run, s.model.a_max).reversals_total
    return float(run["tip"][round(4.0 / 0.002) :].max()), reversals, float(run["clearance"].min())


@pytest.mark.slow
@pytest.mark.parametrize("extrapolate", [True, False])
def test_a_50_hz_obstacle_stream_keeps_the_pen_on_its_target(extrapolate: bool) -> None:
    worst, reversals, clearance = _run(extrapolate)
    print(
        f"extrapolate={extrapolate}: tip error up to {worst * 1e3:.2f} mm, {reversals} reversals, "
        f"clearance {clearance * 1e3:.1f} mm"
    )
    assert clearance > 0.0
    if extrapolate:
        assert worst < 0.2e-3 and reversals <= 2
    else:  # the counterfactual: the jumps push the pen off and shake the joints
        assert worst > 0.4e-3 and reversals > 40


@pytest.mark.slow
def test_without_the_easing_the_joints_reverse_at_the_stream_s_rate() -> None:
    """The counterfactual of the safety layer's easing: each message's correction of the
    hand's extrapolation relaxes the binding row by a step, and the joints reverse."""
    worst, reversals, clearance = _run(True, ease=False)
    print(f"ease off: tip {worst * 1e3:.2f} mm, {reversals} reversals, clearance {clearance * 1e3:.1f} mm")
    assert clearance > 0.0 and worst < 0.2e-3
    assert reversals > 8


def test_without_avoidance_the_50_hz_stream_s_arm_collides() -> None:
    """The safety counterfactual of the stream above: avoidance none, the hand hits the arm."""
    _, _, clearance = _run(True, "none")
    print(f"avoidance none: clearance {clearance * 1e3:.1f} mm")
    assert clearance < 0.0
