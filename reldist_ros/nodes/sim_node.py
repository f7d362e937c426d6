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
publishes less often than the control period), then stops within the acceleration limits (a
drive's controlled stop). An answer whose ramp and extrapolation were over when it came is
late: not executed (counted, sim/status ``late``).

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

The node's parts: the command ramp and the strict limits (:mod:`reldist_ros.sim.drive`), the
claim (:mod:`reldist_ros.nodes.sim_claim`), the obstacle inputs
(:mod:`reldist_ros.nodes.sim_scene`) and the two loops (:mod:`reldist_ros.nodes.sim_modes`).
"""

from __future__ import annotations

import math
import sys
import time
from collections.abc import Callable, Hashable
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
from reldist_ros.core.limits import CommandFault, limit_arrays
from reldist_ros.core.params import SIM, check_sim
from reldist_ros.core.robot import FloatArray
from reldist_ros.core.scene import load_scene
from reldist_ros.nodes.cdr import JointStateCodec
from reldist_ros.nodes.common import (
    PUBLISH_QOS,
    WARN_PERIOD,
    apply_realtime,
    declare_robot,
    declare_table,
    diagnostic_array,
    loop_qos,
    run_node,
    subscribe_stamped,
)
from reldist_ros.nodes.gid_subscription import GidSubscription
from reldist_ros.nodes.inputs import JointStateMapper, header_stamp_ns, markers_stamp_ns
from reldist_ros.nodes.loop_stats import LoopStats
from reldist_ros.nodes.sim_claim import SOURCE_CHECK_PERIOD, CommandClaim
from reldist_ros.nodes.sim_modes import LockStep, RealTime
from reldist_ros.nodes.sim_scene import SceneInput
from reldist_ros.sim.drive import Command, StrictLimits
from reldist_ros.sim.world import World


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
        self.world, q0 = self._make_world()
        self.world.add_scene(load_scene(str(self.p["scene"])))  # a static scene (core/scene.py)
        self.limits = self._drive_limits()
        self.mapper = JointStateMapper(self.spec.joints, self.spec.joints)
        self.period_steps = round(float(self.p["control_period"]) * self.world.physics_rate)
        self.period_ns = self.steps_ns(self.period_steps)
        self._clearance_links = self.world.moving_links if self.p["clearance_links"] == "moving" else None
        self.command = Command(q0, np.zeros(self.world.nv), 0)
        self.scene = SceneInput(
            self.world,
            float(self.p["obstacle_timeout"]),
            str(self.p["world_frame"]),
            lambda: self.sim_time_ns,
            self.get_logger(),
        )
        self._clearance_steps = self.world.physics_rate / float(self.p["clearance_rate"])
        self._clearance_step: int | None = None  # sim step of the last clearance computed
        self.stats = {
            "applied": 0,
            "dropped": 0,
            "stale": 0,
            "late": 0,  # real time: answers whose ramp was over when they came (not executed)
            "timeouts": 0,
            "published": 0,
            "refused_source": 0,  # command_claim: commands from a publisher other than the bound one
            "limit_faults": 0,  # strict_limits: commands refused for breaking a joint limit
        }
        self.loop = LoopStats()  # reset with every sim/status
        self.last_clearance = math.nan  # [m] the value last published on sim/clearance
        self._wall = Clock(clock_type=ClockType.STEADY_TIME)
        self._make_publishers()
        self._subscribe()
        self.add_on_set_parameters_callback(self._on_set_parameters)
        self.add_post_set_parameters_callback(self._after_set_parameters)
        if float(self.p["status_rate"]) > 0:
            self.create_timer(1.0 / float(self.p["status_rate"]), self._publish_status, clock=self._wall)
        # The loop: lock-step publishes its first state now; real time at its first tick.
        self.mode: LockStep | RealTime = LockStep(self) if self.lockstep else RealTime(self)
        self.mode.start()
        self.create_timer(self.mode.timer_period(), self.mode.on_timer, clock=self._wall)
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

    def _make_world(self) -> tuple[World, FloatArray]:
        """The PyBullet world of the robot file at ``initial_positions`` (and those positions)."""
        world = World.from_spec(
            self.spec,
            physics_rate=float(self.p["physics_rate"]),
            position_gain=float(self.p["position_gain"]),
            velocity_gain=float(self.p["velocity_gain"]),
            gravity=bool(self.p["gravity"]),
            gravity_compensation=bool(self.p["gravity_compensation"]),
        )
        q0 = np.asarray(self.p["initial_positions"], dtype=float)
        if q0.shape != (world.nv,) or np.any(q0 < world.q_lower) or np.any(q0 > world.q_upper):
            world.close()
            raise InvalidParameter(
                f"initial_positions={q0.tolist()} must be {world.nv} values inside the joint limits"
            )
        world.reset(q0)
        return world, q0

    def _drive_limits(self) -> StrictLimits:
        """The drive's limits (strict_limits): the URDF's velocities, the robot file's accelerations."""
        try:
            v_max, a_max, _ = limit_arrays(
                self.spec.joint_limits, self.spec.joints, self.world.v_max, f"{self.spec.name} joint_limits"
            )
        except ReldistError:
            self.world.close()
            raise
        return StrictLimits(v_max, a_max)

    def _make_publishers(self) -> None:
        """joint_states, sim/clearance, sim/self_clearance (self_collision groups), sim/status, /clock."""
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

    def _subscribe(self) -> None:
        """obstacles, obstacle_cloud, then joint_commands (with the claim's timer)."""
        # Lock-step: obstacles wait for the sim time of their stamp (the mode's offer). Commands
        # are subscribed last: obstacles that came with a command are stored before it.
        scene = self.scene
        subscribe_stamped(self, MarkerArray, "obstacles", scene.on_markers, markers_stamp_ns, self._offer)
        subscribe_stamped(self, PointCloud2, "obstacle_cloud", scene.on_cloud, header_stamp_ns, self._offer)
        self._commands = GidSubscription(
            self, JointState, "joint_commands", self._on_command_from, loop_qos(self.lockstep)
        )
        self.claim = CommandClaim(
            self,
            self._commands.topic_name,
            self.stats,
            lambda: float(self.p["lockstep_timeout" if self.lockstep else "command_timeout"]),
            lambda: self.limits.restart("a new command source"),
        )
        if self.p["command_claim"]:
            self.create_timer(SOURCE_CHECK_PERIOD, self.claim.check, clock=self._wall)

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
        return self.mode.sim_time_ns()

    # ----------------------------------------------------------------- inputs
    def _on_command_from(self, data: bytes, gid: bytes) -> None:
        """command_claim: a command is taken from the bound publisher only (the first one)."""
        if self.p["command_claim"] and not self.claim.admit(gid):
            return
        self._on_command(data)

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
        self.mode.on_command(q, dq, stamp)

    def refused_by_limits(self, q: FloatArray, dq: FloatArray, stamp: int) -> CommandFault | None:
        """strict_limits: the limit the command breaks (counted, warned of), else None (accepted)."""
        if not self.p["strict_limits"]:
            return None
        measured = self.world.joint_state()
        period = self.period_steps * self.world.dt
        age = max(self.sim_time_ns - stamp, 0) * 1e-9
        fault = self.limits.judge(q, dq, stamp, measured, period, age)
        if fault is None:
            return None
        self.stats["limit_faults"] += 1
        self.get_logger().warning(
            f"joint_commands: {self.spec.joints[fault.joint]} {fault.kind} {fault.value:.4g} exceeds "
            f"{fault.limit:.4g} (strict_limits): refused, holding the measured position "
            f"({self.limits.explain(fault)})",
            throttle_duration_sec=WARN_PERIOD,
        )
        return fault

    def take_waiting_commands(self) -> None:
        """Take the joint_commands waiting in the subscription's queue (before the physics steps)."""
        self._commands.take_waiting()

    def hold_measured(self) -> Command:
        """The fault's hold: the measured position, at rest."""
        q = self.world.joint_state()[0]
        return Command(q, np.zeros_like(q), self.world.steps)

    def _offer(self, stamp: int, apply: Callable[[], None], key: Hashable = None) -> None:
        self.mode.offer(stamp, apply, key)

    # ----------------------------------------------------------------- common
    def step_physics(self, n: int) -> None:
        """Run ``n`` physics steps under :attr:`command`, then expire the obstacles gone."""
        for _ in range(n):
            # The ramp's point at the start of the step with its velocity as feed-forward: the
            # joints end each period where the ramp ends, at its velocity, as a stiff servo
            # would. (Aiming two steps ahead, as before, held the ramp's end with zero velocity
            # over a period's last step: the joints ran at 2/3 of every commanded velocity,
            # measured on both robots, so the arm escaped at 2/3 of the speed the safety
            # layer planned.)
            q, dq = self.command.target(self.world.steps, self.world.dt)
            self.world.set_command(q, dq)
            self.world.step()
        self.scene.expire()

    def publish_state(self) -> None:
        """Publish the state now: /clock (lock-step), joint_states, the clearance when due."""
        stamp_ns = self.mode.state_stamp()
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
            self._publish_clearance(steps)
        self.stats["published"] += 1

    def _publish_clearance(self, steps: int) -> None:
        """sim/clearance and, for robots with self_collision groups, sim/self_clearance."""
        clearance = self.world.clearance(float(self.p["clearance_max_distance"]), self._clearance_links)
        self._clearance_pub.publish(Float64(data=clearance))
        self.last_clearance = clearance
        if self._self_clearance_pub is not None:
            limit = float(self.p["clearance_max_distance"])
            self._self_clearance_pub.publish(
                Float64(data=self.world.self_clearance(self._self_groups, limit))
            )
        self._clearance_step = steps

    def _publish_status(self) -> None:
        loop = self.loop.summary()
        self.loop.reset()
        values = {
            "sim_time_s": self.sim_time_ns * 1e-9,
            **self.stats,
            "obstacles": len(self.scene),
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

    def steps_ns(self, steps: int) -> int:
        """[ns] The time of ``steps`` physics steps."""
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
            self.scene.set_timeout(float(self.p["obstacle_timeout"]))


def main(args: list[str] | None = None) -> int:
    """Entry point of ``ros2 run reldist_ros sim``; exit code 2 on a configuration error."""
    return run_node(SimNode, args)


if __name__ == "__main__":
    sys.exit(main())
