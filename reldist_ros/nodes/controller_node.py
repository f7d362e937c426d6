"""The controller node: targets and obstacles in, joint commands out (message glue on a Session).

Everything that decides what the robot does is in :class:`~reldist_ros.core.session.Session`
(ROS-free, tested without DDS); this node only converts messages to and from it.

Subscribes ``joint_states``, one PoseStamped topic per target of the robot file (``target``
by default), ``obstacles`` (MarkerArray of spheres, keyed by (ns, id)) and ``obstacle_cloud``
(PointCloud2 with x, y, z, radius: the whole current set of a perception pipeline's spheres,
for big scenes; keyed ("cloud", index)); publishes joint commands (``joint_commands`` as
sensor_msgs/JointState, or a JointTrajectory / Float64MultiArray for a ros2_control robot),
``reldist/status`` (DiagnosticArray: mode, counters, dropped inputs by reason, timing) and
``reldist/markers`` (the edges as lines, coloured as in the paper's Fig. 5). Parameters: the
table of :mod:`reldist_ros.core.params` (``ros2 param describe`` shows each one's unit, range
and whether it may change at run time), defaults from config/<robot>.yaml.

Timing (nodes/answer_policy.py):

* wall time (``use_sim_time`` false): each joint state is answered once, at most at ``rate``
  Hz: at once when it arrives fresh (not queued) stamped at least 0.9 periods after the
  state of the previous tick, or 0.9 periods after that tick, else by the control timer. That
  timer runs at ``rate`` only while no state drives the loop: each state-driven tick pushes
  it back by 1.5 periods, so a steady state stream costs no timer wake-ups. Without states
  the timer holds (stale input);
* sim time (``use_sim_time`` true): a tick runs when a joint state arrives whose stamp is one
  period past the state of the previous tick, so with the lock-step simulator every state is
  answered exactly once, whatever the machine load; inputs act at the state of their stamp.
  The command's header stamp is the stamp of the state it answers.

Status and markers are published right after a command (never between a state and its
command), or by their timers while no state drives the loop (nodes/controller_status.py).
"""

from __future__ import annotations

import sys
import time
from collections.abc import Callable
from typing import Any

from diagnostic_msgs.msg import DiagnosticArray
from geometry_msgs.msg import PoseStamped
from rcl_interfaces.msg import SetParametersResult
from rclpy.clock import Clock, ClockType
from rclpy.node import Node
from rclpy.parameter import Parameter
from rclpy.qos import QoSProfile
from sensor_msgs.msg import JointState, PointCloud2
from visualization_msgs.msg import MarkerArray

from reldist_ros.core.command import Command, Mode
from reldist_ros.core.exceptions import InvalidInput, ReldistError
from reldist_ros.core.params import CONTROLLER
from reldist_ros.core.session import Session
from reldist_ros.nodes.answer_policy import AnswerPolicy
from reldist_ros.nodes.cdr import JointStateCodec
from reldist_ros.nodes.command_out import COMMAND_TYPES, CommandPublisher
from reldist_ros.nodes.common import (
    PUBLISH_QOS,
    WARN_PERIOD,
    apply_realtime,
    declare_robot,
    declare_table,
    loop_qos,
    run_node,
    subscribe_stamped,
)
from reldist_ros.nodes.controller_status import ControllerStatus
from reldist_ros.nodes.inputs import (
    INPUT_DEPTH,
    JointStateMapper,
    cloud_to_spheres,
    header_stamp_ns,
    markers_stamp_ns,
    markers_to_updates,
    pose_to_arrays,
)

WALL_INPUT_DEPTH = 3  # [messages] obstacle queue in wall time (see __init__)

REASONS = (  # (word in a validation message, drop reason), first match wins
    ("frame", "frame"),
    ("once", "duplicate key"),
    ("more than", "too many"),
    ("non-finite", "non-finite"),
    ("quaternion", "quaternion"),
    ("diameter", "radius"),
    ("type", "type"),
    ("action", "action"),
)


def _reason(error: str) -> str:
    """A short drop reason from a validation message, e.g. "obstacles: frame"."""
    topic, _, rest = error.partition(":")
    label = next((reason for word, reason in REASONS if word in rest), "other")
    return f"{topic.split()[0] if topic else 'input'}: {label}"


class ControllerNode(Node):
    """Relative-distance-space controller for one robot."""

    def __init__(self, **kwargs: Any) -> None:
        """Load the robot, declare the parameters, wire topics; raises ReldistError if misconfigured."""
        super().__init__("reldist_controller", **kwargs)
        self.spec = declare_robot(self)
        values = declare_table(self, CONTROLLER, self.spec.controller)
        self._sim_time = bool(self.get_parameter("use_sim_time").value)
        self.session = Session(self.spec, values, inputs_at_stamps=self._sim_time)
        if self.session.plan_warm_now():  # its second of CPU now, not when the arm starts moving
            self.get_logger().info("planner process starting (plan_warm)")
        self.model = self.session.model
        self.p = self.session.params
        self.mapper = JointStateMapper(self.model.joint_names, self.model.urdf_joint_names)
        self.timing = AnswerPolicy(self._sim_time)  # which states a tick answers
        self._last_cmd: Command | None = None  # the last command answering a state
        self._said_mode: Mode | None = None
        self._wall = Clock(clock_type=ClockType.STEADY_TIME)
        self._codec = JointStateCodec(self.model.joint_names)
        self._subscribe()
        qos = QoSProfile(depth=10)
        kind = self.p["command_type"]
        self._cmd_pub = self.create_publisher(COMMAND_TYPES[kind], self.p["command_topic"], PUBLISH_QOS)
        self._commands = CommandPublisher(self._cmd_pub, kind, self._codec, self.model)
        self._status_pub = self.create_publisher(DiagnosticArray, "reldist/status", qos)
        self._markers_pub = self.create_publisher(MarkerArray, "reldist/markers", qos)
        self._chain_pub = self.create_publisher(DiagnosticArray, "reldist/chain", qos)
        publishers = (self._status_pub, self._markers_pub, self._chain_pub)
        self.reports = ControllerStatus(self, self.session, publishers, self._now_ns)
        self._my_timers: dict[str, Any] = {}
        self._make_timers()
        self.add_on_set_parameters_callback(self._on_set_parameters)
        self.add_post_set_parameters_callback(self._after_set_parameters)
        # Last: the planner process (plan_warm) has started and keeps the normal scheduler.
        apply_realtime(self.get_logger(), self.p["cpu_affinity"], int(self.p["thread_priority"]))
        self.get_logger().info(
            f"robot {self.spec.name}: {self.model.nv} joints, {self.model.num_points} points, "
            f"{len(self.spec.goals)} goals, rate {self.p['rate']} Hz, "
            f"initial target {self.p['initial_target']}, "
            f"{'sim time (state-driven ticks)' if self._sim_time else 'wall time'}"
        )

    def _subscribe(self) -> None:
        """The input topics: the targets, the obstacles and, last, the joint states."""
        offer = self.session.offer
        for t in self.spec.targets:
            subscribe_stamped(
                self, PoseStamped, t.topic, self._target_handler(t.name), header_stamp_ns, offer
            )
        # Wall time: the newest obstacles matter, not a backlog. With a 100-deep queue a loaded
        # controller worked through obstacle messages 0.4-0.7 s old while it answered every
        # state on time (measured in safety_bench realtime, the stamp -> receipt stage).
        # Sim time keeps the deep queue: its inputs are held until the state of their stamp.
        depth = INPUT_DEPTH if self._sim_time else WALL_INPUT_DEPTH
        subscribe_stamped(self, MarkerArray, "obstacles", self._on_obstacles, markers_stamp_ns, offer, depth)
        subscribe_stamped(self, PointCloud2, "obstacle_cloud", self._on_cloud, header_stamp_ns, offer, depth)
        # Created last: the executors take ready messages in creation order, so an input that
        # came with a state is stored before that state's tick.
        self.create_subscription(
            JointState,
            "joint_states",
            self._on_joint_state,
            loop_qos(self._sim_time, latest_only=True),
            raw=True,
        )

    def destroy_node(self) -> None:
        """Stop the session's planner process (if a local minimum started one), then the node."""
        self.session.close()
        super().destroy_node()

    @property
    def _last_tick_perf(self) -> float:
        """[s perf] when the last tick ran (tools/loop_bench.py sets it to 0: answer every state)."""
        return self.timing.last_tick_perf

    @_last_tick_perf.setter
    def _last_tick_perf(self, value: float) -> None:
        self.timing.last_tick_perf = value

    # ----------------------------------------------------------------- inputs
    def _now_ns(self) -> int:
        """The node clock [ns].

        In wall time that is the system clock (rcl's ROS time without a /clock override reads
        CLOCK_REALTIME), read directly: rclpy's Time object costs ~3 us, and a state callback
        reads the clock four times.
        """
        if self._sim_time:
            return self.get_clock().now().nanoseconds
        return time.time_ns()

    def _warn(self, text: str) -> None:
        self.get_logger().warning(text, throttle_duration_sec=WARN_PERIOD)

    def _on_joint_state(self, data: bytes) -> None:
        # This thread's CPU clock: the process's (all DDS threads) costs up to ~100 us a read here.
        cpu0, rx = time.thread_time(), time.perf_counter()
        try:
            msg = self._codec.decode(data)  # CDR bytes: rclpy's message objects cost ~3x more
            q = self.mapper.positions(msg.name, msg.position)
            v = (
                self.mapper.positions(msg.name, msg.velocity, what="joint_states velocity")
                if len(msg.velocity) == len(msg.name)
                else None
            )
        except InvalidInput as exc:
            self.session.drop("joint_states: bad message")
            self._warn(str(exc))
            return
        stamp, timing, period_ns = msg.stamp_ns, self.timing, self._period_ns
        rx_ns = self._now_ns()
        self.reports.chain.state_rx_ns = rx_ns  # (the receipt of the state being answered)
        late = timing.too_late(stamp, rx_ns, float(self.session.params["state_timeout"]), period_ns)
        if late is not None:  # (wall time: a backlog after a link outage, nothing to act on now)
            self.session.drop("joint_states: late by more than state_timeout")
            self._warn(f"joint_states: {late * 1e-9:.3f} s late on arrival; dropped")
            return
        restarts = self.session.counters["restarts"]
        if self._sim_time and stamp == timing.last_tick_stamp_ns and self._last_cmd is not None:
            # A lock-step sim re-publishing the state it waits on: our answer was lost (e.g.
            # before discovery completed). The same command again; a copy that arrives
            # after the first is stale for the sim and ignored.
            self._publish_command(self._last_cmd)
            self.session.counters["repeated_answers"] += 1
        answer = timing.answers(stamp, rx_ns, rx, period_ns)
        try:
            cmd = self.session.on_state(q, stamp, self._now_ns(), answer=answer, velocity=v)
        except InvalidInput as exc:
            self._warn(str(exc))
            return
        if self.session.counters["restarts"] != restarts:
            self.get_logger().warning(
                "joint_states: time jumped back: the robot driver restarted; starting over"
            )
        timing.state_seq += 1
        if answer:
            self._answered(cmd, stamp, rx, cpu0)
        if answer and not self._sim_time:
            watchdog = self._my_timers["control"]
            if watchdog.timer_period_ns != self._watchdog_ns:
                watchdog.timer_period_ns = self._watchdog_ns
            watchdog.reset()  # the states drive the loop: the timer waits 1.5 periods

    def _answered(self, cmd: Command | None, stamp: int, rx: float | None, cpu0: float | None) -> None:
        """Publish the command answering the state of ``stamp`` and what is due after it."""
        self.timing.ticked(time.perf_counter())
        self._say_mode()
        if cmd is None:
            return
        self.timing.last_tick_stamp_ns = stamp
        self._last_cmd = cmd
        self._publish_command(cmd)
        reports = self.reports
        reports.tick_times.append(self._now_ns())
        reports.chain.note(cmd, reports.tick_times[-1], self.p["avoidance"])
        if rx is not None:
            reports.latencies.append(time.perf_counter() - rx)
        if cpu0 is not None:
            reports.cpu.append(time.thread_time() - cpu0)
        self._after_command()

    def _target_handler(self, name: str) -> Callable[[PoseStamped], None]:
        return lambda msg: self._on_target(name, msg)

    def _on_target(self, name: str, msg: PoseStamped) -> None:
        try:
            p, rot = pose_to_arrays(msg, self.p["world_frame"], what=f"target {name!r}")
            self.session.set_target(name, p, rot, header_stamp_ns(msg), self._now_ns())
        except InvalidInput as exc:
            self.session.drop(_reason(str(exc)))
            self._warn(f"{exc}; dropped")

    def _on_obstacles(self, msg: MarkerArray) -> None:
        updates, errors = markers_to_updates(msg, self.p["world_frame"], int(self.p["max_markers"]))
        for e in errors:
            self.session.drop(_reason(e))
        for e in errors[:3]:
            self._warn(e)
        stamp = markers_stamp_ns(msg)
        now = self._now_ns()
        if updates:
            self.reports.chain.obstacle_rx = (stamp, now)
        if not self._sim_time and stamp > 0:
            self.reports.obstacle_age.append((now - stamp) * 1e-9)
        for w in self.session.apply_obstacles(updates, stamp, now):
            self._warn(w)

    def _on_cloud(self, msg: PointCloud2) -> None:
        """A cloud is the whole current set of ("cloud", point index) spheres: absent ones leave."""
        try:
            index, centres, radii = cloud_to_spheres(msg, self.p["world_frame"])
            dropped = int(msg.width) * int(msg.height) - index.shape[0]
            now = self._now_ns()
            self.session.set_cloud(index, centres, radii, header_stamp_ns(msg), now)
            self.reports.chain.obstacle_rx = (header_stamp_ns(msg), now)
        except InvalidInput as exc:
            self.session.drop(_reason(str(exc)))
            self._warn(str(exc))
            return
        if dropped:
            self.session.drop("obstacle_cloud: bad points")
            self._warn(f"obstacle_cloud: {dropped} points with bad values dropped")

    # ----------------------------------------------------------------- control
    def _on_timer(self) -> None:
        now = self._now_ns()
        timer = self._my_timers["control"]
        if timer.timer_period_ns != self._period_ns:
            timer.timer_period_ns = self._period_ns  # no state drives the loop: tick at `rate`
        if not self._sim_time and self.timing.unanswered and self.session.q is not None:
            # A state that came too early after the last tick: answer it now.
            self._answered(self.session.answer(now), self.session.state_stamp_ns, None, None)
            return
        hold = self.session.hold_if_stale(now)
        if hold is not None:
            self._say_mode()
            self._publish_command(hold)
            self._after_command()
        elif self.session.q is None or self.session.mode is Mode.WAITING:
            self._say_mode()

    def _after_command(self) -> None:
        """Chain, status and markers when due: right after a command (nodes/controller_status.py)."""
        self.reports.after_command()

    def _say_mode(self) -> None:
        """Log each change of mode once (waiting, holding the pose, tracking, stale input ...)."""
        mode = self.session.mode
        if mode is self._said_mode:
            return
        self._said_mode = mode
        status = self.session.status()
        if mode is Mode.STALE_INPUT:
            self.get_logger().warning(status.message)
        elif mode is not Mode.FAULT:
            self.get_logger().info(status.message)
        else:
            self.get_logger().error(status.message, throttle_duration_sec=WARN_PERIOD)

    def _publish_command(self, cmd: Command) -> None:
        if not self._commands.publish(cmd, self._period_ns):
            self.get_logger().error(
                "refusing to publish a non-finite command", throttle_duration_sec=WARN_PERIOD
            )

    # ----------------------------------------------------------------- parameters
    @property
    def _period_ns(self) -> int:
        return round(1e9 / float(self.p["rate"]))

    @property
    def _watchdog_ns(self) -> int:
        return round(1.5e9 / float(self.p["rate"]))

    def _make_timers(self) -> None:
        for t in self._my_timers.values():
            self.destroy_timer(t)
        self._my_timers = {
            "control": self.create_timer(1.0 / float(self.p["rate"]), self._on_timer),
            # Status is for people and monitors: on a steady clock, so it also says "no /clock yet".
            "status": self.create_timer(
                1.0 / float(self.p["status_rate"]), self.reports.on_timer, clock=self._wall
            ),
        }

    def _changes(self, params: list[Parameter]) -> dict[str, Any]:
        return {p.name: p.value for p in params if p.name in CONTROLLER and p.name != "robot"}

    def _on_set_parameters(self, params: list[Parameter]) -> SetParametersResult:
        """Validate a set-parameters request (nothing changes here)."""
        for p in params:
            if p.name == "robot" and p.value != self.spec.name:
                return SetParametersResult(
                    successful=False, reason="robot is read-only: it cannot change at run time"
                )
        try:
            self.session.check_parameters(self._changes(params))
        except (ReldistError, TypeError, ValueError) as exc:
            return SetParametersResult(successful=False, reason=str(exc))
        return SetParametersResult(successful=True)

    def _after_set_parameters(self, params: list[Parameter]) -> None:
        """Apply what was validated and set: every runtime parameter takes effect now."""
        changes = self._changes(params)
        if not changes:
            return
        old = dict(self.session.params)
        self.session.set_parameters(changes)
        self.p = self.session.params
        if any(self.p[k] != old[k] for k in ("rate", "status_rate")):
            self._make_timers()


def main(args: list[str] | None = None) -> int:
    """Entry point of the ``controller`` executable."""
    return run_node(ControllerNode, args)


if __name__ == "__main__":
    sys.exit(main())
