"""A push through an obstacle_cloud sent in any order is kept clear as the sorted one is (issue #20).

The controller's velocity of a cloud sphere comes from the previous cloud's sphere matched to
it by place (core/obstacles.py ``match_cloud``), not by index, so the numbering of a cloud
changes nothing. Two pushes at the forearm at 0.5 m/s in the ideal loop, PyBullet's clearance
on the real link geometry every step:

* the dense blob of bench/dense.py (400 spheres filling a 15 cm ball, the whole cloud at 30 Hz),
* the 12 cm ball seen only through the sim camera (bench/camera_push.py),

each sent sorted, shuffled every frame, and renumbered every frame (``cloud_order``). Every
order gives the sorted run's clearance to 1 mm and no collision. Matched by index (before),
the renumbered blob collides (every sphere new in every frame: no velocity; the dense test
runs that counterfactual, ``_observe_cloud_by_index``) and the shuffled one fled the arm to
69-207 mm clear (velocities of up to 5 m/s in random directions). The counterfactuals of
the pushes (avoidance none collides) are test_dense's and test_through_camera's, on the same
inputs.
"""

from __future__ import annotations

from collections.abc import Iterator
from typing import Any

import numpy as np
import pytest

import reldist_ros.bench.laws as laws
from reldist_ros.bench.camera_push import cloud_order, forearm_push, run_camera_push
from reldist_ros.bench.dense import DENSE_SPHERES, blob_cloud, run_blob
from reldist_ros.bench.robot import Robot
from reldist_ros.core.obstacles import (
    MAX_VELOCITY_DT_NS,
    MIN_VELOCITY_DT_NS,
    ObstacleTracker,
    finite_difference,
)
from reldist_ros.core.session import Session


@pytest.fixture(scope="module")
def lwr() -> Iterator[Robot]:
    robot = Robot("lwr")
    yield robot
    robot.close()


def _reordering(order: str, seed: int) -> Any:
    """make_law_session, its session's set_cloud sending every cloud in ``order``."""
    make = laws.make_law_session
    rng = np.random.default_rng(seed)

    def wrapped(robot: Robot, law: str) -> Session:
        session = make(robot, law)
        set_cloud = session.set_cloud
        frames = [0]

        def reordered(index: Any, centres: Any, radii: Any, stamp_ns: int, now_ns: int) -> None:
            perm, idx = cloud_order(order, len(radii), frames[0], rng)
            frames[0] += 1
            set_cloud(idx, np.asarray(centres)[perm], np.asarray(radii)[perm], stamp_ns, now_ns)

        session.set_cloud = reordered  # type: ignore[method-assign]
        return session

    return wrapped


def _observe_cloud_by_index(
    self: ObstacleTracker, index: Any, centres: Any, stamp_ns: int, now_ns: int
) -> np.ndarray:
    """ObstacleTracker.observe_cloud as it was: each sphere's velocity from the previous cloud's
    sphere of the same index (the counterfactual of matching by place)."""
    idx = np.asarray(index, dtype=np.intp).reshape(-1)
    c = np.asarray(centres, dtype=float).reshape(idx.shape[0], 3)
    t = int(stamp_ns) if stamp_ns > 0 else int(now_ns)
    velocities = np.zeros_like(c)
    if self._cloud is not None:
        _, t_prev, prev_idx, prev_c, _ = self._cloud
        dt_ns = float(t - t_prev)
        if MIN_VELOCITY_DT_NS < dt_ns <= MAX_VELOCITY_DT_NS:
            _, a, b = np.intersect1d(idx, prev_idx, return_indices=True)
            velocities[a] = finite_difference(
                c[a], prev_c[b], np.full(a.shape[0], dt_ns), self.cloud_max_speed
            )
    self._cloud = (int(now_ns), t, idx.copy(), c.copy(), velocities.copy())
    return velocities


@pytest.mark.slow
@pytest.mark.parametrize("seed", [0, 1])
def test_the_dense_blob_in_any_order_is_kept_clear_as_the_sorted_one(
    lwr: Robot, seed: int, monkeypatch: pytest.MonkeyPatch
) -> None:
    blob = blob_cloud(lwr, seed, DENSE_SPHERES, speed=0.5)
    sorted_run = run_blob(lwr, "qp", blob)
    assert sorted_run.collision_samples == 0 and sorted_run.min_clearance > 0.0, sorted_run
    for order in ("fresh", "shuffled"):
        monkeypatch.setattr(laws, "make_law_session", _reordering(order, seed))
        run = run_blob(lwr, "qp", blob)
        monkeypatch.undo()
        assert run.collision_samples == 0 and run.min_clearance > 0.0, (order, run)
        assert abs(run.min_clearance - sorted_run.min_clearance) < 0.001, (order, run, sorted_run)
    # The counterfactual: matched by index, the renumbered blob has no velocities and collides.
    monkeypatch.setattr(laws, "make_law_session", _reordering("fresh", seed))
    monkeypatch.setattr(ObstacleTracker, "observe_cloud", _observe_cloud_by_index)
    by_index = run_blob(lwr, "qp", blob)
    print(f"seed {seed}: renumbered and matched by index: {by_index.min_clearance * 1e3:.1f} mm")
    assert by_index.collision_samples > 0 and by_index.min_clearance < 0.0, by_index


@pytest.mark.slow
def test_the_ball_through_the_camera_in_any_order_is_kept_clear_as_the_sorted_one(lwr: Robot) -> None:
    case = forearm_push(lwr, 0)
    sorted_run = run_camera_push(lwr, case, "qp")
    assert sorted_run.collision_samples == 0 and sorted_run.min_clearance > 0.0, sorted_run
    for order in ("fresh", "shuffled"):
        run = run_camera_push(lwr, case, "qp", order=order)
        assert run.collision_samples == 0 and run.min_clearance > 0.0, (order, run)
        assert abs(run.min_clearance - sorted_run.min_clearance) < 0.001, (order, run, sorted_run)


def test_cloud_order_numbers_and_permutes_as_it_says() -> None:
    rng = np.random.default_rng(0)
    perm, idx = cloud_order("sorted", 5, 3, rng)
    np.testing.assert_array_equal(perm, np.arange(5))
    np.testing.assert_array_equal(idx, np.arange(5))
    perm, idx = cloud_order("shuffled", 50, 0, rng)
    assert sorted(perm.tolist()) == list(range(50)) and perm.tolist() != list(range(50))
    np.testing.assert_array_equal(idx, np.arange(50))
    a = cloud_order("fresh", 5, 0, rng)[1]
    b = cloud_order("fresh", 5, 1, rng)[1]
    assert not set(a.tolist()) & set(b.tolist())
    with pytest.raises(ValueError, match="cloud order"):
        cloud_order("random", 5, 0, rng)
