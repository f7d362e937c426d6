"""Where the camera is: its cloud frame's pose in the world, from the robot or from parameters (no ROS).

:class:`CameraPose` answers ``world_from_cloud(frame_id, q)`` (4, 4), trying in order

1. the world frame itself: identity;
2. ``camera_link``, a frame of the robot (a wrist camera): its placement at ``q`` (the
   configuration at the cloud's stamp) times ``link_offset`` (the cloud frame in that link);
3. ``camera_pose``: x y z qx qy qz qw of the cloud frame in the world, the numbers
   ``static_transform_publisher`` takes (parent = the world frame, child = the cloud frame).

A cloud whose frame none of them knows is None (the node then asks tf2 where it has it).
The sim camera takes the same camera_pose numbers, so both agree by launch arguments.
"""

from __future__ import annotations

import math
from collections.abc import Sequence

import numpy as np
import numpy.typing as npt

from reldist_ros.core.config import quaternion_matrix
from reldist_ros.core.exceptions import InvalidParameter
from reldist_ros.core.robot import RobotModel

FloatArray = npt.NDArray[np.float64]

QUATERNION_TOLERANCE = 1e-3  # | |q| - 1 | above this is not a unit quaternion


def pose_matrix(pose: Sequence[float], what: str = "camera_pose") -> FloatArray:
    """(4, 4) of x y z qx qy qz qw (a unit quaternion, normalised here); InvalidParameter otherwise."""
    v = [float(x) for x in pose]
    if len(v) != 7 or not all(math.isfinite(x) for x in v):
        raise InvalidParameter(f"{what}={list(pose)} must be 7 finite numbers: x y z qx qy qz qw")
    quat = np.array(v[3:])
    norm = float(np.linalg.norm(quat))
    if abs(norm - 1.0) > QUATERNION_TOLERANCE:
        raise InvalidParameter(f"{what}: quaternion {v[3:]} is not a unit quaternion (norm {norm:.6f})")
    out = np.eye(4)
    out[:3, :3] = quaternion_matrix(quat / norm)
    out[:3, 3] = v[:3]
    return out


def look_at_pose(
    eye: Sequence[float], target: Sequence[float], up: Sequence[float] = (0, 0, 1)
) -> list[float]:
    """X y z qx qy qz qw of an optical frame (z forward, x right, y down) at ``eye`` looking at ``target``."""
    e, t = np.asarray(eye, float), np.asarray(target, float)
    z = t - e
    z /= np.linalg.norm(z)
    x = np.cross(z, np.asarray(up, float))
    x /= np.linalg.norm(x)
    y = np.cross(z, x)
    return [*e.tolist(), *matrix_quaternion(np.stack([x, y, z], axis=1))]


def matrix_quaternion(rot: npt.ArrayLike) -> list[float]:
    """(qx, qy, qz, qw) of a rotation matrix (3, 3), qw >= 0."""
    m = np.asarray(rot, dtype=float)
    w = math.sqrt(max(0.0, 1.0 + m[0, 0] + m[1, 1] + m[2, 2])) / 2.0
    x = math.copysign(math.sqrt(max(0.0, 1.0 + m[0, 0] - m[1, 1] - m[2, 2])) / 2.0, m[2, 1] - m[1, 2])
    y = math.copysign(math.sqrt(max(0.0, 1.0 - m[0, 0] + m[1, 1] - m[2, 2])) / 2.0, m[0, 2] - m[2, 0])
    z = math.copysign(math.sqrt(max(0.0, 1.0 - m[0, 0] - m[1, 1] + m[2, 2])) / 2.0, m[1, 0] - m[0, 1])
    return [x, y, z, w]


class CameraPose:
    """The cloud frame's pose in the world from the robot's kinematics or a static pose.

    Args:
        model: the robot (for ``camera_link``).
        world_frame: the frame the output is in.
        camera_frame: the cloud's frame_id the link or the static pose is of.
        camera_link: a frame of the robot model carrying the camera ("": none).
        link_offset: x y z qx qy qz qw of the cloud frame in ``camera_link``.
        camera_pose: x y z qx qy qz qw of the cloud frame in the world ([]: none).
    """

    def __init__(
        self,
        model: RobotModel,
        world_frame: str,
        camera_frame: str,
        camera_link: str = "",
        link_offset: Sequence[float] = (0, 0, 0, 0, 0, 0, 1),
        camera_pose: Sequence[float] = (),
    ) -> None:
        self.model = model
        self.world_frame = world_frame
        self.camera_frame = camera_frame
        self.camera_link = camera_link
        if camera_link and not model.model.existFrame(camera_link):
            frames = sorted(f.name for f in model.model.frames)
            raise InvalidParameter(
                f"camera_link={camera_link!r} is not a frame of the robot; frames: {frames}"
            )
        self._offset = pose_matrix(link_offset, "camera_link_offset")
        self._static = pose_matrix(camera_pose) if len(camera_pose) else None

    @property
    def source(self) -> str:
        """Which pose a cloud in camera_frame gets: camera_link, camera_pose or none."""
        if self.camera_link:
            return "camera_link"
        return "camera_pose" if self._static is not None else "none"

    @property
    def needs_q(self) -> bool:
        """Whether the pose depends on the configuration."""
        return bool(self.camera_link)

    def world_from_cloud(self, frame_id: str, q: npt.ArrayLike | None) -> FloatArray | None:
        """(4, 4) of ``frame_id`` in the world, or None if neither source knows that frame."""
        if frame_id == self.world_frame:
            return np.eye(4)
        if frame_id != self.camera_frame:
            return None
        if self.camera_link and q is not None:
            return np.asarray(self.model.frame_placement(q, self.camera_link) @ self._offset)
        return None if self._static is None else self._static.copy()
