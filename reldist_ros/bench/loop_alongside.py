"""``loop_bench --alongside perception``: the perception node on the camera stream beside the loop.

Issue #20's target: the controller's loop keeps >= 0.95x the echo node's rate in the same run
with the perception node working on the recorded 640 x 480 stream at 30 Hz. For every run (the
echo node's and the controller's alike) :func:`alongside` starts two more processes on the
run's DDS domain, before the controller: the ``perception`` executable and the ``replay`` of
``lwr_s2_camera`` (looped, wall clock), as ``perception_bench`` runs them. The bag's joint
states go to ``camera/joint_states`` (both processes remapped: the sim of the loop publishes
``joint_states``), so the self-filter takes the configuration the frames show. The spheres go
to ``obstacle_cloud`` as in a real cell: the controller takes them (the bag's 12 cm ball,
beside the loop's arm or not), the echo node does not subscribe.

:class:`Alongside` reads the node's ``perception/status`` windows that fall in the measured
window and its process's CPU time (/proc) at the window's ends: cloud arrival -> spheres
published p50 (the median of the windows') and p95 (the largest window's, as
``perception_bench`` says it), clouds in and out per second, spheres per frame, and the CPU
share of one core of the node and of the replay (the camera driver's part: 3.7 MB at 30 Hz).
"""

from __future__ import annotations

import contextlib
import math
import time
from collections.abc import Iterator, Mapping
from typing import Any

from reldist_ros.bench.processes import Launched, cpu_seconds, ros_command

KINDS = ("perception",)
BAG = "lwr_s2_camera"
CAMERA_JOINT_STATES = "camera/joint_states"  # the bag's joint states, away from the loop's
START_TIMEOUT = 60.0  # [s] for the perception node to come up
FIRST_SPHERES_TIMEOUT = 30.0  # [s] for its first spheres once the replay runs


class Alongside:
    """The processes beside the loop and what they did in the measured window."""

    def __init__(self, kind: str, procs: list[Launched]) -> None:
        """``procs``: the perception node's process first, then the replay's."""
        self.kind = kind
        self.procs = procs
        self.windows: list[dict[str, float]] = []  # perception/status values, in the window
        self.latest: dict[str, float] = {}  # the last status
        self._measuring = False
        self._t0 = math.nan
        self._cpu0: list[float] = []
        self._figures: dict[str, float] = {}

    def attach(self, node: Any) -> None:
        """Subscribe ``node`` (the loop's, in this process) to the perception node's status."""
        from diagnostic_msgs.msg import DiagnosticArray

        node.create_subscription(DiagnosticArray, "perception/status", self._on_status, 50)

    def _on_status(self, msg: Any) -> None:
        if not msg.status:
            return
        values = {}
        for kv in msg.status[0].values:
            with contextlib.suppress(ValueError):
                values[kv.key] = float(kv.value)
        self.latest = values
        if self._measuring:
            self.windows.append(values)

    def started(self) -> bool:
        """Whether the perception node has published spheres yet (its status says so)."""
        return self.latest.get("frames_out", 0) > 0

    def begin(self) -> None:
        """The measured window opens."""
        self.windows.clear()
        self._measuring = True
        self._t0, self._cpu0 = time.perf_counter(), [cpu_seconds(p.proc.pid) for p in self.procs]

    def end(self) -> None:
        """The measured window closes: the figures (:meth:`figures`)."""
        elapsed = time.perf_counter() - self._t0
        cpu = [cpu_seconds(p.proc.pid) - c0 for p, c0 in zip(self.procs, self._cpu0, strict=True)]
        self._measuring = False
        w = self.windows[1:]  # the first window began before the measured one
        nan = math.nan
        frames = [x["frames_in"] for x in self.windows]
        out = [x["frames_out"] for x in self.windows]
        span = len(self.windows) - 1  # status windows of 1 s between the first and the last
        self._figures = {
            "perception_ms_p50": _median([x["process_ms_p50"] for x in w]),
            "perception_ms_p95": max((x["process_ms_p95"] for x in w), default=nan),
            "perception_ms_max": max((x["process_ms_max"] for x in w), default=nan),
            "perception_in_hz": (frames[-1] - frames[0]) / span if span > 0 else nan,
            "perception_out_hz": (out[-1] - out[0]) / span if span > 0 else nan,
            "perception_spheres": _median([x["spheres_out"] for x in w]),
            "perception_cpu_fraction": cpu[0] / elapsed,
            "replay_cpu_fraction": sum(cpu[1:]) / elapsed,  # the camera stream's publisher
        }

    def figures(self) -> dict[str, float]:
        """The window's figures (empty before :meth:`end`)."""
        return dict(self._figures)

    def output(self) -> str:
        """The processes' output so far (for an error message)."""
        return "\n".join(f"--- {p.command[0]} ---\n{p.output()[-2000:]}" for p in self.procs)


def _median(values: list[float]) -> float:
    s = sorted(values)
    if not s:
        return math.nan
    mid = len(s) // 2
    return s[mid] if len(s) % 2 else 0.5 * (s[mid - 1] + s[mid])


@contextlib.contextmanager
def alongside(kind: str, env: Mapping[str, str]) -> Iterator[Alongside | None]:
    """The processes of ``kind`` ("" : none) running for the ``with`` block, on ``env``'s domain."""
    if not kind:
        yield None
        return
    if kind not in KINDS:
        raise ValueError(f"--alongside {kind!r}: one of {list(KINDS)}")
    from reldist_ros.bench.camera_stream import CAMERA_POSE, CLOUD_TOPIC
    from reldist_ros.nodes.replay_node import resolve_bag

    remap = ("-r", f"joint_states:={CAMERA_JOINT_STATES}")
    params = {"camera_pose": list(CAMERA_POSE), "use_sim_time": False, "status_rate": 1.0}
    replay = {
        "bag": str(resolve_bag(BAG)),
        "topics": [CLOUD_TOPIC, "joint_states"],
        "loop": True,
        "use_sim_time": False,
    }
    procs: list[Launched] = []
    try:
        procs.append(Launched(ros_command("perception", *remap, params=params), env=env))
        procs[0].wait_for("perception for", timeout=START_TIMEOUT)
        procs.append(Launched(ros_command("replay", *remap, params=replay), env=env))
        yield Alongside(kind, procs)
    finally:
        for p in reversed(procs):
            p.stop()
            p.close()
