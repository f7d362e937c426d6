"""Scenarios: deterministic streams of targets and obstacles, by name, for a robot.

The paper's experiments are in :mod:`.paper` (:data:`NAMES` maps each to its robot); the
building blocks (:class:`Scene`, :class:`Scenario`, :func:`obstacles_due`, ...) in :mod:`.base`.
"""

from __future__ import annotations

from reldist_ros.core.config import RobotSpec, load_robot
from reldist_ros.core.exceptions import ConfigError
from reldist_ros.scenarios.base import (
    HUMAN_NS,
    STATIC_REFRESH,
    FloatArray,
    Home,
    Pose,
    Scenario,
    Scene,
    Sphere,
    Stage,
    along_waypoints,
    approach_profile,
    human_arm,
    obstacles_due,
    random_waypoints,
    smoothstep,
)
from reldist_ros.scenarios.paper import (
    BUILDERS,
    NAMES,
    RANDOM_FREE_GAP,
    RANDOM_HIT_DEPTH,
    RANDOM_HIT_POINTS,
    RANDOM_RADIUS,
    RANDOM_SPHERES,
    random_obstacles,
)

__all__ = [
    "BUILDERS",
    "HUMAN_NS",
    "NAMES",
    "RANDOM_FREE_GAP",
    "RANDOM_HIT_DEPTH",
    "RANDOM_HIT_POINTS",
    "RANDOM_RADIUS",
    "RANDOM_SPHERES",
    "STATIC_REFRESH",
    "FloatArray",
    "Home",
    "Pose",
    "Scenario",
    "Scene",
    "Sphere",
    "Stage",
    "along_waypoints",
    "approach_profile",
    "human_arm",
    "load_scenario",
    "obstacles_due",
    "random_obstacles",
    "random_waypoints",
    "smoothstep",
]


def load_scenario(name: str, seed: int = 0, spec: RobotSpec | None = None) -> Scenario:
    """The scenario called ``name`` (raises ConfigError listing the valid names)."""
    robot = NAMES.get(name)
    if robot is None:
        raise ConfigError(f"unknown scenario {name!r}; scenarios are {sorted(NAMES)}")
    spec = spec or load_robot(robot)
    if spec.name != robot:
        raise ConfigError(f"scenario {name!r} is for robot {robot!r}, not {spec.name!r}")
    return BUILDERS[robot](spec, seed)[name]
