"""Glue shared by the nodes: the Jazzy main(), robot loading and YAML-backed parameters."""

from __future__ import annotations

import contextlib
import gc
import os
import sys
from collections.abc import Callable, Hashable, Mapping, Sequence
from typing import Any, TypeVar

import rclpy
from diagnostic_msgs.msg import DiagnosticArray, DiagnosticStatus, KeyValue
from rcl_interfaces.msg import FloatingPointRange, IntegerRange, ParameterDescriptor
from rclpy.exceptions import ParameterException
from rclpy.executors import ExternalShutdownException
from rclpy.node import Node
from rclpy.parameter import Parameter
from rclpy.qos import QoSProfile, ReliabilityPolicy
from rclpy.serialization import deserialize_message
from rclpy.signals import SignalHandlerOptions

from reldist_ros.core.config import RobotSpec, load_robot
from reldist_ros.core.exceptions import InvalidParameter, ReldistError
from reldist_ros.core.params import ROBOT, Param, ParamTable
from reldist_ros.nodes.executor import make_executor
from reldist_ros.nodes.inputs import INPUT_DEPTH
from reldist_ros.nodes.shutdown import install as install_stop_handlers
from reldist_ros.nodes.shutdown import spin_until_stopped

Offer = Callable[[int, Callable[[], None], Hashable], None]

EXIT_CONFIG_ERROR = 2
# Publishers of the loop and its measures keep this many messages for reliable readers that
# lag (a recorder in a lock-step run at a few thousand messages per second): with a history
# of 10, Fast DDS overwrote samples a busy recorder had not acknowledged, and bags had holes
# of 20-320 ms. Subscriptions that act on the latest state keep a short queue of their own.
PUBLISH_QOS = QoSProfile(depth=1000)
WARN_PERIOD = 1.0  # [s] throttle of repeated warnings (both nodes)


def loop_qos(sim_time: bool, latest_only: bool = False) -> QoSProfile:
    """The QoS of the loop's subscriptions (the controller's joint_states, the sim's joint_commands).

    Lock-step sim time: reliable (a lost state or command stalls the loop until it is sent
    again). Real time: best effort, as ROS's sensor-data profile: a lost sample is replaced by
    the next one a period later, and after a link outage the reliable writer's history (up to
    PUBLISH_QOS's 1000 samples, seconds old) is not resent to the loop (measured in
    test_two_hosts: the controller answered a fresh state 0.28 s after the link came back).
    ``latest_only`` (real time): a queue of one, the newest sample, for a loop that acts on the
    newest measurement: a controller that fell behind (its start, a busy machine) answers the
    state now, not the ones queued behind it, whose ramps a drive has already run past
    (test_two_hosts: a restarted controller answered a queue of states 10 ms old in 4 ms, and
    the drive, stopping, refused the stream built on their time line). Not for commands: the
    topic has no key, and a queue of one would let a second publisher's sample push out the
    bound one's (the sim's command_claim).
    """
    if sim_time:
        return QoSProfile(depth=10)
    return QoSProfile(depth=1 if latest_only else 10, reliability=ReliabilityPolicy.BEST_EFFORT)


def declare_robot(node: Node) -> RobotSpec:
    """Declare the read-only ``robot`` parameter (default lwr) and load that robot file.

    ``robot`` is a name, a path or a URI (core/config.py ``find_robot``). The spec carries the
    robot's node parameters from its parameter file (config/<robot>.yaml, or
    <stem>.params.yaml beside the robot file: its ``controller`` and ``sim`` sections), the
    defaults :func:`declare_table` uses; ``--params-file`` overrides them as usual.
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
            d = descriptor(p)
            # rclpy types an empty list as a byte array: an override such as [1] needs dynamic
            # typing (Param.check below still checks its items).
            d.dynamic_typing = isinstance(value, list) and not value
            got = node.declare_parameter(name, value, d).value
            if got is None and isinstance(p.default, list):  # -p name:=[] is an untyped empty list
                got = []
        except (ParameterException, TypeError, ValueError) as exc:
            raise InvalidParameter(f"parameter {name}: {exc}") from None
        values[name] = p.check(got)
    return values


def apply_realtime(logger: Any, cpu_affinity: Sequence[int], thread_priority: int) -> list[str]:
    """Pin the process to ``cpu_affinity`` and run the calling thread at SCHED_FIFO ``thread_priority``.

    As ros2_control's controller_manager does with its ``cpu_affinity`` and ``thread_priority``.
    Call it from the thread that will spin the executor, once the node's subscriptions exist.
    ``cpu_affinity`` (empty: leave as is) applies to every thread of the process, the DDS
    threads too (threads started later inherit it). ``thread_priority`` (0: leave as is)
    applies to the calling thread and to every thread the process has now: the DDS threads
    that receive a state and hand it to the executor are on the loop's path too (measured:
    ``loop_bench --compare-realtime`` with the executor thread alone at SCHED_FIFO answered
    880-910 of 1000 states per second, with the DDS threads too as many as the echo node).
    Each with SCHED_RESET_ON_FORK: a thread or process started later runs at the normal
    policy (a planner process at SCHED_FIFO would take a core). What is not permitted (no
    CAP_SYS_NICE nor rtprio limit, a CPU that is not there) is one warning naming the
    parameter; the node runs on. Returns the warnings.
    """
    warnings = []
    if cpu_affinity:
        cpus = set(cpu_affinity)
        try:
            for tid in thread_ids():
                with contextlib.suppress(ProcessLookupError):  # a thread that ended meanwhile
                    os.sched_setaffinity(tid, cpus)
        except (OSError, ValueError) as exc:
            warnings.append(
                f"cpu_affinity={sorted(cpus)}: not applied ({exc}); the node runs on CPUs "
                f"{sorted(os.sched_getaffinity(0))}"
            )
    if thread_priority > 0:
        try:
            policy, param = os.SCHED_FIFO | os.SCHED_RESET_ON_FORK, os.sched_param(int(thread_priority))
            os.sched_setscheduler(0, policy, param)  # first: a refusal is one warning, nothing half done
            for tid in thread_ids():
                with contextlib.suppress(ProcessLookupError):  # a thread that ended meanwhile
                    os.sched_setscheduler(tid, policy, param)
        except (OSError, ValueError) as exc:
            warnings.append(
                f"thread_priority={thread_priority}: SCHED_FIFO not permitted ({exc}; needs "
                "CAP_SYS_NICE or an rtprio limit); the node runs at the normal priority"
            )
    for w in warnings:
        logger.warning(w)
    return warnings


def thread_ids() -> list[int]:
    """The thread ids of this process."""
    return sorted(int(t) for t in os.listdir("/proc/self/task"))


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


N = TypeVar("N", bound=Node)


def run_node(
    factory: Callable[[], N],
    args: list[str] | None = None,
    *,
    done: Callable[[N], bool] | None = None,
    close: Callable[[N], int] | None = None,
    error_code: int = EXIT_CONFIG_ERROR,
) -> int:
    """Jazzy main(): init, build the node, spin it (:func:`make_executor`) until stopped, clean up.

    SIGINT and SIGTERM (:mod:`reldist_ros.nodes.shutdown`) stop the spin loop between two
    callbacks, never inside one; then the executor stops, ``close(node)`` runs (its result
    is the exit code, 0 if all went well), the node is destroyed and the context shut down,
    in that order: exit code 0, no traceback. The loop also ends when ``done(node)`` is true
    or the node shuts its context down. A configuration error (unknown robot, bad file, bad
    parameter) is printed as one line naming the problem and gives ``error_code`` (2),
    never a traceback; so do ROS arguments that rclpy.init refuses (exit code 2).
    """
    stop = install_stop_handlers()
    try:
        # rclpy's handlers would shut the context down under a running callback (shutdown.py).
        rclpy.init(args=args, signal_handler_options=SignalHandlerOptions.NO)
    except RuntimeError as exc:  # rclpy's RCLError: bad --ros-args, a params file rcl refuses
        print(f"error: {str(exc).splitlines()[0]}", file=sys.stderr)
        return EXIT_CONFIG_ERROR
    node = None
    code = 0
    executor = make_executor()
    unwake = stop.add_waker(executor.wake)  # a signal ends the executor's wait at once
    try:
        if not stop.requested:
            node = factory()
            # Everything built so far (models, PyBullet, messages) lives as long as the node:
            # out of the collector's sight, a full collection costs ~0 instead of ~30 ms (one
            # measured on the controller at start-up: 15 periods of a 500 Hz loop lost).
            gc.freeze()
            executor.add_node(node)
            spin_until_stopped(executor, node.context, stop, _bind(done, node))
    except (KeyboardInterrupt, ExternalShutdownException):
        pass
    except ReldistError as exc:
        print(f"error: {exc}", file=sys.stderr)
        code = error_code
    finally:
        unwake()
        executor.shutdown()
        if node is not None and close is not None:
            with stop.holding():  # closing the node's work (a bag) may take long: not a hang
                code = close(node) or code
        stop.exit_code = code
        if node is not None:
            node.destroy_node()
        rclpy.try_shutdown()
    return code


def _bind(done: Callable[[N], bool] | None, node: N) -> Callable[[], bool] | None:
    return None if done is None else lambda: done(node)


def subscribe_stamped(
    node: Node,
    msgtype: Any,
    topic: str,
    handler: Callable[[Any], None],
    stamp_of: Callable[[Any], int],
    offer: Offer,
    depth: int = INPUT_DEPTH,
) -> Any:
    """Subscribe an input topic whose messages go through ``offer(stamp, apply, key)``.

    The subscription is raw: each message is deserialised here, and its bytes are the key by
    which :class:`~reldist_ros.nodes.inputs.StampedInbox` knows an exact repeat. ``apply``
    calls ``handler(msg)``; ``stamp_of(msg)`` is its stamp [ns]. ``depth``: its keep-last queue.
    """

    def on_bytes(data: bytes) -> None:
        msg = deserialize_message(data, msgtype)
        offer(stamp_of(msg), lambda: handler(msg), data)

    return node.create_subscription(msgtype, topic, on_bytes, QoSProfile(depth=depth), raw=True)
