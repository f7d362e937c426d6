"""The safety layer's QP: the step nearest the task's that meets the damper rows and the box.

:func:`solve_step` finds the dq closest to the task step ``dq_task`` in the metric ``H`` of
the task (the controller passes the Hessian of its damped least-squares quadratic plus the
3-D motion of every goal point, :func:`goal_point_metric`, so that the task gives way as
little as it can)::

    min 0.5 (dq - dq_task)^T H (dq - dq_task)   s.t.  A dq >= b,  lo <= dq <= hi   (2)

The box holds the joint velocity limits and the position limits within one period. When no
dq meets every row (an obstacle faster than the arm can escape), the rows get slack variables
with a large penalty: the step then violates the dampers as little as the limits allow. If
the solver fails anyway, the fallback is the least-squares escape step (rows as equations,
scaled into the velocity limits and clipped into the box). Never NaN, always in the box.
:func:`solve_step_compiled` is the same first solve with its arrays built by the kernels of
:mod:`reldist_ros.core.safety.compiled_qp`.

Solver: DAQP (dual active set, dense; Arnstrom et al. 2022), picked by measurement among
quadprog, DAQP, ProxQP and OSQP on these problem sizes (nv 7 and 14, up to 40 rows).
"""

from __future__ import annotations

import math
from ctypes import c_int
from dataclasses import dataclass
from typing import cast

import daqp
import numpy as np
import numpy.typing as npt

from reldist_ros.core.edges import GoalEdges
from reldist_ros.core.safety import compiled_qp
from reldist_ros.core.safety.rows import DamperRows
from reldist_ros.core.space import SpaceEvaluation

FloatArray = npt.NDArray[np.float64]

SLACK_WEIGHT = 1e6  # penalty of a damper's slack [per (m/s)^2], relative to H (O(1))
HESSIAN_FLOOR = 1e-9  # added to H's diagonal: the QP needs it positive definite
FEASIBILITY_TOL = 1e-9  # [m/s] a row counts as met with this much violation (solver tolerance)
BIG = 1e30  # no upper bound (DAQP)
# [m/s] a row that no step in the box meets by more than this alone makes the QP infeasible
# for DAQP (primal tolerance 1e-6), which is then not called: the slack step follows at once.
# Measured (bench --dense, 400 spheres, a few of them inside the arm): every still step had
# such a row; skipping the failing solve took a few per cent off the step's p99 (DAQP finds
# the infeasibility fast), interleaved.
ALONE_INFEASIBLE = 1e-5
SLACK_ITERATIONS = 50  # finite Newton iterations of slack_step (a few in practice)
_C_INT = np.dtype(c_int)  # DAQP's constraint senses (converting the ctypes type costs ~3 us a call)


@dataclass(frozen=True)
class SafeStep:
    """What :func:`solve_step` did."""

    dq: FloatArray  # (nv,) [rad/s]
    status: str  # "task" (dq_task met every row), "qp", "slack" (infeasible), "escape" (solver failed)
    violation: float  # [m/s] largest damper violation of dq (<= tolerance unless slack/escape)
    rows: int = 0  # the damper rows the QP was given (a cloud's: those not implied, rows.binding_rows)


def goal_point_metric(ev: SpaceEvaluation, goals: GoalEdges, nv: int) -> FloatArray:
    """sum_g (dphi_g/dd)^2 P_g^T P_g (nv, nv): the 3-D motion of every goal point, weighted.

    Added to the Hessian for the QP's metric. A distance row u^T P_g alone leaves the
    goal point's sideways motion free to first order, and the QP would spend that first
    (measured: a 0.25 m/s push into the LWR forearm moved the pen tip up to 12 mm; with
    this metric 0.3 mm). compiled_qp.qp_inputs is the compiled twin (with the Hessian added).
    """
    goal = ev.goal
    if goal.size == 0 or goal.point_jacobian is None:
        return np.zeros((nv, nv))
    slope = goals.weight * goals.k * np.exp(-goals.k * goal.distance)  # (G,)
    pj = goal.point_jacobian * slope[:, None, None]  # (G, 3, nv)
    return np.einsum("gik,gil->kl", pj, pj)


def solve_step(
    hess: FloatArray,
    dq_task: FloatArray,
    rows: DamperRows,
    lo: FloatArray,
    hi: FloatArray,
    target: FloatArray | None = None,
) -> SafeStep:
    """The QP (2): dq closest to ``target`` in the metric ``hess`` that meets the rows and the box.

    ``dq_task`` must lie in the box [lo, hi] (the controller's step always does). Without a
    ``target`` it is the target too, and when it already meets every row it is the solution
    (no QP). ``target``: the step the task asks for before the box (the controller's
    unfiltered step): the QP chooses inside the box by the metric, so the goal points keep
    their motion where the box binds and the rows push (a QP is always solved).
    """
    nv = dq_task.shape[0]
    worst = rows.violation(dq_task)
    if target is None:
        if worst <= 0.0:
            return SafeStep(dq_task, "task", worst, rows.size)
        target = dq_task
    h = hess.copy()
    h.flat[:: nv + 1] += HESSIAN_FLOOR
    f = -(h @ target)
    if box_shortfall(rows, lo, hi) > ALONE_INFEASIBLE:
        return fallback_step(h, f, rows, lo, hi, dq_task)
    a = np.ascontiguousarray(rows.a)
    m = rows.size
    sense = np.zeros(nv + m, dtype=_C_INT)
    x, _, flag, _ = daqp.solve(
        h, f, a, np.concatenate((hi, np.full(m, BIG))), np.concatenate((lo, rows.b)), sense
    )
    if flag >= 1 and np.all(np.isfinite(x)):
        return _in_box(x, lo, hi, rows, "qp")
    return fallback_step(h, f, rows, lo, hi, dq_task)


def box_shortfall(rows: DamperRows, lo: FloatArray, hi: FloatArray) -> float:
    """The rows' largest shortfall on the box: max_r (b_r - max_{lo <= dq <= hi} a_r dq) [m/s].

    > 0: that row alone is met by no step in the box, so the QP (2) is infeasible (-inf
    without rows).
    """
    if rows.size == 0:
        return -math.inf
    best = np.maximum(rows.a * lo, rows.a * hi).sum(axis=1)  # (m,) each row's best in the box
    return float(np.max(rows.b - best))


def fallback_step(
    h: FloatArray, f: FloatArray, rows: DamperRows, lo: FloatArray, hi: FloatArray, start: FloatArray
) -> SafeStep:
    """The step when the QP (2) failed (infeasible rows): the slack QP's, else the escape step.

    ``h``, ``f``: the QP's objective ½ dqᵀ h dq + fᵀ dq; ``start``: the task step in the box.
    """
    slack = slack_step(h, f, rows, lo, hi, start)
    if slack is not None:
        return _in_box(slack, lo, hi, rows, "slack")
    return _in_box(escape_step(rows, lo, hi), lo, hi, rows, "escape")


def solve_step_compiled(
    metric: FloatArray,
    start: FloatArray,
    rows: DamperRows,
    lo: FloatArray,
    hi: FloatArray,
    target: FloatArray | None = None,
) -> SafeStep:
    """solve_step with its arrays built and checked by kernels (the same DAQP problem).

    The first solve only; an infeasible or failed one goes to fallback_step (slack, escape),
    as does a problem with a row no step in the box meets (box_shortfall), without the solve.
    """
    a = np.ascontiguousarray(rows.a)
    aim = start if target is None else np.ascontiguousarray(target)
    worst, alone, h, f, upper, lower, sense = compiled_qp.qp_problem(
        metric, aim, a, rows.b, lo, hi, HESSIAN_FLOOR, BIG
    )
    if target is None and worst <= 0.0:
        return SafeStep(start, "task", worst, rows.size)
    if alone <= ALONE_INFEASIBLE:
        x, _, flag, _ = daqp.solve(h, f, a, upper, lower, sense)
        if flag >= 1:
            dq, violation, finite = compiled_qp.qp_answer(x, lo, hi, a, rows.b)
            if finite:
                return SafeStep(dq, "qp", violation, rows.size)
    # (the same QP again would fail the same way; h and f as solve_step makes them, to the last bit)
    h = metric.copy()
    h.flat[:: h.shape[0] + 1] += HESSIAN_FLOOR
    return fallback_step(h, -(h @ aim), rows, lo, hi, start)


def slack_objective(h: FloatArray, f: FloatArray, rows: DamperRows, dq: FloatArray) -> float:
    """½ dqᵀ h dq + fᵀ dq + SLACK_WEIGHT/2 |max(b - A dq, 0)|²: the slack QP at its best slacks."""
    short = np.maximum(rows.b - rows.a @ dq, 0.0)
    return float(0.5 * dq @ h @ dq + f @ dq + 0.5 * SLACK_WEIGHT * short @ short)


def slack_step(
    h: FloatArray, f: FloatArray, rows: DamperRows, lo: FloatArray, hi: FloatArray, start: FloatArray
) -> FloatArray | None:
    """The infeasible rows' fallback: the slack QP with its slacks eliminated.

    The slack QP — a slack s_i >= 0 per row, A dq + s >= b, penalty SLACK_WEIGHT |s|² / 2 —
    has nv + m variables and 2m + nv constraints; a cloud of a few hundred spheres around the
    arm made it a dense QP of ~900 variables (seconds per step, 3.4 s measured). At its optimum
    s = max(b - A dq, 0), so it is the box-constrained minimum over dq alone of the convex,
    piecewise quadratic :func:`slack_objective`, found here by the finite Newton method with
    Armijo steps (Mangasarian 2002, for the same objective in L2 SVMs): each iteration a box QP
    in nv variables on the rows short at the current dq. It ends when the rows short at the
    model's minimum are the rows the model was built on (then that minimum is the optimum).
    None if it does not converge in SLACK_ITERATIONS or the solver fails.
    """
    a, b = rows.a, rows.b
    nv = h.shape[0]
    none = np.zeros((0, nv))
    no_sense = np.zeros(nv, dtype=_C_INT)
    dq = np.minimum(np.maximum(start, lo), hi)
    value = slack_objective(h, f, rows, dq)
    for _ in range(SLACK_ITERATIONS):
        short = b - a @ dq > 0.0
        a_s = a[short]
        model_h = h + SLACK_WEIGHT * (a_s.T @ a_s)
        model_f = f - SLACK_WEIGHT * (a_s.T @ b[short])
        y, _, flag, _ = daqp.solve(model_h, model_f, none, hi.copy(), lo.copy(), no_sense)
        if flag < 1 or not np.all(np.isfinite(y)):
            return None
        y = np.minimum(np.maximum(y, lo), hi)
        if np.array_equal(b - a @ y > 0.0, short):
            return cast(FloatArray, y)  # the model is the objective around y: optimal
        step = y - dq
        gradient = h @ dq + f - SLACK_WEIGHT * (a_s.T @ (b[short] - a_s @ dq))
        slope = float(gradient @ step)  # < 0: y is the model's minimum, the model is exact at dq
        t = 1.0
        while t > 1e-12:
            trial = dq + t * step
            trial_value = slack_objective(h, f, rows, trial)
            if trial_value <= value + 1e-4 * t * slope:
                break
            t *= 0.5
        else:
            return cast(FloatArray, dq)  # no descent left: dq is optimal to round-off
        dq, value = trial, trial_value
    return None


def escape_step(rows: DamperRows, lo: FloatArray, hi: FloatArray) -> FloatArray:
    """The least-squares dq with A dq = max(b, 0), scaled into the box's velocities.

    The defined fallback when the QP solver fails: every near pair moves apart as fast as
    its row asks (damped pseudo-inverse), one factor for all joints keeps the direction.
    """
    a = rows.a
    target = np.maximum(rows.b, 0.0)
    dq = a.T @ np.linalg.solve(a @ a.T + 1e-6 * np.eye(rows.size), target)
    if not np.all(np.isfinite(dq)):
        return np.clip(np.zeros_like(lo), lo, hi)
    reach = np.where(dq > 0, hi, -lo)  # the box's room in the direction of each joint
    with np.errstate(divide="ignore", invalid="ignore"):
        ratio = np.where(reach > 0, np.abs(dq) / reach, np.where(dq != 0, np.inf, 0.0))
    worst = float(ratio.max(initial=0.0))
    if worst > 1.0:
        dq = dq / worst if np.isfinite(worst) else np.zeros_like(dq)
    return dq


def _in_box(dq: FloatArray, lo: FloatArray, hi: FloatArray, rows: DamperRows, status: str) -> SafeStep:
    """``dq`` clipped into the box (a no-op beyond the solver's tolerance)."""
    dq = np.minimum(np.maximum(dq, lo), hi)
    return SafeStep(dq, status, rows.violation(dq), rows.size)
