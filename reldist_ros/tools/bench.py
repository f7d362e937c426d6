"""Reproduce Table I: controller step rate against the space size X = M + E.

For each X the robot carries M = 7 virtual points (six collision spheres along the arm and
the pen tip, as in the paper's single-arm example), one target and E - 1 obstacle spheres
scattered around the arm. The influence distance is infinite, so every robot-obstacle edge
is active: the worst case. A step is the full controller step (kinematics, construction of
Phi, Phi*, J, solve, limits). Rates are 1 / median step time on one thread.

Beside every figure: the floor (:class:`Floor`, measured in the same run, interleaved): one
Pinocchio pass with the point Jacobians, the edge arrays of the same space, one damped solve,
and the ratio step / floor. The real-robot rows time the robot file's full model with the
controller node's parameters (make_controller; the default law is the safety layer's QP) at
home, with a moving target and 0, 4 and 50 moving obstacles near the arm (:func:`near_obstacles`):
they give the active obstacle edges, the safety layer's rows (near pairs) and what it did
("none": no pair near, "task": the task step met every row, "qp", "slack", "escape").

    bench              # Table I and the real robots, each with its floor
    bench --json       # JSON list of {X, M, E, edges, rate_hz, floor_hz, ratio, paper_hz, robot, obstacles}
    bench --robots     # Table I only
    bench --sizes 10 100 1000 --robots lwr --obstacles 4
    bench --far 500    # step time of the controller node's set-up with 500 far spheres vs none
    bench --dense      # 400 spheres in and around the arm: step p50/p95/p99/max beside the floor
    bench --dense --robots lwr --spheres 400 --seconds 4 --json

``--far N`` is the load case of loop_bench instead: the robot file's full model and
controller parameters (as the controller node has them), a target, and N moving spheres of
a cloud around the arm but outside the influence distance (loop_bench's cloud), against the
same controller without them. Far spheres add no edge: the step should barely notice them.

``--dense`` is issue #20's dense scene (:mod:`reldist_ros.bench.dense`): a perception cloud of
400 spheres (radius 2-5 cm) in and around the arm, at home and two seeded configurations
(Controller.step, q held), and a blob of 400 spheres pushed at the forearm through the shipped
Session in the ideal loop (Session.on_state), each beside its floor (the same set-up without
the cloud, interleaved), with the damper rows, how the QP ended and where a step's time goes.
Each still case steps for 3 x ``--seconds`` and its floor as long, in rounds; the blob runs
its whole push (about 5 s of sim time).

The library is :mod:`reldist_ros.bench`: table1 (Table I and the text printed here),
robot_steps (the shipped robots, ``--far``), step_timing (timed cases, interleaved) and floor.
"""

from __future__ import annotations

import argparse
import json
import sys

from reldist_ros.bench.dense import (
    CONFIG_SEEDS,
    DENSE_SPHERES,
    dense_lines,
    measure_moving,
    measure_still,
    profile_sections,
)
from reldist_ros.bench.dense import ROBOTS as DENSE_ROBOTS
from reldist_ros.bench.processes import strip_ros_args
from reldist_ros.bench.robot_steps import ROBOT_OBSTACLES, ROBOTS, measure_far, robot_cases
from reldist_ros.bench.table1 import SIZES, bench_model, far_line, json_rows, measure, table_lines


def main(argv: list[str] | None = None) -> int:
    """Entry point of the ``bench`` executable."""
    parser = argparse.ArgumentParser(prog="bench", description=__doc__.splitlines()[0])
    parser.add_argument("--json", action="store_true", help="print a JSON list instead of a table")
    parser.add_argument("--robot", default="lwr", help="robot config name of Table I (default lwr)")
    parser.add_argument("--seconds", type=float, default=1.0, help="measuring time per case [s]")
    parser.add_argument("--sizes", type=int, nargs="*", default=list(SIZES), help="space sizes X")
    parser.add_argument(
        "--robots", nargs="*", default=list(ROBOTS), help="real robots timed alongside (none: Table I only)"
    )
    parser.add_argument(
        "--obstacles", type=int, nargs="*", default=list(ROBOT_OBSTACLES), help="moving obstacles near them"
    )
    parser.add_argument(
        "--far", type=int, metavar="N", help="step time with N far cloud spheres against none (see above)"
    )
    parser.add_argument("--dense", action="store_true", help="the dense scenes of issue #20 (see above)")
    parser.add_argument("--spheres", type=int, default=DENSE_SPHERES, help="--dense: spheres in the cloud")
    args = parser.parse_args(argv if argv is not None else strip_ros_args(sys.argv[1:]))
    if args.dense:
        return _dense(args)
    if args.far is not None:
        far = measure_far(args.robot, args.far, args.seconds)
        print(json.dumps(far) if args.json else far_line(far))
        return 0
    model = bench_model(args.robot)
    rows = measure(model, args.sizes, args.seconds, robot_cases=robot_cases(args.robots, args.obstacles))
    if args.json:
        print(json.dumps(json_rows(rows)))
        return 0
    print("\n".join(table_lines(rows, args.robot, model)))
    return 0


def _dense(args: argparse.Namespace) -> int:
    """``bench --dense``: still cases, the moving blob and a profile of each robot."""
    robots = tuple(r for r in args.robots if r in DENSE_ROBOTS) or DENSE_ROBOTS
    still = measure_still(robots, args.spheres, args.seconds * 2 * len(CONFIG_SEEDS))
    moving = [measure_moving(r, args.spheres) for r in robots]
    profiles = [profile_sections(r, args.spheres) for r in robots]
    if args.json:
        print(json.dumps({"still": still, "moving": moving, "profile": profiles}))
    else:
        print("\n".join(dense_lines(still, moving, profiles)))
    return 0


if __name__ == "__main__":
    sys.exit(main())
