"""Boxes, cylinders and spheres as obstacles: the geometry and its Jacobians (core/shapes.py).

The signed distance and normal of each shape against PyBullet's own collision geometry
(getClosestPoints of a GEOM_BOX / GEOM_CYLINDER body and a small ball; random shapes and
points inside and outside, near edges and corners) and against finite differences; the
obstacle edges and damper rows of shapes against finite differences of the distances.
"""

from __future__ import annotations

import numpy as np
import pybullet as pb
import pytest

from reldist_ros.core.config import load_robot, quaternion_matrix
from reldist_ros.core.robot import RobotModel
from reldist_ros.core.safety.rows import SafetyParams, shape_rows
from reldist_ros.core.shapes import BOX, CYLINDER, SPHERE, ShapeSet, half_extents, signed_distance
from reldist_ros.core.space import RelativeDistanceSpace

H = 1e-6
BALL = 0.01  # [m] the probe ball of the PyBullet queries (its radius is added back)
PB_DISTANCE_TOL = 1e-3  # [m] PyBullet's GJK/EPA and its rounded edges: measured <= 0.73 mm
PB_NORMAL_TOL = 0.05  # |n - n_pb| where the point is 2 cm or more from the surface


def random_shape(
    rng: np.random.Generator, kind: int
) -> tuple[np.ndarray, np.ndarray, np.ndarray, np.ndarray]:
    """(size (3,) as a marker's scale, half (3,), centre (3,), quaternion (4,)) of a random shape."""
    size = rng.uniform(0.05, 0.5, 3)
    if kind == CYLINDER:
        size[1] = size[0]
    quat = rng.normal(size=4)
    return size, half_extents(kind, size), rng.uniform(-0.3, 0.3, 3), quat / np.linalg.norm(quat)


def sample_points(rng: np.random.Generator, half: np.ndarray, n: int) -> np.ndarray:
    """Local points (n, 3): uniform in 1.5 times the shape's box, and near its edges and corners."""
    uniform = rng.uniform(-1.5, 1.5, (n, 3)) * half
    corner = np.sign(rng.uniform(-1, 1, (n, 3))) * half
    corner[: n // 2, 0] = rng.uniform(-1, 1, n // 2) * half[0]  # edges: one coordinate free
    near = corner + rng.normal(0.0, 0.02, (n, 3))
    return np.vstack([uniform, near])


@pytest.fixture(scope="module")
def bullet():
    cid = pb.connect(pb.DIRECT)
    ball = pb.createMultiBody(
        0, pb.createCollisionShape(pb.GEOM_SPHERE, radius=BALL, physicsClientId=cid), physicsClientId=cid
    )
    yield cid, ball
    pb.disconnect(cid)


@pytest.mark.parametrize("kind", [BOX, CYLINDER])
def test_signed_distance_and_normal_match_pybullet(bullet, kind: int) -> None:
    cid, ball = bullet
    rng = np.random.default_rng(kind)
    checked = inside = 0
    for _ in range(15):
        _, half, centre, quat = random_shape(rng, kind)
        rot = quaternion_matrix(quat)
        if kind == BOX:
            shape = pb.createCollisionShape(pb.GEOM_BOX, halfExtents=half.tolist(), physicsClientId=cid)
        else:
            shape = pb.createCollisionShape(
                pb.GEOM_CYLINDER, radius=float(half[0]), height=float(2 * half[2]), physicsClientId=cid
            )
        body = pb.createMultiBody(
            0, shape, basePosition=centre.tolist(), baseOrientation=quat.tolist(), physicsClientId=cid
        )
        points = centre + sample_points(rng, half, 12) @ rot.T
        sd, normal = signed_distance(points, np.array([kind]), centre[None], rot[None], half[None])
        for p, d, n in zip(points, sd[:, 0], normal[:, 0], strict=True):
            pb.resetBasePositionAndOrientation(ball, p.tolist(), [0, 0, 0, 1], physicsClientId=cid)
            pt = min(pb.getClosestPoints(body, ball, 10.0, physicsClientId=cid), key=lambda x: x[8])
            assert abs(pt[8] + BALL - d) < PB_DISTANCE_TOL, (p, d, pt[8] + BALL)
            if abs(d) > 0.02:
                assert np.linalg.norm(-np.array(pt[7]) - n) < PB_NORMAL_TOL, (p, d, n, pt[7])
            checked += 1
            inside += d < 0
        pb.removeBody(body, physicsClientId=cid)
    assert checked == 15 * 24 and inside > 10  # inside points were checked too


@pytest.mark.parametrize("kind", [BOX, CYLINDER, SPHERE])
def test_normal_is_the_gradient_of_the_signed_distance(kind: int) -> None:
    rng = np.random.default_rng(10 + kind)
    for _ in range(10):
        _, half, centre, quat = random_shape(rng, kind)
        rot = quaternion_matrix(quat)
        args = (np.array([kind]), centre[None], rot[None], half[None])
        points = centre + sample_points(rng, half, 20) @ rot.T
        _, normal = signed_distance(points, *args)
        num = np.stack(
            [
                (signed_distance(points + H * e, *args)[0] - signed_distance(points - H * e, *args)[0])[:, 0]
                / (2 * H)
                for e in np.eye(3)
            ],
            axis=1,
        )
        # Away from the creases of the distance field (where two faces are equally near)
        # the gradient is the normal, and it is a unit vector everywhere.
        smooth = np.all(np.abs(num - normal[:, 0]) < 1e-5, axis=1)
        assert smooth.mean() > 0.9
        np.testing.assert_allclose(np.linalg.norm(normal[:, 0], axis=1), 1.0, atol=1e-12)
        np.testing.assert_allclose(np.linalg.norm(num[smooth], axis=1), 1.0, atol=1e-5)


def test_box_distance_by_hand() -> None:
    """A unit box at the origin: faces, an edge, a corner, inside."""
    half = np.array([[0.5, 0.5, 0.5]])
    pts = np.array([[1.0, 0, 0], [1.0, 1.0, 0], [1.0, 1.0, 1.0], [0.2, 0, 0], [0, 0, -0.4]])
    sd, n = signed_distance(pts, np.array([BOX]), np.zeros((1, 3)), np.eye(3)[None], half)
    np.testing.assert_allclose(sd[:, 0], [0.5, np.sqrt(0.5), np.sqrt(0.75), -0.3, -0.1])
    np.testing.assert_allclose(n[3, 0], [1, 0, 0])
    np.testing.assert_allclose(n[4, 0], [0, 0, -1])
    np.testing.assert_allclose(n[2, 0], np.ones(3) / np.sqrt(3))


@pytest.fixture(scope="module")
def lwr() -> RobotModel:
    return RobotModel(load_robot("lwr"))


def shape_space(model: RobotModel, rng: np.random.Generator, moving: bool) -> RelativeDistanceSpace:
    """A space with every pair of a box, a cylinder and a sphere shape in influence, and a sphere."""
    space = RelativeDistanceSpace(model, obstacle_k=15.0, obstacle_influence=100.0, obstacle_lookahead=0.1)
    for i, kind in enumerate((BOX, CYLINDER, SPHERE)):
        _, half, _, quat = random_shape(rng, kind)
        v = rng.normal(0.0, 0.4, 3) if moving and i == 1 else np.zeros(3)
        centre = rng.uniform(-0.5, 0.5, 3) + [0.4, 0.0, 0.5]
        space.shapes.upsert(("s", i), kind, centre, quaternion_matrix(quat), half, space.w_safe, v)
    space.add_obstacle("ball", rng.uniform(-0.5, 0.5, 3) + [0.4, 0.0, 0.5], 0.05)
    return space


@pytest.mark.parametrize("seed", range(5))
def test_shape_edge_jacobians_by_finite_differences(lwr: RobotModel, seed: int) -> None:
    rng = np.random.default_rng(400 + seed)
    space = shape_space(lwr, rng, moving=seed % 2 == 1)
    q = lwr.random_configuration(rng)
    ev = space.evaluate(lwr.compute(q))
    mc = space.obstacle_edges.points.shape[0]
    assert ev.obstacle.pairs is not None and ev.obstacle.size == mc * 4  # 3 shapes + 1 sphere, all active

    def phi(x: np.ndarray) -> np.ndarray:
        return space.evaluate(lwr.compute(x)).phi

    num = np.stack([(phi(q + H * e) - phi(q - H * e)) / (2 * H) for e in np.eye(q.shape[0])], axis=1)
    assert np.max(np.abs(num - ev.jacobian)) < 1e-6


def test_shape_edges_on_the_exact_distance(lwr: RobotModel) -> None:
    """Without the lookahead, every shape edge has d = sd - r_j and phi = w (1 - e^(-k d))."""
    rng = np.random.default_rng(7)
    space = shape_space(lwr, rng, moving=False)
    state = lwr.compute(lwr.home)
    ev = space.evaluate(state)
    jj, ee = ev.obstacle.pairs
    e = space.obstacle_edges
    shape = ee >= 1  # slot 0 is the sphere
    sd, _ = space.shapes.signed_distances(state.positions[e.points])
    expected = sd[jj[shape], ee[shape] - 1] - e.radii[jj[shape]]
    np.testing.assert_allclose(ev.obstacle.distance[shape], expected, atol=1e-12)
    w = space.w_safe
    np.testing.assert_allclose(ev.obstacle.phi[shape], w * (1 - np.exp(-e.k * expected)), atol=1e-12)
    assert space.clearance(state) == pytest.approx(min(ev.obstacle.distance.min(), np.inf))


@pytest.mark.parametrize("seed", range(3))
def test_shape_damper_rows_are_the_derivatives_of_the_distances(lwr: RobotModel, seed: int) -> None:
    rng = np.random.default_rng(500 + seed)
    space = shape_space(lwr, rng, moving=True)
    q = lwr.random_configuration(rng)
    state = lwr.compute(q)
    e = space.obstacle_edges
    pairs = space.shape_pairs(state)
    assert pairs is not None and pairs is space.shape_pairs(state)  # once per state
    params = SafetyParams(influence=100.0)
    rows = shape_rows(state, e.points, pairs, 1, params)

    def distances(x: np.ndarray) -> np.ndarray:  # (Mc * S,) in the pairs' order
        sd, _ = space.shapes.signed_distances(lwr.compute(x).positions[e.points])
        return (sd - e.radii[:, None]).reshape(-1)

    num = np.stack(
        [(distances(q + H * v) - distances(q - H * v)) / (2 * H) for v in np.eye(q.shape[0])], axis=1
    )
    point_of = {int(p): j for j, p in enumerate(e.points)}
    kept = [point_of[int(p)] * 3 + int(s) - 1 for p, s in zip(rows.first, rows.second, strict=True)]
    assert len(kept) > 0
    np.testing.assert_allclose(distances(q)[kept], rows.distance, atol=1e-12)
    assert np.max(np.abs(num[kept] - rows.a)) < 1e-6
    along = np.einsum("mi,mi->m", pairs.normal[kept], pairs.velocities[kept])
    margin = params.distance + params.speed_time * np.maximum(along, 0.0)
    np.testing.assert_allclose(rows.b, along - params.damper * (rows.distance - margin), atol=1e-12)


@pytest.mark.parametrize("seed", range(3))
def test_phi_dot_of_moving_shapes(lwr: RobotModel, seed: int) -> None:
    """dPhi/dt of moving shapes equals the finite difference of moving them (lookahead included)."""
    rng = np.random.default_rng(600 + seed)
    space = shape_space(lwr, rng, moving=True)
    state = lwr.compute(lwr.random_configuration(rng))
    ev = space.evaluate(state)
    assert ev.phi_dot is not None
    shapes = list(space.shapes)

    def phi_at(dt: float) -> np.ndarray:
        for s in shapes:
            c = np.array(s.centre) + np.array(s.velocity) * dt
            space.shapes.upsert(s.key, s.kind, c, np.array(s.rotation), s.half, space.w_safe, s.velocity)
        out = space.evaluate(state).phi
        for s in shapes:
            space.shapes.upsert(
                s.key, s.kind, s.centre, np.array(s.rotation), s.half, space.w_safe, s.velocity
            )
        return out

    num = (phi_at(H) - phi_at(-H)) / (2 * H)
    assert np.max(np.abs(num - ev.phi_dot)) < 1e-6


def test_a_box_and_a_hand_closing_on_the_forearm_make_a_pinch_row(lwr: RobotModel) -> None:
    """The forearm between a box and a sphere closing on it from opposite sides: a pinch row whose
    pair has the box; without the hand there is no pinch."""
    from reldist_ros.core.safety.pinch import shape_pinch_rows
    from reldist_ros.core.safety.rows import KIND_PINCH

    space = RelativeDistanceSpace(lwr)
    state = lwr.compute(lwr.home)
    e = space.obstacle_edges
    j = lwr.point_index("link4_0")
    p = state.positions[j]
    space.shapes.upsert(
        "box", BOX, p - [0.0, 0.07 + 0.03 + 0.1, 0.0], np.eye(3), (0.1, 0.1, 0.1), 1.0, (0, 0.5, 0)
    )
    pairs = space.shape_pairs(state)
    hand = (p + [0.0, 0.07 + 0.03 + 0.05, 0.0])[None], np.array([0.05]), np.array([[0.0, -0.5, 0.0]])
    params = SafetyParams()
    rows = shape_pinch_rows(state, e.points, e.radii, *hand, pairs, 1, lwr.v_max, params)
    mine = (rows.kind == KIND_PINCH) & (rows.first == j)
    assert mine.any() and np.all(rows.second[mine] == 1)  # slot E + 0: the box
    empty = np.zeros((0, 3)), np.zeros(0), None
    alone = shape_pinch_rows(state, e.points, e.radii, *empty, pairs, 0, lwr.v_max, params)
    assert alone.size == 0


@pytest.mark.parametrize("seed", range(4))
def test_compiled_shape_kernels_match_the_numpy_references(lwr: RobotModel, seed: int) -> None:
    """kernels.shape_distances / shape_pairs / shape_edges and compiled_rows.shape_rows against
    core/shapes.py, edges.shape_edges and rows.shape_rows (RELDIST_KERNELS=numpy), to round-off."""
    from reldist_ros.core import kernels
    from reldist_ros.core.edges import shape_edges

    rng = np.random.default_rng(700 + seed)
    space = shape_space(lwr, rng, moving=seed % 2 == 1)
    e = space.obstacle_edges
    state = lwr.compute(lwr.random_configuration(rng))
    params = SafetyParams(influence=0.5)
    out = {}
    for name in ("numpy", "numba"):
        with kernels.using(name):
            space.shapes.version += 1  # no cached pairs across the two
            pairs = space.shape_pairs(state)
            assert pairs is not None
            block = shape_edges(e, state, pairs, 1)
            rows = shape_rows(state, e.points, pairs, 1, params)
            out[name] = (pairs, block, rows)
    (p0, b0, r0), (p1, b1, r1) = out["numpy"], out["numba"]
    for f in ("distance", "normal", "closest", "centres", "radii", "ahead_distance", "ahead_normal"):
        x, y = getattr(p0, f), getattr(p1, f)
        assert (x is None) == (y is None)
        if x is not None:
            np.testing.assert_allclose(x, y, atol=1e-12, err_msg=f)
    for f in ("phi", "phi_star", "distance", "jacobian", "phi_dot"):
        x, y = getattr(b0, f), getattr(b1, f)
        assert (x is None) == (y is None)
        if x is not None:
            np.testing.assert_allclose(x, y, atol=1e-12, err_msg=f)
    for x, y in zip(b0.pairs, b1.pairs, strict=True):
        np.testing.assert_array_equal(x, y)
    for f in ("a", "b", "distance", "margin"):
        np.testing.assert_allclose(getattr(r0, f), getattr(r1, f), atol=1e-12, err_msg=f)
    for f in ("kind", "first", "second"):
        np.testing.assert_array_equal(getattr(r0, f), getattr(r1, f))
    assert r0.size > 0 and b0.size > 0


@pytest.mark.parametrize("kind", [BOX, CYLINDER, SPHERE])
def test_the_planners_sphere_cover_encloses_each_shape(kind: int) -> None:
    """ShapeSet.cover (the planner's spheres): every point inside a shape is inside a cover sphere,
    and the cover reaches at most a cell's half diagonal beyond the shape."""
    rng = np.random.default_rng(20 + kind)
    for _ in range(5):
        _, half, centre, quat = random_shape(rng, kind)
        shapes = ShapeSet()
        rot = quaternion_matrix(quat)
        shapes.upsert("s", kind, centre, rot, half, 1.0)
        c, r = shapes.cover()
        assert c.shape[0] == r.shape[0] > 0
        pts = centre + rng.uniform(-1, 1, (3000, 3)) * half @ rot.T
        sd, _ = shapes.signed_distances(pts)
        inside = pts[sd[:, 0] < 0]
        gap = np.linalg.norm(inside[:, None, :] - c[None], axis=2) - r[None]
        assert inside.shape[0] > 100 and np.all(gap.min(axis=1) <= 1e-12)
        far, _ = shapes.signed_distances(c)
        assert np.all(far[:, 0] - r[:, None].ravel() <= 1e-12)  # every cover sphere reaches the shape
        if kind != SPHERE:
            assert r.max() <= 0.5 * np.sqrt(3) * 0.05 + 1e-12
