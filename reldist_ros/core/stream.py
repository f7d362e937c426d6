"""The command stream as the drive sees it: the time each command's change spreads over, and holds.

A strict drive judges each command against the one before it by their stamps. The
:class:`CommandStream` keeps the last command sent (the drive's reference) and works out the
time since it that the next step's velocity change spreads over (core/limits.py), starting
the stream over, from the measured velocity, where the drive's state is no longer the last
command's. A hold brakes from the last command within the acceleration limits.
"""

from __future__ import annotations

import math
from collections import Counter, deque

import numpy as np
import numpy.typing as npt

from reldist_ros.core.command import Command, Mode
from reldist_ros.core.controller import Controller
from reldist_ros.core.robot import RobotModel

FloatArray = npt.NDArray[np.float64]

# [rad] a measured position this far from the last command's: the drive did not follow it
# (it faulted and held, or another source moved it); the command stream starts over there.
TRACKING_LOST = 0.05
# A drive at rest (every joint's measured speed at most HELD_SPEED [rad/s]) while the last
# command and one it has had time to carry out moved a joint faster than that joint's
# "moving" speed: it holds (a fault, another command source holding the claim, a timeout, or
# a real-time drive that stopped by itself after a late command) and will judge the next
# command against its rest; the stream starts over from the measured velocity at once. A
# joint's moving speed is what a drive at rest takes in one period, a_max * period (the
# declared a_max the drive judges by), kept within [2 HELD_SPEED, MOVING_SPEED]: a stream
# slower than that continues as the drive at rest would take it anyway. (Measured in
# test_two_hosts: a restarted controller ramped to 1.26 rad/s against a drive refusing it for
# the old controller's claim, 250 ms until TRACKING_LOST, then stepped back to rest; and, with
# MOVING_SPEED 0.1 rad/s for every joint, a stream at 0.044 rad/s that the drive, stopped by
# itself on a late command, refused at 16.4 rad/s^2 against 15: a_max * period is 0.03 there.)
# A drive that moves, if not as commanded (a servo lagging), is not taken for one that holds:
# a restart there was itself refused as a step. "Had time": the command answered a state at
# least HELD_DELAY [s] (or STREAM_GAP of the states' pace, if longer) before this one; the
# commands after it may still be on their way or in the servo (measured in test_two_hosts on
# a loaded machine: a fresh stream's first commands ramped to 0.12-0.19 rad/s in 6-13 ms
# while the states showed the arm at rest; the stream started over from rest and the drive,
# which had taken the ramp, refused the step back).
HELD_SPEED = 0.01
MOVING_SPEED = 0.1
HELD_DELAY = 0.025
SENT_MEMORY = 64  # commands remembered for the rule above (a fraction of a second)
# [control periods] a state this long after the last command's: the drive may have stopped
# carrying that command (a real-time drive goes on with a late command briefly, the sim for
# command_extrapolation, then stops within its limits), so the stream starts over from the
# measured velocity. A drive still carrying it measures about its velocity: starting from
# there is going on. (Measured with the sim's drive model answering 1 state in 5 10-40 ms
# late: 10-14 % of the commands refused with the old limit, state_timeout, none with this.)
# Never more than a period and half the drive's own extrapolation E (``drive_extrapolation``):
# the drive stops a period and E after the last command's state, braking at A, and then judges
# the next command against its own velocity over a period and that command's age; a
# continuation changed the velocity by up to A times the gap, so it is taken whatever its
# delay only where 2 gap <= 2 period + E (a start from the measured velocity always is). A
# controller slower than the states (it answers the newest, latest_only) learnt its own
# answers' pace: at 180 Hz 3 paces were 16 ms where the sim's drive stops after 12 ms, and it
# refused the continuations (real-time Baxter replays on a loaded machine: refusals "after the
# stop after a late command", one against a drive at rest answering a state of its own time).
STREAM_GAP = 3.0
PACE_GROWTH = 1.05  # the states' pace may grow by this factor a state (see CommandStream)
# [s] memory of the commanded motion the measured one is held to (a leaky integral): a drive
# held while the stream moves at v drifts to v * this (at 0.025 rad/s and above: lost), a
# drive that undershoots each period by 1 % at 1 rad/s to 0.02 rad only.
TRACKING_MEMORY = 2.0


class CommandStream:
    """The session's commands as one stream: the last one sent, and where it took the arm.

    ``counters`` is the session's: "holds" and "stream_restarts" are counted there.
    """

    def __init__(self, ctrl: Controller, model: RobotModel, counters: Counter[str]) -> None:
        """The stream of ``ctrl``'s commands for ``model``, nothing sent yet."""
        self.ctrl = ctrl
        self.model = model
        self.counters = counters
        self.last: Command | None = None  # the last command sent (the drive's reference)
        self.last_ns = -1  # its stamp (the answered state's)
        self._q_ref: FloatArray | None = None  # where the commanded velocities took the arm
        # [s] the states' own pace: the smallest recent gap, allowed to grow by PACE_GROWTH a
        # state (a steady stream slower than the period reaches it; one late state does not)
        self._pace = 0.0
        # (stamp [ns], each joint's speed [rad/s]) of this stream's commands, oldest first
        self._sent: deque[tuple[int, FloatArray]] = deque(maxlen=SENT_MEMORY)

    def restart(self) -> None:
        """Start over: the next command is the first of a new stream."""
        self.last = None
        self._sent.clear()

    def sent(self, cmd: Command) -> Command:
        """Record ``cmd`` as sent; returns it."""
        self.last, self.last_ns = cmd, cmd.stamp_ns
        self._sent.append((cmd.stamp_ns, np.abs(cmd.velocity)))
        return cmd

    def moving_speed(self, period: float) -> FloatArray:
        """[rad/s] (nv,) each joint's speed above which a drive at rest would not take the stream on.

        a_max * ``period`` [s], within [2 HELD_SPEED, MOVING_SPEED] (see HELD_SPEED).
        """
        return np.clip(self.model.a_max * period, 2.0 * HELD_SPEED, MOVING_SPEED)

    def _carried_speed(self, stamp_ns: int, delay: float) -> FloatArray | None:
        """[rad/s] (nv,) The joints' speeds of the newest command answering a state ``delay`` [s] before this.

        (Before ``stamp_ns``, or earlier: the drive has had time to carry it out.) None where
        there is none (a stream younger than that).
        """
        before = stamp_ns - round(delay * 1e9)
        for stamp, speed in reversed(self._sent):
            if stamp <= before:
                return speed
        return None

    def since_last(
        self,
        q: FloatArray,
        stamp_ns: int,
        velocity: FloatArray | None,
        period: float,
        state_timeout: float,
        extrapolation: float = math.inf,
    ) -> float:
        """[s] the time the next command's velocity change spreads over (core/limits.py).

        The stamp difference to the last command's (the drive judges the stream on the
        stamps). The stream starts over, from the measured ``velocity`` (or rest), at the first
        state, after a gap of more than STREAM_GAP periods (of the states' own pace where they
        come slower than the period; at most ``state_timeout`` [s]), and where the drive did not
        follow the stream (it faulted and held, or something else moved the arm): the measured
        position more than TRACKING_LOST from the last command's, or from where the commanded
        velocities would have taken it (a leaky integral, TRACKING_MEMORY: each command starts
        from the measured position, so a held arm stays within a period of every command's).
        Also a drive at rest while a command it has had time to carry out moved a joint faster
        than a drive at rest takes on (HELD_SPEED, :meth:`moving_speed`; HELD_DELAY after
        that command's state). (A
        check of the measured velocity against the last command's, 0.1-0.3 rad/s, was tried
        and dropped: in test_two_hosts it restarted a fresh controller's stream where the drive
        still followed, and the drive refused the step: 3-4 of 9 runs failed.)
        Counted as "stream_restarts". ``period`` [s]: the control period; ``extrapolation``
        [s]: how long the drive goes on with a late command (``drive_extrapolation``): a gap
        is never longer than a period and half of that.
        """
        last = self.last
        gap = (stamp_ns - self.last_ns) * 1e-9
        # (STREAM_GAP of the states' own pace where they come slower than the period: a steady
        # 100 Hz driver under a 500 Hz controller is not late at every state)
        pace = max(period, self._pace)
        in_time = 0 < gap <= min(state_timeout, STREAM_GAP * pace + 1e-9, period + 0.5 * extrapolation + 1e-9)
        if 0 < gap <= state_timeout:
            self._pace = min(max(gap, period), pace * PACE_GROWTH)
        lost = False
        if last is not None and in_time and self._q_ref is not None:
            # (a drive carries a command on for a period or two, then holds: no more than that)
            ref = self._q_ref + last.velocity * min(gap, 2.0 * pace)
            self._q_ref = q + (ref - q) * math.exp(-gap / TRACKING_MEMORY)
            lost = (
                max(float(np.max(np.abs(q - ref))), float(np.max(np.abs(q - last.position)))) > TRACKING_LOST
            )
            if velocity is not None and not lost:  # a drive that holds while the stream moves
                moving = self.moving_speed(period)
                carried = self._carried_speed(stamp_ns, max(HELD_DELAY, STREAM_GAP * pace))
                lost = bool(
                    np.max(np.abs(velocity)) <= HELD_SPEED
                    and np.any(np.abs(last.velocity) > moving)
                    and carried is not None
                    and np.any(carried > moving)
                )
        if last is None or not in_time or lost:
            v = velocity if velocity is not None and np.all(np.isfinite(velocity)) else None
            self.ctrl.reset_motion(v)  # (clipped there to the velocity limits)
            self._q_ref = q.copy()
            self._sent.clear()
            if last is not None:
                self.counters["stream_restarts"] += 1
            return period
        return gap

    def hold(self, q: FloatArray, stamp_ns: int, mode: Mode, period: float) -> Command:
        """A stop within the acceleration limits: the last command's velocity braked by A per period.

        From the last command's position on (at rest: ``q``), never a step to zero velocity.
        """
        self.counters["holds"] += 1
        last = self.last
        v = self.ctrl.brake(period)
        base = q if last is None else last.position
        position = self.model.clamp(base + v * period)
        cmd = Command(stamp_ns, position, v, mode, None)
        if last is not None:
            # The drive judges the next command against this one, by their stamps: a fault's
            # hold answers a new state, and the next step's velocity change spreads over the
            # time since it, not since the command before it (that would allow 2 A).
            self.sent(cmd)
        return cmd
