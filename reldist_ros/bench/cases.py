"""The push benchmark's seeded cases: obstacles that would hit the arm (issue #10).

Cases (robots ``lwr`` and ``baxter``; the target holds the tool where it is at home, except in
``drag``; the hand is a sphere of radius HAND_RADIUS = 5 cm; every motion is piecewise linear
at the case's speed, so obstacle velocities are exact):

* ``push``: the hand appears 32 cm (surface distance) from a collision point of a movable link,
  in a seeded random direction perpendicular to the link, comes at it, stops where the point was
  at the start, holds there HOLD = 1 s and is withdrawn the way it came;
* ``pinch``: two hands do the same from opposite sides, stopping 2 cm short of each other;
* ``sweep``: a hand passes through a link point (2 cm seeded lateral offset at most) and out
  the other side at constant speed, without stopping;
* ``hover``: a hand comes at the tool (the collision point nearest the tip goal's point), stops
  where it would overlap the tool's real geometry by 2 cm, bobs +-1 cm there for 1.5 s, leaves
  (the task against the clearance);
* ``drag``: a static sphere stands where a collision point of the arm would be after the target
  moves 15 cm in a seeded horizontal direction at the case's speed (found by running the
  target motion without obstacles); the target drags the arm into it; the sphere is removed
  1.5 s after the target stops;
* ``between`` (Baxter only): a hand comes between the two arms (to the midpoint of their
  nearest pair of collision points), then goes to the left arm until it would overlap its real
  geometry by 3 cm, then across to the right arm likewise, and back out.

Paths are checked at generation against the fixed geometry (base, torso, head: what no joint
moves) so that no case drives a hand into a part that cannot give way; a start that is already
within 10 cm of the arm is refused too (a new seeded draw is taken). Timings: the hand appears
at T_APPEAR = 0.1 s; the case ends AFTER = 1.5 s after the last obstacle left.
"""

from __future__ import annotations

import math
import zlib
from collections.abc import Callable, Sequence

import numpy as np
import numpy.typing as npt

from reldist_ros.bench.core_run import run_core
from reldist_ros.bench.errors import GeneratorError
from reldist_ros.bench.robot import Robot
from reldist_ros.bench.schedule import Case, ObstaclePath, Path3, linear_path

FloatArray = npt.NDArray[np.float64]

ROBOTS = ("lwr", "baxter")
KINDS = ("push", "pinch", "sweep", "hover", "drag", "between")
SPEEDS = (0.25, 0.5, 0.75, 1.0, 1.5)  # [m/s]
DEFAULT_SPEEDS = (0.5, 1.0)  # [m/s] the default run (short); the full run takes SPEEDS
HAND_RADIUS = 0.05  # [m]
START_GAP = 0.32  # [m] surface distance hand <-> link sphere when the hand appears
T_APPEAR = 0.1  # [s]
HOLD = 1.0  # [s] a push holds this long where the link point was
HOVER = 1.5  # [s]
AFTER = 1.5  # [s] measured after the last obstacle left
DRAG_DISTANCE = 0.15  # [m] the drag target moves this far
START_CLEARANCE = 0.10  # [m] a hand appears at least this far from the arm
KEY_NS = "bench"  # marker namespace of the obstacles


def _perpendicular(rng: np.random.Generator, axis: FloatArray) -> FloatArray:
    while True:
        u = rng.normal(size=3)
        u -= (u @ axis) * axis
        norm = float(np.linalg.norm(u))
        if norm > 1e-3:
            return u / norm


def _segment(a: FloatArray, b: FloatArray, n: int = 24) -> list[FloatArray]:
    return [a + s * (b - a) for s in np.linspace(0.0, 1.0, n)]


def _timed(start_t: float, speed: float, points: Sequence[FloatArray], holds: Sequence[float]) -> Path3:
    """Knots through ``points`` at ``speed``, holding ``holds[i]`` s at point i (after the first)."""
    times, knots = [start_t], [points[0]]
    t = start_t
    for p, hold in zip(points[1:], holds, strict=True):
        t += float(np.linalg.norm(p - knots[-1])) / speed
        times.append(t)
        knots.append(p)
        if hold > 0:
            t += hold
            times.append(t)
            knots.append(p)
    return linear_path(times, knots)


def static_target(robot: Robot) -> Path3:
    """The robot file's first target, held where it is at home."""
    p0 = np.asarray(robot.target.position, dtype=float)
    return linear_path([0.0], [p0])


def _rng(seed: int, robot: str, kind: str, attempt: int = 0) -> np.random.Generator:
    """One generator per (seed, robot, kind): the same geometry at every speed."""
    return np.random.default_rng([seed, zlib.crc32(f"{robot}/{kind}".encode()), attempt])


def _aim(robot: Robot, rng: np.random.Generator) -> tuple[int, FloatArray, FloatArray]:
    """A movable collision point, its position and a random direction perpendicular to its link."""
    i = int(rng.choice(robot.movable))
    return i, robot.state.positions[i].copy(), _perpendicular(rng, robot.axis(i))


def _start_distance(robot: Robot, i: int) -> float:
    return float(robot.model.radii[i]) + HAND_RADIUS + START_GAP


def _arrival_ok(robot: Robot, start: FloatArray) -> bool:
    return robot.probe(start, HAND_RADIUS) > START_CLEARANCE


def _push(robot: Robot, speed: float, seed: int, rng: np.random.Generator) -> Case:
    i, p, n = _aim(robot, rng)
    start = p + n * _start_distance(robot, i)
    if not (_arrival_ok(robot, start) and robot.path_clear(_segment(start, p), HAND_RADIUS)):
        raise _Retry
    path = _timed(T_APPEAR, speed, [start, p, start], [HOLD, 0.0])
    t_off = float(path.times[-1])
    obstacle = ObstaclePath((KEY_NS, 0), HAND_RADIUS, path)
    return Case(robot.name, "push", speed, seed, t_off + AFTER, (obstacle,), static_target(robot),
                T_APPEAR, t_off, robot.model.point_names[i])  # fmt: skip


def _pinch(robot: Robot, speed: float, seed: int, rng: np.random.Generator) -> Case:
    i, p, n = _aim(robot, rng)
    obstacles = []
    for k, side in enumerate((1.0, -1.0)):
        start = p + side * n * _start_distance(robot, i)
        stop = p + side * n * (HAND_RADIUS + 0.01)
        if not (_arrival_ok(robot, start) and robot.path_clear(_segment(start, stop), HAND_RADIUS)):
            raise _Retry
        obstacles.append(
            ObstaclePath((KEY_NS, k), HAND_RADIUS, _timed(T_APPEAR, speed, [start, stop, start], [HOLD, 0.0]))
        )
    t_off = max(float(o.path.times[-1]) for o in obstacles)
    return Case(robot.name, "pinch", speed, seed, t_off + AFTER, tuple(obstacles), static_target(robot),
                T_APPEAR, t_off, robot.model.point_names[i])  # fmt: skip


def _sweep(robot: Robot, speed: float, seed: int, rng: np.random.Generator) -> Case:
    i, p, n = _aim(robot, rng)
    side = np.cross(robot.axis(i), n)
    through = p + rng.uniform(-0.02, 0.02) * side
    d = _start_distance(robot, i)
    start, end = through + n * d, through - n * d
    if not (
        _arrival_ok(robot, start)
        and _arrival_ok(robot, end)
        and robot.path_clear(_segment(start, end, 40), HAND_RADIUS)
    ):
        raise _Retry
    path = _timed(T_APPEAR, speed, [start, end], [0.0])
    t_off = float(path.times[-1])
    obstacle = ObstaclePath((KEY_NS, 0), HAND_RADIUS, path)
    return Case(robot.name, "sweep", speed, seed, t_off + AFTER, (obstacle,), static_target(robot),
                T_APPEAR, t_off, robot.model.point_names[i])  # fmt: skip


def _hover(robot: Robot, speed: float, seed: int, rng: np.random.Generator) -> Case:
    i = robot.tool
    p = robot.state.positions[i].copy()
    n = _perpendicular(rng, robot.axis(i))
    start = p + n * _start_distance(robot, i)
    if not (_arrival_ok(robot, start) and robot.path_clear(_segment(start, p), HAND_RADIUS)):
        raise _Retry
    stop = robot.contact(start, p, HAND_RADIUS, 0.02)
    bob = [stop + n * 0.01, stop - n * 0.01] * 3
    t_stop = T_APPEAR + float(np.linalg.norm(stop - start)) / speed
    times = [T_APPEAR, t_stop, *(t_stop + HOVER / 7 * (k + 1) for k in range(6)), t_stop + HOVER]
    t_back = t_stop + HOVER + float(np.linalg.norm(stop - start)) / speed
    path = linear_path([*times, t_back], [start, stop, *bob, stop, start])
    obstacle = ObstaclePath((KEY_NS, 0), HAND_RADIUS, path)
    return Case(robot.name, "hover", speed, seed, t_back + AFTER, (obstacle,), static_target(robot),
                T_APPEAR, t_back, robot.model.point_names[i])  # fmt: skip


def _drag(robot: Robot, speed: float, seed: int, rng: np.random.Generator) -> Case:
    p0 = np.asarray(robot.target.position, dtype=float)
    u = rng.normal(size=3)
    u[2] = 0.0
    u /= np.linalg.norm(u)
    t_move = 0.3
    t_stop = t_move + DRAG_DISTANCE / speed
    target = linear_path([0.0, t_move, t_stop], [p0, p0, p0 + DRAG_DISTANCE * u])
    t_off = t_stop + HOLD + 0.5
    # Where the arm goes without obstacles: the sphere stands where one of its points ends up.
    probe_case = Case(robot.name, "drag", speed, seed, t_stop + 0.5, (), target, 0.0, 0.0, "")
    trace = run_core(robot, probe_case, "off")
    end = robot.model.compute(trace.q[-1]).positions
    tip_end = end[robot.tip_point]
    home = robot.state.positions
    options = [
        int(i)
        for i in robot.movable
        if np.linalg.norm(end[i] - home[i]) > 0.08 and np.linalg.norm(end[i] - tip_end) > 0.12
    ]
    rng.shuffle(options)
    for i in options:
        c = end[i].copy()
        if robot.probe(c, HAND_RADIUS) > 0.03 and robot.path_clear([c], HAND_RADIUS):
            obstacle = ObstaclePath((KEY_NS, 0), HAND_RADIUS, linear_path([0.0, t_off], [c, c]))
            return Case(robot.name, "drag", speed, seed, t_off + AFTER, (obstacle,), target, 0.0, t_off,
                        robot.model.point_names[i], f"target moves {u.round(2).tolist()}")  # fmt: skip
    raise _Retry


def _between(robot: Robot, speed: float, seed: int, rng: np.random.Generator) -> Case:
    names = robot.model.point_names
    left = [i for i in robot.movable if names[i].startswith("l_")]
    right = [i for i in robot.movable if names[i].startswith("r_")]
    if not left or not right:
        raise GeneratorError(f"{robot.name}: 'between' needs a two-armed robot (l_/r_ collision points)")
    p = robot.state.positions
    a, b = min(
        ((i, j) for i in left for j in right), key=lambda ij: float(np.linalg.norm(p[ij[0]] - p[ij[1]]))
    )
    m = 0.5 * (p[a] + p[b])
    gap = (p[b] - p[a]) / np.linalg.norm(p[b] - p[a])
    n = _perpendicular(rng, gap)
    if n[0] < 0:
        n = -n  # from the front
    if n[0] < 0.3:
        raise _Retry
    start = m + n * (HAND_RADIUS + START_GAP + 0.1)
    if not (_arrival_ok(robot, start) and robot.path_clear(_segment(start, m), HAND_RADIUS)):
        raise _Retry
    if robot.probe(m, HAND_RADIUS) <= 0.0:
        raise GeneratorError(f"{robot.name}: the hand between the arms touches them at the midpoint")
    to_left = robot.contact(m, p[a], HAND_RADIUS, 0.03)
    to_right = robot.contact(m, p[b], HAND_RADIUS, 0.03)
    path = _timed(T_APPEAR, speed, [start, m, to_left, to_right, m, start], [0.0, 0.5, 0.5, 0.0, 0.0])
    t_off = float(path.times[-1])
    obstacle = ObstaclePath((KEY_NS, 0), HAND_RADIUS, path)
    return Case(robot.name, "between", speed, seed, t_off + AFTER, (obstacle,), static_target(robot),
                T_APPEAR, t_off, f"{names[a]}|{names[b]}")  # fmt: skip


class _Retry(Exception):
    """The seeded draw does not fit (path through fixed geometry, start too near): draw again."""


GENERATORS: dict[str, Callable[[Robot, float, int, np.random.Generator], Case]] = {
    "push": _push,
    "pinch": _pinch,
    "sweep": _sweep,
    "hover": _hover,
    "drag": _drag,
    "between": _between,
}


def make_case(robot: Robot, kind: str, speed: float, seed: int) -> Case | None:
    """The seeded case; None for ``between`` on a one-armed robot. Raises GeneratorError."""
    if kind not in GENERATORS:
        raise GeneratorError(f"unknown case kind {kind!r}; kinds are {list(KINDS)}")
    if not (speed > 0 and math.isfinite(speed)):
        raise GeneratorError(f"speed must be > 0 m/s, got {speed}")
    if kind == "between" and not any(n.startswith("r_") for n in robot.model.point_names):
        return None
    for attempt in range(200):
        try:
            return GENERATORS[kind](robot, float(speed), seed, _rng(seed, robot.name, kind, attempt))
        except _Retry:
            continue
    raise GeneratorError(f"{robot.name} {kind}: no valid seeded draw in 200 attempts (seed {seed})")
