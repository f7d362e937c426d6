"""Exceptions of reldist_ros, all rooted at :class:`ReldistError`."""

from __future__ import annotations

from collections.abc import Iterable


class ReldistError(Exception):
    """Base class of every error raised by reldist_ros."""


class ConfigError(ReldistError):
    """A robot or controller configuration is malformed (names the key and the value)."""


class UnknownRobot(ConfigError):
    """No robot file ``<robot>.yaml`` exists for the requested robot name in the robot path."""

    def __init__(self, name: str, available: Iterable[str], searched: Iterable[object] = ()) -> None:
        self.name = name
        self.available = sorted(available)
        self.searched = [str(s) for s in searched]
        where = f" (searched {', '.join(self.searched)})" if self.searched else ""
        super().__init__(
            f"unknown robot {name!r}: available robots are {', '.join(self.available) or '(none)'}"
            f"{where}; a robot file by path: robot:=/path/to/robot.yaml, or add its folder to "
            "RELDIST_ROS_ROBOT_PATH"
        )


class FrameNotFound(ConfigError):
    """A virtual point names a frame that the URDF does not have.

    With ``point`` (and ``where``, the robot file's field), the message names the point and
    lists the URDF's links (``valid``).
    """

    def __init__(
        self, frame: str, valid: Iterable[str], point: str | None = None, where: str | None = None
    ) -> None:
        self.frame = frame
        self.valid = sorted(valid)
        self.point = point
        if point is None:
            super().__init__(f"frame {frame!r} is not in the robot model; valid frames: {self.valid}")
        else:
            super().__init__(
                f"{where or 'robot.points'}: point {point!r} is on frame {frame!r}, which is not a link "
                f"of the URDF; its links: {self.valid}"
            )


class JointNotFound(ConfigError):
    """A joint name is not in the robot model (``where``: the robot file's field that names it)."""

    def __init__(self, joint: str, valid: Iterable[str], where: str | None = None) -> None:
        self.joint = joint
        self.valid = sorted(valid)
        head = f"{where}: " if where else ""
        super().__init__(f"{head}joint {joint!r} is not in the robot model; valid joints: {self.valid}")


class InvalidInput(ReldistError):
    """Run-time input (a target, an obstacle, a joint state) is not usable; it is dropped."""


class InvalidParameter(ReldistError):
    """A controller parameter has a value outside its valid range."""
