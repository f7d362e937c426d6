"""The obstacle spheres of a world's query client: measured, never simulated.

:class:`ObstacleSpheres` keeps the sphere obstacles, keyed by any hashable key, as bodies of
the query world (the PyBullet client beside the physics one that holds a kinematic copy of
the robot, see :mod:`reldist_ros.sim.world`). Slot i holds a body, its centre and radius in
parallel arrays (removal moves the last slot into the hole). A body is moved in PyBullet
lazily: moving an obstacle is a numpy write, and its body follows (:meth:`sync`) when a query
needs it. No rclpy here.

Boxes and cylinders (:meth:`ObstacleSpheres.upsert_shape`) are real PyBullet GEOM_BOX /
GEOM_CYLINDER bodies in the same slots, with an orientation; their ``radii`` entry is the
radius of the sphere that encloses them (the clearance's bounding-box prefilter stays a
lower bound), so the sim's clearance to them is PyBullet's own. A static (scene) obstacle
stays through :meth:`clear`.
"""

from __future__ import annotations

import math
from collections.abc import Hashable, Sequence
from typing import Any

import numpy as np
import numpy.typing as npt
import pybullet as pb

from reldist_ros.core.exceptions import InvalidInput

FloatArray = npt.NDArray[np.float64]

_OBSTACLE_RGBA = (0.9, 0.1, 0.1, 0.5)
# [m] a box or cylinder whose half extents differ from its body's by no more than this is the
# same body, moved: a length computed from two moving ends (a tracked limb) varies in its last
# bits from message to message, and a new PyBullet body each time cost 0.7 ms per shape
# (lwr_person: 15 limbs at 50 Hz, 8 of the ideal loop's 25 s).
SAME_SIZE = 1e-9


class ObstacleSpheres:
    """Sphere obstacles as bodies of one PyBullet client (a :class:`~reldist_ros.sim.bullet.Client`).

    ``keys``, ``bodies`` (M,), ``centres`` (M, 3) [m], ``radii`` (M,) [m] are the slots, read
    by the clearance queries; ``stale`` (M,) marks the bodies whose PyBullet position lags
    their centre.
    """

    def __init__(self, client: Any) -> None:
        self._q = client
        self._slots: dict[Hashable, int] = {}  # key -> slot
        self.keys: list[Hashable] = []
        self.bodies = np.zeros(0, dtype=int)
        self.centres = np.zeros((0, 3))
        self.radii = np.zeros(0)
        self.stale = np.zeros(0, dtype=bool)
        self._sphere_shapes: dict[float, tuple[int, int]] = {}  # radius -> (collision, visual) shape
        # Boxes and cylinders: key -> (kind, half extents), their orientations (x, y, z, w), the static keys.
        self._shapes: dict[Hashable, tuple[str, tuple[float, ...]]] = {}
        self._orientations: dict[Hashable, tuple[float, float, float, float]] = {}
        self.static: set[Hashable] = set()

    def __len__(self) -> int:
        return len(self.keys)

    def upsert(self, keys: Sequence[Hashable], centres: npt.ArrayLike, radii: npt.ArrayLike) -> list[str]:
        """Add or move/resize many sphere obstacles at once; centres (M, 3) [m], radii (M,) [m].

        Moving an obstacle is a numpy write (its PyBullet body follows when a query needs it);
        only new or resized obstacles touch PyBullet here. With a single obstacle, a bad one
        raises InvalidInput; with several, the bad ones are skipped and their errors returned.
        """
        c = np.asarray(centres, dtype=float)
        r = np.asarray(radii, dtype=float)
        n = len(keys)
        if n == 0:
            return []
        errors: list[str] = []
        if c.shape != (n, 3) or r.shape != (n,):
            if n == 1:
                raise InvalidInput(f"obstacle {keys[0]!r}: centre must be 3 finite numbers, got {centres!r}")
            raise InvalidInput(f"upsert_obstacles: {n} keys need centres ({n}, 3) and radii ({n},)")
        ok_c = np.all(np.isfinite(c), axis=1)
        ok_r = np.isfinite(r) & (r > 0)
        if not (ok_c.all() and ok_r.all()):
            for i in np.flatnonzero(~(ok_c & ok_r)).tolist():
                what = (
                    "centre must be 3 finite numbers" if not ok_c[i] else "radius must be a finite number > 0"
                )
                got = c[i].tolist() if not ok_c[i] else float(r[i])
                errors.append(f"obstacle {keys[i]!r}: {what}, got {got!r}")
            if n == 1:
                raise InvalidInput(errors[0])
        # Obstacles that exist with the same radius only move: one numpy write for all of them,
        # before any removal below can move a slot. The others are (re)created one by one.
        found = list(map(self._slots.get, keys))
        slot = np.array([-1 if x is None else x for x in found] if None in found else found, dtype=int)
        move = ok_c & ok_r & (slot >= 0)
        move[move] = self.radii[slot[move]] == r[move]
        if self._shapes:  # a box or cylinder of the same key becomes a sphere: a new body
            move &= np.array([k not in self._shapes for k in keys], dtype=bool)
        if move.any():
            idx, new = slot[move], c[move]
            changed = np.any(self.centres[idx] != new, axis=1)
            idx = idx[changed]
            self.centres[idx] = new[changed]
            self.stale[idx] = True
        if not move.all():
            for i in np.flatnonzero(ok_c & ok_r & ~move).tolist():
                self.remove(keys[i])  # a new radius is a new body
                self._create(keys[i], c[i], float(r[i]))
        return errors

    def upsert_shape(
        self,
        key: Hashable,
        kind: str,
        centre: npt.ArrayLike,
        orientation: Sequence[float],
        half: Sequence[float],
        static: bool = False,
    ) -> None:
        """Add or move/resize the box or cylinder ``key``; orientation (x, y, z, w), world frame.

        Kind "box": ``half`` its half extents; "cylinder": (radius, radius, half height), axis z.

        Moving it (same kind and size) is a numpy write; its body follows when a query needs it.
        Raises InvalidInput for a bad value.
        """
        c = np.asarray(centre, dtype=float).reshape(-1)
        h = tuple(float(v) for v in half)
        quat = tuple(float(v) for v in orientation)
        if c.shape != (3,) or not np.all(np.isfinite(c)) or len(quat) != 4 or not np.all(np.isfinite(quat)):
            raise InvalidInput(f"obstacle {key!r}: centre and orientation must be finite")
        if kind not in ("box", "cylinder") or len(h) != 3 or not all(v > 0 and math.isfinite(v) for v in h):
            raise InvalidInput(f"obstacle {key!r}: a box or cylinder with half extents > 0, got {kind} {h}")
        norm = math.sqrt(sum(v * v for v in quat))
        if norm == 0.0:
            raise InvalidInput(f"obstacle {key!r}: orientation must be a unit quaternion")
        quat = (quat[0] / norm, quat[1] / norm, quat[2] / norm, quat[3] / norm)
        if static:
            self.static.add(key)
        known = self._shapes.get(key)
        if (
            known is not None
            and known[0] == kind
            and max(abs(a - b) for a, b in zip(known[1], h, strict=True)) <= SAME_SIZE
        ):
            slot = self._slots[key]
            self.centres[slot] = c
            self._orientations[key] = quat
            self.stale[slot] = True
            return
        self.remove(key, keep_static=True)
        if kind == "box":
            collision = self._q.createCollisionShape(pb.GEOM_BOX, halfExtents=list(h))
            visual = self._q.createVisualShape(pb.GEOM_BOX, halfExtents=list(h), rgbaColor=_OBSTACLE_RGBA)
        else:
            collision = self._q.createCollisionShape(pb.GEOM_CYLINDER, radius=h[0], height=2 * h[2])
            visual = self._q.createVisualShape(
                pb.GEOM_CYLINDER, radius=h[0], length=2 * h[2], rgbaColor=_OBSTACLE_RGBA
            )
        bound = math.sqrt(sum(v * v for v in h)) if kind == "box" else math.hypot(h[0], h[2])
        self._create(key, c, bound, (collision, visual), quat)
        self._shapes[key] = (kind, h)
        self._orientations[key] = quat

    def _create(
        self,
        key: Hashable,
        centre: FloatArray,
        radius: float,
        shapes: tuple[int, int] | None = None,
        orientation: tuple[float, float, float, float] = (0.0, 0.0, 0.0, 1.0),
    ) -> None:
        collision, visual = self._sphere_shape(radius) if shapes is None else shapes
        body = self._q.createMultiBody(
            baseMass=0.0,
            baseCollisionShapeIndex=collision,
            baseVisualShapeIndex=visual,
            basePosition=centre.tolist(),
            baseOrientation=list(orientation),
        )
        self._slots[key] = len(self.keys)
        self.keys.append(key)
        self.bodies = np.append(self.bodies, int(body))
        self.centres = np.vstack([self.centres, centre[None, :]])
        self.radii = np.append(self.radii, radius)
        self.stale = np.append(self.stale, False)

    def remove(self, key: Hashable, keep_static: bool = False) -> bool:
        """Remove obstacle ``key``; False if there was none."""
        slot = self._slots.pop(key, None)
        if slot is None:
            return False
        self._shapes.pop(key, None)
        self._orientations.pop(key, None)
        if not keep_static:
            self.static.discard(key)
        self._q.removeBody(int(self.bodies[slot]))
        last = len(self.keys) - 1
        if slot != last:  # move the last obstacle into the hole
            moved_key = self.keys[last]
            self.keys[slot] = moved_key
            self._slots[moved_key] = slot
            self.bodies[slot] = self.bodies[last]
            self.centres[slot] = self.centres[last]
            self.radii[slot] = self.radii[last]
            self.stale[slot] = self.stale[last]
        self.keys.pop()
        self.bodies = self.bodies[:last]
        self.centres = self.centres[:last]
        self.radii = self.radii[:last]
        self.stale = self.stale[:last]
        return True

    def clear(self) -> None:
        """Remove every obstacle but the static ones (a scene's)."""
        if self.static:
            for key in [k for k in self.keys if k not in self.static]:
                self.remove(key)
            return
        self._shapes.clear()
        self._orientations.clear()
        for body in self.bodies.tolist():
            self._q.removeBody(int(body))
        self._slots.clear()
        self.keys.clear()
        self.bodies = np.zeros(0, dtype=int)
        self.centres = np.zeros((0, 3))
        self.radii = np.zeros(0)
        self.stale = np.zeros(0, dtype=bool)

    def __contains__(self, key: Hashable) -> bool:
        return key in self._slots

    def get(self, key: Hashable) -> tuple[FloatArray, float]:
        """(centre (3,) [m], radius [m]) of obstacle ``key`` (KeyError if absent), as PyBullet has it."""
        slot = self._slots[key]
        self.sync(np.array([slot]))
        pos, _ = self._q.getBasePositionAndOrientation(int(self.bodies[slot]))
        return np.array(pos, dtype=float), float(self.radii[slot])

    def sync(self, slots: npt.NDArray[np.int_]) -> None:
        """Move the PyBullet bodies of ``slots`` whose position lags their centre."""
        stale = slots[self.stale[slots]]
        if len(stale) == 0:
            return
        reset = pb.resetBasePositionAndOrientation
        cid = int(self._q.client_id)
        identity = (0.0, 0.0, 0.0, 1.0)
        turned = self._orientations
        for slot, body, centre in zip(
            stale.tolist(), self.bodies[stale].tolist(), self.centres[stale].tolist(), strict=True
        ):
            orientation = turned.get(self.keys[slot], identity) if turned else identity
            reset(body, centre, orientation, physicsClientId=cid)
        self.stale[stale] = False

    def _sphere_shape(self, radius: float) -> tuple[int, int]:
        shapes = self._sphere_shapes.get(radius)
        if shapes is None:
            collision = self._q.createCollisionShape(pb.GEOM_SPHERE, radius=radius)
            visual = self._q.createVisualShape(pb.GEOM_SPHERE, radius=radius, rgbaColor=_OBSTACLE_RGBA)
            shapes = (collision, visual)
            self._sphere_shapes[radius] = shapes
        return shapes
