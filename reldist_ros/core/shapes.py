"""Obstacle shapes with exact distances: oriented boxes, cylinders and spheres (issue #20).

A :class:`ShapeSet` holds the obstacles that are not plain spheres of the
:class:`~reldist_ros.core.obstacles.ObstacleSet` fast path: oriented boxes (a Marker CUBE),
cylinders (a Marker CYLINDER, axis along the local z) and the spheres of a static scene. For
a point p, :func:`signed_distance` gives the signed distance sd of p to each shape
(negative inside) and the outward normal n = d(sd)/dp, in closed form::

    box (half extents h, q = R^T (p - c)):   a = |q| - h
        outside (some a_i > 0): sd = |max(a, 0)|,  n = R (sign(q) max(a, 0)) / sd
        inside:                 sd = max_i a_i,    n = R (sign(q_k) e_k), k = argmax a
    cylinder (radius r, half height h):  rho = |(q_x, q_y)|, u = (q_x, q_y) / rho
        outside: sd = |(max(rho - r, 0), max(|q_z| - h, 0))|, n = R (u e_r, sign(q_z) e_z) / sd
        inside:  sd = max(rho - r, |q_z| - h), n along u or sign(q_z) z, whichever is nearer
    sphere (radius r):  sd = |p - c| - r,  n = (p - c) / |p - c|

A shape is convex, so by the envelope theorem d(sd)/dp = n and every row the sphere code
builds from (d, n, v_e) is exact for a shape with its (sd - r_j, n, v_e). :meth:`ShapeSet.resolve`
computes this geometry once per state for every (collision point, shape) pair
(:class:`ShapePairs`) and writes it as an *equivalent sphere* per pair, centre
``p - n (sd + R)``, radius R: the sphere tangent to the shape at the closest point, on the
shape's side, so that the sphere formulas (obstacle edges, damper rows, pinch rows,
clearance) give the shape's exact distance and normal. The velocity of the closest point is
the shape's linear velocity (from the tracker's finite differences; a rotation is not
estimated: a rotating shape is seen as a sequence of poses).
"""

from __future__ import annotations

from collections.abc import Hashable, Iterator
from dataclasses import dataclass

import numpy as np
import numpy.typing as npt

from reldist_ros.core import kernels
from reldist_ros.core.exceptions import InvalidInput
from reldist_ros.core.obstacles import MAX_OBSTACLE_RADIUS
from reldist_ros.core.robot import PointState

FloatArray = npt.NDArray[np.float64]
IntArray = npt.NDArray[np.intp]

SPHERE, BOX, CYLINDER = 0, 1, 2  # shape kinds (codes of ShapeSet.kinds)
KIND_NAMES = {"sphere": SPHERE, "box": BOX, "cylinder": CYLINDER}
EQUIVALENT_RADIUS = 0.05  # [m] radius R of the equivalent spheres (the pinch hull's end at a shape)
MAX_SHAPE_SIZE = 2 * MAX_OBSTACLE_RADIUS  # [m] an edge or diameter longer than this is absurd
EPS = 1e-12  # [m] below this a direction is undefined (a fixed one is taken)
# |R^T R - I| allowed of a shape's rotation (np.allclose's atol 1e-6 + rtol 1e-5 |I|, written
# out: allclose took 40 us a shape, most of a tracked person's update)
_ORTHONORMAL_TOL = 1e-6 + 1e-5 * np.eye(3)
COVER_SPACING = 0.05  # [m] the planner's sphere cover of a box or cylinder: cells at most this long


def signed_distance(
    points: FloatArray, kinds: IntArray, centres: FloatArray, rotations: FloatArray, half: FloatArray
) -> tuple[FloatArray, FloatArray]:
    """(sd (N, S) [m], outward normals (N, S, 3)) of the points (N, 3) to the shapes.

    ``kinds`` (S,) SPHERE/BOX/CYLINDER, ``centres`` (S, 3) [m], ``rotations`` (S, 3, 3) (local
    to world), ``half`` (S, 3) [m]: a box's half extents, (r, r, half height) of a cylinder,
    (r, r, r) of a sphere. sd < 0 inside; the normal is the gradient of sd (unit).
    """
    n, s = points.shape[0], centres.shape[0]
    d = points[:, None, :] - centres[None, :, :]  # (N, S, 3) world
    q = np.einsum("nsi,sij->nsj", d, rotations)  # (N, S, 3) local: R^T d
    sd = np.zeros((n, s))
    nl = np.zeros((n, s, 3))
    for kind, fn in ((BOX, _box), (CYLINDER, _cylinder), (SPHERE, _sphere)):
        cols = np.flatnonzero(kinds == kind)
        if cols.size:
            sd[:, cols], nl[:, cols] = fn(q[:, cols], half[cols])
    return sd, np.einsum("sij,nsj->nsi", rotations, nl)


def _sign(x: FloatArray) -> FloatArray:
    """+1 where x >= 0, else -1 (a point on a symmetry plane takes the + side)."""
    return np.where(x >= 0.0, 1.0, -1.0)


def _box(q: FloatArray, h: FloatArray) -> tuple[FloatArray, FloatArray]:
    a = np.abs(q) - h  # (N, K, 3)
    out = np.maximum(a, 0.0)
    out_len = np.sqrt(np.einsum("nki,nki->nk", out, out))
    outside = out_len > 0.0
    sign = _sign(q)
    n_out = sign * out / np.maximum(out_len, EPS)[:, :, None]
    k = a.argmax(axis=2)
    n_in = (np.arange(3) == k[:, :, None]) * sign
    return np.where(outside, out_len, a.max(axis=2)), np.where(outside[:, :, None], n_out, n_in)


def _cylinder(q: FloatArray, h: FloatArray) -> tuple[FloatArray, FloatArray]:
    r, hz = h[:, 0], h[:, 2]
    rho = np.hypot(q[:, :, 0], q[:, :, 1])
    axis = rho <= EPS  # on the axis: the radial direction is taken along local x
    ux = np.where(axis, 1.0, q[:, :, 0] / np.maximum(rho, EPS))
    uy = np.where(axis, 0.0, q[:, :, 1] / np.maximum(rho, EPS))
    sz = _sign(q[:, :, 2])
    dr, dz = rho - r, np.abs(q[:, :, 2]) - hz
    er, ez = np.maximum(dr, 0.0), np.maximum(dz, 0.0)
    out_len = np.hypot(er, ez)
    outside = out_len > 0.0
    inv = 1.0 / np.maximum(out_len, EPS)
    n_out = np.stack((ux * er * inv, uy * er * inv, sz * ez * inv), axis=2)
    radial = dr >= dz
    n_in = np.stack((ux * radial, uy * radial, sz * ~radial), axis=2)
    return np.where(outside, out_len, np.maximum(dr, dz)), np.where(outside[:, :, None], n_out, n_in)


def _sphere(q: FloatArray, h: FloatArray) -> tuple[FloatArray, FloatArray]:
    dist = np.sqrt(np.einsum("nki,nki->nk", q, q))
    unit = q / np.maximum(dist, EPS)[:, :, None]
    unit[..., 0] = np.where(dist <= EPS, 1.0, unit[..., 0])
    return dist - h[:, 0], unit


def distances(
    points: FloatArray, kinds: IntArray, centres: FloatArray, rotations: FloatArray, half: FloatArray
) -> tuple[FloatArray, FloatArray]:
    """:func:`signed_distance`, by its compiled twin (kernels.shape_distances) when numba runs."""
    if kernels.ACTIVE.numba:
        return kernels.shape_distances(points, kinds, centres, rotations, half, EPS)
    return signed_distance(points, kinds, centres, rotations, half)


@dataclass(frozen=True)
class ShapePairs:
    """The exact geometry of every (collision point, shape) pair at one state (P = Mc S pairs).

    Pair i is collision point ``point[i]`` (an index into the collision points, not the robot
    points) and shape slot ``shape[i]``, in the order ``j * S + s``.
    """

    point: IntArray  # (P,) collision point (index into the collision points)
    shape: IntArray  # (P,) shape slot
    distance: FloatArray  # (P,) [m] sd - r_j: the surface distance of the point's sphere
    normal: FloatArray  # (P, 3) outward unit normal of the shape at the closest point
    closest: FloatArray  # (P, 3) [m] the closest point on the shape's surface
    centres: FloatArray  # (P, 3) [m] the equivalent spheres' centres p - n (sd + R)
    radii: FloatArray  # (P,) [m] their radii R
    velocities: FloatArray | None  # (P, 3) [m/s] of the closest point; None: no shape moves
    w_safe: FloatArray  # (P,)
    # With a lookahead L and a moving shape: sd - r_j and the normal (P,), (P, 3) of the shape
    # moved on by L v (the obstacle edges take the nearer); None otherwise.
    ahead_distance: FloatArray | None = None
    ahead_normal: FloatArray | None = None

    @property
    def size(self) -> int:
        """Number of pairs P."""
        return int(self.point.shape[0])


@dataclass(frozen=True)
class Shape:
    """One shape obstacle (see the module docstring); ``half`` as :func:`signed_distance` takes it."""

    key: Hashable
    kind: int  # SPHERE, BOX or CYLINDER
    centre: tuple[float, float, float]  # [m] world frame
    rotation: tuple[tuple[float, float, float], ...]  # (3, 3) local to world
    half: tuple[float, float, float]  # [m]
    velocity: tuple[float, float, float]  # [m/s]
    static: bool  # a scene's: never expires, stays through a DELETEALL


def half_extents(kind: int, size: npt.ArrayLike) -> FloatArray:
    """``half`` (3,) [m] of a shape of marker scale ``size``; InvalidInput naming a bad size.

    Box: x, y, z; cylinder: diameter x (= y), height z; sphere: diameter x.
    """
    s = np.asarray(size, dtype=float).reshape(-1)
    if s.shape != (3,) or not np.all(np.isfinite(s)) or not np.all(s[: 1 if kind == SPHERE else 3] > 0):
        raise InvalidInput(f"shape size must be 3 finite numbers > 0, got {s.tolist()}")
    if np.any(s[: 1 if kind == SPHERE else 3] > MAX_SHAPE_SIZE):
        raise InvalidInput(f"shape size {s.tolist()} has a side over {MAX_SHAPE_SIZE} m")
    if kind == BOX:
        return 0.5 * s
    if kind == CYLINDER:
        return np.array([0.5 * s[0], 0.5 * s[0], 0.5 * s[2]])
    return np.full(3, 0.5 * s[0])


class ShapeSet:
    """Shape obstacles in parallel arrays (few of them: tables, limbs): swap-remove, one version.

    ``kinds`` (S,), ``centres`` (S, 3), ``rotations`` (S, 3, 3), ``half`` (S, 3),
    ``velocities`` (S, 3), ``w_safe`` (S,), ``static`` (S,) are the slots.
    """

    def __init__(self) -> None:
        """An empty set."""
        self.keys: list[Hashable] = []
        self._slot: dict[Hashable, int] = {}
        self.kinds = np.zeros(0, dtype=np.intp)
        self.centres = np.zeros((0, 3))
        self.rotations = np.zeros((0, 3, 3))
        self.half = np.zeros((0, 3))
        self.velocities = np.zeros((0, 3))
        self.w_safe = np.zeros(0)
        self.static = np.zeros(0, dtype=bool)
        self.version = 0
        self._resolved: tuple[PointState, int, IntArray, float, ShapePairs] | None = None
        self._tiled: tuple[tuple[int, int], IntArray, IntArray, FloatArray, FloatArray | None] | None = None
        self._cover: tuple[tuple[int, float], FloatArray, FloatArray] | None = None

    def __len__(self) -> int:
        """Number of shapes S."""
        return len(self.keys)

    def __contains__(self, key: object) -> bool:
        """Whether a shape of this key exists."""
        return key in self._slot

    def __iter__(self) -> Iterator[Shape]:
        """The shapes, in slot order."""
        for i, key in enumerate(self.keys):
            c, v, h = self.centres[i], self.velocities[i], self.half[i]
            yield Shape(
                key, int(self.kinds[i]), (c[0], c[1], c[2]),
                tuple((float(r[0]), float(r[1]), float(r[2])) for r in self.rotations[i]),
                (h[0], h[1], h[2]), (v[0], v[1], v[2]), bool(self.static[i]),
            )  # fmt: skip

    @property
    def moving(self) -> bool:
        """Whether some shape has a velocity."""
        return bool(self.velocities.any())

    def upsert(
        self,
        key: Hashable,
        kind: int,
        centre: npt.ArrayLike,
        rotation: npt.ArrayLike,
        half: npt.ArrayLike,
        w_safe: float,
        velocity: npt.ArrayLike = (0.0, 0.0, 0.0),
        static: bool = False,
    ) -> bool:
        """Add shape ``key`` or move/resize it; True when it was added. InvalidInput if a value is bad."""
        c = np.asarray(centre, dtype=float).reshape(-1)
        r = np.asarray(rotation, dtype=float).reshape(-1)
        h = np.asarray(half, dtype=float).reshape(-1)
        v = np.asarray(velocity, dtype=float).reshape(-1)
        if kind not in (SPHERE, BOX, CYLINDER):
            raise InvalidInput(f"shape {key!r}: unknown kind {kind}")
        if c.shape != (3,) or v.shape != (3,) or not (np.all(np.isfinite(c)) and np.all(np.isfinite(v))):
            raise InvalidInput(f"shape {key!r}: centre and velocity must be 3 finite numbers")
        rot = r.reshape(3, 3) if r.shape == (9,) else None
        if rot is None or not np.all(np.abs(rot.T @ rot - np.eye(3)) <= _ORTHONORMAL_TOL):  # (NaN: not <=)
            raise InvalidInput(f"shape {key!r}: rotation must be a 3x3 rotation matrix")
        if h.shape != (3,) or not (np.all(np.isfinite(h)) and np.all(h > 0) and np.all(h <= MAX_SHAPE_SIZE)):
            raise InvalidInput(f"shape {key!r}: half extents must be 3 numbers in (0, {MAX_SHAPE_SIZE}]")
        if not (np.isfinite(w_safe) and w_safe > 0):
            raise InvalidInput(f"shape {key!r}: w_safe must be > 0, got {w_safe}")
        i = self._slot.get(key)
        added = i is None
        if i is None:
            i = self._slot[key] = len(self.keys)
            self.keys.append(key)
            self.kinds = np.append(self.kinds, kind)
            self.centres = np.vstack((self.centres, c))
            self.rotations = np.concatenate((self.rotations, rot[None]))
            self.half = np.vstack((self.half, h))
            self.velocities = np.vstack((self.velocities, v))
            self.w_safe = np.append(self.w_safe, float(w_safe))
            self.static = np.append(self.static, bool(static))
        else:
            self.kinds[i], self.centres[i], self.rotations[i] = kind, c, rot
            self.half[i], self.velocities[i], self.w_safe[i], self.static[i] = h, v, w_safe, static
        self.version += 1
        return added

    def move(self, keys: list[Hashable], centres: FloatArray) -> None:
        """New centres (n, 3) of shapes in the set (unknown keys skipped): the extrapolation."""
        for key, c in zip(keys, centres, strict=True):
            i = self._slot.get(key)
            if i is not None:
                self.centres[i] = c
                self.version += 1

    def remove(self, key: Hashable) -> bool:
        """Remove shape ``key`` (the last slot fills the hole); False if there is none."""
        i = self._slot.pop(key, None)
        if i is None:
            return False
        last = len(self.keys) - 1
        if i != last:
            moved = self.keys[last]
            self.keys[i] = moved
            self._slot[moved] = i
            for buf in (self.kinds, self.centres, self.rotations, self.half, self.velocities):
                buf[i] = buf[last]
            self.w_safe[i], self.static[i] = self.w_safe[last], self.static[last]
        self.keys.pop()
        self.kinds, self.centres, self.rotations = (
            self.kinds[:last],
            self.centres[:last],
            self.rotations[:last],
        )
        self.half, self.velocities = self.half[:last], self.velocities[:last]
        self.w_safe, self.static = self.w_safe[:last], self.static[:last]
        self.version += 1
        return True

    def clear(self, keep_static: bool = True) -> None:
        """Remove every shape (but a scene's, unless ``keep_static`` is False)."""
        for key in [
            k for k, s in zip(self.keys, self.static.tolist(), strict=True) if not (s and keep_static)
        ]:
            self.remove(key)

    def _compiled(self, positions: FloatArray, point_radii: FloatArray, lookahead: float) -> ShapePairs:
        """:meth:`resolve`'s pairs by kernels.shape_pairs (one pass)."""
        mc, s = positions.shape[0], len(self.keys)
        moving = self.moving
        ahead = lookahead > 0.0 and moving
        d, n, closest, centres, radii, ahead_d, ahead_n = kernels.shape_pairs(
            positions, point_radii, self.kinds, self.centres, self.rotations, self.half, self.velocities,
            ahead, lookahead, EQUIVALENT_RADIUS, EPS,
        )  # fmt: skip
        tiled = self._tiled
        if tiled is None or tiled[0] != (mc, self.version):  # the pairs' indices, w_safe, velocities
            tiled = self._tiled = (
                (mc, self.version), np.repeat(np.arange(mc, dtype=np.intp), s),
                np.tile(np.arange(s, dtype=np.intp), mc), np.tile(self.w_safe, mc),
                np.tile(self.velocities, (mc, 1)) if moving else None,
            )  # fmt: skip
        return ShapePairs(
            point=tiled[1], shape=tiled[2],
            distance=d, normal=n, closest=closest, centres=centres, radii=radii,
            velocities=tiled[4], w_safe=tiled[3],
            ahead_distance=ahead_d if ahead else None,
            ahead_normal=ahead_n if ahead else None,
        )  # fmt: skip

    def cover(self, spacing: float = COVER_SPACING) -> tuple[FloatArray, FloatArray]:
        """Spheres (centres (K, 3) [m], radii (K,) [m]) that enclose every shape: for the planner.

        The planner's validity checker (core/planner.py) knows spheres only: a box is covered
        by a grid of spheres at most ``spacing`` apart along each edge, each enclosing its cell
        (so a thin slab is thickened by less than spacing / sqrt(2)); a cylinder by the spheres
        of its enclosing box's grid that reach it; a sphere is itself. Cached per version.
        """
        cached = self._cover
        if cached is not None and cached[0] == (self.version, spacing):
            return cached[1], cached[2]
        centres, radii = [np.zeros((0, 3))], [np.zeros(0)]
        for kind, c, rot, h in zip(self.kinds.tolist(), self.centres, self.rotations, self.half, strict=True):
            if kind == SPHERE:
                centres.append(c[None])
                radii.append(h[:1].copy())
                continue
            n = np.maximum(1, np.ceil(2.0 * h / spacing)).astype(int)  # cells along each edge
            cell = 2.0 * h / n
            axes = [(np.arange(k) + 0.5) * w - hh for k, w, hh in zip(n.tolist(), cell, h, strict=True)]
            local = np.stack(np.meshgrid(*axes, indexing="ij"), axis=-1).reshape(-1, 3)
            r = 0.5 * float(np.linalg.norm(cell))
            if kind == CYLINDER:  # the cells that reach the cylinder
                local = local[np.hypot(local[:, 0], local[:, 1]) - r <= h[0]]
            centres.append(c + local @ rot.T)
            radii.append(np.full(local.shape[0], r))
        out = np.concatenate(centres), np.concatenate(radii)
        self._cover = ((self.version, spacing), out[0], out[1])
        return out

    def signed_distances(self, points: FloatArray) -> tuple[FloatArray, FloatArray]:
        """(sd (N, S), normals (N, S, 3)) of ``points`` (N, 3) to every shape (:func:`signed_distance`)."""
        return distances(np.ascontiguousarray(points), self.kinds, self.centres, self.rotations, self.half)

    def resolve(
        self, state: PointState, points: IntArray, point_radii: FloatArray, lookahead: float = 0.0
    ) -> ShapePairs:
        """The geometry of every (collision point, shape) pair at ``state``, computed once per state.

        ``points`` (Mc,) the collision points (robot point indices), ``point_radii`` (Mc,) [m];
        ``lookahead`` [s]: also the distances to the shapes moved on by their velocity this far.
        The obstacle edges, the damper and pinch rows and the clearance of one state all read
        the same pairs: the set keeps the last state's (until it changes).
        """
        cached = self._resolved
        if (
            cached is not None and cached[0] is state and cached[1] == self.version and cached[2] is points
            and cached[3] == lookahead
        ):  # fmt: skip
            return cached[4]
        positions = state.positions[points]  # (Mc, 3)
        mc, s = positions.shape[0], len(self.keys)
        if kernels.ACTIVE.numba:
            pairs = self._compiled(positions, point_radii, lookahead)
            self._resolved = (state, self.version, points, lookahead, pairs)
            return pairs
        sd, normal = self.signed_distances(positions)  # (Mc, S), (Mc, S, 3)
        radius = np.maximum(EQUIVALENT_RADIUS, EQUIVALENT_RADIUS - sd)  # R > -sd: centre on the shape's side
        p = positions[:, None, :]
        ahead_d = ahead_n = None
        if lookahead > 0.0 and self.moving:
            moved = self.centres + lookahead * self.velocities
            sd_a, n_a = distances(positions, self.kinds, moved, self.rotations, self.half)
            ahead_d, ahead_n = (sd_a - point_radii[:, None]).reshape(-1), n_a.reshape(-1, 3)
        pairs = ShapePairs(
            point=np.repeat(np.arange(mc, dtype=np.intp), s),
            shape=np.tile(np.arange(s, dtype=np.intp), mc),
            distance=(sd - point_radii[:, None]).reshape(-1),
            normal=normal.reshape(-1, 3),
            closest=(p - normal * sd[:, :, None]).reshape(-1, 3),
            centres=(p - normal * (sd + radius)[:, :, None]).reshape(-1, 3),
            radii=radius.reshape(-1),
            velocities=np.tile(self.velocities, (mc, 1)) if self.moving else None,
            w_safe=np.tile(self.w_safe, mc),
            ahead_distance=ahead_d,
            ahead_normal=ahead_n,
        )
        self._resolved = (state, self.version, points, lookahead, pairs)
        return pairs
