"""Obstacle messages into the space: keyed upserts and deletes, the cloud, expiry.

The :class:`ObstacleInput` applies validated obstacle operations (core/obstacles.py) to the
relative distance space and the :class:`~reldist_ros.core.obstacles.ObstacleTracker` (keys,
finite-difference velocities from header stamps, expiry), counting what it drops by reason.
Every call takes the input clock [ns] (the session's: in sim time the current state's stamp).
"""

from __future__ import annotations

from collections import Counter
from collections.abc import Hashable, Sequence

import numpy as np
import numpy.typing as npt

from reldist_ros.core.config import quaternion_matrix
from reldist_ros.core.exceptions import InvalidInput
from reldist_ros.core.obstacles import ObstacleTracker, ObstacleUpdate, SphereLists
from reldist_ros.core.shapes import KIND_NAMES, half_extents
from reldist_ros.core.space import RelativeDistanceSpace

CLOUD_NS = "cloud"  # obstacle key namespace of the spheres of an obstacle cloud
EXPIRY_PERIOD_NS = 50_000_000  # obstacle expiry and stopped-target checks, on the input clock


class ObstacleInput:
    """The obstacles of one session: messages in, expiry on the input clock.

    ``drops`` and ``counters`` are the session's: dropped inputs by reason, and
    "obstacle_messages", "clouds" and "expired".
    """

    def __init__(
        self,
        space: RelativeDistanceSpace,
        tracker: ObstacleTracker,
        drops: Counter[str],
        counters: Counter[str],
    ) -> None:
        """The obstacles of ``space``, tracked by ``tracker``."""
        self.space = space
        self.obstacles = tracker
        self.drops = drops
        self.counters = counters
        self._next_expiry_ns: int | None = None
        self.lists = SphereLists()  # SPHERE_LIST markers: their spheres' keys

    def _drop(self, reason: str) -> None:
        self.drops[reason] += 1

    def apply(self, updates: Sequence[ObstacleUpdate], stamp_ns: int, now: int) -> list[str]:
        """Validated obstacle operations of one message, in order, at input clock ``now`` [ns]; warnings."""
        warnings: list[str] = []
        batch: list[ObstacleUpdate] = []
        for u in updates:
            if u.warning:
                warnings.append(u.warning)
            if u.action == "upsert" and u.shape == "sphere":
                batch.append(u)
                continue
            if u.action == "upsert" and u.shape == "sphere_list":
                batch += self._list_members(u)
                continue
            warnings += self._upsert(batch, stamp_ns, now)
            batch = []
            if u.action == "upsert":
                warnings += self._upsert_shape(u, stamp_ns, now)
            elif u.action == "clear":
                self.space.obstacles.clear()
                self.space.shapes.clear()  # a scene's shapes stay
                self.obstacles.clear()
                self.lists.clear()
            elif members := self.lists.pop(u.key):  # a SPHERE_LIST: all its spheres
                for key in members:
                    if self.space.remove_obstacle(key):
                        self.obstacles.forget(key)
            elif self.space.remove_obstacle(u.key):
                self.obstacles.forget(u.key)
            else:
                self._drop("obstacles: delete of an unknown key")
                warnings.append(f"obstacles: DELETE of unknown marker {u.key}; ignored")
        warnings += self._upsert(batch, stamp_ns, now)
        self.counters["obstacle_messages"] += 1
        return warnings

    def _list_members(self, u: ObstacleUpdate) -> list[ObstacleUpdate]:
        """The sphere upserts of a SPHERE_LIST; its spheres past the new end leave."""
        keys, gone = self.lists.members(u.key, len(u.points))
        for key in gone:
            if self.space.remove_obstacle(key):
                self.obstacles.forget(key)
        return [
            ObstacleUpdate("upsert", k, c, u.radius, u.lifetime) for k, c in zip(keys, u.points, strict=True)
        ]

    def _upsert_shape(self, u: ObstacleUpdate, stamp_ns: int, now: int) -> list[str]:
        """A box or a cylinder into the space's shapes (core/shapes.py), its velocity from the tracker."""
        kind = KIND_NAMES[u.shape]
        try:
            half = half_extents(kind, u.size)
            rot = quaternion_matrix(u.orientation)
            centre = np.array(u.centre, dtype=float)
            if not np.all(np.isfinite(centre)):
                raise InvalidInput(f"obstacle {u.key!r}: centre must be 3 finite numbers")
        except InvalidInput as exc:
            self._drop("obstacles: bad values")
            return [f"obstacles: marker {u.key}: {exc}; dropped"]
        self.space.obstacles.remove(u.key)  # a sphere of this key before: a shape now
        velocity = self.obstacles.observe([u.key], centre[None], [u.lifetime], stamp_ns, now)[0]
        self.space.shapes.upsert(u.key, kind, centre, rot, half, self.space.w_safe, velocity)
        return []

    def _upsert(self, batch: list[ObstacleUpdate], stamp_ns: int, now: int) -> list[str]:
        if not batch:
            return []
        keys: list[Hashable] = [u.key for u in batch]
        centres = np.array([u.centre for u in batch], dtype=float)
        radii = np.array([u.radius for u in batch], dtype=float)
        try:
            self.space.obstacles.checked(len(keys), centres, radii, self.space.w_safe, None)
        except InvalidInput as exc:
            self._drop("obstacles: bad values")
            return [str(exc)]
        if len(self.space.shapes):  # a shape of one of these keys before: a sphere now
            for key in keys:
                self.space.shapes.remove(key)
        velocities = self.obstacles.observe(keys, centres, [u.lifetime for u in batch], stamp_ns, now)
        self.space.obstacles.upsert_many(keys, centres, radii, self.space.w_safe, velocities)
        return []

    def set_cloud(
        self, index: npt.ArrayLike, centres: npt.ArrayLike, radii: npt.ArrayLike, stamp_ns: int, now: int
    ) -> None:
        """The whole current obstacle cloud, keyed (CLOUD_NS, index); raises InvalidInput if bad."""
        idx = np.asarray(index).reshape(-1)
        try:
            c, r, _ = self.space.obstacles.checked(idx.shape[0], centres, radii, self.space.w_safe, None)
            if idx.shape[0] and (
                not np.issubdtype(idx.dtype, np.integer)
                or idx.min() < 0
                or np.unique(idx).shape[0] != idx.shape[0]
            ):
                raise InvalidInput("obstacle cloud: the indices must be distinct integers >= 0")
        except InvalidInput:
            self._drop("obstacle_cloud: bad values")
            raise
        velocities = self.obstacles.observe_cloud(idx, c, stamp_ns, now)
        self.space.obstacles.set_cloud(
            CLOUD_NS, idx.astype(np.intp), c, r, self.space.w_safe, velocities, now
        )
        self.counters["clouds"] += 1

    def expire(self, now: int) -> tuple[list[Hashable], bool]:
        """Remove what expired at ``now``: (the keyed obstacles, whether the whole cloud)."""
        gone, cloud_gone = self.obstacles.expired(now)
        for key in gone:
            self.space.remove_obstacle(key)
        if cloud_gone:
            self.space.obstacles.set_cloud(CLOUD_NS, [], np.zeros((0, 3)), [], self.space.w_safe)
        self.counters["expired"] += len(gone) + int(cloud_gone)
        return gone, cloud_gone

    def expire_due(self, now: int) -> None:
        """Remove what expired, every EXPIRY_PERIOD_NS of the input clock ``now`` [ns] (or after a jump)."""
        nxt = self._next_expiry_ns
        if nxt is None or now >= nxt or now < nxt - EXPIRY_PERIOD_NS:
            self._next_expiry_ns = now + EXPIRY_PERIOD_NS
            self.expire(now)

    def restart(self) -> None:
        """The clock restarted: the next state checks for expiry at once."""
        self._next_expiry_ns = None
