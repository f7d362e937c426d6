"""The numba kernels against their numpy/Pinocchio reference, to round-off (core/kernels.py).

Seeded inputs on every shipped robot: the point state, every edge kind (link, world and
robot-robot goals, obstacle edges dense, compact and behind the prefilter, moving or not,
surface or centre distance), the safety layer's rows and whole controller steps under every
law (near joint limits too). The finite-difference checks of test_core_jacobians run on the
default kernels (numba when it imports); this file ties the numpy path to them.
"""

from __future__ import annotations

from dataclasses import fields, replace

import numpy as np
import pytest

from reldist_ros.core import kernels, limits
from reldist_ros.core.config import GoalSpec, available_robots, load_robot
from reldist_ros.core.controller import LAWS, Controller, make_controller
from reldist_ros.core.edges import COMPACT_MIN_PAIRS, PREFILTER_MIN_OBSTACLES
from reldist_ros.core.robot import PointState, RobotModel
from reldist_ros.core.safety import backend, compiled_qp, compiled_rows
from reldist_ros.core.safety import rows as safety_rows
from reldist_ros.core.safety.rows import KIND_PINCH
from reldist_ros.core.space import RelativeDistanceSpace

pytest.importorskip("numba")

ROBOTS = available_robots()
SEEDS = range(4)
RTOL, ATOL = 1e-9, 1e-12
# A step solves with H = J^T J + lambda^2 I (lambda = 0.02): its condition number, up to
# ~1e5, magnifies the round-off of the two summation orders; with a pinch (two hands on
# opposite sides, nearly opposed rows) the QP's answer moves by up to ~1e-8 rad/s with it,
# and with every joint at the edge of its acceleration box (the slack QP) a joint that moves
# no row (the LWR's flange, Baxter's right w2) by up to ~1e-7 rad/s.
STEP_TOL = (1e-7, 2e-7)


@pytest.fixture(scope="module", params=ROBOTS)
def model(request: pytest.FixtureRequest) -> RobotModel:
    return RobotModel(load_robot(request.param))


def both(f, ctrl=None):
    """(f() with the numpy kernels, f() with the numba kernels).

    ``ctrl``: a controller whose command state (the last command's velocity and
    acceleration, the safety layer's last bounds) both calls start from: the second call
    must not see the first one's.
    """
    state = None
    if ctrl is not None:
        state = (ctrl.command_velocity.copy(), ctrl.command_acceleration.copy(), ctrl.safety_layer.bounds)
    with kernels.using("numpy"):
        ref = f()
    if ctrl is not None and state is not None:
        ctrl.command_velocity, ctrl.command_acceleration = state[0].copy(), state[1].copy()
        ctrl.safety_layer.bounds = state[2]
    with kernels.using("numba"):
        fast = f()
    return ref, fast


def assert_same(ref: object, fast: object, what: str, tol: tuple[float, float] = (RTOL, ATOL)) -> None:
    """Equal to round-off: arrays by value and dtype kind, dataclasses field by field."""
    if ref is None or fast is None:
        assert ref is None and fast is None, f"{what}: {ref!r} vs {fast!r}"
    elif isinstance(ref, tuple):
        assert isinstance(fast, tuple) and len(ref) == len(fast), what
        for i, (a, b) in enumerate(zip(ref, fast, strict=True)):
            assert_same(a, b, f"{what}[{i}]", tol)
    elif hasattr(ref, "__dataclass_fields__"):
        for f in fields(ref):  # type: ignore[arg-type]
            if f.name != "compute_time":
                assert_same(getattr(ref, f.name), getattr(fast, f.name), f"{what}.{f.name}", tol)
    elif isinstance(ref, np.ndarray):
        assert isinstance(fast, np.ndarray) and ref.shape == fast.shape, (
            f"{what}: shape {ref.shape} vs {fast}"
        )
        assert ref.dtype.kind == fast.dtype.kind, f"{what}: dtype {ref.dtype} vs {fast.dtype}"
        if ref.dtype.kind == "f":
            np.testing.assert_allclose(fast, ref, rtol=tol[0], atol=tol[1], err_msg=what)
        else:
            np.testing.assert_array_equal(fast, ref, err_msg=what)
    elif isinstance(ref, float):
        assert fast == pytest.approx(ref, rel=tol[0], abs=tol[1]), what
    else:
        assert ref == fast, what


def test_kernel_choice() -> None:
    assert kernels.kernel_name() in kernels.KERNEL_CHOICES
    with kernels.using("numpy"):
        assert kernels.kernel_name() == "numpy"
    with pytest.raises(ValueError, match="not one of"), kernels.using("fortran"):
        pass


@pytest.mark.parametrize("seed", SEEDS)
def test_point_state(model: RobotModel, seed: int) -> None:
    q = model.random_configuration(np.random.default_rng(seed))
    ref, fast = both(lambda: model.compute(q))
    assert_same(ref, fast, "state")


def test_point_state_through_pinocchio_for_other_joints(model: RobotModel) -> None:
    """A chain with a joint type chain_state does not know: Pinocchio's pass, then point_state."""
    q = model.random_configuration(np.random.default_rng(3))
    chain, model._chain = model._chain, None
    try:
        assert_same(*both(lambda: model.compute(q)), "state")
    finally:
        model._chain = chain
    assert chain is not None  # every shipped robot has revolute joints only


def spaces(model: RobotModel, rng: np.random.Generator) -> dict[str, RelativeDistanceSpace]:
    """Spaces with every edge kind and the three obstacle layouts."""
    names = model.point_names
    goals = (
        GoalSpec("world", names[-1], "target", None, (0.0, 0.0, 0.0), 1.0, 7.0, 0.0),
        GoalSpec("robot_robot", names[0], None, names[-1], (0.0, 0.0, 0.0), 0.3, 5.0, 0.0),
    )
    pairs = tuple((names[i], names[j]) for i in range(len(names)) for j in range(i + 1, len(names)))[:12]
    out = {}
    n_coll = int(np.sum(model.radii > 0))
    cases = {
        "dense": (3, 100.0, 0.1, "surface"),
        "centre": (3, 100.0, 0.0, "centre"),
        "compact": (COMPACT_MIN_PAIRS // max(1, n_coll) + 2, 0.3, 0.1, "surface"),
        "prefilter": (PREFILTER_MIN_OBSTACLES + 40, 0.3, 0.1, "surface"),
    }
    for name, (n_obs, influence, lookahead, mode) in cases.items():
        space = RelativeDistanceSpace(
            model,
            goals=goals,
            link_pairs=pairs,
            obstacle_k=15.0,
            obstacle_influence=influence,
            obstacle_lookahead=lookahead,
            obstacle_distance=mode,
        )
        space.set_goal("world", rng.uniform(-0.5, 0.5, 3) + [0.5, 0.0, 0.5])
        space.set_target_pose(
            "target", rng.uniform(-0.5, 0.5, 3), np.eye(3), velocity=rng.normal(0.0, 0.1, 3)
        )
        space.set_link_targets(rng.uniform(0.1, 0.5, len(pairs)))
        for i in range(n_obs):
            velocity = rng.normal(0.0, 0.5, 3) if i % 2 else np.zeros(3)
            centre = rng.uniform(-1.5, 1.5, 3) + [0.0, 0.0, 0.6]
            space.add_obstacle(f"o{i}", centre, rng.uniform(0.02, 0.1), velocity=velocity)
        out[name] = space
    return out


@pytest.mark.parametrize("seed", SEEDS)
def test_space_evaluation(model: RobotModel, seed: int) -> None:
    rng = np.random.default_rng(10 + seed)
    q = model.random_configuration(rng)
    state = model.compute(q)
    for name, space in spaces(model, rng).items():
        ref, fast = both(lambda space=space: space.evaluate(state))
        assert_same(ref, fast, name)
        if name == "compact" and ref.obstacle.size:
            assert ref.obstacle.pairs is not None  # the layout the case is for
        # Without moving vertices (no phi_dot at all), too.
        still = RelativeDistanceSpace(model, goals=space.goal_specs, link_pairs=space.link_pairs)
        c, r, _, w = space.obstacles.arrays()
        for i in range(c.shape[0]):
            still.add_obstacle(i, c[i], r[i], w_safe=w[i])
        assert_same(*both(lambda still=still: still.evaluate(state)), f"{name}, still")


def near_controller(robot: str, law: str, n: int, rng: np.random.Generator) -> Controller:
    """The robot file's controller under ``law`` with ``n`` moving obstacles close to the arm."""
    model = RobotModel(load_robot(robot))
    ctrl = make_controller(model, {**model.spec.controller, **LAWS[law]})
    state = model.compute(model.home)
    coll = np.nonzero(model.radii > 0)[0]
    for i in range(n):
        j = rng.choice(coll)
        d = rng.normal(size=3)
        centre = state.positions[j] + d / np.linalg.norm(d) * (model.radii[j] + rng.uniform(0.03, 0.2))
        ctrl.space.add_obstacle(i, centre, 0.04, velocity=rng.normal(0.0, 0.2, 3))
    for t in model.spec.targets:
        ctrl.space.set_target_pose(t.name, t.position, np.eye(3), velocity=(0.0, 0.05, 0.0))
    return ctrl


@pytest.mark.parametrize("robot", ROBOTS)
@pytest.mark.parametrize("n, far", [(4, 0), (PREFILTER_MIN_OBSTACLES + 8, 0), (PREFILTER_MIN_OBSTACLES, 10)])
def test_damper_rows(robot: str, n: int, far: int) -> None:
    """Small scenes (pinch rows), big ones every obstacle near (the set's own arrays) and big
    ones with far obstacles (the prefilter's subset, slots mapped back)."""
    rng = np.random.default_rng(n)
    ctrl = near_controller(robot, "qp", n, rng)
    for i in range(far):
        ctrl.space.add_obstacle(("far", i), rng.normal(size=3) + [0.0, 0.0, 8.0], 0.05, velocity=np.ones(3))
    for _ in range(3):
        q = ctrl.model.clamp(ctrl.model.home + rng.normal(0.0, 0.3, ctrl.model.nv))
        state = ctrl.model.compute(q)
        ref, fast = both(lambda state=state: ctrl.damper_rows(state))
        assert ref.size > 0
        assert_same(ref, fast, "rows")


def pinch_scene(ctrl: Controller, rng: np.random.Generator, on_segment: bool) -> PointState:
    """Pairs of hands (r 5 cm) on either side of random collision points, closing at 0-1.5 m/s,
    each 0-25 cm from its sphere; the point exactly on their segment if ``on_segment``."""
    model = ctrl.model
    for key in ctrl.space.obstacles.keys:
        ctrl.space.remove_obstacle(key)
    state = model.compute(model.clamp(model.home + rng.normal(0.0, 0.2, model.nv)))
    coll = np.nonzero(model.radii > 0)[0]
    for i in range(int(rng.integers(1, 4))):
        j = rng.choice(coll)
        normal = rng.normal(size=3)
        normal /= np.linalg.norm(normal)
        side = np.cross(normal, rng.normal(size=3))
        side /= np.linalg.norm(side)
        offset = 0.0 if on_segment else rng.uniform(0.0, 0.06)
        base = state.positions[j] - offset * side
        speed = rng.uniform(0.0, 1.5)
        for sign in (1.0, -1.0):
            reach = model.radii[j] + 0.05 + rng.uniform(0.0, 0.25)
            jitter = np.zeros(3) if on_segment else rng.normal(0.0, 0.01, 3)
            velocity = -sign * speed * normal + rng.normal(0.0, 0.05, 3)
            ctrl.space.add_obstacle((i, sign), base + sign * reach * normal + jitter, 0.05, velocity=velocity)
    return state


@pytest.mark.parametrize("robot", ROBOTS)
def test_pinch_rows(robot: str) -> None:
    """Seeded scenes of hands closing on a point from both sides (pinch rows, pinch.pinch_rows,
    beside the hands' own rows): the kernel's rows equal the reference's to round-off, in the
    same order, the point on the segment (the eigenvector branch) included."""
    rng = np.random.default_rng(11)
    ctrl = make_controller(RobotModel(load_robot(robot)))
    pinches = {False: 0, True: 0}
    for n in range(60):
        on_segment = n % 3 == 0
        state = pinch_scene(ctrl, rng, on_segment)
        ref, fast = both(lambda state=state: ctrl.damper_rows(state))
        assert_same(ref, fast, f"scene {n}")
        pinches[on_segment] += int(np.count_nonzero(ref.kind == KIND_PINCH))
    assert pinches[False] > 20 and pinches[True] > 10, pinches  # the scenes have real pinches


def test_backends_without_pinch_rows_make_none_in_the_compiled_path(monkeypatch: pytest.MonkeyPatch) -> None:
    """The counterfactual of the pinch tests (backends without pinch rows) reaches the kernels'
    path too: without it the compiled rows would keep their pinches."""
    ctrl = make_controller(RobotModel(load_robot("baxter")))
    rng = np.random.default_rng(12)
    with kernels.using("numba"):
        for _ in range(20):
            state = pinch_scene(ctrl, rng, False)
            if np.any(ctrl.damper_rows(state).kind == KIND_PINCH):
                break
        else:
            pytest.fail("no pinch row in 20 scenes")
        for name, impl in backend.BACKENDS.items():
            monkeypatch.setitem(backend.BACKENDS, name, replace(impl, pinch=False))
        assert not np.any(ctrl.damper_rows(state).kind == KIND_PINCH)


@pytest.mark.parametrize("robot", ROBOTS)
@pytest.mark.parametrize("law", sorted(LAWS))
def test_controller_steps(robot: str, law: str) -> None:
    """Closed-loop steps from the same q agree to round-off (both kernels get the same q)."""
    rng = np.random.default_rng(len(law))
    ctrl = near_controller(robot, law, 6, rng)
    model = ctrl.model
    starts = [model.home, model.q_lower + 0.05, model.q_upper - 0.01, model.random_configuration(rng)]
    for q in starts:
        for _ in range(5):
            ref, fast = both(lambda q=q: ctrl.step(q, 0.002), ctrl)
            assert_same(ref, fast, f"step from {np.round(q, 3)}", STEP_TOL)
            q = ref.q_cmd


@pytest.mark.parametrize("robot", ROBOTS)
def test_the_safety_qp(robot: str) -> None:
    """qp.solve_step_compiled (DAQP's arrays and the answer's check by kernels) against
    qp.solve_step on the same problems: a crowd of near obstacles and task steps that run
    into them (the QP binds), and the same rows made infeasible (the slack fallback)."""
    from reldist_ros.bench.robot_steps import robot_controller
    from reldist_ros.core.safety.qp import solve_step, solve_step_compiled

    rng = np.random.default_rng(13)
    ctrl = robot_controller(robot, 50)  # moving spheres 3-15 cm from the arm at home
    model = ctrl.model
    seen: dict[str, int] = {}
    for n in range(12):
        q = model.clamp(model.home + rng.normal(0.0, 0.05, model.nv))
        state = model.compute(q)
        rows = ctrl.damper_rows(state)
        if n % 4 == 3:  # every row asks for more than the box allows
            rows = replace(rows, b=rows.b + 50.0)
        metric = np.eye(model.nv) + 0.1 * rng.normal(size=(model.nv, model.nv))
        metric = metric @ metric.T
        # (0.5 s: the box the acceleration limits allow then is as wide as the velocity limits)
        lo, hi = ctrl.velocity_box(q, 0.5)
        start = np.clip(rng.normal(0.0, 0.5, model.nv), lo, hi)
        ref = solve_step(metric, start, rows, lo, hi)
        with kernels.using("numba"):
            fast = solve_step_compiled(metric, start, rows, lo, hi)
        assert_same(ref, fast, f"problem {n}", STEP_TOL)
        seen[ref.status] = seen.get(ref.status, 0) + 1
    assert seen.get("qp", 0) >= 4 and seen.get("slack", 0) >= 1, seen


def test_rest_posture_and_clamping() -> None:
    """The null-space rest term and the clamped re-solve (joints held at a limit)."""
    ctrl = near_controller("lwr", "qp", 3, np.random.default_rng(5))
    ctrl.set_params(replace(ctrl.params, rest_gain=2.0, limit_margin=0.0))
    rng = np.random.default_rng(6)
    clamped = 0
    for _ in range(10):
        q = ctrl.model.random_configuration(rng)
        ref, fast = both(lambda q=q: ctrl.step(q, 0.5), ctrl)  # a long period: limits within reach
        assert_same(ref, fast, "step", STEP_TOL)
        clamped += ref.clamped_joints
    assert clamped > 0


def test_warm_up_leaves_nothing_to_compile() -> None:
    """After the first controller of a process, no step loads or compiles a kernel (no stall
    when an obstacle first comes near), whatever the law, the robot and the scene."""
    with kernels.using("numba"):
        make_controller(RobotModel(load_robot("lwr")))  # warms up (once per process)
        modules = (kernels, compiled_rows, compiled_qp)
        compiled = {
            (m, n): len(f.signatures)
            for m in modules
            for n in dir(m)
            if hasattr(f := getattr(m, n), "signatures")
        }
        rng = np.random.default_rng(7)
        for robot in ROBOTS:
            for law in sorted(LAWS):
                for n in (0, 5, PREFILTER_MIN_OBSTACLES + 3):
                    ctrl = near_controller(robot, law, n, rng)
                    q = ctrl.model.home
                    for _ in range(3):
                        q = ctrl.step(q, 0.002).q_cmd
        assert {(m, n): len(getattr(m, n).signatures) for m, n in compiled} == compiled


@pytest.mark.parametrize("seed", SEEDS)
def test_motion_box(model: RobotModel, seed: int) -> None:
    """compiled_qp.motion_box is limits.velocity_box then limits.track_into_box, to round-off.

    Random command states (inside the limits and beyond them: after a fault, a lowered
    scale), joints at and near their position limits, targets pushing into them (a joint its
    box stops), joints with nothing to change, and a time since the last command other than
    the period. Checked by hand: ``a[i] + jm * dt`` for ``a_lo``'s jerk term in the kernel,
    or ``fraction >= 0.0`` (a joint its box stops followed, not clipped), fails here.
    """
    rng = np.random.default_rng(100 + seed)
    ql, qu, nv = model.q_lower, model.q_upper, model.nv
    vm, am, jm = model.v_max * rng.uniform(0.3, 1.0), model.a_max * 0.8, model.j_max * rng.uniform(0.1, 1.0)
    kept = []
    for trial in range(300):
        q = rng.uniform(ql, qu)
        edge = rng.random(nv) < 0.2
        q[edge] = np.where(rng.random(int(edge.sum())) < 0.5, ql[edge], qu[edge]) + rng.normal(
            0.0, 1e-4, int(edge.sum())
        ) * (trial % 2)
        q = np.clip(q, ql, qu)
        v = rng.uniform(-1.3, 1.3, nv) * vm
        a = rng.uniform(-2.0, 2.0, nv) * am
        target = rng.uniform(-1.2, 1.2, nv) * vm
        same = rng.random(nv) < 0.1
        target[same] = v[same]
        if trial % 10 == 1:  # nothing to change (f = 1)
            target = v + rng.normal(0.0, 1e-13, nv)
        if trial % 10 == 2:  # at rest at the upper limits, pushed into them: nothing moves (f = 0)
            q, v, a, target = qu.copy(), np.zeros(nv), np.zeros(nv), vm * 0.5
        if trial % 10 == 3:  # some of them so (clipped), the others followed
            q[edge], v[edge], a[edge], target[edge] = qu[edge], 0.0, 0.0, vm[edge] * 0.5
        dt_pos = 0.002
        since = dt_pos * rng.choice([1.0, 1.0, 0.5, 2.5])
        lo, hi = limits.velocity_box(q, v, a, since, dt_pos, ql, qu, vm, am, jm)
        dq, f = limits.track_into_box(v, target, since, jm, lo, hi)
        fast = compiled_qp.motion_box(
            q, v, a, since, dt_pos, ql, qu, vm, am, jm, limits.BRAKE_FRACTION, target
        )
        assert_same((lo, hi, dq, f), fast, f"trial {trial}")
        kept.append(f)
    assert min(kept) == 0.0 and max(kept) == 1.0 and 0.0 < np.median(kept) < 1.0  # the branches


@pytest.mark.parametrize("seed", SEEDS)
def test_braking_rows(seed: int) -> None:
    """compiled_rows.braking_rows (in place) is rows.braking_rows, rows at and inside their margin too."""
    rng = np.random.default_rng(200 + seed)
    m, nv = 40, 7
    a = rng.normal(0.0, 0.3, (m, nv)) * (rng.random((m, nv)) < 0.8)
    margin = rng.uniform(0.0, 0.05, m)
    distance = margin + rng.uniform(-0.02, 0.5, m)
    distance[::5] = margin[::5]
    b = rng.normal(0.0, 0.2, m) - 10.0 * (distance - margin)
    z = np.zeros(m, dtype=np.intp)
    a_max = rng.uniform(5.0, 20.0, nv)
    for damper in (1.0, 10.0, 100.0):
        ref = safety_rows.braking_rows(safety_rows.DamperRows(a, b, distance, margin, z, z, z), a_max, damper)
        fast = b.copy()
        compiled_rows.braking_rows(a, fast, distance, margin, a_max, damper, safety_rows.BRAKE_FRACTION)
        assert_same(ref.b, fast, f"damper {damper}")
        assert damper == 1.0 or np.count_nonzero(fast != b) > 5
