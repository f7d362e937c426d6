"""The controller node: targets and obstacles in, joint commands out (thin glue on the core).

Subscribes ``joint_states``, one PoseStamped topic per target of the robot file (``target``
by default), ``obstacles`` (MarkerArray of spheres, keyed by (ns, id)) and ``obstacle_cloud``
(PointCloud2 with x, y, z, radius: the whole current set of a perception pipeline's spheres,
for big scenes; keyed ("cloud", index)); publishes joint
commands (``joint_commands`` as sensor_msgs/JointState, or a JointTrajectory /
Float64MultiArray for a ros2_control robot), ``reldist/status`` (DiagnosticArray) and
``reldist/markers`` (the edges as lines, coloured as in the paper's Fig. 5).

Callbacks only validate and store the latest inputs; each tick runs one
:meth:`~reldist_ros.core.controller.Controller.step`. Timing:

* wall time (``use_sim_time`` false): each joint state is answered once, at most at ``rate``
  Hz: at once when it arrives, or, if it came less than 0.9 periods after the previous tick,
  by the control timer. That timer runs at ``rate`` only while no state drives the loop: each
  state-driven tick pushes it back by 1.5 periods, so a steady state stream costs no timer
  wake-ups. A tick never re-answers an old state; without states the timer ticks to hold;
* sim time (``use_sim_time`` true): a tick runs when a joint state arrives whose stamp is one
  period past the state of the previous tick, so with the lock-step simulator every state is
  answered exactly once, whatever the machine load. The command's header stamp is the stamp
  of the state it answers.

No joint state for ``state_timeout`` seconds: the node holds (commands the last measured
position at zero velocity) and says so, and resumes when states come back. Obstacles expire
after their marker lifetime or when not refreshed for ``obstacle_timeout`` seconds.
"""

from __future__ import annotations

import math
import sys
import time
from collections import deque
from collections.abc import Callable, Hashable
from typing import Any

import numpy as np
from builtin_interfaces.msg import Duration
from diagnostic_msgs.msg import DiagnosticArray, DiagnosticStatus
from geometry_msgs.msg import Point, PoseStamped
from rcl_interfaces.msg import SetParametersResult
from rclpy.node import Node
from rclpy.parameter import Parameter
from rclpy.qos import QoSProfile
from sensor_msgs.msg import JointState, PointCloud2
from std_msgs.msg import ColorRGBA, Float64MultiArray
from trajectory_msgs.msg import JointTrajectory, JointTrajectoryPoint
from visualization_msgs.msg import Marker, MarkerArray

from reldist_ros.core.controller import CORE_DEFAULTS, StepResult, controller_params, make_controller
from reldist_ros.core.exceptions import ConfigError, InvalidInput, InvalidParameter, ReldistError
from reldist_ros.core.robot import RobotModel
from reldist_ros.core.space import validate_obstacle_params
from reldist_ros.nodes.cdr import JointStateCodec
from reldist_ros.nodes.common import (
    declare_robot,
    declare_section,
    diagnostic_array,
    parameter_value,
    run_node,
    subscribe_stamped,
)
from reldist_ros.nodes.inputs import (
    CLOUD_NS,
    JointStateMapper,
    ObstacleUpdate,
    StampedInbox,
    cloud_to_spheres,
    header_stamp_ns,
    markers_stamp_ns,
    markers_to_updates,
    pose_to_arrays,
)

DEFAULTS: dict[str, Any] = {
    **CORE_DEFAULTS,  # gains and obstacle-edge parameters of the core (see core/controller.py)
    "rate": 500.0,  # [Hz] control rate
    "obstacle_timeout": 1.0,  # [s] 0 = obstacles never time out
    "state_timeout": 0.1,  # [s]
    "world_frame": "world",
    "command_type": "joint_state",  # joint_state | trajectory | float64_array
    "command_topic": "joint_commands",
    "status_rate": 10.0,  # [Hz]
    "markers_rate": 10.0,  # [Hz] 0 = off
    "max_markers": 1000,
}
RUNTIME = {
    "gain",
    "damping",
    "velocity_scale",
    "limit_margin",
    "limit_weight",
    "rest_gain",
    "rate",
    "status_rate",
    "markers_rate",
    "state_timeout",
    "obstacle_timeout",
    "w_safe",
    "obstacle_k",
    "obstacle_influence",
    "obstacle_lookahead",
    "max_markers",
}
COMMAND_TYPES = {"joint_state": JointState, "trajectory": JointTrajectory, "float64_array": Float64MultiArray}
WARN_PERIOD = 1.0  # [s] throttle of repeated warnings
TIME_RESET_NS = 500_000_000  # joint_states this far back in time mean a restarted driver
EXTRAPOLATE_NS = 100_000_000  # move a moving target on by its velocity for at most this long
TARGET_STILL_NS = 250_000_000  # a target not updated for this long is taken as standing still
MAX_TARGET_SPEED = 3.0  # [m/s] faster "motion" between two messages is a jump, not a velocity
MAX_TARGET_RATE = 10.0  # [rad/s]
EXPIRY_PERIOD_NS = 50_000_000  # obstacle expiry and stale-target checks

COLOURS = {  # Fig. 5: link grey, obstacle red, goal green
    "link": ColorRGBA(r=0.6, g=0.6, b=0.6, a=0.8),
    "goal": ColorRGBA(r=0.1, g=0.8, b=0.1, a=1.0),
    "obstacle": ColorRGBA(r=0.9, g=0.1, b=0.1, a=0.9),
    "sphere": ColorRGBA(r=0.9, g=0.4, b=0.1, a=0.5),
}


class ControllerNode(Node):
    """Relative-distance-space controller for one robot."""

    def __init__(self, **kwargs: Any) -> None:
        """Load the robot file, declare parameters, wire topics; raises ReldistError if misconfigured."""
        super().__init__("reldist_controller", **kwargs)
        self.spec = declare_robot(self)
        self.p = declare_section(self, DEFAULTS, self.spec.controller)
        if self.p["command_type"] not in COMMAND_TYPES:
            raise ConfigError(
                f"command_type {self.p['command_type']!r} is not one of {sorted(COMMAND_TYPES)}"
            )
        self._check_rates(self.p)
        self.model = RobotModel(self.spec)
        self.ctrl = make_controller(self.model, self.p)
        self.space = self.ctrl.space
        self.mapper = JointStateMapper(self.model.joint_names, self.model.urdf_joint_names)
        self.tip_goal = self.space.goal_index(self.spec.report.tip_goal) if self.spec.goals else None

        self._sim_time = bool(self.get_parameter("use_sim_time").value)
        self._q: np.ndarray | None = None
        self._state_stamp_ns = -1
        self._state_received_ns = 0
        self._last_tick_stamp_ns: int | None = None
        self._targets_seen: set[str] = set()
        self._target_last: dict[str, tuple[int, np.ndarray, np.ndarray]] = {}  # name -> (t_ns, p, R)
        self._target_received: dict[str, int] = {}  # name -> node-clock ns
        self._target_moving: set[str] = set()
        self._target_velocity: dict[str, tuple[np.ndarray, np.ndarray]] = {}
        self._obstacle_seen: dict[Any, tuple[int, float, np.ndarray]] = {}  # key -> (t_ns, lifetime, centre)
        self._holding = False
        self._waiting_said = False
        self._last: StepResult | None = None
        self._tick_times: deque[int] = deque(maxlen=2000)  # node-clock ns of recent ticks
        self._step_times: deque[float] = deque(maxlen=2000)  # [s]
        self._latencies: deque[float] = deque(maxlen=2000)  # [s] state received -> command published
        self._state_rx_perf = 0.0
        self._last_tick_perf = 0.0
        self._next_expiry_ns = 0  # sim time: the state stamp of the next expiry check
        self._state_seq = 0  # joint states accepted
        self._ticked_seq = 0  # the state the last tick answered

        qos = QoSProfile(depth=10)
        self._codec = JointStateCodec(self.model.joint_names)
        self._inbox = StampedInbox()  # sim time: inputs wait for the state of their stamp
        for t in self.spec.targets:
            subscribe_stamped(
                self,
                PoseStamped,
                t.topic,
                lambda msg, name=t.name: self._on_target(name, msg),
                header_stamp_ns,
                self._offer,
            )
        subscribe_stamped(self, MarkerArray, "obstacles", self._on_obstacles, markers_stamp_ns, self._offer)
        subscribe_stamped(self, PointCloud2, "obstacle_cloud", self._on_cloud, header_stamp_ns, self._offer)
        # Created last: the executors take ready messages in creation order, so an input that
        # came with a state is stored before that state's tick.
        self.create_subscription(JointState, "joint_states", self._on_joint_state, qos, raw=True)
        self._cmd_pub = self.create_publisher(
            COMMAND_TYPES[self.p["command_type"]], self.p["command_topic"], qos
        )
        self._status_pub = self.create_publisher(DiagnosticArray, "reldist/status", qos)
        self._markers_pub = self.create_publisher(MarkerArray, "reldist/markers", qos)
        self._my_timers: dict[str, Any] = {}
        self._make_timers()
        self.add_on_set_parameters_callback(self._on_set_parameters)
        self.get_logger().info(
            f"robot {self.spec.name}: {self.model.nv} joints, {self.model.num_points} points, "
            f"{len(self.spec.goals)} goals, rate {self.p['rate']} Hz, "
            f"{'sim time (state-driven ticks)' if self._sim_time else 'wall time'}"
        )

    # ----------------------------------------------------------------- inputs
    def _on_joint_state(self, data: bytes) -> None:
        try:
            msg = self._codec.decode(data)  # CDR bytes: rclpy's message objects cost ~3x more
            q = self.mapper.positions(msg.name, msg.position)
        except InvalidInput as exc:
            self.get_logger().warning(str(exc), throttle_duration_sec=WARN_PERIOD)
            return
        stamp = msg.stamp_ns
        if stamp < self._state_stamp_ns:
            if self._state_stamp_ns - stamp < TIME_RESET_NS:
                self.get_logger().warning(
                    f"joint_states: stamp went backwards ({stamp} ns < {self._state_stamp_ns} ns); dropped",
                    throttle_duration_sec=WARN_PERIOD,
                )
                return
            # Far back: the hardware (or the simulator and its clock) restarted. Start over.
            self.get_logger().warning(
                f"joint_states: time jumped back by {(self._state_stamp_ns - stamp) * 1e-9:.2f} s: "
                "the robot driver restarted; starting over from its state"
            )
            self._last_tick_stamp_ns = None
            self._inbox.flush()
        self._q = q
        self._state_seq += 1
        self._state_stamp_ns = stamp
        self._state_received_ns = self.get_clock().now().nanoseconds
        self._state_rx_perf = time.perf_counter()
        if self._sim_time:
            self._inbox.release(stamp)  # the inputs meant for this state, before its tick
            if stamp >= self._next_expiry_ns or stamp < self._next_expiry_ns - EXPIRY_PERIOD_NS:
                self._next_expiry_ns = stamp + EXPIRY_PERIOD_NS  # on the states' time line
                self._expire_obstacles()
            last = self._last_tick_stamp_ns
            if last is None or stamp - last >= self._period_ns - 1000:
                self._tick(from_state=True)
        elif self._state_rx_perf - self._last_tick_perf >= 0.9 * self._period_ns * 1e-9:
            self._tick(from_state=True)  # answer a fresh state at once, at most at `rate`
            watchdog = self._my_timers["control"]
            if watchdog.timer_period_ns != self._watchdog_ns:
                watchdog.timer_period_ns = self._watchdog_ns
            watchdog.reset()  # the states drive the loop: the timer waits 1.5 periods

    def _input_clock_ns(self) -> int:
        """[ns] the time inputs are applied at: in sim time the stamp of the current state.

        Not the node clock: whether ``/clock`` t or ``joint_states`` t reaches the node first
        is up to the scheduler, and an obstacle's finite-difference velocity or an expiry
        must not depend on it.
        """
        if self._sim_time and self._state_stamp_ns >= 0:
            return self._state_stamp_ns
        return self.get_clock().now().nanoseconds

    def _offer(self, stamp: int, apply: Callable[[], None], key: Hashable = None) -> None:
        """Apply an input now (wall time), or in sim time at the state of its stamp."""
        if self._sim_time:
            self._inbox.offer(stamp, self._state_stamp_ns, apply, key)
        else:
            apply()

    def _on_target(self, name: str, msg: PoseStamped) -> None:
        try:
            p, rot = pose_to_arrays(msg, self.p["world_frame"], what=f"target {name!r}")
        except InvalidInput as exc:
            self.get_logger().warning(f"{exc}; dropped", throttle_duration_sec=WARN_PERIOD)
            return
        stamp = header_stamp_ns(msg)
        t_ns = stamp if stamp > 0 else self._input_clock_ns()
        last = self._target_last.get(name)
        if last is not None and stamp > 0 and last[0] == stamp:
            # The same instant again (a publisher repeating itself while the clock stands
            # still): keep the velocity the previous pose gave, do not difference to zero.
            v, w = self._target_velocity[name]
        else:
            v, w = target_velocity(last, (t_ns, p, rot))
        self.space.set_target_pose(name, p, rot, velocity=v, angular_velocity=w)
        self._target_last[name] = (t_ns, p, rot)
        self._target_velocity[name] = (v, w)
        self._target_received[name] = self._input_clock_ns()
        if v.any() or w.any():
            self._target_moving.add(name)
        self._targets_seen.add(name)

    def _extrapolate_targets(self) -> None:
        """Move each moving target on from its last message to now (at most EXTRAPOLATE_NS).

        Targets come at their publisher's rate and a little late; between two messages the
        goal would stand still and then jump, a lag of half a message period on average.
        """
        now = self._input_clock_ns()
        for name in self._target_moving:
            t_ns, p, rot = self._target_last[name]
            ahead = now - t_ns
            if 0 < ahead <= EXTRAPOLATE_NS:
                v, w = self._target_velocity[name]
                self.space.set_target_pose(name, p + v * (ahead * 1e-9), rot, velocity=v, angular_velocity=w)

    def _stop_stale_targets(self) -> None:
        """A target that stopped being published stopped moving: drop its velocity."""
        now = self._input_clock_ns()
        for name, received in self._target_received.items():
            if now - received > TARGET_STILL_NS and name in self._target_moving:
                _, p, rot = self._target_last[name]
                self.space.set_target_pose(name, p, rot)
                self._target_moving.discard(name)

    def _on_obstacles(self, msg: MarkerArray) -> None:
        updates, errors = markers_to_updates(msg, self.p["world_frame"], int(self.p["max_markers"]))
        for e in errors[:3]:
            self.get_logger().warning(e, throttle_duration_sec=WARN_PERIOD)
        now = self._input_clock_ns()
        batch: list[ObstacleUpdate] = []
        for u in updates:
            if u.action == "upsert":
                batch.append(u)
                continue
            self._upsert_obstacles(batch, now)
            batch = []
            if u.action == "clear":
                self.space.obstacles.clear()
                self._obstacle_seen.clear()
            else:
                if not self.space.remove_obstacle(u.key):
                    self.get_logger().warning(
                        f"obstacles: DELETE of unknown marker {u.key}; ignored",
                        throttle_duration_sec=WARN_PERIOD,
                    )
                self._obstacle_seen.pop(u.key, None)
        self._upsert_obstacles(batch, now)

    def _on_cloud(self, msg: PointCloud2) -> None:
        """A cloud is the whole current set of ("cloud", point index) spheres: absent ones leave.

        It replaces the space's cloud block in one go (ObstacleSet.set_cloud, no Python work per
        sphere but its expiry time); velocities by finite differences from the previous cloud.
        """
        try:
            index, centres, radii = cloud_to_spheres(msg, self.p["world_frame"])
        except InvalidInput as exc:
            self.get_logger().warning(str(exc), throttle_duration_sec=WARN_PERIOD)
            return
        dropped = int(msg.width) * int(msg.height) - index.shape[0]
        if dropped:
            self.get_logger().warning(
                f"obstacle_cloud: {dropped} points with bad values dropped", throttle_duration_sec=WARN_PERIOD
            )
        now = self._input_clock_ns()
        obstacles = self.space.obstacles
        velocities = np.zeros_like(centres)
        before = obstacles.cloud_stamp
        if before is not None and now - before > 1_000_000:  # > 1 ms apart, as in _upsert
            present, previous = obstacles.cloud_centres(index)
            velocities[present] = (centres[present] - previous) / ((now - before) * 1e-9)
        try:
            left = obstacles.set_cloud(CLOUD_NS, index, centres, radii, self.space.w_safe, velocities, now)
        except InvalidInput as exc:
            self.get_logger().warning(str(exc), throttle_duration_sec=WARN_PERIOD)
            return
        seen = self._obstacle_seen
        for i in left.tolist():
            seen.pop((CLOUD_NS, i), None)
        # One shared entry (expiry only): the cloud's previous centres are in the space's cloud block.
        seen.update(dict.fromkeys([(CLOUD_NS, i) for i in index.tolist()], (now, 0.0, None)))

    def _upsert_obstacles(self, batch: list[ObstacleUpdate], now: int) -> None:
        """Add or move a batch of marker obstacles."""
        if batch:
            self._upsert(
                [u.key for u in batch],
                np.array([u.centre for u in batch]),
                np.array([u.radius for u in batch]),
                [u.lifetime for u in batch],
                now,
            )

    def _upsert(
        self, keys: list[Hashable], centres: np.ndarray, radii: np.ndarray, lifetimes: list[float], now: int
    ) -> None:
        """Add or move obstacle vertices (n, 3) at once, with finite-difference velocities."""
        seen = [(i, self._obstacle_seen.get(k)) for i, k in enumerate(keys)]
        # > 1 ms apart; a cloud sphere's entry has no centre (it is in the space's cloud block)
        before = [(i, x) for i, x in seen if x is not None and x[2] is not None and now - x[0] > 1_000_000]
        velocities = np.zeros_like(centres)
        if before:
            rows = [i for i, _ in before]
            dt = (now - np.array([x[0] for _, x in before], dtype=float)) * 1e-9
            previous = np.array([x[2] for _, x in before])
            velocities[rows] = (centres[rows] - previous) / dt[:, None]
        try:
            self.space.obstacles.upsert_many(keys, centres, radii, self.space.w_safe, velocities)
        except InvalidInput as exc:
            self.get_logger().warning(str(exc), throttle_duration_sec=WARN_PERIOD)
            return
        self._obstacle_seen.update(
            (key, (now, lifetime, c)) for key, lifetime, c in zip(keys, lifetimes, centres, strict=True)
        )

    # ----------------------------------------------------------------- control
    def _on_timer(self) -> None:
        if not self._sim_time:
            timer = self._my_timers["control"]
            if timer.timer_period_ns != self._period_ns:
                timer.timer_period_ns = self._period_ns  # no state drives the loop: tick at `rate`
            if self._state_seq != self._ticked_seq:
                self._tick(from_state=True)  # a state that came too early after the last tick
            elif self._q is None or self._stale():
                self._tick()  # waiting (says so once) or holding
        elif self._q is not None and self._ready() and self._stale():
            self._hold()  # sim time that runs while the states stopped

    def _ready(self) -> bool:
        missing = [t.name for t in self.spec.targets if t.name not in self._targets_seen]
        if self._q is None or missing:
            if not self._waiting_said:
                what = (["joint_states"] if self._q is None else []) + [f"target {m!r}" for m in missing]
                self.get_logger().info(f"waiting for {', '.join(what)}; publishing nothing until then")
                self._waiting_said = True
            return False
        return True

    def _stale(self) -> bool:
        age = (self.get_clock().now().nanoseconds - self._state_received_ns) * 1e-9
        return age > float(self.p["state_timeout"])

    def _tick(self, from_state: bool = False) -> None:
        self._last_tick_perf = time.perf_counter()
        if not self._ready():
            return
        if self._stale():
            self._hold()
            return
        if self._holding:
            self.get_logger().info("joint_states are back: resuming")
            self._holding = False
        assert self._q is not None
        self._extrapolate_targets()
        try:
            r = self.ctrl.step(self._q, 1.0 / float(self.p["rate"]))
        except ReldistError as exc:
            self.get_logger().error(f"step failed: {exc}; holding", throttle_duration_sec=WARN_PERIOD)
            self._publish_command(self._q, np.zeros(self.model.nv))
            return
        if r.fault:
            self.get_logger().error(
                f"controller fault: {r.fault}; zero velocity", throttle_duration_sec=WARN_PERIOD
            )
        self._last = r
        self._last_tick_stamp_ns = self._state_stamp_ns
        self._ticked_seq = self._state_seq
        self._tick_times.append(self.get_clock().now().nanoseconds)
        self._step_times.append(r.compute_time)
        self._publish_command(r.q_cmd, r.dq)
        if from_state:
            self._latencies.append(time.perf_counter() - self._state_rx_perf)

    def _hold(self) -> None:
        assert self._q is not None
        if not self._holding:
            self.get_logger().warning(
                f"no joint_states for more than {self.p['state_timeout']} s: "
                "holding the last measured position"
            )
            self._holding = True
        self._publish_command(self._q, np.zeros(self.model.nv))

    def _publish_command(self, q_cmd: np.ndarray, dq: np.ndarray) -> None:
        if not (np.all(np.isfinite(q_cmd)) and np.all(np.isfinite(dq))):  # the core never does this
            self.get_logger().error(
                "refusing to publish a non-finite command", throttle_duration_sec=WARN_PERIOD
            )
            return
        q_cmd = np.clip(q_cmd, self.model.q_lower, self.model.q_upper)
        stamp_ns = max(self._state_stamp_ns, 0)
        kind = self.p["command_type"]
        msg: Any
        if kind == "joint_state":
            msg = self._codec.encode(stamp_ns, q_cmd, dq)  # a JointState's CDR bytes
        elif kind == "trajectory":
            msg = JointTrajectory()
            msg.header.stamp.sec, msg.header.stamp.nanosec = divmod(stamp_ns, 1_000_000_000)
            msg.joint_names = list(self.model.joint_names)
            period_ns = self._period_ns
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
        self._cmd_pub.publish(msg)

    # ----------------------------------------------------------------- housekeeping
    def _expire_obstacles(self) -> None:
        self._stop_stale_targets()
        now = self._input_clock_ns()
        timeout = float(self.p["obstacle_timeout"])
        for key, (t_ns, lifetime, centre) in list(self._obstacle_seen.items()):
            age = (now - t_ns) * 1e-9
            if age < -TIME_RESET_NS * 1e-9:  # the clock jumped back (sim restarted): age from now
                self._obstacle_seen[key] = (now, lifetime, centre)
                continue
            if (lifetime > 0 and age > lifetime) or (timeout > 0 and age > timeout):
                self.space.remove_obstacle(key)
                del self._obstacle_seen[key]
                self.get_logger().info(f"obstacle {key} expired after {age:.2f} s without an update")

    def _publish_status(self) -> None:
        r = self._last
        if r is None:
            level, message = DiagnosticStatus.WARN, "waiting for joint_states and targets"
        elif self._holding:
            level, message = DiagnosticStatus.WARN, "holding: joint_states are stale"
        elif r.fault:
            level, message = DiagnosticStatus.ERROR, r.fault
        else:
            level, message = DiagnosticStatus.OK, "tracking"
        values: dict[str, Any] = {"obstacles": len(self.space.obstacles), "holding": self._holding}
        if r is not None:
            ev = r.evaluation
            values.update(
                cost=ev.cost,
                vertices=self.model.num_points + len(self.spec.goals) + len(self.space.obstacles),
                edges_link=ev.count("link"),
                edges_goal=ev.count("goal"),
                edges_obstacle=ev.count("obstacle"),
                goal_error_m=float(ev.goal_distances[self.tip_goal])
                if self.tip_goal is not None
                else math.nan,
                min_obstacle_distance_m=ev.min_obstacle_distance,
                velocity_scaling=r.velocity_scaling,
                clamped_joints=r.clamped_joints,
            )
            for name, d in zip(self.space.goal_names, ev.goal_distances, strict=True):
                values[f"goal_error_m/{name}"] = float(d)
            for name, v in zip(self.space.goal_names, self.space.goal_velocities, strict=True):
                values[f"goal_speed_mps/{name}"] = float(np.linalg.norm(v))
        if self._step_times:
            steps = np.array(self._step_times)
            values["step_time_us"] = float(np.mean(steps) * 1e6)
            values["step_time_us_max"] = float(np.max(steps) * 1e6)
        if self._latencies:
            lat = np.array(self._latencies) * 1e6
            values["latency_us_p50"] = float(np.percentile(lat, 50))
            values["latency_us_p99"] = float(np.percentile(lat, 99))
        if len(self._tick_times) > 1:
            span = (self._tick_times[-1] - self._tick_times[0]) * 1e-9
            values["loop_rate_hz"] = (len(self._tick_times) - 1) / span if span > 0 else math.nan
        self._status_pub.publish(
            diagnostic_array(self, "reldist_controller", self.spec.name, level, message, values)
        )

    def _publish_markers(self) -> None:
        r = self._last
        if r is None:
            return
        stamp = self.get_clock().now().to_msg()
        frame = self.p["world_frame"]
        pos = r.state.positions
        ev = r.evaluation
        lines = {"link": [], "goal": [], "obstacle": []}
        for a, b in zip(self.space.links.a, self.space.links.b, strict=True):
            lines["link"] += [pos[a], pos[b]]
        goal_pos = np.where(
            (self.space.goals.attach >= 0)[:, None],
            pos[np.maximum(self.space.goals.attach, 0)],
            self.space.world_goals,
        )
        for j, g in zip(self.space.goals.point, goal_pos, strict=True):
            lines["goal"] += [pos[j], g]
        # What this evaluation saw: obstacles may have come and gone since.
        centres = ev.obstacle_centres if ev.obstacle_centres is not None else np.zeros((0, 3))
        radii = self.space.obstacles.arrays()[1][: centres.shape[0]]
        _, jj, ee = ev.obstacle_pairs()
        for j, e in zip(jj, ee, strict=True):
            lines["obstacle"] += [pos[j], centres[e]]
        out = MarkerArray()
        for i, (kind, pts) in enumerate(lines.items()):
            m = Marker(ns=f"edges_{kind}", id=i, type=Marker.LINE_LIST, action=Marker.ADD)
            m.header.frame_id, m.header.stamp = frame, stamp
            m.pose.orientation.w = 1.0
            m.scale.x = 0.004
            m.color = COLOURS[kind]
            m.points = [Point(x=float(p[0]), y=float(p[1]), z=float(p[2])) for p in pts]
            out.markers.append(m)
        spheres = Marker(ns="obstacles", id=10, type=Marker.SPHERE_LIST, action=Marker.ADD)
        spheres.header.frame_id, spheres.header.stamp = frame, stamp
        spheres.pose.orientation.w = 1.0
        # SPHERE_LIST has one scale: use the mean diameter (the exact spheres are in `obstacles`).
        d = float(2 * np.mean(radii)) if radii.size else 0.1
        spheres.scale.x = spheres.scale.y = spheres.scale.z = d
        spheres.color = COLOURS["sphere"]
        spheres.points = [Point(x=float(c[0]), y=float(c[1]), z=float(c[2])) for c in centres]
        out.markers.append(spheres)
        self._markers_pub.publish(out)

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
            "status": self.create_timer(
                1.0 / float(self.p["status_rate"]), self._guarded(self._publish_status)
            ),
        }
        if not self._sim_time:  # in sim time the states' stamps drive the expiry (deterministic)
            self._my_timers["expiry"] = self.create_timer(EXPIRY_PERIOD_NS * 1e-9, self._expire_obstacles)
        if float(self.p["markers_rate"]) > 0:
            self._my_timers["markers"] = self.create_timer(
                1.0 / float(self.p["markers_rate"]), self._guarded(self._publish_markers)
            )

    def _guarded(self, publish: Callable[[], None]) -> Callable[[], None]:
        """A diagnostics publisher that logs its failure instead of taking the controller down."""

        def run() -> None:
            try:
                publish()
            except Exception as exc:
                self.get_logger().error(
                    f"{publish.__name__} failed: {type(exc).__name__}: {exc}",
                    throttle_duration_sec=WARN_PERIOD,
                )

        return run

    @staticmethod
    def _check_rates(p: dict[str, Any]) -> None:
        for name in ("rate", "status_rate"):
            v = p[name]
            if not (isinstance(v, int | float) and math.isfinite(v) and 0 < v <= 10_000):
                raise InvalidParameter(f"{name}={v!r} must be in (0, 10000] Hz")
        for name in ("markers_rate", "state_timeout", "obstacle_timeout"):
            v = p[name]
            if not (isinstance(v, int | float) and math.isfinite(v) and v >= 0):
                raise InvalidParameter(f"{name}={v!r} must be >= 0")
        if p["state_timeout"] <= 0:
            raise InvalidParameter(f"state_timeout={p['state_timeout']!r} must be > 0")
        if not (isinstance(p["max_markers"], int) and p["max_markers"] > 0):
            raise InvalidParameter(f"max_markers={p['max_markers']!r} must be a positive integer")

    def _on_set_parameters(self, params: list[Parameter]) -> SetParametersResult:
        new = dict(self.p)
        for prm in params:
            if prm.name in ("use_sim_time", "robot"):
                if prm.name == "robot" and self.p and prm.value != self.spec.name:
                    return SetParametersResult(successful=False, reason="robot cannot change at run time")
                continue
            if prm.name not in DEFAULTS:
                continue
            if prm.name not in RUNTIME:
                return SetParametersResult(successful=False, reason=f"{prm.name} cannot change at run time")
            new[prm.name] = parameter_value(params, prm.name, None)
        if new == self.p:
            return SetParametersResult(successful=True)
        try:
            self._check_rates(new)
            ctrl_params = controller_params(new)
            obstacle_params = [
                float(new[k]) for k in ("obstacle_k", "obstacle_influence", "obstacle_lookahead", "w_safe")
            ]
            validate_obstacle_params(*obstacle_params)
        except (ReldistError, TypeError, ValueError) as exc:
            return SetParametersResult(successful=False, reason=str(exc))
        rates_changed = any(new[k] != self.p[k] for k in ("rate", "status_rate", "markers_rate"))
        self.p = new
        self.ctrl.set_params(ctrl_params)
        self.space.set_obstacle_params(*obstacle_params)
        if rates_changed:
            self._make_timers()
        return SetParametersResult(successful=True)


def target_velocity(
    before: tuple[int, np.ndarray, np.ndarray] | None, now: tuple[int, np.ndarray, np.ndarray]
) -> tuple[np.ndarray, np.ndarray]:
    """Linear [m/s] and angular [rad/s] velocity between two stamped poses (t_ns, p, R).

    Zero when there is no earlier pose, the stamps are too close or too far apart, or the
    implied speed is beyond what a tracked object does (a jump).
    """
    zero = np.zeros(3)
    if before is None:
        return zero, zero
    dt = (now[0] - before[0]) * 1e-9
    if not 1e-3 < dt <= 0.5:
        return zero, zero
    v = (now[1] - before[1]) / dt
    r_rel = now[2] @ before[2].T
    w = 0.5 * np.array([r_rel[2, 1] - r_rel[1, 2], r_rel[0, 2] - r_rel[2, 0], r_rel[1, 0] - r_rel[0, 1]]) / dt
    if np.linalg.norm(v) > MAX_TARGET_SPEED or np.linalg.norm(w) > MAX_TARGET_RATE:
        return zero, zero
    return v, w


def main(args: list[str] | None = None) -> int:
    """Entry point of the ``controller`` executable."""
    return run_node(ControllerNode, args)


if __name__ == "__main__":
    sys.exit(main())
