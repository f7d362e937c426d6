"""Back to the posture after the obstacles (core/posture.py) and through the session.

The state machine on hand-made inputs; then lwr_s4_unexpected in the ideal loop (q <- the
command, 2 ms): a human arm comes close to the forearm and leaves. With ``posture_return``
the elbow comes back to where it was before the arm came, the pen staying on its target;
with 0 (the counterfactual) it stays where the escape took it.
"""

from __future__ import annotations

from functools import cache

import numpy as np
import pytest
from scenario_loop import drive

from reldist_ros.core.config import load_robot
from reldist_ros.core.posture import Phase, PostureReturn
from reldist_ros.core.session import Session
from reldist_ros.scenarios import load_scenario


def test_the_posture_before_the_obstacles_is_asked_back_after_the_delay() -> None:
    w = PostureReturn(delay=0.2, tolerance=0.01)
    before, escaped = np.zeros(3), np.array([0.3, 0.0, 0.0])
    assert w.update(before, False, 0.0) is None and w.phase is Phase.CLEAR
    assert w.update(escaped, True, 0.1) is None and w.phase is Phase.NEAR  # near: the posture kept
    assert w.update(escaped, False, 0.2) is None  # gone, but not for the delay yet
    asked = w.update(escaped, False, 0.41)
    assert asked is not None and np.array_equal(asked, before) and w.phase is Phase.RETURNING
    assert w.update(escaped, True, 0.5) is None and w.phase is Phase.NEAR  # back again: wait
    assert w.update(np.array([0.005, 0.0, 0.0]), False, 0.8) is None  # within the tolerance
    assert w.phase is Phase.CLEAR and w.returns == 1


@cache
def _run(posture_return: float) -> dict[str, np.ndarray]:
    sc = load_scenario("lwr_s4_unexpected")
    s = Session(load_robot(sc.robot), {"recovery": "off", "posture_return": posture_return})
    return drive(s, sc, sc.duration)


@pytest.mark.slow
@pytest.mark.parametrize("gain", [0.0, 5.0])
def test_after_the_obstacles_the_arm_returns_to_its_posture(gain: float) -> None:
    run = _run(gain)
    present = np.flatnonzero(run["present"])
    before = run["q"][present[0] - 1]  # the posture just before the arm came
    gone = present[-1] + 1
    deviation = np.abs(run["q"] - before).max(axis=1)
    assert deviation[gone] > 0.3  # [rad] the escape moved the elbow
    if gain == 0.0:  # the counterfactual: nothing pulls it back
        assert deviation[-1] > 0.3
        return
    back = gone + int(np.argmax(deviation[gone:] < 0.01))
    print(f"posture back within 0.01 rad {(back - gone) * 0.002:.2f} s after the obstacles left")
    assert deviation[back] < 0.01 and (back - gone) * 0.002 < 1.5
    assert run["tip"][gone:].max() < 1e-3  # [m] the pen stays on its target meanwhile
