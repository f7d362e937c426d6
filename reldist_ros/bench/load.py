"""The load of ``loop_bench``: a slowly moving target and, optionally, streamed obstacle spheres.

:class:`LoadNode` puts publishers and timers on a node of the sim's process: the robot file's
first target swaying 5 cm sideways, and ``obstacles`` spheres of a cloud off the arm, bobbing
2 cm, refreshed at ``obstacle_rate`` as one PointCloud2 or as a MarkerArray.
"""

from __future__ import annotations

import math
import time
from typing import Any

import numpy as np

from reldist_ros.bench.loop_options import LoopOptions


class LoadNode:
    """Publishes the moving target and the obstacle load (a node of this process)."""

    def __init__(self, node: Any, args: LoopOptions) -> None:
        """Create the publishers and timers on ``node``."""
        from geometry_msgs.msg import PoseStamped
        from sensor_msgs.msg import PointCloud2, PointField
        from visualization_msgs.msg import Marker, MarkerArray

        from reldist_ros.core.config import load_robot

        self.node, self.args = node, args
        self.target = load_robot(args.robot).targets[0]
        self.t_start = time.perf_counter()
        self.pose = PoseStamped()
        self.pose.header.frame_id = "world"
        o = self.pose.pose.orientation
        o.x, o.y, o.z, o.w = self.target.orientation
        self.target_pub = node.create_publisher(PoseStamped, self.target.topic, 10)
        rng = np.random.default_rng(0)
        n = args.obstacles
        self.cloud = rng.uniform(-1.0, 1.0, (n, 3)) * [1.5, 1.5, 0.5] + [0.0, 0.0, 1.2]
        self.cloud[:, 0] += np.sign(self.cloud[:, 0]) * 0.8  # off the arm: this is a load test
        self.points = np.zeros(n, dtype=[("x", "<f4"), ("y", "<f4"), ("z", "<f4"), ("r", "<f4")])
        self.points["x"], self.points["y"], self.points["r"] = self.cloud[:, 0], self.cloud[:, 1], 0.05
        self.cloud_msg = PointCloud2(height=1, width=n, point_step=16, row_step=16 * n, is_dense=True)
        self.cloud_msg.header.frame_id = "world"
        self.cloud_msg.fields = [
            PointField(name=f, offset=4 * i, datatype=PointField.FLOAT32, count=1)
            for i, f in enumerate(("x", "y", "z", "radius"))
        ]
        self.markers = MarkerArray()
        if not args.cloud:  # the markers are built only when they are what gets sent
            for i, c in enumerate(self.cloud):
                m = Marker(ns="load", id=i, type=Marker.SPHERE, action=Marker.ADD)
                m.header.frame_id = "world"
                m.pose.position.x, m.pose.position.y = float(c[0]), float(c[1])
                m.pose.orientation.w = 1.0
                m.scale.x = m.scale.y = m.scale.z = 0.1
                self.markers.markers.append(m)
        self.cloud_pub = node.create_publisher(PointCloud2, "obstacle_cloud", 10)
        self.marker_pub = node.create_publisher(MarkerArray, "obstacles", 10)
        node.create_timer(0.02, self.publish_target)
        if n:
            node.create_timer(1.0 / args.obstacle_rate, self.publish_obstacles)

    def publish_target(self) -> None:
        """The target's start pose, swaying 5 cm sideways."""
        t = time.perf_counter() - self.t_start
        p = np.array(self.target.position) + [0.0, 0.05 * math.sin(0.5 * t), 0.0]
        pos = self.pose.pose.position
        pos.x, pos.y, pos.z = (float(v) for v in p)
        self.target_pub.publish(self.pose)

    def publish_obstacles(self) -> None:
        """All spheres, each bobbing 2 cm."""
        t = time.perf_counter() - self.t_start
        z = self.cloud[:, 2] + 0.02 * np.sin(t + np.arange(len(self.cloud)))
        if self.args.cloud:
            self.points["z"] = z
            self.cloud_msg.data = self.points.tobytes()
            self.cloud_pub.publish(self.cloud_msg)
            return
        for m, zi in zip(self.markers.markers, z.tolist(), strict=True):
            m.pose.position.z = zi
        self.marker_pub.publish(self.markers)
