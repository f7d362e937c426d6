"""The ``record`` node: write the listed topics, CDR bytes unchanged, into a rosbag2 MCAP bag.

Parameters:
    ``topics`` (string array): topics to record, resolved against the node namespace (so
        ``-r __ns:=/cell`` records ``/cell/joint_states``; ``/clock`` stays absolute).
    ``output`` (string): the bag folder; default ``runs/reldist_<YYYYmmdd_HHMMSS>`` under the
        working directory. An existing folder is never overwritten: the node fails at start-up.
    ``use_sim_time`` (bool, standard): with it, the log time of each message is sim time.

Every 0.5 s (steady clock) the node looks for the listed topics with
``get_topic_names_and_types()``; a topic is subscribed (``raw=True``) once it has a publisher,
with a QoS compatible with what the publishers offer (best effort if any publisher is best
effort, transient local if all are), and its offered QoS profiles are stored with the
connection. Topics that appear later are picked up on the next discovery tick.

Each message is written with the node clock's time at reception. Every
:data:`reldist_ros.bag.writer.FLUSH_PERIOD` = 0.5 s (steady clock) the bag is flushed (pending
MCAP chunk closed, file buffer handed to the OS), so a SIGKILL loses at most the last ~0.5 s;
``reldist_ros.bag.reader.recover`` makes such a bag readable again. SIGINT and SIGTERM stop the
executor between two callbacks and the bag is closed (MCAP summary and ``metadata.yaml``
written) in ``main`` (:func:`reldist_ros.nodes.common.run_node`); the exit code is 0.

The bag is opened, written, flushed and closed on the thread that spins the node (a
single-threaded executor).
"""

from __future__ import annotations

import importlib
import sys
import time
from functools import partial
from pathlib import Path
from typing import Any

import rclpy
from rclpy.clock import Clock, ClockType
from rclpy.exceptions import ParameterException
from rclpy.node import Node
from rclpy.qos import (
    DurabilityPolicy,
    HistoryPolicy,
    QoSProfile,
    ReliabilityPolicy,
)
from rosbags.interfaces import (
    Qos,
    QosDurability,
    QosHistory,
    QosLiveliness,
    QosReliability,
)

from reldist_ros.bag.writer import FLUSH_PERIOD, BagError, BagWriter, qos_time
from reldist_ros.core.exceptions import ReldistError
from reldist_ros.core.params import RECORD
from reldist_ros.nodes.common import descriptor, run_node

DEFAULT_TOPICS = [
    "joint_states",
    "joint_commands",
    "target",
    "obstacles",
    "reldist/status",
    "reldist/chain",
    "sim/clearance",
    "sim/self_clearance",
    "sim/status",
    "/clock",
]
DISCOVERY_PERIOD = 0.5  # [s] steady clock
SUBSCRIPTION_DEPTH = 1000  # [messages] keep-last queue of each recording subscription (see PUBLISH_QOS)


def import_message_class(msgtype: str) -> Any:
    """The rclpy message class of ``"pkg/msg/Type"``.

    Raises:
        BagError: The name is malformed or its Python package is not installed.
    """
    parts = msgtype.split("/")
    if len(parts) != 3 or parts[1] != "msg":
        raise BagError(f"message type {msgtype!r} is not of the form 'package/msg/Type'")
    package, _, name = parts
    try:
        return getattr(importlib.import_module(f"{package}.msg"), name)
    except (ImportError, AttributeError):
        raise BagError(f"message type {msgtype!r}: no Python module {package}.msg.{name}") from None


def _enum(cls: Any, value: Any, unknown: Any) -> Any:
    try:
        return cls(int(value))
    except (TypeError, ValueError):
        return unknown


def to_rosbags_qos(profile: QoSProfile) -> Qos:
    """The rosbags QoS of an rclpy QoS profile (rmw's enum values are the same numbers)."""
    return Qos(
        history=_enum(QosHistory, profile.history, QosHistory.UNKNOWN),
        depth=int(profile.depth),
        reliability=_enum(QosReliability, profile.reliability, QosReliability.UNKNOWN),
        durability=_enum(QosDurability, profile.durability, QosDurability.UNKNOWN),
        deadline=qos_time(profile.deadline.nanoseconds),
        lifespan=qos_time(profile.lifespan.nanoseconds),
        liveliness=_enum(QosLiveliness, profile.liveliness, QosLiveliness.UNKNOWN),
        liveliness_lease_duration=qos_time(profile.liveliness_lease_duration.nanoseconds),
        avoid_ros_namespace_conventions=bool(profile.avoid_ros_namespace_conventions),
    )


def adapted_qos(offered: list[QoSProfile]) -> QoSProfile:
    """A subscription QoS that matches every offered profile (rosbag2's adaptation rule)."""
    best_effort = any(p.reliability == ReliabilityPolicy.BEST_EFFORT for p in offered)
    transient = bool(offered) and all(p.durability == DurabilityPolicy.TRANSIENT_LOCAL for p in offered)
    return QoSProfile(
        history=HistoryPolicy.KEEP_LAST,
        depth=SUBSCRIPTION_DEPTH,
        reliability=ReliabilityPolicy.BEST_EFFORT if best_effort else ReliabilityPolicy.RELIABLE,
        durability=DurabilityPolicy.TRANSIENT_LOCAL if transient else DurabilityPolicy.VOLATILE,
    )


def default_output(now: float | None = None) -> Path:
    """``runs/reldist_<YYYYmmdd_HHMMSS>`` under the working directory (local time)."""
    stamp = time.strftime("%Y%m%d_%H%M%S", time.localtime(now))
    return Path.cwd() / "runs" / f"reldist_{stamp}"


class RecordNode(Node):
    """Record topics into a bag; see the module docstring.

    Raises:
        BagError: ``output`` exists or cannot be created.
        ReldistError: ``topics`` is empty or holds an invalid topic name.
    """

    def __init__(self, **kwargs: Any) -> None:
        super().__init__("record", **kwargs)
        try:
            self.declare_parameter("topics", DEFAULT_TOPICS, descriptor(RECORD["topics"]))
            self.declare_parameter("output", "", descriptor(RECORD["output"]))
        except ParameterException as err:
            raise ReldistError(f"invalid parameter: {err}") from None

        names = list(self.get_parameter("topics").value or [])
        if not names or not all(isinstance(n, str) and n for n in names):
            raise ReldistError(f"parameter 'topics' must be a non-empty list of topic names, got {names!r}")
        self.wanted: dict[str, str] = {}  # resolved name -> name as given
        for name in names:
            try:
                self.wanted[self.resolve_topic_name(name)] = name
            except Exception as err:  # rclpy raises several name validation errors
                raise ReldistError(f"parameter 'topics': invalid topic name {name!r}: {err}") from None

        output = str(self.get_parameter("output").value or "") or str(default_output())
        self.bag = BagWriter(output)  # raises BagError if it exists
        self._recording: dict[str, Any] = {}  # resolved topic -> subscription
        self._skipped: set[str] = set()  # topics that cannot be recorded (reported once)
        self.failed = False  # the bag could not be written: main() stops and exits with 1
        self.bag.open()
        try:
            steady = Clock(clock_type=ClockType.STEADY_TIME)
            self._discovery_timer = self.create_timer(DISCOVERY_PERIOD, self.discover, clock=steady)
            self._flush_timer = self.create_timer(FLUSH_PERIOD, self._flush, clock=steady)
            self.get_logger().info(f"recording {sorted(self.wanted)} into {self.bag.path}")
            self.discover()
        except BaseException:
            self.bag.close()
            raise

    @property
    def recorded_topics(self) -> dict[str, str]:
        """Resolved topic -> message type of every topic subscribed so far."""
        return self.bag.topics

    def discover(self) -> None:
        """Subscribe to every listed topic that has a publisher and is not subscribed yet."""
        if not self.bag.is_open:
            return
        pending = set(self.wanted) - set(self._recording) - self._skipped
        if not pending:
            return
        for topic, types in self.get_topic_names_and_types():
            if topic not in pending or not types:
                continue
            publishers = self.get_publishers_info_by_topic(topic)
            if not publishers:
                continue  # only subscribers so far: wait for the offered QoS of a publisher
            self._subscribe(topic, types, publishers)

    def _subscribe(self, topic: str, types: list[str], publishers: list[Any]) -> None:
        msgtype = types[0]
        if len(types) > 1:
            self.get_logger().warning(f"topic {topic} has several types {types}; recording {msgtype}")
        try:
            msg_class = import_message_class(msgtype)
            offered = [p.qos_profile for p in publishers]
            self.bag.add_topic(topic, msgtype, [to_rosbags_qos(p) for p in offered])
        except BagError as err:
            self._skipped.add(topic)
            self.get_logger().error(f"not recording {topic}: {err}")
            return
        self._check_hash(topic, msgtype, publishers)
        self._recording[topic] = self.create_subscription(
            msg_class, topic, partial(self._on_message, topic), adapted_qos(offered), raw=True
        )
        self.get_logger().info(f"recording {topic} [{msgtype}]")

    def _check_hash(self, topic: str, msgtype: str, publishers: list[Any]) -> None:
        expected = self.bag.typestore.hash_rihs01(msgtype)
        for info in publishers:
            type_hash = getattr(info, "topic_type_hash", None)
            if type_hash is None or getattr(type_hash, "version", -1) != 1:
                continue
            offered = f"RIHS01_{type_hash.value.hex()}"
            if offered != expected:
                self.get_logger().warning(
                    f"{topic}: publisher type hash {offered} differs from the Jazzy typestore's "
                    f"{expected} for {msgtype}; the bag stores the typestore's"
                )
                return

    def _on_message(self, topic: str, data: bytes) -> None:
        if self.bag.is_open and not self.failed:
            try:
                self.bag.write(topic, data, self.get_clock().now().nanoseconds)
            except OSError as err:  # disk full, folder removed, ...
                self._fail(err)

    def _flush(self) -> None:
        if self.bag.is_open and not self.failed:
            try:
                self.bag.flush()
            except OSError as err:
                self._fail(err)

    def _fail(self, err: OSError) -> None:
        self.failed = True
        self.get_logger().error(f"cannot write the bag {self.bag.path}: {err}")

    def close(self) -> None:
        """Close the bag (MCAP summary and ``metadata.yaml``); idempotent."""
        if self.bag.is_open:
            self.bag.close()
            counts = ", ".join(f"{t}: {n}" for t, n in sorted(self.bag.counts.items())) or "no topics"
            # After SIGINT/SIGTERM the context is shut down: log without rosout then.
            ok = self.context.ok()
            logger = self.get_logger() if ok else rclpy.logging.get_logger("reldist_ros.record")
            logger.info(f"closed {self.bag.path} ({counts})")


def main(args: list[str] | None = None) -> int:
    """Entry point of the ``record`` executable; returns the exit code.

    0 after SIGINT / SIGTERM with the bag closed; 2 (one line) if the bag cannot be created or
    a parameter is invalid at start-up; 1 if the bag could not be written or closed.
    """
    return run_node(RecordNode, args, done=lambda node: node.failed, close=_close)


def _close(node: RecordNode) -> int:
    try:
        node.close()
    except OSError as err:
        rclpy.logging.get_logger("record").error(
            f"cannot close {node.bag.path}: {err}; reldist_ros.bag.reader.recover() may save it"
        )
        return 1
    return 1 if node.failed else 0


if __name__ == "__main__":
    sys.exit(main())
