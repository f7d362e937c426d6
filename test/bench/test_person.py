"""The tracked person of lwr_person (reldist_ros/scenarios/person.py): its body and its run.

The body: 16 cylinders with stable ids, whose lengths never change, posed as the segments'
end points say (the marker's z axis along the segment, its centre between the ends); absent
before the person enters and after it leaves; a pure function of t. The threat: at the hold
the hand is inside the arm at home by PyBullet's own geometry (a real GEOM_CYLINDER against the
URDF's links), and only the reaching hand and forearm come near the arm at home, slower than a
hand may (MAX_OBSTACLE_SPEED), never at what cannot move (the base and link 1) or the pen held
on its target. The run, in the ideal loop (bench/core_run.py, every 2 ms, PyBullet clearance
every step, the cylinders given to the session at 50 Hz as the scenario node sends them):
with the robot's parameter file and law ``qp`` (the shipped default) no sample collides and the
tip stays within 5 mm of its target while the person reaches (issue 20). The counterfactual
(avoidance ``none`` collides) is test_scenarios.py's, which covers every obstacle scenario.
"""

from __future__ import annotations

from functools import cache

import numpy as np
import pytest

from reldist_ros.core.config import load_robot, quaternion_matrix
from reldist_ros.core.shapes import CYLINDER, signed_distance
from reldist_ros.scenarios import Home, load_scenario
from reldist_ros.scenarios import person as P  # noqa: N812

MAX_OBSTACLE_SPEED = 1.0  # [m/s] test_scenarios.py's: what comes near the arm moves slower
NEAR = 0.15  # [m] a segment this close to a collision sphere at home "comes near"
TIP_DURING_M = 5e-3  # [m] the target for the tip while the person reaches
TIMES = np.arange(0.0, P.DURATION, 0.01)


def person_keys() -> set[tuple[str, int]]:
    return {(P.PERSON_NS, i) for i in range(len(P.SEGMENTS))}


def test_the_person_is_16_cylinders_with_stable_ids_and_lengths() -> None:
    sc = load_scenario("lwr_person")
    again = load_scenario("lwr_person")
    lengths: dict[object, set[float]] = {}
    for t in TIMES[::5]:
        scene = sc.scene(float(t))
        assert scene == again.scene(float(t))  # a pure function of t
        assert not scene.obstacles
        if not P.present(float(t)):
            assert not scene.shapes, t
            continue
        assert set(scene.shapes) == person_keys(), t
        for key, s in scene.shapes.items():
            assert s.kind == "cylinder" and s.size[0] == s.size[1] > 0
            lengths.setdefault(key, set()).add(round(s.size[2], 9))
    assert len(P.SEGMENTS) == 16
    assert all(len(v) == 1 for v in lengths.values()), lengths  # no segment stretches
    height = max(b[2] for a, b in P.body(P.person_pose(3.9)).values()) - P.FLOOR
    assert height == pytest.approx(1.75, abs=0.01)  # standing: head top 1.75 m above the floor


def test_each_marker_lies_along_its_segment() -> None:
    """The marker's z axis runs along the segment and its centre is the segment's middle."""
    for t in (2.2, 5.0, 8.5, 14.0, 16.3):
        pose = P.person_pose(t)
        ends, shapes = P.body(pose), P.cylinders(pose)
        for i, seg in enumerate(P.SEGMENTS):
            a, b = ends[seg.name]
            s = shapes[(P.PERSON_NS, i)]
            z = quaternion_matrix(s.orientation)[:, 2]
            np.testing.assert_allclose(z, (b - a) / np.linalg.norm(b - a), atol=1e-9)
            np.testing.assert_allclose(s.centre, 0.5 * (a + b), atol=1e-12)
            assert s.size[0] == pytest.approx(2.0 * seg.radius)


def test_the_reaching_wrist_gets_where_it_is_sent() -> None:
    """Two-bone IK: the wrist is at READY and REACH when the timeline says so."""
    for t, wrist in ((P.T_PUSH, P.READY), (P.T_HOLD + 0.5, P.REACH), (P.T_BACK, P.REACH)):
        np.testing.assert_allclose(P.body(P.person_pose(t))["forearm_r"][1], wrist, atol=1e-9)


def _segment_distances(home: Home, t: float) -> tuple[dict[str, float], dict[str, str]]:
    """Per segment: its smallest surface distance [m] to the arm's collision spheres at home, and which."""
    names = [n for n, r in home.radii.items() if r > 0]
    points = np.array([home[n] for n in names])
    radii = np.array([home.radii[n] for n in names])
    out, nearest = {}, {}
    for i, s in enumerate(P.cylinders(P.person_pose(t)).values()):
        half = np.array([[0.5 * s.size[0], 0.5 * s.size[0], 0.5 * s.size[2]]])
        rot = quaternion_matrix(s.orientation)[None]
        sd, _ = signed_distance(points, np.array([CYLINDER]), np.array([s.centre]), rot, half)
        d = sd[:, 0] - radii
        out[P.SEGMENTS[i].name] = float(d.min())
        nearest[P.SEGMENTS[i].name] = names[int(d.argmin())]
    return out, nearest


def test_only_the_reaching_arm_comes_near_and_slower_than_a_hand() -> None:
    """Every segment that comes near the arm at home can be escaped: the right hand and
    forearm only, at most MAX_OBSTACLE_SPEED, never at the base, link 1 or the pen."""
    home = Home(load_robot("lwr"))
    unmovable = {"base_0", "base_1", "link1_0", "link1_1", "shoulder", "pen_0", "pen_1", "flange", "wrist"}
    came: set[str] = set()
    fastest = 0.0
    for t in TIMES[(TIMES >= P.T_APPEAR) & (TIMES < P.T_GONE - 0.01)]:
        d, nearest = _segment_distances(home, float(t))
        a, b = P.body(P.person_pose(float(t))), P.body(P.person_pose(float(t) + 0.01))
        for name, dist in d.items():
            if dist < NEAR:
                came.add(name)
                assert nearest[name] not in unmovable or dist > 0.1, (t, name, nearest[name], dist)
                step = max(np.linalg.norm(b[name][0] - a[name][0]), np.linalg.norm(b[name][1] - a[name][1]))
                fastest = max(fastest, float(step) / 0.01)
    print(
        f"lwr_person: segments within {NEAR} m of the arm at home: {sorted(came)}, {fastest:.2f} m/s at most"
    )
    assert came == {"hand_r", "forearm_r"}
    assert fastest <= MAX_OBSTACLE_SPEED


def test_at_the_hold_the_hand_is_inside_the_arm_at_home() -> None:
    """PyBullet's own geometry (GEOM_CYLINDER bodies, the URDF's links): the reach threatens."""
    from reldist_ros.sim.world import World

    spec = load_robot("lwr")
    with World.from_spec(spec) as world:
        world.reset(spec.home)
        for key, s in load_scenario("lwr_person").scene(P.T_HOLD + 1.0).shapes.items():
            half = (0.5 * s.size[0], 0.5 * s.size[0], 0.5 * s.size[2])
            world.upsert_shape(key, "cylinder", s.centre, s.orientation, half)
        d = world.obstacle_distances(max_distance=2.0)
        hand = d[(P.PERSON_NS, P.SEGMENT_IDS["hand_r"])]
        print(f"lwr_person at the hold, arm at home: hand {hand * 1e3:+.1f} mm (PyBullet)")
        assert hand < -0.03
        assert world.clearance(max_distance=2.0) == pytest.approx(min(d.values()))


@cache
def qp_run():  # type: ignore[no-untyped-def]
    """lwr_person in the ideal loop, law qp (the default), the cylinders at 50 Hz."""
    from reldist_ros.bench.core_run import run_core
    from reldist_ros.bench.robot import Robot
    from reldist_ros.bench.schedule import Case, linear_path

    sc = load_scenario("lwr_person")
    target = sc.scene(0.0).targets["target"][0]
    still = linear_path([0.0], [target])
    case = Case("lwr", "person", 1.0, 0, sc.duration, (), still, P.T_APPEAR, P.T_GONE, "link4_0")
    robot = Robot("lwr")
    return run_core(robot, case, "qp", shapes=lambda t: sc.scene(t).shapes, shape_every=10)


@pytest.mark.slow
def test_the_shipped_session_keeps_clear_of_the_person_and_the_tip_on_its_target() -> None:
    trace = qp_run()
    during = (trace.t >= P.T_RAISE) & (trace.t < P.T_DOWN)
    after = trace.t >= P.T_DOWN + 1.0
    print(
        f"lwr_person, ideal loop, qp: min clearance {trace.clearance.min() * 1e3:.1f} mm, "
        f"{int((trace.clearance < 0).sum())} collision samples, tip during mean "
        f"{trace.tip_error[during].mean() * 1e3:.3f} / max {trace.tip_error[during].max() * 1e3:.2f} mm, "
        f"after max {trace.tip_error[after].max() * 1e3:.3f} mm"
    )
    assert trace.violations == 0
    assert trace.clearance.min() > 0.0
    assert trace.tip_error[during].max() <= TIP_DURING_M
    assert trace.tip_error[after].max() <= 1e-3
