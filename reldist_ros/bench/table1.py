"""Table I of the paper: controller step rate against the space size X = M + E.

For each X the robot carries M = 7 virtual points (six collision spheres along the arm and
the pen tip, as in the paper's single-arm example: :func:`bench_model`), one target and E - 1
obstacle spheres scattered around the arm (:func:`setup`). The influence distance is
infinite, so every robot-obstacle edge is active: the worst case. A step is the full
controller step (kinematics, construction of Phi, Phi*, J, solve, limits), each beside its
floor (:class:`~reldist_ros.bench.floor.Floor`) measured in the same run, interleaved
(:func:`measure`); the shipped robots' rows (:mod:`reldist_ros.bench.robot_steps`) take turns
with them. :func:`table_lines` and :func:`json_rows` are what ``bench`` prints.
"""

from __future__ import annotations

import os
from dataclasses import replace
from typing import Any

import numpy as np

from reldist_ros.bench.robot_steps import robot_row
from reldist_ros.bench.step_timing import Case, run_interleaved
from reldist_ros.core.config import load_robot
from reldist_ros.core.controller import Controller
from reldist_ros.core.kernels import kernel_name
from reldist_ros.core.robot import RobotModel
from reldist_ros.core.space import RelativeDistanceSpace

PAPER_HZ = {10: 750.0, 20: 630.0, 30: 600.0, 50: 490.0, 70: 350.0, 100: 215.0}  # Table I, 3 GHz Core 2 Quad
SIZES = (10, 20, 30, 50, 70, 100, 300, 1000)
JSON_KEYS = ("X", "M", "E", "edges", "rate_hz", "floor_hz", "ratio", "paper_hz", "robot", "obstacles")
JSON_ROBOT_KEYS = ("step_us", "obstacle_edges", "qp_rows", "qp")
M_POINTS = 7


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


def measure(
    model: RobotModel,
    sizes: list[int],
    seconds: float,
    rounds: int = 10,
    robot_cases: list[Case] | None = None,
) -> list[dict[str, Any]]:
    """Median step rate per space size (Table I), each with its floor measured alongside.

    ``robot_cases`` (pairs of step and floor cases from
    :func:`~reldist_ros.bench.robot_steps.robot_cases`) take turns with the sizes; their rows
    follow the Table I rows.
    """
    table = {x: Case(f"X={x}", setup(model, x), False, False, model.home.copy()) for x in sizes}
    floors = {x: Case(f"X={x} floor", c.ctrl, True, True, model.home.copy()) for x, c in table.items()}
    extra = robot_cases or []
    run_interleaved([*table.values(), *floors.values(), *extra], seconds, rounds)
    rows = []
    for x, case in table.items():
        assert case.last is not None
        rows.append(
            {
                "X": x,
                "M": model.num_points,
                "E": x - model.num_points,
                "edges": int(case.last.evaluation.phi.shape[0]),
                "rate_hz": round(1.0 / case.median, 1),
                "floor_hz": round(1.0 / floors[x].median, 1),
                "ratio": round(case.median / floors[x].median, 2),
                "paper_hz": PAPER_HZ.get(x),
                "robot": model.spec.name,
                "obstacles": x - model.num_points - 1,
                "steps": len(case.times),
            }
        )
    for step, floor in zip(extra[::2], extra[1::2], strict=True):
        rows.append(robot_row(step, floor))
    return rows


def json_rows(rows: list[dict[str, Any]]) -> list[dict[str, Any]]:
    """``rows`` as ``bench --json`` prints them: the :data:`JSON_KEYS` and the robot keys a row has."""
    return [{k: r[k] for k in (*JSON_KEYS, *JSON_ROBOT_KEYS) if k in r} for r in rows]


def table_lines(rows: list[dict[str, Any]], robot: str, model: RobotModel) -> list[str]:
    """The text of ``bench``: Table I of ``robot`` (``model``: its M points), then the real robots."""
    lines = [
        f"reldist_ros controller step rate, one thread, pid {os.getpid()}, kernels {kernel_name()}; "
        "floor: one Pinocchio pass, the edge arrays, one damped solve (same run, interleaved)",
        f"Table I ({robot}, M = {model.num_points}, every obstacle edge active):",
        f"{'X':>6} {'M':>3} {'E':>5} {'edges':>6} {'rate [Hz]':>10} {'floor [Hz]':>11} "
        f"{'ratio':>6} {'paper':>6}",
    ]
    for r in rows:
        if r["robot"] != model.spec.name or "step_us" in r:
            continue
        paper = f"{r['paper_hz']:.0f}" if r["paper_hz"] else "-"
        lines.append(
            f"{r['X']:>6} {r['M']:>3} {r['E']:>5} {r['edges']:>6} {r['rate_hz']:>10.0f} "
            f"{r['floor_hz']:>11.0f} {r['ratio']:>6.2f} {paper:>6}"
        )
    real = [r for r in rows if "step_us" in r]
    if real:
        lines.append("Real robots (full robot file, node parameters, at home, target and obstacles moving):")
        lines.append(
            f"{'robot':>7} {'obst':>5} {'X':>4} {'edges':>6} {'step [us]':>10} {'rate [Hz]':>10} "
            f"{'floor [Hz]':>11} {'ratio':>6} {'obs edges':>10} {'QP rows':>8}  QP"
        )
        for r in real:
            lines.append(
                f"{r['robot']:>7} {r['obstacles']:>5} {r['X']:>4} {r['edges']:>6} {r['step_us']:>10.1f} "
                f"{r['rate_hz']:>10.0f} {r['floor_hz']:>11.0f} {r['ratio']:>6.2f} {r['obstacle_edges']:>10} "
                f"{r['qp_rows']:>8}  {r['qp']}"
            )
    return lines


def far_line(far: dict[str, Any]) -> str:
    """The text of ``bench --far``: :func:`~reldist_ros.bench.robot_steps.measure_far`'s figures."""
    return (
        f"reldist_ros controller step, robot {far['robot']} (full model, node parameters), at home: "
        f"{far['step_us']:.0f} us with {far['spheres']} far moving cloud spheres "
        f"({far['obstacle_edges']} obstacle edges), {far['step_us_without']:.0f} us without "
        f"(medians of {far['steps']} steps each, interleaved)"
    )
