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
* **Obstacles** are collision spheres, boxes and cylinders (real GEOM_BOX / GEOM_CYLINDER
  bodies, :meth:`World.upsert_shape`; a static scene's stay through a clear) keyed by any
  hashable key, moved with ``resetBasePositionAndOrientation``. They are measured, never
  simulated: they live in a second PyBullet client (the query world) beside a kinematic copy
  of the robot, whose joints are set from the physics robot before each query. So they never
  push the robot, and the physics step does not grow with them (with 500 spheres in the
  stepped world a step took 150 us instead of 11).
* **Clearance** is the minimum signed distance [m] between the robot's collision geometry
  (all links, as PyBullet sees it: primitives and convex hulls of meshes) and all obstacles,
  negative when penetrating; an independent check of the controller's sphere model.
  **Self clearance** (:meth:`World.self_clearance`) is the same between groups of the
  robot's own links (Baxter's left arm against its right arm).

The parts: :mod:`reldist_ros.sim.bullet` (the PyBullet clients, loading the URDF: its
``package://`` meshes, implicit cylinders), :mod:`reldist_ros.sim.joints` (the joint and link
tables), :mod:`reldist_ros.sim.spheres` (the obstacles of the query world) and
:mod:`reldist_ros.sim.clearance` (the distance queries). No rclpy here.
"""

from __future__ import annotations

import contextlib
import math
from collections.abc import Hashable, Sequence
from pathlib import Path
from typing import Any, cast

import numpy as np
import numpy.typing as npt
import pybullet as pb

from reldist_ros.core.config import RobotSpec
from reldist_ros.core.exceptions import ConfigError, InvalidInput, JointNotFound
from reldist_ros.sim.bullet import Client, camera_image, load_robot
from reldist_ros.sim.clearance import ClearanceQueries
from reldist_ros.sim.joints import JointTable
from reldist_ros.sim.spheres import ObstacleSpheres

FloatArray = npt.NDArray[np.float64]

GRAVITY = (0.0, 0.0, -9.81)  # [m/s^2]
DEFAULT_POSITION_GAIN = 0.5  # PyBullet positionGain of the joint servos
DEFAULT_VELOCITY_GAIN = 1.0  # PyBullet velocityGain of the joint servos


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
        _check_servo(physics_rate, position_gain, velocity_gain)
        self.urdf = Path(urdf)
        self.physics_rate = float(physics_rate)
        self.dt = 1.0 / self.physics_rate  # [s] one physics step
        self.position_gain = float(position_gain)
        self.velocity_gain = float(velocity_gain)
        self.steps = 0  # physics steps taken since construction (or the last reset_time)

        self._p: Any = Client()
        self._p.setTimeStep(self.dt)
        self.gravity = np.array(GRAVITY if gravity else (0.0, 0.0, 0.0))  # [m/s^2] on the robot
        self.gravity_compensation = bool(gravity_compensation)
        acting = np.zeros(3) if self.gravity_compensation else self.gravity  # what the physics applies
        self._p.setGravity(*acting.tolist())
        self._q: Any = Client()  # the query world: obstacles and a kinematic copy of the robot
        self.robot, self._query_robot = load_robot(self._p, self._q, self.urdf)
        self._mirrored: tuple[int, int] | None = None  # (steps, resets) the copy was posed at
        self._resets = 0

        # Joint and link tables of the PyBullet body.
        self._joints = table = JointTable.read(self._p, self.robot, joints, locked_joints)
        self.base_link: str = table.base_link
        self.link_names: tuple[str, ...] = table.link_names
        self.joint_names: tuple[str, ...] = table.joint_names
        self.joint_indices = table.joint_indices  # (nv,)
        self.q_lower = table.q_lower  # (nv,) [rad]
        self.q_upper = table.q_upper  # (nv,) [rad]
        self.v_max = table.v_max  # (nv,) [rad/s]
        self.forces = table.forces  # (nv,) [N m]
        self.locked_names: tuple[str, ...] = table.locked_names
        self.moving_links: tuple[str, ...] = table.moving_links  # the links a controlled joint moves

        self._obstacles = ObstacleSpheres(self._q)
        self._queries = ClearanceQueries(self._q, self._query_robot, self._obstacles, table, self._mirror)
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
        table = self._joints
        for i, value in zip(table.locked_indices, table.locked_values, strict=True):
            self._p.resetJointState(self.robot, i, value, 0.0)
        if table.locked_indices:
            self._p.setJointMotorControlArray(
                self.robot,
                table.locked_indices,
                pb.POSITION_CONTROL,
                targetPositions=table.locked_values,
                targetVelocities=[0.0] * len(table.locked_indices),
                forces=table.locked_forces,
                positionGains=[self.position_gain] * len(table.locked_indices),
                velocityGains=[self.velocity_gain] * len(table.locked_indices),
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
        index = self._joints.joint_index
        if joint not in index:
            raise JointNotFound(joint, list(index))
        return float(self._p.getJointState(self.robot, index[joint])[0])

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
        return self._obstacles.upsert(keys, centres, radii)

    def upsert_shape(
        self,
        key: Hashable,
        kind: str,
        centre: npt.ArrayLike,
        orientation: Sequence[float],
        half: Sequence[float],
        static: bool = False,
    ) -> None:
        """Add or move the box or cylinder obstacle ``key``: a real PyBullet GEOM_BOX / GEOM_CYLINDER.

        ``kind`` "box" (``half``: half extents) or "cylinder" ((radius, radius, half height),
        axis z); orientation (x, y, z, w), world frame. ``static``: a scene's (kept by
        :meth:`clear_obstacles`). InvalidInput for a bad value.
        """
        self._obstacles.upsert_shape(key, kind, centre, orientation, half, static)

    def add_scene(self, objects: Sequence[Any]) -> None:
        """A static scene's objects (core/scene.py SceneObject): obstacles that stay through a clear."""
        for o in objects:
            if o.kind == "sphere":
                self.upsert_obstacle(o.key, o.position, o.half[0])
                self._obstacles.static.add(o.key)
            else:
                self.upsert_shape(o.key, o.kind, o.position, o.orientation, o.half, static=True)

    def remove_obstacle(self, key: Hashable) -> bool:
        """Remove obstacle ``key``; False if there was none."""
        return self._obstacles.remove(key)

    def clear_obstacles(self) -> None:
        """Remove every obstacle but a static scene's."""
        self._obstacles.clear()

    def has_obstacle(self, key: Hashable) -> bool:
        """Whether obstacle ``key`` is live."""
        return key in self._obstacles

    @property
    def obstacle_keys(self) -> tuple[Hashable, ...]:
        """Keys of the live obstacles."""
        return tuple(self._obstacles.keys)

    def obstacle(self, key: Hashable) -> tuple[FloatArray, float]:
        """(centre (3,) [m], radius [m]) of obstacle ``key`` (KeyError if absent), as PyBullet has it."""
        return self._obstacles.get(key)

    # --- clearance ---------------------------------------------------------------------------
    def obstacle_distances(
        self, max_distance: float = 1.0, links: Sequence[str] | None = None
    ) -> dict[Hashable, float]:
        """Signed distance [m] from the robot to each obstacle, capped at ``max_distance``.

        ``links`` restricts the robot side to those link names (default: every link).
        """
        return self._queries.obstacle_distances(max_distance, self._link_indices(links))

    def clearance(self, max_distance: float = 1.0, links: Sequence[str] | None = None) -> float:
        """Minimum signed distance [m] robot <-> obstacles (< 0: penetration), capped at ``max_distance``.

        ``max_distance`` is returned when no obstacle is within it (or there is none).
        ``links`` restricts the robot side to those link names (default: every link; pass
        :attr:`moving_links` to leave out the geometry that no controlled joint moves).
        Only obstacles whose sphere comes within ``max_distance`` of a link's bounding box
        are asked of PyBullet: the others cannot be nearer than ``max_distance``.
        """
        return self._queries.clearance(max_distance, self._link_indices(links))

    def nearest_link(
        self, key: Hashable, max_distance: float = 1.0, links: Sequence[str] | None = None
    ) -> tuple[float, str | None]:
        """(signed distance [m] robot <-> obstacle ``key``, the robot link nearest it).

        The link is None when no link is within ``max_distance`` (the distance is then
        ``max_distance``); ``links`` restricts the robot side as in :meth:`clearance`.
        """
        d, index = self._queries.nearest_link(key, max_distance, self._link_indices(links))
        if index is None:
            return d, None
        return d, self.base_link if index < 0 else self.link_names[index]

    def clearance_brute_force(self, max_distance: float = 1.0, links: Sequence[str] | None = None) -> float:
        """:meth:`clearance` without the bounding-box prefilter: every obstacle is queried (a check)."""
        return self._queries.clearance_brute_force(max_distance, self._link_indices(links))

    def self_clearance(self, groups: Sequence[Sequence[str]], max_distance: float = 1.0) -> float:
        """Minimum signed distance [m] between links of different ``groups`` (< 0: penetration).

        ``groups`` are lists of link names (see :meth:`self_collision_groups`); capped at
        ``max_distance``. Link pairs are asked of PyBullet nearest axis-aligned bound first,
        and no more once a bound passes the best distance so far.
        """
        return self._queries.self_clearance(groups, max_distance)

    def self_clearance_brute_force(self, groups: Sequence[Sequence[str]], max_distance: float = 1.0) -> float:
        """:meth:`self_clearance` asking PyBullet for every link pair (a check)."""
        return self._queries.self_clearance_brute_force(groups, max_distance)

    def self_collision_groups(self, spec: RobotSpec) -> tuple[tuple[str, ...], ...]:
        """The link names of each of ``spec.self_collision``'s point groups.

        A group's links are those that carry its points' frames and every link below them in
        the URDF tree (hands, grippers, fingers), leaving out the links of another group.
        """
        return self._queries.self_collision_groups(spec)

    def _link_indices(self, links: Sequence[str] | None) -> list[int] | None:
        return None if links is None else [self.link_index(n) for n in links]

    # --- inspection --------------------------------------------------------------------------
    def link_index(self, link: str) -> int:
        """PyBullet link index of URDF link ``link`` (-1 = the base)."""
        return self._joints.link(link)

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
        self._obstacles.sync(np.arange(len(self._obstacles)))
        self._mirror()  # the query world has the robot's pose and the obstacles
        lo, hi = self.robot_aabb()
        centre = (lo + hi) / 2.0 if target is None else np.asarray(target, dtype=float)
        if distance is None:
            distance = 0.6 * float(np.linalg.norm(hi - lo)) / math.tan(math.radians(fov) / 2.0)
        return camera_image(self._q, width, height, centre, float(distance), yaw, pitch, fov)

    def depth_image(
        self, width: int, height: int, view: Sequence[float], projection: Sequence[float]
    ) -> npt.NDArray[np.float32]:
        """The OpenGL depth buffer (height, width) in [0, 1] of the robot and obstacles (CPU renderer).

        ``view`` and ``projection`` are PyBullet's 16-number matrices (sim/camera.py makes them).
        """
        self._obstacles.sync(np.arange(len(self._obstacles)))
        self._mirror()  # the query world has the robot's pose and the obstacles
        _, _, _, depth, _ = self._q.getCameraImage(
            int(width),
            int(height),
            viewMatrix=list(view),
            projectionMatrix=list(projection),
            renderer=pb.ER_TINY_RENDERER,
            flags=pb.ER_NO_SEGMENTATION_MASK,
        )
        return np.asarray(depth, dtype=np.float32).reshape(int(height), int(width))

    def ray_test(self, starts: npt.ArrayLike, ends: npt.ArrayLike) -> FloatArray:
        """(n, 3) [m] the first hit of each ray start -> end on the robot or an obstacle; NaN: no hit."""
        self._obstacles.sync(np.arange(len(self._obstacles)))
        self._mirror()
        a = np.asarray(starts, dtype=float).reshape(-1, 3)
        b = np.asarray(ends, dtype=float).reshape(-1, 3)
        hits = self._q.rayTestBatch(a.tolist(), b.tolist())
        return np.array([h[3] if h[0] >= 0 else (math.nan,) * 3 for h in hits], dtype=float)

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
        movable = self._joints.movable_indices
        states = self._p.getJointStates(self.robot, movable)
        reset = pb.resetJointState
        cid = int(self._q.client_id)
        for i, state in zip(movable, states, strict=True):
            reset(self._query_robot, i, state[0], physicsClientId=cid)
        self._mirrored = now


def _check_servo(physics_rate: float, position_gain: float, velocity_gain: float) -> None:
    """ConfigError unless the physics rate and the servo gains are usable."""
    if not (physics_rate > 0 and math.isfinite(physics_rate)):
        raise ConfigError(f"physics_rate must be > 0 Hz, got {physics_rate}")
    if not (position_gain > 0 and velocity_gain >= 0):
        raise ConfigError(
            f"servo gains must be position_gain > 0, velocity_gain >= 0, got {position_gain}, {velocity_gain}"
        )
