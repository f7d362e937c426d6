"""Loop benchmark: the sim (real time, in this process) and the controller (its own process).

    loop_bench                          # 1 kHz for 10 s
    loop_bench --rate 500 --seconds 20
    loop_bench --obstacles 500 --obstacle-rate 100 --rate 500 --cloud  # the load case of the issue
    loop_bench --obstacles 500 --obstacle-rate 100 --rate 500          # ... as a MarkerArray
    loop_bench --executor events                                       # another executor
    loop_bench --compare-executors events,rclpy --rounds 3             # alternating rounds
    loop_bench --compare --json --rounds 3 --seconds 10                # echo vs controller
    loop_bench --sections --json                                       # where a callback's time goes
    loop_bench --sections --idle spin                                  # ... with the thread kept hot
    loop_bench --compare-realtime --thread-priority 10 --sim-thread-priority 10  # SCHED_FIFO or not

Two processes, as on a robot: this one runs the ``sim`` node (the same SimNode class as the
executable, in real time, joint_states at ``--rate``) and a small node that publishes a
slowly moving target (and optionally ``--obstacles`` spheres refreshed at
``--obstacle-rate``); the ``controller`` executable runs at the same rate. The figures come
from the sim's own :class:`~reldist_ros.nodes.loop_stats.LoopStats` (hardware side):

* achieved rate: commands answering a state within its period, per second;
* missed cycles: 1 - that / (seconds * rate) - a cycle is missed when no command answered its
  state before the next state, or when the sim could not publish the state at all;
* latency: state published -> the command answering it received (matched by header stamp),
  a round trip through two DDS hops and the controller, p50 / p99 / max;
* and the controller's own figures from reldist/status: step time, state -> command p50/p99.

Two floors put the figures in context:

* ``--echo`` runs, in the controller's place, a node that answers each state at once with a
  hold command (same executor, same codec, no control step): what the transport and the
  executors alone cost on this machine;
* before the run, a 2 s busy loop measures how much time the machine itself takes away from a
  running process (gaps > 1 ms between two clock reads: host preemption on a VM). A loop
  cannot be answered while its process is not running.

``--compare`` runs the echo node and the controller alternately (``--rounds`` rounds of
one run each, so a change of the machine's load hits both) and prints a line per run and the
medians; with ``--json`` the medians as ``{"echo": {...}, "controller": {...}}`` with
``answered_hz`` (states answered within their period, per second), ``missed_fraction``,
``p50_ms`` and ``p99_ms`` (round trip), ``cpu_us_per_cycle`` (the process's CPU time, all
threads, per answered state, from /proc) and, for the controller, its own
``cpu_us_per_cycle_p50/p99`` (reldist/status: the executor thread's CPU from a state to its
command), ``step_time_us`` and ``answered_vs_echo``.

``--executor`` picks the executor both processes spin in (``events``:
rclpy.experimental.EventsExecutor, ``rclpy``: SingleThreadedExecutor; default RELDIST_EXECUTOR,
else events). ``--compare-executors`` runs ``--rounds`` rounds, each measuring every listed
executor once (the order rotates from round to round), and prints one line per run and the
median of each executor, so that a change of the machine's load hits them all alike.

``--sections`` runs no loop: the controller node in this process (wall time, a target offset
from the robot file's), fed ``--seconds`` worth of CDR joint states at ``--rate`` straight
into its state callback (no DDS on the way in; commands are published), once back to back
and once with the rest of each period idle (a sleep, as in the loop, where the caches go
cold between two states). It prints the median of each section [us]: decode, positions
(names and values checked), the session's on_state with the controller step in it (and the
step's kinematics, space evaluation, task solve, damper rows), the command's encoding and
publication, what follows it (status when due), and the whole callback. ``--idle spin``
waits by a busy loop instead of the sleep (the thread stays on its CPU), ``--idle tail``
sleeps and spins the last 150 us: whether keeping the thread hot would pay.

Real-time settings, as ros2_control's controller_manager has them: ``--thread-priority`` and
``--cpu-affinity`` are given alike to the echo node and the controller (its ``thread_priority``
and ``cpu_affinity`` parameters: SCHED_FIFO for the executor and DDS threads, the process
pinned),
``--sim-thread-priority`` and ``--sim-cpu-affinity`` to this process (the sim's executor
and DDS threads, after the machine's busy loop, which never runs at SCHED_FIFO). ``--compare-realtime``
is ``--compare`` with each round run twice, with and without them (order alternating), and
prints ``echo``, ``controller``, ``echo_rt`` and ``controller_rt``, each controller with its
``answered_vs_echo`` against the echo of the same settings.

A figure, not a test: it depends on the machine and its load.
"""

from __future__ import annotations

import argparse
import contextlib
import json
import math
import os
import sys
import time
from pathlib import Path
from typing import Any

import numpy as np

from reldist_ros.bench.processes import Launched, ros_command, strip_ros_args
from reldist_ros.bench.system import isolated_env
from reldist_ros.nodes.executor import DEFAULT_EXECUTOR, EXECUTOR_KINDS


def main(argv: list[str] | None = None) -> int:
    """Entry point of the ``loop_bench`` executable."""
    argv = strip_ros_args(sys.argv[1:] if argv is None else argv)
    parser = argparse.ArgumentParser(prog="loop_bench", description=__doc__.splitlines()[0])
    parser.add_argument("--robot", default="lwr")
    parser.add_argument("--rate", type=float, default=1000.0, help="control and joint_states rate [Hz]")
    parser.add_argument("--seconds", type=float, default=10.0, help="measuring time [s]")
    parser.add_argument("--obstacles", type=int, default=0, help="obstacle spheres to stream")
    parser.add_argument("--obstacle-rate", type=float, default=100.0, help="their update rate [Hz]")
    parser.add_argument(
        "--cloud", action="store_true", help="send the obstacles as one PointCloud2 (x, y, z, radius)"
    )
    parser.add_argument(
        "--echo", action="store_true", help="an echo node instead of the controller (the transport floor)"
    )
    parser.add_argument("--echo-node", action="store_true", help=argparse.SUPPRESS)  # the echo itself
    parser.add_argument(
        "--executor",
        choices=EXECUTOR_KINDS,
        default=os.environ.get("RELDIST_EXECUTOR") or DEFAULT_EXECUTOR,
        help="executor of the sim, the load node and the controller (default: RELDIST_EXECUTOR, else events)",
    )
    parser.add_argument(
        "--compare-executors",
        metavar="KINDS",
        help=f"comma-separated executors to measure in alternating rounds, e.g. {','.join(EXECUTOR_KINDS)}",
    )
    parser.add_argument(
        "--compare", action="store_true", help="the echo node and the controller in alternating rounds"
    )
    parser.add_argument("--rounds", type=int, default=3, help="rounds of --compare and --compare-executors")
    parser.add_argument(
        "--cpu-affinity",
        type=_cpu_list,
        default=[],
        metavar="CPUS",
        help="the echo's and the controller's cpu_affinity, e.g. 1 or 0,1 (default: any CPU)",
    )
    parser.add_argument(
        "--thread-priority",
        type=int,
        default=0,
        metavar="PRIO",
        help="the echo's and the controller's thread_priority (SCHED_FIFO 1-99; default 0: off)",
    )
    parser.add_argument(
        "--sim-cpu-affinity", type=_cpu_list, default=[], metavar="CPUS", help="this process's (the sim's)"
    )
    parser.add_argument(
        "--sim-thread-priority", type=int, default=0, metavar="PRIO", help="the sim's executor thread's"
    )
    parser.add_argument(
        "--compare-realtime",
        action="store_true",
        help="--compare, each round also with --thread-priority/--cpu-affinity (and the sim's) applied",
    )
    parser.add_argument(
        "--sections",
        action="store_true",
        help="in-process: the controller's state callback by section, states back to back and spaced",
    )
    parser.add_argument(
        "--idle",
        choices=("sleep", "spin", "tail"),
        default="sleep",
        help="--sections: how the spaced states' thread waits (sleep as the loop; spin: a busy loop; "
        f"tail: sleep, then spin the last {SPIN_TAIL * 1e6:.0f} us)",
    )
    parser.add_argument("--json", action="store_true")
    args = parser.parse_args(argv)
    args.realtime = not args.compare_realtime  # the flags apply (--compare-realtime: every other run)
    if args.echo_node:
        return echo_node(args.robot, args.cpu_affinity, args.thread_priority)
    if args.sections:
        return callback_sections(args)
    if args.compare_executors:
        kinds = [k.strip() for k in args.compare_executors.split(",") if k.strip()]
        unknown = sorted(set(kinds) - set(EXECUTOR_KINDS))
        if not kinds or unknown:
            parser.error(f"--compare-executors: unknown executors {unknown}; known: {list(EXECUTOR_KINDS)}")
        return compare_executors(args, kinds)
    if args.compare or args.compare_realtime:
        if args.compare_realtime and not (args.thread_priority or args.cpu_affinity):
            parser.error("--compare-realtime: give --thread-priority and/or --cpu-affinity")
        return compare_echo(args)
    result = run_once(args)
    if result is None:
        return 1
    if args.json:
        print(json.dumps(result))
    else:
        print_result(args, result)
    return 0


SECTIONS = (  # (label, owner path from the node, method): timed by wrapping the method
    ("decode", "_codec", "decode"),
    ("positions", "mapper", "positions"),
    ("session.on_state", "session", "on_state"),
    ("step", "session.ctrl", "step"),
    ("step.kinematics", "session.ctrl.model", "compute"),
    ("step.evaluate", "session.ctrl.space", "evaluate"),
    ("step.solve", "session.ctrl", "_solve"),
    ("step.damper_rows", "session.ctrl", "damper_rows"),
    ("answered", "", "_answered"),
    ("publish_command", "", "_publish_command"),
    ("publish", "_cmd_pub", "publish"),
    ("after_command", "", "_after_command"),
    ("callback", "", "_on_joint_state"),
)


def _cpu_list(text: str) -> list[int]:
    """``0,2-3`` (taskset -c) as [0, 2, 3]."""
    cpus: list[int] = []
    try:
        for part in filter(None, text.split(",")):
            lo, _, hi = part.partition("-")
            cpus.extend(range(int(lo), int(hi or lo) + 1))
    except ValueError:
        raise argparse.ArgumentTypeError(f"{text!r} is not a CPU list such as 1 or 0,2-3") from None
    return cpus


def callback_sections(args: argparse.Namespace) -> int:
    """``--sections``: the median time of each part of the controller's state callback [us]."""
    import rclpy
    from geometry_msgs.msg import PoseStamped
    from rclpy.parameter import Parameter

    from reldist_ros.nodes.cdr import JointStateCodec
    from reldist_ros.nodes.controller_node import ControllerNode

    env = isolated_env({})
    os.environ.update({k: env[k] for k in ("ROS_DOMAIN_ID", "ROS_AUTOMATIC_DISCOVERY_RANGE")})
    context = rclpy.Context()
    rclpy.init(context=context)
    node = ControllerNode(
        context=context,
        parameter_overrides=[
            Parameter("robot", value=args.robot),
            Parameter("rate", value=float(args.rate)),
            Parameter("markers_rate", value=0.0),
        ],
    )
    try:
        times: dict[str, list[float]] = {label: [] for label, _, _ in SECTIONS}
        for label, path, name in SECTIONS:
            owner: Any = node
            for part in filter(None, path.split(".")):
                owner = getattr(owner, part)
            setattr(owner, name, _timed(getattr(owner, name), times[label]))
        target = node.spec.targets[0]
        pose = PoseStamped()
        pose.header.frame_id = node.p["world_frame"]
        x, y, z = (float(v) for v in np.add(target.position, [0.05, 0.05, -0.05]))
        pose.pose.position.x, pose.pose.position.y, pose.pose.position.z = x, y, z
        pose.pose.orientation.w = 1.0
        pose.header.stamp.sec, pose.header.stamp.nanosec = divmod(time.time_ns(), 1_000_000_000)
        node._on_target(target.name, pose)
        codec = JointStateCodec(node.model.joint_names)
        period = 1.0 / args.rate
        n = max(200, int(args.seconds * args.rate))
        out: dict[str, dict[str, float]] = {}
        for spaced in (False, True):
            for v in times.values():
                v.clear()
            q = node.model.home.copy()
            for _ in range(n):
                data = codec.encode(time.time_ns(), q, np.zeros_like(q))
                t0 = time.perf_counter()
                node._last_tick_perf = 0.0  # answer every state
                node._on_joint_state(data)
                if node._last_cmd is not None:
                    q = node._last_cmd.position
                if spaced:
                    idle(max(0.0, period - (time.perf_counter() - t0)), args.idle)
            skip = n // 10  # the first ones load what a run has loaded long before
            out["spaced" if spaced else "back_to_back"] = {
                label: round(float(np.median(v[skip:])) * 1e6, 1) for label, v in times.items() if v[skip:]
            }
    finally:
        node.destroy_node()
        rclpy.try_shutdown(context=context)
    if args.json:
        print(json.dumps({"robot": args.robot, "rate_hz": args.rate, "states": n, "idle": args.idle, **out}))
        return 0
    print(
        f"loop_bench --sections {args.robot}: the controller's state callback in this process, "
        f"{n} states back to back and spaced at {args.rate:.0f} Hz (idle: {args.idle}); "
        f"median per section [us], load {os.getloadavg()[0]:.1f}"
    )
    print(f"{'section':>20} {'back to back':>13} {'spaced':>8}")
    for label in out["back_to_back"]:
        print(f"{label:>20} {out['back_to_back'][label]:>13.1f} {out['spaced'].get(label, math.nan):>8.1f}")
    return 0


def idle(seconds: float, how: str) -> None:
    """Wait ``seconds`` as ``how`` says (``--idle``).

    ``sleep``; ``spin``: a busy loop (the thread stays on its CPU); ``tail``: sleep, then spin
    the last :data:`SPIN_TAIL` s.
    """
    end = time.perf_counter() + seconds
    if how == "sleep" or (how == "tail" and seconds > SPIN_TAIL):
        time.sleep(seconds if how == "sleep" else seconds - SPIN_TAIL)
    while time.perf_counter() < end:
        pass


SPIN_TAIL = 150e-6  # [s] --idle tail


def _timed(method: Any, into: list[float]) -> Any:
    """``method`` appending its wall time [s] to ``into`` at every call."""

    def timed(*a: Any, **k: Any) -> Any:
        t0 = time.perf_counter()
        try:
            return method(*a, **k)
        finally:
            into.append(time.perf_counter() - t0)

    return timed


def run_once(args: argparse.Namespace) -> dict[str, Any] | None:
    """One measurement with ``args.executor`` in both processes; None if no command came back."""
    floor = machine_gaps(2.0)
    env = isolated_env({"RELDIST_EXECUTOR": args.executor})
    os.environ.update({k: env[k] for k in ("ROS_DOMAIN_ID", "ROS_AUTOMATIC_DISCOVERY_RANGE")})
    rt = {"cpu_affinity": args.cpu_affinity, "thread_priority": args.thread_priority} if args.realtime else {}
    command = (
        [sys.executable, "-m", "reldist_ros.tools.loop_bench", "--echo-node", "--robot", args.robot]
        + [f"--cpu-affinity={','.join(map(str, rt.get('cpu_affinity', [])))}"]
        + [f"--thread-priority={rt.get('thread_priority', 0)}"]
        if args.echo
        else ros_command(
            "controller", params={"robot": args.robot, "rate": args.rate, "markers_rate": 0.0, **rt}
        )
    )
    controller = Launched(command, env=env)
    try:
        result = measure(args, other_pid=controller.proc.pid)
    finally:
        controller.stop()
    if result is None:
        print(f"--- controller ---\n{controller.output()[-2000:]}", file=sys.stderr)
        print(f"error: no commands received (executor {args.executor})", file=sys.stderr)
        return None
    result.update(floor, echo=bool(args.echo), executor=args.executor)
    return result


COMPARED = (  # (key, label, scale, format) of the --compare-executors table
    ("rate_hz", "rate Hz", 1.0, "{:8.1f}"),
    ("missed_fraction", "missed %", 100.0, "{:8.2f}"),
    ("latency_p50_ms", "rt p50 ms", 1.0, "{:9.3f}"),
    ("latency_p99_ms", "rt p99 ms", 1.0, "{:9.3f}"),
    ("controller_latency_us_p50", "ctl p50 us", 1.0, "{:10.0f}"),
    ("controller_latency_us_p99", "ctl p99 us", 1.0, "{:10.0f}"),
    ("sim_cpu_fraction", "sim CPU %", 100.0, "{:9.1f}"),
    ("controller_cpu_fraction", "ctl CPU %", 100.0, "{:9.1f}"),
    ("machine_gap_fraction", "host lost %", 100.0, "{:11.1f}"),
)


def compare_executors(args: argparse.Namespace, kinds: list[str]) -> int:
    """``--rounds`` rounds over ``kinds`` (rotating order); a line per run and the medians."""
    results: dict[str, list[dict[str, Any]]] = {k: [] for k in kinds}
    header = f"{'round':>5} {'executor':>8} " + " ".join(
        f"{label:>{len(fmt.format(0))}}" for _, label, _, fmt in COMPARED
    )
    print(
        f"loop_bench {args.robot}: {args.rate:.0f} Hz, {args.seconds:.0f} s per run, "
        f"{args.obstacles} obstacles, executors {kinds}, {args.rounds} rounds"
        + (", ECHO node instead of the controller" if args.echo else ""),
        flush=True,
    )
    print(header, flush=True)
    for r in range(args.rounds):
        for kind in kinds[r % len(kinds) :] + kinds[: r % len(kinds)]:
            args.executor = kind
            result = run_once(args)
            if result is None:
                print(f"{r:>5} {kind:>8} no commands received", flush=True)
                continue
            results[kind].append(result)
            cells = " ".join(fmt.format(scale * result[key]) for key, _, scale, fmt in COMPARED)
            print(f"{r:>5} {kind:>8} {cells}", flush=True)
    print("median:")
    for kind, runs in results.items():
        if runs:
            cells = " ".join(
                fmt.format(scale * float(np.median([run[key] for run in runs])))
                for key, _, scale, fmt in COMPARED
            )
            print(f"{'':>5} {kind:>8} {cells}  ({len(runs)} runs)")
    if args.json:
        print(json.dumps(results))
    return 0 if all(results.values()) else 1


COMPARE_KEYS = (  # (JSON key, label, format) of --compare
    ("answered_hz", "answered Hz", "{:11.1f}"),
    ("missed_fraction", "missed", "{:7.3f}"),
    ("p50_ms", "p50 ms", "{:7.3f}"),
    ("p99_ms", "p99 ms", "{:7.3f}"),
    ("cpu_us_per_cycle", "CPU us/cycle", "{:12.0f}"),
    ("cpu_us_per_cycle_p50", "ctl CPU p50", "{:11.0f}"),
    ("cpu_us_per_cycle_p99", "ctl CPU p99", "{:11.0f}"),
    ("step_time_us", "step us", "{:7.0f}"),
    ("machine_gap_fraction", "host lost", "{:9.3f}"),
)


def compare_figures(result: dict[str, Any], rate: float) -> dict[str, float]:
    """The --compare figures of one run."""
    answered = result["rate_hz"]
    nan = math.nan
    own = not result.get("echo", False)  # an echo run has no controller status (a stale one is not its)
    return {
        "answered_hz": answered,
        "missed_fraction": result["missed_fraction"],
        "p50_ms": result["latency_p50_ms"],
        "p99_ms": result["latency_p99_ms"],
        # The process's CPU per answered state (both nodes, same measure).
        "cpu_us_per_cycle": result["controller_cpu_fraction"] / answered * 1e6 if answered > 0 else math.nan,
        "cpu_us_per_cycle_p50": result.get("controller_cpu_us_p50", nan) if own else nan,
        "cpu_us_per_cycle_p99": result.get("controller_cpu_us_p99", nan) if own else nan,
        "step_time_us": result["step_time_us"] if own else nan,
        "machine_gap_fraction": result["machine_gap_fraction"],
        "rate_hz": rate,
    }


def compare_echo(args: argparse.Namespace) -> int:
    """``--rounds`` rounds, each running the echo node and the controller once (order alternating)."""
    names = ["echo", "controller"] + (["echo_rt", "controller_rt"] if args.compare_realtime else [])
    runs: dict[str, list[dict[str, float]]] = {n: [] for n in names}
    out = sys.stderr if args.json else sys.stdout
    print(
        f"loop_bench {args.robot}: {args.rate:.0f} Hz, {args.seconds:.0f} s per run, "
        f"{args.obstacles} obstacles, executor {args.executor}, echo and controller alternately, "
        f"{args.rounds} rounds; {realtime_text(args)}, load {os.getloadavg()[0]:.2f}",
        file=out,
        flush=True,
    )
    header = " ".join(f"{label:>{len(fmt.format(0))}}" for _, label, fmt in COMPARE_KEYS)
    print(f"{'round':>5} {'node':>13} {header}", file=out, flush=True)
    for r in range(args.rounds):
        order = ["echo", "controller"] if r % 2 == 0 else ["controller", "echo"]
        if args.compare_realtime:  # the real-time settings on and off, alternating too
            order = [f"{n}_rt" for n in order] + order if r % 2 else order + [f"{n}_rt" for n in order]
        for name in order:
            args.echo = name.startswith("echo")
            args.realtime = name.endswith("_rt") or not args.compare_realtime
            result = run_once(args)
            if result is None:
                print(f"{r:>5} {name:>13} no commands received", file=out, flush=True)
                continue
            fig = compare_figures(result, args.rate)
            runs[name].append(fig)
            cells = " ".join(fmt.format(fig[key]) for key, _, fmt in COMPARE_KEYS)
            print(f"{r:>5} {name:>13} {cells}", file=out, flush=True)
    medians = {
        name: {k: float(np.median([f[k] for f in figs])) for k in figs[0]} | {"runs": len(figs)}
        for name, figs in runs.items()
        if figs
    }
    for suffix in ("", "_rt"):
        if f"echo{suffix}" in medians and f"controller{suffix}" in medians:
            medians[f"controller{suffix}"]["answered_vs_echo"] = (
                medians[f"controller{suffix}"]["answered_hz"] / medians[f"echo{suffix}"]["answered_hz"]
            )
    print("median:", file=out)
    for name, fig in medians.items():
        cells = " ".join(fmt.format(fig[key]) for key, _, fmt in COMPARE_KEYS)
        print(f"{'':>5} {name:>13} {cells}  ({fig['runs']} runs)", file=out)
    for name in ("controller", "controller_rt"):
        if "answered_vs_echo" in medians.get(name, {}):
            print(f"{name} / echo{name[10:]} answered: {medians[name]['answered_vs_echo']:.3f}", file=out)
    print(f"load average at the end: {' '.join(f'{x:.2f}' for x in os.getloadavg())}", file=out)
    if args.json:  # NaN (a figure the node does not have) as null
        print(json.dumps({n: {k: None if v != v else v for k, v in f.items()} for n, f in medians.items()}))
    return 0 if all(runs.values()) else 1


def realtime_text(args: argparse.Namespace) -> str:
    """The real-time settings of a run in words."""
    if not (args.thread_priority or args.cpu_affinity or args.sim_thread_priority or args.sim_cpu_affinity):
        return "no real-time settings"
    return (
        ("every other run " if args.compare_realtime else "")
        + f"echo/controller thread_priority {args.thread_priority} "
        f"cpu_affinity {args.cpu_affinity or 'any'}, sim thread_priority {args.sim_thread_priority} "
        f"cpu_affinity {args.sim_cpu_affinity or 'any'}"
    )


def print_result(args: argparse.Namespace, result: dict[str, Any]) -> None:
    """The figures of one run, as text."""
    print(
        f"loop_bench {args.robot}: target {args.rate:.0f} Hz for {result['seconds']:.1f} s, "
        f"{args.obstacles} obstacles at {args.obstacle_rate:.0f} Hz"
        + (" (PointCloud2)" if args.cloud and args.obstacles else "")
        + (", ECHO node instead of the controller" if args.echo else "")
        + f", executor {args.executor}"
    )
    print(
        f"  machine: a busy loop lost {100 * result['machine_gap_fraction']:.1f} % of 2 s in gaps > 1 ms "
        f"(longest {result['machine_gap_max_ms']:.1f} ms) just before the run"
    )
    print(f"  achieved rate      {result['rate_hz']:9.1f} Hz  (states {result['state_rate_hz']:.1f} Hz)")
    print(
        f"  missed cycles      {100 * result['missed_fraction']:9.2f} %  "
        f"(answered within their period: {100 * result['in_period_fraction']:.1f} % of the states)"
    )
    print(
        f"  round trip p50 / p99 / max  {result['latency_p50_ms']:.3f} / "
        f"{result['latency_p99_ms']:.3f} / {result['latency_max_ms']:.3f} ms"
        "  (state published -> its command received)"
    )
    print(
        f"  CPU: sim + load {100 * result['sim_cpu_fraction']:.1f} %, "
        f"{'echo' if args.echo else 'controller'} {100 * result['controller_cpu_fraction']:.1f} % of one core"
    )
    if not args.echo:
        print(
            f"  in the controller: step {result['step_time_us']:.0f} us, state -> command "
            f"p50 / p99 {result['controller_latency_us_p50']:.0f} / "
            f"{result['controller_latency_us_p99']:.0f} us"
        )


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


def echo_node(robot: str, cpu_affinity: list[int], thread_priority: int) -> int:
    """Answer every joint_states at once with a hold command of its stamp (``--echo``).

    ``cpu_affinity`` and ``thread_priority`` as the controller's parameters of those names.
    """
    import rclpy
    from rclpy.node import Node
    from sensor_msgs.msg import JointState

    from reldist_ros.core.config import load_robot
    from reldist_ros.core.exceptions import InvalidInput
    from reldist_ros.nodes.cdr import JointStateCodec
    from reldist_ros.nodes.common import apply_realtime, run_node
    from reldist_ros.nodes.inputs import JointStateMapper

    joints = load_robot(robot).joints
    codec, mapper = JointStateCodec(joints), JointStateMapper(joints, joints)
    zero = np.zeros(len(joints))

    def make() -> Node:
        node = rclpy.create_node("reldist_loop_echo")
        pub = node.create_publisher(JointState, "joint_commands", 10)

        def on_state(data: bytes) -> None:
            try:
                msg = codec.decode(data)
                pub.publish(codec.encode(msg.stamp_ns, mapper.positions(msg.name, msg.position), zero))
            except InvalidInput:
                pass

        node.create_subscription(JointState, "joint_states", on_state, 10, raw=True)
        apply_realtime(node.get_logger(), cpu_affinity, thread_priority)
        return node

    return run_node(make, [])


class LoadNode:
    """Publishes the moving target and the obstacle load (a node of this process)."""

    def __init__(self, node: Any, args: argparse.Namespace) -> None:
        """Create the publishers and timers on ``node``."""
        from geometry_msgs.msg import PoseStamped
        from sensor_msgs.msg import PointCloud2, PointField
        from visualization_msgs.msg import Marker, MarkerArray

        from reldist_ros.core.config import load_robot

        self.node, self.args = node, args
        self.target = load_robot(args.robot).targets[0]
        self.t_start = time.perf_counter()
        self.pose = PoseStamped()
        self.pose.header.frame_id = "world"
        o = self.pose.pose.orientation
        o.x, o.y, o.z, o.w = self.target.orientation
        self.target_pub = node.create_publisher(PoseStamped, self.target.topic, 10)
        rng = np.random.default_rng(0)
        n = args.obstacles
        self.cloud = rng.uniform(-1.0, 1.0, (n, 3)) * [1.5, 1.5, 0.5] + [0.0, 0.0, 1.2]
        self.cloud[:, 0] += np.sign(self.cloud[:, 0]) * 0.8  # off the arm: this is a load test
        self.points = np.zeros(n, dtype=[("x", "<f4"), ("y", "<f4"), ("z", "<f4"), ("r", "<f4")])
        self.points["x"], self.points["y"], self.points["r"] = self.cloud[:, 0], self.cloud[:, 1], 0.05
        self.cloud_msg = PointCloud2(height=1, width=n, point_step=16, row_step=16 * n, is_dense=True)
        self.cloud_msg.header.frame_id = "world"
        self.cloud_msg.fields = [
            PointField(name=f, offset=4 * i, datatype=PointField.FLOAT32, count=1)
            for i, f in enumerate(("x", "y", "z", "radius"))
        ]
        self.markers = MarkerArray()
        if not args.cloud:  # the markers are built only when they are what gets sent
            for i, c in enumerate(self.cloud):
                m = Marker(ns="load", id=i, type=Marker.SPHERE, action=Marker.ADD)
                m.header.frame_id = "world"
                m.pose.position.x, m.pose.position.y = float(c[0]), float(c[1])
                m.pose.orientation.w = 1.0
                m.scale.x = m.scale.y = m.scale.z = 0.1
                self.markers.markers.append(m)
        self.cloud_pub = node.create_publisher(PointCloud2, "obstacle_cloud", 10)
        self.marker_pub = node.create_publisher(MarkerArray, "obstacles", 10)
        node.create_timer(0.02, self.publish_target)
        if n:
            node.create_timer(1.0 / args.obstacle_rate, self.publish_obstacles)

    def publish_target(self) -> None:
        """The target's start pose, swaying 5 cm sideways."""
        t = time.perf_counter() - self.t_start
        p = np.array(self.target.position) + [0.0, 0.05 * math.sin(0.5 * t), 0.0]
        pos = self.pose.pose.position
        pos.x, pos.y, pos.z = (float(v) for v in p)
        self.target_pub.publish(self.pose)

    def publish_obstacles(self) -> None:
        """All spheres, each bobbing 2 cm."""
        t = time.perf_counter() - self.t_start
        z = self.cloud[:, 2] + 0.02 * np.sin(t + np.arange(len(self.cloud)))
        if self.args.cloud:
            self.points["z"] = z
            self.cloud_msg.data = self.points.tobytes()
            self.cloud_pub.publish(self.cloud_msg)
            return
        for m, zi in zip(self.markers.markers, z.tolist(), strict=True):
            m.pose.position.z = zi
        self.marker_pub.publish(self.markers)


def cpu_seconds(pid: int | None = None) -> float:
    """CPU time (user + system) [s] of process ``pid`` (None: this one) so far; nan if unknown."""
    if pid is None:
        return time.process_time()
    try:
        fields = Path(f"/proc/{pid}/stat").read_text().rsplit(")", 1)[1].split()
        return (int(fields[11]) + int(fields[12])) / os.sysconf("SC_CLK_TCK")  # utime, stime
    except (OSError, IndexError, ValueError):
        return math.nan


def measure(args: argparse.Namespace, other_pid: int | None = None) -> dict[str, Any] | None:
    """Spin the sim and the load node for ``args.seconds`` once the loop is up; the figures.

    ``other_pid``: the controller's (or echo's) process, whose CPU time is measured too.
    """
    import rclpy
    from diagnostic_msgs.msg import DiagnosticArray
    from rclpy.parameter import Parameter

    from reldist_ros.nodes.common import apply_realtime, thread_ids
    from reldist_ros.nodes.executor import make_executor
    from reldist_ros.nodes.sim_node import SimNode

    ctx = rclpy.Context()
    rclpy.init(context=ctx)
    sim = SimNode(
        context=ctx,
        parameter_overrides=[
            Parameter("robot", value=args.robot),
            Parameter("lockstep", value=False),
            Parameter("publish_rate", value=float(args.rate)),
            Parameter("physics_rate", value=1000.0),
            Parameter("status_rate", value=0.0),  # its status would reset sim.loop
            # (the echo node answers a state with itself: a loop-timing probe, not a limited stream)
            Parameter("strict_limits", value=False),
        ],
    )
    node = rclpy.create_node("reldist_loop_bench", context=ctx)
    LoadNode(node, args)
    status: dict[str, str] = {}

    def on_status(msg: Any) -> None:
        if msg.status:
            status.update({kv.key: kv.value for kv in msg.status[0].values})

    node.create_subscription(DiagnosticArray, "reldist/status", on_status, 10)
    executor = make_executor(context=ctx, kind=args.executor)
    executor.add_node(sim)
    executor.add_node(node)
    cpus = os.sched_getaffinity(0)
    if args.realtime:  # after the machine's busy loop (never at SCHED_FIFO), undone after the run
        apply_realtime(node.get_logger(), args.sim_cpu_affinity, args.sim_thread_priority)
    try:
        deadline = time.perf_counter() + 30.0  # wait for the loop to come up
        while sim.stats["applied"] == 0 and time.perf_counter() < deadline:
            executor.spin_once(timeout_sec=0.01)
        if sim.stats["applied"] == 0:
            return None
        end_warmup = time.perf_counter() + 2.0
        while time.perf_counter() < end_warmup:
            executor.spin_once(timeout_sec=0.01)
        sim.loop.reset()
        applied0, published0 = sim.stats["applied"], sim.stats["published"]
        cpu0, other0 = cpu_seconds(), cpu_seconds(other_pid) if other_pid else math.nan
        t0 = time.perf_counter()
        while time.perf_counter() - t0 < args.seconds:
            executor.spin_once(timeout_sec=0.01)
        elapsed = time.perf_counter() - t0
        cpu = cpu_seconds() - cpu0
        other_cpu = cpu_seconds(other_pid) - other0 if other_pid else math.nan
        loop = sim.loop.summary()
        applied, published = sim.stats["applied"] - applied0, sim.stats["published"] - published0
    finally:
        executor.shutdown()
        sim.destroy_node()
        node.destroy_node()
        rclpy.try_shutdown(context=ctx)
        if args.realtime and args.sim_thread_priority:  # every thread left, as apply_realtime set them
            for tid in thread_ids():
                with contextlib.suppress(ProcessLookupError):
                    os.sched_setscheduler(tid, os.SCHED_OTHER, os.sched_param(0))
        if args.realtime and args.sim_cpu_affinity:
            os.sched_setaffinity(0, cpus)  # this thread; the run's other threads have ended
    cycles = elapsed * args.rate
    return {
        "rate_hz": loop.answered / elapsed,
        "state_rate_hz": published / elapsed,
        "command_rate_hz": applied / elapsed,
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
        "sim_cpu_fraction": cpu / elapsed,  # this process: sim + load node
        "controller_cpu_fraction": other_cpu / elapsed,
        "obstacles": args.obstacles,
        "cloud": bool(args.cloud),
        "seconds": elapsed,
        "host": Path("/etc/hostname").read_text().strip() if Path("/etc/hostname").exists() else "",
    }


if __name__ == "__main__":
    sys.exit(main())
