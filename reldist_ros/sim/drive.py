"""The simulated drive: the command ramp the servos follow, and the strict limits it faults on.

:class:`Command` is the command being executed: a ramp that reaches its position at the end
of one control period, then holds (in real time, goes on for a few steps at its velocity
first). :class:`StrictLimits` judges each command against the drive's limits, as a KUKA FRI
drive faults (see :func:`reldist_ros.core.limits.command_fault`). The sim node
(:mod:`reldist_ros.nodes.sim_node`) holds one of each. No rclpy here.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from reldist_ros.core.limits import CommandFault, command_fault
from reldist_ros.core.robot import FloatArray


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


class StrictLimits:
    """The drive's limits: v_max (nv,) [rad/s] and a_max (nv,) [rad/s^2], and the last command accepted.

    A command whose velocity exceeds v_max, whose velocity change since the last accepted
    command over the difference of their stamps exceeds a_max, or whose position is further
    from the measured one than a period at v_max is a fault. The first command after
    :meth:`restart` (a start, a hold, a timeout, a fault, a new command source) is judged
    against the measured velocity over one control period.
    """

    def __init__(self, v_max: FloatArray, a_max: FloatArray) -> None:
        self.v_max = v_max
        self.a_max = a_max
        # (stamp [ns], velocity) of the last command accepted; None after a restart or a fault.
        self.last_accepted: tuple[int, FloatArray] | None = None

    def restart(self) -> None:
        """Judge the next command against the measured velocity."""
        self.last_accepted = None

    def judge(
        self,
        q: FloatArray,
        dq: FloatArray,
        stamp: int,
        measured: tuple[FloatArray, FloatArray],
        period: float,
        age: float,
    ) -> CommandFault | None:
        """The limit that command (``q``, ``dq``) stamped ``stamp`` [ns] breaks, else None (accepted).

        ``measured``: the joints' (q, dq) now; ``period`` [s] one control period; ``age`` [s]
        how long ago the state the command answers was.
        """
        measured_q, measured_dq = measured
        if self.last_accepted is None:
            previous, dt = measured_dq, period
        else:
            last_stamp, previous = self.last_accepted
            dt = (stamp - last_stamp) * 1e-9
            if dt <= 0.0:  # a second answer to one state (real time): a period, as the drive sees it
                dt = period
        # The position is judged from the state it answers: the joints have moved on since by at
        # most v_max times its age (real time: a command answering a state 2 periods old, near
        # v_max, was refused as a position step, and the stream after it too).
        fault = command_fault(q, dq, previous, dt, measured_q, period + age, self.v_max, self.a_max)
        if fault is None:
            self.last_accepted = (stamp, dq)
            return None
        self.last_accepted = None
        return fault
