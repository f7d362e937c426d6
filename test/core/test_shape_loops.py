"""Boxes and cylinders in the closed loop: the shipped Session in the ideal loop (bench/loop.py).

A box, then a cylinder, is pushed into the LWR's forearm as CUBE / CYLINDER markers would
bring it; the clearance is PyBullet's own (World.clearance, a real GEOM_BOX / GEOM_CYLINDER
body against the robot's collision geometry), independent of the controller's distances.
With avoidance ``qp`` the arm stays clear; the counterfactual, avoidance ``none``, collides.
"""

from __future__ import annotations

import numpy as np
import pytest

from reldist_ros.bench.loop import IdealLoop
from reldist_ros.core.config import load_robot
from reldist_ros.core.obstacles import ObstacleUpdate
from reldist_ros.core.session import Session
from reldist_ros.core.shapes import KIND_NAMES, half_extents
from reldist_ros.sim.world import World

DT_NS = 2_000_000
SPEED = 0.25  # [m/s] the shape's approach
MEASURE_EVERY = 5  # PyBullet clearance every 10 ms
# A quarter turn about x: the cylinder lies along y (pushed along its axis would be a box's case).
TURN = (np.sin(np.pi / 4), 0.0, 0.0, np.cos(np.pi / 4))
SHAPES = {
    "box": ((0.12, 0.12, 0.12), (0.0, 0.0, 0.0, 1.0)),
    "cylinder": ((0.12, 0.12, 0.2), (0.0, 0.0, 0.0, 1.0)),  # upright, pushed at from the side
}


@pytest.fixture(scope="module")
def lwr():
    return load_robot("lwr")


def push(spec, shape: str, avoidance: str, scene: str = "") -> tuple[float, float]:
    """(PyBullet's smallest clearance [m], the largest tip error [m]) of a push at the forearm.

    The shape comes along -y at SPEED from 45 cm away to where its near face passes through
    the forearm's axis at home, stays 1 s, and the pen holds its target.
    """
    s = Session(spec, {"initial_target": "current", "avoidance": avoidance, "scene": scene})
    size, quat = SHAPES[shape]
    half = half_extents(KIND_NAMES[shape], size)
    forearm = s.model.compute(s.model.home).positions[s.model.point_index("link4_0")]
    end = forearm + [0.0, half[0], 0.0]  # the near face on the forearm's axis
    start = end + [0.0, 0.45, 0.0]
    t_end = 0.45 / SPEED
    steps = round((t_end + 1.0) / (DT_NS * 1e-9))
    world = World.from_spec(spec)
    key = ("hand", 0)

    def centre_at(t: float) -> np.ndarray:
        return start + (end - start) * min(t / t_end, 1.0)

    def inputs(k: int, t: float, t_ns: int) -> None:
        c = centre_at(t)
        u = ObstacleUpdate("upsert", key, tuple(c), 0.0, 0.0, shape=shape, orientation=quat, size=size)
        assert not s.apply_obstacles([u], t_ns, t_ns)

    loop = IdealLoop(s, s.model, s.model.home.copy(), DT_NS * 1e-9)
    clearance, tip = np.inf, 0.0
    try:
        for step in loop.run(range(steps), inputs):
            assert step.command is not None and np.all(np.isfinite(step.command.position))
            if step.k % MEASURE_EVERY == 0 or step.k == steps - 1:
                world.upsert_shape(key, shape, centre_at(step.t), quat, half)
                world.reset(loop.q)
                clearance = min(clearance, world.clearance(max_distance=1.0))
            tip = max(tip, float(s.status().values["goal_error_m"]))
    finally:
        world.close()
        s.close()
    assert loop.refused == 0
    return clearance, tip


@pytest.mark.slow
@pytest.mark.parametrize("shape", ["box", "cylinder"])
def test_a_shape_pushed_into_the_forearm_is_kept_clear(lwr, shape: str) -> None:
    clearance, _ = push(lwr, shape, "qp")
    assert clearance > 0.0, f"{shape}: PyBullet clearance {clearance * 1e3:.1f} mm"


@pytest.mark.slow
@pytest.mark.parametrize("shape", ["box", "cylinder"])
def test_counterfactual_without_avoidance_the_shape_collides(lwr, shape: str) -> None:
    clearance, _ = push(lwr, shape, "none")
    assert clearance < -0.02, f"{shape}: PyBullet clearance {clearance * 1e3:.1f} mm"


def test_the_sim_world_measures_boxes_and_cylinders_with_pybullet(lwr) -> None:
    """World.upsert_shape makes real PyBullet bodies: moved, turned, resized, cleared (a scene's stays)."""
    with World.from_spec(lwr) as world:
        world.reset(lwr.home)
        world.upsert_shape("b", "box", (0.55, 0.0, 0.15), (0, 0, 0, 1), (0.1, 0.1, 0.05))
        d_box = world.clearance()
        assert 0.0 < d_box < 0.1  # the pen tip at z = 0.25, the box top at 0.20
        world.upsert_shape("b", "box", (0.55, 0.0, 0.10), (0, 0, 0, 1), (0.1, 0.1, 0.05))
        assert world.clearance() == pytest.approx(d_box + 0.05, abs=2e-3)  # moved down 5 cm
        world.upsert_shape("b", "box", (0.55, 0.0, 0.10), TURN, (0.1, 0.05, 0.1))  # turned: top at 0.15
        assert world.clearance() == pytest.approx(d_box + 0.05, abs=2e-3)
        world.upsert_shape("c", "cylinder", (0.55, 0.0, 0.2), (0, 0, 0, 1), (0.05, 0.05, 0.1))
        assert world.clearance() < 0.0  # the pen is inside the cylinder
        world.remove_obstacle("c")
        world.clear_obstacles()
        assert world.obstacle_keys == ()
        world.upsert_shape("t", "box", (0.55, 0.0, 0.15), (0, 0, 0, 1), (0.1, 0.1, 0.05), static=True)
        world.clear_obstacles()
        assert world.obstacle_keys == ("t",)


def test_a_shape_resized_by_round_off_keeps_its_body_and_a_real_resize_makes_a_new_one(lwr) -> None:
    """A cylinder whose length varies in its last bits (computed from two moving ends, as the
    tracked person's limbs are) is moved, not made again (a PyBullet body costs 0.7 ms); 1 mm
    longer is a new body of the new size."""
    from reldist_ros.sim.spheres import SAME_SIZE

    with World.from_spec(lwr) as world:
        world.reset(lwr.home)
        made: list[object] = []
        create = world._obstacles._create
        world._obstacles._create = lambda key, *a, **k: (made.append(key), create(key, *a, **k))  # type: ignore[method-assign]
        place = ("c", "cylinder", (0.55, 0.0, 0.19), (0, 0, 0, 1))
        world.upsert_shape(*place, (0.05, 0.05, 0.02))  # the pen tip at z = 0.25: the top at 0.21
        d0 = world.clearance()
        for length in (0.02 + 1e-15, 0.02 + 0.5 * SAME_SIZE, 0.02):
            world.upsert_shape(*place, (0.05, 0.05, length))
        assert made == ["c"]
        assert world.clearance() == pytest.approx(d0, abs=1e-9)
        world.upsert_shape(*place, (0.05, 0.05, 0.021))
        assert made == ["c", "c"]
        assert world.clearance() == pytest.approx(d0 - 1e-3, abs=1e-4)  # its top 1 mm higher


def test_the_bench_clearance_meter_bounds_and_measures_shapes() -> None:
    """ClearanceMeter with shapes: PyBullet's value where the bound is near, never above it."""
    from reldist_ros.bench.clearance import CLEARANCE_CAP, ClearanceMeter
    from reldist_ros.bench.robot import Robot
    from reldist_ros.core.shapes import BOX, ShapeSet

    robot = Robot("lwr")
    q = robot.model.home
    positions = robot.model.compute(q).positions
    shapes = ShapeSet()
    half = np.array([0.1, 0.1, 0.05])
    none = np.zeros((0, 3)), np.zeros(0)
    for z, exact in ((0.12, True), (0.12, False), (-0.5, False)):
        shapes.upsert("b", BOX, (0.55, 0.0, z), np.eye(3), half, 1.0)
        robot.world.upsert_shape("b", "box", (0.55, 0.0, z), (0, 0, 0, 1), half)
        meter = ClearanceMeter(robot, {}, exact=exact)
        value = meter.sample(0, q, positions, *none, shapes=shapes)
        robot.world.reset(q)
        truth = robot.world.clearance(max_distance=CLEARANCE_CAP)
        assert value <= truth + 1e-9
        if z > 0:  # near: measured by PyBullet (the first sample of a meter)
            assert value == pytest.approx(truth) and 0.0 < truth < 0.1
    robot.world.remove_obstacle("b")
