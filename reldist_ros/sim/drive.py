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
    extra_steps: int = 0  # real time: steps the ramp goes on past ``end_step`` before stopping
    # (nv,) [rad/s^2] real time: the drive's controlled stop after those steps, each joint
    # braked at this deceleration (None: it holds where the ramp stops, as in lock-step, where
    # a ramp ends at rest or the next command comes on time).
    brake: FloatArray | None = None

    def target(self, step: int, dt: float) -> tuple[FloatArray, FloatArray]:
        """Servo target (q, dq) for the physics step that starts at step count ``step``.

        On the ramp: the ramp's point at the step's start, with the ramp's velocity as the
        feed-forward (PyBullet's servo then ends each period on the ramp's end, at the
        commanded velocity); the ramp goes on at its velocity for ``extra_steps`` past its
        end (a late next command), then the drive stops: braked at ``brake`` (a drive's
        controlled stop, within its acceleration limits), or held where it stopped.
        """
        remaining = self.end_step - step
        if not self.stopping(step):
            return self.position - self.velocity * (remaining * dt), self.velocity
        start = self._stop_start(dt)
        if self.brake is None:
            return start, np.zeros_like(self.velocity)
        t = (-remaining - self.extra_steps) * dt  # [s] since the stop began
        v0 = self.velocity
        t_stop = np.abs(v0) / self.brake
        tt = np.minimum(t, t_stop)
        toward = np.sign(v0)
        velocity = np.where(t < t_stop, v0 - toward * self.brake * tt, 0.0)
        return start + v0 * tt - 0.5 * toward * self.brake * tt * tt, velocity

    def stopping(self, step: int) -> bool:
        """Whether the ramp is over at step count ``step``: the drive stops (or has stopped)."""
        return self.end_step - step <= -self.extra_steps

    def _stop_start(self, dt: float) -> FloatArray:
        """Where the stop begins: ``position``, past it by ``extra_steps`` at its velocity."""
        return self.position + self.velocity * (self.extra_steps * dt)

    def last_point(self, dt: float) -> FloatArray:
        """Where the ramp stops: ``position``, past it by ``extra_steps`` at its velocity, then braked."""
        start = self._stop_start(dt)
        if self.brake is None:
            return start
        return start + np.sign(self.velocity) * self.velocity**2 / (2.0 * self.brake)


class StrictLimits:
    """The drive's limits: v_max (nv,) [rad/s] and a_max (nv,) [rad/s^2], and the last command accepted.

    A command whose velocity exceeds v_max, whose velocity change since the last accepted
    command over the difference of their stamps exceeds a_max (unless it is continuous with
    the measured velocity: within a_max over a period plus the answered state's age), or whose
    position is further from the measured one than a period at v_max is a fault. The first command after
    :meth:`restart` (a start, a hold, a timeout, a fault, a new command source, the drive's
    stop after a late command) is judged against the measured velocity over one control
    period plus the age of the state it answers.
    """

    def __init__(self, v_max: FloatArray, a_max: FloatArray) -> None:
        self.v_max = v_max
        self.a_max = a_max
        # (stamp [ns], velocity) of the last command accepted; None after a restart or a fault.
        self.last_accepted: tuple[int, FloatArray] | None = None
        self.restarted = "the start"  # why the next command is judged against the measured velocity
        # What the last fault was judged against, for its log line (see :meth:`explain`).
        self._judged: tuple[str, FloatArray, float, FloatArray, int] | None = None

    def restart(self, why: str) -> None:
        """Judge the next command against the measured velocity (``why``: for a fault's log line)."""
        self.last_accepted = None
        self.restarted = why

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
            # (the command answers a state ``age`` old: the joints' velocity may have changed
            # since by A age, so its change is judged over a period plus that age)
            previous, dt = measured_dq, period + age
            against = f"the measured velocity (after {self.restarted})"
        else:
            last_stamp, previous = self.last_accepted
            dt = (stamp - last_stamp) * 1e-9
            against = f"the last command accepted (stamp {last_stamp} ns)"
            if dt <= 0.0:  # a second answer to one state (real time): a period, as the drive sees it
                dt = period
        # The position is judged from the state it answers: the joints have moved on since by at
        # most v_max times its age (real time: a command answering a state 2 periods old, near
        # v_max, was refused as a position step, and the stream after it too).
        fault = command_fault(q, dq, previous, dt, measured_q, period + age, self.v_max, self.a_max)
        # A command continuous with the joints' own motion is one the motors can follow (what
        # loads a drive is the torque against the motion it has): a controller that started its
        # stream over from the measured velocity, where the joints did not follow the last
        # command (a servo lagging it, a hold), is not a step.
        if (
            fault is not None
            and fault.kind == "acceleration"
            and self.last_accepted is not None
            and command_fault(
                q, dq, measured_dq, period + age, measured_q, period + age, self.v_max, self.a_max
            )
            is None
        ):
            fault = None
        if fault is None:
            self.last_accepted = (stamp, dq)
            return None
        self.last_accepted = None
        self.restarted = "a refused command"
        self._judged = (against, previous.copy(), dt, dq.copy(), stamp)
        return fault

    def explain(self, fault: CommandFault) -> str:
        """What ``fault`` (the last one :meth:`judge` returned) was judged against, for its log line."""
        if self._judged is None:
            return ""
        against, previous, dt, dq, stamp = self._judged
        i = fault.joint
        return (
            f"command stamp {stamp} ns, velocity {dq[i]:.4g} rad/s against {against}: "
            f"{previous[i]:.4g} rad/s, over {dt * 1e3:.3g} ms"
        )
