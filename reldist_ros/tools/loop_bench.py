"""Loop benchmark: sim (real time) + controller over DDS, measured from a third process.

    loop_bench                          # 1 kHz for 10 s
    loop_bench --rate 500 --seconds 20
    loop_bench --obstacles 500 --obstacle-rate 100 --rate 500   # the load case of the issue
    loop_bench --obstacles 500 --obstacle-rate 100 --rate 500 --cloud   # ... as a PointCloud2

The sim runs in real time with joint_states at ``--rate``; the controller at the same rate.
This process publishes a slowly moving target (and optionally a cloud of obstacle spheres
refreshed at ``--obstacle-rate``), and measures, from its own receive times:

* achieved rate: commands per second;
* missed cycles: 1 - commands / (seconds * rate);
* latency: receive time of a command minus receive time of the joint_states it answers
  (matched by header stamp: the controller stamps a command with its state's stamp) - the
  controller's share of the loop, including two DDS hops, p50 / p99 / max, as seen by this
  (Python) process; and the controller's own figure, state callback to command published.

A figure, not a test: it depends on the machine and its load.
"""

from __future__ import annotations

import argparse
import json
import math
import sys
import time
from pathlib import Path
from typing import Any

import numpy as np

from reldist_ros.tools.demo import isolated_env
from reldist_ros.tools.launch import Launched, ros_command, strip_ros_args


def main(argv: list[str] | None = None) -> int:
    """Entry point of the ``loop_bench`` executable."""
    argv = strip_ros_args(sys.argv[1:] if argv is None else argv)
    parser = argparse.ArgumentParser(prog="loop_bench", description=__doc__.splitlines()[0])
    parser.add_argument("--robot", default="lwr")
    parser.add_argument("--rate", type=float, default=1000.0, help="control and joint_states rate [Hz]")
    parser.add_argument("--seconds", type=float, default=10.0, help="measuring time [s]")
    parser.add_argument("--obstacles", type=int, default=0, help="obstacle spheres to stream")
    parser.add_argument("--obstacle-rate", type=float, default=100.0, help="their update rate [Hz]")
    parser.add_argument(
        "--cloud", action="store_true", help="send the obstacles as one PointCloud2 (x, y, z, radius)"
    )
    parser.add_argument("--json", action="store_true")
    args = parser.parse_args(argv)
    env = isolated_env()
    import os

    os.environ.update({k: env[k] for k in ("ROS_DOMAIN_ID", "ROS_AUTOMATIC_DISCOVERY_RANGE")})
    procs = {
        "sim": Launched(
            ros_command(
                "sim",
                params={
                    "robot": args.robot,
                    "lockstep": False,
                    "publish_rate": args.rate,
                    "physics_rate": 1000.0,
                },
            ),
            env=env,
        ),
        "controller": Launched(
            ros_command("controller", params={"robot": args.robot, "rate": args.rate, "markers_rate": 0.0}),
            env=env,
        ),
    }
    try:
        result = measure(args)
    finally:
        for p in procs.values():
            p.stop()
    if result is None:
        for name, p in procs.items():
            print(f"--- {name} ---\n{p.output()[-2000:]}", file=sys.stderr)
        print("error: no commands received", file=sys.stderr)
        return 1
    if args.json:
        print(json.dumps(result))
    else:
        print(
            f"loop_bench {args.robot}: target {args.rate:.0f} Hz for {args.seconds:.0f} s, "
            f"{args.obstacles} obstacles at {args.obstacle_rate:.0f} Hz"
        )
        print(f"  achieved rate      {result['rate_hz']:9.1f} Hz")
        print(f"  missed cycles      {100 * result['missed_fraction']:9.2f} %")
        print(
            f"  latency p50 / p99 / max  {result['latency_p50_ms']:.3f} / {result['latency_p99_ms']:.3f} / "
            f"{result['latency_max_ms']:.3f} ms  ({result['matched']} matched state -> command pairs)"
        )
        print(
            f"  in the controller: step {result['step_time_us']:.0f} us, state -> command "
            f"p50 / p99 {result['controller_latency_us_p50']:.0f} / "
            f"{result['controller_latency_us_p99']:.0f} us"
        )
    return 0


def measure(args: argparse.Namespace) -> dict[str, Any] | None:
    """Run the measuring node for ``args.seconds`` after the loop is up."""
    import rclpy
    from diagnostic_msgs.msg import DiagnosticArray
    from geometry_msgs.msg import PoseStamped
    from rclpy.executors import SingleThreadedExecutor
    from sensor_msgs.msg import JointState, PointCloud2, PointField
    from visualization_msgs.msg import Marker, MarkerArray

    from reldist_ros.core.config import load_robot

    spec = load_robot(args.robot)
    target = spec.targets[0]
    ctx = rclpy.Context()
    rclpy.init(context=ctx)
    node = rclpy.create_node("reldist_loop_bench", context=ctx)
    state_rx: dict[tuple[int, int], float] = {}
    latencies: list[float] = []
    cmd_times: list[float] = []
    status: dict[str, str] = {}

    def on_state(msg: Any) -> None:
        state_rx[(msg.header.stamp.sec, msg.header.stamp.nanosec)] = time.perf_counter()
        if len(state_rx) > 20000:
            state_rx.clear()

    def on_cmd(msg: Any) -> None:
        now = time.perf_counter()
        cmd_times.append(now)
        t = state_rx.pop((msg.header.stamp.sec, msg.header.stamp.nanosec), None)
        if t is not None:
            latencies.append(now - t)

    def on_status(msg: Any) -> None:
        if msg.status:
            status.update({kv.key: kv.value for kv in msg.status[0].values})

    node.create_subscription(JointState, "joint_states", on_state, 100)
    node.create_subscription(JointState, "joint_commands", on_cmd, 100)
    node.create_subscription(DiagnosticArray, "reldist/status", on_status, 10)
    target_pub = node.create_publisher(PoseStamped, target.topic, 10)
    obstacle_pub = node.create_publisher(MarkerArray, "obstacles", 10)
    cloud_pub = node.create_publisher(PointCloud2, "obstacle_cloud", 10)
    cloud_fields = [
        PointField(name=n, offset=4 * i, datatype=PointField.FLOAT32, count=1)
        for i, n in enumerate(("x", "y", "z", "radius"))
    ]
    rng = np.random.default_rng(0)
    cloud = rng.uniform(-1.0, 1.0, (args.obstacles, 3)) * [1.5, 1.5, 0.5] + [0.0, 0.0, 1.2]
    cloud[:, 0] += np.sign(cloud[:, 0]) * 0.8  # keep the cloud off the arm: this is a load test

    t_start = time.perf_counter()

    def publish_target() -> None:
        t = time.perf_counter() - t_start
        msg = PoseStamped()
        msg.header.frame_id = "world"
        p = np.array(target.position) + [0.0, 0.05 * math.sin(0.5 * t), 0.0]
        msg.pose.position.x, msg.pose.position.y, msg.pose.position.z = p
        o = msg.pose.orientation
        o.x, o.y, o.z, o.w = target.orientation
        target_pub.publish(msg)

    def publish_obstacles() -> None:
        t = time.perf_counter() - t_start
        if args.cloud:
            pts = np.zeros(len(cloud), dtype=[("x", "<f4"), ("y", "<f4"), ("z", "<f4"), ("r", "<f4")])
            pts["x"], pts["y"] = cloud[:, 0], cloud[:, 1]
            pts["z"] = cloud[:, 2] + 0.02 * np.sin(t + np.arange(len(cloud)))
            pts["r"] = 0.05
            msg = PointCloud2(
                height=1, width=len(cloud), point_step=16, row_step=16 * len(cloud), is_dense=True
            )
            msg.header.frame_id = "world"
            msg.fields = cloud_fields
            msg.data = pts.tobytes()
            cloud_pub.publish(msg)
            return
        markers = []
        for i, c in enumerate(cloud):
            m = Marker(ns="load", id=i, type=Marker.SPHERE, action=Marker.ADD)
            m.header.frame_id = "world"
            m.pose.position.x, m.pose.position.y = float(c[0]), float(c[1])
            m.pose.position.z = float(c[2] + 0.02 * math.sin(t + i))
            m.pose.orientation.w = 1.0
            m.scale.x = m.scale.y = m.scale.z = 0.1
            markers.append(m)
        obstacle_pub.publish(MarkerArray(markers=markers))

    node.create_timer(0.02, publish_target)
    if args.obstacles:
        node.create_timer(1.0 / args.obstacle_rate, publish_obstacles)
    executor = SingleThreadedExecutor(context=ctx)
    executor.add_node(node)
    try:
        deadline = time.perf_counter() + 30.0  # wait for the loop to come up
        while not cmd_times and time.perf_counter() < deadline:
            executor.spin_once(timeout_sec=0.01)
        if not cmd_times:
            return None
        end_warmup = time.perf_counter() + 2.0
        while time.perf_counter() < end_warmup:
            executor.spin_once(timeout_sec=0.001)
        cmd_times.clear()
        latencies.clear()
        t0 = time.perf_counter()
        while time.perf_counter() - t0 < args.seconds:
            executor.spin_once(timeout_sec=0.001)
        elapsed = time.perf_counter() - t0
    finally:
        executor.shutdown()
        node.destroy_node()
        rclpy.try_shutdown(context=ctx)
    n = len(cmd_times)
    lat = np.array(latencies) * 1e3 if latencies else np.array([math.nan])
    return {
        "rate_hz": n / elapsed,
        "missed_fraction": max(0.0, 1.0 - n / (elapsed * args.rate)),
        "latency_p50_ms": float(np.percentile(lat, 50)),
        "latency_p99_ms": float(np.percentile(lat, 99)),
        "latency_max_ms": float(np.max(lat)),
        "matched": len(latencies),
        "step_time_us": float(status.get("step_time_us", "nan")),
        "controller_latency_us_p50": float(status.get("latency_us_p50", "nan")),
        "controller_latency_us_p99": float(status.get("latency_us_p99", "nan")),
        "controller_loop_rate_hz": float(status.get("loop_rate_hz", "nan")),
        "obstacles": args.obstacles,
        "seconds": elapsed,
        "host": Path("/etc/hostname").read_text().strip() if Path("/etc/hostname").exists() else "",
    }


if __name__ == "__main__":
    sys.exit(main())
