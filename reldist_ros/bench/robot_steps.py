"""The shipped robots in ``bench``: the robot file's full model with the controller node's parameters.

:func:`robot_controller` builds the controller the node builds (make_controller; the default
law is the safety layer's QP) at home with a moving target and ``n`` moving obstacles near the
arm (:func:`near_obstacles`); :func:`robot_cases` pairs each with its floor and
:func:`robot_row` gives its figures: the active obstacle edges, the safety layer's rows (near
pairs) and what it did ("none": no pair near, "task": the task step met every row, "qp",
"slack", "escape"). :func:`measure_far` is ``bench --far``: the step with far moving cloud
spheres (loop_bench's cloud, :func:`far_cloud`) against none.
"""

from __future__ import annotations

import time
from typing import Any

import numpy as np
import numpy.typing as npt

from reldist_ros.bench.step_timing import DT, Case
from reldist_ros.core.config import load_robot, quaternion_matrix
from reldist_ros.core.controller import Controller, make_controller
from reldist_ros.core.robot import RobotModel

FloatArray = npt.NDArray[np.float64]

ROBOTS = ("lwr", "baxter")
ROBOT_OBSTACLES = (0, 4, 50)


def near_obstacles(ctrl: Controller, n: int, seed: int = 0) -> None:
    """``n`` moving spheres (radius 5 cm) near the arm at home.

    Each centre is drawn around a random collision sphere, kept if its surface distance to
    the nearest one is 3-15 cm (so some pairs are inside the safety layer's influence
    distance), and moves at 2-10 cm/s in a random direction (so the feedforward, the
    lookahead and the safety layer's approach speeds are all exercised); where it is stays
    fixed while timed.
    """
    rng = np.random.default_rng(seed)
    model = ctrl.model
    state = model.compute(model.home)
    collision = np.nonzero(model.radii > 0)[0]
    pos, rad = state.positions[collision], model.radii[collision]
    placed = 0
    while placed < n:
        direction = rng.normal(size=3)
        centre = pos[rng.integers(collision.size)] + direction / np.linalg.norm(direction) * rng.uniform(
            0.1, 0.45
        )
        surface = np.linalg.norm(pos - centre, axis=1) - rad - 0.05
        if not 0.03 <= surface.min() <= 0.15:
            continue
        velocity = rng.normal(size=3)
        velocity *= rng.uniform(0.02, 0.1) / np.linalg.norm(velocity)
        ctrl.space.add_obstacle(("bench", placed), centre, 0.05, velocity)
        placed += 1


def robot_controller(robot: str, obstacles: int) -> Controller:
    """The robot file's full model with the controller node's parameters, target moving."""
    spec = load_robot(robot)
    ctrl = make_controller(RobotModel(spec))
    for t in spec.targets:
        rot = quaternion_matrix(t.orientation)
        ctrl.space.set_target_pose(
            t.name, np.add(t.position, [0.05, 0.05, -0.05]), rot, velocity=(0.0, 0.02, 0.0)
        )
    near_obstacles(ctrl, obstacles)
    return ctrl


def robot_cases(robots: list[str], counts: list[int]) -> list[Case]:
    """(step, floor) case pairs: every robot with every obstacle count, held at home."""
    cases = []
    for robot in robots:
        for n in counts:
            ctrl = robot_controller(robot, n)
            cases.append(Case(f"{robot}+{n}", ctrl, False, True, ctrl.model.home.copy()))
            cases.append(Case(f"{robot}+{n} floor", ctrl, True, True, ctrl.model.home.copy()))
    return cases


def robot_row(step: Case, floor: Case) -> dict[str, Any]:
    """The figures of one real-robot case."""
    r, ctrl = step.last, step.ctrl
    assert r is not None
    m = ctrl.model.num_points
    e = int(np.count_nonzero(ctrl.space.goals.attach < 0)) + len(ctrl.space.obstacles)
    rows = r.damper_rows
    return {
        "X": m + e,
        "M": m,
        "E": e,
        "edges": int(r.evaluation.phi.shape[0]),
        "rate_hz": round(1.0 / step.median, 1),
        "floor_hz": round(1.0 / floor.median, 1),
        "ratio": round(step.median / floor.median, 2),
        "paper_hz": None,
        "robot": ctrl.model.spec.name,
        "obstacles": len(ctrl.space.obstacles),
        "step_us": round(step.median * 1e6, 1),
        "obstacle_edges": r.evaluation.count("obstacle"),
        "qp_rows": 0 if rows is None else rows.size,
        "qp": "none" if r.safety is None else r.safety.status,
        "steps": len(step.times),
    }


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
