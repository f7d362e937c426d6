"""What every scenario is made of: scenes, scenarios and the motions they are built from.

A :class:`Scenario` maps simulated time t [s] to a :class:`Scene`: the pose of every target and
the obstacles present at t: spheres, and shapes (:class:`SceneShape`: the cylinders of a
tracked person's limbs, :mod:`.person`) published as Marker CYLINDER / CUBE. Everything is a
pure function of (robot file, seed, t), so a run is reproducible on sim time. :class:`Home`
gives a robot's virtual points where they are at its home configuration: the scenarios place
their obstacles relative to them, so they follow the robot files. The shipped experiments are
in :mod:`.paper`, the generators for any robot in :mod:`.generic`.
"""

from __future__ import annotations

import math
from collections.abc import Callable, Hashable, Mapping, Sequence
from dataclasses import dataclass, field

import numpy as np
import numpy.typing as npt

from reldist_ros.core.config import RobotSpec
from reldist_ros.core.exceptions import ConfigError
from reldist_ros.core.robot import RobotModel

FloatArray = npt.NDArray[np.float64]
Pose = tuple[tuple[float, float, float], tuple[float, float, float, float]]  # position, (x, y, z, w)
Sphere = tuple[tuple[float, float, float], float]  # centre [m], radius [m]

HUMAN_NS = "human"  # marker namespace of the person's arm spheres

STATIC_REFRESH = 1.0  # [s scenario time] a publisher re-sends an unchanged obstacle set this often


def obstacles_due(
    obstacles: Mapping[Hashable, object],
    previous: Mapping[Hashable, object] | None,
    changed_before: bool,
    since: float,
) -> bool:
    """Whether an obstacle message is due at a tick of a publisher of scenes.

    ``obstacles`` is this tick's set (spheres and shapes by key), ``previous`` the last tick's
    (None at the first), ``changed_before`` whether that one differed from its own predecessor,
    ``since`` [s] the scenario time since the last message. Due when the set changed, or
    changed at the last tick (the first message at rest gives its obstacles a zero velocity),
    or after STATIC_REFRESH of an unchanged set (late joiners). A set that stands still is not
    repeated at every tick.
    """
    return obstacles != previous or changed_before or since >= STATIC_REFRESH - 1e-9


@dataclass(frozen=True)
class SceneShape:
    """A box or a cylinder of a scene, as a Marker CUBE / CYLINDER gives it (world frame)."""

    kind: str  # "cylinder" (axis along the local z) or "box"
    centre: tuple[float, float, float]  # [m]
    orientation: tuple[float, float, float, float]  # (x, y, z, w)
    size: tuple[float, float, float]  # [m] the marker's scale: a cylinder's diameter x = y, height z


@dataclass(frozen=True)
class Scene:
    """What the world looks like at one instant: targets, obstacle spheres and shapes by key."""

    targets: dict[str, Pose]
    obstacles: dict[Hashable, Sphere] = field(default_factory=dict)
    shapes: dict[Hashable, SceneShape] = field(default_factory=dict)

    def obstacle_set(self) -> dict[Hashable, object]:
        """Every obstacle by key, spheres then shapes (what a publisher of scenes compares)."""
        return {**self.obstacles, **self.shapes} if self.shapes else dict(self.obstacles)


@dataclass(frozen=True)
class Scenario:
    """A named, seeded, time-bounded stream of scenes."""

    name: str
    robot: str
    duration: float  # [s]
    description: str
    scene: Callable[[float], Scene]


def vec3(x: FloatArray) -> tuple[float, float, float]:
    """A point (3,) as a tuple of floats (what a Scene holds)."""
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
    return {(HUMAN_NS, i): (vec3(hand + d * (1.8 * radius * i)), radius) for i in range(count)}


def approach_profile(t: float, t_enter: float, t_close: float, t_leave: float, t_gone: float) -> float:
    """0 (far) -> 1 (closest) -> 0 over the four times; used for a person coming and going."""
    if t < t_close:
        return smoothstep((t - t_enter) / (t_close - t_enter))
    return 1.0 - smoothstep((t - t_leave) / (t_gone - t_leave))


class Home:
    """Home positions of a robot's virtual points, by name."""

    def __init__(self, spec: RobotSpec) -> None:
        model = RobotModel(spec)
        state = model.compute(model.home)
        self.positions = {n: state.positions[i].copy() for i, n in enumerate(model.point_names)}
        self.radii = dict(zip(model.point_names, model.radii, strict=True))
        self._model = model

    def __getitem__(self, name: str) -> FloatArray:
        return self.positions[name]

    def frame_point(self, frame: str, offset: Sequence[float]) -> FloatArray:
        """The world position (3,) [m] at home of ``offset`` in ``frame`` (a place on a link)."""
        placement = self._model.frame_placement(self._model.home, frame)
        return placement[:3, :3] @ np.asarray(offset, dtype=float) + placement[:3, 3]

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


@dataclass(frozen=True)
class Stage:
    """Where a robot's scenarios place things: its points at home and the target's pose."""

    home: Home
    p0: FloatArray  # (3,) [m] the target's position in the robot file
    quat: tuple[float, float, float, float]  # the target's orientation (x, y, z, w)

    @classmethod
    def of(cls, spec: RobotSpec) -> Stage:
        """The stage of ``spec``: its home and its target called "target"."""
        home = Home(spec)
        target = spec.target("target")
        return cls(home, np.array(target.position), target.orientation)

    def at(self, p: FloatArray) -> dict[str, Pose]:
        """The targets with "target" at ``p`` [m], in its orientation."""
        return {"target": (vec3(p), self.quat)}
