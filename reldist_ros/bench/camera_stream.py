"""A recorded depth-camera stream: the LWR doing lwr_s2's task with a ball in view, as a bag.

:func:`record_camera_stream` runs lwr_s2_moving's targets through the shipped stack (a core
:class:`~reldist_ros.core.session.Session` in the ideal loop, every 2 ms) with a 12 cm ball
swaying beside the forearm (given to the session as an obstacle, as the perception node
would give it), sets the sim camera's world to each configuration and renders a frame every
1 / ``rate`` s. The bag holds ``camera/depth/points`` (PointCloud2 XYZ FLOAT32, organized,
NaN where no depth, in camera_depth_optical_frame at :data:`CAMERA_POSE`, stamped with the
configuration it shows) and ``joint_states`` (every 2 ms), in zstd-compressed MCAP chunks
(a 640 x 480 frame is 3.7 MB raw, ~0.1 MB compressed: mostly NaN). The replay node plays it
(``topics: [camera/depth/points, joint_states]``); ``perception_bench`` measures the
perception node on it. ``perception_bench --record bags/lwr_s2_camera`` makes the shipped bag.
"""

from __future__ import annotations

import math
from dataclasses import dataclass
from pathlib import Path

import numpy as np
from rclpy.serialization import serialize_message
from sensor_msgs.msg import JointState

from reldist_ros.bag.writer import BagWriter
from reldist_ros.bench.loop import IdealLoop
from reldist_ros.core.config import load_robot, quaternion_matrix
from reldist_ros.core.obstacles import ObstacleUpdate
from reldist_ros.core.session import Session
from reldist_ros.nodes.clouds import cloud_message
from reldist_ros.perception.cloud import xyz_cloud
from reldist_ros.scenarios import load_scenario
from reldist_ros.sim.camera import DepthCamera, Intrinsics
from reldist_ros.sim.world import World

CAMERA_POSE = (1.6, 0.9, 1.0, -0.382, -0.729, 0.5031, 0.2636)  # the camera node's default
CLOUD_TOPIC = "camera/depth/points"
FRAME = "camera_depth_optical_frame"
DT_NS = 2_000_000  # [ns] the loop's period
BALL_KEY = ("ball", 0)
BALL_RADIUS = 0.06  # [m] 12 cm


def ball_centre(t: float) -> tuple[float, float, float]:
    """[m] the ball at time ``t`` [s]: beside the forearm, swaying 10 cm along x once every 4 s."""
    return (0.45 + 0.1 * math.sin(2 * math.pi * t / 4.0), 0.35, 0.55)


@dataclass(frozen=True)
class StreamSummary:
    """What a recording holds."""

    frames: int
    joint_states: int
    seconds: float
    bytes: int  # the bag folder's size


def record_camera_stream(
    path: str | Path,
    seconds: float = 3.0,
    rate: float = 30.0,
    width: int = 640,
    height: int = 480,
    start: float = 1.0,
) -> StreamSummary:
    """Write the bag at ``path`` (must not exist): ``seconds`` of frames at ``rate`` from t = ``start``.

    The session runs from t = 0 (its first second settles on the seam's start) and frames
    are recorded from ``start`` on; all stamps are the scenario's sim time.
    """
    spec = load_robot("lwr")
    scenario = load_scenario("lwr_s2_moving", 0, spec)
    session = Session(spec, {"recovery": "off"}, inputs_at_stamps=False)
    loop = IdealLoop(session, session.model, session.model.home.copy(), DT_NS * 1e-9)

    def inputs(_: int, t: float, t_ns: int) -> None:
        scene = scenario.scene(t)
        for name, (p, quat) in scene.targets.items():
            session.set_target(name, np.array(p), quaternion_matrix(quat), t_ns, t_ns)
        ball = ObstacleUpdate("upsert", BALL_KEY, ball_centre(t), BALL_RADIUS, 0.0)
        session.apply_obstacles([ball], t_ns, t_ns)

    per_frame = 1.0 / rate / (DT_NS * 1e-9)  # loop periods between two frames (16.7 at 30 Hz)
    steps = round((start + seconds) / (DT_NS * 1e-9))
    first = round(start / (DT_NS * 1e-9))
    frames = states = 0
    with (
        World.from_spec(spec, gravity=False) as world,
        BagWriter(path, compress=True) as bag,
    ):
        camera = DepthCamera(world, CAMERA_POSE, Intrinsics(width, height))
        bag.add_topic(CLOUD_TOPIC, "sensor_msgs/msg/PointCloud2")
        bag.add_topic("joint_states", "sensor_msgs/msg/JointState")
        for step in loop.run(range(steps), inputs):
            if step.k < first:
                continue
            stamp = _stamp(step.t_ns)
            state = JointState(name=list(spec.joints), position=[float(x) for x in step.q])
            state.header.stamp = stamp
            bag.write("joint_states", serialize_message(state), step.t_ns)
            states += 1
            if step.k - first == round(frames * per_frame):  # the period nearest frame i / rate
                world.reset(step.q)
                world.upsert_obstacle(BALL_KEY, ball_centre(step.t), BALL_RADIUS)
                layout, data = xyz_cloud(camera.points())
                cloud = cloud_message(layout, data, stamp, FRAME, dense=False)
                bag.write(CLOUD_TOPIC, serialize_message(cloud), step.t_ns)
                frames += 1
    size = sum(f.stat().st_size for f in Path(path).iterdir())
    return StreamSummary(frames, states, seconds, size)


def _stamp(t_ns: int) -> object:
    from builtin_interfaces.msg import Time

    return Time(sec=t_ns // 1_000_000_000, nanosec=t_ns % 1_000_000_000)
