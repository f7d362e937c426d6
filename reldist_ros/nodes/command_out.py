"""The controller's commands as messages: ``command_type`` on ``command_topic``.

``joint_state``: sensor_msgs/JointState (written as CDR bytes by nodes/cdr.py);
``trajectory``: a one-point trajectory_msgs/JointTrajectory, reached one control period
later (for a ros2_control joint trajectory controller); ``float64_array``:
std_msgs/Float64MultiArray positions (a forward position controller). The header stamp is
the stamp of the state the command answers.
"""

from __future__ import annotations

import math
from typing import Any

import numpy as np
from builtin_interfaces.msg import Duration
from rclpy.publisher import Publisher
from sensor_msgs.msg import JointState
from std_msgs.msg import Float64MultiArray
from trajectory_msgs.msg import JointTrajectory, JointTrajectoryPoint

from reldist_ros.core.command import Command
from reldist_ros.core.robot import RobotModel
from reldist_ros.nodes.cdr import JointStateCodec

COMMAND_TYPES = {"joint_state": JointState, "trajectory": JointTrajectory, "float64_array": Float64MultiArray}


class CommandPublisher:
    """Publishes one :class:`~reldist_ros.core.command.Command` as the message of ``kind``."""

    def __init__(self, publisher: Publisher, kind: str, codec: JointStateCodec, model: RobotModel) -> None:
        """Commands of ``model``'s joints on ``publisher`` (of COMMAND_TYPES[``kind``])."""
        self.publisher = publisher
        self.kind = kind
        self.codec = codec
        self.model = model

    def publish(self, cmd: Command, period_ns: int) -> bool:
        """Publish ``cmd`` (a trajectory reaches it ``period_ns`` later); False: refused, non-finite."""
        q_cmd, dq = cmd.position, cmd.velocity
        # One check for all: a sum is finite only if every term is (the core never fails it).
        if not math.isfinite(float(q_cmd.sum()) + float(dq.sum())):
            return False
        q_cmd = np.minimum(np.maximum(q_cmd, self.model.q_lower), self.model.q_upper)
        stamp_ns = max(cmd.stamp_ns, 0)
        kind = self.kind
        msg: Any
        if kind == "joint_state":
            msg = self.codec.encode(stamp_ns, q_cmd, dq)  # a JointState's CDR bytes
        elif kind == "trajectory":
            msg = JointTrajectory()
            msg.header.stamp.sec, msg.header.stamp.nanosec = divmod(stamp_ns, 1_000_000_000)
            msg.joint_names = list(self.model.joint_names)
            msg.points = [
                JointTrajectoryPoint(
                    positions=q_cmd.tolist(),
                    velocities=dq.tolist(),
                    time_from_start=Duration(
                        sec=period_ns // 1_000_000_000, nanosec=period_ns % 1_000_000_000
                    ),
                )
            ]
        else:
            msg = Float64MultiArray(data=q_cmd.tolist())
        self.publisher.publish(msg)
        return True
