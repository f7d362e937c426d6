"""Back to the task after an obstacle: the arm returns to the posture it had before it came.

A redundant arm that gave way to an obstacle keeps its goal points on their targets but
leaves its elbow where the escape took it: the distance rows do not see the null space. Issue
#17 asks for the posture too. :class:`PostureReturn` watches whether obstacles are near (any
obstacle edge inside its influence), remembers the configuration of the last step while none
was, and once none has been near for ``delay`` seconds asks for that configuration as the
controller's rest posture (c_rest's null-space pull, Eq. 2) until the arm is within
``tolerance`` of it, or an obstacle comes near again.

Pure state machine on plain numbers; the session applies its posture.
"""

from __future__ import annotations

import enum

import numpy as np
import numpy.typing as npt

FloatArray = npt.NDArray[np.float64]

RETURN_DELAY = 0.2  # [s] no obstacle near for this long before the posture is asked back
RETURN_TOLERANCE = 0.01  # [rad] the posture is back when every joint is this close


class Phase(enum.Enum):
    """Where the arm is with respect to the obstacles."""

    CLEAR = "clear"  # no obstacle near: the posture is remembered
    NEAR = "near"  # an obstacle near (or gone for less than the delay): the posture is kept
    RETURNING = "returning"  # gone: the remembered posture is asked back


class PostureReturn:
    """The posture before the obstacles, and when to ask for it back."""

    def __init__(self, delay: float = RETURN_DELAY, tolerance: float = RETURN_TOLERANCE) -> None:
        """A watcher that asks for the posture back ``delay`` s after the last obstacle left."""
        self.delay = delay
        self.tolerance = tolerance
        self.phase = Phase.CLEAR
        self.before: FloatArray | None = None  # (nv,) [rad] the posture before the obstacles
        self.returns = 0  # postures asked back and reached
        self._clear_since = 0.0

    def update(self, q: FloatArray, near: bool, t: float) -> FloatArray | None:
        """The posture to ask for at ``q`` (time ``t`` [s], obstacles ``near``), or None."""
        if near:
            if self.phase is Phase.CLEAR and self.before is None:
                self.before = q.copy()
            self.phase = Phase.NEAR
            self._clear_since = t
            return None
        if self.phase is Phase.CLEAR:
            self.before = q.copy()
            return None
        if self.phase is Phase.NEAR:
            if t - self._clear_since < self.delay:
                return None
            self.phase = Phase.RETURNING
        assert self.before is not None
        if float(np.max(np.abs(q - self.before))) <= self.tolerance:
            self.phase = Phase.CLEAR
            self.returns += 1
            return None
        return self.before

    def reset(self) -> None:
        """Forget the posture (a restarted driver, a new time line)."""
        self.phase = Phase.CLEAR
        self.before = None
