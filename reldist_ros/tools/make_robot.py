"""make_robot: a robot file and its parameter file from any URDF (issue #21).

    make_robot --urdf <path or URI> --tip <link> --name <robot> -o <dir>
               [--tool x y z] [--base <link>] [--home q1 ... qn]
               [--joint-limits joint_limits.yaml [--limits-source TEXT]] [--config-dir DIR]
               [--moving-only] [--slack MM] [--spacing MM] [--sphere-cost MM] [--max-spheres N]
    make_robot --report-only <robot file or name>     # the protrusion of its spheres at home
    make_robot --refit <robot file or name> [--rename left_=l_ ...]   # fitted spheres to paste

Writes ``<dir>/<robot>.yaml`` (a robot file as robots/*.yaml) and its ROS parameter file,
``<dir>/<robot>.params.yaml`` beside it (where ``-p robot:=<dir>/<robot>.yaml`` finds it), or
``<config-dir>/<robot>.yaml`` (a package's config/ folder) and prints per link the spheres, the coverage
and the protrusion, the home's conditioning and the times. The pipeline is
:mod:`reldist_ros.robot_setup.make`.
"""

from __future__ import annotations

import argparse
import shlex
import sys
from collections.abc import Sequence
from pathlib import Path

from reldist_ros.bench.processes import strip_ros_args
from reldist_ros.core.config import RobotSpec, load_robot, load_robot_file
from reldist_ros.core.exceptions import ReldistError
from reldist_ros.robot_setup import fit
from reldist_ros.robot_setup.make import MakeOptions, make_robot, refit, sphere_report


def parser() -> argparse.ArgumentParser:
    """The command line."""
    p = argparse.ArgumentParser(prog="make_robot", description=__doc__.split("\n")[0])
    p.add_argument(
        "--urdf", help="the URDF: a path, package://<pkg>/..., example-robot-data://..., pybullet_data://..."
    )
    p.add_argument("--tip", help="the link the tool is on (the chain ends here)")
    p.add_argument("--name", help="the robot's name (letters, digits, _): robot:=<name>")
    p.add_argument("-o", "--out", type=Path, help="the folder the robot file goes in")
    p.add_argument(
        "--config-dir",
        type=Path,
        help="the folder the parameter file goes in as <robot>.yaml (default: <out>/<robot>.params.yaml)",
    )
    p.add_argument(
        "--tool",
        type=float,
        nargs=3,
        default=(0.0, 0.0, 0.0),
        metavar=("X", "Y", "Z"),
        help="[m] the tool tip in the tip frame (the pen axis is the tip frame's z axis)",
    )
    p.add_argument("--base", help="the link the chain starts at (default: the URDF's root)")
    p.add_argument(
        "--home", type=float, nargs="+", metavar="Q", help="[rad] home, chain order (default: chosen)"
    )
    p.add_argument("--joint-limits", help="a MoveIt joint_limits.yaml: acceleration and jerk limits")
    p.add_argument(
        "--limits-source", default="", help="where the joint_limits.yaml's values come from (a citation)"
    )
    p.add_argument(
        "--slack", type=float, default=fit.DEFAULT_SLACK * 1e3, help="[mm] every sample this far inside"
    )
    p.add_argument(
        "--spacing", type=float, default=fit.DEFAULT_SPACING * 1e3, help="[mm] between surface samples"
    )
    p.add_argument(
        "--sphere-cost",
        type=float,
        default=fit.DEFAULT_SPHERE_COST * 1e3,
        help="[mm] the median protrusion one sphere more is worth",
    )
    p.add_argument(
        "--max-spheres", type=int, default=fit.DEFAULT_MAX_SPHERES, help="spheres per link at most"
    )
    p.add_argument(
        "--moving-only",
        action="store_true",
        help="spheres only on the links a chain joint moves (leave out a fixed torso or pedestal)",
    )
    p.add_argument(
        "--report-only", metavar="ROBOT", help="a robot file (or a shipped robot's name): report its spheres"
    )
    p.add_argument(
        "--refit",
        metavar="ROBOT",
        help="a robot file (or a shipped robot's name): print fitted spheres for every link that carries "
        "one (the points: lines to paste over its spheres) and their report",
    )
    p.add_argument(
        "--rename",
        nargs="+",
        default=[],
        metavar="OLD=NEW",
        help="with --refit: name a link's spheres NEW... where the link's name begins OLD (left_=l_)",
    )
    return p


def _load(name: str) -> RobotSpec:
    path = Path(name)
    return load_robot_file(path) if path.suffix == ".yaml" else load_robot(name)


def main(argv: Sequence[str] | None = None) -> int:
    """Entry point: ``ros2 run reldist_ros make_robot ...``."""
    args = parser().parse_args(strip_ros_args(list(sys.argv[1:] if argv is None else argv)))
    try:
        if args.report_only:
            sphere_report(_load(args.report_only))
            return 0
        if args.refit:
            rename = [tuple(item.split("=", 1)) for item in args.rename if "=" in item]
            if len(rename) != len(args.rename):
                print(f"make_robot: --rename {args.rename}: expected OLD=NEW", file=sys.stderr)
                return 2
            options = MakeOptions(
                urdf="",
                tip="",
                name="refit",
                out=Path("."),
                slack=args.slack * 1e-3,
                spacing=args.spacing * 1e-3,
                sphere_cost=args.sphere_cost * 1e-3,
                max_spheres=args.max_spheres,
            )
            lines, _ = refit(_load(args.refit), options, [(a, b) for a, b in rename], log=print)
            print("  points:")
            print("\n".join(lines))
            return 0
        missing = [
            flag
            for flag, v in (
                ("--urdf", args.urdf),
                ("--tip", args.tip),
                ("--name", args.name),
                ("-o", args.out),
            )
            if not v
        ]
        if missing:
            print(f"make_robot: {', '.join(missing)} required (or --report-only)", file=sys.stderr)
            return 2
        command = "make_robot " + " ".join(shlex.quote(a) for a in (sys.argv[1:] if argv is None else argv))
        made = make_robot(
            MakeOptions(
                urdf=args.urdf,
                tip=args.tip,
                name=args.name,
                out=args.out,
                config_dir=args.config_dir,
                tool=(args.tool[0], args.tool[1], args.tool[2]),
                base=args.base,
                home=tuple(args.home) if args.home else None,
                joint_limits=args.joint_limits,
                limits_source=args.limits_source,
                slack=args.slack * 1e-3,
                spacing=args.spacing * 1e-3,
                sphere_cost=args.sphere_cost * 1e-3,
                max_spheres=args.max_spheres,
                moving_only=args.moving_only,
                command=command,
            )
        )
    except ReldistError as exc:
        print(f"make_robot: {exc}", file=sys.stderr)
        return 1
    print(
        f"make_robot: check it with `check_robot {made.robot_file}`, run it with "
        f"`demo --robot {made.robot_file}` (or -p robot:={made.robot_file})"
    )
    return 0


if __name__ == "__main__":
    sys.exit(main())
