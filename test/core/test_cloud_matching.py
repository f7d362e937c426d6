"""obstacle_cloud velocities from matching by place, not by index (core/obstacles.py, issue #20).

A perception pipeline sends its whole current set of spheres in every message, and nothing
says that sphere i of one message is sphere i of the last: clusters may come in any order or
with fresh numbers. The tracker matches each sphere to the previous cloud's sphere nearest to
it (carried on at its velocity) within cloud_max_speed times the clouds' interval. The
velocities of a cloud sent sorted, shuffled every frame or renumbered every frame are the
same, and right; matched by index (before), a shuffled cloud got velocities of up to 5 m/s in
random directions and a renumbered one none at all.
"""

from __future__ import annotations

import numpy as np
import pytest

from reldist_ros.core.config import load_robot
from reldist_ros.core.exceptions import InvalidParameter
from reldist_ros.core.obstacles import CLOUD_MAX_SPEED, ObstacleTracker, match_cloud
from reldist_ros.core.session import Session

RATE = 30.0  # [Hz] a camera's clouds
FRAME_NS = round(1e9 / RATE)
BALL_SPEED = np.array([0.5, 0.0, 0.0])  # [m/s] the push speed


def _scene(frame: int) -> np.ndarray:
    """(n, 3) [m]: a still wall of 5 cm voxels and a ball of them moving at BALL_SPEED, in a fixed order."""
    g = np.arange(0.0, 0.5, 0.05)
    wall = np.stack(np.meshgrid(g, g, indexing="ij"), axis=-1).reshape(-1, 2)
    wall = np.column_stack([wall[:, 0], np.full(wall.shape[0], 0.8), wall[:, 1]])
    u = np.arange(-0.1, 0.101, 0.05)
    ball = np.stack(np.meshgrid(u, u, u, indexing="ij"), axis=-1).reshape(-1, 3)
    ball = ball[np.linalg.norm(ball, axis=1) <= 0.12] + [0.2, 0.3, 0.5]
    return np.vstack([wall, ball + BALL_SPEED * frame / RATE])


def _velocities(order: str, frames: int = 6, seed: int = 0) -> list[np.ndarray]:
    """Each frame's velocities (n, 3) in the scene's own order, the cloud sent in ``order``."""
    tr = ObstacleTracker()
    rng = np.random.default_rng(seed)
    out = []
    for f in range(frames):
        c = _scene(f)
        n = c.shape[0]
        perm = rng.permutation(n) if order == "shuffled" else np.arange(n)
        index = np.arange(n) + (f * n if order == "fresh" else 0)  # fresh: numbers never used before
        t = 1_000_000_000 + f * FRAME_NS
        v = tr.observe_cloud(index, c[perm], t, t)
        back = np.empty_like(v)
        back[perm] = v
        out.append(back)
    return out


@pytest.mark.parametrize("order", ["shuffled", "fresh"])
def test_a_cloud_shuffled_or_renumbered_every_frame_gets_the_velocities_of_the_sorted_one(order: str) -> None:
    sorted_v = _velocities("sorted")
    other = _velocities(order)
    for f, (a, b) in enumerate(zip(sorted_v, other, strict=True)):
        np.testing.assert_allclose(b, a, atol=1e-12, err_msg=f"frame {f}")


def test_the_matched_velocities_are_the_true_ones() -> None:
    n_wall = 100
    for f, v in enumerate(_velocities("shuffled")):
        np.testing.assert_allclose(v[:n_wall], 0.0, atol=1e-12)  # the wall stands still
        expected = BALL_SPEED if f else np.zeros(3)  # the first cloud: nothing to match
        np.testing.assert_allclose(v[n_wall:], np.broadcast_to(expected, v[n_wall:].shape), atol=1e-9)


def test_a_sphere_beyond_the_gate_or_new_gets_no_velocity_and_the_same_stamp_keeps_them() -> None:
    tr = ObstacleTracker(cloud_max_speed=1.0)
    t0, dt = 1_000_000_000, 20_000_000  # 20 ms: the gate is 2 cm
    tr.observe_cloud([0, 1], [[0.0, 0.0, 0.0], [1.0, 0.0, 0.0]], t0, t0)
    v = tr.observe_cloud(
        [5, 6, 7],
        [[1.03, 0.0, 0.0], [0.018, 0.0, 0.0], [0.5, 0.5, 0.5]],  # 1.5 m/s, 0.9 m/s, new
        t0 + dt,
        t0 + dt,
    )
    np.testing.assert_allclose(v, [[0.0, 0.0, 0.0], [0.9, 0.0, 0.0], [0.0, 0.0, 0.0]], atol=1e-12)
    again = tr.observe_cloud([9, 8], [[0.5, 0.5, 0.5], [0.018, 0.0, 0.0]], t0 + dt, t0 + 2 * dt)
    np.testing.assert_allclose(again, [[0.0, 0.0, 0.0], [0.9, 0.0, 0.0]], atol=1e-12)  # same instant
    later = tr.observe_cloud([0], [[0.036, 0.0, 0.0]], t0 + 2 * dt, t0 + 2 * dt)  # carried on: 0.9 m/s
    np.testing.assert_allclose(later, [[0.9, 0.0, 0.0]], atol=1e-12)
    assert len(tr) == 1
    assert ObstacleTracker().cloud_max_speed == CLOUD_MAX_SPEED


def test_match_cloud_is_the_nearest_within_the_gate_by_brute_force() -> None:
    rng = np.random.default_rng(3)
    centres, reference, gate = rng.uniform(0, 1, (200, 3)), rng.uniform(0, 1, (300, 3)), 0.08
    found, j = match_cloud(centres, reference, gate)
    d = np.linalg.norm(centres[:, None] - reference[None], axis=2)  # (200, 300)
    np.testing.assert_array_equal(found, d.min(axis=1) <= gate)
    np.testing.assert_array_equal(j, d.argmin(axis=1)[found])
    assert 0 < found.sum() < 200
    empty, none = match_cloud(centres, np.zeros((0, 3)), gate)
    assert not empty.any() and none.shape == (0,)


def test_the_session_takes_cloud_max_speed_and_refuses_a_bad_one() -> None:
    s = Session(load_robot("lwr"), {"recovery": "off", "cloud_max_speed": 0.5})
    assert s.obstacles.cloud_max_speed == 0.5
    t0, dt = 1_000_000_000, 20_000_000
    s.set_cloud([0], [[0.5, 0.5, 0.8]], [0.05], t0, t0)
    s.set_cloud([3], [[0.5, 0.515, 0.8]], [0.05], t0 + dt, t0 + dt)  # 0.75 m/s: beyond the gate
    assert s.space.obstacles.arrays()[2] is None  # nothing moves
    s.set_parameters({"cloud_max_speed": 1.0})
    s.set_cloud([4], [[0.5, 0.53, 0.8]], [0.05], t0 + 2 * dt, t0 + 2 * dt)
    np.testing.assert_allclose(s.space.obstacles.arrays()[2], [[0.0, 0.75, 0.0]], atol=1e-9)
    with pytest.raises(InvalidParameter, match="cloud_max_speed"):
        s.set_parameters({"cloud_max_speed": 0.0})
