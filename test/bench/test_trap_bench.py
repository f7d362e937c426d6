"""trap_bench (reldist_ros.bench.traps): its cases are traps, its tables say what the runs did.

The closed loop of a trap case, with the recovery and without, is test_minima's; here the
cases' checks (the reactive law stalls, a plan exists offline) and the tables.
"""

from __future__ import annotations

import json
import math

import numpy as np
import pytest

from reldist_ros.bench.traps import aggregate, check_case, make_case, markdown, run


@pytest.mark.parametrize("kind", ["patch", "wall", "pocket"])
def test_the_spheres_stand_between_the_tip_and_the_target(kind: str) -> None:
    case = make_case("lwr", kind, 0)
    tip = np.array([0.55, 0.0, 0.25])  # the LWR's pen tip at home
    segment = tip + np.linspace(0.0, 1.0, 200)[:, None] * (case.target - tip)
    d = np.linalg.norm(segment[:, None] - case.centres[None], axis=2) - case.radii[None]
    assert d.min() < 0.0  # the straight way goes through them
    assert np.linalg.norm(case.target - tip) == pytest.approx(0.4, abs=0.051)
    assert make_case("lwr", kind, 0).centres.tobytes() == case.centres.tobytes()  # seeded


@pytest.mark.slow
@pytest.mark.parametrize(("robot", "kind"), [("lwr", "pocket"), ("baxter", "patch")])
def test_a_trap_case_stalls_the_reactive_law_and_has_a_path(robot: str, kind: str) -> None:
    ok, why, result = check_case(make_case(robot, kind, 0))
    assert ok, why
    assert result is not None and result.ok and result.path.shape[0] > 2


def test_the_table_puts_the_modes_side_by_side() -> None:
    def r(mode: str, success: bool, plans: list[float]) -> dict:
        return {
            "robot": "lwr",
            "recovery": mode,
            "success": success,
            "time_to_goal_s": 6.0 if success else None,
            "plan_times_s": plans,
            "plan_compute_s": [p / 2 for p in plans],
            "loop_rate_hz_planning": 498.0 if plans else None,
            "loop_rate_hz_other": 499.0 if plans else None,
            "step_us_p99_planning": 900.0 if plans else None,
            "step_us_p99_other": 800.0,
            "min_clearance_sphere_mm": 20.0,
            "min_clearance_pybullet_mm": 20.8,
        }

    runs = [r("detect", False, []), r("detect", False, []), r("plan", True, [0.4]), r("plan", True, [0.6])]
    rows = aggregate(runs)
    assert [(x["mode"], x["success_rate"]) for x in rows] == [("reactive only", 0.0), ("with recovery", 1.0)]
    assert rows[1]["plan_s_p50"] == pytest.approx(0.5) and rows[1]["plan_compute_s_p50"] == pytest.approx(
        0.25
    )
    table = markdown(rows)
    assert "| lwr | reactive only | 2 | 0% |" in table and "| lwr | with recovery | 2 | 100% |" in table
    assert "peak a/a_max" in table and "rev/s" in table
    json.dumps(rows)  # --json prints them


def test_a_run_keeps_the_acceleration_limits_and_says_its_motion() -> None:
    """The ideal loop through a Session: every command within a_max DT of the last (counted), and
    the commanded motion of the run (peak |a| / a_max, jerk p99, reversals/s) in its dict."""
    r = run(make_case("lwr", "patch", 0), "detect", duration=1.0, stop_when_reached=False)
    assert r["accel_violations"] == 0 and r["velocity_violations"] == 0
    for key in ("peak_accel_ratio", "jerk_p99", "reversals_per_s"):
        assert isinstance(r[key], float) and math.isfinite(r[key]), key
    assert 0.1 < r["peak_accel_ratio"] <= 1.0 + 1e-6  # it moves, within the limits
    rows = aggregate([r])
    assert rows[0]["peak_accel_ratio_max"] == r["peak_accel_ratio"] and rows[0]["accel_violations"] == 0
