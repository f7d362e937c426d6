"""The ``camera`` node: a simulated depth camera in its own process (as Gazebo's camera is a plugin).

    ros2 run reldist_ros camera --ros-args -p rate:=15.0 -p width:=320 -p height:=240

It keeps its own PyBullet world (:class:`~reldist_ros.sim.world.World` of the robot file), set
to the latest ``joint_states``, with the sphere obstacles of ``obstacles`` (MarkerArray,
through the sim's own :class:`~reldist_ros.nodes.sim_scene.SceneInput`), renders its depth
buffer at ``rate`` on the node clock (sim time with ``use_sim_time``) with PyBullet's CPU
renderer (:class:`~reldist_ros.sim.camera.DepthCamera`) and publishes the points on
``cloud_topic`` (default ``camera/depth/points``): PointCloud2, FLOAT32 x y z, organized
``height`` x ``width``, NaN where no depth, in ``camera_frame`` (``camera_depth_optical_frame``:
z forward, x right, y down) at ``camera_pose`` (the perception node's parameter, same numbers).
Each frame is stamped with the joint state it shows (the exposure instant), else the clock.

``obstacle_cloud`` is *not* rendered unless ``render_obstacle_cloud`` is set: next to the
perception node it is the camera's own output, and rendering it would make phantoms of it.
``camera/status`` gives the rate achieved and the render time (the tiny renderer takes about
20 ms for 640 x 480 here, so 30 Hz is about what one core gives).
"""

from __future__ import annotations

import sys
import time
from collections import deque
from typing import Any

import numpy as np
from builtin_interfaces.msg import Time
from diagnostic_msgs.msg import DiagnosticArray, DiagnosticStatus
from rclpy.clock import Clock, ClockType
from rclpy.node import Node
from rclpy.qos import QoSProfile
from sensor_msgs.msg import JointState, PointCloud2
from visualization_msgs.msg import MarkerArray

from reldist_ros.core.exceptions import InvalidInput
from reldist_ros.core.params import CAMERA
from reldist_ros.nodes.cdr import JointStateCodec
from reldist_ros.nodes.clouds import cloud_message
from reldist_ros.nodes.common import WARN_PERIOD, declare_robot, declare_table, diagnostic_array, run_node
from reldist_ros.nodes.inputs import INPUT_DEPTH, JointStateMapper
from reldist_ros.nodes.sim_scene import SceneInput
from reldist_ros.perception.cloud import xyz_cloud
from reldist_ros.sim.camera import DepthCamera, Intrinsics
from reldist_ros.sim.world import World


class CameraNode(Node):
    """Renders the robot and its obstacles into a depth cloud at ``rate`` (see the module docstring)."""

    def __init__(self, **kwargs: Any) -> None:
        """Declare the parameters, build the world and the camera; raises ReldistError if misconfigured."""
        super().__init__("reldist_camera", **kwargs)
        self.spec = declare_robot(self)
        self.p = p = declare_table(self, CAMERA, {})
        self.world = World.from_spec(self.spec, gravity=False)
        k = Intrinsics(int(p["width"]), int(p["height"]), float(p["fov"]), float(p["near"]), float(p["far"]))
        self.camera = DepthCamera(self.world, p["camera_pose"], k)
        self.frame_id = str(p["camera_frame"])
        self._mapper = JointStateMapper(self.spec.joints, (*self.spec.joints, *self.spec.locked_joints))
        self._codec = JointStateCodec(self.spec.joints)
        self._q: np.ndarray | None = None
        self._q_stamp_ns = 0
        self.scene = SceneInput(
            self.world,
            float(p["obstacle_timeout"]),
            str(p["world_frame"]),
            lambda: self.get_clock().now().nanoseconds,
            self.get_logger(),
        )
        self.frames = 0
        self._render_s: deque[float] = deque(maxlen=1000)
        self._status_frames, self._status_wall = 0, time.monotonic()

        self._pub = self.create_publisher(PointCloud2, str(p["cloud_topic"]), QoSProfile(depth=2))
        self._status_pub = self.create_publisher(DiagnosticArray, "camera/status", QoSProfile(depth=10))
        self.create_subscription(
            JointState, "joint_states", self._on_joint_state, QoSProfile(depth=10), raw=True
        )
        self.create_subscription(
            MarkerArray, "obstacles", self.scene.on_markers, QoSProfile(depth=INPUT_DEPTH)
        )
        if p["render_obstacle_cloud"]:
            self.create_subscription(PointCloud2, "obstacle_cloud", self.scene.on_cloud, QoSProfile(depth=10))
        self.create_timer(1.0 / float(p["rate"]), self._on_frame)
        if float(p["status_rate"]) > 0:
            wall = Clock(clock_type=ClockType.STEADY_TIME)
            self.create_timer(1.0 / float(p["status_rate"]), self._publish_status, clock=wall)
        self.get_logger().info(
            f"camera: {k.width} x {k.height} at {p['rate']} Hz asked, fov {k.fov} deg, "
            f"{p['cloud_topic']} in {self.frame_id}"
        )

    def _on_joint_state(self, data: bytes) -> None:
        try:
            msg = self._codec.decode(data)
            self._q = self._mapper.positions(msg.name, msg.position)
        except InvalidInput as exc:
            self.get_logger().warning(str(exc), throttle_duration_sec=WARN_PERIOD)
            return
        self._q_stamp_ns = msg.stamp_ns

    def render(self) -> tuple[np.ndarray, int]:
        """One frame: points (height, width, 3) [m] optical frame, and its stamp [ns]."""
        if self._q is not None:
            self.world.reset(self._q)
            stamp = self._q_stamp_ns
        else:
            stamp = self.get_clock().now().nanoseconds
        self.scene.expire()
        return self.camera.points(), stamp

    def _on_frame(self) -> None:
        t0 = time.perf_counter()
        points, stamp = self.render()
        layout, data = xyz_cloud(points)
        when = Time(sec=stamp // 1_000_000_000, nanosec=stamp % 1_000_000_000)
        self._pub.publish(cloud_message(layout, data, when, self.frame_id, dense=False))
        self.frames += 1
        self._render_s.append(time.perf_counter() - t0)

    def status_values(self) -> dict[str, Any]:
        """Frames, the rate achieved since the last call and the frame time p50 / max."""
        wall = time.monotonic()
        rate = (self.frames - self._status_frames) / max(wall - self._status_wall, 1e-9)
        self._status_frames, self._status_wall = self.frames, wall
        ms = np.asarray(self._render_s, dtype=float) * 1e3
        self._render_s.clear()
        return {
            "frames": self.frames,
            "rate_hz": rate,
            "rate_asked_hz": float(self.p["rate"]),
            "frame_ms_p50": float(np.median(ms)) if ms.size else 0.0,
            "frame_ms_max": float(ms.max()) if ms.size else 0.0,
            "obstacles": len(self.scene),
        }

    def _publish_status(self) -> None:
        v = self.status_values()
        level = DiagnosticStatus.OK if v["rate_hz"] >= 0.9 * v["rate_asked_hz"] else DiagnosticStatus.WARN
        message = f"{v['rate_hz']:.1f} Hz of {v['rate_asked_hz']:g} asked, {v['frame_ms_p50']:.1f} ms a frame"
        self._status_pub.publish(diagnostic_array(self, "reldist_camera", self.spec.name, level, message, v))

    def close(self) -> int:
        """Disconnect the PyBullet world."""
        self.world.close()
        return 0


def main(args: list[str] | None = None) -> int:
    """Entry point of the ``camera`` executable."""
    return run_node(CameraNode, args, close=lambda n: n.close())


if __name__ == "__main__":
    sys.exit(main())
