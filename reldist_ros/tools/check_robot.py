"""check_robot: check a robot file the way the tests check the shipped ones (issue 21).

The checks are :mod:`reldist_ros.robot_setup.check`: kinematics, limits, home, Jacobians by
finite differences, sphere enclosure against PyBullet, a closed-loop reach. Prints a PASS/FAIL
table with the figures and the home tip pose; exit status 1 if any check fails (or the file
does not load).

    check_robot lwr                                   # a shipped robot, by name
    check_robot ./panda.yaml                          # a robot file by path
    check_robot package://my_robots/robots/arm.yaml   # or by URI
    check_robot panda.yaml --probes 5000 --seed 3
    check_robot panda.yaml --home-pose                # only the home tip pose, to paste
    check_robot panda.yaml --only enclosure reach --json
"""

from __future__ import annotations

import argparse
import json
import sys

from reldist_ros.bench.processes import strip_ros_args
from reldist_ros.robot_setup.check import CHECKS, CheckOptions, check_robot, format_home, format_report


def main(argv: list[str] | None = None) -> int:
    """Command line: see the module docstring."""
    defaults = CheckOptions()
    ap = argparse.ArgumentParser(prog="check_robot", description=__doc__.split("\n\n")[0])
    ap.add_argument("robot", help="a robot file (path or URI) or a robot's name")
    ap.add_argument(
        "--params", default=None, help="its parameter file (default: <stem>.params.yaml beside it)"
    )
    ap.add_argument(
        "--home-pose", action="store_true", help="print only the home tip pose (targets: at home)"
    )
    ap.add_argument("--only", nargs="+", choices=CHECKS, default=None, help="run only these checks")
    ap.add_argument("--probes", type=int, default=defaults.probes, help="enclosure probes in total")
    ap.add_argument(
        "--configs",
        type=int,
        default=defaults.probe_configs,
        help="configurations the probes are spread over",
    )
    ap.add_argument(
        "--links",
        choices=("auto", "moving", "all"),
        default=defaults.links,
        help="links the spheres must enclose (auto: the moving ones and fixed ones carrying a sphere)",
    )
    ap.add_argument("--seed", type=int, default=defaults.seed)
    ap.add_argument(
        "--reach-offset",
        type=float,
        default=defaults.reach_offset,
        help="[m] target displacement of the reach",
    )
    ap.add_argument("--json", action="store_true", help="the figures as JSON instead of the table")
    args = ap.parse_args(strip_ros_args(sys.argv[1:] if argv is None else argv))
    if args.probes < 1 or args.configs < 1:
        ap.error("--probes and --configs must be >= 1")
    options = CheckOptions(
        probes=args.probes,
        probe_configs=args.configs,
        links=args.links,
        seed=args.seed,
        reach_offset=args.reach_offset,
    )
    result = check_robot(args.robot, options, params=args.params, only=[] if args.home_pose else args.only)
    if args.json:
        print(json.dumps(result.figures(), indent=1, default=str))
    elif args.home_pose and result.passed:
        print(format_home(result.home))
    else:
        print(format_report(result))
    return 0 if result.passed else 1


if __name__ == "__main__":
    sys.exit(main())
