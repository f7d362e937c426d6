"""Through the camera only, as processes: sim + controller + camera + perception, real time (slow).

The case (bench/camera_push.py: a 12 cm ball pushed at the LWR's forearm at 0.5 m/s) is
replayed as markers to the sim (the real ball, its clearance) and the camera; the
controller's ``obstacles`` are remapped away, so it knows the ball only from the perception
node's ``obstacle_cloud`` of the camera's 320 x 240 frames at 30 Hz. Everything runs in real
time, as on a robot: in lock-step the sim does not wait for the camera, and at 2-3 times real
time on this machine the camera's frames came 2-3 times later in sim time than they do in a
real cell (the qp law then touched the ball, by up to 19 mm, in three runs of four). With the qp law
the recorded sim/clearance never goes below zero; with avoidance none the same run collides.
"""

from __future__ import annotations

from pathlib import Path

import pytest

from reldist_ros.bench.camera_push import forearm_push, run_system_camera_push
from reldist_ros.bench.robot import Robot


@pytest.mark.slow
@pytest.mark.timeout(600)
def test_a_ball_seen_only_through_the_camera_processes_is_kept_clear(tmp_path: Path, domain: int) -> None:
    robot = Robot("lwr")
    try:
        case = forearm_push(robot, 1)
        clearance, hits, info = run_system_camera_push(robot, case, "qp", tmp_path)
        assert hits == 0 and clearance > 0.0, (clearance, info)
        clearance, hits, info = run_system_camera_push(robot, case, "off", tmp_path)
        assert hits > 0 and clearance < 0.0, (clearance, info)
    finally:
        robot.world.close()
