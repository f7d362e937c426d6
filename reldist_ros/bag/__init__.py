"""rosbag2 (MCAP) recording, reading, recovery and replay schedules, free of rclpy.

Everything here goes through rosbags with the Jazzy typestore
(``get_typestore(Stores.ROS2_JAZZY)``) so that bags written by reldist_ros carry the type
names, message definitions and RIHS01 type hashes a ROS 2 Jazzy ``ros2 bag`` expects.

- :mod:`reldist_ros.bag.writer`: :class:`BagWriter` (raw CDR in, flushed often enough that a
  killed recorder loses about half a second) and :func:`write_bag` (Python messages in).
- :mod:`reldist_ros.bag.reader`: :func:`read_messages`, :func:`read_raw`, :func:`recover` (a
  bag cut short by SIGKILL) and :class:`Playback` (the replay schedule).

The rclpy glue lives in ``reldist_ros.nodes.record_node`` and ``reldist_ros.nodes.replay_node``.
"""

from reldist_ros.bag.reader import (
    BagMessage,
    Playback,
    RawMessage,
    RecoveryReport,
    bag_qos,
    bag_topics,
    default_replay_topics,
    load_playback,
    read_messages,
    read_raw,
    recover,
)
from reldist_ros.bag.writer import (
    BagError,
    BagWriter,
    UnknownMessageTypeError,
    make_qos,
    message_class,
    qos_time,
    write_bag,
)

__all__ = [
    "BagError",
    "BagMessage",
    "BagWriter",
    "Playback",
    "RawMessage",
    "RecoveryReport",
    "UnknownMessageTypeError",
    "bag_qos",
    "bag_topics",
    "default_replay_topics",
    "load_playback",
    "make_qos",
    "message_class",
    "qos_time",
    "read_messages",
    "read_raw",
    "recover",
    "write_bag",
]
