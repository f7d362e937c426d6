"""The recorded camera stream (bags/lwr_s2_camera) and the perception benchmark on it.

The shipped bag is small enough to ship (<= 15 MB: zstd MCAP chunks), holds 640 x 480
organized clouds 1/30 s apart in camera_depth_optical_frame with the joint states of their
stamps, and the replay schedule takes it; its frames through the pipeline give the ball's
spheres and none within 2 cm of the arm (the self-filter over the whole lwr_s2 motion). A
short recording through record_camera_stream reads back the same way. The benchmark's live
run (slow) answers the clouds and reports finite figures. ``loop_bench --alongside
perception`` reads the node's status windows of its measured window into its figures, and a
live run of it (slow) has the node answering the replayed stream beside the loop.
``perception_bench --cloud-input`` times the controller's intake of a cloud in both orders.
"""

from __future__ import annotations

import os
import time
from pathlib import Path
from types import SimpleNamespace

import numpy as np
import pytest
from rclpy.serialization import deserialize_message
from sensor_msgs.msg import PointCloud2

from reldist_ros.bag.reader import bag_topics, load_playback, read_raw
from reldist_ros.bench import perception
from reldist_ros.bench.camera_stream import CAMERA_POSE, CLOUD_TOPIC, FRAME, ball_centre, record_camera_stream
from reldist_ros.core.config import load_robot
from reldist_ros.core.robot import RobotModel
from reldist_ros.nodes.replay_node import resolve_bag
from reldist_ros.perception.pipeline import Pipeline
from reldist_ros.perception.pose import pose_matrix

pytestmark = pytest.mark.realtime  # every replayed frame answered at 30 Hz

REPO_ROOT = Path(__file__).resolve().parents[2]


def test_the_shipped_camera_bag_is_small_and_a_30_hz_640_x_480_stream() -> None:
    path = resolve_bag("lwr_s2_camera")
    size = sum(f.stat().st_size for f in path.iterdir())
    assert size <= 15e6, f"{size / 1e6:.1f} MB"
    assert bag_topics(path) == {
        CLOUD_TOPIC: "sensor_msgs/msg/PointCloud2",
        "joint_states": "sensor_msgs/msg/JointState",
    }
    stamps = []
    for m in read_raw(path, [CLOUD_TOPIC]):
        if len(stamps) < 3:
            msg = deserialize_message(m.data, PointCloud2)
            assert (msg.height, msg.width, msg.point_step, msg.header.frame_id) == (480, 640, 12, FRAME)
        stamps.append(m.t_ns)
    assert len(stamps) >= 60
    assert np.allclose(np.diff(stamps), 1e9 / 30, atol=1.5e6)  # the 2 ms loop period nearest
    assert abs((stamps[-1] - stamps[0]) / (len(stamps) - 1) - 1e9 / 30) < 0.1e6  # 30 Hz on average
    playback = load_playback(path, [CLOUD_TOPIC, "joint_states"], loop=True)
    assert playback is not None


def test_the_recorded_frames_give_the_ball_and_never_the_arm() -> None:
    frames = perception.recorded_frames("lwr_s2_camera", count=12)
    model = RobotModel(load_robot("lwr"))
    pipe = Pipeline(model)
    world = pose_matrix(CAMERA_POSE)
    for pts, q in frames:
        frame = pipe.process(pts, world, q)
        assert frame.self_filtered > 1000 and frame.spheres > 3
        arm_c, arm_r = pipe.robot_spheres(q)
        gap = np.linalg.norm(frame.centres[:, None] - arm_c[None], axis=2) - frame.radii[:, None]
        gap -= arm_r[None] - pipe.config.padding
        assert gap.min() >= 0.02, "a sphere within 2 cm of the arm's spheres"
    # every sphere is on the ball (it sways in x: its centre is within the sway of it)
    assert np.all(np.abs(frame.centres[:, 1:] - np.array(ball_centre(0.0))[1:]) < 0.06 + 0.05)


def test_a_short_recording_reads_back(tmp_path: Path) -> None:
    summary = record_camera_stream(tmp_path / "cam", seconds=0.1, width=64, height=48, start=0.0)
    assert summary.frames == 3 and summary.joint_states == 50
    clouds = [deserialize_message(m.data, PointCloud2) for m in read_raw(tmp_path / "cam", [CLOUD_TOPIC])]
    assert [c.header.stamp.nanosec for c in clouds] == [0, 34_000_000, 66_000_000]
    assert (clouds[0].height, clouds[0].width) == (48, 64)


@pytest.mark.slow
def test_the_benchmark_answers_the_replayed_clouds() -> None:
    figures = perception.measure(seconds=5.0)
    # Every cloud answered, but for the one still in the node as the window closed.
    assert figures.frames_in > 10 and figures.frames_in - 1 <= figures.frames_out <= figures.frames_in
    assert np.isfinite(figures.process_ms).all() and 0.0 < figures.cpu_share < 2.0
    assert figures.spheres[0] > 3
    assert any("target p95" in line for line in figures.lines())


def _status(values: dict[str, float]) -> SimpleNamespace:
    """A DiagnosticArray-like message of ``values``."""
    kvs = [SimpleNamespace(key=k, value=str(v)) for k, v in values.items()]
    return SimpleNamespace(status=[SimpleNamespace(values=kvs)])


def test_the_loop_bench_alongside_figures_are_those_of_the_measured_windows() -> None:
    from reldist_ros.bench.loop_alongside import Alongside
    from reldist_ros.bench.loop_tables import ALONGSIDE_KEYS, alongside_text, compare_figures

    me = SimpleNamespace(proc=SimpleNamespace(pid=os.getpid()), command=["perception"], output=lambda: "")
    side = Alongside("perception", [me, me])  # type: ignore[list-item]
    side._on_status(_status({"frames_in": 5, "frames_out": 5, "process_ms_p95": 99.0}))  # before: not counted
    assert side.started() and side.windows == []
    side.begin()
    # The CPU fractions divide /proc's CPU time (10 ms ticks) by the window: a window of a few
    # ms read one tick as 3-7 cores (it failed once in CI beside a benchmark).
    time.sleep(0.2)
    for i, p95 in enumerate((50.0, 12.0, 15.0)):  # the first window began before the measured one
        side._on_status(
            _status(
                {"frames_in": 10 + 30 * i, "frames_out": 10 + 29 * i, "process_ms_p50": 8.0 + i,
                 "process_ms_p95": p95, "process_ms_max": p95 + 1, "spheres_out": 17}
            )
        )  # fmt: skip
    side.end()
    fig = side.figures()
    assert {k for k, _, _ in ALONGSIDE_KEYS} == set(fig)
    assert fig["perception_ms_p95"] == 15.0 and fig["perception_ms_max"] == 16.0
    assert fig["perception_ms_p50"] == 9.5 and fig["perception_spheres"] == 17
    assert fig["perception_in_hz"] == 30.0 and fig["perception_out_hz"] == 29.0
    assert 0.0 <= fig["perception_cpu_fraction"] < 4.0 and 0.0 <= fig["replay_cpu_fraction"] < 4.0
    run = {"rate_hz": 500.0, "missed_fraction": 0.0, "latency_p50_ms": 0.3, "latency_p99_ms": 1.0,
           "controller_cpu_fraction": 0.2, "step_time_us": 50.0, "machine_gap_fraction": 0.0}  # fmt: skip
    assert compare_figures(run | fig, 500.0)["perception_ms_p95"] == 15.0
    assert "p95 ms 15.0" in alongside_text(fig) and alongside_text({}) == ""


@pytest.mark.slow
def test_loop_bench_alongside_perception_runs_the_node_on_the_stream_beside_the_loop() -> None:
    from reldist_ros.bench.loop_measure import run_once
    from reldist_ros.bench.loop_options import LoopOptions

    result = run_once(LoopOptions(rate=200.0, seconds=4.0, echo=True, alongside="perception"))
    assert result is not None and result["alongside"] == "perception"
    assert result["rate_hz"] > 0
    assert result["perception_in_hz"] > 0 and result["perception_out_hz"] > 0
    assert np.isfinite(result["perception_ms_p95"]) and result["perception_spheres"] > 3
    assert 0.0 < result["perception_cpu_fraction"] < 2.0


def test_the_cloud_intake_timing_prints_both_orders() -> None:
    lines = perception.cloud_input_timing(n=50, clouds=40)
    assert len(lines) == 4 and "sorted" in lines[1] and "shuffled" in lines[2] and "match_cloud" in lines[3]
