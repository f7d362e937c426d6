"""The test's hands on one of test_two_hosts.py's "computers": run there with ``ip netns exec``.

A process cannot switch network namespace mid-run, so the test itself starts this script on
each host, as a plain rclpy node:

* ``probe NAME``: publishes std_msgs/String NAME on ``probe`` at 20 Hz until it has heard
  another name there, then 1 s more (so the other hears it too); exit 0, or 1 after
  ``--timeout`` s without hearing anyone. The DDS link works both ways.
* ``record OUT``: records every ``joint_states`` and ``joint_commands`` (or ``--topics``)
  sent to this host, as a best-effort reader (one that changes nothing in the loop), until
  SIGINT or SIGTERM, then
  writes them to OUT (.npz: ``<topic>_t`` when DDS received it and ``<topic>_sent`` when its
  writer sent it, DDS's own timestamps, which a busy Python process does not delay, turned
  from CLOCK_REALTIME to CLOCK_MONOTONIC, which every namespace shares, so the hosts' times
  compare; ``<topic>_stamp_ns``, ``<topic>_q``, ``<topic>_dq``; the targets it sent,
  ``target_t`` and ``target_xyz``, and ``target_moving_from``). Prints each topic's first
  arrival and every arrival after a pause of more than GAP (callback time, for the test's
  pacing). With ``--target DELAY``, publishes the LWR's pen target on ``target`` at 50 Hz:
  (0.55, 0, 0.25) m until DELAY s after it gets SIGUSR1 (the test sends it once the loop
  runs), then (0.55, 0.05 sin(t - t0), 0.25) m (5 cm/s at most), pen axis down (orientation
  x=1, w=0).

Both roles print the Fast DDS shared-memory segments they have mapped ("none": UDP only).
Subscriptions take the bytes (``raw=True``) and decode them at the end: three 500 Hz streams
on a busy 2-core machine.
"""

from __future__ import annotations

import argparse
import math
import signal
import sys
import time
from collections.abc import Callable
from pathlib import Path
from typing import Any

import numpy as np
import rclpy
from geometry_msgs.msg import PoseStamped
from rclpy.executors import SingleThreadedExecutor
from rclpy.qos import QoSProfile, ReliabilityPolicy
from rclpy.signals import SignalHandlerOptions
from sensor_msgs.msg import JointState
from std_msgs.msg import String

from reldist_ros.nodes.cdr import JointStateCodec

TARGET_CENTRE = (0.55, 0.0, 0.25)  # [m] the LWR's home pen tip
TARGET_AMPLITUDE = 0.05  # [m] in y
TARGET_OMEGA = 1.0  # [rad/s]: at most 5 cm/s
TARGET_RATE = 50.0  # [Hz]
TOPICS = ("joint_states", "joint_commands")
DEPTH = 1000  # reader history of the recordings
GAP = 0.05  # [s] a pause in a stream longer than this is printed when the stream resumes

_stop = False


def _on_signal(signum: int, frame: object) -> None:
    global _stop
    _stop = True


def target_at(t: float, t0: float) -> tuple[float, float, float]:
    """The pen target [m] at monotonic time ``t``, moving from ``t0`` on."""
    x, y, z = TARGET_CENTRE
    if t >= t0:
        y += TARGET_AMPLITUDE * math.sin(TARGET_OMEGA * (t - t0))
    return x, y, z


def probe(name: str, timeout: float) -> int:
    node = rclpy.create_node(f"probe_{name}")
    heard: list[str] = []
    node.create_subscription(String, "probe", lambda m: heard.append(m.data) if m.data != name else None, 10)
    pub = node.create_publisher(String, "probe", 10)
    node.create_timer(0.05, lambda: pub.publish(String(data=name)))
    executor = SingleThreadedExecutor()
    executor.add_node(node)
    start = time.monotonic()
    until = start + timeout
    while not _stop and time.monotonic() < until:
        executor.spin_once(timeout_sec=0.05)
        if heard and until > time.monotonic() + 1.0:
            print(
                f"heard {heard[0]!r} after {time.monotonic() - start:.2f} s; "
                f"shared memory: {shm_mappings() or 'none'}",
                flush=True,
            )
            until = time.monotonic() + 1.0
    node.destroy_node()
    return 0 if heard else 1


def record(out: Path, topics: list[str], target_delay: float | None) -> int:
    node = rclpy.create_node("two_hosts_peer")
    # (DDS reception [ns], the writer's source timestamp [ns], the CDR bytes), on CLOCK_REALTIME
    raw: dict[str, list[tuple[int, int, bytes]]] = {t: [] for t in topics}
    moving_from = [math.inf]  # [s monotonic] the target's start: DELAY s after SIGUSR1

    def on_start(signum: int, frame: object) -> None:
        if target_delay is not None and moving_from[0] == math.inf:
            moving_from[0] = time.monotonic() + target_delay
            print(f"the target moves from {moving_from[0]:.6f}", flush=True)

    signal.signal(signal.SIGUSR1, on_start)

    def keep(topic: str) -> Callable[[bytes, dict[str, Any]], None]:
        store = raw[topic]
        last = [0.0]

        def on_message(data: bytes, info: dict[str, Any]) -> None:
            now = time.monotonic()
            if not store or now - last[0] > GAP:
                after = f" after {now - last[0]:.3f} s" if store else ""
                print(f"{topic} at {now:.6f}{after}", flush=True)
            last[0] = now
            store.append((info["received_timestamp"], info["source_timestamp"], data))

        return on_message

    # Best effort: an observer that changes nothing. A reliable reader would take part in the
    # writer's repairs after a cut (acknowledgements, heartbeats, resends) and change what it
    # measures; so it never sees what a writer repairs. Deep: a busy recorder that falls behind
    # must not lose the samples it is there to time.
    qos = QoSProfile(depth=DEPTH, reliability=ReliabilityPolicy.BEST_EFFORT)
    for topic in topics:
        node.create_subscription(JointState, topic, keep(topic), qos, raw=True)
    targets: list[tuple[float, tuple[float, float, float]]] = []
    if target_delay is not None:
        pub = node.create_publisher(PoseStamped, "target", 10)

        def publish() -> None:
            now = time.monotonic()
            msg = PoseStamped()
            msg.header.frame_id = "world"
            msg.header.stamp = node.get_clock().now().to_msg()
            p = target_at(now, moving_from[0])
            msg.pose.position.x, msg.pose.position.y, msg.pose.position.z = p
            o = msg.pose.orientation
            o.x, o.y, o.z, o.w = 1.0, 0.0, 0.0, 0.0
            pub.publish(msg)
            targets.append((now, p))

        node.create_timer(1.0 / TARGET_RATE, publish)
    executor = SingleThreadedExecutor()
    executor.add_node(node)
    print(f"recording; shared memory: {shm_mappings() or 'none'}", flush=True)
    while not _stop:
        executor.spin_once(timeout_sec=0.05)
    node.destroy_node()

    codec = JointStateCodec(())
    arrays: dict[str, np.ndarray] = {}
    realtime_ns = time.time_ns() - time.monotonic_ns()  # the DDS times on CLOCK_MONOTONIC
    for topic, messages in raw.items():
        views = [codec.decode(data) for *_, data in messages]
        arrays[f"{topic}_t"] = (np.array([t for t, *_ in messages], dtype=np.int64) - realtime_ns) * 1e-9
        arrays[f"{topic}_sent"] = (np.array([t for _, t, _ in messages], dtype=np.int64) - realtime_ns) * 1e-9
        arrays[f"{topic}_stamp_ns"] = np.array([v.stamp_ns for v in views], dtype=np.int64)
        arrays[f"{topic}_q"] = np.array([v.position for v in views], dtype=float)
        arrays[f"{topic}_dq"] = np.array([v.velocity for v in views], dtype=float)
    arrays["target_t"] = np.array([t for t, _ in targets], dtype=float)
    arrays["target_xyz"] = np.array([p for _, p in targets], dtype=float).reshape(-1, 3)
    arrays["target_moving_from"] = np.array(moving_from[0])
    np.savez(out, **arrays)
    print(f"wrote {out}: " + ", ".join(f"{t} {len(m)}" for t, m in raw.items()), flush=True)
    return 0


def shm_mappings() -> list[str]:
    """The Fast DDS shared-memory segments this process has mapped (none: UDP only)."""
    maps = Path("/proc/self/maps").read_text().splitlines()
    return sorted({line.split(maxsplit=5)[5] for line in maps if "/dev/shm/fast" in line})


def main() -> int:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    sub = parser.add_subparsers(dest="role", required=True)
    p = sub.add_parser("probe")
    p.add_argument("name")
    p.add_argument("--timeout", type=float, default=30.0)
    r = sub.add_parser("record")
    r.add_argument("out", type=Path)
    r.add_argument("--target", type=float, default=None, metavar="DELAY")
    r.add_argument("--topics", nargs="+", choices=TOPICS, default=list(TOPICS))
    args = parser.parse_args()
    signal.signal(signal.SIGINT, _on_signal)
    signal.signal(signal.SIGTERM, _on_signal)
    rclpy.init(signal_handler_options=SignalHandlerOptions.NO)
    try:
        if args.role == "probe":
            return probe(args.name, args.timeout)
        return record(args.out, args.topics, args.target)
    finally:
        rclpy.try_shutdown()


if __name__ == "__main__":
    sys.exit(main())
