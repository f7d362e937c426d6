"""psi, Phi and Phi* against hand-computed cases, and the incremental structure (Eq. 4-7, 14-18).

The robot is a planar 2R arm (test/data/planar2.urdf, links 1.0 m and 0.5 m) whose point
positions can be written down by hand: elbow = (cos q1, sin q1, 0), tip = elbow +
0.5 (cos(q1+q2), sin(q1+q2), 0).
"""

from __future__ import annotations

import math
from pathlib import Path

import numpy as np
import pytest

from reldist_ros.core.config import load_robot_file
from reldist_ros.core.exceptions import ConfigError, InvalidInput
from reldist_ros.core.robot import RobotModel
from reldist_ros.core.space import ObstacleSet, RelativeDistanceSpace

DATA = Path(__file__).resolve().parents[1] / "data"


@pytest.fixture(scope="module")
def planar() -> RobotModel:
    return RobotModel(load_robot_file(DATA / "planar2.yaml"))


def hand_points(q1: float, q2: float) -> dict[str, np.ndarray]:
    elbow = np.array([math.cos(q1), math.sin(q1), 0.0])
    along = np.array([math.cos(q1 + q2), math.sin(q1 + q2), 0.0])
    return {"elbow": elbow, "mid": elbow + 0.25 * along, "tip": elbow + 0.5 * along}


def test_points_match_hand_kinematics(planar: RobotModel) -> None:
    q = np.array([0.3, -0.7])
    state = planar.compute(q)
    hand = hand_points(*q)
    for i, name in enumerate(planar.point_names):
        np.testing.assert_allclose(state.positions[i], hand[name], atol=1e-12)
    # d tip / d q1 = z x tip (the tip rotates about the origin)
    np.testing.assert_allclose(state.jacobians[2][:, 0], np.cross([0, 0, 1.0], hand["tip"]), atol=1e-12)


def test_phi_and_phi_star_hand_computed(planar: RobotModel) -> None:
    q = np.array([0.0, math.pi / 2])  # elbow (1,0,0), tip (1,0.5,0)
    space = RelativeDistanceSpace(planar, w_safe=0.8, obstacle_k=10.0, obstacle_influence=1.0)
    space.set_goal("tip", [1.0, 0.5 + 0.2, 0.0])  # 0.2 m from the tip
    space.set_link_targets([0.7])
    space.add_obstacle("ball", [1.0, -0.4, 0.0], 0.1)  # 0.4 from elbow, 0.9 from tip
    ev = space.evaluate(planar.compute(q))
    link, goal, obs = ev.blocks
    # link edge elbow-tip: psi = d = 0.5, weight 1
    np.testing.assert_allclose(link.phi, [0.5])
    np.testing.assert_allclose(link.phi_star, [0.7])
    # goal 'tip': w (1 - exp(-k d)) with w=2, k=4, d=0.2; goal 'fold' (elbow to tip, robot-robot):
    # d = 0.5, w=0.5, k=3, desired 0.1
    np.testing.assert_allclose(goal.distance, [0.2, 0.5])
    np.testing.assert_allclose(goal.phi, [2 * (1 - math.exp(-0.8)), 0.5 * (1 - math.exp(-1.5))])
    np.testing.assert_allclose(goal.phi_star, [0.0, 0.1])
    # obstacle: only the collision points (elbow r=0.1, mid r=0.05); surface distance =
    # centre distance - r_point - r_obstacle; mid is at (1, 0.25, 0)
    np.testing.assert_allclose(np.sort(obs.distance), np.sort([0.4 - 0.1 - 0.1, 0.65 - 0.05 - 0.1]))
    assert obs.active_count == 2
    np.testing.assert_allclose(obs.phi, 0.8 * (1 - np.exp(-10.0 * obs.distance)))
    np.testing.assert_allclose(obs.phi_star, [0.8, 0.8])  # Eq. 18: phi*_obs = w_safe
    np.testing.assert_allclose(ev.phi_star, np.concatenate([[0.7], [0.0, 0.1], [0.8, 0.8]]))
    assert ev.cost == pytest.approx(np.linalg.norm(ev.phi_star - ev.phi))


def test_influence_distance_switches_obstacle_edges(planar: RobotModel) -> None:
    q = np.array([0.0, 0.0])  # elbow (1,0,0), mid (1.25,0,0)
    space = RelativeDistanceSpace(planar, obstacle_influence=0.25)
    space.add_obstacle("o", [1.0, 0.5, 0.0], 0.1)  # elbow surface distance 0.3, mid ~0.41
    assert space.evaluate(planar.compute(q)).count("obstacle") == 0
    space.add_obstacle("o", [1.0, 0.4, 0.0], 0.1)  # moved: elbow 0.2 (active), mid 0.32 (not)
    ev = space.evaluate(planar.compute(q))
    assert ev.count("obstacle") == 1
    obs = ev.obstacle
    np.testing.assert_allclose(obs.distance[obs.active], [0.2])
    inactive = ~obs.active
    np.testing.assert_array_equal(obs.phi[inactive], obs.phi_star[inactive])  # no cost, no push
    np.testing.assert_array_equal(obs.jacobian[inactive], 0.0)


def test_coincident_points_give_finite_values(planar: RobotModel) -> None:
    q = np.array([0.0, 0.0])
    space = RelativeDistanceSpace(planar, obstacle_influence=1.0)
    space.set_goal("tip", [1.5, 0.0, 0.0])  # exactly at the tip: d = 0
    space.add_obstacle("o", [1.0, 0.0, 0.0], 0.1)  # centred on the elbow
    ev = space.evaluate(planar.compute(q))
    assert np.all(np.isfinite(ev.phi)) and np.all(np.isfinite(ev.jacobian))
    assert ev.goal.distance[0] == 0.0
    np.testing.assert_array_equal(ev.goal.jacobian[0], 0.0)


def rows_by_key(space: RelativeDistanceSpace, q: np.ndarray) -> dict[tuple[int, object], tuple[float, float]]:
    ev = space.evaluate(space.model.compute(q))
    rows, jj, ee = ev.obstacle_pairs()
    keys = space.obstacles.keys
    obs = ev.obstacle
    return {(int(j), keys[e]): (obs.phi[i], obs.phi_star[i]) for i, j, e in zip(rows, jj, ee, strict=True)}


def test_add_and_remove_keep_the_existing_plan(planar: RobotModel) -> None:
    q = np.array([0.2, 0.4])
    space = RelativeDistanceSpace(planar, obstacle_influence=10.0, w_safe=0.6)
    for i in range(5):
        space.add_obstacle(i, [0.5 + 0.1 * i, 0.8, 0.0], 0.05)
    before = rows_by_key(space, q)
    goal_before = space.evaluate(planar.compute(q)).goal.phi_star.copy()
    space.add_obstacle("new", [1.2, -0.5, 0.0], 0.1, w_safe=0.9)
    after_add = rows_by_key(space, q)
    assert {k: v for k, v in after_add.items() if k[1] != "new"} == before
    assert {v[1] for k, v in after_add.items() if k[1] == "new"} == {0.9}  # Eq. 18: its w_safe
    space.remove_obstacle(1)
    after_remove = rows_by_key(space, q)
    assert after_remove == {k: v for k, v in after_add.items() if k[1] != 1}
    np.testing.assert_array_equal(space.evaluate(planar.compute(q)).goal.phi_star, goal_before)


def test_obstacle_set_is_constant_time_swap_remove() -> None:
    obstacles = ObstacleSet(capacity=4)
    for i in range(4):
        obstacles.upsert(i, [i, 0, 0], 0.1, 1.0)
    buffers = obstacles.arrays()[0].base
    assert obstacles.remove(0) and not obstacles.remove(0)
    assert obstacles.keys == (3, 1, 2)  # the last slot moved into the hole; nothing else moved
    assert obstacles.arrays()[0].base is buffers  # no reallocation, no copy of the plan
    np.testing.assert_array_equal(obstacles.arrays()[0][:, 0], [3, 1, 2])
    obstacles.upsert("x", [9, 9, 9], 0.2, 1.0)
    obstacles.upsert("y", [8, 8, 8], 0.2, 1.0)  # grows past capacity
    assert len(obstacles) == 5 and obstacles.get("x").centre == (9.0, 9.0, 9.0)


@pytest.mark.parametrize(
    ("centre", "radius"),
    [
        ([np.nan, 0, 0], 0.1),
        ([0, np.inf, 0], 0.1),
        ([0, 0, 0], 0.0),
        ([0, 0, 0], -0.1),
        ([0, 0, 0], 1e6),
        ([0, 0], 0.1),
    ],
)
def test_bad_obstacles_are_refused_and_change_nothing(centre: list[float], radius: float) -> None:
    obstacles = ObstacleSet()
    obstacles.upsert("ok", [0, 0, 0], 0.1, 1.0)
    with pytest.raises(InvalidInput):
        obstacles.upsert("ok", centre, radius, 1.0)
    assert obstacles.get("ok").centre == (0.0, 0.0, 0.0) and len(obstacles) == 1


def test_bad_config_values_are_refused(planar: RobotModel) -> None:
    with pytest.raises(ConfigError):
        RelativeDistanceSpace(planar, obstacle_k=-1.0)
    with pytest.raises(InvalidInput):
        RelativeDistanceSpace(planar).set_goal("tip", [np.nan, 0, 0])
    with pytest.raises(ConfigError):
        RelativeDistanceSpace(planar).set_goal("nope", [0, 0, 0])


def test_a_big_far_scene_keeps_only_its_active_edges(planar: RobotModel) -> None:
    """1000 obstacles of which a few are near: the compact layout holds the same active edges."""
    from reldist_ros.core.edges import COMPACT_MIN_PAIRS

    rng = np.random.default_rng(3)
    q = np.array([0.3, 0.4])
    space = RelativeDistanceSpace(planar, obstacle_influence=0.3)
    far = rng.uniform(-1.0, 1.0, (1000, 3)) * 0.5 + [5.0, 5.0, 0.0]
    for i, c in enumerate(far):
        space.add_obstacle(("far", i), c, 0.05, velocity=(0.1, 0.0, 0.0))
    near = [(1.0, 0.5, 0.0), (0.6, 0.1, 0.0)]
    for i, c in enumerate(near):
        space.add_obstacle(("near", i), c, 0.05, velocity=(0.0, -0.2, 0.0))
    state = planar.compute(q)
    ev = space.evaluate(state)
    obs = ev.obstacle
    assert obs.pairs is not None and COMPACT_MIN_PAIRS < 2 * 1002  # compact
    rows, points, slots = ev.obstacle_pairs()
    keys = space.obstacles.keys
    assert {keys[e][0] for e in slots} == {"near"} and obs.size == ev.count("obstacle") > 0
    # The same edges as the dense layout of just the near obstacles.
    dense = RelativeDistanceSpace(planar, obstacle_influence=0.3)
    for i, c in enumerate(near):
        dense.add_obstacle(("near", i), c, 0.05, velocity=(0.0, -0.2, 0.0))
    ev_d = dense.evaluate(state)
    r_d, p_d, e_d = ev_d.obstacle_pairs()
    got = {
        (int(p), keys[e]): (obs.phi[r], obs.phi_star[r], tuple(obs.jacobian[r]), obs.phi_dot[r])
        for r, p, e in zip(rows, points, slots, strict=True)
    }
    want = {
        (int(p), dense.obstacles.keys[e]): (
            ev_d.obstacle.phi[r],
            ev_d.obstacle.phi_star[r],
            tuple(ev_d.obstacle.jacobian[r]),
            ev_d.obstacle.phi_dot[r],
        )
        for r, p, e in zip(r_d, p_d, e_d, strict=True)
    }
    assert got.keys() == want.keys()
    for k in got:
        np.testing.assert_allclose(
            np.hstack([got[k][:2], got[k][2], got[k][3]]),
            np.hstack([want[k][:2], want[k][2], want[k][3]]),
            atol=1e-12,
        )


def per_key_cloud(space: RelativeDistanceSpace, present: set, index: np.ndarray, centres, radii, v) -> set:
    """The per-key path of a cloud message: remove the spheres that left, upsert the rest."""
    keys = [("cloud", int(i)) for i in index]
    for key in present - set(keys):
        space.remove_obstacle(key)
    space.obstacles.upsert_many(keys, centres, radii, space.w_safe, v)
    return set(keys)


def obstacle_table(obstacles: ObstacleSet) -> dict:
    keys = obstacles.keys
    assert len(keys) == len(set(keys)) == len(obstacles)
    c, r, v, w = obstacles.arrays()
    for slot, key in enumerate(keys):  # every key finds its own slot
        assert key in obstacles and obstacles.get(key).centre == tuple(c[slot])
    vv = np.zeros_like(c) if v is None else v
    return {k: (tuple(c[i]), r[i], tuple(vv[i]), w[i]) for i, k in enumerate(keys)}


def edges_by_key(space: RelativeDistanceSpace, state) -> dict:
    ev = space.evaluate(state)
    rows, jj, ee = ev.obstacle_pairs()
    keys, obs = space.obstacles.keys, ev.obstacle
    phi_dot = obs.phi_dot if obs.phi_dot is not None else np.zeros(obs.size)
    return {
        (int(j), keys[e]): (obs.phi[i], obs.phi_star[i], obs.distance[i], obs.jacobian[i], phi_dot[i])
        for i, j, e in zip(rows, jj, ee, strict=True)
    }


def assert_same_edges(a: dict, b: dict) -> None:
    assert a.keys() == b.keys()
    for k, x in a.items():
        for p, q in zip(x, b[k], strict=True):
            np.testing.assert_allclose(p, q, rtol=1e-12, atol=1e-14)


@pytest.mark.parametrize("seed", range(6))
def test_a_bulk_cloud_is_the_per_key_cloud(planar: RobotModel, seed: int) -> None:
    """set_cloud gives the obstacle set, Phi, Phi* and J of the per-key path, whatever comes and goes."""
    rng = np.random.default_rng(seed)
    bulk = RelativeDistanceSpace(planar, obstacle_influence=0.4, obstacle_lookahead=0.1)
    ref = RelativeDistanceSpace(planar, obstacle_influence=0.4, obstacle_lookahead=0.1)
    present: set = set()
    n_max = 60 if seed % 2 else 400  # dense and compact layouts, with and without the prefilter
    for step in range(40):
        keep = rng.random(n_max) < rng.uniform(0.3, 1.0)  # spheres leave and come back
        index = np.nonzero(keep)[0]
        k = index.shape[0]
        centres = rng.uniform(-1.6, 1.6, (k, 3)) * [1.0, 1.0, 0.2]
        radii = rng.uniform(0.01, 0.1, k)
        v = rng.normal(size=(k, 3)) * (rng.random((k, 1)) < 0.3) if step % 3 else np.zeros((k, 3))
        left = bulk.obstacles.set_cloud("cloud", index, centres, radii, bulk.w_safe, v)
        before = present
        present = per_key_cloud(ref, present, index, centres, radii, v)
        assert {("cloud", int(i)) for i in left} == before - present
        op = rng.integers(4)
        centre = rng.uniform(-1, 1, 3) * [1, 1, 0]
        victim = sorted(ref.obstacles.keys, key=repr)[(7 * step) % max(1, len(ref.obstacles))]
        for space in (bulk, ref):  # keyed obstacles in between, some named like cloud spheres
            if op == 0:
                space.add_obstacle(("marker", step), centre, 0.05)
            elif op == 1 and len(space.obstacles):
                assert space.remove_obstacle(victim)
        if op == 1:  # the removed key may be a cloud sphere: the per-key path forgets it too
            present = {key for key in present if key in ref.obstacles}
        if op == 2:  # a marker named like a sphere: a cloud that has it takes it over, else it stays
            key = ("cloud", int(rng.integers(n_max + 20)))
            for space in (bulk, ref):
                space.add_obstacle(key, [0.5, 0.5, 0.0], 0.07, velocity=(0.1, 0.0, 0.0))
        if step == 25:
            for space in (bulk, ref):
                space.obstacles.clear()
            present = set()
        assert obstacle_table(bulk.obstacles) == obstacle_table(ref.obstacles)
        state = planar.compute(rng.uniform(-math.pi, math.pi, 2))
        assert_same_edges(edges_by_key(bulk, state), edges_by_key(ref, state))
        a, b = bulk.evaluate(state), ref.evaluate(state)
        assert a.cost == pytest.approx(b.cost, rel=1e-12, abs=1e-14)
        np.testing.assert_allclose(
            a.jacobian.T @ a.jacobian, b.jacobian.T @ b.jacobian, rtol=1e-10, atol=1e-12
        )


def test_a_cloud_refuses_bad_values_and_changes_nothing() -> None:
    obstacles = ObstacleSet()
    obstacles.upsert("a", [0, 0, 0], 0.1, 1.0)
    obstacles.set_cloud("cloud", [0, 2], [[1, 0, 0], [2, 0, 0]], [0.1, 0.1], 1.0)
    before = obstacle_table(obstacles)
    bad = [
        (("cloud", [0, 1], [[1, 0, 0], [np.nan, 0, 0]], [0.1, 0.1], 1.0), "finite"),
        (("cloud", [0, 1], [[1, 0, 0], [2, 0, 0]], [0.1, 0.0], 1.0), "radii"),
        (("cloud", [1, 1], [[1, 0, 0], [2, 0, 0]], [0.1, 0.1], 1.0), "distinct"),
        (("cloud", [-1, 1], [[1, 0, 0], [2, 0, 0]], [0.1, 0.1], 1.0), "distinct"),
        (("cloud", [0.5, 1], [[1, 0, 0], [2, 0, 0]], [0.1, 0.1], 1.0), "integers"),
        (("other", [0, 1], [[1, 0, 0], [2, 0, 0]], [0.1, 0.1], 1.0), "namespace"),
        (("cloud", [0, 1], [[1, 0, 0], [2, 0, 0]], [0.1, 0.1], 0.0), "w_safe"),
    ]
    for args, what in bad:
        with pytest.raises(InvalidInput, match=what):
            obstacles.set_cloud(*args)
        assert obstacle_table(obstacles) == before
    assert obstacles.set_cloud("cloud", [], np.zeros((0, 3)), [], 1.0).tolist() == [0, 2]
    assert obstacles.keys == ("a",) and obstacles.cloud_size == 0


def test_cloud_centres_and_stamp() -> None:
    obstacles = ObstacleSet(capacity=2)
    obstacles.set_cloud("cloud", [3, 5, 9], np.arange(9.0).reshape(3, 3), [0.1] * 3, 1.0, stamp=7)
    obstacles.upsert("x", [9, 9, 9], 0.2, 1.0)  # a keyed obstacle moves the first sphere to the end
    present, centres = obstacles.cloud_centres([9, 4, 3, -1, 10_000])
    assert present.tolist() == [True, False, True, False, False] and obstacles.cloud_stamp == 7
    np.testing.assert_array_equal(centres, [[6, 7, 8], [0, 1, 2]])
    assert obstacles.keys == ("x", ("cloud", 5), ("cloud", 9), ("cloud", 3))
    assert obstacles.remove(("cloud", 5)) and not obstacles.remove(("cloud", 5))
    assert obstacles.keys == ("x", ("cloud", 3), ("cloud", 9))  # the last sphere filled the hole
    assert obstacles.remove("x") and obstacles.keys == (("cloud", 9), ("cloud", 3))
    assert obstacle_table(obstacles) == {
        ("cloud", 9): ((6.0, 7.0, 8.0), 0.1, (0.0, 0.0, 0.0), 1.0),
        ("cloud", 3): ((0.0, 1.0, 2.0), 0.1, (0.0, 0.0, 0.0), 1.0),
    }


@pytest.fixture(scope="module")
def lwr() -> RobotModel:
    from reldist_ros.core.config import load_robot

    return RobotModel(load_robot("lwr"))


def active_pairs(block, n_obstacles: int) -> tuple[np.ndarray, list[np.ndarray]]:
    """(collision point row, obstacle slot) of each active edge, sorted, and its phi, phi*, d, J, phi_dot."""
    if block.pairs is not None:
        jj, ee = block.pairs
        rows = np.arange(jj.shape[0])
    else:
        rows = np.nonzero(block.active)[0] if block.size else np.zeros(0, dtype=np.intp)
        jj, ee = rows // n_obstacles, rows % n_obstacles
    order = np.lexsort((ee, jj))
    rows = rows[order]
    phi_dot = block.phi_dot if block.phi_dot is not None else np.zeros(block.size)
    fields = (block.phi, block.phi_star, block.distance, block.jacobian, phi_dot)
    return np.stack((jj[order], ee[order]), axis=1), [f[rows] for f in fields]


@pytest.mark.parametrize("seed", range(8))
def test_the_far_obstacle_prefilter_drops_no_active_edge(lwr: RobotModel, seed: int, monkeypatch) -> None:
    """Prefiltered or not, the same active edges with the same values, also right at the influence edge."""
    from reldist_ros.core import edges

    rng = np.random.default_rng(seed)
    influence = [0.3, 0.05, 1.0, np.inf][seed % 4]
    lookahead = [0.0, 0.2][seed % 2]
    e = edges.ObstacleEdges(
        points=np.nonzero(lwr.radii > 0)[0], radii=lwr.radii[lwr.radii > 0], k=20.0,
        influence=influence, lookahead=lookahead,
    )  # fmt: skip
    for _ in range(15):
        state = lwr.compute(lwr.random_configuration(rng))
        n = int(rng.integers(33, 600))
        centres = rng.uniform(-1.0, 1.0, (n, 3)) * rng.uniform(0.3, 3.0) + [0.0, 0.0, 0.6]
        radii = rng.uniform(0.01, 0.2, n)
        velocities = rng.normal(size=(n, 3)) * rng.uniform(0.0, 2.0) if rng.random() < 0.6 else None
        if np.isfinite(influence):  # a third exactly at the influence distance of a point, +- 1e-12 m
            k = n // 3
            j = rng.integers(0, e.points.shape[0], k)
            u = rng.normal(size=(k, 3))
            u /= np.linalg.norm(u, axis=1)[:, None]
            gap = influence + rng.choice([-1e-12, 0.0, 1e-12], k)
            centres[:k] = state.positions[e.points[j]] + u * (e.radii[j] + radii[:k] + gap)[:, None]
            if velocities is not None:
                velocities[:k] = 0.0
        obstacles = ObstacleSet()
        obstacles.upsert_many(list(range(n)), centres, radii, 0.7, velocities)
        c, r, v, w = obstacles.arrays()
        got = e.evaluate(state, c, r, v, w, obstacles.norms())
        with monkeypatch.context() as m:
            m.setattr(edges, "PREFILTER_MIN_OBSTACLES", 10**9)  # every pair, no prefilter
            want = e.evaluate(state, c, r, v, w)
        (pairs, values), (pairs_want, values_want) = active_pairs(got, n), active_pairs(want, n)
        np.testing.assert_array_equal(pairs, pairs_want)
        for x, y in zip(values, values_want, strict=True):
            np.testing.assert_allclose(x, y, rtol=1e-12, atol=1e-15)


def test_obstacle_views_are_read_only_and_norms_follow_every_change() -> None:
    obstacles = ObstacleSet(capacity=2)

    def check() -> None:
        c, _, v, _ = obstacles.arrays()
        sq, sq_max, speeds = obstacles.norms()
        np.testing.assert_array_equal(sq, np.einsum("ni,ni->n", c, c))
        assert sq_max == (sq.max() if sq.size else 0.0)
        assert (speeds is None) == (v is None)
        if v is not None:
            np.testing.assert_array_equal(speeds, np.linalg.norm(v, axis=1))

    check()
    obstacles.upsert("a", [1, 2, 3], 0.1, 1.0)
    check()
    with pytest.raises(ValueError, match="read-only"):
        obstacles.arrays()[0][0] = 0.0
    obstacles.upsert("a", [2, 2, 3], 0.1, 1.0, velocity=(1, 0, 0))
    check()
    obstacles.upsert_many(["b", "c"], [[5, 0, 0], [0, 6, 0]], [0.1, 0.1], 1.0)  # grows
    check()
    obstacles.set_cloud("cloud", [4, 7], [[0, 0, 9], [1, 1, 1]], [0.1, 0.1], 1.0, [[0, 1, 0], [0, 0, 0]])
    check()
    obstacles.remove("a")
    check()
    obstacles.remove(("cloud", 4))
    check()
    obstacles.set_cloud("cloud", [], np.zeros((0, 3)), [], 1.0)
    check()
    obstacles.clear()
    check()
