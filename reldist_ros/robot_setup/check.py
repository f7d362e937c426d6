"""check_robot's library: a robot file checked against independent references, check by check.

Each check returns a :class:`CheckResult` (PASS/FAIL, one line of figures, the figures as
numbers and detail lines) and can fail on a file broken for it (test/core/test_check_robot.py
shows each one failing):

* ``kinematics``: every virtual point by Pinocchio (:class:`RobotModel`) against the same
  frame + offset in PyBullet, at home and random configurations; the joints agree;
* ``limits``: the position and velocity limits Pinocchio reads from the URDF against
  PyBullet's reading, the file's declared ``joint_limits`` against the URDF's (a declared
  ``max_velocity`` above the URDF's, or ``min/max_position`` other than the URDF's, are not
  applied: a failure), acceleration and jerk limits declared, home inside the limits;
* ``home``: the robot file's targets at the home tip pose (every goal within 1 mm of its
  point at home), with the pose to paste (:func:`home_target_poses`) when they are not;
* ``jacobians``: central differences (h = 1e-6) of every point's position Jacobian, of every
  edge kind's rows (link, world goal, robot-robot goal, obstacle, moving ones included) and of
  the safety layer's damper rows (obstacle and robot-robot pairs), infinity norm;
* ``enclosure``: the collision spheres enclose PyBullet's collision geometry: for probe
  spheres at random around the covered links, the controller's surface distance
  ``min_j |p_j - c| - r_j - r`` never exceeds PyBullet's ``getClosestPoints`` distance by
  more than 0.5 mm (above 0 when PyBullet reports a penetration); per link (the link PyBullet
  finds nearest each probe): probes, violations, worst excess and the conservativeness gap;
* ``reach``: the shipped :class:`~reldist_ros.core.session.Session` in the ideal loop
  (:class:`~reldist_ros.bench.loop.IdealLoop`) from home, every target moved 3 cm from the
  home tip pose (towards the base and up): the tip error once it settles, the steps it took,
  and no command a drive would refuse.

:func:`check_robot` runs them (any robot file, name or URI); :func:`format_report` prints
the table. A file that does not load is one failed ``load`` check naming the bad field.
"""

from __future__ import annotations

import math
import time
from collections.abc import Callable, Sequence
from dataclasses import dataclass, field, replace
from pathlib import Path
from typing import Any

import numpy as np
import numpy.typing as npt
import pinocchio as pin
import pybullet as pb
import yaml

from reldist_ros.analysis.quiet import quiet_stdout
from reldist_ros.bench.loop import IdealLoop
from reldist_ros.core.config import (
    GoalSpec,
    RobotSpec,
    load_robot,
    quaternion_matrix,
    robot_params_file,
)
from reldist_ros.core.exceptions import ReldistError
from reldist_ros.core.robot import RobotModel
from reldist_ros.core.safety.rows import SafetyParams, obstacle_rows, self_rows
from reldist_ros.core.session import Session
from reldist_ros.core.space import RelativeDistanceSpace
from reldist_ros.sim.world import World

FloatArray = npt.NDArray[np.float64]

CHECKS = ("kinematics", "limits", "home", "jacobians", "enclosure", "reach")
PROBE_RADII = (0.02, 0.10)  # [m] probe sphere radii
PROBE_REACH = 0.5  # [m] probes lie within this of a random covered link's origin
PROBE_MAX_DISTANCE = 2.0  # [m] PyBullet's distances are asked up to this
GAP_RANGE = 0.3  # [m] the conservativeness gap is measured on probes this near the geometry
FD_STEP = 1e-6  # [rad] central differences
NONE_NEAR = "(no link near)"  # the per-link tally of probes PyBullet finds no geometry near
LIMIT_TOL = 1e-9  # [rad, rad/s] Pinocchio's and PyBullet's readings of the URDF agree this well


@dataclass(frozen=True)
class CheckOptions:
    """How hard each check looks (the defaults are check_robot's and test_robots')."""

    probes: int = 2000  # enclosure probes in total
    probe_configs: int = 25  # configurations they are spread over (home + random)
    links: str = "auto"  # covered links: auto (moving + fixed ones with spheres), moving, all
    kinematics_configs: int = 10  # random configurations (plus home)
    jacobian_configs: int = 5  # random configurations per Jacobian kind
    seed: int = 0
    kinematics_tol: float = 1e-6  # [m]
    cover_tol: float = 5e-4  # [m] allowed excess of the controller distance over PyBullet's
    jacobian_tol: float = 1e-6  # infinity norm
    home_tol: float = 1e-3  # [m] goal error at home
    reach_offset: float = 0.03  # [m] how far the targets move from the home tip pose
    reach_time: float = 4.0  # [s] of sim time at most
    reach_tol: float = 1e-3  # [m] tip error after settling


@dataclass(frozen=True)
class CheckResult:
    """One check: passed or not, a line of figures, the figures, detail lines."""

    name: str
    passed: bool
    summary: str
    figures: dict[str, float] = field(default_factory=dict)
    details: tuple[str, ...] = ()
    seconds: float = 0.0  # [s] wall time of the check


@dataclass(frozen=True)
class TargetPose:
    """A target placed where the robot's goals are met at home (:func:`home_target_poses`)."""

    name: str
    topic: str
    position: tuple[float, float, float]  # [m] world frame
    orientation: tuple[float, float, float, float]  # (x, y, z, w)
    error: float  # [m] largest goal error at home with this pose
    file_error: float  # [m] ... with the robot file's target
    # (goal, its point, the point's position [m] at home) of each goal on this target
    points: tuple[tuple[str, str, tuple[float, float, float]], ...] = ()

    def yaml(self) -> str:
        """The pose as one entry of a robot file's ``targets:`` list."""
        pos = ", ".join(_num(v, 6) for v in self.position)
        quat = ", ".join(_num(v, 9) for v in self.orientation)
        return f"- {{name: {self.name}, topic: {self.topic}, position: [{pos}], orientation: [{quat}]}}"


@dataclass(frozen=True)
class RobotCheck:
    """Every check of one robot file."""

    robot: str  # what was asked for (a name, a path or a URI)
    spec: RobotSpec | None  # None: the file did not load
    params: Path | None  # the parameter file used
    results: tuple[CheckResult, ...]
    home: tuple[TargetPose, ...]
    seconds: float  # [s] wall time of everything

    @property
    def passed(self) -> bool:
        """Whether every check passed."""
        return all(r.passed for r in self.results)

    def result(self, name: str) -> CheckResult:
        """The result of check ``name``."""
        for r in self.results:
            if r.name == name:
                return r
        raise KeyError(f"no check {name!r}; ran {[r.name for r in self.results]}")

    def figures(self) -> dict[str, Any]:
        """Everything as plain data (check_robot --json; NaN as None)."""
        return _no_nan(
            {
                "robot": self.robot,
                "name": self.spec.name if self.spec else None,
                "source": str(self.spec.source) if self.spec else None,
                "params": str(self.params) if self.params else None,
                "passed": self.passed,
                "seconds": self.seconds,
                "checks": {
                    r.name: {"passed": r.passed, "summary": r.summary, "seconds": r.seconds, **r.figures}
                    for r in self.results
                },
                "home": [
                    {"name": t.name, "position": t.position, "orientation": t.orientation, "error": t.error}
                    for t in self.home
                ],
            }
        )


def _no_nan(value: Any) -> Any:
    """``value`` with every NaN float replaced by None (strict JSON has no NaN)."""
    if isinstance(value, float) and math.isnan(value):
        return None
    if isinstance(value, dict):
        return {k: _no_nan(v) for k, v in value.items()}
    if isinstance(value, list | tuple):
        return [_no_nan(v) for v in value]
    return value


def check_robot(
    robot: str | Path | RobotSpec,
    options: CheckOptions | None = None,
    params: str | Path | None = None,
    only: Sequence[str] | None = None,
) -> RobotCheck:
    """Load ``robot`` (a name, path or URI; or a spec) and run the checks ``only`` (default all)."""
    options = options or CheckOptions()
    wanted = tuple(CHECKS if only is None else only)
    unknown = sorted(set(wanted) - set(CHECKS))
    if unknown:
        raise ValueError(f"unknown checks {unknown}; known: {list(CHECKS)}")
    start = time.perf_counter()
    asked = robot.name if isinstance(robot, RobotSpec) else str(robot)
    try:
        spec = robot if isinstance(robot, RobotSpec) else load_robot(robot, params)
        model = RobotModel(spec)
    except ReldistError as exc:
        failed = CheckResult("load", False, str(exc))
        return RobotCheck(asked, None, None, (failed,), (), time.perf_counter() - start)
    used = Path(params) if params is not None else (robot_params_file(spec.source) if spec.source else None)
    world: World | None = None
    results = [CheckResult("load", True, _load_summary(spec, model, used))]
    try:
        if {"kinematics", "limits", "enclosure"} & set(wanted):
            with quiet_stdout():  # PyBullet's C code prints URDF warnings on fd 1
                world = World.from_spec(spec)
        runs: dict[str, Callable[[], CheckResult]] = {
            "kinematics": lambda: check_kinematics(spec, model, _need(world), options),
            "limits": lambda: check_limits(spec, model, _need(world), options),
            "home": lambda: check_home(spec, model, options),
            "jacobians": lambda: check_jacobians(model, options),
            "enclosure": lambda: check_enclosure(spec, model, _need(world), options),
            "reach": lambda: check_reach(spec, model, options),
        }
        for name in CHECKS:
            if name in wanted:
                results.append(_timed(name, runs[name]))
    finally:
        if world is not None:
            world.close()
    home = home_target_poses(spec, model)
    return RobotCheck(asked, spec, used, tuple(results), home, time.perf_counter() - start)


def _need(world: World | None) -> World:
    assert world is not None
    return world


def _timed(name: str, run: Callable[[], CheckResult]) -> CheckResult:
    """``run()`` timed; an error inside the check is its failure, with the message."""
    t0 = time.perf_counter()
    try:
        result = run()
    except (ReldistError, ValueError, RuntimeError, pb.error) as exc:
        result = CheckResult(name, False, f"{type(exc).__name__}: {exc}")
    return replace(result, seconds=time.perf_counter() - t0)


def _load_summary(spec: RobotSpec, model: RobotModel, params: Path | None) -> str:
    spheres = int(np.sum(model.radii > 0))
    return (
        f"{spec.source}: {model.nv} joints, {model.num_points} points ({spheres} collision spheres), "
        f"{len(spec.goals)} goals; URDF {spec.urdf}; parameters {params or '(none: the defaults)'}"
    )


# ------------------------------------------------------------------------------ kinematics
def check_kinematics(spec: RobotSpec, model: RobotModel, world: World, options: CheckOptions) -> CheckResult:
    """Every point by Pinocchio against PyBullet's frame + offset, at home and random configurations."""
    if world.joint_names != model.joint_names:
        return CheckResult(
            "kinematics",
            False,
            f"joints differ: PyBullet {list(world.joint_names)}, Pinocchio {list(model.joint_names)}",
        )
    rng = np.random.default_rng(options.seed)
    configs = [model.home] + [model.random_configuration(rng) for _ in range(options.kinematics_configs)]
    worst, worst_point = 0.0, ""
    unknown: list[str] = []
    pybullet_links = {world.base_link, *world.link_names}
    for q in configs:
        world.reset(q)
        state = model.compute(q)
        for point, p_pin in zip(spec.points, state.positions, strict=True):
            if point.frame not in pybullet_links:
                unknown.append(f"{point.name} ({point.frame})")
                continue
            pos, quat = world.link_pose(point.frame)
            rot = np.array(pb.getMatrixFromQuaternion(quat)).reshape(3, 3)
            error = float(np.linalg.norm(p_pin - (pos + rot @ np.asarray(point.offset))))
            if error > worst:
                worst, worst_point = error, point.name
    world.reset(model.home)
    figures = {"max_error_m": worst, "configurations": float(len(configs)), "points": float(len(spec.points))}
    if unknown:
        names = sorted(set(unknown))
        return CheckResult(
            "kinematics", False, f"points on frames PyBullet has no link for: {names}", figures
        )
    passed = worst <= options.kinematics_tol
    at = f" at {worst_point}" if worst_point else ""
    summary = (
        f"{len(spec.points)} points at {len(configs)} configurations: Pinocchio vs PyBullet "
        f"max {worst:.2e} m{at} (tol {options.kinematics_tol:.0e} m)"
    )
    return CheckResult("kinematics", passed, summary, figures)


# ------------------------------------------------------------------------------ limits
def check_limits(spec: RobotSpec, model: RobotModel, world: World, options: CheckOptions) -> CheckResult:
    """The URDF's limits as Pinocchio and PyBullet read them, the file's against them, home inside."""
    problems: list[str] = []
    perm = [model.model.getJointId(j) for j in spec.joints]
    urdf_v = np.array([model.model.velocityLimit[model.model.joints[j].idx_v] for j in perm])
    for what, ours, theirs in (
        ("lower position", model.q_lower, world.q_lower),
        ("upper position", model.q_upper, world.q_upper),
        ("velocity", urdf_v, world.v_max),
    ):
        for i in np.flatnonzero(np.abs(ours - theirs) > LIMIT_TOL):
            problems.append(
                f"{spec.joints[i]}: {what} limit {ours[i]:.6g} (Pinocchio) != {theirs[i]:.6g} (PyBullet)"
            )
    problems += _declared_limits(spec, model, urdf_v)
    margin = np.minimum(model.home - model.q_lower, model.q_upper - model.home)  # (nv,)
    k = int(np.argmin(margin))
    if margin[k] < 0:
        problems.append(f"home[{k}] {spec.joints[k]} = {model.home[k]:.6g} is outside the limits")
    settle = model.a_max / model.j_max  # (nv,) [s] to full acceleration
    figures = {
        "home_margin_rad": float(margin[k]),
        "a_max_min": float(model.a_max.min()),
        "a_max_max": float(model.a_max.max()),
        "j_max_min": float(model.j_max.min()),
        "j_max_max": float(model.j_max.max()),
        "v_max_min": float(model.v_max.min()),
        "v_max_max": float(model.v_max.max()),
    }
    summary = (
        f"URDF limits agree (Pinocchio, PyBullet); v_max {_span(model.v_max)} rad/s, a_max "
        f"{_span(model.a_max)} rad/s^2, j_max {_span(model.j_max)} rad/s^3 ({_span(settle * 1e3)} ms "
        f"to full acceleration); home {margin[k]:.3f} rad inside the limits at least ({spec.joints[k]})"
    )
    if problems:
        return CheckResult(
            "limits", False, f"{len(problems)} problems: {problems[0]}", figures, tuple(problems)
        )
    return CheckResult("limits", True, summary, figures)


def _span(values: FloatArray) -> str:
    """The smallest and largest of ``values`` as "lo-hi" (one number if they are equal)."""
    lo, hi = f"{float(np.min(values)):.4g}", f"{float(np.max(values)):.4g}"
    return lo if lo == hi else f"{lo}-{hi}"


def _declared_limits(spec: RobotSpec, model: RobotModel, urdf_v: FloatArray) -> list[str]:
    """The file's ``joint_limits`` entries the controller would not apply (they differ from the URDF's).

    A ``max_velocity`` above the URDF's (only a lower one is applied) and declared
    ``min_position`` / ``max_position`` other than the URDF's (positions come from the URDF).
    """
    entries = _raw_joint_limits(spec)
    where = f"{spec.source} robot.joint_limits"
    out = []
    for i, joint in enumerate(spec.joints):
        entry = entries.get(joint) or {}
        v = entry.get("max_velocity")
        declared = entry.get("has_velocity_limits", v is not None) and isinstance(v, int | float)
        if declared and v > urdf_v[i] + LIMIT_TOL:
            out.append(
                f"{where}.{joint}.max_velocity: {v:.6g} rad/s is above the URDF's {urdf_v[i]:.6g} "
                "(only a lower one is applied)"
            )
        if not entry.get("has_position_limits", "min_position" in entry or "max_position" in entry):
            continue
        for key, urdf in (("min_position", model.q_lower[i]), ("max_position", model.q_upper[i])):
            value = entry.get(key)
            if isinstance(value, int | float) and abs(value - urdf) > LIMIT_TOL:
                out.append(
                    f"{where}.{joint}.{key}: {value:.6g} is not the URDF's {urdf:.6g} "
                    "(position limits come from the URDF: edit it, or drop the key)"
                )
    return out


def _raw_joint_limits(spec: RobotSpec) -> dict[str, Any]:
    """The robot file's ``joint_limits`` mapping as written (keys the spec does not keep)."""
    if spec.source is None:
        return {}
    with Path(spec.source).open() as f:
        data = yaml.safe_load(f)
    limits = data.get("robot", {}).get("joint_limits") if isinstance(data, dict) else None
    return limits if isinstance(limits, dict) else {}


# ------------------------------------------------------------------------------ home
def home_target_poses(spec: RobotSpec, model: RobotModel) -> tuple[TargetPose, ...]:
    """Each target where its goals are met at home: what to paste into the robot file's ``targets:``.

    Position: the heaviest goal's point at home (less its rotated offset). Orientation: the
    rotation nearest the file's that carries each goal's offset onto its point at home (the
    weighted Kabsch solution; the file's own orientation when it already fits). The tool tip
    frame is then the target's, e.g. the LWR's pen tip with its z axis along the pen.
    """
    state = model.compute(model.home)
    out = []
    for t in spec.targets:
        goals = [g for g in spec.goals if g.target == t.name]
        r_file = quaternion_matrix(t.orientation)
        file_error = _goal_error(spec, state.positions, goals, np.asarray(t.position), r_file)
        if not goals:
            out.append(TargetPose(t.name, t.topic, t.position, t.orientation, math.nan, math.nan))
            continue
        primary = max(goals, key=lambda g: g.weight)
        rot = r_file
        for _ in range(3):  # the position depends on the rotation only through a nonzero offset
            position = _point(spec, state.positions, primary.point) - rot @ np.asarray(primary.offset)
            rot = _nearest_rotation(
                r_file,
                [(np.asarray(g.offset), _point(spec, state.positions, g.point) - position) for g in goals],
            )
        position = _point(spec, state.positions, primary.point) - rot @ np.asarray(primary.offset)
        quat = _quaternion(rot, t.orientation)
        error = _goal_error(spec, state.positions, goals, position, quaternion_matrix(quat))
        pos = _triple(position)
        points = tuple((g.name, g.point, _triple(_point(spec, state.positions, g.point))) for g in goals)
        out.append(TargetPose(t.name, t.topic, pos, quat, error, file_error, points))
    return tuple(out)


def _triple(v: FloatArray) -> tuple[float, float, float]:
    return (float(v[0]), float(v[1]), float(v[2]))


def check_home(spec: RobotSpec, model: RobotModel, options: CheckOptions) -> CheckResult:
    """Every goal within ``home_tol`` of its point at home, with the file's targets (as test_robots)."""
    state = model.compute(model.home)
    errors = {}
    for g in spec.goals:
        p = _point(spec, state.positions, g.point)
        if g.attach is not None:
            vertex = _point(spec, state.positions, g.attach)
        else:
            t = spec.target(str(g.target))
            vertex = np.asarray(t.position) + quaternion_matrix(t.orientation) @ np.asarray(g.offset)
        errors[g.name] = float(np.linalg.norm(p - vertex))
    bad = [n for n, e in errors.items() if e >= options.home_tol + _goal(spec, n).desired]
    figures = {f"{n}_error_m": e for n, e in errors.items()}
    listed = ", ".join(f"{n} {e * 1e3:.3f} mm" for n, e in errors.items())
    if bad:
        poses = ["paste into the robot file's targets: (the home tip pose):"]
        poses += ["  " + t.yaml() for t in home_target_poses(spec, model)]
        return CheckResult(
            "home",
            False,
            f"the targets are not at the home tip pose: goal errors at home {listed} (tol "
            f"{options.home_tol * 1e3:g} mm)",
            figures,
            tuple(poses),
        )
    tol = f"tol {options.home_tol * 1e3:g} mm"
    return CheckResult(
        "home", True, f"the file's targets at home: goal errors {listed or '-'} ({tol})", figures
    )


def _goal(spec: RobotSpec, name: str) -> GoalSpec:
    return next(g for g in spec.goals if g.name == name)


def _point(spec: RobotSpec, positions: FloatArray, name: str) -> FloatArray:
    return np.asarray(positions[spec.point_index(name)])


def _goal_error(
    spec: RobotSpec, positions: FloatArray, goals: Sequence[GoalSpec], position: FloatArray, rot: FloatArray
) -> float:
    """[m] the largest distance of a goal's point to its vertex with the target at (position, rot)."""
    if not goals:
        return math.nan
    return max(
        float(np.linalg.norm(_point(spec, positions, g.point) - (position + rot @ np.asarray(g.offset))))
        for g in goals
    )


def _nearest_rotation(r0: FloatArray, pairs: Sequence[tuple[FloatArray, FloatArray]]) -> FloatArray:
    """The rotation R maximising sum o^T... : R o ~ d for each (o, d), ties broken towards ``r0``.

    Kabsch: H = sum o d^T (plus 1e-9 of r0's own axes, which only decides the directions the
    pairs leave free), H = U S V^T, R = V diag(1, 1, det) U^T.
    """
    h = 1e-9 * r0.T  # sum over the axes e_k of e_k (r0 e_k)^T
    for o, d in pairs:
        h = h + np.outer(o, d)
    u, _, vt = np.linalg.svd(h)
    sign = float(np.sign(np.linalg.det(vt.T @ u.T))) or 1.0
    return np.asarray(vt.T @ np.diag([1.0, 1.0, sign]) @ u.T)


def _quaternion(rot: FloatArray, like: Sequence[float]) -> tuple[float, float, float, float]:
    """The unit quaternion (x, y, z, w) of ``rot`` (Pinocchio's), of the sign nearest ``like``."""
    q = np.asarray(pin.Quaternion(np.asarray(rot, dtype=float)).normalized().coeffs(), dtype=float)
    if float(np.dot(q, np.asarray(like, dtype=float))) < 0:
        q = -q
    return (float(q[0]), float(q[1]), float(q[2]), float(q[3]))


def _num(v: float, digits: int) -> str:
    """``v`` rounded to ``digits`` decimals, written as YAML reads it back (no -0.0, no 1e-07)."""
    r = round(float(v), digits)
    text = f"{r:.{digits}f}".rstrip("0")
    text = text + "0" if text.endswith(".") else text
    return "0.0" if text in ("-0.0", "0.0") else text


# ------------------------------------------------------------------------------ jacobians
def check_jacobians(model: RobotModel, options: CheckOptions) -> CheckResult:
    """Central differences of the point Jacobians, every edge kind's rows and the damper rows."""
    rng = np.random.default_rng(options.seed + 1)
    worst: dict[str, float] = {}
    space = _full_space(model, rng)

    def record(kind: str, error: float) -> None:
        worst[kind] = max(worst.get(kind, 0.0), error)

    for _ in range(options.jacobian_configs):
        q = model.random_configuration(rng)
        state = model.compute(q)
        record("points", _fd_error(lambda x: model.compute(x).positions, q, state.jacobians))
        ev = space.evaluate(state)
        num = _numeric_jacobian(lambda x: space.evaluate(model.compute(x)).phi, q)
        start = 0
        for block in ev.blocks:
            rows = slice(start, start + block.size)
            record(f"{block.kind} edges", float(np.max(np.abs(num[rows] - block.jacobian), initial=0.0)))
            start += block.size
        for kind, error in _damper_errors(model, q, rng).items():
            record(kind, error)
    failed = [k for k, e in worst.items() if not e < options.jacobian_tol]
    figures = {f"{k.replace(' ', '_')}_fd_error": e for k, e in worst.items()}
    figures["max_fd_error"] = max(worst.values(), default=0.0)
    listed = ", ".join(f"{k} {e:.1e}" for k, e in worst.items())
    summary = (
        f"|J - J_fd|_inf at {options.jacobian_configs} configurations (h {FD_STEP:g}): {listed} "
        f"(tol {options.jacobian_tol:g})"
    )
    return CheckResult("jacobians", not failed, summary, figures)


def _full_space(model: RobotModel, rng: np.random.Generator) -> RelativeDistanceSpace:
    """The robot's goals and link edges plus one of each edge kind, as test_jacobians builds it.

    A world goal, a robot-robot goal, link pairs, three obstacles (one moving).
    """
    names = model.point_names
    extra = (
        GoalSpec("fd_world", names[-1], "fd_target", None, (0.0, 0.0, 0.0), 1.0, 7.0, 0.0),
        GoalSpec("fd_robot_robot", names[0], None, names[-1], (0.0, 0.0, 0.0), 0.3, 5.0, 0.0),
    )
    pairs = tuple((names[i], names[j]) for i in range(len(names)) for j in range(i + 1, len(names)))[:12]
    space = RelativeDistanceSpace(
        model,
        goals=model.spec.goals + extra,
        link_pairs=tuple(dict.fromkeys(model.spec.link_edges + pairs)),
        obstacle_k=15.0,
        obstacle_influence=100.0,
        obstacle_lookahead=0.1,
    )
    home = model.compute(model.home).positions
    for t in model.spec.targets:  # a few cm off their home pose: the goal edges away from d = 0
        space.set_target_pose(t.name, np.asarray(t.position) + rng.normal(0.0, 0.05, 3), np.eye(3))
    space.set_goal("fd_world", home[-1] + rng.uniform(-0.3, 0.3, 3))
    coll = np.flatnonzero(model.radii > 0)
    for i in range(3):
        centre = home[coll[rng.integers(len(coll))]] if len(coll) else home[-1]
        velocity = rng.normal(0.0, 0.5, 3) if i == 2 else np.zeros(3)
        space.add_obstacle(f"fd{i}", centre + rng.normal(0.0, 0.2, 3), 0.05, velocity=velocity)
    return space


def _numeric_jacobian(f: Callable[[FloatArray], FloatArray], q: FloatArray) -> FloatArray:
    cols = []
    for k in range(q.shape[0]):
        dq = np.zeros_like(q)
        dq[k] = FD_STEP
        cols.append((f(q + dq) - f(q - dq)) / (2 * FD_STEP))
    return np.stack(cols, axis=-1)


def _fd_error(f: Callable[[FloatArray], FloatArray], q: FloatArray, analytic: FloatArray) -> float:
    return float(np.max(np.abs(_numeric_jacobian(f, q) - analytic), initial=0.0))


def _damper_errors(model: RobotModel, q: FloatArray, rng: np.random.Generator) -> dict[str, float]:
    """The safety layer's damper rows against the central differences of the pairs' distances.

    Obstacle pairs: n^T J; robot-robot pairs: n^T (J_a - J_b).
    """
    coll = np.flatnonzero(model.radii > 0).astype(np.intp)
    if coll.size < 2:
        return {}
    state = model.compute(q)
    centres = state.positions[rng.choice(coll, 3)] + rng.normal(0.0, 0.15, (3, 3))
    radii = np.array([0.05, 0.08, 0.03])
    velocities = np.zeros((3, 3))
    velocities[1] = rng.normal(0.0, 0.5, 3)
    params = SafetyParams(influence=100.0)
    rows = obstacle_rows(state, coll, model.radii[coll], centres, radii, velocities, params)

    def obstacle_distances(x: FloatArray) -> FloatArray:  # (Mc * 3,): pair (j, e) at j * 3 + e
        p = model.compute(x).positions[coll]
        return (np.linalg.norm(p[:, None, :] - centres, axis=2) - model.radii[coll][:, None] - radii).reshape(
            -1
        )

    index = {(int(j), e): k for k, (j, e) in enumerate((j, e) for j in coll for e in range(3))}
    kept = [index[(int(j), int(e))] for j, e in zip(rows.first, rows.second, strict=True)]
    out = {"obstacle damper rows": _row_error(obstacle_distances, q, kept, rows.a)}
    half = coll.size // 2
    first, second = np.repeat(coll[:half], coll.size - half), np.tile(coll[half:], half)
    pairs = self_rows(state, first, second, model.radii, params)

    def pair_distances(x: FloatArray) -> FloatArray:
        p = model.compute(x).positions
        return np.asarray(
            np.linalg.norm(p[first] - p[second], axis=1) - model.radii[first] - model.radii[second]
        )

    index = {(int(a), int(b)): k for k, (a, b) in enumerate(zip(first, second, strict=True))}
    kept = [index[(int(a), int(b))] for a, b in zip(pairs.first, pairs.second, strict=True)]
    out["self damper rows"] = _row_error(pair_distances, q, kept, pairs.a)
    return out


def _row_error(f: Callable[[FloatArray], FloatArray], q: FloatArray, kept: list[int], a: FloatArray) -> float:
    """Kept rows against their finite differences; the rows left out must be those no joint moves."""
    num = _numeric_jacobian(f, q)
    error = float(np.max(np.abs(num[kept] - a), initial=0.0))
    dropped = np.setdiff1d(np.arange(num.shape[0]), kept)
    return max(error, float(np.max(np.abs(num[dropped]), initial=0.0)))


# ------------------------------------------------------------------------------ enclosure
def covered_links(spec: RobotSpec, world: World, how: str = "auto") -> tuple[str, ...]:
    """The links whose geometry the spheres must enclose.

    ``all``: every link; ``moving``: those a controlled joint moves; ``auto``: the moving ones
    and the fixed ones that carry a collision sphere (the LWR's and the iiwa's base; not
    Baxter's torso, head and pedestal, which the controller cannot move and does not model).
    """
    every = (world.base_link, *world.link_names)
    if how == "all":
        return every
    if how == "moving":
        return tuple(world.moving_links)
    if how != "auto":
        raise ValueError(f"links: expected auto, moving or all, got {how!r}")
    sphere_frames = {p.frame for p in spec.points if p.radius > 0}
    moving = set(world.moving_links)
    return tuple(n for n in every if n in moving or n in sphere_frames)


@dataclass
class _LinkTally:
    probes: int = 0
    violations: int = 0
    worst: float = -math.inf  # [m] largest excess
    gaps: list[float] = field(default_factory=list)  # [m]


def check_enclosure(spec: RobotSpec, model: RobotModel, world: World, options: CheckOptions) -> CheckResult:
    """Controller distance <= PyBullet distance + cover_tol for random probes and configurations."""
    links = covered_links(spec, world, options.links)
    rng = np.random.default_rng(options.seed + 2)
    collision = model.radii > 0
    radii = model.radii[collision]
    if not np.any(collision):
        return CheckResult(
            "enclosure", False, "the robot file has no collision spheres (points with radius > 0)"
        )
    if not links:
        return CheckResult("enclosure", False, f"no link to cover (links: {options.links})")
    n_configs = max(1, min(options.probe_configs, options.probes))
    configs = [model.home] + [model.random_configuration(rng) for _ in range(n_configs - 1)]
    per_config = np.diff(np.linspace(0, options.probes, n_configs + 1).round().astype(int))
    tally: dict[str, _LinkTally] = {}
    excess_all: list[float] = []
    key = ("check_robot", "probe")
    world.clear_obstacles()
    try:
        for q, count in zip(configs, per_config, strict=True):
            world.reset(q)
            centres = model.compute(q).positions[collision]  # (Mc, 3)
            anchors = [world.link_pose(n)[0] for n in links]
            for _ in range(int(count)):
                direction = rng.normal(size=3)
                c = anchors[rng.integers(len(anchors))] + direction / np.linalg.norm(direction) * rng.uniform(
                    0.0, PROBE_REACH
                )
                r = float(rng.uniform(*PROBE_RADII))
                world.upsert_obstacle(key, c, r)
                d_bullet, link = world.nearest_link(key, PROBE_MAX_DISTANCE, links)
                d_ctrl = min(
                    float(np.min(np.linalg.norm(centres - c, axis=1) - radii)) - r, PROBE_MAX_DISTANCE
                )
                # Inside the geometry the two penetration depths are not comparable (the spheres'
                # one is not the signed distance of their union): the controller must then see a
                # contact too.
                excess = d_ctrl - max(d_bullet, 0.0)
                excess_all.append(excess)
                t = tally.setdefault(link or NONE_NEAR, _LinkTally())
                t.probes += 1
                t.violations += int(excess > options.cover_tol)
                t.worst = max(t.worst, excess)
                if 0.0 <= d_bullet < GAP_RANGE:  # the gap that matters: near the robot, outside it
                    t.gaps.append(d_bullet - d_ctrl)
    finally:
        world.clear_obstacles()
        world.reset(model.home)
    return _enclosure_result(options, links, len(configs), tally, excess_all)


def _enclosure_result(
    options: CheckOptions,
    links: Sequence[str],
    configs: int,
    tally: dict[str, _LinkTally],
    excess: list[float],
) -> CheckResult:
    """The enclosure's figures, its summary and the per-link table."""
    if set(tally) == {NONE_NEAR}:
        return CheckResult(
            "enclosure",
            False,
            f"PyBullet finds no collision geometry within {PROBE_MAX_DISTANCE:g} m of any probe: the URDF's "
            f"covered links {list(links)} have none (nothing to enclose, nothing checked)",
        )
    violations = sum(t.violations for t in tally.values())
    worst_link = max(tally, key=lambda n: tally[n].worst)
    worst = tally[worst_link].worst
    gaps = [g for t in tally.values() for g in t.gaps]
    gap_median = float(np.median(gaps)) if gaps else math.nan
    figures = {
        "probes": float(len(excess)),
        "violations": float(violations),
        "worst_excess_m": float(worst),
        "gap_median_m": gap_median,
        "gap_mean_m": float(np.mean(gaps)) if gaps else math.nan,
        "gap_max_m": float(np.max(gaps)) if gaps else math.nan,
        "covered_links": float(len(links)),
    }
    summary = (
        f"{len(excess)} probes at {configs} configurations, {len(links)} links: {violations} violations "
        f"(excess > {options.cover_tol * 1e3:+.1f} mm); worst excess {worst * 1e3:+.2f} mm at {worst_link}; "
        f"gap within {GAP_RANGE:g} m: median {gap_median * 1e3:.1f} mm, "
        f"max {figures['gap_max_m'] * 1e3:.1f} mm"
    )
    rows = [
        f"{'link':<28} {'probes':>6} {'violations':>10} {'worst excess [mm]':>17} {'median gap [mm]':>15}"
    ]
    for name in sorted(tally, key=lambda n: -tally[n].worst):
        t = tally[name]
        gap = f"{np.median(t.gaps) * 1e3:.1f}" if t.gaps else "-"
        rows.append(f"{name:<28} {t.probes:>6} {t.violations:>10} {t.worst * 1e3:>+17.2f} {gap:>15}")
    return CheckResult("enclosure", violations == 0, summary, figures, tuple(rows))


# ------------------------------------------------------------------------------ reach
def reach_offset(position: FloatArray, length: float) -> FloatArray:
    """[m] the reach check's target displacement: ``length`` towards the base (the z axis) and up."""
    horizontal = np.array([-position[0], -position[1], 0.0])
    norm = float(np.linalg.norm(horizontal))
    direction = horizontal / norm if norm > 1e-2 else np.array([1.0, 0.0, 0.0])
    direction = direction + np.array([0.0, 0.0, 0.5])
    return np.asarray(length * direction / np.linalg.norm(direction))


def check_reach(spec: RobotSpec, model: RobotModel, options: CheckOptions) -> CheckResult:
    """The shipped Session in the ideal loop from home, every target moved ``reach_offset`` away.

    Measured: the report's tip goal and the session's task goal (its heaviest world goal:
    Baxter's cup, whose bottle tip goal is attached to the other hand).
    """
    session = Session(spec, {"recovery": "off"}, model=model)
    try:
        dt = session.period
        rows = {spec.report.tip_goal: session.space.goal_index(spec.report.tip_goal)}
        if session.task_goal is not None:
            rows.setdefault(session.space.goal_names[session.task_goal], session.task_goal)
        poses = home_target_poses(spec, model)
        moved = {
            p.name: np.asarray(p.position) + reach_offset(np.asarray(p.position), options.reach_offset)
            for p in poses
        }

        def inputs(k: int, _t: float, t_ns: int) -> None:
            if k == 0:
                for p in poses:
                    session.set_target(p.name, moved[p.name], quaternion_matrix(p.orientation), t_ns, t_ns)

        loop = IdealLoop(session, model, model.home.copy(), dt)
        errors: dict[str, list[float]] = {name: [] for name in rows}
        calm = 0
        for step in loop.run(range(round(options.reach_time / dt)), inputs):
            r = None if step.command is None else step.command.step
            for name, row in rows.items():
                errors[name].append(math.inf if r is None else session.direct_error(r, row))
            moving = step.command is None or float(np.max(np.abs(step.command.velocity))) >= 1e-4
            calm = 0 if moving else calm + 1
            if calm >= 50 and max(e[-1] for e in errors.values()) < options.reach_tol / 10:
                break
        faults = int(session.counters["faults"])
    finally:
        session.close()
    return _reach_result(options, dt, errors, loop, faults)


def _reach_result(
    options: CheckOptions, dt: float, errors: dict[str, list[float]], loop: IdealLoop, faults: int
) -> CheckResult:
    """The reach's figures: each goal's final error, the steps until all stayed within tolerance."""
    final = {name: (e[-1] if e else math.inf) for name, e in errors.items()}
    settled = 0
    for e in errors.values():
        outside = np.flatnonzero(~(np.asarray(e) <= options.reach_tol))
        settled = max(settled, int(outside[-1]) + 1 if outside.size else 0)
    steps = max(len(e) for e in errors.values())
    figures = {f"{name}_error_m": value for name, value in final.items()}
    figures.update(
        {
            "error_m": max(final.values()),
            "settle_steps": float(settled),
            "settle_time_s": settled * dt,
            "steps_run": float(steps),
            "refused": float(loop.refused),
            "accel_violations": float(loop.accel_violations),
            "faults": float(faults),
            "offset_m": options.reach_offset,
        }
    )
    listed = ", ".join(f"{name} {value * 1e3:.3f} mm" for name, value in final.items())
    problems = [
        f"{name} error {value * 1e3:.2f} mm > {options.reach_tol * 1e3:g} mm after {steps} steps"
        for name, value in final.items()
        if not value <= options.reach_tol
    ]
    if loop.refused or loop.accel_violations or faults:
        problems.append(
            f"{loop.refused} commands a drive would refuse, {loop.accel_violations} above the "
            f"acceleration limits, {faults} faults"
        )
    summary = (
        f"targets {options.reach_offset * 1e2:g} cm from the home tip pose: {listed}; within "
        f"{options.reach_tol * 1e3:g} mm after {settled} steps ({settled * dt:.3f} s); "
        f"{loop.refused} refused, {loop.accel_violations} over a_max"
    )
    if problems:
        return CheckResult("reach", False, "; ".join(problems), figures)
    return CheckResult("reach", True, summary, figures)


# ------------------------------------------------------------------------------ the report
def format_report(check: RobotCheck, details: bool = True) -> str:
    """The table check_robot prints: one row per check, then the details and the home tip pose."""
    name = check.spec.name if check.spec else check.robot
    lines = [f"check_robot {name}"]
    width = max(len(r.name) for r in check.results)
    for r in check.results:
        lines.append(
            f"  {r.name:<{width}}  {'PASS' if r.passed else 'FAIL'}  {r.summary}  [{r.seconds:.1f} s]"
        )
    if details:
        for r in check.results:
            if r.details:
                lines.append(f"{r.name}:")
                lines += [f"  {d}" for d in r.details]
    if check.home:
        lines.append(format_home(check.home))
    failed = [r.name for r in check.results if not r.passed]
    verdict = "all PASS" if not failed else f"FAIL: {', '.join(failed)}"
    lines.append(f"{name}: {verdict} ({len(check.results)} checks, {check.seconds:.1f} s)")
    return "\n".join(lines)


def format_home(poses: Sequence[TargetPose]) -> str:
    """The home tip pose as the robot file's ``targets:`` list, with each goal's error there."""
    lines = ["home tip pose (the robot file's targets: at home; paste over them):", "  targets:"]
    for p in poses:
        lines.append("    " + p.yaml())
        for goal, point, at in p.points:
            lines.append(f"    # goal {goal}: point {point} at home at [{', '.join(_num(v, 6) for v in at)}]")
        lines.append(
            f"    # {p.name}: goal error at home {p.error * 1e3:.3f} mm with this pose, "
            f"{p.file_error * 1e3:.3f} mm with the file's"
        )
    return "\n".join(lines)
