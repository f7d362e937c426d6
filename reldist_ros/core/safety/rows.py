"""The safety layer's constraints: velocity-damper rows of the near pairs, and their bounds.

Each near pair, a collision sphere j and an obstacle sphere e (or two collision spheres of
different arms) at surface distance ``d < d_i``, becomes one inequality on the joint
velocity dq (the velocity damper of Faverjon and Tournassoud, as in Kanoun et al.)::

    d_dot = n^T (J_j dq - v_e) >= -xi (d - d_s)                                    (1)

with ``n`` the unit vector from the obstacle centre to the point, ``v_e`` the obstacle
velocity (0 if unknown) and ``J_j`` the point's position Jacobian. For a robot-robot pair
(a, b) the row is ``n^T (J_a - J_b)`` with ``n`` from b to a, and no velocity term. The
margins grow with the approach speed ``s = max(0, n^T v_e)``: ``d_s + tau s`` and
``d_i + tau s``. The pinch rows (two obstacles closing on one point) are in
:mod:`reldist_ros.core.safety.pinch`; the compiled twins of these functions in
:mod:`reldist_ros.core.safety.compiled_rows`.
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np
import numpy.typing as npt

from reldist_ros.core import kernels
from reldist_ros.core.edges import EPS_DISTANCE
from reldist_ros.core.robot import PointState
from reldist_ros.core.safety import compiled_rows
from reldist_ros.core.shapes import ShapePairs

FloatArray = npt.NDArray[np.float64]
IntArray = npt.NDArray[np.intp]

KIND_OBSTACLE_PAIR = 0
KIND_SELF_PAIR = 1
KIND_PINCH = 2  # the gap between two obstacles closing on one point (see pinch.pinch_rows)
# [m/rad] rows this small are left out: no joint moves that pair's distance (points on a
# fixed link or on the only joint axis that moves them), so no dq can meet or miss them.
ROW_FLOOR = 1e-9
# braking_rows: a pair's gap may close only as fast as this fraction of the arm's largest
# deceleration of it can still stop before d_s (the rest: jerk ramps, the other rows, the task).
BRAKE_FRACTION = 0.5
# binding_rows: a step with more rows than this gets its implied rows dropped before the QP (a
# cloud's hundreds of rows; the hands of a push have a few dozen at most, which stay as they are).
BINDING_MIN_ROWS = 64
# eased_rows: a pair's row names it by kind, robot point and obstacle slot packed in one
# integer; a row whose distance moved by more than SAME_PAIR_M in a step is another pair
# (no pair closes faster than 5 m/s, 10 mm in a 2 ms period).
PAIR_KIND_SHIFT = 56
PAIR_FIRST_SHIFT = 28
SAME_PAIR_M = 0.01
BINDING_COMPARE = 16  # a row is compared with at most this many kept rows of its point
BINDING_TOL = 1e-12  # [m/s] a row is implied by another only with this much to spare


@dataclass(frozen=True)
class SafetyParams:
    """The velocity damper of (1); every distance in metres.

    ``distance`` (d_s, > 0 typically 0.02): the clearance kept; ``influence`` (d_i >
    distance, 0.1-0.15): pairs closer than this are constrained; ``damper`` (xi [1/s], > 0):
    how fast the excess clearance may be used up; ``speed_time`` (tau [s], >= 0): both
    margins grow by tau times the approach speed [m/s]; ``self_distance`` [m]: d_s of
    robot-robot pairs (they have no velocity term); ``ease_time`` [s] (>= 0, 0 = off): a
    pair's bound eases (falls) towards its new value with this time constant, and tightens at
    once (:func:`eased_rows`).
    """

    distance: float = 0.02
    influence: float = 0.12
    damper: float = 10.0
    speed_time: float = 0.05
    self_distance: float = 0.02
    ease_time: float = 0.02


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
    return controllable(DamperRows(a, b, d, margin, kind, points[jj].astype(np.intp), ee.astype(np.intp)))


def shape_rows(
    state: PointState, points: IntArray, pairs: ShapePairs, slot_offset: int, params: SafetyParams
) -> DamperRows:
    """Rows (1) of the (collision point, shape) pairs inside their influence distance.

    The same row as :func:`obstacle_rows` with each pair's exact geometry (core/shapes.py):
    d = sd - r_j, n the shape's outward normal at the closest point, v_e the closest point's
    velocity. ``points`` (Mc,) the collision points ``pairs.point`` indexes; the rows name
    the obstacle slot ``slot_offset + shape``.
    """
    nv = state.jacobians.shape[2]
    v = pairs.velocities
    if kernels.ACTIVE.numba:
        sp = params
        return DamperRows(
            *compiled_rows.shape_rows(
                state.jacobians, points[pairs.point], pairs.shape, pairs.distance, pairs.normal,
                v if v is not None else pairs.normal, v is not None, slot_offset, sp.distance, sp.influence,
                sp.damper, sp.speed_time, ROW_FLOOR, KIND_OBSTACLE_PAIR,
            )
        )  # fmt: skip
    approach = np.zeros(pairs.size) if v is None else np.maximum(np.einsum("pi,pi->p", pairs.normal, v), 0.0)
    grow = params.speed_time * approach
    near = np.flatnonzero(pairs.distance < params.influence + grow)
    if near.shape[0] == 0:
        return empty_rows(nv)
    n = pairs.normal[near]
    robot = points[pairs.point[near]].astype(np.intp)
    a = np.einsum("mi,mik->mk", n, state.jacobians[robot])
    d = pairs.distance[near]
    margin = params.distance + grow[near]
    v_along = np.zeros(near.shape[0]) if v is None else np.einsum("mi,mi->m", n, v[near])
    b = v_along - params.damper * (d - margin)
    kind = np.full(near.shape[0], KIND_OBSTACLE_PAIR, dtype=np.intp)
    second = (slot_offset + pairs.shape[near]).astype(np.intp)
    return controllable(DamperRows(a, b, d, margin, kind, robot, second))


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
    return controllable(DamperRows(a, b, d, margin, kind, a_idx, b_idx))


def controllable(rows: DamperRows) -> DamperRows:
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
    at or inside their margin keep their bound. compiled_rows.braking_rows is the compiled twin.
    """
    if rows.size == 0:
        return rows
    gap = rows.distance - rows.margin  # (m,) [m]
    reach = BRAKE_FRACTION * (np.abs(rows.a) @ a_max)  # (m,) [m/s^2]
    cap = np.sqrt(2.0 * reach * np.maximum(gap, 0.0))
    excess = np.where(gap > 0.0, np.maximum(damper * gap - cap, 0.0), 0.0)
    return DamperRows(rows.a, rows.b + excess, rows.distance, rows.margin, rows.kind, rows.first, rows.second)


@dataclass(frozen=True)
class RowBounds:
    """The bounds one step's QP was given, by pair: what :func:`eased_rows` eases from."""

    ids: npt.NDArray[np.int64]  # (m,) ascending, :func:`pair_ids`
    b: FloatArray  # (m,) [m/s]
    distance: FloatArray  # (m,) [m]


def pair_ids(rows: DamperRows) -> npt.NDArray[np.int64]:
    """(m,) one integer per row naming its pair: kind, first and second."""
    kind, first = rows.kind.astype(np.int64), rows.first.astype(np.int64)
    return (kind << PAIR_KIND_SHIFT) | (first << PAIR_FIRST_SHIFT) | rows.second.astype(np.int64)


def eased_rows(
    rows: DamperRows, last: RowBounds | None, since: float, ease_time: float
) -> tuple[DamperRows, RowBounds]:
    """(the rows with each bound eased, the bounds to ease the next step's from).

    A bound that falls (the pair's constraint relaxes) falls towards its new value as a first
    order lag of time constant ``ease_time`` from the bound the same pair had ``since`` [s]
    before; one that rises (tightens) is taken at once. So ``b`` is never below the damper's
    own bound: the clearance of (1) is kept, and the last command, which met the last bounds,
    meets these to first order (the QP stays feasible). Why: a pair's bound steps at every
    message of a 30-50 Hz obstacle stream (its position and its finite-difference velocity
    are corrected there), and a relaxing row let the QP's step swing across the box for one
    period and back the next: the joints' accelerations reversed at the stream's rate
    (measured, ideal loop at 50 Hz: lwr_s4's joint 5 16 times in 9 s, baxter_s1's wrist 65).
    A pair is the same one if its kind, robot point and obstacle slot (or second point) are,
    and its distance moved by at most SAME_PAIR_M (a cloud's renumbered spheres are not).
    ``ease_time`` 0: the bounds as they are.
    """
    if rows.size == 0 or not ease_time > 0.0:  # (nothing to ease, nor to ease from)
        return rows, RowBounds(np.zeros(0, dtype=np.int64), np.zeros(0), np.zeros(0))
    ids = pair_ids(rows)
    b = rows.b
    if ease_time > 0.0 and last is not None and last.ids.shape[0]:
        k = np.minimum(np.searchsorted(last.ids, ids), last.ids.shape[0] - 1)
        same = (last.ids[k] == ids) & (np.abs(last.distance[k] - rows.distance) <= SAME_PAIR_M)
        keep = 1.0 - min(since / ease_time, 1.0)  # the share of the fall not yet taken
        b = np.where(same, np.maximum(b, b + keep * (last.b[k] - b)), b)
        rows = DamperRows(rows.a, b, rows.distance, rows.margin, rows.kind, rows.first, rows.second)
    order = np.argsort(ids, kind="stable")
    return rows, RowBounds(ids[order], b[order], rows.distance[order])


def binding_rows(rows: DamperRows, lo: FloatArray, hi: FloatArray) -> IntArray:
    """The indices (ascending) of the rows kept for the QP: none dropped is implied by a kept one.

    Row i implies row k on the box [lo, hi] when every dq of the box that meets i meets k:
    ``a_k dq - b_k >= a_i dq - b_i`` for all dq in the box, i.e.
    ``b_i - b_k + min_box (a_k - a_i) dq >= 0``, with min_box x dq = sum_c min(x_c lo_c, x_c hi_c)
    (exact, and required here with BINDING_TOL to spare). Then the QP's feasible set is the
    same without k, so its step is the same, and so is the largest miss of any step in the
    box (k misses by no more than i). The box is one period's (the acceleration and jerk
    limits make it narrow), so in a cloud most rows of a point are implied by its nearest few.

    Greedy, by robot point (``first``): each point's rows in decreasing b (stable), a row
    kept unless one of the first BINDING_COMPARE rows kept for that point implies it.
    compiled_rows.binding_rows is the compiled twin.
    """
    a, b = rows.a, rows.b
    order = np.lexsort((-b, rows.first))
    keep: list[int] = []
    kept: FloatArray = np.zeros((0, a.shape[1]))
    kept_b: FloatArray = np.zeros(0)
    point = -1
    for k in order.tolist():
        if rows.first[k] != point:
            point, kept, kept_b = int(rows.first[k]), a[k : k + 1], b[k : k + 1]
            keep.append(k)
            continue
        d = a[k] - kept[:BINDING_COMPARE]  # (K, nv)
        spare = kept_b[:BINDING_COMPARE] - b[k] + np.minimum(d * lo, d * hi).sum(axis=1)
        if np.any(spare >= BINDING_TOL):
            continue
        keep.append(k)
        kept, kept_b = np.vstack((kept, a[k : k + 1])), np.append(kept_b, b[k])
    return np.sort(np.asarray(keep, dtype=np.intp))


def take_rows(rows: DamperRows, index: IntArray) -> DamperRows:
    """The rows at ``index``."""
    r = rows
    return DamperRows(
        r.a[index],
        r.b[index],
        r.distance[index],
        r.margin[index],
        r.kind[index],
        r.first[index],
        r.second[index],
    )


def stack_rows(first: DamperRows, second: DamperRows) -> DamperRows:
    """Both sets of rows in one."""
    if second.size == 0:
        return first
    if first.size == 0:
        return second
    return DamperRows(*(np.concatenate((x, y)) for x, y in zip(_fields(first), _fields(second), strict=True)))


def _fields(r: DamperRows) -> tuple[npt.NDArray[np.generic], ...]:
    return (r.a, r.b, r.distance, r.margin, r.kind, r.first, r.second)
