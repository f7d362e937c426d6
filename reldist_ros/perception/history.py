"""A short history of joint states, interpolated at a cloud's stamp (no ROS).

A camera's cloud shows the arm as it was at the cloud's stamp (the exposure), which is
older than the latest joint state by the camera's latency (tens of milliseconds on a
RealSense). The self-filter must remove the arm where it was then, so :class:`JointHistory`
keeps the last ``capacity`` states and returns q at any stamp between the oldest and the
newest, linearly interpolated; a stamp up to ``max_extrapolation`` beyond either end gets
the nearest state, and further out it is an error (the cloud is too old or from the future).
"""

from __future__ import annotations

import numpy as np
import numpy.typing as npt

from reldist_ros.core.exceptions import InvalidInput

FloatArray = npt.NDArray[np.float64]

DEFAULT_CAPACITY = 4096  # states: 4 s at 1 kHz
DEFAULT_MAX_EXTRAPOLATION_NS = 200_000_000  # [ns] a stamp this far past either end takes the end state


class JointHistory:
    """The last ``capacity`` joint states (stamp [ns], q (nv,)), in a ring buffer."""

    def __init__(
        self,
        nv: int,
        capacity: int = DEFAULT_CAPACITY,
        max_extrapolation_ns: int = DEFAULT_MAX_EXTRAPOLATION_NS,
    ) -> None:
        self.nv = int(nv)
        self.capacity = int(capacity)
        self.max_extrapolation_ns = int(max_extrapolation_ns)
        self._stamps = np.zeros(self.capacity, dtype=np.int64)
        self._q = np.zeros((self.capacity, self.nv))
        self._n = 0  # states held
        self._head = 0  # the next slot written

    def __len__(self) -> int:
        return self._n

    def clear(self) -> None:
        """Forget every state (the clock jumped back: a new run)."""
        self._n = self._head = 0

    def add(self, stamp_ns: int, q: npt.ArrayLike) -> None:
        """Append a state; one older than the newest means the clock went back: the history restarts."""
        if self._n and stamp_ns < self.newest_ns:
            self.clear()
        self._stamps[self._head] = stamp_ns
        self._q[self._head] = q
        self._head = (self._head + 1) % self.capacity
        self._n = min(self._n + 1, self.capacity)

    @property
    def newest_ns(self) -> int:
        """[ns] the stamp of the newest state (InvalidInput if there is none)."""
        if not self._n:
            raise InvalidInput("no joint_states received yet")
        return int(self._stamps[(self._head - 1) % self.capacity])

    def at(self, stamp_ns: int) -> FloatArray:
        """Q (nv,) at ``stamp_ns``: interpolated, or an end state within max_extrapolation.

        Raises:
            InvalidInput: no state yet, or the stamp is further than max_extrapolation from the
                states held (naming the stamps).
        """
        if not self._n:
            raise InvalidInput("no joint_states received yet: the robot cannot be filtered out")
        order = (self._head - self._n + np.arange(self._n)) % self.capacity  # oldest first
        stamps = self._stamps[order]
        lo, hi = int(stamps[0]), int(stamps[-1])
        if stamp_ns < lo - self.max_extrapolation_ns or stamp_ns > hi + self.max_extrapolation_ns:
            raise InvalidInput(
                f"stamp {stamp_ns * 1e-9:.3f} s is outside the joint states held "
                f"({lo * 1e-9:.3f} .. {hi * 1e-9:.3f} s, +- {self.max_extrapolation_ns * 1e-9:g} s)"
            )
        k = int(np.searchsorted(stamps, stamp_ns, side="right"))  # stamps[k - 1] <= stamp < stamps[k]
        if k == 0:
            return np.array(self._q[order[0]])
        if k >= self._n:
            return np.array(self._q[order[-1]])
        a, b = order[k - 1], order[k]
        t0, t1 = int(stamps[k - 1]), int(stamps[k])
        s = (stamp_ns - t0) / (t1 - t0) if t1 > t0 else 1.0
        return np.asarray((1.0 - s) * self._q[a] + s * self._q[b], dtype=float)
