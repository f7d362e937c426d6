"""A camera's points into obstacle spheres: crop, remove the robot itself, voxelize, enclose.

:class:`Pipeline` takes the finite points (n, 3) of one cloud in the camera's frame, the
camera's pose in the world (4, 4) and the robot's configuration at the cloud's stamp, and
returns the spheres (:class:`Frame`) that stand for everything else the camera sees:

1. **World frame**: ``p_world = R p + t``.
2. **Crop** to an axis-aligned box around the robot (world frame): the floor, the walls and
   the far background go.
3. **Self-filter**: a point inside one of the robot's collision spheres (the robot file's
   radius > 0 points, at ``q``) grown by ``padding`` is the robot itself and goes, as
   MoveIt's ``padding_offset`` does for its octomap. Points are first tested against the
   bounding box of the grown spheres, so the exact test (n_in, M) runs on the few near the arm.
4. **Voxelize**: each kept point falls into a cube of ``voxel_size``; the occupied cubes are
   ``np.unique`` of their packed integer keys (:func:`voxel_spheres`). Measured against one
   argsort and reduceat over the runs of equal keys (:func:`voxel_spheres_sorted`) by
   ``perception_bench --voxels``: the same on a frame's ~1000 kept points (0.11 ms), np.unique
   faster on dense clouds (100 000 points: 21 against 27 ms).
5. **Spheres**: each occupied voxel becomes the sphere centred at its points' mean with the
   radius of its farthest point (at least ``min_radius``), so the spheres **enclose every kept
   point** (test_pipeline checks it). If there are more than ``max_spheres`` voxels the
   voxel size doubles until there are not (the spheres grow, they still enclose everything):
   the controller's step grows with the number of spheres, and the node says which size it used.
6. **Thickness**: a camera sees the front of an object, and an object coming at the arm from
   the camera's side touches it with its hidden back. Each sphere moves ``thickness / 2``
   away from the camera along its ray and grows by as much (:func:`thicken`: it still
   contains the old one), so what lies up to ``thickness`` behind a seen surface is occupied.
   Measured (``perception_bench --push 3``, 640 x 480 at 30 Hz): a 12 cm ball pushed at the
   forearm at 0.5 m/s, seen only through the camera, hits it by 7-9 mm on two seeds of three
   without (thickness 0) and is kept 57-74 mm clear with the default 6 cm (at 320 x 240:
   hits by 24 mm, kept 43-46 mm clear).

A whole frame is one output: each message replaces the whole cloud, so space that was freed
(an object taken out of view) is free in the next message.
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np
import numpy.typing as npt

from reldist_ros.core.exceptions import InvalidParameter
from reldist_ros.core.obstacles import MAX_OBSTACLE_RADIUS
from reldist_ros.core.robot import RobotModel

FloatArray = npt.NDArray[np.float64]
Float32Array = npt.NDArray[np.float32]

MAX_COARSENINGS = 8  # voxel size doublings at most (x256) before the sphere count is accepted


@dataclass(frozen=True)
class PipelineConfig:
    """The pipeline's numbers [m]; :meth:`check` says what is wrong with them."""

    crop_lower: tuple[float, float, float] = (-1.5, -1.5, -0.05)  # world frame
    crop_upper: tuple[float, float, float] = (1.5, 1.5, 2.0)
    padding: float = 0.03  # added to every robot sphere's radius for the self-filter
    voxel_size: float = 0.05
    max_spheres: int = 200
    min_radius: float = 0.01  # a voxel with one point still gets a sphere of this radius
    thickness: float = 0.06  # what lies behind a seen surface, along the camera's ray, is occupied this deep

    def check(self) -> PipelineConfig:
        """Self, or InvalidParameter naming the bad value."""
        lo, hi = np.asarray(self.crop_lower, float), np.asarray(self.crop_upper, float)
        if lo.shape != (3,) or hi.shape != (3,) or not (np.all(np.isfinite(lo)) and np.all(np.isfinite(hi))):
            raise InvalidParameter(
                f"crop box must be 3 finite numbers each, got {self.crop_lower}, {self.crop_upper}"
            )
        if np.any(hi <= lo):
            raise InvalidParameter(
                f"crop_upper {list(self.crop_upper)} must exceed crop_lower {list(self.crop_lower)}"
            )
        if not (math.isfinite(self.padding) and 0.0 <= self.padding <= 1.0):
            raise InvalidParameter(f"self_filter_padding={self.padding} must be in [0, 1] m")
        if not (math.isfinite(self.voxel_size) and 0.001 <= self.voxel_size <= 1.0):
            raise InvalidParameter(f"voxel_size={self.voxel_size} must be in [0.001, 1] m")
        if not 1 <= self.max_spheres <= 100_000:
            raise InvalidParameter(f"max_spheres={self.max_spheres} must be in [1, 100000]")
        if not (math.isfinite(self.thickness) and 0.0 <= self.thickness <= 1.0):
            raise InvalidParameter(f"thickness={self.thickness} must be in [0, 1] m")
        if not (math.isfinite(self.min_radius) and 0.0 < self.min_radius <= self.voxel_size):
            raise InvalidParameter(f"min_radius={self.min_radius} must be in (0, voxel_size] m")
        return self


@dataclass(frozen=True)
class Frame:
    """One cloud's result: the spheres (world frame) and what each stage kept."""

    centres: FloatArray  # (k, 3) [m]
    radii: FloatArray  # (k,) [m]
    points_in: int  # finite points of the cloud
    cropped: int  # removed by the crop box
    self_filtered: int  # removed as the robot
    voxel_size: float  # [m] the size used (voxel_size, or coarser to stay within max_spheres)

    @property
    def kept(self) -> int:
        """Points the spheres enclose."""
        return self.points_in - self.cropped - self.self_filtered

    @property
    def spheres(self) -> int:
        """Spheres out."""
        return int(self.radii.shape[0])


class Pipeline:
    """Points of one camera into obstacle spheres, for one robot (see the module docstring)."""

    def __init__(self, model: RobotModel, config: PipelineConfig | None = None) -> None:
        self.model = model
        self.config = (config or PipelineConfig()).check()
        self._collision = np.flatnonzero(model.radii > 0)  # the robot's collision spheres
        self._lo = np.asarray(self.config.crop_lower, dtype=np.float32)
        self._hi = np.asarray(self.config.crop_upper, dtype=np.float32)

    def robot_spheres(self, q: npt.ArrayLike) -> tuple[FloatArray, FloatArray]:
        """Centres (M, 3) [m] and radii (M,) [m] of the robot's collision spheres at ``q``, padded."""
        state = self.model.compute(q)
        idx = self._collision
        return np.array(state.positions[idx]), self.model.radii[idx] + self.config.padding

    def process(self, points: Float32Array, world_from_cloud: FloatArray, q: npt.ArrayLike | None) -> Frame:
        """The spheres of one cloud's finite ``points`` (n, 3) [m], camera frame.

        ``world_from_cloud`` (4, 4) is the cloud frame's pose in the world; ``q`` the robot's
        configuration at the cloud's stamp (None: no self-filter, for a cloud without the robot).
        """
        n_in = int(points.shape[0])
        rot = np.asarray(world_from_cloud[:3, :3], dtype=np.float32)
        p = points @ rot.T + np.asarray(world_from_cloud[:3, 3], dtype=np.float32)  # (n, 3) world
        inside = np.all((p >= self._lo) & (p <= self._hi), axis=1)
        p = p[inside]
        n_crop = n_in - int(p.shape[0])
        n_self = 0
        if q is not None and p.shape[0]:
            keep = self._outside_robot(p, q)
            n_self = int(p.shape[0] - np.count_nonzero(keep))
            p = p[keep]
        centres, radii, size = self._spheres(p)
        if self.config.thickness > 0 and radii.shape[0]:
            centres, radii = thicken(centres, radii, world_from_cloud[:3, 3], self.config.thickness)
        return Frame(centres, radii, n_in, n_crop, n_self, size)

    def _outside_robot(self, p: Float32Array, q: npt.ArrayLike) -> npt.NDArray[np.bool_]:
        """(n,) True where a point lies outside every grown robot sphere."""
        centres, radii = self.robot_spheres(q)
        keep = np.ones(p.shape[0], dtype=bool)
        lo = (centres - radii[:, None]).min(axis=0)
        hi = (centres + radii[:, None]).max(axis=0)
        near = np.flatnonzero(np.all((p >= lo) & (p <= hi), axis=1))
        if near.size:
            pn = p[near].astype(np.float64)  # (n_near, 3)
            # |p - c|^2 = |p|^2 - 2 p.c + |c|^2: one (n_near, 3) @ (3, M) product
            d2 = (
                np.einsum("ij,ij->i", pn, pn)[:, None]
                - 2.0 * (pn @ centres.T)
                + np.einsum("ij,ij->i", centres, centres)
            )
            keep[near[np.any(d2 < radii**2, axis=1)]] = False
        return keep

    def _spheres(self, p: Float32Array) -> tuple[FloatArray, FloatArray, float]:
        size = self.config.voxel_size
        centres, radii = voxel_spheres(p, size, self._lo, self.config.min_radius)
        for _ in range(MAX_COARSENINGS):
            if radii.shape[0] <= self.config.max_spheres:
                break
            size *= 2.0
            centres, radii = voxel_spheres(p, size, self._lo, self.config.min_radius)
        return centres, radii, size


def thicken(
    centres: FloatArray, radii: FloatArray, eye: npt.ArrayLike, thickness: float
) -> tuple[FloatArray, FloatArray]:
    """Spheres moved ``thickness / 2`` away from ``eye`` along their rays and grown by as much.

    A camera sees the front of an object only; what lies behind it, out to ``thickness``,
    becomes part of the sphere. Each new sphere contains its old one (moved by d, grown by d),
    so the spheres still enclose every kept point.
    """
    ray = centres - np.asarray(eye, dtype=float)
    ray /= np.maximum(np.linalg.norm(ray, axis=1, keepdims=True), 1e-9)
    half = 0.5 * thickness
    return centres + half * ray, np.minimum(radii + half, MAX_OBSTACLE_RADIUS)


def voxel_keys(p: Float32Array, size: float, origin: npt.ArrayLike) -> npt.NDArray[np.int64]:
    """(n,) one int64 key per point: its voxel's integer indices (i, j, k) from ``origin``, packed."""
    ijk = np.floor((p - np.asarray(origin, dtype=np.float32)) * np.float32(1.0 / size)).astype(np.int64)
    ijk -= ijk.min(axis=0)  # non-negative whatever the origin
    span = ijk.max(axis=0) + 1
    return np.asarray(ijk[:, 0] + span[0] * (ijk[:, 1] + span[1] * ijk[:, 2]), dtype=np.int64)


def voxel_spheres_sorted(
    p: Float32Array, size: float, origin: npt.ArrayLike, min_radius: float
) -> tuple[FloatArray, FloatArray]:
    """:func:`voxel_spheres` by one argsort of the keys and reduceat over their runs (the alternative).

    The runs of equal sorted keys are the voxels; their means and farthest points by
    ``np.add.reduceat`` / ``np.maximum.reduceat`` over the runs.
    """
    n = int(p.shape[0])
    if n == 0:
        return np.zeros((0, 3)), np.zeros(0)
    keys = voxel_keys(p, size, origin)
    order = np.argsort(keys)  # quicksort: 5x faster than a stable sort here, and order within a voxel is free
    ks = keys[order]
    new_voxel = ks[1:] != ks[:-1]
    starts = np.concatenate(([0], np.flatnonzero(new_voxel) + 1))
    counts = np.diff(np.append(starts, n))
    ps = p[order].astype(np.float64)  # float64 sums: exact enough for any cloud size
    centres = np.add.reduceat(ps, starts, axis=0) / counts[:, None]
    voxel = np.concatenate(([0], np.cumsum(new_voxel)))  # (n,) the voxel of each sorted point
    dist = np.linalg.norm(ps - centres[voxel], axis=1)
    radii = np.maximum(np.maximum.reduceat(dist, starts), min_radius)
    # float32 points: the enclosing radius gets a margin of their rounding (1e-6 relative)
    radii = np.minimum(radii * (1.0 + 1e-5) + 1e-6, MAX_OBSTACLE_RADIUS)
    return centres, radii


def voxel_spheres(
    p: Float32Array, size: float, origin: npt.ArrayLike, min_radius: float
) -> tuple[FloatArray, FloatArray]:
    """Centres (k, 3) and radii (k,) [m] of one sphere per occupied voxel, enclosing its points.

    ``np.unique`` of the packed voxel keys gives the voxels and each point's voxel; the means
    by ``np.bincount``, the farthest point of each by ``np.maximum.at``.
    """
    if p.shape[0] == 0:
        return np.zeros((0, 3)), np.zeros(0)
    keys = voxel_keys(p, size, origin)
    _, inverse, counts = np.unique(keys, return_inverse=True, return_counts=True)
    ps = p.astype(np.float64)
    k = counts.shape[0]
    sums = np.stack([np.bincount(inverse, weights=ps[:, i], minlength=k) for i in range(3)], axis=1)
    centres = sums / counts[:, None]
    dist = np.linalg.norm(ps - centres[inverse], axis=1)
    far = np.zeros(k)
    np.maximum.at(far, inverse, dist)
    radii = np.maximum(far, min_radius)
    radii = np.minimum(radii * (1.0 + 1e-5) + 1e-6, MAX_OBSTACLE_RADIUS)
    return centres, radii
