"""Scenarios for any robot, generated from its own robot file: ``X_reach``, ``X_push``, ``X_unexpected``.

No point is named: everything is chosen from the robot file's virtual points at home (their
positions, collision radii and which joints move them) and its first target, so a new robot
file gets the three scenarios as it is. Every choice is a pure function of (robot file, seed):
the generators draw from ``numpy.random.default_rng([seed, crc32("<robot>/<kind>")])`` and
redraw (at most ATTEMPTS times) what breaks a rule below; a robot where nothing fits gets a
ConfigError naming the rule.

The points (:class:`Geometry`), all at home:

* the **tip** is the report's tip goal's point; the **chain** is the joints that move it
  (the joints of its arm).
* an **aim point** (what an obstacle may come at) is a collision point on the chain upstream
  of the tool: the joints that move it are some, not all, of the chain's (the tool link, which
  every joint of the chain moves, is held by the target: an obstacle there could only be
  escaped by leaving the task); its position Jacobian's largest singular value is at least
  MIN_MOBILITY (it can give way), and it is at least TASK_GAP from every task point (radius 0:
  the tool tip, the cup).
* every other collision point is **protected**: the fixed ones (base, torso: nothing moves
  them), the tool's, and those of other arms. An obstacle's whole path keeps PROTECT_GAP
  (sphere model) from them and from the task points, so that the arm can always give way.
* the **forearm-like** point is the aim point whose distance to the tip is nearest
  FOREARM_FROM_TIP (0.4 m: the LWR's link4_1, which lwr_s4_unexpected comes at).

The scenarios (timings of lwr_s5_push and lwr_s4_unexpected; the target is held at its pose in
the robot file, the home tip pose, except in ``reach``):

* ``X_reach`` - the first target moves between REACH_POINTS seeded points REACH_MIN..REACH_MAX
  (3-10 cm) from its pose in random directions, one every REACH_PERIOD s, then back; no
  obstacles (12 s). Each point is checked reachable at generation: the robot's damped
  least-squares IK (:func:`reldist_ros.core.planner.goal_configurations`, every goal edge
  bound to a target) converges to 1 mm from the last point's solution or from home, inside
  the joint limits and free of self-collision.
* ``X_push`` - a hand (a person's arm of four 5 cm spheres, :func:`.base.human_arm`) comes at a
  seeded aim point from PUSH_FROM (0.6 m) in a seeded free direction, to PUSH_DEPTH inside its
  sphere at 3.5 s, stays there 3 s and leaves by 9 s (12 s).
* ``X_unexpected`` - a person's arm enters at 2 s from UNEXPECTED_FROM (0.8 m) in a seeded
  free direction, comes at the forearm-like point until it is UNEXPECTED_DEPTH inside its
  sphere at 6 s, leaves from 8 s and is removed at 11 s (13 s). If no direction is free there,
  the next aim point by the same distance rule is taken.

A direction is **free** if it is perpendicular to the link at the aim point (the principal
axis of the collision points on the same link, those the same joints move, within 0.2 m),
at most MAX_TILT from the horizontal (a person's arm comes from the side), and the person's
arm, at every point of its path, keeps PROTECT_GAP from the protected points and the task
points and, where it appears, START_CLEARANCE from the whole arm. Every obstacle threatens by
construction: at its closest it overlaps the aim point's sphere where the arm is at home (an
arm that did not give way would be hit). The depths are into the sphere model, so the real
link is hit as long as the spheres protrude less than that beyond it (a sphere set fitted
within 15 mm does; 8 cm spheres on a 4 cm Panda forearm, tried by hand, still gave -3 mm);
test/bench/test_generic_scenarios.py checks it against PyBullet's collision geometry for every
robot, shows the hit in the ideal loop with avoidance ``none``, and that the shipped session
keeps clear.
"""

from __future__ import annotations

import zlib
from collections.abc import Callable, Hashable
from dataclasses import dataclass

import numpy as np

from reldist_ros.core.config import RobotSpec, quaternion_matrix
from reldist_ros.core.exceptions import ConfigError
from reldist_ros.core.planner import SphereChecker, goal_configurations
from reldist_ros.core.robot import RobotModel
from reldist_ros.scenarios.base import (
    FloatArray,
    Pose,
    Scenario,
    Scene,
    Sphere,
    along_waypoints,
    approach_profile,
    human_arm,
    vec3,
)

KINDS = ("reach", "push", "unexpected")  # a generic scenario is named <robot>_<kind>
ATTEMPTS = 200  # seeded draws per choice before the generator gives up
MIN_MOBILITY = 0.25  # [m/rad] an aim point's largest position-Jacobian singular value (bench/robot.py's)
TASK_GAP = 0.15  # [m] an aim point is this far from every task point
FOREARM_FROM_TIP = 0.4  # [m] the forearm-like point is the aim point nearest this far from the tip
LINK_RADIUS = 0.2  # [m] the collision points of the aim point's link within this give its axis
HAND_RADIUS = 0.05  # [m] each sphere of the person's arm
ARM_SPHERES = 4  # the person's hand and forearm
TRAIL_RISE = 0.15  # the person's forearm rises behind the hand by this much per unit of its length
PROTECT_GAP = 0.05  # [m] sphere-model surface gap kept from the protected points and the task points
START_CLEARANCE = 0.1  # [m] the person's arm appears at least this far from the whole arm
MAX_TILT = 0.5  # |z| of an approach direction (a unit vector) at most
PATH_SAMPLES = 25  # points checked along an obstacle's path
PUSH_DEPTH = 0.06  # [m] the hand's sphere overlaps the aim point's by this much at its closest
PUSH_FROM = 0.6  # [m] the hand appears this far from where it stops
UNEXPECTED_DEPTH = 0.05  # [m] as PUSH_DEPTH, for the person's arm of X_unexpected (lwr_s4: 0.03)
UNEXPECTED_FROM = 0.8  # [m] as PUSH_FROM
PUSH_TIMES = (1.5, 3.5, 6.5, 9.0, 12.0)  # [s] enters, closest, leaves, gone, end (lwr_s5_push's)
UNEXPECTED_TIMES = (2.0, 6.0, 8.0, 11.0, 13.0)  # [s] the same (lwr_s4_unexpected's)
REACH_POINTS = 5  # seeded target positions, then back to the start
REACH_MIN, REACH_MAX = 0.03, 0.10  # [m] their distance from the target's pose in the robot file
REACH_PERIOD = 1.5  # [s] from one to the next
REACH_START = 1.0  # [s] the target holds its pose this long first
REACH_DURATION = 12.0  # [s]


@dataclass(frozen=True)
class Geometry:
    """A robot's virtual points at home, sorted as the module docstring says."""

    spec: RobotSpec
    model: RobotModel
    positions: FloatArray  # (M, 3) [m] at home
    radii: FloatArray  # (M,) [m]
    moved_by: np.ndarray  # (M, nv) bool: dof k moves point m
    tip: int  # the report's tip goal's point
    aim: tuple[int, ...]  # the aim points
    protected: tuple[int, ...]  # the protected collision points
    task: tuple[int, ...]  # the task points (radius 0)

    @classmethod
    def of(cls, spec: RobotSpec) -> Geometry:
        """Sort ``spec``'s points (ConfigError if it has no aim point)."""
        model = RobotModel(spec)
        state = model.compute(model.home)
        # Which joints move which point: the Jacobian's nonzero columns at a seeded random
        # configuration (at home a joint can be singular for a point it moves).
        rng = np.random.default_rng(0)
        moved_by = np.abs(model.compute(model.random_configuration(rng, 0.05)).jacobians).sum(axis=1) > 1e-9
        tip_goal = next(g for g in spec.goals if g.name == spec.report.tip_goal)
        tip = model.point_index(tip_goal.point)
        chain = moved_by[tip]
        p, r = state.positions, model.radii
        task = tuple(int(i) for i in np.flatnonzero(r == 0))
        aim: list[int] = []
        protected: list[int] = []
        for i in map(int, np.flatnonzero(r > 0)):
            on_chain = bool(moved_by[i].any()) and not np.any(moved_by[i] & ~chain)
            upstream = on_chain and bool(np.any(chain & ~moved_by[i]))
            mobile = float(np.linalg.svd(state.jacobians[i], compute_uv=False)[0]) >= MIN_MOBILITY
            far = all(np.linalg.norm(p[i] - p[j]) >= TASK_GAP for j in task)
            (aim if upstream and mobile and far else protected).append(i)
        if not aim:
            raise ConfigError(
                f"{spec.name}: no collision point for an obstacle to come at (on the tip's chain "
                f"upstream of the tool, mobility >= {MIN_MOBILITY} m/rad, {TASK_GAP} m from the task points)"
            )
        return cls(spec, model, p.copy(), r.copy(), moved_by, tip, tuple(aim), tuple(protected), task)

    def name(self, i: int) -> str:
        """The name of point ``i``."""
        return self.model.point_names[i]

    def axis(self, i: int) -> FloatArray | None:
        """Unit axis of the link at aim point ``i`` (None: no other point on that link)."""
        same = [
            j
            for j in np.flatnonzero(self.radii > 0)
            if np.array_equal(self.moved_by[j], self.moved_by[i])
            and np.linalg.norm(self.positions[j] - self.positions[i]) <= LINK_RADIUS
        ]
        if len(same) < 2:
            return None
        pts = self.positions[same] - self.positions[same].mean(axis=0)
        return np.asarray(np.linalg.svd(pts)[2][0], dtype=float)

    def forearm_order(self) -> list[int]:
        """The aim points, nearest FOREARM_FROM_TIP from the tip first."""
        tip = self.positions[self.tip]
        return sorted(
            self.aim, key=lambda i: abs(float(np.linalg.norm(self.positions[i] - tip)) - FOREARM_FROM_TIP)
        )

    def gaps(self, centres: FloatArray, which: tuple[int, ...]) -> FloatArray:
        """Sphere-model surface gaps [m] (K,) of HAND_RADIUS spheres at ``centres`` (K, 3) to ``which``."""
        if not which:
            return np.full(centres.shape[0], np.inf)
        d = np.linalg.norm(centres[:, None, :] - self.positions[list(which)][None], axis=2)
        return np.asarray((d - self.radii[list(which)][None] - HAND_RADIUS).min(axis=1), dtype=float)


@dataclass(frozen=True)
class Approach:
    """A person's arm coming at an aim point: where its hand stops and where it comes from."""

    point: int  # the aim point
    stop: FloatArray  # (3,) [m] the hand's centre at its closest
    direction: FloatArray  # (3,) unit, from the aim point towards where the hand comes from
    distance: float  # [m] the hand appears this far from ``stop``

    def arm(self, closeness: float) -> dict[Hashable, Sphere]:
        """The person's arm at ``closeness`` (0: where it appears, 1: at its closest)."""
        hand = self.stop + (1.0 - closeness) * self.distance * self.direction
        trail = self.direction + np.array([0.0, 0.0, TRAIL_RISE])
        return human_arm(hand, trail, HAND_RADIUS, ARM_SPHERES)


def _rng(seed: int, spec: RobotSpec, kind: str) -> np.random.Generator:
    return np.random.default_rng([seed, zlib.crc32(f"{spec.name}/{kind}".encode())])


def _direction(rng: np.random.Generator, axis: FloatArray | None) -> FloatArray | None:
    """A seeded unit direction perpendicular to ``axis``, at most MAX_TILT from the horizontal."""
    u = rng.normal(size=3)
    if axis is not None:
        u -= (u @ axis) * axis
    norm = float(np.linalg.norm(u))
    if norm < 1e-6:
        return None
    u /= norm
    return u if abs(u[2]) <= MAX_TILT else None


def _approach(geo: Geometry, i: int, u: FloatArray, depth: float, distance: float) -> Approach | None:
    """The approach at aim point ``i`` from ``u`` if its path is free (the module docstring's rule)."""
    stop = geo.positions[i] + u * (geo.radii[i] + HAND_RADIUS - depth)
    a = Approach(i, stop, u, distance)
    spared = geo.protected + geo.task
    everything = tuple(map(int, np.flatnonzero(geo.radii > 0)))
    for s in np.linspace(0.0, 1.0, PATH_SAMPLES):
        centres = np.array([c for c, _ in a.arm(float(s)).values()])
        if geo.gaps(centres, spared).min() < PROTECT_GAP:
            return None
    start = np.array([c for c, _ in a.arm(0.0).values()])
    if geo.gaps(start, everything).min() < START_CLEARANCE:
        return None
    return a


def find_approach(
    geo: Geometry, rng: np.random.Generator, points: list[int], depth: float, distance: float
) -> Approach:
    """A free approach at one of ``points``: seeded directions, ATTEMPTS per point, in order."""
    for i in points:
        axis = geo.axis(i)
        for _ in range(ATTEMPTS):
            u = _direction(rng, axis)
            a = None if u is None else _approach(geo, i, u, depth, distance)
            if a is not None:
                return a
    names = [geo.name(i) for i in points]
    raise ConfigError(f"{geo.spec.name}: no free direction for an obstacle to come at any of {names}")


def _held(spec: RobotSpec) -> dict[str, Pose]:
    """Every target at its pose in the robot file."""
    return {t.name: (t.position, t.orientation) for t in spec.targets}


def _person(name: str, spec: RobotSpec, a: Approach, times: tuple[float, ...], what: str) -> Scenario:
    enter, close, leave, gone, end = times
    held = _held(spec)

    def scene(t: float) -> Scene:
        if t < enter or t >= gone:
            return Scene(held)
        return Scene(held, a.arm(approach_profile(t, enter, close, leave, gone)))

    return Scenario(name, spec.name, end, what, scene)


def push(spec: RobotSpec, seed: int, geo: Geometry | None = None) -> Scenario:
    """``X_push`` (the module docstring)."""
    geo = geo or Geometry.of(spec)
    rng = _rng(seed, spec, "push")
    order = list(rng.permutation(geo.aim))
    a = find_approach(geo, rng, [int(i) for i in order], PUSH_DEPTH, PUSH_FROM)
    what = f"a hand pushes into {geo.name(a.point)}, stays 3 s, leaves"
    return _person(f"{spec.name}_push", spec, a, PUSH_TIMES, what)


def unexpected(spec: RobotSpec, seed: int, geo: Geometry | None = None) -> Scenario:
    """``X_unexpected`` (the module docstring)."""
    geo = geo or Geometry.of(spec)
    rng = _rng(seed, spec, "unexpected")
    a = find_approach(geo, rng, geo.forearm_order(), UNEXPECTED_DEPTH, UNEXPECTED_FROM)
    what = f"a person's arm enters, comes at {geo.name(a.point)}, leaves"
    return _person(f"{spec.name}_unexpected", spec, a, UNEXPECTED_TIMES, what)


class _Reach:
    """The IK check of X_reach: the goal vertices of a target position, solved from a seed."""

    def __init__(self, geo: Geometry) -> None:
        spec, model = geo.spec, geo.model
        self.spec, self.model = spec, model
        groups = spec.self_collision
        pairs = [
            (model.point_index(a), model.point_index(b))
            for g, first in enumerate(groups)
            for second in groups[g + 1 :]
            for a in first
            for b in second
            if geo.radii[model.point_index(a)] > 0 and geo.radii[model.point_index(b)] > 0
        ]
        first = np.array([a for a, _ in pairs], dtype=np.intp)
        second = np.array([b for _, b in pairs], dtype=np.intp)
        self.checker = SphereChecker.build(model, np.zeros((0, 3)), np.zeros(0), 0.0, (first, second))

    def solve(self, moved: str, position: FloatArray, seed_q: FloatArray) -> FloatArray | None:
        """A configuration with every goal on its vertex, target ``moved`` at ``position``; None if none."""
        poses = {
            t.name: (np.asarray(t.position, dtype=float), quaternion_matrix(t.orientation))
            for t in self.spec.targets
        }
        poses[moved] = (position, poses[moved][1])
        world = np.zeros((len(self.spec.goals), 3))
        for k, g in enumerate(self.spec.goals):
            if g.target is not None:
                p, rot = poses[g.target]
                world[k] = p + rot @ np.asarray(g.offset, dtype=float)
        found = goal_configurations(self.model, world, [seed_q, self.model.home], self.checker, want=1)
        return found[0] if found else None


def reach(spec: RobotSpec, seed: int, geo: Geometry | None = None) -> Scenario:
    """``X_reach`` (the module docstring)."""
    geo = geo or Geometry.of(spec)
    rng = _rng(seed, spec, "reach")
    target = spec.targets[0]
    p0 = np.asarray(target.position, dtype=float)
    ik = _Reach(geo)
    q = geo.model.home.copy()
    points = [p0]
    for k in range(REACH_POINTS):
        for _ in range(ATTEMPTS):
            u = rng.normal(size=3)
            p = p0 + u / np.linalg.norm(u) * rng.uniform(REACH_MIN, REACH_MAX)
            solved = ik.solve(target.name, p, q)
            if solved is not None:
                q = solved
                points.append(p)
                break
        else:
            raise ConfigError(
                f"{spec.name}_reach: no reachable point {REACH_MIN}-{REACH_MAX} m from target "
                f"{target.name!r} (point {k + 1}, seed {seed})"
            )
    points.append(p0)
    path = np.array(points)
    held = _held(spec)

    def scene(t: float) -> Scene:
        targets = dict(held)
        targets[target.name] = (
            vec3(along_waypoints(path, REACH_PERIOD, t - REACH_START)),
            target.orientation,
        )
        return Scene(targets)

    what = f"the target moves between {REACH_POINTS} points 3-10 cm from its pose, one every {REACH_PERIOD} s"
    return Scenario(f"{spec.name}_reach", spec.name, REACH_DURATION, what, scene)


GENERATORS: dict[str, Callable[[RobotSpec, int, Geometry | None], Scenario]] = {
    "reach": reach,
    "push": push,
    "unexpected": unexpected,
}


def generic_names(robot: str) -> list[str]:
    """The generic scenarios of ``robot``: <robot>_reach, <robot>_push, <robot>_unexpected."""
    return [f"{robot}_{kind}" for kind in KINDS]


def split_name(name: str) -> tuple[str, str] | None:
    """(robot, kind) of a generic scenario name, None if ``name`` is not one."""
    robot, sep, kind = name.rpartition("_")
    return (robot, kind) if sep and robot and kind in KINDS else None


def build(spec: RobotSpec, kind: str, seed: int) -> Scenario:
    """The generic scenario ``kind`` of ``spec`` (ConfigError if nothing fits the robot)."""
    if kind not in GENERATORS:
        raise ConfigError(f"unknown generic scenario kind {kind!r}; kinds are {list(KINDS)}")
    return GENERATORS[kind](spec, seed, None)
