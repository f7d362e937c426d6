"""One run of ``loop_bench``: the sim (real time, in this process) and the controller (its own process).

Two processes, as on a robot: this one runs the ``sim`` node (the same SimNode class as the
executable, in real time, joint_states at ``rate``) and the load node
(:class:`~reldist_ros.bench.load.LoadNode`); the ``controller`` executable, or the echo node
(:mod:`reldist_ros.bench.echo`), runs at the same rate. The figures come from the sim's own
:class:`~reldist_ros.nodes.loop_stats.LoopStats` (hardware side), the controller's
reldist/status, the CPU time of both processes (/proc) and, just before the run, a 2 s busy
loop measuring how much time the machine itself takes away from a running process
(:func:`machine_gaps`).
"""

from __future__ import annotations

import contextlib
import math
import os
import sys
import time
from dataclasses import dataclass
from pathlib import Path
from typing import Any

from reldist_ros.bench.echo import echo_command
from reldist_ros.bench.load import LoadNode
from reldist_ros.bench.loop_alongside import FIRST_SPHERES_TIMEOUT, Alongside, alongside
from reldist_ros.bench.loop_options import LoopOptions
from reldist_ros.bench.processes import Launched, cpu_seconds, ros_command
from reldist_ros.bench.system import isolated_env


def run_once(opts: LoopOptions) -> dict[str, Any] | None:
    """One measurement with ``opts.executor`` in both processes; None if no command came back."""
    floor = machine_gaps(2.0)
    env = isolated_env({"RELDIST_EXECUTOR": opts.executor})
    os.environ.update({k: env[k] for k in ("ROS_DOMAIN_ID", "ROS_AUTOMATIC_DISCOVERY_RANGE")})
    rt: dict[str, Any] = (
        {"cpu_affinity": opts.cpu_affinity, "thread_priority": opts.thread_priority} if opts.realtime else {}
    )
    command = (
        echo_command(opts.robot, rt.get("cpu_affinity", []), rt.get("thread_priority", 0))
        if opts.echo
        else ros_command(
            "controller", params={"robot": opts.robot, "rate": opts.rate, "markers_rate": 0.0, **rt}
        )
    )
    with alongside(opts.alongside, env) as side:
        controller = Launched(command, env=env)
        try:
            result = measure(opts, other_pid=controller.proc.pid, side=side)
        finally:
            controller.stop()
        if result is None:
            print(f"--- controller ---\n{controller.output()[-2000:]}", file=sys.stderr)
            if side is not None:
                print(side.output(), file=sys.stderr)
            print(f"error: no commands received (executor {opts.executor})", file=sys.stderr)
            return None
    result.update(floor, echo=bool(opts.echo), executor=opts.executor, alongside=opts.alongside)
    return result


def machine_gaps(seconds: float) -> dict[str, float]:
    """Fraction of ``seconds`` a busy loop lost in gaps > 1 ms, and the longest gap [ms]."""
    lost, longest = 0.0, 0.0
    t_prev = time.perf_counter()
    end = t_prev + seconds
    while t_prev < end:
        t = time.perf_counter()
        if t - t_prev > 1e-3:
            lost += t - t_prev
            longest = max(longest, t - t_prev)
        t_prev = t
    return {"machine_gap_fraction": lost / seconds, "machine_gap_max_ms": longest * 1e3}


@dataclass(frozen=True)
class _Window:
    """What the measuring window counted: wall and CPU time, the sim's loop and its counters."""

    elapsed: float  # [s]
    cpu: float  # [s] this process
    other_cpu: float  # [s] the controller's (or echo's) process; nan if none
    loop: Any  # the sim's LoopStats summary
    applied: int  # commands the sim applied
    published: int  # states the sim published


def measure(
    opts: LoopOptions, other_pid: int | None = None, side: Alongside | None = None
) -> dict[str, Any] | None:
    """Spin the sim and the load node for ``opts.seconds`` once the loop is up; the figures.

    ``other_pid``: the controller's (or echo's) process, whose CPU time is measured too.
    ``side``: the processes beside the loop (bench/loop_alongside.py), measured in the same window.
    """
    import rclpy
    from diagnostic_msgs.msg import DiagnosticArray

    from reldist_ros.nodes.common import apply_realtime
    from reldist_ros.nodes.executor import make_executor

    ctx = rclpy.Context()
    rclpy.init(context=ctx)
    sim = _sim_node(ctx, opts)
    node = rclpy.create_node("reldist_loop_bench", context=ctx)
    LoadNode(node, opts)
    status: dict[str, str] = {}

    def on_status(msg: Any) -> None:
        if msg.status:
            status.update({kv.key: kv.value for kv in msg.status[0].values})

    node.create_subscription(DiagnosticArray, "reldist/status", on_status, 10)
    if side is not None:
        side.attach(node)
    executor = make_executor(context=ctx, kind=opts.executor)
    executor.add_node(sim)
    executor.add_node(node)
    cpus = os.sched_getaffinity(0)
    if opts.realtime:  # after the machine's busy loop (never at SCHED_FIFO), undone after the run
        apply_realtime(node.get_logger(), opts.sim_cpu_affinity, opts.sim_thread_priority)
    try:
        window = _spin(executor, sim, opts, other_pid, side)
    finally:
        executor.shutdown()
        sim.destroy_node()
        node.destroy_node()
        rclpy.try_shutdown(context=ctx)
        _undo_realtime(opts, cpus)
    if window is None:
        return None
    return _figures(window, status, opts) | ({} if side is None else side.figures())


def _sim_node(ctx: Any, opts: LoopOptions) -> Any:
    """The sim node in real time at ``opts.rate``, in context ``ctx``."""
    from rclpy.parameter import Parameter

    from reldist_ros.nodes.sim_node import SimNode

    return SimNode(
        context=ctx,
        parameter_overrides=[
            Parameter("robot", value=opts.robot),
            Parameter("lockstep", value=False),
            Parameter("publish_rate", value=float(opts.rate)),
            Parameter("physics_rate", value=1000.0),
            Parameter("status_rate", value=0.0),  # its status would reset sim.loop
            # (the echo node answers a state with itself: a loop-timing probe, not a limited stream)
            Parameter("strict_limits", value=False),
        ],
    )


def _spin(
    executor: Any, sim: Any, opts: LoopOptions, other_pid: int | None, side: Alongside | None = None
) -> _Window | None:
    """Wait for the loop to come up, warm up 2 s, then measure ``opts.seconds``; None if it never came up.

    With ``side``, the warm-up lasts until its perception node has published spheres too.
    """
    deadline = time.perf_counter() + 30.0  # wait for the loop to come up
    while sim.stats["applied"] == 0 and time.perf_counter() < deadline:
        executor.spin_once(timeout_sec=0.01)
    if sim.stats["applied"] == 0:
        return None
    end_warmup = time.perf_counter() + 2.0
    side_deadline = end_warmup + FIRST_SPHERES_TIMEOUT
    while time.perf_counter() < end_warmup or (
        side is not None and not side.started() and time.perf_counter() < side_deadline
    ):
        executor.spin_once(timeout_sec=0.01)
    if side is not None and not side.started():
        print(f"error: the perception node published no spheres\n{side.output()}", file=sys.stderr)
        return None
    sim.loop.reset()
    applied0, published0 = sim.stats["applied"], sim.stats["published"]
    cpu0, other0 = cpu_seconds(), cpu_seconds(other_pid) if other_pid else math.nan
    if side is not None:
        side.begin()
    t0 = time.perf_counter()
    while time.perf_counter() - t0 < opts.seconds:
        executor.spin_once(timeout_sec=0.01)
    elapsed = time.perf_counter() - t0
    if side is not None:
        side.end()
    cpu = cpu_seconds() - cpu0
    other_cpu = cpu_seconds(other_pid) - other0 if other_pid else math.nan
    loop = sim.loop.summary()
    applied, published = sim.stats["applied"] - applied0, sim.stats["published"] - published0
    return _Window(elapsed, cpu, other_cpu, loop, applied, published)


def _undo_realtime(opts: LoopOptions, cpus: set[int]) -> None:
    """Every thread back to SCHED_OTHER and this one to ``cpus``, where the run set them."""
    from reldist_ros.nodes.common import thread_ids

    if opts.realtime and opts.sim_thread_priority:  # every thread left, as apply_realtime set them
        for tid in thread_ids():
            with contextlib.suppress(ProcessLookupError):
                os.sched_setscheduler(tid, os.SCHED_OTHER, os.sched_param(0))
    if opts.realtime and opts.sim_cpu_affinity:
        os.sched_setaffinity(0, cpus)  # this thread; the run's other threads have ended


def _figures(w: _Window, status: dict[str, str], opts: LoopOptions) -> dict[str, Any]:
    """The figures of a run from its window ``w`` and the controller's last ``status``."""
    elapsed, loop = w.elapsed, w.loop
    cycles = elapsed * opts.rate
    return {
        "rate_hz": loop.answered / elapsed,
        "state_rate_hz": w.published / elapsed,
        "command_rate_hz": w.applied / elapsed,
        "missed_fraction": max(0.0, 1.0 - loop.answered / cycles),
        "in_period_fraction": loop.in_period_fraction,
        "latency_p50_ms": loop.latency_p50 * 1e3,
        "latency_p99_ms": loop.latency_p99 * 1e3,
        "latency_max_ms": loop.latency_max * 1e3,
        "step_time_us": float(status.get("step_time_us", "nan")),
        "controller_latency_us_p50": float(status.get("latency_us_p50", "nan")),
        "controller_latency_us_p99": float(status.get("latency_us_p99", "nan")),
        "controller_cpu_us_p50": float(status.get("cpu_us_per_cycle_p50", "nan")),
        "controller_cpu_us_p99": float(status.get("cpu_us_per_cycle_p99", "nan")),
        "controller_loop_rate_hz": float(status.get("loop_rate_hz", "nan")),
        "sim_cpu_fraction": w.cpu / elapsed,  # this process: sim + load node
        "controller_cpu_fraction": w.other_cpu / elapsed,
        "obstacles": opts.obstacles,
        "cloud": bool(opts.cloud),
        "seconds": elapsed,
        "host": Path("/etc/hostname").read_text().strip() if Path("/etc/hostname").exists() else "",
    }
