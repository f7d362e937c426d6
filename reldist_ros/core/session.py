"""The controller session: everything that decides what the robot does, free of ROS.

The split moveit_servo makes between ``Servo`` and ``ServoNode``: a :class:`Session` owns the
relative-distance-space :class:`~reldist_ros.core.controller.Controller` and the parameters
(the table of :mod:`reldist_ros.core.params`), and holds one part per job:

* core/targets.py: the :class:`~reldist_ros.core.targets.TargetTracker` (target velocities
  from header stamps, extrapolation, stopped targets) and the goal vertices' placement
  (``initial_target`` before a target's first pose);
* core/obstacle_input.py: obstacle messages, the cloud and expiry, on an
  :class:`~reldist_ros.core.obstacles.ObstacleTracker` (keys, finite-difference velocities
  from header stamps);
* core/inbox.py: in sim time, the inputs held for the state of their stamp;
* core/link_targets.py: phi*_link, the home pose's or a demonstration's;
* core/minimum_watch.py: local minima (the stall detector and the recovery of core/minima.py)
  and core/rest_posture.py: the controller's rest posture (a path's, or the posture return);
* core/stream.py: the command stream as the drive sees it (stream restarts, holds);
* core/session_status.py: the status (the :class:`~reldist_ros.core.command.Mode`, counters,
  dropped inputs by reason, the last step's figures).

The controller node only converts messages to and from it.

Time. Every call takes ``now_ns``, the caller's clock. Inputs are applied on the *input
clock*: in sim time (``inputs_at_stamps``) the stamp of the current joint state, so that what
happens depends on the stamps alone (lock-step determinism); in wall time ``now_ns`` itself.

The hot path is :meth:`Session.on_state`: one joint state in, one
:class:`~reldist_ros.core.command.Command` out (or None while waiting). Before the first
target the session holds the pose of the first state (``initial_target`` = current) or goes
to the robot file's initial targets (= robot_file), and avoids obstacles meanwhile; with
``wait`` it commands nothing until every target has come.
"""

from __future__ import annotations

from collections import Counter, deque
from collections.abc import Callable, Hashable, Mapping, Sequence
from typing import Any

import numpy as np
import numpy.typing as npt

from reldist_ros.core.command import Command, Mode
from reldist_ros.core.config import RobotSpec, with_joint_limits_file
from reldist_ros.core.controller import StepResult, controller_params, make_controller
from reldist_ros.core.exceptions import InvalidInput, ReldistError
from reldist_ros.core.inbox import StampedInbox
from reldist_ros.core.link_targets import LinkTargets
from reldist_ros.core.minima import Recovery, StallDetector
from reldist_ros.core.minimum_watch import MinimumWatch
from reldist_ros.core.obstacle_input import ObstacleInput
from reldist_ros.core.obstacles import ObstacleTracker, ObstacleUpdate
from reldist_ros.core.params import CONTROLLER
from reldist_ros.core.rest_posture import RestPosture
from reldist_ros.core.robot import RobotModel
from reldist_ros.core.scene import add_scene, load_scene
from reldist_ros.core.session_status import (
    MINIMUM_MODES,
    SessionStatus,
    count_values,
    mode_message,
    step_time_values,
    step_values,
)
from reldist_ros.core.space import validate_obstacle_params
from reldist_ros.core.stream import CommandStream
from reldist_ros.core.targets import EXTRAPOLATE_NS, TargetPlacement, TargetTracker

FloatArray = npt.NDArray[np.float64]

TIME_RESET_NS = 500_000_000  # joint states this far back in time mean a restarted driver


class Session:
    """One robot's controller behind the nodes: inputs in, one command per joint state out."""

    def __init__(
        self,
        spec: RobotSpec,
        values: Mapping[str, Any] | None = None,
        *,
        inputs_at_stamps: bool = False,
        model: RobotModel | None = None,
    ) -> None:
        """A session for ``spec`` with parameters ``values`` (CONTROLLER names; see below for missing ones).

        A parameter not in ``values`` takes the robot's parameter file's value, else the table's.

        ``inputs_at_stamps``: the caller runs on sim time (inputs act at the state stamps).
        Raises InvalidParameter / ConfigError for a bad parameter or file.
        """
        # The table's defaults, the robot's parameter file (config/<robot>.yaml), then ``values``.
        self.params: dict[str, Any] = CONTROLLER.resolve(
            spec.controller, values or {}, where=f"{spec.name} controller"
        )
        spec = with_joint_limits_file(spec, str(self.params["joint_limits_file"]))
        self.spec = spec
        self.model = model or RobotModel(spec)
        self.ctrl = make_controller(self.model, self.params)
        self.space = self.ctrl.space
        self.inputs_at_stamps = inputs_at_stamps
        self.inbox = StampedInbox()  # sim time: inputs wait for the state of their stamp
        self.targets = TargetTracker(t.name for t in spec.targets)
        self.placement = TargetPlacement(self.space, spec, self.model, self.targets)
        self.obstacles = ObstacleTracker(
            float(self.params["obstacle_timeout"]), float(self.params["cloud_max_speed"])
        )
        self.tip_goal = self.space.goal_index(spec.report.tip_goal) if spec.goals else None
        # The goal whose error decides a local minimum: the heaviest goal with a world vertex
        # (the LWR's pen tip; Baxter's cup: its bottle goals are attached to the other hand).
        world = [i for i in range(len(spec.goals)) if self.space.goals.attach[i] < 0]
        self.task_goal = max(world, key=lambda i: self.space.goals.weight[i]) if world else None
        self.drops: Counter[str] = Counter()  # dropped inputs by reason
        self.counters: Counter[str] = Counter()  # states, commands, holds, faults, restarts, ...
        self.mode = Mode.WAITING
        self.last: StepResult | None = None
        self.step_times: deque[float] = deque(maxlen=2000)  # [s] controller steps
        self.q: FloatArray | None = None  # the last measured configuration
        self.v: FloatArray | None = None  # ... its velocity, if the state had one
        self.stream = CommandStream(self.ctrl, self.model, self.counters)  # the drive's view
        self.obstacle_input = ObstacleInput(self.space, self.obstacles, self.drops, self.counters)
        self.scene = load_scene(str(self.params["scene"]))  # a static scene: shapes that never expire
        add_scene(self.space, self.scene)
        self.state_stamp_ns = -1
        self.state_received_ns = 0
        self.fault = ""  # why the last command was zeroed
        self.link_targets = LinkTargets(self.space, self.model, str(self.params["demonstration"]))
        # Local minima: the detector and the recovery (core/minima.py, core/minimum_watch.py).
        self.minima = MinimumWatch(
            self.space, self.spec, self.params, self.task_goal, self.counters, self.inputs_at_stamps
        )
        self.rest = RestPosture(self.ctrl, self.model)  # path, posture return or home (core/rest_posture.py)

    @property
    def recovery(self) -> Recovery | None:
        """The local-minimum recovery (None: no world goal)."""
        return self.minima.recovery

    @property
    def stall(self) -> StallDetector:
        """The local-minimum detector."""
        return self.minima.stall

    def plan_warm_now(self) -> bool:
        """Start the planner process now if ``plan_warm`` and ``recovery:=plan`` ask for one.

        A node calls it when it starts: the process's second of CPU (loading the robot, OMPL,
        the kernels, a warm-up plan) then comes before any motion. Started with the first
        target instead, it took the CPU from the real-time loop just as a push came (safety_bench
        --mode realtime, Baxter, 0.25-0.5 m/s: 3 of 6 pushes collided, 6 of 6 clear without it).
        Otherwise the first tracking step starts it. Whether it started one.
        """
        return self.minima.plan_warm_now(self.params)

    def close(self) -> None:
        """Stop the planner process, if one was started."""
        self.minima.close()

    # ---------------------------------------------------------------- parameters
    def check_parameters(self, changes: Mapping[str, Any]) -> dict[str, Any]:
        """The full parameter set with ``changes`` applied, checked; raises InvalidParameter.

        Read-only parameters may only be "changed" to their current value.
        """
        new = CONTROLLER.changed(self.params, changes)
        validate_obstacle_params(*(float(new[k]) for k in _OBSTACLE_KEYS))
        controller_params(new)
        return new

    def set_parameters(self, changes: Mapping[str, Any]) -> None:
        """Apply ``changes`` (checked as :meth:`check_parameters`); each takes effect at once."""
        new = self.check_parameters(changes)
        self.ctrl.set_params(controller_params(new))
        self.rest.reapply()  # (re-applied at the next step while following a path or returning)
        self.space.set_obstacle_params(*(float(new[k]) for k in _OBSTACLE_KEYS))
        if new["obstacle_timeout"] != self.params["obstacle_timeout"]:
            self.obstacles.set_timeout(float(new["obstacle_timeout"]))
        self.obstacles.cloud_max_speed = float(new["cloud_max_speed"])
        self.minima.set_parameters(new)
        self.params = new

    @property
    def period(self) -> float:
        """[s] the control period, 1 / rate."""
        return 1.0 / float(self.params["rate"])

    # ---------------------------------------------------------------- inputs
    def input_clock(self, now_ns: int) -> int:
        """[ns] the time inputs are applied at: in sim time the stamp of the current state."""
        if self.inputs_at_stamps and self.state_stamp_ns >= 0:
            return self.state_stamp_ns
        return now_ns

    def offer(self, stamp_ns: int, apply: Callable[[], None], key: Hashable = None) -> None:
        """Apply an input now (wall time), or in sim time at the state of its stamp.

        ``apply`` makes the input's call (e.g. :meth:`set_target`); ``key`` (its serialised
        bytes) tells an exact repeat of a held input, which is skipped.
        """
        if self.inputs_at_stamps:
            self.inbox.offer(stamp_ns, self.state_stamp_ns, apply, key)
        else:
            apply()

    def drop(self, reason: str) -> None:
        """Count an input dropped for ``reason`` (e.g. "target: frame")."""
        self.drops[reason] += 1

    def set_target(
        self, name: str, position: FloatArray, rotation: FloatArray, stamp_ns: int, now_ns: int
    ) -> None:
        """A validated pose of target ``name`` (world frame)."""
        if name not in self.targets.names:
            self.drop("target: unknown name")
            raise InvalidInput(f"unknown target {name!r}; targets are {list(self.targets.names)}")
        self.targets.update(name, position, rotation, stamp_ns, self.input_clock(now_ns))
        self.counters["targets"] += 1

    def apply_obstacles(self, updates: Sequence[ObstacleUpdate], stamp_ns: int, now_ns: int) -> list[str]:
        """Validated obstacle operations of one message, in order; returns warnings."""
        return self.obstacle_input.apply(updates, stamp_ns, self.input_clock(now_ns))

    def set_cloud(
        self, index: npt.ArrayLike, centres: npt.ArrayLike, radii: npt.ArrayLike, stamp_ns: int, now_ns: int
    ) -> None:
        """The whole current obstacle cloud, keyed (CLOUD_NS, index); raises InvalidInput if bad."""
        self.obstacle_input.set_cloud(index, centres, radii, stamp_ns, self.input_clock(now_ns))

    def expire(self, now_ns: int) -> tuple[list[Hashable], bool]:
        """Remove what expired at ``now_ns``: (the keyed obstacles, whether the whole cloud)."""
        return self.obstacle_input.expire(self.input_clock(now_ns))

    # ---------------------------------------------------------------- the hot path
    def on_state(
        self,
        q: FloatArray,
        stamp_ns: int,
        now_ns: int,
        answer: bool = True,
        velocity: FloatArray | None = None,
    ) -> Command | None:
        """Take the joint state ``q`` (command order, validated) of ``stamp_ns``; the command answering it.

        ``velocity``: the state's joint velocities (command order), if it has them: the
        command stream starts from them after a gap.

        ``now_ns`` is the caller's clock at receipt (staleness). In sim time the inputs held
        for this stamp are applied first. ``answer`` False only records the state (the node
        answers at most at ``rate``). None: nothing to command yet (waiting). Raises
        InvalidInput for a stamp slightly older than the last one (dropped); a stamp far older
        means a restarted driver: the session starts over from it ("restarts").
        """
        if stamp_ns < self.state_stamp_ns:
            if self.state_stamp_ns - stamp_ns < TIME_RESET_NS:
                self.drop("joint_states: stamp went backwards")
                raise InvalidInput(
                    f"joint_states: stamp went backwards ({stamp_ns} ns < {self.state_stamp_ns} ns); dropped"
                )
            self.counters["restarts"] += 1
            self.targets.restart()
            self.minima.restart()
            self.inbox.flush()  # the held stamps belong to the old time line
            self.obstacle_input.restart()
            self.stream.restart()  # the command stream starts over
            self.rest.reset()
        self.q = q
        self.v = velocity
        self.state_stamp_ns = stamp_ns
        self.state_received_ns = now_ns
        self.counters["states"] += 1
        if self.inputs_at_stamps:
            self.inbox.release(stamp_ns)  # the inputs meant for this state, before its step
        now = self.input_clock(now_ns)
        self.link_targets.start(now)
        self.obstacle_input.expire_due(now)
        if not answer:
            return None
        return self.answer(now_ns)

    def answer(self, now_ns: int) -> Command | None:
        """The command answering the last joint state (None: none yet, or waiting)."""
        if self.q is None:
            return None
        q, stamp_ns, now = self.q, self.state_stamp_ns, self.input_clock(now_ns)
        mode = self._apply_targets(q, now)
        if mode is None:
            self.mode = Mode.WAITING
            return None
        self.link_targets.update(now)
        keys, centres = self.obstacles.extrapolated(now, EXTRAPOLATE_NS)
        if keys:  # moving obstacles where they are now, not where their last message said
            self.space.obstacles.move(keys, centres)
            if len(self.space.shapes):
                self.space.shapes.move(keys, centres)
        path = self.minima.before_step(q, now * 1e-9, self.period, self.last)
        self.rest.update(q, path, self.last, now * 1e-9, self.params)
        since = self.stream.since_last(
            q,
            stamp_ns,
            self.v,
            self.period,
            float(self.params["state_timeout"]),
            float(self.params["drive_extrapolation"]),
        )
        try:
            r = self.ctrl.step(q, self.period, since)
        except ReldistError as exc:
            self.counters["faults"] += 1
            self.mode = Mode.FAULT
            self.fault = str(exc)
            return self.stream.hold(q, stamp_ns, Mode.FAULT, self.period)
        self.last = r
        self.step_times.append(r.compute_time)
        if r.fault:
            self.counters["faults"] += 1
            self.fault = r.fault
            mode = Mode.FAULT
        elif mode is Mode.TRACKING and self.task_goal is not None and self.params["recovery"] != "off":
            mode = self.minima.after_step(q, r, now * 1e-9, self.mode, self.params)
        self.mode = mode
        self.counters["commands"] += 1
        return self.stream.sent(Command(stamp_ns, r.q_cmd, r.dq, mode, r))

    def _apply_targets(self, q: FloatArray, now: int) -> Mode | None:
        """Place the goal vertices; the mode they give (None: wait, nothing to command)."""
        placed = self.placement.place(q, now, self.params["initial_target"])
        if placed is None:
            return None
        missing, poses = placed
        self.minima.targets_placed(poses, missing)
        if not missing:
            return Mode.TRACKING
        return Mode.HOLDING_POSE if self.params["initial_target"] == "current" else Mode.INITIAL_TARGET

    def direct_error(self, r: StepResult, goal: int | None = None) -> float:
        """[m] goal ``goal``'s (default: the task goal's) distance to the target's vertex.

        While a recovery moves the world goal vertices, the distance to the targets' vertex,
        not to the intermediate one.
        """
        return self.minima.direct_error(r, goal)

    def hold_if_stale(self, now_ns: int) -> Command | None:
        """A command holding the last measured position if states stopped (``state_timeout``)."""
        if self.q is None or self.mode is Mode.WAITING:
            return None
        if not self.is_stale(now_ns):
            return None
        if self.mode is not Mode.STALE_INPUT:
            self.counters["stale"] += 1
        self.mode = Mode.STALE_INPUT
        return self.stream.hold(self.q, max(self.state_stamp_ns, 0), Mode.STALE_INPUT, self.period)

    def is_stale(self, now_ns: int) -> bool:
        """Whether the last joint state is older than ``state_timeout`` at ``now_ns``."""
        return (now_ns - self.state_received_ns) * 1e-9 > float(self.params["state_timeout"])

    # ---------------------------------------------------------------- status
    def status(self) -> SessionStatus:
        """Mode, a one-line message and the values of reldist/status (core/session_status.py)."""
        mode, r = self.mode, self.last
        minimum = self.minima.message(mode, r, self.params) if mode in MINIMUM_MODES else ""
        missing = self.targets.missing
        timeout = self.params["state_timeout"]
        message = mode_message(mode, missing, self.q is not None, timeout, self.fault, minimum)
        values = count_values(
            mode, len(self.space.obstacles) + len(self.space.shapes), self.counters, self.drops
        )
        if r is not None:
            robot_vertices = self.model.num_points + len(self.spec.goals)
            direct_error = self.minima.direct_error
            values.update(
                step_values(r, self.space, robot_vertices, self.tip_goal, self.task_goal, direct_error)
            )
        values["local_minimum"] = mode in MINIMUM_MODES
        values["posture"] = self.rest.posture.phase.value  # clear / near / returning (core/posture.py)
        values["count/posture_returns"] = self.rest.posture.returns
        values.update(self.minima.status_values())
        values.update(step_time_values(self.step_times))
        return SessionStatus(mode, message, values)


_OBSTACLE_KEYS = ("obstacle_k", "obstacle_influence", "obstacle_lookahead", "w_safe")
