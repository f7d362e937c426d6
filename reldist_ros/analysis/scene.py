"""The scene of a run at one sample, rendered by PyBullet: the camera, the world, the edges.

For the report's snapshot (Fig. 5; the figure itself is drawn by
:func:`reldist_ros.analysis.plots.plot_snapshot`):

* :class:`Scene`: a PyBullet world posed at a joint state with the obstacle spheres (the
  sim's :class:`~reldist_ros.sim.world.World` when it imports, else a bare client loading
  the URDF), rendered with the tiny renderer;
* :func:`snapshot_camera`: a camera that keeps a box of the world in view, and
  :class:`Camera`, which projects world points and spheres into its image;
* :func:`snapshot_edges`: the virtual points and the goal and obstacle edges active at a
  sample, as the controller activates them.
"""

from __future__ import annotations

import math
from collections.abc import Hashable, Sequence
from dataclasses import dataclass
from typing import Any

import numpy as np
import numpy.typing as npt

from reldist_ros.analysis.run import Run, goal_vertices
from reldist_ros.core.config import RobotSpec

FloatArray = npt.NDArray[np.float64]


@dataclass(frozen=True)
class Camera:
    """PyBullet view and projection matrices (column-major lists of 16) and the image size."""

    view: tuple[float, ...]
    projection: tuple[float, ...]
    width: int
    height: int

    def project(self, points: FloatArray) -> tuple[FloatArray, npt.NDArray[np.bool_]]:
        """Pixel coordinates (N, 2) (x right, y down) of world points (N, 3) and which are in front."""
        v = np.array(self.view).reshape(4, 4, order="F")
        p = np.array(self.projection).reshape(4, 4, order="F")
        h = np.hstack([points, np.ones((len(points), 1))]) @ (p @ v).T  # (N, 4) clip coordinates
        front = h[:, 3] > 1e-9
        w = np.where(front, h[:, 3], 1.0)
        ndc = h[:, :2] / w[:, None]
        px = np.column_stack([(ndc[:, 0] + 1.0) * 0.5 * self.width, (1.0 - ndc[:, 1]) * 0.5 * self.height])
        return px, front

    def circle(self, centre: FloatArray, radius: float) -> tuple[FloatArray, float] | None:
        """The image of a sphere (centre (3,) [m], radius [m]): pixel centre (2,), radius [px].

        The radius is that of the sphere's rim across the line of sight (the camera's up axis);
        None when the centre is behind the camera.
        """
        up = np.array(self.view).reshape(4, 4, order="F")[1, :3]  # camera up, world frame
        px, front = self.project(np.array([centre, centre + radius * up]))
        if not front.all():
            return None
        return px[0], float(np.linalg.norm(px[1] - px[0]))


class Scene:
    """A PyBullet scene for the snapshot: the sim's World if available, else a bare client."""

    def __init__(self, spec: RobotSpec) -> None:
        import pybullet as pb

        self.pb = pb
        self.world: Any = None
        try:
            from reldist_ros.sim.world import World

            self.world = World.from_spec(spec)
            self.client = int(self.world.client)
            self.robot = int(self.world.robot)
        except (ImportError, AttributeError, TypeError):
            self.world = None
            self.client = pb.connect(pb.DIRECT)
            self.robot = pb.loadURDF(str(spec.urdf), useFixedBase=True, physicsClientId=self.client)
        self.joints = {}
        for i in range(pb.getNumJoints(self.robot, physicsClientId=self.client)):
            info = pb.getJointInfo(self.robot, i, physicsClientId=self.client)
            self.joints[info[1].decode()] = i
        self.spec = spec

    def set(self, q: FloatArray, obstacles: dict[Hashable, tuple[FloatArray, float]]) -> None:
        """Pose the robot at ``q`` (nv,) [rad] (command order) among ``obstacles`` (centre, radius)."""
        pb = self.pb
        if self.world is not None:
            self.world.reset(q)
            for key, (centre, radius) in obstacles.items():
                self.world.upsert_obstacle(key, centre, radius)
            return
        for name, value in self.spec.locked_joints.items():
            pb.resetJointState(self.robot, self.joints[name], value, physicsClientId=self.client)
        for name, value in zip(self.spec.joints, q, strict=True):
            pb.resetJointState(self.robot, self.joints[name], float(value), physicsClientId=self.client)
        for centre, radius in obstacles.values():
            self.sphere(centre, radius, (0.9, 0.1, 0.1, 0.5))

    def sphere(self, centre: FloatArray, radius: float, rgba: Sequence[float]) -> None:
        """Add a visual sphere (centre (3,) [m], radius [m], colour RGBA in [0, 1])."""
        pb = self.pb
        shape = pb.createVisualShape(
            pb.GEOM_SPHERE, radius=radius, rgbaColor=list(rgba), physicsClientId=self.client
        )
        pb.createMultiBody(
            baseMass=0.0,
            baseCollisionShapeIndex=-1,
            baseVisualShapeIndex=shape,
            basePosition=[float(c) for c in centre],
            physicsClientId=self.client,
        )

    def render(self, camera: Camera) -> npt.NDArray[np.uint8]:
        """The RGB image (height, width, 3) of the scene seen by ``camera``."""
        pb = self.pb
        _, _, rgba, _, _ = pb.getCameraImage(
            camera.width,
            camera.height,
            viewMatrix=list(camera.view),
            projectionMatrix=list(camera.projection),
            renderer=pb.ER_TINY_RENDERER,
            physicsClientId=self.client,
        )
        return np.asarray(rgba, dtype=np.uint8).reshape(camera.height, camera.width, 4)[:, :, :3]

    def close(self) -> None:
        """Close the world (or disconnect the bare client)."""
        if self.world is not None:
            self.world.close()
        else:
            self.pb.disconnect(physicsClientId=self.client)


def snapshot_edges(
    run: Run, i: int
) -> tuple[FloatArray, list[tuple[FloatArray, FloatArray]], list[tuple[FloatArray, FloatArray]]]:
    """Points (M, 3), goal edges and obstacle edges (pairs of world points) at joint state ``i``.

    Obstacle edges join a collision point to an obstacle centre while their surface distance
    is below the controller's influence distance (``obstacle_influence``, 0.3 m by default),
    as the controller activates them.
    """
    from reldist_ros.core.robot import RobotModel

    spec = run.spec
    model = RobotModel(spec)
    positions = np.array(model.compute(run.q[i]).positions)  # (M, 3)
    t = run.series.t[i : i + 1]
    goal_edges = []
    for g in spec.goals:
        vertex = goal_vertices(spec, g, positions[None], t, run.targets)[0]
        goal_edges.append((positions[spec.point_index(g.point)], vertex))
    influence = float(spec.controller.get("obstacle_influence", 0.3))
    obstacle_edges = []
    for centre, radius in run.obstacles.at(float(t[0])).values():
        for j, p in enumerate(spec.points):
            if p.radius > 0 and np.linalg.norm(positions[j] - centre) - p.radius - radius < influence:
                obstacle_edges.append((positions[j], centre))
    return positions, goal_edges, obstacle_edges


def snapshot_camera(scene: Scene, bounds: tuple[FloatArray, FloatArray], width: int, height: int) -> Camera:
    """A camera looking at the box ``bounds`` (lo (3,), hi (3,) [m]) from the front left, all in view."""
    lo, hi = bounds
    fov = 50.0  # [deg] vertical
    distance = 0.5 * float(np.linalg.norm(hi - lo)) / math.tan(math.radians(fov) / 2.0)
    pb = scene.pb
    view = pb.computeViewMatrixFromYawPitchRoll(
        cameraTargetPosition=((lo + hi) / 2.0).tolist(),
        distance=distance,
        yaw=50.0,
        pitch=-20.0,
        roll=0.0,
        upAxisIndex=2,
        physicsClientId=scene.client,
    )
    proj = pb.computeProjectionMatrixFOV(
        fov=fov,
        aspect=width / height,
        nearVal=0.05,
        farVal=4.0 * distance + 5.0,
        physicsClientId=scene.client,
    )
    return Camera(tuple(view), tuple(proj), width, height)
