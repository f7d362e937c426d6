"""The whole system as separate processes over DDS, in lock-step sim time.

Each run starts the installed executables (found where ``ros2 run`` finds them) with the
``demo`` launcher: ``sim`` (lock-step), ``controller`` (sim time), ``replay`` of a shipped input
bag from ``bags/`` (or the live ``scenario`` node) and ``record``; then ``report`` turns the
recorded bag into the paper's metrics. Lock-step makes the closed loop independent of the
machine's load, so the metrics are asserted, against the paper's own figures (Sec. IV).
"""

from __future__ import annotations

from pathlib import Path
from typing import Any

import numpy as np
import pytest

from reldist_ros.core.config import share_dir
from reldist_ros.tools import report
from reldist_ros.tools.demo import run_system
from reldist_ros.tools.launch import NotBuiltError, exe_path

pytestmark = pytest.mark.timeout(600)

ROBOT = {
    "lwr_s1_static": "lwr",
    "lwr_s2_moving": "lwr",
    "lwr_s3_obstacles": "lwr",
    "lwr_s4_unexpected": "lwr",
    "baxter_s1_bottle_side": "baxter",
    "baxter_s2_cup_side": "baxter",
    "baxter_s3_moving_cup": "baxter",
}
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
}
# |live - replayed| allowed. A replay (with its lead) applies each input at the state of its
# stamp; live, the scenario node's input for t usually comes just after the state t, so it acts
# one period later, and the arm's dodge of the person (S4) is sensitive to that: over five pairs
# the mean tip error (about 0.8 mm) differed by 0.07-0.36 mm and the closest approach (about
# 213 mm) by under 1 mm.
LIVE_VS_REPLAY_TIP_MM = 0.6
LIVE_VS_REPLAY_CLEARANCE_MM = 10.0


@pytest.fixture(scope="module", autouse=True)
def built() -> None:
    try:
        for exe in ("sim", "controller", "replay", "record", "scenario"):
            exe_path(exe)
    except NotBuiltError as exc:
        pytest.fail(str(exc))


_RUNS: dict[str, tuple[dict[str, Any], report.Run]] = {}


def outputs(run: Any) -> str:
    """Every process's exit code and the end of its output, for a failure message."""
    return "\n".join(f"--- {n} (exit {p.returncode}) ---\n{p.output()[-2000:]}" for n, p in run.procs.items())


def replayed(name: str, tmp_root: Path) -> tuple[dict[str, Any], report.Run]:
    """Metrics and series of the shipped input bag ``name`` replayed into sim + controller."""
    if name not in _RUNS:
        bag_in = share_dir() / "bags" / name
        assert (bag_in / "metadata.yaml").is_file(), f"shipped bag {bag_in} is missing"
        out = tmp_root / f"{name}_replayed"
        run = run_system(ROBOT[name], out, replay=bag_in, timeout=300.0)
        assert run.ok, outputs(run)
        data = report.read_run(out)
        _RUNS[name] = (report.summarise(data, settle=1.0), data)
    return _RUNS[name]


@pytest.fixture(scope="module")
def tmp_root(tmp_path_factory: pytest.TempPathFactory) -> Path:
    return tmp_path_factory.mktemp("system")


@pytest.mark.parametrize("name", list(ROBOT))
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


def window(run: report.Run, t0: float, t1: float) -> np.ndarray:
    s = run.series
    return (s.t >= t0) & (s.t < t1)


def test_static_target_is_reached_to_half_a_millimetre(tmp_root: Path) -> None:
    _, run = replayed("lwr_s1_static", tmp_root)
    assert run.series.tip_error_mm[window(run, 2.0, 1e9)].max() < 0.5


def test_target_moving_at_5_cm_per_s_is_followed(tmp_root: Path) -> None:
    _, run = replayed("lwr_s2_moving", tmp_root)
    seam = window(run, 2.0, 7.0)  # the straight seam at 5 cm/s
    assert run.series.tip_error_mm[seam].mean() < 2.0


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
    assert metrics["tip_error_mm_mean"] < 5.0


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


def test_a_lockstep_replay_is_deterministic(tmp_root: Path) -> None:
    """The same bag replayed again gives the same commands and metrics, to round-off.

    The scenario is the most sensitive one (a person pushing against Baxter's cup arm): before
    inputs were applied at their stamps, its mean bottle-tip error ranged 2-5.7 mm over runs.
    Now the commands are bit-identical in most runs; once in five a difference of 1e-13 rad
    appeared late in the run (floating-point round-off, source not found), hence the tolerance.
    """
    name = "baxter_s2_cup_side"
    first, _ = replayed(name, tmp_root)
    out = tmp_root / f"{name}_again"
    run = run_system(ROBOT[name], out, replay=share_dir() / "bags" / name, timeout=300.0)
    assert run.ok, outputs(run)
    again = report.summarise(report.read_run(out), settle=1.0)
    assert again["samples"] == first["samples"]
    for key in ("tip_error_mm_mean", "tip_error_mm_sd", "min_clearance_mm", "control_rate_hz"):
        assert again[key] == pytest.approx(first[key], rel=1e-9, abs=1e-9), key
    a, b = commands_by_stamp(Path(first["bag"])), commands_by_stamp(out)
    common = sorted(set(a) & set(b))
    assert len(common) > 4000  # the whole run (the recordings differ only in where they stop)
    np.testing.assert_allclose([a[t] for t in common], [b[t] for t in common], rtol=0, atol=1e-9)


def test_a_live_run_replays_to_the_same_metrics(tmp_root: Path) -> None:
    live_bag = tmp_root / "live_lwr_s4"
    live = run_system("lwr", live_bag, scenario="lwr_s4_unexpected", timeout=300.0)
    assert live.ok, outputs(live)
    again_bag = tmp_root / "again_lwr_s4"
    again = run_system("lwr", again_bag, replay=live_bag, timeout=300.0)
    assert again.ok, outputs(again)
    a, b = report.analyse(live_bag), report.analyse(again_bag)
    print(f"live {a}\nreplayed {b}")
    assert abs(a["tip_error_mm_mean"] - b["tip_error_mm_mean"]) < LIVE_VS_REPLAY_TIP_MM
    assert abs(a["min_clearance_mm"] - b["min_clearance_mm"]) < LIVE_VS_REPLAY_CLEARANCE_MM
    assert a["collision_samples"] == b["collision_samples"] == 0


def random_obstacle_bag(path: Path, seed: int, seconds: float = 10.0) -> None:
    """A seeded input bag: a static weld target and three spheres wandering around the arm.

    The spheres move between random waypoints (one a second, at most 0.2 m apart: under
    0.3 m/s), stay 0.2 m away from the target, above the fixed base, and so never block the
    target completely.
    """
    from geometry_msgs.msg import PoseStamped
    from rclpy.serialization import serialize_message
    from visualization_msgs.msg import Marker, MarkerArray

    from reldist_ros.bag.writer import BagWriter
    from reldist_ros.core.config import load_robot
    from reldist_ros.scenarios import along_waypoints

    rng = np.random.default_rng(seed)
    target = load_robot("lwr").targets[0]
    tip = np.array(target.position)

    def allowed(p: np.ndarray) -> bool:
        return (
            np.linalg.norm(p - tip) > 0.2 + 0.05
            and np.linalg.norm(p - (tip + [0, 0, 0.1])) > 0.2 + 0.05
            and 0.35 < p[2] < 0.95
            and np.hypot(p[0], p[1]) > 0.2
        )

    paths = []
    for _ in range(3):
        p = np.array([0.3, rng.choice([-0.4, 0.4]), 0.7])
        points = [p]
        for _ in range(100_000):
            if len(points) >= seconds + 2:
                break
            q = points[-1] + rng.uniform(-0.2, 0.2, 3)
            if allowed(q) and np.linalg.norm(q - points[-1]) <= 0.2:
                points.append(q)
        paths.append(np.array(points))
    with BagWriter(path) as bag:
        bag.add_topic("target", "geometry_msgs/msg/PoseStamped")
        bag.add_topic("obstacles", "visualization_msgs/msg/MarkerArray")
        for i in range(int(seconds * 100)):
            t_ns = i * 10_000_000
            stamp_sec, stamp_ns = divmod(t_ns, 1_000_000_000)
            msg = PoseStamped()
            msg.header.frame_id = "world"
            msg.header.stamp.sec, msg.header.stamp.nanosec = stamp_sec, stamp_ns
            msg.pose.position.x, msg.pose.position.y, msg.pose.position.z = target.position
            o = msg.pose.orientation
            o.x, o.y, o.z, o.w = target.orientation
            bag.write("target", serialize_message(msg), t_ns)
            if i % 2 == 0:
                markers = MarkerArray()
                for k, path_k in enumerate(paths):
                    c = along_waypoints(path_k, 1.0, t_ns * 1e-9)
                    m = Marker(ns="wander", id=k, type=Marker.SPHERE, action=Marker.ADD)
                    m.header.frame_id = "world"
                    m.header.stamp.sec, m.header.stamp.nanosec = stamp_sec, stamp_ns
                    m.pose.position.x, m.pose.position.y, m.pose.position.z = (float(x) for x in c)
                    m.pose.orientation.w = 1.0
                    m.scale.x = m.scale.y = m.scale.z = 0.1
                    markers.markers.append(m)
                bag.write("obstacles", serialize_message(markers), t_ns)


@pytest.mark.parametrize("seed", [1, 2])
def test_random_obstacle_streams_never_touch_the_arm(seed: int, tmp_root: Path) -> None:
    bag_in = tmp_root / f"random_in_{seed}"
    random_obstacle_bag(bag_in, seed)
    out = tmp_root / f"random_out_{seed}"
    run = run_system("lwr", out, replay=bag_in, timeout=300.0)
    assert run.ok, outputs(run)
    metrics = report.analyse(out)
    print(f"random obstacles, seed {seed}: {metrics}")
    assert metrics["collision_samples"] == 0
    assert metrics["min_clearance_mm"] > 0.0
