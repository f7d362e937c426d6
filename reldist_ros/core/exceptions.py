"""Exceptions of reldist_ros, all rooted at :class:`ReldistError`."""

from __future__ import annotations

from collections.abc import Iterable


class ReldistError(Exception):
    """Base class of every error raised by reldist_ros."""


class ConfigError(ReldistError):
    """A robot or controller configuration is malformed (names the key and the value)."""


class UnknownRobot(ConfigError):
    """No robots/<robot>.yaml exists for the requested robot name."""

    def __init__(self, name: str, available: Iterable[str]) -> None:
        self.name = name
        self.available = sorted(available)
        super().__init__(
            f"unknown robot {name!r}: available robots are {', '.join(self.available) or '(none)'}"
        )


class FrameNotFound(ConfigError):
    """A virtual point names a frame that the URDF does not have."""

    def __init__(self, frame: str, valid: Iterable[str]) -> None:
        self.frame = frame
        self.valid = sorted(valid)
        super().__init__(f"frame {frame!r} is not in the robot model; valid frames: {self.valid}")


class JointNotFound(ConfigError):
    """A joint name is not in the robot model."""

    def __init__(self, joint: str, valid: Iterable[str]) -> None:
        self.joint = joint
        self.valid = sorted(valid)
        super().__init__(f"joint {joint!r} is not in the robot model; valid joints: {self.valid}")


class InvalidInput(ReldistError):
    """Run-time input (a target, an obstacle, a joint state) is not usable; it is dropped."""


class InvalidParameter(ReldistError):
    """A controller parameter has a value outside its valid range."""
