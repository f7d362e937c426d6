"""The controller's rest posture: home, a planned path's configuration, or the posture before the obstacles.

c_rest's null-space pull (Eq. 2) draws the arm to a rest posture. The :class:`RestPosture`
sets it each step: a recovery's path configuration while one is followed (core/minima.py),
else with ``posture_return`` the posture the arm had before obstacles came near
(:class:`~reldist_ros.core.posture.PostureReturn`), else the robot's home with the
parameters' gain and trust region.
"""

from __future__ import annotations

import dataclasses
from collections.abc import Mapping
from typing import Any

import numpy as np
import numpy.typing as npt

from reldist_ros.core.controller import Controller, StepResult, controller_params
from reldist_ros.core.posture import PostureReturn
from reldist_ros.core.robot import RobotModel

FloatArray = npt.NDArray[np.float64]


class RestPosture:
    """Whose the controller's rest posture is, and the posture return behind it."""

    def __init__(self, ctrl: Controller, model: RobotModel) -> None:
        """The rest posture of ``ctrl`` (``model``'s home by default)."""
        self.ctrl = ctrl
        self.model = model
        self.posture = PostureReturn()  # back to the posture before the obstacles (core/posture.py)
        self._posture_on = ""  # whose the controller's rest posture is: "path", "back" or "" (follow)

    def reset(self) -> None:
        """The clock restarted: the posture return starts over."""
        self.posture.reset()

    def reapply(self) -> None:
        """The parameters changed: set the gain again at the next step (following a path or returning)."""
        self._posture_on = ""

    def update(
        self,
        q: FloatArray,
        path: FloatArray | None,
        last: StepResult | None,
        t: float,
        params: Mapping[str, Any],
    ) -> None:
        """Set the rest posture for the step from ``q`` at ``t`` [s] (the path's, or the posture return's).

        ``path``: a followed path's configuration; ``last``: the session's last step (were
        obstacles near); ``params``: the session's.
        """
        back = None
        if path is None and float(params["posture_return"]) > 0:
            # (a static scene's shapes are always there: they are no obstacle that came)
            near = last is not None and last.evaluation.obstacle.size > last.evaluation.static_rows
            back = self.posture.update(q, near, t)
        self.follow(path, back, params)

    def follow(self, path: FloatArray | None, back: FloatArray | None, params: Mapping[str, Any]) -> None:
        """The controller's rest posture: a planned path's configuration, or the posture to return to.

        While following a path (c_rest's null-space term, ``rest_gain`` = ``follow_posture``),
        no trust region: it scales the task correction down when goal points would move
        sideways, and along a curved path they do (Baxter's bottle 30 mm behind its
        intermediate goal for seconds with it, within 7 mm without; the avoidance is never
        scaled). After the obstacles (``back``, core/posture.py): ``rest_gain`` =
        ``posture_return``, the trust region kept. The rest posture, gain and trust region of
        the parameters otherwise. A no-op while nothing changes.
        """
        ctrl = self.ctrl
        posture, whose = (path, "path") if path is not None else (back, "back" if back is not None else "")
        if posture is None:
            if self._posture_on:
                ctrl.rest[:] = self.model.home
                ctrl.set_params(controller_params(params))
                self._posture_on = ""
            return
        ctrl.rest[:] = posture
        if self._posture_on != whose:
            base = controller_params(params)
            if whose == "path":
                rest = max(float(params["follow_posture"]), base.rest_gain)
                ctrl.set_params(dataclasses.replace(base, rest_gain=rest, trust_region=False))
            else:
                rest = max(float(params["posture_return"]), base.rest_gain)
                ctrl.set_params(dataclasses.replace(base, rest_gain=rest))
            self._posture_on = whose
