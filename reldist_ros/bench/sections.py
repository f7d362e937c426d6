"""``loop_bench --sections``: where the time of the controller's state callback goes.

No loop: the controller node in this process (wall time, a target offset from the robot
file's), fed ``seconds`` worth of CDR joint states at ``rate`` straight into its state callback
(no DDS on the way in; commands are published), once back to back and once with the rest of
each period idle (a sleep, as in the loop, where the caches go cold between two states). Each
of :data:`SECTIONS` is timed by wrapping its method; :func:`measure_sections` gives the median
of each [us]. ``idle`` ``spin`` waits by a busy loop instead of the sleep (the thread stays on
its CPU), ``tail`` sleeps and spins the last :data:`SPIN_TAIL` s: whether keeping the thread
hot would pay.
"""

from __future__ import annotations

import os
import time
from typing import Any

import numpy as np

from reldist_ros.bench.system import isolated_env

SECTIONS = (  # (label, owner path from the node, method): timed by wrapping the method
    ("decode", "_codec", "decode"),
    ("positions", "mapper", "positions"),
    ("session.on_state", "session", "on_state"),
    ("step", "session.ctrl", "step"),
    ("step.kinematics", "session.ctrl.model", "compute"),
    ("step.evaluate", "session.ctrl.space", "evaluate"),
    ("step.solve", "session.ctrl", "_solve"),
    ("step.damper_rows", "session.ctrl", "damper_rows"),
    ("answered", "", "_answered"),
    ("publish_command", "", "_publish_command"),
    ("publish", "_cmd_pub", "publish"),
    ("after_command", "", "_after_command"),
    ("callback", "", "_on_joint_state"),
)


SPIN_TAIL = 150e-6  # [s] --idle tail


def measure_sections(robot: str, rate: float, seconds: float, how: str = "sleep") -> dict[str, Any]:
    """The median time [us] of each of :data:`SECTIONS`, back to back and spaced (idle ``how``).

    As ``loop_bench --sections --json`` prints it: ``robot``, ``rate_hz``, ``states`` (fed in
    each regime), ``idle``, and ``back_to_back`` and ``spaced``, each {label: median [us]}.
    """
    import rclpy

    from reldist_ros.nodes.cdr import JointStateCodec

    env = isolated_env({})
    os.environ.update({k: env[k] for k in ("ROS_DOMAIN_ID", "ROS_AUTOMATIC_DISCOVERY_RANGE")})
    context = rclpy.Context()
    rclpy.init(context=context)
    node = _controller_node(context, robot, rate)
    try:
        times = _wrap_sections(node)
        _send_target(node)
        codec = JointStateCodec(node.model.joint_names)
        period = 1.0 / rate
        n = max(200, int(seconds * rate))
        out: dict[str, dict[str, float]] = {}
        for spaced in (False, True):
            for v in times.values():
                v.clear()
            _feed(node, codec, n, period, how if spaced else None)
            skip = n // 10  # the first ones load what a run has loaded long before
            out["spaced" if spaced else "back_to_back"] = {
                label: round(float(np.median(v[skip:])) * 1e6, 1) for label, v in times.items() if v[skip:]
            }
    finally:
        node.destroy_node()
        rclpy.try_shutdown(context=context)
    return {"robot": robot, "rate_hz": rate, "states": n, "idle": how, **out}


def _controller_node(context: Any, robot: str, rate: float) -> Any:
    """The controller node of ``robot`` at ``rate`` in ``context``, without markers."""
    from rclpy.parameter import Parameter

    from reldist_ros.nodes.controller_node import ControllerNode

    return ControllerNode(
        context=context,
        parameter_overrides=[
            Parameter("robot", value=robot),
            Parameter("rate", value=float(rate)),
            Parameter("markers_rate", value=0.0),
        ],
    )


def _wrap_sections(node: Any) -> dict[str, list[float]]:
    """Wrap every method of :data:`SECTIONS` on ``node``; the lists their times [s] go to."""
    times: dict[str, list[float]] = {label: [] for label, _, _ in SECTIONS}
    for label, path, name in SECTIONS:
        owner: Any = node
        for part in filter(None, path.split(".")):
            owner = getattr(owner, part)
        setattr(owner, name, _timed(getattr(owner, name), times[label]))
    return times


def _send_target(node: Any) -> None:
    """The robot file's first target, 5 cm off in x and y and 5 cm down, stamped now."""
    from geometry_msgs.msg import PoseStamped

    target = node.spec.targets[0]
    pose = PoseStamped()
    pose.header.frame_id = node.p["world_frame"]
    x, y, z = (float(v) for v in np.add(target.position, [0.05, 0.05, -0.05]))
    pose.pose.position.x, pose.pose.position.y, pose.pose.position.z = x, y, z
    pose.pose.orientation.w = 1.0
    pose.header.stamp.sec, pose.header.stamp.nanosec = divmod(time.time_ns(), 1_000_000_000)
    node._on_target(target.name, pose)


def _feed(node: Any, codec: Any, n: int, period: float, how: str | None) -> None:
    """``n`` states from home into the state callback, each from the last command.

    ``how``: None back to back, else the rest of each ``period`` idle as :func:`idle` waits.
    """
    q = node.model.home.copy()
    for _ in range(n):
        data = codec.encode(time.time_ns(), q, np.zeros_like(q))
        t0 = time.perf_counter()
        node._last_tick_perf = 0.0  # answer every state
        node._on_joint_state(data)
        if node._last_cmd is not None:
            q = node._last_cmd.position
        if how is not None:
            idle(max(0.0, period - (time.perf_counter() - t0)), how)


def idle(seconds: float, how: str) -> None:
    """Wait ``seconds`` as ``how`` says (``--idle``).

    ``sleep``; ``spin``: a busy loop (the thread stays on its CPU); ``tail``: sleep, then spin
    the last :data:`SPIN_TAIL` s.
    """
    end = time.perf_counter() + seconds
    if how == "sleep" or (how == "tail" and seconds > SPIN_TAIL):
        time.sleep(seconds if how == "sleep" else seconds - SPIN_TAIL)
    while time.perf_counter() < end:
        pass


def _timed(method: Any, into: list[float]) -> Any:
    """``method`` appending its wall time [s] to ``into`` at every call."""

    def timed(*a: Any, **k: Any) -> Any:
        t0 = time.perf_counter()
        try:
            return method(*a, **k)
        finally:
            into.append(time.perf_counter() - t0)

    return timed
