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
    loop_bench --compare --alongside perception --rate 500 --rounds 4   # beside the camera stream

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

``--alongside perception`` starts, for every run (echo and controller alike), the
``perception`` node and the replay of the recorded 640 x 480 camera stream at 30 Hz
(``lwr_s2_camera``) beside the loop, and prints the node's latency (cloud arrival -> spheres
published p50 / p95 / max), CPU share and rates of the same window with each run
(:mod:`reldist_ros.bench.loop_alongside`; issue #20's target: the controller >= 0.95x the
echo node's answered rate).

A figure, not a test: it depends on the machine and its load.

The library is :mod:`reldist_ros.bench`: loop_options (what a run measures), loop_measure (one
run), load (the target and obstacle load), echo (the echo node), loop_alongside (the
processes beside the loop), loop_rounds (the alternating rounds), loop_tables (the text and
the columns) and sections (``--sections``).
"""

from __future__ import annotations

import argparse
import json
import os
import sys

from reldist_ros.bench.loop_alongside import KINDS as ALONGSIDE_KINDS
from reldist_ros.bench.loop_measure import run_once
from reldist_ros.bench.loop_options import LoopOptions, cpu_list
from reldist_ros.bench.loop_rounds import compare_echo, compare_executors
from reldist_ros.bench.loop_tables import result_lines, sections_lines
from reldist_ros.bench.processes import strip_ros_args
from reldist_ros.bench.sections import SPIN_TAIL, measure_sections
from reldist_ros.nodes.executor import DEFAULT_EXECUTOR, EXECUTOR_KINDS


def main(argv: list[str] | None = None) -> int:
    """Entry point of the ``loop_bench`` executable."""
    argv = strip_ros_args(sys.argv[1:] if argv is None else argv)
    parser = _parser()
    args = parser.parse_args(argv)
    opts = _options(args)
    if args.sections:
        sections = measure_sections(args.robot, args.rate, args.seconds, args.idle)
        print(json.dumps(sections) if args.json else "\n".join(sections_lines(sections)))
        return 0
    if args.compare_executors:
        kinds = [k.strip() for k in args.compare_executors.split(",") if k.strip()]
        unknown = sorted(set(kinds) - set(EXECUTOR_KINDS))
        if not kinds or unknown:
            parser.error(f"--compare-executors: unknown executors {unknown}; known: {list(EXECUTOR_KINDS)}")
        results = compare_executors(opts, kinds, args.rounds)
        if args.json:
            print(json.dumps(results))
        return 0 if all(results.values()) else 1
    if args.compare or args.compare_realtime:
        if args.compare_realtime and not (args.thread_priority or args.cpu_affinity):
            parser.error("--compare-realtime: give --thread-priority and/or --cpu-affinity")
        runs, medians = compare_echo(opts, args.rounds, sys.stderr if args.json else sys.stdout)
        if args.json:  # NaN (a figure the node does not have) as null
            print(
                json.dumps({n: {k: None if v != v else v for k, v in f.items()} for n, f in medians.items()})
            )
        return 0 if all(runs.values()) else 1
    result = run_once(opts)
    if result is None:
        return 1
    print(json.dumps(result) if args.json else "\n".join(result_lines(opts, result)))
    return 0


def _options(args: argparse.Namespace) -> LoopOptions:
    """The run the command line asks for (the real-time flags apply; --compare-realtime: every other run)."""
    return LoopOptions(
        robot=args.robot,
        rate=args.rate,
        seconds=args.seconds,
        obstacles=args.obstacles,
        obstacle_rate=args.obstacle_rate,
        cloud=args.cloud,
        echo=args.echo,
        executor=args.executor,
        cpu_affinity=args.cpu_affinity,
        thread_priority=args.thread_priority,
        sim_cpu_affinity=args.sim_cpu_affinity,
        sim_thread_priority=args.sim_thread_priority,
        realtime=not args.compare_realtime,
        compare_realtime=args.compare_realtime,
        alongside=args.alongside,
    )


def _parser() -> argparse.ArgumentParser:
    """The command line's arguments."""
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
        "--alongside",
        choices=("", *ALONGSIDE_KINDS),
        default="",
        help="beside every run: 'perception' (the perception node on the recorded 640x480 camera stream)",
    )
    _add_realtime_arguments(parser)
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
    return parser


def _add_realtime_arguments(parser: argparse.ArgumentParser) -> None:
    """The real-time settings: the echo's and the controller's, the sim's, and --compare-realtime."""
    parser.add_argument(
        "--cpu-affinity",
        type=cpu_list,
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
        "--sim-cpu-affinity", type=cpu_list, default=[], metavar="CPUS", help="this process's (the sim's)"
    )
    parser.add_argument(
        "--sim-thread-priority", type=int, default=0, metavar="PRIO", help="the sim's executor thread's"
    )
    parser.add_argument(
        "--compare-realtime",
        action="store_true",
        help="--compare, each round also with --thread-priority/--cpu-affinity (and the sim's) applied",
    )


if __name__ == "__main__":
    sys.exit(main())
