"""The damped Jacobian-pseudo-inverse controller of Eq. (1, 3), with c_rest.

One :meth:`Controller.step` at the measured configuration q:

1. kinematics of all virtual points (one Pinocchio pass) and the space's Phi, Phi*, J;
2. the damped least-squares step towards Phi* (c_D of Eq. 3)::

       dq = gain * H^-1 (J^T (Phi* - Phi) + l) + dq_ff,   H = J^T J + C + lambda^2 I + L

   where C is the goal edges' curvature across them (:meth:`Controller._goal_curvature`;
   ``goal_curvature``: without it a goal edge's row leaves its point's sideways motion free
   and turns with the edge direction, which is undefined on the target), and dq_ff cancels
   the drift of Phi caused by moving targets and obstacles (known from their velocities): it
   lets the arm follow a moving target without the lag v / gain of a pure proportional law,
   and back away from an approaching obstacle at once (H dq_ff = -J^T dPhi/dt, plus the
   goal points' motion across their edges with C);

   where (L, l) is c_rest: a quadratic joint-limit cost that grows inside a margin of each
   limit and pushes back towards the range, plus an optional rest posture in the null space;
3. a trust region for the goal edges: a distance is linear along the edge but curves across
   it (moving sideways by s lengthens it by s^2 / 2d), and the distance rows leave the sideways
   motion free, so near a goal the step is scaled until no goal point moves sideways more than
   ``trust_ratio * max(d, trust_floor)`` in one period. Without it the cost chatters;
4. hard guarantees: a joint that would cross its position limit within one period is fixed
   at the limit and the rest re-solved (at most nv passes); then the whole dq is scaled by
   one factor so that every |dq_i| <= v_max_i (the direction is kept, never clipped per
   joint). A non-finite result becomes a zero command.

5. the law (``ControllerParams.avoidance``, named sets in :data:`LAWS`): ``"qp"`` leaves
   the obstacle edges out of the quadratic above and hands the step to the safety layer
   (reldist_ros/core/safety/): near obstacle and robot-robot pairs become velocity-damper
   constraints, and a small QP finds the dq nearest the task step (in the metric of the
   quadratic's Hessian plus the 3-D motion of every goal point) that meets them inside the
   velocity and position limits. The trust
   region acts on the task step only, so it never throttles avoidance. With no pair near,
   no QP is solved: the step is the plain one. ``"cost"`` keeps the obstacle edges in the
   quadratic (the paper's way); ``"stop"`` ignores them and scales the command to zero by
   proximity; ``"none"`` ignores them (not "off", which YAML reads as false).

The command is ``q_cmd = q + dq * dt``, always inside [q_lower, q_upper].
"""

from __future__ import annotations

import math
import time
from collections.abc import Mapping
from dataclasses import dataclass, fields
from typing import Any, cast

import numpy as np
import numpy.typing as npt

from reldist_ros.core import kernels, limits
from reldist_ros.core.edges import PREFILTER_MIN_OBSTACLES
from reldist_ros.core.exceptions import InvalidInput
from reldist_ros.core.params import CORE, check_core
from reldist_ros.core.robot import PointState, RobotModel
from reldist_ros.core.safety.backend import backend
from reldist_ros.core.safety.layer import SafetyLayer
from reldist_ros.core.safety.qp import SafeStep
from reldist_ros.core.safety.rows import DamperRows, SafetyParams
from reldist_ros.core.shapes import BOX, CYLINDER
from reldist_ros.core.space import RelativeDistanceSpace, SpaceEvaluation

FloatArray = npt.NDArray[np.float64]
IntArray = npt.NDArray[np.intp]
CLAMP_TOLERANCE = 1e-12  # [rad/s] beyond a bound by more than this: crosses it (_solve_clamped)
_NO_GOALS2, _NO_GOALS3 = np.zeros((0, 3)), np.zeros((0, 3, 1))  # kernel arguments that are not read


def _default(name: str) -> Any:
    """The default of the core parameter ``name``: the parameter table's (core/params.py CORE)."""
    return CORE[name].default


@dataclass(frozen=True)
class ControllerParams:
    """Gains and the control law: each field is the core parameter of its name.

    The parameter table (core/params.py ``CORE``) is the one place of every field's default,
    type, unit, range or choices and description; :meth:`validated` checks with it, and
    :func:`controller_params` builds one from parameter values. (The table's other core
    parameters, ``w_safe`` and the ``obstacle_*`` ones, are the space's: make_controller.)

    The law (how obstacles enter the step):

    * ``avoidance``: ``"qp"`` the safety layer (near pairs are velocity-damper constraints
      of a small QP whose objective is the task step, see reldist_ros/core/safety/);
      ``"cost"`` obstacle edges in the cost only (the damped least-squares step of Eq. 1-3);
      ``"stop"`` obstacles ignored by the step, then the whole command scaled to zero by
      proximity (as MoveIt Servo's collision checking does):
      ``clip((d_min - stop_distance) / (slow_distance - stop_distance), 0, 1)`` on the sphere
      model's smallest surface distance; ``"none"`` obstacles ignored (the counterfactual of
      every safety test). :func:`is_avoiding` says when obstacles shaped a step.
    * ``obstacle_distance``: ``"surface"`` psi on the surface distance of the two spheres;
      ``"centre"`` psi on the centre distance (paper-literal).
    * ``feedforward``: cancel the drift of Phi caused by moving targets and obstacles.
    * ``trust_region``: scale the task correction so goal points move sideways little.
    * ``goal_curvature``: the goal edges' curvature across them in the step's Hessian
      (:meth:`Controller._goal_curvature`; off: the paper's Gauss-Newton J^T J).
    * ``safety_*`` ("qp", reldist_ros/core/safety/): d_dot >= -xi (d - d_s) for pairs closer
      than d_i, d_s and d_i grown by tau times the approach speed; ``obstacle_cost``: keep the
      obstacle cost edges in the objective too (off by default: they hold the arm ~180 mm
      from a hand pushed into the forearm; the constraints alone: ~25 mm).
    """

    gain: float = _default("gain")
    damping: float = _default("damping")
    velocity_scale: float = _default("velocity_scale")
    acceleration_scale: float = _default("acceleration_scale")
    jerk_scale: float = _default("jerk_scale")
    limit_margin: float = _default("limit_margin")
    limit_weight: float = _default("limit_weight")
    rest_gain: float = _default("rest_gain")
    trust_ratio: float = _default("trust_ratio")
    trust_floor: float = _default("trust_floor")
    avoidance: str = _default("avoidance")
    obstacle_distance: str = _default("obstacle_distance")
    feedforward: bool = _default("feedforward")
    trust_region: bool = _default("trust_region")
    goal_curvature: bool = _default("goal_curvature")
    stop_distance: float = _default("stop_distance")
    slow_distance: float = _default("slow_distance")
    safety_distance: float = _default("safety_distance")
    safety_influence: float = _default("safety_influence")
    safety_damper: float = _default("safety_damper")
    safety_speed_time: float = _default("safety_speed_time")
    safety_ease_time: float = _default("safety_ease_time")
    obstacle_cost: bool = _default("obstacle_cost")

    def validated(self) -> ControllerParams:
        """Self if every value passes its parameter's check and the cross-checks (core/params.py).

        Else InvalidParameter naming the bad value.
        """
        values = {f.name: getattr(self, f.name) for f in fields(self)}
        for name, value in values.items():
            CORE[name].check(value)
        check_core(values)
        return self


@kernels.quick_init
@dataclass(frozen=True)
class StepResult:
    """What one controller step computed."""

    q: FloatArray  # (nv,) [rad] measured configuration
    dq: FloatArray  # (nv,) [rad/s] commanded velocity
    q_cmd: FloatArray  # (nv,) [rad] commanded position q + dq dt
    evaluation: SpaceEvaluation
    state: PointState
    velocity_scaling: float  # factor applied to meet the velocity limits (1 = none)
    clamped_joints: int  # joints held at a position limit this step
    fault: str | None  # why the command was zeroed, if it was
    compute_time: float  # [s] wall time of the step
    safety: SafeStep | None = None  # avoidance "qp" with near pairs: what the safety layer did
    damper_rows: DamperRows | None = None  # ... and its constraints

    @property
    def cost(self) -> float:
        """||Phi* - Phi||."""
        return self.evaluation.cost


# Controller and space parameters under the names the controller node declares: the
# defaults of the parameter table (reldist_ros/core/params.py), the one place they live.
CORE_DEFAULTS: dict[str, float | str | bool] = {
    k: v for k, v in CORE.defaults().items() if not isinstance(v, list)
}

# The control laws compared by the benchmarks and tests: overrides of CORE_DEFAULTS.
LAWS: dict[str, dict[str, float | str | bool]] = {
    # The paper as written: psi on the centre distance, phi* = w_safe, plain DLS (Eq. 1-3, 18).
    "paper": {
        "avoidance": "cost",
        "obstacle_distance": "centre",
        "feedforward": False,
        "trust_region": False,
        "goal_curvature": False,
        "obstacle_lookahead": 0.0,
    },
    # The controller before the safety layer: obstacle cost edges on the surface distance,
    # velocity feedforward, lookahead and the trust region.
    "cost": {"avoidance": "cost", "obstacle_distance": "surface", "feedforward": True, "trust_region": True},
    # Obstacles ignored by the step; the command scaled to zero by proximity (MoveIt Servo).
    "stop": {"avoidance": "stop", "obstacle_distance": "surface", "feedforward": True, "trust_region": True},
    # The safety layer: velocity-damper constraints in a QP with the task as objective.
    "qp": {
        "avoidance": "qp",
        "obstacle_distance": "surface",
        "feedforward": True,
        "trust_region": True,
        "obstacle_cost": False,
    },
    # Obstacles ignored: the arm tracks its targets (the counterfactual of safety tests).
    "off": {"avoidance": "none", "obstacle_distance": "surface", "feedforward": True, "trust_region": True},
}


def is_avoiding(result: StepResult | None, avoidance: str) -> bool:
    """Whether obstacles shaped the step ``result`` of the law ``avoidance`` (None: no step).

    With "qp" the safety layer moved the step off the task's; with the other laws an obstacle
    edge was inside its influence ("none": never).
    """
    if result is None or avoidance == "none":
        return False
    if avoidance == "qp":
        return result.safety is not None and result.safety.status != "task"
    return result.evaluation.obstacle.size > 0


def _plain(value: Any, default: Any) -> Any:
    """``value`` as Param.check takes it (``default``: the parameter's, for its type).

    A ROS string "true" / "false" of a switch becomes a bool, a numpy number of a number a
    Python one; anything else stays as it is.
    """
    if isinstance(default, bool):
        if isinstance(value, str) and value.lower() in ("true", "false"):
            return value.lower() == "true"
        return value
    if not isinstance(default, str) and isinstance(value, np.floating | np.integer):
        return value.item()
    return value


_FIELDS = tuple(f.name for f in fields(ControllerParams))


def controller_params(values: Mapping[str, Any]) -> ControllerParams:
    """Validated ControllerParams from a mapping with CORE_DEFAULTS' names (missing = default).

    Each value is checked (and coerced: an integer to a float) by its parameter in the table.
    """
    v = {**CORE_DEFAULTS, **values}
    checked: dict[str, Any] = {n: CORE[n].check(_plain(v[n], CORE[n].default)) for n in _FIELDS}
    return ControllerParams(**checked).validated()


_WARM = {"done": False}  # the kernels of this process are loaded (see warm_up_kernels)


def warm_up_kernels(model: RobotModel) -> None:
    """Load (or, the first time after an install, compile) every kernel variant the step uses.

    Numba compiles a kernel on its first call for each new combination of argument types
    (read-only or not, ...) and keeps it on disk; loading one still takes ~10-50 ms. Done here
    once per process, in scratch scenes on ``model`` (no obstacle, near ones, a prefiltered
    crowd, a compact scene, boxes and cylinders; moving and still; every law), so that no step
    pays it mid-run, e.g. when the first obstacle comes near. A no-op with the numpy kernels.
    """
    if _WARM["done"] or not kernels.ACTIVE.numba:
        return
    _WARM["done"] = True
    state = model.compute(model.home)
    coll = np.nonzero(model.radii > 0)[0]
    rng = np.random.default_rng(0)
    crowd = PREFILTER_MIN_OBSTACLES + 8
    for law, n, moving, rest, near_every in (
        ("qp", 0, False, 0.0, 3),
        ("qp", 4, True, 0.0, 3),
        ("qp", 4, False, 0.0, 3),
        ("qp", 4, True, 1.0, 3),  # the rest posture: the reference solve, its strided dq
        ("qp", crowd, True, 0.0, 3),
        ("qp", crowd, False, 0.0, 3),
        ("qp", 4 * crowd, True, 0.0, 1),  # a cloud: more rows than BINDING_MIN_ROWS
        ("cost", PREFILTER_MIN_OBSTACLES, True, 0.0, 3),
        ("stop", 4, True, 1.0, 3),
    ):
        space = RelativeDistanceSpace(model)
        ctrl = Controller(model, space, controller_params({**LAWS[law], "rest_gain": rest}))
        for i in range(n if coll.size else 0):
            j = coll[i % coll.size]
            d = rng.normal(size=3)
            gap = model.radii[j] + 0.05 + (0.05 if i % near_every == 0 else 1.0)  # some near, the rest far
            v = rng.normal(0.0, 0.1, 3) if moving else np.zeros(3)
            space.add_obstacle(i, state.positions[j] + gap * d / np.linalg.norm(d), 0.05, velocity=v)
        for t in model.spec.targets:
            space.set_target_pose(
                t.name, t.position, np.eye(3), velocity=(0.0, 0.01, 0.0) if moving else None
            )
        for q in (model.home, model.q_upper):  # inside, and at the limits (the clamped re-solve)
            ctrl.step(q, 0.01)
    for moving in (False, True):  # boxes and cylinders near a point (core/shapes.py), and a sphere
        space = RelativeDistanceSpace(model)
        ctrl = Controller(model, space, controller_params(LAWS["qp"]))
        for i, j in enumerate(coll[:2].tolist()):
            v = np.array([0.0, 0.1 if moving else 0.0, 0.0])
            c = state.positions[j] + (0.0, 0.0, model.radii[j] + 0.06)
            space.shapes.upsert(i, (BOX, CYLINDER)[i], c, np.eye(3), (0.05, 0.05, 0.05), space.w_safe, v)
            space.add_obstacle(i, state.positions[j] - (0.0, 0.0, model.radii[j] + 0.06), 0.05, velocity=v)
        ctrl.step(model.home, 0.01)


def make_controller(model: RobotModel, values: Mapping[str, Any] | None = None) -> Controller:
    """A space with the robot file's goals and a controller, from CORE_DEFAULTS-named values.

    ``values`` defaults to the robot file's ``controller:`` section; missing keys take
    CORE_DEFAULTS.
    """
    v = {**CORE_DEFAULTS, **(model.spec.controller if values is None else values)}
    space = RelativeDistanceSpace(
        model,
        w_safe=float(v["w_safe"]),
        obstacle_k=float(v["obstacle_k"]),
        obstacle_influence=float(v["obstacle_influence"]),
        obstacle_lookahead=float(v["obstacle_lookahead"]),
        obstacle_distance=str(v["obstacle_distance"]),
    )
    return Controller(model, space, controller_params(v))


class Controller:
    """Drives Phi -> Phi* for one robot model and relative distance space."""

    def __init__(
        self, model: RobotModel, space: RelativeDistanceSpace, params: ControllerParams | None = None
    ) -> None:
        """A controller on ``model`` and ``space`` with ``params`` (validated)."""
        self.model = model
        self.space = space
        self.params = (params or ControllerParams()).validated()
        self.rest = model.home.copy()
        self._diag = np.diag_indices(model.nv)
        self.safety_layer = SafetyLayer(model, space)  # avoidance "qp": core/safety/
        # The drive's state as commanded: the last command's velocity and acceleration. Every
        # command is reachable from it within its limits (core/limits.py).
        self.command_velocity = np.zeros(model.nv)  # (nv,) [rad/s]
        self.command_acceleration = np.zeros(model.nv)  # (nv,) [rad/s^2]
        self._set_margins()
        warm_up_kernels(model)

    def set_params(self, params: ControllerParams) -> None:
        """Replace the gains (raises InvalidParameter and keeps the old ones if invalid)."""
        self.params = params.validated()
        self._set_margins()

    def _set_margins(self) -> None:
        p = self.params
        self.space.set_obstacle_distance(p.obstacle_distance)
        # The joint-limit cost needs a margin to act in; with none, the hard limits remain.
        self._limit_on = p.limit_margin > 0 and p.limit_weight > 0
        margin = p.limit_margin if self._limit_on else 0.0
        self._margin_lo = self.model.q_lower + margin
        self._margin_hi = self.model.q_upper - margin
        self._damping2 = p.damping**2
        self._inv_v_max = 1.0 / (self.model.v_max * p.velocity_scale)
        self._v_max = self.model.v_max * p.velocity_scale
        self._a_max = self.model.a_max * p.acceleration_scale
        self._j_max = self.model.j_max * p.jerk_scale
        # The step ignores the obstacle edges (they are the safety layer's, or nobody's).
        self._obstacles_out = p.avoidance in ("none", "stop") or (p.avoidance == "qp" and not p.obstacle_cost)
        self._trust_ratio = p.trust_ratio
        safety = SafetyParams(
            distance=p.safety_distance,
            influence=p.safety_influence,
            damper=p.safety_damper,
            speed_time=p.safety_speed_time,
            self_distance=p.safety_distance,
            ease_time=p.safety_ease_time,
        )
        self.safety_layer.configure(safety, self._v_max, self._a_max)

    def reset_motion(self, velocity: npt.ArrayLike | None = None) -> None:
        """Start the command stream over from ``velocity`` [rad/s] (default: rest), zero acceleration.

        The session calls it where the drive's state is no longer the last command's: the first
        state, a restarted driver, states back after a gap (the measured velocity).
        """
        v = np.zeros(self.model.nv) if velocity is None else np.asarray(velocity, dtype=float)
        if v.shape != (self.model.nv,) or not np.all(np.isfinite(v)):
            raise InvalidInput(f"velocity must be {self.model.nv} finite numbers, got {v.tolist()}")
        self.command_velocity = np.clip(v, -self._v_max, self._v_max)
        self.command_acceleration = np.zeros(self.model.nv)
        self.safety_layer.forget()

    def brake(self, since: float) -> FloatArray:
        """The next velocity of a stop within the limits: each joint towards 0 by at most A ``since``.

        For commands without a step (stale states, a failed step): the stream stays within
        the acceleration limits down to rest (no step to zero), and the command state follows.
        """
        v = self.command_velocity
        dv = self._a_max * max(since, 0.0)
        v_new = np.sign(v) * np.maximum(np.abs(v) - dv, 0.0)
        self.command_acceleration = (v_new - v) / since if since > 0 else np.zeros_like(v)
        self.command_velocity = v_new
        return v_new.copy()

    def step(self, q: npt.ArrayLike, dt: float, since: float | None = None) -> StepResult:
        """One control step at measured ``q`` [rad] for a period ``dt`` [s].

        ``since`` [s]: the time since the last command (default ``dt``): the command's velocity
        is reachable from the last command's within it (core/limits.py).
        """
        t0 = time.perf_counter()
        q = np.asarray(q, dtype=float)
        model = self.model
        if q.shape != (model.nv,) or not math.isfinite(q @ q):  # (q @ q: inf for |q| > 1e154 too)
            raise InvalidInput(f"configuration must be {model.nv} finite numbers < 1e150, got {q.tolist()}")
        if not (dt > 0 and math.isfinite(dt)):
            raise InvalidInput(f"period dt must be > 0, got {dt}")
        since = dt if since is None else since
        if not (since > 0 and math.isfinite(since)):
            raise InvalidInput(f"time since the last command must be > 0, got {since}")
        state = model.compute(q)
        ev = self.space.evaluate(state, obstacle_rows=not self._obstacles_out)
        dq, clamped, scaling, hess = self._solve(q, ev, dt)
        # (the error the step corrects is |dq| / gain before the velocity limits scaled it)
        stoppable = limits.stoppable_scale(dq, self.params.gain * max(scaling, 1e-9), self._a_max)
        if stoppable < 1.0:  # no faster than the arm can stop on the error it corrects
            dq = dq * stoppable
            scaling *= stoppable
        # Into the velocities reachable within the acceleration and jerk limits (one factor).
        wanted = dq  # (the safety QP aims at it, inside the box)
        lo, hi, dq, reach = self._motion_box(q, dt, since, dq)
        scaling *= reach
        safe = rows = None
        if self.params.avoidance == "qp":
            rows = self.damper_rows(state)
            if rows.size:  # the QP only where a pair is near: else the plain step
                rows, safe = self.safety_layer.filter(rows, hess, ev, dq, lo, hi, wanted, since)
                dq = safe.dq
            else:
                rows = None
                self.safety_layer.forget()
        fault = None
        if kernels.ACTIVE.numba:
            dq = np.ascontiguousarray(dq)
            q_cmd, finite = kernels.command(q, dq, dt, model.q_lower, model.q_upper)
            if not finite:
                dq, fault, scaling = self.brake(since), "non-finite step", 0.0
                q_cmd = np.minimum(np.maximum(q + dq * dt, model.q_lower), model.q_upper)
            else:
                self._commanded(dq, since)
            return StepResult(
                q, dq, q_cmd, ev, state, scaling, clamped, fault, time.perf_counter() - t0, safe, rows
            )
        if not math.isfinite(dq @ dq):
            dq, fault, scaling = self.brake(since), "non-finite step", 0.0
        else:
            self._commanded(dq, since)
        q_cmd = np.minimum(np.maximum(q + dq * dt, model.q_lower), model.q_upper)
        return StepResult(
            q, dq, q_cmd, ev, state, scaling, clamped, fault, time.perf_counter() - t0, safe, rows
        )

    def _commanded(self, dq: FloatArray, since: float) -> None:
        """The command state after commanding ``dq``."""
        self.command_acceleration = (dq - self.command_velocity) / since
        self.command_velocity = dq.copy()

    def _motion_box(
        self, q: FloatArray, dt: float, since: float, target: FloatArray
    ) -> tuple[FloatArray, FloatArray, FloatArray, float]:
        """(lo, hi, the velocity towards ``target`` in [lo, hi], the fraction kept): core/limits.py."""
        v, a, m = self.command_velocity, self.command_acceleration, self.model
        return backend().motion_box(
            q, v, a, since, dt, m.q_lower, m.q_upper, self._v_max, self._a_max, self._j_max, target
        )

    def damper_rows(self, state: PointState) -> DamperRows:
        """The safety layer's constraints at ``state``: near obstacle and robot-robot pairs."""
        return self.safety_layer.damper_rows(state)

    def _goal_curvature(self, ev: SpaceEvaluation) -> tuple[FloatArray, FloatArray]:
        """(nv, nv) the goal edges' curvature across their directions; (nv,) its feedforward.

        The step's quadratic is Gauss-Newton on the edges: a goal edge enters as its row
        s u^T P (s = dphi/dd, u the edge direction, P = J_j - J_l), which leaves the goal
        point's sideways motion free and turns with u, undefined on the target (d = 0). The
        Hessian of phi^2 / 2 in the point's position p is s^2 u u^T + (phi s / d) (I - u u^T)
        + phi s' u u^T: the across term is positive and, at d -> 0, s^2 (I - u u^T), so with
        it the goal's metric is s^2 I on the target whatever u is. Added here: sum_g
        c_g P_g^T (I - u_g u_g^T) P_g with c_g = phi_g s_g / d_g = (w k)^2 e^-kd (1 - e^-kd) / kd
        (the along term stays Gauss-Newton: phi s' < 0). The feedforward then moves each goal
        point with its target in that metric: the rows' -s u^T v along u (their dPhi/dt),
        plus sum_g c_g P_g^T (I - u_g u_g^T) v_g across (v_g the world goal's velocity, 0 for
        an attached goal). Measured (ideal loop, baxter_s1 and lwr_s2): the task step no
        longer flips each period at a_max, reversals 22-102 / s -> 0.1 / s.
        """
        goal, gs = ev.goal, self.space.goals
        assert goal.point_jacobian is not None and goal.direction is not None
        x = gs.k * goal.distance
        ratio = np.ones_like(x)  # (1 - e^-x) / x, 1 at x = 0
        pos = x > 0.0
        ratio[pos] = -np.expm1(-x[pos]) / x[pos]
        across = (gs.weight * gs.k) ** 2 * np.exp(-x) * ratio  # (G,) phi s / d
        pj, u = goal.point_jacobian, goal.direction
        pu = np.einsum("gi,gik->gk", u, pj)  # (G, nv) u^T P
        curvature = np.einsum("g,gik,gil->kl", across, pj, pj) - np.einsum("g,gk,gl->kl", across, pu, pu)
        side = np.zeros(self.model.nv)
        if ev.goal_velocities is not None:
            v = ev.goal_velocities.copy()
            v[gs.attach >= 0] = 0.0  # (both ends robot points: all in the Jacobian)
            v -= u * np.einsum("gi,gi->g", u, v)[:, None]
            side = np.einsum("gik,gi->k", pj, across[:, None] * v)
        return curvature, side

    def velocity_box(self, q: FloatArray, dt: float) -> tuple[FloatArray, FloatArray]:
        """(lo, hi) (nv,) [rad/s]: the velocities the next command may take, ``dt`` after the last.

        The velocity, position, acceleration and jerk limits from the command state
        (limits.velocity_box); the safety QP's variable box.
        """
        lo, hi, _, _ = self._motion_box(q, dt, dt, np.zeros(self.model.nv))
        return lo, hi

    def _solve(
        self, q: FloatArray, ev: SpaceEvaluation, dt: float
    ) -> tuple[FloatArray, int, float, FloatArray]:
        """(dq, clamped joints, velocity scaling, the Hessian of the step's quadratic)."""
        p = self.params
        if kernels.ACTIVE.numba and p.rest_gain == 0:  # the rest posture: the reference only
            return self._solve_compiled(q, ev, dt)
        model = self.model
        jac = ev.jacobian  # (X, nv)
        error = ev.phi_star - ev.phi  # (X,)
        phi_dot = ev.phi_dot if p.feedforward else None
        n_obs = ev.obstacle.size
        if n_obs and (p.avoidance in ("none", "stop") or (p.avoidance == "qp" and not p.obstacle_cost)):
            # The step ignores the obstacle edges (evaluated without their rows: step).
            n_task = ev.link.size + ev.goal.size
            jac, error = jac[:n_task], error[:n_task]
            if phi_dot is not None:
                phi_dot = phi_dot[:n_task]
        hess = jac.T @ jac  # (nv, nv)
        # (the task's metric, for the rest posture's null space: H without damping and limits)
        metric = hess.copy() if p.rest_gain > 0 else None
        hess[self._diag] += self._damping2
        grad = jac.T @ error  # (nv,) feedback
        if self._limit_on and ((q < self._margin_lo) | (q > self._margin_hi)).any():
            lim_h, lim_g = self._limit_cost(q)  # c_rest: joint-limit barrier inside the margin
            hess[self._diag] += lim_h
            grad += lim_g
        side = None
        if p.goal_curvature and ev.goal.size:
            curvature, side = self._goal_curvature(ev)
            hess += curvature
            if metric is not None:
                metric += curvature
        feedforward = rhs = None
        if phi_dot is None:
            dq = cast(FloatArray, np.linalg.solve(hess, grad))
        else:  # one solve for the feedback and the feedforward (moving targets, obstacles)
            rhs = -(jac.T @ phi_dot) if side is None else side - jac.T @ phi_dot
            both = cast(FloatArray, np.linalg.solve(hess, np.column_stack((grad, rhs))))
            dq, feedforward = both[:, 0], both[:, 1]
        dq *= p.gain
        if p.rest_gain > 0:
            assert metric is not None
            dq += self._null_space_rest(q, hess, metric, np.ones(model.nv, dtype=bool))
        if p.trust_region:  # on the correction; the feedforward moves with the goals
            trust = self._trust_scale(ev, dq, dt)
            if trust < 1.0:
                dq *= trust
        if feedforward is not None:
            dq += feedforward
        ratio = (np.abs(dq) * self._inv_v_max).max()
        scaling = 1.0
        if ratio > 1.0:  # one factor for all joints keeps the direction (velocity limits)
            scaling = 1.0 / float(ratio)
            dq *= scaling
        q_next = q + dq * dt
        if (q_next >= model.q_lower).all() and (q_next <= model.q_upper).all():
            clamped = 0  # the common case: no position limit in reach this step
        else:
            if rhs is not None:  # (the re-solve gives gain H^-1 g' = the feedback + the feedforward)
                grad = grad + rhs / p.gain
            v_max = model.v_max * p.velocity_scale
            dq, clamped, scaling = self._solve_clamped(q, hess, grad, metric, v_max, dt)
        if p.avoidance == "stop" and n_obs:
            stop = self._stop_scale(ev)
            if stop < 1.0:  # inside [q, q + dq dt]: still within the position limits
                dq *= stop
                scaling *= stop
        return dq, clamped, scaling, hess

    def _solve_compiled(
        self, q: FloatArray, ev: SpaceEvaluation, dt: float
    ) -> tuple[FloatArray, int, float, FloatArray]:
        """_solve by kernels.task_step: the same quadratic, trust region and limits."""
        p, model = self.params, self.model
        jac = ev.jacobian
        n_obs = ev.obstacle.size
        n_rows = ev.link.size + ev.goal.size if n_obs and self._obstacles_out else jac.shape[0]
        with_ff = p.feedforward and ev.phi_dot is not None
        goal, gs = ev.goal, self.space.goals
        points = goal.size > 0 and goal.point_jacobian is not None and goal.direction is not None
        moving, trust_on = ev.goal_velocities is not None, p.trust_region and points
        hess, grad, rhs, dq, scaling, inside = kernels.task_step(
            jac, ev.phi_star, ev.phi, cast(FloatArray, ev.phi_dot if with_ff else ev.phi), n_rows, with_ff,
            self._damping2, q, model.q_lower, model.q_upper, self._limit_on, p.limit_margin, p.limit_weight,
            p.gain, trust_on, cast(FloatArray, goal.point_jacobian if points else _NO_GOALS3),
            cast(FloatArray, goal.direction if points else _NO_GOALS2), goal.distance, dt,
            self._trust_ratio, p.trust_floor, self._inv_v_max, p.goal_curvature and points, gs.weight, gs.k,
            gs.attach, cast(FloatArray, ev.goal_velocities if moving else _NO_GOALS2), moving,
        )  # fmt: skip
        clamped = 0
        if not inside:
            if with_ff:  # (the re-solve gives gain H^-1 g' = the feedback + the feedforward)
                grad = grad + rhs / p.gain
            dq, clamped, scaling = self._solve_clamped(q, hess, grad, None, self._v_max, dt)  # (no rest)
        if p.avoidance == "stop" and n_obs:
            stop = self._stop_scale(ev)
            if stop < 1.0:
                dq *= stop
                scaling *= stop
        return dq, clamped, scaling, hess

    def _stop_scale(self, ev: SpaceEvaluation) -> float:
        """MoveIt Servo's proximity scaling: 0 at stop_distance, 1 from slow_distance on."""
        p = self.params
        d_min = ev.min_obstacle_distance
        return min(1.0, max(0.0, (d_min - p.stop_distance) / (p.slow_distance - p.stop_distance)))

    def _solve_clamped(
        self,
        q: FloatArray,
        hess: FloatArray,
        grad: FloatArray,
        metric: FloatArray | None,
        v_max: FloatArray,
        dt: float,
    ) -> tuple[FloatArray, int, float]:
        """Re-solve with the joints that would cross a position limit held at the limit.

        ``metric``: the task's (see _null_space_rest), needed with a rest posture only.
        """
        p = self.params
        model = self.model
        lo = np.maximum(-v_max, (model.q_lower - q) / dt)  # dq bounds from the position limits
        hi = np.minimum(v_max, (model.q_upper - q) / dt)
        outside = lo > hi  # q already beyond a limit: move back inside at the velocity limit
        back = np.where(np.abs(lo) < np.abs(hi), lo, hi)
        lo[outside] = hi[outside] = back[outside]
        fixed = np.zeros(model.nv, dtype=bool)
        dq_fixed = np.zeros(model.nv)
        dq = np.zeros(model.nv)
        scaling = 1.0
        for _ in range(model.nv + 1):
            free = ~fixed
            dq = dq_fixed.copy()
            if free.any():
                g = grad[free] - hess[np.ix_(free, fixed)] @ dq_fixed[fixed]
                dq[free] = p.gain * np.linalg.solve(hess[np.ix_(free, free)], g)
                if p.rest_gain > 0:
                    assert metric is not None
                    dq[free] += self._null_space_rest(q, hess, metric, free)
            # One factor for all joints keeps the direction (velocity limits).
            ratio = float(np.max(np.abs(dq) / v_max))
            scaling = 1.0 if ratio <= 1.0 else 1.0 / ratio
            dq *= scaling
            # (a joint the common factor put on its velocity limit is at it, not over: by round-off
            # it could be either, and the fixed set would depend on the last bit)
            over = free & ((dq > hi + CLAMP_TOLERANCE) | (dq < lo - CLAMP_TOLERANCE))
            if not over.any():
                break
            # These joints would cross a position limit within dt: hold them at the limit.
            fixed |= over
            dq_fixed[over] = np.clip(dq[over], lo[over], hi[over])
        dq = np.clip(dq, lo, hi)  # no-op unless every pass was used; keeps the limits exact
        return dq, int(fixed.sum()), scaling

    def _trust_scale(self, ev: SpaceEvaluation, dq: FloatArray, dt: float) -> float:
        """Largest factor <= 1 that keeps every goal point inside its trust region."""
        goal = ev.goal
        if goal.size == 0:
            return 1.0
        assert goal.direction is not None and goal.point_jacobian is not None
        move = goal.point_jacobian @ (dq * dt)  # (G, 3) [m] of each goal point (relative if attached)
        along = np.einsum("gi,gi->g", move, goal.direction)
        sideways2 = np.einsum("gi,gi->g", move, move) - along * along  # (G,) [m^2]
        allowed = self._trust_ratio * np.maximum(goal.distance, self.params.trust_floor)
        worst = (sideways2 / (allowed * allowed)).max()
        return 1.0 if worst <= 1.0 else 1.0 / math.sqrt(float(worst))

    def _limit_cost(self, q: FloatArray) -> tuple[FloatArray, FloatArray]:
        """Diagonal Hessian (nv,) and gradient (nv,) of the joint-limit cost (c_rest)."""
        p = self.params
        m = self.model
        depth_lo = np.clip((m.q_lower + p.limit_margin - q) / p.limit_margin, 0.0, None)  # 0..1+
        depth_hi = np.clip((q - (m.q_upper - p.limit_margin)) / p.limit_margin, 0.0, None)
        w = p.limit_weight * (depth_lo + depth_hi)
        # Push back into the range by the penetration of the margin, in rad.
        push = (depth_lo - depth_hi) * p.limit_margin
        return w, w * push

    def _null_space_rest(
        self, q: FloatArray, hess: FloatArray, metric: FloatArray, free: npt.NDArray[np.bool_]
    ) -> FloatArray:
        """(I - H^-1 M) rest_gain (q_rest - q) on the free joints: the damped null space.

        M = J^T J (+ the goal curvature) is the task's metric, H = M + damping (+ the limit
        cost): with M = J^T J this is (I - J^+ J) z of the damped pseudo-inverse. With the
        curvature the goal points' sideways motion is projected out too: through J's null
        space alone the pull moved them sideways, which the feedback then corrected, a joint
        reversal every few periods (measured: lwr sweep at 0.5 m/s in the session loop, 18
        reversals / s while the posture came back).
        """
        hf = hess[np.ix_(free, free)]
        z = self.params.rest_gain * (self.rest - q)[free]
        return z - np.linalg.solve(hf, metric[np.ix_(free, free)] @ z)
