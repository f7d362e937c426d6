"""The push benchmark: seeded obstacles that would hit the arm, run per control law (issue #10).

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

**Counterfactual.** Every case is first run with avoidance ``off`` (the arm simply tracks its
target) and must penetrate: PyBullet clearance < 0 on the real link geometry. A case that does
not is a bug of the generator and raises :class:`GeneratorError`; it is never kept.

**Unescapable cases** are those no controller within the joint limits (velocity, position,
and the robot file's acceleration and jerk limits) could survive; they are reported apart
(neither success nor failure). The test is an *oracle* run: the task is ignored and at every
control step (500 Hz) it commands the joint velocity that best keeps the arm's collision
spheres from the obstacles, a command stream under the same limits as the controller's: every
velocity lies in the box :func:`reldist_ros.core.limits.velocity_box` gives from the oracle's
own last command (velocity and acceleration; the stream starts at rest), with the robot's
v_max, a_max, j_max, so |dv| <= a_max DT per step. A candidate is a target velocity u inside
the velocity limits, scored by the smallest predicted sphere-model distance over the next
2 ms .. 0.5 s (ORACLE_HORIZONS), where each joint goes from the last command's velocity to u
at its acceleration limit and then holds it (robot points linearised by their Jacobians,
position limits clipped, obstacle centres at their exact future positions: perfect knowledge
of their motion, including obstacles that have not appeared yet; the jerk limit is left out
of the prediction, one period of ramp on the shipped robots); the command is the best u
clipped into the box joint by joint.
~60 candidates: zero (braking), the previous target, the last command's velocity (coasting),
for the nearest pairs the velocity-limit corner along each pair's distance gradient and that
gradient scaled to the limits, the same for the sum of the gradients of the nearest pairs and
for each gradient with its component against another near pair removed, seeded random
corners, then two rounds of moving each joint of the best candidate to its bound or zero. If
even the oracle collides (PyBullet clearance < 0), the case is *unescapable*. Limits of the
method: the oracle is greedy (a one-step choice scored over a short horizon of
acceleration-limited motions, not a plan), linearised, samples the targets rather than solving
the max-min problem exactly, and knows the arm only as its collision spheres (which enclose the
link geometry, so it errs on the safe side); it can therefore call a case unescapable that a
cleverer plan would escape. It always runs in the ideal loop, whatever the mode. When any law
keeps clearance > 0 on a case, the case is escapable by demonstration whatever the oracle did;
by default the oracle only runs on cases where some law collided (``--oracle always`` runs it
on every case).

The clearance of a core run is PyBullet's at every step, with an exact shortcut (see
:class:`ClearanceMeter`); for Baxter the arm <-> arm clearance (World.self_clearance) is
sampled every 10 ms as well (core mode only).

**Modes** (the same cases, ``--mode``):

* ``core`` (default): the core alone in an ideal loop: q_next = q_cmd at 500 Hz, the obstacles
  given to the controller's space with their exact velocities, PyBullet clearance on the real
  link geometry (a :class:`~reldist_ros.sim.world.World` posed at q) at every step; each run's
  controller starts its command stream from rest (``reset_motion``), and the steps whose
  velocity change exceeds a_max DT (1 + 1e-6) on some joint are counted (``accel_violations``:
  the controller bounds its commands itself, so 0 is expected);
* ``lockstep``: sim + controller over DDS in lock-step sim time: each case is written as an
  input bag (``target`` PoseStamped and ``obstacles`` MarkerArray at 100 Hz, stamped in sim time)
  and replayed with :func:`reldist_ros.tools.demo.run_system`; metrics from the recorded run
  (:func:`reldist_ros.tools.report.read_run`; ``sim/clearance`` is PyBullet's);
* ``realtime``: the same bags through the sim and the controller in real time, as
  a user runs them; times are the recorder's receive times (the sim's stamps are its simulated
  clock, which falls behind the wall when it cannot keep up).

The bags begin with a lead-in (the target held, no obstacle; LEAD_IN: 2 s of sim time in
lock-step, 15 s in real time, since a loaded machine took more than 10 s to start Baxter's
controller): run_system starts the controller last, and the sim does not wait for its first
answer, so without it the case would begin before the controller is up
(0.37 s of sim time had passed at its first command in lock-step on this machine). A run
whose controller was not commanding when the case began raises GeneratorError. In every
mode the case is first run with ``off`` in that mode, and must penetrate there too.

**Laws** side by side (``--laws``): ``paper`` (paper-literal), ``cost`` (today's controller),
``stop`` (baseline), ``qp`` (the safety layer); ``off`` is the counterfactual only. They are
the parameter overrides of :data:`reldist_ros.core.controller.LAWS`. Without that table (the
safety layer not merged) only ``cost`` (the robot file's controller) exists and ``off`` is
emulated by not giving the controller the obstacles.

**Metrics** per run: success (PyBullet clearance > 0 throughout), min clearance [mm], tip error
[mm] (the robot file's ``report.tip_goal``) while an obstacle is present (mean, max) and after
the last one left (mean), time [s] from the last obstacle leaving until the tip error stays
below 1 mm to the end (None: never), arm displacement [mm] (largest distance of any collision
point from where it was at the start); per robot x law x speed x kind: success rate over the
escapable cases, p5/p50 of the min clearance, means of the tip errors, median of the time back
and of the displacement.

The **commanded motion** of every run (:func:`motion_columns`, from
:func:`reldist_ros.analysis.motion.motion_metrics` on its command stream: in core mode every
step's dq at DT, led by the rest it starts from; in the system modes the recorded
``joint_commands`` velocities as ``report`` reads them, on their stamps): peak |a| / a_max (the
robot file's limits) and its joint, jerk p99 [rad/s^3], reversals per second of the worst
joint; and whether the **posture** came back (:func:`posture_error`: the largest |q - q_before|
[rad] AFTER after the last obstacle left, q_before the configuration just before the first
obstacle came within the controller's ``obstacle_influence``; back below POSTURE_TOL =
0.01 rad; not for ``drag``, whose target moves). Per row: the worst peak ratio, jerk p99 and
reversal rate over every run (escapable or not), postures back / measured and their median.
A third table gives every case and law: the oracle's verdict and clearance, the
counterfactual's first penetration, the law's clearance, motion, time back and posture.
``--laws qp off`` runs the counterfactual (avoidance ``none``) to the end as a law too.

    safety_bench                                  # default core run (speeds 0.5 1.0, seed 0)
    safety_bench --speeds 0.25 0.5 0.75 1.0 1.5   # the full core run (add --seeds 0 1 2 ...)
    safety_bench --mode lockstep --robots lwr --kinds push --speeds 0.5 1.0
    safety_bench --json                           # a machine-readable dict instead of the tables
"""

from __future__ import annotations

import argparse
import contextlib
import json
import math
import os
import sys
import time
import zlib
from collections.abc import Callable, Hashable, Iterable, Iterator, Sequence
from dataclasses import dataclass, field
from datetime import datetime
from pathlib import Path
from typing import Any, cast

import numpy as np
import numpy.typing as npt

from reldist_ros.core import limits
from reldist_ros.core.config import RobotSpec, load_robot
from reldist_ros.core.exceptions import ReldistError
from reldist_ros.core.obstacles import ObstacleUpdate
from reldist_ros.core.robot import RobotModel
from reldist_ros.core.session import Session
from reldist_ros.tools.launch import strip_ros_args

FloatArray = npt.NDArray[np.float64]

ROBOTS = ("lwr", "baxter")
KINDS = ("push", "pinch", "sweep", "hover", "drag", "between")
SPEEDS = (0.25, 0.5, 0.75, 1.0, 1.5)  # [m/s]
DEFAULT_SPEEDS = (0.5, 1.0)  # [m/s] the default run (short); the full run takes SPEEDS
LAW_ORDER = ("paper", "cost", "stop", "qp")
MODES = ("core", "lockstep", "realtime")

DT = 0.002  # [s] control period of the ideal loop (500 Hz)
HAND_RADIUS = 0.05  # [m]
START_GAP = 0.32  # [m] surface distance hand <-> link sphere when the hand appears
T_APPEAR = 0.1  # [s]
HOLD = 1.0  # [s] a push holds this long where the link point was
HOVER = 1.5  # [s]
AFTER = 1.5  # [s] measured after the last obstacle left
BACK_TOL = 1e-3  # [m] "back" = tip error below this
POSTURE_TOL = 0.01  # [rad] "posture back" = every joint this close to its configuration before
DRAG_DISTANCE = 0.15  # [m] the drag target moves this far
MIN_MOBILITY = 0.25  # [m/rad] largest singular value of a pushed point's position Jacobian
FIXED_CLEARANCE = 0.02  # [m] paths keep this far from the fixed geometry
START_CLEARANCE = 0.10  # [m] a hand appears at least this far from the arm
# [s] Under the acceleration limits a joint needs v_max / a_max = 0.1-0.15 s to reach full speed:
# up to 0.2 s only, the oracle collided on baxter_pinch_v1_s0 (-8.0 mm) where qp kept 16.7 mm;
# with 0.3 and 0.5 s it keeps 43.5 mm (no case of the default run did worse).
ORACLE_HORIZONS = (0.002, 0.02, 0.05, 0.1, 0.2, 0.3, 0.5)
ACCEL_TOLERANCE = 1e-6  # relative: a core step with |dv| / DT above a_max (1 + this) is counted
BAG_RATE = 100.0  # [Hz] of the input bags
KEY_NS = "bench"  # marker namespace of the obstacles


class GeneratorError(ReldistError):
    """A generated case is not what it must be (e.g. it does not penetrate with avoidance off)."""


class SystemRunError(GeneratorError):
    """A lock-step or real-time run could not be made as the case needs (not finished, begun late)."""


# --------------------------------------------------------------------------------------------
# Cases


@dataclass(frozen=True)
class Path3:
    """A piecewise-linear path: position (3,) [m] at knot times; held before/after (see ``live``)."""

    times: FloatArray  # (K,) [s], non-decreasing
    points: FloatArray  # (K, 3) [m], world frame

    def at(self, t: float) -> tuple[FloatArray, FloatArray]:
        """(position (3,) [m], velocity (3,) [m/s]) at ``t`` (the segment after a knot)."""
        ts, ps = self.times, self.points
        if t <= ts[0]:
            return ps[0].copy(), np.zeros(3)
        if t >= ts[-1]:
            return ps[-1].copy(), np.zeros(3)
        i = int(np.searchsorted(ts, t, side="right")) - 1
        span = ts[i + 1] - ts[i]
        if span <= 0:
            return ps[i + 1].copy(), np.zeros(3)
        s = (t - ts[i]) / span
        return ps[i] + s * (ps[i + 1] - ps[i]), (ps[i + 1] - ps[i]) / span


def _path(times: Sequence[float], points: Sequence[npt.ArrayLike]) -> Path3:
    return Path3(np.asarray(times, dtype=float), np.array([np.asarray(p, dtype=float) for p in points]))


@dataclass(frozen=True)
class ObstaclePath:
    """A sphere that exists from its path's first knot to its last."""

    key: Hashable
    radius: float  # [m]
    path: Path3

    def live(self, t: float) -> bool:
        """Whether the sphere exists at ``t``."""
        return bool(self.path.times[0] <= t <= self.path.times[-1])


@dataclass(frozen=True)
class Case:
    """One seeded benchmark case."""

    robot: str
    kind: str
    speed: float  # [m/s] of the hands (drag: of the target)
    seed: int
    duration: float  # [s]
    obstacles: tuple[ObstaclePath, ...]
    target: Path3  # position of the robot file's first target; orientation fixed
    t_on: float  # [s] the first obstacle appears
    t_off: float  # [s] the last obstacle is gone
    point: str  # the collision point the case aims at
    note: str = ""

    @property
    def name(self) -> str:
        """``<robot>_<kind>_v<speed>_s<seed>``."""
        return f"{self.robot}_{self.kind}_v{self.speed:g}_s{self.seed}"

    def obstacles_at(self, t: float) -> tuple[list[Hashable], FloatArray, FloatArray, FloatArray]:
        """(keys, centres (E, 3), radii (E,), velocities (E, 3)) of the spheres live at ``t``."""
        keys, centres, radii, velocities = [], [], [], []
        for o in self.obstacles:
            if o.live(t):
                c, v = o.path.at(t)
                keys.append(o.key)
                centres.append(c)
                radii.append(o.radius)
                velocities.append(v)
        if not keys:
            return [], np.zeros((0, 3)), np.zeros(0), np.zeros((0, 3))
        return keys, np.array(centres), np.array(radii), np.array(velocities)


class Robot:
    """One robot's model, home state, PyBullet world and the point sets the generators use."""

    def __init__(self, name: str) -> None:
        """Load ``config/<name>.yaml``, build the model and a PyBullet world (closed by close())."""
        from reldist_ros.nodes.inputs import quaternion_to_matrix
        from reldist_ros.sim.world import World
        from reldist_ros.tools.report import quiet_stdout

        self.name = name
        self.spec: RobotSpec = load_robot(name)
        self.model = RobotModel(self.spec)
        self.home = self.model.home.copy()
        self.state = self.model.compute(self.home)
        with quiet_stdout():  # PyBullet's C code prints URDF warnings on fd 1 (would spoil --json)
            self.world = World.from_spec(self.spec)
        self.collision = np.nonzero(self.model.radii > 0)[0]  # (Mc,) point indices
        self.target = self.spec.targets[0]
        self.rotation = quaternion_to_matrix(*self.target.orientation)
        tip_goal = next(g for g in self.spec.goals if g.name == self.spec.report.tip_goal)
        self.tip_goal = tip_goal
        self.tip_point = self.model.point_index(tip_goal.point)
        # Baxter: the link groups whose mutual (arm <-> arm) clearance is measured too.
        self.self_groups = self.world.self_collision_groups(self.spec) if self.spec.self_collision else ()
        self.fixed_links = [self.world.base_link] + [
            n for n in self.world.link_names if n not in self.world.moving_links
        ]
        p = self.state.positions
        task = [i for i in range(self.model.num_points) if self.model.radii[i] == 0]
        mobility = {
            int(i): float(np.linalg.svd(self.state.jacobians[i], compute_uv=False)[0]) for i in self.collision
        }
        self.movable = [
            int(i)
            for i in self.collision
            if mobility[int(i)] >= MIN_MOBILITY and min(np.linalg.norm(p[i] - p[j]) for j in task) > 0.1
        ]
        if not self.movable:
            raise GeneratorError(f"{name}: no collision point with mobility >= {MIN_MOBILITY} m/rad")
        # The tool: the collision point nearest the tip among those its own joints move.
        moved_by = np.abs(self.state.jacobians).sum(axis=1) > 0  # (M, nv)
        same = [int(i) for i in self.collision if not np.any(moved_by[i] & ~moved_by[self.tip_point])]
        self.tool = min(same, key=lambda i: float(np.linalg.norm(p[i] - p[self.tip_point])))

    def close(self) -> None:
        """Release the PyBullet world."""
        self.world.close()

    def axis(self, i: int) -> FloatArray:
        """Unit direction of the link at collision point ``i`` (from its neighbours on the chain)."""
        p = self.state.positions
        order = [int(j) for j in self.collision]
        k = order.index(int(i))
        near = [order[j] for j in (k - 1, k + 1) if 0 <= j < len(order)]
        near = [j for j in near if np.linalg.norm(p[j] - p[i]) < 0.15]
        if not near:
            raise GeneratorError(
                f"{self.name}: point {self.model.point_names[i]} has no neighbour on its link"
            )
        a = p[near[-1]] - p[near[0]] if len(near) == 2 else p[near[0]] - p[i]
        return a / np.linalg.norm(a)

    def probe(self, centre: npt.ArrayLike, radius: float, links: Sequence[str] | None = None) -> float:
        """PyBullet clearance [m] of a sphere at ``centre`` against the arm at home (``links``: a subset)."""
        w = self.world
        w.clear_obstacles()
        w.reset(self.home)
        w.upsert_obstacle(("probe", 0), np.asarray(centre, dtype=float), radius)
        d = w.clearance(max_distance=2.0, links=links)
        w.clear_obstacles()
        return d

    def path_clear(self, points: Iterable[FloatArray], radius: float) -> bool:
        """Whether a sphere along ``points`` keeps FIXED_CLEARANCE from the fixed geometry."""
        return all(self.probe(c, radius, self.fixed_links) > FIXED_CLEARANCE for c in points)

    def contact(self, start: FloatArray, end: FloatArray, radius: float, depth: float) -> FloatArray:
        """The point on start -> end where the sphere overlaps the arm at home by ``depth`` [m]."""
        if self.probe(end, radius) > -depth:
            raise GeneratorError(f"{self.name}: the path end overlaps the arm by less than {depth} m")
        lo, hi = 0.0, 1.0  # clearance > -depth at lo, <= -depth at hi
        for _ in range(30):
            mid = 0.5 * (lo + hi)
            if self.probe(start + mid * (end - start), radius) > -depth:
                lo = mid
            else:
                hi = mid
        return start + hi * (end - start)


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
    return _path(times, knots)


def _static_target(robot: Robot) -> Path3:
    p0 = np.asarray(robot.target.position, dtype=float)
    return _path([0.0], [p0])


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
    return Case(robot.name, "push", speed, seed, t_off + AFTER, (obstacle,), _static_target(robot),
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
    return Case(robot.name, "pinch", speed, seed, t_off + AFTER, tuple(obstacles), _static_target(robot),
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
    return Case(robot.name, "sweep", speed, seed, t_off + AFTER, (obstacle,), _static_target(robot),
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
    path = _path([*times, t_back], [start, stop, *bob, stop, start])
    obstacle = ObstaclePath((KEY_NS, 0), HAND_RADIUS, path)
    return Case(robot.name, "hover", speed, seed, t_back + AFTER, (obstacle,), _static_target(robot),
                T_APPEAR, t_back, robot.model.point_names[i])  # fmt: skip


def _drag(robot: Robot, speed: float, seed: int, rng: np.random.Generator) -> Case:
    p0 = np.asarray(robot.target.position, dtype=float)
    u = rng.normal(size=3)
    u[2] = 0.0
    u /= np.linalg.norm(u)
    t_move = 0.3
    t_stop = t_move + DRAG_DISTANCE / speed
    target = _path([0.0, t_move, t_stop], [p0, p0, p0 + DRAG_DISTANCE * u])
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
            obstacle = ObstaclePath((KEY_NS, 0), HAND_RADIUS, _path([0.0, t_off], [c, c]))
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
    return Case(robot.name, "between", speed, seed, t_off + AFTER, (obstacle,), _static_target(robot),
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


# --------------------------------------------------------------------------------------------
# Laws and runs


def laws_table() -> dict[str, dict[str, Any]] | None:
    """reldist_ros.core.controller.LAWS, or None if the safety layer is not there."""
    from reldist_ros.core import controller

    laws = getattr(controller, "LAWS", None)
    return dict(laws) if laws is not None else None


def available_laws() -> list[str]:
    """The comparable laws this build has (in LAW_ORDER)."""
    laws = laws_table()
    return [law for law in LAW_ORDER if (law in laws if laws is not None else law == "cost")]


def law_overrides(law: str) -> dict[str, Any]:
    """Controller parameter overrides of ``law`` (raises GeneratorError if unknown here)."""
    laws = laws_table()
    if laws is None:
        if law in ("cost", "off"):
            return {}
        raise GeneratorError(f"law {law!r} needs reldist_ros.core.controller.LAWS (the safety layer)")
    if law not in laws:
        raise GeneratorError(f"unknown law {law!r}; laws are {sorted(laws)}")
    return dict(laws[law])


def make_law_session(robot: Robot, law: str) -> tuple[Session, bool]:
    """(the session the controller node runs, whether it is told about the obstacles) for ``law``.

    The robot's parameter file and the law's overrides; no local-minimum recovery (the bench
    measures the reactive controller: trap_bench measures recoveries). The posture return is
    on, as in the node.
    """
    values = {**law_overrides(law), "recovery": "off"}
    emulated_off = law == "off" and laws_table() is None
    return Session(robot.spec, values, model=robot.model), not emulated_off


@dataclass
class Trace:
    """One run of a case, sampled at every control step."""

    t: FloatArray  # (N,) [s]
    q: FloatArray  # (N, nv) [rad]
    tip_error: FloatArray  # (N,) [m]
    displacement: FloatArray  # (N,) [m] largest distance of a collision point from its start
    clearance_t: FloatArray  # (K,) [s]
    clearance: FloatArray  # (K,) [m] PyBullet, < 0: penetration
    violations: int = 0  # commands that were non-finite or outside the velocity/position limits
    wall_time: float = 0.0  # [s]
    self_clearance: FloatArray = field(default_factory=lambda: np.zeros(0))  # [m] arm <-> arm, sampled
    # The command stream: stamps (K,) [s] and velocities (K, nv) [rad/s] (core: every step's dq,
    # led by the rest it starts from at -DT; system modes: the recorded joint_commands).
    command_t: FloatArray = field(default_factory=lambda: np.zeros(0))
    command_velocity: FloatArray = field(default_factory=lambda: np.zeros((0, 0)))
    accel_violations: int | None = None  # core: steps with |dv| / DT > a_max (1 + 1e-6) on a joint


def _tip_vertex(robot: Robot, case: Case, t: float, positions: FloatArray) -> FloatArray:
    g = robot.tip_goal
    if g.attach is not None:
        return positions[robot.model.point_index(g.attach)]
    p, _ = case.target.at(t)
    return p + robot.rotation @ np.asarray(g.offset, dtype=float)


CLEARANCE_CAP = 1.0  # [m] clearances above this are reported as this
SELF_EVERY = 5  # arm <-> arm clearance (robots with self_collision groups) every 5 steps (10 ms)
ENCLOSURE_SLACK = 0.01  # [m] allowance on the collision spheres' enclosure of the link geometry


class ClearanceMeter:
    """PyBullet clearance of one run, every step, exact where it matters and cheap elsewhere.

    The collision spheres enclose the geometry of the moving links (test_robots checks it), so
    the sphere-model distance minus ENCLOSURE_SLACK is a lower bound of the clearance of the
    moving links. A step whose bound exceeds both zero and the smallest clearance measured so
    far can neither lower the run's minimum nor be a collision; it gets the bound, or the
    clearance of the fixed links (base, torso: what no joint moves) if that is smaller, which
    is exact then. Every
    other step is measured by PyBullet on all links. So the minimum and the collision samples
    of a run are PyBullet's, capped at CLEARANCE_CAP. The fixed links' clearance depends on the
    obstacles only: it is cached per case step and shared by the runs of a case.
    """

    def __init__(self, robot: Robot, fixed_cache: dict[int, float], exact: bool = False) -> None:
        """A meter on ``robot``'s world; ``fixed_cache`` maps step -> fixed-link clearance [m].

        ``exact``: ask PyBullet at every step (the check of the shortcut).
        """
        self.robot = robot
        self.exact = exact
        self.fixed_cache = fixed_cache
        self.best = CLEARANCE_CAP
        self.radii = robot.model.radii[robot.collision]
        self.queries = 0

    def sample(
        self, k: int, q: FloatArray, positions: FloatArray, centres: FloatArray, radii: FloatArray
    ) -> float:
        """Clearance [m] at step ``k`` (the world's obstacles are the step's ``centres``, ``radii``)."""
        if not len(radii):
            return CLEARANCE_CAP
        world = self.robot.world
        p = positions[self.robot.collision]
        diff = p[:, None, :] - centres[None]
        bound = (
            float((np.sqrt(np.einsum("mei,mei->me", diff, diff)) - self.radii[:, None] - radii[None]).min())
            - ENCLOSURE_SLACK
        )
        if bound > max(self.best, 0.0) and not self.exact:
            fixed = self.fixed_cache.get(k)
            if fixed is None:
                fixed = world.clearance(max_distance=CLEARANCE_CAP, links=self.robot.fixed_links)
                self.fixed_cache[k] = fixed
            value = min(bound, fixed, CLEARANCE_CAP)
        else:
            world.reset(q)
            value = world.clearance(max_distance=CLEARANCE_CAP)
            self.queries += 1
        self.best = min(self.best, value)
        return value


def run_core(
    robot: Robot,
    case: Case,
    law: str,
    *,
    oracle: bool = False,
    stop_on_collision: bool = False,
    fixed_cache: dict[int, float] | None = None,
    exact_clearance: bool = False,
) -> Trace:
    """Run ``case`` with ``law`` (or the oracle) in the ideal loop; PyBullet clearance every step.

    ``stop_on_collision``: end at the first penetrating step. ``fixed_cache``: the case's
    fixed-link clearances (see :class:`ClearanceMeter`). ``exact_clearance``: no shortcut.
    """
    t_wall = time.perf_counter()
    model, world = robot.model, robot.world
    session, informed = (None, False) if oracle else make_law_session(robot, law)
    chooser = Oracle(robot, case) if oracle else None
    meter = ClearanceMeter(robot, {} if fixed_cache is None else fixed_cache, exact_clearance)
    q = robot.home.copy()
    start = robot.state.positions[robot.collision]
    world.clear_obstacles()
    known: set[Hashable] = set()
    n_steps = round(case.duration / DT)
    ts, qs, tips, disp, clear, selfs = [], [], [], [], [], []
    commands = [np.zeros(model.nv)]  # the stream starts from rest
    violations = accel_violations = 0
    lo_v, hi_v = -model.v_max * (1 + 1e-9), model.v_max * (1 + 1e-9)
    dv_max = model.a_max * DT * (1 + ACCEL_TOLERANCE)  # (nv,) [rad/s] a step's largest change
    for k in range(n_steps + 1):
        t = k * DT
        keys, centres, radii, _ = case.obstacles_at(t)  # (velocities: the session estimates them)
        live = set(keys)
        for key in known - live:
            world.remove_obstacle(key)
        if keys:
            world.upsert_obstacles(keys, centres, radii)
        if session is not None:
            # As the node feeds it: stamped poses and markers (the session estimates their
            # velocities), then the state, answered by the command.
            t_ns = round(t * 1e9)
            p, _ = case.target.at(t)
            session.set_target(robot.target.name, p, robot.rotation, t_ns, t_ns)
            if informed:
                ups = [ObstacleUpdate("delete", key) for key in known - live]
                ups += [
                    ObstacleUpdate("upsert", key, tuple(c), float(r))
                    for key, c, r in zip(keys, centres, radii, strict=True)
                ]
                if ups:
                    session.apply_obstacles(ups, t_ns, t_ns)
            cmd = session.on_state(q, t_ns, t_ns, velocity=commands[-1])
            assert cmd is not None, "the session waits with its target given"
            positions = cmd.step.state.positions if cmd.step is not None else model.compute(q).positions
            dq, q_next = cmd.velocity, cmd.position
        else:
            assert chooser is not None
            state = model.compute(q)
            positions = state.positions
            dq = chooser.choose(q, state, t)
            q_next = np.clip(q + dq * DT, model.q_lower, model.q_upper)
        known = live
        d = meter.sample(k, q, positions, centres, radii)
        if robot.self_groups and k % SELF_EVERY == 0:
            world.reset(q)
            selfs.append(world.self_clearance(robot.self_groups, max_distance=CLEARANCE_CAP))
        ts.append(t)
        qs.append(q)
        clear.append(d)
        tips.append(
            float(np.linalg.norm(positions[robot.tip_point] - _tip_vertex(robot, case, t, positions)))
        )
        disp.append(float(np.max(np.linalg.norm(positions[robot.collision] - start, axis=1))))
        if np.any(np.abs(dq - commands[-1]) > dv_max):
            accel_violations += 1  # counted, not refused: the run goes on as commanded
        commands.append(np.array(dq, dtype=float))
        if not (
            np.all(np.isfinite(q_next))
            and np.all(q_next >= model.q_lower)
            and np.all(q_next <= model.q_upper)
            and np.all(dq >= lo_v)
            and np.all(dq <= hi_v)
        ):
            violations += 1
            q_next = q  # never integrate a bad command
        q = q_next
        if stop_on_collision and d < 0:
            break
    world.clear_obstacles()
    t_arr = np.array(ts)
    return Trace(
        t=t_arr,
        q=np.array(qs),
        tip_error=np.array(tips),
        displacement=np.array(disp),
        clearance_t=t_arr.copy(),
        clearance=np.array(clear),
        violations=violations,
        wall_time=time.perf_counter() - t_wall,
        self_clearance=np.array(selfs),
        command_t=np.concatenate(([-DT], t_arr)),
        command_velocity=np.array(commands),
        accel_violations=accel_violations,
    )


class Oracle:
    """The escape oracle of the module docstring: the joint motion that best keeps the spheres apart.

    Its commands are a drive's stream as the controller's are: each velocity lies in the box
    reachable from the last command's velocity and acceleration within one period
    (:func:`reldist_ros.core.limits.velocity_box`, the robot file's v_max, a_max, j_max).
    A candidate is a *target* velocity u (inside the velocity limits); it is scored by the
    motion that reaches it at the acceleration limit (:meth:`displacement`), and the command
    is the step towards the best u that the box allows, joint by joint.
    """

    def __init__(self, robot: Robot, case: Case, seed: int = 0, corners: int = 24) -> None:
        """An oracle for ``case`` (perfect knowledge of its obstacle paths), its stream at rest."""
        self.robot = robot
        self.case = case
        self.rng = np.random.default_rng(seed)
        self.corners = corners
        m = robot.model
        self.v_max, self.a_max, self.j_max = m.v_max, m.a_max, m.j_max  # (nv,) the drive's limits
        self.previous = np.zeros(m.nv)  # (nv,) [rad/s] the last step's target velocity
        self.command_velocity = np.zeros(m.nv)  # (nv,) [rad/s] the last command's
        self.command_acceleration = np.zeros(m.nv)  # (nv,) [rad/s^2] the last command's
        self.radii = m.radii[robot.collision]  # (M,)

    def box(self, q: FloatArray) -> tuple[FloatArray, FloatArray]:
        """(lo, hi) (nv,) [rad/s]: the velocities the next command may take (limits.velocity_box)."""
        m = self.robot.model
        return limits.velocity_box(
            q, self.command_velocity, self.command_acceleration, DT, DT,
            m.q_lower, m.q_upper, self.v_max, self.a_max, self.j_max,
        )  # fmt: skip

    def displacement(self, u: FloatArray, h: float) -> FloatArray:
        """Joint displacements (C, nv) [rad] after ``h`` [s] towards target velocities ``u`` (C, nv).

        Each joint goes from the last command's velocity v to u at its acceleration limit A,
        then holds u: v t + sign(u - v) A t^2 / 2 + u (h - t), t = min(|u - v| / A, h). The
        jerk limit is left out of the prediction (at A / J = 1 period on the shipped robots it
        shifts a ramp by one period); the commands keep it.
        """
        v, a_max = self.command_velocity, self.a_max
        dv = u - v
        ramp = np.minimum(np.abs(dv) / a_max, h)
        return v * ramp + 0.5 * np.sign(dv) * a_max * ramp * ramp + u * (h - ramp)

    def _predicted(self, q: FloatArray, P: FloatArray, J: FloatArray, u: FloatArray, t: float) -> FloatArray:
        """Smallest predicted surface distance (C,) [m] over the horizons, per candidate u (C, nv)."""
        m = self.robot.model
        score = np.full(u.shape[0], np.inf)
        for h in ORACLE_HORIZONS:
            _, centres, radii, _ = self.case.obstacles_at(t + h)
            if not len(radii):
                continue
            step = np.clip(self.displacement(u, h), m.q_lower - q, m.q_upper - q)  # (C, nv) [rad]
            Ph = P[None] + np.einsum("min,cn->cmi", J, step)  # (C, M, 3)
            diff = Ph[:, :, None, :] - centres[None, None]  # (C, M, E, 3)
            d = (
                np.sqrt(np.einsum("cmei,cmei->cme", diff, diff))
                - self.radii[None, :, None]
                - radii[None, None]
            )
            score = np.minimum(score, d.reshape(d.shape[0], -1).min(axis=1))
        return score

    def _command(self, q: FloatArray, target: FloatArray) -> FloatArray:
        """The command towards ``target`` (nv,) inside the box, and the stream's state after it."""
        lo, hi = self.box(q)
        v = np.minimum(np.maximum(target, lo), hi)
        self.command_acceleration = (v - self.command_velocity) / DT
        self.command_velocity = v
        self.previous = target
        return v.copy()

    def choose(self, q: FloatArray, state: Any, t: float) -> FloatArray:
        """The joint velocity (nv,) [rad/s] for this step (inside the box of :meth:`box`)."""
        m = self.robot.model
        idx = self.robot.collision
        P, J = state.positions[idx], state.jacobians[idx]  # (M, 3), (M, 3, nv)
        lo, hi = -self.v_max, self.v_max  # the targets' box (the position limits: in the prediction)
        _, centres, radii, _ = self.case.obstacles_at(t)
        if not len(radii):
            upcoming = [self.case.obstacles_at(t + h) for h in ORACLE_HORIZONS]
            live = [u for u in upcoming if len(u[2])]
            if not live:
                return self._command(q, np.zeros(m.nv))  # nothing near: to rest
            _, centres, radii, _ = live[0]
        diff = P[:, None, :] - centres[None]  # (M, E, 3)
        dist = np.linalg.norm(diff, axis=2)
        d = dist - self.radii[:, None] - radii[None]
        n = diff / np.maximum(dist, 1e-9)[:, :, None]
        grad = np.einsum("mei,min->men", n, J).reshape(-1, m.nv)  # (M E, nv): d(distance)/d(dq dt)
        order = np.argsort(d.reshape(-1))[:8]
        cands = [np.zeros(m.nv), self.previous, self.command_velocity]

        def add(g: FloatArray) -> None:
            if not np.any(g):
                return
            cands.append(np.where(g > 0, hi, lo))
            scale = np.min(np.where(g != 0, np.where(g > 0, hi, -lo) / np.maximum(np.abs(g), 1e-12), np.inf))
            cands.append(g * scale)

        for r in order:
            add(grad[r])
        flat = d.reshape(-1)
        near = order[flat[order] <= flat[order[0]] + 0.03]
        add(grad[near].sum(axis=0))
        for a in order[:3]:
            for b in order[:3]:
                if a != b:
                    gb = grad[b]
                    dot = float(grad[a] @ gb)
                    if dot < 0 and gb @ gb > 0:
                        add(grad[a] - dot / float(gb @ gb) * gb)
        signs = self.rng.random((self.corners, m.nv)) < 0.5
        cands.extend(np.where(signs, hi, lo))
        C = np.clip(np.array(cands), lo, hi)
        score = self._predicted(q, P, J, C, t)
        best, best_score = C[int(np.argmax(score))], float(np.max(score))
        for _ in range(2):
            tries = []
            for i in range(m.nv):
                for value in (lo[i], 0.0, hi[i]):
                    if value != best[i]:
                        x = best.copy()
                        x[i] = value
                        tries.append(x)
            T = np.array(tries)
            s = self._predicted(q, P, J, T, t)
            k = int(np.argmax(s))
            if s[k] <= best_score:
                break
            best, best_score = T[k], float(s[k])
        return self._command(q, best)


# --------------------------------------------------------------------------------------------
# Metrics


def metrics(
    t: FloatArray,
    tip_error: FloatArray,
    displacement: FloatArray,
    clearance_t: FloatArray,
    clearance: FloatArray,
    t_on: float,
    t_off: float,
) -> dict[str, Any]:
    """The metrics of one run (SI inputs, mm / s outputs; see the module docstring).

    ``during`` is t_on <= t < t_off, ``after`` is t >= t_off; ``back_s`` is the time from
    t_off to the first sample from which the tip error stays below BACK_TOL to the last sample
    (0 if it already does at t_off; None if the last sample is not below it).
    """
    during = (t >= t_on) & (t < t_off)
    after = t >= t_off
    tip_mm = 1e3 * tip_error
    back: float | None = None
    if np.any(after):
        ta, ea = t[after], tip_error[after]
        bad = np.flatnonzero(ea >= BACK_TOL)
        if bad.size == 0:
            back = 0.0
        elif bad[-1] < ea.size - 1:
            back = float(ta[bad[-1] + 1] - t_off)
    return {
        "success": bool(clearance.size and np.all(clearance > 0)),
        "min_clearance_mm": float(1e3 * np.min(clearance)) if clearance.size else None,
        "collision_samples": int(np.count_nonzero(clearance <= 0)),
        "tip_during_mm": float(np.mean(tip_mm[during])) if np.any(during) else None,
        "tip_during_max_mm": float(np.max(tip_mm[during])) if np.any(during) else None,
        "tip_after_mm": float(np.mean(tip_mm[after])) if np.any(after) else None,
        "back_s": back,
        "displacement_mm": float(1e3 * np.max(displacement)) if displacement.size else None,
    }


def motion_columns(t: FloatArray, v: FloatArray, a_max: FloatArray, joints: Sequence[str]) -> dict[str, Any]:
    """The commanded motion of a run (:func:`reldist_ros.analysis.motion.motion_metrics`).

    ``t`` (K,) [s], ``v`` (K, nv) [rad/s]: its command stream; ``a_max`` (nv,) the robot file's
    acceleration limits (a drive's), ``joints`` their names. Peak |a| / a_max and its joint,
    jerk p99 [rad/s^3], and the worst joint's reversals per second; None each when the stream
    has fewer than MIN_SAMPLES commands.
    """
    from reldist_ros.analysis.motion import MIN_SAMPLES, increasing, motion_metrics

    keys = ("peak_accel_ratio", "peak_accel_joint", "jerk_p99", "reversals_per_s", "reversal_joint")
    if v.ndim != 2 or increasing(t, v)[0].size < MIN_SAMPLES:
        return dict.fromkeys(keys)
    m = motion_metrics(t, v, a_max)
    return {
        "peak_accel_ratio": m.peak_accel_ratio,
        "peak_accel_joint": joints[m.peak_accel_ratio_joint],
        "jerk_p99": m.jerk_p99,
        "reversals_per_s": m.reversal_rate,
        "reversal_joint": joints[m.reversal_rate_joint] if m.reversals_total else None,
    }


def posture_error(robot: Robot, case: Case, t: FloatArray, q: FloatArray) -> float | None:
    """The largest |q - q_before| over the joints [rad], AFTER after the last obstacle left.

    q_before: the configuration at the last sample before the first obstacle came within the
    controller's ``obstacle_influence`` of a collision sphere (sphere model, surface distance;
    the first sample if one already is). None where the target moves (``drag``: the posture
    follows the target, not the obstacle) and for a run that ends earlier (a counterfactual
    stopped at its collision).
    """
    from reldist_ros.tools.report import run_number

    if np.unique(case.target.points, axis=0).shape[0] > 1:
        return None
    end = case.t_off + AFTER
    if not t.size or t[-1] < end - 2 * DT:
        return None
    influence = run_number(robot.spec, "obstacle_influence")[0]
    radii = robot.model.radii[robot.collision]
    before = 0
    for k, tk in enumerate(t):
        _, centres, r, _ = case.obstacles_at(float(tk))
        if len(r):
            p = robot.model.compute(q[k]).positions[robot.collision]
            d = np.linalg.norm(p[:, None, :] - centres[None], axis=2) - radii[:, None] - r[None]
            if float(d.min()) < influence:
                break
        before = k
    k_end = int(np.searchsorted(t, end + 1e-9, side="right")) - 1
    return float(np.max(np.abs(q[k_end] - q[before])))


def trace_metrics(trace: Trace, case: Case, robot: Robot) -> dict[str, Any]:
    """:func:`metrics` of a run plus its commanded motion, posture, limit violations and wall time."""
    out = metrics(
        trace.t,
        trace.tip_error,
        trace.displacement,
        trace.clearance_t,
        trace.clearance,
        case.t_on,
        case.t_off,
    )
    out["self_clearance_mm"] = float(1e3 * trace.self_clearance.min()) if trace.self_clearance.size else None
    out |= motion_columns(trace.command_t, trace.command_velocity, robot.model.a_max, robot.spec.joints)
    posture = posture_error(robot, case, trace.t, trace.q)
    out["posture_rad"] = posture
    out["posture_back"] = None if posture is None else posture < POSTURE_TOL
    out["violations"] = trace.violations
    out["accel_violations"] = trace.accel_violations
    out["wall_s"] = round(trace.wall_time, 2)
    return out


def _percentile(values: Sequence[float], p: float) -> float | None:
    return float(np.percentile(values, p)) if values else None


def aggregate(results: Sequence[dict[str, Any]], laws: Sequence[str]) -> list[dict[str, Any]]:
    """Rows per robot x law x speed x kind (and per robot x law x speed over all kinds: kind 'all')."""
    rows = []
    groups: dict[tuple[str, str, float], list[dict[str, Any]]] = {}
    for r in results:
        groups.setdefault((r["robot"], r["kind"], r["speed"]), []).append(r)
        groups.setdefault((r["robot"], "all", r["speed"]), []).append(r)
    for (robot, kind, speed), cases in sorted(
        groups.items(), key=lambda x: (x[0][0], x[0][1] == "all", x[0][1], x[0][2])
    ):
        for law in laws:
            runs = [c for c in cases if law in c["laws"]]
            esc = [c["laws"][law] for c in runs if c["escapable"]]
            unesc = [c["laws"][law] for c in runs if not c["escapable"]]
            clearances = [m["min_clearance_mm"] for m in esc]
            backs = [m["back_s"] if m["back_s"] is not None else math.inf for m in esc]
            chain = {}
            for stage in CHAIN_STAGES:  # real time: the reaction chain over every run (escapable or not)
                values = [m.get(f"chain_{stage}_ms") for m in (c["laws"][law] for c in runs)]
                values = [x for x in values if x is not None]
                chain[f"chain_{stage}_p50_ms"] = _percentile(values, 50)
                chain[f"chain_{stage}_p95_ms"] = _percentile(values, 95)
            gaps = [m.get("command_gap_max_ms") for m in (c["laws"][law] for c in runs)]
            gaps = [x for x in gaps if x is not None]
            rates = [m["control_rate_hz"] for m in (c["laws"][law] for c in runs) if "control_rate_hz" in m]
            chain["command_gap_max_ms"] = max(gaps) if gaps else None
            chain["control_rate_hz_p50"] = _percentile(rates, 50)
            every = [c["laws"][law] for c in runs]  # the commanded motion: every run, escapable or not
            postures = [m["posture_rad"] for m in every if m.get("posture_rad") is not None]
            motion = {
                "peak_accel_ratio_max": _max([m.get("peak_accel_ratio") for m in every]),
                "jerk_p99_max": _max([m.get("jerk_p99") for m in every]),
                "reversals_per_s_max": _max([m.get("reversals_per_s") for m in every]),
                "accel_violations": sum(m.get("accel_violations") or 0 for m in every),
                "posture_back": sum(x < POSTURE_TOL for x in postures),
                "posture_cases": len(postures),
                "posture_p50_rad": _percentile(postures, 50),
            }
            rows.append(
                {
                    "robot": robot,
                    "kind": kind,
                    "speed": speed,
                    "law": law,
                    "cases": len(runs),
                    "escapable": len(esc),
                    "unescapable": len(unesc),
                    "successes": sum(m["success"] for m in esc),
                    "success_rate": (sum(m["success"] for m in esc) / len(esc)) if esc else None,
                    "min_clearance_p5_mm": _percentile(clearances, 5),
                    "min_clearance_p50_mm": _percentile(clearances, 50),
                    "tip_during_mm": _mean([m["tip_during_mm"] for m in esc]),
                    "tip_after_mm": _mean([m["tip_after_mm"] for m in esc]),
                    "back_s": float(np.median(backs)) if backs else None,
                    "not_back": sum(b == math.inf for b in backs),
                    "displacement_mm": _percentile([m["displacement_mm"] for m in esc], 50),
                    "self_clearance_p50_mm": _percentile(
                        [m["self_clearance_mm"] for m in esc if m.get("self_clearance_mm") is not None], 50
                    ),
                    "unescapable_min_clearance_p50_mm": _percentile(
                        [m["min_clearance_mm"] for m in unesc], 50
                    ),
                }
                | chain
                | motion
            )
    return rows


def _max(values: Sequence[float | None]) -> float | None:
    v = [x for x in values if x is not None]
    return max(v) if v else None


def _mean(values: Sequence[float | None]) -> float | None:
    v = [x for x in values if x is not None]
    return float(np.mean(v)) if v else None


def _f(x: float | None, digits: int = 1) -> str:
    if x is None:
        return "-"
    if math.isinf(x):
        return "never"
    return f"{x:.{digits}f}"


def markdown(rows: Sequence[dict[str, Any]], kinds: bool = True) -> str:
    """The rows as a markdown table (``kinds``: per kind, else the 'all' rows only)."""
    head = (
        "| robot | kind | speed [m/s] | law | success | unesc. | min clr p5 [mm] | p50 [mm] | "
        "tip during [mm] | tip after [mm] | back [s] | posture back | posture p50 [rad] | displ. [mm] | "
        "arm-arm p50 [mm] | peak a/a_max | jerk p99 [rad/s^3] | rev/s |"
    )
    lines = [head, "|" + "---|" * 18]
    for r in rows:
        if (r["kind"] == "all") == kinds:
            continue
        success = f"{r['successes']}/{r['escapable']}" if r["escapable"] else "-"
        back = _f(r["back_s"], 2) + (
            f" ({r['not_back']} never)" if r["not_back"] and r["back_s"] != math.inf else ""
        )
        lines.append(
            f"| {r['robot']} | {r['kind']} | {r['speed']:g} | {r['law']} | {success} | {r['unescapable']} | "
            f"{_f(r['min_clearance_p5_mm'])} | {_f(r['min_clearance_p50_mm'])} | {_f(r['tip_during_mm'])} | "
            f"{_f(r['tip_after_mm'], 2)} | {back} | {r.get('posture_back', 0)}/{r.get('posture_cases', 0)} | "
            f"{_f(r.get('posture_p50_rad'), 3)} | {_f(r['displacement_mm'], 0)} | "
            f"{_f(r.get('self_clearance_p50_mm'))} | {_f(r.get('peak_accel_ratio_max'), 2)} | "
            f"{_f(r.get('jerk_p99_max'), 0)} | {_f(r.get('reversals_per_s_max'), 2)} |"
        )
    return "\n".join(lines)


def case_markdown(results: Sequence[dict[str, Any]]) -> str:
    """One row per case and law: escapable, clearance, the commanded motion, back and posture.

    ``escapable``: the oracle's verdict ("yes*": a law kept clear, and the oracle was not run or
    collided); ``off hits at``: the counterfactual (avoidance none) stopped at its first
    penetration.
    """
    head = (
        "| case | escapable | oracle min clr [mm] | off hits at [s] | law | min clr [mm] | collides | "
        "peak a/a_max (joint) | jerk p99 [rad/s^3] | rev/s (joint) | back [s] | posture [rad] | "
        "posture back | accel. viol. |"
    )
    lines = [head, "|" + "---|" * 14]
    for c in results:
        o = c.get("oracle")
        if not c["escapable"]:
            esc = "no"
        elif o is None or not o["success"]:
            esc = "yes*"  # by a law that kept clear (the oracle not run, or it collided)
        else:
            esc = "yes"
        off = c["off"]
        for law, m in c["laws"].items():
            peak = _f(m.get("peak_accel_ratio"), 2) + (
                f" ({m['peak_accel_joint']})" if m.get("peak_accel_joint") else ""
            )
            rev = _f(m.get("reversals_per_s"), 2) + (
                f" ({m['reversal_joint']})" if m.get("reversal_joint") else ""
            )
            back = "never" if m["back_s"] is None else _f(m["back_s"], 2)
            posture_back = "-" if m.get("posture_back") is None else ("yes" if m["posture_back"] else "no")
            lines.append(
                f"| {c['case']} | {esc} | {_f(None if o is None else o['min_clearance_mm'])} | "
                f"{_f(off.get('penetrates_at_s'), 2)} | {law} | {_f(m['min_clearance_mm'])} | "
                f"{'no' if m['success'] else 'yes'} | {peak} | {_f(m.get('jerk_p99'), 0)} | {rev} | {back} | "
                f"{_f(m.get('posture_rad'), 3)} | {posture_back} | {_f(m.get('accel_violations'), 0)} |"
            )
    return "\n".join(lines)


def chain_markdown(rows: Sequence[dict[str, Any]]) -> str:
    """The reaction chain per robot x law x speed (real time; the 'all' rows), p50 / p95 [ms]."""
    head = (
        "| robot | speed [m/s] | law | stamp->receipt | receipt->state | state->command | "
        "command->state | total | worst command gap [ms] | rate p50 [Hz] |"
    )
    lines = [head, "|" + "---|" * 10]
    for r in rows:
        if r["kind"] != "all" or r.get("chain_total_p50_ms") is None:
            continue
        cells = " | ".join(
            f"{_f(r[f'chain_{k}_p50_ms'])} / {_f(r[f'chain_{k}_p95_ms'])}" for k in CHAIN_STAGES
        )
        lines.append(
            f"| {r['robot']} | {r['speed']:g} | {r['law']} | {cells} | {_f(r['command_gap_max_ms'])} | "
            f"{_f(r['control_rate_hz_p50'], 0)} |"
        )
    return "\n".join(lines)


# --------------------------------------------------------------------------------------------
# The system modes: input bags and run_system


BAG_PAD = 1.0  # [s] the input bags go on this long after the case (a replay stops a little early)
# [s] the case starts this long after its bag does: run_system starts the controller last
# (2-4 s of wall time after the replay on this machine) and the sim does not wait for it.
LEAD_IN = {"lockstep": 2.0, "realtime": 15.0}


def write_case_bag(case: Case, robot: Robot, path: Path, pad: float = BAG_PAD, lead_in: float = 0.0) -> None:
    """The case as an input bag: ``target`` PoseStamped and ``obstacles`` MarkerArray at 100 Hz, sim time.

    Stamps and log times are the case's time plus ``lead_in`` (the target held at its start,
    no obstacle, before the case); the bag goes on ``pad`` s after the case (the target held,
    no obstacle), so that a replay covers the whole case.
    """
    from geometry_msgs.msg import PoseStamped
    from rclpy.serialization import serialize_message
    from visualization_msgs.msg import Marker, MarkerArray

    from reldist_ros.bag.writer import BagWriter

    world_frame = str(robot.spec.sim.get("world_frame", "world"))
    quat = robot.target.orientation
    present: set[Hashable] = set()
    with BagWriter(path) as bag:
        bag.add_topic(robot.target.topic, "geometry_msgs/msg/PoseStamped")
        bag.add_topic("obstacles", "visualization_msgs/msg/MarkerArray")
        n = math.ceil((case.duration + pad + lead_in) * BAG_RATE - 1e-9)
        for i in range(n + 1):
            t_ns = round(i * 1e9 / BAG_RATE)
            t = t_ns * 1e-9 - lead_in  # case time
            sec, nsec = divmod(t_ns, 1_000_000_000)
            msg = PoseStamped()
            msg.header.frame_id = world_frame
            msg.header.stamp.sec, msg.header.stamp.nanosec = sec, nsec
            p, _ = case.target.at(t)
            msg.pose.position.x, msg.pose.position.y, msg.pose.position.z = (float(x) for x in p)
            o = msg.pose.orientation
            o.x, o.y, o.z, o.w = quat
            bag.write(robot.target.topic, serialize_message(msg), t_ns)
            keys, centres, radii, _ = case.obstacles_at(t)
            markers = MarkerArray()
            for key, c, r in zip(keys, centres, radii, strict=True):
                ns, i = cast(tuple[str, int], key)
                m = Marker(ns=str(ns), id=int(i), type=Marker.SPHERE, action=Marker.ADD)
                m.header.frame_id = world_frame
                m.header.stamp.sec, m.header.stamp.nanosec = sec, nsec
                m.pose.position.x, m.pose.position.y, m.pose.position.z = (float(x) for x in c)
                m.pose.orientation.w = 1.0
                m.scale.x = m.scale.y = m.scale.z = 2.0 * float(r)
                markers.markers.append(m)
            for key in present - set(keys):
                ns, i = cast(tuple[str, int], key)
                m = Marker(ns=str(ns), id=int(i), type=Marker.SPHERE, action=Marker.DELETE)
                m.header.frame_id = world_frame
                m.header.stamp.sec, m.header.stamp.nanosec = sec, nsec
                markers.markers.append(m)
            present = set(keys)
            if markers.markers:
                bag.write("obstacles", serialize_message(markers), t_ns)


def run_system_case(
    robot: Robot,
    case: Case,
    law: str,
    input_bag: Path,
    out: Path,
    realtime: bool,
    sim_params: dict[str, Any] | None = None,
    controller_params: dict[str, Any] | None = None,
) -> tuple[Trace, dict[str, Any]]:
    """Replay ``input_bag`` through sim + controller with ``law``; the run as a Trace (case time)."""
    from reldist_ros.tools import report
    from reldist_ros.tools.demo import run_system

    if laws_table() is None:
        raise GeneratorError(f"mode {'realtime' if realtime else 'lockstep'} needs LAWS (the safety layer)")
    t0 = time.perf_counter()
    run = run_system(
        robot.name,
        out,
        replay=input_bag,
        realtime=realtime,
        # launch.param_value quotes the strings YAML would misread (off, on, yes ...).
        controller_params=law_overrides(law) | dict(controller_params or {}),
        sim_params=sim_params,
        timeout=600.0,
    )
    if not run.ok:
        tail = "\n".join(f"--- {n}\n{p.output()[-1500:]}" for n, p in run.procs.items())
        raise SystemRunError(f"{case.name} {law}: the system run did not finish\n{tail}")
    _settled_bag(out)
    chain: dict[str, Any] = {}
    rec = report.read_run(out, robot.spec)  # (the commanded velocities, as report reads them)
    if realtime:
        t, q, tip, clearance_t, clearance, command_t, stamp_offset = _realtime_series(out, robot, case)
        rate = float((command_t.size - 1) / (command_t[-1] - command_t[0])) if command_t.size > 1 else 0.0
        chain = reaction_chain(out, robot, case)
        velocity_t = rec.series.command_velocity_t + rec.t0_ns * 1e-9 + stamp_offset
    else:
        s = rec.series
        offset = rec.t0_ns * 1e-9 - LEAD_IN["lockstep"]  # sim time = the bag's stamps
        velocity_t = s.command_velocity_t + offset
        t, q, tip = s.t + offset, rec.q, s.tip_error_mm * 1e-3
        clearance_t, clearance, command_t = (
            s.clearance_t + offset,
            s.clearance_mm * 1e-3,
            s.command_t + offset,
        )
        rate = report.summarise(rec, settle=0.0)["control_rate_hz"] or 0.0
    if not command_t.size or command_t[0] > 0.0:
        raise SystemRunError(f"{case.name} {law}: the controller was not commanding when the case began")
    keep = (t >= 0.0) & (t <= case.duration + 1e-9)  # the case, not the lead-in or the padding
    keep_c = (clearance_t >= 0.0) & (clearance_t <= case.duration + 1e-9)
    if not np.any(keep) or t[-1] < case.duration - 0.05:
        end = float(t[-1]) if t.size else 0.0
        raise SystemRunError(
            f"{case.name} {law}: the run ended at {end:.2f} s, before the case ({case.duration:.2f} s)"
        )
    # A recorder that falls behind loses messages: the largest hole in the recorded clearance.
    holes = np.diff(np.concatenate(([0.0], clearance_t[keep_c], [case.duration])))
    gap = float(holes.max())
    q = q[keep]
    keep_v = (velocity_t >= 0.0) & (velocity_t <= case.duration + 1e-9)
    positions = np.array([robot.model.compute(qi).positions[robot.collision] for qi in q])
    disp = np.max(np.linalg.norm(positions - robot.state.positions[robot.collision], axis=2), axis=1)
    trace = Trace(
        t=t[keep],
        q=q,
        tip_error=tip[keep],
        displacement=disp,
        clearance_t=clearance_t[keep_c],
        clearance=clearance[keep_c],
        wall_time=time.perf_counter() - t0,
        command_t=velocity_t[keep_v],
        command_velocity=rec.series.command_velocity[keep_v],
    )
    inside = command_t[(command_t >= 0.0) & (command_t <= case.duration)]
    worst = float(np.diff(inside).max()) if inside.size > 1 else None
    extra: dict[str, Any] = {
        "control_rate_hz": rate,
        "clearance_gap_s": gap,
        "command_gap_max_ms": _ms(worst),
    }
    extra["bag"] = str(out)
    return trace, extra | chain


def _ms(x: float | None) -> float | None:
    return None if x is None else 1e3 * x


CHAIN_STAGES = ("stamp_to_receipt", "receipt_to_state", "state_to_command", "command_to_state", "total")


def reaction_chain(bag: Path, robot: Robot, case: Case) -> dict[str, Any]:
    """The chain of the first reaction to the case's obstacles in a real-time run [ms per stage].

    From the controller's ``reldist/chain`` (the first command that avoided after the case's
    first obstacle appeared: the newest obstacle message it used, header stamp and receipt;
    the receipt of the state it answered; its publication) and the recorder's receive times:

    * ``stamp_to_receipt``: the obstacle message's header stamp -> its receipt by the
      controller. The replay publishes the bag's bytes, stamps and all, so a stamp is put on
      the wall clock by the run's fastest delivery (the smallest receive - stamp of the
      recorded obstacles): the stage is the delay beyond that delivery;
    * ``receipt_to_state``: -> the receipt of the joint state the reacting command answers
      (0 if that state came first: the command used an obstacle that came while it waited);
    * ``state_to_command``: -> the command published;
    * ``command_to_state``: the command received by the recorder -> the first joint state
      received after it (the sim's next state, the first to show it);
    * ``total``: the obstacle stamp -> that state.

    Empty if the run has no reaction (no ``reldist/chain`` message after the first obstacle).
    """
    from reldist_ros.bag.reader import bag_topics, read_messages
    from reldist_ros.nodes.inputs import header_stamp_ns, markers_stamp_ns

    topics = {t.lstrip("/"): t for t in bag_topics(bag)}
    if "reldist/chain" not in topics or "obstacles" not in topics:
        return {}
    obstacles = [(t, m) for _, _, t, m in read_messages(bag, [topics["obstacles"]])]
    delivery = min(t - markers_stamp_ns(m) for t, m in obstacles)  # [ns] wall = stamp + this
    first = min(markers_stamp_ns(m) for _, m in obstacles if any(k.action == 0 for k in m.markers))
    onset = None
    for _, _, _, m in read_messages(bag, [topics["reldist/chain"]]):
        v = {kv.key: kv.value for kv in m.status[0].values}
        if int(v["obstacle_stamp_ns"]) >= first:
            onset = v
            break
    if onset is None:
        return {}
    o_stamp, o_rx = int(onset["obstacle_stamp_ns"]), int(onset["obstacle_receipt_ns"])
    s_rx, c_ns = int(onset["state_receipt_ns"]), int(onset["command_ns"])
    stamp = int(onset["state_stamp_ns"])
    command_rx = next(
        (t for _, _, t, m in read_messages(bag, [topics["joint_commands"]]) if header_stamp_ns(m) == stamp),
        c_ns,
    )
    shown = next((t for _, _, t, _ in read_messages(bag, [topics["joint_states"]]) if t > command_rx), None)
    wall_stamp = o_stamp + delivery
    stages = {
        "stamp_to_receipt": o_rx - wall_stamp,
        "receipt_to_state": max(0, s_rx - o_rx),
        "state_to_command": c_ns - max(s_rx, o_rx),
        "command_to_state": None if shown is None else shown - command_rx,
        "total": None if shown is None else shown - wall_stamp,
    }
    return {f"chain_{k}_ms": (None if v is None else v * 1e-6) for k, v in stages.items()}


def _settled_bag(bag: Path, timeout: float = 15.0) -> None:
    """Wait until the recorder has closed ``bag`` (its metadata.yaml is there), else recover it.

    Seen once under load: run_system returned while the bag still lacked its summary (a
    truncated last record), and the same bag was complete a minute later.
    """
    from reldist_ros.bag.reader import recover

    deadline = time.monotonic() + timeout
    while time.monotonic() < deadline:
        if (bag / "metadata.yaml").is_file():
            return
        time.sleep(0.5)
    recover(bag)  # a recorder that was killed leaves no summary: made readable


def _realtime_series(
    bag: Path, robot: Robot, case: Case
) -> tuple[FloatArray, FloatArray, FloatArray, FloatArray, FloatArray, FloatArray, float]:
    """(t, q, tip error [m], clearance t, clearance [m], command t, stamp offset [s]), case time.

    In real time every time is the recorder's receive (wall) time: the sim's stamps are its
    simulated clock, which falls behind the wall when it cannot keep up. The case's time 0 is
    LEAD_IN["realtime"] after the replay's start (receive time - stamp of the recorded targets,
    median). The tip error is computed against the case's own target path. The stamp offset
    puts a joint state's stamp on the case's time line (case time = stamp [s] + offset, the
    median over the recorded states): the commands' stamps are those of the states they answer.
    """
    from reldist_ros.bag.reader import bag_topics, read_messages
    from reldist_ros.nodes.inputs import header_stamp_ns

    topics = bag_topics(bag)

    def topic(name: str) -> str | None:
        return next((t for t in topics if t.lstrip("/") == name.lstrip("/")), None)

    def messages(name: str) -> list[tuple[int, Any]]:
        found = topic(name)
        return [] if found is None else [(t, m) for _, _, t, m in read_messages(bag, [found])]

    targets = messages(robot.target.topic)
    if not targets:
        raise GeneratorError(f"{bag}: no recorded target to align the case time with")
    start_ns = float(np.median([t - header_stamp_ns(m) for t, m in targets]))

    def case_time(ns: Sequence[int]) -> FloatArray:
        return (np.asarray(ns, dtype=float) - start_ns) * 1e-9 - LEAD_IN["realtime"]

    states = messages("joint_states")
    names = list(robot.spec.joints)
    rows = [(t, m) for t, m in states if set(names) <= set(m.name)]
    q = np.array([[m.position[list(m.name).index(j)] for j in names] for _, m in rows], dtype=float)
    t = case_time([t for t, _ in rows])
    tip = np.zeros(len(rows))
    for i, (qi, ti) in enumerate(zip(q, t, strict=True)):
        positions = robot.model.compute(qi).positions
        tip[i] = float(
            np.linalg.norm(positions[robot.tip_point] - _tip_vertex(robot, case, float(ti), positions))
        )
    clearance = messages("sim/clearance")
    commands = messages("joint_commands")
    stamps = np.array([header_stamp_ns(m) for _, m in rows], dtype=float) * 1e-9
    offset = float(np.median(t - stamps)) if rows else 0.0
    return (
        t,
        q,
        tip,
        case_time([t for t, _ in clearance]),
        np.array([float(m.data) for _, m in clearance]),
        case_time([t for t, _ in commands]),
        offset,
    )


# --------------------------------------------------------------------------------------------
# The benchmark


@dataclass
class Options:
    """What to run."""

    mode: str = "core"
    robots: Sequence[str] = ROBOTS
    kinds: Sequence[str] = KINDS
    speeds: Sequence[float] = DEFAULT_SPEEDS
    seeds: Sequence[int] = (0,)
    laws: Sequence[str] = field(default_factory=available_laws)
    oracle: str = "needed"  # "needed" | "always"
    out: Path | None = None  # lock-step / real-time bags
    sim_params: dict[str, Any] = field(default_factory=dict)  # sim node overrides (lock-step / real time)
    controller_params: dict[str, Any] = field(
        default_factory=dict
    )  # ... and the controller's (after the law's)
    busy: int = 0  # CPU-burning processes kept running through the whole bench (a busy machine)


def run_case(robot: Robot, case: Case, opts: Options, log: Callable[[str], None]) -> dict[str, Any]:
    """The counterfactual, the laws and (if needed) the oracle on one case; its result dict."""
    cache: dict[int, float] = {}
    off = run_core(robot, case, "off", stop_on_collision=True, fixed_cache=cache)
    off_m = trace_metrics(off, case, robot)
    off_m["penetrates_at_s"] = float(off.t[-1])
    if off_m["success"]:
        raise GeneratorError(
            f"{case.name}: with avoidance off the arm keeps {off_m['min_clearance_mm']:.1f} mm of clearance; "
            "every case must penetrate (generator bug)"
        )
    result: dict[str, Any] = {
        "case": case.name,
        "robot": case.robot,
        "kind": case.kind,
        "speed": case.speed,
        "seed": case.seed,
        "point": case.point,
        "note": case.note,
        "duration_s": case.duration,
        "t_on_s": case.t_on,
        "t_off_s": case.t_off,
        "off": off_m,
        "laws": {},
    }
    bag_in = None
    if opts.mode != "core":
        assert opts.out is not None
        bag_in = opts.out / case.name / "input"
        bag_in.parent.mkdir(parents=True, exist_ok=True)
        write_case_bag(case, robot, bag_in, lead_in=LEAD_IN[opts.mode])

    def system_run(law: str) -> dict[str, Any]:
        assert opts.out is not None and bag_in is not None
        trace, extra = run_system_case(
            robot,
            case,
            law,
            bag_in,
            opts.out / case.name / law,
            opts.mode == "realtime",
            opts.sim_params,
            opts.controller_params,
        )
        return trace_metrics(trace, case, robot) | extra

    if bag_in is not None:
        sys_off = system_run("off")
        if sys_off["success"]:
            raise GeneratorError(
                f"{case.name}: in {opts.mode} with avoidance off the arm keeps "
                f"{sys_off['min_clearance_mm']:.1f} mm of clearance; every case must penetrate"
            )
        result["off_system"] = sys_off
    for law in opts.laws:
        if bag_in is None:
            result["laws"][law] = trace_metrics(run_core(robot, case, law, fixed_cache=cache), case, robot)
        else:
            result["laws"][law] = system_run(law)
    for law, m in result["laws"].items():
        if m.get("clearance_gap_s", 0.0) > 0.02:
            log(f"{case.name} {law}: the recording has a {m['clearance_gap_s']:.3f} s hole in sim/clearance")
    escaped = any(m["success"] for m in result["laws"].values())
    if opts.oracle == "always" or not escaped:
        o = trace_metrics(run_core(robot, case, "oracle", oracle=True, fixed_cache=cache), case, robot)
        result["oracle"] = o
        result["escapable"] = bool(o["success"] or escaped)
    else:
        result["oracle"] = None
        result["escapable"] = True
    summary = ", ".join(f"{law} {_f(m['min_clearance_mm'])}" for law, m in result["laws"].items())
    oracle_txt = "" if result["oracle"] is None else f", oracle {_f(result['oracle']['min_clearance_mm'])}"
    log(
        f"{case.name}: off hits at {off_m['penetrates_at_s']:.2f} s; min clearance [mm] {summary}{oracle_txt}"
        f"{'' if result['escapable'] else '  (unescapable)'}"
    )
    return result


@contextlib.contextmanager
def busy_machine(n: int) -> Iterator[list[Any]]:
    """``n`` processes that burn a core each (plain ``while True``, niceness 0) while inside.

    Yields their :class:`~reldist_ros.tools.launch.Launched`; they are stopped on the way out.
    """
    from reldist_ros.tools.launch import Launched

    burners = [Launched([sys.executable, "-c", "while True: pass"]) for _ in range(n)]
    try:
        yield burners
    finally:
        for b in burners:
            b.stop(timeout=2.0)
            b.close()


def _run_cases(
    opts: Options, log: Callable[[str], None]
) -> tuple[list[dict[str, Any]], list[dict[str, str]]]:
    """Every case of ``opts``: the results, and the cases left out (with the reason)."""
    results: list[dict[str, Any]] = []
    skipped: list[dict[str, str]] = []
    for name in opts.robots:
        robot = Robot(name)
        try:
            for kind in opts.kinds:
                for seed in opts.seeds:
                    for speed in opts.speeds:
                        case = make_case(robot, kind, speed, seed)
                        if case is None:
                            continue
                        try:
                            results.append(run_case(robot, case, opts, log))
                        except SystemRunError as exc:  # a loaded machine: the case is left out, said
                            log(f"{case.name}: not run ({exc})")
                            skipped.append({"case": case.name, "reason": str(exc)})
        finally:
            robot.close()
    return results, skipped


def run_bench(opts: Options, log: Callable[[str], None] = lambda s: None) -> dict[str, Any]:
    """Generate and run every case of ``opts``; the JSON-ready result."""
    t0 = time.perf_counter()
    load_before = os.getloadavg()
    for law in opts.laws:
        law_overrides(law)  # unknown laws fail before anything runs
    with busy_machine(opts.busy):
        results, skipped = _run_cases(opts, log)
    return {
        "mode": opts.mode,
        "robots": list(opts.robots),
        "kinds": list(opts.kinds),
        "speeds": list(opts.speeds),
        "seeds": list(opts.seeds),
        "laws": list(opts.laws),
        "laws_table": laws_table() is not None,
        "sim_params": dict(opts.sim_params),
        "controller_params": dict(opts.controller_params),
        "busy": opts.busy,
        "cases": results,
        "rows": aggregate(results, opts.laws),
        "skipped": skipped,  # system runs that could not be made (e.g. a controller too slow to start)
        "wall_s": round(time.perf_counter() - t0, 1),
        # the 1/5/15-min load averages at the start and the end (the machine is shared)
        "load_average": {"start": list(load_before), "end": list(os.getloadavg())},
    }


def _name_values(parser: argparse.ArgumentParser, option: str, items: Sequence[str]) -> dict[str, Any]:
    """``option``'s ``NAME=VALUE`` strings as a dict, VALUE read as YAML (a parser error if malformed)."""
    import yaml

    out: dict[str, Any] = {}
    for item in items:
        name, sep, value = item.partition("=")
        if not sep or not name:
            parser.error(f"{option} {item!r}: expected NAME=VALUE")
        out[name] = yaml.safe_load(value)
    return out


def main(argv: list[str] | None = None) -> int:
    """Entry point of the ``safety_bench`` executable."""
    parser = argparse.ArgumentParser(prog="safety_bench", description=__doc__.splitlines()[0])
    parser.add_argument("--mode", choices=MODES, default="core", help="core (default), lockstep or realtime")
    parser.add_argument(
        "--robots", nargs="+", default=list(ROBOTS), help=f"robots (default {' '.join(ROBOTS)})"
    )
    parser.add_argument(
        "--kinds", nargs="+", default=list(KINDS), choices=KINDS, help="case kinds (default all)"
    )
    parser.add_argument(
        "--speeds",
        nargs="+",
        type=float,
        default=list(DEFAULT_SPEEDS),
        help="hand speeds [m/s] (default 0.5 1.0)",
    )
    parser.add_argument("--seeds", nargs="+", type=int, default=[0], help="seeds (default 0)")
    parser.add_argument(
        "--laws", nargs="+", default=None, help=f"laws (default: those available of {LAW_ORDER})"
    )
    parser.add_argument(
        "--oracle",
        choices=("needed", "always"),
        default="needed",
        help="run the oracle on every case or only where a law collided",
    )
    parser.add_argument(
        "--out",
        type=Path,
        default=None,
        help="bag folder of lockstep/realtime (default runs/safety_bench_<time>)",
    )
    parser.add_argument(
        "--sim-param",
        action="append",
        default=[],
        metavar="NAME=VALUE",
        help="a sim node parameter for lockstep/realtime runs (repeatable; VALUE read as YAML)",
    )
    parser.add_argument(
        "--controller-param",
        action="append",
        default=[],
        metavar="NAME=VALUE",
        help="a controller parameter for lockstep/realtime runs, after the law's (repeatable; YAML)",
    )
    parser.add_argument(
        "--busy",
        type=int,
        default=0,
        metavar="N",
        help="keep N CPU-burning processes running through the bench (a busy machine; default 0)",
    )
    parser.add_argument("--json", action="store_true", help="print a JSON dict instead of the tables")
    args = parser.parse_args(argv if argv is not None else strip_ros_args(sys.argv[1:]))
    out = args.out
    if args.mode != "core" and out is None:
        out = Path("runs") / f"safety_bench_{datetime.now().strftime('%Y%m%d_%H%M%S')}"
    opts = Options(
        mode=args.mode,
        robots=args.robots,
        kinds=args.kinds,
        speeds=args.speeds,
        seeds=args.seeds,
        laws=args.laws if args.laws is not None else available_laws(),
        oracle=args.oracle,
        out=out,
        sim_params=_name_values(parser, "--sim-param", args.sim_param),
        controller_params=_name_values(parser, "--controller-param", args.controller_param),
        busy=args.busy,
    )
    log = (lambda s: print(s, file=sys.stderr, flush=True)) if args.json else (lambda s: print(s, flush=True))
    try:
        result = run_bench(opts, log)
    except ReldistError as exc:
        print(f"error: {exc}", file=sys.stderr)
        return 1
    result["command"] = "safety_bench " + " ".join(argv if argv is not None else sys.argv[1:])
    if args.json:
        print(json.dumps(result))
        return 0
    if laws_table() is None:
        print("note: no LAWS table (safety layer not merged): 'off' = the controller without obstacles")
    load = result["load_average"]
    print(
        f"\nsafety_bench, mode {opts.mode}, pid {os.getpid()}, {result['wall_s']} s wall, load average "
        f"{load['start'][0]:.2f} at the start, {load['end'][0]:.2f} at the end "
        f"(15 min: {load['end'][2]:.2f})\n"
    )
    print(markdown(result["rows"], kinds=False))
    print()
    print(markdown(result["rows"], kinds=True))
    print("\nper case (escapable: the acceleration-limited oracle; off: the counterfactual):\n")
    print(case_markdown(result["cases"]))
    if opts.mode == "realtime":
        print("\nreaction chain (real time), p50 / p95 [ms]:\n")
        print(chain_markdown(result["rows"]))
    for s in result["skipped"]:
        print(f"\nnot run: {s['case']}: {s['reason'].splitlines()[0]}")
    return 0


if __name__ == "__main__":
    sys.exit(main())
