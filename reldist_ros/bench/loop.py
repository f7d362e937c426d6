"""The one ideal loop of the benchmarks and tests: the shipped stack with a perfect servo.

Every period k the state q at t = t0 + k dt is answered by a commander (a core
:class:`~reldist_ros.core.session.Session`, the stack the controller node runs, or the escape
oracle), stamped and received at t as in lock-step; then q <- the command's position: the servo
follows exactly, so what is measured is the controller. Inputs (targets, obstacles) are given
by a callback before each state, as the node's subscriptions deliver them.

A drive refuses what breaks its limits, and so does this loop: a command that is not finite,
or is outside the position or velocity limits, is never integrated (the arm holds; counted in
``refused``). The loop keeps the command stream (the velocities, led by the one it starts
from: rest unless told) and counts the commands whose velocity changed by more than a_max dt
on some joint (``accel_violations``; 0 expected: the session bounds them itself).
"""

from __future__ import annotations

import time
from collections.abc import Callable, Iterable, Iterator
from dataclasses import dataclass
from typing import Any, Protocol

import numpy as np
import numpy.typing as npt

from reldist_ros.core.robot import RobotModel

FloatArray = npt.NDArray[np.float64]

ACCEL_TOLERANCE = 1e-6  # relative: a command with |dv| / dt above a_max (1 + this) is counted
VELOCITY_TOLERANCE = 1e-9  # relative: a command above v_max (1 + this) is refused


class Answer(Protocol):
    """What a commander answers a state with (:class:`reldist_ros.core.command.Command`)."""

    position: FloatArray  # (nv,) [rad]
    velocity: FloatArray  # (nv,) [rad/s]


class Commander(Protocol):
    """What answers the loop's states (:meth:`reldist_ros.core.session.Session.on_state`)."""

    def on_state(
        self,
        q: FloatArray,
        stamp_ns: int,
        now_ns: int,
        answer: bool = True,
        velocity: FloatArray | None = None,
    ) -> Any:
        """The command answering the state ``q`` of ``stamp_ns`` (None: nothing to command yet)."""
        ...


@dataclass(frozen=True)
class LoopStep:
    """One period of the loop: the state, its stamp and the commander's answer."""

    k: int  # period index
    t: float  # [s] k dt (from t0)
    t_ns: int  # [ns] the state's stamp (= its receipt): t0 + round(t 1e9)
    q: FloatArray  # (nv,) [rad] the state answered
    command: Any  # the answer (an :class:`Answer`), None while the commander waits
    wall_start: float  # [s] perf_counter at the call
    wall_time: float  # [s] the call's duration


class IdealLoop:
    """The ideal loop on ``model``'s limits from ``q`` (see the module docstring)."""

    def __init__(
        self,
        commander: Commander,
        model: RobotModel,
        q: FloatArray,
        dt: float,
        *,
        t0_ns: int = 0,
        feed_velocity: bool = False,
        velocity: FloatArray | None = None,
    ) -> None:
        """A loop at period ``dt`` [s] from sim time ``t0_ns``.

        ``feed_velocity``: each state carries the last command's velocity (a drive's measured
        velocity). ``velocity``: the velocity the command stream starts from (rest if None).
        """
        self.commander = commander
        self.model = model
        self.q = q
        self.dt = dt
        self.t0_ns = t0_ns
        self.feed_velocity = feed_velocity
        start = np.zeros(model.nv) if velocity is None else velocity
        self.commands: list[FloatArray] = [start]  # the stream, led by where it starts
        self.refused = 0
        self.accel_violations = 0
        self._dv_max = model.a_max * dt * (1 + ACCEL_TOLERANCE)  # (nv,) [rad/s] a step's largest change
        self._v_max = model.v_max * (1 + VELOCITY_TOLERANCE)

    def run(
        self, steps: Iterable[int], inputs: Callable[[int, float, int], None] | None = None
    ) -> Iterator[LoopStep]:
        """The periods ``steps`` (k): ``inputs(k, t, t_ns)``, the state answered, q integrated."""
        for k in steps:
            t = k * self.dt
            t_ns = self.t0_ns + round(t * 1e9)
            if inputs is not None:
                inputs(k, t, t_ns)
            q = self.q
            velocity = self.commands[-1] if self.feed_velocity else None
            w0 = time.perf_counter()
            command = self.commander.on_state(q, t_ns, t_ns, velocity=velocity)
            w1 = time.perf_counter()
            if command is not None:
                self._take(command)
            yield LoopStep(k, t, t_ns, q, command, w0, w1 - w0)

    def _take(self, command: Answer) -> None:
        """Record the command; integrate it unless a drive would refuse it."""
        m = self.model
        dq = np.array(command.velocity, dtype=float)
        if np.any(np.abs(dq - self.commands[-1]) > self._dv_max):
            self.accel_violations += 1  # counted, not refused: the run goes on as commanded
        self.commands.append(dq)
        q_next = command.position
        if (
            np.all(np.isfinite(q_next))
            and np.all(q_next >= m.q_lower)
            and np.all(q_next <= m.q_upper)
            and np.all(dq >= -self._v_max)
            and np.all(dq <= self._v_max)
        ):
            self.q = q_next
        else:
            self.refused += 1  # never integrate a bad command
