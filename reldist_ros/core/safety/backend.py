"""The safety layer's two implementations, and the one place that chooses between them.

:class:`NumpyBackend` runs the references (rows.py, pinch.py, qp.py, core/limits.py);
:class:`CompiledBackend` their numba twins (compiled_rows.py, compiled_qp.py), the same
figures to round-off (test/core/test_kernels.py). :func:`backend` picks one from
``kernels.ACTIVE`` at every call, so that ``kernels.using`` takes effect at once.

``pinch``: whether the rows include the pinch rows (pinch.pinch_rows). Off is the
counterfactual of the pinch tests, which swap the backends in :data:`BACKENDS` for ones
without them.
"""

from __future__ import annotations

from dataclasses import dataclass, replace
from typing import NamedTuple, Protocol

import numpy as np
import numpy.typing as npt

from reldist_ros.core import kernels, limits
from reldist_ros.core.edges import EPS_DISTANCE, GoalEdges
from reldist_ros.core.robot import PointState
from reldist_ros.core.safety import compiled_qp, compiled_rows, qp
from reldist_ros.core.safety.pinch import PINCH_HORIZON, PINCH_OFFSET, PINCH_PAIRS, PINCH_SIDE_TOL, pinch_rows
from reldist_ros.core.safety.qp import SafeStep
from reldist_ros.core.safety.rows import (
    BINDING_COMPARE,
    BINDING_TOL,
    BRAKE_FRACTION,
    KIND_OBSTACLE_PAIR,
    ROW_FLOOR,
    DamperRows,
    SafetyParams,
    binding_rows,
    braking_rows,
    obstacle_rows,
    self_rows,
    stack_rows,
    take_rows,
)
from reldist_ros.core.space import SpaceEvaluation

FloatArray = npt.NDArray[np.float64]
IntArray = npt.NDArray[np.intp]
_NO_GOALS3 = np.zeros((0, 3, 1))  # kernel arguments that are not read


class DamperScene(NamedTuple):
    """What the rows of one state are made of (the obstacles possibly the prefilter's subset).

    A NamedTuple, not a frozen dataclass: one is made every step, and a frozen dataclass's
    twelve ``object.__setattr__`` calls cost 1.0 us where this costs 0.3 us.
    """

    state: PointState
    points: IntArray  # (Mc,) collision points
    point_radii: FloatArray  # (Mc,) [m]
    centres: FloatArray  # (E, 3) [m]
    radii: FloatArray  # (E,) [m]
    velocities: FloatArray | None  # (E, 3) [m/s], None: all still
    near: IntArray | None  # (E,) slot in the obstacle set of each obstacle; None: the set itself
    small: bool  # a small scene (not prefiltered): pinch rows are made
    self_first: IntArray  # (P,) robot-robot pairs
    self_second: IntArray  # (P,)
    all_radii: FloatArray  # (M,) [m] every robot point's radius
    v_max: FloatArray  # (nv,) [rad/s] scaled velocity limits (the pinch rows' joint speeds)


class SafetyBackend(Protocol):
    """One implementation of the safety layer's arithmetic."""

    @property
    def whole_set_if_all_near(self) -> bool:
        """A prefiltered scene in which every obstacle is near is made from the set's own arrays."""

    def damper_rows(self, scene: DamperScene, params: SafetyParams) -> DamperRows:
        """The rows (1) of the scene: obstacle pairs, pinches (small scenes), robot-robot pairs."""

    def brake(self, rows: DamperRows, a_max: FloatArray, damper: float) -> DamperRows:
        """rows.braking_rows (the compiled one in place)."""

    def binding(self, rows: DamperRows, lo: FloatArray, hi: FloatArray) -> DamperRows:
        """rows.binding_rows: the rows not implied on the box [lo, hi] by a kept one."""

    def metric(self, hess: FloatArray, ev: SpaceEvaluation, goals: GoalEdges) -> FloatArray:
        """The QP's metric: the task's Hessian plus qp.goal_point_metric."""

    def solve(
        self,
        metric: FloatArray,
        start: FloatArray,
        rows: DamperRows,
        lo: FloatArray,
        hi: FloatArray,
        target: FloatArray | None = None,
    ) -> SafeStep:
        """qp.solve_step."""

    def motion_box(
        self,
        q: FloatArray,
        v: FloatArray,
        a: FloatArray,
        since: float,
        dt: float,
        q_lower: FloatArray,
        q_upper: FloatArray,
        v_max: FloatArray,
        a_max: FloatArray,
        j_max: FloatArray,
        target: FloatArray,
    ) -> tuple[FloatArray, FloatArray, FloatArray, float]:
        """(lo, hi, the velocity towards ``target`` in [lo, hi], the fraction kept): core/limits.py."""


@dataclass(frozen=True)
class NumpyBackend:
    """The references."""

    pinch: bool = True  # make the pinch rows
    whole_set_if_all_near: bool = False

    def damper_rows(self, scene: DamperScene, params: SafetyParams) -> DamperRows:
        """rows.obstacle_rows, pinch.pinch_rows (small scenes), rows.self_rows, stacked."""
        s = scene
        rows = obstacle_rows(s.state, s.points, s.point_radii, s.centres, s.radii, s.velocities, params)
        if self.pinch and s.centres.shape[0] > 1 and s.small:
            gaps = pinch_rows(
                s.state, s.points, s.point_radii, s.centres, s.radii, s.velocities, s.v_max, params
            )
            rows = stack_rows(rows, gaps)
        if s.near is not None and rows.size:  # back to slots of the obstacle set
            rows = replace(rows, second=s.near[rows.second])
        if s.self_first.shape[0]:
            rows = stack_rows(rows, self_rows(s.state, s.self_first, s.self_second, s.all_radii, params))
        return rows

    def brake(self, rows: DamperRows, a_max: FloatArray, damper: float) -> DamperRows:
        """rows.braking_rows."""
        return braking_rows(rows, a_max, damper)

    def binding(self, rows: DamperRows, lo: FloatArray, hi: FloatArray) -> DamperRows:
        """rows.binding_rows."""
        return take_rows(rows, binding_rows(rows, lo, hi))

    def metric(self, hess: FloatArray, ev: SpaceEvaluation, goals: GoalEdges) -> FloatArray:
        """H + qp.goal_point_metric."""
        return hess + qp.goal_point_metric(ev, goals, hess.shape[0])

    def solve(
        self,
        metric: FloatArray,
        start: FloatArray,
        rows: DamperRows,
        lo: FloatArray,
        hi: FloatArray,
        target: FloatArray | None = None,
    ) -> SafeStep:
        """qp.solve_step."""
        return qp.solve_step(metric, start, rows, lo, hi, target)

    def motion_box(
        self,
        q: FloatArray,
        v: FloatArray,
        a: FloatArray,
        since: float,
        dt: float,
        q_lower: FloatArray,
        q_upper: FloatArray,
        v_max: FloatArray,
        a_max: FloatArray,
        j_max: FloatArray,
        target: FloatArray,
    ) -> tuple[FloatArray, FloatArray, FloatArray, float]:
        """limits.velocity_box, then limits.track_into_box."""
        lo, hi = limits.velocity_box(q, v, a, since, dt, q_lower, q_upper, v_max, a_max, j_max)
        dq, factor = limits.track_into_box(v, target, since, j_max, lo, hi)
        return lo, hi, dq, factor


@dataclass(frozen=True)
class CompiledBackend:
    """The numba twins."""

    pinch: bool = True  # make the pinch rows
    # (the set's arrays are read-only views: one compiled variant for every scene)
    whole_set_if_all_near: bool = True

    def damper_rows(self, scene: DamperScene, params: SafetyParams) -> DamperRows:
        """compiled_rows.damper_rows: obstacle_rows, pinch_rows and self_rows in one pass."""
        s, sp = scene, params
        if s.near is not None:  # read-only like the obstacle set's own views: one compiled variant
            for x in (s.centres, s.radii, s.velocities):
                if x is not None:
                    x.flags.writeable = False
        pinch = self.pinch and s.centres.shape[0] > 1 and s.small  # small scenes only (see pinch_rows)
        a, b, d, margin, kind, one, two = compiled_rows.damper_rows(
            s.state.positions, s.state.jacobians, s.points, s.point_radii, s.centres, s.radii,
            s.velocities if s.velocities is not None else s.centres, s.velocities is not None,
            s.self_first, s.self_second, s.all_radii, sp.distance, sp.influence, sp.damper, sp.speed_time,
            sp.self_distance, EPS_DISTANCE, ROW_FLOOR, pinch, s.v_max, PINCH_HORIZON, PINCH_PAIRS,
            PINCH_OFFSET, PINCH_SIDE_TOL,
        )  # fmt: skip
        if s.near is not None and b.shape[0]:  # back to slots of the obstacle set
            obstacle = kind == KIND_OBSTACLE_PAIR
            two[obstacle] = s.near[two[obstacle]]
        return DamperRows(a, b, d, margin, kind, one, two)

    def brake(self, rows: DamperRows, a_max: FloatArray, damper: float) -> DamperRows:
        """compiled_rows.braking_rows: the bounds tightened in place."""
        compiled_rows.braking_rows(rows.a, rows.b, rows.distance, rows.margin, a_max, damper, BRAKE_FRACTION)
        return rows

    def binding(self, rows: DamperRows, lo: FloatArray, hi: FloatArray) -> DamperRows:
        """compiled_rows.binding_rows."""
        keep = compiled_rows.binding_rows(rows.a, rows.b, rows.first, lo, hi, BINDING_COMPARE, BINDING_TOL)
        return rows if keep.shape[0] == rows.size else take_rows(rows, keep)

    def metric(self, hess: FloatArray, ev: SpaceEvaluation, goals: GoalEdges) -> FloatArray:
        """compiled_qp.qp_inputs."""
        goal = ev.goal
        pj = goal.point_jacobian if goal.point_jacobian is not None else _NO_GOALS3[:, :, :0]
        return compiled_qp.qp_inputs(hess, pj, goals.weight, goals.k, goal.distance)

    def solve(
        self,
        metric: FloatArray,
        start: FloatArray,
        rows: DamperRows,
        lo: FloatArray,
        hi: FloatArray,
        target: FloatArray | None = None,
    ) -> SafeStep:
        """qp.solve_step_compiled."""
        return qp.solve_step_compiled(metric, start, rows, lo, hi, target)

    def motion_box(
        self,
        q: FloatArray,
        v: FloatArray,
        a: FloatArray,
        since: float,
        dt: float,
        q_lower: FloatArray,
        q_upper: FloatArray,
        v_max: FloatArray,
        a_max: FloatArray,
        j_max: FloatArray,
        target: FloatArray,
    ) -> tuple[FloatArray, FloatArray, FloatArray, float]:
        """compiled_qp.motion_box."""
        return compiled_qp.motion_box(
            q, v, a, since, dt, q_lower, q_upper, v_max, a_max, j_max, limits.BRAKE_FRACTION,
            np.ascontiguousarray(target),
        )  # fmt: skip


BACKENDS: dict[str, SafetyBackend] = {"numpy": NumpyBackend(), "numba": CompiledBackend()}


def backend() -> SafetyBackend:
    """The safety layer's implementation in use: the one place that reads ``kernels.ACTIVE`` for it."""
    return BACKENDS["numba" if kernels.ACTIVE.numba else "numpy"]
