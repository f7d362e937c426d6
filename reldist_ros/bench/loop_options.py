"""What one run of ``loop_bench`` measures: :class:`LoopOptions`, and CPU lists as taskset reads them.

The loop here is the sim <-> controller loop over DDS (the sim in this process, the
controller or the echo node in its own: :mod:`reldist_ros.bench.loop_measure`), not the ideal
loop of :mod:`reldist_ros.bench.loop`.
"""

from __future__ import annotations

import argparse
from dataclasses import dataclass, field

from reldist_ros.nodes.executor import DEFAULT_EXECUTOR


@dataclass(frozen=True)
class LoopOptions:
    """One loop run: the robot, the rates, the load and the real-time settings."""

    robot: str = "lwr"
    rate: float = 1000.0  # [Hz] control and joint_states rate
    seconds: float = 10.0  # [s] measuring time
    obstacles: int = 0  # obstacle spheres to stream
    obstacle_rate: float = 100.0  # [Hz] their update rate
    cloud: bool = False  # the obstacles as one PointCloud2 (x, y, z, radius), else a MarkerArray
    echo: bool = False  # the echo node instead of the controller (the transport floor)
    executor: str = DEFAULT_EXECUTOR  # of the sim, the load node and the controller
    cpu_affinity: list[int] = field(default_factory=list)  # the echo's and the controller's
    thread_priority: int = 0  # the echo's and the controller's (SCHED_FIFO 1-99; 0: off)
    sim_cpu_affinity: list[int] = field(default_factory=list)  # this process's (the sim's)
    sim_thread_priority: int = 0  # the sim's executor thread's
    realtime: bool = True  # the real-time settings above apply to this run
    compare_realtime: bool = False  # --compare-realtime: every other run with them
    alongside: str = ""  # processes beside the loop in every run ("perception"; bench/loop_alongside.py)


def cpu_list(text: str) -> list[int]:
    """``0,2-3`` (taskset -c) as [0, 2, 3].

    Raises:
        argparse.ArgumentTypeError: ``text`` is not such a list (the command lines' type).
    """
    cpus: list[int] = []
    try:
        for part in filter(None, text.split(",")):
            lo, _, hi = part.partition("-")
            cpus.extend(range(int(lo), int(hi or lo) + 1))
    except ValueError:
        raise argparse.ArgumentTypeError(f"{text!r} is not a CPU list such as 1 or 0,2-3") from None
    return cpus
