"""Reproduce Table I: controller step rate against the space size X = M + E.

For each X the robot carries M = 7 virtual points (six collision spheres along the arm and
the pen tip, as in the paper's single-arm example), one target and E - 1 obstacle spheres
scattered around the arm. The influence distance is infinite, so every robot-obstacle edge
is active: the worst case. A step is the full controller step (kinematics, construction of
Phi, Phi*, J, solve, limits). Rates are 1 / median step time on one thread.

    bench              # table
    bench --json       # JSON list of {X, M, E, edges, rate_hz, paper_hz}
    bench --far 500    # step time of the controller node's set-up with 500 far spheres vs none

``--far N`` is the load case of loop_bench instead: the robot file's full model and
controller parameters (as the controller node has them), a target, and N moving spheres of
a cloud around the arm but outside the influence distance (loop_bench's cloud), against the
same controller without them. Far spheres add no edge: the step should barely notice them.
"""

from __future__ import annotations

import argparse
import json
import os
import sys
import time
from dataclasses import replace
from typing import Any

import numpy as np
import numpy.typing as npt

from reldist_ros.core.config import load_robot
from reldist_ros.core.controller import Controller, make_controller
from reldist_ros.core.robot import RobotModel
from reldist_ros.core.space import RelativeDistanceSpace
from reldist_ros.tools.launch import strip_ros_args

FloatArray = npt.NDArray[np.float64]

PAPER_HZ = {10: 750.0, 20: 630.0, 30: 600.0, 50: 490.0, 70: 350.0, 100: 215.0}  # Table I, 3 GHz Core 2 Quad
SIZES = (10, 20, 30, 50, 70, 100, 300, 1000)
M_POINTS = 7
DT = 0.002  # [s]


def bench_model(robot: str) -> RobotModel:
    """The robot with M = 7 points: six collision spheres spread along the arm + the tool tip."""
    spec = load_robot(robot)
    tip_goal = next(g for g in spec.goals if g.name == spec.report.tip_goal)
    collision = [p for p in spec.points if p.radius > 0]
    pick = np.linspace(0, len(collision) - 1, M_POINTS - 1).round().astype(int)
    points = tuple(collision[i] for i in pick) + (spec.points[spec.point_index(tip_goal.point)],)
    return RobotModel(replace(spec, points=points, goals=(tip_goal,), link_edges=()))


def setup(model: RobotModel, x: int, seed: int = 0) -> Controller:
    """A controller on ``model`` with space size ``x``: 1 target and x - M - 1 obstacles."""
    e = x - model.num_points  # E: 1 target + (E - 1) obstacles
    if e < 1:
        raise ValueError(f"X = {x} is smaller than M + 1 = {model.num_points + 1}")
    rng = np.random.default_rng(seed)
    space = RelativeDistanceSpace(model, obstacle_influence=np.inf)
    target = model.spec.target(model.spec.goals[0].target or "target")
    space.set_target_pose(
        target.name, np.array(target.position) + [0.05, 0.05, -0.05], np.diag([1.0, -1.0, -1.0])
    )
    for i in range(e - 1):
        direction = rng.normal(size=3)
        direction /= np.linalg.norm(direction)
        space.add_obstacle(i, direction * rng.uniform(0.9, 1.5) + [0.0, 0.0, 0.4], 0.05)
    return Controller(model, space)


def measure(model: RobotModel, sizes: list[int], seconds: float, rounds: int = 10) -> list[dict[str, Any]]:
    """Median step rate per space size.

    The sizes take turns, ``rounds`` times, so that a burst of load on a shared machine
    spreads over all of them instead of hitting one.
    """
    ctrls = {x: setup(model, x) for x in sizes}
    qs = {x: model.home.copy() for x in sizes}
    times: dict[int, list[float]] = {x: [] for x in sizes}
    results: dict[int, Any] = {}
    for _ in range(rounds):
        for x in sizes:
            ctrl, q = ctrls[x], qs[x]
            deadline = time.perf_counter() + seconds / rounds
            n = 0
            while time.perf_counter() < deadline or n < 5:
                t0 = time.perf_counter()
                r = ctrl.step(q, DT)
                times[x].append(time.perf_counter() - t0)
                q = r.q_cmd
                n += 1
            qs[x], results[x] = q, r
    return [
        {
            "X": x,
            "M": model.num_points,
            "E": x - model.num_points,
            "edges": int(results[x].evaluation.phi.shape[0]),
            "rate_hz": round(1.0 / float(np.median(times[x])), 1),
            "paper_hz": PAPER_HZ.get(x),
            "steps": len(times[x]),
        }
        for x in sizes
    ]


def far_cloud(n: int, seed: int = 0) -> FloatArray:
    """loop_bench's cloud: ``n`` centres (n, 3) [m] around the arm, off it along x."""
    rng = np.random.default_rng(seed)
    cloud = rng.uniform(-1.0, 1.0, (n, 3)) * [1.5, 1.5, 0.5] + [0.0, 0.0, 1.2]
    cloud[:, 0] += np.sign(cloud[:, 0]) * 0.8
    return cloud


def measure_far(robot: str, n: int, seconds: float, rounds: int = 10) -> dict[str, Any]:
    """Median step time [us] at home with ``n`` far moving cloud spheres and with none."""
    spec = load_robot(robot)
    ctrls = {}
    for count in (0, n):
        ctrl = make_controller(RobotModel(spec))
        target = spec.targets[0]
        ctrl.space.set_target_pose(target.name, target.position, np.eye(3), velocity=(0.0, 0.01, 0.0))
        if count:
            rng = np.random.default_rng(1)
            ctrl.space.obstacles.set_cloud(
                "cloud",
                np.arange(count),
                far_cloud(count),
                np.full(count, 0.05),
                ctrl.space.w_safe,
                rng.normal(size=(count, 3)) * 0.02,  # [m/s] bobbing, as finite differences give
            )
        ctrls[count] = ctrl
    q0 = ctrls[0].model.home.copy()
    times: dict[int, list[float]] = {c: [] for c in ctrls}
    edges: dict[int, int] = {}
    for _ in range(rounds):
        for count, ctrl in ctrls.items():
            deadline = time.perf_counter() + seconds / rounds / 2
            while time.perf_counter() < deadline or len(times[count]) < 5:
                t0 = time.perf_counter()
                r = ctrl.step(q0, DT)
                times[count].append(time.perf_counter() - t0)
            edges[count] = r.evaluation.count("obstacle")
    step = {c: float(np.median(t)) * 1e6 for c, t in times.items()}
    return {
        "robot": robot,
        "spheres": n,
        "step_us": round(step[n], 1),
        "step_us_without": round(step[0], 1),
        "obstacle_edges": edges[n],
        "steps": len(times[n]),
    }


def main(argv: list[str] | None = None) -> int:
    """Entry point of the ``bench`` executable."""
    parser = argparse.ArgumentParser(prog="bench", description=__doc__.splitlines()[0])
    parser.add_argument("--json", action="store_true", help="print a JSON list instead of a table")
    parser.add_argument("--robot", default="lwr", help="robot config name (default lwr)")
    parser.add_argument("--seconds", type=float, default=2.0, help="measuring time per size [s]")
    parser.add_argument("--sizes", type=int, nargs="*", default=list(SIZES), help="space sizes X")
    parser.add_argument(
        "--far", type=int, metavar="N", help="step time with N far cloud spheres against none (see above)"
    )
    args = parser.parse_args(argv if argv is not None else strip_ros_args(sys.argv[1:]))
    if args.far is not None:
        far = measure_far(args.robot, args.far, args.seconds)
        if args.json:
            print(json.dumps(far))
            return 0
        print(
            f"reldist_ros controller step, robot {far['robot']} (full model, node parameters), at home: "
            f"{far['step_us']:.0f} us with {far['spheres']} far moving cloud spheres "
            f"({far['obstacle_edges']} obstacle edges), {far['step_us_without']:.0f} us without "
            f"(medians of {far['steps']} steps each, interleaved)"
        )
        return 0
    model = bench_model(args.robot)
    rows = measure(model, args.sizes, args.seconds)
    if args.json:
        print(json.dumps([{k: r[k] for k in ("X", "M", "E", "edges", "rate_hz", "paper_hz")} for r in rows]))
        return 0
    print(f"reldist_ros controller step rate, robot {args.robot}, one thread, pid {os.getpid()}")
    print(f"{'X':>6} {'M':>3} {'E':>5} {'edges':>6} {'rate [Hz]':>11} {'paper [Hz]':>11}")
    for r in rows:
        paper = f"{r['paper_hz']:.0f}" if r["paper_hz"] else "-"
        print(f"{r['X']:>6} {r['M']:>3} {r['E']:>5} {r['edges']:>6} {r['rate_hz']:>11.0f} {paper:>11}")
    return 0


if __name__ == "__main__":
    sys.exit(main())
