"""The paper's experiments (Sec. IV) as deterministic streams of targets and obstacles.

A :class:`Scenario` maps simulated time t [s] to a :class:`Scene`: the pose of every target
and the obstacle spheres present at t. Everything is a pure function of (robot file, seed,
t), so a run is reproducible on sim time. Obstacles are placed relative to where the robot's
virtual points are at its home configuration, so the scenarios follow the robot files.

LWR (mock-up welding, Sec. IV-A; the target's z axis is the desired pen axis, pointing down):

* ``lwr_s1_static`` - a static weld target, no obstacles (8 s).
* ``lwr_s2_moving`` - the target runs along a straight seam at 5 cm/s, then moves between
  seeded random points on the plane, one every second (about 8 cm/s, 20 cm/s at most; 12 s).
* ``lwr_s3_obstacles`` - the target moves along the seam while two spheres, present from the
  start, sway next to the elbow and the forearm (12 s).
* ``lwr_s4_unexpected`` - a static target; at 2 s a "human arm" of four spheres enters, comes
  at the forearm until it must give way, and leaves again; it is removed at 11 s (13 s).

Baxter (liquid pouring, Sec. IV-B; the target is the cup's desired pose):

* ``baxter_s1_bottle_side`` - a person's arm perturbs the bottle (right) arm (10 s).
* ``baxter_s2_cup_side`` - a person's arm pushes at the cup (left) arm (10 s).
* ``baxter_s3_moving_cup`` - the cup target is moved between seeded random points, fast (10 s).
"""

from __future__ import annotations

import math
from collections.abc import Callable, Hashable
from dataclasses import dataclass, field

import numpy as np
import numpy.typing as npt

from reldist_ros.core.config import RobotSpec, load_robot
from reldist_ros.core.exceptions import ConfigError
from reldist_ros.core.robot import RobotModel

FloatArray = npt.NDArray[np.float64]
Pose = tuple[tuple[float, float, float], tuple[float, float, float, float]]  # position, (x, y, z, w)
Sphere = tuple[tuple[float, float, float], float]  # centre [m], radius [m]

HUMAN_NS = "human"  # marker namespace of the person's arm spheres


@dataclass(frozen=True)
class Scene:
    """What the world looks like at one instant."""

    targets: dict[str, Pose]
    obstacles: dict[Hashable, Sphere] = field(default_factory=dict)


@dataclass(frozen=True)
class Scenario:
    """A named, seeded, time-bounded stream of scenes."""

    name: str
    robot: str
    duration: float  # [s]
    description: str
    scene: Callable[[float], Scene]


def _v(x: FloatArray) -> tuple[float, float, float]:
    return (float(x[0]), float(x[1]), float(x[2]))


def smoothstep(s: float) -> float:
    """0 -> 1 with zero slope at both ends (s clipped to [0, 1])."""
    s = min(1.0, max(0.0, s))
    return s * s * (3.0 - 2.0 * s)


def random_waypoints(
    rng: np.random.Generator, centre: FloatArray, half_size: FloatArray, count: int
) -> FloatArray:
    """``count`` seeded points uniformly in a box (count, 3)."""
    return centre + rng.uniform(-1.0, 1.0, (count, 3)) * half_size


def along_waypoints(points: FloatArray, period: float, t: float) -> FloatArray:
    """Smooth motion through ``points``, one every ``period`` seconds, holding the last."""
    if t <= 0.0:
        return points[0]
    i = int(t // period)
    if i >= points.shape[0] - 1:
        return points[-1]
    s = smoothstep((t - i * period) / period)
    return (1.0 - s) * points[i] + s * points[i + 1]


def human_arm(
    hand: FloatArray, direction: FloatArray, radius: float = 0.05, count: int = 4
) -> dict[Hashable, Sphere]:
    """A hand and forearm as ``count`` spheres from ``hand`` back along ``direction``."""
    d = direction / np.linalg.norm(direction)
    return {(HUMAN_NS, i): (_v(hand + d * (1.8 * radius * i)), radius) for i in range(count)}


def approach_profile(t: float, t_enter: float, t_close: float, t_leave: float, t_gone: float) -> float:
    """0 (far) -> 1 (closest) -> 0 over the four times; used for a person coming and going."""
    if t < t_close:
        return smoothstep((t - t_enter) / (t_close - t_enter))
    return 1.0 - smoothstep((t - t_leave) / (t_gone - t_leave))


class _Home:
    """Home positions of a robot's virtual points, by name."""

    def __init__(self, spec: RobotSpec) -> None:
        model = RobotModel(spec)
        state = model.compute(model.home)
        self.positions = {n: state.positions[i].copy() for i, n in enumerate(model.point_names)}
        self.radii = dict(zip(model.point_names, model.radii, strict=True))

    def __getitem__(self, name: str) -> FloatArray:
        return self.positions[name]

    def nearest_collision_point(self, to: FloatArray, side: float) -> str:
        """The collision point nearest to ``to`` with sign(y) == side (arm side for Baxter)."""
        best, best_d = None, math.inf
        for n, p in self.positions.items():
            if self.radii[n] > 0 and p[1] * side > 0.05:
                d = float(np.linalg.norm(p - to))
                if d < best_d:
                    best, best_d = n, d
        if best is None:
            raise ConfigError(f"no collision point on side {side:+.0f} of the robot")
        return best


def _lwr_scenarios(spec: RobotSpec, seed: int) -> dict[str, Scenario]:
    home = _Home(spec)
    target = spec.target("target")
    p0 = np.array(target.position)
    quat = target.orientation

    def at(p: FloatArray) -> dict[str, Pose]:
        return {"target": (_v(p), quat)}

    def s1(t: float) -> Scene:
        return Scene(at(p0 + [0.0, 0.05, 0.0]))

    rng = np.random.default_rng(seed)
    fast = random_waypoints(rng, p0, np.array([0.05, 0.08, 0.0]), 6)

    def s2(t: float) -> Scene:
        if t < 7.0:  # the seam: 1 s at its start, then 5 cm/s along y for 6 s
            return Scene(at(p0 + [0.0, -0.15 + 0.05 * max(0.0, t - 1.0), 0.0]))
        points = np.vstack([p0 + [0.0, 0.15, 0.0], fast])
        return Scene(at(along_waypoints(points, 1.0, t - 7.0)))

    elbow, forearm = home["elbow"], home["link5_0"]

    def s3(t: float) -> Scene:
        tip = p0 + [0.0, 0.1 * math.sin(2 * math.pi * t / 10.0), 0.0]  # seam, up to 6.3 cm/s
        a = elbow + [0.0, 0.24 + 0.05 * math.sin(2 * math.pi * t / 6.0), 0.0]
        b = forearm + [0.0, -0.23 - 0.04 * math.cos(2 * math.pi * t / 7.0), -0.05]
        return Scene(at(tip), {("obstacle", 0): (_v(a), 0.06), ("obstacle", 1): (_v(b), 0.05)})

    side = home["link4_1"]

    def s4(t: float) -> Scene:
        if t < 2.0 or t >= 11.0:
            return Scene(at(p0))
        closeness = approach_profile(t, 2.0, 6.0, 8.0, 11.0)
        # The hand comes from 0.9 m to the side to 9 cm from the forearm's axis (inside the
        # forearm's sphere + its own radius if the arm did not move), forearm behind it.
        hand = side + [0.0, 0.9 - closeness * (0.9 - 0.09), 0.03]
        return Scene(at(p0), human_arm(hand, np.array([0.0, 1.0, 0.15])))

    return {
        "lwr_s1_static": Scenario("lwr_s1_static", "lwr", 8.0, "static weld target, no obstacles", s1),
        "lwr_s2_moving": Scenario(
            "lwr_s2_moving", "lwr", 12.0, "target along a seam at 5 cm/s, then random and fast", s2
        ),
        "lwr_s3_obstacles": Scenario(
            "lwr_s3_obstacles", "lwr", 12.0, "moving target, two moving obstacles from the start", s3
        ),
        "lwr_s4_unexpected": Scenario(
            "lwr_s4_unexpected", "lwr", 13.0, "a human arm enters during execution, comes close, leaves", s4
        ),
    }


def _baxter_scenarios(spec: RobotSpec, seed: int) -> dict[str, Scenario]:
    home = _Home(spec)
    target = spec.target("target")
    c0 = np.array(target.position)
    quat = target.orientation

    def at(p: FloatArray) -> dict[str, Pose]:
        return {"target": (_v(p), quat)}

    right = home[home.nearest_collision_point(home["bottle_centre"], -1.0)]
    left = home[home.nearest_collision_point(home["cup"], +1.0)]

    def person(t: float, point: FloatArray, side: float, gap: float) -> dict[Hashable, Sphere]:
        """A person's arm coming at ``point`` from the robot's ``side``, to ``gap`` [m] from its centre."""
        if t < 1.5 or t >= 9.0:
            return {}
        closeness = approach_profile(t, 1.5, 4.5, 6.5, 9.0)
        hand = point + [0.0, side * (0.9 - closeness * (0.9 - gap)), 0.02]
        return human_arm(hand, np.array([0.0, side, 0.1]))

    def s1(t: float) -> Scene:
        return Scene(at(c0), person(t, right, -1.0, 0.20))

    def s2(t: float) -> Scene:
        return Scene(at(c0), person(t, left, +1.0, 0.18))

    rng = np.random.default_rng(seed)
    moves = random_waypoints(rng, c0, np.array([0.08, 0.08, 0.06]), 18)

    def s3(t: float) -> Scene:
        return Scene(at(along_waypoints(np.vstack([c0, moves]), 0.5, t - 1.0)))

    return {
        "baxter_s1_bottle_side": Scenario(
            "baxter_s1_bottle_side", "baxter", 10.0, "a person perturbs the bottle (right) arm", s1
        ),
        "baxter_s2_cup_side": Scenario(
            "baxter_s2_cup_side",
            "baxter",
            10.0,
            "a person pushes at the cup (left) arm; the cup may move",
            s2,
        ),
        "baxter_s3_moving_cup": Scenario(
            "baxter_s3_moving_cup", "baxter", 10.0, "the cup target moves randomly and fast", s3
        ),
    }


BUILDERS: dict[str, Callable[[RobotSpec, int], dict[str, Scenario]]] = {
    "lwr": _lwr_scenarios,
    "baxter": _baxter_scenarios,
}
NAMES: dict[str, str] = {  # scenario -> robot
    **{n: "lwr" for n in ("lwr_s1_static", "lwr_s2_moving", "lwr_s3_obstacles", "lwr_s4_unexpected")},
    **{n: "baxter" for n in ("baxter_s1_bottle_side", "baxter_s2_cup_side", "baxter_s3_moving_cup")},
}


def load_scenario(name: str, seed: int = 0, spec: RobotSpec | None = None) -> Scenario:
    """The scenario called ``name`` (raises ConfigError listing the valid names)."""
    robot = NAMES.get(name)
    if robot is None:
        raise ConfigError(f"unknown scenario {name!r}; scenarios are {sorted(NAMES)}")
    spec = spec or load_robot(robot)
    if spec.name != robot:
        raise ConfigError(f"scenario {name!r} is for robot {robot!r}, not {spec.name!r}")
    return BUILDERS[robot](spec, seed)[name]
