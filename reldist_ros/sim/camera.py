"""A simulated depth camera: PyBullet's depth buffer of a world deprojected into an optical-frame cloud.

:class:`DepthCamera` renders a :class:`~reldist_ros.sim.world.World` (the robot and its
obstacles, CPU renderer: no GPU here) from a pose given as x y z qx qy qz qw of its optical
frame in the world (``camera_depth_optical_frame``: z forward, x right, y down; the numbers
``static_transform_publisher`` takes, the perception node's ``camera_pose``) with a pinhole
of vertical field of view ``fov`` and square pixels, and turns the depth buffer into points
(height, width, 3) [m] in the optical frame, NaN where nothing was hit (as depth_image_proc
writes a pixel without depth).

Deprojection. OpenGL stores d in [0, 1], non-linear in the distance: the eye-space depth is
``z = far * near / (far - (far - near) * d)`` (d = 1 is the far plane: no hit). The pixel at
row v, column u has its centre at ``(u + 0.5, v + 0.5)``; with ``f = (height / 2) /
tan(fov / 2)`` the point is ``x = (u + 0.5 - width / 2) / f * z``, ``y = (v + 0.5 - height / 2)
/ f * z``. test_camera checks it against PyBullet's own rayTest at a few pixels.
"""

from __future__ import annotations

import math
from collections.abc import Sequence
from dataclasses import dataclass

import numpy as np
import numpy.typing as npt
import pybullet as pb

from reldist_ros.core.config import quaternion_matrix
from reldist_ros.core.exceptions import InvalidParameter
from reldist_ros.sim.world import World

FloatArray = npt.NDArray[np.float64]
Float32Array = npt.NDArray[np.float32]

FAR_FRACTION = 0.999  # a depth beyond this fraction of far is the far plane: no hit


@dataclass(frozen=True)
class Intrinsics:
    """Image size [pixels], vertical field of view [deg], near and far planes [m]."""

    width: int = 640
    height: int = 480
    fov: float = 58.0  # a RealSense D435's depth: 58 deg vertical at 640 x 480 (87 x 58)
    near: float = 0.1
    far: float = 5.0

    def check(self) -> Intrinsics:
        """Self, or InvalidParameter naming the bad value."""
        if not (8 <= self.width <= 4096 and 8 <= self.height <= 4096):
            raise InvalidParameter(
                f"camera image {self.width} x {self.height} must be 8..4096 pixels each way"
            )
        if not 1.0 <= self.fov <= 170.0:
            raise InvalidParameter(f"fov={self.fov} must be in [1, 170] deg")
        if not 0.0 < self.near < self.far <= 1000.0:
            raise InvalidParameter(f"need 0 < near ({self.near}) < far ({self.far}) <= 1000 m")
        return self

    @property
    def focal(self) -> float:
        """[pixels] f, the same along both axes (square pixels)."""
        return 0.5 * self.height / math.tan(math.radians(self.fov) / 2.0)


def optical_pose(pose: Sequence[float]) -> FloatArray:
    """(4, 4) of x y z qx qy qz qw (the quaternion normalised); InvalidParameter unless finite and unit."""
    v = [float(x) for x in pose]
    if len(v) != 7 or not all(math.isfinite(x) for x in v):
        raise InvalidParameter(f"camera_pose={list(pose)} must be 7 finite numbers: x y z qx qy qz qw")
    norm = math.sqrt(sum(x * x for x in v[3:]))
    if abs(norm - 1.0) > 1e-3:
        raise InvalidParameter(f"camera_pose: quaternion {v[3:]} is not a unit quaternion (norm {norm:.6f})")
    out = np.eye(4)
    out[:3, :3] = quaternion_matrix([x / norm for x in v[3:]])
    out[:3, 3] = v[:3]
    return out


class DepthCamera:
    """A depth camera at a fixed pose in ``world`` (see the module docstring)."""

    def __init__(self, world: World, pose: Sequence[float], intrinsics: Intrinsics | None = None) -> None:
        self.world = world
        self.intrinsics = k = (intrinsics or Intrinsics()).check()
        self.world_from_optical = optical_pose(pose)
        rot, eye = self.world_from_optical[:3, :3], self.world_from_optical[:3, 3]
        # OpenGL camera: looks along optical z, its up is optical -y.
        self._view = pb.computeViewMatrix(
            cameraEyePosition=eye.tolist(),
            cameraTargetPosition=(eye + rot[:, 2]).tolist(),
            cameraUpVector=(-rot[:, 1]).tolist(),
        )
        self._proj = pb.computeProjectionMatrixFOV(
            fov=k.fov, aspect=k.width / k.height, nearVal=k.near, farVal=k.far
        )
        f = k.focal
        self._rays_x = ((np.arange(k.width, dtype=np.float32) + 0.5 - k.width / 2.0) / f)[None, :]  # (1, w)
        self._rays_y = ((np.arange(k.height, dtype=np.float32) + 0.5 - k.height / 2.0) / f)[:, None]  # (h, 1)

    def depth_buffer(self) -> Float32Array:
        """The OpenGL depth buffer (height, width) in [0, 1] of the world as it is now."""
        k = self.intrinsics
        return self.world.depth_image(k.width, k.height, self._view, self._proj)

    def deproject(self, depth_buffer: Float32Array) -> Float32Array:
        """Points (height, width, 3) float32 [m], optical frame, NaN where the far plane is."""
        k = self.intrinsics
        d = np.asarray(depth_buffer, dtype=np.float32)
        z = (k.far * k.near) / (k.far - (k.far - k.near) * d)
        z = np.where(z < FAR_FRACTION * k.far, z, np.float32(np.nan)).astype(np.float32)
        out = np.empty((k.height, k.width, 3), dtype=np.float32)
        out[:, :, 0] = self._rays_x * z
        out[:, :, 1] = self._rays_y * z
        out[:, :, 2] = z
        return out

    def points(self) -> Float32Array:
        """One frame: the deprojected points (height, width, 3) [m], optical frame."""
        return self.deproject(self.depth_buffer())

    def pixel_ray(self, row: int, col: int, length: float) -> tuple[FloatArray, FloatArray]:
        """(start, end) [m] world frame of the ray through a pixel's centre, ``length`` along optical z."""
        k = self.intrinsics
        f = k.focal
        d = np.array([(col + 0.5 - k.width / 2.0) / f, (row + 0.5 - k.height / 2.0) / f, 1.0])
        rot, eye = self.world_from_optical[:3, :3], self.world_from_optical[:3, 3]
        return eye.copy(), eye + rot @ (d * length)
