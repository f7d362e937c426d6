"""What a session answers a joint state with: a :class:`Command`, made in a :class:`Mode`.

The session's output types, apart from the session so that its parts (the command stream,
the local-minimum watch, the status) and the controller node share them without importing
the session itself.
"""

from __future__ import annotations

import enum
from dataclasses import dataclass

import numpy as np
import numpy.typing as npt

from reldist_ros.core.controller import StepResult

FloatArray = npt.NDArray[np.float64]


class Mode(enum.Enum):
    """What the session is doing (the status a client can act on)."""

    WAITING = "waiting"  # no joint state yet (or initial_target = wait and a target missing)
    HOLDING_POSE = "holding pose"  # no target yet: holds the first state's pose, avoiding obstacles
    INITIAL_TARGET = "initial target"  # no target yet: the robot file's initial targets
    TRACKING = "tracking"
    STALE_INPUT = "stale input"  # joint states stopped: holding the last measured position
    FAULT = "fault"  # the step failed: zero velocity at the measured position
    LOCAL_MINIMUM = "local minimum"  # stalled short of the goal (core/minima.py); planning, or not
    RECOVERING = "recovering"  # following a planned path out of a local minimum


@dataclass(frozen=True)
class Command:
    """One joint command, answering the joint state of ``stamp_ns``."""

    stamp_ns: int
    position: FloatArray  # (nv,) [rad], inside the position limits
    velocity: FloatArray  # (nv,) [rad/s], inside the velocity limits
    mode: Mode
    step: StepResult | None  # None when holding without a step
