"""Local minima (core/minima.py): the stall detector, and the Session's recovery in the ideal loop.

The trap is bench/traps.py's LWR ``patch`` (seed 0): a 30 x 30 cm patch of spheres halfway
between the pen tip and a target 40 cm behind it. The loop is lock-step sim time (q_next =
q_cmd, 2 ms); a test that needs the plan waits for the planner process before the next state
(the controller never does; trap_bench runs it in real time and measures the loop).
Three runs of the same inputs: recovery on reaches the target, clear of the spheres (PyBullet);
recovery off (``detect``) stalls in front of the patch and says so; avoidance off collides.
"""

from __future__ import annotations

import dataclasses
from functools import cache

import numpy as np
import pytest

from reldist_ros.bench.traps import TrapCase, make_case
from reldist_ros.core.command import Mode
from reldist_ros.core.config import load_robot
from reldist_ros.core.minima import Phase, Recovery, StallDetector, StallParams
from reldist_ros.core.planner import PlanRequest, PlanResult, plan
from reldist_ros.core.session import Session

DT_NS = 2_000_000


@pytest.fixture(scope="module")
def lwr():
    return load_robot("lwr")


@pytest.fixture(scope="module")
def case() -> TrapCase:
    return make_case("lwr", "patch", 0)


# ---------------------------------------------------------------- the detector
def test_a_stall_is_a_window_without_progress_short_of_the_goal() -> None:
    p = StallParams(window=1.0, epsilon=0.002, speed=0.01, goal_error=0.01)
    ts = np.arange(0.0, 1.5, 0.002)
    rest = np.array([0.5, 0.2, 0.3])
    d = StallDetector(p)
    assert [d.update(t, 0.2, rest, False) for t in ts][-1]  # far from the goal, at rest: stalled
    d = StallDetector(p)
    assert not any(d.update(t, 0.2, rest, False) for t in ts[ts < 0.99])  # not before the window
    d = StallDetector(p)  # a chattering point (+-1 mm each step, no net motion) is at rest too
    assert [d.update(t, 0.2, rest + 1e-3 * (-1) ** i, False) for i, t in enumerate(ts)][-1]
    for blocker in (
        dict(goal_error=0.005),  # at the goal
        dict(moving=0.05),  # moving on at 5 cm/s (sliding along the obstacle, say)
        dict(obstacles_moving=True),  # an obstacle moves: the scene, not the arm, decides
    ):
        d = StallDetector(p)
        speed = blocker.pop("moving", 0.0)
        args = dict(goal_error=0.2, obstacles_moving=False) | blocker
        assert not any(d.update(t, point=rest + [speed * t, 0, 0], **args) for t in ts), blocker
    d = StallDetector(p)  # slow progress: the error falls 3 mm a second, more than epsilon per window
    assert not any(d.update(t, 0.2 - 0.003 * t, rest, False) for t in np.arange(0.0, 5.0, 0.002))


# ---------------------------------------------------------------- the closed loop
def _session(lwr, case: TrapCase, **values) -> Session:
    s = Session(lwr, {"initial_target": "current", **values})
    for k, (c, r) in enumerate(zip(case.centres, case.radii, strict=True)):
        s.space.add_obstacle(("trap", k), c, float(r))
    return s


def drive(s: Session, case: TrapCase, seconds: float, wait_for_plans: bool = True) -> dict:
    """Run ``s`` from home towards the trap's target; the figures of the run."""
    from reldist_ros.analysis.quiet import quiet_stdout
    from reldist_ros.sim.world import World

    with quiet_stdout():
        world = World.from_spec(s.spec)
    world.upsert_obstacles([("trap", k) for k in range(case.radii.shape[0])], case.centres, case.radii)
    q = s.model.home.copy()
    s.on_state(q, 0, 0)
    s.set_target("target", case.target, case.rotation, 0, 0)
    modes, messages, clearance, errors = [], [], [], []
    try:
        for k in range(1, round(seconds * 1e9 / DT_NS)):
            cmd = s.on_state(q, k * DT_NS, k * DT_NS)
            assert cmd is not None and np.all(np.isfinite(cmd.position))
            assert np.all(cmd.position >= s.model.q_lower) and np.all(cmd.position <= s.model.q_upper)
            q = cmd.position
            modes.append(cmd.mode)
            if k % 25 == 0:
                messages.append(s.status().message)
                world.reset(q)
                clearance.append(world.clearance(max_distance=1.0))
            errors.append(s.direct_error(cmd.step))
            rec = s.recovery
            if wait_for_plans and rec is not None and rec.phase is Phase.PLANNING:
                assert rec.worker is not None
                rec.worker.wait(120.0)  # lock-step: the plan arrives before the next state
        status = s.status()
    finally:
        world.close()
        s.close()
    return dict(
        modes=modes, messages=messages, clearance=np.array(clearance), errors=np.array(errors), status=status
    )


@cache
def _runs(how: str) -> dict:
    lwr, case = load_robot("lwr"), make_case("lwr", "patch", 0)
    if how == "off":
        return drive(_session(lwr, case, recovery="detect", avoidance="none"), case, 2.0)
    return drive(_session(lwr, case, recovery=how), case, 12.0)


@pytest.mark.slow
def test_with_recovery_the_pen_reaches_the_target_behind_the_patch_without_touching_it() -> None:
    run = _runs("plan")
    assert Mode.LOCAL_MINIMUM in run["modes"] and Mode.RECOVERING in run["modes"]
    assert run["errors"][-1] < 0.001  # [m] the tip on the target
    assert run["clearance"].min() > 0.0  # PyBullet, the URDF's geometry
    v = run["status"].values
    assert v["recovery/recoveries"] >= 1 and v["mode"] == "tracking" and not v["local_minimum"]
    assert any(m.startswith("recovering from a local minimum") for m in run["messages"])


def test_without_recovery_the_arm_stalls_in_front_of_the_patch_and_says_so() -> None:
    run = _runs("detect")
    assert run["errors"][-1] > 0.2  # [m] stalled in front of the patch
    assert run["modes"][-1] is Mode.LOCAL_MINIMUM
    v = run["status"].values
    assert v["mode"] == "local minimum" and v["local_minimum"] and v["count/local_minima"] == 1
    assert v["goal_error_m"] == pytest.approx(run["errors"][-1])
    assert v["local_minimum/goal_error_m"] == pytest.approx(run["errors"][-1])
    assert f"local minimum: tip goal error {run['errors'][-1]:.3f} m, no progress" in run["status"].message
    assert "recovery/plans" in v and v["recovery/plans"] == 0
    assert run["clearance"].min() > 0.0


def test_without_avoidance_the_arm_goes_through_the_patch() -> None:
    """The counterfactual of the trap: the spheres are in the way of the direct motion."""
    run = _runs("off")
    assert run["clearance"].min() < 0.0


@pytest.mark.slow
def test_in_lock_step_sim_time_the_recovery_is_repeatable(lwr, case) -> None:
    """Sim time (inputs at stamps): the session waits for a plan at the state it asked at
    (plan_sim_wait), so two runs of the same inputs are the same run, step for step."""
    runs = []
    for _ in range(2):
        s = Session(lwr, {"initial_target": "current", "recovery": "plan"}, inputs_at_stamps=True)
        for k, (c, r) in enumerate(zip(case.centres, case.radii, strict=True)):
            s.space.add_obstacle(("trap", k), c, float(r))
        runs.append(drive(s, case, 4.0, wait_for_plans=False))  # the plan comes at 1.5 s
    a, b = runs
    assert Mode.RECOVERING in a["modes"]
    np.testing.assert_array_equal(a["errors"], b["errors"])
    assert a["modes"] == b["modes"]


@cache
def _baxter_runs(how: str) -> tuple[dict, Session]:
    baxter, case = load_robot("baxter"), make_case("baxter", "patch", 0)
    s = _session(baxter, case, recovery=how)
    # (without recovery: stalled by 2.4 s, the watch flags it at 3.3 s with the fitted spheres)
    return drive(s, case, 16.0 if how == "plan" else 5.0), s


@pytest.mark.slow
def test_baxter_brings_the_cup_behind_the_patch_and_the_bottle_back_above_it() -> None:
    """Baxter's trap (the cup target 30 cm back, a patch in between): the bottle goals, attached
    to the cup, follow the path's own bottle positions while following, and are attached again
    at its end."""
    run, s = _baxter_runs("plan")
    assert Mode.LOCAL_MINIMUM in run["modes"] and Mode.RECOVERING in run["modes"]
    assert run["errors"][-1] < 0.005  # [m] the cup on its target
    assert run["clearance"].min() > 0.0  # PyBullet, the URDF's geometry
    assert s.space.goals.attached_rows.size == 2  # the bottle goals attached again
    assert s.last is not None and s.last.evaluation.goal_distances.max() < 0.005  # the bottle above the cup
    assert run["status"].values["recovery/recoveries"] >= 1


@pytest.mark.slow
def test_baxter_without_recovery_stalls_in_front_of_the_patch() -> None:
    run, _ = _baxter_runs("detect")
    assert run["errors"][-1] > 0.15 and run["modes"][-1] is Mode.LOCAL_MINIMUM
    assert run["clearance"].min() > 0.0


# ---------------------------------------------------------------- bad plans, replans, moved targets
class FakeWorker:
    """A planner worker that answers with a given result (or the real plan) at the first poll."""

    def __init__(self, answer) -> None:
        self.answer = answer
        self.requests: list[PlanRequest] = []
        self.busy = False
        self.started_at = 0.0

    def start(self) -> None:
        pass

    def submit(self, request: PlanRequest) -> None:
        self.requests.append(request)
        self.busy = True

    def poll(self) -> PlanResult | None:
        if not self.busy:
            return None
        self.busy = False
        return self.answer(self.requests[-1])

    def cancel(self) -> None:
        self.busy = False

    def close(self) -> None:
        pass


def _stalled(lwr, case, answer) -> tuple[Session, FakeWorker, np.ndarray]:
    s = _session(lwr, case, recovery="plan")
    worker = FakeWorker(answer)
    assert s.recovery is not None
    s.minima.recovery = Recovery(s.space, s.recovery.params, lambda: worker, s.task_goal)  # type: ignore[arg-type]
    q = s.model.home.copy()
    s.on_state(q, 0, 0)
    s.set_target("target", case.target, case.rotation, 0, 0)
    k = 1
    while not worker.requests:
        cmd = s.on_state(q, k * DT_NS, k * DT_NS)
        assert cmd is not None
        q = cmd.position
        k += 1
        assert k < 2000, "no stall detected"
    s._k = k  # type: ignore[attr-defined]
    return s, worker, q


def _step(s: Session, q: np.ndarray, n: int = 1) -> np.ndarray:
    for _ in range(n):
        k = s._k  # type: ignore[attr-defined]
        cmd = s.on_state(q, k * DT_NS, k * DT_NS)
        s._k = k + 1  # type: ignore[attr-defined]
        assert cmd is not None and np.all(np.isfinite(cmd.position))
        q = cmd.position
    return q


def test_a_bad_plan_is_refused_and_the_arm_stays_reactive(lwr, case) -> None:
    def nan_path(req: PlanRequest) -> PlanResult:
        path = np.full((5, 7), np.nan)
        return PlanResult(True, "", path, np.zeros((5, 2, 3)), 0.0, 0.0, 0.0, 0, 1)

    s, worker, q = _stalled(lwr, case, nan_path)
    direct = s.space.world_goals.copy()
    q = _step(s, q, 2)
    rec = s.recovery
    assert rec is not None and rec.phase is Phase.FAILED and "bad plan" in rec.reason
    np.testing.assert_array_equal(s.space.world_goals, direct)  # the targets' goals, untouched
    assert s.mode is Mode.LOCAL_MINIMUM and "no plan (bad plan" in s.status().message
    q = _step(s, q, 200)  # no retry before RETRY_AFTER
    assert len(worker.requests) == 1


def test_a_failed_plan_says_why(lwr, case) -> None:
    s, _, q = _stalled(
        lwr, case, lambda req: dataclasses.replace(_failed_result(), reason="no path found in 1 s")
    )
    _step(s, q, 2)
    assert "no plan (no path found in 1 s): reactive only" in s.status().message


def _failed_result() -> PlanResult:
    return PlanResult(False, "x", np.zeros((0, 7)), np.zeros((0, 2, 3)), 0.0, 0.0, 0.0, 0, 0)


@cache
def _real_plan(q: tuple[float, ...]) -> PlanResult:
    case = make_case("lwr", "patch", 0)
    from reldist_ros.core.robot import RobotModel

    model = RobotModel(load_robot("lwr"))
    from reldist_ros.core.space import RelativeDistanceSpace

    space = RelativeDistanceSpace(model)
    space.set_target_pose("target", case.target, case.rotation)
    return plan(
        model, PlanRequest(np.array(q), space.world_goals.copy(), case.centres, case.radii, time_limit=5.0)
    )


def test_an_obstacle_on_the_path_ahead_makes_it_replan(lwr, case) -> None:
    s, worker, q = _stalled(lwr, case, lambda req: _real_plan(tuple(req.q_start)))
    q = _step(s, q, 50)
    rec = s.recovery
    assert rec is not None and rec.phase is Phase.FOLLOWING and s.mode is Mode.RECOVERING
    # A sphere where the path goes, 3/4 along it.
    ahead = rec.result.collision_points[int(0.75 * rec.result.path.shape[0]), 5]
    s.space.add_obstacle(("new", 0), ahead, 0.05)
    q = _step(s, q, 60)  # the remaining path is checked every 0.1 s
    assert len(worker.requests) == 2 and rec.replans == 1
    assert worker.requests[1].centres.shape[0] == case.centres.shape[0] + 1


def test_a_moved_target_ends_the_recovery(lwr, case) -> None:
    s, _, q = _stalled(lwr, case, lambda req: _real_plan(tuple(req.q_start)))
    q = _step(s, q, 20)
    rec = s.recovery
    assert rec is not None and rec.phase is Phase.FOLLOWING
    moved = case.target + [0.0, 0.0, 0.05]
    s.set_target("target", moved, case.rotation, 0, s._k * DT_NS)  # type: ignore[attr-defined]
    q = _step(s, q, 1)
    assert rec.phase is Phase.IDLE and rec.reason == "the target moved"
    np.testing.assert_allclose(s.space.world_goals[s.tip_goal], moved)
    assert s.mode is not Mode.RECOVERING


def test_detection_costs_nothing_when_recovery_is_off(lwr, case) -> None:
    """recovery: off runs no detector (the mode stays tracking in the trap)."""
    s = _session(lwr, case, recovery="off")
    q = s.model.home.copy()
    s.on_state(q, 0, 0)
    s.set_target("target", case.target, case.rotation, 0, 0)
    for k in range(1, 1000):
        cmd = s.on_state(q, k * DT_NS, k * DT_NS)
        assert cmd is not None
        q = cmd.position
    assert s.mode is Mode.TRACKING and s.recovery is not None and s.recovery.worker is None
