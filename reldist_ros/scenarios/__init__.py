"""Scenarios: deterministic streams of targets and obstacles, by name, for a robot.

Two families:

* the paper's experiments (:mod:`.paper`): ``lwr_s1_static`` ... ``lwr_s6_trap`` and
  ``baxter_s1_bottle_side`` ... ``baxter_s4_between_arms``; each names its robot's points and
  runs on that robot only (:data:`NAMES` maps each to it);
* the tracked person (:mod:`.person`): ``lwr_person``, 16 cylinders walking into the LWR's
  cell and reaching across its task (in :data:`NAMES` too);
* the generic ones (:mod:`.generic`): ``<robot>_reach``, ``<robot>_push`` and
  ``<robot>_unexpected`` for any robot, generated from its own robot file.

:func:`load_scenario` refuses a scenario that does not fit the robot (a paper scenario of
another robot, a generic one named for another robot) with a ConfigError naming the robot, the
scenario and the scenarios that robot has (:func:`scenarios_for`). The building blocks
(:class:`Scene`, :class:`Scenario`, :func:`obstacles_due`, ...) are in :mod:`.base`.
"""

from __future__ import annotations

from collections.abc import Callable

from reldist_ros.core.config import RobotSpec, load_robot
from reldist_ros.core.exceptions import ConfigError
from reldist_ros.scenarios import person
from reldist_ros.scenarios.base import (
    HUMAN_NS,
    STATIC_REFRESH,
    FloatArray,
    Home,
    Pose,
    Scenario,
    Scene,
    SceneShape,
    Sphere,
    Stage,
    along_waypoints,
    approach_profile,
    human_arm,
    obstacles_due,
    random_waypoints,
    smoothstep,
)
from reldist_ros.scenarios.generic import KINDS, build, generic_names, split_name
from reldist_ros.scenarios.paper import BUILDERS as PAPER_BUILDERS
from reldist_ros.scenarios.paper import NAMES as PAPER_NAMES
from reldist_ros.scenarios.paper import (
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
    "KINDS",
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
    "SceneShape",
    "Sphere",
    "Stage",
    "along_waypoints",
    "approach_profile",
    "default_scenario",
    "describe_names",
    "generic_names",
    "human_arm",
    "load_scenario",
    "obstacles_due",
    "random_obstacles",
    "random_waypoints",
    "robot_of",
    "scenarios_for",
    "smoothstep",
]

NAMES: dict[str, str] = {**PAPER_NAMES, **person.NAMES}  # scenario -> robot (paper and person)


def _builder(robot: str) -> Callable[[RobotSpec, int], dict[str, Scenario]]:
    """The named scenarios of ``robot``: the paper's and the person's."""
    parts = [b[robot] for b in (PAPER_BUILDERS, person.BUILDERS) if robot in b]

    def build_all(spec: RobotSpec, seed: int) -> dict[str, Scenario]:
        return {name: sc for part in parts for name, sc in part(spec, seed).items()}

    return build_all


BUILDERS: dict[str, Callable[[RobotSpec, int], dict[str, Scenario]]] = {
    robot: _builder(robot) for robot in sorted({*PAPER_BUILDERS, *person.BUILDERS})
}

DEFAULT = "lwr_s4_unexpected"  # the demo's scenario when neither a robot nor a scenario is given


def robot_of(name: str) -> str | None:
    """The robot scenario ``name`` is for (a paper scenario's, or a generic one's prefix); None if unknown."""
    if name in NAMES:
        return NAMES[name]
    split = split_name(name)
    return None if split is None else split[0]


def scenarios_for(robot: str) -> list[str]:
    """The scenarios that run on ``robot``: its paper scenarios (if any), then the generic ones."""
    return [n for n, r in NAMES.items() if r == robot] + generic_names(robot)


def default_scenario(robot: str | None) -> str:
    """The scenario a demo of ``robot`` runs when none is given (None: the LWR's lwr_s4_unexpected)."""
    if robot is None or NAMES.get(DEFAULT) == robot:
        return DEFAULT
    return f"{robot}_unexpected"


def describe_names() -> str:
    """The valid names, for a help text or an error: the paper's and the generic patterns."""
    return f"{sorted(NAMES)} or <robot>_{{{','.join(KINDS)}}} for any robot (e.g. iiwa_unexpected)"


def load_scenario(name: str, seed: int = 0, spec: RobotSpec | None = None) -> Scenario:
    """The scenario called ``name`` on ``spec`` (default: the scenario's own robot).

    Raises ConfigError for an unknown name (listing the valid ones) and for a scenario that does
    not fit ``spec`` (naming the robot, the scenario and the scenarios that robot has).
    """
    robot = robot_of(name)
    if robot is None:
        raise ConfigError(f"unknown scenario {name!r}; scenarios are {describe_names()}")
    spec = spec or load_robot(robot)
    if spec.name != robot:
        raise ConfigError(
            f"scenario {name!r} does not fit robot {spec.name!r}: it is made for robot {robot!r}; "
            f"the scenarios of {spec.name!r} are {scenarios_for(spec.name)}"
        )
    split = split_name(name)
    if name in NAMES or split is None:
        return BUILDERS[robot](spec, seed)[name]
    return build(spec, split[1], seed)
