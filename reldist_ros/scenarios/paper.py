"""The paper's experiments (Sec. IV) as deterministic streams of targets and obstacles.

Each belongs to one robot (the LWR's or the Baxter's file: it names their points) and runs on
it only. Obstacles are placed relative to where the robot's virtual points are at its home
configuration (:class:`~reldist_ros.scenarios.base.Home`).

Every obstacle threatens: its path goes through where the arm's links are at home (or along
the task), so an arm that only tracked its targets would be hit (test/bench/test_scenarios.py shows
it for each, in an ideal loop; test/system/test_system.py in the running system, avoidance off).

LWR (mock-up welding, Sec. IV-A; the target's z axis is the desired pen axis, pointing down):

* ``lwr_s1_static`` - a static weld target, no obstacles (8 s).
* ``lwr_s2_moving`` - the target runs along a straight seam at 5 cm/s, then moves between
  seeded random points on the plane, one every second (about 8 cm/s, 20 cm/s at most; 12 s).
* ``lwr_s3_obstacles`` - the target moves along the seam while two spheres, present from the
  start, sway in from the sides to 7 cm from the elbow's and the forearm's axes and out again
  (the elbow at 3 s and 9 s, the forearm at 6 s; 12 s).
* ``lwr_s4_unexpected`` - a static target; at 2 s a "human arm" of four spheres enters, comes
  at the forearm until it must give way, and leaves again; it is removed at 11 s (13 s).
* ``lwr_s5_push`` - a static target; at 1.5 s a hand comes from the side into the forearm, to
  4 cm from its axis at 3.5 s, stays there until 6.5 s and leaves by 9 s (12 s).
* ``lwr_s6_trap`` - a local minimum (issue 12): a 30 x 30 cm patch of 49 spheres stands 20 cm
  to the side of the pen tip from the start; from 0.5 s to 2.5 s the target glides 40 cm to
  the side, behind the patch. The reactive law alone stalls in front of it; the recovery plans
  around it (core/minima.py) and reaches the target (18 s).

Baxter (liquid pouring, Sec. IV-B; the target is the cup's desired pose):

* ``baxter_s1_bottle_side`` - a person's arm comes from the side at the bottle (right) arm's
  wrist, to 7 cm from it, and leaves (10 s).
* ``baxter_s2_cup_side`` - a person's arm pushes at the cup (left) arm (10 s).
* ``baxter_s3_moving_cup`` - the cup target is moved between seeded random points, fast (10 s).
* ``baxter_s4_between_arms`` - a person in front of the robot reaches between the arms down to
  the cup in the left gripper, stays 2 s and leaves (11 s).

:func:`random_obstacles` makes seeded LWR streams of spheres wandering through the arm (the
random streams of test/system/test_system.py).
"""

from __future__ import annotations

import math
from collections.abc import Callable, Hashable

import numpy as np

from reldist_ros.core.config import RobotSpec, load_robot
from reldist_ros.core.exceptions import ConfigError
from reldist_ros.scenarios.base import (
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
    random_waypoints,
    smoothstep,
    vec3,
)

# How close the obstacles come [m], from the centre of the sphere they come at to the link's
# axis where it is at home (or along the task): each would hit the arm if it did not move.
S3_NEAR = 0.07  # lwr_s3_obstacles: closest distance of each sphere's centre to its link
S3_SWAY = 0.22  # lwr_s3_obstacles: how far the spheres sway out again
S5_DEPTH = 0.04  # lwr_s5_push: the hand's centre stops this far from the forearm's axis
S6_GAP = 0.2  # [m] lwr_s6_trap: the patch's plane is this far from the tip, towards the target
S6_REACH = 0.4  # [m] lwr_s6_trap: the target jumps this far (+y), behind the patch
S6_RADIUS = 0.04  # [m] of the patch's spheres, 5 cm apart
# Spheres along each side of the patch (7: 30 x 30 cm; the controller with bounded
# accelerations slides round the 5-wide patch of issue 12 reactively).
S6_SIDE = 7
B1_GAP = 0.07  # baxter_s1_bottle_side: the hand's centre stops this far from the wrist
B4_END = np.array([0.0, -0.05, 0.06])  # baxter_s4_between_arms: the hand's end, from the cup grip


def _lwr_scenarios(spec: RobotSpec, seed: int) -> dict[str, Scenario]:
    stage = Stage.of(spec)
    return {
        "lwr_s1_static": Scenario(
            "lwr_s1_static", "lwr", 8.0, "static weld target, no obstacles", _lwr_s1(stage)
        ),
        "lwr_s2_moving": Scenario(
            "lwr_s2_moving",
            "lwr",
            12.0,
            "target along a seam at 5 cm/s, then random and fast",
            _lwr_s2(stage, seed),
        ),
        "lwr_s3_obstacles": Scenario(
            "lwr_s3_obstacles",
            "lwr",
            12.0,
            "moving target, two moving obstacles from the start",
            _lwr_s3(stage),
        ),
        "lwr_s4_unexpected": Scenario(
            "lwr_s4_unexpected",
            "lwr",
            13.0,
            "a human arm enters during execution, comes close, leaves",
            _lwr_s4(stage),
        ),
        "lwr_s5_push": Scenario(
            "lwr_s5_push", "lwr", 12.0, "a hand pushes into the forearm, stays 3 s, leaves", _lwr_s5(stage)
        ),
        "lwr_s6_trap": Scenario(
            "lwr_s6_trap",
            "lwr",
            18.0,
            "the target glides behind a patch of spheres: a local minimum",
            _lwr_s6(stage),
        ),
    }


def _lwr_s1(stage: Stage) -> Callable[[float], Scene]:
    """lwr_s1_static: the target 5 cm off its pose, still."""
    at, p0 = stage.at, stage.p0

    def s1(t: float) -> Scene:
        return Scene(at(p0 + [0.0, 0.05, 0.0]))

    return s1


def _lwr_s2(stage: Stage, seed: int) -> Callable[[float], Scene]:
    """lwr_s2_moving: the seam, then seeded random points, one a second."""
    at, p0 = stage.at, stage.p0
    rng = np.random.default_rng(seed)
    fast = random_waypoints(rng, p0, np.array([0.05, 0.08, 0.0]), 6)

    def s2(t: float) -> Scene:
        if t < 7.0:  # the seam: 1 s at its start, then 5 cm/s along y for 6 s
            return Scene(at(p0 + [0.0, -0.15 + 0.05 * max(0.0, t - 1.0), 0.0]))
        points = np.vstack([p0 + [0.0, 0.15, 0.0], fast])
        return Scene(at(along_waypoints(points, 1.0, t - 7.0)))

    return s2


def _lwr_s3(stage: Stage) -> Callable[[float], Scene]:
    """lwr_s3_obstacles: the seam, two spheres swaying in at the elbow and the forearm."""
    at, p0 = stage.at, stage.p0
    elbow, forearm = stage.home["elbow"], stage.home["link5_0"]

    def s3(t: float) -> Scene:
        tip = p0 + [0.0, 0.1 * math.sin(2 * math.pi * t / 10.0), 0.0]  # seam, up to 6.3 cm/s
        # Two spheres sway in from the sides and back, each time to a few centimetres from the
        # axis of the link they come at (where it is at home): the elbow from +y every 6 s
        # (closest at 3 s and 9 s), the forearm from -y every 12 s (closest at 6 s).
        sway_a = 0.5 - 0.5 * math.cos(2 * math.pi * t / 6.0)  # 0 far, 1 closest
        sway_b = 0.5 - 0.5 * math.cos(2 * math.pi * t / 12.0)
        a = elbow + [0.0, S3_NEAR + (1.0 - sway_a) * S3_SWAY, 0.02]
        b = forearm + [0.0, -S3_NEAR - (1.0 - sway_b) * S3_SWAY, -0.03]
        return Scene(at(tip), {("obstacle", 0): (vec3(a), 0.06), ("obstacle", 1): (vec3(b), 0.05)})

    return s3


def _lwr_s4(stage: Stage) -> Callable[[float], Scene]:
    """lwr_s4_unexpected: a human arm comes at the forearm from 2 s to 11 s."""
    at, p0 = stage.at, stage.p0
    side = stage.home["link4_1"]

    def s4(t: float) -> Scene:
        if t < 2.0 or t >= 11.0:
            return Scene(at(p0))
        closeness = approach_profile(t, 2.0, 6.0, 8.0, 11.0)
        # The hand comes from 0.9 m to the side to 9 cm from the forearm's axis (inside the
        # forearm's sphere + its own radius if the arm did not move), forearm behind it.
        hand = side + [0.0, 0.9 - closeness * (0.9 - 0.09), 0.03]
        return Scene(at(p0), human_arm(hand, np.array([0.0, 1.0, 0.15])))

    return s4


def _lwr_s5(stage: Stage) -> Callable[[float], Scene]:
    """lwr_s5_push: a hand pushes into the forearm from 1.5 s to 9 s."""
    at, p0 = stage.at, stage.p0
    side = stage.home["link4_1"]

    def s5(t: float) -> Scene:
        if t < 1.5 or t >= 9.0:
            return Scene(at(p0))
        closeness = approach_profile(t, 1.5, 3.5, 6.5, 9.0)
        # The hand comes from 0.6 m to the side into the forearm, to S5_DEPTH from its axis
        # (where the forearm is at home), stays there 3 s and leaves.
        hand = side + [0.0, S5_DEPTH + (1.0 - closeness) * (0.6 - S5_DEPTH), 0.0]
        return Scene(at(p0), human_arm(hand, np.array([0.0, 1.0, 0.15])))

    return s5


def _lwr_s6(stage: Stage) -> Callable[[float], Scene]:
    """lwr_s6_trap: the target glides behind a patch of spheres."""
    at, p0 = stage.at, stage.p0
    mid = (S6_SIDE - 1) / 2
    patch: dict[Hashable, Sphere] = {
        ("patch", S6_SIDE * i + j): (vec3(p0 + [0.05 * (i - mid), S6_GAP, 0.05 * (j - mid)]), S6_RADIUS)
        for i in range(S6_SIDE)
        for j in range(S6_SIDE)
    }

    def s6(t: float) -> Scene:
        # The target glides behind the patch (at most 0.3 m/s: the arm comes up to the patch
        # slowly, as a user moving a marker would make it).
        return Scene(at(p0 + [0.0, S6_REACH * smoothstep((t - 0.5) / 2.0), 0.0]), patch)

    return s6


def _baxter_scenarios(spec: RobotSpec, seed: int) -> dict[str, Scenario]:
    home = Home(spec)
    target = spec.target("target")
    c0 = np.array(target.position)
    quat = target.orientation

    def at(p: FloatArray) -> dict[str, Pose]:
        return {"target": (vec3(p), quat)}

    # Places on the links, fixed whatever the collision spheres (the bags were made with these):
    # the left fingers, the right wrist (under the bottle), the left hand (the cup's grip).
    left = home.frame_point("left_wrist", (0.0, 0.0, 0.23))
    bottle_wrist = home.frame_point("right_wrist", (0.0, 0.0, -0.0165))

    def person(
        t: float, point: FloatArray, side: float, gap: float, dz: float = 0.02
    ) -> dict[Hashable, Sphere]:
        """A person's arm coming at ``point`` from the robot's ``side``, to ``gap`` [m] from its centre."""
        if t < 1.5 or t >= 9.0:
            return {}
        closeness = approach_profile(t, 1.5, 4.5, 6.5, 9.0)
        hand = point + [0.0, side * (0.9 - closeness * (0.9 - gap)), dz]
        return human_arm(hand, np.array([0.0, side, 0.1]))

    def s1(t: float) -> Scene:
        return Scene(at(c0), person(t, bottle_wrist, -1.0, B1_GAP, 0.0))

    def s2(t: float) -> Scene:
        return Scene(at(c0), person(t, left, +1.0, 0.18))

    cup_grip = home.frame_point("left_wrist", (0.0, 0.0, 0.06))
    reach = np.array([1.0, 0.0, 0.6])  # the person stands in front of the robot, hand lowered

    def s4(t: float) -> Scene:
        if t < 1.5 or t >= 9.0:
            return Scene(at(c0))
        closeness = approach_profile(t, 1.5, 4.0, 6.0, 9.0)
        # The hand comes from the front, between the arms, down to the cup in the left gripper.
        hand = cup_grip + B4_END + (1.0 - closeness) * 0.7 * reach / np.linalg.norm(reach)
        return Scene(at(c0), human_arm(hand, reach))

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
        "baxter_s4_between_arms": Scenario(
            "baxter_s4_between_arms",
            "baxter",
            11.0,
            "a hand comes between the arms to the cup, stays 2 s, leaves",
            s4,
        ),
    }


BUILDERS: dict[str, Callable[[RobotSpec, int], dict[str, Scenario]]] = {
    "lwr": _lwr_scenarios,
    "baxter": _baxter_scenarios,
}
NAMES: dict[str, str] = {  # scenario -> robot
    **{
        n: "lwr"
        for n in (
            "lwr_s1_static",
            "lwr_s2_moving",
            "lwr_s3_obstacles",
            "lwr_s4_unexpected",
            "lwr_s5_push",
            "lwr_s6_trap",
        )
    },
    **{
        n: "baxter"
        for n in (
            "baxter_s1_bottle_side",
            "baxter_s2_cup_side",
            "baxter_s3_moving_cup",
            "baxter_s4_between_arms",
        )
    },
}


# The links the random spheres of random_obstacles come at: upper arm, elbow and forearm. The
# base, link 1 and the shoulder stay where they are whatever the joints do, and the wrist,
# flange and pen are held by the weld target: a sphere there could not be escaped.
RANDOM_HIT_POINTS = ("link3_0", "link3_1", "link3_2", "elbow", "link4_0", "link4_1", "link5_0", "link5_1")
RANDOM_SPHERES = 3
RANDOM_RADIUS = 0.05  # [m]
RANDOM_HIT_DEPTH = 0.04  # [m] a sphere comes this far into the link's sphere (0.07 m, the URDF's 0.06 m)
RANDOM_FREE_GAP = 0.1  # [m] a free waypoint is this far from the arm at home (sphere model)
RANDOM_STEP = 0.3  # [m] consecutive waypoints are at most this far apart (one a second)
RANDOM_REACH = 0.2  # [m] per second a free point may be further from the link of the next hit


def random_obstacles(seed: int, duration: float = 10.0, spec: RobotSpec | None = None) -> Scenario:
    """A static weld target and three spheres wandering through where the LWR's links are.

    Each sphere moves between seeded waypoints, one a second: a free point near the arm, then
    straight at a collision point of the upper arm, the elbow or the forearm at home, to
    RANDOM_HIT_DEPTH inside its sphere (about 3 cm into the URDF's link), then a free point
    again, and so on; the spheres take turns, so that one of them is on the arm at each whole
    second from 1 s on. The target does not move, so an arm that did not avoid would stay at
    home and be hit by every sphere. Free points are RANDOM_FREE_GAP clear of the arm at home
    (sphere model), 0.25 m away from the tip and the pen, above the table (z > 0.35 m) and off
    the base's axis; consecutive waypoints are at most 0.32 m apart (under 0.5 m/s), but for
    the first step from the start, off to one side of the arm (at most 0.5 m: 0.75 m/s).
    """
    spec = spec or load_robot("lwr")
    if spec.name != "lwr":
        raise ConfigError(f"random_obstacles is for robot 'lwr', not {spec.name!r}")
    home = Home(spec)
    target = spec.target("target")
    p0 = np.array(target.position)
    quat = target.orientation
    rng = np.random.default_rng(seed)

    body = np.array([home[n] for n, r in home.radii.items() if r > 0])  # (Mc, 3) at home
    body_radii = np.array([r for r in home.radii.values() if r > 0])

    def free(p: FloatArray) -> bool:
        gap = np.linalg.norm(body - p, axis=1) - body_radii - RANDOM_RADIUS
        return bool(
            gap.min() > RANDOM_FREE_GAP
            and np.linalg.norm(p - p0) > 0.25
            and np.linalg.norm(p - (p0 + [0.0, 0.0, 0.15])) > 0.25
            and 0.35 < p[2] < 0.95
            and np.hypot(p[0], p[1]) > 0.2
        )

    def free_near(p: FloatArray, link: FloatArray | None, steps: int) -> FloatArray:
        """A free point within 0.3 m of ``p``, from which the hit at ``link`` in ``steps`` s is in reach."""
        reach = RANDOM_STEP + RANDOM_REACH * (steps - 1) + 0.1  # the hit stops ~0.08 m short of the link
        for _ in range(100_000):
            q = p + rng.uniform(-RANDOM_STEP, RANDOM_STEP, 3)
            if (
                free(q)
                and np.linalg.norm(q - p) <= RANDOM_STEP
                and (link is None or np.linalg.norm(q - link) <= reach)
            ):
                return q
        raise ConfigError(f"random_obstacles: seed {seed}: no free waypoint near {p.round(3).tolist()}")

    count = math.ceil(duration) + 2
    paths = []
    for k in range(RANDOM_SPHERES):
        # Sphere k is on the arm at t = i s for every i > 0 with (i + k) % RANDOM_SPHERES == 0.
        on_arm = [i > 0 and (i + k) % RANDOM_SPHERES == 0 for i in range(count)]
        names = [RANDOM_HIT_POINTS[int(rng.integers(len(RANDOM_HIT_POINTS)))] if h else None for h in on_arm]
        links = [None if n is None else home[n] for n in names]
        points = [np.array([0.3, 0.35 * (-1.0) ** (k + seed), 0.55 + 0.1 * k])]  # free, off to a side
        for i in range(1, count):
            link = links[i]
            if link is None:
                j = next((j for j in range(i + 1, count) if links[j] is not None), None)
                points.append(
                    free_near(points[-1], None if j is None else links[j], 0 if j is None else j - i)
                )
                continue
            # Straight at the link point from the free point before, to RANDOM_HIT_DEPTH inside
            # the link's sphere.
            u = (points[-1] - link) / np.linalg.norm(points[-1] - link)
            points.append(link + u * (home.radii[str(names[i])] + RANDOM_RADIUS - RANDOM_HIT_DEPTH))
        paths.append(np.array(points))

    def scene(t: float) -> Scene:
        obstacles: dict[Hashable, Sphere] = {
            ("wander", k): (vec3(along_waypoints(path, 1.0, t)), RANDOM_RADIUS)
            for k, path in enumerate(paths)
        }
        return Scene({"target": (vec3(p0), quat)}, obstacles)

    return Scenario(
        f"lwr_random_{seed}", "lwr", float(duration), "three spheres wandering through the arm", scene
    )
