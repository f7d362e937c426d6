"""make_robot: fitted spheres enclose PyBullet's geometry; the files it writes load and agree.

The judge of enclosure is PyBullet itself, independent of the fit's own sampler: probe spheres
at random around the robot, at random configurations, and the sphere model's surface distance
``min_j |p_j - c| - r_j - r_probe`` must never exceed PyBullet's ``getClosestPoints`` distance
(or 0 when PyBullet reports a penetration) by more than COVER_TOL (test_robots.py's method).
Robots: a planar 2R arm with primitive geometry (test/data/planar2.urdf plus a box, a
cylinder and a sphere, written here, with collision origins), one link of the Panda (meshes
and boxes), and the shipped Panda and UR5 files (2000 probes each, slow).
"""

from __future__ import annotations

import dataclasses
from pathlib import Path

import numpy as np
import pybullet as pb
import pytest
from scipy.spatial import ConvexHull

from reldist_ros.bench.loop import IdealLoop
from reldist_ros.core.config import (
    example_robot_data_share,
    load_parameters,
    load_robot,
    load_robot_file,
    quaternion_matrix,
)
from reldist_ros.core.exceptions import ConfigError
from reldist_ros.core.obstacles import ObstacleUpdate
from reldist_ros.core.robot import RobotModel
from reldist_ros.core.session import Session
from reldist_ros.robot_setup import fit, home
from reldist_ros.robot_setup.make import MakeOptions, make_robot, read_chain, refit
from reldist_ros.sim.world import World

DATA = Path(__file__).resolve().parents[1] / "data"
COVER_TOL = 0.0005  # [m] allowed excess of the sphere distance over PyBullet's (test_robots)
PROBE_RADII = (0.005, 0.08)  # [m]
PANDA_URDF = "robots/panda_description/urdf/panda.urdf"

# planar2.urdf with collision geometry: a box on link1 and a cylinder and a sphere on link2,
# lifted 0.2 m and turned, so that the collision origins are exercised.
PRIMITIVES = {
    "link1": [('xyz="0.5 0 0.2" rpy="0.3 0 0"', '<box size="0.9 0.08 0.06"/>')],
    "link2": [
        ('xyz="0.25 0 0.2" rpy="0 1.5707963 0"', '<cylinder radius="0.04" length="0.45"/>'),
        ('xyz="0.5 0 0.2"', '<sphere radius="0.06"/>'),
    ],
}


@pytest.fixture(scope="module")
def primitive_urdf(tmp_path_factory: pytest.TempPathFactory) -> Path:
    text = (DATA / "planar2.urdf").read_text()
    for link, pieces in PRIMITIVES.items():
        collision = "".join(
            f"<collision><origin {o}/><geometry>{g}</geometry></collision>" for o, g in pieces
        )
        text = text.replace(f'<link name="{link}">', f'<link name="{link}">{collision}')
    path = tmp_path_factory.mktemp("urdf") / "planar2_primitives.urdf"
    path.write_text(text)
    return path


@pytest.fixture(scope="module")
def made(primitive_urdf: Path, tmp_path_factory: pytest.TempPathFactory):
    out = tmp_path_factory.mktemp("made")
    opts = MakeOptions(urdf=str(primitive_urdf), tip="link2", name="prim2", out=out, tool=(0.5, 0.0, 0.0))
    return make_robot(opts, log=lambda _: None)


def probe_excess(spec, n_configs: int, n_probes: int, seed: int) -> tuple[float, int]:
    """(worst sphere distance - PyBullet distance [m], probes) at random configurations (module text)."""
    model = RobotModel(spec)
    world = World.from_spec(spec)
    rng = np.random.default_rng(seed)
    collision = model.radii > 0
    radii = model.radii[collision]
    anchors = [world.base_link, *world.link_names]
    worst, count = -np.inf, 0
    try:
        for q in [model.home] + [model.random_configuration(rng) for _ in range(n_configs - 1)]:
            world.reset(q)
            centres = model.compute(q).positions[collision]
            for k in range(n_probes):
                anchor = world.link_pose(anchors[rng.integers(len(anchors))])[0]
                direction = rng.normal(size=3)
                c = anchor + direction / np.linalg.norm(direction) * rng.uniform(0.0, 0.3)
                r = rng.uniform(*PROBE_RADII)
                world.upsert_obstacle(("probe", k), c, r)
                d_bullet = world.clearance(max_distance=2.0)
                world.remove_obstacle(("probe", k))
                d_spheres = float(np.min(np.linalg.norm(centres - c, axis=1) - radii)) - r
                worst = max(worst, d_spheres - max(d_bullet, 0.0))
                count += 1
    finally:
        world.close()
    return worst, count


def test_a_missing_tip_link_is_named_and_the_links_listed(primitive_urdf: Path) -> None:
    with pytest.raises(
        ConfigError, match=r"--tip 'hand' is not a link of .*its links are: world, link1, link2"
    ):
        read_chain(primitive_urdf, "hand")
    with pytest.raises(ConfigError, match=r"--base 'torso' is not a link"):
        read_chain(primitive_urdf, "link2", base="torso")


def test_the_chain_is_in_order_and_the_rest_locked() -> None:
    chain = read_chain(example_robot_data_share() / PANDA_URDF, "panda_hand_tcp")
    assert chain.base == "panda_link0"
    assert chain.joints == tuple(f"panda_joint{i}" for i in range(1, 8))
    assert chain.locked == {"panda_finger_joint1": 0.0, "panda_finger_joint2": 0.0}
    assert chain.velocity["panda_joint1"] == pytest.approx(2.175)
    assert "panda_link0" not in chain.moving  # the fixed base (--moving-only leaves it out)
    assert {"panda_link1", "panda_hand", "panda_leftfinger"} <= set(chain.moving)


def test_the_written_files_load_and_round_trip(made) -> None:
    spec = load_robot_file(made.robot_file)
    assert spec.name == "prim2" and spec.joints == ("j1", "j2")
    assert load_parameters(made.params_file, "reldist_controller", "prim2") == {}
    assert load_parameters(made.params_file, "reldist_sim", "prim2") == {}
    model = RobotModel(spec)
    assert np.all(model.home >= model.q_lower) and np.all(model.home <= model.q_upper)
    # The spheres written are the fitted ones (rounded up, never down).
    written = {p.name: p for p in spec.points}
    for f in made.fits:
        for i, (c, r) in enumerate(zip(f.centres, f.radii, strict=True)):
            p = written[f"{f.link}_{i}"]
            assert p.frame == f.link
            np.testing.assert_allclose(p.offset, c, atol=5.1e-5)
            assert r <= p.radius <= r + 3e-4
    # The target is the tool tip at home; the acceleration limits are make_robot's defaults.
    tip = model.compute(model.home).positions[spec.point_index("pen_tip")]
    np.testing.assert_allclose(spec.target("target").position, tip, atol=1e-6)
    assert model.a_max.tolist() == [10.0, 10.0] and model.j_max.tolist() == [5000.0, 5000.0]
    assert made.report.spheres == int(np.sum(model.radii > 0)) > 0


def test_the_home_is_inside_the_limits_and_its_conditioning_is_what_is_written(made) -> None:
    spec = load_robot_file(made.robot_file)
    model = RobotModel(spec)
    span = model.q_upper - model.q_lower
    assert np.all(model.home >= model.q_lower + home.DEFAULT_MARGIN * span - 1e-4)
    assert np.all(model.home <= model.q_upper - home.DEFAULT_MARGIN * span + 1e-4)
    s = home.sigma_min(model, "link2", (0.5, 0.0, 0.0), model.home)
    assert s == pytest.approx(made.sigma_min, abs=1e-9)
    assert f"{s:.3f}" in made.robot_file.read_text()


def test_tip_jacobian_matches_finite_differences(made) -> None:
    """The home search's Jacobian (linear at the tool point, angular) against differenced FK."""
    model = RobotModel(load_robot_file(made.robot_file))
    tool = np.array([0.5, 0.0, 0.0])
    q = np.array([0.4, -0.7])
    jac = home.tip_jacobian(model, "link2", tool, q)
    h = 1e-6
    for k in range(model.nv):
        dq = np.zeros(model.nv)
        dq[k] = h
        a, b = model.frame_placement(q + dq, "link2"), model.frame_placement(q - dq, "link2")
        linear = (a[:3, :3] @ tool + a[:3, 3] - b[:3, :3] @ tool - b[:3, 3]) / (2 * h)
        skew = (a[:3, :3] - b[:3, :3]) / (2 * h) @ model.frame_placement(q, "link2")[:3, :3].T
        angular = np.array([skew[2, 1], skew[0, 2], skew[1, 0]])
        np.testing.assert_allclose(jac[:3, k], linear, atol=1e-7)
        np.testing.assert_allclose(jac[3:, k], angular, atol=1e-7)


def test_the_spheres_enclose_primitive_geometry(made) -> None:
    """Box, cylinder and sphere with collision origins: PyBullet's distance never below the spheres'."""
    assert all(f.coverage == 1.0 for f in made.fits)
    worst, count = probe_excess(load_robot_file(made.robot_file), n_configs=10, n_probes=60, seed=3)
    print(f"\nprimitives: {count} probes, sphere - PyBullet distance at most {worst * 1e3:+.2f} mm")
    assert worst <= COVER_TOL


def test_the_spheres_of_a_mesh_link_enclose_its_convex_hull() -> None:
    """The Panda's hand (a mesh: its hull + PyBullet's margin) and finger (boxes), probed per link."""
    urdf = example_robot_data_share() / PANDA_URDF
    geometry = fit.link_geometry(urdf)
    world = World(
        urdf,
        [f"panda_joint{i}" for i in range(1, 8)],
        {"panda_finger_joint1": 0.0, "panda_finger_joint2": 0.0},
    )
    rng = np.random.default_rng(5)
    try:
        world.reset([0.0, 0.0, 0.0, -1.5, 0.0, 1.5, 0.0])
        for link in ("panda_hand", "panda_leftfinger"):
            f = fit.fit_link(link, geometry[link])
            assert f.coverage == 1.0
            pos, quat = world.link_pose(link)
            rot = np.array(pb.getMatrixFromQuaternion(quat)).reshape(3, 3)
            centres = f.centres @ rot.T + pos
            middle = centres.mean(axis=0)
            direction = rng.normal(size=(400, 3))
            probes = middle + direction / np.linalg.norm(direction, axis=1, keepdims=True) * rng.uniform(
                0, 0.15, (400, 1)
            )
            radii = rng.uniform(*PROBE_RADII, 400)
            keys = [("p", i) for i in range(400)]
            world.upsert_obstacles(keys, probes, radii)
            d_bullet = world.obstacle_distances(max_distance=1.0, links=[link])
            world.clear_obstacles()
            d_spheres = (
                np.min(np.linalg.norm(probes[:, None] - centres[None], axis=2) - f.radii[None], axis=1)
                - radii
            )
            excess = d_spheres - np.maximum([d_bullet[k] for k in keys], 0.0)
            print(
                f"\n{link}: {len(f.radii)} spheres, 400 probes, excess at most {excess.max() * 1e3:+.2f} mm"
            )
            assert excess.max() <= COVER_TOL
    finally:
        world.close()


def test_refining_makes_any_start_a_cover_and_hugs_the_geometry() -> None:
    """_refine's rounds: from spheres that cover nothing (tiny, off-centre) every sample ends
    inside its sphere with its need; and they lower the median protrusion of a greedy cover of
    the Panda's link 3 (a mesh hull), measured on every qhull facet of the hull (PyBullet
    measures the shipped robots' spheres in the tests below and in test_robots)."""
    pieces = fit.link_geometry(example_robot_data_share() / PANDA_URDF)["panda_link3"]
    samples, need, _ = fit._samples(pieces, 0.006, fit.DEFAULT_SLACK)
    rng = np.random.default_rng(4)
    start = samples[rng.choice(len(samples), 5, replace=False)] + 0.05
    c, r = fit._refine(pieces, start, np.full(5, 1e-3), samples, need)
    gap = np.min(np.linalg.norm(samples[:, None] - c[None], axis=2) - r[None], axis=1) + need
    assert gap.max() <= 1e-12
    coarse, coarse_need, _ = fit._samples(pieces, fit.COARSE_SPACING, fit.DEFAULT_SLACK)
    greedy = fit._Cover.build(pieces, coarse, coarse_need).greedy(0.055, limit=50)
    assert greedy is not None
    before = fit._shrink(*greedy, samples, need)
    after = fit._shrink(*fit._refine(pieces, *greedy, samples, need), samples, need)

    def outside(spheres: tuple[np.ndarray, np.ndarray]) -> float:
        surface = fit.outer_surface(*spheres, per_sphere=400)
        hull = pieces[0]
        assert hull.hull_points is not None
        eq = ConvexHull(hull.hull_points).equations  # qhull itself, not the pieces' planes
        return float(np.median(np.maximum(np.max(surface @ eq[:, :3].T + eq[:, 3], axis=1), 0.0)))

    print(f"\npanda_link3: median protrusion {outside(before) * 1e3:.1f} -> {outside(after) * 1e3:.1f} mm")
    assert outside(after) < outside(before)


def test_refit_prints_fitted_spheres_for_the_covered_links(made) -> None:
    """make_robot --refit on the primitive robot: one line per sphere, renamed, on its link."""
    opts = MakeOptions(urdf="", tip="", name="refit", out=made.robot_file.parent)
    lines, report = refit(load_robot_file(made.robot_file), opts, [("link", "arm")], log=lambda _: None)
    entries = [line for line in lines if line.startswith("    - ")]
    assert len(entries) == report.spheres == made.report.spheres
    for e in entries:
        link = e.split("frame: ")[1].split(",")[0]
        assert e.startswith(f"    - {{name: arm{link[len('link') :]}_")


@pytest.mark.slow
@pytest.mark.parametrize("robot", ["panda", "ur5"])
def test_the_shipped_fitted_robots_enclose_their_geometry(robot: str) -> None:
    """2000 probes per robot (the issue's target), 20 configurations."""
    worst, count = probe_excess(load_robot(robot), n_configs=20, n_probes=100, seed=17)
    print(f"\n{robot}: {count} probes, sphere - PyBullet distance at most {worst * 1e3:+.2f} mm")
    assert count >= 2000
    assert worst <= COVER_TOL


# --- the shipped fitted robots in the closed loop ---------------------------------------------
PERIOD_NS = 2_000_000
PUSH_POINT = {"panda": "panda_link5_0", "ur5": "forearm_link_0"}  # a sphere the push aims at


def _reach(spec, offset: np.ndarray, avoidance: str = "qp") -> float:
    """[m] the tip's distance to a target ``offset`` off home after 2 s of the ideal loop."""
    s = Session(spec, {"initial_target": "robot_file", "avoidance": avoidance})
    t = spec.target("target")
    goal = np.asarray(t.position) + offset
    loop = IdealLoop(s, s.model, s.model.home.copy(), PERIOD_NS * 1e-9)

    def inputs(k: int, _t: float, t_ns: int) -> None:
        if k == 0:
            s.set_target("target", goal, quaternion_matrix(t.orientation), t_ns, t_ns)

    for _ in loop.run(range(1000), inputs):
        pass
    return float(np.linalg.norm(s.model.compute(loop.q).positions[spec.point_index("pen_tip")] - goal))


@pytest.mark.slow
@pytest.mark.parametrize("robot", ["panda", "ur5"])
def test_the_fitted_robot_reaches_a_target_5_cm_off_home(robot: str) -> None:
    error = _reach(load_robot(robot), np.array([0.03, -0.03, -0.0283]))
    print(f"\n{robot}: tip error after 2 s: {error * 1e3:.2f} mm")
    assert error < 1e-3


def _push(spec, avoidance: str) -> float:
    """[m] PyBullet's smallest clearance while a 10 cm sphere is driven into a link at 0.3 m/s."""
    world = World.from_spec(spec)
    try:
        s = Session(spec, {"initial_target": "current", "avoidance": avoidance})
        q = s.model.home.copy()
        state = s.model.compute(q)
        point = state.positions[spec.point_index(PUSH_POINT[spec.name])]
        away = point - state.positions[0]
        away[2] = 0.0
        away = away / np.linalg.norm(away) if np.linalg.norm(away) > 1e-6 else np.array([1.0, 0.0, 0.0])
        start, end = point + 0.45 * away, point + 0.02 * away  # ends inside the link
        worst = np.inf
        for i in range(1000):  # 2 s
            t = i * PERIOD_NS
            a = min(1.0, t * 1e-9 * 0.3 / 0.43)
            c = (1 - a) * start + a * end
            s.apply_obstacles([ObstacleUpdate("upsert", ("hand", 0), tuple(c), 0.05)], t, t)
            cmd = s.on_state(q, t, t)
            if cmd is not None:
                q = cmd.position
            world.reset(q)
            world.upsert_obstacle(("hand", 0), c, 0.05)
            worst = min(worst, world.clearance())
        return worst
    finally:
        world.close()


@pytest.mark.slow
@pytest.mark.parametrize("robot", ["panda", "ur5"])
def test_the_fitted_robot_keeps_a_pushed_sphere_clear_and_without_avoidance_is_hit(robot: str) -> None:
    spec = load_robot(robot)
    hit, kept = _push(spec, "none"), _push(spec, "qp")
    print(
        f"\n{robot}: push at 0.3 m/s: clearance {kept * 1e3:.1f} mm, with avoidance none {hit * 1e3:.1f} mm"
    )
    assert hit < 0.0  # the counterfactual: the arm that does not adapt is hit
    assert kept > 0.0


def test_a_urdf_without_collision_geometry_gives_a_robot_without_spheres(tmp_path: Path) -> None:
    """test/data/planar2.urdf has no <collision>: a valid file, no spheres, and a warning."""
    lines: list[str] = []
    opts = MakeOptions(
        urdf=str(DATA / "planar2.urdf"), tip="link2", name="bare2", out=tmp_path, tool=(0.5, 0, 0)
    )
    made = make_robot(opts, log=lines.append)
    spec = load_robot_file(made.robot_file)
    assert [p.name for p in spec.points] == ["pen_tip", "pen_back"]
    assert made.report.spheres == 0
    assert any("no collision spheres" in line for line in lines)


def test_a_given_home_outside_the_limits_names_the_joint(primitive_urdf: Path, tmp_path: Path) -> None:
    opts = MakeOptions(urdf=str(primitive_urdf), tip="link2", name="prim2", out=tmp_path, home=(0.0, 2.9))
    with pytest.raises(ConfigError, match=r"joint 'j2' = 2.9 is outside its limits \[-2.5, 2.5\]"):
        make_robot(dataclasses.replace(opts), log=lambda _: None)
