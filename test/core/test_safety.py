"""The control laws (avoidance qp / cost / stop / off) and the safety layer of the core.

Closed loops are ideal (q_next = q_cmd at 500 Hz); clearance is measured independently by
PyBullet on the real link geometry (reldist_ros/sim/world.py).
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np
import pytest

from reldist_ros.core.config import GoalSpec, load_robot
from reldist_ros.core.controller import CORE_DEFAULTS, LAWS, Controller, controller_params, make_controller
from reldist_ros.core.exceptions import InvalidParameter
from reldist_ros.core.robot import RobotModel
from reldist_ros.core.space import RelativeDistanceSpace
from reldist_ros.sim.world import World

DT = 0.002  # [s]


@pytest.fixture(scope="module")
def lwr() -> RobotModel:
    return RobotModel(load_robot("lwr"))


def unlimited(model: RobotModel) -> RobotModel:
    """``model`` with acceleration and jerk limits out of reach: a law's step as it asks it."""
    from dataclasses import replace

    from reldist_ros.core.limits import JointLimitSpec

    big = {j: JointLimitSpec(None, 1e9, 1e12) for j in model.spec.joints}
    return RobotModel(replace(model.spec, joint_limits=big))


def law(model: RobotModel, name: str, **extra: object):
    """A controller of ``model`` with the robot file's values and law ``name``."""
    return make_controller(model, {**model.spec.controller, **LAWS[name], **extra})


def test_laws_are_valid_parameter_sets() -> None:
    assert set(LAWS) == {"paper", "cost", "stop", "qp", "off"}
    for name, overrides in LAWS.items():
        assert set(overrides) <= set(CORE_DEFAULTS), name
        p = controller_params(overrides)
        assert p.avoidance == overrides["avoidance"]
    paper = controller_params(LAWS["paper"])
    assert (paper.obstacle_distance, paper.feedforward, paper.trust_region) == ("centre", False, False)


@pytest.mark.parametrize(
    "bad",
    [
        {"avoidance": "dodge"},
        {"obstacle_distance": "edge"},
        {"feedforward": 1.0},
        {"trust_region": "maybe"},
        {"gain": "fast"},
        {"gain": True},
        {"slow_distance": 0.01, "stop_distance": 0.02},
    ],
)
def test_bad_law_parameters_are_refused(bad: dict[str, object]) -> None:
    with pytest.raises(InvalidParameter):
        controller_params(bad)


def test_bool_parameters_accept_ros_strings() -> None:
    p = controller_params({"feedforward": "false", "trust_region": "True", "gain": 7})
    assert p.feedforward is False and p.trust_region is True and p.gain == 7.0


def test_off_ignores_obstacles_and_cost_reacts(lwr: RobotModel) -> None:
    """'off' steps as if no obstacle existed; 'cost' does not."""
    q = lwr.home + 0.05
    free = law(lwr, "off").step(q, DT).dq
    state = lwr.compute(q)
    near = state.positions[lwr.point_index("elbow")] + [0.0, 0.12, 0.0]
    steps = {}
    for name in ("off", "cost", "paper"):
        ctrl = law(lwr, name)
        ctrl.space.add_obstacle("hand", near, 0.04, velocity=(0.0, -0.3, 0.0))
        steps[name] = ctrl.step(q, DT)
    np.testing.assert_allclose(steps["off"].dq, free, rtol=0, atol=1e-12)
    assert steps["off"].evaluation.count("obstacle") > 0  # still evaluated (reported), not used
    assert np.abs(steps["cost"].dq - free).max() > 1e-3
    assert np.abs(steps["paper"].dq - free).max() > 1e-6


def test_stop_scales_the_command_by_proximity(lwr: RobotModel) -> None:
    lwr = unlimited(lwr)  # the law's scaling itself (the acceleration box would clip both)
    q = lwr.home + 0.05
    free = law(lwr, "off").step(q, DT).dq
    elbow = lwr.compute(q).positions[lwr.point_index("elbow")]
    r_elbow = lwr.radii[lwr.point_index("elbow")]
    for gap, expected in [(0.01, 0.0), (0.085, 0.5), (0.2, 1.0)]:
        ctrl = law(lwr, "stop")
        ctrl.space.add_obstacle("hand", elbow + [0.0, r_elbow + 0.04 + gap, 0.0], 0.04)
        r = ctrl.step(q, DT)
        assert r.evaluation.min_obstacle_distance == pytest.approx(gap, abs=1e-9)
        # (rtol: the jerk filter's root, sqrt(dt^2 + 2 w / J) - dt, at J = 1e12 cancels digits)
        np.testing.assert_allclose(r.dq, expected * free, rtol=1e-6, atol=1e-12)


def test_zero_limit_margin_gives_a_finite_step(lwr: RobotModel) -> None:
    """Every value that passes validation gives a finite command, even at a limit."""
    for margin, weight in [(0.0, 5.0), (0.0, 0.0), (0.15, 0.0)]:
        ctrl = law(lwr, "cost", limit_margin=margin, limit_weight=weight)
        q = lwr.q_lower.copy()
        r = ctrl.step(q, DT)
        assert r.fault is None and np.all(np.isfinite(r.dq))
        assert np.all(r.q_cmd >= lwr.q_lower) and np.all(r.q_cmd <= lwr.q_upper)


# --- the safety layer ("qp") ---------------------------------------------------------------

HAND = 0.05  # [m] radius of the pushing sphere


def tool_pose(model: RobotModel, q: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """Pen tip position and a rotation whose z axis is the pen axis at q."""
    st = model.compute(q)
    tip = st.positions[model.point_index("pen_tip")]
    z = tip - st.positions[model.point_index("pen_back")]
    z /= np.linalg.norm(z)
    x = np.cross([0.0, 1.0, 0.0], z)
    x /= np.linalg.norm(x)
    return tip, np.column_stack([x, np.cross(z, x), z])


@dataclass
class Push:
    """What one push did: PyBullet and sphere-model minimum clearance [m], and more."""

    clearance: float
    sphere: float
    displacement: float  # [m] largest move of a collision point from home
    tip_max: float  # [m] largest tip error
    statuses: dict[str, int]


def push(
    world: World,
    model: RobotModel,
    name: str,
    point: str,
    direction,
    speed: float,
    hold: float = 0.5,
    **extra: object,
) -> Push:
    """A sphere from 0.45 m away driven at ``speed`` [m/s] onto ``point``'s home position
    (where the link was), then held there; the LWR holds its pen where it is (ideal loop).

    PyBullet's clearance of the real link geometry is measured every other step, and every
    step while the sphere model is within 5 cm.
    """
    ctrl = law(model, name, **extra)
    tip, rot = tool_pose(model, model.home)
    ctrl.space.set_target_pose("target", tip, rot)
    q = model.home.copy()
    home = model.compute(q).positions
    coll = np.nonzero(model.radii > 0)[0]
    p0 = home[model.point_index(point)].copy()
    u = np.asarray(direction, dtype=float) / np.linalg.norm(direction)
    start, t_move = 0.45, 0.45 / speed

    def centre(t: float) -> np.ndarray:
        return p0 + u * max(start - speed * t, 0.0)

    world.clear_obstacles()
    out = Push(np.inf, np.inf, 0.0, 0.0, {})
    for i in range(round((t_move + hold) / DT)):
        t = i * DT
        ctrl.space.add_obstacle("hand", centre(t), HAND, velocity=-u * speed if t < t_move else (0, 0, 0))
        r = ctrl.step(q, DT)
        assert r.fault is None and np.all(np.isfinite(r.q_cmd))
        assert np.all(r.q_cmd >= model.q_lower) and np.all(r.q_cmd <= model.q_upper)
        assert np.all(np.abs(r.dq) <= model.v_max * (1 + 1e-9))
        if r.safety is not None:
            out.statuses[r.safety.status] = out.statuses.get(r.safety.status, 0) + 1
        q = r.q_cmd
        positions = model.compute(q).positions
        c = centre(t + DT)  # where the sphere is when q_cmd is reached
        sphere = float((np.linalg.norm(positions[coll] - c, axis=1) - model.radii[coll] - HAND).min())
        out.sphere = min(out.sphere, sphere)
        if i % 2 == 0 or sphere < 0.05:
            world.reset(q)
            world.upsert_obstacle("hand", c, HAND)
            out.clearance = min(out.clearance, world.clearance())
        out.displacement = max(
            out.displacement, float(np.linalg.norm(positions[coll] - home[coll], axis=1).max())
        )
        out.tip_max = max(out.tip_max, float(r.evaluation.goal_distances[ctrl.space.goal_index("tip")]))
    return out


@pytest.fixture(scope="module")
def lwr_world():
    world = World.from_spec(load_robot("lwr"))
    try:
        yield world
    finally:
        world.close()


@pytest.mark.parametrize("speed", [0.25, 0.5, 0.75, 1.0])
def test_a_push_into_the_forearm_collides_without_avoidance_and_not_with_the_qp(
    lwr: RobotModel, lwr_world: World, speed: float
) -> None:
    """The counterfactual first: the arm that only tracks its target is hit."""
    direction = (0.0, 1.0, 0.3)
    off = push(lwr_world, lwr, "off", "link4_1", direction, speed)
    assert off.clearance < -0.05, f"avoidance off: {off.clearance * 1e3:.1f} mm (the push must hit)"
    qp = push(lwr_world, lwr, "qp", "link4_1", direction, speed)
    cost = push(lwr_world, lwr, "cost", "link4_1", direction, speed)
    print(
        f"\nv={speed} m/s  PyBullet min clearance [mm]: off {off.clearance * 1e3:.1f}, "
        f"qp {qp.clearance * 1e3:.1f} (sphere model {qp.sphere * 1e3:.1f}, moved {qp.displacement * 1e3:.0f}"
        f" mm, tip error <= {qp.tip_max * 1e3:.1f} mm, {qp.statuses}), cost {cost.clearance * 1e3:.1f}"
        f" (moved {cost.displacement * 1e3:.0f} mm)"
    )
    assert qp.clearance > 0.0, f"qp: {qp.clearance * 1e3:.1f} mm"
    assert qp.statuses.get("qp", 0) > 0  # the constraints did the work


def test_the_trust_region_does_not_throttle_avoidance(lwr: RobotModel, lwr_world: World) -> None:
    """A trust region that freezes the task step (ratio 1e-6) leaves the constraints whole:
    still clear of a 0.5 m/s push (the cost law, reported: escapes by its feedforward alone)."""
    frozen = {"trust_ratio": 1e-6, "trust_floor": 1e-6}
    qp = push(lwr_world, lwr, "qp", "link4_1", (0.0, 1.0, 0.3), 0.5, **frozen)
    cost = push(lwr_world, lwr, "cost", "link4_1", (0.0, 1.0, 0.3), 0.5, **frozen)
    print(f"\ntrust ratio 1e-6: qp {qp.clearance * 1e3:.1f} mm, cost {cost.clearance * 1e3:.1f} mm")
    assert qp.clearance > 0.0
    assert qp.statuses.get("qp", 0) > 0


def near_scene(
    model: RobotModel, rng: np.random.Generator, n: int = 4, speed: float = 0.5, gaps=(-0.02, 0.1)
):
    """A qp controller at a random configuration with ``n`` moving spheres near its links,
    each at a surface distance [m] in ``gaps`` from the nearest collision sphere."""
    ctrl = law(model, "qp")
    q = model.random_configuration(rng, 0.2)
    state = model.compute(q)
    coll = np.nonzero(model.radii > 0)[0]
    k = 0
    while k < n:
        j = rng.choice(coll)
        u = rng.normal(size=3)
        u /= np.linalg.norm(u)
        c = state.positions[j] + u * (model.radii[j] + 0.04 + rng.uniform(*gaps))
        nearest = (np.linalg.norm(state.positions[coll] - c, axis=1) - model.radii[coll] - 0.04).min()
        if gaps[0] <= nearest <= gaps[1]:
            ctrl.space.add_obstacle(k, c, 0.04, velocity=-u * rng.uniform(0.0, speed))
            k += 1
    return ctrl, q


@pytest.mark.parametrize("seed", range(10))
def test_the_qp_step_meets_every_constraint_and_is_optimal(lwr: RobotModel, seed: int) -> None:
    """Residuals: A dq >= b, the box; and no feasible point nearer dq_task in the H metric."""
    from reldist_ros.core.safety.qp import FEASIBILITY_TOL

    rng = np.random.default_rng(seed)
    # Slow spheres beyond d_s: b <= 0, so dq = 0 is feasible; a far target makes the task
    # step large, so that it misses some rows.
    # The QP as posed, with the acceleration limits out of reach: at rest a sphere moving
    # along a row the arm can hardly brake makes the stopping-distance rows infeasible.
    lwr = unlimited(lwr)
    ctrl, q = near_scene(lwr, rng, n=6, speed=0.05, gaps=(0.03, 0.1))
    target = rng.uniform(-0.8, 0.8, 3) + [0.0, 0.0, 0.5]
    ctrl.space.set_target_pose("target", target, np.eye(3))
    r = ctrl.step(q, DT)
    assert r.safety is not None and r.damper_rows is not None and r.damper_rows.size > 0
    rows = r.damper_rows
    lo, hi = ctrl.velocity_box(q, DT)
    assert np.all(r.dq >= lo) and np.all(r.dq <= hi)
    assert r.safety.status in ("qp", "task"), r.safety.status  # feasible by construction
    assert np.all(rows.a @ r.dq >= rows.b - FEASIBILITY_TOL), (rows.b - rows.a @ r.dq).max()
    # Optimality: the plain step (avoidance off, no constraint) is dq_task; every feasible
    # point on the segment from the solution towards random box points costs no less.
    task = law(lwr, "off")
    task.space.set_target_pose("target", target, np.eye(3))
    for k, (c, rad, v, _) in enumerate(zip(*ctrl.space.obstacles.arrays(), strict=False)):
        task.space.add_obstacle(k, c, rad, velocity=v)
    dq_task = task.step(q, DT).dq
    if rows.violation(dq_task) <= 0.0:  # the plain step met every row: it is the solution
        np.testing.assert_allclose(r.dq, dq_task, rtol=0, atol=1e-6)  # (the QP aims at the unfiltered step)
        return
    assert np.abs(dq_task - r.dq).max() > 1e-6

    # The objective, recomputed: the DLS Hessian (goal rows, damping; no joint near its limit
    # margin) with the goal edges' curvature across them, c = phi s / d, plus the 3-D motion of
    # each goal point weighted by its slope s = w k exp(-k d).
    state = lwr.compute(q)
    ev = task.space.evaluate(state)
    n_task = ev.jacobian.shape[0] - ev.obstacle.size
    jac = ev.jacobian[:n_task]
    hess = jac.T @ jac + ctrl.params.damping**2 * np.eye(lwr.nv)
    for g in lwr.spec.goals:
        i = task.space.goal_index(g.name)
        d = ev.goal_distances[i]
        slope = g.weight * g.k * np.exp(-g.k * d)
        point_jac = state.jacobians[lwr.point_index(g.point)]  # (3, nv); world goals
        u = (state.positions[lwr.point_index(g.point)] - ev.goal_vertices[i]) / d
        across = g.weight * (1 - np.exp(-g.k * d)) * slope / d
        hess += across * point_jac.T @ (np.eye(3) - np.outer(u, u)) @ point_jac
        hess += slope**2 * point_jac.T @ point_jac

    def cost(x: np.ndarray) -> float:
        return float((x - dq_task) @ hess @ (x - dq_task))

    best = cost(r.dq)
    for _ in range(200):
        other = rng.uniform(lo, hi)
        for s in (1e-3, 1e-2, 0.1):
            x = r.dq + s * (other - r.dq)
            if np.all(rows.a @ x >= rows.b):
                assert cost(x) >= best - 1e-12 * max(1.0, best)


def test_the_qp_is_the_plain_step_when_no_pair_is_near(lwr: RobotModel) -> None:
    """No obstacle in influence: bit-identical to 'cost'. In the cost's influence (0.3 m) but
    beyond d_i: the step of 'off' (the qp keeps no obstacle cost edges)."""
    q = lwr.home + 0.05
    elbow = lwr.compute(q).positions[lwr.point_index("elbow")]
    r_elbow = lwr.radii[lwr.point_index("elbow")]
    for gap, same_as in [(0.5, "cost"), (0.2, "off")]:
        steps = {}
        for name in ("qp", same_as):
            ctrl = law(lwr, name)
            ctrl.space.add_obstacle(
                "hand", elbow + [0.0, r_elbow + 0.04 + gap, 0.0], 0.04, velocity=(0, -0.1, 0)
            )
            steps[name] = ctrl.step(q, DT)
        assert steps["qp"].safety is None and steps["qp"].damper_rows is None
        np.testing.assert_array_equal(steps["qp"].dq, steps[same_as].dq)


@pytest.mark.parametrize("seed", range(20))
def test_limits_are_never_crossed_and_nothing_is_nan(lwr: RobotModel, seed: int) -> None:
    """Random configurations up to the joint limits, spheres overlapping the links and fast
    (3 m/s, infeasible to escape): always finite, inside the position and velocity limits."""
    rng = np.random.default_rng(1000 + seed)
    ctrl, _ = near_scene(lwr, rng, n=6, speed=3.0)
    q = rng.uniform(lwr.q_lower, lwr.q_upper)
    q[rng.random(lwr.nv) < 0.3] = lwr.q_upper[0]  # some beyond their limits: clipped back
    q = np.clip(q, lwr.q_lower - 0.05, lwr.q_upper + 0.05)
    ctrl.space.set_target_pose("target", rng.uniform(-1, 1, 3), np.eye(3))
    statuses = set()
    for _ in range(20):
        r = ctrl.step(q, DT)
        assert r.fault is None and np.all(np.isfinite(r.dq))
        assert np.all(r.q_cmd >= lwr.q_lower) and np.all(r.q_cmd <= lwr.q_upper)
        inside = (q >= lwr.q_lower) & (q <= lwr.q_upper)
        assert np.all(np.abs(r.dq[inside]) <= lwr.v_max[inside] * (1 + 1e-9))
        if r.safety is not None:
            statuses.add(r.safety.status)
        q = r.q_cmd
    assert statuses <= {"task", "qp", "slack"}


def test_infeasible_rows_get_slack_and_a_failed_solver_the_escape_step(
    lwr: RobotModel, monkeypatch: pytest.MonkeyPatch
) -> None:
    from reldist_ros.core.safety import qp

    rng = np.random.default_rng(5)
    ctrl, q = near_scene(lwr, rng, n=6, speed=3.0)
    ctrl.space.add_obstacle(
        "fast", lwr.compute(q).positions[lwr.point_index("wrist")], 0.1, velocity=(9, 0, 0)
    )
    r = ctrl.step(q, DT)
    assert r.safety is not None and r.safety.status == "slack" and r.safety.violation > 0
    lo, hi = ctrl.velocity_box(q, DT)
    assert np.all(r.dq >= lo) and np.all(r.dq <= hi)
    # The solver fails: the escape step, inside the box, moving the near pairs apart.
    monkeypatch.setattr(qp.daqp, "solve", lambda *a, **k: (np.full(a[0].shape[0], np.nan), 0.0, -4, {}))
    r = ctrl.step(q, DT)
    assert r.safety is not None and r.safety.status == "escape"
    assert np.all(np.isfinite(r.dq)) and np.all(r.dq >= lo) and np.all(r.dq <= hi)
    rows = r.damper_rows
    assert rows is not None
    assert float(np.maximum(rows.b, 0) @ (rows.a @ r.dq)) > 0  # apart, on the whole


@pytest.mark.parametrize("compiled", [False, True])
def test_a_row_no_step_in_the_box_meets_skips_the_first_solve_for_the_same_step(
    compiled: bool, monkeypatch: pytest.MonkeyPatch
) -> None:
    """qp.box_shortfall is each row's miss at its best corner of the box (all 2^7 corners
    checked); with a row short by more than ALONE_INFEASIBLE the QP (2) is infeasible, so its
    DAQP solve is skipped and the step is the slack step it would have come to: the same dq,
    one DAQP solve fewer. Where no row is short alone the first solve runs as before."""
    from itertools import product

    from reldist_ros.core import kernels
    from reldist_ros.core.safety import qp
    from reldist_ros.core.safety.rows import DamperRows

    rng = np.random.default_rng(21)
    nv, m = 7, 30
    a = rng.normal(size=(m, nv))
    lo, hi = -rng.uniform(0.05, 0.2, nv), rng.uniform(0.05, 0.2, nv)
    corners = np.array(list(product(*zip(lo, hi, strict=True))))  # (128, nv)
    jac = rng.normal(size=(9, nv))
    metric = jac.T @ jac + 1e-2 * np.eye(nv)
    target = rng.uniform(2 * lo, 2 * hi)
    start = np.clip(target, lo, hi)
    solves = []
    real = qp.daqp.solve
    monkeypatch.setattr(qp.daqp, "solve", lambda *args: solves.append(1) or real(*args))
    solve = qp.solve_step_compiled if compiled else qp.solve_step
    check = qp.ALONE_INFEASIBLE
    for shift, skipped in ((0.0, False), (0.5, True)):
        b = (a @ corners.T).max(axis=1) - 0.05  # every row met somewhere in the box...
        b[3] += shift  # ...but row 3, short by 0.45 m/s at its best corner
        rows = DamperRows(
            a,
            b,
            np.ones(m),
            np.zeros(m),
            np.zeros(m, dtype=np.intp),
            np.zeros(m, dtype=np.intp),
            np.arange(m),
        )
        assert qp.box_shortfall(rows, lo, hi) == pytest.approx(
            np.max(b - (a @ corners.T).max(axis=1)), abs=1e-12
        )
        with kernels.using("numba" if compiled else "numpy"):
            solves.clear()
            step = solve(metric, start, rows, lo, hi, target)
            with_solve = len(solves)
            monkeypatch.setattr(qp, "ALONE_INFEASIBLE", np.inf)  # the check off: DAQP tries first
            solves.clear()
            tried = solve(metric, start, rows, lo, hi, target)
            monkeypatch.setattr(qp, "ALONE_INFEASIBLE", check)
        assert step.status == tried.status and (step.status == "slack" or not skipped), (step, tried)
        np.testing.assert_array_equal(step.dq, tried.dq)
        assert with_solve == len(solves) - (1 if skipped else 0), (with_solve, len(solves))


def slack_qp_reference(h, f, rows, lo, hi):
    """The slack QP as it was first written: nv + m variables, a slack per row (DAQP)."""
    from ctypes import c_int

    import daqp

    from reldist_ros.core.safety.qp import BIG, SLACK_WEIGHT

    nv, m = h.shape[0], rows.size
    h2 = np.zeros((nv + m, nv + m))
    h2[:nv, :nv] = h
    h2[nv:, nv:] = SLACK_WEIGHT * np.eye(m)
    a2 = np.ascontiguousarray(np.hstack((rows.a, np.eye(m))))
    upper = np.concatenate((hi, np.full(2 * m, BIG)))
    lower = np.concatenate((lo, np.zeros(m), rows.b))
    x, _, flag, _ = daqp.solve(
        h2, np.concatenate((f, np.zeros(m))), a2, upper, lower, np.zeros(2 * m + nv, c_int)
    )
    assert flag >= 1
    return x[:nv]


@pytest.mark.parametrize("m", [3, 12, 60])
def test_slack_step_is_the_slack_qp_with_its_slacks_eliminated(m: int) -> None:
    """Random infeasible rows: the nv-variable finite Newton solve gives the (nv + m)-variable
    slack QP's dq and objective."""
    from reldist_ros.core.safety.qp import slack_objective, slack_step
    from reldist_ros.core.safety.rows import DamperRows

    rng = np.random.default_rng(m)
    for _ in range(40):
        jac = rng.normal(size=(10, 7))
        h, f = jac.T @ jac + 1e-3 * np.eye(7), rng.normal(size=7)
        lo, hi = -rng.uniform(0.5, 1.5, 7), rng.uniform(0.5, 1.5, 7)
        z = np.zeros(m)
        rows = DamperRows(
            rng.normal(size=(m, 7)),
            rng.normal(0.5, 1.0, m),
            z,
            z,
            z.astype(int),
            z.astype(int),
            z.astype(int),
        )
        dq = slack_step(h, f, rows, lo, hi, np.clip(np.linalg.solve(h, -f), lo, hi))
        assert dq is not None
        ref = np.clip(slack_qp_reference(h, f, rows, lo, hi), lo, hi)
        np.testing.assert_allclose(dq, ref, rtol=0, atol=1e-7)
        assert slack_objective(h, f, rows, dq) <= slack_objective(h, f, rows, ref) + 1e-9 * max(
            1.0, abs(slack_objective(h, f, rows, ref))
        )


def test_a_dense_cloud_around_the_arm_gets_the_slack_qps_step(
    lwr: RobotModel, monkeypatch: pytest.MonkeyPatch
) -> None:
    """120 small spheres in and around the arm: infeasible rows by the hundred (a perception
    cloud through the links). The QP gets the rows no other implies on the box
    (rows.binding_rows), and the step is the full slack QP's on them (which took seconds per
    step at 400 spheres; see slack_step), inside the box and finite; no row left out misses
    by more than the kept ones."""
    from reldist_ros.core.safety import qp

    ctrl = law(lwr, "qp")  # (first: the kernels' warm-up steps are not this test's)
    seen = []
    fallback = qp.fallback_step

    def fallback_step(*args):
        seen.append(args)
        return fallback(*args)

    monkeypatch.setattr(qp, "fallback_step", fallback_step)
    rng = np.random.default_rng(3)
    q = lwr.home.copy()
    state = lwr.compute(q)
    n = 120
    centres = state.positions[rng.choice(np.nonzero(lwr.radii > 0)[0], n)] + rng.normal(0.0, 0.08, (n, 3))
    ctrl.space.obstacles.set_cloud(
        "cloud", np.arange(n), centres, rng.uniform(0.01, 0.03, n), 0.5, rng.normal(0.0, 0.3, (n, 3))
    )
    r = ctrl.step(q, DT)
    assert r.safety is not None and r.safety.status == "slack", r.safety
    ((h, f, rows, lo, hi, _start),) = seen
    assert r.damper_rows is not None and r.damper_rows.size > 100
    assert 0 < rows.size == r.safety.rows < r.damper_rows.size
    assert np.all(np.isfinite(r.dq)) and np.all(r.dq >= lo) and np.all(r.dq <= hi)
    ref = np.clip(slack_qp_reference(h, f, rows, lo, hi), lo, hi)
    np.testing.assert_allclose(r.dq, ref, rtol=0, atol=1e-6)
    assert r.damper_rows.violation(r.dq) <= rows.violation(r.dq) + 1e-9


@pytest.fixture(scope="module")
def baxter_world():
    world = World.from_spec(load_robot("baxter"))  # slow (meshes): once for the module
    try:
        yield world
    finally:
        world.close()


@pytest.mark.slow
@pytest.mark.parametrize("self_rows", [False, True])
def test_baxters_hands_driven_into_each_other_do_not_meet(baxter_world: World, self_rows: bool) -> None:
    """Both fingertips pulled to the same point (a pinch by the task): without the arm-arm
    rows the arms collide (PyBullet self clearance < 0, the counterfactual); with them they
    stop apart, the sphere model at d_s."""
    spec = load_robot("baxter")
    model = RobotModel(spec)
    goals = tuple(
        GoalSpec(p, p, "target", None, (0.0, 0.0, 0.0), 1.0, 10.0, 0.0)
        for p in ("l_gripper_base_link_0", "r_gripper_base_link_0")
    )
    space = RelativeDistanceSpace(model, goals=goals)
    spheres = [n for n, r in zip(model.point_names, model.radii, strict=True) if r > 0]
    left, right = (sum(n.startswith(arm) for n in spheres) for arm in "lr")
    assert space.self_pairs[0].size == left * right  # every sphere of one arm against every one of the other
    if not self_rows:
        space.self_pairs = (np.zeros(0, dtype=np.intp), np.zeros(0, dtype=np.intp))
    ctrl = Controller(model, space, controller_params({**spec.controller, **LAWS["qp"]}))
    q = model.home.copy()
    home = model.compute(q).positions
    meet = 0.5 * (
        home[model.point_index("l_gripper_base_link_0")] + home[model.point_index("r_gripper_base_link_0")]
    )
    space.set_target_pose("target", meet, np.eye(3))
    world = baxter_world
    groups = world.self_collision_groups(spec)
    clearance = np.inf
    for i in range(600):
        r = ctrl.step(q, DT)
        assert r.fault is None and np.all(np.abs(r.dq) <= model.v_max * (1 + 1e-9))
        q = r.q_cmd
        if i % 4 == 0:
            world.reset(q)
            clearance = min(clearance, world.self_clearance(groups))
    if self_rows:
        assert clearance > 0.0, f"the arms met: {clearance * 1e3:.1f} mm"
        rows = ctrl.damper_rows(model.compute(q))
        assert rows.size > 0 and rows.distance.min() > ctrl.params.safety_distance - 2e-3
    else:
        assert clearance < 0.0, f"without arm-arm rows the pinch must collide ({clearance * 1e3:.1f} mm)"


@pytest.mark.parametrize("seed", range(3))
def test_the_prefilter_of_big_scenes_keeps_every_constrained_pair(lwr: RobotModel, seed: int) -> None:
    """Beyond PREFILTER_MIN_OBSTACLES obstacles the far ones are dropped before the rows are
    made: the same rows (pairs, slots, values) as without the prefilter, fast spheres too."""
    from reldist_ros.core.safety.rows import obstacle_rows

    rng = np.random.default_rng(seed)
    ctrl = law(lwr, "qp")
    q = lwr.random_configuration(rng)
    state = lwr.compute(q)
    n = 400
    centres = state.positions[rng.choice(np.nonzero(lwr.radii > 0)[0], n)] + rng.normal(0.0, 0.4, (n, 3))
    velocities = rng.normal(0.0, 1.0, (n, 3))
    ctrl.space.obstacles.set_cloud("cloud", np.arange(n), centres, rng.uniform(0.01, 0.1, n), 0.5, velocities)
    rows = ctrl.damper_rows(state)
    edges = ctrl.space.obstacle_edges
    c, r, v, _ = ctrl.space.obstacles.arrays()
    every = obstacle_rows(state, edges.points, edges.radii, c, r, v, ctrl.safety_layer.params)
    assert 0 < every.size < edges.points.size * n  # near and far ones
    order = np.lexsort((rows.second, rows.first))
    order_all = np.lexsort((every.second, every.first))
    np.testing.assert_array_equal(rows.first[order], every.first[order_all])
    np.testing.assert_array_equal(rows.second[order], every.second[order_all])
    np.testing.assert_allclose(rows.a[order], every.a[order_all], rtol=0, atol=1e-15)
    np.testing.assert_allclose(rows.b[order], every.b[order_all], rtol=0, atol=1e-15)


@pytest.fixture(scope="module")
def baxter() -> RobotModel:
    return RobotModel(load_robot("baxter"))


def pinched(model: RobotModel, point: str, gap: float, speed: float, offset: float = 0.0):
    """Two hands (r 5 cm) on either side of ``point`` at home, each ``gap`` [m] from its sphere,
    closing at ``speed`` [m/s]; the point ``offset`` [m] off their segment. (state, centres,
    radii, velocities, point index, the across direction of the offset)."""
    state = model.compute(model.home)
    j = model.point_index(point)
    p = state.positions[j]
    n = np.array([0.0, 1.0, 0.0])
    side = np.array([1.0, 0.0, 0.0])
    reach = model.radii[j] + 0.05 + gap
    base = p - offset * side
    centres = np.array([base + reach * n, base - reach * n])
    velocities = np.array([-speed * n, speed * n])
    return state, centres, np.array([0.05, 0.05]), velocities, j, side


def test_a_closing_pinch_gets_a_row_across_the_gap_and_a_wide_still_one_none(baxter: RobotModel) -> None:
    from reldist_ros.core.safety.pinch import pinch_rows
    from reldist_ros.core.safety.rows import KIND_PINCH, SafetyParams, obstacle_rows

    params = SafetyParams()
    coll = np.nonzero(baxter.radii > 0)[0]
    state, c, r, v, j, side = pinched(baxter, "l_upper_elbow_0", 0.1, 1.0, offset=0.01)
    rows = pinch_rows(state, coll, baxter.radii[coll], c, r, v, baxter.v_max, params)
    assert rows.size >= 1 and np.all(rows.kind == KIND_PINCH)
    k = int(np.flatnonzero(rows.first == j)[0])
    # The hull's normal is across the gap (the offset's side), not along the hands' line.
    np.testing.assert_allclose(rows.a[k], side @ state.jacobians[j], atol=1e-12)
    assert rows.distance[k] < 0 and rows.b[k] > 0  # inside the hull: out, at once
    # The pair's own rows cannot both be met along the normal: that is what the hull is for.
    own = obstacle_rows(state, coll, baxter.radii[coll], c, r, v, params)
    pair = own.first == j
    assert pair.sum() == 2 and own.b[pair].sum() > 0
    # Still hands that leave the arm room, and hands whose gap closes too slowly to matter: none.
    state, c, r, v, j, _ = pinched(baxter, "l_upper_elbow_0", 0.1, 0.0, offset=0.01)
    assert pinch_rows(state, coll, baxter.radii[coll], c, r, v, baxter.v_max, params).size == 0
    state, c, r, v, j, _ = pinched(baxter, "l_upper_elbow_0", 0.6, 0.05, offset=0.01)
    assert pinch_rows(state, coll, baxter.radii[coll], c, r, v, baxter.v_max, params).size == 0


def test_the_pinch_row_is_the_gradient_of_the_hull_distance(baxter: RobotModel) -> None:
    """a = d(hull distance)/dq by central finite differences (the foot slides on the segment)."""
    from reldist_ros.core.safety.pinch import pinch_rows
    from reldist_ros.core.safety.rows import SafetyParams

    coll = np.nonzero(baxter.radii > 0)[0]
    state, c, r, v, j, _ = pinched(baxter, "l_upper_elbow_0", 0.05, 1.0, offset=0.03)
    rows = pinch_rows(state, coll, baxter.radii[coll], c, r, v, baxter.v_max, SafetyParams())
    k = int(np.flatnonzero(rows.first == j)[0])

    def hull(q: np.ndarray) -> float:
        p = baxter.compute(q).positions[j]
        seg = c[1] - c[0]
        s = np.clip((p - c[0]) @ seg / (seg @ seg), 0.0, 1.0)
        return float(np.linalg.norm(p - c[0] - s * seg) - baxter.radii[j] - 0.05)

    q0, h = baxter.home, 1e-6
    fd = np.array([(hull(q0 + h * e) - hull(q0 - h * e)) / (2 * h) for e in np.eye(baxter.nv)])
    assert abs(hull(q0) - rows.distance[k]) < 1e-12
    np.testing.assert_allclose(rows.a[k], fd, atol=1e-7)


def _rows(b: list[float], distance: list[float], second: list[int]):
    """Obstacle-pair rows of robot point 3 (a of ones: their values play no part in easing)."""
    from reldist_ros.core.safety.rows import KIND_OBSTACLE_PAIR, DamperRows

    m = len(b)
    return DamperRows(
        np.ones((m, 7)), np.array(b), np.array(distance), np.full(m, 0.02),
        np.full(m, KIND_OBSTACLE_PAIR, dtype=np.intp), np.full(m, 3, dtype=np.intp),
        np.array(second, dtype=np.intp),
    )  # fmt: skip


def test_a_bound_eases_down_as_a_first_order_lag_and_tightens_at_once() -> None:
    """rows.eased_rows: b(k) = max(b, b + (1 - since/T) (b(k-1) - b)) by pair; never below b."""
    from reldist_ros.core.safety.rows import eased_rows

    first, bounds = eased_rows(_rows([0.1, 0.2], [0.05, 0.06], [0, 1]), None, 0.002, 0.02)
    np.testing.assert_array_equal(first.b, [0.1, 0.2])  # nothing to ease from
    # Pair 0 relaxes by a step (0.1 -> 0.0), pair 1 tightens (0.2 -> 0.3), pair 2 is new.
    rows, bounds = eased_rows(_rows([0.0, 0.3, -0.5], [0.05, 0.06, 0.07], [0, 1, 2]), bounds, 0.002, 0.02)
    np.testing.assert_allclose(rows.b, [0.09, 0.3, -0.5])  # 0.0 + 0.9 * 0.1: a tenth of the fall
    # Held at 0.0, pair 0 keeps falling geometrically: 0.09 * 0.9^k.
    for k in range(2, 30):
        rows, bounds = eased_rows(_rows([0.0, 0.3, -0.5], [0.05, 0.06, 0.07], [0, 1, 2]), bounds, 0.002, 0.02)
        assert rows.b[0] == pytest.approx(0.1 * 0.9**k) and rows.b[0] >= 0.0
    # A longer gap takes more of the fall; one of ease_time or more, all of it.
    rows, _ = eased_rows(_rows([-1.0], [0.05], [0]), bounds, 0.01, 0.02)
    assert rows.b[0] == pytest.approx(-1.0 + 0.5 * (bounds.b[0] + 1.0))
    rows, _ = eased_rows(_rows([-1.0], [0.05], [0]), bounds, 0.02, 0.02)
    assert rows.b[0] == -1.0


def test_easing_keeps_to_the_same_pair() -> None:
    """Another slot, or the same slot 2 cm further (a cloud's sphere renumbered), starts afresh,
    and ease_time 0 leaves every bound as it is."""
    from reldist_ros.core.safety.rows import eased_rows

    _, bounds = eased_rows(_rows([0.1, 0.1], [0.05, 0.05], [0, 1]), None, 0.002, 0.02)
    rows, _ = eased_rows(_rows([0.0, 0.0, 0.0], [0.05, 0.07, 0.05], [0, 1, 5]), bounds, 0.002, 0.02)
    np.testing.assert_allclose(rows.b, [0.09, 0.0, 0.0])
    rows, _ = eased_rows(_rows([0.0, 0.0], [0.05, 0.05], [0, 1]), bounds, 0.002, 0.0)
    np.testing.assert_array_equal(rows.b, [0.0, 0.0])
