"""Compiled twins (numba) of the safety QP's inputs: its metric, its box, DAQP's arrays, the answer's check.

The references: qp.goal_point_metric (qp_inputs), core/limits.py's velocity_box and
track_into_box (motion_box: the velocities the next command may take, the QP's variable
box), qp.solve_step (qp_problem, qp_answer). test/core/test_kernels.py compares each with its
reference to round-off. Chosen by :func:`reldist_ros.core.safety.backend.backend`.
"""

from __future__ import annotations

import math

import numpy as np
import numpy.typing as npt

from reldist_ros.core.kernels import njit

FloatArray = npt.NDArray[np.float64]


@njit(cache=True, nogil=True)
def qp_inputs(
    hess: FloatArray,  # (nv, nv)
    point_jacobian: FloatArray,  # (G, 3, nv)
    weight: FloatArray,  # (G,)
    k: FloatArray,  # (G,)
    distance: FloatArray,  # (G,)
) -> FloatArray:
    """The safety QP's metric: H + the goal-point metric (qp.goal_point_metric)."""
    nv, ng = hess.shape[0], distance.shape[0]
    metric = np.zeros((nv, nv))
    for g in range(ng):
        slope = weight[g] * k[g] * math.exp(-k[g] * distance[g])
        for i in range(3):
            for a in range(nv):
                pa = point_jacobian[g, i, a] * slope
                if pa == 0.0:
                    continue
                for b in range(nv):
                    metric[a, b] += pa * (point_jacobian[g, i, b] * slope)
    for a in range(nv):
        for b in range(nv):
            metric[a, b] = hess[a, b] + metric[a, b]
    return metric


@njit(cache=True, nogil=True)
def qp_problem(
    metric: FloatArray,  # (nv, nv) the QP's metric (qp_inputs)
    start: FloatArray,  # (nv,) the task step in the box
    a: FloatArray,  # (m, nv) damper rows
    b: FloatArray,  # (m,)
    lo: FloatArray,  # (nv,)
    hi: FloatArray,
    hessian_floor: float,
    big: float,
) -> tuple[float, float, FloatArray, FloatArray, FloatArray, FloatArray, npt.NDArray[np.int32]]:
    """qp.solve_step's first DAQP problem: (worst, the box shortfall, H, f, upper, lower, sense).

    worst = max(b - a start) (<= 0: ``start`` meets every row, no QP); the box shortfall
    max(b - max over the box of a dq) (qp.box_shortfall: > 0, the QP is infeasible);
    H = metric + floor I, f = -H start, upper = (hi, big...), lower = (lo, b), sense 0.
    """
    nv, m = start.shape[0], b.shape[0]
    worst = -math.inf
    alone = -math.inf
    for r in range(m):
        s = 0.0
        best = 0.0
        for c in range(nv):
            s += a[r, c] * start[c]
            best += max(a[r, c] * lo[c], a[r, c] * hi[c])
        worst = max(worst, b[r] - s)
        alone = max(alone, b[r] - best)
    h = metric.copy()
    for i in range(nv):
        h[i, i] += hessian_floor
    f = np.empty(nv)
    for i in range(nv):
        s = 0.0
        for c in range(nv):
            s += h[i, c] * start[c]
        f[i] = -s
    upper, lower = np.empty(nv + m), np.empty(nv + m)
    for i in range(nv):
        upper[i], lower[i] = hi[i], lo[i]
    for r in range(m):
        upper[nv + r], lower[nv + r] = big, b[r]
    return worst, alone, h, f, upper, lower, np.zeros(nv + m, dtype=np.int32)


@njit(cache=True, nogil=True)
def qp_answer(
    x: FloatArray, lo: FloatArray, hi: FloatArray, a: FloatArray, b: FloatArray
) -> tuple[FloatArray, float, bool]:
    """(x clipped into the box, its largest row miss max(b - a dq), x finite): qp._in_box."""
    nv, m = x.shape[0], b.shape[0]
    dq = np.empty(nv)
    finite = True
    for i in range(nv):
        if not math.isfinite(x[i]):
            finite = False
        dq[i] = min(max(x[i], lo[i]), hi[i])
    worst = -math.inf
    for r in range(m):
        s = 0.0
        for c in range(nv):
            s += a[r, c] * dq[c]
        worst = max(worst, b[r] - s)
    return dq, worst, finite


@njit(cache=True, nogil=True)
def _accel_bound(v: float, dt: float, cap: float, j: float) -> float:
    """limits.accel_bound of one joint."""
    room = cap - v
    if room < 0.0:
        return room / dt
    return j * (math.sqrt(dt * dt + 2.0 * room / j) - dt)


@njit(cache=True, nogil=True)
def motion_box(
    q: FloatArray,  # (nv,) [rad]
    v: FloatArray,  # (nv,) [rad/s] the last command's velocity
    a: FloatArray,  # (nv,) [rad/s^2] ... and acceleration
    dt: float,  # [s] since the last command
    dt_pos: float,  # [s] the period the command is held for
    q_lower: FloatArray,
    q_upper: FloatArray,
    v_max: FloatArray,  # (nv,) scaled limits
    a_max: FloatArray,
    j_max: FloatArray,
    brake_fraction: float,
    target: FloatArray,  # (nv,) [rad/s] the task step
) -> tuple[FloatArray, FloatArray, FloatArray, float]:
    """limits.velocity_box and limits.track_into_box in one pass: (lo, hi, dq, fraction kept)."""
    nv = q.shape[0]
    lo, hi = np.empty(nv), np.empty(nv)
    for i in range(nv):
        am, jm = a_max[i], j_max[i]
        brake = brake_fraction * am
        cap_hi = min(v_max[i], math.sqrt(2.0 * brake * max(q_upper[i] - q[i], 0.0)))
        cap_lo = min(v_max[i], math.sqrt(2.0 * brake * max(q[i] - q_lower[i], 0.0)))
        a_hi_v = _accel_bound(v[i], dt, cap_hi, jm)
        a_lo_v = -_accel_bound(-v[i], dt, cap_lo, jm)
        a_hi = min(min(am, a[i] + jm * dt), a_hi_v)
        a_lo = max(max(-am, a[i] - jm * dt), a_lo_v)
        if a_lo > a_hi:
            a_hi = min(am, a_hi_v)
            a_lo = max(-am, a_lo_v)
        if a_lo > a_hi:
            a_lo = a_hi = max(a_hi_v, -am) if v[i] > 0.0 else min(a_lo_v, am)
        v_lo, v_hi = v[i] + a_lo * dt, v[i] + a_hi * dt
        p_hi = max((q_upper[i] - q[i]) / dt_pos, -v_max[i])
        p_lo = min((q_lower[i] - q[i]) / dt_pos, v_max[i])
        v_hi = min(max(v_hi, p_lo), p_hi)
        v_lo = max(min(v_lo, p_hi), p_lo)
        lo[i], hi[i] = min(v_lo, v_hi), v_hi
    dq = np.empty(nv)
    kept = 1.0
    free = blocked = False
    for i in range(nv):
        want = target[i] - v[i]
        if not abs(want) > 1e-12:
            continue
        root = j_max[i] * (math.sqrt(dt * dt + 2.0 * abs(want) / j_max[i]) - dt)
        acc = root if want > 0.0 else -root
        reach = min(max(v[i] + acc * dt, lo[i]), hi[i])
        fraction = (reach - v[i]) / want
        if fraction > 0.0:
            kept = min(kept, fraction)
            free = True
        elif not free:
            blocked = True
    if blocked and not free:
        kept = 0.0
    for i in range(nv):
        dq[i] = min(max(v[i] + kept * (target[i] - v[i]), lo[i]), hi[i])
    return lo, hi, dq, kept
