"""The sim node's two loops: the lock-step protocol and the real-time loop.

The node (:mod:`reldist_ros.nodes.sim_node`, whose docstring describes both) holds one of
them as its ``mode``; each keeps the sim's time line (:meth:`sim_time_ns`, the stamp of each
state published), takes the commands the node decoded (``on_command``), holds back or applies
the inputs stamped for an instant (``offer``) and runs the node's wall-clock timer
(``on_timer``). They drive the node through :class:`~reldist_ros.nodes.sim_host.SimHost`.

* :class:`LockStep` (``lockstep`` true): a command stamped with the current state's time runs
  one control period and publishes the next state; a missing answer re-publishes the state,
  then (after ``lockstep_timeout``) advances holding the last commanded position.
* :class:`RealTime`: the timer steps the physics so that sim time tracks wall time; states
  are stamped with the node clock at publication, and a command's ramp is timed from the
  physics step of the state it answers.
"""

from __future__ import annotations

import math
import time
from collections import deque
from collections.abc import Callable, Hashable

import numpy as np

from reldist_ros.core.robot import FloatArray
from reldist_ros.nodes.common import WARN_PERIOD
from reldist_ros.nodes.inputs import StampedInbox
from reldist_ros.nodes.sim_host import SimHost
from reldist_ros.sim.drive import Command

MAX_CATCH_UP = 0.05  # [s] real-time mode: at most this much physics per tick; beyond, drop time
STAMP_MEMORY = 512  # real time: the (stamp, step) of this many recent states (1 s at 500 Hz)


class LockStep:
    """Lock-step: sim time advances one control period per answered command, deterministically."""

    def __init__(self, host: SimHost) -> None:
        self._host = host
        # Obstacles wait for the sim time of their stamp (clearance is measured against the
        # scene of each state's instant, whenever the message arrived).
        self.inbox = StampedInbox()
        self.answered = False  # has any state been answered yet?
        self.published_wall = time.monotonic()  # when the waiting state was first published
        self.republished_wall = self.published_wall
        self.timeout_said = False

    def timer_period(self) -> float:
        """[s wall] How often :meth:`on_timer` runs: half the shorter of its two waits."""
        p = self._host.p
        return min(float(p["republish_period"]), float(p["lockstep_timeout"])) / 2

    def start(self) -> None:
        """Publish the first state (t = 0)."""
        self._host.publish_state()

    def sim_time_ns(self) -> int:
        """[ns] Sim time since start."""
        return self._host.steps_ns(self._host.world.steps)

    def state_stamp(self) -> int:
        """[ns] The stamp of the state published now: sim time."""
        return self.sim_time_ns()

    def offer(self, stamp: int, apply: Callable[[], None], key: Hashable = None) -> None:
        """An input stamped ``stamp`` [ns]: applied when sim time reaches it."""
        self.inbox.offer(stamp, self.sim_time_ns(), apply, key)

    def on_command(self, q: FloatArray, dq: FloatArray, stamp: int) -> None:
        """A command answering the state of ``stamp`` [ns]: the period runs, else it is stale or early."""
        host = self._host
        now_ns = self.sim_time_ns()
        if stamp < now_ns:
            host.stats["stale"] += 1  # answers a state that is gone (e.g. after a timeout)
            return
        if stamp > now_ns:
            host.stats["dropped"] += 1
            host.get_logger().warning(
                f"joint_commands: stamp {stamp} ns is ahead of the sim time {now_ns} ns; dropped "
                "(a lock-step command carries the stamp of the joint_states it answers)",
                throttle_duration_sec=WARN_PERIOD,
            )
            return
        if self.timeout_said:
            host.get_logger().info("joint_commands answer again: lock-step resumed")
            self.timeout_said = False
        self.answered = True
        if host.refused_by_limits(q, dq, stamp) is not None:
            self.advance(host.hold_measured())  # the period passes, holding (as a faulted drive)
            return
        host.stats["applied"] += 1
        self.advance(Command(q, dq, host.world.steps + host.period_steps))

    def advance(self, command: Command) -> None:
        """Run one control period under ``command``, then publish the new state."""
        host = self._host
        host.command = command
        host.step_physics(host.period_steps)
        self.inbox.release(self.sim_time_ns())  # the obstacles of the new instant
        host.publish_state()
        self.published_wall = self.republished_wall = time.monotonic()

    def on_timer(self) -> None:
        """Re-publish the waiting state, or advance holding once the answer is too late."""
        host = self._host
        now = time.monotonic()
        if self.answered and now - self.published_wall >= float(host.p["lockstep_timeout"]):
            if not self.timeout_said:
                host.get_logger().warning(
                    f"no joint_commands answered the joint_states of t = {self.sim_time_ns() / 1e9:.3f} s "
                    f"for {host.p['lockstep_timeout']:g} s: advancing, holding the last commanded position"
                )
                self.timeout_said = True
            host.stats["timeouts"] += 1
            host.limits.restart("a lockstep timeout")
            held = host.command.position
            self.advance(Command(held, np.zeros_like(held), host.world.steps))
        elif now - self.republished_wall >= float(host.p["republish_period"]):
            host.publish_state()
            self.republished_wall = now


class RealTime:
    """Real time: a steady-clock timer at ``publish_rate`` steps the physics along wall time."""

    def __init__(self, host: SimHost) -> None:
        self._host = host
        # The (stamp, physics step) of the state published last (ramp_end maps a command's
        # stamp back to its state's step); the first is the node's start.
        self._anchor = (host.get_clock().now().nanoseconds, 0)
        self._stamp_steps: dict[int, int] = {}
        self._first_stamp_ns: int | None = None  # the first state's stamp (the time line)
        self._stamp_order: deque[int] = deque()
        self.wall_start: float | None = None
        self._last_command_wall: float | None = None
        self.holding = False

    def timer_period(self) -> float:
        """[s wall] How often :meth:`on_timer` runs: at ``publish_rate``."""
        return 1.0 / float(self._host.p["publish_rate"])

    def start(self) -> None:
        """Nothing to do: the timer publishes the first state."""

    def sim_time_ns(self) -> int:
        """[ns] The stamp of the last state published (the clock then) plus the physics run since."""
        stamp, step = self._anchor
        return stamp + self._host.steps_ns(self._host.world.steps - step)

    def state_stamp(self) -> int:
        """[ns] The stamp of the state published now: the clock now (as a driver stamps a measurement).

        Remembered with its physics step for :meth:`ramp_end`.
        """
        steps = self._host.world.steps
        if self._anchor[1] == steps and self._stamp_steps:  # re-published: the same state
            return self._anchor[0]
        stamp = max(self._host.get_clock().now().nanoseconds, self._anchor[0] + 1)
        self._anchor = (stamp, steps)
        if self._first_stamp_ns is None:
            self._first_stamp_ns = stamp
        self._stamp_steps[stamp] = steps
        self._stamp_order.append(stamp)
        if len(self._stamp_order) > STAMP_MEMORY:
            del self._stamp_steps[self._stamp_order.popleft()]
        return stamp

    def offer(self, stamp: int, apply: Callable[[], None], key: Hashable = None) -> None:
        """An input: applied at once."""
        apply()

    def on_command(self, q: FloatArray, dq: FloatArray, stamp: int) -> None:
        """A command answering the state of ``stamp`` [ns]: its ramp, unless stale or refused."""
        host = self._host
        first = self._first_stamp_ns
        if first is not None and first <= stamp < self.sim_time_ns() - round(
            float(host.p["command_timeout"]) * 1e9
        ):
            # An answer to one of its states older than the hold's timeout (a backlog DDS
            # delivers after a link outage): the arm has been held since; not a command
            # now. (A stamp off its time line, 0 or a controller's own clock, is timed
            # from its receipt.)
            host.stats["stale"] += 1
            return
        end = self.ramp_end(stamp)
        if end + self.extra_steps <= host.world.steps:
            # Its ramp and the extrapolation a drive gives a late command were over before it
            # came: it would put the joints where they should have been in the past. Not a
            # command now (counted as late); the drive goes on with its own stop, and the
            # controller's next answer, to a state that much newer, starts its stream over from
            # the measured velocity (core/stream.py STREAM_GAP).
            host.stats["late"] += 1
            return
        if host.command.stopping(host.world.steps):
            # The drive has begun its stop (the command came late): it judges this one against
            # the joints' velocity now, as a drive that has stopped following the stream.
            host.limits.restart("the stop after a late command")
        if host.refused_by_limits(q, dq, stamp) is not None:
            host.command = host.hold_measured()
            return
        now = time.monotonic()
        if self.holding:
            host.get_logger().info("joint_commands are back: resuming")
            self.holding = False
        self._last_command_wall = now
        host.command = Command(q, dq, end, self.extra_steps, host.limits.a_max)
        host.stats["applied"] += 1

    def ramp_end(self, stamp_ns: int) -> int:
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
        host = self._host
        steps = host.world.steps
        state_step = self._stamp_steps.get(stamp_ns)
        if state_step is None:
            anchor_stamp, anchor_step = self._anchor
            state_step = anchor_step + round((stamp_ns - anchor_stamp) * host.world.physics_rate * 1e-9)
            if not (
                anchor_step <= state_step <= steps
                and anchor_stamp + host.steps_ns(state_step - anchor_step) == stamp_ns
            ):
                return steps + host.period_steps
        return state_step + host.period_steps

    @property
    def extra_steps(self) -> int:
        """Physics steps a ramp goes on past its end (``command_extrapolation``)."""
        return round(float(self._host.p["command_extrapolation"]) * self._host.world.physics_rate)

    def on_timer(self) -> None:
        """Step the physics up to wall time (at most MAX_CATCH_UP), hold on a timeout, publish."""
        host, world = self._host, self._host.world
        # The commands that came before now are the drive's before it steps to now: the
        # executor may run this timer first (it was due first), and the physics would then run
        # past a ramp and its extrapolation that the next command, already here, continues:
        # the drive would stop and refuse the continuation as a step (measured: a real-time
        # Baxter replay on a loaded machine, every first refusal "after the stop after a late
        # command").
        host.take_waiting_commands()
        now = time.monotonic()
        if self.wall_start is None:
            self.wall_start = now - 1.0 / float(host.p["publish_rate"])
        due = math.floor((now - self.wall_start) * world.physics_rate) - world.steps
        limit = max(1, round(MAX_CATCH_UP * world.physics_rate))
        if due > limit:
            host.get_logger().warning(
                f"the simulation runs slower than real time; dropping {(due - limit) * world.dt:.3f} s",
                throttle_duration_sec=WARN_PERIOD,
            )
            self.wall_start += (due - limit) * world.dt
            due = limit
        if (
            self._last_command_wall is not None
            and not self.holding
            and now - self._last_command_wall > float(host.p["command_timeout"])
        ):
            host.get_logger().warning(
                f"no joint_commands for {host.p['command_timeout']:g} s: holding the last commanded position"
            )
            self.holding = True
            host.limits.restart("the hold (no commands)")
            if host.command.brake is None:  # (a command with a brake stops by itself, smoothly)
                held = host.command.last_point(world.dt)
                host.command = Command(held, np.zeros_like(held), world.steps)
        if due > 0:
            host.step_physics(due)
            host.publish_state()
