"""Moving obstacles between their messages: carried on by their velocity (Session, tracker).

A perception or motion-capture stream comes at 30-50 Hz; the controller runs at 500 Hz. The
session moves each moving keyed obstacle on from its last message by its velocity (at most
EXTRAPOLATE_NS), so that the safety layer's bounds do not jump at every message. lwr_s4's
human arm at 50 Hz in the ideal loop (q <- the command, 2 ms): the pen stays within 2 mm of its
target (1.53 mm measured; 0.80 with the paper's Gauss-Newton step, goal_curvature off, which
chatters); with the extrapolation taken out (the counterfactual) it is pushed 11.6 mm off.
"""

from __future__ import annotations

from functools import cache

import numpy as np
import pytest
from scenario_loop import drive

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


@cache
def _tip_errors(extrapolate: bool) -> np.ndarray:
    sc = load_scenario("lwr_s4_unexpected")
    s = Session(load_robot(sc.robot), {"recovery": "off"})
    if not extrapolate:
        s.obstacles.extrapolated = lambda now, horizon: ([], np.zeros((0, 3)))  # type: ignore[method-assign]
    return drive(s, sc, 9.0, obstacle_every=10)["tip"]  # the obstacle stream at 50 Hz


@pytest.mark.parametrize("extrapolate", [True, False])
def test_a_50_hz_obstacle_stream_keeps_the_pen_on_its_target(extrapolate: bool) -> None:
    worst = float(_tip_errors(extrapolate)[round(4.0 / 0.002) :].max())  # while the arm is near
    print(f"extrapolate={extrapolate}: tip error up to {worst * 1e3:.2f} mm")
    if extrapolate:
        assert worst < 2e-3
    else:
        assert worst > 6e-3  # the counterfactual: the jumps push the pen off
