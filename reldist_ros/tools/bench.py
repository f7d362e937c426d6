"""Reproduce Table I: controller step rate against the space size X = M + E.

For each X the robot carries M = 7 virtual points (six collision spheres along the arm and
the pen tip, as in the paper's single-arm example), one target and E - 1 obstacle spheres
scattered around the arm. The influence distance is infinite, so every robot-obstacle edge
is active: the worst case. A step is the full controller step (kinematics, construction of
Phi, Phi*, J, solve, limits). Rates are 1 / median step time on one thread.

    bench              # table
    bench --json       # JSON list of {X, M, E, edges, rate_hz, paper_hz}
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

from reldist_ros.core.config import load_robot
from reldist_ros.core.controller import Controller
from reldist_ros.core.robot import RobotModel
from reldist_ros.core.space import RelativeDistanceSpace
from reldist_ros.tools.launch import strip_ros_args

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


def main(argv: list[str] | None = None) -> int:
    """Entry point of the ``bench`` executable."""
    parser = argparse.ArgumentParser(prog="bench", description=__doc__.splitlines()[0])
    parser.add_argument("--json", action="store_true", help="print a JSON list instead of a table")
    parser.add_argument("--robot", default="lwr", help="robot config name (default lwr)")
    parser.add_argument("--seconds", type=float, default=2.0, help="measuring time per size [s]")
    parser.add_argument("--sizes", type=int, nargs="*", default=list(SIZES), help="space sizes X")
    args = parser.parse_args(argv if argv is not None else strip_ros_args(sys.argv[1:]))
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
