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
from dataclasses import dataclass, field, replace
from typing import Any, cast

import numpy as np
import numpy.typing as npt
import pinocchio as pin

from reldist_ros.bench.processes import strip_ros_args
from reldist_ros.core.config import load_robot
from reldist_ros.core.controller import Controller, StepResult, make_controller
from reldist_ros.core.kernels import kernel_name
from reldist_ros.core.robot import _SKEW_MAP, RobotModel
from reldist_ros.core.space import RelativeDistanceSpace

FloatArray = npt.NDArray[np.float64]

PAPER_HZ = {10: 750.0, 20: 630.0, 30: 600.0, 50: 490.0, 70: 350.0, 100: 215.0}  # Table I, 3 GHz Core 2 Quad
SIZES = (10, 20, 30, 50, 70, 100, 300, 1000)
ROBOTS = ("lwr", "baxter")
ROBOT_OBSTACLES = (0, 4, 50)
JSON_KEYS = ("X", "M", "E", "edges", "rate_hz", "floor_hz", "ratio", "paper_hz", "robot", "obstacles")
JSON_ROBOT_KEYS = ("step_us", "obstacle_edges", "qp_rows", "qp")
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


class Floor:
    """The minimal step of issue #11 on a controller's robot and space, for the ratio.

    One Pinocchio pass with the point Jacobians (the same calls as RobotModel.compute), the
    edge arrays of the same space (link, goal and every obstacle pair: phi, phi* and their
    Jacobian rows) and one damped least-squares solve over the rows the controller's law puts
    in its cost (the obstacle rows only under ``avoidance: cost`` or ``obstacle_cost``).
    Honestly minimal: no input check, no limits, no trust region, no feedforward, no
    lookahead, no safety layer, no result objects.
    """

    def __init__(self, ctrl: Controller) -> None:
        """Take the arrays of ``ctrl``'s model and space (they stay fixed while timed)."""
        m, sp = ctrl.model, ctrl.space
        self.pin_model, self.data = m.model, m.model.createData()
        self.perm, self.identity = m._perm, m._identity
        self.parents, self.offsets_h, self.support = m._parents, m._offsets_h, m._support
        self.q_model = np.zeros(m.nv)
        self.link_a, self.link_b, self.link_w = sp.links.a, sp.links.b, sp.links.weight
        self.link_star = sp.link_targets
        g = sp.goals
        self.g_point, self.g_w, self.g_k, self.g_star = g.point, g.weight, g.k, g.desired
        self.g_att_rows, self.g_att_points = g.attached_rows, g.attached_points
        self.g_world = sp.world_goals.copy()
        oe = sp.obstacle_edges
        self.coll, self.coll_r, self.obs_k = oe.points, oe.radii[:, None], oe.k
        centres, radii, _, w_safe = sp.obstacles.arrays()
        self.centres, self.radii, self.w_safe = centres.copy(), radii.copy(), w_safe.copy()
        p = ctrl.params
        self.with_obstacles = p.avoidance == "cost" or (p.avoidance == "qp" and p.obstacle_cost)
        self.damping2 = p.damping**2
        self.diag = np.diag_indices(m.nv)

    def step(self, q: FloatArray) -> FloatArray:
        """The minimal step's dq at ``q`` (command order)."""
        if self.identity:
            pin.computeJointJacobians(self.pin_model, self.data, q)
            jac6 = self.data.J
        else:
            self.q_model[self.perm] = q
            pin.computeJointJacobians(self.pin_model, self.data, self.q_model)
            jac6 = self.data.J[:, self.perm]
        placements = np.array([x.homogeneous for x in self.data.oMi.tolist()])
        pos = (placements[self.parents] @ self.offsets_h)[:, :3, 0]  # (M, 3)
        jac = (jac6[:3] - (pos @ _SKEW_MAP).reshape(-1, 3, 3) @ jac6[3:]) * self.support  # (M, 3, nv)
        rows, errors = [], []
        if self.link_a.size:
            diff = pos[self.link_a] - pos[self.link_b]
            d = np.sqrt(np.einsum("ni,ni->n", diff, diff))
            coef = diff * (self.link_w / d)[:, None]
            rows.append(np.einsum("ni,nik->nk", coef, jac[self.link_a] - jac[self.link_b]))
            errors.append(self.link_star - self.link_w * d)
        if self.g_point.size:
            goal_pos = self.g_world
            jrel = jac[self.g_point]
            if self.g_att_rows.size:
                goal_pos = goal_pos.copy()
                goal_pos[self.g_att_rows] = pos[self.g_att_points]
                jrel[self.g_att_rows] -= jac[self.g_att_points]
            diff = pos[self.g_point] - goal_pos
            d = np.sqrt(np.einsum("ni,ni->n", diff, diff))
            e = np.exp(-self.g_k * d)
            rows.append(np.einsum("ni,nik->nk", diff * (self.g_w * self.g_k * e / d)[:, None], jrel))
            errors.append(self.g_star - self.g_w * (1.0 - e))
        if self.centres.shape[0] and self.coll.size:
            diff = pos[self.coll][:, None, :] - self.centres  # (Mc, E, 3)
            dc = np.sqrt(np.einsum("mei,mei->me", diff, diff))
            e = np.exp((dc - self.coll_r - self.radii) * -self.obs_k)
            obs_rows = ((diff * (e * self.w_safe * self.obs_k / dc)[:, :, None]) @ jac[self.coll]).reshape(
                -1, q.shape[0]
            )
            obs_err = (self.w_safe * e).reshape(-1)  # phi* - phi = w_safe e
            if self.with_obstacles:
                rows.append(obs_rows)
                errors.append(obs_err)
        jac_all = np.concatenate(rows)
        hess = jac_all.T @ jac_all
        hess[self.diag] += self.damping2
        return cast(FloatArray, np.linalg.solve(hess, jac_all.T @ np.concatenate(errors)))


@dataclass
class Case:
    """One timed set-up: a controller (or its floor) stepping from ``q``."""

    name: str
    ctrl: Controller
    floor: bool
    hold: bool  # step at the same q every time (else from the last command)
    q: FloatArray
    times: list[float] = field(default_factory=list)
    last: StepResult | None = None

    def run(self, seconds: float) -> None:
        """Step for ``seconds`` (at least 5 steps), appending the time of each."""
        deadline = time.perf_counter() + seconds
        times, q, n = self.times, self.q, 0
        if self.floor:
            floor = Floor(self.ctrl)
            while time.perf_counter() < deadline or n < 5:
                t0 = time.perf_counter()
                floor.step(q)
                times.append(time.perf_counter() - t0)
                n += 1
            return
        ctrl, r = self.ctrl, None
        while time.perf_counter() < deadline or n < 5:
            t0 = time.perf_counter()
            r = ctrl.step(q, DT)
            times.append(time.perf_counter() - t0)
            if not self.hold:
                q = r.q_cmd
            n += 1
        self.q, self.last = q, r

    @property
    def median(self) -> float:
        """Median step time [s]."""
        return float(np.median(self.times))


def run_interleaved(cases: list[Case], seconds: float, rounds: int = 10) -> None:
    """``rounds`` rounds over every case, so that a burst of load spreads over all of them."""
    for r in range(rounds):
        for case in cases[r % len(cases) :] + cases[: r % len(cases)]:
            case.run(seconds / rounds)


def measure(
    model: RobotModel,
    sizes: list[int],
    seconds: float,
    rounds: int = 10,
    robot_cases: list[Case] | None = None,
) -> list[dict[str, Any]]:
    """Median step rate per space size (Table I), each with its floor measured alongside.

    ``robot_cases`` (pairs of step and floor cases from :func:`robot_cases`) take turns with
    the sizes; their rows follow the Table I rows.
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
        rot = _quat_matrix(t.orientation)
        ctrl.space.set_target_pose(
            t.name, np.add(t.position, [0.05, 0.05, -0.05]), rot, velocity=(0.0, 0.02, 0.0)
        )
    near_obstacles(ctrl, obstacles)
    return ctrl


def _quat_matrix(xyzw: tuple[float, ...] | list[float]) -> FloatArray:
    """Rotation matrix of a unit quaternion (x, y, z, w)."""
    x, y, z, w = (float(v) for v in xyzw)
    return np.array(
        [
            [1 - 2 * (y * y + z * z), 2 * (x * y - z * w), 2 * (x * z + y * w)],
            [2 * (x * y + z * w), 1 - 2 * (x * x + z * z), 2 * (y * z - x * w)],
            [2 * (x * z - y * w), 2 * (y * z + x * w), 1 - 2 * (x * x + y * y)],
        ]
    )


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
    rows = measure(model, args.sizes, args.seconds, robot_cases=robot_cases(args.robots, args.obstacles))
    if args.json:
        print(json.dumps([{k: r[k] for k in (*JSON_KEYS, *JSON_ROBOT_KEYS) if k in r} for r in rows]))
        return 0
    print(
        f"reldist_ros controller step rate, one thread, pid {os.getpid()}, kernels {kernel_name()}; "
        "floor: one Pinocchio pass, the edge arrays, one damped solve (same run, interleaved)"
    )
    print(f"Table I ({args.robot}, M = {model.num_points}, every obstacle edge active):")
    print(
        f"{'X':>6} {'M':>3} {'E':>5} {'edges':>6} {'rate [Hz]':>10} {'floor [Hz]':>11} "
        f"{'ratio':>6} {'paper':>6}"
    )
    for r in rows:
        if r["robot"] != model.spec.name or "step_us" in r:
            continue
        paper = f"{r['paper_hz']:.0f}" if r["paper_hz"] else "-"
        print(
            f"{r['X']:>6} {r['M']:>3} {r['E']:>5} {r['edges']:>6} {r['rate_hz']:>10.0f} "
            f"{r['floor_hz']:>11.0f} {r['ratio']:>6.2f} {paper:>6}"
        )
    real = [r for r in rows if "step_us" in r]
    if real:
        print("Real robots (full robot file, node parameters, at home, target and obstacles moving):")
        print(
            f"{'robot':>7} {'obst':>5} {'X':>4} {'edges':>6} {'step [us]':>10} {'rate [Hz]':>10} "
            f"{'floor [Hz]':>11} {'ratio':>6} {'obs edges':>10} {'QP rows':>8}  QP"
        )
        for r in real:
            print(
                f"{r['robot']:>7} {r['obstacles']:>5} {r['X']:>4} {r['edges']:>6} {r['step_us']:>10.1f} "
                f"{r['rate_hz']:>10.0f} {r['floor_hz']:>11.0f} {r['ratio']:>6.2f} {r['obstacle_edges']:>10} "
                f"{r['qp_rows']:>8}  {r['qp']}"
            )
    return 0


if __name__ == "__main__":
    sys.exit(main())
