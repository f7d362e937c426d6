"""What the parts of the sim node share: the warning throttle, and the node as its loops see it.

The sim node (:mod:`reldist_ros.nodes.sim_node`) holds its jobs in parts of their own: the
command source's claim (:mod:`~reldist_ros.nodes.sim_claim`), the obstacles it is told of
(:mod:`~reldist_ros.nodes.sim_scene`) and its two loops, lock-step and real time
(:mod:`~reldist_ros.nodes.sim_modes`). The loops drive the node through :class:`SimHost`.
"""

from __future__ import annotations

from typing import Any, Protocol

from reldist_ros.core.limits import CommandFault
from reldist_ros.core.robot import FloatArray
from reldist_ros.sim.drive import Command, StrictLimits
from reldist_ros.sim.world import World


class SimHost(Protocol):
    """The sim node as its lock-step and real-time loops see it."""

    world: World
    p: dict[str, Any]  # the parameters now (replaced when a runtime parameter is set)
    stats: dict[str, int]  # the counters of sim/status
    period_steps: int  # physics steps per control period
    command: Command  # the command being executed
    limits: StrictLimits

    def get_logger(self) -> Any:
        """The node's logger."""
        ...

    def get_clock(self) -> Any:
        """The node's clock (real time: the stamps of the states)."""
        ...

    def steps_ns(self, steps: int) -> int:
        """[ns] The time of ``steps`` physics steps."""
        ...

    def step_physics(self, n: int) -> None:
        """Run ``n`` physics steps under :attr:`command`."""
        ...

    def publish_state(self) -> None:
        """Publish the state now (joint_states, /clock in lock-step, clearance)."""
        ...

    def refused_by_limits(self, q: FloatArray, dq: FloatArray, stamp: int) -> CommandFault | None:
        """strict_limits: the limit the command breaks (counted, warned of), else None."""
        ...

    def take_waiting_commands(self) -> None:
        """Take the joint_commands that have arrived and wait in the queue."""
        ...

    def hold_measured(self) -> Command:
        """The fault's hold: the measured position, at rest."""
        ...
