"""Schedules of the bench: piecewise-linear paths of targets and obstacle spheres, and a case.

Every motion is piecewise linear in time, so the velocities are exact; a case holds the
obstacle spheres' paths, the target's path and the times the obstacles are on.
"""

from __future__ import annotations

from collections.abc import Hashable, Sequence
from dataclasses import dataclass

import numpy as np
import numpy.typing as npt

FloatArray = npt.NDArray[np.float64]

DT = 0.002  # [s] control period of the bench's ideal loop (500 Hz)


@dataclass(frozen=True)
class Path3:
    """A piecewise-linear path: position (3,) [m] at knot times; held before/after (see ``live``)."""

    times: FloatArray  # (K,) [s], non-decreasing
    points: FloatArray  # (K, 3) [m], world frame

    def at(self, t: float) -> tuple[FloatArray, FloatArray]:
        """(position (3,) [m], velocity (3,) [m/s]) at ``t`` (the segment after a knot)."""
        ts, ps = self.times, self.points
        if t <= ts[0]:
            return ps[0].copy(), np.zeros(3)
        if t >= ts[-1]:
            return ps[-1].copy(), np.zeros(3)
        i = int(np.searchsorted(ts, t, side="right")) - 1
        span = ts[i + 1] - ts[i]
        if span <= 0:
            return ps[i + 1].copy(), np.zeros(3)
        s = (t - ts[i]) / span
        return ps[i] + s * (ps[i + 1] - ps[i]), (ps[i + 1] - ps[i]) / span


def linear_path(times: Sequence[float], points: Sequence[npt.ArrayLike]) -> Path3:
    """The path through ``points`` (K, 3) [m] at ``times`` (K,) [s]."""
    return Path3(np.asarray(times, dtype=float), np.array([np.asarray(p, dtype=float) for p in points]))


@dataclass(frozen=True)
class ObstaclePath:
    """A sphere that exists from its path's first knot to its last."""

    key: Hashable
    radius: float  # [m]
    path: Path3

    def live(self, t: float) -> bool:
        """Whether the sphere exists at ``t``."""
        return bool(self.path.times[0] <= t <= self.path.times[-1])


@dataclass(frozen=True)
class Case:
    """One seeded benchmark case."""

    robot: str
    kind: str
    speed: float  # [m/s] of the hands (drag: of the target)
    seed: int
    duration: float  # [s]
    obstacles: tuple[ObstaclePath, ...]
    target: Path3  # position of the robot file's first target; orientation fixed
    t_on: float  # [s] the first obstacle appears
    t_off: float  # [s] the last obstacle is gone
    point: str  # the collision point the case aims at
    note: str = ""

    @property
    def name(self) -> str:
        """``<robot>_<kind>_v<speed>_s<seed>``."""
        return f"{self.robot}_{self.kind}_v{self.speed:g}_s{self.seed}"

    def obstacles_at(self, t: float) -> tuple[list[Hashable], FloatArray, FloatArray, FloatArray]:
        """(keys, centres (E, 3), radii (E,), velocities (E, 3)) of the spheres live at ``t``."""
        keys, centres, radii, velocities = [], [], [], []
        for o in self.obstacles:
            if o.live(t):
                c, v = o.path.at(t)
                keys.append(o.key)
                centres.append(c)
                radii.append(o.radius)
                velocities.append(v)
        if not keys:
            return [], np.zeros((0, 3)), np.zeros(0), np.zeros((0, 3))
        return keys, np.array(centres), np.array(radii), np.array(velocities)
