"""Pinch rows: the gap between two obstacles that close on a point lying between them.

Two obstacles closing on one point from opposite sides cannot both be met by motion along
their normals (the rows (1) of :mod:`reldist_ros.core.safety.rows`), and to first order a
motion across the gap changes neither distance: :func:`pinch_rows` adds a row (1) on the hull
of the pair (the segment between their centres, swept by the spheres), whose normal points
out of the gap. compiled_rows.damper_rows is the compiled twin (the same rows, test_kernels
compares them).
"""

from __future__ import annotations

from dataclasses import dataclass, fields
from typing import Any

import numpy as np
import numpy.typing as npt

from reldist_ros.core.edges import EPS_DISTANCE
from reldist_ros.core.robot import PointState
from reldist_ros.core.safety.rows import (
    KIND_PINCH,
    ROW_FLOOR,
    DamperRows,
    SafetyParams,
    controllable,
    empty_rows,
    shape_rows,
    stack_rows,
)
from reldist_ros.core.shapes import ShapePairs

FloatArray = npt.NDArray[np.float64]
IntArray = npt.NDArray[np.intp]
BoolArray = npt.NDArray[np.bool_]

PINCH_OFFSET = 1e-3  # [m] a point nearer a pinch's segment than this is on it
PINCH_HORIZON = 0.5  # [s] pinch look-ahead: obstacles this far ahead at their speed count; cap of T_out
PINCH_SIDE_TOL = 1e-12  # [m] a point this near a pinch's segment is on it to round-off
PINCH_PAIRS = 4  # at most this many obstacle pairs per point get a pinch row (nearest first)


@dataclass(frozen=True)
class _Gaps:
    """The candidate (obstacle pair, point) combinations of :func:`pinch_rows` (K of them)."""

    qq: IntArray  # (K,) pair (index into the upper triangle of the obstacles)
    kk: IntArray  # (K,) point (index into ``points``)
    a1: IntArray  # (K,) first obstacle of the pair
    a2: IntArray  # (K,) second obstacle
    f: FloatArray  # (K,) the point's foot on the segment c1 c2, as a fraction of it
    u: FloatArray  # (K, 3) along the gap
    off: FloatArray  # (K, 3) foot -> point
    dist: FloatArray  # (K,) [m] |off|
    r_hull: FloatArray  # (K,) [m] the hull's radius at the foot
    r_j: FloatArray  # (K,) [m] the point's radius
    surface: FloatArray  # (K,) [m] the point's surface distance to the hull
    gap: FloatArray  # (K,) [m] between the two spheres' surfaces
    closing: FloatArray  # (K,) [m/s] the gap shrinks at this speed
    v_foot: FloatArray  # (K, 3) [m/s] the hull's velocity at the foot

    def take(self, index: IntArray) -> _Gaps:
        """The candidates at ``index``."""
        return _Gaps(*(getattr(self, f.name)[index] for f in fields(self)))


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
    each; when they close faster than the dampers allow, no motion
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
    point not fitting between them. compiled_rows.damper_rows is the compiled twin (the same
    rows, test_kernels compares them).
    """
    nv = state.jacobians.shape[2]
    e = centres.shape[0]
    if e < 2 or points.shape[0] == 0:
        return empty_rows(nv)
    vel = np.zeros_like(centres) if velocities is None else velocities
    pos, units, surface_all, reach = _reach(state, points, point_radii, centres, radii, vel, params)
    if np.count_nonzero(reach.sum(axis=1) >= 2) == 0:
        return empty_rows(nv)
    c = _gaps(pos, units, reach, point_radii, centres, radii, vel)
    if c is None:
        return empty_rows(nv)
    # Candidates that cannot pass the two tests of _hull go first (there t_out <= PINCH_HORIZON and
    # grow <= tau |v_foot|): the Jacobian products and eigen-decompositions are most of the cost,
    # and most candidates (hands that move together, wide gaps) fail here.
    maybe = np.flatnonzero(
        (c.gap - 2.0 * (c.r_j + params.distance) < c.closing * (PINCH_HORIZON + 1.0 / params.damper) + 1e-12)
        & (
            c.surface
            < params.influence
            + params.speed_time * np.sqrt(np.einsum("ki,ki->k", c.v_foot, c.v_foot))
            + 1e-12
        )
    )
    if maybe.shape[0] == 0:
        return empty_rows(nv)
    if maybe.shape[0] < c.qq.shape[0]:
        c = c.take(maybe)
    jac = state.jacobians[points[c.kk]]  # (K, 3, nv)
    normal, caught = _hull(jac, c, v_max, params)
    v_along = np.einsum("ki,ki->k", normal, c.v_foot)
    grow = params.speed_time * np.maximum(0.0, v_along)
    keep = np.flatnonzero(caught & (c.surface < params.influence + grow))
    if keep.shape[0] == 0:
        return empty_rows(nv)
    keep = _nearest_first(keep, c, surface_all)
    margin = params.distance + grow[keep]
    return controllable(
        DamperRows(
            np.einsum("ki,kin->kn", normal[keep], jac[keep]),
            v_along[keep] - params.damper * (c.surface[keep] - margin),
            c.surface[keep],
            margin,
            np.full(keep.shape[0], KIND_PINCH, dtype=np.intp),
            points[c.kk[keep]].astype(np.intp),
            c.a1[keep].astype(np.intp),
        )
    )


def shape_damper_rows(
    scene: Any, pairs: ShapePairs, slot_offset: int, params: SafetyParams, pinch: bool = True
) -> DamperRows:
    """The rows of the shapes of a DamperScene (core/safety/backend.py).

    rows.shape_rows, then (small scenes, ``pinch``) :func:`shape_pinch_rows` with the scene's spheres.
    """
    s = scene
    rows = shape_rows(s.state, s.points, pairs, slot_offset, params)
    if pinch:
        small = s.small  # a big scene's spheres: no pinch rows (as pinch_rows)
        centres, radii = (s.centres, s.radii) if small else (s.centres[:0], s.radii[:0])
        gaps = shape_pinch_rows(
            s.state, s.points, s.point_radii, centres, radii, s.velocities if small else None, pairs,
            slot_offset, s.v_max, params,
        )  # fmt: skip
        rows = stack_rows(rows, gaps)
    return rows


def shape_pinch_rows(
    state: PointState,
    points: IntArray,
    point_radii: FloatArray,
    centres: FloatArray,
    radii: FloatArray,
    velocities: FloatArray | None,
    pairs: ShapePairs,
    slot_offset: int,
    v_max: FloatArray,
    params: SafetyParams,
) -> DamperRows:
    """The pinch rows of the gaps that involve a shape: a shape and a sphere, or two shapes.

    Where the pairs are formed: for each collision point with a shape in pinch reach, the
    shapes are that point's equivalent spheres (core/shapes.py: tangent to the shape at the
    closest point, radius EQUIVALENT_RADIUS, moving with it), put before the sphere
    obstacles ``centres``, ``radii``, ``velocities`` (E of them; none in a big scene), and
    :func:`pinch_rows` runs on that point alone; of its rows, those whose pair has a shape
    are kept (the sphere-sphere ones are the caller's already). Their obstacle slot is
    ``slot_offset + shape``.
    """
    nv = state.jacobians.shape[2]
    s = int(pairs.shape.max()) + 1 if pairs.size else 0
    if s == 0 or s + centres.shape[0] < 2:
        return empty_rows(nv)
    v = pairs.velocities
    if v is None:  # (still shapes: no approach)
        reach = (pairs.distance < params.influence).reshape(-1, s)  # (Mc, S)
    else:
        approach = np.maximum(np.einsum("pi,pi->p", pairs.normal, v), 0.0)
        reach = (pairs.distance - PINCH_HORIZON * approach < params.influence).reshape(-1, s)
    out = empty_rows(nv)
    if centres.shape[0] == 0 and not np.any(np.count_nonzero(reach, axis=1) >= 2):
        return out  # no point has two obstacles in reach (a table alone)
    units = np.zeros((points.shape[0], 0, 3))
    if centres.shape[0]:  # the spheres in pinch reach of each point, and their normals
        still = np.zeros_like(centres) if velocities is None else velocities
        _, units, _, sphere_reach = _reach(state, points, point_radii, centres, radii, still, params)
        units = np.where(sphere_reach[:, :, None], units, 0.0)
    normals = np.where(reach[:, :, None], pairs.normal.reshape(-1, s, 3), 0.0)  # (Mc, S, 3), 0 out of reach
    for j in np.flatnonzero(reach.any(axis=1)).tolist():
        # A pinch needs a shape and another obstacle in reach on opposite sides (n1 . n2 < 0).
        others = np.concatenate((normals[j], units[j]))  # (S + E, 3)
        if not np.any(normals[j] @ others.T < 0.0):
            continue
        rows_j = slice(j * s, (j + 1) * s)  # the pairs of point j, in shape order
        c = np.concatenate((pairs.centres[rows_j], centres))
        r = np.concatenate((pairs.radii[rows_j], radii))
        moving = v is not None or velocities is not None
        vel: FloatArray | None = None
        if moving:
            vs = np.zeros((s, 3)) if v is None else v[rows_j]
            vel = np.concatenate((vs, np.zeros_like(centres) if velocities is None else velocities))
        gaps = pinch_rows(state, points[j : j + 1], point_radii[j : j + 1], c, r, vel, v_max, params)
        mine = gaps.second < s  # the pair's first obstacle is a shape (shapes come first)
        if mine.any():
            g = gaps
            picked = DamperRows(
                g.a[mine], g.b[mine], g.distance[mine], g.margin[mine], g.kind[mine], g.first[mine],
                (slot_offset + g.second[mine]).astype(np.intp),
            )  # fmt: skip
            out = stack_rows(out, picked)
    return out


def _reach(
    state: PointState,
    points: IntArray,
    point_radii: FloatArray,
    centres: FloatArray,
    radii: FloatArray,
    vel: FloatArray,
    params: SafetyParams,
) -> tuple[FloatArray, FloatArray, FloatArray, BoolArray]:
    """(positions (Mc, 3), normals (Mc, E, 3), surface distances (Mc, E), within the pinch reach (Mc, E))."""
    pos = state.positions[points]  # (Mc, 3)
    diff = pos[:, None, :] - centres  # (Mc, E, 3) obstacle -> point
    centre_dist = np.sqrt(np.einsum("mei,mei->me", diff, diff))
    units = diff / np.maximum(centre_dist, EPS_DISTANCE)[:, :, None]
    approach = np.maximum(np.einsum("mei,ei->me", units, vel), 0.0)
    surface_all = centre_dist - point_radii[:, None] - radii  # (Mc, E)
    reach = surface_all - PINCH_HORIZON * approach < params.influence  # (Mc, E) candidates
    return pos, units, surface_all, reach


def _gaps(
    pos: FloatArray,
    units: FloatArray,
    reach: BoolArray,
    point_radii: FloatArray,
    centres: FloatArray,
    radii: FloatArray,
    vel: FloatArray,
) -> _Gaps | None:
    """The points between two obstacles in reach on opposite sides, their foot inside the segment."""
    i1, i2 = np.triu_indices(centres.shape[0], 1)  # (Q,) every pair of obstacles
    seg = centres[i2] - centres[i1]  # (Q, 3)
    length2 = np.maximum(np.einsum("qi,qi->q", seg, seg), EPS_DISTANCE**2)
    frac = np.einsum("qmi,qi->qm", pos[None] - centres[i1][:, None], seg) / length2[:, None]  # (Q, Mc)
    opposite = np.einsum("mqi,mqi->mq", units[:, i1], units[:, i2]) < 0.0  # (Mc, Q)
    cand = (reach[:, i1] & reach[:, i2] & opposite).T & (frac > 0.0) & (frac < 1.0)
    qq, kk = np.nonzero(cand)  # (K,) pair, point
    if qq.shape[0] == 0:
        return None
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
    return _Gaps(qq, kk, a1, a2, f, u, off, dist, r_hull, r_j, surface, gap, closing, v_foot)


def _hull(jac: FloatArray, c: _Gaps, v_max: FloatArray, params: SafetyParams) -> tuple[FloatArray, BoolArray]:
    """(the hull rows' normals (K, 3), the gap closes on the point before it could get out (K,))."""
    across = (jac - c.u[:, :, None] * np.einsum("ki,kin->kn", c.u, jac)[:, None, :]) * v_max  # (K, 3, nv)
    w, vecs = np.linalg.eigh(np.einsum("kin,kjn->kij", across, across))  # ascending
    speed = np.sqrt(np.maximum(w[:, -1], 0.0))  # [m/s] top speed across the gap
    t_out = np.minimum(
        PINCH_HORIZON,
        np.maximum(0.0, c.r_j + c.r_hull + params.distance - c.dist) / np.maximum(speed, ROW_FLOOR),
    )
    caught = (speed > ROW_FLOOR) & (
        c.gap - 2.0 * (c.r_j + params.distance) < c.closing * (t_out + 1.0 / params.damper)
    )
    top = vecs[:, :, -1]  # (K, 3) the direction across the gap the point moves fastest in
    # Towards the point's side; exactly on the segment (|off . top| at round-off) the sign of an
    # eigenvector is the solver's, so there the largest component of top is made positive.
    side = np.einsum("ki,ki->k", c.off, top)
    big = np.take_along_axis(top, np.abs(top).argmax(axis=1)[:, None], axis=1)[:, 0]
    top = np.where(np.where(np.abs(side) > PINCH_SIDE_TOL, side, big)[:, None] >= 0.0, top, -top)
    normal = np.where(
        (c.dist > PINCH_OFFSET)[:, None], c.off / np.maximum(c.dist, EPS_DISTANCE)[:, None], top
    )
    return normal, caught


def _nearest_first(keep: IntArray, c: _Gaps, surface_all: FloatArray) -> IntArray:
    """``keep`` by point, at most PINCH_PAIRS per point, its nearest pairs first."""
    kk, a1, a2 = c.kk, c.a1, c.a2
    keep = keep[np.lexsort((surface_all[kk[keep], a1[keep]] + surface_all[kk[keep], a2[keep]], kk[keep]))]
    first = np.ones(keep.shape[0], dtype=bool)
    first[1:] = kk[keep][1:] != kk[keep][:-1]
    rank = np.arange(keep.shape[0]) - np.maximum.accumulate(np.where(first, np.arange(keep.shape[0]), 0))
    return keep[rank < PINCH_PAIRS]
