"""The safety layer: velocity-damper constraints on the step, solved as a small QP.

Obstacle edges in the cost (Eq. 18) trade clearance for the task: the step is a compromise
between goal and obstacle rows. Here clearance is never traded. Each near pair, a collision
sphere j and an obstacle sphere e (or two collision spheres of different arms) at surface
distance ``d < d_i``, becomes one inequality on the joint velocity dq (the velocity damper of
Faverjon and Tournassoud, as in Kanoun et al.)::

    d_dot = n^T (J_j dq - v_e) >= -xi (d - d_s)                                    (1)

with ``n`` the unit vector from the obstacle centre to the point, ``v_e`` the obstacle
velocity (0 if unknown) and ``J_j`` the point's position Jacobian: the distance may shrink
at most at the rate ``xi`` times its excess over the safety distance ``d_s``, so it never
goes below ``d_s`` (exactly so in continuous time). For a robot-robot pair (a, b) the row is
``n^T (J_a - J_b)`` with ``n`` from b to a, and no velocity term.

Two obstacles closing on one point from opposite sides (a pinch) cannot both be met by
motion along their normals, and to first order a motion across the gap changes neither
distance: :func:`pinch_rows` adds a row (1) on the hull of the pair (the segment between
their centres, swept by the spheres), whose normal points out of the gap.

The margins grow with the speed at which the obstacle approaches the point,
``s = max(0, n^T v_e)`` (the paper, after Eq. 18: "these distances may vary based on ...
their velocities"): ``d_s + tau s`` and ``d_i + tau s``. A slow hand gets the small margin,
a fast one an early reaction.

:func:`solve_step` finds the dq closest to the task step ``dq_task`` in the metric ``H`` of
the task (the controller passes the Hessian of its damped least-squares quadratic plus the
3-D motion of every goal point, so that the task gives way as little as it can)::

    min 0.5 (dq - dq_task)^T H (dq - dq_task)   s.t.  A dq >= b,  lo <= dq <= hi   (2)

The box holds the joint velocity limits and the position limits within one period. When no
dq meets every row (an obstacle faster than the arm can escape), the rows get slack variables
with a large penalty: the step then violates the dampers as little as the limits allow. If
the solver fails anyway, the fallback is the least-squares escape step (rows as equations,
scaled into the velocity limits and clipped into the box). Never NaN, always in the box.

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

from reldist_ros.core.edges import EPS_DISTANCE
from reldist_ros.core.robot import PointState

FloatArray = npt.NDArray[np.float64]
IntArray = npt.NDArray[np.intp]

KIND_OBSTACLE_PAIR = 0
KIND_SELF_PAIR = 1
KIND_PINCH = 2  # the gap between two obstacles closing on one point (see pinch_rows)
PINCH_OFFSET = 1e-3  # [m] a point nearer a pinch's segment than this is on it
PINCH_HORIZON = 0.5  # [s] pinch look-ahead: obstacles this far ahead at their speed count; cap of T_out
PINCH_SIDE_TOL = 1e-12  # [m] a point this near a pinch's segment is on it to round-off
PINCH_PAIRS = 4  # at most this many obstacle pairs per point get a pinch row (nearest first)
SLACK_WEIGHT = 1e6  # penalty of a damper's slack [per (m/s)^2], relative to H (O(1))
HESSIAN_FLOOR = 1e-9  # added to H's diagonal: the QP needs it positive definite
FEASIBILITY_TOL = 1e-9  # [m/s] a row counts as met with this much violation (solver tolerance)
# [m/rad] rows this small are left out: no joint moves that pair's distance (points on a
# fixed link or on the only joint axis that moves them), so no dq can meet or miss them.
ROW_FLOOR = 1e-9
BIG = 1e30  # no upper bound (DAQP)
SLACK_ITERATIONS = 50  # finite Newton iterations of slack_step (a few in practice)
# braking_rows: a pair's gap may close only as fast as this fraction of the arm's largest
# deceleration of it can still stop before d_s (the rest: jerk ramps, the other rows, the task).
BRAKE_FRACTION = 0.5
_C_INT = np.dtype(c_int)  # DAQP's constraint senses (converting the ctypes type costs ~3 us a call)


@dataclass(frozen=True)
class SafetyParams:
    """The velocity damper of (1); every distance in metres.

    ``distance`` (d_s, > 0 typically 0.02): the clearance kept; ``influence`` (d_i >
    distance, 0.1-0.15): pairs closer than this are constrained; ``damper`` (xi [1/s], > 0):
    how fast the excess clearance may be used up; ``speed_time`` (tau [s], >= 0): both
    margins grow by tau times the approach speed [m/s]; ``self_distance`` [m]: d_s of
    robot-robot pairs (they have no velocity term).
    """

    distance: float = 0.02
    influence: float = 0.12
    damper: float = 10.0
    speed_time: float = 0.05
    self_distance: float = 0.02


@dataclass(frozen=True)
class DamperRows:
    """The constraints ``A dq >= b`` of the near pairs at one state (m rows)."""

    a: FloatArray  # (m, nv) [m/rad] n^T J of each pair
    b: FloatArray  # (m,) [m/s] lower bound of n^T J dq
    distance: FloatArray  # (m,) [m] surface distance d of each pair
    margin: FloatArray  # (m,) [m] the safety distance d_s (+ tau s) of each pair
    kind: IntArray  # (m,) KIND_OBSTACLE_PAIR or KIND_SELF_PAIR
    first: IntArray  # (m,) robot point (obstacle pairs) or point a (self pairs)
    second: IntArray  # (m,) obstacle slot (obstacle pairs) or point b (self pairs)

    @property
    def size(self) -> int:
        """Number of rows m."""
        return int(self.b.shape[0])

    def violation(self, dq: FloatArray) -> float:
        """Largest amount [m/s] by which ``dq`` misses a row (<= 0: every row is met)."""
        if self.b.shape[0] == 0:
            return -math.inf
        return float(np.subtract(self.b, self.a @ dq).max())


def empty_rows(nv: int) -> DamperRows:
    """No constraint."""
    z, i = np.zeros(0), np.zeros(0, dtype=np.intp)
    return DamperRows(np.zeros((0, nv)), z, z, z, i, i, i)


def obstacle_rows(
    state: PointState,
    points: IntArray,
    point_radii: FloatArray,
    centres: FloatArray,
    radii: FloatArray,
    velocities: FloatArray | None,
    params: SafetyParams,
) -> DamperRows:
    """Rows (1) of the (collision point, obstacle) pairs inside their influence distance.

    ``points`` (Mc,) robot point indices with radii ``point_radii`` (Mc,) [m]; ``centres``
    (E, 3) [m], ``radii`` (E,) [m] and ``velocities`` (E, 3) [m/s] (None: all still).
    """
    nv = state.jacobians.shape[2]
    if centres.shape[0] == 0 or points.shape[0] == 0:
        return empty_rows(nv)
    diff = state.positions[points][:, None, :] - centres  # (Mc, E, 3) obstacle -> point
    centre_dist = np.sqrt(np.einsum("mei,mei->me", diff, diff))
    surface = centre_dist - point_radii[:, None] - radii  # (Mc, E)
    unit = diff / np.maximum(centre_dist, EPS_DISTANCE)[:, :, None]
    if velocities is None:
        approach = np.zeros_like(surface)
    else:  # n^T v_e > 0: the obstacle moves towards the point
        approach = np.maximum(np.einsum("mei,ei->me", unit, velocities), 0.0)
    grow = params.speed_time * approach
    jj, ee = np.nonzero(surface < params.influence + grow)
    if jj.shape[0] == 0:
        return empty_rows(nv)
    n = unit[jj, ee]  # (m, 3)
    a = np.einsum("mi,mik->mk", n, state.jacobians[points[jj]])
    d = surface[jj, ee]
    margin = params.distance + grow[jj, ee]
    v_along = np.zeros(jj.shape[0]) if velocities is None else np.einsum("mi,mi->m", n, velocities[ee])
    b = v_along - params.damper * (d - margin)  # n^T J dq >= n^T v_e - xi (d - d_s)
    kind = np.full(jj.shape[0], KIND_OBSTACLE_PAIR, dtype=np.intp)
    return _controllable(DamperRows(a, b, d, margin, kind, points[jj].astype(np.intp), ee.astype(np.intp)))


def self_rows(
    state: PointState,
    first: IntArray,
    second: IntArray,
    radii: FloatArray,
    params: SafetyParams,
) -> DamperRows:
    """Rows (1) of the robot-robot pairs (first[i], second[i]) inside the influence distance.

    ``radii`` (M,) [m] are every robot point's radius; the row is n^T (J_a - J_b) with n
    from b to a, and d_s is ``params.self_distance``.
    """
    nv = state.jacobians.shape[2]
    if first.shape[0] == 0:
        return empty_rows(nv)
    pos = state.positions
    diff = pos[first] - pos[second]
    centre_dist = np.sqrt(np.einsum("pi,pi->p", diff, diff))
    surface = centre_dist - radii[first] - radii[second]
    near = np.nonzero(surface < params.influence)[0]
    if near.shape[0] == 0:
        return empty_rows(nv)
    a_idx, b_idx = first[near], second[near]
    n = diff[near] / np.maximum(centre_dist[near], EPS_DISTANCE)[:, None]
    jac = state.jacobians
    a = np.einsum("pi,pik->pk", n, jac[a_idx]) - np.einsum("pi,pik->pk", n, jac[b_idx])
    d = surface[near]
    margin = np.full(near.shape[0], params.self_distance)
    b = -params.damper * (d - margin)
    kind = np.full(near.shape[0], KIND_SELF_PAIR, dtype=np.intp)
    return _controllable(DamperRows(a, b, d, margin, kind, a_idx, b_idx))


def pinch_rows(
    state: PointState,
    points: IntArray,
    point_radii: FloatArray,
    centres: FloatArray,
    radii: FloatArray,
    velocities: FloatArray | None,
    v_max: FloatArray,
    params: SafetyParams,
) -> DamperRows:
    """Rows (1) of the gaps between two obstacles that close on a point lying between them.

    Two obstacles on opposite sides of a point ask it, by their rows (1), to move away from
    both at once; when the gap between them closes faster than the dampers allow, no motion
    along their normals meets both, and to first order a motion across the gap changes
    neither distance: nothing asks for the only escape, out of the gap (measured: Baxter's
    upper arm pinched at 0.75 and 1 m/s stayed between the hands until they met it). So the
    pair's hull, the segment c1 c2 swept by the spheres, gets a row of its own, with the
    surface distance ``|p - f| - r_j - r(f)`` from the point p to its foot f on the segment
    and the normal from f to p (across the gap; on the segment itself, the direction across
    it in which the point moves fastest: the top singular vector of (I - u u^T) J_j diag(v_max)).

    The pairs are two obstacles on opposite sides of the point (n1 . n2 < 0; at most
    PINCH_PAIRS per point, nearest first) that are inside the influence distance or would
    be within PINCH_HORIZON at their approach speed (``d - s T < d_i``: an escape across a
    gap takes longer than one away from a single hand, so it starts earlier). The hull
    replaces nothing (the pair's own rows stay) and is a constraint only while the gap
    would close on the point before it could get out::

        g - 2 (r_j + d_s) < w (T_out + 1 / xi),    T_out = (r_j + r + d_s - |p - f|)+ / s_j

    with g the gap between the spheres' surfaces, w > 0 its closing speed, s_j the point's
    top speed across the gap (the singular value above) [m/s], T_out at most PINCH_HORIZON;
    and only while f lies inside the segment and the hull is nearer than d_i (+ tau s).
    The controller adds them in small scenes only (at most PREFILTER_MIN_OBSTACLES
    obstacles: hands; the cost grows with the square of the obstacles near a point, and
    in a cloud the hull of two neighbouring spheres is mostly the cloud itself).
    ``points`` (Mc,) robot point indices with radii ``point_radii`` (Mc,) [m]; ``v_max``
    (nv,) [rad/s]; obstacles without velocities (None) are still, so a pinch is then the
    point not fitting between them. kernels.damper_rows is the compiled twin (the same rows,
    test_kernels compares them).
    """
    nv = state.jacobians.shape[2]
    e = centres.shape[0]
    if e < 2 or points.shape[0] == 0:
        return empty_rows(nv)
    vel = np.zeros_like(centres) if velocities is None else velocities
    pos = state.positions[points]  # (Mc, 3)
    diff = pos[:, None, :] - centres  # (Mc, E, 3) obstacle -> point
    centre_dist = np.sqrt(np.einsum("mei,mei->me", diff, diff))
    units = diff / np.maximum(centre_dist, EPS_DISTANCE)[:, :, None]
    approach = np.maximum(np.einsum("mei,ei->me", units, vel), 0.0)
    surface_all = centre_dist - point_radii[:, None] - radii  # (Mc, E)
    reach = surface_all - PINCH_HORIZON * approach < params.influence  # (Mc, E) candidates
    if np.count_nonzero(reach.sum(axis=1) >= 2) == 0:
        return empty_rows(nv)
    i1, i2 = np.triu_indices(e, 1)  # (Q,) every pair of obstacles
    seg = centres[i2] - centres[i1]  # (Q, 3)
    length2 = np.maximum(np.einsum("qi,qi->q", seg, seg), EPS_DISTANCE**2)
    frac = np.einsum("qmi,qi->qm", pos[None] - centres[i1][:, None], seg) / length2[:, None]  # (Q, Mc)
    opposite = np.einsum("mqi,mqi->mq", units[:, i1], units[:, i2]) < 0.0  # (Mc, Q)
    cand = (reach[:, i1] & reach[:, i2] & opposite).T & (frac > 0.0) & (frac < 1.0)
    qq, kk = np.nonzero(cand)  # (K,) pair, point
    if qq.shape[0] == 0:
        return empty_rows(nv)
    a1, a2, f = i1[qq], i2[qq], frac[qq, kk]
    length = np.sqrt(length2[qq])
    u = seg[qq] / length[:, None]  # (K, 3) along the gap
    off = pos[kk] - (centres[a1] + f[:, None] * seg[qq])  # (K, 3) foot -> point
    dist = np.sqrt(np.einsum("ki,ki->k", off, off))
    r_hull = radii[a1] + f * (radii[a2] - radii[a1])
    r_j = point_radii[kk]
    surface = dist - r_j - r_hull
    gap = length - radii[a1] - radii[a2]
    closing = np.maximum(0.0, -np.einsum("ki,ki->k", vel[a2] - vel[a1], u))  # [m/s] the gap shrinks
    v_foot = vel[a1] + f[:, None] * (vel[a2] - vel[a1])
    # Candidates that cannot pass the two tests below go first (there t_out <= PINCH_HORIZON and
    # grow <= tau |v_foot|): the Jacobian products and eigen-decompositions are most of the cost,
    # and most candidates (hands that move together, wide gaps) fail here.
    maybe = np.flatnonzero(
        (gap - 2.0 * (r_j + params.distance) < closing * (PINCH_HORIZON + 1.0 / params.damper) + 1e-12)
        & (
            surface
            < params.influence + params.speed_time * np.sqrt(np.einsum("ki,ki->k", v_foot, v_foot)) + 1e-12
        )
    )
    if maybe.shape[0] == 0:
        return empty_rows(nv)
    if maybe.shape[0] < qq.shape[0]:
        qq, kk, a1, a2, f, u, off, dist = (
            qq[maybe],
            kk[maybe],
            a1[maybe],
            a2[maybe],
            f[maybe],
            u[maybe],
            off[maybe],
            dist[maybe],
        )
        r_hull, r_j, surface, gap = r_hull[maybe], r_j[maybe], surface[maybe], gap[maybe]
        closing, v_foot = closing[maybe], v_foot[maybe]
    jac = state.jacobians[points[kk]]  # (K, 3, nv)
    across = (jac - u[:, :, None] * np.einsum("ki,kin->kn", u, jac)[:, None, :]) * v_max  # (K, 3, nv)
    w, vecs = np.linalg.eigh(np.einsum("kin,kjn->kij", across, across))  # ascending
    speed = np.sqrt(np.maximum(w[:, -1], 0.0))  # [m/s] top speed across the gap
    t_out = np.minimum(
        PINCH_HORIZON, np.maximum(0.0, r_j + r_hull + params.distance - dist) / np.maximum(speed, ROW_FLOOR)
    )
    caught = (speed > ROW_FLOOR) & (
        gap - 2.0 * (r_j + params.distance) < closing * (t_out + 1.0 / params.damper)
    )
    top = vecs[:, :, -1]  # (K, 3) the direction across the gap the point moves fastest in
    # Towards the point's side; exactly on the segment (|off . top| at round-off) the sign of an
    # eigenvector is the solver's, so there the largest component of top is made positive.
    side = np.einsum("ki,ki->k", off, top)
    big = np.take_along_axis(top, np.abs(top).argmax(axis=1)[:, None], axis=1)[:, 0]
    top = np.where(np.where(np.abs(side) > PINCH_SIDE_TOL, side, big)[:, None] >= 0.0, top, -top)
    normal = np.where((dist > PINCH_OFFSET)[:, None], off / np.maximum(dist, EPS_DISTANCE)[:, None], top)
    v_along = np.einsum("ki,ki->k", normal, v_foot)
    grow = params.speed_time * np.maximum(0.0, v_along)
    keep = np.flatnonzero(caught & (surface < params.influence + grow))
    if keep.shape[0] == 0:
        return empty_rows(nv)
    # At most PINCH_PAIRS per point, its nearest pairs first.
    keep = keep[np.lexsort((surface_all[kk[keep], a1[keep]] + surface_all[kk[keep], a2[keep]], kk[keep]))]
    first = np.ones(keep.shape[0], dtype=bool)
    first[1:] = kk[keep][1:] != kk[keep][:-1]
    rank = np.arange(keep.shape[0]) - np.maximum.accumulate(np.where(first, np.arange(keep.shape[0]), 0))
    keep = keep[rank < PINCH_PAIRS]
    margin = params.distance + grow[keep]
    return _controllable(
        DamperRows(
            np.einsum("ki,kin->kn", normal[keep], jac[keep]),
            v_along[keep] - params.damper * (surface[keep] - margin),
            surface[keep],
            margin,
            np.full(keep.shape[0], KIND_PINCH, dtype=np.intp),
            points[kk[keep]].astype(np.intp),
            a1[keep].astype(np.intp),
        )
    )


def _controllable(rows: DamperRows) -> DamperRows:
    """The rows that some joint can change (|a| > ROW_FLOOR)."""
    keep = np.einsum("mk,mk->m", rows.a, rows.a) > ROW_FLOOR * ROW_FLOOR
    if keep.all():
        return rows
    return DamperRows(*(x[keep] for x in _fields(rows)))


def braking_rows(rows: DamperRows, a_max: FloatArray, damper: float) -> DamperRows:
    """The rows with each bound tightened to the stopping distance: d_dot >= -sqrt(2 a_n (d - d_s)).

    A velocity damper d_dot >= v_e - xi (d - d_s) lets a pair close at xi (d - d_s), which far
    out is faster than the arm can stop within (d - d_s) when its accelerations are bounded.
    a_n = BRAKE_FRACTION * sum_i |a_i| A_i is the deceleration of the pair's distance the
    joints' acceleration limits A give along the row a; the closing speed is capped at
    sqrt(2 a_n (d - d_s)), the speed from which that deceleration stops at d_s. Rows already
    at or inside their margin keep their bound. kernels.braking_rows is the compiled twin.
    """
    if rows.size == 0:
        return rows
    gap = rows.distance - rows.margin  # (m,) [m]
    reach = BRAKE_FRACTION * (np.abs(rows.a) @ a_max)  # (m,) [m/s^2]
    cap = np.sqrt(2.0 * reach * np.maximum(gap, 0.0))
    excess = np.where(gap > 0.0, np.maximum(damper * gap - cap, 0.0), 0.0)
    return DamperRows(rows.a, rows.b + excess, rows.distance, rows.margin, rows.kind, rows.first, rows.second)


def stack_rows(first: DamperRows, second: DamperRows) -> DamperRows:
    """Both sets of rows in one."""
    if second.size == 0:
        return first
    if first.size == 0:
        return second
    return DamperRows(*(np.concatenate((x, y)) for x, y in zip(_fields(first), _fields(second), strict=True)))


def _fields(r: DamperRows) -> tuple[npt.NDArray[np.generic], ...]:
    return (r.a, r.b, r.distance, r.margin, r.kind, r.first, r.second)


@dataclass(frozen=True)
class SafeStep:
    """What :func:`solve_step` did."""

    dq: FloatArray  # (nv,) [rad/s]
    status: str  # "task" (dq_task met every row), "qp", "slack" (infeasible), "escape" (solver failed)
    violation: float  # [m/s] largest damper violation of dq (<= tolerance unless slack/escape)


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
            return SafeStep(dq_task, "task", worst)
        target = dq_task
    h = hess.copy()
    h.flat[:: nv + 1] += HESSIAN_FLOOR
    f = -(h @ target)
    a = np.ascontiguousarray(rows.a)
    m = rows.size
    sense = np.zeros(nv + m, dtype=_C_INT)
    x, _, flag, _ = daqp.solve(
        h, f, a, np.concatenate((hi, np.full(m, BIG))), np.concatenate((lo, rows.b)), sense
    )
    if flag >= 1 and np.all(np.isfinite(x)):
        return _in_box(x, lo, hi, rows, "qp")
    slack = slack_step(h, f, rows, lo, hi, dq_task)
    if slack is not None:
        return _in_box(slack, lo, hi, rows, "slack")
    return _in_box(escape_step(rows, lo, hi), lo, hi, rows, "escape")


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
    return SafeStep(dq, status, rows.violation(dq))
