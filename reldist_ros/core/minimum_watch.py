"""The session's local-minimum glue: a stall detected after each tracking step, the recovery it starts.

core/minima.py has the parts: the :class:`~reldist_ros.core.minima.StallDetector` and the
:class:`~reldist_ros.core.minima.Recovery` (its planner process starts when tracking
starts, with ``plan_warm``, or at the first sign of a stall). The :class:`MinimumWatch`
feeds them from the session's steps: it decides the local-minimum modes, measures the task
goal's error to the targets' vertex while a recovery moves the goals, and says what it is
doing in the status. The parameters are the session's (the table of core/params.py), passed
in where they are read.
"""

from __future__ import annotations

import math
from collections import Counter
from collections.abc import Mapping
from typing import Any

import numpy as np
import numpy.typing as npt

from reldist_ros.core.command import Mode
from reldist_ros.core.config import RobotSpec
from reldist_ros.core.controller import StepResult
from reldist_ros.core.minima import Phase, Recovery, RecoveryParams, StallDetector, StallParams
from reldist_ros.core.planner import PlannerWorker
from reldist_ros.core.space import RelativeDistanceSpace
from reldist_ros.core.targets import Pose

FloatArray = npt.NDArray[np.float64]


def stall_params(values: Mapping[str, Any]) -> StallParams:
    """The detector's thresholds from the ``minimum_*`` parameters."""
    return StallParams(
        window=float(values["minimum_window"]),
        epsilon=float(values["minimum_epsilon"]),
        speed=float(values["minimum_speed"]),
        goal_error=float(values["minimum_goal_error"]),
    )


def recovery_params(values: Mapping[str, Any], sim_time: bool = False) -> RecoveryParams:
    """The recovery's settings from the ``planner``, ``plan_*`` and ``follow_*`` parameters.

    ``sim_time``: the session runs on lock-step sim time (``plan_sim_wait`` applies).
    """
    return RecoveryParams(
        planner=str(values["planner"]),
        time_limit=float(values["plan_time"]),
        margin=float(values["plan_margin"]),
        follow_speed=float(values["follow_speed"]),
        follow_lead=float(values["follow_lead"]),
        follow_posture=float(values["follow_posture"]),
        sim_wait=float(values["plan_sim_wait"]) if sim_time else 0.0,
    )


class MinimumWatch:
    """Local minima of one session: the stall detector and the recovery around it.

    ``task_goal``: the goal whose error decides a local minimum (None: no world goal, no
    recovery). ``counters`` is the session's ("local_minima" is counted there).
    """

    def __init__(
        self,
        space: RelativeDistanceSpace,
        spec: RobotSpec,
        params: Mapping[str, Any],
        task_goal: int | None,
        counters: Counter[str],
        sim_time: bool = False,
    ) -> None:
        """The watch over ``space``'s ``task_goal``, with the session's parameters ``params``."""
        self.space = space
        self.task_goal = task_goal
        self.counters = counters
        self.sim_time = sim_time
        self.stall = StallDetector(stall_params(params))
        self.recovery = (
            Recovery(space, recovery_params(params, sim_time), lambda: PlannerWorker(spec), task_goal)
            if task_goal is not None
            else None
        )

    def plan_warm_now(self, params: Mapping[str, Any]) -> bool:
        """Start the planner process now if ``plan_warm`` and ``recovery:=plan`` ask for one (see Session)."""
        rec = self.recovery
        wanted = params["recovery"] == "plan" and params["plan_warm"]
        if rec is None or rec.worker is not None or not wanted:
            return False
        rec.warm()
        return True

    def close(self) -> None:
        """Stop the planner process, if one was started."""
        if self.recovery is not None:
            self.recovery.close()

    def set_parameters(self, new: Mapping[str, Any]) -> None:
        """The detector's and the recovery's settings from the new parameters (checked)."""
        self.stall.params = stall_params(new)
        if self.recovery is not None:
            self.recovery.params = recovery_params(new, self.sim_time)
            if new["recovery"] != "plan":
                self.recovery.abort(f"recovery: {new['recovery']}")

    def restart(self) -> None:
        """The clock restarted: no stall, no recovery in progress."""
        self.stall.reset()
        if self.recovery is not None:
            self.recovery.abort("the clock restarted")

    def targets_placed(self, poses: list[Pose], missing: list[str]) -> None:
        """The targets were placed at ``poses``: a recovery for other targets gives way."""
        rec = self.recovery
        if poses and rec is not None and rec.active and (missing or rec.targets_moved()):
            rec.abort("the target moved")  # the direct goal again; a new stall plans anew
            for name, p, rot, v, w in poses:  # (abort put back the goals planned for)
                self.space.set_target_pose(name, p, rot, velocity=v, angular_velocity=w)
            self.stall.reset()

    def before_step(
        self, q: FloatArray, t: float, period: float, last: StepResult | None
    ) -> FloatArray | None:
        """A recovery in progress moves the goals on; the path's posture (None: not following).

        ``t`` [s] on the input clock, ``period`` [s], ``last``: the session's last step.
        """
        rec = self.recovery
        if rec is not None and rec.active:
            rec.before_step(q, t, period, self._path_distance(last))
        return None if rec is None else rec.posture_now()

    def _path_distance(self, r: StepResult | None) -> float:
        """[m] the last step's largest distance of the goals weighed at least the task goal."""
        if r is None or self.task_goal is None:
            return math.inf
        w = self.space.goals.weight
        return float(r.evaluation.goal_distances[w >= w[self.task_goal]].max())

    def after_step(
        self, q: FloatArray, r: StepResult, t: float, previous: Mode, params: Mapping[str, Any]
    ) -> Mode:
        """Detection after a tracking step, and a plan request on a stall; the mode it gives.

        ``previous``: the session's mode before this step.
        """
        assert self.task_goal is not None
        ev = r.evaluation
        moving = self.space.obstacles.arrays()[2] is not None
        point = r.state.positions[self.space.goals.point[self.task_goal]]
        stalled = self.stall.update(t, float(ev.goal_distances[self.task_goal]), point, moving)
        rec = self.recovery
        plan = rec is not None and params["recovery"] == "plan"
        warm = params["plan_warm"] or (not stalled and self.stall.suspect(t))
        if plan and rec is not None and rec.worker is None and warm:
            rec.warm()  # (the process loads in the background; the loop does not wait)
        if stalled:
            if previous not in (Mode.LOCAL_MINIMUM, Mode.RECOVERING):
                self.counters["local_minima"] += 1
            if plan and rec is not None and (rec.phase is Phase.FOLLOWING or rec.may_retry(t)):
                rec.request(q, t, replan=rec.phase is Phase.FOLLOWING)  # (stuck on the path: again)
                self.stall.reset()
        if rec is not None and rec.phase is Phase.FOLLOWING:
            return Mode.RECOVERING
        if stalled or (rec is not None and rec.phase is Phase.PLANNING):
            return Mode.LOCAL_MINIMUM
        if rec is not None and rec.phase is Phase.FAILED:
            error = float(ev.goal_distances[self.task_goal])
            if rec.failed_error is None:
                rec.failed_error = error
            if error >= rec.failed_error - self.stall.params.epsilon:
                return Mode.LOCAL_MINIMUM  # still where the plan failed
            rec.phase = Phase.IDLE  # progress again, reactively
        return Mode.TRACKING

    def direct_error(self, r: StepResult, goal: int | None = None) -> float:
        """[m] goal ``goal``'s (default: the task goal's) distance to the target's vertex.

        While a recovery moves the world goal vertices, the distance to the targets' vertex,
        not to the intermediate one.
        """
        i = self.task_goal if goal is None else goal
        assert i is not None
        rec = self.recovery
        if rec is None or rec.direct is None or not rec.active or self.space.goals.attach[i] >= 0:
            return float(r.evaluation.goal_distances[i])
        point = self.space.goals.point[i]
        return float(np.linalg.norm(r.state.positions[point] - rec.direct[i]))

    def message(self, mode: Mode, last: StepResult | None, params: Mapping[str, Any]) -> str:
        """The status line in a local-minimum ``mode`` (LOCAL_MINIMUM or RECOVERING)."""
        r, rec = last, self.recovery
        error = math.nan if r is None else self.direct_error(r)
        name = "" if self.task_goal is None else self.space.goal_names[self.task_goal]
        head = f"local minimum: {name} goal error {error:.3f} m, no progress"
        how = params["recovery"]
        if rec is None or how != "plan":
            return f"{head}; recovery: {how} (reactive only)"
        if mode is Mode.RECOVERING:
            return (
                f"recovering from a local minimum: following a planned path ({rec.progress:.0%}); "
                f"{name} goal error {error:.3f} m"
            )
        if rec.phase is Phase.PLANNING:
            return f"{head}; planning a path ({params['planner']}), reactive meanwhile"
        if rec.phase is Phase.FAILED:
            return f"{head}; no plan ({rec.reason}): reactive only"
        return head

    def status_values(self) -> dict[str, Any]:
        """The recovery's status values and the goals' speeds (none without a recovery)."""
        values: dict[str, Any] = {}
        if self.recovery is not None:
            values.update(self.recovery.status())
            for name, v in zip(self.space.goal_names, self.space.goal_velocities, strict=True):
                values[f"goal_speed_mps/{name}"] = float(np.linalg.norm(v))
        return values
