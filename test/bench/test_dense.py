"""The dense path stays safe (issue #20, item 5): a cloud of 400 spheres closing on the arm.

The blob of bench/dense.py (400 spheres of 2-5 cm filling a ball of 15 cm) is pushed at the
forearm, stops where it was, holds and goes back, given to the shipped Session as the whole
obstacle cloud at 30 Hz, in the ideal loop. PyBullet's clearance on the real link geometry:
with the safety layer the arm is kept clear; with avoidance ``none`` (law ``off``, the
counterfactual) the same inputs collide. Not a timing test: ``bench --dense`` prints the speed.
"""

from __future__ import annotations

from collections.abc import Iterator

import pytest

from reldist_ros.bench.dense import DENSE_SPHERES, blob_cloud, run_blob
from reldist_ros.bench.robot import Robot


@pytest.fixture(scope="module")
def lwr() -> Iterator[Robot]:
    robot = Robot("lwr")
    yield robot
    robot.close()


@pytest.mark.slow
@pytest.mark.parametrize("seed", [0, 1])
def test_a_dense_cloud_pushed_at_the_forearm_is_kept_clear_and_collides_without_avoidance(
    lwr: Robot, seed: int
) -> None:
    blob = blob_cloud(lwr, seed, DENSE_SPHERES, speed=0.5)
    off = run_blob(lwr, "off", blob)
    assert off.collision_samples > 0, f"the counterfactual must collide ({off.min_clearance * 1e3:.1f} mm)"
    qp = run_blob(lwr, "qp", blob)
    assert qp.rows_max > 100, qp  # the dense path: hundreds of rows
    assert qp.refused == 0
    assert qp.collision_samples == 0 and qp.min_clearance > 0.0, qp
