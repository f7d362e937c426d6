"""The perception node on the recorded camera stream: latency, CPU share, spheres per frame.

:func:`measure` starts the ``perception`` executable and the ``replay`` of a camera bag
(``lwr_s2_camera``: 640 x 480 organized clouds at 30 Hz with the joint states, looped), and a
probe node in this process that reads ``perception/status`` and ``obstacle_cloud``. Latency
is the node's own: from a cloud's arrival (its callback) to its spheres published, p50 /
p95 / max of each 1 s status window (the median of the p50s, the largest p95 and max). With
``external`` the probe takes the clouds too (raw bytes, only the stamp read) and times its
receipt of a cloud to its receipt of the spheres of that stamp. The node's CPU share of one
core comes from its /proc/<pid>/stat (user + system time over the window). Issue #20's targets: p95 <= 20 ms,
<= 60 % of one core.

:func:`voxel_timing` times the two voxelizations (one argsort + reduceat, np.unique +
maximum.at) on a recorded frame's kept points and on dense random clouds, and
:func:`sphere_cost` the controller's step with the spheres one frame gives at several voxel
sizes: the figures behind the node's defaults.
"""

from __future__ import annotations

import os
import struct
import time
from collections.abc import Sequence
from dataclasses import dataclass
from typing import Any

import numpy as np
import rclpy
from diagnostic_msgs.msg import DiagnosticArray
from rclpy.executors import SingleThreadedExecutor
from rclpy.qos import QoSProfile
from sensor_msgs.msg import PointCloud2

from reldist_ros.bag.reader import read_raw
from reldist_ros.bench.camera_stream import CAMERA_POSE, CLOUD_TOPIC
from reldist_ros.bench.processes import cpu_seconds, launched
from reldist_ros.core.config import load_robot
from reldist_ros.core.obstacles import ObstacleUpdate
from reldist_ros.core.robot import RobotModel
from reldist_ros.core.session import Session
from reldist_ros.nodes.inputs import stamp_ns
from reldist_ros.nodes.replay_node import resolve_bag
from reldist_ros.perception.cloud import layout_of, xyz_points
from reldist_ros.perception.pipeline import (
    Pipeline,
    PipelineConfig,
    voxel_spheres,
    voxel_spheres_sorted,
)
from reldist_ros.perception.pose import pose_matrix

BAG = "lwr_s2_camera"
WARMUP_S = 3.0  # [s] the first seconds after the first spheres are not measured
_STAMP = struct.Struct("<iI")


@dataclass(frozen=True)
class PerceptionFigures:
    """One run's figures."""

    seconds: float  # [s] measured window
    frames_in: int  # clouds the node received in the window (its status)
    frames_out: int  # obstacle_cloud messages it published in the window
    process_ms: tuple[float, float, float]  # the node's own arrival -> published: p50, p95, max
    cpu_share: float  # of one core, the perception process
    spheres: tuple[float, float]  # per frame: median, max
    external_ms: tuple[float, float, float] | None  # the probe's receipts: cloud -> its spheres
    load: float  # the machine's 1-minute load average at the end (2 cores here)

    def lines(self) -> list[str]:
        """The figures as text."""
        p50, p95, top = self.process_ms
        out = [
            f"perception: {self.frames_in} clouds in {self.seconds:.1f} s "
            f"({self.frames_in / self.seconds:.1f} Hz arrived of 30 replayed), {self.frames_out} answered; "
            f"load average {self.load:.1f}",
            f"  cloud arrival -> spheres published (the node's own clock): p50 {p50:.1f} ms, "
            f"p95 {p95:.1f} ms, max {top:.1f} ms (target p95 <= 20 ms)",
            f"  perception node CPU: {100 * self.cpu_share:.0f} % of one core (target <= 60 %)",
            f"  spheres per frame: median {self.spheres[0]:.0f}, max {self.spheres[1]:.0f}",
        ]
        if self.external_ms is not None:
            e50, e95, emax = self.external_ms
            out.append(
                f"  probe's receipt of a cloud -> of its spheres: p50 {e50:.1f} ms, p95 {e95:.1f} ms, "
                f"max {emax:.1f} ms"
            )
        return out


class _Probe:
    """The node's status windows, the spheres by stamp and (external) the clouds' receipts."""

    def __init__(self, node: Any, external: bool) -> None:
        self.clouds: dict[int, float] = {}  # stamp -> the probe's receipt, until its spheres come
        self.latencies: list[float] = []  # [s] the probe's receipt of a cloud -> of its spheres
        self.outputs: dict[int, tuple[float, int]] = {}
        self.status: list[dict[str, float]] = []
        if external:
            node.create_subscription(PointCloud2, CLOUD_TOPIC, self._on_cloud, QoSProfile(depth=2), raw=True)
        node.create_subscription(PointCloud2, "obstacle_cloud", self._on_spheres, QoSProfile(depth=50))
        node.create_subscription(DiagnosticArray, "perception/status", self._on_status, QoSProfile(depth=50))

    def _on_cloud(self, data: bytes) -> None:
        sec, nsec = _STAMP.unpack_from(data, 4)
        self.clouds[sec * 1_000_000_000 + nsec] = time.perf_counter()  # a looped bag repeats stamps

    def _on_spheres(self, msg: PointCloud2) -> None:
        now, stamp = time.perf_counter(), stamp_ns(msg.header)
        self.outputs.setdefault(stamp, (now, int(msg.width)))
        received = self.clouds.pop(stamp, None)
        if received is not None:
            self.latencies.append(now - received)

    def _on_status(self, msg: DiagnosticArray) -> None:
        values = {}
        for kv in msg.status[0].values:
            try:
                values[kv.key] = float(kv.value)
            except ValueError:
                continue
        self.status.append(values)


def measure(
    bag: str = BAG, seconds: float = 20.0, external: bool = False, env: dict[str, str] | None = None
) -> PerceptionFigures:
    """Replay ``bag`` (looped, real time) into the perception node for ``seconds`` after a warm-up.

    ``external``: the probe takes the clouds too (a second 3.7 MB subscriber at 30 Hz: on a
    2-core machine that halves what the transport delivers to the node).
    """
    path = resolve_bag(bag)
    context = rclpy.Context()
    rclpy.init(context=context)
    node = rclpy.create_node("perception_probe", context=context)
    executor = SingleThreadedExecutor(context=context)
    executor.add_node(node)
    probe = _Probe(node, external)
    params = {"camera_pose": list(CAMERA_POSE), "use_sim_time": False, "status_rate": 1.0}
    replay = {"bag": str(path), "topics": [CLOUD_TOPIC, "joint_states"], "loop": True, "use_sim_time": False}
    try:
        with launched("perception", params=params, env=env) as perception:
            perception.wait_for("perception for", timeout=60.0)
            with launched("replay", params=replay, env=env):
                _spin_until(executor, lambda: bool(probe.outputs), 60.0)
                _spin_for(executor, WARMUP_S)
                t0, cpu0 = time.perf_counter(), cpu_seconds(perception.proc.pid)
                probe.clouds.clear()
                probe.latencies.clear()
                probe.outputs.clear()
                probe.status.clear()
                _spin_for(executor, seconds)
                t1, cpu1 = time.perf_counter(), cpu_seconds(perception.proc.pid)
    finally:
        executor.shutdown()
        node.destroy_node()
        rclpy.try_shutdown(context=context)
    windows = probe.status[1:]  # the first window began before t0
    spheres = np.array([w for _, w in probe.outputs.values()], dtype=float)
    external_ms = None
    if external:
        external_ms = _stats(np.array(probe.latencies) * 1e3)
    frames_in = [w["frames_in"] for w in probe.status]
    frames_out = [w["frames_out"] for w in probe.status]
    return PerceptionFigures(
        t1 - t0,
        int(frames_in[-1] - frames_in[0]) if len(frames_in) > 1 else 0,
        int(frames_out[-1] - frames_out[0]) if len(frames_out) > 1 else 0,
        (
            float(np.median([w["process_ms_p50"] for w in windows])) if windows else float("nan"),
            float(max(w["process_ms_p95"] for w in windows)) if windows else float("nan"),
            float(max(w["process_ms_max"] for w in windows)) if windows else float("nan"),
        ),
        (cpu1 - cpu0) / (t1 - t0),
        (float(np.median(spheres)), float(spheres.max())) if spheres.size else (0.0, 0.0),
        external_ms,
        os.getloadavg()[0],
    )


def _stats(ms: np.ndarray) -> tuple[float, float, float]:
    if not ms.size:
        return (float("nan"),) * 3
    return float(np.percentile(ms, 50)), float(np.percentile(ms, 95)), float(ms.max())


def _spin_for(executor: SingleThreadedExecutor, seconds: float) -> None:
    end = time.monotonic() + seconds
    while time.monotonic() < end:
        executor.spin_once(timeout_sec=0.01)


def _spin_until(executor: SingleThreadedExecutor, done: Any, timeout: float) -> None:
    end = time.monotonic() + timeout
    while not done():
        if time.monotonic() > end:
            raise RuntimeError(f"no spheres within {timeout} s: is the perception node running?")
        executor.spin_once(timeout_sec=0.01)


# --- the figures behind the defaults ----------------------------------------------------------
def _read_stream(bag: str) -> tuple[Any, list[bytes]]:
    """The recorded camera stream: (the joint history of its joint_states, its clouds' CDR bytes)."""
    from rclpy.serialization import deserialize_message
    from sensor_msgs.msg import JointState

    from reldist_ros.perception.history import JointHistory

    history = JointHistory(len(load_robot("lwr").joints), capacity=100_000)
    clouds = []
    for m in read_raw(resolve_bag(bag), [CLOUD_TOPIC, "joint_states"]):
        if m.topic == "joint_states":
            js = deserialize_message(m.data, JointState)
            history.add(stamp_ns(js.header), np.array(js.position))
        else:
            clouds.append(m.data)
    return history, clouds


def recorded_frames(bag: str = BAG, count: int = 10) -> list[tuple[np.ndarray, np.ndarray]]:
    """``count`` frames of the bag spread over it: (points (n, 3) camera frame, q at the frame's stamp)."""
    from rclpy.serialization import deserialize_message

    history, clouds = _read_stream(bag)
    out = []
    for data in clouds[:: max(1, len(clouds) // count)][:count]:
        msg = deserialize_message(data, PointCloud2)
        layout = layout_of(
            [(f.name, f.offset, f.datatype, f.count) for f in msg.fields],
            msg.width,
            msg.height,
            msg.point_step,
            msg.row_step,
            msg.is_bigendian,
        )
        out.append((xyz_points(layout, msg.data), history.at(stamp_ns(msg.header))))
    return out


def offline_timing(bag: str = BAG, repeats: int = 3) -> list[str]:
    """The node's work per frame without DDS [ms]: CDR decode, points, pipeline, the sphere cloud's bytes."""
    from reldist_ros.nodes.clouds import decode_cloud
    from reldist_ros.perception.cloud import sphere_cloud

    spec = load_robot("lwr")
    model = RobotModel(spec)
    model.compute(model.home)
    pipe = Pipeline(model)
    world = pose_matrix(CAMERA_POSE)
    history, clouds = _read_stream(bag)
    times = []
    for _ in range(repeats):
        for data in clouds:
            t = time.perf_counter()
            view = decode_cloud(data)
            frame = pipe.process(xyz_points(view.layout, view.data), world, history.at(view.stamp_ns))
            sphere_cloud(frame.centres, frame.radii)
            times.append(time.perf_counter() - t)
    ms = np.array(times) * 1e3
    return [
        f"the node's work per 640 x 480 frame, no DDS ({ms.size} frames): "
        f"p50 {np.percentile(ms, 50):.2f} ms, p95 {np.percentile(ms, 95):.2f} ms, max {ms.max():.2f} ms"
    ]


def voxel_timing(frames: Sequence[tuple[np.ndarray, np.ndarray]], repeats: int = 20) -> list[str]:
    """Both voxelizations timed [ms] on the frames' kept points and on random clouds."""
    model = RobotModel(load_robot("lwr"))
    pipe = Pipeline(model)
    world = pose_matrix(CAMERA_POSE)
    kept = []
    for pts, q in frames:
        p = pts @ world[:3, :3].T.astype(np.float32) + world[:3, 3].astype(np.float32)
        kept.append(p[pipe._outside_robot(p, q)])
    rng = np.random.default_rng(0)
    sets = [("a recorded frame's kept points", kept[len(kept) // 2])] + [
        (f"{n} random points in a 1 m cube", rng.uniform(0, 1, (n, 3)).astype(np.float32))
        for n in (10_000, 100_000)
    ]
    lines = ["voxelization (5 cm), median of repeats [ms]:"]
    for name, p in sets:
        row = []
        for fn in (voxel_spheres, voxel_spheres_sorted):
            times = []
            for _ in range(repeats):
                t = time.perf_counter()
                fn(p, 0.05, np.zeros(3), 0.01)
                times.append(time.perf_counter() - t)
            row.append(f"{fn.__name__} {1e3 * float(np.median(times)):.2f}")
        lines.append(f"  {name} ({p.shape[0]} points): " + ", ".join(row))
    return lines


def cloud_input_timing(n: int = 400, clouds: int = 600) -> list[str]:
    """[us] the controller's intake of a cloud of ``n`` spheres (Session.set_cloud), sorted and shuffled.

    The dense bench's blob (bench/dense.py: ``n`` spheres filling a 15 cm ball at 0.5 m/s)
    at 30 Hz, each sphere matched to the previous cloud's by place (core/obstacles.py
    ``match_cloud``), and ``match_cloud`` alone. Alternating, so that the machine's load hits
    both orders alike.
    """
    from reldist_ros.bench.dense import blob_cloud
    from reldist_ros.bench.robot import Robot
    from reldist_ros.core.obstacles import match_cloud

    robot = Robot("lwr")
    try:
        blob = blob_cloud(robot, 0, n, speed=0.5)
    finally:
        robot.close()
    spec = load_robot("lwr")
    sessions = {o: Session(spec, {"recovery": "off"}) for o in ("sorted", "shuffled")}
    rng = np.random.default_rng(0)
    times: dict[str, list[float]] = {"sorted": [], "shuffled": [], "match_cloud": []}
    index = np.arange(n)
    previous = None
    for k in range(clouds):
        c, _ = blob.at(1.0 + (k % 60) / 30.0)  # the push's first two seconds, again and again
        t_ns = 1_000_000_000 + k * 33_333_333
        for order in ("sorted", "shuffled") if k % 2 else ("shuffled", "sorted"):
            perm = rng.permutation(n) if order == "shuffled" else index
            t = time.perf_counter()
            sessions[order].set_cloud(index, c[perm], blob.radii[perm], t_ns, t_ns)
            times[order].append(time.perf_counter() - t)
        if previous is not None:
            t = time.perf_counter()
            match_cloud(c, previous, 0.067)
            times["match_cloud"].append(time.perf_counter() - t)
        previous = c
    lines = [
        f"obstacle_cloud intake, {n} spheres at 30 Hz ({clouds} clouds), load {os.getloadavg()[0]:.1f} [us]:"
    ]
    for name, ts in times.items():
        us = np.array(ts[20:]) * 1e6
        what = f"Session.set_cloud {name}" if name != "match_cloud" else "match_cloud alone"
        lines.append(
            f"  {what}: p50 {np.percentile(us, 50):.0f}, p99 {np.percentile(us, 99):.0f}, max {us.max():.0f}"
        )
    return lines


def sphere_cost(
    frames: Sequence[tuple[np.ndarray, np.ndarray]],
    sizes: Sequence[float] = (0.02, 0.03, 0.05, 0.08),
    steps: int = 300,
) -> list[str]:
    """Spheres per frame and the controller's step time [ms] with them, for each voxel size."""
    spec = load_robot("lwr")
    world = pose_matrix(CAMERA_POSE)
    lines = ["voxel size -> spheres per frame, controller step p50 / p99 [ms] with that frame's spheres:"]
    pts, q = frames[len(frames) // 2]
    for size in sizes:
        config = PipelineConfig(voxel_size=size, max_spheres=100_000, min_radius=min(0.01, size))
        session = Session(spec, {"recovery": "off", "initial_target": "current"})
        frame = Pipeline(session.model, config).process(pts, world, q)
        ups = [
            ObstacleUpdate("upsert", ("cloud", i), tuple(c), float(r), 0.0)
            for i, (c, r) in enumerate(zip(frame.centres, frame.radii, strict=True))
        ]
        session.apply_obstacles(ups, 0, 0)
        times = []
        for k in range(steps):
            t = time.perf_counter()
            session.on_state(q, k * 2_000_000, k * 2_000_000)
            times.append(time.perf_counter() - t)
        ms = np.array(times[20:]) * 1e3
        lines.append(
            f"  {size:.2f} m: {frame.spheres} spheres, step p50 {np.percentile(ms, 50):.3f} ms, "
            f"p99 {np.percentile(ms, 99):.3f} ms"
        )
    return lines
