"""GidSubscription: each message comes with its publisher's GID, on both executors the nodes use.

rclpy's Jazzy MessageInfo has no publisher_gid (checked on the installed rclpy: its callbacks
get the timestamps and sequence numbers only), so the subscription takes its messages through
rcl's C API. The GID must be the one the graph lists for that publisher (endpoint_gid), and
the bytes the CDR a ``raw=True`` subscription would give, however big the message.
"""

from __future__ import annotations

import time

import pytest
import rclpy
from rclpy.qos import QoSProfile
from rclpy.serialization import deserialize_message
from sensor_msgs.msg import JointState

from reldist_ros.nodes.executor import make_executor
from reldist_ros.nodes.gid_subscription import GidSubscription


@pytest.mark.parametrize("kind", ["rclpy", "events"])
def test_each_message_carries_the_gid_of_its_publisher(ros_context: rclpy.Context, kind: str) -> None:
    sub_node = rclpy.create_node("gid_sub", namespace="/gid_test", context=ros_context)
    pub_node = rclpy.create_node("gid_pub", namespace="/gid_test", context=ros_context)
    got: list[tuple[bytes, bytes]] = []
    sub = GidSubscription(sub_node, JointState, "cmd", lambda d, g: got.append((d, g)), QoSProfile(depth=10))
    first = pub_node.create_publisher(JointState, "cmd", 10)
    second = pub_node.create_publisher(JointState, "cmd", 10)
    executor = make_executor(context=ros_context, kind=kind)
    executor.add_node(sub_node)
    executor.add_node(pub_node)

    def spin_until(done, timeout: float = 10.0) -> bool:
        end = time.monotonic() + timeout
        while time.monotonic() < end and not done():
            executor.spin_once(timeout_sec=0.02)
        return done()

    try:
        assert spin_until(lambda: sub.get_publisher_count() == 2)
        gids = {}
        assert spin_until(lambda: len(sub_node.get_publishers_info_by_topic("/gid_test/cmd")) == 2)
        for info in sub_node.get_publishers_info_by_topic("/gid_test/cmd"):
            gids.setdefault(info.node_name, []).append(bytes(info.endpoint_gid))
        big = JointState(name=[f"joint_{i}" for i in range(3000)], position=[1.0] * 3000)
        first.publish(big)  # 48 kB: more than the buffer the subscription starts with
        second.publish(JointState(name=["b"]))
        first.publish(JointState(name=["c"]))
        assert spin_until(lambda: len(got) == 3)
    finally:
        executor.shutdown()
        sub.destroy()
        sub.destroy()  # a second destroy (the sim node's and its own) does nothing
        sub_node.destroy_node()
        pub_node.destroy_node()
    names = [deserialize_message(d, JointState).name for d, _ in got]
    assert [len(n) for n in names] == [3000, 1, 1] and names[1] == ["b"]
    a, b, c = (g for _, g in got)
    assert a == c != b and len(a) == 16
    assert sorted(gids["gid_pub"]) == sorted([a, b])  # as the graph lists the two publishers
