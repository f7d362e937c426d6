"""The echo node of ``loop_bench --echo``: the transport floor of the sim <-> controller loop.

In the controller's place, a node that answers each joint_states at once with a hold command
of its stamp (same executor, same codec, no control step): what the transport and the
executors alone cost on this machine. It runs in a process of its own,
``python -m reldist_ros.bench.echo`` (:func:`echo_command`), as the controller would.
"""

from __future__ import annotations

import argparse
import sys

import numpy as np

from reldist_ros.bench.loop_options import cpu_list


def echo_command(robot: str, cpu_affinity: list[int], thread_priority: int) -> list[str]:
    """The command line of the echo node's process (its settings as :func:`echo_node` takes them)."""
    return (
        [sys.executable, "-m", "reldist_ros.bench.echo", "--robot", robot]
        + [f"--cpu-affinity={','.join(map(str, cpu_affinity))}"]
        + [f"--thread-priority={thread_priority}"]
    )


def echo_node(robot: str, cpu_affinity: list[int], thread_priority: int) -> int:
    """Answer every joint_states at once with a hold command of its stamp (``--echo``).

    ``cpu_affinity`` and ``thread_priority`` as the controller's parameters of those names.
    """
    import rclpy
    from rclpy.node import Node
    from sensor_msgs.msg import JointState

    from reldist_ros.core.config import load_robot
    from reldist_ros.core.exceptions import InvalidInput
    from reldist_ros.nodes.cdr import JointStateCodec
    from reldist_ros.nodes.common import apply_realtime, run_node
    from reldist_ros.nodes.inputs import JointStateMapper

    joints = load_robot(robot).joints
    codec, mapper = JointStateCodec(joints), JointStateMapper(joints, joints)
    zero = np.zeros(len(joints))

    def make() -> Node:
        node = rclpy.create_node("reldist_loop_echo")
        pub = node.create_publisher(JointState, "joint_commands", 10)

        def on_state(data: bytes) -> None:
            try:
                msg = codec.decode(data)
                pub.publish(codec.encode(msg.stamp_ns, mapper.positions(msg.name, msg.position), zero))
            except InvalidInput:
                pass

        node.create_subscription(JointState, "joint_states", on_state, 10, raw=True)
        apply_realtime(node.get_logger(), cpu_affinity, thread_priority)
        return node

    return run_node(make, [])


def main(argv: list[str] | None = None) -> int:
    """The echo node's process: ``--robot``, ``--cpu-affinity``, ``--thread-priority``."""
    parser = argparse.ArgumentParser(prog="reldist_ros.bench.echo", description=__doc__.splitlines()[0])
    parser.add_argument("--robot", default="lwr")
    parser.add_argument("--cpu-affinity", type=cpu_list, default=[], metavar="CPUS")
    parser.add_argument("--thread-priority", type=int, default=0, metavar="PRIO")
    args = parser.parse_args(argv)
    return echo_node(args.robot, args.cpu_affinity, args.thread_priority)


if __name__ == "__main__":
    sys.exit(main())
