"""Dense scenes at the loop rate (issue #20, item 5): what the step leaves out must change nothing.

* the obstacle edges evaluated without their Jacobian rows (a law whose step leaves them out)
  have the same values, and the step is the same;
* rows.binding_rows drops only rows implied on the QP's box by a kept row: checked against the
  definition by sampling the box, the QP's step is the same with and without them, and the
  compiled twin keeps the same rows.
"""

from __future__ import annotations

import numpy as np
import pytest

from reldist_ros.core import kernels
from reldist_ros.core.config import load_robot
from reldist_ros.core.controller import LAWS, make_controller
from reldist_ros.core.robot import RobotModel
from reldist_ros.core.safety import compiled_rows, qp
from reldist_ros.core.safety.rows import (
    BINDING_COMPARE,
    BINDING_TOL,
    DamperRows,
    binding_rows,
    take_rows,
)

DT = 0.002  # [s]


@pytest.fixture(scope="module", params=["lwr", "baxter"])
def model(request: pytest.FixtureRequest) -> RobotModel:
    return RobotModel(load_robot(request.param))


def cloud_controller(model: RobotModel, seed: int, n: int = 400, spread: float = 0.12):
    """The robot file's qp controller with ``n`` moving spheres (r 2-5 cm) around its collision spheres."""
    ctrl = make_controller(model, {**model.spec.controller, **LAWS["qp"]})
    rng = np.random.default_rng(seed)
    q = model.random_configuration(rng, margin=0.1)
    state = model.compute(q)
    coll = np.nonzero(model.radii > 0)[0]
    centres = state.positions[rng.choice(coll, n)] + rng.normal(0.0, spread, (n, 3))
    ctrl.space.obstacles.set_cloud(
        "cloud", np.arange(n), centres, rng.uniform(0.02, 0.05, n), 0.5, rng.normal(0.0, 0.05, (n, 3))
    )
    for t in model.spec.targets:
        ctrl.space.set_target_pose(t.name, t.position, np.eye(3), velocity=(0.0, 0.02, 0.0))
    return ctrl, q, state


@pytest.mark.parametrize("kernel", ["numpy", "numba"])
@pytest.mark.parametrize("n", [6, 400])
def test_obstacle_edges_without_rows_have_the_same_pairs_and_distances_and_no_values(
    model: RobotModel, kernel: str, n: int
) -> None:
    """evaluate(obstacle_rows=False): the obstacle block's pairs, distances and activity as
    with its rows; no rows and no values (phi = phi* = w_safe, phi_dot 0), so the cost is the
    goal and link edges'; the task's values and Jacobian rows as with them."""
    ctrl, _, state = cloud_controller(model, 1, n)
    with kernels.using(kernel):
        full = ctrl.space.evaluate(state)
        bare = ctrl.space.evaluate(state, obstacle_rows=False)
    assert full.obstacle.size > 0 and full.obstacle.jacobian.shape[0] == full.obstacle.size
    assert bare.obstacle.jacobian.shape == (0, model.nv)
    for name in ("phi_star", "distance", "active"):
        a, b = getattr(full.obstacle, name), getattr(bare.obstacle, name)
        assert (a is None) == (b is None), name
        if a is not None:
            np.testing.assert_array_equal(a, b, err_msg=name)
    assert np.any(full.obstacle.phi != full.obstacle.phi_star)  # (the values it leaves out)
    np.testing.assert_array_equal(bare.obstacle.phi, bare.obstacle.phi_star)
    assert (full.obstacle.phi_dot is None) == (bare.obstacle.phi_dot is None)
    if bare.obstacle.phi_dot is not None:
        assert not np.any(bare.obstacle.phi_dot)
    n_task = full.link.size + full.goal.size
    np.testing.assert_array_equal(full.phi[:n_task], bare.phi[:n_task])
    np.testing.assert_array_equal(full.jacobian[:n_task], bare.jacobian)
    task = float(np.linalg.norm(full.phi_star[:n_task] - full.phi[:n_task]))
    assert bare.cost == pytest.approx(task, rel=1e-12) and full.cost > task
    for x, y in zip(full.obstacle_pairs(), bare.obstacle_pairs(), strict=True):
        np.testing.assert_array_equal(x, y)


@pytest.mark.parametrize("kernel", ["numpy", "numba"])
def test_the_step_is_the_same_without_the_obstacle_rows(model: RobotModel, kernel: str) -> None:
    """The qp law's task step from an evaluation with the obstacle rows and one without."""
    ctrl, q, state = cloud_controller(model, 2)
    with kernels.using(kernel):
        full = ctrl.space.evaluate(state)
        bare = ctrl.space.evaluate(state, obstacle_rows=False)
        dq_full, _, _, h_full = ctrl._solve(q, full, DT)
        dq_bare, _, _, h_bare = ctrl._solve(q, bare, DT)
    np.testing.assert_array_equal(dq_full, dq_bare)
    np.testing.assert_array_equal(h_full, h_bare)


def random_rows(rng: np.random.Generator, m: int, nv: int, points: int) -> DamperRows:
    """Rows of a few points, each point's in a few nearby directions (a cloud)."""
    first = rng.integers(0, points, m)
    base = rng.normal(size=(points, 3, nv))
    a = np.einsum("mi,mik->mk", rng.normal(size=(m, 3)) * [1.0, 0.2, 0.2], base[first])
    b = rng.normal(0.0, 0.3, m)
    z = np.zeros(m)
    return DamperRows(a, b, z, z, np.zeros(m, dtype=np.intp), first.astype(np.intp), np.arange(m))


@pytest.mark.parametrize("seed", range(6))
def test_binding_rows_drop_only_rows_a_kept_row_implies_on_the_box(seed: int) -> None:
    """Every dropped row k has a kept row i of its point with a_k dq - b_k >= a_i dq - b_i at every
    dq of the box (checked at the box's corners and random points); the compiled twin keeps the
    same rows."""
    rng = np.random.default_rng(seed)
    nv = (7, 14)[seed % 2]
    rows = random_rows(rng, 300, nv, 8)
    lo = -rng.uniform(0.01, 0.1, nv) + rng.normal(0.0, 0.02, nv)
    hi = lo + rng.uniform(0.02, 0.2, nv)
    keep = binding_rows(rows, lo, hi)
    compiled = compiled_rows.binding_rows(rows.a, rows.b, rows.first, lo, hi, BINDING_COMPARE, BINDING_TOL)
    np.testing.assert_array_equal(keep, compiled)
    assert 0 < keep.size < rows.size
    samples = np.vstack((rng.uniform(lo, hi, (400, nv)), np.where(rng.random((200, nv)) < 0.5, lo, hi)))
    miss = rows.b[:, None] - rows.a @ samples.T  # (m, S)
    kept = np.zeros(rows.size, dtype=bool)
    kept[keep] = True
    for k in np.flatnonzero(~kept):
        mine = keep[rows.first[keep] == rows.first[k]]
        implied = np.all(miss[k][None, :] <= miss[mine] + 1e-12, axis=1)
        assert implied.any(), f"row {k} dropped but no kept row of its point implies it"


@pytest.mark.parametrize("seed", range(6))
def test_the_qp_step_is_the_same_on_the_binding_rows(seed: int) -> None:
    """Feasible rows (an interior point of the box meets them all): the QP (2) on every row and on
    the binding ones give the same step (DAQP's tolerance)."""
    rng = np.random.default_rng(100 + seed)
    nv = 7
    rows = random_rows(rng, 300, nv, 8)
    lo, hi = -np.full(nv, 0.1), np.full(nv, 0.1)
    inside = rng.uniform(lo / 2, hi / 2)
    b = np.minimum(rows.b, rows.a @ inside - 0.01)  # every row met by ``inside``
    rows = DamperRows(rows.a, b, rows.distance, rows.margin, rows.kind, rows.first, rows.second)
    keep = binding_rows(rows, lo, hi)
    assert keep.size < rows.size
    jac = rng.normal(size=(9, nv))
    metric = jac.T @ jac + 1e-3 * np.eye(nv)
    target = rng.uniform(1.5 * lo, 1.5 * hi)
    start = np.clip(target, lo, hi)
    every = qp.solve_step(metric, start, rows, lo, hi, target)
    bound = qp.solve_step(metric, start, take_rows(rows, keep), lo, hi, target)
    assert every.status == bound.status == "qp"
    np.testing.assert_allclose(bound.dq, every.dq, rtol=0, atol=1e-9)
    assert rows.violation(bound.dq) <= 1e-9


def test_the_binding_rows_keep_a_dense_steps_qp_the_same(model: RobotModel) -> None:
    """The rows of a cloud through the arm, made feasible (each bound lowered until a point inside
    the step's box meets it): the QP (2) in the step's box, on every row and on the kept ones,
    gives the same step."""
    ctrl, q, _ = cloud_controller(model, 3)
    r = ctrl.step(q, DT)
    assert r.damper_rows is not None and r.damper_rows.size > 200
    rows = r.damper_rows
    lo, hi = ctrl.velocity_box(q, DT)
    rng = np.random.default_rng(0)
    for _ in range(5):
        inside = lo + (hi - lo) * rng.uniform(0.25, 0.75, model.nv)
        b = np.minimum(rows.b, rows.a @ inside - 1e-3)
        feasible = DamperRows(rows.a, b, rows.distance, rows.margin, rows.kind, rows.first, rows.second)
        keep = binding_rows(feasible, lo, hi)
        assert keep.size < feasible.size
        metric = np.eye(model.nv)
        target = rng.uniform(lo - (hi - lo), hi + (hi - lo))
        start = np.clip(target, lo, hi)
        every = qp.solve_step(metric, start, feasible, lo, hi, target)
        bound = qp.solve_step(metric, start, take_rows(feasible, keep), lo, hi, target)
        assert every.status == bound.status == "qp"
        np.testing.assert_allclose(bound.dq, every.dq, rtol=0, atol=1e-9)
        assert feasible.violation(bound.dq) <= max(every.violation, 0.0) + 1e-9  # (DAQP's tolerance)
