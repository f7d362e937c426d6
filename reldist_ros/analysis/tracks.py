"""A run's inputs over time: the poses of a target and the obstacle spheres, at any time.

Both are read from a run bag (:func:`reldist_ros.analysis.run.read_run`) as the controller
takes them, and replayed here at the joint-state times of the run:

* :class:`PoseTrack`: a target's poses (world frame), its initial pose before the first
  message; between two messages within INTERPOLATE_GAP the position is interpolated;
* :class:`ObstacleTrack`: the obstacle operations (:class:`ObstacleEvent`: upsert, delete,
  clear) of the ``obstacles`` markers; an obstacle is live until deleted or cleared, or until
  older than its lifetime or the sim's ``obstacle_timeout``.

Every time here is [s] since the run's first joint-state stamp.
"""

from __future__ import annotations

from collections.abc import Hashable
from dataclasses import dataclass

import numpy as np
import numpy.typing as npt

FloatArray = npt.NDArray[np.float64]

INTERPOLATE_GAP = 0.1  # [s] target messages closer than this are samples of one continuous path


@dataclass(frozen=True)
class PoseTrack:
    """Poses of one target over time, world frame; before the first, the initial pose."""

    t: FloatArray  # (K,) [s] since the run's first joint state
    positions: FloatArray  # (K, 3) [m]
    rotations: FloatArray  # (K, 3, 3)
    initial_position: FloatArray  # (3,) [m]
    initial_rotation: FloatArray  # (3, 3)

    def at(self, t: FloatArray) -> tuple[FloatArray, FloatArray]:
        """Positions (N, 3) and rotations (N, 3, 3) of the target at each ``t``.

        The latest pose at or before ``t``; when the next message follows within
        INTERPOLATE_GAP, the position is interpolated linearly between the two: a target
        streamed at 100 Hz is a sampled continuous path, and holding each sample would add up
        to one sample period of motion to the measured error. Rotations are held.
        """
        idx = np.searchsorted(self.t, t, side="right") - 1  # (N,)
        n = len(t)
        p = np.broadcast_to(self.initial_position, (n, 3)).copy()
        r = np.broadcast_to(self.initial_rotation, (n, 3, 3)).copy()
        seen = idx >= 0
        if np.any(seen):
            p[seen] = self.positions[idx[seen]]
            r[seen] = self.rotations[idx[seen]]
            nxt = np.minimum(idx + 1, len(self.t) - 1)
            gap = self.t[nxt] - self.t[np.maximum(idx, 0)]
            between = seen & (nxt > idx) & (gap > 0) & (gap <= INTERPOLATE_GAP)
            if np.any(between):
                i, j = idx[between], nxt[between]
                s = ((t[between] - self.t[i]) / gap[between])[:, None]
                p[between] = (1.0 - s) * self.positions[i] + s * self.positions[j]
        return p, r


@dataclass(frozen=True)
class ObstacleEvent:
    """One obstacle operation of an ``obstacles`` MarkerArray (log time)."""

    t: float  # [s] since the run's first joint state
    action: str  # "upsert", "delete" or "clear"
    key: Hashable = None  # (ns, id)
    centre: tuple[float, float, float] = (0.0, 0.0, 0.0)  # [m], world frame
    radius: float = 0.0  # [m]
    lifetime: float = 0.0  # [s], 0 = until deleted


@dataclass(frozen=True)
class ObstacleTrack:
    """The obstacle spheres of a run, replayable at any time."""

    events: tuple[ObstacleEvent, ...]
    timeout: float = 0.0  # [s] an obstacle not refreshed for this long is gone (0: never)

    def at(self, t: float) -> dict[Hashable, tuple[FloatArray, float]]:
        """Key -> (centre (3,) [m], radius [m]) of the obstacles live at time ``t`` [s]."""
        live: dict[Hashable, tuple[ObstacleEvent, float]] = {}
        for e in self.events:
            if e.t > t:
                break
            if e.action == "clear":
                live.clear()
            elif e.action == "delete":
                live.pop(e.key, None)
            else:
                live[e.key] = (e, e.t)
        out = {}
        for key, (e, t_seen) in live.items():
            age = t - t_seen
            if (e.lifetime > 0 and age > e.lifetime) or (self.timeout > 0 and age > self.timeout):
                continue
            out[key] = (np.array(e.centre, dtype=float), float(e.radius))
        return out

    @property
    def ever(self) -> bool:
        """Whether any obstacle was added during the run."""
        return any(e.action == "upsert" for e in self.events)

    def present(self, t: FloatArray) -> npt.NDArray[np.bool_]:
        """Whether any obstacle is live at each time of ``t`` (N,) [s], as :meth:`at` would say.

        One pass over the events for sorted ``t`` (any order is accepted).
        """
        order = np.argsort(t, kind="stable")
        out = np.zeros(len(t), dtype=bool)
        live: dict[Hashable, tuple[float, float]] = {}  # key -> (last seen, lifetime)
        k, events = 0, self.events
        for i in order.tolist():
            ti = float(t[i])
            while k < len(events) and events[k].t <= ti:
                e = events[k]
                if e.action == "clear":
                    live.clear()
                elif e.action == "delete":
                    live.pop(e.key, None)
                else:
                    live[e.key] = (e.t, e.lifetime)
                k += 1
            for seen, lifetime in live.values():
                age = ti - seen
                if not ((lifetime > 0 and age > lifetime) or (self.timeout > 0 and age > self.timeout)):
                    out[i] = True
                    break
        return out
