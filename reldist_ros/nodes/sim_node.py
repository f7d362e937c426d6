"""The sim node: a PyBullet robot that takes joint commands and reports joint states.

Thin rclpy glue on :class:`~reldist_ros.sim.world.World` (one PyBullet client, touched only
from the executor thread). Parameters: ``robot`` (robots/<robot>.yaml), then the SIM table of
:mod:`reldist_ros.core.params` (``ros2 param describe`` shows unit, range, mutability), whose
defaults config/<robot>.yaml replaces; ROS overrides (``-p``, ``--params-file``) win over
both. Runtime parameters (timeouts, clearance cap) take effect when set; the others are
read-only.

Topics (relative names, so a namespace moves them all, except ``/clock``):

* subscribes ``joint_commands`` (sensor_msgs/JointState: ``name`` = the controlled joints in
  any order, ``position`` [rad], optional ``velocity`` [rad/s]; unknown or missing names,
  length mismatches and non-finite values are dropped with a throttled warning) and
  ``obstacles`` (visualization_msgs/MarkerArray of SPHERE markers in ``world_frame``, keyed
  by (ns, id), ``scale.x`` = diameter; ADD/MODIFY upsert, DELETE removes, DELETEALL clears,
  a nonzero ``lifetime`` expires the marker, and one not refreshed for ``obstacle_timeout``
  sim seconds expires too; other markers are dropped with a throttled warning);
* publishes ``joint_states`` (controlled joints: names, positions, velocities; header stamp
  = sim time in lock-step, the node clock at publication in real time), ``sim/clearance``
  (std_msgs/Float64, PyBullet's minimum robot-obstacle distance [m], capped at
  ``clearance_max_distance``; real time: at most ``clearance_rate`` Hz, lock-step: with every
  joint_states), ``sim/status`` (DiagnosticArray at ``status_rate``
  wall Hz: counters, and the loop seen from the hardware side - the fraction of states not
  answered, of those answered within their period, and the state -> answering command round
  trip p50/p99/max, since the previous status; see :mod:`reldist_ros.nodes.loop_stats`) and,
  in lock-step, ``/clock``; for robots with ``self_collision`` groups, with every
  ``sim/clearance``, ``sim/self_clearance`` (std_msgs/Float64, PyBullet's distance [m]
  between the links of different groups: Baxter's arms).

A command is a target for the end of one control period: the servos follow the ramp
``q(t) = position - velocity * (t_end - t)`` that reaches ``position`` at ``t_end``, then hold it.
``t_end`` is one ``control_period`` after the state the command answers (its header stamp), in
both modes: the time the command spent in transport and in the controller does not shorten
the period's motion. In real time a command whose stamp is none of this sim's states is timed
from its receipt, and a ramp goes on at its velocity for ``command_extrapolation`` seconds past
``t_end`` when the next command is late (a controller that misses states, or a sim that
publishes less often than the control period), then holds.

One command source (``command_claim``, as ros2_control lets one controller claim a command
interface): the sim takes ``joint_commands`` from the first publisher whose command arrives,
identified by its GID (:mod:`reldist_ros.nodes.gid_subscription`); commands of any other
publisher are refused and counted (sim/status ``refused_source``) with a throttled warning
naming the topic and the GID. The claim passes to the next publisher once the graph no longer
lists the bound one (checked every 0.2 s: a controller that stopped is gone at once, one
killed when DDS drops its participant), so a restarted controller is taken.

Strict limits (``strict_limits``, as a KUKA FRI drive faults): a command whose velocity
exceeds v_max (the URDF's, lowered by ``joint_limits_file``), whose velocity change since the
last accepted command over the difference of their stamps exceeds the robot file's
max_acceleration, or whose position is further from the measured one than a period at v_max
(see :func:`reldist_ros.core.limits.command_fault`), is refused and counted (sim/status
``limit_faults``, a throttled warning naming the joint and the value); the sim holds the
measured position at rest. The first command after the start, a hold, a timeout or a fault
is judged against the measured velocity over one control period, so a ramp from rest within
the limits is accepted again. Lock-step: the refused command's period passes, holding.

Real-time mode (``lockstep`` false): a steady-clock timer at ``publish_rate`` steps the
physics so that sim time tracks wall time, applies the latest command and publishes. A state
is stamped with the node clock at its publication, as a driver stamps a measurement (not the
clock at start plus the physics run: that fell behind by the start-up and by every time the
sim dropped, 40-50 ms); the sim remembers the physics step of each recent stamp, so that a
command's ramp is timed from the step of the state it answers. Without a command for
``command_timeout`` s the robot holds the last commanded position (zero velocity) until
commands come back.

Lock-step mode (``lockstep`` true), deterministic whatever the machine load:

1. sim time starts at 0; the node publishes ``/clock`` then ``joint_states`` stamped t;
2. a ``joint_commands`` message whose header stamp equals t (the stamp of the joint_states it
   answers) is applied: the physics runs ``control_period * physics_rate`` steps, t grows by
   exactly ``control_period``, and step 1 repeats for the new t. A command stamped with an
   older t is stale and ignored; one stamped in the future is refused with a warning;
3. while no answer has come, ``/clock`` and ``joint_states`` are re-published (same stamp)
   every ``republish_period`` wall seconds, so late joiners see them. Before the first
   answer the node waits indefinitely; after it, an answer missing for ``lockstep_timeout``
   wall seconds makes the sim advance one period anyway, holding the last commanded
   position (a killed controller leaves a robot that holds still).
"""

from __future__ import annotations

import math
import sys
import time
from collections import deque
from collections.abc import Callable, Hashable
from dataclasses import dataclass
from typing import Any

import numpy as np
from diagnostic_msgs.msg import DiagnosticArray, DiagnosticStatus
from rcl_interfaces.msg import SetParametersResult
from rclpy.clock import Clock, ClockType
from rclpy.node import Node
from rclpy.parameter import Parameter
from rclpy.qos import QoSProfile
from rosgraph_msgs.msg import Clock as ClockMsg
from sensor_msgs.msg import JointState, PointCloud2
from std_msgs.msg import Float64
from visualization_msgs.msg import MarkerArray

from reldist_ros.core.config import with_joint_limits_file
from reldist_ros.core.exceptions import InvalidInput, InvalidParameter, ReldistError
from reldist_ros.core.limits import CommandFault, command_fault, limit_arrays
from reldist_ros.core.obstacles import ObstacleTracker, ObstacleUpdate
from reldist_ros.core.params import SIM, check_sim
from reldist_ros.core.robot import FloatArray
from reldist_ros.nodes.cdr import JointStateCodec
from reldist_ros.nodes.common import (
    PUBLISH_QOS,
    apply_realtime,
    declare_robot,
    declare_table,
    diagnostic_array,
    loop_qos,
    run_node,
    subscribe_stamped,
)
from reldist_ros.nodes.gid_subscription import GidSubscription
from reldist_ros.nodes.inputs import (
    CLOUD_NS,
    JointStateMapper,
    StampedInbox,
    cloud_to_spheres,
    header_stamp_ns,
    markers_stamp_ns,
    markers_to_updates,
)
from reldist_ros.nodes.loop_stats import LoopStats
from reldist_ros.sim.world import World

WARN_PERIOD = 1.0  # [s] throttle of repeated warnings
MAX_CATCH_UP = 0.05  # [s] real-time mode: at most this much physics per tick; beyond, drop time
SOURCE_CHECK_PERIOD = 0.2  # [s wall] command_claim: how often the graph is asked whether the source is gone
SOURCE_GRACE = 2.0  # [s wall] a bound source the graph has never listed yet counts as there this long
STAMP_MEMORY = 512  # real time: the (stamp, step) of this many recent states (1 s at 500 Hz)


def gid_text(gid: bytes) -> str:
    """A publisher GID as ``ros2 topic info --verbose`` prints it (hex bytes joined by dots)."""
    return ".".join(f"{b:02x}" for b in gid)


@dataclass
class Command:
    """The command being executed: a ramp that ends at ``position`` at sim step ``end_step``."""

    position: FloatArray  # (nv,) [rad]
    velocity: FloatArray  # (nv,) [rad/s]
    end_step: int  # physics step count at which the ramp reaches ``position``
    extra_steps: int = 0  # real time: steps the ramp goes on past ``end_step`` before holding

    def target(self, step: int, dt: float) -> tuple[FloatArray, FloatArray]:
        """Servo target (q, dq) for the physics step that starts at step count ``step``.

        On the ramp: the ramp's point at the step's start, with the ramp's velocity as the
        feed-forward (PyBullet's servo then ends each period on the ramp's end, at the
        commanded velocity); the ramp goes on at its velocity for ``extra_steps`` past its
        end (a late next command), then holds where it stopped.
        """
        remaining = self.end_step - step
        if remaining <= -self.extra_steps:  # the ramp is over: hold its last point
            return self.last_point(dt), np.zeros_like(self.velocity)
        return self.position - self.velocity * (remaining * dt), self.velocity

    def last_point(self, dt: float) -> FloatArray:
        """Where the ramp stops: ``position``, or past it by ``extra_steps`` at its velocity."""
        return self.position + self.velocity * (self.extra_steps * dt)


class SimNode(Node):
    """Simulated robot hardware on PyBullet, in real-time or lock-step mode."""

    def __init__(self, **kwargs: Any) -> None:
        """Load the robot file, declare parameters, build the world; raises ReldistError if misconfigured."""
        super().__init__("reldist_sim", **kwargs)
        self.spec = declare_robot(self)
        home = {"initial_positions": [float(x) for x in self.spec.home]}
        self.p = declare_table(self, SIM, self.spec.sim, defaults=home)
        check_sim(self.p)
        self.spec = with_joint_limits_file(self.spec, str(self.p["joint_limits_file"]))
        self.lockstep = bool(self.p["lockstep"])
        self.world = World.from_spec(
            self.spec,
            physics_rate=float(self.p["physics_rate"]),
            position_gain=float(self.p["position_gain"]),
            velocity_gain=float(self.p["velocity_gain"]),
            gravity=bool(self.p["gravity"]),
            gravity_compensation=bool(self.p["gravity_compensation"]),
        )
        q0 = np.asarray(self.p["initial_positions"], dtype=float)
        if q0.shape != (self.world.nv,) or np.any(q0 < self.world.q_lower) or np.any(q0 > self.world.q_upper):
            self.world.close()
            raise InvalidParameter(
                f"initial_positions={q0.tolist()} must be {self.world.nv} values inside the joint limits"
            )
        self.world.reset(q0)
        try:  # the drive's limits (strict_limits): the URDF's velocities, the robot file's accelerations
            self.v_max, self.a_max, _ = limit_arrays(
                self.spec.joint_limits, self.spec.joints, self.world.v_max, f"{self.spec.name} joint_limits"
            )
        except ReldistError:
            self.world.close()
            raise
        self.mapper = JointStateMapper(self.spec.joints, self.spec.joints)
        self.period_steps = round(float(self.p["control_period"]) * self.world.physics_rate)
        self.period_ns = self._ns(self.period_steps)
        self._clearance_links = self.world.moving_links if self.p["clearance_links"] == "moving" else None
        self._command = Command(q0, np.zeros(self.world.nv), 0)
        # Which obstacles exist: refreshes, lifetimes and timeouts on sim time (as the controller's).
        self.obstacles = ObstacleTracker(float(self.p["obstacle_timeout"]))
        self._clearance_steps = self.world.physics_rate / float(self.p["clearance_rate"])
        self._clearance_step: int | None = None  # sim step of the last clearance computed
        self.stats = {
            "applied": 0,
            "dropped": 0,
            "stale": 0,
            "timeouts": 0,
            "published": 0,
            "refused_source": 0,  # command_claim: commands from a publisher other than the bound one
            "limit_faults": 0,  # strict_limits: commands refused for breaking a joint limit
        }
        # command_claim: the GID of the publisher whose commands are taken (None: the next one's).
        self.command_source: bytes | None = None
        self._source_listed = False  # has the graph listed the bound source yet?
        self._source_bound_wall = self._source_heard_wall = 0.0
        # strict_limits: (stamp [ns], velocity) of the last command accepted; None after a start,
        # a hold or a fault (the next one is judged against the measured velocity).
        self._last_accepted: tuple[int, FloatArray] | None = None
        self.loop = LoopStats()  # reset with every sim/status
        self.last_clearance = math.nan  # [m] the value last published on sim/clearance
        self._wall = Clock(clock_type=ClockType.STEADY_TIME)

        qos = QoSProfile(depth=10)
        self._state_pub = self.create_publisher(JointState, "joint_states", PUBLISH_QOS)
        self._clearance_pub = self.create_publisher(Float64, "sim/clearance", PUBLISH_QOS)
        # sim/self_clearance: PyBullet's arm-to-arm distance, for robots with self_collision groups.
        self._self_groups = self.world.self_collision_groups(self.spec) if self.spec.self_collision else ()
        self._self_clearance_pub = (
            self.create_publisher(Float64, "sim/self_clearance", PUBLISH_QOS) if self._self_groups else None
        )
        self._status_pub = self.create_publisher(DiagnosticArray, "sim/status", qos)
        self._clock_pub = self.create_publisher(ClockMsg, "/clock", PUBLISH_QOS) if self.lockstep else None
        self._codec = JointStateCodec(self.spec.joints)
        # Lock-step: obstacles wait for the sim time of their stamp (clearance is measured
        # against the scene of each state's instant, whenever the message arrived). Commands
        # are subscribed last: obstacles that came with a command are stored before it.
        self._inbox = StampedInbox()
        subscribe_stamped(self, MarkerArray, "obstacles", self._on_obstacles, markers_stamp_ns, self._offer)
        subscribe_stamped(self, PointCloud2, "obstacle_cloud", self._on_cloud, header_stamp_ns, self._offer)
        self._commands = GidSubscription(
            self, JointState, "joint_commands", self._on_command_from, loop_qos(self.lockstep)
        )
        if self.p["command_claim"]:
            self.create_timer(SOURCE_CHECK_PERIOD, self._check_source, clock=self._wall)
        self._cloud_keys: set[Any] = set()
        self.add_on_set_parameters_callback(self._on_set_parameters)
        self.add_post_set_parameters_callback(self._after_set_parameters)
        if float(self.p["status_rate"]) > 0:
            self.create_timer(1.0 / float(self.p["status_rate"]), self._publish_status, clock=self._wall)

        # Real time: the (stamp, physics step) of the states published last (_ramp_end maps a
        # command's stamp back to its state's step); the first is the node's start.
        self._anchor = (0 if self.lockstep else self.get_clock().now().nanoseconds, 0)
        self._stamp_steps: dict[int, int] = {}
        self._first_stamp_ns: int | None = None  # real time: the first state's stamp (the time line)
        self._stamp_order: deque[int] = deque()
        if self.lockstep:
            self._answered = False  # has any state been answered yet?
            self._published_wall = time.monotonic()  # when the waiting state was first published
            self._republished_wall = self._published_wall
            self._timeout_said = False
            self._publish_state()
            period = min(float(self.p["republish_period"]), float(self.p["lockstep_timeout"])) / 2
            self.create_timer(period, self._on_lockstep_timer, clock=self._wall)
        else:
            self._wall_start: float | None = None
            self._last_command_wall: float | None = None
            self._holding = False
            self.create_timer(1.0 / float(self.p["publish_rate"]), self._on_realtime_timer, clock=self._wall)
        # Last: every thread the node has (executor, DDS) at the priority asked for, if any.
        apply_realtime(self.get_logger(), self.p["cpu_affinity"], int(self.p["thread_priority"]))
        self.get_logger().info(
            f"robot {self.spec.name}: {self.world.nv} joints at {self.world.physics_rate:g} Hz, "
            + (
                f"lock-step, period {self.period_steps} steps ({self.period_ns / 1e9:g} s)"
                if self.lockstep
                else f"real time, publishing at {self.p['publish_rate']:g} Hz"
            )
        )

    def destroy_node(self) -> None:
        """Close the PyBullet client with the node."""
        self._commands.destroy()
        self.world.close()
        super().destroy_node()

    @property
    def sim_time_ns(self) -> int:
        """[ns] The time of the current state.

        Lock-step: sim time since start; real time: the stamp of the last state published (the
        clock at its publication) plus the physics run since.
        """
        if self.lockstep:
            return self._ns(self.world.steps)
        stamp, step = self._anchor
        return stamp + self._ns(self.world.steps - step)

    # ----------------------------------------------------------------- inputs
    def _on_command_from(self, data: bytes, gid: bytes) -> None:
        """command_claim: a command is taken from the bound publisher only (the first one)."""
        if self.p["command_claim"]:
            if gid == self.command_source:
                self._source_heard_wall = time.monotonic()
            if self.command_source is None:
                self.command_source = gid
                self._source_listed = False
                self._source_bound_wall = self._source_heard_wall = time.monotonic()
                self._last_accepted = None  # a new source starts from the measured state
                self.get_logger().info(
                    f"{self._commands.topic_name}: taking the commands of publisher {gid_text(gid)}"
                )
            elif gid != self.command_source:
                self.stats["refused_source"] += 1
                self.get_logger().warning(
                    f"{self._commands.topic_name}: refused a command from publisher {gid_text(gid)}: "
                    f"publisher {gid_text(self.command_source)} holds the claim (command_claim)",
                    throttle_duration_sec=WARN_PERIOD,
                )
                return
        self._on_command(data)

    def _check_source(self) -> None:
        """command_claim: release the claim once its publisher is gone from the graph."""
        if self.command_source is None:
            return
        now = time.monotonic()
        # Silent for longer than the hold's timeout: the arm is held anyway, and a publisher
        # that died without a word (SIGKILL) stays in the graph for the DDS lease (~20 s),
        # refusing its restarted controller meanwhile (measured in test_two_hosts).
        silent = float(self.p["lockstep_timeout" if self.lockstep else "command_timeout"])
        if now - self._source_heard_wall > max(silent, SOURCE_GRACE):
            why = f"silent for more than {max(silent, SOURCE_GRACE):g} s"
        else:
            gids = {
                bytes(e.endpoint_gid) for e in self.get_publishers_info_by_topic(self._commands.topic_name)
            }
            if self.command_source in gids:
                self._source_listed = True
                return
            # Not listed: gone, or (just bound) not discovered by the graph yet.
            if not self._source_listed and now - self._source_bound_wall < SOURCE_GRACE:
                return
            why = "gone"
        self.get_logger().info(
            f"{self._commands.topic_name}: publisher {gid_text(self.command_source)} is {why}: "
            "the next publisher's commands are taken"
        )
        self.command_source = None

    def _refused_by_limits(self, q: FloatArray, dq: FloatArray, stamp: int) -> CommandFault | None:
        """strict_limits: the limit the command breaks (counted, warned of), else None (accepted)."""
        if not self.p["strict_limits"]:
            return None
        measured_q, measured_dq = self.world.joint_state()
        period = self.period_steps * self.world.dt
        if self._last_accepted is None:
            previous, dt = measured_dq, period
        else:
            last_stamp, previous = self._last_accepted
            dt = (stamp - last_stamp) * 1e-9
            if dt <= 0.0:  # a second answer to one state (real time): a period, as the drive sees it
                dt = period
        # The position is judged from the state it answers: the joints have moved on since by at
        # most v_max times its age (real time: a command answering a state 2 periods old, near
        # v_max, was refused as a position step, and the stream after it too).
        age = max(self.sim_time_ns - stamp, 0) * 1e-9
        fault = command_fault(q, dq, previous, dt, measured_q, period + age, self.v_max, self.a_max)
        if fault is None:
            self._last_accepted = (stamp, dq)
            return None
        self._last_accepted = None
        self.stats["limit_faults"] += 1
        self.get_logger().warning(
            f"joint_commands: {self.spec.joints[fault.joint]} {fault.kind} {fault.value:.4g} exceeds "
            f"{fault.limit:.4g} (strict_limits): refused, holding the measured position",
            throttle_duration_sec=WARN_PERIOD,
        )
        return fault

    def _hold_measured(self) -> Command:
        """The fault's hold: the measured position, at rest."""
        q = self.world.joint_state()[0]
        return Command(q, np.zeros_like(q), self.world.steps)

    def _on_command(self, data: bytes) -> None:
        received = time.perf_counter()
        try:
            msg = self._codec.decode(data)
            q = self.mapper.positions(msg.name, msg.position, what="joint_commands")
            if len(msg.velocity) == 0:
                dq = np.zeros(self.world.nv)
            elif len(msg.velocity) != len(msg.name):
                raise InvalidInput(
                    f"joint_commands: {len(msg.name)} names but {len(msg.velocity)} velocities; dropped"
                )
            else:
                dq = self.mapper.positions(msg.name, msg.velocity, what="joint_commands velocity")
        except InvalidInput as exc:
            self.stats["dropped"] += 1
            self.get_logger().warning(str(exc), throttle_duration_sec=WARN_PERIOD)
            return
        stamp = msg.stamp_ns
        self.loop.command_received(stamp, received)
        if not self.lockstep:
            first = self._first_stamp_ns
            if first is not None and first <= stamp < self.sim_time_ns - round(
                float(self.p["command_timeout"]) * 1e9
            ):
                # An answer to one of its states older than the hold's timeout (a backlog DDS
                # delivers after a link outage): the arm has been held since; not a command
                # now. (A stamp off its time line, 0 or a controller's own clock, is timed
                # from its receipt.)
                self.stats["stale"] += 1
                return
            if self._refused_by_limits(q, dq, stamp) is not None:
                self._command = self._hold_measured()
                return
            now = time.monotonic()
            if self._holding:
                self.get_logger().info("joint_commands are back: resuming")
                self._holding = False
            self._last_command_wall = now
            self._command = Command(q, dq, self._ramp_end(stamp), self._extra_steps)
            self.stats["applied"] += 1
            return
        now_ns = self.sim_time_ns
        if stamp < now_ns:
            self.stats["stale"] += 1  # answers a state that is gone (e.g. after a timeout)
            return
        if stamp > now_ns:
            self.stats["dropped"] += 1
            self.get_logger().warning(
                f"joint_commands: stamp {stamp} ns is ahead of the sim time {now_ns} ns; dropped "
                "(a lock-step command carries the stamp of the joint_states it answers)",
                throttle_duration_sec=WARN_PERIOD,
            )
            return
        if self._timeout_said:
            self.get_logger().info("joint_commands answer again: lock-step resumed")
            self._timeout_said = False
        self._answered = True
        if self._refused_by_limits(q, dq, stamp) is not None:
            self._advance(self._hold_measured())  # the period passes, holding (as a faulted drive)
            return
        self.stats["applied"] += 1
        self._advance(Command(q, dq, self.world.steps + self.period_steps))

    def _offer(self, stamp: int, apply: Callable[[], None], key: Hashable = None) -> None:
        if self.lockstep:
            self._inbox.offer(stamp, self.sim_time_ns, apply, key)
        else:
            apply()

    def _on_obstacles(self, msg: MarkerArray) -> None:
        updates, errors = markers_to_updates(msg, str(self.p["world_frame"]))
        for e in errors[:3]:
            self.get_logger().warning(e, throttle_duration_sec=WARN_PERIOD)
        stamp = markers_stamp_ns(msg)
        # Runs of consecutive upserts go to the world in one bulk call (order is kept).
        run: list[Any] = []
        for u in updates:
            if u.action in ("clear", "delete"):
                self._upsert(run, stamp)
                run = []
                if u.action == "clear":
                    self.world.clear_obstacles()
                    self.obstacles.clear()
                    self._cloud_keys = set()
                else:
                    self.world.remove_obstacle(u.key)
                    self.obstacles.forget(u.key)
            else:
                run.append(u)
        self._upsert(run, stamp)

    def _on_cloud(self, msg: PointCloud2) -> None:
        """The whole current set of ("cloud", index) spheres, as the controller reads it.

        One bulk upsert into the world, no object per sphere (a cloud is a big scene).
        """
        try:
            index, centres, radii = cloud_to_spheres(msg, str(self.p["world_frame"]))
        except InvalidInput as exc:
            self.get_logger().warning(str(exc), throttle_duration_sec=WARN_PERIOD)
            return
        keys = [(CLOUD_NS, i) for i in index.tolist()]
        current = set(keys)
        for key in self._cloud_keys.difference(current):
            self.world.remove_obstacle(key)
        self._cloud_keys = current
        self.obstacles.observe_cloud(index, centres, header_stamp_ns(msg), self.sim_time_ns)
        if keys:
            self._world_upsert(keys, centres, radii)

    def _world_upsert(self, keys: list[Any], centres: FloatArray, radii: FloatArray) -> list[str] | None:
        """Upsert spheres into the world, warning of those it refused; None if it refused all."""
        try:
            errors = self.world.upsert_obstacles(keys, centres, radii)
        except InvalidInput as exc:
            self.get_logger().warning(str(exc), throttle_duration_sec=WARN_PERIOD)
            return None
        for e in errors[:3]:
            self.get_logger().warning(e, throttle_duration_sec=WARN_PERIOD)
        return errors

    def _upsert(self, updates: list[ObstacleUpdate], stamp_ns: int) -> None:
        if not updates:
            return
        centres = np.array([u.centre for u in updates], dtype=float).reshape(len(updates), 3)
        radii = np.array([u.radius for u in updates], dtype=float)
        if self._world_upsert([u.key for u in updates], centres, radii) is None:
            return
        accepted = [i for i, u in enumerate(updates) if self.world.has_obstacle(u.key)]
        self.obstacles.observe(
            [updates[i].key for i in accepted],
            centres[accepted],
            [updates[i].lifetime for i in accepted],
            stamp_ns,
            self.sim_time_ns,
        )

    # ----------------------------------------------------------------- lock-step
    def _advance(self, command: Command) -> None:
        """Run one control period under ``command``, then publish the new state."""
        self._command = command
        self._step_physics(self.period_steps)
        self._inbox.release(self.sim_time_ns)  # the obstacles of the new instant
        self._publish_state()
        self._published_wall = self._republished_wall = time.monotonic()

    def _on_lockstep_timer(self) -> None:
        now = time.monotonic()
        if self._answered and now - self._published_wall >= float(self.p["lockstep_timeout"]):
            if not self._timeout_said:
                self.get_logger().warning(
                    f"no joint_commands answered the joint_states of t = {self.sim_time_ns / 1e9:.3f} s "
                    f"for {self.p['lockstep_timeout']:g} s: advancing, holding the last commanded position"
                )
                self._timeout_said = True
            self.stats["timeouts"] += 1
            self._last_accepted = None
            held = self._command.position
            self._advance(Command(held, np.zeros_like(held), self.world.steps))
        elif now - self._republished_wall >= float(self.p["republish_period"]):
            self._publish_state()
            self._republished_wall = now

    # ----------------------------------------------------------------- real time
    def _ramp_end(self, stamp_ns: int) -> int:
        """The physics step at which a real-time command answering the state of ``stamp_ns`` ends.

        A period after that state, as in lock-step: the ramp runs on the state's time line, so
        the transport and the controller's time do not shorten every period's motion (timed
        from its receipt, a command's ramp restarted from the answered state's position each
        time, and the joints moved 0.60x the commanded distance in a Baxter push at ~400 Hz).
        A state's step is found among the recent states published (their stamps are the clock
        at publication), else on the sim's time line since the last one (``sim_time_ns``: an
        instant not published). A stamp that is neither (a controller stamping its own clock)
        is timed from its receipt.
        """
        steps = self.world.steps
        state_step = self._stamp_steps.get(stamp_ns)
        if state_step is None:
            anchor_stamp, anchor_step = self._anchor
            state_step = anchor_step + round((stamp_ns - anchor_stamp) * self.world.physics_rate * 1e-9)
            if not (
                anchor_step <= state_step <= steps
                and anchor_stamp + self._ns(state_step - anchor_step) == stamp_ns
            ):
                return steps + self.period_steps
        return state_step + self.period_steps

    @property
    def _extra_steps(self) -> int:
        return round(float(self.p["command_extrapolation"]) * self.world.physics_rate)

    def _on_realtime_timer(self) -> None:
        now = time.monotonic()
        if self._wall_start is None:
            self._wall_start = now - 1.0 / float(self.p["publish_rate"])
        due = math.floor((now - self._wall_start) * self.world.physics_rate) - self.world.steps
        limit = max(1, round(MAX_CATCH_UP * self.world.physics_rate))
        if due > limit:
            self.get_logger().warning(
                f"the simulation runs slower than real time; dropping {(due - limit) * self.world.dt:.3f} s",
                throttle_duration_sec=WARN_PERIOD,
            )
            self._wall_start += (due - limit) * self.world.dt
            due = limit
        if (
            self._last_command_wall is not None
            and not self._holding
            and now - self._last_command_wall > float(self.p["command_timeout"])
        ):
            self.get_logger().warning(
                f"no joint_commands for {self.p['command_timeout']:g} s: holding the last commanded position"
            )
            self._holding = True
            self._last_accepted = None
            held = self._command.last_point(self.world.dt)
            self._command = Command(held, np.zeros_like(held), self.world.steps)
        if due > 0:
            self._step_physics(due)
            self._publish_state()

    # ----------------------------------------------------------------- common
    def _step_physics(self, n: int) -> None:
        for _ in range(n):
            # The ramp's point at the start of the step with its velocity as feed-forward: the
            # joints end each period where the ramp ends, at its velocity, as a stiff servo
            # would. (Aiming two steps ahead, as before, held the ramp's end with zero velocity
            # over a period's last step: the joints ran at 2/3 of every commanded velocity,
            # measured on both robots, so the arm escaped at 2/3 of the speed the safety
            # layer planned.)
            q, dq = self._command.target(self.world.steps, self.world.dt)
            self.world.set_command(q, dq)
            self.world.step()
        self._expire_obstacles()

    def _expire_obstacles(self) -> None:
        gone, cloud_gone = self.obstacles.expired(self.sim_time_ns)
        for key in gone:
            self.world.remove_obstacle(key)
            self.get_logger().debug(f"obstacle {key} expired")
        if cloud_gone:
            for key in self._cloud_keys:
                self.world.remove_obstacle(key)
            self._cloud_keys = set()

    def _state_stamp(self) -> int:
        """[ns] The stamp of the state published now.

        Lock-step: sim time; real time: the clock now (as a driver stamps a measurement),
        remembered with its physics step for :meth:`_ramp_end`.
        """
        if self.lockstep:
            return self.sim_time_ns
        steps = self.world.steps
        if self._anchor[1] == steps and self._stamp_steps:  # re-published: the same state
            return self._anchor[0]
        stamp = max(self.get_clock().now().nanoseconds, self._anchor[0] + 1)
        self._anchor = (stamp, steps)
        if self._first_stamp_ns is None:
            self._first_stamp_ns = stamp
        self._stamp_steps[stamp] = steps
        self._stamp_order.append(stamp)
        if len(self._stamp_order) > STAMP_MEMORY:
            del self._stamp_steps[self._stamp_order.popleft()]
        return stamp

    def _publish_state(self) -> None:
        stamp_ns = self._state_stamp()
        sec, nanosec = divmod(stamp_ns, 1_000_000_000)
        if self._clock_pub is not None:
            clock = ClockMsg()
            clock.clock.sec, clock.clock.nanosec = sec, nanosec
            self._clock_pub.publish(clock)
        q, dq = self.world.joint_state()
        data = self._codec.encode(stamp_ns, q, dq)  # the CDR bytes of a JointState
        self.loop.state_published(stamp_ns, time.perf_counter())
        self._state_pub.publish(data)
        steps = self.world.steps
        if (
            self.lockstep
            or self._clearance_step is None
            or steps - self._clearance_step >= self._clearance_steps - 1e-9
        ):
            clearance = self.world.clearance(float(self.p["clearance_max_distance"]), self._clearance_links)
            self._clearance_pub.publish(Float64(data=clearance))
            self.last_clearance = clearance
            if self._self_clearance_pub is not None:
                limit = float(self.p["clearance_max_distance"])
                self._self_clearance_pub.publish(
                    Float64(data=self.world.self_clearance(self._self_groups, limit))
                )
            self._clearance_step = steps
        self.stats["published"] += 1

    def _publish_status(self) -> None:
        loop = self.loop.summary()
        self.loop.reset()
        values = {
            "sim_time_s": self.sim_time_ns * 1e-9,
            **self.stats,
            "obstacles": len(self.obstacles),
            "clearance_m": self.last_clearance,
            "loop_states": loop.states,
            "loop_missed_fraction": loop.missed_fraction,
            "loop_in_period_fraction": loop.in_period_fraction,
            "loop_latency_us_p50": loop.latency_p50 * 1e6,
            "loop_latency_us_p99": loop.latency_p99 * 1e6,
            "loop_latency_us_max": loop.latency_max * 1e6,
        }
        mode = "lock-step" if self.lockstep else "real time"
        self._status_pub.publish(
            diagnostic_array(self, "reldist_sim", self.spec.name, DiagnosticStatus.OK, mode, values)
        )

    def _ns(self, steps: int) -> int:
        return round(steps * 1e9 / self.world.physics_rate)

    # ----------------------------------------------------------------- parameters
    def _changes(self, params: list[Parameter]) -> dict[str, Any]:
        return {p.name: p.value for p in params if p.name in SIM and p.name != "robot"}

    def _on_set_parameters(self, params: list[Parameter]) -> SetParametersResult:
        """Validate a set-parameters request against the table (read-only ones refused)."""
        try:
            check_sim(SIM.changed(self.p, self._changes(params)))
        except (ReldistError, TypeError, ValueError) as exc:
            return SetParametersResult(successful=False, reason=str(exc))
        for p in params:
            if p.name == "robot" and p.value != self.spec.name:
                return SetParametersResult(
                    successful=False, reason="robot is read-only: it cannot change at run time"
                )
        return SetParametersResult(successful=True)

    def _after_set_parameters(self, params: list[Parameter]) -> None:
        """Every runtime parameter takes effect now (the others are read-only)."""
        changes = self._changes(params)
        self.p = SIM.changed(self.p, changes)
        if "obstacle_timeout" in changes:
            self.obstacles.set_timeout(float(self.p["obstacle_timeout"]))
            self._expire_obstacles()


def main(args: list[str] | None = None) -> int:
    """Entry point of ``ros2 run reldist_ros sim``; exit code 2 on a configuration error."""
    return run_node(SimNode, args)


if __name__ == "__main__":
    sys.exit(main())
