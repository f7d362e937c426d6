"""The safety layer of one controller: its space's damper rows at a state, and the step they filter.

The controller (core/controller.py, avoidance ``"qp"``) asks :meth:`SafetyLayer.damper_rows`
for the constraints of the near pairs and, when there are any, hands its step to
:meth:`SafetyLayer.filter`: the rows tightened to the stopping distance, then the QP (2) in
the task's metric. Which implementation does the arithmetic is :func:`backend.backend`'s
choice.
"""

from __future__ import annotations

from dataclasses import replace

import numpy as np
import numpy.typing as npt

from reldist_ros.core.edges import PREFILTER_MIN_OBSTACLES, ObstacleEdges
from reldist_ros.core.robot import PointState, RobotModel
from reldist_ros.core.safety.backend import DamperScene, backend
from reldist_ros.core.safety.pinch import shape_damper_rows
from reldist_ros.core.safety.qp import SafeStep
from reldist_ros.core.safety.rows import (
    BINDING_MIN_ROWS,
    DamperRows,
    RowBounds,
    SafetyParams,
    eased_rows,
    empty_rows,
    stack_rows,
)
from reldist_ros.core.space import RelativeDistanceSpace, SpaceEvaluation

FloatArray = npt.NDArray[np.float64]


class SafetyLayer:
    """The velocity-damper constraints of one robot model and space, and the QP they make."""

    def __init__(self, model: RobotModel, space: RelativeDistanceSpace) -> None:
        """The layer of ``model`` and ``space``, with the default SafetyParams until configured."""
        self.model = model
        self.space = space
        self.params = SafetyParams()
        self._v_max = model.v_max  # (nv,) [rad/s] scaled limits (configure)
        self._a_max = model.a_max  # (nv,) [rad/s^2]
        # (the space's obstacle edges, (d_i, tau), their copy with the safety layer's reach)
        self._filter: tuple[ObstacleEdges, tuple[float, float], ObstacleEdges] | None = None
        self._no_rows = empty_rows(model.nv)  # (arrays of size 0: nothing in them to change)
        self.bounds: RowBounds | None = None  # the last QP's bounds by pair (rows.eased_rows)

    def configure(self, params: SafetyParams, v_max: FloatArray, a_max: FloatArray) -> None:
        """Use ``params`` and the scaled velocity and acceleration limits ``v_max``, ``a_max``."""
        self.params = params
        self._v_max = v_max
        self._a_max = a_max

    def damper_rows(self, state: PointState) -> DamperRows:
        """The safety layer's constraints at ``state``: near obstacle and robot-robot pairs."""
        edges = self.space.obstacle_edges
        centres, radii, velocities, _ = self.space.obstacles.arrays()
        first, second = self.space.self_pairs
        space = self.space
        pairs = space.shape_pairs(state) if space.shapes.keys else None  # boxes, cylinders (core/shapes.py)
        if centres.shape[0] == 0 and first.shape[0] == 0 and pairs is None:
            return self._no_rows  # nothing to constrain (a single arm, no obstacle)
        impl = backend()
        near = None
        prefiltered = centres.shape[0] > PREFILTER_MIN_OBSTACLES
        if prefiltered:  # a big scene: far obstacles dropped first
            near = self._safety_filter(edges).near_slots(
                state, centres, radii, velocities, self.space.obstacles.norms()
            )
            if impl.whole_set_if_all_near and near.shape[0] == centres.shape[0]:
                near = None  # every one is near: the set's own arrays, slots unchanged
            else:
                centres, radii = centres[near], radii[near]
                velocities = None if velocities is None else velocities[near]
        scene = DamperScene(
            state, edges.points, edges.radii, centres, radii, velocities, near, not prefiltered,
            first, second, self.model.radii, self._v_max,
        )  # fmt: skip
        rows = impl.damper_rows(scene, self.params)
        if pairs is not None:
            rows = stack_rows(
                rows,
                shape_damper_rows(
                    scene, pairs, len(self.space.obstacles), self.params, getattr(impl, "pinch", True)
                ),
            )
        return rows if rows.size else self._no_rows

    def filter(
        self,
        rows: DamperRows,
        hess: FloatArray,
        ev: SpaceEvaluation,
        start: FloatArray,
        lo: FloatArray,
        hi: FloatArray,
        target: FloatArray,
        since: float,
    ) -> tuple[DamperRows, SafeStep]:
        """(the rows braked, the QP's step) for ``start`` in the box [lo, hi] aiming at ``target``.

        ``since`` [s]: the time since the last step: the QP's bounds ease from its own
        (rows.eased_rows; :meth:`forget` where a step had no rows).

        ``hess``: the Hessian of the task's quadratic; the QP's metric adds the goal points'
        3-D motion to it (qp.goal_point_metric). Beyond BINDING_MIN_ROWS rows (a cloud), the
        QP gets only the rows that are not implied on the box by another (rows.binding_rows:
        the same feasible set; measured, 400 spheres through the LWR: ~1500 rows, ~20 kept).
        """
        impl = backend()
        rows = impl.brake(rows, self._a_max, self.params.damper)
        kept = impl.binding(rows, lo, hi) if rows.size > BINDING_MIN_ROWS else rows
        # (eased after the selection: a row made stricter still implies what it implied, and a
        # cloud's ~20 kept rows cost 18 us where its 2000 cost 90)
        kept, self.bounds = eased_rows(kept, self.bounds, since, self.params.ease_time)
        metric = impl.metric(hess, ev, self.space.goals)
        return rows, impl.solve(metric, start, kept, lo, hi, target)

    def forget(self) -> None:
        """No bounds to ease from: a step without rows, or the command stream started over."""
        self.bounds = None

    def _safety_filter(self, edges: ObstacleEdges) -> ObstacleEdges:
        """The obstacle edges' prefilter with the safety layer's reach: d_i + tau |v|."""
        sp = self.params
        cached = self._filter
        if cached is None or cached[0] is not edges or cached[1] != (sp.influence, sp.speed_time):
            filt = replace(edges, influence=sp.influence, lookahead=sp.speed_time)
            cached = self._filter = (edges, (sp.influence, sp.speed_time), filt)
        return cached[2]
