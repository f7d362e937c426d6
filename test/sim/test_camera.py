"""The sim depth camera's deprojection (sim/camera.py) against PyBullet's rayTest and a ball's surface.

PyBullet's rayTest intersects the exact collision geometry; the tiny renderer draws the
tessellated visual meshes, so the two differ by the tessellation (a few millimetres; up to
7 mm on an obstacle sphere, whose visual mesh is coarse). At
pixels inside surfaces (no depth edge next to them) the deprojected point lies within 1 cm
of the ray's hit (median within 3 mm); every point seen on a ball lies on its sphere (within 8 mm); a pixel
that sees nothing is NaN; a point 1 m straight ahead is 1 m along optical z.
"""

from __future__ import annotations

import numpy as np
import pytest
from numpy.lib.stride_tricks import sliding_window_view

from reldist_ros.core.config import load_robot
from reldist_ros.core.exceptions import InvalidParameter
from reldist_ros.sim.camera import DepthCamera, Intrinsics
from reldist_ros.sim.world import World

EYE_POSE = [1.6, 0.9, 1.0, -0.382, -0.729, 0.5031, 0.2636]  # the camera node's default
BALL = ((0.45, 0.3, 0.55), 0.06)


@pytest.fixture(scope="module")
def world():
    w = World.from_spec(load_robot("lwr"), gravity=False)
    yield w
    w.close()


def interior_pixels(z: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """Rows and columns whose 3 x 3 neighbourhood has depth, within 1 cm."""
    win = sliding_window_view(np.pad(z, 1, constant_values=np.nan), (3, 3))
    finite = np.all(np.isfinite(win), axis=(2, 3))
    spread = np.where(finite, np.nanmax(np.where(finite[..., None, None], win, 0), axis=(2, 3)), np.inf)
    spread -= np.where(finite, np.nanmin(np.where(finite[..., None, None], win, 0), axis=(2, 3)), 0)
    return np.nonzero(finite & (spread < 0.01))


@pytest.mark.parametrize("size", [(640, 480), (320, 240)])
def test_deprojected_points_are_where_pybullets_rays_hit(world: World, size: tuple[int, int]) -> None:
    rng = np.random.default_rng(size[0])
    world.reset(np.asarray(load_robot("lwr").home))
    world.upsert_obstacle("ball", *BALL)
    camera = DepthCamera(world, EYE_POSE, Intrinsics(*size))
    pts = camera.points()
    assert pts.shape == (size[1], size[0], 3) and pts.dtype == np.float32
    rows, cols = interior_pixels(pts[:, :, 2])
    assert rows.size > 50
    pick = rng.choice(rows.size, 60, replace=False)
    rays = [camera.pixel_ray(int(rows[i]), int(cols[i]), 6.0) for i in pick]
    hits = world.ray_test([a for a, _ in rays], [b for _, b in rays])
    rot, t = camera.world_from_optical[:3, :3], camera.world_from_optical[:3, 3]
    seen = pts[rows[pick], cols[pick]].astype(float) @ rot.T + t
    err = np.linalg.norm(hits - seen, axis=1)
    assert np.all(np.isfinite(err)), "every ray through a pixel with depth hits something"
    assert np.median(err) < 0.003 and err.max() < 0.01
    world.remove_obstacle("ball")


def test_points_on_a_ball_lie_on_its_sphere_and_empty_pixels_are_nan(world: World) -> None:
    world.reset(np.asarray(load_robot("lwr").home))
    world.upsert_obstacle("ball", *BALL)
    camera = DepthCamera(world, EYE_POSE, Intrinsics(320, 240))
    pts = camera.points().reshape(-1, 3).astype(float)
    world.remove_obstacle("ball")
    rot, t = camera.world_from_optical[:3, :3], camera.world_from_optical[:3, 3]
    finite = np.all(np.isfinite(pts), axis=1)
    assert 0.02 < finite.mean() < 0.9 and np.all(np.isnan(pts[~finite]))
    p = pts[finite] @ rot.T + t
    r = np.linalg.norm(p - np.array(BALL[0]), axis=1)
    on_ball = r < BALL[1] + 0.02
    assert on_ball.sum() > 200
    assert np.all(np.abs(r[on_ball] - BALL[1]) < 0.008)  # the renderer's sphere is a coarse mesh


def test_straight_ahead_is_optical_z_and_intrinsics_are_checked(world: World) -> None:
    world.reset(np.asarray(load_robot("lwr").home))
    # camera 1 m in front of the ball along world -x, looking along +x: optical z = world x
    c, r = np.array(BALL[0]), BALL[1]
    world.upsert_obstacle("ball", c, r)
    pose = [c[0] - 1.0, c[1], c[2], -0.5, 0.5, -0.5, 0.5]  # optical z = +x, x = -y, y = -z
    camera = DepthCamera(world, pose, Intrinsics(161, 121))
    centre = camera.points()[60, 80]
    world.remove_obstacle("ball")
    assert np.allclose(centre, [0.0, 0.0, 1.0 - r], atol=0.005)  # the mesh's pole
    with pytest.raises(InvalidParameter, match="near"):
        Intrinsics(near=2.0, far=1.0).check()
    with pytest.raises(InvalidParameter, match="unit quaternion"):
        DepthCamera(world, [0, 0, 0, 1, 1, 0, 0])
