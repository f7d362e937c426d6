"""Through the camera only: a 12 cm ball pushed at the forearm at 0.5 m/s is kept clear (issue #20).

The ball is never given to the controller as an obstacle: the sim camera renders it (30 Hz,
320 x 240), the perception pipeline makes its spheres at the arm's configuration of the
frame, and the session gets them 20 ms later as the whole obstacle cloud, in the lock-step
ideal loop (bench/camera_push.py). PyBullet measures the real ball against the arm every
2 ms: with the qp law it never touches, and no sphere of the arm itself reaches the
controller; with avoidance none (the counterfactual) the same inputs collide.
"""

from __future__ import annotations

import pytest

from reldist_ros.bench.camera_push import forearm_push, run_camera_push
from reldist_ros.bench.robot import Robot


@pytest.fixture(scope="module")
def robot():
    r = Robot("lwr")
    yield r
    r.world.close()


@pytest.mark.slow
@pytest.mark.parametrize("seed", [0, 1, 2])
def test_a_ball_seen_only_through_the_camera_is_kept_clear_and_without_avoidance_collides(
    robot, seed: int
) -> None:
    case = forearm_push(robot, seed)
    kept = run_camera_push(robot, case, "qp")
    assert kept.frames >= 30 * case.duration - 1 and kept.max_spheres > 3
    assert kept.collision_samples == 0 and kept.min_clearance > 0.0, kept
    assert kept.self_spheres_near == 0
    assert kept.max_tip_error < 0.005
    hit = run_camera_push(robot, case, "off")
    assert hit.collision_samples > 0 and hit.min_clearance < 0.0, hit


@pytest.mark.slow
def test_the_camera_watching_the_arm_alone_sends_no_sphere_and_the_task_is_unchanged() -> None:
    from reldist_ros.bench.camera_push import run_camera_task

    without = run_camera_task(seconds=6.0, camera=False)
    seen = run_camera_task(seconds=6.0, camera=True)
    assert seen.frames >= 179 and seen.spheres == 0 and seen.near == 0
    assert seen.tip_error_mean <= 1.1 * without.tip_error_mean + 1e-9
    assert seen.tip_error_max <= 1.1 * without.tip_error_max + 1e-9
