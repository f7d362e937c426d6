"""The ``perception`` node: a depth camera's PointCloud2 into the obstacle spheres of ``obstacle_cloud``.

    ros2 run reldist_ros perception --ros-args \
        -p camera_pose:="[1.6, 0.9, 1.0, -0.382, -0.729, 0.5031, 0.2636]"

Thin glue on :mod:`reldist_ros.perception`: each cloud on ``cloud_topic`` (default
``camera/depth/points``; reliable, keep last 2, ``cloud_reliable:=false`` for a best-effort
camera) is taken as CDR bytes and read in place (:func:`~reldist_ros.nodes.clouds.decode_cloud`,
:func:`~reldist_ros.perception.cloud.xyz_points`), put in the world by the camera's pose at
the cloud's stamp, cropped, cleared of the robot at the joint states of that stamp
(interpolated from ``joint_states``), voxelized, thickened (``surface_thickness``) and
published as spheres on ``obstacle_cloud`` (FLOAT32 x, y, z, radius; world frame; **the cloud's stamp**,
so the controller's velocity estimate and reaction chain stay right), the whole set in each
message so that freed space clears at once.

Camera pose, in order: ``camera_link`` (a frame of the robot: a wrist camera, from the
robot's kinematics at the stamp), ``camera_pose`` (x y z qx qy qz qw, the numbers
static_transform_publisher takes, parent = world_frame), then tf2_ros (/tf, /tf_static) where
it is installed; where it is not, the node says so once and uses the first two. A cloud in
the world frame needs no pose.

Bad input (no FLOAT32 x y z, big-endian, a frame with no pose, no joint states for its
stamp) is dropped with a warning naming what, throttled per reason, and counted.
``perception/status`` (DiagnosticArray at ``status_rate``) gives the last cloud's counts
(points in, cropped, self-filtered, kept, spheres out, voxel size), processing time p50 /
p95 / max, the node's CPU share of one core and the drops by reason since the last status.
"""

from __future__ import annotations

import resource
import sys
import time
from collections import Counter, deque
from typing import Any

import numpy as np
from builtin_interfaces.msg import Time
from diagnostic_msgs.msg import DiagnosticArray, DiagnosticStatus
from rclpy.node import Node
from rclpy.qos import QoSProfile, ReliabilityPolicy
from rclpy.time import Time as RosTime
from sensor_msgs.msg import JointState, PointCloud2

from reldist_ros.core.exceptions import InvalidInput, InvalidParameter
from reldist_ros.core.params import PERCEPTION
from reldist_ros.core.robot import RobotModel
from reldist_ros.nodes.cdr import JointStateCodec
from reldist_ros.nodes.clouds import cloud_message, decode_cloud
from reldist_ros.nodes.common import WARN_PERIOD, declare_robot, declare_table, diagnostic_array, run_node
from reldist_ros.nodes.inputs import JointStateMapper, quaternion_to_matrix
from reldist_ros.perception.cloud import CloudLayout, sphere_cloud, xyz_points
from reldist_ros.perception.history import JointHistory
from reldist_ros.perception.pipeline import Frame, Pipeline, PipelineConfig
from reldist_ros.perception.pose import CameraPose

TIMES_KEPT = 1000  # processing times kept for the status percentiles


def tf2_available() -> bool:
    """Whether tf2_ros imports (a normal Jazzy install; not on this PyPI-only machine)."""
    try:
        import tf2_ros  # type: ignore[import-not-found]  # noqa: F401
    except ImportError:
        return False
    return True


class PerceptionNode(Node):
    """Depth camera clouds in, obstacle spheres out (see the module docstring)."""

    def __init__(self, **kwargs: Any) -> None:
        """Declare the parameters, build the pipeline, subscribe; raises ReldistError if misconfigured."""
        super().__init__("reldist_perception", **kwargs)
        self.spec = declare_robot(self)
        self.p = p = declare_table(self, PERCEPTION, {})
        self.model = RobotModel(self.spec)
        self.model.compute(self.model.home)  # compiled kernels loaded now, not at the first cloud
        lo, hi = p["crop_min"], p["crop_max"]
        if len(lo) != 3 or len(hi) != 3:
            raise InvalidParameter(f"crop_min {lo} and crop_max {hi} must be 3 numbers each")
        config = PipelineConfig(
            crop_lower=(lo[0], lo[1], lo[2]),
            crop_upper=(hi[0], hi[1], hi[2]),
            padding=float(p["self_filter_padding"]),
            voxel_size=float(p["voxel_size"]),
            max_spheres=int(p["max_spheres"]),
            min_radius=min(0.01, float(p["voxel_size"])),
            thickness=float(p["surface_thickness"]),
        )
        self.pipeline = Pipeline(self.model, config)
        self.world_frame = str(p["world_frame"])
        self.pose = CameraPose(
            self.model,
            self.world_frame,
            str(p["camera_frame"]),
            str(p["camera_link"]),
            p["camera_link_offset"],
            p["camera_pose"],
        )
        self.history = JointHistory(
            self.model.nv, max_extrapolation_ns=int(float(p["max_joint_state_age"]) * 1e9)
        )
        self._mapper = JointStateMapper(self.model.joint_names, self.model.urdf_joint_names)
        self._codec = JointStateCodec(self.model.joint_names)
        self._tf_buffer = self._start_tf() if p["use_tf"] else None

        self.last: Frame | None = None
        self.frames_in = 0
        self.frames_out = 0
        self.dropped: Counter[str] = Counter()
        self._times: deque[float] = deque(maxlen=TIMES_KEPT)  # [s] processing time of each cloud
        self._warned: dict[str, float] = {}
        self._cpu0 = self._cpu_s()
        self._wall0 = time.monotonic()

        self._cloud_pub = self.create_publisher(PointCloud2, "obstacle_cloud", QoSProfile(depth=10))
        self._status_pub = self.create_publisher(DiagnosticArray, "perception/status", QoSProfile(depth=10))
        self.create_subscription(
            JointState, "joint_states", self._on_joint_state, QoSProfile(depth=100), raw=True
        )
        reliability = ReliabilityPolicy.RELIABLE if p["cloud_reliable"] else ReliabilityPolicy.BEST_EFFORT
        cloud_qos = QoSProfile(depth=2, reliability=reliability)
        self.create_subscription(PointCloud2, str(p["cloud_topic"]), self._on_cloud, cloud_qos, raw=True)
        if float(p["status_rate"]) > 0:
            self.create_timer(1.0 / float(p["status_rate"]), self._publish_status)
        self.get_logger().info(
            f"perception for {self.spec.name}: {p['cloud_topic']} -> obstacle_cloud; camera pose from "
            f"{self.pose.source}{' then tf2' if self._tf_buffer is not None else ''}; "
            f"voxel {config.voxel_size} m, "
            f"at most {config.max_spheres} spheres"
        )

    # --- inputs --------------------------------------------------------------------------------
    def _start_tf(self) -> Any:
        if not tf2_available():
            self.get_logger().info(
                "tf2_ros is not installed: the camera pose comes from camera_link or camera_pose only"
            )
            return None
        import tf2_ros

        buffer = tf2_ros.Buffer()
        self._tf_listener = tf2_ros.TransformListener(buffer, self)
        return buffer

    def _on_joint_state(self, data: bytes) -> None:
        try:
            msg = self._codec.decode(data)
            q = self._mapper.positions(msg.name, msg.position)
        except InvalidInput as exc:
            self._warn("joint_states", str(exc))
            return
        self.history.add(msg.stamp_ns, q)

    def _on_cloud(self, data: bytes) -> None:
        t0 = time.perf_counter()
        self.frames_in += 1
        try:
            cloud = decode_cloud(data)  # CDR bytes: rclpy would copy the 3.7 MB of a frame first
            frame = self.process(cloud.layout, cloud.data, cloud.stamp_ns, cloud.frame_id)
        except InvalidInput as exc:
            reason = str(exc).split(":")[0]
            self.dropped[reason] += 1
            self._warn(reason, f"{self.p['cloud_topic']}: {exc}")
            return
        self.last = frame
        layout, out = sphere_cloud(frame.centres, frame.radii)
        stamp = Time(sec=cloud.stamp_ns // 1_000_000_000, nanosec=cloud.stamp_ns % 1_000_000_000)
        self._cloud_pub.publish(cloud_message(layout, out, stamp, self.world_frame))
        self.frames_out += 1
        self._times.append(time.perf_counter() - t0)

    def process(self, layout: CloudLayout, data: memoryview | bytes, stamp: int, frame_id: str) -> Frame:
        """The spheres of one cloud; InvalidInput naming why it cannot be used."""
        points = xyz_points(layout, data)
        try:
            q = self.history.at(stamp)
        except InvalidInput as exc:
            raise InvalidInput(f"joint_states: {exc}; dropped") from None
        pose = self.pose.world_from_cloud(frame_id, q)
        if pose is None:
            pose = self._tf_pose(frame_id, stamp)
        return self.pipeline.process(points, pose, q)

    def _tf_pose(self, frame_id: str, stamp_ns: int) -> np.ndarray:
        if self._tf_buffer is None:
            raise InvalidInput(
                f"frame: {frame_id!r} has no pose (not {self.world_frame!r}; camera_frame is "
                f"{self.pose.camera_frame!r} with {self.pose.source}; no tf2); dropped"
            )
        try:
            when = RosTime(nanoseconds=stamp_ns)
            t = self._tf_buffer.lookup_transform(self.world_frame, frame_id, when).transform
        except Exception as exc:  # tf2's LookupException, ExtrapolationException, ...
            raise InvalidInput(
                f"frame: no transform {self.world_frame} <- {frame_id} ({exc}); dropped"
            ) from None
        out = np.eye(4)
        r = t.rotation
        out[:3, :3] = quaternion_to_matrix(r.x, r.y, r.z, r.w)
        out[:3, 3] = (t.translation.x, t.translation.y, t.translation.z)
        return out

    # --- status --------------------------------------------------------------------------------
    def _warn(self, reason: str, text: str) -> None:
        """A warning, at most one per WARN_PERIOD for each reason."""
        now = time.monotonic()
        if now - self._warned.get(reason, -1e9) >= WARN_PERIOD:
            self._warned[reason] = now
            self.get_logger().warning(text)

    @staticmethod
    def _cpu_s() -> float:
        r = resource.getrusage(resource.RUSAGE_SELF)
        return r.ru_utime + r.ru_stime

    def status_values(self) -> dict[str, Any]:
        """The status figures (and the CPU share since the last call)."""
        cpu, wall = self._cpu_s(), time.monotonic()
        share = (cpu - self._cpu0) / max(wall - self._wall0, 1e-9)
        self._cpu0, self._wall0 = cpu, wall
        f = self.last
        times = np.asarray(self._times, dtype=float) * 1e3
        values: dict[str, Any] = {
            "frames_in": self.frames_in,
            "frames_out": self.frames_out,
            "points_in": f.points_in if f else 0,
            "cropped": f.cropped if f else 0,
            "self_filtered": f.self_filtered if f else 0,
            "kept": f.kept if f else 0,
            "spheres_out": f.spheres if f else 0,
            "voxel_size": f.voxel_size if f else float(self.p["voxel_size"]),
            "process_ms_p50": float(np.percentile(times, 50)) if times.size else 0.0,
            "process_ms_p95": float(np.percentile(times, 95)) if times.size else 0.0,
            "process_ms_max": float(times.max()) if times.size else 0.0,
            "cpu_share": share,
        }
        values.update({f"dropped_{k}": v for k, v in sorted(self.dropped.items())})
        self._times.clear()
        return values

    def _publish_status(self) -> None:
        values = self.status_values()
        level = DiagnosticStatus.WARN if self.dropped else DiagnosticStatus.OK
        message = f"{values['spheres_out']} spheres from {values['points_in']} points"
        self.dropped.clear()
        self._status_pub.publish(
            diagnostic_array(self, "reldist_perception", self.spec.name, level, message, values)
        )


def main(args: list[str] | None = None) -> int:
    """Entry point of the ``perception`` executable."""
    return run_node(PerceptionNode, args)


if __name__ == "__main__":
    sys.exit(main())
