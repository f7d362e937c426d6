"""No chatter in the task step (issue #17): the goal edges' curvature across them.

lwr_s2_moving (the pen on a seam moving at constant speed) through a Session in the ideal
loop (q <- the command, 2 ms): with the curvature (the default) no joint reverses its
acceleration with steps above 10 rad/s^2 more than once a second, and the pen stays on its
target. The counterfactual, the paper's Gauss-Newton J^T J (``goal_curvature`` false): the
step turns with the undefined edge direction on the target and the joints reverse at a_max
many times a second (measured: 133 / s on the worst joint).
"""

from __future__ import annotations

from functools import cache

import pytest
from scenario_loop import DT_NS, commanded_motion, drive

from reldist_ros.core.config import load_robot
from reldist_ros.core.session import Session
from reldist_ros.scenarios import load_scenario

SECONDS = 4.0  # [s] of the scenario
SETTLED = 1.0  # [s] the first second (the pen onto the moving seam) is not judged


@cache
def _run(curvature: bool) -> tuple[float, float]:
    """(worst joint's reversals per second, mean pen error [m]) after SETTLED."""
    sc = load_scenario("lwr_s2_moving")
    s = Session(load_robot(sc.robot), {"recovery": "off", "goal_curvature": curvature})
    run = drive(s, sc, SECONDS)
    k = round(SETTLED / (DT_NS * 1e-9))
    return commanded_motion(run, s.model.a_max, k).reversal_rate, float(run["tip"][k:].mean())


@pytest.mark.parametrize("curvature", [True, False])
def test_the_task_step_does_not_chatter(curvature: bool) -> None:
    rate, tip = _run(curvature)
    print(f"goal_curvature {curvature}: {rate:.1f} reversals / s on the worst joint, pen {tip * 1e3:.3f} mm")
    if curvature:
        assert rate <= 1.0 and tip < 1e-4
    else:  # the counterfactual
        assert rate > 10.0
