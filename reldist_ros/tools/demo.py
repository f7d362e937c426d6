"""The demo: sim + controller + scenario (or a bag replay) + recorder, then the report.

    demo                                   # lwr_s4_unexpected, lock-step sim time
    demo --scenario baxter_s3_moving_cup
    demo --robot iiwa                      # iiwa_unexpected: a person's arm comes at the forearm
    demo --robot iiwa --scenario iiwa_push # also <robot>_reach, for any robot
    demo --replay bags/lwr_s2_moving       # drive the system from a recorded input bag
    demo --realtime                        # wall-clock sim instead of lock-step

It starts each executable as its own process, found where ``ros2 run`` finds it
(<prefix>/lib/reldist_ros/), with its own ROS_DOMAIN_ID (unless one is set) and
localhost-only discovery; prints progress (sim time, tip error, clearance) while the
scenario runs; stops everything when the scenario (or replay) ends; closes the bag; prints
the report and where the bag and the plots are. There is no ``launch`` package here, so this
is the launch file. A scenario that does not fit the robot (a paper scenario of another robot)
is refused before anything starts: exit code 2, naming the scenarios the robot has.
"""

from __future__ import annotations

import argparse
import re
import sys
from collections import Counter
from collections.abc import Sequence
from pathlib import Path

from reldist_ros.bench.processes import strip_ros_args
from reldist_ros.bench.system import default_output, input_topics, run_system
from reldist_ros.core.config import available_robots, load_robot
from reldist_ros.core.exceptions import ConfigError
from reldist_ros.nodes.record_node import DEFAULT_TOPICS as RUN_TOPICS
from reldist_ros.scenarios import default_scenario, load_scenario, robot_of, scenarios_for
from reldist_ros.tools import report


def _ros_params(argv: Sequence[str]) -> dict[str, str]:
    """``-p name:=value`` pairs after ``--ros-args`` (what ros2 run passes on)."""
    out: dict[str, str] = {}
    if "--ros-args" in argv:
        rest = list(argv[list(argv).index("--ros-args") + 1 :])
        for i, a in enumerate(rest):
            if a == "-p" and i + 1 < len(rest) and ":=" in rest[i + 1]:
                k, v = rest[i + 1].split(":=", 1)
                out[k] = v
    return out


def _scenarios_help() -> str:
    """The scenarios of every installed robot, for --help."""
    lines = ["scenarios, by robot (a paper scenario runs on its own robot only):"]
    lines += [f"  {robot}: {', '.join(scenarios_for(robot))}" for robot in available_robots()]
    lines.append("  any other robot file X: X_reach, X_push, X_unexpected")
    return "\n".join(lines)


def main(argv: list[str] | None = None) -> int:
    """Entry point of the ``demo`` executable."""
    argv = list(sys.argv[1:] if argv is None else argv)
    ros = _ros_params(argv)
    plain = strip_ros_args(argv)
    parser = argparse.ArgumentParser(
        prog="demo",
        description=__doc__.splitlines()[0],
        epilog=_scenarios_help(),
        formatter_class=argparse.RawDescriptionHelpFormatter,
    )
    parser.add_argument(
        "--scenario",
        default=ros.get("scenario"),
        help="a scenario of the robot (below; default: lwr_s4_unexpected, or <robot>_unexpected)",
    )
    parser.add_argument(
        "--replay", type=Path, default=ros.get("replay"), help="an input bag to replay instead"
    )
    parser.add_argument("--robot", default=ros.get("robot"), help="robot (default: the scenario's)")
    parser.add_argument(
        "--output", type=Path, default=ros.get("output"), help="bag folder (default runs/<name>_<time>)"
    )
    parser.add_argument(
        "--realtime", action="store_true", help="wall-clock sim instead of lock-step sim time"
    )
    parser.add_argument("--timeout", type=float, default=600.0, help="wall seconds before giving up")
    parser.add_argument(
        "--inputs-only",
        action="store_true",
        help="record only the input topics (targets, obstacles) and skip the report: makes bags/ files",
    )
    args = parser.parse_args(plain)

    if args.replay is not None:
        label = Path(args.replay).name
        robot = args.robot or robot_of(label) or "lwr"
        scenario = None
        problem = _not_an_input_bag(args.replay, robot)
        if problem is not None:
            print(f"error: {problem}", file=sys.stderr)
            return 2
    else:
        try:  # what the scenario node would refuse, refused before anything starts
            spec = load_robot(args.robot) if args.robot else None
            scenario = args.scenario or default_scenario(spec.name if spec else None)
            sc = load_scenario(scenario, 0, spec)
        except ConfigError as exc:
            print(f"error: {exc}", file=sys.stderr)
            return 2
        label = scenario
        robot = args.robot or sc.robot
        print(f"demo: {scenario} on {robot}: {sc.description} ({sc.duration:.0f} s of sim time)")
    bag = args.output or default_output(label)
    print(f"demo: recording to {bag}; {'real time' if args.realtime else 'lock-step sim time'}")
    topics = input_topics(robot) if args.inputs_only else RUN_TOPICS
    try:
        run = run_system(
            robot,
            bag,
            scenario=scenario,
            replay=args.replay,
            realtime=args.realtime,
            topics=topics,
            timeout=args.timeout,
            progress=lambda line: print(f"demo: {line}", flush=True),
        )
    except FileExistsError as exc:
        print(f"error: {exc}", file=sys.stderr)
        return 2
    if not run.ok:
        for name, p in run.procs.items():
            print(f"--- {name} (exit {p.returncode}) ---\n{p.output()[-3000:]}", file=sys.stderr)
        print("error: the run did not finish", file=sys.stderr)
        return 1
    print(f"demo: finished in {run.wall_time:.1f} s wall; bag {run.bag}")
    for line in node_warnings({name: p.output() for name, p in run.procs.items()}):
        print(f"demo: {line}")
    if args.inputs_only:
        return 0
    return report.main([str(run.bag)])


# rclpy's console lines: "[WARN] [1798177553.830000000] [reldist_sim]: joint_commands: ..."
_LOG_LINE = re.compile(r"\[(WARN|ERROR|FATAL)\] \[[0-9.]+\] \[([^\]]+)\]: (.*)")
_NUMBER = re.compile(r"[-+]?\d+(\.\d+)?(e[-+]?\d+)?")
MAX_WARNINGS = 12  # distinct warnings shown at the end of a run


def node_warnings(outputs: dict[str, str]) -> list[str]:
    """The nodes' warnings and errors of a run, one line each, the same kind counted once.

    ``outputs``: each process's output by name. Lines that differ only in their numbers (a
    throttled warning naming a value) are one kind, shown as its first line with a count;
    at most MAX_WARNINGS kinds, the rest counted. The nodes' own output is shown only when a
    run fails, so without this a refused command or a dropped marker went unseen.
    """
    first: dict[tuple[str, str, str], str] = {}
    counts: Counter[tuple[str, str, str]] = Counter()
    for output in outputs.values():
        for line in output.splitlines():
            m = _LOG_LINE.match(line.strip())
            if m is None:
                continue
            level, node, text = m.groups()
            key = (level, node, _NUMBER.sub("#", text))
            first.setdefault(key, f"[{level}] [{node}]: {text}")
            counts[key] += 1
    lines = [line + (f" ({counts[key]} times)" if counts[key] > 1 else "") for key, line in first.items()]
    if len(lines) > MAX_WARNINGS:
        lines = [*lines[:MAX_WARNINGS], f"... and {len(lines) - MAX_WARNINGS} more kinds of warning"]
    return lines


def _not_an_input_bag(bag: Path, robot: str) -> str | None:
    """Why ``bag`` cannot drive ``robot``'s controller (None: it can).

    Unreadable, or none of the robot's target topics and ``obstacles`` in it (a camera stream
    is perception_bench's).
    """
    from reldist_ros.bag.reader import bag_topics
    from reldist_ros.core.exceptions import ReldistError
    from reldist_ros.nodes.replay_node import resolve_bag

    try:
        topics = {t.lstrip("/") for t in bag_topics(resolve_bag(str(bag)))}
        wanted = set(input_topics(robot))
    except (ReldistError, OSError) as exc:
        return f"--replay {bag}: {exc}"
    if topics & wanted:
        return None
    return (
        f"--replay {bag}: none of {robot}'s input topics ({', '.join(sorted(wanted))}) is in the bag "
        f"(it has {', '.join(sorted(topics)) or 'no topic'}); a camera stream such as lwr_s2_camera "
        "replays into perception_bench, not into the controller"
    )


if __name__ == "__main__":
    sys.exit(main())
