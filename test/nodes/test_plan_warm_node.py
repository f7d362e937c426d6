"""The controller node starts its planner process when it starts (``plan_warm``), not with motion.

Started with the first target instead, the process's second of CPU came just as a push did
(safety_bench --mode realtime, Baxter: 3 of 6 pushes at 0.25-0.5 m/s collided while it loaded).
"""

from __future__ import annotations

import pytest
import rclpy
from rclpy.parameter import Parameter

from reldist_ros.nodes.controller_node import ControllerNode

pytestmark = pytest.mark.realtime  # the planner process started within a deadline


@pytest.mark.parametrize(("robot", "warm"), [("lwr", True), ("baxter", True), ("lwr", False)])
def test_the_planner_process_starts_with_the_node(ros_context: rclpy.Context, robot: str, warm: bool) -> None:
    params = {"robot": robot, "use_sim_time": True, "markers_rate": 0.0}
    if not warm:
        params["plan_warm"] = False
    node = ControllerNode(
        context=ros_context, parameter_overrides=[Parameter(k, value=v) for k, v in params.items()]
    )
    try:
        recovery = node.session.recovery
        assert recovery is not None  # the shipped robots have a task goal: recovery:=plan by default
        worker = recovery.worker
        if warm:  # before any state, target or executor spin
            assert worker is not None and worker._proc is not None and worker._proc.poll() is None
            assert worker.ready.wait(timeout=60.0), "the planner process did not get ready"
        else:
            assert worker is None
    finally:
        node.destroy_node()
    if warm:
        assert worker._proc is None  # destroy_node stopped it
