"""The global planner of the local-minimum recovery: OMPL in joint space on the controller's spheres.

When the reactive law stalls (reldist_ros/core/minima.py), the session asks for a path:

1. **Goal**: joint configurations that satisfy the goal edges: damped least squares on the
   goal points from several seeds (the current configuration, home, seeded random ones); only
   configurations with every goal point within ``IK_TOLERANCE`` and valid (below) are kept.
2. **Validity**: :class:`SphereChecker`, the sphere model the controller avoids with: every
   collision point (radius > 0) against every obstacle sphere, and the robot file's
   self-collision groups, each surface distance at least ``margin``; inside the joint limits.
3. **Path**: an OMPL planner (``PLANNERS`` of core/params.py; RRTConnect by default, chosen by measurement:
   see bench/traps.py, ``trap_bench --planners``) in the joint space bounded by the joint limits,
   simplified, then interpolated to at most ``max_step`` rad between waypoints.

:func:`plan` does all of it, free of ROS and threads. :class:`PlannerWorker` runs it in a
separate process: the validity checks are Python callbacks, which take the GIL for every
state, and in a thread they stalled a 500 Hz loop (measured: a loop sleeping 0.5 ms ran at
5.8 ms per iteration while RRTConnect searched in a thread, max 14 ms). The control loop only
submits a :class:`PlanRequest` and polls.
"""

from __future__ import annotations

import contextlib
import itertools
import math
import os
import pickle
import queue
import signal
import struct
import subprocess
import sys
import threading
import time
from collections.abc import Callable
from dataclasses import dataclass, field
from typing import IO, Any, BinaryIO, cast

import numpy as np
import numpy.typing as npt
import pinocchio as pin

from reldist_ros.core import kernels
from reldist_ros.core.config import RobotSpec
from reldist_ros.core.exceptions import InvalidParameter
from reldist_ros.core.params import PLANNERS
from reldist_ros.core.robot import RobotModel

FloatArray = npt.NDArray[np.float64]
IntArray = npt.NDArray[np.intp]

IK_TOLERANCE = 1e-3  # [m] a goal configuration has its tip goal this close
IK_STEPS = 60  # damped least-squares iterations per seed
IK_DAMPING = 0.05  # lambda of the IK's damped least squares
IK_MAX_STEP = 0.3  # [rad] largest joint step of one IK iteration
IK_GIVE_UP = (25, 0.02)  # a seed still this far [m] from a goal after this many iterations is dropped
IK_SEEDS = 48  # seeds tried at most (current, home, then random and near those two; 2-10 ms each)
GOALS = 3  # valid goal configurations passed to OMPL at most
START_BALL = 0.3  # [rad] around a start closer than the margin, clearance >= 0 is enough
SIMPLIFY_TIME = 0.2  # [s] of shortcutting the path at most
REFINE_TIME = 0.15  # [s] after the first path, more searches (attempts) only until this much search time
# The worker process's niceness: the control loop wins a busy CPU (at 10, a 0.2 s plan took
# 1-3 s of wall time at load 4-5; the plans are short since the checks are compiled).
PLANNER_NICE = 5
CHECK_RESOLUTION = 0.02  # [rad] OMPL checks motions at this joint-space spacing (fraction below)


class PositionsFK:
    """World positions (M, 3) of a robot's virtual points: forward kinematics only, no Jacobians.

    The same points as :meth:`RobotModel.compute` (test_planner checks it), from the public
    parts of the model: its reduced Pinocchio model and the robot file's point frames.
    """

    def __init__(self, model: RobotModel) -> None:
        """The points of ``model``'s robot file on its reduced Pinocchio model."""
        pm = model.model
        self.model = pm
        self.data = pm.createData()
        spec = model.spec
        self.idx_q = np.array([pm.joints[pm.getJointId(j)].idx_q for j in spec.joints], dtype=np.intp)
        parents, offsets = [], []
        for p in spec.points:
            frame = pm.frames[pm.getFrameId(p.frame)]
            parents.append(frame.parentJoint)
            offsets.append(frame.placement.act(np.asarray(p.offset, dtype=float)))
        self.parents = np.array(parents, dtype=np.intp)
        self.offsets_h = np.ones((len(offsets), 4, 1))  # (M, 4, 1) homogeneous, in the parent joint frames
        if offsets:
            self.offsets_h[:, :3, 0] = np.array(offsets, dtype=float)
        self._q = np.zeros(pm.nq)

    def __call__(self, q: FloatArray) -> FloatArray:
        """(M, 3) [m] at ``q`` (command order)."""
        self._q[self.idx_q] = q
        pin.forwardKinematics(self.model, self.data, self._q)
        placements = np.array([x.homogeneous for x in self.data.oMi.tolist()])  # (njoints, 4, 4)
        return (placements[self.parents] @ self.offsets_h)[:, :3, 0]


@dataclass(frozen=True)
class SphereChecker:
    """Validity on the controller's sphere model: clearance >= ``margin`` everywhere, limits held.

    ``centres`` (E, 3) [m] and ``radii`` (E,) [m] are the obstacle spheres, ``margin`` [m] the
    surface distance every collision sphere keeps from them and from the spheres of the other
    self-collision groups.
    """

    model: RobotModel
    centres: FloatArray
    radii: FloatArray
    margin: float
    self_first: IntArray
    self_second: IntArray
    fk: PositionsFK = field(repr=False)
    collision: IntArray = field(init=False, repr=False)
    point_radii: FloatArray = field(init=False, repr=False)
    calls: list[int] = field(default_factory=lambda: [0], repr=False)
    _kernel: tuple[Any, ...] | None = field(init=False, repr=False)

    def __post_init__(self) -> None:
        """Precompute the collision points and their radii, and the compiled check's arrays."""
        collision = np.nonzero(self.model.radii > 0)[0].astype(np.intp)
        object.__setattr__(self, "collision", collision)
        object.__setattr__(self, "point_radii", self.model.radii[collision])
        chain = self.model._chain  # kernels.chain_state's arrays (None: a joint of another kind)
        kernel: tuple[Any, ...] | None = None
        if chain is not None:
            # The checked points: the collision points, then any other point of a self pair.
            extra = sorted(
                set(self.self_first.tolist()) | set(self.self_second.tolist()) - set(collision.tolist())
            )
            points = np.concatenate([collision, np.array(extra, dtype=np.intp)]).astype(np.intp)
            where = {int(m): k for k, m in enumerate(points)}
            parents, kind, dof, axis, rot, pos, _ = chain
            kernel = (
                np.ascontiguousarray(self.fk.idx_q),
                parents,
                kind,
                dof,
                axis,
                rot,
                pos,
                np.ascontiguousarray(self.fk.parents[points]),
                np.ascontiguousarray(self.fk.offsets_h[points, :3, 0]),
                np.ascontiguousarray(self.model.radii[points], dtype=float),
                int(collision.shape[0]),
                np.ascontiguousarray(self.centres),
                np.ascontiguousarray(self.radii),
                np.array([where[int(a)] for a in self.self_first], dtype=np.intp),
                np.array([where[int(b)] for b in self.self_second], dtype=np.intp),
            )
        object.__setattr__(self, "_kernel", kernel)

    @property
    def compiled(self) -> bool:
        """Whether the checks run compiled (numba kernels in use and the chain is supported)."""
        return self._kernel is not None and kernels.ACTIVE.numba

    @classmethod
    def build(
        cls,
        model: RobotModel,
        centres: npt.ArrayLike,
        radii: npt.ArrayLike,
        margin: float,
        self_pairs: tuple[IntArray, IntArray] | None = None,
        fk: PositionsFK | None = None,
    ) -> SphereChecker:
        """A checker for these obstacles; ``self_pairs`` as RelativeDistanceSpace.self_pairs."""
        c = np.asarray(centres, dtype=float).reshape(-1, 3)
        r = np.asarray(radii, dtype=float).reshape(-1)
        first, second = self_pairs if self_pairs is not None else (np.zeros(0, np.intp), np.zeros(0, np.intp))
        return cls(model, c, r, float(margin), first, second, fk or PositionsFK(model))

    def clearance(self, positions: FloatArray) -> float:
        """Smallest surface distance [m] of the points ``positions`` (M, 3): obstacles and self pairs."""
        best = np.inf
        if self.radii.shape[0]:
            p = positions[self.collision]
            diff = p[:, None, :] - self.centres[None]
            d = np.sqrt(np.einsum("mei,mei->me", diff, diff)) - self.point_radii[:, None] - self.radii[None]
            best = float(d.min())
        if self.self_first.shape[0]:
            diff = positions[self.self_first] - positions[self.self_second]
            rr = self.model.radii[self.self_first] + self.model.radii[self.self_second]
            best = min(best, float((np.sqrt(np.einsum("ni,ni->n", diff, diff)) - rr).min()))
        return best

    def valid(self, q: FloatArray) -> bool:
        """Whether ``q`` is inside the joint limits with clearance >= margin."""
        self.calls[0] += 1
        if self.compiled:
            return self.first_invalid(q, q, 1, count=False) == 0
        if np.any(q < self.model.q_lower) or np.any(q > self.model.q_upper):
            return False
        return self.clearance(self.fk(q)) >= self.margin

    def first_invalid(self, qa: FloatArray, qb: FloatArray, steps: int, count: bool = True) -> int:
        """The first k in 1..``steps`` whose state qa + k / steps (qb - qa) is not valid; 0: all are.

        One compiled call for the whole segment (the numpy path checks state by state).
        """
        if count:
            self.calls[0] += steps
        if self.compiled:
            assert self._kernel is not None
            m = self.model
            return int(
                kernels.first_invalid(qa, qb, int(steps), m.q_lower, m.q_upper, self.margin, *self._kernel)
            )
        for k in range(1, steps + 1):
            q = qa + (k / steps) * (qb - qa)
            if np.any(q < self.model.q_lower) or np.any(q > self.model.q_upper):
                return k
            if self.clearance(self.fk(q)) < self.margin:
                return k
        return 0

    def clearance_at(self, q: FloatArray) -> float:
        """The clearance [m] at ``q`` (compiled when it can be)."""
        if self.compiled:
            assert self._kernel is not None
            k = self._kernel
            nj = k[1].shape[0]
            scratch = (np.empty((nj, 3, 3)), np.empty((nj, 3)), np.empty((k[7].shape[0], 3)))
            return float(kernels.sphere_clearance(np.asarray(q, dtype=float), *k, *scratch))  # type: ignore[call-arg]
        return self.clearance(self.fk(q))

    def path_clearance(self, path: FloatArray) -> float:
        """Smallest clearance [m] over the configurations of ``path`` (K, nv)."""
        return min((self.clearance(self.fk(q)) for q in path), default=np.inf)


@dataclass(frozen=True)
class PlanRequest:
    """What the planner needs: start, goal vertices and the obstacles at the stall."""

    q_start: FloatArray  # (nv,) [rad]
    world_goals: FloatArray  # (G, 3) [m] the goal vertices (rows of attached goals unused)
    centres: FloatArray  # (E, 3) [m] obstacle spheres
    radii: FloatArray  # (E,) [m]
    margin: float = 0.04  # [m] clearance every planned configuration keeps (sphere model)
    time_limit: float = 1.0  # [s] of OMPL search
    planner: str = "RRTConnect"
    seed: int = 0
    max_step: float = 0.02  # [rad] largest joint step between the returned waypoints
    ik_seeds: int = IK_SEEDS
    attempts: int = 3  # searches within time_limit; the shortest path is kept
    deterministic: bool = False  # every attempt runs (no REFINE_TIME cut): the same request, the same path


@dataclass(frozen=True)
class PlanResult:
    """A planned path, or why there is none."""

    ok: bool
    reason: str  # "" when ok, else why not (no goal configuration, start invalid, no path)
    path: FloatArray  # (K, nv) [rad] from the start to a goal configuration (empty if not ok)
    goal_points: FloatArray  # (K, G, 3) [m] the goal points along the path (world frame)
    ik_time: float  # [s]
    plan_time: float  # [s] OMPL solve + simplification
    total_time: float  # [s] inside plan(), excluding process start-up
    checks: int  # validity checks made
    goals_found: int  # valid goal configurations
    collision_points: FloatArray = field(default_factory=lambda: np.zeros((0, 0, 3)))  # (K, Mc, 3) [m]
    collision_radii: FloatArray = field(default_factory=lambda: np.zeros(0))  # (Mc,) [m]


def _no_plan(
    reason: str, nv: int, g: int, t0: float, ik: float, plan_t: float, checks: int, goals: int
) -> PlanResult:
    return PlanResult(
        False,
        reason,
        np.zeros((0, nv)),
        np.zeros((0, g, 3)),
        ik,
        plan_t,
        time.perf_counter() - t0,
        checks,
        goals,
    )


def goal_configurations(
    model: RobotModel,
    world_goals: FloatArray,
    seeds: list[FloatArray],
    checker: SphereChecker,
    want: int = GOALS,
) -> list[FloatArray]:
    """Valid configurations meeting the goal edges, by damped least squares from each of ``seeds``.

    Every goal edge with phi* = 0 (all shipped goals) asks its point onto its goal vertex (a
    world point, or the robot point it is attached to): residual ``vertex - point`` (3,) with
    Jacobian ``J_point - J_vertex``; all weighted alike, so that the orientation goals are met
    as well as the tip. Steps are capped at IK_MAX_STEP rad and kept inside the joint limits.
    """
    spec = model.spec
    zero = [i for i, g in enumerate(spec.goals) if g.desired == 0.0]
    point = np.array([model.point_index(spec.goals[i].point) for i in zero], dtype=np.intp)
    goals = [spec.goals[i] for i in zero]
    attach = np.array([model.point_index(g.attach) if g.attach else -1 for g in goals], dtype=np.intp)
    world = world_goals[zero]
    found: list[FloatArray] = []
    for q0 in seeds:
        q = model.clamp(q0)
        err = np.inf
        for it in range(IK_STEPS):
            if it == IK_GIVE_UP[0] and err > IK_GIVE_UP[1]:
                break  # not converging from this seed: the next one
            state = model.compute(q)
            pos, jac = state.positions, state.jacobians
            vertex = np.where(attach[:, None] >= 0, pos[np.maximum(attach, 0)], world)
            r = vertex - pos[point]  # (G, 3)
            jr = jac[point] - np.where(attach[:, None, None] >= 0, jac[np.maximum(attach, 0)], 0.0)
            err = float(np.sqrt(np.einsum("gi,gi->g", r, r)).max())  # every goal point
            if np.abs(r).max() < 0.2 * IK_TOLERANCE:
                break
            j2 = jr.reshape(-1, model.nv)
            dq = np.linalg.solve(j2.T @ j2 + IK_DAMPING**2 * np.eye(model.nv), j2.T @ r.reshape(-1))
            step = np.abs(dq).max()
            if step > IK_MAX_STEP:
                dq *= IK_MAX_STEP / step
            q = model.clamp(q + dq)
        if err < IK_TOLERANCE and checker.valid(q):
            if all(np.abs(q - f).max() > 0.05 for f in found):
                found.append(q.copy())
            if len(found) >= want:
                break
    return found


def _goals_key(model: RobotModel, world_goals: FloatArray) -> bytes:
    return model.spec.name.encode() + np.round(np.asarray(world_goals, dtype=float), 6).tobytes()


def _cached_goals(
    cache: dict[bytes, list[FloatArray]] | None,
    model: RobotModel,
    world_goals: FloatArray,
    checker: SphereChecker,
) -> list[FloatArray]:
    """The goal configurations found for these goal vertices before, still valid (IK once per target)."""
    found = [] if cache is None else cache.get(_goals_key(model, world_goals), [])
    return [q.copy() for q in found if checker.valid(q)]


def ik_seeds(
    model: RobotModel, q_start: FloatArray, request: PlanRequest, rng: np.random.Generator
) -> list[FloatArray]:
    """The IK's seeds: the start, home, then alternately uniform ones and ones near the start / home."""
    seeds = [q_start, model.home]
    for k in range(max(0, request.ik_seeds - 2)):
        if k % 2 == 0:
            seeds.append(model.random_configuration(rng, 0.1))
        else:
            near = q_start if k % 4 == 1 else model.home
            seeds.append(model.clamp(near + rng.normal(0.0, 0.5, model.nv)))
    return seeds


def _planner(name: str, si: Any) -> Any:
    from ompl import geometric as og

    if name not in PLANNERS:
        raise InvalidParameter(f"planner={name!r} is not one of {list(PLANNERS)}")
    return getattr(og, name)(si)


def _segment_validator(ob: Any) -> type:
    """The class of :class:`SegmentValidator` (its base comes from the lazily imported OMPL)."""

    class _Segment(ob.MotionValidator):
        """OMPL motion checks as one compiled call per segment (SphereChecker.first_invalid).

        The states a + k / n (b - a), k = 1..n, n = ceil(|b - a| / CHECK_RESOLUTION) (the
        spacing of OMPL's discrete motion validator at this resolution; the start is valid).
        """

        def __init__(self, si: Any, checker: SphereChecker, nv: int) -> None:
            super().__init__(si)
            self.checker = checker
            self.nv = nv
            self.a = np.zeros(nv)
            self.b = np.zeros(nv)
            self.motions = 0

        def checkMotion(self, s1: Any, s2: Any, *last: Any) -> bool:  # noqa: N802  (OMPL's name)
            if last:
                raise NotImplementedError("checkMotion with lastValid")
            a, b = self.a, self.b
            for i in range(self.nv):
                a[i] = s1[i]
                b[i] = s2[i]
            self.motions += 1
            n = max(1, math.ceil(float(np.linalg.norm(b - a)) / CHECK_RESOLUTION))
            return self.checker.first_invalid(a, b, n) == 0

    return _Segment


_SEGMENT: list[type] = []


def SegmentValidator(si: Any, checker: SphereChecker, nv: int) -> Any:  # noqa: N802  (a class, made lazily)
    """An OMPL MotionValidator checking each segment on ``checker`` in one call."""
    from ompl import base as ob

    if not _SEGMENT:
        _SEGMENT.append(_segment_validator(ob))
    return _SEGMENT[0](si, checker, nv)


def plan(
    model: RobotModel, request: PlanRequest, cache: dict[bytes, list[FloatArray]] | None = None
) -> PlanResult:
    """A collision-free joint path from ``request.q_start`` to a configuration meeting the goals.

    ``cache`` (the worker's): the goal configurations of the last goal vertices, kept, so that a
    replan for the same target re-checks them instead of running the IK again.
    """
    from ompl import base, geometric, util  # noqa: F401  (imported before the clock starts)

    t0 = time.perf_counter()
    nv, n_goals = model.nv, request.world_goals.shape[0]
    validity = _Validity.build(model, request)
    checker = validity.checker
    if not validity.start_ok and not validity.relaxed.valid(validity.q_start):
        return _no_plan("the start is in collision", nv, n_goals, t0, 0.0, 0.0, checker.calls[0], 0)
    goals = _goals(model, request, cache, checker, validity.q_start)
    t_ik = time.perf_counter() - t0
    if not goals:
        return _no_plan(
            "no collision-free configuration meets the goal", nv, n_goals, t0, t_ik, 0.0, checker.calls[0], 0
        )
    search = _Search.build(model, request, validity, goals)
    t1 = time.perf_counter()
    best, status = search.run(request, _tip_length(model, checker))
    t_plan = time.perf_counter() - t1
    checks = checker.calls[0] + validity.relaxed.calls[0]
    if best is None:
        return _no_plan(
            f"no path found in {request.time_limit:g} s ({status})",
            nv,
            n_goals,
            t0,
            t_ik,
            t_plan,
            checks,
            len(goals),
        )
    return _path_result(model, request, checker, best, (t0, t_ik, t_plan), checks, len(goals))


@dataclass(frozen=True)
class _Validity:
    """A plan's validity: the margin's check and, near a start closer than the margin, a relaxed one.

    The reactive law keeps safety_distance (< margin) from obstacles: a start closer than the
    margin is left under the relaxed check (clearance >= 0) within START_BALL rad of it.
    """

    checker: SphereChecker  # every surface distance at least request.margin
    relaxed: SphereChecker  # clearance >= 0
    q_start: FloatArray  # (nv,) [rad]
    start_ok: bool  # the start is valid under ``checker``

    @classmethod
    def build(cls, model: RobotModel, request: PlanRequest) -> _Validity:
        """The checks of ``request``'s obstacles and the robot file's self pairs."""
        from reldist_ros.core.space import RelativeDistanceSpace  # the self pairs of the robot file

        self_pairs = RelativeDistanceSpace(model).self_pairs
        checker = SphereChecker.build(model, request.centres, request.radii, request.margin, self_pairs)
        q_start = np.asarray(request.q_start, dtype=float)
        relaxed = SphereChecker.build(model, request.centres, request.radii, 0.0, self_pairs, checker.fk)
        return cls(checker, relaxed, q_start, checker.valid(q_start))

    def valid(self, q: FloatArray) -> bool:
        """Whether OMPL may use configuration ``q``."""
        if self.checker.valid(q):
            return True
        return (
            not self.start_ok and float(np.abs(q - self.q_start).max()) < START_BALL and self.relaxed.valid(q)
        )


def _goals(
    model: RobotModel,
    request: PlanRequest,
    cache: dict[bytes, list[FloatArray]] | None,
    checker: SphereChecker,
    q_start: FloatArray,
) -> list[FloatArray]:
    """The goal configurations: the cached ones still valid, else the IK's (then cached)."""
    rng = np.random.default_rng(request.seed)
    goals = _cached_goals(cache, model, request.world_goals, checker)
    if not goals:
        goals = goal_configurations(
            model, request.world_goals, ik_seeds(model, q_start, request, rng), checker
        )
        if cache is not None:  # the last target's only
            cache.clear()
            cache[_goals_key(model, request.world_goals)] = [g.copy() for g in goals]
    return goals


@dataclass
class _Search:
    """One OMPL problem (the joint space in its limits, start, goal states, planner) and its runs.

    ``keep`` holds the objects OMPL refers to from C++ (space, validity callback, motion
    validator, states) for as long as the search lives.
    """

    ss: Any  # og.SimpleSetup
    nv: int
    keep: list[Any]

    @classmethod
    def build(
        cls, model: RobotModel, request: PlanRequest, validity: _Validity, goals: list[FloatArray]
    ) -> _Search:
        """The problem of ``request`` from its start to any of ``goals``."""
        from ompl import base as ob
        from ompl import geometric as og
        from ompl import util as ou

        nv, checker, q_start = model.nv, validity.checker, validity.q_start
        ou.setLogLevel(ou.LOG_NONE)
        ou.RNG.setSeed(int(request.seed) + 1)
        space = ob.RealVectorStateSpace(nv)
        bounds = ob.RealVectorBounds(nv)
        for i in range(nv):
            bounds.setLow(i, float(model.q_lower[i]))
            bounds.setHigh(i, float(model.q_upper[i]))
        space.setBounds(bounds)
        ss = og.SimpleSetup(space)
        q_buf = np.zeros(nv)

        def valid(state: Any) -> bool:
            for i in range(nv):
                q_buf[i] = state[i]
            return validity.valid(q_buf)

        ss.setStateValidityChecker(valid)
        si = ss.getSpaceInformation()
        si.setStateValidityCheckingResolution(CHECK_RESOLUTION / max(space.getMaximumExtent(), 1e-9))
        keep: list[Any] = [space, valid]
        if validity.start_ok:  # (a start inside the relaxed ball: OMPL's own motion checks, state by state)
            validator = SegmentValidator(si, checker, nv)
            si.setMotionValidator(validator)
            keep.append(validator)
        start = space.allocState()
        for i in range(nv):
            start[i] = float(q_start[i])
        ss.setStartState(start)
        goal_states = ob.GoalStates(si)
        keep += [start, goal_states]
        for g in goals:
            s = space.allocState()
            for i in range(nv):
                s[i] = float(g[i])
            goal_states.addState(s)
            keep.append(s)
        ss.setGoal(goal_states)
        ss.setPlanner(_planner(request.planner, si))
        return cls(ss, nv, keep)

    def run(
        self, request: PlanRequest, length: Callable[[FloatArray], float]
    ) -> tuple[FloatArray | None, Any]:
        """(the shortest path found by ``length``, or None; the last solve's status).

        Several searches while the budget lasts (at most request.attempts): the shortest path
        wins, by the length of the tip's path after shortcutting (one search's vary 2-3x).
        """
        ss, nv = self.ss, self.nv
        t1 = time.perf_counter()
        best: FloatArray | None = None
        status: Any = None
        for _ in range(max(1, request.attempts)):
            spent = time.perf_counter() - t1
            left = float(request.time_limit) - spent
            refined = best is not None and spent > min(REFINE_TIME, 0.75 * float(request.time_limit))
            if left <= 0.0 or (refined and not request.deterministic):
                break
            ss.clear()
            status = ss.solve(left)
            if not ss.haveExactSolutionPath():
                continue
            ss.simplifySolution(SIMPLIFY_TIME)
            p = ss.getSolutionPath()
            way = np.array([[p.getState(k)[i] for i in range(nv)] for k in range(p.getStateCount())])
            if best is None or length(way) < length(best):
                best = way
        return best, status


def _tip_length(model: RobotModel, checker: SphereChecker) -> Callable[[FloatArray], float]:
    """The length [m] of the tip's path along a polyline of configurations (K, nv)."""
    tip_name = model.spec.report.tip_goal
    tip_point = model.point_index(next(g.point for g in model.spec.goals if g.name == tip_name))

    def tip_length(way: FloatArray) -> float:
        pts = np.array([checker.fk(q)[tip_point] for q in densify(way, 0.1)])
        return float(np.linalg.norm(np.diff(pts, axis=0), axis=1).sum())

    return tip_length


def _path_result(
    model: RobotModel,
    request: PlanRequest,
    checker: SphereChecker,
    way: FloatArray,
    times: tuple[float, float, float],
    checks: int,
    goals_found: int,
) -> PlanResult:
    """The result of a path found: ``way`` densified, with its goal and collision points.

    ``times``: (t0 [s perf_counter] the plan's start, IK time [s], search time [s]).
    """
    t0, t_ik, t_plan = times
    n_goals = request.world_goals.shape[0]
    path = densify(way, request.max_step)
    fk = checker.fk
    goal_point = np.array([model.point_index(g.point) for g in model.spec.goals], dtype=np.intp)
    positions = np.array([fk(q) for q in path])  # (K, M, 3)
    return PlanResult(
        True,
        "",
        path,
        positions[:, goal_point].reshape(-1, n_goals, 3),
        t_ik,
        t_plan,
        time.perf_counter() - t0,
        checks,
        goals_found,
        positions[:, checker.collision],
        checker.point_radii.copy(),
    )


def _length(way: FloatArray) -> float:
    """Joint-space length [rad] of a polyline (K, nv)."""
    return float(np.linalg.norm(np.diff(way, axis=0), axis=1).sum())


def densify(waypoints: FloatArray, max_step: float) -> FloatArray:
    """``waypoints`` (K, nv) with points added so that no joint moves more than ``max_step`` between two."""
    if waypoints.shape[0] < 2:
        return waypoints.copy()
    out = [waypoints[:1]]
    for a, b in itertools.pairwise(waypoints):
        n = max(1, int(np.ceil(np.abs(b - a).max() / max_step)))
        s = np.arange(1, n + 1)[:, None] / n
        out.append(a + s * (b - a))
    return np.vstack(out)


# ---------------------------------------------------------------- the worker process
def _send(stream: IO[bytes], message: object) -> None:
    data = pickle.dumps(message, protocol=pickle.HIGHEST_PROTOCOL)
    stream.write(struct.pack("<Q", len(data)) + data)
    stream.flush()


def _receive(stream: BinaryIO) -> Any:
    """One message, or None at the end of the stream."""
    head = stream.read(8)
    if len(head) < 8:
        return None
    (n,) = struct.unpack("<Q", head)
    data = stream.read(n)
    return None if len(data) < n else pickle.loads(data)  # our own child process


def serve(requests: BinaryIO, results: BinaryIO) -> None:
    """The worker's loop: the robot spec first, then (id, PlanRequest) -> (id, PlanResult), until EOF."""
    spec = _receive(requests)
    if spec is None:
        return
    with contextlib.suppress(OSError):
        os.nice(PLANNER_NICE)  # the control loop gets the CPU first (2 cores shared)
    model = RobotModel(spec)
    warm_up(model)  # OMPL and the compiled checks loaded before the first request
    cache: dict[bytes, list[FloatArray]] = {}
    _send(results, (0, None))  # ready
    while True:
        message = _receive(requests)
        if message is None:
            return
        ident, request = message
        try:
            result = plan(model, request, cache)
        except Exception as exc:  # a failed plan, said so; the worker lives on
            result = _failed(f"planner error: {exc!r}")
        _send(results, (ident, result))


def worker_main(results_fd: int) -> int:
    """The worker process: :func:`serve` stdin to the pipe ``results_fd``; 0 when its input ends.

    Its parent's pipe closing (the parent stopped, or died) is the only way it ends: the
    signals a terminal sends to the whole process group (Ctrl-C: SIGINT to the node and to this
    child alike) are ignored from its first statement on (see :data:`_WORKER_BOOT`), and a
    parent gone in the middle of an answer ends it quietly too.
    """
    try:
        with os.fdopen(results_fd, "wb") as results:
            serve(sys.stdin.buffer, results)
    except (BrokenPipeError, ConnectionResetError):  # the parent went away mid-answer
        pass
    return 0


# The worker's first statements, before any import: the group's SIGINT and SIGTERM are the
# parent's to handle (it closes the pipe), never a KeyboardInterrupt traceback in the child.
_WORKER_BOOT = (
    "import signal; signal.signal(signal.SIGINT, signal.SIG_IGN); "
    "signal.signal(signal.SIGTERM, signal.SIG_IGN); "
    "import sys; from reldist_ros.core.planner import worker_main; "
    "sys.exit(worker_main(int(sys.argv[1])))"
)


def warm_up(model: RobotModel) -> None:
    """One small plan (home to its own goal points, one far obstacle): every kernel and OMPL loaded."""
    state = model.compute(model.home)
    goals = np.array([state.positions[model.point_index(g.point)] for g in model.spec.goals]).reshape(-1, 3)
    far = state.positions.mean(axis=0) + [0.0, 0.0, 5.0]
    plan(model, PlanRequest(model.home, goals, far[None], np.array([0.1]), time_limit=0.05, ik_seeds=2))


class PlannerWorker:
    """One planning process for one robot: :meth:`submit` a request, :meth:`poll` for its result.

    The process (a fresh interpreter running :func:`worker_main`, whatever the caller's main
    module or threads) is started by :meth:`start` or the first :meth:`submit` and lives until
    :meth:`close` (or the caller's exit: it ends at the end of its input; it ignores SIGINT and
    SIGTERM, which a terminal's Ctrl-C sends to its parent's whole process group). Requests
    go to its stdin, results come back on a pipe of their own, read by a thread that only
    waits on it (the GIL is free while it waits). One request at a time.
    """

    def __init__(self, spec: RobotSpec) -> None:
        """A worker for the robot of ``spec``."""
        self.spec = spec
        self._proc: subprocess.Popen[bytes] | None = None
        self._results: queue.SimpleQueue[Any] = queue.SimpleQueue()
        self._ident = 0
        self._waiting: int | None = None  # id of the request in flight
        self._pending: PlanResult | None = None  # a result :meth:`wait` has taken
        self.started_at: float | None = None  # perf_counter of the submission in flight
        self.ready = threading.Event()

    def start(self) -> None:
        """Start the process (it loads the robot and OMPL: about a second) if it is not running."""
        if self._proc is not None and self._proc.poll() is None:
            return
        read_fd, write_fd = os.pipe()
        self._proc = subprocess.Popen(
            [sys.executable, "-c", _WORKER_BOOT, str(write_fd)],
            stdin=subprocess.PIPE,
            pass_fds=(write_fd,),
        )
        os.close(write_fd)
        results = os.fdopen(read_fd, "rb")
        self.ready.clear()
        threading.Thread(target=self._read, args=(results,), daemon=True, name="planner-results").start()
        assert self._proc.stdin is not None
        _send(self._proc.stdin, self.spec)

    def _read(self, results: BinaryIO) -> None:
        with results:
            while True:
                message = _receive(results)
                if message is None:
                    self._results.put((-1, None))  # the process ended
                    return
                if message[0] == 0:
                    self.ready.set()
                else:
                    self._results.put(message)

    @property
    def busy(self) -> bool:
        """Whether a request is in flight."""
        return self._waiting is not None

    def submit(self, request: PlanRequest) -> None:
        """Start planning ``request`` (raises RuntimeError if one is in flight)."""
        if self._waiting is not None:
            raise RuntimeError("a plan is already in flight")
        self.start()
        assert self._proc is not None and self._proc.stdin is not None
        self._ident += 1
        self._waiting = self._ident
        self.started_at = time.perf_counter()
        try:
            _send(self._proc.stdin, (self._ident, request))
        except OSError as exc:
            self._results.put((self._ident, _failed(f"planner process gone: {exc}")))

    def poll(self) -> PlanResult | None:
        """The result once it is there (then the worker is free again), else None. Never blocks."""
        result = self._take(block=False)
        if result is not None:
            self._waiting = None
        return result

    def _take(self, block: bool, timeout: float = 0.0) -> PlanResult | None:
        if self._pending is not None:
            return self._pending if block else self._pop_pending()
        while self._waiting is not None:
            try:
                ident, result = self._results.get(block, timeout if block else None)
            except queue.Empty:
                return None
            if ident == -1:  # the process ended: the next submit starts another
                result = _failed("the planner process ended")
            elif ident != self._waiting:
                continue  # the result of a cancelled request
            if block:
                self._pending = cast(PlanResult, result)
                return self._pending
            return cast(PlanResult, result)
        return None

    def _pop_pending(self) -> PlanResult | None:
        result, self._pending = self._pending, None
        return result

    def wait(self, timeout: float = 60.0) -> PlanResult | None:
        """Block until the result is there (or ``timeout`` [s]); the next :meth:`poll` returns it.

        For lock-step tests and offline use only: the control loop never waits.
        """
        return self._take(block=True, timeout=timeout)

    def cancel(self) -> None:
        """Forget the request in flight (its result is dropped when it comes)."""
        self._waiting = None
        self._pending = None

    def close(self) -> None:
        """Stop the process (its input ends; killed if it is still there after a second)."""
        self._waiting = None
        self._pending = None
        proc, self._proc = self._proc, None
        if proc is None:
            return
        try:
            assert proc.stdin is not None
            proc.stdin.close()
            proc.wait(timeout=1.0)
        except (OSError, subprocess.TimeoutExpired):
            proc.kill()
            proc.wait()


def _failed(reason: str) -> PlanResult:
    return PlanResult(False, reason, np.zeros((0, 0)), np.zeros((0, 0, 3)), 0.0, 0.0, 0.0, 0, 0)


if __name__ == "__main__":  # python -m reldist_ros.core.planner FD: the worker, by hand
    signal.signal(signal.SIGINT, signal.SIG_IGN)
    signal.signal(signal.SIGTERM, signal.SIG_IGN)
    from reldist_ros.core import planner as _planner_module  # the classes the parent unpickles

    sys.exit(_planner_module.worker_main(int(sys.argv[1])))
