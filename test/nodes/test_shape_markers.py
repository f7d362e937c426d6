"""CUBE, CYLINDER and SPHERE_LIST markers into the controller (nodes/inputs.py, core/obstacle_input.py).

The message conversion (poses, scales, a SPHERE_LIST's points in its marker's pose; an
ellipsoid or an elliptic cylinder enclosed with a warning), then the session: a box is a
shape with its velocity from the header stamps, a list is one sphere per point (resent
shorter, or deleted, its spheres leave), a DELETEALL leaves a static scene, and the markers
of reldist/markers draw the shapes.
"""

from __future__ import annotations

import numpy as np
import pytest
from builtin_interfaces.msg import Time
from geometry_msgs.msg import Point
from visualization_msgs.msg import Marker, MarkerArray

from reldist_ros.core.config import load_robot, quaternion_matrix
from reldist_ros.core.obstacles import ObstacleUpdate
from reldist_ros.core.session import Session
from reldist_ros.core.shapes import BOX, CYLINDER
from reldist_ros.nodes.controller_status import rotation_quaternion, shape_markers
from reldist_ros.nodes.inputs import markers_to_updates

QUARTER_Z = (0.0, 0.0, np.sin(np.pi / 4), np.cos(np.pi / 4))  # a quarter turn about z


def marker(kind: int, i: int, position, scale, orientation=(0.0, 0.0, 0.0, 1.0), action=Marker.ADD) -> Marker:
    m = Marker(ns="m", id=i, type=kind, action=action)
    m.header.frame_id = "world"
    m.pose.position.x, m.pose.position.y, m.pose.position.z = (float(v) for v in position)
    o = m.pose.orientation
    o.x, o.y, o.z, o.w = (float(v) for v in orientation)
    m.scale.x, m.scale.y, m.scale.z = (float(v) for v in scale)
    return m


def test_cube_cylinder_and_sphere_list_markers_convert() -> None:
    cube = marker(Marker.CUBE, 1, (0.5, 0.0, 0.2), (0.2, 0.4, 0.1), QUARTER_Z)
    cyl = marker(Marker.CYLINDER, 2, (0.4, 0.1, 0.3), (0.1, 0.1, 0.5))
    lst = marker(Marker.SPHERE_LIST, 3, (1.0, 0.0, 0.0), (0.06, 0.06, 0.06), QUARTER_Z)
    lst.points = [Point(x=0.1, y=0.0, z=0.0), Point(x=0.0, y=0.0, z=0.2)]
    unset = marker(Marker.CUBE, 4, (0.0, 0.0, 0.0), (0.1, 0.1, 0.1), (0.0, 0.0, 0.0, 0.0))
    updates, errors = markers_to_updates(MarkerArray(markers=[cube, cyl, lst, unset]), "world")
    assert errors == []
    box, cylinder, spheres, identity = updates
    assert (box.shape, box.size, box.centre) == ("box", (0.2, 0.4, 0.1), (0.5, 0.0, 0.2))
    np.testing.assert_allclose(box.orientation, QUARTER_Z)
    assert (cylinder.shape, cylinder.size) == ("cylinder", (0.1, 0.1, 0.5))
    assert spheres.shape == "sphere_list" and spheres.radius == pytest.approx(0.03)
    # The points are in the marker's pose: turned a quarter about z, then moved to (1, 0, 0).
    np.testing.assert_allclose(spheres.points, [(1.0, 0.1, 0.0), (1.0, 0.0, 0.2)], atol=1e-12)
    assert identity.orientation == (0.0, 0.0, 0.0, 1.0)  # an unset quaternion is the identity (RViz)


def test_ellipsoids_and_elliptic_cylinders_are_enclosed_with_a_warning() -> None:
    egg = marker(Marker.SPHERE, 1, (0.5, 0.0, 0.5), (0.1, 0.3, 0.2))
    oval = marker(Marker.CYLINDER, 2, (0.5, 0.0, 0.5), (0.1, 0.3, 0.2))
    updates, errors = markers_to_updates(MarkerArray(markers=[egg, oval]), "world")
    assert errors == []
    assert updates[0].radius == pytest.approx(0.15) and "ellipsoid" in updates[0].warning
    assert updates[1].size == (0.3, 0.3, 0.2) and "elliptic" in updates[1].warning
    s = Session(load_robot("lwr"))
    warnings = s.apply_obstacles(updates, 0, 0)
    assert any("enclosed" in w for w in warnings) and len(s.space.obstacles) == 1 and len(s.space.shapes) == 1


@pytest.mark.parametrize(
    ("m", "says"),
    [
        (marker(Marker.ARROW, 1, (0, 0, 0), (0.1, 0.1, 0.1)), "supported are"),
        (marker(Marker.CUBE, 1, (0, 0, 0), (0.1, -0.1, 0.1)), "scale"),
        (marker(Marker.CUBE, 1, (0, 0, 0), (0.1, 0.1, 0.1), (0.0, 0.0, 0.5, 0.5)), "unit quaternion"),
        (marker(Marker.CYLINDER, 1, (0, 0, float("nan")), (0.1, 0.1, 0.1)), "non-finite"),
    ],
)
def test_bad_shape_markers_are_dropped_naming_what_is_wrong(m: Marker, says: str) -> None:
    updates, errors = markers_to_updates(MarkerArray(markers=[m]), "world")
    assert updates == [] and says in errors[0]


def stamp(t_ns: int) -> Time:
    return Time(sec=t_ns // 10**9, nanosec=t_ns % 10**9)


def test_a_box_is_a_shape_moving_at_its_stamps_velocity() -> None:
    s = Session(load_robot("lwr"))
    for t_ns, x in ((0, 0.5), (100_000_000, 0.52)):
        m = marker(Marker.CUBE, 1, (x, 0.0, 0.2), (0.2, 0.2, 0.2), QUARTER_Z)
        m.header.stamp = stamp(t_ns)
        updates, _ = markers_to_updates(MarkerArray(markers=[m]), "world")
        assert s.apply_obstacles(updates, t_ns, t_ns) == []
    (box,) = list(s.space.shapes)
    assert box.kind == BOX and box.key == ("m", 1)
    np.testing.assert_allclose(box.velocity, (0.2, 0.0, 0.0), atol=1e-9)
    np.testing.assert_allclose(np.array(box.rotation), quaternion_matrix(QUARTER_Z), atol=1e-12)
    assert len(s.space.obstacles) == 0
    # The same key as a sphere now: the shape leaves; DELETE removes it.
    s.apply_obstacles([ObstacleUpdate("upsert", ("m", 1), (0.5, 0.0, 0.2), 0.1)], 0, 0)
    assert len(s.space.shapes) == 0 and len(s.space.obstacles) == 1
    s.apply_obstacles([ObstacleUpdate("delete", ("m", 1))], 0, 0)
    assert len(s.space.obstacles) == 0


def test_a_sphere_list_is_one_sphere_per_point_and_leaves_whole() -> None:
    s = Session(load_robot("lwr"), {"scene": "lwr_table"})
    lst = marker(Marker.SPHERE_LIST, 7, (0.0, 0.0, 0.0), (0.1, 0.1, 0.1))
    lst.points = [Point(x=0.3, y=0.1 * i, z=0.6) for i in range(3)]
    cyl = marker(Marker.CYLINDER, 8, (0.3, -0.3, 0.5), (0.1, 0.1, 0.3))
    s.apply_obstacles(markers_to_updates(MarkerArray(markers=[lst, cyl]), "world")[0], 0, 0)
    assert set(s.space.obstacles.keys) == {("m", 7, 0), ("m", 7, 1), ("m", 7, 2)}
    assert [x.kind for x in s.space.shapes if not x.static] == [CYLINDER]
    lst.points = lst.points[:2]
    s.apply_obstacles(markers_to_updates(MarkerArray(markers=[lst]), "world")[0], 0, 0)
    assert set(s.space.obstacles.keys) == {("m", 7, 0), ("m", 7, 1)}
    s.apply_obstacles([ObstacleUpdate("delete", ("m", 7))], 0, 0)
    assert len(s.space.obstacles) == 0
    s.apply_obstacles([ObstacleUpdate("clear")], 0, 0)  # the cylinder leaves, the table stays
    assert len(s.space.shapes) == 5 and all(x.static for x in s.space.shapes)
    assert s.drops == {}


def test_a_shape_marker_expires_with_its_lifetime() -> None:
    s = Session(load_robot("lwr"))
    m = marker(Marker.CUBE, 1, (0.5, 0.3, 0.5), (0.1, 0.1, 0.1))
    m.lifetime.nanosec = 200_000_000
    s.apply_obstacles(markers_to_updates(MarkerArray(markers=[m]), "world")[0], 0, 0)
    assert len(s.space.shapes) == 1
    s.expire(300_000_000)
    assert len(s.space.shapes) == 0


def test_the_markers_draw_the_shapes() -> None:
    s = Session(load_robot("lwr"), {"scene": "lwr_table"})
    drawn = shape_markers(s.space, "world", Time())
    assert [m.type for m in drawn] == [Marker.CUBE] + [Marker.CYLINDER] * 4
    top = drawn[0]
    assert (top.scale.x, top.scale.y, top.scale.z) == pytest.approx((0.5, 0.8, 0.04))
    rng = np.random.default_rng(0)
    for _ in range(20):
        q = rng.normal(size=4)
        q /= np.linalg.norm(q)
        back = np.array(rotation_quaternion(quaternion_matrix(q)))
        assert min(np.linalg.norm(back - q), np.linalg.norm(back + q)) < 1e-9
