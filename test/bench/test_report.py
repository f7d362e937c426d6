"""Tests of the report tool on small synthetic LWR bags written with write_bag.

The joint states follow a known trajectory; the target is placed at the FK pose of the pen
tip frame (whose z axis is the pen axis), so the tip error and the orientation offset are
known exactly: 0, a 3 mm displacement, or a 10 deg rotation about the target's x axis.
"""

from __future__ import annotations

import json
import math
import subprocess
import sys
from collections.abc import Callable
from dataclasses import replace
from pathlib import Path
from typing import Any

import numpy as np
import pinocchio as pin
import pytest

from reldist_ros.analysis import metrics, plots, scene
from reldist_ros.analysis.metrics import KEYS, analyse
from reldist_ros.analysis.run import read_run
from reldist_ros.analysis.tracks import ObstacleTrack
from reldist_ros.bag.writer import message_class, write_bag
from reldist_ros.bench.processes import exe_path
from reldist_ros.core.config import GoalSpec, ReportSpec, load_robot
from reldist_ros.core.robot import RobotModel


def report(*args: object) -> subprocess.CompletedProcess[str]:
    """The installed ``report`` command line, as ``ros2 run reldist_ros report ARGS`` runs it."""
    return subprocess.run(
        [str(exe_path("report")), *map(str, args)], capture_output=True, text=True, timeout=300, check=False
    )


REQUIRED = set(KEYS)
OPTIONAL = {
    "bag",
    "robot",
    "samples",
    "settle_s",
    "input_end_s",
    "refused_markers",
    "drive_faults",
    "phases",
    "min_self_clearance_mm",
    "self_collision_samples",
    "motion",
}
PHASE_KEYS = {
    "samples",
    "tip_error_mm_mean",
    "tip_error_mm_sd",
    "tip_error_mm_max",
    "orientation_deg_mean",
    "orientation_deg_max",
    "min_clearance_mm",
    "collision_samples",
}
PNG_MAGIC = b"\x89PNG\r\n\x1a\n"
T0_NS = 3_000_000_000  # [ns] sim time of the first joint state
JS_PERIOD_NS = 10_000_000  # 100 Hz joint states
DURATION_NS = 2_000_000_000  # [ns] 2 s runs

SPEC = load_robot("lwr")
MODEL = RobotModel(SPEC)
HOME = np.array(SPEC.home)


def _t(ns: int) -> Any:
    return message_class("builtin_interfaces/msg/Time")(sec=ns // 10**9, nanosec=ns % 10**9)


def _header(ns: int, frame: str = "") -> Any:
    return message_class("std_msgs/msg/Header")(stamp=_t(ns), frame_id=frame)


def joint_state(
    ns: int, q: np.ndarray, names: tuple[str, ...] = SPEC.joints, velocity: np.ndarray | None = None
) -> Any:
    return message_class("sensor_msgs/msg/JointState")(
        header=_header(ns),
        name=list(names),
        position=np.asarray(q, dtype=np.float64),
        velocity=np.zeros(0) if velocity is None else np.asarray(velocity, dtype=np.float64),
        effort=np.zeros(0),
    )


def pose_stamped(ns: int, p: np.ndarray, rot: np.ndarray) -> Any:
    x, y, z, w = pin.Quaternion(rot).coeffs()
    geo = "geometry_msgs/msg/"
    pose = message_class(geo + "Pose")(
        position=message_class(geo + "Point")(x=float(p[0]), y=float(p[1]), z=float(p[2])),
        orientation=message_class(geo + "Quaternion")(x=float(x), y=float(y), z=float(z), w=float(w)),
    )
    return message_class(geo + "PoseStamped")(header=_header(ns, "world"), pose=pose)


def sphere_marker(
    ns: int,
    key: tuple[str, int],
    centre: np.ndarray,
    diameter: float,
    action: int = 0,
    frame: str = "world",
    kind: int = 2,
) -> Any:
    geo = "geometry_msgs/msg/"
    return message_class("visualization_msgs/msg/Marker")(
        header=_header(ns, frame),
        ns=key[0],
        id=key[1],
        type=kind,
        action=action,
        pose=message_class(geo + "Pose")(
            position=message_class(geo + "Point")(x=centre[0], y=centre[1], z=centre[2]),
            orientation=message_class(geo + "Quaternion")(x=0.0, y=0.0, z=0.0, w=1.0),
        ),
        scale=message_class(geo + "Vector3")(x=diameter, y=diameter, z=diameter),
        color=message_class("std_msgs/msg/ColorRGBA")(r=1.0, g=0.0, b=0.0, a=1.0),
        lifetime=message_class("builtin_interfaces/msg/Duration")(sec=0, nanosec=0),
        frame_locked=False,
        points=[],
        colors=[],
        texture_resource="",
        texture=message_class("sensor_msgs/msg/CompressedImage")(
            header=_header(0), format="", data=np.zeros(0, dtype=np.uint8)
        ),
        uv_coordinates=[],
        text="",
        mesh_resource="",
        mesh_file=message_class("visualization_msgs/msg/MeshFile")(
            filename="", data=np.zeros(0, dtype=np.uint8)
        ),
        mesh_use_embedded_materials=False,
    )


def trajectory(i: int) -> np.ndarray:
    """A smooth joint trajectory around home [rad]."""
    return HOME + 0.15 * np.sin(0.02 * i + np.arange(HOME.size))


def tip_pose(q: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """FK pose of the pen tip frame: its z axis is the pen axis (pen_back -> pen_tip)."""
    m = MODEL.frame_placement(q, "lwr_pen_tip")
    return m[:3, 3].copy(), m[:3, :3].copy()


def rot_x(deg: float) -> np.ndarray:
    a = math.radians(deg)
    c, s = math.cos(a), math.sin(a)
    return np.array([[1.0, 0.0, 0.0], [0.0, c, -s], [0.0, s, c]])


def make_bag(
    path: Path,
    *,
    shift: np.ndarray | None = None,  # [m] world-frame displacement of the target
    rotate_deg: float = 0.0,  # rotation of the target about its own x axis
    clearance: list[float] | None = None,  # [m], one per joint state (cycled)
    command_rate_hz: float = 500.0,
    obstacle: bool = True,
    prefix: str = "/",
    names: tuple[str, ...] = SPEC.joints,
    command_velocity: Callable[[float], np.ndarray] | None = None,  # [rad/s] at t [s] since T0
) -> Path:
    shift = np.zeros(3) if shift is None else shift
    msgs: list[tuple[str, Any, int]] = []
    n = DURATION_NS // JS_PERIOD_NS + 1
    for i in range(n):
        ns = T0_NS + i * JS_PERIOD_NS
        q = trajectory(i)
        msgs.append((prefix + "joint_states", joint_state(ns, q, names), ns))
        p, rot = tip_pose(q)
        msgs.append((prefix + "target", pose_stamped(ns, p + shift, rot @ rot_x(rotate_deg)), ns))
        if clearance is not None:
            value = clearance[i % len(clearance)]
            msgs.append((prefix + "sim/clearance", message_class("std_msgs/msg/Float64")(data=value), ns))
        if obstacle and i % 10 == 0:  # refreshed every 0.1 s, as the scenario node does
            marker = sphere_marker(ns, ("hand", 0), np.array([0.45, 0.2, 0.45]), 0.1)
            markers = message_class("visualization_msgs/msg/MarkerArray")(markers=[marker])
            msgs.append((prefix + "obstacles", markers, ns))
    if command_rate_hz > 0:
        period = round(1e9 / command_rate_hz)
        for k in range(DURATION_NS // period + 1):
            ns = T0_NS + k * period
            v = None if command_velocity is None else command_velocity((ns - T0_NS) * 1e-9)
            msgs.append((prefix + "joint_commands", joint_state(ns, HOME, names, v), ns))
    write_bag(path, msgs)
    return path


@pytest.fixture(scope="module")
def bags(tmp_path_factory: pytest.TempPathFactory) -> dict[str, Path]:
    root = tmp_path_factory.mktemp("report")
    clear = [0.2, 0.1, math.inf, 1.0]
    return {
        "exact": make_bag(root / "exact", clearance=clear),
        "shift": make_bag(root / "shift", shift=np.array([0.003, 0.0, 0.0]), clearance=clear),
        "rotate": make_bag(root / "rotate", rotate_deg=10.0, clearance=clear),
        # Negative early (before the settle time, still counted) and late.
        "collide": make_bag(
            root / "collide", clearance=[0.05] * 20 + [-0.0042] + [0.05] * 150 + [-0.0013] + [0.05] * 30
        ),
    }


def test_exact_target_gives_zero_error(bags: dict[str, Path]) -> None:
    m = analyse(bags["exact"])
    assert m["robot"] == "lwr"
    assert m["tip_error_mm_mean"] == pytest.approx(0.0, abs=1e-6)
    assert m["tip_error_mm_sd"] == pytest.approx(0.0, abs=1e-6)
    assert m["orientation_deg_mean"] == pytest.approx(0.0, abs=1e-6)
    assert m["orientation_deg_sd"] == pytest.approx(0.0, abs=1e-6)
    assert m["duration_s"] == pytest.approx(2.0, abs=1e-9)
    assert m["samples"] == 101  # t = 1.00 ... 2.00 s at 100 Hz
    assert m["settle_s"] == 1.0


def test_displaced_target_gives_its_distance(bags: dict[str, Path]) -> None:
    m = analyse(bags["shift"])
    assert m["tip_error_mm_mean"] == pytest.approx(3.000, abs=1e-3)
    assert m["tip_error_mm_sd"] < 1e-3
    # Both goal vertices move with the target: the desired axis does not change.
    assert m["orientation_deg_mean"] == pytest.approx(0.0, abs=1e-6)


def test_rotated_target_gives_its_angle(bags: dict[str, Path]) -> None:
    m = analyse(bags["rotate"])
    assert m["orientation_deg_mean"] == pytest.approx(10.0, abs=1e-6)
    assert m["orientation_deg_sd"] < 1e-6
    assert m["tip_error_mm_mean"] == pytest.approx(0.0, abs=1e-6)  # the tip vertex has no offset


@pytest.mark.slow
def test_clearance_over_the_whole_run(bags: dict[str, Path]) -> None:
    m = analyse(bags["collide"])
    assert m["collision_samples"] == 2
    assert m["min_clearance_mm"] == pytest.approx(-4.2, abs=1e-9)  # at t = 0.2 s, before settle
    m = analyse(bags["exact"])
    assert m["collision_samples"] == 0
    assert m["min_clearance_mm"] == pytest.approx(100.0)  # +inf samples are ignored by min


@pytest.mark.slow
def test_control_rate_from_command_stamps(bags: dict[str, Path], tmp_path: Path) -> None:
    assert analyse(bags["exact"])["control_rate_hz"] == pytest.approx(500.0, rel=1e-6)
    slow = make_bag(tmp_path / "slow", command_rate_hz=125.0, obstacle=False)
    assert analyse(slow)["control_rate_hz"] == pytest.approx(125.0, rel=1e-6)
    none = make_bag(tmp_path / "none", command_rate_hz=0.0, obstacle=False)
    m = analyse(none)
    assert m["control_rate_hz"] == 0.0
    assert m["min_clearance_mm"] is None  # no sim/clearance topic
    assert m["collision_samples"] == 0


@pytest.mark.slow
def test_settle_selects_samples(bags: dict[str, Path]) -> None:
    assert analyse(bags["exact"], settle=0.0)["samples"] == 201
    assert analyse(bags["exact"], settle=1.5)["samples"] == 51
    m = analyse(bags["exact"], settle=10.0)
    assert m["samples"] == 0
    assert m["tip_error_mm_mean"] is None


def test_latest_target_at_or_before_each_sample(tmp_path: Path) -> None:
    # Static arm; the target is 3 mm off until t = 1.5 s, then exact.
    q = trajectory(0)
    p, rot = tip_pose(q)
    msgs = []
    for i in range(201):
        ns = T0_NS + i * JS_PERIOD_NS
        msgs.append(("/joint_states", joint_state(ns, q), ns))
    msgs.append(("/target", pose_stamped(T0_NS, p + [0.0, 0.003, 0.0], rot), T0_NS))
    t_jump = T0_NS + 1_500_000_000
    msgs.append(("/target", pose_stamped(t_jump, p, rot), t_jump))
    write_bag(tmp_path / "jump", msgs)
    s = read_run(tmp_path / "jump").series
    before = s.t < 1.5 - 1e-9
    assert np.allclose(s.tip_error_mm[before], 3.0, atol=1e-6)
    assert np.allclose(s.tip_error_mm[~before], 0.0, atol=1e-6)


def test_inputs_stamped_on_another_time_line_are_read_at_their_log_times(tmp_path: Path) -> None:
    """A bag recorded on sim time from 0 replayed on the wall clock: its inputs keep their old
    stamps (1-3 s) while the states are stamped on the wall clock. Read at their stamps, the
    3 mm target would be before every state and the run's inputs would end 1.8e9 s before it."""
    wall = 1_798_000_000_000_000_000
    q = trajectory(0)
    p, rot = tip_pose(q)
    msgs = [
        ("/joint_states", joint_state(wall + i * JS_PERIOD_NS, q), wall + i * JS_PERIOD_NS)
        for i in range(201)
    ]
    old = 1_000_000_000 - wall  # the old time line's stamp = log time + old
    msgs.append(("/target", pose_stamped(wall + old, p + [0.0, 0.003, 0.0], rot), wall))
    t_jump = wall + 1_500_000_000
    msgs.append(("/target", pose_stamped(t_jump + old, p, rot), t_jump))
    marker = sphere_marker(t_jump + old, ("hand", 0), np.array([0.45, 0.2, 0.45]), 0.1)
    msgs.append(("/obstacles", message_class("visualization_msgs/msg/MarkerArray")(markers=[marker]), t_jump))
    write_bag(tmp_path / "replayed", msgs)
    run = read_run(tmp_path / "replayed")
    s = run.series
    before = s.t < 1.5 - 1e-9
    assert np.allclose(s.tip_error_mm[before], 3.0, atol=1e-6)
    assert np.allclose(s.tip_error_mm[~before], 0.0, atol=1e-6)
    assert run.input_end == pytest.approx(1.5) and run.obstacles.events[0].t == pytest.approx(1.5)


def test_initial_target_pose_before_the_first_message(tmp_path: Path) -> None:
    # No target topic at all: the robot file's initial pose is the goal (where home's tip is).
    msgs = [
        ("/joint_states", joint_state(T0_NS + i * JS_PERIOD_NS, HOME), T0_NS + i * JS_PERIOD_NS)
        for i in range(3)
    ]
    write_bag(tmp_path / "home", msgs)
    m = analyse(tmp_path / "home", settle=0.0)
    p, _ = tip_pose(HOME)
    expected = 1000.0 * np.linalg.norm(p - np.array(SPEC.target("target").position))
    assert m["tip_error_mm_mean"] == pytest.approx(expected, abs=1e-6)
    assert expected < 1.0  # home's tip is at the initial target


def test_attached_goal_vertex_is_the_robot_point(bags: dict[str, Path]) -> None:
    # Baxter's kind of goal (bottle tip above the cup): the vertex is another robot point.
    goals = (
        GoalSpec("tip", "pen_tip", None, "flange", (0.0, 0.0, 0.0), 1.0, 10.0, 0.0),
        GoalSpec("axis", "pen_back", None, "elbow", (0.0, 0.0, 0.0), 0.1, 10.0, 0.0),
    )
    spec = replace(SPEC, goals=goals, report=ReportSpec("tip", "axis"))
    run = read_run(bags["exact"], robot=spec)
    pos = np.array([MODEL.compute(q).positions for q in run.q])
    idx = SPEC.point_index
    expected = 1000.0 * np.linalg.norm(pos[:, idx("pen_tip")] - pos[:, idx("flange")], axis=1)
    assert np.allclose(run.series.tip_error_mm, expected, atol=1e-9)
    tool = pos[:, idx("pen_tip")] - pos[:, idx("pen_back")]
    desired = pos[:, idx("flange")] - pos[:, idx("elbow")]
    cos = (
        np.einsum("ij,ij->i", tool, desired) / np.linalg.norm(tool, axis=1) / np.linalg.norm(desired, axis=1)
    )
    angle = np.degrees(np.arccos(np.clip(cos, -1, 1)))
    assert angle.min() > 5.0  # not a degenerate (parallel) case
    assert np.allclose(run.series.orientation_deg, angle, atol=1e-6)


def test_namespaced_topics(tmp_path: Path) -> None:
    bag = make_bag(tmp_path / "ns", shift=np.array([0.0, 0.0, 0.003]), clearance=[-0.001], prefix="/cell/")
    m = analyse(bag)
    assert m["tip_error_mm_mean"] == pytest.approx(3.0, abs=1e-6)
    assert m["collision_samples"] == 201
    assert m["control_rate_hz"] == pytest.approx(500.0)


@pytest.mark.slow
def test_json_output_keys(bags: dict[str, Path]) -> None:
    r = report(str(bags["shift"]), "--json", "--no-plots")
    assert r.returncode == 0, r.stderr[-2000:]
    out = json.loads(r.stdout)
    assert isinstance(out, dict)
    assert REQUIRED <= set(out) <= REQUIRED | OPTIONAL
    assert out["tip_error_mm_mean"] == pytest.approx(3.0, abs=1e-3)
    r = report(str(bags["exact"]), str(bags["rotate"]), "--json", "--no-plots", "--settle", "0.5")
    assert r.returncode == 0, r.stderr[-2000:]
    out = json.loads(r.stdout)
    assert isinstance(out, list) and len(out) == 2
    for row in out:
        assert REQUIRED <= set(row) <= REQUIRED | OPTIONAL
        assert row["settle_s"] == 0.5
    assert out[1]["orientation_deg_mean"] == pytest.approx(10.0, abs=1e-6)


def test_text_output(bags: dict[str, Path]) -> None:
    r = report(str(bags["collide"]), "--no-plots")
    assert r.returncode == 0, r.stderr[-2000:]
    out = r.stdout
    assert "settle" in out and "approach from home" in out
    assert "collision samples   2" in out
    assert "500.0 Hz" in out


def _assert_png(path: Path) -> None:
    assert path.is_file(), path
    data = path.read_bytes()
    assert len(data) > 1000 and data.startswith(PNG_MAGIC), path


@pytest.mark.slow
def test_plots_are_png(bags: dict[str, Path], tmp_path: Path) -> None:
    out = tmp_path / "plots"
    r = report(str(bags["exact"]), str(bags["collide"]), "--out", str(out))
    assert r.returncode == 0, r.stderr[-2000:]
    text = r.stdout
    expected = [out / f"report_{kind}.png" for kind in ("tip_error", "orientation", "clearance")]
    expected += [out / "exact_snapshot.png", out / "collide_snapshot.png"]
    for path in expected:
        _assert_png(path)
        assert str(path) in text
    # JSON mode keeps stdout pure JSON (PyBullet prints on connect): the paths go to stderr.
    r = report(str(bags["shift"]), "--json", "--out", str(out))
    assert r.returncode == 0, r.stderr[-2000:]
    captured = r
    json.loads(captured.stdout)
    _assert_png(out / "shift_snapshot.png")
    assert str(out / "shift_tip_error.png") in captured.stderr


@pytest.mark.slow
def test_plots_beside_the_bag(tmp_path: Path) -> None:
    bag = make_bag(tmp_path / "alone", command_rate_hz=0.0, obstacle=False)
    r = report(str(bag))
    assert r.returncode == 0, r.stderr[-2000:]
    for kind in ("tip_error", "orientation", "clearance", "snapshot"):
        _assert_png(tmp_path / f"alone_{kind}.png")


def test_snapshot_edges_at_closest_approach(bags: dict[str, Path]) -> None:
    run = read_run(bags["collide"])
    i, what = metrics.closest_approach(run)
    assert what == "closest approach"
    assert run.series.t[i] == pytest.approx(0.2)  # the -4.2 mm sample
    _, goal_edges, obstacle_edges = scene.snapshot_edges(run, i)
    assert len(goal_edges) == len(SPEC.goals)
    assert obstacle_edges  # the hand sphere is within the influence distance of the arm
    centre = np.array([0.45, 0.2, 0.45])
    assert all(np.allclose(b, centre) for _, b in obstacle_edges)
    no_obstacle = read_run(bags["exact"])
    assert metrics.closest_approach(replace(no_obstacle, obstacles=ObstacleTrack(())))[0] == 200


def test_camera_projection_centre() -> None:
    import pybullet as pb

    view = pb.computeViewMatrixFromYawPitchRoll([0.3, 0.1, 0.4], 2.0, 30.0, -20.0, 0.0, 2)
    proj = pb.computeProjectionMatrixFOV(50.0, 4 / 3, 0.05, 10.0)
    cam = scene.Camera(tuple(view), tuple(proj), 640, 480)
    px, front = cam.project(np.array([[0.3, 0.1, 0.4], [0.3, 0.1, 1.4]]))
    assert front.all()
    assert np.allclose(px[0], [320.0, 240.0], atol=1e-6)
    assert px[1, 1] < 240.0  # up in the world is up in the image


@pytest.mark.parametrize(
    ("case", "message"),
    [
        ("missing", "bag not found"),
        ("no_states", "no joint_states"),
        ("unknown_robot", "robot not identifiable"),
    ],
)
def test_errors_exit_2(case: str, message: str, tmp_path: Path) -> None:
    bag = tmp_path / case
    if case == "no_states":
        write_bag(bag, [("/sim/clearance", message_class("std_msgs/msg/Float64")(data=1.0), 1)])
    elif case == "unknown_robot":
        make_bag(bag, names=tuple(f"other_{j}" for j in SPEC.joints), command_rate_hz=0.0, obstacle=False)
    r = report(str(bag), "--no-plots")
    assert r.returncode == 2, r.stderr[-2000:]
    err = r.stderr.strip()
    assert message in err
    assert len(err.splitlines()) == 1


def test_executable_error_is_one_line(tmp_path: Path) -> None:
    proc = report(tmp_path / "nope")
    assert proc.returncode == 2
    assert "Traceback" not in proc.stderr
    assert proc.stderr.strip().splitlines()[-1].startswith("report: error: bag not found")


def test_snapshot_without_the_sim_world(
    bags: dict[str, Path], tmp_path: Path, monkeypatch: pytest.MonkeyPatch
) -> None:
    # reldist_ros.sim.world not importable: the snapshot loads the URDF into PyBullet itself.
    monkeypatch.setitem(sys.modules, "reldist_ros.sim.world", None)
    run = read_run(bags["collide"])
    _assert_png(plots.plot_snapshot(run, tmp_path / "bare.png"))


def test_baxter_is_identified_and_its_attached_goals_are_met_at_home(tmp_path: Path) -> None:
    # Baxter's joint_states carry every URDF joint (head, grippers): its 14 arm joints match.
    spec = load_robot("baxter")
    names = RobotModel(spec).urdf_joint_names
    home = dict(zip(spec.joints, spec.home, strict=True))
    q = np.array([home.get(n, 0.0) for n in names])
    msgs = [
        ("/joint_states", joint_state(T0_NS + i * JS_PERIOD_NS, q, names), T0_NS + i * JS_PERIOD_NS)
        for i in range(5)
    ]
    write_bag(tmp_path / "baxter", msgs)
    m = analyse(tmp_path / "baxter", settle=0.0)
    assert m["robot"] == "baxter"
    assert m["tip_error_mm_mean"] < 1.0  # the robot file: every goal is met at home
    assert m["orientation_deg_mean"] < 1.0


def test_sim_time_run_counts_stamp_zero_and_ends_with_its_input(tmp_path: Path) -> None:
    """On sim time (a /clock topic) stamps start at 0; the metrics stop at the last input."""
    clock = message_class("rosgraph_msgs/msg/Clock")
    msgs: list[tuple[str, Any, int]] = []
    input_end_ns = 1_500_000_000
    for i in range(201):  # 0 ... 2 s at 100 Hz; the arm keeps moving after the input ended
        ns = i * JS_PERIOD_NS
        q = trajectory(i)
        msgs.append(("/clock", clock(clock=_t(ns)), ns))
        msgs.append(("/joint_states", joint_state(ns, q), ns + 1000))  # logged a little late
        if ns <= input_end_ns:
            p, rot = tip_pose(q)
            msgs.append(("/target", pose_stamped(ns, p, rot), max(0, ns - 400_000_000)))  # sent early
    for k in range(1001):
        ns = k * 2_000_000
        msgs.append(("/joint_commands", joint_state(ns, HOME), ns + 3_000_000))
    bag = tmp_path / "sim_time"
    write_bag(bag, msgs)
    run = read_run(bag)
    assert run.input_end == pytest.approx(1.5)
    assert run.series.t[0] == 0.0 and run.t0_ns == 0  # the stamp-0 state is at 0, not its log time
    m = metrics.summarise(run, settle=1.0)
    assert m["samples"] == 51  # 1.00 ... 1.50 s
    assert m["tip_error_mm_mean"] == pytest.approx(0.0, abs=1e-6)  # the tail after 1.5 s is left out
    assert m["control_rate_hz"] == pytest.approx(500.0, rel=1e-12)  # from the stamps, 0 included
    assert analyse(bag, settle=1.0)["duration_s"] == pytest.approx(2.0)
    assert m["input_end_s"] == pytest.approx(1.5)


def test_a_state_published_again_is_one_sample(tmp_path: Path) -> None:
    msgs: list[tuple[str, Any, int]] = []
    for i in range(201):
        ns = T0_NS + i * JS_PERIOD_NS
        repeats = 3 if i in (120, 150) else 1  # a lock-step sim waiting for its answer
        for k in range(repeats):
            msgs.append(("/joint_states", joint_state(ns, trajectory(i)), ns + k * 100_000_000))
    bag = tmp_path / "repeats"
    write_bag(bag, msgs)
    run = read_run(bag)
    assert len(run.series.t) == 201 and np.all(np.diff(run.series.t) > 0)
    assert analyse(bag)["samples"] == 101


def markers(*items: Any) -> Any:
    return message_class("visualization_msgs/msg/MarkerArray")(markers=list(items))


def test_phases_before_during_and_after_the_obstacle(tmp_path: Path) -> None:
    """A static arm; the target is 3 mm off while a sphere is present (0.8-1.4 s), 2 mm off
    until 1.7 s after it left, then exact; clearance 200 mm, -2 mm during, 300 mm after."""
    q = trajectory(0)
    p, rot = tip_pose(q)
    msgs: list[tuple[str, Any, int]] = []
    centre = np.array([0.45, 0.2, 0.45])
    for i in range(201):  # 0 ... 2 s
        ns = T0_NS + i * JS_PERIOD_NS
        t = i * 0.01
        msgs.append(("/joint_states", joint_state(ns, q), ns))
        during = 80 <= i <= 140
        shift = 0.003 if during else (0.002 if 140 < i < 170 else 0.0)
        msgs.append(("/target", pose_stamped(ns, p + [shift, 0.0, 0.0], rot), ns))
        value = -0.002 if 100 <= i <= 110 else (0.2 if t < 0.8 else (0.1 if during else 0.3))
        msgs.append(("/sim/clearance", message_class("std_msgs/msg/Float64")(data=value), ns))
        if 80 <= i <= 140 and i % 2 == 0:  # at 50 Hz
            msgs.append(("/obstacles", markers(sphere_marker(ns, ("hand", 0), centre, 0.1)), ns))
        if i == 141:
            msgs.append(("/obstacles", markers(sphere_marker(ns, ("hand", 0), centre, 0.1, action=2)), ns))
    bag = tmp_path / "phases"
    write_bag(bag, msgs)
    m = analyse(bag, settle=0.5)
    ph = m["phases"]
    assert ph["obstacle_from_s"] == pytest.approx(0.8) and ph["obstacle_to_s"] == pytest.approx(1.4)
    before, during, after = ph["before"], ph["during"], ph["after"]
    for row in (before, during, after):
        assert set(row) >= PHASE_KEYS
    assert before["samples"] == 30  # 0.50 ... 0.79 s (settle 0.5)
    assert during["samples"] == 61  # 0.80 ... 1.40 s
    assert after["samples"] == 60  # 1.41 ... 2.00 s
    assert before["tip_error_mm_mean"] == pytest.approx(0.0, abs=1e-6)
    assert during["tip_error_mm_mean"] == pytest.approx(3.0, abs=1e-6)
    assert during["tip_error_mm_max"] == pytest.approx(3.0, abs=1e-6)
    assert after["tip_error_mm_max"] == pytest.approx(2.0, abs=1e-6)
    assert after["tip_error_mm_mean"] == pytest.approx(2.0 * 29 / 60, abs=1e-6)  # 1.41 ... 1.69 s
    assert after["recovered_s"] == pytest.approx(1.70 - 1.40)
    # Clearance from the start of the run (before settle too), as the whole-run figure.
    assert before["min_clearance_mm"] == pytest.approx(200.0)
    assert during["min_clearance_mm"] == pytest.approx(-2.0)
    assert during["collision_samples"] == 11
    assert after["min_clearance_mm"] == pytest.approx(300.0) and after["collision_samples"] == 0
    assert m["collision_samples"] == 11  # the whole run agrees
    assert m["tip_error_mm_mean"] == pytest.approx((61 * 3.0 + 29 * 2.0) / 151, abs=1e-6)


@pytest.mark.slow
def test_phases_text_block(tmp_path: Path, bags: dict[str, Path]) -> None:
    r = report(str(bags["collide"]), "--no-plots")
    assert r.returncode == 0, r.stderr[-2000:]
    out = r.stdout
    # make_bag's sphere is refreshed every 0.1 s, within the LWR's 1 s obstacle timeout: always present.
    assert "by phase (obstacles present 0.00-2.00 s)" in out
    assert "before  no samples" in out
    assert "during  tip" in out and "collision samples 2" in out
    m = analyse(bags["collide"])
    assert m["phases"]["during"]["collision_samples"] == 2
    assert m["phases"]["after"]["samples"] == 0


def test_no_obstacle_no_phases(tmp_path: Path) -> None:
    bag = make_bag(tmp_path / "free", obstacle=False, clearance=[1.0])
    m = analyse(bag)
    assert m["phases"] is None
    assert m["refused_markers"] == 0


def test_an_obstacle_timed_out_ends_its_phase(tmp_path: Path) -> None:
    # One marker at 0.3 s, never refreshed: an obstacle_timeout of 1 s removes it at 1.3 s.
    msgs: list[tuple[str, Any, int]] = []
    for i in range(201):
        ns = T0_NS + i * JS_PERIOD_NS
        msgs.append(("/joint_states", joint_state(ns, HOME), ns))
    ns = T0_NS + 300_000_000
    msgs.append(("/obstacles", markers(sphere_marker(ns, ("hand", 0), np.array([0.4, 0.3, 0.5]), 0.1)), ns))
    write_bag(tmp_path / "timeout", msgs)
    run = read_run(tmp_path / "timeout")
    assert run.obstacles.timeout == 0.0  # the sim's default: obstacles never time out
    assert metrics.phases(replace(run, input_end=2.0))["obstacle_to_s"] == pytest.approx(2.0)
    run = replace(run, input_end=2.0, obstacles=ObstacleTrack(run.obstacles.events, 1.0))
    ph = metrics.phases(run)
    assert ph is not None
    assert ph["obstacle_from_s"] == pytest.approx(0.3) and ph["obstacle_to_s"] == pytest.approx(1.3)
    live = run.obstacles.present(run.series.t)
    expected = [bool(run.obstacles.at(float(t))) for t in run.series.t]
    assert live.tolist() == expected


@pytest.mark.parametrize(
    ("case", "refused"),
    [
        ("other_frame", 1),  # frame "map", not the world frame
        ("arrow", 1),  # type ARROW (0): no obstacle shape (CUBE, CYLINDER are: issue #20)
        ("zero_radius", 1),
        ("huge_radius", 1),  # beyond MAX_OBSTACLE_RADIUS
        ("nan_centre", 1),
        ("duplicate_key", 2),  # the same key twice in one message: both refused
    ],
)
def test_markers_the_controller_refuses_are_no_obstacles(tmp_path: Path, case: str, refused: int) -> None:
    """The report validates markers as the controller does (inputs.markers_to_updates)."""
    from reldist_ros.core.space import MAX_OBSTACLE_RADIUS
    from reldist_ros.nodes.inputs import markers_to_updates

    good = np.array([0.4, 0.3, 0.5])
    bad = {
        "other_frame": [sphere_marker(T0_NS, ("hand", 0), good, 0.1, frame="map")],
        "arrow": [sphere_marker(T0_NS, ("hand", 0), good, 0.1, kind=0)],
        "zero_radius": [sphere_marker(T0_NS, ("hand", 0), good, 0.0)],
        "huge_radius": [sphere_marker(T0_NS, ("hand", 0), good, 2.0 * MAX_OBSTACLE_RADIUS + 0.01)],
        "nan_centre": [sphere_marker(T0_NS, ("hand", 0), np.array([0.4, math.nan, 0.5]), 0.1)],
        "duplicate_key": [
            sphere_marker(T0_NS, ("hand", 0), good, 0.1),
            sphere_marker(T0_NS, ("hand", 0), good + 0.1, 0.1),
        ],
    }[case]
    # The controller's own check refuses them (the same function, so the same answer).
    updates, errors = markers_to_updates(markers(*bad), "world")
    assert updates == [] and errors
    msgs: list[tuple[str, Any, int]] = []
    for i in range(201):
        ns = T0_NS + i * JS_PERIOD_NS
        msgs.append(("/joint_states", joint_state(ns, HOME), ns))
        msgs.append(("/sim/clearance", message_class("std_msgs/msg/Float64")(data=1.0), ns))
        if i % 10 == 0:
            # A good sphere in the same message is kept: it is judged on its own.
            extra = [sphere_marker(ns, ("other", 1), np.array([0.3, -0.4, 0.6]), 0.1)] if i >= 150 else []
            msgs.append(("/obstacles", markers(*bad, *extra), ns))
    bag = tmp_path / case
    write_bag(bag, msgs)
    run = read_run(bag)
    m = metrics.summarise(run)
    assert m["refused_markers"] == refused * 21
    assert m["phases"]["obstacle_from_s"] == pytest.approx(1.5)  # only the good sphere counts
    assert set(run.obstacles.at(1.0)) == set()
    assert set(run.obstacles.at(1.6)) == {("other", 1)}
    if case == "other_frame":  # in the controller's frame, it is an obstacle
        accepted = read_run(bag, world_frame="map")
        assert set(accepted.obstacles.at(1.0)) == {("hand", 0)}


def test_targets_the_controller_refuses_are_not_goals(tmp_path: Path) -> None:
    """A target in another frame or with a non-unit quaternion is dropped, as the controller does."""
    q = trajectory(0)
    p, rot = tip_pose(q)
    msgs: list[tuple[str, Any, int]] = []
    for i in range(201):
        ns = T0_NS + i * JS_PERIOD_NS
        msgs.append(("/joint_states", joint_state(ns, q), ns))
    msgs.append(("/target", pose_stamped(T0_NS, p, rot), T0_NS))  # exact
    bad_frame = pose_stamped(T0_NS + 500_000_000, p + [0.003, 0.0, 0.0], rot)
    bad_frame.header.frame_id = "map"
    msgs.append(("/target", bad_frame, T0_NS + 500_000_000))
    scaled = pose_stamped(T0_NS + 1_000_000_000, p + [0.003, 0.0, 0.0], rot)
    o = scaled.pose.orientation
    o.x, o.y, o.z, o.w = 0.9 * o.x, 0.9 * o.y, 0.9 * o.z, 0.9 * o.w  # |q| = 0.9: refused
    msgs.append(("/target", scaled, T0_NS + 1_000_000_000))
    write_bag(tmp_path / "bad_targets", msgs)
    m = analyse(tmp_path / "bad_targets", settle=0.0)
    assert m["tip_error_mm_mean"] == pytest.approx(0.0, abs=1e-6)  # neither bad pose was taken
    # With "map" as the world frame only the second is taken (from 0.5 s on: 3 mm off).
    shifted = analyse(tmp_path / "bad_targets", settle=0.5, world_frame="map")
    assert shifted["tip_error_mm_mean"] == pytest.approx(3.0, abs=1e-6)


def test_a_command_sent_again_is_one_command(tmp_path: Path) -> None:
    """The controller re-sends its answer when a lock-step sim re-publishes the state it waits on."""
    msgs: list[tuple[str, Any, int]] = []
    for i in range(201):
        ns = T0_NS + i * JS_PERIOD_NS
        msgs.append(("/joint_states", joint_state(ns, HOME), ns))
    for k in range(1001):  # 500 Hz over 2 s, some answers sent three times
        ns = T0_NS + k * 2_000_000
        for again in range(3 if k % 100 == 7 else 1):
            msgs.append(("/joint_commands", joint_state(ns, HOME), ns + again * 100_000_000))
    write_bag(tmp_path / "resent", msgs)
    assert analyse(tmp_path / "resent")["control_rate_hz"] == pytest.approx(500.0, rel=1e-12)


@pytest.mark.slow
def test_arm_to_arm_clearance_over_the_run_and_by_phase(tmp_path: Path) -> None:
    """Baxter: sim/self_clearance is 150 mm before a hand, 40 mm (and -1 mm once) while it is
    between the arms (0.8-1.4 s), 120 mm after; the LWR bags have no such topic (None)."""
    spec = load_robot("baxter")
    names = RobotModel(spec).urdf_joint_names
    home = dict(zip(spec.joints, spec.home, strict=True))
    q = np.array([home.get(n, 0.0) for n in names])
    f64 = message_class("std_msgs/msg/Float64")
    msgs: list[tuple[str, Any, int]] = []
    for i in range(201):
        ns = T0_NS + i * JS_PERIOD_NS
        msgs.append(("/joint_states", joint_state(ns, q, names), ns))
        during = 80 <= i <= 140
        own = 0.15 if i < 80 else (0.04 if during else 0.12)
        msgs.append(("/sim/self_clearance", f64(data=-0.001 if i == 100 else own), ns))
        msgs.append(("/sim/clearance", f64(data=0.3), ns))
        if during and i % 2 == 0:
            msgs.append(
                ("/obstacles", markers(sphere_marker(ns, ("hand", 0), np.array([0.6, 0.0, 0.3]), 0.1)), ns)
            )
        if i == 141:
            marker = sphere_marker(ns, ("hand", 0), np.array([0.6, 0.0, 0.3]), 0.1, action=2)
            msgs.append(("/obstacles", markers(marker), ns))
    bag = tmp_path / "arms"
    write_bag(bag, msgs)
    m = analyse(bag, settle=0.0)
    assert m["min_self_clearance_mm"] == pytest.approx(-1.0) and m["self_collision_samples"] == 1
    ph = m["phases"]
    assert ph["before"]["min_self_clearance_mm"] == pytest.approx(150.0)
    assert ph["during"]["min_self_clearance_mm"] == pytest.approx(-1.0)
    assert ph["after"]["min_self_clearance_mm"] == pytest.approx(120.0)
    r = report(str(bag), "--no-plots", "--settle", "0")
    assert r.returncode == 0, r.stderr[-2000:]
    out = r.stdout
    assert "arm-arm clearance   -1.0 mm, 1 samples < 0" in out and "arm-arm 120.0 mm" in out
    lwr = analyse(make_bag(tmp_path / "lwr", clearance=[0.2]))
    assert lwr["min_self_clearance_mm"] is None and lwr["phases"]["during"]["min_self_clearance_mm"] is None


# --------------------------------------------------------------------------------------------
# Commanded motion (reldist_ros.analysis.motion in the report), the motion figure, the clearance
# plot's zoom and d_s, the obstacles of the snapshot

COMMAND_DT = 0.002  # [s] make_bag's commands at 500 Hz


def smooth_velocity(t: float) -> np.ndarray:
    """[rad/s] |a| <= 0.3 pi rad/s^2: far below the reversal step."""
    return 0.3 * np.sin(math.pi * t + np.arange(len(SPEC.joints)))


def chattering_velocity(t: float, on: tuple[float, float] = (-math.inf, math.inf)) -> np.ndarray:
    """smooth_velocity, joint 3 alternating +-0.03 rad/s every command inside ``on``: +-30 rad/s^2."""
    v = smooth_velocity(t)
    if on[0] - 1e-9 <= t <= on[1] + 1e-9:
        v[2] += 0.03 if round(t / COMMAND_DT) % 2 == 0 else -0.03
    return v


@pytest.mark.slow
def test_a_chattering_command_reverses_and_a_smooth_one_does_not(tmp_path: Path) -> None:
    smooth = make_bag(tmp_path / "smooth", obstacle=False, command_velocity=smooth_velocity)
    chatter = make_bag(tmp_path / "chatter", obstacle=False, command_velocity=chattering_velocity)
    m = analyse(smooth)["motion"]
    assert m["joints"] == list(SPEC.joints)
    assert m["run"]["reversals_total"] == 0 and m["run"]["reversal_rate"] == 0.0
    assert m["run"]["peak_accel"] < 0.3 * math.pi + 1e-6
    assert m["a_max"] == RobotModel(SPEC).a_max.tolist() and m["phases"] is None
    c = analyse(chatter)["motion"]["run"]
    assert c["reversals_total"] > 0
    # Every one of its 1000 steps is a +-60 rad/s^2 swing about the smooth motion.
    assert c["reversals"][2] == 999 and c["reversal_rate_joint"] == SPEC.joints[2]
    assert c["reversal_rate"] == pytest.approx(999 / 2.0)
    assert c["peak_accel"] == pytest.approx(30.0, abs=1.0) and c["peak_accel_joint"] == SPEC.joints[2]
    assert c["peak_accel_ratio"] == pytest.approx(c["peak_accel"] / 15.0)
    r = report(str(chatter), "--no-plots")
    assert r.returncode == 0, r.stderr[-2000:]
    out = r.stdout
    assert "commanded motion" in out and "499.5/s (joint 3), 999 in all" in out
    assert "a_max 15/15/15/15/20/20/20 rad/s^2" in out


def test_commanded_motion_by_phase(tmp_path: Path) -> None:
    """Chatter only while the sphere is present (0.8-1.4 s): the phases before and after have none."""
    msgs: list[tuple[str, Any, int]] = []
    centre = np.array([0.45, 0.2, 0.45])
    p, rot = tip_pose(HOME)
    for i in range(201):
        ns = T0_NS + i * JS_PERIOD_NS
        msgs.append(("/joint_states", joint_state(ns, HOME), ns))
        msgs.append(("/target", pose_stamped(ns, p, rot), ns))  # the input goes on to 2 s
        if 80 <= i <= 140 and i % 2 == 0:
            msgs.append(("/obstacles", markers(sphere_marker(ns, ("hand", 0), centre, 0.1)), ns))
        if i == 141:
            msgs.append(("/obstacles", markers(sphere_marker(ns, ("hand", 0), centre, 0.1, action=2)), ns))
    for k in range(1001):
        ns = T0_NS + k * 2_000_000
        v = chattering_velocity(k * COMMAND_DT, on=(0.8, 1.4))
        msgs.append(("/joint_commands", joint_state(ns, HOME, velocity=v), ns))
    write_bag(tmp_path / "phased", msgs)
    mo = analyse(tmp_path / "phased")["motion"]
    ph = mo["phases"]
    assert ph["before"]["reversals_total"] == 0 and ph["after"]["reversals_total"] == 0
    assert ph["during"]["reversals"][2] == 299  # 0.80 ... 1.40 s: 301 commands, 300 steps
    assert ph["before"]["samples"] + ph["during"]["samples"] + ph["after"]["samples"] == 1001
    assert ph["during"]["samples"] == 301
    assert ph["before"]["peak_accel"] < 1.0 and ph["during"]["peak_accel"] > 25.0
    # The run's figure counts the two steps across the edges of "during" too.
    assert mo["run"]["reversals"][2] == 299 + 2


@pytest.mark.slow
def test_motion_figure_only_with_command_velocities(tmp_path: Path) -> None:
    bag = make_bag(tmp_path / "moving", command_velocity=chattering_velocity, clearance=[0.05, 0.04])
    r = report(str(bag), "--out", str(tmp_path / "plots"))
    assert r.returncode == 0, r.stderr[-2000:]
    _assert_png(tmp_path / "plots" / "moving_motion.png")
    plain = make_bag(tmp_path / "still", clearance=[0.05])  # joint_commands without velocities
    r = report(str(plain), "--out", str(tmp_path / "plots"))
    assert r.returncode == 0, r.stderr[-2000:]
    assert not (tmp_path / "plots" / "still_motion.png").exists()
    assert metrics.summarise(read_run(plain))["motion"] is None


@pytest.mark.slow
def test_clearance_plot_zooms_on_the_closest_approach_and_marks_d_s(tmp_path: Path) -> None:
    from matplotlib.figure import Figure

    bag = make_bag(tmp_path / "near", clearance=[0.5] * 100 + [0.031] + [1.0] * 100)
    run = read_run(bag)
    ax = Figure().add_subplot()
    plots._clearance_guides(ax, [run])
    assert ax.get_ylim() == pytest.approx((0.0, 31.0 + 200.0))
    d_s = [line for line in ax.get_lines() if str(line.get_label()).startswith("d_s = 20 mm")]
    assert len(d_s) == 1 and "default" in str(d_s[0].get_label())
    assert d_s[0].get_ydata()[0] == pytest.approx(20.0)
    # Below zero: 10 mm under the deepest sample.
    ax = Figure().add_subplot()
    plots._clearance_guides(ax, [read_run(make_bag(tmp_path / "deep", clearance=[0.2, -0.004]))])
    assert ax.get_ylim() == pytest.approx((-14.0, 196.0))


def test_a_sphere_is_drawn_with_its_projected_radius() -> None:
    import pybullet as pb

    target = [0.3, 0.1, 0.4]
    view = pb.computeViewMatrixFromYawPitchRoll(target, 2.0, 30.0, -20.0, 0.0, 2)
    proj = pb.computeProjectionMatrixFOV(50.0, 4 / 3, 0.05, 10.0)
    cam = scene.Camera(tuple(view), tuple(proj), 640, 480)
    image = cam.circle(np.array(target), 0.1)
    assert image is not None
    (x, y), r_px = image
    assert (x, y) == pytest.approx((320.0, 240.0), abs=1e-3)  # float32 matrices
    assert r_px == pytest.approx(240.0 / math.tan(math.radians(25.0)) * 0.1 / 2.0, rel=1e-3)


def test_obstacle_spans_follow_the_samples(tmp_path: Path) -> None:
    msgs: list[tuple[str, Any, int]] = []
    centre = np.array([0.45, 0.2, 0.45])
    for i in range(201):
        ns = T0_NS + i * JS_PERIOD_NS
        msgs.append(("/joint_states", joint_state(ns, HOME), ns))
        for on, off in ((20, 50), (120, 160)):
            if i in (on, off):
                action = 0 if i == on else 2  # ADD, DELETE
                msgs.append(("/obstacles", markers(sphere_marker(ns, ("hand", 0), centre, 0.1, action)), ns))
    write_bag(tmp_path / "twice", msgs)
    spans = plots._obstacle_spans(read_run(tmp_path / "twice"))
    np.testing.assert_allclose(spans, [(0.2, 0.49), (1.2, 1.59)], atol=1e-9)


@pytest.fixture(scope="module")
def shipped_run(tmp_path_factory: pytest.TempPathFactory) -> Path:
    """bags/lwr_s4_unexpected (inputs only) replayed into the sim and the controller, recorded.

    The shipped bags hold only the input topics; a run needs the system (processes, as
    test_system.py starts them; some 20 s in lock-step). Made once per session
    (test/shipped_runs.py): test_system.py asserts the paper's figures on the same recording.
    """
    from shipped_runs import shipped_replay

    from reldist_ros.bench.processes import NotBuiltError, exe_path

    try:
        for exe in ("sim", "controller", "replay", "record"):
            exe_path(exe)
    except NotBuiltError as exc:
        pytest.fail(str(exc))
    return shipped_replay("lwr_s4_unexpected", "lwr", tmp_path_factory.mktemp("shipped"))


@pytest.mark.slow
@pytest.mark.timeout(600)
@pytest.mark.xdist_group("lwr_s4_unexpected")  # in the worker of test_system's (one recording)
def test_report_of_a_shipped_bag_run(shipped_run: Path, tmp_path: Path) -> None:
    r = report(str(shipped_run), "--out", str(tmp_path))
    assert r.returncode == 0, r.stderr[-2000:]
    for kind in ("tip_error", "orientation", "clearance", "snapshot", "motion"):
        _assert_png(tmp_path / f"lwr_s4_unexpected_{kind}.png")
    m = analyse(shipped_run)
    mo = m["motion"]
    assert mo is not None and mo["phases"] is not None
    rows = [mo["run"], *(mo["phases"][p] for p in metrics.PHASES)]
    for row in rows:
        assert row is not None
        for key in ("peak_accel", "peak_accel_ratio", "jerk_p99", "jerk_max", "reversal_rate"):
            assert math.isfinite(row[key]) and row[key] >= 0.0, key
    assert mo["run"]["samples"] > 5000  # 13 s at 500 Hz
    assert math.isfinite(m["min_clearance_mm"])


def test_a_start_over_from_the_joints_velocity_is_judged_as_the_drive_judges_it(tmp_path: Path) -> None:
    """The report's "as the drive" peak: each command against the last, or the state it answers.

    Joint 1 ramps at 0.8 a_max to 0.4 rad/s; then a state shows it at rest (something stopped
    the arm: a contact, the drive's own hold), and the stream starts over from there at 0.8 a_max.
    Differenced, the start-over reads (0.4 - 0.8 a dt) / dt; the drive, which judges a command
    continuous with the joints' motion as one it can follow, 0.8 x a_max.
    """
    from reldist_ros.analysis.metrics import joint_limits

    a = float(joint_limits(SPEC)[1][0])
    dt_ns = 2_000_000
    msgs: list[tuple[str, Any, int]] = []
    v = np.zeros(len(SPEC.joints))
    measured = v.copy()
    stopped_at = int(np.ceil(0.4 / (0.8 * a * 0.002))) + 20
    for i in range(stopped_at + 40):
        ns = T0_NS + i * dt_ns
        if i == stopped_at:
            measured[0] = 0.0
            v[0] = 0.0  # the start-over
        msgs.append(("/joint_states", joint_state(ns, HOME, velocity=measured.copy()), ns))
        v[0] = min(v[0] + 0.8 * a * 0.002, 0.4)
        msgs.append(("/joint_commands", joint_state(ns, HOME, velocity=v.copy()), ns))
        measured = v.copy()  # the next state shows the command carried out
    write_bag(tmp_path / "started_over", msgs)
    mo = analyse(tmp_path / "started_over")["motion"]
    assert mo["run"]["peak_accel_ratio"] == pytest.approx((0.4 - 0.8 * a * 0.002) / 0.002 / a)
    assert mo["drive_peak_ratio"] == pytest.approx(0.8, rel=1e-6)
    # Without the states' velocities the drive's figure is not made up.
    plain = [
        (topic, joint_state(ns, HOME), ns) if topic == "/joint_states" else (topic, m, ns)
        for topic, m, ns in msgs
    ]
    write_bag(tmp_path / "no_velocities", plain)
    assert analyse(tmp_path / "no_velocities")["motion"]["drive_peak_ratio"] is None


def status(ns: int, **values: str) -> Any:
    """A DiagnosticArray of one status with ``values``, as the sim publishes on sim/status."""
    dm = "diagnostic_msgs/msg/"
    kvs = [message_class(dm + "KeyValue")(key=k, value=v) for k, v in values.items()]
    one = message_class(dm + "DiagnosticStatus")(level=0, name="sim", message="", hardware_id="", values=kvs)
    return message_class(dm + "DiagnosticArray")(header=_header(ns), status=[one])


def test_status_values_reads_a_key_of_every_recorded_status(tmp_path: Path) -> None:
    from reldist_ros.analysis.run import status_values

    msgs = [("/joint_states", joint_state(T0_NS, HOME), T0_NS)]
    msgs += [("/sim/status", status(T0_NS + i, limit_faults=str(i), late="0"), T0_NS + i) for i in (1, 2, 5)]
    write_bag(tmp_path / "statuses", msgs)
    assert status_values(tmp_path / "statuses", "sim/status", "limit_faults") == ["1", "2", "5"]
    assert status_values(tmp_path / "statuses", "/sim/status", "late") == ["0", "0", "0"]
    assert status_values(tmp_path / "statuses", "sim/status", "absent") == []
    assert status_values(tmp_path / "statuses", "reldist/status", "obstacles") == []  # not recorded


def test_the_commands_the_strict_sim_refused_are_reported(tmp_path: Path) -> None:
    """sim/status ``limit_faults`` (its last value) in the report; none where it was not recorded."""
    states = [
        ("/joint_states", joint_state(T0_NS + i * JS_PERIOD_NS, HOME), T0_NS + i * JS_PERIOD_NS)
        for i in range(3)
    ]
    write_bag(tmp_path / "plain", states)
    assert analyse(tmp_path / "plain", settle=0.0)["drive_faults"] is None
    statuses = [
        ("/sim/status", status(T0_NS, limit_faults=str(n)), T0_NS + n * JS_PERIOD_NS) for n in (0, 2, 3)
    ]
    write_bag(tmp_path / "refused", states + statuses)
    m = analyse(tmp_path / "refused", settle=0.0)
    assert m["drive_faults"] == 3
    from reldist_ros.analysis.text import format_block

    assert "refused commands    3" in format_block(m)
