"""The perception pipeline (perception/pipeline.py) on clouds the sim camera renders of the LWR.

The self-filter is checked on the arm's own rendered surface (PyBullet draws the URDF's
geometry; the filter knows only the robot file's spheres): at home and at seeded random
configurations no sphere comes out within 2 cm of the arm's spheres, while a ball next to
the forearm is kept, and without the self-filter (its counterfactual) the arm itself comes
out. The spheres enclose every kept point; an object taken out of view is gone from the
next frame; the crop box removes what lies outside it; the joint history puts the arm where
it was at the cloud's stamp (with the newest state instead, the moving arm comes out).
"""

from __future__ import annotations

import numpy as np
import pytest

from reldist_ros.core.config import load_robot
from reldist_ros.core.exceptions import InvalidInput, InvalidParameter
from reldist_ros.core.robot import RobotModel
from reldist_ros.perception.cloud import xyz_cloud, xyz_points
from reldist_ros.perception.history import JointHistory
from reldist_ros.perception.pipeline import (
    Pipeline,
    PipelineConfig,
    voxel_spheres,
    voxel_spheres_sorted,
)
from reldist_ros.perception.pose import CameraPose, look_at_pose, pose_matrix
from reldist_ros.sim.camera import DepthCamera, Intrinsics
from reldist_ros.sim.world import World

EYE, LOOK = (1.6, 0.9, 1.0), (0.3, 0.0, 0.4)
BALL = (("ball", 0), (0.45, 0.3, 0.55), 0.06)  # 12 cm, beside the forearm at home


@pytest.fixture(scope="module")
def rig():
    spec = load_robot("lwr")
    model = RobotModel(spec)
    world = World.from_spec(spec, gravity=False)
    pose = look_at_pose(EYE, LOOK)
    camera = DepthCamera(world, pose, Intrinsics(320, 240))
    yield spec, model, world, camera, pose_matrix(pose)
    world.close()


def frame_points(camera: DepthCamera) -> np.ndarray:
    """The camera's finite points as the node reads them: through the PointCloud2 bytes."""
    return xyz_points(*xyz_cloud(camera.points()))


def gaps(pipeline: Pipeline, q: np.ndarray, centres: np.ndarray, radii: np.ndarray) -> np.ndarray:
    """(k,) [m] surface distance of each output sphere to the nearest of the arm's (unpadded) spheres."""
    arm_c, arm_r = pipeline.robot_spheres(q)
    arm_r = arm_r - pipeline.config.padding
    d = np.linalg.norm(centres[:, None, :] - arm_c[None], axis=2) - radii[:, None] - arm_r[None]
    return d.min(axis=1) if d.size else np.zeros(0)


def configurations(model: RobotModel, n: int) -> list[np.ndarray]:
    rng = np.random.default_rng(20)
    return [model.home] + [model.random_configuration(rng, 0.3) for _ in range(n)]


@pytest.mark.parametrize("i", range(4))
def test_the_arm_alone_gives_no_sphere_near_itself_and_without_the_filter_it_would(rig, i: int) -> None:
    _spec, model, world, camera, world_from_cam = rig
    q = configurations(model, 3)[i]
    world.clear_obstacles()
    world.reset(q)
    pts = frame_points(camera)
    assert pts.shape[0] > 500, "the arm is in view"
    pipeline = Pipeline(model)
    frame = pipeline.process(pts, world_from_cam, q)
    assert frame.self_filtered > 500
    assert np.all(gaps(pipeline, q, frame.centres, frame.radii) >= 0.02), "a sphere within 2 cm of the arm"
    unfiltered = pipeline.process(pts, world_from_cam, None)  # the counterfactual: no self-filter
    assert unfiltered.spheres > 5 and np.any(gaps(pipeline, q, unfiltered.centres, unfiltered.radii) < 0.0)


def test_a_ball_beside_the_forearm_is_kept_and_enclosed_then_gone_from_the_next_frame(rig) -> None:
    _spec, model, world, camera, world_from_cam = rig
    q = model.home
    world.reset(q)
    key, centre, radius = BALL
    world.upsert_obstacle(key, centre, radius)
    pipeline = Pipeline(model)
    pts = frame_points(camera)
    frame = pipeline.process(pts, world_from_cam, q)
    assert frame.spheres >= 3
    # every sphere is on the ball: its centre within the ball's radius + a voxel of its centre
    assert np.all(np.linalg.norm(frame.centres - np.array(centre), axis=1) < radius + 0.05)
    # every kept point is inside a sphere (the pipeline's own kept points, recomputed here)
    p = pts @ world_from_cam[:3, :3].T + world_from_cam[:3, 3]
    arm_c, arm_r = pipeline.robot_spheres(q)
    kept = p[np.all(np.linalg.norm(p[:, None] - arm_c[None], axis=2) >= arm_r[None], axis=1)]
    assert kept.shape[0] == frame.kept > 100
    inside = np.linalg.norm(kept[:, None] - frame.centres[None], axis=2) <= frame.radii[None]
    assert np.all(inside.any(axis=1))
    # taken out of view: the next frame has none
    world.remove_obstacle(key)
    assert pipeline.process(frame_points(camera), world_from_cam, q).spheres == 0


def test_spheres_enclose_every_point_and_stay_within_max_spheres() -> None:
    rng = np.random.default_rng(1)
    model = RobotModel(load_robot("lwr"))
    pts = rng.uniform(-0.5, 0.5, (3000, 3)).astype(np.float32) + np.float32(2.5)  # away from the arm
    for max_spheres, voxel in [(100000, 0.05), (300, 0.05), (20, 0.02)]:
        config = PipelineConfig(
            crop_lower=(-5, -5, -5), crop_upper=(5, 5, 5), voxel_size=voxel, max_spheres=max_spheres
        )
        frame = Pipeline(model, config).process(pts, np.eye(4), model.home)
        assert frame.kept == 3000 and 0 < frame.spheres <= max_spheres
        assert frame.voxel_size >= voxel
        d = np.linalg.norm(pts[:, None, :].astype(float) - frame.centres[None], axis=2) - frame.radii[None]
        assert np.all(d.min(axis=1) <= 0.0), "a point outside every sphere"


def test_the_two_voxelizations_agree() -> None:
    rng = np.random.default_rng(2)
    pts = rng.normal(0.0, 0.3, (5000, 3)).astype(np.float32)
    a_c, a_r = voxel_spheres(pts, 0.05, np.zeros(3), 0.01)
    b_c, b_r = voxel_spheres_sorted(pts, 0.05, np.zeros(3), 0.01)
    order_a, order_b = np.lexsort(a_c.T), np.lexsort(b_c.T)
    assert np.allclose(a_c[order_a], b_c[order_b]) and np.allclose(a_r[order_a], b_r[order_b])


def test_the_crop_box_removes_what_lies_outside() -> None:
    model = RobotModel(load_robot("lwr"))
    config = PipelineConfig(crop_lower=(0.0, 0.0, 0.0), crop_upper=(1.0, 1.0, 1.0))
    pts = np.array([[0.9, 0.9, 0.9], [1.1, 0.5, 0.5], [0.5, -0.1, 0.5], [0.5, 0.5, 1.5]], dtype=np.float32)
    frame = Pipeline(model, config).process(pts, np.eye(4), None)
    assert (frame.points_in, frame.cropped, frame.spheres) == (4, 3, 1)
    # the pose applies before the crop: shifted by -1 m in x, the second point is inside
    shift = np.eye(4)
    shift[0, 3] = -0.5
    assert Pipeline(model, config).process(pts, shift, None).cropped == 2
    with pytest.raises(InvalidParameter, match="crop_upper"):
        PipelineConfig(crop_lower=(0, 0, 0), crop_upper=(1, 0, 1)).check()


def test_the_arm_where_it_was_at_the_stamp_is_filtered_not_where_it_is_now(rig) -> None:
    _spec, model, world, camera, world_from_cam = rig
    q0 = model.home
    q1 = q0 + np.array([0.6, 0.0, 0.0, 0.4, 0.0, 0.0, 0.0])  # the arm swung away since the exposure
    world.clear_obstacles()
    world.reset(q0)
    pts = frame_points(camera)
    history = JointHistory(model.nv)
    for i in range(11):
        history.add(1_000_000_000 + i * 10_000_000, q0 + (q1 - q0) * i / 10)
    pipeline = Pipeline(model)
    assert np.allclose(history.at(1_000_000_000), q0)
    assert pipeline.process(pts, world_from_cam, history.at(1_000_000_000)).spheres == 0
    assert pipeline.process(pts, world_from_cam, history.at(history.newest_ns)).spheres > 5  # counterfactual


def test_the_joint_history_interpolates_and_refuses_stamps_far_outside() -> None:
    h = JointHistory(2, capacity=4, max_extrapolation_ns=100)
    with pytest.raises(InvalidInput, match="no joint_states"):
        h.at(0)
    for t, q in [(1000, (0.0, 0.0)), (2000, (1.0, -1.0)), (3000, (2.0, 0.0))]:
        h.add(t, q)
    assert np.allclose(h.at(1500), (0.5, -0.5)) and np.allclose(h.at(2750), (1.75, -0.25))
    assert np.allclose(h.at(950), (0.0, 0.0)) and np.allclose(h.at(3100), (2.0, 0.0))
    with pytest.raises(InvalidInput, match="outside the joint states"):
        h.at(3101)
    for t in (4000, 5000, 6000):  # the ring keeps the last 4
        h.add(t, (t / 1000.0, 0.0))
    with pytest.raises(InvalidInput):
        h.at(2000)
    h.add(10, (9.0, 9.0))  # the clock went back: a new run
    assert len(h) == 1 and np.allclose(h.at(50), (9.0, 9.0))


def test_the_camera_pose_sources() -> None:
    model = RobotModel(load_robot("lwr"))
    static = look_at_pose(EYE, LOOK)
    pose = CameraPose(model, "world", "camera_depth_optical_frame", camera_pose=static)
    assert pose.source == "camera_pose"
    assert np.allclose(pose.world_from_cloud("world", None), np.eye(4))
    assert np.allclose(pose.world_from_cloud("camera_depth_optical_frame", None), pose_matrix(static))
    assert pose.world_from_cloud("other_frame", None) is None
    wrist = CameraPose(model, "world", "cam", camera_link="lwr_link_7", link_offset=(0, 0, 0.1, 0, 0, 0, 1))
    q = model.home
    expected = model.frame_placement(q, "lwr_link_7")
    expected[:3, 3] += expected[:3, 2] * 0.1
    assert np.allclose(wrist.world_from_cloud("cam", q), expected)
    assert CameraPose(model, "world", "cam").world_from_cloud("cam", q) is None
    with pytest.raises(InvalidParameter, match="not a frame of the robot"):
        CameraPose(model, "world", "cam", camera_link="no_such_link")
    with pytest.raises(InvalidParameter, match="unit quaternion"):
        pose_matrix([0, 0, 0, 0, 0, 0, 2])


def test_thickness_moves_spheres_back_along_the_ray_and_keeps_them_enclosing() -> None:
    from reldist_ros.perception.pipeline import thicken

    rng = np.random.default_rng(4)
    eye = np.array([1.0, 2.0, 3.0])
    centres, radii = rng.uniform(-1, 1, (50, 3)), rng.uniform(0.01, 0.05, 50)
    new_c, new_r = thicken(centres, radii, eye, 0.06)
    back = np.linalg.norm(new_c - eye, axis=1) - np.linalg.norm(centres - eye, axis=1)
    assert np.allclose(back, 0.03) and np.allclose(new_r, radii + 0.03)
    # each old sphere lies inside its new one: |c' - c| + r <= r'
    assert np.all(np.linalg.norm(new_c - centres, axis=1) + radii <= new_r + 1e-12)
    with pytest.raises(InvalidParameter, match="thickness"):
        PipelineConfig(thickness=-0.1).check()
