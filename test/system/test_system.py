"""The whole system as separate processes over DDS, in lock-step sim time.

Each run starts the installed executables (found where ``ros2 run`` finds them) with the
``demo`` launcher: ``sim`` (lock-step), ``controller`` (sim time), ``replay`` of a shipped input
bag from ``bags/`` (or the live ``scenario`` node) and ``record``; then ``report`` turns the
recorded bag into the paper's metrics. Lock-step makes the closed loop independent of the
machine's load, so the metrics are asserted, against the paper's own figures (Sec. IV).

Every obstacle scenario (the shipped bags with obstacles and the random streams) is also
replayed with the controller's ``avoidance:=none`` (obstacles ignored: the arm only tracks its
targets), and must then collide (PyBullet's sim/clearance < 0): the "0 collisions" of the
avoiding controller is not a property of the inputs. The counterfactual replays only the
first part of each input, up to just after its obstacles first come into the arm (a prefix of
the same deterministic replay: whatever collides in it collides in the whole run).

Run with ``-s`` for the results table (one row per scenario, the counterfactual beside it).
"""

from __future__ import annotations

from pathlib import Path
from typing import Any

import numpy as np
import pytest
from shipped_runs import outputs, shipped_replay

from reldist_ros.analysis.metrics import analyse, summarise
from reldist_ros.analysis.run import Run, read_run
from reldist_ros.bench.processes import NotBuiltError, exe_path
from reldist_ros.bench.system import run_system
from reldist_ros.core.config import share_dir
from reldist_ros.scenarios import NAMES, Scenario, random_obstacles

pytestmark = [pytest.mark.slow, pytest.mark.timeout(600)]

ROBOT = dict(NAMES)  # every shipped scenario bag, by robot
# Mean tip (bottle-tip) error bounds [mm] (issue targets; the paper: 1.1 +- 0.44 mm on the LWR,
# 1-10 mm on Baxter). baxter_s3 has none: the paper reports that the robot cannot follow a cup
# moved fast; its figure is printed.
TIP_MEAN_MM = {
    "lwr_s1_static": 0.5,
    "lwr_s2_moving": 2.0,
    "lwr_s3_obstacles": 5.0,
    "lwr_s4_unexpected": 5.0,
    "baxter_s1_bottle_side": 5.0,
    "baxter_s2_cup_side": 5.0,
    "baxter_s3_moving_cup": None,
    "lwr_s5_push": 5.0,
    "baxter_s4_between_arms": 5.0,
    "lwr_s6_trap": None,  # a 1 m detour around the patch: its end is asserted instead (below)
    "lwr_person": 5.0,  # issue 20: tip during <= 5 mm (test/bench/test_person.py: the max)
}
# The obstacle scenarios and how much of each the counterfactual replays [s of input]: until
# just after the obstacles first come into the arm (test/bench/test_scenarios.py has the times).
COUNTERFACTUAL_UNTIL = {
    "lwr_s3_obstacles": 6.5,  # the elbow's sphere at 3 s, the forearm's at 6 s
    "lwr_s4_unexpected": 6.5,  # the hand closest at 6 s
    "lwr_s5_push": 4.5,  # the hand in the forearm from 3.5 s
    "baxter_s1_bottle_side": 5.0,  # closest at 4.5 s
    "baxter_s2_cup_side": 5.0,
    "baxter_s4_between_arms": 4.5,  # at the cup from 4 s
    "lwr_s6_trap": 3.0,  # the target glides behind the patch from 0.5 s: straight through it
    "lwr_person": 8.5,  # the hand comes into the arm at home at 7.2 s, held there from 8.2 s
    "random_1": 3.5,  # each sphere has been on the arm once by 3 s
    "random_2": 3.5,
}
RANDOM_SEEDS = (1, 2)
OFF = {"avoidance": "none"}  # the controller ignores obstacles: the counterfactual


def on_recording(name: str) -> pytest.MarkDecorator:
    """The tests that read the recording of ``name`` run in one pytest-xdist worker (it is made
    once per worker: scripts/test.sh runs this module's scenarios in parallel, ``--dist loadgroup``)."""
    return pytest.mark.xdist_group(name)


def each_scenario(names: Any) -> list[Any]:
    """``names`` as parameters, each grouped with the other tests of its recording."""
    return [pytest.param(n, marks=on_recording(n)) for n in names]


@pytest.fixture(scope="module", autouse=True)
def built() -> None:
    try:
        for exe in ("sim", "controller", "replay", "record", "scenario"):
            exe_path(exe)
    except NotBuiltError as exc:
        pytest.fail(str(exc))


_RUNS: dict[str, tuple[dict[str, Any], Run]] = {}
_OFF: dict[str, dict[str, Any]] = {}  # counterfactual metrics, by scenario


@pytest.fixture(scope="module", autouse=True)
def results_table() -> Any:
    """After the module: the results table of every run made (printed; shown with ``-s``)."""
    yield
    rows = [
        "| scenario | tip error [mm] | orientation [deg] | min clearance [mm] | collision samples "
        "| avoidance off: min clearance [mm] (collision samples) |",
        "|---|---|---|---|---|---|",
    ]
    for name, (m, _) in _RUNS.items():
        tip = m["tip_error_mm_mean"]
        ori = m["orientation_deg_mean"]
        clear = m["min_clearance_mm"]
        off = _OFF.get(name)
        cf = "no obstacle" if off is None else f"{off['min_clearance_mm']:.1f} ({off['collision_samples']})"
        if off is not None:
            cf += f" in the first {COUNTERFACTUAL_UNTIL[name]:g} s"
        rows.append(
            f"| {name} | {tip:.3f} ± {m['tip_error_mm_sd']:.3f} | "
            + ("n/a" if ori is None else f"{ori:.2f} ± {m['orientation_deg_sd']:.2f}")
            + f" | {'n/a' if clear is None else f'{clear:.1f}'} | {m['collision_samples']} | {cf} |"
        )
    print("\n\n" + "\n".join(rows))


def input_bag(name: str, tmp_root: Path) -> Path:
    """The input bag of ``name``: a shipped one, or a random stream written once."""
    if name.startswith("random_"):
        bag = tmp_root / f"{name}_in"
        if not bag.exists():
            scenario_bag(bag, random_obstacles(int(name.removeprefix("random_"))))
        return bag
    bag = share_dir() / "bags" / name
    assert (bag / "metadata.yaml").is_file(), f"shipped bag {bag} is missing"
    return bag


def replayed(name: str, tmp_root: Path) -> tuple[dict[str, Any], Run]:
    """Metrics and series of the input bag ``name`` replayed into sim + the default controller.

    A shipped bag's recording is made once per session (test/shipped_runs.py: test_report.py
    reads lwr_s4_unexpected's too); a random stream's here.
    """
    if name not in _RUNS:
        if name.startswith("random_"):
            out = tmp_root / f"{name}_replayed"
            run = run_system("lwr", out, replay=input_bag(name, tmp_root), timeout=300.0)
            assert run.ok, outputs(run)
        else:
            out = shipped_replay(name, ROBOT[name], tmp_root)
        data = read_run(out)
        _RUNS[name] = (summarise(data, settle=1.0), data)
    return _RUNS[name]


def counterfactual(name: str, tmp_root: Path) -> dict[str, Any]:
    """Metrics of the first COUNTERFACTUAL_UNTIL[name] s of ``name`` replayed with avoidance off."""
    if name not in _OFF:
        prefix = tmp_root / f"{name}_prefix"
        truncated_bag(input_bag(name, tmp_root), prefix, COUNTERFACTUAL_UNTIL[name])
        out = tmp_root / f"{name}_off"
        run = run_system(ROBOT.get(name, "lwr"), out, replay=prefix, controller_params=OFF, timeout=300.0)
        assert run.ok, outputs(run)
        _OFF[name] = analyse(out, settle=1.0)
    return _OFF[name]


def truncated_bag(src: Path, dst: Path, until: float) -> None:
    """A copy of input bag ``src`` with its messages logged up to ``until`` [s] after its first."""
    from reldist_ros.bag.reader import bag_qos, bag_topics, read_raw
    from reldist_ros.bag.writer import BagWriter

    qos = bag_qos(src)
    with BagWriter(dst) as bag:
        for topic, kind in bag_topics(src).items():
            bag.add_topic(topic, kind, qos.get(topic, ()))
        t0 = None
        for topic, _, t_ns, data in read_raw(src):
            t0 = t_ns if t0 is None else t0
            if t_ns - t0 > until * 1e9:
                break
            bag.write(topic, data, t_ns)


@pytest.fixture(scope="module")
def tmp_root(tmp_path_factory: pytest.TempPathFactory) -> Path:
    return tmp_path_factory.mktemp("system")


@pytest.mark.parametrize("name", each_scenario(ROBOT))
def test_replayed_scenario_meets_the_papers_figures(name: str, tmp_root: Path) -> None:
    metrics, _ = replayed(name, tmp_root)
    print(f"{name}: {metrics}")
    assert metrics["collision_samples"] == 0
    assert metrics["min_clearance_mm"] > 0.0
    assert metrics["control_rate_hz"] == pytest.approx(500.0, rel=0.01)  # every state answered
    bound = TIP_MEAN_MM[name]
    if bound is not None:
        assert metrics["tip_error_mm_mean"] <= bound, (
            f"{name}: {metrics['tip_error_mm_mean']:.3f} mm > {bound}"
        )
    assert metrics["duration_s"] > 5.0
    # Issue #17, what a drive accepts: no command above the acceleration limits, and no joint
    # reversing more than once a second (measured 0.0-0.9 / s). The counterfactual, checked:
    # with safety_ease_time 0 baxter_s1 fails (3.62 / s on left_w1); 368035d, before the damper
    # bounds eased, gave baxter_s1 3.6, baxter_s4 3.4, lwr_s5 2.9 (docs/FEASIBLE_MOTION.md).
    motion = metrics["motion"]["run"]
    assert motion["peak_accel_ratio"] <= 1.0 + 1e-6, motion
    assert motion["reversal_rate"] <= 1.0, (
        f"{name}: {motion['reversal_rate']:.2f} reversals / s ({motion['reversal_rate_joint']})"
    )


@pytest.mark.parametrize("name", each_scenario(COUNTERFACTUAL_UNTIL))
def test_without_avoidance_the_scenario_collides(name: str, tmp_root: Path) -> None:
    """The counterfactual: the same inputs, obstacles ignored by the controller, collide."""
    off = counterfactual(name, tmp_root)
    on, _ = replayed(name, tmp_root)
    print(
        f"{name}: avoidance off min clearance {off['min_clearance_mm']:.1f} mm, "
        f"{off['collision_samples']} collision samples; default {on['min_clearance_mm']:.1f} mm"
    )
    assert off["collision_samples"] > 0 and off["min_clearance_mm"] < 0.0
    assert on["collision_samples"] == 0 and on["min_clearance_mm"] > 0.0


def test_the_obstacle_scenarios_are_all_counterfactual() -> None:
    """Every shipped bag with obstacles has its counterfactual (and the random streams)."""
    from reldist_ros.bag.reader import read_messages

    with_obstacles = set()
    for name in ROBOT:
        bag = share_dir() / "bags" / name
        if any(m.markers for *_, m in read_messages(bag, ["/obstacles"])):
            with_obstacles.add(name)
    expected = with_obstacles | {f"random_{s}" for s in RANDOM_SEEDS}
    assert set(COUNTERFACTUAL_UNTIL) == expected


def window(run: Run, t0: float, t1: float) -> np.ndarray:
    s = run.series
    return (s.t >= t0) & (s.t < t1)


@on_recording("lwr_s1_static")
def test_static_target_is_reached_to_half_a_millimetre(tmp_root: Path) -> None:
    _, run = replayed("lwr_s1_static", tmp_root)
    assert run.series.tip_error_mm[window(run, 2.0, 1e9)].max() < 0.5


@on_recording("lwr_s2_moving")
def test_target_moving_at_5_cm_per_s_is_followed(tmp_root: Path) -> None:
    _, run = replayed("lwr_s2_moving", tmp_root)
    seam = window(run, 2.0, 7.0)  # the straight seam at 5 cm/s
    assert run.series.tip_error_mm[seam].mean() < 2.0


@on_recording("lwr_s4_unexpected")
def test_injected_obstacle_is_avoided_and_the_tip_returns(tmp_root: Path) -> None:
    metrics, run = replayed("lwr_s4_unexpected", tmp_root)
    s = run.series
    assert np.all(s.clearance_mm > 0.0)
    assert s.tip_error_mm[window(run, 12.0, 1e9)].max() < 0.5  # the arm left at 11 s
    # The pen's orientation gives way first (w_tip > w_obstacle >> w_virtual, Sec. IV-A): the
    # pen back (10 cm behind the tip) moves off its goal more than the tip does. (The qp law
    # needs little of either: about 0.6 deg and 0.2 mm in the ideal loop.)
    close, quiet = window(run, 4.0, 9.0), window(run, 1.0, 2.0)
    back_mm = 100.0 * np.radians(s.orientation_deg[close].max())  # [mm] at the pen back
    assert back_mm > s.tip_error_mm[close].max()
    assert s.orientation_deg[close].max() > 10 * s.orientation_deg[quiet].max()
    assert s.tip_error_mm[close].max() < 1.0
    assert metrics["tip_error_mm_mean"] < 5.0


@on_recording("baxter_s3_moving_cup")
def test_baxter_keeps_the_bottle_tip_above_the_moving_cup(tmp_root: Path) -> None:
    metrics, _ = replayed("baxter_s3_moving_cup", tmp_root)
    print(f"baxter_s3_moving_cup: bottle tip {metrics['tip_error_mm_mean']:.2f} mm mean")
    assert metrics["tip_error_mm_mean"] < 5.0


def commands_by_stamp(bag: Path) -> dict[int, tuple[float, ...]]:
    """Stamp [ns] -> positions + velocities of every recorded joint command."""
    from reldist_ros.bag.reader import read_messages

    return {
        m.header.stamp.sec * 1_000_000_000 + m.header.stamp.nanosec: (*m.position, *m.velocity)
        for *_, m in read_messages(bag, ["/joint_commands"])
    }


# [s] of baxter_s2_cup_side (10 s) replayed again: the arm comes at the cup from 1.5 s, closest from 4.5 s
DETERMINISM_UNTIL = 6.0


def common_rows(a: Run, b: Run, times: str, values: str) -> tuple[np.ndarray, np.ndarray]:
    """Series ``values`` of two runs at the stamps both have (``times``, to the ns), before the
    prefix's last half second (where the prefix's report holds its last target)."""

    def stamps(run: Run) -> np.ndarray:
        return np.round(getattr(run.series, times) * 1e9).astype(np.int64) + run.t0_ns

    t, ia, ib = np.intersect1d(stamps(a), stamps(b), return_indices=True)
    keep = t < (DETERMINISM_UNTIL - 0.5) * 1e9
    return getattr(a.series, values)[ia[keep]], getattr(b.series, values)[ib[keep]]


@on_recording("baxter_s2_cup_side")
def test_a_lockstep_replay_is_deterministic(tmp_root: Path) -> None:
    """The same bag replayed again gives the same commands, tip errors and clearances, to round-off.

    The scenario is the most sensitive one (a person pushing against Baxter's cup arm): before
    inputs were applied at their stamps, its mean bottle-tip error ranged 2-5.7 mm over runs.
    Now the commands are bit-identical in most runs; once in five a difference of 1e-13 rad
    appeared late in the run (floating-point round-off, source not found), hence the tolerance.
    The second replay is the first DETERMINISM_UNTIL s of the input (a prefix of the same
    deterministic replay, through the push), compared sample by sample with the first's.
    """
    name = "baxter_s2_cup_side"
    _, first = replayed(name, tmp_root)
    prefix = tmp_root / f"{name}_prefix_again"
    truncated_bag(input_bag(name, tmp_root), prefix, DETERMINISM_UNTIL)
    out = tmp_root / f"{name}_again"
    run = run_system(ROBOT[name], out, replay=prefix, timeout=300.0)
    assert run.ok, outputs(run)
    again = read_run(out)
    assert again.series.t[-1] > DETERMINISM_UNTIL - 1.0, again.series.t[-1]  # it ran through the push
    x, y = common_rows(first, again, "t", "tip_error_mm")
    assert x.size > 0.9 * 500 * (DETERMINISM_UNTIL - 0.5), x.size
    np.testing.assert_allclose(x, y, rtol=0, atol=1e-9, err_msg="tip error")
    # sim/clearance carries no stamp: its times are the recorder's, which may fall a period
    # apart in two runs, so the closest approach over the prefix is compared.
    x, y = common_rows(first, again, "clearance_t", "clearance_mm")
    assert x.min() == pytest.approx(y.min(), rel=1e-9, abs=1e-9) and x.min() < 100.0, (x.min(), y.min())
    ca, cb = commands_by_stamp(first.bag), commands_by_stamp(out)
    common = sorted(set(ca) & set(cb))
    assert len(common) > 0.9 * 500 * (DETERMINISM_UNTIL - 1.0)  # every command of the prefix
    np.testing.assert_allclose([ca[t] for t in common], [cb[t] for t in common], rtol=0, atol=1e-9)


def scenario_bag(path: Path, scenario: Scenario) -> None:
    """An input bag of ``scenario``, as the scenario node streams it: targets at 100 Hz and
    obstacles at 50 Hz, each stamped (and logged) at the scenario instant it describes."""
    from geometry_msgs.msg import PoseStamped
    from rclpy.serialization import serialize_message
    from visualization_msgs.msg import Marker, MarkerArray

    from reldist_ros.bag.writer import BagWriter

    with BagWriter(path) as bag:
        bag.add_topic("target", "geometry_msgs/msg/PoseStamped")
        bag.add_topic("obstacles", "visualization_msgs/msg/MarkerArray")
        for i in range(round(scenario.duration * 100)):
            t_ns = i * 10_000_000
            stamp_sec, stamp_ns = divmod(t_ns, 1_000_000_000)
            scene = scenario.scene(t_ns * 1e-9)
            for p, q in scene.targets.values():
                msg = PoseStamped()
                msg.header.frame_id = "world"
                msg.header.stamp.sec, msg.header.stamp.nanosec = stamp_sec, stamp_ns
                msg.pose.position.x, msg.pose.position.y, msg.pose.position.z = p
                o = msg.pose.orientation
                o.x, o.y, o.z, o.w = q
                bag.write("target", serialize_message(msg), t_ns)
            if i % 2 == 0:
                markers = MarkerArray()
                for (ns, k), (c, r) in scene.obstacles.items():
                    m = Marker(ns=str(ns), id=int(k), type=Marker.SPHERE, action=Marker.ADD)
                    m.header.frame_id = "world"
                    m.header.stamp.sec, m.header.stamp.nanosec = stamp_sec, stamp_ns
                    m.pose.position.x, m.pose.position.y, m.pose.position.z = c
                    m.pose.orientation.w = 1.0
                    m.scale.x = m.scale.y = m.scale.z = 2.0 * r
                    markers.markers.append(m)
                bag.write("obstacles", serialize_message(markers), t_ns)


@pytest.mark.parametrize("seed", [pytest.param(k, marks=on_recording(f"random_{k}")) for k in RANDOM_SEEDS])
def test_random_obstacle_streams_never_touch_the_arm(seed: int, tmp_root: Path) -> None:
    """Three spheres wandering through the arm (reldist_ros.scenarios.random_obstacles)."""
    metrics, _ = replayed(f"random_{seed}", tmp_root)
    print(f"random obstacles, seed {seed}: {metrics}")
    assert metrics["collision_samples"] == 0
    assert metrics["min_clearance_mm"] > 0.0


TRAP_UNTIL = 5.0  # [s] of lwr_s6_trap replayed with the recovery off: stalled from about 2.5 s


@on_recording("lwr_s6_trap")
def test_the_pen_reaches_the_target_behind_the_patch(tmp_root: Path) -> None:
    """lwr_s6_trap (issue 12): the local minimum is left along a planned path, with no collision.

    The counterfactual: the same inputs with ``recovery: detect`` stall in front of the patch.
    """
    metrics, run = replayed("lwr_s6_trap", tmp_root)
    s = run.series
    assert metrics["collision_samples"] == 0 and np.all(s.clearance_mm > 0.0)
    end = window(run, s.t[-1] - 0.5, 1e9)
    assert s.tip_error_mm[end].max() < 5.0, s.tip_error_mm[end].max()
    prefix = tmp_root / "lwr_s6_trap_prefix_stall"
    truncated_bag(input_bag("lwr_s6_trap", tmp_root), prefix, TRAP_UNTIL)
    out = tmp_root / "lwr_s6_trap_detect"
    off = run_system("lwr", out, replay=prefix, controller_params={"recovery": "detect"}, timeout=300.0)
    assert off.ok, outputs(off)
    stalled = read_run(out).series
    last = stalled.t >= stalled.t[-1] - 0.5
    print(
        f"lwr_s6_trap: recovery on: tip {s.tip_error_mm[end].max():.2f} mm at the end, clearance "
        f">= {s.clearance_mm.min():.1f} mm; recovery off: tip {stalled.tip_error_mm[last].min():.0f} mm"
    )
    assert stalled.tip_error_mm[last].min() > 100.0  # stalled in front of the patch
