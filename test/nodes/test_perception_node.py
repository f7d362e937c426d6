"""The perception and camera nodes in-process: cloud in, obstacle_cloud out with the cloud's stamp.

rclpy's own test style: a fresh Context, the nodes and a peer on one SingleThreadedExecutor
driven by spin_once, each test in its own namespace. The peer publishes joint_states and a
cloud rendered by the sim camera (a ball beside the arm) and receives obstacle_cloud: the
spheres of the ball, stamped as the cloud was, in the world frame; the ball taken away, the
next message is empty. Bad clouds (no z, big-endian, a frame with no pose, no joint states)
are dropped with a warning naming what and counted on perception/status. The camera node
renders the ball the peer publishes as a marker, and its cloud through the perception node
comes out as spheres on the ball. tf2_ros is not installed here: its test is skipped.
"""

from __future__ import annotations

import itertools
import os
import time
from collections.abc import Callable, Iterator

import numpy as np
import pytest
import rclpy
from builtin_interfaces.msg import Time
from diagnostic_msgs.msg import DiagnosticArray
from rclpy.executors import SingleThreadedExecutor
from rclpy.node import Node
from rclpy.parameter import Parameter
from rclpy.qos import QoSProfile
from sensor_msgs.msg import JointState, PointCloud2, PointField
from visualization_msgs.msg import Marker, MarkerArray

from reldist_ros.core.config import load_robot
from reldist_ros.nodes.clouds import cloud_message
from reldist_ros.nodes.inputs import cloud_to_spheres
from reldist_ros.nodes.perception_node import PerceptionNode, tf2_available
from reldist_ros.perception.cloud import xyz_cloud
from reldist_ros.sim.camera import DepthCamera, Intrinsics
from reldist_ros.sim.world import World

POSE = [1.6, 0.9, 1.0, -0.382, -0.729, 0.5031, 0.2636]
BALL = ((0.45, 0.3, 0.55), 0.06)
FRAME = "camera_depth_optical_frame"
_ns = itertools.count()


class Peer:
    """Publishes joint_states, clouds and markers; keeps obstacle_cloud and status messages."""

    def __init__(self, node: Node, executor: SingleThreadedExecutor) -> None:
        self.node, self.executor = node, executor
        qos = QoSProfile(depth=50)
        self.out: list[PointCloud2] = []
        self.status: list[DiagnosticArray] = []
        node.create_subscription(PointCloud2, "obstacle_cloud", self.out.append, qos)
        node.create_subscription(DiagnosticArray, "perception/status", self.status.append, qos)
        self.states = node.create_publisher(JointState, "joint_states", qos)
        self.clouds = node.create_publisher(PointCloud2, "camera/depth/points", qos)
        self.markers = node.create_publisher(MarkerArray, "obstacles", qos)

    def spin_until(self, done: Callable[[], bool], timeout: float = 20.0) -> bool:
        end = time.monotonic() + timeout
        while time.monotonic() < end and not done():
            self.executor.spin_once(timeout_sec=0.01)
        return done()

    def joint_state(self, q: np.ndarray, stamp_ns: int) -> None:
        msg = JointState(name=list(load_robot("lwr").joints), position=[float(x) for x in q])
        msg.header.stamp = stamp(stamp_ns)
        self.states.publish(msg)


def stamp(ns: int) -> Time:
    return Time(sec=ns // 1_000_000_000, nanosec=ns % 1_000_000_000)


@pytest.fixture
def rig(ros_context: rclpy.Context) -> Iterator[Callable[..., tuple[Node, Peer]]]:
    made: list[tuple[Node, Node, SingleThreadedExecutor]] = []

    def make(node_class: type[Node] = PerceptionNode, **params: object) -> tuple[Node, Peer]:
        ns = f"/perception_test_{os.getpid()}_{next(_ns)}"
        overrides = [Parameter(k, value=v) for k, v in params.items()]
        node = node_class(context=ros_context, namespace=ns, parameter_overrides=overrides)
        peer_node = rclpy.create_node("peer", namespace=ns, context=ros_context)
        executor = SingleThreadedExecutor(context=ros_context)
        executor.add_node(node)
        executor.add_node(peer_node)
        made.append((node, peer_node, executor))
        peer = Peer(peer_node, executor)
        assert peer.spin_until(
            lambda: peer.clouds.get_subscription_count() > 0 or node_class is not PerceptionNode
        )
        return node, peer

    try:
        yield make
    finally:
        for node, peer_node, executor in made:
            executor.shutdown()
            if hasattr(node, "close"):
                node.close()
            node.destroy_node()
            peer_node.destroy_node()


@pytest.fixture(scope="module")
def frames() -> Iterator[tuple[np.ndarray, np.ndarray]]:
    """Two rendered frames (240, 320, 3) at home: with the ball, then without."""
    spec = load_robot("lwr")
    with World.from_spec(spec, gravity=False) as world:
        camera = DepthCamera(world, POSE, Intrinsics(320, 240))
        world.upsert_obstacle("ball", *BALL)
        with_ball = camera.points()
        world.remove_obstacle("ball")
        yield with_ball, camera.points()


def publish_frame(peer: Peer, points: np.ndarray, stamp_ns: int, frame: str = FRAME) -> None:
    layout, data = xyz_cloud(points)
    peer.clouds.publish(cloud_message(layout, data, stamp(stamp_ns), frame, dense=False))


def spheres_of(msg: PointCloud2) -> tuple[np.ndarray, np.ndarray]:
    _, centres, radii = cloud_to_spheres(msg, "world")
    return centres, radii


def test_a_cloud_gives_the_spheres_of_the_ball_with_its_stamp_and_freed_space_clears(rig, frames) -> None:
    node, peer = rig(camera_pose=POSE)
    home = np.asarray(load_robot("lwr").home)
    t0 = 5_000_000_000
    for i in range(5):
        peer.joint_state(home, t0 + i * 10_000_000)
    assert peer.spin_until(lambda: len(node.history) == 5)
    publish_frame(peer, frames[0], t0 + 20_000_000)
    assert peer.spin_until(lambda: len(peer.out) == 1)
    msg = peer.out[0]
    assert (msg.header.stamp.sec, msg.header.stamp.nanosec) == (5, 20_000_000)
    assert msg.header.frame_id == "world"
    centres, _radii = spheres_of(msg)
    assert centres.shape[0] >= 3
    assert np.all(np.linalg.norm(centres - np.array(BALL[0]), axis=1) < BALL[1] + 0.05)
    publish_frame(peer, frames[1], t0 + 30_000_000)  # the ball is gone: so are its spheres
    assert peer.spin_until(lambda: len(peer.out) == 2)
    assert peer.out[1].width == 0
    values = node.status_values()
    assert values["frames_out"] == 2 and values["spheres_out"] == 0 and values["self_filtered"] > 500


def test_bad_clouds_are_dropped_with_a_warning_naming_what(rig, frames, capfd) -> None:
    node, peer = rig(camera_pose=POSE)
    sent = 0

    def send(msg: PointCloud2) -> None:  # one at a time: the subscription is best effort (a camera's)
        nonlocal sent
        peer.clouds.publish(msg)
        sent += 1
        assert peer.spin_until(lambda: node.frames_in == sent)

    layout, data = xyz_cloud(frames[0])
    send(cloud_message(layout, data, stamp(1_000_000_000), FRAME))  # before any joint state
    peer.joint_state(np.asarray(load_robot("lwr").home), 1_000_000_000)
    assert peer.spin_until(lambda: len(node.history) == 1)
    send(cloud_message(layout, data, stamp(1_000_000_000), "some_other_camera"))
    no_z = cloud_message(layout, data, stamp(1_000_000_000), FRAME)
    no_z.fields = [f for f in no_z.fields if f.name != "z"]
    big = cloud_message(layout, data, stamp(1_000_000_000), FRAME)
    big.is_bigendian = True
    double = cloud_message(layout, data, stamp(1_000_000_000), FRAME)
    double.fields[2] = PointField(name="z", offset=8, datatype=PointField.FLOAT64, count=1)
    for m in (no_z, big, double):
        send(m)
    send(cloud_message(layout, data, stamp(9_000_000_000), FRAME))  # 8 s after the only joint state
    assert node.frames_out == 0 and not peer.out
    assert dict(node.dropped) == {"joint_states": 2, "frame": 1, "cloud": 3}
    err = capfd.readouterr().err
    for text in ("no joint_states received yet", "'some_other_camera' has no pose", "['z']"):
        assert text in err  # one warning per reason and second: the others of a reason are counted
    assert "big-endian" not in err and "outside" not in err


def test_a_wrist_camera_takes_its_pose_from_the_arm_at_the_stamp(rig) -> None:
    node, peer = rig(camera_link="lwr_link_7", camera_pose=[], surface_thickness=0.0)
    home = np.asarray(load_robot("lwr").home)
    peer.joint_state(home, 1_000_000_000)
    assert peer.spin_until(lambda: len(node.history) == 1)
    # one point 0.3 m along the flange's z axis (the pen's direction: down, 15 cm past its tip)
    publish_frame(peer, np.array([[0.0, 0.0, 0.3]], dtype=np.float32), 1_000_000_000)
    assert peer.spin_until(lambda: len(peer.out) == 1)
    centres, _ = spheres_of(peer.out[0])
    flange = node.model.frame_placement(home, "lwr_link_7")
    assert np.allclose(centres[0], flange[:3, 3] + 0.3 * flange[:3, 2], atol=1e-5)


@pytest.mark.skipif(not tf2_available(), reason="tf2_ros is not installed (PyPI-only machine); Jazzy has it")
def test_a_foreign_frame_is_looked_up_in_tf2(rig) -> None:  # pragma: no cover - needs tf2_ros
    from geometry_msgs.msg import TransformStamped
    from tf2_ros import StaticTransformBroadcaster

    node, peer = rig(camera_pose=[])
    broadcaster = StaticTransformBroadcaster(peer.node)
    t = TransformStamped()
    t.header.frame_id, t.child_frame_id = "world", "tf_camera"
    t.transform.translation.x, t.transform.rotation.w = 2.0, 1.0
    broadcaster.sendTransform(t)
    peer.joint_state(np.asarray(load_robot("lwr").home), 1_000_000_000)
    assert peer.spin_until(lambda: len(node.history) == 1)
    end = time.monotonic() + 10
    while not peer.out and time.monotonic() < end:
        publish_frame(peer, np.array([[0.0, 0.5, 0.5]], dtype=np.float32), 1_000_000_000, frame="tf_camera")
        peer.spin_until(lambda: bool(peer.out), timeout=0.5)
    assert np.allclose(spheres_of(peer.out[0])[0][0], [2.0, 0.5, 0.5], atol=1e-5)


def test_the_camera_node_renders_the_ball_it_is_told_of_and_perception_finds_it(rig) -> None:
    from reldist_ros.nodes.camera_node import CameraNode

    camera, peer = rig(CameraNode, width=320, height=240, rate=20.0, camera_pose=POSE)
    perception = PerceptionNode(
        context=camera.context,
        namespace=camera.get_namespace(),
        parameter_overrides=[Parameter("camera_pose", value=POSE)],
    )
    peer.executor.add_node(perception)
    try:
        clouds: list[PointCloud2] = []
        peer.node.create_subscription(PointCloud2, "camera/depth/points", clouds.append, QoSProfile(depth=10))
        home = np.asarray(load_robot("lwr").home)
        ball = Marker(ns="ball", id=0, type=Marker.SPHERE, action=Marker.ADD)
        ball.header.frame_id = "world"
        ball.pose.position.x, ball.pose.position.y, ball.pose.position.z = BALL[0]
        ball.pose.orientation.w = 1.0
        ball.scale.x = ball.scale.y = ball.scale.z = 2 * BALL[1]
        assert peer.spin_until(lambda: peer.markers.get_subscription_count() > 0)
        peer.markers.publish(MarkerArray(markers=[ball]))
        t = 2_000_000_000

        def ball_seen() -> bool:
            nonlocal t
            t += 10_000_000
            peer.joint_state(home, t)
            return any(m.width > 0 for m in peer.out)

        assert peer.spin_until(ball_seen, timeout=30.0)
        cloud = clouds[-1]
        assert (cloud.height, cloud.width, cloud.point_step, cloud.header.frame_id) == (240, 320, 12, FRAME)
        msg = next(m for m in peer.out if m.width > 0)
        centres, _ = spheres_of(msg)
        assert np.all(np.linalg.norm(centres - np.array(BALL[0]), axis=1) < BALL[1] + 0.05)
        assert camera.status_values()["frames"] >= 1
    finally:
        peer.executor.remove_node(perception)
        perception.destroy_node()


@pytest.mark.parametrize("frame_id", ["", "c", "camera_depth_optical_frame", "ünï"])
@pytest.mark.parametrize(
    "names", [["x", "y", "z"], ["x", "y", "z", "rgb"], ["intensity", "x", "y", "z", "ring_id"]]
)
def test_the_cloud_cdr_reader_agrees_with_rclpy(frame_id: str, names: list[str]) -> None:
    from rclpy.serialization import serialize_message

    from reldist_ros.core.exceptions import InvalidInput
    from reldist_ros.nodes.clouds import decode_cloud

    rng = np.random.default_rng(len(frame_id) + len(names))
    for n_bytes in (0, 1, 7, 96):
        msg = PointCloud2(height=int(rng.integers(1, 5)), width=int(rng.integers(0, 9)))
        msg.header.stamp = stamp(int(rng.integers(0, 2**40)))
        msg.header.frame_id = frame_id
        msg.fields = [
            PointField(name=n, offset=4 * i, datatype=int(rng.integers(1, 9)), count=int(rng.integers(1, 3)))
            for i, n in enumerate(names)
        ]
        msg.is_bigendian = bool(rng.integers(2))
        msg.point_step, msg.row_step = int(rng.integers(0, 99)), int(rng.integers(0, 999))
        msg.data = bytes(rng.integers(0, 256, n_bytes, dtype=np.uint8))
        msg.is_dense = bool(rng.integers(2))
        data = serialize_message(msg)
        view = decode_cloud(data)
        assert view.stamp_ns == msg.header.stamp.sec * 1_000_000_000 + msg.header.stamp.nanosec
        assert view.frame_id == frame_id and bytes(view.data) == bytes(msg.data)
        lay = view.layout
        assert (lay.height, lay.width, lay.point_step, lay.row_step, lay.is_bigendian) == (
            msg.height, msg.width, msg.point_step, msg.row_step, msg.is_bigendian
        )  # fmt: skip
        assert [(f.name, f.offset, f.datatype, f.count) for f in lay.fields] == [
            (f.name, f.offset, f.datatype, f.count) for f in msg.fields
        ]
        with pytest.raises(InvalidInput, match="cloud"):
            decode_cloud(data[: len(data) - 2 - n_bytes])
