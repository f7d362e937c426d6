"""The obstacles the sim node is told of: ``obstacles`` markers and ``obstacle_cloud`` spheres into its world.

:class:`SceneInput` puts the markers (SPHERE, CUBE and CYLINDER keyed by (ns, id), a
SPHERE_LIST's spheres by (ns, id, i); ADD/MODIFY upsert, DELETE removes, DELETEALL clears all
but a static scene) and the whole current cloud (("cloud", index) spheres) into the
PyBullet world, and keeps which obstacles exist on sim time in an
:class:`~reldist_ros.core.obstacles.ObstacleTracker` (refreshes, lifetimes and timeouts, as
the controller's): :meth:`SceneInput.expire` removes those gone from the world.
"""

from __future__ import annotations

from collections.abc import Callable
from typing import Any

import numpy as np
from sensor_msgs.msg import PointCloud2
from visualization_msgs.msg import MarkerArray

from reldist_ros.core.exceptions import InvalidInput
from reldist_ros.core.obstacle_input import CLOUD_NS
from reldist_ros.core.obstacles import ObstacleTracker, ObstacleUpdate, SphereLists
from reldist_ros.core.robot import FloatArray
from reldist_ros.core.shapes import KIND_NAMES, half_extents
from reldist_ros.nodes.common import WARN_PERIOD
from reldist_ros.nodes.inputs import (
    cloud_to_spheres,
    header_stamp_ns,
    markers_stamp_ns,
    markers_to_updates,
)
from reldist_ros.sim.world import World


class SceneInput:
    """The obstacles of ``world``, from markers and clouds in ``frame``.

    Args:
        world: the sim's world (its obstacles are upserted and removed here).
        timeout: [s sim time] obstacle_timeout (0: never).
        frame: world_frame, the frame every obstacle must carry.
        now_ns: [ns] the sim time now.
        logger: the node's logger (throttled warnings of the inputs dropped).
    """

    def __init__(
        self, world: World, timeout: float, frame: str, now_ns: Callable[[], int], logger: Any
    ) -> None:
        self._world = world
        # Which obstacles exist: refreshes, lifetimes and timeouts on sim time (as the controller's).
        self.tracker = ObstacleTracker(timeout)
        self._frame = frame
        self._now_ns = now_ns
        self._log = logger
        self._cloud_keys: set[Any] = set()
        self.lists = SphereLists()  # SPHERE_LIST markers: their spheres' keys

    def __len__(self) -> int:
        return len(self.tracker)

    def on_markers(self, msg: MarkerArray) -> None:
        """An ``obstacles`` message: its updates in order, runs of upserts in one bulk call."""
        updates, errors = markers_to_updates(msg, self._frame)
        for e in errors[:3]:
            self._log.warning(e, throttle_duration_sec=WARN_PERIOD)
        stamp = markers_stamp_ns(msg)
        # Runs of consecutive upserts go to the world in one bulk call (order is kept).
        run: list[Any] = []
        for u in updates:
            if u.warning:
                self._log.warning(u.warning, throttle_duration_sec=WARN_PERIOD)
            if u.action == "upsert" and u.shape == "sphere":
                run.append(u)
                continue
            if u.action == "upsert" and u.shape == "sphere_list":  # one sphere per point
                keys, gone = self.lists.members(u.key, len(u.points))
                for key in gone:
                    self._forget(key)
                run += [
                    ObstacleUpdate("upsert", k, c, u.radius, u.lifetime)
                    for k, c in zip(keys, u.points, strict=True)
                ]
                continue
            self._upsert(run, stamp)
            run = []
            if u.action == "upsert":
                self._upsert_shape(u, stamp)
            elif u.action == "clear":
                self._world.clear_obstacles()  # a static scene stays
                self.tracker.clear()
                self.lists.clear()
                self._cloud_keys = set()
            else:
                for key in self.lists.pop(u.key) or [u.key]:
                    self._forget(key)
        self._upsert(run, stamp)

    def _forget(self, key: Any) -> None:
        self._world.remove_obstacle(key)
        self.tracker.forget(key)

    def _upsert_shape(self, u: ObstacleUpdate, stamp_ns: int) -> None:
        """A box or cylinder marker: a PyBullet GEOM_BOX / GEOM_CYLINDER body (core/shapes.py's half)."""
        try:
            half = half_extents(KIND_NAMES[u.shape], u.size)
            self._world.upsert_shape(u.key, u.shape, u.centre, u.orientation, half.tolist())
        except InvalidInput as exc:
            self._log.warning(f"obstacles: marker {u.key}: {exc}; dropped", throttle_duration_sec=WARN_PERIOD)
            return
        self.tracker.observe([u.key], np.array([u.centre]), [u.lifetime], stamp_ns, self._now_ns())

    def on_cloud(self, msg: PointCloud2) -> None:
        """The whole current set of ("cloud", index) spheres, as the controller reads it.

        One bulk upsert into the world, no object per sphere (a cloud is a big scene).
        """
        try:
            index, centres, radii = cloud_to_spheres(msg, self._frame)
        except InvalidInput as exc:
            self._log.warning(str(exc), throttle_duration_sec=WARN_PERIOD)
            return
        keys = [(CLOUD_NS, i) for i in index.tolist()]
        current = set(keys)
        for key in self._cloud_keys.difference(current):
            self._world.remove_obstacle(key)
        self._cloud_keys = current
        self.tracker.observe_cloud(index, centres, header_stamp_ns(msg), self._now_ns())
        if keys:
            self._world_upsert(keys, centres, radii)

    def expire(self) -> None:
        """Remove the obstacles expired by the sim time now from the world."""
        gone, cloud_gone = self.tracker.expired(self._now_ns())
        for key in gone:
            self._world.remove_obstacle(key)
            self._log.debug(f"obstacle {key} expired")
        if cloud_gone:
            for key in self._cloud_keys:
                self._world.remove_obstacle(key)
            self._cloud_keys = set()

    def set_timeout(self, timeout: float) -> None:
        """A new obstacle_timeout [s], taking effect now."""
        self.tracker.set_timeout(timeout)
        self.expire()

    def _world_upsert(self, keys: list[Any], centres: FloatArray, radii: FloatArray) -> list[str] | None:
        """Upsert spheres into the world, warning of those it refused; None if it refused all."""
        try:
            errors = self._world.upsert_obstacles(keys, centres, radii)
        except InvalidInput as exc:
            self._log.warning(str(exc), throttle_duration_sec=WARN_PERIOD)
            return None
        for e in errors[:3]:
            self._log.warning(e, throttle_duration_sec=WARN_PERIOD)
        return errors

    def _upsert(self, updates: list[ObstacleUpdate], stamp_ns: int) -> None:
        if not updates:
            return
        centres = np.array([u.centre for u in updates], dtype=float).reshape(len(updates), 3)
        radii = np.array([u.radius for u in updates], dtype=float)
        if self._world_upsert([u.key for u in updates], centres, radii) is None:
            return
        accepted = [i for i, u in enumerate(updates) if self._world.has_obstacle(u.key)]
        self.tracker.observe(
            [updates[i].key for i in accepted],
            centres[accepted],
            [updates[i].lifetime for i in accepted],
            stamp_ns,
            self._now_ns(),
        )
