"""A PyBullet world that stands in for the robot hardware: joints, servos, obstacles, clearance.

:class:`World` owns one PyBullet ``DIRECT`` client (no GUI, no shared state with any other
world in the process). It loads the URDF of a :class:`~reldist_ros.core.config.RobotSpec`
with a fixed base at the world origin and gravity on, maps the controlled joints (in
``spec.joints`` order, the order of every command and state) to PyBullet joint indices, and
holds every other movable joint at its locked value.

* **Servos.** :meth:`World.set_command` drives the controlled joints with PyBullet's
  ``POSITION_CONTROL`` (a velocity-level motor constraint on
  ``position_gain * (q* - q) + velocity_gain * (dq* - dq)``, the URDF effort as its force
  limit), so a joint follows a commanded trajectory closely (about one physics step behind).
* **Obstacles** are collision spheres keyed by any hashable key, moved with
  ``resetBasePositionAndOrientation``. They are measured, never simulated: they live in a
  second PyBullet client (the query world) beside a kinematic copy of the robot, whose joints
  are set from the physics robot before each query. So they never push the robot, and the
  physics step does not grow with them (with 500 spheres in the stepped world a step took
  150 us instead of 11).
* **Clearance** is the minimum signed distance [m] between the robot's collision geometry
  (all links, as PyBullet sees it: primitives and convex hulls of meshes) and all obstacles,
  negative when penetrating; an independent check of the controller's sphere model.
  **Self clearance** (:meth:`World.self_clearance`) is the same between groups of the
  robot's own links (Baxter's left arm against its right arm).

``package://`` mesh URIs (Baxter's meshes) are resolved by loading a temporary copy of the
URDF with absolute mesh paths. URDF cylinders are loaded as implicit cylinders, whose
distances are exact (PyBullet's default polygonal hull is 1 mm fatter). No rclpy here.
"""

from __future__ import annotations

import contextlib
import functools
import math
import re
import tempfile
import xml.etree.ElementTree as ET
from collections.abc import Hashable, Sequence
from pathlib import Path
from typing import Any, cast

import numpy as np
import numpy.typing as npt
import pybullet as pb

from reldist_ros.core.config import RobotSpec, example_robot_data_share, share_dir
from reldist_ros.core.exceptions import ConfigError, InvalidInput, JointNotFound

FloatArray = npt.NDArray[np.float64]

GRAVITY = (0.0, 0.0, -9.81)  # [m/s^2]
DEFAULT_POSITION_GAIN = 0.5  # PyBullet positionGain of the joint servos
DEFAULT_VELOCITY_GAIN = 1.0  # PyBullet velocityGain of the joint servos
DEFAULT_FORCE = 500.0  # [N m] servo force limit of a joint whose URDF effort is 0
_MASSLESS = 1e-3  # [kg] mass given to URDF links without <inertial> (PyBullet would use 1 kg)
_OBSTACLE_RGBA = (0.9, 0.1, 0.1, 0.5)
_FILENAME_RE = re.compile(r'filename="([^"]+)"')


class World:
    """One robot in one PyBullet DIRECT client, plus kinematic sphere obstacles.

    Args:
        urdf: the robot's URDF file.
        joints: controlled joint names, in command order.
        locked_joints: name: value [rad or m] for joints held still; every other movable
            joint of the URDF that is not controlled is held at 0.
        physics_rate: physics steps per simulated second [Hz].
        home: initial configuration of the controlled joints (default: zeros).
        position_gain: PyBullet positionGain of the servos.
        velocity_gain: PyBullet velocityGain of the servos.
        gravity: whether gravity acts on the robot.
        gravity_compensation: cancel gravity on every link a joint can move, as the robot's own
            joint controllers do (Baxter's s1 motors alone cannot hold a stretched arm); the
            servos then carry only the dynamic loads. The physics world holds the robot alone
            (obstacles live in the query world), so this is done by running it without
            gravity: the same as -m g at each such link's centre of mass every step (test_world
            compares the two), at 286 instead of 474 us per Baxter physics step.
    """

    def __init__(
        self,
        urdf: Path | str,
        joints: Sequence[str],
        locked_joints: dict[str, float] | None = None,
        physics_rate: float = 1000.0,
        home: npt.ArrayLike | None = None,
        position_gain: float = DEFAULT_POSITION_GAIN,
        velocity_gain: float = DEFAULT_VELOCITY_GAIN,
        gravity: bool = True,
        gravity_compensation: bool = False,
    ) -> None:
        if not (physics_rate > 0 and math.isfinite(physics_rate)):
            raise ConfigError(f"physics_rate must be > 0 Hz, got {physics_rate}")
        if not (position_gain > 0 and velocity_gain >= 0):
            raise ConfigError(
                f"servo gains must be position_gain > 0, velocity_gain >= 0, got "
                f"{position_gain}, {velocity_gain}"
            )
        self.urdf = Path(urdf)
        self.physics_rate = float(physics_rate)
        self.dt = 1.0 / self.physics_rate  # [s] one physics step
        self.position_gain = float(position_gain)
        self.velocity_gain = float(velocity_gain)
        self.steps = 0  # physics steps taken since construction (or the last reset_time)

        self._p: Any = _Client()
        self._p.setTimeStep(self.dt)
        self.gravity = np.array(GRAVITY if gravity else (0.0, 0.0, 0.0))  # [m/s^2] on the robot
        self.gravity_compensation = bool(gravity_compensation)
        acting = np.zeros(3) if self.gravity_compensation else self.gravity  # what the physics applies
        self._p.setGravity(*acting.tolist())
        self._q: Any = _Client()  # the query world: obstacles and a kinematic copy of the robot
        self.robot, self._query_robot = self._load_robot(self.urdf)
        self._mirrored: tuple[int, int] | None = None  # (steps, resets) the copy was posed at
        self._resets = 0

        # Joint and link tables of the PyBullet body.
        info = [self._p.getJointInfo(self.robot, i) for i in range(self._p.getNumJoints(self.robot))]
        self.base_link: str = self._p.getBodyInfo(self.robot)[0].decode()
        # PyBullet link i is the child link of joint i.
        self.link_names: tuple[str, ...] = tuple(row[12].decode() for row in info)
        by_name = {row[1].decode(): row for row in info}
        movable = [row[1].decode() for row in info if row[2] != pb.JOINT_FIXED]
        for name in joints:
            if name not in movable:
                raise JointNotFound(name, movable)
        locked = dict(locked_joints or {})
        for name in locked:
            if name not in movable:
                raise JointNotFound(name, movable)
        self.joint_names: tuple[str, ...] = tuple(joints)
        self.joint_indices = np.array([by_name[n][0] for n in joints], dtype=int)  # (nv,)
        self.q_lower = np.array([by_name[n][8] for n in joints], dtype=float)  # (nv,) [rad]
        self.q_upper = np.array([by_name[n][9] for n in joints], dtype=float)  # (nv,) [rad]
        self.v_max = np.array([by_name[n][11] for n in joints], dtype=float)  # (nv,) [rad/s]
        efforts = np.array([by_name[n][10] for n in joints], dtype=float)
        self.forces = np.where(efforts > 0, efforts, DEFAULT_FORCE)  # (nv,) [N m]
        self.locked_names: tuple[str, ...] = tuple(n for n in movable if n not in self.joint_names)
        self._locked_indices = [by_name[n][0] for n in self.locked_names]
        self._locked_values = [float(locked.get(n, 0.0)) for n in self.locked_names]
        locked_efforts = [by_name[n][10] for n in self.locked_names]
        self._locked_forces = [f if f > 0 else DEFAULT_FORCE for f in locked_efforts]
        self._joint_index = {row[1].decode(): row[0] for row in info}
        self._link_index = {name: i for i, name in enumerate(self.link_names)}
        self._link_index[self.base_link] = -1
        # Links that a controlled joint moves (the rest is fixed to the world).
        parent = {row[0]: row[16] for row in info}
        controlled = {int(i) for i in self.joint_indices}

        def moves(i: int) -> bool:
            return i >= 0 and (i in controlled or moves(parent[i]))

        self.moving_links: tuple[str, ...] = tuple(n for i, n in enumerate(self.link_names) if moves(i))

        # Obstacles: key -> slot; slot i holds body, centre and radius in parallel arrays
        # (removal moves the last slot into the hole). A body is moved in PyBullet lazily:
        # ``_stale`` marks slots whose PyBullet position lags ``_centres`` (see _sync).
        self._obstacles: dict[Hashable, int] = {}
        self._keys: list[Hashable] = []
        self._bodies = np.zeros(0, dtype=int)
        self._centres = np.zeros((0, 3))
        self._radii = np.zeros(0)
        self._stale = np.zeros(0, dtype=bool)
        self._robot_links = list(range(-1, len(self.link_names)))
        self._movable_indices = [by_name[n][0] for n in movable]
        self._sphere_shapes: dict[float, tuple[int, int]] = {}  # radius -> (collision, visual) shape
        self.nv = len(self.joint_names)
        self.reset(np.zeros(self.nv) if home is None else home)

    @classmethod
    def from_spec(cls, spec: RobotSpec, physics_rate: float = 1000.0, **kwargs: Any) -> World:
        """The world of ``spec``: its URDF, controlled and locked joints, starting at home."""
        return cls(
            spec.urdf,
            spec.joints,
            spec.locked_joints,
            physics_rate=physics_rate,
            home=np.asarray(spec.home, dtype=float),
            **kwargs,
        )

    # --- lifetime ----------------------------------------------------------------------------
    def close(self) -> None:
        """Disconnect the PyBullet clients (idempotent)."""
        for client in (self._p, getattr(self, "_q", None)):
            if client is not None:
                with contextlib.suppress(pb.error):
                    client.disconnect()
        self._p = self._q = None

    def __enter__(self) -> World:
        return self

    def __exit__(self, *exc: object) -> None:
        self.close()

    @property
    def client(self) -> int:
        """The PyBullet physics client id (for direct ``pybullet`` calls)."""
        return int(self._p.client_id)

    @property
    def time(self) -> float:
        """[s] simulated time: physics steps taken / physics_rate."""
        return self.steps / self.physics_rate

    # --- joints ------------------------------------------------------------------------------
    def reset(self, q: npt.ArrayLike, dq: npt.ArrayLike | None = None) -> None:
        """Teleport the controlled joints to ``q`` [rad] (velocities ``dq``, default 0) and hold there."""
        q = self._vector(q, "q")
        self._resets += 1
        dq = np.zeros(self.nv) if dq is None else self._vector(dq, "dq")
        for i, qi, vi in zip(self.joint_indices, q, dq, strict=True):
            self._p.resetJointState(self.robot, int(i), float(qi), float(vi))
        for i, value in zip(self._locked_indices, self._locked_values, strict=True):
            self._p.resetJointState(self.robot, i, value, 0.0)
        if self._locked_indices:
            self._p.setJointMotorControlArray(
                self.robot,
                self._locked_indices,
                pb.POSITION_CONTROL,
                targetPositions=self._locked_values,
                targetVelocities=[0.0] * len(self._locked_indices),
                forces=self._locked_forces,
                positionGains=[self.position_gain] * len(self._locked_indices),
                velocityGains=[self.velocity_gain] * len(self._locked_indices),
            )
        self.set_command(q, np.zeros(self.nv))

    def set_command(self, q_target: npt.ArrayLike, dq_target: npt.ArrayLike | None = None) -> None:
        """Servo the controlled joints to ``q_target`` [rad] with feed-forward ``dq_target`` [rad/s].

        The target is clipped into the joint limits, and a clipped joint gets no feed-forward
        (it holds at its limit); the target holds until the next call.
        """
        raw = self._vector(q_target, "q_target")
        q = np.clip(raw, self.q_lower, self.q_upper)
        dq = np.zeros(self.nv) if dq_target is None else self._vector(dq_target, "dq_target")
        dq = np.where(q == raw, dq, 0.0)
        self._p.setJointMotorControlArray(
            self.robot,
            self.joint_indices.tolist(),
            pb.POSITION_CONTROL,
            targetPositions=q.tolist(),
            targetVelocities=dq.tolist(),
            forces=self.forces.tolist(),
            positionGains=[self.position_gain] * self.nv,
            velocityGains=[self.velocity_gain] * self.nv,
        )

    def step(self, n: int = 1) -> None:
        """Advance the physics by ``n`` steps of 1/physics_rate s each."""
        for _ in range(int(n)):
            self._p.stepSimulation()
        self.steps += int(n)

    def joint_state(self) -> tuple[FloatArray, FloatArray]:
        """(q (nv,) [rad], dq (nv,) [rad/s]) of the controlled joints, command order."""
        states = self._p.getJointStates(self.robot, self.joint_indices.tolist())
        q = np.array([s[0] for s in states], dtype=float)
        dq = np.array([s[1] for s in states], dtype=float)
        return q, dq

    def joint_position(self, joint: str) -> float:
        """Position [rad or m] of any URDF joint (controlled, locked or fixed) by name."""
        if joint not in self._joint_index:
            raise JointNotFound(joint, list(self._joint_index))
        return float(self._p.getJointState(self.robot, self._joint_index[joint])[0])

    # --- obstacles ---------------------------------------------------------------------------
    def upsert_obstacle(self, key: Hashable, centre: npt.ArrayLike, radius: float) -> None:
        """Add the sphere obstacle ``key`` or move/resize it; centre [m] world frame, radius [m]."""
        self.upsert_obstacles([key], cast(npt.ArrayLike, [centre]), [radius])

    def upsert_obstacles(
        self, keys: Sequence[Hashable], centres: npt.ArrayLike, radii: npt.ArrayLike
    ) -> list[str]:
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
        found = list(map(self._obstacles.get, keys))
        slot = np.array([-1 if x is None else x for x in found] if None in found else found, dtype=int)
        move = ok_c & ok_r & (slot >= 0)
        move[move] = self._radii[slot[move]] == r[move]
        if move.any():
            idx, new = slot[move], c[move]
            changed = np.any(self._centres[idx] != new, axis=1)
            idx = idx[changed]
            self._centres[idx] = new[changed]
            self._stale[idx] = True
        if not move.all():
            for i in np.flatnonzero(ok_c & ok_r & ~move).tolist():
                self.remove_obstacle(keys[i])  # a new radius is a new body
                self._create_obstacle(keys[i], c[i], float(r[i]))
        return errors

    def _create_obstacle(self, key: Hashable, centre: FloatArray, radius: float) -> None:
        collision, visual = self._sphere_shape(radius)
        body = self._q.createMultiBody(
            baseMass=0.0,
            baseCollisionShapeIndex=collision,
            baseVisualShapeIndex=visual,
            basePosition=centre.tolist(),
        )
        self._obstacles[key] = len(self._keys)
        self._keys.append(key)
        self._bodies = np.append(self._bodies, int(body))
        self._centres = np.vstack([self._centres, centre[None, :]])
        self._radii = np.append(self._radii, radius)
        self._stale = np.append(self._stale, False)

    def remove_obstacle(self, key: Hashable) -> bool:
        """Remove obstacle ``key``; False if there was none."""
        slot = self._obstacles.pop(key, None)
        if slot is None:
            return False
        self._q.removeBody(int(self._bodies[slot]))
        last = len(self._keys) - 1
        if slot != last:  # move the last obstacle into the hole
            moved_key = self._keys[last]
            self._keys[slot] = moved_key
            self._obstacles[moved_key] = slot
            self._bodies[slot] = self._bodies[last]
            self._centres[slot] = self._centres[last]
            self._radii[slot] = self._radii[last]
            self._stale[slot] = self._stale[last]
        self._keys.pop()
        self._bodies = self._bodies[:last]
        self._centres = self._centres[:last]
        self._radii = self._radii[:last]
        self._stale = self._stale[:last]
        return True

    def clear_obstacles(self) -> None:
        """Remove every obstacle."""
        for body in self._bodies.tolist():
            self._q.removeBody(int(body))
        self._obstacles.clear()
        self._keys.clear()
        self._bodies = np.zeros(0, dtype=int)
        self._centres = np.zeros((0, 3))
        self._radii = np.zeros(0)
        self._stale = np.zeros(0, dtype=bool)

    def has_obstacle(self, key: Hashable) -> bool:
        """Whether obstacle ``key`` is live."""
        return key in self._obstacles

    @property
    def obstacle_keys(self) -> tuple[Hashable, ...]:
        """Keys of the live obstacles."""
        return tuple(self._keys)

    def obstacle(self, key: Hashable) -> tuple[FloatArray, float]:
        """(centre (3,) [m], radius [m]) of obstacle ``key`` (KeyError if absent), as PyBullet has it."""
        slot = self._obstacles[key]
        self._sync(np.array([slot]))
        pos, _ = self._q.getBasePositionAndOrientation(int(self._bodies[slot]))
        return np.array(pos, dtype=float), float(self._radii[slot])

    def obstacle_distances(
        self, max_distance: float = 1.0, links: Sequence[str] | None = None
    ) -> dict[Hashable, float]:
        """Signed distance [m] from the robot to each obstacle, capped at ``max_distance``.

        ``links`` restricts the robot side to those link names (default: every link).
        """
        indices = None if links is None else [self.link_index(n) for n in links]
        near = self._near(max_distance, indices)
        out = dict.fromkeys(self._keys, float(max_distance))
        for slot in near.tolist():
            out[self._keys[slot]] = self._distance(int(self._bodies[slot]), max_distance, indices)
        return out

    def clearance(self, max_distance: float = 1.0, links: Sequence[str] | None = None) -> float:
        """Minimum signed distance [m] robot <-> obstacles (< 0: penetration), capped at ``max_distance``.

        ``max_distance`` is returned when no obstacle is within it (or there is none).
        ``links`` restricts the robot side to those link names (default: every link; pass
        :attr:`moving_links` to leave out the geometry that no controlled joint moves).
        Only obstacles whose sphere comes within ``max_distance`` of a link's bounding box
        are asked of PyBullet: the others cannot be nearer than ``max_distance``.
        """
        indices = None if links is None else [self.link_index(n) for n in links]
        d = float(max_distance)
        slots, bound = self._candidates(max_distance, indices)
        # Nearest bound first; once a bound is beyond the best distance so far, so are the rest.
        for i in np.argsort(bound, kind="stable").tolist():
            if bound[i] > d:
                break
            self._sync(slots[i : i + 1])
            d = min(d, self._distance(int(self._bodies[slots[i]]), max_distance, indices))
        return d

    def clearance_brute_force(self, max_distance: float = 1.0, links: Sequence[str] | None = None) -> float:
        """:meth:`clearance` without the bounding-box prefilter: every obstacle is queried (a check)."""
        indices = None if links is None else [self.link_index(n) for n in links]
        self._sync(np.arange(len(self._keys)))
        self._mirror()
        d = float(max_distance)
        for body in self._bodies.tolist():
            d = min(d, self._distance(int(body), max_distance, indices))
        return d

    def self_clearance(self, groups: Sequence[Sequence[str]], max_distance: float = 1.0) -> float:
        """Minimum signed distance [m] between links of different ``groups`` (< 0: penetration).

        ``groups`` are lists of link names (see :meth:`self_collision_groups`); capped at
        ``max_distance``. Link pairs are asked of PyBullet nearest axis-aligned bound first,
        and no more once a bound passes the best distance so far.
        """
        pairs, bound = self._self_pairs(groups)
        d = float(max_distance)
        for k in np.argsort(bound, kind="stable").tolist():
            if bound[k] > d:
                break
            a, b = pairs[k]
            d = min(d, self._link_distance(a, b, d))
        return d

    def self_clearance_brute_force(self, groups: Sequence[Sequence[str]], max_distance: float = 1.0) -> float:
        """:meth:`self_clearance` asking PyBullet for every link pair (a check)."""
        pairs, _ = self._self_pairs(groups)
        d = float(max_distance)
        for a, b in pairs:
            d = min(d, self._link_distance(a, b, float(max_distance)))
        return d

    def self_collision_groups(self, spec: RobotSpec) -> tuple[tuple[str, ...], ...]:
        """The link names of each of ``spec.self_collision``'s point groups.

        A group's links are those that carry its points' frames and every link below them in
        the URDF tree (hands, grippers, fingers), leaving out the links of another group.
        """
        children: dict[int, list[int]] = {}
        for i in range(len(self.link_names)):
            children.setdefault(self._p.getJointInfo(self.robot, i)[16], []).append(i)
        frames = {p.name: p.frame for p in spec.points}
        out: list[set[int]] = []
        for group in spec.self_collision:
            todo = [self.link_index(frames[n]) for n in group]
            links: set[int] = set()
            while todo:
                i = todo.pop()
                if i not in links:
                    links.add(i)
                    todo += children.get(i, [])
            out.append(links)
        shared = set.intersection(*out) if out else set()
        names = []
        for links in out:
            kept = sorted(i for i in links - shared if i >= 0 and self._has_collision(i))
            names.append(tuple(self.link_names[i] for i in kept))
        return tuple(names)

    def _has_collision(self, link: int) -> bool:
        return bool(self._q.getCollisionShapeData(self._query_robot, link))

    def _self_pairs(self, groups: Sequence[Sequence[str]]) -> tuple[list[tuple[int, int]], FloatArray]:
        """The link pairs of different groups and a lower bound [m] of each distance (AABBs)."""
        self._mirror()
        idx = [[self.link_index(n) for n in g] for g in groups]
        pairs = [
            (a, b) for g, first in enumerate(idx) for second in idx[g + 1 :] for a in first for b in second
        ]
        if not pairs:
            return pairs, np.zeros(0)
        links = sorted({i for pair in pairs for i in pair})
        box = {i: np.asarray(self._q.getAABB(self._query_robot, i), dtype=float) for i in links}
        lo_a = np.array([box[a][0] for a, _ in pairs])
        hi_a = np.array([box[a][1] for a, _ in pairs])
        lo_b = np.array([box[b][0] for _, b in pairs])
        hi_b = np.array([box[b][1] for _, b in pairs])
        gap3 = np.maximum(np.maximum(lo_a - hi_b, lo_b - hi_a), 0.0)  # (P, 3)
        gap = np.sqrt(np.einsum("pk,pk->p", gap3, gap3))
        # A millimetre of slack against rounding (the boxes hold the padded geometry); boxes
        # that overlap bound nothing (the links may penetrate by any depth).
        return pairs, np.where(gap > 0.0, gap - 1e-3, -np.inf)

    def _link_distance(self, a: int, b: int, max_distance: float) -> float:
        """PyBullet's distance between links ``a`` and ``b`` of the robot (query world, posed)."""
        robot = self._query_robot
        points = self._q.getClosestPoints(
            bodyA=robot, bodyB=robot, distance=float(max_distance), linkIndexA=a, linkIndexB=b
        )
        if not points:
            return float(max_distance)
        return float(min(min(pt[8] for pt in points), max_distance))

    def _near(self, max_distance: float, links: list[int] | None) -> npt.NDArray[np.int_]:
        """Slots of the obstacles that may lie within ``max_distance`` of the robot (synced)."""
        near, _ = self._candidates(max_distance, links)
        self._sync(near)
        return near

    def _candidates(
        self, max_distance: float, links: list[int] | None
    ) -> tuple[npt.NDArray[np.int_], FloatArray]:
        """Slots of the obstacles that may lie within ``max_distance`` of the robot (not synced).

        With a lower bound [m] of the distance of each.
        """
        if len(self._keys) == 0:
            return np.zeros(0, dtype=int), np.zeros(0)
        self._mirror()
        q, robot = self._q, self._query_robot
        boxes = [q.getAABB(robot, i) for i in (self._robot_links if links is None else links)]
        box = np.asarray(boxes, dtype=float)  # (L, 2, 3)
        lo, hi = box[:, 0, :], box[:, 1, :]
        # The AABBs hold the geometry (PyBullet pads them by the collision margin); keep a
        # millimetre of slack against rounding so that the filter never drops a true minimum.
        limit = float(max_distance) + 1e-3
        # First against the box around all links (never farther than any link's box; 1 nm of
        # slack for rounding), then the obstacles left against each link's box.
        c = self._centres
        gap = np.maximum(np.maximum(lo.min(axis=0) - c, c - hi.max(axis=0)), 0.0)  # (N, 3)
        maybe = np.flatnonzero(np.sqrt(np.einsum("nk,nk->n", gap, gap)) - self._radii <= limit + 1e-9)
        c = c[None, maybe, :]  # (1, n, 3)
        gap3 = np.maximum(np.maximum(lo[:, None, :] - c, c - hi[:, None, :]), 0.0)  # (L, n, 3)
        box_gap = np.sqrt(np.einsum("lnk,lnk->ln", gap3, gap3)).min(axis=0)  # (n,)
        surface = box_gap - self._radii[maybe]
        inside = surface <= limit
        # A sphere that reaches into a box may penetrate the link by more than its radius:
        # no lower bound then (-inf), so that the nearest-bound-first search never stops early.
        bound = np.where(box_gap[inside] > 0.0, surface[inside] - 1e-3, -np.inf)
        return maybe[inside], bound

    def _sync(self, slots: npt.NDArray[np.int_]) -> None:
        """Move the PyBullet bodies of ``slots`` whose position lags their centre."""
        stale = slots[self._stale[slots]]
        if len(stale) == 0:
            return
        reset = pb.resetBasePositionAndOrientation
        cid = int(self._q.client_id)
        identity = (0.0, 0.0, 0.0, 1.0)
        for body, centre in zip(self._bodies[stale].tolist(), self._centres[stale].tolist(), strict=True):
            reset(body, centre, identity, physicsClientId=cid)
        self._stale[stale] = False

    def _distance(self, body: int, max_distance: float, links: list[int] | None) -> float:
        """PyBullet's distance robot <-> ``body`` in the query world (posed by :meth:`_mirror`)."""
        if links is None:
            points = self._q.getClosestPoints(
                bodyA=self._query_robot, bodyB=body, distance=float(max_distance)
            )
        else:
            points = [
                pt
                for i in links
                for pt in self._q.getClosestPoints(
                    bodyA=self._query_robot, bodyB=body, distance=float(max_distance), linkIndexA=i
                )
            ]
        if not points:
            return float(max_distance)
        return float(min(min(pt[8] for pt in points), max_distance))

    def _sphere_shape(self, radius: float) -> tuple[int, int]:
        shapes = self._sphere_shapes.get(radius)
        if shapes is None:
            collision = self._q.createCollisionShape(pb.GEOM_SPHERE, radius=radius)
            visual = self._q.createVisualShape(pb.GEOM_SPHERE, radius=radius, rgbaColor=_OBSTACLE_RGBA)
            shapes = (collision, visual)
            self._sphere_shapes[radius] = shapes
        return shapes

    # --- inspection --------------------------------------------------------------------------
    def link_index(self, link: str) -> int:
        """PyBullet link index of URDF link ``link`` (-1 = the base)."""
        try:
            return self._link_index[link]
        except KeyError:
            raise ConfigError(
                f"link {link!r} is not in the PyBullet body; links are {sorted(self._link_index)}"
            ) from None

    def link_pose(self, link: str) -> tuple[FloatArray, FloatArray]:
        """(position (3,) [m], quaternion (x, y, z, w)) of URDF link frame ``link``, world frame."""
        i = self.link_index(link)
        if i < 0:
            # PyBullet reports the base's inertial frame; undo the URDF <inertial> offset.
            com_pos, com_quat = self._p.getBasePositionAndOrientation(self.robot)
            local_pos, local_quat = self._p.getDynamicsInfo(self.robot, -1)[3:5]
            inv_pos, inv_quat = self._p.invertTransform(local_pos, local_quat)
            pos, quat = self._p.multiplyTransforms(com_pos, com_quat, inv_pos, inv_quat)
        else:
            state = self._p.getLinkState(self.robot, i, computeForwardKinematics=True)
            pos, quat = state[4], state[5]  # the URDF link frame, not the inertial frame
        return np.array(pos, dtype=float), np.array(quat, dtype=float)

    def link_world_positions(self) -> dict[str, FloatArray]:
        """World position [m] of every URDF link frame, by link name (for debugging)."""
        return {name: self.link_pose(name)[0] for name in (self.base_link, *self.link_names)}

    def robot_aabb(self) -> tuple[FloatArray, FloatArray]:
        """(lower (3,), upper (3,)) [m] axis-aligned bounds of the robot's collision geometry."""
        lo = np.full(3, np.inf)
        hi = np.full(3, -np.inf)
        for link in range(-1, len(self.link_names)):
            a, b = self._p.getAABB(self.robot, link)
            lo = np.minimum(lo, a)
            hi = np.maximum(hi, b)
        return lo, hi

    def render(
        self,
        width: int = 480,
        height: int = 360,
        target: Sequence[float] | None = None,
        distance: float | None = None,
        yaw: float = 45.0,
        pitch: float = -25.0,
        fov: float = 50.0,
    ) -> npt.NDArray[np.uint8]:
        """An RGB snapshot (height, width, 3) uint8 with the CPU (tiny) renderer.

        The camera looks at ``target`` [m] (default: centre of the robot's bounds) from
        ``distance`` [m] (default: fits the robot), ``yaw``/``pitch`` [deg], vertical ``fov`` [deg].
        """
        self._sync(np.arange(len(self._keys)))
        self._mirror()  # the query world has the robot's pose and the obstacles
        lo, hi = self.robot_aabb()
        centre = (lo + hi) / 2.0 if target is None else np.asarray(target, dtype=float)
        if distance is None:
            distance = 0.6 * float(np.linalg.norm(hi - lo)) / math.tan(math.radians(fov) / 2.0)
        view = self._q.computeViewMatrixFromYawPitchRoll(
            cameraTargetPosition=[float(x) for x in centre],
            distance=float(distance),
            yaw=float(yaw),
            pitch=float(pitch),
            roll=0.0,
            upAxisIndex=2,
        )
        proj = self._q.computeProjectionMatrixFOV(
            fov=float(fov), aspect=width / height, nearVal=0.05, farVal=float(distance) * 4.0 + 5.0
        )
        _, _, rgba, _, _ = self._q.getCameraImage(
            int(width), int(height), viewMatrix=view, projectionMatrix=proj, renderer=pb.ER_TINY_RENDERER
        )
        image = np.asarray(rgba, dtype=np.uint8).reshape(int(height), int(width), 4)
        return np.ascontiguousarray(image[:, :, :3])

    # --- helpers -----------------------------------------------------------------------------
    def _vector(self, v: npt.ArrayLike, what: str) -> FloatArray:
        x = np.asarray(v, dtype=float)
        if x.shape != (self.nv,) or not np.all(np.isfinite(x)):
            raise InvalidInput(f"{what} must be {self.nv} finite numbers, got {np.asarray(v).tolist()}")
        return x

    def _mirror(self) -> None:
        """Pose the query world's robot copy as the physics robot is now (once per step)."""
        now = (self.steps, self._resets)
        if self._mirrored == now:
            return
        states = self._p.getJointStates(self.robot, self._movable_indices)
        reset = pb.resetJointState
        cid = int(self._q.client_id)
        for i, state in zip(self._movable_indices, states, strict=True):
            reset(self._query_robot, i, state[0], physicsClientId=cid)
        self._mirrored = now

    def _load_robot(self, urdf: Path) -> tuple[int, int]:
        """The robot's body in the physics world and in the query world."""
        text = urdf.read_text()
        # Implicit cylinders: exact distances (the default convex-hull cylinder is 1 mm fatter).
        flags = pb.URDF_USE_INERTIA_FROM_FILE | pb.URDF_USE_IMPLICIT_CYLINDER
        rewritten = _absolute_mesh_paths(text, urdf.parent)
        with tempfile.TemporaryDirectory(prefix="reldist_urdf_") as tmp:
            path = urdf
            if rewritten != text:
                path = Path(tmp) / urdf.name
                path.write_text(rewritten)
            body, query_body = (
                c.loadURDF(str(path), useFixedBase=True, flags=flags) for c in (self._p, self._q)
            )
        # PyBullet gives links without <inertial> 1 kg (Baxter has many such frames on its
        # hands); make them negligible so that they do not load the servos (physics world only).
        names = _links_without_inertial(text)
        for i in range(self._p.getNumJoints(body)):
            if self._p.getJointInfo(body, i)[12].decode() in names:
                self._p.changeDynamics(body, i, mass=_MASSLESS, localInertiaDiagonal=[1e-7] * 3)
        return int(body), int(query_body)


class _Client:
    """One PyBullet DIRECT connection; ``client.f(...)`` is ``pybullet.f(..., physicsClientId=id)``."""

    def __init__(self) -> None:
        self.client_id: int = pb.connect(pb.DIRECT)

    def __getattr__(self, name: str) -> Any:
        return functools.partial(getattr(pb, name), physicsClientId=self.client_id)


def _absolute_mesh_paths(text: str, base: Path) -> str:
    """URDF text with ``package://`` and relative mesh filenames made absolute (if any)."""
    if "package://" not in text:
        return text  # relative paths resolve against the original file: nothing to do

    def fix(match: re.Match[str]) -> str:
        return f'filename="{_resolve_mesh(match.group(1), base)}"'

    return _FILENAME_RE.sub(fix, text)


def _resolve_mesh(uri: str, base: Path) -> str:
    if uri.startswith("package://"):
        package, _, rest = uri[len("package://") :].partition("/")
        if package == "reldist_ros":
            return str(share_dir() / rest)
        if package == "example-robot-data":
            return str(example_robot_data_share() / rest)
        try:
            from ament_index_python.packages import get_package_share_directory

            return str(Path(get_package_share_directory(package)) / rest)
        except (ImportError, LookupError, ValueError):
            return uri  # left for PyBullet's own search
    if uri.startswith("file://"):
        return uri[len("file://") :]
    path = Path(uri)
    return str(path if path.is_absolute() else base / path)


def _links_without_inertial(text: str) -> set[str]:
    root = ET.fromstring(text)
    return {link.get("name", "") for link in root.iter("link") if link.find("inertial") is None}
