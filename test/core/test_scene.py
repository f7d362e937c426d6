"""Static scenes (core/scene.py): config/scenes/lwr_table.yaml, the LWR's welding table.

The scene loads (by name and by path; bad files are refused naming what is wrong), does not
touch the arm at home, and lwr_s2_moving runs in the ideal loop with the table in place
without touching it (PyBullet's clearance to the table's real boxes and cylinders). A target
pushed below the table top keeps the pen above it; the counterfactual, avoidance ``none``,
puts the pen through the table.
"""

from __future__ import annotations

from functools import cache
from pathlib import Path

import numpy as np
import pytest
from scenario_loop import DT_NS, drive

from reldist_ros.bench.loop import IdealLoop
from reldist_ros.core.config import load_robot, quaternion_matrix
from reldist_ros.core.exceptions import ConfigError
from reldist_ros.core.obstacles import ObstacleUpdate
from reldist_ros.core.scene import load_scene, scene_path
from reldist_ros.core.session import Session
from reldist_ros.scenarios import load_scenario
from reldist_ros.sim.world import World

DOWN = quaternion_matrix((1.0, 0.0, 0.0, 0.0))  # the LWR's pen pointing down
TOP = 0.21  # [m] the table top's height in lwr_table.yaml
MEASURE_EVERY = 10  # PyBullet clearance every 20 ms


@pytest.fixture(scope="module")
def lwr():
    return load_robot("lwr")


def test_the_table_scene_loads_by_name_and_by_path() -> None:
    table = load_scene("lwr_table")
    assert [o.kind for o in table] == ["box"] + ["cylinder"] * 4
    top = table[0]
    assert top.position[2] + top.half[2] == pytest.approx(TOP)
    assert load_scene(str(scene_path("lwr_table"))) == table
    assert load_scene("") == ()


@pytest.mark.parametrize(
    ("text", "says"),
    [
        ("obstacles: [{type: cone, position: [0, 0, 0], size: [1, 1, 1]}]", "type 'cone'"),
        ("obstacles: [{type: box, position: [0, 0], size: [1, 1, 1]}]", "position"),
        ("obstacles: [{type: box, position: [0, 0, 0], size: [1, -1, 1]}]", "size"),
        ("obstacles: [{type: cylinder, position: [0, 0, 0], size: [0.1, 0.2, 1]}]", "diameter"),
        ("obstacles: [{type: sphere, position: [0, 0, 0]}]", "radius"),
        ("obstacles: [{type: box, position: [0, 0, 0], size: [1, 1, 1], orientation: [0, 0, 0, 2]}]", "unit"),
        ("obstacles: [{type: box, position: [0, 0, 0], size: [1, 1, 1], colour: red}]", "unknown keys"),
        ("frame: world", "obstacles"),
    ],
)
def test_a_bad_scene_file_is_refused_naming_what_is_wrong(tmp_path: Path, text: str, says: str) -> None:
    path = tmp_path / "bad.yaml"
    path.write_text(text)
    with pytest.raises(ConfigError, match=says):
        load_scene(str(path))
    with pytest.raises(ConfigError, match="unknown scene"):
        load_scene("no_such_scene")


def test_the_table_does_not_touch_the_arm_at_home(lwr) -> None:
    s = Session(lwr, {"scene": "lwr_table"})
    state = s.model.compute(s.model.home)
    clearance = s.space.clearance(state)
    assert 0.03 < clearance < 0.04  # the pen's last sphere, 3.55 cm above the top
    ev = s.space.evaluate(state)  # the table is in influence, but no obstacle came (posture return)
    assert ev.obstacle.size == ev.static_rows > 0
    with World.from_spec(lwr) as world:
        world.add_scene(s.scene)
        world.reset(s.model.home)
        assert world.clearance() > 0.03
    # A DELETEALL of the markers leaves the scene; it never expires.
    s.apply_obstacles([ObstacleUpdate("clear")], 0, 0)
    s.expire(10**12)
    assert len(s.space.shapes) == 5


def pybullet_clearance(spec, scene, qs: np.ndarray) -> float:
    """PyBullet's smallest clearance [m] of the configurations ``qs`` to the scene."""
    with World.from_spec(spec) as world:
        world.add_scene(scene)
        best = np.inf
        for q in qs:
            world.reset(q)
            best = min(best, world.clearance(max_distance=1.0))
    return float(best)


@pytest.mark.slow
def test_lwr_s2_runs_with_the_table_without_touching_it(lwr) -> None:
    sc = load_scenario("lwr_s2_moving")
    s = Session(lwr, {"recovery": "off", "scene": "lwr_table"})
    run = drive(s, sc, 8.0)
    bare = drive(Session(lwr, {"recovery": "off"}), sc, 8.0)
    assert run["clearance"].min() > 0.02  # the sphere model: never inside the safety distance
    assert pybullet_clearance(lwr, s.scene, run["q"][::MEASURE_EVERY]) > 0.0
    k = round(1.0 / (DT_NS * 1e-9))  # after the first second (onto the seam)
    assert run["tip"][k:].mean() < bare["tip"][k:].mean() + 1e-3  # the table costs the pen < 1 mm


@cache
def _below(avoidance: str) -> tuple[np.ndarray, float]:
    """(configurations, the pen tip's lowest height [m]) with the target 10 cm under the home tip."""
    s = Session(
        load_robot("lwr"),
        {"avoidance": avoidance, "scene": "lwr_table", "initial_target": "wait", "recovery": "off"},
    )
    tip0 = s.model.compute(s.model.home).positions[s.model.point_index("pen_tip")]
    target = tip0 - [0.0, 0.0, 0.10]  # 6 cm below the table top
    loop = IdealLoop(s, s.model, s.model.home.copy(), DT_NS * 1e-9)
    qs, lowest = [], np.inf

    def inputs(k: int, _: float, t: int) -> None:
        s.set_target("target", target, DOWN, t, t)

    for _ in loop.run(range(1000), inputs):
        qs.append(loop.q.copy())
        lowest = min(lowest, float(s.model.compute(loop.q).positions[s.model.point_index("pen_tip")][2]))
    s.close()
    assert loop.refused == 0
    return np.array(qs), lowest


@pytest.mark.slow
def test_a_target_below_the_table_top_keeps_the_pen_above_it(lwr) -> None:
    qs, lowest = _below("qp")
    assert lowest > TOP
    assert pybullet_clearance(lwr, load_scene("lwr_table"), qs[::MEASURE_EVERY]) > 0.0


@pytest.mark.slow
def test_counterfactual_without_avoidance_the_pen_goes_through_the_table(lwr) -> None:
    qs, lowest = _below("none")
    assert lowest < TOP - 0.05
    assert pybullet_clearance(lwr, load_scene("lwr_table"), qs[::MEASURE_EVERY]) < -0.02
