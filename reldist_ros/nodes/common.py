"""Glue shared by the nodes: the Jazzy main(), robot loading and YAML-backed parameters."""

from __future__ import annotations

import sys
from collections.abc import Callable, Hashable, Mapping
from typing import Any

import rclpy
from diagnostic_msgs.msg import DiagnosticArray, DiagnosticStatus, KeyValue
from rcl_interfaces.msg import FloatingPointRange, IntegerRange, ParameterDescriptor
from rclpy.exceptions import ParameterException
from rclpy.executors import ExternalShutdownException
from rclpy.node import Node
from rclpy.parameter import Parameter
from rclpy.qos import QoSProfile
from rclpy.serialization import deserialize_message

from reldist_ros.core.config import RobotSpec, load_robot
from reldist_ros.core.exceptions import InvalidParameter, ReldistError
from reldist_ros.core.params import ROBOT, Param, ParamTable
from reldist_ros.nodes.executor import make_executor
from reldist_ros.nodes.inputs import INPUT_DEPTH

Offer = Callable[[int, Callable[[], None], Hashable], None]

EXIT_CONFIG_ERROR = 2


def declare_robot(node: Node) -> RobotSpec:
    """Declare the read-only ``robot`` parameter (default lwr) and load robots/<robot>.yaml.

    The spec carries the robot's node parameters from config/<robot>.yaml (its
    ``controller`` and ``sim`` sections), the defaults :func:`declare_table` uses.
    """
    name = node.declare_parameter("robot", str(ROBOT.default), descriptor(ROBOT)).value
    return load_robot(str(name))


def descriptor(p: Param) -> ParameterDescriptor:
    """The ROS ParameterDescriptor of a table entry: description with unit and range, read_only."""
    d = ParameterDescriptor(name=p.name, description=p.doc, read_only=not p.runtime)
    if p.choices is not None:
        d.additional_constraints = f"one of {list(p.choices)}"
    elif isinstance(p.default, bool) or p.low is None or p.high is None:
        pass
    elif isinstance(p.default, int):
        d.integer_range = [IntegerRange(from_value=int(p.low), to_value=int(p.high), step=1)]
    elif isinstance(p.default, float):
        d.floating_point_range = [
            FloatingPointRange(from_value=float(p.low), to_value=float(p.high), step=0.0)
        ]
    return d


def declare_table(
    node: Node, table: ParamTable, file_values: Mapping[str, Any], defaults: Mapping[str, Any] | None = None
) -> dict[str, Any]:
    """Declare every parameter of ``table`` but ``robot``, each with its descriptor.

    Defaults: the table's, replaced by ``defaults`` (node-computed, e.g. the robot's home),
    replaced by ``file_values`` (config/<robot>.yaml); ROS overrides (``-p``,
    ``--params-file``) win over all, as declare_parameter applies them. Returns the checked
    values; raises InvalidParameter naming an unknown or bad one.
    """
    unknown = sorted(set(file_values) - set(table))
    if unknown:
        raise InvalidParameter(f"unknown parameters {unknown} in config/; known: {sorted(table)}")
    values: dict[str, Any] = {}
    for name, p in table.items():
        if name == "robot":
            continue
        value = file_values.get(name, (defaults or {}).get(name, p.default))
        if isinstance(p.default, float) and isinstance(value, int) and not isinstance(value, bool):
            value = float(value)
        try:
            got = node.declare_parameter(name, value, descriptor(p)).value
        except (ParameterException, TypeError, ValueError) as exc:
            raise InvalidParameter(f"parameter {name}: {exc}") from None
        values[name] = p.check(got)
    return values


def format_value(v: Any) -> str:
    """A diagnostics value as text: floats to 9 significant digits, booleans lower case."""
    if isinstance(v, float):
        return f"{v:.9g}"
    return str(v).lower() if isinstance(v, bool) else str(v)


def diagnostic_array(
    node: Node, name: str, hardware_id: str, level: bytes, message: str, values: Mapping[str, Any]
) -> DiagnosticArray:
    """One DiagnosticStatus with ``values`` (formatted by :func:`format_value`), stamped now."""
    status = DiagnosticStatus(name=name, hardware_id=hardware_id, level=level, message=message)
    status.values = [KeyValue(key=k, value=format_value(v)) for k, v in values.items()]
    msg = DiagnosticArray(status=[status])
    msg.header.stamp = node.get_clock().now().to_msg()
    return msg


def parameter_value(params: list[Parameter], name: str, current: Any) -> Any:
    """The new value of ``name`` among ``params`` (a set-parameters request), else ``current``."""
    for p in params:
        if p.name == name:
            return p.value
    return current


def run_node(factory: Callable[[], Node], args: list[str] | None = None) -> int:
    """Jazzy main(): init, build the node, spin it (:func:`make_executor`) until Ctrl-C or shutdown, clean up.

    A configuration error (unknown robot, bad file, bad parameter) is printed as one line
    naming the problem and gives exit code 2, never a traceback.
    """
    rclpy.init(args=args)
    node = None
    executor = make_executor()
    try:
        node = factory()
        executor.add_node(node)
        executor.spin()
    except (KeyboardInterrupt, ExternalShutdownException):
        pass
    except ReldistError as exc:
        print(f"error: {exc}", file=sys.stderr)
        return EXIT_CONFIG_ERROR
    finally:
        executor.shutdown()
        if node is not None:
            node.destroy_node()
        rclpy.try_shutdown()
    return 0


def subscribe_stamped(
    node: Node,
    msgtype: Any,
    topic: str,
    handler: Callable[[Any], None],
    stamp_of: Callable[[Any], int],
    offer: Offer,
) -> Any:
    """Subscribe an input topic whose messages go through ``offer(stamp, apply, key)``.

    The subscription is raw: each message is deserialised here, and its bytes are the key by
    which :class:`~reldist_ros.nodes.inputs.StampedInbox` knows an exact repeat. ``apply``
    calls ``handler(msg)``; ``stamp_of(msg)`` is its stamp [ns].
    """

    def on_bytes(data: bytes) -> None:
        msg = deserialize_message(data, msgtype)
        offer(stamp_of(msg), lambda: handler(msg), data)

    return node.create_subscription(msgtype, topic, on_bytes, QoSProfile(depth=INPUT_DEPTH), raw=True)
