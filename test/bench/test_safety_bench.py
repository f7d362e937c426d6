"""Tests of the push benchmark (reldist_ros.bench, under the safety_bench command line), core mode, a small
subset.

The clearance is PyBullet's on the real link geometry throughout (the benchmark's World); the
loop is ideal (q_next = q_cmd at 500 Hz).
"""

from __future__ import annotations

import math
import pickle
import subprocess
import time
from collections.abc import Iterator
from pathlib import Path
from typing import ClassVar

import numpy as np
import pytest

from reldist_ros.bench import runner
from reldist_ros.bench.cases import AFTER, HAND_RADIUS, KEY_NS, START_CLEARANCE, make_case, static_target
from reldist_ros.bench.clearance import SELF_EVERY
from reldist_ros.bench.core_run import Trace, run_core
from reldist_ros.bench.errors import GeneratorError, SystemRunError
from reldist_ros.bench.laws import law_overrides
from reldist_ros.bench.metrics import aggregate, metrics, posture_error
from reldist_ros.bench.oracle import Oracle
from reldist_ros.bench.processes import exe_path
from reldist_ros.bench.robot import Robot
from reldist_ros.bench.runner import Options, busy_machine, run_bench
from reldist_ros.bench.schedule import DT, Case, ObstaclePath, linear_path
from reldist_ros.bench.system_runs import BAG_PAD, BAG_RATE, reaction_chain, run_system_case, write_case_bag
from reldist_ros.bench.tables import case_markdown, markdown


@pytest.fixture(scope="module")
def lwr() -> Iterator[Robot]:
    robot = Robot("lwr")
    yield robot
    robot.close()


@pytest.fixture(scope="module")
def baxter() -> Iterator[Robot]:
    robot = Robot("baxter")
    yield robot
    robot.close()


_OFF: dict[tuple[str, bytes], Trace] = {}  # the counterfactual traces, by robot and case


def off_trace(robot: Robot, case: Case) -> Trace:
    """The run with avoidance off up to the first penetration; made once per case (several
    tests ask for the same one, and it does not depend on any safety law)."""
    key = (robot.name, pickle.dumps(case))  # the whole case: a hand-made one may share a name
    if key not in _OFF:
        _OFF[key] = run_core(robot, case, "off", stop_on_collision=True)
    return _OFF[key]


def counterfactual(robot: Robot, case: Case) -> float:
    """Min PyBullet clearance [m] with avoidance off, up to the first penetration."""
    return float(off_trace(robot, case).clearance.min())


@pytest.mark.slow
@pytest.mark.parametrize("kind", ["push", "pinch", "sweep", "hover", "drag"])
def test_every_lwr_case_penetrates_with_avoidance_off(lwr: Robot, kind: str) -> None:
    for speed in (0.5, 1.5):
        case = make_case(lwr, kind, speed, seed=0)
        assert case is not None
        # The hand starts clear of the arm, and the arm left alone is hit (one run, up to the hit).
        assert off_trace(lwr, case).clearance[0] > START_CLEARANCE - 0.05 or kind == "drag"
        assert counterfactual(lwr, case) < 0.0, case.name


@pytest.mark.slow
def test_baxter_between_and_push_penetrate_with_avoidance_off(baxter: Robot, lwr: Robot) -> None:
    for kind in ("between", "push"):
        case = make_case(baxter, kind, 1.0, seed=1)
        assert case is not None
        trace = run_core(baxter, case, "off", stop_on_collision=True)
        assert trace.clearance.min() < 0.0, case.name
        # The arms' mutual clearance is measured too (every SELF_EVERY steps): apart at home.
        assert trace.self_clearance.size == len(range(0, trace.t.size, SELF_EVERY))
        assert trace.self_clearance[0] > 0.05
    # 'between' needs two arms: no such case for the LWR.
    assert make_case(lwr, "between", 1.0, seed=0) is None


def test_the_same_seed_gives_the_same_case(lwr: Robot) -> None:
    a, b = make_case(lwr, "push", 0.5, 3), make_case(lwr, "push", 0.5, 3)
    c = make_case(lwr, "push", 1.0, 3)
    assert a is not None and b is not None and c is not None
    np.testing.assert_array_equal(a.obstacles[0].path.points, b.obstacles[0].path.points)
    # One geometry per seed, the speed only changes the timing.
    np.testing.assert_array_equal(a.obstacles[0].path.points, c.obstacles[0].path.points)
    assert a.obstacles[0].path.times[1] > c.obstacles[0].path.times[1]


def far_case(robot: Robot) -> Case:
    """A hand that passes 0.5 m from the arm: no penetration (not a valid case)."""
    p = np.array(robot.target.position) + [0.0, 0.0, 0.9]
    path = linear_path([0.1, 1.0], [p + [-0.3, 0.0, 0.0], p + [0.3, 0.0, 0.0]])
    obstacle = ObstaclePath((KEY_NS, 0), HAND_RADIUS, path)
    return Case("lwr", "push", 0.6, 0, 1.2, (obstacle,), static_target(robot), 0.1, 1.0, "none")


def test_a_case_that_does_not_penetrate_is_refused(lwr: Robot) -> None:
    with pytest.raises(GeneratorError, match="must penetrate"):
        runner.run_case(lwr, far_case(lwr), Options(laws=["cost"]), log=lambda s: None)


def test_the_oracle_finds_a_huge_fast_sphere_unescapable(lwr: Robot) -> None:
    # A 40 cm sphere at 4 m/s through the elbow: nothing within the velocity limits gets away.
    p = lwr.state.positions[lwr.model.point_index("elbow")]
    path = linear_path([0.1, 0.4], [p + [0.0, 1.2, 0.0], p])
    case = Case(
        "lwr", "push", 4.0, 0, 0.5, (ObstaclePath((KEY_NS, 0), 0.4, path),), static_target(lwr),
        0.1, 0.4, "elbow",
    )  # fmt: skip
    assert counterfactual(lwr, case) < 0.0
    oracle = run_core(lwr, case, "oracle", oracle=True)
    assert oracle.clearance.min() < 0.0
    assert oracle.violations == 0


@pytest.mark.slow
def test_the_oracle_escapes_a_slow_push(lwr: Robot) -> None:
    case = make_case(lwr, "push", 0.25, seed=0)
    assert case is not None
    assert counterfactual(lwr, case) < 0.0
    oracle = run_core(lwr, case, "oracle", oracle=True)
    assert oracle.clearance.min() > 0.0
    assert oracle.violations == 0
    # Under the acceleration limits: from rest, no step changes a joint by more than a_max DT,
    # and the escape uses them (it is the limits that bound it, not a timid choice).
    v = oracle.command_velocity
    np.testing.assert_array_equal(v[0], np.zeros(lwr.model.nv))
    ratio = np.abs(np.diff(v, axis=0)) / (lwr.model.a_max * DT)  # (N, nv)
    assert ratio.max() <= 1.0 + 1e-6
    assert ratio.max() > 0.99
    assert oracle.accel_violations == 0


def test_the_oracle_chooses_inside_the_acceleration_box(lwr: Robot) -> None:
    """Step by step: each command lies in limits.velocity_box of the oracle's last command (the
    box of the controller), from rest; a hand right at the elbow asks for the fastest escape."""
    from reldist_ros.core import limits

    model = lwr.model
    p = lwr.state.positions[model.point_index("elbow")]
    path = linear_path([0.0, 0.3], [p + [0.0, 0.4, 0.0], p])
    case = Case(
        "lwr", "push", 1.0, 0, 0.4, (ObstaclePath((KEY_NS, 0), 0.1, path),), static_target(lwr),
        0.0, 0.3, "elbow",
    )  # fmt: skip
    oracle = Oracle(lwr, case)
    q, v, a = lwr.home.copy(), np.zeros(model.nv), np.zeros(model.nv)
    for k in range(40):
        lo, hi = limits.velocity_box(
            q, v, a, DT, DT, model.q_lower, model.q_upper, model.v_max, model.a_max, model.j_max
        )
        chosen = oracle.choose(q, model.compute(q), k * DT)
        assert np.all(chosen >= lo - 1e-12) and np.all(chosen <= hi + 1e-12), k
        assert np.all(np.abs(chosen - v) <= model.a_max * DT * (1 + 1e-9)), k
        a, v = (chosen - v) / DT, chosen
        q = np.clip(q + v * DT, model.q_lower, model.q_upper)
    assert np.abs(v).max() > 20 * model.a_max.min() * DT  # it did get going, step by step


@pytest.mark.slow
def test_the_clearance_shortcut_gives_pybullets_minimum(lwr: Robot) -> None:
    case = make_case(lwr, "pinch", 1.0, seed=0)
    assert case is not None
    for law in ("off", "cost"):
        fast = run_core(lwr, case, law)
        exact = run_core(lwr, case, law, exact_clearance=True)
        assert fast.clearance.min() == pytest.approx(exact.clearance.min(), abs=1e-9)
        assert np.count_nonzero(fast.clearance <= 0) == np.count_nonzero(exact.clearance <= 0)
        assert np.all(fast.clearance <= exact.clearance + 1e-9)  # a skipped step has a lower bound


def test_metrics_of_a_hand_made_trajectory() -> None:
    t = np.arange(0.0, 4.0 + 1e-9, 0.5)  # 0, 0.5, ... 4.0 [s]
    #                  0     0.5   1.0   1.5   2.0    2.5    3.0    3.5     4.0
    tip = 1e-3 * np.array([0.2, 0.4, 5.0, 9.0, 3.0, 2.0, 0.5, 0.3, 0.1])
    disp = np.array([0.0, 0.01, 0.05, 0.12, 0.08, 0.02, 0.0, 0.0, 0.0])
    clearance = np.array([0.3, 0.2, 0.05, 0.02, 0.1, 0.3, 0.4, 0.4, 0.4])
    m = metrics(t, tip, disp, t, clearance, t_on=1.0, t_off=2.5)
    assert m["success"] is True
    assert m["min_clearance_mm"] == pytest.approx(20.0)
    assert m["collision_samples"] == 0
    assert m["tip_during_mm"] == pytest.approx((5.0 + 9.0 + 3.0) / 3)  # t = 1.0, 1.5, 2.0
    assert m["tip_during_max_mm"] == pytest.approx(9.0)
    assert m["tip_after_mm"] == pytest.approx((2.0 + 0.5 + 0.3 + 0.1) / 4)  # t = 2.5 ... 4.0
    assert m["back_s"] == pytest.approx(0.5)  # below 1 mm from t = 3.0 to the end
    assert m["displacement_mm"] == pytest.approx(120.0)

    hit = clearance.copy()
    hit[3] = -0.004
    m = metrics(t, tip, disp, t, hit, t_on=1.0, t_off=2.5)
    assert (m["success"], m["collision_samples"], m["min_clearance_mm"]) == (False, 1, pytest.approx(-4.0))
    late = tip.copy()
    late[-1] = 2e-3  # not back by the end
    assert metrics(t, late, disp, t, clearance, 1.0, 2.5)["back_s"] is None
    assert metrics(t, np.full(t.size, 1e-4), disp, t, clearance, 1.0, 2.5)["back_s"] == 0.0


def test_aggregate_keeps_unescapable_cases_apart() -> None:
    def result(kind: str, escapable: bool, success: bool, clearance: float) -> dict:
        m = {
            "success": success, "min_clearance_mm": clearance, "tip_during_mm": 5.0, "tip_after_mm": 1.0,
            "back_s": 0.5, "displacement_mm": 100.0,
        }  # fmt: skip
        return {"robot": "lwr", "kind": kind, "speed": 1.0, "escapable": escapable, "laws": {"qp": m}}

    rows = aggregate(
        [
            result("push", True, True, 30.0),
            result("push", True, False, -5.0),
            result("push", False, False, -80.0),
        ],
        ["qp"],
    )
    push = next(r for r in rows if r["kind"] == "push")
    assert (push["cases"], push["escapable"], push["unescapable"], push["successes"]) == (3, 2, 1, 1)
    assert push["success_rate"] == 0.5
    assert push["min_clearance_p50_mm"] == pytest.approx(12.5)  # of the escapable ones only
    assert push["unescapable_min_clearance_p50_mm"] == pytest.approx(-80.0)
    assert "| lwr | push | 1 | qp | 1/2 | 1 |" in markdown(rows)


def test_the_input_bag_holds_the_case(lwr: Robot, tmp_path: Path) -> None:
    from reldist_ros.bag.reader import read_messages
    from reldist_ros.nodes.inputs import markers_stamp_ns

    case = make_case(lwr, "push", 1.5, seed=0)
    assert case is not None
    bag = tmp_path / "input"
    write_case_bag(case, lwr, bag)
    targets = list(read_messages(bag, ["target"]))
    assert len(targets) == math.ceil((case.duration + BAG_PAD) * BAG_RATE) + 1
    seen = 0
    for _, _, t_ns, msg in read_messages(bag, ["obstacles"]):
        assert markers_stamp_ns(msg) == t_ns
        keys, centres, radii, _ = case.obstacles_at(t_ns * 1e-9)
        adds = [m for m in msg.markers if m.action == 0]
        assert len(adds) == len(keys)
        for m, c, r in zip(adds, centres, radii, strict=True):
            p = m.pose.position
            np.testing.assert_allclose([p.x, p.y, p.z], c, atol=1e-12)
            assert m.scale.x == pytest.approx(2 * r)
        seen += len(adds)
    assert seen > 0
    last = list(read_messages(bag, ["obstacles"]))[-1][3]
    assert [m.action for m in last.markers] == [2]  # the hand is deleted when it leaves


@pytest.mark.slow
def test_qp_survives_the_escapable_slow_pushes(lwr: Robot) -> None:
    """The safety layer ("qp", h/safety) keeps clearance > 0 on slow pushes the oracle escapes."""
    for speed in (0.25, 0.5):
        case = make_case(lwr, "push", speed, seed=0)
        assert case is not None
        assert counterfactual(lwr, case) < 0.0
        qp = run_core(lwr, case, "qp")
        assert qp.clearance.min() > 0.0, f"{case.name}: qp min clearance {qp.clearance.min() * 1e3:.1f} mm"
        assert qp.violations == 0


def _safety_bench(*args: str) -> subprocess.CompletedProcess[str]:
    """The installed ``safety_bench`` command line, run as ``ros2 run`` runs it."""
    return subprocess.run(
        [str(exe_path("safety_bench")), *args], capture_output=True, text=True, timeout=600, check=False
    )


@pytest.mark.slow
def test_json_output_is_one_clean_document() -> None:
    import json

    run = _safety_bench(
        "--json", "--robots", "lwr", "--kinds", "push", "--speeds", "1.5", "--laws", "qp", "off",
        "--sim-param", "command_extrapolation=0.004", "--sim-param", "gravity=false",
    )  # fmt: skip
    assert run.returncode == 0, run.stderr[-3000:]
    result = json.loads(run.stdout)  # nothing but the JSON on stdout (PyBullet's prints go elsewhere)
    # --sim-param NAME=VALUE: VALUE read as YAML.
    assert result["sim_params"] == {"command_extrapolation": 0.004, "gravity": False}
    (case,) = result["cases"]
    assert case["off"]["success"] is False and case["off"]["penetrates_at_s"] > 0
    assert set(case["laws"]) == {"qp", "off"}
    assert [r["kind"] for r in result["rows"]] == ["push", "push", "all", "all"]
    # The counterfactual stays: avoidance none, run to the end as a law, still collides.
    assert case["laws"]["off"]["success"] is False and case["laws"]["off"]["min_clearance_mm"] < 0
    qp = case["laws"]["qp"]
    assert qp["success"] is True
    # The commanded motion, per case and law: present and finite; within the limits.
    for m in case["laws"].values():
        for key in ("peak_accel_ratio", "jerk_p99", "reversals_per_s", "posture_rad"):
            assert isinstance(m[key], float) and math.isfinite(m[key]), key
        assert m["peak_accel_ratio"] <= 1.0 + 1e-6 and m["accel_violations"] == 0
        assert isinstance(m["posture_back"], bool)
    assert case["laws"]["off"]["posture_rad"] == pytest.approx(0.0, abs=1e-3)  # the arm never left
    assert qp["peak_accel_ratio"] > 0.5  # the escape uses the acceleration it has
    for r in result["rows"]:
        assert math.isfinite(r["peak_accel_ratio_max"]) and math.isfinite(r["reversals_per_s_max"])
        assert r["posture_cases"] == 1
    table = case_markdown(result["cases"])
    assert "peak a/a_max" in table and "| lwr_push_v1.5_s0 | yes* |" in table and "| off |" in table


def test_the_posture_is_measured_from_before_the_obstacle_came_near(lwr: Robot) -> None:
    p = lwr.state.positions[lwr.model.point_index("elbow")]
    path = linear_path([0.2, 0.5], [p + [0.0, 0.2, 0.0], p + [0.0, 0.2, 0.0]])  # within influence
    obstacle = ObstaclePath((KEY_NS, 0), HAND_RADIUS, path)
    case = Case("lwr", "push", 1.0, 0, 0.5 + AFTER, (obstacle,), static_target(lwr), 0.2, 0.5, "elbow")
    t = np.arange(0.0, case.duration + 1e-9, 0.1)
    q = np.tile(lwr.home, (t.size, 1))
    q[2:8, 1] += 0.3  # pushed away while the hand is there (t = 0.2 .. 0.7)
    q[-1, 3] += 0.02  # not quite back at the end
    assert posture_error(lwr, case, t, q) == pytest.approx(0.02)
    assert posture_error(lwr, case, t[:-5], q[:-5]) is None  # the run ended early
    q_before = q.copy()
    q_before[1, 0] += 0.1  # the configuration at t = 0.1, just before the hand came near
    assert posture_error(lwr, case, t, q_before) == pytest.approx(0.1)
    moving = Case("lwr", "drag", 1.0, 0, case.duration, (obstacle,),
                     linear_path([0.0, 0.3], [p, p + [0.1, 0.0, 0.0]]), 0.2, 0.5, "elbow")  # fmt: skip
    assert posture_error(lwr, moving, t, q) is None


def _failing_system_runs(monkeypatch: pytest.MonkeyPatch) -> dict:
    """Make the system runs' run_system fail at once; the keyword arguments of its last call."""
    from reldist_ros.bench import system_runs

    seen: dict = {}

    class Failed:
        ok = False
        procs: ClassVar[dict] = {}

    def fake_run_system(robot, out, **kwargs):
        seen.update(kwargs)
        return Failed()

    monkeypatch.setattr(system_runs, "run_system", fake_run_system)
    return seen


def test_system_runs_give_the_controller_the_law_as_it_is(
    lwr: Robot, tmp_path: Path, monkeypatch: pytest.MonkeyPatch
) -> None:
    """Regression: the system modes quoted string parameters a second time ("'none'")."""
    import yaml

    from reldist_ros.bench.processes import param_value

    seen = _failing_system_runs(monkeypatch)
    case = make_case(lwr, "push", 0.5, 0)
    with pytest.raises(GeneratorError):
        run_system_case(lwr, case, "off", tmp_path / "in", tmp_path / "out", realtime=False)
    assert seen["controller_params"]["avoidance"] == "none"
    for value in seen["controller_params"].values():  # what the controller's -p parsing (YAML) will read
        assert yaml.safe_load(param_value(value)) == value


@pytest.mark.slow
def test_qp_escapes_the_fast_baxter_pinch_that_the_pinch_rows_make_escapable(
    baxter: Robot, monkeypatch: pytest.MonkeyPatch
) -> None:
    """baxter_pinch at 1 m/s: the arm without avoidance is hit; the qp keeps clear; the qp
    without its pinch rows (the hands' own rows only) is hit too (measured: -10 mm)."""
    from dataclasses import replace

    from reldist_ros.core.safety import backend

    case = make_case(baxter, "pinch", 1.0, 0)
    assert case is not None
    assert counterfactual(baxter, case) < 0.0
    qp = run_core(baxter, case, "qp")
    assert qp.clearance.min() > 0.0, f"qp: {qp.clearance.min() * 1e3:.1f} mm"
    for name, impl in backend.BACKENDS.items():
        monkeypatch.setitem(backend.BACKENDS, name, replace(impl, pinch=False))
    without = run_core(baxter, case, "qp", stop_on_collision=True)
    assert without.clearance.min() < 0.0


@pytest.mark.parametrize("via", ["markers", "camera"])
def test_the_reaction_chain_of_a_recorded_run(lwr: Robot, tmp_path: Path, via: str) -> None:
    """Stages from a hand-made real-time recording: obstacles delivered 5 ms after their
    stamps (the fastest delivery) but the one the reacting command used 12 ms after; the
    state it answered came 1 ms later, the command 0.5 ms after that, the next state 2 ms
    after the command reached the recorder.

    ``camera``: the controller had the obstacle from the perception node's cloud, stamped on
    the wall clock with the frame's time (7 ms before its receipt), not from the replayed
    markers: the same stages (before, its stamp was put on the markers' time line: -50 s).
    """
    from diagnostic_msgs.msg import DiagnosticArray, DiagnosticStatus, KeyValue
    from rclpy.serialization import serialize_message
    from visualization_msgs.msg import Marker, MarkerArray

    from reldist_ros.bag.writer import BagWriter
    from reldist_ros.nodes.cdr import JointStateCodec

    codec = JointStateCodec(["a"])
    ms = 1_000_000
    wall = 50_000 * ms  # the replay's stamps are 0-based; its wall clock starts here (+ 5 ms delivery)

    def header(msg, ns: int):
        msg.header.stamp.sec, msg.header.stamp.nanosec = divmod(ns, 1_000_000_000)
        return msg

    bag_path = tmp_path / "run"
    with BagWriter(bag_path) as bag:
        for topic, kind in (
            ("obstacles", "visualization_msgs/msg/MarkerArray"),
            ("reldist/chain", "diagnostic_msgs/msg/DiagnosticArray"),
            ("joint_commands", "sensor_msgs/msg/JointState"),
            ("joint_states", "sensor_msgs/msg/JointState"),
        ):
            bag.add_topic(topic, kind)
        for k in range(5):  # 100 Hz from 100 ms
            stamp = (100 + 10 * k) * ms
            m = header(Marker(ns="hand", id=0, type=Marker.SPHERE, action=Marker.ADD), stamp)
            late = 12 * ms if k == 3 else 5 * ms
            bag.write("obstacles", serialize_message(MarkerArray(markers=[m])), wall + stamp + late)
        o_rx = wall + 142 * ms
        o_stamp = 130 * ms if via == "markers" else o_rx - 7 * ms
        state_stamp, s_rx, c_ns = 77 * ms, o_rx + ms, o_rx + ms + ms // 2
        values = {
            "obstacle_stamp_ns": o_stamp,
            "obstacle_receipt_ns": o_rx,
            "state_stamp_ns": state_stamp,
            "state_receipt_ns": s_rx,
            "command_ns": c_ns,
        }
        status = DiagnosticStatus(values=[KeyValue(key=k, value=str(v)) for k, v in values.items()])
        bag.write("reldist/chain", serialize_message(DiagnosticArray(status=[status])), c_ns + ms)
        for stamp, rx in ((state_stamp - 2 * ms, c_ns - 3 * ms), (state_stamp, c_ns + ms // 5)):
            bag.write("joint_commands", codec.encode(stamp, np.zeros(1), np.zeros(1)), rx)
        for rx in (c_ns - ms, c_ns + ms // 5 + 2 * ms, c_ns + 5 * ms):
            bag.write("joint_states", codec.encode(0, np.zeros(1), np.zeros(1)), rx)
    case = make_case(lwr, "push", 0.5, 0)
    chain = reaction_chain(bag_path, lwr, case)
    expect = {
        "stamp_to_receipt": 7.0,
        "receipt_to_state": 1.0,
        "state_to_command": 0.5,
        "command_to_state": 2.0,
    }
    for stage, value in expect.items():
        assert chain[f"chain_{stage}_ms"] == pytest.approx(value, abs=1e-6), stage
    assert chain["chain_total_ms"] == pytest.approx(7.0 + 1.0 + 0.5 + 0.2 + 2.0, abs=1e-6)


@pytest.mark.slow
def test_a_system_run_that_cannot_be_made_is_left_out_and_said(monkeypatch: pytest.MonkeyPatch) -> None:
    """A controller too slow to start on a loaded machine skips its case; the others still run."""
    real = runner.run_case

    def flaky(robot, case, opts, log):
        if case.speed == 0.25:
            raise SystemRunError(f"{case.name} off: the controller was not commanding when the case began")
        return real(robot, case, opts, log)

    monkeypatch.setattr(runner, "run_case", flaky)
    out = run_bench(Options(robots=("lwr",), kinds=("push",), speeds=(0.25, 0.5), laws=("qp",)))
    assert [s["case"] for s in out["skipped"]] == ["lwr_push_v0.25_s0"]
    assert [c["case"] for c in out["cases"]] == ["lwr_push_v0.5_s0"]


def test_sim_params_reach_the_system_runs(
    lwr: Robot, tmp_path: Path, monkeypatch: pytest.MonkeyPatch
) -> None:
    """The sim's and the controller's overrides (``--sim-param``, ``--controller-param``) reach each run."""
    params = {"command_extrapolation": 0.004, "gravity": False}
    seen = _failing_system_runs(monkeypatch)
    case = make_case(lwr, "push", 0.5, 0)
    with pytest.raises(SystemRunError):
        run_system_case(
            lwr, case, "qp", tmp_path / "in", tmp_path / "out", True, params, {"thread_priority": 5}
        )
    assert seen["sim_params"] == params
    assert seen["controller_params"] == law_overrides("qp") | {"thread_priority": 5}


def test_a_malformed_name_value_is_a_usage_error() -> None:
    run = _safety_bench("--sim-param", "command_extrapolation")
    assert run.returncode == 2 and "expected NAME=VALUE" in run.stderr, run.stderr[-2000:]


def test_a_busy_machine_burns_while_inside_and_stops_after() -> None:
    with busy_machine(2) as burners:
        time.sleep(0.3)
        assert len(burners) == 2 and all(b.returncode is None for b in burners)
    assert all(b.returncode is not None for b in burners)
