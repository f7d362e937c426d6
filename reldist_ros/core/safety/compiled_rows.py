"""Compiled twins (numba) of the safety layer's rows: damper rows, pinch rows, braking.

The numpy references are :mod:`reldist_ros.core.safety.rows` (obstacle_rows, self_rows,
braking_rows) and :mod:`reldist_ros.core.safety.pinch` (pinch_rows); every kernel here
computes the same arrays, in one pass of plain loops. test/core/test_kernels.py compares the two
to round-off. The kernels that call each other live in this one file: numba's cache of a
function is invalidated by a change of its own file only. Chosen by
:func:`reldist_ros.core.safety.backend.backend`.
"""

from __future__ import annotations

import math

import numpy as np
import numpy.typing as npt

from reldist_ros.core.kernels import njit

FloatArray = npt.NDArray[np.float64]
IntArray = npt.NDArray[np.intp]
BoolArray = npt.NDArray[np.bool_]


@njit(cache=True, nogil=True)
def damper_rows(
    pos: FloatArray,  # (M, 3)
    jac: FloatArray,  # (M, 3, nv)
    points: IntArray,  # (Mc,) collision points
    point_radii: FloatArray,  # (Mc,)
    centres: FloatArray,  # (E, 3)
    radii: FloatArray,  # (E,)
    velocities: FloatArray,  # (E, 3), read only if moving
    moving: bool,
    first: IntArray,  # (P,) robot-robot pairs
    second: IntArray,  # (P,)
    all_radii: FloatArray,  # (M,)
    distance: float,
    influence: float,
    damper: float,
    speed_time: float,
    self_distance: float,
    eps: float,
    row_floor: float,
    pinch: bool,  # add the pinch rows (pinch.pinch_rows) between the two blocks
    v_max: FloatArray,  # (nv,) [rad/s] the pinch rows' joint speeds
    pinch_horizon: float,
    pinch_pairs: int,
    pinch_offset: float,
    pinch_side_tol: float,
) -> tuple[FloatArray, FloatArray, FloatArray, FloatArray, IntArray, IntArray, IntArray]:
    """rows.obstacle_rows, pinch.pinch_rows (if ``pinch``), rows.self_rows: stacked, in one pass.

    The same rows in the same order. The pinch screening reads the differences, normals and
    distances of the obstacle block: a scene without two obstacles within reach of one point
    costs a few comparisons.
    Returns (a, b, distance, margin, kind, first, second) of the controllable rows.
    """
    mc, ne, npairs, nv = points.shape[0], centres.shape[0], first.shape[0], jac.shape[2]
    with_pinch = pinch and ne >= 2 and mc > 0
    cap = mc * ne + npairs + (mc * pinch_pairs if with_pinch else 0)
    a = np.empty((cap, nv))
    b, dist, margin = np.empty(cap), np.empty(cap), np.empty(cap)
    kind, one, two = np.empty(cap, dtype=np.intp), np.empty(cap, dtype=np.intp), np.empty(cap, dtype=np.intp)
    # per (point, obstacle): unit normal, surface distance, within the pinch reach
    units = np.empty((mc, ne, 3)) if with_pinch else np.empty((0, 0, 3))
    surface_all = np.empty((mc, ne)) if with_pinch else np.empty((0, 0))
    reach = np.zeros((mc, ne), dtype=np.bool_) if with_pinch else np.zeros((0, 0), dtype=np.bool_)
    m, any_pinch = _obstacle_block(
        pos, jac, points, point_radii, centres, radii, velocities, moving, distance, influence, damper,
        speed_time, eps, row_floor, with_pinch, pinch_horizon, units, surface_all, reach,
        a, b, dist, margin, kind, one, two,
    )  # fmt: skip
    if any_pinch:
        m = _pinch_block(
            pos, jac, points, point_radii, centres, radii, velocities, moving, units, surface_all, reach,
            v_max, distance, influence, damper, speed_time, eps, row_floor, pinch_horizon, pinch_pairs,
            pinch_offset, pinch_side_tol, a, b, dist, margin, kind, one, two, m,
        )  # fmt: skip
    m = _self_block(
        pos, jac, first, second, all_radii, influence, damper, self_distance, eps, row_floor,
        a, b, dist, margin, kind, one, two, m,
    )  # fmt: skip
    return a[:m], b[:m], dist[:m], margin[:m], kind[:m], one[:m], two[:m]


@njit(cache=True, nogil=True)
def _obstacle_block(
    pos: FloatArray,
    jac: FloatArray,
    points: IntArray,
    point_radii: FloatArray,
    centres: FloatArray,
    radii: FloatArray,
    velocities: FloatArray,
    moving: bool,
    distance: float,
    influence: float,
    damper: float,
    speed_time: float,
    eps: float,
    row_floor: float,
    with_pinch: bool,
    pinch_horizon: float,
    units: FloatArray,  # (Mc, E, 3) out (with_pinch): obstacle -> point normals
    surface_all: FloatArray,  # (Mc, E) out (with_pinch): surface distances
    reach: BoolArray,  # (Mc, E) out (with_pinch): within the pinch reach
    a: FloatArray,
    b: FloatArray,
    dist: FloatArray,
    margin: FloatArray,
    kind: IntArray,
    one: IntArray,
    two: IntArray,
) -> tuple[int, bool]:
    """rows.obstacle_rows into the rows from 0 on: (row count, some point has two obstacles in reach)."""
    mc, ne, nv = points.shape[0], centres.shape[0], jac.shape[2]
    any_pinch = False
    m = 0
    floor2 = row_floor * row_floor
    # Beyond influence + tau |v_e| no pair has a row (its approach speed is at most |v_e|): those
    # skip the normal (not with pinch rows, whose screening reads every normal).
    reach_e = np.empty(ne)
    for e in range(ne):
        speed = 0.0
        if moving:
            vx, vy, vz = velocities[e, 0], velocities[e, 1], velocities[e, 2]
            speed = math.sqrt(vx * vx + vy * vy + vz * vz)
        reach_e[e] = influence + speed_time * speed * (1.0 + 1e-9) + 1e-12
    for jm in range(mc):
        p = points[jm]
        n_reach = 0
        for e in range(ne):
            dx, dy, dz = pos[p, 0] - centres[e, 0], pos[p, 1] - centres[e, 1], pos[p, 2] - centres[e, 2]
            dc = math.sqrt((dx * dx + dz * dz) + dy * dy)
            s = dc - point_radii[jm] - radii[e]
            if not with_pinch and s >= reach_e[e]:
                continue
            den = max(dc, eps)
            ux, uy, uz = dx / den, dy / den, dz / den
            along = 0.0
            approach = 0.0
            if moving:
                along = (ux * velocities[e, 0] + uz * velocities[e, 2]) + uy * velocities[e, 1]
                approach = max(along, 0.0)
            if with_pinch:
                units[jm, e, 0], units[jm, e, 1], units[jm, e, 2] = ux, uy, uz
                surface_all[jm, e] = s
                if s - pinch_horizon * approach < influence:
                    reach[jm, e] = True
                    n_reach += 1
            grow = speed_time * approach
            if not s < influence + grow:
                continue
            norm2 = 0.0
            for c in range(nv):
                v = ux * jac[p, 0, c] + uy * jac[p, 1, c] + uz * jac[p, 2, c]
                a[m, c] = v
                norm2 += v * v
            if not norm2 > floor2:
                continue
            mg = distance + grow
            b[m] = along - damper * (s - mg)
            dist[m], margin[m], kind[m], one[m], two[m] = s, mg, 0, p, e
            m += 1
        if n_reach >= 2:
            any_pinch = True
    return m, any_pinch


@njit(cache=True, nogil=True)
def _self_block(
    pos: FloatArray,
    jac: FloatArray,
    first: IntArray,
    second: IntArray,
    all_radii: FloatArray,
    influence: float,
    damper: float,
    self_distance: float,
    eps: float,
    row_floor: float,
    a: FloatArray,
    b: FloatArray,
    dist: FloatArray,
    margin: FloatArray,
    kind: IntArray,
    one: IntArray,
    two: IntArray,
    m: int,
) -> int:
    """rows.self_rows into the rows from ``m`` on; returns the new row count."""
    nv = jac.shape[2]
    floor2 = row_floor * row_floor
    for i in range(first.shape[0]):
        pa, pb = first[i], second[i]
        dx, dy, dz = pos[pa, 0] - pos[pb, 0], pos[pa, 1] - pos[pb, 1], pos[pa, 2] - pos[pb, 2]
        dc = math.sqrt((dx * dx + dz * dz) + dy * dy)
        s = dc - all_radii[pa] - all_radii[pb]
        if not s < influence:
            continue
        den = max(dc, eps)
        ux, uy, uz = dx / den, dy / den, dz / den
        norm2 = 0.0
        for c in range(nv):
            v = (ux * jac[pa, 0, c] + uy * jac[pa, 1, c] + uz * jac[pa, 2, c]) - (
                ux * jac[pb, 0, c] + uy * jac[pb, 1, c] + uz * jac[pb, 2, c]
            )
            a[m, c] = v
            norm2 += v * v
        if not norm2 > floor2:
            continue
        b[m] = -damper * (s - self_distance)
        dist[m], margin[m], kind[m], one[m], two[m] = s, self_distance, 1, pa, pb
        m += 1
    return m


@njit(cache=True, nogil=True)
def _top_across(
    jac: FloatArray,  # (M, 3, nv)
    p: int,
    ux: float,
    uy: float,
    uz: float,
    v_max: FloatArray,  # (nv,)
) -> tuple[float, float, float, float]:
    """(top eigenvalue, its unit eigenvector) of C C^T, C = (I - u u^T) J_p diag(v_max) (3, nv).

    C C^T has u in its null space: its top eigenpair is that of the 2 x 2 matrix in a basis
    (e1, e2) of the plane across u, in closed form (numpy.linalg.eigh in pinch.pinch_rows).
    """
    nv = jac.shape[2]
    # e1: across u, from the axis least aligned with u; e2 = u x e1
    if abs(ux) <= abs(uy) and abs(ux) <= abs(uz):
        ax, ay, az = 0.0, -uz, uy  # x_axis x u
    elif abs(uy) <= abs(uz):
        ax, ay, az = uz, 0.0, -ux  # y_axis x u
    else:
        ax, ay, az = -uy, ux, 0.0  # z_axis x u
    na = math.sqrt(ax * ax + ay * ay + az * az)
    ax, ay, az = ax / na, ay / na, az / na
    bx, by, bz = uy * az - uz * ay, uz * ax - ux * az, ux * ay - uy * ax
    s11 = s12 = s22 = 0.0
    for c in range(nv):
        jx, jy, jz = jac[p, 0, c], jac[p, 1, c], jac[p, 2, c]
        along = ux * jx + uy * jy + uz * jz
        cx, cy, cz = (jx - ux * along) * v_max[c], (jy - uy * along) * v_max[c], (jz - uz * along) * v_max[c]
        p1 = ax * cx + ay * cy + az * cz
        p2 = bx * cx + by * cy + bz * cz
        s11 += p1 * p1
        s12 += p1 * p2
        s22 += p2 * p2
    half = 0.5 * (s11 - s22)
    top = 0.5 * (s11 + s22) + math.sqrt(half * half + s12 * s12)
    theta = 0.5 * math.atan2(2.0 * s12, s11 - s22)
    ct, st = math.cos(theta), math.sin(theta)
    return top, ct * ax + st * bx, ct * ay + st * by, ct * az + st * bz


@njit(cache=True, nogil=True)
def _pinch_block(
    pos: FloatArray,
    jac: FloatArray,
    points: IntArray,
    point_radii: FloatArray,
    centres: FloatArray,
    radii: FloatArray,
    velocities: FloatArray,
    moving: bool,
    units: FloatArray,  # (Mc, E, 3) obstacle -> point normals
    surface_all: FloatArray,  # (Mc, E) surface distances
    reach: BoolArray,  # (Mc, E) within the pinch reach
    v_max: FloatArray,
    distance: float,
    influence: float,
    damper: float,
    speed_time: float,
    eps: float,
    row_floor: float,
    horizon: float,
    pairs: int,
    offset: float,
    side_tol: float,
    a: FloatArray,
    b: FloatArray,
    dist: FloatArray,
    margin: FloatArray,
    kind: IntArray,
    one: IntArray,
    two: IntArray,
    m: int,
) -> int:
    """pinch.pinch_rows into the rows from ``m`` on; returns the new row count."""
    mc, ne = points.shape[0], centres.shape[0]
    cap = mc * ne * (ne - 1) // 2
    keep_k = np.empty(cap, dtype=np.intp)  # point (index into points)
    keep_a1 = np.empty(cap, dtype=np.intp)
    keep_key = np.empty(cap)
    keep_n = np.empty((cap, 3))  # the row's normal
    keep_v = np.empty(cap)  # v_along
    keep_s = np.empty(cap)  # hull surface distance
    keep_g = np.empty(cap)  # grow
    n_keep = 0
    inv_damper = 1.0 / damper
    for a1 in range(ne):
        for a2 in range(a1 + 1, ne):
            sx, sy, sz = (
                centres[a2, 0] - centres[a1, 0],
                centres[a2, 1] - centres[a1, 1],
                centres[a2, 2] - centres[a1, 2],
            )
            length2 = max((sx * sx + sz * sz) + sy * sy, eps * eps)
            length = math.sqrt(length2)
            ux, uy, uz = sx / length, sy / length, sz / length
            gap = length - radii[a1] - radii[a2]
            closing = 0.0
            wx = wy = wz = 0.0  # v2 - v1
            if moving:
                wx = velocities[a2, 0] - velocities[a1, 0]
                wy = velocities[a2, 1] - velocities[a1, 1]
                wz = velocities[a2, 2] - velocities[a1, 2]
                closing = max(0.0, -((wx * ux + wz * uz) + wy * uy))
            for k in range(mc):
                if not (reach[k, a1] and reach[k, a2]):
                    continue
                n1x, n1y, n1z = units[k, a1, 0], units[k, a1, 1], units[k, a1, 2]
                n2x, n2y, n2z = units[k, a2, 0], units[k, a2, 1], units[k, a2, 2]
                if not (n1x * n2x + n1z * n2z) + n1y * n2y < 0.0:
                    continue
                ok, nx, ny, nz, v_along, surface, grow = _pinch_hull(
                    pos, jac, points[k], point_radii[k], centres, radii, velocities, moving, a1, a2,
                    sx, sy, sz, length2, ux, uy, uz, gap, closing, wx, wy, wz, v_max, distance, influence,
                    speed_time, eps, row_floor, horizon, offset, side_tol, inv_damper,
                )  # fmt: skip
                if not ok:
                    continue
                keep_k[n_keep], keep_a1[n_keep] = k, a1
                keep_key[n_keep] = surface_all[k, a1] + surface_all[k, a2]
                keep_n[n_keep, 0], keep_n[n_keep, 1], keep_n[n_keep, 2] = nx, ny, nz
                keep_v[n_keep], keep_s[n_keep], keep_g[n_keep] = v_along, surface, grow
                n_keep += 1
    if n_keep == 0:
        return m
    return _pinch_write(
        jac, points, keep_k, keep_a1, keep_key, keep_n, keep_v, keep_s, keep_g, n_keep, pairs, distance,
        damper, row_floor, a, b, dist, margin, kind, one, two, m,
    )  # fmt: skip


@njit(cache=True, nogil=True)
def _pinch_hull(
    pos: FloatArray,
    jac: FloatArray,
    p: int,  # the robot point
    r_j: float,  # [m] its radius
    centres: FloatArray,
    radii: FloatArray,
    velocities: FloatArray,
    moving: bool,
    a1: int,  # the pair of obstacles
    a2: int,
    sx: float,  # c2 - c1
    sy: float,
    sz: float,
    length2: float,  # |c2 - c1|^2 (at least eps^2)
    ux: float,  # along the gap
    uy: float,
    uz: float,
    gap: float,  # [m] between the spheres' surfaces
    closing: float,  # [m/s] the gap shrinks at this speed
    wx: float,  # v2 - v1
    wy: float,
    wz: float,
    v_max: FloatArray,
    distance: float,
    influence: float,
    speed_time: float,
    eps: float,
    row_floor: float,
    horizon: float,
    offset: float,
    side_tol: float,
    inv_damper: float,
) -> tuple[bool, float, float, float, float, float, float]:
    """One point between one pair: (a row, its normal (3), v_along, hull surface distance, grow)."""
    rx, ry, rz = (
        pos[p, 0] - centres[a1, 0],
        pos[p, 1] - centres[a1, 1],
        pos[p, 2] - centres[a1, 2],
    )
    f = ((rx * sx + rz * sz) + ry * sy) / length2
    if not (f > 0.0 and f < 1.0):
        return False, 0.0, 0.0, 0.0, 0.0, 0.0, 0.0
    ox = pos[p, 0] - (centres[a1, 0] + f * sx)  # foot -> point
    oy = pos[p, 1] - (centres[a1, 1] + f * sy)
    oz = pos[p, 2] - (centres[a1, 2] + f * sz)
    d = math.sqrt((ox * ox + oz * oz) + oy * oy)
    r_hull = radii[a1] + f * (radii[a2] - radii[a1])
    surface = d - r_j - r_hull
    vfx = vfy = vfz = 0.0
    if moving:
        vfx = velocities[a1, 0] + f * wx
        vfy = velocities[a1, 1] + f * wy
        vfz = velocities[a1, 2] + f * wz
    need = gap - 2.0 * (r_j + distance)
    if not need < closing * (horizon + inv_damper) + 1e-12:
        return False, 0.0, 0.0, 0.0, 0.0, 0.0, 0.0
    if not surface < influence + speed_time * math.sqrt((vfx * vfx + vfz * vfz) + vfy * vfy) + 1e-12:
        return False, 0.0, 0.0, 0.0, 0.0, 0.0, 0.0
    w_top, tx, ty, tz = _top_across(jac, p, ux, uy, uz, v_max)
    speed = math.sqrt(max(w_top, 0.0))
    t_out = min(horizon, max(0.0, r_j + r_hull + distance - d) / max(speed, row_floor))
    if not (speed > row_floor and need < closing * (t_out + inv_damper)):
        return False, 0.0, 0.0, 0.0, 0.0, 0.0, 0.0
    if d > offset:
        den = max(d, eps)
        nx, ny, nz = ox / den, oy / den, oz / den
    else:  # on the segment: across it, the way the point moves fastest, towards off
        nx, ny, nz = _towards(ox, oy, oz, tx, ty, tz, side_tol)
    v_along = (nx * vfx + nz * vfz) + ny * vfy
    grow = speed_time * max(0.0, v_along)
    if not surface < influence + grow:
        return False, 0.0, 0.0, 0.0, 0.0, 0.0, 0.0
    return True, nx, ny, nz, v_along, surface, grow


@njit(cache=True, nogil=True)
def _towards(
    ox: float, oy: float, oz: float, tx: float, ty: float, tz: float, side_tol: float
) -> tuple[float, float, float]:
    """+-t towards ``o`` (o on the segment to round-off: the sign that makes t's largest component > 0)."""
    side = (ox * tx + oz * tz) + oy * ty
    if not abs(side) > side_tol:  # on it to round-off: the largest component > 0
        side = tx
        if abs(ty) > abs(side):
            side = ty
        if abs(tz) > abs(side):
            side = tz
    if not side >= 0.0:
        tx, ty, tz = -tx, -ty, -tz
    return tx, ty, tz


@njit(cache=True, nogil=True)
def _pinch_write(
    jac: FloatArray,
    points: IntArray,
    keep_k: IntArray,  # (n_keep,) point (index into points) of each pinch
    keep_a1: IntArray,  # (n_keep,) the first obstacle of its pair
    keep_key: FloatArray,  # (n_keep,) [m] the pair's nearness to the point (sum of surface distances)
    keep_n: FloatArray,  # (n_keep, 3) the row's normal
    keep_v: FloatArray,  # (n_keep,) v_along
    keep_s: FloatArray,  # (n_keep,) hull surface distance
    keep_g: FloatArray,  # (n_keep,) grow
    n_keep: int,
    pairs: int,
    distance: float,
    damper: float,
    row_floor: float,
    a: FloatArray,
    b: FloatArray,
    dist: FloatArray,
    margin: FloatArray,
    kind: IntArray,
    one: IntArray,
    two: IntArray,
    m: int,
) -> int:
    """The kept pinches as rows from ``m`` on: at most ``pairs`` per point, nearest first."""
    nv = jac.shape[2]
    # By point, then nearest pair first (stable: np.lexsort), at most ``pairs`` per point.
    order = np.arange(n_keep)
    for i in range(1, n_keep):  # insertion sort: few candidates
        o = order[i]
        j = i - 1
        while j >= 0 and (
            keep_k[order[j]] > keep_k[o]
            or (keep_k[order[j]] == keep_k[o] and keep_key[order[j]] > keep_key[o])
        ):
            order[j + 1] = order[j]
            j -= 1
        order[j + 1] = o
    floor2 = row_floor * row_floor
    rank = 0
    for i in range(n_keep):
        o = order[i]
        k = keep_k[o]
        rank = rank + 1 if i > 0 and keep_k[order[i - 1]] == k else 0
        if rank >= pairs:
            continue
        p = points[k]
        nx, ny, nz = keep_n[o, 0], keep_n[o, 1], keep_n[o, 2]
        norm2 = 0.0
        for c in range(nv):
            v = nx * jac[p, 0, c] + ny * jac[p, 1, c] + nz * jac[p, 2, c]
            a[m, c] = v
            norm2 += v * v
        if not norm2 > floor2:
            continue
        mg = distance + keep_g[o]
        b[m] = keep_v[o] - damper * (keep_s[o] - mg)
        dist[m], margin[m], kind[m], one[m], two[m] = keep_s[o], mg, 2, p, keep_a1[o]
        m += 1
    return m


@njit(cache=True, nogil=True)
def braking_rows(
    a: FloatArray,  # (m, nv) damper rows
    b: FloatArray,  # (m,) their bounds, changed in place
    distance: FloatArray,  # (m,) [m]
    margin: FloatArray,  # (m,) [m]
    a_max: FloatArray,  # (nv,) [rad/s^2] scaled limits
    damper: float,
    fraction: float,
) -> None:
    """rows.braking_rows: each bound tightened to the stopping distance, in place."""
    m, nv = a.shape[0], a.shape[1]
    for r in range(m):
        gap = distance[r] - margin[r]
        if not gap > 0.0:
            continue
        reach = 0.0
        for c in range(nv):
            reach += abs(a[r, c]) * a_max[c]
        cap = math.sqrt(2.0 * fraction * reach * gap)
        excess = damper * gap - cap
        if excess > 0.0:
            b[r] += excess


@njit(cache=True, nogil=True)
def binding_rows(
    a: FloatArray,  # (m, nv) damper rows (braked)
    b: FloatArray,  # (m,)
    first: IntArray,  # (m,) robot point of each row
    lo: FloatArray,  # (nv,) the QP's box
    hi: FloatArray,
    compare: int,
    tol: float,
) -> IntArray:
    """rows.binding_rows: the indices (ascending) of the rows not implied by a kept row of their point."""
    m, nv = a.shape[0], a.shape[1]
    by_b = np.argsort(-b, kind="mergesort")  # stable, then a stable counting sort by point
    n_points = 0
    for r in range(m):
        n_points = max(n_points, first[r] + 1)
    start = np.zeros(n_points + 1, dtype=np.intp)
    for r in range(m):
        start[first[r] + 1] += 1
    for p in range(n_points):
        start[p + 1] += start[p]
    fill = start[:-1].copy()
    order = np.empty(m, dtype=np.intp)
    for r in by_b:
        order[fill[first[r]]] = r
        fill[first[r]] += 1
    keep = np.zeros(m, dtype=np.bool_)
    kept = np.empty(compare, dtype=np.intp)
    for p in range(n_points):
        n_kept = 0
        for o in range(start[p], start[p + 1]):
            k = order[o]
            implied = False
            for j in range(n_kept):
                i = kept[j]
                spare = b[i] - b[k]
                for c in range(nv):
                    d = a[k, c] - a[i, c]
                    spare += min(d * lo[c], d * hi[c])
                if spare >= tol:
                    implied = True
                    break
            if implied:
                continue
            keep[k] = True
            if n_kept < compare:
                kept[n_kept] = k
                n_kept += 1
    return np.flatnonzero(keep)


@njit(cache=True, nogil=True)
def shape_rows(
    jac: FloatArray,  # (M, 3, nv)
    robot_points: IntArray,  # (P,) the robot point of each pair
    shape: IntArray,  # (P,) the shape slot of each pair
    distance: FloatArray,  # (P,)
    normal: FloatArray,  # (P, 3)
    velocities: FloatArray,  # (P, 3) read only if moving
    moving: bool,
    slot_offset: int,
    d_s: float,
    d_i: float,
    xi: float,
    tau: float,
    floor: float,
    kind: int,
) -> tuple[FloatArray, FloatArray, FloatArray, FloatArray, IntArray, IntArray, IntArray]:
    """rows.shape_rows: (a, b, d, margin, kind, first, second) of the pairs in influence, controllable."""
    p, nv = distance.shape[0], jac.shape[2]
    a = np.zeros((p, nv))
    b, d, margin = np.empty(p), np.empty(p), np.empty(p)
    first, second = np.empty(p, dtype=np.intp), np.empty(p, dtype=np.intp)
    m = 0
    for i in range(p):
        nx, ny, nz = normal[i, 0], normal[i, 1], normal[i, 2]
        along = 0.0
        if moving:
            along = (nx * velocities[i, 0] + ny * velocities[i, 1]) + nz * velocities[i, 2]
        grow = tau * max(along, 0.0)
        if not distance[i] < d_i + grow:
            continue
        pt = robot_points[i]
        norm2 = 0.0
        for c in range(nv):
            v = (nx * jac[pt, 0, c] + ny * jac[pt, 1, c]) + nz * jac[pt, 2, c]
            a[m, c] = v
            norm2 += v * v
        if not norm2 > floor * floor:
            continue  # no joint moves this pair's distance
        d[m] = distance[i]
        margin[m] = d_s + grow
        b[m] = along - xi * (distance[i] - margin[m])
        first[m], second[m] = pt, slot_offset + shape[i]
        m += 1
    return a[:m], b[:m], d[:m], margin[:m], np.full(m, kind, dtype=np.intp), first[:m], second[:m]
