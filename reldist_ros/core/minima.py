"""Local minima of the reactive law: detect a stalled arm, recover along a planned path.

The relative distance space is a potential field, and the arm can come to rest in front of
an obstacle with its goal behind it (Yang, Ivan, Merkt, Vijayakumar 2016 name this). Two
parts, both free of ROS:

* :class:`StallDetector`: the task goal error (the heaviest goal with a world vertex) stays
  above ``minimum_goal_error`` and has not decreased by more than ``minimum_epsilon`` for
  ``minimum_window`` seconds, the task point's mean speed over that time is below
  ``minimum_speed`` and no obstacle moves. O(1) per step (a few comparisons).
* :class:`Recovery`: on a stall (``recovery: plan``) it sends a
  :class:`~reldist_ros.core.planner.PlanRequest` (the configuration, the goal vertices and the
  obstacle spheres) to a :class:`~reldist_ros.core.planner.PlannerWorker` (a process: the
  control loop never waits), and once a path comes, moves the world goal vertices along the
  forward kinematics of the path (intermediate goals, at most ``follow_speed`` and only while
  the main goal points keep within ``follow_lead`` of their intermediate goals) with the obstacle edges and
  the safety layer active as always. At the end of the path the goal vertices go back to the
  targets' (the direct goal). The remaining path is checked against the obstacles every
  CHECK_PERIOD on the spheres along it: a waypoint whose clearance falls below what it had at
  the plan's receipt (at most half ``plan_margin``) makes the path invalid, and it is
  replanned. A failed or bad plan leaves the arm reactive, and the status says why.
"""

from __future__ import annotations

import dataclasses
import enum
import math
import time
from collections.abc import Callable
from dataclasses import dataclass
from typing import Any

import numpy as np
import numpy.typing as npt

from reldist_ros.core.edges import GoalEdges
from reldist_ros.core.planner import PlannerWorker, PlanRequest, PlanResult
from reldist_ros.core.space import RelativeDistanceSpace

FloatArray = npt.NDArray[np.float64]

CHECK_PERIOD = 0.1  # [s] the remaining path is checked against the obstacles this often
RETRY_AFTER = 5.0  # [s] a failed plan is retried after this long if the arm is still stalled
TARGET_MOVED = 0.01  # [m] a goal vertex moved this far from the one planned for: the plan is dropped
START_TOLERANCE = 0.3  # [rad] a path must start this close to the configuration at its receipt
START_WAIT = 10.0  # [s] sim time: a request waits this long at most for a starting planner process
STUCK_AFTER = 1.0  # [s] a path whose intermediate goals have not advanced this long is replanned
BLOCKED_SLACK = 1e-3  # [m] a waypoint may lose this much clearance before the path counts as blocked


@dataclass(frozen=True)
class StallParams:
    """The detector's thresholds (the ``minimum_*`` parameters)."""

    window: float = 1.0  # [s]
    epsilon: float = 0.002  # [m] fall of the task goal error that counts as progress
    speed: float = 0.01  # [m/s] largest mean speed of the task point of a stalled arm
    goal_error: float = 0.01  # [m] tip goal error above which a rest is a stall


class StallDetector:
    """Whether the arm is stalled short of its goal (see the module docstring)."""

    def __init__(self, params: StallParams) -> None:
        """A detector with ``params``."""
        self.params = params
        self._since: float | None = None  # [s] start of the current stretch without progress
        self._error0 = math.inf  # task goal error at its start
        self._p0: FloatArray = np.zeros(3)  # task point at its start
        self.stalled = False

    def reset(self) -> None:
        """Forget the stretch (the goal changed, a recovery started or ended)."""
        self._since = None
        self.stalled = False

    def update(self, t: float, goal_error: float, point: FloatArray, obstacles_moving: bool) -> bool:
        """Take one step's task goal error [m] and task point (3,) [m] at ``t`` [s]; stalled now?

        Progress is a fall of the task goal error by more than ``epsilon`` [m]; the speed is the
        task point's mean over the stretch, ``|p - p0| / (t - t0)`` [m/s]. (Not the total cost
        and the joint speed: Baxter in front of a patch keeps drifting in the null space of its
        goals at 0.1 rad/s, the cost falling 1 %/s from the obstacle and secondary edges, its
        cup 21 cm from the target all the while; and a command that chatters, the task and
        the safety layer at odds, is no motion either.)
        """
        p = self.params
        if goal_error <= p.goal_error or obstacles_moving or not math.isfinite(goal_error):
            self._since = None
            self.stalled = False
            return False
        if self._since is None or goal_error < self._error0 - p.epsilon or t < self._since:
            self._since, self._error0, self._p0 = t, goal_error, point.copy()  # progress, or a new stretch
            self.stalled = False
            return False
        elapsed = t - self._since
        if elapsed < p.window:
            return False
        if float(np.linalg.norm(point - self._p0)) > p.speed * elapsed:
            self._since, self._error0, self._p0 = t, goal_error, point.copy()  # moving on: not at rest
            self.stalled = False
            return False
        self.stalled = True
        return True

    def suspect(self, t: float) -> bool:
        """Whether a quarter window has passed without progress (time to get the planner ready)."""
        return self._since is not None and t - self._since >= 0.25 * self.params.window


class Phase(enum.Enum):
    """What the recovery is doing."""

    IDLE = "idle"  # no stall (or detection only)
    PLANNING = "planning"  # a request is with the planner
    FOLLOWING = "following"  # the goal vertices move along a planned path
    FAILED = "failed"  # the last plan failed or was bad: reactive only, retried later


@dataclass(frozen=True)
class RecoveryParams:
    """How the recovery plans and follows (the ``plan_*`` and ``follow_*`` parameters)."""

    planner: str = "RRTConnect"
    time_limit: float = 1.0  # [s] of OMPL search
    margin: float = 0.04  # [m] clearance of the planned configurations (sphere model)
    follow_speed: float = 0.3  # [m/s] largest speed of the intermediate goals
    follow_lead: float = 0.03  # [m] the path advances while the main goal points are this close to theirs
    follow_posture: float = 5.0  # [1/s] null-space pull towards the path's configuration
    sim_wait: float = 0.0  # [s] wall time a request waits for its result (lock-step sim time only; 0: never)


class Recovery:
    """Plans around a local minimum and moves the goal vertices along the path (module docstring)."""

    def __init__(
        self,
        space: RelativeDistanceSpace,
        params: RecoveryParams,
        worker: Callable[[], PlannerWorker],
        tip_goal: int,
    ) -> None:
        """Recovery on ``space``; ``worker`` makes the planner process when it is first needed."""
        self.space = space
        self.params = params
        self._make_worker = worker
        self.worker: PlannerWorker | None = None
        self.tip = tip_goal
        self.world_rows = np.nonzero(space.goals.attach < 0)[0]  # the goals of the targets
        self.path_rows = np.arange(space.goals.attach.shape[0])  # the goals the path moves: all
        self._attached: GoalEdges | None = None  # the space's goal edges while theirs are detached
        self.phase = Phase.IDLE
        self.reason = ""  # why the last plan failed
        self.failed_error: float | None = None  # [m] task goal error when it failed
        self.result: PlanResult | None = None
        self.direct: FloatArray | None = None  # (G, 3) the targets' goal vertices, planned for
        self._arc: FloatArray = np.zeros(0)  # (K,) [m] arc length of the goal points along the path
        self._s = 0.0  # [m] arc position of the intermediate goals
        self._advanced_at = 0.0  # [s] when the intermediate goals last advanced
        self.posture: FloatArray | None = None  # (nv,) [rad] the path's configuration there
        self._keep: FloatArray = np.zeros(0)  # (K,) [m] clearance each waypoint must keep
        self._next_check = 0.0
        self._retry_at = -math.inf
        self._seed = 0
        self.plans = 0  # requests sent
        self.failures = 0
        self.recoveries = 0  # paths followed to their end
        self.replans = 0
        self.plan_times: list[float] = []  # [s] wall time from request to result (latency)
        self.compute_times: list[float] = []  # [s] the planner's own time (IK + search) per result

    @property
    def active(self) -> bool:
        """Whether the goal vertices are the path's (following) or held for a plan in flight."""
        return self.phase in (Phase.PLANNING, Phase.FOLLOWING)

    @property
    def progress(self) -> float:
        """Fraction of the path followed (0 when not following)."""
        if self.phase is not Phase.FOLLOWING or self._arc.shape[0] == 0 or self._arc[-1] <= 0:
            return 0.0
        return float(min(1.0, self._s / self._arc[-1]))

    def close(self) -> None:
        """Stop the planner process."""
        if self.worker is not None:
            self.worker.close()
            self.worker = None

    # ------------------------------------------------------------------ requests
    def warm(self) -> None:
        """Start the planner process now (a stall is coming, perhaps): it takes about a second."""
        if self.worker is None:
            self.worker = self._make_worker()
        self.worker.start()

    def request(self, q: FloatArray, t: float, replan: bool = False) -> None:
        """Send a plan request from ``q`` for the current goal vertices and obstacles."""
        if self.worker is None:
            self.worker = self._make_worker()
        if self.worker.busy:
            return
        centres, radii = self._obstacles()
        if self.direct is None or not replan:
            self.direct = self.space.world_goals.copy()
        p = self.params
        self._seed += 1
        self.worker.submit(
            PlanRequest(
                q_start=np.array(q, dtype=float),
                world_goals=self.direct.copy(),
                centres=np.array(centres, dtype=float),
                radii=np.array(radii, dtype=float),
                margin=p.margin,
                time_limit=p.time_limit,
                planner=p.planner,
                seed=self._seed,
                deterministic=p.sim_wait > 0.0,
            )
        )
        if p.sim_wait > 0.0:
            # Lock-step sim time: the result is there for the next state, whatever the
            # machine's load (the sim clock waits for this answer), so a replay is repeatable.
            # (A process still starting is waited for too: plan_warm starts it long before.)
            self.worker.ready.wait(START_WAIT)
            self.worker.wait(p.sim_wait)
        self.plans += 1
        self.replans += int(replan)
        self.phase = Phase.PLANNING

    def may_retry(self, t: float) -> bool:
        """Whether a stall may trigger a new request now."""
        return self.phase is Phase.IDLE or (self.phase is Phase.FAILED and t >= self._retry_at)

    def _fail(self, reason: str, t: float) -> None:
        self.reason = reason
        self.failures += 1
        self.failed_error = None  # (the session notes the task goal error at the failure)
        self.phase = Phase.FAILED
        self._retry_at = t + RETRY_AFTER
        self._restore()

    def _restore(self) -> None:
        """The goal vertices back to the targets' (the direct goal), the attached goals attached again."""
        if self._attached is not None:
            self.space.goals = self._attached
            self._attached = None
        if self.direct is not None:
            for i in self.world_rows:
                self.space.world_goals[i] = self.direct[i]
        self._arc = np.zeros(0)

    def _detach(self) -> None:
        """While following: every goal vertex a world point moved along the path.

        An attached goal (Baxter's bottle tip above its cup) follows the path's own positions
        of its point, so that the arm follows the planned configurations, which keep clear of
        the obstacles; kept attached, the bottle arm went where the cup took it and pressed
        against the patch (the cup 3 cm behind its intermediate goal, the path 30 % done after
        18 s). The path ends in a configuration that meets the attached goals, and they are
        attached again there (or when the recovery ends otherwise).
        """
        goals = self.space.goals
        if self._attached is None and goals.attached_rows.size:
            self._attached = goals
            self.space.goals = dataclasses.replace(goals, attach=np.full_like(goals.attach, -1))

    def abort(self, reason: str = "") -> None:
        """Back to the direct goal and idle (the target moved, the recovery was switched off)."""
        if self.phase is Phase.FOLLOWING or self._attached is not None:
            self._restore()
        if self.worker is not None and self.worker.busy:
            self.worker.cancel()
        self.phase = Phase.IDLE
        self.reason = reason
        self.direct = None

    def targets_moved(self) -> bool:
        """Whether the targets' goal vertices (just placed in the space) differ from those planned for."""
        if self.direct is None:
            return False
        rows = self.world_rows
        return bool(np.abs(self.space.world_goals[rows] - self.direct[rows]).max(initial=0.0) > TARGET_MOVED)

    # ------------------------------------------------------------------ each step
    def before_step(self, q: FloatArray, t: float, dt: float, tip_distance: float) -> None:
        """Poll the planner and place the intermediate goals for this step.

        ``tip_distance`` [m] is the last step's largest distance of the main goals (weighed at
        least the task goal: the LWR's tip, Baxter's cup and bottle tip) to the goals they had
        then: the path advances only while they keep up with their intermediate goals. A path
        that has not advanced for STUCK_AFTER is planned again from where the arm is (the arm
        can rest a few mm from its intermediate goal, pressed against an obstacle: no stall).
        """
        if self.phase is Phase.PLANNING:
            assert self.worker is not None
            result = self.worker.poll()
            if result is not None:
                self._received(result, q, t)
        if self.phase is not Phase.FOLLOWING:
            return
        if t >= self._next_check:
            self._next_check = t + CHECK_PERIOD
            if self._path_blocked():
                self.request(q, t, replan=True)  # the intermediate goals stay where they are meanwhile
                return
        if tip_distance < self.params.follow_lead:
            self._s = min(float(self._arc[-1]), self._s + self.params.follow_speed * dt)
            self._advanced_at = t
        elif t - self._advanced_at > STUCK_AFTER:
            self.request(q, t, replan=True)
            return
        at_end = self._s >= self._arc[-1]
        if at_end and tip_distance < self.params.follow_lead:
            self.recoveries += 1
            self._restore()
            self.phase = Phase.IDLE
            self.direct = None
            return
        self._place()

    def _received(self, result: PlanResult, q: FloatArray, t: float) -> None:
        assert self.worker is not None and self.worker.started_at is not None
        self.plan_times.append(time.perf_counter() - self.worker.started_at)
        self.compute_times.append(result.total_time)
        self.result = result
        if not result.ok:
            self._fail(result.reason, t)
            return
        path = result.path
        nv = self.space.model.nv
        model = self.space.model
        if (
            path.ndim != 2
            or path.shape[1] != nv
            or path.shape[0] < 1
            or not np.all(np.isfinite(path))
            or np.any(path < model.q_lower - 1e-9)
            or np.any(path > model.q_upper + 1e-9)
            or result.goal_points.shape[:2] != (path.shape[0], self.space.goals.point.shape[0])
            or not np.all(np.isfinite(result.goal_points))
        ):
            self._fail("bad plan: not a path inside the joint limits", t)
            return
        if float(np.abs(path[0] - q).max()) > START_TOLERANCE:
            self._fail("bad plan: it starts away from the arm", t)
            return
        gp = result.goal_points[:, self.path_rows]  # (K, G, 3)
        step = (
            np.linalg.norm(np.diff(gp, axis=0), axis=2).max(axis=1, initial=0.0)
            if gp.shape[0] > 1
            else np.zeros(0)
        )
        self._arc = np.concatenate(([0.0], np.cumsum(step)))
        self._s = 0.0
        self._advanced_at = t
        self._next_check = t + CHECK_PERIOD
        self.phase = Phase.FOLLOWING
        # What each waypoint must keep: its clearance now (the start may be closer than the
        # margin) up to half the margin.
        self._keep = np.minimum(self._clearances(0), 0.5 * self.params.margin) - BLOCKED_SLACK
        if np.any(self._keep < -BLOCKED_SLACK):
            self._fail("bad plan: the scene changed while planning", t)
            return
        self._detach()
        self._place()

    def _index(self) -> tuple[int, float]:
        arc = self._arc
        k = int(np.searchsorted(arc, self._s, side="right")) - 1
        k = min(max(k, 0), arc.shape[0] - 1)
        if k == arc.shape[0] - 1:
            return k, 0.0
        span = arc[k + 1] - arc[k]
        return k, 0.0 if span <= 0 else float((self._s - arc[k]) / span)

    def _place(self) -> None:
        assert self.result is not None
        k, f = self._index()
        gp, path = self.result.goal_points, self.result.path
        at = gp[k] if f == 0.0 else (1.0 - f) * gp[k] + f * gp[k + 1]
        for i in self.path_rows:
            self.space.world_goals[i] = at[i]
        self.posture = path[k] if f == 0.0 else (1.0 - f) * path[k] + f * path[k + 1]

    def posture_now(self) -> FloatArray | None:
        """(nv,) [rad] the path's configuration at the intermediate goals (None: not following).

        The session pulls the arm towards it in the null space of the task, so that the arm
        follows the planned configurations and not only the planned goal points.
        """
        return self.posture if self.phase is Phase.FOLLOWING else None

    def _obstacles(self) -> tuple[FloatArray, FloatArray]:
        """The obstacle spheres the planner avoids: the set's, and a cover of the shapes (core/shapes.py)."""
        centres, radii, _, _ = self.space.obstacles.arrays()
        if not len(self.space.shapes):
            return centres, radii
        cover_c, cover_r = self.space.shapes.cover()
        return np.concatenate((centres, cover_c)), np.concatenate((radii, cover_r))

    def _clearances(self, k: int) -> FloatArray:
        """(K - k,) [m] sphere-model clearance from today's obstacles of waypoints k, k + 1, ..."""
        assert self.result is not None
        centres, radii = self._obstacles()
        pts = self.result.collision_points[k:]  # (K', Mc, 3)
        if centres.shape[0] == 0:
            return np.full(pts.shape[0], math.inf)
        r = self.result.collision_radii
        diff = pts[:, :, None, :] - centres[None, None]
        d = np.sqrt(np.einsum("kmei,kmei->kme", diff, diff)) - r[None, :, None] - radii[None, None]
        return d.min(axis=(1, 2))

    def _path_blocked(self) -> bool:
        """Whether the scene has made the path ahead invalid: a waypoint lost what it must keep."""
        k, _ = self._index()
        return bool(np.any(self._clearances(k) < self._keep[k:]))

    def status(self) -> dict[str, Any]:
        """The recovery's figures for reldist/status."""
        out: dict[str, Any] = {
            "recovery/phase": self.phase.value,
            "recovery/plans": self.plans,
            "recovery/failures": self.failures,
            "recovery/recoveries": self.recoveries,
            "recovery/replans": self.replans,
        }
        if self.phase is Phase.FOLLOWING:
            out["recovery/progress"] = self.progress
        if self.reason:
            out["recovery/reason"] = self.reason
        if self.plan_times:
            out["recovery/plan_time_s_last"] = self.plan_times[-1]
        return out
