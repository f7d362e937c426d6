"""The Session without DDS: inputs at their stamps, trackers, expiry, staleness, idle arm, retargeting.

The "robot" is perfect (its next state is the commanded position) unless a test says otherwise;
the independent safety measure is PyBullet's own closest points (World.clearance).
"""

from __future__ import annotations

import dataclasses
import itertools

import numpy as np
import pytest

from reldist_ros.bench.loop import IdealLoop
from reldist_ros.core.command import Mode
from reldist_ros.core.config import load_robot, quaternion_matrix
from reldist_ros.core.exceptions import InvalidInput, InvalidParameter
from reldist_ros.core.obstacles import ObstacleTracker, ObstacleUpdate
from reldist_ros.core.params import CONTROLLER
from reldist_ros.core.session import Session
from reldist_ros.core.targets import EXTRAPOLATE_NS, TARGET_STILL_NS, TargetTracker
from reldist_ros.sim.world import World

PERIOD_NS = 2_000_000
DOWN = quaternion_matrix((1.0, 0.0, 0.0, 0.0))  # the LWR's pen pointing down


@pytest.fixture(scope="module")
def lwr():
    return load_robot("lwr")


def run(session: Session, steps: int, t0: int = 0, inputs=None) -> tuple[list, np.ndarray]:
    """Drive ``session`` for ``steps`` periods from sim time t0; ``inputs(i, t)`` may offer inputs."""
    q = session.q if session.q is not None else session.model.home.copy()
    loop = IdealLoop(session, session.model, q, PERIOD_NS * 1e-9, t0_ns=t0)
    feed = None if inputs is None else (lambda i, _, t: inputs(i, t))
    commands = [step.command for step in loop.run(range(steps), feed)]
    return commands, loop.q


def test_inputs_act_at_their_stamps_whatever_the_arrival_order(lwr) -> None:
    """Lock-step determinism: the same inputs, offered early or just in time, give the same commands."""
    rng = np.random.default_rng(3)
    stamps = sorted(rng.choice(np.arange(1, 300), 20, replace=False) * PERIOD_NS)
    targets = {int(s): np.array([0.55, 0.0, 0.25]) + rng.uniform(-0.03, 0.03, 3) for s in stamps}
    obstacles = {int(s): (0.35 + rng.uniform(-0.05, 0.05), 0.2, 0.6) for s in stamps[::3]}

    def session_with(lead_steps: int):
        s = Session(lwr, {"initial_target": "wait"}, inputs_at_stamps=True)

        def inputs(i: int, t: int) -> None:
            if i == 0:
                s.offer(0, lambda: s.set_target("target", targets[stamps[0]], DOWN, 0, 0))
            # Offer every input lead_steps periods before its stamp (0 = when the state comes).
            for stamp, p in targets.items():
                if max(stamp - lead_steps * PERIOD_NS, 0) == t:
                    s.offer(stamp, lambda p=p, stamp=stamp: s.set_target("target", p, DOWN, stamp, t))
            for stamp, c in obstacles.items():
                if max(stamp - lead_steps * PERIOD_NS, 0) == t:
                    u = [ObstacleUpdate("upsert", ("o", 0), c, 0.06)]
                    s.offer(stamp, lambda u=u, stamp=stamp: s.apply_obstacles(u, stamp, t))

        return run(s, 350, inputs=inputs)[0]

    a, b = session_with(0), session_with(25)
    assert len(a) == len(b) == 350
    for ca, cb in zip(a, b, strict=True):
        assert (ca is None) == (cb is None)
        if ca is not None:
            np.testing.assert_array_equal(ca.position, cb.position)


def test_obstacle_velocities_come_from_header_stamps_not_arrival(lwr) -> None:
    s = Session(lwr, {"initial_target": "current"})
    key = ("hand", 0)
    arrivals = [10_000_000, 31_000_000, 49_000_000]  # jittered receipt times
    for i, now in enumerate(arrivals):
        stamp = (i + 1) * 20_000_000  # 50 Hz stamps
        s.apply_obstacles([ObstacleUpdate("upsert", key, (0.5, 0.2 - 0.01 * i, 0.6), 0.05)], stamp, now)
    v = np.array(s.space.obstacles.get(key).velocity)
    np.testing.assert_allclose(v, [0.0, -0.5, 0.0], atol=1e-12)  # 1 cm per 20 ms


def test_obstacle_tracker_velocities_repeats_jumps_and_expiry() -> None:
    tr = ObstacleTracker(timeout_s=1.0)
    k = ("a", 1)
    v = tr.observe([k], [[0.0, 0.0, 0.0]], [0.0], 100_000_000, 100_000_000)
    np.testing.assert_array_equal(v, 0.0)  # first sight: no velocity
    v = tr.observe([k], [[0.01, 0.0, 0.0]], [0.0], 110_000_000, 111_000_000)
    np.testing.assert_allclose(v, [[1.0, 0.0, 0.0]])
    again = tr.observe([k], [[0.01, 0.0, 0.0]], [0.0], 110_000_000, 130_000_000)  # the same instant again
    np.testing.assert_allclose(again, v)
    jump = tr.observe([k], [[5.0, 0.0, 0.0]], [0.0], 120_000_000, 140_000_000)  # 500 m/s: re-placed
    np.testing.assert_array_equal(jump, 0.0)
    tr.observe([("b", 0)], [[1.0, 1.0, 1.0]], [0.2], 0, 140_000_000)  # lifetime 0.2 s, unstamped
    assert tr.expired(300_000_000) == ([], False)
    assert tr.expired(400_000_000) == ([("b", 0)], False)  # its lifetime passed
    assert tr.expired(1_100_000_000) == ([], False)
    assert tr.expired(1_200_000_000) == ([k], False)  # 1 s without a refresh
    tr.observe_cloud([3, 1], [[0, 0, 0], [1, 0, 0]], 1_000_000_000, 1_200_000_000)
    cv = tr.observe_cloud([1, 3, 7], [[1, 0.02, 0], [0, 0, 0], [2, 2, 2]], 1_020_000_000, 1_220_000_000)
    np.testing.assert_allclose(cv, [[0, 1.0, 0], [0, 0, 0], [0, 0, 0]])
    assert tr.expired(2_300_000_000) == ([], True)
    tr.set_timeout(0.0)
    tr.observe([k], [[0.0, 0.0, 0.0]], [0.0], 0, 0)
    assert tr.expired(10**15) == ([], False)  # timeout 0: never


def test_a_restarted_clock_restarts_the_obstacle_ages() -> None:
    tr = ObstacleTracker(timeout_s=1.0)
    tr.observe([("a", 0)], [[0, 0, 0]], [0.0], 0, 50_000_000_000)
    assert tr.expired(0) == ([], False)  # the clock went back to 0: aged from now
    assert tr.expired(900_000_000) == ([], False)
    assert tr.expired(1_100_000_000) == ([("a", 0)], False)


def test_target_tracker_velocity_extrapolation_and_stop() -> None:
    tr = TargetTracker(["target"])
    p0 = np.array([0.5, 0.0, 0.2])
    tr.update("target", p0, np.eye(3), 1_000_000_000, 1_000_000_000)
    tr.update("target", p0 + [0.0, 0.001, 0.0], np.eye(3), 1_010_000_000, 1_012_000_000)
    ((_, p, _, v, _),) = tr.poses(1_030_000_000)
    np.testing.assert_allclose(v, [0.0, 0.1, 0.0])
    np.testing.assert_allclose(p, p0 + [0.0, 0.001 + 0.1 * 0.02, 0.0])  # moved on by 20 ms
    tr.update("target", p0 + [0.0, 0.001, 0.0], np.eye(3), 1_010_000_000, 1_040_000_000)  # a repeat
    ((_, _, _, v, _),) = tr.poses(1_040_000_000)
    np.testing.assert_allclose(v, [0.0, 0.1, 0.0])  # kept, not differenced to zero
    ((_, p, _, v, _),) = tr.poses(1_010_000_000 + EXTRAPOLATE_NS + 1)
    np.testing.assert_allclose(p, p0 + [0.0, 0.001, 0.0])  # not extrapolated further than that
    ((_, p, _, v, _),) = tr.poses(1_040_000_000 + TARGET_STILL_NS + 1)
    np.testing.assert_array_equal(v, 0.0)  # no news for long: standing still


def test_target_stamps_on_another_time_line_are_carried_on_from_their_receipt() -> None:
    """A sim-time bag replayed on the wall clock: the velocity from the stamps (0.1 m/s), the
    extrapolation from the receipt; at the stamps' distance to the clock none at all."""
    tr = TargetTracker(["target"])
    wall, p0 = 1_798_000_000_000_000_000, np.array([0.5, 0.0, 0.2])
    tr.update("target", p0, np.eye(3), 1_000_000_000, wall)
    tr.update("target", p0 + [0.0, 0.001, 0.0], np.eye(3), 1_010_000_000, wall + 10_000_000)
    ((_, p, _, v, _),) = tr.poses(wall + 30_000_000)
    np.testing.assert_allclose(v, [0.0, 0.1, 0.0])
    np.testing.assert_allclose(p, p0 + [0.0, 0.001 + 0.1 * 0.02, 0.0])


def test_holds_when_states_stop_and_says_so(lwr) -> None:
    s = Session(lwr, {"initial_target": "current", "state_timeout": 0.1})
    run(s, 5)
    assert s.hold_if_stale(8_000_000 + 50_000_000) is None
    hold = s.hold_if_stale(8_000_000 + 150_000_000)
    assert hold is not None and hold.mode is Mode.STALE_INPUT and np.all(hold.velocity == 0.0)
    np.testing.assert_array_equal(hold.position, s.q)
    assert s.status().mode is Mode.STALE_INPUT
    run(s, 1, t0=200_000_000)
    assert s.mode is Mode.HOLDING_POSE


def test_backwards_stamps_are_dropped_and_a_far_jump_is_a_restart(lwr) -> None:
    s = Session(lwr, {"initial_target": "current"})
    run(s, 600)  # 1.2 s
    with pytest.raises(InvalidInput, match="backwards"):
        s.on_state(s.q, s.state_stamp_ns - PERIOD_NS, 0)
    assert s.drops["joint_states: stamp went backwards"] == 1
    assert s.on_state(s.q, 0, 0) is not None  # the driver restarted: start over
    assert s.counters["restarts"] == 1


def test_the_idle_arm_avoids_a_push_and_without_protection_it_is_hit(lwr) -> None:
    """Issue #10: before any target the arm used to command nothing and be pushed through.

    The same push (a 10 cm sphere driven into the forearm at 0.3 m/s and held there) against
    the old behaviour ('wait': nothing commanded, the servos hold still) and the new default
    ('current': hold the pose and avoid). PyBullet's closest points judge.
    """
    world = World.from_spec(lwr)
    try:
        results = {}
        for how in ("wait", "current"):
            s = Session(lwr, {"initial_target": how})
            home = s.model.home.copy()
            forearm = s.model.compute(home).positions[s.model.point_index("link4_1")]
            start, end = forearm + [0.0, 0.45, 0.0], forearm + [0.0, 0.07, 0.0]  # ends inside the arm
            q, worst = home.copy(), np.inf
            for i in range(1000):  # 2 s
                t = i * PERIOD_NS
                a = min(1.0, t * 1e-9 * 0.3 / 0.38)  # 0.3 m/s over 0.38 m, then held
                c = (1 - a) * start + a * end
                s.apply_obstacles([ObstacleUpdate("upsert", ("hand", 0), tuple(c), 0.05)], t, t)
                cmd = s.on_state(q, t, t)
                if cmd is not None:
                    q = cmd.position
                world.reset(q)
                world.upsert_obstacle(("hand", 0), c, 0.05)
                worst = min(worst, world.clearance())
            results[how] = worst
        wait, hold = results["wait"] * 1e3, results["current"] * 1e3
        print(f"min clearance: unprotected {wait:.1f} mm, idle hold {hold:.1f} mm")
        assert results["wait"] < 0.0  # the counterfactual: the idle arm is hit
        assert results["current"] > 0.0
    finally:
        world.close()


def test_every_valid_parameter_value_gives_a_finite_step(lwr) -> None:
    """No value that passes validation produces a non-finite step: each numeric parameter at its bounds."""
    rng = np.random.default_rng(7)
    for name, p in CONTROLLER.items():
        if isinstance(p.default, bool | str | list) or p.low is None:
            continue
        for value in (p.low, p.high):
            if (value == p.low and p.low_open) or (value == p.high and p.high_open):
                value = value + (1e-6 if value == p.low else -1e-6) * max(1.0, abs(value))
            value = type(p.default)(value)
            try:
                s = Session(lwr, {name: value, "initial_target": "robot_file"})
            except InvalidParameter as exc:  # valid alone, not with the others' defaults (a cross-check)
                assert name in str(exc) and "must exceed" in str(exc), exc
                continue
            s.apply_obstacles([ObstacleUpdate("upsert", ("o", 0), (0.4, 0.1, 0.5), 0.1)], 0, 0)
            q = s.model.random_configuration(rng, margin=0.0)
            for i in range(3):
                cmd = s.on_state(q, i * PERIOD_NS, i * PERIOD_NS)
                assert cmd is not None and cmd.step is not None and cmd.step.fault is None, (name, value)
                assert np.all(np.isfinite(cmd.position)) and np.all(np.isfinite(cmd.velocity)), (name, value)
                q = cmd.position


def test_parameter_changes_are_checked_and_read_only_ones_refused(lwr) -> None:
    s = Session(lwr)
    with pytest.raises(InvalidParameter, match="read-only"):
        s.check_parameters({"command_type": "trajectory"})
    with pytest.raises(InvalidParameter, match="damping"):
        s.check_parameters({"damping": 0.0})  # J^T J of a redundant arm is singular
    with pytest.raises(InvalidParameter, match="safety_influence"):
        s.check_parameters({"safety_influence": 0.01})  # below safety_distance
    s.check_parameters({"limit_margin": 0.0})  # the limit cost off: fine
    with pytest.raises(InvalidParameter, match="unknown"):
        s.check_parameters({"no_such": 1.0})
    s.set_parameters({"gain": 5.0, "obstacle_timeout": 2.0, "obstacle_influence": 0.2})
    assert s.ctrl.params.gain == 5.0 and s.obstacles.timeout_s == 2.0
    assert s.space.obstacle_edges.influence == 0.2


def test_pose_retargeting_from_a_demonstration_file(lwr, tmp_path) -> None:
    """phi*_link from a demonstration (Eq. 4, 7, 11): the arm takes the demonstrated link pattern."""
    points = [p.name for p in lwr.points if p.name in ("shoulder", "elbow", "wrist", "flange", "pen_tip")]
    pairs = tuple(itertools.combinations(points, 2))
    spec = dataclasses.replace(lwr, goals=(), targets=(), link_edges=pairs)
    s = Session(spec, {"initial_target": "wait"}, model=None)
    home = s.model.home
    # The default phi*_link: the home pose's own link distances (not 0, which would fold the arm).
    state = s.model.compute(home)
    np.testing.assert_allclose(s.space.link_targets, s.space.link_values(state))
    q_demo = home + np.array([0.3, -0.2, 0.2, 0.3, 0.0, -0.2, 0.0])
    demo = tmp_path / "demo.csv"
    np.savetxt(demo, q_demo[None, :], delimiter=",")
    s = Session(spec, {"demonstration": str(demo)})
    want = s.space.link_values(s.model.compute(q_demo))
    _, q = run(s, 1500)
    got = s.space.link_values(s.model.compute(q))
    before = np.abs(s.space.link_values(state) - want).max()
    assert np.abs(got - want).max() < 1e-3 < before  # reproduced to a millimetre
    with pytest.raises(InvalidParameter, match="demonstration"):
        Session(spec, {"demonstration": str(tmp_path / "missing.csv")})


def test_status_reports_the_present_clearance_beside_the_lookahead_distance(lwr) -> None:
    """A hand approaching the forearm at 1 m/s: the obstacle edges' smallest distance includes
    the 0.1 s lookahead (where the hand will be), so it reads some 10 cm less than the present
    clearance; clearance_m is the present one, the brute-force sphere distance of the arm and
    the hand where it is now. (Before, min_obstacle_distance_m alone, the lookahead value, was
    read as the clearance: negative while the spheres were still clear.)"""
    s = Session(lwr, {"initial_target": "current", "avoidance": "none"})
    forearm = s.model.point_index("link4_1")
    key = ("hand", 0)
    q = s.model.home.copy()
    start = s.model.compute(q).positions[forearm] + np.array([0.0, 0.30, 0.0])
    for i in range(30):
        t = i * PERIOD_NS
        centre = start - np.array([0.0, 1.0 * t * 1e-9, 0.0])  # 1 m/s towards the arm
        s.apply_obstacles([ObstacleUpdate("upsert", key, tuple(centre), 0.05)], t, t)
        cmd = s.on_state(q, t, t)
        q = cmd.position
    values = s.status().values
    state = s.model.compute(s.last.q)
    e = s.space.obstacle_edges
    brute = min(
        float(np.linalg.norm(state.positions[j] - centre)) - r - 0.05
        for j, r in zip(e.points, e.radii, strict=True)
    )
    assert values["clearance_m"] == pytest.approx(brute, abs=1e-9)
    assert values["clearance_m"] > 0.1
    assert values["min_obstacle_distance_lookahead_m"] == pytest.approx(values["clearance_m"] - 0.1, abs=0.01)
    assert "min_obstacle_distance_m" not in values
