"""The scenarios threaten: without avoidance each obstacle would hit the arm.

The counterfactual, in the core alone: the shipped stack (a Session) with ``avoidance="none"``
(obstacles ignored: the arm only tracks its targets) drives an ideal position-controlled arm
(bench/loop.py: q <- q_cmd at 100 Hz) through the scenario, and PyBullet's clearance (the sim's World, the
URDF's link geometry) is measured against the scenario's obstacles at every step (spheres, and
the cylinders of lwr_person's tracked person as real GEOM_CYLINDER bodies): every obstacle
(every sphere of the random streams, every obstacle of S3, the person's arm of the others) must
come inside a link. test/system/test_system.py shows the same in the running system and
that the avoiding controller keeps clear of them. Also: the obstacles move slower than a
person's hand does (so that a push is escapable within the joint velocity limits), every
scenario is registered and shipped as a bag, and the shipped bags hold what the scenario
functions give today.
"""

from __future__ import annotations

import math
from collections.abc import Hashable
from functools import cache
from pathlib import Path

import numpy as np
import pytest

from reldist_ros.bench.loop import IdealLoop
from reldist_ros.core.config import load_robot, quaternion_matrix, share_dir
from reldist_ros.core.obstacles import ObstacleUpdate
from reldist_ros.core.robot import RobotModel
from reldist_ros.core.session import Session
from reldist_ros.scenarios import (
    BUILDERS,
    NAMES,
    Scenario,
    load_scenario,
    obstacles_due,
    random_obstacles,
    robot_of,
)

DT = 0.01  # [s] ideal loop period of the counterfactual
MAX_OBSTACLE_SPEED = 1.0  # [m/s] no obstacle of a scenario moves faster
RANDOM_SEEDS = (1, 2)  # the random streams of test/system/test_system.py
HIT_DEPTH = {"lwr_s4_unexpected": 0.01}  # [m] how far the obstacles come into a link at least (0.02)


def _obstacle_scenarios() -> list[str]:
    out = []
    for name in NAMES:
        sc = load_scenario(name)
        if any(sc.scene(t).obstacle_set() for t in np.arange(0.0, sc.duration, 0.1)):
            out.append(name)
    return out


OBSTACLE_SCENARIOS = _obstacle_scenarios()


def scenario(name: str) -> Scenario:
    if name.startswith("random_"):
        return random_obstacles(int(name.removeprefix("random_")))
    return load_scenario(name)


# Scenarios whose counterfactual is decided early [s]: lwr_s6_trap's pen goes straight through
# the patch by 3 s, and its 49 spheres make each step's PyBullet query slow; lwr_person's hand
# is held in the arm from 8.2 s (16 cylinders a step).
COUNTERFACTUAL_UNTIL = {"lwr_s6_trap": 3.0, "lwr_person": 8.5}


def every_obstacle_hits(name: str) -> bool:
    """Must every obstacle come into a link (the spheres of these streams), or one (a person's arm)?"""
    return name.startswith("random_") or name == "lwr_s3_obstacles"


def hit(name: str, closest: dict[Hashable, float], keys: set[Hashable]) -> bool:
    """The assertion: the obstacles (every one of ``keys``, or one) came HIT_DEPTH into a link."""
    depth = -HIT_DEPTH.get(name, 0.02)
    if every_obstacle_hits(name):
        return set(closest) >= keys and max(closest[k] for k in keys) < depth
    return bool(closest) and min(closest.values()) < depth


@cache
def counterfactual(name: str) -> dict[Hashable, float]:
    """Min PyBullet distance [m] of each obstacle key to the arm, which tracks and does not avoid.

    The run ends as soon as ``hit`` holds (the minima only go down from there: the rest of the
    scenario cannot change the verdict), or at the scenario's end (or COUNTERFACTUAL_UNTIL).
    """
    from reldist_ros.sim.world import World

    sc = scenario(name)
    spec = load_robot(sc.robot)
    # The shipped stack with its law told to ignore the obstacles, no local-minimum recovery.
    # Its ideal drive carries each command on until the next state, DT later (longer than the
    # sim's drive does; with the default drive_extrapolation each state started the stream over
    # from rest, and lwr_s6_trap's arm never reached the patch: +98 mm).
    session = Session(spec, {"avoidance": "none", "recovery": "off", "drive_extrapolation": 2 * DT})
    closest: dict[Hashable, float] = {}
    known: set[Hashable] = set()
    scene = sc.scene(0.0)

    def inputs(k: int, t: float, t_ns: int) -> None:
        nonlocal known, scene
        scene = sc.scene(t)
        for target, (p, quat) in scene.targets.items():
            session.set_target(target, np.array(p), quaternion_matrix(quat), t_ns, t_ns)
        ups = [ObstacleUpdate("delete", key) for key in known - set(scene.obstacle_set())]
        ups += [ObstacleUpdate("upsert", key, tuple(c), float(r)) for key, (c, r) in scene.obstacles.items()]
        ups += [
            ObstacleUpdate("upsert", key, s.centre, shape=s.kind, orientation=s.orientation, size=s.size)
            for key, s in scene.shapes.items()
        ]
        if ups:
            session.apply_obstacles(ups, t_ns, t_ns)  # given, and ignored by the law
        known = set(scene.obstacle_set())

    loop = IdealLoop(session, session.model, np.asarray(spec.home, dtype=float), DT)
    steps = range(round(min(sc.duration, COUNTERFACTUAL_UNTIL.get(name, math.inf)) / DT))
    every = {key for k in steps for key in sc.scene(k * DT).obstacle_set()}  # every obstacle it has
    with World.from_spec(spec) as world:
        for _ in loop.run(steps, inputs):
            world.reset(loop.q)
            for key in set(world.obstacle_keys) - set(scene.obstacle_set()):
                world.remove_obstacle(key)
            if scene.obstacles:  # moved in place (a numpy write), not made again every step
                now = list(scene.obstacles)
                centres, radii = [scene.obstacles[k][0] for k in now], [scene.obstacles[k][1] for k in now]
                assert not world.upsert_obstacles(now, centres, radii)  # no obstacle refused
            for key, shape in scene.shapes.items():
                half = (0.5 * shape.size[0], 0.5 * shape.size[1], 0.5 * shape.size[2])
                world.upsert_shape(key, shape.kind, shape.centre, shape.orientation, half)
            for key, d in world.obstacle_distances().items():
                closest[key] = min(closest.get(key, math.inf), d)
            if hit(name, closest, every):
                break
    session.close()
    assert loop.refused == 0
    return closest


def test_the_obstacle_scenarios() -> None:
    assert set(OBSTACLE_SCENARIOS) == {
        "lwr_s3_obstacles",
        "lwr_s4_unexpected",
        "lwr_s5_push",
        "baxter_s1_bottle_side",
        "baxter_s2_cup_side",
        "baxter_s4_between_arms",
        "lwr_s6_trap",
        "lwr_person",
    }


@pytest.mark.slow
@pytest.mark.parametrize("name", OBSTACLE_SCENARIOS + [f"random_{s}" for s in RANDOM_SEEDS])
def test_without_avoidance_the_obstacles_hit_the_arm(name: str) -> None:
    closest = counterfactual(name)
    print(
        f"{name}: avoidance off, closest approach per obstacle [mm]: "
        + ", ".join(f"{k}: {1000 * d:+.1f}" for k, d in sorted(closest.items(), key=str))
    )
    # Every sphere of these streams comes into a link; else the person's arm (one of its spheres
    # or cylinders) does.
    deepest = max(closest.values()) if every_obstacle_hits(name) else min(closest.values())
    assert deepest < -HIT_DEPTH.get(name, 0.02), closest


@pytest.mark.parametrize("name", [*NAMES, *(f"random_{s}" for s in RANDOM_SEEDS)])
def test_obstacles_move_slower_than_a_hand(name: str) -> None:
    sc = scenario(name)
    dt = 0.01
    fastest = 0.0
    for t in np.arange(0.0, sc.duration - dt, dt):
        a, b = sc.scene(float(t)).obstacles, sc.scene(float(t + dt)).obstacles
        for key in set(a) & set(b):
            fastest = max(fastest, float(np.linalg.norm(np.subtract(b[key][0], a[key][0]))) / dt)
    assert fastest <= MAX_OBSTACLE_SPEED, f"{name}: an obstacle moves at {fastest:.2f} m/s"


def test_scenarios_are_registered_and_pure() -> None:
    for robot, build in BUILDERS.items():
        built = build(load_robot(robot), 0)
        assert {n for n, r in NAMES.items() if r == robot} == set(built)
        for name, sc in built.items():
            assert sc.name == name and sc.robot == robot
            again = load_scenario(name)
            for t in (0.0, 1.7, sc.duration / 2, sc.duration - 0.01):
                assert again.scene(t) == sc.scene(t)  # a pure function of (robot, seed, t)
    assert random_obstacles(1).scene(3.3) == random_obstacles(1).scene(3.3)
    assert random_obstacles(1).scene(3.3) != random_obstacles(2).scene(3.3)


BAGS = Path(__file__).resolve().parents[2] / "bags"
# The generic scenarios shipped as bags too (bags/iiwa_unexpected): recorded the same way.
SHIPPED_GENERIC = sorted(b.name for b in BAGS.iterdir() if b.name not in NAMES and robot_of(b.name))


@pytest.mark.parametrize("name", [*NAMES, *SHIPPED_GENERIC])
def test_the_shipped_bag_holds_the_scenario(name: str) -> None:
    """Each paper scenario is shipped in bags/, recorded from today's scenario function (and so
    is each generic one that has a bag)."""
    from reldist_ros.bag.reader import read_messages
    from reldist_ros.nodes.inputs import header_stamp_ns, markers_stamp_ns, markers_to_updates

    bag = share_dir() / "bags" / name
    assert (bag / "metadata.yaml").is_file(), f"{bag} is missing: bash scripts/make_bags.sh {name}"
    sc = load_scenario(name)
    spec = load_robot(sc.robot)
    checked = 0
    topics = [f"/{t.topic}" for t in spec.targets] + ["/obstacles"]
    for k, (topic, _, _, msg) in enumerate(read_messages(bag, topics)):
        if k % 25:
            continue
        if topic == "/obstacles":
            t = markers_stamp_ns(msg) * 1e-9
            expected, shapes = sc.scene(t).obstacles, sc.scene(t).shapes
            updates, errors = markers_to_updates(msg, "world")
            assert not errors
            for u in updates:
                if u.action == "upsert" and u.shape != "sphere":  # a cylinder of lwr_person's person
                    s = shapes[u.key]
                    assert u.shape == s.kind, (t, u.key)
                    np.testing.assert_allclose(u.centre, s.centre, atol=1e-9)
                    np.testing.assert_allclose(u.size, s.size, atol=1e-9)
                    np.testing.assert_allclose(
                        quaternion_matrix(u.orientation), quaternion_matrix(s.orientation), atol=1e-9
                    )
                    checked += 1
                elif u.action == "upsert":
                    assert u.key in expected, (t, u.key)
                    np.testing.assert_allclose(u.centre, expected[u.key][0], atol=1e-9)
                    assert u.radius == pytest.approx(expected[u.key][1])
                    checked += 1
        else:
            t = header_stamp_ns(msg) * 1e-9
            p = msg.pose.position
            np.testing.assert_allclose([p.x, p.y, p.z], sc.scene(t).targets["target"][0], atol=1e-9)
            checked += 1
    assert checked > 20


def test_random_streams_go_through_the_arm_for_any_seed() -> None:
    """Every seed gives a stream whose spheres come into a link at home at their turn."""
    from reldist_ros.scenarios import RANDOM_HIT_DEPTH, RANDOM_SPHERES

    model = RobotModel(load_robot("lwr"))
    state = model.compute(np.asarray(model.home, dtype=float))
    collision = model.radii > 0
    centres, radii = state.positions[collision], model.radii[collision]
    for seed in range(1, 21):
        sc = random_obstacles(seed)
        waypoints = np.array(
            [
                [sc.scene(float(t)).obstacles[("wander", k)][0] for k in range(RANDOM_SPHERES)]
                for t in range(11)
            ]
        )  # (11, 3, 3): at each whole second
        steps = np.linalg.norm(np.diff(waypoints, axis=0), axis=2)
        assert steps[0].max() <= 0.5 and steps[1:].max() <= 0.32, seed
        for t in range(1, 11):
            for k in range(RANDOM_SPHERES):
                depth = radii + 0.05 - np.linalg.norm(centres - waypoints[t, k], axis=1)
                if (t + k) % RANDOM_SPHERES == 0:  # its turn: RANDOM_HIT_DEPTH into a link's sphere
                    assert depth.max() >= RANDOM_HIT_DEPTH - 1e-9, (seed, t, k)
                else:  # a free point, clear of the arm
                    assert depth.max() < -0.1, (seed, t, k)


MAX_BAG_BYTES = 1_000_000  # every shipped input bag (lwr_s6_trap's was 5 MB: 825 copies of one patch)
# Recorded sensor streams, raw frames by nature (issue 20: 3 s of 640x480 depth at 30 Hz).
SENSOR_BAG_BYTES = {"lwr_s2_camera": 10_000_000}


def test_every_shipped_bag_is_under_a_megabyte() -> None:
    """Input bags (targets and obstacles) under 1 MB; a recorded sensor stream under its own limit."""
    bags = Path(__file__).resolve().parents[2] / "bags"
    folders = [b for b in bags.iterdir() if b.is_dir()]
    sizes = {b.name: sum(f.stat().st_size for f in b.rglob("*") if f.is_file()) for b in folders}
    assert set(sizes) >= set(NAMES)
    big = {name: size for name, size in sizes.items() if size >= SENSOR_BAG_BYTES.get(name, MAX_BAG_BYTES)}
    assert not big, f"bags over their limit: {big} (bash scripts/make_bags.sh NAME re-records one)"


def test_an_unchanged_obstacle_set_is_sent_on_change_then_once_a_second() -> None:
    """obstacles_due at 50 Hz ticks: a moving set every tick; one that stands still once more
    (its first message at rest), then once per STATIC_REFRESH; a change at once again."""
    a = {("o", 0): ((0.0, 0.0, 0.0), 0.1)}
    b = {("o", 0): ((0.0, 0.0, 0.01), 0.1)}
    sets = [a, b, a, b] + [a] * 100 + [b]  # moving, then still for 2 s, then moved
    sent, previous, before, last = [], None, False, -math.inf
    for k, obstacles in enumerate(sets):
        t = 0.02 * k
        due = obstacles_due(obstacles, previous, before, t - last)
        before, previous = obstacles != previous, obstacles
        if due:
            sent.append(k)
            last = t
    assert sent == [0, 1, 2, 3, 4, 5, 55, 104]  # 5: the first at rest; 55: a second later
