"""The parameter table: every node parameter once, with its default, unit, range and contract.

One :class:`Param` per parameter: name, default, unit, valid range (or choices), whether it
may change at run time, and a description. The nodes declare exactly these (with a ROS
``ParameterDescriptor`` built from them, see ``reldist_ros.nodes.common.declare_table``), the
session and the core validate with :meth:`Param.check`, and ``config/<robot>.yaml`` (a ROS
parameter file) gives per-robot defaults. A value that passes :meth:`Param.check` is safe to
use: no combination of valid values can produce a non-finite step.

Runtime parameters take effect when set; all others are ``read_only`` (a ROS client that
tries to set one is refused with the reason).
"""

from __future__ import annotations

import copy
import math
from collections.abc import Iterable, Mapping
from dataclasses import dataclass
from typing import Any

from reldist_ros.core.exceptions import InvalidParameter

Value = bool | int | float | str | list[float] | list[int] | list[str]


@dataclass(frozen=True)
class Param:
    """One parameter's contract.

    ``low`` / ``high`` bound numbers (inclusive unless ``low_open`` / ``high_open``), ``choices``
    the allowed strings. Integers and floats are told apart by the type of ``default``.
    """

    name: str
    default: Value
    description: str
    unit: str = ""
    low: float | None = None
    high: float | None = None
    low_open: bool = False
    high_open: bool = False
    choices: tuple[str, ...] | None = None
    runtime: bool = False
    items: str = "float"  # the element type of a list parameter: "float", "int" or "str"

    def check(self, value: Any) -> Value:
        """``value`` coerced to the parameter's type, or InvalidParameter naming what is wrong."""
        d = self.default
        if isinstance(d, bool):
            if not isinstance(value, bool):
                raise InvalidParameter(f"{self.name}={value!r} must be true or false")
            return value
        if isinstance(d, str):
            if not isinstance(value, str):
                raise InvalidParameter(f"{self.name}={value!r} must be a string")
            if self.choices is not None and value not in self.choices:
                raise InvalidParameter(f"{self.name}={value!r} must be one of {list(self.choices)}")
            return value
        if isinstance(d, list):
            if self.items == "str":
                if not isinstance(value, list | tuple) or not all(isinstance(x, str) for x in value):
                    raise InvalidParameter(f"{self.name}={value!r} must be a list of strings")
                return [str(x) for x in value]
            if self.items == "int":
                if not isinstance(value, list | tuple) or not all(
                    isinstance(x, int) and not isinstance(x, bool) for x in value
                ):
                    raise InvalidParameter(f"{self.name}={value!r} must be a list of integers")
                for x in value:
                    self._check_range(x, value)
                return [int(x) for x in value]
            if not isinstance(value, list | tuple) or not all(_is_number(x) for x in value):
                raise InvalidParameter(f"{self.name}={value!r} must be a list of numbers")
            numbers = [float(x) for x in value]
            for x in numbers:
                self._check_range(x, value)
            return numbers
        if isinstance(d, int):
            if isinstance(value, bool) or not isinstance(value, int):
                raise InvalidParameter(f"{self.name}={value!r} must be an integer")
            self._check_range(value, value)
            return value
        if not _is_number(value):
            raise InvalidParameter(f"{self.name}={value!r} must be a number")
        x = float(value)
        self._check_range(x, value)
        return x

    def _check_range(self, x: float, shown: Any) -> None:
        ok = math.isfinite(x)
        if ok and self.low is not None:
            ok = x > self.low if self.low_open else x >= self.low
        if ok and self.high is not None:
            ok = x < self.high if self.high_open else x <= self.high
        if not ok:
            raise InvalidParameter(
                f"{self.name}={shown!r} {self.unit_text}is out of range: must be {self.range_text}"
            )

    @property
    def unit_text(self) -> str:
        """``[unit] `` or nothing."""
        return f"[{self.unit}] " if self.unit else ""

    @property
    def range_text(self) -> str:
        """The valid range in words, e.g. ``in (0, 1]``."""
        if self.choices is not None:
            return f"one of {list(self.choices)}"
        if self.low is None and self.high is None:
            return "finite"
        lo = "-inf" if self.low is None else f"{self.low:g}"
        hi = "inf" if self.high is None else f"{self.high:g}"
        left = "(" if self.low_open or self.low is None else "["
        right = ")" if self.high_open or self.high is None else "]"
        return f"in {left}{lo}, {hi}{right}"

    @property
    def doc(self) -> str:
        """The description with unit, range and mutability: what ``ros2 param describe`` shows."""
        parts = [self.description]
        if self.unit:
            parts.append(f"Unit: {self.unit}.")
        if self.choices is not None or self.low is not None or self.high is not None:
            parts.append(f"Valid: {self.range_text}.")
        parts.append("Changeable at run time." if self.runtime else "Read-only after start.")
        return " ".join(parts)


def _is_number(v: Any) -> bool:
    return isinstance(v, int | float) and not isinstance(v, bool)


class ParamTable(Mapping[str, Param]):
    """An ordered, read-only set of :class:`Param` by name."""

    def __init__(self, params: Iterable[Param]) -> None:
        """The table of ``params`` (names must be unique)."""
        self._params: dict[str, Param] = {}
        for p in params:
            if p.name in self._params:
                raise ValueError(f"parameter {p.name!r} defined twice")
            self._params[p.name] = p

    def __getitem__(self, name: str) -> Param:
        """The parameter ``name``."""
        return self._params[name]

    def __iter__(self):  # type: ignore[no-untyped-def]
        """Names in table order."""
        return iter(self._params)

    def __len__(self) -> int:
        """Number of parameters."""
        return len(self._params)

    def number(self, name: str) -> float:
        """The default of the numeric parameter ``name``."""
        d = self._params[name].default
        if isinstance(d, bool) or not isinstance(d, int | float):
            raise TypeError(f"parameter {name!r} is not a number")
        return float(d)

    def defaults(self) -> dict[str, Value]:
        """Every parameter at its default."""
        return {n: _copy(p.default) for n, p in self._params.items()}

    def resolve(self, *layers: Mapping[str, Any], where: str = "parameters") -> dict[str, Any]:
        """Defaults, replaced layer by layer (later wins), each value checked.

        Raises InvalidParameter naming an unknown key (with the known ones) or a bad value.
        """
        values = self.defaults()
        for layer in layers:
            unknown = sorted(set(layer) - set(self._params))
            if unknown:
                raise InvalidParameter(
                    f"{where}: unknown parameters {unknown}; known: {sorted(self._params)}"
                )
            for name, value in layer.items():
                values[name] = self._params[name].check(value)
        return values

    def changed(self, current: Mapping[str, Any], changes: Mapping[str, Any]) -> dict[str, Any]:
        """``current`` with ``changes`` applied, each checked (a set-parameters request).

        Raises InvalidParameter for an unknown name, a bad value, or a read-only parameter
        "changed" to anything but its current value.
        """
        new = dict(current)
        for name, value in changes.items():
            if name not in self._params:
                raise InvalidParameter(f"unknown parameter {name!r}")
            p = self._params[name]
            checked = p.check(value)
            if not p.runtime and checked != current[name]:
                raise InvalidParameter(f"{name} is read-only: it cannot change at run time")
            new[name] = checked
        return new


def _copy(v: Value) -> Value:
    return copy.copy(v)


# --- The controller -----------------------------------------------------------------------
# fmt: off
# The core's gains: ControllerParams and RelativeDistanceSpace take these (core/controller.py).
CORE = ParamTable([
    Param("gain", 20.0, "Gain of the step on the relative-distance error Phi* - Phi.",
          "1/s", 0.0, 1000.0, low_open=True, runtime=True),
    Param("damping", 0.02, "Damping lambda of the damped least-squares step (> 0: with fewer task rows "
          "than joints J^T J is singular).", "", 0.001, 10.0, runtime=True),
    Param("velocity_scale", 1.0, "Fraction of the URDF joint velocity limits the controller may use.",
          "", 0.0, 1.0, low_open=True, runtime=True),
    Param("acceleration_scale", 1.0, "Fraction of the robot file's joint acceleration limits the commands "
          "may use (core/limits.py).", "", 0.0, 1.0, low_open=True, runtime=True),
    Param("jerk_scale", 1.0, "Fraction of the robot file's joint jerk limits the commands may use.",
          "", 0.0, 1.0, low_open=True, runtime=True),
    Param("limit_margin", 0.15, "The joint-limit cost (c_rest) acts inside this distance of each limit "
          "(0 = off; the limits themselves are always held).", "rad", 0.0, 1.0, runtime=True),
    Param("limit_weight", 5.0, "Weight of the joint-limit cost (0 = off; the limits are always held).",
          "", 0.0, 1000.0, runtime=True),
    Param("rest_gain", 0.0, "Null-space pull towards the rest posture (the robot file's home); 0 = off.",
          "1/s", 0.0, 100.0, runtime=True),
    Param("trust_ratio", 0.05, "A goal point moves sideways at most this fraction of its distance per step.",
          "", 0.0, 1.0, low_open=True, runtime=True),
    Param("trust_floor", 1e-3, "Distance below which the trust region no longer shrinks.",
          "m", 0.0, 1.0, low_open=True, runtime=True),
    Param("w_safe", 0.5, "phi*_obs and weight of new obstacle edges (Eq. 18); existing ones keep theirs.",
          "", 0.0, 100.0, low_open=True, runtime=True),
    Param("obstacle_k", 20.0, "Growth constant k of the obstacle edges, psi = 1 - exp(-k d) (Eq. 6).",
          "1/m", 0.0, 1000.0, low_open=True, runtime=True),
    Param("obstacle_influence", 0.3, "Obstacle edges are active while the surface distance is below this.",
          "m", 0.0, 10.0, low_open=True, runtime=True),
    Param("obstacle_lookahead", 0.1, "Moving obstacles also count where they will be this far ahead.",
          "s", 0.0, 2.0, runtime=True),
    # The law: how obstacles enter the step (core/controller.py, core/safety/).
    Param("avoidance", "qp", "qp: near pairs are velocity-damper constraints of a QP whose objective is "
          "the task (clearance is never traded for it); cost: obstacle edges in the cost only (the paper); "
          "stop: obstacles ignored, the command scaled to zero by proximity (MoveIt Servo's way); none: "
          "obstacles ignored (`none`, not `off`, which YAML and `-p` read as false).",
          choices=("qp", "cost", "stop", "none"), runtime=True),
    Param("obstacle_distance", "surface", "psi of obstacle edges on the surface distance (centre distance "
          "minus both radii) or on the centre distance (paper-literal).", choices=("surface", "centre"),
          runtime=True),
    Param("feedforward", True, "Cancel the drift of Phi caused by moving targets and obstacles (their "
          "velocities).", runtime=True),
    Param("trust_region", True, "Scale the task correction so that goal points move sideways little per "
          "step (never the avoidance).", runtime=True),
    Param("goal_curvature", True, "The goal edges' curvature across them in the step's Hessian: the goal "
          "point's sideways motion is weighed too, and on its target the step no longer turns with the "
          "undefined edge direction (off: the paper's J^T J).", runtime=True),
    Param("obstacle_cost", False, "qp: keep the obstacle cost edges in the objective too (more distance, "
          "more flinching).", runtime=True),
    Param("safety_distance", 0.02, "qp: the clearance d_s kept between collision spheres and obstacles.",
          "m", 0.0, 1.0, runtime=True),
    Param("safety_influence", 0.12, "qp: pairs closer than d_i are constrained (must exceed "
          "safety_distance).", "m", 0.0, 2.0, low_open=True, runtime=True),
    Param("safety_damper", 10.0, "qp: xi, the rate at which the clearance above d_s may shrink "
          "(d_dot >= -xi (d - d_s)).", "1/s", 0.0, 1000.0, low_open=True, runtime=True),
    Param("safety_speed_time", 0.05, "qp: d_s and d_i grow by this time the approach speed (slow hands "
          "get a small margin, fast ones an early reaction).", "s", 0.0, 2.0, runtime=True),
    Param("safety_ease_time", 0.02, "qp: a pair's bound that relaxes (an obstacle stream's message "
          "corrects its position and velocity, the pair parts) falls to its new value with this time "
          "constant; one that tightens is taken at once. Without it the step swings across the "
          "acceleration box and back at each message of a 30-50 Hz stream (0 = off).",
          "s", 0.0, 1.0, runtime=True),
    Param("stop_distance", 0.02, "stop: the command is zero at or below this clearance.",
          "m", 0.0, 1.0, runtime=True),
    Param("slow_distance", 0.15, "stop: the command is unscaled at or above this clearance (must exceed "
          "stop_distance).", "m", 0.0, 2.0, low_open=True, runtime=True),
])

ROBOT = Param("robot", "lwr", "Robot: a name (robots/<robot>.yaml, or <robot>.yaml in a folder of "
              "RELDIST_ROS_ROBOT_PATH, searched first), a robot file's path (/abs/arm.yaml, ./arm.yaml) or "
              "URI (package://<pkg>/robots/arm.yaml). The parameters of its nodes: config/<robot>.yaml "
              "(shipped), else <stem>.params.yaml beside the robot file.")

JOINT_LIMITS_FILE = Param("joint_limits_file", "", "A MoveIt / ros2_control joint_limits.yaml whose "
                          "max_acceleration, max_jerk (and lower max_velocity) replace the robot file's, "
                          "joint by joint; empty = the robot file's joint_limits.")

# Real-time practice as ros2_control's controller_manager (its cpu_affinity, thread_priority):
# the controller's and the sim's (nodes/common.py apply_realtime).
SCENE = Param("scene", "", "A static scene loaded at start: config/scenes/<name>.yaml by name, or a "
              "YAML file by path; its boxes, cylinders and spheres (world frame) are obstacles that never "
              "expire nor leave with a DELETEALL (reldist/markers shows them). Empty: none.")
REALTIME = (
    Param("cpu_affinity", [], "CPUs the node's process runs on (all its threads, the DDS ones too; "
          "os.sched_setaffinity); empty = any. Not permitted or no such CPU: one warning, the node "
          "runs on.", "", 0, 1023, items="int"),
    Param("thread_priority", 0, "SCHED_FIFO priority of the executor thread and of the DDS threads "
          "the process has when the node starts (os.sched_setscheduler, reset on fork: threads and "
          "processes started later, the planner's, do not inherit it); 0 = off (the normal "
          "scheduler). Not permitted: one warning, the node runs on.",
          "", 0, 99),
)

NODE = ParamTable([
    ROBOT,
    Param("rate", 500.0, "Control rate: at most this many states are answered per second (sim time: the "
          "period the states come at).", "Hz", 0.0, 10000.0, low_open=True, runtime=True),
    Param("state_timeout", 0.1, "No joint_states for this long: hold the last measured position.",
          "s", 0.0, 60.0, low_open=True, runtime=True),
    Param("drive_extrapolation", 0.01, "How long the drive goes on at a command's velocity past its period "
          "when the next command is late, before it stops by itself (the sim's command_extrapolation; a "
          "driver that holds each command until the next: longer than its states' interval). Answered "
          "states more than a period and half of this apart start the command stream over from the "
          "measured velocity (a continuation could meet the drive's stop as a step).",
          "s", 0.0, 1.0, runtime=True),
    Param("obstacle_timeout", 0.0, "An obstacle not refreshed for this long is removed; 0 = never "
          "(obstacles live until DELETE, DELETEALL or their marker lifetime).",
          "s", 0.0, 3600.0, runtime=True),
    Param("cloud_max_speed", 2.0, "obstacle_cloud: a sphere is matched to the previous cloud's sphere "
          "nearest to it (carried on at its velocity) within this speed times the clouds' interval, and "
          "gets the finite difference as its velocity; none within: a new sphere, no velocity. The "
          "index plays no part.",
          "m/s", 0.0, 10.0, low_open=True, runtime=True),
    Param("world_frame", "world", "frame_id every target and obstacle must carry (no tf2: others are "
          "dropped)."),
    Param("command_type", "joint_state", "Command message: sensor_msgs/JointState, a one-point "
          "trajectory_msgs/JointTrajectory or std_msgs/Float64MultiArray positions.",
          choices=("joint_state", "trajectory", "float64_array")),
    Param("command_topic", "joint_commands", "Topic of the joint commands."),
    Param("initial_target", "current", "Before the first target: 'current' holds the pose of the first "
          "joint state, 'robot_file' goes to the robot file's initial targets (both avoid obstacles), "
          "'wait' publishes nothing (replays use it, so that every run starts alike).",
          choices=("current", "robot_file", "wait")),
    JOINT_LIMITS_FILE,
    Param("demonstration", "", "File of demonstrated configurations for pose retargeting (.csv or .npy: "
          "rows of joint positions [rad] in command order, 1 s apart, or each led by its time [s]); "
          "phi*_link follows it from the first state on. Empty: the home pose's link distances."),
    SCENE,
    Param("status_rate", 10.0, "reldist/status rate.", "Hz", 0.0, 1000.0, low_open=True, runtime=True),
    Param("markers_rate", 10.0, "reldist/markers rate; 0 = off. Markers never delay a command.",
          "Hz", 0.0, 1000.0, runtime=True),
    Param("max_markers", 1000, "A MarkerArray with more markers is dropped whole (big scenes: "
          "obstacle_cloud).",
          "", 1, 100000, runtime=True),
    *REALTIME,
])

# Local minima (core/minima.py, core/planner.py): detection, then recovery along a planned path.
# (Not PRM nor AORRTC: with a Python validity checker they hung past their time limit here;
# PRM grows its roadmap on a thread of its own.)
PLANNERS = ("RRTConnect", "RRT", "BKPIECE1", "LBKPIECE1", "KPIECE1")
RECOVERY = ParamTable([
    Param("recovery", "plan", "Local minima: plan = detect a stalled arm (status: local minimum) and "
          "follow a path planned around the obstacles by OMPL in a background process; detect = the "
          "status only; off = neither.", choices=("plan", "detect", "off"), runtime=True),
    Param("minimum_window", 1.0, "A stall: the task goal error has not fallen by more than "
          "minimum_epsilon for this long...", "s", 0.0, 60.0, low_open=True, runtime=True),
    Param("minimum_epsilon", 0.002, "... while the task point's mean speed stays below minimum_speed...",
          "m", 0.0, 10.0, runtime=True),
    Param("minimum_speed", 0.01, "... (a chattering command is at rest too), no obstacle moves and the "
          "task goal error exceeds minimum_goal_error.", "m/s", 0.0, 10.0, runtime=True),
    Param("minimum_goal_error", 0.01, "Task goal error (the heaviest goal with a world vertex: the "
          "LWR's tip, Baxter's cup) above which an arm at rest is in a local minimum.",
          "m", 0.0, 10.0, low_open=True, runtime=True),
    Param("planner", "RRTConnect", "OMPL planner of the recovery (chosen by measurement: trap_bench "
          "--planners).", choices=PLANNERS, runtime=True),
    Param("plan_time", 1.0, "OMPL search time of one plan.", "s", 0.0, 60.0, low_open=True, runtime=True),
    Param("plan_warm", True, "Start the planner process (about a second of CPU at niceness 5, idle "
          "afterwards) when the controller node starts (a core Session: when tracking starts), so that "
          "neither the first plan nor the real-time loop waits for it; false: at the first sign of a "
          "stall (a quarter of minimum_window without progress).", runtime=True),
    Param("plan_sim_wait", 0.8, "Sim time only: the controller waits up to this long (wall time) for a plan "
          "at the state it asked at, so that a lock-step replay is repeatable (below the sim's "
          "lockstep_timeout); 0: never. In wall time the control loop never waits.", "s", 0.0, 10.0,
          runtime=True),
    Param("plan_margin", 0.04, "Clearance of every planned configuration on the sphere model (above "
          "safety_distance, so the path and the safety layer agree).", "m", 0.0, 1.0, runtime=True),
    Param("follow_speed", 0.3, "Largest speed of the intermediate goals along a planned path.",
          "m/s", 0.0, 5.0, low_open=True, runtime=True),
    Param("follow_lead", 0.03, "The intermediate goals advance while the main goal points (weighed at "
          "least the task goal) are this close to their own.", "m", 0.0, 1.0, low_open=True, runtime=True),
    Param("follow_posture", 5.0, "Null-space pull towards the planned configurations while following "
          "a path (rest_gain meanwhile).", "1/s", 0.0, 100.0, runtime=True),
    Param("posture_return", 5.0, "After the last obstacle near the arm has gone (0.2 s), null-space pull "
          "back to the posture the arm had before it came (rest_gain meanwhile); 0 = off.",
          "1/s", 0.0, 100.0, runtime=True),
])

CONTROLLER = ParamTable([*NODE.values(), *CORE.values(), *RECOVERY.values()])

# --- The simulated hardware ---------------------------------------------------------------
SIM = ParamTable([
    ROBOT,
    Param("physics_rate", 1000.0, "PyBullet steps per simulated second.", "Hz", 1.0, 100000.0),
    Param("publish_rate", 500.0, "Real time: joint_states rate (at most physics_rate).", "Hz", 1.0, 100000.0),
    Param("lockstep", False, "true: sim time advances one control_period per answered command, with /clock."),
    Param("control_period", 0.002, "Lock-step period and command ramp length (whole physics steps).",
          "s", 0.0, 1.0, low_open=True),
    Param("lockstep_timeout", 1.0, "Lock-step: advance, holding position, when no answer came for this long "
          "(wall time).", "s", 0.0, 3600.0, low_open=True, runtime=True),
    Param("republish_period", 0.1, "Lock-step: re-publish the waiting state this often (wall time).",
          "s", 0.0, 60.0, low_open=True, runtime=True),
    Param("command_extrapolation", 0.01, "Real time: a command's ramp goes on at its velocity for this long "
          "past its end when the next command is late (a missed state, a sim publishing less often "
          "than control_period), then stops within the acceleration limits.", "s", 0.0, 0.1, runtime=True),
    Param("command_timeout", 0.1, "Real time: hold the last commanded position after this long without "
          "a command.", "s", 0.0, 60.0, low_open=True, runtime=True),
    Param("obstacle_timeout", 0.0, "An obstacle not refreshed for this long (sim time) is removed; "
          "0 = never.",
          "s", 0.0, 3600.0, runtime=True),
    Param("world_frame", "world", "frame_id every obstacle must carry."),
    Param("clearance_max_distance", 1.0, "sim/clearance is capped at this distance.",
          "m", 0.0, 100.0, low_open=True, runtime=True),
    Param("clearance_rate", 100.0, "Real time: sim/clearance at most this often (lock-step: every state).",
          "Hz", 0.0, 100000.0, low_open=True),
    Param("clearance_links", "all", "Links sim/clearance measures: all, or those a controlled joint moves.",
          choices=("all", "moving")),
    Param("status_rate", 1.0, "sim/status rate (wall time); 0 = off.", "Hz", 0.0, 1000.0),
    Param("gravity", True, "Simulate gravity."),
    Param("gravity_compensation", False, "Cancel gravity on every link a joint can move (robot-internal)."),
    Param("position_gain", 0.5, "PyBullet servo positionGain.", "", 0.0, 1.0, low_open=True),
    Param("velocity_gain", 1.0, "PyBullet servo velocityGain.", "", 0.0, 10.0),
    Param("initial_positions", [0.0], "Initial joint positions in command order (default: the robot "
          "file's home).", "rad"),
    Param("command_claim", True, "joint_commands are taken from one publisher only, the first one (as "
          "ros2_control lets one controller claim a command interface); others are refused and counted "
          "(sim/status refused_source). The claim passes on once that publisher is gone."),
    Param("strict_limits", True, "Refuse a command above the joint limits, as a KUKA FRI drive faults: its "
          "velocity above v_max, its velocity change over the stamps' difference above the robot file's "
          "max_acceleration, or its position further than one period at v_max from the measured one; "
          "the sim then holds the measured position (sim/status limit_faults)."),
    JOINT_LIMITS_FILE,
    SCENE,
    *REALTIME,
])
# fmt: on

# --- The input and recording nodes (their values are checked by the nodes themselves) ------
# fmt: off
SCENARIO = ParamTable([
    Param("scenario", "lwr_s4_unexpected", "The scenario to stream (reldist_ros/scenarios/): a paper "
          "scenario of its robot, or <robot>_reach, _push, _unexpected for any robot."),
    Param("robot", "", "The robot it runs on (as the sim's and the controller's robot); empty: the "
          "scenario's own. A scenario that does not fit it is refused."),
    Param("seed", 0, "Seed of the scenario's random parts.", "", 0, 2**31 - 1),
    Param("rate", 100.0, "Target message rate.", "Hz", 0.0, 1000.0, low_open=True),
    Param("obstacle_rate", 50.0, "Obstacle message rate.", "Hz", 0.0, 1000.0, low_open=True),
    Param("world_frame", "world", "frame_id of the targets and obstacles."),
])

RECORD = ParamTable([
    Param("topics", ["joint_states"], "Topics to record (relative names resolve in the node's namespace).",
          items="str"),
    Param("output", "", "Bag folder to create (must not exist); empty: runs/reldist_<date>_<time>."),
])

REPLAY = ParamTable([
    Param("bag", "", "Bag folder, or the name of an installed bag (e.g. lwr_s4_unexpected)."),
    Param("topics", [], "Topics to publish, as stored in the bag; empty: the input topics.", items="str"),
    Param("rate", 100.0, "Rate of the steady-clock timer that checks what is due.", "Hz", 0.0, 10000.0,
          low_open=True),
    Param("loop", False, "Start over after the last message."),
    Param("time_origin", "first_message", "first_message (as ros2 bag play) or zero (a bag recorded on sim "
          "time from 0 keeps its own time line).", choices=("first_message", "zero")),
    Param("lead", 0.0, "Publish each message this long before it is due (deterministic lock-step "
          "replays: 0.5).", "s", 0.0, 2.0),
])

# --- Perception: a depth camera's cloud into obstacle spheres, and the simulated camera -----
CAMERA_POSE = Param("camera_pose", [], "x y z qx qy qz qw of the cloud's frame (camera_frame, an "
                    "optical frame: z forward, x right, y down) in world_frame: the numbers "
                    "static_transform_publisher takes; [] = none.", "m, quaternion")
CAMERA_FRAME = Param("camera_frame", "camera_depth_optical_frame", "frame_id of the camera's clouds.")
PERCEPTION = ParamTable([
    ROBOT,
    Param("cloud_topic", "camera/depth/points", "The camera's PointCloud2 (FLOAT32 x y z; XYZ, XYZRGB, XYZI; "
          "organized or not; NaN points skipped)."),
    Param("cloud_reliable", True, "Subscribe the cloud reliable (depth_image_proc's and most drivers' "
          "default; a 3.7 MB cloud loses fragments best effort); false: best effort (sensor-data QoS "
          "publishers)."),
    Param("world_frame", "world", "frame_id of obstacle_cloud (the controller's world frame)."),
    CAMERA_FRAME,
    Param("camera_link", "", "A frame of the robot carrying the camera (a wrist camera): the cloud's pose "
          "from the robot's kinematics at the cloud's stamp; first of the pose sources; empty = none."),
    Param("camera_link_offset", [0.0, 0.0, 0.0, 0.0, 0.0, 0.0, 1.0], "x y z qx qy qz qw of camera_frame in "
          "camera_link.", "m, quaternion"),
    CAMERA_POSE,
    Param("use_tf", True, "Last pose source: tf2_ros (/tf, /tf_static), where tf2_ros is installed."),
    Param("crop_min", [-1.5, -1.5, -0.05], "Lower corner of the crop box (world frame).", "m"),
    Param("crop_max", [1.5, 1.5, 2.0], "Upper corner of the crop box (world frame).", "m"),
    Param("self_filter_padding", 0.03, "Added to the robot's collision sphere radii: points inside are the "
          "robot and are removed.", "m", 0.0, 1.0),
    Param("voxel_size", 0.05, "Edge of the voxels the points are gathered in (one sphere per voxel).",
          "m", 0.001, 1.0),
    Param("surface_thickness", 0.06, "What lies behind a seen surface along the camera's ray is occupied "
          "this deep (each sphere moves back and grows by half of it): an object coming from the camera's "
          "side touches the arm with its hidden back.", "m", 0.0, 1.0),
    Param("max_spheres", 200, "Spheres per message at most: above it the voxel size doubles until it fits.",
          "", 1, 100000),
    Param("max_joint_state_age", 0.2, "A cloud stamped further than this outside the joint states held is "
          "dropped (the robot cannot be filtered out).", "s", 0.0, 10.0, low_open=True),
    Param("status_rate", 1.0, "perception/status rate (wall time); 0 = off.", "Hz", 0.0, 100.0),
])

CAMERA = ParamTable([
    ROBOT,
    Param("rate", 30.0, "Frames per second asked for (the node says what it achieves: a 640 x 480 frame "
          "takes about 20 ms to render here).", "Hz", 0.0, 200.0, low_open=True),
    Param("width", 640, "Image width.", "pixels", 8, 4096),
    Param("height", 480, "Image height.", "pixels", 8, 4096),
    Param("fov", 58.0, "Vertical field of view (a RealSense D435's depth: 58 deg).", "deg", 1.0, 170.0),
    Param("near", 0.1, "Near plane: nothing closer is seen.", "m", 0.001, 100.0),
    Param("far", 5.0, "Far plane: a pixel that sees nothing nearer has no depth (NaN).", "m", 0.01, 1000.0),
    Param("camera_pose", [1.6, 0.9, 1.0, -0.382, -0.729, 0.5031, 0.2636], "x y z qx qy qz qw of camera_frame "
          "(z forward, x right, y down) in world_frame, as the perception node's camera_pose (default: "
          "1.6 m in front of the LWR, looking at its workspace).", "m, quaternion"),
    CAMERA_FRAME,
    Param("cloud_topic", "camera/depth/points", "The PointCloud2 published (XYZ FLOAT32, organized, NaN "
          "where no depth)."),
    Param("world_frame", "world", "frame_id every obstacle must carry."),
    Param("obstacle_timeout", 0.0, "An obstacle not refreshed for this long is removed; 0 = never.",
          "s", 0.0, 3600.0),
    Param("render_obstacle_cloud", False, "Also render the spheres of obstacle_cloud (off: next to the "
          "perception node they are the camera's own output, and would come back as phantoms)."),
    Param("status_rate", 1.0, "camera/status rate (wall time); 0 = off.", "Hz", 0.0, 100.0),
])
# fmt: on

TABLES: dict[str, ParamTable] = {
    "reldist_controller": CONTROLLER,
    "reldist_sim": SIM,
    "reldist_scenario": SCENARIO,
    "record": RECORD,
    "replay": REPLAY,
    "reldist_perception": PERCEPTION,
    "reldist_camera": CAMERA,
}


# Cross-checks of the core's values (their descriptions say so): each key must exceed its value.
CORE_ABOVE = {"slow_distance": "stop_distance", "safety_influence": "safety_distance"}


def check_core(values: Mapping[str, Any]) -> None:
    """Cross-checks of a complete set of the core's values, each checked already (InvalidParameter)."""
    for name, other in CORE_ABOVE.items():
        if not values[name] > values[other]:
            raise InvalidParameter(
                f"controller parameter {name}={values[name]!r} must exceed {other}={values[other]!r}"
            )


def check_controller(values: Mapping[str, Any]) -> None:
    """Cross-checks of a complete controller parameter set (InvalidParameter)."""
    if values.get("command_type") != "joint_state" and not str(values.get("command_topic", "")):
        raise InvalidParameter("command_topic must not be empty")


def check_sim(values: Mapping[str, Any]) -> None:
    """Cross-checks of a complete sim parameter set (InvalidParameter)."""
    steps = float(values["control_period"]) * float(values["physics_rate"])
    if round(steps) < 1 or abs(steps - round(steps)) > 1e-6:
        raise InvalidParameter(
            f"control_period={values['control_period']!r} s must be a whole number of physics steps "
            f"(physics_rate={values['physics_rate']!r} Hz)"
        )
    if float(values["publish_rate"]) > float(values["physics_rate"]):
        raise InvalidParameter(
            f"publish_rate={values['publish_rate']!r} Hz must not exceed "
            f"physics_rate={values['physics_rate']!r} Hz"
        )
