"""Pose retargeting: phi*_link from a demonstration (Sec. II, Eq. 4, 7).

A demonstration is one configuration or a time-indexed sequence of configurations. Its link
edge values phi_link = w |p_a - p_b| are computed once with the robot model; during
execution :meth:`Demonstration.link_targets` interpolates them linearly in time, and the
controller drives the robot's link-distance pattern towards them.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np
import numpy.typing as npt

from reldist_ros.core.exceptions import InvalidInput
from reldist_ros.core.space import RelativeDistanceSpace

FloatArray = npt.NDArray[np.float64]


@dataclass(frozen=True)
class Demonstration:
    """phi*_link sampled at increasing times."""

    times: FloatArray  # (T,) [s], strictly increasing
    values: FloatArray  # (T, L) phi*_link at each time

    @classmethod
    def from_configurations(
        cls, space: RelativeDistanceSpace, times: npt.ArrayLike, configurations: npt.ArrayLike
    ) -> Demonstration:
        """Record phi_link of ``space`` at each demonstrated configuration (T, nv)."""
        t = np.asarray(times, dtype=float).reshape(-1)
        qs = np.asarray(configurations, dtype=float)
        if qs.ndim != 2 or qs.shape[0] != t.shape[0] or qs.shape[1] != space.model.nv:
            raise InvalidInput(
                f"need (T, {space.model.nv}) configurations for {t.shape[0]} times, got {qs.shape}"
            )
        if not (np.all(np.isfinite(t)) and np.all(np.isfinite(qs))):
            raise InvalidInput("demonstration times and configurations must be finite")
        if t.shape[0] > 1 and np.any(np.diff(t) <= 0):
            raise InvalidInput("demonstration times must be strictly increasing")
        values = np.array([space.link_values(space.model.compute(q)) for q in qs])
        return cls(times=t, values=values.reshape(t.shape[0], -1))

    @classmethod
    def from_configuration(cls, space: RelativeDistanceSpace, q: npt.ArrayLike) -> Demonstration:
        """A demonstration of one pose, valid at every time."""
        return cls.from_configurations(space, [0.0], [np.asarray(q, dtype=float)])

    def link_targets(self, t: float) -> FloatArray:
        """phi*_link at time ``t`` [s] (held constant outside the demonstrated interval)."""
        if self.times.shape[0] == 1:
            return self.values[0].copy()
        return np.array([np.interp(t, self.times, col) for col in self.values.T])
